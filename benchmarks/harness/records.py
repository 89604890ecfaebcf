"""The identity and storage of trial records: ``trials.jsonl`` (resumable) and ``config.json``.

A trial's key is ``(controller, params hash, scenario id, scenario fingerprint, seed, index)``
(:func:`record_key`, :func:`trial_key`); :func:`load_records` reads a run's ``trials.jsonl`` so
the runner runs only the keys that are missing.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import time
import warnings
from pathlib import Path
from typing import Any

from . import provenance

# ControllerSpec and RunPlan (benchmarks.harness.runner) appear in annotations only, as
# strings: importing them would make this module and the runner import each other.

__all__ = ["TRIALS_FILE", "LOCK_FILE", "HASH_LEN", "REQUIRED_METRICS", "RecordWarning", "canonical_json",
           "params_hash", "record_key", "trial_key", "restore", "validate_record", "read_records",
           "load_records", "append_record", "make_config", "write_started_config", "OutDirLock",
           "OutDirBusy"]

def canonical_json(obj: Any) -> str:
    """Key-sorted, whitespace-free JSON: equal dicts give equal strings."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def params_hash(params: dict) -> str:
    """First 16 hex digits of the sha256 of the canonical JSON of ``params``."""
    return hashlib.sha256(canonical_json(params).encode()).hexdigest()[:HASH_LEN]


def record_key(rec: dict) -> tuple:
    """The identity of a record in ``trials.jsonl``."""
    return (rec["controller"], rec["params_hash"], rec["scenario"], rec["fingerprint"],
            int(rec["seed"]), int(rec["index"]))


def trial_key(spec: ControllerSpec, plan: RunPlan, fingerprint: str, index: int) -> tuple:
    """The identity of trial ``index`` of ``spec`` under ``plan``."""
    return (spec.name, spec.hash, plan.scenario_id, fingerprint, int(plan.seed), int(index))


def restore(obj: Any) -> Any:
    """Inverse of :func:`jsonable` for metrics: null back to NaN."""
    if isinstance(obj, dict):
        return {k: (float("nan") if v is None else v) for k, v in obj.items()}
    return obj


class RecordWarning(UserWarning):
    """A line of ``trials.jsonl`` that is not a valid record (ignored)."""


#: The key fields of a record and their types (:func:`record_key`).
_KEY_FIELDS = (("controller", str), ("params_hash", str), ("scenario", str),
               ("fingerprint", str), ("seed", int), ("index", int))


#: The metrics every ``ok`` record holds: those the tables are made of, present in every
#: record written since the harness exists (newer metrics may be missing from older records,
#: so they are not required: the tables read them as NaN).
REQUIRED_METRICS = ("e_rms", "e_max", "ts", "settled", "dmin", "violation", "j_ch", "j_tau",
                    "compute_ms_mean", "compute_ms_p95", "compute_ms_max")


def validate_record(rec: Any) -> str | None:
    """Why ``rec`` is not a valid record of ``trials.jsonl``, or None if it is.

    The schema: a JSON object with the key fields (``controller``, ``params_hash``,
    ``scenario``, ``fingerprint``: strings; ``seed``, ``index``: non-negative integers), a
    string ``status`` (``"ok"`` or ``"failed: reason"``) and a ``metrics`` object whose values
    are numbers or null; an ``ok`` record's metrics hold every name of
    :data:`REQUIRED_METRICS`. Other fields (telemetry, timing, provenance, metrics added to
    ``usvopt.metrics`` since a run) are free.
    """
    if not isinstance(rec, dict):
        return "not a JSON object"
    for key, typ in _KEY_FIELDS:
        v = rec.get(key)
        if isinstance(v, bool) or not isinstance(v, typ):
            return f"key field {key!r} missing or not a {typ.__name__}"
        if typ is int and v < 0:
            return f"key field {key!r} is negative"
    status = rec.get("status")
    if not isinstance(status, str) or not (status == "ok" or status.startswith("failed")):
        return "no status ('ok' or 'failed: ...')"
    metrics = rec.get("metrics")
    if not isinstance(metrics, dict):
        return "no metrics object"
    for k, v in metrics.items():
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            return f"metric {k!r} is not a number or null"
    if status == "ok":
        missing = [k for k in REQUIRED_METRICS if k not in metrics]
        if missing:
            return f"ok record without metric {missing[0]!r}"
    return None


