"""The CBF safety filter: the QP, the safe-command identity, passing sides, barrier invariance.

The closed loops run the nominal CyberShip II model (RK4, the plant's tau limits applied) under
a plain heading-and-speed autopilot that steers straight at its goal; every encounter collides
without the filter and keeps a non-negative clearance with it.
"""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from usvopt import encounters
from usvopt.cbf import QP_INFEASIBLE, QP_OK, CBFFilter, CBFParams, authority, solve_qp
from usvopt.model import VesselModel
from usvopt.obstacles import ObstacleSnapshot

MODEL = VesselModel()
TAU_MAX = MODEL.tau_max
DT = 0.05


# ---------------------------------------------------------------------- the QP
def _scipy_qp(tau0, G, c, w, lo, hi):
    cons = [{"type": "ineq", "fun": (lambda t, g=g, ci=ci: np.dot(g, t) - ci)} for g, ci in zip(G, c)]
    res = minimize(lambda t: np.sum(w * (t - tau0) ** 2), np.clip(tau0, lo, hi), method="SLSQP",
                   bounds=list(zip(lo, hi)), constraints=cons, options={"ftol": 1e-12, "maxiter": 500})
    return res


@pytest.mark.parametrize("k", [1, 2, 3])
def test_qp_matches_scipy(k):
    rng = np.random.default_rng(k)
    lo, hi = -TAU_MAX, TAU_MAX
    w = 1.0 / TAU_MAX**2
    checked = 0
    for _ in range(60):
        tau0 = rng.normal(scale=3.0, size=3)
        G = rng.normal(size=(k, 3))
        # Offsets that some box point meets (feasible by construction).
        t_in = rng.uniform(lo, hi)
        c = G @ t_in - rng.uniform(0.0, 0.5, size=k)
        tau, status = solve_qp(tau0, G.tolist(), c.tolist(), w.tolist(), lo.tolist(), hi.tolist(),
                               max_sweeps=500)
        if status != QP_OK:
            continue
        ref = _scipy_qp(tau0, G, c, w, lo, hi)
        assert np.all(G @ tau >= c - 1e-7) and np.all(tau >= lo - 1e-12) and np.all(tau <= hi + 1e-12)
        if ref.success:
            assert np.sum(w * (np.array(tau) - tau0) ** 2) <= ref.fun + 1e-5
            checked += 1
    assert checked >= 30


def test_qp_detects_infeasibility():
    lo, hi = [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]
    _, status = solve_qp([0.0, 0.0, 0.0], [[1.0, 0.0, 0.0]], [1.5], [1.0, 1.0, 1.0], lo, hi)
    assert status == QP_INFEASIBLE
    tau, status = solve_qp([0.0, 0.0, 0.0], [[1.0, 1.0, 0.0]], [1.5], [1.0, 1.0, 1.0], lo, hi)
    assert status == QP_OK and tau == pytest.approx([0.75, 0.75, 0.0])


def test_authority_is_derived_from_mass_and_limits():
    a_u, a_v = authority(MODEL, TAU_MAX)
    assert a_u == pytest.approx(TAU_MAX[0] / MODEL.M_num[0, 0])
    assert 0.035 < a_v < 0.05 and 0.07 < a_u < 0.085
    a_u2, _ = authority(MODEL, 2 * TAU_MAX)
    assert a_u2 == pytest.approx(2 * a_u)


# ---------------------------------------------------------------------- the filter, one step
def _snap(*obs):
    p = np.array([o[0] for o in obs], dtype=float).reshape(-1, 2)
    v = np.array([o[1] for o in obs], dtype=float).reshape(-1, 2)
    r = np.array([o[2] for o in obs], dtype=float)
    return ObstacleSnapshot(p, v, r)


def test_safe_command_is_returned_unchanged():
    f = CBFFilter(CBFParams(detect=6.0), MODEL)
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
    tau = np.array([5.0, -0.3, 0.2])  # beyond the box: the plant saturates it, still safe
    far = _snap(((30.0, 0.0), (0.0, 0.0), 0.2))
    out, info = f.filter(tau, x, np.array([0.3, 0.0]), far, TAU_MAX)
    assert out is tau and info["cbf_active"] == 0.0
    beside = _snap(((0.0, 3.5), (0.0, 0.0), 0.2))  # detected, abeam, receding-neutral: safe
    out, info = f.filter(tau, x, np.array([0.3, 0.0]), beside, TAU_MAX)
    assert out is tau and info["cbf_n_barriers"] == 1.0 and info["cbf_active"] == 0.0


