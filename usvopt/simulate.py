"""Closed-loop simulator: zero-order hold, plant sub-steps, saturation, noise, timing.

``simulate(scenario, controller, seed=0)`` runs one trial and returns a :class:`SimResult`.
The controller is called every ``controller.period_steps`` base steps with an
:class:`~usvopt.interface.Observation` built from the noisy measurement; its call alone is timed
with ``time.perf_counter``. The plant integrates each held command over the period in one
CasADi call (RK4 with the trial's perturbed parameters and disturbance). A run whose state
turns NaN, whose error exceeds the scenario's divergence limit, or whose controller raises or
returns a malformed command, ends early with ``status = "failed: <reason>"``; it never raises.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .validation import check_int, is_real
from .angles import wrap
from .fastcall import FastFunction
from .interface import Command, Observation, as_command
from .model import plant_step_function
from .obstacles import ObstacleTrajectories
from .scenarios import Scenario, Trial

__all__ = ["SimResult", "simulate", "check_built_for"]


@dataclass
class SimResult:
    """Arrays of one closed-loop run (python-control style response object).

    Attributes
    ----------
    scenario_id : str
    controller : str
        The controller's class path or name.
    seed, index : int
        Trial identity.
    dt : float
        Base period [s].
    period_steps : int
        Controller period in base steps.
    t : ndarray (n + 1,)
        Time [s].
    x : ndarray (n + 1, 6)
        True state [x, y, psi, u, v, r] (heading unwrapped, as integrated).
    eta_d, eta_d_dot : ndarray (n + 1, 3)
        Nominal reference (uncorrected) and its rate.
    tau_cmd, tau : ndarray (n, 3)
        Commanded and applied (saturated) force per base step [N, N, N m].
    obstacles : ObstacleTrajectories
    t_ctrl : ndarray (m,)
        Times of controller calls [s].
    compute_time : ndarray (m,)
        Wall time of each controller call [s].
    telemetry : dict of str to ndarray (m,)
        The controllers' ``info`` scalars (NaN where a key was missing).
    status : str
        ``"ok"`` or ``"failed: <reason>"``.
    """

    scenario_id: str
    controller: str
    seed: int
    index: int
    dt: float
    period_steps: int
    t: np.ndarray
    x: np.ndarray
    eta_d: np.ndarray
    eta_d_dot: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    obstacles: ObstacleTrajectories
    t_ctrl: np.ndarray
    compute_time: np.ndarray
    telemetry: dict = field(default_factory=dict)
    status: str = "ok"

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def position_error(self) -> np.ndarray:
        """Euclidean distance to the nominal reference (n + 1,) [m]."""
        return np.hypot(self.x[:, 0] - self.eta_d[:, 0], self.x[:, 1] - self.eta_d[:, 1])

    def save(self, path) -> None:
        """Write the run to ``path`` (.npz of plain arrays + a JSON header; no pickles)."""
        import json

        arrays = {k: getattr(self, k) for k in _ARRAY_FIELDS}
        arrays.update({f"obs_{k}": getattr(self.obstacles, k) for k in ("p", "v", "radius", "moving")})
        arrays.update({f"tel_{k}": v for k, v in self.telemetry.items()})
        header = {k: getattr(self, k) for k in _SCALAR_FIELDS}
        header["obstacle_kind"] = list(self.obstacles.kind)
        header["telemetry"] = list(self.telemetry)
        np.savez_compressed(path, header=np.array(json.dumps(header)), **arrays)

    @classmethod
    def load(cls, path) -> "SimResult":
        """Read a run written by :meth:`save`."""
        import json

        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            obstacles = ObstacleTrajectories(z["obs_p"], z["obs_v"], z["obs_radius"],
                                             tuple(header.pop("obstacle_kind")), z["obs_moving"])
            telemetry = {k: z[f"tel_{k}"] for k in header.pop("telemetry")}
            arrays = {k: z[k] for k in _ARRAY_FIELDS}
        return cls(**header, **arrays, obstacles=obstacles, telemetry=telemetry)

    def plot(self, **kwargs):
        """Trajectory, errors and forces; returns the matplotlib Figure (see usvopt.plotting)."""
        from .plotting import plot_result

        return plot_result(self, **kwargs)


_ARRAY_FIELDS = ("t", "x", "eta_d", "eta_d_dot", "tau_cmd", "tau", "t_ctrl", "compute_time")
_SCALAR_FIELDS = ("scenario_id", "controller", "seed", "index", "dt", "period_steps", "status")


_perf_counter = time.perf_counter


def _readonly_copy(a: np.ndarray) -> np.ndarray:
    """A C-contiguous copy of ``a`` that cannot be written (rows of it are read-only views)."""
    out = np.array(a, dtype=float, order="C")
    out.flags.writeable = False
    return out


def _controller_name(controller) -> str:
    return getattr(controller, "name", None) or f"{type(controller).__module__}:{type(controller).__qualname__}"


class _Loop:
    """The closed loop of one vessel, advanced in chunks (shared by :func:`simulate` and
    :func:`usvopt.fleet.simulate_fleet`).

    ``control(obstacles)`` calls the controller at the current base index ``i`` on the
    measurement there; ``advance(hold)`` integrates the plant ``hold`` base steps under the
    held command. Each returns False once the run has failed (``status`` says why).
    """

    def __init__(self, scenario: Scenario, controller, trial: Trial):
        self.k = check_int(type(controller).__name__, "period_steps",
                           getattr(controller, "period_steps", 1), low=1)
        self.scenario, self.controller, self.trial = scenario, controller, trial
        n = self.n = scenario.n_steps
        self.ref = ref = scenario.ref
        tau_max = np.array(scenario.tau_max, dtype=float)
        # What a controller sees is read-only and its own: per-trial copies of the reference
        # and the limits, rows of which each Observation views (never rewritten, so a kept
        # observation keeps its values); the plant, the checks and the results keep the
        # scenario's arrays and another copy of the limits, which no write through an
        # observation (even after flipping the write flag back on) can reach.
        self._obs_eta = _readonly_copy(ref.eta)
        self._obs_eta_dot = _readonly_copy(ref.eta_dot)
        self._obs_eta_ddot = _readonly_copy(ref.eta_ddot)
        self._obs_tau_max = _readonly_copy(tau_max)
        self.tau_max = tau_max
        self._t = scenario.t.tolist()
        self._eta_x, self._eta_y = ref.eta[:, 0].tolist(), ref.eta[:, 1].tolist()
        self._noise = trial.noise
        self._W = trial.W
        self.x = np.empty((n + 1, 6))
        self.x[0] = trial.x0
        self.tau_cmd = np.zeros((n, 3))
        self.tau_app = np.zeros((n, 3))
        self.m = -(-n // self.k)
        self.t_ctrl = np.zeros(self.m)
        self.compute = np.zeros(self.m)
        # Telemetry per call: its keys and values as tuples, made into arrays in `result`.
        self._info_keys: list[tuple] = []
        self._info_vals: list[tuple] = []
        self.plants: dict[int, FastFunction] = {}
        self.status = "ok"
        self.last_tau = _readonly_copy(np.zeros(3))
        self.applied = self.last_tau
        self.tau = np.zeros(3)
        self.lo, self.hi = -tau_max, tau_max.copy()
        self.i = 0
        self.j = 0
        controller.reset(seed=trial.controller_seed)

    def measured(self) -> np.ndarray:
        """The measured state at the current index (noisy, heading wrapped; a new read-only array)."""
        meas = self.x[self.i] + self._noise[self.i]
        meas[2] = wrap(float(meas[2]))
        meas.flags.writeable = False
        return meas

    def control(self, obstacles) -> bool:
        """Call the controller at the current index with these measured obstacles."""
        i, j = self.i, self.j
        if obstacles.p.flags.writeable:  # a fresh snapshot (the fleet's): make it read-only too
            for a in (obstacles.p, obstacles.v, obstacles.radius):
                a.flags.writeable = False
        obs = Observation(
            self._t[i], self.measured(), self._obs_eta[i], self._obs_eta_dot[i],
            self._obs_eta_ddot[i], self.scenario.reference, obstacles, self.last_tau,
            self._obs_tau_max,
        )
        try:
            t0 = _perf_counter()
            out = self.controller.step(obs)
            self.compute[j] = _perf_counter() - t0
            cmd = out if type(out) is Command else as_command(out)
            tau = np.asarray(cmd.tau, dtype=float).reshape(-1)
        except Exception as exc:  # noqa: BLE001 - a failing controller is a failed trial
            self.status = f"failed: controller raised {type(exc).__name__}: {exc}"
            return False
        self.t_ctrl[j] = self._t[i]
        if tau.shape != (3,) or not math.isfinite(sum(tau.tolist())):
            self.status = f"failed: controller returned tau {np.array2string(tau, precision=3)} (need 3 finite values)"
            return False
        info = cmd.info
        # Snapshot now: a controller may hand back the same (mutated) dict every step.
        self._info_keys.append(tuple(info))
        self._info_vals.append(tuple(info.values()))
        self.tau = tau
        applied = np.minimum(np.maximum(tau, self.lo), self.hi)
        applied.flags.writeable = False
        self.applied = applied
        self.j += 1
        return True

    def advance(self, hold: int) -> bool:
        """Integrate ``hold`` base steps under the last command."""
        i = self.i
        plant = self.plants.get(hold)
        if plant is None:
            sc = self.scenario
            plant = self.plants[hold] = FastFunction(
                plant_step_function(self.trial.plant_params, sc.dt, sc.n_sub, hold)
            )
        if hold == 1:
            X = plant(self.x[i], self.applied, self._W[i])
            self.x[i + 1] = X
            self.tau_cmd[i] = self.tau
            self.tau_app[i] = self.applied
            i = self.i = i + 1
        else:
            X = plant(self.x[i], self.applied, self._W[i:i + hold].T)
            self.x[i + 1:i + 1 + hold] = X.T
            self.tau_cmd[i:i + hold] = self.tau
            self.tau_app[i:i + hold] = self.applied
            i = self.i = i + hold
        self.last_tau = self.applied
        e0, e1, e2, e3, e4, e5 = self.x[i].tolist()
        if not math.isfinite(e0 + e1 + e2 + e3 + e4 + e5):
            self.status = f"failed: state became non-finite at t = {self._t[i]:.2f} s"
            return False
        err = math.hypot(e0 - self._eta_x[i], e1 - self._eta_y[i])
        limit = self.scenario.divergence_limit
        if err > limit:
            self.status = (f"failed: diverged (position error {err:.1f} m > {limit:g} m) "
                           f"at t = {self._t[i]:.2f} s")
            return False
        return True

    def telemetry(self, m_done: int) -> dict[str, np.ndarray]:
        """The controllers' info scalars of the first ``m_done`` calls, one array per key
        (NaN where a call did not report the key or reported a non-number)."""
        keys, vals = self._info_keys[:m_done], self._info_vals[:m_done]
        if keys and all(k == keys[0] for k in keys):
            try:
                table = np.array(vals, dtype=float).reshape(len(vals), len(keys[0]))
            except (TypeError, ValueError):
                pass  # a non-number somewhere: the general path below skips it
            else:
                return {key: table[:, c].copy() for c, key in enumerate(keys[0])}
        out: dict[str, np.ndarray] = {}
        for j, (ks, vs) in enumerate(zip(keys, vals)):
            for key, val in zip(ks, vs):
                arr = out.get(key)
                if arr is None:
                    arr = out[key] = np.full(m_done, np.nan)
                try:
                    arr[j] = val
                except (TypeError, ValueError):
                    pass
        return out

    def result(self, obstacles: ObstacleTrajectories) -> SimResult:
        """The run so far as a SimResult (truncated to what was simulated if it failed)."""
        sc, ref = self.scenario, self.ref
        # A failed run keeps what was simulated: i base steps and j controller calls.
        n_done, m_done = (self.n, self.m) if self.status == "ok" else (self.i, self.j)
        return SimResult(
            scenario_id=sc.id, controller=_controller_name(self.controller), seed=self.trial.seed,
            index=self.trial.index, dt=sc.dt, period_steps=self.k,
            t=sc.t[:n_done + 1].copy(), x=self.x[:n_done + 1], eta_d=ref.eta[:n_done + 1].copy(),
            eta_d_dot=ref.eta_dot[:n_done + 1].copy(), tau_cmd=self.tau_cmd[:n_done],
            tau=self.tau_app[:n_done], obstacles=obstacles.truncated(n_done + 1),
            t_ctrl=self.t_ctrl[:m_done], compute_time=self.compute[:m_done],
            telemetry=self.telemetry(m_done), status=self.status,
        )


def check_built_for(scenario: Scenario, controller) -> None:
    """Refuse a controller built for another base period than the scenario's.

    The contract (:mod:`usvopt.interface`) builds a controller as ``Cls(model, scenario.dt,
    **params)``; one that reports its ``dt`` (as :class:`controllers.base.BaseController`
    does) must report the scenario's, since its discretisation, period and any model it
    learnt assume it. A controller without a ``dt`` attribute is not checked.

    Raises
    ------
    ValueError
        ``controller.dt`` is not a real number, or differs from ``scenario.dt``.
    """
    dt = getattr(controller, "dt", None)
    if dt is None:
        return
    name = type(controller).__name__
    if not is_real(dt):
        raise ValueError(f"simulate: {name}.dt must be a real number [s]; got {dt!r}")
    if abs(float(dt) - scenario.dt) > 1e-12 * max(1.0, scenario.dt):
        raise ValueError(
            f"simulate: {name} was built for dt = {float(dt):g} s but scenario {scenario.id} "
            f"steps at dt = {scenario.dt:g} s; build it as Cls(model, scenario.dt, **params)"
        )


def simulate(scenario: Scenario, controller, seed: int = 0, *, index: int = 0,
             trial: Trial | None = None) -> SimResult:
    """Run one closed-loop trial.

    Parameters
    ----------
    scenario : Scenario
        A single-vessel scenario (a fleet scenario runs with
        :func:`usvopt.fleet.simulate_fleet`).
    controller : Controller
        Built for ``scenario.dt`` (see :mod:`usvopt.interface`); reset here with the trial's
        controller seed.
    seed, index : int
        Trial ``index`` of the Monte Carlo run with root ``seed`` (ignored if ``trial`` given).
    trial : Trial, optional
        A pre-drawn trial (e.g. shared by several controllers).

    Returns
    -------
    SimResult

    Raises
    ------
    ValueError
        Not a single-vessel Scenario, a bad ``period_steps``, or a controller built for another
        base period (:func:`check_built_for`).
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"simulate: scenario must be a Scenario; got {type(scenario).__name__}")
    if getattr(scenario, "escorts", ()):
        raise ValueError(f"simulate: {scenario.id} has {1 + len(scenario.escorts)} vessels; "
                         "run it with usvopt.fleet.simulate_fleet")
    check_int(type(controller).__name__, "period_steps", getattr(controller, "period_steps", 1), low=1)
    check_built_for(scenario, controller)
    if trial is None:
        trial = scenario.draw(seed, index)
    loop = _Loop(scenario, controller, trial)
    n = scenario.n_steps
    # Read-only obstacles: their snapshots are cheap views no controller can modify.
    obstacles = trial.obstacles.frozen()
    while loop.i < n:
        if not loop.control(obstacles.snapshot(loop.i)):
            break
        if not loop.advance(min(loop.k, n - loop.i)):
            break
    return loop.result(trial.obstacles)
