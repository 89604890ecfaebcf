"""The controller conformance checks, each a named function that can be run on its own.

As scikit-learn's ``check_estimator`` and Gymnasium's ``check_env``: every rule of the
controller contract (usvopt/README.md, "Controller contract") is one ``check_*`` function
taking a :class:`ControllerSpec` (or a registered name, a ``"module:Class"`` path or a class)
and raising :class:`ConformanceError` with a message that names the rule. :func:`check_controller`
runs them all and reports every failure at once; :func:`parametrize_with_checks` turns them into
one pytest case per (controller, check)::

    from controllers.checks import parametrize_with_checks

    @parametrize_with_checks(["ctpd", "asmc", "my_pd:MyPD"])
    def test_conforms(spec, check):
        check(spec)

The checks of one :class:`ControllerSpec` share its instance and its closed-loop runs (built
lazily, once), so running all of them costs one construction and three short runs (two with
one instance, one with an instance rebuilt from ``get_params()``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from usvopt import scenarios
from usvopt.interface import Controller
from usvopt.model import VesselModel
from usvopt.simulate import SimResult, simulate

from .registry import resolve

__all__ = [
    "ConformanceError", "ControllerSpec", "CHECKS", "check_controller", "parametrize_with_checks",
    "check_constructs", "check_period", "check_methods", "check_protocol", "check_params_json",
    "check_step_returns_command", "check_telemetry_scalar", "check_reset_clears_state",
    "check_params_unchanged_by_run", "check_rebuilt_from_params",
]

#: Seed and trial index of the conformance runs.
_SEED, _INDEX = 123, 0


class ConformanceError(AssertionError):
    """A controller breaks the contract; the message says which rule and how."""


@dataclass(eq=False)
class ControllerSpec:
    """A controller under test and the lazily built objects its checks share.

    Parameters
    ----------
    controller : str or type
        Registered name, ``"module:Class"`` path or class.
    params : dict
        Constructor parameters.
    model : VesselModel, optional
        Nominal model; Set B when None.
    scenario : Scenario, optional
        ``sports-boundary-v1`` shortened to ``duration`` when None.
    duration : float
        Length of the default scenario [s].
    atol : float
        Tolerance of the reproducibility checks on tau [N]; 0 demands bit-identical runs.

    Nothing is resolved or built at construction (a spec is cheap at pytest collection); the
    first check resolves the class (an unknown name or unimportable path raises ValueError, from
    :func:`controllers.resolve`) and builds the instance.
    """

    controller: Any
    params: dict = field(default_factory=dict)
    model: VesselModel | None = None
    scenario: Any = None
    duration: float = 3.0
    atol: float = 0.0
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self):
        self.params = dict(self.params or {})

    @property
    def cls(self) -> type:
        """The controller class (resolved on first use)."""
        if "cls" not in self._cache:
            c = self.controller
            self._cache["cls"] = resolve(c) if isinstance(c, str) else c
        return self._cache["cls"]

    @property
    def name(self) -> str:
        return getattr(self.cls, "__qualname__", str(self.controller))

    def _setup(self):
        """Default model and scenario, built on first use (not at test collection)."""
        if self.model is None:
            self.model = VesselModel()
        if self.scenario is None:
            self.scenario = scenarios.make("sports-boundary-v1", duration=self.duration)

    def __str__(self) -> str:
        c = self.controller
        return c if isinstance(c, str) else getattr(c, "__qualname__", repr(c))

    def fail(self, msg: str):
        """Raise :class:`ConformanceError` naming the controller."""
        raise ConformanceError(f"{self.name}: {msg}")

    def _memo(self, key: str, build: Callable[[], Any]):
        """``build()`` once; a ConformanceError it raises is raised again on every access."""
        if key not in self._cache:
            try:
                self._cache[key] = (True, build())
            except ConformanceError as exc:
                self._cache[key] = (False, exc)
        ok, value = self._cache[key]
        if not ok:
            raise value
        return value

    # ------------------------------------------------------------------ shared objects
    @property
    def instance(self):
        """The instance built from ``(model, dt, **params)`` (checks its construction)."""
        def build():
            self._setup()
            cls = self.cls   # an unknown name raises ValueError here, not a ConformanceError
            try:
                ctrl = cls(self.model, self.scenario.dt, **self.params)
            except Exception as exc:  # noqa: BLE001 - any failure is a contract failure here
                self.fail(f"cannot be built as Cls(model, dt, **params): {type(exc).__name__}: {exc}")
            # the parameters as reported before any run, for check_params_unchanged_by_run
            self._cache["params_before"] = _get_params(ctrl)
            return ctrl
        return self._memo("instance", build)

    @property
    def params_before(self) -> tuple[bool, Any]:
        """``(has_get_params, value or exception)`` right after construction."""
        self.instance
        return self._cache["params_before"]

    def _runnable(self):
        check_period(self)
        check_methods(self)
        return self.instance

    @property
    def first_run(self) -> SimResult:
        """A closed-loop run of the fresh instance (checks that it completes)."""
        def build():
            res = _run(self, self._runnable())
            if not res.ok:
                self.fail(f"closed-loop run failed: {res.status}")
            return res
        return self._memo("first_run", build)

    @property
    def second_run(self) -> SimResult:
        """The same run again with the same instance (after :attr:`first_run`)."""
        def build():
            self.first_run
            return _run(self, self.instance)
        return self._memo("second_run", build)


def _get_params(ctrl) -> tuple[bool, Any]:
    if not callable(getattr(ctrl, "get_params", None)):
        return False, None
    try:
        return True, ctrl.get_params()
    except Exception as exc:  # noqa: BLE001
        return True, exc


def _run(spec: ControllerSpec, ctrl) -> SimResult:
    try:
        return simulate(spec.scenario, ctrl, seed=_SEED, index=_INDEX)
    except Exception as exc:  # noqa: BLE001 - the simulator never raises for a controller's fault
        spec.fail(f"closed-loop run raised {type(exc).__name__}: {exc}")


def _as_spec(spec) -> ControllerSpec:
    return spec if isinstance(spec, ControllerSpec) else ControllerSpec(spec)


def _reported_params(spec: ControllerSpec):
    """The JSON-able parameters reported after construction, or None without get_params."""
    has, value = spec.params_before
    if not has:
        return None
    if isinstance(value, Exception):
        spec.fail(f"get_params() raised {type(value).__name__}: {value}")
    try:
        json.dumps(value)
    except TypeError as exc:
        spec.fail(f"get_params() is not JSON-able: {exc}")
    return value


# ---------------------------------------------------------------------- the checks
def check_constructs(spec) -> None:
    """``Cls(model, dt, **params)`` builds the controller."""
    _as_spec(spec).instance


def check_period(spec) -> None:
    """``period_steps`` is a positive int (the control period in base steps)."""
    spec = _as_spec(spec)
    ps = getattr(spec.instance, "period_steps", None)
    if isinstance(ps, bool) or not isinstance(ps, (int, np.integer)) or ps < 1:
        spec.fail(f"period_steps must be a positive int; got {ps!r}")


def check_methods(spec) -> None:
    """``reset`` and ``step`` are callable."""
    spec = _as_spec(spec)
    for meth in ("reset", "step"):
        if not callable(getattr(spec.instance, meth, None)):
            spec.fail(f"has no {meth}() method")


def check_protocol(spec) -> None:
    """The instance satisfies :class:`usvopt.interface.Controller`."""
    spec = _as_spec(spec)
    if not isinstance(spec.instance, Controller):
        spec.fail("does not satisfy usvopt.interface.Controller")


def check_params_json(spec) -> None:
    """``get_params()``, if provided, returns a JSON-able value."""
    _reported_params(_as_spec(spec))


def check_step_returns_command(spec) -> None:
    """A closed-loop run completes: every ``step`` returns a command of 3 finite forces."""
    _as_spec(spec).first_run


def check_telemetry_scalar(spec) -> None:
    """Every telemetry key is a string with one scalar per control step."""
    spec = _as_spec(spec)
    r1 = spec.first_run
    for key, val in r1.telemetry.items():
        if not isinstance(key, str) or val.shape != r1.t_ctrl.shape:
            spec.fail(f"telemetry {key!r} is not a scalar per step")


def check_reset_clears_state(spec) -> None:
    """A second run of the same instance with the same seed repeats the first."""
    spec = _as_spec(spec)
    r1, r2 = spec.first_run, spec.second_run
    if not np.allclose(r1.tau_cmd, r2.tau_cmd, rtol=0.0, atol=spec.atol):
        diff = float(np.max(np.abs(r1.tau_cmd - r2.tau_cmd)))
        spec.fail(f"two runs with the same seed differ (max |d tau| = {diff:.3g}); "
                  "reset() must clear every internal state")


def check_params_unchanged_by_run(spec) -> None:
    """A run does not change what ``get_params()`` reports."""
    spec = _as_spec(spec)
    p_before = _reported_params(spec)
    if p_before is None:
        return
    spec.second_run
    p_after = spec.instance.get_params()
    if p_after != p_before:
        spec.fail(f"a run changed get_params(): {p_before} -> {p_after}")


def check_rebuilt_from_params(spec) -> None:
    """An instance built from the reported ``get_params()`` reproduces the run."""
    spec = _as_spec(spec)
    p_before = _reported_params(spec)
    if p_before is None:
        return
    r1 = spec.first_run
    try:
        rebuilt = spec.cls(spec.model, spec.scenario.dt, **p_before)
    except Exception as exc:  # noqa: BLE001
        spec.fail(f"cannot be rebuilt from get_params(): {type(exc).__name__}: {exc}")
    r3 = _run(spec, rebuilt)
    if not np.allclose(r1.tau_cmd, r3.tau_cmd, rtol=0.0, atol=spec.atol):
        spec.fail("an instance rebuilt from get_params() behaves differently")


#: Every check, in the order :func:`check_controller` runs them.
CHECKS: tuple[Callable[[ControllerSpec], None], ...] = (
    check_constructs, check_period, check_methods, check_protocol, check_params_json,
    check_step_returns_command, check_telemetry_scalar, check_reset_clears_state,
    check_params_unchanged_by_run, check_rebuilt_from_params,
)


def check_controller(controller, *, params: dict | None = None, model: VesselModel | None = None,
                     scenario=None, duration: float = 3.0, atol: float = 0.0) -> dict:
    """Run every check of :data:`CHECKS` on a controller and report every failure.

    Parameters
    ----------
    controller : str or type or ControllerSpec
        Registered name, ``"module:Class"`` path, class, or a prepared spec (then the other
        arguments are ignored).
    params : dict, optional
    model : VesselModel, optional
        Nominal Set B model when None.
    scenario : Scenario, optional
        ``sports-boundary-v1`` shortened to ``duration`` seconds when None.
    duration : float
        [s].
    atol : float
        Tolerance of the reproducibility checks on tau [N]; 0 demands bit-identical runs.

    Returns
    -------
    dict
        Summary: name, period_steps, steps run, mean per-call time [ms].

    Raises
    ------
    ConformanceError
        One line per failed rule (a failure that stops later checks is listed once).
    ValueError
        Unknown controller name or unimportable ``module:Class``.
    """
    if isinstance(controller, ControllerSpec):
        spec = controller
    else:
        spec = ControllerSpec(controller, params=dict(params or {}), model=model,
                              scenario=scenario, duration=duration, atol=atol)
    failures: list[str] = []
    for check in CHECKS:
        try:
            check(spec)
        except ConformanceError as exc:
            if str(exc) not in failures:
                failures.append(str(exc))
    if failures:
        raise ConformanceError("\n".join(failures))
    r1 = spec.first_run
    return {
        "name": spec.name, "period_steps": int(spec.instance.period_steps),
        "steps": int(len(r1.t_ctrl)), "compute_ms_mean": float(np.mean(r1.compute_time) * 1e3),
    }


def parametrize_with_checks(controllers, **spec_kwargs):
    """A ``pytest.mark.parametrize`` over every (controller, check) pair.

    The decorated test takes ``spec`` and ``check`` and calls ``check(spec)``; its ids read
    ``<controller>-<check name>``. The checks of one controller share one
    :class:`ControllerSpec` (one instance, one set of runs).

    Parameters
    ----------
    controllers : iterable of str, type or ControllerSpec
    **spec_kwargs
        Passed to :class:`ControllerSpec` for the entries that are not specs already.
    """
    import pytest  # only the tests need pytest

    specs = [c if isinstance(c, ControllerSpec) else ControllerSpec(c, **spec_kwargs)
             for c in controllers]
    cases = [pytest.param(s, chk, id=f"{s}-{chk.__name__}") for s in specs for chk in CHECKS]
    return pytest.mark.parametrize("spec, check", cases)
