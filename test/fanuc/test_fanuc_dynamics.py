"""Truth plant and nominal decoupled model: V17-V19, V27-V28, energy, F5 resonances, speed."""

import numpy as np
import pytest

from flexjoint_sim import fanuc, lugre, params


def _random_state(cfg, rng):
    n, N = cfg.n, np.array(cfg.drive.N)
    ql = rng.uniform(cfg.limits.q_min, cfg.limits.q_max)
    dql = rng.normal(0, 0.8, n)
    fr = cfg.friction
    return fanuc.FlexState(q_m=N * (ql + rng.normal(0, 2e-3, n)), dq_m=N * dql + rng.normal(0, 3, n),
                           q_l=ql, dq_l=dql, z=rng.uniform(-1, 1, n) * fr.Fs / fr.sigma0,
                           z_l=rng.uniform(-1, 1, n) * fr.Fs / fr.sigma0)


def test_static_hold(cfg):
    for kind in ("flexible", "rigid"):
        arm = fanuc.FlexibleArm(cfg, model=kind, sensors=False)
        tau = arm.gravity_hold_torque()
        for _ in range(300):
            arm.step(tau)
        s = arm.state
        assert np.abs(s.q_l - cfg.q_home).max() < 1e-9, kind
        assert np.abs(s.dq_m).max() < 1e-6, kind


@pytest.mark.parametrize("lfv", ["motor", "load"])
def test_decoupled_reproduces_full_model_V18(lfv):
    """(2.26)+(2.27) are an exact rewrite of (2.24): same accelerations on random states, with
    LuGre friction, TE, a TCP wrench and external disturbances (spec §5.3)."""
    cfg = fanuc.load_config(overrides={"transmission_error": {"enabled": True},
                                       "drive": {"load_friction_velocity": lfv,
                                                 "load_damping": [1.0, 2.0, 0.5, 0.1, 0.1, 0.05],
                                                 "load_coulomb": [0.5, 0.5, 0.2, 0.1, 0.1, 0.1]}})
    arm = fanuc.FlexibleArm(cfg, sensors=False)
    dm = fanuc.decoupled_model(cfg)
    rng = np.random.default_rng(42)
    worst = 0.0
    for _ in range(20):
        s = _random_state(cfg, rng)
        tau, f_ext = rng.normal(0, 2, 6), rng.normal(0, 30, 6)
        d_fm, d_fl = rng.normal(0, 0.2, 6), rng.normal(0, 5, 6)
        full = arm.derivatives(s, tau, f_ext=f_ext, d_m=d_fm, d_l=d_fl)
        d_m, d_l = dm.disturbances(s, f_ext=f_ext, d_ext_m=d_fm, d_ext_l=d_fl)
        x = dm.stack_state(s.q_m, s.dq_m, s.q_l, s.dq_l)
        xd = dm.xdot(x, tau, dm.stack_disturbance(d_m, d_l))
        ref = dm.stack_state(full["dq_m"], full["ddq_m"], full["dq_l"], full["ddq_l"])
        err = np.abs(xd - ref) / (np.abs(ref) + 1.0)
        worst = max(worst, err.max())
    print(f"\nV18 ({lfv}) worst relative mismatch {worst:.2e}")
    assert worst < 1e-9


def test_decoupled_linear_variant_is_2_33(cfg):
    arm = fanuc.FlexibleArm(cfg, model="decoupled_linear", sensors=False)
    dm = fanuc.decoupled_model(cfg)
    rng = np.random.default_rng(0)
    s, tau = _random_state(cfg, rng), rng.normal(size=6)
    out = arm.derivatives(s, tau)
    x = dm.stack_state(s.q_m, s.dq_m, s.q_l, s.dq_l)
    np.testing.assert_allclose(dm.stack_state(out["dq_m"], out["ddq_m"], out["dq_l"], out["ddq_l"]),
                               dm.xdot(x, tau), rtol=1e-12, atol=1e-9)


def test_transfer_functions_equal_state_space_V19(cfg):
    dm = fanuc.decoupled_model(cfg)
    for i in range(6):
        A, Bu, Bd = dm.A_i[i], dm.Bu_i[i], dm.Bd_i[i]
        for f in (0.3, 5.0, 17.0, 80.0):
            s = 2j * np.pi * f
            G = np.linalg.solve(s * np.eye(4) - A, np.hstack([Bu, Bd]))
            P = dm.freqresp(i, f)
            np.testing.assert_allclose([G[0, 0], G[2, 0], G[0, 2], G[2, 2]],
                                       [P["mu"], P["lu"], P["mdl"], P["ldl"]], rtol=1e-9)
            np.testing.assert_allclose(G[:, 1], G[:, 0], rtol=1e-12)   # d_m shares the tau_m channel


