"""RL-based tracking controller: a linear policy over body-frame features, trained by ARS.

The policy maps documented features phi(obs) to a bounded force

    tau = tau_max * tanh( W clip((phi - mu) / std, -5, 5) + w0 )

with W (3 x n), w0 (3,) trained by Augmented Random Search (Mania, Guy & Recht, NeurIPS 2018,
variant V2-t: online state normalisation, top-b directions) in
``python -m benchmarks.training.train_rl``; mu and std are the normalisation statistics of the states
visited during training, frozen in the shipped policy. The whole policy (features, normalisation,
linear map, squashing) is one CasADi SX Function called through a FunctionBuffer.

Features (all in the current body frame, so the policy does not depend on where on the course
the vessel is), with e_p = [x - x_d, y - y_d] and R = R(psi):

==========  =====================================================  ======
index       feature                                                 units
==========  =====================================================  ======
0-1         R^T e_p  (along- and cross-track position error)       m
2           wrap(psi - psi_d)                                      rad
3-5         nu = [u, v, r]                                         m/s, rad/s
6-8         [R^T eta_d_dot[:2], r_d]   reference velocity          m/s, rad/s
9-11        [R^T eta_d_ddot[:2], r_d_dot]  reference acceleration  m/s^2, rad/s^2
12-15       u|u|, u^3, v|v|, r|r|  (damping shapes)                 SI
16-17       u r, v r  (Coriolis shapes)                             SI
18-20       [R^T I[:2], I[2]], I = integral of [e_x, e_y, e_psi]     m s, rad s
==========  =====================================================  ======

The integral I (NED frame, updated once per control period and clipped to +-``I_MAX`` against
wind-up) gives the linear policy integral action, without which no static feedback can cancel
the slowly varying bias and current of the scenarios; it is the controller's only state and
``reset`` clears it.

The policy file is plain arrays + JSON metadata in one ``.npz`` (no pickles): the algorithm, its
hyperparameters, seeds, iterations, reward definition, git revision, training time and the
recorded evaluation returns.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from usvopt.validation import check_int
from usvopt.angles import wrap
from usvopt.fastcall import FastFunction
from usvopt.interface import Command, Observation

from .base import BaseController

__all__ = ["RL", "RLParams", "LinearPolicy", "N_FEATURES", "DEFAULT_POLICY", "policy_function"]

N_FEATURES = 21
FEATURE_CLIP = 5.0
#: Anti-windup bound of the error integral [m s, m s, rad s].
I_MAX = np.array([1.0, 1.0, 0.5])
#: The policy shipped with the package (trained by ``python -m benchmarks.training.train_rl``).
DEFAULT_POLICY = Path(__file__).with_name("data") / "rl_policy.npz"


def feature_expr(x, eta_d, eta_d_dot, eta_d_ddot, integral):
    """The feature vector phi (see the module docstring) as a CasADi expression."""
    c, s = ca.cos(x[2]), ca.sin(x[2])

    def body(v):  # R(psi)^T applied to the horizontal part
        return ca.vertcat(c * v[0] + s * v[1], -s * v[0] + c * v[1])

    u, v, r = x[3], x[4], x[5]
    return ca.vertcat(
        body(x[0:2] - eta_d[0:2]), wrap(x[2] - eta_d[2]),
        u, v, r,
        body(eta_d_dot[0:2]), eta_d_dot[2],
        body(eta_d_ddot[0:2]), eta_d_ddot[2],
        u * ca.fabs(u), u**3, v * ca.fabs(v), r * ca.fabs(r),
        u * r, v * r,
        body(integral[0:2]), integral[2],
    )


def policy_function(tau_max: np.ndarray, period: float) -> ca.Function:
    """``(x, eta_d, eta_d_dot, eta_d_ddot, I, W, w0, mu, inv_std) -> (tau, phi, I_next)``.

    The weights and normalisation are inputs, so training evaluates perturbed policies with
    the same Function; ``phi`` (raw features) feeds the running statistics; ``I_next`` is the
    error integral after this control period [s].
    """
    x = ca.SX.sym("x", 6)
    ed, edd, eddd = ca.SX.sym("eta_d", 3), ca.SX.sym("eta_d_dot", 3), ca.SX.sym("eta_d_ddot", 3)
    integ = ca.SX.sym("I", 3)
    W = ca.SX.sym("W", 3, N_FEATURES)
    w0 = ca.SX.sym("w0", 3)
    mu = ca.SX.sym("mu", N_FEATURES)
    inv_std = ca.SX.sym("inv_std", N_FEATURES)
    phi = feature_expr(x, ed, edd, eddd, integ)
    z = ca.fmin(ca.fmax((phi - mu) * inv_std, -FEATURE_CLIP), FEATURE_CLIP)
    tau = ca.DM(tau_max) * ca.tanh(ca.mtimes(W, z) + w0)
    e = ca.vertcat(x[0:2] - ed[0:2], wrap(x[2] - ed[2]))
    lim = ca.DM(I_MAX)
    i_next = ca.fmin(ca.fmax(integ + period * e, -lim), lim)
    return ca.Function("rl_policy", [x, ed, edd, eddd, integ, W, w0, mu, inv_std], [tau, phi, i_next],
                       ["x", "eta_d", "eta_d_dot", "eta_d_ddot", "I", "W", "w0", "mu", "inv_std"],
                       ["tau", "phi", "I_next"])


@dataclass(frozen=True)
class LinearPolicy:
    """Weights and normalisation of a trained policy, with its metadata.

    Attributes
    ----------
    W : ndarray (3, N_FEATURES)
    w0 : ndarray (3,)
    mu, std : ndarray (N_FEATURES,)
        Feature normalisation [feature units].
    meta : dict
        JSON-able training record.
    """

    W: np.ndarray
    w0: np.ndarray
    mu: np.ndarray
    std: np.ndarray
    meta: dict

    def __post_init__(self):
        shapes = {"W": (3, N_FEATURES), "w0": (3,), "mu": (N_FEATURES,), "std": (N_FEATURES,)}
        for name, shape in shapes.items():
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise ValueError(f"LinearPolicy.{name} must be a finite array of shape {shape}; got shape {arr.shape}")
            object.__setattr__(self, name, arr)
        if np.any(self.std <= 0):
            raise ValueError("LinearPolicy.std must be > 0 elementwise")

    @classmethod
    def zeros(cls, meta: dict | None = None) -> "LinearPolicy":
        """The initial policy of training: tau = 0."""
        return cls(np.zeros((3, N_FEATURES)), np.zeros(3), np.zeros(N_FEATURES),
                   np.ones(N_FEATURES), dict(meta or {}))

    def save(self, path) -> None:
        """Write arrays + JSON metadata to an ``.npz`` (no pickles)."""
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, W=self.W, w0=self.w0, mu=self.mu, std=self.std,
                 meta=np.array(json.dumps(self.meta, sort_keys=True)))

    @classmethod
    def load(cls, path) -> "LinearPolicy":
        """Read a policy written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"RL policy file {str(path)!r} does not exist; train one with "
                             "python -m benchmarks.training.train_rl")
        with np.load(path, allow_pickle=False) as z:
            return cls(z["W"], z["w0"], z["mu"], z["std"], json.loads(str(z["meta"])))


