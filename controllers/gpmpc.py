"""``gpmpc``: the NMPC with its prediction model corrected by a learned GP residual.

A configuration of :class:`controllers.ocp.MPCController` (the ``nmpc`` OCP, solver, warm
start, fallback and telemetry, unchanged) whose dynamics hook is

    x_{k+1} = F_nom(x_k, u_k) + [0, 0, 0, h mu(z_k)],   z_k = [u_k, v_k, r_k, tau_k]

(:func:`controllers.ocp.with_residual`), mu the posterior mean of a fitted
:class:`usvopt.gp.GPResidual`, compiled into the CasADi graph as an SX expression
(Hewing, Kabzan & Zeilinger 2020, eq. 3; Kabzan et al. 2019). The OCP is built once.

Which GP
--------
``gp_model`` names a committed model in ``controllers/data`` (written by
``python -m benchmarks.training.train_gp``) or gives the path of any saved ``GPResidual``:

``"table5"`` (default)
    Trained on the Table 5 scenario ``sports-boundary-v1`` as it is (training seeds
    ``GP_TRAIN_SEED``): the row Table 5 reports.
``"set-a"``
    Trained on the same scenario with the true plant = Set A (Skjetne et al. 2004) while the
    controllers keep Set B: a structured mismatch a GP can learn (see ``results/gpmpc``).

Online learning (default)
-------------------------
With ``online=True`` the residual is W phi(z) (:class:`usvopt.gp_online.OnlineResidual`:
phi = [1, standardised (nu, tau), cos psi, sin psi], an affine model of (nu, tau) plus a slow
bias fixed in the NED frame), W (3 x 9) learned during the run, starting from the offline GP
(``online_prior``: by default its mean projected on phi, W_0; or its mean itself added in the
OCP, at its cost per step), by recursive Bayesian regression
with exponential forgetting of the data on a time scale ``online_forget_time`` (its
docstring says which anchor it follows and why). Each control
step first forms the newest sample from the measurements (:class:`usvopt.gp_online.
WindowTargets`: the mean residual over the last ``online_window`` periods), updates W (fixed
cost and memory), and passes W to the NLP as its user parameters: the solver is built once,
the data reach it as parameter values (as safe-control-gym's GP-MPC passes inducing points
and weights). ``reset()`` returns W to the prior. ``online=False`` is the offline model
alone, as before.

Hyperparameters: the features are standardised as in the offline fit (its ``x_mean_``,
``x_scale_``); the noise of a window target is the offline fit's target RMS (``y_scale_``,
whose training targets are sensor noise almost entirely: results/gpmpc/oracle.md) converted
from the offline midpoint estimator (period_steps samples per period) to the m-period window,
y_scale sqrt(2 sum_j s_j^2) / (m h); the offline kernel's signal level sits at its lower bound
(the offline GP learned nothing on this scenario), so the weights' prior standard deviation
``online_prior_std`` is set from the oracle's residual size on TUNE_SEED instead
(results/gpmpc/README.md, "Online residual").

Cautious mode (off by default)
------------------------------
With ``cautious=True`` the clearance of every obstacle is tightened at node k by
``cautious_beta`` standard deviations of the predicted position, capped at ``cautious_max``
[m]. The covariance is propagated outside the NLP along the previous plan shifted by one
stage (as safe-control-gym's GP-MPC does), by linearisation of the learned dynamics
(Hewing et al. 2020, sec. IV-B):

    Sigma_0 = 0,   Sigma_{k+1} = A_k Sigma_k A_k^T + B_d diag(h^2 var(z_k)) B_d^T,

A_k = dF/dx of nominal + GP mean at the plan's (x_k, u_k), B_d = [0; I_3], var the GP's
latent variance (online: the online posterior's, phi^T Cov(W_c) phi, in place of the offline
GP's) (its uncertainty about the mean, without the white-noise level, which here
is mostly sensor noise in the training targets and not a process noise); the margin is
beta sqrt(lambda_max) of the 2x2 position block. The first step (no plan yet) is not
tightened. Telemetry ``gp_margin_max`` [m] reports the largest margin applied.

References
----------
Hewing, Kabzan & Zeilinger, IEEE TCST 28(6), 2020. Kabzan, Hewing, Liniger & Zeilinger,
IEEE RA-L 4(4), 2019.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from usvopt.validation import check_choice, check_int, check_range, check_vector
from usvopt.fastcall import FastFunction
from usvopt.interface import Command, Observation

from .ocp import MPCController, MPCParams, with_residual

__all__ = ["GPMPC", "GPMPCParams", "MODELS", "DATA_DIR", "model_path", "model_sha256",
           "load_model"]

#: Where the committed fitted models live.
DATA_DIR = Path(__file__).resolve().parent / "data"
#: Committed models: name -> file stem in :data:`DATA_DIR`.
MODELS = {"table5": "gp_residual", "set-a": "gp_residual_set_a"}


def model_path(name: str) -> Path:
    """The file stem of a committed model name or a user's path (``.npz``/``.json`` optional).

    Raises
    ------
    ValueError
        Neither a committed name nor an existing saved model.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"GPMPCParams.gp_model must be a model name or a path; got {name!r}")
    stem = DATA_DIR / MODELS[name] if name in MODELS else Path(name)
    if stem.suffix in (".npz", ".json"):
        stem = stem.with_suffix("")
    if not (stem.with_suffix(".npz").is_file() and stem.with_suffix(".json").is_file()):
        raise ValueError(
            f"GPMPCParams.gp_model must be one of {', '.join(map(repr, MODELS))} or the path of "
            f"a saved GPResidual (.npz + .json); got {name!r} (no such model; "
            "`python -m benchmarks.training.train_gp` writes them)")
    return stem


