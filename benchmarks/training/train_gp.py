"""Train the GP residual model of ``gpmpc``: collect data, fit, check on held-out runs.

    python -m benchmarks.training.train_gp                      # both variants, commits-ready outputs
    python -m benchmarks.training.train_gp --variant set-a      # one variant
    python -m benchmarks.training.train_gp --quick              # a small smoke run into out/gpmpc-quick

Variants (the scenario the data come from; the controllers' nominal model is Set B always):

``table5``
    ``sports-boundary-v1`` as Table 5 runs it: per-trial random hydrodynamic perturbation
    (+-20 % damping, +-10 % added mass, zero mean), JONSWAP waves, bias and current with a
    random direction per trial, sensor noise. Its model is the default of ``gpmpc``.
``set-a``
    The same scenario with the true plant = Set A (Skjetne et al. 2004; Y_r, N_v, N_vv, Y_v
    differ from Set B), everything else as above: a structured mismatch a GP can learn.

Data (:class:`Collector`): closed-loop runs on the plant with an excitation (a first-order
filtered Gaussian force added to the command, seeded by the trial), from two controllers:
``ctpd`` at 10 Hz (cheap, 120 s runs, wide excitation, for coverage) and ``nmpc`` (30 s runs, the
closed loop ``gpmpc`` will resemble; its wall-time cap raised so that only the iteration cap
binds and the data do not depend on machine load). Training trials come from
``benchmarks.harness.seeds.GP_TRAIN_SEED``, held-out trials from ``GP_VALID_SEED``; collector j uses
trial indices ``offset_j + i``. Features and targets: :func:`usvopt.gp.transitions`
(midpoint estimator, measurements only). The fit: :class:`usvopt.gp.GPResidual` with the run
index as ``groups``.

Outputs
-------
``<model-dir>/gp_residual[_set_a].npz + .json``
    The fitted model (plain arrays + JSON with seeds and data provenance); ``gpmpc`` loads it.
``<out>/<variant>/prediction_error.md`` and ``.csv``
    Held-out one-step prediction error per channel, nominal vs nominal + GP, against the true
    residual, its plant-model part and the measured targets; per collector and pooled.
``<out>/<variant>/residual.png``
    Learned vs true residual on a held-out run (time series and scatter per channel).
``<out>/<variant>/config.json``
    Command line, configuration, scenario fingerprint, data sizes, fitted hyperparameters,
    timings, package versions, git revision.

Deterministic for a fixed seed: the same command gives the same model bit for bit (the fit
runs single-threaded; the only wall-clock dependence, the NMPC's wall-time cap, is set out of
reach).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from usvopt.interface import Command, Observation

from benchmarks.harness import provenance
from benchmarks.harness.seeds import GP_TRAIN_SEED, GP_VALID_SEED

__all__ = [
    "Excitation", "Collector", "TrainConfig", "VARIANTS", "MODEL_FILES", "default_config",
    "quick_config", "collect", "train", "evaluate", "main", "build_parser", "scenario_for",
]

MODULE = "benchmarks.training.train_gp"
#: Variant -> overrides of ``sports-boundary-v1`` (JSON-able, so they go into config.json).
VARIANTS = ("table5", "set-a")
#: Variant -> model file stem (in the model directory; ``controllers.gpmpc.MODELS``).
MODEL_FILES = {"table5": "gp_residual", "set-a": "gp_residual_set_a"}
DEFAULT_OUT = "results/gpmpc"
QUICK_OUT = "out/gpmpc-quick"
UNITS = ("m/s^2", "m/s^2", "rad/s^2")


def _set_a_overrides() -> dict:
    """The fields of Set A that differ from the default plant (Set B)."""
    from usvopt.params import SET_A, VesselParams

    base = VesselParams()
    return {f.name: getattr(SET_A, f.name) for f in dataclasses.fields(SET_A)
            if getattr(SET_A, f.name) != getattr(base, f.name)}


def scenario_overrides(variant: str) -> dict:
    """Overrides of ``sports-boundary-v1`` that make a variant's scenario."""
    if variant == "table5":
        return {}
    if variant == "set-a":
        return {"plant": _set_a_overrides()}
    raise ValueError(f"variant must be one of {', '.join(VARIANTS)}; got {variant!r}")


