"""Adaptive sliding-mode control, ASMC: the article's primary baseline (usvopt/README.md §4).

The article gives no equations for its ASMC; this is the standard linear-surface form with an
adaptive switching gain, in the same error coordinates as APTSMC, elementwise:

    s         = x2 + lam x1
    a         = -lam x2 - k s - K_hat sgn(s)
    K_hat_dot = gamma |s|
    tau       = G_e^-1 (a - f_e)  (the shared map of usvopt.errordyn)

so that, with a perfect model, s_dot = -k s - K_hat sgn(s) + d and on s = 0 each error decays
as exp(-lam t).

References
----------
Slotine & Li, *Applied Nonlinear Control*, 1991, sec. 7.2, 8.2; Fossen 2021, sec. 12.4
(sliding-mode control of marine craft); Xiao et al. 2017 (the article's ref. [30]).
"""

from __future__ import annotations

from dataclasses import dataclass

from usvopt.validation import check_range

from .smc import SMCController, SMCOptions, load_tuned, switch

__all__ = ["ASMC", "ASMCParams", "TUNED"]

#: Gains chosen by the committed tuning run (``controllers/data/asmc.json``).
TUNED = load_tuned("asmc")


@dataclass(frozen=True, kw_only=True)
class ASMCParams(SMCOptions):
    """ASMC gains (defaults from the tuning run, :data:`TUNED`); options in :class:`SMCOptions`.

    Attributes
    ----------
    lam : float
        Surface slope Lambda [1/s].
    k : float
        Linear reaching gain [1/s].
    gamma : float
        Adaptation gain of K_hat_dot = gamma |s| [1/s].
    K0 : float
        Initial K_hat [m/s^2, rad/s^2].
    """

    lam: float = TUNED.get("lam", 0.5)
    k: float = TUNED.get("k", 1.0)
    gamma: float = TUNED.get("gamma", 0.1)
    K0: float = 0.0
    phi: float = TUNED.get("phi", 0.05)
    adapt_deadzone: float = TUNED.get("adapt_deadzone", 0.0)

    def __post_init__(self):
        super().__post_init__()
        check_range(self, "lam", low=0.0, low_open=True)
        check_range(self, "k", low=0.0)
        check_range(self, "gamma", low=0.0)
        check_range(self, "K0", low=0.0)


class ASMC(SMCController):
    """Adaptive SMC with a linear surface (telemetry as :class:`~controllers.aptsmc.APTSMC`)."""

    Params = ASMCParams
    name = "asmc"

    def _terms(self, x1, x2, K):
        p = self.params
        s = x2 + p.lam * x1
        return {"surface": -p.lam * x2, "reach": -p.k * s,
                "switch": -K * switch(s, p.boundary, p.phi)}, s

    def _adapt_gain(self) -> float:
        return self.params.gamma

    def _K_init(self) -> float:
        return self.params.K0
