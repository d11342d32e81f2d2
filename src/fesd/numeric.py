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

    Outputs listed in ``sparse`` come back as ``scipy.sparse.csc_matrix``;
    the others are densified at construction: matrices come back with their
    CasADi shape, column vectors flat (unless ``keep_shape``: then every
    output keeps its 2-D shape, so an ``(n, 1)`` matrix stays one).
    Returned arrays are fresh copies unless ``copy=False`` is passed to
    `__call__` (then they are overwritten by the next call).
    """

    def __init__(
        self, fn: ca.Function, *, keep_shape: bool = False, sparse: tuple[int, ...] = ()
    ) -> None:
        self._keep_shape = keep_shape
        self._sparse = set(sparse)
        self._fn = _densified(fn, self._sparse)
        # CCS pattern (row indices, column pointers) of the sparse outputs.
        self._patterns = {}
        if self._sparse:
            # Only here: SciPy's import is a large part of `import fesd`'s time.
            from scipy.sparse import csc_matrix

            self._csc_matrix = csc_matrix
        for i in self._sparse:
            colind, row = self._fn.sparsity_out(i).get_ccs()
            self._patterns[i] = (np.asarray(row), np.asarray(colind))
        self._buffer, self._eval = self._fn.buffer()
        self._inputs = [np.zeros(self._fn.nnz_in(i)) for i in range(self._fn.n_in())]
        self._outputs = [np.zeros(self._fn.nnz_out(i)) for i in range(self._fn.n_out())]
        self._shapes = [self._fn.size_out(i) for i in range(self._fn.n_out())]
        # CasADi's stubs ask for a size its SWIG wrapper takes from the buffer itself,
        # and NumPy's stubs do not declare ndarray a Buffer: both typing problems.
        for i, arr in enumerate(self._inputs):
            self._buffer.set_arg(i, memoryview(arr))  # type: ignore[call-arg, arg-type]
        for i, arr in enumerate(self._outputs):
            self._buffer.set_res(i, memoryview(arr))  # type: ignore[call-arg, arg-type]
        # Per output: None (flat), a shape (dense, reshaped) or "sparse". Calls are
        # made per simulation step: the loop below is kept lean.
        self._kinds = [
            "sparse"
            if i in self._sparse
            else None
            if cols == 1 and not keep_shape
            else (rows, cols)
            for i, (rows, cols) in enumerate(self._shapes)
        ]
        self._n_in = len(self._inputs)

    def __call__(self, *args: np.ndarray, copy: bool = True) -> tuple[np.ndarray, ...]:
        if len(args) != self._n_in:
            raise ValueError(f"expected {self._n_in} arguments, got {len(args)}")
        for buf, value in zip(self._inputs, args, strict=True):
            # Assignment broadcasts a scalar and reads any 1-D or column shape.
            buf[:] = value if getattr(value, "ndim", 0) == 1 else np.ravel(value)
        self._eval()
        out = []
        for i, (arr, kind) in enumerate(zip(self._outputs, self._kinds, strict=True)):
            if kind == "sparse":
                indices, indptr = self._patterns[i]
                out.append(self._csc_matrix((arr.copy(), indices, indptr), shape=self._shapes[i]))
                continue
            value = arr.copy() if copy else arr
            out.append(value if kind is None else value.reshape(kind, order="F"))
        return tuple(out)


def _densified(fn: ca.Function, sparse: set[int]) -> ca.Function:
    """``fn`` with every output not in ``sparse`` densified (same inputs, same values).

    On MX where ``fn`` cannot be evaluated on SX (a linear solve, compiled code).
    """
    name = fn.name() + "_dense"
    if fn.is_a("SXFunction"):
        sx = [ca.SX.sym(f"in{i}", fn.sparsity_in(i)) for i in range(fn.n_in())]
        sx_out = [o if i in sparse else ca.densify(o) for i, o in enumerate(fn.call(sx))]
        return ca.Function(name, sx, sx_out)
    mx = [ca.MX.sym(f"in{i}", fn.sparsity_in(i)) for i in range(fn.n_in())]
    mx_out = [o if i in sparse else ca.densify(o) for i, o in enumerate(fn.call(mx))]
    return ca.Function(name, mx, mx_out)
