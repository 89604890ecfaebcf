"""benchmarks.studies.solver_replay: recorded problems replayed through each solver variant."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks.studies import solver_replay


@pytest.mark.parametrize("kind", ["ipopt", "rti"])
def test_replay_writes_its_tables_and_reproduces_the_recorded_solves(tmp_path, kind):
    out = tmp_path / kind
    assert solver_replay.main([kind, "--trials", "1", "--duration", "1.5", "--no-compile",
                               "--nlp-every", "3", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    names = list(solver_replay.IPOPT_VARIANTS if kind == "ipopt" else solver_replay.RTI_VARIANTS)
    assert list(summary) == names
    for s in summary.values():
        assert s["failed"] == 0
        # Timings are reported, as order statistics of one sample (no wall-clock value or
        # comparison between solvers is asserted: speed is the study's, not the test's).
        assert all(math.isfinite(s[k]) for k in ("median_ms", "p95_ms", "max_ms"))
        assert s["median_ms"] <= s["p95_ms"] <= s["max_ms"]
    if kind == "ipopt":
        # The recording ran the current settings: replaying them gives the same optimum.
        assert summary["current"]["cost_change_max"] == 0.0
        assert summary["previous"]["cost_change_max"] < 1e-2
    else:
        assert summary["qp_tol=1e-8"]["du0_vs_qp_tol=1e-8_max_N"] == 0.0
        # A looser QP exit moves the force by less than RTI's own distance from the NLP.
        assert summary["qp_tol=1e-4"]["du0_vs_qp_tol=1e-8_p95_N"] < 0.1
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["problems"] == 15 and cfg["seed"] == solver_replay.TUNE_SEED
    assert cfg["provenance"]["command"].startswith("python -m benchmarks.studies.solver_replay " + kind)
    md = (out / "summary.md").read_text()
    assert "15 recorded problems" in md and md.count("\n|") == len(names) + 2


def test_bad_trials_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        solver_replay.main(["ipopt", "--trials", "0"])
    assert exc.value.code == 2
    assert "--trials and --nlp-every must be >= 1" in capsys.readouterr().err


def test_rti_closed_loop_section(tmp_path):
    out = tmp_path / "rti"
    assert solver_replay.main(["rti", "--trials", "1", "--duration", "1.0", "--no-compile",
                               "--closed-loop", "1", "--out", str(out)]) == 0
    cl = json.loads((out / "summary.json").read_text())["closed_loop"]
    assert list(cl) == ["nmpc", *solver_replay.RTI_VARIANTS]
    assert cl["nmpc"]["cost_ratio_per_trial"] == [1.0]
    for c in cl.values():
        assert c["fallbacks"] == 0 and 0.9 < c["cost_ratio_mean"] < 1.1
    assert "Closed loop, 1 trials of seed" in (out / "summary.md").read_text()