def test_unsafe_command_is_braked_within_the_box():
    f = CBFFilter(CBFParams(side_offset=0.0), MODEL)
    x = np.array([0.0, 0.0, 0.0, 0.4, 0.0, 0.0])
    ahead = _snap(((2.2, 0.0), (0.0, 0.0), 0.2))
    out, info = f.filter(np.array([2.0, 0.0, 0.0]), x, np.array([0.4, 0.0]), ahead, TAU_MAX)
    assert info["cbf_active"] == 1.0
    assert np.all(np.abs(out) <= TAU_MAX + 1e-12)
    assert out[0] < 0.0  # it brakes


# ---------------------------------------------------------------------- passing sides
def test_passing_side_colreg_tie_breaks():
    # USV at the origin heading north (x) at 0.3 m/s; obstacles on collision courses.
    kw = dict(tie_band=1.5)
    head_on = encounters.passing_side(-8.0, 0.0, 0.3, 0.0, -0.2, 0.0, **kw)
    assert head_on.code == encounters.HEAD_ON and (head_on.ex, head_on.ey) == pytest.approx((0, -1))
    # From starboard (east, +y), heading west: meets the USV at (8, 0) after 26.7 s.
    t = 8.0 / 0.3
    stb = encounters.passing_side(-8.0, -0.2 * t, 0.3, 0.0, 0.0, -0.2, **kw)
    assert stb.code == encounters.PASS_ASTERN and (stb.ex, stb.ey) == pytest.approx((0, -1))
    port = encounters.passing_side(-8.0, 0.2 * t, 0.3, 0.0, 0.0, 0.2, **kw)
    assert port.code == encounters.STAND_ON and (port.ex, port.ey) == (0.0, 0.0)
    over = encounters.passing_side(-4.0, 0.0, 0.3, 0.0, 0.1, 0.0, **kw)
    assert over.code == encounters.OVERTAKING
    static = encounters.passing_side(-5.0, 0.0, 0.3, 0.0, 0.0, 0.0, **kw)
    assert static.code == encounters.STATIC and (static.ex, static.ey) == pytest.approx((0, -1))
    # A static obstacle just left of the path: keep the near side (pass it on its right).
    near = encounters.passing_side(-5.0, 0.3, 0.3, 0.0, 0.0, 0.0, **kw)
    assert near.code == encounters.KEEP_SIDE and near.ey == pytest.approx(-1.0)


def test_passing_side_crossing_geometry_decides_ahead_or_astern():
    kw = dict(tie_band=1.0)
    # Boat from starboard that reaches the USV's track long after the USV: cross ahead.
    late = encounters.passing_side(-3.0, -6.0, 0.3, 0.0, 0.0, -0.2, **kw)
    assert late.code == encounters.CROSS_AHEAD
    early = encounters.passing_side(-6.0, -1.0, 0.3, 0.0, 0.0, -0.2, **kw)
    assert early.code == encounters.PASS_ASTERN


