"""Which assumption moves which method: the 2 x 2 x 2 grid of conditions (issue 17).

    python -m benchmarks.conditions [--controllers NAMES] [--params NAME=JSON] [--trials N]
                                    [--seed S] [--scenario ID] [--jobs J] [--out DIR] [--quick]
                                    [--executor tcp://host:port]

Three assumptions separate our Table 5 scene (``sports-boundary-v1``) from the article's stated
setting (``sports-boundary-article-v1``, Section 4.1 of the article): sensor noise, actuator
limits, and the perturbed plant. Each is a factor with two levels, on (the scenario as
registered) or off (a ``scenarios.make`` override, :data:`FACTORS`):

==========  ==========================  =========================================
factor      off = override              what "off" means
==========  ==========================  =========================================
noise       ``noise=None``              full-state feedback, no sensor noise
saturation  ``saturation=False``        no actuator limits
plant       ``uncertainty=None``        the true plant is the nominal model (Set B)
==========  ==========================  =========================================

The eight cells (:func:`cells`) are eight :class:`benchmarks.harness.RunPlan` of the same scenario
id, seed and trial count, differing only in those overrides. Every other part of a draw (initial
error, waves, bias and current, obstacles, controller seed) comes from its own child stream of
``SeedSequence(seed).spawn(n)[i]``, so trial i of every cell is the same draw (paired trials);
with noise on, the noise sequence of trial i is the same in every cell, and with the plant on,
so is the perturbed plant. All cells run through the harness's runner into one
``trials.jsonl`` (the cell's fingerprint keeps their records apart; a rerun resumes).

Outputs in DIR (default ``results/conditions``): ``conditions.csv`` (one row per cell and
method: the Table 5 statistics of :func:`benchmarks.harness.summarize`, raw J_ch [N/s] since
the normalising row may not be in the run, and the tracking columns of
:func:`benchmarks.harness.summarize_tracking`), ``main_effects.csv`` (per factor, method and
metric: the mean over the four cells with the factor on minus the mean over the four with it
off, the classic two-level main effect, :func:`main_effects`), ``conditions.md``,
``conditions.png`` and ``config.json``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .harness import (
    MAX_JOBS, hold_out_dir, report_warnings, run_settings, write_started_config,
    ControllerSpec, OneLineParser, RunPlan, UsageError, add_common_arguments, check_out_dir,
    default_jobs, failures_md, finish, footer_md, git_label, make_config, num, out_dir,
    parse_params, plan_records, pm, prepare, report_incomplete, resolve_plan, run, summarize,
    summarize_tracking, write_csv, write_json,
)
from .harness.rows import tuned_params

__all__ = ["FACTORS", "Cell", "cells", "cell_plans", "DEFAULT_CONTROLLERS", "METRICS",
           "main_effects", "build_parser", "main"]

MODULE = "benchmarks.conditions"
DEFAULT_OUT = "results/conditions"
DEFAULT_TRIALS = 30
#: The default rows: the four sliding-mode rows and NMPC.
DEFAULT_CONTROLLERS = ("aptsmc-apf", "asmc-apf", "nftsmc-apf", "fsmc-apf", "nmpc")

#: Factor name -> the ``scenarios.make`` overrides that turn it off.
FACTORS: dict[str, dict] = {
    "noise": {"noise": None},
    "saturation": {"saturation": False},
    "plant": {"uncertainty": None},
}

#: Metrics of the tables and of the main effects: (summary key, label, unit, decimals).
METRICS = (
    ("e_rms_mean", "e_RMS", "m", 3), ("e_max_mean", "e_max", "m", 3), ("ts_mean", "T_s", "s", 2),
    ("violation_pct", "violations", "%", 0), ("j_ch", "J_ch", "N/s", 2),
    ("e_rms_track_mean", "e_RMS (track)", "m", 3), ("sat_pct", "sat", "%", 1),
)


@dataclass(frozen=True)
class Cell:
    """One cell of the grid: which factors are on.

    Attributes
    ----------
    levels : tuple of (str, bool)
        ``(factor, on)`` in :data:`FACTORS` order.
    """

    levels: tuple

    @property
    def name(self) -> str:
        """E.g. ``noise+ saturation- plant+``."""
        return " ".join(f"{f}{'+' if on else '-'}" for f, on in self.levels)

    def on(self, factor: str) -> bool:
        return dict(self.levels)[factor]

    @property
    def overrides(self) -> dict:
        """The scenario overrides of this cell (empty when every factor is on)."""
        out: dict = {}
        for f, on in self.levels:
            if not on:
                out.update(FACTORS[f])
        return out


def cells() -> list[Cell]:
    """The 2^3 cells, all factors on first (the scenario as registered), all off last."""
    names = list(FACTORS)
    return [Cell(tuple(zip(names, lv))) for lv in itertools.product((True, False), repeat=len(names))]


def cell_plans(base: RunPlan) -> list[tuple[Cell, RunPlan]]:
    """Each cell's plan: ``base`` (scenario, seed, trials, e.g. ``--quick``'s overrides) with
    the cell's overrides added."""
    return [(c, RunPlan(scenario_id=base.scenario_id, overrides={**base.overrides, **c.overrides},
                        seed=base.seed, trials=base.trials)) for c in cells()]


