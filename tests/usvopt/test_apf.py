"""The velocity-modulated APF layer: AD forces, sign conventions, decision logic, smoothness."""

import dataclasses

import numpy as np
import pytest

from usvopt.apf import MODE_OFF, MODE_PREDICTED, MODE_PROXIMITY, APFLayer, APFParams
from usvopt.obstacles import ObstacleSnapshot

N = 4


def _layer(**kw):
    return APFLayer(APFParams(max_obstacles=N, **kw), 0.01)


def _pad(P, V, r):
    """Obstacle arrays (n, 2), (n, 2), (n,) -> padded (2, N), (2, N), (1, N)."""
    n = len(r)
    Pp, Vp, rp = np.full((2, N), 1e6), np.zeros((2, N)), np.zeros((1, N))
    Pp[:, :n], Vp[:, :n], rp[0, :n] = np.asarray(P).T, np.asarray(V).T, r
    return Pp, Vp, rp


def _field_args(rng, prm):
    """A random point near three obstacles (one static, two moving), all repulsions on."""
    q = rng.uniform(-0.5, 0.5, 2)
    v = rng.uniform(-0.3, 0.3, 2)
    r = np.array([0.15, 0.5, 0.7])
    # Obstacles at clearances spread over the influence region and a little beyond it.
    ang = rng.uniform(-np.pi, np.pi, 3)
    dist = rng.uniform(0.2, prm.rho0_pred + 0.5, 3) + r + prm.usv_radius + prm.inflation
    P = q + np.c_[np.cos(ang), np.sin(ang)] * dist[:, None]
    V = np.array([[0.0, 0.0], rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)])
    Pp, Vp, rp = _pad(P, V, r)
    R = np.full((1, N), prm.rho0_pred)
    on = np.zeros((1, N))
    on[0, :3] = 1.0
    p_t = q + rng.uniform(-0.3, 0.3, 2)
    n_b = np.array([0.0, 1.0])
    return [q, v, p_t, Pp, Vp, rp, R, on, n_b]


def _clearance(prm, q, p, r, n_b=(0.0, 1.0)):
    """The layer's clearance rho (inflated, starboard-biased virtual disc)."""
    b = prm.starboard_bias
    return np.hypot(*(q - p - b * np.asarray(n_b))) - r - b - prm.usv_radius - prm.inflation


@pytest.mark.parametrize("gamma, bias", [(0.0, 0.0), (1.0, 0.0), (2.5, 0.3)])
def test_ad_force_matches_finite_differences_of_the_potential(gamma, bias):
    """F = -grad U by AD equals central differences of U, static and moving obstacles, with
    the psi(v_rel) term (gamma > 0) and the starboard bias."""
    layer = _layer(gamma=gamma, starboard_bias=bias, rho0=1.0, rho0_pred=3.0, rho_clear=3.5)
    prm = layer.params
    rng = np.random.default_rng(3)
    checked = repelled = 0
    for _ in range(200):
        args = _field_args(rng, prm)
        rho = [_clearance(prm, args[0], args[3][:, i], args[5][0, i]) for i in range(3)]
        # Stay away from the kinks (support boundary, soft floor) where FD is not defined.
        if min(rho) < prm.rho_min + 0.05 or any(abs(x - prm.rho0_pred) < 0.05 for x in rho):
            continue
        repelled += min(rho) < prm.rho0_pred
        F = np.array(layer.force(*args)).ravel()
        h = 1e-6
        fd = np.zeros(2)
        for k in range(2):
            a, b = [list(args), list(args)]
            a[0] = args[0] + h * np.eye(2)[k]
            b[0] = args[0] - h * np.eye(2)[k]
            fd[k] = -(float(layer.potential(*a)[0]) - float(layer.potential(*b)[0])) / (2 * h)
        np.testing.assert_allclose(F, fd, rtol=1e-5, atol=1e-7)
        checked += 1
    assert checked >= 40 and repelled >= 20


