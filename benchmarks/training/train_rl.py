"""Train the RL-based controller with Augmented Random Search (ARS V2-t).

    python -m benchmarks.training.train_rl [--iterations N] [--seed S] [--jobs J] [--out DIR]
                                            [--policy-out FILE] [--force] [--no-avoidance]

Algorithm: Mania, Guy & Recht, "Simple random search provides a competitive approach to
reinforcement learning", NeurIPS 2018, Algorithm 2 (V2-t): per iteration, N random directions
delta_k of the policy weights; each is evaluated at theta + nu delta_k and theta - nu delta_k
on the same episode; the b directions with the best max(r+, r-) update
theta += alpha / (b sigma_R) sum_k (r+_k - r-_k) delta_k, sigma_R the std of the 2b returns;
the features are normalised by the running mean and std of every state visited so far (frozen
within an iteration). Why ARS: no deep-learning framework, a handful of hyperparameters,
embarrassingly parallel rollouts (the two cores here), and linear policies that are competitive
on continuous-control benchmarks; the tracking task is close to linear around the reference, so
a linear policy over body-frame features with drag-shaped terms (``controllers.rl``) suffices.

Environment (``avoidance=True``, the default): what the policy meets in Table 5's ``rl-apf``
row. The ``sports-boundary-v1`` plant (perturbed hydrodynamics, JONSWAP waves, bias, current,
sensor noise, saturation) WITH its obstacles, and the policy acting as the tracker inside the
row's own avoidance layer (:class:`controllers.apf_wrap.RLAPF`, the same APFWrapper/APFLayer code
and parameters), so the observation the policy sees is built from the layer's corrected
reference. Episodes of ``episode`` seconds start at several points of the course; episode k is
the window [offset, offset + episode] of the scene (the reference shifted by ``time_offset``, the
moving obstacles shifted in time with it, :func:`window_obstacles`), with a wider initial error
than the evaluation scenario (0-1 m, +-0.5 rad). ``avoidance=False`` is the former environment:
no obstacles, no layer, the nominal reference (the moving obstacles' schedule is then moot). Episode draws come from ``benchmarks.harness.seeds.RL_TRAIN_SEED``
only; the learning curve and the recorded evaluation use ``RL_CHECK_SEED``; Table 5 evaluates on
``EVAL_SEED``, which training never sees.

Reward per second of episode (return = minus its integral, true state):

    c = w_pos |p - p_d| + w_psi |wrap(psi - psi_d)| + w_tau |tau / tau_max|^2
        + w_dtau |d tau / tau_max|^2 / T_c          (d tau: change between control updates)
        + w_clear max(0, d_safe - d) / d_safe       (d: clearance to the nearest obstacle)

where (p_d, psi_d) is the reference the policy was given: the layer's corrected one with
avoidance (``usvopt.metrics.tracked_reference_error``, the ``e_rms_track`` error; the heading
correction held the same way), the nominal one without. Rewarding the error to the nominal path
would teach the policy to fight the detours. d is the clearance of ``usvopt.metrics.min_clearance``
(centre distance minus both radii) per step; why a clearance term: controllers/README.md, "RL".

and an episode that diverges (position error > ``divergence_limit``) ends, paying
w_pos * divergence_limit for every remaining second. The error terms are absolute values, not
squares: with squares the initial transient dominates the return and the learned policy settles
for centimetre-level steady errors that squares hardly penalise.

Outputs: ``controllers/data/rl_policy.npz`` (the shipped policy: weights, normalisation, JSON
metadata) and ``results/rl/`` (learning curve png + csv, config.json). Both are checked before
training: an unwritable path, or a file this command did not write (its provenance marker: the
policy's metadata, the folder's config.json) exits 2; the committed policy is replaced only with
``--force``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.apf_wrap import RLAPF
from controllers.base import BaseController
from controllers.rl import DEFAULT_POLICY, N_FEATURES, RL, LinearPolicy
from usvopt import scenarios
from usvopt.metrics import CORRECTION_KEYS, tracked_reference_error
from usvopt.obstacles import MovingObstacle, StaticObstacle
from usvopt.validation import check_int, check_range, check_vector
from usvopt.angles import wrap
from usvopt.model import VesselModel
from usvopt.simulate import simulate

from benchmarks.harness.seeds import RL_CHECK_SEED, RL_TRAIN_SEED

__all__ = ["ARSConfig", "train", "evaluate_policy", "episode_return", "window_obstacles", "main"]


@dataclass(frozen=True, kw_only=True)
class ARSConfig:
    """ARS hyperparameters, environment and reward.

    Attributes
    ----------
    iterations : int
    n_directions : int
        N, directions per iteration.
    top_directions : int
        b <= N, directions used in the update.
    step_size : float
        alpha.
    noise : float
        nu, exploration scale on the (normalised-feature) weights.
    episode : float
        Episode length [s].
    period_steps : int
        Control period in 0.01 s base steps (5: 20 Hz).
    offsets : tuple of float
        Start times along the course [s]; episode k starts at offsets[k % len].
    eval_episodes : int
        Episodes of the learning curve and of the recorded evaluation (RL_CHECK_SEED).
    eval_every : int
        Iterations between learning-curve points.
    seed, eval_seed : int
    avoidance : bool
        Episodes with the scene's obstacles and the policy inside the ``rl-apf`` row's
        avoidance layer (True), or obstacle-free on the nominal reference (False).
    w_pos, w_psi, w_tau, w_dtau, w_clear : float
        Reward weights [1/(m s), 1/(rad s), 1/s, 1, 1/s].
    divergence_limit : float
        [m].
    """

    iterations: int = 800
    n_directions: int = 32
    top_directions: int = 16
    step_size: float = 0.03
    noise: float = 0.03
    episode: float = 40.0
    period_steps: int = 5
    offsets: tuple[float, ...] = (0.0, 31.0, 62.0, 93.0)
    eval_episodes: int = 8
    eval_every: int = 10
    seed: int = RL_TRAIN_SEED
    eval_seed: int = RL_CHECK_SEED
    avoidance: bool = True
    w_pos: float = 10.0
    w_psi: float = 1.0
    w_tau: float = 0.05
    w_dtau: float = 0.01
    w_clear: float = 20.0
    divergence_limit: float = 5.0

    def __post_init__(self):
        check_int(self, "iterations", low=1)
        check_int(self, "n_directions", low=1)
        check_int(self, "top_directions", low=1, high=self.n_directions)
        check_range(self, "step_size", low=0.0, low_open=True)
        check_range(self, "noise", low=0.0, low_open=True)
        check_range(self, "episode", low=0.0, low_open=True)
        check_int(self, "period_steps", low=1)
        check_vector(self, "offsets", size=len(self.offsets), low=0.0)
        if not self.offsets:
            raise ValueError("ARSConfig.offsets must hold at least one start time")
        check_int(self, "eval_episodes", low=1)
        check_int(self, "eval_every", low=1)
        check_int(self, "seed", low=0)
        check_int(self, "eval_seed", low=0)
        if not isinstance(self.avoidance, bool):
            raise ValueError(f"ARSConfig.avoidance must be True or False; got {self.avoidance!r}")
        for w in ("w_pos", "w_psi", "w_tau", "w_dtau", "w_clear"):
            check_range(self, w, low=0.0)
        check_range(self, "divergence_limit", low=0.0, low_open=True)

    def reward_definition(self) -> str:
        ref = ("the avoidance layer's corrected reference, obstacles in the scene" if self.avoidance
               else "the nominal reference, no obstacles")
        return (f"return = -integral of [{self.w_pos:g} |p - p_d| + {self.w_psi:g} |wrap(psi - psi_d)| "
                f"+ {self.w_tau:g} |tau/tau_max|^2 + {self.w_dtau:g} |dtau/tau_max|^2 / T_c"
                + (f" + {self.w_clear:g} max(0, d_safe - d)/d_safe" if self.avoidance else "")
                + f"] dt, (p_d, psi_d) {ref}; "
                f"divergence (> {self.divergence_limit:g} m) pays {self.w_pos:g} * limit per remaining second")


# ---------------------------------------------------------------------- environment
_WORKER: dict = {}


def window_obstacles(layout, offset: float):
    """The obstacle layout seen from ``offset`` seconds into the scene.

    Static obstacles are unchanged; a moving obstacle not yet started starts ``offset`` earlier;
    one under way starts at once from where it is at ``offset`` (its remaining waypoints); one
    that has stopped at its last waypoint becomes a static obstacle there. The jitter ranges
    are kept. Looping obstacles keep their schedule (none in the registered scenes).
    """
    if layout is None or offset == 0.0:
        return layout
    static, moving = list(layout.static), []
    for ob in layout.moving:
        if ob.loop:
            moving.append(ob)
        elif ob.t_start >= offset:
            moving.append(dataclasses.replace(ob, t_start=ob.t_start - offset))
        else:
            wp = np.asarray(ob.waypoints)
            cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
            s = (offset - ob.t_start) * ob.speed
            if s >= cum[-1]:
                static.append(StaticObstacle(position=tuple(wp[-1]), radius=ob.radius, kind=ob.kind))
                continue
            here = ob.path(np.array([offset]))[0][0]
            rest = [tuple(w) for w, c in zip(wp, cum) if c > s]
            moving.append(dataclasses.replace(ob, waypoints=(tuple(here), *rest), t_start=0.0))
    return dataclasses.replace(layout, static=tuple(static), moving=tuple(moving))


def _scenario(cfg: ARSConfig, offset: float):
    """Training scenario: the window from ``offset`` seconds into the scene (cached per worker)."""
    key = (cfg.episode, cfg.divergence_limit, cfg.avoidance, offset)
    sc = _WORKER.get(key)
    if sc is None:
        base = scenarios.make("sports-boundary-v1")
        sc = base.replace(
            obstacles=window_obstacles(base.obstacles, offset) if cfg.avoidance else None,
            duration=cfg.episode, divergence_limit=cfg.divergence_limit,
            reference=dataclasses.replace(base.reference, time_offset=offset),
            initial_error={"position_radius": (0.0, 1.0), "heading_range": 0.5},
        )
        _WORKER[key] = sc
    return sc


class _CandidateRL(RL):
    """The RL tracker around an in-memory policy (zero until :meth:`RL.set_weights`).

    What :class:`_TrainingRLAPF` puts behind the layer, so training needs no policy file.
    """

    def __init__(self, model, dt, **params):
        BaseController.__init__(self, model, dt, **params)
        self._use(LinearPolicy.zeros())


class _TrainingRLAPF(RLAPF):
    """Table 5's ``rl-apf`` (its layer, its APF parameters) around a candidate policy."""

    tracker_name = "benchmarks.training.train_rl:_CandidateRL"