def main_effects(values: dict[str, float]) -> dict[str, float]:
    """Main effect of each factor: mean over the cells with it on minus mean over those off.

    Parameters
    ----------
    values : dict
        Cell name -> a statistic of one method in that cell (NaN where undefined).

    Returns
    -------
    dict
        Factor -> effect (NaN when a half has no finite value).
    """
    out = {}
    for f in FACTORS:
        on = [v for c in cells() if c.on(f) and math.isfinite(v := values.get(c.name, math.nan))]
        off = [v for c in cells() if not c.on(f) and math.isfinite(v := values.get(c.name, math.nan))]
        out[f] = float(np.mean(on) - np.mean(off)) if on and off else math.nan
    return out


# ---------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m benchmarks.conditions",
                      description="Table 5 statistics over the 2 x 2 x 2 grid noise x actuator "
                                  "limits x plant perturbation, on paired trials.")
    p.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                   help=f"comma-separated controllers (default {','.join(DEFAULT_CONTROLLERS)})")
    p.add_argument("--params", action="append", default=[], metavar="NAME=JSON",
                   help="parameters of one controller as a JSON object (repeatable)")
    add_common_arguments(p, out=DEFAULT_OUT, trials=DEFAULT_TRIALS)
    return p


def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.conditions``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    prog = "conditions"
    try:
        base, sc = resolve_plan(args, DEFAULT_TRIALS)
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
        off = [f for f, ov in FACTORS.items()
               if all(getattr(sc, k) == v for k, v in ov.items())]
        if off:
            raise UsageError(f"scenario {sc.id} has {', '.join(off)} off already; the grid "
                             "needs a scenario with every factor on (e.g. sports-boundary-v1)")
        specs = [prepare(n, tuned_params(n, sc.id, params.get(n)), dt=sc.dt) for n in names]
        plans = cell_plans(base)
        for _c, cp in plans:
            try:
                cp.scenario()
            except ValueError as exc:
                raise UsageError(str(exc)) from None
        out = check_out_dir(out_dir(args, DEFAULT_OUT))
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    jobs = min(args.jobs or default_jobs(), MAX_JOBS)
    cell_cfg = [{"cell": c.name, "overrides": cp.overrides,
                 "fingerprint": cp.scenario().fingerprint()} for c, cp in plans]
    try:
        lock = hold_out_dir(out)
    except UsageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    with lock:
        cfg = make_config(MODULE, argv, base, sc, specs, jobs=jobs, executor=args.executor,
                          quick=args.quick, extra={"factors": FACTORS, "cells": cell_cfg,
                                                   **run_settings(args, jobs)})
        git = git_label(cfg["provenance"]["git"])
        outcomes = {}
        try:
            for c, cp in plans:
                # config.json is written once the first cell's workers are up (a failed start
                # leaves an existing run's config untouched).
                o = outcomes[c.name] = run(
                    specs, cp, out, jobs=jobs, executor=args.executor, git=git,
                    trial_timeout=args.trial_timeout,
                    on_start=(lambda o: write_started_config(out, cfg, o)) if not outcomes else None)
                if not o.complete:
                    break
        except UsageError as exc:
            print(f"{parser.prog}: error: {exc}", file=sys.stderr)
            return 2
        for o in outcomes.values():
            report_warnings(prog, o)
        cfg["run"] = {name: {"new_trials": o.new, "reused_trials": o.reused,
                             "wall_s": round(o.wall_s, 2), "complete": o.complete}
                      for name, o in outcomes.items()}
        finish(cfg["provenance"])
        write_json(out / "config.json", cfg)
    for o in outcomes.values():
        if not o.complete:
            return report_incomplete(prog, o)
    write_conditions(out, cfg, specs, plans, outcomes, sc)
    new = sum(o.new for o in outcomes.values())
    reused = sum(o.reused for o in outcomes.values())
    print(f"{prog}: {new} trial(s) run, {reused} reused; wrote {out / 'conditions.csv'}, "
          "main_effects.csv, conditions.md, conditions.png, config.json")
    return 0


# ---------------------------------------------------------------------- outputs
CSV_COLUMNS = ("cell", *FACTORS, "method", "n_trials", "n_failed", "e_rms_mean", "e_rms_std",
               "e_max_mean", "e_max_std", "ts_mean", "ts_std", "n_settled", "dmin_mean",
               "violation_pct", "j_ch", "j_tau", "e_rms_track_mean", "e_rms_track_std", "sat_pct")


def cell_stats(specs: list[ControllerSpec], plans, outcomes) -> dict:
    """``(cell name, spec key) -> statistics`` (raw J_ch and J_tau, no normalising row)."""
    out = {}
    for c, cp in plans:
        recs = plan_records(outcomes[c.name], specs, cp.trials)
        for s in specs:
            out[(c.name, s.key)] = {**summarize(recs[s.key]), **summarize_tracking(recs[s.key])}
    return out