def scenario_for(variant: str, duration: float | None = None):
    """The scenario of a variant (optionally shortened)."""
    from usvopt import scenarios

    kw = scenario_overrides(variant)
    if duration is not None:
        kw["duration"] = duration
    return scenarios.make("sports-boundary-v1", **kw)


# ---------------------------------------------------------------------- data collection
class Excitation:
    """A controller plus a filtered random force: persistent excitation for identification.

    e_{k+1} = phi e_k + sqrt(1 - phi^2) std w_k, phi = exp(-h / T), w_k ~ N(0, I), started in
    its stationary distribution; the command is tau + e (the plant saturates it). The stream
    is seeded by ``reset(seed=...)``, i.e. by the trial.

    Parameters
    ----------
    base : Controller
    dt : float
        Scenario base period [s].
    std : tuple of 3 float
        Stationary standard deviation [N, N, N m].
    T : float
        Correlation time [s].
    """

    def __init__(self, base, dt: float, std, T: float):
        self.base = base
        self.period_steps = int(base.period_steps)
        self.std = np.asarray(std, dtype=float)
        self.phi = math.exp(-dt * self.period_steps / float(T))
        self.name = f"{getattr(base, 'name', type(base).__name__)}+excitation"
        self.reset()

    def reset(self, *, seed: int | None = None) -> None:
        self.base.reset(seed=seed)
        self._rng = np.random.default_rng([0 if seed is None else int(seed), 77])
        self._e = self._rng.standard_normal(3) * self.std

    def step(self, obs: Observation) -> Command:
        cmd = self.base.step(obs)
        self._e = (self.phi * self._e
                   + math.sqrt(1.0 - self.phi**2) * self.std * self._rng.standard_normal(3))
        return Command(np.asarray(cmd.tau, dtype=float) + self._e, dict(cmd.info))


@dataclass(frozen=True, kw_only=True)
class Collector:
    """One source of closed-loop data.

    Attributes
    ----------
    controller : str
        Registered controller name.
    params : dict
        Its parameters.
    trials, valid_trials : int
        Training runs (``GP_TRAIN_SEED``) and held-out runs (``GP_VALID_SEED``).
    duration : float
        Length of each run [s].
    excitation_std : tuple of 3 float
        [N, N, N m].
    excitation_T : float
        [s].
    index_offset : int
        Trial indices used: ``index_offset + i``.
    """

    controller: str
    params: dict = field(default_factory=dict)
    trials: int
    valid_trials: int
    duration: float
    excitation_std: tuple = (0.3, 0.3, 0.15)
    excitation_T: float = 1.0
    index_offset: int = 0

    @property
    def label(self) -> str:
        return self.controller


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Everything a training run depends on (written to config.json)."""

    variant: str = "table5"
    collectors: tuple = ()
    estimator: str = "midpoint"
    n_sub: int = 1
    n_active: int = 50
    n_hyper: int = 400
    n_restarts_optimizer: int = 1
    gp_seed: int = GP_TRAIN_SEED
    train_seed: int = GP_TRAIN_SEED
    valid_seed: int = GP_VALID_SEED
    ablations: bool = False
    relevance_tol: float = 1e-2

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))


def default_config(variant: str, *, ablations: bool | None = None, n_active: int = 50) -> TrainConfig:
    """The committed models' configuration (ablations on the ``set-a`` variant only)."""
    return TrainConfig(
        variant=variant,
        collectors=(
            Collector(controller="ctpd", params={"period_steps": 10}, trials=40, valid_trials=8,
                      duration=120.0, excitation_std=(0.8, 0.8, 0.5), excitation_T=2.0,
                      index_offset=0),
            Collector(controller="nmpc", params={"max_wall_time": 60.0}, trials=12,
                      valid_trials=8, duration=30.0, excitation_std=(0.3, 0.3, 0.15),
                      excitation_T=1.0, index_offset=1000),
        ),
        n_active=n_active,
        ablations=(variant == "set-a") if ablations is None else ablations,
    )


