"""Stages A and B of the ch. 5 arm estimator (spec 04 §3-§6, §10) and the self-consistency
tests of §13.4.5, on the project's plant (flexjoint_sim.fanuc.FlexibleArm) and its Pinocchio
model."""
import numpy as np
import pinocchio as pin
import pytest

from flexjoint_estimation import batch
from flexjoint_estimation.arm import estimator as AE
from flexjoint_estimation.arm import stages as S
from flexjoint_estimation.arm.model import ArmKinematics, StageANominal, load_config
from flexjoint_sim.fanuc import FlexibleArm

QUIET = {"sensors": {"imu": {"noise": False}, "compugauge": {"enabled": False}}}
EXACT = {"sensors": {"encoder": {"velocity": "true", "counts_per_rev": 1 << 40}}}


def _merge(*ds):
    out = {}
    for d in ds:
        for k, v in d.items():
            out[k] = _merge(out.get(k, {}), v) if isinstance(v, dict) else v
    return out


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics(load_config())


def _postures(cfg, k=6, seed=0):
    rng = np.random.default_rng(seed)
    return [cfg.q_home + rng.uniform(-0.4, 0.4, cfg.n) for _ in range(k)]


def _run(cfg, T=600, seed=1, amp=0.3, f=2.0):
    """Open-loop run from a static posture: gravity-hold torque + a smooth multi-joint excitation."""
    arm = FlexibleArm(cfg, seed=seed)
    m = arm.reset()
    tau0 = arm.gravity_hold_torque()
    rows = []
    for k in range(T):
        t = k * arm.dt
        rows.append((m.q_m, m.dq_m, m.tau_m, m.imu_accel, m.imu_gyro, m.truth.q_l, m.truth.dq_l, m.truth.ddq_l))
        ramp = min(1.0, t / 0.1)
        m = arm.step(tau0 + ramp * amp * np.sin(2 * np.pi * f * t + np.arange(cfg.n)) * np.array(cfg.limits.tau_max) / 20)
    cols = [np.array(c) for c in zip(*rows)]
    return dict(zip(("q_m", "dq_m", "tau_m", "f_a", "omega_g", "q_l", "dq_l", "ddq_l"), cols))


def test_closed_form_solves_the_constraint(kin):
    """(5.15): A qdd = b to 1e-9 relative at real Jacobians; the null-space part is d's; adding a
    row-space vector to d changes nothing (spec §5.5)."""
    rng = np.random.default_rng(2)
    for q in _postures(kin.cfg):
        J, _, _ = kin.sensor(q, np.zeros(6))
        A = J[:3]
        assert np.linalg.svd(A, compute_uv=False)[-1] > S.DLS_SIGMA0      # no damping here
        b, d = rng.standard_normal(3) * 5, rng.standard_normal(6) * 3
        x = S.idk_accel(A, b, d)
        assert np.linalg.norm(A @ x - b) <= 1e-9 * np.linalg.norm(b)
        Pn = np.eye(6) - np.linalg.pinv(A) @ A
        np.testing.assert_allclose(Pn @ x, Pn @ d, atol=1e-12 * np.abs(d).max())
        np.testing.assert_allclose(S.idk_accel(A, b, d + A.T @ rng.standard_normal(3)), x, rtol=0,
                                   atol=1e-12 * np.abs(x).max())
        # equals the textbook form A^+ b + (I - A^+ A) d of Eq. (5.15)
        Ap = A.T @ np.linalg.inv(A @ A.T)
        np.testing.assert_allclose(x, Ap @ b + (np.eye(6) - Ap @ A) @ d, rtol=0, atol=1e-10 * np.abs(x).max())


def test_damped_near_singularity_stays_bounded(kin):
    A = np.array([[1.0, 0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0, 0], [0, 0, 1e-6, 0, 0, 0]])
    x = S.idk_accel(A, np.array([0.0, 0.0, 1.0]), np.zeros(6))
    assert np.abs(x).max() < 1.0 / S.DLS_LAMBDA_MAX ** 2


