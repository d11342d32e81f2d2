"""Equality constraints beyond an NLP's variables: count them, and drop the dependent ones.

An NLP has more equalities than variables when the rows of ``g`` with equal
bounds and the variables fixed by equal bounds outnumber the variables.
CasADi then warns ("NLP is overconstrained") and IPOPT may give up
(``Not_Enough_Degrees_Of_Freedom``). fesd's own NLPs get there in two ways:

* a branch NLP fixes a side of every pair to zero, and at a degenerate point
  (biactive pairs, pairs sharing variables, as in NOSBENCH's CLS problems)
  these equalities and those of ``g`` are linearly dependent: consistent,
  but more than the free variables. `EqualityRank.dependent` finds, at the
  starting point, the rows whose gradients depend on the others; dropping
  them leaves the same constraints to first order (exactly, for linear
  rows), and the caller checks them at the solution.
* a relaxation with one equality per pair (``smoothing``: ``G_i H_i =
  sigma``) on an MPCC with more pairs than degrees of freedom: the NLP has
  no solution for ``sigma > 0``. `excess` tells before IPOPT is called.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import casadi as ca
import numpy as np

from fesd.numeric import NumericFunction

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["EqualityRank", "excess"]

#: Relative size of a pivot of the QR factorisation below which a row counts as
#: dependent: far above round-off (1e-16 times the matrix size), far below the
#: smallest pivot of a well-posed FESD step (about 1e-6 relative).
_RANK_TOL = 1e-10


def excess(lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> int:
    """Equalities (rows with ``lbg == ubg`` and variables with ``lbx == ubx``) beyond the
    number of variables; 0 or less when the count is no obstacle."""
    n_eq = int(np.count_nonzero(np.asarray(lbg) == np.asarray(ubg)))
    n_eq += int(np.count_nonzero(np.asarray(lbx) == np.asarray(ubx)))
    return n_eq - int(np.size(lbx))


class EqualityRank:
    """Rank tests on the equality rows of ``g(x, p)`` (SX), built on first use."""

    def __init__(self, x: ca.SX, p: ca.SX, g: ca.SX) -> None:
        self._x, self._p, self._g = x, p, g
        self._fn: NumericFunction | None = None

    def _values(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, sp.csc_matrix]:
        if self._fn is None:
            outputs = [self._g, ca.jacobian(self._g, self._x)]
            fn = ca.Function("equality_rank", [self._x, self._p], outputs)
            self._fn = NumericFunction(fn, sparse=(1,))
        g, jac = self._fn(x, p)
        # Output 1 is sparse (sparse=(1,)): a SciPy CSC matrix.
        return g, cast("sp.csc_matrix", jac)

    def dependent(
        self,
        x: np.ndarray,
        p: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
        lbg: np.ndarray,
        ubg: np.ndarray,
    ) -> np.ndarray:
        """Indices of the equality rows of ``g`` whose gradients at ``x``, with respect to
        the free variables, are combinations of the other equality rows' (none if the
        rows are independent). Without them at most as many equalities as variables
        remain."""
        from scipy.linalg import qr  # on first use: `import fesd` stays fast

        rows = np.flatnonzero(np.asarray(lbg) == np.asarray(ubg))
        free = np.flatnonzero(np.asarray(lbx) != np.asarray(ubx))
        if rows.size == 0 or free.size == 0:
            return rows
        _, jac = self._values(x, p)
        J = jac[rows][:, free].toarray()
        # Pivoted QR of J^T orders the rows by how much each adds to the span of
        # those before it; the rank is where the pivots fall below the tolerance.
        _, R, order = qr(J.T, mode="economic", pivoting=True)
        diag = np.abs(np.diag(R))
        rank = int(np.count_nonzero(diag > _RANK_TOL * max(diag[0], 1.0))) if diag.size else 0
        return np.sort(rows[order[rank:]])

    def violation(
        self, x: np.ndarray, p: np.ndarray, rows: np.ndarray, target: np.ndarray
    ) -> float:
        """Largest ``|g_i(x) - target_i|`` over ``rows`` (0 for none)."""
        if rows.size == 0:
            return 0.0
        g, _ = self._values(x, p)
        return float(np.max(np.abs(g[rows] - target)))
