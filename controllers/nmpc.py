"""``nmpc`` and ``nmpc-rti``: the NMPC of Table 5 and its real-time-iteration variant.

Both are configurations of :class:`controllers.ocp.MPCController` over the same
:class:`~controllers.ocp.TrackingOCP`: multiple shooting, RK4 of the shared CyberShip II model
(its damping's |.| smoothed, see :data:`controllers.ocp.ABS_SMOOTHING`), 20 stages of 0.3 s
(a 6 s horizon) at a 0.1 s control period, soft obstacle clearance for the 3 nearest obstacles
(constant-velocity prediction, d_safe + radii + a 5 cm buffer), input bounds equal to the
plant's limits. They differ only in the solver:

``nmpc``
    fatrop (Vanroye et al. 2023, the structure-exploiting interior point for OCPs; u_{k-1}
    lifted into the state so that the Hessian stays stage-wise) to convergence, iteration cap
    50, warm-started from the previous solution shifted by one control period (primal only:
    CasADi 3.8.2's fatrop interface takes no duals). ``solver="ipopt"`` solves the same
    problem by IPOPT (warm-started primal and dual, wall-time safety net 1 s). Why fatrop:
    on the TUNE_SEED trials of results/peers/tune_seed/README.md it never came near its
    iteration cap and reached IPOPT's closed-loop cost to 3-4 digits, and in every peers run
    its time per step has a shorter tail than IPOPT's, whose p95 is further from its median
    than issue 16's 2x (results/peers/README.md).
``nmpc-rti``
    One Gauss-Newton SQP iteration per control step (Diehl et al. 2005), its QP solved by HPIPM
    (Riccati-based interior point over the stages, 50-iteration cap) on the lifted OCP. OSQP
    and qrqp are options (``qp_solver=``); qrqp returns points that break its own bounds on
    this problem once clearances are active (see ``results/peers/README.md``).

Why a 6 s horizon: at the course's 0.3 m/s the clearance discs (1.25-1.9 m between centres)
must be seen early enough to side-step, and CyberShip II, with 1.5 N of sway force, needs
several seconds to move a metre sideways. On TUNE_SEED trials of sports-boundary-v1 a 2 s
horizon lost the course behind obstacles and 6 s was the shortest that kept it (the horizon
study: results/nmpc_design/README.md); the stages are 0.3 s so that N stays 20.

Neither uses the APF layer: obstacles enter as constraints.

References
----------
Rawlings, Mayne & Diehl, *Model Predictive Control*, 2nd ed., 2017. Diehl, Bock & Schloeder,
SIAM J. Control Optim. 43(5), 2005 (real-time iteration). Frison & Diehl, IFAC 2020 (HPIPM).
Vanroye et al., IROS 2023 (fatrop).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .ocp import MPCController, MPCParams

__all__ = ["NMPC", "NMPCParams", "NMPCRTI", "NMPCRTIParams"]


@dataclass(frozen=True, kw_only=True)
class NMPCParams(MPCParams):
    """Parameters of ``nmpc`` (see :class:`~controllers.ocp.MPCParams`); fatrop (the module
    says why; ``solver="ipopt"`` for IPOPT)."""

    solver: str = "fatrop"


class NMPC(MPCController):
    """Nonlinear MPC with obstacle constraints, solved to convergence by fatrop each step."""

    Params = NMPCParams
    name = "nmpc"


@dataclass(frozen=True, kw_only=True)
class NMPCRTIParams(MPCParams):
    """Parameters of ``nmpc-rti`` (see :class:`~controllers.ocp.MPCParams`); one SQP
    iteration per step with a Gauss-Newton Hessian, the QP by HPIPM.

    Beyond :class:`~controllers.ocp.MPCParams`:

    hpipm_lib : str, optional
        With ``qp_solver="hpipm-direct"``: folder of the HPIPM build to call (``libhpipm.so``
        and its ``libblasfeo.so``; :func:`controllers.ocp.hpipm_direct.hpipm_library`), such as
        acados's x86-64 AVX2/FMA build that ``python -m benchmarks.tools.get_hpipm`` fetches. None:
        the one in CasADi's wheel, whose BLASFEO has generic C kernels.
    """

    solver: str = "rti"
    qp_solver: str = "hpipm"
    qp_max_iter: int = 50
    hpipm_lib: str | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.hpipm_lib is not None:
            if self.qp_solver != "hpipm-direct":
                raise ValueError(f"{type(self).__name__}.hpipm_lib applies to "
                                 f"qp_solver='hpipm-direct' only; got qp_solver="
                                 f"{self.qp_solver!r}")
            lib = Path(str(self.hpipm_lib)).expanduser()
            if not ((lib / "libhpipm.so").is_file() and (lib / "libblasfeo.so").is_file()):
                raise ValueError(f"{type(self).__name__}.hpipm_lib must be a folder holding "
                                 f"libhpipm.so and libblasfeo.so; got {self.hpipm_lib!r}")
            object.__setattr__(self, "hpipm_lib", str(self.hpipm_lib))


class NMPCRTI(MPCController):
    """Real-time-iteration NMPC: one Gauss-Newton SQP step per control period."""

    Params = NMPCRTIParams
    name = "nmpc-rti"

    def solver_options(self) -> dict:
        """:meth:`MPCController.solver_options`, and with ``qp_solver="hpipm-direct"`` the
        HPIPM build of ``hpipm_lib`` (:func:`controllers.ocp.hpipm_direct.hpipm_library`)."""
        opts = super().solver_options()
        if self.params.qp_solver == "hpipm-direct":
            opts["qp_options"] = {"library": self.params.hpipm_lib}
        return opts
