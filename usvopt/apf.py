"""Velocity-modulated artificial potential field (APF) avoidance layer (article Section 3.2).

A reactive layer in front of any tracking controller: it corrects the reference the controller
tracks, eta_d,corr = eta_d + [delta; psi_off], and returns the corrected reference with
continuous first and second derivatives (the sliding-mode laws need eta_d_ddot).

Potentials (usvopt/README.md §5; CasADi SX expressions, forces by AD)
---------------------------------------------------------------------
With q the evaluation point and v its velocity (by default the corrected reference point
p_d + delta and its velocity; ``evaluate_at = "usv"``: the USV's measured position and
velocity), p_t the attraction target (the nominal reference point p_d(t), the article's moving
virtual target, so U_att = 1/2 k_a |delta|^2; with ``"usv"``, p - delta, which again acts on
the correction alone) and rho_i the clearance to obstacle i (centre distance minus the
obstacle's radius, the USV's radius and the ``inflation``, so one influence radius serves a
0.1 m marker and a 0.7 m boat and rho = 0 is the safety boundary; zero radii and inflation
give the article's centre distance)::

    U_att        = 1/2 k_a |q - p_t|^2
    U_rep,i      = 1/2 k_r  (1/rho_i - 1/R_i)^2               rho_i <= R_i  (static)
    U_rep,i      = 1/2 k_rd (1/rho_i - 1/R_i)^2 psi_i          rho_i <= R_i  (moving)
    psi_i        = exp(-gamma (eta_rel . v_rel) / (|eta_rel| |v_rel| + eps))
    eta_rel      = q - p_i (+ T_la v_rel),  v_rel = v - v_i
                   (approaching: eta_rel . v_rel < 0, psi > 1; receding: psi < 1)
    F            = -grad_q (U_att + sum_i on_i U_rep,i)        (exact, by CasADi AD)

so the force of a moving obstacle includes the gradient of psi with respect to q, which the
article leaves to "the chain rule". ``gamma = 0`` gives psi = 1: the classical APF. An obstacle
counts as moving when its measured speed is at least ``v_dynamic``. Units: U [m^2], F [m],
k_a [-], k_r and k_rd [m^4]; the velocity command is P F / tau_APF [m/s]. Additions of ours,
each a parameter that switches off: the look-ahead T_la (``look_ahead``, 0 = off: the relative
position T_la seconds ahead, at constant relative velocity, enters the repulsion; it is what
lets this sluggish vessel start in time, results/figures/README_apf.md); the anisotropic
mobility P = I - (1 - g) t t^T (``along_track_gain`` g, 1 = off; t the nominal path direction: braking along a
time-parametrised patrol is a lag to be made up later, so the layer prefers stepping aside;
P is positive definite, so the correction still descends U); and the ``starboard_bias`` (0 =
off: a virtual disc grown to the port side, COLREG-style passing; off by default, it did not
help here).

Event-triggered decision logic (per obstacle, every control step)
-----------------------------------------------------------------
* detection: rho <= rho_detect; beyond it an obstacle is ignored (padded slots are masked);
* prediction (constant relative velocity): TCPA = -(eta_rel . v_rel) / |v_rel|^2 and DCPA,
  the clearance at max(TCPA, 0) (the current clearance once past the CPA);
* threat level theta = clip(1 - DCPA+ / threat_distance, 0, 1) * clip(1 - TCPA+ / horizon,
  0, 1) in [0, 1] (x+ = max(x, 0)), non-increasing in both; 0 for undetected obstacles;
* activation: mode 1 ("proximity") when rho <= rho0; mode 2 ("predicted") when it is predicted
  to violate the margin, DCPA < margin with 0 < TCPA <= horizon. A mode-1 obstacle repels with
  the influence radius R = rho0 (the article's potential); a mode-2 obstacle with
  R = rho0_pred >= rho0. This is our reading of the article's "the repulsive term is
  activated" when the predicted separation is too small: with the article's potential, which
  vanishes beyond rho0, an activation by prediction alone would not change the force at all
  (``rho0_pred = rho0`` restores that literal reading);
* hysteresis: a proximity activation holds until rho > rho_clear > rho0 (the article's
  hysteresis); a predicted one until its DCPA exceeds margin_clear > margin (so a threat that
  the correction has already resolved stops pushing: no "herding" by a boat that passes
  astern);
* recovery: while no obstacle is active the correction returns to zero, the velocity command
  being -delta / recovery_time (the recovery factor ramps the correction down exponentially
  with time constant recovery_time, through the smoothing filter below);
* saturation: the velocity command is saturated in norm, |w| <= v_max (the article's bounded
  correction of Remark 2).

Passing side (option ``passing = "colreg"``, ours; ``"none"`` is the article's layer)
------------------------------------------------------------------------------------
Without a notion of passing side the repulsion of a vessel crossing at a speed close to the
USV's own herds the USV ahead of it (results/table5/collisions.md). With the option, each
threat gets a side when its clearance first falls to rho0_pred, decided by
:func:`usvopt.encounters.passing_side` from the CPA geometry of the measured relative position
and the nominal reference velocity (cross ahead / pass astern / keep the near side; COLREG
rules 13-17 as the tie-break, documented there), and held until the clearance exceeds
rho_detect + side_release (hysteresis: the side never flips within an encounter). The threat's
disc is extended by b <= side_offset towards the side not to be used
(:func:`usvopt.encounters.extension`), which replaces the starboard bias in the same
potentials: the repulsion then pushes the correction to the chosen side. Where no side is safe
(two close threats extended towards each other, or a stand-on threat closing inside rho0) a
braking term, brake_gain v_max along -t (the nominal path direction), is added to the velocity
command before the saturation; with ``side_brake`` and ``side_stop``, a threat to be passed
astern whose straight-line CPA lies inside margin_clear brakes beyond the saturation, by
brake_gain |v_d| (the corrected reference slows by that fraction of the nominal speed;
|delta_dot| <= v_max then holds across the path only). Options of the side logic, each off by
default (results/table5/side/README.md): ``side_lag`` grows each disc by the USV's lag towards
it (the field acts on the corrected reference, which the tracker follows with a lag: the
repulsion then acts as if at the nearer of the two); ``side_renew`` ends an encounter once its
threat recedes, so a later approach is decided afresh; ``side_give_way`` passes astern of a
vessel crossing from port on a tie; ``side_brake`` brakes while giving way to a crossing vessel
and never while crossing ahead of one; ``side_moved`` decides an encounter again once an
obstacle decided at rest starts to move; ``side_present`` adds the repulsion of a moving
obstacle's present relative position to the look-ahead one; ``side_path_active`` activates a
static obstacle the intended path passes within the margin from its side decision on, not
only once the straight line along the reference velocity points at it. Everything else
(potentials, psi(v_rel), the decision logic, the filters) is the plain layer's, and
``passing = "none"`` builds exactly the plain layer's function (same outputs bit for bit, same
parameter dict).

Correction dynamics (why eta_d_ddot exists and is continuous)
-------------------------------------------------------------
The article integrates v_APF directly (eta_d,corr = eta_d + int v_APF dt), which makes the
corrected reference velocity jump whenever an obstacle is activated or released and gives no
second derivative. Here the saturated velocity command w (piecewise constant over a control
period) drives a critically damped second-order filter whose output is the correction
velocity::

    delta_dot = v_f,   v_f_ddot + 2 omega_f v_f_dot + omega_f^2 v_f = omega_f^2 w

so delta, delta_dot = v_f and delta_ddot = v_f_dot are states of a linear filter driven by a
bounded input: all three are continuous in time. The filter's impulse response is non-negative
with unit integral, so |delta_dot| <= v_max (without ``side_stop``), and |delta_ddot| <= 2
omega_f v_max / e (omega_f v_max / e for a single step of w); the defaults (omega_f = 0.7
rad/s, v_max = 0.2 m/s) keep the correction within what CyberShip II's thrusters can follow.
The filter is integrated exactly (matrix exponential, input held over the period). With
``heading = "course"`` (default) the heading reference is turned by the angle between the
nominal and the corrected path velocity, filtered by a critically damped third-order filter
(triple pole omega_h), so psi_off and its first two derivatives are states too: the vessel
turns into its avoidance instead of swaying (its sway force, 1.5 N, allows about 0.04 m/s^2).
``heading = "nominal"`` is the article's position-only correction.

References
----------
Xie, Liu & Li, Drones 2026, 10(6):441, Section 3.2 (U_att, U_rep static/dynamic, psi(v_rel),
v_APF = F_APF / tau_APF, decision logic, Remark 2 on the bounded correction).
Khatib (1986), Int. J. Robotics Research 5(1) (the classical APF).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Callable, NamedTuple

import casadi as ca
import numpy as np
from scipy.linalg import expm

from .validation import check_bool, check_choice, check_int, check_range
from .angles import wrap, wrap_expr_exact
from .fastcall import FastFunction
from .encounters import (CROSS_AHEAD, ENCOUNTER_NAMES, PASS_ASTERN, STAND_ON, extension, passing_side,
                         path_decision, path_miss)
from .obstacles import ObstacleSnapshot, ObstacleTrajectories
from .scenarios import USV_RADIUS

__all__ = [
    "APFParams", "APFLayer", "APFOutput", "potential_expr", "assessment_expr", "MODE_OFF",
    "MODE_PROXIMITY", "MODE_PREDICTED",
]

#: Obstacle modes of the decision logic.
MODE_OFF, MODE_PROXIMITY, MODE_PREDICTED = 0, 1, 2

#: Where padded (absent) obstacles sit [m]: beyond every radius, masked anyway.
_FAR = 1.0e6

#: The packed passing-side input of a slot without a side or growth (off_x, off_y, ext).
_NO_SIDE = (0.0, 0.0, 0.0)


@dataclass(frozen=True, kw_only=True)
class APFParams:
    """Parameters of the velocity-modulated APF layer (every threshold is one of them).

    Attributes
    ----------
    gamma : float
        Velocity-modulation factor of psi(v_rel) [-]; 0 is the classical APF.
    eps : float
        Regulariser of psi's denominator [m^2/s].
    k_a : float
        Attractive gain [-].
    k_r, k_rd : float
        Repulsive gains of static and moving obstacles [m^4].
    tau_apf : float
        Time constant of the force-to-velocity map v_APF = F / tau_APF [s].
    along_track_gain : float
        Our addition (1 disables it), in (0, 1]: the component of F along the nominal path
        direction is scaled by it before the velocity map, w = P F / tau_APF with
        P = I - (1 - gain) t t^T positive definite (a preconditioned gradient flow: U still
        decreases). Below 1 the layer prefers stepping aside to braking, which on a
        time-parametrised patrol is a lag that must be made up later.
    v_max : float
        Saturation of the velocity correction |w| [m/s].
    rho0 : float
        Influence radius (clearance) of an obstacle activated by proximity [m].
    rho0_pred : float
        Influence radius of an obstacle activated by prediction [m], >= rho0.
    rho_clear : float
        Release clearance of the proximity hysteresis [m], > rho0.
    rho_detect : float
        Detection clearance [m], >= rho_clear and rho0_pred.
    rho_min : float
        Below this clearance 1/rho is taken of a smooth positive extension
        rho_min exp((rho - rho_min) / rho_min) (finite, still repulsive, inside contact) [m].
    margin : float
        Predicted minimum clearance (DCPA) below which an obstacle is activated [m].
    margin_clear : float
        Release margin [m], > margin: a predicted threat stays active until its DCPA (the
        current clearance once past the CPA) exceeds it.
    horizon : float
        Prediction horizon on TCPA [s]; also the TCPA scale of the threat level.
    threat_distance : float
        DCPA at which the threat level falls to zero [m].
    v_dynamic : float
        Measured speed from which an obstacle is treated as moving (U_rep,dynamic) [m/s].
    usv_radius : float
        Radius of the disc bounding the USV [m]; default :data:`usvopt.scenarios.USV_RADIUS`.
    inflation : float
        Every obstacle is grown by this much [m] before the clearance rho is measured
        (obstacle inflation): rho = 0 is the boundary the layer keeps out of, e.g. the
        scenario's safety distance d_safe, so that the potential's singularity sits there and
        not at contact. Every radius below (rho0, rho_clear, ...) and the margin are measured
        from the inflated disc.
    starboard_bias : float
        Our addition (not in the article), 0 disables it: each obstacle's repulsion acts as a
        disc enlarged by this much [m] towards the port side of the nominal path, which
        contains the real disc, so the USV passes obstacles on its port side (COLREG-style)
        and an obstacle dead ahead does not leave it braking in a local minimum.
    look_ahead : float
        Our addition (not in the article), 0 disables it: the repulsive potentials are
        evaluated on the relative position this far ahead [s] at constant relative velocity,
        eta_rel + look_ahead v_rel, so that a slow vessel starts avoiding in time.
    filter_omega : float
        Bandwidth of the critically damped correction filter [rad/s].
    recovery_time : float
        Time constant of the return of the correction to zero once clear [s];
        at least 2 / filter_omega (keeps the return loop well damped).
    recover_tol : float
        Correction size [m] below which the layer reports itself inactive after recovery.
    heading : {"nominal", "course"}
        Keep the nominal heading reference, or turn it with the corrected path velocity.
    heading_omega : float
        Bandwidth of the heading-offset filter (``heading = "course"``) [rad/s].
    evaluate_at : {"usv", "reference"}
        Evaluate the field at the USV's measured position and velocity, or at the corrected
        reference point and velocity (independent of the tracker's error).
    max_obstacles : int
        Obstacles the compiled function takes (padded and masked beyond those present).
    passing : {"none", "colreg"}
        ``"none"`` (default): the article's layer as above. ``"colreg"`` (our addition): a
        passing side per threat (module docstring, "Passing side"); the fields below apply
        only then, and are left out of :meth:`as_dict` otherwise, so a plain layer's
        parameters (and their hash) are those of the layer without the option.
    side_offset : float
        Largest extension b of a threat's disc towards the side not to be passed [m].
    side_tie_band : float
        Predicted miss distance (centre to centre) below which COLREG decides the side [m].
    side_release : float
        A side is decided when the threat's clearance first falls to rho0_pred; the encounter
        ends (its side may be decided again) once its clearance exceeds rho_detect +
        side_release [m] (hysteresis).
    brake_gain : float
        Fraction of v_max of the along-track braking command added while no side is safe
        (two active threats extended towards each other's passing side, or a stand-on
        threat closing inside the margin) [-].
    side_renew : bool
        Also end an encounter once its threat recedes (p . v_rel >= 0, measured) outside
        rho0_pred, so the next approach of the same obstacle is decided afresh (a boat waiting
        at its start when the USV first passes it, crossing the course later). False: the
        encounter lasts until rho_detect + side_release.
    side_give_way : bool
        On a tie (``side_tie_band``), pass astern of a vessel crossing from port too instead
        of standing on (:func:`usvopt.encounters.passing_side`'s ``give_way``): the scenes'
        boats never give way (COLREG rule 17(a)(ii), (b)).
    side_brake : bool
        Braking by the side of the closing threats within rho0_pred: brake while one is to
        be passed astern (giving way to a crossing vessel is letting it pass), and never
        while one is to be crossed ahead of (braking would stop the USV in its path; this
        overrides the other braking conditions).
    side_lag : float
        Largest growth of an obstacle's disc by the USV's lag towards it [m] (0: off): the
        disc grows by min(side_lag, max(0, rho_ref - rho_usv)), rho_ref and rho_usv the
        clearances of the corrected reference point and of the USV, so the repulsion acting
        on the reference acts as if at the nearer of the two (the tracker's lag is the
        reference's clearance the USV does not keep).
    side_moved : bool
        End an encounter decided while its obstacle was at rest (speed below v_dynamic) once
        the obstacle moves, so that it is decided again as a moving one (a boat waiting at
        its start when the USV passes it, crossing the course later). False: the decision
        holds until rho_detect + side_release.
    side_stop : bool
        With ``side_brake``, brake for a threat to be passed astern outside the bounded
        correction, and only while its straight-line CPA lies inside margin_clear: the
        along-track command -brake_gain |v_d| t (the reference can slow to a stop along the
        nominal path) is added to the saturated rest. Passing astern of a vessel at close to
        the USV's own speed needs it: the correction bounded at v_max cannot slow the
        reference below |v_d| - v_max. The other braking (boxed in, stand-on) stays inside
        the saturation: beyond it, it made the rows worse. On the Table 5 scene it does not
        make the side rows safer (results/table5/side/README.md, "Braking beyond the bounded
        correction"), so it is off.
    side_present : float
        Influence radius [m] of a second repulsion of each active moving obstacle while it
        closes (eta_rel . v_rel < 0 at the present relative position): the article's
        potential (k_rd, psi) of the present relative position and the real disc (0: off).
        The look-ahead potential acts at the relative position look_ahead seconds ahead: once
        that point is past the obstacle's CPA, the present clearance is not what it holds.
        A default of the side rows (controllers/apf_wrap.py), its radius chosen on TUNE trials
        (results/table5/side/README.md, "The present clearance").
    side_path_active : float
        Influence radius [m] (0: off, else in [rho0, rho0_pred]) of a static obstacle
        activated from the decision of its side while the intended path (``side_path``)
        passes it within the margin, until the path's closest approach to it (a proximity
        activation, held as such). The straight-line DCPA along the reference velocity
        activates an obstacle met just after a corner late, with little of the bounded
        correction's travel left to step across the path. Without ``side_path`` it does
        nothing. A default (1.0) of the side rows but RL-side in the realistic condition
        (controllers/apf_wrap.py; results/table5/side/README.md, "Activation along the path").
    """

    gamma: float = 1.0
    eps: float = 1e-3
    k_a: float = 1.0
    k_r: float = 1.0
    k_rd: float = 1.0
    tau_apf: float = 1.0
    along_track_gain: float = 0.6
    v_max: float = 0.2
    rho0: float = 1.0
    rho0_pred: float = 3.0
    rho_clear: float = 2.0
    rho_detect: float = 6.0
    rho_min: float = 0.1
    margin: float = 0.3
    margin_clear: float = 0.6
    horizon: float = 15.0
    threat_distance: float = 2.0
    v_dynamic: float = 0.02
    usv_radius: float = USV_RADIUS
    inflation: float = 0.5
    starboard_bias: float = 0.0
    look_ahead: float = 6.0
    filter_omega: float = 0.7
    recovery_time: float = 4.0
    recover_tol: float = 0.005
    heading: str = "course"
    heading_omega: float = 0.7
    evaluate_at: str = "reference"
    max_obstacles: int = 16
    passing: str = "none"
    side_offset: float = 0.8
    side_tie_band: float = 1.5
    side_release: float = 1.0
    brake_gain: float = 0.5
    side_renew: bool = False
    side_give_way: bool = False
    side_brake: bool = False
    side_lag: float = 0.0
    side_moved: bool = False
    side_stop: bool = False
    side_present: float = 0.0
    side_path_active: float = 0.0

    def __post_init__(self):
        pos = dict(low=0.0, low_open=True)
        check_range(self, "gamma", low=0.0, high=20.0)
        check_range(self, "eps", **pos)
        check_range(self, "k_a", **pos)
        check_range(self, "k_r", low=0.0)
        check_range(self, "k_rd", low=0.0)
        check_range(self, "tau_apf", **pos)
        check_range(self, "along_track_gain", low=0.0, high=1.0, low_open=True)
        check_range(self, "v_max", **pos)
        check_range(self, "rho_min", **pos)
        check_range(self, "rho0", low=self.rho_min, low_open=True)
        check_range(self, "rho0_pred", low=self.rho0)
        check_range(self, "rho_clear", low=self.rho0, low_open=True)
        check_range(self, "rho_detect", low=max(self.rho_clear, self.rho0_pred))
        check_range(self, "margin", low=0.0, high=self.rho_detect, low_open=True)
        check_range(self, "margin_clear", low=self.margin, low_open=True)
        check_range(self, "horizon", **pos)
        check_range(self, "threat_distance", **pos)
        check_range(self, "v_dynamic", low=0.0)
        check_range(self, "usv_radius", low=0.0)
        check_range(self, "inflation", low=0.0)
        check_range(self, "starboard_bias", low=0.0)
        check_range(self, "look_ahead", low=0.0, high=30.0)
        check_range(self, "filter_omega", **pos)
        check_range(self, "recovery_time", low=2.0 / self.filter_omega)
        check_range(self, "recover_tol", **pos)
        check_choice(self, "heading", ("nominal", "course"))
        check_range(self, "heading_omega", **pos)
        check_choice(self, "evaluate_at", ("usv", "reference"))
        check_int(self, "max_obstacles", low=1, high=256)
        check_choice(self, "passing", ("none", "colreg"))
        check_range(self, "side_offset", low=0.0)
        check_range(self, "side_tie_band", low=0.0)
        check_range(self, "side_release", low=0.0)
        check_range(self, "brake_gain", low=0.0, high=1.0)
        check_bool(self, "side_renew")
        check_bool(self, "side_give_way")
        check_bool(self, "side_brake")
        check_range(self, "side_lag", low=0.0)
        check_bool(self, "side_moved")
        check_bool(self, "side_stop")
        check_range(self, "side_present", low=0.0, high=self.rho0)
        if self.side_path_active != 0.0:
            check_range(self, "side_path_active", low=self.rho0, high=self.rho0_pred)

    def as_dict(self) -> dict:
        """The parameters as a JSON-able dict; without the passing-side fields when
        ``passing = "none"`` (the plain layer's dict, as before the option existed), and
        without each of the passing side's safety options that is off (the side layer's dict
        as before those options existed: a layer that does not use them keeps its hash)."""
        d = asdict(self)
        if self.passing == "none":
            for k in _PASSING_FIELDS:
                d.pop(k)
        else:
            for k, off in _SAFETY_OFF.items():
                if d[k] == off:
                    d.pop(k)
        return d


#: The fields of the passing-side option (:attr:`APFParams.passing`).
_PASSING_FIELDS = ("passing", "side_offset", "side_tie_band", "side_release", "brake_gain",
                   "side_renew", "side_give_way", "side_brake", "side_lag", "side_moved",
                   "side_stop", "side_present", "side_path_active")

#: The passing side's safety options and their "off" values.
_SAFETY_OFF = {"side_renew": False, "side_give_way": False, "side_brake": False, "side_lag": 0.0,
               "side_moved": False, "side_stop": False, "side_present": 0.0,
               "side_path_active": 0.0}


# ---------------------------------------------------------------------- expressions
def _norm(x):
    # The tiny floor keeps the gradient finite at the centre (never reached in practice).
    return ca.sqrt(ca.sumsqr(x) + 1e-12)


def _soft_rho(rho, rho_min):
    """rho above rho_min, else a smooth positive C1 extension (value rho_min, slope 1)."""
    return ca.if_else(rho >= rho_min, rho, rho_min * ca.exp((rho - rho_min) / rho_min))


def potential_expr(q, v, p_t, P, V, r, R, on, n_b, prm: APFParams, off=None, ext=None):
    """Total potential U(q) [m^2] and the per-obstacle psi (1 x N), as SX expressions.

    With ``prm.starboard_bias`` b > 0 each obstacle acts as the virtual disc of radius r + b
    centred b to the left of the nominal path direction (unit left normal ``n_b``): it contains
    the real disc and touches it on the right, so the field steers the USV to pass with the
    obstacle on its port side (COLREG rules 14-15 style) and breaks the symmetry of an obstacle
    dead ahead, while q enters exactly as before (the forces stay exact gradients).

    Parameters
    ----------
    q, v : SX (2,)
        Evaluation point [m] and its velocity [m/s] (NED).
    p_t : SX (2,)
        Attraction target [m].
    P, V : SX (2, N)
        Obstacle centres [m] and velocities [m/s].
    r : SX (1, N)
        Obstacle radii [m].
    R : SX (1, N)
        Influence radii of the repulsion [m].
    on : SX (1, N)
        1 where the obstacle's repulsion is active, else 0.
    n_b : SX (2,)
        Unit left normal of the nominal path direction (used by the starboard bias).
    prm : APFParams
    off, ext : SX (2, N) and (1, N), optional
        Per-obstacle extensions of the passing side (``passing = "colreg"``), the vector
        b_i e_i and its length b_i: obstacle i acts as the disc of radius r_i + b_i centred
        at P_i + b_i e_i, replacing the starboard bias. None: the plain layer.
    """
    U = 0.5 * prm.k_a * ca.sumsqr(q - p_t)
    n = P.shape[1]
    b = prm.starboard_bias
    psis = []

    def clearance_psi(eta_rel, v_rel, radius, grow):
        # The (softened) clearance of the disc radius + grow and psi(v_rel) at eta_rel.
        dist = _norm(eta_rel)
        rho = _soft_rho(dist - radius - grow - prm.usv_radius - prm.inflation, prm.rho_min)
        psi = ca.exp(-prm.gamma * ca.dot(eta_rel, v_rel) / (dist * _norm(v_rel) + prm.eps))
        return rho, psi

    for i in range(n):
        v_rel = v - V[:, i]
        # Look-ahead: the relative position look_ahead seconds ahead at constant relative
        # velocity (0: the article's potential of the current relative position).
        if off is None:
            eta_rel = q - (P[:, i] + b * n_b) + prm.look_ahead * v_rel
        else:
            eta_rel = q - (P[:, i] + off[:, i]) + prm.look_ahead * v_rel
        grow = b if off is None else ext[i]
        rho, psi = clearance_psi(eta_rel, v_rel, r[i], grow)
        moving = _norm(V[:, i]) >= prm.v_dynamic
        base = (1.0 / rho - 1.0 / R[i]) ** 2
        u_i = ca.if_else(moving, 0.5 * prm.k_rd * base * psi, 0.5 * prm.k_r * base)
        U = U + on[i] * ca.if_else(rho <= R[i], u_i, 0.0)
        if off is not None and prm.side_present > 0.0:
            # A moving obstacle's present relative position repels too while it closes, with
            # the influence radius side_present (the real disc): the look-ahead point is past
            # its CPA when the present clearance is the smallest; once it recedes, pushing
            # on would herd the USV along its track.
            e_now = q - P[:, i]
            rho_now, psi_now = clearance_psi(e_now, v_rel, r[i], 0.0)
            u_now = 0.5 * prm.k_rd * (1.0 / rho_now - 1.0 / prm.side_present) ** 2 * psi_now
            near = ca.logic_and(moving, rho_now <= prm.side_present)
            U = U + on[i] * ca.if_else(ca.logic_and(near, ca.dot(e_now, v_rel) < 0.0), u_now,
                                       0.0)
        psis.append(ca.if_else(moving, psi, 1.0))
    return U, ca.horzcat(*psis)


def assessment_expr(q, v, P, V, r, mask, prm: APFParams):
    """Per-obstacle clearance, TCPA, DCPA and threat level (each 1 x N) as SX expressions.

    TCPA = -(eta_rel . v_rel) / |v_rel|^2 [s] (0 when the relative speed vanishes); DCPA [m]
    is the clearance at max(TCPA, 0) under constant relative velocity. The threat level
    theta = clip(1 - DCPA+ / threat_distance, 0, 1) * clip(1 - TCPA+ / horizon, 0, 1) for a
    detected obstacle (rho <= rho_detect), else 0.
    """
    n = P.shape[1]
    rho, tcpa, dcpa, theta = [], [], [], []
    for i in range(n):
        eta_rel = q - P[:, i]
        v_rel = v - V[:, i]
        rad = r[i] + prm.usv_radius + prm.inflation
        rho_i = _norm(eta_rel) - rad
        t_i = -ca.dot(eta_rel, v_rel) / (ca.sumsqr(v_rel) + 1e-9)
        t_plus = ca.fmax(t_i, 0.0)
        d_i = _norm(eta_rel + t_plus * v_rel) - rad
        detected = ca.logic_and(mask[i] > 0.5, rho_i <= prm.rho_detect)
        th = (ca.fmin(ca.fmax(1.0 - ca.fmax(d_i, 0.0) / prm.threat_distance, 0.0), 1.0)
              * ca.fmin(ca.fmax(1.0 - t_plus / prm.horizon, 0.0), 1.0))
        rho.append(rho_i)
        tcpa.append(t_i)
        dcpa.append(d_i)
        theta.append(ca.if_else(detected, th, 0.0))
    return ca.horzcat(*rho), ca.horzcat(*tcpa), ca.horzcat(*dcpa), ca.horzcat(*theta)


def _filter_matrices(prm: APFParams, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of the correction filters over a period h [s].

    State z = [delta (2), v_f (2), a_f (2), psi_off, psi_off_dot, psi_off_ddot], input
    [w_x, w_y, theta]. Position, per axis: delta' = v_f, v_f' = a_f,
    a_f' = wf^2 (w - v_f) - 2 wf a_f. Heading: psi''' = wh^3 (theta - psi) - 3 wh^2 psi'
    - 3 wh psi''.
    """
    wf, wh = prm.filter_omega, prm.heading_omega
    A = np.zeros((9, 9))
    B = np.zeros((9, 3))
    for ax in range(2):
        d, v, a = ax, 2 + ax, 4 + ax
        A[d, v] = 1.0
        A[v, a] = 1.0
        A[a, v] = -wf**2
        A[a, a] = -2 * wf
        B[a, ax] = wf**2
    A[6, 7] = 1.0
    A[7, 8] = 1.0
    A[8, 6], A[8, 7], A[8, 8] = -wh**3, -3 * wh**2, -3 * wh
    B[8, 2] = wh**3
    E = expm(np.block([[A, B], [np.zeros((3, 12))]]) * h)
    return E[:9, :9], E[:9, 9:]


class APFOutput(NamedTuple):
    """Result of one :meth:`APFLayer.step`.

    Attributes
    ----------
    eta_d, eta_d_dot, eta_d_ddot : ndarray (3,)
        Corrected reference (heading wrapped) and its derivatives.
    info : dict of str to float
        Telemetry (see :meth:`APFLayer.step`).
    """

    eta_d: np.ndarray
    eta_d_dot: np.ndarray
    eta_d_ddot: np.ndarray
    info: dict


class APFLayer:
    """The APF avoidance layer: decision logic, potential forces, smoothing filter.

    Parameters
    ----------
    params : APFParams
    period : float
        Control period [s] (the layer steps once per control step).

    Attributes
    ----------
    potential : casadi.Function
        ``(q, v, p_t, P, V, r, R, on, n_b) -> (U, psi)``.
    force : casadi.Function
        ``(q, v, p_t, P, V, r, R, on, n_b) -> F = -dU/dq`` (AD).
    assess : casadi.Function
        ``(q, v, P, V, r, mask) -> (rho, tcpa, dcpa, theta)``.
    step_function : casadi.Function
        One step of the layer (decision logic, forces, saturation, filter); see the source.
    """

    def __init__(self, params: APFParams | None = None, period: float = 0.01, *,
                 compiler: Callable[[ca.Function], ca.Function] | None = None):
        self.params = prm = params if params is not None else APFParams()
        if not isinstance(prm, APFParams):
            raise ValueError(f"APFLayer.params must be an APFParams; got {type(prm).__name__}")
        self.period = check_range("APFLayer", "period", period, low=0.0, low_open=True, high=1.0)
        N = prm.max_obstacles
        q, v, p_t = ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("p_t", 2)
        P, V = ca.SX.sym("P", 2, N), ca.SX.sym("V", 2, N)
        r, R, on, mask = (ca.SX.sym(s, 1, N) for s in ("r", "R", "on", "mask"))
        n_b = ca.SX.sym("n_b", 2)
        U, psi = potential_expr(q, v, p_t, P, V, r, R, on, n_b, prm)
        F = -ca.gradient(U, q)
        names = ["q", "v", "p_t", "P", "V", "r", "R", "on", "n_b"]
        args = [q, v, p_t, P, V, r, R, on, n_b]
        self.potential = ca.Function("apf_potential", args, [U, psi], names, ["U", "psi"])
        self.force = ca.Function("apf_force", args, [F], names, ["F"])
        rho, tcpa, dcpa, theta = assessment_expr(q, v, P, V, r, mask, prm)
        self.assess = ca.Function("apf_assess", [q, v, P, V, r, mask], [rho, tcpa, dcpa, theta],
                                  ["q", "v", "P", "V", "r", "mask"],
                                  ["rho", "tcpa", "dcpa", "theta"])
        self.step_function = self._build_step(N)
        self._step = FastFunction(compiler(self.step_function) if compiler else self.step_function)
        self._colreg = prm.passing == "colreg"
        # The side logic's constants, read once (it runs every step).
        self._side_consts = (N, prm.usv_radius, prm.inflation, prm.rho_detect + prm.side_release,
                             prm.rho0_pred, prm.side_renew, prm.side_lag, prm.rho_detect,
                             prm.side_moved, prm.v_dynamic, prm.rho0, prm.side_brake,
                             prm.side_stop, prm.margin_clear)
        # The packed input is the compiled step's own input buffer: written in place, no copy.
        self._u = self._step.inputs[0]
        self._y = self._step.outputs[0]
        self._n_last = -1
        self._symbolic = None
        self.reset()

    # ------------------------------------------------------------------ the compiled step
    def _build_step(self, N: int) -> ca.Function:
        """One step as a single-input, single-output Function (one cheap call per step).

        Input u = [p (2), v (2), p_d (2), v_d (2), z (9), mode_prev (N), P (2N), V (2N),
        r (N), mask (N)], with ``passing = "colreg"`` then [off (2N), ext (N), brake (1)] and
        with ``side_path_active`` the path-threat flags (N); output y = [z_next (9), mode (N), w (2), F (2), theta (N), rho (N),
        tcpa (N), dcpa (N), psi (N), stats (5), per (2N), active (1)] (matrices column-major,
        one obstacle per column). stats are :meth:`step`'s reductions over the obstacles
        present, [n_active, n_detected, max theta, max psi, min rho] (counts exact; the max
        and min of NaN-free values exact too), and per interleaves [theta_i, mode_i]: the
        telemetry comes out of one call, not out of Python loops.
        """
        prm = self.params
        colreg = prm.passing == "colreg"
        forced = colreg and prm.side_path_active > 0.0
        u = ca.SX.sym("u", 17 + 7 * N + (3 * N + 1 if colreg else 0) + (N if forced else 0))
        p, v, p_d, v_d = u[0:2], u[2:4], u[4:6], u[6:8]  # USV measured, nominal reference (NED)
        z = u[8:17]
        o = 17
        mode_prev = u[o:o + N].T
        P = ca.reshape(u[o + N:o + 3 * N], 2, N)
        V = ca.reshape(u[o + 3 * N:o + 5 * N], 2, N)
        r = u[o + 5 * N:o + 6 * N].T
        mask = u[o + 6 * N:o + 7 * N].T
        delta, v_f = z[0:2], z[2:4]
        if prm.evaluate_at == "usv":
            # The attraction acts on the correction alone (target p - delta): the tracker's
            # own error does not feed back into the layer.
            q, vq, p_t = p, v, p - delta
        else:
            q, vq, p_t = p_d + delta, v_d + v_f, p_d
        rho, tcpa, dcpa, theta = assessment_expr(q, vq, P, V, r, mask, prm)
        present = mask > 0.5
        detected = ca.logic_and(present, rho <= prm.rho_detect)
        predicted = ca.logic_and(detected, ca.logic_and(
            dcpa < prm.margin, ca.logic_and(tcpa > 0.0, tcpa <= prm.horizon)))
        proximity = ca.logic_and(detected, rho <= prm.rho0)
        if forced:
            # A threat of the intended path (side_path_active), flagged by the side logic.
            of = 17 + 10 * N + 1
            flagged = ca.logic_and(present, u[of:of + N].T > 0.5)
            proximity = ca.logic_or(proximity, flagged)
        held = ca.logic_and(present, ca.logic_and(mode_prev > 0.5, rho <= prm.rho_clear))
        # A predicted threat stays one while its predicted (or, once past the CPA, current)
        # clearance is below the release margin: hysteresis on the margin.
        stays_pred = ca.logic_and(ca.logic_and(detected, mode_prev > 1.5), ca.logic_and(
            dcpa < prm.margin_clear, tcpa <= prm.horizon))
        mode = ca.if_else(ca.logic_or(predicted, stays_pred), float(MODE_PREDICTED),
                          ca.if_else(ca.logic_or(proximity, held), float(MODE_PROXIMITY), 0.0))
        on = mode > 0.5
        R = ca.if_else(mode > 1.5, prm.rho0_pred, prm.rho0)
        if forced:
            R = ca.if_else(ca.logic_and(flagged, mode < 1.5), prm.side_path_active, R)
        # The field: the same expressions as self.potential, differentiated by AD.
        qs = ca.SX.sym("qs", 2)
        n_b = ca.vertcat(-v_d[1], v_d[0]) / _norm(v_d)
        if colreg:
            oc = 17 + 7 * N
            off = ca.reshape(u[oc:oc + 2 * N], 2, N)
            ext = u[oc + 2 * N:oc + 3 * N].T
            brake = u[oc + 3 * N]
            U, psi = potential_expr(qs, vq, p_t, P, V, r, R, on, n_b, prm, off, ext)
        else:
            U, psi = potential_expr(qs, vq, p_t, P, V, r, R, on, n_b, prm)
        F = ca.substitute(-ca.gradient(U, qs), qs, q)
        psi = ca.substitute(psi, qs, q)
        active = ca.mmax(mode) > 0.5

        def sat(x):
            return x / ca.fmax(1.0, _norm(x) / prm.v_max)

        # Anisotropic mobility: the along-track part of the force (braking or pushing along
        # the nominal path) moves the correction along_track_gain times as fast as the rest;
        # P is positive definite, so the correction still descends U.
        t_hat = v_d / _norm(v_d)
        F_p = F - (1.0 - prm.along_track_gain) * ca.dot(F, t_hat) * t_hat
        w_brake = ca.SX.zeros(2)
        if colreg:
            # No side safe (brake = 1): brake along the nominal path as well. Giving way with
            # side_stop (brake = 2): beyond the bounded correction, up to holding the
            # reference (the rest of the command stays saturated).
            F_p = F_p - (brake == 1.0) * prm.brake_gain * prm.v_max * prm.tau_apf * t_hat
            w_brake = -(brake == 2.0) * prm.brake_gain * _norm(v_d) * t_hat
        w = ca.if_else(active, sat(F_p / prm.tau_apf) + w_brake, sat(-delta / prm.recovery_time))
        if prm.heading == "course":
            v_c = v_d + v_f
            th_h = ca.atan2(v_d[0] * v_c[1] - v_d[1] * v_c[0], ca.dot(v_d, v_c))
        else:
            th_h = ca.SX(0.0)
        Ad, Bd = _filter_matrices(prm, self.period)
        z_next = ca.mtimes(ca.DM(Ad), z) + ca.mtimes(ca.DM(Bd), ca.vertcat(w, th_h))
        inf = ca.inf
        stats = ca.vertcat(ca.sum2(ca.logic_and(present, mode > 0.5)),
                           ca.sum2(ca.logic_and(present, rho <= prm.rho_detect)),
                           ca.mmax(ca.if_else(present, theta, -inf)),
                           ca.mmax(ca.if_else(present, psi, -inf)),
                           ca.mmin(ca.if_else(present, rho, inf)))
        per = ca.reshape(ca.vertcat(theta, mode), 2 * N, 1)
        y = ca.vertcat(z_next, mode.T, w, F, theta.T, rho.T, tcpa.T, dcpa.T, psi.T, stats, per,
                       active)
        return ca.Function("apf_step", [u], [ca.cse(y)], ["u"], ["y"])

    # ------------------------------------------------------------------ symbolic step
    def symbolic_step(self) -> ca.Function | None:
        """:meth:`step` as a pure Function of an explicit state (the plain layer only).

        ``(z, x, eta_d, eta_d_dot, eta_d_ddot, obstacles) -> (z_next, eta_c, eta_c_dot,
        eta_c_ddot, info)`` with z = [filter state (9), modes (N)] (zero after :meth:`reset`),
        ``obstacles`` a row of :meth:`obstacle_inputs`, eta_c... the corrected reference and
        info = [filter state before the update (9), modes (N), w (2), theta (N), rho (N),
        psi (N), active], from which :meth:`telemetry` rebuilds :meth:`step`'s info. It calls
        :attr:`step_function` on the input :meth:`step` packs, computed by the same
        operations (the heading by :func:`usvopt.angles.wrap_expr_exact`), so its outputs are
        :meth:`step`'s bit for bit. None with ``passing = "colreg"``, whose side decisions
        are Python.
        """
        if self._colreg:
            return None
        if self._symbolic is None:
            N = self.params.max_obstacles
            z = ca.SX.sym("z", 9 + N)
            x = ca.SX.sym("x", 6)
            eta_d, eta_d_dot, eta_d_ddot = (ca.SX.sym(n, 3) for n in ("eta_d", "eta_d_dot",
                                                                      "eta_d_ddot"))
            obstacles = ca.SX.sym("obstacles", 6 * N)
            c, s = ca.cos(x[2]), ca.sin(x[2])
            u = ca.vertcat(x[0], x[1], c * x[3] - s * x[4], s * x[3] + c * x[4], eta_d[0],
                           eta_d[1], eta_d_dot[0], eta_d_dot[1], z, obstacles)
            y = self.step_function(u)
            f = z[0:9]
            eta = ca.vertcat(eta_d[0] + f[0], eta_d[1] + f[1], wrap_expr_exact(eta_d[2] + f[6]))
            eta_dot = eta_d_dot + ca.vertcat(f[2], f[3], f[7])
            eta_ddot = eta_d_ddot + ca.vertcat(f[4], f[5], f[8])
            o, o2 = 9, 13 + N
            info = ca.vertcat(f, y[o:o + N], y[o + N:o + N + 2], y[o2:o2 + N],
                              y[o2 + N:o2 + 2 * N], y[o2 + 4 * N:o2 + 5 * N], y[-1])
            self._symbolic = ca.Function(
                "apf_symbolic_step", [z, x, eta_d, eta_d_dot, eta_d_ddot, obstacles],
                [y[0:9 + N], eta, eta_dot, eta_ddot, info],
                ["z", "x", "eta_d", "eta_d_dot", "eta_d_ddot", "obstacles"],
                ["z_next", "eta_c", "eta_c_dot", "eta_c_ddot", "info"])
        return self._symbolic

    def obstacle_inputs(self, trajectories: ObstacleTrajectories) -> np.ndarray | None:
        """The packed obstacles of :meth:`symbolic_step` per grid point (n_t, 6 N), as
        :meth:`step` packs a snapshot: [P (2 N), V (2 N), r (N), mask (N)], padded slots far
        away and masked; None for more obstacles than ``max_obstacles``."""
        N = self.params.max_obstacles
        n, n_t = trajectories.p.shape[0], trajectories.p.shape[1]
        if n > N:
            return None
        out = np.zeros((n_t, 6 * N))
        out[:, 0:2 * N] = _FAR
        out[:, 0:2 * n] = trajectories.p.transpose(1, 0, 2).reshape(n_t, 2 * n)
        out[:, 2 * N:2 * N + 2 * n] = trajectories.v.transpose(1, 0, 2).reshape(n_t, 2 * n)
        out[:, 4 * N:4 * N + n] = trajectories.radius
        out[:, 5 * N:5 * N + n] = 1.0
        return out

    def telemetry(self, info: np.ndarray, n: int) -> dict[str, np.ndarray]:
        """:meth:`step`'s info over consecutive calls from the info rows of
        :meth:`symbolic_step` (m, 12 + 4 N), with ``n`` obstacles present: the same float
        arithmetic (math.hypot, the engagement hysteresis), one array per key."""
        prm = self.params
        N = prm.max_obstacles
        m = info.shape[0]
        f = info[:, 0:9]
        mode, w = info[:, 9:9 + N], info[:, 9 + N:11 + N]
        theta, rho, psi = (info[:, 11 + k * N:11 + (k + 1) * N] for k in range(1, 4))
        active = (info[:, -1] > 0.5).tolist()
        hypot = math.hypot
        corr_norm = [hypot(a, b) for a, b in zip(f[:, 0].tolist(), f[:, 1].tolist())]
        corr_speed = [hypot(a, b) for a, b in zip(f[:, 2].tolist(), f[:, 3].tolist())]
        engaged, flag, level = False, [], []
        tol, rt = prm.recover_tol, prm.recovery_time
        for is_active, cn, cs in zip(active, corr_norm, corr_speed):
            if is_active:
                engaged = True
            elif engaged and cn < tol and cs * rt < tol:
                engaged = False
            flag.append(1.0 if (is_active or engaged) else 0.0)
            level.append(2.0 if is_active else (1.0 if engaged else 0.0))

        def per_row(a, empty):
            # step()'s compiled max / min over the obstacles present, for NaN-free values
            # (a NaN propagates here; CasADi's fmax / fmin there drop it).
            return a.max(axis=1) if n else np.full(m, empty)

        out = {
            "apf_active": np.array(flag),
            "apf_mode": np.array(level),
            "apf_n_active": np.count_nonzero(mode[:, :n] > 0.5, axis=1).astype(float),
            "apf_n_detected": np.count_nonzero(rho[:, :n] <= prm.rho_detect, axis=1).astype(float),
            "apf_threat_max": per_row(theta[:, :n], 0.0),
            "apf_corr_norm": np.array(corr_norm),
            "apf_corr_speed": np.array(corr_speed),
            "apf_cmd_norm": np.array([hypot(a, b) for a, b in zip(w[:, 0].tolist(),
                                                                  w[:, 1].tolist())]),
            "apf_psi_max": per_row(psi[:, :n], 1.0),
            "apf_rho_min": rho[:, :n].min(axis=1) if n else np.full(m, math.inf),
            "apf_delta_x": f[:, 0].copy(),
            "apf_delta_y": f[:, 1].copy(),
            "apf_delta_psi": f[:, 6].copy(),
        }
        for i in range(n):
            out[f"apf_threat_{i}"] = theta[:, i].copy()
            out[f"apf_mode_{i}"] = mode[:, i].copy()
        return out

    # ------------------------------------------------------------------ runtime
    def reset(self) -> None:
        """Zero the correction and deactivate every obstacle."""
        u = self._u
        u[:] = 0.0
        self._n_last = -1  # repack (and re-pad) on the next step
        self._engaged = False
        N = self.params.max_obstacles
        # Per slot: encounter on, the side e (NED unit vector), its extension b [m], the code.
        self._side_on = [False] * N
        self._side = [(0.0, 0.0)] * N
        self._side_b = [0.0] * N
        self._side_code = [0] * N
        self._side_put = [_NO_SIDE] * N   # (off_x, off_y, ext) as written into u
        self._side_n = 0
        self._side_rest = [False] * N     # decided while the obstacle was at rest
        self._side_force = [0] * N        # steps left of a path threat (side_path_active)
        self._side_rad = None              # the radii the padded discs were summed for
        self._side_D: list[float] = []     # padded disc radii [m], per slot
        self._side_far2: list[float] = []  # the idle screen's squared distances [m^2]

    @property
    def state(self) -> np.ndarray:
        """Filter state [delta (2), v_f (2), a_f (2), psi_off, psi_off_dot, psi_off_ddot] (copy)."""
        return self._u[8:17].copy()

    @property
    def modes(self) -> np.ndarray:
        """Current mode of every obstacle slot (copy): 0 off, 1 proximity, 2 predicted."""
        N = self.params.max_obstacles
        return self._u[17:17 + N].copy()

    def get_params(self) -> dict:
        """The parameters as a JSON-able dict (:meth:`APFParams.as_dict`)."""
        return self.params.as_dict()

    def sides(self) -> dict[int, tuple[float, float, float, str]]:
        """Current encounters of the passing-side option: slot -> (e_x, e_y, b [m], name)."""
        return {i: (float(self._side[i][0]), float(self._side[i][1]), float(self._side_b[i]),
                    ENCOUNTER_NAMES[int(self._side_code[i])])
                for i in range(len(self._side_on)) if self._side_on[i]}

    def _decide_sides(self, x0: float, x1: float, vx: float, vy: float, d0: float, d1: float,
                      q0: float, q1: float, obstacles: ObstacleSnapshot, n: int
                      ) -> tuple[float, float]:
        """Passing sides (held per encounter) and the braking flag; writes them into u.

        (x0, x1) is the USV's position [m], (vx, vy) its measured NED velocity and (d0, d1)
        the nominal reference velocity [m/s], (q0, q1) the corrected reference point [m].
        Returns (brake flag: 0, 1 bounded, 2 beyond the bound with ``side_stop``; number of
        extended threats). Plain floats (a handful of obstacles: cheaper than NumPy), and the
        packed input is written only where it changes: while no obstacle is within rho0_pred
        the step costs the clearances alone.

        A caller that knows the USV's intended path sets ``side_path`` on the layer, a
        callable ``() -> (tau_s (k,), p (k, 2))`` like :meth:`usvopt.cbf.CBFFilter.filter`'s
        ``path``: the decision then takes the miss vector and the course at the closest
        approach along it (:func:`usvopt.encounters.path_decision`; the straight line along
        the nominal velocity now decides the wrong side where a patrol's corner lies between
        the USV and the threat). Without it, the straight line.
        """
        (N, pad_u, pad_i, hold, reach, renew, lag, detect, moved, v_dyn, rho0, side_brake,
         side_stop, margin_clear) = self._side_consts
        u = self._u
        oc = 17 + 7 * N
        on, side, sb, code, put, rest = (self._side_on, self._side, self._side_b,
                                         self._side_code, self._side_put, self._side_rest)
        force = self._side_force if self.params.side_path_active > 0.0 else None
        of = oc + 3 * N + 1
        for i in range(n, self._side_n):     # slots no longer present end their encounter
            on[i] = False
            if force is not None and force[i]:
                force[i] = 0
                u[of + i] = 0.0
            if put[i] != _NO_SIDE:
                put[i] = _NO_SIDE
                u[oc + 2 * i] = u[oc + 2 * i + 1] = u[oc + 2 * N + i] = 0.0
        self._side_n = n
        P = obstacles.p.tolist()
        rad = obstacles.radius.tolist()
        if rad != self._side_rad:     # the discs' radii, padded (the same sums as per step)
            self._side_rad = rad
            self._side_D = [r + pad_u + pad_i for r in rad]
            # Squared centre distances beyond which an obstacle without an encounter or a
            # growth has nothing to decide (c > reach, and c > detect with side_lag), with a
            # relative margin far above hypot's rounding, so the screen never skips a slot
            # the exact test below would act on.
            far = max(reach, detect) if lag > 0.0 else reach
            self._side_far2 = [((far + D) * (1.0 + 1e-9)) ** 2 for D in self._side_D]
        Ds, far2 = self._side_D, self._side_far2
        V = None
        hypot = math.hypot
        close = []
        ext = []
        n_sides = 0
        pred = None
        for i in range(n):
            px, py = P[i]
            rx, ry = x0 - px, x1 - py
            oni = on[i]
            if not oni and rx * rx + ry * ry > far2[i] and put[i] == _NO_SIDE:
                continue
            D = Ds[i]
            c = hypot(rx, ry) - D
            if oni and not c <= hold:
                oni = False
            if oni and moved and rest[i]:
                if V is None:
                    V = obstacles.v.tolist()
                if hypot(V[i][0], V[i][1]) >= v_dyn:
                    oni = False     # it moves now: decided again below, as a moving one
            if c > reach:
                if oni and renew:
                    if V is None:
                        V = obstacles.v.tolist()
                    if rx * (vx - V[i][0]) + ry * (vy - V[i][1]) >= 0.0:
                        oni = False     # receding outside the decision radius
            elif not oni:
                # Decide when the threat is close enough for the straight-line CPA to mean
                # something on a curved patrol (the predicted activation's influence
                # radius), hold until rho_detect + side_release.
                if V is None:
                    V = obstacles.v.tolist()
                miss, vi = None, (d0, d1)
                path = getattr(self, "side_path", None)
                if path is not None:
                    if pred is None:
                        pred = path()
                    miss, vi = path_decision(pred[1], obstacles.p[i], obstacles.v[i], pred[0])
                prm = self.params
                sd = passing_side(rx, ry, vi[0], vi[1], V[i][0], V[i][1],
                                  tie_band=prm.side_tie_band, v_dynamic=v_dyn, miss=miss,
                                  give_way=prm.side_give_way)
                oni = True
                if moved:
                    rest[i] = hypot(V[i][0], V[i][1]) < v_dyn
                if force is not None and path is not None and hypot(V[i][0], V[i][1]) < v_dyn:
                    m, j = path_miss(pred[1], obstacles.p[i], obstacles.v[i], pred[0])
                    if hypot(m[0], m[1]) - D < prm.margin:
                        # Until the path's closest approach (then the proximity rule holds).
                        force[i] = math.ceil(pred[0][j] / self.period)
                side[i] = (sd.ex, sd.ey)
                sb[i] = extension(rx, ry, sd.ex, sd.ey, D, prm.side_offset)
                code[i] = sd.code
            on[i] = oni
            if force is not None and (force[i] or u[of + i]):
                if oni and force[i] > 0:
                    u[of + i] = 1.0
                    force[i] -= 1
                else:
                    force[i] = 0
                    u[of + i] = 0.0
            # The packed extension of slot i: the side's, and the growth by the USV's lag.
            g = 0.0
            if lag > 0.0 and c <= detect:
                h = hypot(q0 - px, q1 - py) - D - c    # min(lag, max(h, 0)) for finite h
                if h > 0.0:
                    g = h if h < lag else lag
            if oni:
                bi = sb[i]
                e = side[i]
                if bi > 0.0:
                    n_sides += 1
                if c <= reach:
                    close.append((i, c, rx, ry))
                    if bi > 0.0:
                        ext.append(e)
                want = (e[0] * bi, e[1] * bi, bi + g)
            else:
                want = (0.0, 0.0, g) if g > 0.0 else _NO_SIDE
            if want != put[i]:
                put[i] = want
                u[oc + 2 * i], u[oc + 2 * i + 1], u[oc + 2 * N + i] = want
        # No side safe: two close threats extended towards each other (boxed in between), or
        # a stand-on threat closing inside the influence radius; with side_brake, also a
        # threat to be passed astern closing inside rho0_pred, and never with one to be
        # crossed ahead of closing there.
        brake = 0.0
        if close:
            for a in range(len(ext)):
                ea = ext[a]
                for b in range(a + 1, len(ext)):
                    if ea[0] * ext[b][0] + ea[1] * ext[b][1] < -0.5:
                        brake = 1.0
            veto = stop = False
            for i, c, rx, ry in close:
                k = code[i]
                if k == STAND_ON and c <= rho0 or side_brake and (k == PASS_ASTERN
                                                                  or k == CROSS_AHEAD):
                    if V is None:
                        V = obstacles.v.tolist()
                    wx, wy = vx - V[i][0], vy - V[i][1]
                    rv = rx * wx + ry * wy
                    if rv < 0.0:
                        if k == CROSS_AHEAD:
                            veto = True
                        elif k == PASS_ASTERN and side_stop:
                            # Braking beyond the bounded correction holds the reference:
                            # only while the straight-line CPA is inside the release margin.
                            tc = -rv / (wx * wx + wy * wy)
                            if hypot(rx + tc * wx, ry + tc * wy) - rad[i] - pad_u - pad_i \
                                    < margin_clear:
                                stop = True
                        else:
                            brake = 1.0
            if veto:
                brake = 0.0
            elif stop:
                brake = 2.0
        u[oc + 3 * N] = brake
        return brake, float(n_sides)

    def step(self, x: np.ndarray, eta_d: np.ndarray, eta_d_dot: np.ndarray,
             eta_d_ddot: np.ndarray, obstacles: ObstacleSnapshot) -> APFOutput:
        """One control step: the corrected reference now, and the update of the layer.

        Parameters
        ----------
        x : ndarray (6,)
            Measured state [x, y, psi, u, v, r].
        eta_d, eta_d_dot, eta_d_ddot : ndarray (3,)
            Nominal reference and its derivatives.
        obstacles : ObstacleSnapshot
            Measured obstacles (at most ``max_obstacles``).

        Returns
        -------
        APFOutput
            The corrected reference at this instant (from the filter state, so it is continuous
            in time) and telemetry: ``apf_active`` (1 while an obstacle is active or the
            correction is recovering, else 0), ``apf_mode`` (2 active, 1 recovering, 0 idle),
            ``apf_n_active``, ``apf_n_detected``, ``apf_threat_max``, ``apf_corr_norm`` [m],
            ``apf_corr_speed`` [m/s], ``apf_cmd_norm`` [m/s] (|w|), ``apf_psi_max``,
            ``apf_rho_min`` [m] (smallest clearance at the evaluation point), the correction
            ``apf_delta_x``, ``apf_delta_y`` [m], ``apf_delta_psi`` [rad], and per obstacle i
            ``apf_threat_i`` and ``apf_mode_i``; with ``passing = "colreg"`` also
            ``apf_n_sides`` (threats with a side) and ``apf_brake`` (0 none, 1 the bounded
            braking term, 2 ``side_stop``'s braking beyond it).
        """
        prm = self.params
        N = prm.max_obstacles
        n = len(obstacles)
        if n > N:
            raise ValueError(
                f"APFLayer: {n} obstacles exceed APFParams.max_obstacles = {N}; raise it"
            )
        u = self._u
        if n != self._n_last:
            self._pack_layout(n)
        u[self._sl_P] = obstacles.p.ravel()
        u[self._sl_V] = obstacles.v.ravel()
        u[self._sl_r] = obstacles.radius
        # Plain floats from here on: the same IEEE operations as on NumPy scalars, cheaper.
        x0, x1, x2, x3, x4 = x[:5].tolist()
        e0, e1, e2 = eta_d.tolist()
        d0, d1, d2 = eta_d_dot.tolist()
        a0, a1, a2 = eta_d_ddot.tolist()
        c, s = math.cos(x2), math.sin(x2)
        vx, vy = c * x3 - s * x4, s * x3 + c * x4
        u[0:8] = (x0, x1, vx, vy, e0, e1, d0, d1)
        z = u[8:17].tolist()
        # The output is the state *before* this update: a function of the filter state only.
        # One new array for the three (views of it): one allocation per step.
        ref = np.array([e0 + z[0], e1 + z[1], wrap(e2 + z[6]), d0 + z[2], d1 + z[3], d2 + z[7],
                        a0 + z[4], a1 + z[5], a2 + z[8]])
        eta, eta_dot, eta_ddot = ref[0:3], ref[3:6], ref[6:9]
        corr_norm = math.hypot(z[0], z[1])
        corr_speed = math.hypot(z[2], z[3])
        if self._colreg:
            brake, n_sides = self._decide_sides(x0, x1, vx, vy, d0, d1, e0 + z[0], e1 + z[1],
                                                obstacles, n)
        self._step.evaluate()
        y = self._y
        o = 9
        w0, w1 = y[o + N:o + N + 2].tolist()
        n_active, n_detected, threat_max, psi_max, rho_min = y[self._o_stats].tolist()
        is_active = y[-1] > 0.5
        if is_active:
            self._engaged = True
        elif (self._engaged and corr_norm < prm.recover_tol
              and corr_speed * prm.recovery_time < prm.recover_tol):
            self._engaged = False
        info = {
            "apf_active": 1.0 if (is_active or self._engaged) else 0.0,
            "apf_mode": 2.0 if is_active else (1.0 if self._engaged else 0.0),
            "apf_n_active": n_active,
            "apf_n_detected": n_detected,
            "apf_threat_max": threat_max if n else 0.0,
            "apf_corr_norm": corr_norm,
            "apf_corr_speed": corr_speed,
            "apf_cmd_norm": math.hypot(w0, w1),
            "apf_psi_max": psi_max if n else 1.0,
            "apf_rho_min": rho_min if n else math.inf,
            "apf_delta_x": z[0],
            "apf_delta_y": z[1],
            "apf_delta_psi": z[6],
        }
        if n:
            info.update(zip(self._per_keys, y[self._sl_per].tolist()))
        if self._colreg:
            info["apf_brake"] = brake
            info["apf_n_sides"] = n_sides
        u[8:17 + N] = y[0:9 + N]
        return APFOutput(eta, eta_dot, eta_ddot, info)

    def _pack_layout(self, n: int) -> None:
        """Slices of the obstacles present (n) in the packed input; pad and mask the rest."""
        N = self.params.max_obstacles
        o = 17 + N
        u = self._u
        u[o:o + 2 * N] = _FAR                  # P
        u[o + 2 * N:o + 6 * N] = 0.0           # V, r, mask
        u[o + 5 * N:o + 5 * N + n] = 1.0       # mask of the obstacles present
        self._sl_P = slice(o, o + 2 * n)
        self._sl_V = slice(o + 2 * N, o + 2 * N + 2 * n)
        self._sl_r = slice(o + 4 * N, o + 4 * N + n)
        self._per_keys = [k for i in range(n) for k in (f"apf_threat_{i}", f"apf_mode_{i}")]
        o = 13 + 6 * N      # the step's output: the stats, then [theta_i, mode_i] per slot
        self._o_stats = slice(o, o + 5)
        self._sl_per = slice(o + 5, o + 5 + 2 * n)
        self._n_last = n
