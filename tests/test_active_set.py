"""The MPCC entry point and the active-set method on problems with known answers."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from fesd.mpcc import (
    METHODS,
    ActiveSetOptions,
    ActiveSetSolver,
    HomotopyOptions,
    Mpcc,
    active_set,
    classify_stationarity,
    solve,
)


def _mpcc(f, w, G, H, *, g=None, lbg=(), ubg=(), lbw, ubw, w0) -> Mpcc:
    return Mpcc(
        w=w,
        p=ca.SX.sym("p", 0),
        f=f,
        g=ca.SX(0, 1) if g is None else g,
        lbg=list(lbg),
        ubg=list(ubg),
        G=G,
        H=H,
        lbw=lbw,
        ubw=ubw,
        w0=w0,
        p0=[],
    )


def _two_minimisers(w0=(0.0, 0.0)) -> Mpcc:
    # min (w1 - 1)^2 + (w2 - 1)^2, 0 <= w1 ⟂ w2 >= 0: minimisers (1, 0), (0, 1)
    # with f = 1; the origin is C-stationary (nu = (-2, -2)), not B-stationary.
    w = ca.SX.sym("w", 2)
    return _mpcc(
        (w[0] - 1) ** 2 + (w[1] - 1) ** 2,
        w,
        w[0:1],
        w[1:2],
        lbw=[0, 0],
        ubw=[np.inf, np.inf],
        w0=list(w0),
    )


def test_every_method_solves_the_two_minimiser_problem() -> None:
    for method in METHODS:
        result = solve(_two_minimisers(w0=(0.5, 0.2)), method)
        assert result.success, (method, result.message)
        # One of the two minimisers, to the homotopies' complementarity
        # tolerance (1e-9) times the gradient (2).
        assert abs(result.f - 1.0) <= 1e-6, method
        assert result.comp_residual <= 1e-9 and result.constraint_violation <= 1e-6


def test_origin_is_c_stationary_and_the_active_set_method_leaves_it() -> None:
    mpcc = _two_minimisers()
    kind, n_biactive = ActiveSetSolver(mpcc).stationarity_at(np.zeros(2))
    assert (kind, n_biactive) == ("C", 1)
    result = solve(mpcc, "active_set", start="given")
    assert result.success, result.message
    assert min(np.abs(result.w - [1, 0]).max(), np.abs(result.w - [0, 1]).max()) <= 1e-9
    assert result.f == pytest.approx(1.0, abs=1e-12)
    assert result.stationarity == "S" and result.n_biactive == 0
    lpec = next(ph for ph in result.phases if ph.name == "lpec")
    assert lpec.lpecs >= 2  # one found the descent, one certified the end


def test_biactive_b_stationary_point_is_certified() -> None:
    # min w1 + w2 + (w3 - 1)^2, 0 <= w1 ⟂ w2 >= 0: the minimiser (0, 0, 1) is
    # biactive with multipliers (1, 1) >= 0: S- (hence B-) stationary; the
    # LPEC finds no descent from it.
    w = ca.SX.sym("w", 3)
    mpcc = _mpcc(
        w[0] + w[1] + (w[2] - 1) ** 2,
        w,
        w[0:1],
        w[1:2],
        lbw=[0, 0, -np.inf],
        ubw=[np.inf] * 3,
        w0=[0.0, 0.0, 1.0],
    )
    result = solve(mpcc, "active_set", start="given")
    assert result.success, result.message
    np.testing.assert_allclose(result.w, [0, 0, 1], atol=1e-9)
    assert result.n_biactive == 1
    assert result.stationarity in ("S", "B")
    # The LPEC over the biactive pair ran and found no descent: the point
    # was kept (no branch NLP after Phase I moved it).
    lpec = next(ph for ph in result.phases if ph.name == "lpec")
    assert lpec.lpecs == 1


def test_stationarity_classes() -> None:
    assert classify_stationarity([1.0], [1.0]) == "S"
    assert classify_stationarity([2.0, -1.0], [1.0, 0.0]) == "M"
    assert classify_stationarity([-1.0], [-2.0]) == "C"
    assert classify_stationarity([-1.0], [2.0]) == "W"


def test_infeasible_first_branch_is_recovered() -> None:
    # 0 <= w1 ⟂ w2 >= 0 with w1 <= 0.5 and w1 + w2 >= 1: only the branch
    # w1 = 0, w2 >= 1 is feasible; the guess (0.5, 0) names the other one.
    # Minimiser of (w1 - 1)^2 + w2^2 there: (0, 1), f = 2.
    w = ca.SX.sym("w", 2)
    mpcc = _mpcc(
        (w[0] - 1) ** 2 + w[1] ** 2,
        w,
        w[0:1],
        w[1:2],
        g=w[0] + w[1],
        lbg=[1.0],
        ubg=[np.inf],
        lbw=[0, 0],
        ubw=[0.5, np.inf],
        w0=[0.5, 0.0],
    )
    result = solve(mpcc, "active_set", start="given")
    assert result.success, result.message
    np.testing.assert_allclose(result.w, [0, 1], atol=1e-8)
    assert result.f == pytest.approx(2.0, abs=1e-8)


def test_solve_rejects_bad_input() -> None:
    mpcc = _two_minimisers()
    with pytest.raises(ValueError, match="^method:"):
        solve(mpcc, "newton")
    with pytest.raises(ValueError, match="^bogus: unknown option"):
        solve(mpcc, "scholtes", bogus=1)
    with pytest.raises(ValueError, match="^start:"):
        ActiveSetOptions(start="nowhere")
    with pytest.raises(ValueError, match="^step_max_iter:"):
        ActiveSetOptions(step_max_iter=0)
    with pytest.raises(ValueError, match="^look_ahead:"):
        ActiveSetOptions(look_ahead=-1)
    with pytest.raises(ValueError, match="^fallback_relaxations:"):
        ActiveSetOptions(fallback_relaxations=("magic",))
    with pytest.raises(ValueError, match="^mpcc:"):
        solve("not an mpcc")


def test_a_passed_deadline_stops_ipopt_before_its_first_iteration() -> None:
    import time

    from fesd.mpcc.deadline import STOPPED, Deadline

    x = ca.SX.sym("x", 50)
    deadline = Deadline("test_deadline", 50, 0, 0)
    solver = ca.nlpsol(
        "s",
        "ipopt",
        {"x": x, "f": ca.sumsqr(x[1:] - x[:-1] ** 2) * 100 + ca.sumsqr(1 - x[:-1])},
        {
            "iteration_callback": deadline,
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {"print_level": 0, "sb": "yes"},
        },
    )
    solver(x0=-np.ones(50))
    assert solver.stats()["return_status"] == "Solve_Succeeded"  # no deadline: solves
    deadline.until(time.perf_counter() - 1.0)
    solver(x0=-np.ones(50))
    assert solver.stats()["return_status"] == STOPPED
    assert solver.stats()["iter_count"] == 0


def test_the_time_limit_holds_inside_a_long_nlp() -> None:
    """DSCSP_001_020 runs its homotopy for over a minute: a 3 s limit must end the
    solve within a second of it (the old limit was checked only between NLPs)."""
    import time

    from nosbench_data import dev_problem

    from fesd.mpcc import solve

    mpcc = dev_problem("DSCSP_001_020_003_1_RIIA_STEP_7_IEC_0")
    t0 = time.perf_counter()
    result = solve(mpcc, time_limit=3.0)
    elapsed = time.perf_counter() - t0
    assert result.status == "time_limit", result.message
    # Building the solvers comes first (not counted by the limit): compare solve time.
    assert result.cpu_time <= 3.0 + 1.0
    assert elapsed < 30.0


@pytest.mark.parametrize(
    "name",
    [
        # At relaxed residual 7.7e-4 the point's branch NLP is 3% dearer than
        # the relaxed point (70.24 against 68.11); accepted, Phase II ends at
        # 68.126 against plain Scholtes' 68.1147 (1.7e-4 apart).
        "DSCSP_001_020_003_1_RIIA_STEP_4_IEC_0",
        # An optimum near 0: the branch NLP at residual 6.4e-4 costs 6.7e-5
        # against the relaxed 2.3e-6 (a gap a floor of 1 on the scale would
        # let pass); plain Scholtes reaches 1.6e-5.
        "SMLSM_001_001_032_2_GL_STEP_3_FIL_0",
    ],
)
def test_a_branch_dearer_than_its_relaxed_point_does_not_end_phase_one(name: str) -> None:
    """A wrong branch found early is kept but does not end Phase I: accepting it
    (``branch_gap=inf`` without a look ahead, the old rule) gives a worse objective than plain
    Scholtes run to the end, a different, independent method; going on with
    the homotopy gives Scholtes' objective."""
    import math

    from nosbench_data import dev_problem

    mpcc = dev_problem(name)
    first = solve(mpcc, method="active_set", branch_gap=math.inf, look_ahead=0)
    default = solve(mpcc, method="active_set", look_ahead=0)
    scholtes = solve(mpcc, method="scholtes")
    for result in (first, default, scholtes):
        assert result.status == "solved", result.message
    # Worse as NOSBENCH counts it (relative 1e-4); equal to Scholtes to 1e-6.
    assert default.f < first.f - 1e-4 * abs(first.f)
    assert abs(default.f - scholtes.f) <= 1e-6 * abs(scholtes.f) + 1e-12


