"""Where the sliding-mode family's chattering comes from: ``python -m benchmarks.studies.smc_noise``.

Under ``sports-boundary-v1``'s sensor noise (1 cm position, 0.3 deg heading, 5 mm/s and
0.3 deg/s velocity) and CyberShip II's actuator limits (2 N, 1.5 N, 1.5 N m), the article's
nominal APTSMC (T1 = T2 = 1) saturates the thrusters on almost every step. Two mechanisms are
measured apart, and a third that the measurements turned up:

(i) stiffness: near s = 0 the law is, to first order, a linear feedback of the error whose
    gain scales with 1 / T (zeta's slope inside sigma times xi's linear gain), so millimetres
    of noise become newtons;
(ii) the reaching laws' fractional powers sig^p(s), 0 < p < 1 (APTSMC's |s|^(1-k2) sgn s,
     NFTSMC's sig^rho(s)), whose slope is unbounded at s = 0, whatever T; the option ``delta``
     (``controllers.smc.sig_c1``) regularises them;
(iii) the switching term K_hat sw(s / phi): without a dead-zone above the noise of s, that noise
     pumps the adaptive K_hat up to K_max (|s| > 0 always, K_hat_dot = b |s|) wherever the
     command is not saturated (the freeze holds it otherwise), and a boundary layer phi not much
     wider than the noise of s turns it into a random force of amplitude up to K_max M.

Two studies:

A. open loop, at the settled point: the vessel exactly on the reference (at ``--points`` times
   of the course, body velocity R^T eta_d_dot), measured with ``--samples`` independent noise
   draws of the scene's ``SensorNoise``; K_hat at the mean final value of study B's runs with
   the registered noise (for the adaptive laws: where the noise drove it). Per additive term of the virtual
   acceleration (``SMCController.error_terms``) the RMS of its force M R^T a_term [N, N, N m],
   and for the whole command the fraction of samples beyond the limits and the chattering a
   white measurement noise predicts, J_ch ~ f_ctrl E|sat(tau') - sat(tau'')| summed over the
   channels (tau', tau'' at two independent draws; the applied force is saturated).
B. closed loop, TUNE_SEED trials (``--trials``, the full 120 s run, obstacles removed): J_ch,
   e_rms, T_s, the fraction of steps whose command saturates, the final K_hat, with the scene's
   noise as registered, without noise, with position/heading noise only and with velocity noise
   only.

Configurations: the four controllers at their defaults; APTSMC at T1 = T2 = T for T in
``--T-grid`` with its default options, with ``delta = 0`` (the bare fractional power), with
``delta = 1`` (the top of the tuning box: xi's fractional term linear over the whole noise
band of s), without the adaptation dead-zone (``adapt_deadzone = 0``, so the noise drives
K_hat) and with the switching term removed (``K_max`` tiny, i.e. no adaptive switching): the
three mechanisms' shares.

Writes ``--out`` (default ``results/smc_noise/``): ``README.md`` (tables), ``summary.json``,
``config.json`` (command, seeds, versions, git revision, scenario fingerprint).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import seeds
from benchmarks.harness.provenance import collect, finish, write_json

__all__ = ["main", "build_parser", "configurations", "open_loop", "closed_loop", "NOISE_VARIANTS"]

SCENARIO_ID = "sports-boundary-v1"

#: Noise variants of study B: name -> SensorNoise std [m, m, rad, m/s, m/s, rad/s] (None: as
#: registered; () : no noise).
NOISE_VARIANTS = {
    "registered": None,
    "none": (),
    "pose only": "pose",
    "velocity only": "velocity",
}

#: K_max that switches the adaptive switching term off (K_hat cannot grow from K0 = 0).
NO_SWITCH = 1e-9


def configurations(T_grid) -> list[tuple[str, str, dict]]:
    """(label, controller, params) of every configuration studied."""
    out = [(n, n, {}) for n in ("aptsmc", "asmc", "nftsmc", "fsmc")]
    for T in T_grid:
        base = {"T1": float(T), "T2": float(T)}
        if T != 1.0:
            out.append((f"aptsmc T={T:g}", "aptsmc", base))
        out.append((f"aptsmc T={T:g} delta=0", "aptsmc", {**base, "delta": 0.0}))
        out.append((f"aptsmc T={T:g} delta=1", "aptsmc", {**base, "delta": 1.0}))
        out.append((f"aptsmc T={T:g} no dead-zone", "aptsmc", {**base, "adapt_deadzone": 0.0}))
        out.append((f"aptsmc T={T:g} no switch", "aptsmc", {**base, "K_max": NO_SWITCH}))
    return out


def _scenario(noise_variant=None, duration=None):
    from usvopt import scenarios
    from usvopt.disturbance import SensorNoise

    kw: dict = {"obstacles": None}
    if duration is not None:
        kw["duration"] = duration
    sc = scenarios.make(SCENARIO_ID, **kw)
    v = NOISE_VARIANTS.get(noise_variant) if noise_variant is not None else None
    if v == ():
        sc = sc.replace(noise=None)
    elif v in ("pose", "velocity"):
        std = np.asarray(sc.noise.std, dtype=float)
        std[3:] = 0.0 if v == "pose" else std[3:]
        std[:3] = 0.0 if v == "velocity" else std[:3]
        sc = sc.replace(noise=SensorNoise(std=tuple(std)))
    return sc


def open_loop(name: str, params: dict, *, points: int = 10, samples: int = 2000,
              seed: int = seeds.TUNE_SEED, K_hat=None) -> dict:
    """Study A for one configuration (see the module docstring).

    Returns
    -------
    dict
        ``K_hat`` used (``K_hat`` if given, else K_max for an adaptive law, K for a fixed one),
        ``term_rms`` {term: [N, N, N m]} (RMS over samples of the term's force minus its
        noise-free value), ``model_rms`` (the force map's own noise: C nu + D nu and the
        kinematic terms), ``tau_rms`` (the whole command's), ``saturated`` (fraction of samples
        beyond a limit), ``j_ch_pred`` [N/s].
    """
    import casadi as ca

    import controllers
    from usvopt.errordyn import ErrorDynamics
    from usvopt.model import VesselModel

    sc = _scenario()
    model = VesselModel()
    ctrl = controllers.make(name, model, sc.dt, **params)
    p = ctrl.params
    K0 = ctrl._K0
    if K_hat is not None:
        K = np.asarray(K_hat, dtype=float)
    elif ctrl._adapt_gain() > 0 and p.K_max is not None:
        K = np.maximum(np.asarray(p.K_max, dtype=float), K0)
    else:
        K = K0
    # One Function of the measured state: each term's force M R(psi)^T a_term and the command
    # (the shared force map), mapped over the noise draws.
    ed = ErrorDynamics(model)
    extra = [ca.SX.sym(n, m) for n, m in ctrl._extra_inputs()]
    Ks = ca.SX.sym("K", 3)
    out = ctrl.error_terms(ed.x1, ed.x2, Ks, *extra)
    terms = out[:-1]
    MRt = ca.mtimes(ca.DM(model.M_num), model.R_expr(ed.x[2]).T)
    forces = [ca.mtimes(MRt, a) for a in terms]
    tau = ca.substitute(ed.tau_of_a, ed.a, sum(terms, ca.SX.zeros(3)))
    fun = ca.Function("forces", [*ed.inputs, Ks, *extra], [*forces, tau])
    fmap = fun.map(samples)
    ex = ctrl._extra_args()
    rng = np.random.default_rng([seed, 77])
    std = np.asarray(sc.noise.std, dtype=float)
    ref = sc.ref
    idx = np.linspace(len(sc.t) * 0.15, len(sc.t) - 1, points).astype(int)
    tmax = np.asarray(sc.tau_max, dtype=float)
    f_ctrl = 1.0 / ctrl.period
    nt = len(ctrl.term_names)
    term_sq = np.zeros((nt, 3))
    model_sq = np.zeros(3)
    tau_sq = np.zeros(3)
    n_sat = 0
    tv = 0.0
    for k in idx:
        eta_d, eta_d_dot, eta_d_ddot = ref.eta[k], ref.eta_dot[k], ref.eta_ddot[k]
        c, s_ = np.cos(eta_d[2]), np.sin(eta_d[2])
        x_true = np.concatenate([eta_d, [c * eta_d_dot[0] + s_ * eta_d_dot[1],
                                         -s_ * eta_d_dot[0] + c * eta_d_dot[1], eta_d_dot[2]]])
        r0 = [np.asarray(v).ravel() for v in fun(x_true, eta_d, eta_d_dot, eta_d_ddot, K, *ex)]
        X = (x_true[None, :] + rng.standard_normal((samples, 6)) * std).T
        rs = [np.asarray(v) for v in fmap(X, eta_d, eta_d_dot, eta_d_ddot, K, *ex)]
        ft = np.stack([r - r0[i][:, None] for i, r in enumerate(rs[:nt])])     # (nt, 3, samples)
        taus = rs[nt].T                                                          # (samples, 3)
        term_sq += (ft ** 2).sum(axis=2)
        fm = (taus - r0[nt]).T - ft.sum(axis=0)
        model_sq += (fm ** 2).sum(axis=1)
        tau_sq += ((taus - taus.mean(axis=0)) ** 2).sum(axis=0)
        n_sat += int(np.sum(np.any(np.abs(taus) > tmax, axis=1)))
        clipped = np.clip(taus, -tmax, tmax)
        tv += float(np.abs(clipped[1:] - clipped[:-1]).sum(axis=1).mean())
    count = samples * len(idx)
    return {
        "term_rms": {n: np.sqrt(term_sq[i] / count).tolist() for i, n in enumerate(ctrl.term_names)},
        "model_rms": np.sqrt(model_sq / count).tolist(),
        "tau_rms": np.sqrt(tau_sq / count).tolist(),
        "saturated": n_sat / count,
        "j_ch_pred": f_ctrl * tv / len(idx),
        "K_hat": np.asarray(K, dtype=float).tolist(),
    }


def _closed_task(task):
    import controllers
    from usvopt import metrics
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    label, name, params, variant, index, duration = task
    sc = _scenario(variant, duration)
    ctrl = controllers.make(name, VesselModel(), sc.dt, **params)
    res = simulate(sc, ctrl, seed=seeds.TUNE_SEED, index=index)
    if not res.ok:
        return {"label": label, "variant": variant, "index": index, "status": res.status}
    m = metrics.evaluate(res, sc)
    tel = res.telemetry
    return {"label": label, "variant": variant, "index": index, "status": res.status,
            "e_rms": m["e_rms"], "ts": m["ts"], "j_ch": m["j_ch"],
            "saturated": float(np.nanmean(tel["saturated"])),
            "K_final": [float(tel[f"K_{c}"][-1]) for c in ("x", "y", "psi")]}


def closed_loop(configs, variants, trials: int, duration=None, workers: int = 2) -> list[dict]:
    """Study B: one record per (configuration, noise variant, trial)."""
    tasks = [(lab, n, p, v, k, duration) for lab, n, p in configs for v in variants
             for k in range(trials)]
    if workers > 1:
        with mp.get_context("fork").Pool(workers) as pool:
            return list(pool.imap(_closed_task, tasks))
    return [_closed_task(t) for t in tasks]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.smc_noise", description=__doc__.split("\n")[0])
    p.add_argument("--T-grid", default="1,2,5,10,20,50", help="APTSMC T1 = T2 values [s]")
    p.add_argument("--points", type=int, default=10, help="course points of study A")
    p.add_argument("--samples", type=int, default=1000, help="noise draws per point (study A)")
    p.add_argument("--trials", type=int, default=3, help="TUNE_SEED trials of study B")
    p.add_argument("--duration", type=float, default=None, help="shorten study B's runs [s]")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="results/smc_noise")
    p.add_argument("--quick", action="store_true", help="smoke run: T = 1, 2 points x 50 samples, "
                   "1 trial of 5 s, two noise variants")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        T_grid = [float(v) for v in args.T_grid.split(",") if v.strip()]
    except ValueError:
        parser.exit(2, f"smc_noise: --T-grid must be comma-separated numbers; got {args.T_grid!r}\n")
    if not T_grid or min(T_grid) <= 0:
        parser.exit(2, "smc_noise: --T-grid values must be positive\n")
    for flag in ("points", "samples", "trials", "workers"):
        if getattr(args, flag) < 1:
            parser.exit(2, f"smc_noise: --{flag} must be a positive integer\n")
    variants = list(NOISE_VARIANTS)
    if args.quick:
        T_grid, args.points, args.samples, args.trials = [1.0], 2, 50, 1
        args.duration = args.duration or 5.0
        variants = ["registered", "none"]
    t0 = time.perf_counter()
    info = collect("benchmarks.studies.smc_noise", argv)
    configs = configurations(T_grid)
    recs = closed_loop(configs, variants, args.trials, args.duration, args.workers)
    B: dict = {}
    for lab, _, _ in configs:
        B[lab] = {}
        for v in variants:
            rs = [r for r in recs if r["label"] == lab and r["variant"] == v]
            ok = [r for r in rs if r["status"] == "ok"]
            agg = {k: float(np.mean([r[k] for r in ok])) if ok else float("nan")
                   for k in ("e_rms", "j_ch", "saturated")}
            ts = [r["ts"] for r in ok if np.isfinite(r["ts"])]
            agg["ts"] = float(np.mean(ts)) if ts else float("nan")
            agg["settled"] = len(ts) / len(ok) if ok else 0.0
            agg["K_final"] = np.mean([r["K_final"] for r in ok], axis=0).tolist() if ok else None
            agg["failed"] = len(rs) - len(ok)
            B[lab][v] = agg
    A = {lab: open_loop(n, p, points=args.points, samples=args.samples,
                        K_hat=B[lab][variants[0]]["K_final"]) for lab, n, p in configs}
    import controllers
    from usvopt.model import VesselModel

    sc = _scenario(duration=args.duration)
    params = {lab: controllers.make(n, VesselModel(), sc.dt, **p).get_params() for lab, n, p in configs}
    cfg = {**info, "seed": {"TUNE_SEED": seeds.TUNE_SEED, "trials": list(range(args.trials))},
           "scenario": {"id": SCENARIO_ID, "overrides": {"obstacles": None, "duration": args.duration},
                        "fingerprint": sc.fingerprint(), "noise_std": list(sc.noise.std),
                        "tau_max": [float(v) for v in np.asarray(sc.tau_max, dtype=float)]},
           "T_grid": T_grid, "points": args.points, "samples": args.samples, "variants": variants,
           "params": params, "wall_time_s": time.perf_counter() - t0}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "config.json", finish(cfg))
    write_json(out / "summary.json", {"open_loop": A, "closed_loop": B})
    _write_readme(out / "README.md", cfg, A, B, configs, variants)
    print(f"wrote {out} in {cfg['wall_time_s']:.0f} s")
    return 0


def _fmt3(v) -> str:
    return " / ".join(f"{x:.3g}" for x in v)


def _write_readme(path: Path, cfg, A, B, configs, variants) -> None:
    L = ["# Where the sliding-mode family's chattering comes from", "",
         f"Command: `{cfg['command']}` (git {cfg['git_revision']}, {cfg['wall_time_s']:.0f} s on a "
         "shared 2-core machine). Scenario `sports-boundary-v1` without obstacles (fingerprint "
         f"{cfg['scenario']['fingerprint']}), noise std {cfg['scenario']['noise_std']} "
         "[m, m, rad, m/s, m/s, rad/s], limits "
         f"{cfg['scenario']['tau_max']} [N, N, N m]. See the docstring of "
         "`benchmarks/smc_noise.py` for the method; the controllers' parameters are in "
         "`config.json`.", "",
         "## A. Open loop: force noise per term at the settled point", "",
         f"Vessel exactly on the reference at {cfg['points']} points of the course, "
         f"{cfg['samples']} noise draws each; K_hat as at the end of B's runs (last column of B). RMS of each "
         "term's force M R^T a_term, per channel (surge [N] / sway [N] / yaw [N m]); "
         "'model' is the force map's own noise (C nu + D nu, kinematic terms). Predicted J_ch: "
         "f_ctrl E|sat(tau') - sat(tau'')| over independent draws (white noise, no loop).", "",
         "| configuration | term RMS force [N, N, N m] | model | whole command RMS | saturated | predicted J_ch [N/s] |",
         "|---|---|---|---|---|---|"]
    for lab, _, _ in configs:
        a = A[lab]
        terms = "; ".join(f"{n}: {_fmt3(v)}" for n, v in a["term_rms"].items())
        L.append(f"| {lab} | {terms} | {_fmt3(a['model_rms'])} | {_fmt3(a['tau_rms'])} | "
                 f"{100 * a['saturated']:.0f}% | {a['j_ch_pred']:.1f} |")
    L += ["", "## B. Closed loop, TUNE_SEED trials " + str(cfg["seed"]["trials"]), "",
          "Means over the trials. J_ch [N/s] / saturated steps [%] / e_rms [m] / T_s [s] "
          "(mean over the settled trials; settled fraction in brackets) per noise variant; final "
          "K_hat with the registered noise.", "",
          "| configuration | " + " | ".join(variants) + " | K_hat final (registered) |",
          "|---|" + "---|" * len(variants) + "---|"]
    for lab, _, _ in configs:
        cells = []
        for v in variants:
            b = B[lab][v]
            ts = f"{b['ts']:.1f}" if np.isfinite(b["ts"]) else "-"
            cells.append(f"{b['j_ch']:.1f} / {100 * b['saturated']:.0f}% / {b['e_rms']:.3f} / "
                         f"{ts} ({100 * b['settled']:.0f}%)")
        kf = B[lab][variants[0]]["K_final"]
        L.append(f"| {lab} | " + " | ".join(cells) + f" | {_fmt3(kf) if kf else 'n/a'} |")
    path.write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    sys.exit(main())
