"""LPECs of an MPCC: the MPCC linearised at a point, a small MILP solved by HiGHS.

Over a trust region ``||d||_inf <= rho`` (and the bounds of ``w``), the
constraints ``g`` linearised at ``w`` hold; the pairs off the free set keep
the branch they are given (the zero side stays zero to first order, the
other nonnegative); each free pair (by default the biactive ones) chooses
its zero side by a binary, with a big M the largest value a side reaches
in the region. The objective is the linearised ``f`` (Phase II of the
active-set method: a negative value is a descent direction that names a new
branch) or, for a feasibility LPEC, the l1 violation of the linearised
constraints through elastic slacks (a branch near an infeasible point).
The LPEC of the violation measure is `fesd.mpcc.infeasibility.ViolationLpec`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from fesd.mpcc._quiet import quiet_stdout
from fesd.mpcc.problem import Mpcc
from fesd.numeric import NumericFunction

__all__ = ["Lpec", "LpecSolution", "linearisation"]


def linearisation(mpcc: Mpcc, name: str, *, objective: bool) -> NumericFunction:
    """The first-order data of an LPEC at ``(w, p)``: the gradient of ``f`` (if
    ``objective``), then ``g, dg/dw, G, dG/dw, H, dH/dw``, the Jacobians sparse."""
    w = mpcc.w
    gradient = [ca.gradient(mpcc.f, w)] if objective else []
    k = len(gradient)
    outputs = [*gradient, mpcc.g, ca.jacobian(mpcc.g, w), mpcc.G, ca.jacobian(mpcc.G, w)]
    outputs += [mpcc.H, ca.jacobian(mpcc.H, w)]
    return NumericFunction(ca.Function(name, [w, mpcc.p], outputs), sparse=(k + 1, k + 3, k + 5))


@dataclass(frozen=True)
class LpecSolution:
    """An LPEC's optimum: its ``value``, the step ``d`` (shape ``(n_w,)``), the branch
    ``mask`` it names (1 where ``G_i`` is the zero side) and ``n_free``, the pairs
    that chose their branch by a binary."""

    value: float
    d: np.ndarray
    mask: np.ndarray
    n_free: int


class Lpec:
    """The LPECs of one `Mpcc` (module docstring); build once, `solve` at many points.

    ``biactive_tol``: a pair is free (biactive) where both of its sides are below it.
    """

    def __init__(self, mpcc: Mpcc, biactive_tol: float) -> None:
        self.mpcc = mpcc
        self.biactive_tol = biactive_tol
        # First-order data of the LPEC, sparse where it matters.
        self._linearisation = linearisation(mpcc, "lpec_data", objective=True)

    def solve(
        self,
        w: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        rho: float,
        *,
        time_limit: float,
        free: np.ndarray | None = None,
        feasibility: bool = False,
    ) -> LpecSolution | None:
        """The LPEC at ``w`` over ``||d||_inf <= rho``; ``None`` if HiGHS found no point
        within ``time_limit`` seconds.

        The pairs in ``free`` (indices; default: the biactive ones) choose their
        zero side by a binary; the others keep the side ``mask`` gives them.
        ``feasibility``: minimise the violation of the linearised constraints
        (elastic slacks) instead of the linearised objective, to find a branch
        near an infeasible point.
        """
        # SciPy on first use: scipy.optimize alone takes longer to import than fesd.
        import scipy.optimize as so
        import scipy.sparse as sp

        mpcc = self.mpcc
        grad, g, Jg, G, JG, H, JH = self._linearisation(w, p)
        n = mpcc.n_w
        if free is None:
            tol = self.biactive_tol
            free = np.flatnonzero((np.abs(G) <= tol) & (np.abs(H) <= tol))
        nb = free.size
        Jg, JG, JH = sp.csr_matrix(Jg), sp.csr_matrix(JG), sp.csr_matrix(JH)
        g = np.asarray(g, float).ravel()
        g_lo, g_hi = mpcc.lbg - g, mpcc.ubg - g
        rows_g = np.flatnonzero(np.isfinite(g_lo) | np.isfinite(g_hi))
        m = rows_g.size if feasibility else 0
        # Variables: d (n), z (nb), then elastic slacks s+ and s- (m each).
        if feasibility:
            c = np.concatenate([np.zeros(n + nb), np.ones(2 * m)])
        else:
            c = np.concatenate([np.asarray(grad, float).ravel(), np.zeros(nb)])
        lb = np.concatenate([np.maximum(mpcc.lbw - w, -rho), np.zeros(nb), np.zeros(2 * m)])
        ub = np.concatenate([np.minimum(mpcc.ubw - w, rho), np.ones(nb), np.full(2 * m, np.inf)])
        lb, ub = np.minimum(lb, ub), np.maximum(lb, ub)
        blocks: list[sp.csr_matrix] = []
        lo: list[np.ndarray] = []
        hi: list[np.ndarray] = []

        def add(A: sp.csr_matrix, a_lo: np.ndarray, a_hi: np.ndarray) -> None:
            keep = np.isfinite(a_lo) | np.isfinite(a_hi)
            if np.any(keep):
                blocks.append(A[np.flatnonzero(keep)])
                lo.append(a_lo[keep])
                hi.append(a_hi[keep])

        def rows(J: sp.csr_matrix, z_cols: sp.spmatrix | None = None) -> sp.csr_matrix:
            right = sp.csr_matrix((J.shape[0], nb)) if z_cols is None else z_cols
            rest = sp.csr_matrix((J.shape[0], 2 * m))
            return sp.hstack([J, right, rest], format="csr")

        if feasibility:
            eye = sp.identity(m, format="csr")
            A = sp.hstack([Jg[rows_g], sp.csr_matrix((m, nb)), eye, -eye], format="csr")
            add(A, g_lo[rows_g], g_hi[rows_g])
        else:
            add(rows(Jg), g_lo, g_hi)
        # Pairs off the free set keep their branch: the zero side stays zero
        # (linearised), the other nonnegative.
        others = np.setdiff1d(np.arange(mpcc.n_comp), free)
        for J, side, zero in ((JG, G, mask > 0.5), (JH, H, mask <= 0.5)):
            on = others[zero[others]]
            off = others[~zero[others]]
            add(rows(J[on]), -side[on], -side[on])
            add(rows(J[off]), -side[off], np.full(off.size, np.inf))
        if nb:
            # Binary z_i: z = 0 keeps G_i + dG_i = 0, z = 1 keeps H_i + dH_i = 0;
            # the big M is the largest value a side can reach in the region.
            JGb, JHb = JG[free], JH[free]
            MG = np.abs(G[free]) + rho * np.asarray(abs(JGb).sum(axis=1)).ravel() + 1e-12
            MH = np.abs(H[free]) + rho * np.asarray(abs(JHb).sum(axis=1)).ravel() + 1e-12
            add(rows(JGb), -G[free], np.full(nb, np.inf))
            add(rows(JHb), -H[free], np.full(nb, np.inf))
            add(rows(JGb, -sp.diags(MG)), np.full(nb, -np.inf), -G[free])
            add(rows(JHb, sp.diags(MH)), np.full(nb, -np.inf), MH - H[free])
        constraints = []
        if blocks:
            A = sp.vstack(blocks, format="csr")
            constraints = [so.LinearConstraint(A, np.concatenate(lo), np.concatenate(hi))]
        integrality = np.concatenate([np.zeros(n), np.ones(nb), np.zeros(2 * m)])
        with quiet_stdout():
            res = so.milp(
                c,
                constraints=constraints,
                integrality=integrality,
                bounds=so.Bounds(lb, ub),
                options={"time_limit": time_limit, "disp": False},
            )
        if res.x is None:
            return None
        new_mask = mask.copy()
        if nb:
            new_mask[free] = (res.x[n : n + nb] < 0.5).astype(float)
        return LpecSolution(float(res.fun), res.x[:n], new_mask, int(nb))