# ---------------------------------------------------------------------- closed loops
class Loop:
    """Nominal plant (RK4, tau clipped to the limits) under a go-to-goal autopilot."""

    def __init__(self, goal, speed=0.3):
        self.step_fn = MODEL.rk4_step(DT)
        self.goal = np.asarray(goal, dtype=float)
        self.speed = speed

    def autopilot(self, x):
        dx, dy = self.goal - x[:2]
        psi_d = math.atan2(dy, dx)
        e = math.atan2(math.sin(psi_d - x[2]), math.cos(psi_d - x[2]))
        return np.array([40.0 * (self.speed - x[3]) + 1.0, -20.0 * x[4], 6.0 * e - 8.0 * x[5]])

    def run(self, x0, obstacles, filt=None, T=60.0):
        """obstacles: list of (p0, v, r). Returns the smallest clearance and the sides seen."""
        x = np.asarray(x0, dtype=float)
        worst, sides = math.inf, []
        for k in range(int(T / DT)):
            t = k * DT
            snap = _snap(*[(np.add(p0, np.multiply(v, t)), v, r) for p0, v, r in obstacles])
            cl = np.hypot(*(x[:2] - snap.p).T) - snap.radius - 0.65
            worst = min(worst, float(cl.min()))
            tau = self.autopilot(x)
            if filt is not None:
                c, s = math.cos(x[2]), math.sin(x[2])
                v_int = self.speed * (self.goal - x[:2]) / max(np.linalg.norm(self.goal - x[:2]), 1e-9)
                tau, _ = filt.filter(tau, x, v_int, snap, TAU_MAX)
                sides.append(dict(filt.sides()))
            tau = np.clip(tau, -TAU_MAX, TAU_MAX)
            x = np.asarray(self.step_fn(x, tau, np.zeros(3), np.zeros(2))).ravel()
        return worst, sides


ENCOUNTERS = {
    # USV from the origin north (x) at 0.3 m/s to (20, 0).
    "head-on": [((16.0, 0.0), (-0.2, 0.0), 0.5)],
    "crossing-from-starboard": [((9.0, 6.0), (0.0, -0.2), 0.5)],
    "crossing-from-port": [((9.0, -6.0), (0.0, 0.2), 0.5)],
    "overtaking": [((4.0, 0.0), (0.1, 0.0), 0.5)],
    "static-marker": [((8.0, 0.05), (0.0, 0.0), 0.1)],
    "two-at-once": [((8.0, 0.3), (0.0, 0.0), 0.15), ((12.0, -6.0), (0.0, 0.25), 0.5)],
}


@pytest.mark.parametrize("side_offset", [0.0, 0.8])
@pytest.mark.parametrize("name", sorted(ENCOUNTERS))
def test_barrier_keeps_clearance_where_the_autopilot_collides(name, side_offset):
    loop = Loop(goal=(20.0, 0.0))
    x0 = [0.0, 0.0, 0.0, 0.3, 0.0, 0.0]
    obs = ENCOUNTERS[name]
    bare, _ = loop.run(x0, obs, None)
    assert bare < 0.0, f"{name}: the encounter must collide without the filter"
    prm = CBFParams(margin=0.5, side_offset=side_offset, detect=6.0 if side_offset else 3.0)
    safe, sides = loop.run(x0, obs, CBFFilter(prm, MODEL))
    assert safe >= 0.0, f"{name}: clearance {safe:.3f} m with the filter"
    # The passing side of every encounter is held: never flips while it lasts.
    seen = {}
    for s in sides:
        for i, (ex, ey, b, code) in s.items():
            seen.setdefault(i, set()).add((round(ex, 12), round(ey, 12), round(b, 12), code))
    assert all(len(v) == 1 for v in seen.values()), seen


def test_bad_parameters():
    with pytest.raises(ValueError, match="brake_fraction"):
        CBFParams(brake_fraction=1.5)
    with pytest.raises(ValueError, match="barrier"):
        CBFParams(barrier="ellipse")
    with pytest.raises(ValueError, match="CBFFilter.params"):
        CBFFilter({"margin": 0.5})


# ---------------------------------------------------------------------- added with issue 18
def _corner_path(t):
    """North (+x) at 0.3 m/s for 5 s, then east (+y): a patrol's corner 1.5 m ahead."""
    t = np.asarray(t, dtype=float)
    return np.stack([0.3 * np.minimum(t, 5.0), 0.3 * np.maximum(t - 5.0, 0.0)], axis=1)


def test_path_decision_takes_the_course_at_the_closest_approach():
    # A boat coming down the leg after the corner, head-on once the USV has turned.
    look = np.linspace(0.0, 30.0, 61)
    p_o, v_o = np.array([1.5, 4.0]), np.array([0.0, -0.2])
    straight = encounters.passing_side(-1.5, -4.0, 0.3, 0.0, 0.0, -0.2, tie_band=1.5)
    assert straight.code == encounters.CROSS_AHEAD  # the straight line misreads it
    miss, vel = encounters.path_decision(_corner_path(look), p_o, v_o, look)
    assert math.hypot(*miss) < 0.2 and vel == pytest.approx((0.0, 0.3))
    side = encounters.passing_side(-1.5, -4.0, *vel, 0.0, -0.2, tie_band=1.5, miss=miss)
    assert side.code == encounters.HEAD_ON
    # Port-to-port on the new leg (course +y, east): the domain grows to the USV's port
    # (north, +x), so the USV turns to starboard.
    assert (side.ex, side.ey) == pytest.approx((1.0, 0.0))


