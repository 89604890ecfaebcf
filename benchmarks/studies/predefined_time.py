"""The predefined-time claim of APTSMC, measured: ``python -m benchmarks.studies.predefined_time``.

Theorem 1 of the article: without disturbance and saturation, from any initial condition, the
tracking error of APTSMC reaches the sigma-neighbourhood of the origin within T1 + 2 T2.

Settling time, as measured here: the first sample time t_k after which the error vector stays
in the sigma-neighbourhood, ``max(|e_x|, |e_y|, |e_psi|) <= sigma`` (infinity norm over the
three channels, [m, m, rad], the heading error wrapped; sigma the controller's switching
radius, per channel as in the theorem), for every later sample up to the horizon, and for at
least the last :data:`HOLD` second of it. NaN (not settled) otherwise. Samples are at the base period dt = 0.01 s, so a measured
time can exceed the continuous one by up to one period: tests compare with the bound + dt.

Studies (all with APTSMC's default options unless "bare"):

A. error dynamics, nominal - the theorem's own system x1_dot = x2, x2_dot = a (perfect model,
   d = 0), the control held over each 0.01 s period and the double integrator integrated
   exactly; a grid of (T1, T2); many random initial errors: positions up to ``--pos-max``
   metres per axis, heading errors up to pi, rates up to 1 m/s or rad/s; also an "extreme" set
   with errors log-uniform up to 1e3 m / rad/s. With the default options and the article's bare
   form. Also a sigma sweep at T1 = T2 = 1 (the sampling limit of sigma).
B. vessel, nominal - the same claim on the CyberShip II plant through ``usvopt.simulate``
   (``wave-v1`` with disturbance, noise, saturation, uncertainty and obstacles removed), RK4
   with ``--n-sub`` (50) sub-steps: the huge speeds the law commands make the plant stiff.
C. vessel, disturbed - as B with the disturbances of ``wave-v1`` (constant complex) and
   ``sports-boundary-v1`` (JONSWAP waves, bias, current); no bound is promised.
D. vessel, saturated - as B with the actuator limits |tau| <= (2, 1.5, 1.5); no bound is
   promised; with the default options (adaptation frozen while saturated) and the bare form.

Writes ``--out`` (default ``results/predefined_time/``): ``README.md`` (tables), ``summary.json``,
``predefined_time.png``, ``config.json`` (command, seed, grids, versions, git revision).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import seeds
from benchmarks.harness.provenance import collect, finish, write_json

__all__ = ["error_loop", "settling_times", "draw_initial", "vessel_settling", "main",
           "build_parser", "bound", "sharp_bound", "HOLD"]

#: The error must stay inside sigma for at least this long before the horizon ends [s]; every
#: horizon is at least the claimed bound + HOLD.
HOLD = 1.0


def bound(T1: float, T2: float) -> float:
    """The article's bound T1 + 2 T2 [s]."""
    return T1 + 2.0 * T2


def sharp_bound(T1: float, T2: float) -> float:
    """2 (T1 + T2) / pi [s]: the exact supremum for this zeta and xi in continuous time.

    With V = x^2 / 2, V_dot = -(pi / (k T sqrt(ab))) (a V^(1-k/2) + b V^(1+k/2) + 2 sqrt(ab) V)
    = -c V^(1-k/2) (sqrt(a) + sqrt(b) V^(k/2))^2, and the time from V0 to 0 is
    (2 T sqrt(ab) / pi) w0 / (sqrt(a) (sqrt(a) + sqrt(b) w0)), w0 = V0^(k/2), which tends to
    2 T / pi as V0 -> infinity; reaching (T2) and sliding (T1) add.
    """
    return 2.0 * (T1 + T2) / math.pi


