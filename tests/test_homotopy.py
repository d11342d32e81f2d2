"""The homotopy as an iterator: one `Relaxation` per NLP, the caller's stopping rules."""

from __future__ import annotations

import numpy as np
import pytest
from mpcc_cases import corner_mpcc

from fesd.mpcc import HomotopyOptions, HomotopySolver, Relaxation


def test_iterate_yields_one_relaxation_per_nlp_as_solve_records() -> None:
    # What a progress report sees (one Relaxation per NLP) is what the result records.
    solver = HomotopySolver(corner_mpcc(w0=(0.5, 0.2), ub=10.0, name="tiny"))
    run = solver.iterate()
    seen = list(run)
    result = run.result()
    assert all(isinstance(r, Relaxation) for r in seen)
    assert tuple(r.stats for r in seen) == result.nlp_stats
    assert [(s.sigma, s.iterations) for s in result.nlp_stats] == [
        (s.sigma, s.iterations) for s in solver.solve().nlp_stats
    ]
    # Only the last one meets comp_tol; each carries its point and state.
    assert [r.converged for r in seen] == [False] * (len(seen) - 1) + [True]
    last = seen[-1]
    np.testing.assert_array_equal(last.w, result.w)
    assert last.state is not None and last.state.sigma == last.sigma
    assert last.comp_residual == pytest.approx(result.comp_residual, abs=0.0)


def test_a_caller_stops_the_homotopy_by_its_own_rule() -> None:
    # Stopped after the second NLP: the result has two NLPs and says so; the
    # same solver then runs a full homotopy (no state left behind on it).
    solver = HomotopySolver(corner_mpcc(), HomotopyOptions(kappa=0.5))
    full = solver.solve()
    run = solver.iterate()
    steps = iter(run)
    next(steps)
    step = next(steps)
    stopped = run.result()
    assert stopped.n_nlp == 2 and stopped.status == "not_converged"
    assert stopped.message.startswith("stopped after 2 NLPs")
    np.testing.assert_array_equal(stopped.w, step.w)
    assert stopped.last_solved is step.state
    again = solver.solve()
    assert [s.iterations for s in again.nlp_stats] == [s.iterations for s in full.nlp_stats]
    np.testing.assert_array_equal(again.w, full.w)


def test_runs_of_one_solver_may_interleave() -> None:
    # Two runs, NLP by NLP in turn: each gives what it gives alone (re-entrant).
    solver = HomotopySolver(corner_mpcc(), HomotopyOptions(kappa=0.5))
    alone = solver.solve(sigma_0=0.5)
    other = solver.solve(sigma_0=2.0)
    a, b = solver.iterate(sigma_0=0.5), solver.iterate(sigma_0=2.0)
    ia, ib = iter(a), iter(b)
    for _ in range(3):
        next(ia)
        next(ib)
    for _ in ia:
        pass
    for _ in ib:
        pass
    for run, ref in ((a, alone), (b, other)):
        res = run.result()
        assert [(s.sigma, s.iterations) for s in res.nlp_stats] == [
            (s.sigma, s.iterations) for s in ref.nlp_stats
        ]
        np.testing.assert_array_equal(res.w, ref.w)