def test_resonances_F5(cfg):
    dm = fanuc.decoupled_model(cfg)
    r = dm.resonances()
    print("\nper-joint f_ar approx", dm.f_ar_approx.round(3), "exact", r["f_ar"].round(3))
    print("per-joint f_r  approx", dm.f_r_approx.round(3), "exact", r["f_r"].round(3))
    print("zeta_ar", r["zeta_ar"].round(4), "zeta_r", r["zeta_r"].round(4))
    np.testing.assert_allclose(dm.f_ar_approx, [9, 10, 12, 15, 15, 20], rtol=2e-3)
    np.testing.assert_allclose(r["f_r"], [13.1, 18.6, 19.9, 19.3, 20.2, 27.9], rtol=5e-3)
    assert np.all((r["f_ar"] >= 8.9) & (r["f_ar"] <= 20.1))
    np.testing.assert_allclose(r["zeta_ar"], 0.05, atol=1e-3)   # F6
    np.testing.assert_allclose(dm.Mn, [30.02, 66.89, 20.54, 0.640, 0.806, 0.237], rtol=2e-3)


def test_energy_conservation():
    """Friction, joint damping and load damping off: H = E - tau.q_m is conserved (tau constant)."""
    cfg = fanuc.load_config(overrides={"friction": {"enabled": False}, "drive": {"joint_damping": [0] * 6},
                                       "limits": {"overspeed_trip": False}})
    arm = fanuc.FlexibleArm(cfg, sensors=False)
    rng = np.random.default_rng(0)
    q0 = cfg.q_home + np.array([0.1, -0.2, 0.3, 0.2, 0.3, 0.1])
    arm.reset(q_l=q0, dq_l=rng.normal(0, 0.3, 6))
    s = arm.state
    s.dq_m = s.dq_m + rng.normal(0, 5, 6)
    arm.set_state(s)
    tau = arm.gravity_hold_torque(q0)
    e0 = arm.energy()
    H0 = e0["total"] - tau @ arm.state.q_m
    drift = 0.0
    for _ in range(2000):
        arm.step(tau)
        drift = max(drift, abs(arm.energy()["total"] - tau @ arm.state.q_m - H0))
    exch = e0["kinetic_load"] + e0["kinetic_motor"] + e0["spring"]
    print(f"\nenergy: max |H - H0| over 2 s = {drift:.2e} J (exchanged energy {exch:.3f} J, "
          f"total {e0['total']:.1f} J)")
    assert drift < 1e-5


def test_rigid_limit_V17(cfg):
    """K_J -> inf: the flexible load trajectory approaches the rigid model (2.25)."""
    def run(kind, scale, sub):
        c = fanuc.load_config(overrides={
            "drive": {"joint_stiffness": list(np.array(cfg.drive.KJ) * scale),
                      "joint_damping": list(np.array(cfg.drive.DJ) * np.sqrt(scale))},
            "simulation": {"substeps": sub}})
        arm = fanuc.FlexibleArm(c, model=kind, sensors=False)
        arm.reset(static=False)
        tau0 = arm.gravity_hold_torque()
        out = []
        for k in range(300):
            t = k * 1e-3
            arm.step(tau0 + np.array([1.5, 2, 1, .3, .3, .2]) * np.sin(2 * np.pi * np.array([1.1, .9, 1.3, 2, 1.7, 2.3]) * t))
            out.append(arm.state.q_l)
        return np.array(out)
    qr = run("rigid", 1, 2)
    errs = [np.abs(run("flexible", sc, sub) - qr).max() for sc, sub in ((1, 2), (100, 4), (1000, 10))]
    print("\nV17 max |q_l - q_rigid| for K x 1, 100, 1000:", np.array(errs))
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-4


