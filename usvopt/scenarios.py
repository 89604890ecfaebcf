"""Versioned scenarios and their Monte Carlo sampler (usvopt/README.md §7, §8).

A :class:`Scenario` is a frozen definition: reference, disturbance, sensor noise, actuator
saturation, initial-error distribution, plant uncertainty, obstacle layout, safety distance and
metric settings. ``scenarios.make(id, **overrides)`` builds a registered one; ``sc.draw(seed,
index)`` draws trial ``index`` of a Monte Carlo run as :class:`Trial`, from
``numpy.random.SeedSequence(seed).spawn(n)[index]``, so trial i is the same draw for every
controller (paired trials). Changing a scenario's semantics bumps its version.

Registered ids
--------------
``wave-v1``
    The article's wave path under the constant complex disturbance (Fig. 3-5); deterministic.
``complex-v1``
    High-curvature figure-eight under a time-varying sinusoidal disturbance (Fig. 6-8).
``sports-boundary-v1``
    The Table 5 boundary patrol: a buoy-marked closed course 13 x 8 m at 0.3 m/s, JONSWAP
    waves, Gauss-Markov bias, ocean current, sensor noise, perturbed plant; course buoys, a
    floating barrier and a temporary marker near and on the course, two instructor boats
    crossing it and a support vessel coming up it (usvopt/README.md §7).
``sports-boundary-article-v1``
    The same course, obstacles and disturbance draws as ``sports-boundary-v1`` in the
    article's stated setting: full-state feedback (no sensor noise) and no actuator limits.
``sports-boundary-2usv-v1``
    The same scene with a second USV patrolling an inner lane the other way round
    (:class:`FleetScenario`; run with :func:`usvopt.fleet.simulate_fleet`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, fields
from functools import cached_property
from types import MappingProxyType
from typing import Any, Callable

import numpy as np

from .validation import (
    check_bool, check_instance, check_int, check_items, check_range, check_vector,
)
from .disturbance import (
    Composite, GaussMarkovBias, JonswapWaves, OceanCurrent, SensorNoise, constant_complex,
    time_varying,
)
from .obstacles import MovingObstacle, ObstacleTrajectories, StaticObstacle, trajectories
from .params import ADDED_MASS_FIELDS, DAMPING_FIELDS, VesselParams
from .reference import (
    BoundaryCourse, FigureEightPath, Reference, RefSample, ReversedPath, WavePath,
)

__all__ = [
    "Scenario", "FleetScenario", "Escort", "Trial", "InitialError", "PlantUncertainty",
    "ObstacleLayout", "make", "ids", "trial_seed", "course_point", "crossing", "barrier",
    "USV_RADIUS", "V1_USV_RADIUS", "D_SAFE", "COMPANION_OVERRIDES", "obstacle_free",
    "companion_trial",
]


#: Radius of the disc bounding CyberShip II's hull [m], the one owner of this constant (the
#: sports-boundary scenes and :class:`usvopt.apf.APFParams` use it). The hull is 1.255 m x
#: 0.29 m; the disc about the body origin CO that bounds it has radius
#: hypot(1.255 / 2, 0.29 / 2) = 0.644 m, rounded up (usvopt/README.md, "Scenarios").
USV_RADIUS = 0.65
#: The :class:`Scenario` default radius [m], with which the obstacle-free ``wave-v1`` and
#: ``complex-v1`` are defined: a first estimate that does not cover the hull (use
#: :data:`USV_RADIUS` for any scene with obstacles). Kept because it enters those scenarios'
#: fingerprints and so the keys of their committed records; without obstacles it enters no metric.
V1_USV_RADIUS = 0.35


@dataclass(frozen=True, kw_only=True)
class InitialError:
    """Initial tracking error: a fixed offset plus a uniform random part.

    The initial pose is eta_d(0) + [dx, dy, dpsi]: a fixed offset ``position`` plus a random
    offset of magnitude uniform in ``position_radius`` in a uniform direction, and heading
    ``heading`` plus uniform in +-``heading_range``. The initial body velocity is the
    reference's, R(psi_d)^T eta_d_dot(0), plus uniform in +-``velocity_range`` on u and v.

    Attributes
    ----------
    position : tuple of 2 float
        [m].
    heading : float
        [rad].
    position_radius : tuple of 2 float
        [m].
    heading_range : float
        [rad].
    velocity_range : float
        [m/s].
    """

    position: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0
    position_radius: tuple[float, float] = (0.0, 0.0)
    heading_range: float = 0.0
    velocity_range: float = 0.0

    def __post_init__(self):
        check_vector(self, "position", size=2)
        check_range(self, "heading", low=-np.pi, high=np.pi)
        lo, hi = check_vector(self, "position_radius", size=2, low=0.0)
        if lo > hi:
            raise ValueError(
                f"InitialError.position_radius must have low <= high; got {self.position_radius!r}"
            )
        check_range(self, "heading_range", low=0.0, high=np.pi)
        check_range(self, "velocity_range", low=0.0)

    def realize(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(pose offset (3,), body-velocity offset (3,))."""
        rad = rng.uniform(*self.position_radius)
        ang = rng.uniform(-np.pi, np.pi)
        d_eta = np.array([
            self.position[0] + rad * np.cos(ang),
            self.position[1] + rad * np.sin(ang),
            self.heading + rng.uniform(-self.heading_range, self.heading_range),
        ])
        d_nu = np.array([
            rng.uniform(-self.velocity_range, self.velocity_range),
            rng.uniform(-self.velocity_range, self.velocity_range),
            0.0,
        ])
        return d_eta, d_nu


