"""What the sliding-mode family (APTSMC, ASMC, NFTSMC, FSMC) shares.

Every law here is written as a virtual acceleration ``a(x1, x2, K_hat, ...)`` on the error
dynamics x1_dot = x2, x2_dot = f_e + G_e tau + d (usvopt/README.md §2, §4), elementwise over the
three channels [x, y, psi], and realised by the one shared map
``tau = G_e^-1 (a - f_e)`` of :class:`usvopt.errordyn.ErrorDynamics`. :class:`SMCController`
builds, once per instance:

* ``error_law`` - SX Function ``(x1, x2, K_hat, frozen, *extra) -> (a, s, K_next)``, the law on
  the error coordinates (used by the predefined-time study and the cross-check tests);
* the full law - SX Function ``(x, eta_d, eta_d_dot, eta_d_ddot, tau_max, K_hat, *extra) ->
  (tau, K_next, s, x1, saturated)``, called each step through
  :class:`usvopt.fastcall.FastFunction`. The adaptive gain's update is an output of the same
  Function (one call per step), integrated by forward Euler over the control period.

Practical options, shared by the four controllers (all fields of :class:`SMCOptions`):

``boundary`` / ``phi``
    How sgn(s) is realised: ``"none"`` the bare discontinuous sign (the article's form),
    ``"sat"`` the boundary layer sat(s / phi), ``"tanh"`` tanh(s / phi). phi [m/s or rad/s] is
    the layer's half width in units of s.
``adapt_deadzone``
    No adaptation while |s| <= adapt_deadzone (Slotine & Li 1991, sec. 8.2): sensor noise alone
    cannot pump K_hat.
``adapt_leakage``
    sigma-modification (Ioannou & Kokotovic): K_hat_dot = gain |s| - leakage (K_hat - K_init),
    so K_hat stays bounded, by about K_init + gain |s|_max / leakage, under persistent |s|.
``adapt_freeze``
    Hold K_hat while the current command exceeds the plant's limits (``obs.tau_max``): a
    saturated actuator cannot realise a larger switching gain, so integrating it only winds it
    up (the anti-windup of integral action).
``K_max``
    Projection of K_hat onto [0, max(K_max, K_init)] (None: unbounded, the bare form): it bounds
    what adaptation adds and never cuts a fixed gain set above it.
``delta``
    Regularisation radius of the reaching laws' fractional powers sig^p(s), 0 < p < 1 (APTSMC's
    |s|^(1-k2) sgn s, NFTSMC's sig^rho(s)) [units of s]: inside |s| <= delta, sig^p is replaced
    by the C1 polynomial of :func:`sig_c1`, the same construction the article uses for F(x1) in
    its sliding surface. sig^p has an unbounded slope p |s|^(p-1) at s = 0: a white noise of
    RMS n in s makes the bare term an RMS ~ n^p, n^(p-1) times what a unit linear gain would
    give (3x at n = 0.03, p = 0.7), on every sample, whatever the other gains. Inside
    delta >> n the term is linear with the finite slope (2 - p) delta^(p-1), which cuts that
    factor to about (2 - p) (n / delta)^(1-p): a real but modest gain, since it falls only with
    the power 1 - p of delta (``benchmarks.studies.smc_noise`` measures it against the other sources
    of chattering). Outside delta the law is unchanged, so the reaching phase keeps its
    predefined-time property down to |s| = delta (the time to reach 0 bounds the time to reach
    delta), below which s decays at least exponentially. 0 disables it (the bare form). No
    effect on ASMC and FSMC, whose reaching laws are linear.

The bare form of the article (or of the baselines' standard forms, usvopt/README.md §4) is
``boundary="none", adapt_deadzone=0, adapt_leakage=0, adapt_freeze=False, K_max=None, delta=0``; :data:`BARE`
holds it.

References
----------
Slotine & Li, *Applied Nonlinear Control*, 1991, sec. 7.1-7.2 (boundary layer), 8.2
(dead-zone). Ioannou & Sun, *Robust Adaptive Control*, 1996, sec. 8.4 (leakage). Xie, Liu & Li,
Drones 2026, 10(6):441, eq. (8)-(17).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from usvopt.validation import check_choice, check_int, check_range, check_vector
from usvopt.errordyn import ErrorDynamics
from usvopt.fastcall import FastFunction
from usvopt.interface import Command, Observation, SymbolicStep

from .base import BaseController

__all__ = [
    "BOUNDARIES", "BARE", "SMCOptions", "SMCController", "sig", "sig_c1", "switch", "adapt_update",
    "CHANNELS", "load_tuned",
]

#: Realisations of sgn(s).
BOUNDARIES = ("none", "sat", "tanh")

#: The symbolic step's (empty) obstacle input, as :meth:`SMCController.step` passes it.
_NO_OBSTACLES = np.zeros(0)

#: Channel suffixes of the telemetry keys.
CHANNELS = ("x", "y", "psi")

#: The options that give the article's bare law (no boundary layer, unbounded adaptation).
BARE: MappingProxyType[str, Any] = MappingProxyType({
    "boundary": "none", "adapt_deadzone": 0.0, "adapt_leakage": 0.0, "adapt_freeze": False,
    "K_max": None, "delta": 0.0,
})


def load_tuned(name: str, condition: str = "") -> dict:
    """Tuned default gains of entry ``name`` from ``controllers/data/[<condition>/]<name>.json``.

    The files are written by ``python -m benchmarks.training.tune`` (the run's config, candidates and
    scores are in ``results/tuning/<scenario>/``); ``condition`` "" is the realistic one (the
    controllers' own defaults), ``"article"`` the article's setting. An untuned entry gets an
    empty dict and keeps its hand-set defaults.
    """
    pkg = f"controllers.data.{condition}" if condition else "controllers.data"
    try:
        text = resources.files(pkg).joinpath(f"{name}.json").read_text()
    except (FileNotFoundError, ModuleNotFoundError):
        return {}
    return dict(json.loads(text)["params"])


def sig(x, p):
    """sig^p(x) = |x|^p sgn(x), elementwise (SX/MX/DM)."""
    return ca.fabs(x) ** p * ca.sign(x)


def sig_c1(x, p: float, delta: float):
    """sig^p(x) with the C1 polynomial of the article's F(x1) inside |x| <= delta, elementwise.

    ::

        sig_c1(x) = |x|^p sgn x                    for |x| > delta
                  = r1 x + r2 x |x|                for |x| <= delta,
        r1 = (2 - p) delta^(p-1),  r2 = -(1 - p) delta^(p-2)

    the unique odd polynomial r1 x + r2 x |x| whose value and slope equal those of sig^p at
    |x| = delta. With p = 1 - k1 and delta = sigma it is the article's F of eq. (10)
    (r1 = (1 + k1) sigma^-k1, r2 = -k1 sigma^(-1-k1)). Its slope at 0 is r1, finite, where sig^p's
    is infinite for p < 1. The outer branch is evaluated on max(|x|, delta), so neither it nor
    its AD derivative is ever infinite. ``delta = 0`` returns the bare :func:`sig`.

    Parameters
    ----------
    x : casadi.SX, MX or DM
        Argument (elementwise).
    p : float
        Exponent, > 0 (the regularisation matters for p < 1).
    delta : float
        Radius of the polynomial [units of x]; 0 for none.

    References
    ----------
    Xie, Liu & Li, Drones 2026, 10(6):441, eq. (10) (the same construction for F).
    """
    if delta <= 0.0:
        return sig(x, p)
    ax = ca.fabs(x)
    r1 = (2.0 - p) * delta ** (p - 1.0)
    r2 = -(1.0 - p) * delta ** (p - 2.0)
    outer = ca.fmax(ax, delta) ** p * ca.sign(x)
    return ca.if_else(ax > delta, outer, r1 * x + r2 * x * ax)


def switch(s, boundary: str, phi: float):
    """The realisation of sgn(s) chosen by ``boundary`` (see the module docstring)."""
    if boundary == "none":
        return ca.sign(s)
    if boundary == "sat":
        return ca.fmin(1.0, ca.fmax(-1.0, s / phi))
    if boundary == "tanh":
        return ca.tanh(s / phi)
    raise ValueError(f"boundary must be one of {BOUNDARIES}; got {boundary!r}")


def adapt_update(K, s, frozen, *, gain: float, K_init: float, h: float, deadzone: float,
                 leakage: float, K_max):
    """One forward-Euler step of the adaptive switching gain, elementwise.

    K_hat_dot = gain |s| [|s| > deadzone] - leakage (K_hat - K_init), held at zero while
    ``frozen`` is 1, and K_next projected onto [0, max(K_max, K_init)].

    Parameters
    ----------
    K, s : casadi.SX (3,)
        Current estimate [m/s^2 or rad/s^2] and sliding variable.
    frozen : casadi.SX scalar
        1 to hold K (plant saturated), 0 to adapt.
    gain : float
        Adaptation gain (the article's b) [1/s].
    K_init : float
        Initial value and leakage target.
    h : float
        Control period [s].
    deadzone, leakage : float
        See :class:`SMCOptions`.
    K_max : float or None
    """
    grow = gain * ca.fabs(s)
    if deadzone > 0.0:
        grow = ca.if_else(ca.fabs(s) > deadzone, grow, 0.0)
    K_dot = grow - leakage * (K - K_init) if leakage > 0.0 else grow
    K_next = K + h * (1.0 - frozen) * K_dot
    K_next = ca.fmax(K_next, 0.0)
    if K_max is not None:
        # The bound limits what adaptation adds; it never cuts a larger initial (or fixed) gain.
        K_next = ca.fmin(K_next, ca.DM(np.maximum(np.asarray(K_max, dtype=float), K_init)))
    return K_next


@dataclass(frozen=True, kw_only=True)
class SMCOptions:
    """Options every SMC here shares (the practical ones the article leaves open).

    Attributes
    ----------
    boundary : {"none", "sat", "tanh"}
        Realisation of sgn(s).
    phi : float
        Boundary-layer half width [units of s: m/s, rad/s].
    adapt_deadzone : float
        |s| below which the switching gain does not adapt [units of s].
    adapt_leakage : float
        Leakage rate of the switching gain towards its initial value [1/s].
    adapt_freeze : bool
        Hold the switching gain while the command saturates the plant.
    K_max : tuple of 3 float, float or None
        Upper bound of the adapted switching gain per channel [x: m/s^2, y: m/s^2, psi:
        rad/s^2] (a float applies to all three); None for unbounded. The default
        (0.1, 0.1, 0.5) follows CyberShip II's acceleration authority (surge 2 N / 25.8 kg =
        0.078 m/s^2, sway 1.5 N / 33.8 kg = 0.044 m/s^2, yaw 1.5 N m / 2.76 kg m^2 =
        0.54 rad/s^2): a larger switching gain could not be realised, and adaptation driven by
        noise stops there (with ``adapt_freeze`` it also stops where the command saturates).
    delta : float
        Radius of the C1 regularisation of the reaching laws' fractional powers
        (:func:`sig_c1`) [units of s]; 0 for the bare sig^p.
    period_steps : int
        Control period in scenario base steps (1: every base step, 100 Hz at dt = 0.01 s:
        the laws are continuous-time designs, and the fastest rate keeps the sampling-induced
        chatter smallest).
    """

    boundary: str = "sat"
    phi: float = 0.05
    adapt_deadzone: float = 0.0
    adapt_leakage: float = 0.0
    adapt_freeze: bool = True
    K_max: tuple[float, float, float] | float | None = (0.1, 0.1, 0.5)
    delta: float = 0.05
    period_steps: int = 1

    def __post_init__(self):
        check_choice(self, "boundary", BOUNDARIES)
        check_range(self, "phi", low=0.0, low_open=True)
        check_range(self, "adapt_deadzone", low=0.0)
        check_range(self, "adapt_leakage", low=0.0)
        check_range(self, "delta", low=0.0)
        if not isinstance(self.adapt_freeze, bool):
            raise ValueError(
                f"{type(self).__name__}.adapt_freeze must be True or False; got {self.adapt_freeze!r}"
            )
        if self.K_max is not None:
            km = self.K_max
            if np.ndim(km) == 0:
                km = (check_range(self, "K_max", low=0.0, low_open=True),) * 3
            km = check_vector(self, "K_max", km, size=3, low=0.0, low_open=True)
            object.__setattr__(self, "K_max", tuple(float(v) for v in km))
        check_int(self, "period_steps", low=1)
        # Normalise numbers to plain floats so get_params() round-trips exactly.
        for f in self.__dataclass_fields__.values():
            v = getattr(self, f.name)
            if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool) \
                    and f.name != "period_steps":
                object.__setattr__(self, f.name, float(v))


class SMCController(BaseController):
    """Base of the sliding-mode controllers: builds the law once, keeps K_hat and memories.

    Subclasses set ``Params`` (a subclass of :class:`SMCOptions`) and implement
    :meth:`_terms` (the virtual acceleration's additive terms and the sliding variable), and :meth:`_adapt_gain`,
    :meth:`_K_init`; controllers with memories (FSMC) override :meth:`_extra_inputs`,
    :meth:`_extra_args` and the memory hooks :meth:`_memory_size`, :meth:`_memory_args`,
    :meth:`_memory_next`: the memory is then an explicit state ``mem`` beside K_hat, and
    :meth:`step` evaluates the symbolic step's Function itself (the rollout's law, bit for bit).

    Attributes
    ----------
    error_law : casadi.Function
        ``(x1, x2, K_hat, frozen, *extra) -> (a, s, K_next)`` on the error coordinates.
    error_terms : casadi.Function
        ``(x1, x2, K_hat, *extra) -> (*terms, s)``: the additive terms of a, named as in
        :attr:`term_names` (e.g. APTSMC's ``zeta_dot, xi_frac, xi_lin, xi_sup, switch``), for
        analyses such as ``benchmarks.studies.smc_noise``; a is their sum.
    law : casadi.Function
        ``(x, eta_d, eta_d_dot, eta_d_ddot, tau_max, K_hat, *extra) -> (tau, K_next, s, x1,
        saturated)``.
    K_hat : ndarray (3,)
        Current switching-gain estimate per channel [m/s^2, m/s^2, rad/s^2].
    mem : ndarray
        Current memory state (size :meth:`_memory_size`; empty for a law without memory).
    """

    name = "smc"

    def __init__(self, model, dt, **params):
        super().__init__(model, dt, **params)
        self._prepare()
        p = self.params
        h = self.period
        x1 = ca.SX.sym("x1", 3)
        x2 = ca.SX.sym("x2", 3)
        K = ca.SX.sym("K_hat", 3)
        frozen = ca.SX.sym("frozen")
        extra_names = [name for name, _ in self._extra_inputs()]
        extra = [ca.SX.sym(name, size) for name, size in self._extra_inputs()]
        terms, s = self._terms(x1, x2, K, *extra)
        a = sum(terms.values(), ca.SX.zeros(3))
        #: Names of the additive terms of the virtual acceleration (see :meth:`_terms`).
        self.term_names = tuple(terms)
        self.error_terms = ca.Function(
            f"{self.name}_error_terms", [x1, x2, K, *extra], [*terms.values(), s],
            ["x1", "x2", "K_hat", *extra_names], [*terms, "s"],
        )
        adapt = dict(gain=self._adapt_gain(), K_init=self._K_init(), h=h,
                     deadzone=p.adapt_deadzone, leakage=p.adapt_leakage, K_max=p.K_max)
        K_next = adapt_update(K, s, frozen, **adapt)
        self.error_law = ca.Function(
            f"{self.name}_error_law", [x1, x2, K, frozen, *extra], [a, s, K_next],
            ["x1", "x2", "K_hat", "frozen", *extra_names], ["a", "s", "K_next"],
        )

        ed = ErrorDynamics(model)
        tau_max = ca.SX.sym("tau_max", 3)
        a_x, s_x, _ = self.error_law(ed.x1, ed.x2, K, 0.0, *extra)
        tau = ca.substitute(ed.tau_of_a, ed.a, a_x)
        # Saturated when any channel of this command exceeds the plant's limit.
        saturated = ca.mmax(ca.fabs(tau) - tau_max) >= 0.0
        frz = saturated if p.adapt_freeze else ca.SX(0.0)
        _, _, K_next_x = self.error_law(ed.x1, ed.x2, K, frz, *extra)
        self.law = ca.Function(
            self.name, [*ed.inputs, tau_max, K, *extra], [tau, K_next_x, s_x, ed.x1, saturated],
            [*ed.IN_NAMES, "tau_max", "K_hat", *extra_names],
            ["tau", "K_next", "s", "x1", "saturated"],
        )
        self._fast = FastFunction(self.law)
        self._K0 = np.full(3, self._K_init())
        self.K_hat = self._K0.copy()
        self._keys = ([f"s_{c}" for c in CHANNELS] + [f"K_{c}" for c in CHANNELS]
                      + ["saturated"])
        self._mem0 = np.zeros(self._memory_size())
        self.mem = self._mem0.copy()
        self._symbolic = None
        self._step_fast = None

    # ------------------------------------------------------------------ subclass hooks
    def _terms(self, x1, x2, K, *extra):  # pragma: no cover - abstract
        """(terms, s): the additive terms of the virtual acceleration a, as an ordered dict name
        -> SX (3,), and the sliding variable s, as expressions of the error symbols."""
        raise NotImplementedError

    def _adapt_gain(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def _K_init(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def _prepare(self) -> None:
        """Set up what the law's construction needs (memories); params are validated."""

    def _extra_inputs(self) -> list[tuple[str, int]]:
        """(name, size) of additional inputs of the law (memories); none by default."""
        return []

    def _extra_args(self) -> tuple:
        """Their current numeric values, in order."""
        return ()

    def _memory_size(self) -> int:
        """Length of the memory state ``mem`` (0: none)."""
        return 0

    def _memory_args(self, mem) -> tuple:
        """The extra inputs of the law as SX expressions of the memory state ``mem``."""
        return ()

    def _memory_next(self, mem, x1):
        """The memory state after this step, as SX of ``mem`` and this step's error x1."""
        return mem

    # ------------------------------------------------------------------ protocol
    def reset(self, *, seed: int | None = None) -> None:
        """Restore K_hat to its initial value and clear memories (the laws are deterministic)."""
        self.K_hat = self._K0.copy()
        self.mem = self._mem0.copy()

    def symbolic_step(self) -> SymbolicStep | None:
        """:meth:`step` as one CasADi Function (usvopt/README.md §3, "The symbolic step").

        State z = [K_hat (3), mem]; info = [s (3), K_hat before the update (3), saturated]:
        the law :attr:`law` itself, its extra inputs the memory's expressions
        (:meth:`_memory_args`), so its tau and K_next are :meth:`step`'s (a law with memory
        steps through this very Function).
        """
        if self._symbolic is None:
            from .base import compiled  # the one compile-once helper of the package

            z = ca.SX.sym("z", 3 + self._mem0.size)
            K, mem = z[:3], z[3:]
            x, eta_d, eta_d_dot, eta_d_ddot = (ca.SX.sym(n, 3 if n != "x" else 6)
                                               for n in ("x", "eta_d", "eta_d_dot", "eta_d_ddot"))
            obstacles = ca.SX.sym("obstacles", 0)
            tau_applied, tau_max = ca.SX.sym("tau_applied", 3), ca.SX.sym("tau_max", 3)
            tau, K_next, s, x1, sat = self.law(x, eta_d, eta_d_dot, eta_d_ddot, tau_max, K,
                                               *self._memory_args(mem))
            z_next = ca.vertcat(K_next, self._memory_next(mem, x1)) if self._mem0.size else K_next
            fun = ca.Function(f"{self.name}_symbolic_step",
                              [z, x, eta_d, eta_d_dot, eta_d_ddot, obstacles, tau_applied, tau_max],
                              [z_next, tau, ca.vertcat(s, K, sat)],
                              ["z", "x", "eta_d", "eta_d_dot", "eta_d_ddot", "obstacles",
                               "tau_applied", "tau_max"], ["z_next", "tau", "info"])
            keys = tuple(self._keys)

            def telemetry(info, obstacles=None):
                return {key: info[:, c].copy() for c, key in enumerate(keys)}

            self._symbolic = SymbolicStep(
                function=fun, z0=np.concatenate([self._K0, self._mem0]),
                obstacle_inputs=lambda trajectories: np.zeros((trajectories.p.shape[1], 0)),
                telemetry=telemetry, compiler=lambda f: compiled(f)[0])
        return self._symbolic

    def step(self, obs: Observation) -> Command:
        if self._mem0.size:
            if self._step_fast is None:
                self._step_fast = FastFunction(self.symbolic_step().function)
            z_next, tau, info = self._step_fast(
                np.concatenate([self.K_hat, self.mem]), obs.x, obs.eta_d, obs.eta_d_dot,
                obs.eta_d_ddot, _NO_OBSTACLES, obs.tau_applied, obs.tau_max)
            self.K_hat, self.mem = z_next[:3].copy(), z_next[3:].copy()
            return Command(tau.copy(), dict(zip(self._keys, info.tolist())))
        tau, K_next, s, x1, sat = self._fast(
            obs.x, obs.eta_d, obs.eta_d_dot, obs.eta_d_ddot, obs.tau_max, self.K_hat)
        info = dict(zip(self._keys, (*s.tolist(), *self.K_hat.tolist(), float(sat[0]))))
        self.K_hat = K_next.copy()
        return Command(tau.copy(), info)
