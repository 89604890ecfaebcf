"""Fair gain tuning of the sliding-mode family: ``python -m benchmarks.training.tune``.

One procedure and one budget for every entry (APTSMC twice, ASMC, NFTSMC, FSMC), in each
condition (``--scenario``, see :data:`CONDITIONS`):

1. Stage 1 - a Latin-hypercube sample (scipy.stats.qmc, seeded) of ``--candidates`` points in
   each controller's search box (log-uniform for gains), plus the hand-set starting point as
   candidate 0, each scored on the same ``--trials`` tuning trials.
2. Stage 2 - the ``--refine`` best candidates are scored on ``--refine-trials`` further trials;
   the winner is the best mean score over all its trials.

Objective (lower is better), per trial, averaged:
``e_rms [m] + W_CH * J_ch [N/s] + W_TS * T_s [s]`` with ``W_CH = 1e-3 m s / N`` and
``W_TS = 2e-3 m / s``: 1 N/s of chattering (total variation of the applied force per second,
``usvopt.metrics.chattering``) costs as much as 1 mm of RMS error, 1 s of settling time as much
as 2 mm; a trial that never settles into the scenario's band counts T_s = its duration (0.24 m
for the 120 s course: not doing the job costs more than any controller's RMS error); a failed
trial scores ``FAIL_SCORE``. e_max is left out: on this course it is the initial offset drawn
by the scenario (0.2-0.6 m), which no controller changes. (Round 1 used e_rms + W_CH J_ch
alone and picked ASMC and FSMC gains that settle in 30-40 s; ``results/tuning/sports-boundary-v1/summary.md``
says why the T_s term was added and how its weight was chosen, before the rerun.)

Conditions (``--scenario``): ``sports-boundary-v1`` (the realistic one, the default: waves,
bias, current, sensor noise, plant perturbation and actuator saturation as registered) or
``sports-boundary-article-v1`` (the article's stated setting: the same draws without sensor
noise and actuator limits, usvopt/scenarios.py), each with ``obstacles=None`` (tracking only;
avoidance is a separate layer, so the obstacle layout does not enter). Same budget, objective
and trials in both. Trials come from ``benchmarks.harness.seeds.TUNE_SEED`` only (indices 0..
for stage 1, the next ones for stage 2); Table 5's ``EVAL_SEED`` is never touched.

What is tuned: each baseline's gains and boundary layer, plus the shared options that act on
its law: the regularisation radius ``delta`` of the fractional reaching powers (APTSMC, NFTSMC:
the only two with such terms) and the adaptation dead-zone (APTSMC, ASMC: the two adaptive
ones). APTSMC has two entries: ``aptsmc`` (Table 5's ``APTSMC-APF`` row, the article's
design) tunes only what the article leaves open (b, sigma, phi, delta, dead-zone) and keeps
T1 = T2 = 1, k1 = k2 = 0.3, a1 = a2 = 2, b1 = b2 = 1 at the article's nominal;
``aptsmc-tuned`` (the ``APTSMC-APF (tuned)`` row, controller ``aptsmc-tuned-apf``) searches all
of its design parameters, T1 and T2 on [0.8, 100] s (log), k1 and k2 on [0.1, 0.9], and the
ratios a1 / b1, a2 / b2 (zeta and xi depend on a and b only through a / b: scaling both by the
same factor leaves eq. 9 and 16 unchanged, so b1 = b2 = 1 and a1, a2 are searched), plus the
five of ``aptsmc``; its candidate 0 is the article's T, kappa, a with the committed realistic
``aptsmc`` winner, in both conditions. The other options are the same for all (sat boundary
layer, freeze while saturated, K_max). NFTSMC and FSMC keep the standard fixed switching gain
(gamma = 0) and tune K.

Writes ``--out`` (default ``results/tuning/<scenario>/``): ``config.json`` (command, seeds,
budget, search spaces, scenario fingerprint, versions, git revision, winners and scores; the
results of entries not in this run's ``--controllers`` are kept from the folder's earlier
config.json when its scenario, budget and objective are the same, each with the revision it ran
at), ``evals.jsonl`` (every (candidate, trial) evaluation; a rerun skips those already there),
``summary.md`` (winners, and the spread of each entry's stage-1 scores over its box); and with
``--write-defaults`` the winners to the condition's data folder (:data:`CONDITIONS`:
``controllers/data/<name>.json`` for the realistic condition, which the controllers load as
their defaults; ``controllers/data/article/<name>.json`` for the article's, which
``benchmarks.harness.rows.tuned_params`` gives the rows in that condition). Before any run, a
file there that another command wrote
(its provenance marker: the folder's config.json, or tune's records in evals.jsonl), and every
committed default in ``controllers/data``, make it exit 2 unless ``--force`` is given.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import seeds
from benchmarks.harness.provenance import collect, finish, write_json

__all__ = ["SPACES", "BASE", "HAND", "W_CH", "W_TS", "FAIL_SCORE", "score", "main",
           "build_parser", "candidates", "scenario"]

#: Weight of J_ch in the objective [m s / N].
W_CH = 1e-3
#: Weight of T_s in the objective [m / s] (an unsettled trial counts T_s = its duration).
W_TS = 2e-3
#: Score of a failed (diverged, non-finite) trial [m].
FAIL_SCORE = 10.0
SCENARIO_ID = "sports-boundary-v1"
#: Tuning conditions: scenario id -> the subfolder of controllers/data holding its tuned
#: defaults ("" = controllers/data itself, the controllers' own defaults).
CONDITIONS: dict[str, str] = {"sports-boundary-v1": "", "sports-boundary-article-v1": "article"}
#: Entries that are not registry names -> the controller they tune.
CONTROLLER: dict[str, str] = {"aptsmc-tuned": "aptsmc"}

#: Search boxes: name -> {param: (low, high, scale)}; scale "log" or "lin".
SPACES: dict[str, dict[str, tuple[float, float, str]]] = {
    # sigma: from 1e-2, where zeta's inner slope * dt is 0.53 at T1 = 1 s and 1.06 at T1 = 0.5 s
    # (the sampled loop rings from about 1.8 on, see results/predefined_time/; the slope scales
    # with 1 / T1, so the default must survive the Table 4 sweep and the T grid), to the
    # scenario's settling band 0.1 m (a wider neighbourhood would make Theorem 1 vacuous for T_s).
    # delta (regularisation of the fractional reaching powers) and adapt_deadzone, both in units
    # of s, over the range of s's noise (mm/s to ~0.5 m/s, benchmarks.studies.smc_noise) and beyond.
    "aptsmc": {"b": (0.01, 10.0, "log"), "sigma": (1e-2, 0.1, "log"), "phi": (1e-3, 1.0, "log"),
               "delta": (1e-3, 1.0, "log"), "adapt_deadzone": (1e-3, 1.0, "log")},
    # All of APTSMC's design parameters. T from 0.8 s (0.3 s no longer settles at h = 0.01 s,
    # controllers/aptsmc.py) to 100 s, log; kappa inside (0, 1) away from the ends, where
    # 1 / kappa blows c up (kappa -> 0) or the fractional power becomes linear (kappa -> 1);
    # a / b (the only way a and b enter) a factor 8 either side of the article's 2.
    "aptsmc-tuned": {"T1": (0.8, 100.0, "log"), "T2": (0.8, 100.0, "log"),
                     "k1": (0.1, 0.9, "lin"), "k2": (0.1, 0.9, "lin"),
                     "a1": (0.25, 16.0, "log"), "a2": (0.25, 16.0, "log"),
                     "b": (0.01, 10.0, "log"), "sigma": (1e-2, 0.1, "log"),
                     "phi": (1e-3, 1.0, "log"), "delta": (1e-3, 1.0, "log"),
                     "adapt_deadzone": (1e-3, 1.0, "log")},
    "asmc": {"lam": (0.1, 3.0, "log"), "k": (0.1, 10.0, "log"), "gamma": (0.01, 10.0, "log"),
             "phi": (1e-3, 1.0, "log"), "adapt_deadzone": (1e-3, 1.0, "log")},
    "nftsmc": {"alpha": (0.1, 10.0, "log"), "beta": (0.1, 10.0, "log"), "g2": (1.1, 1.9, "lin"),
               "k1": (0.1, 10.0, "log"), "k2": (0.01, 1.0, "log"), "K": (1e-3, 0.3, "log"),
               "phi": (1e-3, 1.0, "log"), "delta": (1e-3, 1.0, "log")},
    "fsmc": {"l1": (0.1, 3.0, "log"), "l2": (0.01, 3.0, "log"), "alpha": (0.1, 0.9, "lin"),
             "k": (0.1, 10.0, "log"), "K": (1e-3, 0.3, "log"), "phi": (1e-3, 1.0, "log")},
}

_OPTIONS = {"boundary": "sat", "adapt_deadzone": 0.0, "adapt_leakage": 0.0, "adapt_freeze": True,
            "K_max": [0.1, 0.1, 0.5], "period_steps": 1}
# delta has no effect on the linear reaching laws of ASMC and FSMC; fixed so their runs'
# parameters do not depend on a default.
_NO_DELTA = {"delta": 0.05}

#: Fixed (not tuned) parameters, given explicitly so a rerun never depends on earlier winners.
BASE: dict[str, dict] = {
    "aptsmc": {"T1": 1.0, "T2": 1.0, "k1": 0.3, "k2": 0.3, "a1": 2.0, "a2": 2.0, "b1": 1.0,
               "b2": 1.0, "K0": 0.0, **_OPTIONS},
    "aptsmc-tuned": {"b1": 1.0, "b2": 1.0, "K0": 0.0, **_OPTIONS},
    "asmc": {"K0": 0.0, **_OPTIONS, **_NO_DELTA},
    "nftsmc": {"g1": 2.0, "rho": 0.5, "gamma": 0.0, **_OPTIONS},
    "fsmc": {"gamma": 0.0, "memory": 5.0, **_OPTIONS, **_NO_DELTA},
}

#: Predefined-time constants T1 = T2 of the APTSMC diagnostic (not used for the defaults).
DIAGNOSTIC_T = (1.0, 2.0, 5.0, 10.0, 20.0)

#: Hand-set starting points (candidate 0).
HAND: dict[str, dict] = {
    "aptsmc": {"b": 0.1, "sigma": 0.02, "phi": 0.05, "delta": 0.05, "adapt_deadzone": 0.0},
    # The article's T, kappa, a with the realistic aptsmc winner (controllers/data/aptsmc.json,
    # results/tuning/sports-boundary-v1/), written out so a rerun does not depend on that file.
    "aptsmc-tuned": {"T1": 1.0, "T2": 1.0, "k1": 0.3, "k2": 0.3, "a1": 2.0, "a2": 2.0,
                     "b": 0.02989, "sigma": 0.01003, "phi": 0.006232, "delta": 0.05854,
                     "adapt_deadzone": 0.07093},
    "asmc": {"lam": 0.5, "k": 1.0, "gamma": 0.1, "phi": 0.05, "adapt_deadzone": 0.0},
    "nftsmc": {"alpha": 1.0, "beta": 1.0, "g2": 1.5, "k1": 0.5, "k2": 0.1, "K": 0.01, "phi": 0.05,
               "delta": 0.05},
    "fsmc": {"l1": 0.5, "l2": 0.1, "alpha": 0.5, "k": 1.0, "K": 0.01, "phi": 0.05},
}


def scenario(duration: float | None = None, scenario_id: str = SCENARIO_ID):
    """The tuning scenario of a condition (obstacles removed; optionally shortened)."""
    from usvopt import scenarios

    kw = {"obstacles": None}
    if duration is not None:
        kw["duration"] = duration
    return scenarios.make(scenario_id, **kw)


def data_dir(scenario_id: str) -> Path:
    """The folder of a condition's tuned defaults (:data:`CONDITIONS`)."""
    from benchmarks.harness.provenance import COMMITTED_DATA

    sub = CONDITIONS[scenario_id]
    return COMMITTED_DATA / sub if sub else COMMITTED_DATA