def draw_initial(rng: np.random.Generator, n: int, *, pos_max: float = 5.0,
                 rate_max: float = 1.0, extreme: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Random initial errors (x1, x2), each (3, n).

    Normal set: e_x, e_y uniform in +-pos_max [m], e_psi uniform in (-pi, pi] [rad], rates
    uniform in +-rate_max. Extreme set: magnitudes log-uniform in [1e-2, 1e3] (positions and
    rates; heading still in (-pi, pi]), random signs.
    """
    if extreme:
        mag = 10.0 ** rng.uniform(-2, 3, size=(2, 3, n))
        x1, x2 = mag * rng.choice([-1.0, 1.0], size=(2, 3, n))
        x1[2] = rng.uniform(-np.pi, np.pi, n)
    else:
        x1 = np.vstack([rng.uniform(-pos_max, pos_max, (2, n)), rng.uniform(-np.pi, np.pi, (1, n))])
        x2 = rng.uniform(-rate_max, rate_max, (3, n))
    return x1, x2


def error_loop(ctrl, x1_0: np.ndarray, x2_0: np.ndarray, horizon: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop of ``ctrl.error_law`` on the nominal error dynamics, many initial errors at once.

    x1_dot = x2, x2_dot = a with a held over each control period h (zero-order hold) and the
    double integrator integrated exactly: x1 += h x2 + h^2 / 2 a, x2 += h a; the heading error
    is wrapped to (-pi, pi] as the controller sees it. K_hat starts at the controller's initial
    value and adapts as in the controller.

    Returns
    -------
    t : ndarray (n + 1,)
    X1 : ndarray (n + 1, 3, N)
    """
    from usvopt.angles import wrap
    from usvopt.fastcall import FastFunction

    N = x1_0.shape[1]
    f = FastFunction(ctrl.error_law.map(N))
    h = ctrl.period
    n = int(round(horizon / h))
    X1 = np.empty((n + 1, 3, N))
    x1 = np.array(x1_0, dtype=float)
    x1[2] = wrap(x1[2])
    x2 = np.array(x2_0, dtype=float)
    K = np.tile(np.asarray(ctrl.K_hat, dtype=float)[:, None], (1, N))
    frozen = np.zeros((1, N))
    X1[0] = x1
    for k in range(n):
        a, _, K_next = f(x1, x2, K, frozen)
        x1 = x1 + h * x2 + 0.5 * h * h * a
        x2 = x2 + h * a
        x1[2] = wrap(x1[2])
        K = K_next.copy()
        X1[k + 1] = x1
    return np.arange(n + 1) * h, X1


def settling_times(t: np.ndarray, X1: np.ndarray, radius: float, hold: float = 0.0) -> np.ndarray:
    """First time after which max_i |x1_i| <= radius up to the end, per trial (NaN if never).

    Parameters
    ----------
    t : ndarray (n + 1,)
    X1 : ndarray (n + 1, 3, N) or (n + 1, 3)
    radius : float
    hold : float
        Minimum time [s] the error must then stay inside before the end of the horizon; a
        later entry counts as not settled (NaN), so chattering in and out is never "settled".
    """
    X1 = X1 if X1.ndim == 3 else X1[..., None]
    out = np.max(np.abs(X1), axis=1) > radius           # (n + 1, N)
    ts = np.empty(out.shape[1])
    for j in range(out.shape[1]):
        idx = np.nonzero(out[:, j])[0]
        if len(idx) == 0:
            ts[j] = t[0]
        elif idx[-1] == len(t) - 1:
            ts[j] = np.nan
        else:
            ts[j] = t[idx[-1] + 1]
    ts[ts > t[-1] - hold + 1e-9] = np.nan
    return ts


def vessel_settling(params: dict, x1_0: np.ndarray, horizon: float, *, disturbance="none",
                    saturation: bool = False, n_sub: int = 10) -> dict:
    """Closed loop on the CyberShip II plant from each initial pose error; settling into sigma.

    The reference is ``wave-v1``'s path; the initial body velocity is the reference's, so the
    initial rate error comes from the heading error. ``disturbance``: "none", "wave-v1"
    (constant complex) or "sports" (``sports-boundary-v1``'s waves, bias and current, trial i of
    PREDEFINED_TIME_SEED).

    Returns
    -------
    dict with ts (N,), peak_tau [N] (N,), peak_speed [m/s] (N,), final_err (N,) (max over the
    last second of the infinity-norm error), status list.
    """
    import controllers
    from usvopt import scenarios
    from usvopt.angles import wrap
    from usvopt.model import VesselModel
    from usvopt.scenarios import InitialError
    from usvopt.simulate import simulate

    model = VesselModel()
    dist = {"none": None, "wave-v1": scenarios.make("wave-v1").disturbance,
            "sports": scenarios.make("sports-boundary-v1").disturbance}[disturbance]
    out = {"ts": [], "peak_tau": [], "peak_speed": [], "final_err": [], "status": []}
    sigma = controllers.make("aptsmc", model, 0.01, **params).params.sigma
    for j in range(x1_0.shape[1]):
        ie = InitialError(position=(float(x1_0[0, j]), float(x1_0[1, j])), heading=float(x1_0[2, j]))
        sc = scenarios.make("wave-v1", disturbance=dist, noise=None, saturation=saturation,
                            uncertainty=None, obstacles=None, initial_error=ie, duration=horizon,
                            n_sub=n_sub, divergence_limit=1e6)
        res = simulate(sc, controllers.make("aptsmc", model, sc.dt, **params),
                       seed=seeds.PREDEFINED_TIME_SEED, index=j)
        e = np.c_[res.x[:, :2] - res.eta_d[:, :2], wrap(res.x[:, 2] - res.eta_d[:, 2])]
        out["ts"].append(float(settling_times(res.t, e, sigma, HOLD)[0]) if res.ok else float("nan"))
        out["peak_tau"].append(float(np.max(np.abs(res.tau_cmd))) if len(res.tau_cmd) else float("nan"))
        out["peak_speed"].append(float(np.max(np.hypot(res.x[:, 3], res.x[:, 4]))))
        last = res.t >= res.t[-1] - 1.0
        out["final_err"].append(float(np.max(np.abs(e[last]))))
        out["status"].append(res.status)
    return {k: (np.asarray(v) if k != "status" else v) for k, v in out.items()}


def _worst(ts: np.ndarray) -> float:
    return float(np.nanmax(ts)) if np.any(np.isfinite(ts)) else float("nan")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.predefined_time",
                                description=__doc__.split("\n")[0])
    p.add_argument("--T", default="0.5,1,1.5,2", help="comma-separated values of T1 and of T2 (grid)")
    p.add_argument("--n", type=int, default=1000, help="random initial errors per grid point (study A)")
    p.add_argument("--n-vessel", type=int, default=20, help="initial errors per point (studies B-D)")
    p.add_argument("--pos-max", type=float, default=5.0, help="initial position error per axis [m]")
    p.add_argument("--sat-horizon", type=float, default=60.0, help="horizon of study D [s]")
    p.add_argument("--n-sub", type=int, default=50,
                   help="RK4 sub-steps of the plant per 0.01 s (studies B-D): the commanded speeds "
                        "reach ~100 m/s, where the cubic surge damping makes the plant stiff")
    p.add_argument("--out", default="results/predefined_time")
    p.add_argument("--quick", action="store_true", help="smoke run: small grid and samples")
    return p


