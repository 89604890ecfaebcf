"""Figures of the avoidance layer, drawn from saved runs: ``python -m benchmarks.figures.apf``.

* ``sports_layout``: the sports-boundary scene (course, lanes, obstacles, sampler ranges);
* ``fig10``: two USVs on ``sports-boundary-2usv-v1``, snapshots at t = 40, 60, 90, 120 s
  (article Fig. 10);
* ``fig11``: time-labelled trajectories with the obstacles, the minimum-distance curve against
  d_safe and the tracking-error inset (article Fig. 11);
* ``apf_gamma``: the velocity-modulated APF against the classical one (gamma = 0) on the same
  encounters, with the measured d_min, deviation, onset and peak correction acceleration of
  each, plus the same comparison over trials of ``sports-boundary-v1``.

Runs are simulated once into ``<runs>/<name>.npz`` (``SimResult.save``) with a ``<name>.json``
sidecar (the run's key: scenario id and fingerprint, controller and its full parameters, seed,
index; and its provenance); a figure function only loads them (``SimResult.load``). A run is
re-simulated when missing, when its key changed, or with ``--rerun``. ``--tracker`` chooses the
tracker behind the layer (``ctpd`` now; ``aptsmc`` for the article's APTSMC-APF)::

    python -m benchmarks.figures.apf                       # everything, ctpd-apf
    python -m benchmarks.figures.apf --tracker aptsmc      # the article's controller
    python -m benchmarks.figures.apf --only fig10,fig11 --rerun
    python -m benchmarks.figures.apf --cost                # the layer's per-step cost

Writes ``<out>/<id>.png``, ``<out>/README_apf.md`` (captions with the measured numbers),
``<out>/apf_numbers.json`` and ``<out>/config_apf.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numpy as np

from benchmarks.harness import seeds
from benchmarks.harness.provenance import collect, finish, write_json

__all__ = [
    "FIGURES", "Made", "layout", "fig10", "fig11", "apf_gamma", "ensure_runs", "gamma_encounters",
    "layer_cost", "main", "build_parser",
]

SNAPSHOTS = (40.0, 60.0, 90.0, 120.0)


class Made(NamedTuple):
    """What a figure function returns: the PNG it wrote, its caption, its numbers, the Figure."""

    path: Path
    caption: str
    numbers: dict
    figure: Any
GAMMA_TRIALS = 8


# ---------------------------------------------------------------------- provenance, runs
def _digest(key: dict) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=repr).encode()).hexdigest()[:16]


def gamma_encounters():
    """The two deterministic encounters of the gamma comparison (straight patrol at 0.3 m/s,
    no disturbance, no noise): a boat crossing from starboard on a collision course, and a
    support vessel head-on on a track 1.2 m to port."""
    from usvopt.obstacles import MovingObstacle
    from usvopt.reference import WavePath
    from usvopt.scenarios import D_SAFE, USV_RADIUS, ObstacleLayout, Scenario

    ref = WavePath(speed=0.3, amplitude=0.0)
    cross = MovingObstacle(waypoints=((9.0, -5.0), (9.0, 5.0)), speed=0.2, radius=0.5,
                           kind="instructor-boat")   # at the path when the USV is: t = 25-30 s
    head = MovingObstacle(waypoints=((16.0, 1.2), (-4.0, 1.2)), speed=0.15, radius=0.7,
                          kind="support-vessel")
    out = {}
    for name, ob in (("crossing", cross), ("head-on", head)):
        out[name] = Scenario(id=f"apf-encounter-{name}", version=1, duration=50.0, reference=ref,
                             obstacles=ObstacleLayout(moving=(ob,)), d_safe=D_SAFE,
                             usv_radius=USV_RADIUS, description=f"APF gamma comparison: {name}")
    return out


def _run_specs(tracker: str, seed: int, index: int) -> dict[str, dict]:
    """name -> what to run (kind fleet / single / trials)."""
    from usvopt.apf import APFParams

    g0 = APFParams().gamma
    ctrl = f"{tracker}-apf"
    specs = {f"apf_fleet_{tracker}": dict(kind="fleet", scenario="sports-boundary-2usv-v1",
                                          controller=ctrl, apf={}, seed=seed, index=index)}
    for case in gamma_encounters():
        for label, g in (("modulated", g0), ("classical", 0.0)):
            specs[f"apf_gamma_{case}_{label}_{tracker}"] = dict(
                kind="encounter", scenario=case, controller=ctrl, apf={"gamma": g}, seed=0, index=0)
    for label, g in (("modulated", g0), ("classical", 0.0)):
        specs[f"apf_gamma_trials_{label}_{tracker}"] = dict(
            kind="trials", scenario="sports-boundary-v1", controller=ctrl, apf={"gamma": g},
            seed=seeds.TUNE_SEED, index=GAMMA_TRIALS)
    return specs


def _key(spec: dict) -> dict:
    import controllers
    from usvopt import scenarios
    from usvopt.model import VesselModel

    sc = (gamma_encounters()[spec["scenario"]] if spec["kind"] == "encounter"
          else scenarios.make(spec["scenario"]))
    ctrl = controllers.make(spec["controller"], VesselModel(), sc.dt, apf=spec["apf"])
    return {**spec, "fingerprint": sc.fingerprint(), "params": ctrl.get_params()}


def ensure_runs(runs_dir: Path, tracker: str = "ctpd", *, seed: int = seeds.EVAL_SEED,
                index: int = 0, rerun: bool = False, only=None, log=print, argv=None) -> dict:
    """Simulate (when missing or stale) and load the runs; name -> SimResult or list."""
    import controllers
    from usvopt import metrics, scenarios
    from usvopt.fleet import simulate_fleet
    from usvopt.model import VesselModel
    from usvopt.simulate import SimResult, simulate

    runs_dir = Path(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    out = {}
    m = VesselModel()
    for name, spec in _run_specs(tracker, seed, index).items():
        if only is not None and not any(name.startswith(p) for p in only):
            continue
        key = _key(spec)
        digest = _digest(key)
        side = runs_dir / f"{name}.json"
        n_files = {"fleet": 2, "encounter": 1, "trials": 0}[spec["kind"]]
        files = ([runs_dir / f"{name}_usv{j + 1}.npz" for j in range(n_files)]
                 if spec["kind"] == "fleet" else [runs_dir / f"{name}.npz"][:n_files])
        fresh = (not rerun and side.exists() and all(f.exists() for f in files)
                 and json.loads(side.read_text()).get("digest") == digest)
        if not fresh:
            t0 = time.perf_counter()
            extra = {}
            if spec["kind"] == "fleet":
                sc = scenarios.make(spec["scenario"])
                ctrls = [controllers.make(spec["controller"], m, sc.dt, apf=spec["apf"])
                         for _ in range(sc.n_vessels)]
                for f, r in zip(files, simulate_fleet(sc, ctrls, spec["seed"], index=spec["index"])):
                    r.save(f)
            elif spec["kind"] == "encounter":
                sc = gamma_encounters()[spec["scenario"]]
                simulate(sc, controllers.make(spec["controller"], m, sc.dt, apf=spec["apf"])).save(files[0])
            else:
                sc = scenarios.make(spec["scenario"])
                rows = []
                for i in range(spec["index"]):
                    r = simulate(sc, controllers.make(spec["controller"], m, sc.dt, apf=spec["apf"]),
                                 seed=spec["seed"], index=i)
                    rows.append({"index": i, "status": r.status, **metrics.evaluate(r, sc)})
                extra = {"trials": rows}
            log(f"  simulated {name} ({time.perf_counter() - t0:.0f} s)")
            write_json(side, {"digest": digest, "key": key, **extra,
                               "provenance": collect("benchmarks.figures.apf", argv)})
        if spec["kind"] == "fleet":
            out[name] = [SimResult.load(f) for f in files]
        elif spec["kind"] == "encounter":
            out[name] = SimResult.load(files[0])
        else:
            out[name] = json.loads(side.read_text())["trials"]
    return out


# ---------------------------------------------------------------------- drawing helpers
def _obstacle_style(kind: str) -> dict:
    return {"buoy": dict(fc="tab:orange", ec="k"), "barrier": dict(fc="gold", ec="k"),
            "marker": dict(fc="tab:red", ec="k"), "instructor-boat": dict(fc="none", ec="tab:red"),
            "support-vessel": dict(fc="none", ec="tab:purple")}.get(kind, dict(fc="none", ec="tab:green"))


def _draw_obstacles(ax, ob, k: int, *, tracks: bool = True, skip_kinds=()):
    from matplotlib.patches import Circle

    for i in range(len(ob)):
        if ob.kind[i] in skip_kinds:
            continue
        st = _obstacle_style(ob.kind[i])
        if ob.moving[i]:
            if tracks:
                ax.plot(ob.p[i, :k + 1, 0], ob.p[i, :k + 1, 1], ":", color=st["ec"], lw=0.8)
            ax.add_patch(Circle(ob.p[i, k], ob.radius[i], lw=1.2, **st))
        else:
            ax.add_patch(Circle(ob.p[i, 0], ob.radius[i], alpha=0.85, lw=0.6, **st))


def _usv_marker(ax, x, radius, color):
    from matplotlib.patches import Circle

    ax.add_patch(Circle(x[:2], radius, fc="none", ec=color, lw=0.8, ls="--"))
    ax.arrow(x[0], x[1], 0.5 * np.cos(x[2]), 0.5 * np.sin(x[2]), color=color, width=0.04,
             length_includes_head=True)


def _spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous intervals of t where mask holds."""
    out, start = [], None
    for tk, m in zip(t, mask):
        if m and start is None:
            start = tk
        elif not m and start is not None:
            out.append((start, tk))
            start = None
    if start is not None:
        out.append((start, t[-1]))
    return out


