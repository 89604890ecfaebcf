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
