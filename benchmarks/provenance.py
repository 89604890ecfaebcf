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
import json
import re
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Iterable

__all__ = ["ROOT", "git_state", "git_label", "package_versions", "machine", "command_line",
           "collect", "COMMITTED_DATA", "written_by", "overwrite_refusal", "unwritable"]

#: The project root (the directory holding ``pyproject.toml``).
ROOT = Path(__file__).resolve().parents[1]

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


# ---------------------------------------------------------------------- overwrite guards
#: The committed defaults (tuned gains, fitted GP models, the RL policy): a command writes
#: over a file here only when asked to with ``--force``, whoever wrote it.
COMMITTED_DATA = ROOT / "controllers" / "data"


def _commands(obj: Any, depth: int = 0) -> Iterable[str]:
    """The strings under the provenance keys of a JSON document (command lines, module names)."""
    if depth > 3 or not isinstance(obj, dict):
        return
    for key in ("command", "benchmark", "source"):
        if isinstance(obj.get(key), str):
            yield obj[key]
    for key in ("provenance", "meta", "run"):
        yield from _commands(obj.get(key), depth + 1)


def _document(path: Path) -> Any:
    """The JSON a file carries: a .json file's content, or an .npz's ``meta`` array."""
    try:
        if path.suffix == ".json":
            return json.loads(path.read_text())
        if path.suffix == ".npz":
            import numpy as np

            with np.load(path, allow_pickle=False) as z:
                return json.loads(str(z["meta"])) if "meta" in z.files else None
    except Exception:  # noqa: BLE001 - an unreadable file carries no marker
        return None
    return None


def written_by(path: Path | str, tool: str, *, marker: Path | str | None = None) -> bool:
    """Whether ``path`` carries the provenance marker of command ``tool`` (e.g. ``"train_rl"``).

    The marker is the command line a command records in what it writes (``command``,
    ``benchmark`` or ``source`` at the top of a JSON file or of an .npz's ``meta``, or under
    its ``provenance``), naming the module ``benchmarks[.<package>].<tool>``; a file without
    one of its own (a csv, a png) is judged by ``marker``, the config.json written beside it.
    A file under :data:`COMMITTED_DATA` is never the command's.
    """
    path = Path(path)
    try:
        path.resolve().relative_to(COMMITTED_DATA)
        return False
    except ValueError:
        pass
    pattern = re.compile(rf"\bbenchmarks(?:\.\w+)*\.{re.escape(tool)}\b")
    source = Path(marker) if marker is not None and path.suffix not in (".json", ".npz") else path
    return any(pattern.search(c) for c in _commands(_document(source)))


def overwrite_refusal(paths: Iterable[Path | str], tool: str, *, force: bool,
                      ours: Callable[[Path], bool] | None = None) -> str | None:
    """Why command ``tool`` may not write ``paths`` (one line, for its error message), or None.

    A command writes over an existing file only if it wrote it itself (:func:`written_by`, or
    ``ours``) or it was given ``--force``; files under :data:`COMMITTED_DATA` always need
    ``--force``.
    """
    if force:
        return None
    ours = ours or (lambda f: written_by(f, tool))
    for f in map(Path, paths):
        if not f.exists():
            continue
        if f.is_dir():
            return f"{f} is a folder; give a file path"
        try:
            f.resolve().relative_to(COMMITTED_DATA)
            return f"{f} is a committed default (controllers/data); pass --force to overwrite it"
        except ValueError:
            pass
        if not ours(f):
            return f"{f} exists and was not written by {tool}; pass --force to overwrite it"
    return None


def unwritable(path: Path | str, *, folder: bool = False) -> str | None:
    """Why ``path`` (a file, or a folder when ``folder``) cannot be written, or None.

    Checked before any work: the nearest existing ancestor must be a folder in which a file can
    be created (probed with a temporary file, so it also holds for root and read-only mounts).
    """
    path = Path(path)
    target = path if folder else path.parent
    if not folder and path.is_dir():
        return f"{path} is a folder, not a file"
    probe = target
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        return f"cannot write {path}: {probe} is not a folder"
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        return f"cannot write {path}: {probe} is not writable ({exc.strerror or exc})"
    return None
