"""Issue 15 item 10: library calls that accepted wrong types now refuse them.

Every validator checks the type as well as the range, and its message names the parameter, the
allowed type/range and the value given; the value stored is the converted one.
"""

import dataclasses

import numpy as np
import pytest

import controllers
from usvopt import metrics, scenarios
from usvopt.validation import (check_bool, check_choice, check_instance, check_int, check_items,
                                check_range, check_vector)
from usvopt.interface import Command
from usvopt.model import VesselModel
from usvopt.scenarios import InitialError
from usvopt.simulate import check_built_for, simulate

SC = "sports-boundary-v1"


# ---------------------------------------------------------------------- the validators
@pytest.mark.parametrize("value, shown", [
    ("0.5", r"'0\.5' \(str\)"), (True, r"True \(bool\)"), (None, r"None \(NoneType\)"),
    ([0.5], r"\[0\.5\] \(list\)"), (np.array([0.5]), r"array\(\[0\.5\]\) \(ndarray\)"),
])
def test_check_range_refuses_non_numbers(value, shown):
    with pytest.raises(ValueError, match=rf"^Owner\.x must be a real number in \(0, 1\]; got {shown}$"):
        check_range("Owner", "x", value, low=0.0, low_open=True, high=1.0)


def test_check_range_keeps_the_range_message_and_accepts_numpy_scalars():
    with pytest.raises(ValueError, match=r"^Owner\.x must be in \[0, 1\]; got 1\.5$"):
        check_range("Owner", "x", 1.5, low=0.0, high=1.0)
    assert check_range("Owner", "x", np.float32(0.25), low=0.0) == 0.25
    assert check_range("Owner", "x", 2, low=0.0) == 2.0


@pytest.mark.parametrize("value, shown", [
    (True, r"True \(bool\)"), (5.0, r"5\.0 \(float\)"), ("5", r"'5' \(str\)"), (None, r"None \(NoneType\)"),
])
def test_check_int_refuses_bools_floats_strings(value, shown):
    with pytest.raises(ValueError, match=rf"^Owner\.n must be an integer in \[1, 10\]; got {shown}$"):
        check_int("Owner", "n", value, low=1, high=10)


@pytest.mark.parametrize("value, shown", [
    (None, r"None \(NoneType\)"), ("ab", r"'ab' \(str\)"), (0.5, r"0\.5 \(float\)"),
    (("1", "2"), r"\('1', '2'\) \(tuple\)"), ((True, 0.0), r"\(True, 0\.0\) \(tuple\)"),
    ({"a": 1, "b": 2}, r"\{'a': 1, 'b': 2\} \(dict\)"),
])
def test_check_vector_refuses_non_sequences_and_non_numeric_items(value, shown):
    with pytest.raises(ValueError, match=rf"^Owner\.v must be a sequence of 2 real numbers in "
                                         rf"\[0, inf\); got {shown}$"):
        check_vector("Owner", "v", value, size=2, low=0.0)


def test_check_choice_and_bool_want_the_choice_type():
    with pytest.raises(ValueError, match=r"^Owner\.c must be one of 1, 2; got True \(bool\)$"):
        check_choice("Owner", "c", (1, 2), True)
    assert check_choice("Owner", "c", ("a", "b"), np.str_("b")) == "b"
    with pytest.raises(ValueError, match=r"^Owner\.f must be True or False; got 1 \(int\)$"):
        check_bool("Owner", "f", 1)
    with pytest.raises(ValueError, match=r"^Owner\.o must be an InitialError or None; got 5 \(int\)$"):
        check_instance("Owner", "o", InitialError, 5, optional=True)
    with pytest.raises(ValueError, match=r"^Owner\.t\[1\] must be an InitialError; got 'x' \(str\)$"):
        check_items("Owner", "t", InitialError, [InitialError(), "x"])


def test_explicit_none_is_checked_not_read_from_the_owner():
    # None used to mean "read the field from obj", an AttributeError for a string owner.
    with pytest.raises(ValueError, match=r"^Scenario\.draw\.seed must be an integer in \[0, inf\); got None"):
        check_int("Scenario.draw", "seed", None, low=0)


