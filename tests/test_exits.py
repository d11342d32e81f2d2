"""Exits from sliding modes land where they happen (tangential exits), with every reformulation.

Every reference here is independent of fesd's discretisation: a closed form,
or the event-driven SciPy integrator of `fesd.reference` (itself tested on
closed forms in test_reference.py).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

import fesd
from fesd.gallery import ocp_examples
from fesd.reference import reference_solution
from fesd.systems import sliding_exit

# The lecture's sliding-mode system under fixed controls (four kinds of events).
CONTROLS = ocp_examples.EVENT_CONTROLS


def _simulate(model, x0, t_final, n_steps, n_stages, reformulation, u=None):
    return fesd.simulate(
        model,
        x0,
        t_final,
        n_steps,
        u=u,
        scheme="radau_iia",
        n_stages=n_stages,
        n_elements=2,
        reformulation=reformulation,
    )


@pytest.mark.parametrize("n_stages", [2, 3])
@pytest.mark.parametrize("n_steps", [7, 9, 13, 27])
def test_linear_exit_is_exact(n_steps: int, n_stages: int, reformulation: str) -> None:
    bench = sliding_exit()
    # Every step count here puts t = 1.5 strictly inside a step.
    assert not math.isclose((1.5 * n_steps / 2.0) % 1.0, 0.0, abs_tol=1e-9)
    result = _simulate(bench.model, bench.x0, bench.t_final, n_steps, n_stages, reformulation)
    assert result.success, result.message
    # The solution is piecewise quadratic, which Radau IIA with n_s >= 2
    # reproduces; what is left is the branch solve's residual (1e-12) divided
    # by an O(1) slope: the exit time to 1e-10, x(2) to 1e-12 (the bounds).
    np.testing.assert_allclose(result.switch_times, bench.switch_times, atol=1e-10, rtol=0)
    np.testing.assert_allclose(result.x_final, bench.x_final, atol=1e-12, rtol=0)


def test_no_exit_at_a_step_start_without_a_control_jump(reformulation: str) -> None:
    # With 4 steps of 0.5 the exit at 1.5 is a step boundary: allowed there,
    # and exact; with 5 steps it is not, and must not snap to 1.6 or 1.2.
    bench = sliding_exit()
    for n_steps in (4, 5):
        result = _simulate(bench.model, bench.x0, bench.t_final, n_steps, 3, reformulation)
        np.testing.assert_allclose(result.switch_times, bench.switch_times, atol=1e-10, rtol=0)
        np.testing.assert_allclose(result.x_final, bench.x_final, atol=1e-12, rtol=0)


def test_exit_caused_by_a_control_jump(reformulation: str) -> None:
    # x' = u - sign(x) from -1: reaches 0 at t = 1 and slides with u = 0; u = 2
    # from t = 1.5 on pushes it off at once (not tangentially): x(2) = 0.5.
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = fesd.FilippovModel(x, u=u, c=x, fields=[-1.0, 1.0], f0=u)
    controls = np.array([[0.0], [0.0], [0.0], [2.0]])
    result = _simulate(model, [-1.0], 2.0, 4, 3, reformulation, u=controls)
    assert result.success, result.message
    np.testing.assert_allclose(result.switch_times, [1.0, 1.5], atol=1e-10, rtol=0)
    np.testing.assert_allclose(result.x_final, [0.5], atol=1e-12, rtol=0)


def _nonlinear_exit():
    """``x' = v - sign(x)``, ``v' = -(1 + v^2) / 2``, ``(x, v)(0) = (1, 0.5)``, closed form."""
    xv = ca.SX.sym("x", 2)
    model = fesd.FilippovModel(
        xv,
        c=xv[0],
        fields=[ca.vertcat(-1.0, 0.0), ca.vertcat(1.0, 0.0)],
        f0=ca.vertcat(xv[1], -(1 + xv[1] ** 2) / 2),
    )
    a = math.atan(0.5)  # v(t) = tan(a - t/2)

    def log_cos(t: float) -> float:  # int_0^t v = 2 log(cos(a - t/2) / cos a)
        return 2.0 * math.log(math.cos(a - t / 2) / math.cos(a))

    t_in = brentq(lambda t: 1.0 + log_cos(t) - t, 0.1, 2.0)
    t_out = 2.0 * (a + math.pi / 4)  # v = -1
    t_final = 3.5
    x_final = log_cos(t_final) - log_cos(t_out) + (t_final - t_out)
    v_final = math.tan(a - t_final / 2)
    return (
        model,
        np.array([1.0, 0.5]),
        t_final,
        np.array([t_in, t_out]),
        np.array([x_final, v_final]),
    )


def test_nonlinear_exit_matches_the_closed_form_and_the_reference(reformulation: str) -> None:
    model, x0, t_final, switches, x_final = _nonlinear_exit()
    ref = reference_solution(model, x0, t_final)
    # The reference integrator agrees with the closed form to its tolerance.
    np.testing.assert_allclose(ref.event_times(), switches, atol=1e-11, rtol=0)
    np.testing.assert_allclose(ref.x_final, x_final, atol=1e-11, rtol=0)
    result = _simulate(model, x0, t_final, 20, 3, reformulation)
    assert result.success, result.message
    # Radau IIA(3) with elements of h = 0.0875: order 5, measured 1.3e-7 in the
    # final state, almost all of it from v, whose equation steepens towards
    # the end (v reaches -3.4); the exit time is as good as v at the exit.
    np.testing.assert_allclose(result.switch_times, switches, atol=1e-7, rtol=0)
    np.testing.assert_allclose(result.x_final, x_final, atol=3e-7, rtol=0)


@pytest.mark.parametrize("n_stages", [2, 3])
def test_nonlinear_exit_keeps_the_order_of_radau(n_stages: int, reformulation: str) -> None:
    model, x0, t_final, _, x_final = _nonlinear_exit()
    steps = np.array([10, 14, 20, 28])
    errors = []
    for n in steps:
        result = _simulate(model, x0, t_final, int(n), n_stages, reformulation)
        assert result.success, result.message
        errors.append(np.max(np.abs(result.x_final - x_final)))
    order = np.polyfit(np.log(1.0 / steps), np.log(errors), 1)[0]
    # Radau IIA has order 2 n_s - 1; the tolerance is 0.5.
    assert abs(order - (2 * n_stages - 1)) <= 0.5, (order, errors)


def test_lecture_system_exits_match_the_reference(reformulation: str) -> None:
    model = ocp_examples.sliding_mode_model()
    ref = reference_solution(model, ocp_examples.X0, ocp_examples.T_FINAL, u=CONTROLS)
    refine = 40
    result = _simulate(
        model,
        ocp_examples.X0,
        ocp_examples.T_FINAL,
        6 * refine,
        4,
        reformulation,
        u=np.repeat(CONTROLS, refine, axis=0),
    )
    assert result.success, result.message
    assert len(ref.events) == 4 and len(result.switch_times) == 4
    # The bounds: switch times to 1e-8 (measured 1e-9 on the c1 exit,
    # the error of the last stage's weights), final state to 1e-10.
    np.testing.assert_allclose(result.switch_times, ref.event_times(), atol=1e-8, rtol=0)
    np.testing.assert_allclose(result.x_final, ref.x_final, atol=1e-10, rtol=0)
    h_nominal = ocp_examples.T_FINAL / (6 * refine * 2)
    assert result.h.min() >= 1e-9 * h_nominal


@pytest.mark.parametrize("n_intervals", [6, 10, 15])
def test_sliding_mode_ocp_reaches_the_target_by_the_reference(
    n_intervals: int, reformulation: str
) -> None:
    result = ocp_examples.sliding_mode_ocp(
        n_intervals=n_intervals, reformulation=reformulation
    ).solve()
    assert result.success, result.message
    ref = reference_solution(
        ocp_examples.sliding_mode_model(), ocp_examples.X0, ocp_examples.T_FINAL, u=result.u
    )
    error = np.max(np.abs(ref.x_final[:2] - ocp_examples.Q_TARGET))
    # The bound; measured 4e-16, 9.5e-9 (N = 10: the c1 exit lies
    # 1.5e-4 early, the O(h^n_s) error of the weights at a long element's
    # end, which costs |u| d^2 / 2), 1.3e-14.
    assert error <= 1e-8
    # The discrete switches are the reference's for the same controls.
    np.testing.assert_allclose(result.switch_times, ref.event_times(), atol=2e-4, rtol=0)
    h_nominal = ocp_examples.T_FINAL / (n_intervals * 2)
    assert result.h.min() >= 1e-9 * h_nominal


@pytest.mark.parametrize(
    ("scheme", "n_stages"),
    [
        ("radau_iia", 2),
        ("radau_iia", 3),
        ("radau_iia", 4),
        ("gauss_legendre", 2),
        ("gauss_legendre", 3),
    ],
)
def test_sliding_mode_ocp_reaches_one_optimum_with_every_scheme(
    scheme: str, n_stages: int, reformulation: str
) -> None:
    result = ocp_examples.sliding_mode_ocp(
        scheme=scheme, n_stages=n_stages, reformulation=reformulation
    ).solve()
    assert result.success and result.polished, result.message
    # The lecture grid's optimum, 9.149926 with Radau IIA(3); the schemes differ
    # by their discretisation error (measured spread 7e-5), the bound is 1e-4.
    assert abs(result.cost - 9.149926) <= 1e-4
    ref = reference_solution(
        ocp_examples.sliding_mode_model(), ocp_examples.X0, ocp_examples.T_FINAL, u=result.u
    )
    assert np.max(np.abs(ref.x_final[:2] - ocp_examples.Q_TARGET)) <= 1e-8


def test_stewart_anitescu_elements_do_not_collapse(reformulation: str) -> None:
    ocp = ocp_examples.stewart_anitescu_ocp(reformulation=reformulation)
    x0_star = (9 - math.sqrt(417)) / 8
    for guess in ocp_examples.SA_GUESSES:
        result = ocp.solve(x_guess=[guess])
        assert result.success and result.polished, result.message
        assert abs(result.x0[0] - x0_star) <= 1e-6
        # One boundary on the switch, equal steps on either side of it: the
        # shortest element is a sizeable fraction of the nominal one (measured
        # 0.42-0.46); the bound is 1e-9.
        h_nominal = ocp_examples.SA_T_FINAL / result.h.size
        assert result.h.min() >= 1e-9 * h_nominal
        assert result.switch_times.size == 1


@pytest.mark.parametrize("scheme", ["rk4", "heun", "explicit_euler"])
def test_explicit_schemes_keep_working_with_exit_conditions(
    scheme: str, reformulation: str
) -> None:
    # RK4 repeats the node 1/2: the exit conditions' slope weights must cope.
    # The crossing's solution is piecewise linear, which every scheme
    # integrates exactly once the switch is on a boundary (round-off bound).
    from fesd.systems import crossing

    bench = crossing()
    result = fesd.simulate(
        bench.model, bench.x0, bench.t_final, 10, scheme=scheme, reformulation=reformulation
    )
    assert result.success, result.message
    np.testing.assert_allclose(result.x_final, bench.x_final, atol=1e-12, rtol=0)
