"""Multi-vessel closed loop: consistency with the single-vessel simulator, symmetry."""

import dataclasses

import numpy as np
import pytest

import controllers
from usvopt import metrics, scenarios
from usvopt.fleet import simulate_fleet
from usvopt.model import VesselModel
from usvopt.scenarios import FleetScenario
from usvopt.simulate import simulate


@pytest.fixture(scope="module")
def sc():
    return scenarios.make("sports-boundary-2usv-v1", duration=20.0)


def test_fleet_scenario_views_and_draws(sc):
    assert isinstance(sc, FleetScenario) and sc.n_vessels == 2
    v1, v2 = sc.vessel(0), sc.vessel(1)
    assert v1.id == "sports-boundary-2usv-v1/usv1" and v2.id == "sports-boundary-2usv-v1/usv2"
    assert v1.reference == sc.reference and v2.reference == sc.escorts[0].reference
    t1, t2 = sc.draw_fleet(4, 2)
    assert (t1.seed, t1.index, t2.seed, t2.index) == (4, 2, 4, 2)
    assert t2.obstacles is t1.obstacles
    assert not np.array_equal(t1.W, t2.W) and t1.plant_params != t2.plant_params
    # Vessel 1 draws exactly what the single-vessel scenario draws.
    single = scenarios.make("sports-boundary-v1", duration=20.0).draw(4, 2)
    np.testing.assert_array_equal(t1.x0, single.x0)
    np.testing.assert_array_equal(t1.W, single.W)
    np.testing.assert_array_equal(t1.obstacles.p, single.obstacles.p)
    again = sc.draw_fleet(4, 2)
    np.testing.assert_array_equal(again[1].noise, t2.noise)
    with pytest.raises(ValueError, match=r"has 2 vessels; run it with usvopt.fleet.simulate_fleet"):
        simulate(sc, controllers.make("ctpd", VesselModel(), sc.dt))


def test_the_two_usvs_meet(sc):
    """USV2 runs the inner lane clockwise: it passes USV1 abeam at t ~ 40 s and t ~ 93 s."""
    full = scenarios.make("sports-boundary-2usv-v1")
    a, b = full.ref.eta[:, :2], full.vessel(1).ref.eta[:, :2]
    d = np.hypot(*(a - b).T)
    close = full.t[d < 1.6]
    assert close.min() == pytest.approx(40.0, abs=2.0) and close.max() == pytest.approx(93.0, abs=2.0)
    # Counter-rotating: the two reference velocities are opposite when abeam.
    k = int(np.argmin(np.abs(full.t - 40.0)))
    va, vb = full.ref.eta_dot[k, :2], full.vessel(1).ref.eta_dot[k, :2]
    assert va @ vb < -0.8 * np.hypot(*va) * np.hypot(*vb)


def test_ctpd_fleet_matches_single_vessel_runs(sc):
    """A controller that ignores obstacles gives, in the fleet, bit for bit the run of the
    single-vessel simulator on the same trial; each result lists the other vessel's true track
    as its last obstacle."""
    m = VesselModel()
    trials = sc.draw_fleet(1, 0)
    res = simulate_fleet(sc, [controllers.make("ctpd", m, sc.dt) for _ in range(2)], trials=trials)
    for j, r in enumerate(res):
        alone = simulate(sc.vessel(j), controllers.make("ctpd", m, sc.dt), trial=trials[j])
        np.testing.assert_array_equal(r.x, alone.x)
        np.testing.assert_array_equal(r.tau, alone.tau)
        assert r.scenario_id == sc.vessel(j).id and r.ok
        other = res[1 - j]
        assert r.obstacles.kind[-1] == ("usv2" if j == 0 else "usv1") and r.obstacles.moving[-1]
        np.testing.assert_array_equal(r.obstacles.p[-1], other.x[:, :2])
        assert r.obstacles.radius[-1] == sc.vessel(1 - j).usv_radius
        np.testing.assert_array_equal(r.obstacles.p[:-1], trials[j].obstacles.p)


