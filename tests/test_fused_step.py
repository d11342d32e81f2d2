"""Predicted steps fused into one call (`StepProblem.fused_call`) against the steps
prepared in Python.

A fused step computes the guess, the parameters, the check of the model at the
step's start and the branch the guess suggests from the same expressions, in
the same operations, as the Python preparation (`StepProblem.guess`,
`parameters`, `Reformulation.next_stage_guess`, `FiniteCheck`), and then runs
the same one-call branch solve: the same numbers, bit for bit. Where it does
not solve a step (the model not finite at the start, another branch, a
switch), the step is done as before. The exact references of these systems
are tested in tests/test_step_solver.py and tests/test_simulate.py on the same
runs.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import fesd
from fesd.simulation.step_problem import StepProblem
from fesd.systems import crossing, sliding, sliding_exit, spiral

SPIRAL = {"scheme": "radau_iia", "n_stages": 3, "n_elements": 2}
FIELDS = ("t", "x", "h", "x_stages", "theta", "lam", "mu", "switch_times")


def _block() -> fesd.FilippovModel:
    """A friction block under the force ``1.5 sin t`` (tests/test_time_dependent.py)."""
    x, t = ca.SX.sym("x", 2), ca.SX.sym("t")
    force = 1.5 * ca.sin(t)
    fields = [ca.vertcat(x[1], force - 1), ca.vertcat(x[1], force + 1)]
    return fesd.FilippovModel(x, c=x[1], fields=fields, t=t, name="forced block")


CASES = {
    "spiral": lambda: (spiral().model, [0.3, 0.0], math.pi / 2, 30, SPIRAL, "stewart"),
    "crossing": lambda: (crossing().model, crossing().x0, 1.0, 10, {}, "stewart"),
    "sliding": lambda: (sliding().model, sliding().x0, 1.0, 10, {}, "stewart"),
    "sliding_exit": lambda: (
        sliding_exit().model,
        sliding_exit().x0,
        sliding_exit().t_final,
        20,
        {},
        "stewart",
    ),
    "sliding_heaviside": lambda: (sliding().model, sliding().x0, 1.0, 10, {}, "heaviside"),
    "time_dependent": lambda: (_block(), [0.0, 0.0], 7.0, 70, {}, "stewart"),
}


def _run(case: str, fused: bool, monkeypatch) -> tuple[fesd.SimResult, int]:
    model, x0, t_final, n_steps, options, reformulation = CASES[case]()
    with monkeypatch.context() as patch:
        if not fused:
            patch.setattr(StepProblem, "fused_call", lambda self, w0, pvec: None)
        sim = fesd.Simulator(
            model,
            t_final,
            n_steps,
            step_solver="function",
            reformulation=reformulation,
            **options,
        )
        result = sim.run(x0)
    assert result.success, result.message
    return result, len([c for c in sim.problem._fused_calls.values() if c is not None])


@pytest.mark.parametrize("case", sorted(CASES))
def test_fused_steps_give_the_same_bits(case: str, monkeypatch) -> None:
    fused, n_fused = _run(case, True, monkeypatch)
    plain, n_plain = _run(case, False, monkeypatch)
    assert n_fused >= 1 and n_plain == 0
    for name in FIELDS:
        assert np.array_equal(getattr(fused, name), getattr(plain, name)), name
    assert [s.method for s in fused.step_stats] == [s.method for s in plain.step_stats]
    for a, b in zip(fused.step_stats, plain.step_stats, strict=True):
        assert (a.newton_iterations, a.comp_residual, a.t_start) == (
            b.newton_iterations,
            b.comp_residual,
            b.t_start,
        )


def test_a_fused_step_is_the_python_step() -> None:
    """One step, both ways, from the same point: the same solution and the same next
    state (the end state, the last stage's blocks, the `LastElement`)."""
    bench = spiral()
    sim = fesd.Simulator(bench.model, bench.t_final, 30, step_solver="function", **SPIRAL)
    problem = sim.problem
    sim.run([0.3, 0.0])  # a first step: where the next one starts
    x0 = np.array([0.3, 0.0])
    p, u = np.zeros(0), np.zeros(0)
    ref = problem.reformulation
    w0 = problem.guess(x0, ref.stage_guess(x0, p))
    pvec = problem.parameters(x0, u, p)
    first = problem.solve_predicted(w0, pvec)
    assert first is not None and first[0].accepted
    sol, _, out = first
    x1, last, before = out.x[-1], problem.last_stage(sol.w), out.last
    # The second step prepared in Python ...
    w1 = problem.guess(x1, ref.next_stage_guess(x1, p, last))
    q1 = problem.parameters(x1, u, p, before, control_jump=False)
    second = problem.solve_predicted(w1, q1)
    assert second is not None and second[0].accepted
    sol2, comp2, out2 = second
    # ... and fused.
    fused = problem.fused_call(w1, q1)
    assert fused is not None
    parts = {"x0": x1, **{f"last.{n}": v for n, v in last.items()}}
    parts.update({f"start.{n}": getattr(before, n) for n in ("side_end", "side_sum", "point_sum")})
    for name, sl in fused.state_slices.items():
        fused.state[sl] = parts[name]
    fused.step[fused.step_slices["start.control_jump"]] = 0.0
    flat = fused.call.evaluate().copy()
    sl = fused.slices
    assert flat[sl["ok"]][0] == 1.0
    assert flat[sl["iterations"]][0] == sol2.iterations and flat[sl["comp"]][0] == comp2
    assert np.array_equal(flat[sl["x0"]], out2.x[-1])
    n_fe = out2.h.size
    expected = [out2.h[:, None], out2.x[1:]]
    expected += [getattr(out2, n).reshape(n_fe, -1) for n in ("x_stages", "theta", "lam", "mu")]
    assert np.array_equal(flat[sl["rows"]], np.hstack(expected).ravel())
    for name, value in problem.last_stage(sol2.w).items():
        assert np.array_equal(flat[sl[f"last.{name}"]], value), name
    for name in ("side_end", "side_sum", "point_sum"):
        assert np.array_equal(flat[sl[f"start.{name}"]], getattr(out2.last, name)), name
    # At a state where the model is not finite, the fused step solves nothing.
    fused.state[fused.state_slices["x0"]] = [np.nan, 0.0]
    assert fused.call.evaluate()[sl["ok"]][0] == 0.0


def test_a_fused_run_still_names_a_model_that_is_not_finite(monkeypatch) -> None:
    """``v' = sqrt(q)`` while ``q`` decreases: after predicted steps (fused), the step
    whose stages leave the domain fails naming the expression, as without fused steps."""
    x = ca.SX.sym("x", 2)
    fields = [ca.vertcat(-1.0, 1.0), ca.vertcat(-1.0, -1.0)]
    model = fesd.FilippovModel(
        x, c=x[1] - 5.0, fields=fields, f0=ca.vertcat(0.0, ca.sqrt(x[0])), name="sqrt"
    )
    results = []
    for fused in (True, False):
        with monkeypatch.context() as patch:
            if not fused:
                patch.setattr(StepProblem, "fused_call", lambda self, w0, pvec: None)
            sim = fesd.Simulator(model, 2.0, 20, step_solver="function")
            results.append(sim.run([0.55, 0.0]))
    with_fused, without = results
    assert not with_fused.success
    assert "f0[1] = sqrt(x_0) is nan" in with_fused.message
    assert with_fused.message == without.message
    assert [s.method for s in with_fused.step_stats] == ["predicted"] * 5 + ["homotopy"]
    assert np.array_equal(with_fused.x, without.x)