def test_static_force_is_the_articles_closed_form():
    """F_rep,static = k_r (1/rho - 1/rho0) (1/rho^2) eta_rel/|eta_rel| (article Sec. 3.2),
    with rho the (inflated) clearance, plus F_att = -k_a (q - p_t)."""
    layer = _layer(k_r=0.7, k_a=0.4, starboard_bias=0.0, look_ahead=0.0)
    prm = layer.params
    q, p_obs, r = np.array([0.3, -0.2]), np.array([2.0, 0.6]), 0.2
    P, V, rr = _pad([p_obs], [[0.0, 0.0]], [r])
    R = np.full((1, N), 2.0)
    on = np.zeros((1, N))
    on[0, 0] = 1
    p_t = np.array([0.1, -0.3])
    F = np.array(layer.force(q, [0.3, 0.0], p_t, P, V, rr, R, on, [0.0, 1.0])).ravel()
    eta = q - p_obs
    rho = np.hypot(*eta) - r - prm.usv_radius - prm.inflation
    assert prm.rho_min < rho < 2.0
    expect = 0.7 * (1 / rho - 1 / 2.0) / rho**2 * eta / np.hypot(*eta) - 0.4 * (q - p_t)
    np.testing.assert_allclose(F, expect, rtol=1e-9)


def test_psi_sign_convention_and_classical_limit():
    """Approaching (eta_rel . v_rel < 0): psi > 1; receding: psi < 1; gamma = 0: psi = 1 and
    the dynamic force reduces to the classical static form with k_rd."""
    q = np.zeros(2)
    P, _, rr = _pad([[2.5, 0.0]], [[0.0, 0.0]], [0.3])
    R = np.full((1, N), 3.0)
    on = np.zeros((1, N))
    on[0, 0] = 1
    args = lambda V, v: [q, v, q, P, V, rr, R, on, [0.0, 1.0]]  # noqa: E731
    layer = _layer(gamma=1.5, starboard_bias=0.0, look_ahead=0.0)
    V_obs = _pad([[2.5, 0.0]], [[-0.2, 0.0]], [0.3])[1]       # obstacle coming at us
    psi_in = float(layer.potential(*args(V_obs, [0.3, 0.0]))[1][0, 0])
    V_away = _pad([[2.5, 0.0]], [[0.5, 0.0]], [0.3])[1]       # running away faster than us
    psi_out = float(layer.potential(*args(V_away, [0.3, 0.0]))[1][0, 0])
    assert psi_in > 1.0 > psi_out
    # Head-on: cos = -1, psi = exp(gamma) up to eps.
    assert psi_in == pytest.approx(np.exp(1.5), rel=1e-2)
    classical = _layer(gamma=0.0, starboard_bias=0.0, k_r=0.4, k_rd=0.4, look_ahead=0.0)
    psi0 = float(classical.potential(*args(V_obs, [0.3, 0.0]))[1][0, 0])
    assert psi0 == 1.0
    F_dyn = np.array(classical.force(*args(V_obs, [0.3, 0.0]))).ravel()
    V_static = np.zeros((2, N))
    F_sta = np.array(classical.force(*args(V_static, [0.3, 0.0]))).ravel()
    np.testing.assert_allclose(F_dyn, F_sta, rtol=1e-12)
    # The amplified force is larger when approaching than the classical one.
    F_mod = np.array(layer.force(*args(V_obs, [0.3, 0.0]))).ravel()
    assert np.hypot(*F_mod) > np.hypot(*F_dyn)


def test_psi_gradient_term_is_included():
    """The AD force of a moving obstacle differs from psi * (static force): the gradient of
    psi(v_rel) with respect to the position (the article's 'chain rule' term) is there, and
    it is perpendicular-ish to eta_rel (it does not vanish off the line of approach)."""
    layer = _layer(gamma=2.0, starboard_bias=0.0, k_a=1e-9, k_r=0.5, k_rd=0.5, look_ahead=0.0)
    q = np.zeros(2)
    p_obs = np.array([2.0, 0.8])
    P, V, rr = _pad([p_obs], [[-0.2, 0.0]], [0.3])
    R = np.full((1, N), 3.0)
    on = np.zeros((1, N))
    on[0, 0] = 1
    a = [q, [0.3, 0.0], q, P, V, rr, R, on, [0.0, 1.0]]
    F = np.array(layer.force(*a)).ravel()
    psi = float(layer.potential(*a)[1][0, 0])
    F_static = np.array(layer.force(q, [0.3, 0.0], q, P, np.zeros((2, N)), rr, R, on, [0.0, 1.0])).ravel()
    without = psi * F_static
    extra = F - without
    u = (q - p_obs) / np.hypot(*(q - p_obs))
    assert np.hypot(*extra) > 0.05 * np.hypot(*F)
    assert abs(extra @ u) < 0.2 * np.hypot(*extra)


