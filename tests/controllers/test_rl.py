"""RL controller: features, bounded output, policy files, the shipped policy."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

import controllers
from controllers.rl import DEFAULT_POLICY, I_MAX, N_FEATURES, RL, LinearPolicy, feature_expr, policy_function
from usvopt.angles import wrap
from usvopt.model import VesselModel


def numpy_features(x, ed, edd, eddd, integ):
    c, s = np.cos(x[2]), np.sin(x[2])
    Rt = np.array([[c, s], [-s, c]])
    u, v, r = x[3:]
    return np.concatenate([Rt @ (x[:2] - ed[:2]), [wrap(x[2] - ed[2])], x[3:], Rt @ edd[:2], [edd[2]],
                           Rt @ eddd[:2], [eddd[2]], [u * abs(u), u**3, v * abs(v), r * abs(r), u * r, v * r],
                           Rt @ integ[:2], [integ[2]]])


def test_features_match_numpy():
    syms = [ca.SX.sym(n, k) for n, k in (("x", 6), ("a", 3), ("b", 3), ("c", 3), ("i", 3))]
    f = ca.Function("phi", syms, [feature_expr(*syms)])
    rng = np.random.default_rng(0)
    for _ in range(20):
        args = [rng.uniform(-4, 4, 6), rng.uniform(-4, 4, 3), rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3),
                rng.uniform(-1, 1, 3)]
        np.testing.assert_allclose(np.asarray(f(*args)).ravel(), numpy_features(*args), atol=1e-13)
    assert f.size1_out(0) == N_FEATURES


def test_output_bounded_by_actuator_limits():
    tau_max = VesselModel().tau_max
    f = policy_function(tau_max, 0.05)
    rng = np.random.default_rng(1)
    W = rng.normal(scale=50, size=(3, N_FEATURES))
    for _ in range(20):
        tau, _, i_next = f(rng.normal(size=6), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3),
                           rng.uniform(-2, 2, 3), W, rng.normal(size=3), np.zeros(N_FEATURES),
                           np.ones(N_FEATURES))
        assert np.all(np.abs(np.asarray(tau).ravel()) <= tau_max + 1e-12)
        assert np.all(np.abs(np.asarray(i_next).ravel()) <= I_MAX + 1e-12)


def test_integral_accumulates_error_and_resets():
    from usvopt.interface import Observation
    from usvopt.obstacles import ObstacleSnapshot

    rng = np.random.default_rng(3)
    p = LinearPolicy(rng.normal(size=(3, N_FEATURES)), np.zeros(3), np.zeros(N_FEATURES),
                     np.ones(N_FEATURES), {"period_steps": 5})
    ctrl = RL.from_policy(VesselModel(), 0.01, p, 5)
    empty = ObstacleSnapshot(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    obs = Observation(t=0.0, x=np.array([0.1, -0.2, 0.05, 0, 0, 0]), eta_d=np.zeros(3),
                      eta_d_dot=np.zeros(3), eta_d_ddot=np.zeros(3), reference=None, obstacles=empty,
                      tau_applied=np.zeros(3), tau_max=np.ones(3))
    a = ctrl.step(obs).tau
    ctrl.step(obs)
    np.testing.assert_allclose(ctrl._integral, 2 * 0.05 * np.array([0.1, -0.2, 0.05]))
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.step(obs).tau, a)


def test_policy_save_load_roundtrip(tmp_path):
    rng = np.random.default_rng(2)
    p = LinearPolicy(rng.normal(size=(3, N_FEATURES)), rng.normal(size=3), rng.normal(size=N_FEATURES),
                     rng.uniform(0.1, 1, N_FEATURES), {"period_steps": 5, "note": "x"})
    p.save(tmp_path / "p.npz")
    q = LinearPolicy.load(tmp_path / "p.npz")
    for k in ("W", "w0", "mu", "std"):
        np.testing.assert_array_equal(getattr(p, k), getattr(q, k))
    assert q.meta == p.meta
    with np.load(tmp_path / "p.npz", allow_pickle=False) as z:  # no pickles inside
        assert set(z.files) == {"W", "w0", "mu", "std", "meta"}


def test_bad_policy_inputs(tmp_path):
    with pytest.raises(ValueError, match="does not exist; train one with python -m benchmarks.training.train_rl"):
        controllers.make("rl", VesselModel(), 0.01, policy=str(tmp_path / "missing.npz"))
    with pytest.raises(ValueError, match=r"LinearPolicy.W must be a finite array of shape \(3, 21\)"):
        LinearPolicy(np.zeros((3, 4)), np.zeros(3), np.zeros(N_FEATURES), np.ones(N_FEATURES), {})
    p = dataclasses.replace(LinearPolicy.zeros(), meta={"period_steps": 5})
    p.save(tmp_path / "p.npz")
    with pytest.raises(ValueError, match=r"RLParams.period_steps must equal the policy's training period \(5\); got 2"):
        controllers.make("rl", VesselModel(), 0.01, policy=str(tmp_path / "p.npz"), period_steps=2)


def test_shipped_policy_loads_with_its_metadata():
    assert DEFAULT_POLICY.is_file()
    ctrl = controllers.make("rl", VesselModel(), 0.01)
    meta = ctrl.policy.meta
    for key in ("algorithm", "train_seed", "iterations", "reward", "git_revision", "eval_returns",
                "eval_seed", "period_steps", "train_wall_s"):
        assert key in meta
    assert ctrl.period_steps == meta["period_steps"]
    assert np.any(ctrl.policy.W != 0)
