"""An online residual model: recursive Bayesian regression with forgetting, for GP-MPC.

The offline GP (:class:`usvopt.gp.GPResidual`) is trained on other trials; on a Table 5 trial
(its own plant perturbation, current and bias) what it learned averages out. This module
learns *this* vessel's velocity residual while it drives:

    r(z) = mu_0(z) + W phi(z),    phi(z) = [1, (z_1..6 - z_mean) / z_scale, cos psi, sin psi]  (9,)

z = [u, v, r, tau_u, tau_v, tau_r, cos psi, sin psi] (:data:`RAW_FEATURES`), mu_0 the offline
model's posterior mean of the first six (the prior mean; zero without one), W (3 x 9) the
online weights: per channel an affine model of (nu, tau) (the plant perturbation to first
order about the operating point) plus a slow bias: the constant and the cos psi, sin psi
terms, which are exactly the body-frame components of a force constant in the NED frame,
R(psi)^T b (Fossen 2021, eq. 2.18; the Gauss-Markov bias and, through the damping of the
relative velocity, the current enter so). It is the
weight-space view of a GP with the linear kernel k(z, z') = phi(z)^T S0 phi(z') added to the
offline mean (Rasmussen & Williams 2006, sec. 2.1.2), updated in information form with
exponential forgetting of the data, not of the prior:

    J_n = lambda J_{n-1} + (1 - lambda) J_0 + phi_n phi_n^T / s^2,    J_0 = S0^-1,
    b_n = lambda b_{n-1} + (1 - lambda) J_0 W_0 + phi_n (y_n - mu_0(z_n)) / s^2,
    w_n = J_n^-1 b_n,   (J, b)_0 = (J_0, J_0 W_0),

which equals, exactly, the batch posterior on the whole past with weights lambda^(n - i),
J_n = J_0 + sum_i lambda^(n-i) phi_i phi_i^T / s^2, b_n = J_0 W_0 + sum_i lambda^(n-i) phi_i e_i / s^2 (the identity the tests check to 1e-8):
so the prior bounds the covariance (no wind-up in a direction the data stop exciting) and the
update costs O(7^3) per channel and a fixed 3 x 7 x 7 memory, whatever the run length.

Which anchor
------------
The weights reach the MPC as NLP *parameters* each step, like safe-control-gym's GP-MPC
passes its sparse GP's inducing points and weights (no rebuild). L4acados' online
dictionary of up to 200 raw points is not followed: the targets here are noise-dominated
(per-sample signal-to-noise about 0.1-0.3, results/gpmpc/oracle.md), so a 200-point window of
raw samples averages over 20 s only and its kernel sum costs 200 evaluations per OCP stage;
exponential forgetting (the role of Bartels et al.'s temporal Matern-1/2 factor) weights the
whole past at a fixed cost, and the affine features are what the oracle shows a per-trial
mismatch to be over the operating range of one run.

Targets
-------
:func:`online_targets`: the mean residual over a sliding window of m control periods from the
measurements at the control instants (the controller sees no others): its noise falls as 1/m,
and its feature and target noises are uncorrelated.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin

from .validation import check_range

__all__ = ["OnlineResidual", "WindowTargets", "online_targets", "N_BASIS", "RAW_FEATURES",
           "N_RAW"]

#: Size of phi(z): a constant, the 6 standardised features, cos psi and sin psi.
N_BASIS = 9
#: The raw features z of :class:`OnlineResidual` (the heading enters as cos and sin).
RAW_FEATURES = ("u", "v", "r", "tau_u", "tau_v", "tau_r", "cos_psi", "sin_psi")
N_RAW = len(RAW_FEATURES)


def online_targets(nu: np.ndarray, tau: np.ndarray, h: float,
                   a_nom: Callable[[np.ndarray, np.ndarray], np.ndarray], *,
                   psi: np.ndarray, window: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Features and residual targets from measured velocities at the control instants.

    Sample j covers the ``window`` = m periods [t_j, t_j+m]:

        z_j = [mean_i nu_mid,i, mean_i tau_i, mean_i cos psi_mid,i, mean_i sin psi_mid,i],
        nu_mid,i = (nu_i + nu_i+1) / 2 (and cos, sin psi likewise),
        y_j = (nu_j+m - nu_j) / (m h) - mean_i a_nom(nu_mid,i, tau_i),   i = j .. j+m-1,

    the period's mean residual. For an affine model r(z) = W phi(z) the mean of r over the
    window is r at the mean features, so the samples are consistent for it; the target's noise,
    sqrt(2) sigma_nu / (m h), falls as 1 / m (the one-step targets' noises telescope), and the
    noise of the features (a trapezoid mean of the measurements, end weights 1 / 2m) is
    uncorrelated with it (no errors-in-variables slope). m = 1 is the two-sample midpoint
    estimator of :func:`usvopt.gp.transitions`.

    Parameters
    ----------
    nu : array (n + 1, 3)
        Measured body velocities at t_0 .. t_n [m/s, m/s, rad/s].
    tau : array (n, 3)
        Force applied over each period [N, N, N m].
    h : float
        Period [s].
    a_nom : callable
        ``a_nom(nu (n, 3), tau (n, 3)) -> (n, 3)``: the nominal body acceleration
        M^-1 (tau - C nu - D nu) [m/s^2, m/s^2, rad/s^2].
    psi : array (n + 1,)
        Measured heading at t_0 .. t_n [rad].
    window : int
        m >= 1.

    Returns
    -------
    z (n - m + 1, 8), y (n - m + 1, 3)
    """
    from .validation import check_int

    nu = np.asarray(nu, dtype=float).reshape(-1, 3)
    tau = np.asarray(tau, dtype=float).reshape(-1, 3)
    h = check_range("online_targets", "h", h, low=0.0, low_open=True)
    m = check_int("online_targets", "window", window, low=1)
    psi = np.asarray(psi, dtype=float).reshape(-1)
    if len(nu) != len(tau) + 1 or len(psi) != len(nu):
        raise ValueError(f"online_targets: nu and psi need one row more than tau; got "
                         f"{len(nu)}, {len(psi)} and {len(tau)}")
    n = len(tau)
    if n < m:
        return np.zeros((0, N_RAW)), np.zeros((0, 3))
    mid = 0.5 * (nu[:-1] + nu[1:])
    cs = np.column_stack([np.cos(psi), np.sin(psi)])
    cs_mid = 0.5 * (cs[:-1] + cs[1:])
    a = np.asarray(a_nom(mid, tau), dtype=float).reshape(n, 3)

    def wmean(v):
        c = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(v, axis=0)])
        return (c[m:] - c[:-m]) / m

    if m == 1:
        z_nu, z_tau, z_cs, a_bar = mid, tau, cs_mid, a
    else:
        z_nu, z_tau, z_cs, a_bar = wmean(mid), wmean(tau), wmean(cs_mid), wmean(a)
    y = (nu[m:] - nu[:-m]) / (m * h) - a_bar
    return np.column_stack([z_nu, z_tau, z_cs]), y