def candidates(name: str, n: int, seed: int) -> list[dict]:
    """Candidate 0 (hand-set) plus ``n`` Latin-hypercube points of ``SPACES[name]``."""
    from scipy.stats import qmc

    space = SPACES[name]
    keys = list(space)
    # One stream per controller, derived from the root seed (adding a controller changes none).
    sub = int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")
    u = qmc.LatinHypercube(d=len(keys), seed=np.random.default_rng([seed, sub])).random(n)
    out = [dict(HAND[name])]
    for row in u:
        c = {}
        for k, ui in zip(keys, row):
            lo, hi, scale = space[k]
            v = lo * (hi / lo) ** ui if scale == "log" else lo + (hi - lo) * ui
            c[k] = float(f"{v:.4g}")
        out.append(c)
    return out


def score(m: dict | None, duration: float) -> float:
    """Objective of one trial's metrics (None: failed); ``duration`` [s] is the run's length,
    the T_s of a trial that never settles."""
    if m is None or not all(math.isfinite(m[k]) for k in ("e_rms", "j_ch")):
        return FAIL_SCORE
    ts = m["ts"] if math.isfinite(m["ts"]) else duration
    return float(m["e_rms"] + W_CH * m["j_ch"] + W_TS * ts)


def _means(ok: list[dict]) -> dict:
    """Means of the metrics over successful trials; T_s over the settled ones only (NaN if none),
    with the settled fraction beside it."""
    if not ok:
        return {}
    out = {k: float(np.nanmean([m[k] for m in ok])) for k in ("e_rms", "e_max", "j_ch", "saturated")}
    ts = [m["ts"] for m in ok if math.isfinite(m["ts"])]
    out["ts"] = float(np.mean(ts)) if ts else float("nan")
    out["settled"] = len(ts) / len(ok)
    return out


