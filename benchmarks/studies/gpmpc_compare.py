"""``gpmpc`` beside ``nmpc`` on the same trials: tracking, clearance, per-step time.

    python -m benchmarks.studies.gpmpc_compare --variant table5            # the Table 5 scenario
    python -m benchmarks.studies.gpmpc_compare --variant set-a             # true plant = Set A
    python -m benchmarks.studies.gpmpc_compare --variant set-a --horizon 40 --obstacles off

Paired trials (trial i is ``scenario.draw(seed, i)`` for every controller) of
``sports-boundary-v1`` shortened to ``--duration`` seconds, on ``GP_VALID_SEED`` by default
(never the evaluation seed of Table 5), through :mod:`benchmarks.harness.runner` (resumable, parallel
with ``--jobs``). Controllers, all with the same OCP settings (``--horizon`` applies to all):

``nmpc``
    The NMPC of Table 5 (nominal Set B model).
``gpmpc``
    The same with the GP residual of the variant (``gp_model`` = the variant's committed model).
``gpmpc-cautious``
    ``gpmpc`` with the cautious clearance tightening (``--cautious``).
``oracle``
    (set-a only) the same NMPC with the exact Set A - Set B residual in its model: what a
    perfect residual model would give, separating "how good is the GP" from "how much does a
    better model help this MPC" (``--oracle``).

Writes ``trials.jsonl`` (per trial, resumable), ``summary.md``, ``summary.json`` and
``config.json`` to ``--out`` (default ``results/gpmpc/compare-<variant>[-N<h>][-noobs]``).
Per-step times depend on machine load; the iteration counts do not.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

from controllers.nmpc import NMPC
from controllers.ocp import with_residual

from benchmarks.harness import provenance, runner
from benchmarks.harness.runner import RunPlan, UsageError
from benchmarks.harness.seeds import GP_VALID_SEED
from benchmarks.training.train_gp import VARIANTS, scenario_overrides

__all__ = ["OracleNMPC", "main", "build_parser", "summarize"]

MODULE = "benchmarks.studies.gpmpc_compare"


class OracleNMPC(NMPC):
    """``nmpc`` whose prediction model has the exact residual of the Set A plant
    (disturbance-free): nominal RK4 + h (a_SetA(nu, tau) - a_SetB(nu, tau))."""

    name = "oracle-set-a"

    def dynamics(self):
        from usvopt.model import VesselModel
        from usvopt.params import SET_A

        true = VesselModel(SET_A)
        zero = ca.DM.zeros(3)

        def residual(x, u):
            nu = x[3:6]
            return true.nu_dot_expr(nu, u, zero) - self.model.nu_dot_expr(nu, u, zero)

        return with_residual(self.model, self.period, residual, self.params.n_sub)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def _on_off(text: str) -> bool:
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"must be 'on' or 'off'; got {text!r}")
    return text == "on"


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m benchmarks.studies.gpmpc_compare`` parser."""
    p = _Parser(prog="python -m benchmarks.studies.gpmpc_compare",
                description="gpmpc beside nmpc on paired trials.")
    p.add_argument("--variant", choices=VARIANTS, default="table5")
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--duration", type=float, default=30.0, help="[s] (default 30)")
    p.add_argument("--seed", type=int, default=GP_VALID_SEED,
                   help=f"root seed (default GP_VALID_SEED = {GP_VALID_SEED})")
    p.add_argument("--horizon", type=int, default=None,
                   help="OCP horizon N of every controller (default: nmpc's)")
    p.add_argument("--obstacles", type=_on_off, default=True, metavar="on|off",
                   help="keep the scenario's obstacles (default on)")
    p.add_argument("--cautious", action="store_true", help="add gpmpc-cautious")
    p.add_argument("--oracle", action="store_true", help="add the exact-residual NMPC (set-a)")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out", default=None)
    return p


def summarize(records: dict, specs: list, trials: int) -> dict:
    """Per controller: means over trials, and per-step time paired against ``nmpc``."""
    out = {}
    base = next((s for s in specs if s.label == "nmpc"), None)
    for s in specs:
        recs = [records.get((s.key, i)) for i in range(trials)]
        recs = [r for r in recs if r is not None]
        ok = [r for r in recs if r["status"] == "ok"]

        def mean(key, rs=ok):
            v = [r["metrics"][key] for r in rs if r["metrics"].get(key) is not None]
            v = [x for x in v if np.isfinite(x)]
            return float(np.mean(v)) if v else float("nan")

        def tel(key, stat):
            v = [r["telemetry"].get(key, {}).get(stat) for r in ok]
            return [x for x in v if x is not None]

        iters = tel("iterations", "mean")
        row = {
            "label": s.label, "trials": len(recs), "failed": len(recs) - len(ok),
            "e_rms": mean("e_rms"), "e_max": mean("e_max"),
            "dmin_min": float(np.nanmin([r["metrics"]["dmin"] for r in ok])) if ok else float("nan"),
            "violation_pct": 100.0 * mean("violation"),
            "compute_ms_mean": mean("compute_ms_mean"), "compute_ms_p95": mean("compute_ms_p95"),
            "compute_ms_max": float(np.nanmax([r["metrics"]["compute_ms_max"] for r in ok])) if ok else float("nan"),
            "iterations_mean": float(np.mean(iters)) if iters else float("nan"),
            "fallbacks": float(np.sum(tel("fallbacks", "max"))),
            "e_rms_per_trial": [r["metrics"]["e_rms"] for r in recs],
        }
        row["ms_per_iteration"] = row["compute_ms_mean"] / row["iterations_mean"]
        if base is not None and s is not base:
            pairs = []
            for i in range(trials):
                a, b = records.get((s.key, i)), records.get((base.key, i))
                if a and b and a["status"] == b["status"] == "ok":
                    pairs.append((a["metrics"]["compute_ms_mean"] / b["metrics"]["compute_ms_mean"],
                                  a["metrics"]["compute_ms_p95"] / b["metrics"]["compute_ms_p95"],
                                  a["metrics"]["e_rms"] - b["metrics"]["e_rms"]))
            if pairs:
                p = np.array(pairs)
                row.update({"time_ratio_mean": float(p[:, 0].mean()),
                            "time_ratio_range": [float(p[:, 0].min()), float(p[:, 0].max())],
                            "p95_ratio_mean": float(p[:, 1].mean()),
                            "e_rms_diff_mean": float(p[:, 2].mean()),
                            "e_rms_lower_in": int(np.sum(p[:, 2] < 0))})
        out[s.label] = row
    return out


