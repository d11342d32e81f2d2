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
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from fesd._validate import check_fraction, check_int, check_positive
from fesd.mpcc.branch import NEAR_START, BranchNlp, branch_ipopt, branch_of
from fesd.mpcc.homotopy import (
    HomotopyOptions,
    HomotopyRun,
    HomotopySolver,
    MpccResult,
    PhaseStats,
    homotopy_phase,
)
from fesd.mpcc.infeasibility import (
    BOUND_SHARE,
    InfeasibilityCertificate,
    ToleranceBranchNlp,
    ViolationLpec,
    ViolationNlp,
    ViolationResult,
    dive,
    minimise_violation,
)
from fesd.mpcc.ipopt_stats import succeeded as ipopt_succeeded
from fesd.mpcc.lpec import Lpec
from fesd.mpcc.problem import Mpcc
from fesd.mpcc.relaxations import RELAXATIONS, grouped_pairs
from fesd.status import Status

__all__ = ["ActiveSetOptions", "ActiveSetSolver", "classify_stationarity"]

# Binaries of a feasibility LPEC at most (the pairs nearest to biactive).
_MAX_BINARIES = 200
# Absolute part of the branch-gap test (objectives at round-off level of 0).
_GAP_FLOOR = 1e-9


@dataclass(frozen=True)
class ActiveSetOptions:
    """Options of the active-set method (those of its homotopy are `HomotopyOptions`).

    Why the defaults are what they are (the NOSBENCH problems behind them):
    ``benchmarks/README.md``, "Why the active-set defaults".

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
        point: the elastic l-infinity mode for a first NLP that is
        infeasible, ``"scholtes_grouped"`` for a Scholtes path of pairs that
        share a side and runs into a locally infeasible relaxation. The
        latter is skipped on an MPCC without pairs that share a side when
        plain ``"scholtes"`` runs too (it would be that homotopy again).
    retries_before_fallback : int
        Retries (`HomotopyOptions.max_retries`, at most) of every homotopy
        but the last one before Phase I moves on to the next relaxation (a
        homotopy whose NLPs keep failing at one ``sigma`` rarely gets past
        it, and each retry costs as much as a fallback's whole path).
    resume_kappa : float or None
        A homotopy that gives up (an NLP failed again after its retries)
        without a feasible point is continued once from its last solved NLP,
        primal and dual, with ``sigma`` reduced by this factor per step and
        no retry, before the next relaxation starts from ``w0`` (the retries
        start that point with fresh multipliers, from which IPOPT may fail
        where it succeeds warm). ``None``: never.
    identify_below : float
        Phase I tries a branch NLP once the relaxed residual is below this
        (and again after each later NLP whose point names a branch not tried
        yet): the branch is often clear long before the homotopy's last,
        dearest NLPs.
    branch_gap : float
        A Phase I branch NLP ends the homotopy only if its objective exceeds
        the relaxed point's by at most ``branch_gap * |f| + 1e-9``: the
        relaxation's objective approaches the MPCC's from below, so a branch
        much dearer than the relaxed point it came from is likely the wrong
        one. Such a point is kept, the homotopy goes on, and Phase I returns
        the best point it found.
    look_ahead : int
        NLPs the homotopy goes on for after a branch passed the gap test;
        Phase I then returns the cheapest branch found (a later relaxed point
        can head for a cheaper local minimiser). Not once half the time
        limit has passed.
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
        solved relaxed points of Phase I, loosest first (Phase I's point is
        where a relaxation path failed, often next to a stationary point of
        the measure with a positive value, while a loose relaxation's point
        may lead to a feasible branch).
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
    """The active-set method on one `Mpcc`; build once, call `solve` many times.

    What a solve counts and its deadline live in a per-call `_Solve`: the
    solver holds only what it built.
    """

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
        # Every branch NLP here starts next to its solution (a relaxed solution,
        # an LPEC step).
        self.branch = BranchNlp(mpcc, branch_ipopt(h, near_start=True))
        # What building one NLP of this MPCC costs: a solver that is not built
        # yet is not started with less than twice this left.
        self._build_time = time.perf_counter() - t_build
        self.lpec = Lpec(mpcc, self.options.biactive_tol)

    #: The violation measure's NLP and LPEC, built when first needed.
    _violation: tuple[ViolationNlp, ViolationLpec] | None = None

    def violation_solvers(self) -> tuple[ViolationNlp, ViolationLpec]:
        """The violation measure's NLP and LPEC (built on the first call)."""
        if self._violation is None:
            h = self.homotopy_options
            # The box within the tolerance a solved point is judged by.
            bound_tol = BOUND_SHARE * self.options.constraint_tol
            ipopt = {"max_iter": h.max_iter, "max_cpu_time": h.max_cpu_time, **NEAR_START}
            nlp = ViolationNlp(self.mpcc, ipopt, bound_tol=bound_tol)
            self._violation = (nlp, ViolationLpec(self.mpcc, bound_tol=bound_tol))
        return self._violation

    @property
    def violation_built(self) -> bool:
        return self._violation is not None

    #: The branch NLP within the bound tolerance, built when first needed.
    _tolerance: ToleranceBranchNlp | None = None

    def tolerance_solver(self) -> ToleranceBranchNlp:
        """The `ToleranceBranchNlp` (its NLP built on its first solve)."""
        if self._tolerance is None:
            h = self.homotopy_options
            ipopt = {"max_iter": h.max_iter, "max_cpu_time": h.max_cpu_time, **NEAR_START}
            bound_tol = BOUND_SHARE * self.options.constraint_tol
            self._tolerance = ToleranceBranchNlp(self.mpcc, ipopt, bound_tol=bound_tol)
        return self._tolerance

    @property
    def build_time(self) -> float:
        """Seconds that building one NLP of this MPCC took (the branch NLP)."""
        return self._build_time

    def feasible(self, w: np.ndarray, p: np.ndarray) -> bool:
        """Whether ``w`` meets ``constraint_tol`` and ``comp_tol`` at ``p``."""
        mpcc = self.mpcc
        return (
            mpcc.constraint_violation(w, p) <= self.options.constraint_tol
            and mpcc.complementarity_residual(w, p) <= self.homotopy_options.comp_tol
        )

    def stationarity_at(self, w: np.ndarray, p: np.ndarray | None = None) -> tuple[str, int]:
        """Stationarity type (multipliers only, no LPEC) and biactive count of a point."""
        p = self.mpcc.p0 if p is None else p
        call = _Solve(self, np.asarray(p, dtype=float), math.inf, math.inf)
        return call.stationarity(w, branch_of(self.mpcc, w, p))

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
        mpcc = self.mpcc
        p_val = np.array(mpcc.p0 if p is None else p, dtype=float)
        call = _Solve(self, p_val, time_limit, time_limit if run_limit is None else run_limit)
        return call.run(np.array(mpcc.w0 if w0 is None else w0, dtype=float))


