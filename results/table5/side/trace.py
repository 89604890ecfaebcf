"""Trace one TUNE_SEED trial of a passing-side row: the layer's encounters, once a second.

    PYTHONPATH=. python results/table5/side/trace.py SCENARIO ROW TRIAL T0 T1 OBSTACLE

Re-simulates TUNE_SEED trial TRIAL of ROW (e.g. asmc-apf-side) on SCENARIO step by step and
prints, every second between T0 and T1 [s]: the USV's position and surge speed, the nominal
reference and its velocity, the corrected reference, the obstacle OBSTACLE's position and
velocity and its clearance [m], every encounter of the layer (slot: decision), the braking
flag, the active obstacles and the layer's velocity command [m/s] (saturation v_max).
Never EVAL_SEED.
"""

import sys

import numpy as np

import controllers
from benchmarks.harness import seeds
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate


def main(argv: list[str]) -> int:
    scn, name, idx = argv[0], argv[1], int(argv[2])
    t0, t1, j = float(argv[3]), float(argv[4]), int(argv[5])
    sc = scenarios.make(scn)
    ctrl = controllers.make(name, VesselModel(), sc.dt)
    layer = ctrl.layer
    step, log = layer.step, []

    def traced(x, *a, **k):
        out = step(x, *a, **k)
        log.append((layer.sides(), out.info))
        return out

    layer.step = traced
    r = simulate(sc, ctrl, seed=seeds.TUNE_SEED, index=idx, symbolic=False)
    O = r.obstacles
    per_second = int(round(1.0 / (r.t_ctrl[1] - r.t_ctrl[0])))
    for kc, (sides, info) in enumerate(log):
        t = r.t_ctrl[kc]
        if not (t0 <= t <= t1 and kc % per_second == 0):
            continue
        k = int(round(t / sc.dt))
        p, pd = r.x[k, :2], r.eta_d[k, :2]
        pc = pd + np.array([info["apf_delta_x"], info["apf_delta_y"]])
        ob, vb = O.p[j, k], O.v[j, k]
        cl = np.hypot(*(p - ob)) - O.radius[j] - sc.usv_radius
        enc = ", ".join(f"{i}:{v[3]}" for i, v in sides.items())
        print(f"t {t:5.1f} usv ({p[0]:6.2f},{p[1]:6.2f}) u {r.x[k, 3]:.2f} "
              f"ref ({pd[0]:6.2f},{pd[1]:6.2f}) v_d ({r.eta_d_dot[k, 0]:.2f},{r.eta_d_dot[k, 1]:.2f}) "
              f"corrected ({pc[0]:6.2f},{pc[1]:6.2f}) {O.kind[j]} {j} ({ob[0]:6.2f},{ob[1]:6.2f}) "
              f"v ({vb[0]:.2f},{vb[1]:.2f}) clearance {cl:.2f} encounters {{{enc}}} "
              f"brake {info.get('apf_brake', float('nan')):.0f} active {info['apf_n_active']:.0f} "
              f"command {info['apf_cmd_norm']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
