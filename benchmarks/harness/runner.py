"""The Monte Carlo machine behind Table 5 and Table 4: paired, parallel, resumable.

A run is a list of controllers (:class:`ControllerSpec`: a registered name or a user's
``"module:Class"`` with its parameters) times the trials of one scenario (:class:`RunPlan`).
Trial i of root seed s is ``scenario.draw(s, i)`` (``SeedSequence(s).spawn(n)[i]``,
usvopt/README.md §8), the same draw for every controller.

Each (controller, trial) is one task for :func:`run_trial`, a plain module-level function that
a worker process calls with a small JSON-able dict. The worker rebuilds the scenario from
``(id, overrides)`` and the controller from ``(name, params)`` itself (no pickled solver objects
travel), and keeps both in a per-thread cache keyed by ``(name, params hash, dt)``, so a CasADi
solver is built once per worker thread, not once per trial, and two threads of one Dask worker
never share a controller's state; the simulator resets the controller with each trial's seed.
Tasks run in supervised child processes (:class:`benchmarks.harness.workers.TrialPool`, also for
``jobs=1``: a segfault, exit or hang is that trial's failed record), or on a Dask cluster through
its ``concurrent.futures`` executor, where each task (:func:`run_trial_contained`) runs its
trial in a supervised child process of the Dask worker thread, with the same time limit and the
same failed records.

Every controller is built and statically conformance-checked in the main process before any
trial (:func:`prepare`): a bad name, parameter or class is a :class:`UsageError`.

Every finished trial is appended to ``trials.jsonl`` at once (one atomic write per line). A trial's key is
``(controller, params hash, scenario id, scenario fingerprint, seed, index)``; on start the
runner reads the file and runs only the missing keys, so a killed run loses at most the trials
in flight and changing one controller's parameters reruns only that controller.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import shutil
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, TextIO

import numpy as np

from .provenance import jsonable
from .records import (
    TRIALS_FILE, append_record, canonical_json, params_hash, read_records, restore, trial_key,
)
from .workers import DEFAULT_TRIAL_TIMEOUT, MAX_TRIAL_TIMEOUT, TrialPool, WorkersCannotStart

__all__ = [
    "UsageError", "ControllerSpec", "RunPlan", "RunOutcome", "Progress", "prepare", "run",
    "make_task", "run_trial", "run_trial_contained", "trial_metrics", "failed_record", "nan_metrics", "check_out_dir",
    "default_jobs", "get_scenario", "get_controller", "DEFAULT_TRIAL_TIMEOUT", "MAX_TRIAL_TIMEOUT",
    "MAX_JOBS",
]

#: Largest ``jobs`` accepted (worker processes of one machine).
MAX_JOBS = 64


class UsageError(ValueError):
    """A bad argument: the command-line front ends print its message and exit 2."""


@dataclass(frozen=True)
class RunPlan:
    """The trials of one run: scenario id and overrides, root seed, number of trials.

    Attributes
    ----------
    scenario_id : str
    overrides : dict
        JSON-able overrides for ``usvopt.scenarios.make`` (``--quick`` sets ``duration``).
    seed : int
        Root seed (``benchmarks.harness.seeds.EVAL_SEED`` for the tables).
    trials : int
    companion : bool
        Also run every trial's obstacle-free companion (:meth:`companion_plan`), from which
        ``ts_free`` and ``e_rms_free`` come. Off by default while the committed tables predate
        it (it doubles each trial's cost); issue 17's reruns of Table 5 turn it on.
    """

    scenario_id: str
    overrides: dict = field(default_factory=dict)
    seed: int = 0
    trials: int = 1
    companion: bool = False

    def scenario(self):
        """The scenario (built once per process)."""
        return get_scenario(self.scenario_id, self.overrides)

    def companion_plan(self) -> "RunPlan":
        """The same trials on the obstacle-free companion scenario
        (``usvopt.scenarios.COMPANION_OVERRIDES`` added to the overrides).

        Trial i of the companion plan is trial i of this plan minus its obstacles
        (:func:`usvopt.scenarios.companion_trial`); its records carry the companion's
        fingerprint, so they sit in the same ``trials.jsonl`` without mixing with this plan's.
        """
        from usvopt.scenarios import COMPANION_OVERRIDES

        return RunPlan(scenario_id=self.scenario_id,
                       overrides={**self.overrides, **COMPANION_OVERRIDES},
                       seed=self.seed, trials=self.trials, companion=False)


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a run, resolved in the main process.

    Attributes
    ----------
    name : str
        Registered name or ``"module:Class"``.
    params : dict
        The parameters as given; workers build ``Cls(model, dt, **params)``.
    label : str
        Row label in the tables.
    used : dict
        The parameters actually used: the controller's ``get_params()`` if it has one, else
        ``params``. Its hash identifies the controller in ``trials.jsonl``.
    hash : str
        :func:`params_hash` of ``used``.
    period_steps : int or None
        Control period in base steps.
    build_error : str or None
        Always None: a controller that cannot be built is a :class:`UsageError` of
        :func:`prepare` (the field stays in ``config.json`` for older runs' readers).
    build : dict or None
        How the main process's instance was built, from the controller's ``build_info``
        (MPC rows: ``compile`` "compiled" / "vm", ``compile_reason``, ``build_s``); None when
        the controller reports nothing.
    """

    name: str
    params: dict
    label: str
    used: dict
    hash: str
    period_steps: int | None = None
    build_error: str | None = None
    build: dict | None = None

    @property
    def key(self) -> tuple[str, str]:
        return (self.name, self.hash)


@dataclass
class RunOutcome:
    """What :func:`run` did.

    Attributes
    ----------
    records : dict
        ``(controller key, index) -> record`` for every trial of the plan that is done.
    new, reused : int
        Trials run now, and trials found in ``trials.jsonl``.
    missing : int
        Trials of the plan still not done (interrupted, or lost to a crashed worker).
    errors : list of str
        Why tasks were lost (worker crashes), one line each.
    interrupted : bool
        True after Ctrl-C.
    wall_s : float
        Wall time of this call [s].
    warnings : list of str
        Lines of ``trials.jsonl`` that were ignored (not a valid record), one line each.
    workers : int
        Worker processes actually started (0 on Dask or when nothing was left to run).
    """

    records: dict = field(default_factory=dict)
    new: int = 0
    reused: int = 0
    missing: int = 0
    errors: list = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0
    warnings: list = field(default_factory=list)
    workers: int = 0

    @property
    def complete(self) -> bool:
        return self.missing == 0


# ---------------------------------------------------------------------- per-thread caches
# Each worker builds a scenario and a controller's CasADi functions once and reuses them for
# every trial it runs. The caches are per *thread*: a controller holds per-trial state between
# reset() and the end of the trial, so two threads of one Dask worker must never share one.
_LOCAL = threading.local()
_CPU: list = []


def _cache(name: str) -> dict:
    d = getattr(_LOCAL, name, None)
    if d is None:
        d = {}
        setattr(_LOCAL, name, d)
    return d


def get_scenario(scenario_id: str, overrides: dict):
    """``usvopt.scenarios.make(scenario_id, **overrides)``, cached per thread."""
    cache = _cache("scenarios")
    key = (scenario_id, canonical_json(overrides))
    sc = cache.get(key)
    if sc is None:
        from usvopt import scenarios

        sc = cache[key] = scenarios.make(scenario_id, **overrides)
    return sc


def _nominal_model():
    # Per thread, as the controllers that are given it.
    cache = _cache("model")
    if "model" not in cache:
        from usvopt.model import VesselModel

        cache["model"] = VesselModel()
    return cache["model"]


class _BuildFailure:
    __slots__ = ("message",)

    def __init__(self, message: str):
        self.message = message


def get_controller(name: str, params: dict, phash: str, dt: float):
    """Build ``name`` with ``params`` for base period ``dt`` once per thread.

    The controller gets the nominal model (Set B); the plant of each trial is perturbed
    around it by the scenario. Raises ``RuntimeError`` (cached: built once, failed once) if
    construction fails.
    """
    cache = _cache("controllers")
    key = (name, phash, float(dt))
    ctrl = cache.get(key)
    if ctrl is None:
        import controllers

        try:
            ctrl = controllers.make(name, _nominal_model(), dt, **params)
        except Exception as exc:  # noqa: BLE001 - recorded as a failed trial
            ctrl = _BuildFailure(f"{type(exc).__name__}: {exc}")
        cache[key] = ctrl
    if isinstance(ctrl, _BuildFailure):
        raise RuntimeError(ctrl.message)
    return ctrl


def _cpu() -> str:
    if not _CPU:
        from .provenance import machine

        m = machine()
        _CPU.append(f"{m['cpu']} ({m['usable_cores']} cores)")
    return _CPU[0]


def prepare(name: str, params: dict | None = None, *, dt: float, label: str | None = None
            ) -> ControllerSpec:
    """Resolve, build and check a controller in the main process, before any trial.

    Parameters
    ----------
    name : str
        Registered name or ``"module:Class"``.
    params : dict, optional
        Constructor parameters.
    dt : float
        The scenario's base period [s].
    label : str, optional
        Row label; ``benchmarks.harness.rows.TABLE5_ROWS[name]`` or ``name`` when None.

    Raises
    ------
    UsageError
        One line, for anything that cannot run as a controller: an unknown name, a plug-in
        module that does not import (whatever it raises), something that is not a class,
        parameters the constructor rejects (any exception: an invalid, unknown or ill-typed
        parameter, a missing or malformed data file), or an instance that fails the static
        conformance checks (:func:`_check_static`: ``period_steps`` a positive int, ``reset``
        and ``step`` callable, JSON-able ``get_params()``).
    """
    from .rows import row_label

    params = dict(params or {})
    cls = _resolve_class(name)
    try:
        json.dumps(params)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"parameters of {name} are not JSON-able: {exc}") from None
    if label is None:
        label = row_label(name)
    ctrl = _check_static(name, cls, params, dt)
    used = params
    if callable(getattr(ctrl, "get_params", None)):
        used = jsonable(ctrl.get_params())
    phash_given, phash = params_hash(params), params_hash(used)
    # The checked instance serves this thread's trials (under both hashes), built once.
    cache = _cache("controllers")
    cache.setdefault((name, phash_given, float(dt)), ctrl)
    cache.setdefault((name, phash, float(dt)), ctrl)
    return ControllerSpec(name=name, params=params, label=label, used=used, hash=phash,
                          period_steps=int(ctrl.period_steps), build=_build_info(ctrl))


