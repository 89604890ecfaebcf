"""ARS training: improves, deterministic, and the shipped policy reproduces its record."""

import dataclasses

import numpy as np
import pytest

from benchmarks.harness.seeds import EVAL_SEED
from benchmarks.training.train_rl import ARSConfig, evaluate_policy, main, train
from controllers.rl import DEFAULT_POLICY, LinearPolicy

# 40 s episodes: long enough that the untrained policy (tau = 0) drifts off and pays for it.
# The obstacle-free environment: the algorithm's tests, at a fraction of the layer's cost.
TINY = ARSConfig(iterations=8, n_directions=4, top_directions=2, episode=40.0, eval_episodes=2,
                 eval_every=8, step_size=0.03, avoidance=False)


def test_short_training_improves_return():
    policy, record = train(TINY)
    first, last = record["curve"][0], record["curve"][-1]
    assert first["iteration"] == 0 and last["iteration"] == TINY.iterations
    assert last["eval_return_mean"] > first["eval_return_mean"] + 100.0
    np.testing.assert_allclose(
        evaluate_policy(policy, TINY, seed=TINY.eval_seed, n=TINY.eval_episodes).mean(),
        last["eval_return_mean"])


def test_training_is_deterministic_and_independent_of_jobs():
    # In Table 5's environment: the cached layer and tracker start every episode afresh.
    cfg = dataclasses.replace(TINY, iterations=2, avoidance=True)
    a, _ = train(cfg)
    b, _ = train(cfg)
    c, _ = train(cfg, jobs=2)
    for k in ("W", "w0", "mu", "std"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
        np.testing.assert_array_equal(getattr(a, k), getattr(c, k))
    d, _ = train(dataclasses.replace(cfg, seed=cfg.seed + 17))
    assert not np.array_equal(a.W, d.W)


def test_training_never_uses_evaluation_seed():
    assert EVAL_SEED not in (ARSConfig().seed, ARSConfig().eval_seed)


def test_shipped_policy_reproduces_recorded_evaluation():
    policy = LinearPolicy.load(DEFAULT_POLICY)
    meta = policy.meta
    # A policy recorded before the avoidance option was trained without it.
    config = {"avoidance": False, **meta["config"]}
    cfg = ARSConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in config.items()})
    ret = evaluate_policy(policy, cfg, seed=meta["eval_seed"], n=len(meta["eval_indices"]))
    np.testing.assert_allclose(ret, meta["eval_returns"], rtol=1e-9)
    # And it is far better than the untrained policy on the same episodes.
    zero = evaluate_policy(LinearPolicy.zeros(), cfg, seed=meta["eval_seed"], n=len(meta["eval_indices"]))
    assert ret.mean() > zero.mean() + 100


def test_cli_trains_and_writes(tmp_path):
    pol = tmp_path / "p.npz"
    assert main(["--iterations", "1", "--directions", "2", "--top", "1", "--episode", "5",
                 "--jobs", "1", "--policy-out", str(pol), "--out", str(tmp_path / "rl")]) == 0
    p = LinearPolicy.load(pol)
    assert p.meta["iterations"] == 1 and p.meta["train_seed"] == ARSConfig().seed
    assert (tmp_path / "rl" / "learning_curve.png").is_file()
    assert (tmp_path / "rl" / "config.json").is_file()


@pytest.mark.parametrize("argv", [["--iterations", "-1"], ["--jobs", "0"], ["--episode", "0"]])
def test_cli_bad_arguments_exit_2(argv, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1


def _observations(cfg, offset, seed=0):
    """The observations the policy receives in one training episode, and the run."""
    from benchmarks.training import train_rl
    from usvopt.simulate import simulate

    sc = train_rl._scenario(cfg, offset)
    outer, rl = train_rl._controller(cfg, sc.dt)
    rl.set_weights(*(getattr(LinearPolicy.load(DEFAULT_POLICY), k) for k in ("W", "w0", "mu", "std")))
    seen = []
    step = rl.step

    def spy(obs):
        seen.append(obs)
        return step(obs)

    rl.step = spy
    try:
        res = simulate(sc, outer, seed=seed, index=0)
    finally:
        del rl.step
    return sc, seen, res


def test_avoidance_environment_puts_obstacles_and_corrected_reference_in_the_observation():
    import controllers
    from usvopt.model import VesselModel

    cfg = dataclasses.replace(TINY, episode=30.0, avoidance=True)
    sc, seen, res = _observations(cfg, 0.0)
    assert sc.obstacles is not None and all(len(o.obstacles) > 0 for o in seen)
    # The policy is the tracker inside rl-apf's own layer, with the row's parameters...
    outer = __import__("benchmarks.training.train_rl", fromlist=["_controller"])._controller(cfg, sc.dt)[0]
    row = controllers.make("rl-apf", VesselModel(), sc.dt)
    assert outer.apf_params == row.apf_params and type(outer.layer) is type(row.layer)
    # ...and sees the corrected reference: nominal + the layer's reported correction.
    nominal = np.array([sc.ref.eta[int(round(o.t / sc.dt))] for o in seen])
    eta_d = np.array([o.eta_d for o in seen])
    delta = np.column_stack([res.telemetry["apf_delta_x"], res.telemetry["apf_delta_y"]])
    assert np.max(np.hypot(*delta.T)) > 0.1  # the layer did correct during the episode
    np.testing.assert_allclose(eta_d[:, :2], nominal[:, :2] + delta, atol=1e-9)
    # The former environment: no obstacles, the nominal reference.
    free = dataclasses.replace(cfg, avoidance=False)
    sc0, seen0, _ = _observations(free, 0.0)
    assert sc0.obstacles is None and all(len(o.obstacles) == 0 for o in seen0)
    np.testing.assert_array_equal([o.eta_d for o in seen0],
                                  [sc0.ref.eta[int(round(o.t / sc0.dt))] for o in seen0])


def test_window_obstacles_shifts_the_scene_in_time():
    from benchmarks.training.train_rl import window_obstacles
    from usvopt import scenarios

    def paths(layout, t):  # (n_obstacles, len(t), 2), sorted by where each starts
        p = [np.repeat(np.asarray(s.position)[None], len(t), 0) for s in layout.static]
        p += [m.path(t)[0] for m in layout.moving]
        return np.array(sorted(p, key=lambda a: tuple(a[0])))

    layout = scenarios.make("sports-boundary-v1").obstacles
    t = np.linspace(0.0, 40.0, 81)
    assert window_obstacles(layout, 0.0) is layout
    for offset in (31.0, 62.0, 93.0):  # under way, not yet started, and finished crossings
        win = window_obstacles(layout, offset)
        np.testing.assert_allclose(paths(win, t), paths(layout, t + offset), atol=1e-9)
        assert (win.position_jitter, win.time_jitter) == (layout.position_jitter, layout.time_jitter)
