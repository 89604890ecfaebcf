"""The generic CBF wrapper: construction, parameters, identity on safe commands, a closed loop."""

import dataclasses

import numpy as np
import pytest

import controllers
from benchmarks.harness.rows import TABLE5_ROWS
from controllers.base import BaseController, check_controller
from controllers.cbf_wrap import CBFWrapper
from usvopt import metrics
from usvopt.cbf import CBFParams
from usvopt.interface import Command
from usvopt.model import VesselModel
from usvopt.obstacles import MovingObstacle, StaticObstacle
from usvopt.reference import WavePath
from usvopt.scenarios import ObstacleLayout, Scenario
from usvopt.simulate import simulate


class Fixed(BaseController):
    """A tracker that always commands the same force."""

    name = "fixed"
    TAU = np.array([1.7, -0.4, 0.05])

    def step(self, obs):
        return Command(self.TAU.copy(), {"fixed": 1.0})


class FixedCBF(CBFWrapper):
    tracker_name = f"{__name__}:Fixed"


class PlainCTPDCBF(CBFWrapper):
    """The filter alone in front of a plain tracker (no APF layer)."""

    tracker_name = "ctpd"


def _scenario(obstacles=(), moving=(), duration=40.0):
    return Scenario(id="test-cbf", version=1, duration=duration,
                    reference=WavePath(speed=0.3, amplitude=0.0),
                    obstacles=ObstacleLayout(static=tuple(obstacles), moving=tuple(moving)),
                    d_safe=0.5, usv_radius=0.65)


def test_make_and_get_params_round_trip():
    m = VesselModel()
    ctrl = controllers.make("aptsmc-cbf", m, 0.01, cbf={"margin": 0.7})
    p = ctrl.get_params()
    assert set(p) == {"tracker", "cbf"} and set(p["tracker"]) == {"tracker", "apf"}
    assert p["cbf"] == dataclasses.asdict(dataclasses.replace(CBFParams(), margin=0.7))
    again = controllers.make("aptsmc-cbf", m, 0.01, **p)
    assert again.get_params() == p and ctrl.name == "aptsmc-apf-cbf"
    for name in ("asmc-cbf", "nftsmc-cbf", "fsmc-cbf", "aptsmc-cbf", "aptsmc-tuned-cbf", "rl-cbf"):
        assert name in controllers.REGISTRY and name in TABLE5_ROWS


def test_rl_cbf_filters_at_the_policy_period():
    """rl-cbf wraps rl-apf and keeps its 50 ms period (the filter runs once per policy call)."""
    ctrl = controllers.make("rl-cbf", VesselModel(), 0.01)
    assert ctrl.name == "rl-apf-cbf"
    assert ctrl.period_steps == controllers.make("rl-apf", VesselModel(), 0.01).period_steps == 5


def test_bad_arguments():
    with pytest.raises(ValueError, match="cbf must be a dict"):
        controllers.make("ctpd-cbf", VesselModel(), 0.01, cbf=0.5)
    with pytest.raises(ValueError, match="unknown parameter 'radius'"):
        controllers.make("ctpd-cbf", VesselModel(), 0.01, cbf={"radius": 1.0})

    class NoTracker(CBFWrapper):
        pass

    with pytest.raises(ValueError, match="tracker_name is not set"):
        NoTracker(VesselModel(), 0.01)


def test_safe_commands_pass_through_exactly():
    """With no obstacle in range the filter returns the tracker's command itself."""
    sc = _scenario([StaticObstacle(position=(100.0, 30.0), radius=0.2)], duration=5.0)
    ctrl = FixedCBF(VesselModel(), sc.dt)
    res = simulate(sc, ctrl, seed=0)
    assert np.all(res.telemetry["cbf_active"] == 0.0)
    assert np.all(res.telemetry["fixed"] == 1.0)
    # The commanded force is the tracker's, bit for bit.
    assert np.array_equal(res.tau_cmd, np.broadcast_to(Fixed.TAU, res.tau_cmd.shape))


def test_conformance_and_closed_loop_keeps_clearance():
    """A plain tracker (no APF layer) on a line through a marker and across a boat's track:
    it collides alone; behind the filter its clearance stays non-negative."""
    sc = _scenario([StaticObstacle(position=(4.5, 0.1), radius=0.1, kind="marker")],
                   [MovingObstacle(waypoints=((9.0, -5.0), (9.0, 5.0)), speed=0.2, radius=0.5,
                                   t_start=10.0)], duration=40.0)
    bare = metrics.evaluate(simulate(sc, controllers.make("ctpd", VesselModel(), sc.dt), seed=0), sc)
    assert bare["collision"] == 1.0
    check_controller("ctpd-cbf", scenario=sc, duration=2.0)
    ctrl = PlainCTPDCBF(VesselModel(), sc.dt)
    res = simulate(sc, ctrl, seed=0)
    m = metrics.evaluate(res, sc)
    assert m["dmin"] >= 0.0 and m["collision"] == 0.0
    assert np.max(res.telemetry["cbf_active"]) == 1.0


def test_tuned_aptsmc_cbf_gets_the_tuned_tracker():
    """aptsmc-tuned-cbf's tracker is aptsmc-tuned-apf's (the tuned APTSMC), not aptsmc-apf's."""
    m = VesselModel()
    inner = controllers.make("aptsmc-tuned-cbf", m, 0.01).get_params()["tracker"]
    assert inner == controllers.make("aptsmc-tuned-apf", m, 0.01).get_params()
    assert inner != controllers.make("aptsmc-apf", m, 0.01).get_params()