def test_static_robot_gives_b_zero(kin):
    """§6.1: the plant's own IMU at rest, in several postures, rotated by R_a(q) plus g_s gives
    b = 0 (a wrong sign or rotation would leave 9.8 or 19.6 m/s^2)."""
    cfg = load_config(overrides=QUIET)
    arm = FlexibleArm(cfg, seed=0)
    for q in _postures(cfg, 5, seed=4):
        m = arm.reset(q_l=q)
        J, jdqd, R = kin.sensor(m.truth.q_l, np.zeros(6))
        b = R @ m.imu_accel + kin.g - jdqd
        assert np.linalg.norm(b) < 1e-9 * 9.8


def test_moving_robot_satisfies_the_acceleration_constraint(kin):
    """(5.14)/(5.16) along a moving plant: at the true joint state, A q''_true = b (J_p q'' +
    J_p' q' equals the sensor's translational acceleration), so the stage-B constraint is the
    plant's physics, not only self-consistent algebra."""
    cfg = load_config(overrides=QUIET)
    d = _run(cfg, T=400)
    worst = 0.0
    for k in range(50, 400, 7):
        J, jdqd, R = kin.sensor(d["q_l"][k], d["dq_l"][k])
        b = R @ d["f_a"][k] + kin.g - jdqd
        worst = max(worst, np.linalg.norm(J[:3] @ d["ddq_l"][k] - b) / max(np.linalg.norm(b), 1e-3))
    assert worst < 1e-9


def test_jdot_qdot_matches_finite_difference(kin):
    """Spec §4.2 unit test: J_p' q' against [J_p(q + h q') - J_p(q - h q')] q' / (2h)."""
    rng = np.random.default_rng(7)
    for q in _postures(kin.cfg, 4, seed=8):
        dq = rng.standard_normal(6)
        _, jdqd, _ = kin.sensor(q, dq)
        h = 1e-6
        Jp = kin.sensor(q + h * dq, np.zeros(6))[0][:3]
        Jm = kin.sensor(q - h * dq, np.zeros(6))[0][:3]
        fd = (Jp - Jm) @ dq / (2 * h)
        assert np.linalg.norm(jdqd - fd) <= 1e-6 * np.linalg.norm(jdqd)


def _sensor_straightforward(kin, q, dq):
    """The five Pinocchio calls of spec 04 §4.2 [Impl] per sample, as a reader would write them."""
    m, d, f, L = kin.model, kin.model.createData(), kin.fs, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    pin.forwardKinematics(m, d, q, dq, np.zeros(kin.n))
    R = pin.updateFramePlacement(m, d, f).rotation.copy()
    jdqd = pin.getFrameClassicalAcceleration(m, d, f, L).linear.copy()
    pin.computeJointJacobians(m, d)
    return pin.getFrameJacobian(m, d, f, L).copy(), jdqd, R


def test_sensor_series_equals_the_per_sample_pinocchio_calls_bit_for_bit(kin):
    """The Pinocchio-per-sample series (ArmKinematics.sensor_series_pinocchio: no
    updateFramePlacement, R_a read from data.oMf after getFrameJacobian) gives every bit the
    straightforward calls give, also when other queries use the same data in between (the held oMf
    element stays live)."""
    rng = np.random.default_rng(11)
    Q = np.array(_postures(kin.cfg, 40, seed=12))
    dQ = rng.standard_normal(Q.shape) * 2.0
    dQ[:3] = 0.0                                                    # at rest too
    ref = [np.array(x) for x in zip(*(_sensor_straightforward(kin, q, v) for q, v in zip(Q, dQ)))]
    for _ in range(2):
        got = kin.sensor_series_pinocchio(Q, dQ)
        for name, a, b in zip(("J", "jdqd", "R"), got, ref):
            assert a.shape == b.shape and np.array_equal(a, b), name
        kin.tcp(Q[5], dQ[5], dQ[6])                                 # other frames' queries in between
        kin.point(Q[7])
        kin.sensor(Q[8], dQ[8])
    J1, j1, R1 = kin.sensor_series_pinocchio(Q[:1], dQ[:1])
    assert np.array_equal(J1[0], ref[0][0]) and np.array_equal(j1[0], ref[1][0]) and np.array_equal(R1[0], ref[2][0])
    J, j, R = kin.sensor_series_pinocchio(Q[:0], dQ[:0])
    assert J.shape == (0, 6, kin.n) and j.shape == (0, 3) and R.shape == (0, 3, 3)


