"""Where a Table 5 trial's CPU time goes, per row: simulator + controller, time column, rest.

    python results/sim_overhead/trial_split.py [rows] [trials]

For each row (default asmc-apf,nftsmc-apf,fsmc-apf,aptsmc-apf) of the committed Table 5 task
(results/table5/config-timed-run.json, the timed run), trial 0 first (build/compile, not counted), then trials
1..n (default 5), each timed with ``time.process_time``: the whole ``run_trial``; inside it the
compiled closed-loop rollout's chunks (the simulator and the controller, usvopt/README.md §3)
and the time column's replay of every controller call (``usvopt.simulate._Replay``); the rest
is the harness (disturbance and noise draws, metrics, telemetry). Medians over the trials.
Run from the repository root; it prints a markdown table.
"""
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from benchmarks.harness import RunPlan, make_task, prepare, run_trial  # noqa: E402
from usvopt import simulate  # noqa: E402

CPU = {"rollout": 0.0, "replay": 0.0}


def _timed(fn, key):
    def wrapper(*args, **kwargs):
        c0 = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            CPU[key] += time.process_time() - c0
    return wrapper


class _TimedRollout:
    def __init__(self, ro):
        self._ro = ro
        self.chunk = _timed(ro.chunk, "rollout")

    def __getattr__(self, name):
        return getattr(self._ro, name)


_rollout = simulate._rollout
simulate._rollout = lambda *a, **k: _TimedRollout(_rollout(*a, **k))
simulate._Replay.chunk = _timed(simulate._Replay.chunk, "replay")


def main(rows: list[str], trials: int) -> None:
    cfg = json.loads((ROOT / "results" / "table5" / "config-timed-run.json").read_text())
    sc = cfg["scenario"]
    plan = RunPlan(scenario_id=sc["id"], overrides=sc["overrides"], seed=cfg["seed"],
                   trials=trials + 1)
    print("| row | trial CPU [s] | rollout (simulator + controller) [s] | time column replay [s]"
          " | rest [s] | compute_ms_mean |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        entry = next(e for e in cfg["controllers"] if e["name"] == row)
        spec = prepare(entry["name"], entry["params_given"], dt=plan.scenario().dt)
        run_trial(make_task(spec, plan, 0))
        tot, ro, rp, ms = [], [], [], []
        for i in range(1, trials + 1):
            CPU.update(rollout=0.0, replay=0.0)
            c0 = time.process_time()
            rec = run_trial(make_task(spec, plan, i))
            tot.append(time.process_time() - c0)
            ro.append(CPU["rollout"])
            rp.append(CPU["replay"])
            ms.append(rec["metrics"]["compute_ms_mean"])
        med = statistics.median
        rest = med([t - a - b for t, a, b in zip(tot, ro, rp)])
        print(f"| {row} | {med(tot):.3f} | {med(ro):.3f} | {med(rp):.3f} | {rest:.3f} | "
              f"{med(ms):.4f} |")


if __name__ == "__main__":
    main(sys.argv[1].split(",") if len(sys.argv) > 1 else
         ["asmc-apf", "nftsmc-apf", "fsmc-apf", "aptsmc-apf"],
         int(sys.argv[2]) if len(sys.argv) > 2 else 5)