def read_records(path: Path | str, *, repair: bool = False) -> tuple[dict[tuple, dict], list[str]]:
    """Read ``trials.jsonl``: ``(record key -> record, problems)``.

    Every line is parsed and checked with :func:`validate_record`; the first *valid* record of
    a key wins, so a damaged or partial line never replaces a good one (and a key whose only
    line is invalid is missing: it runs again). A failed trial's record is a valid record: it
    is kept, not rerun. ``problems`` says which lines were ignored and why.

    With ``repair``, the end of the file is made ready for appending: a complete last line
    without its newline (it parses and validates) keeps its record and gets the newline; an
    unterminated last line that does not (a run killed mid-write) is cut off.
    """
    path = Path(path)
    out: dict[tuple, dict] = {}
    problems: list[str] = []
    if not path.exists():
        return out, problems
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        tail = data[cut:]
        try:
            complete = validate_record(json.loads(tail.decode("utf-8"))) is None
        except ValueError:
            complete = False
        if complete:
            data += b"\n"
        else:
            data = data[:cut]
        if repair:
            if complete:
                _append_bytes(path, b"\n")
            else:
                with open(path, "r+b") as fh:
                    fh.truncate(cut)
    for n, raw in enumerate(data.split(b"\n"), start=1):
        line = raw.strip()
        if not line:
            continue
        try:
            rec = json.loads(line.decode("utf-8"))
        except (ValueError, UnicodeDecodeError):
            problems.append(f"{path.name} line {n}: not JSON, ignored")
            continue
        why = validate_record(rec)
        if why is not None:
            problems.append(f"{path.name} line {n}: {why}, ignored")
            continue
        rec["metrics"] = restore(rec["metrics"])
        out.setdefault(record_key(rec), rec)
    return out, problems


def load_records(path: Path | str, *, repair: bool = False) -> dict[tuple, dict]:
    """:func:`read_records` without the problems; each ignored line is a :class:`RecordWarning`."""
    out, problems = read_records(path, repair=repair)
    for p in problems:
        warnings.warn(p, RecordWarning, stacklevel=2)
    return out


def _append_bytes(path: Path, data: bytes) -> None:
    # One write(2) with O_APPEND: the bytes land at the end of the file as one piece, so a
    # concurrent reader or a kill never sees half of a line followed by another line.
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        n = os.write(fd, data)
        if n != len(data):
            raise OSError(f"short write to {path} ({n} of {len(data)} bytes)")
    finally:
        os.close(fd)


def append_record(path: Path | str, rec: dict) -> None:
    """Append ``rec`` to ``trials.jsonl`` as one line, atomically (one ``O_APPEND`` write).

    Raises
    ------
    ValueError
        ``rec`` does not validate (:func:`validate_record`): it is not written.
    """
    why = validate_record(rec)
    if why is not None:
        raise ValueError(f"refusing to write an invalid record: {why}")
    _append_bytes(Path(path), (json.dumps(rec, sort_keys=True) + "\n").encode("utf-8"))


# ---------------------------------------------------------------------- the out-dir lock
LOCK_FILE = ".lock"


class OutDirBusy(RuntimeError):
    """Another run holds the lock of the output directory."""


class OutDirLock:
    """An exclusive ``fcntl.flock`` on ``<out>/.lock``, held for the whole run.

    The lock file holds the holder's pid. The kernel releases the lock when the holder's
    process ends, however it ends (SIGKILL included), so a stale lock file never blocks.

    Raises
    ------
    OutDirBusy
        On entry, when another process holds the lock (its pid in the message).
    """

    def __init__(self, out: Path | str):
        self.path = Path(out) / LOCK_FILE
        self._fd: int | None = None

    def __enter__(self) -> "OutDirLock":
        if self._fd is None:
            self.acquire()
        return self

    def acquire(self) -> "OutDirLock":
        """Take the lock (see the class docstring); raises OutDirBusy."""
        import fcntl

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                os.close(fd)
                raise OutDirBusy(f"cannot lock output directory {str(self.path.parent)!r}: "
                                 f"{exc.strerror or exc}") from None
            try:
                holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise OutDirBusy(f"output directory {str(self.path.parent)!r} is in use by another "
                             f"run (pid {holder}; lock {self.path})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)   # releases the flock
            self._fd = None


TRIALS_FILE = "trials.jsonl"


#: Hex digits of a parameters hash.
HASH_LEN = 16


def make_config(module: str, argv, plan: RunPlan, sc, specs: list[ControllerSpec], *, jobs: int,
                executor: str | None, quick: bool, extra: dict | None = None) -> dict:
    """The config.json of a run (before it starts)."""
    cfg = {
        "benchmark": module,
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "seed": plan.seed,
        "trials": plan.trials,
        "quick": quick,
        "jobs": jobs,
        "executor": executor,
        "scenario": {"id": sc.id, "version": sc.version, "fingerprint": sc.fingerprint(),
                     "overrides": plan.overrides, "d_safe": sc.d_safe, "dt": sc.dt,
                     "duration": sc.duration, "definition": sc.to_dict()},
        "controllers": [{"name": s.name, "label": s.label, "params_given": s.params,
                         "params": s.used, "params_hash": s.hash, "period_steps": s.period_steps,
                         "control_period_s": s.period_steps * sc.dt if s.period_steps else None,
                         "build_error": s.build_error,
                         # How the main process built it (compile mode, why, build time [s]).
                         "build": s.build} for s in specs],
        "provenance": provenance.collect(module, argv),
    }
    if extra:
        cfg.update(extra)
    return cfg


def write_started_config(out: Path | str, cfg: dict, outcome) -> None:
    """Write ``config.json`` once the run has started (the runner's ``on_start``).

    Records the worker processes actually started (``workers``; 0 on Dask or when every trial
    was already done) and writes atomically (:func:`provenance.write_json`).
    """
    cfg["workers"] = int(outcome.workers)
    provenance.write_json(Path(out) / "config.json", cfg)
