"""The symbolic-step rollout (usvopt/README.md §3) against the step-by-step loop, bit for bit.

A toy controller offers both paths: a PD law with a call counter in its state, which turns its
command non-finite after a given number of calls; the scenarios make runs that finish, fail
on the command, diverge, and blow the state up. The registered sliding-mode rows are checked
in tests/controllers/test_symbolic_step.py; the parametric plant here too.
"""

import casadi as ca
import numpy as np
import pytest

from usvopt import scenarios
from usvopt.interface import Command, SymbolicStep
from usvopt.model import parametric_plant_step, plant_coefficients, plant_step_function
from usvopt.fastcall import FastFunction
from usvopt.simulate import simulate

KP, KD = np.array([2.0, 3.0, 1.5]), np.array([4.0, 5.0, 1.0])


class ToyPD:
    """tau = gain (KP (eta_d - x[:3]) - KD nu) / [calls < n_fail]: the same arithmetic in
    ``step`` (NumPy) and ``symbolic_step`` (SX); non-finite from call n_fail on."""

    def __init__(self, n_fail: int = 10**9, period_steps: int = 1, gain: float = 1.0):
        self.n_fail, self.period_steps, self.gain = n_fail, period_steps, gain
        self.count = 0.0

    def reset(self, *, seed=None):
        self.count = 0.0

    def step(self, obs):
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = (self.gain * (KP * (obs.eta_d - obs.x[:3]) - KD * obs.x[3:6])
                   / (1.0 if self.count < self.n_fail else 0.0))
        info = {"count": self.count, "e_x": obs.eta_d[0] - obs.x[0]}
        self.count = self.count + 1.0
        return Command(tau, info)

    def symbolic_step(self):
        z, x = ca.SX.sym("z"), ca.SX.sym("x", 6)
        eta, eta_dot, eta_ddot = (ca.SX.sym(n, 3) for n in ("eta_d", "eta_d_dot", "eta_d_ddot"))
        obstacles, tau_applied, tau_max = ca.SX.sym("o", 0), ca.SX.sym("ta", 3), ca.SX.sym("tm", 3)
        tau = (self.gain * (ca.DM(KP) * (eta - x[:3]) - ca.DM(KD) * x[3:6])
               / (z < self.n_fail))
        fun = ca.Function("toy", [z, x, eta, eta_dot, eta_ddot, obstacles, tau_applied, tau_max],
                          [z + 1.0, tau, ca.vertcat(z, eta[0] - x[0])])
        return SymbolicStep(
            function=fun, z0=np.zeros(1),
            obstacle_inputs=lambda tr: np.zeros((tr.p.shape[1], 0)),
            telemetry=lambda info, obs: {"count": info[:, 0].copy(), "e_x": info[:, 1].copy()})


def _bits(a):
    return np.ascontiguousarray(a, dtype=float).view(np.int64)


def assert_same_run(a, b):
    """Every array and the status of two SimResults identical (compute_time aside)."""
    assert a.status == b.status
    for f in ("t", "x", "eta_d", "eta_d_dot", "tau_cmd", "tau", "t_ctrl"):
        A, B = getattr(a, f), getattr(b, f)
        assert A.shape == B.shape, f
        assert np.array_equal(_bits(A), _bits(B)), f
    assert list(a.telemetry) == list(b.telemetry)
    for key in b.telemetry:
        assert np.array_equal(_bits(a.telemetry[key]), _bits(b.telemetry[key])), key
    assert a.obstacles.p.shape == b.obstacles.p.shape
    assert a.compute_time.shape == b.compute_time.shape == a.t_ctrl.shape
    assert np.all(np.isfinite(a.compute_time)) and np.all(a.compute_time > 0.0)


def _both(sc, make, index=0):
    return (simulate(sc, make(), seed=0, index=index),
            simulate(sc, make(), seed=0, index=index, symbolic=False))


@pytest.fixture(scope="module")
def short():
    return scenarios.make("sports-boundary-v1").replace(duration=3.0)


@pytest.mark.parametrize("period_steps", [1, 3])
def test_finished_runs_agree(short, period_steps):
    a, b = _both(short, lambda: ToyPD(period_steps=period_steps), index=1)
    assert a.ok
    assert len(a.t_ctrl) == short.n_steps // period_steps
    assert_same_run(a, b)


