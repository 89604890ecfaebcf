"""Environmental disturbances and sensor noise: seeded, reproducible, bounded.

Every disturbance model realises, on the simulation time grid, the plant's exogenous input
``W`` of shape (n, 8) (layout :data:`usvopt.model.W_SIZE`): a body-frame force, a NED-frame
force and a NED current. Components add. Every model is bounded (the article's Assumption 1):
:meth:`bound` returns a per-channel bound on the force it can produce, which the tests check.

Models
------
* :class:`Harmonic` - bias plus sinusoids; the article's "constant complex" disturbance
  (:func:`constant_complex`) and time-varying sinusoidal disturbance (:func:`time_varying`).
* :class:`JonswapWaves` - first-order wave forces from a JONSWAP spectrum realised as a sum of
  harmonics with random phases (Fossen 2021, sec. 10.2-10.3), at model scale.
* :class:`GaussMarkovBias` - slowly varying bias b_dot = -b / T_b + w (wind, wave drift,
  unmodelled dynamics), exactly discretised and clipped to +-3 sigma.
* :class:`OceanCurrent` - current speed as a clipped first-order Gauss-Markov process around a
  random mean, random direction; enters the kinetics through the relative velocity.
* :class:`Composite` - a sum of the above.

Scaling to CyberShip II (1:70) follows ``shared/reference/cybership2.md``: full-scale
Hs = 2 m, Tp = 8 s is Hs = 0.029 m, Tp = 0.96 s at model scale.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.signal import lfilter

from .validation import check_bool, check_choice, check_int, check_range, check_vector
from .model import W_SIZE

__all__ = [
    "Disturbance", "Harmonic", "JonswapWaves", "GaussMarkovBias", "OceanCurrent", "Composite",
    "SensorNoise", "constant_complex", "time_varying", "jonswap_spectrum",
]

G = 9.81


class Disturbance(Protocol):
    """What a disturbance model provides."""

    def realize(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Exogenous input W (len(t), 8) on the time grid t [s]."""

    def bound(self) -> np.ndarray:
        """Per-channel bound on |force| it can produce [N, N, N m] (3,)."""


@dataclass(frozen=True, kw_only=True)
class Harmonic:
    """Bias plus sinusoids, delta_i(t) = bias_i + sum A sin(omega t + phase).

    Attributes
    ----------
    bias : tuple of 3 float
        Constant part [N, N, N m].
    terms : tuple of (channel, amplitude, omega, phase)
        channel in {0, 1, 2} (surge, sway, yaw); amplitude [N or N m]; omega [rad/s];
        phase [rad].
    frame : {"body", "ned"}
        Frame of the force.
    random_phase : bool
        Draw each phase uniformly per trial instead of using the given one.
    """

    bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    terms: tuple[tuple[int, float, float, float], ...] = ()
    frame: str = "body"
    random_phase: bool = False

    def __post_init__(self):
        check_vector(self, "bias", size=3)
        check_choice(self, "frame", ("body", "ned"))
        check_bool(self, "random_phase")
        if not isinstance(self.terms, (list, tuple)):
            raise ValueError(f"Harmonic.terms must be a tuple of (channel, amplitude, omega, phase); "
                             f"got {self.terms!r}")
        for i, term in enumerate(self.terms):
            if not isinstance(term, (list, tuple)) or len(term) != 4:
                raise ValueError(
                    f"Harmonic.terms[{i}] must be (channel, amplitude, omega, phase); got {term!r}"
                )
            check_int("Harmonic", f"terms[{i}].channel", term[0], low=0, high=2)
            check_range("Harmonic", f"terms[{i}].amplitude", term[1])
            check_range("Harmonic", f"terms[{i}].omega", term[2], low=0.0)
            check_range("Harmonic", f"terms[{i}].phase", term[3])
        object.__setattr__(self, "terms", tuple(tuple(t) for t in self.terms))

    def realize(self, t, rng):
        W = np.zeros((len(t), W_SIZE))
        off = 0 if self.frame == "body" else 3
        W[:, off:off + 3] += np.asarray(self.bias)
        for ch, amp, om, ph in self.terms:
            if self.random_phase:
                ph = rng.uniform(0.0, 2 * np.pi)
            W[:, off + ch] += amp * np.sin(om * t + ph)
        return W

    def bound(self):
        b = np.abs(np.asarray(self.bias, dtype=float))
        for ch, amp, _, _ in self.terms:
            b[ch] += abs(amp)
        if self.frame == "ned":
            b[:2] = np.hypot(b[0], b[1])  # a NED force rotates into either body axis
        return b