def _md(summary: dict, head: str) -> str:
    lines = [head, "",
             "| controller | trials | failed | e_rms [m] | e_max [m] | d_min [m] | violation % | "
             "ms/step mean | p95 | max | iterations | ms/iteration | fallbacks | time / nmpc "
             "(paired) | p95 / nmpc | e_rms - nmpc [m] (lower in) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for lab, r in summary.items():
        ratio = (f"{r['time_ratio_mean']:.2f} ({r['time_ratio_range'][0]:.2f}-{r['time_ratio_range'][1]:.2f})"
                 if "time_ratio_mean" in r else "1")
        p95 = f"{r['p95_ratio_mean']:.2f}" if "p95_ratio_mean" in r else "1"
        de = (f"{r['e_rms_diff_mean']:+.4f} ({r['e_rms_lower_in']}/{r['trials']})"
              if "e_rms_diff_mean" in r else "")
        lines.append(
            f"| {lab} | {r['trials']} | {r['failed']} | {r['e_rms']:.4f} | {r['e_max']:.3f} | "
            f"{r['dmin_min']:.3f} | {r['violation_pct']:.0f} | {r['compute_ms_mean']:.2f} | "
            f"{r['compute_ms_p95']:.2f} | {r['compute_ms_max']:.1f} | {r['iterations_mean']:.2f} | "
            f"{r['ms_per_iteration']:.2f} | {r['fallbacks']:.0f} | {ratio} | {p95} | {de} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.studies.gpmpc_compare``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    prog = "gpmpc_compare"
    try:
        if args.trials < 1:
            raise UsageError(f"--trials must be >= 1; got {args.trials}")
        if not args.duration > 0:
            raise UsageError(f"--duration must be > 0; got {args.duration}")
        if args.oracle and args.variant != "set-a":
            raise UsageError("--oracle needs --variant set-a (the oracle knows Set A)")
        overrides = dict(scenario_overrides(args.variant))
        overrides["duration"] = float(args.duration)
        if not args.obstacles:
            overrides["obstacles"] = None
        plan = RunPlan(scenario_id="sports-boundary-v1", overrides=overrides, seed=args.seed,
                       trials=args.trials)
        sc = plan.scenario()
        common = {} if args.horizon is None else {"horizon": int(args.horizon)}
        entries = [("nmpc", "nmpc", dict(common)),
                   ("gpmpc", "gpmpc", {**common, "gp_model": args.variant})]
        if args.cautious:
            entries.append(("gpmpc-cautious", "gpmpc",
                            {**common, "gp_model": args.variant, "cautious": True}))
        if args.oracle:
            entries.append(("oracle", f"{MODULE}:OracleNMPC", dict(common)))
        specs = [runner.prepare(name, params, dt=sc.dt, label=label)
                 for label, name, params in entries]
    except UsageError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    tag = "" if args.horizon is None else f"-N{args.horizon}"
    tag += "" if args.obstacles else "-noobs"
    out = Path(args.out or f"results/gpmpc/compare-{args.variant}{tag}")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    outcome = runner.run(specs, plan, out, jobs=args.jobs, git=provenance.git_label())
    summary = summarize(outcome.records, specs, args.trials)
    cmd = provenance.command_line(MODULE, argv)
    head = (f"# gpmpc vs nmpc, variant `{args.variant}`, {args.trials} paired trials of "
            f"{args.duration:g} s (seed {args.seed}), horizon "
            f"{args.horizon if args.horizon else 'default'}, obstacles "
            f"{'on' if args.obstacles else 'off'}\n\nProduced by `{cmd}` "
            f"({time.perf_counter() - t0:.0f} s). Per-step times are wall-clock on the machine "
            "of config.json and depend on its load; iteration counts do not.")
    (out / "summary.md").write_text(_md(summary, head))
    provenance.write_json(out / "summary.json", summary)
    cfg = {"benchmark": MODULE, "seed": args.seed, "trials": args.trials,
           "scenario": {"id": sc.id, "fingerprint": sc.fingerprint(), "overrides": overrides},
           "controllers": [{"label": s.label, "name": s.name, "params": s.used, "hash": s.hash}
                           for s in specs],
           "provenance": provenance.finish(provenance.collect(MODULE, argv))}
    provenance.write_json(out / "config.json", cfg)
    print(_md(summary, head))
    if not outcome.complete:
        print(f"{prog}: {outcome.missing} trial(s) not done; rerun to resume", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
