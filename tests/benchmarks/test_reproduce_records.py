"""The committed Table 5 and Table 4 records are reproduced bit for bit by today's code.

Trials 0 and 1 of every Table 5 row (``results/table5/``, and ``results/table5-article/``
in the slow run) and of Table 4 points (``results/table4/``) are rerun through the harness's
own trial function (:func:`benchmarks.harness.runner.run_trial`, with the task
:func:`make_task` builds from the committed run's controller parameters, scenario and seed)
and compared field by field with the committed record. The controller's parameter hash and
the scenario's fingerprint are checked first: a change there would silently start a new set
of records instead of resuming.

Bit for bit holds only on a machine whose floating point gives the recording machine's last
bits: the same code builds the scenario's obstacle positions, and integrates every closed loop,
with last-bit differences on another host (another CPU's libm/NumPy code paths). The scenario
definition is the witness: it equals the committed ``config.json`` definition bit for bit
exactly when this machine reproduces those bits (the fingerprint no longer is: it rounds floats
so that a definition keeps its identity across hosts). There every field is compared exactly;
fields added to the records after the committed run (newer metrics) are not in the committed
record and are not compared, while a field the committed record has must be reproduced. On
another host the parameter hash, the scenario definition (to its last bits) and the identity
fields (status, steps and parameters included) must still be equal; the closed-loop numbers
are then not comparable bit for bit (a last-bit difference grows along a switching closed
loop, to percent level in d_min over 120 s), and the test is skipped with the reason.

The sliding-mode, CBF, RL and NMPC-RTI rows and two Table 4 points run in the default suite;
the IPOPT rows (nmpc, gpmpc), the passing-side rows and the other Table 4 points are ``slow``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.harness import RunPlan, make_task, prepare, record_key, run_trial

ROOT = Path(__file__).resolve().parents[2]
INDICES = (0, 1)

#: Fields that legitimately differ between two runs of the same trial, as dotted paths into a
#: record: wall-clock timings (the controller's time per call and the solver's own timer in
#: the telemetry, the trial's wall time) depend on the machine and its load; ``git`` and ``cpu``
#: say which code revision and machine produced the record; ``build_s``, ``build`` and
#: ``telemetry.compiled`` say how the solver ran (compiled C or CasADi's VM: the suite runs the
#: VM, tests/controllers/test_compile_cache.py shows both give the same closed loop bit for
#: bit) and how long its build took. Every other field, metrics, telemetry, status and identity
#: included, must be equal bit for bit.
EXCLUDED = (
    "metrics.compute_ms_mean", "metrics.compute_ms_p95", "metrics.compute_ms_max",
    "telemetry.solve_ms", "wall_s", "git", "cpu", "build_s", "build", "telemetry.compiled",
)

#: Fields that must be equal on any machine: what a trial is, and how it ended.
IDENTITY = ("controller", "params_hash", "scenario", "scenario_version", "seed", "index",
            "status", "steps", "period_steps", "control_period", "t_end", "params")
#: Table 5 rows whose two trials take tens of seconds (IPOPT every step) or several (the
#: passing-side layer steps in Python).
SLOW_ROWS = ("nmpc", "gpmpc", "asmc-apf-side", "nftsmc-apf-side", "fsmc-apf-side",
             "aptsmc-apf-side", "rl-apf-side")
#: Table 4 points in the default suite (the nominal is Table 5's aptsmc-apf row): the lowest T1
#: and the highest gamma of the article's sweeps.
QUICK_POINTS = (("T1", 0), ("gamma", -1))


def _committed(study: str) -> tuple[dict, dict]:
    cfg = json.loads((ROOT / "results" / study / "config.json").read_text())
    recs = {}
    with open(ROOT / "results" / study / "trials.jsonl", encoding="utf-8") as fh:
        for line in fh:
            rec = json.loads(line)
            if rec["index"] in INDICES:
                recs.setdefault(record_key(rec), rec)
    return cfg, recs


def _strip(rec: dict) -> dict:
    out = json.loads(json.dumps(rec))
    for path in EXCLUDED:
        *parents, leaf = path.split(".")
        d = out
        for p in parents:
            d = d.get(p) or {}
        d.pop(leaf, None)
    return out


def _differences(new: dict, old: dict, prefix: str = "") -> list[str]:
    diffs = []
    for k in sorted(old):  # a field added since the committed run has nothing to compare with
        a, b = new.get(k, "<missing>"), old[k]
        if isinstance(a, dict) and isinstance(b, dict):
            diffs += _differences(a, b, f"{prefix}{k}.")
        elif a != b:
            diffs.append(f"{prefix}{k}: now {a!r}, committed {b!r}")
    return diffs


def _assert_same_definition(new, old, path: str = "definition") -> None:
    """Equal up to the last bits of its floats (see the module docstring)."""
    new = json.loads(json.dumps(new))
    if isinstance(old, dict):
        assert isinstance(new, dict) and set(new) == set(old), path
        for k in old:
            _assert_same_definition(new[k], old[k], f"{path}.{k}")
    elif isinstance(old, list):
        assert isinstance(new, list) and len(new) == len(old), path
        for j, (a, b) in enumerate(zip(new, old)):
            _assert_same_definition(a, b, f"{path}[{j}]")
    elif isinstance(old, float) and isinstance(new, (int, float)):
        assert new == pytest.approx(old, rel=1e-12, abs=1e-12), path
    else:
        assert new == old, path


def _entries(study: str) -> list:
    cfg, _ = _committed(study)
    return cfg["controllers"]


def _reproduce(study: str, entry: dict) -> None:
    cfg, recs = _committed(study)
    sc_cfg = cfg["scenario"]
    plan = RunPlan(scenario_id=sc_cfg["id"], overrides=sc_cfg["overrides"], seed=cfg["seed"],
                   trials=len(INDICES))
    sc = plan.scenario()
    same_bits = json.loads(json.dumps(sc.to_dict())) == sc_cfg["definition"]
    if not same_bits:
        # A changed definition (not only its last bits) would be a behaviour change: fail it.
        _assert_same_definition(sc.to_dict(), sc_cfg["definition"])
    spec = prepare(entry["name"], entry["params_given"], dt=sc.dt)
    assert spec.hash == entry["params_hash"], f"{entry['name']}: the parameter hash changed"
    notes = []
    for i in INDICES:
        task = make_task(spec, plan, i)
        key = (spec.name, spec.hash, plan.scenario_id, sc_cfg["fingerprint"], plan.seed, i)
        assert key in recs, f"no committed record {key}"
        new, old = _strip(run_trial(task)), _strip(recs[key])
        diffs = _differences(new, old)
        if same_bits:
            assert not diffs, f"{spec.label} trial {i} differs:\n" + "\n".join(diffs)
            continue
        for k in IDENTITY:
            assert new.get(k) == old.get(k), f"{spec.label} trial {i}: {k} {new.get(k)!r} != {old.get(k)!r}"
        first = next((d for d in diffs if d.startswith("metrics.")), diffs[0])
        notes.append(f"trial {i}: {len(diffs)} fields, e.g. {first}")
    if notes:
        pytest.skip(f"{spec.label}: identity reproduced, but this host's floating point differs "
                    f"from the recording host's (the scenario definition differs in its last "
                    f"bits), so fields differ in their last bits or more: " + "; ".join(notes))



def _table5_params():
    out = []
    for e in _entries("table5"):
        marks = [pytest.mark.slow] if e["name"] in SLOW_ROWS else []
        out.append(pytest.param(e, id=e["name"], marks=marks))
    return out


def _table5_article_params():
    # All slow: the default suite reproduces the same rows' code in the realistic condition.
    return [pytest.param(e, id=e["name"], marks=[pytest.mark.slow])
            for e in _entries("table5-article")]


def _table4_params():
    cfg, _ = _committed("table4")
    by_hash = {e["params_hash"]: e for e in cfg["controllers"]}
    quick = {sw["label"]: sw["points"][k]["params_hash"] for sw in cfg["sweeps"]
             for lab, k in QUICK_POINTS if sw["label"] == lab}
    out, seen = [], set()
    for sw in cfg["sweeps"]:
        for pt in sw["points"]:
            h = pt["params_hash"]
            if h in seen or pt["nominal"]:  # the nominal is Table 5's aptsmc-apf row
                continue
            seen.add(h)
            marks = [] if quick.get(sw["label"]) == h else [pytest.mark.slow]
            out.append(pytest.param(by_hash[h], id=f"{sw['label']}={pt['value']}", marks=marks))
    return out


@pytest.mark.parametrize("entry", _table5_params())
def test_table5_records_reproduce(entry):
    _reproduce("table5", entry)


@pytest.mark.parametrize("entry", _table5_article_params())
def test_table5_article_records_reproduce(entry):
    """The article's condition (``results/table5-article/``, no force limit in the plant)."""
    _reproduce("table5-article", entry)


@pytest.mark.parametrize("entry", _table4_params())
def test_table4_records_reproduce(entry):
    _reproduce("table4", entry)


def test_excluded_fields_exist_and_the_comparison_can_fail():
    """Each excluded field is in a committed record (no typo hides a field), and a changed
    metric is reported."""
    _, recs = _committed("table5")
    rec = next(r for r in recs.values() if r["controller"] == "nmpc")
    for path in EXCLUDED:
        d = rec
        for p in path.split("."):
            assert p in d, path
            d = d[p]
    changed = json.loads(json.dumps(rec))
    changed["metrics"]["e_rms"] += 1e-12
    changed["wall_s"] += 1.0
    assert _differences(_strip(changed), _strip(rec)) == [
        f"metrics.e_rms: now {changed['metrics']['e_rms']!r}, committed {rec['metrics']['e_rms']!r}"]
