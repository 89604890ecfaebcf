"""The online GP-MPC residual on Table 5 trials: prediction error vs the oracle, closed loop
and per-step time vs ``nmpc``, and a learned-vs-true residual plot.

    python -m benchmarks.studies.gp_online                      # results/gpmpc/online/
    python -m benchmarks.studies.gp_online --trials 2 --duration 120 --out DIR

On trials 0..n-1 of ``sports-boundary-v1`` (``TUNE_SEED``: never the evaluation seed), each
trial is run by ``nmpc`` and by ``gpmpc`` (online learner, its defaults), one after the other in
one process, so their per-step times are taken side by side under the same load (compare
the ratios, not the milliseconds). Both controllers use their registry defaults (say which
solver and whether compiled: ``config.json`` records the parameters).

Prediction error: the learner is replayed on the run's measurements exactly as the controller
updated it (checked: the replay's final weights equal the controller's bit for bit); at each
control instant, the prediction of the coming period's residual (after that instant's update)
is compared, after ``--skip`` seconds, with the true one-step residual r_true and with the
oracle's learnable part (:mod:`benchmarks.studies.gp_oracle`): reduction = 1 - MS(r_true -
prediction) / MS(r_true), the oracle's with r_learn in place of the prediction.

Writes ``summary.md``, ``summary.json`` and ``config.json`` into ``--out`` (default
``results/gpmpc/online``) and the plot of trial 0 to ``--plot`` (default
``results/gpmpc/online_residual.png``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from benchmarks.harness.provenance import collect, finish, write_json
from benchmarks.harness.seeds import TUNE_SEED
from benchmarks.studies.gp_oracle import CHANNELS, SCENARIO, UNITS, decompose

MODULE = "benchmarks.studies.gp_online"

__all__ = ["replay", "main", "build_parser"]


def replay(ctrl, sc, trial, res) -> dict:
    """The controller's learner, rebuilt and fed the run's measurements as in the run.

    Returns
    -------
    dict
        ``pred`` (n, 3): at each control instant k, the prediction of the residual of period
        [t_k, t_k+1] at the true features (after the update at t_k); ``pred_std`` (n, 3) its
        latent standard deviation; ``coef`` (3, 7) the final weights.
    """
    from sklearn.base import clone

    learner = clone(ctrl.learner).reset()
    targets = ctrl._targets.__class__(ctrl._targets.h, ctrl._targets._a_nom,
                                      window=ctrl._targets.window)
    k = int(res.period_steps)
    starts = np.arange(0, len(res.tau) - k + 1, k)
    from usvopt.angles import wrap

    meas = res.x + trial.noise[: len(res.x)]
    meas[:, 2] = [wrap(float(v)) for v in meas[:, 2]]  # as the simulator measures it
    psi = res.x[starts, 2]
    z_true = np.column_stack([res.x[starts, 3:6], res.tau[starts], np.cos(psi), np.sin(psi)])
    pred, std = np.zeros((len(starts), 3)), np.zeros((len(starts), 3))
    for j, s in enumerate(starts):
        tau_prev = res.tau[s - 1] if s > 0 else np.zeros(3)
        sample = targets.push(meas[s], tau_prev)
        if sample is not None:
            learner.partial_fit(*sample)
        m, sd = learner.predict(z_true[j:j + 1], return_std=True)
        pred[j], std[j] = m[0], sd[0]
    return {"pred": pred, "pred_std": std, "coef": learner.coef_.copy()}


def _ms(a):
    return np.mean(a**2, axis=0)


def _plot(path: Path, part: dict, rep: dict, skip: float, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = part["t"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    for c, ax in enumerate(axes):
        ax.plot(t, part["r_true"][:, c], color="0.75", lw=0.6, label="true residual (with waves)")
        ax.plot(t, part["r_learn"][:, c], color="k", lw=1.0, label="learnable part (oracle)")
        ax.plot(t, rep["pred"][:, c], color="C3", lw=1.2, label="online model (in run)")
        sd = rep["pred_std"][:, c]
        ax.fill_between(t, rep["pred"][:, c] - 2 * sd, rep["pred"][:, c] + 2 * sd, color="C3",
                        alpha=0.15, lw=0)
        ax.axvline(skip, color="0.5", ls=":", lw=0.8)
        lo, hi = np.percentile(part["r_true"][:, c], [1, 99])
        pad = 0.3 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{CHANNELS[c]} [{UNITS[c]}]")
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=3, help="TUNE_SEED trials 0..n-1 (default 3)")
    ap.add_argument("--duration", type=float, default=120.0, help="trial length [s] (default 120)")
    ap.add_argument("--skip", type=float, default=30.0, help="evaluate after this time [s]")
    ap.add_argument("--gpmpc", type=str, default="{}",
                    help="JSON of gpmpc parameters beyond its defaults (default {})")
    ap.add_argument("--out", type=Path, default=Path("results/gpmpc/online"))
    ap.add_argument("--plot", type=Path, default=Path("results/gpmpc/online_residual.png"),
                    help="learned-vs-true residual plot of trial 0")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        gp_params = json.loads(args.gpmpc)
        if not isinstance(gp_params, dict):
            raise ValueError
    except ValueError:
        print("gp_online: --gpmpc must be a JSON object", file=sys.stderr)
        return 2
    if args.trials < 1 or not (args.duration > args.skip >= 0):
        print("gp_online: need --trials >= 1 and --duration > --skip >= 0", file=sys.stderr)
        return 2
    import controllers
    from usvopt import scenarios
    from usvopt.metrics import evaluate
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    info = collect(MODULE, argv)
    model = VesselModel()
    sc = scenarios.make(SCENARIO, duration=args.duration)
    nmpc = controllers.make("nmpc", model, sc.dt)
    gpmpc = controllers.make("gpmpc", model, sc.dt, **gp_params)
    if not gpmpc.params.online:
        print("gp_online: the gpmpc must be the online one (online=True)", file=sys.stderr)
        return 2
    trials, parts, reps = [], [], []
    times = {"nmpc": [], "gpmpc": []}
    for i in range(args.trials):
        trial = sc.draw(TUNE_SEED, i)
        r_n = simulate(sc, nmpc, trial=trial)
        r_g = simulate(sc, gpmpc, trial=trial)
        part = decompose(sc, trial, r_g, model, n_sub=gpmpc.params.n_sub)
        rep = replay(gpmpc, sc, trial, r_g)
        if not np.array_equal(rep["coef"], gpmpc.learner.coef_):
            print("gp_online: the replayed learner differs from the controller's",
                  file=sys.stderr)
            return 1
        times["nmpc"].append(r_n.compute_time)
        times["gpmpc"].append(r_g.compute_time)
        m_n, m_g = evaluate(r_n, sc), evaluate(r_g, sc)
        trials.append({"index": i, "e_rms_nmpc": m_n["e_rms"], "e_rms_gpmpc": m_g["e_rms"],
                       "fallbacks_nmpc": float(r_n.telemetry["fallbacks"][-1]),
                       "fallbacks_gpmpc": float(r_g.telemetry["fallbacks"][-1]),
                       "coef_final": rep["coef"]})
        parts.append(part)
        reps.append(rep)
        if i == 0:
            args.plot.parent.mkdir(parents=True, exist_ok=True)
            _plot(args.plot, part, rep, args.skip,
                  f"{SCENARIO}, TUNE_SEED trial 0: one-step velocity residual, learned in the "
                  f"run vs true (gpmpc online, shaded: +-2 sd)")
    sel = [p["t"] >= args.skip for p in parts]
    rt = np.concatenate([p["r_true"][m] for p, m in zip(parts, sel)])
    rl = np.concatenate([p["r_learn"][m] for p, m in zip(parts, sel)])
    pr = np.concatenate([r["pred"][m] for r, m in zip(reps, sel)])
    ms_t = _ms(rt)
    rows = []
    for c, name in enumerate(CHANNELS):
        oracle = 1 - _ms(rt - rl)[c] / ms_t[c]
        learned = 1 - _ms(rt - pr)[c] / ms_t[c]
        rows.append({"channel": name, "unit": UNITS[c], "rms_true": float(np.sqrt(ms_t[c])),
                     "rms_error_online": float(np.sqrt(_ms(rt - pr)[c])),
                     "oracle_reduction": float(oracle), "online_reduction": float(learned),
                     "share_of_oracle": float(learned / oracle) if oracle > 0 else None,
                     "target_applies": bool(oracle >= 0.10)})
    tn, tg = np.concatenate(times["nmpc"]), np.concatenate(times["gpmpc"])
    timing = {"median_nmpc_ms": 1e3 * float(np.median(tn)), "median_gpmpc_ms": 1e3 * float(np.median(tg)),
              "p95_nmpc_ms": 1e3 * float(np.percentile(tn, 95)),
              "p95_gpmpc_ms": 1e3 * float(np.percentile(tg, 95))}
    timing["median_ratio"] = timing["median_gpmpc_ms"] / timing["median_nmpc_ms"]
    timing["p95_ratio"] = timing["p95_gpmpc_ms"] / timing["p95_nmpc_ms"]
    en = np.array([t["e_rms_nmpc"] for t in trials])
    eg = np.array([t["e_rms_gpmpc"] for t in trials])
    closed = {"e_rms_nmpc_mean": float(en.mean()), "e_rms_gpmpc_mean": float(eg.mean()),
              "paired_change_pct_mean": float(100 * np.mean(eg / en - 1))}
    solver = {"nmpc": {k: nmpc.get_params().get(k) for k in ("solver", "compile")},
              "gpmpc": {k: gpmpc.get_params().get(k) for k in ("solver", "compile")}}
    lines = [f"# Online GP-MPC residual on {SCENARIO} (TUNE_SEED trials 0..{args.trials - 1}, "
             f"{args.duration:g} s)", "",
             f"Produced by `python -m {MODULE} --trials {args.trials} --duration {args.duration:g}"
             f" --skip {args.skip:g}" + (f" --gpmpc '{args.gpmpc}'" if gp_params else "") + "`; "
             "configuration in config.json. Solvers: " + json.dumps(solver) + ".", "",
             "## One-step residual prediction, after t = %g s" % args.skip, "",
             "| channel | unit | RMS true residual | RMS error, online model | oracle reduction % "
             "| online reduction % | share of the oracle's % | target (>= 60 %) applies |",
             "|---|---|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        share = "n/a" if r["share_of_oracle"] is None else f"{100 * r['share_of_oracle']:.0f}"
        lines.append(f"| {r['channel']} | {r['unit']} | {r['rms_true']:.4g} | {r['rms_error_online']:.4g} "
                     f"| {100 * r['oracle_reduction']:.1f} | {100 * r['online_reduction']:.1f} "
                     f"| {share} | {'yes' if r['target_applies'] else 'no'} |")
    lines += ["", "## Closed loop and per-step time (same trials, same process)", "",
              "| trial | e_RMS nmpc [m] | e_RMS gpmpc [m] | change % | fallbacks nmpc | fallbacks gpmpc |",
              "|---:|---:|---:|---:|---:|---:|"]
    for t in trials:
        lines.append(f"| {t['index']} | {t['e_rms_nmpc']:.4f} | {t['e_rms_gpmpc']:.4f} "
                     f"| {100 * (t['e_rms_gpmpc'] / t['e_rms_nmpc'] - 1):+.1f} "
                     f"| {t['fallbacks_nmpc']:.0f} | {t['fallbacks_gpmpc']:.0f} |")
    lines += ["", f"Mean paired change of e_RMS: {closed['paired_change_pct_mean']:+.1f} %.", "",
              "| per-step time | nmpc [ms] | gpmpc [ms] | ratio |", "|---|---:|---:|---:|",
              f"| median | {timing['median_nmpc_ms']:.2f} | {timing['median_gpmpc_ms']:.2f} | {timing['median_ratio']:.2f} |",
              f"| p95 | {timing['p95_nmpc_ms']:.2f} | {timing['p95_gpmpc_ms']:.2f} | {timing['p95_ratio']:.2f} |",
              "", "Per-step times (the controller call, time.perf_counter) on a shared, loaded "
              "machine: only the ratios, taken side by side in one process, mean anything.", ""]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.md").write_text("\n".join(lines), encoding="utf-8")
    write_json(args.out / "summary.json", {"prediction": rows, "trials": trials, "timing": timing,
                                           "closed_loop": closed, "solvers": solver})
    write_json(args.out / "config.json", {
        **finish(info), "scenario": SCENARIO, "fingerprint": sc.fingerprint(), "seed": TUNE_SEED,
        "trials": list(range(args.trials)), "duration": args.duration, "skip": args.skip,
        "controllers": {"nmpc": nmpc.get_params(), "gpmpc": gpmpc.get_params()}})
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