def _fmt(v: float, nd: int = 2) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.{nd}f}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        Ts = [float(v) for v in args.T.split(",") if v.strip()]
    except ValueError:
        parser.exit(2, f"predefined_time: --T must be comma-separated numbers; got {args.T!r}\n")
    if not Ts or min(Ts) <= 0:
        parser.exit(2, "predefined_time: --T values must be positive\n")
    if args.n < 1 or args.n_vessel < 1 or args.pos_max <= 0 or args.sat_horizon <= 0 or args.n_sub < 1:
        parser.exit(2, "predefined_time: --n, --n-vessel, --pos-max, --sat-horizon and --n-sub must be positive\n")
    sigmas = (1e-1, 1e-2, 1e-3, 1e-4, 3e-5, 1e-5)
    disturbances = ("wave-v1", "sports")
    if args.quick:
        Ts = Ts[:2] if len(Ts) > 1 else Ts
        args.n, args.n_vessel, args.sat_horizon = min(args.n, 50), 1, min(args.sat_horizon, 5.0)
        args.n_sub = min(args.n_sub, 10)
        sigmas, disturbances = (1e-2, 1e-5), ("wave-v1",)

    import controllers
    from controllers.aptsmc import inner_slope
    from controllers.smc import BARE
    from usvopt.model import VesselModel

    t_start = time.perf_counter()
    model = VesselModel()
    default = controllers.make("aptsmc", model, 0.01)
    p0 = default.get_params()
    sigma = p0["sigma"]
    rng = np.random.default_rng(seeds.PREDEFINED_TIME_SEED)
    x1_n, x2_n = draw_initial(rng, args.n, pos_max=args.pos_max)
    x1_x, x2_x = draw_initial(rng, args.n, extreme=True)
    grid = [(T1, T2) for T1 in Ts for T2 in Ts]

    # ---------------------------------------------------------------- A: error dynamics
    rows_a = []
    keep = {}
    for T1, T2 in grid:
        row = {"T1": T1, "T2": T2, "bound": bound(T1, T2), "sharp": sharp_bound(T1, T2)}
        horizon = 2.0 * bound(T1, T2) + 1.0
        for label, opts in (("default", {}), ("bare", dict(BARE))):
            ctrl = controllers.make("aptsmc", model, 0.01, T1=T1, T2=T2, **opts)
            for set_name, (a1, a2) in (("normal", (x1_n, x2_n)), ("extreme", (x1_x, x2_x))):
                t, X1 = error_loop(ctrl, a1, a2, horizon)
                ts = settling_times(t, X1, ctrl.params.sigma, HOLD)
                row[f"{label}_{set_name}_worst"] = _worst(ts)
                row[f"{label}_{set_name}_median"] = float(np.nanmedian(ts)) if np.any(np.isfinite(ts)) else float("nan")
                row[f"{label}_{set_name}_settled"] = float(np.mean(np.isfinite(ts)))
                if (T1, T2) == (1.0, 1.0) and label == "default":
                    keep[set_name] = (t, X1, ts, a1)
        rows_a.append(row)

    sweep = []
    for sg in sigmas:
        for label, opts in (("default", {}), ("bare", dict(BARE))):
            ctrl = controllers.make("aptsmc", model, 0.01, sigma=sg, **opts)
            t, X1 = error_loop(ctrl, x1_n, x2_n, 2.0 * bound(1.0, 1.0) + 1.0)
            ts = settling_times(t, X1, sg, HOLD)
            tail = np.max(np.abs(X1[t >= t[-1] - 1.0]), axis=(0, 1))
            sweep.append({"sigma": sg, "options": label, "slope_dt": inner_slope(sigma=sg) * 0.01,
                          "worst": _worst(ts), "settled": float(np.mean(np.isfinite(ts))),
                          "tail_max": float(np.max(tail)), "tail_median": float(np.median(tail))})

    # ---------------------------------------------------------------- B-D: vessel
    sub = rng.choice(args.n, size=min(args.n_vessel, args.n), replace=False)
    x1_v = x1_n[:, sub]
    rows_b = []
    for T1, T2 in grid:
        r = vessel_settling({**p0, "T1": T1, "T2": T2}, x1_v, 2.0 * bound(T1, T2) + 1.0,
                             n_sub=args.n_sub)
        rows_b.append({"T1": T1, "T2": T2, "bound": bound(T1, T2), "worst": _worst(r["ts"]),
                       "settled": float(np.mean(np.isfinite(r["ts"]))),
                       "peak_tau": float(np.nanmax(r["peak_tau"])), "peak_speed": float(np.nanmax(r["peak_speed"])),
                       "failed": sum(s != "ok" for s in r["status"])})
        if (T1, T2) == (1.0, 1.0):
            keep["vessel_ts"] = r["ts"]
            keep["vessel_mag"] = np.max(np.abs(x1_v), axis=0)
    diag = [(T, T) for T in Ts]
    rows_c = []
    for dist in disturbances:
        for T1, T2 in diag:
            horizon = max(10.0, 2.0 * bound(T1, T2) + 1.0)
            r = vessel_settling({**p0, "T1": T1, "T2": T2}, x1_v, horizon, disturbance=dist,
                                n_sub=args.n_sub)
            rows_c.append({"disturbance": dist, "T1": T1, "T2": T2, "bound": bound(T1, T2),
                           "worst": _worst(r["ts"]), "settled": float(np.mean(np.isfinite(r["ts"]))),
                           "final_err_max": float(np.max(r["final_err"])),
                           "final_err_median": float(np.median(r["final_err"])),
                           "failed": sum(s != "ok" for s in r["status"])})
    rows_d = []
    for label, opts in (("default", {}), ("bare", dict(BARE))):
        for T1, T2 in diag:
            r = vessel_settling({**p0, **opts, "T1": T1, "T2": T2}, x1_v, args.sat_horizon,
                               saturation=True, n_sub=args.n_sub)
            rows_d.append({"options": label, "T1": T1, "T2": T2, "bound": bound(T1, T2),
                           "horizon": args.sat_horizon,
                           "worst": _worst(r["ts"]), "median": float(np.nanmedian(r["ts"])) if np.any(np.isfinite(r["ts"])) else float("nan"),
                           "settled": float(np.mean(np.isfinite(r["ts"]))),
                           "final_err_max": float(np.max(r["final_err"])),
                           "failed": sum(s != "ok" for s in r["status"])})
            if (T1, T2) == (1.0, 1.0):
                keep[f"sat_{label}"] = r["ts"]
    wall = time.perf_counter() - t_start

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {"A_error_dynamics": rows_a, "A_sigma_sweep": sweep, "B_vessel_nominal": rows_b,
               "C_vessel_disturbed": rows_c, "D_vessel_saturated": rows_d}
    write_json(out / "summary.json", summary)
    config = {
        **collect("benchmarks.studies.predefined_time", argv),
        "seed": {"PREDEFINED_TIME_SEED": seeds.PREDEFINED_TIME_SEED},
        "grid": {"T": Ts, "n_error_dynamics": args.n, "n_vessel": int(len(sub)),
                 "pos_max_m": args.pos_max, "rate_max": 1.0, "extreme": "log-uniform 1e-2..1e3",
                 "sat_horizon_s": args.sat_horizon, "dt": 0.01, "vessel_n_sub": args.n_sub},
        "aptsmc_default_params": p0, "bare_options": dict(BARE),
        "settling": ("first sample time after which max(|e_x|, |e_y|, |e_psi|) <= sigma until the "
                     f"horizon, and for at least the last {HOLD:g} s of it"),
        "wall_time_s": wall,
    }
    write_json(out / "config.json", finish(config))
    _plot(out / "predefined_time.png", rows_a, sweep, keep, sigma)
    _write_md(out / "README.md", config, summary, sigma)
    worst = max(r["default_normal_worst"] / r["bound"] for r in rows_a)
    print(f"A: worst settling / (T1 + 2 T2) = {worst:.3f} over the grid; wrote {out} in {wall:.0f} s")
    return 0


