"""Identified parameters written into a robot YAML of the project's own schema.

The base YAML (the robot's own: geometry, sensors, limits, what identification does not touch) is
copied and the identified entries replaced; the result is loaded back with the robot's loader
before it is written, so a file that the plant, controller, estimator or trainer would reject is
never produced. Single joint: plant.Jm, Jl, kj, dj, dm, dl and plant.friction (Table 2.1 / B.2
layout). FANUC: drive.motor_inertia, joint_stiffness, joint_damping, motor_damping and the active
friction set (Table B.1 layout); J_l of each joint is posture-dependent and is reported against
[M_l(q)]_ii, not written (spec 01 §8.2 outputs).
"""
from __future__ import annotations

import copy
from pathlib import Path

import yaml

__all__ = ["identified_yaml", "write_identified_yaml", "TWO_MASS_KEYS", "FRICTION_KEYS"]

TWO_MASS_KEYS = ("Jm", "Jl", "kj", "dj", "dm", "dl")
FRICTION_KEYS = ("Fc", "Fs", "vs", "sigma0", "sigma1", "sigma2")
_ARM_DRIVE = {"Jm": "motor_inertia", "kj": "joint_stiffness", "dj": "joint_damping", "dm": "motor_damping"}


def _base_text(robot: str, base_file):
    if base_file is not None:
        return Path(base_file).read_text()
    from importlib import resources
    name = {"single_joint": "single_joint.yaml", "fanuc_m16ib": "fanuc_m16ib.yaml"}[robot]
    return resources.files("flexjoint_sim").joinpath("config", name).read_text()


def identified_yaml(robot: str, joints: dict, base_file=None) -> tuple[dict, list]:
    """(YAML dict, [(key, value, source)]) with the identified values of ``joints`` put in.

    joints: name -> {"two_mass": {Jm, Jl, kj, dj, dm, dl}, "friction": {Fc, Fs, vs, sigma0, sigma2}}
    (any part may be missing: the base value is kept and listed as such).
    """
    d = yaml.safe_load(_base_text(robot, base_file))
    out = copy.deepcopy(d)
    changes = []
    if robot == "single_joint":
        if len(joints) != 1:
            raise ValueError(f"the single-joint robot has one joint, identification results name {sorted(joints)}")
        res = next(iter(joints.values()))
        p = out["plant"]
        for k in TWO_MASS_KEYS:
            if k in res.get("two_mass", {}):
                p[k] = float(res["two_mass"][k])
                changes.append((f"plant.{k}", p[k], "identified"))
        for k in FRICTION_KEYS:
            if k in res.get("friction", {}):
                p["friction"][k] = float(res["friction"][k])
                changes.append((f"plant.friction.{k}", p["friction"][k], "identified"))
        return out, changes
    if robot == "fanuc_m16ib":
        names = list(out["joint_names"])
        drive, fr = out["drive"], out["friction"]
        fset = fr.get("set", "auto")
        if fset == "auto":
            fset = "with_payload" if out.get("payload", {}).get("enabled", True) else "without_payload"
        if drive.get("motor_damping") is None:
            drive["motor_damping"] = [float(v) for v in fr[fset]["sigma2"]]
        for name, res in joints.items():
            i = names.index(name)
            for k, key in _ARM_DRIVE.items():
                if k in res.get("two_mass", {}):
                    drive[key][i] = float(res["two_mass"][k])
                    changes.append((f"drive.{key}[{name}]", drive[key][i], "identified"))
            for k in FRICTION_KEYS:
                if k in res.get("friction", {}):
                    fr[fset][k][i] = float(res["friction"][k])
                    changes.append((f"friction.{fset}.{k}[{name}]", fr[fset][k][i], "identified"))
        return out, changes
    raise ValueError(f"unknown robot {robot!r}")


def write_identified_yaml(path, robot: str, joints: dict, base_file=None, header: str = "") -> list:
    """Write the identified YAML after loading it back with the robot's loader; returns the changes."""
    d, changes = identified_yaml(robot, joints, base_file)
    if robot == "single_joint":
        from ..params import config_from_dict
        config_from_dict(d)
    else:
        from ..fanuc import config_from_dict
        config_from_dict(d)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    body = yaml.safe_dump(d, sort_keys=False, default_flow_style=None)
    path.write_text("\n".join(lines) + ("\n" if lines else "") + body)
    return changes
