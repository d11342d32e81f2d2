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

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from fesd.mpcc import ipopt_stats
from fesd.mpcc.deadline import Deadline
from fesd.mpcc.equalities import EqualityRank, excess
from fesd.mpcc.guard import guarded_nlpsol
from fesd.mpcc.problem import Mpcc
from fesd.mpcc.sides import bound_anchors, separable_support, side_floors, side_structure
from fesd.numeric import NumericFunction

if TYPE_CHECKING:
    import scipy.sparse as sp

    from fesd.mpcc.homotopy import HomotopyOptions

__all__ = [
    "BranchDerivative",
    "BranchNewton",
    "BranchNlp",
    "BranchSolution",
    "NEAR_START",
    "branch_by_trend",
    "branch_ipopt",
    "branch_of",
    "bound_anchors",
    "separable_support",
    "side_floors",
]

#: Violation of an equality dropped as dependent above which a branch solution is
#: infeasible: a hundred times IPOPT's tolerance of the branch NLP (1e-10), which
#: the kept equalities meet, as the dropped ones do where they truly depend on them.
_DROPPED_TOL = 1e-8

# Branch systems with up to this many unknowns use dense linear algebra:
# faster than sparse factorisations there, and below the sizes at which
# OpenBLAS starts threads, whose start-up dominates (and on a loaded machine
# explodes, measured 0.2 ms -> 185 ms for n = 150) for small matrices.
_DENSE_MAX = 96


#: IPOPT tolerance of a branch NLP at most: its solution is the one returned.
_BRANCH_TOL = 1e-10

#: IPOPT options of an NLP started next to its solution (a relaxed solution, an
#: LPEC step): IPOPT's defaults (barrier 0.1, bound push 1e-2) would first move
#: it back to the centre; on degenerate branches it then stalls there with a
#: violation above the tolerance, where from the near start it stays feasible.
NEAR_START = {
    "mu_init": 1e-6,
    "bound_push": 1e-8,
    "bound_frac": 1e-8,
    "slack_bound_push": 1e-8,
    "slack_bound_frac": 1e-8,
}


def branch_ipopt(options: HomotopyOptions, *, near_start: bool = False) -> dict[str, object]:
    """IPOPT options of a `BranchNlp` solved after a homotopy with ``options``: its
    iteration and time limits, its NLP tolerance but at most 1e-10 (the branch's
    solution is the one returned), and `NEAR_START` if ``near_start``."""
    ipopt: dict[str, object] = {
        "tol": min(options.nlp_tol, _BRANCH_TOL),
        "max_iter": options.max_iter,
        "max_cpu_time": options.max_cpu_time,
    }
    return {**ipopt, **NEAR_START} if near_start else ipopt


@dataclass(frozen=True)
class BranchSolution:
    """Outcome of a branch solve: ``accepted`` iff the point is MPCC-feasible."""

    w: np.ndarray
    accepted: bool
    iterations: int
    residual: float
    sign_violation: float
    message: str
    #: Whether Newton stopped at an iterate where the residual is not finite
    #: (``w`` is that iterate).
    nonfinite: bool = False


@dataclass(frozen=True)
class BranchDerivative:
    """Derivative of a branch solution with respect to the parameters (`BranchNewton.derivative`).

    ``dw`` has one column per seed direction. ``residual`` is the largest
    residual of the linearised branch system at ``dw`` relative to its
    right-hand side: zero (to rounding) where the solution is a smooth
    function of the parameters; a positive value means that no direction of
    the free variables keeps every branch equation satisfied (the point is
    a nonsmooth one, such as a switch exactly on a boundary), and ``dw`` is
    the least-squares compromise. ``rank_deficient``: the free variables
    are not determined by the linearised system (the solution is not
    locally unique); ``dw`` is then the minimum-norm solution.
    """

    dw: np.ndarray
    residual: float
    rank_deficient: bool