def _plot(path, rows_a, sweep, keep, sigma):
    from usvopt.plotting import new_figure

    fig = new_figure(figsize=(12, 8.5), layout="constrained")
    ax = fig.subplots(2, 2)
    b = np.array([r["bound"] for r in rows_a])
    for key, mk, lab in (("default_normal_worst", "o", "default options, |e| <= 5 m"),
                         ("default_extreme_worst", "s", "default options, |e| up to 1e3 m"),
                         ("bare_normal_worst", "^", "bare law, |e| <= 5 m")):
        ax[0, 0].plot(b, [r[key] for r in rows_a], mk, mfc="none", label=lab)
    lim = [0, b.max() * 1.05]
    ax[0, 0].plot(lim, lim, "k--", lw=1, label="T1 + 2 T2 (article)")
    sharp = np.array([r["sharp"] for r in rows_a])
    ax[0, 0].plot(b, sharp, "k.", ms=4, label="2 (T1 + T2) / pi (sharp)")
    ax[0, 0].set_xlabel("bound T1 + 2 T2 [s]")
    ax[0, 0].set_ylabel("worst measured settling time [s]")
    ax[0, 0].set_title("A: error dynamics, nominal, grid of (T1, T2)")
    ax[0, 0].legend(fontsize=7)
    ax[0, 0].grid(True, alpha=0.3)

    t, X1, ts, x1_0 = keep["normal"]
    mag = np.max(np.abs(x1_0), axis=0)
    t_x, _, ts_x, x1_x = keep["extreme"]
    ax[0, 1].semilogx(np.max(np.abs(x1_x), axis=0), ts_x, ".", ms=3, color="tab:orange",
                      label="error dynamics, extreme set")
    ax[0, 1].semilogx(mag, ts, ".", ms=3, color="tab:blue", label="error dynamics, |e| <= 5 m")
    if "vessel_ts" in keep:
        ax[0, 1].semilogx(keep["vessel_mag"], keep["vessel_ts"], "k^", ms=5, mfc="none",
                          label="CyberShip II plant (B)")
    ax[0, 1].axhline(3.0, color="k", ls="--", lw=1, label="T1 + 2 T2 = 3 s")
    ax[0, 1].axhline(sharp_bound(1, 1), color="k", ls=":", lw=1, label="2 (T1 + T2) / pi")
    ax[0, 1].set_xlabel("initial error max(|e_x|, |e_y|, |e_psi|) [m or rad]")
    ax[0, 1].set_ylabel("settling time into sigma [s]")
    ax[0, 1].set_title(f"T1 = T2 = 1, sigma = {sigma:g}")
    ax[0, 1].legend(fontsize=7)
    ax[0, 1].grid(True, alpha=0.3)

    for j in range(min(30, X1.shape[2])):
        ax[1, 0].semilogy(t, np.maximum(np.max(np.abs(X1[:, :, j]), axis=1), 1e-12), lw=0.6)
    ax[1, 0].axhline(sigma, color="k", ls="--", lw=1, label=f"sigma = {sigma:g}")
    ax[1, 0].axvline(3.0, color="r", ls="--", lw=1, label="T1 + 2 T2")
    ax[1, 0].set_ylim(1e-8, 20)
    ax[1, 0].set_xlim(0, 3.5)
    ax[1, 0].set_xlabel("t [s]")
    ax[1, 0].set_ylabel("max(|e_x|, |e_y|, |e_psi|) [m or rad]")
    ax[1, 0].set_title("A: 30 error trajectories, T1 = T2 = 1")
    ax[1, 0].legend(fontsize=7)
    ax[1, 0].grid(True, alpha=0.3)

    for label, mk in (("default", "o-"), ("bare", "^--")):
        rows = [r for r in sweep if r["options"] == label]
        ax[1, 1].loglog([r["sigma"] for r in rows], [max(r["tail_max"], 1e-12) for r in rows], mk,
                        label=f"max error in the last second ({label})")
    sg = np.array([r["sigma"] for r in sweep if r["options"] == "default"])
    ax[1, 1].loglog(sg, sg, "k--", lw=1, label="sigma")
    ax2 = ax[1, 1].twinx()
    ax2.semilogx(sg, [r["slope_dt"] for r in sweep if r["options"] == "default"], "r:", label="slope * dt")
    ax2.axhline(2.0, color="r", lw=0.8)
    ax2.set_ylabel("inner slope of zeta * dt [-]", color="r")
    ax[1, 1].set_xlabel("sigma [m or rad]")
    ax[1, 1].set_ylabel("residual error [m or rad]")
    ax[1, 1].set_title("sigma sweep (T1 = T2 = 1): the sampling limit")
    ax[1, 1].legend(fontsize=7, loc="upper left")
    ax[1, 1].grid(True, alpha=0.3)
    fig.savefig(path, dpi=120)


