"""fatrop on the lifted tracking OCP (its stage structure given explicitly)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .codegen import resolve_compile, write_dependencies
from .problem import TrackingOCP
from .solverbase import STATUS_CODES, SolveResult, _BufferedSolver, _SolverBase

__all__ = ["FatropSolver"]


class FatropSolver(_SolverBase):
    """fatrop (Vanroye et al. 2023), CasADi's structure-exploiting interior point for OCPs.

    fatrop factorises the KKT system by a Riccati recursion over the stages, which needs the
    OCP in its stage structure: per stage the gap-closing rows x_{k+1} - F_k(x_k, u_k) = 0
    first (that sign), then the stage's path constraints, and a Hessian that is block
    diagonal by stage. :class:`TrackingOCP` orders its rows so, and with ``lift_inputs=True``
    carries u_{k-1} as a state so that the input-rate cost stays within a stage (without it
    fatrop silently drops the cross-stage Hessian blocks and converges only linearly). The
    structure is given explicitly (``structure_detection="manual"``, :meth:`TrackingOCP.
    structure`).

    Limitation (CasADi 3.8.2): the interface hands fatrop the primal guess only, and creates
    and destroys the fatrop solver on every call, so there is no dual warm start; each solve
    re-runs the barrier from ``mu_init``.

    Parameters
    ----------
    ocp : TrackingOCP
        Built with ``lift_inputs=True``.
    max_iter : int
    max_iter_cold : int, optional
        Iteration cap of a cold solve (``solve(..., cold=True)``), as :class:`IpoptSolver`'s.
    tol : float
        fatrop's ``tolerance``.
    mu_init : float
        Initial barrier parameter.
    compile : bool or "auto"
        Generate C for the NLP callbacks and compile once into the cache; as
        :class:`IpoptSolver`'s (``compile_mode`` says which ran).
    options : dict, optional
        Extra fatrop options.
    """

    name = "fatrop"

    @classmethod
    def needs_lifted_inputs(cls, **options) -> bool:
        """Always: fatrop's Riccati recursion drops cross-stage Hessian blocks."""
        return True

    def __init__(self, ocp: TrackingOCP, *, max_iter: int = 50, max_iter_cold: int | None = None,
                 tol: float = 1e-6,
                 mu_init: float = 1e-2, compile: bool | str = False,
                 options: dict | None = None):
        super().__init__(ocp)
        self._max_iter = int(max_iter)
        fopts = {"print_level": 0, "max_iter": int(max_iter), "tolerance": float(tol),
                 "mu_init": float(mu_init)}
        fopts.update(options or {})
        opts = {"print_time": False, "error_on_fail": False, "calc_lam_p": False,
                "structure_detection": "manual", **ocp.structure(), "fatrop": fopts}
        so, self.compile_mode = resolve_compile(
            compile, lambda path: write_dependencies(
                path, ca.nlpsol("nlp_probe", "fatrop", ocp.nlp, {**opts, "expand": True})),
            "usvopt_fatrop", owner=type(self).__name__)
        if so is not None:
            # An external oracle is already expanded ("expand" would try to differentiate it).
            self.solver = ca.nlpsol("nlp", "fatrop", str(so), opts)
        else:
            self.solver = ca.nlpsol("nlp", "fatrop", ocp.nlp, {**opts, "expand": True})
        self._fast = _BufferedSolver(self.solver)
        self.compiled = self.compile_mode.compiled
        self._fast_cold, self._max_iter_cold = self._fast, self._max_iter
        if max_iter_cold is not None and int(max_iter_cold) != self._max_iter:
            self._max_iter_cold = int(max_iter_cold)
            cold = {**opts, "fatrop": {**fopts, "max_iter": self._max_iter_cold}}
            self._fast_cold = _BufferedSolver(
                ca.nlpsol("nlp_cold", "fatrop", str(so), cold) if so is not None else
                ca.nlpsol("nlp_cold", "fatrop", ocp.nlp, {**cold, "expand": True}))
            self.cold_start_cap = True

    def solve(self, w0, lam_g0, lam_x0, p, lbw, ubw, *, cold: bool = False) -> SolveResult:
        fast, cap = (self._fast_cold, self._max_iter_cold) if cold else (self._fast,
                                                                         self._max_iter)
        w, f, _g, lam_x, lam_g, _lp = fast(w0, p, lbw, ubw, self.ocp.lbg, self.ocp.ubg,
                                           lam_x0, lam_g0)
        st = fast.stats()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(w)))
        it = int(st.get("iter_count", -1))
        status = 0 if ok else STATUS_CODES["max_iter" if it >= cap else "other"]
        return SolveResult(w.copy(), lam_g.copy(), lam_x.copy(), ok, status, it, f.item())
