"""CyberShip II parameters (Set B default, Set A alternative) and actuator limits.

Sources
-------
Skjetne, Smogeli & Fossen (2004), "A nonlinear ship manoeuvering model: identification and
adaptive control with experiments for a model ship", MIC 25(1):3-27 (Set A); the article's
Table 3 (Set B, a widely copied rounding, completed with the original terms it omits).
Actuator limits: NTNU-TTO/colav-simulator ``colav_simulator/core/models.py`` CyberShip II
(|tau_u| <= 2 N, |tau_v| <= 1.5 N, |tau_r| <= 1.5 N m). See ``shared/reference/cybership2.md``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields

import numpy as np

from .validation import check_range, check_vector

__all__ = [
    "VesselParams", "SET_A", "SET_B", "DAMPING_FIELDS", "ADDED_MASS_FIELDS", "PARAM_NAMES",
    "mass_matrix_entries",
]

#: Hydrodynamic damping derivatives (the fields a plant-uncertainty draw perturbs).
DAMPING_FIELDS = (
    "X_u", "X_uu", "X_uuu",
    "Y_v", "Y_vv", "Y_rv", "Y_r", "Y_vr", "Y_rr",
    "N_v", "N_vv", "N_rv", "N_r", "N_vr", "N_rr",
)
#: Added-mass derivatives.
ADDED_MASS_FIELDS = ("X_udot", "Y_vdot", "Y_rdot", "N_vdot", "N_rdot")
#: The model's coefficients in the order of the parameter vector p (every field but the
#: actuator limits, which the dynamics do not contain): ``m, Iz, xg``, the added masses, the
#: damping derivatives. :meth:`VesselParams.vector` and ``usvopt.model.parameter_symbols`` use it.
PARAM_NAMES = ("m", "Iz", "xg") + ADDED_MASS_FIELDS + DAMPING_FIELDS


def mass_matrix_entries(p) -> list[list]:
    """M = M_RB + M_A as nested rows, for any ``p`` with the named coefficients as attributes.

    The one formula of the inertia matrix (Fossen 2021, eq. 6.3-6.4; Skjetne et al. 2004):
    ``p`` may hold floats (a :class:`VesselParams`) or CasADi symbols (the named-parameter model
    of :mod:`usvopt.model`). Its zeros are structural (3-DOF, port-starboard symmetric hull).
    """
    m11 = p.m - p.X_udot
    m22 = p.m - p.Y_vdot
    m23 = p.m * p.xg - p.Y_rdot
    m32 = p.m * p.xg - p.N_vdot
    m33 = p.Iz - p.N_rdot
    return [[m11, 0.0, 0.0], [0.0, m22, m23], [0.0, m32, m33]]


@dataclass(frozen=True, kw_only=True)
class VesselParams:
    """CyberShip II 3-DOF manoeuvring parameters (Fossen's notation).

    ``X_uu`` stands for X_|u|u, ``Y_rv`` for Y_|r|v, and so on (the first letter after the
    underscore is the velocity under the absolute value).

    Attributes
    ----------
    m : float
        Mass [kg].
    Iz : float
        Yaw moment of inertia about the CO [kg m^2].
    xg : float
        Longitudinal centre of gravity [m].
    X_udot, Y_vdot, Y_rdot, N_vdot, N_rdot : float
        Added-mass derivatives [kg, kg m, kg m^2].
    X_u ... N_rr : float
        Linear and quadratic/cubic damping derivatives (SI units).
    tau_max : tuple of 3 float
        Actuator limits |tau_i| <= tau_max[i] on [surge N, sway N, yaw N m].
    """

    m: float = 23.8
    Iz: float = 1.76
    xg: float = 0.046
    X_udot: float = -2.0
    Y_vdot: float = -10.0
    Y_rdot: float = 0.0
    N_vdot: float = 0.0
    N_rdot: float = -1.0
    X_u: float = -0.7225
    X_uu: float = -1.3274
    X_uuu: float = -5.8664
    Y_v: float = -0.8612
    Y_vv: float = -36.2823
    Y_rv: float = -0.805
    Y_r: float = 0.1079
    Y_vr: float = -0.845
    Y_rr: float = -3.45
    N_v: float = 0.1052
    N_vv: float = 5.0437
    N_rv: float = 0.13
    N_r: float = -1.9
    N_vr: float = 0.08
    N_rr: float = -0.75
    tau_max: tuple[float, float, float] = (2.0, 1.5, 1.5)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name != "tau_max":
                check_range(self, f.name, low=None, high=None)
        check_range(self, "m", low=0.0, low_open=True)
        check_range(self, "Iz", low=0.0, low_open=True)
        # Dissipativity of the diagonal terms: the plant must lose energy when unforced.
        for name in ("X_u", "X_uu", "X_uuu", "Y_v", "Y_vv", "N_r", "N_rr"):
            check_range(self, name, high=0.0)
        lim = check_vector(self, "tau_max", size=3, low=0.0, low_open=True)
        object.__setattr__(self, "tau_max", tuple(float(v) for v in lim))
        eig = np.linalg.eigvalsh(self.mass_matrix())
        if eig.min() <= 0.0:
            raise ValueError(
                "VesselParams: the mass matrix M = M_RB + M_A must be positive definite; "
                f"got eigenvalues {np.round(eig, 4).tolist()}"
            )

    # Derived quantities (Fossen 2021, eq. 6.3-6.4; reference/cybership2.md).
    def mass_matrix(self) -> np.ndarray:
        """System inertia matrix M = M_RB + M_A [(3, 3)], symmetric since Y_rdot = N_vdot."""
        return np.array(mass_matrix_entries(self))

    def vector(self) -> np.ndarray:
        """The coefficients as the parameter vector p [(23,)], in :data:`PARAM_NAMES` order."""
        return np.array([float(getattr(self, n)) for n in PARAM_NAMES])

    @classmethod
    def from_vector(cls, values, *, tau_max=None) -> "VesselParams":
        """The parameter set whose :meth:`vector` is ``values`` (validated as any other);
        ``tau_max`` [N, N, N m] the class default when None."""
        v = np.asarray(values, dtype=float).ravel()
        if v.shape != (len(PARAM_NAMES),):
            raise ValueError(
                f"VesselParams.from_vector: values must have {len(PARAM_NAMES)} entries "
                f"({', '.join(PARAM_NAMES)}); got shape {np.shape(values)}"
            )
        extra = {} if tau_max is None else {"tau_max": tuple(tau_max)}
        return cls(**dict(zip(PARAM_NAMES, (float(x) for x in v))), **extra)

    @property
    def tau_max_array(self) -> np.ndarray:
        """Actuator limits as an array [N, N, N m]."""
        return np.asarray(self.tau_max, dtype=float)

    def replace(self, **changes) -> "VesselParams":
        """Return a copy with fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def scaled(self, factors: dict[str, float]) -> "VesselParams":
        """Return a copy with the named coefficients multiplied by the given factors."""
        bad = sorted(set(factors) - {f.name for f in fields(self)} - {"tau_max"})
        if bad:
            raise ValueError(f"VesselParams.scaled: unknown coefficients {bad}")
        return dataclasses.replace(
            self, **{k: getattr(self, k) * float(v) for k, v in factors.items()}
        )


#: Set B: the article's Table 3 (rounded), completed; the default.
SET_B = VesselParams()

#: Set A: Skjetne, Smogeli & Fossen (2004), the original identification.
SET_A = VesselParams(
    X_u=-0.72253, X_uu=-1.32742, X_uuu=-5.86643,
    Y_v=-0.88965, Y_vv=-36.47287, Y_rv=-0.805, Y_r=-7.250, Y_vr=-0.845, Y_rr=-3.45,
    N_v=0.03130, N_vv=3.95645, N_rv=0.130, N_r=-1.900, N_vr=0.080, N_rr=-0.750,
)
