"""Reference trajectories as symbolic functions of time; derivatives by CasADi AD.

Each reference is a frozen dataclass giving the desired position p_d(t) = [x_d, y_d] as a
CasADi expression. The desired heading is the path tangent, psi_d = atan2(y_d_dot, x_d_dot),
wrapped to (-pi, pi]; velocities and accelerations of all three components come from AD of
these expressions, so they are exact (no finite differences) and smooth (atan2's derivative is
continuous across its cut; only the wrapped value jumps, which the wrapped heading error
absorbs).

Three paths:

* :class:`WavePath` - the article's wave-shaped path (Fig. 3-5).
* :class:`FigureEightPath` - a high-curvature path (lemniscate of Gerono) with sharp turns and
  nearly straight crossings (Fig. 6-8).
* :class:`BoundaryCourse` - a smooth (analytic) closed rounded-rectangle course, traversed at a
  nearly constant speed, for the maritime-sports boundary patrol (Table 5, Fig. 9-11).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .validation import check_int, check_range, check_vector

__all__ = ["Reference", "RefSample", "WavePath", "FigureEightPath", "BoundaryCourse", "ReversedPath"]


@dataclass(frozen=True)
class RefSample:
    """Reference values at one or many times.

    Attributes
    ----------
    t : ndarray (n,)
        Times [s].
    eta : ndarray (n, 3)
        Desired pose [m, m, rad] (heading wrapped).
    eta_dot : ndarray (n, 3)
        Its rate [m/s, m/s, rad/s].
    eta_ddot : ndarray (n, 3)
        Its acceleration [m/s^2, m/s^2, rad/s^2].
    """

    t: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    eta_ddot: np.ndarray


class Reference:
    """Base of all references: subclasses define :meth:`position_expr` (and dataclass fields).

    ``time_offset`` [s] shifts the path in time, p_d(t) = path(t + time_offset): two USVs on one
    course use the same path with different offsets.
    """

    time_offset: float = 0.0

    def position_expr(self, t):  # pragma: no cover - abstract
        """Desired position [x_d, y_d] [m] as an expression of the path time t [s]."""
        raise NotImplementedError

    def expr(self, t):
        """(eta_d, eta_d_dot, eta_d_ddot) as expressions of t (SX or MX)."""
        tau = t + self.time_offset
        p = self.position_expr(tau)
        p_dot = ca.jacobian(p, t)
        psi = ca.atan2(p_dot[1], p_dot[0])
        eta = ca.vertcat(p, psi)
        eta_dot = ca.jacobian(eta, t)
        eta_ddot = ca.jacobian(eta_dot, t)
        return eta, eta_dot, eta_ddot

    @cached_property
    def function(self) -> ca.Function:
        """Function ``t -> (eta_d, eta_d_dot, eta_d_ddot)``; call with a 1 x n row to map."""
        t = ca.SX.sym("t")
        eta, eta_dot, eta_ddot = self.expr(t)
        return ca.Function(
            "reference", [t], [eta, eta_dot, eta_ddot], ["t"], ["eta_d", "eta_d_dot", "eta_d_ddot"]
        )

    def sample(self, t) -> RefSample:
        """Evaluate at times ``t`` (scalar or 1-D array) [s]."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1 or not np.all(np.isfinite(tt)):
            raise ValueError(f"{type(self).__name__}.sample: t must be finite scalars; got {t!r}")
        eta, eta_dot, eta_ddot = self.function(ca.DM(tt.reshape(1, -1)))
        return RefSample(tt, np.asarray(eta).T, np.asarray(eta_dot).T, np.asarray(eta_ddot).T)


@dataclass(frozen=True, kw_only=True)
class WavePath(Reference):
    """Wave-shaped path x_d = U t, y_d = A sin(2 pi x_d / wavelength) (article Fig. 3).

    Attributes
    ----------
    speed : float
        Along-x speed U [m/s].
    amplitude : float
        A [m].
    wavelength : float
        [m].
    time_offset : float
        [s].
    """

    speed: float = 0.3
    amplitude: float = 2.0
    wavelength: float = 15.0
    time_offset: float = 0.0

    def __post_init__(self):
        check_range(self, "speed", low=0.0, low_open=True)
        check_range(self, "amplitude", low=0.0)
        check_range(self, "wavelength", low=0.0, low_open=True)
        check_range(self, "time_offset")

    def position_expr(self, t):
        x = self.speed * t
        return ca.vertcat(x, self.amplitude * ca.sin(2 * np.pi * x / self.wavelength))


@dataclass(frozen=True, kw_only=True)
class FigureEightPath(Reference):
    """Lemniscate of Gerono x_d = a sin(w t), y_d = b sin(2 w t) (high curvature, Fig. 6).

    With the defaults the curvature peaks at a / (4 b^2) = 0.375 1/m at the two tips (turning
    radius 2.7 m at 0.24 m/s) and vanishes at the crossing (0.43 m/s); one loop lasts 2 pi / w.

    Attributes
    ----------
    a, b : float
        Half-width and half-height [m].
    omega : float
        Angular rate w [rad/s].
    time_offset : float
        [s].
    """

    a: float = 6.0
    b: float = 2.0
    omega: float = 0.06
    time_offset: float = 0.0

    def __post_init__(self):
        check_range(self, "a", low=0.0, low_open=True)
        check_range(self, "b", low=0.0, low_open=True)
        check_range(self, "omega", low=0.0, low_open=True)
        check_range(self, "time_offset")

    def position_expr(self, t):
        return ca.vertcat(self.a * ca.sin(self.omega * t), self.b * ca.sin(2 * self.omega * t))


