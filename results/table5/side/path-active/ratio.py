"""APTSMC-side's e_RMS ratio on TUNE_SEED trials 40-199 of the realistic condition.

    python results/table5/side/path-active/ratio.py

The runs in this folder on those trials ran the side row alone; the plain aptsmc-apf row's
per-trial e_RMS on the same trials comes from the two runs of
results/table5/cbf/tune-fourth-pass/ (trials 0-99 and 100-199; the plain row is unchanged since).
Prints, per run, the side row's collisions, violation rate and mean e_RMS, the plain row's mean
e_RMS on the same trials and the ratio.
"""

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
CBF = HERE.parents[1] / "cbf" / "tune-fourth-pass"


def _rows(path: Path) -> tuple[list[int], dict]:
    cfg = json.loads(path.read_text())
    return cfg["seed"]["indices"], {r["row"]: r for r in cfg["rows"]}


def main() -> None:
    plain = {}
    for run in ("tune0-99", "tune100-199"):
        idx, rows = _rows(CBF / run / "config.json")
        plain.update(zip(idx, rows["aptsmc-apf"]["per_trial"]["e_rms"]))
    for run in ("realistic-aptsmc-defaults-40-199", "realistic-aptsmc-r1.0-40-199"):
        idx, rows = _rows(HERE / run / "config.json")
        r = rows["aptsmc-apf-side"]
        side = sum(r["per_trial"]["e_rms"]) / len(idx)
        ref = sum(plain[i] for i in idx) / len(idx)
        print(f"{run}: {r['collisions']} collisions, {r['violation_pct']:.0f} % violations, "
              f"e_RMS {side:.3f} m, plain {ref:.3f} m, ratio {side / ref:.3f}")


if __name__ == "__main__":
    main()
