"""The real-time iteration: one Gauss-Newton SQP step per control step (Diehl, Bock &
Schloeder 2005, SIAM J. Control Optim. 43(5)), its QP by HPIPM, OSQP or qrqp inside one CasADi
Function, or by HPIPM called directly (:mod:`controllers.ocp.hpipm_direct`)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from usvopt.validation import check_choice
from usvopt.fastcall import FastFunction

from .codegen import check_compile_option, resolve_compile, write_functions
from .hpipm_direct import HpipmOcpSolver
from .problem import TrackingOCP
from .solverbase import STATUS_CODES, SolveResult, _SolverBase

__all__ = ["RTISolver", "QP_SOLVERS"]

#: QP solvers of :class:`RTISolver`.
QP_SOLVERS = ("qrqp", "osqp", "hpipm", "hpipm-direct")
#: The QP solvers that take the OCP's stage structure, hence need the lifted OCP.
STRUCTURED_QP_SOLVERS = ("hpipm", "hpipm-direct")


class RTISolver(_SolverBase):
    """One real-time SQP iteration per control step (Diehl et al. 2005).

    At the shifted guess w the QP

        min 1/2 dw^T (J_r^T J_r) dw + grad f^T dw
        s.t. lbg - g(w) <= J_g dw <= ubg - g(w),  lbw - w <= dw <= ubw - w

    (Gauss-Newton Hessian from the least-squares residuals: positive semidefinite by
    construction, and independent of the multipliers; with the exact Hessian RTI can step into
    an obstacle) is built and solved inside one CasADi Function, so a step costs one call.
    The QP solver's iteration cap bounds the time; a QP result that violates its own
    constraints (cap reached mid-way, breakdown) or is not finite counts as a failure.

    Parameters
    ----------
    ocp : TrackingOCP
    qp_solver : {"qrqp", "osqp", "hpipm", "hpipm-direct"}
        ``"hpipm-direct"``: HPIPM called directly (:mod:`controllers.ocp.hpipm_direct`: its
        structures allocated once, the stage blocks written by one Function, boxes only on
        the controls and the initial state) instead of through ``conic("hpipm")``.
    qp_max_iter : int
        QP iteration cap.
    qp_tol : float
        HPIPM's exit tolerance on complementarity (``res_m_max``; qrqp and OSQP keep their
        own).
    compile : bool or "auto"
        Generate the linearisation (with qrqp: the whole step, QP solver included; with
        ``"hpipm-direct"``: its block Function) as C and compile once into the cache; True,
        False or "auto" as :class:`IpoptSolver`'s (``compile_mode`` says which ran).
    qp_options : dict, optional
    """

    name = "rti"
    iterative = False

    @classmethod
    def needs_lifted_inputs(cls, *, qp_solver: str = "hpipm", **options) -> bool:
        """HPIPM (either way) needs the lifted OCP: its Riccati recursion takes a Hessian
        block diagonal by stage; qrqp and OSQP take any sparsity."""
        return qp_solver in STRUCTURED_QP_SOLVERS

    @classmethod
    def _describe(cls, options: dict) -> str:
        return f"RTISolver with qp_solver={options.get('qp_solver', 'hpipm')!r}"

    def __init__(self, ocp: TrackingOCP, *, qp_solver: str = "hpipm", qp_max_iter: int = 50,
                 qp_tol: float = 1e-4, compile: bool | str = False,
                 qp_options: dict | None = None,
                 feas_tol: float = 1e-2, hess_reg: float = 1e-8):
        check_choice("RTISolver", "qp_solver", QP_SOLVERS, qp_solver)
        super().__init__(ocp, qp_solver=qp_solver)
        w, P = ocp.w, ocp.P
        Jr = ca.jacobian(ocp.residual, w)
        H = ca.mtimes(Jr.T, Jr)
        # A tiny diagonal keeps the reduced Hessian regular on variables without a residual
        # (x_0, fixed by its equality anyway).
        H = H + hess_reg * ca.SX.eye(ocp.n_w)
        # grad f = J_r^T r + grad(linear part): the residual Jacobian is evaluated once.
        grad = ca.mtimes(Jr.T, ocp.residual) + ca.gradient(ocp.linear_cost, w)
        A = ca.jacobian(ocp.g, w)
        self.feas_tol = feas_tol
        self.infeas = np.nan
        self._qp_solver = qp_solver
        check_compile_option(type(self).__name__, compile)
        if qp_solver == "hpipm-direct":
            # Same settings as the "hpipm" branch below (speed_abs, mu0 = 100, res_m_max =
            # qp_tol), overridable through qp_options (the keywords of HpipmOcpSolver:
            # "mu0", "mode", "dual_eq", "eliminate_x0", "ipm", ...).
            dopts = {"mu0": 100.0, "mode": "speed_abs", **(qp_options or {})}
            self._direct = HpipmOcpSolver(ocp, H, grad, A, qp_max_iter=int(qp_max_iter),
                                          qp_tol=float(qp_tol), compile=compile, **dopts)
            self.compile_mode = self._direct.compile_mode
            self.compiled = self.compile_mode.compiled
            return
        self._direct = None
        lin = ca.Function("rti_lin", [w, P], [H, grad, ocp.g, A, ocp.f],
                          ["w", "p"], ["H", "grad", "g", "A", "f"]).expand()
        qopts = {"error_on_fail": False}
        if qp_solver == "qrqp":
            qopts.update({"max_iter": int(qp_max_iter), "print_iter": False,
                          "print_header": False, "print_info": False})
        elif qp_solver == "osqp":
            qopts.update({"osqp": {"max_iter": int(qp_max_iter), "verbose": False,
                                   "eps_abs": 1e-5, "eps_rel": 1e-5, "polish": True},
                          "warm_start_primal": True, "warm_start_dual": True})
        else:
            # Riccati-based interior point over the stages (the QP solver of acados's RTI);
            # mu0 = 100 takes fewer iterations than the default on this problem's QPs
            # (results/peers/README.md, "What did not work"). An RTI step is one inexact
            # Newton step of the NLP: its QP needs no 1e-8 complementarity (speed_abs's exit
            # test); at qp_tol 1e-4 the first force moves far less than RTI's own distance
            # from the converged NLP, and the solve is faster (results/solver_replay/rti/).
            qopts.update({**ocp.structure(), "hpipm": {"iter_max": int(qp_max_iter),
                                                       "mode": "speed_abs", "mu0": 100.0,
                                                       "res_m_max": float(qp_tol)}})
        qopts.update(qp_options or {})
        self._qp_solver, self._qopts = qp_solver, qopts
        self._H_sp, self._A_sp = H.sparsity(), A.sparsity()
        if compile is not False and qp_solver == "qrqp":
            # qrqp generates C: the whole step (linearisation, QP, update) is one library.
            self._lin = lin
            fn = self._build_step()
            so, self.compile_mode = resolve_compile(
                compile, lambda path: write_functions(path, fn), "usvopt_rti")
            self.step_fn = ca.external("usvopt_rti", str(so)) if so else fn
        else:
            # The linearisation compiled; the QP solver (a library) called from the step.
            so, self.compile_mode = resolve_compile(
                compile, lambda path: write_functions(path, lin),
                "usvopt_rti_lin")
            self._lin = ca.external("rti_lin", str(so)) if so else lin
            self.step_fn = self._build_step()
        self.compiled = self.compile_mode.compiled
        self._fast = FastFunction(self.step_fn)

    def _build_step(self) -> ca.Function:
        """The step Function: linearisation, QP, update (one call per control step)."""
        ocp, lin = self.ocp, self._lin
        qp = ca.conic("rti_qp", self._qp_solver, {"h": self._H_sp, "a": self._A_sp}, self._qopts)
        wm, pm = ca.MX.sym("w", ocp.n_w), ca.MX.sym("p", ocp.n_p)
        lbw, ubw = ca.MX.sym("lbw", ocp.n_w), ca.MX.sym("ubw", ocp.n_w)
        lbg, ubg = ca.MX.sym("lbg", ocp.n_g), ca.MX.sym("ubg", ocp.n_g)
        lam_x0, lam_g0 = ca.MX.sym("lam_x0", ocp.n_w), ca.MX.sym("lam_g0", ocp.n_g)
        Hm, gm, gv, Am, fv = lin(wm, pm)
        sol = qp(h=Hm, g=gm, a=Am, lba=lbg - gv, uba=ubg - gv, lbx=lbw - wm, ubx=ubw - wm,
                 lam_a0=lam_g0, lam_x0=lam_x0)
        dw = sol["x"]
        Adw = ca.mtimes(Am, dw)
        # Violation of the QP's own constraints by its result: > tol means the QP failed.
        viol = ca.mmax(ca.vertcat(ca.fmax(lbg - gv - Adw, 0), ca.fmax(Adw - ubg + gv, 0),
                                  ca.fmax(lbw - wm - dw, 0), ca.fmax(dw - ubw + wm, 0)))
        # Infeasibility of the linearisation point (RTI's running convergence measure).
        gap = ca.mmax(ca.vertcat(ca.fmax(lbg - gv, 0), ca.fmax(gv - ubg, 0)))
        return ca.Function(
            "usvopt_rti", [wm, pm, lbw, ubw, lbg, ubg, lam_x0, lam_g0],
            [wm + dw, sol["lam_x"], sol["lam_a"], fv, viol, gap],
            ["w", "p", "lbw", "ubw", "lbg", "ubg", "lam_x0", "lam_g0"],
            ["w_next", "lam_x", "lam_g", "f", "qp_viol", "infeas"],
        )

    def reset(self) -> None:
        """Fresh QP solver memory: OSQP keeps its data scaling and step size from the first
        QP it saw, so a run would depend on the runs before it. qrqp and HPIPM keep nothing."""
        if self._qp_solver == "osqp":
            self.step_fn = self._build_step()
            self._fast = FastFunction(self.step_fn)

    def solve(self, w0, lam_g0, lam_x0, p, lbw, ubw) -> SolveResult:
        if self._direct is not None:
            return self._solve_direct(w0, p, lbw, ubw)
        w, lam_x, lam_g, f, viol, infeas = self._fast(w0, p, lbw, ubw, self.ocp.lbg,
                                                      self.ocp.ubg, lam_x0, lam_g0)
        self.infeas = infeas.item()
        finite = bool(np.all(np.isfinite(w)))
        ok = finite and viol.item() <= self.feas_tol
        status = 0 if ok else STATUS_CODES["nan" if not finite else "qp_fail"]
        return SolveResult(w.copy(), lam_g.copy(), lam_x.copy(), ok, status, 1, f.item())

    def _solve_direct(self, w0, p, lbw, ubw) -> SolveResult:
        d = self._direct
        w, lam_x, lam_g, f, viol, infeas = d.solve(w0, p, lbw, ubw)
        self.infeas = float(infeas)
        finite = viol != np.inf  # inf unless the whole result is finite
        # HPIPM's flag: 0 converged, 1 iteration cap (then judged by the violation alone),
        # 2 minimum step, 3 NaN, 4 inconsistent equalities.
        ok = finite and viol <= self.feas_tol and d.status in (0, 1)
        status = 0 if ok else STATUS_CODES["nan" if not finite else "qp_fail"]
        return SolveResult(w.copy(), lam_g.copy(), lam_x.copy(), ok, status, 1, float(f))
