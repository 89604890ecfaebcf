"""The sliding-mode family's laws against independent NumPy transcriptions of usvopt/README.md §4,
zeta_dot by AD against finite differences, the GL memory, the adaptation options, parameters."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.special import binom, gamma as Gamma

import controllers
from controllers.aptsmc import APTSMC, inner_slope, xi_expr, zeta_expr
from controllers.asmc import ASMC
from controllers.fsmc import FSMC, GLMemory, gl_weights
from controllers.nftsmc import NFTSMC
from controllers.smc import BARE, sig, sig_c1
from usvopt.errordyn import ErrorDynamics
from usvopt.interface import Observation
from usvopt.model import VesselModel

DT = 0.01
MODEL = VesselModel()


def sgn(x):
    return np.sign(x)


def sigp(x, p):
    return np.abs(x) ** p * np.sign(x)


def sigp_c1(x, p, delta):
    """NumPy transcription of controllers.smc.sig_c1 (the article's F construction)."""
    if delta == 0:
        return sigp(x, p)
    r1, r2 = (2 - p) * delta ** (p - 1), -(1 - p) * delta ** (p - 2)
    return np.where(np.abs(x) > delta, sigp(x, p), r1 * x + r2 * x * np.abs(x))


# ---------------------------------------------------------------- NumPy transcriptions (usvopt/README.md §4)
def np_aptsmc(x1, x2, K, p):
    T1, T2, k1, k2, a1, a2, b1, b2, sg = (p[n] for n in ("T1", "T2", "k1", "k2", "a1", "a2", "b1", "b2", "sigma"))
    c1 = math.pi / (2 * k1 * T1 * math.sqrt(a1 * b1))
    r1, r2 = (1 + k1) * sg ** (-k1), -k1 * sg ** (-1 - k1)
    ax = np.abs(x1)
    F = np.where(ax > sg, ax ** (1 - k1) * sgn(x1), r1 * x1 + r2 * x1**2 * sgn(x1))
    # Hand derivative (article eq. 13 for F), independent of CasADi's AD.
    Fd = np.where(ax > sg, (1 - k1) * np.maximum(ax, 1e-300) ** (-k1) * x2, (r1 + 2 * r2 * ax) * x2)
    zeta = c1 * (2 ** (k1 / 2) * a1 * F + 2 ** (-k1 / 2) * b1 * ax ** (1 + k1) * sgn(x1) + 2 * math.sqrt(a1 * b1) * x1)
    zeta_dot = c1 * (2 ** (k1 / 2) * a1 * Fd + 2 ** (-k1 / 2) * b1 * (1 + k1) * ax**k1 * x2 + 2 * math.sqrt(a1 * b1) * x2)
    s = x2 + zeta
    c2 = math.pi / (2 * k2 * T2 * math.sqrt(a2 * b2))
    xi = c2 * (2 ** (k2 / 2) * a2 * sigp_c1(s, 1 - k2, p.get("delta", 0.0))
               + 2 ** (-k2 / 2) * b2 * np.abs(s) ** (1 + k2) * sgn(s) + 2 * math.sqrt(a2 * b2) * s)
    return -zeta_dot - xi - K * sgn(s), s, p["b"]


def np_asmc(x1, x2, K, p):
    s = x2 + p["lam"] * x1
    return -p["lam"] * x2 - p["k"] * s - K * sgn(s), s, p["gamma"]


def np_nftsmc(x1, x2, K, p):
    al, be, g1, g2 = p["alpha"], p["beta"], p["g1"], p["g2"]
    s = x1 + al * sigp(x1, g1) + be * sigp(x2, g2)
    a = (-(1 / (be * g2)) * sigp(x2, 2 - g2) * (1 + al * g1 * np.abs(x1) ** (g1 - 1))
         - p["k1"] * s - p["k2"] * sigp_c1(s, p["rho"], p.get("delta", 0.0)) - K * sgn(s))
    return a, s, p["gamma"]


def np_fsmc(x1, x2, K, p, past, h):
    """past: list of past samples, newest first (x1_{n-1}, x1_{n-2}, ...)."""
    al = p["alpha"]
    hist = np.vstack([x1[None, :], past])                   # j = 0, 1, 2, ...
    n = len(hist)
    w_int = np.array([(-1) ** j * binom(al - 1, j) for j in range(n)])
    w_der = np.array([(-1) ** j * binom(al, j) for j in range(n)])
    d_int = h ** (1 - al) * w_int @ hist
    d_der = h ** (-al) * w_der @ hist
    s = x2 + p["l1"] * x1 + p["l2"] * d_int
    a = -p["l1"] * x2 - p["l2"] * d_der - p["k"] * s - K * sgn(s)
    return a, s, p["gamma"]


CASES = {
    "aptsmc": (APTSMC, np_aptsmc, dict(T1=1.3, T2=0.8, k1=0.3, k2=0.4, a1=2.0, a2=1.5, b1=1.0, b2=0.7, b=0.8, sigma=0.05)),
    "asmc": (ASMC, np_asmc, dict(lam=0.7, k=1.3, gamma=0.4)),
    "nftsmc": (NFTSMC, np_nftsmc, dict(alpha=0.8, beta=1.7, g1=2.2, g2=1.4, k1=0.6, k2=0.3, rho=0.6, K=0.05, gamma=0.3)),
}


def random_states(rng, n):
    """Error states covering both sides of sigma, large and tiny values, both signs."""
    mag = 10.0 ** rng.uniform(-3, 0.7, size=(n, 2, 3))
    return mag * rng.choice([-1.0, 1.0], size=(n, 2, 3))


@pytest.mark.parametrize("name", list(CASES))
def test_bare_error_law_matches_numpy_transcription(name):
    cls, ref, params = CASES[name]
    ctrl = cls(MODEL, DT, **params, **BARE)
    rng = np.random.default_rng(7)
    for x1, x2 in random_states(rng, 200):
        K = rng.uniform(0, 0.2, 3)
        a, s, K_next = (np.asarray(v).ravel() for v in ctrl.error_law(x1, x2, K, 0.0))
        a_ref, s_ref, gain = ref(x1, x2, K, params)
        np.testing.assert_allclose(s, s_ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(a, a_ref, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(K_next, K + DT * gain * np.abs(s_ref), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["aptsmc", "nftsmc"])
def test_regularised_error_law_matches_numpy_transcription(name):
    """delta > 0 (all else bare): CasADi law vs NumPy, with s both inside and outside delta."""
    cls, ref, params = CASES[name]
    params = {**params, "delta": 0.2}
    ctrl = cls(MODEL, DT, **{**BARE, **params})
    rng = np.random.default_rng(17)
    inside = 0
    for x1, x2 in random_states(rng, 300):
        K = rng.uniform(0, 0.2, 3)
        a, s, _ = (np.asarray(v).ravel() for v in ctrl.error_law(x1, x2, K, 0.0))
        a_ref, s_ref, _ = ref(x1, x2, K, params)
        np.testing.assert_allclose(s, s_ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(a, a_ref, rtol=1e-9, atol=1e-10)
        inside += int(np.sum(np.abs(s) <= 0.2))
    assert inside > 20                                   # the polynomial branch was exercised


@pytest.mark.parametrize("name", ["aptsmc", "nftsmc"])
def test_regularisation_changes_the_law_only_inside_delta(name):
    cls, _, params = CASES[name]
    delta = 0.05
    reg = cls(MODEL, DT, **params, **{**BARE, "delta": delta})
    bare = cls(MODEL, DT, **params, **BARE)
    rng = np.random.default_rng(23)
    n_in = n_out = 0
    for x1, x2 in random_states(rng, 300):
        K = rng.uniform(0, 0.2, 3)
        a_r, s_r, _ = (np.asarray(v).ravel() for v in reg.error_law(x1, x2, K, 0.0))
        a_b, s_b, _ = (np.asarray(v).ravel() for v in bare.error_law(x1, x2, K, 0.0))
        np.testing.assert_array_equal(s_r, s_b)
        out = np.abs(s_b) > delta
        # Elementwise laws: outside delta the channel's command is bit for bit the bare one.
        np.testing.assert_array_equal(a_r[out], a_b[out])
        inner = ~out & (np.abs(s_b) > 1e-6)
        assert np.all(a_r[inner] != a_b[inner])
        n_in += int(inner.sum())
        n_out += int(out.sum())
    assert n_in > 10 and n_out > 10


@pytest.mark.parametrize("p", [0.3, 0.5, 0.7, 0.95])
@pytest.mark.parametrize("delta", [1e-3, 0.05, 2.0])
def test_sig_c1_value_and_slope_continuous_at_delta(p, delta):
    x = ca.SX.sym("x")
    y = sig_c1(x, p, delta)
    f = ca.Function("f", [x], [y, ca.jacobian(y, x)])
    for side in (-1.0, 1.0):
        lo = [float(v) for v in f(side * delta * (1 - 1e-10))]
        hi = [float(v) for v in f(side * delta * (1 + 1e-10))]
        assert lo[0] == pytest.approx(side * delta ** p, rel=1e-8)
        assert hi[0] == pytest.approx(lo[0], rel=1e-8)
        assert lo[1] == pytest.approx(p * delta ** (p - 1), rel=1e-7)   # the slope of sig^p
        assert hi[1] == pytest.approx(lo[1], rel=1e-7)
    # AD derivative against central differences inside, outside and near the junction.
    for u in (1e-6, 0.1, 0.5, 0.999, 1.001, 1.5, 10.0):
        for side in (-1.0, 1.0):
            xv = side * u * delta
            h = 1e-6 * u * delta
            fd = (float(f(xv + h)[0]) - float(f(xv - h)[0])) / (2 * h)
            assert float(f(xv)[1]) == pytest.approx(fd, rel=1e-5)
    # Finite slope at 0, (2 - p) delta^(p-1), where sig^p's is infinite; odd; monotone; below
    # |x|^p in magnitude inside delta; identical to sig^p outside.
    assert float(f(0.0)[1]) == pytest.approx((2 - p) * delta ** (p - 1), rel=1e-12)
    xs = np.linspace(-3 * delta, 3 * delta, 2001)
    ys = np.asarray(f.map(len(xs))(xs[None, :])[0]).ravel()
    np.testing.assert_allclose(ys, -ys[::-1], atol=1e-15)
    assert np.all(np.diff(ys) > 0)
    inside = np.abs(xs) <= delta
    assert np.all(np.abs(ys[inside]) <= np.abs(xs[inside]) ** p * (1 + 1e-12))
    out = ~inside
    bare = ca.Function("bare", [x], [sig(x, p)])
    np.testing.assert_array_equal(ys[out], np.asarray(bare.map(int(out.sum()))(xs[out][None, :])).ravel())
    np.testing.assert_allclose(ys, sigp_c1(xs, p, delta), rtol=1e-13, atol=1e-300)


def test_sig_c1_with_zero_delta_is_the_bare_power_and_F_is_sig_c1():
    x = ca.SX.sym("x")
    bare = ca.Function("b", [x], [sig(x, 0.7)])
    reg0 = ca.Function("r", [x], [sig_c1(x, 0.7, 0.0)])
    for v in (-2.0, -1e-5, 0.0, 1e-5, 2.0):
        assert float(bare(v)) == float(reg0(v))
    # zeta's F(x1) of the article is the same construction, p = 1 - k1, radius sigma.
    k1, sigma, T1, a1, b1 = 0.3, 0.02, 1.0, 2.0, 1.0
    c = math.pi / (2 * k1 * T1 * math.sqrt(a1 * b1))
    z = ca.Function("z", [x], [zeta_expr(x, T1=T1, k1=k1, a1=a1, b1=b1, sigma=sigma)])
    for v in np.linspace(-3 * sigma, 3 * sigma, 41):
        expect = c * (2 ** (k1 / 2) * a1 * sigp_c1(v, 1 - k1, sigma) + 2 ** (-k1 / 2) * b1 * sigp(v, 1 + k1)
                      + 2 * math.sqrt(a1 * b1) * v)
        assert float(z(v)) == pytest.approx(expect, rel=1e-12, abs=1e-15)


def test_terms_sum_to_the_law_and_xi_terms_to_xi_expr():
    ctrl = APTSMC(MODEL, DT, delta=0.1)
    p = ctrl.params
    assert ctrl.term_names == ("zeta_dot", "xi_frac", "xi_sup", "xi_lin", "switch")
    rng = np.random.default_rng(2)
    s_sym = ca.SX.sym("s", 3)
    xi = ca.Function("xi", [s_sym], [xi_expr(s_sym, T2=p.T2, k2=p.k2, a2=p.a2, b2=p.b2, delta=p.delta)])
    for x1, x2 in random_states(rng, 30):
        K = rng.uniform(0, 0.1, 3)
        *terms, s = (np.asarray(v).ravel() for v in ctrl.error_terms(x1, x2, K))
        a, s_law, _ = (np.asarray(v).ravel() for v in ctrl.error_law(x1, x2, K, 0.0))
        np.testing.assert_allclose(sum(terms), a, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(s, s_law)
        np.testing.assert_allclose(terms[1] + terms[2] + terms[3], -np.asarray(xi(s)).ravel(), rtol=1e-12, atol=1e-14)


def test_bare_options_switch_the_regularisation_off():
    assert BARE["delta"] == 0.0
    assert controllers.make("aptsmc", MODEL, DT, **BARE).params.delta == 0.0
    assert controllers.make("aptsmc", MODEL, DT).params.delta > 0.0      # on by default
    assert controllers.make("nftsmc", MODEL, DT).params.delta > 0.0


def test_bare_fsmc_matches_numpy_transcription():
    params = dict(l1=0.6, l2=0.4, alpha=0.35, k=1.1, K=0.03, gamma=0.2, memory=0.2)
    ctrl = FSMC(MODEL, DT, **params, **BARE)
    rng = np.random.default_rng(3)
    n_mem = ctrl.memory.n
    past = []                                   # newest first
    for step in range(3 * n_mem):               # past the memory's length, several times
        x1, x2 = random_states(rng, 1)[0] * 0.3
        K = rng.uniform(0, 0.2, 3)
        a, s, K_next = (np.asarray(v).ravel() for v in ctrl.error_law(x1, x2, K, 0.0, *ctrl._extra_args()))
        a_ref, s_ref, gain = np_fsmc(x1, x2, K, params, np.array(past[:n_mem]).reshape(-1, 3), DT)
        np.testing.assert_allclose(s, s_ref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a, a_ref, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(K_next, K + DT * gain * np.abs(s_ref), rtol=1e-12)
        ctrl.mem = ctrl.memory.shifted(ctrl.mem, x1)
        past.insert(0, x1)
    assert ctrl.mem.shape == (3 * n_mem,)


@pytest.mark.parametrize("name", list(CASES) + ["fsmc"])
def test_full_law_is_the_error_law_through_the_shared_force_map(name):
    """tau of the full Function = ErrorDynamics.tau_from_accel(a) with a from the error law,
    at random vessel states and references (heading error across the wrap included)."""
    cls, params = (FSMC, {}) if name == "fsmc" else (CASES[name][0], CASES[name][2])
    ctrl = cls(MODEL, DT, **params)
    ed = ErrorDynamics(MODEL)
    rng = np.random.default_rng(11)
    for _ in range(50):
        x = np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-0.5, 0.5, 3)])
        ref = [np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi, 1)]),
               rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.1, 0.1, 3)]
        K = rng.uniform(0, 0.1, 3)
        extra = ctrl._extra_args()
        tau, K_next, s, x1, sat = ctrl.law(x, *ref, np.full(3, np.inf), K, *extra)
        e1, e2 = ed.errors(x, *ref)
        a, s_e, K_e = ctrl.error_law(e1, e2, K, 0.0, *extra)
        np.testing.assert_allclose(np.asarray(x1).ravel(), np.asarray(e1).ravel(), atol=1e-14)
        assert abs(float(np.asarray(e1).ravel()[2])) <= np.pi
        np.testing.assert_allclose(np.asarray(tau), np.asarray(ed.tau_from_accel(x, *ref, a)), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(np.asarray(s), np.asarray(s_e), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(np.asarray(K_next), np.asarray(K_e), rtol=1e-12)
        assert float(sat) == 0.0


# ---------------------------------------------------------------- zeta, F and the sampling limit
@pytest.mark.parametrize("sigma", [1e-3, 0.05])
def test_zeta_dot_by_ad_matches_finite_differences_both_sides_of_sigma(sigma):
    p = dict(T1=1.0, k1=0.3, a1=2.0, b1=1.0, sigma=sigma)
    x1, x2 = ca.SX.sym("x1", 3), ca.SX.sym("x2", 3)
    z = zeta_expr(x1, **p)
    zeta = ca.Function("zeta", [x1], [z])
    zeta_dot = ca.Function("zeta_dot", [x1, x2], [ca.jtimes(z, x1, x2)])
    v = np.array([0.7, -1.3, 0.4])
    for side in (1 - 1e-3, 1 + 1e-3, 0.3, 3.0, 100.0):
        x = np.array([1.0, -1.0, 1.0]) * sigma * side
        h = 1e-7 * sigma
        fd = (np.asarray(zeta(x + h * v)) - np.asarray(zeta(x - h * v))).ravel() / (2 * h)
        ad = np.asarray(zeta_dot(x, v)).ravel()
        np.testing.assert_allclose(ad, fd, rtol=1e-6)
    # The law's own zeta_dot (through APTSMC's error law, xi removed) is the same AD value.
    ctrl = APTSMC(MODEL, DT, **p, **BARE)
    x = np.array([sigma * 0.999, -sigma * 1.001, 2.0])
    a, s, _ = ctrl.error_law(x, v, np.zeros(3), 0.0)
    xi = ca.Function("xi", [x2], [xi_expr(x2, T2=1.0, k2=0.3, a2=2.0, b2=1.0)])
    np.testing.assert_allclose(-np.asarray(a) - np.asarray(xi(s)), np.asarray(zeta_dot(x, v)), rtol=1e-12)


def test_F_and_its_slope_continuous_at_sigma():
    sigma = 0.02
    x = ca.SX.sym("x")
    z = zeta_expr(x, T1=1.0, k1=0.3, a1=2.0, b1=1.0, sigma=sigma)
    f = ca.Function("f", [x], [z, ca.jacobian(z, x)])
    lo, hi = f(sigma * (1 - 1e-9)), f(sigma * (1 + 1e-9))
    assert float(lo[0]) == pytest.approx(float(hi[0]), rel=1e-7)
    assert float(lo[1]) == pytest.approx(float(hi[1]), rel=1e-6)
    assert float(f(0.0)[1]) == pytest.approx(inner_slope(sigma=sigma), rel=1e-12)


def test_default_sigma_below_the_sampling_chatter_limit():
    p = APTSMC(MODEL, DT).params
    assert inner_slope(T1=p.T1, k1=p.k1, a1=p.a1, b1=p.b1, sigma=p.sigma) * DT < 2.0
    assert inner_slope(sigma=1e-3) == pytest.approx(95.3, abs=0.1)   # usvopt/README.md §4: the inner slope bounds sigma


# ---------------------------------------------------------------- Grunwald-Letnikov memory
@pytest.mark.parametrize("q", [-0.65, -0.3, 0.3, 0.8])
def test_gl_weights_closed_form(q):
    w = gl_weights(q, 60)
    ref = np.array([(-1) ** j * binom(q, j) for j in range(60)])
    np.testing.assert_allclose(w, ref, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.8])
def test_gl_memory_fractional_derivative_and_integral_of_t(alpha):
    """D^alpha t = t^(1-alpha) / Gamma(2-alpha), D^(alpha-1) t = t^(2-alpha) / Gamma(3-alpha)
    (lower terminal 0); GL is first-order accurate in h."""
    h = 1e-3
    n_steps = 2000
    mem = GLMemory((alpha - 1.0, alpha), h, n=n_steps + 10, dim=1)
    for k in range(n_steps):
        mem.push([k * h])
    t = n_steps * h
    d = mem.derivative([t]).ravel()
    assert d[0] == pytest.approx(t ** (2 - alpha) / Gamma(3 - alpha), rel=2e-3)
    assert d[1] == pytest.approx(t ** (1 - alpha) / Gamma(2 - alpha), rel=2e-3)


def test_gl_memory_is_a_fixed_short_memory():
    rng = np.random.default_rng(0)
    n, h, q = 37, 0.01, -0.4
    mem = GLMemory((q,), h, n=n, dim=3)
    xs = rng.standard_normal((5 * n + 3, 3))
    w = gl_weights(q, n + 1)
    for k, x in enumerate(xs):
        mem.push(x)
        assert mem.state.shape == (3 * n,)
        last = xs[max(0, k - n + 1):k + 1][::-1]              # newest first, at most n
        expect = h ** (-q) * (w[1:1 + len(last)] @ last)
        np.testing.assert_allclose(mem.past[0], expect, rtol=1e-12, atol=1e-13)
    mem.reset()
    assert not mem.past.any()


def test_fsmc_memory_length_follows_period():
    c = FSMC(MODEL, DT, memory=2.0, period_steps=2)
    assert c.memory.n == 100 and c.memory.h == pytest.approx(0.02)


# ---------------------------------------------------------------- adaptation options
def _obs(x, tau_max, eta_d=np.zeros(3)):
    z = np.zeros(3)
    return Observation(t=0.0, x=np.asarray(x, float), eta_d=eta_d, eta_d_dot=z, eta_d_ddot=z,
                       reference=None, obstacles=None, tau_applied=z, tau_max=np.asarray(tau_max, float))


@pytest.mark.parametrize("name", ["aptsmc", "asmc"])
def test_adaptation_frozen_while_saturated(name):
    far = [3.0, -2.0, 0.5, 0, 0, 0]                      # a large error: the command saturates
    for freeze, lim, grows in [(True, [2, 1.5, 1.5], False), (False, [2, 1.5, 1.5], True),
                               (True, [np.inf] * 3, True)]:
        c = controllers.make(name, MODEL, DT, adapt_freeze=freeze, K_max=None, adapt_deadzone=0.0)
        c.reset()
        K0 = c.K_hat.copy()
        cmd = c.step(_obs(far, lim))
        assert cmd.info["saturated"] == (1.0 if np.isfinite(lim[0]) else 0.0)
        assert np.all(c.K_hat > K0) == grows and (grows or np.array_equal(c.K_hat, K0))


def test_leakage_bounds_K_under_noise_and_deadzone_ignores_it():
    rng = np.random.default_rng(5)
    noise = rng.normal(0, 0.01, (20000, 2, 3))           # 200 s of pure measurement noise
    ctrl_plain = ASMC(MODEL, DT, lam=1.0, k=1.0, gamma=1.0, K_max=None, adapt_freeze=False, adapt_deadzone=0.0)
    ctrl_leak = ASMC(MODEL, DT, lam=1.0, k=1.0, gamma=1.0, K_max=None, adapt_freeze=False, adapt_leakage=0.5,
                     adapt_deadzone=0.0)
    ctrl_dz = ASMC(MODEL, DT, lam=1.0, k=1.0, gamma=1.0, K_max=None, adapt_freeze=False, adapt_deadzone=0.1)
    Ks = {}
    n1, n2 = noise[:, 0].T, noise[:, 1].T
    for key, c in (("plain", ctrl_plain), ("leak", ctrl_leak), ("dz", ctrl_dz)):
        # The step recursion K_{k+1} = error_law(..., K_k) over the whole record in one call.
        run = c.error_law.mapaccum("run", len(noise), [2], [2])
        _, s, K = run(n1, n2, np.zeros(3), np.zeros((1, len(noise))))
        Ks[key] = np.asarray(K)[:, -1]
    s_max = float(np.max(np.abs(np.asarray(s))))
    # Without leakage K integrates |s| ~ 0.016 for 200 s; with it K <= gamma s_max / leakage.
    assert np.all(Ks["plain"] > 2.0)
    assert np.all(Ks["leak"] <= 1.0 * s_max / 0.5) and np.all(Ks["leak"] < 0.1)
    assert np.all(Ks["dz"] == 0.0)


def test_K_max_projection():
    c = ASMC(MODEL, DT, gamma=1e4, K_max=0.07, adapt_freeze=False)
    assert c.params.K_max == (0.07, 0.07, 0.07)
    _, _, K = c.error_law(np.ones(3), np.ones(3), np.zeros(3), 0.0)
    np.testing.assert_allclose(np.asarray(K).ravel(), 0.07)
    c = ASMC(MODEL, DT, gamma=1e4, K_max=[0.07, 0.02, 0.4], adapt_freeze=False)
    _, _, K = c.error_law(np.ones(3), np.ones(3), np.zeros(3), 0.0)
    np.testing.assert_allclose(np.asarray(K).ravel(), [0.07, 0.02, 0.4])
    # A fixed switching gain above K_max is not cut by the projection.
    f = NFTSMC(MODEL, DT, K=0.25, gamma=0.0, K_max=0.1)
    _, _, K = f.error_law(np.ones(3), np.ones(3), np.full(3, 0.25), 0.0)
    np.testing.assert_allclose(np.asarray(K).ravel(), 0.25)


@pytest.mark.parametrize("boundary, expect", [("none", [-1, 0, 1, 1]), ("sat", [-1, 0, 0.5, 1]),
                                              ("tanh", [np.tanh(-4), 0, np.tanh(0.5), np.tanh(4)])])
def test_boundary_layer_options(boundary, expect):
    c = ASMC(MODEL, DT, lam=1.0, k=0.0, K0=1.0, boundary=boundary, phi=0.1, gamma=0.0)
    s = np.array([-0.4, 0.0, 0.05, 0.4])
    for si, e in zip(s, expect):
        a, s_out, _ = c.error_law(np.zeros(3), np.full(3, si), np.ones(3), 0.0)
        # a = -lam x2 - k s - K sw(s) with x1 = 0, k = 0: sw(s) = -(a + x2).
        np.testing.assert_allclose(-(np.asarray(a).ravel() + si), e, atol=1e-12)


def test_reset_restores_K_and_memory():
    c = FSMC(MODEL, DT, gamma=1.0, K=0.02, adapt_freeze=False)
    for _ in range(5):
        c.step(_obs([1.0, 1.0, 0.3, 0, 0, 0], [np.inf] * 3))
    assert np.all(c.K_hat > 0.02) and c.mem.any() and np.any(c._extra_args())
    np.testing.assert_array_equal(c.memory.samples(c.mem)[-2:], [[1.0, 1.0, 0.3]] * 2)  # the last errors
    c.reset(seed=3)
    np.testing.assert_array_equal(c.K_hat, 0.02)
    assert not c.mem.any() and not np.any(c._extra_args())


# ---------------------------------------------------------------- parameters
@pytest.mark.parametrize("name, kw, msg", [
    ("aptsmc", {"k1": 1.5}, r"APTSMCParams.k1 must be in \(0, 1\); got 1.5"),
    ("aptsmc", {"T2": 0.0}, r"APTSMCParams.T2 must be in \(0, inf\); got 0.0"),
    ("aptsmc", {"sigma": -1e-3}, r"APTSMCParams.sigma must be in \(0, inf\); got -0.001"),
    ("aptsmc", {"b": -1.0}, r"APTSMCParams.b must be in \[0, inf\); got -1.0"),
    ("aptsmc", {"delta": -0.1}, r"APTSMCParams.delta must be in \[0, inf\); got -0.1"),
    ("nftsmc", {"delta": float("nan")}, r"NFTSMCParams.delta must be in \[0, inf\); got nan"),
    ("aptsmc", {"boundary": "smooth"}, r"APTSMCParams.boundary must be one of 'none', 'sat', 'tanh'; got 'smooth'"),
    ("asmc", {"lam": 0.0}, r"ASMCParams.lam must be in \(0, inf\); got 0.0"),
    ("asmc", {"phi": 0.0}, r"ASMCParams.phi must be in \(0, inf\); got 0.0"),
    ("asmc", {"K_max": -0.1}, r"ASMCParams.K_max must be in \(0, inf\); got -0.1"),
    ("asmc", {"K_max": (0.1, 0.0, 0.5)}, r"ASMCParams.K_max\[1\] must be in \(0, inf\); got 0.0"),
    ("asmc", {"K_max": (0.1, 0.5)}, r"ASMCParams.K_max must have shape \(3,\); got shape \(2,\)"),
    ("asmc", {"adapt_freeze": 1}, r"ASMCParams.adapt_freeze must be True or False; got 1"),
    ("nftsmc", {"g2": 2.0}, r"NFTSMCParams.g2 must be in \(1, 2\); got 2.0"),
    ("nftsmc", {"g1": 1.2, "g2": 1.5}, r"NFTSMCParams.g1 must be in \(1.5, inf\); got 1.2"),
    ("nftsmc", {"rho": 1.0}, r"NFTSMCParams.rho must be in \(0, 1\); got 1.0"),
    ("fsmc", {"alpha": 1.0}, r"FSMCParams.alpha must be in \(0, 1\); got 1.0"),
    ("fsmc", {"memory": 0.0}, r"FSMCParams.memory must be in \(0, 600\]; got 0.0"),
    ("fsmc", {"period_steps": 0}, r"FSMCParams.period_steps must be an integer in \[1, inf\); got 0"),
])
def test_bad_parameters_raise_naming_field_range_value(name, kw, msg):
    with pytest.raises(ValueError, match=msg):
        controllers.make(name, MODEL, DT, **kw)


def test_unknown_parameter_lists_valid_ones():
    with pytest.raises(ValueError, match=r"APTSMC: unknown parameter 'kappa1'; valid parameters: .*T1, T2, k1"):
        controllers.make("aptsmc", MODEL, DT, kappa1=0.3)


def test_gl_sums_equal_the_matrix_product_of_samples_and_weights_bit_for_bit():
    """The dot products accumulate from the oldest sample to the newest, as CasADi's matrix
    product does, so replacing one by the other never changes a closed loop's bits."""
    mem = GLMemory((-0.7, 0.3), 0.01, n=50, dim=3)
    buf = np.random.default_rng(5).standard_normal(mem.size)
    X = ca.MX.sym("X", mem.n, mem.dim)
    product = ca.Function("p", [X], [ca.mtimes(X.T, ca.DM(mem._w_past.T))])
    expect = np.array(product(mem.samples(buf))).T          # (n_orders, dim)
    np.testing.assert_array_equal(mem.past_of(buf), expect)
