"""Simulator overhead of one closed-loop run: ``python -m benchmarks.studies.sim_overhead``.

Runs ``ctpd`` (the cheapest registered controller) closed loop on ``sports-boundary-v1``
(EVAL_SEED trial 0, 120 s, all obstacles) at each requested control rate and reports the
wall time of :func:`usvopt.simulate.simulate`, the time spent inside the controller's
``step`` (the simulator's own ``time.perf_counter`` around each call) and their difference,
the simulator's overhead: plant integration (RK4 at the 10 ms base period, a CasADi
``mapaccum`` between control instants), waves, bias, current, sensor noise, obstacle
snapshots, observation building, bookkeeping. Each rate is run ``--repeats`` times after
one warm-up run and the median is reported. With ``--out DIR`` the table is written to
``DIR/README.md`` with ``DIR/config.json``.

``--rows asmc-apf,fsmc-apf,...`` also times whole trials of registered controllers (default
parameters, built as the Table 5 harness builds them; simulator and controller together, as
:func:`usvopt.simulate.simulate` runs them): ``--trials`` trials each (EVAL_SEED indices 0, 1,
...) after a warm-up, wall and CPU time (``time.process_time``) per trial. ``--baseline DIR``
times the same rows with the code of another checkout (e.g. ``git archive <rev> | tar -x -C
DIR``) in alternating subprocesses, ``--rounds`` times each, so that both see the same machine
load; the CPU time is the fairer comparison on a loaded machine. The rows table says which
trials ran as the compiled symbolic rollout (usvopt/README.md §3) and which stepped the
controller from Python.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import provenance, seeds

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.sim_overhead",
                                description=__doc__.split("\n")[0])
    p.add_argument("--rates", default="20,100",
                   help="control rates [Hz], comma-separated, each a divisor of 100 (default 20,100)")
    p.add_argument("--repeats", type=int, default=5, help="timed runs per rate (default 5)")
    p.add_argument("--out", default=None, help="also write README.md and config.json here")
    p.add_argument("--rows", default="",
                   help="registered controllers whose whole trials to time, comma-separated")
    p.add_argument("--trials", type=int, default=3, help="timed trials per row and round (default 3)")
    p.add_argument("--rounds", type=int, default=1,
                   help="measurements per code tree, alternating with --baseline (default 1)")
    p.add_argument("--baseline", default=None,
                   help="another checkout of the project to time the rows with, for comparison")
    p.add_argument("--baseline-label", default=None,
                   help="what the baseline is (e.g. its git revision), for the record")
    return p


#: Times --trials trials of each row with the code of the current directory's tree (run in a
#: subprocess with that tree first on sys.path; uses only APIs every version has).
_ROW_TIMER = """
import json, sys, time
try:
    from benchmarks.harness import runner, seeds
except ImportError:  # a checkout from before benchmarks/harness/
    from benchmarks import runner, seeds
from usvopt.simulate import simulate
try:
    from usvopt.simulate import prepare  # the rollout's build, outside the timed trials
except ImportError:  # a checkout from before the symbolic step
    prepare = None
rows, trials = sys.argv[1].split(","), int(sys.argv[2])
sc = runner.get_scenario("sports-boundary-v1", {})
out = {}
for name in rows:
    spec = runner.prepare(name, None, dt=sc.dt)
    ctrl = runner.get_controller(spec.name, spec.params, spec.hash, sc.dt)
    if prepare is not None:
        prepare(sc, ctrl)
    simulate(sc, ctrl, seeds.EVAL_SEED, index=0)
    wall, cpu, status = [], [], []
    for i in range(trials):
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate(sc, ctrl, seeds.EVAL_SEED, index=i)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
        status.append(res.status)
    parts = [ctrl, ctrl.inner] if hasattr(ctrl, "inner") else [ctrl]
    offer = getattr(ctrl, "symbolic_step", None)
    out[name] = {"wall_s": wall, "cpu_s": cpu, "status": status, "params_hash": spec.hash,
                 "compiled": [getattr(c, "compiled", None) for c in parts],
                 "rollout": bool(callable(offer) and offer() is not None)}