def _clearance(result, usv_radius: float) -> np.ndarray:
    """Minimum clearance over the obstacles at every time (n + 1,) [m]."""
    ob = result.obstacles
    d = np.hypot(ob.p[..., 0] - result.x[None, :, 0], ob.p[..., 1] - result.x[None, :, 1])
    return (d - ob.radius[:, None]).min(axis=0) - usv_radius


# ---------------------------------------------------------------------- the figures
def layout(out_dir: Path) -> Made:
    """The sports-boundary scene: course, USV2's lane, obstacles with the sampler's ranges."""
    from matplotlib.patches import Circle

    from usvopt import scenarios
    from usvopt.plotting import new_figure

    sc = scenarios.make("sports-boundary-v1")
    sc2 = scenarios.make("sports-boundary-2usv-v1")
    lay = sc.obstacles
    fig = new_figure(figsize=(11, 8), layout="constrained")
    ax = fig.add_subplot()
    course = sc.reference.boundary_points()
    ax.plot(course[:, 0], course[:, 1], "k-", lw=1.2, label="course (USV1, counter-clockwise)")
    lane = sc2.escorts[0].reference.boundary_points()
    ax.plot(lane[:, 0], lane[:, 1], color="0.55", ls="--", lw=1.0,
            label="USV2 lane, 1.5 m inside, clockwise (2usv)")
    ref = sc.ref
    for tk in range(0, 121, 10):
        k = int(round(tk / sc.dt))
        ax.plot(*ref.eta[k, :2], "k.", ms=4)
        ax.annotate(f"{tk}", ref.eta[k, :2], xytext=(3, 3), textcoords="offset points", fontsize=7)
    x0 = ref.eta[0]
    _usv_marker(ax, x0, sc.usv_radius, "tab:blue")
    ax.annotate("USV1 start (t = 0)", x0[:2], xytext=(10, -14), textcoords="offset points",
                fontsize=8, color="tab:blue")
    for ob in lay.static:
        st = _obstacle_style(ob.kind)
        ax.add_patch(Circle(ob.position, ob.radius, alpha=0.9, lw=0.6, **st))
        ax.add_patch(Circle(ob.position, ob.radius + lay.position_jitter, fc="none", ec="0.5",
                            ls=":", lw=0.7))
    for ob in lay.moving:
        st = _obstacle_style(ob.kind)
        wp = np.asarray(ob.waypoints)
        ax.plot(wp[:, 0], wp[:, 1], "-", color=st["ec"], lw=0.8, alpha=0.7)
        ax.annotate("", wp[-1], wp[-2], arrowprops=dict(arrowstyle="->", color=st["ec"]))
        p, _ = ob.path(sc.t)
        d = np.hypot(*(p - ref.eta[:, :2]).T)
        k = int(np.argmin(d))
        ax.add_patch(Circle(p[k], ob.radius, lw=1.2, **st))
        ax.annotate(f"{ob.kind}, {ob.speed:.2f} m/s\nclosest to the reference\nat t = {sc.t[k]:.0f} s",
                    p[k], xytext=(8, 8), textcoords="offset points", fontsize=7, color=st["ec"])
    labels = {"buoy": "course buoy", "barrier": "floating barrier", "marker": "temporary marker"}
    for ob in lay.static:
        if ob.kind in labels:
            ax.annotate(labels.pop(ob.kind), ob.position, xytext=(8, -12),
                        textcoords="offset points", fontsize=7)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"sports-boundary-v1 ({sc.fingerprint()}): reference time marks every 10 s; "
                 f"dotted rings: +-{lay.position_jitter:g} m position jitter; dashed ring: USV "
                 f"bounding disc r = {sc.usv_radius:g} m", fontsize=9)
    path = Path(out_dir) / "sports_layout.png"
    fig.savefig(path, dpi=120)
    caption = (f"The sports-boundary scene. Course {2 * sc.reference.a:g} x {2 * sc.reference.b:g} m "
               f"at {sc.reference.speed:g} m/s; USV bounding disc r = {sc.usv_radius:g} m; "
               f"d_safe = {sc.d_safe:g} m on the clearance. Moving obstacles drawn where they "
               f"are closest to the nominal reference; the sampler shifts every obstacle by up "
               f"to {lay.position_jitter:g} m, scales speeds by +-{100 * lay.speed_jitter:g} % "
               f"and shifts start times by +-{lay.time_jitter:g} s.")
    return Made(path, caption, {"fingerprint": sc.fingerprint()}, fig)


