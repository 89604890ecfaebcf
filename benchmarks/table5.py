"""Table 5 of Xie, Liu & Li (Drones 2026, 10(6):441), measured: paired Monte Carlo trials.

    python -m benchmarks.table5 [--controllers NAMES] [--params NAME=JSON] [--trials N]
                                [--seed S] [--scenario ID] [--jobs J] [--out DIR] [--quick]
                                [--executor tcp://host:port]

Every controller runs the same trials (trial i is ``scenario.draw(seed, i)``) through
:mod:`benchmarks.harness.runner`; the outputs in DIR are ``trials.jsonl`` (one record per trial,
appended as it finishes: a rerun resumes), ``table5.csv``, ``table5.md`` (our table beside the
article's, paired differences with Wilcoxon signed-rank tests), ``table5.png`` (per-trial
distributions) and ``config.json`` (command line, code revision, versions, machine, every
controller's parameters, the scenario definition).

Aggregation (one definition, shared with Table 4):

* means and sample standard deviations (n - 1) over the trials whose status is ``ok``; failed
  trials are counted in ``n_failed`` and listed in ``table5.md``, never averaged;
* ``ts`` over the ok trials that settled (``settled`` = 1); ``dmin`` over finite values;
* ``violation_pct``: percentage of ok trials with ``dmin < d_safe``;
* ``j_ch``, ``j_tau``: when the ASMC row is in the run, the mean over trials of the ratio to
  ASMC's value on the same trial (paired normalisation, the article's "ASMC = 1.00"); raw
  [N/s], [N^2 s] otherwise;
* ``compute_ms_mean``: mean over trials of the per-trial mean controller time per call;
  ``compute_ms_p95``: mean of the per-trial 95th percentiles; ``compute_ms_max``: the largest
  call over all trials. Wall-clock: these three differ between runs, everything else is
  bit-for-bit reproducible from the seed.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from .harness import provenance, runner
from .harness.runner import ControllerSpec, RunPlan, UsageError
from .harness.seeds import EVAL_SEED

__all__ = [
    "main", "build_parser", "CSV_COLUMNS", "TIMING_COLUMNS", "summarize", "write_csv",
    "paper_table", "paired_tests", "OneLineParser", "parse_params", "QUICK_OVERRIDES",
    "ASMC_NAMES", "PAIRED_REFERENCE",
]

MODULE = "benchmarks.table5"
DATA = Path(__file__).resolve().parent / "data"

#: Columns of table5.csv, in order.
CSV_COLUMNS = (
    "method", "n_trials", "n_failed", "e_rms_mean", "e_rms_std", "e_max_mean", "e_max_std",
    "ts_mean", "ts_std", "dmin_mean", "dmin_std", "violation_pct", "j_ch", "j_tau",
    "compute_ms_mean", "compute_ms_p95", "compute_ms_max",
)
#: Wall-clock columns: they differ between runs of the same seed.
TIMING_COLUMNS = ("compute_ms_mean", "compute_ms_p95", "compute_ms_max")

#: The scenario change ``--quick`` makes (30 s instead of the full course).
QUICK_OVERRIDES = {"duration": 30.0}
QUICK_TRIALS = 3
DEFAULT_TRIALS = 100
DEFAULT_SCENARIO = "sports-boundary-v1"
DEFAULT_OUT = "results/table5"
#: The normalising row for J_ch and J_tau, by registry name, first present wins.
ASMC_NAMES = ("asmc-apf", "asmc")
#: The row paired differences are taken against.
PAIRED_REFERENCE = "aptsmc-apf"

#: Metrics of the paired tests: (record key, label, unit).
PAIRED_METRICS = (
    ("e_rms", "e_RMS", "m"), ("e_max", "e_max", "m"), ("ts", "T_s", "s"),
    ("dmin", "d_min", "m"), ("violation", "violation", "pp"), ("j_ch", "J_ch", "N/s"),
    ("j_tau", "J_tau", "N^2 s"), ("compute_ms_mean", "time", "ms"),
)


# ---------------------------------------------------------------------- command line
class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr and exit status 2."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer; got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1; got {v}")
    return v


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer; got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0; got {v}")
    return v


def add_common_arguments(p: argparse.ArgumentParser, *, out: str, trials: int) -> None:
    """Options shared by Table 5 and Table 4."""
    p.add_argument("--trials", type=_positive_int, default=None,
                   help=f"Monte Carlo trials per controller (default {trials}; "
                        f"{QUICK_TRIALS} with --quick)")
    p.add_argument("--seed", type=_nonneg_int, default=EVAL_SEED,
                   help=f"root seed; trial i is SeedSequence(seed).spawn(n)[i] (default {EVAL_SEED})")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"scenario id (default {DEFAULT_SCENARIO})")
    p.add_argument("--jobs", type=_positive_int, default=None,
                   help="worker processes (default: the CPUs available)")
    p.add_argument("--out", default=None,
                   help=f"output directory (default {out}; with --quick out/{Path(out).name}-quick, "
                        "a git-ignored scratch folder, so a quick look never overwrites results/)")
    p.add_argument("--quick", action="store_true",
                   help=f"scenario shortened to {QUICK_OVERRIDES['duration']:g} s and "
                        f"{QUICK_TRIALS} trials unless --trials is given")
    p.add_argument("--executor", default=None, metavar="ADDRESS",
                   help="run the trials on a Dask cluster, e.g. tcp://scheduler:8786 "
                        "(needs usvopt[distributed]; --jobs is then ignored)")


def out_dir(args, default: str) -> str:
    """``--out``, or its default: ``default`` for a full run, ``out/<name>-quick`` for --quick."""
    if args.out is not None:
        return args.out
    return f"out/{Path(default).name}-quick" if args.quick else default


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m benchmarks.table5`` parser."""
    p = OneLineParser(prog="python -m benchmarks.table5",
                      description="Table 5 of Xie, Liu & Li (2026), measured over paired "
                                  "Monte Carlo trials.")
    p.add_argument("--controllers", default=None,
                   help="comma-separated registered names and/or module:Class plug-ins "
                        "(default: every registered Table 5 controller, in the article's order)")
    p.add_argument("--params", action="append", default=[], metavar="NAME=JSON",
                   help='parameters of one controller as a JSON object, e.g. '
                        '--params \'ctpd={"omega_n": [1, 1, 1.2]}\' (repeatable)')
    add_common_arguments(p, out=DEFAULT_OUT, trials=DEFAULT_TRIALS)
    return p


