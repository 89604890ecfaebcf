"""Registry, plug-ins, conformance check over every registered controller, and CTPD."""

import numpy as np
import pytest

import controllers
from controllers import checks
from controllers.base import BaseController
from controllers.checks import ConformanceError, ControllerSpec, check_controller, parametrize_with_checks
from usvopt import metrics, scenarios
from usvopt.interface import Command
from usvopt.model import VesselModel
from usvopt.simulate import simulate


class ZeroPlugin(BaseController):
    """A user's plug-in: does nothing."""

    def step(self, obs):
        return Command(np.zeros(3))


class Stateful(BaseController):
    """Breaks the contract: state not cleared by reset."""

    def __init__(self, model, dt):
        super().__init__(model, dt)
        self.k = 0

    def step(self, obs):
        self.k += 1
        return Command(np.array([0.01 * self.k, 0, 0]))


def test_unknown_name_lists_registered():
    with pytest.raises(ValueError, match=r"unknown controller 'nope'; registered: .*ctpd"):
        controllers.make("nope", VesselModel(), 0.01)


def test_plugin_by_module_path():
    ctrl = controllers.make(f"{__name__}:ZeroPlugin", VesselModel(), 0.01)
    assert isinstance(ctrl, ZeroPlugin)
    with pytest.raises(ValueError, match="has no attribute"):
        controllers.resolve(f"{__name__}:Missing")
    with pytest.raises(ValueError, match="cannot import controller module"):
        controllers.resolve("no_such_module_xyz:Cls")


class BadPeriod(BaseController):
    """Breaks two rules: a non-integer period and a step that returns 2 forces."""

    period_steps = 1.5

    def __init__(self, model, dt):
        super().__init__(model, dt)
        self.period_steps = 1.5

    def step(self, obs):
        return Command(np.zeros(2))


class ParamsDrift(BaseController):
    """Breaks two rules: get_params() changes during a run, and reset() keeps the gain."""

    def __init__(self, model, dt, gain=1.0):
        super().__init__(model, dt)
        self.gain = gain

    def get_params(self):
        return {"gain": self.gain}

    def step(self, obs):
        self.gain += 1.0
        return Command(np.array([1e-3 * self.gain, 0.0, 0.0]))


@parametrize_with_checks(controllers.names())
def test_every_registered_controller_conforms(spec, check):
    check(spec)


def test_check_controller_summary():
    summary = check_controller("ctpd")
    assert summary["name"] == "CTPD" and summary["period_steps"] == 1
    assert summary["steps"] == 300 and summary["compute_ms_mean"] > 0


def test_conformance_catches_state_leak():
    with pytest.raises(ConformanceError, match="reset\\(\\) must clear every internal state"):
        check_controller(Stateful)
    with pytest.raises(ConformanceError, match="reset\\(\\) must clear"):
        checks.check_reset_clears_state(f"{__name__}:Stateful")
    checks.check_step_returns_command(f"{__name__}:Stateful")   # the other rules hold
    checks.check_telemetry_scalar(f"{__name__}:Stateful")


def test_check_controller_reports_every_failure():
    with pytest.raises(ConformanceError) as info:
        check_controller(ParamsDrift)
    lines = str(info.value).splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("ParamsDrift: two runs with the same seed differ")
    assert lines[1] == "ParamsDrift: a run changed get_params(): {'gain': 1.0} -> {'gain': 601.0}"


def test_a_failure_that_stops_later_checks_is_listed_once():
    with pytest.raises(ConformanceError) as info:
        check_controller(BadPeriod)
    lines = str(info.value).splitlines()
    assert lines[0] == "BadPeriod: period_steps must be a positive int; got 1.5"
    assert len(lines) == len(set(lines))
    with pytest.raises(ConformanceError, match="period_steps must be a positive int"):
        checks.check_step_returns_command(BadPeriod)
    checks.check_constructs(BadPeriod)
    checks.check_methods(BadPeriod)


def test_checks_of_one_spec_share_its_runs():
    spec = ControllerSpec("ctpd")
    checks.check_step_returns_command(spec)
    run = spec.first_run
    checks.check_reset_clears_state(spec)
    assert spec.first_run is run and spec.second_run is not run


def test_unknown_controller_raises_value_error_not_conformance():
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        check_controller("nope")


def test_parametrize_with_checks_makes_one_case_per_controller_and_check():
    mark = parametrize_with_checks(["ctpd", ZeroPlugin])
    assert mark.args[0] == "spec, check"
    ids = [p.id for p in mark.args[1]]
    assert len(ids) == 2 * len(checks.CHECKS)
    assert "ctpd-check_reset_clears_state" in ids and "ZeroPlugin-check_constructs" in ids
    specs = {p.values[0] for p in mark.args[1]}
    assert len(specs) == 2      # one shared spec per controller


def test_bad_controller_parameters():
    m = VesselModel()
    with pytest.raises(ValueError, match=r"CTPD: unknown parameter 'kp'; valid parameters: omega_n, zeta, period_steps"):
        controllers.make("ctpd", m, 0.01, kp=1.0)
    with pytest.raises(ValueError, match=r"CTPDParams.omega_n\[0\] must be in \(0, inf\); got -1.0"):
        controllers.make("ctpd", m, 0.01, omega_n=(-1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match=r"CTPD.dt must be in \(0, 1\]; got 0.0"):
        controllers.make("ctpd", m, 0.0)
    with pytest.raises(ValueError, match="model must be a usvopt.model.VesselModel"):
        controllers.make("ctpd", None, 0.01)


@pytest.mark.parametrize("sid, e_bound", [("wave-v1", 0.05), ("complex-v1", 0.05)])
def test_ctpd_tracks_with_bounded_error(sid, e_bound):
    """After the initial transient (20 s) the error stays below the bound under the
    scenario's disturbance, with actuator saturation."""
    sc = scenarios.make(sid)
    res = simulate(sc, controllers.make("ctpd", VesselModel(), sc.dt))
    assert res.ok
    e = res.position_error
    assert e[0] > 0.7  # started off the path
    assert e[res.t >= 20.0].max() < e_bound
    m = metrics.evaluate(res, sc)
    assert np.isfinite(m["ts"])


def test_ctpd_perfect_model_is_critically_damped():
    """No disturbance, no noise, no saturation: each channel follows e(t) = (e0 + (e0_dot +
    wn e0) t) exp(-wn t)."""
    sc = scenarios.make("wave-v1", duration=10.0, disturbance=None, saturation=False)
    res = simulate(sc, controllers.make("ctpd", VesselModel(), sc.dt, omega_n=(0.8, 0.8, 1.0)))
    ex = res.x[:, 0] - res.eta_d[:, 0]
    e0 = ex[0]
    e0d = (np.cos(res.x[0, 2]) * res.x[0, 3] - np.sin(res.x[0, 2]) * res.x[0, 4]) - res.eta_d_dot[0, 0]
    wn = 0.8
    t = res.t
    np.testing.assert_allclose(ex, (e0 + (e0d + wn * e0) * t) * np.exp(-wn * t), atol=2e-3)
