"""Static and moving obstacles (buoys, floating barriers, support boats), each a disc.

An obstacle specification is a frozen dataclass; :func:`trajectories` turns a list of them
into arrays on the simulation time grid (:class:`ObstacleTrajectories`), from which the
simulator takes the per-step snapshot a controller sees (:class:`ObstacleSnapshot`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .validation import check_bool, check_instance, check_range, check_vector

__all__ = [
    "StaticObstacle", "MovingObstacle", "ObstacleTrajectories", "ObstacleSnapshot", "trajectories",
]


def _point(obj, name, value) -> tuple[float, float]:
    try:
        arr = check_vector(type(obj).__name__, name, value, size=2)
    except ValueError:
        raise ValueError(f"{type(obj).__name__}.{name} must be 2 finite numbers [m]; "
                         f"got {value!r} ({type(value).__name__})") from None
    return (float(arr[0]), float(arr[1]))


@dataclass(frozen=True, kw_only=True)
class StaticObstacle:
    """A fixed disc (anchored buoy, floating barrier segment, temporary marker).

    Attributes
    ----------
    position : tuple of 2 float
        Centre in NED [m].
    radius : float
        [m].
    kind : str
        Label for plots and tables.
    """

    position: tuple[float, float]
    radius: float = 0.2
    kind: str = "buoy"

    def __post_init__(self):
        object.__setattr__(self, "position", _point(self, "position", self.position))
        check_range(self, "radius", low=0.0, low_open=True)
        check_instance(self, "kind", str)

    def path(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (n, 2) on the grid t [s]."""
        p = np.broadcast_to(np.asarray(self.position), (len(t), 2)).copy()
        return p, np.zeros_like(p)


@dataclass(frozen=True, kw_only=True)
class MovingObstacle:
    """A disc moving along waypoints at constant speed (instructor boat, support vessel).

    It waits at the first waypoint until ``t_start``, then moves along the polyline at
    ``speed``; at the end it stops, or (``loop``) returns to the first waypoint and repeats.
    Two waypoints give a constant-velocity crossing.

    Attributes
    ----------
    waypoints : tuple of (x, y)
        At least two, [m].
    speed : float
        [m/s].
    radius : float
        [m].
    t_start : float
        [s].
    loop : bool
    kind : str
    """

    waypoints: tuple[tuple[float, float], ...]
    speed: float = 0.2
    radius: float = 0.4
    t_start: float = 0.0
    loop: bool = False
    kind: str = "support-boat"

    def __post_init__(self):
        if not isinstance(self.waypoints, (list, tuple, np.ndarray)) or len(self.waypoints) < 2:
            raise ValueError(
                f"MovingObstacle.waypoints must hold at least 2 points (x, y) [m]; "
                f"got {self.waypoints!r}"
            )
        wps = tuple(_point(self, f"waypoints[{i}]", w) for i, w in enumerate(self.waypoints))
        object.__setattr__(self, "waypoints", wps)
        check_range(self, "speed", low=0.0, low_open=True)
        check_range(self, "radius", low=0.0, low_open=True)
        check_range(self, "t_start", low=0.0)
        check_bool(self, "loop")
        check_instance(self, "kind", str)

    def path(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (n, 2) on the grid t [s]."""
        wp = np.asarray(self.waypoints)
        if self.loop:
            wp = np.vstack([wp, wp[:1]])
        seg = np.diff(wp, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        total = cum[-1]
        s = np.maximum(t - self.t_start, 0.0) * self.speed
        moving = t >= self.t_start
        if self.loop and total > 0:
            s = np.mod(s, total)
        else:
            moving &= s < total
            s = np.minimum(s, total)
        p = np.column_stack([np.interp(s, cum, wp[:, 0]), np.interp(s, cum, wp[:, 1])])
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        unit = seg / np.where(seg_len > 0, seg_len, 1.0)[:, None]
        v = unit[k] * self.speed * moving[:, None]
        return p, v


@dataclass(frozen=True)
class ObstacleSnapshot:
    """Obstacles as a controller measures them at one instant.

    Attributes
    ----------
    p : ndarray (n, 2)
        Centres [m].
    v : ndarray (n, 2)
        Velocities [m/s].
    radius : ndarray (n,)
        [m].
    """

    p: np.ndarray
    v: np.ndarray
    radius: np.ndarray

    def __len__(self) -> int:
        return len(self.radius)


@dataclass(frozen=True)
class ObstacleTrajectories:
    """Obstacle states on a time grid.

    Attributes
    ----------
    p, v : ndarray (n_obs, n_t, 2)
        Positions [m] and velocities [m/s].
    radius : ndarray (n_obs,)
        [m].
    kind : tuple of str
    moving : ndarray of bool (n_obs,)
    """

    p: np.ndarray
    v: np.ndarray
    radius: np.ndarray
    kind: tuple[str, ...]
    moving: np.ndarray

    def __len__(self) -> int:
        return len(self.radius)

    def snapshot(self, k: int) -> ObstacleSnapshot:
        """The state at grid index k (read-only views when :meth:`frozen`, else copies)."""
        if self.p.flags.writeable:
            return ObstacleSnapshot(self.p[:, k].copy(), self.v[:, k].copy(), self.radius.copy())
        return ObstacleSnapshot(self.p[:, k], self.v[:, k], self.radius)

    def frozen(self) -> "ObstacleTrajectories":
        """A read-only copy, whose snapshots are cheap views that no controller can modify."""
        arrs = [np.array(a) for a in (self.p, self.v, self.radius, self.moving)]
        for a in arrs:
            a.flags.writeable = False
        return ObstacleTrajectories(arrs[0], arrs[1], arrs[2], self.kind, arrs[3])

    def truncated(self, n_t: int) -> "ObstacleTrajectories":
        """The first n_t grid points."""
        return ObstacleTrajectories(self.p[:, :n_t], self.v[:, :n_t], self.radius, self.kind,
                                    self.moving)


def trajectories(obstacles, t: np.ndarray) -> ObstacleTrajectories:
    """Evaluate obstacle specifications on the time grid t [s]."""
    obstacles = list(obstacles)
    n = len(t)
    P = np.zeros((len(obstacles), n, 2))
    V = np.zeros((len(obstacles), n, 2))
    for i, ob in enumerate(obstacles):
        P[i], V[i] = ob.path(t)
    return ObstacleTrajectories(
        P, V,
        np.array([ob.radius for ob in obstacles], dtype=float),
        tuple(ob.kind for ob in obstacles),
        np.array([isinstance(ob, MovingObstacle) for ob in obstacles], dtype=bool),
    )
