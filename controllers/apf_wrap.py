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
layer with its passing-side option (``apf_defaults`` of :class:`APFSideWrapper`,
:attr:`usvopt.apf.APFParams.passing`); the plain rows keep the article's layer.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
from types import MappingProxyType
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from usvopt.apf import APFLayer, APFParams
from usvopt.interface import Command, Observation, SymbolicStep, as_command
from usvopt.model import VesselModel

from .base import build_params, build_wrapped_tracker, compiled

__all__ = [
    "APFWrapper", "CTPDAPF", "APTSMCAPF", "APTSMCTunedAPF", "ASMCAPF", "NFTSMCAPF", "FSMCAPF",
    "RLAPF", "compiled",
    "APFSideWrapper", "PATH_HORIZON", "look_ahead_times", "path_predictor", "APTSMCAPFSide",
    "ASMCAPFSide", "NFTSMCAPFSide", "FSMCAPFSide", "RLAPFSide", "SIDE_NO_BRAKE",
]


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
        self._symbolic = None
        # With the passing side, the look-ahead times of its decisions along the path [s].
        self._look = look_ahead_times() if self.apf_params.passing == "colreg" else None

    @property
    def name(self) -> str:
        """``<tracker>-apf`` or ``<tracker>-apf-side`` (the registry name of the subclasses)."""
        return f"{self.tracker_name}-apf" + ("-side" if self.apf_params.passing == "colreg" else "")

    def reset(self, *, seed: int | None = None) -> None:
        """Reset the tracker and the layer (zero correction, every obstacle inactive)."""
        self.inner.reset(seed=seed)
        self.layer.reset()

    def step(self, obs: Observation) -> Command:
        """Correct the reference, then let the tracker track it.

        With the passing-side option the layer is handed the intended path of this step first
        (its side decisions take the closest approach along the nominal reference path,
        :class:`APFSideWrapper`)."""
        if self._look is not None:
            self.layer.side_path = path_predictor(obs, self._look)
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

    def symbolic_step(self) -> SymbolicStep | None:
        """:meth:`step` as one CasADi Function (usvopt/README.md §3, "The symbolic step").

        The layer's :meth:`~usvopt.apf.APFLayer.symbolic_step` feeding the tracker's
        ``symbolic_step`` the corrected reference, state z = [layer state, tracker state],
        info = [tracker info, layer info] (telemetry in :meth:`step`'s key order). None with
        the passing-side option (its side decisions are Python) or a tracker without a
        symbolic step, or one that reads the obstacles itself.
        """
        if self._symbolic is not None:
            return self._symbolic
        layer = self.layer.symbolic_step()
        offer = getattr(self.inner, "symbolic_step", None)
        inner = offer() if layer is not None and callable(offer) else None
        if inner is None or inner.function.numel_in(5) != 0:
            return None
        fi = inner.function
        nz_a, nz_t = layer.numel_in(0), fi.numel_in(0)
        n_info_t = fi.numel_out(2)
        z = ca.SX.sym("z", nz_a + nz_t)
        x = ca.SX.sym("x", 6)
        eta_d, eta_d_dot, eta_d_ddot = (ca.SX.sym(n, 3) for n in ("eta_d", "eta_d_dot",
                                                                  "eta_d_ddot"))
        obstacles = ca.SX.sym("obstacles", layer.numel_in(5))
        tau_applied, tau_max = ca.SX.sym("tau_applied", 3), ca.SX.sym("tau_max", 3)
        za_next, eta, eta_dot, eta_ddot, info_a = layer(z[:nz_a], x, eta_d, eta_d_dot,
                                                        eta_d_ddot, obstacles)
        zt_next, tau, info_t = fi(z[nz_a:], x, eta, eta_dot, eta_ddot, ca.SX(0, 1), tau_applied,
                                  tau_max)
        fun = ca.Function(f"{self.tracker_name}_apf_symbolic_step",
                          [z, x, eta_d, eta_d_dot, eta_d_ddot, obstacles, tau_applied, tau_max],
                          [ca.vertcat(za_next, zt_next), tau, ca.vertcat(info_t, info_a)],
                          fi.name_in(), ["z_next", "tau", "info"])
        layer_obj = self.layer

        def telemetry(info, obstacles):
            out = inner.telemetry(info[:, :n_info_t], obstacles)
            out.update(layer_obj.telemetry(info[:, n_info_t:], len(obstacles)))
            return out

        self._symbolic = SymbolicStep(
            function=fun, z0=np.concatenate([np.zeros(nz_a), inner.z0]),
            obstacle_inputs=layer_obj.obstacle_inputs, telemetry=telemetry,
            compiler=lambda f: compiled(f)[0])
        return self._symbolic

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


#: How far along its reference the USV's intended path is predicted for a side decision [s]
#: (the passing-side rows here and the CBF rows, :mod:`controllers.cbf_wrap`).
PATH_HORIZON = 30.0