class OnlineResidual(RegressorMixin, BaseEstimator):
    """Recursive Bayesian regression of the 3 residual channels with forgetting.

    Parameters
    ----------
    z_mean, z_scale : sequence of 6 float
        Standardisation of the first six features [feature units] (the offline model's
        ``x_mean_``, ``x_scale_``).
    prior_std : sequence of 3 float
        Prior standard deviation of each weight of channel c [target units], S0 = diag(.^2).
    noise_std : sequence of 3 float
        Noise of one target of channel c [target units].
    forgetting : float
        lambda in (0, 1]: a sample's weight decays by lambda per later sample (1: no
        forgetting; lambda = exp(-h / T) forgets on a time scale T).
    prior_mean : callable, optional
        ``prior_mean(Z (n, 8)) -> (n, 3)``, mu_0 (e.g. the offline GP's mean as the OCP
        compiles it); zero when None.
    coef_prior : array (3, 9), optional
        Prior mean of the weights W_0 (zero when None): the model starts from
        mu_0 + W_0 phi (e.g. W_0 the affine projection of an offline model).
    gate : float
        Innovation gate of :meth:`partial_fit` [standard deviations] (a Kalman filter's
        validation gate): a sample whose target differs from the prediction by more than
        ``gate`` predictive standard deviations sqrt(s^2 + phi^T J^-1 phi) on any channel is
        skipped (transients, saturation edges); ``inf`` (default) learns from every sample.
        :meth:`fit` does not gate.

    Attributes
    ----------
    coef_ : ndarray (3, 9)
        Posterior mean weights W.
    info_ : ndarray (3, 9, 9)
        Posterior information (inverse covariance) matrices J_c.
    cov_ : ndarray (3, 9, 9)
        Posterior covariances J_c^-1.
    n_updates_ : int
        Samples learned from since the last :meth:`reset` / :meth:`fit`.
    n_rejected_ : int
        Samples :meth:`partial_fit` skipped at the gate since then.
    """

    def __init__(self, *, z_mean: Sequence[float] = (0.0,) * 6,
                 z_scale: Sequence[float] = (1.0,) * 6,
                 prior_std: Sequence[float] = (1.0, 1.0, 1.0),
                 noise_std: Sequence[float] = (1.0, 1.0, 1.0), forgetting: float = 1.0,
                 prior_mean: Callable[[np.ndarray], np.ndarray] | None = None,
                 coef_prior=None, gate: float = np.inf):
        self.z_mean = z_mean
        self.z_scale = z_scale
        self.prior_std = prior_std
        self.noise_std = noise_std
        self.forgetting = forgetting
        self.prior_mean = prior_mean
        self.coef_prior = coef_prior
        self.gate = gate

    # ------------------------------------------------------------------ validation
    def _vec(self, name: str, n: int, positive: bool) -> np.ndarray:
        v = getattr(self, name)
        try:
            a = np.asarray(v, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"OnlineResidual.{name} must be {n} real numbers; got {v!r}") from None
        if a.size != n or not np.all(np.isfinite(a)) or (positive and np.any(a <= 0)):
            req = "positive finite" if positive else "finite"
            raise ValueError(f"OnlineResidual.{name} must be {n} {req} numbers; got {v!r}")
        return a

    def _setup(self) -> None:
        self._mu = self._vec("z_mean", 6, False)
        self._sc = self._vec("z_scale", 6, True)
        self._s0 = self._vec("prior_std", 3, True)
        self._sn = self._vec("noise_std", 3, True)
        self._lam = check_range("OnlineResidual", "forgetting", self.forgetting, low=0.0,
                                high=1.0, low_open=True)
        if self.prior_mean is not None and not callable(self.prior_mean):
            raise ValueError(f"OnlineResidual.prior_mean must be callable or None; "
                             f"got {self.prior_mean!r}")
        try:
            self._gate = float(self.gate)
        except (TypeError, ValueError):
            raise ValueError(f"OnlineResidual.gate must be a positive number; got {self.gate!r}") from None
        if not self._gate > 0:
            raise ValueError(f"OnlineResidual.gate must be a positive number; got {self.gate!r}")
        self._J0 = np.stack([np.eye(N_BASIS) / s**2 for s in self._s0])
        if self.coef_prior is None:
            self._w0 = np.zeros((3, N_BASIS))
        else:
            w0 = np.asarray(self.coef_prior, dtype=float)
            if w0.shape != (3, N_BASIS) or not np.all(np.isfinite(w0)):
                raise ValueError(f"OnlineResidual.coef_prior must be a finite (3, {N_BASIS}) "
                                 f"array or None; got shape {w0.shape}")
            self._w0 = w0.copy()
        # J_0 W_0, the information vector of the prior (kept by the forgetting).
        self._b0 = np.einsum("cij,cj->ci", self._J0, self._w0)
        self._w_noise = 1.0 / self._sn**2

    @staticmethod
    def _check_XY(X, Y=None, where: str = "fit"):
        try:
            Z = np.atleast_2d(np.asarray(X, dtype=float))
        except (TypeError, ValueError):
            raise ValueError(f"OnlineResidual.{where}: X must be real numbers") from None
        if Z.ndim != 2 or Z.shape[1] != N_RAW or not np.all(np.isfinite(Z)):
            raise ValueError(f"OnlineResidual.{where}: X must be finite, shape (n, {N_RAW}); "
                             f"got shape {Z.shape}")
        if Y is None:
            return Z
        Yy = np.atleast_2d(np.asarray(Y, dtype=float))
        if Yy.shape != (len(Z), 3) or not np.all(np.isfinite(Yy)):
            raise ValueError(f"OnlineResidual.{where}: Y must be finite, shape ({len(Z)}, 3); "
                             f"got shape {Yy.shape}")
        return Z, Yy

    # ------------------------------------------------------------------ model
    def basis(self, X) -> np.ndarray:
        """phi(z) for each row of X (n, 8) -> (n, 9)."""
        Z = self._check_XY(X, where="basis")
        if not hasattr(self, "_mu"):
            self._setup()
        return np.column_stack([np.ones(len(Z)), (Z[:, :6] - self._mu) / self._sc, Z[:, 6:8]])

    def _prior(self, Z: np.ndarray) -> np.ndarray:
        if self.prior_mean is None:
            return np.zeros((len(Z), 3))
        return np.asarray(self.prior_mean(Z), dtype=float).reshape(len(Z), 3)

    def reset(self) -> "OnlineResidual":
        """Forget every sample: the posterior is the prior (W = W_0, J = J_0)."""
        self._setup()
        self.info_ = self._J0.copy()
        self._b = self._b0.copy()
        self.coef_ = self._w0.copy()
        self.cov_ = np.linalg.inv(self.info_)
        self.n_updates_ = 0
        self.n_rejected_ = 0
        return self

    def fit(self, X, Y) -> "OnlineResidual":
        """Batch posterior on the samples in order, sample i weighted lambda^(n - 1 - i).

        Parameters
        ----------
        X : array (n, 8)
        Y : array (n, 3)
            Residual targets [m/s^2, m/s^2, rad/s^2].
        """
        self.reset()
        Z, Yy = self._check_XY(X, Y)
        n = len(Z)
        if n == 0:
            return self
        Phi = self.basis(Z)
        E = Yy - self._prior(Z)
        wts = self._lam ** np.arange(n - 1, -1, -1, dtype=float)
        G = np.einsum("i,ij,ik->jk", wts, Phi, Phi)
        for c in range(3):
            self.info_[c] = self._J0[c] + G * self._w_noise[c]
            self._b[c] = self._b0[c] + (wts * E[:, c]) @ Phi * self._w_noise[c]
        self.n_updates_ = n
        self._solve()
        return self

    def partial_fit(self, X, Y) -> "OnlineResidual":
        """Recursive update with the samples in order (the first call after construction
        starts from the prior): J <- lambda J + (1 - lambda) J_0 + phi phi^T / s^2,
        b <- lambda b + phi e / s^2, one sample at a time; then W = J^-1 b."""
        if not hasattr(self, "info_"):
            self.reset()
        Z, Yy = self._check_XY(X, Y, "partial_fit")
        if len(Z) == 0:
            return self
        Phi = self.basis(Z)
        E = Yy - self._prior(Z)
        lam, J0, wn = self._lam, self._J0, self._w_noise
        gated = np.isfinite(self._gate)
        n_used = 0
        for phi, e in zip(Phi, E):
            if gated:
                if n_used:
                    self._solve()
                innov = e - self.coef_ @ phi
                var = self._sn**2 + np.einsum("i,cij,j->c", phi, self.cov_, phi)
                if np.any(np.abs(innov) > self._gate * np.sqrt(var)):
                    self.n_rejected_ += 1
                    continue
            n_used += 1
            outer = np.outer(phi, phi)
            for c in range(3):
                self.info_[c] = lam * self.info_[c] + (1.0 - lam) * J0[c] + outer * wn[c]
                self._b[c] = lam * self._b[c] + (1.0 - lam) * self._b0[c] + phi * (e[c] * wn[c])
        self.n_updates_ += n_used
        self._solve()
        return self

    def _solve(self) -> None:
        L = np.linalg.cholesky(self.info_)
        eye = np.eye(N_BASIS)
        Linv = np.linalg.solve(L, np.broadcast_to(eye, L.shape))
        self.cov_ = np.einsum("cji,cjk->cik", Linv, Linv)
        self.coef_ = np.einsum("cij,cj->ci", self.cov_, self._b)

    def _check_fitted(self) -> None:
        if not hasattr(self, "info_"):
            raise ValueError("OnlineResidual: call reset(), fit() or partial_fit() first")

    def predict(self, X, return_std: bool = False):
        """Posterior mean mu_0(z) + W phi(z) (n, 3); with ``return_std`` also the standard
        deviation of the learned part, sqrt(phi^T J_c^-1 phi) (n, 3) (latent: no target
        noise)."""
        self._check_fitted()
        Z = self._check_XY(X, where="predict")
        Phi = self.basis(Z)
        mean = self._prior(Z) + Phi @ self.coef_.T
        if not return_std:
            return mean
        var = np.einsum("ni,cij,nj->nc", Phi, self.cov_, Phi)
        return mean, np.sqrt(np.maximum(var, 0.0))

    # ------------------------------------------------------------------ as NLP parameters
    def parameters(self) -> np.ndarray:
        """W as a flat vector (27,), row by row (channel-major): the NLP's parameter values."""
        self._check_fitted()
        return self.coef_.ravel().copy()

    def casadi_basis(self, x, u) -> Any:
        """phi as a CasADi expression (9, 1) of a state x (6,) and force u (3,)."""
        import casadi as ca

        if not hasattr(self, "_mu"):
            self._setup()
        z = ca.vertcat(x[3], x[4], x[5], u[0], u[1], u[2])
        zs = (z - ca.DM(self._mu)) / ca.DM(self._sc)
        return ca.vertcat(1, zs, ca.cos(x[2]), ca.sin(x[2]))


