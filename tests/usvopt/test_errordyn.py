"""Error dynamics: x2_dot = f_e + G_e tau, the acceleration map, wrapping, generated C code."""

import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from usvopt.errordyn import ErrorDynamics
from usvopt.model import VesselModel
from usvopt.reference import FigureEightPath


@pytest.fixture(scope="module")
def ed():
    return ErrorDynamics(VesselModel())


def _random_inputs(rng):
    x = rng.uniform([-3, -3, -3, -0.6, -0.4, -0.5], [3, 3, 3, 0.6, 0.4, 0.5])
    return x, rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.2, 0.2, 3)


def test_x2_dot_equals_fe_plus_Ge_tau(ed):
    """d/dt x2 along the model's vector field (by AD) equals f_e + G_e tau."""
    m = ed.model
    tau = ca.SX.sym("tau", 3)
    xdot = m.f_expr(ed.x, tau)
    # x2 depends on t through x and eta_d_dot (whose rate is eta_d_ddot).
    x2dot = ca.mtimes(ca.jacobian(ed.x2, ed.x), xdot) + ca.mtimes(ca.jacobian(ed.x2, ed.eta_d_dot), ed.eta_d_ddot)
    f = ca.Function("chk", ed.inputs + [tau], [x2dot, ed.f_e + ca.mtimes(ed.G_e, tau)])
    rng = np.random.default_rng(0)
    for _ in range(30):
        args = _random_inputs(rng)
        a, b = f(*args, rng.uniform(-2, 2, 3))
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)


def test_tau_from_accel_inverts(ed):
    rng = np.random.default_rng(1)
    for _ in range(30):
        args = _random_inputs(rng)
        a = rng.uniform(-1, 1, 3)
        tau = np.asarray(ed.tau_from_accel(*args, a)).ravel()
        fe = np.asarray(ed.fe(*args)).ravel()
        Ge = np.asarray(ed.Ge(*args))
        np.testing.assert_allclose(fe + Ge @ tau, a, atol=1e-12)
        assert abs(np.linalg.det(Ge)) > 0


def test_simulated_error_obeys_e_ddot_equals_a(ed):
    """Closing the loop with tau = G_e^-1(a - f_e) for a constant a: the error rate grows as
    x2(t) = x2(0) + a t and x1 as x1(0) + x2(0) t + a t^2 / 2, to integration accuracy."""
    m = ed.model
    ref = FigureEightPath()
    h, n = 0.001, 2000
    a = np.array([0.05, -0.04, 0.03])
    step = m.rk4_step(h)
    s0 = ref.sample(0.0)
    x = np.array([0.3, -0.2, s0.eta[0, 2] + 0.1, 0.3, 0.05, 0.0])
    e1_0, e2_0 = (np.asarray(v).ravel() for v in ed.errors(x, s0.eta[0], s0.eta_dot[0], s0.eta_ddot[0]))
    for k in range(n):
        s = ref.sample(k * h)
        tau = np.asarray(ed.tau_from_accel(x, s.eta[0], s.eta_dot[0], s.eta_ddot[0], a)).ravel()
        x = np.asarray(step(x, tau, [0, 0, 0], [0, 0])).ravel()
    T = n * h
    s = ref.sample(T)
    e1, e2 = (np.asarray(v).ravel() for v in ed.errors(x, s.eta[0], s.eta_dot[0], s.eta_ddot[0]))
    # Zero-order hold of tau over h leaves an O(h) error in the rate.
    np.testing.assert_allclose(e2, e2_0 + a * T, atol=2e-4)
    np.testing.assert_allclose(e1, e1_0 + e2_0 * T + 0.5 * a * T**2, atol=2e-4)


def test_heading_error_is_wrapped(ed):
    x = np.array([0, 0, 3.1, 0, 0, 0])
    x1, _ = ed.errors(x, [0, 0, -3.1], np.zeros(3), np.zeros(3))
    assert float(x1[2]) == pytest.approx(6.2 - 2 * np.pi)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_generated_c_compiles_and_matches(tmp_path, ed):
    from usvopt.inspect import CODEGEN_FUNCTIONS, codegen

    c_file = codegen(tmp_path, ed.model)
    so = tmp_path / "usvopt_model.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", str(c_file), "-o", str(so), "-lm"], check=True)
    rng = np.random.default_rng(4)
    py = {"f_e": ed.fe, "G_e": ed.Ge, "tau_from_accel": ed.tau_from_accel, "errors": ed.errors,
          "f": ed.model.f}
    assert set(py) == set(CODEGEN_FUNCTIONS)
    for name, fun in py.items():
        ext = ca.external(name, str(so))
        for _ in range(5):
            args = [rng.uniform(-1, 1, fun.size1_in(i)) for i in range(fun.n_in())]
            for a, b in zip(ext.call(args), fun.call(args)):
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)


def test_inspect_cli_prints_model_and_error_dynamics(capsys):
    from usvopt.inspect import main

    assert main([]) == 0
    out = capsys.readouterr().out
    for needle in ("M =", "C(nu) =", "D(nu) =", "f_e(x, eta_d, eta_d_dot, eta_d_ddot) =", "G_e(psi)", "atan2"):
        assert needle in out
    assert main(["--params", "A"]) == 0
    assert "7.25" in capsys.readouterr().out  # Set A's Y_r


def test_inspect_cli_unwritable_dir_exits_2(tmp_path, capsys):
    from usvopt.inspect import main

    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["--codegen", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1
