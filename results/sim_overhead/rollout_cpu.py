"""CPU and memory per Table 5 trial, old code tree against new (issue 16, the rollout's replay).

    python results/sim_overhead/rollout_cpu.py OLD_TREE NEW_TREE [rows] [trials]

Per row (default fsmc-apf,asmc-apf) and tree, a warm worker process imports the project from
the tree and runs the row's committed Table 5 task (results/table5/config.json) through the
harness's ``run_trial``; trial 0 first (build/compile, not counted). Then trials 1..n run
alternately old, new: time.process_time around ``run_trial``, and whether every non-timing
metric and the status are equal. Last, trial n + 1 once per tree under tracemalloc: its peak
of traced allocations (NumPy's arrays included) [MB].
"""
import json
import subprocess
import sys
from pathlib import Path

CONFIG = Path(__file__).resolve().parents[1] / "table5" / "config.json"

WORKER = r'''
import json, sys, time, tracemalloc
tree, row = sys.argv[1], sys.argv[2]
sys.path.insert(0, tree)
from benchmarks.harness import RunPlan, make_task, prepare, run_trial
cfg = json.loads(open(sys.argv[3]).read())
entry = next(e for e in cfg["controllers"] if e["name"] == row)
sc = cfg["scenario"]
plan = RunPlan(scenario_id=sc["id"], overrides=sc["overrides"], seed=cfg["seed"], trials=10)
spec = prepare(entry["name"], entry["params_given"], dt=plan.scenario().dt)
assert spec.hash == entry["params_hash"]
run_trial(make_task(spec, plan, 0))
print("ready", flush=True)
for line in sys.stdin:
    cmd, i = line.split(); i = int(i)
    if cmd == "mem":
        tracemalloc.start()
    c0 = time.process_time()
    rec = run_trial(make_task(spec, plan, i))
    cpu = time.process_time() - c0
    peak = tracemalloc.get_traced_memory()[1] if cmd == "mem" else None
    tracemalloc.stop()
    print(json.dumps({"cpu": cpu, "peak": peak, "status": rec["status"],
                      "metrics": rec["metrics"]}), flush=True)
'''

old, new = sys.argv[1], sys.argv[2]
rows = sys.argv[3].split(",") if len(sys.argv) > 3 else ["fsmc-apf", "asmc-apf"]
n = int(sys.argv[4]) if len(sys.argv) > 4 else 3
workers = {}
for row in rows:
    for tag, tree in (("old", old), ("new", new)):
        p = subprocess.Popen([sys.executable, "-c", WORKER, tree, row, str(CONFIG)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True, cwd=Path(tree).resolve().parent)
        assert p.stdout.readline().strip() == "ready"
        workers[row, tag] = p

def ask(row, tag, cmd, i):
    p = workers[row, tag]
    p.stdin.write(f"{cmd} {i}\n"); p.stdin.flush()
    return json.loads(p.stdout.readline())

for row in rows:
    cpu = {"old": [], "new": []}
    for i in range(1, n + 1):
        r = {tag: ask(row, tag, "cpu", i) for tag in ("old", "new")}
        skip = ("compute_ms_mean", "compute_ms_p95", "compute_ms_max")
        same = all(r["old"]["metrics"][k] == r["new"]["metrics"][k]
                   for k in r["old"]["metrics"] if k not in skip) and \
            r["old"]["status"] == r["new"]["status"]
        for tag in cpu:
            cpu[tag].append(r[tag]["cpu"])
        print(row, i, f"old {r['old']['cpu']:.3f} s new {r['new']['cpu']:.3f} s metrics equal {same}",
              flush=True)
    mem = {tag: ask(row, tag, "mem", n + 1)["peak"] / 1e6 for tag in ("old", "new")}
    print(row, "cpu old", [round(v, 3) for v in cpu["old"]], "new", [round(v, 3) for v in cpu["new"]],
          f"tracemalloc peak old {mem['old']:.1f} MB new {mem['new']:.1f} MB", flush=True)
for p in workers.values():
    p.stdin.close(); p.wait()