def _offset_pair(offset: float) -> Mpcc:
    """min (w1 + 1)^2 + (w2 - 1)^2  s.t.  0 <= c + w1 ⟂ w2 >= 0, w >= 0, c = ``offset``.

    For c = 0 the minimiser is (0, 1) with f = 1. For c > comp_tol (as the
    multiplier of a NOSBENCH initial state, 2.4e-9) the side c + w1 can never
    come below c: every point with w2 > 1e-9 has residual min(c + w1, w2) > 1e-9,
    so (to the tolerance) w2 = 0 and the minimiser is (0, 0) with f = 2.
    """
    w = ca.SX.sym("w", 2)
    c = ca.SX.sym("c")
    return Mpcc(
        w=w,
        p=c,
        f=(w[0] + 1) ** 2 + (w[1] - 1) ** 2,
        g=ca.SX(0, 1),
        lbg=[],
        ubg=[],
        G=c + w[0],
        H=w[1],
        lbw=[0, 0],
        ubw=[np.inf, np.inf],
        w0=[0.5, 0.5],
        p0=[offset],
    )


def test_a_side_with_a_positive_offset_forces_the_other_side_to_zero() -> None:
    # The side c + w1 is data plus a nonnegative variable: its least value is c.
    # The branch "G = 0" that its smaller value suggests only reaches G = c; the
    # pair holds to 1e-9 only on the branch w2 = 0.
    from fesd.mpcc import BranchNlp

    mpcc = _offset_pair(2.4e-9)
    w_b, status, _ = BranchNlp(mpcc).solve(mpcc.w0, mpcc.p0, np.array([1.0]))
    assert status == "Solve_Succeeded"
    np.testing.assert_allclose(w_b, [0.0, 0.0], atol=1e-8)  # not (0, 1): G = c there
    assert mpcc.complementarity_residual(w_b) == 0.0
    result = solve(mpcc, "active_set")
    assert result.success, result.message
    assert result.comp_residual <= 1e-9
    np.testing.assert_allclose(result.w, [0.0, 0.0], atol=1e-8)
    assert result.f == pytest.approx(2.0, abs=1e-8)
    # Without the offset the other branch is the minimiser (nothing is fixed).
    free = solve(_offset_pair(0.0), "active_set")
    assert free.success, free.message
    np.testing.assert_allclose(free.w, [0.0, 1.0], atol=1e-8)