_SC_CACHE: dict = {}


def _evaluate(task: tuple) -> dict:
    """Worker: one (controller, params, trial) run -> metrics record."""
    import controllers
    from usvopt import metrics
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    name, cid, params, index, duration, sid = task
    sc = _SC_CACHE.get((duration, sid))
    if sc is None:
        sc = _SC_CACHE[(duration, sid)] = scenario(duration, sid)
    t0 = time.perf_counter()
    ctrl = controllers.make(CONTROLLER.get(name, name), VesselModel(), sc.dt, **params)
    res = simulate(sc, ctrl, seed=seeds.TUNE_SEED, index=index)
    m = metrics.evaluate(res, sc) if res.ok else None
    if m is not None:
        # Fraction of control steps whose command exceeded the limits (SMC telemetry).
        m["saturated"] = float(np.nanmean(res.telemetry["saturated"])) if "saturated" in res.telemetry else float("nan")
    return {"controller": name, "candidate": cid, "key": _key(name, params, index, duration, sid),
            "index": index, "params": params, "status": res.status,
            "metrics": None if m is None else {k: m[k] for k in ("e_rms", "e_max", "ts", "settled", "j_ch", "j_tau", "saturated", "compute_ms_mean")},
            "score": score(m, sc.duration), "wall_s": time.perf_counter() - t0}


