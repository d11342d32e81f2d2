"""An active-set method for MPCCs: relaxation to find the branch, LPECs to leave it.

Our own implementation of the scheme of MPECopt (Nurkanović and Leyffer,
arXiv:2501.13835), in two phases:

* **Phase I** runs a relaxation homotopy only until a branch is clear: after
  each relaxed NLP whose complementarity residual is below
  ``identify_below``, it solves the branch NLP (BNLP) of the point's active
  set (once per branch); the first feasible, exactly complementary BNLP
  point ends it, whether or not IPOPT converged there. If none succeeds,
  the homotopy's own end point (or its BNLP) is taken; if that is not
  feasible either, a homotopy that gave up (an NLP failed after a single
  retry, not the homotopy's full ``max_retries``) is continued from its last
  solved NLP with its multipliers in shorter steps, then the fallback
  relaxations follow, and a feasibility LPEC projects onto a branch only
  near one or after the last relaxation. If Phase I still has no feasible
  point, the l1 constraint violation over the branches is minimised from its
  point and from Phase I's first relaxed points (`fesd.mpcc.infeasibility`):
  branch NLPs of the measure, and LPECs of it that either name a branch of
  lower violation or find none. A point of zero violation goes to Phase II;
  if every start ends at a positive value without descent, the least is the
  certificate of status ``"infeasible"`` (locally infeasible).
* **Phase II** checks B-stationarity of that point by an LPEC: the MPCC
  linearised at the point, over a trust region ``||d||_inf <= rho``, with the
  complementarity of the biactive pairs (and the nearly biactive ones) as
  binary choices, a small MILP solved by HiGHS (`scipy.optimize.milp`). A
  descent direction names a new branch: its BNLP is solved from the moved
  point (at most ``step_max_iter`` IPOPT iterations) and accepted if it is
  feasible and lowers the objective; otherwise the trust region shrinks.
  No descent certifies B-stationarity.

The final point is classified by the multipliers of its tightened NLP (both
sides of every biactive pair zero): ``"S"`` (all biactive multipliers
nonnegative), ``"M"``, ``"C"`` or ``"W"``, or ``"B"`` where the LPEC
certified it and the multipliers say less.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from fesd._validate import check_fraction, check_int, check_positive
from fesd.mpcc._quiet import quiet_stdout as _quiet_stdout
from fesd.mpcc.branch import BranchNlp, branch_of
from fesd.mpcc.homotopy import HomotopyOptions, HomotopySolver, MpccResult, PhaseStats
from fesd.mpcc.infeasibility import (
    BOUND_SHARE,
    ToleranceBranchNlp,
    ViolationLpec,
    ViolationNlp,
    dive,
    minimise_violation,
)
from fesd.mpcc.problem import Mpcc
from fesd.mpcc.relaxations import RELAXATIONS, grouped_pairs
from fesd.numeric import NumericFunction
from fesd.status import Status

__all__ = ["ActiveSetOptions", "ActiveSetSolver", "classify_stationarity"]

_IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
# Binaries of a feasibility LPEC at most (the pairs nearest to biactive).
_MAX_BINARIES = 200
# Absolute part of the branch-gap test (objectives at round-off level of 0).
_GAP_FLOOR = 1e-9
# Every branch NLP here starts next to its solution (a relaxed solution, an
# LPEC step): IPOPT's defaults (barrier 0.1, bound push 1e-2) would first move
# it back to the centre; on degenerate branches (DSCOB) it then stalls there
# with a violation above the tolerance, where from the near start it stays feasible.
_NEAR_START = {
    "mu_init": 1e-6,
    "bound_push": 1e-8,
    "bound_frac": 1e-8,
    "slack_bound_push": 1e-8,
    "slack_bound_frac": 1e-8,
}


@dataclass(frozen=True)
class ActiveSetOptions:
    """Options of the active-set method (those of its homotopy are `HomotopyOptions`).

    Parameters
    ----------
    start : str
        ``"homotopy"``: Phase I from ``w0`` by the relaxation homotopy.
        ``"given"``: ``w0`` is a guess of the solution (a simulated
        trajectory, say): its own branch NLP first, the homotopy only if that
        is infeasible; a feasible complementary ``w0`` goes to Phase II as is.
    fallback_relaxations : tuple of str
        Relaxations Phase I tries, in order, when the homotopy's relaxation
        (`HomotopyOptions.relaxation`) ends without a feasible complementary
        point; the elastic l-infinity mode recovers where the first NLP of
        plain Scholtes is infeasible, and ``"scholtes_grouped"`` where the
        Scholtes path of stage-wise pairs runs into a locally infeasible
        relaxation (NOSBENCH TIMF1D_004 STEP_3; its aggregated twin STEP_4
        is solved from the Scholtes path). ``"scholtes_grouped"`` is skipped
        on an MPCC without pairs that share a side when plain ``"scholtes"``
        runs too (it would be that homotopy again).
    retries_before_fallback : int
        Retries (`HomotopyOptions.max_retries`, at most) of every homotopy
        but the last one before Phase I moves on to the next relaxation. A
        homotopy whose NLPs keep failing at one ``sigma`` (IPOPT at its
        iteration limit again after each shorter step, DSCSP) rarely gets
        past it, and each retry costs as much as a fallback's whole path.
    resume_kappa : float or None
        A homotopy that gives up (an NLP failed again after its retries)
        without a feasible point is continued once from its last solved NLP,
        primal and dual, with ``sigma`` reduced by this factor per step and
        no retry, before the next relaxation starts from ``w0``. The retries start
        that point with fresh multipliers, from which IPOPT may fail where
        it succeeds warm (TFPOB STEP_3 at ``sigma = 1e-2``). ``None``: never.
    identify_below : float
        Phase I tries a branch NLP once the relaxed residual is below this
        (and again after each later NLP whose point names a branch not tried
        yet). On large NOSBENCH problems the last homotopy steps cost the
        most (IPOPT struggles as ``sigma -> 0``) while the branch is often
        clear from a residual of 1e-4: its BNLP ends Phase I far earlier.
    branch_gap : float
        A Phase I branch NLP ends the homotopy only if its objective exceeds
        the relaxed point's by at most ``branch_gap * |f| + 1e-9``: the
        relaxation's objective approaches the MPCC's from below, so a branch
        much dearer than the relaxed point it came from is likely the wrong
        one (on NOSBENCH dev, DSCSP_020 took a branch 3% dearer). Such a
        point is kept, the homotopy goes on, and Phase I returns the best
        point it found.
    look_ahead : int
        NLPs the homotopy goes on for after a branch passed the gap test;
        Phase I then returns the cheapest branch found. A later relaxed point
        can head for a cheaper local minimiser: on NOSBENCH CARTIM_035
        STEWART_4 the branch at residual 3e-4 gives 14.0 and the next Scholtes
        NLP's branch 13.33. Not once half the time limit has passed.
    biactive_tol : float
        A pair is biactive when both of its sides are below this.
    lpec_rho : float
        First trust-region radius of the LPEC (infinity norm of the step).
    lpec_rho_min : float
        Stop shrinking the trust region below this.
    max_lpec : int
        At most this many LPECs.
    step_max_iter : int
        IPOPT iterations at most of the branch NLP of an LPEC step (Phase
        II), and of the tightened NLP that classifies the final point. It
        starts from a point within the trust region of the current one; a
        step whose BNLP needs more (a degenerate branch, where IPOPT stalls
        until its own limit) is judged by the point it reached.
    descent_tol : float
        An LPEC value below ``-descent_tol * max(1, |f|)`` is a descent.
    constraint_tol : float
        Accepted constraint violation of a returned point.
    infeasibility_lpecs : int
        LPECs at most of the violation measure after a Phase I without a
        feasible point (`fesd.mpcc.infeasibility.minimise_violation`), per
        start; 0: the measure is not minimised and no infeasibility is certified.
    infeasibility_starts : int
        Starts of the measure besides Phase I's point: the first this many
        solved relaxed points of Phase I, loosest first. Phase I's point is
        where a relaxation path failed, often next to a stationary point of
        the measure with a positive value while a loose relaxation's point
        leads to a feasible branch (all six NOSBENCH RFB1S dev problems).
    """

    start: str = "homotopy"
    fallback_relaxations: tuple[str, ...] = ("scholtes_linf", "scholtes_grouped")
    retries_before_fallback: int = 1
    resume_kappa: float | None = 0.5
    identify_below: float = 1e-3
    branch_gap: float = 1e-4
    look_ahead: int = 1
    biactive_tol: float = 1e-8
    lpec_rho: float = 1e-1
    lpec_rho_min: float = 1e-6
    max_lpec: int = 20
    step_max_iter: int = 200
    descent_tol: float = 1e-9
    constraint_tol: float = 1e-6
    infeasibility_lpecs: int = 10
    infeasibility_starts: int = 3

    def __post_init__(self) -> None:
        if self.start not in ("homotopy", "given"):
            raise ValueError(f"start: expected 'homotopy' or 'given', got {self.start!r}")
        fallbacks = self.fallback_relaxations
        if not isinstance(fallbacks, tuple) or any(r not in RELAXATIONS for r in fallbacks):
            raise ValueError(
                f"fallback_relaxations: expected a tuple of names from {list(RELAXATIONS)}, "
                f"got {fallbacks!r}"
            )
        if self.resume_kappa is not None:
            check_fraction("resume_kappa", self.resume_kappa, expected="None or a value in (0, 1)")
        for name in (
            "identify_below",
            "branch_gap",
            "biactive_tol",
            "lpec_rho",
            "lpec_rho_min",
            "descent_tol",
            "constraint_tol",
        ):
            check_positive(name, getattr(self, name), finite=False)
        check_int("max_lpec", self.max_lpec, 0)
        check_int("infeasibility_lpecs", self.infeasibility_lpecs, 0)
        check_int("infeasibility_starts", self.infeasibility_starts, 0)
        check_int("look_ahead", self.look_ahead, 0)
        check_int("retries_before_fallback", self.retries_before_fallback, 0)
        check_int("step_max_iter", self.step_max_iter, 1)


def classify_stationarity(nu_G: np.ndarray, nu_H: np.ndarray, tol: float = 1e-8) -> str:
    """Stationarity type from the multipliers of the biactive pairs.

    ``S``: all nonnegative; ``M``: each pair has both positive or one zero;
    ``C``: each product nonnegative; else ``W``. (No biactive pair: ``S``.)
    """
    nu_G, nu_H = np.asarray(nu_G, float), np.asarray(nu_H, float)
    if np.all(nu_G >= -tol) and np.all(nu_H >= -tol):
        return "S"
    zero = (np.abs(nu_G) <= tol) | (np.abs(nu_H) <= tol)
    if np.all(zero | ((nu_G > 0) & (nu_H > 0))):
        return "M"
    if np.all(nu_G * nu_H >= -(tol**2)):
        return "C"
    return "W"


class ActiveSetSolver:
    """The active-set method on one `Mpcc`; build once, call `solve` many times."""

    def __init__(
        self,
        mpcc: Mpcc,
        options: ActiveSetOptions | None = None,
        homotopy: HomotopyOptions | None = None,
    ) -> None:
        self.mpcc = mpcc
        self.options = options or ActiveSetOptions()
        self.homotopy_options = homotopy or HomotopyOptions()
        h = self.homotopy_options
        relaxations = [h.relaxation]
        relaxations += [r for r in self.options.fallback_relaxations if r not in relaxations]
        redundant = "scholtes" in relaxations and "scholtes_grouped" in relaxations[1:]
        if redundant and not _shares_a_side(mpcc):
            # Without a shared side it is the plain Scholtes homotopy again.
            relaxations.remove("scholtes_grouped")
        # Each homotopy but the last moves on after fewer retries.
        retries = min(h.max_retries, self.options.retries_before_fallback)
        self._homotopies = _Homotopies(
            mpcc,
            [
                replace(
                    h,
                    relaxation=r,
                    max_retries=h.max_retries if k == len(relaxations) - 1 else retries,
                )
                for k, r in enumerate(relaxations)
            ],
        )
        self.homotopy = self._homotopies[0]
        t_build = time.perf_counter()
        self.branch = BranchNlp(
            mpcc,
            {
                "tol": min(h.nlp_tol, 1e-10),
                "max_iter": h.max_iter,
                "max_cpu_time": h.max_cpu_time,
                **_NEAR_START,
            },
        )
        # What building one NLP of this MPCC costs: a solver that is not built
        # yet is not started with less than twice this left.
        self._build_time = time.perf_counter() - t_build
        w, p = mpcc.w, mpcc.p
        # First-order data of the LPEC, sparse where it matters.
        self._linearisation = NumericFunction(
            ca.Function(
                "lpec_data",
                [w, p],
                [
                    ca.gradient(mpcc.f, w),
                    mpcc.g,
                    ca.jacobian(mpcc.g, w),
                    mpcc.G,
                    ca.jacobian(mpcc.G, w),
                    mpcc.H,
                    ca.jacobian(mpcc.H, w),
                ],
            ),
            sparse=(2, 4, 6),
        )

    # -- the pieces -------------------------------------------------------------

    #: The violation measure's NLP and LPEC, built when first needed.
    _violation: tuple[ViolationNlp, ViolationLpec] | None = None

    def _after_phase_one(self, w, p, relaxed, branch_stats, stats):
        """``(w, certificate)`` after a Phase I without a feasible point.

        The violation measure is minimised from Phase I's point, then from its
        first solved relaxed points (loose relaxations, far from the branch
        that failed) and its start (``relaxed[-1]``), each while time is left:
        a point that violates nothing by more than ``constraint_tol`` gives its
        branch NLP, which ends the search if feasible; if it is not, the point
        is returned uncertified. Otherwise the certificate of the least violation found is returned
        (``None`` if no start ended at a certified point).
        """
        opts = self.options
        best, near = None, None
        for start in [w, *relaxed]:
            built = self._violation is not None
            if self._time_left() <= (0.0 if built else 2.0 * self._build_time):
                break
            out = self._minimise_violation(start, p, stats)
            if out.certificate is not None:
                if best is None or out.violation < best.violation:
                    best = out
                continue
            largest = max(
                self.mpcc.constraint_violation(out.w, p),
                self.mpcc.complementarity_residual(out.w, p),
            )
            if largest <= opts.constraint_tol:
                # Feasible to the NLP's accuracy: its branch NLP makes it exact.
                w_b, ok = self._bnlp(out.w, p, out.mask, branch_stats)
                if ok:
                    return w_b, None
                w_b = self._tolerance_branch(out.w, p, out.mask, branch_stats)
                if w_b is not None:
                    return w_b, None
                if self._feasible(out.w, p):
                    return out.w, None
                if near is None or out.violation < near.violation:
                    near = out
        if near is not None:
            # A point that violates nothing by more than constraint_tol refutes
            # any certificate of the other starts: not infeasible, just not
            # exactly complementary (its branch NLP failed; degenerate branches).
            return near.w, None
        if best is None:
            return w, None
        # Before the claim, the branches depth first from Phase I's start (the
        # measure's minima are local; on NOSBENCH RFB1S every start above ends
        # at a positive one while feasible branches exist).
        search = "not run"
        if self._time_left() > 0:
            t0 = time.perf_counter()
            outcome, w_d, mask_d, nodes = dive(
                self.mpcc,
                relaxed[-1],
                p,
                nlp=self._violation[0],
                deadline=self._deadline_at,
                feasible_tol=opts.constraint_tol,
            )
            stats["nlps"] += nodes
            stats["nlp_time"] += time.perf_counter() - t0
            search = outcome
            if outcome == "feasible":
                w_b, ok = self._bnlp(w_d, p, mask_d, branch_stats)
                if ok:
                    return w_b, None
                w_b = self._tolerance_branch(w_d, p, mask_d, branch_stats)
                # (Else feasible to constraint_tol, maybe not exactly complementary.)
                return (w_d if w_b is None else w_b), None
        return best.w, replace(best.certificate, search=search)

    def _minimise_violation(self, w: np.ndarray, p: np.ndarray, stats: dict):
        """`minimise_violation` from ``w`` within the deadline; its `ViolationResult`."""
        if self._violation is None:
            h = self.homotopy_options
            # The box within the tolerance a solved point is judged by.
            bound_tol = BOUND_SHARE * self.options.constraint_tol
            ipopt = {"max_iter": h.max_iter, "max_cpu_time": h.max_cpu_time, **_NEAR_START}
            nlp = ViolationNlp(self.mpcc, ipopt, bound_tol=bound_tol)
            self._violation = (nlp, ViolationLpec(self.mpcc, bound_tol=bound_tol))
        nlp, lpec = self._violation
        out = minimise_violation(
            self.mpcc,
            w,
            p,
            nlp=nlp,
            lpec=lpec,
            deadline=self._deadline_at,
            max_lpec=self.options.infeasibility_lpecs,
            feasible_tol=self.options.constraint_tol,
        )
        stats["nlps"] += out.nlps
        stats["lpecs"] += out.lpecs
        stats["iterations"] += out.iterations
        stats["nlp_time"] += out.nlp_time
        stats["lpec_time"] += out.lpec_time
        return out

    def _tolerance_nlp(self) -> ToleranceBranchNlp:
        if self._tolerance is None:
            h = self.homotopy_options
            ipopt = {"max_iter": h.max_iter, "max_cpu_time": h.max_cpu_time, **_NEAR_START}
            bound_tol = BOUND_SHARE * self.options.constraint_tol
            self._tolerance = ToleranceBranchNlp(self.mpcc, ipopt, bound_tol=bound_tol)
        return self._tolerance

    def _tolerance_branch(self, w, p, mask, stats, max_iter=None) -> np.ndarray | None:
        """The objective's minimum on the branch ``mask`` from ``w``, feasible within
        the bound tolerance (`ToleranceBranchNlp`), where the exact branch NLP failed."""
        built = self._tolerance is not None and self._tolerance.built
        if self._time_left() <= (0.0 if built else 2.0 * self._build_time):
            return None  # (building it would overrun the limit)
        t0 = time.perf_counter()
        out = self._tolerance_nlp().solve(w, p, mask, deadline=self._deadline_at, max_iter=max_iter)
        stats["time"] += time.perf_counter() - t0
        if out is None:
            return None
        stats["nlps"] += 1
        stats["iterations"] += out[2]
        return out[0] if self._feasible(out[0], p) else None

    _tolerance: ToleranceBranchNlp | None = None

    #: ``time.perf_counter()`` at which the running `solve` must stop.
    _deadline_at: float = math.inf

    def _time_left(self) -> float:
        return self._deadline_at - time.perf_counter()

    def _lpec_time_limit(self) -> float:
        # At most 30 s per MILP, and never past the deadline.
        return max(min(30.0, self._deadline_at - time.perf_counter()), 0.1)

    def _bnlp(
        self,
        w: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        stats: dict,
        max_iter: int | None = None,
    ):
        if self._time_left() <= 0:
            # Past the deadline IPOPT would stop at its first iteration, after
            # its set-up (seconds on a large MPCC): the point as it is.
            return w, self._feasible(w, p)
        t0 = time.perf_counter()
        w_b, status, iterations = self.branch.solve(
            w, p, mask, deadline=self._deadline_at, max_iter=max_iter
        )
        stats["nlps"] += 1
        stats["iterations"] += iterations
        stats["time"] += time.perf_counter() - t0
        # The point is what counts, not IPOPT's verdict: a BNLP stopped by its
        # iteration limit is often feasible and exactly complementary already
        # (its optimality error stalls near ``tol``). Such a point is a valid
        # start for Phase II, whose LPEC then judges its stationarity.
        if not self._feasible(w_b, p) and self._tolerance_nlp().needed(p, mask):
            # A zero side whose floor is positive but within the bound tolerance
            # (NOSBENCH RFB1S): the exact branch NLP made its other side zero.
            w_t = self._tolerance_branch(w, p, mask, stats, max_iter)
            if w_t is not None:
                return w_t, True
        return w_b, self._feasible(w_b, p)

    def _feasible(self, w: np.ndarray, p: np.ndarray) -> bool:
        mpcc = self.mpcc
        return (
            mpcc.constraint_violation(w, p) <= self.options.constraint_tol
            and mpcc.complementarity_residual(w, p) <= self.homotopy_options.comp_tol
        )

    def _lpec(
        self,
        w: np.ndarray,
        p: np.ndarray,
        mask: np.ndarray,
        rho: float,
        *,
        free: np.ndarray | None = None,
        feasibility: bool = False,
    ):
        """Solve an LPEC at ``w``: ``(value, d, new_mask, n_free)``, or ``None``.

        The pairs in ``free`` (default: the biactive ones) choose their zero
        side by a binary; the others keep the side ``mask`` gives them.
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
            tol = self.options.biactive_tol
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
        blocks, lo, hi = [], [], []

        def add(A: sp.spmatrix, a_lo: np.ndarray, a_hi: np.ndarray) -> None:
            keep = np.isfinite(a_lo) | np.isfinite(a_hi)
            if np.any(keep):
                blocks.append(A[np.flatnonzero(keep)])
                lo.append(a_lo[keep])
                hi.append(a_hi[keep])

        def rows(J: sp.spmatrix, z_cols: sp.spmatrix | None = None) -> sp.spmatrix:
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
        with _quiet_stdout():
            res = so.milp(
                c,
                constraints=constraints,
                integrality=integrality,
                bounds=so.Bounds(lb, ub),
                options={"time_limit": self._lpec_time_limit(), "disp": False},
            )
        if res.x is None:
            return None
        d = res.x[:n]
        new_mask = mask.copy()
        if nb:
            new_mask[free] = (res.x[n : n + nb] < 0.5).astype(float)
        return float(res.fun), d, new_mask, nb

    def _projected_branch(self, w: np.ndarray, p: np.ndarray, stats: dict) -> np.ndarray | None:
        """A feasible BNLP solution near an infeasible point, by a feasibility LPEC.

        The pairs that are small on both sides (within ten times the worst
        pair) choose their branch by binaries so that the linearised
        constraints are met as closely as possible; that branch's BNLP is
        solved from the moved point.
        """
        mpcc = self.mpcc
        if self._time_left() <= 0:
            return None
        G, H = mpcc.complementarity_values(w, p)
        small = np.minimum(np.abs(G), np.abs(H))
        scale = 10.0 * max(float(small.max(initial=0.0)), self.options.biactive_tol)
        free = np.flatnonzero((np.abs(G) <= scale) & (np.abs(H) <= scale))
        if free.size > _MAX_BINARIES:
            free = free[np.argsort(np.maximum(np.abs(G), np.abs(H))[free])[:_MAX_BINARIES]]
        t0 = time.perf_counter()
        out = self._lpec(w, p, branch_of(mpcc, w, p), 1.0, free=free, feasibility=True)
        stats["lpecs"] = stats.get("lpecs", 0) + 1
        stats["time"] += time.perf_counter() - t0
        if out is None:
            return None
        _, d, new_mask, _ = out
        w_b, ok = self._bnlp(w + d, p, new_mask, stats)
        return w_b if ok else None

    def stationarity_at(self, w: np.ndarray, p: np.ndarray | None = None) -> tuple[str, int]:
        """Stationarity type (multipliers only, no LPEC) and biactive count of a point."""
        p = self.mpcc.p0 if p is None else p
        stats = {"nlps": 0, "iterations": 0, "time": 0.0}
        return self._stationarity(w, p, branch_of(self.mpcc, w, p), stats)

    def _stationarity(self, w: np.ndarray, p: np.ndarray, mask: np.ndarray, stats: dict):
        """``(type, n_biactive)`` from the tightened NLP's multipliers at ``w``."""
        G, H = self.mpcc.complementarity_values(w, p)
        both = (np.abs(G) <= self.options.biactive_tol) & (np.abs(H) <= self.options.biactive_tol)
        if not np.any(both):
            return "S", 0
        if self._time_left() <= 0:  # a classification is not worth the overshoot
            return "unknown", int(np.count_nonzero(both))
        t0 = time.perf_counter()
        # Only a classification: within the budget of a step's BNLP (the
        # tightened NLP of a degenerate point can stall to IPOPT's own limit).
        _, status, iterations = self.branch.solve(
            w, p, mask, both=both, deadline=self._deadline_at, max_iter=self.options.step_max_iter
        )
        stats["nlps"] += 1
        stats["iterations"] += iterations
        stats["time"] += time.perf_counter() - t0
        nus = self.branch.side_multipliers(both) if status in _IPOPT_OK else None
        kind = "unknown" if nus is None else classify_stationarity(*nus)
        return kind, int(np.count_nonzero(both))

    # -- the method -------------------------------------------------------------

    def solve(
        self,
        w0: np.ndarray | None = None,
        p: np.ndarray | None = None,
        *,
        time_limit: float = math.inf,
        run_limit: float | None = None,
    ) -> MpccResult:
        """Run Phase I from ``w0`` (default the MPCC's) and Phase II from its point.

        ``run_limit``: the limit of the whole run that ``time_limit`` is the
        rest of, which time-limit messages name (default ``time_limit``).
        """
        mpcc, opts = self.mpcc, self.options
        p = np.array(mpcc.p0 if p is None else p, dtype=float)
        t_start = time.perf_counter()
        self._deadline_at = t_start + time_limit
        run_limit = time_limit if run_limit is None else run_limit
        branch_stats = {"nlps": 0, "iterations": 0, "time": 0.0}
        # Feasible complementary BNLP points of Phase I, with their objectives.
        found: list[tuple[float, np.ndarray]] = []

        tried: set[bytes] = set()
        # The first solved relaxed points of Phase I (starts of the violation
        # measure if Phase I finds nothing feasible).
        relaxed: list[np.ndarray] = []

        def keep(w_k: np.ndarray, _sigma: float) -> None:
            if len(relaxed) < opts.infeasibility_starts:
                relaxed.append(w_k)

        accepted, looked = False, 0

        def cheapest() -> np.ndarray:
            return min(found, key=lambda c: c[0])[1]

        def ahead_or_end() -> np.ndarray | None:
            """None to go on relaxing; else Phase I's point, the cheapest found."""
            nonlocal looked
            if not accepted:
                return None  # no branch yet, or only dear ones: relax further
            early = time.perf_counter() - t_start < 0.5 * time_limit
            if looked < opts.look_ahead and early:
                looked += 1
                return None
            return cheapest()

        def identify(w_k: np.ndarray, _residual: float) -> np.ndarray | None:
            nonlocal accepted
            if time.perf_counter() - t_start > time_limit:
                return cheapest() if accepted else None
            mask = self.branch.branch_at(w_k, p)
            key = mask.tobytes()
            if key in tried:
                # The same branch again: its BNLP (from a nearby point) failed
                # or was dear already; relax further before trying another.
                return ahead_or_end()
            tried.add(key)
            w_b, ok = self._bnlp(w_k, p, mask, branch_stats)
            if not ok:
                return ahead_or_end()
            f_b = mpcc.objective_value(w_b, p)
            found.append((f_b, w_b))
            f_relaxed = mpcc.objective_value(w_k, p)
            # Relative, as NOSBENCH judges objectives: a floor of 1 would let a
            # branch 30 times dearer pass on a problem whose optimum is ~1e-5.
            if f_b <= f_relaxed + opts.branch_gap * abs(f_relaxed) + _GAP_FLOOR:
                accepted = True
            return ahead_or_end()

        def conclude(run: MpccResult, last: bool) -> np.ndarray:
            """Phase I's point after a homotopy ``run`` (``last``: no relaxation follows)."""
            w = run.w
            if run.finished:
                return w
            # The homotopy's end, or its branch (also after a failed
            # homotopy), against the dear branches found on the way.
            end = w if self._feasible(w, p) else None
            if end is None:
                mask = self.branch.branch_at(w, p)
                if mask.tobytes() not in tried:
                    w_b, ok = self._bnlp(w, p, mask, branch_stats)
                    end = w_b if ok else None
            if end is not None:
                found.append((mpcc.objective_value(end, p), end))
            if found:
                return cheapest()
            if last or run.comp_residual <= opts.identify_below:
                # The feasibility LPEC has up to _MAX_BINARIES binaries (tens
                # of seconds of MILP): worth it near a branch, or as the last
                # resort, not before a fallback from far away (a relaxation
                # that failed at sigma ~ 1e-2).
                projected = self._projected_branch(w, p, branch_stats)
                if projected is not None:
                    return projected
            return w

        w_start = np.array(mpcc.w0 if w0 is None else w0, dtype=float)
        phase1 = None
        w = w_start
        if opts.start == "given" and not self._feasible(w_start, p):
            w_b, ok = self._bnlp(w_start, p, self.branch.branch_at(w_start, p), branch_stats)
            w = w_b if ok else w
        if opts.start == "homotopy" or not self._feasible(w, p):
            # The branch of the guess is infeasible (or no guess): relax, with
            # the fallback relaxations while no feasible point turns up.
            for k in range(len(self._homotopies)):
                last = k == len(self._homotopies) - 1
                if phase1 is not None and time.perf_counter() - t_start > time_limit:
                    break
                if phase1 is not None and not self._homotopies.built(k):
                    if self._time_left() < 2.0 * self._build_time:
                        break  # building it would overrun the limit
                homotopy = self._homotopies[k]
                remaining = max(time_limit - (time.perf_counter() - t_start), 1e-3)
                run = homotopy.solve(
                    w_start,
                    p,
                    finisher=identify,
                    finish_below=opts.identify_below,
                    time_limit=remaining,
                    on_solved=keep,
                    run_limit=run_limit,
                )
                phase1 = run if phase1 is None else _merged(phase1, run)
                w = conclude(run, last)
                resume = opts.resume_kappa is not None and run.status is Status.FAILED
                if resume and run.last_solved is not None and not self._feasible(w, p):
                    # The homotopy gave up (an NLP failed after its retries)
                    # and nothing feasible came of it: continue it from its
                    # last solved NLP, primal and dual, in shorter steps.
                    # Its retries went back to that point with fresh
                    # multipliers; on TFPOB (STEP_3) only the warm ones get
                    # past sigma 1e-2, before another relaxation from w0.
                    # No retries: where the first warm step fails too
                    # (DSCSP_023), a cold retry of it is the costly NLP again.
                    remaining = time_limit - (time.perf_counter() - t_start)
                    if remaining > 0:
                        state = run.last_solved
                        run = homotopy.solve(
                            p=p,
                            resume=state,
                            kappa=opts.resume_kappa,
                            max_retries=0,
                            finisher=identify,
                            finish_below=opts.identify_below,
                            time_limit=remaining,
                            run_limit=run_limit,
                        )
                        phase1 = _merged(phase1, run)
                        if run.finished or run.last_solved is not state:
                            # (No NLP solved: its end is the point just concluded.)
                            w = conclude(run, last)
                if self._feasible(w, p):
                    break
        violation_stats = {
            "nlps": 0,
            "lpecs": 0,
            "iterations": 0,
            "nlp_time": 0.0,
            "lpec_time": 0.0,
        }
        certificate = None
        if opts.infeasibility_lpecs > 0 and not self._feasible(w, p):
            w, certificate = self._after_phase_one(
                w, p, [*relaxed, w_start], branch_stats, violation_stats
            )
        mask = branch_of(mpcc, w, p)
        f = mpcc.objective_value(w, p)

        # Phase II: LPECs from a feasible, complementary point.
        lpec_stats = {"lpecs": 0, "time": 0.0}
        certified = False
        rho = opts.lpec_rho
        if self._feasible(w, p):
            while lpec_stats["lpecs"] < opts.max_lpec and rho >= opts.lpec_rho_min:
                if time.perf_counter() - t_start > time_limit:
                    break
                t0 = time.perf_counter()
                out = self._lpec(w, p, mask, rho)
                lpec_stats["lpecs"] += 1
                lpec_stats["time"] += time.perf_counter() - t0
                if out is None:
                    break
                value, d, new_mask, nb = out
                if value >= -opts.descent_tol * max(1.0, abs(f)):
                    certified = True  # no descent within the trust region
                    break
                w_new, ok = self._bnlp(w + d, p, new_mask, branch_stats, opts.step_max_iter)
                f_new = mpcc.objective_value(w_new, p) if ok else math.inf
                if ok and f_new < f - opts.descent_tol * max(1.0, abs(f)):
                    w, f, mask = w_new, f_new, branch_of(mpcc, w_new, p)
                    rho = opts.lpec_rho
                else:
                    rho *= 0.1
        kind, n_biactive = "unknown", 0
        if self._feasible(w, p):  # (an infeasible point has no stationarity type)
            kind, n_biactive = self._stationarity(w, p, mask, branch_stats)
        if certified and kind in ("M", "C", "W", "unknown"):
            kind = "B"
        return self._result(
            w,
            p,
            phase1,
            kind,
            n_biactive,
            (branch_stats, lpec_stats, violation_stats),
            certificate,
            t_start,
        )

    def _result(self, w, p, phase1, kind, n_biactive, stats, certificate, t_start):
        mpcc = self.mpcc
        branch_stats, lpec_stats, violation_stats = stats
        if phase1 is None:  # started from a given point, no homotopy
            n_w = mpcc.n_w
            phase1 = MpccResult(
                w=w,
                f=math.nan,
                comp_residual=math.nan,
                status=Status.SOLVED,
                message="started from the given point",
                lam_x=np.zeros(n_w),
                lam_g=np.zeros(int(mpcc.g.numel())),
                nlp_stats=(),
                cpu_time=0.0,
            )
        violation = mpcc.constraint_violation(w, p)
        residual = mpcc.complementarity_residual(w, p)
        solved = violation <= self.options.constraint_tol and residual <= (
            self.homotopy_options.comp_tol
        )
        if solved:
            status = Status.SOLVED
            message = f"{kind}-stationary point, {n_biactive} biactive pairs"
            certificate = None
        elif certificate is not None:
            status = Status.INFEASIBLE
            message = f"locally infeasible: {certificate.summary()}"
        else:
            status = Status.NOT_CONVERGED if phase1.success else phase1.status
            if time.perf_counter() >= self._deadline_at:
                status = Status.TIME_LIMIT  # stopped, whatever Phase I's last NLP said
            message = (
                f"no feasible complementary point: violation {violation:.1e}, "
                f"complementarity {residual:.1e} ({phase1.message})"
            )
        phases = (
            PhaseStats(
                "homotopy",
                nlps=phase1.n_nlp,
                ipopt_iterations=phase1.iterations,
                time=sum(s.cpu_time for s in phase1.nlp_stats if math.isfinite(s.cpu_time)),
            ),
            PhaseStats(
                "branch",
                nlps=branch_stats["nlps"],
                ipopt_iterations=branch_stats["iterations"],
                time=branch_stats["time"],
            ),
            PhaseStats("lpec", lpecs=lpec_stats["lpecs"], time=lpec_stats["time"]),
            PhaseStats(
                "infeasibility",
                nlps=violation_stats["nlps"],
                lpecs=violation_stats["lpecs"],
                ipopt_iterations=violation_stats["iterations"],
                time=violation_stats["nlp_time"] + violation_stats["lpec_time"],
            ),
        )
        return MpccResult(
            w=w,
            f=mpcc.objective_value(w, p),
            comp_residual=residual,
            status=status,
            message=message,
            lam_x=phase1.lam_x,
            lam_g=phase1.lam_g,
            nlp_stats=phase1.nlp_stats,
            cpu_time=time.perf_counter() - t_start,
            constraint_violation=violation,
            stationarity=kind if solved else "unknown",
            n_biactive=n_biactive,
            phases=phases,
            infeasibility=certificate,
        )


class _Homotopies(Sequence):
    """The homotopies of Phase I, each built when first used.

    Building one costs a few tenths of a second on a large MPCC (NOSBENCH
    DSCSP), and most problems never reach a fallback.
    """

    def __init__(self, mpcc: Mpcc, options: list[HomotopyOptions]) -> None:
        self._mpcc = mpcc
        self._options = options
        self._built: dict[int, HomotopySolver] = {}

    def __len__(self) -> int:
        return len(self._options)

    def built(self, k: int) -> bool:
        return k in self._built

    def __getitem__(self, k: int) -> HomotopySolver:
        k = range(len(self._options))[k]
        if k not in self._built:
            self._built[k] = HomotopySolver(self._mpcc, self._options[k])
        return self._built[k]


def _shares_a_side(mpcc: Mpcc) -> bool:
    return int(grouped_pairs(mpcc.G, mpcc.H)[0].numel()) < mpcc.n_comp


def _merged(first: MpccResult, second: MpccResult) -> MpccResult:
    """The second homotopy's outcome, with the work of both."""
    return replace(
        second,
        nlp_stats=first.nlp_stats + second.nlp_stats,
        cpu_time=first.cpu_time + second.cpu_time,
    )