@dataclass
class _Work:
    """What one phase of a solve did (`PhaseStats` at its end)."""

    nlps: int = 0
    lpecs: int = 0
    iterations: int = 0
    time: float = 0.0
    #: (the violation measure) seconds in its LPECs; ``time`` is in its NLPs.
    lpec_time: float = 0.0


class _Solve:
    """One call of `ActiveSetSolver.solve`: its deadline, the work it counts, and what
    Phase I found so far."""

    def __init__(
        self, solver: ActiveSetSolver, p: np.ndarray, time_limit: float, run_limit: float
    ) -> None:
        self.solver = solver
        self.mpcc = solver.mpcc
        self.opts = solver.options
        self.p = p
        self.t_start = time.perf_counter()
        self.time_limit = time_limit
        #: ``time.perf_counter()`` at which this solve must stop.
        self.deadline = self.t_start + time_limit
        self.run_limit = run_limit
        self.branch = _Work()
        self.lpec = _Work()
        self.violation = _Work()
        # Feasible complementary BNLP points of Phase I, with their objectives.
        self.found: list[tuple[float, np.ndarray]] = []
        # The branches (masks as bytes) whose BNLP Phase I tried.
        self.tried: set[bytes] = set()
        # The first solved relaxed points of Phase I (starts of the violation
        # measure if Phase I finds nothing feasible).
        self.relaxed: list[np.ndarray] = []
        # A Phase I branch passed the gap test; NLPs looked ahead since.
        self.accepted, self.looked = False, 0
        # The infeasibility search was cut short for lack of time: an unsolved,
        # uncertified end is then a time limit, not a failure.
        self.out_of_time = False

    # -- time ---------------------------------------------------------------------

    def elapsed(self) -> float:
        return time.perf_counter() - self.t_start

    def time_left(self) -> float:
        return self.deadline - time.perf_counter()

    def lpec_time_limit(self) -> float:
        # At most 30 s per MILP, and never past the deadline.
        return max(min(30.0, self.deadline - time.perf_counter()), 0.1)

    # -- the method -----------------------------------------------------------------

    def run(self, w_start: np.ndarray) -> MpccResult:
        feasible, p = self.solver.feasible, self.p
        w, phase1 = self.phase_one(w_start)
        certificate = None
        if self.opts.infeasibility_lpecs > 0 and not feasible(w, p):
            w, certificate = self.after_phase_one(w, [*self.relaxed, w_start])
        w, mask, certified = self.phase_two(w)
        kind, n_biactive = "unknown", 0
        if feasible(w, p):  # (an infeasible point has no stationarity type)
            kind, n_biactive = self.stationarity(w, mask)
        if certified and kind in ("M", "C", "W", "unknown"):
            kind = "B"
        return self.result(w, phase1, kind, n_biactive, certificate)

    def phase_one(self, w_start: np.ndarray) -> tuple[np.ndarray, MpccResult | None]:
        """Phase I's point, and the outcome of its homotopies (``None``: none ran)."""
        feasible, p = self.solver.feasible, self.p
        w = w_start
        if self.opts.start == "given" and not feasible(w_start, p):
            w_b, ok = self.bnlp(w_start, self.solver.branch.branch_at(w_start, p))
            w = w_b if ok else w
        if self.opts.start == "given" and feasible(w, p):
            return w, None
        # The branch of the guess is infeasible (or no guess): relax, with
        # the fallback relaxations while no feasible point turns up.
        homotopies = self.solver._homotopies
        phase1: MpccResult | None = None
        for k in range(len(homotopies)):
            if phase1 is not None and not self._may_start(k):
                break
            w, phase1 = self._relax(k, w_start, phase1)
            if feasible(w, p):
                break
        return w, phase1

    def _may_start(self, k: int) -> bool:
        """Whether time is left for the ``k``-th homotopy (after the first)."""
        if self.elapsed() > self.time_limit:
            return False
        # Building a solver not built yet would overrun the limit.
        built = self.solver._homotopies.built(k)
        return built or self.time_left() >= 2.0 * self.solver.build_time

    def _relax(
        self, k: int, w_start: np.ndarray, phase1: MpccResult | None
    ) -> tuple[np.ndarray, MpccResult]:
        """Phase I's point after the ``k``-th homotopy (and its continuation), with the
        outcome of all homotopies so far."""
        opts, p = self.opts, self.p
        homotopies = self.solver._homotopies
        last = k == len(homotopies) - 1
        homotopy = homotopies[k]
        remaining = max(self.time_limit - self.elapsed(), 1e-3)
        run = self.identified(
            homotopy.iterate(w_start, p, time_limit=remaining, run_limit=self.run_limit),
            keep=True,
        )
        phase1 = run if phase1 is None else _merged(phase1, run)
        w = self.conclude(run, last)
        resume = opts.resume_kappa is not None and run.status is Status.FAILED
        if not (resume and run.last_solved is not None and not self.solver.feasible(w, p)):
            return w, phase1
        # The homotopy gave up (an NLP failed after its retries) and nothing
        # feasible came of it: continue it from its last solved NLP, primal and
        # dual, in shorter steps. Its retries went back to that point with fresh
        # multipliers; on TFPOB (STEP_3) only the warm ones get past sigma 1e-2,
        # before another relaxation from w0. No retries: where the first warm
        # step fails too (DSCSP_023), a cold retry of it is the costly NLP again.
        remaining = self.time_limit - self.elapsed()
        if remaining <= 0:
            return w, phase1
        state = run.last_solved
        run = self.identified(
            homotopy.iterate(
                p=p,
                resume=state,
                kappa=opts.resume_kappa,
                max_retries=0,
                time_limit=remaining,
                run_limit=self.run_limit,
            ),
            keep=False,
        )
        phase1 = _merged(phase1, run)
        if run.finished or run.last_solved is not state:
            # (No NLP solved: its end is the point just concluded.)
            w = self.conclude(run, last)
        return w, phase1

    def identified(self, run: HomotopyRun, *, keep: bool) -> MpccResult:
        """The homotopy ``run``, ended by the first branch NLP that `identify` accepts
        (tried after every solved NLP below ``identify_below``); ``keep``: its
        solved points are starts of the violation measure."""
        opts = self.opts
        for step in run:
            if not step.solved:
                continue
            if keep and len(self.relaxed) < opts.infeasibility_starts:
                self.relaxed.append(step.w)
            if step.converged or step.comp_residual > opts.identify_below:
                continue
            finished = self.identify(step.w)
            if finished is not None:
                return run.finish(finished)
        return run.result()

    def identify(self, w_k: np.ndarray) -> np.ndarray | None:
        """Phase I's point if the branch of the relaxed point ``w_k`` ends it; else None."""
        mpcc, opts, p = self.mpcc, self.opts, self.p
        if self.elapsed() > self.time_limit:
            return self.cheapest() if self.accepted else None
        mask = self.solver.branch.branch_at(w_k, p)
        key = mask.tobytes()
        if key in self.tried:
            # The same branch again: its BNLP (from a nearby point) failed
            # or was dear already; relax further before trying another.
            return self.ahead_or_end()
        self.tried.add(key)
        w_b, ok = self.bnlp(w_k, mask)
        if not ok:
            return self.ahead_or_end()
        f_b = mpcc.objective_value(w_b, p)
        self.found.append((f_b, w_b))
        f_relaxed = mpcc.objective_value(w_k, p)
        # Relative, as NOSBENCH judges objectives: a floor of 1 would let a
        # branch 30 times dearer pass on a problem whose optimum is ~1e-5.
        if f_b <= f_relaxed + opts.branch_gap * abs(f_relaxed) + _GAP_FLOOR:
            self.accepted = True
        return self.ahead_or_end()

    def cheapest(self) -> np.ndarray:
        return min(self.found, key=lambda c: c[0])[1]

    def ahead_or_end(self) -> np.ndarray | None:
        """None to go on relaxing; else Phase I's point, the cheapest found."""
        if not self.accepted:
            return None  # no branch yet, or only dear ones: relax further
        early = self.elapsed() < 0.5 * self.time_limit
        if self.looked < self.opts.look_ahead and early:
            self.looked += 1
            return None
        return self.cheapest()

    def conclude(self, run: MpccResult, last: bool) -> np.ndarray:
        """Phase I's point after a homotopy ``run`` (``last``: no relaxation follows)."""
        p = self.p
        w = run.w
        if run.finished:
            return w
        # The homotopy's end, or its branch (also after a failed
        # homotopy), against the dear branches found on the way.
        end = w if self.solver.feasible(w, p) else None
        if end is None:
            mask = self.solver.branch.branch_at(w, p)
            if mask.tobytes() not in self.tried:
                w_b, ok = self.bnlp(w, mask)
                end = w_b if ok else None
        if end is not None:
            self.found.append((self.mpcc.objective_value(end, p), end))
        if self.found:
            return self.cheapest()
        if last or run.comp_residual <= self.opts.identify_below:
            # The feasibility LPEC has up to _MAX_BINARIES binaries (tens
            # of seconds of MILP): worth it near a branch, or as the last
            # resort, not before a fallback from far away (a relaxation
            # that failed at sigma ~ 1e-2).
            projected = self.projected_branch(w)
            if projected is not None:
                return projected
        return w

    def phase_two(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Phase II from ``w``: LPECs from a feasible, complementary point. The point
        reached, its branch, and whether the last LPEC certified it (no descent)."""
        mpcc, opts, p = self.mpcc, self.opts, self.p
        mask = branch_of(mpcc, w, p)
        if not self.solver.feasible(w, p):
            return w, mask, False
        f = mpcc.objective_value(w, p)
        rho = opts.lpec_rho
        while self.lpec.lpecs < opts.max_lpec and rho >= opts.lpec_rho_min:
            if self.elapsed() > self.time_limit:
                break
            t0 = time.perf_counter()
            out = self.solver.lpec.solve(w, p, mask, rho, time_limit=self.lpec_time_limit())
            self.lpec.lpecs += 1
            self.lpec.time += time.perf_counter() - t0
            if out is None:
                break
            if out.value >= -opts.descent_tol * max(1.0, abs(f)):
                return w, mask, True  # no descent within the trust region
            w_new, ok = self.bnlp(w + out.d, out.mask, opts.step_max_iter)
            f_new = mpcc.objective_value(w_new, p) if ok else math.inf
            if ok and f_new < f - opts.descent_tol * max(1.0, abs(f)):
                w, f, mask = w_new, f_new, branch_of(mpcc, w_new, p)
                rho = opts.lpec_rho
            else:
                rho *= 0.1
        return w, mask, False

    # -- the pieces -------------------------------------------------------------

    def bnlp(
        self, w: np.ndarray, mask: np.ndarray, max_iter: int | None = None
    ) -> tuple[np.ndarray, bool]:
        """The branch NLP of ``mask`` from ``w``: its point, and whether it is feasible."""
        p = self.p
        if self.time_left() <= 0:
            # Past the deadline IPOPT would stop at its first iteration, after
            # its set-up (seconds on a large MPCC): the point as it is.
            return w, self.solver.feasible(w, p)
        t0 = time.perf_counter()
        w_b, status, iterations = self.solver.branch.solve(
            w, p, mask, deadline=self.deadline, max_iter=max_iter
        )
        self.branch.nlps += 1
        self.branch.iterations += iterations
        self.branch.time += time.perf_counter() - t0
        # The point is what counts, not IPOPT's verdict: a BNLP stopped by its
        # iteration limit is often feasible and exactly complementary already
        # (its optimality error stalls near ``tol``). Such a point is a valid
        # start for Phase II, whose LPEC then judges its stationarity.
        if not self.solver.feasible(w_b, p) and self.solver.tolerance_solver().needed(p, mask):
            # A zero side whose floor is positive but within the bound tolerance
            # (NOSBENCH RFB1S): the exact branch NLP made its other side zero.
            w_t = self.tolerance_branch(w, mask, max_iter)
            if w_t is not None:
                return w_t, True
        return w_b, self.solver.feasible(w_b, p)

    def tolerance_branch(
        self, w: np.ndarray, mask: np.ndarray, max_iter: int | None = None
    ) -> np.ndarray | None:
        """The objective's minimum on the branch ``mask`` from ``w``, feasible within
        the bound tolerance (`ToleranceBranchNlp`), where the exact branch NLP failed."""
        nlp = self.solver.tolerance_solver()
        if self.time_left() <= (0.0 if nlp.built else 2.0 * self.solver.build_time):
            return None  # (building it would overrun the limit)
        t0 = time.perf_counter()
        out = nlp.solve(w, self.p, mask, deadline=self.deadline, max_iter=max_iter)
        self.branch.time += time.perf_counter() - t0
        if out is None:
            return None
        self.branch.nlps += 1
        self.branch.iterations += out[2]
        return out[0] if self.solver.feasible(out[0], self.p) else None

    def projected_branch(self, w: np.ndarray) -> np.ndarray | None:
        """A feasible BNLP solution near an infeasible point, by a feasibility LPEC.

        The pairs that are small on both sides (within ten times the worst
        pair) choose their branch by binaries so that the linearised
        constraints are met as closely as possible; that branch's BNLP is
        solved from the moved point.
        """
        mpcc, p = self.mpcc, self.p
        if self.time_left() <= 0:
            return None
        G, H = mpcc.complementarity_values(w, p)
        small = np.minimum(np.abs(G), np.abs(H))
        scale = 10.0 * max(float(small.max(initial=0.0)), self.opts.biactive_tol)
        free = np.flatnonzero((np.abs(G) <= scale) & (np.abs(H) <= scale))
        if free.size > _MAX_BINARIES:
            free = free[np.argsort(np.maximum(np.abs(G), np.abs(H))[free])[:_MAX_BINARIES]]
        t0 = time.perf_counter()
        out = self.solver.lpec.solve(
            w,
            p,
            branch_of(mpcc, w, p),
            1.0,
            free=free,
            feasibility=True,
            time_limit=self.lpec_time_limit(),
        )
        # (Counted with the branch phase: its time is the BNLP search's.)
        self.branch.lpecs += 1
        self.branch.time += time.perf_counter() - t0
        if out is None:
            return None
        w_b, ok = self.bnlp(w + out.d, out.mask)
        return w_b if ok else None

    def after_phase_one(
        self, w: np.ndarray, relaxed: list[np.ndarray]
    ) -> tuple[np.ndarray, InfeasibilityCertificate | None]:
        """``(w, certificate)`` after a Phase I without a feasible point.

        The violation measure is minimised from Phase I's point, then from its
        first solved relaxed points (loose relaxations, far from the branch
        that failed) and its start (``relaxed[-1]``), each while time is left:
        a point that violates nothing by more than ``constraint_tol`` gives its
        branch NLP, which ends the search if feasible; if it is not, the point
        is returned uncertified. Otherwise the certificate of the least violation found is returned
        (``None`` if no start ended at a certified point).
        """
        best: ViolationResult | None = None
        near: ViolationResult | None = None
        for start in [w, *relaxed]:
            built = self.solver.violation_built
            if self.time_left() <= (0.0 if built else 2.0 * self.solver.build_time):
                self.out_of_time = True
                break
            out = self.minimise_violation(start)
            if out.certificate is not None:
                if best is None or out.violation < best.violation:
                    best = out
                continue
            done = self._near_feasible(out)
            if done is not None:
                return done, None
            if self._within_tol(out.w) and (near is None or out.violation < near.violation):
                near = out
        if near is not None:
            # A point that violates nothing by more than constraint_tol refutes
            # any certificate of the other starts: not infeasible, just not
            # exactly complementary (its branch NLP failed; degenerate branches).
            return near.w, None
        if best is None or best.certificate is None:
            return w, None
        return self._dive(best, relaxed[-1])

    def _within_tol(self, w: np.ndarray) -> bool:
        largest = max(
            self.mpcc.constraint_violation(w, self.p),
            self.mpcc.complementarity_residual(w, self.p),
        )
        return largest <= self.opts.constraint_tol

    def _near_feasible(self, out: ViolationResult) -> np.ndarray | None:
        """A feasible point from the measure's uncertified point ``out``, if it gives one."""
        if not self._within_tol(out.w):
            return None
        # Feasible to the NLP's accuracy: its branch NLP makes it exact.
        w_b, ok = self.bnlp(out.w, out.mask)
        if ok:
            return w_b
        w_t = self.tolerance_branch(out.w, out.mask)
        if w_t is not None:
            return w_t
        if self.solver.feasible(out.w, self.p):
            return out.w
        return None

    def _dive(
        self, best: ViolationResult, start: np.ndarray
    ) -> tuple[np.ndarray, InfeasibilityCertificate | None]:
        """Before the claim of ``best``, the branches depth first from Phase I's start
        (the measure's minima are local; on NOSBENCH RFB1S every start ends at a
        positive one while feasible branches exist)."""
        assert best.certificate is not None
        search = "not run"
        if self.time_left() > 0:
            t0 = time.perf_counter()
            outcome, w_d, mask_d, nodes = dive(
                self.mpcc,
                start,
                self.p,
                nlp=self.solver.violation_solvers()[0],
                deadline=self.deadline,
                feasible_tol=self.opts.constraint_tol,
            )
            self.violation.nlps += nodes
            self.violation.time += time.perf_counter() - t0
            search = outcome
            if outcome == "feasible" and w_d is not None and mask_d is not None:
                w_b, ok = self.bnlp(w_d, mask_d)
                if ok:
                    return w_b, None
                w_t = self.tolerance_branch(w_d, mask_d)
                # (Else feasible to constraint_tol, maybe not exactly complementary.)
                return (w_d if w_t is None else w_t), None
        return best.w, replace(best.certificate, search=search)

    def minimise_violation(self, w: np.ndarray) -> ViolationResult:
        """`minimise_violation` from ``w`` within the deadline; its `ViolationResult`."""
        nlp, lpec = self.solver.violation_solvers()
        out = minimise_violation(
            self.mpcc,
            w,
            self.p,
            nlp=nlp,
            lpec=lpec,
            deadline=self.deadline,
            max_lpec=self.opts.infeasibility_lpecs,
            feasible_tol=self.opts.constraint_tol,
        )
        self.violation.nlps += out.nlps
        self.violation.lpecs += out.lpecs
        self.violation.iterations += out.iterations
        self.violation.time += out.nlp_time
        self.violation.lpec_time += out.lpec_time
        return out

    def stationarity(self, w: np.ndarray, mask: np.ndarray) -> tuple[str, int]:
        """``(type, n_biactive)`` from the tightened NLP's multipliers at ``w``."""
        tol = self.opts.biactive_tol
        G, H = self.mpcc.complementarity_values(w, self.p)
        both = (np.abs(G) <= tol) & (np.abs(H) <= tol)
        if not np.any(both):
            return "S", 0
        if self.time_left() <= 0:  # a classification is not worth the overshoot
            return "unknown", int(np.count_nonzero(both))
        t0 = time.perf_counter()
        # Only a classification: within the budget of a step's BNLP (the
        # tightened NLP of a degenerate point can stall to IPOPT's own limit).
        branch = self.solver.branch
        _, status, iterations = branch.solve(
            w, self.p, mask, both=both, deadline=self.deadline, max_iter=self.opts.step_max_iter
        )
        self.branch.nlps += 1
        self.branch.iterations += iterations
        self.branch.time += time.perf_counter() - t0
        nus = branch.side_multipliers(both) if ipopt_succeeded(status) else None
        kind = "unknown" if nus is None else classify_stationarity(*nus)
        return kind, int(np.count_nonzero(both))

    def result(
        self,
        w: np.ndarray,
        phase1: MpccResult | None,
        kind: str,
        n_biactive: int,
        certificate: InfeasibilityCertificate | None,
    ) -> MpccResult:
        mpcc, p = self.mpcc, self.p
        if phase1 is None:  # started from a given point, no homotopy
            phase1 = MpccResult(
                w=w,
                f=math.nan,
                comp_residual=math.nan,
                status=Status.SOLVED,
                message="started from the given point",
                lam_x=np.zeros(mpcc.n_w),
                lam_g=np.zeros(int(mpcc.g.numel())),
                nlp_stats=(),
                cpu_time=0.0,
            )
        violation = mpcc.constraint_violation(w, p)
        residual = mpcc.complementarity_residual(w, p)
        solved = violation <= self.opts.constraint_tol and residual <= (
            self.solver.homotopy_options.comp_tol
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
            if time.perf_counter() >= self.deadline or self.out_of_time:
                status = Status.TIME_LIMIT  # stopped, whatever Phase I's last NLP said
            message = (
                f"no feasible complementary point: violation {violation:.1e}, "
                f"complementarity {residual:.1e} ({phase1.message})"
            )
            if self.out_of_time:
                message += "; no time left for the infeasibility search"
        b, lp, v = self.branch, self.lpec, self.violation
        phases = (
            homotopy_phase(phase1.nlp_stats),
            PhaseStats("branch", nlps=b.nlps, ipopt_iterations=b.iterations, time=b.time),
            PhaseStats("lpec", lpecs=lp.lpecs, time=lp.time),
            PhaseStats(
                "infeasibility",
                nlps=v.nlps,
                lpecs=v.lpecs,
                ipopt_iterations=v.iterations,
                time=v.time + v.lpec_time,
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
            cpu_time=time.perf_counter() - self.t_start,
            constraint_violation=violation,
            stationarity=kind if solved else "unknown",
            n_biactive=n_biactive,
            phases=phases,
            infeasibility=certificate,
        )


class _Homotopies:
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

    def __iter__(self) -> Iterator[HomotopySolver]:
        return (self[k] for k in range(len(self)))


def _shares_a_side(mpcc: Mpcc) -> bool:
    return int(grouped_pairs(mpcc.G, mpcc.H)[0].numel()) < mpcc.n_comp


def _merged(first: MpccResult, second: MpccResult) -> MpccResult:
    """The second homotopy's outcome, with the work of both."""
    return replace(
        second,
        nlp_stats=first.nlp_stats + second.nlp_stats,
        cpu_time=first.cpu_time + second.cpu_time,
    )
