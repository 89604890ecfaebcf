"""benchmarks.studies.collisions: which records it picks, and its argument error."""

import json

import pytest

from benchmarks.studies import collisions


def test_collided_trials_picks_ok_records_with_a_collision(tmp_path):
    recs = [{"controller": "a", "status": "ok", "metrics": {"collision": 1.0}},
            {"controller": "a", "status": "ok", "metrics": {"collision": 0.0}},
            {"controller": "b", "status": "failed: x", "metrics": {"collision": 1.0}},
            {"controller": "b", "status": "ok", "metrics": {"collision": 1.0}}]
    p = tmp_path / "trials.jsonl"
    p.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    assert [r["controller"] for r in collisions.collided_trials(p)] == ["a", "b"]
    assert [r["controller"] for r in collisions.collided_trials(p, {"b"})] == ["b"]


def test_missing_folder_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        collisions.main(["--dir", str(tmp_path / "none")])
    assert e.value.code == 2 and "no trials.jsonl" in capsys.readouterr().err


def test_summary_counts_avoidance_rows_only(tmp_path):
    def rec(name, coll, viol, e, h="h1"):
        return {"controller": name, "params_hash": h, "status": "ok",
                "metrics": {"collision": coll, "violation": viol, "e_rms": e, "dmin": 0.5,
                            "compute_ms_mean": 0.05}}

    recs = [rec("aptsmc-apf", 1.0, 1.0, 1.0), rec("aptsmc-apf", 0.0, 0.0, 2.0),
            rec("aptsmc-cbf", 0.0, 0.0, 1.5), rec("nmpc", 1.0, 1.0, 0.3),
            {"controller": "asmc-cbf", "params_hash": "h", "status": "failed: x", "metrics": {}}]
    p = tmp_path / "trials.jsonl"
    p.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    rows = {r["controller"]: r for r in collisions.summary(p)}
    assert set(rows) == {"aptsmc-apf", "aptsmc-cbf"}
    a = rows["aptsmc-apf"]
    assert (a["trials"], a["collisions"], a["violation_pct"], a["e_rms"]) == (2, 1, 50.0, 1.5)


def test_apf_params_found_inside_a_cbf_wrapper():
    assert collisions._apf_params({"tracker": {"tracker": {}, "apf": {"v_max": 0.2}}, "cbf": {}}) \
        == {"v_max": 0.2}
    assert collisions._apf_params({"tracker": {"k": 1}}) is None


def test_companions_and_superseded_parameters_are_left_out(tmp_path):
    """Obstacle-free companion records (no d_min) never enter the avoidance rows, and with a
    config.json beside the records only its rows' parameter hashes do."""
    def rec(h, dmin, coll=0.0):
        return {"controller": "asmc-cbf", "params_hash": h, "status": "ok", "index": 0,
                "metrics": {"collision": coll, "violation": 0.0, "e_rms": 1.0, "dmin": dmin,
                            "compute_ms_mean": 0.05}}

    p = tmp_path / "trials.jsonl"
    recs = [rec("new", 0.6), rec("new", None), rec("old", 0.2, coll=1.0)]
    p.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    assert {r["params_hash"] for r in collisions.summary(p)} == {"new", "old"}
    assert collisions.summary(p)[0]["trials"] == 1           # the companion is left out
    (tmp_path / "config.json").write_text(json.dumps({"controllers": [{"params_hash": "new"}]}))
    rows = collisions.summary(p)
    assert [(r["params_hash"], r["trials"], r["dmin"]) for r in rows] == [("new", 1, 0.6)]
    assert collisions.collided_trials(p) == []
