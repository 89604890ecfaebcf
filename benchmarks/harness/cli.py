"""Command-line helpers shared by the Monte Carlo commands (Table 5, Table 4, studies).

One-line argparse errors with exit status 2, the options every table command takes
(``--trials --seed --scenario --jobs --out --quick --executor``), ``--params NAME=JSON``, and
the run plan those options define.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .records import OutDirBusy, OutDirLock
from .runner import MAX_JOBS, RunPlan, UsageError
from .seeds import EVAL_SEED
from .workers import DEFAULT_TRIAL_TIMEOUT, MAX_TRIAL_TIMEOUT

__all__ = ["QUICK_OVERRIDES", "QUICK_TRIALS", "DEFAULT_SCENARIO", "MAX_TRIALS", "OneLineParser",
           "positive_int", "nonneg_int", "bounded_int", "timeout_seconds", "add_common_arguments",
           "add_companion_argument", "out_dir", "parse_params", "resolve_plan", "report_incomplete",
           "report_warnings", "hold_out_dir", "run_settings"]

#: Largest ``--trials``: a thousand times the article's 100, far below what exhausts memory.
MAX_TRIALS = 100_000

#: The scenario change ``--quick`` makes (30 s instead of the full course).
QUICK_OVERRIDES = {"duration": 30.0}


QUICK_TRIALS = 3


DEFAULT_SCENARIO = "sports-boundary-v1"


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr and exit status 2."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer; got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1; got {v}")
    return v


def bounded_int(low: int, high: int):
    """An argparse type: an integer in ``[low, high]``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer; got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}; got {v}")
        if v > high:
            raise argparse.ArgumentTypeError(f"must be between {low} and {high}; got {v}")
        return v
    return parse


def timeout_seconds(text: str) -> float:
    """An argparse type: a per-trial time limit in (0, MAX_TRIAL_TIMEOUT] seconds."""
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds; got {text!r}") from None
    if not (math.isfinite(v) and 0 < v <= MAX_TRIAL_TIMEOUT):
        raise argparse.ArgumentTypeError(f"must be in (0, {MAX_TRIAL_TIMEOUT:g}] s; got {text}")
    return v


def nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer; got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0; got {v}")
    return v


def add_common_arguments(p: argparse.ArgumentParser, *, out: str, trials: int) -> None:
    """Options shared by Table 5 and Table 4."""
    p.add_argument("--trials", type=bounded_int(1, MAX_TRIALS), default=None,
                   help=f"Monte Carlo trials per controller, 1 to {MAX_TRIALS} (default {trials}; "
                        f"{QUICK_TRIALS} with --quick)")
    p.add_argument("--seed", type=nonneg_int, default=EVAL_SEED,
                   help=f"root seed; trial i is SeedSequence(seed).spawn(n)[i] (default {EVAL_SEED})")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"scenario id (default {DEFAULT_SCENARIO})")
    p.add_argument("--jobs", type=bounded_int(1, MAX_JOBS), default=None,
                   help=f"worker processes, 1 to {MAX_JOBS} (default: the CPUs available; never "
                        "more than the trials left to run)")
    p.add_argument("--trial-timeout", type=timeout_seconds, default=DEFAULT_TRIAL_TIMEOUT,
                   metavar="SECONDS",
                   help=f"per-trial time limit, counted once the controller is built; a trial "
                        "still running then is killed and recorded as failed, locally and with "
                        f"--executor alike (default {DEFAULT_TRIAL_TIMEOUT:g} s)")
    p.add_argument("--out", default=None,
                   help=f"output directory (default {out}; with --quick out/{Path(out).name}-quick, "
                        "a git-ignored scratch folder, so a quick look never overwrites results/)")
    p.add_argument("--quick", action="store_true",
                   help=f"scenario shortened to {QUICK_OVERRIDES['duration']:g} s and "
                        f"{QUICK_TRIALS} trials unless --trials is given")
    p.add_argument("--executor", default=None, metavar="ADDRESS",
                   help="run the trials on a Dask cluster, e.g. tcp://scheduler:8786 "
                        "(needs usvopt[distributed]; --jobs is then ignored)")


def add_companion_argument(p: argparse.ArgumentParser) -> None:
    """``--companion`` / ``--no-companion``: also run each trial's obstacle-free companion
    (``RunPlan.companion``), on by default.

    The companion (same draw, obstacles removed) gives the columns that measure tracking apart
    from avoidance (``ts_free``, ``e_rms_free``; benchmarks/README.md, "Reading Table 5"); it
    doubles each trial's cost, which ``--no-companion`` saves when only the avoidance columns
    matter.
    """
    p.add_argument("--companion", action=argparse.BooleanOptionalAction, default=True,
                   help="also run every trial's obstacle-free companion (same draw, obstacles "
                        "removed), for the ts_free and e_rms_free columns; doubles the cost "
                        "(default: on)")


def out_dir(args, default: str) -> str:
    """``--out``, or its default: ``default`` for a full run, ``out/<name>-quick`` for --quick."""
    if args.out is not None:
        return args.out
    return f"out/{Path(default).name}-quick" if args.quick else default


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
                   trials=int(trials), companion=bool(getattr(args, "companion", False)))
    try:
        sc = plan.scenario()
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if isinstance(sc, scenarios.FleetScenario):
        raise UsageError(f"scenario {args.scenario!r} has several vessels (a fleet scenario): it "
                         "runs with usvopt.fleet.simulate_fleet, not the single-vessel tables")
    if args.executor is not None and "://" not in args.executor:
        raise UsageError(f"--executor takes a Dask scheduler address such as tcp://host:8786; "
                         f"got {args.executor!r}")
    return plan, sc


def hold_out_dir(out: Path) -> OutDirLock:
    """Lock ``out`` for this run (:class:`OutDirLock`, held until the returned lock is exited).

    Raises
    ------
    UsageError
        Another run holds it (the message names its pid).
    """
    try:
        return OutDirLock(out).acquire()
    except OutDirBusy as exc:
        raise UsageError(str(exc)) from None


def run_settings(args, jobs: int) -> dict:
    """The harness settings of a run, for its ``config.json``."""
    from .rows import tuned_folder

    return {"trial_timeout_s": float(args.trial_timeout),
            "jobs_requested": jobs, "tuned_defaults": tuned_folder(args.scenario)}


def report_warnings(prog: str, outcome) -> None:
    """Print the ignored lines of ``trials.jsonl`` (one stderr line each)."""
    for w in outcome.warnings:
        print(f"{prog}: warning: {w}", file=sys.stderr)


def report_incomplete(prog: str, outcome) -> int:
    """Say what is missing and return the exit status (130 after Ctrl-C, else 1)."""
    for e in outcome.errors:
        print(f"{prog}: {e}", file=sys.stderr)
    print(f"{prog}: {outcome.missing} trial(s) not done ({outcome.new} run now); rerun the same "
          "command to resume", file=sys.stderr)
    return 130 if outcome.interrupted else 1