@dataclass(frozen=True, kw_only=True)
class RLParams:
    """Parameters of the RL controller.

    Attributes
    ----------
    policy : str
        Path of the policy ``.npz``; empty for the shipped one (``controllers/data``).
    period_steps : int
        Control period in base steps; must equal the period the policy was trained at.
    """

    policy: str = ""
    period_steps: int = 5

    def __post_init__(self):
        if not isinstance(self.policy, str):
            raise ValueError(f"RLParams.policy must be a path string; got {self.policy!r}")
        check_int(self, "period_steps", low=1)


class RL(BaseController):
    """Controller applying a trained :class:`LinearPolicy` (stateless)."""

    Params = RLParams
    name = "rl"

    def __init__(self, model, dt, **params):
        super().__init__(model, dt, **params)
        self._use(LinearPolicy.load(self.params.policy or DEFAULT_POLICY))
        trained = self.policy.meta.get("period_steps")
        if trained is not None and int(trained) != self.period_steps:
            raise ValueError(
                f"RLParams.period_steps must equal the policy's training period ({trained}); "
                f"got {self.period_steps}"
            )

    def _use(self, policy: LinearPolicy) -> None:
        self.policy = policy
        self._fun = FastFunction(policy_function(self.model.tau_max, self.period))
        self._weights = (policy.W, policy.w0, policy.mu, 1.0 / policy.std)
        self._integral = np.zeros(3)

    def set_weights(self, W, w0, mu, std) -> None:
        """Swap the policy's arrays in place (training evaluates many candidates so)."""
        self._weights = (W, w0, mu, 1.0 / np.asarray(std))

    def reset(self, *, seed: int | None = None) -> None:
        """Clear the error integral."""
        self._integral = np.zeros(3)

    @classmethod
    def from_policy(cls, model, dt, policy: LinearPolicy, period_steps: int) -> "RL":
        """An RL controller around an in-memory policy (training evaluates candidates so)."""
        self = cls.__new__(cls)
        BaseController.__init__(self, model, dt, period_steps=period_steps)
        self._use(policy)
        return self

    def step(self, obs: Observation) -> Command:
        tau, phi, i_next = self._fun(obs.x, obs.eta_d, obs.eta_d_dot, obs.eta_d_ddot,
                                     self._integral, *self._weights)
        self._integral = i_next.copy()
        self.last_features = phi  # raw features of this step (a view, valid until the next step)
        return Command(tau.copy())
