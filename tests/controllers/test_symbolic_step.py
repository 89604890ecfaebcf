"""The sliding-mode rows' symbolic steps: the rollout gives the step-by-step loop's run bit for bit.

15 s of sports-boundary-v1 (the APF layer engages at about 10 s), two trials per row, both
paths in CasADi's VM (the suite's default; tests/controllers/test_compiled_apf.py covers the
compiled code). FSMC's Grunwald-Letnikov memory is part of its symbolic step's state; the
passing-side layer stays in Python: no symbolic step, so simulate steps it as before.
"""

import numpy as np
import pytest

import controllers
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate

from tests.usvopt.test_symbolic_rollout import assert_same_run


@pytest.fixture(scope="module")
def scenario():
    return scenarios.make("sports-boundary-v1").replace(duration=15.0)


@pytest.mark.parametrize("row", ["asmc-apf", "nftsmc-apf", "aptsmc-apf", "fsmc-apf"])
def test_rollout_is_the_loop_bit_for_bit(scenario, row):
    ctrl = controllers.make(row, VesselModel(), scenario.dt)
    assert ctrl.symbolic_step() is not None
    for index in (0, 1):
        fast = simulate(scenario, ctrl, seed=0, index=index)
        loop = simulate(scenario, ctrl, seed=0, index=index, symbolic=False)
        assert fast.ok
        assert fast.telemetry["apf_active"].max() == 1.0  # the layer's branch is exercised
        assert_same_run(fast, loop)


@pytest.mark.parametrize("row", ["aptsmc", "fsmc"])
def test_tracker_alone_is_the_loop_bit_for_bit(scenario, row):
    sc = scenario.replace(duration=3.0)
    # FSMC with a 1 s memory: its oldest samples leave the 3 s run's shift register.
    ctrl = controllers.make(row, VesselModel(), sc.dt, **({"memory": 1.0} if row == "fsmc" else {}))
    assert_same_run(simulate(sc, ctrl, seed=0, index=2),
                    simulate(sc, ctrl, seed=0, index=2, symbolic=False))


@pytest.mark.parametrize("row", ["fsmc-apf-side", "asmc-apf-side", "rl-apf"])
def test_rows_without_a_symbolic_step_step_in_python(row):
    ctrl = controllers.make(row, VesselModel(), 0.01)
    assert ctrl.symbolic_step() is None


def test_symbolic_step_state_is_the_reset_state():
    ctrl = controllers.make("asmc-apf", VesselModel(), 0.01)
    step = ctrl.symbolic_step()
    N = ctrl.layer.params.max_obstacles
    assert step.z0.shape == (9 + N + 3,)
    assert np.array_equal(step.z0[9 + N:], ctrl.inner.K_hat)
    assert not step.z0[:9 + N].any()
    assert ctrl.symbolic_step() is step  # built once per instance


def test_fsmc_state_is_gain_and_error_history():
    ctrl = controllers.make("fsmc-apf", VesselModel(), 0.01)
    step = ctrl.symbolic_step()
    N = ctrl.layer.params.max_obstacles
    L = ctrl.inner.memory.n
    assert L == round(ctrl.inner.params.memory / 0.01)
    assert step.z0.shape == (9 + N + 3 + 3 * L,)
    assert np.array_equal(step.z0[9 + N:9 + N + 3], ctrl.inner.K_hat)
    assert not step.z0[9 + N + 3:].any()  # zero past: the lower terminal at the run's start
