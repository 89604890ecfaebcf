"""How much of the GP-MPC residual is learnable on a Table 5 trial: the oracle split.

    python -m benchmarks.studies.gp_oracle                      # results/gpmpc/oracle.md
    python -m benchmarks.studies.gp_oracle --trials 3 --duration 120 --out DIR

On trials of ``sports-boundary-v1`` (``TUNE_SEED``, never the evaluation seed), driven by
``nmpc``, the one-step velocity residual of the nominal model over one control period h
(:mod:`usvopt.gp`: r_true = (nu(t + h) - F_nom(x(t), tau)_nu) / h at the true state) is split,
exactly, with the trial's true plant parameters and its exogenous inputs re-realised part by
part (the scenario's :class:`usvopt.disturbance.Composite` draws each part from its own child
stream, so the parts are reproduced bit for bit and checked to sum to the trial's input):

``learnable``  r_learn: the true plant integrated over the period from the true state with
               the current and the Gauss-Markov bias but without waves (what a model of
               (nu, tau) plus a slow bias can know); of it, ``plant`` (r_model: the plant
               perturbation alone, no disturbance) is the part a model of (nu, tau) alone can.
``waves``      r_true - r_learn (JONSWAP forces at Tp ~ 1 s, which a 0.1 s model of (nu, tau)
               cannot predict).
``sensor``     y - r_true, y the target the controller can form from two measurements
               (:func:`usvopt.gp_online.online_targets`).

Writes ``oracle.md`` (the table) and ``config.json`` into ``--out`` (default
``results/gpmpc``). Shares are of mean squares (not variances: a residual's mean, the bias, is
learnable too), on samples after ``--skip`` seconds (the learner's evaluation window).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from benchmarks.harness.provenance import collect, finish, write_json
from benchmarks.harness.seeds import TUNE_SEED

MODULE = "benchmarks.studies.gp_oracle"
SCENARIO = "sports-boundary-v1"
CHANNELS = ("surge", "sway", "yaw")
UNITS = ("m/s^2", "m/s^2", "rad/s^2")

__all__ = ["disturbance_parts", "learnable_input", "residual_function", "decompose",
           "oracle_rows", "main", "build_parser"]


def disturbance_parts(sc, trial) -> dict:
    """The trial's exogenous input W (n_steps, 8) re-realised part by part.

    Returns
    -------
    dict
        class name of each part of the scenario's Composite disturbance -> its W.

    Raises
    ------
    ValueError
        The scenario's disturbance is not a Composite or the parts do not sum to the trial's W.
    """
    from usvopt.disturbance import Composite
    from usvopt.scenarios import trial_seed

    dist = sc.disturbance
    if not isinstance(dist, Composite):
        raise ValueError(f"disturbance_parts: scenario {sc.id!r} has no Composite disturbance")
    ss = trial_seed(trial.seed, trial.index)
    # Scenario.draw's second child stream is the disturbance's (see usvopt.scenarios).
    kid = np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (1,))
    rng = np.random.default_rng(kid)
    t = sc.t[:-1]
    parts = {}
    for p, child in zip(dist.parts, rng.spawn(len(dist.parts))):
        parts[type(p).__name__] = p.realize(t, child)
    total = sum(parts.values())
    if not np.allclose(total, trial.W, rtol=0, atol=1e-12):
        raise ValueError("disturbance_parts: the re-realised parts do not sum to the trial's W")
    return parts


def learnable_input(sc, trial) -> np.ndarray:
    """The trial's exogenous input without its waves (n_steps, 8): current and Gauss-Markov
    bias, the part of W a model of (nu, tau) plus a slow bias can know."""
    return trial.W - disturbance_parts(sc, trial).get("JonswapWaves", 0.0)


def residual_function(model, plant_params, dt: float, plant_n_sub: int, k: int,
                      n_sub: int = 1):
    """The one-step residual of the nominal model over one control period h = k dt.

    Returns
    -------
    casadi.Function
        ``(x0[6], tau[3], W[8 x k]) -> r[3]`` [m/s^2, m/s^2, rad/s^2]:
        r = (nu(t + h) - F_nom(x0, tau)_nu) / h, nu(t + h) the plant with ``plant_params``
        (:func:`usvopt.model.plant_step_function`, ``plant_n_sub`` sub-steps per base step
        ``dt``) driven by the exogenous input W over the period, F_nom ``model``'s RK4 over h
        with ``n_sub`` sub-steps (the controller's). Symbolic (SX), so it can be
        differentiated.
    """
    import casadi as ca

    from usvopt.model import W_SIZE, plant_step_function

    h = k * dt
    plant = plant_step_function(plant_params, dt, int(plant_n_sub), k)
    x, tau, W = ca.SX.sym("x", 6), ca.SX.sym("tau", 3), ca.SX.sym("W", W_SIZE, k)
    nom = model.rk4_step(h, n_sub)(x, tau, ca.SX.zeros(3), ca.SX.zeros(2))
    r = (plant(x, tau, W)[3:6, -1] - nom[3:6]) / h
    return ca.Function("oracle_residual", [x, tau, W], [r], ["x0", "tau", "W"], ["r"])


def decompose(sc, trial, res, model, *, n_sub: int = 1) -> dict:
    """Per control period of a run: features, targets and the oracle parts of the residual.

    Returns
    -------
    dict of ndarray
        ``t`` (n,), ``z_true`` (n, 8) (true velocity at the period's start, applied force,
        cos and sin of the true heading), ``z`` / ``y`` (n, 8) / (n, 3) (measured features and targets, as the controller forms
        them), ``r_true``, ``r_learn``, ``r_plant`` (n, 3) [m/s^2, m/s^2, rad/s^2].
    """
    from usvopt.gp_online import online_targets

    k = int(res.period_steps)
    dt = float(res.dt)
    h = k * dt
    starts = np.arange(0, len(res.tau) - k + 1, k)
    n = len(starts)
    x = res.x
    tau = res.tau[starts]
    W_learn = learnable_input(sc, trial)
    F = model.rk4_step(h, n_sub).map(n)
    nom = np.asarray(F(x[starts].T, tau.T, np.zeros((3, n)), np.zeros((2, n)))).T[:, 3:6]
    resid = residual_function(model, trial.plant_params, dt, sc.n_sub, k, n_sub)
    W0 = np.zeros((8, k))
    end_true = x[starts + k, 3:6]
    r_learn = np.array([np.asarray(resid(x[s], tt, W_learn[s:s + k].T)).ravel()
                        for s, tt in zip(starts, tau)])
    r_plant = np.array([np.asarray(resid(x[s], tt, W0)).ravel() for s, tt in zip(starts, tau)])
    meas = x + trial.noise[: len(x)]
    a_nom = model.f.map(n)

    def acc(nu, tq):
        xs = np.zeros((len(nu), 6))
        xs[:, 3:6] = nu
        return np.asarray(a_nom(xs.T, tq.T, np.zeros((3, len(nu))))).T[:, 3:6]

    ends = np.append(starts, starts[-1] + k)
    z, y = online_targets(meas[ends, 3:6], tau, h, acc, psi=meas[ends, 2])
    psi = x[starts, 2]
    z_true = np.column_stack([x[starts, 3:6], tau, np.cos(psi), np.sin(psi)])
    return {"t": res.t[starts], "z_true": z_true, "z": z, "y": y,
            "r_true": (end_true - nom) / h, "r_learn": r_learn, "r_plant": r_plant}


def _ms(a: np.ndarray) -> np.ndarray:
    return np.mean(a**2, axis=0)


def oracle_rows(parts: list[dict], *, skip: float) -> list[dict]:
    """The oracle table: per channel, mean squares and shares (see the module docstring).

    ``affine`` is the share of MS(r_true) that the learner's model class captures when fed
    the learnable part exactly: the batch least-squares fit, per trial, of r_learn on
    phi(z_true) = [1, nu, tau, cos psi, sin psi] (:class:`usvopt.gp_online.OnlineResidual`'s
    basis, no forgetting) - the ceiling of that model class, fixed over a trial.
    """
    from usvopt.gp_online import OnlineResidual

    cat = {key: np.concatenate([p[key][p["t"] >= skip] for p in parts])
           for key in ("y", "r_true", "r_learn", "r_plant")}
    fits = []
    for p in parts:
        m = p["t"] >= skip
        est = OnlineResidual(prior_std=(1e3,) * 3, noise_std=(1.0,) * 3)
        Phi = est.basis(p["z_true"][m])
        coef, *_ = np.linalg.lstsq(Phi, p["r_learn"][m], rcond=None)
        fits.append(Phi @ coef)
    fit = np.concatenate(fits)
    y, rt, rl, rp = cat["y"], cat["r_true"], cat["r_learn"], cat["r_plant"]
    ms_y, ms_t = _ms(y), _ms(rt)
    rows = []
    for c, name in enumerate(CHANNELS):
        rows.append({
            "channel": name, "unit": UNITS[c], "n": int(len(y)),
            "ms_measured": float(ms_y[c]), "ms_true": float(ms_t[c]),
            "share_learnable": float(1 - _ms(rt - rl)[c] / ms_t[c]),
            "share_plant": float(1 - _ms(rt - rp)[c] / ms_t[c]),
            "share_waves": float(_ms(rt - rl)[c] / ms_t[c]),
            "share_sensor_of_measured": float(_ms(y - rt)[c] / ms_y[c]),
            "oracle_reduction_true": float(1 - _ms(rt - rl)[c] / ms_t[c]),
            "oracle_reduction_measured": float(1 - _ms(y - rl)[c] / ms_y[c]),
            "affine_reduction_true": float(1 - _ms(rt - fit)[c] / ms_t[c]),
        })
    return rows


def run_trials(n_trials: int, duration: float, controller: str = "nmpc", params: dict | None = None,
               seed: int = TUNE_SEED):
    """Closed-loop runs of ``controller`` on trials 0 .. n-1 of ``seed``: [(sc, trial, result)]."""
    import controllers
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = scenarios.make(SCENARIO, duration=duration)
    ctrl = controllers.make(controller, VesselModel(), sc.dt, **(params or {}))
    out = []
    for i in range(n_trials):
        trial = sc.draw(seed, i)
        out.append((sc, trial, simulate(sc, ctrl, trial=trial)))
    return out, ctrl


def _table(rows: list[dict]) -> str:
    head = ("| channel | unit | n | MS measured target | MS true residual | learnable % of true "
            "| of it plant alone % | waves % of true | sensor noise % of measured "
            "| oracle reduction, true % | oracle reduction, measured % | affine model per trial, true % |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            f"| {r['channel']} | {r['unit']} | {r['n']} | {r['ms_measured']:.3g} | {r['ms_true']:.3g} "
            f"| {100 * r['share_learnable']:.1f} | {100 * r['share_plant']:.1f} "
            f"| {100 * r['share_waves']:.1f} | {100 * r['share_sensor_of_measured']:.1f} "
            f"| {100 * r['oracle_reduction_true']:.1f} | {100 * r['oracle_reduction_measured']:.1f} "
            f"| {100 * r['affine_reduction_true']:.1f} |")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=3, help="TUNE_SEED trials 0..n-1 (default 3)")
    ap.add_argument("--duration", type=float, default=120.0, help="trial length [s] (default 120)")
    ap.add_argument("--skip", type=float, default=30.0,
                    help="evaluate samples after this time [s] (default 30)")
    ap.add_argument("--out", type=Path, default=Path("results/gpmpc"))
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.trials < 1 or not (args.duration > args.skip >= 0):
        print("gp_oracle: need --trials >= 1 and --duration > --skip >= 0", file=sys.stderr)
        return 2
    from usvopt.model import VesselModel

    info = collect(MODULE, argv)
    runs, ctrl = run_trials(args.trials, args.duration)
    model = VesselModel()
    parts = [decompose(sc, tr, res, model, n_sub=ctrl.params.n_sub) for sc, tr, res in runs]
    rows = oracle_rows(parts, skip=args.skip)
    args.out.mkdir(parents=True, exist_ok=True)
    text = f"""# GP-MPC residual: the oracle split (issue 19)

Produced by `python -m {MODULE} --trials {args.trials} --duration {args.duration:g} --skip {args.skip:g}`;
configuration in `config.json`. Trials 0..{args.trials - 1} of `{SCENARIO}` ({args.duration:g} s) on
TUNE_SEED = {TUNE_SEED}, driven by `nmpc`; samples after t = {args.skip:g} s, one per control period
h = {ctrl.period:g} s.

{_table(rows)}

Columns (mean squares, so a residual's mean counts as learnable): *MS true residual* of
r_true = (nu(t+h) - F_nom(x(t), tau)_nu) / h at the true state; *MS measured target* of the
target y the controller forms from two noisy measurements (`usvopt.gp_online.online_targets`).
*learnable*: 1 - MS(r_true - r_learn) / MS(r_true), r_learn the trial's true plant with its
current and Gauss-Markov bias but no waves (exact, from the trial's re-realised inputs);
*plant alone*: the same with r_plant (no disturbance at all); *waves*: MS(r_true - r_learn) /
MS(r_true), what no model of (nu, tau) and a slow bias can predict. *sensor noise*:
MS(y - r_true) / MS(y). *oracle reduction*: the one-step prediction error reduction a model
that knew r_learn exactly would achieve, against r_true and against the measured targets y
(the latter is bounded by the sensor noise share). *affine model per trial*: the same with
r_learn replaced by its least-squares fit on [1, nu, tau, cos psi, sin psi] over the trial (the online learner's
model class with the learnable part given exactly, no forgetting).
"""
    (args.out / "oracle.md").write_text(text, encoding="utf-8")
    write_json(args.out / "oracle.json", {"rows": rows})
    cfg = {"oracle": finish(info), "scenario": SCENARIO, "seed": TUNE_SEED,
           "trials": list(range(args.trials)), "duration": args.duration, "skip": args.skip,
           "controller": {"name": ctrl.name, "params": ctrl.get_params()},
           "fingerprint": runs[0][0].fingerprint()}
    cfg_path = args.out / "config.json"
    # results/gpmpc/config.json may already hold other studies' sections: keep them.
    import json
    old = json.loads(cfg_path.read_text()) if cfg_path.is_file() else {}
    old.update({"gp_oracle": cfg})
    write_json(cfg_path, old)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