def code_hash() -> str:
    """Hash of the library and controller sources: cached evaluations of other code are redone."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for f in sorted([*root.glob("usvopt/*.py"), *root.glob("controllers/*.py")]):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


_CODE = code_hash()


def _key(name: str, params: dict, index: int, duration: float | None,
         scenario_id: str = SCENARIO_ID) -> str:
    blob = json.dumps([name, params, index, duration, scenario_id, _CODE], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.training.tune", description=__doc__.split("\n")[0])
    p.add_argument("--controllers", default="aptsmc,aptsmc-tuned,asmc,nftsmc,fsmc",
                   help="comma-separated subset of: " + ", ".join(SPACES))
    p.add_argument("--candidates", type=int, default=40, help="Latin-hypercube points per controller")
    p.add_argument("--trials", type=int, default=3, help="tuning trials per candidate (stage 1)")
    p.add_argument("--refine", type=int, default=5, help="best candidates re-scored in stage 2")
    p.add_argument("--refine-trials", type=int, default=6, help="extra trials per refined candidate")
    p.add_argument("--duration", type=float, default=None, help="shorten the scenario [s]")
    p.add_argument("--scenario", default=SCENARIO_ID,
                   help="tuning condition, one of: " + ", ".join(CONDITIONS))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=None, help="output folder (default results/tuning/<scenario>)")
    p.add_argument("--write-defaults", action="store_true",
                   help="write the winners to the condition's controllers/data folder "
                        "(<name>.json; article/<name>.json for the article's condition)")
    p.add_argument("--verify", type=int, default=2,
                   help="stage-1 trials of each kept earlier winner re-evaluated (bit for bit) "
                        "before its result is kept")
    p.add_argument("--verify-rtol", type=float, default=1e-9,
                   help="largest relative score difference of a re-evaluated trial for which "
                        "the earlier result is kept (records made on another host differ in "
                        "the last bits of NumPy's trigonometry, see usvopt/scenarios.py)")
    p.add_argument("--diagnostic", action="store_true",
                   help="also run the APTSMC T1 = T2 = T diagnostic (superseded by aptsmc-tuned)")
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 2 candidates x 1 trial, 1 refined x 1 trial, 10 s scenario")
    p.add_argument("--force", action="store_true",
                   help="write over files this command did not write (needed with "
                        "--write-defaults: controllers/data holds the committed defaults)")
    return p


def _tune_log(path: Path) -> bool:
    """Whether ``evals.jsonl`` holds this command's records (its first line is one)."""
    try:
        with open(path) as fh:
            rec = json.loads(fh.readline())
    except (OSError, ValueError):
        return False
    return isinstance(rec, dict) and {"key", "score", "controller"} <= set(rec)


def _check_outputs(out: Path, names: list[str], write_defaults: bool, force: bool,
                   scenario_id: str = SCENARIO_ID) -> str | None:
    """Why the outputs cannot be written (one line), found before any run; or None."""
    from benchmarks.harness.provenance import overwrite_refusal, unwritable, written_by

    marker = out / "config.json"

    def ours(f: Path) -> bool:
        return written_by(f, "tune", marker=marker) or (f.name == "evals.jsonl" and _tune_log(f))

    files = [out / f for f in ("config.json", "summary.md", "evals.jsonl")]
    why = unwritable(out, folder=True) or overwrite_refusal(files, "tune", force=force, ours=ours)
    if why is None and write_defaults:
        data = data_dir(scenario_id)
        why = (unwritable(data, folder=True)
               or overwrite_refusal([data / f"{n}.json" for n in names], "tune", force=force))
    return why