def test_threat_level_bounds_and_monotonicity():
    layer = _layer()
    prm = layer.params
    rng = np.random.default_rng(5)
    mask = np.zeros((1, N))
    mask[0, :3] = 1
    for _ in range(200):
        q, v = rng.uniform(-1, 1, 2), rng.uniform(-0.4, 0.4, 2)
        P, V, r = _pad(rng.uniform(-6, 6, (3, 2)), rng.uniform(-0.4, 0.4, (3, 2)), [0.2, 0.5, 0.7])
        theta = np.array(layer.assess(q, v, P, V, r, mask)[3]).ravel()
        assert np.all((theta >= 0) & (theta <= 1))
        assert np.all(theta[3:] == 0)  # padded slots
    # A static obstacle ahead of a USV moving at 0.3 m/s along x: the threat falls as the
    # predicted miss distance (lateral offset) grows and as the time to the CPA grows.
    q, v = np.zeros(2), np.array([0.3, 0.0])

    def theta_at(x, y):
        P, V, r = _pad([[x, y]], [[0.0, 0.0]], [0.2])
        m = np.zeros((1, N))
        m[0, 0] = 1
        return float(np.array(layer.assess(q, v, P, V, r, m)[3]).ravel()[0])

    lateral = [theta_at(2.5, y) for y in np.linspace(0.0, 4.0, 17)]
    assert lateral[0] > 0.3 and lateral[-1] == 0.0
    assert np.all(np.diff(lateral) <= 1e-12)
    ahead = [theta_at(x, 0.5) for x in np.linspace(2.0, 0.3 * prm.horizon + 2.0, 17)]
    assert np.all(np.diff(ahead) <= 1e-12) and ahead[-1] == pytest.approx(0.0, abs=1e-9)
    # Beyond the detection radius: no threat.
    assert theta_at(prm.rho_detect + 3.0, 0.0) == 0.0


def _run_static(layer, distances, v_d=(0.0, 0.0)):
    """Step the layer with the nominal reference at the origin and one static obstacle on the
    x axis at the given clearances; returns the mode of the obstacle after each step."""
    prm = layer.params
    modes = []
    for d in distances:
        x_obs = d + 0.2 + prm.usv_radius + prm.inflation
        snap = ObstacleSnapshot(np.array([[x_obs, 0.0]]), np.zeros((1, 2)), np.array([0.2]))
        layer.step(np.zeros(6), np.zeros(3), np.array([*v_d, 0.0]), np.zeros(3), snap)
        modes.append(layer.modes[0])
    return np.array(modes)


def test_activation_and_recovery_hysteresis():
    """Proximity: on at rho <= rho0, held until rho > rho_clear (not at rho0): hysteresis."""
    # Zero gains: the correction stays zero, so the evaluation point stays at the origin.
    layer = _layer(k_r=0.0, k_rd=0.0, rho0=1.0, rho0_pred=2.0, rho_clear=2.5, rho_detect=6.0)
    d = [5.0, 3.0, 1.2, 0.95, 0.6, 1.5, 2.4, 2.45, 2.6, 1.5, 1.2]
    modes = _run_static(layer, d)
    expect = [0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0]
    np.testing.assert_array_equal(modes, expect)
    assert MODE_OFF == 0 and MODE_PROXIMITY == 1 and MODE_PREDICTED == 2