def test_branch_nlp_imposes_a_side_with_a_negative_offset_exactly() -> None:
    # G = w1 - 1/2 with w1 >= 0: fixing w1 to zero would make G = -1/2, so the
    # side is not separable and its branch is imposed as G = 0 (w1 = 1/2).
    from fesd.mpcc import BranchNlp, separable_support

    w = ca.SX.sym("w", 2)
    mpcc = _mpcc(
        (w[0] - 2) ** 2 + (w[1] - 1) ** 2,
        w,
        w[0:1] - 0.5,
        w[1:2],
        lbw=[0, 0],
        ubw=[np.inf, np.inf],
        w0=[0.3, 0.3],
    )
    assert separable_support(mpcc, mpcc.G) == [None]
    w_b, status, _ = BranchNlp(mpcc).solve(mpcc.w0, np.zeros(0), np.array([1.0]))
    assert status == "Solve_Succeeded"
    np.testing.assert_allclose(w_b, [0.5, 1.0], atol=1e-8)


def test_a_feasible_branch_point_is_kept_when_ipopt_stops_at_its_iteration_limit() -> None:
    # With one IPOPT iteration per NLP no NLP converges, but every iterate of the
    # branch NLP from (0.5, 0.2, 0) is feasible and exactly complementary (w2 is
    # fixed to zero by its bounds, w1 stays inside w1 >= 0): Phase I must take
    # such a point rather than report that none was found.
    w = ca.SX.sym("w", 3)
    mpcc = _mpcc(
        (w[0] - 1) ** 2 + (w[1] - 1) ** 2 + (w[2] - 3) ** 2,
        w,
        w[0:1],
        w[1:2],
        lbw=[0, 0, -np.inf],
        ubw=[np.inf] * 3,
        w0=[0.5, 0.2, 0.0],
    )
    result = solve(mpcc, "active_set", start="given", max_iter=1)
    assert result.success, result.message
    assert result.comp_residual <= 1e-9 and result.constraint_violation <= 1e-6


