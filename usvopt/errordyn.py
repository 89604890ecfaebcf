"""Tracking-error dynamics of the vessel (usvopt/README.md §2; article eq. 5-7).

With e = eta - eta_d (heading component wrapped to (-pi, pi]), x1 = e and x2 = e_dot:

    x1_dot = x2
    x2_dot = f_e + G_e(psi) tau + d(t)
    f_e    = R_dot(psi) nu - R(psi) M^-1 (C(nu) nu + D(nu) nu) - eta_d_ddot,  R_dot = r R S
    G_e    = R(psi) M^-1

and a virtual acceleration a is realised by

    tau = G_e^-1 (a - f_e) = C(nu) nu + D(nu) nu + M R^T (eta_d_ddot - R_dot nu + a).

Every Function here takes ``(x, eta_d, eta_d_dot, eta_d_ddot)`` (and ``a`` for the map), with
x = [x, y, psi, u, v, r] the (measured) state.
"""

from __future__ import annotations

import casadi as ca

from .angles import wrap
from .model import VesselModel

__all__ = ["ErrorDynamics", "S_MATRIX"]

#: Skew matrix with R_dot = r R(psi) S (Fossen eq. 2.55 for 3 DOF).
S_MATRIX = ca.DM([[0, -1, 0], [1, 0, 0], [0, 0, 0]])


class ErrorDynamics:
    """Symbolic error dynamics over a :class:`~usvopt.model.VesselModel`, built once.

    Attributes
    ----------
    x, eta_d, eta_d_dot, eta_d_ddot, a : casadi.SX
        The symbols the expressions are built from.
    x1, x2, f_e, G_e, tau_of_a : casadi.SX
        Expressions: error, error rate, drift, input matrix, force realising ``a``.
    errors : Function ``(x, eta_d, eta_d_dot, eta_d_ddot) -> (x1, x2)``
    fe : Function ``(x, eta_d, eta_d_dot, eta_d_ddot) -> f_e``
    Ge : Function ``(x, eta_d, eta_d_dot, eta_d_ddot) -> G_e``
    tau_from_accel : Function ``(x, eta_d, eta_d_dot, eta_d_ddot, a) -> tau``
    """

    IN_NAMES = ["x", "eta_d", "eta_d_dot", "eta_d_ddot"]

    def __init__(self, model: VesselModel):
        self.model = model
        # A named-parameter model (usvopt.model, symbolic="SX"/"MX") adds its p as a last input.
        S = ca.MX if isinstance(model.p, ca.MX) else ca.SX
        self.x = S.sym("x", 6)
        self.eta_d = S.sym("eta_d", 3)
        self.eta_d_dot = S.sym("eta_d_dot", 3)
        self.eta_d_ddot = S.sym("eta_d_ddot", 3)
        self.a = S.sym("a", 3)
        self.x1, self.x2 = self.error_exprs(self.x, self.eta_d, self.eta_d_dot)
        self.f_e = self.fe_expr(self.x, self.eta_d_ddot)
        self.G_e = self.Ge_expr(self.x)
        self.tau_of_a = self.tau_expr(self.x, self.eta_d_ddot, self.a)

        ins = [self.x, self.eta_d, self.eta_d_dot, self.eta_d_ddot, *model.param_inputs]
        names = self.IN_NAMES + list(model.param_input_names)
        self.errors = ca.Function("errors", ins, [self.x1, self.x2], names, ["x1", "x2"])
        self.fe = ca.Function("f_e", ins, [self.f_e], names, ["f_e"])
        self.Ge = ca.Function("G_e", ins, [self.G_e], names, ["G_e"])
        self.tau_from_accel = ca.Function(
            "tau_from_accel", ins + [self.a], [self.tau_of_a], names + ["a"], ["tau"]
        )

    @property
    def inputs(self) -> list[ca.SX]:
        """The four input symbols, in Function order."""
        return [self.x, self.eta_d, self.eta_d_dot, self.eta_d_ddot]

    # Expression builders: usable on any symbols (SX or MX), so controllers compose them.
    def error_exprs(self, x, eta_d, eta_d_dot):
        """x1 = eta - eta_d (heading wrapped), x2 = R(psi) nu - eta_d_dot."""
        e = x[0:3] - eta_d
        x1 = ca.vertcat(e[0], e[1], wrap(e[2]))
        x2 = ca.mtimes(self.model.R_expr(x[2]), x[3:6]) - eta_d_dot
        return x1, x2

    def fe_expr(self, x, eta_d_ddot):
        """f_e = R_dot nu - R M^-1 (C nu + D nu) - eta_d_ddot (usvopt/README.md §2)."""
        m = self.model
        psi, nu = x[2], x[3:6]
        R = m.R_expr(psi)
        R_dot = x[5] * ca.mtimes(R, S_MATRIX)
        drag = ca.mtimes(m.C_expr(nu), nu) + ca.mtimes(m.D_expr(nu), nu)
        return ca.mtimes(R_dot, nu) - ca.mtimes(R, ca.mtimes(m.Minv_mat, drag)) - eta_d_ddot

    def Ge_expr(self, x):
        """G_e = R(psi) M^-1."""
        return ca.mtimes(self.model.R_expr(x[2]), self.model.Minv_mat)

    def tau_expr(self, x, eta_d_ddot, a):
        """tau = C nu + D nu + M R^T (eta_d_ddot - R_dot nu + a), so that x2_dot = a + d."""
        m = self.model
        psi, nu = x[2], x[3:6]
        R = m.R_expr(psi)
        R_dot = x[5] * ca.mtimes(R, S_MATRIX)
        drag = ca.mtimes(m.C_expr(nu), nu) + ca.mtimes(m.D_expr(nu), nu)
        return drag + ca.mtimes(m.M_mat, ca.mtimes(R.T, eta_d_ddot - ca.mtimes(R_dot, nu) + a))