def _findings(s) -> list[str]:
    """The headline numbers, computed from the summary (so the text cannot drift from them)."""
    A = s["A_error_dynamics"]
    r = max(A, key=lambda r: r["default_normal_worst"] / r["bound"])
    rx = max(A, key=lambda r: (r["default_extreme_worst"] if np.isfinite(r["default_extreme_worst"]) else 0) / r["bound"])
    all_a = all(r["default_normal_settled"] == 1.0 and r["default_extreme_settled"] == 1.0 for r in A)
    bare_bad = [f"({q['T1']:g}, {q['T2']:g})" for q in A if q["bare_extreme_settled"] < 1.0]
    bare_normal_ok = all(q["bare_normal_settled"] == 1.0 for q in A)
    worst_both = [(max(q["default_normal_worst"], q["default_extreme_worst"]), q) for q in A]
    holds = all_a and all(w <= q["bound"] + 0.01 for w, q in worst_both)
    holds_sharp = all_a and all(w <= q["sharp"] + 0.01 for w, q in worst_both)
    B = s["B_vessel_nominal"]
    rb = max(B, key=lambda r: (r["worst"] if np.isfinite(r["worst"]) else np.inf) / r["bound"])
    C = s["C_vessel_disturbed"]
    D = s["D_vessel_saturated"]
    dd = [q for q in D if q["options"] == "default"]
    db = [q for q in D if q["options"] == "bare"]
    out = [
        f"- Nominal error dynamics: {'every' if all_a else 'not every'} trial of the grid settled with the "
        f"default options. Worst case relative to the bound: {_fmt(r['default_normal_worst'])} s against "
        f"T1 + 2 T2 = {r['bound']:g} s at (T1, T2) = ({r['T1']:g}, {r['T2']:g}) "
        f"({r['default_normal_worst'] / r['bound']:.0%} of it) for errors up to 5 m / pi rad; "
        f"{_fmt(rx['default_extreme_worst'])} s against {rx['bound']:g} s for errors up to 1e3 m. "
        f"T1 + 2 T2 {'holds' if holds else 'is violated'} on the whole grid (both sets, default options); "
        f"the sharper 2 (T1 + T2) / pi {'holds' if holds_sharp else 'is violated'} too.",
        "- The article's bare law (sgn, unbounded K_hat) settles from the normal set "
        + ("everywhere" if bare_normal_ok else "not everywhere") + "; "
        + (f"from the extreme set not always, at (T1, T2) = {', '.join(bare_bad)}: K_hat grows with the huge "
           "initial |s| and its sampled sgn then chatters beyond sigma." if bare_bad else "from the extreme set too."),
        f"- On the CyberShip II plant (unsaturated) the worst case is {_fmt(rb['worst'])} s against "
        f"{rb['bound']:g} s at ({rb['T1']:g}, {rb['T2']:g}), bought with commanded forces up to "
        f"{max(q['peak_tau'] for q in B):.2g} N and speeds up to {max(q['peak_speed'] for q in B):.3g} m/s "
        "(the actuators give 2 N; the model ship cruises at 0.3 m/s).",
        "- With disturbance (unsaturated): " + "; ".join(
            f"{d}: {min(q['settled'] for q in C if q['disturbance'] == d):.0%} to "
            f"{max(q['settled'] for q in C if q['disturbance'] == d):.0%} of the runs settled, worst "
            f"{_fmt(max((q['worst'] for q in C if q['disturbance'] == d and np.isfinite(q['worst'])), default=np.nan))} s, "
            f"final error up to {max(q['final_err_max'] for q in C if q['disturbance'] == d):.1e}"
            for d in dict.fromkeys(q["disturbance"] for q in C)) + " (no bound is promised).",
        "- With actuator saturation no bound holds: within "
        f"{s['D_vessel_saturated'][0].get('horizon', 60):g} s, " + ", ".join(
            f"{q['settled']:.0%} (T = {q['T1']:g})" for q in dd) + " of the runs settled with the default "
        "options (median " + ", ".join(_fmt(q["median"], 0) + " s" for q in dd) + "), "
        + ", ".join(f"{q['settled']:.0%}" for q in db) + " with the bare law (no freeze: K_hat integrates the large |s| of the saturated transient).",
        "- The sampling period limits sigma from below (sigma sweep) and T1, T2 from below "
        "(the inner slope scales with 1 / T1).",
    ]
    return out


