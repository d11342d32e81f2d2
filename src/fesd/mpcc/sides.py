"""Which complementarity sides vanish exactly when their variables sit at bounds.

A side such as a sum of nonnegative multipliers, or ``1 - alpha`` with
``alpha <= 1``, is zero exactly when each of its variables is at one of its
bounds. Branch solves then fix those variables through their bounds instead
of imposing the side as an equation (one row per variable keeps a branch
system square), and relaxations need no sign row for it (its sign follows
from the bounds; a duplicate of a bound violates LICQ).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from fesd.mpcc.problem import Mpcc

__all__ = [
    "BOUND_SHARE",
    "bound_anchors",
    "separable_support",
    "side_floors",
    "side_reach",
    "side_structure",
]

#: Per entry of a side: its `separable_support` and its `bound_anchors`.
SideStructure = tuple[list[list[int] | None], list[np.ndarray | None]]

#: The share of a caller's constraint tolerance (which a solved point's bounds are
#: judged with) that variables may pass their bounds by where a side must vanish
#: (`side_reach`, `fesd.mpcc.infeasibility`): the rest absorbs the rounding of the
#: widened bounds (``2e-16 |lbw|``) and the NLPs' own residuals.
BOUND_SHARE = 0.9


def separable_support(mpcc: Mpcc, side: ca.SX) -> list[list[int] | None]:
    """Per entry of ``side``: its variables if it is data plus a positive combination of
    distances of its variables to one of their bounds, at least zero.

    That is ``c(p) + sum_j a_j (w_j - b_j)`` with ``b_j`` the lower bound of
    ``w_j`` where ``a_j > 0`` and its upper bound where ``a_j < 0`` (such as
    ``1 - alpha`` with ``alpha <= 1``), and a floor ``c >= 0`` at ``mpcc.p0``:
    its least value (`side_floors`), taken with every variable at its bound
    (`bound_anchors`), zero where there is no offset. An entry of data only
    (no decision variable) gets an empty list, as nothing can change it;
    ``None`` marks entries without that structure (a negative floor among
    them: with the variables at their bounds the side would be negative).
    """
    return side_structure(mpcc, side)[0]


def bound_anchors(mpcc: Mpcc, side: ca.SX) -> list[np.ndarray | None]:
    """Per entry of ``side`` with a `separable_support`: ``[values, coefficients]``,
    the bound each of its variables takes where the side is least, and its
    coefficient; empty for data; ``None`` where the side is not separable."""
    return side_structure(mpcc, side)[1]


def side_floors(
    mpcc: Mpcc, anchors: tuple[list[np.ndarray | None], list[np.ndarray | None]], p: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per pair, the least values of ``G_i`` and ``H_i`` over the bounds of ``w``, at ``p``.

    ``anchors`` are the `bound_anchors` of ``G`` and ``H``. A side whose floor
    is positive can never vanish, so the pair holds only with the other side
    zero. ``-inf`` where a side is not separable (no floor known).
    """
    offsets = mpcc.complementarity_values(np.zeros(mpcc.n_w), p)
    out = []
    for anchor, offset in zip(anchors, offsets, strict=True):
        floor = np.full(offset.size, -np.inf)
        for i, a in enumerate(anchor):
            if a is not None:
                floor[i] = offset[i] + float(a[1] @ a[0])
        out.append(floor)
    return out[0], out[1]


def side_reach(anchors: list[np.ndarray | None], bound_tol: float) -> np.ndarray:
    """Per entry with `bound_anchors` ``anchors``: how far below its floor the side gets
    with its variables up to ``bound_tol`` past their bounds, ``bound_tol sum_j |a_j|``
    (0 where it is data or not separable)."""
    return np.array([0.0 if a is None else bound_tol * float(np.abs(a[1]).sum()) for a in anchors])


def side_structure(mpcc: Mpcc, side: ca.SX) -> SideStructure:
    """`separable_support` and `bound_anchors` of ``side``; for ``mpcc.G`` and
    ``mpcc.H`` computed once per `Mpcc` (relaxations, branch solves and the
    solver's set-up all ask)."""
    key = "sides.G" if side is mpcc.G else "sides.H" if side is mpcc.H else None
    if key is None:
        return _structure(mpcc, side)
    return mpcc.cached(key, lambda: _structure(mpcc, side))


def _structure(mpcc: Mpcc, side: ca.SX) -> SideStructure:
    n = int(side.numel())
    if n == 0:
        return [], []
    # Jointly in (w, p), so that coefficients depending on p also count as nonlinear.
    nonlinear = ca.which_depends(side, ca.vertcat(mpcc.w, mpcc.p), 2, True)
    depends = ca.which_depends(side, mpcc.w, 1, True)
    jac = ca.jacobian(side, mpcc.w)
    J_csc = ca.DM(ca.Function("J", [mpcc.w, mpcc.p], [jac])(mpcc.w0, mpcc.p0))
    # The constant part of every affine entry, at the default parameters.
    offset = np.asarray(
        ca.Function("d", [mpcc.w, mpcc.p], [side])(np.zeros(mpcc.n_w), mpcc.p0), dtype=float
    ).ravel()
    colidx, rowidx = J_csc.sparsity().get_ccs()
    nz = np.asarray(J_csc.nonzeros(), dtype=float)
    terms: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for col in range(J_csc.size2()):
        for k in range(colidx[col], colidx[col + 1]):
            terms[rowidx[k]].append((col, nz[k]))
    supports: list[list[int] | None] = []
    anchors: list[np.ndarray | None] = []
    for i in range(n):
        if not depends[i]:
            supports.append([])
            anchors.append(np.zeros((2, 0)))
            continue
        anchor = None if nonlinear[i] else _anchors(mpcc, terms[i], offset[i])
        supports.append(None if anchor is None else [j for j, _ in terms[i]])
        anchors.append(anchor)
    return supports, anchors


def _anchors(mpcc: Mpcc, terms: list[tuple[int, float]], offset: float) -> np.ndarray | None:
    """``[bounds, coefficients]`` of an affine side that is least with every variable at
    a bound, and at least zero there; else ``None``."""
    if not terms:
        return None
    values = []
    for j, c in terms:
        # A nonnegative variable with a positive coefficient is least at 0.
        bound = mpcc.lbw[j] if c > 0 else mpcc.ubw[j]
        if not np.isfinite(bound) or (c > 0 and bound < 0):
            return None
        values.append(bound)
    coefficients = np.array([c for _, c in terms])
    floor = offset + float(coefficients @ np.array(values))
    if floor < -1e-12 * max(1.0, abs(offset)):
        return None
    return np.array([values, coefficients])
