"""Table 4 of Xie, Liu & Li (Drones 2026, 10(6):441), measured: one-at-a-time sensitivity.

    python -m benchmarks.table4 [--controller NAME] [--params JSON] [--sweep SPEC ...]
                                [--only LABELS] [--trials N] [--seed S] [--scenario ID]
                                [--jobs J] [--out DIR] [--quick] [--trial-timeout S]
                                [--executor ADDRESS]

Each sweep varies one parameter of one controller over a list of values, the others at their
nominal values (the controller's default ``get_params()``, with ``--params`` applied), and runs
every point over the same paired trials as Table 5 through the same runner and metrics; points
equal to the nominal share its trials, and a nominal outside a sweep's values is added to it. The default sweeps are the article's (:data:`TABLE4`):
T1, T2 in [0.8, 1.5], kappa2 in [0.2, 0.5], b in [0.5 b0, 2 b0] of the APTSMC tracker and gamma
in [0.5 gamma0, 2 gamma0] of the APF layer of ``aptsmc-apf``. A sweep on the command line is

    LABEL=PATH:V1,V2,...     absolute values (a scalar for a vector parameter sets every entry)
    LABEL=PATH*F1,F2,...     multiples of the nominal value (elementwise for a vector)

with PATH a dotted path into the parameters (``tracker.T1``, ``omega_n``, ``omega_n.2``), so
any controller can be swept, e.g. ``--controller ctpd --sweep "omega_n=omega_n*0.5,1,2"``.

Outputs in DIR (default ``results/table4``): ``trials.jsonl`` (resumable, as Table 5),
``table4.csv``, ``table4.md`` (the article's observed trend beside the one measured here:
paired change from the lowest to the highest value, Wilcoxon signed-rank p-values), one plot
per parameter ``table4_<label>.png``, and ``config.json``.

The default of 30 trials per point keeps the full run (21 distinct points, 630 trials of
120 s) well under an hour on 2 cores for controllers that take up to ~5 s per 120 s trial.
"""

from __future__ import annotations

import copy
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .harness import (
    CSV_COLUMNS, DATA, ControllerSpec, OneLineParser, UsageError, add_common_arguments,
    check_out_dir, default_jobs, failures_md, finish, footer_md, git_label, make_config, num,
    out_dir, paired_tests, plan_records, pm, prepare, report_incomplete, resolve_plan, run,
    summarize, write_csv, write_json,
)
from .harness import MAX_JOBS, hold_out_dir, report_warnings, run_settings, write_started_config

__all__ = ["Sweep", "TABLE4", "DEFAULT_CONTROLLER", "DEFAULT_TRIALS", "parse_sweep",
           "get_path", "set_path", "sweep_points", "paper_table4", "main", "build_parser"]

MODULE = "benchmarks.table4"
DEFAULT_CONTROLLER = "aptsmc-apf"
DEFAULT_TRIALS = 30
DEFAULT_OUT = "results/table4"


@dataclass(frozen=True)
class Sweep:
    """One one-at-a-time sweep.

    Attributes
    ----------
    label : str
        Name in the tables and the plot file (``T1``).
    path : str
        Dotted path into the controller's parameters (``tracker.T1``).
    values : tuple
        Absolute values; or
    factors : tuple of float
        Multiples of the nominal value.
    article : str or None
        The row of the article's Table 4 this sweep reproduces.
    """

    label: str
    path: str
    values: tuple = ()
    factors: tuple = ()
    article: str | None = None

    def __post_init__(self):
        if not re.fullmatch(r"[A-Za-z0-9_.\-]+", self.label):
            raise ValueError(f"Sweep.label must be letters, digits, '_', '.', '-'; got {self.label!r}")
        if bool(self.values) == bool(self.factors):
            raise ValueError(f"Sweep {self.label}: give either values or factors")


