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
``e_rms_track`` [m]
    RMS of the position error to the reference the tracker was actually given: the nominal
    reference plus the avoidance layer's correction (telemetry ``apf_delta_x``,
    ``apf_delta_y``, :data:`CORRECTION_KEYS`, reported by :class:`usvopt.apf.APFLayer` at every
    controller call and held until the next call, as the tracker's command is) for the layered
    rows; the nominal reference for rows without a layer, where it equals ``e_rms``. It
    separates tracking from the avoidance detours that ``e_rms`` also counts.
``sat_pct`` [%]
    Share of base steps on which any applied force channel sits at the scenario's limit
    (``|tau_i| >= tau_max_i``, :attr:`usvopt.scenarios.Scenario.tau_max`); 0 when the scenario
    does not saturate.

On a trial's obstacle-free companion (:func:`usvopt.scenarios.companion_trial`: the same draw
minus obstacles), :func:`evaluate_free` gives

``ts_free`` [s], ``settled_free``
    T_s over the whole run, without the APF-activation window (no obstacle, no censoring).
``e_rms_free`` [m]
    ``e_rms`` of the companion run: the tracking error when there is nothing to avoid.
"""

from __future__ import annotations

import numpy as np

from .validation import is_real

__all__ = [
    "APF_ACTIVE_KEY", "evaluate", "rms_error", "max_error", "settling_time", "min_clearance",
    "chattering", "control_energy", "compute_stats", "first_activation", "METRIC_NAMES",
    "CORRECTION_KEYS", "FREE_METRIC_NAMES", "tracked_reference_error", "saturated_share",
    "evaluate_free",
]

#: Telemetry key an avoidance layer sets > 0 while it corrects the reference.
APF_ACTIVE_KEY = "apf_active"

METRIC_NAMES = (
    "e_rms", "e_max", "ts", "settled", "dmin", "violation", "collision", "j_ch", "j_tau",
    "compute_ms_mean", "compute_ms_p95", "compute_ms_max", "e_rms_track", "sat_pct",
)

#: Telemetry keys of the avoidance layer's position correction of the reference [m]
#: (:meth:`usvopt.apf.APFLayer.step`: the corrected reference is eta_d + delta).
CORRECTION_KEYS = ("apf_delta_x", "apf_delta_y")

#: Metrics of an obstacle-free companion run (:func:`evaluate_free`).
FREE_METRIC_NAMES = ("ts_free", "settled_free", "e_rms_free")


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


def tracked_reference_error(t: np.ndarray, p: np.ndarray, p_d: np.ndarray,
                            t_ctrl: np.ndarray | None = None, delta: np.ndarray | None = None
                            ) -> np.ndarray:
    """Position error to the reference the tracker was given, on the base grid [m].

    Parameters
    ----------
    t : ndarray (n,)
        Base grid [s].
    p, p_d : ndarray (n, 2)
        True position and nominal reference position [m].
    t_ctrl : ndarray (m,), optional
        Controller call times [s] (on the grid).
    delta : ndarray (m, 2), optional
        The correction added to the nominal reference at each call [m] (NaN counts as 0). It
        holds from a call to the next; before the first call it is 0. None: no correction.

    Returns
    -------
    ndarray (n,)
        |p - (p_d + delta held)|.
    """
    p = np.asarray(p, dtype=float)
    ref = np.array(p_d, dtype=float)
    if delta is not None and t_ctrl is not None and len(t_ctrl):
        d = np.nan_to_num(np.asarray(delta, dtype=float).reshape(-1, 2))
        # The call in force at t_i is the last with t_ctrl <= t_i (within rounding of the grid).
        j = np.searchsorted(np.asarray(t_ctrl, dtype=float), np.asarray(t) + 1e-9, side="right") - 1
        on = j >= 0
        ref[on] += d[j[on]]
    return np.hypot(p[:, 0] - ref[:, 0], p[:, 1] - ref[:, 1])


def saturated_share(tau: np.ndarray, tau_max: np.ndarray, *, rtol: float = 1e-9) -> float:
    """Percentage of steps on which any channel of the applied tau is at its limit [%].

    Parameters
    ----------
    tau : ndarray (n, 3)
        Applied force and moment per step [N, N, N m].
    tau_max : ndarray (3,)
        Limits (inf: that channel never saturates).
    rtol : float
        Relative tolerance of "at the limit" (the plant clips exactly to the limit).
    """
    tau = np.asarray(tau, dtype=float).reshape(-1, 3)
    lim = np.asarray(tau_max, dtype=float)
    if len(tau) == 0 or not np.isfinite(lim).any():
        return 0.0
    at = np.abs(tau) >= lim * (1 - rtol)
    return float(100.0 * np.mean(at.any(axis=1)))


def first_activation(result) -> float | None:
    """Time of the first APF activation [s], or None."""
    act = result.telemetry.get(APF_ACTIVE_KEY)
    if act is None:
        return None
    idx = np.nonzero(np.nan_to_num(act) > 0)[0]
    return float(result.t_ctrl[idx[0]]) if len(idx) else None


def _check_run(result, scenario) -> None:
    """Refuse a run that has no step, or that was not run on ``scenario``.

    The run must carry the scenario's id and base period, lie on its time grid (the whole grid
    when it completed) and follow its reference: a run of another scenario, or of the same id
    with another duration, dt or reference, would be scored against the wrong band, safety
    distance or radius.
    """
    from .scenarios import Scenario
    from .simulate import SimResult

    if not isinstance(result, SimResult):
        raise ValueError(f"metrics.evaluate: result must be a SimResult; got {type(result).__name__}")
    if not isinstance(scenario, Scenario):
        raise ValueError(f"metrics.evaluate: scenario must be a Scenario; got {type(scenario).__name__}")
    where = f"metrics.evaluate: the run (scenario {result.scenario_id!r}, status {result.status!r})"
    if result.scenario_id != scenario.id:
        raise ValueError(f"{where} is not of the scenario given, {scenario.id!r}")
    if not is_real(result.dt) or abs(float(result.dt) - scenario.dt) > 1e-12 * max(1.0, scenario.dt):
        raise ValueError(f"{where} has dt = {result.dt!r} s; the scenario given has dt = {scenario.dt:g} s")
    n = len(result.t)
    if n < 2 or len(result.tau) < 1:
        raise ValueError(f"{where} has no completed step: its metrics are undefined")
    if n > scenario.n_steps + 1 or (result.ok and n != scenario.n_steps + 1):
        raise ValueError(f"{where} has {n - 1} steps; the scenario given has {scenario.n_steps} "
                         f"(duration {scenario.duration:g} s)")
    if not np.array_equal(np.asarray(result.t), scenario.t[:n]):
        raise ValueError(f"{where} is not on the time grid of the scenario given")
    if not np.allclose(result.eta_d, scenario.ref.eta[:n], rtol=0.0, atol=1e-9):
        raise ValueError(f"{where} follows another reference than the scenario given")


def evaluate(result, scenario) -> dict[str, float]:
    """All Table 5 metrics of one run (see the module docstring).

    Parameters
    ----------
    result : SimResult
    scenario : Scenario
        The scenario the run was simulated on; supplies the settling band, safety distance and
        USV radius.

    Raises
    ------
    ValueError
        The run has no completed step (it failed at step 0), or it was not run on ``scenario``
        (another id, dt, duration, time grid or reference).
    """
    _check_run(result, scenario)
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
    out.update(_tracking_metrics(result, scenario))
    return out


def _tracking_metrics(result, scenario) -> dict[str, float]:
    """``e_rms_track`` and ``sat_pct`` of a checked run (module docstring)."""
    tel = result.telemetry
    delta = None
    if all(k in tel for k in CORRECTION_KEYS):
        delta = np.column_stack([np.asarray(tel[k], dtype=float) for k in CORRECTION_KEYS])
    e_track = tracked_reference_error(result.t, result.x[:, :2], result.eta_d[:, :2],
                                      result.t_ctrl, delta)
    return {"e_rms_track": rms_error(e_track),
            "sat_pct": saturated_share(result.tau, scenario.tau_max)}


def evaluate_free(result, scenario) -> dict[str, float]:
    """The metrics of an obstacle-free companion run: ``ts_free``, ``settled_free``,
    ``e_rms_free`` (module docstring).

    Raises
    ------
    ValueError
        As :func:`evaluate`, or ``scenario`` has obstacles (a companion has none, so its T_s
        needs no activation window).
    """
    _check_run(result, scenario)
    if scenario.obstacles is not None and (scenario.obstacles.static or scenario.obstacles.moving):
        raise ValueError(f"metrics.evaluate_free: scenario {scenario.id!r} has obstacles; give "
                         "the obstacle-free companion (usvopt.scenarios.obstacle_free)")
    e = result.position_error
    ts = settling_time(result.t, e, scenario.settling_band)
    return {"ts_free": ts, "settled_free": float(np.isfinite(ts)), "e_rms_free": rms_error(e)}
