"""Figures 3-9 of the article (tracking by the sliding-mode family), for ``benchmarks.figures``.

* Fig. 3-5: ``wave-v1`` (wave path, constant complex disturbance, actuator saturation as
  registered): trajectory, x/y tracking, body velocities; ASMC vs APTSMC. Fig. 4 also reports
  the article's representative-case claim (APTSMC's maximum tracking error about 62 % below
  ASMC's), measured over the whole run and after the initial transient, with and without the
  actuator limits (the article assumes none): ``fig4-unsat`` shows the unsaturated case.
* Fig. 6-8: ``complex-v1`` (figure-eight, time-varying disturbance), the same three views.
* Fig. 9: APTSMC vs NFTSMC vs FSMC on ``sports-boundary-v1`` with ``obstacles=None`` (a tracking
  comparison: waves, bias, current, sensor noise, plant perturbation, saturation as registered),
  EVAL_SEED trial 0.

All controllers run with their default (tuned) parameters; APTSMC with the article's nominal
T1 = T2 = 1, k1 = k2 = 0.3, a1 = a2 = 2, b1 = b2 = 1.
"""

from __future__ import annotations

import numpy as np

from benchmarks.figures.spec import Drawn, FigureSpec, RunSpec

__all__ = ["FIGURES", "TRANSIENT_END", "max_error_reduction"]

#: Start of the "after the initial transient" window of the e_max comparison [s].
TRANSIENT_END = 20.0

LABEL = {"asmc": "ASMC", "aptsmc": "APTSMC", "nftsmc": "NFTSMC", "fsmc": "FSMC"}
COLOR = {"asmc": "tab:blue", "aptsmc": "tab:red", "nftsmc": "tab:green", "fsmc": "tab:purple"}


def _runs(scenario: str, ctrls, tag: str, **overrides) -> tuple[RunSpec, ...]:
    return tuple(RunSpec(name=f"{tag}_{c}", scenario=scenario, controller=c, overrides=dict(overrides))
                 for c in ctrls)


WAVE = _runs("wave-v1", ("asmc", "aptsmc"), "wave")
WAVE_UNSAT = _runs("wave-v1", ("asmc", "aptsmc"), "wave-unsat", saturation=False)
COMPLEX = _runs("complex-v1", ("asmc", "aptsmc"), "complex")
COMPLEX_UNSAT = _runs("complex-v1", ("asmc", "aptsmc"), "complex-unsat", saturation=False)
SPORTS = _runs("sports-boundary-v1", ("aptsmc", "nftsmc", "fsmc", "asmc"), "sports", obstacles=None)


def _ctrl(spec: RunSpec) -> str:
    return spec.controller


def _metrics(spec: RunSpec, res) -> dict:
    from usvopt import metrics, scenarios

    return metrics.evaluate(res, scenarios.make(spec.scenario, **spec.overrides))


def max_error_reduction(res_base, res_new, t_from: float = 0.0) -> tuple[float, float, float]:
    """(e_max base, e_max new, reduction 1 - new / base) of the Euclidean position error on t >= t_from."""
    mb = float(np.max(res_base.position_error[res_base.t >= t_from]))
    mn = float(np.max(res_new.position_error[res_new.t >= t_from]))
    return mb, mn, 1.0 - mn / mb


def _fig(*args, **kw):
    from usvopt.plotting import new_figure

    return new_figure(*args, layout="constrained", **kw)


def _finish(ax, xlabel, ylabel):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")


def _metric_line(specs, runs) -> str:
    parts = []
    for sp in specs:
        m = _metrics(sp, runs[sp.name])
        ts = "not settled" if not np.isfinite(m["ts"]) else f"{m['ts']:.2f} s"
        parts.append(f"{LABEL[_ctrl(sp)]}: e_rms = {m['e_rms']:.3f} m, e_max = {m['e_max']:.3f} m, "
                     f"T_s = {ts}, J_ch = {m['j_ch']:.2f} N/s, J_tau = {m['j_tau']:.1f} N^2 s, "
                     f"{runs[sp.name].status}")
    return "; ".join(parts) + "."


