"""The closed-loop rollout compiled to C gives the VM's run and the step-by-step loop's, bit for
bit (usvopt/README.md §3, "The symbolic step"). It compiles (test names with "compiled" keep
the compiler, tests/conftest.py): the same code as a full 120 s run's, so a Table 5 run on this
machine finds it in the cache.
"""

import shutil

import pytest

import controllers
from usvopt import scenarios
from usvopt import simulate as sim
from usvopt.model import VesselModel

from tests.usvopt.test_symbolic_rollout import assert_same_run


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_compiled_rollout_is_the_vm_rollout_and_the_loop():
    sc = scenarios.make("sports-boundary-v1").replace(duration=12.0)  # the layer engages ~10 s
    ctrl = controllers.make("asmc-apf", VesselModel(), sc.dt)
    vm = sim.simulate(sc, ctrl, seed=0, index=0)  # an instance's first trial: the VM
    assert not any(ro.compiled for ro in sim._ROLLOUTS[ctrl].values())
    assert sim.prepare(sc, ctrl)
    assert all(ro.compiled for ro in sim._ROLLOUTS[ctrl].values())
    compiled = sim.simulate(sc, ctrl, seed=0, index=0)
    loop = sim.simulate(sc, ctrl, seed=0, index=0, symbolic=False)
    assert compiled.telemetry["apf_active"].max() == 1.0
    assert_same_run(compiled, vm)
    assert_same_run(compiled, loop)
