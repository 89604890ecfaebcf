"""The oracle-residual NMPC study (benchmarks.studies.gp_oracle_closed_loop): its residual
against the simulator, its weights on the learner's basis, and the paired summary."""

import dataclasses
import json

import numpy as np
import pytest

from benchmarks.studies import gp_oracle_closed_loop as study
from benchmarks.studies.gp_oracle import disturbance_parts
from usvopt import scenarios
from usvopt.interface import Command
from usvopt.model import VesselModel
from usvopt.simulate import simulate

K = 10  # base steps per control period, as gpmpc's


class Constant:
    """A fixed force, one call per control period."""

    period_steps = K

    def __init__(self, tau):
        self.tau = np.asarray(tau, dtype=float)

    def reset(self, *, seed=None):
        pass

    def step(self, obs):
        return Command(self.tau, {})


@pytest.fixture(scope="module")
def case():
    sc = scenarios.make(study.SCENARIO, duration=2.0)
    trial = sc.draw(1001, 0)  # TUNE_SEED
    oracle = study.OracleResidual(sc, trial, VesselModel(), period_steps=K, n_sub=1,
                                  z_mean=np.zeros(6), z_scale=np.ones(6))
    return sc, trial, oracle


def test_oracle_residual_is_the_true_error_without_the_waves(case):
    """On the trial with its waves removed the simulator's one-step error of the nominal
    model is exactly the oracle's residual: what the oracle leaves out is the waves."""
    sc, trial, oracle = case
    waves = disturbance_parts(sc, trial)["JonswapWaves"]
    assert np.abs(waves).max() > 0  # the scenario has waves to leave out
    calm = dataclasses.replace(trial, W=trial.W - waves)
    tau = np.array([2.0, 0.3, 0.2])
    res = simulate(sc, Constant(tau), trial=calm)
    F = VesselModel().rk4_step(K * sc.dt, 1)
    h = K * sc.dt
    for s in (0, 50, 100):
        x = res.x[s]
        nom = np.asarray(F(x, tau, np.zeros(3), np.zeros(2))).ravel()[3:6]
        r_true = (res.x[s + K, 3:6] - nom) / h
        np.testing.assert_allclose(oracle.residual(x, tau, res.t[s]), r_true, rtol=0, atol=1e-10)
        # With the waves the true error differs: the oracle does not know them.
    res_w = simulate(sc, Constant(tau), trial=trial)
    x = res_w.x[50]
    nom = np.asarray(F(x, tau, np.zeros(3), np.zeros(2))).ravel()[3:6]
    assert np.abs((res_w.x[50 + K, 3:6] - nom) / h - oracle.residual(x, tau, 0.5)).max() > 1e-6


def test_weights_linearise_the_residual_on_the_learner_basis(case):
    """W phi(z) equals r at the linearisation point and matches its first derivatives."""
    from usvopt.gp_online import OnlineResidual

    sc, trial, _ = case
    mu, scale = np.array([0.2, 0.0, 0.0, 1.0, 0.0, 0.0]), np.array([0.1, 0.05, 0.1, 2.0, 1.0, 0.5])
    oracle = study.OracleResidual(sc, trial, VesselModel(), period_steps=K, n_sub=1,
                                  z_mean=mu, z_scale=scale)
    learner = OnlineResidual(z_mean=mu, z_scale=scale)
    x, tau = np.array([1.0, -2.0, 0.7, 0.3, 0.05, 0.02]), np.array([1.0, 0.2, 0.1])

    def model(xx, tt):
        z = np.r_[xx[3:6], tt, np.cos(xx[2]), np.sin(xx[2])]
        return learner.basis(z[None])[0] @ W.T

    W = oracle.coef(x, tau, 0.5)
    np.testing.assert_allclose(model(x, tau), oracle.residual(x, tau, 0.5), rtol=0, atol=1e-12)
    eps = 1e-5
    for j in (2, 3, 4, 5):
        dx = np.zeros(6)
        dx[j] = eps
        fd_model = (model(x + dx, tau) - model(x - dx, tau)) / (2 * eps)
        fd_true = (oracle.residual(x + dx, tau, 0.5) - oracle.residual(x - dx, tau, 0.5)) / (2 * eps)
        np.testing.assert_allclose(fd_model, fd_true, rtol=1e-4, atol=1e-8)
    for j in range(3):
        dt_ = np.zeros(3)
        dt_[j] = eps
        fd_model = (model(x, tau + dt_) - model(x, tau - dt_)) / (2 * eps)
        fd_true = (oracle.residual(x, tau + dt_, 0.5) - oracle.residual(x, tau - dt_, 0.5)) / (2 * eps)
        np.testing.assert_allclose(fd_model, fd_true, rtol=1e-4, atol=1e-8)