def _numbers(specs, runs) -> dict:
    return {LABEL[_ctrl(sp)]: {k: v for k, v in _metrics(sp, runs[sp.name]).items()
                               if k in ("e_rms", "e_max", "ts", "j_ch", "j_tau", "compute_ms_mean")}
            for sp in specs}


# ---------------------------------------------------------------- the three views
def _trajectory(specs, runs, title):
    from usvopt.plotting import plot_trajectory

    fig = _fig(figsize=(9, 5.5))
    ax = fig.subplots()
    for i, sp in enumerate(specs):
        plot_trajectory(ax, runs[sp.name], label=LABEL[_ctrl(sp)], color=COLOR[_ctrl(sp)],
                        reference=(i == 0))
        x0 = runs[sp.name].x[0]
        ax.plot(x0[0], x0[1], "o", color=COLOR[_ctrl(sp)], ms=4)
    ax.set_title(title)
    _finish(ax, "x [m]", "y [m]")
    return fig


def _xy(specs, runs, title):
    fig = _fig(figsize=(10, 8))
    ax = fig.subplots(3, 1, sharex=True)
    ref = runs[specs[0].name]
    for j, lab in enumerate(("x", "y")):
        ax[j].plot(ref.t, ref.eta_d[:, j], "k--", lw=1.0, label="reference")
        for sp in specs:
            r = runs[sp.name]
            ax[j].plot(r.t, r.x[:, j], color=COLOR[_ctrl(sp)], lw=1.2, label=LABEL[_ctrl(sp)])
        _finish(ax[j], "", f"{lab} [m]")
    for sp in specs:
        r = runs[sp.name]
        ax[2].semilogy(r.t, np.maximum(r.position_error, 1e-6), color=COLOR[_ctrl(sp)], lw=1.0,
                       label=LABEL[_ctrl(sp)])
    ax[2].axvline(TRANSIENT_END, color="0.5", ls=":", lw=1, label=f"t = {TRANSIENT_END:g} s")
    _finish(ax[2], "t [s]", "position error |e| [m]")
    ax[0].set_title(title)
    return fig


def _desired_body_velocity(res) -> np.ndarray:
    """nu_d = R(psi_d)^T eta_d_dot, through the model's R (n, 3)."""
    from usvopt.model import VesselModel

    n = len(res.t)
    R = np.asarray(VesselModel().R.map(n)(res.eta_d[:, 2][None, :])).reshape(3, n, 3).transpose(1, 0, 2)
    return np.einsum("nji,nj->ni", R, res.eta_d_dot)


def _velocities(specs, runs, title):
    fig = _fig(figsize=(10, 8))
    ax = fig.subplots(3, 1, sharex=True)
    ref = runs[specs[0].name]
    nu_d = _desired_body_velocity(ref)
    for j, (lab, unit) in enumerate((("u", "m/s"), ("v", "m/s"), ("r", "rad/s"))):
        ax[j].plot(ref.t, nu_d[:, j], "k--", lw=1.0, label="reference")
        for sp in specs:
            r = runs[sp.name]
            ax[j].plot(r.t, r.x[:, 3 + j], color=COLOR[_ctrl(sp)], lw=1.0, label=LABEL[_ctrl(sp)])
        _finish(ax[j], "t [s]" if j == 2 else "", f"{lab} [{unit}]")
    ax[0].set_title(title)
    return fig


def _reduction_text(base, new, label) -> tuple[str, dict]:
    half = 0.5 * float(base.t[-1])
    windows = (("whole run", "whole_run", 0.0), (f"t >= {TRANSIENT_END:g} s", f"after_{TRANSIENT_END:g}s", TRANSIENT_END),
               (f"second half (t >= {half:g} s)", "second_half", half))
    parts, nums = [], {}
    for text, key, t0 in windows:
        a, b, r = max_error_reduction(base, new, t0)
        parts.append(f"{text}: ASMC {a:.3g} m vs APTSMC {b:.3g} m (reduction {100 * r:.0f} %)")
        nums[key] = {"t_from": t0, "asmc": a, "aptsmc": b, "reduction": r}
    return f"{label}, maximum position error - " + "; ".join(parts) + ".", nums


