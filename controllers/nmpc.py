"""``nmpc`` and ``nmpc-rti``: the NMPC of Table 5 and its real-time-iteration variant.

Both are configurations of :class:`controllers.ocp.MPCController` over the same
:class:`~controllers.ocp.TrackingOCP` (multiple shooting, RK4 of the shared CyberShip II model,
20 stages of 0.1 s, soft obstacle clearance for the 3 nearest obstacles, input bounds equal to
the plant's limits); they differ only in the solver:

``nmpc``
    IPOPT to convergence (iteration cap 50, wall-time safety net 1 s), warm-started primal and
    dual from the shifted previous solution.
``nmpc-rti``
    One Gauss-Newton SQP iteration per control step (Diehl et al. 2005), its QP solved by OSQP
    (polished, 200-iteration cap). qrqp (which can be compiled with the whole step) is an
    option (``qp_solver="qrqp"``); on this problem, with the clearance slacks active, it
    returns QP points that break their own bounds often enough to be a poor default (see the
    issue notes).

Neither uses the APF layer: obstacles enter as constraints.

References
----------
Rawlings, Mayne & Diehl, *Model Predictive Control*, 2nd ed., 2017. Diehl, Bock & Schloeder,
SIAM J. Control Optim. 43(5), 2005 (real-time iteration).
"""

from __future__ import annotations

from dataclasses import dataclass

from .ocp import MPCController, MPCParams

__all__ = ["NMPC", "NMPCParams", "NMPCRTI", "NMPCRTIParams"]


@dataclass(frozen=True, kw_only=True)
class NMPCParams(MPCParams):
    """Parameters of ``nmpc`` (see :class:`~controllers.ocp.MPCParams`); IPOPT."""

    solver: str = "ipopt"


class NMPC(MPCController):
    """Nonlinear MPC with obstacle constraints, solved by IPOPT each step."""

    Params = NMPCParams
    name = "nmpc"


@dataclass(frozen=True, kw_only=True)
class NMPCRTIParams(MPCParams):
    """Parameters of ``nmpc-rti`` (see :class:`~controllers.ocp.MPCParams`); one SQP
    iteration per step with a Gauss-Newton Hessian."""

    solver: str = "rti"
    qp_solver: str = "osqp"
    qp_max_iter: int = 200


class NMPCRTI(MPCController):
    """Real-time-iteration NMPC: one Gauss-Newton SQP step per control period."""

    Params = NMPCRTIParams
    name = "nmpc-rti"
