"""Offline replay of an arm bag through the ch. 5 estimator (`replay offline BAG --robot fanuc_m16ib`).

Reads joint_states + ee/imu (arm/bag.py: joints by name, rate from the stamps), runs the chosen
settings of spec 04 §11.5 over the record and writes one CSV row per sample and setting: the six
load-side joint angles, velocities and accelerations, their variances and the TCP position /
velocity / acceleration of the estimate (stage D). KKF-OnlineFix needs pre-tuned Q, R: from
--covariances (a JSON written by an earlier replay's Offline EM) or, by default, fitted by EM on
this record's online signals (then labelled so: not a causal result).
"""
from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np

from .bag import read_arm_bag
from .em import JointCov
from .estimator import ArmSettings, estimate, fit_covariances
from .model import ArmKinematics, StageANominal

__all__ = ["replay_arm", "write_arm_csv", "MODES_ALL"]

MODES_ALL = ("offline", "online", "online_fix")


def _covs_from_json(path) -> list:
    d = json.loads(Path(path).read_text())
    try:
        return [JointCov(np.zeros(len(c["Q"])), np.eye(len(c["Q"])) * 1e-8, np.array(c["Q"], float), float(c["R"]))
                for c in d["covariances"]]
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: not a covariance file written by replay offline --robot fanuc_m16ib ({e})") from None


def replay_arm(bag, modes=MODES_ALL, covariances=None, config=None, ns: str = "", sensor_config: str = "accel",
               em_max_iter: int = 200):
    """{mode: ArmEstimate} plus the record and timings (em_max_iter: the EM cap of Offline and of
    the pre-tuning fit)."""
    from .model import load_config
    cfg = config if config is not None else load_config()
    kin, nom = ArmKinematics(cfg), StageANominal.from_config(cfg)
    t = time.perf_counter()
    b = read_arm_bag(bag, cfg.joint_names, nom.N, ns, allow_gaps=True)
    read_s = time.perf_counter() - t
    if b.lost and "offline" in modes:
        raise ValueError(f"{bag}: joint_states lost {b.lost} samples in {b.gaps} gaps; mode offline (RTS smoother "
                         "+ EM over the whole record) needs every sample. Modes online and online_fix predict "
                         "across the gaps: --modes online,online_fix")
    t = time.perf_counter()
    out, notes = {}, {}
    covs = _covs_from_json(covariances) if covariances else None
    if b.lost:
        notes["gaps"] = (f"{b.lost} samples lost in {b.gaps} gaps: predicted across (the live path, "
                         "arm.stream.ArmStream); no row for a lost sample")
    for mode in modes:
        s = ArmSettings(mode=mode, sensor_config=sensor_config, dt=b.dt, em_max_iter=em_max_iter)
        if mode != "offline":
            if covs is None:
                rec, what = (b.record, "this record's") if not b.lost else (_longest_run(b),
                                                                            "the longest gap-free run's")
                covs = fit_covariances(rec, ArmSettings(mode="online", sensor_config=sensor_config, dt=b.dt,
                                                        em_max_iter=em_max_iter), nom, kin)
                notes["covariances"] = f"EM on {what} online signals (not causal)"
            s = s.replace(covariances=covs)
        out[mode] = estimate(b.record, s, nom, kin) if not b.lost else _estimate_across_gaps(b, s, nom, kin)
    return {"estimates": out, "bag": b, "kin": kin, "read_s": read_s, "estimate_s": time.perf_counter() - t,
            "notes": notes}


def _longest_run(b):
    """The longest gap-free stretch of the bag's record (for the pre-tuning fit)."""
    from .estimator import ArmRecord
    br = np.flatnonzero(np.diff(b.t_ns) > 1.5 * b.dt * 1e9) + 1
    edges = np.r_[0, br, len(b.t_ns)]
    i = int(np.argmax(np.diff(edges)))
    sl = slice(edges[i], edges[i + 1])
    r = b.record
    return ArmRecord(r.q_m[sl], r.dq_m[sl], r.tau_m[sl], None, r.f_a[sl], r.omega_g[sl])


