"""The trainer's one model-layer call (flexjoint_sim.model.learning) against the nominal-model
forms of the laws the arm trainer uses: the same numbers to the last bit (issue 13, no behaviour
change), for every torque model and both robots, nominal and scaled."""
import numpy as np
import pytest
from scipy import signal

from flexjoint_ilc.laws import (QFilterConfig, apply_QL, f1_inverse, filter_columns, model_following_error,
                                motor_reference, simulate_zoh, torque_correction)
from flexjoint_sim.model.learning import learning_model
from flexjoint_sim.model.nominal import parse_scale, robot_model
from flexjoint_sim.model.twomass import plant_tf


@pytest.mark.parametrize("robot,scale", [("single_joint", ""), ("single_joint", "Jl=1.15, kj=0.85"),
                                         ("fanuc_m16ib", "dj=1.3")])
@pytest.mark.parametrize("torque_model", ["Plu", "Pmu"])
def test_learning_model_matches_the_nominal_model_forms_bitwise(robot, scale, torque_model):
    Ts, N_s, q = 1e-3, 1500, QFilterConfig()
    rm = robot_model(robot, None, parse_scale(scale))
    lm = learning_model(robot, scale, Ts, torque_model, "M")
    n = lm.n
    assert n == rm.nominal.n and np.array_equal(lm.torque_limit, robot_model(robot).torque_limit)
    assert all(np.array_equal(getattr(lm.nominal, k), getattr(rm.nominal, k)) for k in ("N", "Jm", "Jl", "kj"))
    rng = np.random.default_rng(7)
    t = np.arange(N_s) * Ts
    mu = 0.3 * np.sin(2 * np.pi * rng.uniform(0.5, 3, n) * t[:, None]) + 1e-3 * rng.standard_normal((N_s, n))
    y = 1e-3 * np.cos(2 * np.pi * rng.uniform(0.5, 3, n) * t[:, None])
    e_p = np.column_stack([simulate_zoh(*lm.P_u_zoh[i], mu[:, i], y[0, i]) - y[:, i] for i in range(n)])
    assert np.array_equal(e_p, model_following_error(rm.nominal, torque_model, mu, y, Ts))
    for i in range(n):                   # and the trainer's former inline ZOH simulation, written out here
        bz, az, _ = signal.cont2discrete(plant_tf(rm.nominal, i, torque_model), Ts, method="zoh")
        assert np.array_equal(e_p[:, i], signal.lfilter(np.ravel(bz), az, mu[:, i]) + y[0, i] - y[:, i])
    corr = np.column_stack([apply_QL(*lm.L_u[i], e_p[:, i], q, Ts) for i in range(n)])
    assert np.array_equal(corr, torque_correction(rm.nominal, torque_model, e_p, q, Ts))
    q_ld = np.cumsum(y, axis=0) * Ts
    assert np.array_equal(filter_columns(lm.F1, q_ld, Ts), motor_reference(rm.nominal, q_ld, Ts))
    assert np.array_equal(np.column_stack([apply_QL(*lm.F1_inv[i], y[:, i], q, Ts) for i in range(n)]),
                          np.column_stack([apply_QL(*f1_inverse(rm.nominal, i), y[:, i], q, Ts) for i in range(n)]))
    assert np.max(np.abs(corr)) > 0 and np.max(np.abs(e_p)) > 0          # not all-zero comparisons


def test_learning_model_builds_only_what_the_stages_need():
    lm = learning_model("single_joint", "", 1e-3)
    assert lm.P_u_zoh == lm.L_u == lm.F1 == lm.F1_inv == ()
    with pytest.raises(ValueError, match="nominal_scale"):
        learning_model("single_joint", "Jl=abc", 1e-3, "Plu")
    with pytest.raises(ValueError, match="robot must be one of"):
        learning_model("puma", "", 1e-3, "Plu")