def _build_info(ctrl) -> dict | None:
    """The controller's ``build_info`` (how it was built: compile mode, why, build time) as
    JSON, or None."""
    info = getattr(ctrl, "build_info", None)
    return jsonable(dict(info)) if isinstance(info, dict) else None


def _one_line(text: str) -> str:
    return "; ".join(x.strip() for x in str(text).splitlines() if x.strip())


def _resolve_class(name: str) -> type:
    """``controllers.resolve(name)``, every failure a one-line :class:`UsageError`."""
    import controllers

    try:
        obj = controllers.resolve(name)
    except ValueError as exc:
        raise UsageError(_one_line(exc)) from None
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a plug-in module broken on import
        mod = name.partition(":")[0] if ":" in name else name
        raise UsageError(f"cannot import controller module {mod!r}: "
                         f"{type(exc).__name__}: {_one_line(exc)}") from None
    if not isinstance(obj, type):
        raise UsageError(f"{name!r} is not a controller class (it is a {type(obj).__name__}); "
                         "give a class built as Cls(model, dt, **params)")
    return obj


#: The conformance checks of :mod:`controllers.checks` that need no closed-loop run. The
#: closed-loop rules are the trials themselves, run isolated (a check run here, in the main
#: process, could crash or hang the whole run).
_STATIC_CHECKS = ("check_constructs", "check_period", "check_methods", "check_protocol",
                  "check_params_json")