def constant_complex(scale: float = 0.1) -> Harmonic:
    """The "constant complex disturbance" of USV SMC papers (Do, Jiang & Pan 2004 style).

    delta = scale * [1.3 + 2 sin(0.02 t) + 1.5 sin(0.1 t),
                     -0.9 + 2 sin(0.02 t - pi/6) + 1.5 sin(0.3 t),
                     -sin(0.09 t + pi/3) - 4 sin(0.01 t)]   (body frame, [N, N, N m])

    scaled down (default 0.1) for CyberShip II, whose thrusters give about 2 N.
    """
    s = check_range("constant_complex", "scale", scale, low=0.0)
    return Harmonic(
        bias=(1.3 * s, -0.9 * s, 0.0),
        terms=(
            (0, 2.0 * s, 0.02, 0.0), (0, 1.5 * s, 0.1, 0.0),
            (1, 2.0 * s, 0.02, -np.pi / 6), (1, 1.5 * s, 0.3, 0.0),
            (2, -1.0 * s, 0.09, np.pi / 3), (2, -4.0 * s, 0.01, 0.0),
        ),
    )


def time_varying(scale: float = 1.0) -> Harmonic:
    """Zero-mean time-varying sinusoidal disturbance for the high-curvature path (Fig. 6-8).

    delta = scale * [0.3 sin(0.2 t) + 0.15 sin(0.5 t + 1),
                     0.3 sin(0.15 t + 0.5) + 0.1 sin(0.7 t),
                     0.1 sin(0.25 t) + 0.05 sin(0.6 t + 2)]   (body frame, [N, N, N m])
    """
    s = check_range("time_varying", "scale", scale, low=0.0)
    return Harmonic(
        terms=(
            (0, 0.3 * s, 0.2, 0.0), (0, 0.15 * s, 0.5, 1.0),
            (1, 0.3 * s, 0.15, 0.5), (1, 0.1 * s, 0.7, 0.0),
            (2, 0.1 * s, 0.25, 0.0), (2, 0.05 * s, 0.6, 2.0),
        ),
    )


def jonswap_spectrum(omega, Hs: float, Tp: float, gamma: float = 3.3) -> np.ndarray:
    """JONSWAP wave elevation spectrum S(omega) [m^2 s / rad], scaled to give Hs exactly
    (Fossen 2021, eq. 10.55; sigma = 0.07 below and 0.09 above the peak)."""
    omega = np.asarray(omega, dtype=float)
    w0 = 2 * np.pi / Tp
    sigma = np.where(omega <= w0, 0.07, 0.09)
    shape = omega ** -5.0 * np.exp(-1.25 * (w0 / omega) ** 4) * gamma ** np.exp(
        -((omega - w0) ** 2) / (2 * sigma**2 * w0**2)
    )
    grid = np.linspace(0.2 * w0, 6 * w0, 4000)
    sg = np.where(grid <= w0, 0.07, 0.09)
    ref = grid ** -5.0 * np.exp(-1.25 * (w0 / grid) ** 4) * gamma ** np.exp(
        -((grid - w0) ** 2) / (2 * sg**2 * w0**2)
    )
    m0 = np.trapezoid(ref, grid)
    return shape * (Hs / 4.0) ** 2 / m0