def quick_config(variant: str, *, ablations: bool | None = None, n_active: int = 20) -> TrainConfig:
    """A small configuration for smoke runs and tests (seconds, not minutes)."""
    return TrainConfig(
        variant=variant,
        collectors=(
            Collector(controller="ctpd", params={"period_steps": 10}, trials=4, valid_trials=1,
                      duration=30.0, excitation_std=(0.8, 0.8, 0.5), excitation_T=2.0),
        ),
        n_active=n_active, n_hyper=60, n_restarts_optimizer=0,
        ablations=bool(ablations),
    )


def collect(cfg: TrainConfig, split: str, estimators: tuple = ()) -> dict:
    """Run the collectors of a split ("train" or "valid").

    Parameters
    ----------
    estimators : tuple of str
        Target estimators to build from the same runs (default: ``cfg.estimator``).

    Returns
    -------
    dict
        estimator -> collector label -> :class:`usvopt.gp.Transitions` (runs numbered across
        collectors).
    """
    import controllers
    from usvopt.gp import Transitions, transitions
    from usvopt.model import VesselModel
    from usvopt.simulate import simulate

    if split not in ("train", "valid"):
        raise ValueError(f"collect: split must be 'train' or 'valid'; got {split!r}")
    estimators = tuple(estimators) or (cfg.estimator,)
    seed = cfg.train_seed if split == "train" else cfg.valid_seed
    model = VesselModel()
    out: dict = {e: {} for e in estimators}
    run = 0
    for col in cfg.collectors:
        sc = scenario_for(cfg.variant, col.duration)
        ctrl = Excitation(controllers.make(col.controller, model, sc.dt, **col.params), sc.dt,
                          col.excitation_std, col.excitation_T)
        n = col.trials if split == "train" else col.valid_trials
        parts: dict = {e: [] for e in estimators}
        for i in range(n):
            trial = sc.draw(seed, col.index_offset + i)
            res = simulate(sc, ctrl, trial=trial)
            for e in estimators:
                part = transitions(sc, trial, res, model, n_sub=cfg.n_sub, estimator=e)
                parts[e].append(dataclasses.replace(part, run=np.full(len(part), run)))
            run += 1
        for e in estimators:
            if parts[e]:
                cat = Transitions.concatenate(parts[e])
                out[e][col.label] = dataclasses.replace(
                    cat, run=np.concatenate([p.run for p in parts[e]]))
    return out


def _pool(sets: dict):
    from usvopt.gp import Transitions

    parts = list(sets.values())
    cat = Transitions.concatenate(parts)
    return dataclasses.replace(cat, run=np.concatenate([p.run for p in parts]))


def _provenance(cfg: TrainConfig, data, sc_fp: dict) -> dict:
    return {
        "h": float(data.h), "n_sub": cfg.n_sub, "estimator": cfg.estimator,
        "variant": cfg.variant, "scenario": "sports-boundary-v1",
        "scenario_overrides": scenario_overrides(cfg.variant),
        "scenario_fingerprints": sc_fp,
        "train_seed": cfg.train_seed, "valid_seed": cfg.valid_seed, "gp_seed": cfg.gp_seed,
        "collectors": [dataclasses.asdict(c) for c in cfg.collectors],
        "n_samples": int(len(data)), "n_runs": int(len(np.unique(data.run))),
        "groups": "run", "command": MODULE,
    }


def fit(cfg: TrainConfig, data, *, active_set: str = "kmeans", provenance_: dict | None = None):
    """Fit a :class:`usvopt.gp.GPResidual` to transitions (runs as groups)."""
    from usvopt.gp import GPResidual

    gp = GPResidual(n_active=cfg.n_active, n_hyper=cfg.n_hyper, active_set=active_set,
                    n_restarts_optimizer=cfg.n_restarts_optimizer, random_state=cfg.gp_seed)
    return gp.fit(data.z, data.r, groups=data.run, provenance=provenance_)


