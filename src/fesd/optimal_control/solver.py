"""The solve of a transcription: the homotopy, finished by branch NLPs."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fesd.mpcc import (
    BranchNlp,
    HomotopyOptions,
    HomotopyRun,
    HomotopySolver,
    MpccResult,
    NlpSolveStats,
    branch_ipopt,
    ipopt_succeeded,
)
from fesd.optimal_control.options import FreeTime
from fesd.optimal_control.transcription import (
    BRANCH_ACTIVE,
    Transcription,
    UndefinedGuess,
)
from fesd.progress import Progress
from fesd.results import (
    OcpResult,
    StageStates,
    active_sets,
    element_times,
    failure_hint,
    grid_of,
)
from fesd.status import Status

# Relative slack by which a branch NLP may exceed the cost of the relaxed point
# it starts from (the relaxation's cost approaches the MPCC's from below).
_BRANCH_COST_SLACK = 1e-3
# Branch NLP rounds that may add boundaries to exact step equilibration, and
# the residual of eta * dh that calls for one.
_BRANCH_ROUNDS = 3
_STEP_EQ_TOL = 1e-9
# An element shorter than this fraction of the nominal length in a homotopy
# point has collapsed (see OcpSolver._absorb_collapsed).
_COLLAPSED = 1e-2
# An element a branch NLP leaves shorter than this fraction of the nominal length
# sits at its bound h = 0 (interior-point solutions stop about 1e-10 above it); a
# switch close to an element boundary leaves far longer ones (1e-3 on the
# sliding-mode OCP).
_BRANCH_COLLAPSED = 1e-6


# A failed solve's iterate "runs away" where a state, control or free final time
# exceeds this in magnitude (an unbounded cost drives IPOPT's iterates to 1e11 and
# beyond; a user's problem scaled that far is out of IPOPT's reach anyway).
_RUNAWAY = 1e8
# A user constraint counts as violated in a failure message beyond this (the
# feasibility a branch solution must meet).
_VIOLATED = 1e-6
# At most this many constraints or variables are named in a failure message.
_LISTED = 3


@dataclass
class _Run:
    """What one solve counts and reports: branch NLPs, and a progress report per NLP."""

    t_start: float = 0.0
    report: Callable[[Progress], object] | None = None
    branch_solves: int = 0
    branch_stats: list[NlpSolveStats] = field(default_factory=list)
    #: NLPs reported so far.
    n_nlp: int = 0

    def nlp_done(self, detail: str) -> None:
        """Report one more NLP (if there is a report)."""
        if self.report is None:
            return
        self.n_nlp += 1
        elapsed = time.perf_counter() - self.t_start
        self.report(Progress("ocp", "NLP", self.n_nlp, None, elapsed, detail=detail))


class OcpSolver:
    """Solving a `Transcription`: the homotopy, the branch NLP that finishes it, the result.

    Keeps the solvers it built (per set of options) for later solves; what one
    solve counts lives in its `_Run`.
    """

    def __init__(self, transcription: Transcription) -> None:
        self.tr = transcription
        self._homotopy: HomotopySolver | None = None
        self._branch: tuple[HomotopyOptions, BranchNlp] | None = None

    def solve(
        self,
        x_guess,
        u_guess,
        p_values: np.ndarray,
        options: HomotopyOptions,
        report=None,
        *,
        x0: np.ndarray | None = None,
        start: np.ndarray | None = None,
    ) -> OcpResult:
        """Solve from the guesses with the model parameters ``p_values``; ``x0`` replaces
        the fixed initial state; ``start`` (a previous solution) the initial guess."""
        t_start = time.perf_counter()
        tr = self.tr
        o = tr.data.options
        if self._homotopy is None or self._homotopy.options != options:
            self._homotopy = HomotopySolver(tr.mpcc_homotopy, options)
        solver = self._homotopy
        run = _Run(t_start, report)
        p = tr.parameters(p_values, x0=x0)
        try:
            w = tr.initial_guess(x_guess, u_guess, p) if start is None else self._start(start, p)
        except UndefinedGuess as err:
            w = np.clip(tr.mpcc_relaxed.w0, tr.mpcc_relaxed.lbw, tr.mpcc_relaxed.ubw)
            return self._result(w, p, Status.FAILED, str(err), (), False, run, t_start)
        stats: list[NlpSolveStats] = []
        if o.method.continuation:
            result = None
            for sigma in o.method.continuation:
                p = tr.parameters(p_values, sigma, x0)
                result = self._homotopy_of(
                    solver.iterate(
                        w,
                        p,
                        lam_x0=None if result is None else result.lam_x,
                        lam_g0=None if result is None else result.lam_g,
                    ),
                    run,
                )
                stats.extend(result.nlp_stats)
                w = result.w
                if not result.success:
                    break
            assert result is not None  # OcpOptions: smoothing_sigmas is not empty
        else:
            finish = (lambda w_k: self._finish(w_k, p, options, run)) if o.polish else None
            result = self._homotopy_of(solver.iterate(w, p), run, finish, o.polish_below)
            stats.extend(result.nlp_stats)
            w = result.w
        status, message = result.status, result.message
        if not status.success:
            if result.nonfinite is None:
                message += self._failure_hint(w, p) + self._diagnosis(w, p)
            else:
                message += self._failure_hint(result.nonfinite, p, "a point the solver tried")
        polished = result.finished
        if o.polish and not polished and result.success and tr.mpcc_exact.n_comp:
            w_pol = self._finish(w, p, options, run)
            if w_pol is not None:
                w, polished = w_pol, True
                message = message + "; finished by a branch solve"
            else:
                # Say so: without the branch solve the exact conditions (step
                # equilibration, exit conditions) hold only as far as they happen to.
                violation = tr.mpcc_exact.constraint_violation(w, p)
                message = (
                    message + "; no branch solve succeeded, so exact step equilibration and "
                    f"exit conditions are not imposed (violation {violation:.1e})"
                )
        out = self._result(w, p, status, message, tuple(stats), polished, run, t_start)
        if report is not None:
            note = f"cost {out.cost:.10g}" if out.success else f"failed: {out.message}"
            report(
                Progress("ocp", "NLP", run.n_nlp, None, out.solve_time, detail=note, finished=True)
            )
        return out

    def branch_nlp(
        self, w: np.ndarray, p: np.ndarray, options: HomotopyOptions
    ) -> tuple[np.ndarray, str]:
        """The branch NLP of the homotopy point ``w`` solved from it, as a solve tries
        it to finish the homotopy (without the test whether to accept it).

        Parameters
        ----------
        w : ndarray (n_w,)
            A point of the homotopy.
        p : ndarray
            The parameter vector (`Transcription.parameters`).
        options : HomotopyOptions
            The solve's options (the branch NLP's IPOPT limits and tolerance).

        Returns
        -------
        w_branch : ndarray (n_w,)
            Its solution.
        status : str
            IPOPT's return status.
        """
        w_b, status, _ = self._branch_nlp(w, p, options, _Run())
        return w_b, str(status)

    def branch_at(self, w: np.ndarray, p: np.ndarray, options: HomotopyOptions) -> np.ndarray:
        """The branch the point ``w`` suggests, per complementarity pair of the branch
        NLP: 1 where ``G_i`` is held at zero (`fesd.mpcc.BranchNlp.branch_at`)."""
        return self._branch_solver(options).branch_at(w, p)

    @staticmethod
    def _homotopy_of(
        homotopy: HomotopyRun,
        run: _Run,
        finish: Callable[[np.ndarray], np.ndarray | None] | None = None,
        finish_below: float = 0.0,
    ) -> MpccResult:
        """Run ``homotopy``, reporting each NLP; ``finish`` (a branch NLP) is tried after
        every solved NLP whose residual is below ``finish_below`` until one succeeds."""
        for step in homotopy:
            st = step.stats
            run.nlp_done(
                f"homotopy sigma = {st.sigma:.1e}, comp. residual {st.comp_residual:.1e}, "
                f"{st.iterations} IPOPT iterations"
            )
            if finish is None or not step.solved or step.converged:
                continue
            if step.comp_residual <= finish_below:
                finished = finish(step.w)
                if finished is not None:
                    return homotopy.finish(finished)
        return homotopy.result()

    def _start(self, start: np.ndarray, p: np.ndarray) -> np.ndarray:
        """A previous solution as the initial guess: within the bounds, with this
        solve's initial state."""
        tr = self.tr
        w = np.clip(start, tr.mpcc_relaxed.lbw, tr.mpcc_relaxed.ubw)
        x0 = tr.x0_of(p)
        if x0 is not None:
            w[tr.builder.variables.index(tr.x0).ravel()] = x0
        fixed = tr.start_values(p)
        if fixed is not None:
            # And the start's multipliers of that x0 (the previous ones are of its x0).
            w[fixed[0]] = fixed[1]
        return np.clip(w, tr.mpcc_relaxed.lbw, tr.mpcc_relaxed.ubw)

    def _failure_hint(self, w: np.ndarray, p: np.ndarray, what: str = "the last iterate") -> str:
        """What a failed solve's message adds: a model expression that is not finite
        at a stage of ``w`` (``what`` it is), or a known limitation of the scheme."""
        read = self.tr.readout(w, p)
        xs, h, u = read.xs, read.h, read.u
        d = self.tr.data.discretization
        _, t_stages = element_times(h, d.tableau.c)
        # The control of each stage: that of its element's interval.
        interval = np.repeat(np.arange(t_stages.shape[0]) // d.n_elements, d.tableau.n_stages)
        tried = [StageStates(xs, t_stages.ravel(), u[interval])]
        where = "at t = {t:.6g} of " + what
        return failure_hint(self.tr.finite_check, self.tr.p_model_of(p), tried, d, where)

    def _diagnosis(self, w: np.ndarray, p: np.ndarray) -> str:
        """What a failed solve's message adds about the problem: the variables that
        run away (an unbounded problem), else the user's constraints most violated
        at the returned point and those at a bound there (an infeasible one)."""
        tr = self.tr
        model = tr.data.model
        read = tr.readout(w, p)
        xb, xs, u, T = read.xb, read.xs, read.u, read.T
        series = [(str(model.x[i]), np.concatenate([xb[:, i], xs[:, i]])) for i in range(model.n_x)]
        series += [(str(model.u[j]), u[:, j]) for j in range(model.n_u)]
        if isinstance(tr.data.t_final, FreeTime):
            series.append(("T", np.ravel(T)))
        runaway = sorted(
            (
                (float(np.max(np.abs(v))), name)
                for name, v in series
                if np.max(np.abs(v)) > _RUNAWAY
            ),
            reverse=True,
        )
        if runaway:
            return "; the iterate runs away (an unbounded problem?): " + ", ".join(
                f"|{name}| reaches {big:.2g}" for big, name in runaway[:_LISTED]
            )
        rows = tr.constraint_report(w, p)
        violated = [(label, v) for label, v, _ in rows if v > _VIOLATED]
        if not violated:
            return ""
        text = "; most violated at the returned point: " + ", ".join(
            f"{label} by {v:.2g}" for label, v in violated[:_LISTED]
        )
        active = [label for label, v, at_bound in rows if at_bound and v <= _VIOLATED]
        if active:
            text += "; inequalities at a bound there: " + ", ".join(active[:_LISTED])
        return text

    def _finish(self, w: np.ndarray, p: np.ndarray, options: HomotopyOptions, run: _Run):
        """The branch NLP's solution, if it is exactly complementary, feasible and
        not worse than the relaxed point (a worse one means a wrong branch); else None."""
        run.branch_solves += 1
        w_pol, ipopt_status, _ = self._branch_nlp(w, p, options, run)
        run.nlp_done(f"branch NLP {ipopt_status}")
        exact = self.tr.mpcc_exact
        f_relaxed, f_branch = exact.objective_value(w, p), exact.objective_value(w_pol, p)
        ok = (
            ipopt_succeeded(ipopt_status, acceptable=False)
            and exact.complementarity_residual(w_pol, p) <= options.comp_tol
            and exact.constraint_violation(w_pol, p) <= 1e-6
            and f_branch <= f_relaxed + _BRANCH_COST_SLACK * max(1.0, abs(f_relaxed))
        )
        return w_pol if ok else None

    def _branch_solver(self, options: HomotopyOptions) -> BranchNlp:
        """The branch NLP, built once per set of solver options."""
        if self._branch is None or self._branch[0] != options:
            # Smooth and started close to its solution: IPOPT's defaults, not the
            # homotopy's barrier tuning, and the final tolerance.
            ipopt = branch_ipopt(options)
            switchable = ca.vertcat(
                *[b.expr for b in self.tr.step_equilibration], *[b.expr for b in self.tr.exits]
            )
            self._branch = (options, BranchNlp(self.tr.mpcc_branch, ipopt, switchable=switchable))
        return self._branch[1]

    def _collapsed(self, w: np.ndarray, p: np.ndarray, fraction: float = _COLLAPSED) -> np.ndarray:
        """Per element: shorter than ``fraction`` of the nominal length at ``w``."""
        h = self.tr.readout(w, p).h
        return h < fraction * float(np.sum(h)) / h.size

    def _absorb_collapsed(
        self, w: np.ndarray, p: np.ndarray, also: np.ndarray | None = None
    ) -> np.ndarray:
        """The homotopy point with every collapsed element (and those marked in
        ``also``) given its neighbour's algebraics (the nearest earlier element of
        its interval that has not collapsed, else the nearest later one).

        A relaxation homotopy can pile elements up at a switch; an element of
        length about zero has all its points at one state, so its weights
        say nothing, and taken as they are they would mark two switch
        boundaries around it and keep it collapsed in the branch. Given a
        neighbour's active set it is an ordinary element again: step
        equilibration makes it as long as that neighbour.
        """
        n_fe = self.tr.data.discretization.n_elements
        reg = self.tr.builder.variables
        w = w.copy()
        collapsed = self._collapsed(w, p) if also is None else self._collapsed(w, p) | also
        for n in np.flatnonzero(collapsed):
            first = (int(n) // n_fe) * n_fe
            # The nearest element of the same interval that has not collapsed.
            before = [m for m in range(n - 1, first - 1, -1) if not collapsed[m]]
            after = [m for m in range(n + 1, first + n_fe) if not collapsed[m]]
            if not before and not after:
                continue
            source = self.tr.elements[(before or after)[0]]
            for mine, theirs in zip(self.tr.elements[n].stages, source.stages, strict=True):
                for name, sym in mine.alg.items():
                    w[reg.index(sym).ravel()] = w[reg.index(theirs.alg[name]).ravel()]
        return w

    def _branch_nlp(self, w: np.ndarray, p: np.ndarray, options: HomotopyOptions, run: _Run):
        out = self._branch_nlp_of(w, p, options, run)
        # A branch whose solution collapses an element that has a length at the
        # homotopy point gave that element an active set it can only have with zero
        # length (after a start on a switching surface: the weight a relaxation leaves
        # on the far side in the first element, read as a sliding mode). Given its
        # neighbour's active set it is an ordinary element again; that branch is kept
        # unless it fails or costs more.
        collapsed = self._collapsed(out[0], p, _BRANCH_COLLAPSED) & ~self._collapsed(w, p)
        if not collapsed.any():
            return out
        again = self._branch_nlp_of(w, p, options, run, collapsed)
        f = self.tr.mpcc_exact.objective_value
        if ipopt_succeeded(again[1], acceptable=False) and (
            not ipopt_succeeded(out[1], acceptable=False)
            or f(again[0], p) <= f(out[0], p) + _BRANCH_COST_SLACK * max(1.0, abs(f(out[0], p)))
        ):
            return again
        return out

    def _branch_nlp_of(
        self,
        w: np.ndarray,
        p: np.ndarray,
        options: HomotopyOptions,
        run: _Run,
        collapsed: np.ndarray | None = None,
    ):
        """The branch NLP of the homotopy point ``w``, its collapsed elements and those
        marked in ``collapsed`` given their neighbours' active sets."""
        w = self._absorb_collapsed(w, p, collapsed)
        branch = self._branch_solver(options)
        # The start's multipliers are data of the branch (see Transcription).
        fixed = self.tr.start_values(p)
        if fixed is not None:
            w[fixed[0]] = fixed[1]
        mask = branch.branch_at(w, p)

        def solve(**kw):
            # Every IPOPT solve of a branch NLP is recorded (OcpResult.branch_stats).
            t0 = time.perf_counter()
            w_b, status, iterations = branch.solve(w, p, mask, fixed=fixed, **kw)
            residual = self.tr.mpcc_exact.complementarity_residual(w_b, p)
            ok = ipopt_succeeded(status, acceptable=False)  # what _finish accepts
            elapsed = time.perf_counter() - t0
            run.branch_stats.append(
                NlpSolveStats(math.nan, residual, int(iterations), elapsed, str(status), ok)
            )
            return w_b, status, iterations

        if not self.tr.step_equilibration and not self.tr.exits:
            return solve()
        # The exact conditions on the branch: equal steps across every boundary
        # where the active set does not change (step equilibration), and the
        # leaving weight zero at every pure exit (exit condition). Where the
        # guess of equal-step boundaries was short, the solution shows it
        # (eta * dh != 0): add them and solve again.
        sides = self.tr.stage_sides(w, p)
        n_s = self.tr.data.discretization.tableau.n_stages
        sets = active_sets(sides.reshape(-1, n_s, sides.shape[1]), BRANCH_ACTIVE)
        equal = np.array([sets[a] == sets[b] for a, b, _ in self.tr.step_equilibration], dtype=bool)
        exit_on = [
            np.isin(
                np.arange(int(ca.SX(end).numel())),
                sorted(self.tr.reformulation.pure_exits(sets[a], sets[b])),
            )
            for a, b, end in self.tr.exits
        ]
        for _ in range(_BRANCH_ROUNDS):
            on = np.concatenate([equal, *exit_on])
            w_b, status, iterations = solve(switched_on=on)
            residual = self.tr.step_equilibration_residual(w_b, p)
            missing = (np.abs(residual) > _STEP_EQ_TOL) & ~equal
            if not missing.any():
                break
            equal = equal | missing
        return w_b, status, iterations

    def _result(
        self,
        w: np.ndarray,
        p: np.ndarray,
        status: Status,
        message: str,
        stats: tuple[NlpSolveStats, ...],
        polished: bool,
        run: _Run,
        t_start: float,
    ) -> OcpResult:
        read = self.tr.readout(w, p)
        xb, xs, theta, h, u = read.xb, read.xs, read.theta, read.h, read.u
        d = self.tr.data.discretization
        n_s = d.tableau.n_stages
        n_el = h.size
        theta = theta.reshape(n_el, n_s, -1)
        grid = grid_of(h, theta, d.tableau.c)
        comp = self.tr.mpcc_exact.complementarity_residual(w, p)
        result = OcpResult(
            t=grid.t,
            x=xb,
            h=grid.h,
            t_stages=grid.t_stages,
            x_stages=xs.reshape(n_el, n_s, -1),
            theta=theta,
            u=u,
            t_controls=np.linspace(0.0, read.T, self.tr.data.n_intervals + 1),
            t_final=read.T,
            cost=read.cost,
            comp_residual=comp,
            constraint_violation=self.tr.mpcc_exact.constraint_violation(w, p),
            switch_times=grid.switch_times if self.tr.method.complementarity else np.zeros(0),
            status=status,
            message=message,
            nlp_stats=stats,
            polished=polished,
            branch_solves=run.branch_solves,
            branch_stats=tuple(run.branch_stats),
            build_time=self.tr.build_time,
            solve_time=time.perf_counter() - t_start,
            w=w,
            tableau=d.tableau,
        )
        data = self.tr.data
        return result.bind(data.x, data.u, data.p, data.T, self.tr.p_model_of(p))
