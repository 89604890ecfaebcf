"""Table 5 of Xie, Liu & Li (Drones 2026, 10(6):441), measured: paired Monte Carlo trials.

    python -m benchmarks.table5 [--controllers NAMES] [--params NAME=JSON] [--trials N]
                                [--seed S] [--scenario ID] [--jobs J] [--out DIR] [--quick]
                                [--trial-timeout S] [--executor tcp://host:port]
                                [--no-companion]

Every controller runs the same trials (trial i is ``scenario.draw(seed, i)``) through
:mod:`benchmarks.harness.runner`; the outputs in DIR are ``trials.jsonl`` (one record per trial,
appended as it finishes: a rerun resumes), ``table5.csv``, ``table5.md`` (our table beside the
article's, paired differences with Wilcoxon signed-rank tests), ``table5.png`` (per-trial
distributions) and ``config.json`` (command line, code revision, versions, machine, every
controller's parameters, the scenario definition). The default DIR depends on the scenario
(:data:`DEFAULT_OUTS`): ``results/table5`` for ``sports-boundary-v1`` (the realistic condition),
``results/table5-article`` for ``sports-boundary-article-v1`` (the article's stated setting);
each ``table5.md`` links the other condition's folder.

Every trial also runs its obstacle-free companion (same draw, obstacles removed;
:meth:`benchmarks.harness.RunPlan.companion_plan`), into the same ``trials.jsonl``, for the
``ts_free`` and ``e_rms_free`` columns, once the trials with obstacles are done; it doubles the
run's cost, which ``--no-companion`` saves.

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
  bit-for-bit reproducible from the seed;
* tracking versus avoidance (:func:`benchmarks.harness.summarize_tracking`): ``e_rms_track``
  (error to the reference the tracker was given), ``sat_pct`` (saturated steps), and from the
  companion runs ``ts_free``, ``e_rms_free`` (NaN with ``--no-companion``).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from .harness import (
    CSV_COLUMNS as _RUN_COLUMNS, DATA, PAIRED_METRICS, TIMING_COLUMNS, TRACKING_COLUMNS,
    ControllerSpec, OneLineParser, RunPlan, UsageError, add_common_arguments,
    add_companion_argument, check_out_dir, default_jobs, failures_md, finish,
    footer_md, git_label, is_ok, make_config, num, out_dir, paired_tests, parse_params,
    plan_records, pm, prepare, report_incomplete, resolve_plan, run, summarize,
    summarize_tracking, table5_names, write_csv, write_json,
)
from .harness import MAX_JOBS, hold_out_dir, report_warnings, run_settings, write_started_config
from .harness.rows import tuned_params

__all__ = [
    "main", "build_parser", "CSV_COLUMNS", "TIMING_COLUMNS", "summarize", "write_csv",
    "paper_table", "paired_tests", "default_controllers", "write_table5", "ASMC_NAMES",
    "PAIRED_REFERENCE", "DEFAULT_OUTS", "default_out",
]

MODULE = "benchmarks.table5"

DEFAULT_TRIALS = 100
DEFAULT_OUT = "results/table5"
#: The default output folder per scenario: one folder per condition of issue 17.
DEFAULT_OUTS = {
    "sports-boundary-v1": DEFAULT_OUT,
    "sports-boundary-article-v1": "results/table5-article",
}
#: What each condition's folder is, for the links between them in table5.md.
CONDITION_NOTES = {
    "sports-boundary-v1": "the realistic condition (sensor noise, 2 N actuator limits)",
    "sports-boundary-article-v1": ("the article's stated setting (full-state feedback, no "
                                   "actuator limits)"),
}
#: Columns of table5.csv: the run's columns, then the tracking-versus-avoidance ones.
CSV_COLUMNS = (*_RUN_COLUMNS, *TRACKING_COLUMNS)
#: The normalising row for J_ch and J_tau, by registry name, first present wins.
ASMC_NAMES = ("asmc-apf", "asmc")
#: The row paired differences are taken against.
PAIRED_REFERENCE = "aptsmc-apf"


# ---------------------------------------------------------------------- command line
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
    add_companion_argument(p)
    outs = "; ".join(f"{d} for {sid}" for sid, d in DEFAULT_OUTS.items())
    for action in p._actions:  # the shared --out help names one folder; ours is per scenario
        if action.dest == "out":
            action.help = (f"output directory (default per scenario: {outs}; {DEFAULT_OUT} for "
                           "any other; with --quick out/<name>-quick, a git-ignored scratch "
                           "folder, so a quick look never overwrites results/)")
    return p


def default_out(scenario_id: str) -> str:
    """The default ``--out`` of a scenario (:data:`DEFAULT_OUTS`; ``results/table5`` otherwise)."""
    return DEFAULT_OUTS.get(scenario_id, DEFAULT_OUT)


def condition_links(scenario_id: str) -> list[str]:
    """Markdown lines linking the other conditions' Table 5 folders (empty for another scene)."""
    if scenario_id not in DEFAULT_OUTS:
        return []
    here = DEFAULT_OUTS[scenario_id]
    L = []
    for sid, folder in DEFAULT_OUTS.items():
        if sid == scenario_id:
            continue
        rel = f"../{Path(folder).name}/table5.md"
        L.append(f"The same table in {CONDITION_NOTES[sid]}: [{folder}]({rel}) "
                 f"(`python -m benchmarks.table5 --scenario {sid}`); this one ({here}) is "
                 f"{CONDITION_NOTES[scenario_id]}.")
    return L + [""]