# ---------------------------------------------------------------------- evaluation
class StructuralResidual:
    """The exact residual of a plant's parameters against the nominal (Set B) model,
    a(nu, tau) = M_p^-1 (tau - C_p nu - D_p nu) - M^-1 (tau - C nu - D nu), disturbance-free:
    the oracle a residual model of the ``set-a`` variant can at best approach (the per-trial
    random perturbation and the disturbances stay unexplained). Duck-types the parts of
    :class:`usvopt.gp.GPResidual` that :func:`evaluate` uses."""

    n_features_in_ = 6

    def __init__(self, params):
        import casadi as ca

        from usvopt.model import VesselModel

        self._true, self._nom = VesselModel(params), VesselModel()
        z = ca.SX.sym("z", 6)
        self._f = ca.Function("structural", [z], [self.casadi_mean(z)])

    def casadi_mean(self, z, relevance_tol: float = 0.0):
        import casadi as ca

        zero = ca.DM.zeros(3)
        nu, tau = z[0:3], z[3:6]
        return (self._true.nu_dot_expr(nu, tau, zero) - self._nom.nu_dot_expr(nu, tau, zero))

    def predict(self, Z):
        return np.asarray(self._f(np.asarray(Z, dtype=float).T)).T


def _rms(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(a) ** 2, axis=0))


def evaluate(gp, sets: dict, *, relevance_tol: float, label: str = "GP") -> list[dict]:
    """Held-out one-step prediction error per channel: nominal (residual 0) vs nominal + GP.

    Rows per (evaluation set, channel). Against the true residual the GP is evaluated at the
    true state's features (the model's error, free of the sensor), against the measured
    targets at the measured features; ``gp_ocp`` is the pruned mean the OCP uses
    (``relevance_tol``).
    """
    import casadi as ca

    from usvopt.gp import TARGETS

    z = ca.SX.sym("z", gp.n_features_in_)
    ocp_mean = ca.Function("m", [z], [gp.casadi_mean(z, relevance_tol=relevance_tol)])
    rows = []
    for name, d in list(sets.items()) + ([("all", _pool(sets))] if len(sets) > 1 else []):
        mu_true = gp.predict(d.z_true)
        mu_meas = gp.predict(d.z)
        mu_ocp = np.asarray(ocp_mean(d.z_true.T)).T
        for c, ch in enumerate(TARGETS):
            nom, g = _rms(d.r_true[:, c]), _rms(d.r_true[:, c] - mu_true[:, c])
            nom_m, g_m = _rms(d.r_model[:, c]), _rms(d.r_model[:, c] - mu_true[:, c])
            rows.append({
                "model": label, "data": name, "channel": ch, "unit": UNITS[c],
                "n": int(len(d)),
                "true_nominal": float(nom), "true_gp": float(g),
                "true_reduction_pct": float(100 * (1 - g / nom)) if nom > 0 else float("nan"),
                "true_gp_ocp": float(_rms(d.r_true[:, c] - mu_ocp[:, c])),
                "model_nominal": float(nom_m), "model_gp": float(g_m),
                "model_reduction_pct": float(100 * (1 - g_m / nom_m)) if nom_m > 0 else float("nan"),
                "meas_nominal": float(_rms(d.r[:, c])),
                "meas_gp": float(_rms(d.r[:, c] - mu_meas[:, c])),
            })
    return rows