def test_validated_value_is_stored_converted():
    @dataclasses.dataclass(frozen=True)
    class P:
        x: float = 1.0
        v: tuple = (0.0, 0.0)
        n: int = 1

        def __post_init__(self):
            check_range(self, "x", low=0.0)
            check_vector(self, "v", size=2)
            check_int(self, "n", low=0)

    p = P(x=np.float32(0.5), v=np.array([1, 2]), n=np.int64(3))
    assert type(p.x) is float and p.x == 0.5
    assert p.v == (1.0, 2.0) and all(type(e) is float for e in p.v)
    assert type(p.n) is int and p.n == 3
    assert P(v=[3.0, 4.0]).v == (3.0, 4.0)
    hash(P(v=[3.0, 4.0]))  # a list would make the frozen dataclass unhashable


# ---------------------------------------------------------------------- scenarios.make
@pytest.mark.parametrize("override, message", [
    ({"initial_error": np.zeros(3)},
     r"Scenario\.initial_error must be an InitialError .*; got array\(\[0\., 0\., 0\.\]\) \(ndarray\)"),
    ({"initial_error": [0.1, 0.2, 0.0]}, r"Scenario\.initial_error must be an InitialError .*\(list\)"),
    ({"initial_error": None}, r"Scenario\.initial_error must be an InitialError .*; got None"),
    ({"noise": 5}, r"Scenario\.noise must be a SensorNoise or None .*; got 5 \(int\)"),
    ({"obstacles": []}, r"Scenario\.obstacles must be an ObstacleLayout or None .*; got \[\] \(list\)"),
    ({"plant": 5}, r"Scenario\.plant must be a VesselParams; got 5 \(int\)"),
    ({"uncertainty": 0.2}, r"Scenario\.uncertainty must be a PlantUncertainty or None .*; got 0\.2"),
    ({"d_safe": "0.5"}, r"Scenario\.d_safe must be a real number in \[0, inf\); got '0\.5' \(str\)"),
    ({"duration": "30"}, r"Scenario\.duration must be a real number in \(0, inf\); got '30' \(str\)"),
    ({"dt": True}, r"Scenario\.dt must be a real number in \(0, 1\]; got True \(bool\)"),
    ({"saturation": 1}, r"Scenario\.saturation must be True or False; got 1 \(int\)"),
    ({"n_sub": 2.0}, r"Scenario\.n_sub must be an integer in \[1, 100\]; got 2\.0 \(float\)"),
    ({"initial_error": {"position": None}},
     r"InitialError\.position must be a sequence of 2 real numbers in \(-inf, inf\); got None"),
    ({"obstacles": {"static": [5]}}, r"ObstacleLayout\.static\[0\] must be a StaticObstacle; got 5"),
])
def test_make_refuses_wrong_types(override, message):
    with pytest.raises(ValueError, match=message):
        scenarios.make(SC, **override)


def test_make_stores_converted_values():
    sc = scenarios.make(SC, d_safe=np.float32(0.25), duration=30,
                        initial_error={"position": [0.1, 0.2]})
    assert type(sc.d_safe) is float and sc.d_safe == 0.25
    assert type(sc.duration) is float and sc.n_steps == 3000
    assert sc.initial_error.position == (0.1, 0.2)
    assert isinstance(sc.obstacles.static, tuple)
    assert scenarios.make(SC, noise=None, obstacles=None).obstacles is None


# ---------------------------------------------------------------------- controller parameters
@pytest.mark.parametrize("name, params, message", [
    ("asmc", {"lam": "0.5"}, r"ASMCParams\.lam must be a real number in \(0, inf\); got '0\.5' \(str\)"),
    ("asmc", {"k": None}, r"ASMCParams\.k must be a real number in \[0, inf\); got None"),
    ("fsmc", {"period_steps": "5"}, r"FSMCParams\.period_steps must be an integer in \[1, inf\); got '5' \(str\)"),
    ("fsmc", {"period_steps": True}, r"FSMCParams\.period_steps must be an integer in \[1, inf\); got True \(bool\)"),
    ("ctpd", {"omega_n": None}, r"CTPDParams\.omega_n must be a sequence of 3 real numbers in \(0, inf\); got None"),
    ("aptsmc-apf", {"apf": {"gamma": "1"}}, r"APFParams\.gamma must be a real number in \[0, 20\]; got '1' \(str\)"),
    ("nmpc", {"horizon": 20.0}, r"NMPCParams\.horizon must be an integer in \[2, 500\]; got 20\.0 \(float\)"),
    ("nmpc", {"solver": 1}, r"NMPCParams\.solver must be one of 'ipopt', 'fatrop', 'rti'; got 1 \(int\)"),
])
def test_controller_params_check_types(name, params, message):
    with pytest.raises(ValueError, match=message):
        controllers.make(name, VesselModel(), 0.01, **params)


