"""Estimator pipeline (the node's ROS-free per-sample path) and offline bag replay.

Synthetic data from _est_synth (numpy/scipy only); foreign bags are written here with `rosbags`
alone (no project code), sqlite3 storage, absolute topic names and shuffled log times.
"""
import math

import numpy as np
import pytest

from _est_synth import chirp, kinematic_motion, rms, simulate_linear_joint
from _foreign_bag import write_foreign_bag
from flexjoint_estimation.bagreplay import read_estimates_bag, replay_offline
from flexjoint_estimation.dkf import DKF, DKFConfig
from flexjoint_estimation.kkf import KKF, KKFConfig
from flexjoint_estimation.pipeline import EstimatorCore, EstimatorSettings, ModelInfo, deflection_noise

R_A = 0.2
G = 9.81
MODEL = ModelInfo(N=80.0, R_a=R_A, Ts=1e-3,
                  nominal=dict(J_m=5.313e-4, J_l=6.8, k_j=31000.0, d_j=47.0, d_m=1.114e-3, d_l=0.0, N=80.0))
T0 = 5 * 10**9


def feed(core, d, k0=0, k1=None, skip=(), nan_acc=(), names=("joint1",), t_offset=0,
         theta_offset=0.0, cmd=True):
    """Push samples k0..k1 as the node would (joint_states in load-side scale, two IMUs)."""
    out = []
    k1 = len(d["theta_m_s"]) if k1 is None else k1
    for k in range(k0, k1):
        t = T0 + t_offset + k * 1_000_000
        a = d["acc_s"][k] if k not in nan_acc else math.nan
        if "js" not in skip:
            out += core.push("js", t, (names, [d["theta_m_s"][k] / 80.0 + theta_offset], [0.0]))
        if "imu1" not in skip:
            out += core.push("imu1", t, (d["gyro_s"][k], "gyro" not in skip, a * R_A + G))
        if "imu2" not in skip:
            out += core.push("imu2", t, a * R_A - G)
        if cmd and "cmd" not in skip and "u" in d:
            out += core.push("cmd", t, (names, [d["u"][k]]))
    return out


@pytest.fixture(scope="module")
def lin():
    _, u = chirp(T_s=4.0)
    return simulate_linear_joint(u, seed=7)


@pytest.fixture(scope="module")
def kin():
    return kinematic_motion(T_s=6.0, seed=3)


def kkf_default_ref(d, s):
    """The core KKF-AG with the node's default R11 (measured from the same data, start phase)."""
    r11 = deflection_noise(s, MODEL).schedule(d["theta_m_s"] / 80.0, d["gyro_s"],
                                               int(round(s.t_switch_s / MODEL.Ts)))
    return KKF(KKFConfig()).run(d["theta_m_s"], d["acc_s"], d["gyro_s"], R11=r11)


def kinds(core):
    return {k for k, _, _ in core.events}


@pytest.mark.parametrize("flt", ["kkf_ag", "kkf_a", "dkf_ag", "dkf_a"])
def test_pipeline_equals_core_filter(lin, flt):
    settings = EstimatorSettings(filter=flt, adapt_R=True, N_R=500)
    core = EstimatorCore(settings, MODEL)
    est = feed(core, lin)
    assert len(est) == len(lin["u"]) and not core.events
    acc = (lin["acc_s"] * R_A + G + lin["acc_s"] * R_A - G) / (2 * R_A)
    from flexjoint_estimation.adaptation import AdaptationConfig
    ad = AdaptationConfig(N_R=500)
    if flt.startswith("kkf"):
        # kkf_ag: the measured R11 (R11_mode deflection, a floor under Eq. 3.14), from the data alone
        dn = deflection_noise(settings, MODEL)
        r11 = dn.schedule(lin["theta_m_s"] / 80.0, lin["gyro_s"], 1000) if dn is not None else None
        ref = KKF(KKFConfig(use_gyro=flt == "kkf_ag", adaptation=ad)).run(
            lin["theta_m_s"], acc, lin["gyro_s"] if flt == "kkf_ag" else None, record_R=True, R11=r11)
    else:
        ref = DKF(DKFConfig(use_gyro=flt == "dkf_ag", adaptation=ad)).run(
            lin["theta_m_s"], lin["u"], lin["gyro_s"] if flt == "dkf_ag" else None, acc, record_R=True)
    th = np.array([e.theta_l for e in est])
    assert np.max(np.abs(th - ref["theta_l"])) < 1e-12
    assert np.max(np.abs(np.array([e.b_a for e in est]) - ref["b_a"])) < 1e-9
    R = np.array([e.R_diag for e in est])
    want = ref["R_diag"].copy()
    if flt == "kkf_ag":
        # the core reports a new measured R11 on the sample whose push produced it (used from
        # the next sample on, as the estimates above show); run() records it one row later
        ch = np.nonzero(r11[1:] != r11[:-1])[0]
        assert len(ch) >= 1                       # the start phase ends
        want[ch, 0] = np.maximum(want[ch, 0], r11[ch + 1])
    assert np.allclose(R[:-1], want[:-1], rtol=1e-9, atol=0)
    assert all(e.mode == flt for e in est)


