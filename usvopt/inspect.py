"""Inspect the vessel model and error dynamics: named symbols, LaTeX, linearisation, C code.

    python -m usvopt.inspect                    # M, C(nu), D(nu), f, f_e, G_e, tau(a) (numbers)
    python -m usvopt.inspect --symbols          # the same in the named coefficients m, X_udot, ...
    python -m usvopt.inspect --latex model.tex  # them as LaTeX (needs the extra: pip install .[inspect])
    python -m usvopt.inspect --at u=0.3,v=0,r=0 # evaluate and linearise open loop and error dynamics
    python -m usvopt.inspect --controller aptsmc --at u=0.3   # closed-loop poles, force per noise
    python -m usvopt.inspect --controller all   # every registered tracker side by side
    python -m usvopt.inspect --params A         # Skjetne et al. (2004) Set A instead of Set B
    python -m usvopt.inspect --codegen out/     # C sources (+ header) for f, f_e, G_e, tau(a)

The named-parameter expressions come from ``VesselModel(params, symbolic="SX")``
(:mod:`usvopt.model`): the same builders as the numeric model, with the coefficients as symbols.
``--latex`` converts them to SymPy by walking the CasADi instruction list (:func:`to_sympy`,
every operation mapped one to one, checked against CasADi's own evaluation in
``tests/usvopt/test_inspect.py``) and prints them with SymPy's LaTeX printer.

Linearisation (``--at``): the state is x0 = [x, y, psi, u, v, r] (unspecified entries 0) and
the force the trim tau0 = C(nu) nu + D(nu) nu that holds nu constant (nu_dot = 0, Fossen 2021
eq. 6.3); A = df/dx, B = df/dtau by CasADi AD. The error dynamics (usvopt/README.md, error
dynamics; article eq. 5-7) are linearised on the reference of that steady motion through x0
(:class:`SteadyMotion`, x1 = x2 = 0) with tau held at tau0, in the error state z = [x1, x2]:
x = x(z) is eta = eta_d + x1, nu = R(psi)^T (x2 + eta_d_dot).

Closed loop (``--controller``): the analysis of a controller lives in ``controllers.analysis``,
since this library never imports the controllers (imports flow usvopt <- controllers <-
benchmarks). This module's :func:`main` is an application entry point, not library code: it
resolves the hook :data:`CLOSED_LOOP_HOOK` by name (``importlib``, as the controller registry
resolves plug-ins) only when ``--controller`` is given. That keeps one command for a
researcher and no import of ``controllers`` by any usvopt module or function;
``python -m controllers.analysis`` is the same analysis without the model flags.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import casadi as ca
import numpy as np

from .validation import check_range
from .angles import wrap
from .errordyn import S_MATRIX, ErrorDynamics
from .model import VesselModel
from .params import PARAM_NAMES, SET_A, SET_B, VesselParams
from .reference import Reference

__all__ = [
    "main", "build_parser", "codegen", "CODEGEN_FUNCTIONS", "CLOSED_LOOP_HOOK", "STATE_NAMES",
    "named_expressions", "to_sympy", "latex_document", "parse_point", "SteadyMotion",
    "trim_force", "reference_at", "state_of_error", "linearise_open_loop", "linearise_error_dynamics",
    "closed_loop_error_jacobian", "describe", "describe_symbols", "describe_linearisation",
    "format_matrix", "format_eigs",
]

#: Functions written by ``--codegen``, in the generated file ``usvopt_model.c``.
CODEGEN_FUNCTIONS = ("f", "f_e", "G_e", "tau_from_accel", "errors")

#: ``"module:function"`` called by ``main`` for ``--controller`` as ``fn(args, model)`` -> exit
#: code; the only place usvopt names the controllers package (see the module docstring).
CLOSED_LOOP_HOOK = "controllers.analysis:inspect_cli"

#: The state's components, in order.
STATE_NAMES = ("x", "y", "psi", "u", "v", "r")


def _functions(model: VesselModel) -> dict[str, ca.Function]:
    ed = ErrorDynamics(model)
    return {"f": model.f, "f_e": ed.fe, "G_e": ed.Ge, "tau_from_accel": ed.tau_from_accel,
            "errors": ed.errors}


def codegen(directory: str | os.PathLike, model: VesselModel | None = None,
            name: str = "usvopt_model") -> Path:
    """Write ``<name>.c`` and ``<name>.h`` with the model and error-dynamics Functions.

    Returns the path of the C file. Compile e.g. with
    ``gcc -O2 -shared -fPIC usvopt_model.c -o usvopt_model.so -lm`` and load the functions back
    with ``casadi.external("f_e", "./usvopt_model.so")``.
    """
    model = model or VesselModel()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    for f in _functions(model).values():
        cg.add(f)
    cg.generate(str(out) + os.sep)
    return out / f"{name}.c"


def describe(model: VesselModel) -> str:
    """Human-readable text of the (numeric) model and the error dynamics."""
    ed = ErrorDynamics(model)
    nu = ca.SX.sym("nu", 3)
    psi = ca.SX.sym("psi")
    lines = [
        "CyberShip II, 3 DOF (Fossen's notation); x = [x, y, psi, u, v, r], tau = [tau_u, tau_v, tau_r]",
        "",
        "M =", str(ca.DM(model.M_num)),
        "",
        "C(nu) =", str(ca.simplify(model.C_expr(nu))),
        "",
        "D(nu) =", str(ca.simplify(model.D_expr(nu))),
        "",
        "R(psi) =", str(model.R_expr(psi)),
        "",
        "x_dot = f(x, tau, delta) =", str(ca.simplify(model.f_expr(ed.x, ca.SX.sym("tau", 3), ca.SX.sym("delta", 3)))),
        "",
        "Tracking error (heading wrapped): x1 = eta - eta_d, x2 = R(psi) nu - eta_d_dot",
        "x1 =", str(ed.x1),
        "x2 =", str(ca.simplify(ed.x2)),
        "",
        "x2_dot = f_e + G_e tau + d(t)",
        "f_e(x, eta_d, eta_d_dot, eta_d_ddot) =", str(ca.simplify(ed.f_e)),
        "",
        "G_e(psi) = R(psi) M^-1 =", str(ca.simplify(ed.G_e)),
        "",
        "tau = G_e^-1 (a - f_e) =", str(ca.simplify(ed.tau_of_a)),
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------- named expressions
def _named(prefix_names) -> ca.SX:
    return ca.vertcat(*[ca.SX.sym(n) for n in prefix_names])


def named_expressions(params: VesselParams | None = None) -> tuple[dict[str, ca.SX], list[ca.SX]]:
    """The model's and the error dynamics' expressions in named symbols.

    Returns
    -------
    exprs : dict
        ``"M", "M^-1", "C(nu)", "D(nu)", "R(psi)", "f(x, tau, delta)", "x1", "x2", "f_e",
        "G_e", "tau(a)"`` -> SX, in the coefficients of :data:`~usvopt.params.PARAM_NAMES`
        and the named states ``x, y, psi, u, v, r``, forces ``tau_u, tau_v, tau_r``,
        disturbance ``delta_u, ...``, reference ``x_d, y_d, psi_d`` (and ``_dot``, ``_ddot``),
        virtual acceleration ``a_x, a_y, a_psi``.
    symbols : list of SX
        Every free symbol, as column vectors (p first), for :func:`to_sympy`.
    """
    model = VesselModel(params, symbolic="SX")
    ed = ErrorDynamics(model)
    x = _named(STATE_NAMES)
    tau = _named(["tau_u", "tau_v", "tau_r"])
    delta = _named(["delta_u", "delta_v", "delta_r"])
    eta_d = _named(["x_d", "y_d", "psi_d"])
    eta_d_dot = _named(["x_d_dot", "y_d_dot", "psi_d_dot"])
    eta_d_ddot = _named(["x_d_ddot", "y_d_ddot", "psi_d_ddot"])
    a = _named(["a_x", "a_y", "a_psi"])
    nu = x[3:6]
    x1, x2 = ed.error_exprs(x, eta_d, eta_d_dot)
    exprs = {
        "M": model.M_mat,
        "M^-1": model.Minv_mat,
        "C(nu)": model.C_expr(nu),
        "D(nu)": model.D_expr(nu),
        "R(psi)": model.R_expr(x[2]),
        "f(x, tau, delta)": model.f_expr(x, tau, delta),
        "x1": x1,
        "x2": x2,
        "f_e": ed.fe_expr(x, eta_d_ddot),
        "G_e": ed.Ge_expr(x),
        "tau(a)": ed.tau_expr(x, eta_d_ddot, a),
    }
    return exprs, [model.p, x, tau, delta, eta_d, eta_d_dot, eta_d_ddot, a]


def describe_symbols(params: VesselParams | None = None) -> str:
    """Text of :func:`named_expressions` as CasADi prints SX (``@k`` shared subexpressions)."""
    exprs, _ = named_expressions(params)
    p = params or SET_B
    lines = [
        "CyberShip II in named coefficients (Fossen's notation; X_uu is X_|u|u, Y_rv is Y_|r|v, ...)",
        "p = [" + ", ".join(PARAM_NAMES) + "]",
        "values (" + ("Set A" if p == SET_A else "Set B" if p == SET_B else "given set") + "): "
        + ", ".join(f"{n}={getattr(p, n):g}" for n in PARAM_NAMES),
    ]
    for name, e in exprs.items():
        lines += ["", f"{name} =", str(ca.simplify(e))]
    return "\n".join(lines)


# ---------------------------------------------------------------------- SymPy
_LATEX_STATE = {"psi": r"\psi", "psi_d": r"\psi_d", "psi_d_dot": r"\dot{\psi}_d",
                "psi_d_ddot": r"\ddot{\psi}_d", "a_psi": r"a_{\psi}"}


def _latex_name(name: str) -> str:
    """LaTeX of a symbol name: X_udot -> X_{\\dot{u}}, Y_rv -> Y_{|r|v}, tau_u -> \\tau_{u}."""
    if name in _LATEX_STATE:
        return _LATEX_STATE[name]
    if name in ("Iz", "xg"):
        return name[0].upper() + "_{z}" if name == "Iz" else "x_{g}"
    head, _, sub = name.partition("_")
    if head in ("tau", "delta"):
        return rf"\{head}_{{{sub}}}"
    if name.endswith("_ddot"):
        return rf"\ddot{{{name.split('_')[0]}}}_d"
    if name.endswith("_dot") and name.count("_") == 2:
        return rf"\dot{{{name.split('_')[0]}}}_d"
    if head in ("X", "Y", "N") and sub:
        if sub.endswith("dot"):
            return rf"{head}_{{\dot{{{sub[0]}}}}}"
        if len(sub) == 2:
            return rf"{head}_{{|{sub[0]}|{sub[1]}}}"
        return f"{head}_{{{sub}}}"
    return name if not sub else f"{head}_{{{sub}}}"


def _sympy():
    try:
        import sympy
    except ImportError:  # pragma: no cover - depends on the environment
        return None
    return sympy


def _sympy_constant(sp, c: float):
    if c == int(c) and abs(c) < 1e15:
        return sp.Integer(int(c))
    fr = Fraction(c).limit_denominator(1000)
    if float(fr) == c:
        return sp.Rational(fr.numerator, fr.denominator)
    return sp.Float(repr(c), 17)


def to_sympy(expr: ca.SX, symbols: list[ca.SX]):
    """Convert a CasADi SX expression into a SymPy Matrix by walking its instruction list.

    Every symbol becomes a SymPy Symbol of the same name; constants that are exact small
    fractions become Rationals (0.5 -> 1/2), others Floats. Shared subexpressions are shared
    SymPy objects. Raises ValueError for an operation without a SymPy counterpart.

    Parameters
    ----------
    expr : casadi.SX
        A (dense or sparse) matrix expression.
    symbols : list of casadi.SX
        Column vectors of scalar symbols that contain every free symbol of ``expr``.
    """
    sp = _sympy()
    if sp is None:
        raise ImportError("sympy is not installed")
    ins = [ca.vec(s) for s in symbols]
    fun = ca.Function("to_sympy", ins, [expr])
    sym = [[sp.Symbol(str(s[i])) for i in range(s.numel())] for s in ins]
    unary = {
        ca.OP_NEG: lambda a: -a, ca.OP_SQ: lambda a: a**2, ca.OP_TWICE: lambda a: 2 * a,
        ca.OP_SQRT: sp.sqrt, ca.OP_SIN: sp.sin, ca.OP_COS: sp.cos, ca.OP_TAN: sp.tan,
        ca.OP_FABS: sp.Abs, ca.OP_SIGN: sp.sign, ca.OP_INV: lambda a: 1 / a, ca.OP_TANH: sp.tanh,
        ca.OP_EXP: sp.exp, ca.OP_LOG: sp.log, ca.OP_ATAN: sp.atan, ca.OP_ASIN: sp.asin,
        ca.OP_ACOS: sp.acos, ca.OP_SINH: sp.sinh, ca.OP_COSH: sp.cosh, ca.OP_FLOOR: sp.floor,
        ca.OP_CEIL: sp.ceiling, ca.OP_ASSIGN: lambda a: a, ca.OP_NOT: sp.Not,
    }
    binary = {
        ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b,
        ca.OP_MUL: lambda a, b: a * b, ca.OP_DIV: lambda a, b: a / b,
        ca.OP_POW: lambda a, b: a**b, ca.OP_CONSTPOW: lambda a, b: a**b,
        ca.OP_ATAN2: sp.atan2, ca.OP_FMIN: sp.Min, ca.OP_FMAX: sp.Max,
        ca.OP_LT: sp.StrictLessThan, ca.OP_LE: sp.LessThan, ca.OP_EQ: sp.Eq, ca.OP_NE: sp.Ne,
        ca.OP_AND: sp.And, ca.OP_OR: sp.Or,
        ca.OP_IF_ELSE_ZERO: lambda c, a: sp.Piecewise((a, c), (0, True)),
    }
    names = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
    work: dict[int, object] = {}
    sparsity = fun.sparsity_out(0)
    out = [sp.Integer(0)] * sparsity.nnz()
    for k in range(fun.n_instructions()):
        op = fun.instruction_id(k)
        i_in, i_out = fun.instruction_input(k), fun.instruction_output(k)
        if op == ca.OP_CONST:
            work[i_out[0]] = _sympy_constant(sp, float(fun.instruction_constant(k)))
        elif op == ca.OP_INPUT:
            work[i_out[0]] = sym[i_in[0]][i_in[1]]
        elif op == ca.OP_OUTPUT:
            out[i_out[1]] = work[i_in[0]]
        elif op in unary:
            work[i_out[0]] = unary[op](work[i_in[0]])
        elif op in binary:
            work[i_out[0]] = binary[op](work[i_in[0]], work[i_in[1]])
        else:
            raise ValueError(f"to_sympy: no SymPy counterpart for CasADi {names.get(op, op)}")
    rows, cols = sparsity.get_triplet()
    mat = sp.zeros(*expr.shape)
    for nz, (i, j) in enumerate(zip(rows, cols)):
        mat[i, j] = out[nz]
    return mat


def latex_document(params: VesselParams | None = None) -> str:
    """A standalone LaTeX document (amsmath) with the named expressions as SymPy prints them."""
    sp = _sympy()
    if sp is None:
        raise ImportError("sympy is not installed")
    exprs, symbols = named_expressions(params)
    names = {}
    for s in symbols:
        for i in range(s.numel()):
            n = str(s[i])
            names[sp.Symbol(n)] = _latex_name(n)
    heads = {"M": "M", "M^-1": "M^{-1}", "C(nu)": r"C(\nu)", "D(nu)": r"D(\nu)",
             "R(psi)": r"R(\psi)", "f(x, tau, delta)": r"\dot{x} = f(x, \tau, \delta)",
             "x1": "x_1", "x2": "x_2", "f_e": "f_e", "G_e": "G_e",
             "tau(a)": r"\tau(a) = G_e^{-1}(a - f_e)"}
    body = []
    for key, e in exprs.items():
        tex = sp.latex(to_sympy(e, symbols), symbol_names=names, mat_delim="(")
        body.append(f"% {key}\n\\[\n{heads[key]} = {tex}\n\\]")
    p = params or SET_B
    values = ", ".join(f"${_latex_name(n)} = {getattr(p, n):g}$" for n in PARAM_NAMES)
    return "\n".join([
        r"\documentclass{article}",
        r"\usepackage{amsmath}",
        r"\usepackage[landscape,margin=1cm]{geometry}",
        r"\begin{document}",
        r"\section*{CyberShip II: model and tracking-error dynamics (written by python -m usvopt.inspect)}",
        r"State $x = (x, y, \psi, u, v, r)$, $\nu = (u, v, r)$, force $\tau$, disturbance $\delta$,"
        r" reference $\eta_d = (x_d, y_d, \psi_d)$, virtual acceleration $a$;"
        r" $X_{|u|u}$ multiplies $|u| u$ (Fossen's notation).",
        "",
        *body,
        "",
        r"\paragraph{Values.} " + values,
        r"\end{document}",
        "",
    ])


# ---------------------------------------------------------------------- linearisation
def parse_point(text: str) -> np.ndarray:
    """Parse ``"u=0.3,v=0,r=0"`` into the state x0 [(6,)] (unspecified entries 0).

    Raises ValueError (one line) for an unknown name, a repeated name or a non-finite number.
    """
    x0 = np.zeros(6)
    seen = set()
    for item in filter(None, (s.strip() for s in str(text).split(","))):
        name, eq, val = item.partition("=")
        name = name.strip()
        if not eq or name not in STATE_NAMES:
            raise ValueError(
                f"--at: expected name=value with name in {', '.join(STATE_NAMES)}; got {item!r}"
            )
        if name in seen:
            raise ValueError(f"--at: {name} given twice")
        try:
            v = float(val)
        except ValueError:
            raise ValueError(f"--at: {name} must be a number; got {val.strip()!r}") from None
        if not math.isfinite(v):
            raise ValueError(f"--at: {name} must be finite; got {v}")
        seen.add(name)
        x0[STATE_NAMES.index(name)] = v
    return x0


@dataclass(frozen=True, kw_only=True)
class SteadyMotion(Reference):
    """The reference of a steady motion: constant body velocity (u, v, r) from pose eta0.

    eta_d(t) = eta0 + int_0^t R(psi0 + r s) [u, v, r] ds (heading psi0 + r t, wrapped): the path
    the vessel follows exactly under the trim force (:func:`trim_force`), so that a vessel on
    it has x1 = x2 = 0 at every t. Unlike the path references it carries the heading itself
    (sideslip v != 0 is allowed).

    Attributes
    ----------
    x0 : tuple of 6 float
        Initial pose and the constant body velocity [m, m, rad, m/s, m/s, rad/s].
    """

    x0: tuple = (0.0, 0.0, 0.0, 0.3, 0.0, 0.0)
    time_offset: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "x0", tuple(float(v) for v in np.asarray(self.x0, float).ravel()))
        if len(self.x0) != 6 or not all(math.isfinite(v) for v in self.x0):
            raise ValueError(f"SteadyMotion.x0 must be 6 finite numbers; got {self.x0!r}")
        check_range(self, "time_offset")

    def _pose(self, t):
        x, y, psi0, u, v, r = self.x0
        if r == 0.0:
            dx, dy = u * t, v * t
        else:
            # int_0^t R(r s) [u, v] ds, then rotated by psi0.
            dx = (u * ca.sin(r * t) + v * (ca.cos(r * t) - 1.0)) / r
            dy = (u * (1.0 - ca.cos(r * t)) + v * ca.sin(r * t)) / r
        c, s = math.cos(psi0), math.sin(psi0)
        return ca.vertcat(x + c * dx - s * dy, y + s * dx + c * dy, psi0 + r * t)

    def position_expr(self, t):
        return self._pose(t)[0:2]

    def expr(self, t):
        eta = self._pose(t + self.time_offset)
        eta_dot = ca.jacobian(eta, t)
        eta_ddot = ca.jacobian(eta_dot, t)
        return ca.vertcat(eta[0:2], wrap(eta[2])), eta_dot, eta_ddot


def trim_force(model: VesselModel, x0) -> np.ndarray:
    """The force that holds nu constant, tau0 = C(nu) nu + D(nu) nu [N, N, N m]."""
    nu = np.asarray(x0, float)[3:6]
    return np.asarray(model.C(nu) @ nu + model.D(nu) @ nu).ravel()


def reference_at(model: VesselModel, x0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(eta_d, eta_d_dot, eta_d_ddot) of the steady motion through x0, at x0:
    eta_d = eta0, eta_d_dot = R(psi0) nu, eta_d_ddot = R_dot nu = r R S nu (Fossen eq. 2.55)."""
    x0 = np.asarray(x0, float)
    R = np.asarray(model.R(x0[2]))
    nu = x0[3:6]
    return x0[0:3].copy(), R @ nu, x0[5] * R @ np.asarray(S_MATRIX) @ nu


