"""What the table commands write: CSV columns and formatting, markdown cells, failure lists and
the provenance footer.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from .aggregate import TRACKING_STATS, is_ok

__all__ = ["DATA", "CSV_COLUMNS", "TRACKING_COLUMNS", "TIMING_COLUMNS", "write_csv", "pm", "num", "ranges",
           "failures_md", "footer_md"]

#: The article's tables (``benchmarks/data/``).
DATA = Path(__file__).resolve().parents[1] / "data"

#: Columns of table5.csv, in order.
CSV_COLUMNS = (
    "method", "n_trials", "n_failed", "e_rms_mean", "e_rms_std", "e_max_mean", "e_max_std",
    "ts_mean", "ts_std", "dmin_mean", "dmin_std", "violation_pct", "j_ch", "j_tau",
    "compute_ms_mean", "compute_ms_p95", "compute_ms_max",
)
#: Columns that separate tracking from avoidance (Table 5 appends them to :data:`CSV_COLUMNS`;
#: :func:`benchmarks.harness.aggregate.summarize_tracking` computes them): the error to the
#: tracker's own reference, the saturated share, and the obstacle-free companion's T_s and
#: e_RMS (NaN, with ``n_companion`` 0, when the run had no companion).
TRACKING_COLUMNS = TRACKING_STATS


#: Wall-clock columns: they differ between runs of the same seed.
TIMING_COLUMNS = ("compute_ms_mean", "compute_ms_p95", "compute_ms_max")


def _fmt_csv(v) -> str:
    if v is None:
        return "nan"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    if isinstance(v, str):
        return v
    v = float(v)
    return "nan" if not math.isfinite(v) else f"{v:.6g}"


def write_csv(path: Path, rows: list[dict], columns=CSV_COLUMNS) -> None:
    """Rows (dicts with ``columns``) to CSV, numbers with 6 significant digits."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_fmt_csv(row.get(c)) for c in columns])
    Path(path).write_text(buf.getvalue(), encoding="utf-8")


def pm(m: float, s: float, nd: int) -> str:
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.{nd}f} ± {s:.{nd}f}" if math.isfinite(s) else f"{m:.{nd}f}"


def num(v: float, nd: int) -> str:
    return f"{v:.{nd}f}" if v is not None and math.isfinite(v) else "n/a"


def ranges(idx: list[int]) -> str:
    idx = sorted(idx)
    parts, start, prev = [], None, None
    for i in idx:
        if start is None:
            start = prev = i
        elif i == prev + 1:
            prev = i
        else:
            parts.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = i
    if start is not None:
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
    return ", ".join(parts)


def failures_md(rows: list[tuple[str, list]]) -> list[str]:
    """Markdown lines listing failed trials, grouped by method and reason."""
    lines = []
    for label, recs in rows:
        groups: dict[str, list[int]] = {}
        for r in recs:
            if r is not None and not is_ok(r):
                groups.setdefault(r["status"], []).append(int(r["index"]))
        for status, idx in groups.items():
            lines.append(f"| {label} | {ranges(idx)} ({len(idx)}) | {status.replace('|', '/')} |")
    if not lines:
        return ["No trial failed."]
    return ["| Method | Trials (count) | Status |", "|---|---|---|", *lines]


def footer_md(config: dict, records: list[dict]) -> list[str]:
    """Provenance footer: scenario, seed, trials, machine, versions, code revision."""
    sc = config["scenario"]
    prov = config["provenance"]
    m = prov["machine"]
    pk = ", ".join(f"{k} {v}" for k, v in prov["packages"].items() if v)
    git = prov["git"]
    revs: dict[str, int] = {}
    cpus: dict[str, int] = {}
    for r in records:
        revs[str(r.get("git"))] = revs.get(str(r.get("git")), 0) + 1
        cpus[str(r.get("cpu"))] = cpus.get(str(r.get("cpu")), 0) + 1
    over = json.dumps(sc["overrides"]) if sc["overrides"] else "none"
    lines = [
        "---",
        f"- Scenario: `{sc['id']}` version {sc['version']}, fingerprint `{sc['fingerprint']}`, "
        f"overrides {over}; seed {config['seed']} (trial i = `SeedSequence({config['seed']}).spawn(n)[i]`), "
        f"{config['trials']} trials per row.",
        f"- Command: `{prov['command']}`",
        f"- Code: revision `{git.get('revision')}`" + (" (with uncommitted changes)" if git.get("dirty") else "")
        + (f" on branch `{git['branch']}`" if git.get("branch") else "") + "; trials from revisions "
        + ", ".join(f"`{k}` ({v})" for k, v in sorted(revs.items())) + ".",
        f"- Machine: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable), {m['python']}, {m['os']}"
        + (f"; trials on Dask cluster `{config['executor']}`" if config.get("executor") else
           f"; {_workers(config)} worker process(es)") + "; trials ran on "
        + ", ".join(f"{k} ({v})" for k, v in sorted(cpus.items())) + ".",
        f"- Packages: {pk}.",
    ]
    return lines


def _workers(config: dict) -> int:
    # The worker processes this session started (never more than its trials); the requested
    # --jobs when it ran none (every trial reused).
    return int(config.get("workers") or config["jobs"])
