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
import weakref
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .validation import check_int, is_real
from .angles import wrap, wrap_expr_exact
from .fastcall import FastFunction
from .interface import Command, Observation, SymbolicStep, as_command
from .model import (N_PLANT_COEFFICIENTS, W_SIZE, parametric_plant_step, plant_coefficients,
                    plant_step_function)
from .obstacles import ObstacleTrajectories
from .scenarios import Scenario, Trial

__all__ = ["SimResult", "simulate", "check_built_for", "prepare"]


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
             trial: Trial | None = None, symbolic: bool = True) -> SimResult:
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
    symbolic : bool
        Run a controller that offers a symbolic step
        (:class:`~usvopt.interface.SymbolicStep`) as one closed-loop rollout
        (:func:`_simulate_symbolic`, usvopt/README.md §3); False steps it in Python, call by
        call. Both give the same arrays bit for bit; only ``compute_time`` differs in what it
        times (see :func:`_simulate_symbolic`).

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
    if symbolic:
        result = _simulate_symbolic(scenario, controller, trial)
        if result is not None:
            return result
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


# ---------------------------------------------------------------------- symbolic rollout
#: Controller periods per rollout call: few enough Python calls per trial, small enough code.
_CHUNK = 100

#: The compiled rollouts of each controller instance, per scenario grid (freed with it).
_ROLLOUTS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


class _Rollout:
    """The closed loop of a :class:`SymbolicStep` on one scenario grid, built once.

    ``chunk`` runs ``C`` controller periods: per period the measurement (state + noise, heading
    wrapped as :meth:`_Loop.measured` wraps it), the controller's step, the saturation
    (:meth:`_Loop.control`'s min/max) and ``k`` plant steps of :func:`parametric_plant_step`
    (the trial's plant as input). Inputs ``(x, z, tau_applied, U (n_u x C), c, tau_max)``, U's
    column per period ``[noise (6), eta_d, eta_d_dot, eta_d_ddot (9), obstacles (n_o),
    W (8 k)]``; outputs the state, controller state and applied force after each period
    (accumulated) and ``Y (n_y x C)``, per period ``[x after each base step (6 k), tau (3),
    measured x (6), info]``. ``replay`` is the controller's step alone with its inputs and
    outputs flattened into one vector each, for the time column.
    """

    def __init__(self, step: SymbolicStep, scenario: Scenario, k: int, zeros: tuple, C: int):
        f = step.function
        self.step, self.k, self.C = step, k, C
        self.nz, self.no, self.ni = f.numel_in(0), f.numel_in(5), f.numel_out(2)
        self.nu = 15 + self.no + W_SIZE * k
        plant = parametric_plant_step(scenario.dt, scenario.n_sub, zeros)
        x, z, tau_prev = ca.SX.sym("x", 6), ca.SX.sym("z", self.nz), ca.SX.sym("tau_applied", 3)
        u, tau_max = ca.SX.sym("u", self.nu), ca.SX.sym("tau_max", 3)
        c = ca.SX.sym("c", N_PLANT_COEFFICIENTS)
        meas = x + u[0:6]
        meas = ca.vertcat(meas[0:2], wrap_expr_exact(meas[2]), meas[3:6])
        o = 15 + self.no
        z_next, tau, info = f(z, meas, u[6:9], u[9:12], u[12:15], u[15:o], tau_prev, tau_max)
        applied = ca.fmin(ca.fmax(tau, -tau_max), tau_max)
        xs, xi = [], x
        for i in range(k):
            xi = plant(xi, applied, u[o + W_SIZE * i:o + W_SIZE * (i + 1)], c)
            xs.append(xi)
        period = ca.Function("closed_loop_period", [x, z, tau_prev, u, c, tau_max],
                             [xi, z_next, applied, ca.vertcat(*xs, tau, meas, info)])
        self.ny = period.numel_out(3)
        acc = period.mapaccum("closed_loop_acc", C, [0, 1, 2], [0, 1, 2])
        X0, Z0, T0 = ca.MX.sym("x", 6), ca.MX.sym("z", self.nz), ca.MX.sym("tau_applied", 3)
        U, tm = ca.MX.sym("U", self.nu, C), ca.MX.sym("tau_max", 3)
        cc = ca.MX.sym("c", N_PLANT_COEFFICIENTS)
        out = acc(X0, Z0, T0, U, ca.repmat(cc, 1, C), ca.repmat(tm, 1, C))
        name = f"{f.name()}_rollout_{k}x{C}"
        chunk = ca.Function(name, [X0, Z0, T0, U, cc, tm], out)
        ins = [ca.SX.sym(f.name_in(i), f.numel_in(i)) for i in range(f.n_in())]
        replay = ca.Function(f"{f.name()}_flat", [ca.vertcat(*ins)], [ca.vertcat(*f(*ins))])
        self._functions = (chunk, replay)
        self.chunk, self.replay = FastFunction(chunk), replay
        self.compiled = step.compiler is None  # nothing to compile: the VM it is

    def compile(self) -> None:
        """Switch to the compiled Functions (the step's compiler; the same results bit for bit)."""
        if not self.compiled:
            chunk, replay = (self.step.compiler(f) for f in self._functions)
            self.chunk, self.replay = FastFunction(chunk), replay
            self.compiled = True


