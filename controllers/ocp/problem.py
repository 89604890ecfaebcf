"""A reusable tracking OCP over the shared vessel model, its solvers and an MPC controller.

Three layers, each usable alone:

:class:`TrackingOCP`
    The optimal control problem: horizon ``N`` stages, each a multiple ``stage_periods`` of
    the control period ``h``, multiple shooting with RK4 on
    :meth:`usvopt.model.VesselModel.rk4_expr` (the shared model, through a replaceable
    *dynamics hook*), least-squares cost terms (weighted by stage length), hard constraint
    terms, and soft obstacle-clearance constraints with exact-penalty slacks for the ``K``
    nearest obstacles (constant-velocity prediction, the rest padded far away). Built once, in
    SX.
:class:`IpoptSolver`, :class:`FatropSolver`, :class:`RTISolver`
    The same problem solved by IPOPT (``nlpsol``), by fatrop (on the lifted OCP), or by one
    real-time SQP iteration per step (Gauss-Newton Hessian, HPIPM / OSQP / qrqp with an
    iteration cap). Each can be compiled to C once into an on-disk cache keyed by a hash of
    the generated code (:func:`compile_cached`).
:class:`MPCController`
    A controller (``Cls(model, dt, **params)``, the usvopt contract) around an OCP and a
    solver: parameter packing, nearest-K obstacle selection, primal-dual warm start by shifting
    the last converged solution in time, bounded solve time, fallback to that plan on failure
    (never raising out of ``step``), and telemetry. ``nmpc``, ``nmpc-rti`` and ``gpmpc`` are
    thin configurations.

Decision variables and constraints are ordered stage by stage (``x_0, [ul_0,] u_0, s_0, x_1,
..., x_N``; per stage its gap-closing rows ``x_{k+1} - F_k(x_k, u_k)``, then its path
constraints), which keeps every Jacobian banded and is the stage structure fatrop and HPIPM
take.

References
----------
Diehl, Bock & Schloeder (2005), "A real-time iteration scheme for nonlinear optimization in
optimal feedback control", SIAM J. Control Optim. 43(5). Rawlings, Mayne & Diehl, *Model
Predictive Control*, 2nd ed., 2017, ch. 8 (multiple shooting, exact penalties).
Fossen 2021, eq. (6.3) (the model).
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import inspect
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

from usvopt._validation import check_choice, check_int, check_range, check_vector
from usvopt.angles import wrap
from usvopt.fastcall import FastFunction
from usvopt.interface import Command, Observation
from usvopt.metrics import APF_ACTIVE_KEY

from ..base import BaseController

__all__ = [
    "Stage", "TrackingOCP", "nominal_dynamics", "with_residual", "tracking_cost",
    "input_cost", "input_rate_cost", "SolveResult", "IpoptSolver", "FatropSolver", "RTISolver",
    "make_solver", "compile_cached", "cache_dir", "MPCParams", "MPCController", "STATUS_CODES",
    "default_clearance", "select_obstacles", "select_obstacle_slots", "obstacle_parameters",
    "stage_map", "ABS_SMOOTHING",
]

NX, NU = 6, 3
#: Parameters of one obstacle in the parameter vector: [p_x, p_y, v_x, v_y, r_req].
OBS_SIZE = 5
#: Where padded (absent) obstacles sit [m]: far enough that their constraint never binds.
FAR_AWAY = 1.0e4
#: QP solvers of :class:`RTISolver`.
QP_SOLVERS = ("qrqp", "osqp", "hpipm", "hpipm-direct")
#: A clearance multiplier above this counts as an active constraint (telemetry
#: ``apf_active``); an interior-point solution leaves inactive ones at ~1e-8.
ACTIVE_LAMBDA = 1e-3


# ============================================================================ problem
@dataclass(frozen=True)
class Stage:
    """Symbols of one node of the horizon, handed to cost and constraint terms.

    Attributes
    ----------
    k : int
        Node index, 0 .. N.
    N : int
        Horizon length.
    h : float
        Stage length [s].
    x : casadi.SX (6,)
        Predicted state [x, y, psi, u, v, r].
    u : casadi.SX (3,) or None
        Force applied over stage k [N, N, N m] (None at the terminal node).
    du : casadi.SX (3,) or None
        u_k - u_{k-1} (u_{-1} the force applied before the solve).
    eta_d, nu_d : casadi.SX (3,)
        Reference pose and body velocity R(psi_d)^T eta_d_dot at node k.
    p_user : casadi.SX
        The user's extra parameters (see ``TrackingOCP(n_user_params=)``).
    t : float
        Time of node k from the start of the horizon [s].
    h_stage : float or None
        Length of stage k [s] (a multiple of ``h``; None at the terminal node). The OCP
        weights the residuals of node k by sqrt(h_stage / h) itself (a rectangle-rule
        quadrature of the running cost), so terms need not look at it.
    """

    k: int
    N: int
    h: float
    x: Any
    u: Any
    du: Any
    eta_d: Any
    nu_d: Any
    p_user: Any
    t: float = 0.0
    h_stage: float | None = None

    @property
    def terminal(self) -> bool:
        return self.k == self.N

    def pose_error(self):
        """[x - x_d, y - y_d, wrap(psi - psi_d)] (the heading error wrapped, smooth)."""
        e = self.x[0:3] - self.eta_d
        return ca.vertcat(e[0], e[1], wrap(e[2]))

    def velocity_error(self):
        """nu - nu_d [m/s, m/s, rad/s]."""
        return self.x[3:6] - self.nu_d


#: A cost term maps a Stage to a least-squares residual r (cost 1/2 |r|^2) or None.
CostTerm = Callable[[Stage], Any]
#: A hard constraint term maps a Stage to (expr, lb, ub) or None.
ConstraintTerm = Callable[[Stage], Any]


def tracking_cost(q_pose: Sequence[float], q_vel: Sequence[float], *, stages: str = "running",
                  scale: float = 1.0) -> CostTerm:
    """Weighted pose and velocity error, 1/2 (e^T Q e + e_nu^T Q_nu e_nu) * scale.

    ``stages``: "running" (nodes 1 .. N-1; node 0 is the measured state, a constant) or
    "terminal" (node N).
    """
    w = np.sqrt(np.concatenate([q_pose, q_vel]) * scale)

    def term(s: Stage):
        if (stages == "terminal") != s.terminal or s.k == 0:
            return None
        return ca.DM(w) * ca.vertcat(s.pose_error(), s.velocity_error())

    return term


def input_cost(r_tau: Sequence[float]) -> CostTerm:
    """1/2 u^T R u on every stage with an input."""
    w = ca.DM(np.sqrt(np.asarray(r_tau, dtype=float)))
    return lambda s: None if s.u is None else w * s.u


def input_rate_cost(r_rate: Sequence[float]) -> CostTerm:
    """1/2 du^T R_d du, du = u_k - u_{k-1}, on every stage with an input."""
    w = ca.DM(np.sqrt(np.asarray(r_rate, dtype=float)))
    return lambda s: None if s.du is None else w * s.du


#: Smoothing width of |.| in the prediction model's damping [m/s, rad/s] (see
#: :meth:`usvopt.model.VesselModel.D_expr`): the exact |r| v, |v| r cross terms have
#: derivative jumps at r = 0, v = 0 on which IPOPT cycles until its iteration cap. The smoothed
#: model differs from the exact one by < 1e-5 m/s, rad/s in velocity per 0.1 s step.
ABS_SMOOTHING = 0.01


def nominal_dynamics(model, h: float, n_sub: int = 1, *, smooth: float = ABS_SMOOTHING) -> Callable:
    """The default dynamics hook: RK4 of the shared model over one stage, force held.

    Returns ``f(x, u, h=h) -> x_next`` on SX (no disturbance, no current: the controller's
    nominal model, its damping's |.| smoothed by ``smooth``, 0 for the exact model); the
    optional ``h`` [s] integrates over another stage length (one RK4 step of ``n_sub``
    sub-steps over it: RK4's error over 0.5 s of CyberShip II is below 1e-3 in every state).
    """
    h0 = h

    def f(x, u, h=h0):
        return model.rk4_expr(x, u, h, n_sub=n_sub, smooth=smooth)

    return f


def _accepts_h(fn: Callable) -> bool:
    """Whether a dynamics hook takes the stage length as keyword ``h``."""
    try:
        return "h" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def stage_map(dynamics: Callable, h: float, m: int) -> Callable:
    """``x_next = F_m(x, u)`` over a stage of ``m`` base steps ``h``, force held.

    A hook that takes ``h`` is called once with ``h = m * h``; any other hook (``f(x, u)``
    over one base step, e.g. a learned model trained on transitions of that length) is
    applied ``m`` times, which is exact for it.
    """
    if m == 1:
        return dynamics
    if _accepts_h(dynamics):
        return lambda x, u: dynamics(x, u, h=m * h)

    def rep(x, u):
        for _ in range(m):
            x = dynamics(x, u)
        return x

    return rep


def with_residual(model, h: float, residual: Callable, n_sub: int = 1, *,
                  smooth: float = ABS_SMOOTHING, hold: bool = False) -> Callable:
    """Dynamics hook for learned models: nominal RK4 plus a discrete velocity residual.

    x_next = F_nominal(x, u) + [0, 0, 0, h * r(x, u)], where ``residual(x, u)`` returns the
    (3,) body-acceleration residual [m/s^2, m/s^2, rad/s^2], i.e. the quantity
    (nu_next measured - nu_next nominal) / h that GP-MPC learns (Hewing et al. 2020, eq. 3:
    x+ = f(x, u) + B_d d(z)). Any SX expression works (a GP posterior mean, a network).
    With ``hold=False`` the hook takes no stage length: on a grid of longer stages the OCP
    applies it once per base step h (:func:`stage_map`), as the residual was learned. With
    ``hold=True`` the hook takes the stage length H (``f(x, u, h=H)``): the residual is
    evaluated once, at the stage's start, and held over the stage like the force,
    x_next = F_nominal(x, u; H) + [0, 0, 0, H r(x, u)] (one residual evaluation and one RK4
    step per stage instead of H / h of each). ``smooth``: see :func:`nominal_dynamics`.
    """
    nominal = nominal_dynamics(model, h, n_sub, smooth=smooth)
    h0 = h

    def f(x, u, h=h0):
        r = ca.vec(residual(x, u))
        return nominal(x, u, h=h) + ca.vertcat(ca.DM.zeros(3), h * r)

    # Without ``h`` in its signature, stage_map applies the hook once per base step.
    return f if hold else (lambda x, u: f(x, u))


def default_clearance() -> tuple[float, float]:
    """(d_safe, usv_radius) [m] of the Table 5 scenario ``sports-boundary-v1``.

    The controller does not know which scenario it runs in; its defaults follow the Table 5
    scenario, read from its definition so that a refinement there carries over.
    """
    from usvopt import scenarios

    sc = scenarios.make("sports-boundary-v1")
    return float(sc.d_safe), float(sc.usv_radius)


class TrackingOCP:
    """The tracking OCP with soft obstacle clearance, in stage-ordered multiple shooting.

    min   sum_k 1/2 |r_k(x_k, u_k)|^2 + sum_k (l1 1^T s_k + 1/2 l2 |s_k|^2)
    s.t.  x_0 = x_meas,  x_{k+1} = F(x_k, u_k),  -tau_max <= u_k <= tau_max,
          |p_k - o_{j,k}| >= r_j + m_k - s_{j,k},  s >= 0   (j = 1..K, k = 0..N-1),
          user constraints,

    o_{j,k} = o_j + k h v_j (constant-velocity prediction), r_j = obstacle radius + USV radius
    + d_safe, m_k an extra per-node margin (0 unless a caller tightens, e.g. GP-MPC's cautious
    variant). With l1 above the constraint multipliers the penalty is exact: the soft problem
    has the hard problem's solution whenever that is feasible (Rawlings et al. 2017, sec. 8.5).

    Parameters
    ----------
    model : VesselModel
        Nominal model (its ``tau_max`` gives the default input bounds).
    horizon : int
        N.
    step : float
        Stage length h [s] (the control period: the warm start shifts by one stage).
    costs : sequence of CostTerm
        Least-squares residual terms (:func:`tracking_cost`, :func:`input_cost`, ...).
    constraints : sequence of ConstraintTerm
        Hard constraints, (expr, lb, ub) per stage.
    n_obstacles : int
        K, the obstacles handled (nearest K; the rest ignored, absent ones padded).
    slack_l1, slack_l2 : float
        Exact (L1) and quadratic penalty weights on the clearance slacks [1/m, 1/m^2].
    dynamics : callable, optional
        ``f(x, u) -> x_next`` on SX; :func:`nominal_dynamics` when None.
    n_sub : int
        RK4 sub-steps per stage of the default dynamics.
    n_user_params : int
        Size of an extra parameter vector passed to terms as ``Stage.p_user``.

    Attributes
    ----------
    nlp : dict
        ``{"x", "p", "f", "g"}`` SX expressions for ``nlpsol``.
    residual : casadi.SX
        Stacked least-squares residuals (the Gauss-Newton part of f).
    n_w, n_g, n_p : int
    idx_x : ndarray (N + 1, 6), idx_u : ndarray (N, 3), idx_s : ndarray (N, K)
        Positions of states, inputs and slacks in w.
    lbg, ubg : ndarray (n_g,)
    equality : list of bool
    stage_w, stage_g : ndarray (n_w,), (n_g,)
        Stage of each variable / constraint (for the warm-start shift).
    """

    def __init__(self, model, *, horizon: int = 20, step: float = 0.1,
                 costs: Sequence[CostTerm] = (), constraints: Sequence[ConstraintTerm] = (),
                 n_obstacles: int = 3, slack_l1: float = 1e3, slack_l2: float = 1e2,
                 dynamics: Callable | None = None, n_sub: int = 1, n_user_params: int = 0,
                 stage_periods: int | Sequence[int] | None = None,
                 abs_smoothing: float = ABS_SMOOTHING,
                 lift_inputs: bool = False):
        N = self.N = check_int("TrackingOCP", "horizon", horizon, low=1)
        h = self.h = check_range("TrackingOCP", "step", step, low=0.0, low_open=True)
        K = self.K = check_int("TrackingOCP", "n_obstacles", n_obstacles, low=0)
        check_range("TrackingOCP", "slack_l1", slack_l1, low=0.0)
        check_range("TrackingOCP", "slack_l2", slack_l2, low=0.0)
        if stage_periods is None:
            stage_periods = 1
        if isinstance(stage_periods, (int, np.integer)) and not isinstance(stage_periods, bool):
            m = np.full(N, int(check_int("TrackingOCP", "stage_periods", stage_periods, low=1)))
        else:
            m = check_vector("TrackingOCP", "stage_periods", stage_periods, size=N, low=1)
            if np.any(m != np.round(m)):
                raise ValueError(f"TrackingOCP.stage_periods must be a positive integer or {N} "
                                 f"of them (one per stage); got {tuple(stage_periods)!r}")
        self.stage_periods = m = m.astype(int)
        #: Stage lengths h_k [s] and node times t_k from the horizon's start [s].
        self.hs = h * m
        self.tk = np.concatenate([[0.0], np.cumsum(self.hs)])
        self.model = model
        self.n_user = check_int("TrackingOCP", "n_user_params", n_user_params, low=0)
        check_range("TrackingOCP", "abs_smoothing", abs_smoothing, low=0.0)
        if dynamics is None:
            dynamics = nominal_dynamics(model, h, n_sub, smooth=abs_smoothing)
        x_sym, u_sym = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        # One SX Function per stage length, called on every stage of that length: the graph
        # holds N calls, expanded inline. F is the map over one base step h.
        self.F = ca.Function("F", [x_sym, u_sym], [dynamics(x_sym, u_sym)], ["x", "u"], ["x_next"])
        self.F_stage = {int(mk): self.F if mk == 1 else ca.Function(
            f"F{mk}", [x_sym, u_sym], [stage_map(dynamics, h, int(mk))(x_sym, u_sym)],
            ["x", "u"], ["x_next"]) for mk in sorted(set(m.tolist()))}

        # ---- parameters: x0, u_prev, reference (6 x N+1), obstacles (5 x K), margin, user
        x0 = ca.SX.sym("x0", NX)
        u_prev = ca.SX.sym("u_prev", NU)
        ref = ca.SX.sym("ref", 6, N + 1)
        obs = ca.SX.sym("obs", OBS_SIZE, K)
        margin = ca.SX.sym("margin", N + 1)
        p_user = ca.SX.sym("p_user", self.n_user)
        P = ca.vertcat(x0, u_prev, ca.vec(ref), ca.vec(obs), margin, p_user)
        self.n_p = P.numel()
        self.p_slices = {}
        off = 0
        for name, n in [("x0", NX), ("u_prev", NU), ("ref", 6 * (N + 1)), ("obs", OBS_SIZE * K),
                        ("margin", N + 1), ("user", self.n_user)]:
            self.p_slices[name] = slice(off, off + n)
            off += n

        X = [ca.SX.sym(f"x_{k}", NX) for k in range(N + 1)]
        U = [ca.SX.sym(f"u_{k}", NU) for k in range(N)]
        # Clearance slacks on nodes 0 .. N-1; the terminal node carries the terminal cost and
        # no clearance constraint (the node 0.3 s before it has one): structure-exploiting QP
        # solvers (HPIPM through CasADi) admit no terminal "controls".
        S = [ca.SX.sym(f"s_{k}", K) for k in range(N)]
        # Lifted previous inputs ul_k = u_{k-1} (extra states): the input-rate cost then
        # couples only variables of one stage, so the Hessian is block diagonal by stage, as
        # fatrop's Riccati recursion assumes (it drops cross-stage Hessian blocks silently).
        self.lifted = bool(lift_inputs)
        L = [ca.SX.sym(f"ul_{k}", NU) for k in range(N + 1)] if self.lifted else None
        nxs = NX + (NU if self.lifted else 0)
        w, stage_w = [], []
        g, lbg, ubg, stage_g, tag_g = [], [], [], [], []
        res, lin = [], []

        def add_g(expr, lb, ub, k, tag):
            n = expr.numel()
            g.append(expr)
            lbg.append(np.broadcast_to(np.asarray(lb, float).ravel(), (n,)))
            ubg.append(np.broadcast_to(np.asarray(ub, float).ravel(), (n,)))
            stage_g.extend([k] * n)
            tag_g.extend([f"{tag}{i}" for i in range(n)])

        for k in range(N + 1):
            term = k == N
            w += [X[k]] + ([L[k]] if self.lifted else []) + ([] if term else [U[k], S[k]])
            stage_w += [k] * (nxs + (0 if term else NU + K))
            if term:
                du = None
            elif self.lifted:
                du = U[k] - L[k]
            else:
                du = U[k] - (u_prev if k == 0 else U[k - 1])
            st = Stage(k=k, N=N, h=h, x=X[k], u=None if term else U[k], du=du,
                       eta_d=ref[0:3, k], nu_d=ref[3:6, k], p_user=p_user, t=float(self.tk[k]),
                       h_stage=None if term else float(self.hs[k]))
            # Rectangle rule: node k's running residuals stand for its stage of m_k steps.
            wk = 1.0 if term else float(m[k])
            # Stage k's gap-closing constraint x_{k+1} - F_k(x_k, u_k) = 0, then its path
            # constraints: the order (and sign) fatrop's stage structure asks for; the
            # Jacobian is banded either way.
            if not term:
                gap = X[k + 1] - self.F_stage[int(m[k])](X[k], U[k])
                if self.lifted:
                    gap = ca.vertcat(gap, L[k + 1] - U[k])
                add_g(gap, 0.0, 0.0, k, "dyn")
            if k == 0:
                add_g(ca.vertcat(X[0] - x0, L[0] - u_prev) if self.lifted else X[0] - x0,
                      0.0, 0.0, 0, "init")
            for j in range(0 if term else K):
                d = X[k][0:2] - (obs[0:2, j] + float(self.tk[k]) * obs[2:4, j])
                # eps keeps the distance differentiable if an obstacle centre is hit exactly.
                clear = ca.sqrt(ca.sumsqr(d) + 1e-6) - obs[4, j] - margin[k] + S[k][j]
                add_g(clear, 0.0, np.inf, k, f"obs{j}_")
            for c in constraints:
                out = c(st)
                if out is not None:
                    expr, lb, ub = out
                    add_g(ca.vec(ca.SX(expr)), lb, ub, k, f"user{id(c)}_")
            for c in costs:
                r = c(st)
                if r is not None:
                    res.append(ca.vec(r) * (np.sqrt(wk) if wk != 1.0 else 1.0))
            if K and not term:
                res.append(np.sqrt(slack_l2 * wk) * S[k])
                lin.append(slack_l1 * wk * ca.sum1(S[k]))

        self.w = ca.vertcat(*w)
        self.P = P
        self.g = ca.vertcat(*g)
        self.residual = ca.vertcat(*res) if res else ca.SX(0, 1)
        self.linear_cost = ca.sum1(ca.vertcat(*lin)) if lin else ca.SX(0)
        self.f = 0.5 * ca.sumsqr(self.residual) + self.linear_cost
        self.nlp = {"x": self.w, "p": P, "f": self.f, "g": self.g}
        self.n_w, self.n_g = self.w.numel(), self.g.numel()
        self.lbg = np.concatenate(lbg) if lbg else np.zeros(0)
        self.ubg = np.concatenate(ubg) if ubg else np.zeros(0)
        self.equality = [bool(lo == up) for lo, up in zip(self.lbg, self.ubg)]
        self.stage_w = np.asarray(stage_w)
        self.stage_g = np.asarray(stage_g)
        #: Rows of g that are clearance constraints.
        self.obs_rows = np.array([i for i, t in enumerate(tag_g) if t.startswith("obs")],
                                 dtype=int)
        #: The clearance rows of each obstacle slot (K, N).
        self.obs_slot_rows = np.array(
            [[i for i, t in enumerate(tag_g) if t.startswith(f"obs{j}_")] for j in range(K)],
            dtype=int).reshape(K, N)

        # Index maps (positions in w), from the symbols' own positions.
        pos = {}
        for i in range(self.n_w):
            pos[self.w[i].name()] = i
        self.idx_x = np.array([[pos[X[k][i].name()] for i in range(NX)] for k in range(N + 1)])
        self.idx_u = np.array([[pos[U[k][i].name()] for i in range(NU)] for k in range(N)])
        self.idx_s = np.array([[pos[S[k][j].name()] for j in range(K)] for k in range(N)],
                              dtype=int).reshape(N, K)
        #: Positions of the lifted previous inputs (N + 1, 3), empty unless ``lift_inputs``.
        self.idx_l = (np.array([[pos[L[k][i].name()] for i in range(NU)] for k in range(N + 1)])
                      if self.lifted else np.zeros((0, NU), dtype=int))
        tags_w = [self._tag_w(i) for i in range(self.n_w)]
        self._tags = {"w": (self.stage_w, tags_w), "g": (self.stage_g, tag_g)}
        self._shifts: dict = {}
        # Nearest-entry index maps by one base step (exact on a uniform grid), kept for
        # callers that index.
        self.shift_w = self._nearest(self._shift_map("w", 1))
        self.shift_g = self._nearest(self._shift_map("g", 1))
        self.tau_max = np.asarray(model.tau_max, dtype=float)

    def _tag_w(self, i: int) -> str:
        # Variable names are "<kind>_<k>_<i>" (SX.sym vectors name elements "x_3_0").
        name = self.w[i].name()
        kind, _, rest = name.partition("_")
        return kind + "_" + rest.partition("_")[2]

    def _shift_map(self, which: str, n: int):
        """(i0, i1, a, interpolating) of the shift by n base steps, computed once per n."""
        key = (which, n)
        m = self._shifts.get(key)
        if m is None:
            i0, i1, a = self._shift_interp(*self._tags[which], n * self.h)
            m = self._shifts[key] = (i0, i1, a, bool(np.any(a > 0)))
        return m

    def _shift_interp(self, stages: np.ndarray, tags: Sequence[str], delta: float):
        """The warm-start shift by ``delta`` [s] as (i0, i1, a): v_new = v[i0] + a (v[i1] -
        v[i0]).

        Each entry (stage k, tag) stands for a time: node quantities (states, slacks, path
        constraints) for t_k, the gap-closing constraint of stage k (its multiplier is the
        costate of node k + 1) for t_{k+1}, inputs for their stage's start t_k (held), lifted
        previous inputs of node k for t_{k-1} (held). The
        shifted entry takes the value of the same tag at t + h: linear interpolation between
        the two entries around it (inputs: the one in force then); past the horizon's end, the
        last entry is repeated. On a uniform grid of base steps this is the plain shift by
        one stage (a = 0, i0 the next stage's entry).
        """
        fam: dict[str, list] = {}
        for i, (k, t) in enumerate(zip(stages, tags)):
            fam.setdefault(t, []).append((int(k), i))
        n = len(tags)
        i0, i1, a = np.arange(n), np.arange(n), np.zeros(n)
        # t_{-1} = -h: the lifted input of node 0 (the force applied before the horizon).
        tk = np.concatenate([[-self.h], self.tk])
        for t, ent in fam.items():
            ent.sort()
            held = t.startswith(("u_", "ul_"))
            shift = 1 if t.startswith("dyn") else (-1 if t.startswith("ul_") else 0)
            times = np.array([tk[k + shift + 1] for k, _ in ent])
            idx = np.array([i for _, i in ent])
            for j, (k, i) in enumerate(ent):
                tn = times[j] + delta
                if tn >= times[-1] - 1e-12 or len(ent) == 1:
                    i0[i] = i1[i] = idx[-1] if tn >= times[-1] - 1e-12 else i
                    continue
                q = int(np.searchsorted(times, tn + 1e-12, side="right")) - 1
                frac = (tn - times[q]) / (times[q + 1] - times[q])
                if held or frac < 1e-12:
                    i0[i] = i1[i] = idx[q]
                else:
                    i0[i], i1[i], a[i] = idx[q], idx[q + 1], frac
        return i0, i1, a

    @staticmethod
    def _nearest(m) -> np.ndarray:
        i0, i1, a = m[:3]
        return np.where(a < 0.5, i0, i1)

    def shift(self, v: np.ndarray, which: str = "w", n: int = 1) -> np.ndarray:
        """A primal (``which="w"``, also for its bound multipliers) or constraint-multiplier
        (``"g"``) vector shifted by n base steps (see :meth:`_shift_interp`); a new array.

        Shift a plan by n steps at once rather than n times by one: with stages longer than
        a base step, each single shift looks up the input in force 0.1 s later in the same
        stage, so repeated single shifts would never advance it.
        """
        i0, i1, a, interp = self._shift_map(which, n)
        out = v[i0]
        if interp:
            out += a * (v[i1] - out)
        return out

    # ------------------------------------------------------------------ helpers
    def bounds(self, tau_max: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(lbw, ubw): |u| <= tau_max (the plant's limits), slacks >= 0, states free."""
        tm = self.tau_max if tau_max is None else np.asarray(tau_max, dtype=float)
        lbw = np.full(self.n_w, -np.inf)
        ubw = np.full(self.n_w, np.inf)
        lbw[self.idx_u] = -tm
        ubw[self.idx_u] = tm
        lbw[self.idx_s] = 0.0
        return lbw, ubw

    def initial_guess(self, x0: np.ndarray) -> np.ndarray:
        """A cold start: zero force, the state rolled out by the OCP's own dynamics."""
        w = np.zeros(self.n_w)
        F = {mk: FastFunction(f) for mk, f in self.F_stage.items()}
        x = np.asarray(x0, dtype=float).copy()
        for k in range(self.N + 1):
            w[self.idx_x[k]] = x
            if k < self.N:
                x = F[int(self.stage_periods[k])](x, np.zeros(NU)).copy()
        return w

    def structure(self) -> dict:
        """Per-stage sizes as structure-exploiting solvers (fatrop) describe an OCP.

        Stage k's "states" are x_k (with ``lift_inputs``, [x_k, ul_k]), its "controls" [u_k,
        s_k] (none at the terminal node), its path constraints all of stage k's rows but the
        gap-closing ones. Returns ``{"N", "nx", "nu", "ng"}`` with lists of length N + 1. Only
        a lifted OCP has the stage-wise block-diagonal Hessian such solvers assume (the
        input-rate cost couples u_{k-1} and u_k otherwise).
        """
        N = self.N
        nxs = NX + (NU if self.lifted else 0)
        nx = [nxs] * (N + 1)
        nu = [NU + self.K] * N + [0]
        ng = [int(np.sum(self.stage_g == k)) - (nxs if k < N else 0) for k in range(N + 1)]
        return {"N": N, "nx": nx, "nu": nu, "ng": ng}


# ============================================================================ solvers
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
_IPOPT_STATUS = {
    "Solve_Succeeded": "ok", "Solved_To_Acceptable_Level": "ok",
    "Maximum_Iterations_Exceeded": "max_iter", "Maximum_WallTime_Exceeded": "max_time",
    "Maximum_CpuTime_Exceeded": "max_time", "Infeasible_Problem_Detected": "infeasible",
    "Invalid_Number_Detected": "nan",
}


def cache_dir() -> Path:
    """Where compiled solvers are kept: ``$USVOPT_CACHE`` or ``~/.cache/usvopt``."""
    root = os.environ.get("USVOPT_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "usvopt"


#: C compiler flags of the cached builds (part of the cache key).
CFLAGS = ("-O1", "-fPIC", "-shared")


def compile_cached(generate: Callable[[str], None], name: str, *, cc: str = "gcc") -> Path:
    """Generate C code, compile it once, and return the shared library from the cache.

    ``generate(path)`` writes the C file. The key is a hash of the generated source, the
    compiler flags and the CasADi version, so an unchanged problem is compiled once and then
    reused across worker processes and runs; a file lock stops two workers compiling the same
    key at once, and the library is renamed into place atomically.

    Returns
    -------
    Path
        The ``.so`` file.
    """
    root = cache_dir()
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        src = Path(tmp) / f"{name}.c"
        cwd = os.getcwd()
        os.chdir(tmp)  # CasADi's generators write relative to the working directory
        try:
            generate(src.name)
        finally:
            os.chdir(cwd)
        code = src.read_bytes()
        key = hashlib.sha256(code + repr((CFLAGS, ca.__version__)).encode()).hexdigest()[:16]
        so = root / f"{name}_{key}.so"
        if so.exists():
            return so
        with open(root / f"{name}_{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not so.exists():
                part = Path(tmp) / f"{name}.so"
                subprocess.run([cc, *CFLAGS, str(src), "-o", str(part), "-lm"], check=True,
                               capture_output=True)
                os.replace(part, so)
    return so


class _BufferedSolver(FastFunction):
    """A FastFunction over an nlpsol that also returns the solver's statistics of the last
    call (they live in the buffer's memory, not in the Function's default one)."""

    __slots__ = ()

    def stats(self) -> dict:
        return self._buf.stats()


class _SolverBase:
    """Common interface: ``solve(w0, lam_g0, lam_x0, p, lbw, ubw) -> SolveResult``."""

    iterative = True

    def __init__(self, ocp: TrackingOCP):
        self.ocp = ocp
        self.lbg = ca.DM(ocp.lbg)
        self.ubg = ca.DM(ocp.ubg)


class IpoptSolver(_SolverBase):
    """IPOPT on the OCP, SX-expanded, warm-started primal and dual.

    Parameters
    ----------
    ocp : TrackingOCP
    max_iter : int
        Iteration cap (the limit that binds in normal operation: deterministic).
    max_wall_time : float
        Wall-time cap per solve [s] (a safety net, set well above normal solve times, since a
        binding wall-time cap makes results depend on machine load).
    tol : float
        IPOPT's convergence tolerance.
    compile : bool
        Generate C for the NLP callbacks and compile once into the cache.
    options : dict, optional
        Extra IPOPT options (``{"mu_init": ...}``), override the defaults.
    """

    name = "ipopt"

    def __init__(self, ocp: TrackingOCP, *, max_iter: int = 50, max_wall_time: float = 1.0,
                 tol: float = 1e-4, compile: bool = False, options: dict | None = None):
        super().__init__(ocp)
        ipopt = {
            "print_level": 0, "sb": "yes", "max_iter": int(max_iter),
            "max_wall_time": float(max_wall_time), "tol": tol,
            "acceptable_tol": max(tol, 1e-4), "acceptable_iter": 5,
            # Warm start: keep the shifted primal-dual guess where it is (tiny bound pushes)
            # and start the barrier small; a cold mu_init=0.1 throws the guess away. The
            # slacks of the clearance constraints get a little room (1e-3): a constraint that
            # becomes active blocked the first steps at the boundary (mean 6.2 -> 5.7
            # iterations, p95 15 -> 13 on a TUNE_SEED trial's 1,200 problems).
            "warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
            "warm_start_bound_frac": 1e-6, "warm_start_slack_bound_push": 1e-3,
            "warm_start_slack_bound_frac": 1e-3, "warm_start_mult_bound_push": 1e-6,
            "mu_init": 1e-3, "mu_strategy": "adaptive", "nlp_scaling_method": "none",
            # tol 1e-4 (the scaled NLP error; the optimal cost moves by < 1e-2 on objectives
            # of 10-100) and no forced iterative-refinement step (one is still taken when the
            # residual asks for it). On the 3,600 recorded problems of 3 TUNE_SEED trials
            # (python -m benchmarks.solver_replay ipopt): median 3.98 -> 3.20 ms, p95 9.53 ->
            # 8.01 ms against the previous settings; LOQO's barrier rule instead of the default
            # quality-function oracle: p95 7.25 ms but up to 44 iterations instead of 27 (it
            # hit the cap of 50 in 54 of Table 5's 120,000 steps).
            "min_refinement_steps": 0,
            # MUMPS's own matrix scaling costs about a quarter of a solve here and changes no
            # iteration count (the KKT matrices of this OCP are well scaled).
            "linear_solver": "mumps", "mumps_scaling": 0, "mumps_permuting_scaling": 0,
        }
        ipopt.update(options or {})
        opts = {"ipopt": ipopt, "print_time": False, "error_on_fail": False,
                "calc_lam_p": False}
        if compile:
            probe = ca.nlpsol("nlp_probe", "ipopt", ocp.nlp, opts)
            so = compile_cached(lambda fn: probe.generate_dependencies(fn), "usvopt_ipopt")
            self.solver = ca.nlpsol("nlp", "ipopt", str(so), opts)
        else:
            self.solver = ca.nlpsol("nlp", "ipopt", ocp.nlp, opts)
        self._fast = _BufferedSolver(self.solver)
        self.compiled = compile

    def solve(self, w0, lam_g0, lam_x0, p, lbw, ubw) -> SolveResult:
        w, f, _g, lam_x, lam_g, _lp = self._fast(w0, p, lbw, ubw, self.ocp.lbg, self.ocp.ubg,
                                                 lam_x0, lam_g0)
        st = self._fast.stats()
        status = STATUS_CODES[_IPOPT_STATUS.get(st.get("return_status", ""), "other")]
        ok = bool(st.get("success", False)) and status == 0 and np.all(np.isfinite(w))
        return SolveResult(w.copy(), lam_g.copy(), lam_x.copy(), ok, status,
                           int(st.get("iter_count", -1)), f.item())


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
        ``"hpipm-direct"``: HPIPM called directly (:mod:`controllers.hpipm_direct`: its
        structures allocated once, the stage blocks written by one Function, boxes only on
        the controls and the initial state) instead of through ``conic("hpipm")``.
    qp_max_iter : int
        QP iteration cap.
    qp_tol : float
        HPIPM's exit tolerance on complementarity (``res_m_max``; qrqp and OSQP keep their
        own).
    compile : bool
        Generate the whole step (linearisation and QP solver; qrqp only) as C and compile
        once into the cache.
    qp_options : dict, optional
    """

    name = "rti"
    iterative = False

    def __init__(self, ocp: TrackingOCP, *, qp_solver: str = "hpipm", qp_max_iter: int = 50,
                 qp_tol: float = 1e-4, compile: bool = False, qp_options: dict | None = None,
                 feas_tol: float = 1e-2, hess_reg: float = 1e-8):
        super().__init__(ocp)
        check_choice("RTISolver", "qp_solver", QP_SOLVERS, qp_solver)
        if qp_solver in ("hpipm", "hpipm-direct") and not ocp.lifted:
            raise ValueError(f"RTISolver with qp_solver={qp_solver!r} needs a TrackingOCP built "
                             "with lift_inputs=True (a stage-wise block-diagonal Hessian)")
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
        self.compiled = bool(compile)
        if qp_solver == "hpipm-direct":
            from .hpipm_direct import HpipmOcpSolver

            # Same settings as the "hpipm" branch below (speed_abs, mu0 = 100, res_m_max =
            # qp_tol), overridable through qp_options (the keywords of HpipmOcpSolver:
            # "mu0", "mode", "dual_eq", "eliminate_x0", "ipm", ...).
            dopts = {"mu0": 100.0, "mode": "speed_abs", **(qp_options or {})}
            self._direct = HpipmOcpSolver(ocp, H, grad, A, qp_max_iter=int(qp_max_iter),
                                          qp_tol=float(qp_tol), compile=compile, **dopts)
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
            # mu0 = 100 took 8 iterations instead of 11 on this problem's QPs. An RTI step
            # is one inexact Newton step of the NLP: its QP needs no 1e-8 complementarity
            # (speed_abs's exit test). Over the 2,400 QPs of 2 TUNE_SEED trials (python -m
            # benchmarks.solver_replay rti), at 1e-4 the first force moves by 0.020 N at p95,
            # against RTI's own distance from the converged NLP of 0.33 N at p95, and the
            # solve takes 0.45 instead of 0.58 ms (median).
            qopts.update({**ocp.structure(), "hpipm": {"iter_max": int(qp_max_iter),
                                                       "mode": "speed_abs", "mu0": 100.0,
                                                       "res_m_max": float(qp_tol)}})
        qopts.update(qp_options or {})
        self._qp_solver, self._qopts = qp_solver, qopts
        self._H_sp, self._A_sp = H.sparsity(), A.sparsity()
        if compile and qp_solver == "qrqp":
            # qrqp generates C: the whole step (linearisation, QP, update) is one library.
            self._lin = lin
            fn = self._build_step()
            so = compile_cached(lambda name: fn.generate(name, {"with_header": False}),
                                "usvopt_rti")
            self.step_fn = ca.external("usvopt_rti", str(so))
        else:
            if compile:
                # The linearisation compiled; the QP solver (a library) called from the step.
                so = compile_cached(lambda name: lin.generate(name, {"with_header": False}),
                                    "usvopt_rti_lin")
                lin = ca.external("rti_lin", str(so))
            self._lin = lin
            self.step_fn = self._build_step()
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
    tol : float
        fatrop's ``tolerance``.
    mu_init : float
        Initial barrier parameter.
    compile : bool
        Generate C for the NLP callbacks and compile once into the cache.
    options : dict, optional
        Extra fatrop options.
    """

    name = "fatrop"

    def __init__(self, ocp: TrackingOCP, *, max_iter: int = 50, tol: float = 1e-6,
                 mu_init: float = 1e-2, compile: bool = False, options: dict | None = None):
        super().__init__(ocp)
        if not ocp.lifted:
            raise ValueError("FatropSolver needs a TrackingOCP built with lift_inputs=True "
                             "(a stage-wise block-diagonal Hessian)")
        self._max_iter = int(max_iter)
        fopts = {"print_level": 0, "max_iter": int(max_iter), "tolerance": float(tol),
                 "mu_init": float(mu_init)}
        fopts.update(options or {})
        opts = {"print_time": False, "error_on_fail": False, "calc_lam_p": False,
                "structure_detection": "manual", **ocp.structure(), "fatrop": fopts}
        if compile:
            probe = ca.nlpsol("nlp_probe", "fatrop", ocp.nlp, {**opts, "expand": True})
            so = compile_cached(lambda fn: probe.generate_dependencies(fn), "usvopt_fatrop")
            # An external oracle is already expanded ("expand" would try to differentiate it).
            self.solver = ca.nlpsol("nlp", "fatrop", str(so), opts)
        else:
            self.solver = ca.nlpsol("nlp", "fatrop", ocp.nlp, {**opts, "expand": True})
        self._fast = _BufferedSolver(self.solver)
        self.compiled = compile

    def solve(self, w0, lam_g0, lam_x0, p, lbw, ubw) -> SolveResult:
        w, f, _g, lam_x, lam_g, _lp = self._fast(w0, p, lbw, ubw, self.ocp.lbg, self.ocp.ubg,
                                                 lam_x0, lam_g0)
        st = self._fast.stats()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(w)))
        it = int(st.get("iter_count", -1))
        status = 0 if ok else STATUS_CODES["max_iter" if it >= self._max_iter else "other"]
        return SolveResult(w.copy(), lam_g.copy(), lam_x.copy(), ok, status, it, f.item())


def make_solver(kind: str, ocp: TrackingOCP, **options):
    """Build a solver by name: ``"ipopt"``, ``"fatrop"`` or ``"rti"``."""
    cls = {"ipopt": IpoptSolver, "fatrop": FatropSolver, "rti": RTISolver}.get(kind)
    if cls is None:
        raise ValueError(f"make_solver: solver must be one of 'ipopt', 'fatrop', 'rti'; got {kind!r}")
    return cls(ocp, **options)


def select_obstacle_slots(snapshot, path: np.ndarray, tk: np.ndarray, K: int,
                          previous: np.ndarray | None = None) -> np.ndarray:
    """Which obstacles fill the OCP's K obstacle slots: the K nearest to a predicted path.

    Nearness is the smallest predicted clearance over the horizon, each obstacle moving at
    its measured velocity. Without ``previous`` the slots are in order of nearness. With it,
    an obstacle that was in slot j and is still among the K nearest keeps slot j, and the
    newcomers fill the freed slots in order of nearness. The OCP is the same either way (its
    clearance constraints are a set); the warm start is not: the shifted multipliers and
    slacks of slot j belong to the obstacle that was in it, so a reordering hands one
    obstacle's active constraint to another's row.

    Parameters
    ----------
    snapshot : ObstacleSnapshot
    path : ndarray (N + 1, 2)
        Predicted USV positions (the shifted previous plan) [m].
    tk : ndarray (N + 1,)
        Prediction times [s].
    K : int
    previous : ndarray (K,) of int, optional
        The slots of the previous call (indices into a snapshot of the same obstacles).

    Returns
    -------
    ndarray (K,) of int
        Snapshot index in each slot, -1 for an empty (padded) slot.
    """
    n = len(snapshot)
    if n == 0 or K == 0:
        return np.full(K, -1, dtype=int)
    # Positions as complex numbers x + iy (views, no copies): one array operation per step
    # of the prediction instead of one per axis (this runs every control step).
    p = np.ascontiguousarray(snapshot.p, dtype=float).view(complex)  # (n, 1)
    v = np.ascontiguousarray(snapshot.v, dtype=float).view(complex)
    q = np.ascontiguousarray(path, dtype=float).view(complex)  # (N + 1, 1)
    d = v * tk
    d += p
    d -= q.T
    dist = np.abs(d).min(axis=1)
    dist -= snapshot.radius
    # K is a handful: plain lists beat np.isin's overhead here.
    near = np.argsort(dist, kind="stable")[:K].tolist()
    if previous is None:
        return np.array(near + [-1] * (K - len(near)), dtype=int)
    out = [i if i in near else -1 for i in previous.tolist()]
    new = iter([i for i in near if i not in out])
    return np.array([next(new, -1) if i < 0 else i for i in out], dtype=int)


def obstacle_parameters(snapshot, slots: np.ndarray, r_extra: float) -> np.ndarray:
    """The OCP's obstacle parameters (5, K) for given slots; empty slots far away, radius 0.

    Returns
    -------
    ndarray (5, K)
        Columns [p_x, p_y, v_x, v_y, r_req], r_req = radius + ``r_extra`` [m].
    """
    n = len(snapshot)
    m = np.empty((n + 1, OBS_SIZE))
    m[:n, 0:2] = snapshot.p
    m[:n, 2:4] = snapshot.v
    np.add(snapshot.radius, r_extra, out=m[:n, 4])
    m[n, 0:2] = FAR_AWAY
    m[n, 2:] = 0.0
    return m[slots].T  # an empty slot (-1) takes the padding row, the last


def select_obstacles(snapshot, path: np.ndarray, tk: np.ndarray, K: int,
                     r_extra: float) -> np.ndarray:
    """The K obstacles nearest to a predicted path, in order of nearness, as OCP parameters.

    :func:`select_obstacle_slots` then :func:`obstacle_parameters` (``r_extra``: d_safe +
    USV radius, added to each obstacle radius [m]).

    Returns
    -------
    ndarray (5, K)
        Columns [p_x, p_y, v_x, v_y, r_req].
    """
    return obstacle_parameters(
        snapshot, select_obstacle_slots(snapshot, path, tk, K), r_extra)


# ============================================================================ controller
_NAN = float("nan")


class _ReferenceTable:
    """The reference [eta_d; nu_d] (6,) at the horizon's nodes t + t_k, for control instants t
    on the grid of the control period.

    Node times are multiples of the control period, so successive horizons share all but a
    few of them: the reference is sampled once per grid point, in blocks as time advances,
    and each step gathers its N + 1 columns (a 24-harmonic course costs some 800 SX
    instructions per point; 21 points per step were most of the Python glue). Off the grid
    (t not a multiple of the period) it is evaluated directly.
    """

    BLOCK = 256

    def __init__(self, reference, period: float, tk: np.ndarray):
        t = ca.SX.sym("t")
        eta, eta_dot, _ = reference.expr(t)
        c, s = ca.cos(eta[2]), ca.sin(eta[2])
        nu_d = ca.vertcat(c * eta_dot[0] + s * eta_dot[1], -s * eta_dot[0] + c * eta_dot[1],
                          eta_dot[2])
        one = ca.Function("ref1", [t], [ca.densify(ca.vertcat(eta, nu_d))])
        self._block = FastFunction(one.map(self.BLOCK))
        self._nodes = FastFunction(one.map(len(tk)))
        self.period = float(period)
        self.tk = np.asarray(tk, dtype=float)
        self._offs = np.round(self.tk / self.period).astype(int)
        self._on_grid = bool(np.allclose(self._offs * self.period, self.tk, rtol=0, atol=1e-12))
        self._vals = np.zeros((6, 0))

    def __call__(self, t: float) -> np.ndarray:
        """(6, N + 1), column k the reference at t + t_k (a view or a new array: copy it to
        keep it)."""
        j = t / self.period
        j0 = int(round(j))
        if not self._on_grid or j0 < 0 or abs(j - j0) > 1e-9:
            return self._nodes(np.reshape(t + self.tk, (1, -1))).copy()
        idx = j0 + self._offs
        need = int(idx[-1]) + 1
        while self._vals.shape[1] < need:
            n0 = self._vals.shape[1]
            blk = self._block(np.reshape((n0 + np.arange(self.BLOCK)) * self.period, (1, -1)))
            self._vals = np.hstack([self._vals, blk])
        return self._vals[:, idx]


@dataclass(frozen=True, kw_only=True)
class MPCParams:
    """Parameters of an :class:`MPCController` (defaults: the ``nmpc`` row of Table 5).

    Attributes
    ----------
    horizon : int
        N, the number of stages.
    stage_periods : int or tuple of N int
        Length of each stage in control periods (one int: all alike). Default 3: 20 stages of
        0.3 s, a 6 s horizon. Why: at the course's 0.3 m/s the required clearances (1.25-1.9
        m between centres) must be seen early enough to side-step, and CyberShip II, with
        1.5 N of sway force, needs some 5-6 s to move 0.5-1 m sideways; with the 2 s horizon
        of 20 x 0.1 s the vessel braked in front of obstacles, was caught by crossing boats
        and lost the course (e_rms 1.7 m on TUNE_SEED trial 0). Over 4 TUNE_SEED trials: 4 s
        e_rms 0.40 / e_max 1.18 m, 6 s 0.33 / 0.95, 8 s 0.32 / 0.91, a non-uniform grid
        (4 x 0.1, 4 x 0.2, 12 x 0.4 s) 0.34 / 0.98. RK4 over 0.3 s is within 1e-4 of the
        exact flow; the first stage's force is applied for one control period, then the
        problem is solved again.
    period_steps : int
        Control period in scenario base steps (10 x 0.01 s = 10 Hz).
    n_sub : int
        RK4 sub-steps per stage of the prediction model.
    abs_smoothing : float
        Smoothing width of |.| in the prediction model's damping [m/s, rad/s] (0: exact;
        :data:`ABS_SMOOTHING`).
    q_pose : tuple of 3 float
        Weights on the pose error [x, y, psi] [1/m^2, 1/m^2, 1/rad^2].
    q_vel : tuple of 3 float
        Weights on the velocity error [u, v, r].
    r_tau : tuple of 3 float
        Weights on the force [1/N^2, 1/N^2, 1/(N m)^2].
    r_rate : tuple of 3 float
        Weights on the force change per stage.
    terminal_scale : float
        Terminal weight = terminal_scale * [q_pose, q_vel] (a cost-to-go surrogate).
    n_obstacles : int
        K: the nearest obstacles (by predicted clearance over the horizon) in the OCP.
    d_safe, usv_radius : float, optional
        Safety distance and USV disc radius of the clearance constraint [m]; None takes the
        Table 5 scenario's values (:func:`default_clearance`).
    clearance_buffer : float
        Added to the required centre distance d_safe + r_obs + usv_radius [m]: the plan keeps
        the clearance at 0.3 s nodes of a nominal model, the plant meets waves, noise and
        its own parameters (without it the closed loop grazed d_safe by a few mm on most
        TUNE_SEED trials).
    slack_l1, slack_l2 : float
        Exact and quadratic penalty on clearance slacks (per control period of stage).
    solver : {"ipopt", "fatrop", "rti"}
        IPOPT, fatrop (:class:`FatropSolver`, on the lifted OCP) or one SQP iteration.
    max_iter : int
        Iteration cap of IPOPT / fatrop (the deterministic limit that binds).
    max_wall_time : float
        Wall-time cap per solve [s] (safety net only; see :class:`IpoptSolver`).
    nlp_tol : float
        Convergence tolerance of IPOPT (``tol``, the scaled NLP error) and fatrop
        (``tolerance``). 1e-4 moves the optimal cost by < 1e-2 on objectives of 10-100 and
        saves a quarter of IPOPT's time (see :class:`IpoptSolver`).
    qp_solver : {"qrqp", "osqp", "hpipm", "hpipm-direct"}
        QP solver of the RTI variant (``"hpipm-direct"``: HPIPM without CasADi's interface,
        see :class:`RTISolver`).
    qp_max_iter : int
        Its iteration cap.
    qp_tol : float
        HPIPM's exit tolerance on complementarity (``res_m_max``; the other QP solvers keep
        their own settings); see :class:`RTISolver`.
    compile : bool
        Compile the solver to C once into the on-disk cache (:func:`compile_cached`).
    warm_start : bool
        Start each solve from the shifted previous solution (False: a cold start every step,
        for ablations).
    """

    horizon: int = 20
    stage_periods: int | tuple[int, ...] = 3
    period_steps: int = 10
    n_sub: int = 1
    abs_smoothing: float = ABS_SMOOTHING
    q_pose: tuple[float, float, float] = (10.0, 10.0, 2.0)
    q_vel: tuple[float, float, float] = (1.0, 1.0, 0.2)
    r_tau: tuple[float, float, float] = (0.01, 0.01, 0.01)
    r_rate: tuple[float, float, float] = (0.1, 0.1, 0.1)
    terminal_scale: float = 10.0
    n_obstacles: int = 3
    d_safe: float | None = None
    usv_radius: float | None = None
    clearance_buffer: float = 0.05
    slack_l1: float = 1e3
    slack_l2: float = 1e2
    solver: str = "ipopt"
    max_iter: int = 50
    max_wall_time: float = 1.0
    nlp_tol: float = 1e-4
    qp_solver: str = "hpipm"
    qp_max_iter: int = 50
    qp_tol: float = 1e-4
    compile: bool = False
    warm_start: bool = True

    def __post_init__(self):
        check_int(self, "horizon", low=2, high=500)
        sp = self.stage_periods
        if isinstance(sp, (int, np.integer)) and not isinstance(sp, bool):
            check_int(self, "stage_periods", low=1, high=100)
            object.__setattr__(self, "stage_periods", int(sp))
        else:
            m = check_vector(self, "stage_periods", size=self.horizon, low=1)
            if np.any(m != np.round(m)):
                raise ValueError(f"{type(self).__name__}.stage_periods must be a positive "
                                 f"integer or {self.horizon} of them (one per stage); got {sp!r}")
            object.__setattr__(self, "stage_periods", tuple(int(v) for v in m))
        check_int(self, "period_steps", low=1)
        check_int(self, "n_sub", low=1, high=20)
        check_range(self, "abs_smoothing", low=0.0)
        for name in ("q_pose", "q_vel", "r_tau", "r_rate"):
            object.__setattr__(self, name, tuple(float(v) for v in check_vector(self, name, size=3, low=0.0)))
        check_range(self, "terminal_scale", low=0.0)
        check_int(self, "n_obstacles", low=0, high=50)
        if self.d_safe is None or self.usv_radius is None:
            d_safe, radius = default_clearance()
            if self.d_safe is None:
                object.__setattr__(self, "d_safe", d_safe)
            if self.usv_radius is None:
                object.__setattr__(self, "usv_radius", radius)
        check_range(self, "d_safe", low=0.0)
        check_range(self, "usv_radius", low=0.0)
        check_range(self, "clearance_buffer", low=0.0)
        check_range(self, "slack_l1", low=0.0)
        check_range(self, "slack_l2", low=0.0)
        check_choice(self, "solver", ("ipopt", "fatrop", "rti"))
        check_int(self, "max_iter", low=1)
        check_range(self, "max_wall_time", low=0.0, low_open=True)
        check_range(self, "nlp_tol", low=0.0, high=1.0, low_open=True)
        check_range(self, "qp_tol", low=0.0, high=1.0, low_open=True)
        check_choice(self, "qp_solver", QP_SOLVERS)
        check_int(self, "qp_max_iter", low=1)
        for name in ("compile", "warm_start"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"MPCParams.{name} must be True or False; got {getattr(self, name)!r}")


class MPCController(BaseController):
    """Receding-horizon controller over a :class:`TrackingOCP` and a solver.

    Subclasses configure it by overriding hooks, each a few lines:

    * :meth:`costs` - the cost terms (default: tracking, input, input rate, terminal);
    * :meth:`constraints` - hard constraint terms (default: none);
    * :meth:`dynamics` - the prediction model ``f(x, u) -> x_next`` (default: nominal RK4 of
      the shared model; GP-MPC returns :func:`with_residual`);
    * :meth:`clearance_margin` - per-node extra clearance (default: 0);
    * :meth:`build_solver` - another solver.

    Per step: the reference is sampled over the horizon, the K obstacles nearest to the
    previous plan (constant-velocity prediction) are packed, the previous primal-dual solution
    is shifted by one stage as the warm start, and the solver runs under its iteration cap.
    If it fails (cap reached, infeasible, NaN, exception), the shifted previous plan is
    applied and becomes the next warm start; the status goes to telemetry and ``step`` never
    raises. Telemetry keys: ``solver_ok``, ``solver_status`` (:data:`STATUS_CODES`),
    ``iterations``, ``fallback``, ``fallbacks`` (cumulative since reset), ``cost``,
    ``slack_max`` [m], ``clearance_pred`` [m] (minimum predicted clearance over the plan,
    beyond the required distance), ``solve_ms``, and ``apf_active``
    (:data:`usvopt.metrics.APF_ACTIVE_KEY`: 1 while a clearance constraint is active in the
    plan, the NMPC's counterpart of an avoidance layer being active, so that the settling time
    T_s is measured before the first avoidance for every row alike).
    """

    Params = MPCParams
    name = "mpc"

    def __init__(self, model, dt, **params):
        super().__init__(model, dt, **params)
        pr = self.params
        self.ocp = self.build_ocp()
        self.solver = self.build_solver(self.ocp)
        N = self.ocp.N
        self._tk = self.ocp.tk
        self._lbw, self._ubw = self.ocp.bounds(model.tau_max)
        self._tau_max = np.asarray(model.tau_max, dtype=float).copy()
        self._ref_fns: dict = {}
        self._p = np.zeros(self.ocp.n_p)
        self._sl = self.ocp.p_slices
        self._r_extra = pr.d_safe + pr.usv_radius + pr.clearance_buffer
        self._F = FastFunction(self.ocp.F)
        self.reset()

    # ------------------------------------------------------------------ hooks
    def costs(self) -> list:
        """Cost terms of the OCP (override to change the objective)."""
        pr = self.params
        return [
            tracking_cost(pr.q_pose, pr.q_vel),
            tracking_cost(pr.q_pose, pr.q_vel, stages="terminal", scale=pr.terminal_scale),
            input_cost(pr.r_tau),
            input_rate_cost(pr.r_rate),
        ]

    def constraints(self) -> list:
        """Hard constraint terms (none by default)."""
        return []

    def dynamics(self):
        """Prediction model ``f(x, u) -> x_next`` on SX; None: nominal RK4."""
        return None

    def n_user_params(self) -> int:
        """Size of the extra parameter vector of user terms."""
        return 0

    def user_params(self, obs: Observation) -> np.ndarray:
        """Values of the extra parameters at this step."""
        return np.zeros(0)

    def clearance_margin(self, obs: Observation, plan: np.ndarray | None) -> np.ndarray | None:
        """Extra clearance per node (N + 1,) [m], or None for none (e.g. GP-MPC's cautious
        tightening from the previous ``plan``'s predicted uncertainty)."""
        return None

    def build_ocp(self) -> TrackingOCP:
        pr = self.params
        return TrackingOCP(
            self.model, horizon=pr.horizon, step=self.period, stage_periods=pr.stage_periods,
            costs=self.costs(),
            constraints=self.constraints(), n_obstacles=pr.n_obstacles, slack_l1=pr.slack_l1,
            slack_l2=pr.slack_l2, dynamics=self.dynamics(), n_sub=pr.n_sub,
            n_user_params=self.n_user_params(), abs_smoothing=pr.abs_smoothing,
            lift_inputs=pr.solver == "fatrop" or (pr.solver == "rti"
                                                  and pr.qp_solver in ("hpipm", "hpipm-direct")),
        )

    def build_solver(self, ocp: TrackingOCP):
        pr = self.params
        if pr.solver == "rti":
            # hpipm_lib: a field of NMPCRTIParams (the RTI configuration) only.
            lib = getattr(pr, "hpipm_lib", None)
            opts = {"library": lib} if pr.qp_solver == "hpipm-direct" else None
            return RTISolver(ocp, qp_solver=pr.qp_solver, qp_max_iter=pr.qp_max_iter,
                             qp_tol=pr.qp_tol, compile=pr.compile, qp_options=opts)
        if pr.solver == "fatrop":
            return FatropSolver(ocp, max_iter=pr.max_iter, tol=pr.nlp_tol, compile=pr.compile)
        return IpoptSolver(ocp, max_iter=pr.max_iter, max_wall_time=pr.max_wall_time,
                           tol=pr.nlp_tol, compile=pr.compile)

    # ------------------------------------------------------------------ state
    def reset(self, *, seed: int | None = None) -> None:
        """Forget the warm start and the counters."""
        self._w = None
        self._lam_g, self._lam_x = self._cold_duals()
        # The last converged primal-dual solution and its age in control periods: a warm
        # start (and, after failures, the plan applied) is that solution shifted by age + 1.
        self._base = None
        self._age = 0
        # Obstacle slots of the solution in _base, and the snapshot length they index.
        self._base_slots, self._n_seen = None, -1
        self._fallbacks = 0
        self._fail_run = 0
        self.last_result: SolveResult | None = None
        if callable(getattr(self.solver, "reset", None)):
            self.solver.reset()

    def _cold_duals(self) -> tuple[np.ndarray, np.ndarray]:
        """Multipliers of a cold start: the slacks' lower bounds active at the penalty weight.

        An active-set QP solver (qrqp) started with every bound inactive adds one bound per
        iteration, so a cold start with K (N + 1) slacks at zero would use up its cap.
        """
        lam_x = np.zeros(self.ocp.n_w)
        lam_x[self.ocp.idx_s] = -self.params.slack_l1
        return np.zeros(self.ocp.n_g), lam_x

    @property
    def plan(self) -> dict | None:
        """The current plan: predicted states (N + 1, 6), forces (N, 3), slacks (N, K)."""
        if self._w is None:
            return None
        o = self.ocp
        return {"x": self._w[o.idx_x].copy(), "u": self._w[o.idx_u].copy(),
                "s": self._w[o.idx_s].copy()}

    def _reference(self, reference) -> "_ReferenceTable":
        table = self._ref_fns.get(reference)
        if table is None:
            table = self._ref_fns[reference] = _ReferenceTable(reference, self.period,
                                                               self.ocp.tk)
        return table

    # ------------------------------------------------------------------ step
    def step(self, obs: Observation) -> Command:
        o = self.ocp
        x = np.array(obs.x, dtype=float)
        if self._base is not None and not self.params.warm_start:
            self._w, self._base = None, None
            self._lam_g, self._lam_x = self._cold_duals()
        if self._base is not None:
            n = self._age + 1
            bw, blg, blx = self._base
            w0 = o.shift(bw, "w", n)
            lam_g0 = o.shift(blg, "g", n)
            lam_x0 = o.shift(blx, "w", n)
            # The measured heading is wrapped; the plan's is continuous: unwrap toward it.
            psi_plan = w0[o.idx_x[0, 2]]
            x[2] = psi_plan + wrap(x[2] - psi_plan)
        else:
            w0 = o.initial_guess(x)
            lam_g0, lam_x0 = self._lam_g, self._lam_x
        w0[o.idx_x[0]] = x
        if o.lifted:
            w0[o.idx_l[0]] = obs.tau_applied
        tm = np.asarray(obs.tau_max, dtype=float)
        if not np.array_equal(tm, self._tau_max):
            self._tau_max = tm.copy()
            self._lbw, self._ubw = o.bounds(tm)
        p = self._p
        sl = self._sl
        p[sl["x0"]] = x
        p[sl["u_prev"]] = obs.tau_applied
        p[sl["ref"]] = self._reference(obs.reference)(float(obs.t)).ravel(order="F")
        snap = obs.obstacles
        # Sticky slots only while the snapshot lists the same obstacles (its length is the
        # check available; the scenarios keep every obstacle in a fixed order).
        prev = self._base_slots if self._base is not None and len(snap) == self._n_seen else None
        slots = select_obstacle_slots(snap, w0[o.idx_x[:, 0:2]], self._tk, o.K, prev)
        if prev is not None:
            changed = np.flatnonzero(slots != prev)
            if len(changed):
                # A slot taken over by another obstacle: its shifted slacks and multipliers
                # were the old obstacle's; restart them as inactive (the cold start's values).
                lam_g0[o.obs_slot_rows[changed]] = 0.0
                w0[o.idx_s[:, changed]] = 0.0
                lam_x0[o.idx_s[:, changed]] = -self.params.slack_l1
        obs_par = obstacle_parameters(snap, slots, self._r_extra)
        p[sl["obs"]] = obs_par.ravel(order="F")
        margin = self.clearance_margin(obs, self._w)
        p[sl["margin"]] = 0.0 if margin is None else margin
        if o.n_user:
            p[sl["user"]] = self.user_params(obs)

        t0 = time.perf_counter()
        try:
            res = self.solver.solve(w0, lam_g0, lam_x0, p, self._lbw, self._ubw)
        except Exception:  # noqa: BLE001 - a solver exception is a failed solve, not a crash
            res = SolveResult(w0, lam_g0, lam_x0, False, STATUS_CODES["error"], 0, _NAN)
        solve_ms = (time.perf_counter() - t0) * 1e3
        # Whatever the solver says, a non-finite plan is a failure (user solvers included).
        if res.ok and not np.all(np.isfinite(res.w)):
            res = dataclasses.replace(res, ok=False, status=STATUS_CODES["nan"])
        self.last_result = res
        if res.ok:
            self._w, self._lam_g, self._lam_x = res.w, res.lam_g, res.lam_x
            self._base = (res.w, res.lam_g, res.lam_x)
            self._base_slots, self._n_seen = slots, len(snap)
            self._age = 0
            self._fail_run = 0
        else:
            self._fallbacks += 1
            self._fail_run += 1
            if self._base is None or self._age + 1 >= int(o.stage_periods.sum()):
                # The shifted plan is used up: start over from a cold guess next time.
                self._w, self._base = None, None
                self._lam_g, self._lam_x = self._cold_duals()
            else:
                self._age += 1
                self._w, self._lam_g, self._lam_x = w0, lam_g0, lam_x0
        if self._w is not None:
            tau = self._w[o.idx_u[0]].copy()
        else:
            tau = np.zeros(NU)
        tau = np.minimum(np.maximum(tau, -self._tau_max), self._tau_max)
        info = {
            "solver_ok": float(res.ok), "solver_status": float(res.status),
            "iterations": float(res.iterations), "fallback": float(not res.ok),
            "fallbacks": float(self._fallbacks), "cost": res.cost, "solve_ms": solve_ms,
            "slack_max": _NAN, "clearance_pred": _NAN, APF_ACTIVE_KEY: 0.0,
        }
        if self._w is not None and o.K:
            # Avoidance is "active" (as an APF layer's, which ends the settling-time window in
            # usvopt.metrics) while a clearance constraint shapes the plan: a multiplier > 0.
            info[APF_ACTIVE_KEY] = float(np.abs(self._lam_g[o.obs_rows]).max() > ACTIVE_LAMBDA)
            info["slack_max"] = float(self._w[o.idx_s].max())
            # Predicted clearance (K, N - 1) at nodes 1 .. N-1 (node 0 is the measurement,
            # node N unconstrained), the obstacles at constant velocity.
            tk = self._tk[1:-1]
            dx = obs_par[2:3].T * tk
            dx += obs_par[0:1].T
            dx -= self._w[o.idx_x[1:-1, 0]]
            dy = obs_par[3:4].T * tk
            dy += obs_par[1:2].T
            dy -= self._w[o.idx_x[1:-1, 1]]
            d = np.hypot(dx, dy)
            d -= obs_par[4:5].T
            info["clearance_pred"] = float(d.min())
        return Command(tau, info)
