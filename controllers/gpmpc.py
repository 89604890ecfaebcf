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

Cautious mode (off by default)
------------------------------
With ``cautious=True`` the clearance of every obstacle is tightened at node k by
``cautious_beta`` standard deviations of the predicted position, capped at ``cautious_max``
[m]. The covariance is propagated outside the NLP along the previous plan shifted by one
stage (as safe-control-gym's GP-MPC does), by linearisation of the learned dynamics
(Hewing et al. 2020, sec. IV-B):

    Sigma_0 = 0,   Sigma_{k+1} = A_k Sigma_k A_k^T + B_d diag(h^2 var(z_k)) B_d^T,

A_k = dF/dx of nominal + GP mean at the plan's (x_k, u_k), B_d = [0; I_3], var the GP's
latent variance (its uncertainty about the mean, without the white-noise level, which here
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

from usvopt.validation import check_range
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
    """Parameters of ``gpmpc``: those of ``nmpc`` (:class:`~controllers.ocp.MPCParams`,
    IPOPT) plus the GP and the cautious option.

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

    solver: str = "ipopt"
    gp_model: str = "table5"
    gp_model_sha256: str | None = None
    relevance_tol: float = 1e-2
    residual_hold: bool = True
    cautious: bool = False
    cautious_beta: float = 2.0
    cautious_max: float = 0.5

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
        return with_residual(self.model, self.period,
                             lambda x, u: gp.casadi_mean(feature_expr(x, u, names),
                                                         relevance_tol=tol),
                             pr.n_sub, hold=pr.residual_hold)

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
        margin = np.minimum(self._propagate(X, U), self.params.cautious_max)
        if not np.all(np.isfinite(margin)):
            margin = np.full(o.N + 1, self.params.cautious_max)
        self._margin_max = float(margin.max())
        return margin

    def _build_propagation(self) -> FastFunction:
        """``(X (6, N+1), U (3, N)) -> beta * sqrt(lambda_max(Sigma_pos,k))`` (N + 1,)."""
        from usvopt.gp import feature_expr

        o, h = self.ocp, self.period
        x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
        var = self.gp.casadi_variance(feature_expr(x, u, self._features), latent=True)
        # A stage of m base periods applies the GP m times: linearise the stage map and add
        # m independent base-step variances h^2 var (var evaluated at the stage's start); a
        # held residual is one draw over the stage, (m h)^2 var.
        lin = {m: ca.Function(f"gp_lin{m}", [x, u], [ca.jacobian(F(x, u), x), var])
               for m, F in o.F_stage.items()}
        X, U = ca.SX.sym("X", 6, o.N + 1), ca.SX.sym("U", 3, o.N)
        S = ca.SX.zeros(6, 6)
        out = [ca.SX(0)]
        for k in range(o.N):
            m = int(o.stage_periods[k])
            A, v = lin[m](X[:, k], U[:, k])
            scale = (m * h) ** 2 if self.params.residual_hold else m * h**2
            Q = ca.diagcat(ca.SX.zeros(3, 3), ca.diag(scale * v))
            S = ca.mtimes([A, S, A.T]) + Q
            a, b, c = S[0, 0], S[0, 1], S[1, 1]
            lam = 0.5 * (a + c) + ca.sqrt(0.25 * (a - c) ** 2 + b**2)
            out.append(self.params.cautious_beta * ca.sqrt(ca.fmax(lam, 0.0)))
        return FastFunction(ca.Function("gp_margin", [X, U], [ca.vertcat(*out)]))

    def get_params(self) -> dict:
        """The parameters, with the loaded model's sha256 filled in (see ``gp_model_sha256``)."""
        p = super().get_params()
        p["gp_model_sha256"] = model_sha256(model_path(self.params.gp_model))
        return p

    # ------------------------------------------------------------------ telemetry
    def reset(self, *, seed: int | None = None) -> None:
        super().reset(seed=seed)
        self._margin_max = 0.0

    def step(self, obs: Observation) -> Command:
        cmd = super().step(obs)
        info = dict(cmd.info)
        info["gp_margin_max"] = self._margin_max
        return Command(cmd.tau, info)
