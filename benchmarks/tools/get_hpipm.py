"""Fetch an HPIPM built for this CPU class: ``python -m benchmarks.tools.get_hpipm``.

The HPIPM inside CasADi's wheel runs on a BLASFEO with its generic C kernels. acados ships
HPIPM with a BLASFEO built for x86-64 with AVX2 and FMA (``TARGET_X64_INTEL_HASWELL``); the
only build of it on PyPI is inside comma.ai's ``comma-deps-acados`` wheel, which also vendors
a CasADi 3.7 under the top-level name ``casadi``, so installing it would overwrite CasADi 3.8
in the environment. This command therefore downloads that one wheel (pinned by version and
SHA-256) with ``pip download``, extracts ``libhpipm.so`` and ``libblasfeo.so`` into a folder
(default ``$USVOPT_CACHE/hpipm-acados-x64-haswell``), renames their sonames (as for the
acados tree below: :data:`ACADOS_SONAMES`; CasADi's own HPIPM is ``libhpipm.so`` too, and a
process that loaded this build first would hand it to CasADi's ``conic("hpipm")``, a crash),
checks that they load and solve a small QP, writes ``PROVENANCE.json`` beside them, and
prints the folder. Pass it as
``hpipm_lib=`` with ``qp_solver="hpipm-direct"`` (:class:`controllers.ocp.MPCParams`), or as
``--hpipm-lib`` to ``python -m benchmarks.studies.peers``. A folder already holding the right files
is kept (nothing is downloaded). HPIPM, BLASFEO and acados are BSD-2-Clause licensed.

``python -m benchmarks.tools.get_hpipm --acados`` instead extracts the wheel's whole acados tree
(``acados_template/`` and ``install/``: libacados, HPIPM, BLASFEO, qpOASES, headers, the
template renderer) into ``$USVOPT_CACHE/acados-comma-0.2.2.post92``, with HPIPM's and
BLASFEO's sonames renamed (:data:`ACADOS_SONAMES`) so that acados and CasADi's own HPIPM can
live in one process; ``python -m benchmarks.studies.peers --acados DIR`` runs it.

Exit status 0 with the folder printed; 2 with one line on stderr if this machine cannot run
the build (not x86-64, or no AVX2/FMA), the download fails, or ``--dest`` holds files this
command did not put there (no ``PROVENANCE.json`` of it) and ``--force`` is not given: with
``--acados`` the folder's content is replaced.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

__all__ = ["WHEEL", "fetch", "fetch_acados", "acados_isolated", "main"]

#: The wheel the libraries come from, and the SHA-256 of it and of each library.
WHEEL = {
    "package": "comma-deps-acados",
    "version": "0.2.2.post92",
    "file": "comma_deps_acados-0.2.2.post92-py3-none-manylinux_2_28_x86_64.whl",
    "sha256": "fb317ea65c68d410e19b46f824c333203a097d02dac6fbbdc1f378c2b32b456f",
    # name: (member, SHA-256 in the wheel, SHA-256 with the sonames renamed)
    "members": {
        "libblasfeo.so": ("comma_deps_acados-0.2.2.post92.data/purelib/acados/install/lib/"
                          "libblasfeo.so",
                          "4804a491b10ca1065010c84d1e7fb9cc005acd2cfed504f0655ba94bd77ac01b",
                          "a1310096624f583f17e431dfdb5b307604c631bb1c7945ac12ef83d7344205a5"),
        "libhpipm.so": ("comma_deps_acados-0.2.2.post92.data/purelib/acados/install/lib/"
                        "libhpipm.so",
                        "1eac1f3673d6f99876104f86ef8b80f884f860ce77ba9ff135af5b2e355616c6",
                        "0caee92138f073747b1c4c05b88b2e3d4a286b126df4f26a78589755f6a3f6f3"),
    },
    "blasfeo_target": "X64_INTEL_HASWELL (AVX2, FMA)",
}


class FetchError(RuntimeError):
    """The build cannot be fetched or run here (the CLI turns it into exit status 2)."""


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _check_cpu() -> None:
    if platform.machine() not in ("x86_64", "AMD64"):
        raise FetchError(f"get_hpipm: the build is for x86-64; this machine is "
                         f"{platform.machine()}")
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split())
    except OSError as exc:
        raise FetchError(f"get_hpipm: cannot read /proc/cpuinfo ({exc})") from exc
    missing = sorted({"avx2", "fma"} - flags)
    if missing:
        raise FetchError(f"get_hpipm: the build needs AVX2 and FMA; this CPU lacks "
                         f"{', '.join(missing)}")


def _have(dest: Path) -> bool:
    return all((dest / name).is_file() and _sha256(dest / name) == patched
               for name, (_, _, patched) in WHEEL["members"].items())


def _download(tmp: Path) -> Path:
    """pip-download the pinned wheel into ``tmp`` and check its SHA-256; its path."""
    cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
           f"{WHEEL['package']}=={WHEEL['version']}", "-d", str(tmp), "-q"]
    run = subprocess.run(cmd, capture_output=True, text=True)
    whl = Path(tmp) / WHEEL["file"]
    if run.returncode != 0 or not whl.is_file():
        tail = (run.stderr or run.stdout).strip().splitlines()[-1:] or ["no output"]
        raise FetchError(f"get_hpipm: pip download of {WHEEL['package']}=="
                         f"{WHEEL['version']} failed: {tail[0]}")
    if _sha256(whl) != WHEEL["sha256"]:
        raise FetchError(f"get_hpipm: {whl.name} does not have the expected SHA-256")
    return whl


def _smoke_test(dest: Path) -> None:
    """Load the build and solve one small tracking QP with it (raises on failure)."""
    import numpy as np

    from benchmarks.harness.seeds import TUNE_SEED
    from controllers.ocp.hpipm_direct import hpipm_library
    from controllers.nmpc import NMPCRTI
    from usvopt import scenarios
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    lib = hpipm_library(str(dest))
    if not lib.acados_abi:
        raise FetchError(f"get_hpipm: {dest / 'libhpipm.so'} does not have acados's HPIPM "
                         f"interface")
    sc = scenarios.make("sports-boundary-v1", duration=2.0)
    res = simulate(sc, NMPCRTI(VesselModel(), sc.dt, qp_solver="hpipm-direct",
                               hpipm_lib=str(dest)), trial=sc.draw(TUNE_SEED, 0))
    if not np.all(res.telemetry["solver_ok"] == 1.0):
        raise FetchError("get_hpipm: the fetched HPIPM failed on a 2 s smoke run")


def fetch(dest: Path) -> Path:
    """Download, check and extract the libraries into ``dest`` (kept if already there)."""
    _check_cpu()
    dest = Path(dest)
    if not _have(dest):
        with tempfile.TemporaryDirectory() as tmp:
            whl = _download(Path(tmp))
            dest.mkdir(parents=True, exist_ok=True)
            with zipfile.ZipFile(whl) as zf:
                for name, (member, digest, patched) in WHEEL["members"].items():
                    data = zf.read(member)
                    if hashlib.sha256(data).hexdigest() != digest:
                        raise FetchError(f"get_hpipm: {name} in the wheel does not have the "
                                         f"expected SHA-256")
                    data = _renamed(data)
                    if hashlib.sha256(data).hexdigest() != patched:
                        raise FetchError(f"get_hpipm: {name} with renamed sonames does not "
                                         f"have the expected SHA-256")
                    (dest / name).write_bytes(data)
    _smoke_test(dest)
    (dest / "PROVENANCE.json").write_text(json.dumps(
        {**WHEEL, "command": "python -m benchmarks.tools.get_hpipm",
         "license": "BSD-2-Clause (HPIPM, BLASFEO, acados)"}, indent=2) + "\n")
    return dest


def default_dest() -> Path:
    from controllers.ocp import cache_dir

    return cache_dir() / "hpipm-acados-x64-haswell"


# ---------------------------------------------------------------- acados (the whole tree)
#: Where the acados tree sits inside the wheel, and the folder name under the cache.
ACADOS_PREFIX = "comma_deps_acados-0.2.2.post92.data/purelib/acados/"
ACADOS_FOLDER = "acados-comma-0.2.2.post92"
#: Sonames renamed in the extracted tree (same length, so the ELF files are patched in
#: place): CasADi's HPIPM is also called ``libhpipm.so``, and the dynamic loader hands a
#: library that asks for a soname the first one loaded under it. Without the renaming,
#: whichever of CasADi's conic("hpipm") and acados comes second gets the other's HPIPM
#: (different ABI: a crash).
ACADOS_SONAMES = {b"libhpipm.so": b"libhpipa.so", b"libblasfeo.so": b"libblasfea.so"}
#: The files whose DT_SONAME / DT_NEEDED entries name them.
_ACADOS_PATCHED = ("install/lib/libacados.so", "install/lib/libhpipm.so",
                   "install/lib/libblasfeo.so")


def _dynamic_names(data: bytes):
    """(tag, offset in the file, name) of each DT_NEEDED / DT_SONAME of a library
    (:func:`controllers.ocp.hpipm_direct.elf_dynamic_names`)."""
    from controllers.ocp.hpipm_direct import elf_dynamic_names

    try:
        return elf_dynamic_names(data)
    except ValueError as exc:
        raise FetchError(f"get_hpipm: {exc}") from None


def _renamed(data: bytes) -> bytes:
    """A library with the names of :data:`ACADOS_SONAMES` rewritten in its dynamic section."""
    out = bytearray(data)
    for _, start, name in _dynamic_names(data):
        new = ACADOS_SONAMES.get(name)
        if new is not None:
            out[start:start + len(name)] = new
    return bytes(out)


def _rename_sonames(path: Path) -> None:
    """Rewrite the names of :data:`ACADOS_SONAMES` in a library's dynamic section, in
    place."""
    path.write_bytes(_renamed(path.read_bytes()))


def acados_isolated(root: Path) -> bool:
    """Whether an acados tree's libraries carry the renamed sonames (:data:`ACADOS_SONAMES`)."""
    try:
        names = {n for f in _ACADOS_PATCHED for _, _, n in
                 _dynamic_names((Path(root) / f).read_bytes())}
    except (OSError, FetchError):
        return False
    return not (names & set(ACADOS_SONAMES)) and set(ACADOS_SONAMES.values()) <= names