def write_conditions(out: Path, cfg: dict, specs: list[ControllerSpec], plans, outcomes, sc) -> None:
    """conditions.csv, main_effects.csv, conditions.md and conditions.png."""
    stats = cell_stats(specs, plans, outcomes)
    rows = []
    for c, _cp in plans:
        for s in specs:
            rows.append({"cell": c.name, **{f: int(c.on(f)) for f in FACTORS}, "method": s.label,
                         **stats[(c.name, s.key)]})
    write_csv(out / "conditions.csv", rows, CSV_COLUMNS)
    effects = {}
    eff_rows = []
    for s in specs:
        for key, _lab, _unit, _nd in METRICS:
            e = main_effects({c.name: stats[(c.name, s.key)][key] for c, _ in plans})
            effects[(s.key, key)] = e
            eff_rows.append({"method": s.label, "metric": key, **e})
    write_csv(out / "main_effects.csv", eff_rows, ("method", "metric", *FACTORS))

    n = plans[0][1].trials
    L = [f"# Conditions grid: `{sc.id}`, noise x actuator limits x plant perturbation, "
         f"seed {cfg['seed']}, {n} paired trials per cell", "",
         "Each cell is the scenario with the factors marked `-` turned off (noise: full-state "
         "feedback; saturation: no actuator limits; plant: the nominal plant); trial i is the "
         "same draw in every cell. Values: mean over the completed trials (± sample standard "
         "deviation for e_RMS); T_s over the trials that settled before the first APF "
         "activation; J_ch raw [N/s]; e_RMS (track): error to the reference the tracker was "
         "given; sat: % of steps at an actuator limit.", ""]
    for s in specs:
        L += [f"## {s.label}", "",
              "| Cell | " + " | ".join(f"{lab} [{unit}]" for _k, lab, unit, _nd in METRICS)
              + " | failed |", "|---" * (len(METRICS) + 2) + "|"]
        for c, _cp in plans:
            st = stats[(c.name, s.key)]
            cells_ = []
            for key, _lab, _unit, nd in METRICS:
                if key == "e_rms_mean":
                    cells_.append(pm(st["e_rms_mean"], st["e_rms_std"], nd))
                else:
                    cells_.append(num(st[key], nd))
            L.append(f"| {c.name} | " + " | ".join(cells_) + f" | {st['n_failed']}/{st['n_trials']} |")
        L.append("")
    L += ["## Main effects", "",
          "Per factor: mean over the four cells with it on minus the mean over the four with it "
          "off (positive: the assumption's presence raises the metric).", "",
          "| Method | Metric | " + " | ".join(FACTORS) + " |", "|---" * (len(FACTORS) + 2) + "|"]
    for s in specs:
        for key, lab, unit, nd in METRICS:
            e = effects[(s.key, key)]
            L.append(f"| {s.label} | {lab} [{unit}] | "
                     + " | ".join("n/a" if not math.isfinite(e[f]) else f"{e[f]:+.{nd + 1}f}"
                                  for f in FACTORS) + " |")
    L += ["", "## Failed trials", ""]
    all_recs = []
    fail_rows = []
    for c, cp in plans:
        recs = plan_records(outcomes[c.name], specs, cp.trials)
        for s in specs:
            fail_rows.append((f"{s.label} ({c.name})", recs[s.key]))
            all_recs += [r for r in recs[s.key] if r is not None]
    L += failures_md(fail_rows)
    L.append("")
    L += footer_md(cfg, all_recs)
    (out / "conditions.md").write_text("\n".join(L) + "\n", encoding="utf-8")
    conditions_png(out / "conditions.png", specs, plans, stats,
                   f"Conditions grid: {sc.id} (seed {cfg['seed']}, {n} trials per cell)")


def conditions_png(path: Path, specs, plans, stats, title: str) -> None:
    """Grouped bars: per metric, each method's value in each cell."""
    from usvopt.plotting import new_figure

    shown = [m for m in METRICS if m[0] in ("e_rms_mean", "e_max_mean", "violation_pct", "j_ch",
                                            "e_rms_track_mean", "sat_pct")]
    fig = new_figure(figsize=(15, 8), layout="constrained")
    axs = fig.subplots(2, 3).ravel()
    names = [c.name for c, _ in plans]
    x = np.arange(len(names))
    w = 0.8 / max(1, len(specs))
    for ax, (key, lab, unit, _nd) in zip(axs, shown):
        for k, s in enumerate(specs):
            v = [stats[(c, s.key)][key] for c in names]
            ax.bar(x + (k - (len(specs) - 1) / 2) * w, v, w, label=s.label)
        ax.set_xticks(x, [n.replace(" ", "\n") for n in names], fontsize=7)
        ax.set_ylabel(f"{lab} [{unit}]")
        ax.grid(True, axis="y", alpha=0.3)
    axs[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