def look_ahead_times() -> np.ndarray:
    """Look-ahead times of the intended path, 0 to :data:`PATH_HORIZON` every 0.5 s [s]."""
    return np.linspace(0.0, PATH_HORIZON, int(PATH_HORIZON / 0.5) + 1)


def path_predictor(obs: Observation, look: np.ndarray):
    """``() -> (look, p (k, 2))``: the nominal reference's positions at ``obs.t + look``.

    The intended path of a passing-side decision (:func:`usvopt.encounters.path_decision`),
    sampled only when a decision is taken (an encounter starts), not every step.
    """

    def path():
        return look, obs.reference.sample(obs.t + look).eta[:, :2]

    return path


class APFSideWrapper(APFWrapper):
    """The APF layer with its passing side (``passing = "colreg"``, :attr:`apf_defaults`).

    As in any :class:`APFWrapper` with that option (``apf={"passing": "colreg"}``, e.g. the
    layer in front of a CBF row), the layer's side decisions take the miss vector and the
    course at the closest approach along the nominal reference path
    (``APFLayer.side_path``), not along the straight line of the reference velocity now: on
    the closed patrol a threat is often met just before a corner, where the straight line
    decides the wrong side (a floating barrier's segments extended towards each other, so
    the layer brakes as "boxed in"; a boat coming up the next leg taken for a crossing one
    and its domain extended ahead of it, into the USV's path), which is how these rows
    collided.
    """

    #: The passing side, and four safety defaults chosen on TUNE_SEED trials
    #: (results/table5/side/README.md): the discs grow by the USV's lag towards them (up to
    #: ``side_lag``), a 5 cm buffer beyond d_safe in the inflation (the layer plans on the
    #: reference; the USV follows it with a lag), a closing boat's present clearance repels
    #: as well as its look-ahead one (``side_present``), and a static obstacle on the intended
    #: path is activated from its side decision (``side_path_active``, influence radius rho0;
    #: off in the article's condition, by the rows' entries in controllers/data/article/).
    apf_defaults = {"passing": "colreg", "side_lag": 0.5, "inflation": 0.55, "side_present": 0.15,
                    "side_path_active": 1.0}


class APTSMCAPFSide(APFSideWrapper):
    """APTSMC behind the APF layer with its passing side (``aptsmc-apf-side``).

    Without the side rows' safety defaults: on TUNE_SEED trials of the realistic condition
    they did not help this tracker, whose lag is the largest there; with a static obstacle on
    the intended path activated from its side decision (``side_path_active``, influence radius
    rho0), which did (results/table5/side/README.md, "Activation along the path"). In the
    article's condition (no actuator limits, the tracker follows its reference) it gets the
    safety defaults and not the activation along the path from its entry
    ``controllers/data/article/aptsmc-apf-side.json`` (read by
    :func:`benchmarks.harness.rows.tuned_params`; results/table5/side/README.md, "APTSMC-side
    in the article's condition").
    """

    tracker_name = "aptsmc"
    apf_defaults = {"passing": "colreg", "side_path_active": 1.0}


class ASMCAPFSide(APFSideWrapper):
    """ASMC behind the APF layer with its passing side (``asmc-apf-side``)."""

    tracker_name = "asmc"


class NFTSMCAPFSide(APFSideWrapper):
    """NFTSMC behind the APF layer with its passing side (``nftsmc-apf-side``)."""

    tracker_name = "nftsmc"


#: The side rows' defaults without the braking term (brake_gain 0): braking inside the bounded
#: correction takes the lateral authority the avoidance needs where a static marker and a
#: stand-on boat meet (results/table5/side/README.md, "The braking term").
SIDE_NO_BRAKE: MappingProxyType[str, object] = MappingProxyType(
    {**APFSideWrapper.apf_defaults, "brake_gain": 0.0})


class FSMCAPFSide(APFSideWrapper):
    """FSMC behind the APF layer with its passing side (``fsmc-apf-side``), without the
    braking term (:data:`SIDE_NO_BRAKE`, chosen on TUNE_SEED trials). In the article's
    condition without the activation along the path (its entry
    ``controllers/data/article/fsmc-apf-side.json``): there it cost more e_RMS than the
    budget on the TUNE trials (results/table5/side/README.md, "Activation along the path")."""

    tracker_name = "fsmc"
    apf_defaults = dict(SIDE_NO_BRAKE)


class RLAPFSide(APFSideWrapper):
    """The RL policy behind the APF layer with its passing side (``rl-apf-side``), without the
    braking term (:data:`SIDE_NO_BRAKE`) and without the activation along the path (it brought
    collisions), both chosen on TUNE_SEED trials (results/table5/side/README.md)."""

    tracker_name = "rl"
    apf_defaults = {**SIDE_NO_BRAKE, "side_path_active": 0.0}
