"""Seed ch. 7 on the six-joint arm in process (flexjoint_control.ch7; spec 05 B.12.1, C.3; issue 14
acceptance 1-5 on TCP-1, seed 0). The full set (three seeds, translated paths, saturation and
projection, acceptance 6-7) is `repro_ch7`, whose asserted output is docs/results/ch7.md.

Items that do not hold with the spec's design are strict xfails: they document the shortfall (the
measured values are in the result file) and turn red the day they start to hold."""
import numpy as np
import pytest

from flexjoint_control import ch7 as C

pytestmark = pytest.mark.slow


# ------------------------------------------------------------------------ metric helpers
def test_band_rms_is_parseval_and_the_spectrum_reads_amplitudes():
    Ts = 1e-3
    t = np.arange(4500) * Ts
    x = (0.3 + 2.0 * np.sin(2 * np.pi * (4 / 4.5) * t) + 0.5 * np.sin(2 * np.pi * (20 / 4.5) * t))[:, None]
    np.testing.assert_allclose(C.band_rms(x, Ts, 1e9), np.sqrt(np.mean(x ** 2, axis=0)), rtol=1e-12)
    np.testing.assert_allclose(C.band_rms(x, Ts, 2.0), np.sqrt(0.3 ** 2 + 2.0 ** 2 / 2), rtol=1e-9)
    f, A = C.amplitude_spectrum(x, Ts)
    np.testing.assert_allclose(A[[0, 4, 20], 0], [0.3, 2.0, 0.5], rtol=1e-9)


def test_saturation_episodes_and_recovery():
    sat = np.zeros(1000, dtype=bool)
    sat[100:120] = sat[140:150] = sat[800:810] = True
    assert C.saturation_episodes(sat, 1e-3, 0.05) == [(100, 149), (800, 809)]
    t = np.arange(1000) * 1e-3
    e0 = np.sin(2 * np.pi * t)[:, None]
    e1 = e0.copy()
    e1[150:700, 0] += 0.5 * np.exp(-(t[150:700] - 0.15) / 0.05)       # decays well within 0.5 s
    mk = lambda e, s: {"t": t, "N": np.ones(1), "log": {"e": e, "sat": s[:, None]}}    # noqa: E731
    rec = C.recovery(mk(e1, sat), mk(e0, np.zeros_like(sat)), window=(0.0, 1.0))
    assert [r["evaluated"] for r in rec] == [True, False]               # the 2nd ends < 0.5 s before the end
    assert rec[0]["holds"] and rec[0]["ratio"] < 0.1


# ------------------------------------------------------------------------------ the arm
@pytest.fixture(scope="module")
def ctx():
    return C.Ch7Context()


@pytest.fixture(scope="module")
def tcp1(ctx):
    runs = {"PID": C.Ch7Runner(C.Ch7Setup("none"), ctx).run()}
    for kind, lab in (("dob", "DOB"), ("arc", "ARC")):
        for mode in ("fade", "hold"):
            runs[f"{lab} {mode}"] = C.Ch7Runner(C.Ch7Setup(kind, rejection_overrides={"gate_mode": mode}), ctx).run()
    return {k: (v, C.metrics(v)) for k, v in runs.items()}


def test_feedforward_is_b12_1(ctx):
    """q_md = N(q_ld + K^-1 tau_ld) from the nominal RNEA; tau_ln + tau_nl = tau_ff; the rates are
    the derivatives of the positions; the nominal model carries the C.3 mismatch."""
    ff, nom = ctx.ff, ctx.nom
    np.testing.assert_allclose(ff.q_md, nom.N * (ff.q_ld + ff.tau_ld / nom.kj), rtol=1e-14)
    np.testing.assert_allclose(ff.tau_ln + ff.tau_nl, ff.tau_ff, atol=1e-12)
    Ts = ctx.path.Ts
    np.testing.assert_allclose(np.gradient(ff.q_md, Ts, axis=0)[2:-2], ff.dq_md[2:-2],
                               atol=1e-3 * np.abs(ff.dq_md).max())
    assert ctx.cfg_nom.payload.mass == pytest.approx(0.8 * ctx.cfg.payload.mass)
    assert ctx.cfg_nom.friction_set == "without_payload" and ctx.cfg.friction_set == "with_payload"
    k = 100                                                            # at rest: tau_ld = G(q) of the nominal model
    np.testing.assert_allclose(ff.tau_ld[k], ctx.robot_nom.G(ff.q_ld[k]), atol=1e-9)


def test_every_run_tracks_and_the_estimates_stay_bounded(tcp1):
    for lab, (r, m) in tcp1.items():
        assert np.all(np.isfinite(r["log"]["u"])), lab
        assert m["tcp_rms"] < 2e-3, lab                                  # millimetre-level everywhere
        if lab.startswith("ARC"):
            assert np.all(r["log"]["d_hat"] <= r["d_max"] + 1e-12) and np.all(r["log"]["d_hat"] >= r["d_min"] - 1e-12)


