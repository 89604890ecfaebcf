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
    A controller (``Cls(model, dt, **params)``; usvopt/README.md, 'Controller contract') around an OCP and a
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

Modules
-------
``problem``       :class:`TrackingOCP`, its cost / dynamics terms, the reference table.
``obstacles``     obstacle packing: :func:`select_obstacle_slots`, :func:`obstacle_parameters`.
``codegen``       :func:`compile_cached`, :func:`cache_dir` (the on-disk build cache).
``solverbase``    :class:`SolveResult`, :data:`STATUS_CODES`, the solver interface.
``ipopt``, ``fatrop``, ``rti``   one module per solver; ``hpipm_direct`` the HPIPM binding RTI
                  calls with ``qp_solver="hpipm-direct"``.
``solvers``       the solvers by name (:data:`SOLVERS`, :func:`make_solver`).
``controller``    :class:`MPCController`, :class:`MPCParams`.

Imports run one way: problem <- obstacles, solverbase <- solvers (codegen, hpipm_direct below
them) <- controller.
"""

from __future__ import annotations

from .codegen import CFLAGS, cache_dir, compile_cached
from .controller import ACTIVE_LAMBDA, MPCController, MPCParams, _NAN, default_clearance
from .fatrop import FatropSolver
from .ipopt import _IPOPT_STATUS, IpoptSolver
from .obstacles import obstacle_parameters, select_obstacle_slots, select_obstacles
from .problem import (
    ABS_SMOOTHING, FAR_AWAY, NU, NX, OBS_SIZE, ConstraintTerm, CostTerm, Stage, TrackingOCP,
    _accepts_h, _ReferenceTable, input_cost, input_rate_cost, nominal_dynamics, stage_map,
    tracking_cost, with_residual,
)
from .rti import QP_SOLVERS, RTISolver
from .solverbase import STATUS_CODES, SolveResult, _BufferedSolver, _SolverBase
from .solvers import SOLVERS, make_solver

__all__ = [
    "Stage", "TrackingOCP", "nominal_dynamics", "with_residual", "tracking_cost",
    "input_cost", "input_rate_cost", "SolveResult", "IpoptSolver", "FatropSolver", "RTISolver",
    "make_solver", "compile_cached", "cache_dir", "MPCParams", "MPCController", "STATUS_CODES",
    "default_clearance", "select_obstacles", "select_obstacle_slots", "obstacle_parameters",
    "stage_map", "ABS_SMOOTHING", "SOLVERS", "QP_SOLVERS",
]
