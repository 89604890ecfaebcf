"""Obstacles, scenarios and the paired Monte Carlo sampler."""

import numpy as np
import pytest

from usvopt import scenarios
from usvopt.obstacles import MovingObstacle, StaticObstacle, trajectories
from usvopt.scenarios import InitialError, trial_seed


def test_moving_obstacle_path():
    ob = MovingObstacle(waypoints=((0, 0), (3, 4)), speed=0.5, t_start=2.0)
    t = np.array([0.0, 2.0, 4.0, 12.0, 20.0])
    p, v = ob.path(t)
    np.testing.assert_allclose(p, [[0, 0], [0, 0], [0.6, 0.8], [3, 4], [3, 4]])
    np.testing.assert_allclose(v, [[0, 0], [0.3, 0.4], [0.3, 0.4], [0, 0], [0, 0]])
    loop = MovingObstacle(waypoints=((0, 0), (1, 0)), speed=1.0, loop=True)
    p, _ = loop.path(np.array([0.5, 1.5, 2.5]))
    np.testing.assert_allclose(p[:, 0], [0.5, 0.5, 0.5])


def test_trajectories_arrays():
    tr = trajectories([StaticObstacle(position=(1, 2), radius=0.3),
                       MovingObstacle(waypoints=((0, 0), (1, 0)), speed=0.1)], np.arange(5.0))
    assert tr.p.shape == (2, 5, 2) and list(tr.moving) == [False, True]
    snap = tr.snapshot(3)
    np.testing.assert_allclose(snap.p, [[1, 2], [0.3, 0]])
    np.testing.assert_allclose(snap.radius, [0.3, 0.4])


@pytest.mark.parametrize("ctor, msg", [
    (lambda: StaticObstacle(position=(0, np.nan)), r"StaticObstacle.position must be 2 finite numbers"),
    (lambda: StaticObstacle(position=(0, 0), radius=0), r"StaticObstacle.radius must be in \(0, inf\)"),
    (lambda: MovingObstacle(waypoints=((0, 0),)), r"at least 2 points"),
])
def test_bad_obstacles(ctor, msg):
    with pytest.raises(ValueError, match=msg):
        ctor()


def test_registered_ids_and_unknown_id():
    assert {"wave-v1", "complex-v1", "sports-boundary-v1"} <= set(scenarios.ids())
    with pytest.raises(ValueError, match=r"unknown scenario 'nope-v1'; valid ids: .*sports-boundary-v1"):
        scenarios.make("nope-v1")


def test_overrides():
    sc = scenarios.make("sports-boundary-v1", duration=10.0, noise=None, saturation=False,
                        initial_error={"heading_range": 0.5})
    assert sc.duration == 10.0 and sc.noise is None and not sc.saturation
    assert sc.initial_error.heading_range == 0.5
    assert np.all(np.isinf(sc.tau_max))
    with pytest.raises(ValueError, match="unknown override 'speed'"):
        scenarios.make("wave-v1", speed=1.0)
    with pytest.raises(ValueError, match="InitialError has no field 'radius'"):
        scenarios.make("wave-v1", initial_error={"radius": 1.0})
    with pytest.raises(ValueError, match=r"Scenario.duration must be in \(0, inf\); got -5"):
        scenarios.make("wave-v1", duration=-5)
    with pytest.raises(ValueError, match=r"Scenario.dt must be in \(0, 1\]; got 0"):
        scenarios.make("wave-v1", dt=0)
    with pytest.raises(ValueError, match=r"duration must be a multiple of dt"):
        scenarios.make("wave-v1", duration=1.005)


def test_bad_initial_error():
    with pytest.raises(ValueError, match=r"InitialError.position must have shape \(2,\)"):
        InitialError(position=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"InitialError.position\[1\] must be in"):
        InitialError(position=(0.0, np.nan))


def test_draws_are_paired_and_independent():
    sc = scenarios.make("sports-boundary-v1", duration=5.0)
    a, b = sc.draw(7, 3), sc.draw(7, 3)
    np.testing.assert_array_equal(a.x0, b.x0)
    np.testing.assert_array_equal(a.W, b.W)
    np.testing.assert_array_equal(a.noise, b.noise)
    np.testing.assert_array_equal(a.obstacles.p, b.obstacles.p)
    assert a.plant_params == b.plant_params and a.controller_seed == b.controller_seed
    c = sc.draw(7, 4)
    assert not np.array_equal(a.x0, c.x0) and a.plant_params != c.plant_params
    # trial i is SeedSequence(seed).spawn(n)[i]
    kids = np.random.SeedSequence(7).spawn(5)
    assert kids[3].spawn_key == trial_seed(7, 3).spawn_key
    d = sc.draw(kids[3])
    np.testing.assert_array_equal(a.W, d.W)


