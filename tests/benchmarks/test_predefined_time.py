"""The predefined-time bound of APTSMC (article Theorem 1) in the nominal case, and the CLI."""

import json

import numpy as np
import pytest

import controllers
from controllers.smc import BARE
from benchmarks.studies import predefined_time as pt
from usvopt.model import VesselModel

from tests.pngcheck import assert_png

DT = 0.01
MODEL = VesselModel()


@pytest.mark.parametrize("T1, T2", [(0.5, 0.5), (1.0, 1.0), (2.0, 0.5)])
def test_nominal_error_dynamics_settle_within_T1_plus_2T2(T1, T2):
    """Nominal (perfect model, d = 0, unsaturated): every trajectory enters and stays in the
    sigma-neighbourhood (infinity norm) within T1 + 2 T2 plus one sampling period (the
    resolution of the measurement), and in fact within the sharper continuous-time supremum
    2 (T1 + T2) / pi. Default options: 200 random initial errors up to 5 m / pi rad and 40
    extreme ones up to 1e3 m; the article's bare law: the 200 (from the extreme ones its sampled
    sgn with a huge K_hat can chatter beyond sigma at T1 = 0.5, see results/predefined_time)."""
    rng = np.random.default_rng(42)
    x1, x2 = pt.draw_initial(rng, 200, pos_max=5.0)
    x1x, x2x = pt.draw_initial(rng, 40, extreme=True)
    cases = (({}, np.hstack([x1, x1x]), np.hstack([x2, x2x])), (dict(BARE), x1, x2))
    for opts, y1, y2 in cases:
        ctrl = controllers.make("aptsmc", MODEL, DT, T1=T1, T2=T2, **opts)
        t, X1 = pt.error_loop(ctrl, y1, y2, 2 * pt.bound(T1, T2) + 1.0)
        ts = pt.settling_times(t, X1, ctrl.params.sigma, pt.HOLD)
        assert np.all(np.isfinite(ts))
        assert ts.max() <= pt.bound(T1, T2) + DT
        assert ts.max() <= pt.sharp_bound(T1, T2) + DT
        # Not trivially: the large errors take a sizeable part of the sharp bound.
        assert ts.max() > 0.2 * pt.sharp_bound(T1, T2)


def test_settling_time_definition():
    t = np.arange(6) * 0.1
    X1 = np.zeros((6, 3, 3))
    X1[:, 0, 0] = [1, 0.5, 0.01, 0.2, 0.001, 0.0]      # leaves and re-enters: settles at t = 0.4
    X1[:, 2, 1] = [0.5, 0.0, 0.0, 0.0, 0.0, 0.3]       # outside at the end: never settles
    ts = pt.settling_times(t, X1, 0.05)
    assert ts[0] == pytest.approx(0.4) and np.isnan(ts[1]) and ts[2] == 0.0
    ts = pt.settling_times(t, X1, 0.05, hold=0.15)    # must then stay inside for 0.15 s
    assert np.isnan(ts[0]) and np.isnan(ts[1]) and ts[2] == 0.0


def test_sharp_bound_is_the_continuous_supremum():
    """Integrating the scalar sliding dynamics x_dot = -zeta(x) in continuous time (fine steps)
    from a huge error approaches 2 T1 / pi from below."""
    from controllers.aptsmc import zeta_expr
    import casadi as ca

    x = ca.SX.sym("x")
    f = ca.Function("z", [x], [zeta_expr(x, T1=1.0, k1=0.3, a1=2.0, b1=1.0, sigma=1e-12)])
    # t(x0) = integral of dx / zeta(x) from 0 to x0, by the substitution x = exp(u).
    u = np.linspace(np.log(1e-14), np.log(1e12), 200001)
    xs = np.exp(u)
    integrand = xs / np.asarray(f(xs[None, :])).ravel()
    t_total = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(u)))
    assert t_total < pt.sharp_bound(1.0, 0.0)
    assert t_total > 0.8 * pt.sharp_bound(1.0, 0.0)


def test_cli_quick(tmp_path):
    assert pt.main(["--quick", "--T", "1", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    row = s["A_error_dynamics"][0]
    assert row["T1"] == 1.0 and row["default_normal_worst"] <= 3.0 + DT
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["seed"]["PREDEFINED_TIME_SEED"] and "git_revision" in cfg
    assert_png(tmp_path / "predefined_time.png", (12, 8.5), 120)
    md = (tmp_path / "README.md").read_text()
    assert "T1 + 2 T2" in md
    # The study-A table has the summary's row: T1 = T2 = 1, bound 3 s, its measured worst case.
    assert f"| 1 | 1 | 3.00 | {2 * 2 / np.pi:.2f} | {row['default_normal_worst']:.2f} |" in md


def test_cli_bad_arguments(capsys):
    with pytest.raises(SystemExit) as e:
        pt.main(["--T", "a,b"])
    assert e.value.code == 2
    assert "--T must be comma-separated numbers" in capsys.readouterr().err