def parse_params(items: list[str]) -> dict[str, dict]:
    """``["NAME=JSON", ...]`` -> ``{NAME: dict}``.

    Raises
    ------
    UsageError
    """
    out: dict[str, dict] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise UsageError(f"--params takes NAME=JSON; got {item!r}")
        try:
            val = json.loads(text)
        except ValueError as exc:
            raise UsageError(f"--params {name}: invalid JSON ({exc})") from None
        if not isinstance(val, dict):
            raise UsageError(f"--params {name}: must be a JSON object; got {text!r}")
        if name in out:
            raise UsageError(f"--params given twice for {name}")
        out[name] = val
    return out


def resolve_plan(args, default_trials: int) -> tuple[RunPlan, object]:
    """The run plan and scenario of the common options (``--scenario --quick --trials --seed``).

    Raises
    ------
    UsageError
    """
    from usvopt import scenarios

    if args.scenario not in scenarios.ids():
        raise UsageError(f"unknown scenario {args.scenario!r}; valid ids: {', '.join(scenarios.ids())}")
    overrides = dict(QUICK_OVERRIDES) if args.quick else {}
    trials = args.trials if args.trials is not None else (QUICK_TRIALS if args.quick else default_trials)
    plan = RunPlan(scenario_id=args.scenario, overrides=overrides, seed=int(args.seed),
                   trials=int(trials))
    try:
        sc = plan.scenario()
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.executor is not None and "://" not in args.executor:
        raise UsageError(f"--executor takes a Dask scheduler address such as tcp://host:8786; "
                         f"got {args.executor!r}")
    return plan, sc


def default_controllers() -> tuple[list[str], str | None]:
    """Registered Table 5 controllers; every registered one (with a note) if none is yet."""
    import controllers

    names = controllers.table5_names()
    if names:
        return names, None
    names = controllers.names()
    return names, ("no Table 5 controller is registered yet; running every registered "
                   f"controller: {', '.join(names)}")