def _pinocchio_series(model, frame, Q, dQ):
    """The sensor quantities by the straightforward per-sample Pinocchio calls, for any model."""
    d, L, out = model.createData(), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, []
    for q, v in zip(Q, dQ):
        pin.forwardKinematics(model, d, q, v, np.zeros(model.nv))
        R = pin.updateFramePlacement(model, d, frame).rotation.copy()
        a = pin.getFrameClassicalAcceleration(model, d, frame, L).linear.copy()
        pin.computeJointJacobians(model, d)
        out.append((pin.getFrameJacobian(model, d, frame, L).copy(), a, R))
    return [np.array(x) for x in zip(*out)]


def _assert_series_close(got, ref):
    for name, a, b in zip(("J", "jdqd", "R"), got, ref):
        assert a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(b)), err_msg=name)


@pytest.mark.skipif(not batch.HAVE_NUMBA, reason="RevoluteChain is the numba path")
def test_batched_sensor_series_equals_pinocchio(kin):
    """The default sensor_series (RevoluteChain, one compiled pass over Pinocchio's own joint
    placements and axes) equals the per-sample Pinocchio calls to 1e-12 of each quantity's scale,
    on random postures and fast motions of the FANUC arm, at rest and for one sample."""
    assert kin.chain is not None and ArmKinematics(kin.cfg, batched=False).chain is None
    rng = np.random.default_rng(21)
    Q = rng.uniform(-np.pi, np.pi, (300, kin.n))
    dQ = rng.standard_normal(Q.shape) * 3.0
    dQ[:3] = 0.0
    ref = _pinocchio_series(kin.model, kin.fs, Q, dQ)
    _assert_series_close(kin.sensor_series(Q, dQ), ref)
    _assert_series_close(kin.sensor_series(Q[:1], dQ[:1]), [r[:1] for r in ref])
    assert kin.sensor_series(Q[:0], dQ[:0])[0].shape == (0, 6, kin.n)


@pytest.mark.skipif(not batch.HAVE_NUMBA, reason="RevoluteChain is the numba path")
def test_a_chain_that_disagrees_with_pinocchio_is_dropped_loudly(monkeypatch):
    """ArmKinematics checks the chain against Pinocchio at its first sensor_series; a disagreement
    (none is known: this is the guard behind the joint-type whitelist) warns and falls back to the
    per-sample Pinocchio path for good, bit for bit."""
    from flexjoint_estimation.arm.model import RevoluteChain
    k = ArmKinematics(load_config())
    monkeypatch.setattr(RevoluteChain, "agrees", lambda self, model, frame_id: False)
    Q, dQ = np.array(_postures(k.cfg, 5, seed=2)), np.ones((5, k.n))
    with pytest.warns(RuntimeWarning, match="fall back to Pinocchio"):
        got = k.sensor_series(Q, dQ)
    assert k.chain is None
    for a, b in zip(got, k.sensor_series_pinocchio(Q, dQ)):
        assert np.array_equal(a, b)