def fig10(out_dir: Path, runs: dict, tracker: str) -> Made:
    """Two USVs, snapshots at t = 40, 60, 90, 120 s (article Fig. 10)."""
    from usvopt import metrics, scenarios
    from usvopt.plotting import new_figure

    res = runs[f"apf_fleet_{tracker}"]
    sc = scenarios.make("sports-boundary-2usv-v1")
    fig = new_figure(figsize=(13, 9.5), layout="constrained")
    axs = fig.subplots(2, 2).ravel()
    colors = ("tab:blue", "tab:green")
    for ax, ts in zip(axs, SNAPSHOTS):
        k = min(int(round(ts / sc.dt)), len(res[0].t) - 1)
        for j, r in enumerate(res):
            ax.plot(r.eta_d[:, 0], r.eta_d[:, 1], "--", color="0.6", lw=0.8)
            ax.plot(r.x[:k + 1, 0], r.x[:k + 1, 1], color=colors[j], lw=1.4, label=f"USV{j + 1}")
            _usv_marker(ax, r.x[k], sc.vessel(j).usv_radius, colors[j])
        _draw_obstacles(ax, res[0].obstacles, k, skip_kinds=("usv2",))
        ax.set_title(f"t = {res[0].t[k]:.0f} s", fontsize=10)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_xlim(-10, 10)
        ax.set_ylim(-7.5, 7.5)
    axs[0].legend(loc="upper right", fontsize=8)
    ev = [metrics.evaluate(r, sc.vessel(j)) for j, r in enumerate(res)]
    mutual = float(np.hypot(*(res[0].obstacles.p[-1] - res[0].x[:, :2]).T).min()
                   - 2 * sc.usv_radius)
    fig.suptitle(f"{tracker}-apf on sports-boundary-2usv-v1 (seed {res[0].seed}, trial "
                 f"{res[0].index}): d_min USV1 {ev[0]['dmin']:.2f} m, USV2 {ev[1]['dmin']:.2f} m, "
                 f"between them {mutual:.2f} m (d_safe {sc.d_safe:g} m)")
    path = Path(out_dir) / "fig10.png"
    fig.savefig(path, dpi=110)
    nums = {"usv1": {k: ev[0][k] for k in ("dmin", "e_rms", "e_max", "violation", "collision")},
            "usv2": {k: ev[1][k] for k in ("dmin", "e_rms", "e_max", "violation", "collision")},
            "mutual_clearance_min": mutual, "status": [r.status for r in res]}
    worst = []
    for j, r in enumerate(res):
        ob = r.obstacles
        d = (np.hypot(ob.p[..., 0] - r.x[None, :, 0], ob.p[..., 1] - r.x[None, :, 1])
             - ob.radius[:, None] - sc.vessel(j).usv_radius)
        i, k = np.unravel_index(int(np.argmin(d)), d.shape)
        worst.append(f"USV{j + 1}: {d[i, k]:.2f} m to the {ob.kind[i]} at t = {r.t[k]:.1f} s"
                     + (" (a collision)" if d[i, k] < 0 else
                        " (below d_safe)" if d[i, k] < sc.d_safe else ""))
    nums["closest"] = worst
    caption = (f"Two USVs with {tracker}-apf, snapshots at t = 40, 60, 90, 120 s (solid: path so "
               f"far; dashed: nominal references; dashed rings: bounding discs). Measured: closest "
               f"approach {'; '.join(worst)}; between the USVs {mutual:.2f} m; e_max "
               f"{ev[0]['e_max']:.2f} / {ev[1]['e_max']:.2f} m.")
    return Made(path, caption, nums, fig)