def _table_md(rows: list[dict], h: float) -> str:
    lines = [
        "| model | held-out data | channel | unit | n | nominal | nominal + GP | reduction % | "
        "GP as in the OCP | plant-model part: nominal | GP | reduction % | measured targets: "
        "nominal | GP |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['data']} | {r['channel']} | {r['unit']} | {r['n']} | "
            f"{r['true_nominal']:.5f} | {r['true_gp']:.5f} | {r['true_reduction_pct']:.1f} | "
            f"{r['true_gp_ocp']:.5f} | {r['model_nominal']:.5f} | {r['model_gp']:.5f} | "
            f"{r['model_reduction_pct']:.1f} | {r['meas_nominal']:.4f} | {r['meas_gp']:.4f} |")
    notes = [
        "",
        f"RMS one-step prediction error of the body velocity over h = {h:g} s, divided by h "
        "(i.e. of the residual acceleration), on held-out runs (GP_VALID_SEED). 'nominal' "
        "predicts with the nominal model alone (residual 0), 'nominal + GP' adds the GP mean "
        "at the true state's features; both against the true residual (nu_true(t+h) - "
        "F_nom(x_true(t), tau)) / h, which holds everything the nominal step misses (plant "
        "mismatch, waves, bias, current). 'GP as in the OCP': the pruned mean gpmpc compiles "
        "(relevance_tol). 'plant-model part': against the residual of the trial's plant alone "
        "(integrated without disturbance), the part a model of the vessel could learn. "
        "'measured targets': against the targets the GP was trained on (from the noisy "
        "measurements, at the measured features): dominated by sensor noise, the floor no "
        "model can go below. Rows 'exact Set A - Set B (oracle)' (set-a only): the plant's "
        "structural mismatch known exactly instead of learned: the most a residual model of "
        "(nu, tau) can explain here; what it leaves is the per-trial random perturbation of "
        "the hydrodynamics and the disturbances. 'random subset' and 'difference targets' "
        "are ablations (see usvopt.gp): the same fit with a random raw-sample active set, and "
        "with the residual's definition applied to raw measurements.",
    ]
    return "\n".join(lines + notes) + "\n"


def _plot(gp, sets: dict, path: Path, title: str) -> None:
    from usvopt.gp import TARGETS
    from usvopt.plotting import new_figure

    name = "nmpc" if "nmpc" in sets else next(iter(sets))
    d = sets[name]
    first = d.run == d.run[0]
    t = d.t[first]
    mu, sd = gp.predict(d.z[first], return_std=True)
    mu_all = gp.predict(d.z_true)
    fig = new_figure(figsize=(12, 8.5), constrained_layout=True)
    axes = fig.subplots(3, 2, gridspec_kw={"width_ratios": [2.3, 1]})
    for c, ch in enumerate(TARGETS):
        ax = axes[c, 0]
        ax.plot(t, d.r[first, c], ".", ms=2, color="0.75", label="measured target")
        ax.plot(t, d.r_true[first, c], color="k", lw=0.9, label="true residual")
        ax.plot(t, d.r_model[first, c], "--", color="tab:blue", lw=1.0, label="plant-model part")
        ax.plot(t, mu[:, c], color="tab:red", lw=1.2, label="GP mean")
        ax.fill_between(t, mu[:, c] - 2 * sd[:, c], mu[:, c] + 2 * sd[:, c], color="tab:red",
                        alpha=0.15, lw=0, label="GP +-2 std")
        # Scaled to the true residual: the measured targets (sensor noise) run off the axes.
        both = np.concatenate([d.r_true[first, c], mu[:, c]])
        lo, hi = both.min(), both.max()
        span = max(hi - lo, 1e-9)
        ax.set_ylim(lo - 0.4 * span, hi + 0.4 * span)
        ax.set_ylabel(f"{ch} [{UNITS[c]}]")
        if c == 0:
            ax.set_title(f"held-out run ({name} closed loop, first run)")
            ax.legend(loc="upper right", fontsize=7, ncol=3)
        ax = axes[c, 1]
        ax.plot(d.r_true[:, c], mu_all[:, c], ".", ms=1.5, alpha=0.4, color="tab:red")
        ext = np.percentile(np.abs(d.r_true[:, c]), 99.5)
        ax.plot([-ext, ext], [-ext, ext], "k-", lw=0.7)
        ax.axhline(0.0, color="tab:gray", lw=0.7, ls=":")
        ax.set_xlim(-ext, ext)
        ax.set_ylim(-ext, ext)
        ax.set_xlabel("true residual")
        ax.set_ylabel("GP mean")
        if c == 0:
            ax.set_title(f"all held-out runs ({name})")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.savefig(path, dpi=110)