def test_item5_dob_and_arc_within_30_percent(tcp1):
    for mode in ("fade", "hold"):
        ratio = tcp1[f"DOB {mode}"][1]["motor_rms"] / tcp1[f"ARC {mode}"][1]["motor_rms"]
        print(f"\nDOB/ARC motor RMS ({mode}):", np.round(ratio, 2))
        assert np.all(np.abs(ratio - 1.0) <= 0.30)


def _cuts(tcp1, lab, key):
    return 100 * (1 - tcp1[lab][1][key] / tcp1["PID"][1][key])


SPEC_SHORTFALL = "does not hold on this plant; measured in docs/results/ch7.md (acceptance tables)"


@pytest.mark.xfail(strict=True, reason=SPEC_SHORTFALL)
@pytest.mark.parametrize("mode", ["fade", "hold"])
def test_item1_motor_error_cut_on_every_joint(tcp1, mode):
    for lab in (f"DOB {mode}", f"ARC {mode}"):
        rms, mx = _cuts(tcp1, lab, "motor_rms"), _cuts(tcp1, lab, "motor_max")
        print(f"\n{lab}: RMS cut {np.round(rms)} %, max cut {np.round(mx)} %")
        assert np.all(rms > 0) and np.all(mx > 0) and np.all(rms[:3] >= 50)


@pytest.mark.xfail(strict=True, reason=SPEC_SHORTFALL)
@pytest.mark.parametrize("mode", ["fade", "hold"])
def test_item2_tcp_error_cut(tcp1, mode):
    for lab in (f"DOB {mode}", f"ARC {mode}"):
        assert _cuts(tcp1, lab, "tcp_rms") >= 30 and _cuts(tcp1, lab, "tcp_max") > 0


@pytest.mark.xfail(strict=True, reason=SPEC_SHORTFALL)
@pytest.mark.parametrize("mode", ["fade", "hold"])
def test_item3_low_frequency_content_cut(tcp1, mode):
    for lab in (f"DOB {mode}", f"ARC {mode}"):
        assert np.all(_cuts(tcp1, lab, "band_rms") >= 50)


@pytest.mark.xfail(strict=True, reason=SPEC_SHORTFALL)
@pytest.mark.parametrize("mode", ["fade", "hold"])
def test_item4_compensation_torque_tracks_the_pid_torque(tcp1, mode):
    for lab in (f"DOB {mode}", f"ARC {mode}"):
        corr = C.torque_match(tcp1[lab][0], tcp1["PID"][0])["corr"]
        assert np.all(corr[:3] >= 0.8)


def test_hold_beats_fade_where_the_gate_hands_the_load_back(tcp1):
    """The literal gate (fade) drops the estimate at every stop, so the PID integrator takes the
    gravity mismatch over in a step: on J3 and J5 (largest gravity mismatch relative to their
    torque) the error grows against the PID. gate_mode hold keeps the estimate applied."""
    for kind in ("DOB", "ARC"):
        fade, hold = tcp1[f"{kind} fade"][1]["motor_rms"], tcp1[f"{kind} hold"][1]["motor_rms"]
        pid = tcp1["PID"][1]["motor_rms"]
        assert np.all(fade[[2, 4]] > 1.5 * pid[[2, 4]])
        assert np.all(hold[[2, 4]] < 0.6 * fade[[2, 4]])


def test_without_stick_slip_the_seed_orderings_hold():
    """Diagnostic: on a friction-free plant with the gate off (nothing sticks, so nothing needs
    gating) DOB and ARC cut the J1-J3 motor RMS error by >= 50 % and their torque tracks the
    PID-only torque (correlation >= 0.8 on J1-J3): the inner loops do on the arm what C.3 expects."""
    ctx = C.Ch7Context(plant_overrides={"friction": {"enabled": False}})
    pid = C.Ch7Runner(C.Ch7Setup("none"), ctx).run()
    mp = C.metrics(pid)["motor_rms"]
    for kind in ("dob", "arc"):
        r = C.Ch7Runner(C.Ch7Setup(kind, rejection_overrides={"gate_v_off": 0.0, "gate_v_on": 0.0}), ctx).run()
        cut = 100 * (1 - C.metrics(r)["motor_rms"] / mp)
        corr = C.torque_match(r, pid)["corr"]
        print(f"\n{kind}, friction-free, gate off: RMS cut {np.round(cut)} %, corr {np.round(corr, 3)}")
        assert np.all(cut[:3] >= 50)
        assert np.all(corr[:3] >= 0.8)


def test_committed_result_file_acceptance_follows_from_its_numbers():
    """docs/results/ch7.json: every acceptance row (measured text and verdict) is what
    repro_ch7.acceptance computes from the file's own numbers, so no verdict can be edited by hand."""
    from flexjoint_control import repro_ch7 as R
    from flexjoint_sim.results import load_result
    doc = load_result("ch7")
    data = doc["data"]
    for p in data["paths"].values():
        for lab, run in p["runs"].items():
            p["runs"][lab] = {k: np.asarray(v, dtype=float) for k, v in run.items()}
    for lab, d in data["torque"].items():
        data["torque"][lab] = {k: np.asarray(v, dtype=float) for k, v in d.items()}
    for fam in R.FAMILIES:
        assert R.acceptance(data, fam) == data["acceptance"][fam]