def default_controllers() -> tuple[list[str], str | None]:
    """Registered Table 5 controllers; every registered one (with a note) if none is yet."""
    import controllers

    names = table5_names()
    if names:
        return names, None
    names = controllers.names()
    return names, ("no Table 5 controller is registered yet; running every registered "
                   f"controller: {', '.join(names)}")


# ---------------------------------------------------------------------- the article
def paper_table() -> dict[str, dict]:
    """The article's Table 5 (``benchmarks/data/paper_table5.csv``): method -> values."""
    with open(DATA / "paper_table5.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return {r["method"]: {k: float(v) for k, v in r.items() if k != "method"} for r in rows}


# ---------------------------------------------------------------------- markdown
def build_md(specs: list[ControllerSpec], recs: dict) -> list[str]:
    """One bullet: how each row that reports it ran its solver (compiled C or CasADi's VM,
    and why), counted over its trials' records; [] when no row reports it."""
    parts = []
    for s in specs:
        modes: dict[str, int] = {}
        for r in recs[s.key]:
            b = (r or {}).get("build") or {}
            if "compile" in b:
                label = b["compile"] + (f" ({b['compile_reason']})" if b["compile"] != "compiled"
                                        else "")
                modes[label] = modes.get(label, 0) + 1
        if modes:
            n = sum(r is not None for r in recs[s.key])
            parts.append(f"{s.label} " + ", ".join(f"{k} in {v} of {n} trials"
                                                    for k, v in sorted(modes.items())))
    if not parts:
        return []
    return ["- Solver callbacks (the computation time is measured so): " + "; ".join(parts)
            + ". `compiled`: C generated and compiled once per machine into the cache before "
            "the first trial (the build time is `build_s` in `trials.jsonl` and `build` in "
            "`config.json`, outside every timed call and every trial's `wall_s`); `vm`: "
            "CasADi's virtual machine."]


def bound_note(spec: ControllerSpec) -> str:
    """The note ``" (T1 + 2 T2 = <b> s)"`` beside a row whose tracker has predefined-time
    constants T1, T2 [s] (the APTSMC rows: the article's bound on the settling time, Theorem 1),
    else ``""``."""
    used = spec.used.get("tracker", spec.used) if isinstance(spec.used, dict) else {}
    while isinstance(used, dict) and "tracker" in used:       # a wrapper of a wrapper
        used = used["tracker"]
    if not isinstance(used, dict) or not {"T1", "T2"} <= set(used):
        return ""
    return f" (T1 + 2 T2 = {float(used['T1']) + 2.0 * float(used['T2']):.3g} s)"


def table5_md(config: dict, specs: list[ControllerSpec], recs: dict, stats: dict,
              norm_label: str | None, paired: dict | None, ref: ControllerSpec, ref_note: str,
              dt: float) -> str:
    """The markdown report."""
    paper = paper_table()
    n = config["trials"]
    L = [f"# Table 5, measured: `{config['scenario']['id']}`, seed {config['seed']}, {n} trials per controller",
         ""]
    L += condition_links(config["scenario"]["id"])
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
            f"| {s.label}{bound_note(s)} | {pm(st['e_rms_mean'], st['e_rms_std'], 3)} | "
            f"{pm(st['e_max_mean'], st['e_max_std'], 3)} | {pm(st['ts_mean'], st['ts_std'], 2)} | "
            f"{st['n_settled']}/{st['n_ok']} | {pm(st['dmin_mean'], st['dmin_std'], 2)} | "
            f"{num(st['violation_pct'], 0)} | {num(st['j_ch'], jd)} | {num(st['j_tau'], jd)} | "
            f"{num(st['compute_ms_mean'], 3)} (p95 {num(st['compute_ms_p95'], 3)}) | {period} | "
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
        *build_md(specs, recs),
        "- Failed trials (solver failure, divergence, NaN, exception) are excluded from every "
        "mean and listed below.",
        "",
    ]
    L += tracking_md(specs, stats)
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