def state_of_error(model: VesselModel, z, eta_d, eta_d_dot):
    """The vessel state x(z) for the error state z = [x1, x2] on a reference (SX/MX/DM).

    eta = eta_d + x1, nu = R(psi)^T (x2 + eta_d_dot): the inverse of
    :meth:`usvopt.errordyn.ErrorDynamics.error_exprs` near x1[2] = 0.
    """
    eta = eta_d + z[0:3]
    nu = ca.mtimes(model.R_expr(eta[2]).T, z[3:6] + eta_d_dot)
    return ca.vertcat(eta, nu)


def linearise_open_loop(model: VesselModel, x0) -> dict:
    """x_dot = f(x, tau) at (x0, tau0 = :func:`trim_force`): value and Jacobians by AD.

    Returns dict ``x0, tau0, x_dot, A (6, 6), B (6, 3), eig_A, eig_nu`` (eig_nu: of the
    velocity block A[3:, 3:], the surge-sway-yaw modes).
    """
    x0 = np.asarray(x0, float)
    tau0 = trim_force(model, x0)
    x = ca.SX.sym("x", 6)
    tau = ca.SX.sym("tau", 3)
    fx = model.f_expr(x, tau)
    J = ca.Function("lin", [x, tau], [fx, ca.jacobian(fx, x), ca.jacobian(fx, tau)])
    xd, A, B = (np.asarray(v) for v in J(x0, tau0))
    return {"x0": x0, "tau0": tau0, "x_dot": xd.ravel(), "A": A, "B": B,
            "eig_A": np.linalg.eigvals(A), "eig_nu": np.linalg.eigvals(A[3:, 3:])}


