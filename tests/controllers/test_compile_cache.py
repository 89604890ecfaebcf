"""The compile cache and the MPC rows' compile mode (issue 16): one compile per code and
machine across racing processes, and across threads of one process without touching the
working directory (issue 15); the recorded fallback to CasADi's VM, compilation only in the
constructor, and compiled closed loops equal to the VM's."""

import os
import subprocess
import sys
import textwrap
import threading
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
    return lambda path: codegen.write_functions(path, fn)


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
        so = codegen.compile_cached(lambda p: codegen.write_functions(p, fn), "tiny")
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


def test_threads_compile_at_once_without_changing_the_working_directory(tmp_path, monkeypatch):
    """Two threads of one process (a Dask worker's) compile two different functions at the
    same moment: both libraries load and evaluate to the right values, and the process's
    working directory never changes (compile_cached used os.chdir, which is process-wide:
    one thread's C file landed in the other's folder)."""
    import casadi as ca

    marker = tmp_path / "compiles.log"
    monkeypatch.setenv("USVOPT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", counting_compiler(tmp_path, marker, delay=0.5))
    cwd = os.getcwd()
    chdirs = []
    real_chdir = os.chdir

    def spy_chdir(path):
        chdirs.append(path)
        real_chdir(path)

    monkeypatch.setattr(os, "chdir", spy_chdir)
    x = ca.SX.sym("x")
    fns = {"usvopt_thread_a": ca.sin(x) * x, "usvopt_thread_b": ca.cos(x) + x ** 2}
    barrier = threading.Barrier(len(fns) + 1)
    results, errors, seen = {}, [], set()

    def generator(fn):
        def generate(path):
            barrier.wait(timeout=60)   # both threads generate at the same moment
            codegen.write_functions(path, fn)
        return generate

    def work(name, expr):
        try:
            fn = ca.Function(name, [x], [expr])
            results[name] = codegen.compile_cached(generator(fn), name)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
            barrier.abort()

    threads = [threading.Thread(target=work, args=kv) for kv in fns.items()]
    for t in threads:
        t.start()
    barrier.wait(timeout=60)
    while any(t.is_alive() for t in threads):
        seen.add(os.getcwd())
        threads[0].join(0.001)
    for t in threads:
        t.join()
    assert errors == [] and chdirs == [] and seen <= {cwd} and os.getcwd() == cwd
    assert marker.read_text().splitlines() == ["compile", "compile"]
    for name, expr in fns.items():
        lib = ca.external(name, str(results[name]))
        want = float(ca.Function("ref", [x], [expr])(0.7))
        assert float(lib(0.7)) == pytest.approx(want, rel=1e-15)


def test_writers_write_what_casadi_writes_into_the_working_directory(tmp_path, monkeypatch):
    """write_functions / write_dependencies write, at an absolute path, the bytes CasADi's
    Function.generate, CodeGenerator and generate_dependencies write into the working
    directory: the generated code, hence the cache key, is that of the libraries compiled
    before, which stay valid. Checked on a Function, two Functions in one file (the
    hpipm-direct rows) and the fatrop and IPOPT solvers of a small OCP (the NMPC rows)."""
    import casadi as ca

    x = ca.SX.sym("x")
    f = ca.Function("usvopt_f", [x], [ca.sin(x) * x])
    g = ca.Function("usvopt_g", [x], [ca.exp(x)])
    solvers = {kind: NMPC(MODEL, 0.01, compile=False, solver=kind, **SMALL).solver.solver
               for kind in ("fatrop", "ipopt")}
    legacy, new = tmp_path / "legacy", tmp_path / "new"
    legacy.mkdir(), new.mkdir()
    monkeypatch.chdir(legacy)

    def both(stem, write_new, write_legacy):
        write_legacy(f"{stem}.c")
        write_new(str(new / f"{stem}.c"))
        assert (new / f"{stem}.c").read_bytes() == (legacy / f"{stem}.c").read_bytes(), stem

    def legacy_pair(name):
        cg = ca.CodeGenerator(name, {"with_header": False})
        cg.add(f)
        cg.add(g)
        cg.generate()

    both("one", lambda p: codegen.write_functions(p, f),
         lambda n: f.generate(n, {"with_header": False}))
    both("two", lambda p: codegen.write_functions(p, f, g), legacy_pair)
    for kind, s in solvers.items():
        both(kind, lambda p, s=s: codegen.write_dependencies(p, s),
             lambda n, s=s: s.generate_dependencies(n))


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
# Bit for bit: CasADi's C generator writes the VM's instruction sequence one-to-one, and gcc
# at -O1 (no -ffast-math; no FMA contraction on baseline x86-64) keeps IEEE double semantics,
# so the callbacks return the same bits and the solvers take the same path: the test below
# checks it for fatrop (nmpc), IPOPT and RTI on a 10 s TUNE_SEED trial. A platform whose
# compiler contracts a*b+c into an FMA would break the equality in the last bits; that would
# show here first (and a tolerance of about the solvers' own, 1e-4, would then be honest).
@pytest.mark.parametrize("cls,kw", [(NMPC, {}), (NMPC, {"solver": "ipopt"}), (NMPCRTI, {})],
                         ids=["nmpc", "nmpc-ipopt", "nmpc-rti"])