def model_sha256(stem: Path) -> str:
    """sha256 of a saved model's arrays, as its JSON records it, checked against the arrays.

    Raises
    ------
    ValueError
        The model's files are missing or malformed, record no sha256, or their arrays have
        another one (:meth:`usvopt.gp.GPResidual.load` says which).
    """
    from usvopt.gp import checked_arrays_sha256

    return checked_arrays_sha256(stem)


def load_model(name: str):
    """Load a :class:`usvopt.gp.GPResidual` by committed name or path."""
    from usvopt.gp import GPResidual

    return GPResidual.load(model_path(name))


@dataclass(frozen=True, kw_only=True)
class GPMPCParams(MPCParams):
    """Parameters of ``gpmpc``: those of ``nmpc`` (:class:`~controllers.ocp.MPCParams`, its
    solver fatrop as :class:`controllers.nmpc.NMPCParams`'s) plus the GP and the cautious
    option. fatrop takes the GP residual unchanged (it enters each stage's gap-closing rows,
    so the stage structure is the same); on 3 TUNE_SEED trials it tracked as IPOPT did, with
    no fallback and further from the iteration cap (results/peers/tune_seed/README.md,
    "gpmpc"), so the two rows differ by the dynamics hook alone.

    Attributes
    ----------
    gp_model : str
        A committed model (:data:`MODELS`: ``"table5"``, ``"set-a"``) or a path to a saved
        :class:`usvopt.gp.GPResidual`.
    cautious : bool
        Tighten the obstacle clearance by the propagated GP uncertainty (see the module).
    cautious_beta : float
        Standard deviations of predicted position added to the clearance [-].
    cautious_max : float
        Cap on the added clearance [m] (keeps the tightened problem close to the nominal one
        when the plan leaves the data).
    online : bool
        Learn the residual during the run (see the module); False: the offline model alone.
    online_window : int
        Control periods m per online sample (:class:`usvopt.gp_online.WindowTargets`).
    online_forget_time : float
        Forgetting time scale T [s]: a sample's weight decays as exp(-age / T).
    online_prior_std : tuple of 3 float
        Prior standard deviation of each online weight, per channel [m/s^2, m/s^2, rad/s^2]
        (per unit of standardised feature).
    online_gate : float
        Innovation gate [standard deviations]: a window sample whose target differs from the
        prediction by more (any channel; predictive sd from the posterior and the noise) is
        skipped (``inf``: learn from every sample). Telemetry ``gp_online_rejected`` counts
        them since reset.
    online_prior : {"projected", "offline", "zero"}
        What the online model starts from. ``"projected"`` (default): the offline GP's mean
        projected by least squares on the online basis at the GP's active points (the prior
        weights W_0; the OCP carries the online term only). ``"offline"``: the offline GP's
        mean itself as the prior mean mu_0, compiled into the OCP beside the online term (the
        exact offline start, at the offline GP's cost per step: results/gpmpc/README.md).
        ``"zero"``: the nominal model.
    gp_model_sha256 : str, optional
        sha256 of the model's arrays; when given, the loaded model must match it.
        :meth:`GPMPC.get_params` reports the loaded model's, so a run's parameters (and the
        benchmark runner's identity hash) pin the exact model, and a retrained model never
        reuses results of the old one.
    residual_hold : bool
        How a stage longer than the GP's base step h uses the residual: ``False`` applies
        nominal base step + GP m times (the transition the GP learned, exact for it); ``True``
        evaluates the GP once at the stage's start and holds it over the stage as an extra
        force (:func:`controllers.ocp.with_residual`), one RK4 step per stage as in ``nmpc``
        (default: the same closed-loop tracking at a fraction of ``False``'s time per step, the
        stage's residual changing little over 0.3 s; results/gpmpc/README.md).
    relevance_tol : float
        Features whose ARD length scale makes the kernel vary by less than this fraction
        over the training data are frozen in the OCP's copy of the GP mean
        (:meth:`usvopt.gp.GPResidual.casadi_mean`); 0 keeps the exact mean. The pruned mean
        differs from the exact one by far less than the GP's own error (measured in
        ``results/gpmpc``) and costs a fraction of it in the NLP's derivatives.
    """

    solver: str = "fatrop"
    gp_model: str = "table5"
    gp_model_sha256: str | None = None
    relevance_tol: float = 1e-2
    residual_hold: bool = True
    cautious: bool = False
    cautious_beta: float = 2.0
    cautious_max: float = 0.5
    online: bool = True
    online_window: int = 10
    online_forget_time: float = 30.0
    online_prior_std: tuple = (0.01, 0.01, 0.03)
    online_gate: float = 5.0
    online_prior: str = "projected"

    def __post_init__(self):
        super().__post_init__()
        stem = model_path(self.gp_model)
        if self.gp_model_sha256 is not None:
            actual = model_sha256(stem)
            if self.gp_model_sha256 != actual:
                raise ValueError(
                    f"GPMPCParams.gp_model_sha256 does not match the model {self.gp_model!r} "
                    f"(its arrays have sha256 {actual}); got {self.gp_model_sha256!r}")
        if not isinstance(self.residual_hold, bool):
            raise ValueError(
                f"GPMPCParams.residual_hold must be True or False; got {self.residual_hold!r}")
        if not isinstance(self.cautious, bool):
            raise ValueError(f"GPMPCParams.cautious must be True or False; got {self.cautious!r}")
        check_range(self, "cautious_beta", low=0.0)
        check_range(self, "cautious_max", low=0.0)
        check_range(self, "relevance_tol", low=0.0, high=1.0)
        if not isinstance(self.online, bool):
            raise ValueError(f"GPMPCParams.online must be True or False; got {self.online!r}")
        check_int(self, "online_window", low=1, high=1000)
        check_range(self, "online_forget_time", low=0.0, low_open=True)
        check_vector(self, "online_prior_std", size=3, low=0.0, low_open=True)
        check_range(self, "online_gate", low=0.0, low_open=True)
        check_choice(self, "online_prior", ("projected", "offline", "zero"))


