"""4th-order trajectories (Lambrechts et al. 2005): spec06 §8.2 and spec02 §8.3.2 timing."""
import numpy as np
import pytest

from flexjoint_sim.trajectory import (Trajectory, TrajectoryBuilder, fourth_order_move,
                                      ilc_default_trajectory, kkf_tracking_trajectory,
                                      move_timing)

TOL = 1e-9  # relative slack on the bounds (float round-off of the exact integration)


def check_bounds(tr, vmax, amax, jmax, smax):
    assert np.max(np.abs(tr.v)) <= vmax * (1 + TOL)
    assert np.max(np.abs(tr.a)) <= amax * (1 + TOL)
    assert np.max(np.abs(tr.j)) <= jmax * (1 + TOL)
    assert np.max(np.abs(tr.s)) <= smax * (1 + TOL)


def check_consistent(tr):
    """Samples are the exact integral of the piecewise-constant snap (spec02 §8.3.2)."""
    T = tr.Ts
    s = tr.s[:-1]
    p, v, a, j = tr.p[:-1], tr.v[:-1], tr.a[:-1], tr.j[:-1]
    np.testing.assert_allclose(tr.j[1:], j + s * T, atol=1e-9)
    np.testing.assert_allclose(tr.a[1:], a + j * T + s * T ** 2 / 2, atol=1e-11)
    np.testing.assert_allclose(tr.v[1:], v + a * T + j * T ** 2 / 2 + s * T ** 3 / 6, atol=1e-12)
    np.testing.assert_allclose(tr.p[1:], p + v * T + a * T ** 2 / 2 + j * T ** 3 / 6
                               + s * T ** 4 / 24, atol=1e-12)


def test_ilc_default_trajectory_spec06():
    tr = ilc_default_trajectory()
    assert len(tr) == 4001 and tr.t[-1] == pytest.approx(4.0)
    for arr in (tr.t, tr.p, tr.v, tr.a, tr.j, tr.s):
        assert arr.shape == (4001,)
    kinds = [(k, a, b) for k, a, b, _ in tr.segments]
    assert kinds == [("rest", 0, 150), ("move", 150, 1920), ("rest", 1920, 2000),
                     ("move", 2000, 3770)]
    mt = tr.segments[1][3]["timing"]
    assert (mt.n_d, mt.n_j, mt.n_a, mt.n_v) == (20, 30, 30, 1430)
    assert mt.duration == pytest.approx(1.77)  # "each move takes about 1.77 s"
    assert 4 * mt.td + 2 * mt.tj + mt.ta == pytest.approx(0.17)  # acceleration phase
    assert mt.tv == pytest.approx(1.43)  # cruise
    assert np.all(tr.p[:151] == 0.0)
    assert np.all(tr.p[1920:2001] == 0.8)
    assert np.all(tr.p[3770:] == 0.0) and np.all(tr.v[3770:] == 0.0)
    assert tr.p.max() == 0.8 and tr.p.min() >= -1e-12
    check_bounds(tr, 0.5, 5, 100, 5000)
    assert np.max(np.abs(tr.v)) == pytest.approx(0.5, rel=1e-12)  # all four limits active
    assert np.max(np.abs(tr.a)) == pytest.approx(5.0, rel=1e-12)
    check_consistent(tr)
    # 0.5 rad/s for most of the time
    assert np.mean(np.isclose(np.abs(tr.v), 0.5, rtol=1e-9)) > 0.7


def test_kkf_tracking_trajectory_spec02():
    tr = kkf_tracking_trajectory(0.001)
    assert len(tr) == 30000
    mt = tr.segments[1][3]["timing"]
    assert (mt.n_d, mt.n_j, mt.n_a, mt.n_v) == (25, 55, 295, 120)
    assert mt.snap == pytest.approx(2000.0, rel=1e-12)
    assert mt.duration == pytest.approx(1.130)
    V, A, J, S = mt.peaks
    assert (V, A, J) == pytest.approx((1.6, 4.0, 50.0), rel=1e-12)
    moves = [(a, b) for k, a, b, _ in tr.segments if k == "move"]
    assert len(moves) == 8 and moves[0] == (1000, 2130)
    assert moves[-1][1] == 26040 - 2000  # last return move ends 2 s before 26.040 s
    assert tr.segments[-1][2] == 26040
    assert np.all(tr.p[26040:] == 0.0)
    assert tr.p.max() == 1.0
    check_bounds(tr, 1.6, 4, 50, 2000)
    check_consistent(tr)


