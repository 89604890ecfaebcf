"""Angle wrapping: the one definition used by every module (NumPy and CasADi alike)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["wrap", "wrap_expr_exact"]


def wrap(a):
    """Wrap an angle to (-pi, pi] [rad].

    Works on floats and NumPy arrays (exact, -pi maps to pi) and on CasADi SX/MX/DM
    (as ``atan2(sin a, cos a)``, which is smooth, so AD through it is exact away from the cut).
    """
    if isinstance(a, float):  # the per-step scalar path: math on a float, no NumPy call overhead
        r = math.remainder(a, 2.0 * math.pi)
        return math.pi if r == -math.pi else r
    if isinstance(a, (ca.SX, ca.MX, ca.DM)):
        return ca.atan2(ca.sin(a), ca.cos(a))
    out = np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)
    return float(out) if np.ndim(out) == 0 else out


def wrap_expr_exact(a):
    """The float path of :func:`wrap` as a CasADi expression, bit for bit.

    ``r = fmod(a, 2 pi)`` is exact, and so is the correction by one period (Sterbenz: |r| lies
    within a factor 2 of 2 pi whenever it is applied), so the result is math.remainder's, -pi
    mapped to pi; the correction is ``r - 2 pi ([r > pi] - [r <= -pi])``, which keeps a zero's
    sign as remainder does. For symbolic graphs that must repeat a float computation (the
    simulator's closed-loop rollout); AD through it is that of a - 2 pi round(a / 2 pi).
    """
    period = 2.0 * math.pi
    r = ca.fmod(a, period)
    return r - period * ((r > math.pi) - (r <= -math.pi))