def closed_loop_error_jacobian(model: VesselModel, x0, K, tau0=None) -> dict:
    """Linearised error dynamics z_dot = A_e z + B_e dtau with the feedback dtau = K dx_meas.

    z = [x1, x2] on the steady-motion reference through x0; ``K`` [(3, 6)] is dtau/dx of the
    law with respect to the measured state (zero: the open loop with tau held at tau0).

    Returns dict ``A_e, B_e, Tz (dx/dz, 6 x 6), A_cl = A_e + B_e K Tz, eig_cl``.
    """
    x0 = np.asarray(x0, float)
    tau0 = trim_force(model, x0) if tau0 is None else np.asarray(tau0, float)
    eta_d, eta_d_dot, eta_d_ddot = reference_at(model, x0)
    ed = ErrorDynamics(model)
    z = ca.SX.sym("z", 6)
    tau = ca.SX.sym("tau", 3)
    xz = state_of_error(model, z, ca.DM(eta_d), ca.DM(eta_d_dot))
    rhs = ca.vertcat(z[3:6], ed.fe_expr(xz, ca.DM(eta_d_ddot)) + ca.mtimes(ed.Ge_expr(xz), tau))
    F = ca.Function("err_lin", [z, tau], [rhs, ca.jacobian(rhs, z), ca.jacobian(rhs, tau),
                                          ca.jacobian(xz, z)])
    val, A_e, B_e, Tz = (np.asarray(v) for v in F(np.zeros(6), tau0))
    A_cl = A_e + B_e @ np.asarray(K, float) @ Tz
    return {"z_dot": val.ravel(), "A_e": A_e, "B_e": B_e, "Tz": Tz, "A_cl": A_cl,
            "eig_cl": np.linalg.eigvals(A_cl)}


