"""Solver settings compared on recorded problems: ``python -m benchmarks.studies.solver_replay``.

    python -m benchmarks.studies.solver_replay ipopt --out results/solver_replay/ipopt
    python -m benchmarks.studies.solver_replay rti --out results/solver_replay/rti

Settings were chosen this way: a shared machine's speed drifts by 15-20 % within an hour, so
two closed-loop runs a few minutes apart cannot tell a 10 % change from noise. This command
records the ``solve()`` arguments of closed-loop runs (``sports-boundary-v1``, full length,
on ``TUNE_SEED`` trials, never the evaluation trials; compiled; ``slack_l2 = 0`` as in
``benchmarks.studies.peers``) and then solves every recorded problem with each variant in turn
(interleaved), so that machine load hits all variants alike.

``ipopt``
    ``nmpc``'s IPOPT. Variants: ``previous`` (tol 1e-6, one forced iterative-refinement
    step, IPOPT's default quality-function barrier oracle), ``loqo`` (the current settings
    with LOQO's barrier rule) and ``current`` (tol 1e-4, no forced refinement, the default
    oracle). Reports time, iterations and the largest change of the optimal cost against
    the recorded solve.
``rti``
    ``nmpc-rti``'s QP (HPIPM through CasADi). Variants: HPIPM's complementarity exit
    ``qp_tol`` = 1e-8, 1e-4 and 1e-3. Reports time and the first force's distance from the
    1e-8 QP's and from the converged NLP's (IPOPT at tol 1e-8 from the same point, on every
    ``--nlp-every``-th problem). With ``--closed-loop N`` also runs ``nmpc`` and each variant
    in closed loop on N trials of the seed: the closed-loop cost relative to ``nmpc`` per
    trial (``benchmarks.studies.peers.closed_loop_cost``) and the per-step time.

Writes ``summary.md``, ``summary.json`` and ``config.json`` (command line, seed, trials,
scenario fingerprint, versions, git revision, machine) to ``--out``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import provenance
from benchmarks.harness.seeds import TUNE_SEED

__all__ = ["IPOPT_VARIANTS", "RTI_VARIANTS", "main", "record", "replay"]

MODULE = "benchmarks.studies.solver_replay"

#: IPOPT variants: (tol, extra IPOPT options).
IPOPT_VARIANTS = {
    "previous": (1e-6, {"min_refinement_steps": 1}),
    "loqo": (1e-4, {"mu_oracle": "loqo"}),
    "current": (1e-4, {}),
}
#: RTI variants: HPIPM's complementarity exit (qp_tol).
RTI_VARIANTS = {"qp_tol=1e-8": 1e-8, "qp_tol=1e-4": 1e-4, "qp_tol=1e-3": 1e-3}


def record(kind: str, seed: int, trials: int, duration: float | None, compile: bool = True):
    """Closed-loop runs of ``nmpc`` (kind "ipopt") or ``nmpc-rti`` ("rti"): the controller
    and the list of (solve() argument tuple, SolveResult) of every step."""
    from controllers.nmpc import NMPC, NMPCRTI
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    over = {} if duration is None else {"duration": duration}
    sc = scenarios.make("sports-boundary-v1", **over)
    cls = NMPC if kind == "ipopt" else NMPCRTI
    kw = {"solver": "ipopt"} if kind == "ipopt" else {}  # nmpc's default is fatrop now
    ctrl = cls(VesselModel(), sc.dt, slack_l2=0.0, compile=compile, **kw)
    rec = []
    solve = ctrl.solver.solve

    def spy(*args, **kwargs):
        res = solve(*args, **kwargs)
        rec.append((tuple(np.array(a, copy=True) for a in args), res))
        return res

    ctrl.solver.solve = spy
    for i in range(trials):
        simulate(sc, ctrl, trial=sc.draw(seed, i))
    return sc, ctrl, rec


def _stats(t_ms: np.ndarray) -> dict:
    return {"median_ms": float(np.median(t_ms)), "p95_ms": float(np.percentile(t_ms, 95)),
            "max_ms": float(t_ms.max())}


def replay(kind: str, ctrl, rec, nlp_every: int = 4, compile: bool = True) -> dict:
    """Solve every recorded problem with each variant in turn; per-variant statistics."""
    from controllers.ocp import IpoptSolver, RTISolver

    ocp = ctrl.ocp
    if kind == "ipopt":
        solvers = {name: IpoptSolver(ocp, compile=compile, tol=tol, options=opts)
                   for name, (tol, opts) in IPOPT_VARIANTS.items()}
    else:
        solvers = {name: RTISolver(ocp, compile=compile, qp_tol=tol)
                   for name, tol in RTI_VARIANTS.items()}
    names = list(solvers)
    T = np.zeros((len(names), len(rec)))
    IT = np.zeros_like(T)
    DC = np.zeros_like(T)
    DU = np.zeros_like(T)
    OK = np.zeros_like(T)
    iu = ocp.idx_u[0]
    nlp = IpoptSolver(ocp, compile=compile, tol=1e-8) if kind == "rti" else None
    du_nlp = {name: [] for name in names}
    for j, (args, res0) in enumerate(rec):
        u = {}
        for v, name in enumerate(names):
            t0 = time.perf_counter()
            r = solvers[name].solve(*args)
            T[v, j] = time.perf_counter() - t0
            IT[v, j], OK[v, j] = r.iterations, r.ok
            DC[v, j] = r.cost - res0.cost
            u[name] = r.w[iu].copy()
        for v, name in enumerate(names):
            DU[v, j] = np.abs(u[name] - u[names[0]]).max()
        if nlp is not None and j % nlp_every == 0:
            u_star = nlp.solve(*args).w[iu]
            for name in names:
                du_nlp[name].append(float(np.abs(u[name] - u_star).max()))
    T *= 1e3
    out = {}
    for v, name in enumerate(names):
        s = {**_stats(T[v]), "failed": int(len(rec) - OK[v].sum())}
        if kind == "ipopt":
            s.update({"iterations_mean": float(IT[v].mean()),
                      "iterations_p95": float(np.percentile(IT[v], 95)),
                      "iterations_max": int(IT[v].max()),
                      "cost_change_max": float(np.abs(DC[v]).max())})
        else:
            s.update({f"du0_vs_{names[0]}_p95_N": float(np.percentile(DU[v], 95)),
                      f"du0_vs_{names[0]}_max_N": float(DU[v].max()),
                      "du0_vs_nlp_p95_N": float(np.percentile(du_nlp[name], 95)),
                      "du0_vs_nlp_max_N": float(np.max(du_nlp[name]))})
        out[name] = s
    return out


def closed_loop(seed: int, trials: int, duration: float | None, compile: bool = True) -> dict:
    """``nmpc`` and ``nmpc-rti`` at each of :data:`RTI_VARIANTS` in closed loop on the same
    trials: per variant the cost ratio to ``nmpc`` per trial, and step times."""
    from controllers.nmpc import NMPC, NMPCParams, NMPCRTI
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    from .peers import closed_loop_cost

    over = {} if duration is None else {"duration": duration}
    sc = scenarios.make("sports-boundary-v1", **over)
    model = VesselModel()
    ctrls = {"nmpc": NMPC(model, sc.dt, slack_l2=0.0, compile=compile, solver="ipopt")}
    ctrls.update({name: NMPCRTI(model, sc.dt, slack_l2=0.0, compile=compile, qp_tol=tol)
                  for name, tol in RTI_VARIANTS.items()})
    params = NMPCParams(slack_l2=0.0)
    cost = {name: [] for name in ctrls}
    times = {name: [] for name in ctrls}
    fallbacks = {name: 0 for name in ctrls}
    for i in range(trials):
        trial = sc.draw(seed, i)
        for name, ctrl in ctrls.items():
            res = simulate(sc, ctrl, trial=trial)
            cost[name].append(closed_loop_cost(res, params))
            times[name].append(res.compute_time * 1e3)
            fallbacks[name] += int(np.sum(res.telemetry["solver_ok"] != 1.0))
    out = {}
    for name in ctrls:
        ratio = np.asarray(cost[name]) / np.asarray(cost["nmpc"])
        t = np.concatenate(times[name])
        out[name] = {"cost_ratio_per_trial": [float(r) for r in ratio],
                     "cost_ratio_mean": float(ratio.mean()),
                     "step_median_ms": float(np.median(t)),
                     "step_p95_ms": float(np.percentile(t, 95)), "fallbacks": fallbacks[name]}
    return out


def _table(kind: str, summary: dict) -> list[str]:
    if kind == "ipopt":
        lines = ["| variant | median ms | p95 ms | max ms | iterations mean / p95 / max | "
                 "largest cost change | failed |", "|---|---:|---:|---:|---:|---:|---:|"]
        for name, s in summary.items():
            lines.append(f"| {name} | {s['median_ms']:.2f} | {s['p95_ms']:.2f} | "
                         f"{s['max_ms']:.1f} | {s['iterations_mean']:.2f} / "
                         f"{s['iterations_p95']:.0f} / {s['iterations_max']} | "
                         f"{s['cost_change_max']:.1e} | {s['failed']} |")
        return lines
    summary = {k: v for k, v in summary.items() if k != "closed_loop"}
    first = next(iter(summary))
    lines = ["| variant | median ms | p95 ms | max ms | first force vs " + first +
             " p95 / max [N] | first force vs converged NLP p95 / max [N] | failed |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for name, s in summary.items():
        lines.append(f"| {name} | {s['median_ms']:.3f} | {s['p95_ms']:.3f} | {s['max_ms']:.2f} | "
                     f"{s[f'du0_vs_{first}_p95_N']:.3f} / {s[f'du0_vs_{first}_max_N']:.3f} | "
                     f"{s['du0_vs_nlp_p95_N']:.3f} / {s['du0_vs_nlp_max_N']:.3f} | "
                     f"{s['failed']} |")
    return lines


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.solver_replay",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("kind", choices=("ipopt", "rti"))
    p.add_argument("--trials", type=int, default=None,
                   help="closed-loop trials recorded [ipopt 3, rti 2]")
    p.add_argument("--seed", type=int, default=TUNE_SEED, help="root seed [TUNE_SEED]")
    p.add_argument("--duration", type=float, default=None, help="trial length [s] (scenario's)")
    p.add_argument("--nlp-every", type=int, default=4,
                   help="rti: compare with the converged NLP on every n-th problem [4]")
    p.add_argument("--closed-loop", type=int, default=0, metavar="N",
                   help="rti: also run nmpc and each variant in closed loop on N trials [0]")
    p.add_argument("--no-compile", action="store_true",
                   help="CasADi's virtual machine instead of compiled solvers (smoke runs)")
    p.add_argument("--out", default=None, help="output folder [results/solver_replay/KIND]")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    trials = args.trials if args.trials is not None else (3 if args.kind == "ipopt" else 2)
    if trials < 1 or args.nlp_every < 1 or args.closed_loop < 0:
        parser.error("--trials and --nlp-every must be >= 1, --closed-loop >= 0")
    out = Path(args.out or f"results/solver_replay/{args.kind}")
    t0 = time.perf_counter()
    compile = not args.no_compile
    sc, ctrl, rec = record(args.kind, args.seed, trials, args.duration, compile)
    summary = replay(args.kind, ctrl, rec, args.nlp_every, compile)
    lines = _table(args.kind, summary)
    if args.kind == "rti" and args.closed_loop > 0:
        cl = summary["closed_loop"] = closed_loop(args.seed, args.closed_loop, args.duration,
                                                  compile)
        lines += ["", f"Closed loop, {args.closed_loop} trials of seed {args.seed}:", "",
                  "| controller | cost / nmpc per trial | mean | step median ms | p95 ms | "
                  "fallbacks |", "|---|---|---:|---:|---:|---:|"]
        for name, c in cl.items():
            lines.append(f"| {name} | {' '.join(f'{r:.4f}' for r in c['cost_ratio_per_trial'])}"
                         f" | {c['cost_ratio_mean']:.4f} | {c['step_median_ms']:.3f} | "
                         f"{c['step_p95_ms']:.3f} | {c['fallbacks']} |")
    wall = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    provenance.write_json(out / "summary.json", summary)
    cmd = provenance.command_line(MODULE, argv)
    (out / "summary.md").write_text(
        f"Produced by `{cmd}` ({wall:.0f} s): {len(rec)} recorded problems of {trials} "
        f"trial(s) of seed {args.seed}, each solved by every variant in turn. Times depend "
        f"on the machine's load; the comparison between variants does much less.\n\n"
        + "\n".join(lines) + "\n")
    config = {"benchmark": MODULE, "kind": args.kind, "seed": args.seed, "trials": trials,
              "problems": len(rec), "scenario": {"id": sc.id, "fingerprint": sc.fingerprint(),
                                                "duration": sc.duration},
              "controller_params": ctrl.get_params(),
              "variants": IPOPT_VARIANTS if args.kind == "ipopt" else RTI_VARIANTS,
              "provenance": provenance.finish(provenance.collect(MODULE, argv))}
    provenance.write_json(out / "config.json", config)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
