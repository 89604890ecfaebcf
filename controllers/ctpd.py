"""Computed-torque PD on the error dynamics: the first registered controller.

a = -K_p x1 - K_d x2 with K_p = diag(omega_n^2), K_d = diag(2 zeta omega_n), realised by the
shared map tau = G_e^-1 (a - f_e) (usvopt/README.md §2). With a perfect model and no
disturbance each error channel obeys e_ddot + 2 zeta omega_n e_dot + omega_n^2 e = 0.

References
----------
Fossen 2021, sec. 12.2 (feedback linearisation / computed torque for marine craft).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from usvopt.validation import check_int, check_vector
from usvopt.errordyn import ErrorDynamics
from usvopt.fastcall import FastFunction
from usvopt.interface import Command, Observation

from .base import BaseController

__all__ = ["CTPD", "CTPDParams"]


@dataclass(frozen=True, kw_only=True)
class CTPDParams:
    """Computed-torque PD gains.

    Attributes
    ----------
    omega_n : tuple of 3 float
        Natural frequency per channel [x, y, psi] [rad/s].
    zeta : tuple of 3 float
        Damping ratio per channel [-].
    period_steps : int
        Control period in scenario base steps.
    """

    omega_n: tuple[float, float, float] = (0.8, 0.8, 1.0)
    zeta: tuple[float, float, float] = (1.0, 1.0, 1.0)
    period_steps: int = 1

    def __post_init__(self):
        # Stored back as tuples of floats by check_vector.
        check_vector(self, "omega_n", size=3, low=0.0, low_open=True)
        check_vector(self, "zeta", size=3, low=0.0, low_open=True)
        check_int(self, "period_steps", low=1)


class CTPD(BaseController):
    """Computed-torque PD tracking controller (stateless)."""

    Params = CTPDParams
    name = "ctpd"

    def __init__(self, model, dt, **params):
        super().__init__(model, dt, **params)
        ed = ErrorDynamics(model)
        wn = np.asarray(self.params.omega_n)
        kp = ca.DM(wn**2)
        kd = ca.DM(2 * np.asarray(self.params.zeta) * wn)
        a = -kp * ed.x1 - kd * ed.x2
        tau = ca.substitute(ed.tau_of_a, ed.a, a)
        self._law = FastFunction(ca.Function("ctpd", ed.inputs, [tau]))

    def step(self, obs: Observation) -> Command:
        return Command(self._law(obs.x, obs.eta_d, obs.eta_d_dot, obs.eta_d_ddot).copy())
