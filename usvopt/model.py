"""The CyberShip II vessel model: one CasADi definition shared by plant and controllers.

State ``x = [x, y, psi, u, v, r]`` (NED position [m], heading [rad], body velocities
[m/s, m/s, rad/s]); input ``tau = [tau_u, tau_v, tau_r]`` [N, N, N m].

    eta_dot = R(psi) nu
    M nu_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau + delta,      nu_r = nu - nu_c

(Fossen 2021, eq. 6.3 and 10.1). With no current ``nu_r = nu`` and this is the model of the
article's eq. (3).

Named parameters
----------------
Every expression is written once, as a function of the named coefficients of
:data:`usvopt.params.PARAM_NAMES` (m, Iz, xg, X_udot, ..., N_rr): the builders below read them
from a view of the parameter vector p. ``VesselModel(params)`` hands the builders the values of a
:class:`~usvopt.params.VesselParams` (the numeric model that the simulator, the controllers and
the OCPs use: the constants are folded when the graph is built, by the same IEEE operations in
the same order as evaluating the symbolic graph at those values);
``VesselModel(params, symbolic="SX")`` hands them the symbols of :func:`parameter_symbols`, and
every Function takes p as a last input ``"p"`` (``model.p_values`` the nominal values). The one
place where the two differ is M^-1: the numeric model inverts the evaluated M (LAPACK, as it
always has: the committed closed loops depend on its last bits), the symbolic one uses the
closed-form inverse of M's block structure; they agree to rounding
(``tests/usvopt/test_inspect.py`` bounds the difference).

References
----------
Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021,
eq. (6.3), (10.1). Skjetne, Smogeli & Fossen (2004), MIC 25(1).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .validation import check_int, check_range
from .params import DAMPING_FIELDS, PARAM_NAMES, VesselParams, mass_matrix_entries

__all__ = ["VesselModel", "W_SIZE", "plant_step_function", "parameter_symbols", "SYMBOLIC_KINDS",
           "parametric_plant_step", "plant_coefficients", "N_PLANT_COEFFICIENTS"]

#: Layout of the plant's exogenous input w per base step:
#: ``[f_body (3) [N, N, N m], f_ned (3) [N, N, N m], v_c (2) NED current [m/s]]``.
#: Body-frame forces enter as they are; NED forces are rotated into the body frame by the
#: plant (their yaw moment passes through); the current enters the kinetics through nu_r.
W_SIZE = 8

#: Symbol types of the named-parameter model.
SYMBOLIC_KINDS = ("SX", "MX")


def parameter_symbols(kind: str = "SX"):
    """The parameter vector p as CasADi symbols, in :data:`~usvopt.params.PARAM_NAMES` order.

    ``"SX"``: a column of scalar symbols named ``m, Iz, xg, X_udot, ...`` (printed by name);
    ``"MX"``: one MX symbol ``p`` of that size (entry i is ``PARAM_NAMES[i]``).
    """
    if kind == "SX":
        return ca.vertcat(*[ca.SX.sym(n) for n in PARAM_NAMES])
    if kind == "MX":
        return ca.MX.sym("p", len(PARAM_NAMES))
    raise ValueError(f"parameter_symbols: kind must be one of {SYMBOLIC_KINDS}; got {kind!r}")


class _Coefficients:
    """The named entries of p (floats or symbols) as attributes, for the expression builders."""

    def __init__(self, values: dict):
        self.__dict__.update(values)


def _block_inverse(M):
    """Closed-form inverse of M's structure [[m11, 0, 0], [0, m22, m23], [0, m32, m33]]."""
    det = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    return ca.vertcat(
        ca.horzcat(1 / M[0, 0], 0, 0),
        ca.horzcat(0, M[2, 2] / det, -M[1, 2] / det),
        ca.horzcat(0, -M[2, 1] / det, M[1, 1] / det),
    )


