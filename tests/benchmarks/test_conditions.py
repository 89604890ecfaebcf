"""Issue 17 machinery: the conditions grid (cells, pairing, main effects, the command), the
Table 5 companion runs and tracking columns, the per-scenario output folders."""

import csv
import json
import math

import numpy as np
import pytest

from benchmarks import conditions, table5
from benchmarks.harness import RunPlan, TRIALS_FILE, load_records, summarize_tracking
from benchmarks.harness.runner import make_task, prepare, run_trial
from usvopt import scenarios

PD = "tests.benchmarks.test_table5:PlainPD"


# ---------------------------------------------------------------------- cells
def test_cells_are_the_eight_combinations():
    cs = conditions.cells()
    assert len(cs) == 8 and len({c.name for c in cs}) == 8
    assert {tuple(on for _f, on in c.levels) for c in cs} == {
        (a, b, c) for a in (True, False) for b in (True, False) for c in (True, False)}
    assert cs[0].overrides == {}  # all on: the scenario as registered
    assert cs[-1].overrides == {"noise": None, "saturation": False, "uncertainty": None}
    assert cs[0].name == "noise+ saturation+ plant+"


def test_cell_scenarios_turn_off_exactly_their_factors():
    base = RunPlan(scenario_id="sports-boundary-v1", seed=0, trials=3)
    ref = scenarios.make("sports-boundary-v1")
    fps = set()
    for c, cp in conditions.cell_plans(base):
        sc = cp.scenario()
        fps.add(sc.fingerprint())
        assert (sc.noise is not None) == c.on("noise")
        assert sc.saturation == c.on("saturation")
        assert (sc.uncertainty is not None) == c.on("plant")
        assert sc.obstacles == ref.obstacles and sc.disturbance == ref.disturbance
        assert (cp.seed, cp.trials, cp.scenario_id) == (0, 3, "sports-boundary-v1")
    assert len(fps) == 8
    assert conditions.cell_plans(base)[0][1].scenario().fingerprint() == ref.fingerprint()


def test_cells_keep_quick_overrides():
    base = RunPlan(scenario_id="sports-boundary-v1", overrides={"duration": 30.0}, trials=1)
    for _c, cp in conditions.cell_plans(base):
        assert cp.scenario().duration == 30.0


@pytest.mark.parametrize("index", [0, 3, 29])
def test_grid_trials_are_paired(index):
    base = RunPlan(scenario_id="sports-boundary-v1", seed=0, trials=30)
    draws = [(c, cp.scenario().draw(0, index)) for c, cp in conditions.cell_plans(base)]
    _c0, t0 = draws[0]
    for c, t in draws[1:]:
        np.testing.assert_array_equal(t.x0, t0.x0)        # initial error
        np.testing.assert_array_equal(t.W, t0.W)          # disturbance draw
        np.testing.assert_array_equal(t.obstacles.p, t0.obstacles.p)
        assert t.controller_seed == t0.controller_seed
        if c.on("noise"):
            np.testing.assert_array_equal(t.noise, t0.noise)
        else:
            assert not np.any(t.noise)
        if c.on("plant"):
            assert t.plant_params == t0.plant_params
        else:
            assert t.plant_params == scenarios.make("sports-boundary-v1").plant


def test_main_effects_known_answer():
    # value = 1 * noise + 10 * saturation + 0 * plant + 5: effects 1, 10, 0.
    vals = {c.name: 5 + 1 * c.on("noise") + 10 * c.on("saturation") for c in conditions.cells()}
    e = conditions.main_effects(vals)
    assert e == pytest.approx({"noise": 1.0, "saturation": 10.0, "plant": 0.0})
    # Undefined where one half has no finite value.
    vals = {c.name: (math.nan if not c.on("plant") else 1.0) for c in conditions.cells()}
    assert math.isnan(conditions.main_effects(vals)["plant"])


# ---------------------------------------------------------------------- the command
@pytest.mark.parametrize("args,message", [
    (["--controllers", "nope"], "unknown"),
    (["--controllers", "asmc-apf,asmc-apf"], "listed twice"),
    (["--trials", "0"], "must be >= 1"),
    (["--params", "ctpd={}"], "not in --controllers"),
    (["--scenario", "sports-boundary-article-v1"], "noise, saturation off already"),
])
def test_conditions_bad_arguments_exit_2(args, message, tmp_path, capsys):
    assert conditions.main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_conditions_tiny_run(tmp_path):
    out = tmp_path / "cond"
    assert conditions.main(["--controllers", PD, "--quick", "--trials", "1", "--jobs", "1",
                            "--out", str(out)]) == 0
    recs = load_records(out / TRIALS_FILE)
    assert len(recs) == 8 and len({k[3] for k in recs}) == 8  # one record per cell
    e_max = {r["metrics"]["e_max"] for r in recs.values()}
    assert len(e_max) > 1  # the cells differ in outcome
    rows = list(csv.DictReader(open(out / "conditions.csv")))
    assert [r["cell"] for r in rows] == [c.name for c in conditions.cells()]
    assert tuple(rows[0]) == conditions.CSV_COLUMNS
    eff = list(csv.DictReader(open(out / "main_effects.csv")))
    assert {r["metric"] for r in eff} == {m[0] for m in conditions.METRICS}
    cfg = json.loads((out / "config.json").read_text())
    assert [c["cell"] for c in cfg["cells"]] == [c.name for c in conditions.cells()]
    assert (out / "conditions.png").stat().st_size > 0
    assert "## Main effects" in (out / "conditions.md").read_text()
    # A rerun resumes: nothing new.
    assert conditions.main(["--controllers", PD, "--quick", "--trials", "1", "--jobs", "1",
                            "--out", str(out)]) == 0
    assert len(load_records(out / TRIALS_FILE)) == 8


