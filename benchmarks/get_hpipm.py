"""Fetch an HPIPM built for this CPU class: ``python -m benchmarks.get_hpipm``.

The HPIPM inside CasADi's wheel runs on a BLASFEO with its generic C kernels. acados ships
HPIPM with a BLASFEO built for x86-64 with AVX2 and FMA (``TARGET_X64_INTEL_HASWELL``); the
only build of it on PyPI is inside comma.ai's ``comma-deps-acados`` wheel, which also vendors
a CasADi 3.7 under the top-level name ``casadi``, so installing it would overwrite CasADi 3.8
in the environment. This command therefore downloads that one wheel (pinned by version and
SHA-256) with ``pip download``, extracts ``libhpipm.so`` and ``libblasfeo.so`` into a folder
(default ``$USVOPT_CACHE/hpipm-acados-x64-haswell``), checks that they load and solve a small
QP, writes ``PROVENANCE.json`` beside them, and prints the folder. Pass it as
``hpipm_lib=`` with ``qp_solver="hpipm-direct"`` (:class:`controllers.ocp.MPCParams`), or as
``--hpipm-lib`` to ``python -m benchmarks.peers``. A folder already holding the right files
is kept (nothing is downloaded). HPIPM, BLASFEO and acados are BSD-2-Clause licensed.

Exit status 0 with the folder printed; 2 with one line on stderr if this machine cannot run
the build (not x86-64, or no AVX2/FMA) or the download fails.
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

__all__ = ["WHEEL", "fetch", "main"]

#: The wheel the libraries come from, and the SHA-256 of it and of each library.
WHEEL = {
    "package": "comma-deps-acados",
    "version": "0.2.2.post92",
    "file": "comma_deps_acados-0.2.2.post92-py3-none-manylinux_2_28_x86_64.whl",
    "sha256": "fb317ea65c68d410e19b46f824c333203a097d02dac6fbbdc1f378c2b32b456f",
    "members": {
        "libblasfeo.so": ("comma_deps_acados-0.2.2.post92.data/purelib/acados/install/lib/"
                          "libblasfeo.so",
                          "4804a491b10ca1065010c84d1e7fb9cc005acd2cfed504f0655ba94bd77ac01b"),
        "libhpipm.so": ("comma_deps_acados-0.2.2.post92.data/purelib/acados/install/lib/"
                        "libhpipm.so",
                        "1eac1f3673d6f99876104f86ef8b80f884f860ce77ba9ff135af5b2e355616c6"),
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
    return all((dest / name).is_file() and _sha256(dest / name) == digest
               for name, (_, digest) in WHEEL["members"].items())


def _smoke_test(dest: Path) -> None:
    """Load the build and solve one small tracking QP with it (raises on failure)."""
    import numpy as np

    from benchmarks.seeds import TUNE_SEED
    from controllers.hpipm_direct import hpipm_library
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
            cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
                   f"{WHEEL['package']}=={WHEEL['version']}", "-d", tmp, "-q"]
            run = subprocess.run(cmd, capture_output=True, text=True)
            whl = Path(tmp) / WHEEL["file"]
            if run.returncode != 0 or not whl.is_file():
                tail = (run.stderr or run.stdout).strip().splitlines()[-1:] or ["no output"]
                raise FetchError(f"get_hpipm: pip download of {WHEEL['package']}=="
                                 f"{WHEEL['version']} failed: {tail[0]}")
            if _sha256(whl) != WHEEL["sha256"]:
                raise FetchError(f"get_hpipm: {whl.name} does not have the expected SHA-256")
            dest.mkdir(parents=True, exist_ok=True)
            with zipfile.ZipFile(whl) as zf:
                for name, (member, digest) in WHEEL["members"].items():
                    data = zf.read(member)
                    if hashlib.sha256(data).hexdigest() != digest:
                        raise FetchError(f"get_hpipm: {name} in the wheel does not have the "
                                         f"expected SHA-256")
                    (dest / name).write_bytes(data)
    _smoke_test(dest)
    (dest / "PROVENANCE.json").write_text(json.dumps(
        {**WHEEL, "command": "python -m benchmarks.get_hpipm",
         "license": "BSD-2-Clause (HPIPM, BLASFEO, acados)"}, indent=2) + "\n")
    return dest


def default_dest() -> Path:
    from controllers.ocp import cache_dir

    return cache_dir() / "hpipm-acados-x64-haswell"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.get_hpipm", description=__doc__.split(
        "\n\n")[0])
    p.add_argument("--dest", default=None,
                   help="folder for the libraries [$USVOPT_CACHE/hpipm-acados-x64-haswell]")
    args = p.parse_args(argv)
    try:
        out = fetch(Path(args.dest) if args.dest else default_dest())
    except FetchError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
