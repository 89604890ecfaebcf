"""The MPC controller over a :class:`~controllers.ocp.TrackingOCP` and a solver
(:class:`MPCController`) and its parameters (:class:`MPCParams`).

A controller in the usvopt contract (``Cls(model, dt, **params)``, usvopt/README.md,
'Controller contract'): parameter packing, nearest-K obstacle selection, primal-dual warm start
by shifting the last converged solution in time, bounded solve time, fallback to that plan on
failure (never raising out of ``step``), and telemetry. ``nmpc``, ``nmpc-rti`` and ``gpmpc``
are thin configurations.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from usvopt import scenarios
from usvopt.validation import check_choice, check_int, check_range, check_vector
from usvopt.angles import wrap
from usvopt.fastcall import FastFunction
from usvopt.interface import Command, Observation
from usvopt.metrics import APF_ACTIVE_KEY

from ..base import BaseController
from .obstacles import obstacle_parameters, select_obstacle_slots
from .problem import (
    ABS_SMOOTHING, NU, TrackingOCP, _ReferenceTable, input_cost, input_rate_cost, tracking_cost,
)
from .rti import QP_SOLVERS
from .solverbase import STATUS_CODES, SolveResult
from .solvers import SOLVERS

__all__ = ["MPCParams", "MPCController", "default_clearance", "ACTIVE_LAMBDA"]

#: A clearance multiplier above this counts as an active constraint (telemetry
#: ``apf_active``); an interior-point solution leaves inactive ones far below it.
ACTIVE_LAMBDA = 1e-3
_NAN = float("nan")


def default_clearance() -> tuple[float, float]:
    """(d_safe, usv_radius) [m] of the Table 5 scenario ``sports-boundary-v1``.

    The controller does not know which scenario it runs in; its defaults are the constants
    that scenario is defined with (:data:`usvopt.scenarios.D_SAFE`,
    :data:`usvopt.scenarios.USV_RADIUS`), so that a refinement there carries over.
    """
    return float(scenarios.D_SAFE), float(scenarios.USV_RADIUS)


@dataclass(frozen=True, kw_only=True)
class MPCParams:
    """Parameters of an :class:`MPCController` (defaults: the ``nmpc`` row of Table 5).

    Attributes
    ----------
    horizon : int
        N, the number of stages.
    stage_periods : int or tuple of N int
        Length of each stage in control periods (one int: all alike). Default 3: 20 stages of
        0.3 s, a 6 s horizon (why: :mod:`controllers.nmpc`; with 20 x 0.1 s the vessel braked
        in front of obstacles, was caught by crossing boats and lost the course on TUNE_SEED
        trials, and longer horizons or a non-uniform grid tracked no better). One RK4 step
        per 0.3 s stage is accurate enough for the prediction (:func:`nominal_dynamics`); the
        first stage's force is applied for one control period, then the problem is solved
        again.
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
        (``tolerance``). 1e-4: the optimal cost barely moves and IPOPT is faster than at 1e-6
        (see :class:`IpoptSolver`, results/peers/README.md, "Where IPOPT's time went").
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
        check_choice(self, "solver", tuple(SOLVERS))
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
            lift_inputs=self.solver_class().needs_lifted_inputs(**self.solver_options()),
        )

    def solver_class(self) -> type:
        """The solver class of ``params.solver`` (:data:`~controllers.ocp.SOLVERS`)."""
        return SOLVERS[self.params.solver]

    def solver_options(self) -> dict:
        """Constructor keywords of :meth:`solver_class`, from the parameters (override to add
        options of a configuration's own fields, as ``nmpc-rti`` does with ``hpipm_lib``)."""
        pr = self.params
        if pr.solver == "rti":
            return {"qp_solver": pr.qp_solver, "qp_max_iter": pr.qp_max_iter,
                    "qp_tol": pr.qp_tol, "compile": pr.compile, "qp_options": None}
        if pr.solver == "fatrop":
            return {"max_iter": pr.max_iter, "tol": pr.nlp_tol, "compile": pr.compile}
        return {"max_iter": pr.max_iter, "max_wall_time": pr.max_wall_time,
                "tol": pr.nlp_tol, "compile": pr.compile}

    def build_solver(self, ocp: TrackingOCP):
        """The solver: :meth:`solver_class` built with :meth:`solver_options`; the OCP was
        lifted or not as that class asked (:meth:`build_ocp`)."""
        return self.solver_class()(ocp, **self.solver_options())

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
        """One control step: warm start, parameters, solve, accept or fall back, the force.

        See the class docstring for the fallback rule and the telemetry keys."""
        x, w0, lam_g0, lam_x0 = self._warm_start(obs)
        self._update_bounds(obs)
        slots, obs_par = self._pack_parameters(obs, x, w0, lam_g0, lam_x0)
        res, solve_ms = self._solve(w0, lam_g0, lam_x0)
        self._accept(res, w0, lam_g0, lam_x0, slots, len(obs.obstacles))
        return Command(self._first_force(), self._telemetry(res, solve_ms, obs_par))

    def _warm_start(self, obs: Observation):
        """(x, w0, lam_g0, lam_x0): the measured state (its heading unwrapped toward the
        plan's) and the primal-dual guess, the last converged solution shifted by its age + 1
        control periods (a cold start without one, or with ``warm_start=False``)."""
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
        return x, w0, lam_g0, lam_x0

    def _update_bounds(self, obs: Observation) -> None:
        """The force bounds follow the plant's limits of this step (rebuilt when they change)."""
        tm = np.asarray(obs.tau_max, dtype=float)
        if not np.array_equal(tm, self._tau_max):
            self._tau_max = tm.copy()
            self._lbw, self._ubw = self.ocp.bounds(tm)

    def _pack_parameters(self, obs: Observation, x, w0, lam_g0, lam_x0):
        """Fill the parameter vector (state, applied force, reference, obstacles, margin, user
        values); returns (slots, obstacle parameters (5, K)). Slots taken over by another
        obstacle get their warm start (slacks, multipliers) reset in place."""
        o = self.ocp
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
        return slots, obs_par

    def _solve(self, w0, lam_g0, lam_x0) -> tuple[SolveResult, float]:
        """(result, solve time [ms]): the solver's call, timed alone; an exception or a
        non-finite plan is a failed solve."""
        t0 = time.perf_counter()
        try:
            res = self.solver.solve(w0, lam_g0, lam_x0, self._p, self._lbw, self._ubw)
        except Exception:  # noqa: BLE001 - a solver exception is a failed solve, not a crash
            res = SolveResult(w0, lam_g0, lam_x0, False, STATUS_CODES["error"], 0, _NAN)
        solve_ms = (time.perf_counter() - t0) * 1e3
        # Whatever the solver says, a non-finite plan is a failure (user solvers included).
        if res.ok and not np.all(np.isfinite(res.w)):
            res = dataclasses.replace(res, ok=False, status=STATUS_CODES["nan"])
        self.last_result = res
        return res, solve_ms

    def _accept(self, res: SolveResult, w0, lam_g0, lam_x0, slots, n_snap: int) -> None:
        """A converged solution becomes the plan and the base of the next warm starts; after a
        failure the shifted guess is the plan, until the base's horizon is used up."""
        if res.ok:
            self._w, self._lam_g, self._lam_x = res.w, res.lam_g, res.lam_x
            self._base = (res.w, res.lam_g, res.lam_x)
            self._base_slots, self._n_seen = slots, n_snap
            self._age = 0
            self._fail_run = 0
        else:
            self._fallbacks += 1
            self._fail_run += 1
            if self._base is None or self._age + 1 >= int(self.ocp.stage_periods.sum()):
                # The shifted plan is used up: start over from a cold guess next time.
                self._w, self._base = None, None
                self._lam_g, self._lam_x = self._cold_duals()
            else:
                self._age += 1
                self._w, self._lam_g, self._lam_x = w0, lam_g0, lam_x0

    def _first_force(self) -> np.ndarray:
        """The plan's first force (zero without a plan), clipped to the plant's limits [N, N,
        N m]."""
        if self._w is not None:
            tau = self._w[self.ocp.idx_u[0]].copy()
        else:
            tau = np.zeros(NU)
        return np.minimum(np.maximum(tau, -self._tau_max), self._tau_max)

    def _telemetry(self, res: SolveResult, solve_ms: float, obs_par: np.ndarray) -> dict:
        """The step's telemetry (keys in the class docstring)."""
        o = self.ocp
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
        return info