# ---------------------------------------------------------------- figure functions
def _draw_fig3(runs):
    fig = _trajectory(WAVE, runs, "Fig. 3: wave path, constant complex disturbance (wave-v1)")
    return Drawn(fig, "Wave trajectory tracking with constant complex disturbance, ASMC vs APTSMC "
                      "(wave-v1 as registered: actuator limits on, no sensor noise). Dashed: "
                      "reference; dots: initial positions. " + _metric_line(WAVE, runs),
                 _numbers(WAVE, runs))


def _draw_fig4(runs):
    fig = _xy(WAVE, runs, "Fig. 4: x / y tracking on the wave path (wave-v1)")
    t_sat, n_sat = _reduction_text(runs["wave_asmc"], runs["wave_aptsmc"], "With actuator limits (as registered)")
    t_un, n_un = _reduction_text(runs["wave-unsat_asmc"], runs["wave-unsat_aptsmc"],
                                 "Without actuator limits (the article's assumption, fig4-unsat)")
    cap = ("Position tracking in x and y, and the Euclidean position error |e| (log scale), ASMC "
           "vs APTSMC on wave-v1. Maximum tracking error, measured as the maximum of |e(t)| = "
           "hypot(x - x_d, y - y_d), reduction = 1 - e_max(APTSMC) / e_max(ASMC); the article "
           f"reports about 62 % (a representative case, window not stated). {t_sat} {t_un}")
    return Drawn(fig, cap, {"saturated": n_sat, "unsaturated": n_un, **_numbers(WAVE, runs)})


def _draw_fig4u(runs):
    fig = _xy(WAVE_UNSAT, runs, "x / y tracking on the wave path without actuator limits")
    t_un, n_un = _reduction_text(runs["wave-unsat_asmc"], runs["wave-unsat_aptsmc"], "Unsaturated")
    return Drawn(fig, "As Fig. 4 with the plant's actuator limits removed (saturation=False, the "
                      "article's assumption). " + t_un + " " + _metric_line(WAVE_UNSAT, runs),
                 {"unsaturated": n_un, **_numbers(WAVE_UNSAT, runs)})


def _draw_fig5(runs):
    fig = _velocities(WAVE, runs, "Fig. 5: body velocities on the wave path (wave-v1)")
    return Drawn(fig, "Surge, sway and yaw rate vs the reference's body velocity "
                      "nu_d = R(psi_d)^T eta_d_dot, ASMC vs APTSMC on wave-v1. "
                      + _metric_line(WAVE, runs), _numbers(WAVE, runs))


def _draw_fig6(runs):
    fig = _trajectory(COMPLEX, runs, "Fig. 6: figure-eight path, time-varying disturbance (complex-v1)")
    return Drawn(fig, "High-curvature (figure-eight) trajectory tracking with time-varying "
                      "disturbance, ASMC vs APTSMC (complex-v1 as registered, actuator limits on). "
                      + _metric_line(COMPLEX, runs), _numbers(COMPLEX, runs))


def _draw_fig7(runs):
    fig = _xy(COMPLEX, runs, "Fig. 7: x / y tracking on the figure-eight path (complex-v1)")
    t_sat, n_sat = _reduction_text(runs["complex_asmc"], runs["complex_aptsmc"], "With actuator limits")
    t_un, n_un = _reduction_text(runs["complex-unsat_asmc"], runs["complex-unsat_aptsmc"], "Without actuator limits")
    ratio = {}
    for tag, a, b in (("saturated", "complex_asmc", "complex_aptsmc"),
                      ("unsaturated", "complex-unsat_asmc", "complex-unsat_aptsmc")):
        ea = runs[a].position_error[runs[a].t >= TRANSIENT_END]
        eb = runs[b].position_error[runs[b].t >= TRANSIENT_END]
        ratio[tag] = float(np.sqrt(np.mean(ea**2)) / np.sqrt(np.mean(eb**2)))
    cap = (f"Position tracking in x and y and |e|, ASMC vs APTSMC on complex-v1 (same measure as Fig. 4). {t_sat} {t_un} "
           f"The article says ASMC's errors are about three times larger here: the ratio of RMS "
           f"errors ASMC / APTSMC after t = {TRANSIENT_END:g} s is {ratio['saturated']:.3g} with "
           f"actuator limits and {ratio['unsaturated']:.3g} without. " + _metric_line(COMPLEX, runs))
    return Drawn(fig, cap, {"saturated": n_sat, "unsaturated": n_un, "rms_ratio_after_transient": ratio,
                            **_numbers(COMPLEX, runs)})