def test_activation_by_prediction_and_its_influence_radius():
    """An obstacle beyond rho0 on a collision course within the horizon is activated as
    'predicted' and repels with influence radius rho0_pred; one passing wide is only
    monitored; a receding one is not activated."""
    kw = dict(rho0=1.0, rho0_pred=2.5, rho_clear=3.0, rho_detect=6.0, margin=0.3, horizon=12.0,
              starboard_bias=0.0, k_r=0.5, k_rd=0.5, look_ahead=0.0)
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])                 # USV moving +x ...
    ref = (np.zeros(3), np.array([0.3, 0.0, 0.0]), np.zeros(3))  # ... as its reference
    prm = APFParams(max_obstacles=N, **kw)
    rad = 0.2 + prm.usv_radius + prm.inflation

    def first(y, vx):
        layer = APFLayer(prm, 0.01)
        snap = ObstacleSnapshot(np.array([[rad + 2.2, y]]), np.array([[vx, 0.0]]), np.array([0.2]))
        out = layer.step(x, *ref, snap)
        return layer.modes[0], out, layer

    mode, _, layer = first(0.0, 0.0)                  # dead ahead, clearance 2.2 > rho0
    assert mode == MODE_PREDICTED
    layer.step(x, *ref, ObstacleSnapshot(np.array([[rad + 2.2, 0.0]]), np.zeros((1, 2)), np.array([0.2])))
    assert layer.state[2] < 0.0  # the correction velocity points away (-x)
    mode, out, _ = first(3.0, 0.0)                    # passes 3 m abeam: monitor only
    assert mode == MODE_OFF and out.info["apf_n_detected"] == 1.0
    mode, _, _ = first(0.0, 0.6)                      # runs away faster than we approach
    assert mode == MODE_OFF
    # With rho0_pred = rho0 (the article's literal reading) the predicted obstacle at 2.2 m
    # gets no force at all: the influence radius is what makes prediction matter.
    lit = APFLayer(APFParams(max_obstacles=N, **{**kw, "rho0_pred": 1.0}), 0.01)
    snap = ObstacleSnapshot(np.array([[rad + 1.4, 0.0]]), np.zeros((1, 2)), np.array([0.2]))
    lit.step(x, *ref, snap)
    lit.step(x, *ref, snap)
    assert lit.modes[0] == MODE_PREDICTED and lit.state[2] == 0.0


def test_along_track_gain_scales_braking_only():
    """w = P F / tau with P = I - (1 - g) t t^T: the along-track part of the command is g times
    the isotropic one, the cross-track part unchanged (unsaturated, one step from rest)."""
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
    ref = (np.zeros(3), np.array([0.3, 0.0, 0.0]), np.zeros(3))
    prm = APFParams(max_obstacles=N, look_ahead=0.0, v_max=10.0, k_r=0.2, k_rd=0.2)
    snap = ObstacleSnapshot(np.array([[0.2 + prm.usv_radius + prm.inflation + 0.8, 0.5]]),
                            np.zeros((1, 2)), np.array([0.2]))
    cmds = {}
    for g in (1.0, 0.3):
        layer = APFLayer(APFParams(**{**dataclasses.asdict(prm), "along_track_gain": g}), 0.01)
        layer.step(x, *ref, snap)
        # a_f after one step is proportional to the command (the filter starts at rest).
        cmds[g] = layer.state[4:6]
    assert cmds[1.0][0] < 0 and abs(cmds[1.0][1]) > 0
    np.testing.assert_allclose(cmds[0.3], [0.3 * cmds[1.0][0], cmds[1.0][1]], rtol=1e-9)


def _encounter(layer, n=3000, dt=0.01, heading_course=False):
    """Step the layer along a straight nominal path past a crossing boat; return arrays."""
    out = []
    for k in range(n):
        t = k * dt
        eta_d = np.array([0.3 * t, 0.0, 0.0])
        x = np.r_[eta_d + np.r_[layer.state[0:2], 0.0], 0.3, 0.0, 0.0]
        snap = ObstacleSnapshot(np.array([[6.0, -3.0 + 0.2 * t], [4.0, 0.6]]),
                                np.array([[0.0, 0.2], [0.0, 0.0]]), np.array([0.5, 0.15]))
        o = layer.step(x, eta_d, np.array([0.3, 0.0, 0.0]), np.zeros(3), snap)
        out.append((o.eta_d, o.eta_d_dot, o.eta_d_ddot, o.info["apf_cmd_norm"],
                    o.info["apf_corr_speed"], o.info["apf_active"]))
    eta, eta_dot, eta_ddot = (np.array([r[i] for r in out]) for i in range(3))
    return eta, eta_dot, eta_ddot, np.array([r[3] for r in out]), np.array([r[4] for r in out]), np.array([r[5] for r in out])