@pytest.mark.skipif(not batch.HAVE_NUMBA, reason="RevoluteChain is the numba path")
def test_revolute_chain_on_a_tree_with_unaligned_axes_and_its_refusals():
    """RevoluteChain reads any Pinocchio tree: a branch the frame is not on leaves zero columns, an
    unaligned axis and a rotated joint placement are Pinocchio's, and a 2-q joint (RUBZ) on another
    branch ahead of the chain shifts the configuration index away from the velocity index. A joint
    on the chain that is not RX/RY/RZ/RevoluteUnaligned makes of() decline (None), so ArmKinematics
    falls back to Pinocchio per sample: prismatic, 2-q, helical with pitch, and a single-joint
    composite (constant unit axis, nq = nv = 1, but an inner placement the closed forms lack)."""
    from flexjoint_estimation.arm.model import RevoluteChain
    rng = np.random.default_rng(3)

    def placement():
        return pin.SE3(pin.exp3(rng.standard_normal(3)), rng.standard_normal(3) * 0.3)

    m = pin.Model()
    m.addJoint(0, pin.JointModelRUBZ(), placement(), "wheel")                  # nq 2, nv 1, first in q
    a = m.addJoint(0, pin.JointModelRevoluteUnaligned(*(rng.standard_normal(3))), placement(), "a")
    b = m.addJoint(a, pin.JointModelRX(), placement(), "b")
    m.addJoint(a, pin.JointModelRY(), placement(), "branch")                   # not on the frame's chain
    c = m.addJoint(b, pin.JointModelRZ(), placement(), "c")
    f = m.addFrame(pin.Frame("sensor", c, placement(), pin.FrameType.OP_FRAME))
    mid = m.addFrame(pin.Frame("mid", b, placement(), pin.FrameType.OP_FRAME))
    assert m.nq == m.nv + 1
    Q = np.array([pin.randomConfiguration(m, -np.pi * np.ones(m.nq), np.pi * np.ones(m.nq)) for _ in range(50)])
    dQ = rng.standard_normal((50, m.nv)) * 2.0
    for frame in (f, mid):
        chain = RevoluteChain.of(m, frame)
        assert chain.agrees(m, frame)
        _assert_series_close(chain.series(Q, dQ), _pinocchio_series(m, frame, Q, dQ))
    assert np.all(chain.series(Q, dQ)[0][:, :, [0, 3, 4]] == 0.0)             # wheel, branch, c: off mid's chain
    with pytest.raises(ValueError, match="expected"):
        chain.series(dQ, dQ)                                                   # velocities passed as q
    comp = pin.JointModelComposite(pin.JointModelRZ(), placement())
    for bad in (pin.JointModelPX(), pin.JointModelRUBZ(), pin.JointModelHX(0.1), comp):
        m2 = pin.Model()
        j = m2.addJoint(m2.addJoint(0, pin.JointModelRZ(), placement(), "r"), bad, placement(), "bad")
        assert RevoluteChain.of(m2, m2.addFrame(pin.Frame("s", j, placement(), pin.FrameType.OP_FRAME))) is None
        assert RevoluteChain.of(m2, m2.addFrame(pin.Frame("t", 1, placement(), pin.FrameType.OP_FRAME))) is not None


def test_det3_of_the_damping_test_equals_lapack():
    """idk_sample's damping test reads a written-out 3 x 3 determinant: it equals np.linalg.det to
    rounding (random and rank-deficient Gram matrices, either sign)."""
    rng = np.random.default_rng(5)
    for k in range(200):
        A = rng.standard_normal((3, 6)) * 10.0 ** rng.uniform(-3, 1)
        if k % 4 == 0:
            A[2] = A[0] + 1e-9 * A[1]                               # near-singular
        for G in (A @ A.T, rng.standard_normal((3, 3))):
            ref = np.linalg.det(G)
            scale = np.prod(np.linalg.norm(G, axis=1))             # Hadamard bound of |det|
            assert abs(S._det3(G) - ref) <= 1e-13 * scale, (k, ref)


def test_cached_filter_designs_equal_scipy_and_stay_unchanged():
    """stages caches the Butterworth and deflection-filter designs: the values scipy designs, a
    writable copy per call (scipy's sosfilt needs one), and a caller's change does not reach the cache."""
    from scipy import signal
    a = S._butter(30.0, 1e-3, 2)
    assert np.array_equal(a, signal.butter(2, 30.0, fs=1e3, output="sos"))
    a[:] = 0.0
    assert np.array_equal(S._butter(30.0, 1e-3, 2), signal.butter(2, 30.0, fs=1e3, output="sos"))
    with pytest.raises(ValueError, match="cut-off"):
        S._butter(600.0, 1e-3, 2)
    assert np.array_equal(S._lfilter_zi1(0.25, -0.5), signal.lfilter_zi([0.25], [1.0, -0.5]))