def fig11(out_dir: Path, runs: dict, tracker: str) -> Made:
    """Time-labelled trajectories, minimum-distance curve against d_safe, error inset."""
    from usvopt import scenarios
    from usvopt.plotting import new_figure

    res = runs[f"apf_fleet_{tracker}"]
    sc = scenarios.make("sports-boundary-2usv-v1")
    fig = new_figure(figsize=(15, 7.5), layout="constrained")
    ax, ax2 = fig.subplots(1, 2, width_ratios=(1.25, 1))
    colors = ("tab:blue", "tab:green")
    ob = res[0].obstacles
    marks = np.arange(0, res[0].t[-1] + 1e-9, 10.0)
    for j, r in enumerate(res):
        ax.plot(r.eta_d[:, 0], r.eta_d[:, 1], "--", color="0.6", lw=0.8)
        ax.plot(r.x[:, 0], r.x[:, 1], color=colors[j], lw=1.3, label=f"USV{j + 1}")
        for tm in marks:
            k = int(round(tm / sc.dt))
            ax.plot(*r.x[k, :2], "o", color=colors[j], ms=3)
            ax.annotate(f"{tm:.0f}", r.x[k, :2], xytext=(2, 2), textcoords="offset points",
                        fontsize=6, color=colors[j])
    _draw_obstacles(ax, ob, 0, tracks=False, skip_kinds=("usv2",))
    for i in range(len(ob)):
        if not ob.moving[i] or ob.kind[i] == "usv2":
            continue
        st = _obstacle_style(ob.kind[i])
        ax.plot(ob.p[i, :, 0], ob.p[i, :, 1], ":", color=st["ec"], lw=0.9)
        prev = None
        for tm in marks:
            k = int(round(tm / sc.dt))
            if prev is not None and np.allclose(ob.p[i, k], prev):
                continue  # waiting or stopped: one label is enough
            prev = ob.p[i, k]
            ax.plot(*ob.p[i, k], "s", color=st["ec"], ms=3)
            ax.annotate(f"{tm:.0f}", ob.p[i, k], xytext=(2, -8), textcoords="offset points",
                        fontsize=6, color=st["ec"])
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("time-labelled trajectories (labels: t [s]; squares: moving obstacles)", fontsize=10)
    for j, r in enumerate(res):
        ax2.plot(r.t, _clearance(r, sc.vessel(j).usv_radius), color=colors[j],
                 label=f"USV{j + 1}: d(t)")
    ax2.axhline(sc.d_safe, color="k", ls="--", label=f"d_safe = {sc.d_safe:g} m")
    ax2.axhline(0.0, color="tab:red", lw=0.8, label="contact")
    ax2.set_ylim(-0.6, 6.0)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("d(t): minimum clearance to any obstacle, the other USV included [m]")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="upper left", fontsize=8)
    ins = ax2.inset_axes([0.45, 0.66, 0.53, 0.3])
    for j, r in enumerate(res):
        ins.plot(r.t, r.position_error, color=colors[j], lw=0.9)
    ins.set_ylim(0, max(r.position_error.max() for r in res) * 1.1)
    act = np.nan_to_num(res[0].telemetry.get("apf_active", np.zeros(len(res[0].t_ctrl)))) > 0
    for a, b in _spans(res[0].t_ctrl, act):
        ins.axvspan(a, b, color="0.88", lw=0)
    ins.set_title("tracking error e(t) to the nominal path [m] (grey: USV1 APF active)", fontsize=7)
    ins.tick_params(labelsize=6)
    path = Path(out_dir) / "fig11.png"
    fig.savefig(path, dpi=110)
    dmin = [float(_clearance(r, sc.vessel(j).usv_radius).min()) for j, r in enumerate(res)]
    below = [float(np.mean(_clearance(r, sc.vessel(j).usv_radius) < sc.d_safe)) for j, r in enumerate(res)]
    caption = (f"{tracker}-apf, both USVs. Minimum distance d(t) stays above d_safe = {sc.d_safe:g} m "
               f"except for a fraction {below[0]:.3f} (USV1) / {below[1]:.3f} (USV2) of the time; "
               f"min {dmin[0]:.2f} / {dmin[1]:.2f} m. The inset shows the error to the nominal "
               f"path: it grows while the layer is active and returns once the threat is gone.")
    return Made(path, caption, {"dmin": dmin, "time_below_dsafe": below}, fig)


