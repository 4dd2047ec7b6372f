"""replay_ee: the MD-KKF (seed ch. 4) over an arm bag's ee/imu + vision/tcp, offline.

    replay_ee BAG [--out est.csv] [--ns NS] [--R0=r11,...,r33] [--variant A|B] [--horizon-ms 200]
              [--geometry robot|spec]

Reads the bag (ee/bag.py: IMU grid, vision delay and rate measured from the stamps, R0 from the
first joint_states sample at rest unless --R0), runs the MD-KKF in its compiled whole-record pass
(the same kernels as the per-sample calls) with online gains and the filter settings of spec §8.4
(settings from the robot YAML geometry), and writes one CSV row per IMU step from the filter's
start: real-time TCP position and velocity, orientation (quaternion x y z w), the error-state
variances. Prints what it measured and every vision sample it did not fuse, by reason.
Exit 0 on success, 2 when the bag cannot be used correctly (the reason on stderr).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

COLUMNS = ("t", "px", "py", "pz", "vx", "vy", "vz", "qx", "qy", "qz", "qw", "var_px", "var_py", "var_pz",
           "var_vx", "var_vy", "var_vz", "var_rx", "var_ry", "var_rz")


def _quat(R):
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(R).as_quat()                     # x, y, z, w


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="replay_ee", description=__doc__.split("\n")[0])
    ap.add_argument("bag")
    ap.add_argument("--out", default=None, help="CSV of the estimates (default: print the summary only)")
    ap.add_argument("--ns", default="", help="topic namespace")
    ap.add_argument("--R0", default=None, help="initial orientation, 9 comma-separated row-major values "
                                               "(default: FK of the first joint_states sample)")
    ap.add_argument("--variant", choices=("A", "B"), default="A")
    ap.add_argument("--horizon-ms", type=float, default=200.0, help="oldest vision sample still fused")
    ap.add_argument("--geometry", choices=("robot", "spec"), default="robot",
                    help="lever arm and gravity from the robot YAML, or spec §8.4's Mode K values")
    a = ap.parse_args(argv)
    from .bag import read_ee_bag
    from .model import EESettings
    from .record import run_mdkkf
    t0 = time.perf_counter()
    try:
        R0 = None
        if a.R0 is not None:
            R0 = np.array([float(x) for x in a.R0.split(",")]).reshape(3, 3)
        bag = read_ee_bag(a.bag, ns=a.ns, R0=R0)
        s = _settings(bag, a, EESettings)
        out = run_mdkkf(bag.record, s)
    except (ValueError, OSError) as e:
        print(f"replay_ee: {e}", file=sys.stderr)
        return 2
    rt, rec = out["rt"], bag.record
    k = np.flatnonzero(np.isfinite(rt.p_tcp[:, 0]))
    print(f"replay_ee: {rec.T} IMU samples at {1 / bag.dt:.1f} Hz, {len(rec.pos_stamp)} vision samples, "
          f"measured period {bag.vision_period_s * 1e3:.1f} ms, delay (median log - stamp) "
          f"{bag.vision_delay_s * 1e3:.1f} ms; filter from step {k[0]}")
    not_fused = {n: c for n, c in rt.counts.items() if n != "fused" and c}
    print(f"  vision fused {rt.counts.get('fused', 0)}, not fused {not_fused or 0}, "
          f"stamped outside the record {bag.dropped['outside_record']}; CPU {rt.cpu_s:.3f} s "
          f"({rec.T * bag.dt / max(rt.cpu_s, 1e-9):.0f}x real time), total {time.perf_counter() - t0:.2f} s")
    if a.out:
        q = _quat(rt.R[k])
        t = (bag.t0_ns * 1e-9) + k * bag.dt
        M = np.column_stack([t, rt.p_tcp[k], rt.v_tcp[k], q, rt.P_diag[k]])
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(a.out, M, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.17g")
        print(f"  wrote {a.out} ({len(k)} rows)")
    return 0


def _settings(bag, a, EESettings):
    """Filter settings: geometry and gravity of the robot YAML, the spec's noise defaults, the bag's period."""
    kw = {}
    if a.geometry == "robot":
        from .robot import EEGeometry
        geo = EEGeometry.from_config()
        kw = {"lever_arm": geo.lever_arm, "gravity": geo.gravity}
    return EESettings(Ts=bag.dt, variant=a.variant, horizon_steps=max(1, int(round(a.horizon_ms * 1e-3 / bag.dt))),
                      **kw)


if __name__ == "__main__":
    sys.exit(main())
