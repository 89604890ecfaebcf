"""Obstacle packing: which obstacles fill the OCP's K slots and their parameter columns."""

from __future__ import annotations

import numpy as np

from .problem import FAR_AWAY, OBS_SIZE

__all__ = ["select_obstacle_slots", "obstacle_parameters", "select_obstacles"]


def select_obstacle_slots(snapshot, path: np.ndarray, tk: np.ndarray, K: int,
                          previous: np.ndarray | None = None) -> np.ndarray:
    """Which obstacles fill the OCP's K obstacle slots: the K nearest to a predicted path.

    Nearness is the smallest predicted clearance over the horizon, each obstacle moving at
    its measured velocity. Without ``previous`` the slots are in order of nearness. With it,
    an obstacle that was in slot j and is still among the K nearest keeps slot j, and the
    newcomers fill the freed slots in order of nearness. The OCP is the same either way (its
    clearance constraints are a set); the warm start is not: the shifted multipliers and
    slacks of slot j belong to the obstacle that was in it, so a reordering hands one
    obstacle's active constraint to another's row.

    Parameters
    ----------
    snapshot : ObstacleSnapshot
    path : ndarray (N + 1, 2)
        Predicted USV positions (the shifted previous plan) [m].
    tk : ndarray (N + 1,)
        Prediction times [s].
    K : int
    previous : ndarray (K,) of int, optional
        The slots of the previous call (indices into a snapshot of the same obstacles).

    Returns
    -------
    ndarray (K,) of int
        Snapshot index in each slot, -1 for an empty (padded) slot.
    """
    n = len(snapshot)
    if n == 0 or K == 0:
        return np.full(K, -1, dtype=int)
    # Positions as complex numbers x + iy (views, no copies): one array operation per step
    # of the prediction instead of one per axis (this runs every control step).
    p = np.ascontiguousarray(snapshot.p, dtype=float).view(complex)  # (n, 1)
    v = np.ascontiguousarray(snapshot.v, dtype=float).view(complex)
    q = np.ascontiguousarray(path, dtype=float).view(complex)  # (N + 1, 1)
    d = v * tk
    d += p
    d -= q.T
    dist = np.abs(d).min(axis=1)
    dist -= snapshot.radius
    # K is a handful: plain lists beat np.isin's overhead here.
    near = np.argsort(dist, kind="stable")[:K].tolist()
    if previous is None:
        return np.array(near + [-1] * (K - len(near)), dtype=int)
    out = [i if i in near else -1 for i in previous.tolist()]
    new = iter([i for i in near if i not in out])
    return np.array([next(new, -1) if i < 0 else i for i in out], dtype=int)


def obstacle_parameters(snapshot, slots: np.ndarray, r_extra: float) -> np.ndarray:
    """The OCP's obstacle parameters (5, K) for given slots; empty slots far away, radius 0.

    Returns
    -------
    ndarray (5, K)
        Columns [p_x, p_y, v_x, v_y, r_req], r_req = radius + ``r_extra`` [m].
    """
    n = len(snapshot)
    m = np.empty((n + 1, OBS_SIZE))
    m[:n, 0:2] = snapshot.p
    m[:n, 2:4] = snapshot.v
    np.add(snapshot.radius, r_extra, out=m[:n, 4])
    m[n, 0:2] = FAR_AWAY
    m[n, 2:] = 0.0
    return m[slots].T  # an empty slot (-1) takes the padding row, the last


def select_obstacles(snapshot, path: np.ndarray, tk: np.ndarray, K: int,
                     r_extra: float) -> np.ndarray:
    """The K obstacles nearest to a predicted path, in order of nearness, as OCP parameters.

    :func:`select_obstacle_slots` then :func:`obstacle_parameters` (``r_extra``: d_safe +
    USV radius, added to each obstacle radius [m]).

    Returns
    -------
    ndarray (5, K)
        Columns [p_x, p_y, v_x, v_y, r_req].
    """
    return obstacle_parameters(
        snapshot, select_obstacle_slots(snapshot, path, tk, K), r_extra)