class VesselModel:
    """CyberShip II model with named CasADi Functions, built once (numeric or named-parameter).

    Parameters
    ----------
    params : VesselParams, optional
        Vessel parameters; Set B (:data:`usvopt.params.SET_B`) when None. For a symbolic model,
        the nominal values of p (:attr:`p_values`) and the actuator limits.
    symbolic : {None, "SX", "MX"}
        None: the numeric model. ``"SX"`` / ``"MX"``: the coefficients are the symbols
        :attr:`p` (:func:`parameter_symbols`), and every Function below takes p as an extra
        last input named ``"p"`` (e.g. ``f(x, tau, delta, p)``), so an optimiser or an
        estimator can treat them as unknowns.

    Attributes
    ----------
    params : VesselParams
    p : casadi.SX or MX or None
        Parameter symbols (None for the numeric model).
    p_values : ndarray (23,)
        ``params.vector()``: the values of p that give the numeric model.
    param_inputs, param_input_names : tuple
        ``(p,)`` and ``("p",)`` for a symbolic model, empty for the numeric one: the extra
        Function inputs (used by :class:`usvopt.errordyn.ErrorDynamics` too).
    M_mat, Minv_mat : casadi.DM or SX or MX (3, 3)
        Inertia matrix and its inverse as the expressions use them.
    M_num, Minv_num : ndarray (3, 3) or None
        Numeric inertia matrix and inverse (None for a symbolic model).
    M : casadi.Function ``() -> M``
    R : casadi.Function ``psi -> R(psi)``
    C : casadi.Function ``nu -> C(nu)`` (Coriolis-centripetal, rigid body + added mass)
    D : casadi.Function ``nu -> D(nu)`` (damping)
    f : casadi.Function ``(x, tau, delta) -> x_dot`` (no current)
    f_current : casadi.Function ``(x, tau, delta, v_c) -> x_dot`` (current through nu_r)
    """

    def __init__(self, params: VesselParams | None = None, *, symbolic: str | None = None):
        if params is None:
            params = VesselParams()
        if not isinstance(params, VesselParams):
            raise ValueError(f"VesselModel.params must be a VesselParams; got {type(params).__name__}")
        if symbolic is not None and symbolic not in SYMBOLIC_KINDS:
            raise ValueError(
                f"VesselModel.symbolic must be None or one of {SYMBOLIC_KINDS}; got {symbolic!r}"
            )
        self.params = params
        self.p_values = params.vector()
        self.tau_max = params.tau_max_array
        if symbolic is None:
            # The values themselves: each constant sub-expression is folded as it is built.
            self.p = None
            self._c = params
            self.M_num = params.mass_matrix()
            self.Minv_num = np.linalg.inv(self.M_num)
            self._M = self.M_num
            self.M_mat = ca.DM(self.M_num)
            self.Minv_mat = ca.DM(self.Minv_num)
            self.param_inputs, self.param_input_names = (), ()
        else:
            self.p = parameter_symbols(symbolic)
            self._c = _Coefficients({n: self.p[i] for i, n in enumerate(PARAM_NAMES)})
            self.M_num = self.Minv_num = None
            rows = mass_matrix_entries(self._c)
            self.M_mat = self._M = ca.vertcat(*[ca.horzcat(*r) for r in rows])
            self.Minv_mat = _block_inverse(self.M_mat)
            self.param_inputs, self.param_input_names = (self.p,), ("p",)
        pin, pnames = list(self.param_inputs), list(self.param_input_names)
        S = ca.SX if symbolic is None else getattr(ca, symbolic)

        psi = S.sym("psi")
        nu = S.sym("nu", 3)
        self.R = ca.Function("R", [psi], [self.R_expr(psi)], ["psi"], ["R"])
        self.M = ca.Function("M", pin, [self.M_mat], pnames, ["M"])
        self.C = ca.Function("C", [nu, *pin], [self.C_expr(nu)], ["nu", *pnames], ["C"])
        self.D = ca.Function("D", [nu, *pin], [self.D_expr(nu)], ["nu", *pnames], ["D"])

        x = S.sym("x", 6)
        tau = S.sym("tau", 3)
        delta = S.sym("delta", 3)
        v_c = S.sym("v_c", 2)
        self.f_current = ca.Function(
            "f_current", [x, tau, delta, v_c, *pin], [self.f_expr(x, tau, delta, v_c)],
            ["x", "tau", "delta", "v_c", *pnames], ["x_dot"],
        )
        self.f = ca.Function(
            "f", [x, tau, delta, *pin], [self.f_expr(x, tau, delta)], ["x", "tau", "delta", *pnames],
            ["x_dot"],
        )

    # ------------------------------------------------------------------ expressions
    @staticmethod
    def R_expr(psi):
        """Rotation body -> NED about z, R(psi) (Fossen eq. 2.18)."""
        c, s = ca.cos(psi), ca.sin(psi)
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))

    def C_expr(self, nu):
        """C(nu) = C_RB(nu) + C_A(nu), skew-symmetric (cybership2.md)."""
        M = self._M
        u, v, r = nu[0], nu[1], nu[2]
        c13 = -M[1, 1] * v - 0.5 * (M[1, 2] + M[2, 1]) * r
        c23 = M[0, 0] * u
        return ca.vertcat(
            ca.horzcat(0, 0, c13), ca.horzcat(0, 0, c23), ca.horzcat(-c13, -c23, 0)
        )

    def D_expr(self, nu, smooth: float = 0.0):
        """D(nu) = D_L + D_NL(nu) (cybership2.md, Skjetne et al. 2004 eq. 13).

        ``smooth`` > 0 replaces each |a| by a tanh(a / smooth) (smooth, within 0.28 smooth of
        |a|, exact exponentially fast beyond): the cross terms |r| v and |v| r make the exact
        model's derivatives jump at r = 0 and v = 0, which stalls Newton-type optimisers
        (IPOPT cycles there). The plant keeps the exact model (0, the default).
        """
        p = self._c
        u, v, r = nu[0], nu[1], nu[2]
        if smooth > 0.0:
            au, av, ar = (a * ca.tanh(a / smooth) for a in (u, v, r))
        else:
            au, av, ar = ca.fabs(u), ca.fabs(v), ca.fabs(r)
        d11 = -p.X_u - p.X_uu * au - p.X_uuu * u**2
        d22 = -p.Y_v - p.Y_vv * av - p.Y_rv * ar
        d23 = -p.Y_r - p.Y_vr * av - p.Y_rr * ar
        d32 = -p.N_v - p.N_vv * av - p.N_rv * ar
        d33 = -p.N_r - p.N_vr * av - p.N_rr * ar
        return ca.vertcat(
            ca.horzcat(d11, 0, 0), ca.horzcat(0, d22, d23), ca.horzcat(0, d32, d33)
        )

    def nu_dot_expr(self, nu, tau, delta, nu_r=None, *, smooth: float = 0.0):
        """Body acceleration M^-1 (tau + delta - C(nu_r) nu_r - D(nu_r) nu_r) (``smooth``: see
        :meth:`D_expr`)."""
        if nu_r is None:
            nu_r = nu
        rhs = (tau + delta - ca.mtimes(self.C_expr(nu_r), nu_r)
               - ca.mtimes(self.D_expr(nu_r, smooth), nu_r))
        return ca.mtimes(self.Minv_mat, rhs)

    def f_expr(self, x, tau, delta=None, v_c=None, *, smooth: float = 0.0):
        """State derivative x_dot for state x, force tau, disturbance delta, NED current v_c
        (``smooth``: see :meth:`D_expr`)."""
        if delta is None:
            delta = ca.DM.zeros(3)
        psi, nu = x[2], x[3:6]
        eta_dot = ca.mtimes(self.R_expr(psi), nu)
        if v_c is None:
            return ca.vertcat(eta_dot, self.nu_dot_expr(nu, tau, delta, smooth=smooth))
        c, s = ca.cos(psi), ca.sin(psi)
        # Current velocity in the body frame, nu_c = R(psi)^T [v_c; 0]; for a current that is
        # constant in NED, nu_c_dot = [r nu_c,v, -r nu_c,u, 0] (Fossen 2021, eq. 10.7).
        ncu = c * v_c[0] + s * v_c[1]
        ncv = -s * v_c[0] + c * v_c[1]
        nu_c = ca.vertcat(ncu, ncv, 0)
        nu_c_dot = ca.vertcat(x[5] * ncv, -x[5] * ncu, 0)
        nu_r_dot = self.nu_dot_expr(nu, tau, delta, nu - nu_c, smooth=smooth)
        return ca.vertcat(eta_dot, nu_r_dot + nu_c_dot)

    # ------------------------------------------------------------------ integrators
    def rk4_step(self, dt: float, n_sub: int = 1) -> ca.Function:
        """Fixed-step RK4 over one period ``dt`` with ``n_sub`` sub-steps, inputs held.

        Returns a Function ``(x, tau, delta, v_c) -> x_next`` (``p`` last for a symbolic model).
        """
        return _rk4(self, float(check_range("VesselModel.rk4_step", "dt", dt, low=0.0, low_open=True)),
                    check_int("VesselModel.rk4_step", "n_sub", n_sub, low=1))

    def rk4_expr(self, x, tau, h: float, *, n_sub: int = 1, delta=None, v_c=None,
                 smooth: float = 0.0):
        """Symbolic RK4 over a period ``h`` with ``n_sub`` sub-steps (for OCPs and plants).

        Works on SX and MX; tau, delta and v_c are held over the period. ``smooth`` > 0
        smooths the damping's |.| (:meth:`D_expr`; for optimisers, never the plant).
        """
        hs = h / n_sub
        for _ in range(n_sub):
            k1 = self.f_expr(x, tau, delta, v_c, smooth=smooth)
            k2 = self.f_expr(x + hs / 2 * k1, tau, delta, v_c, smooth=smooth)
            k3 = self.f_expr(x + hs / 2 * k2, tau, delta, v_c, smooth=smooth)
            k4 = self.f_expr(x + hs * k3, tau, delta, v_c, smooth=smooth)
            x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x