def _run(tasks, workers, done, log_path):
    """Evaluate tasks not in ``done`` (dict key -> record), appending each to the log."""
    todo = [t for t in tasks if _key(t[0], t[2], t[3], t[4], t[5]) not in done]
    if not todo:
        return
    with open(log_path, "a") as log:
        if workers > 1:
            with mp.get_context("fork").Pool(workers) as pool:
                for rec in pool.imap_unordered(_evaluate, todo):
                    done[rec["key"]] = rec
                    log.write(json.dumps(rec) + "\n")
                    log.flush()
        else:
            for t in todo:
                rec = _evaluate(t)
                done[rec["key"]] = rec
                log.write(json.dumps(rec) + "\n")
                log.flush()


def _prior_results(out: Path, cfg: dict) -> tuple[dict, dict]:
    """Results (and the APTSMC diagnostic) of the folder's earlier config.json that this run
    may keep: those of a run with the same scenario (id, overrides), seeds, budget and
    objective; each result
    carries the revision it ran at (``run``). :func:`main` keeps one only if its winner's
    re-evaluated trials reproduce its records bit for bit (the fingerprint alone cannot tell:
    its hashing changed, b533ae3, without the definition changing)."""
    try:
        prior = json.loads((out / "config.json").read_text())
    except (OSError, ValueError):
        return {}, {}
    same = all(prior.get(k) == cfg[k] for k in ("objective", "seed")) and (
        all(prior.get("scenario", {}).get(k) == cfg["scenario"][k] for k in ("id", "overrides"))
        and {k: v for k, v in prior.get("budget", {}).items() if k != "workers"}
        == {k: v for k, v in cfg["budget"].items() if k != "workers"})
    if not same:
        return {}, {}
    run = {k: prior.get(k) for k in ("command", "git_revision", "code_hash")}
    kept = {n: {"run": r.get("run", run), **{k: v for k, v in r.items() if k != "run"}}
            for n, r in prior.get("results", {}).items() if n in SPACES}
    return kept, prior.get("aptsmc_T_diagnostic") or {}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    bad = [n for n in names if n not in SPACES]
    if bad:
        parser.exit(2, f"tune: unknown controller {bad[0]!r}; choose from {', '.join(SPACES)}\n")
    sid = args.scenario
    if sid not in CONDITIONS:
        parser.exit(2, f"tune: unknown --scenario {sid!r}; choose from {', '.join(CONDITIONS)}\n")
    if args.quick:
        args.candidates, args.trials, args.refine, args.refine_trials = 2, 1, 1, 1
        args.duration = args.duration or 10.0
    for flag in ("candidates", "trials", "refine", "refine_trials", "workers"):
        if getattr(args, flag) < (0 if flag == "refine_trials" else 1):
            parser.exit(2, f"tune: --{flag.replace('_', '-')} must be a positive integer\n")
    out = Path(args.out if args.out is not None else f"results/tuning/{sid}")
    why = _check_outputs(out, names, args.write_defaults, args.force, sid)
    if why:
        parser.exit(2, f"tune: {why}\n")
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "evals.jsonl"
    done: dict[str, dict] = {}
    if log_path.exists():
        for line in log_path.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                done[rec["key"]] = rec

    t_start = time.perf_counter()
    info = collect("benchmarks.training.tune", argv)      # git revision of the code being tuned
    dur = args.duration
    stage1 = list(range(args.trials))
    stage2 = list(range(args.trials, args.trials + args.refine_trials))
    cands = {n: candidates(n, args.candidates, seeds.TUNE_SEED) for n in names}
    full = {n: [{**BASE[n], **c} for c in cands[n]] for n in names}
    tasks = [(n, i, p, k, dur, sid) for n in names for i, p in enumerate(full[n]) for k in stage1]
    _run(tasks, args.workers, done, log_path)

    def rec(n, p, k):
        return done[_key(n, p, k, dur, sid)]

    def mean_score(n, i, trials):
        return float(np.mean([rec(n, full[n][i], k)["score"] for k in trials]))

    best = {}
    for n in names:
        s1 = [mean_score(n, i, stage1) for i in range(len(full[n]))]
        best[n] = [int(i) for i in np.argsort(s1, kind="stable")[:args.refine]]
    tasks = [(n, i, full[n][i], k, dur, sid) for n in names for i in best[n] for k in stage2]
    _run(tasks, args.workers, done, log_path)

    run = {"command": info.get("command"), "git_revision": info.get("git_revision"),
           "code_hash": _CODE}
    summary = {}
    for n in names:
        allk = stage1 + stage2
        ranked = sorted(best[n], key=lambda i: (mean_score(n, i, allk), i))
        win = ranked[0]
        recs = [rec(n, full[n][win], k) for k in allk]
        ok = [r["metrics"] for r in recs if r["metrics"] is not None]
        summary[n] = {
            "run": run, "winner": win, "params": cands[n][win], "full_params": full[n][win],
            "score": mean_score(n, win, allk),
            "hand_score_stage1": mean_score(n, 0, stage1),
            "stage1_scores": [mean_score(n, i, stage1) for i in range(len(full[n]))],
            "refined": {str(i): mean_score(n, i, allk) for i in best[n]},
            "failed_trials": sum(r["metrics"] is None for r in recs),
            "mean_metrics": _means(ok),
        }
    diagnostic = {}
    if "aptsmc" in names and args.diagnostic and not args.quick:
        # How far the article's T1 = T2 = 1 is from what the tuning scenario would pick: the
        # winner with T1 = T2 = T on the stage-1 trials. Reported only; the defaults keep T = 1.
        win = full["aptsmc"][summary["aptsmc"]["winner"]]
        diag = {T: {**win, "T1": T, "T2": T} for T in DIAGNOSTIC_T}
        _run([("aptsmc", -1, p, k, dur, sid) for p in diag.values() for k in stage1],
             args.workers, done, log_path)
        for T, p in diag.items():
            recs = [rec("aptsmc", p, k) for k in stage1]
            ok = [r["metrics"] for r in recs if r["metrics"] is not None]
            diagnostic[str(T)] = {"score": float(np.mean([r["score"] for r in recs])), **_means(ok)}
        # At T = 1 every candidate saturates, so the winner's options are picked from a flat
        # landscape and need not suit another T: also re-run stage 1 (same candidates, same
        # trials) at each T and report its best, i.e. what the design can do at that T.
        retune = {T: [{**c, "T1": T, "T2": T} for c in full["aptsmc"]] for T in DIAGNOSTIC_T if T != 1.0}
        _run([("aptsmc", i, c, k, dur, sid) for cs in retune.values() for i, c in enumerate(cs)
              for k in stage1], args.workers, done, log_path)
        for T, cs in retune.items():
            s1 = [float(np.mean([rec("aptsmc", c, k)["score"] for k in stage1])) for c in cs]
            i = int(np.argmin(s1))
            ok = [rec("aptsmc", cs[i], k)["metrics"] for k in stage1]
            diagnostic[str(T)]["retuned"] = {"candidate": i, "params": cands["aptsmc"][i],
                                             "score": s1[i], **_means([m for m in ok if m is not None])}
    wall = time.perf_counter() - t_start

    sc = scenario(dur, sid)
    config = {
        **info,
        "seed": {"TUNE_SEED": seeds.TUNE_SEED, "stage1_trials": stage1, "stage2_trials": stage2},
        "budget": {"candidates": args.candidates + 1, "trials": args.trials, "refine": args.refine,
                   "refine_trials": args.refine_trials, "workers": args.workers,
                   "runs_per_controller": (args.candidates + 1) * args.trials + args.refine * args.refine_trials},
        "objective": (f"mean over trials of e_rms + {W_CH:g} * j_ch + {W_TS:g} * T_s (T_s = duration "
                      f"if not settled); failed trial = {FAIL_SCORE:g}"),
        "scenario": {"id": sid, "overrides": {"obstacles": None, "duration": dur},
                     "fingerprint": sc.fingerprint(), "noise": sc.noise is not None,
                     "saturation": bool(sc.saturation)},
        "code_hash": _CODE,
    }
    kept, kept_diag = _prior_results(out, config)
    kept = {n: r for n, r in kept.items() if n not in names}
    for n in list(kept):
        if kept[n]["run"].get("code_hash") == _CODE:
            continue            # run by this code: its records are this code's
        # Re-evaluate the kept winner's first trials now; keep it only if they reproduce.
        p, ks = kept[n]["full_params"], stage1[:args.verify]
        old = {r["index"]: r for r in done.values()
               if r["controller"] == n and r["params"] == p and r["index"] in ks
               and r["key"] != _key(n, p, r["index"], dur, sid)}   # records of the earlier run
        _run([(n, kept[n]["winner"], p, k, dur, sid) for k in ks], args.workers, done, log_path)
        rel = [abs(rec(n, p, k)["score"] - old[k]["score"]) / abs(old[k]["score"])
               if k in old else math.inf for k in ks]
        if ks and max(rel) <= args.verify_rtol:
            kept[n]["verified"] = {"trials": ks, "code_hash": _CODE,
                                   "max_rel_score_diff": max(rel), "rtol": args.verify_rtol}
        else:
            print(f"tune: {n}'s earlier result does not reproduce (trials {ks}, relative score "
                  f"difference up to {max(rel, default=math.inf):.3g} > {args.verify_rtol:g}); "
                  "dropped, rerun it", file=sys.stderr)
            del kept[n]
    order = [n for n in SPACES if n in names or n in kept]
    results = {n: summary[n] if n in summary else kept[n] for n in order}
    config.update({
        "spaces": {n: SPACES[n] for n in order}, "base": {n: BASE[n] for n in order},
        "hand": {n: HAND[n] for n in order}, "results": results,
        "aptsmc_T_diagnostic": diagnostic or ({} if "aptsmc" in names else kept_diag),
        "wall_time_s": wall,
    })
    write_json(out / "config.json", finish(config))
    _write_summary(out / "summary.md", config, order)
    if args.write_defaults:
        data = data_dir(sid)
        data.mkdir(parents=True, exist_ok=True)
        for n in names:
            write_json(data / f"{n}.json", {
                "controller": CONTROLLER.get(n, n), "params": summary[n]["params"],
                "condition": sid,
                "source": f"python -m benchmarks.training.tune ({out.as_posix()}/config.json)",
                "score": summary[n]["score"], "git_revision": config["git_revision"],
            })
    for n in names:
        print(f"{n}: winner {summary[n]['winner']} {summary[n]['params']} score {summary[n]['score']:.4f} "
              f"(hand {summary[n]['hand_score_stage1']:.4f})")
    print(f"wrote {out} in {wall:.0f} s")
    return 0


