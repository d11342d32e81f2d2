"""Relaxations of the complementarity constraints ``0 <= G ⟂ H >= 0`` [MPCC].

Each relaxation turns an `Mpcc` into a smooth NLP parametrised by
``sigma > 0`` that recovers the MPCC as ``sigma -> 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import casadi as ca
import numpy as np

from fesd._validate import check_choice, symbol_id, symbol_ids
from fesd.mpcc.problem import Mpcc
from fesd.mpcc.sides import bound_anchors

__all__ = ["RELAXATIONS", "RelaxedNlp", "grouped_pairs", "relax"]


@dataclass(frozen=True)
class RelaxedNlp:
    """A smooth NLP ``min f s.t. lbg <= g <= ubg`` in ``x = (w, extra)``, ``p = (p_mpcc, sigma)``.

    ``extra`` are variables a relaxation adds (the elastic slack), with bounds
    ``lbx_extra, ubx_extra`` and start ``x0_extra``; ``n_original_g`` rows of
    ``g`` are the MPCC's own.
    """

    x: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbg: np.ndarray
    ubg: np.ndarray
    n_original_g: int
    lbx_extra: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ubx_extra: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x0_extra: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_extra(self) -> int:
        return int(self.lbx_extra.size)


def _needs_sign_row(expr: ca.SX, mpcc: Mpcc, w_index: dict[int, int]) -> np.ndarray:
    """Entries of ``expr`` whose sign is not already implied by the bounds or data."""
    need = np.ones(int(expr.numel()), dtype=bool)
    w_symbols = set(w_index)
    for i in range(int(expr.numel())):
        e = expr[i]
        if e.is_symbolic() and symbol_id(e) in w_index:
            need[i] = mpcc.lbw[w_index[symbol_id(e)]] < 0.0
        elif not (symbol_ids(e).keys() & w_symbols):
            need[i] = False  # depends on parameters only: its sign is data
    # A distance to bounds (such as 1 - alpha, alpha <= 1) has the sign of its
    # bounds: a row would duplicate a bound.
    for i, anchor in enumerate(bound_anchors(mpcc, expr)):
        if anchor is not None and np.any(anchor[1] < 0):
            need[i] = False
    return need


@dataclass
class _Pieces:
    """What a relaxation adds: constraint rows with bounds, a cost term, extra variables."""

    rows: list = field(default_factory=list)
    lbg: list = field(default_factory=list)
    ubg: list = field(default_factory=list)
    cost: ca.SX = field(default_factory=lambda: ca.SX(0))
    extra: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    lbx: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ubx: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x0: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def row(self, expr: ca.SX, lb: float, ub: float) -> None:
        n = int(expr.numel())
        self.rows.append(expr)
        self.lbg.append(np.full(n, lb))
        self.ubg.append(np.full(n, ub))


def _scholtes(G: ca.SX, H: ca.SX, sigma: ca.SX, out: _Pieces) -> None:
    out.row(G * H - sigma, -np.inf, 0.0)


def _smoothing(G: ca.SX, H: ca.SX, sigma: ca.SX, out: _Pieces) -> None:
    out.row(G * H - sigma, 0.0, 0.0)


def _l1_penalty(G: ca.SX, H: ca.SX, sigma: ca.SX, out: _Pieces) -> None:
    out.cost = ca.dot(G, H) / sigma


def _scholtes_linf(G: ca.SX, H: ca.SX, sigma: ca.SX, out: _Pieces) -> None:
    s = ca.SX.sym("elastic_slack")
    out.extra, out.lbx, out.ubx, out.x0 = s, np.zeros(1), np.full(1, np.inf), np.ones(1)
    out.row(G * H - s, -np.inf, 0.0)
    out.cost = s / sigma


def _groups_of_equal_entries(side: ca.SX) -> list[list[int]]:
    """Indices of the entries of ``side`` grouped by equal expression, in order."""
    # The printed form finds candidates fast; is_equal confirms them (two
    # different symbols may share a name).
    by_text: dict[str, list[list[int]]] = {}
    for i in range(int(side.numel())):
        candidates = by_text.setdefault(str(side[i]), [])
        for group in candidates:
            if ca.is_equal(side[group[0]], side[i], 64):
                group.append(i)
                break
        else:
            candidates.append([i])
    return sorted((g for groups in by_text.values() for g in groups), key=lambda g: g[0])


def grouped_pairs(G: ca.SX, H: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The pairs merged where they share a side: ``(sum of the other sides, shared side)``.

    Pairs ``0 <= G_i ⟂ H >= 0`` with one ``H`` hold together exactly when
    ``0 <= sum_i G_i ⟂ H >= 0`` does, as every ``G_i >= 0``: the sums of
    the aggregated cross-complementarity variants
    (`fesd.discretization.CROSS_COMP_MODES`), found on the data.
    Of the two sides, the one whose sharing merges more pairs is used.
    """
    by_h, by_g = _groups_of_equal_entries(H), _groups_of_equal_entries(G)
    if len(by_g) < len(by_h):
        G, H, by_h = H, G, by_g
    sums = ca.vertcat(*[ca.sum1(G[group]) for group in by_h])
    return sums, ca.vertcat(*[H[group[0]] for group in by_h])


