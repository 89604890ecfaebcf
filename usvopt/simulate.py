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

from ._validation import check_int
from .angles import wrap
from .fastcall import FastFunction
from .interface import Command, Observation, as_command
from .model import plant_step_function
from .obstacles import ObstacleTrajectories
from .scenarios import Scenario, Trial

__all__ = ["SimResult", "simulate"]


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


def simulate(scenario: Scenario, controller, seed: int = 0, *, index: int = 0,
             trial: Trial | None = None) -> SimResult:
    """Run one closed-loop trial.

    Parameters
    ----------
    scenario : Scenario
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
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"simulate: scenario must be a Scenario; got {type(scenario).__name__}")
    k = check_int(type(controller).__name__, "period_steps", getattr(controller, "period_steps", 1), low=1)
    if trial is None:
        trial = scenario.draw(seed, index)
    n = scenario.n_steps
    dt = scenario.dt
    ref = scenario.ref
    tau_max = scenario.tau_max

    x = np.empty((n + 1, 6))
    x[0] = trial.x0
    tau_cmd = np.zeros((n, 3))
    tau_app = np.zeros((n, 3))
    m = -(-n // k)
    t_ctrl = np.zeros(m)
    compute = np.zeros(m)
    info_log: dict[str, np.ndarray] = {}
    plants: dict[int, FastFunction] = {}
    W = trial.W
    status = "ok"
    last_tau = np.zeros(3)
    limit = scenario.divergence_limit

    controller.reset(seed=trial.controller_seed)
    obstacles = trial.obstacles.frozen()
    lo, hi = -tau_max, tau_max
    t_grid, eta, eta_dot, eta_ddot, reference = scenario.t, ref.eta, ref.eta_dot, ref.eta_ddot, scenario.reference
    j = 0
    i = 0
    while i < n:
        hold = min(k, n - i)
        meas = x[i] + trial.noise[i]
        meas[2] = wrap(float(meas[2]))
        obs = Observation(
            t=float(t_grid[i]), x=meas, eta_d=eta[i], eta_d_dot=eta_dot[i], eta_d_ddot=eta_ddot[i],
            reference=reference, obstacles=obstacles.snapshot(i), tau_applied=last_tau,
            tau_max=tau_max,
        )
        try:
            t0 = time.perf_counter()
            out = controller.step(obs)
            compute[j] = time.perf_counter() - t0
            cmd = out if type(out) is Command else as_command(out)
            tau = np.asarray(cmd.tau, dtype=float).reshape(-1)
        except Exception as exc:  # noqa: BLE001 - a failing controller is a failed trial
            status = f"failed: controller raised {type(exc).__name__}: {exc}"
            break
        t_ctrl[j] = t_grid[i]
        if tau.shape != (3,) or not math.isfinite(tau[0] + tau[1] + tau[2]):
            status = f"failed: controller returned tau {np.array2string(tau, precision=3)} (need 3 finite values)"
            break
        for key, val in cmd.info.items():
            arr = info_log.get(key)
            if arr is None:
                arr = info_log[key] = np.full(m, np.nan)
            try:
                arr[j] = val
            except (TypeError, ValueError):
                pass
        applied = np.minimum(np.maximum(tau, lo), hi)
        plant = plants.get(hold)
        if plant is None:
            plant = plants[hold] = FastFunction(
                plant_step_function(trial.plant_params, dt, scenario.n_sub, hold)
            )
        X = plant(x[i], applied, W[i:i + hold].T)
        if hold == 1:
            x[i + 1] = X
        else:
            x[i + 1:i + 1 + hold] = X.T
        tau_cmd[i:i + hold] = tau
        tau_app[i:i + hold] = applied
        last_tau = applied
        j += 1
        i += hold
        end = x[i]
        if not math.isfinite(end[0] + end[1] + end[2] + end[3] + end[4] + end[5]):
            status = f"failed: state became non-finite at t = {t_grid[i]:.2f} s"
            break
        err = math.hypot(end[0] - eta[i, 0], end[1] - eta[i, 1])
        if err > limit:
            status = f"failed: diverged (position error {err:.1f} m > {limit:g} m) at t = {t_grid[i]:.2f} s"
            break

    if status == "ok":
        n_done, m_done = n, m
    else:
        # Keep what was simulated: i base steps and j controller calls completed.
        n_done, m_done = i, j
    return SimResult(
        scenario_id=scenario.id, controller=_controller_name(controller), seed=trial.seed,
        index=trial.index, dt=dt, period_steps=k, t=scenario.t[:n_done + 1].copy(),
        x=x[:n_done + 1], eta_d=ref.eta[:n_done + 1].copy(), eta_d_dot=ref.eta_dot[:n_done + 1].copy(),
        tau_cmd=tau_cmd[:n_done], tau=tau_app[:n_done], obstacles=trial.obstacles.truncated(n_done + 1),
        t_ctrl=t_ctrl[:m_done], compute_time=compute[:m_done],
        telemetry={key: v[:m_done] for key, v in info_log.items()}, status=status,
    )
