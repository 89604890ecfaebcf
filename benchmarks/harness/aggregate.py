"""Aggregation of trial records, one definition for Table 5 and Table 4.

* means and sample standard deviations (n - 1) over the trials whose status is ``ok``; failed
  trials are counted in ``n_failed``, never averaged;
* ``ts`` over the ok trials that settled (``settled`` = 1); ``dmin`` over finite values;
* ``violation_pct``: percentage of ok trials with ``dmin < d_safe``;
* ``j_ch``, ``j_tau``: given a normalising row, the mean over trials of the ratio to its value
  on the same trial (paired normalisation, the article's "ASMC = 1.00"); raw otherwise;
* ``compute_ms_mean``: mean over trials of the per-trial mean controller time per call;
  ``compute_ms_p95``: mean of the per-trial 95th percentiles; ``compute_ms_max``: the largest
  call over all trials;
* paired differences with Wilcoxon signed-rank tests (McNemar's exact test for violations);
* :func:`summarize_tracking`, the columns that separate tracking from avoidance:
  ``e_rms_track`` and ``sat_pct`` (means over the ok trials; ``sat_pct`` also as the mean
  over trials, in %), and from the obstacle-free companion records, when given, ``ts_free``
  over the companion trials that settled and ``e_rms_free`` over the ok ones (NaN and
  ``n_companion`` = 0 without them).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

__all__ = ["PAIRED_METRICS", "TRACKING_STATS", "is_ok", "summarize", "summarize_tracking",
           "paired_values", "paired_tests", "plan_records"]

#: Metrics of the paired tests: (record key, label, unit).
PAIRED_METRICS = (
    ("e_rms", "e_RMS", "m"), ("e_max", "e_max", "m"), ("ts", "T_s", "s"),
    ("dmin", "d_min", "m"), ("violation", "violation", "pp"), ("j_ch", "J_ch", "N/s"),
    ("j_tau", "J_tau", "N^2 s"), ("compute_ms_mean", "time", "ms"),
)


def _vals(recs: list[dict], key: str) -> np.ndarray:
    return np.array([r["metrics"].get(key, math.nan) for r in recs], dtype=float)


def _mean(a: np.ndarray) -> float:
    return float(np.mean(a)) if a.size else math.nan


def _std(a: np.ndarray) -> float:
    return float(np.std(a, ddof=1)) if a.size > 1 else math.nan


def is_ok(rec: dict | None) -> bool:
    return rec is not None and rec.get("status") == "ok"


def summarize(recs: list[dict | None], norm: list[dict | None] | None = None) -> dict:
    """The table5.csv statistics of one controller (see the module docstring).

    Parameters
    ----------
    recs : list of dict
        The controller's records, one per trial index (None where missing).
    norm : list of dict, optional
        The normalising (ASMC) controller's records on the same trials: J_ch and J_tau become
        means of per-trial ratios.

    Returns
    -------
    dict
        Every CSV column but ``method``, plus ``n_ok``, ``n_settled``, ``n_dmin``, ``n_norm``.
    """
    ok = [r for r in recs if is_ok(r)]
    out: dict = {"n_trials": len(recs), "n_failed": len(recs) - len(ok), "n_ok": len(ok)}
    for key in ("e_rms", "e_max"):
        v = _vals(ok, key)
        out[f"{key}_mean"], out[f"{key}_std"] = _mean(v), _std(v)
    ts = _vals(ok, "ts")
    settled = _vals(ok, "settled")
    ts = ts[(settled == 1) & np.isfinite(ts)]
    out["ts_mean"], out["ts_std"], out["n_settled"] = _mean(ts), _std(ts), int(ts.size)
    dmin = _vals(ok, "dmin")
    dmin = dmin[np.isfinite(dmin)]
    out["dmin_mean"], out["dmin_std"], out["n_dmin"] = _mean(dmin), _std(dmin), int(dmin.size)
    viol = _vals(ok, "violation")
    out["violation_pct"] = 100.0 * _mean(viol) if viol.size else math.nan
    for key in ("j_ch", "j_tau"):
        if norm is None:
            out[key] = _mean(_vals(ok, key))
            out["n_norm"] = None
        else:
            pairs = [(r, n) for r, n in zip(recs, norm) if is_ok(r) and is_ok(n)]
            a, b = _vals([p[0] for p in pairs], key), _vals([p[1] for p in pairs], key)
            use = np.isfinite(a) & np.isfinite(b) & (b > 0)
            out[key] = _mean(a[use] / b[use])
            out["n_norm"] = int(use.sum())
    cm, cp, cx = _vals(ok, "compute_ms_mean"), _vals(ok, "compute_ms_p95"), _vals(ok, "compute_ms_max")
    out["compute_ms_mean"] = _mean(cm[np.isfinite(cm)])
    out["compute_ms_p95"] = _mean(cp[np.isfinite(cp)])
    out["compute_ms_max"] = float(np.max(cx[np.isfinite(cx)])) if np.isfinite(cx).any() else math.nan
    return out


#: The statistics :func:`summarize_tracking` adds to a row.
TRACKING_STATS = (
    "e_rms_track_mean", "e_rms_track_std", "sat_pct", "ts_free_mean", "ts_free_std",
    "n_settled_free", "e_rms_free_mean", "e_rms_free_std", "n_companion",
)


def summarize_tracking(recs: list[dict | None], companion: list[dict | None] | None = None) -> dict:
    """The tracking-versus-avoidance statistics of one controller (module docstring).

    Parameters
    ----------
    recs : list of dict
        The controller's records, one per trial index (None where missing).
    companion : list of dict, optional
        Its records on the obstacle-free companion of the same trials (``RunPlan.companion``).

    Returns
    -------
    dict
        The keys of :data:`TRACKING_STATS`.
    """
    ok = [r for r in recs if is_ok(r)]
    out: dict = {}
    v = _vals(ok, "e_rms_track")
    v = v[np.isfinite(v)]
    out["e_rms_track_mean"], out["e_rms_track_std"] = _mean(v), _std(v)
    sat = _vals(ok, "sat_pct")
    out["sat_pct"] = _mean(sat[np.isfinite(sat)])
    free = [r for r in (companion or []) if is_ok(r)]
    ts = _vals(free, "ts_free")
    ts = ts[(_vals(free, "settled_free") == 1) & np.isfinite(ts)]
    out["ts_free_mean"], out["ts_free_std"], out["n_settled_free"] = _mean(ts), _std(ts), int(ts.size)
    e = _vals(free, "e_rms_free")
    e = e[np.isfinite(e)]
    out["e_rms_free_mean"], out["e_rms_free_std"] = _mean(e), _std(e)
    out["n_companion"] = len(free)
    return out


def paired_values(a: list, b: list, key: str) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for ra, rb in zip(a, b):
        if not (is_ok(ra) and is_ok(rb)):
            continue
        if key == "ts" and not (ra["metrics"].get("settled") == 1 and rb["metrics"].get("settled") == 1):
            continue
        x, y = float(ra["metrics"].get(key, math.nan)), float(rb["metrics"].get(key, math.nan))
        if math.isfinite(x) and math.isfinite(y):
            xs.append(x)
            ys.append(y)
    return np.array(xs), np.array(ys)


def paired_tests(recs: list, ref: list) -> dict[str, dict]:
    """Paired differences ``recs - ref`` per metric, with a two-sided test.

    Wilcoxon signed-rank (``scipy.stats.wilcoxon``, zero differences dropped) for the
    continuous metrics; for the binary violation, McNemar's exact test (binomial test on the
    discordant pairs). ``T_s`` pairs only trials both settled.

    Returns
    -------
    dict
        ``metric -> {"diff": mean difference (percentage points for violation), "n": pairs,
        "p": p-value (NaN when undefined)}``.
    """
    from scipy import stats

    out = {}
    for key, _label, _unit in PAIRED_METRICS:
        x, y = paired_values(recs, ref, key)
        n = int(x.size)
        if n == 0:
            out[key] = {"diff": math.nan, "n": 0, "p": math.nan}
            continue
        d = x - y
        if key == "violation":
            b, c = int(np.sum(d > 0)), int(np.sum(d < 0))
            p = float(stats.binomtest(b, b + c, 0.5).pvalue) if b + c else 1.0
            out[key] = {"diff": 100.0 * float(d.mean()), "n": n, "p": p}
            continue
        if np.all(d == 0):
            p = 1.0
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                p = float(stats.wilcoxon(d).pvalue)
        out[key] = {"diff": float(d.mean()), "n": n, "p": p}
    return out


def plan_records(outcome, specs: list[ControllerSpec], trials: int) -> dict:
    """``spec key -> [record of trial 0, 1, ...]``."""
    return {s.key: [outcome.records.get((s.key, i)) for i in range(trials)] for s in specs}