def _encounter_numbers(r, sc) -> dict:
    from usvopt import metrics

    ev = metrics.evaluate(r, sc)
    T = r.telemetry
    delta = np.c_[T["apf_delta_x"], T["apf_delta_y"]]
    size = np.hypot(*delta.T)
    on = np.nonzero(size > 0.05)[0]
    dt = r.t_ctrl[1] - r.t_ctrl[0]
    acc = np.gradient(np.gradient(delta, dt, axis=0), dt, axis=0)
    return {"dmin": ev["dmin"], "deviation_max": ev["e_max"], "e_rms": ev["e_rms"],
            "onset_s": float(r.t_ctrl[on[0]]) if len(on) else float("nan"),
            "corr_accel_max": float(np.hypot(*acc.T).max()), "j_ch": ev["j_ch"]}


def apf_gamma(out_dir: Path, runs: dict, tracker: str) -> Made:
    """Velocity-modulated against classical (gamma = 0) APF on the same encounters."""
    from usvopt.apf import APFParams
    from usvopt.plotting import new_figure

    g0 = APFParams().gamma
    encs = gamma_encounters()
    fig = new_figure(figsize=(14, 8.5), layout="constrained")
    axs = fig.subplots(2, len(encs))
    nums = {}
    styles = {"modulated": ("tab:blue", f"gamma = {g0:g} (velocity-modulated)"),
              "classical": ("tab:orange", "gamma = 0 (classical APF)")}
    for c, (case, sc) in enumerate(encs.items()):
        ax, ax2 = axs[0, c], axs[1, c]
        ax.axhline(0.0, color="k", ls="--", lw=0.8)
        nums[case] = {}
        for label, (col, lab) in styles.items():
            r = runs[f"apf_gamma_{case}_{label}_{tracker}"]
            n = _encounter_numbers(r, sc)
            nums[case][label] = n
            ax.plot(r.x[:, 0], r.x[:, 1], color=col,
                    label=f"{lab}: d_min {n['dmin']:.2f} m, deviation {n['deviation_max']:.2f} m")
            ax2.plot(r.t, _clearance(r, sc.usv_radius), color=col, label=f"clearance, {lab}")
            ax2.plot(r.t_ctrl, np.hypot(r.telemetry["apf_delta_x"], r.telemetry["apf_delta_y"]),
                     color=col, ls=":", label=f"|correction|, {lab}")
            for tm in np.arange(0, sc.duration + 1e-9, 5.0):
                k = int(round(tm / sc.dt))
                ax.plot(*r.x[k, :2], ".", color=col, ms=4)
        ob = runs[f"apf_gamma_{case}_modulated_{tracker}"].obstacles
        for tm in np.arange(0, sc.duration + 1e-9, 5.0):
            k = int(round(tm / sc.dt))
            from matplotlib.patches import Circle

            ax.add_patch(Circle(ob.p[0, k], ob.radius[0], fc="none", ec="tab:red", alpha=0.35))
            ax.annotate(f"{tm:.0f}", ob.p[0, k], fontsize=6, color="tab:red")
        ax.set_aspect("equal")
        ax.set_xlim(-0.5, 16)
        ax.set_ylim(-4, 4)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
        ax.set_title(f"{case}: {ob.kind[0]} (r {ob.radius[0]:g} m); dots every 5 s", fontsize=9)
        ax2.axhline(sc.d_safe, color="k", ls="--", lw=0.8)
        ax2.set_ylim(-0.1, 4)
        ax2.set_xlabel("t [s]")
        ax2.set_ylabel("[m]")
        ax2.grid(True, alpha=0.3)
        ax2.legend(fontsize=7)
    trials = {label: runs[f"apf_gamma_trials_{label}_{tracker}"] for label in styles}
    summ = {}
    for label, rows in trials.items():
        arr = {k: np.array([row[k] if row[k] is not None else np.nan for row in rows], dtype=float)
               for k in ("dmin", "e_max", "e_rms", "violation", "collision")}
        summ[label] = {"n": len(rows), "dmin_mean": float(np.nanmean(arr["dmin"])),
                       "dmin_min": float(np.nanmin(arr["dmin"])),
                       "e_max_mean": float(np.nanmean(arr["e_max"])),
                       "e_rms_mean": float(np.nanmean(arr["e_rms"])),
                       "violations": int(np.nansum(arr["violation"])),
                       "collisions": int(np.nansum(arr["collision"]))}
    nums["sports_boundary_trials"] = {"seed": seeds.TUNE_SEED, **summ}
    fig.suptitle(f"{tracker}-apf: velocity-modulated vs classical APF. Over {GAMMA_TRIALS} trials "
                 f"of sports-boundary-v1 (TUNE_SEED): d_min mean {summ['modulated']['dmin_mean']:.2f} "
                 f"vs {summ['classical']['dmin_mean']:.2f} m, e_max mean "
                 f"{summ['modulated']['e_max_mean']:.2f} vs {summ['classical']['e_max_mean']:.2f} m",
                 fontsize=10)
    path = Path(out_dir) / "apf_gamma.png"
    fig.savefig(path, dpi=110)
    lines = []
    for case in encs:
        a, b = nums[case]["modulated"], nums[case]["classical"]
        lines.append(f"{case}: d_min {a['dmin']:.2f} vs {b['dmin']:.2f} m, deviation "
                     f"{a['deviation_max']:.2f} vs {b['deviation_max']:.2f} m, onset "
                     f"{a['onset_s']:.1f} vs {b['onset_s']:.1f} s, peak correction acceleration "
                     f"{a['corr_accel_max']:.3f} vs {b['corr_accel_max']:.3f} m/s^2")
    a, b = summ["modulated"], summ["classical"]
    lines.append(f"over {a['n']} trials of sports-boundary-v1 (TUNE_SEED): d_min mean "
                 f"{a['dmin_mean']:.2f} vs {b['dmin_mean']:.2f} m (min {a['dmin_min']:.2f} vs "
                 f"{b['dmin_min']:.2f}), e_max mean {a['e_max_mean']:.2f} vs {b['e_max_mean']:.2f} m, "
                 f"e_rms {a['e_rms_mean']:.2f} vs {b['e_rms_mean']:.2f} m, violations "
                 f"{a['violations']} vs {b['violations']}, collisions {a['collisions']} vs "
                 f"{b['collisions']}")
    caption = ("Velocity-modulated (first number) against classical APF (second), same layer "
               "otherwise (onset: first time the correction exceeds 5 cm; deviation: e_max to "
               "the nominal path). " + "; ".join(lines) + ".")
    return Made(path, caption, nums, fig)