@pytest.mark.parametrize("k_scale", [1.0, 100.0])
def test_rough_estimate_recovers_load_in_the_noise_free_exact_limit(k_scale):
    """§13.4.5: noise-free sensors, exact nominal parameters (friction off, so (5.3)'s Coulomb +
    viscous model is exact), q^o tracks q_l: its error is a small fraction of the deflection that
    the Motor baseline q_m / N carries, and it vanishes in the rigid limit (K_J x100)."""
    cfg = load_config(overrides=_merge(QUIET, EXACT, {"friction": {"enabled": False}}))
    K = np.array(cfg.drive.KJ)
    cfg = load_config(overrides=_merge(QUIET, EXACT, {"friction": {"enabled": False},
                                                      "drive": {"joint_stiffness": (K * k_scale).tolist()}}))
    d = _run(cfg, T=500, f=1.5)
    nom = StageANominal.from_config(cfg)
    q_o, _ = S.rough_estimate(d["q_m"], d["dq_m"], d["tau_m"], nom, cfg.sim.dt)
    err = np.abs(q_o - d["q_l"])[50:].max(axis=0)
    defl = np.abs(d["q_m"] / nom.N - d["q_l"])[50:].max(axis=0)
    assert (err < 0.05 * defl).all(), (err, defl)
    if k_scale > 1:
        assert err.max() < 2e-6