# ---------------------------------------------------------------------- aggregation
def _vals(recs: list[dict], key: str) -> np.ndarray:
    return np.array([r["metrics"].get(key, math.nan) for r in recs], dtype=float)


def _mean(a: np.ndarray) -> float:
    return float(np.mean(a)) if a.size else math.nan


def _std(a: np.ndarray) -> float:
    return float(np.std(a, ddof=1)) if a.size > 1 else math.nan


def _ok(rec: dict | None) -> bool:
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
    ok = [r for r in recs if _ok(r)]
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
            pairs = [(r, n) for r, n in zip(recs, norm) if _ok(r) and _ok(n)]
            a, b = _vals([p[0] for p in pairs], key), _vals([p[1] for p in pairs], key)
            use = np.isfinite(a) & np.isfinite(b) & (b > 0)
            out[key] = _mean(a[use] / b[use])
            out["n_norm"] = int(use.sum())
    cm, cp, cx = _vals(ok, "compute_ms_mean"), _vals(ok, "compute_ms_p95"), _vals(ok, "compute_ms_max")
    out["compute_ms_mean"] = _mean(cm[np.isfinite(cm)])
    out["compute_ms_p95"] = _mean(cp[np.isfinite(cp)])
    out["compute_ms_max"] = float(np.max(cx[np.isfinite(cx)])) if np.isfinite(cx).any() else math.nan
    return out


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


def paper_table() -> dict[str, dict]:
    """The article's Table 5 (``benchmarks/data/paper_table5.csv``): method -> values."""
    with open(DATA / "paper_table5.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return {r["method"]: {k: float(v) for k, v in r.items() if k != "method"} for r in rows}


# ---------------------------------------------------------------------- paired tests
def _paired_values(a: list, b: list, key: str) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for ra, rb in zip(a, b):
        if not (_ok(ra) and _ok(rb)):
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
        x, y = _paired_values(recs, ref, key)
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


# ---------------------------------------------------------------------- markdown
def _pm(m: float, s: float, nd: int) -> str:
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.{nd}f} ± {s:.{nd}f}" if math.isfinite(s) else f"{m:.{nd}f}"


def _num(v: float, nd: int) -> str:
    return f"{v:.{nd}f}" if v is not None and math.isfinite(v) else "n/a"


def _ranges(idx: list[int]) -> str:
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
            if r is not None and not _ok(r):
                groups.setdefault(r["status"], []).append(int(r["index"]))
        for status, idx in groups.items():
            lines.append(f"| {label} | {_ranges(idx)} ({len(idx)}) | {status.replace('|', '/')} |")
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
           f"; {config['jobs']} worker process(es)") + "; trials ran on "
        + ", ".join(f"{k} ({v})" for k, v in sorted(cpus.items())) + ".",
        f"- Packages: {pk}.",
    ]
    return lines


