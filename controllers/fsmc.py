"""Fractional-order sliding-mode control, FSMC, with a Grunwald-Letnikov short memory.

The article names FSMC as a baseline without equations; this is the standard fractional
PI^lambda-type surface (usvopt/README.md §4), elementwise on the error channels, 0 < alpha < 1:

    s   = x2 + l1 x1 + l2 D^(alpha-1) x1
    a   = -l1 x2 - l2 D^alpha x1 - k s - K_hat sgn(s)
    tau = G_e^-1 (a - f_e)

so that s_dot = -k s - K_hat sgn(s) + d with a perfect model. D^(alpha-1) is a fractional
integral of order 1 - alpha, D^alpha a fractional derivative, both by the Grunwald-Letnikov sum
over the last ``memory`` seconds of error samples (Podlubny's short-memory principle):

    D^q f(t_n) ~ h^-q sum_{j=0}^{L} w_j^(q) f(t_{n-j}),   w_0 = 1,  w_j = w_{j-1} (1 - (q + 1) / j)

with h the control period and the history before the first sample taken as zero (lower
terminal at the start of the run). The L past samples are an explicit state of the law, a
shift register beside K_hat (:class:`GLMemory`; no growing history), the sums CasADi dot
products in a fixed order and the weights computed once, so :meth:`FSMC.step` and the closed-loop
rollout evaluate one Function (usvopt/README.md §3, "The symbolic step"). K_hat starts at K;
gamma > 0 makes it adaptive under the shared options.

References
----------
Podlubny, *Fractional Differential Equations*, 1999, sec. 7.2-7.3 (GL, short memory);
Monje et al., *Fractional-order Systems and Controls*, 2010, ch. 12; Efe 2011 (fractional SMC).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from usvopt.fastcall import FastFunction
from usvopt.validation import check_int, check_range

from .smc import SMCController, SMCOptions, load_tuned, switch

__all__ = ["FSMC", "FSMCParams", "GLMemory", "gl_weights", "TUNED"]

#: Gains chosen by the committed tuning run (``controllers/data/fsmc.json``).
TUNED = load_tuned("fsmc")


def gl_weights(q: float, n: int) -> np.ndarray:
    """Grunwald-Letnikov weights w_0..w_{n-1} of order q, w_j = (-1)^j binom(q, j).

    By the recursion w_j = w_{j-1} (1 - (q + 1) / j) (Podlubny 1999, eq. 7.23), which is exact
    in exact arithmetic and stable in floating point.
    """
    n = check_int("gl_weights", "n", n, low=1)
    j = np.arange(1, n)
    return np.concatenate([[1.0], np.cumprod(1.0 - (q + 1.0) / j)])


class GLMemory:
    """Fixed-length Grunwald-Letnikov memory of a vector signal, for several orders at once.

    The memory is an explicit state: the last ``n`` samples of each channel, oldest first,
    channel after channel (``dim n`` values), shifted by one sample per push (a shift
    register; no growing history). The past sums are one CasADi Function of that state, a dot
    product per channel and order over a contiguous block, each accumulated from the oldest
    sample to the newest (:meth:`sums`), so evaluated here (:meth:`push`, :meth:`past_of`) or
    called from a larger graph (FSMC's symbolic step, usvopt/README.md §3) they give the same
    bits.

    Parameters
    ----------
    orders : sequence of float
        Orders q (negative: fractional integral).
    h : float
        Sampling period [s].
    n : int
        Number of past samples kept (the memory is n h seconds).
    dim : int
        Signal dimension.
    """

    def __init__(self, orders, h: float, n: int, dim: int = 3):
        self.orders = tuple(float(q) for q in orders)
        self.h = float(h)
        self.n = int(n)
        self.dim = int(dim)
        w = [gl_weights(q, self.n + 1) for q in self.orders]
        #: h^-q w_0 per order: the weight of the current sample.
        self.w0 = np.array([self.h ** (-q) * wq[0] for q, wq in zip(self.orders, w)])
        # Past weights h^-q w_j for j = n..1, matching the state's oldest-to-newest order.
        self._w_past = np.array([self.h ** (-q) * wq[1:][::-1] for q, wq in zip(self.orders, w)])
        # The sums as dim x n_orders dot products, called (never inlined) from the law's SX
        # graph: the generated code is a dense loop per sum (casadi_dot, contiguous operands),
        # not L dim n_orders straight-line products, which a C compiler would take minutes
        # over, nor the sparse-indexed loop of a matrix product. Each sum runs from the oldest
        # sample to the newest, as CasADi's matrix product of the samples with the weights
        # would, so both give the same bits.
        buf = ca.MX.sym("buf", self.size)
        blocks = [buf[c * self.n:(c + 1) * self.n] for c in range(self.dim)]
        cols = [ca.vertcat(*[ca.dot(b, ca.DM(wq)) for b in blocks]) for wq in self._w_past]
        self._sums = ca.Function(f"gl_sums_{self.n}x{self.dim}", [buf], [ca.horzcat(*cols)],
                                 {"never_inline": True})
        self._past_of = FastFunction(self._sums)
        self.state = np.zeros(self.size)
        self._hist = np.zeros((len(self.orders), self.dim))

    @property
    def size(self) -> int:
        """Length of the state (n samples of dim values)."""
        return self.n * self.dim

    def sums(self, buf) -> list:
        """Per order, the (dim,) sum over j >= 1 of h^-q w_j x_{n-j} of the state ``buf`` (SX or
        MX; the past part of D^q at the next sample): one call of the dot products,
        a fixed order of operations wherever it is evaluated (VM or generated C)."""
        S = self._sums(buf)
        return [S[:, i] for i in range(len(self.orders))]

    def shifted(self, buf, x):
        """The state after pushing sample ``x`` (SX or NumPy): each channel's oldest sample
        drops out."""
        n = self.n
        if isinstance(buf, np.ndarray):
            x = np.asarray(x, dtype=float).reshape(self.dim, 1)
            return np.concatenate([buf.reshape(self.dim, n)[:, 1:], x], axis=1).ravel()
        return ca.vertcat(*[e for c in range(self.dim)
                            for e in (buf[c * n + 1:(c + 1) * n], x[c])])

    def samples(self, buf) -> np.ndarray:
        """(n, dim): the samples of the state ``buf``, oldest first (a NumPy view)."""
        return np.asarray(buf).reshape(self.dim, self.n).T

    def past_of(self, buf) -> np.ndarray:
        """(n_orders, dim): :meth:`sums` of the state ``buf`` evaluated (a new array)."""
        out = self._past_of(buf)  # (dim, n_orders), or flat if either is 1
        return out.reshape(self.dim, len(self.orders), order="F").T.copy()

    def reset(self) -> None:
        """Forget the history (zero past: lower terminal at the next sample)."""
        self.state = np.zeros(self.size)
        self._hist = np.zeros((len(self.orders), self.dim))

    def push(self, x) -> None:
        """Append one sample and update the past sums for the next query."""
        self.state = self.shifted(self.state, x)
        self._hist = self.past_of(self.state)

    @property
    def past(self) -> np.ndarray:
        """(n_orders, dim): sum over j >= 1 of h^-q w_j x_{n-j} for the next sample n."""
        return self._hist

    def derivative(self, x) -> np.ndarray:
        """D^q x at the current sample x (not pushed), per order (n_orders, dim)."""
        return self._hist + self.w0[:, None] * np.asarray(x)[None, :]


@dataclass(frozen=True, kw_only=True)
class FSMCParams(SMCOptions):
    """FSMC gains (defaults from the tuning run, :data:`TUNED`); options in :class:`SMCOptions`.

    Attributes
    ----------
    l1 : float
        Proportional surface gain [1/s].
    l2 : float
        Fractional-integral surface gain [1/s^(2-alpha)].
    alpha : float
        Fractional order in (0, 1) [-].
    k : float
        Linear reaching gain [1/s].
    K : float
        Switching gain (initial K_hat) [m/s^2, rad/s^2].
    gamma : float
        Adaptation gain (0: fixed K) [1/s].
    memory : float
        Grunwald-Letnikov memory length [s] (a state of memory / period samples).
    """

    l1: float = TUNED.get("l1", 0.5)
    l2: float = TUNED.get("l2", 0.1)
    alpha: float = TUNED.get("alpha", 0.5)
    k: float = TUNED.get("k", 1.0)
    K: float = TUNED.get("K", 0.01)
    gamma: float = TUNED.get("gamma", 0.0)
    memory: float = TUNED.get("memory", 5.0)
    phi: float = TUNED.get("phi", 0.05)

    def __post_init__(self):
        super().__post_init__()
        check_range(self, "l1", low=0.0, low_open=True)
        check_range(self, "l2", low=0.0)
        check_range(self, "alpha", low=0.0, high=1.0, low_open=True, high_open=True)
        check_range(self, "k", low=0.0)
        check_range(self, "K", low=0.0)
        check_range(self, "gamma", low=0.0)
        check_range(self, "memory", low=0.0, low_open=True, high=600.0)


class FSMC(SMCController):
    """Fractional-order SMC (telemetry as :class:`~controllers.aptsmc.APTSMC`).

    Attributes
    ----------
    memory : GLMemory
        The error history's weights and sums (orders alpha - 1 and alpha); the history itself
        is the controller's memory state ``mem`` (the last L errors x1 per channel, oldest first;
        :meth:`GLMemory.samples`).
    """

    Params = FSMCParams
    name = "fsmc"

    def _prepare(self):
        p = self.params
        n = max(1, int(round(p.memory / self.period)))
        self.memory = GLMemory((p.alpha - 1.0, p.alpha), self.period, n)

    def _extra_inputs(self):
        return [("hist_int", 3), ("hist_der", 3)]

    def _memory_size(self) -> int:
        return self.memory.size

    def _memory_args(self, mem):
        return tuple(self.memory.sums(mem))

    def _memory_next(self, mem, x1):
        return self.memory.shifted(mem, x1)

    def _extra_args(self):
        return tuple(self.memory.past_of(self.mem))

    def _terms(self, x1, x2, K, hist_int, hist_der):
        p = self.params
        w0_int, w0_der = self.memory.w0
        d_int = hist_int + w0_int * x1          # D^(alpha-1) x1
        d_der = hist_der + w0_der * x1          # D^alpha x1
        s = x2 + p.l1 * x1 + p.l2 * d_int
        return {"surface": -p.l1 * x2 - p.l2 * d_der, "reach": -p.k * s,
                "switch": -K * switch(s, p.boundary, p.phi)}, s

    def _adapt_gain(self) -> float:
        return self.params.gamma

    def _K_init(self) -> float:
        return self.params.K