@pytest.mark.parametrize("heading", ["nominal", "course"])
def test_corrected_reference_is_smooth_and_saturated(heading):
    """Finite differences of the corrected reference match its reported derivatives (first
    and second), the second derivative has no jumps, and |w|, |delta_dot| <= v_max."""
    dt = 0.01
    layer = APFLayer(APFParams(max_obstacles=N, heading=heading, v_max=0.2), dt)
    eta, eta_dot, eta_ddot, cmd, speed, active = _encounter(layer, dt=dt)
    assert active.max() == 1.0 and np.abs(eta[:, 1]).max() > 0.1  # it did avoid
    fd1 = (eta[2:] - eta[:-2]) / (2 * dt)
    fd2 = (eta_dot[2:] - eta_dot[:-2]) / (2 * dt)
    scale1 = np.abs(eta_dot[:, :2] - [0.3, 0.0]).max() + np.abs(eta_dot[:, 2]).max()
    np.testing.assert_allclose(fd1, eta_dot[1:-1], atol=1e-3 * scale1)
    np.testing.assert_allclose(fd2, eta_ddot[1:-1], atol=1e-2 * np.abs(eta_ddot).max() + 1e-9)
    # Continuity of the second derivative: it changes by O(dt) per sample (bounded jerk),
    # never by a jump of the order of its own size.
    jumps = np.abs(np.diff(eta_ddot, axis=0)).max()
    assert jumps < 0.05 * np.abs(eta_ddot).max()
    assert cmd.max() <= 0.2 * (1 + 1e-9) and speed.max() <= 0.2 * (1 + 1e-9)


def test_correction_returns_to_zero_after_the_encounter():
    layer = APFLayer(APFParams(max_obstacles=N), 0.01)
    eta, *_, active = _encounter(layer, n=9000)
    assert np.abs(eta[:, 1]).max() > 0.1
    t = np.arange(9000) * 0.01
    assert np.abs(eta[-1, :2] - [0.3 * t[-1], 0.0]).max() < 1e-2
    assert active[-1] == 0.0


def test_reset_clears_everything():
    layer = APFLayer(APFParams(max_obstacles=N), 0.01)
    a = _encounter(layer, n=1500)
    layer.reset()
    b = _encounter(layer, n=1500)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)


def test_too_many_obstacles():
    layer = _layer()
    snap = ObstacleSnapshot(np.zeros((N + 1, 2)), np.zeros((N + 1, 2)), np.full(N + 1, 0.2))
    with pytest.raises(ValueError, match=r"5 obstacles exceed APFParams.max_obstacles = 4"):
        layer.step(np.zeros(6), np.zeros(3), np.zeros(3), np.zeros(3), snap)


def test_fewer_obstacles_then_more_repacks():
    """The padded slots are re-initialised when the obstacle count changes."""
    layer = _layer()
    one = ObstacleSnapshot(np.array([[3.0, 0.0]]), np.zeros((1, 2)), np.array([0.2]))
    two = ObstacleSnapshot(np.array([[3.0, 0.0], [2.5, 0.0]]), np.zeros((2, 2)), np.array([0.2, 0.2]))
    o2 = layer.step(np.zeros(6), np.zeros(3), np.zeros(3), np.zeros(3), two)
    o1 = layer.step(np.zeros(6), np.zeros(3), np.zeros(3), np.zeros(3), one)
    assert "apf_threat_1" in o2.info and "apf_threat_1" not in o1.info


@pytest.mark.parametrize("kw, msg", [
    (dict(gamma=-1.0), r"APFParams.gamma must be in \[0, 20\]; got -1.0"),
    (dict(rho0=1.0, rho0_pred=0.5), r"APFParams.rho0_pred must be in \[1, inf\); got 0.5"),
    (dict(rho0=1.0, rho_clear=1.0), r"APFParams.rho_clear must be in \(1, inf\); got 1.0"),
    (dict(rho0_pred=3.0, rho_detect=2.5), r"APFParams.rho_detect must be in \[3, inf\); got 2.5"),
    (dict(margin=0.4, margin_clear=0.4), r"APFParams.margin_clear must be in \(0.4, inf\); got 0.4"),
    (dict(v_max=0.0), r"APFParams.v_max must be in \(0, inf\); got 0.0"),
    (dict(filter_omega=1.0, recovery_time=1.0), r"APFParams.recovery_time must be in \[2, inf\); got 1.0"),
    (dict(heading="bow"), r"APFParams.heading must be one of 'nominal', 'course'; got 'bow'"),
    (dict(evaluate_at="gps"), r"APFParams.evaluate_at must be one of 'usv', 'reference'; got 'gps'"),
    (dict(max_obstacles=0), r"APFParams.max_obstacles must be an integer in \[1, 256\]; got 0"),
    (dict(inflation=-0.1), r"APFParams.inflation must be in \[0, inf\); got -0.1"),
])
def test_bad_parameters(kw, msg):
    with pytest.raises(ValueError, match=msg):
        APFParams(**kw)


