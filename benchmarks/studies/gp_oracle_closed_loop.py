"""The closed-loop upper bound of GP-MPC: the NMPC whose residual is the exact learnable part.

    python -m benchmarks.studies.gp_oracle_closed_loop                # 100 EVAL_SEED trials
    python -m benchmarks.studies.gp_oracle_closed_loop --trials 5 --out DIR

Issue 19's alternative target: beside ``gpmpc`` (online residual) and ``nmpc``, the closed
loop of an NMPC that *knows* the part of the one-step residual a model of (nu, tau) and a slow
bias can learn. That part is computed exactly as ``results/gpmpc/oracle.md`` computes it
(:func:`benchmarks.studies.gp_oracle.residual_function` with the trial's true plant and
:func:`benchmarks.studies.gp_oracle.learnable_input`, its current and Gauss-Markov bias
without the waves). It reaches the OCP through ``gpmpc``'s own channel: the online weights
W (3 x 9) of :class:`usvopt.gp_online.OnlineResidual`'s basis phi = [1, standardised
(nu, tau), cos psi, sin psi], NLP parameters set before each solve (the solver is ``gpmpc``'s,
built once; the compiled library is the same file). Each control step the oracle replaces the
learner's W by the exact learnable residual r(x, tau, t) linearised at the measured state and
the force applied over the last period, with the exogenous input of the coming period:

    W phi(z) = r_0 + J_nu (nu - nu_0) + J_tau (tau - tau_0) + g(psi),

g = A + B cos psi + C sin psi the first harmonic with g(psi_0) = 0 and the residual's slope
and curvature in psi at psi_0 (exact for a force fixed in the NED frame). So the oracle is the
best the learner's model class can be at the linearisation point (value and first
derivatives exact), held over the horizon as the learner's W is; it does not know the waves.

Needing each trial's truth, it is a study, not a registered Table 5 row. Per trial records go
to ``oracle_trials.jsonl`` (not a harness records file) in ``--out`` (default ``results/gpmpc/oracle_nmpc``), appended as they
finish, so a run resumes where it stopped; ``summary.md`` / ``summary.json`` pair them by trial
index with the committed Table 5 records of ``nmpc`` and ``gpmpc``
(``results/table5/trials.jsonl``): mean e_RMS, paired difference, Wilcoxon signed-rank p.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.harness.provenance import collect, command_line, finish, write_json
from benchmarks.harness.seeds import EVAL_SEED

MODULE = "benchmarks.studies.gp_oracle_closed_loop"
SCENARIO = "sports-boundary-v1"
TABLE5 = Path("results/table5/trials.jsonl")
ROWS = ("nmpc", "gpmpc")

__all__ = ["OracleResidual", "ZeroResidual", "oracle_controller", "run_trial", "summarize",
           "time_ratios", "main",
           "build_parser"]


class OracleResidual:
    """The exact learnable residual of one trial, as weights of the online learner's basis.

    Parameters
    ----------
    sc, trial
        The scenario and its drawn trial (true plant, exogenous input W).
    model : usvopt.model.VesselModel
        The controller's nominal model.
    period_steps, n_sub : int
        The controller's control period in base steps and its RK4 sub-steps.
    z_mean, z_scale : array (6,)
        The learner's standardisation of (nu, tau) (:class:`usvopt.gp_online.OnlineResidual`).
    """

    def __init__(self, sc, trial, model, *, period_steps: int, n_sub: int, z_mean, z_scale):
        import casadi as ca

        from benchmarks.studies.gp_oracle import learnable_input, residual_function

        self.k = int(period_steps)
        self.dt = float(sc.dt)
        self.W_learn = learnable_input(sc, trial)
        self.fn = residual_function(model, trial.plant_params, self.dt, sc.n_sub, self.k, n_sub)
        x, tau, W = ca.SX.sym("x", 6), ca.SX.sym("tau", 3), ca.SX.sym("W", 8, self.k)
        r = self.fn(x, tau, W)
        jx = ca.jacobian(r, x)
        r_psi = jx[:, 2]
        self._lin = ca.Function("oracle_lin", [x, tau, W], [
            r, jx[:, 3:6], ca.jacobian(r, tau), r_psi, ca.jacobian(r_psi, x[2])])
        self.z_mean = np.asarray(z_mean, dtype=float)
        self.z_scale = np.asarray(z_scale, dtype=float)

    def inputs(self, t: float) -> np.ndarray:
        """W (8, k) of the control period starting at ``t`` [s] (the last row held past the
        trial's end)."""
        s = int(round(t / self.dt))
        idx = np.minimum(np.arange(s, s + self.k), len(self.W_learn) - 1)
        return self.W_learn[idx].T

    def residual(self, x, tau, t: float) -> np.ndarray:
        """r_learn (3,) [m/s^2, m/s^2, rad/s^2] at state x, force tau over the period from t."""
        return np.asarray(self.fn(x, tau, self.inputs(t))).ravel()

    def coef(self, x, tau, t: float) -> np.ndarray:
        """W (3, 9) of phi(z) (see the module) linearising r_learn at (x, tau, t)."""
        r0, Jn, Jt, rp, rpp = (np.asarray(v) for v in self._lin(x, tau, self.inputs(t)))
        r0, rp, rpp = r0.ravel(), rp.ravel(), rpp.ravel()
        c, s = math.cos(float(x[2])), math.sin(float(x[2]))
        # g = A + B cos + C sin with g(psi0) = 0, g' = rp, g'' = rpp.
        B = -rpp * c - rp * s
        C = -rpp * s + rp * c
        A = rpp
        z0 = np.concatenate([np.asarray(x, dtype=float)[3:6], np.asarray(tau, dtype=float)])
        J = np.hstack([Jn, Jt])  # (3, 6)
        W = np.zeros((3, 9))
        W[:, 0] = r0 + A - J @ (z0 - self.z_mean)
        W[:, 1:7] = J * self.z_scale
        W[:, 7], W[:, 8] = B, C
        return W


def oracle_controller(model, dt: float, **params):
    """``gpmpc`` (its defaults, ``params`` overriding) whose online weights come from an
    :class:`OracleResidual` set per trial (``ctrl.oracle = ...``) instead of the learner."""
    from controllers.gpmpc import GPMPC
    from controllers.ocp import MPCController

    class OracleNMPC(GPMPC):
        name = "gpmpc-oracle"
        oracle = None

        def user_params(self, obs):
            return self.oracle.coef(obs.x, obs.tau_applied, float(obs.t)).ravel()

        def step(self, obs):
            # The MPC step alone: the oracle replaces the learner's update.
            return MPCController.step(self, obs)

    ctrl = OracleNMPC(model, dt, **params)
    if not ctrl.params.online:
        raise ValueError("oracle_controller: needs online=True (the weights' parameter channel)")
    return ctrl


class ZeroResidual:
    """The control: weights 0, the nominal model in ``gpmpc``'s OCP (``nmpc``'s closed loop
    if the parameter channel adds nothing else)."""

    def coef(self, x, tau, t: float) -> np.ndarray:
        return np.zeros((3, 9))


def run_trial(sc, ctrl, index: int, seed: int = EVAL_SEED, *, zero: bool = False) -> dict:
    """One closed-loop trial of the oracle NMPC (``zero``: of :class:`ZeroResidual`): the
    Table 5 metrics (:func:`benchmarks.harness.runner.trial_metrics`)."""
    from benchmarks.harness.runner import trial_metrics
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    trial = sc.draw(seed, index)
    lr = ctrl.learner
    ctrl.oracle = ZeroResidual() if zero else OracleResidual(
        sc, trial, VesselModel(), period_steps=ctrl.period_steps, n_sub=ctrl.params.n_sub,
        z_mean=lr.z_mean, z_scale=lr.z_scale)
    t0 = time.perf_counter()
    res = simulate(sc, ctrl, trial=trial)
    wall = time.perf_counter() - t0
    rec = {"index": int(index), "seed": int(seed), "status": res.status, "wall_s": round(wall, 3)}
    rec["metrics"] = {k: float(v) for k, v in trial_metrics(res, sc).items()}
    return rec


def _records(path: Path) -> dict[int, dict]:
    out = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                out[int(r["index"])] = r
    return out


def _table5_rows(path: Path, fingerprint: str) -> dict[str, dict[int, dict]]:
    rows: dict[str, dict[int, dict]] = {c: {} for c in ROWS}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        if (r.get("controller") in rows and r.get("scenario") == SCENARIO
                and r.get("seed") == EVAL_SEED and r.get("fingerprint") == fingerprint
                and r.get("status") == "ok"):
            rows[r["controller"]][int(r["index"])] = r
    return rows


def summarize(oracle: dict[int, dict], table5: dict[str, dict[int, dict]],
              key: str = "e_rms") -> dict:
    """Mean ``key`` of each row over the trials all three have, and the paired differences.

    Returns
    -------
    dict
        ``n``, ``mean`` {row: value}, ``pairs`` {"a - b": {"diff", "pct", "better", "p",
        "median_pct", "largest"}} (mean paired difference, it in % of b's mean, trials where a
        is lower, two-sided Wilcoxon signed-rank p, median per-trial difference in % of b, the
        trial with the largest |difference|), and ``captured``:
        (nmpc - gpmpc) / (nmpc - oracle), the share of the oracle's gain GP-MPC reaches.
    """
    from scipy import stats

    idx = sorted(i for i, r in oracle.items() if r["status"] == "ok"
                 and all(i in table5[c] for c in ROWS))
    vals = {c: np.array([table5[c][i]["metrics"][key] for i in idx]) for c in ROWS}
    vals["oracle"] = np.array([oracle[i]["metrics"][key] for i in idx])
    out = {"n": len(idx), "indices": idx, "key": key,
           "mean": {c: float(v.mean()) if len(v) else math.nan for c, v in vals.items()},
           "pairs": {}}
    for a, b in (("gpmpc", "nmpc"), ("oracle", "nmpc"), ("gpmpc", "oracle")):
        d = vals[a] - vals[b]
        p = math.nan
        if len(d) and np.any(d != 0):
            p = float(stats.wilcoxon(d).pvalue)
        out["pairs"][f"{a} - {b}"] = {
            "diff": float(d.mean()) if len(d) else math.nan,
            "pct": float(100 * d.mean() / vals[b].mean()) if len(d) else math.nan,
            "better": int(np.sum(d < 0)), "p": p,
            "median_pct": float(np.median(100 * d / vals[b])) if len(d) else math.nan,
            "largest": {"index": int(idx[int(np.argmax(np.abs(d)))]),
                        "diff": float(d[int(np.argmax(np.abs(d)))])} if len(d) else None}
    gain = out["mean"]["nmpc"] - out["mean"]["oracle"]
    out["captured"] = float((out["mean"]["nmpc"] - out["mean"]["gpmpc"]) / gain) if gain else math.nan
    return out


def time_ratios(table5: dict[str, dict[int, dict]]) -> dict:
    """GP-MPC's time per controller call against NMPC's, from the Table 5 records (one run,
    the same trials): per metric (``compute_ms_mean``, ``compute_ms_p95``) the mean and the
    median over trials of each row and their ratio. The records keep each trial's mean, p95
    and max per call, not its median: the mean per call stands in for it."""
    idx = sorted(set(table5["nmpc"]) & set(table5["gpmpc"]))
    out = {"n": len(idx)}
    for key in ("compute_ms_mean", "compute_ms_p95"):
        g = np.array([table5["gpmpc"][i]["metrics"][key] for i in idx])
        n = np.array([table5["nmpc"][i]["metrics"][key] for i in idx])
        out[key] = {"gpmpc_mean": float(g.mean()), "nmpc_mean": float(n.mean()),
                    "ratio_mean": float(g.mean() / n.mean()),
                    "gpmpc_median": float(np.median(g)), "nmpc_median": float(np.median(n)),
                    "ratio_median": float(np.median(g) / np.median(n))}
    return out


def _time_md(t: dict) -> str:
    lines = ["", f"Time per controller call of the two Table 5 rows (their records, {t['n']} "
             "paired trials of one compiled run; the oracle's own time is not compared: it "
             "adds the exact residual's linearisation per step):", "",
             "| per trial | GP-MPC mean / median over trials [ms] | NMPC [ms] "
             "| ratio of means / of medians | issue 19's bound |", "|---|---:|---:|---:|---:|"]
    for key, label, bound in (("compute_ms_mean", "mean per call", "1.5x (median)"),
                              ("compute_ms_p95", "p95 per call", "2x")):
        q = t[key]
        lines.append(f"| {label} | {q['gpmpc_mean']:.2f} / {q['gpmpc_median']:.2f} "
                     f"| {q['nmpc_mean']:.2f} / {q['nmpc_median']:.2f} "
                     f"| {q['ratio_mean']:.2f} / {q['ratio_median']:.2f} | {bound} |")
    return "\n".join(lines) + "\n"


def _summary_md(s: dict, command: str, total: int) -> str:
    m, P = s["mean"], s["pairs"]
    lines = [f"Written by `{command}` (records: `oracle_trials.jsonl`, each trial run once, resumed "
             f"across calls; provenance of every call in `config.json`); {s['n']} of {total} "
             f"EVAL_SEED trials of `{SCENARIO}` paired by trial index with the committed "
             f"Table 5 records (`{TABLE5}`).", "",
             "| row | mean e_RMS [m] | paired diff vs NMPC % | median per-trial diff % "
             "| Wilcoxon p vs NMPC |",
             "|---|---:|---:|---:|---:|",
             f"| NMPC (`nmpc`, Table 5) | {m['nmpc']:.4f} | | | |"]
    for row, label in (("gpmpc", "GP-MPC (`gpmpc`, online, Table 5)"),
                       ("oracle", "oracle-residual NMPC (this study)")):
        q = P[f"{row} - nmpc"]
        lines.append(f"| {label} | {m[row]:.4f} | {q['pct']:+.2f} ({q['better']}/{s['n']} "
                     f"trials better) | {q['median_pct']:+.2f} | {q['p']:.2g} |")
    q = P["gpmpc - oracle"]
    lines += ["", f"GP-MPC vs the oracle: {q['pct']:+.2f} % ({q['better']}/{s['n']} trials "
              f"better, median per trial {q['median_pct']:+.2f} %), Wilcoxon p = {q['p']:.2g}; "
              f"largest single-trial difference {q['largest']['diff']:+.3f} m "
              f"(trial {q['largest']['index']}). Share of the oracle's mean gain over NMPC "
              f"that GP-MPC reaches: {100 * s['captured']:.0f} %."]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=100, help="EVAL_SEED trials 0..n-1 (default 100)")
    ap.add_argument("--out", type=Path, default=Path("results/gpmpc/oracle_nmpc"))
    ap.add_argument("--table5", type=Path, default=TABLE5,
                    help=f"Table 5 records to pair with (default {TABLE5})")
    ap.add_argument("--summary-only", action="store_true",
                    help="run no oracle trial; rewrite the summary from the records")
    ap.add_argument("--zero-check", type=int, default=0, metavar="N",
                    help="also run trials 0..N-1 with zero weights and compare with the "
                         "committed nmpc records (default 0: none)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.trials < 1 or args.zero_check < 0:
        print("gp_oracle_closed_loop: need --trials >= 1 and --zero-check >= 0", file=sys.stderr)
        return 2
    if not args.table5.is_file():
        print(f"gp_oracle_closed_loop: no Table 5 records at {args.table5}", file=sys.stderr)
        return 2
    from usvopt import scenarios
    from usvopt.model import VesselModel

    info = collect(MODULE, argv)
    sc = scenarios.make(SCENARIO)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "oracle_trials.jsonl"
    done = _records(path)
    todo = [i for i in range(args.trials) if i not in done]
    ctrl = None
    ran = todo if not args.summary_only else []
    if ran:
        ctrl = oracle_controller(VesselModel(), sc.dt)
        for i in todo:
            rec = run_trial(sc, ctrl, i)
            with open(path, "a", encoding="utf-8") as f:
                f.write(json.dumps(rec, sort_keys=True) + "\n")
            print(f"trial {i}: e_rms {rec['metrics']['e_rms']:.4f} m, {rec['wall_s']:.1f} s",
                  file=sys.stderr)
            done[i] = rec
    oracle = {i: r for i, r in done.items() if i < args.trials}
    table5 = _table5_rows(args.table5, sc.fingerprint())
    s = summarize(oracle, table5)
    command = command_line(MODULE, argv)
    s["time"] = time_ratios(table5)
    text = _summary_md(s, command, args.trials) + _time_md(s["time"])
    if args.zero_check:
        ctrl = ctrl or oracle_controller(VesselModel(), sc.dt)
        checks = []
        for i in range(args.zero_check):
            m = run_trial(sc, ctrl, i, zero=True)["metrics"]
            ref = table5["nmpc"].get(i)
            checks.append({"index": i, "e_rms": m["e_rms"],
                           "nmpc_e_rms": None if ref is None else ref["metrics"]["e_rms"]})
        s["zero_check"] = checks
        same = all(c["e_rms"] == c["nmpc_e_rms"] for c in checks)
        text += (f"\nControl (`--zero-check {args.zero_check}`): with zero weights the same "
                 f"controller on trials 0..{args.zero_check - 1} gives e_RMS "
                 + ", ".join(f"{c['e_rms']:.6f}" for c in checks)
                 + (" m, equal to the committed `nmpc` records': the parameter channel adds "
                    "nothing but the residual.\n" if same else
                    " m against the committed `nmpc` records' "
                    + ", ".join(f"{c['nmpc_e_rms']}" for c in checks) + ".\n"))
    (args.out / "summary.md").write_text(text, encoding="utf-8")
    write_json(args.out / "summary.json", s)
    cfg_path = args.out / "config.json"
    old = json.loads(cfg_path.read_text()) if cfg_path.is_file() else {}
    runs = old.get("runs", [])
    cfg = {"provenance": finish(info), "scenario": SCENARIO, "seed": EVAL_SEED,
           "fingerprint": sc.fingerprint(), "trials_run": ran,
           "zero_check": args.zero_check,
           "table5": str(args.table5)}
    if ctrl is not None:
        cfg["controller"] = {"name": ctrl.name, "params": ctrl.get_params(),
                             "build": getattr(ctrl, "build_info", None)}
    runs.append(cfg)
    write_json(cfg_path, {"runs": runs})
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
