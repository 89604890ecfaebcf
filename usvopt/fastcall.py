"""Low-overhead evaluation of CasADi Functions from NumPy.

An ordinary ``Function.__call__`` from Python spends most of a small Function's time on
argument conversion and DM allocation; a :class:`FastFunction` evaluates through CasADi's
``FunctionBuffer`` into preallocated NumPy arrays, with almost no glue (the per-step costs are
measured in results/smc_timing/README.md and results/sim_overhead/README.md). Control laws called at 100 Hz and the
plant step use it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["FastFunction"]


class FastFunction:
    """Evaluate a CasADi Function into preallocated arrays.

    Parameters
    ----------
    fun : casadi.Function
        The function; every input and output must be dense.

    Notes
    -----
    Inputs are copied into Fortran-ordered buffers (CasADi is column-major), so a matrix
    input of shape (n, m) takes a NumPy array of that shape. Outputs are returned as the
    buffers themselves: copy them if you keep them past the next call. Not thread-safe.
    """

    __slots__ = ("fun", "_in", "_flat", "_out", "_eval", "_buf", "_single")

    def __init__(self, fun: ca.Function):
        self.fun = fun
        for i in range(fun.n_in()):
            if fun.nnz_in(i) != fun.numel_in(i):
                raise ValueError(f"FastFunction: input {fun.name_in(i)!r} of {fun.name()} is sparse")
        for i in range(fun.n_out()):
            if fun.nnz_out(i) != fun.numel_out(i):
                raise ValueError(f"FastFunction: output {fun.name_out(i)!r} of {fun.name()} is sparse")
        self._in = [np.zeros(fun.size_in(i), order="F") for i in range(fun.n_in())]
        out = [np.zeros(fun.size_out(i), order="F") for i in range(fun.n_out())]
        self._buf, self._eval = fun.buffer()
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a.reshape(-1, order="F")))
        for i, a in enumerate(out):
            self._buf.set_res(i, memoryview(a.reshape(-1, order="F")))
        # Vector inputs are filled through flat views (the cheap path); matrices keep 2-D.
        self._flat = [a.reshape(-1) if 1 in a.shape else a for a in self._in]
        # Vectors come back flat, which is what callers want.
        self._out = [a.reshape(-1) if 1 in a.shape else a for a in out]
        self._single = fun.n_out() == 1

    def __call__(self, *args):
        """Evaluate; returns the output array (one output) or a tuple of arrays."""
        for dst, a in zip(self._flat, args):
            try:
                dst[...] = a
            except ValueError:  # e.g. an (n, 1) column for an (n,) vector
                dst[...] = np.reshape(a, dst.shape)
        self._eval()
        return self._out[0] if self._single else tuple(self._out)

    @property
    def inputs(self) -> list[np.ndarray]:
        """The input buffers (vectors flat): a caller that writes its input in place there
        evaluates with :meth:`evaluate`, without the copy :meth:`__call__` makes."""
        return self._flat

    @property
    def outputs(self) -> list[np.ndarray]:
        """The output buffers (vectors flat), overwritten by every evaluation."""
        return self._out

    def evaluate(self) -> None:
        """Evaluate on the input buffers as they are (:attr:`inputs`) into :attr:`outputs`."""
        self._eval()