def table5_md(config: dict, specs: list[ControllerSpec], recs: dict, stats: dict,
              norm_label: str | None, paired: dict | None, ref: ControllerSpec, ref_note: str,
              dt: float) -> str:
    """The markdown report."""
    paper = paper_table()
    n = config["trials"]
    L = [f"# Table 5, measured: `{config['scenario']['id']}`, seed {config['seed']}, {n} trials per controller",
         ""]
    L.append("Our values (mean ± sample standard deviation over the trials that completed) on "
             "each method's first line; where the method is in the article, its Table 5 "
             "values (Xie, Liu & Li, Drones 2026, 10(6):441, 100 trials) in italics below.")
    L.append("")
    if norm_label:
        jh = ("J_ch (÷ ASMC)", "J_tau (÷ ASMC)")
        jnote = (f"J_ch and J_tau are normalised by {norm_label} on the same trial and averaged "
                 f"over the trials where both completed (paired normalisation; {norm_label} = 1.00).")
    else:
        jh = ("J_ch [N/s]", "J_tau [N² s]")
        jnote = ("J_ch and J_tau are raw (ASMC is not in this run, so they cannot be normalised "
                 "as in the article, whose values are ÷ ASMC): compare the article's columns "
                 "only in ratio.")
    L.append(f"| Method | e_RMS [m] | e_max [m] | T_s [s] | settled | d_min [m] | Safety violation [%] "
             f"| {jh[0]} | {jh[1]} | Computation time [ms] | control period [ms] | failed |")
    L.append("|---" * 12 + "|")
    for s in specs:
        st = stats[s.key]
        period = (f"{s.period_steps * dt * 1e3:g}" if s.period_steps else "n/a")
        jd = 2 if norm_label else 3
        L.append(
            f"| {s.label} | {_pm(st['e_rms_mean'], st['e_rms_std'], 3)} | "
            f"{_pm(st['e_max_mean'], st['e_max_std'], 3)} | {_pm(st['ts_mean'], st['ts_std'], 2)} | "
            f"{st['n_settled']}/{st['n_ok']} | {_pm(st['dmin_mean'], st['dmin_std'], 2)} | "
            f"{_num(st['violation_pct'], 0)} | {_num(st['j_ch'], jd)} | {_num(st['j_tau'], jd)} | "
            f"{_num(st['compute_ms_mean'], 3)} (p95 {_num(st['compute_ms_p95'], 3)}) | {period} | "
            f"{st['n_failed']}/{st['n_trials']} |")
        p = paper.get(s.label)
        if p:
            L.append(
                f"| *article* | *{p['e_rms_mean']:.3f} ± {p['e_rms_std']:.3f}* | "
                f"*{p['e_max_mean']:.3f} ± {p['e_max_std']:.3f}* | *{p['ts_mean']:.2f} ± {p['ts_std']:.2f}* | "
                f"| *{p['dmin_mean']:.2f} ± {p['dmin_std']:.2f}* | *{p['violation_pct']:.0f}* | "
                f"*{p['j_ch']:.2f}* | *{p['j_tau']:.2f}* | *{p['compute_ms']:.2f}* | | |")
    missing = [m for m in paper if m not in {s.label for s in specs}]
    L.append("")
    if missing:
        L.append(f"Article rows not in this run: {', '.join(missing)}.")
        L.append("")
    L += [
        "How to read it:",
        "",
        "- e_RMS, e_max: Euclidean position error to the nominal reference over the whole run.",
        "- T_s: practical settling time into the scenario's band, averaged over the trials that "
        "settled only; `settled` gives their count out of the completed trials.",
        "- d_min: minimum clearance (centre distance minus both radii) over the trials with "
        "obstacles; safety violation: % of completed trials with d_min < d_safe "
        f"({config['scenario']['d_safe']:g} m).",
        f"- {jnote}",
        "- Computation time: wall time of one controller call, mean over trials of the per-trial "
        "mean (p95: mean of the per-trial 95th percentiles). It depends on the machine and its "
        "load (footer) and differs between runs; every other number is reproducible bit for bit "
        "from the seed.",
        "- Control period: how often the controller is called (the simulator holds its command "
        "in between); the plant and sensors run at the scenario's base period "
        f"({dt * 1e3:g} ms).",
        "- Failed trials (solver failure, divergence, NaN, exception) are excluded from every "
        "mean and listed below.",
        "",
    ]
    if paired is not None:
        L.append(f"## Paired differences against {ref.label}")
        L.append("")
        L.append(ref_note + " Each cell: mean over paired trials of (method − reference), "
                 "then the two-sided p-value of the Wilcoxon signed-rank test (violation: "
                 "McNemar's exact test, difference in percentage points); T_s pairs only "
                 "trials both settled; J_ch and J_tau raw. n: number of pairs where fewer "
                 "than all.")
        L.append("")
        L.append("| Method | " + " | ".join(f"Δ {lab} [{unit}]" for _k, lab, unit in PAIRED_METRICS) + " |")
        L.append("|---" * (len(PAIRED_METRICS) + 1) + "|")
        for s in specs:
            if s.key == ref.key:
                continue
            pt = paired[s.key]
            cells = []
            for key, _lab, _unit in PAIRED_METRICS:
                c = pt[key]
                if c["n"] == 0:
                    cells.append("n/a")
                    continue
                nd = 1 if key == "violation" else (4 if key == "compute_ms_mean" else 3)
                p = "n/a" if not math.isfinite(c["p"]) else (f"{c['p']:.3g}" if c["p"] >= 1e-4 else "<1e-4")
                extra = f", n {c['n']}" if c["n"] < n else ""
                cells.append(f"{c['diff']:+.{nd}f} (p {p}{extra})")
            L.append(f"| {s.label} | " + " | ".join(cells) + " |")
        L.append("")
    L.append("## Failed trials")
    L.append("")
    L += failures_md([(s.label, recs[s.key]) for s in specs])
    L.append("")
    L += footer_md(config, [r for s in specs for r in recs[s.key] if r is not None])
    return "\n".join(L) + "\n"