def linearise_error_dynamics(model: VesselModel, x0) -> dict:
    """The open-loop error dynamics at x0 (tau held at the trim): :func:`closed_loop_error_jacobian`
    with K = 0; ``eig`` their eigenvalues."""
    out = closed_loop_error_jacobian(model, x0, np.zeros((3, 6)))
    out["eig"] = out.pop("eig_cl")
    return out


def format_matrix(A, rows, cols, fmt: str = "{:.4g}") -> str:
    """A labelled text table of a matrix (negative zeros printed as 0)."""
    cells = [[fmt.format(float(v) + 0.0) for v in row] for row in np.asarray(A)]
    w = max([len(c) for row in cells for c in row] + [len(c) for c in cols]) + 2
    lw = max(len(r) for r in rows) + 2
    lines = [" " * lw + "".join(c.rjust(w) for c in cols)]
    for r, row in zip(rows, cells):
        lines.append(r.ljust(lw) + "".join(c.rjust(w) for c in row))
    return "\n".join(lines)


def format_eigs(eigs) -> str:
    """Eigenvalues sorted by real part, complex pairs as a +- bj."""
    ev = sorted(np.asarray(eigs), key=lambda z: (z.real, abs(z.imag)))
    out, i = [], 0
    while i < len(ev):
        z = ev[i]
        # A double root (critical damping) splits by ~sqrt(eps) in floating point: not a pair.
        if abs(z.imag) > 1e-6 * max(1.0, abs(z)):
            out.append(f"{z.real:.4g} +- {abs(z.imag):.4g}j")
            i += 2
        else:
            out.append(f"{z.real:.4g}")
            i += 1
    return ", ".join(out)


