"""The avoidance rows on TUNE_SEED trials: ``python -m benchmarks.studies.cbf_tune``.

The check behind the CBF filter's defaults and the passing-side fix (issue 18): runs the
``<tracker>-cbf`` rows, the plain ``<tracker>-apf`` rows they sit on, and the
``<tracker>-apf-side`` rows on the same TUNE_SEED trials of ``sports-boundary-v1`` (or of
``--scenario``, with that condition's tuned defaults as Table 5 gives them; never
EVAL_SEED: Table 5's), and reports per row the collisions (clearance < 0), the
safety-violation rate (d_min < d_safe) [%], the mean e_RMS [m] and its ratio to the plain APF
row of the same tracker over the same trials, and the cost per control step: the whole
controller call and, inside the same calls, the CBF filter alone (``time.perf_counter``
around ``CBFFilter.filter``; the simulator's own timer around ``controller.step``). Wall-clock
numbers on a shared machine: compare the filter's with the controller's of the same row.
Writes ``OUT/README.md`` and ``OUT/config.json`` (per row and per trial: the metrics, the
filter's fallback steps and active share). ``--plain-from DIR`` takes the plain APF rows
from an earlier run on the same scenario (its first ``--trials`` trials) instead of rerunning
them, and then also runs (or takes) the plain row of every side row. ``--apf JSON`` sets
APFParams fields of the side rows; their layer's own step is timed too (they run it in
Python; the plain rows run as compiled symbolic rollouts).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from benchmarks.harness import seeds
from benchmarks.harness.provenance import collect, finish, write_json

__all__ = ["main", "build_parser", "run_row"]

TRACKERS = ("asmc", "nftsmc", "fsmc", "aptsmc")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.cbf_tune",
                                description=__doc__.split("\n")[0])
    p.add_argument("--trackers", default=",".join(TRACKERS),
                   help="comma-separated trackers (rows <t>-apf, <t>-cbf; <t>-apf-side)")
    p.add_argument("--side-trackers", default="asmc,nftsmc,fsmc,aptsmc,rl",
                   help="trackers of the <t>-apf-side rows ('' for none)")
    p.add_argument("--trials", type=int, default=8,
                   help="TUNE_SEED trials FIRST..FIRST+N-1 (N <= 200)")
    p.add_argument("--first", type=int, default=0,
                   help="index of the first TUNE_SEED trial (default 0)")
    p.add_argument("--cbf", default=None, metavar="JSON",
                   help="CBFParams fields for the <t>-cbf rows (default: the registered ones)")
    p.add_argument("--front-apf", default=None, metavar="JSON",
                   help="APFParams fields of the layer in front of the <t>-cbf rows (default: "
                        "the registered ones)")
    p.add_argument("--apf", default=None, metavar="JSON",
                   help="APFParams fields for the <t>-apf-side rows (default: the registered ones)")
    p.add_argument("--scenario", default="sports-boundary-v1",
                   help="scenario id (default: the realistic sports-boundary-v1); in a scenario "
                        "with tuned defaults of its own (benchmarks.harness.rows.TUNED_CONDITIONS) "
                        "every row gets them, as in Table 5")
    p.add_argument("--jobs", type=int, default=1, help="rows run in parallel processes")
    p.add_argument("--plain-from", default=None, metavar="DIR",
                   help="take the plain <t>-apf rows from DIR/config.json of an earlier run on the "
                        "same trials and scenario fingerprint instead of rerunning them (their "
                        "closed loops do not depend on the CBF parameters)")
    p.add_argument("--out", default="results/table5/cbf/tune")
    return p


def _json_object(parser, text: str | None, option: str, what: str) -> dict | None:
    """``--option``'s JSON object (None when not given); exit 2 with one line otherwise."""
    if not text:
        return None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        parser.exit(2, f"cbf_tune: {option} is not JSON: {exc}\n")
    if not isinstance(obj, dict):
        parser.exit(2, f"cbf_tune: {option} must be a JSON object of {what} fields\n")
    return obj