class WindowTargets:
    """The streaming form of :func:`online_targets`: push one control instant at a time,
    get the newest window's sample; memory fixed at ``window`` periods.

    Parameters
    ----------
    h : float
        Control period [s].
    a_nom : callable
        ``a_nom(nu (1, 3), tau (1, 3)) -> (1, 3)``, as for :func:`online_targets`.
    window : int
        m >= 1.
    """

    def __init__(self, h: float, a_nom: Callable[[np.ndarray, np.ndarray], np.ndarray], *,
                 window: int = 1):
        from collections import deque

        from .validation import check_int

        self.h = check_range("WindowTargets", "h", h, low=0.0, low_open=True)
        self.window = check_int("WindowTargets", "window", window, low=1)
        self._a_nom = a_nom
        self._nu = deque(maxlen=self.window + 1)
        self._mid = deque(maxlen=self.window)
        self._tau = deque(maxlen=self.window)
        self._acc = deque(maxlen=self.window)
        self._cs = deque(maxlen=self.window)
        self._cs_last = None

    def reset(self) -> None:
        """Forget every measurement."""
        for d in (self._nu, self._mid, self._tau, self._acc, self._cs):
            d.clear()
        self._cs_last = None

    def push(self, x: np.ndarray, tau_prev: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
        """Add the measured state x (6,) [m, m, rad, m/s, m/s, rad/s] at a control instant and
        the force applied over the period that ended there (ignored for the first instant
        after a reset).

        Returns
        -------
        (z (1, 8), y (1, 3)) of the window ending here, or None while fewer than ``window``
        periods are stored.
        """
        x = np.asarray(x, dtype=float).reshape(6)
        nu = x[3:6].copy()
        cs = np.array([np.cos(x[2]), np.sin(x[2])])
        if tau_prev is None:
            self.reset()
        elif self._nu:
            tau = np.asarray(tau_prev, dtype=float).reshape(3).copy()
            mid = 0.5 * (self._nu[-1] + nu)
            self._mid.append(mid)
            self._cs.append(0.5 * (self._cs_last + cs))
            self._tau.append(tau)
            # A copy: a_nom may return a buffer it reuses (usvopt.fastcall.FastFunction).
            self._acc.append(np.array(self._a_nom(mid[None], tau[None]), dtype=float).reshape(3))
        self._nu.append(nu)
        self._cs_last = cs
        if len(self._mid) < self.window:
            return None
        m = self.window
        z = np.concatenate([np.mean(self._mid, axis=0), np.mean(self._tau, axis=0),
                            np.mean(self._cs, axis=0)])
        y = (self._nu[-1] - self._nu[0]) / (m * self.h) - np.mean(self._acc, axis=0)
        return z[None], y[None]
