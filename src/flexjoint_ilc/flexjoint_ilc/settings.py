"""The ILC settings and learning signals by name (spec 06 §8.3, §5.6), the trainer's tables, and the
arm study's plant variants: in a module light enough for the console_scripts' parsers to take
their choices from (issue 19)."""
from __future__ import annotations

from flexjoint_sim import interfaces as ifc

# learning signal -> the topic it is read from (None: computed from the bag's sensors)
SIGNALS = {"load_encoder": ifc.LOAD_ENCODER, "estimate": ifc.LOAD_ESTIMATE, "smoother": None}
# setting -> (reference stage side, torque stage model)
SETTINGS = {
    "RefILC(L)": ("L", None),
    "TrqILC(L)": (None, "Plu"),
    "TrqILC(M)": (None, "Pmu"),
    "RefILC(L)+TrqILC(L)": ("L", "Plu"),
    "RefILC(L)+TrqILC(M)": ("L", "Pmu"),
    "RefILC(M)+TrqILC(M)": ("M", "Pmu"),
    "NormOpt(L)": (None, "normopt"),
}
HYBRID = "RefILC(L)+TrqILC(L)"

# --load-friction-velocity: the simulated arm's load friction (spec 01 §3.4): 'motor' = r_l F(v_m), the seed's
# (2.21) and the YAML default; 'load' = the spec's passive option, a second LuGre at the load velocity
FRICTION_PLANTS = {"motor": {}, "load": {"drive": {"load_friction_velocity": "load"}}}