def test_causal_filters_streaming_equals_batch():
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.standard_normal((300, 4)), axis=0)
    lp = S.LowPass(100.0, 1e-3)
    y = np.array([lp(r) for r in x])
    np.testing.assert_allclose(y, S.lowpass(x, 100.0, 1e-3, zero_phase=False), rtol=0, atol=1e-12)
    nom = StageANominal.from_config()
    tau = rng.standard_normal((300, 6))
    q_m, dq_m = np.cumsum(rng.standard_normal((300, 6)), 0) * 1e-3, rng.standard_normal((300, 6))
    ra = S.RoughEstimator(nom, 1e-3, 50.0)
    live = np.array([ra.step(q_m[k], dq_m[k], tau[k])[0] for k in range(300)])
    batch, _ = S.rough_estimate(q_m, dq_m, tau, nom, 1e-3, None, 50.0, zero_phase=False)
    np.testing.assert_allclose(live, batch, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def noisy_record():
    cfg = load_config()
    d = _run(cfg, T=800, seed=3)
    return AE.ArmRecord(d["q_m"], d["dq_m"], d["tau_m"], None, d["f_a"], d["omega_g"]), d, cfg


@pytest.mark.parametrize("mode,sensor", [("online_fix", "accel"), ("online", "accel"), ("online", "imu"),
                                         ("online_fix", "gyro")])
def test_live_step_equals_batch(noisy_record, kin, mode, sensor):
    rec, _, cfg = noisy_record
    nom = StageANominal.from_config(cfg)
    s = AE.ArmSettings(mode=mode, sensor_config=sensor)
    batch = AE.estimate(rec, s, nom, kin)
    live = AE.ArmEstimator(s, nom, kin)
    out = np.array([live.step(rec.q_m[k], rec.dq_m[k], rec.tau_m[k], None, rec.f_a[k], rec.omega_g[k])[0]
                    for k in range(rec.T)])
    np.testing.assert_allclose(out, batch.q, rtol=0, atol=1e-10)


def test_sensor_variants_are_parameters_of_one_estimator(noisy_record, kin):
    """V0-V4 through the same estimate(); the position variant (V3) satisfies its constraint."""
    rec, d, cfg = noisy_record
    nom = StageANominal.from_config(cfg)
    p_e = np.array([kin.tcp(q, np.zeros(6), np.zeros(6))[0] for q in d["q_l"]])
    rec3 = AE.ArmRecord(rec.q_m, rec.dq_m, rec.tau_m, None, rec.f_a, rec.omega_g, p_e)
    for sc in AE.SENSORS:
        e = AE.estimate(rec3, AE.ArmSettings(mode="offline", sensor_config=sc, em_max_iter=5), nom, kin)
        assert np.isfinite(e.q).all()
        if sc == "position":
            p = np.array([kin.tcp(q, np.zeros(6), np.zeros(6))[0] for q in e.q[::50]])
            assert np.abs(p - p_e[::50]).max() < 1e-9
        if sc in ("accel", "imu"):
            assert np.isfinite(e.ddq).all() and np.isfinite(e.dq).all()


@pytest.mark.parametrize("mode", ["offline", "online_fix"])
def test_e_step_memo_leaves_the_estimate_bit_identical(noisy_record, kin, mode):
    """em_memo (arm.em: covariance steps copied once they cycle) changes no bit of the estimate."""
    rec, _, cfg = noisy_record
    nom = StageANominal.from_config(cfg)
    s = AE.ArmSettings(mode=mode, sensor_config="accel", em_max_iter=8)
    a, b = AE.estimate(rec, s, nom, kin), AE.estimate(rec, s.replace(em_memo=False), nom, kin)
    for k in ("q", "dq", "ddq", "var_q", "var_dq"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    if mode == "offline":
        assert a.info["em"] == b.info["em"]


def test_bad_input_is_refused_with_a_clear_message(noisy_record, kin):
    rec, _, cfg = noisy_record
    nom = StageANominal.from_config(cfg)
    with pytest.raises(ValueError, match="dq_m has shape"):
        AE.ArmRecord(rec.q_m, rec.dq_m[:-1], rec.tau_m)
    with pytest.raises(ValueError, match="needs the accelerometer"):
        AE.estimate(AE.ArmRecord(rec.q_m, rec.dq_m, rec.tau_m), AE.ArmSettings(), nom, kin)
    with pytest.raises(ValueError, match="needs the measured TCP position"):
        AE.estimate(rec, AE.ArmSettings(sensor_config="position"), nom, kin)
    with pytest.raises(ValueError, match="mode must be"):
        AE.ArmSettings(mode="fast")
    bad = AE.ArmRecord(rec.q_m, rec.dq_m, rec.tau_m, None, rec.f_a.copy(), rec.omega_g)
    bad.f_a[100] = np.nan
    with pytest.raises(ValueError, match="finite"):
        AE.estimate(bad, AE.ArmSettings(mode="offline"), nom, kin)
    with pytest.raises(ValueError, match="offline needs the whole record"):
        AE.ArmEstimator(AE.ArmSettings(mode="offline"), nom, kin)


def test_joint4_is_static_in_the_commanded_square():
    from flexjoint_sim import cartesian
    cfg = load_config()
    pl = cartesian.arm_plan(cartesian.ch5_square(), cfg, feedforward="gravity")
    assert np.ptp(pl.q[:, 3]) < 1e-9 and np.ptp(pl.q[:, 1]) > 1e-3


# ---- stage A's LuGre friction option (stage_a_friction 'lugre') ---------------------------------

def test_lugre_friction_is_the_simulators_lugre():
    """The compiled bristle recursion equals flexjoint_sim.lugre's exact step and semi-implicit
    force, with the motor share of Table B.1's set, on a velocity record through reversals and rest."""
    from flexjoint_sim import lugre
    from flexjoint_sim.params import LuGreParams
    nom = StageANominal.from_config()
    dt, T = 1e-3, 1500
    t = np.arange(T) * dt
    v = np.column_stack([np.sin(2 * np.pi * (0.7 + 0.3 * i) * t) * (0.5 + 3 * i) for i in range(6)])
    v[400:700] = 0.0                                     # a stop: the bristles hold their state
    F = S.lugre_friction(v, nom, dt)
    for i in range(6):
        fp = LuGreParams(Fc=nom.Fmc[i], Fs=nom.Fms[i], vs=nom.vs[i], sigma0=nom.sigma0m[i], sigma1=0.0,
                         sigma2=nom.Dm[i])
        z, ref = 0.0, np.empty(T)
        for k in range(T):
            zn = float(lugre.z_exact_step(z, v[k, i], dt, fp))
            ref[k] = float(lugre.friction_force(z, zn, v[k, i], dt, fp))
            z = zn
        np.testing.assert_allclose(F[:, i], ref, rtol=1e-12, atol=1e-12 * nom.Fms[i])
    assert np.all(F[401:700] == F[400]) and np.any(F[400] != 0.0)      # held, not sgn(0) = 0


def test_lugre_stage_a_recovers_the_load_under_friction_where_coulomb_does_not():
    """Noise-free sensors, exact nominal parameters, friction on: (5.3)'s Coulomb term cannot know
    the torque the bristles hold at low speed and reversals, the LuGre reading can. Its error must
    be a small fraction of the Coulomb reading's on every joint (measured: 1e-6 against 2.5e-4 rad)."""
    cfg = load_config(overrides=_merge(QUIET, EXACT))
    d = _run(cfg, T=800, f=1.5, amp=0.05)
    nom = StageANominal.from_config(cfg)
    err = {fr: np.sqrt(np.mean((S.rough_estimate(d["q_m"], d["dq_m"], d["tau_m"], nom, cfg.sim.dt,
                                                 friction=fr)[0] - d["q_l"])[100:] ** 2, axis=0))
           for fr in S.STAGE_A_FRICTION}
    assert np.all(err["lugre"] < 0.05 * err["coulomb"]), err


def test_lugre_stage_a_streaming_equals_batch_and_the_live_engines():
    rng = np.random.default_rng(2)
    nom = StageANominal.from_config()
    tau = rng.standard_normal((300, 6))
    q_m, dq_m = np.cumsum(rng.standard_normal((300, 6)), 0) * 1e-3, rng.standard_normal((300, 6))
    dq_m[100:150] = 0.0
    ra = S.RoughEstimator(nom, 1e-3, 50.0, friction="lugre")
    live = np.array([ra.step(q_m[k], dq_m[k], tau[k])[0] for k in range(300)])
    batch, _ = S.rough_estimate(q_m, dq_m, tau, nom, 1e-3, None, 50.0, zero_phase=False, friction="lugre")
    np.testing.assert_allclose(live, batch, rtol=0, atol=1e-12)
    coul, _ = S.rough_estimate(q_m, dq_m, tau, nom, 1e-3, None, 50.0, zero_phase=False)
    assert np.abs(coul - batch).max() > 1e-6               # the option changes the estimate


def test_lugre_stage_a_options_are_checked(kin):
    s = AE.ArmSettings(mode="online_fix", stage_a_friction="lugre")
    with pytest.raises(ValueError, match="Coulomb stage A only"):
        AE.ArmEstimator(s, StageANominal.from_config(), kin, engine="compiled")
    assert AE.ArmEstimator(s, StageANominal.from_config(), kin).engine == "python"
    with pytest.raises(ValueError, match="stage_a_friction"):
        AE.ArmSettings(stage_a_friction="stribeck")
    from dataclasses import replace
    off = StageANominal.from_config(scale={"friction": 0.0})           # every force parameter x 0
    assert np.all(S.lugre_friction(np.ones((5, 6)), off, 1e-3) == 0.0)
    half = StageANominal.from_config(scale={"friction": 0.5})           # f x the same bristle dynamics
    v = np.sin(np.linspace(0, 6, 400))[:, None] * np.ones((1, 6))
    full = S.lugre_friction(v, StageANominal.from_config(), 1e-3)
    np.testing.assert_allclose(S.lugre_friction(v, half, 1e-3), 0.5 * full,
                               rtol=1e-12, atol=1e-15)
    bare = replace(StageANominal.from_config(), Fms=None)
    with pytest.raises(ValueError, match="LuGre set"):
        S.rough_estimate(np.zeros((5, 6)), np.zeros((5, 6)), np.zeros((5, 6)), bare, 1e-3, friction="lugre")
