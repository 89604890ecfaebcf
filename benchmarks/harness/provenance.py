"""Where a benchmark number came from: code revision, package versions, machine, load, command.

The one provenance module of the benchmarks: every command writes :func:`collect` (at its
start, completed by :func:`finish` at its end) into its ``config.json`` with :func:`write_json`,
and the tables carry a short form in their footer, so a number in ``results/`` can be traced to
the code and the machine that produced it. What the machine was doing is recorded as measured
facts (CPU model and counts, the load average at start and end), never as a canned remark.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shlex
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ROOT", "git_state", "git_label", "git_revision", "package_versions", "machine",
           "usable_cores", "load_average", "command_line", "collect", "finish", "jsonable",
           "write_json"]

#: The project root (the directory holding ``pyproject.toml``).
ROOT = Path(__file__).resolve().parents[2]

_PACKAGES = ("numpy", "scipy", "casadi", "matplotlib", "scikit-learn", "dask", "distributed")


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def git_state() -> dict:
    """The code revision: ``{"revision", "branch", "dirty", "modified"}``.

    ``dirty`` is True when tracked files outside ``results/`` differ from the revision
    (``modified`` lists them). Untracked files and ``results/`` are ignored: they hold the
    outputs of runs (a resumed run appends to its committed ``trials.jsonl``, a figure run
    rewrites its sidecars), not the code that produced them. Values are None outside a git
    checkout.
    """
    rev = _git("rev-parse", "HEAD")
    if rev is None:
        return {"revision": None, "branch": None, "dirty": None, "modified": []}
    branch = _git("rev-parse", "--abbrev-ref", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".",
                  ":(exclude)results") or ""
    modified = [line[3:] for line in status.splitlines() if line.strip()]
    return {"revision": rev.strip(), "branch": (branch or "").strip() or None,
            "dirty": bool(modified), "modified": modified}


def git_label(state: dict | None = None) -> str:
    """Short form for tables and per-trial records: ``abc1234`` or ``abc1234-dirty``."""
    state = git_state() if state is None else state
    rev = state.get("revision")
    if not rev:
        return "unknown"
    return rev[:10] + ("-dirty" if state.get("dirty") else "")


def git_revision(state: dict | None = None) -> str:
    """Long form for configs: the full revision, ``-dirty`` appended ("unknown" outside git)."""
    state = git_state() if state is None else state
    rev = state.get("revision")
    if not rev:
        return "unknown"
    return rev + ("-dirty" if state.get("dirty") else "")


def _project_version() -> str | None:
    try:
        return metadata.version("usvopt")
    except metadata.PackageNotFoundError:
        pass
    try:  # run from a source tree without installing: read pyproject.toml
        import tomllib

        with open(ROOT / "pyproject.toml", "rb") as fh:
            return tomllib.load(fh)["project"]["version"]
    except (OSError, KeyError, ValueError):
        return None


def package_versions(extra: tuple[str, ...] = ()) -> dict[str, str | None]:
    """Versions of Python, usvopt, the numerical packages and ``extra`` distributions (None
    when not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version(), "usvopt": _project_version()}
    for name in (*_PACKAGES, *extra):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def usable_cores() -> int:
    """CPUs this process may run on (the affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def machine() -> dict:
    """CPU model, core counts, Python and OS of this machine."""
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "usable_cores": usable_cores(),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "os": platform.platform(),
    }


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages [runnable processes] (None where the OS has none)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def command_line(module: str, argv: list[str] | None) -> str:
    """The command that reproduces this run, e.g. ``python -m benchmarks.table5 --quick``."""
    args = sys.argv[1:] if argv is None else list(argv)
    return shlex.join(["python", "-m", module, *args])


def collect(module: str, argv: list[str] | None, *, packages: tuple[str, ...] = ()) -> dict:
    """Everything above, as one JSON-able dict for ``config.json``, taken at a command's start.

    Parameters
    ----------
    module : str
        The command's module, e.g. ``"benchmarks.table5"``.
    argv : list of str or None
        Its arguments (None: ``sys.argv[1:]``).
    packages : tuple of str
        Distributions to record besides the numerical stack (e.g. ``("do-mpc",)``).

    Returns
    -------
    dict
        ``command``, ``git`` (:func:`git_state`), ``git_revision`` (:func:`git_revision`),
        ``packages``, ``machine`` and ``load`` (``{"start": load_average()}``; :func:`finish`
        adds ``"end"``).
    """
    git = git_state()
    return {
        "command": command_line(module, argv),
        "git": git,
        "git_revision": git_revision(git),
        "packages": package_versions(packages),
        "machine": machine(),
        "load": {"start": load_average()},
    }


def finish(info: dict) -> dict:
    """Record the load average at the end of the run into ``info`` (from :func:`collect`)."""
    info.setdefault("load", {})["end"] = load_average()
    return info


def jsonable(obj: Any) -> Any:
    """NumPy scalars/arrays and tuples to plain JSON; non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def write_json(path: Path | str, obj: Any) -> None:
    """Write ``obj`` as indented JSON (:func:`jsonable`: NaN and infinities as null; any other
    object by its ``str``)."""
    text = json.dumps(jsonable(obj), indent=2, sort_keys=False, default=str) + "\n"
    # Atomic: a temporary file beside the target, then os.replace, so a reader (or a kill
    # mid-write) sees the old file or the new one, never half of one.
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
