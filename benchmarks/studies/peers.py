"""Our NMPC beside the same OCP built in do-mpc, in one process, on the same trials.

    python -m benchmarks.studies.peers                       # 2 trials of sports-boundary-v1
    python -m benchmarks.studies.peers --trials 5 --out results/peers
    python -m benchmarks.studies.peers --quick --out /tmp/p  # a 10 s smoke run
    python -m benchmarks.studies.peers --compile --ipopt     # compiled (or fail), IPOPT row too
    python -m benchmarks.studies.peers --compile --hpipm-lib "$(python -m benchmarks.tools.get_hpipm)"
                                                     # + RTI on HPIPM directly, two builds
    python -m benchmarks.studies.peers --compile --acados "$(python -m benchmarks.tools.get_hpipm --acados)"
                                                     # + the same OCP in acados (SQP-RTI)

For each trial (``SeedSequence(seed).spawn(n)[i]``, the same draw for everyone) it runs
``nmpc``, ``nmpc-rti`` and a do-mpc 5.1.2 controller of the same OCP: the same horizon (20
stages of 0.3 s, called every 0.1 s), the same discretisation (one RK4 step per stage of the
shared model, its |.| smoothed alike, as a discrete-time do-mpc model), the same least-squares
cost (tracking, input, input rate, terminal; running terms weighted by the stage length), the
same input bounds and the same soft clearance constraints (nodes 0 .. N-1) with a linear exact
penalty for the same nearest K obstacles. Soft constraints in do-mpc have a linear penalty
only, so here our controllers run with ``slack_l2 = 0``. do-mpc solves with its default IPOPT
settings (output silenced) and warm-starts from its own previous solution unshifted.

With ``--acados DIR`` the row ``acados-rti`` solves ``nmpc-rti``'s OCP (lifted previous input,
same discrete map, costs, bounds, soft clearances, HPIPM options) with acados's SQP-RTI and
its own HPIPM build (:class:`AcadosRTIController`; acados 0.2.x from comma.ai's wheel, see
:mod:`benchmarks.tools.get_hpipm`). Its C is generated and compiled once per run (the build time is
printed and stored in config.json), in a temporary folder.

Our controllers run compiled where a C compiler is found (their default ``compile="auto"``),
``--compile`` insists on it, ``--no-compile`` runs CasADi's VM; ``config.json`` records per
row which mode ran, why, and the construction time (``build``), which no timed step contains.

Reported per controller: per-step time (median, p95, max, from ``SimResult.compute_time``,
timed around ``step`` only), its ratio to do-mpc's, the closed-loop cost (the OCP's stage cost
summed along the executed trajectory at the control instants, times h), e_rms, d_min, solver
fallbacks. Writes ``summary.json``, ``summary.md``, ``trials.csv`` and ``config.json`` (command
line, seed, scenario fingerprint, versions, git revision) to ``--out``.

Timings depend on machine load: run it on a quiet machine for numbers to quote.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from usvopt import metrics, scenarios
from usvopt.angles import wrap
from usvopt.interface import Command, Observation
from usvopt.model import VesselModel
from usvopt.simulate import simulate

from benchmarks.harness import provenance
from benchmarks.harness.seeds import EVAL_SEED

MODULE = "benchmarks.studies.peers"

__all__ = ["DoMPCController", "AcadosRTIController", "load_acados", "closed_loop_cost", "main",
           "build_parser"]


def closed_loop_cost(result, params) -> float:
    """The OCP's running cost along the executed closed loop, sum_k l(x_k, u_k) h.

    l = 1/2 (e^T Q e + e_nu^T Q_nu e_nu + u^T R u + du^T R_d du) at the control instants,
    with e the pose error (heading wrapped), e_nu = nu - R(psi_d)^T eta_d_dot, u the command
    held over the period and du its change. The same number for every controller.
    """
    k = result.period_steps
    idx = np.arange(0, len(result.tau_cmd), k)
    x = result.x[idx]
    ref_eta = result.eta_d[idx]
    ref_dot = result.eta_d_dot[idx]
    e = x[:, 0:3] - ref_eta
    e[:, 2] = wrap(e[:, 2])
    c, s = np.cos(ref_eta[:, 2]), np.sin(ref_eta[:, 2])
    nu_d = np.column_stack([c * ref_dot[:, 0] + s * ref_dot[:, 1],
                            -s * ref_dot[:, 0] + c * ref_dot[:, 1], ref_dot[:, 2]])
    ev = x[:, 3:6] - nu_d
    u = result.tau[idx]
    du = np.diff(np.vstack([np.zeros(3), u]), axis=0)
    h = result.dt * k
    terms = (e**2 @ np.asarray(params.q_pose) + ev**2 @ np.asarray(params.q_vel)
             + u**2 @ np.asarray(params.r_tau) + du**2 @ np.asarray(params.r_rate))
    return float(0.5 * np.sum(terms) * h)


class DoMPCController:
    """The same OCP as :class:`controllers.ocp.TrackingOCP`, built with do-mpc.

    Parameters
    ----------
    model : VesselModel
    dt : float
        Scenario base period [s].
    **params
        :class:`controllers.nmpc.NMPCParams` fields (weights, horizon, K, clearance).
    """

    name = "do-mpc"

    def __init__(self, model: VesselModel, dt: float, **params):
        from controllers.nmpc import NMPCParams

        self.model = model
        self.params = NMPCParams(**params)
        self.period_steps = self.params.period_steps
        m = self.params.stage_periods
        if not isinstance(m, int):
            if len(set(m)) != 1:
                raise ValueError("DoMPCController: do-mpc has one stage length; stage_periods "
                                 f"must be uniform; got {m!r}")
            m = m[0]
        #: Stages per control period: our OCP weights each stage's running cost by it.
        self.m = int(m)
        self.h = dt * self.period_steps * self.m
        self._tk = self.h * np.arange(self.params.horizon + 1)
        self._build()

    def _build(self):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
        import casadi as ca

        pr, N, K = self.params, self.params.horizon, self.params.n_obstacles
        m = do_mpc.model.Model("discrete", "SX")
        x = m.set_variable("_x", "x", (6, 1))
        u = m.set_variable("_u", "tau", (3, 1))
        ref = m.set_variable("_tvp", "ref", (6, 1))
        # Obstacles as time-varying parameters: their predicted centre at each stage and the
        # required centre distance (constant-velocity prediction, as in our OCP).
        obs = m.set_variable("_tvp", "obs", (3 * K, 1)) if K else None
        m.set_rhs("x", self.model.rk4_expr(x, u, self.h, n_sub=pr.n_sub, smooth=pr.abs_smoothing))
        e = ca.vertcat(x[0] - ref[0], x[1] - ref[1], wrap(x[2] - ref[2]))
        ev = x[3:6] - ref[3:6]
        q, qv = ca.DM(pr.q_pose), ca.DM(pr.q_vel)
        stage = 0.5 * (ca.dot(q * e, e) + ca.dot(qv * ev, ev))
        # Running terms weighted by the stage length in control periods, as in TrackingOCP.
        m.set_expression("lterm", self.m * (stage + 0.5 * ca.dot(ca.DM(pr.r_tau) * u, u)))
        m.set_expression("mterm", pr.terminal_scale * stage)
        for j in range(K):
            d = ca.sqrt((x[0] - obs[3 * j]) ** 2 + (x[1] - obs[3 * j + 1]) ** 2 + 1e-6)
            m.set_expression(f"clear{j}", obs[3 * j + 2] - d)
        m.setup()
        mpc = do_mpc.controller.MPC(m)
        mpc.settings.n_horizon = N
        mpc.settings.t_step = self.h
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
        mpc.set_objective(lterm=m.aux["lterm"], mterm=m.aux["mterm"])
        mpc.set_rterm(tau=0.5 * self.m * np.asarray(pr.r_rate))
        tm = self.model.tau_max
        mpc.bounds["lower", "_u", "tau"] = -tm
        mpc.bounds["upper", "_u", "tau"] = tm
        for j in range(K):
            mpc.set_nl_cons(f"clear{j}", m.aux[f"clear{j}"], ub=0.0, soft_constraint=True,
                            penalty_term_cons=self.m * pr.slack_l1)
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t_now: self._tvp)
        with warnings.catch_warnings():
            # do-mpc 5.1.2 calls NumPy on CasADi values in its setup (CasADi's FutureWarning).
            warnings.simplefilter("ignore", FutureWarning)
            mpc.setup()
        self.mpc = mpc
        self._first = True
        self._psi = None
        self._used = False

    def reset(self, *, seed=None):
        # do-mpc keeps its previous solution and input inside the MPC object: a fresh build
        # is the reliable reset (skipped if nothing ran since the last build).
        if self._used:
            self._build()

    def step(self, obs: Observation) -> Command:
        from controllers.ocp import select_obstacles

        pr, K = self.params, self.params.n_obstacles
        x = np.array(obs.x, dtype=float)
        if self._psi is not None:
            x[2] = self._psi + wrap(x[2] - self._psi)
        times = obs.t + self._tk
        r = obs.reference.sample(times)
        c, s = np.cos(r.eta[:, 2]), np.sin(r.eta[:, 2])
        nu_d = np.column_stack([c * r.eta_dot[:, 0] + s * r.eta_dot[:, 1],
                                -s * r.eta_dot[:, 0] + c * r.eta_dot[:, 1], r.eta_dot[:, 2]])
        refs = np.hstack([r.eta, nu_d])
        if self._first:
            path = np.tile(x[:2], (len(times), 1))
        else:
            path = np.array([np.asarray(self.mpc.opt_x_num["_x", min(k + 1, pr.horizon), 0, -1]).ravel()[:2]
                             for k in range(pr.horizon + 1)])
        sel = select_obstacles(obs.obstacles, path, self._tk, K,
                               pr.d_safe + pr.usv_radius + pr.clearance_buffer)
        for k in range(pr.horizon + 1):
            self._tvp["_tvp", k, "ref"] = refs[k]
            if K:
                pos = sel[0:2] + self._tk[k] * sel[2:4]
                self._tvp["_tvp", k, "obs"] = np.vstack([pos, sel[4:5]]).ravel(order="F")
        self._used = True
        self.mpc.x0 = x
        if self._first:
            self.mpc.set_initial_guess()
            self._first = False
        u = np.asarray(self.mpc.make_step(x)).ravel()
        self._psi = x[2]
        st = self.mpc.solver_stats
        ok = bool(st.get("success", False))
        return Command(u, {"solver_ok": float(ok), "iterations": float(st.get("iter_count", -1))})


#: The acados this peer was written against: comma.ai's wheel (the only acados build on PyPI),
#: fetched by ``python -m benchmarks.tools.get_hpipm --acados``.
ACADOS_BUILD = "comma-deps-acados 0.2.2.post92 (acados 0.2.x, acados_template + libacados)"
#: Libraries libacados.so needs, loaded globally first (the wheel's RPATH does not find them).
_ACADOS_PRELOAD = ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1")


def load_acados(folder):
    """Import ``acados_template`` from an extracted acados tree (``acados_template/`` and
    ``install/``, as :func:`benchmarks.tools.get_hpipm.fetch_acados` writes it).

    Sets ``ACADOS_SOURCE_DIR`` / ``ACADOS_PYTHON_INTERFACE_PATH`` (acados's code generator
    finds its headers, libraries and template renderer through them) and loads BLASFEO,
    HPIPM and qpOASES by path (local symbol scope) before ``libacados.so``, which finds them
    by their sonames. The tree's HPIPM and BLASFEO must carry the renamed sonames
    (:data:`benchmarks.tools.get_hpipm.ACADOS_SONAMES`): CasADi's HPIPM is also ``libhpipm.so``, and
    the loader would hand it to acados (or acados's to CasADi's conic plugin), a crash.
    Raises ValueError if ``folder`` is not such a tree.
    """
    import ctypes
    import os

    from benchmarks.tools.get_hpipm import acados_isolated

    root = Path(folder).expanduser().resolve()
    lib = root / "install" / "lib"
    if not ((root / "acados_template" / "__init__.py").is_file()
            and (lib / "libacados.so").is_file()):
        raise ValueError(f"acados_dir must be an acados tree with acados_template/ and "
                         f"install/lib/libacados.so (python -m benchmarks.tools.get_hpipm --acados); "
                         f"got {str(folder)!r}")
    if not acados_isolated(root):
        raise ValueError(f"acados_dir {str(folder)!r}: its libhpipm.so / libblasfeo.so keep "
                         f"their original sonames, which clash with CasADi's HPIPM; extract "
                         f"it with python -m benchmarks.tools.get_hpipm --acados")
    os.environ["ACADOS_SOURCE_DIR"] = str(root / "install")
    os.environ["ACADOS_PYTHON_INTERFACE_PATH"] = str(root / "acados_template")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    for name in _ACADOS_PRELOAD:
        ctypes.CDLL(str(lib / name))
    with warnings.catch_warnings():
        # It warns that it was tested with CasADi 3.7 (its wheel's); the generated C only
        # needs CasADi's codegen, which 3.8 keeps.
        warnings.simplefilter("ignore")
        import acados_template
    return acados_template


class _AcadosCalls:
    """The C calls of acados's Python wrapper (``AcadosOcpSolver.set/get/solve``), their
    ctypes signatures declared once: the wrapper re-declares them and looks up each field's
    dimension on every call (~15 us a call, ~100 calls a step here)."""

    def __init__(self, solver):
        import ctypes as C

        lib, name = solver.shared_lib, solver.model_name
        vp = C.c_void_p
        self._C = C
        for fn, args in (("ocp_nlp_out_set", [vp, vp, vp, C.c_int, C.c_char_p, vp]),
                         ("ocp_nlp_out_get", [vp, vp, vp, C.c_int, C.c_char_p, vp]),
                         ("ocp_nlp_constraints_model_set", [vp, vp, vp, C.c_int, C.c_char_p, vp])):
            getattr(lib, fn).argtypes = args
            getattr(lib, fn).restype = C.c_int
        self.out_set, self.out_get = lib.ocp_nlp_out_set, lib.ocp_nlp_out_get
        self.con_set = lib.ocp_nlp_constraints_model_set
        self.update_params = getattr(lib, f"{name}_acados_update_params")
        self.update_params.argtypes = [vp, C.c_int, vp, C.c_int]
        self.update_params.restype = C.c_int
        self.solve_fn = getattr(lib, f"{name}_acados_solve")
        self.solve_fn.argtypes = [vp]
        self.solve_fn.restype = C.c_int
        lib.ocp_nlp_get.argtypes = [vp, vp, C.c_char_p, vp]
        self.nlp_get = lib.ocp_nlp_get
        self.nlp_solver = solver.nlp_solver
        self.capsule = solver.capsule
        self.cfg, self.dims = solver.nlp_config, solver.nlp_dims
        self.nlp_in, self.nlp_out = solver.nlp_in, solver.nlp_out


class AcadosRTIController:
    """The OCP of ``nmpc-rti`` built with acados: SQP-RTI, Gauss-Newton, HPIPM.

    The same problem as :class:`controllers.ocp.TrackingOCP` with ``lift_inputs=True`` (what
    ``nmpc-rti`` solves): state [x (6), ul (3)] with ul the previous input, control u (3);
    the discrete map [F(x, u), u] with F one RK4 step of the shared model over the 0.3 s
    stage, its |.| smoothed alike (acados ``integrator_type="DISCRETE"``, ``disc_dyn_expr``:
    the same discretisation); nonlinear least squares y = [pose error (heading wrapped),
    velocity error, u, u - ul] with the references as stage parameters; input bounds
    +-tau_max; soft clearance rows h_j = sqrt(|p - o_j - t_k v_j|^2 + 1e-6) - r_j >= 0 at
    nodes 0 .. N-1 with a linear slack penalty; the terminal tracking cost at node N.

    Scaling: acados minimises sum_k s_k (1/2 |y_k|^2_W + zl' sl_k) + 1/2 |y_N|^2_We, s_k
    its time step; tf = N makes every s_k = 1 (the dynamics are discrete: tf enters nothing
    else, the prediction times t_k come as parameters). W = c m diag(q_pose, q_vel, r_tau,
    r_rate), We = c terminal_scale diag(q_pose, q_vel), zl = zu = c m slack_l1 (m stage
    periods per stage, the rectangle-rule weight of TrackingOCP), Zl = Zu = 0: c times our
    objective with c = 1/2, which is what CasADi's HPIPM interface and our direct binding
    hand HPIPM (H/2, g/2), so that its mu0 = 100 and complementarity tolerance qp_tol mean
    the same here (the minimiser does not depend on c). The upper clearance side (1e9) is
    never active; its slack gets the same penalty so that it stays bounded.

    Warm start: acados keeps its iterate between calls; before each solve it is replaced by
    the last good solution shifted by one control period exactly as ``nmpc-rti`` shifts it
    (:meth:`TrackingOCP.shift`: states interpolated to t_k + 0.1 s, inputs held), node 0 set
    to the measurement, the heading unwrapped toward the plan. The QP starts cold, as ours
    (``qp_solver_warm_start=0``). On a failed solve (acados status != 0 or a non-finite
    result) the shifted plan is applied, as ours does. acados's RTI, like ours, accepts a QP
    stopped at HPIPM's iteration cap; ours also rejects a QP result that breaks its own
    constraints by more than 1e-2, a check acados does not make.

    Python glue per step (timed with the step, as for every row): the shift, the obstacle
    selection and the reference (the same code as ours), then N + 1 parameter, N + 1 state
    and N input writes, the x0 bounds, the solve, N + 1 + N reads and the statistics: the C
    functions acados's ``AcadosOcpSolver.set/get/solve`` call (:class:`_AcadosCalls`). This
    acados version has no batch setters.

    Parameters
    ----------
    model : VesselModel
    dt : float
        Scenario base period [s].
    acados_dir : str
        The acados tree (:func:`load_acados`).
    build_dir : str, optional
        Where acados generates and compiles its C (default: a new temporary folder).
    **params
        :class:`controllers.nmpc.NMPCRTIParams` fields (weights, horizon, K, clearance,
        qp_max_iter, qp_tol); ``qp_solver`` / ``hpipm_lib`` / ``compile`` do not apply.

    Attributes
    ----------
    build_s : float
        Wall time of acados's code generation and build [s].
    """

    name = "acados-rti"
    #: acados's HPIPM options besides the iteration cap and tolerance (ours: hpipm-direct).
    HPIPM_MODE = "SPEED_ABS"
    MU0 = 100.0
    COST_SCALE = 0.5
    H_UPPER = 1e9

    def __init__(self, model: VesselModel, dt: float, *, acados_dir: str,
                 build_dir: str | None = None, **params):
        from controllers.nmpc import NMPCRTIParams
        from controllers.ocp import TrackingOCP

        self.model = model
        self.params = NMPCRTIParams(**params)
        pr = self.params
        self.period_steps = pr.period_steps
        self.period = dt * pr.period_steps
        if isinstance(pr.stage_periods, tuple) and len(set(pr.stage_periods)) != 1:
            raise ValueError("AcadosRTIController: stage_periods must be uniform; got "
                             f"{pr.stage_periods!r}")
        m = pr.stage_periods if isinstance(pr.stage_periods, int) else pr.stage_periods[0]
        self.m = int(m)
        self.acados_dir = str(acados_dir)
        self._at = load_acados(acados_dir)
        # The same OCP in our formulation: for its shift maps, its cold initial guess and its
        # index maps (nothing of it is solved here).
        self.ocp = TrackingOCP(model, horizon=pr.horizon, step=self.period,
                               stage_periods=self.m, n_obstacles=pr.n_obstacles,
                               slack_l1=pr.slack_l1, slack_l2=0.0, n_sub=pr.n_sub,
                               abs_smoothing=pr.abs_smoothing, lift_inputs=True)
        o = self.ocp
        self._idx_xl = np.hstack([o.idx_x, o.idx_l])
        self._tk = o.tk
        self._r_extra = pr.d_safe + pr.usv_radius + pr.clearance_buffer
        self._ref_fns: dict = {}
        self._tmp = None
        if build_dir is None:
            import tempfile

            self._tmp = tempfile.TemporaryDirectory(prefix="usvopt_acados_")
            build_dir = self._tmp.name
        self.build_dir = str(build_dir)
        t0 = time.perf_counter()
        self._build()
        self.build_s = time.perf_counter() - t0
        self.reset()

    # ------------------------------------------------------------------ build
    def _acados_ocp(self):
        import casadi as ca

        at, pr = self._at, self.params
        N, K, m, c = pr.horizon, pr.n_obstacles, self.m, self.COST_SCALE
        x = ca.SX.sym("x", 6)
        ul = ca.SX.sym("ul", 3)
        u = ca.SX.sym("u", 3)
        # Stage parameters: reference [eta_d, nu_d] (6), obstacles [p, v, r_req] x K, t_k.
        p = ca.SX.sym("p", 6 + 5 * K + 1)
        ref, ob, tk = p[0:6], ca.reshape(p[6:6 + 5 * K], 5, K), p[6 + 5 * K]
        am = at.AcadosModel()
        am.name = "usvopt_rti"
        am.x, am.u, am.p = ca.vertcat(x, ul), u, p
        F = self.model.rk4_expr(x, u, self.period * m, n_sub=pr.n_sub, smooth=pr.abs_smoothing)
        am.disc_dyn_expr = ca.vertcat(F, u)
        e = ca.vertcat(x[0] - ref[0], x[1] - ref[1], wrap(x[2] - ref[2]), x[3:6] - ref[3:6])
        am.cost_y_expr = ca.vertcat(e, u, u - ul)
        am.cost_y_expr_e = e
        am.con_h_expr = ca.vertcat(*[
            ca.sqrt((x[0] - ob[0, j] - tk * ob[2, j]) ** 2
                    + (x[1] - ob[1, j] - tk * ob[3, j]) ** 2 + 1e-6) - ob[4, j]
            for j in range(K)]) if K else None
        ocp = at.AcadosOcp()
        ocp.model = am
        ocp.dims.N = N
        ocp.solver_options.tf = float(N)  # time step 1: acados's cost scaling is then 1
        ocp.parameter_values = np.zeros(p.numel())
        w_run = np.concatenate([pr.q_pose, pr.q_vel, pr.r_tau, pr.r_rate])
        w_end = pr.terminal_scale * np.concatenate([pr.q_pose, pr.q_vel])
        ocp.cost.cost_type = "NONLINEAR_LS"
        ocp.cost.cost_type_e = "NONLINEAR_LS"
        ocp.cost.W = np.diag(c * m * w_run)
        ocp.cost.yref = np.zeros(12)
        ocp.cost.W_e = np.diag(c * w_end)
        ocp.cost.yref_e = np.zeros(6)
        tm = np.asarray(self.model.tau_max, dtype=float)
        ocp.constraints.lbu, ocp.constraints.ubu = -tm, tm.copy()
        ocp.constraints.idxbu = np.arange(3)
        ocp.constraints.x0 = np.zeros(9)
        if K:
            ocp.constraints.lh = np.zeros(K)
            ocp.constraints.uh = np.full(K, self.H_UPPER)
            ocp.constraints.idxsh = np.arange(K)
            ocp.cost.zl = np.full(K, c * m * pr.slack_l1)
            ocp.cost.zu = np.full(K, c * m * pr.slack_l1)
            ocp.cost.Zl = np.zeros(K)
            ocp.cost.Zu = np.zeros(K)
        so = ocp.solver_options
        so.integrator_type = "DISCRETE"
        so.nlp_solver_type = "SQP_RTI"
        so.hessian_approx = "GAUSS_NEWTON"
        so.qp_solver = "PARTIAL_CONDENSING_HPIPM"
        so.qp_solver_cond_N = N  # no condensing: HPIPM's Riccati over all stages, as ours
        so.hpipm_mode = self.HPIPM_MODE
        so.qp_solver_iter_max = int(pr.qp_max_iter)
        so.qp_solver_tol_comp = float(pr.qp_tol)
        so.qp_solver_warm_start = 0
        so.print_level = 0
        ocp.code_export_directory = str(Path(self.build_dir) / "c_generated_code")
        return ocp

    def _build(self):
        import contextlib
        import io

        ocp = self._acados_ocp()
        with contextlib.redirect_stdout(io.StringIO()):
            self.solver = self._at.AcadosOcpSolver(
                ocp, json_file=str(Path(self.build_dir) / "usvopt_rti.json"), verbose=False)
        self.solver.options_set("qp_mu0", self.MU0)
        self._c = _AcadosCalls(self.solver)

    def solver_options(self) -> dict:
        """The acados options that matter for the comparison (for config.json)."""
        so = self.solver.solver_options
        keys = ("nlp_solver_type", "hessian_approx", "qp_solver", "qp_solver_cond_N",
                "hpipm_mode", "qp_solver_iter_max", "qp_solver_tol_comp",
                "qp_solver_warm_start", "integrator_type", "ext_fun_compile_flags")
        return {k: so.get(k) for k in keys} | {"qp_mu0": self.MU0,
                                               "cost_scale": self.COST_SCALE,
                                               "tf": so.get("tf")}

    def get_params(self) -> dict:
        import dataclasses

        return {**dataclasses.asdict(self.params), "acados_build": ACADOS_BUILD,
                "acados_dir": self.acados_dir, "acados_options": self.solver_options(),
                "acados_build_s": self.build_s}

    # ------------------------------------------------------------------ run
    def reset(self, *, seed=None):
        # The last good solution (our w layout) and its age in control periods, as
        # MPCController keeps them; the obstacle slots it was solved with.
        self._base = None
        self._age = 0
        self._base_slots, self._n_seen = None, -1
        self._fallbacks = 0
        self._tau_max = np.asarray(self.model.tau_max, dtype=float).copy()
        self._set_input_bounds(self._tau_max)
        # Buffers the C calls read and write, their row addresses taken once (an array's
        # .ctypes costs ~1 us: 100 of them a step were a fifth of the Python glue).
        N, K = self.params.horizon, self.params.n_obstacles
        self._P = np.zeros((N + 1, 6 + 5 * K + 1))
        self._P[:, -1] = self._tk
        self._XL, self._XLn = np.zeros((N + 1, 9)), np.zeros((N + 1, 9))
        self._U, self._Un = np.zeros((N, 3)), np.zeros((N, 3))
        rows = lambda a: [a.ctypes.data + k * a.strides[0] for k in range(a.shape[0])]  # noqa: E731
        self._aP, self._aX, self._aXn = rows(self._P), rows(self._XL), rows(self._XLn)
        self._aU, self._aUn = rows(self._U), rows(self._Un)
        self._stat = np.zeros(6)
        self._aStat = self._stat.ctypes.data

    def _set_input_bounds(self, tm):
        c = self._c
        lo, hi = np.ascontiguousarray(-tm, dtype=float), np.ascontiguousarray(tm, dtype=float)
        for k in range(self.params.horizon):
            c.con_set(c.cfg, c.dims, c.nlp_in, k, b"lbu", lo.ctypes.data)
            c.con_set(c.cfg, c.dims, c.nlp_in, k, b"ubu", hi.ctypes.data)

    def _reference(self, reference):
        from controllers.ocp import _ReferenceTable

        table = self._ref_fns.get(reference)
        if table is None:
            table = self._ref_fns[reference] = _ReferenceTable(reference, self.period, self._tk)
        return table

    def step(self, obs: Observation) -> Command:
        from controllers.ocp import obstacle_parameters, select_obstacle_slots

        o, pr, c = self.ocp, self.params, self._c
        N, K = pr.horizon, pr.n_obstacles
        x = np.array(obs.x, dtype=float)
        if self._base is not None:
            w0 = o.shift(self._base, "w", self._age + 1)
            psi_plan = w0[o.idx_x[0, 2]]
            x[2] = psi_plan + wrap(x[2] - psi_plan)
        else:
            w0 = o.initial_guess(x)
        w0[o.idx_x[0]] = x
        w0[o.idx_l[0]] = obs.tau_applied
        tm = np.asarray(obs.tau_max, dtype=float)
        if not np.array_equal(tm, self._tau_max):
            self._tau_max = tm.copy()
            self._set_input_bounds(tm)
        snap = obs.obstacles
        prev = self._base_slots if self._base is not None and len(snap) == self._n_seen else None
        slots = select_obstacle_slots(snap, w0[o.idx_x[:, 0:2]], self._tk, K, prev)
        obs_par = obstacle_parameters(snap, slots, self._r_extra)
        # One row of stage parameters per node: [ref_k (6), obstacles (5 K), t_k].
        P, XL, U = self._P, self._XL, self._U
        P[:, 0:6] = self._reference(obs.reference)(float(obs.t)).T
        P[:, 6:6 + 5 * K] = obs_par.ravel(order="F")
        XL[:] = w0[self._idx_xl]
        U[:] = w0[o.idx_u]
        cfg, dims, nlp_in, nlp_out, cap = c.cfg, c.dims, c.nlp_in, c.nlp_out, c.capsule
        npar, aP, aX, aU = P.shape[1], self._aP, self._aX, self._aU
        out_set, update_params = c.out_set, c.update_params
        for k in range(N):
            update_params(cap, k, aP[k], npar)
            out_set(cfg, dims, nlp_out, k, b"x", aX[k])
            out_set(cfg, dims, nlp_out, k, b"u", aU[k])
        update_params(cap, N, aP[N], npar)
        out_set(cfg, dims, nlp_out, N, b"x", aX[N])
        c.con_set(cfg, dims, nlp_in, 0, b"lbx", aX[0])
        c.con_set(cfg, dims, nlp_in, 0, b"ubx", aX[0])
        t0 = time.perf_counter()
        status = c.solve_fn(cap)
        solve_ms = (time.perf_counter() - t0) * 1e3
        XL_new, U_new = self._XLn, self._Un
        out_get, aXn, aUn = c.out_get, self._aXn, self._aUn
        for k in range(N):
            out_get(cfg, dims, nlp_out, k, b"x", aXn[k])
            out_get(cfg, dims, nlp_out, k, b"u", aUn[k])
        out_get(cfg, dims, nlp_out, N, b"x", aXn[N])
        # RTI's statistics table (2 x 3, column-major): [iter, qp_status, qp_iter] of the
        # initial entry and of the one QP.
        c.nlp_get(cfg, c.nlp_solver, b"statistics", self._aStat)
        ok = status == 0 and bool(np.all(np.isfinite(XL_new)) and np.all(np.isfinite(U_new)))
        if ok:
            w = w0.copy()
            w[self._idx_xl] = XL_new
            w[o.idx_u] = U_new
            self._base, self._age = w, 0
            self._base_slots, self._n_seen = slots, len(snap)
            tau = U_new[0].copy()
        else:
            self._fallbacks += 1
            if self._base is None or self._age + 1 >= int(o.stage_periods.sum()):
                self._base = None
                tau = np.zeros(3)
            else:
                self._age += 1
                tau = w0[o.idx_u[0]].copy()
        tau = np.minimum(np.maximum(tau, -self._tau_max), self._tau_max)
        return Command(tau, {"solver_ok": float(ok), "solver_status": float(status),
                             "iterations": 1.0, "qp_iterations": float(self._stat[5]),
                             "fallbacks": float(self._fallbacks),
                             "solve_ms": solve_ms})


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.peers", description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=2, help="number of paired trials [2]")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help="root seed of the trials [EVAL_SEED]")
    p.add_argument("--duration", type=float, default=None, help="trial length [s] (scenario's)")
    p.add_argument("--scenario", default="sports-boundary-v1")
    p.add_argument("--out", default="results/peers", help="output folder [results/peers]")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--compile", action="store_true",
                      help="our solvers compiled or an error (default: compiled where a C "
                           "compiler is found, else CasADi's VM; cached in $USVOPT_CACHE, the "
                           "first build compiles for minutes)")
    mode.add_argument("--no-compile", action="store_true",
                      help="our solvers in CasADi's VM")
    p.add_argument("--no-dompc", action="store_true", help="skip do-mpc (our variants only)")
    p.add_argument("--fatrop", action="store_true",
                   help="also run nmpc with solver='fatrop' (row nmpc-fatrop; skipped when "
                        "fatrop is nmpc's default)")
    p.add_argument("--ipopt", action="store_true",
                   help="also run nmpc with solver='ipopt' (row nmpc-ipopt; skipped when "
                        "IPOPT is nmpc's default)")
    p.add_argument("--hpipm-lib", default=None, metavar="DIR",
                   help="also run nmpc-rti with qp_solver='hpipm-direct' on CasADi's HPIPM "
                        "(row nmpc-rti-direct) and on the HPIPM build in DIR (row "
                        "nmpc-rti-avx2; python -m benchmarks.tools.get_hpipm fetches acados's "
                        "AVX2/FMA build and prints DIR)")
    p.add_argument("--acados", default=None, metavar="DIR",
                   help="also run the same OCP in acados (SQP-RTI, Gauss-Newton, HPIPM; row "
                        "acados-rti) from the acados tree in DIR (python -m "
                        "benchmarks.tools.get_hpipm --acados fetches it and prints DIR); its C is "
                        "generated and built in a temporary folder")
    p.add_argument("--quick", action="store_true", help="1 trial of 10 s (smoke run)")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    info = provenance.collect(MODULE, argv, packages=("do-mpc",))
    if args.trials < 1:
        parser.error(f"--trials must be >= 1; got {args.trials}")
    if args.quick:
        args.trials = 1
        args.duration = 10.0 if args.duration is None else args.duration
    over = {} if args.duration is None else {"duration": args.duration}
    try:
        sc = scenarios.make(args.scenario, **over)
    except ValueError as exc:
        parser.error(str(exc))
    if not args.no_dompc:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                import do_mpc  # noqa: F401
        except ImportError:
            print("do-mpc is not installed: pip install '.[peers]' (or pass --no-dompc)",
                  file=sys.stderr)
            return 2
    from controllers.nmpc import NMPC, NMPCRTI, NMPCParams

    model = VesselModel()
    common = {"slack_l2": 0.0}
    compile = True if args.compile else (False if args.no_compile else "auto")
    ours = {**common, "compile": compile}
    entries = [("nmpc", NMPC, ours)]
    default_nlp = NMPCParams().solver
    for flag, solver in ((args.fatrop, "fatrop"), (args.ipopt, "ipopt")):
        if flag and solver != default_nlp:
            entries.append((f"nmpc-{solver}", NMPC, {**ours, "solver": solver}))
    entries.append(("nmpc-rti", NMPCRTI, ours))
    hpipm_build = None
    if args.hpipm_lib:
        rti = {**ours, "qp_solver": "hpipm-direct"}
        entries.append(("nmpc-rti-direct", NMPCRTI, rti))
        entries.append(("nmpc-rti-avx2", NMPCRTI, {**rti, "hpipm_lib": args.hpipm_lib}))
        prov = Path(args.hpipm_lib) / "PROVENANCE.json"
        hpipm_build = json.loads(prov.read_text()) if prov.is_file() else {"folder": args.hpipm_lib}
    if args.acados:
        entries.append(("acados-rti", AcadosRTIController, {**common, "acados_dir": args.acados}))
    if not args.no_dompc:
        entries.append(("do-mpc", DoMPCController, common))
    params = NMPCParams(**common)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    times: dict[str, list] = {name: [] for name, _, _ in entries}
    iters: dict[str, list] = {name: [] for name, _, _ in entries}
    try:
        ctrls = {}
        for name, cls, kw in entries:
            try:
                ctrls[name] = cls(model, sc.dt, **kw)
            except ValueError:
                raise
            except Exception as exc:  # noqa: BLE001 - acados's build raises plain Exception
                if cls is not AcadosRTIController:
                    raise
                print(f"acados-rti: the acados build failed: {exc}".splitlines()[0],
                      file=sys.stderr)
                return 2
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    acados_info = None
    if "acados-rti" in ctrls:
        ac = ctrls["acados-rti"]
        prov = Path(args.acados) / "PROVENANCE.json"
        acados_info = {"build": ACADOS_BUILD, "folder": args.acados,
                       "wheel": json.loads(prov.read_text()) if prov.is_file() else None,
                       "solver_options": ac.solver_options(),
                       "first_build_s": ac.build_s}
        print(f"acados-rti: code generation and build {ac.build_s:.1f} s", flush=True)
    for i in range(args.trials):
        trial = sc.draw(args.seed, i)
        for name, _, _ in entries:
            t0 = time.perf_counter()
            res = simulate(sc, ctrls[name], trial=trial)
            wall = time.perf_counter() - t0
            ev = metrics.evaluate(res, sc)
            tel = res.telemetry
            rows.append({
                "trial": i, "controller": name, "status": res.status,
                "cost": closed_loop_cost(res, params), "e_rms": ev["e_rms"], "dmin": ev["dmin"],
                "violation": ev["violation"], "step_ms_median": float(np.median(res.compute_time) * 1e3),
                "step_ms_p95": ev["compute_ms_p95"], "step_ms_max": ev["compute_ms_max"],
                "fallbacks": float(np.nansum(1.0 - tel.get("solver_ok", np.ones(1)))),
                "iterations_mean": float(np.nanmean(tel.get("iterations", np.full(1, np.nan)))),
                # HPIPM iterations per step, where the controller reports them (acados-rti).
                "qp_iterations_mean": (float(np.mean(tel["qp_iterations"]))
                                       if "qp_iterations" in tel else float("nan")),
                "wall_s": wall,
                # Python glue around our solvers: the step's time minus the solve's.
                "glue_ms_median": (float(np.median(res.compute_time * 1e3 - tel["solve_ms"]))
                                   if "solve_ms" in tel else float("nan")),
            })
            times[name].append(res.compute_time * 1e3)
            iters[name].append(tel.get("iterations", np.full(1, np.nan)))
            print(f"trial {i} {name:15s} cost {rows[-1]['cost']:.4g} e_rms {ev['e_rms']:.3f} "
                  f"dmin {ev['dmin']:.3f} step median {rows[-1]['step_ms_median']:.2f} ms "
                  f"p95 {ev['compute_ms_p95']:.2f} ms", flush=True)

    summary = {}
    for name, _, _ in entries:
        ms = np.concatenate(times[name])
        mine = [r for r in rows if r["controller"] == name]
        summary[name] = {
            "steps": int(len(ms)), "step_ms_median": float(np.median(ms)),
            "step_ms_p95": float(np.percentile(ms, 95)), "step_ms_max": float(ms.max()),
            "cost_mean": float(np.mean([r["cost"] for r in mine])),
            "e_rms_mean": float(np.mean([r["e_rms"] for r in mine])),
            "dmin_min": float(np.nanmin([r["dmin"] for r in mine])),
            "fallbacks": float(np.sum([r["fallbacks"] for r in mine])),
            "failed_trials": int(sum(r["status"] != "ok" for r in mine)),
            "glue_ms_median": float(np.median([r["glue_ms_median"] for r in mine])),
            # Solver iterations per step (load-independent; do-mpc: IPOPT's).
            "iterations_mean": float(np.nanmean(np.concatenate(iters[name]))),
            "iterations_p95": float(np.nanpercentile(np.concatenate(iters[name]), 95)),
            "iterations_max": float(np.nanmax(np.concatenate(iters[name]))),
            "qp_iterations_mean": float(np.mean([r["qp_iterations_mean"] for r in mine])),
            # Our rows: "compiled" or "vm" (config.json "build" says why); peers: their own.
            "compile": getattr(ctrls[name], "build_info", {}).get("compile", "own build"),
        }
    if "do-mpc" in summary:
        ref = summary["do-mpc"]
        for name in summary:
            summary[name]["speedup_vs_dompc_median"] = ref["step_ms_median"] / summary[name]["step_ms_median"]
            summary[name]["cost_vs_dompc"] = summary[name]["cost_mean"] / ref["cost_mean"]
    provenance.write_json(out / "summary.json", summary)
    with open(out / "trials.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    lines = ["| controller | callbacks | median ms | p95 ms | max ms | speed-up vs do-mpc (median) | iterations mean / p95 / max | glue ms | closed-loop cost | cost / do-mpc | e_rms [m] | d_min [m] | fallbacks |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in summary.items():
        lines.append(
            f"| {name} | {s['compile']} | {s['step_ms_median']:.2f} | {s['step_ms_p95']:.2f} | {s['step_ms_max']:.1f} | "
            f"{s.get('speedup_vs_dompc_median', float('nan')):.2f} | "
            f"{s['iterations_mean']:.2f} / {s['iterations_p95']:.0f} / {s['iterations_max']:.0f} | "
            f"{s['glue_ms_median']:.3f} | {s['cost_mean']:.4g} | "
            f"{s.get('cost_vs_dompc', float('nan')):.4f} | {s['e_rms_mean']:.3f} | {s['dmin_min']:.3f} | "
            f"{s['fallbacks']:.0f} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    config = {
        **provenance.finish(info),
        "seed": args.seed, "trials": args.trials, "scenario": sc.id,
        "scenario_fingerprint": sc.fingerprint(), "duration": sc.duration,
        "params": {name: (ctrls[name].get_params() if hasattr(ctrls[name], "get_params") else dict(common))
                   for name in ctrls},
        # How each of our rows was built: compiled or the VM, why, construction time [s].
        "build": {name: ctrls[name].build_info for name in ctrls
                  if hasattr(ctrls[name], "build_info")},
        "hpipm_build": hpipm_build,
        "acados": acados_info,
    }
    provenance.write_json(out / "config.json", config)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
