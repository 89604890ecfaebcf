"""Sliding-mode controllers on the vessel, and APTSMC's exact nominal settling times.

Closed loop: each SMC of Table 5 tracks the wave path of ``wave-v1`` (its constant complex
disturbance and actuator limits, no obstacles, no sensor noise) and stays inside the scenario's
settling band once settled.

Exact settling: on the nominal error dynamics (Theorem 1's system x1_dot = x2, x2_dot = a, no
disturbance, K_hat = 0, the article's bare fractional power) both phases of APTSMC have closed
forms. For g(x) = c (2^(k/2) a |x|^(1-k) sgn x + 2^(-k/2) b |x|^(1+k) sgn x + 2 sqrt(ab) x),
c = pi / (2 k T sqrt(ab)) (zeta of eq. 9-10 outside sigma, xi of eq. 16), the flow x_dot = -g(x)
has, with V = x^2 / 2 and w = V^(k/2),

    V_dot = -2 c V^(1 - k/2) (sqrt(a) + sqrt(b) w)^2,   so   w_dot = -k c (sqrt(a) + sqrt(b) w)^2

and 1 / (sqrt(a) + sqrt(b) w) grows at the constant rate sqrt(b) k c: the time from |x0| to
|x1| is (1 / (sqrt(a) + sqrt(b) w1) - 1 / (sqrt(a) + sqrt(b) w0)) / (sqrt(b) k c) (its limit
x0 -> inf, x1 -> 0 is 2 T / pi, the sharp bound of benchmarks/predefined_time.py). Reaching:
s_dot = -xi(s) exactly (the law cancels zeta_dot), so s follows this flow with (T2, k2, a2, b2).
Sliding: started on s = 0, x1_dot = -zeta(x1), the flow with (T1, k1, a1, b1) until |x1| = sigma.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import controllers
from usvopt import metrics, scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate

MODEL = VesselModel()
SMCS = ["aptsmc", "asmc", "nftsmc", "fsmc", "aptsmc-apf"]


# ------------------------------------------------------------------ tracking on the vessel
@pytest.fixture(scope="module")
def wave():
    return scenarios.make("wave-v1", duration=30.0)


@pytest.mark.parametrize("name", SMCS)
def test_smc_tracks_the_wave_path_on_the_vessel(name, wave):
    """Bound: after settling, the position error stays below the scenario's settling band
    (0.1 m), the practical-tracking criterion of Table 5's T_s. Settling cannot be fast here:
    the 0.78 m initial error closes at most at the actuators' accelerations, 2 N / 25.8 kg in
    surge and 1.5 N / 33.8 kg in sway, and a bang-bang closure of the 0.6 m sway part alone takes
    2 sqrt(0.6 m / 0.044 m/s^2), over 7 s; Theorem 1's T1 + 2 T2 holds only unsaturated and
    undisturbed. So the check starts at 20 s, over 2.5 times that kinematic minimum, and covers
    the last third of the run: a controller that only approached the path, or drifts off it
    under the disturbance, fails."""
    res = simulate(wave, controllers.make(name, MODEL, wave.dt), seed=0)
    assert res.ok, res.status
    e = res.position_error
    late = res.t >= 20.0
    assert e[late].max() < wave.settling_band
    m = metrics.evaluate(res, wave)
    assert m["settled"] == 1.0 and m["ts"] <= 20.0
    # Not trivially: the run starts well outside the band.
    assert e[0] > 5 * wave.settling_band


# ------------------------------------------------------------------ APTSMC exact settling
def _g(x, *, T, k, a, b):
    """The article's zeta (outside sigma) / xi, in NumPy, elementwise."""
    c = math.pi / (2.0 * k * T * math.sqrt(a * b))
    ax = np.abs(x)
    return c * np.sign(x) * (2.0 ** (k / 2) * a * ax ** (1 - k) + 2.0 ** (-k / 2) * b * ax ** (1 + k)
                             + 2.0 * math.sqrt(a * b) * ax)


def _flow_time(x0, x1, *, T, k, a, b):
    """Exact time of x_dot = -g(x) from |x0| to |x1| (0 < |x1| < |x0|), see the module docstring."""
    c = math.pi / (2.0 * k * T * math.sqrt(a * b))
    w0 = (np.square(x0) / 2.0) ** (k / 2)
    w1 = (np.square(x1) / 2.0) ** (k / 2)
    return (1.0 / (math.sqrt(a) + math.sqrt(b) * w1) - 1.0 / (math.sqrt(a) + math.sqrt(b) * w0)) \
        / (math.sqrt(b) * k * c)


