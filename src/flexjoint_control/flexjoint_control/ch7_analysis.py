"""Closed-loop transfer functions of PID, PID+DOB and PID+ARC per joint (seed ch. 7 §7.3.6, Eqs.
(7.30)-(7.40), Table 7.1; spec 05 B.8, C.4), with python-control.

Each inner loop is written as the equivalent feedback controller H(s) from q_m to tau_m (loop
broken at the plant input, projection inactive, gate open):

    PID       H = C,                                C = K_1 + K_2/s + K_3 s          (7.14b)
    PID+DOB   H = (C + Q P_n^-1) / (1 - Q),         P_n^-1 = J_n s^2 + D_n s          (7.15), (7.16)
    PID+ARC   H = C (J_n s^2 + K_s s + Gamma)/(J_n s^2) + (K_s s + Gamma)(J_n s + D_n)/(J_n s)
                                                                                     (7.21)-(7.26)

and closed around either plant of one joint: the rigid nominal model P_n = 1/(J_n s^2 + D_n s)
(7.9), on which e/d reduces to the closed forms (7.33), (7.36), (7.40), or the two-mass model
P_mu of Eq. (2.31) (flexjoint_control.twomass), at the nominal and at the extreme load inertias.
Outputs: sensitivity S = 1/(1 + H P), the disturbance-to-error map e/d = -P/(1 + H P), margins,
crossover, -3 dB bandwidth of T = 1 - S, peak |S|, closed-loop poles and their smallest damping.
Continuous time (the 1 kHz sampling adds ~0.5 ms delay: 10 degrees of phase at 30 Hz).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .disturbance import arc_matched_gains, q_filter_tf, tau_s_rule
from flexjoint_sim.model.twomass import plant_tf, rigid_equivalent


SETTINGS = ("PID", "PID+DOB", "PID+ARC")


@dataclass(frozen=True)
class JointLoop:
    """One joint's design quantities (motor side)."""

    Jn: float
    Dn: float
    K1: float
    K2: float
    K3: float
    tau_s: float
    ks: float
    gamma: float

    @classmethod
    def from_gains(cls, nom, gains, i: int, q_ratio: float = 1.5, damping: float = 1.0,
                   q_definition: str = "minus3db") -> "JointLoop":
        """B.5 P-PI gains -> standard PID (K_1 = K_i + K_v K_p, K_2 = K_i K_p, K_3 = K_v), tau_s of
        B.6, matched K_s / Gamma of B.7."""
        Jn, Dn = (float(np.asarray(a)[i]) for a in rigid_equivalent(nom))
        kp, kv, ki = (float(np.broadcast_to(np.asarray(getattr(gains, k), float), (nom.n,))[i])
                      for k in ("kp", "kv", "ki"))
        tau_s = float(tau_s_rule(kp, q_ratio, q_definition))
        ks, gamma = (float(x) for x in arc_matched_gains(Jn, tau_s, damping))
        return cls(Jn, Dn, ki + kv * kp, ki * kp, kv, tau_s, ks, gamma)


def _s():
    import control          # python-control (it imports matplotlib.pyplot): here, not at import
    return control.tf("s")


def pid_tf(j: JointLoop):
    s = _s()
    return j.K1 + j.K2 / s + j.K3 * s


def q_tf(j: JointLoop):
    import control          # python-control (it imports matplotlib.pyplot): here, not at import
    return control.tf(*q_filter_tf(j.tau_s))


def controller(j: JointLoop, setting: str):
    """H(s) from q_m to the motor torque (negative feedback), see the module docstring."""
    import control          # python-control (it imports matplotlib.pyplot): here, not at import
    s, C = _s(), pid_tf(j)
    if setting == "PID":
        return C
    if setting == "PID+DOB":
        Q = q_tf(j)
        return control.minreal((C + Q * (j.Jn * s ** 2 + j.Dn * s)) / (1 - Q), verbose=False)
    if setting == "PID+ARC":
        k = j.ks * s + j.gamma
        return control.minreal(C * (j.Jn * s ** 2 + k) / (j.Jn * s ** 2) + k * (j.Jn * s + j.Dn) / (j.Jn * s),
                               verbose=False)
    raise ValueError(f"setting must be one of {SETTINGS}")


def rigid_plant(j: JointLoop):
    import control          # python-control (it imports matplotlib.pyplot): here, not at import
    return control.tf([1.0], [j.Jn, j.Dn, 0.0])


def two_mass_plant(nom, i: int, Jl_scale: float = 1.0):
    """P_mu of joint i (Eq. 2.31a) with the load inertia scaled (workspace inertia variation)."""
    import control          # python-control (it imports matplotlib.pyplot): here, not at import
    from dataclasses import replace
    Jl = np.array(nom.Jl, dtype=float)
    Jl[i] *= Jl_scale
    num, den = plant_tf(replace(nom, Jl=Jl), i, "Pmu")
    return control.tf(num, den)