# ---------------------------------------------------------------------- the run
def train(cfg: TrainConfig, *, out: Path, model_dir: Path, log=print,
          argv: list[str] | None = None) -> dict:
    """Collect, fit, evaluate and write one variant; returns its summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ests = (cfg.estimator, "difference") if cfg.ablations and cfg.estimator != "difference" else (cfg.estimator,)
    train_all, valid_all = collect(cfg, "train", ests), collect(cfg, "valid", ests)
    train_sets, valid_sets = train_all[cfg.estimator], valid_all[cfg.estimator]
    t_collect = time.perf_counter() - t0
    data = _pool(train_sets)
    fps = {c.label: scenario_for(cfg.variant, c.duration).fingerprint() for c in cfg.collectors}
    log(f"{cfg.variant}: {len(data)} training transitions from {len(np.unique(data.run))} runs, "
        f"{sum(len(v) for v in valid_sets.values())} held out ({t_collect:.0f} s)")
    prov = _provenance(cfg, data, fps)
    t1 = time.perf_counter()
    gp = fit(cfg, data, provenance_=prov)
    t_fit = time.perf_counter() - t1
    model_dir = Path(model_dir)
    npz, js = gp.save(model_dir / MODEL_FILES[cfg.variant])
    log(f"{cfg.variant}: fitted in {t_fit:.0f} s -> {npz}")
    rows = evaluate(gp, valid_sets, relevance_tol=cfg.relevance_tol, label="GP (k-means)")
    ablation_info = {}
    if cfg.ablations:
        t2 = time.perf_counter()
        rnd = fit(cfg, data, active_set="random")
        rows += evaluate(rnd, valid_sets, relevance_tol=cfg.relevance_tol,
                         label="GP (random subset)")
        if "difference" in train_all and cfg.estimator != "difference":
            # Same runs, the definition applied to the raw measurements; the same truth.
            dgp = fit(dataclasses.replace(cfg, estimator="difference"),
                      _pool(train_all["difference"]))
            rows += evaluate(dgp, valid_all["difference"], relevance_tol=cfg.relevance_tol,
                             label="GP (difference targets)")
        ablation_info = {"seconds": time.perf_counter() - t2,
                         "random_subset_length_scale": rnd.length_scale_.tolist(),
                         "difference_length_scale": (dgp.length_scale_.tolist()
                                                     if "difference" in train_all else None)}
    if cfg.variant == "set-a":
        from usvopt.params import SET_A

        rows += evaluate(StructuralResidual(SET_A), valid_sets, relevance_tol=0.0,
                         label="exact Set A - Set B (oracle)")
    with open(out / "prediction_error.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    head = (f"# GP residual, variant `{cfg.variant}`: held-out one-step prediction error\n\n"
            f"Produced by `{provenance.command_line(MODULE, argv)}`; configuration and "
            "provenance in config.json.\n\n")
    (out / "prediction_error.md").write_text(head + _table_md(rows, data.h))
    _plot(gp, valid_sets, out / "residual.png",
          f"GP residual (variant {cfg.variant}): learned vs true, held-out runs")
    summary = {
        "variant": cfg.variant, "model": {"npz": str(npz), "json": str(js),
                                          "sha256": json.loads(js.read_text())["arrays_sha256"]},
        "n_train": int(len(data)), "n_valid": {k: int(len(v)) for k, v in valid_sets.items()},
        "length_scale": gp.length_scale_.tolist(), "signal_std": gp.signal_std_.tolist(),
        "noise_std": gp.noise_std_.tolist(), "n_active": gp.n_active_.tolist(),
        "relevant_features": gp.relevant_features(cfg.relevance_tol).tolist(),
        "fit_warnings": gp.fit_warnings_,
        "seconds": {"collect": t_collect, "fit": t_fit}, "ablations": ablation_info,
        "rows": rows,
    }
    cfg_json = {
        "benchmark": MODULE, "config": cfg.to_dict(), "scenario_overrides": scenario_overrides(cfg.variant),
        "scenario_fingerprints": fps, "summary": summary,
        "provenance": provenance.finish(provenance.collect(MODULE, argv)),
    }
    provenance.write_json(out / "config.json", cfg_json)
    for r in rows:
        if r["data"] == ("all" if len(valid_sets) > 1 else next(iter(valid_sets))):
            log(f"  {r['model']:24s} {r['channel']}: nominal {r['true_nominal']:.4f} -> "
                f"{r['true_gp']:.4f} {r['unit']} (reduction {r['true_reduction_pct']:.0f} %)")
    return summary


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m benchmarks.training.train_gp`` parser."""
    p = _Parser(prog="python -m benchmarks.training.train_gp",
                description="Collect closed-loop data, fit the GP residual of gpmpc, and check "
                            "it on held-out runs.")
    p.add_argument("--variant", choices=(*VARIANTS, "all"), default="all",
                   help="which scenario the data come from (default: all)")
    p.add_argument("--out", default=None,
                   help=f"results directory (default {DEFAULT_OUT}; {QUICK_OUT} with --quick)")
    p.add_argument("--model-dir", default=None,
                   help="where the fitted models go (default controllers/data; the --out "
                        "directory with --quick, so a smoke run never replaces a committed model)")
    p.add_argument("--quick", action="store_true", help="a small smoke run (about a minute)")
    p.add_argument("--n-active", type=int, default=None,
                   help="active points per output (default 50; 20 with --quick)")
    p.add_argument("--ablations", action=argparse.BooleanOptionalAction, default=None,
                   help="also fit a random-subset GP and a GP on difference targets "
                        "(default: on for set-a only)")
    p.add_argument("--force", action="store_true",
                   help="write over files this command did not write, and over the committed "
                        "models in controllers/data")
    return p


