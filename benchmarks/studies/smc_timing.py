"""Per-step compute time of the sliding-mode controllers: ``python -m benchmarks.studies.smc_timing``.

Runs each controller (default parameters) closed loop on ``sports-boundary-v1`` without
obstacles (EVAL_SEED trial 0, ``--duration`` seconds) and reports the simulator's per-call
timing of ``controller.step`` (``time.perf_counter`` around the call: law evaluation, the
adaptive update, telemetry), mean / p50 / p95 / max, plus the raw cost of the law's
FastFunction call alone. Wall-clock numbers: quote them with the machine's load. With
``--out DIR`` the table is also written to ``DIR/README.md`` with ``DIR/config.json``
(command, versions, git revision, machine, load average).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import seeds
from benchmarks.harness.provenance import collect, finish, write_json

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.smc_timing", description=__doc__.split("\n")[0])
    p.add_argument("--controllers", default="aptsmc,asmc,nftsmc,fsmc")
    p.add_argument("--duration", type=float, default=120.0, help="[s]")
    p.add_argument("--out", default=None, help="also write README.md and config.json here")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import controllers
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    for n in names:
        if n not in controllers.REGISTRY:
            parser.exit(2, f"smc_timing: unknown controller {n!r}\n")
    if args.duration <= 0:
        parser.exit(2, "smc_timing: --duration must be positive\n")
    sc = scenarios.make("sports-boundary-v1", obstacles=None, duration=args.duration)
    model = VesselModel()
    info = collect("benchmarks.studies.smc_timing", argv)
    load = os.getloadavg()
    rows = ["| controller | step mean [us] | p50 [us] | p95 [us] | max [us] | law call alone [us] |",
            "|---|---|---|---|---|---|"]
    print("\n".join(rows))
    for n in names:
        ctrl = controllers.make(n, model, sc.dt)
        res = simulate(sc, ctrl, seed=seeds.EVAL_SEED, index=0)
        us = res.compute_time * 1e6
        args_ = (res.x[0], res.eta_d[0], res.eta_d_dot[0], np.zeros(3), np.full(3, 2.0),
                 ctrl.K_hat, *ctrl._extra_args())
        reps = 20000
        t0 = time.perf_counter()
        for _ in range(reps):
            ctrl._fast(*args_)
        law = (time.perf_counter() - t0) / reps * 1e6
        rows.append(f"| {n} | {us.mean():.1f} | {np.percentile(us, 50):.1f} | {np.percentile(us, 95):.1f} | "
                    f"{us.max():.0f} | {law:.1f} |")
        print(rows[-1])
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "config.json", {**finish(info), "seed": {"EVAL_SEED": seeds.EVAL_SEED, "index": 0},
                                         "scenario": {"id": "sports-boundary-v1", "overrides": {"obstacles": None, "duration": args.duration},
                                                      "fingerprint": sc.fingerprint()},
                                         "load_average_at_start": list(load), "cpu_count": os.cpu_count()})
        text = ["# Per-step compute time of the sliding-mode controllers", "",
                f"Command: `{info['command']}` (git {info['git_revision']}). Closed loop on "
                f"`sports-boundary-v1` without obstacles, {args.duration:g} s, EVAL_SEED trial 0; "
                "default parameters. `controller.step` timed by the simulator (law evaluation, "
                "adaptive update, telemetry); the last column is the law's FastFunction call alone "
                "(20000 calls). Wall clock on a shared machine: load average "
                f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} over {os.cpu_count()} cores at the start, "
                "so these are upper estimates; the max column is dominated by the scheduler.", "", *rows]
        (out / "README.md").write_text("\n".join(text) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
