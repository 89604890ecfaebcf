"""The controller contract (usvopt/README.md §3): what a controller sees and returns.

A controller is any object with

    period_steps : int                      # its period in base steps of the scenario
    reset(*, seed=None) -> None             # clear adaptive states and memories
    step(obs: Observation) -> Command       # one control update

built as ``Cls(model, dt, **params)`` with ``model`` the nominal :class:`~usvopt.model.VesselModel`
and ``dt`` the scenario's base period [s]. The simulator calls ``step`` every ``period_steps``
base steps and holds the command in between (zero-order hold); the plant, not the controller,
saturates tau. Controllers need not inherit from anything (structural typing, as gymnasium's
environments); :class:`controllers.base.BaseController` is a convenience.

Optionally, a controller whose law is a pure function of an explicit state may also offer

    symbolic_step() -> SymbolicStep | None  # the same law as one CasADi Function

and :func:`usvopt.simulate.simulate` then runs the whole closed loop as a few CasADi calls
(usvopt/README.md §3, "The symbolic step"). The Function must give ``step``'s tau and info bit
for bit; ``None`` means "not for this instance" (e.g. a law with Python-side decisions).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from .obstacles import ObstacleSnapshot, ObstacleTrajectories
from .reference import Reference

__all__ = ["Observation", "Command", "Controller", "SymbolicStep", "SYMBOLIC_STEP_INPUTS"]


@dataclass(frozen=True, slots=True)
class Observation:
    """What a controller measures at one control instant.

    Attributes
    ----------
    t : float
        Time [s].
    x : ndarray (6,)
        Measured state [x, y, psi, u, v, r] [m, m, rad, m/s, m/s, rad/s], with sensor noise;
        the heading is wrapped to (-pi, pi] as a compass gives it.
    eta_d, eta_d_dot, eta_d_ddot : ndarray (3,)
        Reference pose, rate and acceleration now (heading wrapped).
    reference : Reference
        The reference itself, to sample over a horizon (``reference.sample(times)``) or to embed
        symbolically (``reference.expr(t)``).
    obstacles : ObstacleSnapshot
        Measured obstacle centres, velocities and radii (other USVs included).
    tau_applied : ndarray (3,)
        The force the plant applied over the previous period (after saturation) [N, N, N m].
    tau_max : ndarray (3,)
        The plant's actuator limits [N, N, N m] (inf when the scenario is unsaturated).
    """

    t: float
    x: np.ndarray
    eta_d: np.ndarray
    eta_d_dot: np.ndarray
    eta_d_ddot: np.ndarray
    reference: Reference
    obstacles: ObstacleSnapshot
    tau_applied: np.ndarray
    tau_max: np.ndarray


@dataclass(frozen=True, slots=True)
class Command:
    """A controller's output.

    Attributes
    ----------
    tau : ndarray (3,)
        Commanded force [N, N, N m] (the plant saturates it).
    info : mapping of str to float
        Scalar telemetry (solver status code, iterations, adaptive gains, ``apf_active``, ...).
        Keys should be stable across steps; missing keys are recorded as NaN.
    """

    tau: np.ndarray
    info: Mapping[str, float] = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """Structural protocol every controller satisfies."""

    period_steps: int

    def reset(self, *, seed: int | None = None) -> None: ...

    def step(self, obs: Observation) -> Command: ...


#: Inputs of a :attr:`SymbolicStep.function`, in order.
SYMBOLIC_STEP_INPUTS = ("z", "x", "eta_d", "eta_d_dot", "eta_d_ddot", "obstacles", "tau_applied",
                        "tau_max")


@dataclass(frozen=True)
class SymbolicStep:
    """A controller's per-step law as a pure CasADi Function with explicit state (optional).

    Attributes
    ----------
    function : casadi.Function
        ``(z, x, eta_d, eta_d_dot, eta_d_ddot, obstacles, tau_applied, tau_max) -> (z_next,
        tau, info)``, all dense columns: z the controller's state (adaptive gains, filter
        states, modes), the next four and the last two what an :class:`Observation` holds
        (x measured, heading wrapped), ``obstacles`` this instant's packed obstacle vector
        (:attr:`obstacle_inputs`; size 0 for a law that ignores obstacles), ``info`` a vector
        from which :attr:`telemetry` rebuilds ``Command.info``. Evaluated on the values
        ``step`` sees, it must give ``step``'s tau and, through :attr:`telemetry`, its info,
        bit for bit (the simulator's test compares the two paths).
    z0 : ndarray
        The state ``reset`` restores (the laws offering this are deterministic).
    obstacle_inputs : callable
        ``(ObstacleTrajectories) -> ndarray (n_t, n_o)`` or None: the packed obstacle vector
        of each grid point, as ``step`` would pack a snapshot; None when this controller
        cannot take these obstacles symbolically (the simulator then steps it in Python,
        where ``step`` reports the problem).
    telemetry : callable
        ``(info (m, n_info), ObstacleTrajectories) -> dict of str to ndarray (m,)``: the
        ``Command.info`` of m consecutive calls from their info rows, keys in ``step``'s order
        (telemetry that does not feed back, computed with ``step``'s own arithmetic).
    compiler : callable, optional
        ``Function -> Function``: how to compile the closed-loop Functions built from
        :attr:`function` (e.g. C code generation with a cache); None for CasADi's VM.
    """

    function: ca.Function
    z0: np.ndarray
    obstacle_inputs: Callable[[ObstacleTrajectories], np.ndarray | None]
    telemetry: Callable[[np.ndarray, ObstacleTrajectories], dict]
    compiler: Callable[[ca.Function], ca.Function] | None = None


def as_command(out: Any) -> Command:
    """Accept a Command, or a bare tau array, or a (tau, info) tuple."""
    if isinstance(out, Command):
        return out
    if isinstance(out, tuple) and len(out) == 2:
        return Command(np.asarray(out[0], dtype=float), dict(out[1]))
    return Command(np.asarray(out, dtype=float), {})
