"""The generic APF wrapper: construction, parameters, telemetry, conformance on an encounter."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import controllers
from controllers.apf_wrap import APFWrapper
from controllers.base import BaseController
from controllers.checks import check_controller
from usvopt import metrics, scenarios
from usvopt.apf import APFParams
from usvopt.interface import Command
from usvopt.model import VesselModel
from usvopt.obstacles import MovingObstacle, StaticObstacle
from usvopt.reference import WavePath
from usvopt.scenarios import ObstacleLayout, Scenario
from usvopt.simulate import simulate


def encounter(duration=45.0):
    """A straight patrol at 0.3 m/s past a buoy near the line (abeam at t = 25 s) and a boat
    crossing from the right on a collision course (at t = 35 s)."""
    return Scenario(
        id="test-encounter", version=1, duration=duration,
        reference=WavePath(speed=0.3, amplitude=0.0),
        obstacles=ObstacleLayout(
            static=(StaticObstacle(position=(7.5, -1.0), radius=0.15),),
            moving=(MovingObstacle(waypoints=((10.5, -3.0), (10.5, 5.0)), speed=0.2, radius=0.5,
                                   t_start=20.0),),
        ),
        d_safe=0.5, usv_radius=0.65,
    )


class Echo(BaseController):
    """A tracker that reports what it was asked to track."""

    name = "echo"

    def step(self, obs):
        return Command(np.zeros(3), {"seen_y": float(obs.eta_d[1]), "seen_ydd": float(obs.eta_d_ddot[1])})


class EchoAPF(APFWrapper):
    tracker_name = f"{__name__}:Echo"


def test_make_and_get_params_round_trip():
    m = VesselModel()
    ctrl = controllers.make("ctpd-apf", m, 0.01, tracker={"omega_n": (1.0, 1.0, 1.2), "period_steps": 2},
                            apf={"gamma": 2.0})
    p = ctrl.get_params()
    assert set(p) == {"tracker", "apf"}
    assert p["tracker"]["omega_n"] == [1.0, 1.0, 1.2] and p["apf"]["gamma"] == 2.0
    assert p["apf"] == dataclasses.replace(APFParams(), gamma=2.0).as_dict()
    assert ctrl.period_steps == 2 and ctrl.layer.period == pytest.approx(0.02)
    again = controllers.make("ctpd-apf", m, 0.01, **p)
    assert again.get_params() == p
    assert ctrl.name == "ctpd-apf"


def test_bad_arguments_name_the_field():
    m = VesselModel()
    with pytest.raises(ValueError, match=r"CTPDAPF \(apf\): unknown parameter 'gama'; valid parameters: gamma"):
        controllers.make("ctpd-apf", m, 0.01, apf={"gama": 1.0})
    with pytest.raises(ValueError, match=r"APFParams.v_max must be in \(0, inf\); got -1"):
        controllers.make("ctpd-apf", m, 0.01, apf={"v_max": -1})
    with pytest.raises(ValueError, match=r"CTPD: unknown parameter 'kp'"):
        controllers.make("ctpd-apf", m, 0.01, tracker={"kp": 1.0})
    with pytest.raises(ValueError, match=r"CTPDAPF.apf must be a dict of parameters"):
        controllers.make("ctpd-apf", m, 0.01, apf=2.0)
    with pytest.raises(TypeError):
        controllers.make("ctpd-apf", m, 0.01, gamma=2.0)  # parameters go in the nested dicts
    with pytest.raises(ValueError, match="tracker_name is not set"):
        APFWrapper(m, 0.01)


def test_trackers_resolve_lazily(monkeypatch):
    """The module imports, and names its trackers, before the trackers exist: importing it
    loads no tracker module, and each wrapper finds its tracker through the registry when it is
    built."""
    import ast
    import subprocess
    import sys

    from controllers import apf_wrap

    assert apf_wrap.APTSMCAPF.tracker_name == "aptsmc" and apf_wrap.RLAPF.tracker_name == "rl"
    code = ("import sys, controllers.apf_wrap; "
            "print(sorted(m for m in sys.modules if m.startswith('controllers.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[2]).stdout
    loaded = set(ast.literal_eval(out))
    trackers = {f"controllers.{m}" for m in ("aptsmc", "asmc", "nftsmc", "fsmc", "ctpd", "rl", "smc")}
    assert "controllers.apf_wrap" in loaded and not loaded & trackers, loaded
    # Resolved at construction, by name: unregistered, it is unknown; registered as another
    # class, that class is the tracker.
    registry = dict(controllers.REGISTRY)
    del registry["aptsmc"]
    monkeypatch.setattr(controllers.registry, "REGISTRY", registry)
    monkeypatch.setattr(controllers, "REGISTRY", controllers.registry.REGISTRY)
    with pytest.raises(ValueError, match="unknown controller 'aptsmc'"):
        apf_wrap.APTSMCAPF(VesselModel(), 0.01)
    monkeypatch.setattr(controllers.registry, "REGISTRY", {**registry, "aptsmc": "controllers.ctpd:CTPD"})
    monkeypatch.setattr(controllers, "REGISTRY", controllers.registry.REGISTRY)
    from controllers.ctpd import CTPD

    assert type(apf_wrap.APTSMCAPF(VesselModel(), 0.01).inner) is CTPD


def test_wrapper_corrects_the_reference_and_merges_telemetry():
    sc = encounter()
    res = simulate(sc, EchoAPF(VesselModel(), sc.dt, apf={"evaluate_at": "reference"}))
    tel = res.telemetry
    assert {"seen_y", "seen_ydd", metrics.APF_ACTIVE_KEY, "apf_delta_y", "apf_threat_1"} <= set(tel)
    # The tracker saw the corrected reference: the nominal y is 0, the correction is not.
    np.testing.assert_allclose(tel["seen_y"], tel["apf_delta_y"], atol=1e-12)
    assert np.abs(tel["seen_y"]).max() > 0.05 and np.abs(tel["seen_ydd"]).max() > 0
    assert tel[metrics.APF_ACTIVE_KEY].max() == 1.0


def test_ctpd_apf_conforms_on_an_encounter():
    """The registry's conformance test runs ctpd-apf on 3 s of sports-boundary-v1, where the
    layer is idle; here the same check runs through an active encounter."""
    summary = check_controller("ctpd-apf", scenario=encounter(30.0))
    assert summary["steps"] == 3000


def test_ctpd_apf_avoids_what_ctpd_hits():
    sc = encounter(60.0)
    m = VesselModel()
    plain = metrics.evaluate(simulate(sc, controllers.make("ctpd", m, sc.dt)), sc)
    res = simulate(sc, controllers.make("ctpd-apf", m, sc.dt))
    avoid = metrics.evaluate(res, sc)
    assert plain["collision"] == 1.0
    assert avoid["collision"] == 0.0 and avoid["dmin"] > plain["dmin"] + 0.5
    # T_s stops at the first activation, which happens after the initial transient here.
    assert metrics.first_activation(res) > 5.0
    # The layer lets go: the USV is back on the nominal path at the end.
    assert res.position_error[-1] < 0.1


def test_ctpd_apf_does_not_collide_on_held_out_sports_boundary_trials():
    """Three held-out draws (APF_CHECK_SEED; the layer's defaults were chosen on TUNE_SEED):
    no collision (centre distance below the sum of radii); ctpd alone collides in each."""
    from benchmarks.harness.seeds import APF_CHECK_SEED

    sc = scenarios.make("sports-boundary-v1")
    m = VesselModel()
    for i in range(3):
        tr = sc.draw(APF_CHECK_SEED, i)
        plain = metrics.evaluate(simulate(sc, controllers.make("ctpd", m, sc.dt), trial=tr), sc)
        res = simulate(sc, controllers.make("ctpd-apf", m, sc.dt), trial=tr)
        ev = metrics.evaluate(res, sc)
        assert res.ok and plain["collision"] == 1.0
        assert ev["collision"] == 0.0, (i, ev["dmin"])
        assert np.isfinite(ev["ts"])  # the first activation comes after the transient


def test_any_apf_row_with_the_passing_side_decides_along_the_path_as_the_side_rows():
    """``apf={"passing": "colreg"}`` on a plain row (e.g. the layer in front of a CBF row) is
    the side row's layer: the layer is handed the reference path every step, and with the
    side rows' other defaults switched off the closed loop equals the side row's bit for
    bit."""
    sc = encounter()
    m = VesselModel()
    plain_side = controllers.make("asmc-apf", m, sc.dt, apf={"passing": "colreg"})
    seen = []
    step = plain_side.layer.step

    def spy(*a, **k):
        out = step(*a, **k)
        seen.append((callable(getattr(plain_side.layer, "side_path", None)),
                     len(plain_side.layer.sides())))
        return out

    plain_side.layer.step = spy
    side_row = controllers.make("asmc-apf-side", m, sc.dt,
                                apf={"side_lag": 0.0, "inflation": 0.5, "side_present": 0.0,
                                     "side_path_active": 0.0})
    a, b = simulate(sc, plain_side), simulate(sc, side_row)
    assert all(has_path for has_path, _ in seen)
    assert max(n for _, n in seen) >= 1          # an encounter was decided
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.telemetry["apf_n_sides"], b.telemetry["apf_n_sides"])
