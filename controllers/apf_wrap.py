"""The APF avoidance layer in front of any tracking controller (article Section 3.2, Fig. 1).

:class:`APFWrapper` builds the inner tracker from the registry by name, lets the
:class:`usvopt.apf.APFLayer` correct the reference of every :class:`~usvopt.interface.Observation`
(eta_d, eta_d_dot, eta_d_ddot; the obstacles pass through), and merges the telemetry of both
(the inner controller's keys and the layer's ``apf_*`` keys; ``apf_active`` > 0 while the layer
corrects the reference, where :func:`usvopt.metrics.settling_time` stops). One generic class;
each registered ``<tracker>-apf`` is a two-line subclass naming its tracker, resolved lazily at
construction, so this module imports before the trackers' own modules exist.

    ctrl = controllers.make("aptsmc-apf", model, dt, tracker={"T1": 0.8}, apf={"gamma": 2.0})
    ctrl.get_params()  # {"tracker": {...inner parameters...}, "apf": {...APFParams...}}

The layer runs at the inner controller's period (``period_steps`` is the tracker's). A user's
tracker gets the layer the same way: subclass :class:`APFWrapper` with
``tracker_name = "my_module:MyController"``. The ``<tracker>-apf-side`` rows are the same
layer with its passing-side option (``apf_defaults = {"passing": "colreg"}``,
:attr:`usvopt.apf.APFParams.passing`); the plain rows keep the article's layer.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
from typing import Any, ClassVar

import casadi as ca

from usvopt.apf import APFLayer, APFParams
from usvopt.interface import Command, Observation, as_command
from usvopt.model import VesselModel

from .base import build_params, build_wrapped_tracker

__all__ = [
    "APFWrapper", "CTPDAPF", "APTSMCAPF", "APTSMCTunedAPF", "ASMCAPF", "NFTSMCAPF", "FSMCAPF",
    "RLAPF", "compiled",
    "APTSMCAPFSide", "ASMCAPFSide", "NFTSMCAPFSide", "FSMCAPFSide", "RLAPFSide",
]


def compiled(fun: ca.Function) -> tuple[ca.Function, bool]:
    """``fun`` as C compiled once per machine and code hash, or ``fun`` itself (CasADi's VM).

    The library comes from :func:`controllers.ocp.compile_cached` (``$USVOPT_CACHE``; built by
    the first process that needs it, loaded by the others). The VM is kept where no C compiler
    is found, where compiling fails, or when the environment sets ``USVOPT_COMPILE=0``. The
    generated code performs the VM's operations in the VM's order with the same libm calls, so
    the outputs are the same bit for bit on x86-64 (whose baseline has no fused multiply-add to
    contract into; tests/controllers/test_compiled_apf.py checks it). Worth it where a Function
    is costly and built from few distinct parameter sets (the APF layer's step); a small law
    rebuilt for every tuning candidate would spend more compiling than it saves.

    Returns
    -------
    (casadi.Function, bool)
        The Function to evaluate and whether it is the compiled one.
    """
    if os.environ.get("USVOPT_COMPILE", "1") == "0" or shutil.which("gcc") is None:
        return fun, False
    from .ocp import compile_cached

    try:
        so = compile_cached(lambda path: fun.generate(path, {"with_header": False}),
                            f"usvopt_{fun.name()}")
        return ca.external(fun.name(), str(so)), True
    except (OSError, RuntimeError, subprocess.SubprocessError):
        return fun, False


class APFWrapper:
    """A tracking controller behind the velocity-modulated APF layer.

    Parameters
    ----------
    model : VesselModel
        Nominal model (handed to the tracker).
    dt : float
        Scenario base period [s].
    tracker : dict, optional
        The tracker's parameters (as its own constructor takes them).
    apf : dict, optional
        :class:`usvopt.apf.APFParams` fields.

    Attributes
    ----------
    inner : Controller
        The tracker.
    layer : APFLayer
    period_steps : int
        The tracker's.
    """

    #: Registry name or ``"module:Class"`` of the tracker; set by each subclass.
    tracker_name: ClassVar[str | None] = None
    #: APFParams fields a subclass sets by default (the user's ``apf`` dict overrides them).
    apf_defaults: ClassVar[dict] = {}

    def __init__(self, model: VesselModel, dt: float, *, tracker: dict | None = None,
                 apf: dict | None = None):
        owner = type(self).__name__
        self.inner = build_wrapped_tracker(self, model, dt, tracker, apf=apf)
        self.period_steps = int(self.inner.period_steps)
        self.apf_params = build_params(APFParams, f"{owner} (apf)",
                                       {**self.apf_defaults, **(apf or {})})
        self.compiled = False

        def compiler(fun):
            fun, self.compiled = compiled(fun)
            return fun

        self.layer = APFLayer(self.apf_params, dt * self.period_steps, compiler=compiler)
        self.dt = dt

    @property
    def name(self) -> str:
        """``<tracker>-apf`` or ``<tracker>-apf-side`` (the registry name of the subclasses)."""
        return f"{self.tracker_name}-apf" + ("-side" if self.apf_params.passing == "colreg" else "")

    def reset(self, *, seed: int | None = None) -> None:
        """Reset the tracker and the layer (zero correction, every obstacle inactive)."""
        self.inner.reset(seed=seed)
        self.layer.reset()

    def step(self, obs: Observation) -> Command:
        """Correct the reference, then let the tracker track it."""
        out = self.layer.step(obs.x, obs.eta_d, obs.eta_d_dot, obs.eta_d_ddot, obs.obstacles)
        # The corrected reference is new each step and, like the rest of obs, read-only.
        for a in out[:3]:
            a.flags.writeable = False
        if type(obs) is Observation:
            corrected = Observation(obs.t, obs.x, out.eta_d, out.eta_d_dot, out.eta_d_ddot,
                                    obs.reference, obs.obstacles, obs.tau_applied, obs.tau_max)
        else:
            corrected = dataclasses.replace(obs, eta_d=out.eta_d, eta_d_dot=out.eta_d_dot,
                                            eta_d_ddot=out.eta_d_ddot)
        out_inner = self.inner.step(corrected)
        cmd = out_inner if type(out_inner) is Command else as_command(out_inner)
        return Command(cmd.tau, {**cmd.info, **out.info})

    def get_params(self) -> dict[str, Any]:
        """``{"tracker": <the tracker's get_params()>, "apf": <APFParams.as_dict()>}``."""
        inner = self.inner.get_params() if callable(getattr(self.inner, "get_params", None)) else {}
        return {"tracker": inner, "apf": self.apf_params.as_dict()}


class CTPDAPF(APFWrapper):
    """Computed-torque PD behind the APF layer (``ctpd-apf``)."""

    tracker_name = "ctpd"


class APTSMCAPF(APFWrapper):
    """APTSMC behind the APF layer (``aptsmc-apf``, the article's APTSMC-APF)."""

    tracker_name = "aptsmc"


class APTSMCTunedAPF(APFWrapper):
    """APTSMC with all its design parameters tuned, behind the APF layer (``aptsmc-tuned-apf``,
    Table 5's "APTSMC-APF (tuned)").

    The tracker's defaults, T1, T2 and kappa included, are the ``aptsmc-tuned`` entry's
    (``controllers/data/aptsmc-tuned.json``, ``python -m benchmarks.training.tune``); the
    user's ``tracker`` dict overrides them key by key.
    """

    tracker_name = "aptsmc"
    #: The tuning entry whose winner is the tracker's default.
    tuned_name: ClassVar[str] = "aptsmc-tuned"

    def __init__(self, model: VesselModel, dt: float, *, tracker: dict | None = None,
                 apf: dict | None = None):
        from .smc import load_tuned

        if tracker is None or isinstance(tracker, dict):   # anything else: the base's error
            tracker = {**load_tuned(self.tuned_name), **(tracker or {})}
        super().__init__(model, dt, tracker=tracker, apf=apf)

    @property
    def name(self) -> str:
        """``aptsmc-tuned-apf``."""
        return "aptsmc-tuned-apf"


class ASMCAPF(APFWrapper):
    """ASMC behind the APF layer (``asmc-apf``, Table 5's ASMC row)."""

    tracker_name = "asmc"


class NFTSMCAPF(APFWrapper):
    """NFTSMC behind the APF layer (``nftsmc-apf``)."""

    tracker_name = "nftsmc"


class FSMCAPF(APFWrapper):
    """FSMC behind the APF layer (``fsmc-apf``)."""

    tracker_name = "fsmc"


class RLAPF(APFWrapper):
    """The RL tracking policy behind the APF layer (``rl-apf``, Table 5's RL-based row)."""

    tracker_name = "rl"


class APTSMCAPFSide(APFWrapper):
    """APTSMC behind the APF layer with its passing side (``aptsmc-apf-side``)."""

    tracker_name = "aptsmc"
    apf_defaults = {"passing": "colreg"}


class ASMCAPFSide(APFWrapper):
    """ASMC behind the APF layer with its passing side (``asmc-apf-side``)."""

    tracker_name = "asmc"
    apf_defaults = {"passing": "colreg"}


class NFTSMCAPFSide(APFWrapper):
    """NFTSMC behind the APF layer with its passing side (``nftsmc-apf-side``)."""

    tracker_name = "nftsmc"
    apf_defaults = {"passing": "colreg"}


class FSMCAPFSide(APFWrapper):
    """FSMC behind the APF layer with its passing side (``fsmc-apf-side``)."""

    tracker_name = "fsmc"
    apf_defaults = {"passing": "colreg"}


class RLAPFSide(APFWrapper):
    """The RL policy behind the APF layer with its passing side (``rl-apf-side``)."""

    tracker_name = "rl"
    apf_defaults = {"passing": "colreg"}
