"""Simulator behaviour (hold, failures, timing) and the metrics on known signals."""

import numpy as np
import pytest

from usvopt import metrics, scenarios
from usvopt.interface import Command
from usvopt.model import VesselModel
from usvopt.simulate import simulate


class Constant:
    """Applies a fixed force; counts its calls."""

    def __init__(self, tau, period_steps=1):
        self.tau = np.asarray(tau, dtype=float)
        self.period_steps = period_steps
        self.calls = 0

    def reset(self, *, seed=None):
        self.calls = 0

    def step(self, obs):
        self.calls += 1
        return Command(self.tau, {"calls": self.calls})


class Raises(Constant):
    def step(self, obs):
        if obs.t >= 0.5:
            raise RuntimeError("solver exploded")
        return super().step(obs)


@pytest.fixture(scope="module")
def sc():
    return scenarios.make("wave-v1", duration=2.0)


def test_hold_and_saturation(sc):
    ctrl = Constant([5.0, -0.5, 0.2], period_steps=7)
    res = simulate(sc, ctrl)
    assert res.ok
    assert ctrl.calls == len(res.t_ctrl) == int(np.ceil(sc.n_steps / 7))
    np.testing.assert_allclose(res.t_ctrl, sc.t[:-1:7])
    np.testing.assert_array_equal(res.tau_cmd[0], [5.0, -0.5, 0.2])
    np.testing.assert_array_equal(res.tau[0], [2.0, -0.5, 0.2])  # surge limit 2 N
    np.testing.assert_array_equal(res.telemetry["calls"], np.arange(1, ctrl.calls + 1))
    assert res.x.shape == (sc.n_steps + 1, 6) and res.tau.shape == (sc.n_steps, 3)
    assert np.all(res.compute_time > 0)


def test_unsaturated_variant(sc):
    res = simulate(sc.replace(saturation=False), Constant([5.0, 0, 0]))
    np.testing.assert_array_equal(res.tau[0], [5.0, 0, 0])


def test_hold_equals_base_rate_for_constant_input(sc):
    a = simulate(sc, Constant([1.0, 0.2, 0.1], period_steps=1))
    b = simulate(sc, Constant([1.0, 0.2, 0.1], period_steps=4))
    np.testing.assert_allclose(a.x, b.x, atol=1e-13)


def test_controller_exception_is_a_failed_trial(sc):
    res = simulate(sc, Raises([0.1, 0, 0]))
    assert res.status == "failed: controller raised RuntimeError: solver exploded"
    assert 0.4 < res.t[-1] <= 0.51 and len(res.t_ctrl) == 50


def test_bad_tau_is_a_failed_trial(sc):
    res = simulate(sc, Constant([np.nan, 0, 0]))
    assert res.status.startswith("failed: controller returned tau")
    res = simulate(sc, Constant([1.0, 0.0]))
    assert res.status.startswith("failed: controller returned tau")


def test_divergence_is_a_failed_trial(sc):
    res = simulate(sc.replace(divergence_limit=0.8, saturation=False), Constant([0, 40.0, 0]))
    assert res.status.startswith("failed: diverged")
    assert res.position_error[-1] > 0.8


def test_measurement_noise_and_wrapped_heading():
    sc = scenarios.make("sports-boundary-v1", duration=1.0)
    seen = []

    class Spy(Constant):
        def step(self, obs):
            seen.append(obs.x.copy())
            return super().step(obs)

    res = simulate(sc, Spy([0, 0, 0]), seed=3)
    trial = sc.draw(3, 0)
    meas = np.array(seen)
    np.testing.assert_allclose(meas[0, [0, 1, 3, 4, 5]], (res.x[0] + trial.noise[0])[[0, 1, 3, 4, 5]])
    assert np.all(np.abs(meas[:, 2]) <= np.pi)