def test_controller_params_are_stored_converted():
    c = controllers.make("asmc", VesselModel(), 0.01, lam=np.float32(0.5), K_max=[0.1, 0.1, 0.5])
    assert type(c.params.lam) is float and c.params.K_max == (0.1, 0.1, 0.5)
    c = controllers.make("ctpd", VesselModel(), 0.01, omega_n=np.array([1, 1, 2]))
    assert c.params.omega_n == (1.0, 1.0, 2.0) and all(type(v) is float for v in c.params.omega_n)


# ---------------------------------------------------------------------- simulate / metrics
@pytest.fixture(scope="module")
def short():
    return scenarios.make(SC, duration=1.0)


def test_simulate_refuses_a_controller_built_for_another_dt(short):
    ctrl = controllers.make("asmc", VesselModel(), 0.02)
    msg = (r"simulate: ASMC was built for dt = 0\.02 s but scenario sports-boundary-v1 steps at "
           r"dt = 0\.01 s; build it as Cls\(model, scenario\.dt, \*\*params\)")
    with pytest.raises(ValueError, match=msg):
        simulate(short, ctrl)
    with pytest.raises(ValueError, match=msg):
        check_built_for(short, ctrl)
    check_built_for(short, controllers.make("asmc", VesselModel(), 0.01))


def test_simulate_checks_plugins_only_when_they_report_dt(short):
    class NoDt:
        period_steps = 1

        def reset(self, *, seed=None):
            pass

        def step(self, obs):
            return Command(np.zeros(3))

    assert simulate(short, NoDt()).ok
    bad = NoDt()
    bad.dt = "0.01"
    with pytest.raises(ValueError, match=r"simulate: NoDt\.dt must be a real number \[s\]; got '0\.01'"):
        simulate(short, bad)


def test_evaluate_refuses_a_run_that_failed_at_step_0(short):
    class Boom:
        period_steps = 1

        def reset(self, *, seed=None):
            pass

        def step(self, obs):
            raise RuntimeError("boom")

    res = simulate(short, Boom())
    assert not res.ok and len(res.t) == 1  # before: a finite e_rms (the initial error)
    with pytest.raises(ValueError, match=r"metrics\.evaluate: the run \(scenario 'sports-boundary-v1', "
                                         r"status 'failed: controller raised RuntimeError: boom'\) "
                                         r"has no completed step"):
        metrics.evaluate(res, short)


def test_evaluate_refuses_another_scenario(short):
    res = simulate(short, controllers.make("ctpd", VesselModel(), short.dt))
    assert np.isfinite(metrics.evaluate(res, short)["e_rms"])
    with pytest.raises(ValueError, match=r"is not of the scenario given, 'wave-v1'"):
        metrics.evaluate(res, scenarios.make("wave-v1", duration=1.0))
    with pytest.raises(ValueError, match=r"has 100 steps; the scenario given has 200 \(duration 2 s\)"):
        metrics.evaluate(res, scenarios.make(SC, duration=2.0))
    with pytest.raises(ValueError, match=r"has dt = 0\.01 s; the scenario given has dt = 0\.02 s"):
        metrics.evaluate(res, scenarios.make(SC, duration=1.0, dt=0.02))
    moved = scenarios.make(SC, duration=1.0, reference={"time_offset": 5.0})
    with pytest.raises(ValueError, match=r"follows another reference than the scenario given"):
        metrics.evaluate(res, moved)
    with pytest.raises(ValueError, match=r"metrics\.evaluate: scenario must be a Scenario; got str"):
        metrics.evaluate(res, SC)