def test_nan_sample_is_coasted_and_reported(kin):
    core = EstimatorCore(EstimatorSettings(), MODEL)
    est = feed(core, kin, nan_acc={1000})
    assert len(est) == len(kin["t"])
    assert core.counts == {"nonfinite_sample": 1}
    e = est[1000]
    assert e.coasted and all(np.isfinite([x.theta_l for x in est]))
    clean = feed(EstimatorCore(EstimatorSettings(), MODEL), kin)
    diff = np.array([x.theta_l for x in est]) - np.array([x.theta_l for x in clean])
    assert np.all(diff[:1000] == 0.0) and np.abs(diff[1000]) > 0     # the coasted sample differs
    assert np.max(np.abs(diff[3000:])) < 1e-5                        # and its effect dies out


def test_missing_gyro_topic_falls_back_to_kkf_a_and_recovers(kin):
    s = EstimatorSettings(gyro_topic="load/gyro", missing_after_s=0.05, max_wait_s=0.05)
    core = EstimatorCore(s, MODEL)
    est = feed(core, kin, 0, 3000)                  # the gyro topic never publishes
    assert "stream_missing" in kinds(core) and "filter_fallback" in kinds(core)
    assert len(est) == 3000                         # no latency once the stream is known missing
    assert est[-1].mode == "kkf_a" and est[10].mode == "kkf_ag"
    ref = KKF(KKFConfig(use_gyro=False)).run(kin["theta_m_s"][:3000], kin["acc_s"][:3000])
    th = np.array([e.theta_l for e in est])
    assert rms(th[2000:] - kin["theta_l"][2000:3000]) < 2 * rms(ref["theta_l"][2000:] - kin["theta_l"][2000:3000]) + 1e-5
    core.events.clear()
    out = []
    for k in range(3000, len(kin["t"])):            # the gyro comes back on its own topic
        t = T0 + k * 1_000_000
        out += core.push("gyro", t, kin["gyro_s"][k])
        out += feed(core, kin, k, k + 1)
    assert "stream_recovered" in kinds(core) and "filter_restored" in kinds(core)
    assert out[-1].mode == "kkf_ag" and np.isfinite(out[-1].b_v)


def test_accelerometer_stream_lost_gives_torsion_baseline(kin):
    core = EstimatorCore(EstimatorSettings(missing_after_s=0.02, max_wait_s=0.02), MODEL)
    feed(core, kin, 0, 1000)
    est = feed(core, kin, 1000, 1500, skip=("imu2",))
    modes = [e.mode for e in est]
    assert modes[-1] == "torsion" and "stream_missing" in kinds(core)
    assert est[-1].theta_l == pytest.approx(kin["theta_m_s"][1499] / 80.0)
    est = feed(core, kin, 1500, 2500)
    assert est[-1].mode == "kkf_ag"


def test_dkf_without_torque_uses_the_kkf(lin):
    core = EstimatorCore(EstimatorSettings(filter="dkf_ag", missing_after_s=0.02, max_wait_s=0.02), MODEL)
    feed(core, lin, 0, 1000)
    est = feed(core, lin, 1000, 2000, skip=("cmd",))
    assert est[-1].mode == "kkf_ag" and len(est) == 1000
    assert abs(est[-1].theta_l - lin["theta_l"][1999]) < 2e-3
    est = feed(core, lin, 2000, 2500)
    assert est[-1].mode == "dkf_ag" and "filter_restored" in kinds(core)


