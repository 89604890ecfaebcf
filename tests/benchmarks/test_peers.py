"""benchmarks.peers: a smoke run, its outputs, and the closed-loop cost it compares."""

import json

import numpy as np
import pytest

from benchmarks import peers
from controllers.nmpc import NMPCParams


class _Result:
    """Just the fields closed_loop_cost reads."""

    def __init__(self, x, eta_d, eta_d_dot, tau, k=10, dt=0.01):
        self.x, self.eta_d, self.eta_d_dot, self.tau = x, eta_d, eta_d_dot, tau
        self.tau_cmd, self.period_steps, self.dt = tau, k, dt


def test_closed_loop_cost_known_answer():
    n = 40
    eta_d = np.zeros((n + 1, 3))
    eta_d_dot = np.tile([0.3, 0.0, 0.0], (n + 1, 1))
    x = np.zeros((n + 1, 6))
    x[:, 3] = 0.3
    tau = np.zeros((n, 3))
    pr = NMPCParams()
    assert peers.closed_loop_cost(_Result(x, eta_d, eta_d_dot, tau), pr) == 0.0
    x[:, 1] = 0.1  # 0.1 m cross-track error at the 4 control instants, h = 0.1 s
    tau[:] = [1.0, 0.0, 0.0]  # constant surge force: one rate jump at the start
    want = 0.5 * (4 * pr.q_pose[1] * 0.01 + 4 * pr.r_tau[0] + pr.r_rate[0]) * 0.1
    assert peers.closed_loop_cost(_Result(x, eta_d, eta_d_dot, tau), pr) == pytest.approx(want)


def test_bad_arguments_exit_2():
    with pytest.raises(SystemExit) as exc:
        peers.main(["--trials", "0"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        peers.main(["--scenario", "nope"])
    assert exc.value.code == 2


def test_quick_run_writes_results(tmp_path):
    pytest.importorskip("do_mpc")
    assert peers.main(["--quick", "--duration", "2", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) == {"nmpc", "nmpc-rti", "do-mpc"}
    # The same OCP on the same trial: do-mpc and nmpc reach (nearly) the same cost.
    assert summary["nmpc"]["cost_vs_dompc"] == pytest.approx(1.0, rel=0.02)
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["seed"] == 0 and cfg["scenario"] == "sports-boundary-v1" and cfg["git_revision"]
    assert (tmp_path / "trials.csv").read_text().count("\n") == 4
    assert 0 < summary["nmpc"]["glue_ms_median"] < summary["nmpc"]["step_ms_median"]
