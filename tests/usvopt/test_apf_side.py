"""The APF layer's passing-side option (``passing = "colreg"``): its decisions in plain floats,
and the behaviour of its safety terms."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from usvopt.apf import APFLayer, APFParams
from usvopt.obstacles import ObstacleSnapshot

#: A gate of two markers across the line, a boat crossing from port on a collision course
#: (stand on), a head-on boat and a boat crossing from starboard (pass astern).
_P0 = np.array([[5.0, 0.9], [5.0, -0.9], [14.0, -14.0], [40.0, 0.2], [24.0, 16.0]])
_V = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.3], [-0.25, 0.0], [0.02, -0.2]])
_R = np.array([0.1, 0.1, 0.6, 0.5, 0.4])


def _busy_run(path: bool = False, steps: int = 12000, **kw):
    """The layer along a slightly wavy 0.3 m/s run through the scene above: the sha256 of
    every output, the number of braking steps and the encounter names seen."""
    layer = APFLayer(APFParams(max_obstacles=6, passing="colreg", **kw), 0.01)
    look = np.linspace(0.0, 30.0, 61)
    h = hashlib.sha256()
    brakes, codes = 0, set()
    for k in range(steps):
        t = k * 0.01
        x = np.array([0.3 * t + 0.05 * np.sin(t), 0.1 * np.sin(0.3 * t), 0.02, 0.3, 0.01, 0.0])
        if path:
            layer.side_path = lambda t=t: (look, np.stack([0.3 * (t + look), 0.0 * look], 1))
        out = layer.step(x, np.array([0.3 * t, 0.0, 0.0]), np.array([0.3, 0.0, 0.0]), np.zeros(3),
                         ObstacleSnapshot(_P0 + _V * t, _V, _R))
        for a in (out.eta_d, out.eta_d_dot, out.eta_d_ddot):
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
        h.update(np.array([out.info[k] for k in sorted(out.info)]).tobytes())
        brakes += out.info["apf_brake"] > 0
        codes |= {v[3] for v in layer.sides().values()}
    return h.hexdigest()[:16], brakes, codes


@pytest.mark.parametrize("path, digest", [(False, "85e5a5b2193951c4"), (True, "938eea95cf5ce7ff")])
def test_float_side_decisions_are_bit_identical_to_the_numpy_ones(path, digest):
    """The digests were recorded with the NumPy implementation of the side decisions (commit
    128d3ba); the run visits every branch: braking in the gate and before the stand-on boat,
    and the four kinds of side."""
    got, brakes, codes = _busy_run(path)
    assert got == digest
    assert brakes > 0
    assert codes == {"keep-side", "stand-on", "head-on", "pass-astern"}


# ---------------------------------------------------------------------- the safety options
def _cross_run(steps: int, *, from_port: bool = False, speed: float = 0.27, **kw):
    """A boat crossing a straight 0.3 m/s reference at right angles on a collision course,
    the USV on the corrected reference (perfect tracking): the layer's sides and braking flag
    per step, and the smallest clearance of the corrected reference point [m]."""
    layer = APFLayer(APFParams(max_obstacles=2, passing="colreg", **kw), 0.1)
    t_meet = 30.0
    sgn = -1.0 if from_port else 1.0       # NED: +y is the USV's starboard side (course +x)
    V = np.array([[0.0, -sgn * speed]])
    P0 = np.array([[0.3 * t_meet, sgn * speed * t_meet]])
    r = np.array([0.5])
    x = np.zeros(6)
    clear, sides, brakes = [], [], []
    for k in range(steps):
        t = k * 0.1
        p_d = np.array([0.3 * t, 0.0, 0.0])
        out = layer.step(x, p_d, np.array([0.3, 0.0, 0.0]), np.zeros(3),
                         ObstacleSnapshot(P0 + V * t, V, r))
        x = np.array([out.eta_d[0], out.eta_d[1], out.eta_d[2], 0.3, 0.0, 0.0])
        clear.append(float(np.hypot(*(out.eta_d[:2] - (P0[0] + V[0] * t))) - 0.5
                           - layer.params.usv_radius))
        sides.append(layer.sides())
        brakes.append(out.info["apf_brake"])
    return sides, np.array(brakes), min(clear)


def test_give_way_passes_astern_of_a_boat_from_port_instead_of_standing_on():
    from usvopt import encounters as enc

    # USV at the origin heading +x (north), a boat 4 m ahead and 4 m to port (west, -y)
    # heading east: a collision course, crossing from port.
    args = (-4.0, 4.0, 0.3, 0.0, 0.0, 0.3)
    assert enc.passing_side(*args, tie_band=1.5).code == enc.STAND_ON
    s = enc.passing_side(*args, tie_band=1.5, give_way=True)
    assert s.code == enc.PASS_ASTERN and (s.ex, s.ey) == (0.0, 1.0)   # extended ahead of it
    # From starboard the rule is the same with or without the option.
    args = (-4.0, -4.0, 0.3, 0.0, 0.0, -0.3)
    assert (enc.passing_side(*args, tie_band=1.5)
            == enc.passing_side(*args, tie_band=1.5, give_way=True))


def test_side_brake_brakes_while_passing_astern_of_a_crossing_boat():
    sides, brakes, _ = _cross_run(300, side_brake=True, side_tie_band=1.5)
    names = {v[3] for s in sides for v in s.values()}
    assert names == {"pass-astern"}
    assert brakes.any()
    off_sides, off_brakes, _ = _cross_run(300, side_tie_band=1.5)
    assert {v[3] for s in off_sides for v in s.values()} == names and not off_brakes.any()


def test_side_stop_passes_astern_of_the_boat_the_bounded_correction_cannot_avoid():
    """The strict xfail's encounter below (0.27 m/s from starboard, collision course): with
    side_brake and side_stop the reference brakes beyond the bounded correction while the
    CPA is inside the margin, and keeps d_safe; the bounded braking alone collides, and a
    stand-on encounter never brakes beyond the bound."""
    kw = {**_rows_defaults(), "side_brake": True}
    _, brakes, clearance = _cross_run(700, from_port=False, side_stop=True, **kw)
    assert clearance > 0.5 and (brakes == 2.0).any()
    _, brakes_bounded, clearance_bounded = _cross_run(700, from_port=False, **kw)
    assert clearance_bounded < 0.0 and not (brakes_bounded == 2.0).any()
    sides, brakes, _ = _cross_run(700, from_port=True, side_stop=True, **kw)
    assert {v[3] for s in sides for v in s.values()} == {"stand-on"}
    assert (brakes == 1.0).any() and not (brakes == 2.0).any()


def test_side_brake_never_brakes_while_crossing_ahead():
    # Two markers boxing the USV in: brake. With a boat from starboard about to cross just
    # behind the USV (the USV crosses ahead of it) closing as well: no braking.
    layer = APFLayer(APFParams(max_obstacles=3, passing="colreg", side_brake=True), 0.1)
    P = np.array([[3.0, 1.2], [3.0, -1.2], [-1.0, 3.0]])
    V = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, -0.27]])
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
    out = layer.step(x, np.zeros(3), np.array([0.3, 0.0, 0.0]), np.zeros(3),
                     ObstacleSnapshot(P[:2], V[:2], np.array([0.1, 0.1])))
    assert out.info["apf_brake"] == 1.0       # boxed in: brake
    layer.reset()
    out = layer.step(x, np.zeros(3), np.array([0.3, 0.0, 0.0]), np.zeros(3),
                     ObstacleSnapshot(P, V, np.array([0.1, 0.1, 0.5])))
    assert layer.sides()[2][3] == "cross-ahead"
    assert out.info["apf_brake"] == 0.0


def test_side_renew_ends_an_encounter_once_the_threat_recedes():
    def run(**kw):
        layer = APFLayer(APFParams(max_obstacles=1, passing="colreg", **kw), 0.1)
        P, V, r = np.array([[5.0, 1.5]]), np.zeros((1, 2)), np.array([0.15])
        held = []
        for k in range(400):
            t = k * 0.1
            x = np.array([0.3 * t, 0.0, 0.0, 0.3, 0.0, 0.0])
            layer.step(x, x[:3], np.array([0.3, 0.0, 0.0]), np.zeros(3), ObstacleSnapshot(P, V, r))
            held.append(0 in layer.sides())
        return np.array(held), layer

    held, layer = run()
    assert held.any() and held[-1]            # 7 m past it, within rho_detect + release
    renewed, layer = run(side_renew=True)
    first = int(np.argmax(renewed))
    assert renewed[first:first + 30].all()    # decided, and held while it is close
    assert not renewed[-1]                    # ended once receding beyond rho0_pred


def test_side_moved_decides_again_once_a_boat_at_rest_moves():
    # A boat waits beside the path (decided as an obstacle at rest, "keep side"), then at
    # t = 10 s starts across the USV's path. Without the option its first decision holds; with
    # it the encounter is decided again, as a moving vessel, the step the boat moves.
    def run(**kw):
        layer = APFLayer(APFParams(max_obstacles=1, passing="colreg", **kw), 0.1)
        r = np.array([0.5])
        codes = []
        for k in range(200):
            t = k * 0.1
            moving = t >= 10.0
            V = np.array([[0.0, -0.25]]) if moving else np.zeros((1, 2))
            P = np.array([[6.0, 2.5 - (0.25 * (t - 10.0) if moving else 0.0)]])
            x = np.array([0.3 * t, 0.0, 0.0, 0.3, 0.0, 0.0])
            layer.step(x, x[:3], np.array([0.3, 0.0, 0.0]), np.zeros(3), ObstacleSnapshot(P, V, r))
            codes.append(layer.sides().get(0, (0, 0, 0, None))[3])
        return codes

    held, moved = run(), run(side_moved=True)
    at_rest = held[99]
    assert at_rest is not None and held[98] == at_rest == moved[99]   # decided at rest
    assert set(held[99:]) == {at_rest}                                # the first decision holds
    assert moved[100] not in (at_rest, None)                          # decided again, moving
    assert len(set(moved[100:])) == 1                                 # and then held


@pytest.mark.parametrize("kw, msg", [
    (dict(side_lag=-0.1), r"APFParams.side_lag must be in \[0, inf\); got -0.1"),
    (dict(side_moved="no"), r"APFParams.side_moved"),
    (dict(side_renew="yes"), r"APFParams.side_renew"),
    (dict(side_give_way=1.5), r"APFParams.side_give_way"),
    (dict(side_brake=None), r"APFParams.side_brake"),
])
def test_bad_safety_options(kw, msg):
    with pytest.raises(ValueError, match=msg):
        APFParams(passing="colreg", **kw)


def test_safety_options_are_not_in_the_plain_layers_parameters():
    # The plain layer never lists them; the side layer lists each one only when it is on, so
    # a side layer that does not use them keeps the parameters (and the hash) it had before.
    opts = {"side_renew", "side_give_way", "side_brake", "side_lag", "side_moved"}
    assert not opts & set(APFParams().as_dict())
    assert not opts & set(APFParams(passing="colreg").as_dict())
    on = APFParams(passing="colreg", side_renew=True, side_give_way=True, side_brake=True,
                   side_lag=0.5, side_moved=True).as_dict()
    assert opts <= set(on) and on["side_lag"] == 0.5
    assert APFParams(**{k: v for k, v in on.items()}) == APFParams(
        passing="colreg", side_renew=True, side_give_way=True, side_brake=True, side_lag=0.5,
        side_moved=True)


def _rows_defaults() -> dict:
    from controllers.apf_wrap import APFSideWrapper

    return {k: v for k, v in APFSideWrapper.apf_defaults.items() if k != "passing"}


def test_side_rows_defaults_stay_clear_of_a_boat_crossing_from_port_at_027():
    """The side rows' layer (controllers.apf_wrap.APFSideWrapper.apf_defaults) against a boat
    from port at 0.27 m/s on a collision course, the USV on the corrected reference: it stands
    on, brakes inside rho0, and the reference keeps d_safe = 0.5 m from the boat (without
    ``side_present`` it did not, though it never touched the boat)."""
    sides, brakes, clearance = _cross_run(700, from_port=True, **_rows_defaults())
    assert {v[3] for s in sides for v in s.values()} == {"stand-on"} and brakes.any()
    assert clearance > 0.5
    _, _, without = _cross_run(700, from_port=True, **{**_rows_defaults(), "side_present": 0.0})
    assert 0.0 < without < 0.5


def test_side_rows_without_the_braking_term_stay_clear_of_the_same_boat():
    """FSMC-side's and RL-side's layer (controllers.apf_wrap.SIDE_NO_BRAKE, brake_gain 0) in
    the encounter above: the flag is still raised (it adds nothing to the command now), and
    the reference keeps d_safe = 0.5 m all the same."""
    from controllers.apf_wrap import SIDE_NO_BRAKE, APFSideWrapper, FSMCAPFSide, RLAPFSide

    assert FSMCAPFSide.apf_defaults == dict(SIDE_NO_BRAKE)
    assert RLAPFSide.apf_defaults == {**SIDE_NO_BRAKE, "side_path_active": 0.0}
    assert dict(SIDE_NO_BRAKE) == {**APFSideWrapper.apf_defaults, "brake_gain": 0.0}
    kw = {k: v for k, v in SIDE_NO_BRAKE.items() if k != "passing"}
    _, brakes, clearance = _cross_run(700, from_port=True, **kw)
    assert brakes.any() and clearance > 0.5


@pytest.mark.xfail(strict=True, reason="known limitation (results/table5/side/README.md, "
                   "'Not done'): passing astern of a 0.27 m/s boat from starboard on a "
                   "collision course needs more braking than the saturated correction gives")
def test_side_rows_defaults_stay_clear_of_a_boat_crossing_from_starboard_at_027():
    _, _, clearance = _cross_run(700, from_port=False, **_rows_defaults())
    assert clearance > 0.0


def test_side_present_repels_a_closing_boat_whose_look_ahead_point_is_clear():
    """A boat 0.1 m from the inflated disc, on the starboard beam and running aft fast enough
    that its look-ahead point is beyond every radius: the plain side layer's command is the
    attraction alone, side_present adds a push to port; the same boat receding (running away
    to starboard) and a marker at the same place get no second term, and 0 (off) builds the
    layer without it."""
    def z_after(P, V, **kw):
        layer = APFLayer(APFParams(max_obstacles=1, passing="colreg", **kw), 0.1)
        x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
        layer.step(x, np.zeros(3), np.array([0.3, 0.0, 0.0]), np.zeros(3),
                   ObstacleSnapshot(P, V, np.array([0.2])))
        return layer._u[8:17].copy()     # the filter state after the step

    prm = APFParams()
    D = 0.2 + prm.usv_radius + prm.inflation + 0.1
    P = np.array([[0.3, D]])
    aft = np.array([[-0.6, 0.0]])        # closing: relative velocity (0.9, 0) from (-0.3, -D)
    z_off, z_on = z_after(P, aft), z_after(P, aft, side_present=0.3)
    assert z_on[3] < z_off[3] - 1e-6     # the correction velocity turns to port (-y)
    for V in (np.array([[0.0, 0.6]]), np.zeros((1, 2))):   # receding; a marker
        assert np.array_equal(z_after(P, V), z_after(P, V, side_present=0.3))
    assert "side_present" not in APFParams(passing="colreg").as_dict()
    with pytest.raises(ValueError, match="side_present"):
        APFParams(passing="colreg", side_present=5.0)


def _corner_run(mark, **kw):
    """A 0.3 m/s reference east (+y), a quarter circle of 1.5 m radius to north (+x), then
    straight on; a 0.1 m marker at ``mark``; the USV on the corrected
    reference (perfect tracking) and the nominal path as ``side_path``. Returns the time the
    marker is first activated [s], the smallest clearance of the corrected reference [m] and
    the layer."""
    R0, U, L1 = 1.5, 0.3, 4.0
    T1 = L1 / U
    T2 = T1 + 0.5 * np.pi * R0 / U

    def nominal(t):
        out = np.zeros((np.size(t), 4))
        for k, s in enumerate(np.atleast_1d(t)):
            a = (s - T1) * U / R0
            out[k] = ((0.0, -L1 + U * s, 0.0, U) if s < T1 else
                      (R0 - R0 * np.cos(a), R0 * np.sin(a), U * np.sin(a), U * np.cos(a))
                      if s < T2 else (R0 + U * (s - T2), R0, U, 0.0))
        return out

    layer = APFLayer(APFParams(max_obstacles=1, passing="colreg", **kw), 0.1)
    look = np.linspace(0.0, 30.0, 61)
    P, V, r = np.array([mark]), np.zeros((1, 2)), np.array([0.1])
    x = np.array([0.0, -L1, 0.5 * np.pi, U, 0.0, 0.0])
    first, clear = None, []
    for k in range(500):
        t = k * 0.1
        layer.side_path = lambda t=t: (look, nominal(t + look)[:, :2])
        n = nominal(t)[0]
        out = layer.step(x, np.r_[n[:2], np.arctan2(n[3], n[2])], np.r_[n[2:], 0.0],
                         np.zeros(3), ObstacleSnapshot(P, V, r))
        if first is None and layer.modes[0] > 0.5:
            first = t
        v = out.eta_d_dot
        x = np.array([out.eta_d[0], out.eta_d[1], np.arctan2(v[1], v[0]), np.hypot(v[0], v[1]),
                      0.0, 0.0])
        clear.append(float(np.hypot(*(out.eta_d[:2] - P[0]))) - 0.1 - layer.params.usv_radius)
    return first, min(clear), layer


def test_side_path_active_steps_aside_in_time_for_a_marker_just_after_a_corner():
    """A marker 0.45 m outside the line 1 m after a corner (FSMC-side's defaults): the
    straight line along the reference velocity points at it late, and the reference breaks
    d_safe = 0.5 m; activated from its side decision while the path passes it within the
    margin, it is avoided earlier and the reference keeps d_safe. The flag ends with the
    encounter's path CPA (the marker is idle at the end), and 0 builds the layer without it."""
    from controllers.apf_wrap import SIDE_NO_BRAKE

    kw = {k: v for k, v in SIDE_NO_BRAKE.items() if k not in ("passing", "side_path_active")}
    mark = (2.5, 1.95)
    t_off, c_off, _ = _corner_run(mark, **kw)
    t_on, c_on, layer = _corner_run(mark, side_path_active=1.0, **kw)
    assert t_on < t_off - 5.0
    assert c_off < 0.5 < c_on
    assert layer.modes[0] == 0.0 and layer._side_force == [0]
    assert "side_path_active" not in APFParams(passing="colreg").as_dict()
    for bad in (0.5, 3.5):     # outside [rho0, rho0_pred] = [1, 3]
        with pytest.raises(ValueError, match=r"APFParams.side_path_active must be in \[1"):
            APFParams(passing="colreg", side_path_active=bad)
