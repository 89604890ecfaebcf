"""Vessel model: known answers, structure, and CasADi against an independent NumPy model."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from usvopt.model import VesselModel, plant_step_function
from usvopt.params import SET_A, SET_B, VesselParams


def numpy_matrices(p: VesselParams, nu):
    """M, C(nu), D(nu): an independent NumPy transcription of reference/cybership2.md."""
    u, v, r = nu
    m11 = p.m - p.X_udot
    m22 = p.m - p.Y_vdot
    m23 = p.m * p.xg - p.Y_rdot
    m32 = p.m * p.xg - p.N_vdot
    m33 = p.Iz - p.N_rdot
    M = np.array([[m11, 0, 0], [0, m22, m23], [0, m32, m33]])
    c13 = -m22 * v - (m23 + m32) / 2 * r
    c23 = m11 * u
    C = np.array([[0, 0, c13], [0, 0, c23], [-c13, -c23, 0]])
    D = np.array([
        [-p.X_u - p.X_uu * abs(u) - p.X_uuu * u * u, 0, 0],
        [0, -p.Y_v - p.Y_vv * abs(v) - p.Y_rv * abs(r), -p.Y_r - p.Y_vr * abs(v) - p.Y_rr * abs(r)],
        [0, -p.N_v - p.N_vv * abs(v) - p.N_rv * abs(r), -p.N_r - p.N_vr * abs(v) - p.N_rr * abs(r)],
    ])
    return M, C, D


def numpy_xdot(p: VesselParams, x, tau, delta=np.zeros(3), v_c=None):
    """Independent NumPy model, with an optional NED current v_c [m/s] (2,).

    With a current the kinetics are written in the relative velocity nu_r = nu - nu_c
    (Fossen 2021, sec. 10.3, eq. 10.1): M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau + delta.
    For a current constant in NED, v_c = R(psi) nu_c, so differentiating v_c_dot = 0 with
    R_dot = R S(r) gives nu_c_dot = -S(r) nu_c, S the skew matrix of [0, 0, r]
    (Fossen 2021, eq. 2.60 and 10.7), and nu_dot = nu_r_dot + nu_c_dot.
    """
    psi, nu, r = x[2], np.asarray(x[3:6], dtype=float), x[5]
    R = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    if v_c is None:
        nu_c = nu_c_dot = np.zeros(3)
    else:
        nu_c = R.T @ np.array([v_c[0], v_c[1], 0.0])
        S = np.array([[0.0, -r, 0.0], [r, 0.0, 0.0], [0.0, 0.0, 0.0]])
        nu_c_dot = -S @ nu_c
    nu_r = nu - nu_c
    M, C, D = numpy_matrices(p, nu_r)
    nu_r_dot = np.linalg.solve(M, tau + delta - C @ nu_r - D @ nu_r)
    return np.concatenate([R @ nu, nu_r_dot + nu_c_dot])


@pytest.mark.parametrize("params", [SET_B, SET_A], ids=["setB", "setA"])
def test_casadi_matches_numpy_at_random_states(params):
    model = VesselModel(params)
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = rng.uniform([-5, -5, -4, -0.8, -0.5, -0.6], [5, 5, 4, 0.8, 0.5, 0.6])
        tau = rng.uniform(-2, 2, 3)
        delta = rng.uniform(-0.5, 0.5, 3)
        got = np.asarray(model.f(x, tau, delta)).ravel()
        np.testing.assert_allclose(got, numpy_xdot(params, x, tau, delta), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("thrust, speed", [(0.5, 0.302), (1.0, 0.426), (2.0, 0.579)])
def test_steady_surge_speed(thrust, speed):
    """Known answers from reference/cybership2.md: d11(u) u = tau_u at v = r = 0."""
    model = VesselModel()
    step = model.rk4_step(0.1, 2)
    x = np.zeros(6)
    for _ in range(3000):
        x = np.asarray(step(x, [thrust, 0, 0], [0, 0, 0], [0, 0])).ravel()
    assert x[3] == pytest.approx(speed, abs=5e-4)
    assert abs(x[4]) < 1e-12 and abs(x[5]) < 1e-12


def test_mass_matrix_symmetric_positive_definite():
    for p in (SET_A, SET_B):
        M = VesselModel(p).M_num
        np.testing.assert_allclose(M, M.T)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        np.testing.assert_allclose(M, [[25.8, 0, 0], [0, 33.8, 1.0948], [0, 1.0948, 2.76]])
    np.testing.assert_allclose(np.asarray(VesselModel().M()["M"]), SET_B.mass_matrix())


def test_coriolis_is_skew_symmetric_power_balance():
    """nu^T C(nu) nu = 0: Coriolis forces do no work (Fossen Property 6.2)."""
    model = VesselModel()
    rng = np.random.default_rng(2)
    for _ in range(20):
        nu = rng.uniform(-1, 1, 3)
        C = np.asarray(model.C(nu))
        np.testing.assert_allclose(C, -C.T, atol=1e-14)
        assert abs(nu @ C @ nu) < 1e-12


def test_unforced_vessel_loses_energy():
    """Damping is dissipative: kinetic energy 1/2 nu^T M nu decreases with tau = 0."""
    model = VesselModel()
    step = model.rk4_step(0.1)
    x = np.array([0, 0, 0, 0.5, 0.2, 0.3])
    energy = []
    for _ in range(100):
        nu = x[3:]
        energy.append(0.5 * nu @ model.M_num @ nu)
        x = np.asarray(step(x, [0, 0, 0], [0, 0, 0], [0, 0])).ravel()
    assert np.all(np.diff(energy) < 0)


def test_rk4_matches_adaptive_integrator():
    model = VesselModel()
    step = model.rk4_step(0.05, 2)
    x0 = np.array([1.0, -2.0, 0.4, 0.3, 0.1, -0.2])
    tau = np.array([1.0, 0.5, -0.3])
    x = x0.copy()
    for _ in range(200):
        x = np.asarray(step(x, tau, [0, 0, 0], [0, 0])).ravel()
    ref = solve_ivp(lambda t, z: numpy_xdot(SET_B, z, tau), (0, 10), x0, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(x, ref.y[:, -1], atol=1e-6)


def test_vessel_drifts_with_current():
    """With tau = 0 and nu = nu_c, the relative velocity is zero: the vessel drifts with the
    current at constant NED velocity."""
    model = VesselModel()
    vc = np.array([0.05, -0.03])
    psi = 0.7
    nu_c = np.array([np.cos(psi) * vc[0] + np.sin(psi) * vc[1], -np.sin(psi) * vc[0] + np.cos(psi) * vc[1], 0])
    x = np.concatenate([[0, 0, psi], nu_c])
    step = model.rk4_step(0.1)
    for _ in range(100):
        x = np.asarray(step(x, [0, 0, 0], [0, 0, 0], vc)).ravel()
    np.testing.assert_allclose(x[:2], vc * 10.0, atol=1e-9)
    np.testing.assert_allclose(x[2], psi, atol=1e-12)


@pytest.mark.parametrize("params", [SET_B, SET_A], ids=["setB", "setA"])
def test_current_while_turning_matches_numpy(params):
    """f_current against the NumPy relative-velocity model at random turning states (r != 0):
    the rotating-current term nu_c_dot = -S(r) nu_c is part of the answer."""
    model = VesselModel(params)
    rng = np.random.default_rng(11)
    for _ in range(50):
        x = rng.uniform([-5, -5, -4, -0.8, -0.5, 0.2], [5, 5, 4, 0.8, 0.5, 0.6])
        x[5] *= rng.choice([-1.0, 1.0])
        tau = rng.uniform(-2, 2, 3)
        delta = rng.uniform(-0.5, 0.5, 3)
        v_c = rng.uniform(-0.3, 0.3, 2)
        got = np.asarray(model.f_current(x, tau, delta, v_c)).ravel()
        np.testing.assert_allclose(got, numpy_xdot(params, x, tau, delta, v_c), rtol=1e-12, atol=1e-12)
        # The current matters here: without it the answer differs well beyond the tolerance.
        assert np.abs(got - numpy_xdot(params, x, tau, delta)).max() > 1e-3


def test_turning_in_a_current_rk4_matches_adaptive_integrator():
    """10 s of a turning manoeuvre in a current: the plant's RK4 against solve_ivp on the
    NumPy model (the heading sweeps more than half a turn, so nu_c rotates through both body axes)."""
    model = VesselModel()
    step = model.rk4_step(0.05, 2)
    x0 = np.array([1.0, -2.0, 0.4, 0.3, 0.05, 0.6])
    tau = np.array([1.0, 0.2, 0.6])
    v_c = np.array([0.15, -0.1])
    x = x0.copy()
    for _ in range(200):
        x = np.asarray(step(x, tau, [0, 0, 0], v_c)).ravel()
    ref = solve_ivp(lambda t, z: numpy_xdot(SET_B, z, tau, v_c=v_c), (0, 10), x0, rtol=1e-11, atol=1e-12)
    assert abs(ref.y[2, -1] - x0[2]) > np.pi
    np.testing.assert_allclose(x, ref.y[:, -1], atol=1e-6)


def test_vessel_spinning_in_a_current_drifts_with_it():
    """Known answer: a vessel that spins at constant r_0 with no motion relative to the water
    (nu_r = [0, 0, r_0], held by the force that balances C(nu_r) nu_r + D(nu_r) nu_r) drifts
    with the current. Its centre moves at v_c in NED, psi = psi_0 + r_0 t, and its body
    velocity is nu = R(psi)^T [v_c; 0] + [0, 0, r_0], which rotates in the body frame: this is
    exactly the rotating-current term's work."""
    p = SET_B
    model = VesselModel(p)
    r0, psi0, T = 0.5, 0.3, 8.0
    v_c = np.array([0.06, -0.04])
    nu_r = np.array([0.0, 0.0, r0])
    _, C, D = numpy_matrices(p, nu_r)
    tau = C @ nu_r + D @ nu_r

    def nu_of(psi):
        c, s = np.cos(psi), np.sin(psi)
        return np.array([c * v_c[0] + s * v_c[1], -s * v_c[0] + c * v_c[1], r0])

    x = np.concatenate([[0.0, 0.0, psi0], nu_of(psi0)])
    step = model.rk4_step(0.01)
    for _ in range(int(round(T / 0.01))):
        x = np.asarray(step(x, tau, [0, 0, 0], v_c)).ravel()
    # RK4's own error on a 0.01 s step is far below the 1e-6 tolerance; a wrong current term
    # moves the vessel by centimetres over the run.
    np.testing.assert_allclose(x[:2], v_c * T, atol=1e-6)
    assert x[2] == pytest.approx(psi0 + r0 * T, abs=1e-6)
    np.testing.assert_allclose(x[3:], nu_of(psi0 + r0 * T), atol=1e-6)


