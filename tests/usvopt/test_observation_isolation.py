"""Observations are isolated (issue 15 item 2): a controller cannot change what the plant, the
scenario's cached reference, other controllers or other trials see, and what it keeps from one
step still holds that step's values at the next."""

import numpy as np
import pytest

from benchmarks.harness import runner
from usvopt import scenarios
from usvopt.interface import Command
from usvopt.model import VesselModel
from usvopt.simulate import simulate

import controllers
from controllers.apf_wrap import APFWrapper

DURATION = 3.0


@pytest.fixture(scope="module")
def sc():
    return scenarios.make("sports-boundary-v1", duration=DURATION)


def _ctpd(sc):
    return controllers.make("ctpd", VesselModel(), sc.dt)


class _Plugin:
    """Base of the test plug-ins: the controller protocol without inheriting anything."""

    period_steps = 1

    def __init__(self, model=None, dt=0.01, **params):
        self.inner = controllers.make("ctpd", model or VesselModel(), dt)

    def reset(self, *, seed=None):
        self.inner.reset(seed=seed)


class RewritesReference(_Plugin):
    """The cheat of issue 15: moves the reference onto the vessel and commands nothing."""

    def step(self, obs):
        obs.eta_d[:2] = obs.x[:2]
        return Command(np.zeros(3))


class LiftsSaturation(_Plugin):
    """Tries to raise the plant's limits through obs.tau_max."""

    def step(self, obs):
        obs.tau_max[:] = 1e9
        return Command(np.array([50.0, 50.0, 50.0]))


class ForcesWritable(_Plugin):
    """Hostile: flips the write flag where NumPy allows it and writes anyway."""

    def step(self, obs):
        for a in (obs.eta_d, obs.eta_d_dot, obs.eta_d_ddot, obs.tau_max, obs.x, obs.tau_applied):
            target = a if a.base is None else a.base
            target.flags.writeable = True
            target[...] = 1e9 if a is obs.tau_max else 0.0
        return Command(np.array([50.0, 50.0, 50.0]))


class KeepsObservations(_Plugin):
    """Tracks with ctpd; keeps every observation and the values it had, and checks at each
    step that the kept ones still hold them (raises otherwise: a failed trial)."""

    def reset(self, *, seed=None):
        super().reset(seed=seed)
        self.kept = []

    def step(self, obs):
        arrays = [obs.x, obs.eta_d, obs.eta_d_dot, obs.eta_d_ddot, obs.tau_applied, obs.tau_max,
                  obs.obstacles.p, obs.obstacles.v, obs.obstacles.radius]
        for a in arrays:
            if a.flags.writeable:
                raise AssertionError("an observation array is writable")
        for old, values in self.kept[-5:]:
            now = [old.x, old.eta_d, old.eta_d_dot, old.eta_d_ddot, old.tau_applied, old.tau_max,
                   old.obstacles.p, old.obstacles.v, old.obstacles.radius]
            for a, b in zip(now, values):
                if not np.array_equal(a, b):
                    raise AssertionError(f"a kept observation changed at t = {obs.t}")
        self.kept.append((obs, [a.copy() for a in arrays]))
        return self.inner.step(obs)


class RewritesReferenceAPF(APFWrapper):
    """The cheat behind the APF layer: the tracker writes into the corrected reference."""

    tracker_name = f"{__name__}:RewritesReference"


def test_writing_the_reference_fails_the_trial_and_changes_nothing(sc):
    ref0 = sc.ref.eta.copy()
    before = simulate(sc, _ctpd(sc), seed=3)
    cheat = simulate(sc, RewritesReference(), seed=3)
    assert cheat.status.startswith("failed: controller raised ValueError")
    assert "read-only" in cheat.status
    np.testing.assert_array_equal(sc.ref.eta, ref0)
    after = simulate(sc, _ctpd(sc), seed=3)
    np.testing.assert_array_equal(after.x, before.x)


def test_writing_the_corrected_reference_behind_the_apf_layer_fails(sc):
    res = simulate(sc, RewritesReferenceAPF(VesselModel(), sc.dt), seed=3)
    assert res.status.startswith("failed: controller raised ValueError")
    assert "read-only" in res.status


def test_writing_tau_max_cannot_lift_saturation(sc):
    res = simulate(sc, LiftsSaturation(), seed=3)
    assert res.status.startswith("failed: controller raised ValueError")
    np.testing.assert_array_equal(sc.tau_max, sc.plant.tau_max_array)


def test_a_hostile_controller_only_damages_its_own_view(sc):
    """Flipping the write flag back on (NumPy allows it on an array's owner) reaches only the
    trial's private copies: the plant still saturates, the scenario's reference, the recorded
    reference and the next trials are untouched."""
    ref0 = sc.ref.eta.copy()
    before = simulate(sc, _ctpd(sc), seed=5)
    res = simulate(sc, ForcesWritable(), seed=5)
    assert np.all(np.abs(res.tau) <= sc.plant.tau_max_array), "saturation was lifted"
    assert np.all(np.abs(res.tau_cmd) == 50.0)
    np.testing.assert_array_equal(res.eta_d, ref0[:len(res.t)])
    np.testing.assert_array_equal(sc.ref.eta, ref0)
    after = simulate(sc, _ctpd(sc), seed=5)
    np.testing.assert_array_equal(after.x, before.x)
    np.testing.assert_array_equal(after.tau, before.tau)


def test_kept_observations_keep_their_values(sc):
    res = simulate(sc, KeepsObservations(), seed=1)
    assert res.status == "ok", res.status
    # Tracking through the probe is tracking by ctpd itself.
    ref = simulate(sc, _ctpd(sc), seed=1)
    np.testing.assert_array_equal(res.x, ref.x)


def test_every_observation_array_is_read_only_behind_the_apf_layer(sc):
    class Probe(APFWrapper):
        tracker_name = f"{__name__}:KeepsObservations"

    res = simulate(sc, Probe(VesselModel(), sc.dt), seed=1)
    assert res.status == "ok", res.status


def test_the_harness_records_the_cheat_as_a_failed_trial(sc):
    name = f"{__name__}:RewritesReference"
    spec = runner.prepare(name, None, dt=sc.dt)
    task = {"name": spec.name, "params": spec.params, "hash": spec.hash, "used": spec.used,
            "scenario": "sports-boundary-v1", "overrides": {"duration": DURATION},
            "fingerprint": sc.fingerprint(), "version": sc.version, "seed": 0, "index": 0,
            "git": None}
    rec = runner.run_trial(task)
    assert rec["status"].startswith("failed: controller raised ValueError")
    assert "read-only" in rec["status"]
    good = dict(task, name="ctpd", params={}, **{k: getattr(runner.prepare("ctpd", None, dt=sc.dt), k)
                                                   for k in ("hash", "used")})
    assert runner.run_trial(good)["status"] == "ok"
