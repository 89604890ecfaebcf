"""The solvers by name (:data:`SOLVERS`, :func:`make_solver`)."""

from __future__ import annotations

from .fatrop import FatropSolver
from .ipopt import IpoptSolver
from .problem import TrackingOCP
from .rti import RTISolver

__all__ = ["SOLVERS", "make_solver"]

#: The OCP solvers by name (``MPCParams.solver``).
SOLVERS = {"ipopt": IpoptSolver, "fatrop": FatropSolver, "rti": RTISolver}


def make_solver(kind: str, ocp: TrackingOCP, **options):
    """Build a solver by name: ``"ipopt"``, ``"fatrop"`` or ``"rti"``."""
    cls = SOLVERS.get(kind)
    if cls is None:
        raise ValueError(f"make_solver: solver must be one of 'ipopt', 'fatrop', 'rti'; got {kind!r}")
    return cls(ocp, **options)
