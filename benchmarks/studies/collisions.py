"""Why Table 5 trials collided: ``python -m benchmarks.studies.collisions``.

Reads ``DIR/trials.jsonl`` of a Table 5 run, takes every trial whose clearance went below
zero (centre distance below the sum of radii; metric ``collision``), re-simulates it with the
recorded controller parameters (the run's trials are deterministic, so this is the same
trial), and reports per collision: the obstacle, its speed, the time, the USV's error to
the nominal path, and the avoidance layer's state at that moment (correction norm, velocity
command against its saturation ``v_max``, active obstacles) plus how long the command had
been saturated. Above that, a summary of every avoidance row of the run (the ``*-apf``,
``*-apf-side`` and ``*-cbf`` rows: trials, collisions, safety-violation rate, e_RMS, the
controller's time per call) and, with ``--layer-time K``, the avoidance layer's own time per
step (the APF layer's step and the CBF filter, timed with time.perf_counter inside the same
controller calls as the whole controller's time) over the first K trials of each row,
re-simulated. Writes ``DIR/collisions.md`` and ``DIR/collisions.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from benchmarks.harness import provenance

__all__ = ["main", "build_parser", "collided_trials", "time_calls"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.collisions",
                                description=__doc__.split("\n")[0])
    p.add_argument("--dir", default="results/table5", help="a Table 5 output folder")
    p.add_argument("--controllers", default=None,
                   help="comma-separated names (default: every controller with a collision)")
    p.add_argument("--out", default=None,
                   help="where to write collisions.md/json (default: the --dir folder)")
    p.add_argument("--layer-time", type=int, default=0, metavar="K",
                   help="re-simulate the first K trials of each avoidance row and time its "
                        "layers (default 0: no timing)")
    return p


def _is_avoidance(name: str) -> bool:
    return "-apf" in name or name.endswith("-cbf")


def _current_hashes(path: Path) -> set[str] | None:
    """The parameter hashes of the rows in the ``config.json`` beside ``trials.jsonl`` (the
    table's current rows), or None where there is none."""
    cfg = path.parent / "config.json"
    if not cfg.is_file():
        return None
    return {e["params_hash"] for e in json.loads(cfg.read_text()).get("controllers", [])}


def avoidance_records(path: Path) -> list[dict]:
    """The ``ok`` records of ``trials.jsonl`` of the avoidance rows in the scene with
    obstacles: not the obstacle-free companions (no d_min), and, where the folder has a
    ``config.json``, only its rows' parameter hashes (not superseded parameters)."""
    current = _current_hashes(path)
    out = []
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        if (rec["status"] == "ok" and _is_avoidance(rec["controller"])
                and rec["metrics"].get("dmin") is not None
                and (current is None or rec["params_hash"] in current)):
            out.append(rec)
    return out


def summary(path: Path) -> list[dict]:
    """Per avoidance row (controller, params hash) of ``trials.jsonl``
    (:func:`avoidance_records`): trials, collisions, violation rate [%], mean e_RMS [m], mean
    d_min [m], mean time per call [ms]."""
    groups: dict[tuple, list] = {}
    for rec in avoidance_records(path):
        groups.setdefault((rec["controller"], rec["params_hash"]), []).append(rec["metrics"])
    rows = []
    for (name, h), ms in sorted(groups.items()):
        rows.append({"controller": name, "params_hash": h, "trials": len(ms),
                     "collisions": int(sum(m["collision"] for m in ms)),
                     "violation_pct": 100.0 * sum(m["violation"] for m in ms) / len(ms),
                     "e_rms": float(np.mean([m["e_rms"] for m in ms])),
                     "dmin": float(np.mean([m["dmin"] for m in ms])),
                     "compute_ms_mean": float(np.mean([m["compute_ms_mean"] for m in ms]))})
    return rows


def _apf_params(params: dict) -> dict | None:
    """The APF layer's parameters in a (possibly nested) wrapper's parameter dict."""
    while isinstance(params, dict):
        if "apf" in params:
            return params["apf"]
        params = params.get("tracker")
    return None


def time_calls(obj, attr: str, acc: list[float]) -> None:
    """Wrap ``obj.attr`` so that each call's wall time [s] (``time.perf_counter``) is appended
    to ``acc`` (the layer and filter times here and in :mod:`benchmarks.studies.cbf_tune`)."""
    import time

    fn = getattr(obj, attr)

    def timed(*a, **k):
        t0 = time.perf_counter()
        out = fn(*a, **k)
        acc.append(time.perf_counter() - t0)
        return out

    setattr(obj, attr, timed)


def layer_time(rec: dict) -> dict:
    """Re-simulate one trial and time its avoidance layers per controller call [ms]."""
    import controllers
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = scenarios.make(rec["scenario"])
    ctrl = controllers.make(rec["controller"], VesselModel(), sc.dt, **rec["params"])
    total, apf, cbf = [], [], []
    node = ctrl
    while node is not None:
        if hasattr(node, "filter") and hasattr(node.filter, "filter"):
            time_calls(node.filter, "filter", cbf)
        if hasattr(node, "layer"):
            time_calls(node.layer, "step", apf)
        node = getattr(node, "inner", None)
    time_calls(ctrl, "step", total)
    # The step-by-step path: the compiled rollout of the symbolic rows (usvopt/README.md §3)
    # calls neither step nor the layer from Python, so there is nothing to time inside it.
    simulate(sc, ctrl, seed=rec["seed"], index=rec["index"], symbolic=False)
    n = max(len(total), 1)
    return {"controller_ms": 1e3 * sum(total) / n, "apf_ms": 1e3 * sum(apf) / n,
            "cbf_ms": 1e3 * sum(cbf) / n, "calls": len(total)}


def collided_trials(path: Path, names: set[str] | None = None) -> list[dict]:
    """The ``ok`` records of ``trials.jsonl`` whose ``collision`` metric is set (of the
    folder's current rows where it has a ``config.json``, as :func:`avoidance_records`)."""
    current = _current_hashes(path)
    out = []
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        if rec["status"] != "ok" or not rec["metrics"].get("collision"):
            continue
        if current is not None and rec["params_hash"] not in current:
            continue
        if names is None or rec["controller"] in names:
            out.append(rec)
    return out


def analyse(rec: dict) -> dict:
    """Re-simulate one collided trial and describe the collision."""
    import controllers
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = scenarios.make(rec["scenario"])
    if sc.fingerprint() != rec["fingerprint"]:
        raise ValueError(f"collisions: scenario {rec['scenario']} has fingerprint "
                         f"{sc.fingerprint()}, the trial was run on {rec['fingerprint']}")
    ctrl = controllers.make(rec["controller"], VesselModel(), sc.dt, **rec["params"])
    r = simulate(sc, ctrl, seed=rec["seed"], index=rec["index"])
    ob, p = r.obstacles, r.x[:, :2]
    d = np.linalg.norm(ob.p - p[None], axis=2) - ob.radius[:, None] - sc.usv_radius
    j, k = np.unravel_index(np.argmin(d), d.shape)
    kc = max(int(np.searchsorted(r.t_ctrl, r.t[k])) - 1, 0)
    tel = r.telemetry
    row = {"controller": rec["controller"], "index": rec["index"], "obstacle": ob.kind[j],
           "obstacle_speed": float(np.linalg.norm(ob.v[j, k])), "t": float(r.t[k]),
           "clearance": float(d[j, k]), "error_to_path": float(r.position_error[k])}
    if "apf_cmd_norm" in tel:
        v_max = float(_apf_params(rec["params"])["v_max"])
        sat = tel["apf_cmd_norm"][: kc + 1] >= v_max * (1 - 1e-6)
        run = 0
        while run <= kc and sat[kc - run]:
            run += 1
        row.update({"correction_norm": float(tel["apf_corr_norm"][kc]),
                    "command_norm": float(tel["apf_cmd_norm"][kc]), "v_max": v_max,
                    "command_saturated_for_s": float(run * (r.t_ctrl[1] - r.t_ctrl[0])),
                    "active_obstacles": int(tel["apf_n_active"][kc])})
    if "cbf_active" in tel:
        row.update({"cbf_active": float(tel["cbf_active"][kc]),
                    "cbf_fallback_steps": int(np.sum(tel["cbf_fallback"]))})
    return row


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    out = Path(args.dir)
    path = out / "trials.jsonl"
    dest = Path(args.out) if args.out else out
    if not path.is_file():
        parser.exit(2, f"collisions: no trials.jsonl in {out}\n")
    names = None if args.controllers is None else {n.strip() for n in args.controllers.split(",")}
    if args.layer_time < 0:
        parser.exit(2, f"collisions: --layer-time must be >= 0; got {args.layer_time}\n")
    rows = [analyse(rec) for rec in collided_trials(path, names)]
    cols = ["controller", "index", "obstacle", "obstacle_speed", "t", "clearance", "error_to_path",
            "correction_norm", "command_norm", "command_saturated_for_s", "active_obstacles",
            "cbf_active", "cbf_fallback_steps"]
    info = provenance.collect("benchmarks.studies.collisions", argv)
    summ = summary(path)
    if args.layer_time:
        firsts: dict[tuple, list] = {}
        for rec in avoidance_records(path):
            if rec["index"] < args.layer_time:
                firsts.setdefault((rec["controller"], rec["params_hash"]), []).append(rec)
        for s in summ:
            ts = [layer_time(r) for r in firsts.get((s["controller"], s["params_hash"]), [])]
            if ts:
                for k in ("controller_ms", "apf_ms", "cbf_ms"):
                    s[k] = float(np.mean([t[k] for t in ts]))
                s["timed_trials"] = len(ts)
    scols = ["controller", "params_hash", "trials", "collisions", "violation_pct", "e_rms", "dmin",
             "compute_ms_mean"] + (["controller_ms", "apf_ms", "cbf_ms", "timed_trials"]
                                   if args.layer_time else [])

    def fmt(r, c):
        v = r.get(c, "")
        if isinstance(v, float):
            return f"{v:.4f}" if "ms" in c else f"{v:.3f}"
        return str(v)

    L = ["# Avoidance rows and collided trials of the Table 5 run", "",
         f"Command: `{info['command']}` (git {provenance.git_label(info['git'])}) on "
         f"`{path}`.", "",
         "## Avoidance rows", "",
         "Per row (controller, parameter hash) of the run: trials, collisions (clearance < 0), "
         "safety violation (d_min < d_safe) [%], mean e_RMS [m], mean d_min [m], the "
         "controller's mean time per call [ms] from the records"
         + ("; then, re-simulated over the first trials (timed_trials), the whole controller "
            "call, the APF layer's step and the CBF filter per call [ms], timed inside the same "
            "calls (load-dependent: compare within a row)." if args.layer_time else "."), "",
         "| " + " | ".join(scols) + " |", "|" + "---|" * len(scols)]
    for r in summ:
        L.append("| " + " | ".join(fmt(r, c) for c in scols) + " |")
    L += ["", "## Collided trials", "",
          "Clearance: centre distance minus both radii [m], at its minimum; error: to "
         "the nominal path [m]; correction: |delta| of the avoidance layer [m]; command: its "
         "velocity command [m/s] (saturation v_max), and for how long it had been saturated "
         "before the collision [s].", "",
         "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        L.append("| " + " | ".join(
            f"{r[c]:.2f}" if isinstance(r.get(c), float) else str(r.get(c, "")) for c in cols) + " |")
    if not rows:
        L.append("\nNo trial collided.")
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "collisions.md").write_text("\n".join(L) + "\n")
    provenance.write_json(dest / "collisions.json",
                          {**provenance.finish(info), "summary": summ, "rows": rows})
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main())
