"""Branch systems: the MPCC with its active set fixed, solved by Newton's method.

For a branch (for every pair ``i`` the side that is zero), the MPCC's
equality constraints together with ``G_i = 0`` or ``H_i = 0`` form a smooth
system. When the active set is known (a simulation step in which nothing
switches, or a homotopy solution close to the end), a few Gauss–Newton
iterations solve it to machine precision — far cheaper than an NLP and with
exact complementarity. The point is accepted only if it is feasible for the
MPCC: residual below tolerance, bounds and inequalities satisfied, and the
free sides of all pairs nonnegative.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from fesd.mpcc.problem import Mpcc

__all__ = ["BranchNewton", "BranchSolution"]


@dataclass(frozen=True)
class BranchSolution:
    """Outcome of a branch solve: ``accepted`` iff the point is MPCC-feasible."""

    w: np.ndarray
    accepted: bool
    iterations: int
    residual: float
    sign_violation: float
    message: str


class BranchNewton:
    """Gauss–Newton on ``[g_eq(w) = 0, m * G(w) = 0, (1 - m) * H(w) = 0]``.

    Built once per `Mpcc`; the branch mask ``m`` (1 where ``G_i`` is the zero
    side) is a function argument, so changing the branch costs nothing.
    Variables fixed by equal bounds are held fixed. Dense linear algebra:
    meant for the small MPCCs of single simulation steps.

    Parameters
    ----------
    tol : float
        Accept when the infinity norm of the residual is below ``tol``.
    sign_tol : float
        Allowed negativity of free sides, bounds and inequalities.
    max_iter : int
        Iteration limit.
    """

    def __init__(
        self, mpcc: Mpcc, *, tol: float = 1e-12, sign_tol: float = 1e-10, max_iter: int = 12
    ) -> None:
        self.mpcc = mpcc
        self.tol, self.sign_tol, self.max_iter = tol, sign_tol, max_iter
        eq = np.flatnonzero(mpcc.lbg == mpcc.ubg)
        ineq = np.flatnonzero(mpcc.lbg < mpcc.ubg)
        self._eq_rhs = mpcc.lbg[eq]
        self._ineq = ineq
        mask = ca.SX.sym("mask", mpcc.n_comp)
        g_eq = mpcc.g[eq.tolist()] if eq.size else ca.SX(0, 1)
        r = ca.vertcat(g_eq, self._zero_rows(mpcc.G, mask), self._zero_rows(mpcc.H, 1 - mask))
        J = ca.jacobian(r, mpcc.w)
        self._residual = ca.Function("branch_r", [mpcc.w, mpcc.p, mask], [r, J])
        g_ineq = mpcc.g[ineq.tolist()] if ineq.size else ca.SX(0, 1)
        self._check = ca.Function("branch_check", [mpcc.w, mpcc.p], [g_ineq, mpcc.G, mpcc.H])
        self._free_default = mpcc.lbw < mpcc.ubw
        self._rhs = np.concatenate([self._eq_rhs, np.zeros(int(r.numel()) - eq.size)])

    def _zero_rows(self, side: ca.SX, weight: ca.SX) -> ca.SX:
        """Rows that make ``side`` zero where ``weight`` is 1.

        A side that is a nonnegative combination of nonnegative variables
        (plus data), such as a sum of multipliers, is zero only if each of
        those variables is: one row per variable keeps the system well posed.
        """
        mpcc = self.mpcc
        if side.numel() == 0:
            return ca.SX(0, 1)
        # Jointly in (w, p), so that coefficients depending on p also count as nonlinear.
        nonlinear = ca.which_depends(side, ca.vertcat(mpcc.w, mpcc.p), 2, True)
        jac = ca.jacobian(side, mpcc.w)
        J_csc = ca.DM(ca.Function("J", [mpcc.w, mpcc.p], [jac])(mpcc.w0, mpcc.p0))
        rows = []
        colidx, rowidx = J_csc.sparsity().get_ccs()
        support: list[list[tuple[int, float]]] = [[] for _ in range(int(side.numel()))]
        nz = np.asarray(J_csc.nonzeros(), dtype=float)
        for col in range(J_csc.size2()):
            for k in range(colidx[col], colidx[col + 1]):
                support[rowidx[k]].append((col, nz[k]))
        for i in range(int(side.numel())):
            vars_i = support[i]
            separable = (
                not nonlinear[i] and vars_i and all(c > 0 and mpcc.lbw[j] >= 0 for j, c in vars_i)
            )
            if separable:
                rows.extend(weight[i] * mpcc.w[j] for j, _ in vars_i)
            else:
                rows.append(weight[i] * side[i])
        return ca.vertcat(*rows)

    def mask_from(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The branch a point suggests: in each pair the smaller side is the zero side."""
        G, H = self.mpcc.complementarity_values(w, p)
        return (G <= H).astype(float)

    def solve(
        self,
        w0: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        *,
        fixed: np.ndarray | None = None,
    ) -> BranchSolution:
        """Solve the branch ``mask`` from ``w0``; indices in ``fixed`` keep their ``w0`` value."""
        w = np.array(w0, dtype=float)
        free_mask = self._free_default.copy()
        if fixed is not None:
            free_mask[fixed] = False
        free = np.flatnonzero(free_mask)
        res_norm = np.inf
        it = 0
        for it in range(1, self.max_iter + 1):
            r, J = self._residual(w, p, mask)
            r = np.asarray(r, dtype=float).ravel() - self._rhs
            res_norm = float(np.max(np.abs(r), initial=0.0))
            if res_norm <= self.tol:
                it -= 1
                break
            J = np.asarray(ca.DM(J).full())[:, free]
            step, *_ = np.linalg.lstsq(J, -r, rcond=None)
            if not np.all(np.isfinite(step)):
                break
            w[free] += step
        else:
            r, _ = self._residual(w, p, mask)
            res_norm = float(np.max(np.abs(np.asarray(r).ravel() - self._rhs), initial=0.0))
        violation = max(self._sign_violation(w, p), self.mpcc.complementarity_residual(w, p))
        accepted = res_norm <= self.tol and violation <= self.sign_tol
        if accepted:
            msg = "branch solution accepted"
        elif res_norm > self.tol:
            msg = f"Newton did not converge (residual {res_norm:.1e})"
        else:
            msg = f"branch infeasible (sign violation {violation:.1e})"
        return BranchSolution(
            w=w,
            accepted=accepted,
            iterations=it,
            residual=res_norm,
            sign_violation=violation,
            message=msg,
        )

    def _sign_violation(self, w: np.ndarray, p: np.ndarray) -> float:
        mpcc = self.mpcc
        g_ineq, G, H = (np.asarray(v, dtype=float).ravel() for v in self._check(w, p))
        lb, ub = mpcc.lbg[self._ineq], mpcc.ubg[self._ineq]
        parts = [
            np.maximum(mpcc.lbw - w, 0.0),
            np.maximum(w - mpcc.ubw, 0.0),
            np.maximum(lb - g_ineq, 0.0),
            np.maximum(g_ineq - ub, 0.0),
            np.maximum(-G, 0.0),
            np.maximum(-H, 0.0),
        ]
        return float(max((np.max(v, initial=0.0) for v in parts), default=0.0))
