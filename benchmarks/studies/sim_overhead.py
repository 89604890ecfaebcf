"""Simulator overhead of one closed-loop run: ``python -m benchmarks.studies.sim_overhead``.

Runs ``ctpd`` (the cheapest registered controller) closed loop on ``sports-boundary-v1``
(EVAL_SEED trial 0, 120 s, all obstacles) at each requested control rate and reports the
wall time of :func:`usvopt.simulate.simulate`, the time spent inside the controller's
``step`` (the simulator's own ``time.perf_counter`` around each call) and their difference,
the simulator's overhead: plant integration (RK4 at the 10 ms base period, a CasADi
``mapaccum`` between control instants), waves, bias, current, sensor noise, obstacle
snapshots, observation building, bookkeeping. Each rate is run ``--repeats`` times after
one warm-up run and the median is reported. With ``--out DIR`` the table is written to
``DIR/README.md`` with ``DIR/config.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import provenance, seeds

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.sim_overhead",
                                description=__doc__.split("\n")[0])
    p.add_argument("--rates", default="20,100",
                   help="control rates [Hz], comma-separated, each a divisor of 100 (default 20,100)")
    p.add_argument("--repeats", type=int, default=5, help="timed runs per rate (default 5)")
    p.add_argument("--out", default=None, help="also write README.md and config.json here")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rates = [float(r) for r in args.rates.split(",") if r.strip()]
    except ValueError:
        parser.exit(2, f"sim_overhead: --rates must be numbers; got {args.rates!r}\n")
    if args.repeats < 1:
        parser.exit(2, f"sim_overhead: --repeats must be >= 1; got {args.repeats}\n")
    import controllers
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = scenarios.make("sports-boundary-v1")
    model = VesselModel()
    steps = []
    for rate in rates:
        k = 1.0 / (rate * sc.dt)
        if rate <= 0 or abs(k - round(k)) > 1e-9:
            parser.exit(2, f"sim_overhead: --rates: {rate:g} Hz is not 1 / (n x {sc.dt:g} s)\n")
        steps.append(int(round(k)))
    load = os.getloadavg()
    rows = ["| control rate [Hz] | controller calls | run wall [s] | inside step [s] | simulator overhead [s] | overhead per base step [us] |",
            "|---|---|---|---|---|---|"]
    print("\n".join(rows))
    measured = []
    for rate, ps in zip(rates, steps):
        ctrl = controllers.make("ctpd", model, sc.dt, period_steps=ps)
        simulate(sc, ctrl, seed=seeds.EVAL_SEED, index=0)  # warm-up (first-call allocations)
        walls, inside = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = simulate(sc, ctrl, seed=seeds.EVAL_SEED, index=0)
            walls.append(time.perf_counter() - t0)
            inside.append(float(res.compute_time.sum()))
        wall, ins = float(np.median(walls)), float(np.median(inside))
        over = float(np.median(np.subtract(walls, inside)))
        n_base = len(res.t) - 1
        measured.append({"rate_hz": rate, "period_steps": ps, "calls": len(res.compute_time),
                         "wall_s": walls, "inside_step_s": inside, "overhead_s_median": over})
        rows.append(f"| {rate:g} | {len(res.compute_time)} | {wall:.3f} | {ins:.3f} | {over:.3f} | "
                    f"{over / n_base * 1e6:.1f} |")
        print(rows[-1], flush=True)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        info = provenance.collect("benchmarks.studies.sim_overhead", argv)
        config = {**info, "seed": {"EVAL_SEED": seeds.EVAL_SEED, "index": 0},
                  "scenario": {"id": sc.id, "version": sc.version, "fingerprint": sc.fingerprint(),
                               "duration": sc.duration},
                  "repeats": args.repeats, "load_average_at_start": list(load),
                  "measured": measured}
        provenance.write_json(out / "config.json", provenance.finish(config))
        text = ["# Simulator overhead of one 120 s closed-loop run", "",
                f"Command: `{info['command']}` (git {provenance.git_label(info['git'])}). "
                f"`ctpd` on `{sc.id}` (all obstacles, disturbances and noise), EVAL_SEED trial 0, "
                f"{sc.duration:g} s at a {sc.dt * 1e3:g} ms base period; medians of "
                f"{args.repeats} runs after a warm-up. Overhead = wall time of `simulate` minus the "
                "time inside `controller.step`. Load average at the start "
                f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} on {os.cpu_count()} cores.", "",
                *rows]
        (out / "README.md").write_text("\n".join(text) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
