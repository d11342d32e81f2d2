"""The per-step strategy: a predicted branch, located switches, else the homotopy.

A step is first tried on the branch its guess predicts (branch Newton, no
NLP), then with the switches that `StepProblem.switch_candidates` locates;
only where both fail does the relaxation homotopy run, each of its solved
NLPs finished by a branch solve where one succeeds (the simulation's stopping
rule, `SimulationOptions.polish`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fesd.mpcc import BranchSolution, branch_by_trend
from fesd.results import StepStats
from fesd.simulation.step_problem import StepProblem
from fesd.status import Status

__all__ = ["StepOutcome", "solve_step"]

#: What `solve_step` returns: the solution (or last iterate), its statistics, the
#: iterates at which the equations were not finite, whether an NLP evaluation was
#: not finite, and the readout of the solution where the solve gave it (else None).
StepOutcome = tuple[np.ndarray, StepStats, list[np.ndarray], bool, Any]


def solve_step(
    problem: StepProblem,
    k: int,
    t_now: float,
    w_guess: np.ndarray,
    pvec: np.ndarray,
    can_split: bool = False,
) -> StepOutcome:
    """Solve step ``k`` (from time ``t_now``) from ``w_guess`` with parameters ``pvec``.

    Returns the solution (or last iterate), its statistics, the iterates at
    which the equations were not finite (the homotopy's first), whether an
    NLP evaluation was not finite (which ends the step attempt), and the
    readout of the solution where the solve gave it (else None).

    ``can_split``: the caller splits a failed step; a step whose branch solves
    show that it holds more switches than its elements fails at once (method
    ``"split"``), without the homotopy.
    """
    attempt = _Attempt(problem, k, t_now, pvec)
    if problem.simulation.predict_active_set:
        done = attempt.predicted(w_guess, can_split)
        if done is not None:
            return done
    return attempt.homotopy(w_guess)


@dataclass
class _Attempt:
    """One attempt at a step: the work it counts and the points it met."""

    problem: StepProblem
    k: int
    t_now: float
    pvec: np.ndarray
    newton_iters: int = 0
    #: Iterates at which a branch solve met a non-finite value.
    undefined: list[np.ndarray] = field(default_factory=list)
    #: A branch solve finished the homotopy.
    polished: bool = False
    #: The homotopy points a finish was tried at (for the trend of the next).
    iterates: list[np.ndarray] = field(default_factory=list)

    def stats(self, method: str, w: np.ndarray, status: Status, message: str, **work) -> StepStats:
        # cpu_time is the caller's: it times the whole step.
        comp = work.get("comp")
        if comp is None:
            comp = self.problem.mpcc.complementarity_residual(w, self.pvec)
        return StepStats(
            step=self.k,
            t_start=self.t_now,
            method=method,
            polished=work.get("polished", False),
            nlp_solves=work.get("nlp_solves", 0),
            ipopt_iterations=work.get("ipopt_iterations", 0),
            newton_iterations=self.newton_iters,
            comp_residual=comp,
            cpu_time=0.0,
            status=status,
            message=message,
        )

    def branch_solve(self, w0: np.ndarray, mask: np.ndarray, **kw: Any) -> BranchSolution:
        sol = self.problem.newton.solve(w0, self.pvec, mask, **kw)
        self.newton_iters += sol.iterations
        if sol.nonfinite:
            self.undefined.append(sol.w)
        return sol

    def candidate_solve(self, w0: np.ndarray) -> BranchSolution:
        """The branch solve of a switch candidate ``w0`` (the branch it suggests, no
        variable held): in one call where one stands for it (`StepProblem.solve_branch`)."""
        mask = self.problem.newton.mask_from(w0, self.pvec)
        sol = self.problem.solve_branch(w0, self.pvec, mask)
        if sol is None:
            return self.branch_solve(w0, mask)
        self.newton_iters += sol.iterations
        if sol.nonfinite:
            self.undefined.append(sol.w)
        return sol

    def without_nlp(self, method: str, w: np.ndarray, message: str) -> StepOutcome:
        return w, self.stats(method, w, Status.SOLVED, message), self.undefined, False, None

    def predicted(self, w_guess: np.ndarray, can_split: bool) -> StepOutcome | None:
        """The step on its predicted branch, or with located switches; ``None``: the
        homotopy's turn."""
        problem, pvec = self.problem, self.pvec
        fast = problem.solve_predicted(w_guess, pvec)
        if fast is not None and fast[0].accepted:
            sol, comp, out = fast
            self.newton_iters = sol.iterations
            stat = self.stats("predicted", sol.w, Status.SOLVED, sol.message, comp=comp)
            return sol.w, stat, self.undefined, False, out
        if fast is not None:
            branch = fast[0]
            self.newton_iters += branch.iterations
        else:
            # Nothing switches in a predicted step: its grid is equidistant.
            mask = problem.newton.mask_from(w_guess, pvec)
            branch = self.branch_solve(w_guess, mask, fixed=problem.fixed_when_predicted)
        if branch.accepted:
            return self.without_nlp("predicted", branch.w, branch.message)
        if not problem.options.fesd:
            return None
        done, beyond = self._switches(w_guess, branch)
        if done is not None or not (beyond and can_split and not self.undefined):
            return done
        # No solution of this step with its elements: split it now rather than
        # after a homotopy that cannot succeed. (Not where a branch solve met a
        # non-finite value: shorter steps go there too, and the homotopy's guard
        # ends the step at once, naming the expression.)
        message = (
            f"{beyond} located switch(es) leave the step infeasible, and no further "
            "switch fits its elements"
        )
        stat = self.stats("split", branch.w, Status.FAILED, message)
        return branch.w, stat, self.undefined, False, None

    def _switches(
        self, w_guess: np.ndarray, branch: BranchSolution
    ) -> tuple[StepOutcome | None, int]:
        """The step with one or two located switches, if a branch solve places them;
        and the number of located switches after which the step stays infeasible
        with no further switch placed (the step holds more than its elements can)."""
        problem, pvec = self.problem, self.pvec
        newton_tol = problem.simulation.newton_tol
        x = pvec[problem.param_slice("x0")]
        p = problem.pt_at_start(pvec)
        active = problem.active_sets(w_guess, pvec)
        beyond = 0
        for cand in problem.switch_candidates(x, p, active, branch.w, pvec):
            w_try = problem.guess(x, cand.algs, cand.h)
            sol = self.candidate_solve(w_try)
            if sol.accepted and problem.well_formed(sol.w):
                return self.without_nlp(
                    "predicted_switch", sol.w, "switch located by a branch solve"
                ), beyond
            if sol.residual > newton_tol:
                continue
            # The first switch is placed but the step is infeasible after it:
            # a second one follows in the same step.
            second = False
            for w_two, _ in problem.later_switch_candidates(x, p, cand, sol.w, pvec):
                sol2 = self.candidate_solve(w_two)
                if sol2.accepted and problem.well_formed(sol2.w):
                    return self.without_nlp(
                        "predicted_switch", sol2.w, "two switches located by branch solves"
                    ), beyond
                second = second or sol2.residual <= newton_tol
            if problem.well_formed(sol.w) and not second:
                beyond += 1
        return None, beyond

    def finish(self, w: np.ndarray) -> np.ndarray | None:
        """A branch solution at the homotopy point ``w``, if one is accepted and well formed."""
        problem, pvec = self.problem, self.pvec
        masks = [problem.newton.mask_from(w, pvec)]
        if self.iterates:
            # Where the smaller side is not the zero one, the trend tells.
            trend = branch_by_trend(problem.mpcc, self.iterates[-1], w, pvec)
            if np.any(trend != masks[0]):
                masks.append(trend)
        self.iterates.append(np.array(w, dtype=float))
        for mask in masks:
            sol = self.branch_solve(w, mask)
            if sol.accepted and problem.well_formed(sol.w):
                self.polished = True
                return sol.w
        return None

    def homotopy(self, w_guess: np.ndarray) -> StepOutcome:
        """The step by the homotopy, finished by a branch solve where one succeeds: after
        every solved NLP below ``polish_below``, and at its end."""
        opts = self.problem.simulation
        run = self.problem.homotopy.iterate(w_guess, self.pvec)
        result = None
        for step in run:
            finishing = opts.polish and step.solved and not step.converged
            if finishing and step.comp_residual <= opts.polish_below:
                finished = self.finish(step.w)
                if finished is not None:
                    result = run.finish(finished)
                    break
        if result is None:
            result = run.result()
        if result.nonfinite is not None:
            # The NLP's point first: the failure hint names the expression there.
            self.undefined.insert(0, result.nonfinite)
        w = result.w
        if result.success and opts.polish and not self.polished:
            finished = self.finish(w)
            if finished is not None:
                w = finished
        stat = self.stats(
            "homotopy",
            w,
            result.status,
            result.message,
            polished=self.polished,
            nlp_solves=result.n_nlp,
            ipopt_iterations=result.iterations,
        )
        return w, stat, self.undefined, result.nonfinite is not None, None