def _estimate_across_gaps(b, s, nom, kin):
    """A record with lost samples through the live path (ArmStream at the bag's sample time), which
    predicts across each gap; one row per sample present."""
    from .estimator import ArmEstimate
    from .stream import ArmStream, ArmStreamSettings
    dt_ns = int(round(b.dt * 1e9))
    st = ArmStream(ArmStreamSettings(s), nom, kin, b.joint_names, dt_ns=dt_ns)
    r, N = b.record, nom.N
    outs = []
    for k, t in enumerate(b.t_ns):
        st.imu(int(t), r.omega_g[k], r.f_a[k])
        outs += st.joint_state(int(t), b.joint_names, r.q_m[k] / N, r.dq_m[k] / N, r.tau_m[k])
    if len(outs) != len(b.t_ns):
        raise ValueError(f"the live path estimated {len(outs)} of {len(b.t_ns)} samples: "
                         + "; ".join(sorted({e[2] for e in st.events if e[1] == 'error'}))[:500])
    f = {k: np.array([getattr(o, k) for o in outs]) for k in ("q", "dq", "ddq", "var_q", "var_dq")}
    return ArmEstimate(f["q"], f["dq"], f["ddq"], f["var_q"], f["var_dq"], [], {"lost": st.counts["lost"]})


def write_arm_csv(path, res) -> Path:
    b, kin = res["bag"], res["kin"]
    names = b.joint_names
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_ns", "setting"] + [f"{j}/{f}" for f in ("q", "dq", "ddq", "var_q") for j in names]
                   + [f"tcp_{f}{a}" for f in ("p", "v", "a") for a in "xyz"])
        for mode, e in res["estimates"].items():
            ddq = np.where(np.isfinite(e.ddq), e.ddq, 0.0)
            P, V, A = kin.tcp_series(e.q, e.dq, ddq)
            for k in range(len(b.t_ns)):
                row = np.r_[e.q[k], e.dq[k], e.ddq[k], e.var_q[k], P[k], V[k], A[k]]
                w.writerow([int(b.t_ns[k]), mode] + [repr(float(x)) for x in row])
    return path


def cmd_offline(a) -> int:
    modes = tuple(m.strip() for m in (a.modes or ",".join(MODES_ALL)).split(",") if m.strip())
    bad = set(modes) - set(MODES_ALL)
    if bad:
        raise ValueError(f"--modes: unknown {sorted(bad)}; choose from {MODES_ALL}")
    bag = Path(a.bag)
    res = replay_arm(bag, modes, a.covariances, ns=a.ns)
    T = len(res["bag"].t_ns)
    dur = T * res["bag"].dt
    wall = res["read_s"] + res["estimate_s"]
    print(f"arm replay offline {bag.name}: {T} samples ({dur:.3f} s at {1 / res['bag'].dt:.0f} Hz), "
          f"{', '.join(modes)} in {wall:.2f} s ({dur / wall:.1f}x real time; read {res['read_s']:.3f} s)")
    for k, v in res["notes"].items():
        print(f"  {k}: {v}")
    csv_path = None if a.no_csv else (Path(a.csv) if a.csv else bag.with_name(bag.name + "_arm_estimates.csv"))
    if csv_path:
        write_arm_csv(csv_path, res)
        print(f"  wrote {csv_path}")
    if "offline" in res["estimates"]:
        cov_path = (csv_path or bag.with_name(bag.name)).with_suffix(".covariances.json")
        covs = [{"Q": c.Q.tolist(), "R": c.R} for c in res["estimates"]["offline"].covs]
        cov_path.write_text(json.dumps({"covariances": covs, "source": str(bag)}, indent=1))
        print(f"  wrote {cov_path} (pre-tuned Q, R for --covariances)")
    return 0