def test_plant_hold_equals_repeated_steps():
    """The simulator's mapaccum plant equals n_hold single RK4 steps with rotated NED force."""
    p = SET_B
    F5 = plant_step_function(p, 0.01, 2, 5)
    step = VesselModel(p).rk4_step(0.01, 2)
    rng = np.random.default_rng(3)
    x0 = rng.uniform(-0.5, 0.5, 6)
    tau = np.array([0.5, -0.2, 0.1])
    W = rng.uniform(-0.3, 0.3, (8, 5))
    X = np.asarray(F5(x0, tau, W))
    x = x0
    for k in range(5):
        c, s = np.cos(x[2]), np.sin(x[2])
        delta = W[0:3, k] + np.array([c * W[3, k] + s * W[4, k], -s * W[3, k] + c * W[4, k], W[5, k]])
        x = np.asarray(step(x, tau, delta, W[6:8, k])).ravel()
        np.testing.assert_allclose(X[:, k], x, atol=1e-13)


def test_bad_model_input():
    with pytest.raises(ValueError, match="VesselModel.params must be a VesselParams"):
        VesselModel({"m": 23.8})
    with pytest.raises(ValueError, match=r"VesselModel.rk4_step.dt must be in \(0, inf\); got -0.1"):
        VesselModel().rk4_step(-0.1)
    with pytest.raises(ValueError, match=r"n_sub must be an integer"):
        VesselModel().rk4_step(0.1, 0)