class _BaseOnly:
    """The one scenario attribute the static checks read: the base period [s]."""

    def __init__(self, dt: float):
        self.dt = float(dt)


def _check_static(name: str, cls: type, params: dict, dt: float):
    """Build ``cls(model, dt, **params)`` once and run :data:`_STATIC_CHECKS` on it.

    Returns the instance. Raises :class:`UsageError` with the first failed rule (a
    ``ValueError`` of the constructor keeps its own message: it names the parameter).
    """
    from controllers import checks

    spec = checks.ControllerSpec(cls, params=params, model=_nominal_model(),
                                 scenario=_BaseOnly(dt))
    for check_name in _STATIC_CHECKS:
        try:
            getattr(checks, check_name)(spec)
        except checks.ConformanceError as exc:
            msg = _one_line(exc)
            marker = "cannot be built as Cls(model, dt, **params): "
            if marker in msg:
                why = msg.split(marker, 1)[1]
                if why.startswith("ValueError: "):   # names the parameter and its range
                    raise UsageError(f"{name}: {why[len('ValueError: '):]}") from None
                raise UsageError(f"{name} cannot be built: {why}") from None
            raise UsageError(f"{name} is not a usable controller: {msg}") from None
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - e.g. get_params() raising
            raise UsageError(f"{name} is not a usable controller: {check_name} raised "
                             f"{type(exc).__name__}: {_one_line(exc)}") from None
    return spec.instance


