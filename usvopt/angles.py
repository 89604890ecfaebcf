"""Angle wrapping: the one definition used by every module (NumPy and CasADi alike)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["wrap"]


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
