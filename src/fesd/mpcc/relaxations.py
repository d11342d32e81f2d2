"""Relaxations of the complementarity constraints ``0 <= G ⟂ H >= 0`` [MPCC].

Each relaxation turns an `Mpcc` into a smooth NLP parametrised by
``sigma > 0`` that recovers the MPCC as ``sigma -> 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from fesd.mpcc.problem import Mpcc

__all__ = ["RELAXATIONS", "RelaxedNlp", "relax"]

#: ``"scholtes"``: ``G_i H_i <= sigma``; ``"smoothing"``: ``G_i H_i = sigma``;
#: ``"l1_penalty"``: ``(1 / sigma) sum_i G_i H_i`` added to the cost.
RELAXATIONS = ("scholtes", "smoothing", "l1_penalty")


@dataclass(frozen=True)
class RelaxedNlp:
    """A smooth NLP ``min f s.t. lbg <= g <= ubg`` in ``x = w`` with ``p = (p_mpcc, sigma)``."""

    x: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbg: np.ndarray
    ubg: np.ndarray
    n_original_g: int


def _needs_sign_row(expr: ca.SX, mpcc: Mpcc, w_index: dict[str, int]) -> np.ndarray:
    """Entries of ``expr`` whose sign is not already implied by ``lbw >= 0`` or data."""
    need = np.ones(int(expr.numel()), dtype=bool)
    w_symbols = set(w_index)
    for i in range(int(expr.numel())):
        e = expr[i]
        if e.is_symbolic() and e.name() in w_index:
            need[i] = mpcc.lbw[w_index[e.name()]] < 0.0
        elif not ({str(s) for s in ca.symvar(e)} & w_symbols):
            need[i] = False  # depends on parameters only: its sign is data
    return need


def relax(mpcc: Mpcc, relaxation: str = "scholtes") -> RelaxedNlp:
    """Build the relaxed NLP of ``mpcc`` once; ``sigma`` is its last parameter."""
    if relaxation not in RELAXATIONS:
        raise ValueError(f"relaxation: expected one of {list(RELAXATIONS)}, got {relaxation!r}")
    sigma = ca.SX.sym("sigma")
    G, H = mpcc.G, mpcc.H
    f_mpcc, g_mpcc = mpcc.f, mpcc.g
    if mpcc.homotopy_sigma is not None:
        f_mpcc = ca.substitute(f_mpcc, mpcc.homotopy_sigma, sigma)
        g_mpcc = ca.substitute(g_mpcc, mpcc.homotopy_sigma, sigma)
    w_index = {mpcc.w[i].name(): i for i in range(mpcc.n_w)}
    rows = [g_mpcc]
    lbg, ubg = [mpcc.lbg], [mpcc.ubg]
    for side in (G, H):
        need = np.flatnonzero(_needs_sign_row(side, mpcc, w_index))
        if need.size:
            rows.append(side[need.tolist()])
            lbg.append(np.zeros(need.size))
            ubg.append(np.full(need.size, np.inf))
    f = f_mpcc
    n_c = mpcc.n_comp
    if n_c and relaxation == "scholtes":
        rows.append(G * H - sigma)
        lbg.append(np.full(n_c, -np.inf))
        ubg.append(np.zeros(n_c))
    elif n_c and relaxation == "smoothing":
        rows.append(G * H - sigma)
        lbg.append(np.zeros(n_c))
        ubg.append(np.zeros(n_c))
    elif n_c:
        f = f + ca.dot(G, H) / sigma
    return RelaxedNlp(
        x=mpcc.w,
        p=ca.vertcat(mpcc.p, sigma),
        f=f,
        g=ca.vertcat(*rows),
        lbg=np.concatenate(lbg),
        ubg=np.concatenate(ubg),
        n_original_g=int(mpcc.g.numel()),
    )