def tracking_md(specs: list[ControllerSpec], stats: dict) -> list[str]:
    """The tracking-versus-avoidance section of table5.md (the :data:`TRACKING_COLUMNS`)."""
    L = ["## Tracking versus avoidance", "",
         "e_RMS above is the error to the nominal path, so it counts the avoidance detours. "
         "e_RMS (track) is the error to the reference the tracker was actually given (the "
         "APF-corrected one for the layered rows, the nominal one for the others); sat: % of "
         "steps with an applied force channel at the scenario's limit (0 without limits). "
         "T_s (free) and e_RMS (free) come from each trial's obstacle-free companion (same "
         "draw, obstacles removed), so T_s is not cut at the first APF activation; n/a when "
         "the run had no companion (`--no-companion`).", "",
         "| Method | e_RMS (track) [m] | sat [%] | T_s (free) [s] | settled (free) | "
         "e_RMS (free) [m] |", "|---" * 6 + "|"]
    for s in specs:
        st = stats[s.key]
        settled = (f"{st['n_settled_free']}/{st['n_companion']}" if st["n_companion"] else "n/a")
        L.append(f"| {s.label} | {pm(st['e_rms_track_mean'], st['e_rms_track_std'], 3)} | "
                 f"{num(st['sat_pct'], 1)} | {pm(st['ts_free_mean'], st['ts_free_std'], 2)} | "
                 f"{settled} | {pm(st['e_rms_free_mean'], st['e_rms_free_std'], 3)} |")
    return L + [""]