def test_time_backwards_and_plant_reset_reinitialise(kin):
    core = EstimatorCore(EstimatorSettings(), MODEL)
    feed(core, kin, 0, 2000)
    est = feed(core, kin, 0, 10, t_offset=-3 * 10**9)           # restarted source: 3 s back
    assert "time_backwards" in kinds(core) and len(est) == 10
    assert abs(est[0].theta_l - kin["theta_m_s"][0] / 80) < 1e-9   # re-initialised at rest
    core.events.clear()
    # time runs on right after the restart's last sample (a stamp gap beyond time_jump_s would
    # be a jump forward in time, test/faults), and the encoder jumps
    est = feed(core, kin, 2000, 2100, theta_offset=-0.3, t_offset=-5 * 10**9 + 10**7)
    assert "state_jump" in kinds(core)                           # encoder jumped, time ran on
    assert abs(est[-1].theta_l - (kin["theta_m_s"][2099] / 80 - 0.3)) < 0.02


def test_wrong_joint_name_and_late_samples(kin):
    core = EstimatorCore(EstimatorSettings(), MODEL)
    est = feed(core, kin, 0, 10, names=("elbow",))
    assert est == [] and core.counts["bad_joint_names"] == 10
    est = []
    for k in range(10, 20):                                       # picked by name
        t = T0 + k * 1_000_000
        a = kin["acc_s"][k]
        est += core.push("js", t, (("shoulder", "joint1"), [0.3, kin["theta_m_s"][k] / 80.0], [0.0, 0.0]))
        est += core.push("imu1", t, (kin["gyro_s"][k], True, a * R_A + G))
        est += core.push("imu2", t, a * R_A - G)
    assert len(est) == 10 and core.counts.get("bad_joint_names") == 10
    feed(core, kin, 15, 16)                                       # a duplicate, already processed
    assert core.counts["late_sample"] >= 1


def test_settings_from_mapping_validates():
    s = EstimatorSettings.from_mapping({"filter": "dkf_a", "N_R": 5000, "adapt_R": "true",
                                        "Q": [1e-4, 1e-2], "debug_every": 1.0})
    assert s.N_R == 5000.0 and s.adapt_R is True and s.Q == "0.0001,0.01" and s.debug_every == 1
    with pytest.raises(ValueError, match="unknown estimator parameter"):
        EstimatorSettings.from_mapping({"filtre": "kkf_ag"})
    with pytest.raises(ValueError, match="filter must be"):
        EstimatorSettings.from_mapping({"filter": "ekf"})
    with pytest.raises(ValueError, match="nominal_scale"):
        EstimatorSettings.from_mapping({"nominal_scale": "Jl=-1"})


def test_nominal_scale_changes_only_the_dkf_model(lin):
    a = EstimatorCore(EstimatorSettings(filter="dkf_ag"), MODEL)
    from flexjoint_estimation.pipeline import build_filter
    s = EstimatorSettings(filter="dkf_ag", nominal_scale="Jl=1.2,kj=1.2")
    f = build_filter("dkf_ag", s, ModelInfo(80.0, R_A, 1e-3, dict(MODEL.nominal, J_l=6.8 * 1.2,
                                                                    k_j=31000.0 * 1.2)))
    assert f.cfg.J_l == pytest.approx(8.16) and f.cfg.k_j == pytest.approx(37200.0)
    assert a._filter("dkf_ag").cfg.J_l == pytest.approx(6.8)


# ------------------------------------------------------------------ bags written by another tool
@pytest.mark.parametrize("flt", ["kkf_ag", "dkf_ag"])
def test_foreign_bag_replays_offline_like_the_core(tmp_path, lin, flt):
    lin = {k: (v[:2000] if isinstance(v, np.ndarray) else v) for k, v in lin.items()}
    bag = write_foreign_bag(tmp_path / "foreign", lin)
    s = EstimatorSettings(filter=flt, debug_every=1)
    res = replay_offline(bag, s, out_bag=tmp_path / "out", out_csv=tmp_path / "out.csv", model=MODEL)
    acc = lin["acc_s"]
    ref = (kkf_default_ref(lin, s) if flt == "kkf_ag" else
           DKF(DKFConfig()).run(lin["theta_m_s"], lin["u"], lin["gyro_s"], acc))
    th = np.array([e.theta_l for e in res.estimates])
    assert len(th) == len(lin["u"]) and not res.counts
    assert np.max(np.abs(th - ref["theta_l"])) < 1e-9
    back = read_estimates_bag(tmp_path / "out")
    assert np.array_equal(back["theta_l"], th)
    lines = (tmp_path / "out.csv").read_text().splitlines()
    assert len(lines) == len(th) + 1 and "load_encoder" in lines[0]
    enc = float(lines[-1].split(",")[lines[0].split(",").index("load_encoder")])
    assert enc == pytest.approx(lin["theta_l_s"][-1])