def _rollout(controller, step: SymbolicStep, scenario: Scenario, k: int, zeros: tuple,
             C: int, *, compile: bool) -> _Rollout:
    """The rollout of this controller instance on this grid: built in the VM on first use,
    compiled on reuse (or at once with ``compile``), so that a throw-away instance (a tuning
    candidate) never waits for a C compiler."""
    per = _ROLLOUTS.get(controller)
    if per is None:
        per = _ROLLOUTS[controller] = {}
    key = (scenario.dt, scenario.n_sub, k, zeros, C)
    ro = per.get(key)
    if ro is None or ro.step is not step:
        ro = per[key] = _Rollout(step, scenario, k, zeros, C)
    else:
        compile = True
    if compile:
        ro.compile()
    return ro


def prepare(scenario: Scenario, controller) -> bool:
    """Build and compile the closed-loop rollout :func:`simulate` will use, ahead of time.

    Without it, an instance's first trial runs the rollout in CasADi's VM (its time column
    then times the VM) and its second compiles it; a harness that reuses one instance for
    many trials calls this once, outside any trial's wall time, so every trial runs (and is
    timed) compiled. The
    rollout is built for the scenario's nominal plant's zero pattern (that of every trial of
    a multiplicative perturbation). Returns whether the controller has one (False: it is
    stepped in Python, nothing to build).
    """
    offer = getattr(controller, "symbolic_step", None)
    step = offer() if callable(offer) else None
    k = getattr(controller, "period_steps", 1)
    if step is None or scenario.n_steps % k:
        return False
    c = plant_coefficients(scenario.plant)
    _rollout(controller, step, scenario, k, tuple(bool(v == 0.0) for v in c),
             min(_CHUNK, scenario.n_steps // k), compile=True)
    return True


def _first_failure(scenario: Scenario, x_end: np.ndarray, tau: np.ndarray, j0: int, k: int):
    """The first failing controller period in a block of them, as :class:`_Loop` detects it.

    ``x_end`` (b, 6): the state after each period; ``tau`` (b, 3): each command; the block's
    first period is j0. Returns (j, "tau" | "state", status) or None. The checks are
    :meth:`_Loop.control`'s and :meth:`_Loop.advance`'s, in their order and arithmetic (a
    vectorised pre-screen, then math.hypot on the candidates).
    """
    e = x_end
    i_end = (np.arange(j0, j0 + len(e)) + 1) * k
    ref = scenario.ref.eta
    limit = scenario.divergence_limit
    with np.errstate(invalid="ignore", over="ignore"):
        bad_tau = ~np.isfinite((tau[:, 0] + tau[:, 1]) + tau[:, 2])
        bad_x = ~np.isfinite(((((e[:, 0] + e[:, 1]) + e[:, 2]) + e[:, 3]) + e[:, 4]) + e[:, 5])
        err = np.hypot(e[:, 0] - ref[i_end, 0], e[:, 1] - ref[i_end, 1])
        near = err > limit * (1.0 - 1e-9)
    for b in np.nonzero(bad_tau | bad_x | near)[0].tolist():
        i = int(i_end[b])
        if bad_tau[b]:
            return (j0 + b, "tau", f"failed: controller returned tau "
                    f"{np.array2string(tau[b].copy(), precision=3)} (need 3 finite values)")
        t = scenario.t[i]
        if bad_x[b]:
            return j0 + b, "state", f"failed: state became non-finite at t = {t:.2f} s"
        e0, e1 = e[b, 0].item(), e[b, 1].item()
        d = math.hypot(e0 - ref[i, 0].item(), e1 - ref[i, 1].item())
        if d > limit:
            return (j0 + b, "state", f"failed: diverged (position error {d:.1f} m > {limit:g} m) "
                    f"at t = {t:.2f} s")
    return None


def _simulate_symbolic(scenario: Scenario, controller, trial: Trial) -> SimResult | None:
    """The trial as one rollout of the controller's :class:`SymbolicStep`, or None.

    None (the caller steps the controller in Python) when the controller offers no symbolic
    step, its period does not divide the run, or it cannot take the trial's obstacles. The
    rollout runs in chunks of :data:`_CHUNK` periods, stops after the chunk in which the run
    fails, and is truncated where :class:`_Loop` would have stopped, with its status.

    The controller's own Python state is left as :meth:`reset` left it (the rollout keeps
    its state in arrays). The rollout of an instance runs in CasADi's VM on its first trial and
    compiled (``step.compiler``) from its second, or from the first after :func:`prepare`.

    ``compute_time`` is real: right after each chunk, each of its controller calls is
    replayed on the inputs it had (its state, measurement, reference, obstacles, last applied
    force, limits) through the controller's step Function alone, compiled as the rollout is,
    and ``time.perf_counter`` brackets each evaluation (not the copy of its inputs); see
    :class:`_Replay`. Only the chunk's controller states are held, never all calls'.
    """
    offer = getattr(controller, "symbolic_step", None)
    step = offer() if callable(offer) else None
    if step is None:
        return None
    k = controller.period_steps
    n = scenario.n_steps
    if n % k:
        return None
    obs_in = step.obstacle_inputs(trial.obstacles)
    if obs_in is None:
        return None
    controller.reset(seed=trial.controller_seed)
    m = n // k
    C = min(_CHUNK, m)
    c = plant_coefficients(trial.plant_params)
    ro = _rollout(controller, step, scenario, k, tuple(bool(v == 0.0) for v in c), C,
                  compile=False)
    nz, no, ni, nu = ro.nz, ro.no, ro.ni, ro.nu
    n_chunks = -(-m // C)
    mp = n_chunks * C
    ref = scenario.ref
    idx = np.arange(m) * k
    U = np.zeros((nu, mp), order="F")
    U[0:6, :m] = trial.noise[idx].T
    U[6:9, :m] = ref.eta[idx].T
    U[9:12, :m] = ref.eta_dot[idx].T
    U[12:15, :m] = ref.eta_ddot[idx].T
    U[15:15 + no, :m] = obs_in[idx].T
    U[15 + no:, :m] = trial.W.reshape(m, W_SIZE * k).T
    tau_max = np.array(scenario.tau_max, dtype=float)
    # Kept for the outputs: Y and the applied force of every call. The controller's state is
    # kept only per chunk, for that chunk's replay (below), then dropped.
    Y = np.empty((ro.ny, mp))
    A = np.empty((3, mp))
    xs, zs, ts = np.array(trial.x0, dtype=float), np.array(step.z0, dtype=float), np.zeros(3)
    replay = _Replay(ro.replay, nz, no, tau_max, m)
    fail = None
    done = 0
    o_tau = 6 * k
    o_meas = o_tau + 3
    # Screen for failure per chunk: the positions' squared error against a limit a little
    # below the divergence limit, and no huge or non-finite state or command; a chunk that
    # fails the screen gets the exact checks (_first_failure).
    ref_end = np.zeros((2, mp))
    ref_end[:, :m] = ref.eta[(np.arange(m) + 1) * k, 0:2].T
    lim2 = scenario.divergence_limit * scenario.divergence_limit * (1.0 - 1e-6)
    for b in range(n_chunks):
        sl = slice(b * C, (b + 1) * C)
        z_in, t_in = zs, ts  # the state and applied force before the chunk's first call
        X_b, Z_b, A_b, Y_b = ro.chunk(xs, zs, ts, U[:, sl], c, tau_max)
        # (FastFunction hands back a one-row or one-column output flat, and its own buffers.)
        Z_b = Z_b.reshape(nz, C)
        Y[:, sl], A[:, sl] = Y_b.reshape(ro.ny, C), A_b.reshape(3, C)
        xs = X_b.reshape(6, C)[:, -1].copy()
        zs, ts = Z_b[:, -1].copy(), A[:, sl.stop - 1].copy()
        done = min((b + 1) * C, m)
        j0 = b * C
        e = Y[6 * (k - 1):6 * k, j0:done]
        with np.errstate(invalid="ignore", over="ignore"):
            d = e[0:2] - ref_end[:, j0:done]
            screened = (np.abs(e).max() < 1e300
                        and np.abs(Y[o_tau:o_tau + 3, j0:done]).max() < 1e300
                        and (d * d).sum(axis=0).max() < lim2)
        if not screened:
            fail = _first_failure(scenario, e.T, Y[o_tau:o_tau + 3, j0:done].T, j0, k)
        # The calls the result keeps (m_done below): the chunk's, up to the failing one.
        calls = done if fail is None else fail[0] + (fail[1] == "state")
        replay.chunk(j0, calls - j0, z_in, Z_b, Y[o_meas:o_meas + 6, j0:calls],
                     U[6:15 + no, j0:calls], t_in, A[:, j0:calls])
        if fail is not None:
            break
    if fail is None:
        status, m_done, n_done = "ok", m, n
    else:
        j, kind, status = fail
        m_done = j if kind == "tau" else j + 1
        n_done = j * k if kind == "tau" else (j + 1) * k
    x = np.empty((n_done + 1, 6))
    x[0] = trial.x0
    x[1:] = Y[0:6 * k, :done].T.reshape(done * k, 6)[:n_done]
    tau_cmd = np.repeat(Y[o_tau:o_tau + 3, :m_done].T, k, axis=0)[:n_done]
    tau_app = np.repeat(A[:, :m_done].T, k, axis=0)[:n_done]
    o_info = o_tau + 9
    info = np.ascontiguousarray(Y[o_info:o_info + ni, :m_done].T)
    telemetry = step.telemetry(info, trial.obstacles) if m_done else {}
    compute = replay.times[:m_done].copy()
    return SimResult(
        scenario_id=scenario.id, controller=_controller_name(controller), seed=trial.seed,
        index=trial.index, dt=scenario.dt, period_steps=k,
        t=scenario.t[:n_done + 1].copy(), x=x, eta_d=ref.eta[:n_done + 1].copy(),
        eta_d_dot=ref.eta_dot[:n_done + 1].copy(), tau_cmd=tau_cmd, tau=tau_app,
        obstacles=trial.obstacles.truncated(n_done + 1), t_ctrl=scenario.t[idx[:m_done]],
        compute_time=compute, telemetry=telemetry, status=status,
    )


class _Replay:
    """The time column of a rollout: each controller call replayed and timed, chunk by chunk.

    Right after a chunk is computed, each of its calls is evaluated again on the inputs it had
    (its state, measurement, reference, obstacles, last applied force, limits) through the
    controller's step Function alone (``fun``: those inputs flattened into one vector, in that
    order), and ``time.perf_counter`` brackets each evaluation, not the copy of its inputs. The
    chunk's arrays are then dropped, so a trial never holds the state history of all calls.
    """

    def __init__(self, fun: ca.Function, nz: int, no: int, tau_max: np.ndarray, m: int):
        self.nz, self.no = nz, no
        self.arg = np.zeros(fun.numel_in(0))
        self.arg[nz + 18 + no:] = tau_max
        self._out = np.zeros(fun.numel_out(0))
        buf, self._evaluate = fun.buffer()
        buf.set_arg(0, memoryview(self.arg))
        buf.set_res(0, memoryview(self._out))
        self._buf = buf  # the buffer holds pointers into arg and _out: keep all three alive
        self.times = np.empty(m)

    def chunk(self, j0: int, count: int, z_in: np.ndarray, Z: np.ndarray, meas: np.ndarray,
              refobs: np.ndarray, t_in: np.ndarray, A: np.ndarray) -> None:
        """Replay calls j0 .. j0 + count - 1, a chunk's first ``count``.

        ``z_in``, ``t_in``: the state and applied force before the chunk's first call;
        ``Z`` (nz, >= count - 1), ``A`` (3, >= count - 1): those after each of its calls;
        ``meas`` (6, count): the measurements; ``refobs`` (9 + no, count): the reference and
        obstacle inputs of each call.
        """
        if count <= 0:
            return
        nz, no = self.nz, self.no
        # The small inputs of each call as one C-ordered row: x, reference, obstacles, tau_applied.
        R = np.empty((count, 18 + no))
        R[:, 0:6] = meas.T
        R[:, 6:15 + no] = refobs.T
        R[0, 15 + no:] = t_in
        R[1:, 15 + no:] = A[:, :count - 1].T
        z, small = self.arg[0:nz], self.arg[nz:nz + 18 + no]
        times, evaluate, pc = self.times, self._evaluate, _perf_counter
        z[:] = z_in
        for j in range(count):
            if j:
                z[:] = Z[:, j - 1]
            small[:] = R[j]
            t0 = pc()
            evaluate()
            times[j0 + j] = pc() - t0
