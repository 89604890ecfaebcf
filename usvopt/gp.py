"""A Gaussian-process model of the velocity residual of the nominal model, for GP-MPC.

The plant differs from the controllers' nominal model (perturbed hydrodynamics, current,
bias, waves). Over one control period h with the force held, the nominal RK4 step predicts
the next body velocity; what it misses, per unit time,

    r = (nu(t + h) - F_nom(x(t), tau)_nu) / h        [m/s^2, m/s^2, rad/s^2]

is the *residual* a GP learns as a function of the features z = [u, v, r, tau_u, tau_v,
tau_r] (Hewing, Kabzan & Zeilinger 2020, eq. 3: x+ = f(x, u) + B_d d(z)). The body-frame
kinetics M nu_dot + C(nu) nu + D(nu) nu = tau do not depend on the position or the heading,
and a hydrodynamic mismatch (damping D(nu), added mass in M and C(nu)) is a function of nu
and, through M^-1, of tau: so z holds the body velocities and the applied force; ARD length
scales let the fit tell which of them matter per channel. Disturbances that enter in the
NED frame (bias, current, waves from a per-trial direction) are not functions of z: they are
noise to the GP.

Contents
--------
:func:`transitions`
    Features and residual targets of a closed-loop run, from the noisy measurements only
    (plus, kept apart for evaluation, the true residual and its plant-model part).
:class:`GPResidual`
    A scikit-learn style estimator: one ``GaussianProcessRegressor`` per output, kernel
    ConstantKernel * RBF (ARD) + WhiteKernel, hyperparameters by marginal likelihood, a
    sparse active set of k-means centres; export of the posterior mean and variance as CasADi
    expressions; save/load as plain arrays + JSON.

Where scikit-learn is read past its estimator API
-------------------------------------------------
The CasADi export reads the fitted GPs' ``X_train_``, ``alpha_``, ``L_`` and ``kernel_``
hyperparameters and reproduces ``predict``'s formulas (mean k(z, Z) alpha, variance
k(z, z) - |L^-1 k(Z, z)|^2 with the WhiteKernel's level in k(z, z)). These attributes are
documented, but the way ``predict`` combines them is an implementation detail, so
``pyproject.toml`` pins scikit-learn to the range tested here (>= 1.4, < 1.10); the tests
check the export against ``predict`` to 1e-8, and :meth:`GPResidual.load` checks the
rebuilt posterior weights against the saved ones.

References
----------
Rasmussen & Williams, *Gaussian Processes for Machine Learning*, 2006, Alg. 2.1 and
sec. 5.4 (marginal likelihood, ARD). Hewing, Kabzan & Zeilinger, "Cautious model predictive
control using Gaussian process regression", IEEE TCST 28(6), 2020. Kabzan et al.,
"Learning-based model predictive control for autonomous racing", IEEE RA-L 4(4), 2019.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import casadi as ca
import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin

from .validation import check_choice, check_int, check_range

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
    from contextlib import nullcontext as _null

    def threadpool_limits(limits=None):
        return _null()

__all__ = [
    "FEATURES", "TARGETS", "feature_expr", "feature_columns", "Transitions", "transitions", "GPResidual",
    "FORMAT_VERSION", "checked_arrays_sha256",
]

#: Feature names, in order: body velocities and the applied force.
FEATURES = ("u", "v", "r", "tau_u", "tau_v", "tau_r")
#: Target names: residual accelerations of the three velocity channels.
TARGETS = ("res_u", "res_v", "res_r")
#: Version of the save format (the JSON's ``format``).
FORMAT_VERSION = 1


def feature_expr(x, u, names: Sequence[str] = FEATURES):
    """The GP features of a state x (6,) and force u (3,), on SX, MX or DM.

    ``names`` picks them from :data:`FEATURES` (the order of a model's ``feature_names_``).
    """
    table = {"u": x[3], "v": x[4], "r": x[5], "tau_u": u[0], "tau_v": u[1], "tau_r": u[2]}
    bad = [nm for nm in names if nm not in table]
    if bad:
        raise ValueError(f"feature_expr: unknown feature {bad[0]!r}; known: {', '.join(FEATURES)}")
    return ca.vertcat(*[table[nm] for nm in names])


def feature_columns(names: Sequence[str] = FEATURES) -> list[int]:
    """Columns of :data:`FEATURES` (the layout of ``Transitions.z``) for ``names``."""
    bad = [nm for nm in names if nm not in FEATURES]
    if bad:
        raise ValueError(f"feature_columns: unknown feature {bad[0]!r}; known: {', '.join(FEATURES)}")
    return [FEATURES.index(nm) for nm in names]


# ============================================================================ data
@dataclass(frozen=True)
class Transitions:
    """One-step transitions of closed-loop runs, with targets for learning and for checking.

    Only ``z`` and ``r`` come from what a sensor gives; the ``*_true`` and ``r_model`` arrays
    use the simulator's true state and the trial's plant and are for evaluation only.

    Attributes
    ----------
    z : ndarray (n, 6)
        Features from the measurements [m/s, m/s, rad/s, N, N, N m] (see ``estimator``).
    r : ndarray (n, 3)
        Residual targets from the measurements [m/s^2, m/s^2, rad/s^2].
    z_true : ndarray (n, 6)
        Features at the true state.
    r_true : ndarray (n, 3)
        True residual (nu_true(t + h) - F_nom(x_true(t), tau)_nu) / h: everything the nominal
        step misses (plant mismatch and disturbances).
    r_model : ndarray (n, 3)
        Its plant-model part: the same with the trial's plant integrated without
        disturbance or current (what a model of the plant alone could learn).
    t : ndarray (n,)
        Start time of each transition [s].
    run : ndarray (n,)
        Index of the run each transition comes from.
    h : float
        Transition length (the control period) [s].
    """

    z: np.ndarray
    r: np.ndarray
    z_true: np.ndarray
    r_true: np.ndarray
    r_model: np.ndarray
    t: np.ndarray
    run: np.ndarray
    h: float

    def __len__(self) -> int:
        return len(self.t)

    @staticmethod
    def concatenate(parts: Sequence["Transitions"]) -> "Transitions":
        """Stack transitions of several runs (run indices renumbered in order)."""
        parts = list(parts)
        if not parts:
            raise ValueError("Transitions.concatenate: no parts given")
        hs = {p.h for p in parts}
        if len(hs) != 1:
            raise ValueError(f"Transitions.concatenate: parts have different h {sorted(hs)}")
        runs = [np.full(len(p), i) for i, p in enumerate(parts)]
        cat = {k: np.concatenate([getattr(p, k) for p in parts])
               for k in ("z", "r", "z_true", "r_true", "r_model", "t")}
        return Transitions(**cat, run=np.concatenate(runs), h=parts[0].h)


def transitions(scenario, trial, result, model, *, n_sub: int = 1,
                estimator: str = "midpoint") -> Transitions:
    """Features and residual targets of one closed-loop run.

    One transition per completed control period [t_k, t_k + h] (h = period_steps * dt), the
    force tau held at its applied (saturated) value. The learning data come from the measured
    states only (true state + the trial's sensor noise, as the controller saw them); the
    sensor runs at the base rate, so each period holds period_steps + 1 measurements.

    ``estimator="difference"`` is the residual's definition applied to the measurements:
    z = [nu_m(t_k), tau], r = (nu_m(t_k + h) - F_nom(x_m(t_k), tau)_nu) / h. Its target noise
    is sqrt(2) sigma_nu / h (0.07 m/s^2 for the Table 5 sensor at h = 0.1 s, several times
    the residual itself), and, worse, the noise of nu_m(t_k) enters the feature and (as
    -e / h) the target: the two are correlated, so a regression of r on z learns a spurious
    slope of about -sigma_nu^2 / (h var(nu)) (errors in variables), strongest on the surge
    speed, which varies least.

    ``estimator="midpoint"`` (default) fits a least-squares line nu_m(t) ~ nu_bar + b (t -
    t_mid) through the period's measurements, per channel, and uses

        z = [nu_bar, tau],   r = b - a_nom(nu_bar, tau),

    a_nom the nominal model's acceleration M^-1 (tau - C nu - D nu). With the time axis
    centred, b and nu_bar are uncorrelated (so the target's noise is independent of the
    features'), the target noise is sigma_nu / sqrt(sum (t - t_mid)^2) (0.048 m/s^2 here) and
    the features' sigma_nu / sqrt(period_steps + 1). It estimates the same residual: over a
    period with the force held, (nu(t_k + h) - F_nom(nu(t_k)))/h = nu_dot(t_mid) -
    a_nom(nu(t_mid)) + O(h^2) (midpoint rule; RK4 at h = 0.1 s is exact to ~1e-6 here), and
    the features move by nu_dot h / 2 (~2 mm/s) from the period's start, where the OCP
    evaluates them, which is small against every fitted length scale.

    The evaluation arrays use the simulator's truth at the period's start: r_true (the
    definition, exactly) and r_model (its part due to the plant's parameters alone).

    Parameters
    ----------
    scenario : usvopt.scenarios.Scenario
        The scenario of the run (its plant discretisation).
    trial : usvopt.scenarios.Trial
        The trial the run was simulated on (its noise and plant).
    result : usvopt.simulate.SimResult
    model : usvopt.model.VesselModel
        Nominal model (the controller's).
    n_sub : int
        RK4 sub-steps of the nominal one-step prediction (the OCP's ``n_sub``).
    estimator : {"midpoint", "difference"}

    Returns
    -------
    Transitions
    """
    from .model import plant_step_function

    k = check_int("transitions", "period_steps", int(result.period_steps), low=1)
    check_int("transitions", "n_sub", n_sub, low=1)
    check_choice("transitions", "estimator", ("midpoint", "difference"), estimator)
    dt = float(result.dt)
    h = k * dt
    starts = np.arange(0, len(result.tau) - k + 1, k)
    n = len(starts)
    if n == 0:
        e = np.zeros((0, 3))
        return Transitions(np.zeros((0, 6)), e, np.zeros((0, 6)), e, e, np.zeros(0),
                           np.zeros(0, dtype=int), h)
    x = result.x
    meas = x + trial.noise[: len(x)]
    tau = result.tau[starts]
    zeros3, zeros2 = np.zeros((3, n)), np.zeros((2, n))
    F = model.rk4_step(h, n_sub).map(n)

    def nominal_step(states):
        return np.asarray(F(states.T, tau.T, zeros3, zeros2)).T

    if estimator == "midpoint":
        if k < 2:
            raise ValueError("transitions.estimator 'midpoint' needs period_steps >= 2 "
                             f"measurements per period; got period_steps = {k}")
        # Samples s + 1 .. s + k: not the one at s, which the controller saw and reacted to
        # (its noise is in tau_k; sharing it would correlate the target's noise with tau).
        win = np.stack([meas[s + 1:s + k + 1, 3:6] for s in starts])  # (n, k, 3)
        s_t = (np.arange(k) - (k - 1) / 2) * dt
        nu_bar = win.mean(axis=1)
        slope = np.einsum("j,ijc->ic", s_t, win) / np.sum(s_t**2)
        xs = np.zeros((n, 6))
        xs[:, 3:6] = nu_bar
        a_nom = np.asarray(model.f.map(n)(xs.T, tau.T, zeros3)).T[:, 3:6]
        r = slope - a_nom
        z = np.column_stack([nu_bar, tau])
    else:
        x0m = meas[starts]
        r = (meas[starts + k, 3:6] - nominal_step(x0m)[:, 3:6]) / h
        z = np.column_stack([x0m[:, 3:6], tau])

    x0t = x[starts]
    nom_true = nominal_step(x0t)[:, 3:6]
    r_true = (x[starts + k, 3:6] - nom_true) / h
    plant = plant_step_function(trial.plant_params, dt, int(scenario.n_sub), k)
    W0 = np.zeros((8, k))
    x_pl = np.array([np.asarray(plant(xs0, ts, W0))[:, -1] for xs0, ts in zip(x0t, tau)])
    r_model = (x_pl[:, 3:6] - nom_true) / h
    return Transitions(z=z, r=r, z_true=np.column_stack([x0t[:, 3:6], tau]), r_true=r_true,
                       r_model=r_model, t=result.t[starts], run=np.zeros(n, dtype=int), h=h)


# ============================================================================ the estimator
def _summaries(Xs: np.ndarray, Ys: np.ndarray, labels: np.ndarray, groups: np.ndarray | None):
    """Cluster centroids, mean targets and the noise variances of the mean targets.

    Noise model inside a cluster: y = f + b_g + e, e independent (sigma_e^2: sensor noise,
    waves) and b_g shared by the samples of one group g (sigma_b^2: a run's slowly varying
    bias, current and plant perturbation, which do not average out within a run). The mean
    of a cluster's n_c samples, n_cg of them from group g, then has noise variance

        sigma_e^2 / n_c + sigma_b^2 sum_g (n_cg / n_c)^2.

    sigma_e^2 is the pooled variance within (cluster, group) cells, sigma_b^2 the pooled
    one-way random-effects ANOVA estimate between the cells of each cluster (Searle, Casella
    & McCulloch, *Variance Components*, 1992, sec. 3.6); both also hold the residual's own
    variation inside a cluster, so they err on the side of more noise. Without groups,
    sigma_b^2 = 0.

    Returns
    -------
    Z (m, d), Ym (m, p), noise (m, p), counts (m,)
    """
    n, p = Ys.shape
    labels = np.asarray(labels)
    _, grp = np.unique(np.zeros(n) if groups is None else np.asarray(groups), return_inverse=True)
    n_grp = int(grp.max()) + 1
    counts = np.bincount(labels)
    keep = np.flatnonzero(counts > 0)
    remap = np.full(len(counts), -1)
    remap[keep] = np.arange(len(keep))
    lab = remap[labels]
    m = len(keep)
    nc = counts[keep].astype(float)

    def sums(index, values, size):
        out = np.zeros((size, values.shape[1]))
        np.add.at(out, index, values)
        return out

    Z = sums(lab, Xs, m) / nc[:, None]
    Ym = sums(lab, Ys, m) / nc[:, None]
    cell = lab * n_grp + grp
    cells, cell_id = np.unique(cell, return_inverse=True)
    ncg = np.bincount(cell_id).astype(float)
    ym_cell = sums(cell_id, Ys, len(cells)) / ncg[:, None]
    cell_cluster = cells // n_grp
    dof_e = max(n - len(cells), 1)
    s2_e = np.sum((Ys - ym_cell[cell_id]) ** 2, axis=0) / dof_e
    share = np.zeros(m)
    np.add.at(share, cell_cluster, (ncg / nc[cell_cluster]) ** 2)
    s2_b = np.zeros(p)
    if groups is not None:
        G = np.bincount(cell_cluster, minlength=m).astype(float)
        ssb = sums(cell_cluster, ncg[:, None] * (ym_cell - Ym[cell_cluster]) ** 2, m)
        n2 = np.zeros(m)
        np.add.at(n2, cell_cluster, ncg**2)
        multi = G >= 2
        if np.any(multi):
            n0 = (nc[multi] - n2[multi] / nc[multi])  # = (G - 1) * n0_c
            num = np.sum(ssb[multi] - (G[multi] - 1)[:, None] * s2_e[None, :], axis=0)
            s2_b = np.maximum(num / np.sum(n0), 0.0)
    noise = s2_e[None, :] / nc[:, None] + s2_b[None, :] * share[:, None]
    return Z, Ym, noise, counts[keep]


def _kernel(n_features: int, *, constant=1.0, length_scale=None, noise=0.5,
            length_scale_bounds=(1e-2, 1e3), constant_bounds=(1e-6, 1e3),
            noise_bounds=(1e-8, 1e1)):
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    ls = np.ones(n_features) if length_scale is None else np.asarray(length_scale, dtype=float)
    return (ConstantKernel(constant, constant_bounds)
            * RBF(ls, tuple(length_scale_bounds))
            + WhiteKernel(noise, tuple(noise_bounds)))


def _kernel_dict(kernel) -> dict:
    """The hyperparameters of a C * RBF + White kernel as plain JSON values."""
    return {
        "constant": float(kernel.k1.k1.constant_value),
        "length_scale": np.atleast_1d(np.asarray(kernel.k1.k2.length_scale, dtype=float)).tolist(),
        "noise_level": float(kernel.k2.noise_level),
        "constant_bounds": list(map(float, kernel.k1.k1.constant_value_bounds)),
        "length_scale_bounds": np.asarray(kernel.k1.k2.length_scale_bounds, dtype=float).ravel()[:2].tolist(),
        "noise_level_bounds": list(map(float, kernel.k2.noise_level_bounds)),
    }


class GPResidual(RegressorMixin, BaseEstimator):
    """Sparse GP regression of a vector residual: one scikit-learn GP per output.

    Each output c gets a ``GaussianProcessRegressor`` with kernel
    ``ConstantKernel * RBF(length_scale per feature) + WhiteKernel``, in standardised units
    (features to zero mean and unit variance, each target divided by its RMS; the prior mean
    is zero, i.e. the nominal model where there are no data). The residual targets are
    dominated by sensor noise (signal-to-noise 0.1-0.3 per sample for the Table 5 sensor), so
    the few points the CasADi graph can afford must each summarise many samples. Three steps:

    1. *Hyperparameters*: k-means with ``n_hyper`` clusters in the standardised feature space
       (shared by the outputs); each cluster's centroid and mean target, with the mean's noise
       variance from a random-effects model of the samples (:func:`_summaries`: independent
       noise plus, with ``groups``, errors shared by the samples of a run), enter a
       marginal-likelihood fit (``alpha`` = those noise variances; the WhiteKernel takes what
       they miss). Aggregating first lets every sample inform the hyperparameters at the cost
       of an ``n_hyper``-point GP.
    2. *Active set* (``active_set="kmeans"``, default): k-means with ``n_active`` clusters in
       the feature space scaled by output c's ARD length scales from step 1, so clusters are
       fine along the features that matter to c and ignore the others; active points are the
       centroids, targets and noise variances as in step 1. k-means puts the points where the
       closed loop operates (density-weighted), where greedy farthest-point or max-variance
       selection would favour the edges of the data, and averaging the noisy targets is what
       makes a 50-point GP learn at all here. ``active_set="random"``, a random subset of the
       raw samples with the noise left to the WhiteKernel (plain subset of data), is the
       baseline it is compared with (``results/gpmpc``).
    3. *Posterior*: the GP refitted on the active set, hyperparameters re-optimised by
       marginal likelihood from step 1's.

    Every optimisation restarts ``n_restarts_optimizer`` extra times from seeded random
    hyperparameters; all randomness derives from ``random_state``, and the fit runs on one
    thread, so the same data give the same model bit for bit.

    Parameters
    ----------
    n_active : int
        Active points per output (at most; fewer when there are fewer samples).
    n_hyper : int
        Clusters of the hyperparameter fit (step 1; all samples when there are fewer).
    active_set : {"kmeans", "random"}
    n_restarts_optimizer : int
        Extra optimiser restarts from random hyperparameters (steps 1 and 3).
    random_state : int
        Seed of every random choice (k-means, subsets, restarts): same data, same model.
    length_scale_bounds : tuple of 2 float
        Bounds of the ARD length scales in standardised feature units.
    noise_level_bounds : tuple of 2 float
        Bounds of the white-noise level in standardised target units.
    feature_names, target_names : sequence of str, optional
        Names recorded with the model (:data:`FEATURES`, :data:`TARGETS` by default when the
        shapes match, else x0.., y0..).

    Attributes
    ----------
    n_features_in_, n_outputs_ : int
    feature_names_, target_names_ : list of str
    x_mean_, x_scale_ : ndarray (n_features,)
        Feature standardisation [feature units].
    x_min_, x_max_ : ndarray (n_features,)
        Range of the training features (see :meth:`relevant_features`).
    y_scale_ : ndarray (n_outputs,)
        Target scale (RMS of the training targets) [target units].
    estimators_ : list of GaussianProcessRegressor
        The fitted GPs (standardised units), one per output.
    hyper_kernels_ : list of dict
        Step 1's fitted hyperparameters per output.
    length_scale_ : ndarray (n_outputs, n_features)
        Final ARD length scales in feature units.
    signal_std_, noise_std_ : ndarray (n_outputs,)
        Final sqrt(ConstantKernel) and sqrt(WhiteKernel level) in target units.
    n_active_ : ndarray (n_outputs,) of int
    cluster_sizes_ : list of ndarray
        Training samples behind each active point.
    log_marginal_likelihood_ : ndarray (n_outputs,)
    n_samples_fit_ : int
    provenance_ : dict
        What produced the data (given to :meth:`fit`).
    fit_warnings_ : list of str
        Optimiser warnings caught during the fit (e.g. a length scale at its bound: an
        irrelevant feature).

    References
    ----------
    Rasmussen & Williams 2006, Alg. 2.1 (posterior), eq. 5.8 (marginal likelihood), sec. 5.1
    (ARD).
    """

    def __init__(self, *, n_active: int = 50, n_hyper: int = 400, active_set: str = "kmeans",
                 n_restarts_optimizer: int = 1, random_state: int = 0,
                 length_scale_bounds: tuple = (1e-2, 1e3),
                 noise_level_bounds: tuple = (1e-8, 1e1),
                 feature_names: Sequence[str] | None = None,
                 target_names: Sequence[str] | None = None):
        self.n_active = n_active
        self.n_hyper = n_hyper
        self.active_set = active_set
        self.n_restarts_optimizer = n_restarts_optimizer
        self.random_state = random_state
        self.length_scale_bounds = length_scale_bounds
        self.noise_level_bounds = noise_level_bounds
        self.feature_names = feature_names
        self.target_names = target_names

    # ------------------------------------------------------------------ validation
    def _check_params(self) -> None:
        o = "GPResidual"
        check_int(self, "n_active", low=1, high=2000)
        check_int(self, "n_hyper", low=2, high=5000)
        check_choice(self, "active_set", ("kmeans", "random"))
        check_int(self, "n_restarts_optimizer", low=0, high=20)
        check_int(self, "random_state", low=0)
        for name in ("length_scale_bounds", "noise_level_bounds"):
            b = getattr(self, name)
            try:
                lo, hi = (float(v) for v in b)
            except (TypeError, ValueError):
                raise ValueError(f"{o}.{name} must be a pair (low, high); got {b!r}") from None
            if not (0.0 < lo < hi < math.inf):
                raise ValueError(f"{o}.{name} must satisfy 0 < low < high < inf; got {b!r}")

    @staticmethod
    def _check_X(X, where: str, n_features: int | None = None) -> np.ndarray:
        try:
            A = np.asarray(X, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"GPResidual.{where}: X must be an array of real numbers") from None
        if A.ndim != 2:
            raise ValueError(f"GPResidual.{where}: X must be a 2-D array (n_samples, n_features); "
                             f"got shape {A.shape}")
        if not np.all(np.isfinite(A)):
            raise ValueError(f"GPResidual.{where}: X contains NaN or inf")
        if n_features is not None and A.shape[1] != n_features:
            raise ValueError(f"GPResidual.{where}: X has {A.shape[1]} features; the model was "
                             f"fitted with {n_features}")
        return A

    # ------------------------------------------------------------------ fit
    def fit(self, X, Y, *, groups=None, provenance: dict | None = None) -> "GPResidual":
        """Fit the per-output GPs (see the class docstring for the three steps).

        Parameters
        ----------
        X : array (n_samples, n_features)
        Y : array (n_samples, n_outputs) or (n_samples,)
        groups : array (n_samples,), optional
            Label of the run (or any block of samples sharing slowly varying errors) each
            sample comes from: the noise of the aggregated targets then accounts for errors
            that do not average out within a group (see :func:`_summaries`). Without it,
            samples are taken as independent.
        provenance : dict, optional
            JSON-able description of the data (scenario, seeds, collector), kept in
            ``provenance_`` and in the saved model.

        Returns
        -------
        self
        """
        from sklearn.cluster import KMeans
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor

        self._check_params()
        X = self._check_X(X, "fit")
        try:
            Y = np.asarray(Y, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("GPResidual.fit: Y must be an array of real numbers") from None
        if Y.ndim == 1:
            Y = Y[:, None]
        if Y.ndim != 2:
            raise ValueError(f"GPResidual.fit: Y must be a 1-D or 2-D array; got shape {Y.shape}")
        if len(Y) != len(X):
            raise ValueError(f"GPResidual.fit: Y has {len(Y)} rows but X has {len(X)}")
        if not np.all(np.isfinite(Y)):
            raise ValueError("GPResidual.fit: Y contains NaN or inf")
        if len(X) < 2:
            raise ValueError(f"GPResidual.fit: X needs at least 2 samples; got {len(X)}")
        if groups is not None:
            groups = np.asarray(groups).reshape(-1)
            if len(groups) != len(X):
                raise ValueError(f"GPResidual.fit: groups has {len(groups)} entries but X has "
                                 f"{len(X)} rows")
        if provenance is not None:
            try:
                json.dumps(provenance)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"GPResidual.fit: provenance must be JSON-able ({exc})") from None
        n, d = X.shape
        p = Y.shape[1]
        self.n_features_in_, self.n_outputs_ = d, p
        self.feature_names_ = self._names(self.feature_names, d, FEATURES, "x", "feature_names")
        self.target_names_ = self._names(self.target_names, p, TARGETS, "y", "target_names")

        self.x_mean_ = X.mean(axis=0)
        self.x_min_, self.x_max_ = X.min(axis=0), X.max(axis=0)
        sd = X.std(axis=0)
        self.x_scale_ = np.where(sd > 0, sd, 1.0)
        rms = np.sqrt(np.mean(Y**2, axis=0))
        self.y_scale_ = np.where(rms > 0, rms, 1.0)
        Xs = (X - self.x_mean_) / self.x_scale_
        Ys = Y / self.y_scale_

        rng = np.random.default_rng(self.random_state)
        seeds = [int(v) for v in rng.integers(0, 2**31 - 1, size=2 + 3 * p)]
        self.estimators_, self.hyper_kernels_, self.cluster_sizes_ = [], [], []
        caught: list[str] = []
        lb, nb = self.length_scale_bounds, self.noise_level_bounds
        # One thread: k-means and the Cholesky factorisations give the same bits whatever the
        # machine's core count (and on a shared machine more threads do not help).
        with threadpool_limits(limits=1), warnings.catch_warnings(record=True) as wlist:
            warnings.simplefilter("always", ConvergenceWarning)
            # Step 1 data, shared by the outputs: k-means summaries in the standardised space.
            if n > self.n_hyper:
                lab1 = KMeans(n_clusters=self.n_hyper, n_init=1, random_state=seeds[0]).fit(Xs).labels_
                Z1, Y1, alpha1, _ = _summaries(Xs, Ys, lab1, groups)
            else:
                Z1, Y1, alpha1 = Xs, Ys, np.full((n, p), 1e-10)
            owner = []  # the output each caught warning belongs to
            for c in range(p):
                owner += [None] * (len(wlist) - len(owner))
                s_rs, s_km, s_sub = seeds[2 + 3 * c: 5 + 3 * c]
                # Step 1: hyperparameters by marginal likelihood.
                gp1 = GaussianProcessRegressor(
                    kernel=_kernel(d, length_scale_bounds=lb, noise_bounds=nb), alpha=alpha1[:, c],
                    normalize_y=False, n_restarts_optimizer=self.n_restarts_optimizer,
                    random_state=s_rs,
                ).fit(Z1, Y1[:, c])
                k1 = _kernel_dict(gp1.kernel_)
                self.hyper_kernels_.append(k1)
                # Step 2: the active set.
                m = min(self.n_active, n)
                if self.active_set == "kmeans" and m < n:
                    scaled = Xs / np.asarray(k1["length_scale"])
                    lab = KMeans(n_clusters=m, n_init=1, random_state=s_km).fit(scaled).labels_
                    Z, y, alpha, counts = _summaries(Xs, Ys[:, c:c + 1], lab, groups)
                    y, alpha = y[:, 0], alpha[:, 0]
                else:
                    idx = np.sort(np.random.default_rng(s_sub).permutation(n)[:m])
                    Z, y = Xs[idx], Ys[idx, c]
                    counts = np.ones(len(idx), dtype=int)
                    alpha = np.full(len(idx), 1e-10)
                # Step 3: the posterior on the active set, hyperparameters re-optimised from
                # step 1's (the white level restarts at a tenth of step 1's: the aggregated
                # targets are less noisy than the step-1 summaries).
                kern = _kernel(d, constant=k1["constant"], length_scale=k1["length_scale"],
                               noise=float(np.clip(0.1 * k1["noise_level"], 10 * nb[0], nb[1])),
                               length_scale_bounds=lb, noise_bounds=nb)
                gp = GaussianProcessRegressor(
                    kernel=kern, alpha=alpha, normalize_y=False,
                    n_restarts_optimizer=self.n_restarts_optimizer, random_state=s_rs,
                ).fit(Z, y)
                self.estimators_.append(gp)
                self.cluster_sizes_.append(np.asarray(counts, dtype=int))
                owner += [self.target_names_[c]] * (len(wlist) - len(owner))
        caught = [f"{o}: {w.message}" if o else str(w.message) for o, w in zip(owner, wlist)
                  if issubclass(w.category, ConvergenceWarning)]
        self.fit_warnings_ = caught
        self.n_samples_fit_ = int(n)
        self.provenance_ = dict(provenance or {})
        self._set_summaries()
        return self

    @staticmethod
    def _names(given, n, default, prefix, field):
        if given is None:
            return list(default) if len(default) == n else [f"{prefix}{i}" for i in range(n)]
        names = [str(s) for s in given]
        if len(names) != n:
            raise ValueError(f"GPResidual.{field} must have {n} names; got {len(names)}")
        return names

    def _set_summaries(self) -> None:
        ks = [_kernel_dict(g.kernel_) for g in self.estimators_]
        self.length_scale_ = np.array([k["length_scale"] for k in ks]) * self.x_scale_
        self.signal_std_ = np.sqrt([k["constant"] for k in ks]) * self.y_scale_
        self.noise_std_ = np.sqrt([k["noise_level"] for k in ks]) * self.y_scale_
        self.n_active_ = np.array([len(g.X_train_) for g in self.estimators_])
        self.log_marginal_likelihood_ = np.array(
            [g.log_marginal_likelihood_value_ for g in self.estimators_])

    def _check_fitted(self) -> None:
        from sklearn.exceptions import NotFittedError

        if not hasattr(self, "estimators_"):
            raise NotFittedError("GPResidual is not fitted yet; call fit() or GPResidual.load()")

    # ------------------------------------------------------------------ predict
    def predict(self, X, return_std: bool = False):
        """Posterior mean (and standard deviation) of the residual.

        Parameters
        ----------
        X : array (n_samples, n_features)
        return_std : bool
            Also return the predictive standard deviation (scikit-learn's: it includes the
            WhiteKernel's level, i.e. it is the spread of a new observation at the active
            set's noise, not of the latent mean).

        Returns
        -------
        mean : ndarray (n_samples, n_outputs)
        std : ndarray (n_samples, n_outputs), if ``return_std``
        """
        self._check_fitted()
        X = self._check_X(X, "predict", self.n_features_in_)
        Xs = (X - self.x_mean_) / self.x_scale_
        means, stds = [], []
        for c, gp in enumerate(self.estimators_):
            if return_std:
                mu, sd = gp.predict(Xs, return_std=True)
                stds.append(sd * self.y_scale_[c])
            else:
                mu = gp.predict(Xs)
            means.append(mu * self.y_scale_[c])
        mean = np.column_stack(means)
        return (mean, np.column_stack(stds)) if return_std else mean

    # ------------------------------------------------------------------ CasADi export
    def _parts(self, c: int):
        gp = self.estimators_[c]
        k = _kernel_dict(gp.kernel_)
        return gp, k

    def relevant_features(self, tol: float = 1e-3) -> np.ndarray:
        """Which features each output's kernel responds to over the training data.

        Feature j is relevant to output c when 1/2 (span_j / l_cj)^2 > tol, span_j the range of
        feature j in the training data: otherwise the RBF factor of feature j changes by less
        than a fraction tol across the whole data (ARD has switched the feature off).

        Returns
        -------
        ndarray (n_outputs, n_features) of bool
        """
        self._check_fitted()
        check_range("GPResidual.relevant_features", "tol", tol, low=0.0)
        span = self.x_max_ - self.x_min_
        return 0.5 * (span[None, :] / self.length_scale_) ** 2 > tol

    def casadi_mean(self, z, *, relevance_tol: float = 0.0):
        """Posterior mean as a CasADi expression of the features z (n_features,).

        mean_c(z) = y_scale_c * sum_i alpha_ci s2_c exp(-1/2 |(zs - Z_ci) / l_c|^2),
        zs = (z - x_mean) / x_scale (Rasmussen & Williams, Alg. 2.1 line 4), built from the
        fitted GPs' ``X_train_``, ``alpha_`` and ``kernel_``. Works on SX and MX.

        Parameters
        ----------
        z : casadi expression or array (n_features,)
        relevance_tol : float
            0 (default): the exact mean (equal to :meth:`predict`). > 0: features that are not
            :meth:`relevant_features` at this tolerance are frozen at their training mean, so
            their RBF factors fold into the weights and the expression (and its derivatives
            in an NLP) shrinks; an output with no relevant feature, or whose mean cannot exceed
            ``relevance_tol * y_scale`` anywhere (sum_i |alpha_i| s2 below it: ARD switched the
            output off), becomes a constant. The change is at most about ``relevance_tol``
            times sum_i |alpha_i| s2 y_scale inside the data; measure it with :meth:`predict`
            when it matters.

        Returns
        -------
        casadi expression (n_outputs, 1)
        """
        self._check_fitted()
        check_range("GPResidual.casadi_mean", "relevance_tol", relevance_tol, low=0.0)
        zs = self._standardised(z)
        keep = (self.relevant_features(relevance_tol) if relevance_tol > 0
                else np.ones((self.n_outputs_, self.n_features_in_), dtype=bool))
        out = []
        for c in range(self.n_outputs_):
            gp, k = self._parts(c)
            w = np.asarray(gp.alpha_, dtype=float).ravel() * k["constant"] * self.y_scale_[c]
            Z = np.asarray(gp.X_train_, dtype=float)
            ls = np.asarray(k["length_scale"], dtype=float)
            on = keep[c]
            if not np.all(on):
                # Frozen at zs_j = 0 (the training mean): exp(-1/2 (Z_ij / l_j)^2) per point.
                w = w * np.exp(-0.5 * np.sum((Z[:, ~on] / ls[~on]) ** 2, axis=1))
            if not np.any(on) or (relevance_tol > 0
                                  and np.sum(np.abs(w)) <= relevance_tol * self.y_scale_[c]):
                # Nothing left to vary (or the whole output is below the tolerance, since
                # |mean| <= sum |w|): the constant mean at the training centre.
                k0 = np.exp(-0.5 * np.sum((Z[:, on] / ls[on]) ** 2, axis=1))
                out.append(ca.DM(float(np.dot(w, k0))))
                continue
            kz = self._kvec(zs[np.flatnonzero(on).tolist()], Z[:, on], {"length_scale": ls[on]})
            out.append(ca.dot(ca.DM(w), kz))
        return ca.vertcat(*out)

    def casadi_variance(self, z, *, latent: bool = False):
        """Posterior variance as a CasADi expression of the features z.

        var_c(z) = y_scale_c^2 max(0, s2_c + w_c - |L_c^-1 k_c(Z, z)|^2), w_c the WhiteKernel
        level (Alg. 2.1 lines 5-6; equal to ``predict(return_std=True)[1]**2``). With
        ``latent=True`` w_c is left out: the variance of the learned mean itself (epistemic),
        which is what cautious MPC propagates.

        Returns
        -------
        casadi expression (n_outputs, 1)
        """
        from scipy.linalg import solve_triangular

        self._check_fitted()
        zs = self._standardised(z)
        out = []
        for c in range(self.n_outputs_):
            gp, k = self._parts(c)
            kz = self._kvec(zs, gp.X_train_, k)
            Linv = solve_triangular(gp.L_, np.eye(len(gp.L_)), lower=True, check_finite=False)
            v = ca.mtimes(ca.DM(Linv * k["constant"]), kz)
            prior = k["constant"] + (0.0 if latent else k["noise_level"])
            out.append(self.y_scale_[c] ** 2 * ca.fmax(prior - ca.sumsqr(v), 0.0))
        return ca.vertcat(*out)

    def casadi_function(self, *, latent: bool = False, name: str = "gp_residual") -> ca.Function:
        """``Function(name, [z], [mean, var])`` on SX (see :meth:`casadi_mean`,
        :meth:`casadi_variance`)."""
        z = ca.SX.sym("z", self.n_features_in_)
        return ca.Function(name, [z], [self.casadi_mean(z), self.casadi_variance(z, latent=latent)],
                           ["z"], ["mean", "var"])

    def _standardised(self, z):
        if isinstance(z, (np.ndarray, list, tuple)):
            z = ca.DM(np.asarray(z, dtype=float).reshape(-1))
        if z.numel() != self.n_features_in_:
            raise ValueError(f"GPResidual: z must have {self.n_features_in_} elements; got {z.numel()}")
        z = ca.vec(z)
        return (z - ca.DM(self.x_mean_)) / ca.DM(self.x_scale_)

    @staticmethod
    def _kvec(zs, Z, k):
        """exp(-1/2 |(zs - Z_i) / l|^2) for every active point (the RBF without s2)."""
        inv_l = 1.0 / np.asarray(k["length_scale"], dtype=float)
        Zl = ca.DM(np.asarray(Z, dtype=float) * inv_l)  # (m, d)
        zl = zs * ca.DM(inv_l)
        m = Zl.shape[0]
        diff = ca.repmat(zl.T, m, 1) - Zl
        return ca.exp(-0.5 * ca.sum2(diff * diff))

    # ------------------------------------------------------------------ save / load
    def save(self, path) -> tuple[Path, Path]:
        """Write ``<path>.npz`` (plain arrays) and ``<path>.json`` (everything else).

        ``path`` may end in ``.npz`` or ``.json`` or neither. No pickles: the JSON holds the
        estimator's parameters, the fitted hyperparameters, the provenance, the package
        versions and the sha256 of the arrays; :meth:`load` rebuilds the GPs from them.

        Returns
        -------
        (npz path, json path)
        """
        self._check_fitted()
        stem = _stem(path)
        arrays: dict[str, np.ndarray] = {"x_mean": self.x_mean_, "x_scale": self.x_scale_,
                                         "x_min": self.x_min_, "x_max": self.x_max_,
                                         "y_scale": self.y_scale_}
        for c, gp in enumerate(self.estimators_):
            arrays[f"X_active_{c}"] = np.asarray(gp.X_train_, dtype=float)
            arrays[f"y_active_{c}"] = np.asarray(gp.y_train_, dtype=float).ravel()
            arrays[f"noise_active_{c}"] = np.broadcast_to(
                np.asarray(gp.alpha, dtype=float), (len(gp.X_train_),)).copy()
            arrays[f"alpha_{c}"] = np.asarray(gp.alpha_, dtype=float).ravel()
            arrays[f"cluster_sizes_{c}"] = self.cluster_sizes_[c]
        npz = stem.with_suffix(".npz")
        npz.parent.mkdir(parents=True, exist_ok=True)
        np.savez(npz, **arrays)
        meta = {
            "format": FORMAT_VERSION,
            "class": "usvopt.gp.GPResidual",
            "params": _jsonable(self.get_params()),
            "n_features": self.n_features_in_, "n_outputs": self.n_outputs_,
            "feature_names": self.feature_names_, "target_names": self.target_names_,
            "kernels": [_kernel_dict(g.kernel_) for g in self.estimators_],
            "hyper_kernels": self.hyper_kernels_,
            "log_marginal_likelihood": self.log_marginal_likelihood_.tolist(),
            "n_samples_fit": self.n_samples_fit_,
            "fit_warnings": self.fit_warnings_,
            "provenance": self.provenance_,
            "versions": _versions(),
            "arrays_sha256": _sha256(npz),
        }
        js = stem.with_suffix(".json")
        js.write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
        return npz, js

    @classmethod
    def load(cls, path) -> "GPResidual":
        """Read a model written by :meth:`save` (``<path>.npz`` + ``<path>.json``).

        The arrays must have the sha256 the JSON records (``arrays_sha256``, mandatory). The
        GPs are rebuilt with the saved hyperparameters fixed (``optimizer=None``) on the saved
        active set; the rebuilt posterior weights must match the saved ones (rtol 1e-6), else
        the model was saved by an incompatible scikit-learn and ``ValueError`` says so.

        Raises
        ------
        ValueError
            A file is missing, the JSON records no sha256 of the arrays or another one than
            theirs, or either file is malformed; the message names the file.
        """
        meta, js, npz = _checked_meta(path)
        try:
            return cls._from_saved(meta, npz)
        except ValueError as exc:
            if str(exc).startswith("GPResidual.load:"):
                raise
            bad = exc
        except (KeyError, IndexError, TypeError, AttributeError, OSError, zipfile.BadZipFile) as exc:
            bad = exc
        raise ValueError(f"GPResidual.load: {str(js)!r} / {str(npz)!r} is not a valid GPResidual "
                         f"model ({type(bad).__name__}: {bad})") from None

    @classmethod
    def _from_saved(cls, meta: dict, npz: Path) -> "GPResidual":
        """Rebuild from the JSON's contents and the (checked) arrays file."""
        from sklearn.gaussian_process import GaussianProcessRegressor

        params = dict(meta["params"])
        for key in ("length_scale_bounds", "noise_level_bounds"):
            params[key] = tuple(params[key])
        for key in ("feature_names", "target_names"):
            if params.get(key) is not None:
                params[key] = tuple(params[key])
        self = cls(**params)
        with np.load(npz, allow_pickle=False) as a:
            arr = {k: a[k] for k in a.files}
        d, p = int(meta["n_features"]), int(meta["n_outputs"])
        self.n_features_in_, self.n_outputs_ = d, p
        self.feature_names_, self.target_names_ = meta["feature_names"], meta["target_names"]
        self.x_mean_, self.x_scale_, self.y_scale_ = arr["x_mean"], arr["x_scale"], arr["y_scale"]
        self.x_min_, self.x_max_ = arr["x_min"], arr["x_max"]
        self.estimators_, self.cluster_sizes_ = [], []
        for c in range(p):
            k = meta["kernels"][c]
            kern = _kernel(d, constant=k["constant"], length_scale=k["length_scale"],
                           noise=k["noise_level"], length_scale_bounds=k["length_scale_bounds"],
                           constant_bounds=k["constant_bounds"],
                           noise_bounds=k["noise_level_bounds"])
            gp = GaussianProcessRegressor(kernel=kern, alpha=arr[f"noise_active_{c}"],
                                          optimizer=None, normalize_y=False)
            gp.fit(arr[f"X_active_{c}"], arr[f"y_active_{c}"])
            saved = arr[f"alpha_{c}"]
            scale = max(float(np.max(np.abs(saved))), 1e-300)
            if not np.allclose(gp.alpha_, saved, rtol=1e-6, atol=1e-6 * scale):
                raise ValueError(
                    f"GPResidual.load: the posterior of output {c} rebuilt here differs from the "
                    f"saved one (saved with scikit-learn {meta['versions'].get('scikit-learn')}); "
                    "retrain with `python -m benchmarks.training.train_gp`")
            # The fitted value, not the one recomputed at fixed theta (equal to rounding).
            gp.log_marginal_likelihood_value_ = float(meta["log_marginal_likelihood"][c])
            self.estimators_.append(gp)
            self.cluster_sizes_.append(arr[f"cluster_sizes_{c}"])
        self.hyper_kernels_ = meta["hyper_kernels"]
        self.n_samples_fit_ = int(meta["n_samples_fit"])
        self.fit_warnings_ = list(meta["fit_warnings"])
        self.provenance_ = meta["provenance"]
        self.versions_ = meta["versions"]
        self._set_summaries()
        return self


def _checked_meta(path) -> tuple[dict, Path, Path]:
    """The JSON of a saved model, once its arrays are checked against its sha256.

    Returns
    -------
    (meta dict, json path, npz path)
    """
    stem = _stem(path)
    js, npz = stem.with_suffix(".json"), stem.with_suffix(".npz")
    for f in (js, npz):
        if not f.is_file():
            raise ValueError(f"GPResidual.load: no such file {str(f)!r}")
    try:
        meta = json.loads(js.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"GPResidual.load: {str(js)!r} is not a readable JSON file "
                         f"({type(exc).__name__}: {exc})") from None
    if (not isinstance(meta, dict) or meta.get("format") != FORMAT_VERSION
            or meta.get("class") != "usvopt.gp.GPResidual"):
        raise ValueError(f"GPResidual.load: {str(js)!r} is not a GPResidual model of format "
                         f"{FORMAT_VERSION}")
    recorded = meta.get("arrays_sha256")
    if not isinstance(recorded, str) or not _SHA256.fullmatch(recorded):
        raise ValueError(f"GPResidual.load: {str(js)!r} records no valid sha256 of its arrays "
                         f"(arrays_sha256 must be 64 hex digits; got {recorded!r}); re-save the "
                         "model with GPResidual.save (python -m benchmarks.train_gp)")
    digest = _sha256(npz)
    if recorded != digest:
        raise ValueError(f"GPResidual.load: {str(npz)!r} does not match its JSON {str(js)!r} "
                         f"(sha256 differs: {digest}, recorded {recorded})")
    return meta, js, npz


def checked_arrays_sha256(path) -> str:
    """The sha256 of a saved model's arrays, once checked against the one its JSON records.

    Raises
    ------
    ValueError
        As :meth:`GPResidual.load` for missing, unhashed or mismatched files.
    """
    return _checked_meta(path)[0]["arrays_sha256"]


def _stem(path) -> Path:
    p = Path(path)
    return p.with_suffix("") if p.suffix in (".npz", ".json") else p


#: A sha256 hex digest, as :meth:`GPResidual.save` records it.
_SHA256 = re.compile(r"[0-9a-f]{64}")


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for name in ("scikit-learn", "numpy", "scipy", "casadi"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:  # pragma: no cover
            out[name] = None
    return out
