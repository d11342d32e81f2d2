"""Fast numeric evaluation of CasADi functions into preallocated NumPy arrays.

Calling a ``casadi.Function`` from Python converts every argument and
result through ``DM``, which costs far more than evaluating the small
functions of a simulation step. `NumericFunction` binds NumPy buffers to
the function once (CasADi's ``Function.buffer``) so that a call is a copy
into the input arrays plus a C call.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["NumericFunction"]


class NumericFunction:
    """Evaluate ``fn`` with NumPy arguments; results are dense NumPy arrays.

    Outputs are densified at construction; matrices come back with their
    CasADi shape, column vectors flat (unless ``keep_shape``: then every
    output keeps its 2-D shape, so an ``(n, 1)`` matrix stays one).
    Returned arrays are fresh copies unless ``copy=False`` is passed to
    `__call__` (then they are overwritten by the next call).
    """

    def __init__(self, fn: ca.Function, *, keep_shape: bool = False) -> None:
        self._keep_shape = keep_shape
        sx_in = [ca.SX.sym(f"in{i}", fn.sparsity_in(i)) for i in range(fn.n_in())]
        dense_out = (
            [ca.densify(o) for o in fn(*sx_in)] if fn.n_out() > 1 else [ca.densify(fn(*sx_in))]
        )
        self._fn = ca.Function(fn.name() + "_dense", sx_in, dense_out)
        self._buffer, self._eval = self._fn.buffer()
        self._inputs = [np.zeros(self._fn.nnz_in(i)) for i in range(self._fn.n_in())]
        self._outputs = [np.zeros(self._fn.nnz_out(i)) for i in range(self._fn.n_out())]
        self._shapes = [self._fn.size_out(i) for i in range(self._fn.n_out())]
        for i, arr in enumerate(self._inputs):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self._outputs):
            self._buffer.set_res(i, memoryview(arr))

    def __call__(self, *args: np.ndarray, copy: bool = True) -> tuple[np.ndarray, ...]:
        for buf, value in zip(self._inputs, args, strict=True):
            buf[:] = np.ravel(value)
        self._eval()
        out = []
        for arr, (rows, cols) in zip(self._outputs, self._shapes, strict=True):
            value = arr.copy() if copy else arr
            flat = cols == 1 and not self._keep_shape
            out.append(value if flat else value.reshape((rows, cols), order="F"))
        return tuple(out)