def test_wrap_scalar_and_array_paths_agree():
    from usvopt.angles import wrap

    a = np.concatenate([np.linspace(-20, 20, 2001), [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0]])
    arr = wrap(a)
    sca = np.array([wrap(float(v)) for v in a])
    np.testing.assert_allclose(arr, sca, atol=1e-12)
    assert np.all(arr > -np.pi) and np.all(arr <= np.pi)
    assert wrap(-np.pi) == np.pi and wrap(np.float64(-np.pi)) == np.pi


def test_fastfunction_matches_casadi_call():
    import casadi as ca

    from usvopt.fastcall import FastFunction

    x = ca.SX.sym("x", 3)
    W = ca.SX.sym("W", 2, 3)
    f = ca.Function("f", [x, W], [ca.mtimes(W, x), ca.sum1(x)])
    ff = FastFunction(f)
    rng = np.random.default_rng(0)
    for _ in range(5):
        xv, Wv = rng.normal(size=3), rng.normal(size=(2, 3))
        a, b = ff(xv, Wv)
        np.testing.assert_allclose(a, Wv @ xv)
        assert b.shape == (1,) and b[0] == pytest.approx(xv.sum())
    a, _ = ff(xv.reshape(3, 1), Wv)  # a column is accepted for a vector input
    np.testing.assert_allclose(a, Wv @ xv)


def test_fastfunction_evaluates_inputs_written_in_place():
    """The in-place path (inputs, evaluate, outputs) gives __call__'s outputs, and evaluates
    what was written into the buffers, not a copy taken earlier."""
    import casadi as ca

    from usvopt.fastcall import FastFunction

    x = ca.SX.sym("x", 4)
    f = ca.Function("f", [x], [ca.vertcat(ca.sumsqr(x), x[0] * x[3])])
    ff = FastFunction(f)
    buf = ff.inputs[0]
    rng = np.random.default_rng(1)
    for _ in range(3):
        xv = rng.normal(size=4)
        buf[:] = xv
        ff.evaluate()
        got = ff.outputs[0].copy()
        np.testing.assert_array_equal(got, ff(xv))
        assert got[0] == pytest.approx(xv @ xv) and got[1] == pytest.approx(xv[0] * xv[3])
    buf[0] = 2.0
    ff.evaluate()
    assert ff.outputs[0][1] == pytest.approx(2.0 * buf[3])


def test_symbolic_model_takes_p_as_last_input_and_numeric_does_not():
    num, sym = VesselModel(), VesselModel(symbolic="SX")
    assert num.f.name_in() == ["x", "tau", "delta"] and num.p is None
    assert sym.f.name_in() == ["x", "tau", "delta", "p"] and sym.f.size_in(3) == (23, 1)
    assert sym.rk4_step(0.1).name_in()[-1] == "p"
    np.testing.assert_array_equal(sym.p_values, SET_B.vector())
