"""Choose the online learner's window and forgetting time by replay on ``nmpc`` runs.

    python -m benchmarks.studies.gp_online_sweep --windows 5,10 --forget 30,120 --prior-scale 1,3

On trials 0..n-1 of ``sports-boundary-v1`` (``TUNE_SEED`` only), driven by ``nmpc`` (so the
data do not depend on the learner), the ``gpmpc`` learner is replayed on the measurements for
each setting and its one-step prediction of the true residual after ``--skip`` seconds is
scored against the oracle's (:mod:`benchmarks.studies.gp_oracle`): the printed lines are
"window, forgetting time [s], prior scale, gate, oracle reduction %, online reduction %,
share of the oracle's %" per channel (surge, sway, yaw). Open loop: it ranks settings, the
closed loop is :mod:`benchmarks.studies.gp_online`'s.
"""

from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np

from benchmarks.harness.seeds import TUNE_SEED
from benchmarks.studies.gp_oracle import decompose, run_trials

MODULE = "benchmarks.studies.gp_online_sweep"


def score(runs, parts, ctrl, *, window: int, forget: float, prior_scale: float, gate: float,
          skip: float):
    """(oracle reduction (3,), online reduction (3,)) over the runs' samples after ``skip``."""
    from sklearn.base import clone

    from usvopt.angles import wrap
    from usvopt.gp_online import WindowTargets

    pr = ctrl.params
    rows = []
    for (sc, tr, r), p in zip(runs, parts):
        learner = clone(ctrl.learner).set_params(
            forgetting=float(np.exp(-ctrl.period / forget)), gate=gate,
            prior_std=tuple(np.asarray(pr.online_prior_std) * prior_scale),
            noise_std=tuple(np.asarray(ctrl.learner.noise_std) * pr.online_window / window)).reset()
        wt = WindowTargets(ctrl.period, ctrl._targets._a_nom, window=window)
        k = int(r.period_steps)
        starts = np.arange(0, len(r.tau) - k + 1, k)
        meas = r.x + tr.noise[: len(r.x)]
        meas[:, 2] = [wrap(float(v)) for v in meas[:, 2]]
        pred = np.zeros((len(starts), 3))
        for j, s in enumerate(starts):
            smp = wt.push(meas[s], r.tau[s - 1] if s > 0 else np.zeros(3))
            if smp is not None:
                learner.partial_fit(*smp)
            pred[j] = learner.predict(p["z_true"][j:j + 1])[0]
        sel = p["t"] >= skip
        rows.append((p["r_true"][sel], p["r_learn"][sel], pred[sel]))
    rt, rl, prd = (np.concatenate([row[i] for row in rows]) for i in range(3))

    def ms(a):
        return np.mean(a**2, axis=0)

    return 1 - ms(rt - rl) / ms(rt), 1 - ms(rt - prd) / ms(rt)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--skip", type=float, default=30.0)
    ap.add_argument("--windows", default="10")
    ap.add_argument("--forget", default="30")
    ap.add_argument("--prior-scale", default="1")
    ap.add_argument("--gate", default="5")
    args = ap.parse_args(argv)
    try:
        grid = [[int(v) for v in args.windows.split(",")],
                [float(v) for v in args.forget.split(",")],
                [float(v) for v in args.prior_scale.split(",")],
                [float(v) for v in args.gate.split(",")]]
    except ValueError:
        print("gp_online_sweep: --windows, --forget, --prior-scale, --gate are comma lists of "
              "numbers", file=sys.stderr)
        return 2
    import controllers
    from usvopt.model import VesselModel

    runs, _ = run_trials(args.trials, args.duration, seed=TUNE_SEED)
    model = VesselModel()
    ctrl = controllers.make("gpmpc", model, runs[0][0].dt, horizon=3, n_obstacles=0)
    parts = [decompose(sc, tr, r, model) for sc, tr, r in runs]
    for window, forget, ps, gate in itertools.product(*grid):
        o, l = score(runs, parts, ctrl, window=window, forget=forget, prior_scale=ps, gate=gate,
                     skip=args.skip)
        print(window, forget, ps, gate, "oracle", np.round(100 * o, 1), "online",
              np.round(100 * l, 1), "share", np.round(100 * l / o), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
