"""Encounter classification and the passing side of one threat (COLREG rules 13-17).

One decision, shared by the APF layer's passing-side option (:mod:`usvopt.apf`,
``passing = "colreg"``) and the control-barrier safety filter (:mod:`usvopt.cbf`): for an
obstacle at relative position p = p_usv - p_o with velocity v_o, and the USV's intended
velocity v (its nominal reference velocity: the intention, free of the tracker's error and of
sensor noise), which side should the USV pass it on?

Decision (per encounter, taken once when the obstacle becomes a threat; the caller holds it
until the encounter is over, which is the hysteresis)
---------------------------------------------------------------------------------------
1. CPA geometry first. Under constant relative velocity v_rel = v - v_o the USV passes the
   obstacle at the miss vector m = p + max(TCPA, 0) v_rel, TCPA = -(p . v_rel) / |v_rel|^2.
   When |m| >= ``tie_band`` (any |m| > 0 for a static obstacle: passing it on the near side
   is always the least deviation) the encounter already has a side, and the decision keeps
   it: the obstacle's domain is extended on the other side, along -m/|m|. On a curved
   path the caller gives m from the path itself (:func:`path_miss`), and with it the
   USV's intended velocity at that closest approach (:func:`path_decision`): on a
   closed patrol a threat is often first met just before a corner, where the straight
   line along the velocity now passes the obstacle on the wrong side (or misses it) and
   the course now misclassifies the encounter (a boat coming up the next leg head-on looks
   like a crossing one); the course the USV will be on when it meets the obstacle is the
   one COLREG's rules refer to.
   For a crossing vessel this is "cross ahead" when m points ahead of it (m . v_o > 0) and
   "pass astern" otherwise.
2. COLREG as the tie-break (|m| < ``tie_band``: the obstacle is on a collision course, or a
   static obstacle is on the path), with the obstacle's relative bearing beta from the USV's
   course and the angle between the courses:

   * static obstacle (|v_o| < ``v_dynamic``) exactly on the path: pass it keeping it on
     the USV's port side (turn to starboard), like the head-on rule;
   * head-on (rule 14: courses reciprocal within ``head_on_angle``, obstacle ahead within
     that angle): both alter to starboard, port-to-port: the domain is extended to the
     USV's port side;
   * overtaking (rule 13: the USV comes up from more than 22.5 deg abaft the obstacle's beam
     and is faster): the overtaking vessel keeps clear; on a tie it passes keeping the
     obstacle on its port side (same extension as head-on);
   * crossing from starboard (rule 15, give-way; rule 16 "take early and substantial
     action"): pass astern of it: its domain is extended ahead of it, along v_o;
   * crossing from port (rule 17, stand-on): stand on, no side extension. The obstacles of
     these scenes never give way, so the caller's own barrier or repulsion is the action
     rule 17(b) requires when collision cannot be avoided by the give-way vessel alone;
     with ``give_way`` the USV passes astern of it instead, as of one from starboard
     (rule 17(a)(ii): the stand-on vessel may act once the other is not taking action);
   * being overtaken (the obstacle comes up from astern, rule 13 from its side): stand on.

The result is a unit vector ``e`` (the side of the obstacle the USV must not pass on; zero
vector for "stand on") and a code (:data:`STAND_ON`, :data:`CROSS_AHEAD`, ...). A caller
extends the obstacle's disc of radius D to the disc of radius D + b centred at p_o + b e: it
contains the real disc and touches it on the passing side, so a repulsion or a barrier that
keeps out of it steers the USV to the chosen side (a ship domain extended towards the side
not to be used).

References
----------
COLREG 1972, rules 13-17. Fossen (2021), Handbook of Marine Craft Hydrodynamics and Motion
Control, 2nd ed., Section 13 (collision avoidance). Szlapczynski & Szlapczynska (2017),
Review of ship safety domains, Ocean Engineering 145 (domains extended ahead / to starboard).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "Side", "passing_side", "path_miss", "path_decision", "extension", "ENCOUNTER_NAMES",
    "STAND_ON", "CROSS_AHEAD", "PASS_ASTERN",
    "HEAD_ON", "OVERTAKING", "STATIC", "KEEP_SIDE",
]

#: Encounter codes (telemetry stores them as floats).
STAND_ON, CROSS_AHEAD, PASS_ASTERN, HEAD_ON, OVERTAKING, STATIC, KEEP_SIDE = range(7)
ENCOUNTER_NAMES = ("stand-on", "cross-ahead", "pass-astern", "head-on", "overtaking", "static",
                   "keep-side")

#: 22.5 deg abaft the beam (rule 13): the stern sector is within 67.5 deg of dead astern.
_STERN_SECTOR = math.radians(67.5)


class Side(NamedTuple):
    """A passing-side decision.

    Attributes
    ----------
    ex, ey : float
        Unit vector (NED) from the obstacle towards the side the USV must not use; (0, 0) to
        stand on.
    code : int
        Encounter code (:data:`ENCOUNTER_NAMES`).
    """

    ex: float
    ey: float
    code: int


def passing_side(px: float, py: float, vx: float, vy: float, vox: float, voy: float, *,
                 tie_band: float, v_dynamic: float = 0.02,
                 head_on_angle: float = math.radians(22.5),
                 miss: tuple[float, float] | None = None, give_way: bool = False) -> Side:
    """The passing side of one threat (module docstring: CPA geometry, COLREG tie-break).

    Parameters
    ----------
    px, py : float
        USV position relative to the obstacle's centre, p_usv - p_o [m] (NED).
    vx, vy : float
        The USV's intended velocity [m/s] (NED).
    vox, voy : float
        The obstacle's velocity [m/s] (NED).
    tie_band : float
        Miss distance below which the encounter has no side yet [m] (centre to centre).
    v_dynamic : float
        Speed from which the obstacle counts as moving [m/s].
    head_on_angle : float
        Half-width of the head-on sector and of the reciprocal-course test [rad].
    miss : tuple of 2 float, optional
        The miss vector m [m] when the caller predicts it better than the straight line
        (e.g. along the USV's curved reference path, :func:`path_miss`); else the
        constant-relative-velocity CPA.
    give_way : bool
        On a tie, pass astern of a vessel crossing from port as well, instead of standing on:
        rule 17(a)(ii) and (b) for a give-way vessel that takes no action (the scenes'
        boats never give way).

    Returns
    -------
    Side
    """
    if miss is None:
        rx, ry = vx - vox, vy - voy
        r2 = rx * rx + ry * ry
        t = max(-(px * rx + py * ry) / r2, 0.0) if r2 > 1e-12 else 0.0
        mx, my = px + t * rx, py + t * ry
    else:
        mx, my = float(miss[0]), float(miss[1])
    mn = math.hypot(mx, my)
    so = math.hypot(vox, voy)
    moving = so >= v_dynamic
    if mn >= (tie_band if moving else 1e-6):
        code = KEEP_SIDE
        if moving and _crossing(vx, vy, vox, voy, head_on_angle):
            code = CROSS_AHEAD if mx * vox + my * voy > 0.0 else PASS_ASTERN
        return Side(-mx / mn, -my / mn, code)
    sv = math.hypot(vx, vy)
    if sv < 1e-9:
        return Side(0.0, 0.0, STAND_ON)
    hx, hy = vx / sv, vy / sv
    port = (hy, -hx)  # NED: the port normal of a course (hx, hy) is (hy, -hx)
    if not moving:
        return Side(port[0], port[1], STATIC)
    # Relative bearing of the obstacle from the USV's course, and of the USV from the
    # obstacle's course (both in (-pi, pi], positive to starboard).
    beta = _bearing(hx, hy, -px, -py)
    ux, uy = vox / so, voy / so
    beta_o = _bearing(ux, uy, px, py)
    if hx * ux + hy * uy < -math.cos(head_on_angle) and abs(beta) < head_on_angle:
        return Side(port[0], port[1], HEAD_ON)
    if abs(beta_o) > math.pi - _STERN_SECTOR and sv > so:
        return Side(port[0], port[1], OVERTAKING)
    if abs(beta) > math.pi - _STERN_SECTOR:
        return Side(0.0, 0.0, STAND_ON)  # being overtaken
    if beta > 0.0:
        return Side(ux, uy, PASS_ASTERN)  # crossing from starboard: give way
    if give_way:
        return Side(ux, uy, PASS_ASTERN)  # crossing from port, the other never gives way
    return Side(0.0, 0.0, STAND_ON)       # crossing from port: stand on


def _bearing(hx: float, hy: float, dx: float, dy: float) -> float:
    """Angle from the unit course (hx, hy) to the direction (dx, dy), positive to starboard."""
    return math.atan2(hx * dy - hy * dx, hx * dx + hy * dy)


def _crossing(vx, vy, vox, voy, head_on_angle) -> bool:
    """Courses neither reciprocal nor parallel within head_on_angle (a crossing encounter)."""
    c = (vx * vox + vy * voy) / (math.hypot(vx, vy) * math.hypot(vox, voy) + 1e-12)
    return abs(c) < math.cos(head_on_angle)


def path_miss(p_path: np.ndarray, p_o: np.ndarray, v_o: np.ndarray, tau: np.ndarray
              ) -> tuple[np.ndarray, int]:
    """Miss vector along a predicted path: the closest approach to a constant-velocity obstacle.

    Parameters
    ----------
    p_path : ndarray (k, 2)
        The USV's predicted positions at the look-ahead times ``tau`` [m].
    p_o, v_o : ndarray (2,)
        The obstacle's position [m] and velocity [m/s] now.
    tau : ndarray (k,)
        Look-ahead times [s], from 0.

    Returns
    -------
    m : ndarray (2,)
        p_path[j] - (p_o + tau[j] v_o) at the closest sample j [m].
    j : int
    """
    rel = p_path - (p_o[None, :] + tau[:, None] * v_o[None, :])
    j = int(np.argmin(rel[:, 0] ** 2 + rel[:, 1] ** 2))
    return rel[j], j


def extension(px: float, py: float, ex: float, ey: float, D: float, b_max: float) -> float:
    """The extension b of a disc of radius D towards e that keeps the USV outside it [m].

    The extended disc (radius D + b, centre p_o + b e) leaves p = p_usv - p_o outside while
    |p - b e| >= D + b, i.e. b <= (|p|^2 - D^2) / (2 (p . e + D)); half of that bound, capped
    at ``b_max``, leaves room at the start of the encounter. 0 for e = 0 (stand on) or a USV
    already inside the disc.
    """
    if b_max <= 0.0 or (ex == 0.0 and ey == 0.0):
        return 0.0
    den = 2.0 * (px * ex + py * ey + D)
    lim = (px * px + py * py - D * D) / den if den > 0.0 else b_max
    return min(b_max, max(0.5 * lim, 0.0))


def path_decision(p_path: np.ndarray, p_o: np.ndarray, v_o: np.ndarray, tau: np.ndarray
                  ) -> tuple[tuple[float, float], tuple[float, float]]:
    """Miss vector and the USV's intended velocity at the closest approach along a path.

    The inputs of :func:`passing_side` for a curved intended path (module docstring, step 1):
    ``miss`` from :func:`path_miss` and, as the USV's velocity, the path's finite-difference
    velocity around the closest sample.

    Parameters
    ----------
    p_path : ndarray (k, 2), k >= 2
        The USV's intended positions at the look-ahead times ``tau`` [m].
    p_o, v_o : ndarray (2,)
        The obstacle's position [m] and velocity [m/s] now.
    tau : ndarray (k,)
        Increasing look-ahead times [s], from 0.

    Returns
    -------
    miss : tuple of 2 float
        [m].
    velocity : tuple of 2 float
        [m/s].
    """
    m, j = path_miss(p_path, p_o, v_o, tau)
    a, b = (j, j + 1) if j + 1 < len(tau) else (j - 1, j)
    dt = float(tau[b] - tau[a])
    vel = (p_path[b] - p_path[a]) / dt
    return (float(m[0]), float(m[1])), (float(vel[0]), float(vel[1]))