class GPMPC(MPCController):
    """NMPC whose prediction model is nominal RK4 + the GP posterior mean (``gpmpc``)."""

    Params = GPMPCParams
    name = "gpmpc"

    def __init__(self, model, dt, **params):
        self._margin_max = 0.0
        super().__init__(model, dt, **params)
        self._propagate = self._build_propagation() if self.params.cautious else None

    # ------------------------------------------------------------------ hooks
    def dynamics(self):
        """Nominal RK4 + h * GP mean (the GP loaded here, once, at build time)."""
        from usvopt.gp import FEATURES, feature_expr
        from usvopt.gp_online import N_BASIS

        pr = self.params
        self.gp = load_model(pr.gp_model)
        names = list(self.gp.feature_names_)
        if self.gp.n_outputs_ != 3 or not set(names) <= set(FEATURES):
            raise ValueError(
                f"GPMPCParams.gp_model: the GP maps {names} to {self.gp.n_outputs_} outputs; "
                f"gpmpc needs features among {list(FEATURES)} and 3 outputs (u, v, r residuals)")
        self._features = names
        prov = self.gp.provenance_
        h_gp = prov.get("h")
        if h_gp is not None and abs(float(h_gp) - self.period) > 1e-12:
            raise ValueError(
                f"GPMPCParams.period_steps: the GP was trained on {h_gp:g} s transitions; "
                f"this controller's period is {self.period:g} s")
        n_sub_gp = prov.get("n_sub")
        if n_sub_gp is not None and int(n_sub_gp) != pr.n_sub:
            raise ValueError(
                f"GPMPCParams.n_sub: the GP learned the residual of {n_sub_gp} RK4 sub-steps; "
                f"got n_sub = {pr.n_sub}")
        gp, tol = self.gp, pr.relevance_tol
        if not pr.online:
            return with_residual(self.model, self.period,
                                 lambda x, u: gp.casadi_mean(feature_expr(x, u, names),
                                                             relevance_tol=tol),
                                 pr.n_sub, hold=pr.residual_hold)
        self.learner = self._build_learner()
        learner = self.learner

        def residual(x, u, *, p):
            W = ca.reshape(p[0:3 * N_BASIS], N_BASIS, 3).T  # coef_ (3, 9), passed row-major
            online = ca.mtimes(W, learner.casadi_basis(x, u))
            if pr.online_prior != "offline":
                return online
            return gp.casadi_mean(feature_expr(x, u, names), relevance_tol=tol) + online

        return with_residual(self.model, self.period, residual, pr.n_sub, hold=pr.residual_hold)

    def _build_learner(self):
        """The online learner, its prior mean the offline GP's mean as the OCP compiles it."""
        from usvopt.gp import FEATURES, feature_columns
        from usvopt.gp_online import OnlineResidual, WindowTargets

        pr, gp = self.params, self.gp
        z = ca.SX.sym("z", len(FEATURES))
        names = self._features
        mean = ca.Function("gp_prior_mean", [z], [gp.casadi_mean(
            z[feature_columns(names)], relevance_tol=pr.relevance_tol)])
        mean_map = {}

        def prior_mean(Z):
            n = len(Z)
            f = mean_map.get(n)
            if f is None:
                f = mean_map[n] = mean.map(n)
            return np.asarray(f(np.asarray(Z, dtype=float)[:, :len(FEATURES)].T)).T

        # Standardisation of the six features: the offline fit's where it has them.
        mu, sc = np.zeros(len(FEATURES)), np.ones(len(FEATURES))
        cols = feature_columns(names)
        mu[cols], sc[cols] = gp.x_mean_, gp.x_scale_
        k = pr.period_steps
        dt = self.period / k
        sum_s2 = dt**2 * k * (k**2 - 1) / 12.0
        noise = np.asarray(gp.y_scale_, dtype=float) * np.sqrt(2.0 * sum_s2) / (
            pr.online_window * self.period)
        nu_s, tau_s = ca.SX.sym("nu", 3), ca.SX.sym("tau", 3)
        a_fn = FastFunction(ca.Function(
            "a_nom", [nu_s, tau_s],
            [self.model.f(ca.vertcat(ca.SX.zeros(3), nu_s), tau_s, ca.SX.zeros(3))[3:6]]))
        self._targets = WindowTargets(self.period, lambda nu, tau: a_fn(nu[0], tau[0]),
                                      window=pr.online_window)
        return OnlineResidual(z_mean=mu, z_scale=sc, prior_std=pr.online_prior_std,
                              noise_std=noise, forgetting=float(np.exp(-self.period
                                                                        / pr.online_forget_time)),
                              prior_mean=prior_mean if pr.online_prior == "offline" else None,
                              coef_prior=self._projected_prior(mu, sc, prior_mean)
                              if pr.online_prior == "projected" else None,
                              gate=pr.online_gate).reset()

    def _projected_prior(self, mu, sc, prior_mean) -> np.ndarray:
        """W_0 (3, 9): least-squares fit of the offline mean (as the OCP would compile it) on
        [1, standardised features] at the offline GP's active points of every output (the
        heading terms 0: the offline GP has no heading)."""
        from usvopt.gp_online import N_BASIS

        gp = self.gp
        Zs = np.vstack([np.asarray(e.X_train_, dtype=float) for e in gp.estimators_])
        Z6 = np.zeros((len(Zs), 6))
        from usvopt.gp import feature_columns
        cols = feature_columns(self._features)
        Z6[:] = mu  # features the GP does not use sit at their centre
        Z6[:, cols] = Zs * gp.x_scale_ + gp.x_mean_
        Phi = np.column_stack([np.ones(len(Z6)), (Z6 - mu) / sc])
        Y = prior_mean(Z6)
        coef, *_ = np.linalg.lstsq(Phi, Y, rcond=None)
        W0 = np.zeros((3, N_BASIS))
        W0[:, :7] = coef.T
        return W0

    def n_user_params(self) -> int:
        """The online weights W (3 x 9), or none offline."""
        from usvopt.gp_online import N_BASIS as nb

        return 3 * nb if self.params.online else 0

    def user_params(self, obs: Observation) -> np.ndarray:
        """The online weights at this step (updated in :meth:`step` before the solve)."""
        return self.learner.parameters() if self.params.online else np.zeros(0)

    def clearance_margin(self, obs: Observation, plan: np.ndarray | None) -> np.ndarray | None:
        """Cautious tightening from the previous plan's propagated uncertainty, or None."""
        if self._propagate is None or plan is None:
            self._margin_max = 0.0
            return None
        o = self.ocp
        w = o.shift(plan, "w", 1)  # the previous plan, one control period on
        X = w[o.idx_x].T.copy()
        X[3:6, 0] = obs.x[3:6]
        U = w[o.idx_u].T
        extra = (self.learner.parameters(), self.learner.cov_.ravel()) if self.params.online else ()
        margin = np.minimum(self._propagate(X, U, *extra), self.params.cautious_max)
        if not np.all(np.isfinite(margin)):
            margin = np.full(o.N + 1, self.params.cautious_max)
        self._margin_max = float(margin.max())
        return margin

    def _build_propagation(self) -> FastFunction:
        """``(X (6, N+1), U (3, N)[, W (21,), Cov (3*7*7,)]) -> beta *
        sqrt(lambda_max(Sigma_pos,k))`` (N + 1,); online, the weights and their posterior
        covariance (row-major, as :class:`usvopt.gp_online.OnlineResidual` holds them) are
        inputs, so it too is built once."""
        from usvopt.gp import feature_expr
        from usvopt.gp_online import N_BASIS

        o, h = self.ocp, self.period
        x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
        if self.params.online:
            Wp = ca.SX.sym("W", 3 * N_BASIS)
            Cp = ca.SX.sym("cov", 3 * N_BASIS * N_BASIS)
            phi = self.learner.casadi_basis(x, u)
            var = ca.vertcat(*[
                ca.fmax(ca.bilin(ca.reshape(Cp[c * N_BASIS**2:(c + 1) * N_BASIS**2],
                                            N_BASIS, N_BASIS), phi, phi), 0.0)
                for c in range(3)])
            ins, fargs = [x, u, Wp, Cp], [Wp]
        else:
            var = self.gp.casadi_variance(feature_expr(x, u, self._features), latent=True)
            ins, fargs, Wp, Cp = [x, u], [], None, None
        # A stage of m base periods applies the GP m times: linearise the stage map and add
        # m independent base-step variances h^2 var (var evaluated at the stage's start); a
        # held residual is one draw over the stage, (m h)^2 var.
        lin = {m: ca.Function(f"gp_lin{m}", ins, [ca.jacobian(F(x, u, *fargs), x), var])
               for m, F in o.F_stage.items()}
        X, U = ca.SX.sym("X", 6, o.N + 1), ca.SX.sym("U", 3, o.N)
        outer = [X, U] + ([ca.SX.sym("Wo", 3 * N_BASIS), ca.SX.sym("Co", 3 * N_BASIS**2)]
                          if self.params.online else [])
        S = ca.SX.zeros(6, 6)
        out = [ca.SX(0)]
        for k in range(o.N):
            m = int(o.stage_periods[k])
            A, v = lin[m](X[:, k], U[:, k], *outer[2:])
            scale = (m * h) ** 2 if self.params.residual_hold else m * h**2
            Q = ca.diagcat(ca.SX.zeros(3, 3), ca.diag(scale * v))
            S = ca.mtimes([A, S, A.T]) + Q
            a, b, c = S[0, 0], S[0, 1], S[1, 1]
            lam = 0.5 * (a + c) + ca.sqrt(0.25 * (a - c) ** 2 + b**2)
            out.append(self.params.cautious_beta * ca.sqrt(ca.fmax(lam, 0.0)))
        return FastFunction(ca.Function("gp_margin", outer, [ca.vertcat(*out)]))

    def get_params(self) -> dict:
        """The parameters, with the loaded model's sha256 filled in (see ``gp_model_sha256``)."""
        p = super().get_params()
        p["gp_model_sha256"] = model_sha256(model_path(self.params.gp_model))
        return p

    # ------------------------------------------------------------------ telemetry
    def reset(self, *, seed: int | None = None) -> None:
        """Forget the warm start, the counters and, online, everything learned (W and its
        covariance back to the prior, the measurement window emptied)."""
        super().reset(seed=seed)
        self._margin_max = 0.0
        if self.params.online:
            self.learner.reset()
            self._targets.reset()

    def step(self, obs: Observation) -> Command:
        """Online: the newest window sample updates W first (it uses the measurement of this
        instant and the force applied over the period that ended here), then the MPC step
        solves with the updated W as parameter values."""
        if self.params.online:
            sample = self._targets.push(obs.x, obs.tau_applied)
            if sample is not None:
                self.learner.partial_fit(*sample)
        cmd = super().step(obs)
        info = dict(cmd.info)
        info["gp_margin_max"] = self._margin_max
        if self.params.online:
            info["gp_online_rejected"] = float(self.learner.n_rejected_)
        return Command(cmd.tau, info)