# ---------------------------------------------------------------------- plot
def table5_png(path: Path, specs: list[ControllerSpec], recs: dict, norm: list | None,
               norm_label: str | None, title: str, d_safe: float | None = None) -> None:
    """Box plots of the per-trial metrics per controller."""
    from usvopt.plotting import new_figure

    panels = [("e_rms", "e_RMS [m]"), ("e_max", "e_max [m]"), ("ts", "T_s [s] (settled trials)"),
              ("dmin", "d_min [m]"),
              ("j_ch", f"J_ch (÷ {norm_label})" if norm_label else "J_ch [N/s]"),
              ("compute_ms_mean", "time per call [ms]")]
    fig = new_figure(figsize=(13, 7.5), layout="constrained")
    axs = fig.subplots(2, 3).ravel()
    labels = [s.label for s in specs]
    for ax, (key, ylabel) in zip(axs, panels):
        data = []
        for s in specs:
            rs = recs[s.key]
            if key == "j_ch" and norm is not None:
                v = [r["metrics"]["j_ch"] / q["metrics"]["j_ch"] for r, q in zip(rs, norm)
                     if _ok(r) and _ok(q) and q["metrics"]["j_ch"] > 0]
            elif key == "ts":
                v = [r["metrics"]["ts"] for r in rs if _ok(r) and r["metrics"].get("settled") == 1]
            else:
                v = [r["metrics"][key] for r in rs if _ok(r)]
            v = np.asarray(v, dtype=float)
            data.append(v[np.isfinite(v)])
        ax.boxplot(data, tick_labels=labels, showmeans=True)
        ax.set_ylabel(ylabel)
        ax.grid(True, axis="y", alpha=0.3)
        ax.tick_params(axis="x", labelrotation=30)
        if key == "dmin" and d_safe is not None:
            ax.axhline(d_safe, color="tab:red", ls="--", lw=1, label="d_safe")
            ax.legend(loc="best", fontsize=8)
        if key == "compute_ms_mean" and all(d.size and d.min() > 0 for d in data):
            ax.set_yscale("log")
    fig.suptitle(title)
    fig.savefig(path, dpi=120)


# ---------------------------------------------------------------------- config
def write_json(path: Path, obj: dict) -> None:
    Path(path).write_text(json.dumps(runner._jsonable(obj), indent=2, sort_keys=False) + "\n",
                          encoding="utf-8")


def make_config(module: str, argv, plan: RunPlan, sc, specs: list[ControllerSpec], *, jobs: int,
                executor: str | None, quick: bool, extra: dict | None = None) -> dict:
    """The config.json of a run (before it starts)."""
    cfg = {
        "benchmark": module,
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "seed": plan.seed,
        "trials": plan.trials,
        "quick": quick,
        "jobs": jobs,
        "executor": executor,
        "scenario": {"id": sc.id, "version": sc.version, "fingerprint": sc.fingerprint(),
                     "overrides": plan.overrides, "d_safe": sc.d_safe, "dt": sc.dt,
                     "duration": sc.duration, "definition": sc.to_dict()},
        "controllers": [{"name": s.name, "label": s.label, "params_given": s.params,
                         "params": s.used, "params_hash": s.hash, "period_steps": s.period_steps,
                         "control_period_s": s.period_steps * sc.dt if s.period_steps else None,
                         "build_error": s.build_error} for s in specs],
        "provenance": provenance.collect(module, argv),
    }
    if extra:
        cfg.update(extra)
    return cfg


