"""When a side row activates an obstacle, against its closest approach: TUNE_SEED trials.

    PYTHONPATH=. python results/table5/side/path-active/activation.py SCENARIO ROW TRIALS OBSTACLE [PARAMS]

Re-simulates each TUNE_SEED trial in TRIALS (comma-separated) of ROW with its registered
parameters, updated by the JSON PARAMS (e.g. '{"apf": {"side_path_active": 0.0}}'), and prints
for obstacle index OBSTACLE: the USV's smallest clearance to it [m] and when [s]; when the
layer's activation that lasts up to that closest approach began [s]; and at that instant the
nominal reference, the USV (both relative to the obstacle [m]) and the layer's correction
delta [m]. Never EVAL_SEED.
"""

import json
import sys

import numpy as np

import controllers
from benchmarks.harness import seeds
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate


def main(argv: list[str]) -> int:
    sc = scenarios.make(argv[0])
    name, j = argv[1], int(argv[3])
    kw = json.loads(argv[4]) if len(argv) > 4 else {}
    for idx in map(int, argv[2].split(",")):
        ctl = controllers.make(name, VesselModel(), sc.dt, **kw)
        r = simulate(sc, ctl, seed=seeds.TUNE_SEED, index=idx, symbolic=False)
        O, tel, tc = r.obstacles, r.telemetry, r.t_ctrl
        n = min(O.p.shape[1], r.x.shape[0])
        d = np.linalg.norm(r.x[:n, :2] - O.p[j, :n], axis=1) - O.radius[j] - sc.usv_radius
        k0 = int(np.argmin(d))
        kc = min(int(np.searchsorted(tc, r.t[k0])), len(tc) - 1)
        mode = tel[f"apf_mode_{j}"]
        while kc > 0 and mode[kc - 1] > 0.5:
            kc -= 1
        k = int(np.searchsorted(r.t, tc[kc]))
        delta = np.array([tel["apf_delta_x"][kc], tel["apf_delta_y"][kc]])
        print(f"{idx}: d_min {d[k0]:.3f} m at {r.t[k0]:.1f} s; active from {tc[kc]:.1f} s: "
              f"nominal - obstacle {np.round(r.eta_d[k, :2] - O.p[j, k], 2)}, "
              f"USV - obstacle {np.round(r.x[k, :2] - O.p[j, k], 2)}, delta {np.round(delta, 2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