print(json.dumps(out))
"""


def time_rows(tree: str | Path, rows: list[str], trials: int) -> dict:
    """Per-trial wall and CPU time of ``rows`` with the code of checkout ``tree`` (a subprocess)."""
    tree = str(Path(tree).resolve())
    env = dict(os.environ, PYTHONPATH=tree)
    proc = subprocess.run([sys.executable, "-c", _ROW_TIMER, ",".join(rows), str(trials)],
                          cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"timing the rows in {tree} failed: {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rates = [float(r) for r in args.rates.split(",") if r.strip()]
    except ValueError:
        parser.exit(2, f"sim_overhead: --rates must be numbers; got {args.rates!r}\n")
    if args.repeats < 1:
        parser.exit(2, f"sim_overhead: --repeats must be >= 1; got {args.repeats}\n")
    if args.trials < 1 or args.rounds < 1:
        parser.exit(2, f"sim_overhead: --trials and --rounds must be >= 1; got {args.trials}, "
                       f"{args.rounds}\n")
    row_names = [r.strip() for r in args.rows.split(",") if r.strip()]
    if row_names:
        import controllers

        unknown = [r for r in row_names if r not in controllers.REGISTRY]
        if unknown:
            parser.exit(2, f"sim_overhead: --rows: unknown controller(s) {', '.join(unknown)}; "
                           f"registered: {', '.join(controllers.REGISTRY)}\n")
    if args.baseline is not None and not (Path(args.baseline) / "usvopt" / "simulate.py").is_file():
        parser.exit(2, f"sim_overhead: --baseline {args.baseline!r} is not a checkout of the project\n")
    import controllers
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = scenarios.make("sports-boundary-v1")
    model = VesselModel()
    steps = []
    for rate in rates:
        k = 1.0 / (rate * sc.dt)
        if rate <= 0 or abs(k - round(k)) > 1e-9:
            parser.exit(2, f"sim_overhead: --rates: {rate:g} Hz is not 1 / (n x {sc.dt:g} s)\n")
        steps.append(int(round(k)))
    load = os.getloadavg()
    rows = ["| control rate [Hz] | controller calls | run wall [s] | inside step [s] | simulator overhead [s] | overhead per base step [us] |",
            "|---|---|---|---|---|---|"]
    print("\n".join(rows))
    measured = []
    for rate, ps in zip(rates, steps):
        ctrl = controllers.make("ctpd", model, sc.dt, period_steps=ps)
        simulate(sc, ctrl, seed=seeds.EVAL_SEED, index=0)  # warm-up (first-call allocations)
        walls, inside = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = simulate(sc, ctrl, seed=seeds.EVAL_SEED, index=0)
            walls.append(time.perf_counter() - t0)
            inside.append(float(res.compute_time.sum()))
        wall, ins = float(np.median(walls)), float(np.median(inside))
        over = float(np.median(np.subtract(walls, inside)))
        n_base = len(res.t) - 1
        measured.append({"rate_hz": rate, "period_steps": ps, "calls": len(res.compute_time),
                         "wall_s": walls, "inside_step_s": inside, "overhead_s_median": over})
        rows.append(f"| {rate:g} | {len(res.compute_time)} | {wall:.3f} | {ins:.3f} | {over:.3f} | "
                    f"{over / n_base * 1e6:.1f} |")
        print(rows[-1], flush=True)
    trees = {"this": Path.cwd()}
    if args.baseline is not None:
        trees = {"baseline": Path(args.baseline), **trees}
    timed: dict[str, dict[str, dict]] = {}
    row_lines: list[str] = []
    if row_names:
        try:
            for _ in range(args.rounds):
                for label, tree in trees.items():
                    got = time_rows(tree, row_names, args.trials)
                    for name, rec in got.items():
                        acc = timed.setdefault(label, {}).setdefault(
                            name, {"wall_s": [], "cpu_s": [], "status": [], "compiled": None})
                        for k in ("wall_s", "cpu_s", "status"):
                            acc[k] += rec[k]
                        acc["compiled"] = rec["compiled"]
                        acc["rollout"] = rec.get("rollout", False)
                        acc["params_hash"] = rec["params_hash"]
        except RuntimeError as exc:
            parser.exit(2, f"sim_overhead: {exc}\n")
        row_lines = _rows_table(timed, row_names)
        print("\n".join(row_lines))
    load_end = os.getloadavg()
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        info = provenance.collect("benchmarks.studies.sim_overhead", argv)
        config = {**info, "seed": {"EVAL_SEED": seeds.EVAL_SEED, "index": 0},
                  "scenario": {"id": sc.id, "version": sc.version, "fingerprint": sc.fingerprint(),
                               "duration": sc.duration},
                  "repeats": args.repeats, "load_average_at_start": list(load),
                  "load_average_at_end": list(load_end), "measured": measured}
        if row_names:
            config["rows"] = {"names": row_names, "trials_per_round": args.trials,
                              "rounds": args.rounds,
                              "baseline": (None if args.baseline is None else
                                           {"path": str(args.baseline), "label": args.baseline_label}),
                              "timed": timed}
        provenance.write_json(out / "config.json", provenance.finish(config))
        text = ["# Simulator overhead of one 120 s closed-loop run", "",
                f"Command: `{info['command']}` (git {provenance.git_label(info['git'])}). "
                f"`ctpd` on `{sc.id}` (all obstacles, disturbances and noise), EVAL_SEED trial 0, "
                f"{sc.duration:g} s at a {sc.dt * 1e3:g} ms base period; medians of "
                f"{args.repeats} runs after a warm-up. Overhead = wall time of `simulate` minus the "
                "time inside `controller.step`. Load average at the start "
                f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} on {os.cpu_count()} cores.", "",
                *rows]
        if row_names:
            base = ""
            if args.baseline is not None:
                base = (f" against the baseline {args.baseline_label or args.baseline} (the same "
                        "measurement run with that checkout's code in alternating subprocesses)")
            text += ["", "## Whole trials of registered controllers", "",
                     f"Default parameters, `{sc.id}`, EVAL_SEED trials 0-{args.trials - 1}, each "
                     f"timed {args.rounds} time(s) after a warm-up trial{base}; medians over all "
                     "timed trials. CPU = `time.process_time` of the trial (simulator and "
                     "controller), the fairer figure when other jobs share the cores. Load "
                     f"average {load[0]:.2f} at the start and {load_end[0]:.2f} at the end on "
                     f"{os.cpu_count()} cores.", "", *row_lines, "",
                     "The machine was shared with other jobs while this ran (the load averages "
                     "above): wall times are inflated by waiting for a core, and CPU times "
                     "somewhat by the shared caches, so compare the two code trees' ratio, "
                     "measured side by side, rather than the absolute times.", "",
                     "Speed work here changes no closed loop: the trials give the same records "
                     "as the baseline bit for bit (every metric except `compute_ms_*` and "
                     "`wall_s`, the histories of state and force, the telemetry); "
                     "tests/controllers/test_compiled_apf.py checks the compiled APF layer "
                     "against CasADi's VM, tests/controllers/test_symbolic_step.py the "
                     "rollout against the step-by-step loop. Column `closed loop`: `rollout` "
                     "where the controller offers a symbolic step and the whole trial runs as "
                     "a compiled closed-loop rollout (usvopt/README.md §3, \"The symbolic "
                     "step\"; its time column is each call replayed through the compiled "
                     "controller step), `step` where the simulator calls `controller.step` "
                     "from Python. Column `compiled (layer/law)`: whether the "
                     "APF layer's step and the tracker's law run as compiled C (`n/a`: the "
                     "code has no such switch; the rollout compiles the layer and the law "
                     "together, whatever this column says)."]
        (out / "README.md").write_text("\n".join(text) + "\n")
    return 0


def _rows_table(timed: dict, names: list[str]) -> list[str]:
    """Markdown table of the per-trial medians (and the ratios to the baseline, if timed)."""
    has_base = "baseline" in timed
    head = ("| controller | closed loop (this) | compiled (layer/law) | this: wall [s] | "
            "this: CPU [s] |")
    sep = "|---|---|---|---|---|"
    if has_base:
        head += " baseline: wall [s] | baseline: CPU [s] | CPU ratio baseline / this |"
        sep += "---|---|---|"
    lines = [head, sep]
    for name in names:
        t = timed["this"][name]
        comp = "/".join("n/a" if c is None else ("yes" if c else "no") for c in t["compiled"])
        loop = "rollout" if t.get("rollout") else "step"
        cpu, wall = float(np.median(t["cpu_s"])), float(np.median(t["wall_s"]))
        line = f"| {name} | {loop} | {comp} | {wall:.3f} | {cpu:.3f} |"
        if has_base:
            b = timed["baseline"][name]
            bc, bw = float(np.median(b["cpu_s"])), float(np.median(b["wall_s"]))
            line += f" {bw:.3f} | {bc:.3f} | {bc / cpu:.2f} |"
        lines.append(line)
    return lines


if __name__ == "__main__":
    sys.exit(main())
