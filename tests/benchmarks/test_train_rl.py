"""ARS training: improves, deterministic, and the shipped policy reproduces its record."""

import dataclasses

import numpy as np
import pytest

from benchmarks.harness.seeds import EVAL_SEED
from benchmarks.training.train_rl import ARSConfig, evaluate_policy, main, train
from controllers.rl import DEFAULT_POLICY, LinearPolicy

# 40 s episodes: long enough that the untrained policy (tau = 0) drifts off and pays for it.
TINY = ARSConfig(iterations=8, n_directions=4, top_directions=2, episode=40.0, eval_episodes=2,
                 eval_every=8, step_size=0.03)


def test_short_training_improves_return():
    policy, record = train(TINY)
    first, last = record["curve"][0], record["curve"][-1]
    assert first["iteration"] == 0 and last["iteration"] == TINY.iterations
    assert last["eval_return_mean"] > first["eval_return_mean"] + 100.0
    np.testing.assert_allclose(
        evaluate_policy(policy, TINY, seed=TINY.eval_seed, n=TINY.eval_episodes).mean(),
        last["eval_return_mean"])


def test_training_is_deterministic_and_independent_of_jobs():
    cfg = dataclasses.replace(TINY, iterations=2)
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
    cfg = ARSConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in meta["config"].items()})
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