# ---------------------------------------------------------------------- one trial
def nan_metrics() -> dict:
    """Every metric as NaN (a trial whose controller could not even be built)."""
    from usvopt.metrics import METRIC_NAMES

    return {k: float("nan") for k in METRIC_NAMES}


def _telemetry_summary(telemetry: dict) -> dict:
    out = {}
    for key, arr in sorted(telemetry.items()):
        a = np.asarray(arr, dtype=float)
        fin = a[np.isfinite(a)]
        out[key] = {"mean": float(fin.mean()) if fin.size else None,
                    "max": float(fin.max()) if fin.size else None}
    return out


def make_task(spec: ControllerSpec, plan: RunPlan, index: int, *, git: str | None = None) -> dict:
    """The JSON-able task of trial ``index`` of ``spec`` under ``plan``, for :func:`run_trial`."""
    sc = plan.scenario()
    return {
        "name": spec.name, "params": spec.params, "hash": spec.hash, "used": spec.used,
        "scenario": plan.scenario_id, "overrides": plan.overrides, "fingerprint": sc.fingerprint(),
        "version": sc.version, "seed": int(plan.seed), "index": int(index), "git": git,
    }


def run_trial(task: dict, on_start=None) -> dict:
    """Run one (controller, trial) task; never raises (not even SystemExit or
    KeyboardInterrupt from a controller: they are the trial's failed status).

    Parameters
    ----------
    task : dict
        ``name, params, hash, used, scenario, overrides, fingerprint, version, seed, index,
        git`` (:func:`make_task`).
    on_start : callable, optional
        Called once the scenario and controller are built, right before the closed-loop run
        (the supervising pool starts the trial's time limit there).

    Returns
    -------
    dict
        The JSON-able record appended to ``trials.jsonl``: the key fields, ``status``
        (``"ok"`` or ``"failed: reason"``), ``metrics`` (:func:`usvopt.metrics.evaluate`; NaN
        as null), telemetry summary (mean and max of each key the controller reported, e.g.
        solver iterations), the control period, steps run, wall time and the worker's CPU;
        ``build`` (the controller's ``build_info`` without its time: for the MPC rows whether
        the solver ran compiled or in the VM, and why) and ``build_s``: the time [s] this call
        spent building the controller and its closed-loop rollout (``usvopt.simulate.prepare``),
        large on the trial that built them in this process (a worker's first trial of it, a
        first build may compile for minutes), about 0 on the others; ``wall_s`` excludes it.
    """
    from usvopt.simulate import prepare, simulate

    t0 = time.perf_counter()
    rec = {
        "controller": task["name"], "params_hash": task["hash"], "scenario": task["scenario"],
        "scenario_version": task["version"], "fingerprint": task["fingerprint"],
        "seed": task["seed"], "index": task["index"],
    }
    status, metrics, telemetry, extra = "ok", None, {}, {}
    build_s = 0.0
    try:
        sc = get_scenario(task["scenario"], task["overrides"])
        fresh = (task["name"], task["hash"], float(sc.dt)) not in _cache("controllers")
        tb = time.perf_counter()
        try:
            ctrl = get_controller(task["name"], task["params"], task["hash"], sc.dt)
        except RuntimeError as exc:
            status = f"failed: construction raised {exc}"
        else:
            # The closed-loop rollout of a symbolic step, built and compiled now rather than
            # inside the trial (usvopt/README.md §3, "The symbolic step"); a no-op once done.
            tp = time.perf_counter()
            prepare(sc, ctrl)
            build_s = time.perf_counter() - (tb if fresh else tp)
            extra["build_s"] = round(build_s, 4)
            info = _build_info(ctrl)
            if info is not None:
                info.pop("build_s", None)  # the main process's; this worker's is build_s
                extra["build"] = info
            if on_start is not None:
                on_start()
            result = simulate(sc, ctrl, task["seed"], index=task["index"])
            status = result.status
            telemetry = _telemetry_summary(result.telemetry)
            extra.update({"period_steps": int(result.period_steps),
                          "control_period": float(result.period_steps * result.dt),
                          "steps": int(len(result.t_ctrl)), "t_end": float(result.t[-1])})
            try:
                metrics = trial_metrics(result, sc)
            except Exception as exc:  # noqa: BLE001 - e.g. a run that failed at step 0
                if status == "ok":
                    status = f"failed: metrics raised {type(exc).__name__}: {exc}"
    except BaseException as exc:  # noqa: BLE001 - a task never takes a worker down
        # SystemExit and KeyboardInterrupt raised by a controller are its failure too; a
        # real Ctrl-C never reaches a supervised worker (workers ignore SIGINT).
        status = f"failed: {type(exc).__name__}: {exc}"
    rec["status"] = status
    rec["metrics"] = jsonable(metrics if metrics is not None else nan_metrics())
    rec["telemetry"] = jsonable(telemetry)
    rec.update(jsonable(extra))
    rec["params"] = task["used"]
    rec["git"] = task.get("git")
    rec["cpu"] = _cpu()
    # The trial's own time: a controller built by this call is reported in build_s instead.
    rec["wall_s"] = round(time.perf_counter() - t0 - build_s, 4)
    return rec