def run_row(name: str, trials: int, cbf: dict | None = None, apf: dict | None = None,
            first: int = 0, scenario: str = "sports-boundary-v1",
            front: dict | None = None) -> dict:
    """Run one registered row on TUNE_SEED trials first..first+trials-1 of ``scenario``;
    metrics and timings (``cbf``: CBFParams fields of a ``-cbf`` row; ``apf``: APFParams
    fields of an ``-apf-side`` row; ``front``: APFParams fields of the layer in front of a
    ``-cbf`` row; the scenario's tuned defaults under all three, as Table 5 gives them,
    :func:`benchmarks.harness.rows.tuned_params`)."""
    import controllers
    from benchmarks.harness.rows import tuned_params
    from benchmarks.studies.collisions import time_calls
    from usvopt import scenarios
    from usvopt.metrics import evaluate
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = scenarios.make(scenario)
    out = {"name": name, "e_rms": [], "collision": [], "violation": [], "dmin": [],
           "controller_ms": [], "filter_ms": [], "layer_ms": [], "fallback_steps": 0,
           "active_pct": [], "fallback": []}
    for i in range(first, first + trials):
        kw = {"cbf": cbf} if cbf and name.endswith("-cbf") else {}
        if front and name.endswith("-cbf"):
            kw["tracker"] = {"apf": front}
        if apf and name.endswith("-apf-side"):
            kw = {"apf": apf}
        ctrl = controllers.make(name, VesselModel(), sc.dt, **tuned_params(name, scenario, kw))
        acc: list[float] = []
        filt = getattr(ctrl, "filter", None)
        if filt is not None:
            time_calls(filt, "filter", acc)
        lacc: list[float] = []
        layer = getattr(ctrl, "layer", None)
        if layer is not None and name.endswith("-apf-side"):
            # The side rows run the layer's Python step (no symbolic rollout): time it alone.
            time_calls(layer, "step", lacc)
        r = simulate(sc, ctrl, seed=seeds.TUNE_SEED, index=i)
        if lacc:
            out["layer_ms"].append(1e3 * float(np.mean(lacc)))
        m = evaluate(r, sc)
        for k in ("e_rms", "collision", "violation", "dmin"):
            out[k].append(float(m[k]))
        out["controller_ms"].append(1e3 * float(np.mean(r.compute_time)))
        if acc:
            out["filter_ms"].append(1e3 * float(np.mean(acc)))
            out["fallback"].append(int(np.nansum(r.telemetry["cbf_fallback"])))
            out["fallback_steps"] += out["fallback"][-1]
            out["active_pct"].append(100.0 * float(np.nanmean(r.telemetry["cbf_active"])))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import controllers

    trackers = [t.strip() for t in args.trackers.split(",") if t.strip()]
    side = [t.strip() for t in args.side_trackers.split(",") if t.strip()]
    if not 1 <= args.trials <= 200:
        parser.exit(2, f"cbf_tune: --trials must be in [1, 200]; got {args.trials}\n")
    if not 0 <= args.first <= 100_000:
        parser.exit(2, f"cbf_tune: --first must be in [0, 100000]; got {args.first}\n")
    indices = list(range(args.first, args.first + args.trials))
    names = [f"{t}-{k}" for t in trackers for k in ("apf", "cbf")] + [f"{t}-apf-side" for t in side]
    for n in names:
        if n not in controllers.REGISTRY:
            parser.exit(2, f"cbf_tune: unknown controller {n!r}\n")
    cbf = _json_object(parser, args.cbf, "--cbf", "CBFParams")
    apf = _json_object(parser, args.apf, "--apf", "APFParams")
    front = _json_object(parser, args.front_apf, "--front-apf", "APFParams")
    from usvopt import scenarios

    if args.scenario not in scenarios.ids():
        parser.exit(2, f"cbf_tune: unknown scenario {args.scenario!r}; known: "
                       f"{', '.join(scenarios.ids())}\n")
    sc = scenarios.make(args.scenario)
    reused = {}
    if args.plain_from:
        try:
            prev = json.loads((Path(args.plain_from) / "config.json").read_text())
        except (OSError, json.JSONDecodeError) as exc:
            parser.exit(2, f"cbf_tune: --plain-from: cannot read config.json: {exc}\n")
        if (prev.get("scenario", {}).get("fingerprint") != sc.fingerprint()
                or not set(indices) <= set(prev.get("seed", {}).get("indices", []))):
            parser.exit(2, "cbf_tune: --plain-from: that run's scenario fingerprint "
                           "differs or it lacks some of the trials asked for\n")
        # Positions of the trials asked for in that run.
        pos = [prev["seed"]["indices"].index(i) for i in indices]
        # The plain rows asked for, and those the side rows' ratio needs.
        wanted = set(names) | {f"{t}-apf" for t in side}
        for row in prev["rows"]:
            if row["row"].endswith("-apf") and row["row"] in wanted:
                pt = row["per_trial"]
                reused[row["row"]] = {
                    "name": row["row"],
                    # The trials asked for, picked from that run's.
                    **{k: [pt[k][j] for j in pos] for k in ("e_rms", "collision", "violation", "dmin")},
                    "controller_ms": [row["controller_ms"]], "filter_ms": [], "layer_ms": [],
                    "fallback_steps": 0, "active_pct": [], "fallback": []}
    from benchmarks.harness.rows import TUNED_CONDITIONS, tuned_folder

    info = collect("benchmarks.studies.cbf_tune", argv)
    load = os.getloadavg()
    if args.plain_from:
        # The side rows' plain baselines (their e_RMS ratio): from --plain-from, else run.
        names = [f"{t}-apf" for t in side if f"{t}-apf" not in names] + names
    todo = [n for n in names if n not in reused]
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            rows = dict(zip(todo, pool.map(run_row, todo, [args.trials] * len(todo),
                                           [cbf] * len(todo), [apf] * len(todo),
                                           [args.first] * len(todo),
                                           [args.scenario] * len(todo),
                                           [front] * len(todo))))
    else:
        rows = {n: run_row(n, args.trials, cbf, apf, args.first, args.scenario, front)
                for n in todo}
    rows = {n: reused[n] if n in reused else rows[n] for n in names}
    head = ("| row | trials | collisions | violation [%] | e_RMS [m] | plain APF e_RMS [m] | ratio | "
            "d_min mean [m] | controller [ms/step] | CBF filter [ms/step] | filter active [%] | "
            "fallback steps | APF layer [ms/step] |")
    lines = [head, "|" + "---|" * 13]
    summary = []
    for n, r in rows.items():
        base = n.replace("-cbf", "-apf").replace("-apf-side", "-apf")
        ref = rows.get(base)
        e = float(np.mean(r["e_rms"]))
        e_ref = float(np.mean(ref["e_rms"])) if ref is not None and ref is not r else None
        s = {"row": n, "trials": len(r["e_rms"]), "collisions": int(sum(r["collision"])),
             "violation_pct": 100.0 * float(np.mean(r["violation"])), "e_rms": e,
             "e_rms_plain_apf": e_ref, "ratio": e / e_ref if e_ref else None,
             "dmin": float(np.mean(r["dmin"])), "controller_ms": float(np.mean(r["controller_ms"])),
             "filter_ms": float(np.mean(r["filter_ms"])) if r["filter_ms"] else None,
             "layer_ms": float(np.mean(r["layer_ms"])) if r["layer_ms"] else None,
             "active_pct": float(np.mean(r["active_pct"])) if r["active_pct"] else None,
             "fallback_steps": r["fallback_steps"] if r["filter_ms"] else None,
             "per_trial": {k: r[k] for k in ("e_rms", "collision", "violation", "dmin", "fallback",
                                              "active_pct") if r[k]}}
        summary.append(s)

        def f(v, fmt):
            return "" if v is None else format(v, fmt)

        lines.append(f"| {n} | {s['trials']} | {s['collisions']} | {s['violation_pct']:.0f} | "
                     f"{e:.3f} | {f(e_ref, '.3f')} | {f(s['ratio'], '.3f')} | {s['dmin']:.3f} | "
                     f"{s['controller_ms']:.3f} | {f(s['filter_ms'], '.4f')} | "
                     f"{f(s['active_pct'], '.1f')} | {f(s['fallback_steps'], 'd')} | "
                     f"{f(s['layer_ms'], '.4f')} |")
        print(lines[-1], flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "config.json", {
        **finish(info), "seed": {"TUNE_SEED": seeds.TUNE_SEED, "indices": indices},
        "scenario": {"id": sc.id, "fingerprint": sc.fingerprint()},
        "load_average_at_start": list(load), "cpu_count": os.cpu_count(), "rows": summary})
    text = ["# The avoidance rows on TUNE_SEED trials", "",
            f"Command: `{info['command']}` (git {info['git_revision']}). TUNE_SEED "
            f"({seeds.TUNE_SEED}) trials {indices[0]}..{indices[-1]} of `{sc.id}` (fingerprint "
            f"{sc.fingerprint()}), default parameters of every row"
            + (f" (the tuned defaults of `{tuned_folder(sc.id)}`)" if sc.id in TUNED_CONDITIONS
               else "")
            + (f" except the CBF rows' `{json.dumps(cbf)}`" if cbf else "")
            + (f" and the side rows' `{json.dumps(apf)}`" if apf else "")
            + (f"; the plain APF rows {sorted(reused)} (their times too) taken from "
               f"`{args.plain_from}`" if reused else "")
            + ". ratio: e_RMS over the plain `<tracker>-apf` row's on the same trials. Times: "
            "mean per control step, the whole controller call (the simulator's timer) and the "
            "CBF filter (or the side rows' APF layer) alone inside the same calls (wall clock, "
            "shared machine: load average "
            f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} over {os.cpu_count()} cores at the "
            "start).", "", *lines]
    (out / "README.md").write_text("\n".join(text) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
