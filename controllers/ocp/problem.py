"""The tracking OCP (:class:`TrackingOCP`), its cost and dynamics terms, and the reference
sampled on the horizon's nodes (:class:`_ReferenceTable`).

The problem: horizon ``N`` stages, each a multiple ``stage_periods`` of the control period
``h``, multiple shooting with RK4 on :meth:`usvopt.model.VesselModel.rk4_expr` (the shared
model, through a replaceable *dynamics hook*), least-squares cost terms (weighted by stage
length), hard constraint terms, and soft obstacle-clearance constraints with exact-penalty
slacks for the ``K`` nearest obstacles (constant-velocity prediction, the rest padded far
away). Built once, in SX.

Decision variables and constraints are ordered stage by stage (``x_0, [ul_0,] u_0, s_0, x_1,
..., x_N``; per stage its gap-closing rows ``x_{k+1} - F_k(x_k, u_k)``, then its path
constraints), which keeps every Jacobian banded and is the stage structure fatrop and HPIPM
take.

References
----------
Rawlings, Mayne & Diehl, *Model Predictive Control*, 2nd ed., 2017, ch. 8 (multiple shooting,
exact penalties). Fossen 2021, eq. (6.3) (the model).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

from usvopt.validation import check_int, check_range, check_vector
from usvopt.angles import wrap
from usvopt.fastcall import FastFunction

__all__ = [
    "Stage", "CostTerm", "ConstraintTerm", "TrackingOCP", "nominal_dynamics", "with_residual",
    "tracking_cost", "input_cost", "input_rate_cost", "stage_map", "ABS_SMOOTHING", "NX", "NU",
    "OBS_SIZE", "FAR_AWAY",
]

NX, NU = 6, 3
#: Parameters of one obstacle in the parameter vector: [p_x, p_y, v_x, v_y, r_req].
OBS_SIZE = 5
#: Where padded (absent) obstacles sit [m]: far enough that their constraint never binds.
FAR_AWAY = 1.0e4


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
#: model stays close to the exact one at this width (``tests/controllers/test_ocp_nmpc.py``,
#: ``test_ocp_dynamics_is_the_shared_rk4``, bounds the difference over one step).
ABS_SMOOTHING = 0.01


def nominal_dynamics(model, h: float, n_sub: int = 1, *, smooth: float = ABS_SMOOTHING) -> Callable:
    """The default dynamics hook: RK4 of the shared model over one stage, force held.

    Returns ``f(x, u, h=h) -> x_next`` on SX (no disturbance, no current: the controller's
    nominal model, its damping's |.| smoothed by ``smooth``, 0 for the exact model); the
    optional ``h`` [s] integrates over another stage length (one RK4 step of ``n_sub``
    sub-steps over it: CyberShip II's dynamics are slow enough for one RK4 step over stages of
    a few tenths of a second).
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



class _ReferenceTable:
    """The reference [eta_d; nu_d] (6,) at the horizon's nodes t + t_k, for control instants t
    on the grid of the control period.

    Node times are multiples of the control period, so successive horizons share all but a
    few of them: the reference is sampled once per grid point, in blocks as time advances,
    and each step gathers its N + 1 columns (a many-harmonic course is expensive per point,
    and evaluating every node at every step was most of the Python glue). Off the grid (t not
    a multiple of the period) it is evaluated directly.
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
