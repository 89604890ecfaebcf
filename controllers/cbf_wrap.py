"""The CBF safety filter in front of any tracking controller (beyond the article).

The registered ``<tracker>-cbf`` rows put the filter in front of the APF rows
(``<tracker>-apf``: the article's layer corrects the reference, the tracker follows it, the
filter guards the force), so that they compare with those rows: the reference correction
avoids the deadlocks a filter alone has when the reference runs through an obstacle, and the
filter keeps the clearance the layer alone does not guarantee.

:class:`CBFWrapper` builds the inner tracker from the registry by name, lets it compute its
force on the unchanged :class:`~usvopt.interface.Observation`, and passes that force through
:class:`usvopt.cbf.CBFFilter`, which returns it unchanged when it is safe and otherwise the
closest safe force within the actuator box. Telemetry: the tracker's keys plus the filter's
``cbf_*`` keys. One generic class; each registered ``<tracker>-cbf`` is a two-line subclass
naming its tracker, resolved lazily at construction (as :mod:`controllers.apf_wrap`).

    ctrl = controllers.make("aptsmc-cbf", model, dt, tracker={"T1": 0.8}, cbf={"margin": 0.7})
    ctrl.get_params()  # {"tracker": {...inner parameters...}, "cbf": {...CBFParams...}}

The filter runs at the tracker's period. The filter does not set ``apf_active``: it does not
change the reference, so the settling time is measured on the whole run.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

from usvopt.cbf import CBFFilter, CBFParams
from usvopt.interface import Command, Observation, as_command
from usvopt.model import VesselModel

from .apf_wrap import look_ahead_times, path_predictor
from .base import build_params, build_wrapped_tracker

__all__ = ["CBFWrapper", "APTSMCCBF", "ASMCCBF", "NFTSMCCBF", "FSMCCBF", "RLCBF", "APTSMCTunedCBF",
           "CTPDCBF"]

class CBFWrapper:
    """A tracking controller behind the CBF safety filter.

    Parameters
    ----------
    model : VesselModel
        Nominal model (handed to the tracker and to the filter).
    dt : float
        Scenario base period [s].
    tracker : dict, optional
        The tracker's parameters (as its own constructor takes them).
    cbf : dict, optional
        :class:`usvopt.cbf.CBFParams` fields.

    Attributes
    ----------
    inner : Controller
    filter : CBFFilter
    period_steps : int
        The tracker's.
    """

    #: Registry name or ``"module:Class"`` of the tracker; set by each subclass.
    tracker_name: ClassVar[str | None] = None

    def __init__(self, model: VesselModel, dt: float, *, tracker: dict | None = None,
                 cbf: dict | None = None):
        owner = type(self).__name__
        self.inner = build_wrapped_tracker(self, model, dt, tracker, cbf=cbf)
        self.period_steps = int(self.inner.period_steps)
        self.cbf_params = build_params(CBFParams, f"{owner} (cbf)", dict(cbf or {}))
        self.filter = CBFFilter(self.cbf_params, model)
        self.dt = dt
        # Look-ahead times of the side decisions along the reference path [s].
        self._look = look_ahead_times()

    @property
    def name(self) -> str:
        """``<tracker>-cbf`` (the registry name of the subclasses)."""
        return f"{self.tracker_name}-cbf"

    def reset(self, *, seed: int | None = None) -> None:
        """Reset the tracker and the filter (every encounter forgotten)."""
        self.inner.reset(seed=seed)
        self.filter.reset()

    def step(self, obs: Observation) -> Command:
        """Let the tracker compute its force, then filter it."""
        cmd = as_command(self.inner.step(obs))
        tau, finfo = self.filter.filter(cmd.tau, obs.x, obs.eta_d_dot[:2], obs.obstacles,
                                        obs.tau_max, path_predictor(obs, self._look))
        info = dict(cmd.info)
        info.update(finfo)
        return Command(tau, info)

    def get_params(self) -> dict[str, Any]:
        """``{"tracker": <the tracker's get_params()>, "cbf": <CBFParams as a dict>}``."""
        inner = self.inner.get_params() if callable(getattr(self.inner, "get_params", None)) else {}
        return {"tracker": inner, "cbf": dataclasses.asdict(self.cbf_params)}


class CTPDCBF(CBFWrapper):
    """Computed-torque PD behind the CBF filter (``ctpd-cbf``)."""

    tracker_name = "ctpd-apf"


class APTSMCCBF(CBFWrapper):
    """APTSMC behind the CBF filter (``aptsmc-cbf``)."""

    tracker_name = "aptsmc-apf"


class APTSMCTunedCBF(CBFWrapper):
    """APTSMC with all its design parameters tuned behind the CBF filter (``aptsmc-tuned-cbf``,
    on the ``aptsmc-tuned-apf`` row)."""

    tracker_name = "aptsmc-tuned-apf"


class ASMCCBF(CBFWrapper):
    """ASMC behind the CBF filter (``asmc-cbf``)."""

    tracker_name = "asmc-apf"


class NFTSMCCBF(CBFWrapper):
    """NFTSMC behind the CBF filter (``nftsmc-cbf``)."""

    tracker_name = "nftsmc-apf"


class FSMCCBF(CBFWrapper):
    """FSMC behind the CBF filter (``fsmc-cbf``)."""

    tracker_name = "fsmc-apf"


class RLCBF(CBFWrapper):
    """The RL policy behind the CBF filter (``rl-cbf``; the filter runs at the policy's
    period, 50 ms, five times the sliding-mode rows')."""

    tracker_name = "rl-apf"
