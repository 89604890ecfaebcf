"""Our NMPC beside the same OCP built in do-mpc, in one process, on the same trials.

    python -m benchmarks.peers                       # 2 trials of sports-boundary-v1
    python -m benchmarks.peers --trials 5 --out results/peers
    python -m benchmarks.peers --quick --out /tmp/p  # a 10 s smoke run
    python -m benchmarks.peers --compile --fatrop    # compiled solvers, fatrop row too
    python -m benchmarks.peers --compile --hpipm-lib "$(python -m benchmarks.get_hpipm)"
                                                     # + RTI on HPIPM directly, two builds

For each trial (``SeedSequence(seed).spawn(n)[i]``, the same draw for everyone) it runs
``nmpc``, ``nmpc-rti`` and a do-mpc 5.1.2 controller of the same OCP: the same horizon (20
stages of 0.3 s, called every 0.1 s), the same discretisation (one RK4 step per stage of the
shared model, its |.| smoothed alike, as a discrete-time do-mpc model), the same least-squares
cost (tracking, input, input rate, terminal; running terms weighted by the stage length), the
same input bounds and the same soft clearance constraints (nodes 0 .. N-1) with a linear exact
penalty for the same nearest K obstacles. Soft constraints in do-mpc have a linear penalty
only, so here our controllers run with ``slack_l2 = 0``. do-mpc solves with its default IPOPT
settings (output silenced) and warm-starts from its own previous solution unshifted.

Reported per controller: per-step time (median, p95, max, from ``SimResult.compute_time``,
timed around ``step`` only), its ratio to do-mpc's, the closed-loop cost (the OCP's stage cost
summed along the executed trajectory at the control instants, times h), e_rms, d_min, solver
fallbacks. Writes ``summary.json``, ``summary.md``, ``trials.csv`` and ``config.json`` (command
line, seed, scenario fingerprint, versions, git revision) to ``--out``.

Timings depend on machine load: run it on a quiet machine for numbers to quote.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from usvopt import metrics, scenarios
from usvopt.angles import wrap
from usvopt.interface import Command, Observation
from usvopt.model import VesselModel
from usvopt.simulate import simulate

from .seeds import EVAL_SEED

__all__ = ["DoMPCController", "closed_loop_cost", "main", "build_parser"]


def closed_loop_cost(result, params) -> float:
    """The OCP's running cost along the executed closed loop, sum_k l(x_k, u_k) h.

    l = 1/2 (e^T Q e + e_nu^T Q_nu e_nu + u^T R u + du^T R_d du) at the control instants,
    with e the pose error (heading wrapped), e_nu = nu - R(psi_d)^T eta_d_dot, u the command
    held over the period and du its change. The same number for every controller.
    """
    k = result.period_steps
    idx = np.arange(0, len(result.tau_cmd), k)
    x = result.x[idx]
    ref_eta = result.eta_d[idx]
    ref_dot = result.eta_d_dot[idx]
    e = x[:, 0:3] - ref_eta
    e[:, 2] = wrap(e[:, 2])
    c, s = np.cos(ref_eta[:, 2]), np.sin(ref_eta[:, 2])
    nu_d = np.column_stack([c * ref_dot[:, 0] + s * ref_dot[:, 1],
                            -s * ref_dot[:, 0] + c * ref_dot[:, 1], ref_dot[:, 2]])
    ev = x[:, 3:6] - nu_d
    u = result.tau[idx]
    du = np.diff(np.vstack([np.zeros(3), u]), axis=0)
    h = result.dt * k
    terms = (e**2 @ np.asarray(params.q_pose) + ev**2 @ np.asarray(params.q_vel)
             + u**2 @ np.asarray(params.r_tau) + du**2 @ np.asarray(params.r_rate))
    return float(0.5 * np.sum(terms) * h)


class DoMPCController:
    """The same OCP as :class:`controllers.ocp.TrackingOCP`, built with do-mpc.

    Parameters
    ----------
    model : VesselModel
    dt : float
        Scenario base period [s].
    **params
        :class:`controllers.nmpc.NMPCParams` fields (weights, horizon, K, clearance).
    """

    name = "do-mpc"

    def __init__(self, model: VesselModel, dt: float, **params):
        from controllers.nmpc import NMPCParams

        self.model = model
        self.params = NMPCParams(**params)
        self.period_steps = self.params.period_steps
        m = self.params.stage_periods
        if not isinstance(m, int):
            if len(set(m)) != 1:
                raise ValueError("DoMPCController: do-mpc has one stage length; stage_periods "
                                 f"must be uniform; got {m!r}")
            m = m[0]
        #: Stages per control period: our OCP weights each stage's running cost by it.
        self.m = int(m)
        self.h = dt * self.period_steps * self.m
        self._tk = self.h * np.arange(self.params.horizon + 1)
        self._build()

    def _build(self):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
        import casadi as ca

        pr, N, K = self.params, self.params.horizon, self.params.n_obstacles
        m = do_mpc.model.Model("discrete", "SX")
        x = m.set_variable("_x", "x", (6, 1))
        u = m.set_variable("_u", "tau", (3, 1))
        ref = m.set_variable("_tvp", "ref", (6, 1))
        # Obstacles as time-varying parameters: their predicted centre at each stage and the
        # required centre distance (constant-velocity prediction, as in our OCP).
        obs = m.set_variable("_tvp", "obs", (3 * K, 1)) if K else None
        m.set_rhs("x", self.model.rk4_expr(x, u, self.h, n_sub=pr.n_sub, smooth=pr.abs_smoothing))
        e = ca.vertcat(x[0] - ref[0], x[1] - ref[1], wrap(x[2] - ref[2]))
        ev = x[3:6] - ref[3:6]
        q, qv = ca.DM(pr.q_pose), ca.DM(pr.q_vel)
        stage = 0.5 * (ca.dot(q * e, e) + ca.dot(qv * ev, ev))
        # Running terms weighted by the stage length in control periods, as in TrackingOCP.
        m.set_expression("lterm", self.m * (stage + 0.5 * ca.dot(ca.DM(pr.r_tau) * u, u)))
        m.set_expression("mterm", pr.terminal_scale * stage)
        for j in range(K):
            d = ca.sqrt((x[0] - obs[3 * j]) ** 2 + (x[1] - obs[3 * j + 1]) ** 2 + 1e-6)
            m.set_expression(f"clear{j}", obs[3 * j + 2] - d)
        m.setup()
        mpc = do_mpc.controller.MPC(m)
        mpc.settings.n_horizon = N
        mpc.settings.t_step = self.h
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
        mpc.set_objective(lterm=m.aux["lterm"], mterm=m.aux["mterm"])
        mpc.set_rterm(tau=0.5 * self.m * np.asarray(pr.r_rate))
        tm = self.model.tau_max
        mpc.bounds["lower", "_u", "tau"] = -tm
        mpc.bounds["upper", "_u", "tau"] = tm
        for j in range(K):
            mpc.set_nl_cons(f"clear{j}", m.aux[f"clear{j}"], ub=0.0, soft_constraint=True,
                            penalty_term_cons=self.m * pr.slack_l1)
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t_now: self._tvp)
        with warnings.catch_warnings():
            # do-mpc 5.1.2 calls NumPy on CasADi values in its setup (CasADi's FutureWarning).
            warnings.simplefilter("ignore", FutureWarning)
            mpc.setup()
        self.mpc = mpc
        self._first = True
        self._psi = None
        self._used = False

    def reset(self, *, seed=None):
        # do-mpc keeps its previous solution and input inside the MPC object: a fresh build
        # is the reliable reset (skipped if nothing ran since the last build).
        if self._used:
            self._build()

    def step(self, obs: Observation) -> Command:
        from controllers.ocp import select_obstacles

        pr, K = self.params, self.params.n_obstacles
        x = np.array(obs.x, dtype=float)
        if self._psi is not None:
            x[2] = self._psi + wrap(x[2] - self._psi)
        times = obs.t + self._tk
        r = obs.reference.sample(times)
        c, s = np.cos(r.eta[:, 2]), np.sin(r.eta[:, 2])
        nu_d = np.column_stack([c * r.eta_dot[:, 0] + s * r.eta_dot[:, 1],
                                -s * r.eta_dot[:, 0] + c * r.eta_dot[:, 1], r.eta_dot[:, 2]])
        refs = np.hstack([r.eta, nu_d])
        if self._first:
            path = np.tile(x[:2], (len(times), 1))
        else:
            path = np.array([np.asarray(self.mpc.opt_x_num["_x", min(k + 1, pr.horizon), 0, -1]).ravel()[:2]
                             for k in range(pr.horizon + 1)])
        sel = select_obstacles(obs.obstacles, path, self._tk, K,
                               pr.d_safe + pr.usv_radius + pr.clearance_buffer)
        for k in range(pr.horizon + 1):
            self._tvp["_tvp", k, "ref"] = refs[k]
            if K:
                pos = sel[0:2] + self._tk[k] * sel[2:4]
                self._tvp["_tvp", k, "obs"] = np.vstack([pos, sel[4:5]]).ravel(order="F")
        self._used = True
        self.mpc.x0 = x
        if self._first:
            self.mpc.set_initial_guess()
            self._first = False
        u = np.asarray(self.mpc.make_step(x)).ravel()
        self._psi = x[2]
        st = self.mpc.solver_stats
        ok = bool(st.get("success", False))
        return Command(u, {"solver_ok": float(ok), "iterations": float(st.get("iter_count", -1))})


def _git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for mod in ("casadi", "numpy", "do_mpc"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out[mod] = __import__(mod).__version__
        except ImportError:
            out[mod] = None
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.peers", description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=2, help="number of paired trials [2]")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help="root seed of the trials [EVAL_SEED]")
    p.add_argument("--duration", type=float, default=None, help="trial length [s] (scenario's)")
    p.add_argument("--scenario", default="sports-boundary-v1")
    p.add_argument("--out", default="results/peers", help="output folder [results/peers]")
    p.add_argument("--compile", action="store_true",
                   help="use our compiled solvers (cached in $USVOPT_CACHE; the first build "
                        "compiles, about a minute)")
    p.add_argument("--no-dompc", action="store_true", help="skip do-mpc (our variants only)")
    p.add_argument("--fatrop", action="store_true",
                   help="also run nmpc with solver='fatrop' (row nmpc-fatrop)")
    p.add_argument("--hpipm-lib", default=None, metavar="DIR",
                   help="also run nmpc-rti with qp_solver='hpipm-direct' on CasADi's HPIPM "
                        "(row nmpc-rti-direct) and on the HPIPM build in DIR (row "
                        "nmpc-rti-avx2; python -m benchmarks.get_hpipm fetches acados's "
                        "AVX2/FMA build and prints DIR)")
    p.add_argument("--quick", action="store_true", help="1 trial of 10 s (smoke run)")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error(f"--trials must be >= 1; got {args.trials}")
    if args.quick:
        args.trials = 1
        args.duration = 10.0 if args.duration is None else args.duration
    over = {} if args.duration is None else {"duration": args.duration}
    try:
        sc = scenarios.make(args.scenario, **over)
    except ValueError as exc:
        parser.error(str(exc))
    if not args.no_dompc:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                import do_mpc  # noqa: F401
        except ImportError:
            print("do-mpc is not installed: pip install '.[peers]' (or pass --no-dompc)",
                  file=sys.stderr)
            return 2
    from controllers.nmpc import NMPC, NMPCRTI, NMPCParams

    model = VesselModel()
    common = {"slack_l2": 0.0}
    entries = [("nmpc", NMPC, {**common, "compile": args.compile})]
    if args.fatrop:
        entries.append(("nmpc-fatrop", NMPC, {**common, "compile": args.compile,
                                               "solver": "fatrop"}))
    entries.append(("nmpc-rti", NMPCRTI, {**common, "compile": args.compile}))
    hpipm_build = None
    if args.hpipm_lib:
        rti = {**common, "compile": args.compile, "qp_solver": "hpipm-direct"}
        entries.append(("nmpc-rti-direct", NMPCRTI, rti))
        entries.append(("nmpc-rti-avx2", NMPCRTI, {**rti, "hpipm_lib": args.hpipm_lib}))
        prov = Path(args.hpipm_lib) / "PROVENANCE.json"
        hpipm_build = json.loads(prov.read_text()) if prov.is_file() else {"folder": args.hpipm_lib}
    if not args.no_dompc:
        entries.append(("do-mpc", DoMPCController, common))
    params = NMPCParams(**common)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    times: dict[str, list] = {name: [] for name, _, _ in entries}
    iters: dict[str, list] = {name: [] for name, _, _ in entries}
    try:
        ctrls = {name: cls(model, sc.dt, **kw) for name, cls, kw in entries}
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    for i in range(args.trials):
        trial = sc.draw(args.seed, i)
        for name, _, _ in entries:
            t0 = time.perf_counter()
            res = simulate(sc, ctrls[name], trial=trial)
            wall = time.perf_counter() - t0
            ev = metrics.evaluate(res, sc)
            tel = res.telemetry
            rows.append({
                "trial": i, "controller": name, "status": res.status,
                "cost": closed_loop_cost(res, params), "e_rms": ev["e_rms"], "dmin": ev["dmin"],
                "violation": ev["violation"], "step_ms_median": float(np.median(res.compute_time) * 1e3),
                "step_ms_p95": ev["compute_ms_p95"], "step_ms_max": ev["compute_ms_max"],
                "fallbacks": float(np.nansum(1.0 - tel.get("solver_ok", np.ones(1)))),
                "iterations_mean": float(np.nanmean(tel.get("iterations", np.full(1, np.nan)))),
                "wall_s": wall,
                # Python glue around our solvers: the step's time minus the solve's.
                "glue_ms_median": (float(np.median(res.compute_time * 1e3 - tel["solve_ms"]))
                                   if "solve_ms" in tel else float("nan")),
            })
            times[name].append(res.compute_time * 1e3)
            iters[name].append(tel.get("iterations", np.full(1, np.nan)))
            print(f"trial {i} {name:15s} cost {rows[-1]['cost']:.4g} e_rms {ev['e_rms']:.3f} "
                  f"dmin {ev['dmin']:.3f} step median {rows[-1]['step_ms_median']:.2f} ms "
                  f"p95 {ev['compute_ms_p95']:.2f} ms", flush=True)

    summary = {}
    for name, _, _ in entries:
        ms = np.concatenate(times[name])
        mine = [r for r in rows if r["controller"] == name]
        summary[name] = {
            "steps": int(len(ms)), "step_ms_median": float(np.median(ms)),
            "step_ms_p95": float(np.percentile(ms, 95)), "step_ms_max": float(ms.max()),
            "cost_mean": float(np.mean([r["cost"] for r in mine])),
            "e_rms_mean": float(np.mean([r["e_rms"] for r in mine])),
            "dmin_min": float(np.nanmin([r["dmin"] for r in mine])),
            "fallbacks": float(np.sum([r["fallbacks"] for r in mine])),
            "failed_trials": int(sum(r["status"] != "ok" for r in mine)),
            "glue_ms_median": float(np.median([r["glue_ms_median"] for r in mine])),
            # Solver iterations per step (load-independent; do-mpc: IPOPT's).
            "iterations_mean": float(np.nanmean(np.concatenate(iters[name]))),
            "iterations_p95": float(np.nanpercentile(np.concatenate(iters[name]), 95)),
            "iterations_max": float(np.nanmax(np.concatenate(iters[name]))),
        }
    if "do-mpc" in summary:
        ref = summary["do-mpc"]
        for name in summary:
            summary[name]["speedup_vs_dompc_median"] = ref["step_ms_median"] / summary[name]["step_ms_median"]
            summary[name]["cost_vs_dompc"] = summary[name]["cost_mean"] / ref["cost_mean"]
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    with open(out / "trials.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    lines = ["| controller | median ms | p95 ms | max ms | speed-up vs do-mpc (median) | iterations mean / p95 / max | glue ms | closed-loop cost | cost / do-mpc | e_rms [m] | d_min [m] | fallbacks |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in summary.items():
        lines.append(
            f"| {name} | {s['step_ms_median']:.2f} | {s['step_ms_p95']:.2f} | {s['step_ms_max']:.1f} | "
            f"{s.get('speedup_vs_dompc_median', float('nan')):.2f} | "
            f"{s['iterations_mean']:.2f} / {s['iterations_p95']:.0f} / {s['iterations_max']:.0f} | "
            f"{s['glue_ms_median']:.3f} | {s['cost_mean']:.4g} | "
            f"{s.get('cost_vs_dompc', float('nan')):.4f} | {s['e_rms_mean']:.3f} | {s['dmin_min']:.3f} | "
            f"{s['fallbacks']:.0f} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    config = {
        "command": "python -m benchmarks.peers " + " ".join(argv if argv is not None else sys.argv[1:]),
        "seed": args.seed, "trials": args.trials, "scenario": sc.id,
        "scenario_fingerprint": sc.fingerprint(), "duration": sc.duration,
        "params": {name: (ctrls[name].get_params() if hasattr(ctrls[name], "get_params") else dict(common))
                   for name in ctrls},
        "versions": _versions(), "git_revision": _git_revision(), "platform": platform.platform(),
        "hpipm_build": hpipm_build,
        "note": "per-step times depend on machine load",
    }
    (out / "config.json").write_text(json.dumps(config, indent=2))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