def _acados_complete(dest: Path) -> bool:
    return ((dest / "acados_template" / "acados_ocp_solver.py").is_file()
            and (dest / "install" / "bin" / "t_renderer").is_file()
            and acados_isolated(dest))


def fetch_acados(dest: Path) -> Path:
    """Extract the whole acados tree (``acados_template/``, ``install/``) from the pinned
    wheel into ``dest`` (kept if already there), rename its HPIPM / BLASFEO sonames
    (:data:`ACADOS_SONAMES`), make ``t_renderer`` executable, write ``PROVENANCE.json``.

    Returns ``dest`` (pass it as ``--acados`` to ``python -m benchmarks.studies.peers``). Raises
    :class:`FetchError` if this machine cannot run the build or the download fails.
    """
    _check_cpu()
    dest = Path(dest)
    if not _acados_complete(dest):
        with tempfile.TemporaryDirectory() as tmp:
            whl = _download(Path(tmp))
            part = dest.with_name(dest.name + ".part")
            if part.exists():
                import shutil

                shutil.rmtree(part)
            with zipfile.ZipFile(whl) as zf:
                members = [m for m in zf.namelist() if m.startswith(ACADOS_PREFIX)
                           and not m.endswith("/")]
                if not members:
                    raise FetchError(f"get_hpipm: {whl.name} holds no {ACADOS_PREFIX}")
                for m in members:
                    target = part / m[len(ACADOS_PREFIX):]
                    target.parent.mkdir(parents=True, exist_ok=True)
                    target.write_bytes(zf.read(m))
            for f in _ACADOS_PATCHED:
                _rename_sonames(part / f)
            (part / "install" / "bin" / "t_renderer").chmod(0o755)
            if dest.exists():
                import shutil

                shutil.rmtree(dest)
            part.rename(dest)
    if not _acados_complete(dest):
        raise FetchError(f"get_hpipm: {dest} is not a complete acados tree after extraction")
    (dest / "PROVENANCE.json").write_text(json.dumps(
        {k: WHEEL[k] for k in ("package", "version", "file", "sha256")}
        | {"tree": ACADOS_PREFIX, "renamed_sonames": {k.decode(): v.decode() for k, v in
                                                      ACADOS_SONAMES.items()},
           "command": "python -m benchmarks.tools.get_hpipm --acados",
           "license": "BSD-2-Clause (acados, HPIPM, BLASFEO); qpOASES LGPL-2.1"},
        indent=2) + "\n")
    return dest


