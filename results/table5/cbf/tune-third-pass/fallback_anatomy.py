"""Anatomy of the CBF filter's fallback steps on TUNE_SEED trials (third pass, issue 18).

    PYTHONPATH=. python results/table5/cbf/tune-third-pass/fallback_anatomy.py 6,12,21,28,38

Runs ``aptsmc-cbf`` with the second pass's filter (``miss=False, escape_drag=False``: the
closed loops of ``../before``) on the given TUNE_SEED trials, records every filter call and,
for each step where the QP was infeasible (the fallback), classifies the most critical
barrier (smallest h): a moving obstacle that closes on its own along n (v_o . n > 0.05 m/s),
the hull's drift along n (m . f < -0.01 m/s^2), h on the boundary (|h| < 0.03 m), and a_b
fallen by more than 15 % over the preceding 0.5 s for the same obstacle (the heading swing
hypothesis of the second pass). Prints the counts per trial and in all.
"""

import math
import sys

import numpy as np

import controllers
from benchmarks.harness import seeds
from usvopt import scenarios
from usvopt.cbf import CBFFilter, CBFParams
from usvopt.metrics import evaluate
from usvopt.model import VesselModel
from usvopt.simulate import simulate

OLD = {"miss": False, "escape_drag": False}


def run(i):
    sc = scenarios.make("sports-boundary-v1")
    ctrl = controllers.make("aptsmc-cbf", VesselModel(), sc.dt, cbf=OLD)
    fn, rec = ctrl.filter.filter, []

    def wrapped(tau, x, v_int, obs, tau_max, path=None):
        out, info = fn(tau, x, v_int, obs, tau_max, path)
        rec.append((np.array(x, float), obs.p.copy(), obs.v.copy(), obs.radius.copy(), dict(info)))
        return out, info

    ctrl.filter.filter = wrapped
    r = simulate(sc, ctrl, seed=seeds.TUNE_SEED, index=i)
    return evaluate(r, sc), rec


def critical(f, x, P, V, R):
    """The braking barrier's quantities of the most critical obstacle (as usvopt.cbf)."""
    prm = f.params
    px, py, psi, u, v, r = x[:6]
    c, s = math.cos(psi), math.sin(psi)
    vx, vy = c * u - s * v, s * u + c * v
    f0, f1 = f._drift(np.array([u, v, r])).tolist()
    best = None
    for k in range(len(R)):
        dx, dy = px - P[k, 0], py - P[k, 1]
        d = math.hypot(dx, dy)
        if d - R[k] - prm.usv_radius > prm.detect:
            continue
        nx, ny = dx / d, dy / d
        wx, wy = vx - V[k, 0], vy - V[k, 1]
        sig = nx * wx + ny * wy
        mx, my = c * nx + s * ny, -s * nx + c * ny
        ab = prm.brake_fraction * (abs(mx) * f._a_u + abs(my) * f._a_v)
        sc_ = max(-sig, 0.0)
        h = d - (R[k] + prm.usv_radius + prm.margin) - sc_ ** 2 / (2 * ab)
        row = dict(k=k, h=h, ab=ab, drift=mx * f0 + my * f1, ve=V[k, 0] * nx + V[k, 1] * ny)
        if best is None or h < best["h"]:
            best = row
    return best


def main(trials):
    f = CBFFilter(CBFParams(**OLD), VesselModel())
    f._limits(VesselModel().tau_max)
    total = dict(fallback=0, closing_obstacle=0, drift_against=0, h_on_boundary=0, ab_drop=0)
    for i in trials:
        m, rec = run(i)
        cnt = dict.fromkeys(total, 0)
        hist = []
        for j, (x, P, V, R, info) in enumerate(rec):
            b = critical(f, x, P, V, R)
            hist.append(b)
            if not info["cbf_fallback"] or b is None:
                continue
            cnt["fallback"] += 1
            cnt["closing_obstacle"] += int(b["ve"] > 0.05)
            cnt["drift_against"] += int(b["drift"] < -0.01)
            cnt["h_on_boundary"] += int(abs(b["h"]) < 0.03)
            prev = hist[j - 50] if j >= 50 else None
            cnt["ab_drop"] += bool(prev and prev["k"] == b["k"] and b["ab"] < 0.85 * prev["ab"])
        for k in total:
            total[k] += cnt[k]
        print(f"trial {i}: e_RMS {m['e_rms']:.3f} m, d_min {m['dmin']:.3f} m, {cnt}", flush=True)
    print(f"all: {total}")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1].split(",")])
