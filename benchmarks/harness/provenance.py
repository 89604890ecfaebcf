"""Where a benchmark number came from: code revision, package versions, machine, command line.

Every benchmark writes :func:`collect` into its ``config.json`` and a short form into the
footer of its tables, so a number in ``results/`` can be traced to the code and the machine
that produced it.
"""

from __future__ import annotations

import os
import platform
import shlex
import subprocess
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["ROOT", "git_state", "git_label", "package_versions", "machine", "command_line",
           "collect"]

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

    ``dirty`` is True when tracked files differ from the revision (``modified`` lists them).
    Untracked files are ignored, because benchmark outputs written into ``results/`` are
    untracked until committed and would otherwise mark every run dirty. Values are None outside
    a git checkout.
    """
    rev = _git("rev-parse", "HEAD")
    if rev is None:
        return {"revision": None, "branch": None, "dirty": None, "modified": []}
    branch = _git("rev-parse", "--abbrev-ref", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") or ""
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


def package_versions() -> dict[str, str | None]:
    """Versions of Python, usvopt and the numerical packages (None when not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version(), "usvopt": _project_version()}
    for name in _PACKAGES:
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


def command_line(module: str, argv: list[str] | None) -> str:
    """The command that reproduces this run, e.g. ``python -m benchmarks.table5 --quick``."""
    args = sys.argv[1:] if argv is None else list(argv)
    return shlex.join(["python", "-m", module, *args])


def collect(module: str, argv: list[str] | None) -> dict:
    """Everything above, as one JSON-able dict for ``config.json``."""
    return {
        "command": command_line(module, argv),
        "git": git_state(),
        "packages": package_versions(),
        "machine": machine(),
    }