def test_fleet_with_different_periods(sc):
    m = VesselModel()
    trials = sc.draw_fleet(1, 0)
    res = simulate_fleet(sc, [controllers.make("ctpd", m, sc.dt, period_steps=3),
                              controllers.make("ctpd", m, sc.dt, period_steps=2)], trials=trials)
    assert [len(r.t_ctrl) for r in res] == [-(-sc.n_steps // 3), sc.n_steps // 2]
    alone = simulate(sc.vessel(0), controllers.make("ctpd", m, sc.dt, period_steps=3), trial=trials[0])
    # Same commands; the plant is integrated in different chunks (rounding only).
    np.testing.assert_allclose(res[0].x, alone.x, atol=1e-10)


def test_mutual_clearance_is_symmetric():
    """With the APF on both vessels, each sees the other: the clearance between them computed
    from either result is the same, and the metrics' d_min includes it."""
    sc = scenarios.make("sports-boundary-2usv-v1", duration=50.0)
    m = VesselModel()
    res = simulate_fleet(sc, [controllers.make("ctpd-apf", m, sc.dt) for _ in range(2)], seed=1001)
    assert all(r.ok for r in res)
    d = [np.hypot(*(r.obstacles.p[-1] - r.x[:, :2]).T) for r in res]
    np.testing.assert_allclose(d[0], d[1], rtol=0, atol=1e-12)
    clear = d[0].min() - 2 * 0.65
    assert clear > 0.0
    for j, r in enumerate(res):
        ev = metrics.evaluate(r, sc.vessel(j))
        assert ev["dmin"] <= clear + 1e-12
        # The other vessel was seen as an obstacle by the layer (its threat got logged).
        n = len(r.obstacles)
        assert np.nanmax(r.telemetry[f"apf_threat_{n - 1}"]) > 0.0


def test_failure_stops_every_vessel(sc):
    from usvopt.interface import Command

    class Bad:
        period_steps = 1

        def reset(self, *, seed=None):
            pass

        def step(self, obs):
            if obs.t >= 1.0:
                raise RuntimeError("boom")
            return Command(np.zeros(3))

    res = simulate_fleet(sc, [controllers.make("ctpd", VesselModel(), sc.dt), Bad()], seed=0)
    assert res[1].status == "failed: controller raised RuntimeError: boom"
    assert res[0].status == "failed: stopped with usv2: controller raised RuntimeError: boom"
    assert res[0].t[-1] == res[1].t[-1] == pytest.approx(1.0)


def test_bad_fleet_arguments(sc):
    m = VesselModel()
    c = controllers.make("ctpd", m, sc.dt)
    with pytest.raises(ValueError, match="has 2 vessels; got 1 controllers"):
        simulate_fleet(sc, [c])
    with pytest.raises(ValueError, match="its own controller instance"):
        simulate_fleet(sc, [c, c])
    with pytest.raises(ValueError, match="must be a FleetScenario"):
        simulate_fleet(scenarios.make("wave-v1"), [c, controllers.make("ctpd", m, 0.01)])
    with pytest.raises(ValueError, match=r"FleetScenario.escorts must be a non-empty tuple"):
        dataclasses.replace(sc, escorts=())


def test_fleet_refuses_a_controller_built_for_another_dt():
    import controllers
    from usvopt.fleet import simulate_fleet
    from usvopt.model import VesselModel

    sc = scenarios.make("sports-boundary-2usv-v1", duration=1.0)
    model = VesselModel()
    good = controllers.make("ctpd", model, sc.dt)
    wrong = controllers.make("ctpd", model, 2 * sc.dt)
    with pytest.raises(ValueError, match=r"built for dt = 0.02 s .* dt = 0.01 s"):
        simulate_fleet(sc, [good, wrong], seed=0)
