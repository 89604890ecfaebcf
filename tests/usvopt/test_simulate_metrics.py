"""Simulator behaviour (hold, failures, timing) and the metrics on known signals."""

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pytest

from usvopt.reference import Reference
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
    # One timing per controller call (never a comparison of wall-clock values).
    assert res.compute_time.shape == (ctrl.calls,) and np.all(np.isfinite(res.compute_time))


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
    # p95 by linear interpolation between order statistics: rank 0.95 (20 - 1) = 18.05 lies
    # between the 19th (1 ms) and 20th (2 ms) sorted samples, so 1 + 0.05 (2 - 1) ms.
    assert s["compute_ms_p95"] == pytest.approx(1.05)
    s = metrics.compute_stats(np.array([4e-3, 1e-3, 10e-3, 2e-3, 3e-3]))
    # rank 0.95 (5 - 1) = 3.8 between 4 and 10 ms: 4 + 0.8 * 6 ms (the 90th would be 7.6).
    assert s["compute_ms_p95"] == pytest.approx(8.8)
    assert (s["compute_ms_mean"], s["compute_ms_max"]) == (pytest.approx(4.0), pytest.approx(10.0))
    assert all(np.isnan(v) for v in metrics.compute_stats(np.zeros(0)).values())


def test_evaluate_uses_apf_activation_for_settling(sc):
    res = simulate(sc, Constant([0.0, 0.0, 0.0]))
    m = metrics.evaluate(res, sc)
    assert set(metrics.METRIC_NAMES) == set(m)
    assert m["e_max"] == pytest.approx(res.position_error.max())
    assert np.isnan(m["dmin"]) and m["violation"] == 0.0
    res.telemetry[metrics.APF_ACTIVE_KEY] = (res.t_ctrl > 1.0).astype(float)
    assert metrics.first_activation(res) == pytest.approx(1.01)
    # evaluate cuts the settling window there. With no force the vessel falls behind, its
    # error grows: a band just above the error at the activation holds over the window (settled
    # from t = 0), not over the whole run (never settled without the cut).
    e = res.position_error
    band = float(e[res.t <= 1.01].max()) * 1.001
    assert e[-1] > band
    m = metrics.evaluate(res, sc.replace(settling_band=band))
    assert m["ts"] == 0.0 and m["settled"] == 1.0
    del res.telemetry[metrics.APF_ACTIVE_KEY]
    m = metrics.evaluate(res, sc.replace(settling_band=band))
    assert np.isnan(m["ts"]) and m["settled"] == 0.0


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


# ------------------------------------------------------------- evaluate on hand-made runs
def _hand_made(obstacle_b=(0.5, 0.75), obstacles=True, apf=True):
    """A SimResult built by hand: dt = 0.5 s, 10 base steps (t = 0 ... 5 s), the controller
    every 2 steps (t_ctrl = 0, 1, 2, 3, 4 s); the reference at the origin, so the error is the
    distance of (x, y) to it."""
    from usvopt.obstacles import ObstacleTrajectories
    from usvopt.simulate import SimResult

    xy = np.array([[3.0, 4.0], [0.0, 2.0], [1.0, 0.0], [0.05, 0.0], [0.3, 0.0], [0.0, 0.05],
                   [0.02, 0.0], [0.01, 0.0], [0.5, 0.0], [0.6, 0.0], [0.0, 0.7]])
    n = 10
    x = np.zeros((n + 1, 6))
    x[:, :2] = xy
    tau = np.zeros((n, 3))
    tau[:, 0] = [1, 1, 1, 1, 1, -1, -1, -1, -1, -1]
    tau[1, 2] = 0.5
    if obstacles:
        # A: static at (1, 1), radius 0.25; B: radius 0.25, far away except at step 8.
        p = np.zeros((2, n + 1, 2))
        p[0] = [1.0, 1.0]
        p[1] = [10.0, 10.0]
        if obstacle_b is not None:
            p[1, 8] = obstacle_b
        obs = ObstacleTrajectories(p, np.zeros_like(p), np.array([0.25, 0.25]),
                                   ("buoy", "vessel"), np.array([False, True]))
    else:
        obs = ObstacleTrajectories(np.zeros((0, n + 1, 2)), np.zeros((0, n + 1, 2)), np.zeros(0),
                                   (), np.zeros(0, dtype=bool))
    # NaN where the key was missing counts as inactive; first activation at t_ctrl[3] = 3 s.
    telemetry = {metrics.APF_ACTIVE_KEY: np.array([0.0, np.nan, 0.0, 1.0, 1.0])} if apf else {}
    return SimResult(
        scenario_id="wave-v1", controller="hand", seed=0, index=0, dt=0.5, period_steps=2,
        t=np.arange(n + 1) * 0.5, x=x, eta_d=np.zeros((n + 1, 3)), eta_d_dot=np.zeros((n + 1, 3)),
        tau_cmd=2.0 * tau, tau=tau, obstacles=obs, t_ctrl=np.arange(5) * 1.0,
        compute_time=np.array([1e-3, 2e-3, 3e-3, 4e-3, 10e-3]), telemetry=telemetry,
    )


