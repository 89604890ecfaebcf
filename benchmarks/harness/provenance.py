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
import re
import tempfile
from typing import Any, Callable, Iterable

import numpy as np

__all__ = ["ROOT", "git_state", "git_label", "git_revision", "package_versions", "machine",
           "usable_cores", "load_average", "command_line", "collect", "finish", "jsonable",
           "write_json", "COMMITTED_DATA", "written_by", "overwrite_refusal", "unwritable"]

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