def _rk4(model: VesselModel, dt: float, n_sub: int) -> ca.Function:
    S = ca.MX if isinstance(model.p, ca.MX) else ca.SX
    x = S.sym("x", 6)
    tau = S.sym("tau", 3)
    delta = S.sym("delta", 3)
    v_c = S.sym("v_c", 2)
    return ca.Function(
        "rk4", [x, tau, delta, v_c, *model.param_inputs],
        [model.rk4_expr(x, tau, dt, n_sub=n_sub, delta=delta, v_c=v_c)],
        ["x", "tau", "delta", "v_c", *model.param_input_names], ["x_next"],
    )


def _plant_step_expr(model: VesselModel, x, tau, w, dt: float, n_sub: int):
    """One base period of the plant (RK4, ``n_sub`` sub-steps) under the exogenous input w."""
    c, s = ca.cos(x[2]), ca.sin(x[2])
    delta = w[0:3] + ca.vertcat(c * w[3] + s * w[4], -s * w[3] + c * w[4], w[5])
    # The NED force is rotated at the start of the period: its heading changes by < 1e-2 rad
    # within a base period, well below the disturbance model's own accuracy.
    return model.rk4_expr(x, tau, dt, n_sub=n_sub, delta=delta, v_c=w[6:8])


@lru_cache(maxsize=64)
def plant_step_function(params: VesselParams, dt: float, n_sub: int, n_hold: int) -> ca.Function:
    """The simulator's plant: ``n_hold`` base periods of RK4 with tau held (zero-order hold).

    Returns a Function ``(x0[6], tau[3], W[8 x n_hold]) -> X[6 x n_hold]``, X[:, k] the state
    after base step k. Column k of W is the exogenous input of base step k (see :data:`W_SIZE`):
    body-frame force, NED-frame force (rotated into the body frame at the current heading) and
    NED current. Cached per (params, dt, n_sub, n_hold), so each worker builds it once.
    """
    model = VesselModel(params)
    x = ca.SX.sym("x", 6)
    tau = ca.SX.sym("tau", 3)
    w = ca.SX.sym("w", W_SIZE)
    x_next = _plant_step_expr(model, x, tau, w, dt, n_sub)
    one = ca.Function("plant_step", [x, tau, w], [x_next], ["x", "tau", "w"], ["x_next"])
    acc = one.mapaccum("plant_hold", n_hold, [0], [0])
    X0 = ca.SX.sym("x0", 6)
    W = ca.SX.sym("W", W_SIZE, n_hold)
    return ca.Function(
        "plant", [X0, tau, W], [acc(X0, ca.repmat(tau, 1, n_hold), W)], ["x0", "tau", "W"], ["X"]
    ).expand()


