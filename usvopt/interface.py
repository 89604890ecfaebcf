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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

from .obstacles import ObstacleSnapshot
from .reference import Reference

__all__ = ["Observation", "Command", "Controller"]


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


def as_command(out: Any) -> Command:
    """Accept a Command, or a bare tau array, or a (tau, info) tuple."""
    if isinstance(out, Command):
        return out
    if isinstance(out, tuple) and len(out) == 2:
        return Command(np.asarray(out[0], dtype=float), dict(out[1]))
    return Command(np.asarray(out, dtype=float), {})
