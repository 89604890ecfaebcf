"""Supervised trial workers: a crash, exit or hang of one trial is that trial's failed record.

:class:`TrialPool` runs tasks of :func:`benchmarks.harness.runner.run_trial` in child
processes that the parent watches one task at a time, for any number of jobs (``jobs=1`` too:
the main process never runs a controller's ``step``). The same pool contains the trials of a
Dask run: each Dask task hands its trial to a one-worker pool of the Dask worker thread it runs
on (:func:`benchmarks.harness.runner.run_trial_contained`), so the semantics below hold there
too.

* a worker that dies (segfault, ``os.abort``, ``os._exit``) fails the one trial it held,
  ``failed: worker died (signal N)``; it is replaced and the other tasks go on;
* a trial that runs longer than the time limit (from the worker's "started" message, sent once
  the controller is built, to its record) is ``failed: timeout after N s``: the parent kills the
  worker (SIGKILL) and starts another;
* exceptions inside the trial, ``SystemExit`` and ``KeyboardInterrupt`` included, are caught by
  ``run_trial`` itself (a failed record, the worker lives on);
* workers ignore SIGINT, so a Ctrl-C in the terminal stops the parent only, which kills them
  (no worker records a trial as "failed: KeyboardInterrupt" because the user pressed Ctrl-C);
* workers die with the parent: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` on Linux (tied to the
  thread that started the worker: a Dask worker thread that ends takes its worker with it),
  and everywhere a thread that exits the worker once its parent pid changes.

Workers are plain ``subprocess`` children (a fresh interpreter with the parent's ``sys.path``
and working directory, talking over a socket pair), not ``multiprocessing`` processes: a Dask
worker is a daemonic ``multiprocessing`` process, and those may not start ``multiprocessing``
children.

benchmarks/README.md ("Failures, time limit, lock") states these semantics for users.
"""

from __future__ import annotations

import json
import multiprocessing
import multiprocessing.connection
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from typing import Callable

__all__ = ["DEFAULT_TRIAL_TIMEOUT", "MAX_TRIAL_TIMEOUT", "TrialPool", "WorkersCannotStart",
           "death_status"]

#: Default per-trial time limit [s]: far above the slowest committed trial (gpmpc, full
#: course, in results/table5/trials.jsonl's wall_s), so it only ever stops a hang.
DEFAULT_TRIAL_TIMEOUT = 1800.0

#: Largest accepted ``--trial-timeout`` [s] (one day).
MAX_TRIAL_TIMEOUT = 86400.0

#: Consecutive worker deaths before any trial started after which the pool gives up (the
#: workers cannot even start: a broken environment, not a bad trial).
_MAX_START_FAILURES = 3


def death_status(exitcode: int | None) -> str:
    """The status of a trial whose worker died with ``exitcode`` (negative: a signal)."""
    if exitcode is not None and exitcode < 0:
        return f"failed: worker died (signal {-exitcode})"
    return f"failed: worker died (exit status {exitcode})"


def _die_with_parent(parent_pid: int) -> None:
    """Make this worker end when its parent does, however the parent ends."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)   # 1 = PR_SET_PDEATHSIG
        except Exception:  # noqa: BLE001 - the polling thread below still applies
            pass
    if os.getppid() != parent_pid:   # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="usvopt-parent-watch", daemon=True).start()


class WorkersCannotStart(RuntimeError):
    """Workers keep dying before any trial starts: a broken environment, not a bad trial (the
    tasks not yet run stay unrun, and are not recorded)."""


def _worker_main(conn, parent_pid: int) -> None:
    """A worker: receive the trial function, then run tasks from ``conn`` through
    ``run_trial(task, on_start=)`` until ``None``; report ``start`` then ``done``."""
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        run_trial = conn.recv()
    except (EOFError, OSError):
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        tid, task = msg
        rec = run_trial(task, on_start=lambda: conn.send(("start", tid)))
        conn.send(("done", tid, rec))


def _child_entry() -> None:
    """The worker interpreter's entry (``python -c`` :data:`_BOOT`): argv is the parent's
    ``sys.path`` (JSON, already in place), the socket's file descriptor and the parent's pid."""
    conn = multiprocessing.connection.Connection(int(sys.argv[2]))
    _worker_main(conn, int(sys.argv[3]))


#: The worker interpreter's program (``python -c``): the parent's ``sys.path`` first, so the
#: child imports the code the parent runs (a worktree, a test's plug-ins), then this module by
#: its import name.
_BOOT = ("import json, sys; sys.path[:] = json.loads(sys.argv[1]); "
         f"import {__name__} as m; m._child_entry()")


def _pidfd(pid: int) -> int | None:
    """A file descriptor that becomes readable when ``pid`` exits (Linux), else None."""
    try:
        return os.pidfd_open(pid)
    except (AttributeError, OSError):
        return None


class _Worker:
    __slots__ = ("proc", "conn", "sentinel", "tid", "task", "deadline")

    def __init__(self, run_trial: Callable):
        parent, child = multiprocessing.Pipe(duplex=True)   # a socket pair
        fd = child.fileno()
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _BOOT, json.dumps(sys.path), str(fd), str(os.getpid())],
            pass_fds=(fd,), stdin=subprocess.DEVNULL)
        child.close()
        self.conn = parent
        self.sentinel = _pidfd(self.proc.pid)
        self.tid = self.task = None
        self.deadline = None
        try:
            # Pickled by reference (a module-level function): the child imports it.
            parent.send(run_trial)
        except OSError:   # died at once: seen as a death before its first trial
            pass

    def alive(self) -> bool:
        return self.proc.poll() is None

    @property
    def exitcode(self) -> int | None:
        """The worker's exit status (negative: the signal that ended it), None while alive."""
        return self.proc.poll()

    def kill(self) -> None:
        if self.alive():
            self.proc.kill()
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            pass
        self.conn.close()
        if self.sentinel is not None:
            os.close(self.sentinel)
            self.sentinel = None


