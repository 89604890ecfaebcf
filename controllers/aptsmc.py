"""Adaptive predefined-time sliding-mode control, APTSMC (article Section 3.1; DESIGN.md sec. 4).

Elementwise on the three error channels [x, y, psi]:

    s       = x2 + zeta(x1)
    zeta(x) = pi / (2 k1 T1 sqrt(a1 b1)) (2^(k1/2) a1 F(x) + 2^(-k1/2) b1 |x|^(1+k1) sgn x
                                          + 2 sqrt(a1 b1) x)
    F(x)    = |x|^(1-k1) sgn x              for |x| > sigma
            = r1 x + r2 x^2 sgn x           for |x| <= sigma,
              r1 = (1 + k1) sigma^-k1, r2 = -k1 sigma^(-1-k1)   (F, F' continuous at sigma)
    xi(s)   = pi / (2 k2 T2 sqrt(a2 b2)) (2^(k2/2) a2 |s|^(1-k2) sgn s + 2^(-k2/2) b2 |s|^(1+k2) sgn s
                                          + 2 sqrt(a2 b2) s)
    a       = -zeta_dot - xi(s) - K_hat sgn(s),    zeta_dot = (d zeta / d x1) x2 by CasADi AD
    K_hat_dot = b |s|
    tau     = C nu + D nu + M R^T (eta_d_ddot - R_dot nu + a)           (article eq. 17)

Theorem 1 of the article: without disturbance and saturation the error reaches the
sigma-neighbourhood within T1 + 2 T2 (see ``benchmarks/predefined_time.py`` for what we measure).

Choosing sigma with the period in mind
--------------------------------------
Inside |x| <= sigma zeta is linear with slope
``pi / (2 k1 T1 sqrt(a1 b1)) (2^(k1/2) a1 r1 + 2 sqrt(a1 b1))``, r1 = (1 + k1) sigma^-k1: about
95 1/s at the nominal gains and sigma = 1e-3, 180 1/s at 1e-4, 350 1/s at 1e-5
(:func:`inner_slope`). The sliding motion x1_dot = -zeta(x1), sampled at h, is an
explicit-Euler-like recursion that oscillates once slope * h > 2; the whole sampled loop
(surface and reaching law together) rings earlier: at h = 0.01 s it settles cleanly for
sigma >= 1e-3 (slope * h <= 0.95), rings for seconds at 1e-4 (1.8) and no longer stays inside
sigma below about 3e-5 (``results/predefined_time/``, sigma sweep). So sigma has a lower limit set
by the period, not by the theory ("arbitrarily small"). As the slope scales with 1 / T1, the
tuning box is [1e-2, 0.1]: slope * h <= 1.06 down to T1 = 0.5 s (the upper end is the scenarios'
0.1 m settling band), and the default is the tuning run's choice (:data:`TUNED`). The same
sampling limit bounds T1 and T2 from below: at h = 0.01 s, T1 = T2 = 0.3 s no longer settles.

Sensor noise
------------
Whatever sigma, zeta's slope near 0 is at least pi / (k1 T1) ~ 10.5 1/s (its linear term alone)
(about 20-30 1/s in practice) at the nominal T1 = 1 s, and it multiplies the position noise into
s; xi then multiplies s by another ~10 1/s plus the |s|^(1-k2) term of infinite slope at 0. With
1 cm position noise (``sports-boundary-v1``) the commanded force is tens of newtons of noise, far
beyond CyberShip II's 2 N: the command saturates on almost every step. This is a property of
the article's gains on this vessel, not of the implementation; ``results/tuning/`` quantifies it.

References
----------
Xie, Liu & Li, Drones 2026, 10(6):441, eq. (8)-(17) and Theorem 1. Sanchez-Torres et al. 2018
(predefined-time stability); Jimenez-Rodriguez et al. 2020 (Lyapunov criteria).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from usvopt._validation import check_range

from .smc import SMCController, SMCOptions, load_tuned, sig, switch

__all__ = ["APTSMC", "APTSMCParams", "zeta_expr", "xi_expr", "inner_slope", "TUNED"]


#: Gains chosen by the committed tuning run (``controllers/data/aptsmc.json``, written by
#: ``python -m benchmarks.tune``; its config is in ``results/tuning/``).
TUNED = load_tuned("aptsmc")


def zeta_expr(x, *, T1: float, k1: float, a1: float, b1: float, sigma: float):
    """Predefined-time sliding function zeta(x), elementwise (article eq. 9-10).

    The outer branch is evaluated on max(|x|, sigma) so that neither it nor its AD derivative
    is ever infinite (the inner branch is selected where they would be).
    """
    c = math.pi / (2.0 * k1 * T1 * math.sqrt(a1 * b1))
    ax = ca.fabs(x)
    r1 = (1.0 + k1) * sigma ** (-k1)
    r2 = -k1 * sigma ** (-1.0 - k1)
    outer = ca.fmax(ax, sigma) ** (1.0 - k1) * ca.sign(x)
    inner = r1 * x + r2 * x**2 * ca.sign(x)
    F = ca.if_else(ax > sigma, outer, inner)
    return c * (2.0 ** (k1 / 2) * a1 * F + 2.0 ** (-k1 / 2) * b1 * sig(x, 1.0 + k1)
                + 2.0 * math.sqrt(a1 * b1) * x)


def xi_expr(s, *, T2: float, k2: float, a2: float, b2: float):
    """Predefined-time reaching term xi(s), elementwise (article eq. 16)."""
    c = math.pi / (2.0 * k2 * T2 * math.sqrt(a2 * b2))
    return c * (2.0 ** (k2 / 2) * a2 * sig(s, 1.0 - k2) + 2.0 ** (-k2 / 2) * b2 * sig(s, 1.0 + k2)
                + 2.0 * math.sqrt(a2 * b2) * s)


def inner_slope(*, T1: float = 1.0, k1: float = 0.3, a1: float = 2.0, b1: float = 1.0,
                sigma: float) -> float:
    """Slope of zeta inside |x| <= sigma at x = 0 [1/s]; keep slope * period below 2."""
    c = math.pi / (2.0 * k1 * T1 * math.sqrt(a1 * b1))
    return c * (2.0 ** (k1 / 2) * a1 * (1.0 + k1) * sigma ** (-k1) + 2.0 * math.sqrt(a1 * b1))


@dataclass(frozen=True, kw_only=True)
class APTSMCParams(SMCOptions):
    """APTSMC parameters (article eq. 9-17); the shared options are in :class:`SMCOptions`.

    Defaults: the article's nominal T1 = T2 = 1, k1 = k2 = 0.3, a1 = a2 = 2, b1 = b2 = 1; the
    quantities it leaves open (b, sigma, the boundary layer phi) from the tuning run
    (:data:`TUNED`).

    Attributes
    ----------
    T1 : float
        Sliding-phase predefined-time constant [s].
    T2 : float
        Reaching-phase predefined-time constant [s].
    k1, k2 : float
        Exponents kappa_1, kappa_2 in (0, 1) [-].
    a1, a2, b1, b2 : float
        alpha_1, alpha_2, beta_1, beta_2 > 0 [-].
    b : float
        Adaptation gain of K_hat_dot = b |s| [1/s] (b0, the nominal of the Table 4 sweep).
    sigma : float
        Switching radius of F(x1) [m, m, rad] (the sigma-neighbourhood of Theorem 1).
    K0 : float
        Initial K_hat [m/s^2, rad/s^2].
    """

    T1: float = 1.0
    T2: float = 1.0
    k1: float = 0.3
    k2: float = 0.3
    a1: float = 2.0
    a2: float = 2.0
    b1: float = 1.0
    b2: float = 1.0
    b: float = TUNED.get("b", 0.1)
    sigma: float = TUNED.get("sigma", 0.02)
    K0: float = 0.0
    phi: float = TUNED.get("phi", 0.05)

    def __post_init__(self):
        super().__post_init__()
        for name in ("T1", "T2", "a1", "a2", "b1", "b2", "sigma"):
            check_range(self, name, low=0.0, low_open=True)
        for name in ("k1", "k2"):
            check_range(self, name, low=0.0, high=1.0, low_open=True, high_open=True)
        check_range(self, "b", low=0.0)
        check_range(self, "K0", low=0.0)


class APTSMC(SMCController):
    """Adaptive predefined-time SMC (the article's proposed tracking controller).

    Telemetry: ``s_x, s_y, s_psi`` (sliding variable), ``K_x, K_y, K_psi`` (K_hat used this
    step), ``saturated`` (1 if this command exceeds the plant's limits).
    """

    Params = APTSMCParams
    name = "aptsmc"

    def _law(self, x1, x2, K):
        p = self.params
        zeta = zeta_expr(x1, T1=p.T1, k1=p.k1, a1=p.a1, b1=p.b1, sigma=p.sigma)
        # zeta is elementwise, so its Jacobian is diagonal: one forward sweep gives zeta' x2.
        zeta_dot = ca.jtimes(zeta, x1, x2)
        s = x2 + zeta
        xi = xi_expr(s, T2=p.T2, k2=p.k2, a2=p.a2, b2=p.b2)
        a = -zeta_dot - xi - K * switch(s, p.boundary, p.phi)
        return a, s

    def _adapt_gain(self) -> float:
        return self.params.b

    def _K_init(self) -> float:
        return self.params.K0