FIGURE_FUNCS: dict[str, Callable] = {"fig10": fig10, "fig11": fig11, "apf_gamma": apf_gamma}
_NEEDS = {"fig10": ("apf_fleet",), "fig11": ("apf_fleet",), "apf_gamma": ("apf_gamma",)}


# ---------------------------------------------------------------------- cost
def layer_cost(n_steps: int = 12000) -> dict:
    """Per-step wall time of the APF layer [us], replaying trial 0 of sports-boundary-2usv-v1's
    obstacles (10, with the other USV) along the nominal reference, default parameters."""
    from usvopt import scenarios
    from usvopt.apf import APFLayer, APFParams
    from usvopt.obstacles import ObstacleSnapshot

    sc = scenarios.make("sports-boundary-v1")
    tr = sc.draw(seeds.EVAL_SEED, 0)
    ref = sc.ref
    layer = APFLayer(APFParams(), sc.dt)
    other = scenarios.make("sports-boundary-2usv-v1").vessel(1).ref
    n = min(n_steps, sc.n_steps)
    step_t = np.empty(n)
    for k in range(n):
        snap = tr.obstacles.snapshot(k)
        snap = ObstacleSnapshot(np.vstack([snap.p, other.eta[k, :2]]),
                                np.vstack([snap.v, other.eta_dot[k, :2]]),
                                np.r_[snap.radius, sc.usv_radius])
        c, s = np.cos(ref.eta[k, 2]), np.sin(ref.eta[k, 2])
        v = ref.eta_dot[k, :2]
        x = np.r_[ref.eta[k], c * v[0] + s * v[1], -s * v[0] + c * v[1], ref.eta_dot[k, 2]]
        t0 = time.perf_counter()
        layer.step(x, ref.eta[k], ref.eta_dot[k], ref.eta_ddot[k], snap)
        step_t[k] = time.perf_counter() - t0
    f = layer._step  # the compiled evaluation alone, on the last packed input
    t0 = time.perf_counter()
    for _ in range(n):
        f._eval()
    eval_us = (time.perf_counter() - t0) / n * 1e6
    us = step_t * 1e6
    return {"steps": n, "obstacles": len(snap), "slots": layer.params.max_obstacles,
            "instructions": int(layer.step_function.n_instructions()),
            "step_us_mean": float(us.mean()), "step_us_median": float(np.median(us)),
            "step_us_p95": float(np.percentile(us, 95)), "eval_us_mean": float(eval_us),
            "note": "shared 2-core machine under load from other sessions: upper bounds"}