@dataclass(frozen=True, kw_only=True)
class BoundaryCourse(Reference):
    """Closed rounded-rectangle patrol course at nearly constant speed (counter-clockwise).

    The course is the superellipse r(phi) = ((cos phi / a)^n + (sin phi / b)^n)^(-1/n) with an
    even n (analytic, hence C-infinity; n = 4 gives a buoy-marked rectangle with rounded
    corners), centred at ``centre``. The path angle phi(t) is an arc-length reparametrisation,
    phi(t) = Omega t + sum_k (c_k cos k Omega t + s_k sin k Omega t), Omega = 2 pi U / L,
    whose Fourier coefficients are fitted once to the exact inverse arc length; the speed then
    stays within a fraction of a percent of U and the reference stays analytic.

    Attributes
    ----------
    a, b : float
        Half-length and half-width of the course [m].
    n : int
        Superellipse exponent (even, >= 2).
    speed : float
        Cruising speed U [m/s].
    centre : tuple of 2 float
        [m].
    harmonics : int
        Fourier harmonics of the reparametrisation.
    time_offset : float
        [s]; the course starts (t + time_offset = 0) at the middle of its east side.
    """

    a: float = 6.0
    b: float = 3.5
    n: int = 4
    speed: float = 0.3
    centre: tuple[float, float] = (0.0, 0.0)
    harmonics: int = 24
    time_offset: float = 0.0

    def __post_init__(self):
        check_range(self, "a", low=0.0, low_open=True)
        check_range(self, "b", low=0.0, low_open=True)
        n = check_int(self, "n", low=2)
        if n % 2:
            raise ValueError(f"BoundaryCourse.n must be an even integer >= 2; got {n}")
        check_range(self, "speed", low=0.0, low_open=True)
        check_int(self, "harmonics", low=1, high=200)
        check_range(self, "time_offset")
        check_vector(self, "centre", size=2)

    def _curve(self, phi):
        """Course point at path angle phi (NumPy or CasADi)."""
        lib = ca if isinstance(phi, (ca.SX, ca.MX)) else np
        c, s = lib.cos(phi), lib.sin(phi)
        r = ((c / self.a) ** self.n + (s / self.b) ** self.n) ** (-1.0 / self.n)
        return r * c, r * s

    @cached_property
    def _reparam(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(perimeter L [m], cosine and sine coefficients of phi(s) - 2 pi s / L)."""
        m = 1 << 14
        phi = np.linspace(0.0, 2 * np.pi, m + 1)
        x, y = self._curve(phi)
        ds = np.hypot(np.diff(x), np.diff(y))
        s = np.concatenate([[0.0], np.cumsum(ds)])
        L = float(s[-1])
        s_uniform = np.linspace(0.0, L, m, endpoint=False)
        g = np.interp(s_uniform, s, phi) - 2 * np.pi * s_uniform / L
        G = np.fft.rfft(g) / m
        K = self.harmonics
        return L, 2 * G[1:K + 1].real, -2 * G[1:K + 1].imag

    @property
    def perimeter(self) -> float:
        """Course length [m]."""
        return self._reparam[0]

    @property
    def lap_time(self) -> float:
        """Time for one lap at the cruising speed [s]."""
        return self.perimeter / self.speed

    def position_expr(self, t):
        L, cc, ss = self._reparam
        Om = 2 * np.pi * self.speed / L
        phi = Om * t
        for k in range(len(cc)):
            phi = phi + cc[k] * ca.cos((k + 1) * Om * t) + ss[k] * ca.sin((k + 1) * Om * t)
        x, y = self._curve(phi)
        return ca.vertcat(self.centre[0] + x, self.centre[1] + y)

    def boundary_points(self, n: int = 400) -> np.ndarray:
        """Points on the course (n, 2) [m], for drawing."""
        phi = np.linspace(0.0, 2 * np.pi, n)
        x, y = self._curve(phi)
        return np.column_stack([self.centre[0] + x, self.centre[1] + y])


@dataclass(frozen=True, kw_only=True)
class ReversedPath(Reference):
    """Another reference traversed backwards: p_d(t) = base(-(t + time_offset)).

    The heading is again the tangent of the traversal (so it is turned by pi), and the
    derivatives come from AD as for every reference. A clockwise patrol of a
    :class:`BoundaryCourse` is ``ReversedPath(base=BoundaryCourse(...))``.

    Attributes
    ----------
    base : Reference
        The path (its own ``time_offset`` is ignored: shift with this one's).
    time_offset : float
        [s].
    """

    base: Reference
    time_offset: float = 0.0

    def __post_init__(self):
        if not isinstance(self.base, Reference):
            raise ValueError(f"ReversedPath.base must be a Reference; got {self.base!r}")
        check_range(self, "time_offset")

    def position_expr(self, t):
        return self.base.position_expr(-t)

    def boundary_points(self, n: int = 400) -> np.ndarray:
        """The base path's points (n, 2) [m], for drawing (if it has them)."""
        return self.base.boundary_points(n)
