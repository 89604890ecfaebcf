"""benchmarks.figures.apf: the layout figure and the CLI's argument errors (the figures from
runs take a minute and are made by the command itself)."""

import json

import pytest

from benchmarks.figures import apf as figures_apf

from tests.pngcheck import assert_png


def test_layout_figure(tmp_path):
    assert figures_apf.main(["--only", "sports_layout", "--out", str(tmp_path)]) == 0
    assert_png(tmp_path / "sports_layout.png", (11, 8), 120)
    numbers = json.loads((tmp_path / "apf_numbers.json").read_text())
    assert "sports_layout" in numbers
    cfg = json.loads((tmp_path / "config_apf.json").read_text())
    assert "benchmarks.figures.apf" in cfg["command"]
    assert "sports_layout" in (tmp_path / "README_apf.md").read_text()


@pytest.mark.parametrize("argv, msg", [
    (["--only", "fig99"], "unknown figure 'fig99'"),
    (["--tracker", "nope"], "'nope-apf' is not registered"),
    (["--check", "-1"], "must be >= 0"),
])
def test_bad_arguments_exit_2(tmp_path, capsys, argv, msg):
    with pytest.raises(SystemExit) as exc:
        figures_apf.main([*argv, "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert msg in capsys.readouterr().err


def test_gamma_encounters_are_real_encounters():
    """Without avoidance the USV would hit both obstacles of the gamma comparison."""
    import numpy as np

    for name, sc in figures_apf.gamma_encounters().items():
        tr = sc.draw(0, 0)
        ob = tr.obstacles
        d = (np.hypot(ob.p[..., 0] - sc.ref.eta[None, :, 0], ob.p[..., 1] - sc.ref.eta[None, :, 1])
             - ob.radius[:, None] - sc.usv_radius).min()
        assert d < sc.d_safe, name