def check_trials(tracker: str, n: int, seed: int = seeds.APF_CHECK_SEED) -> dict:
    """Metrics of n held-out trials of sports-boundary-v1 with <tracker>-apf (defaults)."""
    import controllers
    from usvopt import metrics, scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = scenarios.make("sports-boundary-v1")
    m = VesselModel()
    rows = []
    for i in range(n):
        r = simulate(sc, controllers.make(f"{tracker}-apf", m, sc.dt), seed=seed, index=i)
        ev = metrics.evaluate(r, sc)
        rows.append({"index": i, "status": r.status, **{k: ev[k] for k in (
            "dmin", "violation", "collision", "e_rms", "e_max", "ts", "compute_ms_mean")}})
    a = {k: np.array([row[k] for row in rows], dtype=float) for k in rows[0] if k not in ("index", "status")}
    return {"tracker": tracker, "scenario": "sports-boundary-v1", "fingerprint": sc.fingerprint(),
            "seed": seed, "n": n, "dmin_mean": float(a["dmin"].mean()),
            "dmin_std": float(a["dmin"].std()), "dmin_min": float(a["dmin"].min()),
            "violations": int(a["violation"].sum()), "collisions": int(a["collision"].sum()),
            "e_rms_mean": float(a["e_rms"].mean()), "e_max_mean": float(a["e_max"].mean()),
            "ts_mean": float(np.nanmean(a["ts"])), "compute_ms_mean": float(a["compute_ms_mean"].mean()),
            "trials": rows}


# ---------------------------------------------------------------------- registry adapter
def _figure_specs():
    """``FIGURES`` for ``benchmarks.figures``' registry, where that module exists: the draw
    functions make/load their own runs (fleet runs do not fit a single-vessel RunSpec) in
    ``results/figures/runs`` with the article's tracker, aptsmc."""
    try:
        from benchmarks.figures.spec import Drawn, FigureSpec
    except ImportError:
        return ()
    def adapt(fid):
        def draw(_runs):
            out = Path("results/figures")
            runs = ensure_runs(out / "runs", "aptsmc", only=_NEEDS[fid])
            made = FIGURE_FUNCS[fid](out, runs, "aptsmc")
            return Drawn(made.figure, made.caption, made.numbers)
        return draw

    titles = {"fig10": "Two USVs, snapshots (article Fig. 10)",
              "fig11": "Time-labelled avoidance, minimum distance, error inset (article Fig. 11)",
              "apf_gamma": "Velocity-modulated vs classical APF"}
    return tuple(FigureSpec(id=fid, title=titles[fid], runs=(), draw=adapt(fid)) for fid in FIGURE_FUNCS)


FIGURES = _figure_specs()


