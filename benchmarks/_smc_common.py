"""Provenance helpers shared by the SMC benchmarks (tuning, predefined time, figures).

Every results folder gets a ``config.json`` with the command line, seeds, package versions and
git revision, so each number in it can be reproduced.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

__all__ = ["run_info", "write_json", "git_revision"]


def git_revision() -> str:
    """The worktree's HEAD, with ``-dirty`` if it has uncommitted changes ("unknown" outside git).

    Changes under ``results/`` do not count: they are the outputs of runs (a figure run rewrites
    its own sidecars as it goes), not the code that produced them.
    """
    root = Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)results"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return rev + ("-dirty" if dirty else "")


def run_info(module: str, argv: list[str] | None) -> dict[str, Any]:
    """Command line, versions, git revision and machine of a benchmark run."""
    import casadi
    import matplotlib
    import numpy
    import scipy

    args = list(sys.argv[1:] if argv is None else argv)
    return {
        "command": " ".join(["python", "-m", module, *args]),
        "git_revision": git_revision(),
        "versions": {"python": platform.python_version(), "casadi": casadi.__version__,
                     "numpy": numpy.__version__, "scipy": scipy.__version__,
                     "matplotlib": matplotlib.__version__},
        "machine": {"platform": platform.platform(), "processor": platform.machine(),
                    "note": "shared 2-core machine; timings are contaminated by load"},
    }


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON (NaN written as null)."""
    def clean(o):
        if isinstance(o, float) and o != o:
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        return o

    Path(path).write_text(json.dumps(clean(obj), indent=2, sort_keys=False) + "\n")
