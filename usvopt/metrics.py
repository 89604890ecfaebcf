"""Table 5 metrics, each defined once (usvopt/README.md §6).

Per trial, with e(t) the Euclidean position error to the nominal (uncorrected) reference:

``e_rms``, ``e_max`` [m]
    RMS and maximum of e over the whole run.
``ts`` [s]
    Practical settling time: the first time after which e stays below the scenario's settling
    band until the first APF activation (telemetry key ``apf_active`` > 0) or the end of the run.
    NaN if e never settles in that window (``settled`` = 0).
``dmin`` [m]
    Minimum clearance (centre distance minus both radii) to any obstacle; NaN without obstacles.
``violation``
    1 if dmin < d_safe, else 0.  ``collision``: 1 if dmin < 0.
``j_ch`` [N/s]
    Chattering: total variation of the applied tau (sum of |tau_k+1 - tau_k| over the three
    channels) per second of run.
``j_tau`` [N^2 s]
    Control energy: integral of |tau|^2 dt of the applied tau.
``compute_ms_mean``, ``compute_ms_p95``, ``compute_ms_max`` [ms]
    Wall time per controller call.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "APF_ACTIVE_KEY", "evaluate", "rms_error", "max_error", "settling_time", "min_clearance",
    "chattering", "control_energy", "compute_stats", "first_activation", "METRIC_NAMES",
]

#: Telemetry key an avoidance layer sets > 0 while it corrects the reference.
APF_ACTIVE_KEY = "apf_active"

METRIC_NAMES = (
    "e_rms", "e_max", "ts", "settled", "dmin", "violation", "collision", "j_ch", "j_tau",
    "compute_ms_mean", "compute_ms_p95", "compute_ms_max",
)


def rms_error(e: np.ndarray) -> float:
    """Root mean square of the error samples [m]."""
    return float(np.sqrt(np.mean(np.square(e))))


def max_error(e: np.ndarray) -> float:
    """Maximum error [m]."""
    return float(np.max(e))


def settling_time(t: np.ndarray, e: np.ndarray, band: float, t_end: float | None = None) -> float:
    """First time after which e < band on all samples up to ``t_end`` (inclusive).

    Parameters
    ----------
    t, e : ndarray (n,)
        Time [s] and error [m].
    band : float
        [m].
    t_end : float, optional
        End of the window (first APF activation); the whole run when None.

    Returns
    -------
    float
        Settling time [s], or NaN if e is not below the band at the window's end.
    """
    t = np.asarray(t)
    e = np.asarray(e)
    win = t <= (t[-1] if t_end is None else t_end)
    tw, ew = t[win], e[win]
    if len(ew) == 0:
        return float("nan")
    outside = np.nonzero(ew >= band)[0]
    if len(outside) == 0:
        return float(tw[0])
    last = outside[-1]
    if last == len(ew) - 1:
        return float("nan")
    return float(tw[last + 1])


def min_clearance(p: np.ndarray, obs_p: np.ndarray, obs_radius: np.ndarray, usv_radius: float) -> float:
    """Minimum over time and obstacles of centre distance minus both radii [m].

    Parameters
    ----------
    p : ndarray (n, 2)
        USV positions.
    obs_p : ndarray (n_obs, n, 2)
        Obstacle positions on the same grid.
    obs_radius : ndarray (n_obs,)
    usv_radius : float
    """
    if len(obs_radius) == 0:
        return float("nan")
    d = np.hypot(obs_p[..., 0] - p[None, :, 0], obs_p[..., 1] - p[None, :, 1])
    return float(np.min(d - np.asarray(obs_radius)[:, None]) - usv_radius)


def chattering(tau: np.ndarray, duration: float) -> float:
    """Total variation of tau (n, 3), summed over channels, per second [N/s]."""
    if len(tau) < 2 or duration <= 0:
        return 0.0
    return float(np.abs(np.diff(tau, axis=0)).sum() / duration)


def control_energy(tau: np.ndarray, dt: float) -> float:
    """Integral of |tau|^2 over the run with tau held per step [N^2 s]."""
    return float(np.sum(np.square(tau)) * dt)


def compute_stats(compute_time: np.ndarray) -> dict[str, float]:
    """Mean, 95th percentile and maximum of the per-call times [ms]."""
    if len(compute_time) == 0:
        return {"compute_ms_mean": float("nan"), "compute_ms_p95": float("nan"),
                "compute_ms_max": float("nan")}
    ms = np.asarray(compute_time) * 1e3
    return {"compute_ms_mean": float(ms.mean()), "compute_ms_p95": float(np.percentile(ms, 95)),
            "compute_ms_max": float(ms.max())}


def first_activation(result) -> float | None:
    """Time of the first APF activation [s], or None."""
    act = result.telemetry.get(APF_ACTIVE_KEY)
    if act is None:
        return None
    idx = np.nonzero(np.nan_to_num(act) > 0)[0]
    return float(result.t_ctrl[idx[0]]) if len(idx) else None


def evaluate(result, scenario) -> dict[str, float]:
    """All Table 5 metrics of one run (see the module docstring).

    Parameters
    ----------
    result : SimResult
    scenario : Scenario
        Supplies the settling band, safety distance and USV radius.
    """
    e = result.position_error
    t = result.t
    ts = settling_time(t, e, scenario.settling_band, first_activation(result))
    dmin = min_clearance(result.x[:, :2], result.obstacles.p, result.obstacles.radius,
                         scenario.usv_radius)
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    out = {
        "e_rms": rms_error(e),
        "e_max": max_error(e),
        "ts": ts,
        "settled": float(np.isfinite(ts)),
        "dmin": dmin,
        "violation": float(np.isfinite(dmin) and dmin < scenario.d_safe),
        "collision": float(np.isfinite(dmin) and dmin < 0.0),
        "j_ch": chattering(result.tau, duration),
        "j_tau": control_energy(result.tau, result.dt),
    }
    out.update(compute_stats(result.compute_time))
    return out
