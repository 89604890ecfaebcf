"""How long the side layer brakes near the marker in TUNE_SEED trials.

    PYTHONPATH=. python results/table5/side/brake/brake_share.py ROW TRIALS [APF_JSON]

Re-simulates each TUNE_SEED trial in TRIALS (comma-separated) of ROW (e.g. fsmc-apf-side) in
``sports-boundary-v1``, with its registered parameters and, if given, the APFParams fields of
APF_JSON over them, and prints the share of control steps in which the layer's braking flag is
raised (no side safe: a stand-on threat closing inside rho0, or two threats extended towards
each other), between t = 74 and 86 s (the approach to the marker, obstacle 4) and over the
whole run, and the USV's clearance [m] to the marker at its closest. Never EVAL_SEED.
"""

import json
import sys

import numpy as np

import controllers
from benchmarks.harness import seeds
from usvopt import apf, scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate

MARKER = 4


def main(argv: list[str]) -> int:
    sc = scenarios.make("sports-boundary-v1")
    name = argv[0]
    extra = {"apf": json.loads(argv[2])} if len(argv) > 2 else {}
    flags: list[float] = []
    decide = apf.APFLayer._decide_sides

    def logged(self, *a):
        out = decide(self, *a)
        flags.append(out[0])
        return out

    apf.APFLayer._decide_sides = logged
    print("trial | braking share 74-86 s | braking share, whole run | marker clearance [m]")
    for idx in map(int, argv[1].split(",")):
        flags.clear()
        r = simulate(sc, controllers.make(name, VesselModel(), sc.dt, **extra),
                     seed=seeds.TUNE_SEED, index=idx, symbolic=False)
        tc = r.t_ctrl
        b = np.array(flags[:len(tc)]) > 0.0
        w = (tc >= 74.0) & (tc <= 86.0)
        n = min(r.obstacles.p.shape[1], r.x.shape[0])
        d = (np.linalg.norm(r.x[:n, :2] - r.obstacles.p[MARKER, :n], axis=1)
             - r.obstacles.radius[MARKER] - sc.usv_radius)
        print(f"{idx} | {b[w].mean():.2f} | {b.mean():.3f} | {d.min():.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
