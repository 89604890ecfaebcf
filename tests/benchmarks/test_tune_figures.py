"""Smoke and contract tests of ``benchmarks.tune`` and ``benchmarks.figures``."""

import json

import numpy as np
import pytest

from benchmarks import figures, tune
from benchmarks.figures import Drawn, FigureSpec, RunSpec

SHORT = RunSpec(name="short_asmc", scenario="wave-v1", controller="asmc", overrides={"duration": 2.0})


def _draw(runs):
    from usvopt.plotting import new_figure

    fig = new_figure()
    ax = fig.add_subplot()
    ax.plot(runs["short_asmc"].t, runs["short_asmc"].position_error)
    return Drawn(fig, "a short run", {"e_end": float(runs["short_asmc"].position_error[-1])})


#: A figure module of the test itself: plugging it in is one entry of FIGURE_MODULES.
FIGURES = (FigureSpec("figtest", "short test figure", (SHORT,), _draw),)


def test_registry_holds_figures_3_to_11():
    reg = figures.registry()
    for i in range(3, 12):
        assert f"fig{i}" in reg
    assert "apf_gamma" in reg
    # Fig. 3-9 declare the saved runs they are drawn from (Fig. 10-11 manage their own).
    assert all(reg[f"fig{i}"].runs for i in range(3, 10))


def test_figures_plugin_module_and_run_cache(tmp_path, monkeypatch):
    monkeypatch.setattr(figures, "FIGURE_MODULES", ("benchmarks.figures_smc", __name__))
    assert "figtest" in figures.registry()
    logs = []
    r1 = figures.load_runs([SHORT], tmp_path, log=logs.append)
    assert len(logs) == 1 and (tmp_path / "short_asmc.npz").exists()
    r2 = figures.load_runs([SHORT], tmp_path, log=logs.append)      # cached: not re-simulated
    assert len(logs) == 1
    np.testing.assert_array_equal(r1["short_asmc"].x, r2["short_asmc"].x)
    changed = RunSpec(name="short_asmc", scenario="wave-v1", controller="asmc",
                      overrides={"duration": 2.0}, params={"lam": 0.9})
    figures.load_runs([changed], tmp_path, log=logs.append)          # stale key: re-simulated
    assert len(logs) == 2
    figures.load_runs([changed], tmp_path, log=logs.append, rerun=True)
    assert len(logs) == 3

    assert figures.main(["--only", "figtest", "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "figtest.png").stat().st_size > 5000
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "a short run" in readme and "figtest.png" in readme


def test_figures_unknown_id_exits_2(capsys):
    with pytest.raises(SystemExit) as e:
        figures.main(["--only", "fig99"])
    assert e.value.code == 2 and "unknown figure 'fig99'" in capsys.readouterr().err


def test_tune_candidates_are_seeded_and_in_the_box():
    a = tune.candidates("nftsmc", 8, 1001)
    assert a == tune.candidates("nftsmc", 8, 1001)
    assert a[0] == tune.HAND["nftsmc"] and len(a) == 9
    for c in a[1:]:
        for k, (lo, hi, _) in tune.SPACES["nftsmc"].items():
            assert lo * 0.999 <= c[k] <= hi * 1.001
    assert tune.candidates("asmc", 8, 1001) != tune.candidates("asmc", 8, 1002)


def test_tune_score():
    assert tune.score(None) == tune.FAIL_SCORE
    assert tune.score({"e_rms": 0.1, "j_ch": 50.0}) == pytest.approx(0.1 + 50.0 * tune.W_CH)


def test_tune_quick_writes_config_and_resumes(tmp_path):
    out = tmp_path / "tuning"
    assert tune.main(["--quick", "--controllers", "asmc", "--workers", "1", "--out", str(out)]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["seed"]["TUNE_SEED"] == 1001 and cfg["scenario"]["overrides"]["obstacles"] is None
    assert cfg["budget"]["runs_per_controller"] == 3 * 1 + 1 * 1
    assert set(cfg["results"]["asmc"]["params"]) == set(tune.SPACES["asmc"])
    n_lines = len((out / "evals.jsonl").read_text().splitlines())
    assert n_lines == 4
    assert tune.main(["--quick", "--controllers", "asmc", "--workers", "1", "--out", str(out)]) == 0
    assert len((out / "evals.jsonl").read_text().splitlines()) == n_lines    # nothing re-run


def test_tune_bad_controller_exits_2(capsys):
    with pytest.raises(SystemExit) as e:
        tune.main(["--controllers", "pid"])
    assert e.value.code == 2 and "unknown controller 'pid'" in capsys.readouterr().err


def test_smc_timing_cli(capsys):
    from benchmarks import smc_timing

    assert smc_timing.main(["--controllers", "asmc,fsmc", "--duration", "1"]) == 0
    out = capsys.readouterr().out
    assert "| asmc |" in out and "| fsmc |" in out
    with pytest.raises(SystemExit) as e:
        smc_timing.main(["--controllers", "pid"])
    assert e.value.code == 2