#: Why the objective is what it is (written into summary.md; chosen before the rerun).
OBJECTIVE_NOTE = """\
Why this objective. Round 1 tuned on e_rms + 1e-3 J_ch alone. Its ASMC and FSMC winners settle
in 30-40 s on the tuning trials: a gain set that feeds less noise to the thrusters by tracking
lazily scores well, because the slow tail just above the 0.1 m band adds little to a 120 s RMS.
Settling time is a Table 5 column and what a user of a course-keeping controller notices first,
so the objective now prices it explicitly, once, for all four controllers, with the weight fixed
before the rerun: W_TS = 2e-3 m/s, 1 s of T_s as much as 2 mm of RMS error or 2 N/s of
chattering. The scale: the fastest a 2 N thruster can move the 26 kg hull across the largest
initial offset (0.6 m) and stop is about 2 sqrt(0.6 / 0.078) = 5.6 s, so settling in 5-10 s is
achievable and costs 0.01-0.02; a 40 s settling costs 0.08, about a good controller's whole RMS
error; a trial that never settles (T_s := the 120 s duration) costs 0.24 m, more than twice the
RMS error of a run sitting on the edge of the 0.1 m band - failing the tracking task must not be
cheaper than tracking. e_max stays out: on this course it is the initial offset drawn by the
scenario (0.39 m for all four round-1 winners, within 2 %), which no controller changes. The
J_ch weight (1e-3 m s/N) is kept, so the two rounds differ in this term only.
"""


