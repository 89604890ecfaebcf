"""Nonsingular fast terminal sliding-mode control, NFTSMC (Yang & Yang 2011; usvopt/README.md §4).

The article names NFTSMC as a baseline without equations; this is Yang & Yang's nonsingular
fast terminal surface with a fast reaching law, in the shared error coordinates, elementwise,
with sig^p(x) = |x|^p sgn(x):

    s = x1 + alpha sig^g1(x1) + beta sig^g2(x2),          1 < g2 < 2,  g1 > g2
    a = -(1 / (beta g2)) sig^(2-g2)(x2) (1 + alpha g1 |x1|^(g1-1))
        - k1 s - k2 sig^rho(s) - K_hat sgn(s),           0 < rho < 1
    tau = G_e^-1 (a - f_e)

The first term of a cancels x1_dot (1 + alpha g1 |x1|^(g1-1)) in s_dot, so that
s_dot = beta g2 |x2|^(g2-1) (-k1 s - k2 sig^rho(s) - K_hat sgn(s) + d); the exponent 2 - g2 > 0
keeps the law nonsingular at x2 = 0. K_hat starts at K; with gamma = 0 (the default, the
standard fixed-gain form) it stays there, with gamma > 0 it adapts as K_hat_dot = gamma |s|
under the shared options.

References
----------
Yang & Yang, "Nonsingular fast terminal sliding-mode control for nonlinear dynamical systems",
Int. J. Robust Nonlinear Control 21(16), 2011, eq. (11), (21); Feng, Yu & Man 2002 (the
article's ref. [27]).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from usvopt.validation import check_range

from .smc import SMCController, SMCOptions, load_tuned, sig, sig_c1, switch

__all__ = ["NFTSMC", "NFTSMCParams", "TUNED"]

#: Gains chosen by the committed tuning run (``controllers/data/nftsmc.json``).
TUNED = load_tuned("nftsmc")


@dataclass(frozen=True, kw_only=True)
class NFTSMCParams(SMCOptions):
    """NFTSMC gains (defaults from the tuning run, :data:`TUNED`); options in :class:`SMCOptions`.

    Attributes
    ----------
    alpha, beta : float
        Surface gains > 0 [-, s^g2 / m^(g2-1)].
    g1, g2 : float
        Surface exponents, 1 < g2 < 2 and g1 > g2 [-].
    k1 : float
        Linear reaching gain [1/s].
    k2 : float
        Power reaching gain [units of s^(1-rho) / s].
    rho : float
        Power reaching exponent in (0, 1) [-].
    K : float
        Switching gain (initial K_hat) [m/s^2, rad/s^2].
    gamma : float
        Adaptation gain (0: fixed K, the standard form) [1/s].
    """

    alpha: float = TUNED.get("alpha", 1.0)
    beta: float = TUNED.get("beta", 1.0)
    g1: float = TUNED.get("g1", 2.0)
    g2: float = TUNED.get("g2", 1.5)
    k1: float = TUNED.get("k1", 0.5)
    k2: float = TUNED.get("k2", 0.1)
    rho: float = TUNED.get("rho", 0.5)
    K: float = TUNED.get("K", 0.01)
    gamma: float = TUNED.get("gamma", 0.0)
    phi: float = TUNED.get("phi", 0.05)
    delta: float = TUNED.get("delta", 0.05)

    def __post_init__(self):
        super().__post_init__()
        check_range(self, "alpha", low=0.0, low_open=True)
        check_range(self, "beta", low=0.0, low_open=True)
        check_range(self, "g2", low=1.0, high=2.0, low_open=True, high_open=True)
        check_range(self, "g1", low=self.g2, low_open=True)
        check_range(self, "k1", low=0.0)
        check_range(self, "k2", low=0.0)
        check_range(self, "rho", low=0.0, high=1.0, low_open=True, high_open=True)
        check_range(self, "K", low=0.0)
        check_range(self, "gamma", low=0.0)


class NFTSMC(SMCController):
    """Nonsingular fast terminal SMC (telemetry as :class:`~controllers.aptsmc.APTSMC`)."""

    Params = NFTSMCParams
    name = "nftsmc"

    def _terms(self, x1, x2, K):
        p = self.params
        s = x1 + p.alpha * sig(x1, p.g1) + p.beta * sig(x2, p.g2)
        eq = -(1.0 / (p.beta * p.g2)) * sig(x2, 2.0 - p.g2) * (1.0 + p.alpha * p.g1 * ca.fabs(x1) ** (p.g1 - 1.0))
        return {"equivalent": eq, "reach_lin": -p.k1 * s,
                "reach_pow": -p.k2 * sig_c1(s, p.rho, p.delta),
                "switch": -K * switch(s, p.boundary, p.phi)}, s

    def _adapt_gain(self) -> float:
        return self.params.gamma

    def _K_init(self) -> float:
        return self.params.K