@dataclass(frozen=True, kw_only=True)
class PlantUncertainty:
    """Multiplicative perturbation of the plant's hydrodynamic coefficients.

    Each damping derivative is scaled by 1 + U(-damping, damping), each added-mass derivative by
    1 + U(-added_mass, added_mass), independently. Controllers keep the nominal model.

    Attributes
    ----------
    damping, added_mass : float
        Relative half-widths in [0, 0.9].
    """

    damping: float = 0.2
    added_mass: float = 0.1

    def __post_init__(self):
        check_range(self, "damping", low=0.0, high=0.9)
        check_range(self, "added_mass", low=0.0, high=0.9)

    def realize(self, params: VesselParams, rng: np.random.Generator) -> VesselParams:
        f = {k: 1 + rng.uniform(-self.damping, self.damping) for k in DAMPING_FIELDS}
        f.update({k: 1 + rng.uniform(-self.added_mass, self.added_mass) for k in ADDED_MASS_FIELDS})
        return params.scaled(f)


@dataclass(frozen=True, kw_only=True)
class ObstacleLayout:
    """Nominal obstacles plus the ranges the Monte Carlo sampler varies them in.

    Static centres move by a random offset of magnitude up to ``position_jitter`` (uniform in
    the disc); each moving obstacle's whole path shifts the same way, its speed scales by
    1 + U(-speed_jitter, speed_jitter) and its start time shifts by U(-time_jitter,
    time_jitter).

    Attributes
    ----------
    static : tuple of StaticObstacle
    moving : tuple of MovingObstacle
    position_jitter : float
        [m].
    speed_jitter : float
        [-], in [0, 0.9].
    time_jitter : float
        [s].
    """

    static: tuple[StaticObstacle, ...] = ()
    moving: tuple[MovingObstacle, ...] = ()
    position_jitter: float = 0.0
    speed_jitter: float = 0.0
    time_jitter: float = 0.0

    def __post_init__(self):
        check_items(self, "static", StaticObstacle)
        check_items(self, "moving", MovingObstacle)
        check_range(self, "position_jitter", low=0.0)
        check_range(self, "speed_jitter", low=0.0, high=0.9)
        check_range(self, "time_jitter", low=0.0)

    @staticmethod
    def _disc(rng, radius):
        r = radius * np.sqrt(rng.uniform())
        a = rng.uniform(-np.pi, np.pi)
        return np.array([r * np.cos(a), r * np.sin(a)])

    def realize(self, rng: np.random.Generator) -> list:
        """The obstacles of one trial."""
        out = []
        for ob in self.static:
            d = self._disc(rng, self.position_jitter)
            out.append(dataclasses.replace(ob, position=tuple(np.asarray(ob.position) + d)))
        for ob in self.moving:
            d = self._disc(rng, self.position_jitter)
            out.append(dataclasses.replace(
                ob,
                waypoints=tuple(tuple(np.asarray(w) + d) for w in ob.waypoints),
                speed=ob.speed * (1 + rng.uniform(-self.speed_jitter, self.speed_jitter)),
                t_start=max(0.0, ob.t_start + rng.uniform(-self.time_jitter, self.time_jitter)),
            ))
        return out


@dataclass(frozen=True)
class Trial:
    """One Monte Carlo draw of a scenario: everything random in a closed-loop run.

    Attributes
    ----------
    scenario_id : str
    seed : int
        The run's root seed.
    index : int
        Trial index i (the draw is ``SeedSequence(seed).spawn(n)[i]``).
    x0 : ndarray (6,)
        Initial true state.
    W : ndarray (n_steps, 8)
        Exogenous plant input per base step (disturbance forces and current).
    noise : ndarray (n_steps + 1, 6)
        Sensor noise per grid point.
    obstacles : ObstacleTrajectories
        On the grid (n_steps + 1 points).
    plant_params : VesselParams
        The true plant of this trial.
    controller_seed : int
        Seed handed to ``controller.reset``.
    """

    scenario_id: str
    seed: int
    index: int
    x0: np.ndarray
    W: np.ndarray
    noise: np.ndarray
    obstacles: ObstacleTrajectories
    plant_params: VesselParams
    controller_seed: int


