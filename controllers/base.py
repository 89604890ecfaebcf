"""Controller base class and parameter helpers; re-exports the conformance check.

The contract itself (:class:`~usvopt.interface.Observation`, :class:`~usvopt.interface.Command`,
the :class:`~usvopt.interface.Controller` protocol) lives in :mod:`usvopt.interface`, because the
simulator needs it and the library does not import this package. Here:

* :class:`BaseController` - optional convenience: validated frozen ``Params``, ``dt``,
  ``period_steps``, ``get_params``.
* :func:`check_controller` and :class:`ConformanceError`, re-exported from
  :mod:`controllers.checks`, where the conformance check lives as named ``check_*`` functions
  (as Gymnasium's ``check_env`` and scikit-learn's ``check_estimator``).
"""

from __future__ import annotations

import casadi as ca

import dataclasses
import os
import shutil
import json
from typing import Any

from usvopt.validation import check_int, check_range
from usvopt.interface import Command, Controller, Observation
from usvopt.model import VesselModel

from .checks import ConformanceError, check_controller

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


def build_wrapped_tracker(wrapper, model, dt: float, tracker: dict | None, **layers: dict | None):
    """The tracker a wrapper (the APF layer, the CBF filter) puts itself in front of.

    Checks that ``wrapper.tracker_name`` is set and that ``tracker`` and each of ``layers``
    (the wrapper's own nested parameter dicts, by argument name) are dicts or None, then
    builds ``resolve(wrapper.tracker_name)(model, dt, **tracker)``.

    Raises
    ------
    ValueError
        Naming the wrapper class and the argument.
    """
    from .registry import resolve

    owner = type(wrapper).__name__
    if wrapper.tracker_name is None:
        raise ValueError(f"{owner}: tracker_name is not set (subclass {type(wrapper).__mro__[1].__name__} "
                         "and name a tracker)")
    for arg, val in (("tracker", tracker), *layers.items()):
        if val is not None and not isinstance(val, dict):
            raise ValueError(f"{owner}.{arg} must be a dict of parameters; got {val!r}")
    return resolve(wrapper.tracker_name)(model, dt, **(tracker or {}))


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


def compiled(fun: ca.Function) -> tuple[ca.Function, bool]:
    """``fun`` as C compiled once per machine and code hash, or ``fun`` itself (CasADi's VM).

    The library comes from :func:`controllers.ocp.compile_cached` (``$USVOPT_CACHE``; built by
    the first process that needs it, loaded by the others). The VM is kept where no C compiler
    is found, where compiling fails, or when the environment sets ``USVOPT_COMPILE=0``. The
    generated code performs the VM's operations in the VM's order with the same libm calls, so
    the outputs are the same bit for bit on x86-64 (whose baseline has no fused multiply-add to
    contract into; tests/controllers/test_compiled_apf.py checks it). Worth it where a Function
    is costly and built from few distinct parameter sets (the APF layer's step); a small law
    rebuilt for every tuning candidate would spend more compiling than it saves.

    Returns
    -------
    (casadi.Function, bool)
        The Function to evaluate and whether it is the compiled one.
    """
    if os.environ.get("USVOPT_COMPILE", "1") == "0" or shutil.which("gcc") is None:
        return fun, False
    from .ocp.codegen import compile_cached, write_functions

    try:
        so = compile_cached(lambda path: write_functions(path, fun),
                            f"usvopt_{fun.name()}")
        return ca.external(fun.name(), str(so)), True
    except (OSError, RuntimeError, subprocess.SubprocessError):
        return fun, False