def trial_metrics(result, scenario) -> dict:
    """The metrics of one trial record: :func:`usvopt.metrics.evaluate` (``e_rms_track``,
    ``sat_pct`` included) and, on an obstacle-free scenario (a companion run), also
    :func:`usvopt.metrics.evaluate_free` (``ts_free``, ``settled_free``, ``e_rms_free``)."""
    from usvopt.metrics import evaluate, evaluate_free

    out = evaluate(result, scenario)
    if scenario.obstacles is None:
        out.update(evaluate_free(result, scenario))
    return out


def failed_record(task: dict, status: str) -> dict:
    """The record of a trial that produced none itself (its worker died, or it timed out)."""
    rec = {
        "controller": task["name"], "params_hash": task["hash"], "scenario": task["scenario"],
        "scenario_version": task["version"], "fingerprint": task["fingerprint"],
        "seed": task["seed"], "index": task["index"], "status": status,
        "metrics": jsonable(nan_metrics()), "telemetry": {}, "params": task["used"],
        "git": task.get("git"), "cpu": _cpu(), "wall_s": None,
    }
    return rec


# ---------------------------------------------------------------------- progress
class Progress:
    """One refreshed line on stderr: trials done per controller, total, ETA. Silent if off."""

    def __init__(self, totals: dict[str, int], done: dict[str, int], *, enabled: bool,
                 stream: TextIO | None = None):
        self.totals = dict(totals)
        self.done = dict(done)
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.t0 = time.monotonic()
        self.session = 0
        self.remaining = sum(self.totals.values()) - sum(self.done.values())
        self._last = 0.0
        self._draw(force=True)

    def update(self, label: str) -> None:
        self.done[label] = self.done.get(label, 0) + 1
        self.session += 1
        self.remaining -= 1
        self._draw(force=self.remaining == 0)

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < 0.2:
            return
        self._last = now
        total, done = sum(self.totals.values()), sum(self.done.values())
        if self.session:
            eta = (now - self.t0) / self.session * self.remaining
            eta_s = f"ETA {int(eta // 60)}m{int(eta % 60):02d}s"
        else:
            eta_s = "ETA --"
        rows = "  ".join(f"{k} {self.done.get(k, 0)}/{v}" for k, v in self.totals.items())
        line = f"[{done}/{total}] {eta_s}  {rows}"
        width = shutil.get_terminal_size((100, 20)).columns - 1
        self.stream.write("\r" + line[:width].ljust(width))
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()