def test_compiled_closed_loop_matches_the_vm(cls, kw):
    """The default rows (their libraries in the machine's cache once built: the first run
    compiles for minutes) against CasADi's VM on the first 10 s of a TUNE_SEED trial of the
    Table 5 scenario: the same forces and states, bit for bit."""
    sc = scenarios.make("sports-boundary-v1", duration=10.0)
    trial = sc.draw(1001, 0)
    comp = cls(MODEL, sc.dt, **kw)
    if comp.build_info["compile"] != "compiled":
        pytest.skip(f"not compiled here: {comp.build_info['compile_reason']}")
    vm = cls(MODEL, sc.dt, compile=False, **kw)
    a, b = simulate(sc, comp, trial=trial), simulate(sc, vm, trial=trial)
    assert a.ok and b.ok
    np.testing.assert_array_equal(a.tau_cmd, b.tau_cmd)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.telemetry["iterations"], b.telemetry["iterations"])


# ---------------------------------------------------------------------------- the harness
def test_the_build_is_outside_every_timed_step_and_wall_s(tmp_path, monkeypatch):
    """A worker's first trial builds the controller (here with a compile): the record carries
    that as build_s, and neither wall_s nor any step's time contains it. A fake clock makes
    this structural: every compiler run advances it by an hour, everything else by 1 us per
    reading, so the hour shows up exactly where the compile was timed."""
    import time

    from benchmarks.harness import runner

    monkeypatch.setenv("USVOPT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(runner, "_LOCAL", __import__("threading").local())  # empty caches
    clock = {"t": 0.0, "compiles": 0}

    def fake_clock():
        clock["t"] += 1e-6
        return clock["t"]

    real_run = codegen.subprocess.run

    def compiler_run(cmd, *args, **kwargs):
        if "-shared" in cmd:  # a compile (other subprocesses, e.g. provenance's, pass)
            clock["t"] += 3600.0
            clock["compiles"] += 1
        return real_run(cmd, *args, **kwargs)

    monkeypatch.setattr(time, "perf_counter", fake_clock)
    monkeypatch.setattr(codegen.subprocess, "run", compiler_run)
    sc = scenarios.make("sports-boundary-v1", duration=1.0)
    task = {"name": "nmpc-rti", "params": dict(SMALL), "hash": "test", "used": dict(SMALL),
            "scenario": sc.id, "overrides": {"duration": 1.0}, "fingerprint": sc.fingerprint(),
            "version": sc.version, "seed": 1001, "index": 0, "git": None}
    first = runner.run_trial(task)
    assert first["status"] == "ok" and clock["compiles"] == 1
    assert first["build"]["compile"] == "compiled"
    assert first["build_s"] >= 3600.0           # the compile is in the build time,
    assert first["wall_s"] < 3600.0             # not in the trial's,
    assert first["metrics"]["compute_ms_max"] < 3600e3  # nor in any step's
    second = runner.run_trial({**task, "index": 1})
    assert second["status"] == "ok" and clock["compiles"] == 1
    assert second["build_s"] == 0.0 and second["build"]["compile"] == "compiled"


def test_table5_md_says_which_mode_each_row_ran_in():
    from benchmarks import table5
    from benchmarks.harness import ControllerSpec

    specs = [ControllerSpec(name=n, params={}, label=lab, used={}, hash=n)
             for n, lab in (("nmpc", "NMPC"), ("asmc", "ASMC"))]
    comp = {"build": {"compile": "compiled", "compile_reason": "compiled (gcc)"}}
    vm = {"build": {"compile": "vm", "compile_reason": "fallback: no C compiler found"}}
    recs = {specs[0].key: [comp, vm, comp], specs[1].key: [{}, {}, {}]}
    line, = table5.build_md(specs, recs)
    assert ("NMPC compiled in 2 of 3 trials, vm (fallback: no C compiler found) in 1 of 3 "
            "trials") in line
    assert "ASMC" not in line
    assert table5.build_md(specs[1:], {specs[1].key: [{}]}) == []
