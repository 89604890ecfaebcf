"""Control-barrier-function (CBF) safety filter on the commanded force (beyond the article).

The filter sits between any tracking controller and the plant: it returns the force closest
to the tracker's (weighted least squares) that keeps every barrier below invariant, within
the actuator box, and it returns the tracker's command itself, unchanged, whenever that one
is already safe.

Why the force and not the reference acceleration
------------------------------------------------
The limits that make avoidance hard on CyberShip II are force limits (|X| <= 2 N, |Y| <=
1.5 N): a filter on tau sees them exactly (the box of the QP) and its barrier condition is
affine in tau with the nominal model's M^-1, so the guarantee does not depend on how well a
particular tracker follows a modified reference (sliding-mode laws with boundary layers and
adaptive gains do not follow it within the braking margins). A filter on the reference
acceleration would leave the tracker's error as an unmodelled term of the barrier.

Barrier (braking-distance CBF, one per threat)
----------------------------------------------
For an obstacle disc centred at p_o (velocity v_o, held constant), extended for its passing
side (below) to the disc of radius D centred at c = p_o + b e, with D = r_o + r_usv + margin
+ b, the USV at p with NED velocity p_dot, let rel = p - c, d = |rel|, n = rel / d,
v_rel = p_dot - v_o, sigma = n . v_rel (range rate), s = max(0, -sigma) (closing speed)::

    h = d - D - s^2 / (2 a_b)

the clearance left after braking the closing speed at a_b [m/s^2]. With p_ddot = R(psi)
(B tau + f(nu) + r [-v, u]), B = [M^-1]_(1:2, :), f the nominal model's drift (the first two
rows of -M^-1 (C(nu) nu + D(nu) nu), Fossen eq. 6.3), the condition h_dot >= -alpha h is,
wherever s > 0, the affine constraint on tau::

    n . p_ddot >= a_req = (a_b / s) (-alpha h - sigma) - (|v_rel|^2 - sigma^2) / d

(the last term: the range acceleration that the tangential motion brings for free). At h = 0
it asks for a_req = a_b - (tangential term), which the thrusters can give whenever a_b is
below their authority along n: a_b = ``brake_fraction`` (|n_u| a_u + |n_v| a_v), with n_u,
n_v the components of n on the body axes and a_u, a_v the surge and sway authorities
[M^-1]_ii tau_max_i (:func:`authority`, from the model's M and the plant's tau_max, the
rated one where the plant has none; CyberShip II, Set B: about 0.078 m/s^2 in surge,
0.044 m/s^2 in sway), the rest of the authority left for the drift and the unmeasured
disturbance. a_b is evaluated at the
current heading; its variation with the heading is neglected in h_dot (on the TUNE_SEED
trials of results/table5/cbf/README.md, "Third pass", it is not what makes the QP
infeasible). Where s = 0 (receding) h's derivative does not depend on tau; the
closing speed is floored at ``s_floor`` in the constraint so it stays a (never binding away
from contact) constraint on tau. A state inside every such set (h >= 0 for all barriers)
stays inside while the QP is feasible: clearance >= margin.

Moving obstacles (``escape_drag``)
----------------------------------
An obstacle whose velocity has a component v_e = v_o . n > 0 along n closes on its own:
braking the closing speed ends with the USV moving away along n at v_e, where the hull's
damping (m . M^-1 (-C(nu) nu - D(nu) nu) at nu = v_e m, r = 0) takes part of the thrust; at
the instructor boats' speed along the sway axis it takes more than the sway thrust gives.
The drift in the condition is the present one, so a barrier that counts on the thrust
alone holds h ~ 0 while the constraint becomes infeasible as the USV speeds up along n (the
hand-made encounter of tests/usvopt/test_cbf.py and most fallback episodes of the TUNE
trials). With ``escape_drag`` a_b is reduced by that damping (floored at 5 % of the thrust
share), so the braking barrier is honest about an obstacle that chases the USV and gives
way to the miss barrier where braking cannot end the closing; it is off by default: it
brakes earlier for every crossing boat, and braking in front of one is what leaves the USV
in its path (results/table5/cbf/README.md, "Third pass"). The defaults keep the reserve
for that damping in ``brake_fraction`` instead (the part of the authority not counted on).

Miss barrier (``miss``)
-----------------------
The braking barrier treats every closing as one to be braked, also one that the present
relative velocity already turns into a pass clear of the disc (the APF layer in front of
the registered rows plans its passes that way, crossing ahead of a boat); braking then
puts the USV into the obstacle's path. With m_c = |rel x v_rel| / |v_rel| the straight-line
miss distance (the closest approach at constant v_rel, for a closing obstacle) the second
barrier is h_m = m_c - D, whose derivative does not depend on the position (the closest
approach does not move at constant v_rel) but only on the relative acceleration::

    h_m_dot = k . p_ddot,   k = d m_c / d v_rel
            = sign(c) (-rel_y, rel_x) / |v_rel| - m_c v_rel / |v_rel|^2

(c = rel x v_rel), an affine constraint on tau like the braking one. The safe set of an
obstacle is the union {h >= 0} u {h_m >= 0}: the larger of the two is the barrier of the
step (a max of barriers, enforced through its active piece), so a pass that clears the
disc is left alone, and one that does not is corrected through whichever of braking and
widening the miss is nearer to being met. Receding (sigma >= 0) the miss distance is d
itself and the braking barrier (h = d - D) is used.

Passing side fixed per encounter
--------------------------------
When an obstacle first enters the detection range its side is decided by
:func:`usvopt.encounters.passing_side` (CPA geometry, COLREG rules 13-17 as the tie-break;
with the caller's reference path, the miss vector and the intended course at the closest
approach along it, :func:`usvopt.encounters.path_decision`)
and its disc is extended by b <= ``side_offset`` towards the side not to be used, b chosen at
that instant so that the USV starts outside the extended disc. The decision (e, b) is held
until the obstacle leaves the range by ``release`` (hysteresis), so the side never flips
within an encounter. The extended disc contains the real one: the barrier is still a
guarantee on the real clearance; only the direction of the least correction changes (a
crossing vessel is passed astern instead of being outrun ahead of its bow).

Solution (tiny QP, closed form per constraint)
----------------------------------------------
min (tau - tau0)^T W (tau - tau0) s.t. g_k . tau >= c_k (k <= ``max_barriers``),
tau_min <= tau <= tau_max, W = diag(1 / tau_max^2) (each channel relative to its authority).
For a fixed multiplier vector lambda the box-constrained minimiser is the clip
tau(lambda) = clip(tau0 + W^-1 G^T lambda); each constraint's multiplier is found exactly on
the piecewise-linear, non-decreasing map lambda_k -> g_k . tau(lambda) (sorted breakpoints),
and the constraints are cycled (Hildreth's dual coordinate ascent) to convergence: for one
constraint, the common case, this is the exact solution in one pass. If a constraint cannot
be met inside the box, or the cycle does not converge, the filter falls back to the command
that brakes hardest against the most critical barrier (bang-bang along its gradient; with an
unbounded box, "Unlimited plant", the QP of the most critical barriers that can be met), and
reports ``cbf_fallback`` = 1.

Unlimited plant
---------------
In the article's condition the plant applies any force (its ``tau_max`` is infinite) and the
trackers command several times the rated thrust. The barriers still count on the rated
authority only (a_u, a_v from the model's rated limits), and W is scaled by the rated limits,
but the QP's box on such a channel is unbounded (``box = "plant"``): the filter adds what the
barriers need to the tracker's force instead of clipping it to the rated box, where braking
against a tracker that pushes with ten times that force is not possible, so that the QP
stays feasible and the guarantee holds. Without a box the QP is solved exactly by
:func:`solve_qp_unboxed`; it can still be infeasible where barriers conflict (two obstacles
on opposite sides closing at once: the accelerations they ask for lie in one plane and
exclude each other), and then the least critical barriers are dropped until the rest can be
met, a recorded fallback (there is no box to brake hardest into).

Deadlock
--------
A CBF-QP has equilibria on the barrier where the tracker's force points at the obstacle's
centre (Reis, Aguiar & Tabuada 2021): here the reference path runs through the extended disc,
so the tracker's lateral correction cancels the slide around it and the USV stalls. While
the tracker's command violates a barrier (only then: a safe command is never changed) the
QP's target gets at least ``circulation`` of tangential acceleration around the most
critical barrier, towards its passing side, before the projection; the constraints are
unchanged, so the guarantee is too.

References
----------
Reis, Aguiar & Tabuada (2021), Control barrier function-based quadratic programs introduce
undesirable asymptotically stable equilibria, IEEE Control Systems Letters 5(2).
Ames, Xu, Grizzle & Tabuada (2017), Control barrier function based quadratic programs for
safety critical systems, IEEE TAC 62(8). Fossen (2021), Handbook of Marine Craft
Hydrodynamics and Motion Control, 2nd ed., eq. 6.3 (the model). Hildreth (1957), A quadratic
programming procedure, Naval Research Logistics Quarterly 4 (dual coordinate ascent).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from .validation import check_bool, check_choice, check_int, check_range
from .encounters import ENCOUNTER_NAMES, extension, passing_side, path_decision
from .fastcall import FastFunction
from .model import VesselModel
from .obstacles import ObstacleSnapshot

__all__ = ["CBFParams", "CBFFilter", "authority", "solve_qp", "solve_qp_unboxed", "QP_OK",
           "QP_INFEASIBLE"]

#: Results of :func:`solve_qp`.
QP_OK, QP_INFEASIBLE = 0, 1


@dataclass(frozen=True, kw_only=True)
class CBFParams:
    """Parameters of the CBF safety filter.

    Attributes
    ----------
    barrier : {"cone", "braking"}
        The barrier of each threat (module docstring): the collision cone (the relative
        velocity points outside the cone the extended disc subtends), or the braking
        distance (the clearance left after braking the closing speed at a_b).
    margin : float
        Clearance the barriers keep (centre distance minus both radii) [m]; at least the
        scenario's d_safe, plus a buffer for what the filter does not model (waves, current,
        sensor noise). The default's buffer is small on purpose: the APF layer in front of
        the registered rows already plans its passes at about d_safe (its inflation), and a
        barrier kept well outside that plan brakes or deflects the USV on every routine
        pass, a lag the time-parametrised patrol then has to make up (the e_RMS cost of the
        rows, results/table5/cbf/README.md); the filter is the backstop below that plan,
        not a second planner.
    usv_radius : float
        Radius of the disc bounding the USV [m].
    alpha : float
        Class-K gain of h_dot >= -alpha h [1/s]. A small gain lets h decay only slowly, so
        the filter starts correcting far from the boundary, where the braking-distance term
        s^2 / (2 a_b) of a routine approach already makes h small; a gain near the
        inverse of the time the USV needs to brake (tens of seconds to stop at a_b)
        leaves the command alone until the braking distance is actually about to be used.
        Much larger gains make the constraint chatter at h = 0 against the tracker's
        bang-bang force (APTSMC) and end in the fallback.
    miss : bool
        With the braking barrier: also count as safe a state whose straight-line closest
        approach (at the present relative velocity) clears the disc, and enforce whichever of
        the two barriers is larger (module docstring, "Miss barrier"). False: the braking
        barrier alone.
    escape_drag : bool
        With the braking barrier: subtract from a_b the hull's damping at the speed the USV
        must reach along n to stop the closing of an obstacle that moves towards it
        (module docstring, "Moving obstacles"). False (the default): a_b from the thrust
        alone; the honest a_b brakes earlier for a crossing boat, which on the TUNE_SEED
        trials more often stopped the USV in the boat's path than it kept the QP feasible
        (results/table5/cbf/README.md, "Third pass").
    brake_fraction : float
        Fraction of the axis authorities the barrier counts on for braking, in (0, 1). The
        barrier's condition contains the present drift, but the rest must also cover the
        drift the braking itself builds up: stopping the closing of an obstacle that moves
        towards the USV means moving away along n, against the hull's damping (module
        docstring, "Moving obstacles"); with too small a reserve the constraint becomes
        infeasible on the boundary and the fallback takes over. A fraction close to 1
        shortens the braking distance (fewer early interventions); with the miss barrier
        the passes that clear the disc are no longer braked for, so the default keeps a
        reserve instead (results/table5/cbf/README.md, "Third pass").
    detect : float
        Clearance within which an obstacle gets a barrier [m].
    release : float
        Hysteresis of the detection [m]: an encounter ends when the clearance exceeds
        detect + release, and only then may its passing side be decided again.
    max_barriers : int
        Barriers in the QP: the most critical (smallest h) of the detected obstacles.
    side_offset : float
        Largest extension b of an obstacle's disc towards the side not to be passed [m];
        0 (the default) keeps the decision and its telemetry but does not extend the disc.
        The defaults of this class were chosen on TUNE_SEED trials of sports-boundary-v1
        behind the APF rows; there, an extension made the QP infeasible more often and
        slowed the USV more than it helped (it is the APF layer's correction that picks the
        side in the registered rows).
    tie_band : float
        Predicted miss distance (centre to centre) below which COLREG decides the side [m].
    s_floor : float
        Closing-speed floor of the constraint where the obstacle recedes [m/s] (braking) and
        relative-speed floor (cone).
    q_floor : float
        Floor of the cone's tangent length sqrt(d^2 - D^2), relative to D (inside the disc).
    v_dynamic : float
        Speed from which an obstacle counts as moving [m/s].
    circulation : float
        Tangential acceleration [m/s^2] the QP's target asks for around the most critical
        barrier while the tracker's command violates it (0 disables it); see the module
        docstring, "Deadlock".
    yaw_weight : float
        Relative weight of changing the yaw moment in the QP (W_33 = yaw_weight /
        tau_max_3^2); large keeps the tracker's heading control.
    max_sweeps : int
        Sweeps of the dual coordinate ascent before the fallback.
    max_obstacles : int
        Obstacle slots with a passing-side memory.
    box : {"plant", "rated"}
        The QP's box where the plant has no limit (an infinite ``tau_max``, the article's
        condition): ``"plant"`` (the default) keeps the plant's, i.e. no bound on that
        channel, so the filter only adds the correction the barriers need on top of a
        tracker that commands more than the rated thrust; ``"rated"`` clips to the model's
        rated limits, which cuts such a tracker's command at every active step and leaves
        the barrier condition infeasible against it (module docstring, "Unlimited plant").
        Either way the weights W and the braking authority of the barriers come from the
        rated limits on such a channel: the barrier does not count on more thrust than a
        real vessel has.
    """

    barrier: str = "braking"
    margin: float = 0.52
    usv_radius: float = 0.65
    alpha: float = 1.0
    brake_fraction: float = 0.8
    miss: bool = True
    escape_drag: bool = False
    detect: float = 3.0
    release: float = 1.0
    max_barriers: int = 3
    side_offset: float = 0.0
    tie_band: float = 1.5
    s_floor: float = 0.01
    q_floor: float = 0.05
    circulation: float = 0.0
    v_dynamic: float = 0.02
    yaw_weight: float = 10.0
    max_sweeps: int = 30
    max_obstacles: int = 16
    box: str = "plant"

    def __post_init__(self):
        pos = dict(low=0.0, low_open=True)
        check_range(self, "margin", low=0.0)
        check_range(self, "usv_radius", low=0.0)
        check_range(self, "alpha", **pos, high=10.0)
        check_range(self, "brake_fraction", low=0.0, high=1.0, low_open=True, high_open=True)
        check_range(self, "detect", **pos)
        check_range(self, "release", low=0.0)
        check_int(self, "max_barriers", low=1, high=8)
        check_range(self, "side_offset", low=0.0)
        check_range(self, "tie_band", low=0.0)
        check_choice(self, "barrier", ("cone", "braking"))
        check_bool(self, "miss")
        check_bool(self, "escape_drag")
        check_range(self, "s_floor", **pos)
        check_range(self, "q_floor", **pos, high=1.0)
        check_range(self, "circulation", low=0.0)
        check_range(self, "v_dynamic", low=0.0)
        check_range(self, "yaw_weight", **pos)
        check_int(self, "max_sweeps", low=1, high=1000)
        check_int(self, "max_obstacles", low=1, high=256)
        check_choice(self, "box", ("plant", "rated"))


def authority(model: VesselModel, tau_max: np.ndarray) -> tuple[float, float]:
    """Surge and sway acceleration authority [m/s^2]: [M^-1]_ii tau_max_i, i = surge, sway.

    The acceleration each axis's own thrust gives at rest, through the inverse of the
    model's inertia matrix (added mass included); the yaw moment is left to the tracker's
    heading control, so its coupling into sway is not counted.
    """
    Minv = model.Minv_num
    tm = np.asarray(tau_max, dtype=float)
    return float(abs(Minv[0, 0]) * tm[0]), float(abs(Minv[1, 1]) * tm[1])


def _solve_one(base, g, c, winv, lo, hi):
    """Smallest lambda >= 0 with g . clip(base + lambda winv g, lo, hi) >= c, or None.

    The map is non-decreasing and piecewise linear in lambda; walk its breakpoints in order.
    """
    def value(lam):
        return sum(g[j] * min(max(base[j] + lam * winv[j] * g[j], lo[j]), hi[j]) for j in range(3))

    v0 = value(0.0)
    if v0 >= c:
        return 0.0
    bps = []
    for j in range(3):
        sj = winv[j] * g[j]
        if sj > 0.0:
            bps += [(lo[j] - base[j]) / sj, (hi[j] - base[j]) / sj]
        elif sj < 0.0:
            bps += [(hi[j] - base[j]) / sj, (lo[j] - base[j]) / sj]
    bps = sorted(b for b in bps if 0.0 < b < math.inf)
    lam0, val0 = 0.0, v0
    for b in bps:
        vb = value(b)
        if vb >= c:
            # Linear on [lam0, b]: interpolate (exact).
            return lam0 + (c - val0) * (b - lam0) / (vb - val0) if vb > val0 else b
        lam0, val0 = b, vb
    # Beyond the last finite breakpoint only the channels unbounded along g still move.
    slope = sum(winv[j] * g[j] * g[j] for j in range(3)
                if (g[j] > 0.0 and hi[j] == math.inf) or (g[j] < 0.0 and lo[j] == -math.inf))
    if slope > 0.0:
        return lam0 + (c - val0) / slope
    return None  # even the box corner along g cannot meet c


def solve_qp(tau0, G, c, w, lo, hi, max_sweeps: int = 30, tol: float = 1e-9):
    """min sum_j w_j (tau_j - tau0_j)^2 s.t. G tau >= c, lo <= tau <= hi (3 variables).

    Hildreth's dual coordinate ascent with each coordinate solved exactly (module docstring).

    Parameters
    ----------
    tau0 : sequence of 3 float
        Unconstrained target (need not lie in the box).
    G : sequence of k rows of 3 float
    c : sequence of k float
    w : sequence of 3 float
        Positive weights.
    lo, hi : sequence of 3 float
        The box.
    max_sweeps : int
    tol : float
        Constraint tolerance of the convergence test.

    Returns
    -------
    tau : list of 3 float
    status : int
        :data:`QP_OK` or :data:`QP_INFEASIBLE` (then ``tau`` is the last iterate).
    """
    k = len(c)
    winv = [1.0 / w[j] for j in range(3)]
    lam = [0.0] * k
    shift = [0.0, 0.0, 0.0]  # W^-1 G^T lambda
    for _ in range(max_sweeps):
        for i in range(k):
            gi = G[i]
            base = [tau0[j] + shift[j] - lam[i] * winv[j] * gi[j] for j in range(3)]
            li = _solve_one(base, gi, c[i], winv, lo, hi)
            if li is None:
                tau = [min(max(tau0[j] + shift[j], lo[j]), hi[j]) for j in range(3)]
                return tau, QP_INFEASIBLE
            for j in range(3):
                shift[j] = base[j] - tau0[j] + li * winv[j] * gi[j]
            lam[i] = li
        tau = [min(max(tau0[j] + shift[j], lo[j]), hi[j]) for j in range(3)]
        # KKT: primal feasible, and every constraint with a multiplier is active.
        slack = [sum(G[i][j] * tau[j] for j in range(3)) - c[i] for i in range(k)]
        if all(sl >= -tol and (lam[i] == 0.0 or sl <= 1e3 * tol) for i, sl in enumerate(slack)):
            return tau, QP_OK
    return tau, QP_INFEASIBLE


def solve_qp_unboxed(tau0, G, c, w, tol: float = 1e-9):
    """min sum_j w_j (tau_j - tau0_j)^2 s.t. G tau >= c, without a box (3 variables).

    Exact by enumeration of the active sets of at most two constraints: every barrier's
    gradient g = m^T [M^-1]_(1:2, :) lies in the two-dimensional row space of the
    translational part of M^-1, so at most two independent constraints are active at the
    solution. The candidate of least cost that meets every constraint, with non-negative
    multipliers, is the minimiser (a convex QP's KKT point).

    Returns
    -------
    tau : list of 3 float
        The minimiser, or with :data:`QP_INFEASIBLE` the projection onto the first
        constraint alone.
    status : int
    """
    k = len(c)
    winv = [1.0 / w[j] for j in range(3)]

    def meets(t):
        return all(G[i][0] * t[0] + G[i][1] * t[1] + G[i][2] * t[2] >= c[i] - tol for i in range(k))

    r = [c[i] - (G[i][0] * tau0[0] + G[i][1] * tau0[1] + G[i][2] * tau0[2]) for i in range(k)]
    if all(ri <= tol for ri in r):
        return list(tau0), QP_OK
    gram = [[sum(G[a][j] * winv[j] * G[b][j] for j in range(3)) for b in range(k)] for a in range(k)]
    best, best_cost, single = None, math.inf, None
    for a in range(k):
        if gram[a][a] > 0.0 and r[a] > 0.0:
            lam = r[a] / gram[a][a]
            t = [tau0[j] + lam * winv[j] * G[a][j] for j in range(3)]
            if a == 0:
                single = t
            if meets(t):
                cost = lam * r[a]
                if cost < best_cost:
                    best, best_cost = t, cost
        for b in range(a + 1, k):
            det = gram[a][a] * gram[b][b] - gram[a][b] * gram[a][b]
            if det <= 1e-12 * gram[a][a] * gram[b][b]:
                continue  # parallel gradients: one of the singles covers it
            la = (gram[b][b] * r[a] - gram[a][b] * r[b]) / det
            lb = (gram[a][a] * r[b] - gram[a][b] * r[a]) / det
            if la < 0.0 or lb < 0.0:
                continue
            t = [tau0[j] + winv[j] * (la * G[a][j] + lb * G[b][j]) for j in range(3)]
            if meets(t):
                cost = la * r[a] + lb * r[b]
                if cost < best_cost:
                    best, best_cost = t, cost
    if best is not None:
        return best, QP_OK
    return (single if single is not None else list(tau0)), QP_INFEASIBLE


class CBFFilter:
    """The safety filter: barriers, passing sides, QP, fallback (module docstring).

    Parameters
    ----------
    params : CBFParams
    model : VesselModel
        Nominal model (M^-1 and the drift of the barrier condition).
    """

    def __init__(self, params: CBFParams | None = None, model: VesselModel | None = None):
        self.params = prm = params if params is not None else CBFParams()
        if not isinstance(prm, CBFParams):
            raise ValueError(f"CBFFilter.params must be a CBFParams; got {type(prm).__name__}")
        self.model = model if model is not None else VesselModel()
        nu = ca.SX.sym("nu", 3)
        acc = self.model.nu_dot_expr(nu, ca.SX.zeros(3), ca.SX.zeros(3))
        # Body-frame translational drift plus the rotation term r [-v, u] (p_ddot = R (...)).
        drift = ca.vertcat(acc[0] - nu[2] * nu[1], acc[1] + nu[2] * nu[0])
        self._drift = FastFunction(ca.Function("cbf_drift", [nu], [drift], ["nu"], ["f"]))
        # The hull's deceleration along a body direction m when moving along it at speed w
        # (r = 0): m . M^-1 (-C(nu) nu - D(nu) nu) at nu = w m ("Moving obstacles" in the
        # module docstring).
        m = ca.SX.sym("m", 2)
        w = ca.SX.sym("w")
        nu_e = ca.vertcat(w * m[0], w * m[1], 0)
        acc_e = self.model.nu_dot_expr(nu_e, ca.SX.zeros(3), ca.SX.zeros(3))
        self._escape_drag = FastFunction(ca.Function(
            "cbf_escape_drag", [m, w], [m[0] * acc_e[0] + m[1] * acc_e[1]], ["m", "w"], ["a"]))
        self._B = [[float(v) for v in row] for row in self.model.Minv_num[:2, :]]
        self._M = (float(self.model.M_num[0, 0]), float(self.model.M_num[1, 1]))
        self._tau_max = None
        self._tm_ref = None
        self.reset()

    def reset(self) -> None:
        """Forget every encounter (passing sides) and the last telemetry."""
        N = self.params.max_obstacles
        # Plain lists: the filter runs every control step on a handful of obstacles, where
        # indexing NumPy arrays element by element costs more than the arithmetic.
        self._engaged = [False] * N
        self._side = [(0.0, 0.0)] * N
        self._offset = [0.0] * N
        self._code = [0] * N

    def get_params(self) -> dict:
        """The parameters as a JSON-able dict."""
        return asdict(self.params)

    def _limits(self, tau_max: np.ndarray) -> None:
        box = np.asarray(tau_max, dtype=float)
        tm = box
        if not np.all(np.isfinite(box)):
            # Weights and braking authority from the rated limits ("Unlimited plant").
            tm = np.where(np.isfinite(box), box, self.model.tau_max)
            if self.params.box == "rated":
                box = tm
        self._tau_max = tm
        self._lo = [-float(v) for v in box]
        self._hi = [float(v) for v in box]
        # No bound on any channel: the exact unboxed QP; a box on some channels: solve_qp,
        # whose coordinate steps handle the infinite bounds of the others exactly.
        self._unboxed = not bool(np.any(np.isfinite(box)))
        self._w = [1.0 / float(tm[0]) ** 2, 1.0 / float(tm[1]) ** 2,
                   self.params.yaw_weight / float(tm[2]) ** 2]
        a_u, a_v = authority(self.model, tm)
        self._a_u, self._a_v, self._frac = a_u, a_v, self.params.brake_fraction
        self.a_brake = self.params.brake_fraction * min(a_u, a_v)
        self._tm_key = tuple(np.asarray(tau_max, dtype=float).tolist())
        self._tm_ref = tau_max

    def sides(self) -> dict[int, tuple[float, float, float, str]]:
        """Current encounters: slot -> (e_x, e_y, b [m], encounter name)."""
        return {i: (float(self._side[i][0]), float(self._side[i][1]), float(self._offset[i]),
                    ENCOUNTER_NAMES[int(self._code[i])])
                for i, on in enumerate(self._engaged) if on}

    def filter(self, tau: np.ndarray, x: np.ndarray, v_intent: np.ndarray,
               obstacles: ObstacleSnapshot, tau_max: np.ndarray,
               path: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None
               ) -> tuple[np.ndarray, dict]:
        """The safe force closest to ``tau``, and telemetry.

        Parameters
        ----------
        tau : ndarray (3,)
            The tracker's command [N, N, N m].
        x : ndarray (6,)
            Measured state [x, y, psi, u, v, r].
        v_intent : ndarray (2,)
            The USV's intended NED velocity [m/s] (the nominal reference velocity), for the
            passing-side decisions.
        obstacles : ObstacleSnapshot
        tau_max : ndarray (3,)
            The plant's limits (inf: none; see ``CBFParams.box`` and the module docstring,
            "Unlimited plant").
        path : callable, optional
            ``path() -> (tau_s (k,), p (k, 2))``: the USV's intended positions at look-ahead
            times from 0 [s, m] (its reference path), called only when an encounter starts;
            its closest approach to the obstacle gives the miss vector and the intended
            velocity of the side decision (:func:`usvopt.encounters.path_decision`). None:
            the straight line along v_intent.

        Returns
        -------
        tau_safe : ndarray (3,)
            ``tau`` itself when it is safe, else the QP's (or the fallback's) force.
        info : dict
            ``cbf_active`` (1 when the command was changed), ``cbf_fallback`` (1 when the QP
            was infeasible and the braking fallback was applied), ``cbf_n_barriers``,
            ``cbf_h_min`` [m] (smallest barrier value, inf with none), ``cbf_dtau`` [N]
            (|tau_safe - sat(tau)|), ``cbf_side`` (encounter code of the most critical
            barrier, -1 with none).
        """
        prm = self.params
        if tau_max is not self._tm_ref and (
                self._tau_max is None
                or tuple(np.asarray(tau_max, dtype=float).tolist()) != self._tm_key):
            self._limits(tau_max)
        self._tm_ref = tau_max
        n = len(obstacles)
        info = {"cbf_active": 0.0, "cbf_fallback": 0.0, "cbf_n_barriers": 0.0,
                "cbf_h_min": math.inf, "cbf_dtau": 0.0, "cbf_side": -1.0}
        if n == 0:
            return tau, info
        if n > prm.max_obstacles:
            raise ValueError(f"CBFFilter: {n} obstacles exceed CBFParams.max_obstacles = "
                             f"{prm.max_obstacles}; raise it")
        # Plain floats from here on (the same IEEE operations, without NumPy's per-element
        # overhead): the filter runs every control step of every row it guards, and its cost per
        # step is one of its targets (results/table5/cbf/README.md).
        P = obstacles.p.tolist()
        Vo = obstacles.v.tolist()
        Rad = obstacles.radius.tolist()
        px, py, psi, u, v, r = x.tolist()[:6]
        usv_r, detect = prm.usv_radius, prm.detect
        lim = detect + prm.release
        engaged = self._engaged
        near = []
        for i in range(n):
            ox, oy = P[i]
            dx, dy = px - ox, py - oy
            cl = math.sqrt(dx * dx + dy * dy) - Rad[i] - usv_r
            if cl > lim:
                # Encounters end beyond detect + release (hysteresis of the side decision).
                engaged[i] = False
            elif cl <= detect:
                near.append(i)
        if not near:
            return tau, info
        c, s = math.cos(psi), math.sin(psi)
        vx, vy = c * u - s * v, s * u + c * v
        f0, f1 = self._drift(np.array([u, v, r])).tolist()
        frac, a_u, a_v = self._frac, self._a_u, self._a_v
        (B00, B01, B02), (B10, B11, B12) = self._B
        braking = prm.barrier == "braking"
        alpha, s_floor = prm.alpha, prm.s_floor
        use_miss = prm.miss
        escape = prm.escape_drag
        brake_floor = 0.05
        rows = []
        pred = None
        for i in near:
            ox, oy = P[i]
            vox, voy = Vo[i]
            D0 = Rad[i] + usv_r + prm.margin
            if not engaged[i]:
                miss, (ix, iy) = None, (float(v_intent[0]), float(v_intent[1]))
                if path is not None:
                    if pred is None:
                        pred = path()
                    miss, (ix, iy) = path_decision(pred[1], obstacles.p[i], obstacles.v[i],
                                                   pred[0])
                self._engage(i, px - ox, py - oy, ix, iy, vox, voy, D0, miss)
            b = self._offset[i]
            ex, ey = self._side[i]
            rx, ry = px - (ox + b * ex), py - (oy + b * ey)
            d = math.sqrt(rx * rx + ry * ry)
            if d < 1e-9:
                continue
            nx, ny = rx / d, ry / d
            wx, wy = vx - vox, vy - voy
            sig = nx * wx + ny * wy
            Dv = D0 + b
            if braking:
                # n . p_ddot = m . (B tau + f), m = R^T n (n in the body frame).
                mx, my = c * nx + s * ny, -s * nx + c * ny
                # Braking authority along n at this heading (surge and sway shares).
                ab = frac * (abs(mx) * a_u + abs(my) * a_v)
                ve = vox * nx + voy * ny
                if escape and ve > 0.0:
                    # The obstacle closes on its own at ve along n: braking the closing
                    # speed ends with the USV moving away along n at ve, where the hull's
                    # damping takes part of the thrust (the drift of the condition is the
                    # present one, not that one).
                    abf = brake_floor * ab
                    ab += float(self._escape_drag((mx, my), ve)[0])
                    if ab < abf:
                        ab = abf
                sc = -sig if sig < 0.0 else 0.0
                h = d - Dv - sc * sc / (2.0 * ab)
                w2 = wx * wx + wy * wy
                hm = -math.inf
                if use_miss and sig < 0.0:
                    # Straight-line miss distance (closest approach at the present relative
                    # velocity) minus D: the safe set is the union of the two barriers' sets
                    # and the larger one is enforced (module docstring, "Miss barrier").
                    cr = rx * wy - ry * wx
                    wn = math.sqrt(w2)
                    acr = cr if cr >= 0.0 else -cr
                    hm = acr / wn - Dv
                if hm > h:
                    # Gradient of the miss distance in v_rel (its derivative along rel is
                    # zero: the closest approach does not move at constant v_rel).
                    sg = 1.0 if cr >= 0.0 else -1.0
                    kx = -sg * ry / wn - acr * wx / (wn * w2)
                    ky = sg * rx / wn - acr * wy / (wn * w2)
                    h = hm
                    mx, my = c * kx + s * ky, -s * kx + c * ky
                    a_req = -alpha * hm
                else:
                    sf = sc if sc > s_floor else s_floor
                    tang = (w2 - sig * sig) / d
                    a_req = (ab / sf) * (-alpha * h - sig) - tang
            else:
                # Collision cone: h = (rel . v_rel + |v_rel| q) / d, q = sqrt(d^2 - Dv^2):
                # >= 0 iff the relative velocity points outside the cone the disc subtends.
                w = max(math.sqrt(wx * wx + wy * wy), s_floor)
                q = math.sqrt(max(d * d - Dv * Dv, (prm.q_floor * Dv) ** 2))
                h = sig + w * q / d
                gx, gy = nx + q / (w * d) * wx, ny + q / (w * d) * wy
                hd0 = (w * w + w * d * sig / q) / d - h * sig / d
                a_req = -alpha * h - hd0
                mx, my = c * gx + s * gy, -s * gx + c * gy
            g = (mx * B00 + my * B10, mx * B01 + my * B11, mx * B02 + my * B12)
            # Body-frame tangent towards the passing side (away from the extension e; for a
            # stand-on encounter, the side the relative motion already turns to).
            tx, ty = -ny, nx
            pref = -(tx * ex + ty * ey) if (ex or ey) else (tx * wx + ty * wy)
            if pref < 0.0:
                tx, ty = -tx, -ty
            rows.append((h, g, a_req - (mx * f0 + my * f1), i, c * tx + s * ty, -s * tx + c * ty))
        if not rows:
            return tau, info
        if len(rows) > 1:
            rows.sort(key=lambda t: t[0])
            rows = rows[:prm.max_barriers]
        info["cbf_n_barriers"] = float(len(rows))
        info["cbf_h_min"] = rows[0][0]
        info["cbf_side"] = float(self._code[rows[0][3]])
        lo, hi = self._lo, self._hi
        t0, t1, t2 = tau.tolist() if isinstance(tau, np.ndarray) else (float(t) for t in tau)
        sat = [min(max(t0, lo[0]), hi[0]), min(max(t1, lo[1]), hi[1]), min(max(t2, lo[2]), hi[2])]
        for _, g, cc, *_ in rows:
            if g[0] * sat[0] + g[1] * sat[1] + g[2] * sat[2] < cc:
                break
        else:
            return tau, info  # already safe: never changed
        G = [rw[1] for rw in rows]
        cs = [rw[2] for rw in rows]
        target = sat
        if prm.circulation > 0.0:
            # Deadlock: raise the tangential acceleration of the target around the most
            # critical barrier to at least `circulation`, towards its passing side.
            tbx, tby = rows[0][4], rows[0][5]
            Bm = self._B
            a_t = sum((tbx * Bm[0][j] + tby * Bm[1][j]) * sat[j] for j in range(3))
            if a_t < prm.circulation:
                da = prm.circulation - a_t
                M = self._M
                target = [min(max(sat[0] + M[0] * tbx * da, lo[0]), hi[0]),
                          min(max(sat[1] + M[1] * tby * da, lo[1]), hi[1]), sat[2]]
        if not self._unboxed:
            out, status = solve_qp(target, G, cs, self._w, lo, hi, prm.max_sweeps)
            if status != QP_OK:
                # Brake hardest against the most critical barrier (bang-bang along its gradient,
                # on the channels that have a bound).
                g = G[0]
                out = [hi[j] if g[j] > 1e-12 and hi[j] < math.inf else
                       (lo[j] if g[j] < -1e-12 and lo[j] > -math.inf else sat[j])
                       for j in range(3)]
                info["cbf_fallback"] = 1.0
        else:
            # No box ("Unlimited plant"): exact; where the barriers conflict, the least critical
            # ones are dropped (a recorded fallback) until the rest can be met.
            k = len(G)
            while True:
                out, status = solve_qp_unboxed(target, G[:k], cs[:k], self._w)
                if status == QP_OK or k == 1:
                    break
                k -= 1
            if k < len(G) or status != QP_OK:
                info["cbf_fallback"] = 1.0
        info["cbf_active"] = 1.0
        info["cbf_dtau"] = math.sqrt(sum((out[j] - sat[j]) ** 2 for j in range(3)))
        return np.array(out), info

    def _engage(self, i, px, py, vx, vy, vox, voy, D0, miss) -> None:
        """Decide obstacle i's passing side and the extension b of its disc (held)."""
        prm = self.params
        side = passing_side(px, py, vx, vy, vox, voy, tie_band=prm.tie_band,
                            v_dynamic=prm.v_dynamic, miss=miss)
        b = extension(px, py, side.ex, side.ey, D0, prm.side_offset)
        self._engaged[i] = True
        self._side[i] = (float(side.ex), float(side.ey))
        self._offset[i] = b
        self._code[i] = side.code