#: The article's Table 4 over ``aptsmc-apf`` (ranges from the article; nominal in the middle).
TABLE4: tuple[Sweep, ...] = (
    Sweep("T1", "tracker.T1", values=(0.8, 0.9, 1.0, 1.2, 1.5), article="T1"),
    Sweep("T2", "tracker.T2", values=(0.8, 0.9, 1.0, 1.2, 1.5), article="T2"),
    Sweep("kappa2", "tracker.k2", values=(0.2, 0.25, 0.3, 0.4, 0.5), article="kappa2"),
    Sweep("b", "tracker.b", factors=(0.5, 0.75, 1.0, 1.5, 2.0), article="b"),
    Sweep("gamma", "apf.gamma", factors=(0.5, 0.75, 1.0, 1.5, 2.0), article="gamma"),
)

#: Metrics of the measured trend: (record key, label, relative change?).
TREND_METRICS = (
    ("e_rms", "e_RMS", True), ("e_max", "e_max", True), ("ts", "T_s", True),
    ("dmin", "d_min", False), ("violation", "violation", False), ("j_ch", "J_ch", True),
    ("j_tau", "J_tau", True),
)


# ---------------------------------------------------------------------- parameter paths
def _split(path: str) -> list:
    return [int(p) if p.isdigit() else p for p in path.split(".")]


def get_path(params: dict, path: str):
    """The value at a dotted ``path`` (integer parts index lists). Raises KeyError."""
    cur = params
    for part in _split(path):
        if isinstance(part, int) and isinstance(cur, list) and part < len(cur):
            cur = cur[part]
        elif isinstance(cur, dict) and part in cur:
            cur = cur[part]
        else:
            raise KeyError(path)
    return cur


def set_path(params: dict, path: str, value) -> dict:
    """A deep copy of ``params`` with the value at ``path`` replaced."""
    out = copy.deepcopy(params)
    parts = _split(path)
    cur = out
    for part in parts[:-1]:
        cur = cur[part]
    cur[parts[-1]] = value
    return out


def _clean(x: float) -> float:
    # 12 significant digits: 0.8 * 0.75 is 0.6, not 0.6000000000000001, in params and tables.
    return float(f"{x:.12g}")


def _scaled(nominal, factor: float):
    if isinstance(nominal, list):
        return [_scaled(v, factor) for v in nominal]
    if isinstance(nominal, bool) or not isinstance(nominal, (int, float)):
        raise ValueError(f"cannot scale the non-numeric value {nominal!r}")
    return _clean(nominal * factor)


def _absolute(nominal, value):
    if isinstance(nominal, list) and not isinstance(value, list):
        return [_absolute(v, value) for v in nominal]
    return value


def sweep_points(sweep: Sweep, base: dict) -> list[dict]:
    """The points of a sweep: ``{"value", "factor", "params", "nominal"}`` each.

    Raises
    ------
    UsageError
        The path is not a parameter of ``base`` or its value is not numeric.
    """
    try:
        nominal = get_path(base, sweep.path)
    except KeyError:
        raise UsageError(
            f"sweep {sweep.label}: the controller has no parameter {sweep.path!r} "
            f"(its parameters: {', '.join(sorted(_leaves(base)))}); give --sweep LABEL=PATH:values"
        ) from None
    out = []
    try:
        if sweep.factors:
            for f in sweep.factors:
                # Factor 1 is the nominal point exactly (so it shares the nominal's trials).
                v = copy.deepcopy(nominal) if float(f) == 1.0 else _scaled(nominal, float(f))
                out.append({"value": v, "factor": float(f), "params": set_path(base, sweep.path, v),
                            "nominal": v == nominal})
        else:
            for raw in sweep.values:
                v = _absolute(nominal, raw)
                out.append({"value": v, "factor": None, "params": set_path(base, sweep.path, v),
                            "nominal": v == nominal})
    except ValueError as exc:
        raise UsageError(f"sweep {sweep.label}: {exc}") from None
    if not any(p["nominal"] for p in out):
        # One at a time *around the nominal*: a tuned nominal outside the tested values is
        # added, so every sweep shows the reference point it varies from.
        out.append({"value": copy.deepcopy(nominal), "factor": 1.0 if sweep.factors else None,
                    "params": copy.deepcopy(base), "nominal": True})
        out.sort(key=_sort_key)
    return out