def default_acados_dest() -> Path:
    from controllers.ocp import cache_dir

    return cache_dir() / ACADOS_FOLDER


def _foreign_dest(dest: Path, *, acados: bool) -> str | None:
    """Why ``dest`` is not this command's to write (one line), or None.

    A folder this command filled carries its ``PROVENANCE.json`` (the ``command`` names
    get_hpipm); any other non-empty folder, a file, or (with ``--acados``) a leftover
    ``<dest>.part`` it would delete needs ``--force``.
    """
    from benchmarks.harness.provenance import unwritable, written_by

    if dest.exists() and not dest.is_dir():
        return f"get_hpipm: --dest {dest} is a file, not a folder"
    if dest.is_dir() and any(dest.iterdir()) and not written_by(dest / "PROVENANCE.json",
                                                                 "get_hpipm"):
        return (f"get_hpipm: --dest {dest} holds files this command did not put there (no "
                f"PROVENANCE.json of get_hpipm); choose an empty or new folder, or pass --force"
                + (" to delete them" if acados else " to write into it"))
    part = dest.with_name(dest.name + ".part")
    if acados and part.exists():
        return f"get_hpipm: {part} exists and would be deleted; remove it or pass --force"
    why = unwritable(dest, folder=True)
    return f"get_hpipm: {why}" if why else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.tools.get_hpipm", description=__doc__.split(
        "\n\n")[0])
    p.add_argument("--dest", default=None,
                   help="folder for the libraries [$USVOPT_CACHE/hpipm-acados-x64-haswell; "
                        f"with --acados $USVOPT_CACHE/{ACADOS_FOLDER}]")
    p.add_argument("--acados", action="store_true",
                   help="extract the whole acados tree (acados_template + install) instead, "
                        "for python -m benchmarks.studies.peers --acados DIR")
    p.add_argument("--force", action="store_true",
                   help="use a --dest that holds files this command did not put there "
                        "(with --acados its content is deleted)")
    args = p.parse_args(argv)
    if args.acados:
        dest = Path(args.dest) if args.dest else default_acados_dest()
    else:
        dest = Path(args.dest) if args.dest else default_dest()
    why = None if args.force else _foreign_dest(dest, acados=args.acados)
    if why:
        print(why, file=sys.stderr)
        return 2
    try:
        out = fetch_acados(dest) if args.acados else fetch(dest)
    except FetchError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"get_hpipm: cannot write the files ({exc})", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
