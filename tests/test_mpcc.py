"""MPCC data, relaxations, the homotopy and branch solves on small problems."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from mpcc_cases import corner_mpcc
from nosbench_data import MISSING, nosbench_problems

from fesd.mpcc import (
    BranchNewton,
    BranchNlp,
    HomotopyOptions,
    HomotopySolver,
    Mpcc,
    load_nosbench,
    relax,
)
from fesd.mpcc.relaxations import grouped_pairs

NOSBENCH = nosbench_problems() or Path("missing")


def test_homotopy_reaches_a_minimiser_and_records_statistics() -> None:
    mpcc = corner_mpcc()
    result = HomotopySolver(mpcc, HomotopyOptions(comp_tol=1e-9)).solve()
    assert result.success, result.message
    # One of the two minimisers, to the NLP tolerance.
    assert min(np.abs(result.w - [1.0, 0.0]).max(), np.abs(result.w - [0.0, 1.0]).max()) <= 1e-8
    assert abs(result.f - 1.0) <= 1e-8
    assert result.comp_residual <= 1e-9
    sigmas = [s.sigma for s in result.nlp_stats]
    assert sigmas[0] == 1.0 and all(b < a for a, b in zip(sigmas, sigmas[1:], strict=False))
    assert all(s.success and s.iterations >= 0 for s in result.nlp_stats)
    # Function time is measured (CasADi's timers) and is a part of the NLP's time.
    assert all(0.0 < s.function_time <= s.cpu_time for s in result.nlp_stats)
    # Early exit: it stops at the first NLP that meets the tolerance.
    assert result.nlp_stats[-1].comp_residual <= 1e-9
    assert all(s.comp_residual > 1e-9 for s in result.nlp_stats[:-1])


def test_sign_rows_are_added_when_bounds_do_not_imply_them() -> None:
    # With free variables, G >= 0 and H >= 0 must become constraints.
    nlp = relax(corner_mpcc(lb=-np.inf), "scholtes")
    assert nlp.g.numel() == 3  # G >= 0, H >= 0, G H <= sigma
    nlp_bounded = relax(corner_mpcc(), "scholtes")
    assert nlp_bounded.g.numel() == 1  # only G H <= sigma


@pytest.mark.parametrize("relaxation", ["scholtes", "smoothing", "l1_penalty", "scholtes_grouped"])
def test_relaxations_solve_the_corner_problem(relaxation: str) -> None:
    result = HomotopySolver(corner_mpcc(), HomotopyOptions(relaxation=relaxation)).solve()
    assert result.success, result.message
    assert abs(result.f - 1.0) <= 1e-6


def test_pairs_that_share_a_side_are_grouped() -> None:
    a, b, c, x, y = (ca.SX.sym(n) for n in "abcxy")
    # Shared H: (a, x), (b, x), (c, y) become (a + b, x), (c, y).
    sums, shared = grouped_pairs(ca.vertcat(a, b, c), ca.vertcat(x, x, y))
    assert ca.is_equal(ca.simplify(sums[0] - (a + b)), ca.SX(0), 8)
    assert ca.is_equal(sums[1], c) and ca.is_equal(shared[0], x) and ca.is_equal(shared[1], y)
    # Shared G merges more here: (a, x), (a, y), (a, 1 - x) become (x + y + 1 - x, a).
    sums, shared = grouped_pairs(ca.vertcat(a, a, a), ca.vertcat(x, y, 1 - x))
    assert sums.numel() == 1 and ca.is_equal(shared[0], a)
    # Two symbols of one name are not one side.
    s1, s2 = ca.SX.sym("s"), ca.SX.sym("s")
    sums, _ = grouped_pairs(ca.vertcat(a, b), ca.vertcat(s1, s2))
    assert sums.numel() == 2


def test_grouped_scholtes_solves_pairs_that_share_a_side() -> None:
    # min (a - 1)^2 + (b - 1)^2 + (x - 1)^2, 0 <= a ⟂ x >= 0, 0 <= b ⟂ x >= 0:
    # local minimisers (1, 1, 0) with f = 1 and (0, 0, 1) with f = 2; one
    # relaxed row (a + b) x <= sigma instead of two.
    w = ca.SX.sym("w", 3)
    mpcc = Mpcc(
        w=w, p=ca.SX(0, 1), f=ca.sumsqr(w - 1), g=ca.SX(0, 1), lbg=[], ubg=[],
        G=w[:2], H=ca.vertcat(w[2], w[2]), lbw=[0, 0, 0], ubw=[np.inf] * 3,
        w0=[0.6, 0.6, 0.3], p0=[],
    )  # fmt: skip
    assert relax(mpcc, "scholtes_grouped").g.numel() == 1
    result = HomotopySolver(mpcc, HomotopyOptions(relaxation="scholtes_grouped")).solve()
    assert result.success, result.message
    # The NLP tolerance 1e-10 on a well-conditioned problem.
    np.testing.assert_allclose(result.w, [1.0, 1.0, 0.0], atol=1e-8)
    assert abs(result.f - 1.0) <= 1e-8


@pytest.mark.parametrize("relaxation", ["l1_penalty", "scholtes_linf"])
def test_the_objective_is_the_mpccs_not_the_penalised_one(relaxation: str) -> None:
    # One NLP at sigma = 1 ends far from complementarity, where the penalty
    # term of these relaxations is large; f must not include it.
    options = HomotopyOptions(relaxation=relaxation, max_homotopy_iter=1)
    result = HomotopySolver(corner_mpcc(), options).solve()
    assert result.comp_residual > 1e-3
    w = result.w
    assert result.f == pytest.approx((w[0] - 1) ** 2 + (w[1] - 1) ** 2, rel=1e-12, abs=1e-15)


def test_an_nlp_with_more_equalities_than_variables_is_refused_before_ipopt() -> None:
    # Two equalities in g plus the smoothing equality G H = sigma on two
    # variables: IPOPT would stop before iterating (Not_Enough_Degrees_Of_Freedom)
    # after CasADi's "NLP is overconstrained"; the homotopy says why without calling it.
    w = ca.SX.sym("w", 2)
    mpcc = Mpcc(
        w=w, p=ca.SX(0, 1), f=ca.sumsqr(w), g=ca.vertcat(w[0] + w[1], w[0] - w[1]),
        lbg=[1.0, 0.0], ubg=[1.0, 0.0], G=w[0], H=w[1], lbw=[0, 0], ubw=[np.inf, np.inf],
        w0=[0.5, 0.5], p0=[],
    )  # fmt: skip
    result = HomotopySolver(mpcc, HomotopyOptions(relaxation="smoothing")).solve()
    assert result.status == "failed"
    assert result.message.startswith("the smoothing NLP has 3 equality constraints for 2")
    assert result.iterations == 0 and result.n_nlp == 0


def test_an_nlp_ipopt_refuses_counts_no_iterations() -> None:
    # IPOPT stops before iterating (Not_Enough_Degrees_Of_Freedom), and CasADi's
    # iter_count is then unset memory: ipopt_stats must read 0.
    from fesd.mpcc import ipopt_stats

    x = ca.SX.sym("x", 2)
    nlp = {"x": x, "f": ca.sumsqr(x), "g": ca.vertcat(x[0] + x[1], x[0] - x[1], x[0] * x[1])}
    solver = ca.nlpsol("s", "ipopt", nlp, {"print_time": False, "ipopt.print_level": 0})
    solver(x0=[0.5, 0.5], lbg=[1, 0, 0.25], ubg=[1, 0, 0.25])
    stats = solver.stats()
    assert stats["return_status"] == "Not_Enough_Degrees_Of_Freedom"
    assert ipopt_stats.iterations(stats) == 0


def test_infeasible_mpcc_reports_failure() -> None:
    w = ca.SX.sym("w", 2)
    mpcc = Mpcc(
        w=w, p=ca.SX(0, 1), f=ca.sumsqr(w), g=w[0] + w[1], lbg=[-1.0], ubg=[-1.0],
        G=w[0], H=w[1], lbw=[0, 0], ubw=[np.inf, np.inf], w0=[0.1, 0.1], p0=[],
    )  # fmt: skip
    result = HomotopySolver(mpcc, HomotopyOptions(max_iter=100)).solve()
    assert result.status == "failed"
    assert "IPOPT" in result.message


def test_a_failed_first_nlp_is_retried_with_a_looser_relaxation() -> None:
    # w1 w2 >= 2 with 0 <= w1 ⟂ w2 >= 0: the Scholtes NLP (w1 w2 <= sigma) is
    # infeasible at sigma = 1 and feasible at sigma = 10 (the MPCC itself is
    # not). The homotopy must relax further (sigma_0 / kappa) instead of
    # stopping after its first NLP.
    w = ca.SX.sym("w", 2)
    mpcc = Mpcc(
        w=w, p=ca.SX(0, 1), f=w[0] + w[1], g=w[0] * w[1], lbg=[2.0], ubg=[np.inf],
        G=w[0], H=w[1], lbw=[0, 0], ubw=[np.inf, np.inf], w0=[1.0, 1.0], p0=[],
    )  # fmt: skip
    result = HomotopySolver(mpcc, HomotopyOptions(max_iter=200)).solve()
    first, second = result.nlp_stats[:2]
    assert (first.sigma, first.success) == (1.0, False)
    assert second.sigma == pytest.approx(10.0) and second.success
    assert result.status == "failed"  # sigma -> 0 stays infeasible
    # The message names the NLP that failed after the last solved one, not the sigma
    # its retries ended at (the old message said "at sigma = 1.78").
    stats = result.nlp_stats
    last_ok = max(i for i, s in enumerate(stats) if s.success)
    failed, retried = stats[last_ok + 1], stats[last_ok + 2 :]
    assert retried and not any(s.success for s in retried)
    assert result.message == (
        f"IPOPT returned {failed.status} at sigma = {failed.sigma:.3g} (after the NLP at "
        f"sigma = {stats[last_ok].sigma:.3g}); {len(retried)} "
        f"{'retry' if len(retried) == 1 else 'retries'} (shorter steps: sigma = "
        f"{', '.join(f'{s.sigma:.3g}' for s in retried)}) failed too, the last with "
        f"{retried[-1].status}"
    )


def test_iteration_limit_is_reported() -> None:
    result = HomotopySolver(corner_mpcc(), HomotopyOptions(max_homotopy_iter=2)).solve()
    assert result.status == "not_converged"
    assert result.n_nlp == 2


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"kappa": 1.0}, "kappa"),
        ({"sigma_0": 0.0}, "sigma_0"),
        ({"comp_tol": -1e-9}, "comp_tol"),
        ({"max_iter": 0}, "max_iter"),
        ({"relaxation": "fischer"}, "relaxation"),
        ({"max_retries": -1}, "max_retries"),
        ({"ipopt_options": [("tol", 1)]}, "ipopt_options"),
    ],
)
def test_homotopy_options_are_validated(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}:"):
        HomotopyOptions(**kwargs)


def test_homotopy_options_are_immutable_copies() -> None:
    extra = {"tol": 1e-8}
    opts = HomotopyOptions(ipopt_options=extra)
    extra["tol"] = 1.0
    assert opts.ipopt_options["tol"] == 1e-8
    with pytest.raises(AttributeError):
        opts.kappa = 0.5  # type: ignore[misc]


def test_mpcc_data_is_validated() -> None:
    w = ca.SX.sym("w", 2)
    base = dict(
        w=w, p=ca.SX(0, 1), f=ca.sumsqr(w), g=ca.SX(0, 1), lbg=[], ubg=[], G=w[0], H=w[1],
        lbw=[0, 0], ubw=[1, 1], w0=[0, 0], p0=[],
    )  # fmt: skip
    with pytest.raises(ValueError, match="^lbw: expected 2 entries"):
        Mpcc(**{**base, "lbw": [0, 0, 0]})
    with pytest.raises(ValueError, match="^w0:"):
        Mpcc(**{**base, "w0": [0, np.nan]})
    with pytest.raises(ValueError, match="^lbw: exceeds ubw"):
        Mpcc(**{**base, "lbw": [2, 0]})
    with pytest.raises(ValueError, match="^G, H: sizes differ"):
        Mpcc(**{**base, "H": w})


def test_branch_newton_accepts_feasible_and_rejects_infeasible_branches() -> None:
    # 0 <= x ⟂ y >= 0 with x + y = 1: branches (1, 0) and (0, 1).
    w = ca.SX.sym("w", 2)
    mpcc = Mpcc(
        w=w, p=ca.SX(0, 1), f=ca.SX(0), g=w[0] + w[1], lbg=[1.0], ubg=[1.0], G=w[0], H=w[1],
        lbw=[0, 0], ubw=[np.inf, np.inf], w0=[0.7, 0.2], p0=[],
    )  # fmt: skip
    newton = BranchNewton(mpcc)
    p = np.zeros(0)
    mask = newton.mask_from(mpcc.w0, p)
    np.testing.assert_array_equal(mask, [0.0])  # y is the smaller side
    sol = newton.solve(mpcc.w0, p, mask)
    assert sol.accepted, sol.message
    np.testing.assert_allclose(sol.w, [1.0, 0.0], atol=1e-14)
    # Fixing x as the zero side while x must stay at its guess is infeasible.
    bad = newton.solve(np.array([0.7, 0.2]), p, np.array([1.0]), fixed=np.array([1]))
    assert not bad.accepted
    assert "did not converge" in bad.message or "infeasible" in bad.message


def test_branch_nlp_solves_the_tightened_problem() -> None:
    mpcc = corner_mpcc(w0=(0.2, 0.9))
    w, status, _ = BranchNlp(mpcc).solve(mpcc.w0, np.zeros(0), np.array([1.0]))
    assert status == "Solve_Succeeded"
    np.testing.assert_allclose(w, [0.0, 1.0], atol=1e-8)  # x fixed to 0, y free: (0, 1)


def test_branch_nlp_stops_at_its_iteration_budget_for_one_solve_only() -> None:
    from fesd.mpcc.deadline import STOPPED

    mpcc = corner_mpcc(w0=(0.2, 0.9))
    branch = BranchNlp(mpcc)
    _, status, iterations = branch.solve(mpcc.w0, np.zeros(0), np.array([1.0]), max_iter=1)
    assert (status, iterations) == (STOPPED, 1)
    w, status, iterations = branch.solve(mpcc.w0, np.zeros(0), np.array([1.0]))
    assert status == "Solve_Succeeded" and iterations > 1
    np.testing.assert_allclose(w, [0.0, 1.0], atol=1e-8)


@pytest.mark.skipif(not NOSBENCH.exists(), reason=MISSING)
def test_nosbench_problem_loads_and_solves() -> None:
    path = NOSBENCH / "CLS1D_001_001_002_1_GL_CLS_3_ELC_0.json.gz"
    mpcc = load_nosbench(path)
    assert mpcc.name == "CLS1D_001_001_002_1_GL_CLS_3_ELC_0"
    assert mpcc.n_w == len(mpcc.lbw) == len(mpcc.w0)
    assert mpcc.n_comp > 0
    result = HomotopySolver(mpcc).solve()
    # The suite's criterion: violation <= 1e-6 and complementarity <= 1e-9.
    assert result.success, result.message
    assert mpcc.constraint_violation(result.w) <= 1e-6
    assert mpcc.complementarity_residual(result.w) <= 1e-9


def test_branch_at_fixes_a_shared_variable_once() -> None:
    """One multiplier paired with two weights (as cross complementarity pairs them).

    At l = 1e-4, t1 = 1e-5, t2 = 1e-3 pair by pair the smaller side would fix
    both l (against t2) and t1 (against l): one variable more than the branch
    needs. The consistent branch fixes l alone and satisfies both pairs.
    """
    w = ca.SX.sym("w", 3)  # l, t1, t2
    mpcc = Mpcc(
        w=w,
        p=ca.SX(0, 1),
        f=ca.sumsqr(w),
        g=ca.SX(0, 1),
        lbg=[],
        ubg=[],
        G=ca.vertcat(w[0], w[0]),
        H=ca.vertcat(w[1], w[2]),
        lbw=[0.0, 0.0, 0.0],
        ubw=[np.inf] * 3,
        w0=[1e-4, 1e-5, 1e-3],
        p0=[],
    )
    point = np.array([1e-4, 1e-5, 1e-3])
    assert BranchNlp(mpcc).branch_at(point, np.zeros(0)).tolist() == [1.0, 1.0]


def test_branch_nlps_of_the_stewart_anitescu_ocp_are_not_overconstrained(capfd) -> None:
    """The branch NLP fixes no more variables than its equations leave free: CasADi
    warns 'NLP is overconstrained' when a branch fixes shared multipliers twice."""
    from fesd.gallery.ocp_examples import stewart_anitescu_ocp

    ocp = stewart_anitescu_ocp()
    for guess in (-2.0, -1.6, -1.0):
        assert ocp.solve(x_guess=[guess]).success
    captured = capfd.readouterr()
    assert "overconstrained" not in captured.out + captured.err


def test_finished_is_a_typed_outcome() -> None:
    # Whether the caller's point ended the homotopy is a field, not a message to parse.
    mpcc = corner_mpcc()
    solver = HomotopySolver(mpcc, HomotopyOptions(comp_tol=1e-9))
    run = solver.iterate()
    next(iter(run))
    finished = run.finish(np.array([1.0, 0.0]))
    assert finished.finished and finished.success
    np.testing.assert_array_equal(finished.w, [1.0, 0.0])
    declined = solver.iterate()
    for _ in declined:
        pass
    assert not declined.result().finished and declined.result().success
    assert not solver.solve().finished


def test_a_resumed_homotopy_continues_its_last_solved_nlp_warm() -> None:
    # The same warm start (point, multipliers, sigma) as inside one run gives
    # the same NLPs: resuming after three NLPs reproduces the rest of the
    # full run exactly (a cold start, mu_init 0.1, would take other iterations).
    options = HomotopyOptions(kappa=0.5)
    full = HomotopySolver(corner_mpcc(), options).solve()
    solver = HomotopySolver(corner_mpcc(), replace(options, max_homotopy_iter=3))
    first = solver.solve()
    state = first.last_solved
    assert state is not None and state.sigma == 0.25
    np.testing.assert_array_equal(state.w, first.w)
    # (The resumed run has max_homotopy_iter NLPs of its own: compare those of both.)
    resumed = HomotopySolver(corner_mpcc(), options).solve(resume=state)
    rest = full.nlp_stats[3:]
    assert [(s.sigma, s.iterations) for s in resumed.nlp_stats[: len(rest)]] == [
        (s.sigma, s.iterations) for s in rest
    ]
    again = HomotopySolver(corner_mpcc(), replace(options, max_homotopy_iter=len(rest)))
    np.testing.assert_array_equal(again.solve(resume=state).w, full.w)
    # Another factor from the resumed point on.
    faster = HomotopySolver(corner_mpcc(), options).solve(resume=state, kappa=0.1)
    np.testing.assert_allclose([s.sigma for s in faster.nlp_stats[:2]], [0.025, 0.0025])
    with pytest.raises(ValueError, match="^kappa:"):
        solver.solve(resume=state, kappa=1.0)
    with pytest.raises(ValueError, match="^max_retries:"):
        solver.solve(resume=state, max_retries=-1)
    # A homotopy whose every NLP failed has nothing to resume from; it retried
    # from w0 max_retries times, or as often as the call says.
    failing = HomotopySolver(corner_mpcc(), HomotopyOptions(max_iter=1))
    assert failing.solve().last_solved is None
    assert (failing.solve().n_nlp, failing.solve(max_retries=0).n_nlp) == (4, 1)