def _leaves(d: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += _leaves(v, f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k}")
    return out


def _split_top(text: str) -> list[str]:
    """``text`` split at the commas outside brackets: ``"[1,2],3"`` -> ``["[1,2]", "3"]``."""
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return parts


def _num_list(text: str, what: str) -> tuple:
    vals = []
    for part in _split_top(text):
        part = part.strip()
        try:
            vals.append(json.loads(part))
        except ValueError:
            raise UsageError(f"--sweep {what}: {part!r} is not a number") from None
        v = vals[-1]
        items = v if isinstance(v, list) else [v]
        if not items or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in items):
            raise UsageError(f"--sweep {what}: {part!r} is not a number or a list of numbers")
    if not vals:
        raise UsageError(f"--sweep {what}: no values")
    return tuple(vals)


def parse_sweep(text: str) -> Sweep:
    """``LABEL=PATH:V1,V2`` (values) or ``LABEL=PATH*F1,F2`` (factors) -> :class:`Sweep`."""
    m = re.fullmatch(r"\s*([A-Za-z0-9_.\-]+)\s*=\s*([A-Za-z0-9_.]+)\s*([:*])\s*(.+)", text)
    if not m:
        raise UsageError(f"--sweep takes LABEL=PATH:V1,V2,... or LABEL=PATH*F1,F2,...; got {text!r}")
    label, path, kind, rest = m.groups()
    vals = _num_list(rest, label)
    if kind == "*":
        if any(isinstance(v, list) for v in vals):
            raise UsageError(f"--sweep {label}: factors must be numbers")
        return Sweep(label, path, factors=tuple(float(v) for v in vals))
    return Sweep(label, path, values=vals)


