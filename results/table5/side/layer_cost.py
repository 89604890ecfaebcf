"""CPU time of the APF layer's Python step, plain vs passing side, alternating in one process.

``PYTHONPATH=. python results/table5/side/layer_cost.py > results/table5/side/layer_cost.txt``
from the worktree root. The scene of tests/usvopt/test_apf_side.py (a gate of two markers, a
boat crossing from port, a head-on boat, a boat crossing from starboard) plus three far
obstacles, 8 in all, 16 slots as the rows use; the layer as the wrappers build it (compiled
when USVOPT_COMPILE allows). time.process_time around APFLayer.step only, 3 rounds of 6000
steps per variant, alternating (a shared machine: compare within a round).
"""

import sys
import time

import numpy as np

from controllers.apf_wrap import APFSideWrapper, compiled
from usvopt.apf import APFLayer, APFParams
from usvopt.obstacles import ObstacleSnapshot

P0 = np.array([[5.0, 0.9], [5.0, -0.9], [14.0, -14.0], [40.0, 0.2], [24.0, 16.0], [60, 60],
               [-20, 5], [80, -30]], dtype=float)
V = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.3], [-0.25, 0.0], [0.02, -0.2], [0, 0], [0, 0],
              [0.1, 0]], dtype=float)
R = np.array([0.1, 0.1, 0.6, 0.5, 0.4, 0.1, 0.1, 0.5])
VARIANTS = {
    "plain (passing='none')": {},
    "side, before the options (passing='colreg')": {"passing": "colreg"},
    "side, the rows' defaults (APFSideWrapper.apf_defaults)": dict(APFSideWrapper.apf_defaults),
}


def run(kw: dict, steps: int = 6000) -> float:
    layer = APFLayer(APFParams(max_obstacles=16, **kw), 0.1, compiler=lambda f: compiled(f)[0])
    total = 0.0
    for k in range(steps):
        t = k * 0.02
        x = np.array([0.3 * t, 0.0, 0.02, 0.3, 0.01, 0.0])
        obs = ObstacleSnapshot(P0 + V * t, V, R)
        a, b, c = np.array([0.3 * t, 0.0, 0.0]), np.array([0.3, 0.0, 0.0]), np.zeros(3)
        t0 = time.process_time()
        layer.step(x, a, b, c, obs)
        total += time.process_time() - t0
    return 1e3 * total / steps


def main() -> int:
    res = {k: [] for k in VARIANTS}
    for _ in range(3):
        for k, kw in VARIANTS.items():
            res[k].append(run(kw))
    print("CPU ms per APFLayer.step, 3 alternating rounds of 6000 steps:")
    for k, v in res.items():
        print(f"  {k}: " + ", ".join(f"{x:.4f}" for x in v))
    return 0


if __name__ == "__main__":
    sys.exit(main())
