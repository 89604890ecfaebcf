"""Adaptive predefined-time sliding-mode control, APTSMC (article Sec. 3.1; usvopt/README.md §4).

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
Whatever sigma, zeta's slope near 0 is at least lambda = pi / (k1 T1) (its linear term alone;
32-53 1/s with the F term, sigma = 0.1 to 0.01, :func:`inner_slope`), and it multiplies the
position noise into s;
xi's linear term multiplies s by at least mu = pi / (k2 T2). To first order near the surface
the law is a PD feedback with position gain >= lambda mu = pi^2 / (k1 k2 T1 T2) and velocity
gain >= lambda + mu: at the nominal T1 = T2 = 1, k = 0.3, 110 1/s^2 and 21 1/s, i.e. on
CyberShip II's 25.8 kg (surge) at least 2.8 N per mm of position noise and 0.5 N per mm/s of
velocity noise. With 1 cm position noise (``sports-boundary-v1``) that is tens of newtons
against 2 N actuators: the command saturates on almost every step, and no option the article
leaves open (b, sigma, phi, the dead-zone, the regularisation ``delta`` of xi's |s|^(1-k2)
term) changes lambda mu. The gain falls as 1 / (T1 T2), so it is T that decides; the switching
term K_hat sat(s / phi) (K_hat driven up to K_max by the noise in s) and the fractional term
then take over as the main sources at large T. ``results/smc_noise/`` measures each term's share
(``python -m benchmarks.studies.smc_noise``), ``results/tuning/`` what T it takes.

References
----------
Xie, Liu & Li, Drones 2026, 10(6):441, eq. (8)-(17) and Theorem 1. Sanchez-Torres et al. 2018
(predefined-time stability); Jimenez-Rodriguez et al. 2020 (Lyapunov criteria).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from usvopt.validation import check_range

from .smc import SMCController, SMCOptions, load_tuned, sig, sig_c1, switch

__all__ = ["APTSMC", "APTSMCParams", "zeta_expr", "xi_expr", "inner_slope", "TUNED"]


#: Gains chosen by the committed tuning run (``controllers/data/aptsmc.json``, written by
#: ``python -m benchmarks.training.tune``; its config is in ``results/tuning/``).
TUNED = load_tuned("aptsmc")


def zeta_expr(x, *, T1: float, k1: float, a1: float, b1: float, sigma: float):
    """Predefined-time sliding function zeta(x), elementwise (article eq. 9-10).

    F(x) is :func:`~controllers.smc.sig_c1` with p = 1 - k1 and radius sigma (the outer branch
    is evaluated on max(|x|, sigma), so neither it nor its AD derivative is ever infinite).
    """
    c = math.pi / (2.0 * k1 * T1 * math.sqrt(a1 * b1))
    F = sig_c1(x, 1.0 - k1, sigma)
    return c * (2.0 ** (k1 / 2) * a1 * F + 2.0 ** (-k1 / 2) * b1 * sig(x, 1.0 + k1)
                + 2.0 * math.sqrt(a1 * b1) * x)


def xi_expr(s, *, T2: float, k2: float, a2: float, b2: float, delta: float = 0.0):
    """Predefined-time reaching term xi(s), elementwise (article eq. 16).

    ``delta > 0`` replaces |s|^(1-k2) sgn s by its C1 regularisation inside |s| <= delta
    (:func:`~controllers.smc.sig_c1`, option ``delta`` of :class:`~controllers.smc.SMCOptions`);
    0 is the article's law.
    """
    c = math.pi / (2.0 * k2 * T2 * math.sqrt(a2 * b2))
    return c * (2.0 ** (k2 / 2) * a2 * sig_c1(s, 1.0 - k2, delta)
                + 2.0 ** (-k2 / 2) * b2 * sig(s, 1.0 + k2) + 2.0 * math.sqrt(a2 * b2) * s)


def inner_slope(*, T1: float = 1.0, k1: float = 0.3, a1: float = 2.0, b1: float = 1.0,
                sigma: float) -> float:
    """Slope of zeta inside |x| <= sigma at x = 0 [1/s]; keep slope * period below 2."""
    c = math.pi / (2.0 * k1 * T1 * math.sqrt(a1 * b1))
    return c * (2.0 ** (k1 / 2) * a1 * (1.0 + k1) * sigma ** (-k1) + 2.0 * math.sqrt(a1 * b1))


@dataclass(frozen=True, kw_only=True)
class APTSMCParams(SMCOptions):
    """APTSMC parameters (article eq. 9-17); the shared options are in :class:`SMCOptions`.

    Defaults: the article's nominal T1 = T2 = 1, k1 = k2 = 0.3, a1 = a2 = 2, b1 = b2 = 1; the
    quantities it leaves open (b, sigma, the boundary layer phi, the regularisation radius delta
    of xi's fractional power, the adaptation dead-zone) from the tuning run (:data:`TUNED`).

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
    delta: float = TUNED.get("delta", 0.05)
    adapt_deadzone: float = TUNED.get("adapt_deadzone", 0.0)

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

    def _terms(self, x1, x2, K):
        p = self.params
        zeta = zeta_expr(x1, T1=p.T1, k1=p.k1, a1=p.a1, b1=p.b1, sigma=p.sigma)
        # zeta is elementwise, so its Jacobian is diagonal: one forward sweep gives zeta' x2.
        zeta_dot = ca.jtimes(zeta, x1, x2)
        s = x2 + zeta
        c2 = math.pi / (2.0 * p.k2 * p.T2 * math.sqrt(p.a2 * p.b2))
        # xi of eq. (16) term by term (xi_expr is their sum), so analyses can tell them apart.
        terms = {
            "zeta_dot": -zeta_dot,
            "xi_frac": -c2 * 2.0 ** (p.k2 / 2) * p.a2 * sig_c1(s, 1.0 - p.k2, p.delta),
            "xi_sup": -c2 * 2.0 ** (-p.k2 / 2) * p.b2 * sig(s, 1.0 + p.k2),
            "xi_lin": -c2 * 2.0 * math.sqrt(p.a2 * p.b2) * s,
            "switch": -K * switch(s, p.boundary, p.phi),
        }
        return terms, s

    def _adapt_gain(self) -> float:
        return self.params.b

    def _K_init(self) -> float:
        return self.params.K0
