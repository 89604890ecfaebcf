"""RTI step time, CasADi's HPIPM interface against the direct binding:
``python -m benchmarks.studies.rti_qp_timing [--hpipm-lib DIR]``.

Records the solve() arguments of one closed-loop run of ``nmpc-rti`` (sports-boundary-v1,
the given trial), copies them, and replays the same tuples through ``RTISolver`` with
``qp_solver="hpipm"`` and ``"hpipm-direct"`` (both compiled), alternating solver by solver on
every tuple so that machine load hits both alike. Prints median / p95 of solve() [ms], the
HPIPM iteration counts of the direct binding, and how far the two steps are apart. With
``--hpipm-lib`` a third row runs the direct binding on another HPIPM build.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

__all__ = ["main", "record_solves"]


def record_solves(sc, ctrl, **simulate_kw):
    """Run the closed loop and keep copies of every ``ctrl.solver.solve`` argument tuple:
    (SimResult, list of tuples)."""
    from usvopt.simulate import simulate

    rec = []
    solve = ctrl.solver.solve

    def spy(*args):
        rec.append(tuple(np.array(a, copy=True) for a in args))
        return solve(*args)

    ctrl.solver.solve = spy
    res = simulate(sc, ctrl, **simulate_kw)
    return res, rec


def record(duration: float, seed: int, trial: int, compile: bool):
    from controllers.nmpc import NMPCRTI
    from usvopt import scenarios
    from usvopt.model import VesselModel

    sc = scenarios.make("sports-boundary-v1", duration=duration)
    ctrl = NMPCRTI(VesselModel(), sc.dt, qp_solver="hpipm", compile=compile)
    res, rec = record_solves(sc, ctrl, trial=sc.draw(seed, trial))
    return ctrl.ocp, rec, res


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.studies.rti_qp_timing", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=1001)
    ap.add_argument("--trial", type=int, default=0)
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE]",
                    help="also time hpipm-direct with these qp_options (repeatable), e.g. "
                         "ric_alg=0 or dual_eq=0")
    ap.add_argument("--hpipm-lib", default=None, metavar="DIR",
                    help="also time hpipm-direct on this HPIPM build (row hpipm-direct@lib; "
                         "python -m benchmarks.tools.get_hpipm fetches acados's AVX2/FMA build)")
    args = ap.parse_args(argv)
    from controllers.ocp import RTISolver

    compile = not args.no_compile
    ocp, rec, res = record(args.duration, args.seed, args.trial, compile)
    solvers = {q: RTISolver(ocp, qp_solver=q, compile=compile) for q in ("hpipm", "hpipm-direct")}
    for v in args.variant:
        opts = {}
        for kv in v.split(","):
            key, val = kv.split("=")
            opts[key] = int(val) if key == "ric_alg" else (bool(int(val)) if val in "01"
                                                            else float(val))
        solvers[f"hpipm-direct[{v}]"] = RTISolver(ocp, qp_solver="hpipm-direct",
                                                  compile=compile, qp_options=opts)
    if args.hpipm_lib:
        solvers["hpipm-direct@lib"] = RTISolver(ocp, qp_solver="hpipm-direct", compile=compile,
                                                qp_options={"library": args.hpipm_lib})
    for s in solvers.values():
        for a in rec[:args.warmup]:
            s.solve(*a)
    times = {q: [] for q in solvers}
    iters = {q: [] for q in solvers if q != "hpipm"}
    dw, ok = [], {q: 0 for q in solvers}
    for a in rec:
        out = {}
        for q, s in solvers.items():
            t = time.perf_counter()
            r = s.solve(*a)
            times[q].append(time.perf_counter() - t)
            out[q] = r
            ok[q] += bool(r.ok)
            if q in iters:
                iters[q].append(s._direct.iterations)
        dw.append(float(np.max(np.abs(out["hpipm"].w - out["hpipm-direct"].w))))
    summary = {"n": len(rec), "closed_loop_ok": bool(res.ok)}
    for q, t in times.items():
        t = np.asarray(t) * 1e3
        summary[q] = {"median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)),
                      "mean_ms": float(np.mean(t)), "ok": ok[q]}
    for q, it in iters.items():
        summary[q]["iterations"] = {"mean": float(np.mean(it)), "median": float(np.median(it)),
                                    "max": int(np.max(it))}
    summary["w_diff"] = {"median": float(np.median(dw)), "p95": float(np.percentile(dw, 95)),
                         "max": float(np.max(dw))}
    for k, v in summary.items():
        print(f"{k}: {v}")
    return summary


if __name__ == "__main__":
    main()
