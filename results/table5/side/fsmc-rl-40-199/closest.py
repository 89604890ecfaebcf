"""Where a passing-side row loses the clearance: the closest approach of TUNE_SEED trials.

    PYTHONPATH=. python results/table5/side/fsmc-rl-40-199/closest.py SCENARIO ROW TRIALS

Re-simulates each TUNE_SEED trial in TRIALS (comma-separated) of ROW (e.g. fsmc-apf-side)
with its registered parameters, and prints at the USV's closest approach to any obstacle:
the time [s], the obstacle (index, radius [m], speed [m/s]), the USV's clearance [m], the
corrected reference's clearance to the same obstacle [m], the distance from the USV to the
corrected reference [m], the obstacle's mode in the layer and the layer's velocity command
[m/s] (saturation v_max). Clearances are centre distance minus both radii. Never EVAL_SEED.
"""

import sys

import numpy as np

import controllers
from benchmarks.harness import seeds
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate


def main(argv: list[str]) -> int:
    sc = scenarios.make(argv[0])
    name = argv[1]
    print("trial | t [s] | obstacle | radius [m] | speed [m/s] | USV clearance [m] | "
          "reference clearance [m] | USV to reference [m] | mode | command [m/s]")
    for idx in map(int, argv[2].split(",")):
        r = simulate(sc, controllers.make(name, VesselModel(), sc.dt), seed=seeds.TUNE_SEED,
                     index=idx, symbolic=False)
        O, tel, tc = r.obstacles, r.telemetry, r.t_ctrl
        n = min(O.p.shape[1], r.x.shape[0])
        usv = r.x[:n, :2]
        d = (np.linalg.norm(usv[None] - O.p[:, :n], axis=2) - O.radius[:, None]
             - sc.usv_radius)
        j, k = np.unravel_index(np.argmin(d), d.shape)
        kc = min(int(np.searchsorted(tc, r.t[k])), len(tc) - 1)
        ref = r.eta_d[k, :2] + np.array([tel["apf_delta_x"][kc], tel["apf_delta_y"][kc]])
        d_ref = np.linalg.norm(ref - O.p[j, k]) - O.radius[j] - sc.usv_radius
        print(f"{idx} | {r.t[k]:.2f} | {j} | {O.radius[j]:.2f} | {np.linalg.norm(O.v[j, k]):.2f}"
              f" | {d[j, k]:.3f} | {d_ref:.3f} | {np.linalg.norm(usv[k] - ref):.3f}"
              f" | {tel[f'apf_mode_{j}'][kc]:.0f} | {tel['apf_cmd_norm'][kc]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