def trial_seed(seed: int, index: int) -> np.random.SeedSequence:
    """``SeedSequence(seed).spawn(n)[index]``, built directly (no need to know n)."""
    return np.random.SeedSequence(seed, spawn_key=(index,))


def _json(obj: Any) -> Any:
    """A JSON-able description of a scenario component (for config.json and hashing)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        d = {"type": type(obj).__name__}
        for f in fields(obj):
            d[f.name] = _json(getattr(obj, f.name))
        return d
    if isinstance(obj, (list, tuple)):
        return [_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


#: Significant digits of the floats that enter :meth:`Scenario.fingerprint`.
FINGERPRINT_DIGITS = 12


def _rounded(obj: Any) -> Any:
    """``obj`` with every float rounded to :data:`FINGERPRINT_DIGITS` significant digits."""
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_rounded(v) for v in obj]
    if isinstance(obj, float) and np.isfinite(obj):
        return float(f"{obj:.{FINGERPRINT_DIGITS}g}")
    return obj


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A closed-loop test case.

    Attributes
    ----------
    id : str
        Versioned id, e.g. ``"sports-boundary-v1"``.
    version : int
    description : str
    dt : float
        Base period [s]: plant step, sensor rate, and the fastest control period.
    duration : float
        [s]; a multiple of dt.
    reference : Reference
    disturbance : disturbance model or None
    noise : SensorNoise or None
    saturation : bool
        Whether the plant saturates tau at the plant's ``tau_max`` (False reproduces the
        article's unsaturated assumption).
    initial_error : InitialError
    plant : VesselParams
        The true plant's nominal parameters (Set B unless overridden).
    uncertainty : PlantUncertainty or None
    obstacles : ObstacleLayout or None
    d_safe : float
        Safety distance on the clearance (centre distance minus both radii) [m].
    usv_radius : float
        Radius of the disc that bounds the USV [m]; the default is :data:`V1_USV_RADIUS`,
        scenes with obstacles use :data:`USV_RADIUS`.
    settling_band : float
        Position-error band of the practical settling time T_s [m].
    divergence_limit : float
        Position error [m] beyond which a run is stopped and marked failed.
    n_sub : int
        RK4 sub-steps of the plant per base period.
    """

    id: str
    version: int
    description: str = ""
    dt: float = 0.01
    duration: float
    reference: Reference
    disturbance: Any = None
    noise: SensorNoise | None = None
    saturation: bool = True
    initial_error: InitialError = InitialError()
    plant: VesselParams = VesselParams()
    uncertainty: PlantUncertainty | None = None
    obstacles: ObstacleLayout | None = None
    d_safe: float = 0.5
    usv_radius: float = V1_USV_RADIUS
    settling_band: float = 0.1
    divergence_limit: float = 20.0
    n_sub: int = 1

    def __post_init__(self):
        check_instance(self, "id", str)
        check_int(self, "version", low=1)
        check_instance(self, "description", str)
        check_range(self, "dt", low=0.0, low_open=True, high=1.0)
        check_range(self, "duration", low=0.0, low_open=True)
        n = self.duration / self.dt
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ValueError(
                f"Scenario.duration must be a multiple of dt = {self.dt:g}; got {self.duration!r}"
            )
        if not isinstance(self.reference, Reference):
            raise ValueError(f"Scenario.reference must be a Reference; got {self.reference!r}")
        if self.disturbance is not None and (isinstance(self.disturbance, type)
                                             or not hasattr(self.disturbance, "realize")):
            raise ValueError(f"Scenario.disturbance must be a disturbance model or None; got {self.disturbance!r}")
        check_instance(self, "noise", SensorNoise, optional=True, hint=" (None: no sensor noise)")
        check_bool(self, "saturation")
        check_instance(self, "initial_error", InitialError,
                       hint=" (or, in scenarios.make, a dict of its fields to change)")
        check_instance(self, "plant", VesselParams)
        check_instance(self, "uncertainty", PlantUncertainty, optional=True,
                       hint=" (None: the nominal plant)")
        check_instance(self, "obstacles", ObstacleLayout, optional=True, hint=" (None: no obstacles)")
        check_range(self, "d_safe", low=0.0)
        check_range(self, "usv_radius", low=0.0)
        check_range(self, "settling_band", low=0.0, low_open=True)
        check_range(self, "divergence_limit", low=0.0, low_open=True)
        check_int(self, "n_sub", low=1, high=100)

    # ------------------------------------------------------------------ grid and reference
    @property
    def n_steps(self) -> int:
        """Number of base steps."""
        return int(round(self.duration / self.dt))

    @cached_property
    def t(self) -> np.ndarray:
        """Time grid (n_steps + 1,) [s]."""
        return np.arange(self.n_steps + 1) * self.dt

    @cached_property
    def ref(self) -> RefSample:
        """The reference sampled on the grid (deterministic, so computed once)."""
        return self.reference.sample(self.t)

    @property
    def tau_max(self) -> np.ndarray:
        """Limits the plant applies (inf when unsaturated) [N, N, N m]."""
        return self.plant.tau_max_array if self.saturation else np.full(3, np.inf)

    # ------------------------------------------------------------------ sampling
    def draw(self, seed: int | np.random.SeedSequence = 0, index: int = 0) -> Trial:
        """Draw trial ``index`` of a run with root ``seed``.

        Independent child streams (initial error, disturbance, noise, obstacles, plant,
        controller) make each part of the draw independent of the others' settings.
        """
        if isinstance(seed, np.random.SeedSequence):
            ss, root = seed, int(np.asarray(seed.entropy).ravel()[0]) if seed.entropy is not None else 0
        else:
            root = check_int("Scenario.draw", "seed", seed, low=0)
            ss = trial_seed(root, check_int("Scenario.draw", "index", index, low=0))
        kids = [np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (j,)) for j in range(6)]
        r_init, r_dist, r_noise, r_obs, r_plant, r_ctrl = (np.random.default_rng(k) for k in kids)

        ref0 = self.ref
        d_eta, d_nu = self.initial_error.realize(r_init)
        psi_d, c, s = ref0.eta[0, 2], np.cos(ref0.eta[0, 2]), np.sin(ref0.eta[0, 2])
        vx, vy, r = ref0.eta_dot[0]
        nu_d = np.array([c * vx + s * vy, -s * vx + c * vy, r])
        x0 = np.concatenate([ref0.eta[0] + d_eta, nu_d + d_nu])
        x0[2] = psi_d + d_eta[2]

        t_steps = self.t[:-1]
        W = (self.disturbance.realize(t_steps, r_dist) if self.disturbance is not None
             else np.zeros((self.n_steps, 8)))
        noise = (self.noise.realize(self.n_steps + 1, r_noise) if self.noise is not None
                 else np.zeros((self.n_steps + 1, 6)))
        obs = self.obstacles.realize(r_obs) if self.obstacles is not None else []
        plant = self.uncertainty.realize(self.plant, r_plant) if self.uncertainty else self.plant
        return Trial(
            scenario_id=self.id, seed=root, index=int(index), x0=x0, W=W, noise=noise,
            obstacles=trajectories(obs, self.t), plant_params=plant,
            controller_seed=int(r_ctrl.integers(0, 2**31 - 1)),
        )

    # ------------------------------------------------------------------ description
    def to_dict(self) -> dict:
        """JSON-able definition (for config.json)."""
        return _json(self)

    def fingerprint(self) -> str:
        """Short hash of the full definition: results of different definitions never mix.

        Floats enter rounded to :data:`FINGERPRINT_DIGITS` significant digits. Some fields
        (the obstacles placed along the course) are computed with NumPy's trigonometric
        functions, whose last bits differ between CPUs (SIMD code paths): hashing exact bits
        would give the same definition a different identity on another machine, and its
        records could never be resumed or compared there.
        """
        blob = json.dumps(_rounded(self.to_dict()), sort_keys=True, default=repr).encode()
        return hashlib.sha256(blob).hexdigest()[:12]

    def replace(self, **overrides) -> "Scenario":
        """Copy with fields overridden (see :func:`make`)."""
        return _apply_overrides(self, overrides)


