"""The identity and storage of trial records: ``trials.jsonl`` (resumable) and ``config.json``.

A trial's key is ``(controller, params hash, scenario id, scenario fingerprint, seed, index)``
(:func:`record_key`, :func:`trial_key`); :func:`load_records` reads a run's ``trials.jsonl`` so
the runner runs only the keys that are missing.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import provenance

if TYPE_CHECKING:
    from .runner import ControllerSpec, RunPlan

__all__ = ["TRIALS_FILE", "HASH_LEN", "canonical_json", "params_hash", "record_key", "trial_key",
           "restore", "load_records", "make_config"]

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


def load_records(path: Path | str, *, repair: bool = False) -> dict[tuple, dict]:
    """Read ``trials.jsonl``: ``record key -> record`` (first occurrence wins).

    Lines that do not parse (a run killed mid-write) are skipped. With ``repair``, an
    unterminated last line is cut off the file, so that appending continues on a clean line.
    """
    path = Path(path)
    out: dict[tuple, dict] = {}
    if not path.exists():
        return out
    data = path.read_bytes()
    if repair and data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)
        data = data[:cut]
    for line in data.decode("utf-8", errors="replace").splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rec = json.loads(line)
            key = record_key(rec)
        except (ValueError, KeyError, TypeError):
            continue
        rec["metrics"] = restore(rec.get("metrics") or {})
        out.setdefault(key, rec)
    return out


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
