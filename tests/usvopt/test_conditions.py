"""Issue 17: the article's condition as a scenario, the obstacle-free companion, and the metrics
that separate tracking from avoidance (e_rms_track, sat_pct, ts_free, e_rms_free)."""

import numpy as np
import pytest

from usvopt import metrics, scenarios
from usvopt.interface import Command
from usvopt.simulate import simulate


# ---------------------------------------------------------------------- the article's scenario
@pytest.fixture(scope="module")
def pair():
    return scenarios.make("sports-boundary-v1"), scenarios.make("sports-boundary-article-v1")


def test_article_scenario_is_registered_and_differs_only_in_noise_and_limits(pair):
    real, art = pair
    assert "sports-boundary-article-v1" in scenarios.ids()
    assert art.noise is None and real.noise is not None
    assert art.saturation is False and real.saturation is True
    assert np.all(np.isinf(art.tau_max)) and np.all(np.isfinite(real.tau_max))
    a, b = real.to_dict(), art.to_dict()
    differing = {k for k in a if a[k] != b[k]}
    assert differing == {"id", "description", "noise", "saturation"}
    assert art.fingerprint() != real.fingerprint()


@pytest.mark.parametrize("index", [0, 7, 42])
def test_article_scenario_has_the_same_draws(pair, index):
    real, art = pair
    tr, ta = real.draw(0, index), art.draw(0, index)
    np.testing.assert_array_equal(ta.x0, tr.x0)          # initial error
    np.testing.assert_array_equal(ta.W, tr.W)            # waves, bias, current
    np.testing.assert_array_equal(ta.obstacles.p, tr.obstacles.p)
    np.testing.assert_array_equal(ta.obstacles.radius, tr.obstacles.radius)
    assert ta.plant_params == tr.plant_params            # plant perturbation
    assert ta.controller_seed == tr.controller_seed
    assert not np.any(ta.noise) and np.any(tr.noise)     # full-state feedback


def test_another_trial_is_another_draw(pair):
    real, art = pair
    assert not np.array_equal(art.draw(0, 1).x0, real.draw(0, 2).x0)


# ---------------------------------------------------------------------- the companion
@pytest.mark.parametrize("sid", ["sports-boundary-v1", "sports-boundary-article-v1"])
def test_companion_is_the_same_draw_minus_obstacles(sid):
    sc = scenarios.make(sid)
    free, tf = scenarios.companion_trial(sc, 0, 5)
    t = sc.draw(0, 5)
    assert free.obstacles is None and free.id == sc.id
    assert free.fingerprint() != sc.fingerprint()
    assert len(tf.obstacles.radius) == 0 and len(t.obstacles.radius) > 0
    np.testing.assert_array_equal(tf.x0, t.x0)
    np.testing.assert_array_equal(tf.W, t.W)
    np.testing.assert_array_equal(tf.noise, t.noise)
    assert tf.plant_params == t.plant_params and tf.controller_seed == t.controller_seed
    # Everything but the obstacles is the scenario's, and make() with the overrides agrees.
    a, b = sc.to_dict(), free.to_dict()
    assert {k for k in a if a[k] != b[k]} == {"obstacles"}
    assert scenarios.make(sid, **scenarios.COMPANION_OVERRIDES).fingerprint() == free.fingerprint()


def test_obstacle_free_rejects_a_non_scenario():
    with pytest.raises(ValueError, match="scenario must be a Scenario"):
        scenarios.obstacle_free("sports-boundary-v1")


# ---------------------------------------------------------------------- hand-made signals
def test_tracked_reference_error_holds_the_correction_between_calls():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    p = np.array([[3.0, 4.0], [3.0, 4.0], [0.0, 1.0], [0.0, 3.0]])
    p_d = np.zeros((4, 2))
    # Calls at t = 0 (no correction) and t = 2 (the reference moved up by 1 m), held after.
    e = metrics.tracked_reference_error(t, p, p_d, np.array([0.0, 2.0]),
                                        np.array([[0.0, 0.0], [0.0, 1.0]]))
    np.testing.assert_allclose(e, [5.0, 5.0, 0.0, 2.0])
    assert metrics.rms_error(e) == pytest.approx(np.sqrt(54 / 4))
    # Without a correction it is the nominal error.
    e0 = metrics.tracked_reference_error(t, p, p_d)
    np.testing.assert_allclose(e0, [5.0, 5.0, 1.0, 3.0])
    assert metrics.rms_error(e0) == pytest.approx(np.sqrt(60 / 4))