def test_draw_respects_ranges():
    sc = scenarios.make("sports-boundary-v1", duration=1.0)
    ref0 = sc.ref.eta[0]
    for i in range(30):
        tr = sc.draw(0, i)
        r = np.hypot(*(tr.x0[:2] - ref0[:2]))
        assert 0.2 - 1e-12 <= r <= 0.6 + 1e-12
        assert abs(tr.x0[2] - ref0[2]) <= 0.3 + 1e-12
        for name in ("X_u", "Y_vv", "N_r"):
            ratio = getattr(tr.plant_params, name) / getattr(sc.plant, name)
            assert 0.8 - 1e-12 <= ratio <= 1.2 + 1e-12


def test_scenario_fingerprint_changes_with_definition():
    a = scenarios.make("sports-boundary-v1")
    assert a.fingerprint() == scenarios.make("sports-boundary-v1").fingerprint()
    assert a.fingerprint() != scenarios.make("sports-boundary-v1", duration=20.0).fingerprint()
    assert a.to_dict()["reference"]["type"] == "BoundaryCourse"


def test_sports_boundary_has_real_encounters():
    """Along the nominal (uncorrected) reference, every trial violates the safety distance at
    several obstacles: the course buoys, the barrier tip, the marker and the support vessel in
    every draw, and at least one of the two crossing boats; the marker is always a collision
    course."""
    sc = scenarios.make("sports-boundary-v1")
    kinds = sc.draw(0, 0).obstacles.kind
    assert kinds.count("buoy") == 2 and kinds.count("barrier") == 3
    assert {"marker", "instructor-boat", "support-vessel"} <= set(kinds)
    boats = [i for i, k in enumerate(kinds) if k == "instructor-boat"]
    for i in range(20):
        tr = sc.draw(1001, i)
        ob = tr.obstacles
        d = (np.hypot(ob.p[..., 0] - sc.ref.eta[None, :, 0], ob.p[..., 1] - sc.ref.eta[None, :, 1])
             - ob.radius[:, None] - sc.usv_radius).min(axis=1)
        must = [j for j, k in enumerate(kinds) if k in ("buoy", "marker", "support-vessel")]
        assert np.all(d[must] < sc.d_safe), d
        assert d[kinds.index("barrier")] < sc.d_safe
        assert d[kinds.index("marker")] < 0.0
        assert d[boats].min() < sc.d_safe
        # Nothing is on the course at the start (T_s is measured before the first encounter).
        d0 = np.hypot(*(ob.p[:, 0] - tr.x0[:2]).T) - ob.radius - sc.usv_radius
        assert d0.min() > 2.0


def test_sports_boundary_physical_sizes():
    sc = scenarios.make("sports-boundary-v1")
    # The disc bounding CyberShip II's 1.255 m x 0.29 m hull.
    assert sc.usv_radius >= np.hypot(1.255 / 2, 0.29 / 2) and sc.d_safe == 0.5
    assert sc.reference.a == 6.5 and sc.reference.b == 4.0 and sc.duration == 120.0


def test_reversed_path():
    from usvopt.reference import BoundaryCourse, ReversedPath

    base = BoundaryCourse(a=5.0, b=2.5)
    rev = ReversedPath(base=base, time_offset=10.0)
    t = np.array([0.0, 3.0, 7.5])
    a, b = rev.sample(t), base.sample(-(t + 10.0))
    np.testing.assert_allclose(a.eta[:, :2], b.eta[:, :2], atol=1e-12)
    np.testing.assert_allclose(a.eta_dot[:, :2], -b.eta_dot[:, :2], atol=1e-12)
    # The heading is the tangent of the reversed traversal.
    np.testing.assert_allclose(np.cos(a.eta[:, 2] - b.eta[:, 2]), -1.0, atol=1e-9)
    np.testing.assert_allclose(a.eta_dot[:, 2], -b.eta_dot[:, 2], atol=1e-9)
    with pytest.raises(ValueError, match="ReversedPath.base must be a Reference"):
        ReversedPath(base=3.0)


def test_two_usv_scenario_registered():
    assert "sports-boundary-2usv-v1" in scenarios.ids()
    sc = scenarios.make("sports-boundary-2usv-v1")
    assert sc.fingerprint() != scenarios.make("sports-boundary-v1").fingerprint()
    assert sc.to_dict()["escorts"][0]["reference"]["type"] == "ReversedPath"


def test_fingerprint_ignores_last_bit_differences_but_not_real_changes():
    # Obstacle positions come from NumPy trig, whose last bits differ between CPUs: the same
    # definition must keep its identity; a real move of a buoy must not.
    import dataclasses

    sc = scenarios.make("sports-boundary-v1")
    layout = sc.obstacles
    first = layout.static[0]
    pos = np.asarray(first.position, dtype=float)

    def moved(delta):
        buoy = dataclasses.replace(first, position=tuple(pos * (1.0 + delta)))
        return sc.replace(obstacles=dataclasses.replace(layout, static=(buoy, *layout.static[1:])))

    assert moved(4e-16).fingerprint() == sc.fingerprint()
    assert moved(1e-6).fingerprint() != sc.fingerprint()
