"""The APF layer's step compiled to C (controllers.apf_wrap.compiled) gives the VM's closed loop
bit for bit; the VM is kept without a compiler or with USVOPT_COMPILE=0."""

import shutil

import pytest

import controllers
from controllers import apf_wrap
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("usvopt_cache")


@pytest.fixture
def compiled_code(cache, monkeypatch):
    monkeypatch.setenv("USVOPT_CACHE", str(cache))
    monkeypatch.setenv("USVOPT_COMPILE", "1")
    return cache


def _same(a, b):
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@needs_cc
@pytest.mark.parametrize("name", ["fsmc-apf", "aptsmc-apf"])
def test_compiled_closed_loop_is_the_vms_bit_for_bit(name, compiled_code, monkeypatch):
    sc = scenarios.make("sports-boundary-v1", duration=14.0)
    fast = controllers.make(name, VesselModel(), sc.dt)
    assert fast.compiled
    assert list(compiled_code.glob("usvopt_apf_step_*.so")), "nothing was compiled into the cache"
    monkeypatch.setenv("USVOPT_COMPILE", "0")
    vm = controllers.make(name, VesselModel(), sc.dt)
    assert not vm.compiled
    assert fast.get_params() == vm.get_params()
    a, b = simulate(sc, fast, seed=2), simulate(sc, vm, seed=2)
    assert a.status == b.status == "ok"
    assert a.telemetry["apf_active"].max() == 1.0, "the layer never acted: nothing compared"
    for f in ("x", "tau_cmd", "tau"):
        assert _same(getattr(a, f), getattr(b, f)), f
    assert list(a.telemetry) == list(b.telemetry)
    for k in a.telemetry:
        assert _same(a.telemetry[k], b.telemetry[k]), k


def test_the_vm_is_kept_without_a_compiler(compiled_code, monkeypatch):
    monkeypatch.setattr(apf_wrap.shutil, "which", lambda name: None)
    before = set(compiled_code.glob("*.so"))
    ctrl = controllers.make("asmc-apf", VesselModel(), 0.01, apf={"gamma": 2.5})
    assert not ctrl.compiled
    assert set(compiled_code.glob("*.so")) == before


def test_the_vm_when_compilation_is_switched_off(compiled_code, monkeypatch):
    monkeypatch.setenv("USVOPT_COMPILE", "0")
    before = set(compiled_code.glob("*.so"))
    ctrl = controllers.make("nftsmc-apf", VesselModel(), 0.01, apf={"gamma": 2.5})
    assert not ctrl.compiled
    assert set(compiled_code.glob("*.so")) == before
