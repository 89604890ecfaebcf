"""Code generation: compile generated C once into an on-disk cache keyed by its hash.

The MPC solvers run their NLP / QP callbacks compiled wherever a C compiler is found
(``compile="auto"``, the default of :class:`~controllers.ocp.MPCParams`), and in CasADi's
virtual machine (VM) otherwise. :func:`resolve_compile` turns a solver's ``compile`` option and
a generator into a library or the VM, and says which and why (:class:`CompileMode`); the
solvers keep that as ``compile_mode`` and the controller reports it
(:attr:`MPCController.build_info`).

One compile per machine and code: the cache key is a hash of the generated source, the flags
and the CasADi version; concurrent processes (the benchmark's workers) that need the same
library serialise on a lock file beside it (``fcntl.flock``), and the one that compiles
writes to a private temporary file and renames it into place, so no process ever loads a
half-written library and no two compile the same code. Nothing here changes the working
directory (process-wide state): the C file is written at an absolute path
(:func:`write_functions`, :func:`write_dependencies`) and the compiler is given absolute paths,
so threads of one process (a Dask worker's) can compile at once.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import casadi as ca

__all__ = ["cache_dir", "compile_cached", "write_functions", "write_dependencies", "CFLAGS",
           "CompileError", "CompileMode", "find_compiler", "resolve_compile",
           "check_compile_option", "COMPILE_CHOICES"]

#: The accepted values of a ``compile`` option: True (compiled, or raise), False (the VM),
#: "auto" (compiled if a C compiler is found and the build succeeds, else the VM).
COMPILE_CHOICES = (True, False, "auto")


def cache_dir() -> Path:
    """Where compiled solvers are kept: ``$USVOPT_CACHE`` or ``~/.cache/usvopt``."""
    root = os.environ.get("USVOPT_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "usvopt"


#: C compiler flags of the cached builds (part of the cache key).
CFLAGS = ("-O1", "-fPIC", "-shared")


class CompileError(RuntimeError):
    """No C compiler, or the compiler failed; the message says which."""


@dataclass(frozen=True)
class CompileMode:
    """How a solver's callbacks run.

    Attributes
    ----------
    mode : {"compiled", "vm"}
    reason : str
        Why: ``"compiled (gcc)"``, ``"compile=False"``, or the reason of a fallback to the
        VM (``"no C compiler found (...)"``, ``"compiler failed: ..."``).
    """

    mode: str
    reason: str

    @property
    def compiled(self) -> bool:
        return self.mode == "compiled"


def check_compile_option(owner: str, value) -> bool | str:
    """``value`` if it is one of :data:`COMPILE_CHOICES`, else a ValueError naming ``owner``."""
    if value is True or value is False or value == "auto":
        return value
    raise ValueError(f"{owner}.compile must be True, False or 'auto'; got {value!r}")


def find_compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` if set (split as a shell would; None if it is not
    found), else the first of gcc, cc, clang on ``PATH``; None when there is none."""
    env = os.environ.get("CC")
    if env is not None:
        argv = shlex.split(env)
        return argv if argv and shutil.which(argv[0]) else None
    for name in ("gcc", "cc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def write_functions(path: str | Path, *functions: ca.Function) -> None:
    """Write ``functions`` as one C file at ``path`` (no header).

    The bytes of ``functions[0].generate(Path(path).name, {"with_header": False})`` for one
    Function, of a ``CodeGenerator`` of that name given each in turn for several, but written
    into ``path``'s folder instead of the working directory (CasADi's file names must be C
    identifiers: a path is given as the generator's prefix).
    """
    path = Path(path)
    cg = ca.CodeGenerator(path.name, {"with_header": False})
    for f in functions:
        cg.add(f)
    cg.generate(str(path.parent.resolve()) + os.sep)


def write_dependencies(path: str | Path, solver: ca.Function) -> None:
    """Write what ``solver.generate_dependencies(Path(path).name)`` writes, at ``path``.

    That is the solver's oracle and every function it registered (``get_function()``, in
    CasADi's order: by name), the library an ``nlpsol`` is then built from by file name. CasADi
    would leave out functions built with ``jit``; the MPC rows build none.
    """
    write_functions(path, solver.oracle(),
                    *(solver.get_function(n) for n in solver.get_function()))


def compile_cached(generate: Callable[[str], None], name: str, *,
                   cc: str | list[str] | None = None) -> Path:
    """Generate C code, compile it once, and return the shared library from the cache.

    ``generate(path)`` writes the C file at the absolute ``path`` it is given
    (:func:`write_functions`, :func:`write_dependencies`). The key is a hash of the generated
    source, the compiler flags and the CasADi version, so an unchanged problem is compiled once
    and then reused across worker processes and runs; a file lock stops two processes (or two
    threads) compiling the same key at once (the second waits, then finds the library), and the library is built
    under a private name and renamed into place atomically.

    Parameters
    ----------
    generate : callable
        Writes the C source to the absolute path it is given (``<tmp>/<name>.c``).
    name : str
        Stem of the library's file name.
    cc : str or list of str, optional
        Compiler command; None: :func:`find_compiler`.

    Returns
    -------
    Path
        The ``.so`` file.

    Raises
    ------
    CompileError
        No compiler found, or the compiler failed (its first line of error output).
    """
    root = cache_dir()
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        src = Path(tmp).resolve() / f"{name}.c"
        # The file name the generators were always given: the same code, hence the same key,
        # and the libraries already in the cache stay valid.
        generate(str(src))
        code = src.read_bytes()
        key = hashlib.sha256(code + repr((CFLAGS, ca.__version__)).encode()).hexdigest()[:16]
        so = root / f"{name}_{key}.so"
        if so.exists():
            return so
        argv = [cc] if isinstance(cc, str) else (list(cc) if cc else find_compiler())
        if not argv:
            raise CompileError("no C compiler found ($CC unset or not found; no gcc, cc or "
                               "clang on PATH)")
        with open(root / f"{name}_{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            # Another process may have built it while this one waited for the lock.
            if not so.exists():
                part = Path(tmp) / f"{name}.so"
                try:
                    proc = subprocess.run([*argv, *CFLAGS, str(src), "-o", str(part), "-lm"],
                                          capture_output=True, text=True)
                except OSError as exc:
                    raise CompileError(f"compiler {argv[0]!r} could not be run: {exc}") from None
                if proc.returncode != 0 or not part.is_file():
                    err = (proc.stderr or proc.stdout or "").strip().splitlines()
                    raise CompileError(f"compiler {argv[0]!r} failed (exit {proc.returncode}): "
                                       f"{err[0] if err else 'no output'}")
                os.replace(part, so)
    return so


def resolve_compile(compile: bool | str, generate: Callable[[str], None], name: str, *,
                    owner: str = "compile_cached") -> tuple[Path | None, CompileMode]:
    """The library for ``generate`` per a ``compile`` option, or None for the VM, and why.

    ``False``: the VM (``generate`` is not called). ``True``: compiled, a
    :class:`CompileError` propagates. ``"auto"``: compiled if that succeeds, else the VM, with
    the error as the reason; the environment variable ``USVOPT_COMPILE=0`` makes ``"auto"``
    the VM (the same switch as the APF layer's, ``controllers.apf_wrap.compiled``: the test
    suite sets it so that it does not compile every problem shape it builds). Any other value:
    a ValueError naming ``owner``.
    """
    if check_compile_option(owner, compile) is False:
        return None, CompileMode("vm", "compile=False")
    if compile == "auto" and os.environ.get("USVOPT_COMPILE", "1") == "0":
        return None, CompileMode("vm", "USVOPT_COMPILE=0")
    try:
        so = compile_cached(generate, name)
    except CompileError as exc:
        if compile is True:
            raise
        return None, CompileMode("vm", f"fallback: {exc}")
    argv = find_compiler()
    return so, CompileMode("compiled", "compiled" + (f" ({Path(argv[0]).name})" if argv else
                                                     " (library from the cache)"))