#: What :func:`train` writes into ``<out>/<variant>``; ``config.json`` is the folder's marker.
_OUT_FILES = ("config.json", "prediction_error.csv", "prediction_error.md", "residual.png")


def _check_outputs(out: Path, model_dir: Path, variants, force: bool) -> str | None:
    """Why the outputs cannot be written (one line), found before any work; or None."""
    why = (provenance.unwritable(out, folder=True)
           or provenance.unwritable(model_dir, folder=True))
    if why:
        return why
    for v in variants:
        stem = model_dir / MODEL_FILES[v]
        js = stem.with_suffix(".json")
        why = (provenance.overwrite_refusal(
                   [js, stem.with_suffix(".npz")], "train_gp", force=force,
                   ours=lambda f, js=js: provenance.written_by(js, "train_gp"))
               or provenance.overwrite_refusal(
                   [out / v / f for f in _OUT_FILES], "train_gp", force=force,
                   ours=lambda f, v=v: provenance.written_by(f, "train_gp",
                                                             marker=out / v / "config.json")))
        if why:
            return why
    return None


def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.training.train_gp``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.n_active is not None and not 1 <= args.n_active <= 2000:
        print(f"{parser.prog}: error: --n-active must be in [1, 2000]; got {args.n_active}",
              file=sys.stderr)
        return 2
    out = Path(args.out or (QUICK_OUT if args.quick else DEFAULT_OUT))
    if args.model_dir is not None:
        model_dir = Path(args.model_dir)
    elif args.quick:
        model_dir = out
    else:
        from controllers.gpmpc import DATA_DIR

        model_dir = DATA_DIR
    variants = VARIANTS if args.variant == "all" else (args.variant,)
    why = _check_outputs(out, model_dir, variants, args.force)
    if why:
        print(f"{parser.prog}: error: {why}", file=sys.stderr)
        return 2
    make = quick_config if args.quick else default_config
    kw = {} if args.n_active is None else {"n_active": args.n_active}
    t0 = time.perf_counter()
    for v in variants:
        train(make(v, ablations=args.ablations, **kw), out=out / v, model_dir=model_dir,
              argv=argv)
    print(f"train_gp: done in {time.perf_counter() - t0:.0f} s; results in {out}, models in "
          f"{model_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