def test_apf_side_decision_follows_the_reference_path():
    from usvopt.apf import APFLayer, APFParams

    look = np.linspace(0.0, 30.0, 61)
    snap = _snap(((1.5, 4.0), (0.0, -0.2), 0.5))
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
    ref = (np.zeros(3), np.array([0.3, 0.0, 0.0]), np.zeros(3))
    codes = {}
    for with_path in (False, True):
        layer = APFLayer(APFParams(passing="colreg"), 0.01)
        if with_path:
            layer.side_path = lambda: (look, _corner_path(look))
        layer.step(x, *ref, snap)
        codes[with_path] = layer.sides()[0][3]
    assert codes == {False: "cross-ahead", True: "head-on"}


def _random_encounter(rng):
    """A USV at the origin (random heading and velocity) and one obstacle within detection."""
    psi = rng.uniform(-math.pi, math.pi)
    x = np.array([0.0, 0.0, psi, rng.uniform(0.0, 0.5), rng.uniform(-0.1, 0.1),
                  rng.uniform(-0.1, 0.1)])
    ang, d = rng.uniform(-math.pi, math.pi), rng.uniform(1.6, 4.0)
    r = rng.choice([0.1, 0.2, 0.5, 0.7])
    v = rng.uniform(-0.25, 0.25, 2) if rng.random() < 0.5 else np.zeros(2)
    return x, _snap(((d * math.cos(ang), d * math.sin(ang)), tuple(v), r))


def test_a_command_already_safe_is_never_changed_with_the_limits_on():
    # Every command the filter changed is moved past its answer, away from the original:
    # deeper inside the (single, affine) barrier constraint and kept in the actuator box,
    # so safe; the filter must hand that one back untouched (the very object).
    rng = np.random.default_rng(18)
    f = CBFFilter(CBFParams(), MODEL)
    checked = 0
    for _ in range(3000):
        x, snap = _random_encounter(rng)
        tau = rng.uniform(-1.2, 1.2, 3) * TAU_MAX
        out, info = f.filter(tau, x, np.array([0.3, 0.0]), snap, TAU_MAX)
        if info["cbf_active"] == 0.0:
            assert out is tau
            continue
        assert np.all(np.abs(out) <= TAU_MAX + 1e-12)
        if info["cbf_fallback"]:
            continue
        # Each component moves the way the QP moved it (or stays at its bound), so the
        # barrier's affine condition only gains.
        safer = np.clip(out + 0.05 * (out - np.clip(tau, -TAU_MAX, TAU_MAX)), -TAU_MAX, TAU_MAX)
        if np.array_equal(safer, out):
            continue
        again, info2 = f.filter(safer, x, np.array([0.3, 0.0]), snap, TAU_MAX)
        assert again is safer and info2["cbf_active"] == 0.0
        checked += 1
    assert checked >= 60


@pytest.mark.parametrize("name", sorted(ENCOUNTERS))
def test_default_barrier_is_invariant_with_the_limits_on(name):
    # The registered defaults (class-K gain, braking fraction, margin): the clearance stays
    # at the margin the barriers keep, up to the discretisation of the 0.05 s loop.
    loop = Loop(goal=(20.0, 0.0))
    prm = CBFParams()
    safe, _ = loop.run([0.0, 0.0, 0.0, 0.3, 0.0, 0.0], ENCOUNTERS[name], CBFFilter(prm, MODEL))
    assert safe >= prm.margin - 0.05, f"{name}: clearance {safe:.3f} m"


