"""The model layer: every piece of model knowledge more than one package uses (issue 13).

nominal   NominalJoints (per-joint decoupled two-mass parameters), scaled copies, the one
          ``nominal_scale`` parser, robot_model() for each robot from its YAML.
twomass   Delta(s), transfer functions, state space (Eqs. 2.8-2.12, 2.31-2.33), the rigid
          equivalent (7.9)-(7.10) and the F1/F2 feedforward filters (6.7, 6.8, 8.3).
lti       offline application of (improper) continuous-time filters to records (spec 06 §2.4).
learning  learning_model(): the nominal model and per-joint filters of one ILC update, in one call.
The plant-side models sit beside this package: params (YAML), lugre, linear_model, fanuc.
Estimation, control and ILC import these; nothing here imports them.
"""