def _scholtes_grouped(G: ca.SX, H: ca.SX, sigma: ca.SX, out: _Pieces) -> None:
    sums, shared = grouped_pairs(G, H)
    out.row(sums * shared - sigma, -np.inf, 0.0)


def _lin_fukushima(G: ca.SX, H: ca.SX, sigma: ca.SX, out: _Pieces) -> None:
    out.row(G * H - sigma**2, -np.inf, 0.0)
    out.row((G + sigma) * (H + sigma) - sigma**2, 0.0, np.inf)


#: Relaxation name -> how it relaxes the stacked pairs (the single source of names).
_RELAXED_PAIRS = MappingProxyType(
    {
        "scholtes": _scholtes,
        "smoothing": _smoothing,
        "l1_penalty": _l1_penalty,
        "scholtes_linf": _scholtes_linf,
        "lin_fukushima": _lin_fukushima,
        "scholtes_grouped": _scholtes_grouped,
    }
)
#: Names of the relaxations (the keys of `_RELAXED_PAIRS`):
#:
#: * ``"scholtes"``: ``G_i H_i <= sigma``;
#: * ``"smoothing"``: ``G_i H_i = sigma``;
#: * ``"l1_penalty"``: ``(1 / sigma) sum_i G_i H_i`` added to the cost;
#: * ``"scholtes_linf"``: elastic l-infinity mode, one slack ``s >= 0`` with
#:   ``G_i H_i <= s`` for every pair and ``s / sigma`` added to the cost
#:   (the NOSBENCH paper's most robust setting);
#: * ``"lin_fukushima"``: ``G_i H_i <= sigma^2`` and
#:   ``(G_i + sigma)(H_i + sigma) >= sigma^2`` (Lin and Fukushima, 2005);
#: * ``"scholtes_grouped"``: Scholtes on `grouped_pairs`,
#:   ``(sum_{i in I} G_i) H <= sigma`` for the pairs ``I`` that share ``H``
#:   (or ``G``). Its relaxed sets are smaller than plain Scholtes' and its
#:   path differs: on a stage-wise cross-complementarity problem it is the
#:   path of the aggregated variant.
RELAXATIONS: tuple[str, ...] = tuple(_RELAXED_PAIRS)


def relax(mpcc: Mpcc, relaxation: str = "scholtes") -> RelaxedNlp:
    """Build the relaxed NLP of ``mpcc`` once; ``sigma`` is its last parameter."""
    check_choice("relaxation", relaxation, _RELAXED_PAIRS)
    sigma = ca.SX.sym("sigma")
    G, H = mpcc.G, mpcc.H
    w_index = {symbol_id(mpcc.w[i]): i for i in range(mpcc.n_w)}
    pieces = _Pieces()
    pieces.row(mpcc.g, 0.0, 0.0)
    pieces.lbg[-1], pieces.ubg[-1] = mpcc.lbg, mpcc.ubg
    for side in (G, H):
        need = np.flatnonzero(_needs_sign_row(side, mpcc, w_index))
        if need.size:
            pieces.row(side[need.tolist()], 0.0, np.inf)
    if mpcc.n_comp:
        _RELAXED_PAIRS[relaxation](G, H, sigma, pieces)
    return RelaxedNlp(
        x=ca.vertcat(mpcc.w, pieces.extra),
        p=ca.vertcat(mpcc.p, sigma),
        f=mpcc.f + pieces.cost,
        g=ca.vertcat(*pieces.rows),
        lbg=np.concatenate(pieces.lbg),
        ubg=np.concatenate(pieces.ubg),
        n_original_g=int(mpcc.g.numel()),
        lbx_extra=pieces.lbx,
        ubx_extra=pieces.ubx,
        x0_extra=pieces.x0,
    )
