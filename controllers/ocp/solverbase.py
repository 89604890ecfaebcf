"""What every OCP solver shares: the result of one solve, its status codes, and the
interface (:class:`_SolverBase`), including whether the solver needs the lifted OCP."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from usvopt.fastcall import FastFunction

from .codegen import CompileMode
from .problem import TrackingOCP

__all__ = ["SolveResult", "STATUS_CODES"]


@dataclass
class SolveResult:
    """What a solver returns for one solve."""

    w: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    ok: bool
    status: int
    iterations: int
    cost: float


#: Status codes in telemetry (a float per step): 0 success, > 0 kinds of failure.
STATUS_CODES = {
    "ok": 0, "max_iter": 1, "max_time": 2, "infeasible": 3, "nan": 4, "error": 5, "qp_fail": 6,
    "forced": 7, "other": 8,
}


class _BufferedSolver(FastFunction):
    """A FastFunction over an nlpsol that also returns the solver's statistics of the last
    call (they live in the buffer's memory, not in the Function's default one)."""

    __slots__ = ()

    def stats(self) -> dict:
        return self._buf.stats()


class _SolverBase:
    """Common interface: ``solve(w0, lam_g0, lam_x0, p, lbw, ubw) -> SolveResult``.

    Each solver declares in :meth:`needs_lifted_inputs` whether, with given constructor
    options, it needs the OCP built with ``lift_inputs=True`` (a stage-wise block-diagonal
    Hessian); :class:`~controllers.ocp.MPCController` builds its OCP from that answer and the
    constructor here refuses an OCP that does not match it.
    """

    iterative = True
    #: Whether ``solve`` takes ``cold=True``: a solve without a shifted warm start under its
    #: own, larger iteration cap (IPOPT and fatrop built with ``max_iter_cold``).
    cold_start_cap = False
    #: How the solver's callbacks run (the built-in solvers set it from their ``compile``
    #: option; a solver without one runs in CasADi's VM as far as the controller can tell).
    compile_mode = CompileMode("vm", "the solver has no compile option")

    @classmethod
    def needs_lifted_inputs(cls, **options) -> bool:
        """Whether this solver, built with ``options`` (its constructor keywords), needs a
        :class:`TrackingOCP` with ``lift_inputs=True``."""
        return False

    @classmethod
    def _describe(cls, options: dict) -> str:
        """How error messages name this solver with these options."""
        return cls.__name__

    def __init__(self, ocp: TrackingOCP, **options):
        if self.needs_lifted_inputs(**options) and not ocp.lifted:
            raise ValueError(f"{self._describe(options)} needs a TrackingOCP built with "
                             "lift_inputs=True (a stage-wise block-diagonal Hessian)")
        self.ocp = ocp
        self.lbg = ca.DM(ocp.lbg)
        self.ubg = ca.DM(ocp.ubg)