def test_simulation_is_deterministic():
    sc = scenarios.make("sports-boundary-v1", duration=3.0)
    import controllers

    m = VesselModel()
    a = simulate(sc, controllers.make("ctpd", m, sc.dt), seed=1, index=2)
    b = simulate(sc, controllers.make("ctpd", m, sc.dt), seed=1, index=2)
    np.testing.assert_array_equal(a.x, b.x)


# ---------------------------------------------------------------------- metrics
def test_error_metrics_known_signal():
    e = np.array([3.0, 4.0, 0.0, 0.0])
    assert metrics.rms_error(e) == pytest.approx(np.sqrt(25 / 4))
    assert metrics.max_error(e) == 4.0


def test_settling_time():
    t = np.arange(0, 10.0, 1.0)
    e = np.array([1.0, 0.5, 0.05, 0.2, 0.05, 0.05, 0.05, 0.05, 0.3, 0.05])
    assert metrics.settling_time(t, e, 0.1) == 9.0
    assert metrics.settling_time(t, e, 0.1, t_end=7.0) == 4.0
    assert metrics.settling_time(t, e, 2.0) == 0.0
    assert np.isnan(metrics.settling_time(t, np.ones(10), 0.1))


def test_min_clearance():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    obs = np.array([[[5.0, 0.0]] * 3, [[2.0, 2.0], [1.0, 1.5], [0.0, 5.0]]])
    assert metrics.min_clearance(p, obs, np.array([0.5, 0.2]), 0.3) == pytest.approx(1.5 - 0.2 - 0.3)
    assert np.isnan(metrics.min_clearance(p, np.zeros((0, 3, 2)), np.zeros(0), 0.3))


def test_chattering_and_energy():
    tau = np.array([[1.0, 0, 0], [-1.0, 0, 0], [1.0, 0.5, 0]])
    assert metrics.chattering(tau, 2.0) == pytest.approx((2 + 2 + 0.5) / 2.0)
    assert metrics.control_energy(tau, 0.1) == pytest.approx((1 + 1 + 1.25) * 0.1)


def test_compute_stats():
    s = metrics.compute_stats(np.array([1e-3] * 19 + [2e-3]))
    assert s["compute_ms_max"] == pytest.approx(2.0)
    assert s["compute_ms_mean"] == pytest.approx(1.05)


def test_evaluate_uses_apf_activation_for_settling(sc):
    res = simulate(sc, Constant([0.0, 0.0, 0.0]))
    m = metrics.evaluate(res, sc)
    assert set(metrics.METRIC_NAMES) == set(m)
    assert m["e_max"] == pytest.approx(res.position_error.max())
    assert np.isnan(m["dmin"]) and m["violation"] == 0.0
    res.telemetry[metrics.APF_ACTIVE_KEY] = (res.t_ctrl > 1.0).astype(float)
    assert metrics.first_activation(res) == pytest.approx(1.01)


def test_save_and_load_roundtrip(tmp_path):
    import controllers
    from usvopt.simulate import SimResult

    sc = scenarios.make("sports-boundary-v1", duration=2.0)
    res = simulate(sc, controllers.make("ctpd", VesselModel(), sc.dt), seed=2)
    res.telemetry["gain"] = np.arange(len(res.t_ctrl), dtype=float)
    res.save(tmp_path / "run.npz")
    back = SimResult.load(tmp_path / "run.npz")
    for k in ("t", "x", "tau", "tau_cmd", "compute_time", "eta_d"):
        np.testing.assert_array_equal(getattr(back, k), getattr(res, k))
    np.testing.assert_array_equal(back.obstacles.p, res.obstacles.p)
    assert back.obstacles.kind == res.obstacles.kind
    np.testing.assert_array_equal(back.telemetry["gain"], res.telemetry["gain"])
    assert (back.status, back.seed, back.period_steps) == (res.status, res.seed, res.period_steps)
    np.testing.assert_equal(metrics.evaluate(back, sc), metrics.evaluate(res, sc))  # NaN-aware
