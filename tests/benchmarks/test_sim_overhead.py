"""benchmarks.studies.sim_overhead: argument errors and the written record (no timing asserted)."""

import json

import pytest

from benchmarks.studies import sim_overhead


@pytest.mark.parametrize("argv, word", [(["--rates", "7"], "7 Hz"), (["--rates", "x"], "numbers"),
                                        (["--repeats", "0"], "repeats")])
def test_bad_arguments_exit_2_with_one_line(argv, word, capsys):
    with pytest.raises(SystemExit) as e:
        sim_overhead.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert word in err and "\n" not in err


def test_writes_table_and_config(tmp_path):
    assert sim_overhead.main(["--rates", "20", "--repeats", "1", "--out", str(tmp_path)]) == 0
    cfg = json.loads((tmp_path / "config.json").read_text())
    (row,) = cfg["measured"]
    assert row["period_steps"] == 5 and row["calls"] == 2400
    assert row["overhead_s_median"] == pytest.approx(row["wall_s"][0] - row["inside_step_s"][0])
    assert cfg["command"].startswith("python -m benchmarks.studies.sim_overhead")
    assert "| 20 | 2400 |" in (tmp_path / "README.md").read_text()


@pytest.mark.parametrize("argv, word", [(["--rows", "nosuch"], "unknown controller"),
                                        (["--rows", "ctpd", "--trials", "0"], "--trials"),
                                        (["--rows", "ctpd", "--baseline", "/nonexistent"],
                                         "not a checkout")])
def test_bad_row_arguments_exit_2_with_one_line(argv, word, capsys):
    with pytest.raises(SystemExit) as e:
        sim_overhead.main(["--rates", "20", "--repeats", "1", *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert word in err and "\n" not in err


def test_rows_are_timed_per_trial_and_written(tmp_path):
    assert sim_overhead.main(["--rates", "20", "--repeats", "1", "--rows", "ctpd", "--trials", "2",
                              "--out", str(tmp_path)]) == 0
    cfg = json.loads((tmp_path / "config.json").read_text())
    row = cfg["rows"]["timed"]["this"]["ctpd"]
    assert row["status"] == ["ok", "ok"] and len(row["cpu_s"]) == len(row["wall_s"]) == 2
    assert cfg["rows"]["baseline"] is None
    assert "| ctpd |" in (tmp_path / "README.md").read_text()