def plan_records(outcome, specs: list[ControllerSpec], trials: int) -> dict:
    """``spec key -> [record of trial 0, 1, ...]``."""
    return {s.key: [outcome.records.get((s.key, i)) for i in range(trials)] for s in specs}


def report_incomplete(prog: str, outcome) -> int:
    """Say what is missing and return the exit status (130 after Ctrl-C, else 1)."""
    for e in outcome.errors:
        print(f"{prog}: {e}", file=sys.stderr)
    print(f"{prog}: {outcome.missing} trial(s) not done ({outcome.new} run now); rerun the same "
          "command to resume", file=sys.stderr)
    return 130 if outcome.interrupted else 1


# ---------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.table5``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2, one line already printed)
        return int(exc.code or 0)
    prog = "table5"
    try:
        plan, sc = resolve_plan(args, DEFAULT_TRIALS)
        note = None
        if args.controllers is None:
            names, note = default_controllers()
        else:
            names = [n.strip() for n in args.controllers.split(",") if n.strip()]
        if not names:
            raise UsageError("no controllers to run")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise UsageError(f"controller {dup[0]!r} listed twice in --controllers")
        params = parse_params(args.params)
        extra = sorted(set(params) - set(names))
        if extra:
            raise UsageError(f"--params given for {extra[0]!r}, which is not in --controllers")
        specs = [runner.prepare(n, params.get(n), dt=sc.dt) for n in names]
        out = runner.check_out_dir(out_dir(args, DEFAULT_OUT))
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    if note:
        print(f"{prog}: {note}", file=sys.stderr)
    jobs = args.jobs or runner.default_jobs()
    cfg = make_config(MODULE, argv, plan, sc, specs, jobs=jobs, executor=args.executor,
                      quick=args.quick)
    write_json(out / "config.json", cfg)
    git = provenance.git_label(cfg["provenance"]["git"])
    try:
        outcome = runner.run(specs, plan, out, jobs=jobs, executor=args.executor, git=git)
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    cfg["run"] = {"new_trials": outcome.new, "reused_trials": outcome.reused,
                  "wall_s": round(outcome.wall_s, 2), "complete": outcome.complete}
    write_json(out / "config.json", cfg)
    if not outcome.complete:
        return report_incomplete(prog, outcome)
    write_table5(out, cfg, specs, plan, sc, outcome)
    print(f"{prog}: {outcome.new} trial(s) run, {outcome.reused} reused; wrote "
          f"{out / 'table5.csv'}, table5.md, table5.png, config.json")
    return 0


def write_table5(out: Path, cfg: dict, specs: list[ControllerSpec], plan: RunPlan, sc, outcome) -> None:
    """table5.csv, table5.md and table5.png from the run's records."""
    recs = plan_records(outcome, specs, plan.trials)
    by_name = {s.name: s for s in specs}
    norm_spec = next((by_name[n] for n in ASMC_NAMES if n in by_name), None)
    norm = recs[norm_spec.key] if norm_spec else None
    stats = {s.key: summarize(recs[s.key], norm) for s in specs}
    rows = [{"method": s.label, **stats[s.key]} for s in specs]
    write_csv(out / "table5.csv", rows)

    ref_spec = by_name.get(PAIRED_REFERENCE)
    if ref_spec is not None:
        ref_note = f"Reference: {ref_spec.label}, the article's method."
    else:
        ref_spec = specs[0]
        ref_note = (f"APTSMC-APF is not in this run, so the reference is the first row, "
                    f"{ref_spec.label}.")
    paired = None
    if len(specs) > 1:
        paired = {s.key: paired_tests(recs[s.key], recs[ref_spec.key]) for s in specs
                  if s.key != ref_spec.key}
    norm_label = norm_spec.label if norm_spec else None
    md = table5_md(cfg, specs, recs, stats, norm_label, paired, ref_spec, ref_note, sc.dt)
    (out / "table5.md").write_text(md, encoding="utf-8")
    table5_png(out / "table5.png", specs, recs, norm, norm_label,
               f"Table 5 trials: {sc.id} (seed {plan.seed}, {plan.trials} trials)", sc.d_safe)


if __name__ == "__main__":
    raise SystemExit(main())
