"""aptsmc-cbf's e_RMS tail on TUNE_SEED trials: the variants tried against it (issue 18).

    PYTHONPATH=. python results/table5/cbf/tune-fourth-pass/tails.py OUT.json

Runs ``aptsmc-cbf`` (and the plain ``aptsmc-apf`` row once) on a fixed set of TUNE_SEED
trials, eight of the nine tail trials of ``python -m benchmarks.studies.cbf_tune --trackers
aptsmc --side-trackers '' --trials 100 --first 100`` (e_RMS more than 1.9 m above the plain
row's closed loop on the same trial; picked from the same closed loops run before that study
had finished, so the ninth, 188, is not among them) plus the first four TUNE trials (typical
ones), once per
variant of the row's parameters: filter parameters (``cbf``) and the APF layer's in front of
the tracker (``tracker.apf``). Writes per variant and trial e_RMS [m], d_min [m] and the
filter's fallback steps to OUT.json and prints one line per variant. Never EVAL_SEED.
"""

import json
import sys

import numpy as np

import controllers
from benchmarks.harness import seeds
from benchmarks.harness.provenance import collect, finish, write_json
from usvopt import scenarios
from usvopt.metrics import evaluate
from usvopt.model import VesselModel
from usvopt.simulate import simulate

TAIL = [102, 119, 137, 138, 156, 158, 163, 164]
TYPICAL = [0, 1, 2, 3]
VARIANTS = {
    "defaults": {},
    "cbf side_offset 0.8": {"cbf": {"side_offset": 0.8}},
    "cbf side_offset 0.8, detect 5": {"cbf": {"side_offset": 0.8, "detect": 5.0}},
    "cbf side_offset 1.5, detect 5": {"cbf": {"side_offset": 1.5, "detect": 5.0}},
    "cbf circulation 0.02": {"cbf": {"circulation": 0.02}},
    "cbf escape_drag": {"cbf": {"escape_drag": True}},
    "cbf alpha 0.5": {"cbf": {"alpha": 0.5}},
    "cbf barrier cone": {"cbf": {"barrier": "cone"}},
    "apf inflation 0.6": {"tracker": {"apf": {"inflation": 0.6}}},
    "apf inflation 0.65": {"tracker": {"apf": {"inflation": 0.65}}},
    "apf inflation 0.8": {"tracker": {"apf": {"inflation": 0.8}}},
}


def run(name, kw, trials):
    sc = scenarios.make("sports-boundary-v1")
    ctrl = controllers.make(name, VesselModel(), sc.dt, **kw)
    out = []
    for i in trials:
        r = simulate(sc, ctrl, seed=seeds.TUNE_SEED, index=i)
        m = evaluate(r, sc)
        fb = int(np.sum(r.telemetry["cbf_fallback"])) if "cbf_fallback" in r.telemetry else 0
        out.append({"trial": i, "e_rms": m["e_rms"], "dmin": m["dmin"], "fallback": fb})
    return out


def main(path):
    info = collect("results/table5/cbf/tune-fourth-pass/tails.py", sys.argv[1:])
    trials = TAIL + TYPICAL
    res = {"aptsmc-apf": run("aptsmc-apf", {}, trials)}
    for label, kw in VARIANTS.items():
        res[label] = run("aptsmc-cbf", kw, trials)
    for label, rows in res.items():
        tail = np.mean([r["e_rms"] for r in rows[:len(TAIL)]])
        typ = np.mean([r["e_rms"] for r in rows[len(TAIL):]])
        print(f"{label:32s} tail e_RMS {tail:.3f}  typical e_RMS {typ:.3f}  "
              f"d_min < 0.5 m: {sum(r['dmin'] < 0.5 for r in rows)}  "
              f"fallback steps {sum(r['fallback'] for r in rows)}", flush=True)
    write_json(path, {**finish(info), "seed": {"TUNE_SEED": seeds.TUNE_SEED, "trials": trials},
                      "variants": VARIANTS, "results": res})


if __name__ == "__main__":
    main(sys.argv[1])