@dataclass(frozen=True, kw_only=True)
class JonswapWaves:
    """First-order wave forces from a JONSWAP sea, at model scale.

    The elevation zeta(t) = sum_k a_k cos(omega_k t + phi_k), a_k = sqrt(2 S(omega_k) d_omega),
    with random phases and frequencies jittered inside their bins (no repetition period).
    Forces are proportional to elevation (a constant force RAO, a simplification stated
    here): NED force K_xy zeta(t) [cos beta, sin beta] along the wave direction beta, body yaw
    moment K_n times the elevation's quadrature component. The direction beta is drawn per trial
    in ``direction`` +- ``direction_spread``.

    Attributes
    ----------
    Hs, Tp : float
        Significant height [m] and peak period [s] (model scale).
    gamma : float
        Peak enhancement [-].
    n_harmonics : int
    force_gain_xy : float
        [N/m]; K_xy = 30 N/m gives an RMS wave force of about 0.2 N at Hs = 0.029 m.
    force_gain_n : float
        [N m / m].
    direction, direction_spread : float
        Mean wave direction and the half-width of its uniform draw [rad].
    """

    Hs: float = 0.029
    Tp: float = 0.96
    gamma: float = 3.3
    n_harmonics: int = 40
    force_gain_xy: float = 30.0
    force_gain_n: float = 3.0
    direction: float = 0.0
    direction_spread: float = np.pi

    def __post_init__(self):
        check_range(self, "Hs", low=0.0)
        check_range(self, "Tp", low=0.0, low_open=True)
        check_range(self, "gamma", low=1.0)
        check_int(self, "n_harmonics", low=1, high=1000)
        check_range(self, "force_gain_xy", low=0.0)
        check_range(self, "force_gain_n", low=0.0)
        check_range(self, "direction")
        check_range(self, "direction_spread", low=0.0, high=np.pi)

    def _amplitudes(self):
        w0 = 2 * np.pi / self.Tp
        edges = np.linspace(0.5 * w0, 3.0 * w0, self.n_harmonics + 1)
        centres = 0.5 * (edges[1:] + edges[:-1])
        dw = np.diff(edges)
        return edges, np.sqrt(2 * jonswap_spectrum(centres, self.Hs, self.Tp, self.gamma) * dw)

    def realize(self, t, rng):
        edges, amp = self._amplitudes()
        omega = rng.uniform(edges[:-1], edges[1:])
        phase = rng.uniform(0.0, 2 * np.pi, self.n_harmonics)
        beta = self.direction + rng.uniform(-self.direction_spread, self.direction_spread)
        arg = np.outer(t, omega) + phase
        zeta = np.cos(arg) @ amp
        zeta_q = np.sin(arg) @ amp
        W = np.zeros((len(t), W_SIZE))
        W[:, 3] = self.force_gain_xy * np.cos(beta) * zeta
        W[:, 4] = self.force_gain_xy * np.sin(beta) * zeta
        W[:, 2] = self.force_gain_n * zeta_q
        return W

    def bound(self):
        total = self._amplitudes()[1].sum()
        return np.array([self.force_gain_xy, self.force_gain_xy, self.force_gain_n]) * total


def _ar1(rng, n: int, dt: float, T: float, std: np.ndarray) -> np.ndarray:
    """Stationary first-order Gauss-Markov samples (n, len(std)), exact discretisation."""
    phi = np.exp(-dt / T)
    std = np.asarray(std, dtype=float)
    e = rng.standard_normal((n, std.size)) * std * np.sqrt(1 - phi**2)
    e[0] = rng.standard_normal(std.size) * std  # start in the stationary distribution
    return lfilter([1.0], [1.0, -phi], e, axis=0)


@dataclass(frozen=True, kw_only=True)
class GaussMarkovBias:
    """Slowly varying bias b_dot = -b / T_b + w in the NED frame (Fossen 2021, eq. 8.80).

    Stationary standard deviation ``std`` per channel, clipped to +-3 std (bounded, as the
    article's Assumption 1 requires), plus a constant mean drawn per trial with magnitude
    uniform in [0, mean_max] and a random direction (the yaw mean uniform in +-mean_max_n).

    Attributes
    ----------
    std : tuple of 3 float
        [N, N, N m].
    T_b : float
        Correlation time [s].
    mean_max : float
        [N].
    mean_max_n : float
        [N m].
    """

    std: tuple[float, float, float] = (0.08, 0.08, 0.03)
    T_b: float = 30.0
    mean_max: float = 0.15
    mean_max_n: float = 0.05

    def __post_init__(self):
        check_vector(self, "std", size=3, low=0.0)
        check_range(self, "T_b", low=0.0, low_open=True)
        check_range(self, "mean_max", low=0.0)
        check_range(self, "mean_max_n", low=0.0)

    def realize(self, t, rng):
        std = np.asarray(self.std)
        dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
        b = np.clip(_ar1(rng, len(t), dt, self.T_b, std), -3 * std, 3 * std)
        mag = rng.uniform(0.0, self.mean_max)
        ang = rng.uniform(-np.pi, np.pi)
        b[:, 0] += mag * np.cos(ang)
        b[:, 1] += mag * np.sin(ang)
        b[:, 2] += rng.uniform(-self.mean_max_n, self.mean_max_n)
        W = np.zeros((len(t), W_SIZE))
        W[:, 3:6] = b
        return W

    def bound(self):
        std = np.asarray(self.std)
        xy = np.hypot(3 * std[0], 3 * std[1]) + self.mean_max
        return np.array([xy, xy, 3 * std[2] + self.mean_max_n])


