"""Controller base class, parameter helpers and the conformance check.

The contract itself (:class:`~usvopt.interface.Observation`, :class:`~usvopt.interface.Command`,
the :class:`~usvopt.interface.Controller` protocol) lives in :mod:`usvopt.interface`, because the
simulator needs it and the library does not import this package. Here:

* :class:`BaseController` - optional convenience: validated frozen ``Params``, ``dt``,
  ``period_steps``, ``get_params``.
* :func:`check_controller` - the conformance check (as gymnasium's ``check_env`` and
  scikit-learn's ``check_estimator``) that the tests run over every registered controller and
  that third parties can run on their own class.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

from usvopt._validation import check_int, check_range
from usvopt.interface import Command, Controller, Observation
from usvopt.model import VesselModel

__all__ = [
    "BaseController", "ConformanceError", "check_controller", "build_params", "Command",
    "Observation", "Controller",
]


def build_params(params_cls, owner: str, params: dict):
    """Instantiate a frozen params dataclass, turning unknown names into a clear ValueError."""
    names = [f.name for f in dataclasses.fields(params_cls)]
    unknown = sorted(set(params) - set(names))
    if unknown:
        raise ValueError(
            f"{owner}: unknown parameter {unknown[0]!r}; valid parameters: {', '.join(names)}"
        )
    return params_cls(**params)


class BaseController:
    """Convenience base: ``Cls(model, dt, **params)`` with a frozen ``Params`` dataclass.

    Subclasses set ``Params`` (a frozen, keyword-only dataclass, validated in
    ``__post_init__``; a ``period_steps`` field, if present, sets the control period) and
    implement :meth:`step` (and :meth:`reset` if they keep state).

    Attributes
    ----------
    model : VesselModel
        Nominal model.
    dt : float
        Scenario base period [s].
    period_steps : int
        Control period in base steps.
    period : float
        Control period [s].
    params : Params
    """

    Params: type = None  # type: ignore[assignment]

    def __init__(self, model: VesselModel, dt: float, **params: Any):
        if not isinstance(model, VesselModel):
            raise ValueError(
                f"{type(self).__name__}: model must be a usvopt.model.VesselModel; got {type(model).__name__}"
            )
        self.model = model
        self.dt = check_range(type(self).__name__, "dt", dt, low=0.0, low_open=True, high=1.0)
        if self.Params is None:
            if params:
                raise ValueError(f"{type(self).__name__} takes no parameters; got {sorted(params)}")
            self.params = None
        else:
            self.params = build_params(self.Params, type(self).__name__, params)
        ps = getattr(self.params, "period_steps", 1)
        self.period_steps = check_int(type(self).__name__, "period_steps", ps, low=1)

    @property
    def period(self) -> float:
        """Control period [s]."""
        return self.dt * self.period_steps

    def get_params(self) -> dict:
        """The parameters as a JSON-able dict (enough to rebuild the controller)."""
        if self.params is None:
            return {}
        return json.loads(json.dumps(dataclasses.asdict(self.params)))

    def reset(self, *, seed: int | None = None) -> None:
        """Clear internal state (stateless controllers need not override)."""

    def step(self, obs: Observation) -> Command:  # pragma: no cover - abstract
        raise NotImplementedError


class ConformanceError(AssertionError):
    """A controller breaks the contract; the message says which rule and how."""


def _fail(name: str, msg: str):
    raise ConformanceError(f"{name}: {msg}")


def check_controller(controller, *, params: dict | None = None, model: VesselModel | None = None,
                     scenario=None, duration: float = 3.0, atol: float = 0.0) -> dict:
    """Check a controller class (or registered name / ``module:Class``) against the contract.

    Checks: construction from ``(model, dt, **params)``; ``period_steps`` a positive int;
    ``reset``/``step`` present; a closed-loop run completes with finite (3,) tau and scalar
    telemetry; a second run with the same seed is identical (``reset`` clears all state);
    ``get_params()`` (if provided) is JSON-able and unchanged by a run; a fresh instance rebuilt
    from the reported parameters reproduces the run.

    Parameters
    ----------
    controller : str or type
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
    """
    from usvopt import scenarios
    from usvopt.simulate import simulate

    from . import resolve

    cls = resolve(controller) if isinstance(controller, str) else controller
    name = getattr(cls, "__qualname__", str(controller))
    params = dict(params or {})
    model = model or VesselModel()
    if scenario is None:
        scenario = scenarios.make("sports-boundary-v1", duration=duration)
    try:
        ctrl = cls(model, scenario.dt, **params)
    except Exception as exc:  # noqa: BLE001
        _fail(name, f"cannot be built as Cls(model, dt, **params): {type(exc).__name__}: {exc}")
    ps = getattr(ctrl, "period_steps", None)
    if isinstance(ps, bool) or not isinstance(ps, (int, np.integer)) or ps < 1:
        _fail(name, f"period_steps must be a positive int; got {ps!r}")
    for meth in ("reset", "step"):
        if not callable(getattr(ctrl, meth, None)):
            _fail(name, f"has no {meth}() method")
    if not isinstance(ctrl, Controller):
        _fail(name, "does not satisfy usvopt.interface.Controller")

    p_before = None
    if callable(getattr(ctrl, "get_params", None)):
        p_before = ctrl.get_params()
        try:
            json.dumps(p_before)
        except TypeError as exc:
            _fail(name, f"get_params() is not JSON-able: {exc}")

    r1 = simulate(scenario, ctrl, seed=123, index=0)
    if not r1.ok:
        _fail(name, f"closed-loop run failed: {r1.status}")
    for key, val in r1.telemetry.items():
        if not isinstance(key, str) or val.shape != r1.t_ctrl.shape:
            _fail(name, f"telemetry {key!r} is not a scalar per step")
    r2 = simulate(scenario, ctrl, seed=123, index=0)
    if not np.allclose(r1.tau_cmd, r2.tau_cmd, rtol=0.0, atol=atol):
        diff = float(np.max(np.abs(r1.tau_cmd - r2.tau_cmd)))
        _fail(name, f"two runs with the same seed differ (max |d tau| = {diff:.3g}); "
                    "reset() must clear every internal state")
    if p_before is not None:
        p_after = ctrl.get_params()
        if p_after != p_before:
            _fail(name, f"a run changed get_params(): {p_before} -> {p_after}")
        rebuilt = cls(model, scenario.dt, **p_before)
        r3 = simulate(scenario, rebuilt, seed=123, index=0)
        if not np.allclose(r1.tau_cmd, r3.tau_cmd, rtol=0.0, atol=atol):
            _fail(name, "an instance rebuilt from get_params() behaves differently")
    return {
        "name": name, "period_steps": int(ps), "steps": int(len(r1.t_ctrl)),
        "compute_ms_mean": float(np.mean(r1.compute_time) * 1e3),
    }