def _draw_fig8(runs):
    fig = _velocities(COMPLEX, runs, "Fig. 8: body velocities on the figure-eight path (complex-v1)")
    return Drawn(fig, "Surge, sway and yaw rate vs the reference's body velocity, ASMC vs APTSMC on "
                      "complex-v1. " + _metric_line(COMPLEX, runs), _numbers(COMPLEX, runs))


def _draw_fig9(runs):
    from usvopt.plotting import plot_trajectory

    specs = SPORTS[:3]
    fig = _fig(figsize=(12, 8))
    gs = fig.add_gridspec(2, 2)
    ax0 = fig.add_subplot(gs[:, 0])
    for i, sp in enumerate(specs):
        plot_trajectory(ax0, runs[sp.name], label=LABEL[_ctrl(sp)], color=COLOR[_ctrl(sp)],
                        reference=(i == 0), obstacles=False)
    ax0.set_title("Fig. 9: sports boundary course (no obstacles), EVAL_SEED trial 0")
    _finish(ax0, "x [m]", "y [m]")
    ax1 = fig.add_subplot(gs[0, 1])
    ax2 = fig.add_subplot(gs[1, 1], sharex=ax1)
    for sp in specs:
        r = runs[sp.name]
        ax1.semilogy(r.t, np.maximum(r.position_error, 1e-4), color=COLOR[_ctrl(sp)], lw=0.9,
                     label=LABEL[_ctrl(sp)])
        ax2.plot(r.t[:-1], r.tau[:, 0], color=COLOR[_ctrl(sp)], lw=0.5, alpha=0.8, label=LABEL[_ctrl(sp)])
    ax1.axhline(0.1, color="0.5", ls=":", lw=1, label="settling band 0.1 m")
    _finish(ax1, "", "position error |e| [m]")
    _finish(ax2, "t [s]", "applied surge force tau_u [N]")
    cap = ("APTSMC vs NFTSMC vs FSMC tracking the maritime-sports boundary course "
           "(sports-boundary-v1 with obstacles=None: JONSWAP waves, Gauss-Markov bias, current, "
           "sensor noise, +-20 % damping / +-10 % added-mass plant, actuator limits; EVAL_SEED "
           "trial 0). " + _metric_line(SPORTS, runs) + " (ASMC's run is included for reference.)")
    return Drawn(fig, cap, _numbers(SPORTS, runs))


FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec("fig3", "Wave trajectory, ASMC vs APTSMC", WAVE, _draw_fig3),
    FigureSpec("fig4", "Wave path x/y tracking, ASMC vs APTSMC (the 62 % claim)", WAVE + WAVE_UNSAT, _draw_fig4),
    FigureSpec("fig4-unsat", "Wave path x/y tracking without actuator limits", WAVE_UNSAT, _draw_fig4u),
    FigureSpec("fig5", "Wave path body velocities, ASMC vs APTSMC", WAVE, _draw_fig5),
    FigureSpec("fig6", "Figure-eight trajectory, ASMC vs APTSMC", COMPLEX, _draw_fig6),
    FigureSpec("fig7", "Figure-eight x/y tracking, ASMC vs APTSMC", COMPLEX + COMPLEX_UNSAT, _draw_fig7),
    FigureSpec("fig8", "Figure-eight body velocities, ASMC vs APTSMC", COMPLEX, _draw_fig8),
    FigureSpec("fig9", "Sports course tracking, APTSMC vs NFTSMC vs FSMC", SPORTS, _draw_fig9),
)
