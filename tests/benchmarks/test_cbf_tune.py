"""The TUNE_SEED study of the avoidance rows (benchmarks.studies.cbf_tune): its trial range."""

import json

import pytest

from benchmarks.harness import seeds
from benchmarks.studies import cbf_tune


@pytest.mark.parametrize("argv, word", [(["--trials", "0"], "--trials"),
                                        (["--trials", "201"], "--trials"),
                                        (["--first", "-1"], "--first"),
                                        (["--cbf", "[1]"], "--cbf"),
                                        (["--apf", "{"], "--apf"),
                                        (["--front-apf", "3"], "--front-apf"),
                                        (["--scenario", "nowhere-v1"], "nowhere-v1")])
def test_bad_arguments_exit_2_with_one_line(argv, word, capsys):
    with pytest.raises(SystemExit) as exc:
        cbf_tune.main(argv + ["--side-trackers", ""])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert word in err and "\n" not in err


def test_first_selects_the_tune_trials(tmp_path):
    # One trial, index 150, of the plain ASMC-APF row and its CBF row: the study records the
    # indices it ran, and its CBF row on that trial is the registered controller's closed loop.
    out = tmp_path / "run"
    cbf_tune.main(["--trackers", "asmc", "--side-trackers", "", "--trials", "1",
                   "--first", "150", "--out", str(out)])
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["seed"]["indices"] == [150]
    import controllers
    from usvopt import scenarios
    from usvopt.metrics import evaluate
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = scenarios.make("sports-boundary-v1")
    ref = evaluate(simulate(sc, controllers.make("asmc-cbf", VesselModel(), sc.dt),
                            seed=seeds.TUNE_SEED, index=150), sc)
    row = {r["row"]: r for r in cfg["rows"]}["asmc-cbf"]
    assert row["per_trial"]["e_rms"] == [ref["e_rms"]]


def test_scenario_runs_the_rows_with_that_conditions_tuned_defaults(tmp_path):
    # In the article's condition a row is the Table 5 row of that condition: its tracker gets
    # the condition's tuned defaults (benchmarks.harness.rows.tuned_params), not the realistic
    # ones, and the study records the scenario it ran.
    from benchmarks.harness.rows import tuned_params
    import controllers
    from usvopt import scenarios
    from usvopt.metrics import evaluate
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    art = "sports-boundary-article-v1"
    out = tmp_path / "run"
    cbf_tune.main(["--trackers", "asmc", "--side-trackers", "", "--trials", "1",
                   "--scenario", art, "--out", str(out)])
    cfg = json.loads((out / "config.json").read_text())
    sc = scenarios.make(art)
    assert cfg["scenario"] == {"id": art, "fingerprint": sc.fingerprint()}
    kw = tuned_params("asmc-cbf", art)
    assert kw and kw["tracker"]["tracker"] != controllers.make("asmc", VesselModel(),
                                                               sc.dt).get_params()
    ref = evaluate(simulate(sc, controllers.make("asmc-cbf", VesselModel(), sc.dt, **kw),
                            seed=seeds.TUNE_SEED, index=0), sc)
    row = {r["row"]: r for r in cfg["rows"]}["asmc-cbf"]
    assert row["per_trial"]["e_rms"] == [ref["e_rms"]]
