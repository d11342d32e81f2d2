"""Local infeasibility of an MPCC: a stationary point of its l1 violation, certified by an LPEC.

The measure, over the box ``lbw - bound_tol <= w <= ubw + bound_tol``,

    psi(w) = sum_j [(lbg_j - g_j)_+ + (g_j - ubg_j)_+]
             + sum_i min(|G_i| + (-H_i)_+, |H_i| + (-G_i)_+),

is zero exactly at the points of the MPCC's feasible set: each pair costs
the violation of its cheaper branch (``G_i = 0 <= H_i`` or ``H_i = 0 <=
G_i``). On one branch ``B`` the minimum is fixed, ``psi_B >= psi``; `ViolationNlp`
minimises ``psi_B`` as a smooth NLP with elastic slacks (IPOPT).

Its point is then checked by an LPEC (`ViolationLpec`): ``psi`` with ``g``,
``G`` and ``H`` linearised at ``w``, over ``||d||_inf <= rho`` and the box,
each pair whose two branch costs are tied at ``w`` choosing its branch by a
binary. At ``d = 0`` it equals ``psi(w)``; for fixed binaries it is convex,
so an optimum not below ``psi(w)`` (the MILP's dual bound, within a relative
tolerance) means no direction decreases ``psi`` to first order: ``w`` is a
B-stationary point of the measure, and with ``psi(w) > 0`` the MPCC has no
feasible point near it (it is *locally* infeasible; a feasible point may
exist elsewhere). A descent names a branch; its NLP starts from ``w + d``,
as Phase II of the active-set method does for the objective.

The box is widened by ``bound_tol`` because a solved point is judged with
a tolerance on the bounds too (`fesd.mpcc.Mpcc.constraint_violation`, the
caller's ``constraint_tol``): a point that violates a bound by less is
feasible, and a claim made over the exact box alone would be refuted by it.
On NOSBENCH RFB1S a side ``lambda00 + lambda_1 + lambda_2`` with the data
``lambda00 = 2.4e-9`` vanishes only with the multipliers 1.2e-9 below
their bounds; over the exact box the least violation is 8.7e-5.
`ToleranceBranchNlp` then minimises the objective on the branch found,
the box widened only for the variables that needed it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TypedDict

import casadi as ca
import numpy as np
import scipy.optimize as so
import scipy.sparse as sp

from fesd.mpcc import ipopt_stats
from fesd.mpcc._quiet import quiet_stdout
from fesd.mpcc.deadline import Deadline
from fesd.mpcc.lpec import linearisation
from fesd.mpcc.problem import Mpcc
from fesd.mpcc.sides import (
    BOUND_SHARE,
    bound_anchors,
    separable_support,
    side_floors,
    side_reach,
)

__all__ = [
    "BOUND_SHARE",
    "InfeasibilityCertificate",
    "ToleranceBranchNlp",
    "ViolationLpec",
    "ViolationNlp",
    "ViolationResult",
    "l1_violation",
    "minimise_violation",
]

#: Two branch costs of a pair closer than this (absolute) are tied: the LPEC
#: chooses that pair's branch. IPOPT leaves both sides of a biactive pair at
#: about its tolerance (1e-10), far below this.
_TIE_TOL = 1e-7

#: The LPEC's rows are multiplied by this: HiGHS accepts a row violated by its
#: absolute feasibility tolerance (1e-6 in a MILP), which is 1e-9 in the
#: measure's units after the scaling. Unscaled, the LPEC over the box widened by
#: 9e-7 "decreased" RFB1S STEP_3's measure by 4e-6 with sides 9e-7 negative at no
#: cost, where the exact linearisation at its step rises.
_ROW_SCALE = 1e3


@dataclass(frozen=True)
class InfeasibilityCertificate:
    """Evidence that an MPCC is locally infeasible at ``w`` (`fesd.mpcc.MpccResult.infeasibility`).

    ``violation`` is the l1 measure ``psi(w)`` (module docstring), positive;
    ``max_violation`` the largest single violation at ``w`` (bounds of ``g``,
    signs and complementarity of the pairs). ``lpec_bound`` is a lower bound
    (the MILP's dual bound) on the linearised measure over the trust region
    ``||d||_inf <= rho``; ``lpec_bound >= violation * (1 - descent_tol) -
    descent_abs`` certifies that no direction decreases ``psi`` at first order
    (``stationary``) beyond the accuracy of the NLP that found ``w``.
    ``n_tied`` pairs chose their branch by binaries; ``nlps`` and ``lpecs``
    count the measure's branch NLPs and LPECs; ``nlp_status`` is IPOPT's
    status of the last NLP. ``search`` is the outcome of the depth-first
    search of the branches (`dive`) that followed: ``"exhausted"`` (every
    branch pruned by its violation NLP: no feasible branch was found from the
    start), ``"budget"`` (stopped by its node budget or the deadline) or
    ``"not run"``. ``bound_tol``: the box of the measure was ``lbw - bound_tol
    <= w <= ubw + bound_tol`` (no point within it is feasible nearby).
    """

    violation: float
    max_violation: float
    lpec_bound: float
    rho: float
    descent_tol: float
    descent_abs: float
    n_tied: int
    nlps: int
    lpecs: int
    nlp_status: str
    search: str = "not run"
    bound_tol: float = 0.0

    @property
    def stationary(self) -> bool:
        return self.lpec_bound >= self.violation * (1.0 - self.descent_tol) - self.descent_abs

    def summary(self) -> str:
        return (
            f"l1 violation {self.violation:.3e} (largest {self.max_violation:.1e}) at a "
            f"stationary point of the measure: the LPEC over ||d||_inf <= {self.rho:.0e} "
            f"({self.n_tied} tied pairs) finds no decrease, bound {self.lpec_bound:.6e}; "
            f"branch search: {self.search}; bounds within {self.bound_tol:.0e}"
        )


def _pair_costs(G: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Violation of each pair on its branch ``G = 0 <= H`` and on ``H = 0 <= G``."""
    return np.abs(G) + np.maximum(-H, 0.0), np.abs(H) + np.maximum(-G, 0.0)


def l1_violation(mpcc: Mpcc, w: np.ndarray, p: np.ndarray | None = None):
    """``(psi(w), mask, tied)``: the l1 measure, its cheaper branch (1 where ``G_i`` is
    zero) and whether a pair's two branch costs are tied (`_TIE_TOL`)."""
    p = mpcc.p0 if p is None else p
    g = mpcc.constraint_values(w, p)
    G, H = mpcc.complementarity_values(w, p)
    cost_G, cost_H = _pair_costs(G, H)
    rows = np.maximum(mpcc.lbg - g, 0.0) + np.maximum(g - mpcc.ubg, 0.0)
    value = float(rows.sum() + np.minimum(cost_G, cost_H).sum())
    mask = (cost_G <= cost_H).astype(float)
    return value, mask, np.abs(cost_G - cost_H) <= _TIE_TOL


class ViolationNlp:
    """``min psi_B(w)`` over the box on one branch ``B``: an NLP with elastic slacks.

    ``lbg <= g + e_lo - e_hi <= ubg``, ``G + eG_p - eG_n`` in ``[0, 0]`` where
    ``G_i`` is the zero side and ``>= 0`` where not (``eG_n`` then fixed to
    zero; likewise ``H``), objective the sum of the slacks, over the box
    ``lbw - bound_tol <= w <= ubw + bound_tol`` (module docstring). Built
    once; a branch is a change of bounds.
    """

    def __init__(
        self, mpcc: Mpcc, ipopt_options: dict | None = None, *, bound_tol: float = 0.0
    ) -> None:
        if not (math.isfinite(bound_tol) and bound_tol >= 0.0):
            raise ValueError(f"bound_tol must be a finite number >= 0, got {bound_tol!r}")
        self.mpcc = mpcc
        self.bound_tol = float(bound_tol)
        #: The measure's box: the bounds widened by ``bound_tol``.
        self.lbw, self.ubw = mpcc.lbw - self.bound_tol, mpcc.ubw + self.bound_tol
        m, nc = int(mpcc.g.numel()), mpcc.n_comp
        self._m, self._nc = m, nc
        e = ca.SX.sym("e", 2 * m + 4 * nc)
        e_lo, e_hi = e[:m], e[m : 2 * m]
        eG_p, eG_n = e[2 * m : 2 * m + nc], e[2 * m + nc : 2 * m + 2 * nc]
        eH_p, eH_n = e[2 * m + 2 * nc : 2 * m + 3 * nc], e[2 * m + 3 * nc :]
        constraints = ca.vertcat(mpcc.g + e_lo - e_hi, mpcc.G + eG_p - eG_n, mpcc.H + eH_p - eH_n)
        ipopt = {**ipopt_stats.EXACT_NLP, **(ipopt_options or {})}
        self._deadline = Deadline(
            "violation_deadline", mpcc.n_w + int(e.numel()), m + 2 * nc, mpcc.n_p
        )
        self._solver = ca.nlpsol(
            "violation_nlp",
            "ipopt",
            {"x": ca.vertcat(mpcc.w, e), "p": mpcc.p, "f": ca.sum1(e), "g": constraints},
            {
                "print_time": False,
                "error_on_fail": False,
                "iteration_callback": self._deadline,
                "ipopt": ipopt,
            },
        )

    def solve(
        self,
        w0: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        *,
        deadline: float = math.inf,
        max_iter: int | None = None,
        free: np.ndarray | None = None,
        hard: bool = False,
    ) -> tuple[np.ndarray, str, int]:
        """Minimise ``psi_B`` on the branch ``mask`` (1 where ``G_i`` is zero) from ``w0``.

        Pairs where ``free`` is true keep only ``G_i, H_i >= 0`` (no branch).
        ``hard``: the zero sides are equalities without slacks (only ``g``
        and the signs stay elastic), so that the point is exactly
        complementary where the branch NLP has more equalities than variables.
        Returns ``(w, ipopt_status, iterations)``.
        """
        mpcc, nc = self.mpcc, self._nc
        self._deadline.until(deadline, max_iter)
        w0 = np.clip(np.asarray(w0, dtype=float), self.lbw, self.ubw)
        free = np.zeros(nc, dtype=bool) if free is None else np.asarray(free, dtype=bool)
        zero_G = (mask > 0.5) & ~free
        zero_H = (mask <= 0.5) & ~free
        g = mpcc.constraint_values(w0, p)
        G, H = mpcc.complementarity_values(w0, p)
        # A slack that cannot lower the violation is fixed at zero (no bound of
        # its sense; the negative part of a side that need not vanish).
        ub_e = np.concatenate(
            [
                np.where(np.isfinite(mpcc.lbg), np.inf, 0.0),
                np.where(np.isfinite(mpcc.ubg), np.inf, 0.0),
                np.where(zero_G & hard, 0.0, np.inf),
                np.where(zero_G & (not hard), np.inf, 0.0),
                np.where(zero_H & hard, 0.0, np.inf),
                np.where(zero_H & (not hard), np.inf, 0.0),
            ]
        )
        # Slacks start at the violations they absorb.
        e0 = np.concatenate(
            [
                np.maximum(mpcc.lbg - g, 0.0),
                np.maximum(g - mpcc.ubg, 0.0),
                np.maximum(-G, 0.0),
                np.maximum(G, 0.0),
                np.maximum(-H, 0.0),
                np.maximum(H, 0.0),
            ]
        )
        e0 = np.minimum(np.where(np.isfinite(e0), e0, 0.0), ub_e)
        ub_side = np.concatenate([np.where(zero_G, 0.0, np.inf), np.where(zero_H, 0.0, np.inf)])
        sol = self._solver(
            x0=np.concatenate([w0, e0]),
            p=p,
            lbx=np.concatenate([self.lbw, np.zeros(e0.size)]),
            ubx=np.concatenate([self.ubw, ub_e]),
            lbg=np.concatenate([mpcc.lbg, np.zeros(2 * nc)]),
            ubg=np.concatenate([mpcc.ubg, ub_side]),
        )
        st = self._solver.stats()
        w = np.asarray(sol["x"], dtype=float).ravel()[: mpcc.n_w]
        return w, str(st.get("return_status", "unknown")), ipopt_stats.iterations(st)


class ToleranceBranchNlp:
    """``min f`` on one branch, the bounds widened by ``bound_tol`` only where needed.

    For a point that is feasible only within the bound tolerance (module
    docstring), found by the measure: the branch NLP of `fesd.mpcc.branch`
    keeps the bounds exact, and there a zero side whose least value over the
    bounds is positive (RFB1S: 2.4e-9) cannot vanish. Here such a side (a
    positive combination of distances of its variables to bounds, whose
    floor ``c`` is at most ``bound_tol`` times the sum of its coefficients'
    magnitudes) is an equation, and each of its variables may pass its bound
    by ``c / |a_j|`` (as far as brings the side to zero alone), at most
    ``bound_tol``; a variable that the start ``w0`` has outside its bounds
    may stay as far out (at most ``bound_tol``). The other zero sides of
    that kind (floor zero) fix their variables through their bounds; other
    zero sides are equations; a nonzero side keeps ``>= 0`` (no row where its
    sign follows from exact bounds). Built once; a branch is a change of
    bounds.
    """

    def __init__(self, mpcc: Mpcc, ipopt_options: dict | None = None, *, bound_tol: float) -> None:
        if not (math.isfinite(bound_tol) and bound_tol >= 0.0):
            raise ValueError(f"bound_tol must be a finite number >= 0, got {bound_tol!r}")
        self.mpcc = mpcc
        self.bound_tol = float(bound_tol)
        self._anchors = (bound_anchors(mpcc, mpcc.G), bound_anchors(mpcc, mpcc.H))
        self._supports = tuple(
            [None if s is None else np.asarray(s, dtype=int) for s in separable_support(mpcc, x)]
            for x in (mpcc.G, mpcc.H)
        )
        ipopt = {**ipopt_stats.EXACT_NLP, **(ipopt_options or {})}
        self._ipopt = ipopt
        # Built on first use: `needed` is asked of every MPCC.
        self._solver: ca.Function | None = None

    def needed(self, p: np.ndarray, mask: np.ndarray) -> bool:
        """Whether a zero side of ``mask`` has a positive floor within ``bound_tol``'s
        reach: the branch that exact bounds cannot hold (`fesd.mpcc.branch.BranchNlp`
        makes the other side zero there) and this NLP can."""
        floors = side_floors(self.mpcc, self._anchors, p)
        zeros = (mask > 0.5, mask <= 0.5)
        for anchors, floor, zero in zip(self._anchors, floors, zeros, strict=True):
            reach = side_reach(anchors, self.bound_tol)
            if np.any(zero & (floor > 0.0) & (floor <= reach)):
                return True
        return False

    @property
    def built(self) -> bool:
        """Whether the NLP is built (on the first `solve`)."""
        return self._solver is not None

    def _build(self) -> ca.Function:
        mpcc = self.mpcc
        m, nc = int(mpcc.g.numel()), mpcc.n_comp
        self._deadline = Deadline("tolerance_deadline", mpcc.n_w, m + 2 * nc, mpcc.n_p)
        solver = ca.nlpsol(
            "tolerance_branch_nlp",
            "ipopt",
            {"x": mpcc.w, "p": mpcc.p, "f": mpcc.f, "g": ca.vertcat(mpcc.g, mpcc.G, mpcc.H)},
            {
                "print_time": False,
                "error_on_fail": False,
                "iteration_callback": self._deadline,
                "ipopt": self._ipopt,
            },
        )
        self._solver = solver
        return solver

    def bounds(
        self, w0: np.ndarray, p: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """``(lbw, ubw, lb_sides, ub_sides)`` of the branch ``mask`` (1 where ``G_i`` is
        zero) from ``w0``; ``None`` if a zero side cannot vanish within ``bound_tol``."""
        mpcc, tol, nc = self.mpcc, self.bound_tol, self.mpcc.n_comp
        w0 = np.asarray(w0, dtype=float)
        # The box holds the start (up to bound_tol), no more.
        lbw = np.maximum(np.minimum(mpcc.lbw, w0), mpcc.lbw - tol)
        ubw = np.minimum(np.maximum(mpcc.ubw, w0), mpcc.ubw + tol)
        floors = side_floors(mpcc, self._anchors, p)
        zeros = (mask > 0.5, mask <= 0.5)
        # Side rows: an equation where zero, ">= 0" where not; free where the
        # bounds do it (set below).
        lo = np.zeros(2 * nc)
        hi = np.where(np.concatenate(zeros), 0.0, np.inf)
        fixes, separable = [], []
        for s in range(2):
            for i in range(nc):
                a, row = self._anchors[s][i], s * nc + i
                if a is None:
                    continue  # not separable: the row as set
                if a.shape[1] == 0:
                    lo[row], hi[row] = -np.inf, np.inf  # data: nothing can change it
                    continue
                cols = self._supports[s][i]
                # (Separable, as its anchors say: the support is known.)
                assert cols is not None
                if not zeros[s][i]:
                    separable.append((row, cols))
                    continue
                values, coef = a
                if floors[s][i] > tol * float(np.abs(coef).sum()):
                    return None  # cannot vanish even with the bounds widened
                if floors[s][i] <= 0.0:
                    fixes.append((cols, values))
                    lo[row], hi[row] = -np.inf, np.inf
                else:
                    # An equation; each of its variables may pass the bound it is
                    # least at (the lower one where its coefficient is positive)
                    # by as much as brings the side to zero alone, at most tol.
                    step = np.minimum(floors[s][i] / np.abs(coef), tol)
                    down, up = coef > 0, coef < 0
                    lbw[cols[down]] = np.minimum(lbw[cols[down]], values[down] - step[down])
                    ubw[cols[up]] = np.maximum(ubw[cols[up]], values[up] + step[up])
        for cols, values in fixes:
            lbw[cols] = ubw[cols] = values
        widened = (lbw < mpcc.lbw) | (ubw > mpcc.ubw)
        for row, cols in separable:
            if not widened[cols].any():
                lo[row], hi[row] = -np.inf, np.inf  # its sign follows from exact bounds
        return lbw, ubw, lo, hi

    def solve(
        self,
        w0: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        *,
        deadline: float = math.inf,
        max_iter: int | None = None,
    ) -> tuple[np.ndarray, str, int] | None:
        """Minimise ``f`` on the branch ``mask`` from ``w0``: ``(w, ipopt_status,
        iterations)``, or ``None`` where a zero side cannot vanish within ``bound_tol``."""
        box = self.bounds(w0, p, mask)
        if box is None:
            return None
        lbw, ubw, lb_sides, ub_sides = box
        mpcc = self.mpcc
        solver = self._solver if self._solver is not None else self._build()
        self._deadline.until(deadline, max_iter)
        sol = solver(
            x0=np.clip(np.asarray(w0, dtype=float), lbw, ubw),
            p=p,
            lbx=lbw,
            ubx=ubw,
            lbg=np.concatenate([mpcc.lbg, lb_sides]),
            ubg=np.concatenate([mpcc.ubg, ub_sides]),
        )
        st = solver.stats()
        w = np.asarray(sol["x"], dtype=float).ravel()
        return w, str(st.get("return_status", "unknown")), ipopt_stats.iterations(st)


class ViolationLpec:
    """The LPEC of ``psi`` at a point (module docstring), a MILP solved by HiGHS, over
    the box widened by ``bound_tol`` (as `ViolationNlp`'s)."""

    def __init__(self, mpcc: Mpcc, *, bound_tol: float = 0.0) -> None:
        self.mpcc = mpcc
        self.lbw, self.ubw = mpcc.lbw - bound_tol, mpcc.ubw + bound_tol
        self._linearisation = linearisation(mpcc, "violation_lpec_data", objective=False)

    def solve(
        self,
        w: np.ndarray,
        p: np.ndarray,
        rho: float,
        *,
        time_limit: float,
        mip_rel_gap: float = 1e-9,
    ):
        """``(bound, value, d, mask, n_tied)`` at ``w`` over ``||d||_inf <= rho``, or ``None``.

        ``value`` is the best linearised measure found, at ``w + d`` on the
        branch ``mask``; ``bound`` the MILP's lower bound on it (equal for an LP).
        """
        mpcc = self.mpcc
        g, Jg, G, JG, H, JH = self._linearisation(w, p)
        Jg, JG, JH = sp.csr_matrix(Jg), sp.csr_matrix(JG), sp.csr_matrix(JH)
        _, mask, tied = l1_violation(mpcc, w, p)
        n, nc = mpcc.n_w, mpcc.n_comp
        free = np.flatnonzero(tied)
        nb = free.size
        lo_rows = np.flatnonzero(np.isfinite(mpcc.lbg))
        hi_rows = np.flatnonzero(np.isfinite(mpcc.ubg))
        zero_G = np.flatnonzero((mask > 0.5) & ~tied)
        zero_H = np.flatnonzero((mask <= 0.5) & ~tied)
        # Columns: d | z | s_lo | s_hi | u_G | u_H | t_G (zero_G, free) | t_H (zero_H, free).
        sizes = [n, nb, lo_rows.size, hi_rows.size, nc, nc, zero_G.size + nb, zero_H.size + nb]
        starts = np.concatenate([[0], np.cumsum(sizes)])
        n_x = int(starts[-1])

        def block(k: int, rows: int, entries: np.ndarray | None = None, sign: float = 1.0):
            """``rows x n_x`` selecting ``sign *`` column ``starts[k] + entries[r]`` in row r."""
            cols = starts[k] + (np.arange(rows) if entries is None else entries)
            return sp.csr_matrix((np.full(rows, sign), (np.arange(rows), cols)), shape=(rows, n_x))

        def pad(J: sp.spmatrix) -> sp.csr_matrix:
            return sp.hstack([J, sp.csr_matrix((J.shape[0], n_x - n))], format="csr")

        A, lo, hi = [], [], []
        # g_j + Jg d + s_lo >= lbg_j, g_j + Jg d - s_hi <= ubg_j.
        A.append(pad(Jg[lo_rows]) + block(2, lo_rows.size))
        lo.append(mpcc.lbg[lo_rows] - g[lo_rows])
        hi.append(np.full(lo_rows.size, np.inf))
        A.append(pad(Jg[hi_rows]) - block(3, hi_rows.size))
        lo.append(np.full(hi_rows.size, -np.inf))
        hi.append(mpcc.ubg[hi_rows] - g[hi_rows])
        # Signs: S + J_S d + u_S >= 0 for every side.
        A.append(pad(JG) + block(4, nc))
        lo.append(-G)
        hi.append(np.full(nc, np.inf))
        A.append(pad(JH) + block(5, nc))
        lo.append(-H)
        hi.append(np.full(nc, np.inf))
        # Zero sides of the untied pairs: S + J_S d - t_S <= 0.
        for k, rows, S, J in ((6, zero_G, G, JG), (7, zero_H, H, JH)):
            A.append(pad(J[rows]) - block(k, rows.size))
            lo.append(np.full(rows.size, -np.inf))
            hi.append(-S[rows])
        if nb:
            # Tied pairs: z = 0 makes G the zero side, z = 1 H; M bounds a side
            # over the trust region.
            z = block(1, nb)
            MG = np.abs(G[free]) + rho * np.asarray(abs(JG[free]).sum(axis=1)).ravel() + 1e-9
            MH = np.abs(H[free]) + rho * np.asarray(abs(JH[free]).sum(axis=1)).ravel() + 1e-9
            tG = block(6, nb, zero_G.size + np.arange(nb))
            tH = block(7, nb, zero_H.size + np.arange(nb))
            A.append(pad(JG[free]) - tG - sp.diags(MG) @ z)
            lo.append(np.full(nb, -np.inf))
            hi.append(-G[free])
            A.append(pad(JH[free]) - tH + sp.diags(MH) @ z)
            lo.append(np.full(nb, -np.inf))
            hi.append(MH - H[free])
        c = np.concatenate([np.zeros(n + nb), np.ones(n_x - n - nb)])
        lb = np.concatenate([np.maximum(self.lbw - w, -rho), np.zeros(n_x - n)])
        ub = np.concatenate(
            [np.minimum(self.ubw - w, rho), np.ones(nb), np.full(n_x - n - nb, np.inf)]
        )
        lb, ub = np.minimum(lb, ub), np.maximum(lb, ub)
        integrality = np.concatenate([np.zeros(n), np.ones(nb), np.zeros(n_x - n - nb)])
        with quiet_stdout():
            res = so.milp(
                c,
                constraints=[
                    so.LinearConstraint(
                        _ROW_SCALE * sp.vstack(A, format="csr"),
                        _ROW_SCALE * np.concatenate(lo),
                        _ROW_SCALE * np.concatenate(hi),
                    )
                ],
                integrality=integrality,
                bounds=so.Bounds(lb, ub),
                options={
                    "time_limit": max(time_limit, 0.1),
                    "disp": False,
                    "mip_rel_gap": mip_rel_gap,
                },
            )
        if res.x is None or res.status not in (0,):
            return None
        value = float(res.fun)
        bound = float(getattr(res, "mip_dual_bound", value)) if nb else value
        if not math.isfinite(bound):
            bound = value
        new_mask = mask.copy()
        if nb:
            new_mask[free] = (res.x[n : n + nb] < 0.5).astype(float)
        return bound, value, res.x[:n], new_mask, nb


@dataclass(frozen=True)
class ViolationResult:
    """Outcome of `minimise_violation`: the point ``w`` reached, its branch ``mask`` (1
    where ``G_i`` is the zero side), its measure ``violation`` and, where the LPEC found
    no descent from a positive value, the ``certificate``."""

    w: np.ndarray
    mask: np.ndarray
    violation: float
    certificate: InfeasibilityCertificate | None
    nlps: int
    lpecs: int
    iterations: int
    nlp_time: float
    lpec_time: float


class _Count(TypedDict):
    """The work of one `minimise_violation` (fields of `ViolationResult`)."""

    nlps: int
    lpecs: int
    iterations: int
    nlp_time: float
    lpec_time: float


def minimise_violation(
    mpcc: Mpcc,
    w0: np.ndarray,
    p: np.ndarray,
    *,
    nlp: ViolationNlp | None = None,
    lpec: ViolationLpec | None = None,
    deadline: float = math.inf,
    rho: float = 1e-1,
    rho_min: float = 1e-6,
    max_lpec: int = 10,
    descent_tol: float = 1e-6,
    descent_abs: float = 1e-9,
    zero_tol: float = 1e-9,
    feasible_tol: float = 0.0,
    bound_tol: float = 0.0,
    max_iter: int | None = None,
) -> ViolationResult:
    """Decrease the l1 violation ``psi`` from ``w0`` by branch NLPs and LPECs (module docstring).

    The NLP of ``w0``'s cheapest branch first; then, while ``psi > zero_tol``,
    the LPEC at the point over ``||d||_inf <= rho``: no decrease (its dual
    bound ``>= psi * (1 - descent_tol)``) certifies the point; a decrease names
    a branch whose NLP starts from ``w + d`` and is taken if it lowers ``psi``
    by as much
    (``rho`` reset), else ``rho`` shrinks by 10 down to ``rho_min``. At most
    ``max_lpec`` LPECs; nothing past ``deadline`` (``time.perf_counter()``).
    ``psi <= zero_tol``, or no single violation above ``feasible_tol``, means a
    feasible point up to the NLP's accuracy: no certificate, the caller takes
    the point (its branch NLP makes it exactly complementary). (A sum of a
    hundred slacks each at IPOPT's tolerance is ~1e-8: no evidence of anything.)
    ``bound_tol``: the box of ``nlp`` and ``lpec`` where they are built here
    (module docstring); given ones keep theirs, which the certificate names.
    ``descent_abs``: decreases below it are IPOPT's accuracy, not descent (its
    ``tol`` 1e-10 leaves each slack of the measure about that far above zero).
    """
    nlp = ViolationNlp(mpcc, bound_tol=bound_tol) if nlp is None else nlp
    lpec = ViolationLpec(mpcc, bound_tol=nlp.bound_tol) if lpec is None else lpec
    count: _Count = {"nlps": 0, "lpecs": 0, "iterations": 0, "nlp_time": 0.0, "lpec_time": 0.0}
    last_status = "none"

    def branch_nlp(w_start: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, float]:
        nonlocal last_status
        t0 = time.perf_counter()
        w, last_status, iterations = nlp.solve(
            w_start, p, mask, deadline=deadline, max_iter=max_iter
        )
        count["nlps"] += 1
        count["iterations"] += iterations
        count["nlp_time"] += time.perf_counter() - t0
        return w, l1_violation(mpcc, w, p)[0]

    w = np.clip(np.asarray(w0, dtype=float), nlp.lbw, nlp.ubw)
    psi, mask, _ = l1_violation(mpcc, w, p)
    w_b, psi_b = branch_nlp(w, mask)
    if psi_b <= psi:  # IPOPT may end worse than it started (stopped early)
        w, psi = w_b, psi_b
    rho0 = rho
    certificate = None

    def done() -> ViolationResult:
        return ViolationResult(w, l1_violation(mpcc, w, p)[1], psi, certificate, **count)

    def largest(w: np.ndarray) -> float:
        return float(max(mpcc.constraint_violation(w, p), mpcc.complementarity_residual(w, p)))

    while psi > zero_tol and count["lpecs"] < max_lpec and rho >= rho_min:
        if largest(w) <= feasible_tol:
            break
        remaining = deadline - time.perf_counter()
        if remaining <= 0:
            break
        t0 = time.perf_counter()
        out = lpec.solve(w, p, rho, time_limit=min(remaining, 30.0))
        count["lpecs"] += 1
        count["lpec_time"] += time.perf_counter() - t0
        if out is None:
            break  # the MILP was not solved to optimality: no evidence
        bound, _value, d, new_mask, n_tied = out
        if bound >= psi * (1.0 - descent_tol) - descent_abs:
            certificate = InfeasibilityCertificate(
                violation=psi,
                max_violation=largest(w),
                lpec_bound=bound,
                rho=rho,
                descent_tol=descent_tol,
                descent_abs=descent_abs,
                n_tied=n_tied,
                nlps=count["nlps"],
                lpecs=count["lpecs"],
                nlp_status=last_status,
                bound_tol=nlp.bound_tol,
            )
            break
        if time.perf_counter() >= deadline:
            break
        w_new, psi_new = branch_nlp(w + d, new_mask)
        if psi_new < psi * (1.0 - descent_tol) - descent_abs:
            w, psi, rho = w_new, psi_new, rho0
        else:
            rho *= 0.1
    return done()


def _largest_partial(mpcc: Mpcc, w: np.ndarray, p: np.ndarray, mask: np.ndarray, k: int) -> float:
    """Largest violation at ``w`` with pairs ``< k`` on the branch ``mask``, the rest free."""
    g = mpcc.constraint_values(w, p)
    G, H = mpcc.complementarity_values(w, p)
    cost_G, cost_H = _pair_costs(G, H)
    fixed = np.where(mask[:k] > 0.5, cost_G[:k], cost_H[:k])
    signs = np.maximum(np.maximum(-G[k:], -H[k:]), 0.0)
    rows = np.maximum(mpcc.lbg - g, 0.0) + np.maximum(g - mpcc.ubg, 0.0)
    return float(max(rows.max(initial=0.0), fixed.max(initial=0.0), signs.max(initial=0.0)))


@dataclass
class _Node:
    """A node of `dive`: pair ``k`` is fixed next, from the point ``w`` on the branch
    ``mask``; ``choices`` its branches left to try (``None``: not ordered yet)."""

    k: int
    w: np.ndarray
    mask: np.ndarray
    choices: list[float] | None = None


def dive(
    mpcc: Mpcc,
    w0: np.ndarray,
    p: np.ndarray,
    *,
    nlp: ViolationNlp,
    deadline: float = math.inf,
    feasible_tol: float = 1e-6,
    max_nodes: int | None = None,
) -> tuple[str, np.ndarray | None, np.ndarray | None, int]:
    """Search the branches depth first for a feasible one: ``(outcome, w, mask, nodes)``.

    A node fixes the branches of pairs ``0..k`` (pair ``k``'s cheaper side at
    its parent's point first) and leaves the others ``G, H >= 0`` only; its
    violation NLP starts from the parent's point. A node with a violation
    above ``feasible_tol`` is pruned (up to the local nature of the NLP, no
    feasible branch lies below it); the box is ``nlp``'s (its ``bound_tol``).
    ``outcome``: ``"feasible"`` (a leaf within ``feasible_tol``, its point and
    branch), ``"exhausted"`` (every branch pruned) or ``"budget"``
    (``max_nodes`` NLPs, default ``4 n_comp + 8``, or the deadline reached
    first).
    """
    nc = mpcc.n_comp
    max_nodes = 4 * nc + 8 if max_nodes is None else max_nodes
    nodes = 0
    # Stack of [k, point, mask, choices left]: pair k is fixed next, from point.
    # The root: every pair free (only the signs), its point the children's start.
    w_root = np.clip(np.asarray(w0, dtype=float), nlp.lbw, nlp.ubw)
    mask_root = l1_violation(mpcc, w_root, p)[1]
    w_root, _, _ = nlp.solve(w_root, p, mask_root, deadline=deadline, free=np.ones(nc, bool))
    nodes = 1
    if _largest_partial(mpcc, w_root, p, mask_root, 0) > feasible_tol:
        return "exhausted", None, None, nodes  # the constraints alone, locally infeasible
    stack = [_Node(0, w_root, mask_root)]
    while stack:
        top = stack[-1]
        k, w_parent, mask, choices = top.k, top.w, top.mask, top.choices
        if k == nc:
            return "feasible", w_parent, mask, nodes
        if choices is None:
            G, H = mpcc.complementarity_values(w_parent, p)
            cost_G, cost_H = _pair_costs(G[k : k + 1], H[k : k + 1])
            first = 1.0 if cost_G[0] <= cost_H[0] else 0.0
            choices = top.choices = [first, 1.0 - first]
        if not choices:
            stack.pop()  # both branches of pair k pruned: back up
            continue
        if nodes >= max_nodes or time.perf_counter() >= deadline:
            return "budget", None, None, nodes
        child = mask.copy()
        child[k] = choices.pop(0)
        w, _, _ = nlp.solve(w_parent, p, child, deadline=deadline, free=np.arange(nc) > k)
        nodes += 1
        if _largest_partial(mpcc, w, p, child, k + 1) > feasible_tol:
            continue
        if k + 1 == nc:
            # A feasible leaf, complementary to the slacks' accuracy (~1e-9):
            # its zero sides made exact by the NLP with them hard.
            w_hard, _, _ = nlp.solve(w, p, child, deadline=deadline, hard=True)
            nodes += 1
            if _largest_partial(mpcc, w_hard, p, child, nc) <= feasible_tol:
                w = w_hard
        stack.append(_Node(k + 1, w, child))
    return "exhausted", None, None, nodes