# ---------------------------------------------------------------------- third pass (issue 18)
def _run_counting(loop, x0, obstacles, filt, T=40.0):
    """The closed loop of :class:`Loop`, also counting the filter's active and fallback steps."""
    x = np.asarray(x0, dtype=float)
    worst, active, fallback = math.inf, 0, 0
    for k in range(int(T / DT)):
        snap = _snap(*[(np.add(p0, np.multiply(v, k * DT)), v, r) for p0, v, r in obstacles])
        worst = min(worst, float((np.hypot(*(x[:2] - snap.p).T) - snap.radius - 0.65).min()))
        tau = loop.autopilot(x)
        v_int = loop.speed * (loop.goal - x[:2]) / max(np.linalg.norm(loop.goal - x[:2]), 1e-9)
        tau, info = filt.filter(tau, x, v_int, snap, TAU_MAX)
        active += int(info["cbf_active"])
        fallback += int(info["cbf_fallback"])
        tau = np.clip(tau, -TAU_MAX, TAU_MAX)
        x = np.asarray(loop.step_fn(x, tau, np.zeros(3), np.zeros(2))).ravel()
    return worst, active, fallback


#: A boat crossing from starboard at an instructor boat's speed (0.26 m/s, westward, -y)
#: towards a USV running north (+x) at 0.45 m/s: it closes along n on its own, faster than
#: the hull lets the USV move away in sway.
BOAT_SPEED, USV_SPEED = 0.26, 0.45
OLD = dict(miss=False, escape_drag=False, brake_fraction=0.95)  # the second pass's filter


def test_chasing_boat_keeps_the_qp_feasible():
    # The braking barrier holds h ~ 0 while the USV sways away from the boat; the hull's
    # damping at that sway speed grows into the authority the barrier counted on. With the
    # second pass's filter (95 % of the thrust for braking, 5 % left for the drift) the
    # constraint becomes infeasible (the fallback); the defaults' reserve covers it, and so
    # does a_b reduced by the damping at the boat's speed along n (escape_drag).
    loop = Loop(goal=(30.0, 0.0), speed=USV_SPEED)
    x0 = [0.0, 0.0, 0.0, USV_SPEED, 0.0, 0.0]
    obs = [((7.0, 5.5), (0.0, -BOAT_SPEED), 0.5)]
    for prm in (CBFParams(), CBFParams(escape_drag=True)):
        worst, active, fallback = _run_counting(loop, x0, obs, CBFFilter(prm, MODEL))
        assert active > 0 and fallback == 0
        assert worst >= prm.margin - 0.05
    _, _, fallback_old = _run_counting(loop, x0, obs, CBFFilter(CBFParams(**OLD), MODEL))
    assert fallback_old > 0


def test_a_pass_that_clears_the_disc_is_left_alone():
    # The same boat, met later: the straight-line closest approach clears the disc
    # (clearance above the margin), so the miss barrier is non-negative throughout and the
    # filter never changes the command; the braking barrier alone braked for it.
    loop = Loop(goal=(30.0, 0.0), speed=USV_SPEED)
    x0 = [0.0, 0.0, 0.0, USV_SPEED, 0.0, 0.0]
    obs = [((5.0, 5.2), (0.0, -BOAT_SPEED), 0.5)]
    prm = CBFParams()
    worst, active, _ = _run_counting(loop, x0, obs, CBFFilter(prm, MODEL))
    assert worst >= prm.margin and active == 0
    _, active_old, _ = _run_counting(loop, x0, obs, CBFFilter(CBFParams(**OLD), MODEL))
    assert active_old > 0


def test_barrier_value_is_the_larger_of_braking_and_miss():
    # The boat of the tests above, close off the starboard bow: its straight-line closest
    # approach clears the disc (by about 0.18 m), while braking the closing speed would no
    # longer stop outside it (the braking barrier alone is negative and corrects).
    x = np.array([0.0, 0.0, 0.0, USV_SPEED, 0.0, 0.0])
    snap = _snap(((0.8, 2.6), (0.0, -BOAT_SPEED), 0.5))
    prm = CBFParams()
    rel, w = -snap.p[0], np.array([USV_SPEED, BOAT_SPEED])
    D = 0.5 + prm.usv_radius + prm.margin
    miss = abs(rel[0] * w[1] - rel[1] * w[0]) / np.linalg.norm(w) - D
    tau = np.array([1.0, 0.0, 0.0])
    v_int = np.array([USV_SPEED, 0.0])
    _, info = CBFFilter(prm, MODEL).filter(tau, x, v_int, snap, TAU_MAX)
    assert info["cbf_h_min"] == pytest.approx(miss, rel=1e-12) and miss > 0.1
    assert info["cbf_active"] == 0.0
    _, info_b = CBFFilter(CBFParams(miss=False), MODEL).filter(tau, x, v_int, snap, TAU_MAX)
    assert info_b["cbf_h_min"] < 0.0 and info_b["cbf_active"] == 1.0