def test_bad_layer_arguments():
    with pytest.raises(ValueError, match=r"APFLayer.period must be in \(0, 1\]; got 0.0"):
        APFLayer(APFParams(), 0.0)
    with pytest.raises(ValueError, match=r"APFLayer.params must be an APFParams"):
        APFLayer({"gamma": 1.0}, 0.01)


# ---------------------------------------------------------------------- passing-side option
def _golden_run(**kw):
    """A straight 0.3 m/s run past a buoy near the line and a boat crossing from starboard;
    the sha256 of every output (corrected reference and telemetry) of 3000 steps."""
    import hashlib

    layer = APFLayer(APFParams(max_obstacles=4, **kw), 0.01)
    h = hashlib.sha256()
    P0 = np.array([[6.0, 0.4], [9.0, -4.0]])
    V = np.array([[0.0, 0.0], [0.0, 0.25]])
    r = np.array([0.15, 0.5])
    sides = []
    for k in range(3000):
        t = k * 0.01
        x = np.array([0.3 * t, 0.0, 0.0, 0.3, 0.0, 0.0])
        out = layer.step(x, np.array([0.3 * t, 0.0, 0.0]), np.array([0.3, 0.0, 0.0]), np.zeros(3),
                         ObstacleSnapshot(P0 + V * t, V, r))
        for a in (out.eta_d, out.eta_d_dot, out.eta_d_ddot):
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
        h.update(np.array([out.info[k] for k in sorted(out.info)]).tobytes())
        sides.append(layer.sides())
    return h.hexdigest()[:16], sides, layer


def test_plain_layer_is_bit_identical_to_before_the_passing_option():
    """The digest was recorded with the layer before the option existed (commit 5083aa1)."""
    digest, sides, layer = _golden_run()
    assert digest == "4ecbb18bb466e671"
    assert all(s == {} for s in sides)
    assert "passing" not in layer.get_params() and "side_offset" not in layer.get_params()
    d = APFParams(max_obstacles=4).as_dict()
    assert set(dataclasses.asdict(APFParams())) - set(d) == {
        "passing", "side_offset", "side_tie_band", "side_release", "brake_gain", "side_renew",
        "side_give_way", "side_brake", "side_lag", "side_moved", "side_stop", "side_present",
        "side_path_active"}


def test_plain_rows_keep_their_parameter_hashes():
    import controllers
    from benchmarks.harness.runner import params_hash
    from usvopt.model import VesselModel

    m = VesselModel()
    # The hashes of results/table5/trials.jsonl's records.
    assert params_hash(controllers.make("aptsmc-apf", m, 0.01).get_params()) == "f41d71f80418e3b7"
    assert params_hash(controllers.make("asmc-apf", m, 0.01).get_params()) == "4314b9a2253d97d1"
    side = controllers.make("aptsmc-apf-side", m, 0.01)
    assert side.get_params()["apf"]["passing"] == "colreg" and side.name == "aptsmc-apf-side"


def test_passing_side_is_decided_once_per_encounter_and_changes_the_correction():
    digest, sides, layer = _golden_run(passing="colreg")
    assert digest != "4ecbb18bb466e671"
    seen = {}
    for s in sides:
        for i, val in s.items():
            seen.setdefault(i, []).append(val)
    assert set(seen) == {0, 1}
    for i, vals in seen.items():
        # Held while the encounter lasts: one decision, never flipped.
        assert all(v == vals[0] for v in vals), i
    # The buoy 0.4 m to starboard (+y) of the line is passed on the near (port) side: its
    # disc is extended to starboard.
    assert seen[0][0][1] > 0.9 and seen[0][0][3] == "keep-side"


def test_passing_option_bad_values():
    with pytest.raises(ValueError, match="passing"):
        APFParams(passing="left")
    with pytest.raises(ValueError, match="brake_gain"):
        APFParams(passing="colreg", brake_gain=2.0)