def describe_linearisation(model: VesselModel, x0) -> str:
    """Text of :func:`linearise_open_loop` and :func:`linearise_error_dynamics` at x0."""
    ol = linearise_open_loop(model, x0)
    er = linearise_error_dynamics(model, x0)
    xs = list(STATE_NAMES)
    zs = ["x1_x", "x1_y", "x1_psi", "x2_x", "x2_y", "x2_psi"]
    ts = ["tau_u", "tau_v", "tau_r"]
    vec = lambda v: "[" + ", ".join(f"{q:.6g}" for q in v) + "]"  # noqa: E731
    return "\n".join([
        f"Operating point x0 = {vec(ol['x0'])}  [m, m, rad, m/s, m/s, rad/s]",
        f"Trim force tau0 = C(nu) nu + D(nu) nu = {vec(ol['tau0'])}  [N, N, N m] (holds nu: nu_dot = 0)",
        f"x_dot = f(x0, tau0) = {vec(ol['x_dot'])}",
        "",
        "Open loop, A = df/dx (CasADi AD):",
        format_matrix(ol["A"], xs, xs),
        "",
        "B = df/dtau:",
        format_matrix(ol["B"], xs, ts),
        "",
        f"eigenvalues of A [1/s]: {format_eigs(ol['eig_A'])}",
        f"  of the velocity block dnu_dot/dnu (surge, sway-yaw modes): {format_eigs(ol['eig_nu'])}",
        "",
        "Error dynamics z = [x1, x2] on the steady motion through x0 (x1 = x2 = 0), tau = tau0 held:",
        "A_e = d[x2; f_e + G_e tau]/dz:",
        format_matrix(er["A_e"], zs, zs),
        "",
        "B_e = [0; G_e]:",
        format_matrix(er["B_e"], zs, ts),
        "",
        f"eigenvalues of A_e [1/s]: {format_eigs(er['eig'])}",
        f"|f_e + G_e tau0| at z = 0 (should be 0 on the steady motion): {np.max(np.abs(er['z_dot'])):.2e}",
    ])