def closed_form_e_over_d(j: JointLoop, setting: str):
    """Eqs. (7.33), (7.36), (7.40): e/d_l on the nominal plant."""
    s = _s()
    base = -s / (j.Jn * s ** 3 + (j.K3 + j.Dn) * s ** 2 + j.K1 * s + j.K2)
    if setting == "PID":
        return base
    if setting == "PID+DOB":
        return (1 - q_tf(j)) * base
    return base * j.Jn * s ** 2 / (j.Jn * s ** 2 + j.ks * s + j.gamma)


def loop_maps(H, P) -> dict:
    """L = H P, S = 1/(1+L), T = L/(1+L), e/d = -P S (d at the plant input, e = r - q_m)."""
    import control          # python-control (it imports matplotlib.pyplot): here, not at import
    L = control.minreal(H * P, verbose=False)
    S = control.minreal(control.feedback(1, L), verbose=False)
    return {"L": L, "S": S, "T": control.minreal(1 - S, verbose=False),
            "e_d": control.minreal(-P * S, verbose=False)}


def _mag(sys, w) -> np.ndarray:
    return np.atleast_1d(np.abs(np.squeeze(sys(1j * np.asarray(w, float)))))


def loop_numbers(H, P, w=None) -> dict:
    """Margins, crossover, bandwidth, peak |S|, closed-loop poles of one loop."""
    import control          # python-control (it imports matplotlib.pyplot): here, not at import
    m = loop_maps(H, P)
    w = np.logspace(-2, 3.5, 2000) if w is None else w
    gm, pm, _, wpc, wgc, _ = control.stability_margins(m["L"], returnall=False)
    poles = control.poles(m["S"])
    stable = bool(np.all(poles.real < 0))
    zeta = -poles.real / np.maximum(np.abs(poles), 1e-300)
    osc = np.abs(poles.imag) > 1e-9
    Sm = _mag(m["S"], w)
    try:
        bw = float(control.bandwidth(m["T"]))
    except Exception:  # noqa: BLE001 - T with a pole at 0 or not low-pass: no -3 dB bandwidth
        bw = float("nan")
    return {"gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm) and gm > 0 else float("inf"),
            "phase_margin_deg": float(pm), "crossover_rad_s": float(wgc), "phase_crossover_rad_s": float(wpc),
            "bandwidth_rad_s": bw, "peak_S": float(Sm.max()), "peak_S_rad_s": float(w[np.argmax(Sm)]),
            "stable": stable, "min_damping": float(zeta[osc].min()) if osc.any() else 1.0,
            "poles": poles, "maps": m}


def analyse(nom, gains, Jl_scales=(1.0,), q_ratio: float = 1.5, damping: float = 1.0,
            freqs_hz=(0.5, 1.0, 2.0, 5.0)) -> dict:
    """Per joint and setting: numbers on the rigid nominal plant and on the two-mass plant at each
    load-inertia scale (a sequence for every joint, or one row per joint); |e/d| (two-mass, nominal
    inertia) at freqs_hz."""
    out = {}
    w_pts = 2 * np.pi * np.asarray(freqs_hz, float)
    scales_all = np.asarray(Jl_scales, float)
    for i in range(nom.n):
        Jl_scales = tuple(scales_all[i] if scales_all.ndim == 2 else scales_all)
        if 1.0 not in Jl_scales:
            Jl_scales = (1.0,) + Jl_scales
        j = JointLoop.from_gains(nom, gains, i, q_ratio, damping)
        Pr = rigid_plant(j)
        per = {"design": vars(j)}
        for st in SETTINGS:
            H = controller(j, st)
            rig = loop_numbers(H, Pr)
            flex = [loop_numbers(H, two_mass_plant(nom, i, sc)) for sc in Jl_scales]
            nomflex = flex[list(Jl_scales).index(1.0)]
            per[st] = {"rigid": rig, "two_mass": flex, "two_mass_nominal": nomflex, "Jl_scales": Jl_scales,
                       "e_d_at": _mag(nomflex["maps"]["e_d"], w_pts),
                       "stable_all": bool(rig["stable"] and all(f["stable"] for f in flex)),
                       "min_damping_two_mass": float(min(f["min_damping"] for f in flex))}
        out[i] = per
    return out


def bode_data(nom, gains, i: int, w, q_ratio: float = 1.5) -> dict:
    """|S| and |e/d| on the two-mass plant and |e/d| closed form on the nominal plant, per setting."""
    j = JointLoop.from_gains(nom, gains, i, q_ratio)
    P = two_mass_plant(nom, i)
    out = {}
    for st in SETTINGS:
        m = loop_maps(controller(j, st), P)
        out[st] = {"S": _mag(m["S"], w), "e_d": _mag(m["e_d"], w), "e_d_nominal": _mag(closed_form_e_over_d(j, st), w)}
    return out
