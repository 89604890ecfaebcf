"""Can a larger inflation make a passing-side row safe in both conditions? (issue 18)

    PYTHONPATH=. python results/table5/side/inflation/inflation.py results/table5/side/inflation/inflation.json > results/table5/side/inflation/inflation.txt

``asmc-apf-side`` (its registered defaults, ``side_lag`` 0.5) with the layer's ``inflation`` at
0.55 m (the default), 0.65 and 0.75 m, and the plain ``asmc-apf`` row, on TUNE_SEED trials
0..39 of the realistic scenario (``sports-boundary-v1``) and of the article's condition
(``sports-boundary-article-v1``: exact state, no force limit, so the USV follows the layer's
reference exactly and the side_lag growth is nil). Never EVAL_SEED. Prints per scenario and
variant the safety-violation rate (d_min < d_safe) [%], the collisions, the mean e_RMS [m] and
its ratio to the plain row on the same trials; for each violation of the default row its
obstacle, the time [s] and the obstacle's bearing from the USV's heading [deg] at d_min.
Writes per trial e_RMS and d_min to the JSON file.
"""

import sys

import numpy as np

import controllers
from benchmarks.harness import seeds
from benchmarks.harness.provenance import collect, finish, write_json
from usvopt import scenarios
from usvopt.angles import wrap
from usvopt.metrics import evaluate
from usvopt.model import VesselModel
from usvopt.simulate import simulate

TRIALS = range(40)
SCENARIOS = ("sports-boundary-v1", "sports-boundary-article-v1")
VARIANTS = {"asmc-apf (plain)": ("asmc-apf", {}),
            "asmc-apf-side (inflation 0.55, default)": ("asmc-apf-side", {}),
            "asmc-apf-side inflation 0.65": ("asmc-apf-side", {"apf": {"inflation": 0.65}}),
            "asmc-apf-side inflation 0.75": ("asmc-apf-side", {"apf": {"inflation": 0.75}})}


def closest(r) -> str:
    """The obstacle, time and bearing of the closest approach of a run."""
    p, O = r.x[:, :2], r.obstacles
    cl = np.linalg.norm(p[None] - O.p, axis=2) - O.radius[:, None] - scenarios.USV_RADIUS
    j, k = np.unravel_index(np.argmin(cl), cl.shape)
    d = O.p[j, k] - p[k]
    brg = np.degrees(wrap(np.arctan2(d[1], d[0]) - r.x[k, 2]))
    return f"{O.kind[j]} ({np.hypot(*O.v[j, k]):.2f} m/s) at t = {r.t[k]:.1f} s, bearing {brg:.0f} deg"


def main(path: str) -> int:
    info = collect("results/table5/side/inflation/inflation.py", sys.argv[1:])
    out = {}
    for scn in SCENARIOS:
        sc = scenarios.make(scn)
        out[scn] = {}
        for label, (name, kw) in VARIANTS.items():
            ctrl = controllers.make(name, VesselModel(), sc.dt, **kw)
            rows, notes = [], []
            for i in TRIALS:
                r = simulate(sc, ctrl, seed=seeds.TUNE_SEED, index=i)
                m = evaluate(r, sc)
                rows.append({"trial": i, "e_rms": m["e_rms"], "dmin": m["dmin"]})
                if "default" in label and m["dmin"] < sc.d_safe:
                    notes.append(f"    trial {i}: d_min {m['dmin']:.2f} m, {closest(r)}")
            out[scn][label] = rows
            e = np.mean([x["e_rms"] for x in rows])
            d = np.array([x["dmin"] for x in rows])
            plain = np.mean([x["e_rms"] for x in out[scn]["asmc-apf (plain)"]])
            print(f"{scn:28s} {label:42s} violation {100 * np.mean(d < sc.d_safe):5.1f} %  "
                  f"collisions {int(np.sum(d < 0))}  e_RMS {e:.3f} m  ratio {e / plain:.3f}",
                  flush=True)
            for line in notes:
                print(line, flush=True)
    write_json(path, {**finish(info), "seed": {"TUNE_SEED": seeds.TUNE_SEED,
                                               "trials": list(TRIALS)},
                      "variants": {k: v[1] for k, v in VARIANTS.items()}, "results": out})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
