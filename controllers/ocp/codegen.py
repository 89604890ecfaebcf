"""Code generation: compile generated C once into an on-disk cache keyed by its hash."""

from __future__ import annotations

import fcntl
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Callable

import casadi as ca

__all__ = ["cache_dir", "compile_cached", "CFLAGS"]


def cache_dir() -> Path:
    """Where compiled solvers are kept: ``$USVOPT_CACHE`` or ``~/.cache/usvopt``."""
    root = os.environ.get("USVOPT_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "usvopt"


#: C compiler flags of the cached builds (part of the cache key).
CFLAGS = ("-O1", "-fPIC", "-shared")


def compile_cached(generate: Callable[[str], None], name: str, *, cc: str = "gcc") -> Path:
    """Generate C code, compile it once, and return the shared library from the cache.

    ``generate(path)`` writes the C file. The key is a hash of the generated source, the
    compiler flags and the CasADi version, so an unchanged problem is compiled once and then
    reused across worker processes and runs; a file lock stops two workers compiling the same
    key at once, and the library is renamed into place atomically.

    Returns
    -------
    Path
        The ``.so`` file.
    """
    root = cache_dir()
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        src = Path(tmp) / f"{name}.c"
        cwd = os.getcwd()
        os.chdir(tmp)  # CasADi's generators write relative to the working directory
        try:
            generate(src.name)
        finally:
            os.chdir(cwd)
        code = src.read_bytes()
        key = hashlib.sha256(code + repr((CFLAGS, ca.__version__)).encode()).hexdigest()[:16]
        so = root / f"{name}_{key}.so"
        if so.exists():
            return so
        with open(root / f"{name}_{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not so.exists():
                part = Path(tmp) / f"{name}.so"
                subprocess.run([cc, *CFLAGS, str(src), "-o", str(part), "-lm"], check=True,
                               capture_output=True)
                os.replace(part, so)
    return so
