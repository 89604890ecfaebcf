"""The compiled control laws (controllers.smc.compiled) give the VM's closed loop bit for bit."""

import shutil

import numpy as np
import pytest

import controllers
from controllers import smc
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("usvopt_cache")


@pytest.fixture
def compiled_laws(cache, monkeypatch):
    monkeypatch.setenv("USVOPT_CACHE", str(cache))
    monkeypatch.setenv("USVOPT_COMPILE", "1")
    return cache


def _same(a, b):
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@needs_cc
@pytest.mark.parametrize("name", ["fsmc-apf", "aptsmc"])
def test_compiled_closed_loop_is_the_vms_bit_for_bit(name, compiled_laws, monkeypatch):
    sc = scenarios.make("sports-boundary-v1", duration=6.0)
    fast = controllers.make(name, VesselModel(), sc.dt)
    assert fast.compiled
    assert list(compiled_laws.glob("*.so")), "nothing was compiled into the cache"
    monkeypatch.setenv("USVOPT_COMPILE", "0")
    vm = controllers.make(name, VesselModel(), sc.dt)
    assert not vm.compiled
    assert fast.get_params() == vm.get_params()
    a, b = simulate(sc, fast, seed=2), simulate(sc, vm, seed=2)
    assert a.status == b.status == "ok"
    for f in ("x", "tau_cmd", "tau"):
        assert _same(getattr(a, f), getattr(b, f)), f
    assert list(a.telemetry) == list(b.telemetry)
    for k in a.telemetry:
        assert _same(a.telemetry[k], b.telemetry[k]), k


def test_the_vm_is_kept_without_a_compiler(compiled_laws, monkeypatch):
    monkeypatch.setattr(smc.shutil, "which", lambda name: None)
    ctrl = controllers.make("asmc-apf", VesselModel(), 0.01)
    assert not ctrl.compiled and not ctrl.inner.compiled


def test_the_vm_when_compilation_is_switched_off(compiled_laws, monkeypatch):
    monkeypatch.setenv("USVOPT_COMPILE", "0")
    ctrl = controllers.make("nftsmc", VesselModel(), 0.01)
    assert not ctrl.compiled
    assert not list(compiled_laws.glob("usvopt_nftsmc_*.so"))