def _rec(i, e):
    return {"index": i, "status": "ok", "metrics": {"e_rms": e}}


def test_summary_pairs_by_index():
    """Known answer: means over the common indices, differences in % of the reference."""
    oracle = {0: _rec(0, 0.8), 1: _rec(1, 0.9), 2: _rec(2, 5.0)}
    table5 = {"nmpc": {0: _rec(0, 1.0), 1: _rec(1, 1.0)},
              "gpmpc": {0: _rec(0, 0.9), 1: _rec(1, 0.95), 2: _rec(2, 0.1)}}
    s = study.summarize(oracle, table5)
    assert s["n"] == 2 and s["indices"] == [0, 1]
    assert s["mean"] == pytest.approx({"nmpc": 1.0, "gpmpc": 0.925, "oracle": 0.85})
    assert s["pairs"]["oracle - nmpc"]["pct"] == pytest.approx(-15.0)
    assert s["pairs"]["gpmpc - nmpc"]["better"] == 2
    assert s["captured"] == pytest.approx(0.075 / 0.15)
    assert s["pairs"]["gpmpc - oracle"]["largest"] == {"index": 0, "diff": pytest.approx(0.1)}
    assert s["pairs"]["oracle - nmpc"]["median_pct"] == pytest.approx(-15.0)
    json.dumps(s)


def test_cli_refuses_bad_trials(capsys):
    assert study.main(["--trials", "0"]) == 2
    assert "--trials" in capsys.readouterr().err


def test_summary_only_pairs_records_and_writes_the_table(tmp_path):
    sc = scenarios.make(study.SCENARIO)
    t5 = tmp_path / "t5.jsonl"
    lines = []
    for c, vals in (("nmpc", (1.0, 1.0)), ("gpmpc", (0.9, 0.95)), ("nmpc-rti", (0.1, 0.1))):
        for i, v in enumerate(vals):
            lines.append({"controller": c, "scenario": study.SCENARIO, "seed": 0, "index": i,
                          "fingerprint": sc.fingerprint(), "status": "ok",
                          "metrics": {"e_rms": v, "compute_ms_mean": 2.0 * v,
                                      "compute_ms_p95": 3.0 * v}})
    t5.write_text("".join(json.dumps(r) + "\n" for r in lines))
    out = tmp_path / "out"
    out.mkdir()
    (out / "oracle_trials.jsonl").write_text(
        "".join(json.dumps(_rec(i, v)) + "\n" for i, v in ((0, 0.8), (1, 0.9), (5, 0.1))))
    assert study.main(["--trials", "2", "--summary-only", "--out", str(out),
                       "--table5", str(t5)]) == 0
    text = (out / "summary.md").read_text()
    assert "| 0.8500 | -15.00 (2/2 trials better) | -15.00 |" in text and "| 1.0000 |" in text
    t = json.loads((out / "summary.json").read_text())["time"]
    assert t["compute_ms_p95"]["ratio_mean"] == pytest.approx(0.925)
    assert "| p95 per call | 2.77 / 2.77 | 3.00 / 3.00 | 0.92 / 0.92 | 2x |" in text
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["runs"][-1]["trials_run"] == [] and cfg["runs"][-1]["seed"] == 0