def _crossing_times(ctrl, x1, x2, horizon, level, *, of):
    """Theorem 1's system in continuous time, x1_dot = x2, x2_dot = a(x1, x2) with the
    controller's own law (ctrl.error_law, K_hat = 0), integrated to 1e-10: the time at which
    |x1_i| (``of="x1"``) or |s_i| (``of="s"``) first falls to ``level``, per channel, and s(0).

    Continuous time, as the theorem: the sampled loop's O(h) error is not small here (the law
    commands hundreds of m/s^2 at the start of the reaching phase). The law is elementwise, so
    each channel runs alone (the others at rest at 0) and stops at its crossing."""
    from scipy.integrate import solve_ivp

    K = np.zeros(3)

    def law(z):
        a, s, _ = ctrl.error_law(z[:3], z[3:], K, 0.0)
        return np.asarray(a, dtype=float).ravel(), np.asarray(s, dtype=float).ravel()

    times = []
    for i in range(3):
        z0 = np.zeros(6)
        z0[i], z0[3 + i] = x1[i], x2[i]
        if of == "x1":
            event = lambda t, z, i=i: z[i] ** 2 - level ** 2
        else:
            event = lambda t, z, i=i: law(z)[1][i] ** 2 - level ** 2
        event.terminal, event.direction = True, -1.0
        sol = solve_ivp(lambda t, z: np.concatenate([z[3:], law(z)[0]]), (0.0, horizon), z0,
                        method="DOP853", rtol=1e-10, atol=1e-12, events=event)
        assert sol.status == 1, sol.message          # stopped at the crossing
        times.append(sol.t_events[0][0])
    return np.array(times), law(np.concatenate([x1, x2]))[1]


def _nominal(**kw):
    # K_hat = 0 and b = 0: no switching term; delta = 0: xi's fractional power is the article's.
    return controllers.make("aptsmc", MODEL, 0.01, b=0.0, K0=0.0, delta=0.0, **kw)


# Tolerance: the integration is accurate to about 1e-9 s, so the times agree to 1e-5 relative;
# halving any coefficient of zeta or xi moves them by percents.
REL = 1e-5


@pytest.mark.parametrize("T1", [1.0, 0.5])
def test_aptsmc_sliding_phase_takes_the_exact_time(T1):
    ctrl = _nominal(T1=T1)
    p = ctrl.params
    surf = dict(T=p.T1, k=p.k1, a=p.a1, b=p.b1)
    x1 = np.array([2.0, -0.5, 1.0])                  # [m, m, rad], all outside sigma
    x2 = -_g(x1, **surf)                             # on the article's surface: s = 0
    got, s0 = _crossing_times(ctrl, x1, x2, 2.0 * T1, p.sigma, of="x1")
    assert np.abs(s0).max() < 1e-9                   # the controller's s agrees: s(0) = 0
    want = _flow_time(x1, p.sigma, **surf)
    np.testing.assert_allclose(got, want, rtol=REL)
    # Not trivially: the times are a sizeable part of the sharp bound 2 T1 / pi.
    assert want.min() > 0.1 * 2 * T1 / math.pi


@pytest.mark.parametrize("T2", [1.0, 0.5])
def test_aptsmc_reaching_phase_takes_the_exact_time(T2):
    ctrl = _nominal(T2=T2)
    p = ctrl.params
    reach = dict(T=p.T2, k=p.k2, a=p.a2, b=p.b2)
    surf = dict(T=p.T1, k=p.k1, a=p.a1, b=p.b1)
    x1 = np.array([1.0, -1.0, 0.5])
    s0 = np.array([1.5, 0.8, -0.6])
    x2 = s0 - _g(x1, **surf)
    level = 1e-2
    got, s_start = _crossing_times(ctrl, x1, x2, 2.0 * T2, level, of="s")
    np.testing.assert_allclose(s_start, s0, rtol=1e-9)   # the controller's s(0) is the article's
    want = _flow_time(s0, level, **reach)
    np.testing.assert_allclose(got, want, rtol=REL)
    assert want.min() > 0.1 * 2 * T2 / math.pi
