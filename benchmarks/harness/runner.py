"""The Monte Carlo machine behind Table 5 and Table 4: paired, parallel, resumable.

A run is a list of controllers (:class:`ControllerSpec`: a registered name or a user's
``"module:Class"`` with its parameters) times the trials of one scenario (:class:`RunPlan`).
Trial i of root seed s is ``scenario.draw(s, i)`` (``SeedSequence(s).spawn(n)[i]``, DESIGN.md
section 8), the same draw for every controller.

Each (controller, trial) is one task for :func:`run_trial`, a plain module-level function that
a worker process calls with a small JSON-able dict. The worker rebuilds the scenario from
``(id, overrides)`` and the controller from ``(name, params)`` itself (no pickled solver objects
travel), and keeps both in a per-process cache keyed by ``(name, params hash, dt)``, so a CasADi
solver is built once per worker, not once per trial; the simulator resets the controller with
each trial's seed. Tasks run serially in this process (``jobs=1``), in a process pool, or on a
Dask cluster through its ``concurrent.futures`` executor.

Every finished trial is appended to ``trials.jsonl`` at once. A trial's key is
``(controller, params hash, scenario id, scenario fingerprint, seed, index)``; on start the
runner reads the file and runs only the missing keys, so a killed run loses at most the trials
in flight and changing one controller's parameters reruns only that controller.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, TextIO

import numpy as np

from .provenance import jsonable
from .records import TRIALS_FILE, canonical_json, load_records, params_hash, restore, trial_key

__all__ = [
    "UsageError", "ControllerSpec", "RunPlan", "RunOutcome", "Progress", "prepare", "run",
    "make_task", "run_trial", "trial_metrics", "nan_metrics", "check_out_dir", "default_jobs",
    "get_scenario", "get_controller",
]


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
        Control period in base steps (None if the controller could not be built).
    build_error : str or None
        Why building failed in the main process; every trial is then recorded as failed.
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
    """

    records: dict = field(default_factory=dict)
    new: int = 0
    reused: int = 0
    missing: int = 0
    errors: list = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def complete(self) -> bool:
        return self.missing == 0


# ---------------------------------------------------------------------- per-process caches
# Module-level caches are the point here: each worker process builds a scenario and a
# controller's CasADi functions once and reuses them for every trial it runs.
_SCENARIOS: dict = {}
_CONTROLLERS: dict = {}
_MODEL: list = []
_CPU: list = []


def get_scenario(scenario_id: str, overrides: dict):
    """``usvopt.scenarios.make(scenario_id, **overrides)``, cached per process."""
    key = (scenario_id, canonical_json(overrides))
    sc = _SCENARIOS.get(key)
    if sc is None:
        from usvopt import scenarios

        sc = _SCENARIOS[key] = scenarios.make(scenario_id, **overrides)
    return sc


def _nominal_model():
    if not _MODEL:
        from usvopt.model import VesselModel

        _MODEL.append(VesselModel())
    return _MODEL[0]


class _BuildFailure:
    __slots__ = ("message",)

    def __init__(self, message: str):
        self.message = message


def get_controller(name: str, params: dict, phash: str, dt: float):
    """Build ``name`` with ``params`` for base period ``dt`` once per process.

    The controller gets the nominal model (Set B); the plant of each trial is perturbed
    around it by the scenario. Raises ``RuntimeError`` (cached: built once, failed once) if
    construction fails.
    """
    key = (name, phash, float(dt))
    ctrl = _CONTROLLERS.get(key)
    if ctrl is None:
        import controllers

        try:
            ctrl = controllers.make(name, _nominal_model(), dt, **params)
        except Exception as exc:  # noqa: BLE001 - recorded as a failed trial
            ctrl = _BuildFailure(f"{type(exc).__name__}: {exc}")
        _CONTROLLERS[key] = ctrl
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
    """Resolve a controller in the main process: its parameters' identity and its period.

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
        Unknown name, unimportable class, or parameters the controller rejects with a
        ``ValueError`` (invalid or unknown parameter: a bad argument, not a failed trial).
        Other construction errors do not raise: they are kept in ``build_error`` and every
        trial of the controller is recorded as failed with that reason.
    """
    import controllers

    from .rows import row_label

    params = dict(params or {})
    try:
        controllers.resolve(name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        json.dumps(params)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"parameters of {name} are not JSON-able: {exc}") from None
    if label is None:
        label = row_label(name)
    phash_given = params_hash(params)
    try:
        ctrl = get_controller(name, params, phash_given, dt)
    except RuntimeError as exc:
        msg = str(exc)
        if msg.startswith("ValueError: "):
            _CONTROLLERS.pop((name, phash_given, float(dt)), None)
            raise UsageError(f"{name}: {msg[len('ValueError: '):]}") from None
        return ControllerSpec(name=name, params=params, label=label, used=params,
                              hash=phash_given, build_error=msg)
    used = params
    if callable(getattr(ctrl, "get_params", None)):
        try:
            used = jsonable(ctrl.get_params())
            json.dumps(used)
        except Exception as exc:  # noqa: BLE001
            raise UsageError(f"{name}: get_params() is not JSON-able: {exc}") from None
    phash = params_hash(used)
    # Register the instance under its identity hash too, so a serial run reuses it.
    _CONTROLLERS.setdefault((name, phash, float(dt)), ctrl)
    period_steps = getattr(ctrl, "period_steps", None)
    return ControllerSpec(name=name, params=params, label=label, used=used, hash=phash,
                          period_steps=int(period_steps) if period_steps is not None else None,
                          build=_build_info(ctrl))