def paper_table4() -> dict[str, dict]:
    """The article's Table 4 (``benchmarks/data/paper_table4.md``): parameter -> row."""
    out = {}
    for line in (DATA / "paper_table4.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] not in ("Parameter",) and not cells[0].startswith("---"):
            out[cells[0]] = {"nominal": cells[1], "range": cells[2], "observation": cells[3]}
    return out


# ---------------------------------------------------------------------- command line
def build_parser():
    """The ``python -m benchmarks.table4`` parser."""
    p = OneLineParser(prog="python -m benchmarks.table4",
                      description="Table 4 of Xie, Liu & Li (2026): one-at-a-time sensitivity, "
                                  "measured over paired Monte Carlo trials.")
    p.add_argument("--controller", default=DEFAULT_CONTROLLER,
                   help=f"registered name or module:Class (default {DEFAULT_CONTROLLER})")
    p.add_argument("--params", default=None, metavar="JSON",
                   help="the controller's nominal parameters, a JSON object (default: its defaults)")
    p.add_argument("--sweep", action="append", default=[], metavar="SPEC",
                   help="LABEL=PATH:V1,V2,... or LABEL=PATH*F1,F2,... (repeatable; replaces "
                        "the article's sweeps)")
    p.add_argument("--only", default=None, metavar="LABELS",
                   help=f"comma-separated subset of the sweeps ({', '.join(s.label for s in TABLE4)})")
    add_common_arguments(p, out=DEFAULT_OUT, trials=DEFAULT_TRIALS)
    return p


def _value_text(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_value_text(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _point_label(sweep: Sweep, pt: dict) -> str:
    if pt["nominal"]:
        return "nominal"
    if pt["factor"] is not None:
        return f"{sweep.label}={pt['factor']:g}x"
    return f"{sweep.label}={_value_text(pt['value'])}"


# ---------------------------------------------------------------------- report
def _trend(lo: list, hi: list) -> str:
    pt = paired_tests(hi, lo)
    parts = []
    for key, lab, rel in TREND_METRICS:
        c = pt[key]
        if c["n"] == 0:
            continue
        p = c["p"]
        p_s = "n/a" if not math.isfinite(p) else (f"{p:.2g}" if p >= 1e-4 else "<1e-4")
        if key == "violation":
            s = f"{lab} {c['diff']:+.0f} pp (p {p_s})"
        elif rel:
            base = np.mean([r["metrics"][key] for r in lo if r is not None and r.get("status") == "ok"
                            and math.isfinite(r["metrics"].get(key, math.nan))] or [math.nan])
            pct = 100.0 * c["diff"] / abs(base) if math.isfinite(base) and base != 0 else math.nan
            s = f"{lab} {pct:+.1f}% (p {p_s})"
        else:
            s = f"{lab} {c['diff']:+.3f} m (p {p_s})"
        parts.append(f"**{s}**" if math.isfinite(p) and p < 0.05 else s)
    return "; ".join(parts) if parts else "n/a"


def table4_md(cfg: dict, sweeps: list[Sweep], points: dict, stats: dict, recs: dict,
              dt: float) -> str:
    """The markdown report."""
    paper = paper_table4()
    L = [f"# Table 4, measured: sensitivity of `{cfg['controller']}` on `{cfg['scenario']['id']}`, "
         f"seed {cfg['seed']}, {cfg['trials']} trials per point", ""]
    L.append("One parameter at a time, the others at their nominal values; every point runs the "
             "same paired trials. Measured trend: the paired change of each metric from the "
             "lowest to the highest tested value (relative to the lowest; d_min in metres, "
             "violation in percentage points), with the two-sided p-value of the Wilcoxon "
             "signed-rank test (violation: McNemar's exact test); bold where p < 0.05. The "
             "article (Xie, Liu & Li, Drones 2026, 10(6):441, Table 4) reports trends only.")
    L.append("")
    L.append("| Parameter | Path | Nominal here | Tested | Article: nominal, range, observation | Measured here (lowest → highest) |")
    L.append("|---|---|---|---|---|---|")
    for sw in sweeps:
        pts = points[sw.label]
        nominal = _value_text(get_path(cfg["nominal_params"], sw.path))
        tested = ", ".join(_value_text(p["value"]) for p in pts)
        art = paper.get(sw.article) if sw.article else None
        art_s = f"{art['nominal']}, {art['range']}: {art['observation']}" if art else "(not in the article)"
        order = sorted(range(len(pts)), key=lambda i: _sort_key(pts[i]))
        lo, hi = pts[order[0]], pts[order[-1]]
        trend = _trend(recs[lo["key"]], recs[hi["key"]]) if lo["key"] != hi["key"] else "n/a"
        L.append(f"| {sw.label} | `{sw.path}` | {nominal} | {tested} | {art_s} | {trend} |")
    L.append("")
    for sw in sweeps:
        L.append(f"## {sw.label} (`{sw.path}`)")
        L.append("")
        L.append("| value | e_RMS [m] | e_max [m] | T_s [s] | settled | d_min [m] | violation [%] "
                 "| J_ch [N/s] | J_tau [N² s] | time [ms] | failed |")
        L.append("|---" * 11 + "|")
        for pt in points[sw.label]:
            st = stats[pt["key"]]
            v = _value_text(pt["value"]) + (f" ({pt['factor']:g}×)" if pt["factor"] is not None else "")
            if pt["nominal"]:
                v += " nominal"
            L.append(
                f"| {v} | {pm(st['e_rms_mean'], st['e_rms_std'], 3)} | {pm(st['e_max_mean'], st['e_max_std'], 3)} "
                f"| {pm(st['ts_mean'], st['ts_std'], 2)} | {st['n_settled']}/{st['n_ok']} "
                f"| {pm(st['dmin_mean'], st['dmin_std'], 2)} | {num(st['violation_pct'], 0)} "
                f"| {num(st['j_ch'], 3)} | {num(st['j_tau'], 3)} | {num(st['compute_ms_mean'], 3)} "
                f"| {st['n_failed']}/{st['n_trials']} |")
        L.append("")
        L.append(f"![{sw.label}](table4_{sw.label}.png)")
        L.append("")
    L.append("Means ± sample standard deviations over the completed trials; T_s over the settled "
             "ones; failed trials are excluded and listed below. J_ch and J_tau are raw. Times "
             "are wall-clock (machine and load in the footer); every other number is "
             "reproducible bit for bit from the seed. Control period of the controller: "
             + (f"{cfg['control_period_s'] * 1e3:g} ms." if cfg.get("control_period_s") else "n/a."))
    L.append("")
    L.append("## Failed trials")
    L.append("")
    seen, rows = set(), []
    for sw in sweeps:
        for pt in points[sw.label]:
            if pt["key"] not in seen:
                seen.add(pt["key"])
                rows.append((pt["label"], recs[pt["key"]]))
    L += failures_md(rows)
    L.append("")
    L += footer_md(cfg, [r for _lab, rs in rows for r in rs if r is not None])
    return "\n".join(L) + "\n"


def _sort_key(pt: dict) -> float:
    if pt["factor"] is not None:
        return pt["factor"]
    v = pt["value"]
    return float(np.mean(v)) if isinstance(v, list) else float(v)


def table4_png(path: Path, sw: Sweep, pts: list, stats: dict, title: str) -> None:
    """Metrics against the swept value (mean ± std)."""
    from usvopt.plotting import new_figure

    panels = [("e_rms", "e_RMS [m]"), ("e_max", "e_max [m]"), ("ts", "T_s [s]"),
              ("dmin", "d_min [m]"), ("violation_pct", "violation [%]"), ("j_ch", "J_ch [N/s]"),
              ("j_tau", "J_tau [N² s]"), ("compute_ms_mean", "time per call [ms]")]
    x = [_sort_key(p) for p in pts]
    xlabel = (f"{sw.label} / nominal" if sw.factors else
              (sw.label if not isinstance(pts[0]["value"], list) else f"{sw.label} (mean of entries)"))
    fig = new_figure(figsize=(14, 6.5), layout="constrained")
    axs = fig.subplots(2, 4).ravel()
    for ax, (key, ylabel) in zip(axs, panels):
        mean = np.array([stats[p["key"]].get(f"{key}_mean", stats[p["key"]].get(key)) for p in pts], float)
        std = np.array([stats[p["key"]].get(f"{key}_std", math.nan) for p in pts], float)
        ax.errorbar(x, mean, yerr=np.where(np.isfinite(std), std, 0.0), marker="o", capsize=3)
        for p, xi, yi in zip(pts, x, mean):
            if p["nominal"] and math.isfinite(yi):
                ax.plot([xi], [yi], "s", color="tab:red", ms=8, mfc="none")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    fig.suptitle(title + " (red square: nominal)")
    fig.savefig(path, dpi=110)


# ---------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.table4``; returns the exit status."""
    import controllers

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2, one line already printed)
        return int(exc.code or 0)
    prog = "table4"
    try:
        plan, sc = resolve_plan(args, DEFAULT_TRIALS)
        name = args.controller
        if name == DEFAULT_CONTROLLER and name not in controllers.REGISTRY:
            raise UsageError(f"{name!r} (the article's APTSMC-APF) is not registered yet; give "
                             "--controller NAME and --sweep LABEL=PATH:values")
        base_params = {}
        if args.params is not None:
            try:
                base_params = json.loads(args.params)
            except ValueError as exc:
                raise UsageError(f"--params: invalid JSON ({exc})") from None
            if not isinstance(base_params, dict):
                raise UsageError(f"--params must be a JSON object; got {args.params!r}")
        if args.sweep:
            sweeps = [parse_sweep(s) for s in args.sweep]
        else:
            sweeps = list(TABLE4)
        if args.only:
            want = [w.strip() for w in args.only.split(",") if w.strip()]
            known = {s.label for s in sweeps}
            bad = [w for w in want if w not in known]
            if bad:
                raise UsageError(f"--only: no sweep {bad[0]!r}; sweeps: {', '.join(sorted(known))}")
            sweeps = [s for s in sweeps if s.label in want]
        labels = [s.label for s in sweeps]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise UsageError(f"sweep {dup[0]!r} given twice")
        nominal = prepare(name, base_params, dt=sc.dt, label=f"{name} nominal")
        points: dict[str, list] = {}
        specs: list[ControllerSpec] = []
        by_key: dict = {}
        for sw in sweeps:
            pts = sweep_points(sw, nominal.used)
            for pt in pts:
                spec = prepare(name, pt["params"], dt=sc.dt, label=_point_label(sw, pt))
                spec = by_key.setdefault(spec.key, spec)
                if spec.key not in {s.key for s in specs}:
                    specs.append(spec)
                pt["key"], pt["label"], pt["hash"] = spec.key, spec.label, spec.hash
            points[sw.label] = pts
        out = check_out_dir(out_dir(args, DEFAULT_OUT))
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    jobs = min(args.jobs or default_jobs(), MAX_JOBS)
    try:
        lock = hold_out_dir(out)
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    with lock:
        return _run_sweeps(prog, parser, argv, args, out, plan, sc, name, nominal, sweeps, points,
                           specs, jobs)


def _run_sweeps(prog, parser, argv, args, out, plan, sc, name, nominal, sweeps, points, specs,
                jobs) -> int:
    """Run the points (the caller holds the lock on ``out``) and write the outputs."""
    extra = {
        "controller": name,
        "nominal_params": nominal.used,
        "control_period_s": nominal.period_steps * sc.dt if nominal.period_steps else None,
        "sweeps": [{"label": sw.label, "path": sw.path, "values": list(sw.values),
                    "factors": list(sw.factors), "article": sw.article,
                    "points": [{"label": p["label"], "value": p["value"], "factor": p["factor"],
                                "params_hash": p["hash"], "nominal": p["nominal"]}
                               for p in points[sw.label]]}
                   for sw in sweeps],
        **run_settings(args, jobs),
    }
    cfg = make_config(MODULE, argv, plan, sc, specs, jobs=jobs, executor=args.executor,
                      quick=args.quick, extra=extra)
    git = git_label(cfg["provenance"]["git"])
    try:
        outcome = run(specs, plan, out, jobs=jobs, executor=args.executor, git=git,
                      trial_timeout=args.trial_timeout,
                      on_start=lambda o: write_started_config(out, cfg, o))
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    report_warnings(prog, outcome)
    cfg["run"] = {"new_trials": outcome.new, "reused_trials": outcome.reused,
                  "workers": outcome.workers, "wall_s": round(outcome.wall_s, 2),
                  "complete": outcome.complete}
    finish(cfg["provenance"])
    write_json(out / "config.json", cfg)
    if not outcome.complete:
        return report_incomplete(prog, outcome)

    recs = plan_records(outcome, specs, plan.trials)
    stats = {s.key: summarize(recs[s.key]) for s in specs}
    rows = []
    for sw in sweeps:
        for pt in points[sw.label]:
            rows.append({"parameter": sw.label, "path": sw.path,
                         "value": json.dumps(pt["value"]),
                         "factor": pt["factor"] if pt["factor"] is not None else math.nan,
                         "nominal": int(pt["nominal"]), **stats[pt["key"]]})
    columns = ("parameter", "path", "value", "factor", "nominal", *CSV_COLUMNS[1:])
    write_csv(out / "table4.csv", rows, columns)
    (out / "table4.md").write_text(table4_md(cfg, sweeps, points, stats, recs, sc.dt), encoding="utf-8")
    for sw in sweeps:
        table4_png(out / f"table4_{sw.label}.png", sw, points[sw.label], stats,
                   f"{name}: {sw.label} ({sc.id}, seed {plan.seed}, {plan.trials} trials)")
    print(f"{prog}: {outcome.new} trial(s) run, {outcome.reused} reused; wrote {out / 'table4.csv'}, "
          f"table4.md, {len(sweeps)} plot(s), config.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