# ---------------------------------------------------------------------- unlimited plant
INF3 = np.full(3, np.inf)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_qp_without_a_box_matches_scipy(k):
    # Infinite bounds on every channel (the article's plant): the exact QP, not a clip.
    rng = np.random.default_rng(10 + k)
    w = 1.0 / TAU_MAX**2
    lo, hi = [-math.inf] * 3, [math.inf] * 3
    for _ in range(40):
        tau0 = rng.normal(scale=5.0, size=3)
        G = rng.normal(size=(k, 3))
        c = G @ tau0 + rng.uniform(0.1, 3.0, size=k)  # tau0 violates every constraint
        tau, status = solve_qp(tau0, G.tolist(), c.tolist(), w.tolist(), lo, hi, max_sweeps=500)
        assert status == QP_OK
        ref = _scipy_qp(tau0, G, c, w, [-1e6] * 3, [1e6] * 3)
        assert ref.success
        assert np.all(G @ tau >= c - 1e-7)
        assert np.sum(w * (np.array(tau) - tau0) ** 2) <= ref.fun + 1e-5
    # One constraint: the projection in closed form.
    g, t0 = np.array([0.3, -1.0, 0.2]), np.array([4.0, 2.0, -1.0])
    tau, _ = solve_qp(t0.tolist(), [g.tolist()], [float(g @ t0) + 2.0], w.tolist(), lo, hi)
    lam = 2.0 / float(g @ (g / w))
    np.testing.assert_allclose(tau, t0 + lam * g / w, rtol=1e-12)


def _run_unlimited(x0, obstacles, filt, goal=(20.0, 0.0), speed=0.3, gain=10.0, T=60.0):
    """Unsaturated plant under an autopilot ``gain`` times as stiff as :class:`Loop`'s (it
    commands several times the rated thrust, as the trackers do in the article's condition).
    Returns the smallest clearance, the filter's fallback steps and the largest |tau| [N]."""
    loop = Loop(goal=goal, speed=speed)
    x = np.asarray(x0, dtype=float)
    worst, fallback, peak = math.inf, 0, 0.0
    for k in range(int(T / DT)):
        snap = _snap(*[(np.add(p0, np.multiply(v, k * DT)), v, r) for p0, v, r in obstacles])
        worst = min(worst, float((np.hypot(*(x[:2] - snap.p).T) - snap.radius - 0.65).min()))
        tau = gain * loop.autopilot(x)
        if filt is not None:
            v_int = speed * (loop.goal - x[:2]) / max(np.linalg.norm(loop.goal - x[:2]), 1e-9)
            tau, info = filt.filter(tau, x, v_int, snap, INF3)
            fallback += int(info["cbf_fallback"])
        peak = max(peak, float(np.max(np.abs(tau))))
        x = np.asarray(loop.step_fn(x, tau, np.zeros(3), np.zeros(2))).ravel()
    return worst, fallback, peak


@pytest.mark.parametrize("name", sorted(ENCOUNTERS))
def test_barrier_holds_in_the_unlimited_plant(name):
    # The QP's box is the plant's (none): the barrier is kept without a fallback step while
    # the tracker commands well beyond the rated thrust.
    x0 = [0.0, 0.0, 0.0, 0.3, 0.0, 0.0]
    bare, _, peak = _run_unlimited(x0, ENCOUNTERS[name], None)
    assert bare < 0.0 and peak > 2.0 * float(TAU_MAX[0])
    prm = CBFParams()
    safe, fallback, _ = _run_unlimited(x0, ENCOUNTERS[name], CBFFilter(prm, MODEL))
    assert fallback == 0
    assert safe >= prm.margin - 0.05, f"{name}: clearance {safe:.3f} m"