class TrialPool:
    """Up to ``jobs`` supervised worker processes running one task each at a time.

    Parameters
    ----------
    jobs : int
        Worker processes (>= 1).
    timeout : float
        Per-trial time limit [s] (see the module docstring).
    run_trial : callable
        ``run_trial(task, on_start=callback) -> record``, run in the workers.
    """

    def __init__(self, jobs: int, timeout: float = DEFAULT_TRIAL_TIMEOUT, *,
                 run_trial: Callable):
        # The trial function is handed in (a module-level function, pickled by reference for
        # the workers), so this module does not import the runner that uses it.
        self.run_trial = run_trial
        self.jobs = max(1, int(jobs))
        self.timeout = float(timeout)
        self._workers: list[_Worker] = []

    def start(self) -> None:
        """Start the workers (raises OSError if processes cannot be created)."""
        while len(self._workers) < self.jobs:
            self._workers.append(_Worker(self.run_trial))

    def run(self, tasks: list[tuple[object, dict]], on_record: Callable[[object, dict], None],
            on_lost: Callable[[object, str], None]) -> None:
        """Run ``tasks`` (``(id, task)`` pairs) to the end.

        ``on_record(id, record)`` receives each trial's record; ``on_lost(id, status)`` each
        trial whose worker died during the trial or that ran out of time, with its
        ``failed: ...`` status. A worker that dies before its trial starts is replaced and the
        task given to the next worker.

        Raises
        ------
        WorkersCannotStart
            Workers keep dying before any trial starts (the tasks not yet run stay unrun).
        """
        self.start()
        queue = deque(tasks)
        start_failures = 0
        while True:
            for w in self._workers:
                if w.tid is None and queue:
                    tid, task = queue.popleft()
                    w.tid, w.task, w.deadline = tid, task, None
                    try:
                        w.conn.send((tid, task))
                    except OSError:   # died idle: its sentinel is ready, the task requeued
                        pass
            busy = [w for w in self._workers if w.tid is not None]
            if not busy:
                return
            now = time.monotonic()
            deadlines = [w.deadline for w in busy if w.deadline is not None]
            wait_s = max(0.0, min(deadlines) - now) if deadlines else None
            sentinels = [w.sentinel for w in busy if w.sentinel is not None]
            if len(sentinels) < len(busy):   # no pidfd: poll for deaths the socket misses
                wait_s = 1.0 if wait_s is None else min(wait_s, 1.0)
            ready = set(multiprocessing.connection.wait(
                [w.conn for w in busy] + sentinels, timeout=wait_s))
            for w in busy:
                dead = False
                if w.conn in ready or w.sentinel in ready or not w.alive():
                    try:
                        while w.conn.poll():
                            msg = w.conn.recv()
                            if msg[0] == "start":
                                w.deadline = time.monotonic() + self.timeout
                                start_failures = 0
                            else:
                                w.tid = w.task = w.deadline = None
                                on_record(msg[1], msg[2])
                    except (EOFError, OSError):
                        dead = True
                    dead = dead or not w.alive()
                if dead:
                    try:
                        w.proc.wait(5.0)
                    except subprocess.TimeoutExpired:   # a closed socket, still running
                        pass
                    if w.tid is not None and w.deadline is None:
                        # Died before its trial started (the worker could not start, or
                        # was killed from outside): not the trial's failure, run it again.
                        start_failures += 1
                        queue.appendleft((w.tid, w.task))
                    elif w.tid is not None:
                        on_lost(w.tid, death_status(w.exitcode))
                    self._replace(w, start_failures, respawn=bool(queue))
                elif w.tid is not None and w.deadline is not None and time.monotonic() >= w.deadline:
                    tid = w.tid
                    w.tid = None
                    on_lost(tid, f"failed: timeout after {self.timeout:g} s")
                    self._replace(w, 0, respawn=bool(queue))

    def _replace(self, w: _Worker, start_failures: int, *, respawn: bool) -> None:
        """Kill ``w``; start a new worker in its place if tasks are still queued."""
        w.kill()
        i = self._workers.index(w)
        if start_failures >= _MAX_START_FAILURES:
            del self._workers[i]
            raise WorkersCannotStart(f"{start_failures} trial workers in a row died before "
                                     f"their trial started (last: {death_status(w.exitcode)})")
        if respawn:
            self._workers[i] = _Worker(self.run_trial)
        else:
            del self._workers[i]

    def close(self, *, kill: bool = False) -> None:
        """Stop the workers: ask them to exit (or kill them at once with ``kill``)."""
        for w in self._workers:
            if not kill:
                try:
                    w.conn.send(None)
                except (OSError, ValueError):
                    pass
        for w in self._workers:
            if not kill:
                try:
                    w.proc.wait(10.0)
                except subprocess.TimeoutExpired:
                    pass
            w.kill()
        self._workers.clear()