def branch_of(mpcc: Mpcc, w: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The branch a point suggests: 1 where ``G_i`` is the smaller side (taken as zero)."""
    G, H = mpcc.complementarity_values(w, p)
    return (G <= H).astype(float)


#: A side that kept more than this fraction of its value between two homotopy
#: iterates is taken as staying positive; the zero side shrinks with sigma.
_KEPT = 0.9


def branch_by_trend(mpcc: Mpcc, w_before: np.ndarray, w: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The branch two consecutive homotopy iterates suggest: 1 where ``G_i`` is zero.

    The smaller side is not always the zero one: a multiplier that is
    genuinely small (a switching function barely away from zero over a
    short element) can be smaller than a weight that is still shrinking
    with the relaxation. Which side shrinks does not depend on their
    scales: where exactly one side shrank (kept at most ``_KEPT`` of its
    value) and the other did not, the shrinking one is taken as zero;
    elsewhere the smaller one, as in `branch_of`.
    """
    G0, H0 = mpcc.complementarity_values(w_before, p)
    G, H = mpcc.complementarity_values(w, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        kept_G = np.where(G0 > 0, G / G0, 1.0)
        kept_H = np.where(H0 > 0, H / H0, 1.0)
    mask = (G <= H).astype(float)
    mask[(kept_G <= _KEPT) & (kept_H > _KEPT)] = 1.0
    mask[(kept_H <= _KEPT) & (kept_G > _KEPT)] = 0.0
    return mask


class BranchNlp:
    """The MPCC on one branch as a smooth NLP (the tightened NLP), solved by IPOPT.

    Zero sides that are combinations of nonnegative variables fix those
    variables to zero through their bounds; other zero sides, and the
    caller's ``switchable`` equalities that a branch turns on, are imposed
    through slack variables ``s = expr`` whose bounds are ``[0, 0]`` when on
    and free when off. So the NLP is built once and every branch is just a
    change of bounds. A solution is exactly complementary and, where the
    branch is the right one, a stationary point of the MPCC (B-stationarity
    is not verified).

    Parameters
    ----------
    switchable : SX, optional
        Expressions in ``(w, p)`` that `solve` may require to vanish.
    """

    def __init__(
        self,
        mpcc: Mpcc,
        ipopt_options: dict | None = None,
        switchable: ca.SX | None = None,
    ) -> None:
        self.mpcc = mpcc
        self._support_G, self._anchor_G = side_structure(mpcc, mpcc.G)
        self._support_H, self._anchor_H = side_structure(mpcc, mpcc.H)
        # Slacks: non-separable G entries, non-separable H entries, then switchable.
        self._G_rows = [i for i, s in enumerate(self._support_G) if s is None]
        self._H_rows = [i for i, s in enumerate(self._support_H) if s is None]
        extra = switchable if switchable is not None else ca.SX(0, 1)
        self._n_switchable = int(extra.numel())
        expr = ca.vertcat(
            mpcc.G[self._G_rows] if self._G_rows else ca.SX(0, 1),
            mpcc.H[self._H_rows] if self._H_rows else ca.SX(0, 1),
            extra,
        )
        n_s = int(expr.numel())
        slack = ca.SX.sym("slack", n_s)
        self._slack_values = NumericFunction(ca.Function("slack0", [mpcc.w, mpcc.p], [expr]))
        ipopt = {**ipopt_stats.EXACT_NLP, **(ipopt_options or {})}
        # Stops the solve at the caller's deadline (see `Deadline`).
        self._deadline = Deadline(
            "branch_deadline", mpcc.n_w + n_s, int(mpcc.g.numel()) + n_s, int(mpcc.p.numel())
        )
        x, g = ca.vertcat(mpcc.w, slack), ca.vertcat(mpcc.g, slack - expr)
        # Finds the equalities to drop where a branch has more than variables.
        self._rank = EqualityRank(x, mpcc.p, g)
        # Guarded: a NaN or Inf in f or g stops IPOPT at once, without CasADi's warnings.
        self._solver = guarded_nlpsol(
            "branch_nlp",
            {"x": x, "p": mpcc.p, "f": mpcc.f, "g": g},
            {
                "print_time": False,
                "error_on_fail": False,
                "iteration_callback": self._deadline,
                "ipopt": ipopt,
            },
        )
        self._lbg = np.concatenate([mpcc.lbg, np.zeros(n_s)])
        self._ubg = np.concatenate([mpcc.ubg, np.zeros(n_s)])
        self._n_slack = n_s

    def solve(
        self,
        w0: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        *,
        switched_on: np.ndarray | None = None,
        both: np.ndarray | None = None,
        deadline: float = math.inf,
        max_iter: int | None = None,
        fixed: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, str, int]:
        """Solve the branch ``mask`` (1 where ``G_i`` is zero) from ``w0``.

        ``fixed`` ``(indices, values)``: variables of ``w`` held at these values
        (by their bounds) in this solve.

        ``switched_on`` (bool per switchable expression) selects which of
        them must vanish; ``both`` (bool per pair) makes both sides zero (the
        tightened NLP of biactive pairs); ``deadline`` (``time.perf_counter()``
        seconds) stops IPOPT (status ``"User_Requested_Stop"``), and so does
        ``max_iter`` (iterations, below the solver's own limit). Returns ``(w,
        ipopt_status, iterations)``; the multipliers are in `last_multipliers`.
        """
        self._deadline.until(deadline, max_iter)
        self._deadline.stop_on(self._solver.record)
        mpcc = self.mpcc
        lbw, ubw = mpcc.lbw.copy(), mpcc.ubw.copy()
        if fixed is not None:
            lbw[fixed[0]] = ubw[fixed[0]] = fixed[1]
        zero_G, zero_H = mask > 0.5, mask <= 0.5
        # A side whose least value is positive (data, or data plus nonnegative
        # variables) cannot be made zero: the other side must be.
        floor_G, floor_H = side_floors(mpcc, (self._anchor_G, self._anchor_H), p)
        flip_G = zero_G & (floor_G > 0)
        flip_H = zero_H & (floor_H > 0)
        zero_G, zero_H = (zero_G & ~flip_G) | flip_H, (zero_H & ~flip_H) | flip_G
        if both is not None:
            zero_G, zero_H = zero_G | both, zero_H | both
        sides = (
            (self._support_G, self._anchor_G, zero_G),
            (self._support_H, self._anchor_H, zero_H),
        )
        for supports, anchors, zero in sides:
            for i in np.flatnonzero(zero):
                support, anchor = supports[i], anchors[i]
                if support and anchor is not None:
                    lbw[support] = anchor[0]
                    ubw[support] = anchor[0]
        on = np.concatenate(
            [
                zero_G[self._G_rows],
                zero_H[self._H_rows],
                np.zeros(self._n_switchable, bool) if switched_on is None else switched_on,
            ]
        ).astype(bool)
        lbs = np.where(on, 0.0, -np.inf)
        ubs = np.where(on, 0.0, np.inf)
        (s0,) = self._slack_values(w0, p)
        x0 = np.concatenate([np.clip(w0, lbw, ubw), np.clip(s0, lbs, ubs)])
        lbx, ubx = np.concatenate([lbw, lbs]), np.concatenate([ubw, ubs])
        lbg, ubg = self._lbg, self._ubg
        dropped = np.zeros(0, dtype=int)
        if excess(lbx, ubx, lbg, ubg) > 0:
            # More equalities than variables (a degenerate branch: both sides of
            # biactive pairs, pairs sharing variables): IPOPT sees only the
            # independent ones, and the others are checked at the solution.
            dropped = self._rank.dependent(x0, p, lbx, ubx, lbg, ubg)
            lbg, ubg = lbg.copy(), ubg.copy()
            lbg[dropped], ubg[dropped] = -np.inf, np.inf
        sol = self._solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        st = self._solver.stats()
        x_sol = np.asarray(sol["x"], dtype=float).ravel()
        w = x_sol[: mpcc.n_w]
        lam_x = np.asarray(sol["lam_x"], dtype=float).ravel()
        #: Multipliers of the last solve: bounds of ``w``, of the slacks, and of ``g``.
        self.last_multipliers = (lam_x[: mpcc.n_w], lam_x[mpcc.n_w :], sol["lam_g"])
        status = str(st.get("return_status", "unknown"))
        if self._solver.nonfinite is not None:
            # Stopped by the guard, not by the deadline: say so in IPOPT's own words.
            status = "Invalid_Number_Detected"
        elif self._rank.violation(x_sol, p, dropped, self._lbg[dropped]) > _DROPPED_TOL:
            # Dependent at the start only: the solution breaks a dropped equality.
            status = "Infeasible_Problem_Detected"
        return w, status, ipopt_stats.iterations(st)

    def branch_at(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The branch a point suggests, with no variable fixed to zero that need not be.

        Pair by pair the smaller side is taken as zero (as `branch_of`), but
        the most decisive pairs (largest larger side) go first, and a pair
        one of whose sides is already zero through variables fixed for
        earlier pairs keeps that side. Pairs share variables (cross
        complementarity pairs one multiplier with every weight of an
        element); chosen pair by pair, a variable with a small partner in
        one pair and a large one in another would be fixed together with
        its small partner, which leaves fewer unknowns than equations.
        Returns 1 where ``G_i`` is zero.
        """
        G, H = self.mpcc.complementarity_values(w, p)
        # Variables held at a bound by the pairs decided so far, and where.
        held: dict[int, float] = {}
        mask = np.zeros(G.size)

        def fixed(support: list[int] | None, anchor: np.ndarray | None) -> bool:
            # The side is zero already: each of its variables held where it vanishes.
            if not support or anchor is None:
                return False
            return all(held.get(j) == v for j, v in zip(support, anchor[0], strict=True))

        def hold(support: list[int] | None, anchor: np.ndarray | None) -> None:
            if support and anchor is not None:
                held.update(zip(support, anchor[0].tolist(), strict=True))

        for i in np.argsort(-np.maximum(G, H), kind="stable"):
            s_G, s_H = self._support_G[i], self._support_H[i]
            a_G, a_H = self._anchor_G[i], self._anchor_H[i]
            if fixed(s_G, a_G) or (not fixed(s_H, a_H) and G[i] <= H[i]):
                mask[i] = 1.0
                hold(s_G, a_G)
            else:
                hold(s_H, a_H)
        return mask

    def side_multipliers(self, both: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """MPCC multipliers ``(nu_G, nu_H)`` of the pairs in ``both`` after a tightened solve.

        With ``L = f - nu_G^T G - nu_H^T H + ...``: a side fixed through the
        bound of a single variable has ``nu = -lam_x`` of it, a side imposed
        through a slack ``-lam`` of the slack. ``None`` if a side is a sum of
        several variables, whose bound multipliers do not give the side's.
        """
        lam_w, lam_s, _ = self.last_multipliers
        slack_of = {("G", i): k for k, i in enumerate(self._G_rows)}
        slack_of.update({("H", i): len(self._G_rows) + k for k, i in enumerate(self._H_rows)})
        out = []
        sides = (("G", self._support_G, self._anchor_G), ("H", self._support_H, self._anchor_H))
        for name, supports, anchors in sides:
            nu = np.empty(int(np.count_nonzero(both)))
            for k, i in enumerate(np.flatnonzero(both)):
                support, anchor = supports[i], anchors[i]
                if support is None or anchor is None:
                    nu[k] = -lam_s[slack_of[(name, int(i))]]
                elif len(support) == 1:
                    # The side is c (w - anchor): its multiplier is the bound's over c.
                    nu[k] = -lam_w[support[0]] / anchor[1][0]
                else:
                    return None
            out.append(nu)
        return out[0], out[1]


class BranchNewton:
    """Gauss–Newton on ``[g_eq(w) = 0, m * G(w) = 0, (1 - m) * H(w) = 0]``.

    Built once per `Mpcc`; the branch mask ``m`` (1 where ``G_i`` is the zero
    side) is a function argument, so changing the branch costs nothing.
    Variables fixed by equal bounds are held fixed. Sparse direct linear
    algebra; meant for the small MPCCs of single simulation steps.

    Parameters
    ----------
    tol : float
        Accept when the infinity norm of the residual is below ``tol``.
    sign_tol : float
        Allowed negativity of free sides, bounds and inequalities.
    comp_tol : float
        Allowed complementarity residual ``max_i min(|G_i|, |H_i|)``. Only
        pairs with a side fixed by data (multipliers of a given initial
        state) can leave one; the MPCC's own tolerance is the right bound.
    max_iter : int
        Iteration limit.
    """

    def __init__(
        self,
        mpcc: Mpcc,
        *,
        tol: float = 1e-12,
        sign_tol: float = 1e-10,
        comp_tol: float = 1e-9,
        max_iter: int = 12,
    ) -> None:
        self.mpcc = mpcc
        self.tol, self.sign_tol, self.max_iter = tol, sign_tol, max_iter
        self.comp_tol = comp_tol
        eq = np.flatnonzero(mpcc.lbg == mpcc.ubg)
        ineq = np.flatnonzero(mpcc.lbg < mpcc.ubg)
        self._eq_rhs = mpcc.lbg[eq]
        self._ineq = ineq
        # Per pair and side: the variables a zero side forces to zero (None if
        # the side is not a nonnegative combination of variables).
        self._zero_support = (side_structure(mpcc, mpcc.G), side_structure(mpcc, mpcc.H))
        mask = ca.SX.sym("mask", mpcc.n_comp)
        g_eq = mpcc.g[eq.tolist()] if eq.size else ca.SX(0, 1)
        r = ca.vertcat(g_eq, self._zero_rows(mask))
        J = ca.jacobian(r, mpcc.w)
        g_ineq = mpcc.g[ineq.tolist()] if ineq.size else ca.SX(0, 1)
        # One evaluation gives the Newton system and everything acceptance checks.
        self._branch_fn = ca.Function(
            "branch", [mpcc.w, mpcc.p, mask], [r, J, g_ineq, mpcc.G, mpcc.H]
        )
        self._evaluate = NumericFunction(
            self._branch_fn,
            sparse=() if mpcc.n_w <= _DENSE_MAX else (1,),
        )
        self._free_default = mpcc.lbw < mpcc.ubw
        # The system and its mask symbol, for the parametric derivative (built on first use).
        self._system = (r, mask)
        self._derivative_fn: NumericFunction | None = None
        # Branches recur from step to step: remember what each one forces to zero.
        self._forced_zero_cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        # Pairs with a side that is not a combination of variables (`branch_key`).
        self._rowed_pairs: np.ndarray | None = None
        self._rhs = np.concatenate([self._eq_rhs, np.zeros(int(r.numel()) - eq.size)])

    def _zero_rows(self, mask: ca.SX) -> ca.SX:
        """Rows that make the zero side of every pair vanish.

        A side that is a nonnegative combination of nonnegative variables
        (plus data), such as a sum of multipliers, is zero only if each of
        those variables is: it contributes one row per variable. A variable
        forced to zero by several pairs gets a single row (weighted by the
        largest of their 0/1 masks), which keeps branch systems square.
        Other sides contribute themselves.
        """
        mpcc = self.mpcc
        # Keyed by variable and the bound it is held at (a step alpha is held
        # at 0 by one pair and at 1 by another: two different rows).
        per_variable: dict[tuple[int, float], list[ca.SX]] = {}
        rows: list[ca.SX] = []
        sides = ((mpcc.G, mask), (mpcc.H, 1 - mask))
        for (side, weight), (supports, anchors) in zip(sides, self._zero_support, strict=True):
            for i, (support, anchor) in enumerate(zip(supports, anchors, strict=True)):
                if support is None or anchor is None:
                    rows.append(weight[i] * side[i])
                else:
                    for j, value in zip(support, anchor[0], strict=True):
                        per_variable.setdefault((j, float(value)), []).append(weight[i])
        # Rows per variable: zero in the Newton system of any branch (the variable
        # is held where its weight is 1, the row vanishes where it is 0).
        self._n_side_rows = len(rows)
        for (j, value), weights in per_variable.items():
            combined = weights[0]
            for wt in weights[1:]:
                combined = ca.fmax(combined, wt)
            rows.append(combined * (mpcc.w[j] - value))
        return ca.vertcat(*rows) if rows else ca.SX(0, 1)

    def mask_from(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        return branch_of(self.mpcc, w, p)

    def branch_key(self, mask: np.ndarray) -> bytes:
        """What the branch system of ``mask`` depends on, as bytes: branches with the
        same key have the same system (`branch_function` of one solves all).

        The variables the branch holds and their values, and the mask where a
        side is not a combination of variables (its row is ``mask * side``). A
        pair whose zero side is data (a multiplier of the given initial state)
        adds nothing to the system: masks differing there are one branch.
        """
        zero, values = self._forced_zero(mask)
        order = np.argsort(zero, kind="stable")
        if self._rowed_pairs is None:
            rowed = [
                sg is None or sh is None
                for sg, sh in zip(self._zero_support[0][0], self._zero_support[1][0], strict=True)
            ]
            self._rowed_pairs = np.asarray(rowed, dtype=bool)
        return b"".join(
            [
                zero[order].astype(np.int64).tobytes(),
                values[order].tobytes(),
                (mask[self._rowed_pairs] > 0.5).tobytes(),
            ]
        )

    #: Outputs of `solve_function`, in order.
    SOLVE_OUTPUTS = ("w", "iterations", "residual", "violation", "comp", "accepted")

    def solve_function(self, fixed: np.ndarray | None = None) -> ca.Function:
        """`solve` of the branch a start point suggests, as one CasADi function.

        ``(w0, p) -> (w, iterations, residual, violation, comp, accepted)``
        (`SOLVE_OUTPUTS`): the branch is `mask_from` at ``w0``, the indices
        ``fixed`` keep their ``w0`` values, and the Newton iterations are
        unrolled, each skipped (a short-circuiting conditional) once an
        earlier one converged or stopped, so one call does the whole solve
        with no Python per iteration and can be compiled.

        Each Newton step solves the least-squares problem of `solve` through
        its augmented system ``[[I, A], [A^T, -P]] [s; d] = [-r; 0]``, ``A``
        the Jacobian in the free variables (other columns zero) and ``P``
        the diagonal of the held ones: square and of fixed sparsity for
        every branch, solved by a sparse QR factorisation (no pivoting
        needed, and conditioned like ``A``). Where ``A`` is square, this is
        the Newton step of `solve`; where the free variables are not
        determined (a singular system) the step is not finite and the solve
        stops unaccepted, so that the caller can fall back to `solve`
        (whose minimum-norm steps handle it). ``accepted`` is 1 exactly
        where `solve` would accept the result.
        """
        mpcc = self.mpcc
        n_w, n_p = mpcc.n_w, mpcc.n_p
        held = np.zeros(n_w, bool) if fixed is None else np.isin(np.arange(n_w), fixed)
        free_default = self._free_default & ~held
        # --- the branch, the variables it forces and the free ones (SX, once per start)
        w_s, p_s = mpcc.w, mpcc.p
        mask = ca.le(mpcc.G, mpcc.H) if mpcc.n_comp else ca.SX(0, 1)
        forced = [ca.SX(0)] * n_w
        value = [ca.SX(0)] * n_w
        zeros = (mask, 1 - mask)
        # In the order of `_forced_zero`: a later pair's bound value wins.
        for (supports, anchors), zero in zip(self._zero_support, zeros, strict=True):
            for i, (support, anchor) in enumerate(zip(supports, anchors, strict=True)):
                if not support or anchor is None:
                    continue
                for j, v in zip(support, anchor[0], strict=True):
                    value[j] = ca.if_else(zero[i], float(v), value[j])
                    forced[j] = ca.fmax(forced[j], zero[i])
        forced_v = ca.vertcat(*forced)
        w_start = ca.if_else(forced_v, ca.vertcat(*value), w_s)
        # if_else above is elementwise on SX vectors; free = default & not forced.
        free = ca.DM(free_default.astype(float)) * (1 - forced_v)
        start_fn = ca.Function("branch_start", [w_s, p_s], [w_start, mask, free])
        # --- one Newton step (SX): the augmented system and the residual
        m_s = ca.SX.sym("mask", mpcc.n_comp)
        f_s = ca.SX.sym("free", n_w)
        r, J, g_ineq, G, H = self._evaluate_symbolic(w_s, p_s, m_s)
        r = r - ca.DM(self._rhs)
        res = ca.mmax(ca.fabs(r)) if r.numel() else ca.SX(0)
        # The rows per variable (`_zero_rows`) vanish in A: left out of the system.
        n_r = self._eq_rhs.size + self._n_side_rows
        A = J[:n_r, :] @ ca.diag(f_s)
        K = A.T @ A + ca.diag(1 - f_s)
        kkt_fn = ca.Function("branch_kkt", [w_s, p_s, m_s, f_s], [res, K, -(A.T @ r[:n_r])])
        violation, comp, accepted = self._acceptance(w_s, res, g_ineq, G, H)
        check_fn = ca.Function("branch_check", [w_s, p_s, m_s], [res, violation, comp, accepted])
        # --- the iterations (MX): (w, iterations, stop) -> the same after one step
        w_m, p_m = ca.MX.sym("w", n_w), ca.MX.sym("p", n_p)
        mk, fr = ca.MX.sym("mask", mpcc.n_comp), ca.MX.sym("free", n_w)
        it, stop = ca.MX.sym("it"), ca.MX.sym("stop")
        res_k, K_k, rhs_k = kkt_fn(w_m, p_m, mk, fr)
        d = ca.solve(K_k, rhs_k, _LINEAR_SOLVER)
        finite = ca.logic_and(_finite(res_k), ca.mmin(_finite(d)) if n_w else 1)
        # A step that is not finite is not taken (`_newton_step` returns None).
        stepped_w = ca.if_else(finite, ca.if_else(fr, w_m + d, w_m), w_m)
        step_fn = ca.Function(
            "branch_step",
            [w_m, p_m, mk, fr, it, stop],
            [stepped_w, it + finite, ca.logic_not(finite)],
        )
        keep_fn = ca.Function("branch_keep", [w_m, p_m, mk, fr, it, stop], [w_m, it, ca.MX(1)])
        # Converged (or not finite): stop without a step; else take it.
        done_k = ca.logic_or(ca.le(res_k, self.tol), ca.logic_not(_finite(res_k)))
        try_fn = ca.Function.if_else("branch_try", keep_fn, step_fn)
        # (CasADi's stubs type the call's three outputs as one MX.)
        iter_fn = ca.Function(  # type: ignore[call-overload]
            "branch_iter",
            [w_m, p_m, mk, fr, it, stop],
            try_fn(done_k, w_m, p_m, mk, fr, it, stop),
        )
        skip_fn = ca.Function.if_else("branch_skip", keep_fn, iter_fn)
        w0, p = ca.MX.sym("w0", n_w), ca.MX.sym("p", n_p)
        w, m, f = start_fn(w0, p)
        count, halt = ca.MX(0), ca.MX(0)
        for _ in range(self.max_iter):
            w, count, halt = skip_fn(halt, w, p, m, f, count, halt)
        res_f, viol_f, comp_f, acc_f = check_fn(w, p, m)
        return ca.Function(
            "branch_solve",
            [w0, p],
            [w, count, res_f, viol_f, comp_f, acc_f],
            ["w0", "p"],
            list(self.SOLVE_OUTPUTS),
        )

    def branch_function(
        self,
        mask: np.ndarray,
        w_probe: np.ndarray,
        p_probe: np.ndarray,
        fixed: np.ndarray | None = None,
    ) -> ca.Function | None:
        """`solve` of the branch ``mask`` as one CasADi function, on its square system.

        ``(w0, p) -> SOLVE_OUTPUTS``, as `solve_function` but for one branch:
        the variables it forces are constants, the held ones (``fixed``, and
        those fixed by bounds) inputs, and the unknowns only the free ones;
        the rows are those of `solve`'s Newton system at ``(w_probe,
        p_probe)`` (the rows with a nonzero in a free column or a nonzero
        residual). Where these are as many as the unknowns, each Newton step
        is one sparse QR solve of that square system (the LU step of `solve`,
        to rounding); otherwise returns None (use `solve_function`). The
        row selection is checked at the solution: the residual of every row
        is below ``tol`` there, or the result is not accepted.
        """
        mpcc = self.mpcc
        n_w, n_p = mpcc.n_w, mpcc.n_p
        free_mask = self._free_default.copy()
        if fixed is not None:
            free_mask[fixed] = False
        zero, values = self._forced_zero(mask)
        free_mask[zero] = False
        free = np.flatnonzero(free_mask)
        w = np.array(w_probe, dtype=float)
        w[zero] = values
        r, J, *_ = self._evaluate(w, p_probe, mask)
        # A SciPy sparse matrix for a large system (no SciPy import for a dense one).
        J = J if isinstance(J, np.ndarray) else J.toarray()
        rows = np.flatnonzero(np.any(J[:, free] != 0.0, axis=1) | (r - self._rhs != 0.0))
        if rows.size != free.size or free.size == 0:
            return None
        # w as the free unknowns, the forced constants and the held inputs.
        wf = ca.SX.sym("wf", free.size)
        w0 = ca.SX.sym("w0", n_w)
        p = ca.SX.sym("p", n_p)
        forced = dict(zip(zero.tolist(), values.tolist(), strict=True))
        position = {j: k for k, j in enumerate(free.tolist())}
        w_full = ca.vertcat(
            *[
                wf[position[j]] if j in position else ca.SX(forced[j]) if j in forced else w0[j]
                for j in range(n_w)
            ]
        )
        r_s, J_s, g_ineq, G, H = self._branch_fn(w_full, p, ca.DM(mask))
        r_s = r_s - ca.DM(self._rhs)
        res = ca.mmax(ca.fabs(r_s)) if r_s.numel() else ca.SX(0)
        J_red = ca.jacobian(r_s[rows.tolist()], wf)
        system = ca.Function("branch_system", [wf, w0, p], [res, J_red, -r_s[rows.tolist()]])
        violation, comp, accepted = self._acceptance(w_full, res, g_ineq, G, H)
        check = ca.Function("branch_check", [wf, w0, p], [w_full, res, violation, comp, accepted])
        # --- the iterations (MX), as in `solve_function`
        x_m, w0_m, p_m = ca.MX.sym("wf", free.size), ca.MX.sym("w0", n_w), ca.MX.sym("p", n_p)
        it, stop = ca.MX.sym("it"), ca.MX.sym("stop")
        ins = [x_m, w0_m, p_m, it, stop]
        res_k, J_k, rhs_k = system(x_m, w0_m, p_m)
        d = ca.solve(J_k, rhs_k, "qr")
        finite = ca.mmin(_finite(d))
        step_fn = ca.Function(
            "branch_step",
            ins,
            [ca.if_else(finite, x_m + d, x_m), it + finite, ca.logic_not(finite)],
        )
        keep_fn = ca.Function("branch_keep", ins, [x_m, it, ca.MX(1)])
        done_k = ca.logic_or(ca.le(res_k, self.tol), ca.logic_not(_finite(res_k)))
        try_fn = ca.Function.if_else("branch_try", keep_fn, step_fn)
        # (CasADi's stubs type the call's three outputs as one MX.)
        iter_fn = ca.Function("branch_iter", ins, try_fn(done_k, *ins))  # type: ignore[call-overload]
        skip_fn = ca.Function.if_else("branch_skip", keep_fn, iter_fn)
        w0_in, p_in = ca.MX.sym("w0", n_w), ca.MX.sym("p", n_p)
        x = w0_in[free.tolist()]
        count, halt = ca.MX(0), ca.MX(0)
        for _ in range(self.max_iter):
            x, count, halt = skip_fn(halt, x, w0_in, p_in, count, halt)
        w_f, res_f, viol_f, comp_f, acc_f = check(x, w0_in, p_in)
        return ca.Function(
            "branch_solve",
            [w0_in, p_in],
            [w_f, count, res_f, viol_f, comp_f, acc_f],
            ["w0", "p"],
            list(self.SOLVE_OUTPUTS),
        )

    def _acceptance(self, w, res, g_ineq, G, H) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Sign violation, complementarity residual and acceptance (as in `solve`)."""
        mpcc = self.mpcc
        lb, ub = mpcc.lbg[self._ineq], mpcc.ubg[self._ineq]
        parts = [
            ca.fmax(ca.DM(mpcc.lbw) - w, 0),
            ca.fmax(w - ca.DM(mpcc.ubw), 0),
            ca.fmax(ca.DM(lb) - g_ineq, 0),
            ca.fmax(g_ineq - ca.DM(ub), 0),
            ca.fmax(-G, 0),
            ca.fmax(-H, 0),
        ]
        parts = [v for v in parts if v.numel()]
        violation = ca.fmax(ca.mmax(ca.vertcat(*parts)), 0) if parts else ca.SX(0)
        comp = ca.fmax(ca.mmax(ca.fmin(ca.fabs(G), ca.fabs(H))), 0) if G.numel() else ca.SX(0)
        accepted = ca.logic_and(
            ca.logic_and(ca.le(res, self.tol), ca.le(violation, self.sign_tol)),
            ca.le(comp, self.comp_tol),
        )
        return violation, comp, accepted

    def _evaluate_symbolic(self, w: ca.SX, p: ca.SX, mask: ca.SX) -> list[ca.SX]:
        """``[r, J, g_ineq, G, H]`` of the branch system at symbols ``w, p, mask``."""
        # CasADi's stubs type a call of a function of five outputs as one SX: it
        # returns the five.
        return self._branch_fn(w, p, mask)  # type: ignore[return-value]

    def solve(
        self,
        w0: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        *,
        fixed: np.ndarray | None = None,
    ) -> BranchSolution:
        """Solve the branch ``mask`` from ``w0``; indices in ``fixed`` keep their ``w0`` value.

        Variables that the branch forces to zero are set to zero and taken
        out of the unknowns: their rows then vanish, and so does every other
        row that only restates them (an exit condition ``xi * theta = 0``
        with ``theta`` zero, say), which keeps the Newton system square.
        """
        w = np.array(w0, dtype=float)
        free_mask = self._free_default.copy()
        if fixed is not None:
            free_mask[fixed] = False
        zero, values = self._forced_zero(mask)
        w[zero] = values
        free_mask[zero] = False
        free = np.flatnonzero(free_mask)
        res_norm = np.inf
        iterations = 0
        nonfinite = False
        while True:
            r, J, g_ineq, G, H = self._evaluate(w, p, mask)
            r -= self._rhs
            res_norm = float(np.max(np.abs(r), initial=0.0))
            if res_norm <= self.tol or iterations == self.max_iter:
                break
            if not np.isfinite(res_norm):
                # An iterate where the equations are undefined (a model expression
                # not finite there): no Newton step is defined from it.
                nonfinite = True
                break
            step = _newton_step(J[:, free], r)
            if step is None:
                break
            w[free] += step
            iterations += 1
        violation = self._sign_violation(w, g_ineq, G, H)
        comp = float(np.max(np.minimum(np.abs(G), np.abs(H)), initial=0.0))
        accepted = res_norm <= self.tol and violation <= self.sign_tol and comp <= self.comp_tol
        if accepted:
            msg = "branch solution accepted"
        elif nonfinite:
            msg = f"the residual is not finite at Newton iterate {iterations}"
        elif res_norm > self.tol:
            msg = f"Newton did not converge (residual {res_norm:.1e})"
        else:
            msg = f"branch infeasible (sign violation {violation:.1e}, complementarity {comp:.1e})"
        return BranchSolution(
            w=w,
            accepted=accepted,
            iterations=iterations,
            residual=res_norm,
            sign_violation=max(violation, comp),
            message=msg,
            nonfinite=nonfinite,
        )

    def derivative(
        self,
        w: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        seeds: np.ndarray | None = None,
        *,
        fixed: np.ndarray | None = None,
    ) -> BranchDerivative:
        """Derivative of the branch solution ``w(p)`` by the implicit function theorem.

        At a solution of the branch system ``r(w, p) = 0`` (branch ``mask``,
        as in `solve`) the active set is fixed, so the free variables are a
        smooth function of ``p`` wherever the system's Jacobian in them has
        full column rank: ``J_w dw = -J_p dp``. One linear solve gives it
        for all seed directions at once.

        Parameters
        ----------
        w : ndarray, shape (n_w,)
            A solution of the branch system (e.g. `BranchSolution.w`).
        p : ndarray, shape (n_p,)
        mask : ndarray, shape (n_comp,)
            The branch, 1 where ``G_i`` is zero.
        seeds : ndarray, shape (n_p, k), optional
            Directions ``dp`` (default: the identity, the full Jacobian).
        fixed : array of int, optional
            Indices held fixed, as in `solve` (their derivative is zero).

        Returns
        -------
        BranchDerivative
            ``dw`` of shape (n_w, k); variables fixed by equal bounds, forced
            to zero by the branch or listed in ``fixed`` have zero rows.
        """
        if self._derivative_fn is None:
            r, mask_sym = self._system
            mpcc = self.mpcc
            self._derivative_fn = NumericFunction(
                ca.Function(
                    "branch_derivative",
                    [mpcc.w, mpcc.p, mask_sym],
                    [ca.jacobian(r, mpcc.w), ca.jacobian(r, mpcc.p)],
                ),
                keep_shape=True,
            )
        J_w, J_p = self._derivative_fn(w, p, mask)
        seeds = np.eye(self.mpcc.n_p) if seeds is None else np.asarray(seeds, dtype=float)
        if seeds.ndim != 2 or seeds.shape[0] != self.mpcc.n_p:
            raise ValueError(f"seeds: expected shape ({self.mpcc.n_p}, k), got {seeds.shape}")
        free_mask = self._free_default.copy()
        if fixed is not None:
            free_mask[fixed] = False
        free_mask[self._forced_zero(mask)[0]] = False
        free = np.flatnonzero(free_mask)
        A = J_w[:, free]
        rhs = -(J_p @ seeds)
        # Rows of the inactive side of each pair vanish identically.
        rows = np.flatnonzero(np.any(A != 0.0, axis=1) | np.any(rhs != 0.0, axis=1))
        A, rhs = A[rows], rhs[rows]
        dw = np.zeros((self.mpcc.n_w, seeds.shape[1]))
        if A.size == 0:
            return BranchDerivative(dw=dw, residual=0.0, rank_deficient=free.size > 0)
        sol, _, rank, _ = np.linalg.lstsq(A, rhs, rcond=None)
        scale = max(float(np.max(np.abs(rhs), initial=0.0)), 1.0)
        residual = float(np.max(np.abs(A @ sol - rhs), initial=0.0)) / scale
        dw[free] = sol
        return BranchDerivative(dw=dw, residual=residual, rank_deficient=rank < free.size)

    def _forced_zero(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the variables that the zero sides of branch ``mask`` hold at a
        bound, and those bound values (0 for a nonnegative variable)."""
        key = np.asarray(mask > 0.5).tobytes()
        cached = self._forced_zero_cache.get(key)
        if cached is not None:
            return cached
        out: dict[int, float] = {}
        zeros = (mask > 0.5, mask <= 0.5)
        for (supports, anchors), zero in zip(self._zero_support, zeros, strict=True):
            for i in np.flatnonzero(zero):
                support, anchor = supports[i], anchors[i]
                if support and anchor is not None:
                    out.update(zip(support, anchor[0].tolist(), strict=True))
        forced = (np.fromiter(out, dtype=int, count=len(out)), np.fromiter(out.values(), float))
        if len(self._forced_zero_cache) < 256:
            self._forced_zero_cache[key] = forced
        return forced

    def _sign_violation(
        self, w: np.ndarray, g_ineq: np.ndarray, G: np.ndarray, H: np.ndarray
    ) -> float:
        """Largest violation of bounds, inequalities and ``G, H >= 0``."""
        mpcc = self.mpcc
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


#: Sparse factorisation of the normal equations of compiled branch solves
#: (symmetric positive definite where the step is determined: no pivoting needed).
_LINEAR_SOLVER = "ldl"


def _finite(x: ca.MX) -> ca.MX:
    """1 where ``x`` is finite (neither infinite nor NaN), elementwise."""
    return ca.lt(ca.fabs(x), math.inf)


def _newton_step(J: np.ndarray | sp.spmatrix, r: np.ndarray) -> np.ndarray | None:
    """Solve ``J d = -r`` (least squares if not square); ``None`` if it breaks down."""
    # A SciPy sparse matrix otherwise (tested without importing SciPy, which
    # takes longer than `import fesd`; a dense system never needs it).
    dense = isinstance(J, np.ndarray)
    # LAPACK's least squares does not return on non-finite data (an infinite
    # derivative, say): no step is defined.
    values = J if dense else J.data
    if not (np.all(np.isfinite(values)) and np.all(np.isfinite(r))):
        return None
    if not dense:
        return _sparse_step(J, r)
    # Rows of the inactive side of each pair are identically zero: drop them.
    rows = np.flatnonzero(np.any(J != 0.0, axis=1) | (r != 0.0))
    J, r = J[rows], r[rows]
    step = None
    if J.shape[0] == J.shape[1]:
        try:
            step = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            step = None
    if step is None or not np.all(np.isfinite(step)):
        # Redundant rows or free directions: the minimum-norm least-squares step.
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
    return step if np.all(np.isfinite(step)) else None


def _sparse_step(J: sp.spmatrix, r: np.ndarray) -> np.ndarray | None:
    # SciPy on first use: its import is a large part of `import fesd`'s time.
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    from scipy.sparse.csgraph import structural_rank

    J = sp.csr_matrix(J)
    J.eliminate_zeros()
    rows = np.flatnonzero((np.diff(J.indptr) > 0) | (r != 0.0))
    J, r = J[rows], r[rows]
    step = None
    # A singular matrix goes to least squares before any factorisation: SuperLU's
    # one-shot solve runs its triangular solves on a singular factor (LAPACK
    # argument errors, and crashes), while a factorisation reports it.
    if J.shape[0] == J.shape[1] and structural_rank(J) == J.shape[0]:
        try:
            step = spla.splu(J.tocsc()).solve(-r)
        except RuntimeError:  # SuperLU: exactly singular
            step = None
    if step is None or not np.all(np.isfinite(step)):
        # Redundant rows (consistent, e.g. boundary conditions implied twice) or
        # free directions: the minimum-norm least-squares step, which LSQR
        # reaches from zero.
        step = spla.lsqr(J, -r, atol=1e-15, btol=1e-15, iter_lim=20 * J.shape[1])[0]
    return step if np.all(np.isfinite(step)) else None