def test_tracked_reference_error_before_the_first_call_and_nan_correction():
    t = np.array([0.0, 1.0, 2.0])
    p = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    e = metrics.tracked_reference_error(t, p, np.zeros((3, 2)), np.array([1.0]),
                                        np.array([[1.0, np.nan]]))
    np.testing.assert_allclose(e, [1.0, 0.0, 0.0])


def test_saturated_share():
    tau = np.array([[2.0, 0, 0], [1.9, 0, 0], [0, -2.0, 0], [0, 0, 1.5]])
    assert metrics.saturated_share(tau, np.array([2.0, 2.0, 1.5])) == pytest.approx(75.0)
    assert metrics.saturated_share(tau, np.array([2.0, 2.0, np.inf])) == pytest.approx(50.0)
    assert metrics.saturated_share(tau, np.full(3, np.inf)) == 0.0
    assert metrics.saturated_share(np.zeros((0, 3)), np.ones(3)) == 0.0


def test_free_settling_time_is_not_censored_by_activation():
    t = np.arange(6.0)
    e = np.array([0.5, 0.3, 0.05, 0.2, 0.05, 0.05])
    assert metrics.settling_time(t, e, 0.1, t_end=2.0) == 2.0   # censored at an activation
    assert metrics.settling_time(t, e, 0.1) == 4.0              # what ts_free uses


# ---------------------------------------------------------------------- on a real run
class Reporting:
    """Applies a fixed force and reports a constant reference correction (like the APF layer)."""

    period_steps = 2

    def __init__(self, tau, delta=None):
        self.tau, self.delta = np.asarray(tau, dtype=float), delta

    def reset(self, *, seed=None):
        pass

    def step(self, obs):
        info = {} if self.delta is None else {"apf_delta_x": self.delta[0],
                                              "apf_delta_y": self.delta[1]}
        return Command(self.tau, info)


@pytest.fixture(scope="module")
def wave():
    return scenarios.make("wave-v1", duration=2.0)


def test_evaluate_e_rms_track_without_a_layer_is_e_rms(wave):
    m = metrics.evaluate(simulate(wave, Reporting([0.5, 0.0, 0.0])), wave)
    assert m["e_rms_track"] == pytest.approx(m["e_rms"], rel=1e-12)
    assert m["sat_pct"] == 0.0


def test_evaluate_e_rms_track_uses_the_reported_correction(wave):
    res = simulate(wave, Reporting([0.5, 0.0, 0.0], delta=(0.3, -0.4)))
    m = metrics.evaluate(res, wave)
    # The first call is at t = 0, so the correction applies on the whole grid.
    want = np.hypot(res.x[:, 0] - res.eta_d[:, 0] - 0.3, res.x[:, 1] - res.eta_d[:, 1] + 0.4)
    assert m["e_rms_track"] == pytest.approx(float(np.sqrt(np.mean(want ** 2))))
    assert m["e_rms_track"] != pytest.approx(m["e_rms"])


def test_evaluate_sat_pct_against_the_scenario_limits(wave):
    # 5 N surge exceeds the 2 N limit on every step; unsaturated, nothing is at a limit.
    assert metrics.evaluate(simulate(wave, Reporting([5.0, 0, 0])), wave)["sat_pct"] == 100.0
    free = wave.replace(saturation=False)
    assert metrics.evaluate(simulate(free, Reporting([5.0, 0, 0])), free)["sat_pct"] == 0.0


def test_evaluate_free_on_the_companion():
    sc = scenarios.make("sports-boundary-v1", duration=2.0)
    free, trial = scenarios.companion_trial(sc, 0, 1)
    res = simulate(free, Reporting([0.3, 0.0, 0.0]), trial=trial)
    m = metrics.evaluate_free(res, free)
    e = res.position_error
    assert m["e_rms_free"] == pytest.approx(metrics.rms_error(e))
    ts = metrics.settling_time(res.t, e, free.settling_band)
    assert (np.isnan(m["ts_free"]) and np.isnan(ts)) or m["ts_free"] == ts
    assert m["settled_free"] == float(np.isfinite(ts))
    with pytest.raises(ValueError, match="has obstacles"):
        metrics.evaluate_free(simulate(sc, Reporting([0.3, 0, 0])), sc)