# ---------------------------------------------------------------------- the registry
_OVERRIDABLE = (
    "dt", "duration", "reference", "disturbance", "noise", "saturation", "initial_error",
    "plant", "uncertainty", "obstacles", "d_safe", "usv_radius", "settling_band",
    "divergence_limit", "n_sub", "description",
)


def _apply_overrides(sc: Scenario, overrides: dict) -> Scenario:
    bad = sorted(set(overrides) - set(_OVERRIDABLE))
    if bad:
        raise ValueError(
            f"scenarios.make: unknown override {bad[0]!r}; valid overrides: {', '.join(_OVERRIDABLE)}"
        )
    changes = {}
    for k, v in overrides.items():
        cur = getattr(sc, k)
        if isinstance(v, dict):
            if not dataclasses.is_dataclass(cur):
                raise ValueError(f"scenarios.make: override {k!r} takes a value, not a dict, here")
            names = {f.name for f in fields(cur)}
            unknown = sorted(set(v) - names)
            if unknown:
                raise ValueError(
                    f"scenarios.make: {type(cur).__name__} has no field {unknown[0]!r}; "
                    f"fields: {', '.join(sorted(names))}"
                )
            v = dataclasses.replace(cur, **v)
        changes[k] = v
    return dataclasses.replace(sc, **changes)


