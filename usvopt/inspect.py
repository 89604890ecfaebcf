"""Print the symbolic vessel model and tracking-error dynamics; optionally generate C code.

    python -m usvopt.inspect                 # M, C(nu), D(nu), f, f_e, G_e, tau(a)
    python -m usvopt.inspect --params A      # Skjetne et al. (2004) Set A instead of Set B
    python -m usvopt.inspect --codegen out/  # C sources (+ header) for f, f_e, G_e, tau(a)

Expressions are simplified with CasADi's ``simplify`` and printed with their shared
subexpressions (``@1 = ...``) as CasADi prints SX.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import casadi as ca

from .errordyn import ErrorDynamics
from .model import VesselModel
from .params import SET_A, SET_B

__all__ = ["main", "build_parser", "codegen", "CODEGEN_FUNCTIONS"]

#: Functions written by ``--codegen``, in the generated file ``usvopt_model.c``.
CODEGEN_FUNCTIONS = ("f", "f_e", "G_e", "tau_from_accel", "errors")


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
    """Human-readable text of the model and the error dynamics."""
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m usvopt.inspect", description=__doc__.splitlines()[0])
    p.add_argument("--params", choices=["A", "B"], default="B", help="parameter set (default B)")
    p.add_argument("--codegen", metavar="DIR", help="write C sources for the model functions to DIR")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    model = VesselModel(SET_A if args.params == "A" else SET_B)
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
            print(f"error: cannot write C code to {args.codegen!r}: {why}", file=sys.stderr)
            return 2
        sys.stdout.write(f"wrote {path} and {path.with_suffix('.h')} "
                         f"({', '.join(CODEGEN_FUNCTIONS)})\n")
        return 0
    sys.stdout.write(describe(model) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
