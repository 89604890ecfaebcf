"""Why Table 5 trials collided: ``python -m benchmarks.studies.collisions``.

Reads ``DIR/trials.jsonl`` of a Table 5 run, takes every trial whose clearance went below
zero (centre distance below the sum of radii; metric ``collision``), re-simulates it with the
recorded controller parameters (the run's trials are deterministic, so this is the same
trial), and reports per collision: the obstacle, its speed, the time, the USV's error to
the nominal path, and the avoidance layer's state at that moment (correction norm, velocity
command against its saturation ``v_max``, active obstacles) plus how long the command had
been saturated. Writes ``DIR/collisions.md`` and ``DIR/collisions.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from benchmarks.harness import provenance

__all__ = ["main", "build_parser", "collided_trials"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.studies.collisions",
                                description=__doc__.split("\n")[0])
    p.add_argument("--dir", default="results/table5", help="a Table 5 output folder")
    p.add_argument("--controllers", default=None,
                   help="comma-separated names (default: every controller with a collision)")
    return p


def collided_trials(path: Path, names: set[str] | None = None) -> list[dict]:
    """The ``ok`` records of ``trials.jsonl`` whose ``collision`` metric is set."""
    out = []
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        if rec["status"] != "ok" or not rec["metrics"].get("collision"):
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
        v_max = float(rec["params"]["apf"]["v_max"])
        sat = tel["apf_cmd_norm"][: kc + 1] >= v_max * (1 - 1e-6)
        run = 0
        while run <= kc and sat[kc - run]:
            run += 1
        row.update({"correction_norm": float(tel["apf_corr_norm"][kc]),
                    "command_norm": float(tel["apf_cmd_norm"][kc]), "v_max": v_max,
                    "command_saturated_for_s": float(run * (r.t_ctrl[1] - r.t_ctrl[0])),
                    "active_obstacles": int(tel["apf_n_active"][kc])})
    return row


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    out = Path(args.dir)
    path = out / "trials.jsonl"
    if not path.is_file():
        parser.exit(2, f"collisions: no trials.jsonl in {out}\n")
    names = None if args.controllers is None else {n.strip() for n in args.controllers.split(",")}
    rows = [analyse(rec) for rec in collided_trials(path, names)]
    cols = ["controller", "index", "obstacle", "obstacle_speed", "t", "clearance", "error_to_path",
            "correction_norm", "command_norm", "command_saturated_for_s", "active_obstacles"]
    info = provenance.collect("benchmarks.studies.collisions", argv)
    L = ["# Collided trials of the Table 5 run, re-simulated", "",
         f"Command: `{info['command']}` (git {provenance.git_label(info['git'])}) on "
         f"`{path}`. Clearance: centre distance minus both radii [m], at its minimum; error: to "
         "the nominal path [m]; correction: |delta| of the avoidance layer [m]; command: its "
         "velocity command [m/s] (saturation v_max), and for how long it had been saturated "
         "before the collision [s].", "",
         "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        L.append("| " + " | ".join(
            f"{r[c]:.2f}" if isinstance(r.get(c), float) else str(r.get(c, "")) for c in cols) + " |")
    if not rows:
        L.append("\nNo trial collided.")
    (out / "collisions.md").write_text("\n".join(L) + "\n")
    provenance.write_json(out / "collisions.json", {**provenance.finish(info), "rows": rows})
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main())