def _wave_v1() -> Scenario:
    return Scenario(
        id="wave-v1", version=1,
        description="Wave-shaped path, constant complex disturbance (article Fig. 3-5).",
        duration=80.0,
        reference=WavePath(speed=0.3, amplitude=2.0, wavelength=15.0),
        disturbance=constant_complex(0.1),
        initial_error=InitialError(position=(-0.5, 0.6), heading=0.3),
    )


def _complex_v1() -> Scenario:
    return Scenario(
        id="complex-v1", version=1,
        description="High-curvature figure-eight, time-varying disturbance (article Fig. 6-8).",
        duration=105.0,
        reference=FigureEightPath(a=6.0, b=2.0, omega=0.06),
        disturbance=time_varying(1.0),
        initial_error=InitialError(position=(0.6, -0.5), heading=-0.3),
    )


def course_point(course: Reference, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and unit left normal of the reference at time t [s]."""
    s = course.sample(t)
    p = s.eta[0, :2]
    v = s.eta_dot[0, :2]
    n = np.array([-v[1], v[0]]) / np.hypot(*v)
    return p, n


def crossing(course: Reference, t_cross: float, *, speed: float, angle: float = np.pi / 2,
             lead: float = 20.0, radius: float = 0.4, kind: str = "support-boat",
             offset: float = 0.0, tail: float | None = None) -> MovingObstacle:
    """A boat that crosses the course where the reference is at ``t_cross``, at that time.

    It moves on a straight line at ``angle`` from the course tangent (pi/2: perpendicular,
    from the right side to the left), passing ``offset`` [m] along the tangent from the
    reference point, starts ``lead`` seconds before the crossing and stops ``tail`` seconds
    after it (``lead`` when None).
    """
    s = course.sample(t_cross)
    p = s.eta[0, :2]
    v = s.eta_dot[0, :2]
    tang = v / np.hypot(*v)
    c, sn = np.cos(angle), np.sin(angle)
    d = np.array([c * tang[0] - sn * tang[1], sn * tang[0] + c * tang[1]])
    centre = p + offset * tang
    start = centre - d * speed * lead
    end = centre + d * speed * (lead if tail is None else tail)
    return MovingObstacle(waypoints=(tuple(start), tuple(end)), speed=speed, radius=radius,
                          t_start=max(0.0, t_cross - lead), kind=kind)


def _beside(course: Reference, t: float, offset: float) -> tuple[float, float]:
    """The point ``offset`` [m] to the left of the reference at time t (inside the
    counter-clockwise course for offset > 0)."""
    p, n = course_point(course, t)
    return tuple(p + offset * n)


def barrier(course: Reference, t: float, *, gap: float, n_discs: int = 3, spacing: float = 0.35,
            radius: float = 0.2, side: float = -1.0) -> list[StaticObstacle]:
    """A floating barrier (boom segment) across the course side, as a chain of discs.

    The chain starts ``gap`` [m] from the reference point at time t, on the side ``side``
    (-1: outside a counter-clockwise course, +1: inside), and extends away from the course
    along the normal, ``n_discs`` discs of ``radius`` every ``spacing`` [m].
    """
    p, n = course_point(course, t)
    return [StaticObstacle(position=tuple(p + side * (gap + k * spacing) * n), radius=radius,
                           kind="barrier") for k in range(n_discs)]


def _transit(course: Reference, t_meet: float, *, offset: float, speed: float, length: float,
             radius: float, kind: str) -> MovingObstacle:
    """A vessel on a straight line parallel to the course tangent at ``t_meet``, ``offset`` [m]
    to the left of the line (negative: outside), against the patrol direction, abeam of the
    reference point at ``t_meet`` [s]; it runs ``length`` [m] before and after that point."""
    p, n = course_point(course, t_meet)
    tang = np.array([n[1], -n[0]])  # the course direction (n is its left normal)
    abeam = p + offset * n
    start, end = abeam + length * tang, abeam - length * tang
    return MovingObstacle(waypoints=(tuple(start), tuple(end)), speed=speed, radius=radius,
                          t_start=max(0.0, t_meet - length / speed), kind=kind)


#: Safety distance of the sports-boundary scenes on the clearance between the bounding discs
#: [m] (0.4 hull lengths; usvopt/README.md, "Scenarios").
D_SAFE = 0.5


def _sports_boundary_v1() -> Scenario:
    course = BoundaryCourse(a=6.5, b=4.0, n=4, speed=0.3)
    # Encounters, in the order the USV meets them (reference time [s]); see usvopt/README.md §7,
    # "The sports-boundary scene". Nominal clearances are those of the unperturbed reference path
    # (bounding discs, radius USV_RADIUS), before the sampler's jitter.
    static = [
        # Course buoy on the north side, 1.0 m outside the line (the first encounter, late
        # enough that the settling time is measured before the layer first activates).
        StaticObstacle(position=_beside(course, 24.0, -1.0), radius=0.15, kind="buoy"),
        # Floating barrier (boom segment) across the west side, tip 0.9 m outside the line.
        *barrier(course, 66.0, gap=0.9, n_discs=3, spacing=0.35, radius=0.2, side=-1.0),
        # Temporary marker dropped on the south side, 0.45 m inside the line.
        StaticObstacle(position=_beside(course, 84.0, 0.45), radius=0.1, kind="marker"),
        # SE mark buoy inside the course, 0.95 m from the line.
        StaticObstacle(position=_beside(course, 108.0, 0.95), radius=0.15, kind="buoy"),
    ]
    moving = [
        # Instructor boat transiting the area from north to south at right angles to the
        # course: it crosses the north side from outside (the USV's starboard side) 6 s ahead
        # of the USV, which is the give-way vessel and passes astern; it leaves across the south
        # side long before the USV gets there, and ends 5 m outside.
        crossing(course, 36.0, speed=0.25, angle=np.pi / 2, lead=12.0, radius=0.5,
                 offset=6.0 * course.speed, tail=52.0, kind="instructor-boat"),
        # Support vessel transiting north past the west side, 1.5 m outside the line, abeam of
        # the USV at t = 61 s: a head-on passing.
        _transit(course, 61.0, offset=-1.5, speed=0.12, length=6.0, radius=0.7,
                 kind="support-vessel"),
        # Instructor boat transiting from north to south: it crosses the north side long after
        # the USV has passed, and the south side from inside (the USV's port side) 6 s behind
        # the USV, shortly after the marker: obstacles in close succession.
        crossing(course, 95.0, speed=0.25, angle=-np.pi / 2, lead=52.0, radius=0.5,
                 offset=-6.0 * course.speed, tail=12.0, kind="instructor-boat"),
    ]
    return Scenario(
        id="sports-boundary-v1", version=1,
        description=("Maritime-sports boundary patrol (Table 5): buoy-marked closed course "
                     "13 x 8 m at 0.3 m/s, JONSWAP waves, Gauss-Markov bias, current, sensor "
                     "noise, perturbed plant; course buoys, a floating barrier and a temporary "
                     "marker near and on the course, instructor boats crossing it and a support "
                     "vessel coming up its west side."),
        duration=120.0,
        reference=course,
        disturbance=Composite(parts=(JonswapWaves(), GaussMarkovBias(), OceanCurrent())),
        noise=SensorNoise(),
        initial_error=InitialError(position_radius=(0.2, 0.6), heading_range=0.3,
                                   velocity_range=0.05),
        uncertainty=PlantUncertainty(damping=0.2, added_mass=0.1),
        obstacles=ObstacleLayout(static=tuple(static), moving=tuple(moving),
                                 position_jitter=0.3, speed_jitter=0.1, time_jitter=1.5),
        d_safe=D_SAFE, usv_radius=USV_RADIUS, settling_band=0.1,
    )



def _sports_boundary_article_v1() -> Scenario:
    """``sports-boundary-v1`` in the article's stated setting (Xie, Liu & Li 2026, Section 4).

    Same course, obstacles, disturbance model, initial-error distribution and plant
    perturbation as ``sports-boundary-v1``; :meth:`Scenario.draw` draws each part from its own
    child stream, so trial i has the same initial state, wave/bias/current input, obstacle
    jitter, perturbed plant and controller seed as ``sports-boundary-v1``'s trial i. Two
    fields differ, each chosen against the article's text:

    ``noise = None`` (full-state feedback)
        Section 4.1: "a full-state feedback benchmark setting is adopted to focus on the
        controller-level performance"; "sensor noise, state-estimation errors, and
        communication/control delays ... These effects are not explicitly modeled in the
        present study." The article contradicts itself here: Section 4.2 says the Monte Carlo
        trials of Table 5 randomise the "sensor-noise sequence" ("Monte Carlo simulations with
        randomized disturbances, initial states, sensor noise, and obstacle configurations"),
        without giving its model or level. We follow the explicit statement of the setting
        (Section 4.1); the grid ``python -m benchmarks.conditions`` measures what the noise
        changes.
    ``saturation = False`` (no actuator limits)
        Section 4.1: "practical implementation may also be constrained by actuator
        saturation, rate limits, and onboard computational resources. These effects are not
        explicitly modeled". The only saturation the article models is the APF correction's
        bound (Section 3.2, "bounded by saturation"), a property of the avoidance layer, which
        is unchanged here.

    Everything the article leaves open (the sea state, the obstacle layout, the perturbation
    ranges) stays as in ``sports-boundary-v1`` (usvopt/README.md §7), so the two scenarios
    differ only in the two assumptions above.
    """
    base = _sports_boundary_v1()
    return dataclasses.replace(
        base, id="sports-boundary-article-v1", version=1, noise=None, saturation=False,
        description=("sports-boundary-v1 in the article's stated setting (Section 4.1): the "
                     "same course, obstacles and disturbance draws, full-state feedback (no "
                     "sensor noise), no actuator limits."),
    )


#: The overrides that make a scenario's obstacle-free companion (:func:`obstacle_free`).
COMPANION_OVERRIDES: MappingProxyType = MappingProxyType({"obstacles": None})


def obstacle_free(scenario: Scenario) -> Scenario:
    """The scenario with its obstacles removed and nothing else changed (its companion).

    The id stays (the fingerprint differs, so records of the two never mix); every other field
    is the scenario's. Because :meth:`Scenario.draw` draws the obstacles from their own child
    stream, the companion's trial i has exactly the scenario's trial i initial state,
    disturbance input, sensor noise, plant and controller seed (:func:`companion_trial`).
    Equal to ``scenarios.make(id, **overrides, **COMPANION_OVERRIDES)``.
    """
    check_instance("obstacle_free", "scenario", Scenario, scenario)
    return _apply_overrides(scenario, dict(COMPANION_OVERRIDES))


def companion_trial(scenario: Scenario, seed: int = 0, index: int = 0) -> tuple[Scenario, Trial]:
    """Trial ``index`` of ``scenario``'s obstacle-free companion: the same draw minus obstacles.

    Returns
    -------
    (Scenario, Trial)
        :func:`obstacle_free` of ``scenario`` and its trial, whose ``x0``, ``W``, ``noise``,
        ``plant_params`` and ``controller_seed`` equal ``scenario.draw(seed, index)``'s and
        whose obstacle set is empty.
    """
    free = obstacle_free(scenario)
    return free, free.draw(seed, index)


# ---------------------------------------------------------------------- fleets
@dataclass(frozen=True, kw_only=True)
class Escort:
    """A further USV of a :class:`FleetScenario`: its own reference and initial error.

    Its disturbance, noise and plant are drawn like the lead vessel's (same models,
    independent streams); it shares the scene's obstacles.

    Attributes
    ----------
    name : str
        Label (``"usv2"``), also the obstacle kind under which the other vessels see it.
    reference : Reference
    initial_error : InitialError
    usv_radius : float
        Radius of the disc bounding it [m].
    """

    name: str
    reference: Reference
    initial_error: InitialError = InitialError()
    usv_radius: float = USV_RADIUS

    def __post_init__(self):
        check_instance(self, "name", str)
        if not isinstance(self.reference, Reference):
            raise ValueError(f"Escort.reference must be a Reference; got {self.reference!r}")
        check_instance(self, "initial_error", InitialError)
        check_range(self, "usv_radius", low=0.0)


@dataclass(frozen=True, kw_only=True)
class FleetScenario(Scenario):
    """Several USVs in one scene (run with :func:`usvopt.fleet.simulate_fleet`).

    Vessel 0 is the scenario itself (its reference, initial error, radius); vessels 1.. are
    the ``escorts``. Every vessel sees the others as moving obstacles.

    Attributes
    ----------
    escorts : tuple of Escort
    """

    escorts: tuple[Escort, ...] = ()

    def __post_init__(self):
        super().__post_init__()
        check_items(self, "escorts", Escort, min_len=1)

    @property
    def n_vessels(self) -> int:
        return 1 + len(self.escorts)

    @property
    def vessel_names(self) -> list[str]:
        return ["usv1"] + [e.name for e in self.escorts]

    def vessel(self, j: int) -> Scenario:
        """Vessel j's own view: a single-vessel :class:`Scenario` (id ``<id>/<name>``)
        with its reference, initial error and radius (metrics use it for that vessel)."""
        j = check_int("FleetScenario.vessel", "j", j, low=0, high=len(self.escorts))
        base = {f.name: getattr(self, f.name) for f in fields(Scenario)}
        base["id"] = f"{self.id}/{self.vessel_names[j]}"
        if j > 0:
            e = self.escorts[j - 1]
            base.update(reference=e.reference, initial_error=e.initial_error, usv_radius=e.usv_radius)
        return Scenario(**base)

    def draw_fleet(self, seed: int = 0, index: int = 0) -> list[Trial]:
        """Trial ``index`` for every vessel.

        Vessel 0's draw is exactly ``self.draw(seed, index)`` (the same as the single-vessel
        scenario with the same fields would give); vessel j >= 1 draws its initial error,
        disturbance, noise, plant and controller seed from the independent stream
        ``SeedSequence(seed, spawn_key=(index, 1000 + j))``; all share vessel 0's obstacles.
        """
        root = check_int("FleetScenario.draw_fleet", "seed", seed, low=0)
        index = check_int("FleetScenario.draw_fleet", "index", index, low=0)
        lead = self.vessel(0).draw(root, index)
        out = [dataclasses.replace(lead, scenario_id=self.id)]
        for j in range(1, self.n_vessels):
            ss = np.random.SeedSequence(root, spawn_key=(index, 1000 + j))
            tj = self.vessel(j).draw(ss)
            out.append(dataclasses.replace(tj, scenario_id=self.id, seed=root, index=index,
                                           obstacles=lead.obstacles))
        return out


def _sports_boundary_2usv_v1() -> Scenario:
    base = _sports_boundary_v1()
    outer = base.reference
    # USV2 patrols an inner lane 1.5 m inside the course, clockwise (against USV1), so the two
    # pass each other port to port about every 52 s; nominal centre distance when abeam is the
    # lane spacing, i.e. clearance 1.5 m - 2 USV_RADIUS < d_safe: each must give way a little.
    lane = 1.5
    inner = BoundaryCourse(a=outer.a - lane, b=outer.b - lane, n=outer.n, speed=outer.speed)
    # First meeting at t = 40 s (the article's Fig. 10): USV2 is then at the inner-lane point
    # abeam of USV1's reference point.
    t_meet = 40.0
    p1 = outer.sample(t_meet).eta[0, :2]
    s = np.linspace(0.0, inner.lap_time, 4001)
    pts = inner.sample(s).eta[:, :2]
    s_star = float(s[np.argmin(np.hypot(*(pts - p1).T))])
    # ReversedPath: p(t) = inner(-(t + offset)); p(t_meet) = inner(s_star).
    offset = float(np.mod(-s_star - t_meet, inner.lap_time))
    usv2 = Escort(name="usv2", reference=ReversedPath(base=inner, time_offset=offset),
                  initial_error=base.initial_error, usv_radius=base.usv_radius)
    fields_ = {f.name: getattr(base, f.name) for f in fields(Scenario)}
    fields_.update(
        id="sports-boundary-2usv-v1", version=1,
        description=("Two USVs on the sports-boundary scene (article Figs. 10-11): USV1 on the "
                     "course counter-clockwise, USV2 on a lane 1.5 m inside it clockwise; each "
                     "is a moving obstacle for the other; same obstacles as sports-boundary-v1."),
    )
    return FleetScenario(**fields_, escorts=(usv2,))


_REGISTRY: MappingProxyType[str, Callable[[], Scenario]] = MappingProxyType({
    "wave-v1": _wave_v1,
    "complex-v1": _complex_v1,
    "sports-boundary-v1": _sports_boundary_v1,
    "sports-boundary-article-v1": _sports_boundary_article_v1,
    "sports-boundary-2usv-v1": _sports_boundary_2usv_v1,
})


def ids() -> list[str]:
    """Registered scenario ids."""
    return sorted(_REGISTRY)


def make(id: str, **overrides) -> Scenario:
    """Build a registered scenario, optionally overriding fields.

    Parameters
    ----------
    id : str
        A registered id (:func:`ids`).
    **overrides
        Scenario fields to replace: ``disturbance``, ``noise`` (None disables), ``saturation``
        (False: unsaturated, the article's assumption), ``initial_error``, ``duration``,
        ``plant`` (true-plant parameters), ``uncertainty``, ``obstacles``, ``dt``, ... A dict
        value updates the fields of the current component, e.g.
        ``make("sports-boundary-v1", initial_error={"heading_range": 0.5})``.

    Raises
    ------
    ValueError
        Unknown id (the message lists the valid ones) or invalid override.
    """
    if id not in _REGISTRY:
        raise ValueError(f"unknown scenario {id!r}; valid ids: {', '.join(ids())}")
    sc = _REGISTRY[id]()
    return _apply_overrides(sc, overrides) if overrides else sc