@dataclass(frozen=True, kw_only=True)
class OceanCurrent:
    """Ocean current: speed V_c a clipped Gauss-Markov process around a random mean.

    V_c(t) = clip(V_mean + n(t), 0, speed_max), n first-order Gauss-Markov with ``speed_std``
    and correlation time ``T_c``; V_mean uniform in ``speed_range``; the direction is uniform
    per trial and drifts as a Gauss-Markov process with ``direction_std``. It acts through the
    relative velocity nu_r = nu - nu_c (Fossen 2021, sec. 10.1), so :meth:`bound` reports the
    hydrodynamic force it can cause at the model's cruising speed only implicitly: it returns
    zeros for the force channels and the speed bound is ``speed_max``.

    Attributes
    ----------
    speed_range : tuple of 2 float
        [m/s]; keep below 0.1 m/s at model scale.
    speed_std : float
        [m/s].
    speed_max : float
        [m/s].
    T_c : float
        [s].
    direction_std : float
        [rad].
    """

    speed_range: tuple[float, float] = (0.0, 0.05)
    speed_std: float = 0.01
    speed_max: float = 0.08
    T_c: float = 60.0
    direction_std: float = 0.2

    def __post_init__(self):
        lo, hi = check_vector(self, "speed_range", size=2, low=0.0)
        if lo > hi:
            raise ValueError(f"OceanCurrent.speed_range must have low <= high; got {self.speed_range!r}")
        check_range(self, "speed_std", low=0.0)
        check_range(self, "speed_max", low=hi)
        check_range(self, "T_c", low=0.0, low_open=True)
        check_range(self, "direction_std", low=0.0)

    def realize(self, t, rng):
        dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
        mean = rng.uniform(*self.speed_range)
        n = _ar1(rng, len(t), dt, self.T_c, np.array([self.speed_std, self.direction_std]))
        speed = np.clip(mean + n[:, 0], 0.0, self.speed_max)
        beta = rng.uniform(-np.pi, np.pi) + n[:, 1]
        W = np.zeros((len(t), W_SIZE))
        W[:, 6] = speed * np.cos(beta)
        W[:, 7] = speed * np.sin(beta)
        return W

    def bound(self):
        return np.zeros(3)


@dataclass(frozen=True, kw_only=True)
class Composite:
    """Sum of disturbance models, each with its own independent random stream."""

    parts: tuple = ()

    def __post_init__(self):
        if not isinstance(self.parts, (list, tuple)):
            raise ValueError(f"Composite.parts must be a tuple of disturbance models; got {self.parts!r}")
        object.__setattr__(self, "parts", tuple(self.parts))
        for i, p in enumerate(self.parts):
            if isinstance(p, type) or not (hasattr(p, "realize") and hasattr(p, "bound")):
                raise ValueError(f"Composite.parts[{i}] must be a disturbance model; got {p!r}")

    def realize(self, t, rng):
        W = np.zeros((len(t), W_SIZE))
        # One child stream per part: adding a part does not change the others' draws.
        for p, child in zip(self.parts, rng.spawn(len(self.parts))):
            W += p.realize(t, child)
        return W

    def bound(self):
        return sum((p.bound() for p in self.parts), np.zeros(3))


@dataclass(frozen=True, kw_only=True)
class SensorNoise:
    """White Gaussian measurement noise on x = [x, y, psi, u, v, r].

    Defaults are a model-basin setting: 1 cm position (RTK GNSS / motion capture), 0.3 deg
    heading, 5 mm/s and 0.3 deg/s velocity noise.

    Attributes
    ----------
    std : tuple of 6 float
        [m, m, rad, m/s, m/s, rad/s].
    """

    std: tuple[float, ...] = (0.01, 0.01, 0.005, 0.005, 0.005, 0.005)

    def __post_init__(self):
        check_vector(self, "std", size=6, low=0.0)

    def realize(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Noise samples (n, 6)."""
        return rng.standard_normal((n, 6)) * np.asarray(self.std)