def test_the_rated_box_fails_against_a_tracker_beyond_it():
    # box="rated" (the filter before) passes the stiff tracker's safe commands unchanged but
    # clips its corrections to 2 N: a head-on boat met at twice the patrol speed is then
    # closer than the rated thrust can brake for, the QP falls back and the USV collides.
    x0 = [0.0, 0.0, 0.0, 0.6, 0.0, 0.0]
    obs, kw = ENCOUNTERS["head-on"], dict(goal=(30.0, 0.0), speed=0.6)
    prm = CBFParams()
    safe, fb_plant, _ = _run_unlimited(x0, obs, CBFFilter(prm, MODEL), **kw)
    rated, fb_rated, _ = _run_unlimited(x0, obs, CBFFilter(CBFParams(box="rated"), MODEL), **kw)
    assert fb_plant == 0 and safe >= prm.margin - 0.05
    assert fb_rated > 0 and rated < 0.0


def test_rated_limits_set_the_weights_and_the_authority_where_the_plant_has_none():
    f_inf, f_rated = CBFFilter(CBFParams(), MODEL), CBFFilter(CBFParams(), MODEL)
    f_inf._limits(INF3)
    f_rated._limits(TAU_MAX)
    assert f_inf._w == f_rated._w and f_inf.a_brake == f_rated.a_brake
    assert f_inf._hi == [math.inf] * 3 and f_rated._hi == TAU_MAX.tolist()
    with pytest.raises(ValueError, match="box"):
        CBFParams(box="none")


def test_unboxed_qp_is_exact_and_detects_conflicting_barriers():
    from usvopt.cbf import solve_qp_unboxed
    rng = np.random.default_rng(7)
    w = (1.0 / TAU_MAX**2).tolist()
    # Gradients in the translational row space of M^-1, as the filter's.
    B = MODEL.Minv_num[:2, :]
    for k in (1, 2, 3):
        for _ in range(40):
            G = rng.normal(size=(k, 2)) @ B
            tau0 = rng.normal(scale=5.0, size=3)
            feas = rng.normal(scale=5.0, size=3)
            c = G @ feas - rng.uniform(0.0, 0.2, size=k)  # feasible by construction
            tau, status = solve_qp_unboxed(tau0, G.tolist(), c.tolist(), w)
            assert status == QP_OK and np.all(G @ tau >= c - 1e-7)
            ref = _scipy_qp(tau0, G, c, np.array(w), [-1e6] * 3, [1e6] * 3)
            if ref.success:
                assert np.sum(np.array(w) * (np.array(tau) - tau0) ** 2) <= ref.fun * (1 + 1e-6) + 1e-9
    # Two barriers asking for opposite accelerations along one line: no force meets both.
    g = (np.array([1.0, 0.0]) @ B)
    _, status = solve_qp_unboxed([0.0, 0.0, 0.0], [g.tolist(), (-g).tolist()], [0.1, 0.1], w)
    assert status == QP_INFEASIBLE


def test_a_box_on_some_channels_only_is_kept_exactly():
    # Surge limited, sway and yaw not: solve_qp's coordinate steps with infinite bounds; the
    # filtered command meets the barrier, respects the surge bound and stays finite.
    lim = np.array([float(TAU_MAX[0]), np.inf, np.inf])
    g = (np.array([1.0, 0.4]) @ MODEL.Minv_num[:2, :]).tolist()
    w = (1.0 / TAU_MAX**2).tolist()
    lo, hi = (-lim).tolist(), lim.tolist()
    tau, status = solve_qp([0.0, 0.0, 0.0], [g], [0.2], w, lo, hi)
    assert status == QP_OK and abs(tau[0]) <= lim[0] + 1e-12 and np.all(np.isfinite(tau))
    assert float(np.dot(g, tau)) >= 0.2 - 1e-9
    ref = _scipy_qp(np.zeros(3), np.array([g]), np.array([0.2]), np.array(w),
                    [-lim[0], -1e6, -1e6], [lim[0], 1e6, 1e6])
    assert np.sum(np.array(w) * np.array(tau) ** 2) <= ref.fun + 1e-6