def test_branch_nlps_start_where_they_are_put() -> None:
    # Every branch NLP of the method starts next to its solution (a relaxed
    # solution, an LPEC step). min sum (w_i + 1)^2 over w >= 0 with the pair
    # 0 <= w1 ⟂ w2 >= 0 has its minimiser at the origin, all bounds active.
    # Started there, IPOPT's defaults push the point 1e-2 into the interior
    # and lower the barrier from 0.1 (6 iterations); from the near start it
    # stays at the solution (3 iterations).
    from fesd.mpcc import BranchNlp

    n = 20
    w = ca.SX.sym("w", n)
    mpcc = _mpcc(
        ca.sumsqr(w + 1),
        w,
        w[0:1],
        w[1:2],
        lbw=np.zeros(n),
        ubw=np.full(n, np.inf),
        w0=np.zeros(n),
    )
    origin = np.zeros(n)
    _, _, cold_iterations = BranchNlp(mpcc).solve(origin, np.zeros(0), np.array([1.0]))
    w_b, status, iterations = ActiveSetSolver(mpcc).branch.solve(
        origin, np.zeros(0), np.array([1.0])
    )
    assert status == "Solve_Succeeded"
    np.testing.assert_allclose(w_b, origin, atol=1e-10)
    assert iterations <= 3 < cold_iterations


def _failing_nlps() -> Mpcc:
    # With IPOPT stopped after one iteration no relaxed NLP converges and no
    # branch NLP meets the cubic w3^3 + w3 = 5 from w3 = 0.
    w = ca.SX.sym("w", 3)
    return _mpcc(
        (w[0] - 1) ** 2 + (w[1] - 1) ** 2 + w[2] ** 2,
        w,
        w[0:1],
        w[1:2],
        g=w[2] ** 3 + w[2] - 5,
        lbg=[0.0],
        ubg=[0.0],
        lbw=[0, 0, -np.inf],
        ubw=[np.inf] * 3,
        w0=[0.5, 0.2, 0.0],
    )


def test_phase_one_moves_to_the_fallback_after_one_retry() -> None:
    # Every NLP fails, so each homotopy retries from w0 with sigma / kappa:
    # Scholtes once (sigma 1, 10), then the last relaxation, scholtes_linf, as
    # often as max_retries allows (sigma 1, 10, 100, 1000).
    result = solve(_failing_nlps(), "active_set", max_iter=1)
    sigmas = [s.sigma for s in result.nlp_stats]
    np.testing.assert_allclose(sigmas, [1, 10, 1, 10, 100, 1000], rtol=1e-12)
    assert all(not s.success for s in result.nlp_stats)
    patient = solve(_failing_nlps(), "active_set", max_iter=1, retries_before_fallback=3)
    assert len(patient.nlp_stats) == 8
    with pytest.raises(ValueError, match="^retries_before_fallback:"):
        ActiveSetOptions(retries_before_fallback=-1)


