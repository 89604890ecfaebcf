"""Closed-loop linearisation (controllers.analysis): known poles, AD against FD, APTSMC's stiffness."""

import math

import numpy as np
import pytest

import controllers
from controllers import analysis
from controllers.aptsmc import inner_slope
from usvopt import inspect as ins
from usvopt.model import VesselModel

TAU_MAX = np.array([2.0, 1.5, 1.5])


@pytest.fixture(scope="module")
def scene():
    return analysis._scene(analysis.DEFAULT_SCENARIO)


@pytest.mark.parametrize("point", ["u=0.3", "u=0.35,v=0.03,r=0.06,psi=1.0"])
def test_ctpd_poles_are_the_roots_of_its_characteristic_polynomials(point, scene):
    """A known linear system: computed torque with a perfect model gives per channel
    s^2 + 2 zeta omega_n s + omega_n^2, whatever the operating point."""
    wn, zeta = (0.5, 1.2, 2.0), (0.7, 1.3, 0.4)
    row = analysis.analyse("ctpd", x0=ins.parse_point(point), params={"omega_n": wn, "zeta": zeta},
                           _scene_cache=scene)
    assert row.method == "AD"
    expected = np.concatenate([np.roots([1.0, 2 * z * w, w * w]) for w, z in zip(wn, zeta)])
    got = np.sort_complex(row.poles)
    np.testing.assert_allclose(got, np.sort_complex(expected), atol=1e-9)
    np.testing.assert_allclose(row.kp, np.square(wn), rtol=1e-12)
    np.testing.assert_allclose(row.kd, 2 * np.multiply(zeta, wn), rtol=1e-12)
    np.testing.assert_allclose(row.tau0, ins.trim_force(VesselModel(), row.x0), atol=1e-12)


def test_ad_gain_equals_finite_differences_of_step():
    ctrl = controllers.make("asmc", VesselModel(), 0.01)
    x0 = ins.parse_point("u=0.3,v=0.02,r=0.02")  # off the |v| v kink at v = 0
    t_ad, K_ad, m_ad, _ = analysis.feedback_gain(ctrl, x0, TAU_MAX)
    t_fd, K_fd, m_fd, _ = analysis.feedback_gain(ctrl, x0, TAU_MAX, fd=True, warmup=2,
                                                 steps=(1e-5,) * 6)
    assert (m_ad, m_fd) == ("AD", "FD")
    np.testing.assert_allclose(t_fd, t_ad, atol=1e-12)
    np.testing.assert_allclose(K_fd, K_ad, rtol=1e-6, atol=1e-6 * np.abs(K_ad).max())


def test_aptsmc_is_the_stiff_feedback_of_the_saturation_story(scene):
    """Poles = -(zeta's slope at 0) and -(xi's slope at 0), kp their product, at least
    pi^2 / (k1 k2 T1 T2), and a noise force far beyond the limits (results/smc_noise)."""
    row = analysis.analyse("aptsmc", _scene_cache=scene)
    p = controllers.make("aptsmc", VesselModel(), 0.01).params
    lam = inner_slope(T1=p.T1, k1=p.k1, a1=p.a1, b1=p.b1, sigma=p.sigma)
    c2 = math.pi / (2 * p.k2 * p.T2 * math.sqrt(p.a2 * p.b2))
    mu = c2 * (2 ** (p.k2 / 2) * p.a2 * (2 - (1 - p.k2)) * p.delta ** (-p.k2) + 2 * math.sqrt(p.a2 * p.b2))
    np.testing.assert_allclose(np.sort(row.poles.real), np.sort([-lam] * 3 + [-mu] * 3), rtol=1e-3)
    np.testing.assert_allclose(row.kp, lam * mu, rtol=1e-3)
    assert np.all(row.kp >= math.pi**2 / (p.k1 * p.k2 * p.T1 * p.T2))
    assert np.all(row.noise_force > 10 * row.tau_max)
    assert np.all(row.noise_secant > 10 * row.tau_max)
    assert row.radius < 1.0  # the sampled linear loop is stable: the trouble is the force


def test_aptsmc_gain_falls_as_one_over_t1_t2(scene):
    rows = [analysis.analyse("aptsmc", params={"T1": T, "T2": T}, _scene_cache=scene) for T in (1.0, 2.0)]
    np.testing.assert_allclose(rows[1].kp, rows[0].kp / 4, rtol=1e-3)


def test_nftsmc_has_no_derivative_at_the_surface_and_gets_secant_gains(scene):
    row = analysis.analyse("nftsmc", _scene_cache=scene)
    assert row.method == "secant"
    assert np.all(np.isfinite(row.K)) and np.all(row.poles.real < 0)


def test_mpc_first_step_law_from_finite_differences(scene):
    ctrl = controllers.make("nmpc-rti", VesselModel(), scene[0].dt)
    x0 = np.array(analysis.DEFAULT_POINT)
    _, K1, m, _ = analysis.feedback_gain(ctrl, x0, TAU_MAX, warmup=10, steps=(1e-3,) * 6)
    _, K2, _, _ = analysis.feedback_gain(ctrl, x0, TAU_MAX, warmup=10, steps=(1e-4,) * 6)
    assert m == "FD"
    np.testing.assert_allclose(K1, K2, atol=1e-2 * np.abs(K1).max())
    lin = ins.closed_loop_error_jacobian(VesselModel(), x0, K1)
    assert np.all(lin["eig_cl"].real < 0)
    assert np.all(np.diag(K1[:, :3]) < 0)  # a position error is pushed back


def test_cli_controller_through_the_usvopt_hook(capsys):
    assert ins.main(["--controller", "ctpd,asmc", "--at", "u=0.3"]) == 0
    out = capsys.readouterr().out
    assert "ctpd" in out and "asmc" in out and "results/smc_noise/README.md" in out
    for bad, needle in ((["--controller", "pid"], "unknown controller 'pid'"),
                        (["--controller", "asmc-apf"], "APF wrapper")):
        assert ins.main(bad) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1
    assert analysis.main(["--controller", "ctpd", "--at", "q=1"]) == 2
    assert "name in x, y, psi" in capsys.readouterr().err


def test_hook_names_this_module():
    mod, _, fn = ins.CLOSED_LOOP_HOOK.partition(":")
    assert mod == analysis.__name__ and callable(getattr(analysis, fn))