@dataclass(frozen=True, kw_only=True)
class _Origin(Reference):
    """The reference of the hand-made run: the pose (0, 0, 0) at all times."""

    def position_expr(self, t):
        return ca.vertcat(0.0 * t, 0.0 * t)


@pytest.fixture(scope="module")
def hand_scenario():
    # evaluate refuses a run of another scenario: this one has the hand-made run's grid
    # (dt 0.5 s, 5 s) and reference.
    return scenarios.make("wave-v1").replace(settling_band=0.1, d_safe=0.5, usv_radius=0.25,
                                             dt=0.5, duration=5.0, reference=_Origin())


def test_evaluate_on_a_hand_made_run(hand_scenario):
    m = metrics.evaluate(_hand_made(), hand_scenario)
    assert set(m) == set(metrics.METRIC_NAMES)
    e2 = [25.0, 4.0, 1.0, 0.05**2, 0.3**2, 0.05**2, 0.02**2, 0.01**2, 0.5**2, 0.6**2, 0.7**2]
    assert m["e_rms"] == pytest.approx(np.sqrt(sum(e2) / 11), rel=1e-12)    # all 11 samples
    assert m["e_max"] == 5.0
    # Settling window: t <= 3 s (the first APF activation, t_ctrl[3]); the last sample outside
    # the 0.1 m band in it is t = 2 s (0.3 m), so ts = 2.5 s. The whole run would not settle
    # (0.7 m at the end); a cut at t[3] = 1.5 s (the index read on the wrong grid) gives 1.5 s.
    assert m["ts"] == 2.5 and m["settled"] == 1.0
    # Clearances (centre distance - 0.25 - 0.25): A from (1, 0) at step 2: 1 - 0.5 = 0.5 m;
    # B from (0.5, 0) at step 8: 0.75 - 0.5 = 0.25 m, the minimum.
    assert m["dmin"] == 0.25
    assert m["violation"] == 1.0 and m["collision"] == 0.0          # 0 <= 0.25 < d_safe = 0.5
    # Applied tau (tau_cmd is twice it): total variation 2 (surge) + 0.5 + 0.5 (yaw) over the
    # run's 5 s (10 steps of 0.5 s, not 11 samples); energy (10 * 1 + 0.5^2) * 0.5 s.
    assert m["j_ch"] == pytest.approx(3.0 / 5.0, rel=1e-12)
    assert m["j_tau"] == pytest.approx(10.25 * 0.5, rel=1e-12)
    # 1, 2, 3, 4, 10 ms: mean 4, max 10, p95 = 4 + 0.8 (10 - 4) (rank 0.95 * 4 = 3.8).
    assert m["compute_ms_mean"] == pytest.approx(4.0)
    assert m["compute_ms_p95"] == pytest.approx(8.8)
    assert m["compute_ms_max"] == pytest.approx(10.0)


def test_evaluate_thresholds_and_missing_parts(hand_scenario):
    # dmin exactly d_safe (B away: A's 0.5 m) is no violation: the threshold is strict.
    m = metrics.evaluate(_hand_made(obstacle_b=None), hand_scenario)
    assert m["dmin"] == 0.5 and m["violation"] == 0.0 and m["collision"] == 0.0
    # B 0.375 m from the centre at step 8: clearance -0.125 m, a collision (and a violation).
    m = metrics.evaluate(_hand_made(obstacle_b=(0.5, 0.375)), hand_scenario)
    assert m["dmin"] == -0.125 and m["violation"] == 1.0 and m["collision"] == 1.0
    # A clearance of exactly 0 touches but does not collide.
    m = metrics.evaluate(_hand_made(obstacle_b=(0.5, 0.5)), hand_scenario)
    assert m["dmin"] == 0.0 and m["collision"] == 0.0 and m["violation"] == 1.0
    # No obstacles: dmin NaN, neither flag. No APF: the window is the whole run, which ends
    # outside the band, so not settled.
    m = metrics.evaluate(_hand_made(obstacles=False, apf=False), hand_scenario)
    assert np.isnan(m["dmin"]) and m["violation"] == 0.0 and m["collision"] == 0.0
    assert np.isnan(m["ts"]) and m["settled"] == 0.0
    # A wider band (0.8 m): the whole run settles after the 1 m sample, at t = 1.5 s.
    m = metrics.evaluate(_hand_made(apf=False), hand_scenario.replace(settling_band=0.8))
    assert m["ts"] == 1.5 and m["settled"] == 1.0