def test_kkf_trajectory_other_sample_time():
    tr = kkf_tracking_trajectory(0.0005)
    assert len(tr) == 60000
    mt = tr.segments[1][3]["timing"]
    assert (mt.n_d, mt.n_j, mt.n_a, mt.n_v) == (50, 110, 590, 240)


@pytest.mark.parametrize("D", [1e-5, 0.01, 0.1, 0.3, 0.8, 2.0, -0.37])
@pytest.mark.parametrize("vmax", [0.5, 10.0])
def test_general_cases_meet_distance_and_bounds(D, vmax):
    b = dict(vmax=vmax, amax=5.0, jmax=100.0, smax=5000.0)
    tr = fourth_order_move(D, Ts=0.001, **b)
    assert tr.p[-1] == D and tr.v[-1] == 0.0 and tr.a[-1] == 0.0 and tr.j[-1] == 0.0
    assert tr.p[0] == 0.0 and tr.v[0] == 0.0
    check_bounds(tr, **b)
    check_consistent(tr)
    mt = tr.segments[0][3]["timing"]
    assert len(tr) == mt.n_total + 1
    # monotone rest-to-rest motion
    assert np.all(np.sign(D) * np.diff(tr.p) >= -1e-15)


def test_short_move_is_snap_limited_not_velocity_limited():
    # td jerk-limited (100/5000 = 20 ms); tj then limited by the distance; no ta, no tv
    mt = move_timing(0.01, 0.5, 5, 100, 5000, 0.001)
    assert (mt.n_d, mt.n_j, mt.n_a, mt.n_v) == (20, 5, 0, 0)
    V, A, J, S = mt.peaks
    assert V < 0.5 and A < 5 and J == pytest.approx(98.765432, rel=1e-6)
    # acceleration-limited, ta limited by the distance, no cruise
    mt2 = move_timing(2.0, 10.0, 5, 100, 5000, 0.001)
    assert (mt2.n_d, mt2.n_j, mt2.n_a, mt2.n_v) == (20, 30, 529, 0)
    assert mt2.peaks[0] < 10
    # tiny move: td limited by the distance itself
    mt3 = move_timing(1e-5, 0.5, 5, 100, 5000, 0.001)
    assert (mt3.n_d, mt3.n_j, mt3.n_a, mt3.n_v) == (4, 0, 0, 0)


def test_rounding_rescales_snap():
    # bounds whose phases are not integer milliseconds
    mt = move_timing(0.777, 0.61, 4.3, 77.0, 3333.0, 0.001)
    V, A, J, S = mt.peaks
    assert S <= 3333.0 and J <= 77.0 * (1 + TOL) and A <= 4.3 * (1 + TOL) and V <= 0.61 * (1 + TOL)
    d = mt.td * (mt.td + mt.tj) * (2 * mt.td + mt.tj + mt.ta) * (4 * mt.td + 2 * mt.tj + mt.ta + mt.tv)
    assert abs(mt.snap) * d == pytest.approx(0.777, rel=1e-14)


def test_builder_and_concat():
    b = dict(vmax=0.5, amax=5.0, jmax=100.0, smax=5000.0)
    m1 = fourth_order_move(0.3, Ts=0.001, **b)
    m2 = fourth_order_move(-0.3, Ts=0.001, **b)
    c = m1.concat(m2)
    assert isinstance(c, Trajectory)
    assert len(c) == len(m1) + len(m2)
    assert c.p[-1] == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(np.diff(c.t), 0.001, rtol=1e-9)
    tb = TrajectoryBuilder(0.001, p0=0.2).rest(0.1).move(0.3, **b)
    tr = tb.build()
    assert tr.p[0] == 0.2 and tr.p[-1] == 0.5
    with pytest.raises(ValueError):
        TrajectoryBuilder(0.001).rest(1.0).rest_until(0.5)
    with pytest.raises(ValueError):
        TrajectoryBuilder(0.001).move(1.0, **b).build(n_samples=10)
    with pytest.raises(ValueError):
        move_timing(1.0, 0.0, 5, 100, 5000, 0.001)
