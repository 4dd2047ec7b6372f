"""Joints by name: pick the joints a node works on out of any incoming name list (ROS-free).

A robot driver publishes its joints in its own order, often more joints than one node uses
(DESIGN.md §6: joints are chosen by name, never by position in a message). ``JointMap`` is the
index array from an incoming name tuple to the wanted joints, built once per name tuple;
``JointMapCache`` keeps the maps of the few tuples a topic carries, as ros2_controllers'
``sort_to_local_joint_order`` remaps a trajectory once per message layout.

    jm = JointMapCache(("elbow",))
    m = jm.get(("shoulder", "elbow", "wrist"))     # built once, then a dict lookup
    m.missing                                      # () or the wanted names absent from the message
    m.take([0.1, 0.2, 0.3])                        # -> array([0.2])
"""
from __future__ import annotations

import numpy as np


class JointMap:
    """Indices of ``wanted`` joints in one incoming name tuple.

    Parameters
    ----------
    wanted : sequence of str
        The joints the node works on, in the node's own order (unique names).
    incoming : sequence of str
        The names of one message (any order, extra joints allowed).

    """

    def __init__(self, wanted, incoming):
        self.wanted = tuple(wanted)
        self.incoming = tuple(incoming)
        pos: dict[str, int] = {}
        dup = []
        for i, name in enumerate(self.incoming):
            if name in pos:
                dup.append(name)
            pos[name] = i
        self.missing = tuple(n for n in self.wanted if n not in pos)
        # a name twice in one message is ambiguous: which value is the joint's?
        self.ambiguous = tuple(n for n in self.wanted if n in dup)
        self.ok = not self.missing and not self.ambiguous
        self.index = np.array([pos[n] for n in self.wanted], dtype=int) if self.ok else None
        self.identity = self.ok and self.incoming == self.wanted     # the common case: no reindexing

    def problem(self) -> str:
        """A one-line reason why this message cannot be used ('' if it can)."""
        if self.missing:
            return f"joint(s) {list(self.missing)} missing from the message's names {list(self.incoming)}"
        if self.ambiguous:
            return f"joint(s) {list(self.ambiguous)} appear more than once in {list(self.incoming)}"
        return ""

    def take(self, values) -> np.ndarray:
        """The wanted joints' entries of one per-joint field (position, velocity or effort).

        Raises ValueError when the field does not hold one value per incoming name (a
        JointState field is either empty or as long as ``name``)."""
        if len(values) != len(self.incoming) or not self.ok:
            raise ValueError(self.problem() or f"{len(values)} values for {len(self.incoming)} joint names")
        if self.identity:
            return np.array(values, dtype=float)
        return np.asarray(values, dtype=float)[self.index]


class JointMapCache:
    """JointMaps of one topic, one per distinct incoming name tuple (bounded)."""

    def __init__(self, wanted, max_layouts: int = 8):
        wanted = tuple(wanted)
        if not wanted:
            raise ValueError("joint_names must name at least one joint")
        if len(set(wanted)) != len(wanted):
            raise ValueError(f"joint_names {list(wanted)} repeat a name")
        self.wanted = wanted
        self.max_layouts = max_layouts
        self._maps: dict[tuple, JointMap] = {}

    def get(self, incoming) -> JointMap:
        key = tuple(incoming)
        m = self._maps.get(key)
        if m is None:
            if len(self._maps) >= self.max_layouts:   # garbage name lists must not grow memory
                self._maps.clear()
            m = self._maps[key] = JointMap(self.wanted, key)
        return m
