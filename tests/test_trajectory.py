"""The trajectory core of `SimResult` and `OcpResult`: grid, dense output, switch events."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import fesd
from fesd.discretization import LOBATTO_IIIC_LIMITATION, DiscretizationOptions
from fesd.gallery.ocp_examples import stewart_anitescu_model, stewart_anitescu_ocp
from fesd.model import FiniteCheck
from fesd.reference import reference_solution
from fesd.results import (
    StageStates,
    SurfaceChange,
    SwitchEvent,
    element_times,
    failure_hint,
    grid_of,
)
from fesd.systems import crossing, sliding, sliding_exit, spiral


def _exact(bench, t: np.ndarray) -> np.ndarray:
    return np.array([bench.exact(float(s)) for s in t])


@pytest.fixture(scope="module")
def spiral_run() -> fesd.SimResult:
    bench = spiral()
    result = fesd.simulate(bench.model, bench.x0, bench.t_final, 10, scheme="radau_iia", n_stages=3)
    assert result.success, result.message
    return result


def test_evaluate_is_the_stored_state_at_boundaries_and_stages(spiral_run) -> None:
    r = spiral_run
    assert r.tableau is not None and r.dense_is_polynomial
    np.testing.assert_array_equal(r.evaluate(r.t), r.x)
    # Radau IIA's last node is the boundary: the boundary value there.
    np.testing.assert_array_equal(r.evaluate(r.t_stages[:, :2]), r.x_stages[:, :2])
    np.testing.assert_array_equal(r.evaluate(r.t_stages[:, 2]), r.x[1:])


def test_evaluate_shapes(spiral_run) -> None:
    r = spiral_run
    assert r.evaluate(0.3).shape == (2,)
    assert r.evaluate(np.float64(0.3)).shape == (2,)
    assert r.evaluate([0.1, 0.2, 0.3]).shape == (3, 2)
    assert r.evaluate(np.zeros((4, 5))).shape == (4, 5, 2)
    assert r.evaluate(np.zeros(0)).shape == (0, 2)
    np.testing.assert_array_equal(r.evaluate([0.2, 0.3])[1], r.evaluate(0.3))


@pytest.mark.parametrize("bad", [-1e-9, math.pi / 2 + 1e-9, math.nan, math.inf])
def test_evaluate_refuses_times_outside_the_horizon(spiral_run, bad: float) -> None:
    with pytest.raises(ValueError, match=r"t: expected times in the horizon \[0, 1\.57"):
        spiral_run.evaluate([0.5, bad])


def test_evaluate_converges_at_the_order_of_the_collocation_polynomial() -> None:
    """Radau IIA with 3 stages: the collocation polynomial of each element is within
    O(h^4) (order n_s + 1) of the exact solution everywhere in the element, not only at
    the computed points [HW2, Thm. II.1.5 and II.7.10]; straight lines between the
    points would converge at order 2. The spiral's switch sits on an element boundary
    (FESD), so nothing limits the order. Measured: 4.4 and 4.9; 3.8 leaves room
    for the pre-asymptotic regime."""
    bench = spiral()
    errors = []
    for n in (10, 20, 40):
        r = fesd.simulate(bench.model, bench.x0, bench.t_final, n, scheme="radau_iia", n_stages=3)
        assert r.success, r.message
        # Between the points: 2001 times, most of them inside elements.
        tt = np.linspace(0.0, r.t[-1], 2001)
        errors.append(float(np.max(np.abs(r.evaluate(tt) - _exact(bench, tt)))))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.8), (errors, orders)


def test_evaluate_reproduces_a_piecewise_quadratic_exactly() -> None:
    """sliding_exit: x is quadratic, then 0 (sliding), then quadratic again; FESD puts
    both switches on element boundaries, and the degree-2 collocation polynomial of
    Radau IIA (2 stages) reproduces a quadratic: the error is rounding (1e-12 on O(1)
    values, measured 9e-16)."""
    bench = sliding_exit()
    r = fesd.simulate(
        bench.model, bench.x0, bench.t_final, 8, scheme="radau_iia", n_stages=2, n_elements=2
    )
    assert r.success, r.message
    np.testing.assert_allclose(r.switch_times, bench.switch_times, rtol=0, atol=1e-12)
    tt = np.linspace(0.0, r.t[-1], 997)
    np.testing.assert_allclose(r.evaluate(tt), _exact(bench, tt), rtol=0, atol=1e-12)


def test_evaluate_without_collocation_joins_the_points_by_lines() -> None:
    """Lobatto IIIC is not a collocation method: straight lines between the computed
    points. On the crossing (piecewise linear exact solution, the switch on an element
    boundary) lines are exact: 1e-14 is rounding."""
    bench = crossing()
    r = fesd.simulate(bench.model, bench.x0, bench.t_final, 10, scheme="lobatto_iiic", n_stages=2)
    assert r.success, r.message
    assert not r.dense_is_polynomial
    tt = np.linspace(0.0, r.t[-1], 997)
    np.testing.assert_allclose(r.evaluate(tt), _exact(bench, tt), rtol=0, atol=1e-14)
    # Midway between two boundaries of an element (Lobatto's nodes are 0 and 1): the mean.
    mid = 0.5 * (r.t[:-1] + r.t[1:])
    np.testing.assert_allclose(r.evaluate(mid), 0.5 * (r.x[:-1] + r.x[1:]), rtol=0, atol=1e-15)


def test_evaluate_of_a_loaded_result_without_a_tableau_draws_lines(spiral_run) -> None:
    old = replace(spiral_run, tableau=None)  # as saved before results kept the tableau
    assert not old.dense_is_polynomial
    np.testing.assert_array_equal(old.evaluate(spiral_run.t), spiral_run.x)
    n = 3
    pts = old.element_points()
    # Halfway between the first two computed points of element n: their mean.
    t_mid = 0.5 * (pts.t[n, 0] + pts.t[n, 1])
    expect = 0.5 * (pts.x[n, 0] + pts.x[n, 1])
    np.testing.assert_allclose(old.evaluate(t_mid), expect, rtol=0, atol=1e-15)


def test_evaluate_of_a_collapsed_element_is_its_boundary_line(spiral_run) -> None:
    r = spiral_run
    b = 4
    t = np.insert(r.t, b, r.t[b])
    x = np.insert(r.x, b, r.x[b], axis=0)
    collapsed = replace(
        r,
        t=t,
        x=x,
        h=np.diff(t),
        t_stages=np.insert(r.t_stages, b, np.full(3, r.t[b]), axis=0),
        x_stages=np.insert(r.x_stages, b, np.zeros((3, 2)), axis=0),  # no meaning
        theta=np.insert(r.theta, b, r.theta[b], axis=0),
    )
    assert collapsed.element_points().collapsed[b]
    tt = np.linspace(0.0, r.t[-1], 501)
    np.testing.assert_array_equal(collapsed.evaluate(tt), r.evaluate(tt))


def test_ocp_result_evaluates_its_trajectory() -> None:
    """The Stewart-Anitescu OCP: from the optimal x0 the state rises with slope 3 to the
    crossing at -x0/3, then with slope 1. Gauss-Legendre's collocation polynomials
    reproduce the lines; the branch NLP locates the switch to about 1e-10, which
    shifts the state by three times that: 1e-8."""
    r = stewart_anitescu_ocp(n_elements=6).solve(x_guess=[-3.0])
    assert r.success, r.message
    x0 = float(r.x0[0])
    t_s = -x0 / 3.0
    tt = np.linspace(0.0, r.t[-1], 801)
    exact = np.where(tt < t_s, x0 + 3.0 * tt, tt - t_s)
    np.testing.assert_allclose(r.evaluate(tt)[:, 0], exact, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(r.evaluate(r.t), r.x)
    (event,) = r.events(stewart_anitescu_model())
    assert event == SwitchEvent(float(r.switch_times[0]), (SurfaceChange(0, "crossing"),))
    assert abs(event.t - t_s) < 1e-8


# -- events -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("bench", "kinds"),
    [
        (crossing(), ["crossing"]),
        (sliding(), ["slide_start"]),
        (sliding_exit(), ["slide_start", "slide_end"]),
    ],
    ids=["crossing", "sliding", "sliding_exit"],
)
def test_events_classify_the_switches(bench, kinds: list[str]) -> None:
    r = fesd.simulate(bench.model, bench.x0, bench.t_final, 10)
    assert r.success, r.message
    events = r.events(bench.model)
    assert [e.changes for e in events] == [(SurfaceChange(0, k),) for k in kinds]
    np.testing.assert_allclose([e.t for e in events], bench.switch_times, rtol=0, atol=1e-9)
    # The reference solution (SciPy with exact event location) agrees on every event.
    ref = reference_solution(bench.model, bench.x0, bench.t_final)
    assert [(e.subsystem, e.kind) for e in ref.events] == [(0, k) for k in kinds]
    # Without the model: the times only.
    assert r.events() == [SwitchEvent(e.t, ()) for e in events]


def test_events_of_several_surfaces() -> None:
    """Two subsystems: x1 crosses c_1 = x1 at t = 1/3, x2 slides onto c_2 = x2 at 1/6."""
    x = ca.SX.sym("x", 2)
    model = fesd.FilippovModel(x, subsystems=[(x[0], [[1, 0], [3, 0]]), (x[1], [[0, -1], [0, 3]])])
    r = fesd.simulate(model, [-1.0, -0.5], 0.5, 5)
    assert r.success, r.message
    events = r.events(model)
    assert [e.changes for e in events] == [
        (SurfaceChange(1, "slide_start"),),
        (SurfaceChange(0, "crossing"),),
    ]
    ref = reference_solution(model, [-1.0, -0.5], 0.5)
    assert [(e.subsystem, e.kind) for e in ref.events] == [(1, "slide_start"), (0, "crossing")]
    np.testing.assert_allclose([e.t for e in events], [e.t for e in ref.events], rtol=0, atol=1e-9)


def test_events_refuse_a_model_of_another_size(spiral_run) -> None:
    x = ca.SX.sym("x", 2)
    other = fesd.FilippovModel(x, subsystems=[(x[0], [[1, 0], [3, 0]]), (x[1], [[0, 1], [0, 3]])])
    with pytest.raises(ValueError, match="model: has 4 Filippov weights, the result 2"):
        spiral_run.events(other)


# -- grid and failure hints -----------------------------------------------------------------


def test_grid_of_is_the_result_grid(spiral_run) -> None:
    r = spiral_run
    grid = grid_of(r.h, r.theta, r.tableau.c)
    np.testing.assert_array_equal(grid.t, r.t)
    np.testing.assert_array_equal(grid.t_stages, r.t_stages)
    np.testing.assert_array_equal(grid.switch_times, r.switch_times)
    assert grid.active == r.active
    t, ts = element_times([0.5, 0.25], [0.0, 1.0], t0=2.0)
    np.testing.assert_array_equal(t, [2.0, 2.5, 2.75])
    np.testing.assert_array_equal(ts, [[2.0, 2.5], [2.5, 2.75]])


def test_failure_hint_names_the_first_undefined_stage() -> None:
    x = ca.SX.sym("x")
    model = fesd.FilippovModel(x, c=x, fields=[ca.sqrt(x), 3.0], name="root")
    check = FiniteCheck(model)
    tried = [
        StageStates(np.array([[1.0], [4.0]]), np.array([0.1, 0.2]), np.zeros((2, 0))),
        StageStates(np.array([[1.0], [-4.0]]), np.array([0.3, 0.4]), np.zeros((2, 0))),
    ]
    d = DiscretizationOptions()
    text = failure_hint(check, np.zeros(0), tried, d, "at t = {t:.6g}")
    assert text.startswith("; at t = 0.4, ") and "sqrt" in text
    # Nothing undefined: the scheme's known limitation, if any.
    fine = tried[:1]
    assert failure_hint(check, np.zeros(0), fine, d, "at t = {t}") == ""
    lob = DiscretizationOptions(scheme="lobatto_iiic", n_stages=2)
    assert failure_hint(check, np.zeros(0), fine, lob, "at t = {t}") == (
        f" (possibly a known limitation: {LOBATTO_IIIC_LIMITATION})"
    )