def _write_summary(path: Path, cfg: dict, names: list[str]) -> None:
    b = cfg["budget"]
    sc = cfg["scenario"]
    setting = ("sensor noise and actuator limits as registered (the realistic condition)"
               if sc.get("noise", True) and sc.get("saturation", True) else
               f"sensor noise {'on' if sc.get('noise') else 'off'}, actuator limits "
               f"{'on' if sc.get('saturation') else 'off'} (the article's stated setting)")
    lines = [
        f"# Gain tuning of the sliding-mode family: `{sc['id']}`",
        "",
        f"Command: `{cfg['command']}` (git {cfg['git_revision']}, {cfg['wall_time_s']:.0f} s wall "
        "on a shared 2-core machine; an entry this command kept from an earlier run of the same "
        "protocol names its own run below). Where the tuning of the other rows (MPC, RL) is "
        "stated: `results/tuning/README.md`.",
        "",
        f"Scenario `{sc['id']}` (fingerprint {sc['fingerprint']}): {setting}, without "
        "obstacles: tracking only, so a later refinement of the obstacle layout does not affect it. "
        f"Trials from TUNE_SEED = {cfg['seed']['TUNE_SEED']} only: stage 1 indices "
        f"{cfg['seed']['stage1_trials']}, stage 2 indices {cfg['seed']['stage2_trials']}.",
        "",
        f"Budget, the same for every controller: {b['candidates']} candidates (hand-set start + "
        f"{b['candidates'] - 1} Latin-hypercube points) x {b['trials']} trials, then the best "
        f"{b['refine']} x {b['refine_trials']} more trials ({b['runs_per_controller']} runs each).",
        "",
        f"Objective: {cfg['objective']} (lower is better).",
        "",
        OBJECTIVE_NOTE,
        "| controller | tuned parameters | score | hand-set score (stage 1) | e_rms [m] | e_max [m] | T_s [s] (settled) | J_ch [N/s] | saturated steps | failed trials |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in names:
        r = cfg["results"][n]
        mm = r["mean_metrics"]
        par = ", ".join(f"{k} = {v:g}" for k, v in r["params"].items())
        lines.append(
            f"| {n} | {par} | {r['score']:.4f} | {r['hand_score_stage1']:.4f} | "
            f"{mm.get('e_rms', float('nan')):.4f} | {mm.get('e_max', float('nan')):.3f} | "
            f"{mm.get('ts', float('nan')):.2f} ({100 * mm.get('settled', 0.0):.0f}%) | "
            f"{mm.get('j_ch', float('nan')):.1f} | {100 * mm.get('saturated', float('nan')):.0f}% | {r['failed_trials']} |"
        )
    diag = cfg.get("aptsmc_T_diagnostic") or {}
    if diag:
        lines += ["", "Diagnostic (not used for the defaults): APTSMC's winner with T1 = T2 = T on the "
                  "stage-1 trials, to show what T the article's design needs on CyberShip II's "
                  "actuators (2 N, 1.5 N, 1.5 N m) under this scene's sensor noise. Where the noise "
                  "enters, term by term: `results/smc_noise/` (`python -m benchmarks.studies.smc_noise`).", "",
                  "'winner's options': the T = 1 winner with T1 = T2 = T; 'options re-tuned at T': the "
                  "best of the same stage-1 candidates and trials run at T1 = T2 = T.", "",
                  "| T1 = T2 [s] | options | score | e_rms [m] | T_s [s] (settled) | J_ch [N/s] | saturated steps |",
                  "|---|---|---|---|---|---|---|"]

        def row(T, what, d):
            return (f"| {float(T):g} | {what} | {d['score']:.4f} | {d.get('e_rms', float('nan')):.4f} | "
                    f"{d.get('ts', float('nan')):.2f} ({100 * d.get('settled', 0.0):.0f}%) | "
                    f"{d.get('j_ch', float('nan')):.1f} | {100 * d.get('saturated', float('nan')):.0f}% |")

        for T, d in diag.items():
            lines.append(row(T, "winner's", d))
            if "retuned" in d:
                r = d["retuned"]
                par = ", ".join(f"{k} = {v:g}" for k, v in r["params"].items())
                lines.append(row(T, f"re-tuned at T (candidate {r['candidate']}: {par})", r))
    lines += ["", "Metrics are means over the winner's stage 1 + stage 2 trials (T_s over the settled "
              "ones).", "",
              "## Spread of the scores over each box", "",
              "The stage-1 score of every candidate (hand-set + Latin-hypercube points, the same "
              "trials for all): how much each entry's parameters matter on this scene. A narrow "
              "spread means the searched parameters barely move the objective; a wide one that "
              "the box holds both poor and good designs and the search had something to find.", "",
              "| entry | dimensions | min | median | max | max / min | failed candidates | hand-set | run |",
              "|---|---|---|---|---|---|---|---|---|"]
    for n in names:
        r = cfg["results"][n]
        s1 = np.asarray(r["stage1_scores"], float)
        run = r.get("run") or {}
        kept = bool(run) and (run.get("git_revision"), run.get("command")) != (
            cfg["git_revision"], cfg["command"])
        rv = (f"kept: {run.get('command')} at git {str(run.get('git_revision'))[:10]}"
              + (f", re-evaluated (relative score difference <= {r['verified']['rtol']:g})"
                 if r.get("verified") else "")) if kept else "this run"
        lines.append(f"| {n} | {len(cfg['spaces'][n])} | {s1.min():.4f} | {float(np.median(s1)):.4f} | "
                     f"{s1.max():.4f} | {s1.max() / s1.min():.3g} | "
                     f"{int(np.sum(s1 >= FAIL_SCORE))} of {s1.size} | {s1[0]:.4f} | {rv} |")
    lines += ["", "Search boxes:", ""]
    for n in names:
        box = ", ".join(f"{k} in [{lo:g}, {hi:g}] ({sc})" for k, (lo, hi, sc) in cfg["spaces"][n].items())
        fixed = {k: v for k, v in cfg["base"][n].items() if k not in cfg["spaces"][n]}
        lines.append(f"- {n}: {box}; fixed: " + ", ".join(f"{k} = {v}" for k, v in fixed.items()))
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
