"""Smoke and contract tests of ``benchmarks.training.tune`` and ``benchmarks.figures``."""

import json

import numpy as np
import pytest

from benchmarks import figures
from benchmarks.training import tune
from benchmarks.figures import Drawn, FigureSpec, RunSpec

from tests.pngcheck import assert_png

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
    monkeypatch.setattr(figures, "FIGURE_MODULES", ("benchmarks.figures.smc", __name__))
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
    # The test's own figure: matplotlib's default size, saved at 120 dpi, its line drawn.
    assert_png(tmp_path / "out" / "figtest.png", (6.4, 4.8), 120)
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
    assert tune.score(None, 120.0) == tune.FAIL_SCORE
    assert tune.score({"e_rms": 0.1, "j_ch": 50.0, "ts": 7.0}, 120.0) == pytest.approx(
        0.1 + 50.0 * tune.W_CH + 7.0 * tune.W_TS)
    # A trial that never settles counts its whole duration as T_s.
    assert tune.score({"e_rms": 0.1, "j_ch": 50.0, "ts": float("nan")}, 120.0) == pytest.approx(
        0.1 + 50.0 * tune.W_CH + 120.0 * tune.W_TS)
    assert tune.score({"e_rms": float("nan"), "j_ch": 50.0, "ts": 1.0}, 120.0) == tune.FAIL_SCORE


def test_tune_spaces_hold_the_options_that_act_on_each_law():
    # delta only where a fractional reaching power exists, the dead-zone only where K adapts.
    assert "delta" in tune.SPACES["aptsmc"] and "delta" in tune.SPACES["nftsmc"]
    assert "delta" not in tune.SPACES["asmc"] and "delta" not in tune.SPACES["fsmc"]
    assert "adapt_deadzone" in tune.SPACES["aptsmc"] and "adapt_deadzone" in tune.SPACES["asmc"]
    assert tune.BASE["nftsmc"]["gamma"] == 0.0 and tune.BASE["fsmc"]["gamma"] == 0.0
    # APTSMC's article-fixed gains are not tuned.
    for k, v in dict(T1=1.0, T2=1.0, k1=0.3, k2=0.3, a1=2.0, a2=2.0, b1=1.0, b2=1.0).items():
        assert tune.BASE["aptsmc"][k] == v and k not in tune.SPACES["aptsmc"]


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
    from benchmarks.studies import smc_timing

    assert smc_timing.main(["--controllers", "asmc,fsmc", "--duration", "1"]) == 0
    out = capsys.readouterr().out
    assert "| asmc |" in out and "| fsmc |" in out
    with pytest.raises(SystemExit) as e:
        smc_timing.main(["--controllers", "pid"])
    assert e.value.code == 2


def test_smc_noise_open_loop_terms_scale_with_their_gains():
    """The open-loop decomposition is linear where the law is: ASMC's reaching term doubles
    with k (same noise draws), its surface term does not move, and no switching without K."""
    from benchmarks.studies import smc_noise

    kw = dict(points=2, samples=200, K_hat=[0.0, 0.0, 0.0])
    a1 = smc_noise.open_loop("asmc", {"lam": 0.5, "k": 1.0}, **kw)
    a2 = smc_noise.open_loop("asmc", {"lam": 0.5, "k": 2.0}, **kw)
    np.testing.assert_allclose(a2["term_rms"]["reach"], 2.0 * np.asarray(a1["term_rms"]["reach"]), rtol=1e-9)
    np.testing.assert_allclose(a2["term_rms"]["surface"], a1["term_rms"]["surface"], rtol=1e-12)
    assert max(a1["term_rms"]["switch"]) == 0.0 and a1["saturated"] == 0.0
    # Stiffer law, more predicted chattering; the force map's own noise does not depend on k.
    assert a2["j_ch_pred"] > a1["j_ch_pred"] > 0.0
    np.testing.assert_allclose(a2["model_rms"], a1["model_rms"], rtol=1e-9)


def test_smc_noise_quick_and_bad_arguments(tmp_path, capsys):
    from benchmarks.studies import smc_noise

    out = tmp_path / "noise"
    assert smc_noise.main(["--quick", "--workers", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["closed_loop"]["aptsmc"]) == {"registered", "none"}
    # Without sensor noise the same runs chatter far less (the noise is the source).
    cl = summary["closed_loop"]["nftsmc"]
    assert cl["none"]["j_ch"] < 0.2 * cl["registered"]["j_ch"]
    assert "xi_frac" in summary["open_loop"]["aptsmc"]["term_rms"]
    assert "| aptsmc T=1 delta=0 |" in (out / "README.md").read_text()
    with pytest.raises(SystemExit) as e:
        smc_noise.main(["--T-grid", "1,-2"])
    assert e.value.code == 2 and "must be positive" in capsys.readouterr().err