# ---------------------------------------------------------------------- executors
def _dask_executor(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--executor needs Dask: pip install 'usvopt[distributed]'") from None
    try:
        client = Client(address, timeout="10s")
    except Exception as exc:  # noqa: BLE001 - connection refused, timeout, bad address
        raise UsageError(f"cannot connect to the Dask scheduler at {address}: "
                         f"{type(exc).__name__}: {exc}".splitlines()[0]) from None
    return client, client.get_executor(pure=False)


def run(specs: Iterable[ControllerSpec], plan: RunPlan, out_dir: Path | str, *, jobs: int = 1,
        executor: str | None = None, progress: bool | None = None, git: str | None = None,
        trial_timeout: float = DEFAULT_TRIAL_TIMEOUT,
        on_start: Callable[[RunOutcome], None] | None = None) -> RunOutcome:
    """Run every missing trial of ``specs`` x ``plan`` and append it to ``trials.jsonl``.

    Parameters
    ----------
    specs : iterable of ControllerSpec
        Controllers (from :func:`prepare`); specs with equal keys run once.
    plan : RunPlan
    out_dir : path
        Holds ``trials.jsonl`` (created if missing, appended to otherwise).
    jobs : int
        Supervised worker processes (at most the number of trials left to run); ``jobs=1``
        runs them in one child process, never in this one.
    executor : str, optional
        A Dask scheduler address (``tcp://host:8786``); ``jobs`` is then ignored.
    progress : bool, optional
        Progress bar on stderr; by default when stderr is a terminal.
    git : str, optional
        Code revision written into each new record.
    trial_timeout : float
        Per-trial time limit [s], counted from the trial's start (its controller built), in
        the local worker processes and on Dask alike (:func:`run_trial_contained`).
    on_start : callable, optional
        Called with the outcome once the run has started (records read, workers or the Dask
        client up), before any trial: the commands write ``config.json`` there, so a run that
        cannot start leaves an existing one untouched.

    Returns
    -------
    RunOutcome
        The records of the plan (old and new), counts, and what is still missing.

    Raises
    ------
    UsageError
        The Dask scheduler cannot be reached, or ``jobs`` is out of range.
    """
    t_start = time.perf_counter()
    if not 1 <= int(jobs) <= MAX_JOBS:
        raise UsageError(f"jobs must be between 1 and {MAX_JOBS}; got {jobs}")
    specs = list(specs)
    out_dir = Path(out_dir)
    path = out_dir / TRIALS_FILE
    sc = plan.scenario()
    fp = sc.fingerprint()
    existing, problems = read_records(path, repair=True)

    unique: dict[tuple, ControllerSpec] = {}
    for s in specs:
        unique.setdefault(s.key, s)
    outcome = RunOutcome(warnings=problems)
    todo: list[tuple[ControllerSpec, int]] = []
    # Trial-major order: an interrupted run leaves complete pairs across controllers.
    for i in range(plan.trials):
        for s in unique.values():
            k = trial_key(s, plan, fp, i)
            if k in existing:
                outcome.records[(s.key, i)] = existing[k]
                outcome.reused += 1
            else:
                todo.append((s, i))

    labels = {s.key: s.label for s in unique.values()}
    totals = {lab: 0 for lab in labels.values()}
    done = {lab: 0 for lab in labels.values()}
    for s in unique.values():
        totals[s.label] += plan.trials
    for (key, _i) in outcome.records:
        done[labels[key]] += 1
    if progress is None:
        progress = bool(getattr(sys.stderr, "isatty", lambda: False)())

    tasks = [(make_task(s, plan, i, git=git), s) for s, i in todo]

    def finish(rec: dict, s: ControllerSpec) -> None:
        try:
            append_record(path, rec)
        except ValueError as exc:   # e.g. a metric that is not a number: a failed trial
            rec = {**rec, "status": f"failed: {exc}", "metrics": jsonable(nan_metrics())}
            append_record(path, rec)
        rec["metrics"] = restore(rec["metrics"])
        outcome.records[(s.key, int(rec["index"]))] = rec
        outcome.new += 1
        bar.update(s.label)

    client = pool = bar = None
    try:
        if tasks and executor is not None:
            client, pool = _dask_executor(executor)
        elif tasks:
            pool = TrialPool(min(int(jobs), len(tasks)), trial_timeout, run_trial=run_trial)
            try:
                pool.start()
            except OSError as exc:
                raise UsageError(f"cannot start worker processes: {exc}") from None
            outcome.workers = pool.jobs
        if on_start is not None:
            on_start(outcome)
        bar = Progress(totals, done, enabled=progress and bool(todo))
        if isinstance(pool, TrialPool):
            try:
                _run_supervised(pool, tasks, finish)
            except WorkersCannotStart as exc:   # the rest stays missing
                outcome.errors.append(str(exc))
        elif pool is not None:
            _run_dask(pool, tasks, finish, float(trial_timeout), outcome.errors)
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        if isinstance(pool, TrialPool):
            pool.close(kill=outcome.interrupted)
        elif pool is not None:
            pool.shutdown(wait=not outcome.interrupted)
        if client is not None:
            client.close()
        if bar is not None:
            bar.close()
    outcome.missing = len(unique) * plan.trials - len(outcome.records)
    outcome.wall_s = time.perf_counter() - t_start
    return outcome


def _run_supervised(pool: TrialPool, tasks: list, finish: Callable) -> None:
    """The tasks in supervised worker processes; a dead or timed-out trial is a failed record."""
    def on_record(n: int, rec: dict) -> None:
        finish(rec, tasks[n][1])

    def on_lost(n: int, status: str) -> None:
        finish(failed_record(tasks[n][0], status), tasks[n][1])

    pool.run([(n, task) for n, (task, _s) in enumerate(tasks)], on_record, on_lost)


def run_trial_contained(task: dict, timeout: float) -> dict:
    """One Dask task: :func:`run_trial` in a supervised child process of this thread.

    Each thread of a Dask worker keeps a one-worker :class:`TrialPool` (its child process
    keeps the per-thread caches, so a controller is built once per Dask thread, as in the
    local pool), and the trial is contained as there: a crash of the child is ``failed: worker
    died (signal N)``, a trial running past ``timeout`` [s] is ``failed: timeout after N s``
    (the child is killed and replaced on the next task), and the Dask worker and its other
    threads' trials go on.

    Raises
    ------
    WorkersCannotStart
        The child process keeps dying before the trial starts (not the trial's failure: the
        trial is not recorded and stays missing).
    """
    pool = getattr(_LOCAL, "pool", None)
    if pool is None or pool.timeout != float(timeout):
        if pool is not None:
            pool.close()
        pool = _LOCAL.pool = TrialPool(1, timeout, run_trial=run_trial)
    out: list[dict] = []
    pool.run([(0, task)], lambda _n, rec: out.append(rec),
             lambda _n, status: out.append(failed_record(task, status)))
    return out[0]


def _run_dask(pool, tasks: list, finish: Callable, timeout: float, errors: list) -> None:
    """The tasks on a Dask cluster, each in a supervised child of its Dask worker thread
    (:func:`run_trial_contained`); a task Dask gives up on (its Dask worker died) is failed,
    one whose child process cannot start stays missing (its reason in ``errors``)."""
    pending = {pool.submit(run_trial_contained, task, timeout): (task, s) for task, s in tasks}
    for fut in cf.as_completed(pending):
        task, s = pending[fut]
        try:
            rec = fut.result()
        except WorkersCannotStart as exc:
            if str(exc) not in errors:
                errors.append(str(exc))
            continue
        except Exception as exc:  # noqa: BLE001 - e.g. distributed's KilledWorker
            msg = f"{type(exc).__name__}: {exc}".splitlines()[0]
            rec = failed_record(task, f"failed: worker died ({msg})")
        finish(rec, s)


def default_jobs() -> int:
    """CPUs this process may use."""
    from .provenance import usable_cores

    return usable_cores()


def check_out_dir(out: Path | str) -> Path:
    """Create ``out`` and check that ``trials.jsonl`` can be appended there.

    Raises
    ------
    UsageError
    """
    if not str(out).strip():
        raise UsageError("--out must be a directory; got an empty string")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with open(out / TRIALS_FILE, "a", encoding="utf-8"):
            pass
        if not os.access(out, os.W_OK):
            raise PermissionError("not writable")
    except OSError as exc:
        raise UsageError(f"cannot write to output directory {str(out)!r}: "
                         f"{exc.strerror or exc}") from None
    return out
