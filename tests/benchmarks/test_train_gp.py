"""benchmarks.training.train_gp (deterministic training, outputs, arguments) and gpmpc_compare."""

import json
import math

import numpy as np
import pytest

from benchmarks.studies import gpmpc_compare
from benchmarks.training import train_gp
from benchmarks.training.train_gp import Collector, TrainConfig


def tiny(variant="set-a"):
    return TrainConfig(
        variant=variant, n_active=10, n_hyper=30, n_restarts_optimizer=0,
        collectors=(Collector(controller="ctpd", params={"period_steps": 10}, trials=2,
                              valid_trials=1, duration=15.0),),
    )


def test_training_is_deterministic_and_writes_its_outputs(tmp_path):
    cfg = tiny()
    s1 = train_gp.train(cfg, out=tmp_path / "a", model_dir=tmp_path / "ma", log=lambda *_: None)
    s2 = train_gp.train(cfg, out=tmp_path / "b", model_dir=tmp_path / "mb", log=lambda *_: None)
    za = np.load(tmp_path / "ma" / "gp_residual_set_a.npz")
    zb = np.load(tmp_path / "mb" / "gp_residual_set_a.npz")
    assert sorted(za.files) == sorted(zb.files)
    for k in za.files:
        np.testing.assert_array_equal(za[k], zb[k])
    assert s1["model"]["sha256"] == s2["model"]["sha256"]
    for f in ("prediction_error.md", "prediction_error.csv", "residual.png", "config.json"):
        assert (tmp_path / "a" / f).is_file()
    meta = json.loads((tmp_path / "ma" / "gp_residual_set_a.json").read_text())
    prov = meta["provenance"]
    assert prov["train_seed"] == 3003 and prov["variant"] == "set-a" and prov["h"] == 0.1
    assert prov["scenario_overrides"]["plant"]["Y_r"] == -7.25
    cfgj = json.loads((tmp_path / "a" / "config.json").read_text())
    assert cfgj["config"]["n_active"] == 10 and cfgj["provenance"]["git"]["revision"]
    # The Set A sway mismatch is learnable even from two short runs.
    row = next(r for r in s1["rows"] if r["channel"] == "res_v")
    assert row["true_gp"] < row["true_nominal"]


def test_excitation_is_seeded_by_the_trial():
    import controllers
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    sc = train_gp.scenario_for("table5", 3.0)
    ex = train_gp.Excitation(controllers.make("ctpd", VesselModel(), sc.dt, period_steps=10),
                             sc.dt, (0.5, 0.5, 0.2), 1.0)
    a, b = simulate(sc, ex, 5, index=0), simulate(sc, ex, 5, index=0)
    c = simulate(sc, ex, 5, index=1)
    np.testing.assert_array_equal(a.tau_cmd, b.tau_cmd)
    assert not np.allclose(a.tau_cmd[:10], c.tau_cmd[:10])


def test_bad_arguments_exit_2(capsys):
    assert train_gp.main(["--variant", "nope"]) == 2
    assert train_gp.main(["--n-active", "0"]) == 2
    assert "--n-active must be in [1, 2000]" in capsys.readouterr().err
    assert gpmpc_compare.main(["--variant", "table5", "--oracle"]) == 2
    assert "--oracle needs --variant set-a" in capsys.readouterr().err
    assert gpmpc_compare.main(["--trials", "0"]) == 2
    with pytest.raises(ValueError, match="variant must be one of table5, set-a"):
        train_gp.scenario_overrides("set-b")


def test_compare_runs_paired_trials(tmp_path):
    rc = gpmpc_compare.main(["--variant", "set-a", "--trials", "1", "--duration", "2",
                             "--oracle", "--out", str(tmp_path)])
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert set(s) == {"nmpc", "gpmpc", "oracle"}
    # Every controller ran the paired trial (the time ratio is reported, not asserted).
    assert all(s[name]["failed"] == 0 for name in ("nmpc", "gpmpc", "oracle"))
    assert math.isfinite(s["gpmpc"]["time_ratio_mean"])
    assert (tmp_path / "trials.jsonl").read_text().count("\n") == 3