def _controller(cfg: ARSConfig, dt: float):
    """The controller of the episodes: (what simulate steps, the RL tracker inside it)."""
    key = ("ctrl", cfg.period_steps, cfg.avoidance, dt)
    pair = _WORKER.get(key)
    if pair is None:
        if cfg.avoidance:
            outer = _TrainingRLAPF(VesselModel(), dt, tracker={"period_steps": cfg.period_steps})
            pair = (outer, outer.inner)
        else:
            ctrl = RL.from_policy(VesselModel(), dt, LinearPolicy.zeros(), cfg.period_steps)
            pair = (ctrl, ctrl)
        _WORKER[key] = pair
    return pair


def _held(t: np.ndarray, t_ctrl: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-call ``values`` held from each call to the next on the base grid (0 before the first)."""
    j = np.searchsorted(t_ctrl, t + 1e-9, side="right") - 1
    out = np.zeros(len(t))
    out[j >= 0] = np.nan_to_num(values[j[j >= 0]])
    return out


def episode_return(result, cfg: ARSConfig, tau_max: np.ndarray, d_safe: float = 0.5,
                   usv_radius: float = 0.0) -> float:
    """The episode's return from a SimResult (see the module docstring).

    ``d_safe`` and ``usv_radius`` [m] are the scenario's (the clearance term).
    """
    dt = result.dt
    t = result.t[:-1]
    tel = result.telemetry
    psi_d = result.eta_d[:-1, 2]
    if cfg.avoidance and all(k in tel for k in CORRECTION_KEYS):
        delta = np.column_stack([np.asarray(tel[k], dtype=float) for k in CORRECTION_KEYS])
        e = tracked_reference_error(t, result.x[:-1, :2], result.eta_d[:-1, :2], result.t_ctrl, delta)
        psi_d = psi_d + _held(t, np.asarray(result.t_ctrl), np.asarray(tel["apf_delta_psi"], dtype=float))
    else:
        e = result.position_error[:-1]
    epsi = np.abs(wrap(result.x[:-1, 2] - psi_d))
    tn = result.tau / tau_max
    jumps = np.zeros(len(tn))
    jumps[1:] = np.square(np.diff(tn, axis=0)).sum(axis=1)
    T_c = dt * result.period_steps
    cost = (cfg.w_pos * e + cfg.w_psi * epsi + cfg.w_tau * np.square(tn).sum(axis=1)) * dt \
        + cfg.w_dtau * jumps / T_c
    total = float(cost.sum())
    obs_p = result.obstacles.p
    if cfg.avoidance and cfg.w_clear > 0 and len(result.obstacles.radius) and d_safe > 0:
        # Per-step clearance as in usvopt.metrics.min_clearance (which returns its minimum).
        p = result.x[:-1, :2]
        d = np.hypot(obs_p[:, :-1, 0] - p[None, :, 0], obs_p[:, :-1, 1] - p[None, :, 1])
        clear = np.min(d - np.asarray(result.obstacles.radius)[:, None], axis=0) - usv_radius
        total += cfg.w_clear * float(np.maximum(d_safe - clear, 0.0).sum()) * dt / d_safe
    if not result.ok:
        remaining = cfg.episode - (result.t[-1] - result.t[0])
        total += cfg.w_pos * cfg.divergence_limit * max(remaining, 0.0)
    return -total


def _rollout(task):
    """Worker: one episode of a policy; returns (return, count, sum phi, sum phi^2)."""
    cfg, W, w0, mu, std, seed, index, offset = task
    sc = _scenario(cfg, offset)
    outer, rl = _controller(cfg, sc.dt)
    rl.set_weights(W, w0, mu, std)
    stats = [0, np.zeros(N_FEATURES), np.zeros(N_FEATURES)]

    class Recorder:
        period_steps = outer.period_steps

        def reset(self, *, seed=None):
            outer.reset(seed=seed)

        def step(self, obs):
            cmd = outer.step(obs)
            phi = rl.last_features
            stats[0] += 1
            stats[1] += phi
            stats[2] += phi * phi
            return cmd

    res = simulate(sc, Recorder(), seed=seed, index=index)
    return (episode_return(res, cfg, sc.plant.tau_max_array, sc.d_safe, sc.usv_radius),
            stats[0], stats[1], stats[2])


def _offset(cfg: ARSConfig, index: int) -> float:
    return cfg.offsets[index % len(cfg.offsets)]


def evaluate_policy(policy: LinearPolicy, cfg: ARSConfig, *, seed: int, n: int, executor=None) -> np.ndarray:
    """Returns of ``policy`` on episodes 0..n-1 of root ``seed`` (no exploration noise)."""
    tasks = [(cfg, policy.W, policy.w0, policy.mu, policy.std, seed, i, _offset(cfg, i)) for i in range(n)]
    out = (executor.map(_rollout, tasks) if executor is not None else map(_rollout, tasks))
    return np.array([r[0] for r in out])


# ---------------------------------------------------------------------- ARS
def train(cfg: ARSConfig, *, jobs: int = 1, progress=None,
          max_wall: float | None = None) -> tuple[LinearPolicy, dict]:
    """Run ARS V2-t; returns the final policy and the learning record.

    Deterministic for a given config whatever ``jobs``: rollouts are mapped in order and their
    statistics merged in that order. ``max_wall`` [s]: stop after the first iteration that ends
    past it (the record's ``iterations`` says how many ran; the policy is then the one
    ``iterations`` = that number gives).
    """
    P = 3 * N_FEATURES + 3
    theta = np.zeros(P)
    # Direction noise has its own stream, apart from the episodes' SeedSequence children.
    rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(2**31 - 1,)))
    count, s1, s2 = 0, np.zeros(N_FEATURES), np.zeros(N_FEATURES)
    mu, std = np.zeros(N_FEATURES), np.ones(N_FEATURES)
    curve = []
    executor = ProcessPoolExecutor(jobs) if jobs > 1 else None

    def policy_of(th, m, s):
        return LinearPolicy(th[:3 * N_FEATURES].reshape(3, N_FEATURES), th[3 * N_FEATURES:], m, s, {})

    def run(tasks):
        return list(executor.map(_rollout, tasks, chunksize=2) if executor else map(_rollout, tasks))

    t0 = time.perf_counter()
    try:
        for it in range(cfg.iterations + 1):
            stop = it == cfg.iterations or (
                max_wall is not None and it > 0 and time.perf_counter() - t0 > max_wall)
            if it % cfg.eval_every == 0 or stop:
                ret = evaluate_policy(policy_of(theta, mu, std), cfg, seed=cfg.eval_seed,
                                      n=cfg.eval_episodes, executor=executor)
                curve.append({"iteration": it, "episodes": it * 2 * cfg.n_directions,
                              "eval_return_mean": float(ret.mean()), "eval_return_std": float(ret.std()),
                              "wall_s": time.perf_counter() - t0})
                if progress:
                    progress(curve[-1])
            if stop:
                break
            deltas = rng.standard_normal((cfg.n_directions, P))
            tasks = []
            for k in range(cfg.n_directions):
                idx = it * cfg.n_directions + k
                for sign in (1.0, -1.0):
                    th = theta + sign * cfg.noise * deltas[k]
                    tasks.append((cfg, th[:3 * N_FEATURES].reshape(3, N_FEATURES), th[3 * N_FEATURES:],
                                  mu, std, cfg.seed, idx, _offset(cfg, idx)))
            out = run(tasks)
            r = np.array([o[0] for o in out]).reshape(cfg.n_directions, 2)
            top = np.argsort(-np.max(r, axis=1), kind="stable")[:cfg.top_directions]
            sigma_r = np.std(r[top])
            if sigma_r > 0:
                theta = theta + cfg.step_size / (cfg.top_directions * sigma_r) * (
                    (r[top, 0] - r[top, 1]) @ deltas[top])
            for o in out:
                count += o[1]
                s1 += o[2]
                s2 += o[3]
            mu = s1 / count
            std = np.maximum(np.sqrt(np.maximum(s2 / count - mu**2, 0.0)), 1e-4)
    finally:
        if executor is not None:
            executor.shutdown()
    wall = time.perf_counter() - t0
    final = policy_of(theta, mu, std)
    record = {"curve": curve, "train_wall_s": wall, "states_seen": int(count), "iterations": it}
    return final, record


# ---------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.training.train_rl",
                                description="Train the RL-based controller with ARS V2-t.")
    d = ARSConfig()
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--seed", type=int, default=d.seed, help=f"training root seed (default {d.seed})")
    p.add_argument("--directions", type=int, default=d.n_directions)
    p.add_argument("--top", type=int, default=d.top_directions)
    p.add_argument("--episode", type=float, default=d.episode, help="episode length [s]")
    p.add_argument("--no-avoidance", action="store_true",
                   help="the former environment: no obstacles, no avoidance layer, nominal reference")
    p.add_argument("--max-wall", type=float, default=None,
                   help="stop after the first iteration ending past this many seconds; the record "
                        "states the iterations run (rerun with --iterations that number)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    p.add_argument("--policy-out", default=str(DEFAULT_POLICY),
                   help="where to write the policy (the committed default, controllers/data/"
                        "rl_policy.npz, is replaced only with --force)")
    p.add_argument("--out", default="results/rl", help="learning curve and config folder")
    p.add_argument("--force", action="store_true",
                   help="write over files this command did not write (and the committed policy)")
    return p


#: What ``main`` writes into ``--out``; ``config.json`` is the folder's provenance marker.
_OUT_FILES = ("config.json", "learning_curve.csv", "learning_curve.png")


def _check_outputs(args) -> str | None:
    """Why the outputs cannot be written (one line), found before training; or None."""
    from benchmarks.harness.provenance import overwrite_refusal, unwritable, written_by

    policy, out = Path(args.policy_out), Path(args.out)
    marker = out / "config.json"
    why = (unwritable(policy) or unwritable(out, folder=True)
           or overwrite_refusal([policy], "train_rl", force=args.force)
           or overwrite_refusal([out / f for f in _OUT_FILES], "train_rl", force=args.force,
                                ours=lambda f: written_by(f, "train_rl", marker=marker)))
    return f"train_rl: {why}" if why else None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        check_int("train_rl", "--iterations", args.iterations, low=1)
        cfg = ARSConfig(iterations=args.iterations, seed=args.seed, n_directions=args.directions,
                        top_directions=min(args.top, args.directions), episode=args.episode,
                        avoidance=not args.no_avoidance)
        check_int("train_rl", "--jobs", args.jobs, low=1)
        if args.max_wall is not None:
            check_range("train_rl", "--max-wall", args.max_wall, low=0.0, low_open=True)
        why = _check_outputs(args)
        if why:
            raise ValueError(why)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    def progress(pt):  # on stderr, so a background run's log shows the curve as it grows
        print(f"iter {pt['iteration']:4d}  eval return {pt['eval_return_mean']:9.3f} "
              f"+- {pt['eval_return_std']:.3f}  ({pt['wall_s']:.0f} s)", file=sys.stderr, flush=True)

    policy, record = train(cfg, jobs=args.jobs, progress=progress, max_wall=args.max_wall)
    requested = cfg.iterations
    cfg = dataclasses.replace(cfg, iterations=record["iterations"])
    ret = evaluate_policy(policy, cfg, seed=cfg.eval_seed, n=cfg.eval_episodes)
    meta = {
        "algorithm": "ARS V2-t (Mania, Guy & Recht 2018), linear policy, tanh-bounded output",
        "config": dataclasses.asdict(cfg),
        "period_steps": cfg.period_steps,
        "reward": cfg.reward_definition(),
        "iterations": cfg.iterations,
        "iterations_requested": requested,
        "max_wall_s": args.max_wall,
        "train_seed": cfg.seed,
        "eval_seed": cfg.eval_seed,
        "eval_indices": list(range(cfg.eval_episodes)),
        "eval_returns": ret.tolist(),
        "eval_return_mean": float(ret.mean()),
        "train_wall_s": record["train_wall_s"],
        "states_seen": record["states_seen"],
        "features": "controllers/rl.py module docstring",
    }
    _provenance(meta, argv)
    policy = dataclasses.replace(policy, meta=meta)
    policy.save(args.policy_out)
    _write_curve(out, record["curve"], meta)
    print(f"trained {cfg.iterations} iterations in {record['train_wall_s']:.0f} s; "
          f"final eval return {ret.mean():.3f} +- {ret.std():.3f} on {cfg.eval_episodes} episodes "
          f"(seed {cfg.eval_seed}); policy -> {args.policy_out}")
    return 0


def _provenance(meta: dict, argv) -> None:
    from benchmarks.harness.provenance import collect

    prov = collect("benchmarks.training.train_rl", argv)
    meta["provenance"] = prov
    meta["git_revision"] = prov["git"]["revision"] or "unknown"
    meta["git_dirty"] = prov["git"]["dirty"]
    meta["command"] = prov["command"]


def _write_curve(out: Path, curve: list, meta: dict) -> None:
    from usvopt.plotting import new_figure

    with open(out / "learning_curve.csv", "w") as f:
        f.write("iteration,episodes,eval_return_mean,eval_return_std,wall_s\n")
        for c in curve:
            f.write(f"{c['iteration']},{c['episodes']},{c['eval_return_mean']:.6f},"
                    f"{c['eval_return_std']:.6f},{c['wall_s']:.1f}\n")
    fig = new_figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    it = np.array([c["iteration"] for c in curve])
    m = np.array([c["eval_return_mean"] for c in curve])
    s = np.array([c["eval_return_std"] for c in curve])
    ax.plot(it, m, "o-", ms=3, label=f"mean over {meta['config']['eval_episodes']} evaluation episodes")
    ax.fill_between(it, m - s, m + s, alpha=0.25, label="+- 1 std")
    ax.set_xlabel("ARS iteration")
    ax.set_ylabel("episode return [-]")
    ax.set_title(f"ARS V2-t learning curve (train seed {meta['train_seed']}, "
                 f"{meta['config']['n_directions']} directions, {meta['train_wall_s']:.0f} s)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.savefig(out / "learning_curve.png", dpi=130)
    with open(out / "config.json", "w") as f:
        json.dump(meta, f, indent=2, sort_keys=True)


if __name__ == "__main__":
    raise SystemExit(main())
