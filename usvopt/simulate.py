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

from ._validation import check_int, is_real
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
        self.ref = scenario.ref
        self.tau_max = scenario.tau_max
        self.x = np.empty((n + 1, 6))
        self.x[0] = trial.x0
        self.tau_cmd = np.zeros((n, 3))
        self.tau_app = np.zeros((n, 3))
        self.m = -(-n // self.k)
        self.t_ctrl = np.zeros(self.m)
        self.compute = np.zeros(self.m)
        self.info_log: dict[str, np.ndarray] = {}
        self.plants: dict[int, FastFunction] = {}
        self.status = "ok"
        self.last_tau = np.zeros(3)
        self.applied = np.zeros(3)
        self.lo, self.hi = -self.tau_max, self.tau_max
        self.i = 0
        self.j = 0
        controller.reset(seed=trial.controller_seed)

    def measured(self) -> np.ndarray:
        """The measured state at the current index (noisy, heading wrapped)."""
        meas = self.x[self.i] + self.trial.noise[self.i]
        meas[2] = wrap(float(meas[2]))
        return meas

    def control(self, obstacles) -> bool:
        """Call the controller at the current index with these measured obstacles."""
        i, j, sc, ref = self.i, self.j, self.scenario, self.ref
        obs = Observation(
            t=float(sc.t[i]), x=self.measured(), eta_d=ref.eta[i], eta_d_dot=ref.eta_dot[i],
            eta_d_ddot=ref.eta_ddot[i], reference=sc.reference, obstacles=obstacles,
            tau_applied=self.last_tau, tau_max=self.tau_max,
        )
        try:
            t0 = time.perf_counter()
            out = self.controller.step(obs)
            self.compute[j] = time.perf_counter() - t0
            cmd = out if type(out) is Command else as_command(out)
            tau = np.asarray(cmd.tau, dtype=float).reshape(-1)
        except Exception as exc:  # noqa: BLE001 - a failing controller is a failed trial
            self.status = f"failed: controller raised {type(exc).__name__}: {exc}"
            return False
        self.t_ctrl[j] = sc.t[i]
        if tau.shape != (3,) or not math.isfinite(tau[0] + tau[1] + tau[2]):
            self.status = f"failed: controller returned tau {np.array2string(tau, precision=3)} (need 3 finite values)"
            return False
        for key, val in cmd.info.items():
            arr = self.info_log.get(key)
            if arr is None:
                arr = self.info_log[key] = np.full(self.m, np.nan)
            try:
                arr[j] = val
            except (TypeError, ValueError):
                pass
        self.tau = tau
        self.applied = np.minimum(np.maximum(tau, self.lo), self.hi)
        self.j += 1
        return True

    def advance(self, hold: int) -> bool:
        """Integrate ``hold`` base steps under the last command."""
        i, sc = self.i, self.scenario
        plant = self.plants.get(hold)
        if plant is None:
            plant = self.plants[hold] = FastFunction(
                plant_step_function(self.trial.plant_params, sc.dt, sc.n_sub, hold)
            )
        X = plant(self.x[i], self.applied, self.trial.W[i:i + hold].T)
        if hold == 1:
            self.x[i + 1] = X
        else:
            self.x[i + 1:i + 1 + hold] = X.T
        self.tau_cmd[i:i + hold] = self.tau
        self.tau_app[i:i + hold] = self.applied
        self.last_tau = self.applied
        i = self.i = i + hold
        end = self.x[i]
        if not math.isfinite(end[0] + end[1] + end[2] + end[3] + end[4] + end[5]):
            self.status = f"failed: state became non-finite at t = {sc.t[i]:.2f} s"
            return False
        err = math.hypot(end[0] - self.ref.eta[i, 0], end[1] - self.ref.eta[i, 1])
        if err > sc.divergence_limit:
            self.status = (f"failed: diverged (position error {err:.1f} m > {sc.divergence_limit:g} m) "
                           f"at t = {sc.t[i]:.2f} s")
            return False
        return True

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
            telemetry={key: v[:m_done] for key, v in self.info_log.items()}, status=self.status,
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