def _write_md(path, cfg, s, sigma):
    g = cfg["grid"]
    L = [
        "# Predefined-time convergence of APTSMC, measured",
        "",
        f"Command: `{cfg['command']}` (git {cfg['git_revision']}, {cfg['wall_time_s']:.0f} s on a "
        "shared 2-core machine). Seed PREDEFINED_TIME_SEED = "
        f"{cfg['seed']['PREDEFINED_TIME_SEED']}. APTSMC defaults: sigma = {sigma:g}, "
        f"b = {cfg['aptsmc_default_params']['b']:g}, boundary = {cfg['aptsmc_default_params']['boundary']}, "
        f"phi = {cfg['aptsmc_default_params']['phi']:g}, K_max = {cfg['aptsmc_default_params']['K_max']}; "
        "k1 = k2 = 0.3, a1 = a2 = 2, b1 = b2 = 1 throughout.",
        "",
        "**Settling time**: the first sample time after which max(|e_x|, |e_y|, |e_psi|) <= sigma "
        "(infinity norm of the error vector, [m, m, rad], heading wrapped) for every later sample up "
        "to the horizon; samples every dt = 0.01 s, so it is resolved to one period. "
        "Bound: the article's T1 + 2 T2. Sharp: 2 (T1 + T2) / pi, the exact continuous-time "
        "supremum for these zeta and xi (see `sharp_bound`), reached only as the initial error "
        "goes to infinity.",
        "",
        "## Summary",
        "",
        *_findings(s),
        "",
        f"## A. Nominal error dynamics (the theorem's system), {g['n_error_dynamics']} initial errors per point",
        "",
        f"Initial errors: e_x, e_y uniform in +-{g['pos_max_m']:g} m, e_psi in (-pi, pi], rates in "
        "+-1 m/s (rad/s); extreme: magnitudes log-uniform in 1e-2..1e3. The control is held "
        "over each 0.01 s period. 'bare': boundary = none, no dead-zone/leakage/freeze, K_max = None.",
        "",
        "Worst and median over the trials that settled; 'settled' is the fraction that did "
        "(normal / extreme set).",
        "",
        "| T1 | T2 | T1 + 2 T2 [s] | sharp [s] | worst, default [s] | median, default [s] | worst, default extreme [s] | settled, default | worst, bare [s] | worst, bare extreme [s] | settled, bare |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in s["A_error_dynamics"]:
        L.append(f"| {r['T1']:g} | {r['T2']:g} | {r['bound']:.2f} | {r['sharp']:.2f} | "
                 f"{_fmt(r['default_normal_worst'])} | {_fmt(r['default_normal_median'])} | "
                 f"{_fmt(r['default_extreme_worst'])} | "
                 f"{r['default_normal_settled']:.0%} / {r['default_extreme_settled']:.0%} | "
                 f"{_fmt(r['bare_normal_worst'])} | {_fmt(r['bare_extreme_worst'])} | "
                 f"{r['bare_normal_settled']:.0%} / {r['bare_extreme_settled']:.0%} |")
    L += ["", "### sigma sweep (T1 = T2 = 1, normal initial errors)", "",
          "| sigma | options | inner slope * dt | worst settling [s] | settled | max error, last second | median error, last second |",
          "|---|---|---|---|---|---|---|"]
    for r in s["A_sigma_sweep"]:
        L.append(f"| {r['sigma']:g} | {r['options']} | {r['slope_dt']:.2f} | {_fmt(r['worst'])} | "
                 f"{r['settled']:.0%} | {r['tail_max']:.2e} | {r['tail_median']:.2e} |")
    L += ["", f"## B. CyberShip II plant, nominal ({g['n_vessel']} initial errors per point, RK4 with "
          f"{g['vessel_n_sub']} sub-steps, unsaturated)", "",
          "| T1 | T2 | T1 + 2 T2 [s] | worst [s] | settled | peak commanded |tau| [N] | peak speed [m/s] | failed runs |",
          "|---|---|---|---|---|---|---|---|"]
    for r in s["B_vessel_nominal"]:
        L.append(f"| {r['T1']:g} | {r['T2']:g} | {r['bound']:.2f} | {_fmt(r['worst'])} | {r['settled']:.0%} | "
                 f"{r['peak_tau']:.3g} | {r['peak_speed']:.3g} | {r['failed']} |")
    L += ["", "## C. With disturbance (unsaturated; no bound promised)", "",
          "| disturbance | T1 = T2 | T1 + 2 T2 [s] | worst [s] | settled into sigma | final max error [m/rad] | final median error | failed |",
          "|---|---|---|---|---|---|---|---|"]
    for r in s["C_vessel_disturbed"]:
        L.append(f"| {r['disturbance']} | {r['T1']:g} | {r['bound']:.2f} | {_fmt(r['worst'])} | {r['settled']:.0%} | "
                 f"{r['final_err_max']:.2e} | {r['final_err_median']:.2e} | {r['failed']} |")
    L += ["", f"## D. With actuator saturation |tau| <= (2 N, 1.5 N, 1.5 N m) (no disturbance; horizon "
          f"{g['sat_horizon_s']:g} s; no bound promised)", "",
          "| options | T1 = T2 | T1 + 2 T2 [s] | worst [s] | median [s] | settled within horizon | final max error | failed |",
          "|---|---|---|---|---|---|---|---|"]
    for r in s["D_vessel_saturated"]:
        L.append(f"| {r['options']} | {r['T1']:g} | {r['bound']:.2f} | {_fmt(r['worst'])} | {_fmt(r['median'])} | "
                 f"{r['settled']:.0%} | {r['final_err_max']:.2e} | {r['failed']} |")
    L += ["", "![predefined-time study](predefined_time.png)", ""]
    Path(path).write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    sys.exit(main())
