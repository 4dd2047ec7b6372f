"""Identification of a flexible-joint robot from its own bags (seed Appendix B, spec 01 §8).

Where each step lives (ROS-free; bag reading and the command are flexjoint_ilc.identify):

| spec 01 | what | module |
|---|---|---|
| §8.1 | posture per joint (F26), default plans per robot | ``procedure.py`` |
| §8.2(a), §8.4 1-2, §8.5 | excitation plans: chirp, constant-velocity legs, ramp + step | ``excitation.py`` |
| §8.2(b), §8.3 | FRF G = S_ry / S_ur, Welch, coherence | ``frf.py`` |
| §8.2(c)-(e) | (B.1) start, bounded fit (B.2), intervals | ``twomass_fit.py`` |
| §8.4, §8.5 | static map (B.5-B.11), sigma_0 (B.12-B.16) | ``friction_fit.py`` |
| – | refusals (no excitation, clipped torque, low coherence) | ``checks.py`` |
| – | identified robot YAML in the project schema | ``robot_yaml.py`` |
| §2.6-2.7, §3.3 | the model formulas fitted (imported, not copied) | ``models.py`` |
"""
