"""FSMC's symbolic memory (issue 16): rerun Table 5 trials of one row under a code tree.

    python results/sim_overhead/fsmc_change.py run TREE OUT.json [--row fsmc-apf] [--trials 10]
    python results/sim_overhead/fsmc_change.py compare NEW.json OLD.json [more OLD.json ...]

``run`` imports the project from TREE (a checkout or a ``git archive`` extract), runs trials
0..n-1 of the row's committed Table 5 task (results/table5/config.json: its parameters, scenario
and EVAL_SEED) through the harness's ``run_trial`` and writes each record's metrics, build_s
and the CPU time of the call (time.process_time). ``compare`` prints, per metric, the largest
absolute and relative change of NEW against each OLD file; an OLD file may be
results/table5/trials.jsonl (its rows of the row).
"""

import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[2]


def run(tree: str, out: str, row: str = "fsmc-apf", trials: int = 10) -> None:
    sys.path.insert(0, str(Path(tree).resolve()))
    from benchmarks.harness import RunPlan, make_task, prepare, run_trial

    cfg = json.loads((HERE / "results" / "table5" / "config.json").read_text())
    entry = next(e for e in cfg["controllers"] if e["name"] == row)
    sc_cfg = cfg["scenario"]
    plan = RunPlan(scenario_id=sc_cfg["id"], overrides=sc_cfg["overrides"], seed=cfg["seed"],
                   trials=trials)
    spec = prepare(entry["name"], entry["params_given"], dt=plan.scenario().dt)
    assert spec.hash == entry["params_hash"], "parameter hash changed"
    recs = []
    for i in range(trials):
        c0 = time.process_time()
        rec = run_trial(make_task(spec, plan, i))
        rec["cpu_s"] = time.process_time() - c0
        recs.append({k: rec[k] for k in ("controller", "index", "status", "metrics", "build_s",
                                         "wall_s", "cpu_s")})
        print(i, rec["status"], f"cpu {rec['cpu_s']:.2f} s build {rec['build_s']:.2f} s",
              flush=True)
    Path(out).write_text(json.dumps(recs, indent=1))


def _load(path: str, row: str, n: int) -> dict:
    if path.endswith(".jsonl"):
        recs = [json.loads(line) for line in open(path, encoding="utf-8")]
        recs = [r for r in recs if r["controller"] == row and r["index"] < n]
    else:
        recs = json.loads(Path(path).read_text())
    return {r["index"]: r for r in recs}


def compare(new: str, *olds: str) -> None:
    a = json.loads(Path(new).read_text())
    row, n = a[0]["controller"], len(a)
    a = {r["index"]: r for r in a}
    skip = {"compute_ms_mean", "compute_ms_p95", "compute_ms_max"}  # timings
    for old in olds:
        b = _load(old, row, n)
        print(f"{row}, trials 0-{n - 1}: {new} against {old}")
        print("| metric | max abs change | max rel change |\n|---|---|---|")
        for key in a[0]["metrics"]:
            if key in skip or any(key not in b[i]["metrics"] for i in a):
                continue  # a timing, or a metric the older record does not have
            da = dr = 0.0
            for i in a:
                x, y = a[i]["metrics"][key], b[i]["metrics"][key]
                if x is None or y is None:
                    assert x is None and y is None, (key, i)
                    continue
                da = max(da, abs(x - y))
                dr = max(dr, abs(x - y) / abs(y) if y else (0.0 if x == y else float("inf")))
            print(f"| {key} | {da:.3g} | {dr:.3g} |")
        print("status equal:", all(a[i]["status"] == b[i]["status"] for i in a))


if __name__ == "__main__":
    cmd, *args = sys.argv[1:]
    if cmd == "run":
        opts = dict(zip(args[2::2], args[3::2]))
        run(args[0], args[1], opts.get("--row", "fsmc-apf"), int(opts.get("--trials", 10)))
    else:
        compare(*args)
