"""Issue 22, the demo item: the load-side estimator beside the loop (estimator_node with its
defaults) against the motor encoder alone, on the demo's own iterations. The twin runs the node's
core (EstimatorCore, default settings, reset every iteration as the campaign resets the node) and
equals the graph to the bit in the loop, so its estimate is the demo's (``make demo``)."""
import numpy as np
import pytest

from flexjoint_ilc.campaign import CampaignConfig, run_campaign


def _ratios(**estimator_params):
    # make demo: 10 iterations of the default setting with the spec 06 §8.1 disturbances
    cfg = CampaignConfig(name="demo", iterations=10, disturbances=True, estimator_params=estimator_params)
    its = run_campaign(cfg, "twin", verbose=False, write=False)["iterations"]
    return np.array([m["rms_estimator"] / m["rms_motor"] for m in its])


@pytest.fixture(scope="module")
def demo():
    return _ratios()


@pytest.fixture(scope="module")
def demo_gm():
    return _ratios(deflection_model="gauss_markov")


def test_default_estimator_beats_the_motor_encoder_in_every_demo_iteration(demo):
    """Measured (the graph demo's report, equal to an offline replay of its bags): 0.95 0.26 0.81
    0.43 0.28 0.38 0.42 0.50 0.51 0.39. The twin's former literal Table 3.1 KKF (R11 = 8.2e-9,
    fresh every iteration) gave 1.02-1.10 (ch8_ilc.json), which this test refuses."""
    assert np.all(demo < 1.0), demo
    assert np.median(demo) <= 0.6, demo


@pytest.mark.xfail(strict=True, reason="issue 22 open: k=0 0.95 and k=2 0.81 > 0.6 (with the true biases "
                                       "given at every reset k=2 is still 0.55-0.61: the gyro's angle "
                                       "random walk against the deflection, see docs/estimation.md)")
def test_demo_item_every_iteration_within_0_6_of_motor_only(demo):
    assert np.all(demo <= 0.6), demo


def test_opt_in_deflection_state_beats_the_motor_encoder_and_the_white_default_at_its_worst(demo, demo_gm):
    """deflection_model:=gauss_markov (docs/estimation.md, seed 0): measured 0.89 0.28 0.73 0.44 0.31
    0.41 0.45 0.48 0.50 0.41 against the white default's 0.95 ... 0.39 above: better in the two worst
    iterations, within 0.03 in the others; not yet <= 0.6 in every iteration."""
    assert np.all(demo_gm < 1.0) and np.median(demo_gm) <= 0.6, demo_gm
    assert demo_gm.max() < demo.max(), (demo_gm, demo)


@pytest.mark.xfail(strict=True, reason="issue 22 open with the deflection state too: k=0 0.89, k=2 0.73 "
                                       "(docs/estimation.md, deflection_model table)")
def test_demo_item_every_iteration_within_0_6_with_the_deflection_state(demo_gm):
    assert np.all(demo_gm <= 0.6), demo_gm
