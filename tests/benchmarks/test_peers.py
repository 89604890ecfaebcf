"""benchmarks.studies.peers: a smoke run, its outputs, and the closed-loop cost it compares."""

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks.studies import peers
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
    # The timing fields are reported (their values are wall-clock, compared in the study, not here).
    assert all(np.isfinite(summary["nmpc"][k]) for k in ("glue_ms_median", "step_ms_median"))


# ------------------------------------------------------------------ acados-rti
@pytest.fixture(scope="module")
def acados_dir():
    """acados's tree from the pinned wheel (``python -m benchmarks.tools.get_hpipm --acados``:
    fetched into the cache once, then reused). Skipped only where it is not available: a CPU the
    build cannot run on, or a wheel pip cannot download (no network, no index). Anything else
    (a checksum mismatch, an incomplete extraction, an OSError writing the tree) is a failure."""
    from benchmarks.tools import get_hpipm

    try:
        get_hpipm._check_cpu()
    except get_hpipm.FetchError as exc:
        pytest.skip(f"acados's build cannot run here: {exc}")
    try:
        return str(get_hpipm.fetch_acados(get_hpipm.default_acados_dest()))
    except get_hpipm.FetchError as exc:
        if str(exc).startswith("get_hpipm: pip download of "):
            pytest.skip(f"acados's wheel cannot be downloaded here: {exc}")
        raise


def test_load_acados_refuses_other_folders(tmp_path):
    with pytest.raises(ValueError, match="acados_dir must be an acados tree"):
        peers.load_acados(tmp_path)
    # A tree whose HPIPM keeps the soname CasADi's HPIPM has (an unpatched extraction).
    (tmp_path / "acados_template").mkdir()
    (tmp_path / "acados_template" / "__init__.py").write_text("")
    (tmp_path / "install" / "lib").mkdir(parents=True)
    (tmp_path / "install" / "lib" / "libacados.so").write_bytes(b"")
    with pytest.raises(ValueError, match="sonames"):
        peers.load_acados(tmp_path)


def test_acados_tree_is_isolated(acados_dir):
    from benchmarks.tools import get_hpipm

    assert get_hpipm.acados_isolated(acados_dir)
    names = {n for _, _, n in get_hpipm._dynamic_names(
        (Path(acados_dir) / "install" / "lib" / "libacados.so").read_bytes())}
    assert {b"libhpipa.so", b"libblasfea.so", b"libacados.so"} <= names


def test_acados_rti_takes_nmpc_rti_steps(acados_dir):
    """The same OCP: fed the same observations (nmpc-rti's closed loop, 20 s with active
    clearances), acados's RTI step gives the same first force. At qp_tol 1e-7 the two QP
    formulations (slacks as controls / as HPIPM soft slacks) stop close to the same point."""
    from controllers.nmpc import NMPCRTI
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    model = VesselModel()
    sc = scenarios.make("sports-boundary-v1", duration=20.0)
    kw = {"slack_l2": 0.0, "qp_tol": 1e-7, "qp_max_iter": 200}
    ours = NMPCRTI(model, sc.dt, **kw)
    theirs = peers.AcadosRTIController(model, sc.dt, acados_dir=acados_dir, **kw)
    du, active, ok = [], [], []

    class Both:
        name = "both"
        period_steps = ours.period_steps

        def reset(self, *, seed=None):
            ours.reset()
            theirs.reset()

        def step(self, obs):
            a, b = ours.step(obs), theirs.step(obs)
            du.append(np.abs(np.asarray(a.tau) - np.asarray(b.tau)).max())
            active.append(a.info["apf_active"])
            ok.append(b.info["solver_ok"])
            return a

    simulate(sc, Both(), trial=sc.draw(0, 0))
    assert len(du) == 200 and all(ok)
    assert sum(active) > 20  # clearances shape the plan on part of the run
    assert max(du) < 1e-2 and np.median(du) < 1e-4  # [N], forces of up to 2 N


def test_quick_run_with_acados(tmp_path, acados_dir):
    assert peers.main(["--quick", "--duration", "20", "--no-dompc", "--acados", acados_dir,
                       "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) == {"nmpc", "nmpc-rti", "acados-rti"}
    assert summary["acados-rti"]["fallbacks"] == 0
    assert summary["acados-rti"]["failed_trials"] == 0
    assert 1 <= summary["acados-rti"]["qp_iterations_mean"] <= 50  # HPIPM's, capped at 50
    # The same OCP and the same RTI scheme: the same closed loop, up to QP tolerances.
    assert summary["acados-rti"]["cost_mean"] == pytest.approx(
        summary["nmpc-rti"]["cost_mean"], rel=0.02)
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["acados"]["solver_options"]["nlp_solver_type"] == "SQP_RTI"
    assert cfg["acados"]["solver_options"]["qp_solver"] == "PARTIAL_CONDENSING_HPIPM"
    assert cfg["acados"]["wheel"]["sha256"].startswith("fb317ea6")
    assert cfg["params"]["acados-rti"]["slack_l2"] == 0.0