# ---------------------------------------------------------------------- command line
class _Parser(argparse.ArgumentParser):
    """argparse with one line on stderr and exit status 2 for bad flags."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m usvopt.inspect", description=__doc__.splitlines()[0])
    p.add_argument("--params", choices=["A", "B"], default="B", help="parameter set (default B)")
    p.add_argument("--symbols", action="store_true",
                   help="print the expressions in the named coefficients (m, X_udot, Y_vv, ...)")
    p.add_argument("--latex", metavar="FILE",
                   help="write the named expressions as a LaTeX document (needs sympy: pip install .[inspect])")
    p.add_argument("--at", metavar="POINT",
                   help="operating point, e.g. u=0.3,v=0,r=0 (names x,y,psi,u,v,r; others 0): "
                        "evaluate and linearise the open loop and the error dynamics there")
    p.add_argument("--controller", metavar="NAME",
                   help="closed-loop linearisation of a registered tracker (or 'all'): poles and "
                        "force per unit of sensor noise (controllers.analysis); at --at, "
                        "default u=0.3")
    p.add_argument("--codegen", metavar="DIR", help="write C sources for the model functions to DIR")
    return p


def _fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    params = SET_A if args.params == "A" else SET_B
    model = VesselModel(params)
    x0 = None
    if args.at is not None:
        try:
            x0 = parse_point(args.at)
        except ValueError as exc:
            return _fail(str(exc))
    if args.controller is not None:
        # Application entry point, not library code: the closed-loop analysis belongs to the
        # controllers package, reached by name only here (see CLOSED_LOOP_HOOK).
        mod_name, _, fn = CLOSED_LOOP_HOOK.partition(":")
        try:
            hook = getattr(importlib.import_module(mod_name), fn)
        except ImportError as exc:
            return _fail(f"--controller needs the controllers package ({exc})")
        return int(hook(args, model, x0))
    if args.codegen:
        try:
            # Probe the folder first: CasADi reports a file it cannot open as a RuntimeError.
            Path(args.codegen).mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=args.codegen):
                pass
            path = codegen(args.codegen, model)
        except (OSError, RuntimeError) as exc:
            why = (exc.strerror if isinstance(exc, OSError) and exc.strerror
                   else " ".join(str(exc).split()[-4:]))
            return _fail(f"cannot write C code to {args.codegen!r}: {why}")
        sys.stdout.write(f"wrote {path} and {path.with_suffix('.h')} "
                         f"({', '.join(CODEGEN_FUNCTIONS)})\n")
        return 0
    if args.latex:
        if _sympy() is None:
            return _fail("--latex needs sympy: pip install 'usvopt[inspect]' (or pip install sympy)")
        try:
            text = latex_document(params)
            Path(args.latex).write_text(text)
        except OSError as exc:
            return _fail(f"cannot write {args.latex!r}: {exc.strerror}")
        sys.stdout.write(f"wrote {args.latex} ({len(named_expressions(params)[0])} expressions)\n")
        return 0
    if x0 is not None:
        sys.stdout.write(describe_linearisation(model, x0) + "\n")
        return 0
    sys.stdout.write((describe_symbols(params) if args.symbols else describe(model)) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