def test_namespaced_bag_from_ros2_bag_record_is_resolved(tmp_path, lin):
    """Absolute names under a robot namespace, extra topics (/tf): auto-detected, or --ns."""
    lin = {k: (v[:600] if isinstance(v, np.ndarray) else v) for k, v in lin.items()}
    plain = replay_offline(write_foreign_bag(tmp_path / "plain", lin, storage="mcap"), model=MODEL)
    bag = write_foreign_bag(tmp_path / "ns", lin, storage="mcap", ns="my_robot")
    for ns in ("", "/my_robot"):
        res = replay_offline(bag, model=MODEL, ns=ns)
        assert np.array_equal(res.table["theta_l"], plain.table["theta_l"]) and len(res.table["t_ns"]) == 600
    from flexjoint_estimation.bagreplay import resolve_namespace
    assert resolve_namespace(["/joint_states", "/arm_b/joint_states"]) == ""      # unprefixed wins
    with pytest.raises(ValueError, match="several namespaces"):
        resolve_namespace(["/arm_a/joint_states", "/arm_b/joint_states", "/tf"])


def test_bad_bags_are_refused_clearly(tmp_path, lin):
    with pytest.raises(ValueError, match="does not exist"):
        replay_offline(tmp_path / "nope")
    bag = write_foreign_bag(tmp_path / "b", {k: v[:10] if hasattr(v, "__len__") else v for k, v in lin.items()},
                            storage="mcap", shuffle=False)
    (bag / next(p.name for p in bag.iterdir() if p.suffix == ".mcap")).write_bytes(b"garbage")
    with pytest.raises(ValueError, match="cannot read bag"):
        replay_offline(bag)


def test_reset_keeps_the_sensor_biases_and_the_measured_R11(kin):
    """A reset (the ILC campaign's, every iteration) re-initialises the joint's state from the
    encoder but starts the biases from their last estimates: a plant reset moves the joint, not
    the sensors' biases."""
    core = EstimatorCore(EstimatorSettings(), MODEL)
    est = feed(core, kin)
    b_a, b_v, r11 = est[-1].b_a, est[-1].b_v, core.defl.value
    assert abs(b_v - kin["b_v"]) < 0.2 * abs(kin["b_v"])
    core.reset_all()
    again = feed(core, kin, 0, 1)[0]
    prior = core.active.kf.M1.diagonal()
    assert core.active.kf._M[4, 4] < 0.01 * prior[4]                 # b_v kept with its small variance
    assert core.defl.value == r11 and again.R_diag[0] == r11         # no start phase needed
    fresh = feed(EstimatorCore(EstimatorSettings(), MODEL), kin, 0, 200)[-1]
    kept = feed(core, kin, 1, 200)[-1]
    # (this record is in motion at the reset, which the re-initialisation takes for rest: part of
    # that velocity error passes into the biases either way) the kept start is the better one
    assert abs(fresh.b_v - b_v) > 2 * abs(kept.b_v - b_v) and abs(fresh.b_a - b_a) > abs(kept.b_a - b_a)


def test_packaged_params_file_lists_every_parameter_with_its_default():
    import pathlib

    import yaml

    import flexjoint_estimation
    path = pathlib.Path(flexjoint_estimation.__file__).parent / "config" / "estimator.yaml"
    y = yaml.safe_load(path.read_text())["estimator"]["ros__parameters"]
    assert EstimatorSettings.from_mapping(y) == EstimatorSettings()
    assert set(y) == set(EstimatorSettings().to_mapping())


def test_reset_is_a_fresh_start_when_priors_are_not_kept(kin):
    s = EstimatorSettings(reset_keeps_priors=False)
    core = EstimatorCore(s, MODEL)
    feed(core, kin)
    core.reset_all()
    again = [e.theta_l for e in feed(core, kin, 0, 500)]
    fresh = [e.theta_l for e in feed(EstimatorCore(s, MODEL), kin, 0, 500)]
    assert again == fresh