# ---------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.figures.apf",
                                description=__doc__.split("\n")[0])
    p.add_argument("--tracker", default="ctpd",
                   help="registered tracker behind the layer (<tracker>-apf must be registered)")
    p.add_argument("--only", default="",
                   help="comma-separated: sports_layout, fig10, fig11, apf_gamma (default: all)")
    p.add_argument("--out", default="results/figures")
    p.add_argument("--runs", default=None, help="run folder (default: <out>/runs)")
    p.add_argument("--seed", type=int, default=seeds.EVAL_SEED, help="trial seed of Fig. 10-11")
    p.add_argument("--index", type=int, default=0, help="trial index of Fig. 10-11")
    p.add_argument("--rerun", action="store_true", help="re-simulate every needed run")
    p.add_argument("--cost", action="store_true", help="also measure the layer's per-step cost")
    p.add_argument("--check", type=int, default=0, metavar="N",
                   help="also run N held-out trials (APF_CHECK_SEED) of sports-boundary-v1")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import controllers

    known = ("sports_layout", *FIGURE_FUNCS)
    ids = [s.strip() for s in args.only.split(",") if s.strip()] or list(known)
    bad = [i for i in ids if i not in known]
    if bad:
        parser.exit(2, f"figures_apf: unknown figure {bad[0]!r}; known: {', '.join(known)}\n")
    name = f"{args.tracker}-apf"
    if name not in controllers.REGISTRY:
        parser.exit(2, f"figures_apf: {name!r} is not registered; registered: "
                       f"{', '.join(n for n in controllers.names() if n.endswith('-apf'))}\n")
    if args.seed < 0 or args.index < 0 or args.check < 0:
        parser.exit(2, "figures_apf: --seed, --index and --check must be >= 0\n")
    info = collect("benchmarks.figures.apf", argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs_dir = Path(args.runs) if args.runs else out / "runs"
    t0 = time.perf_counter()
    numbers_path = out / "apf_numbers.json"
    numbers = json.loads(numbers_path.read_text()) if numbers_path.exists() else {}
    need = sorted({p for i in ids if i in _NEEDS for p in _NEEDS[i]})
    runs = ensure_runs(runs_dir, args.tracker, seed=args.seed, index=args.index,
                       rerun=args.rerun, only=need, argv=argv) if need else {}
    for fid in ids:
        if fid == "sports_layout":
            path, caption, nums, _ = layout(out)
        else:
            path, caption, nums, _ = FIGURE_FUNCS[fid](out, runs, args.tracker)
        numbers[fid] = {"tracker": args.tracker if fid != "sports_layout" else None,
                        "caption": caption, "numbers": nums}
        print(f"wrote {path}")
    if args.cost:
        numbers["layer_cost"] = {"numbers": layer_cost()}
        c = numbers["layer_cost"]["numbers"]
        print(f"APF layer: {c['step_us_mean']:.1f} us/step mean, {c['step_us_median']:.1f} median "
              f"({c['step_us_p95']:.1f} p95), "
              f"compiled evaluation {c['eval_us_mean']:.1f} us, {c['instructions']} instructions")
    if args.check:
        numbers["check"] = {"numbers": check_trials(args.tracker, args.check)}
        c = numbers["check"]["numbers"]
        print(f"{name}, {c['n']} trials of sports-boundary-v1 (seed {c['seed']}): d_min mean "
              f"{c['dmin_mean']:.2f} m (min {c['dmin_min']:.2f}), violations {c['violations']}, "
              f"collisions {c['collisions']}")
    write_json(numbers_path, numbers)
    _write_readme(out / "README_apf.md", numbers)
    write_json(out / "config_apf.json", {**finish(info), "figures": ids,
                                          "tracker": args.tracker, "seed": args.seed,
                                          "index": args.index,
                                          "wall_time_s": time.perf_counter() - t0})
    return 0


def _write_readme(path: Path, numbers: dict) -> None:
    L = ["# Avoidance-layer figures",
         "",
         "Made by `python -m benchmarks.figures.apf` (see `config_apf.json` for the last command) "
         "from the saved runs in `runs/` (each `apf_*.json` sidecar holds the run's scenario, "
         "fingerprint, controller parameters, seed and provenance). Numbers are measured on "
         "those runs by `usvopt.metrics`; all of them are in `apf_numbers.json`.",
         ""]
    for fid, entry in numbers.items():
        if fid == "layer_cost":
            c = entry["numbers"]
            L += ["## Per-step cost of the layer", "",
                  f"{c['step_us_mean']:.1f} us per step on average (median {c['step_us_median']:.1f}, "
                  f"p95 {c['step_us_p95']:.1f}), of which the compiled CasADi evaluation "
                  f"({c['instructions']} SX instructions, {c['slots']} obstacle slots, "
                  f"{c['obstacles']} present) takes {c['eval_us_mean']:.1f} us; {c['note']}.", ""]
            continue
        if fid == "check":
            c = entry["numbers"]
            L += [f"## Held-out check ({c['tracker']}-apf)", "",
                  f"{c['n']} trials of sports-boundary-v1 ({c['fingerprint']}) with seed "
                  f"{c['seed']} (APF_CHECK_SEED; the layer's defaults were chosen on TUNE_SEED): "
                  f"d_min {c['dmin_mean']:.2f} +- {c['dmin_std']:.2f} m (min {c['dmin_min']:.2f}), "
                  f"safety violations (d_min < d_safe) {c['violations']} of {c['n']}, collisions "
                  f"{c['collisions']}, e_rms {c['e_rms_mean']:.2f} m, e_max {c['e_max_mean']:.2f} m, "
                  f"T_s {c['ts_mean']:.2f} s, {c['compute_ms_mean']:.3f} ms per control step "
                  f"(tracker + layer; loaded machine).", ""]
            continue
        who = f" ({entry['tracker']}-apf)" if entry.get("tracker") else ""
        L += [f"## {fid}{who}", "", f"![{fid}]({fid}.png)", "", entry["caption"], ""]
    path.write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