def test_the_feasibility_lpec_waits_for_the_last_relaxation_far_from_a_branch(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Scholtes fails at a residual far above identify_below: the expensive
    # projection onto a branch is left to after the fallback relaxation.
    # (Without the violation measure after Phase I, which solves this one:
    # the projection's count is the point here.)
    mpcc = _failing_nlps()
    solver = ActiveSetSolver(
        mpcc, ActiveSetOptions(infeasibility_lpecs=0), HomotopyOptions(max_iter=1)
    )
    calls = []
    projected = active_set._Solve.projected_branch

    def counted(self, w):
        calls.append(mpcc.complementarity_residual(w, self.p))
        return projected(self, w)

    monkeypatch.setattr(active_set._Solve, "projected_branch", counted)
    result = solver.solve()
    assert not result.success
    assert result.nlp_stats[0].comp_residual > 1e-3
    assert len(calls) == 1


def _branch_behind_a_constraint() -> Mpcc:
    # min (a - 1)^2 + b^2 s.t. 0 <= a ⟂ b >= 0, b >= 0.05 (a constraint, not a
    # bound: no side floor sees it). Minimiser (0, 0.05), f = 1.0025. A loose
    # relaxation has a ~ 1 > b: its branch b = 0 is infeasible.
    w = ca.SX.sym("w", 2)
    return _mpcc(
        (w[0] - 1) ** 2 + w[1] ** 2,
        w,
        w[0:1],
        w[1:2],
        g=w[1:2],
        lbg=[0.05],
        ubg=[np.inf],
        lbw=[0, 0],
        ubw=[np.inf, np.inf],
        w0=[0.5, 0.5],
    )


class _GaveUp:
    """A homotopy run that has ended with ``result`` (no NLP left to iterate)."""

    def __init__(self, result) -> None:
        self._result = result

    def __iter__(self):
        return iter(())

    def result(self):
        return self._result


def test_a_homotopy_that_gave_up_is_continued_from_its_last_solved_nlp() -> None:
    # The first homotopy is made to give up after two solved NLPs (sigma 1,
    # 0.1: as if the next one and its retry had failed), at a point whose
    # branch NLP is infeasible. Phase I continues it from the sigma = 0.1 NLP
    # with resume_kappa and no retries, not the fallback relaxation from w0.
    from dataclasses import replace

    from fesd.mpcc import HomotopyOptions, HomotopySolver
    from fesd.status import Status

    mpcc = _branch_behind_a_constraint()
    gave_up = HomotopySolver(mpcc, HomotopyOptions(max_homotopy_iter=2)).solve()
    gave_up = replace(gave_up, status=Status.FAILED)
    assert gave_up.last_solved.sigma == pytest.approx(0.1)
    probe = ActiveSetSolver(mpcc)
    mask = probe.branch.branch_at(gave_up.w, mpcc.p0)
    assert mask.tolist() == [0.0]  # b = 0
    assert not probe.feasible(probe.branch.solve(gave_up.w, mpcc.p0, mask)[0], mpcc.p0)

    def solver_with_calls(**options):
        solver = ActiveSetSolver(mpcc, ActiveSetOptions(**options))
        calls = []
        for k, homotopy in enumerate(solver._homotopies):
            real = homotopy.iterate

            def spy(*args, _k=k, _real=real, **kwargs):
                calls.append(
                    (_k, kwargs.get("resume"), kwargs.get("kappa"), kwargs.get("max_retries"))
                )
                if len(calls) == 1:
                    return _GaveUp(gave_up)
                return _real(*args, **kwargs)

            homotopy.iterate = spy
        return solver, calls

    solver, calls = solver_with_calls()
    result = solver.solve()
    assert result.success, result.message
    assert result.f == pytest.approx(1.0025, abs=1e-9)
    np.testing.assert_allclose(result.w, [0, 0.05], atol=1e-9)
    assert calls[1] == (0, gave_up.last_solved, 0.5, 0)
    assert len(calls) == 2  # no fallback needed
    sigmas = [s.sigma for s in result.nlp_stats[gave_up.n_nlp :]]
    np.testing.assert_allclose(sigmas[:3], [0.05, 0.025, 0.0125], rtol=1e-12)
    # Without it, the fallback relaxation starts from w0.
    solver, calls = solver_with_calls(resume_kappa=None)
    assert solver.solve().success
    assert calls[1] == (1, None, None, None)
    for bad in (0.0, 1.0, True, "half"):
        with pytest.raises(ValueError, match="^resume_kappa:"):
            ActiveSetOptions(resume_kappa=bad)


def test_tfpob_step_3_is_solved_by_continuing_the_homotopy_that_gave_up() -> None:
    """TFPOB STEP_3: Scholtes' NLP at sigma 1e-2 is locally infeasible and its
    retry (sigma 3.2e-2, fresh multipliers) hits IPOPT's iteration limit; the
    fallback from w0 did not find a feasible point within 60 s. Continued
    from the sigma = 0.1 NLP with its multipliers (sigma halved per step), the
    homotopy gets past 1e-2 and a branch NLP ends Phase I (measured 45-53 s)."""
    from nosbench_data import dev_problem

    mpcc = dev_problem("TFPOB_001_001_005_2_RIIA_STEP_3_IEC_0")
    # NOSBENCH's 60 s is the benchmark's business (measured 45-53 s); here a
    # slower or busier machine must not turn the route into a time-out.
    result = solve(mpcc, method="active_set", time_limit=180.0, max_cpu_time=180.0)
    assert result.status == "solved", result.message
    assert mpcc.constraint_violation(result.w, mpcc.p0) <= 1e-6
    assert mpcc.complementarity_residual(result.w, mpcc.p0) <= 1e-9
    stats = result.nlp_stats
    sigmas = np.array([s.sigma for s in stats])
    # Scholtes fails at sigma 1e-2 (iteration limit); the homotopy that gave up
    # is continued from its last solved NLP with sigma halved per step (which
    # retry of 1e-2 succeeds first differs between runs: measured 0.05 or 0.0158).
    last_failure = max(i for i, s in enumerate(stats) if not s.success)
    assert abs(stats[last_failure].sigma - 1e-2) <= 1e-12
    continued = sigmas[last_failure + 1 :]
    assert continued.size >= 2
    np.testing.assert_allclose(continued[1:] / continued[:-1], 0.5, rtol=1e-12)


def test_the_grouped_fallback_runs_only_where_pairs_share_a_side() -> None:
    def relaxations(mpcc: Mpcc) -> list[str]:
        return [h.options.relaxation for h in ActiveSetSolver(mpcc)._homotopies]

    assert relaxations(_two_minimisers()) == ["scholtes", "scholtes_linf"]
    w = ca.SX.sym("w", 3)
    shared = _mpcc(
        ca.sumsqr(w - 1), w, w[:2], ca.vertcat(w[2], w[2]),
        lbw=[0, 0, 0], ubw=[np.inf] * 3, w0=[0.5, 0.5, 0.5],
    )  # fmt: skip
    assert relaxations(shared) == ["scholtes", "scholtes_linf", "scholtes_grouped"]
    # Without plain Scholtes among them, the grouped one is the only Scholtes path.
    other = HomotopyOptions(relaxation="lin_fukushima")
    kept = [
        h.options.relaxation for h in ActiveSetSolver(_two_minimisers(), None, other)._homotopies
    ]
    assert kept == ["lin_fukushima", "scholtes_linf", "scholtes_grouped"]


def test_timf1d_step_3_is_solved_by_the_grouped_fallback() -> None:
    """TIMF1D_004 STEP_3 (stage-wise cross complementarity): from the
    sigma = 1e-3 point every Scholtes NLP is locally infeasible, and the
    elastic mode ends at residual 1e-2. Its twin STEP_4 sums the pairs that
    share a side; the grouped relaxation takes that path. The point is
    checked on the MPCC itself, and against the twin: STEP_4 solved without
    the grouped fallback gives a point that meets STEP_3's constraints
    (measured: violation 3.6e-11, residual 0) at the same objective."""
    from nosbench_data import dev_problem

    step_3, step_4 = (dev_problem(f"TIMF1D_001_001_004_1_GL_STEP_{v}_ELC_0") for v in "34")
    without = solve(step_3, method="active_set", fallback_relaxations=("scholtes_linf",))
    assert without.status != "solved"
    result = solve(step_3, method="active_set")
    assert result.status == "solved", result.message
    assert step_3.constraint_violation(result.w, step_3.p0) <= 1e-6
    assert step_3.complementarity_residual(result.w, step_3.p0) <= 1e-9
    twin = solve(step_4, method="active_set", fallback_relaxations=("scholtes_linf",))
    assert twin.status == "solved", twin.message
    assert step_3.constraint_violation(twin.w, step_3.p0) <= 1e-6
    assert step_3.complementarity_residual(twin.w, step_3.p0) <= 1e-9
    # Both NLP solutions to IPOPT's tolerance 1e-10 of one local optimum.
    assert abs(result.f - twin.f) <= 1e-8 * abs(twin.f)


def test_phase_one_looks_one_nlp_past_an_accepted_branch() -> None:
    """CARTIM_035 STEWART_4: the branch of the Scholtes point at residual
    3.4e-4 passes the gap test (relaxed 13.99997, branch 14.0) and is a local
    minimiser; the next Scholtes NLP heads for another one, whose branch costs
    13.3333. Plain Scholtes, run to comp_tol on its own, ends there too: the
    cheaper point is the Scholtes path's, not the look-ahead's invention."""
    from nosbench_data import dev_problem

    mpcc = dev_problem("CARTIM_001_035_003_2_RIIA_STEWART_4_FIL_0")
    first = solve(mpcc, method="active_set", look_ahead=0)
    ahead = solve(mpcc, method="active_set")
    scholtes = solve(mpcc, method="scholtes")
    for result in (first, ahead, scholtes):
        assert result.status == "solved", result.message
    # Measured 14.00000 against 13.33335: far apart local minimisers.
    assert first.f - ahead.f > 0.5
    # One local minimiser, both NLPs solved to IPOPT's tolerance 1e-10.
    assert abs(ahead.f - scholtes.f) <= 1e-8 * abs(scholtes.f)
    one_more = len(ahead.nlp_stats) - len(first.nlp_stats)
    assert one_more == 1


def test_fallback_homotopies_are_built_only_when_reached() -> None:
    solver = ActiveSetSolver(_two_minimisers(w0=(0.6, 0.3)))
    assert solver.solve().success
    assert len(solver._homotopies) == 2
    assert list(solver._homotopies._built) == [0]  # scholtes_linf never built


@pytest.mark.parametrize("method", ["scholtes", "active_set"])
def test_the_time_limit_includes_building_the_nlps(method: str, monkeypatch) -> None:
    import time

    from fesd.mpcc import HomotopySolver

    build = HomotopySolver.__init__

    def slow_build(self, *args, **kwargs):
        time.sleep(0.3)  # a large MPCC's nlpsol: longer than the whole limit
        build(self, *args, **kwargs)

    monkeypatch.setattr(HomotopySolver, "__init__", slow_build)
    given = []
    for cls in (HomotopySolver, ActiveSetSolver):
        run = cls.solve

        def spy(self, *args, _run=run, **kwargs):
            given.append(kwargs.get("time_limit"))
            return _run(self, *args, **kwargs)

        monkeypatch.setattr(cls, "solve", spy)
    assert solve(_two_minimisers(w0=(0.6, 0.3)), method).success  # no limit
    given.clear()
    result = solve(_two_minimisers(w0=(0.6, 0.3)), method, time_limit=0.2)
    # What is left after the build (nothing: the 1 ms floor) is all the solve gets.
    assert given[0] == pytest.approx(1e-3)
    if method == "scholtes":
        assert result.status == "time_limit", result.message
