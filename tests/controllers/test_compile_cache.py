"""The compile cache and the MPC rows' compile mode (issue 16): one compile per code and
machine across racing processes, the recorded fallback to CasADi's VM, compilation only in
the constructor, and compiled closed loops equal to the VM's."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from controllers.nmpc import NMPC, NMPCRTI
from controllers.ocp import codegen
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate

MODEL = VesselModel()
ROOT = Path(__file__).resolve().parents[2]
#: A small OCP (3 stages, no obstacles): its linearisation compiles in seconds.
SMALL = {"horizon": 3, "n_obstacles": 0}


def counting_compiler(tmp_path: Path, marker: Path, *, delay: float = 0.0) -> str:
    """A C compiler wrapper that appends one line to ``marker`` per invocation, optionally
    waits (so that a second process surely arrives while the first compiles), then runs the
    real compiler."""
    real = codegen.find_compiler()
    if real is None:
        pytest.skip("no C compiler on this machine")
    script = tmp_path / "cc-counting"
    script.write_text(f"#!/bin/sh\necho compile >> '{marker}'\nsleep {delay}\n"
                      f"exec '{real[0]}' \"$@\"\n")
    script.chmod(0o755)
    return str(script)


def tiny_generator():
    import casadi as ca

    x = ca.SX.sym("x")
    fn = ca.Function("usvopt_tiny", [x], [ca.sin(x) * x])
    return lambda name: fn.generate(name, {"with_header": False})


# ---------------------------------------------------------------------------- the cache
def test_two_racing_processes_compile_once(tmp_path):
    """Two processes start compile_cached on the same code at the same moment (released by a
    go file): one compiles, the other waits on the lock and loads the same library."""
    marker, go = tmp_path / "compiles.log", tmp_path / "go"
    cc = counting_compiler(tmp_path, marker, delay=1.0)
    child = textwrap.dedent(f"""
        import os, sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from pathlib import Path
        import casadi as ca
        from controllers.ocp import codegen
        x = ca.SX.sym("x")
        fn = ca.Function("usvopt_tiny", [x], [ca.sin(x) * x])
        while not Path({str(go)!r}).exists():
            time.sleep(0.01)
        so = codegen.compile_cached(lambda n: fn.generate(n, {{"with_header": False}}), "tiny")
        print(so)
    """)
    env = {**os.environ, "USVOPT_CACHE": str(tmp_path / "cache"), "CC": cc}
    procs = [subprocess.Popen([sys.executable, "-c", child], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    go.touch()
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    paths = {o[0].strip() for o in outs}
    assert len(paths) == 1 and Path(paths.pop()).is_file()
    assert marker.read_text().splitlines() == ["compile"]
    # No half-written library or temporary folder left behind.
    assert sorted(p.suffix for p in (tmp_path / "cache").iterdir()) == [".lock", ".so"]


def test_a_cached_library_is_not_compiled_again(tmp_path, monkeypatch):
    marker = tmp_path / "compiles.log"
    monkeypatch.setenv("USVOPT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", counting_compiler(tmp_path, marker))
    first = codegen.compile_cached(tiny_generator(), "tiny")
    again = codegen.compile_cached(tiny_generator(), "tiny")
    assert first == again and marker.read_text().splitlines() == ["compile"]


# ---------------------------------------------------------------------------- the fallback
@pytest.mark.parametrize("cc,reason", [
    ("/nonexistent/cc", "no C compiler found"),
    ("false", "compiler 'false' failed"),      # a compiler that exits with an error
])
def test_auto_falls_back_to_the_vm_and_records_why(tmp_path, monkeypatch, cc, reason):
    monkeypatch.setenv("USVOPT_CACHE", str(tmp_path))  # empty: nothing to load
    monkeypatch.setenv("CC", cc)
    ctrl = NMPCRTI(MODEL, 0.01, **SMALL)  # compile="auto" is the default
    assert ctrl.params.compile == "auto"
    assert ctrl.build_info["compile"] == "vm" and not ctrl.solver.compiled
    assert ctrl.build_info["compile_reason"].startswith("fallback: " + reason)
    sc = scenarios.make("sports-boundary-v1", duration=0.5)
    res = simulate(sc, ctrl)
    assert res.ok and np.all(res.telemetry["compiled"] == 0.0)
    # compile=True asks for the compiled solver: no silent fallback.
    with pytest.raises(codegen.CompileError, match=reason):
        NMPCRTI(MODEL, 0.01, compile=True, **SMALL)


def test_no_compiler_on_path(tmp_path, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert codegen.find_compiler() is None


def test_compile_option_is_validated():
    with pytest.raises(ValueError, match=r"NMPCParams.compile must be True, False or 'auto'; "
                                         r"got 'yes'"):
        NMPC(MODEL, 0.01, compile="yes")
    assert NMPC.Params().compile == "auto"


# ---------------------------------------------------------------------------- when it compiles
def test_compilation_happens_in_the_constructor_only(tmp_path, monkeypatch):
    """Event order: every compiler run is over when the constructor returns; a whole trial
    (every timed step) runs none, and the build is recorded apart (build_info)."""
    marker = tmp_path / "compiles.log"
    monkeypatch.setenv("USVOPT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", counting_compiler(tmp_path, marker))
    ctrl = NMPCRTI(MODEL, 0.01, **SMALL)
    built = marker.read_text().splitlines()
    assert built == ["compile"]
    assert ctrl.build_info["compile"] == "compiled" and ctrl.solver.compiled
    assert ctrl.build_info["build_s"] > 0.0
    sc = scenarios.make("sports-boundary-v1", duration=1.0)
    res = simulate(sc, ctrl)
    assert res.ok and np.all(res.telemetry["compiled"] == 1.0)
    assert marker.read_text().splitlines() == built
    # A second controller of the same code loads the library: no compile at all.
    NMPCRTI(MODEL, 0.01, **SMALL)
    assert marker.read_text().splitlines() == built


# ---------------------------------------------------------------------------- same closed loop
#: Largest force difference [N, N, N m] allowed between the compiled and the VM closed loop
#: over a 10 s Table 5 trial. Both evaluate the same expression graph in double precision,
#: but gcc's and CasADi's VM order some operations differently, so the callbacks differ in
#: the last bits; IPOPT/fatrop stop at tol 1e-4 and HPIPM at 1e-4 complementarity, so a
#: last-bit change can move the iterate by about the solvers' own tolerance, not more.
#: 1e-3 N is 0.05 % of the smallest force limit (2 N), and far below the 0.3 N between
#: RTI's and the converged NLP's first force (results/solver_replay/rti/). The measured
#: deviations are in results/peers/README.md.
TAU_TOL = 1e-3


@pytest.mark.parametrize("cls,kw", [(NMPC, {}), (NMPCRTI, {})], ids=["nmpc", "nmpc-rti"])
def test_compiled_closed_loop_matches_the_vm(cls, kw):
    """The default rows (their libraries in the machine's cache once built) against CasADi's
    VM on the first 10 s of a TUNE_SEED trial of the Table 5 scenario."""
    sc = scenarios.make("sports-boundary-v1", duration=10.0)
    trial = sc.draw(1001, 0)
    comp = cls(MODEL, sc.dt, **kw)
    if comp.build_info["compile"] != "compiled":
        pytest.skip(f"not compiled here: {comp.build_info['compile_reason']}")
    vm = cls(MODEL, sc.dt, compile=False, **kw)
    a, b = simulate(sc, comp, trial=trial), simulate(sc, vm, trial=trial)
    assert a.ok and b.ok
    assert np.abs(a.tau_cmd - b.tau_cmd).max() <= TAU_TOL
    np.testing.assert_array_equal(a.telemetry["solver_ok"], b.telemetry["solver_ok"])
