"""Topic names in bags: one resolution rule for every bag reader (ROS-free).

Convention (DESIGN §6, rosbag2): bags hold *absolute* topic names, as `ros2 bag record` writes them
(`/joint_states`, or `/my_robot/joint_states` for a graph under a namespace). Code names topics by
their relative name (`flexjoint_sim.interfaces`). A reader asks for relative names and accepts a bag
whose topics are relative, absolute or under one namespace prefix, with any extra topics beside them:

    m = match_topics(bag_topics, ["joint_states", "effort_command"])          # namespace auto-detected
    m = match_topics(bag_topics, wanted, namespace="/my_robot")               # or given
    m.topics["joint_states"]  ->  "/my_robot/joint_states" (the bag's own spelling)

Auto-detection picks the prefix under which most wanted topics exist (the shortest on a tie, so
`/joint_states` beats `/load/joint_states`); two different namespaces that each hold as many is
ambiguous and raises TopicNameError naming them (pass the namespace then).
"""
from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["TopicNameError", "TopicMatch", "absolute_name", "relative_name", "normalize_namespace", "match_topics"]


class TopicNameError(ValueError):
    """The bag's topic names cannot be matched unambiguously (two namespaces, a bad name)."""


def normalize_namespace(namespace: str | None) -> str:
    """'' / '/' -> '/', 'my_robot' / '/my_robot/' -> '/my_robot/' (always with both slashes)."""
    ns = (namespace or "").strip().strip("/")
    return "/" if not ns else f"/{ns}/"


def absolute_name(topic: str, namespace: str | None = "") -> str:
    """Relative `joint_states` under namespace `/ns` -> `/ns/joint_states`; absolute names stay."""
    if not topic or topic.strip("/") == "":
        raise TopicNameError(f"empty topic name {topic!r}")
    if topic.startswith("/"):
        return topic
    return normalize_namespace(namespace) + topic


def relative_name(topic: str, namespace: str | None = "") -> str:
    """The inverse of absolute_name: strip a leading slash and the namespace prefix (if present)."""
    ns = normalize_namespace(namespace)
    t = topic if topic.startswith("/") else "/" + topic
    if ns != "/" and t.startswith(ns):
        t = t[len(ns) - 1:]
    return t.lstrip("/")


@dataclass
class TopicMatch:
    namespace: str                                  # '/' or '/ns/' (detected or given)
    topics: dict = field(default_factory=dict)      # wanted relative name -> bag topic
    missing: tuple = ()                             # wanted names not in the bag
    extra: tuple = ()                               # bag topics nobody asked for

    def get(self, wanted: str, default=None):
        return self.topics.get(wanted, default)


def _prefix_of(bag_topic: str, wanted: str) -> str | None:
    """'/ns/joint_states' for 'joint_states' -> '/ns/'; None if the bag topic is not wanted under any prefix."""
    t = bag_topic if bag_topic.startswith("/") else "/" + bag_topic
    w = wanted.lstrip("/")
    if t == "/" + w:
        return "/"
    if t.endswith("/" + w):
        return t[: len(t) - len(w)]
    return None


def match_topics(bag_topics, wanted, namespace: str | None = None) -> TopicMatch:
    """Map each wanted relative topic name to the bag's topic (see the module docstring).

    Absolute wanted names (e.g. `/clock`) match only themselves, with or without the leading
    slash in the bag, never under a namespace (ROS resolves them so)."""
    bag_topics = list(dict.fromkeys(bag_topics))
    wanted = list(dict.fromkeys(wanted))
    fixed = {w: None for w in wanted if w.startswith("/")}
    for w in fixed:
        for t in bag_topics:
            if t == w or "/" + t.lstrip("/") == w:
                fixed[w] = t
                break
    rel = [w for w in wanted if not w.startswith("/")]
    if namespace is not None:
        ns = normalize_namespace(namespace)
    else:
        cover: dict[str, set] = {}
        for w in rel:
            for t in bag_topics:
                p = _prefix_of(t, w)
                if p is not None:
                    cover.setdefault(p, set()).add(w)
        if not cover:
            ns = "/"
        else:
            best = max(len(s) for s in cover.values())
            cands = sorted((p for p, s in cover.items() if len(s) == best), key=lambda p: (p.count("/"), p))
            # a longer prefix that covers exactly what a shorter one does is a sub-topic
            # (load/joint_states), not a namespace
            if len(cands) > 1 and cands[0].count("/") == cands[1].count("/"):
                raise TopicNameError(f"bag topics fit several namespaces ({', '.join(cands)}), each with "
                                     f"{best} of the wanted topics; pass the namespace explicitly")
            ns = cands[0]
    topics, missing = {}, []
    for w in rel:
        want_abs = ns + w
        hit = next((t for t in bag_topics if ("/" + t.lstrip("/")) == want_abs), None)
        if hit is None:
            missing.append(w)
        else:
            topics[w] = hit
    for w, t in fixed.items():
        if t is None:
            missing.append(w)
        else:
            topics[w] = t
    used = set(topics.values())
    return TopicMatch(ns, topics, tuple(missing), tuple(t for t in bag_topics if t not in used))