# ---------------------------------------------------------------------- Table 5 machinery
def test_table5_default_out_per_scenario():
    assert table5.default_out("sports-boundary-v1") == "results/table5"
    assert table5.default_out("sports-boundary-article-v1") == "results/table5-article"
    assert table5.default_out("wave-v1") == "results/table5"
    links = " ".join(table5.condition_links("sports-boundary-article-v1"))
    assert "../table5/table5.md" in links
    assert "../table5-article/table5.md" in " ".join(table5.condition_links("sports-boundary-v1"))
    assert table5.condition_links("wave-v1") == []


def test_companion_plan_is_the_obstacle_free_draw():
    plan = RunPlan(scenario_id="sports-boundary-v1", overrides={"duration": 30.0}, seed=0,
                   trials=2, companion=True)
    cp = plan.companion_plan()
    assert cp.companion is False and cp.trials == 2 and cp.seed == 0
    assert cp.overrides == {"duration": 30.0, "obstacles": None}
    free, t = scenarios.companion_trial(plan.scenario(), 0, 1)
    assert cp.scenario().fingerprint() == free.fingerprint()
    np.testing.assert_array_equal(cp.scenario().draw(0, 1).W, t.W)


def test_run_trial_records_free_metrics_only_on_the_companion():
    plan = RunPlan(scenario_id="sports-boundary-v1", overrides={"duration": 3.0}, trials=1)
    spec = prepare(PD, dt=0.01)
    rec = run_trial(make_task(spec, plan, 0))
    assert rec["status"] == "ok"
    assert {"e_rms_track", "sat_pct"} <= set(rec["metrics"])
    assert "ts_free" not in rec["metrics"]
    free = run_trial(make_task(spec, plan.companion_plan(), 0))
    assert free["status"] == "ok" and free["fingerprint"] != rec["fingerprint"]
    assert free["metrics"]["e_rms_free"] == pytest.approx(free["metrics"]["e_rms"])
    assert "ts_free" in free["metrics"] and "settled_free" in free["metrics"]


def _rec(status="ok", **m):
    return {"status": status, "metrics": m}


def test_summarize_tracking_definitions():
    recs = [_rec(e_rms_track=0.1, sat_pct=10.0), _rec(e_rms_track=0.3, sat_pct=30.0),
            _rec("failed: x", e_rms_track=9.0, sat_pct=90.0), None]
    comp = [_rec(ts_free=2.0, settled_free=1.0, e_rms_free=0.2),
            _rec(ts_free=math.nan, settled_free=0.0, e_rms_free=0.4),
            _rec(ts_free=4.0, settled_free=1.0, e_rms_free=0.6), None]
    st = summarize_tracking(recs, comp)
    assert st["e_rms_track_mean"] == pytest.approx(0.2)
    assert st["e_rms_track_std"] == pytest.approx(np.std([0.1, 0.3], ddof=1))
    assert st["sat_pct"] == pytest.approx(20.0)
    assert st["ts_free_mean"] == pytest.approx(3.0) and st["n_settled_free"] == 2
    assert st["e_rms_free_mean"] == pytest.approx(0.4) and st["n_companion"] == 3
    none = summarize_tracking(recs)
    assert none["n_companion"] == 0 and math.isnan(none["ts_free_mean"])


def test_table5_companion_columns(tmp_path):
    out = tmp_path / "t5"
    assert table5.main(["--controllers", PD, "--quick", "--trials", "1", "--jobs", "1",
                        "--companion", "--scenario", "sports-boundary-article-v1",
                        "--out", str(out)]) == 0
    recs = list(load_records(out / TRIALS_FILE).values())
    assert len(recs) == 2 and len({r["fingerprint"] for r in recs}) == 2
    row = next(csv.DictReader(open(out / "table5.csv")))
    assert tuple(row) == table5.CSV_COLUMNS
    assert row["n_companion"] == "1" and row["sat_pct"] == "0"
    assert row["e_rms_free_mean"] != "nan"
    md = (out / "table5.md").read_text()
    assert "## Tracking versus avoidance" in md and "../table5/table5.md" in md
    assert json.loads((out / "config.json").read_text())["companion"] is True


def test_a_second_grid_run_on_the_same_out_exits_2(tmp_path, capsys):
    # The grid takes the same out-dir lock as Table 5: two runs never both do every trial.
    from benchmarks import conditions
    from benchmarks.harness.records import OutDirLock

    (tmp_path / "config.json").write_text("{}\n")
    with OutDirLock(tmp_path):
        assert conditions.main(["--controllers", "ctpd", "--quick", "--trials", "1",
                                "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "in use by another run" in err
    assert (tmp_path / "config.json").read_text() == "{}\n"
