"""The closed-loop pole table of every registered tracker (``results/inspect/``).

    python -m benchmarks.studies.inspect_poles                 # writes results/inspect/
    python -m benchmarks.studies.inspect_poles --out DIR --at u=0.3,v=0,r=0

Runs :func:`controllers.analysis.analyse_all` (the analysis of
``python -m usvopt.inspect --controller all``) at the operating point and writes, into the
output folder: ``README.md`` (the table and what it shows, every number from this run or read
from ``results/smc_noise/summary.json``), ``summary.json`` (every row: K, A_cl, poles, gains,
noise forces), ``config.json`` (command line, git revision, package versions, machine, the
operating point, the scene's noise and limits, each controller's parameters) and ``model.tex``
(``usvopt.inspect.latex_document``: the model in named coefficients, as ``--latex`` writes it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from benchmarks.harness.provenance import ROOT, collect, git_label

MODULE = "benchmarks.studies.inspect_poles"
SMC_NOISE = Path("results/smc_noise")


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(float(o)) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def _f(v, fmt="{:.3g}"):
    return " / ".join(fmt.format(float(q) + 0.0) for q in np.atleast_1d(v))


def _smc_noise_aptsmc(params: dict) -> tuple[dict | None, str]:
    """The measured open-loop row of APTSMC in results/smc_noise (and whether its parameters
    are this run's)."""
    try:
        summary = json.loads((ROOT / SMC_NOISE / "summary.json").read_text())
        cfg = json.loads((ROOT / SMC_NOISE / "config.json").read_text())
    except (OSError, ValueError):
        return None, "results/smc_noise is not available"
    row = summary.get("open_loop", {}).get("aptsmc")
    same = cfg.get("params", {}).get("aptsmc") == params
    return row, ("the same parameters as this run" if same else
                 "parameters that differ from this run's (see both config.json files)")


def readme(rows, cfg, wall: float) -> str:
    from controllers.analysis import format_table

    by = {r.name: r for r in rows}
    r0 = rows[0]
    lines = [
        "# Closed-loop linearisation of every registered tracker",
        "",
        f"Command: `{cfg['command']}` (git {git_label(cfg['git'])}, {wall:.0f} s on a shared "
        "2-core machine); the same analysis as `python -m usvopt.inspect --controller all "
        f"--at {cfg['at']}`. Config (command, git revision, package versions, each "
        "controller's parameters) in `config.json`, every row in full (K, A_cl) in "
        "`summary.json`; `model.tex` is the model in named coefficients "
        "(`python -m usvopt.inspect --latex model.tex`).",
        "",
        f"Operating point x0 = [{', '.join(f'{v:g}' for v in r0.x0)}] [m, m, rad, m/s, m/s, "
        "rad/s], the vessel exactly on the reference of that steady motion (x1 = x2 = 0, so "
        "s = 0 for every sliding surface), nominal model (Set B). Scene "
        f"`{cfg['scenario']}`: sensor-noise std [{', '.join(f'{v:g}' for v in r0.noise_std)}], "
        f"limits [{', '.join(f'{v:g}' for v in r0.tau_max)}] [N, N, N m].",
        "",
        "Method (`controllers/analysis.py`): each tracker is, to first order, tau = tau0 + "
        "K (x_meas - x0) with K = dtau/dx_meas, obtained by CasADi AD through the controller's "
        "law (**AD**; **AD (limit)** where AD meets inf * 0 at the exact point and K is the "
        "limit from x0 + 1e-12; **secant** where the law has no derivative at s = 0 and K is "
        "its secant over +- one noise std) or by central differences of `step()` around a "
        "converged warm-started solve (**FD**: the MPCs' first-step feedback law, the RL "
        "policy). Poles: eigenvalues of the linearised error dynamics z_dot = (A_e + B_e K T) z, "
        "as if tau were updated continuously; sampled radius: spectral radius of the same "
        "loop with the zero-order hold over the control period (< 1 stable). kp, kd: the "
        "position and velocity gains diag(-A_cl). Noise force: RMS_i = sqrt(sum_j (K_ij "
        "std_j)^2) per channel, from the pose noise, the velocity noise and both; the last "
        "column uses the law's secant gains over +- one std (CasADi-law rows).",
        "",
        format_table(rows, markdown=True),
        "",
        "## What it shows",
        "",
    ]
    a = by.get("aptsmc")
    if a is not None:
        p = cfg["params"]["aptsmc"]
        bound = math.pi**2 / (p["k1"] * p["k2"] * p["T1"] * p["T2"])
        lam_lin = math.pi / (p["k1"] * p["T1"])
        measured, same = _smc_noise_aptsmc(p)
        sat = ""
        if measured is not None:
            sat = (f" The Monte Carlo of `results/smc_noise/README.md` (section A, {same}) "
                   f"measured a whole-command RMS of {_f(measured['tau_rms'])} with "
                   f"{100 * measured['saturated']:.0f} % of the commands saturated at the "
                   "settled point: the secant column, the gain the 1 cm noise actually meets, "
                   "predicts it to within "
                   f"{100 * np.max(np.abs(a.noise_secant / np.asarray(measured['tau_rms']) - 1)):.0f} %; "
                   "the small-signal K overstates it, as the fractional terms' slope falls "
                   "with the amplitude.")
        lines += [
            f"- **APTSMC at T1 = T2 = {p['T1']:g}** (k1 = {p['k1']:g}, k2 = {p['k2']:g}) is a "
            f"stiff PD feedback: poles {_poles(a)} 1/s, position gain "
            f"kp = {_f(a.kp)} 1/s^2 against the lower bound pi^2 / (k1 k2 T1 T2) = {bound:.0f} "
            f"1/s^2 of its linear terms alone (lambda = mu = pi / (k T) = {lam_lin:.1f} 1/s; F's "
            f"term inside sigma = {p['sigma']:g} and xi's regularised fractional term raise the "
            f"slopes to the poles' values, kp = their product), velocity gain {_f(a.kd)} 1/s. "
            f"The scene's sensor noise then makes {_f(a.noise_force)} [N, N, N m] of force RMS "
            f"(small-signal K), {_f(a.noise_secant)} with the secant gains, i.e. "
            f"{_f(a.noise_secant / a.tau_max, '{:.0f}')} times the limits "
            f"{_f(a.tau_max, '{:g}')}: the command saturates on essentially every step." + sat,
        ]
    calm = [r for r in rows if r.name != "aptsmc"]
    if calm:
        worst = max(calm, key=lambda r: float(np.max(r.noise_force / r.tau_max)))
        lines.append(
            "- Every other tracker is a gentle feedback: kp "
            f"{min(float(np.min(r.kp)) for r in calm):.2g}-{max(float(np.max(r.kp)) for r in calm):.2g} "
            "1/s^2, noise force at most "
            f"{100 * float(np.max(worst.noise_force / worst.tau_max)):.0f} % of a limit "
            f"({worst.name}), all poles in the left half plane: "
            + ", ".join(f"{r.name} {float(np.max(r.poles.real)):.3g}" for r in calm)
            + " (slowest pole [1/s]).")
    c = by.get("ctpd")
    if c is not None:
        wn = np.asarray(cfg["params"]["ctpd"]["omega_n"])
        z = np.asarray(cfg["params"]["ctpd"]["zeta"])
        lines.append(
            f"- CTPD checks the machinery: its poles are the roots of s^2 + 2 zeta omega_n s + "
            f"omega_n^2 (omega_n = {_f(wn, '{:g}')}, zeta = {_f(z, '{:g}')}); kp = omega_n^2 = "
            f"{_f(c.kp)}, kd = 2 zeta omega_n = {_f(c.kd)} (the computed-torque law cancels the "
            "model exactly, so the error dynamics are the design's).")
    n, rti = by.get("nmpc"), by.get("nmpc-rti")
    if n is not None and rti is not None:
        rel = float(np.max(np.abs(rti.K - n.K)) / np.max(np.abs(n.K)))
        lines.append(
            f"- NMPC-RTI's first-step law (one SQP iteration from the converged plan) equals "
            f"NMPC's converged one to {100 * rel:.1f} % of the largest gain: the tangent "
            "predictor is the NLP's sensitivity, as RTI theory says.")
    nf = by.get("nftsmc")
    if nf is not None and nf.method == "secant":
        lines.append(
            "- NFTSMC has no linearisation at s = 0: its equivalent-control term "
            "sig^(2-g2)(x2) (1 < g2 < 2) has an infinite slope at x2 = 0, so the row gives the "
            "secant gains over +- one noise std (what the noise meets) and poles from them.")
    lines += [
        "- Not analysed: the `-apf` rows (without obstacles the APF layer passes the reference "
        "through, so each is its tracker's row); `ctpd-apf` likewise.",
        "- Internal states are held: FSMC's fractional memory at its settled (zero) history, the "
        "RL policy's error integral, the MPCs' previous command (`tau_applied`): K is the "
        "instantaneous feedback, and the memories' own dynamics are not in these poles.",
        "",
    ]
    return "\n".join(lines)


def _poles(r) -> str:
    from usvopt.inspect import format_eigs

    return format_eigs(r.poles)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/inspect", help="output folder (default results/inspect)")
    p.add_argument("--at", default="u=0.3", help="operating point (default u=0.3)")
    args = p.parse_args(argv)

    import controllers
    from controllers.analysis import DEFAULT_SCENARIO, TRACKERS, analyse_all
    from usvopt.inspect import latex_document, parse_point
    from usvopt.model import VesselModel

    try:
        x0 = parse_point(args.at)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: cannot create {args.out!r}: {exc.strerror}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    model = VesselModel()
    rows = analyse_all(TRACKERS, model, x0)
    wall = time.perf_counter() - t0
    cfg = collect(MODULE, argv)
    try:
        cfg["packages"]["sympy"] = metadata.version("sympy")
    except metadata.PackageNotFoundError:
        cfg["packages"]["sympy"] = None
    cfg.update({
        "at": args.at, "x0": x0, "scenario": DEFAULT_SCENARIO, "trackers": list(TRACKERS),
        "noise_std": rows[0].noise_std, "tau_max": rows[0].tau_max, "wall_time_s": round(wall, 1),
        "params": {n: controllers.make(n, model, 0.01).get_params() for n in TRACKERS},
    })
    (out / "config.json").write_text(json.dumps(_jsonable(cfg), indent=2) + "\n")
    (out / "summary.json").write_text(json.dumps(_jsonable([r.as_dict() for r in rows]), indent=1) + "\n")
    (out / "README.md").write_text(readme(rows, cfg, wall))
    try:
        (out / "model.tex").write_text(latex_document())
    except ImportError:
        print("note: sympy missing, model.tex not written", file=sys.stderr)
    sys.stdout.write(f"wrote {out}/README.md, summary.json, config.json, model.tex ({wall:.0f} s)\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
