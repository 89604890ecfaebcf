"""IPOPT on the tracking OCP (``nlpsol``), warm-started primal and dual."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .codegen import resolve_compile, write_dependencies
from .problem import TrackingOCP
from .solverbase import STATUS_CODES, SolveResult, _BufferedSolver, _SolverBase

__all__ = ["IpoptSolver"]

_IPOPT_STATUS = {
    "Solve_Succeeded": "ok", "Solved_To_Acceptable_Level": "ok",
    "Maximum_Iterations_Exceeded": "max_iter", "Maximum_WallTime_Exceeded": "max_time",
    "Maximum_CpuTime_Exceeded": "max_time", "Infeasible_Problem_Detected": "infeasible",
    "Invalid_Number_Detected": "nan",
}



class IpoptSolver(_SolverBase):
    """IPOPT on the OCP, SX-expanded, warm-started primal and dual.

    Parameters
    ----------
    ocp : TrackingOCP
    max_iter : int
        Iteration cap (the limit that binds in normal operation: deterministic).
    max_iter_cold : int, optional
        Iteration cap of a cold solve (``solve(..., cold=True)``: no shifted warm start, so
        far from the solution); None: ``max_iter``. A second nlpsol over the same callbacks.
    max_wall_time : float
        Wall-time cap per solve [s] (a safety net, set well above normal solve times, since a
        binding wall-time cap makes results depend on machine load).
    tol : float
        IPOPT's convergence tolerance.
    compile : bool or "auto"
        Generate C for the NLP callbacks and compile once into the cache (True; a
        :class:`~controllers.ocp.codegen.CompileError` if that fails), CasADi's VM (False),
        or compiled where a C compiler is found and the VM otherwise ("auto"); which one ran
        is ``compile_mode`` (:func:`~controllers.ocp.codegen.resolve_compile`).
    options : dict, optional
        Extra IPOPT options (``{"mu_init": ...}``), override the defaults.
    """

    name = "ipopt"

    def __init__(self, ocp: TrackingOCP, *, max_iter: int = 50, max_iter_cold: int | None = None,
                 max_wall_time: float = 1.0,
                 tol: float = 1e-4, compile: bool | str = False, options: dict | None = None):
        super().__init__(ocp)
        ipopt = {
            "print_level": 0, "sb": "yes", "max_iter": int(max_iter),
            "max_wall_time": float(max_wall_time), "tol": tol,
            "acceptable_tol": max(tol, 1e-4), "acceptable_iter": 5,
            # Warm start: keep the shifted primal-dual guess where it is (tiny bound pushes)
            # and start the barrier small; a cold mu_init=0.1 throws the guess away. The
            # slacks of the clearance constraints get a little room (1e-3): a constraint that
            # becomes active blocked the first steps at the boundary (fewer iterations with
            # the room, on TUNE_SEED problems).
            "warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
            "warm_start_bound_frac": 1e-6, "warm_start_slack_bound_push": 1e-3,
            "warm_start_slack_bound_frac": 1e-3, "warm_start_mult_bound_push": 1e-6,
            "mu_init": 1e-3, "mu_strategy": "adaptive", "nlp_scaling_method": "none",
            # tol 1e-4 (the scaled NLP error; the optimal cost barely moves) and no forced
            # iterative-refinement step (one is still taken when the residual asks for it):
            # faster than the previous settings on the recorded TUNE_SEED problems. The
            # default quality-function oracle stays: LOQO's barrier rule is cheaper per
            # iteration but has a long tail that hits the iteration cap (results/peers/
            # README.md, "Where IPOPT's time went"; results/solver_replay/ipopt/).
            "min_refinement_steps": 0,
            # MUMPS's own matrix scaling costs time here and changes no iteration count (the
            # KKT matrices of this OCP are well scaled).
            "linear_solver": "mumps", "mumps_scaling": 0, "mumps_permuting_scaling": 0,
        }
        ipopt.update(options or {})
        opts = {"ipopt": ipopt, "print_time": False, "error_on_fail": False,
                "calc_lam_p": False}
        so, self.compile_mode = resolve_compile(
            compile, lambda path: write_dependencies(
                path, ca.nlpsol("nlp_probe", "ipopt", ocp.nlp, opts)),
            "usvopt_ipopt", owner=type(self).__name__)
        self.solver = ca.nlpsol("nlp", "ipopt", str(so) if so else ocp.nlp, opts)
        self._fast = _BufferedSolver(self.solver)
        self._fast_cold = self._fast
        if max_iter_cold is not None and int(max_iter_cold) != int(max_iter):
            cold = {**opts, "ipopt": {**ipopt, "max_iter": int(max_iter_cold)}}
            self._fast_cold = _BufferedSolver(
                ca.nlpsol("nlp_cold", "ipopt", str(so) if so else ocp.nlp, cold))
            self.cold_start_cap = True
        self.compiled = self.compile_mode.compiled

    def solve(self, w0, lam_g0, lam_x0, p, lbw, ubw, *, cold: bool = False) -> SolveResult:
        fast = self._fast_cold if cold else self._fast
        w, f, _g, lam_x, lam_g, _lp = fast(w0, p, lbw, ubw, self.ocp.lbg, self.ocp.ubg,
                                           lam_x0, lam_g0)
        st = fast.stats()
        status = STATUS_CODES[_IPOPT_STATUS.get(st.get("return_status", ""), "other")]
        ok = bool(st.get("success", False)) and status == 0 and np.all(np.isfinite(w))
        return SolveResult(w.copy(), lam_g.copy(), lam_x.copy(), ok, status,
                           int(st.get("iter_count", -1)), f.item())
