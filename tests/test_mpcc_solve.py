"""`fesd.mpcc.solve` with a solver object: a class of the user's, or a built instance."""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np
import pytest

from fesd.mpcc import (
    ActiveSetSolver,
    BranchNlp,
    HomotopyOptions,
    HomotopySolver,
    Mpcc,
    MpccResult,
    ipopt_succeeded,
    solve,
)
from fesd.status import Status


def _two_pairs() -> Mpcc:
    # min (a - 1)^2 + (b - 2)^2 + (c - 1)^2 + (d + 1)^2, 0 <= a ⟂ b >= 0,
    # 0 <= c ⟂ d >= 0. Per pair the branches give: a = 0 (b = 2, cost 1) or
    # b = 0 (a = 1, cost 4); c = 0 (d = 0, cost 2) or d = 0 (c = 1, cost 1).
    # Minimiser (0, 2, 1, 0), f = 1 + 1 = 2 (the four branches by hand).
    w = ca.SX.sym("w", 4)
    a, b, c, d = (w[i] for i in range(4))
    return Mpcc(
        w=w,
        p=ca.SX.sym("p", 0),
        f=(a - 1) ** 2 + (b - 2) ** 2 + (c - 1) ** 2 + (d + 1) ** 2,
        g=ca.SX(0, 1),
        lbg=[],
        ubg=[],
        G=ca.vertcat(a, c),
        H=ca.vertcat(b, d),
        lbw=[0, 0, 0, 0],
        ubw=[np.inf] * 4,
        w0=[0.5, 0.5, 0.5, 0.5],
        p0=[],
        name="two_pairs",
    )


class BranchEnumeration:
    """Every branch's NLP, the cheapest feasible one wins: exact for few pairs.

    A user's solver: ``BranchEnumeration(mpcc, max_pairs=...)`` and ``solve(w0, p)``.
    """

    def __init__(self, mpcc: Mpcc, max_pairs: int = 10) -> None:
        if mpcc.n_comp > max_pairs:
            raise ValueError(f"max_pairs: {mpcc.n_comp} pairs are too many to enumerate")
        self.mpcc = mpcc
        self.branch = BranchNlp(mpcc, {"tol": 1e-12})
        self.n_branches = 0

    def solve(self, w0: np.ndarray | None = None, p: np.ndarray | None = None) -> MpccResult:
        mpcc = self.mpcc
        w0 = mpcc.w0 if w0 is None else np.asarray(w0, dtype=float)
        p = mpcc.p0 if p is None else p
        best = None
        for mask in itertools.product((0.0, 1.0), repeat=mpcc.n_comp):
            w, status, _ = self.branch.solve(w0, p, np.array(mask))
            self.n_branches += 1
            if ipopt_succeeded(status) and mpcc.constraint_violation(w, p) <= 1e-9:
                f = mpcc.objective_value(w, p)
                if best is None or f < best[0]:
                    best = (f, w)
        w = w0 if best is None else best[1]
        return MpccResult(
            w=w,
            f=mpcc.objective_value(w, p),
            comp_residual=mpcc.complementarity_residual(w, p),
            status=Status.FAILED if best is None else Status.SOLVED,
            message=f"best of {2**mpcc.n_comp} branches",
            lam_x=np.zeros(mpcc.n_w),
            lam_g=np.zeros(0),
            nlp_stats=(),
            cpu_time=math.nan,
        )


def test_solve_takes_a_solver_class_of_the_users() -> None:
    mpcc = _two_pairs()
    result = solve(mpcc, BranchEnumeration, max_pairs=4)
    assert result.status == "solved", result.message
    # The minimiser by hand (docstring of _two_pairs), to IPOPT's tol 1e-12.
    np.testing.assert_allclose(result.w, [0, 2, 1, 0], atol=1e-8)
    assert result.f == pytest.approx(2.0, abs=1e-8)
    # solve measures at the point itself.
    assert result.comp_residual <= 1e-9 and result.constraint_violation <= 1e-6
    # The class's own options go to it; its errors are its own.
    with pytest.raises(ValueError, match="^max_pairs:"):
        solve(mpcc, BranchEnumeration, max_pairs=1)
    # The built-in methods agree on this problem (a local minimiser each; this
    # start leads both to the global one).
    assert solve(mpcc, "active_set").f == pytest.approx(2.0, abs=1e-6)


def test_solve_takes_a_built_solver_instance() -> None:
    mpcc = _two_pairs()
    solver = BranchEnumeration(mpcc)
    first = solve(mpcc, solver)
    again = solve(mpcc, solver, w0=np.ones(4))
    assert solver.n_branches == 8  # the same instance, twice
    np.testing.assert_allclose(first.w, again.w, atol=1e-8)
    with pytest.raises(ValueError, match="^max_pairs: options go to a solver class"):
        solve(mpcc, solver, max_pairs=3)
    with pytest.raises(ValueError, match="^method: the solver instance was built for another"):
        solve(_two_pairs(), solver)
    with pytest.raises(ValueError, match="^method: expected one of"):
        solve(mpcc, object())


def test_the_built_in_classes_are_their_names() -> None:
    mpcc = _two_pairs()
    by_name = solve(mpcc, "active_set")
    by_class = solve(mpcc, ActiveSetSolver)
    np.testing.assert_array_equal(by_class.w, by_name.w)
    assert [p.nlps for p in by_class.phases] == [p.nlps for p in by_name.phases]
    grouped = solve(mpcc, HomotopySolver, relaxation="scholtes_grouped")
    named = solve(mpcc, "scholtes_grouped")
    assert [s.sigma for s in grouped.nlp_stats] == [s.sigma for s in named.nlp_stats]
    np.testing.assert_array_equal(grouped.w, named.w)
    with pytest.raises(ValueError, match="^relaxation:"):
        solve(mpcc, HomotopySolver, relaxation="nope")
    # An instance of a built-in solver: checked at its point as the names are.
    built = solve(mpcc, HomotopySolver(mpcc, HomotopyOptions(relaxation="scholtes_grouped")))
    assert built.status == named.status and built.phases[0].nlps == named.n_nlp
    np.testing.assert_array_equal(built.w, named.w)