#: Size of :func:`plant_coefficients`: the damping derivatives, M and M^-1 (row-major).
N_PLANT_COEFFICIENTS = len(DAMPING_FIELDS) + 18


def plant_coefficients(params: VesselParams) -> np.ndarray:
    """The numbers the numeric plant of ``params`` folds into its graph, as one vector.

    ``[DAMPING_FIELDS..., M (9, row-major), M^-1 (9, row-major)]``, M and M^-1 computed as
    :class:`VesselModel` computes them (M^-1 by LAPACK), so that
    :func:`parametric_plant_step` evaluated at them repeats :func:`plant_step_function`'s
    operations on the same values.
    """
    M = params.mass_matrix()
    return np.concatenate([[float(getattr(params, n)) for n in DAMPING_FIELDS], M.ravel(),
                           np.linalg.inv(M).ravel()])


class _CoefficientModel(VesselModel):
    """VesselModel's expressions on coefficient symbols that stand for the numeric model's
    folded numbers (no Functions built: the parametric plant uses the expressions only)."""

    def __init__(self, damping: dict, M, Minv):  # noqa: D107 - private
        self._c = _Coefficients(damping)
        self._M = M
        self.Minv_mat = Minv


@lru_cache(maxsize=16)
def parametric_plant_step(dt: float, n_sub: int, zeros: tuple[bool, ...]) -> ca.Function:
    """One base period of the plant with its coefficients an input (the closed-loop rollout's).

    Returns an SX Function ``(x[6], tau[3], w[8], c[N_PLANT_COEFFICIENTS]) -> x_next`` that,
    evaluated at ``c = plant_coefficients(params)``, gives ``plant_step_function(params, dt,
    n_sub, 1)``'s state bit for bit: the same expressions, with the coefficients read from c
    instead of folded in, and the zeros of c (``zeros``, e.g. M's structural zeros) kept as
    constants, so that the graph drops the same terms as the numeric model's.
    """
    if len(zeros) != N_PLANT_COEFFICIENTS:
        raise ValueError(f"parametric_plant_step: zeros must have {N_PLANT_COEFFICIENTS} "
                         f"entries; got {len(zeros)}")
    c = ca.SX.sym("c", N_PLANT_COEFFICIENTS)
    entry = [0.0 if z else c[i] for i, z in enumerate(zeros)]
    nd = len(DAMPING_FIELDS)
    damping = dict(zip(DAMPING_FIELDS, entry[:nd]))
    mats = []
    for k in (nd, nd + 9):
        m = ca.SX.zeros(3, 3)  # dense, zeros as constants: as ca.DM of the numeric matrix
        for i in range(3):
            for j in range(3):
                if not zeros[k + 3 * i + j]:
                    m[i, j] = entry[k + 3 * i + j]
        mats.append(m)
    model = _CoefficientModel(damping, *mats)
    x = ca.SX.sym("x", 6)
    tau = ca.SX.sym("tau", 3)
    w = ca.SX.sym("w", W_SIZE)
    x_next = _plant_step_expr(model, x, tau, w, float(dt), int(n_sub))
    return ca.Function("plant_step_c", [x, tau, w, c], [x_next], ["x", "tau", "w", "c"],
                       ["x_next"])