def test_failed_command_truncates_as_the_loop(short):
    a, b = _both(short, lambda: ToyPD(n_fail=123))
    assert a.status.startswith("failed: controller returned tau")
    assert len(a.t_ctrl) == 123 and len(a.x) == 124
    assert_same_run(a, b)


def test_divergence_truncates_as_the_loop(short):
    sc = short.replace(divergence_limit=0.3)
    a, b = _both(sc, lambda: ToyPD(gain=-1.0))
    assert a.status.startswith("failed: diverged")
    assert_same_run(a, b)


def test_state_blow_up_truncates_as_the_loop(short):
    sc = short.replace(saturation=False, divergence_limit=1e300)
    a, b = _both(sc, lambda: ToyPD(gain=-1e150))
    assert a.status.startswith("failed: state became non-finite")
    assert_same_run(a, b)


def test_period_not_dividing_the_run_steps_in_python(short):
    ctrl = ToyPD(period_steps=7)  # 300 base steps: the last hold is shorter
    called = []
    step = ctrl.step
    ctrl.step = lambda obs: called.append(1) or step(obs)
    res = simulate(short, ctrl, seed=0)
    assert res.ok and len(called) == len(res.t_ctrl) == 43


def test_parametric_plant_is_the_plant_bit_for_bit():
    sc = scenarios.make("sports-boundary-v1")
    rng = np.random.default_rng(3)
    for index in range(3):
        trial = sc.draw(7, index)
        c = plant_coefficients(trial.plant_params)
        ref = FastFunction(plant_step_function(trial.plant_params, sc.dt, sc.n_sub, 1))
        par = FastFunction(parametric_plant_step(sc.dt, sc.n_sub, tuple(bool(v == 0) for v in c)))
        x = trial.x0.copy()
        for i in range(400):
            tau = rng.uniform(-3.0, 3.0, 3)
            a = ref(x, tau, trial.W[i]).copy()
            b = par(x, tau, trial.W[i], c)
            assert np.array_equal(_bits(a), _bits(b)), (index, i)
            x = a + rng.normal(0.0, 0.05, 6)  # off the trajectory: other regions of the model


def test_parametric_plant_checks_its_pattern():
    with pytest.raises(ValueError, match="zeros must have"):
        parametric_plant_step(0.01, 1, (False,))


def test_time_column_replays_each_call_on_its_own_inputs(short, monkeypatch):
    """The replay (usvopt/README.md §3) evaluates, per kept call, exactly the inputs the step
    loop's call had: state z (the call count), measurement, reference, last applied force,
    limits; across chunks and up to a failure in the middle of one."""
    import usvopt.simulate as sim

    seen = []

    class Recording(sim._Replay):
        def __init__(self, *args):
            super().__init__(*args)
            evaluate = self._evaluate
            self._evaluate = lambda: seen.append(self.arg.copy()) or evaluate()

    monkeypatch.setattr(sim, "_Replay", Recording)
    calls = []
    loop_ctrl = ToyPD(n_fail=234)
    step = loop_ctrl.step
    loop_ctrl.step = lambda obs: calls.append(obs) or step(obs)
    b = simulate(short, loop_ctrl, seed=0, symbolic=False)
    a = simulate(short, ToyPD(n_fail=234), seed=0)
    assert_same_run(a, b)
    assert len(seen) == len(a.t_ctrl) == 234 and len(calls) == 235  # the failing call: no time
    calls = calls[:234]
    R = np.array(seen)
    assert np.array_equal(R[:, 0], np.arange(234.0))
    for name, cols in (("x", slice(1, 7)), ("eta_d", slice(7, 10)),
                       ("eta_d_dot", slice(10, 13)), ("eta_d_ddot", slice(13, 16)),
                       ("tau_applied", slice(16, 19)), ("tau_max", slice(19, 22))):
        assert np.array_equal(_bits(R[:, cols]), _bits([getattr(o, name) for o in calls])), name
    assert np.array_equal(_bits(R[1:, 16:19]), _bits(a.tau[:-1]))