# ---------------------------------------------------------------------- plot
def table5_png(path: Path, specs: list[ControllerSpec], recs: dict, norm: list | None,
               norm_label: str | None, title: str, d_safe: float | None = None,
               free: dict | None = None) -> None:
    """Box plots of the per-trial metrics per controller (``free``: the companion records,
    for the T_s (free) and e_RMS (free) panels; empty panels without them)."""
    from usvopt.plotting import new_figure

    panels = [("e_rms", "e_RMS [m]"), ("e_rms_track", "e_RMS to the tracker's reference [m]"),
              ("e_rms_free", "e_RMS, obstacle-free companion [m]"),
              ("sat_pct", "saturated steps [%]"), ("e_max", "e_max [m]"),
              ("ts", "T_s [s] (settled trials)"),
              ("ts_free", "T_s, obstacle-free companion [s]"), ("dmin", "d_min [m]"),
              ("j_ch", f"J_ch (÷ {norm_label})" if norm_label else "J_ch [N/s]"),
              ("compute_ms_mean", "time per call [ms]")]
    fig = new_figure(figsize=(20, 7.5), layout="constrained")
    axs = fig.subplots(2, 5).ravel()
    labels = [s.label for s in specs]
    for ax, (key, ylabel) in zip(axs, panels):
        data = []
        for s in specs:
            rs = recs[s.key]
            if key in ("ts_free", "e_rms_free"):
                fr = (free or {}).get(s.key) or []
                v = [r["metrics"].get(key, math.nan) for r in fr if is_ok(r)
                     and (key != "ts_free" or r["metrics"].get("settled_free") == 1)]
            elif key == "j_ch" and norm is not None:
                v = [r["metrics"]["j_ch"] / q["metrics"]["j_ch"] for r, q in zip(rs, norm)
                     if is_ok(r) and is_ok(q) and q["metrics"]["j_ch"] > 0]
            elif key == "ts":
                v = [r["metrics"]["ts"] for r in rs if is_ok(r) and r["metrics"].get("settled") == 1]
            else:
                v = [r["metrics"].get(key, math.nan) for r in rs if is_ok(r)]
            v = np.asarray(v, dtype=float)
            data.append(v[np.isfinite(v)])
        ax.boxplot(data, tick_labels=labels, showmeans=True)
        if key in ("ts_free", "e_rms_free") and free is None:
            ax.text(0.5, 0.5, "no companion run\n(--no-companion)", transform=ax.transAxes,
                    ha="center", va="center", color="0.4")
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
        specs = [prepare(n, tuned_params(n, sc.id, params.get(n)), dt=sc.dt) for n in names]
        out = check_out_dir(out_dir(args, default_out(args.scenario)))
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    if note:
        print(f"{prog}: {note}", file=sys.stderr)
    jobs = min(args.jobs or default_jobs(), MAX_JOBS)
    try:
        lock = hold_out_dir(out)
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    with lock:
        cfg = make_config(MODULE, argv, plan, sc, specs, jobs=jobs, executor=args.executor,
                          quick=args.quick,
                          extra={"companion": plan.companion, **run_settings(args, jobs)})
        git = git_label(cfg["provenance"]["git"])
        free = None
        try:
            outcome = run(specs, plan, out, jobs=jobs, executor=args.executor, git=git,
                          trial_timeout=args.trial_timeout,
                          on_start=lambda o: write_started_config(out, cfg, o))
            if plan.companion and outcome.complete:
                free = run(specs, plan.companion_plan(), out, jobs=jobs, executor=args.executor,
                           git=git, trial_timeout=args.trial_timeout)
        except UsageError as exc:
            print(f"{parser.prog}: error: {exc}", file=sys.stderr)
            return 2
        report_warnings(prog, outcome)
        if free is not None:
            report_warnings(prog, free)
        cfg["run"] = {"new_trials": outcome.new, "reused_trials": outcome.reused,
                      "workers": outcome.workers, "wall_s": round(outcome.wall_s, 2),
                      "complete": outcome.complete}
        if free is not None:
            cfg["run"]["companion"] = {"new_trials": free.new, "reused_trials": free.reused,
                                       "workers": free.workers, "wall_s": round(free.wall_s, 2),
                                       "complete": free.complete}
        finish(cfg["provenance"])
        write_json(out / "config.json", cfg)
        if not outcome.complete:
            return report_incomplete(prog, outcome)
        if free is not None and not free.complete:
            return report_incomplete(prog, free)
        write_table5(out, cfg, specs, plan, sc, outcome, free)
    print(f"{prog}: {outcome.new} trial(s) run, {outcome.reused} reused; wrote "
          f"{out / 'table5.csv'}, table5.md, table5.png, config.json")
    return 0


def write_table5(out: Path, cfg: dict, specs: list[ControllerSpec], plan: RunPlan, sc, outcome,
                 free_outcome=None) -> None:
    """table5.csv, table5.md and table5.png from the run's records (``free_outcome``: the
    companion runs, :meth:`RunPlan.companion_plan`)."""
    recs = plan_records(outcome, specs, plan.trials)
    free = plan_records(free_outcome, specs, plan.trials) if free_outcome is not None else None
    by_name = {s.name: s for s in specs}
    norm_spec = next((by_name[n] for n in ASMC_NAMES if n in by_name), None)
    norm = recs[norm_spec.key] if norm_spec else None
    stats = {s.key: {**summarize(recs[s.key], norm),
                     **summarize_tracking(recs[s.key], free[s.key] if free else None)}
             for s in specs}
    rows = [{"method": s.label, **stats[s.key]} for s in specs]
    write_csv(out / "table5.csv", rows, CSV_COLUMNS)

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
               f"Table 5 trials: {sc.id} (seed {plan.seed}, {plan.trials} trials)", sc.d_safe,
               free)


if __name__ == "__main__":
    raise SystemExit(main())
