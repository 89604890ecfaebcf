"""Re-key the realistic-condition CBF records for ``CBFParams.box`` (issue 18, fourth pass).

    PYTHONPATH=. python results/table5/cbf/migrate_box.py

``CBFParams`` gained the field ``box`` (default ``"plant"``), which changes the filter only
where the plant has no force limit (``usvopt/cbf.py``, "Unlimited plant"). In
``sports-boundary-v1`` every limit is finite: the filter's arithmetic is the same, operation
for operation, as that of the code that produced the committed ``*-cbf`` records. So instead
of rerunning them (400 trials and their companions), this adds ``"box": "plant"`` to the
parameters of every record and of ``config.json``'s entry of the four rows, recomputes the
parameter hash, and checks that it is the hash the registered controller has now.
``tests/benchmarks/test_reproduce_records.py`` then reruns two trials of each row and
compares them with the records bit for bit. Records already re-keyed are left alone.
"""

import json
from pathlib import Path

from benchmarks.harness import params_hash
from benchmarks.harness.provenance import write_json
from benchmarks.harness.runner import prepare
from usvopt import scenarios

ROWS = ("asmc-cbf", "nftsmc-cbf", "fsmc-cbf", "aptsmc-cbf")
HERE = Path(__file__).resolve().parents[1]


def rekey(params: dict) -> dict:
    cbf = dict(params["cbf"])
    cbf.setdefault("box", "plant")
    return {**params, "cbf": cbf}


def main():
    dt = scenarios.make("sports-boundary-v1").dt
    new_hash = {n: prepare(n, {}, dt=dt).hash for n in ROWS}
    cfg_path = HERE / "config.json"
    cfg = json.loads(cfg_path.read_text())
    old_hash = {}
    for entry in cfg["controllers"]:
        if entry["name"] in ROWS and "box" not in entry["params"]["cbf"]:
            old_hash[entry["name"]] = entry["params_hash"]
            entry["params"] = rekey(entry["params"])
            entry["params_hash"] = params_hash(entry["params"])
            if entry["params_hash"] != new_hash[entry["name"]]:
                raise SystemExit(f"migrate_box: {entry['name']}: re-keyed hash "
                                 f"{entry['params_hash']} is not the registered {new_hash[entry['name']]}")
    lines, changed = [], 0
    path = HERE / "trials.jsonl"
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        if rec.get("controller") in old_hash and rec["params_hash"] == old_hash[rec["controller"]]:
            rec["params"] = rekey(rec["params"])
            rec["params_hash"] = params_hash(rec["params"])
            assert rec["params_hash"] == new_hash[rec["controller"]]
            line = json.dumps(rec)
            changed += 1
        lines.append(line)
    path.write_text("\n".join(lines) + "\n")
    write_json(cfg_path, cfg)
    print(f"migrate_box: {changed} records of {sorted(old_hash)} re-keyed")


if __name__ == "__main__":
    main()