def _build_info(ctrl) -> dict | None:
    """The controller's ``build_info`` (how it was built: compile mode, why, build time) as
    JSON, or None."""
    info = getattr(ctrl, "build_info", None)
    return jsonable(dict(info)) if isinstance(info, dict) else None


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


def run_trial(task: dict) -> dict:
    """Run one (controller, trial) task; never raises.

    Parameters
    ----------
    task : dict
        ``name, params, hash, used, scenario, overrides, fingerprint, version, seed, index,
        git`` (:func:`make_task`).

    Returns
    -------
    dict
        The JSON-able record appended to ``trials.jsonl``: the key fields, ``status``
        (``"ok"`` or ``"failed: reason"``), ``metrics`` (:func:`usvopt.metrics.evaluate`; NaN
        as null), telemetry summary (mean and max of each key the controller reported, e.g.
        solver iterations), the control period, steps run, wall time and the worker's CPU;
        ``build`` (the controller's ``build_info`` without its time: for the MPC rows whether
        the solver ran compiled or in the VM, and why) and ``build_s``: the time [s] this call
        spent building the controller, nonzero on the trial that built it in this process (a
        worker's first trial of it, a first build may compile for minutes), 0 on the others;
        ``wall_s`` excludes it.
    """
    from usvopt.simulate import simulate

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
        fresh = (task["name"], task["hash"], float(sc.dt)) not in _CONTROLLERS
        tb = time.perf_counter()
        try:
            ctrl = get_controller(task["name"], task["params"], task["hash"], sc.dt)
        except RuntimeError as exc:
            status = f"failed: construction raised {exc}"
        else:
            if fresh:
                build_s = time.perf_counter() - tb
            extra["build_s"] = round(build_s, 4)
            info = _build_info(ctrl)
            if info is not None:
                info.pop("build_s", None)  # the main process's; this worker's is build_s
                extra["build"] = info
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
    except Exception as exc:  # noqa: BLE001 - a task never takes a worker down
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
        executor: str | None = None, progress: bool | None = None, git: str | None = None
        ) -> RunOutcome:
    """Run every missing trial of ``specs`` x ``plan`` and append it to ``trials.jsonl``.

    Parameters
    ----------
    specs : iterable of ControllerSpec
        Controllers (from :func:`prepare`); specs with equal keys run once.
    plan : RunPlan
    out_dir : path
        Holds ``trials.jsonl`` (created if missing, appended to otherwise).
    jobs : int
        Worker processes; 1 runs in this process.
    executor : str, optional
        A Dask scheduler address (``tcp://host:8786``); ``jobs`` is then ignored.
    progress : bool, optional
        Progress bar on stderr; by default when stderr is a terminal.
    git : str, optional
        Code revision written into each new record.

    Returns
    -------
    RunOutcome
        The records of the plan (old and new), counts, and what is still missing.

    Raises
    ------
    UsageError
        The Dask scheduler cannot be reached.
    """
    t_start = time.perf_counter()
    specs = list(specs)
    out_dir = Path(out_dir)
    path = out_dir / TRIALS_FILE
    sc = plan.scenario()
    fp = sc.fingerprint()
    existing = load_records(path, repair=True)

    unique: dict[tuple, ControllerSpec] = {}
    for s in specs:
        unique.setdefault(s.key, s)
    outcome = RunOutcome()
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
    bar = Progress(totals, done, enabled=progress and bool(todo))

    tasks = [(make_task(s, plan, i, git=git), s) for s, i in todo]

    client = None
    pool = None
    pending: dict = {}
    try:
        with open(path, "a", encoding="utf-8") as fh:
            def finish(rec: dict, s: ControllerSpec) -> None:
                fh.write(json.dumps(rec, sort_keys=True) + "\n")
                fh.flush()
                rec["metrics"] = restore(rec["metrics"])
                outcome.records[(s.key, int(rec["index"]))] = rec
                outcome.new += 1
                bar.update(s.label)

            if executor is None and jobs <= 1:
                for task, s in tasks:
                    finish(run_trial(task), s)
            else:
                if executor is not None:
                    client, pool = _dask_executor(executor)
                else:
                    pool = cf.ProcessPoolExecutor(
                        max_workers=min(jobs, max(1, len(tasks))),
                        mp_context=multiprocessing.get_context("spawn"),
                    )
                pending = {pool.submit(run_trial, task): s for task, s in tasks}
                for fut in cf.as_completed(pending):
                    s = pending[fut]
                    try:
                        rec = fut.result()
                    except Exception as exc:  # noqa: BLE001 - a worker died; retry on rerun
                        msg = f"{s.label}: task lost ({type(exc).__name__}: {exc})".splitlines()[0]
                        if msg not in outcome.errors:
                            outcome.errors.append(msg)
                        continue
                    finish(rec, s)
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        if isinstance(pool, cf.ProcessPoolExecutor):
            pool.shutdown(wait=not outcome.interrupted, cancel_futures=True)
        elif pool is not None:
            pool.shutdown(wait=not outcome.interrupted)
        if client is not None:
            client.close()
        bar.close()
    outcome.missing = len(unique) * plan.trials - len(outcome.records)
    outcome.wall_s = time.perf_counter() - t_start
    return outcome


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
