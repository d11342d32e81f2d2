"""Sensitivities of the discrete simulation map against closed forms of the exact flow.

Where the exact flow is piecewise polynomial of low degree (crossings,
sliding, the tangential exit) FESD with a collocation method reproduces it
exactly once the switches are on element boundaries, so its derivative must
equal the exact one to rounding; on the spiral it converges with the order
of the method. Standard time stepping gets the same (exact) derivative of
its own map, which is wrong because its grid ignores the switch.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import fesd
from fesd.gallery.ocp_examples import EVENT_CONTROLS, X0, sliding_mode_model
from fesd.systems import sliding, sliding_exit, spiral


def _sign_model() -> fesd.FilippovModel:
    x = ca.SX.sym("x")
    return fesd.FilippovModel(x, c=x, fields=[1.0, 3.0])  # xdot = 2 - sign(x)


# x0 < 0 such that the switch time -x0/3 is not on a step boundary (multiples of 0.2).
CROSSING_X0 = (-1.5, -1.37, -0.7, -0.05)


@pytest.mark.parametrize("x0", CROSSING_X0)
def test_crossing_fesd_derivative_is_one_third(x0, reformulation):
    # x(T) = T + x0/3 once the switch at t = -x0/3 is passed: dx(T)/dx0 = 1/3
    # (the switch moves with x0: slope 3 before it, 1 after).
    r = fesd.simulate(
        _sign_model(),
        [x0],
        2.0,
        10,
        scheme="gauss_legendre",
        n_stages=1,
        sensitivities=True,
        reformulation=reformulation,
    )
    assert r.success
    assert r.dx_dx0.shape == (1, 1) and r.dx_dp.shape == (1, 0)
    assert abs(r.dx_dx0[0, 0] - 1.0 / 3.0) < 1e-10
    # The switch time is an element boundary whose derivative is dt_s/dx0 = -1/3.
    s = r.sensitivities
    k = int(np.argmin(np.abs(r.t - (-x0 / 3.0))))
    assert abs(r.t[k] + x0 / 3.0) < 1e-12
    assert abs(s.dt_dx0[k, 0] + 1.0 / 3.0) < 1e-10
    assert s.residual < 1e-12


@pytest.mark.parametrize("x0", CROSSING_X0)
def test_crossing_time_stepping_derivative_is_wrong(x0, reformulation):
    r = fesd.simulate(
        _sign_model(),
        [x0],
        2.0,
        20,
        scheme="gauss_legendre",
        n_stages=1,
        fesd=False,
        n_elements=1,
        sensitivities=True,
        reformulation=reformulation,
    )
    assert r.success
    assert abs(r.dx_dx0[0, 0] - 1.0 / 3.0) > 0.1
    # A fixed grid cannot move a switch: the step sizes have no derivative.
    assert np.all(r.sensitivities.dh_dx0 == 0.0)


def test_parameter_sensitivities_closed_form(reformulation):
    # xdot = 2 + p1 below the threshold x = p0, 1 above it. From x0 < p0:
    # t_s = (p0 - x0) / (2 + p1), x(T) = p0 + T - t_s, so
    # dx/dx0 = 1/(2 + p1), dx/dp0 = 1 - 1/(2 + p1), dx/dp1 = (p0 - x0)/(2 + p1)^2.
    x, p = ca.SX.sym("x"), ca.SX.sym("p", 2)
    model = fesd.FilippovModel(x, p=p, c=x - p[0], fields=[1.0, 2.0 + p[1]])
    x0, p0, p1, T = -1.0, 0.25, 1.0, 1.0
    r = fesd.simulate(
        model,
        [x0],
        T,
        10,
        p=[p0, p1],
        scheme="radau_iia",
        n_stages=2,
        sensitivities=True,
        reformulation=reformulation,
    )
    assert r.success
    a = 2.0 + p1
    assert abs(r.x[-1, 0] - (p0 + T - (p0 - x0) / a)) < 1e-12
    np.testing.assert_allclose(r.dx_dx0, [[1.0 / a]], atol=1e-10, rtol=0)
    np.testing.assert_allclose(r.dx_dp, [[1.0 - 1.0 / a, (p0 - x0) / a**2]], atol=1e-10, rtol=0)


def test_sliding_mode_forgets_the_initial_state(reformulation):
    # xdot = 3 (x < 0), -1 (x > 0): reaches 0 at t = -x0/3 and slides there.
    b = sliding()
    r = fesd.simulate(
        b.model,
        [-1.0],
        1.0,
        7,
        scheme="radau_iia",
        n_stages=2,
        sensitivities=True,
        reformulation=reformulation,
    )
    assert r.success
    assert abs(r.dx_dx0[0, 0]) < 1e-12
    k = int(np.argmin(np.abs(r.t - 1.0 / 3.0)))
    assert abs(r.sensitivities.dt_dx0[k, 0] + 1.0 / 3.0) < 1e-10


def test_tangential_exit_closed_form(reformulation):
    # x' = v - sign(x), v' = -1 from (x0, v0): slides on x = 0 until v = -1 at
    # t = v0 + 1, then x(t) = -(t - v0 - 1)^2 / 2, so with T = 2:
    # x(T) = -(1 - v0)^2 / 2, v(T) = v0 - T, independent of x0.
    b = sliding_exit()
    v0 = float(b.x0[1])
    for n_steps in (17, 23):  # no event on a step boundary
        r = fesd.simulate(
            b.model,
            b.x0,
            b.t_final,
            n_steps,
            scheme="radau_iia",
            n_stages=2,
            sensitivities=True,
            reformulation=reformulation,
        )
        assert r.success
        np.testing.assert_allclose(r.dx_dx0, [[0.0, 1.0 - v0], [0.0, 1.0]], atol=1e-10, rtol=0)


def _spiral_flow(x0: np.ndarray, T: float = math.pi / 2) -> np.ndarray:
    """Exact spiral flow from inside the unit circle: radius r0 e^t, clockwise at 2 pi
    until r = 1 (t_s = -ln r0), counter-clockwise after."""
    r0, phi0 = math.hypot(*x0), math.atan2(x0[1], x0[0])
    t_s = -math.log(r0)
    phi = phi0 - 2 * math.pi * t_s + 2 * math.pi * (T - t_s)
    return r0 * math.exp(T) * np.array([math.cos(phi), math.sin(phi)])


def test_spiral_sensitivity_converges_with_the_order_of_the_method(reformulation):
    b = spiral()
    eps = 1e-6  # central differences of the exact flow: error ~ eps^2 |x'''| ~ 1e-10
    J = np.column_stack(
        [
            (_spiral_flow(b.x0 + eps * e) - _spiral_flow(b.x0 - eps * e)) / (2 * eps)
            for e in np.eye(2)
        ]
    )
    errors = []
    for n_steps in (30, 60):
        r = fesd.simulate(
            b.model,
            b.x0,
            b.t_final,
            n_steps,
            scheme="radau_iia",
            n_stages=3,
            sensitivities=True,
            reformulation=reformulation,
        )
        assert r.success
        errors.append(np.max(np.abs(r.dx_dx0 - J)) / np.max(np.abs(J)))
    # Radau IIA 3 is of order 5: halving h divides the error by about 32.
    assert errors[0] < 1e-5
    assert errors[0] / errors[1] > 2**4
    r = fesd.simulate(
        b.model,
        b.x0,
        b.t_final,
        30,
        scheme="radau_iia",
        n_stages=3,
        fesd=False,
        sensitivities=True,
        reformulation=reformulation,
    )
    assert np.max(np.abs(r.dx_dx0 - J)) / np.max(np.abs(J)) > 0.1


def test_sensitivities_with_controls_and_several_subsystems(reformulation):
    # The sliding-mode system with fixed controls (crossings, slides on both
    # surfaces, exits): the derivative has the right shape and is exact for
    # the discrete map where it is smooth (small linearisation residual).
    u = np.repeat(EVENT_CONTROLS, 3, axis=0)
    r = fesd.simulate(
        sliding_mode_model(),
        X0,
        4.0,
        18,
        u=u,
        scheme="radau_iia",
        n_stages=2,
        sensitivities=True,
        reformulation=reformulation,
    )
    assert r.success
    s = r.sensitivities
    n_el, n_s = r.theta.shape[:2]
    assert r.dx_dx0.shape == (4, 4) and r.dx_dp.shape == (4, 0)
    assert s.dx_dx0.shape == (n_el + 1, 4, 4)
    assert s.dx_stages_dx0.shape == (n_el, n_s, 4, 4)
    assert s.dh_dx0.shape == (n_el, 4)
    np.testing.assert_array_equal(s.dx_dx0[0], np.eye(4))
    assert s.residual < 1e-10
    # v = (x3, x4) integrates u and is untouched by the switches: dv(T)/dv0 = I.
    np.testing.assert_allclose(r.dx_dx0[2:, 2:], np.eye(2), atol=1e-10)
    np.testing.assert_allclose(r.dx_dx0[2:, :2], 0.0, atol=1e-10)


def test_sensitivities_off_by_default_and_validated():
    r = fesd.simulate(_sign_model(), [-1.0], 1.0, 5)
    assert r.sensitivities is None and r.dx_dx0 is None and r.dx_dp is None
    with pytest.raises(ValueError, match="sensitivities: expected True or False"):
        fesd.simulate(_sign_model(), [-1.0], 1.0, 5, sensitivities="yes")