def test_stick_decays_with_load_velocity_option():
    """With the passive 'load' option a sub-breakaway torque step settles (presliding only)."""
    cfg = fanuc.load_config(overrides={"drive": {"load_friction_velocity": "load"}})
    arm = fanuc.FlexibleArm(cfg, sensors=False)
    tau = arm.gravity_hold_torque()
    tau[0] += 0.5      # < Fs = 0.81
    tau[5] += 0.05     # < Fs = 0.09
    for _ in range(2000):
        arm.step(tau)
    assert np.abs(arm.state.dq_m).max() < 1e-3
    # presliding: the two bristle forces carry the extra torque, (1 - r/N) F_m + (r/N) F_l = tau
    s, rN = arm.state, np.array(cfg.drive.r_l) / np.array(cfg.drive.N)
    F_tot = cfg.friction.sigma0 * ((1 - rN) * s.z + rN * s.z_l)
    np.testing.assert_allclose(F_tot[[0, 5]], [0.5, 0.05], rtol=1e-4)


def test_lugre_helpers_match_single_joint_module(cfg):
    fr = cfg.friction
    rng = np.random.default_rng(2)
    z, v = rng.normal(0, 3e-3, 6), rng.normal(0, 20, 6)
    arm = fanuc.FlexibleArm(cfg, sensors=False)
    wn, F = arm._zstep(fr.sigma0 * z, v)
    for i in range(6):
        fp = params.LuGreParams(fr.Fc[i], fr.Fs[i], fr.vs[i], fr.sigma0[i], fr.sigma1[i], fr.sigma2[i])
        zn = lugre.z_exact_step(z[i], v[i], arm._h, fp)
        assert lugre.z_exact_step(z, v, arm._h, fr)[i] == pytest.approx(zn, rel=1e-12)
        assert wn[i] / fr.sigma0[i] == pytest.approx(zn, rel=1e-12)
        # held bristle force = sigma0 z+ (+ sigma1 dz/h), as lugre.friction_force without sigma2 v
        assert F[i] == pytest.approx(lugre.friction_force(z[i], zn, v[i], arm._h, fp) - fr.sigma2[i] * v[i],
                                     rel=1e-10)
        assert lugre.static_friction(v, fr)[i] == pytest.approx(
            lugre.static_friction(v[i], fp), rel=1e-12)


def test_friction_maps_V27_V28(cfg):
    N = np.array(cfg.drive.N)
    Fw = lugre.static_friction(0.5 * N, cfg.friction_tables["with_payload"])
    Fo = lugre.static_friction(0.5 * N, cfg.friction_tables["without_payload"])
    print("\nV27 F at 0.5 rad/s load scale (with payload):", Fw.round(3), " without:", Fo.round(3))
    np.testing.assert_allclose(Fw, [1.02, 0.74, 0.31, 0.27, 0.10, 0.12], atol=0.006)
    assert np.all(Fw <= [1.5, 1.0, 0.4, 0.3, 0.1, 0.15])
    assert np.all(np.abs(Fw / Fo - 1) < 0.25)                          # V28: same level


def test_brakes_trip_and_saturation(cfg):
    arm = fanuc.FlexibleArm(cfg)
    tau = arm.gravity_hold_torque()
    s = arm.state
    s.z[0] = 0.5 * cfg.friction.Fs[0] / cfg.friction.sigma0[0]   # loaded bristles must not move a locked rotor
    arm.set_state(s)
    arm.set_brakes([True, False, False, False, False, False])
    qm0 = arm.state.q_m[0]
    for _ in range(20):
        m = arm.step(tau + [5, 0, 0, 0, 0, 0])
    assert arm.state.dq_m[0] == 0.0 and arm.state.q_m[0] == qm0 and m.brakes[0]
    arm.release_brakes()
    m = arm.step(tau + [100, 0, 0, 0, 0, 0])
    assert m.saturated[0] and m.tau_m[0] == cfg.limits.tau_max[0]
    for _ in range(400):
        m = arm.step(tau + [20, 0, 0, 0, 0, 0])
        if m.tripped:
            break
    assert m.tripped and m.brakes.all() and np.all(arm.state.dq_m == 0)
    with pytest.raises(ValueError):
        arm.step([np.nan] * 6)
    with pytest.raises(ValueError):
        arm.step([0.0] * 5)


def test_external_wrench_sign(cfg):
    """f_ext is what the robot exerts: pushing down on the environment (-z) lifts the TCP (+z)."""
    arm = fanuc.FlexibleArm(cfg, sensors=False)
    q = cfg.q_home
    tau = arm.gravity_hold_torque()
    base = arm.derivatives(tau_m=tau)["ddq_l"]
    push = arm.derivatives(tau_m=tau, f_ext=[0, 0, -100.0, 0, 0, 0])["ddq_l"]
    J = arm.robot.jacobian(q, "tcp")
    assert (J[:3] @ (push - base))[2] > 0
