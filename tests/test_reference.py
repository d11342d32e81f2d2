"""The event-driven reference integrator against closed-form solutions.

Tolerance policy: in the piecewise-polynomial cases (tests 1-3, 5, 6) the
exact solution is a polynomial of degree <= 2 in each mode, which DOP853
(order 8) integrates exactly; events are located by Brent's method on the
dense output to a few ulps. What remains is rounding, ~1e-15, so those
tests assert 1e-12: tight, with three decades for rounding accumulated
over restarts. The spiral's solution is not polynomial; its bounds follow
from the integration tolerance (rtol = atol = 1e-13). So do those of the
non-polynomial parts of the step-form tests (section 8): the IRMA
network's exponentials and the logarithm of the product-sliding case.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from fesd import reference
from fesd.gallery.ocp_examples import C_A, C_B, EVENT_CONTROLS, sliding_mode_model
from fesd.model import FilippovModel
from fesd.reference import ReferenceEvent, reference_solution
from fesd.systems import IRMA_GAMMA, IRMA_THRESHOLDS, IRMA_X0, irma

# Rounding-level bound of the piecewise-polynomial cases (see module docstring).
EXACT_TOL = 1e-12


def _scalar_model(f_plus: float, f_minus: float, with_control: bool = False) -> FilippovModel:
    """``xdot = f_plus`` for ``x > 0``, ``f_minus`` for ``x < 0`` (plus ``u`` if asked)."""
    x = ca.SX.sym("x")
    if not with_control:
        return FilippovModel(x, c=x, fields=[f_plus, f_minus])
    u = ca.SX.sym("u")
    return FilippovModel(x, u=u, c=x, fields=[f_plus, f_minus], f0=u)


def _kinds(sol) -> list[tuple[int, str]]:
    return [(e.subsystem, e.kind) for e in sol.events]


# -- 1. crossing ------------------------------------------------------------------


def test_crossing_time_and_final_state() -> None:
    # xdot = 3 for x < 0, 1 for x > 0 from x0 = -1: x = 3t - 1 up to t = 1/3,
    # then x = t - 1/3.
    sol = reference_solution(_scalar_model(1.0, 3.0), [-1.0], 1.0)
    assert _kinds(sol) == [(0, "crossing")]
    # Measured: event 1.3e-15, x(1) 1.1e-15.
    assert abs(sol.events[0].t - 1.0 / 3.0) <= EXACT_TOL
    assert abs(sol.x_final[0] - 2.0 / 3.0) <= EXACT_TOL
    assert sol.x_final.shape == (1,)
    for t in (0.0, 0.2, 1.0 / 3.0, 0.8, 1.0):
        exact = 3.0 * t - 1.0 if t <= 1.0 / 3.0 else t - 1.0 / 3.0
        assert abs(sol.state_at(t)[0] - exact) <= EXACT_TOL


def test_start_on_the_surface_follows_the_fields() -> None:
    # Both fields point up: x0 = 0 goes into x > 0 at once (x = t), no event.
    up = reference_solution(_scalar_model(1.0, 3.0), 0.0, 1.0)
    assert up.events == ()
    assert abs(up.x_final[0] - 1.0) <= EXACT_TOL
    # Both fields point at the surface: x0 = 0 slides there for good.
    slide = reference_solution(_scalar_model(-1.0, 3.0), 0.0, 1.0)
    assert slide.events == ()
    assert abs(slide.x_final[0]) <= EXACT_TOL


# -- 2. sliding entry -------------------------------------------------------------


def test_sliding_entry() -> None:
    # xdot = 3 for x < 0, -1 for x > 0: reaches 0 at t = 1/3 and stays.
    sol = reference_solution(_scalar_model(-1.0, 3.0), [-1.0], 1.0)
    assert _kinds(sol) == [(0, "slide_start")]
    # Measured: event 1.3e-15, x(1) exactly 0 (sliding xdot = 0 is exact).
    assert abs(sol.events[0].t - 1.0 / 3.0) <= EXACT_TOL
    assert abs(sol.x_final[0]) <= EXACT_TOL
    np.testing.assert_allclose(sol.event_times("slide_start"), [1.0 / 3.0], atol=EXACT_TOL)
    assert sol.event_times("crossing").size == 0


# -- 3. tangential exit ---------------------------------------------------------------


def _tangential_model() -> FilippovModel:
    """``x' = v - sign(x)``, ``v' = -1``."""
    x = ca.SX.sym("x", 2)
    return FilippovModel(x, c=x[0], fields=[[-1.0, 0.0], [1.0, 0.0]], f0=ca.vertcat(x[1], -1.0))


def test_tangential_exit_is_located_by_the_equivalent_control() -> None:
    # x = 1 - t/2 - t^2/2 hits 0 at t = 1 with v = -1/2: fields -3/2 and +1/2
    # point at x = 0, so it slides with alpha = (1 + v)/2 until v = -1 at
    # t = 3/2. Then x = -(t - 3/2)^2 / 2: x(2) = -1/8, v(2) = -3/2. The exit
    # is tangential (x leaves 0 quadratically); c would locate it only to
    # ~sqrt(1e-16), alpha locates it to rounding.
    sol = reference_solution(_tangential_model(), [1.0, 0.5], 2.0)
    assert _kinds(sol) == [(0, "slide_start"), (0, "slide_end")]
    # Measured: events 0 and 1.6e-15, x(2) 8e-16.
    np.testing.assert_allclose([e.t for e in sol.events], [1.0, 1.5], rtol=0, atol=EXACT_TOL)
    np.testing.assert_allclose(sol.x_final, [-0.125, -1.5], rtol=0, atol=EXACT_TOL)
    # Dense output inside the sliding segment and after the exit.
    np.testing.assert_allclose(sol.state_at(1.25), [0.0, -0.75], rtol=0, atol=EXACT_TOL)
    np.testing.assert_allclose(sol.state_at(1.75), [-0.03125, -1.25], rtol=0, atol=EXACT_TOL)


def test_event_cap_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    # Two events happen; a cap of one must stop with a message, not truncate.
    monkeypatch.setattr(reference, "MAX_EVENTS", 1)
    with pytest.raises(RuntimeError, match="MAX_EVENTS"):
        reference_solution(_tangential_model(), [1.0, 0.5], 2.0)


# -- 4. spiral -----------------------------------------------------------------------


def _spiral_exact(t: float) -> np.ndarray:
    # Radius e^(t - 1), clockwise at 2 pi inside the circle, counter-clockwise outside.
    phi = -2 * math.pi * t if t <= 1.0 else -2 * math.pi + 2 * math.pi * (t - 1.0)
    return math.exp(t - 1.0) * np.array([math.cos(phi), math.sin(phi)])


def test_spiral_crossing() -> None:
    x = ca.SX.sym("x", 2)
    two_pi = 2 * math.pi
    A1 = ca.DM([[1, two_pi], [-two_pi, 1]])
    A2 = ca.DM([[1, -two_pi], [two_pi, 1]])
    model = FilippovModel(x, c=x[0] ** 2 + x[1] ** 2 - 1, fields=[A2 @ x, A1 @ x])
    sol = reference_solution(model, [math.exp(-1.0), 0.0], math.pi / 2)
    assert _kinds(sol) == [(0, "crossing")]
    # Not polynomial: the error is the integrator's, rtol = atol = 1e-13
    # accumulated over ~70 steps of a solution growing like e^t (measured:
    # event 1.2e-13, x 2.6e-12, dense output 2.7e-12). 1e-11 / 2e-11 leave
    # a decade of margin.
    assert abs(sol.events[0].t - 1.0) <= 1e-11
    np.testing.assert_allclose(
        sol.x_final, [-1.5974603774506981, -0.7614936206060115], rtol=0, atol=2e-11
    )
    for t in np.linspace(0.0, math.pi / 2, 13):
        np.testing.assert_allclose(sol.state_at(t), _spiral_exact(t), rtol=0, atol=2e-11)


# -- 5. two coupled surfaces at once ------------------------------------------------------


def _coupled_model() -> FilippovModel:
    """``q' = -sign(z) + v``, ``v' = (-1, -1)`` with ``z = (q1, q1/2 + q2)``."""
    x = ca.SX.sym("x", 4)
    q, v = x[:2], x[2:]
    e1, e2 = ca.DM([1, 0, 0, 0]), ca.DM([0, 1, 0, 0])
    return FilippovModel(
        x,
        subsystems=[(q[0], [-e1, e1]), (0.5 * q[0] + q[1], [-e2, e2])],
        f0=ca.vertcat(v, -1.0, -1.0),
    )


def test_two_coupled_surfaces() -> None:
    # q' = -sign(z) + v with z = (q1, q1/2 + q2), v' = (-1, -1). The surface
    # normals are not orthogonal, so the 2x2 equivalent-control system
    # grad z . (f+ - f-) = [[-2, 0], [-1, -2]] is coupled. By hand:
    #   t = 1     z1 = q1 = 1 - t/2 - t^2/2 reaches 0, v1 = -1/2: slides;
    #   t = 5/4   z2 = 31/32 - 3t^2/4 (t <= 1), then z2' = 1/4 - t: 0 at 5/4,
    #             v2 = 0: slides on both, alpha = (1 + v)/2;
    #   t = 3/2   v1 = -1: alpha1 = 0, z1 leaves: z1 = -(t - 3/2)^2 / 2;
    #   t = 2     alone on z2, alpha2 = (1 + v2 + (1 + v1)/2)/2 reaches 0;
    #             then z2 = -3/4 (t - 2)^2.
    # At T = 5/2: q1 = -1/2, z2 = -3/16, so q2 = z2 - q1/2 = 1/16; v = (-2, -5/4).
    sol = reference_solution(_coupled_model(), [1.0, 15.0 / 32.0, 0.5, 1.25], 2.5)
    assert _kinds(sol) == [
        (0, "slide_start"),
        (1, "slide_start"),
        (0, "slide_end"),
        (1, "slide_end"),
    ]
    # Measured: events <= 4.5e-16, x(T) <= 4.5e-16.
    np.testing.assert_allclose(
        [e.t for e in sol.events], [1.0, 1.25, 1.5, 2.0], rtol=0, atol=EXACT_TOL
    )
    np.testing.assert_allclose(sol.x_final, [-0.5, 0.0625, -2.0, -1.25], rtol=0, atol=EXACT_TOL)
    # On both surfaces q stands still; after the first exit z2 stays 0.
    np.testing.assert_allclose(sol.state_at(1.4)[:2], [0.0, 0.0], rtol=0, atol=EXACT_TOL)
    np.testing.assert_allclose(sol.state_at(1.7)[:2], [-0.02, 0.01], rtol=0, atol=EXACT_TOL)
    np.testing.assert_allclose(sol.event_times(subsystem=1), [1.25, 2.0], rtol=0, atol=EXACT_TOL)


# -- 6. piecewise-constant controls ------------------------------------------------------


def test_piecewise_constant_controls() -> None:
    # xdot = u + 1 (x > 0), u + 3 (x < 0), x0 = -1, u = 0, -2, 1 on thirds of [0, 3/2]:
    #   [0, 1/2]   u = 0: crosses at 1/3, x(1/2) = 1/6;
    #   [1/2, 1]   u = -2: xdot = -1 above, +1 below: back to 0 at 2/3, slides;
    #   [1, 3/2]   u = 1: xdot = 2 and 4, the equivalent control would be 2 > 1,
    #              so sliding ends at the control change: x = 2 (t - 1), x(3/2) = 1.
    sol = reference_solution(
        _scalar_model(1.0, 3.0, with_control=True), -1.0, 1.5, u=[[0], [-2], [1]]
    )
    assert _kinds(sol) == [(0, "crossing"), (0, "slide_start"), (0, "slide_end")]
    # Measured: events 1.3e-15, x(T) 4.4e-16.
    np.testing.assert_allclose(
        [e.t for e in sol.events], [1.0 / 3.0, 2.0 / 3.0, 1.0], rtol=0, atol=EXACT_TOL
    )
    assert abs(sol.x_final[0] - 1.0) <= EXACT_TOL
    assert abs(sol.state_at(0.5)[0] - 1.0 / 6.0) <= EXACT_TOL
    # A constant control of shape (n_u,) is one interval: xdot = 1 below, -1
    # above, so x = t - 1 slides from t = 1 on.
    const = reference_solution(_scalar_model(1.0, 3.0, with_control=True), -1.0, 1.5, u=[-2.0])
    assert _kinds(const) == [(0, "slide_start")]
    assert abs(const.events[0].t - 1.0) <= EXACT_TOL
    assert abs(const.x_final[0]) <= EXACT_TOL


def test_crossing_exactly_at_a_control_change() -> None:
    # The crossing at t = 1/3 falls on a control boundary (u = 0 throughout,
    # N = 3): whichever side of the boundary the root lands on, the crossing
    # is reported once and does not retrigger. Measured: 0 and 3.3e-16.
    model = _scalar_model(1.0, 3.0, with_control=True)
    sol = reference_solution(model, -1.0, 1.0, u=np.zeros((3, 1)))
    assert _kinds(sol) == [(0, "crossing")]
    assert abs(sol.events[0].t - 1.0 / 3.0) <= EXACT_TOL
    assert abs(sol.x_final[0] - 2.0 / 3.0) <= EXACT_TOL


def test_start_on_two_surfaces() -> None:
    # The coupled model of test 5 from q = 0, v = (1/2, 0): both surfaces
    # attract, so it slides on both from t = 0 (not an event), with
    # alpha = (1 + v)/2. z2 leaves at t = 1 (v2 = -1), z1 at t = 3/2; then
    # q1 = -(t - 3/2)^2 / 2 and q2 = -(t - 1)^2 / 2 (q2' = 1 + v2 after t = 1).
    # Measured: events 1.6e-15, x(2) 4.4e-16.
    sol = reference_solution(_coupled_model(), [0.0, 0.0, 0.5, 0.0], 2.0)
    assert _kinds(sol) == [(1, "slide_end"), (0, "slide_end")]
    np.testing.assert_allclose([e.t for e in sol.events], [1.0, 1.5], rtol=0, atol=EXACT_TOL)
    np.testing.assert_allclose(sol.x_final, [-0.125, -0.5, -1.5, -2.0], rtol=0, atol=EXACT_TOL)


# -- 7. the lecture's sliding-mode system ------------------------------------------------

LECTURE_U = EVENT_CONTROLS
LECTURE_X0 = np.array([2 * math.pi / 3, math.pi / 3, 0.0, 0.0])


def test_lecture_sliding_mode_events() -> None:
    sol = reference_solution(sliding_mode_model(), LECTURE_X0, 4.0, u=LECTURE_U)
    # Order: slide on c2, then on both, then leave c2, then c1.
    assert _kinds(sol) == [
        (1, "slide_start"),
        (0, "slide_start"),
        (1, "slide_end"),
        (0, "slide_end"),
    ]
    # The independent check gives the exits to 6 decimals: 5e-6 is their
    # rounding (5e-7) with margin. Measured: 1.3e-7 and 3.8e-8.
    assert abs(sol.event_times("slide_end", 1)[0] - 2.333754) <= 5e-6
    assert abs(sol.event_times("slide_end", 0)[0] - 2.667170) <= 5e-6
    assert np.all(np.diff(sol.event_times()) > 0)


def test_lecture_sliding_mode_tolerance_consistency() -> None:
    # Self-consistency: 100x looser tolerances move nothing beyond 1e-9
    # (measured 2e-15 in x_final and 9e-16 in the event times, since the
    # dynamics are nearly polynomial in each mode).
    tight = reference_solution(sliding_mode_model(), LECTURE_X0, 4.0, u=LECTURE_U)
    loose = reference_solution(
        sliding_mode_model(), LECTURE_X0, 4.0, u=LECTURE_U, rtol=1e-11, atol=1e-11
    )
    assert _kinds(tight) == _kinds(loose)
    np.testing.assert_allclose(tight.x_final, loose.x_final, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tight.event_times(), loose.event_times(), rtol=0, atol=1e-9)


# -- 8. models written with step functions ------------------------------------------------


def _step_coupled_model() -> FilippovModel:
    """`_coupled_model` in step form: ``-sign(z_j) = 1 - 2 alpha_j``."""
    x = ca.SX.sym("x", 4)
    alpha = ca.SX.sym("alpha", 2)
    q, v = x[:2], x[2:]
    return FilippovModel(
        x,
        c=ca.vertcat(q[0], 0.5 * q[0] + q[1]),
        alpha=alpha,
        f=ca.vertcat(v + 1 - 2 * alpha, -1.0, -1.0),
    )


def _step_sliding_mode_model() -> FilippovModel:
    """`sliding_mode_model` in step form."""
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    alpha = ca.SX.sym("alpha", 2)
    q1, q2, v = x[0], x[1], x[2:]
    c = ca.vertcat(q1 + C_A * q2**2, C_B * q1**3 + q2)
    return FilippovModel(x, u=u, c=c, alpha=alpha, f=ca.vertcat(v + 1 - 2 * alpha, u))


@pytest.mark.parametrize(
    ("region", "step", "x0", "t_final", "u"),
    [
        (_coupled_model, _step_coupled_model, [1.0, 15.0 / 32.0, 0.5, 1.25], 2.5, None),
        (_coupled_model, _step_coupled_model, [0.0, 0.0, 0.5, 0.0], 2.0, None),
        (sliding_mode_model, _step_sliding_mode_model, LECTURE_X0, 4.0, LECTURE_U),
    ],
)
def test_step_form_of_a_scalar_subsystem_model_gives_the_same_solution(
    region, step, x0, t_final: float, u
) -> None:
    # The same Filippov system written both ways (sliding on one and two
    # surfaces, exits, control changes): the same events and final state.
    # Both are affine in alpha with the same coefficients, so they agree to
    # rounding (measured: identical, 0 difference).
    a = reference_solution(region(), x0, t_final, u=u)
    b = reference_solution(step(), x0, t_final, u=u)
    assert len(a.events) >= 2
    assert _kinds(a) == _kinds(b)
    np.testing.assert_allclose(a.event_times(), b.event_times(), rtol=0, atol=EXACT_TOL)
    np.testing.assert_allclose(a.x_final, b.x_final, rtol=0, atol=EXACT_TOL)


# IRMA gene network, switch-on experiment (time in minutes): x_i' = k_i(alpha) - gamma_i x_i.
# The model is fesd.systems.irma; the closed form below writes its rates again.


def _irma_k(a) -> list:
    """Production rates ``k_i`` from the steps ``a`` (numbers or SX)."""
    return [
        1.1e-4 + 9e-4 * a[5],
        3e-4 + 0.15 * a[0],
        6e-4 + 0.018 * a[2],
        5e-4 + 0.03 * a[1] * (1 - a[4]),
        7.5e-4 + 0.015 * a[3],
    ]


def _irma_model() -> FilippovModel:
    return irma()


def _irma_closed_form(t_final: float) -> tuple[list[tuple[float, int]], np.ndarray]:
    """Crossings ``(t, j)`` and ``x(t_final)`` of IRMA by the exact relaxations.

    Between events ``x_i(t) = k_i/gamma_i + (x_i(t0) - k_i/gamma_i) exp(-gamma_i (t - t0))``,
    monotone in t, so each threshold is crossed at most once per segment and
    brentq brackets it between t0 and t_final. No x_i' depends on the step of
    its own thresholds, so the rates on both sides of a surface agree: every
    event is a crossing (no sliding), and the state just crossed relaxes on
    away from its threshold (it is not watched again in the next segment).
    """
    t0, x0, alpha, last = 0.0, IRMA_X0.copy(), np.zeros(7), -1
    for j, (i, theta) in enumerate(IRMA_THRESHOLDS):
        alpha[j] = float(x0[i] > theta)
    events = []
    while True:
        eq = np.array(_irma_k(alpha)) / IRMA_GAMMA

        def x_at(t, t0=t0, x0=x0, eq=eq):
            return eq + (x0 - eq) * np.exp(-IRMA_GAMMA * (t - t0))

        roots = []
        for j, (i, theta) in enumerate(IRMA_THRESHOLDS):
            g0, g1 = x0[i] - theta, x_at(t_final)[i] - theta
            if j != last and g0 * g1 < 0:
                t_j = brentq(lambda t, i=i, th=theta: x_at(t)[i] - th, t0, t_final, xtol=1e-15)
                roots.append((t_j, j))
        if not roots:
            return events, x_at(t_final)
        t0, last = min(roots)
        x0 = x_at(t0)
        alpha[last] = 1.0 - alpha[last]
        events.append((t0, last))


def test_irma_matches_the_closed_form() -> None:
    # Measured (first run): two switches in [0, 100], both crossings: c_5 at
    # t = 25.54 (x4 falls below 0.04: x4 = 0.025 + 0.025 exp(-0.02 t), so
    # t = 50 ln(5/3) exactly) and c_0 at t = 39.19 (x1 falls below 0.01);
    # x2 relaxes towards 0.0075 but stays above 0.08 by t = 100.
    t_final = 100.0
    exact_events, exact_x = _irma_closed_form(t_final)
    assert [j for _, j in exact_events] == [5, 0]
    assert abs(exact_events[0][0] - 50.0 * math.log(5.0 / 3.0)) <= 1e-12
    sol = reference_solution(_irma_model(), IRMA_X0, t_final)
    assert _kinds(sol) == [(5, "crossing"), (0, "crossing")]
    # DOP853 at rtol = atol = 1e-13 over 100 minutes of exponentials. Measured:
    # events 3.3e-11 (the second: x1 nears 0.01 at only 3.9e-4 per minute, so
    # its ~1e-14 error becomes 3e-11 in time; the first is 7e-15), x(100)
    # 4.1e-13. The bounds 1e-9 / 1e-10 leave a factor 30 / 250.
    np.testing.assert_allclose(sol.event_times(), [t for t, _ in exact_events], rtol=0, atol=1e-9)
    np.testing.assert_allclose(sol.x_final, exact_x, rtol=0, atol=1e-10)


def _product_sliding_model() -> FilippovModel:
    """``q1' = 3/5 - alpha1 (1 + alpha2)/2``, ``q2' = w - alpha2``, ``w' = -1/5``, ``y' = alpha1``.

    ``y`` records the integral of ``alpha1``.
    """
    x = ca.SX.sym("x", 4)
    alpha = ca.SX.sym("alpha", 2)
    f = ca.vertcat(0.6 - alpha[0] * (1 + alpha[1]) / 2, x[2] - alpha[1], -0.2, alpha[0])
    return FilippovModel(x, c=x[:2], alpha=alpha, f=f)


def test_sliding_on_two_surfaces_with_a_product_of_steps() -> None:
    # From q = (-0.6, -0.425), w = 0.9, y = 0, by hand (w = 0.9 - t/5):
    #   t = 1/2   q2 = -0.425 + 0.9 t - t^2/10 reaches 0; with alpha1 = 0 the
    #             rates are w - 1 < 0 < w: slides with alpha2 = w;
    #   t = 1     q1 = -0.6 + 0.6 t reaches 0; rates -0.25 < 0 < 0.6: slides on
    #             both. The equivalent control solves the bilinear system
    #             alpha1 (1 + alpha2) = 6/5, alpha2 = w: alpha1 = 6/5 / (1 + w);
    #   t = 7/2   w = 1/5, alpha1 reaches 1: tangential exit of q1, then
    #             q1' = 0.1 - w/2 = (t - 7/2)/10, q1 = (t - 7/2)^2 / 20;
    #   t = 9/2   w = 0, alpha2 reaches 0: q2 leaves, q2 = -(t - 9/2)^2 / 10,
    #             q1' = 1/10.
    # At T = 5: q = (1/10, -1/40), w = -1/10, y = int alpha1 = 6 ln(17/12) + 3/2.
    # Dropping the product (alpha1 = 6/5) would exit at once; solving it
    # wrongly would show in y and in the exit time.
    sol = reference_solution(_product_sliding_model(), [-0.6, -0.425, 0.9, 0.0], 5.0)
    assert _kinds(sol) == [
        (1, "slide_start"),
        (0, "slide_start"),
        (0, "slide_end"),
        (1, "slide_end"),
    ]
    # Piecewise polynomial except y on [1, 7/2]. Measured: events 2.7e-15,
    # q and w 5.8e-16, y 1.3e-13 (the integration tolerance, 1e-13, on a
    # non-polynomial integrand), c on the surfaces <= 3.6e-16.
    np.testing.assert_allclose(sol.event_times(), [0.5, 1.0, 3.5, 4.5], rtol=0, atol=EXACT_TOL)
    np.testing.assert_allclose(sol.x_final[:3], [0.1, -0.025, -0.1], rtol=0, atol=EXACT_TOL)
    assert abs(sol.x_final[3] - (6.0 * math.log(17.0 / 12.0) + 1.5)) <= 1e-11
    for t in np.linspace(1.0, 3.5, 11):
        state = sol.state_at(t)
        np.testing.assert_allclose(state[:2], [0.0, 0.0], rtol=0, atol=EXACT_TOL)
        assert abs(state[3] - 6.0 * math.log(1.7 / (1.9 - 0.2 * t))) <= 1e-11


def test_equivalent_control_that_ceases_to_exist_raises() -> None:
    # q1' = w - 2 alpha1 + 2 alpha2, q2' = 1 - 3 alpha2 + 2 alpha1 alpha2, w' = 1.
    # It slides on q2 from t = 1/10 (alpha1 = 0, alpha2 = 1/3), on both from
    # t = 3/10 (w = -1/5). There alpha1 = w/2 + alpha2 and alpha2 solves
    # 2 s^2 + (w - 3) s + 1 = 0, whose two roots meet inside the box
    # (alpha2 = 1/sqrt 2, alpha1 = 0.79) at w = 3 - 2 sqrt 2 and are complex
    # after: the step-form sliding mode ends without an exit.
    x = ca.SX.sym("x", 3)
    alpha = ca.SX.sym("alpha", 2)
    f = ca.vertcat(
        x[2] - 2 * alpha[0] + 2 * alpha[1], 1 - 3 * alpha[1] + 2 * alpha[0] * alpha[1], 1.0
    )
    model = FilippovModel(x, c=x[:2], alpha=alpha, f=f)
    x0 = [-17.0 / 600.0, -0.1, -0.5]
    t_fold = 3.0 - 2.0 * math.sqrt(2.0) + 0.5
    # Just before the fold all is well: both slide, q stays at 0.
    before = reference_solution(model, x0, t_fold - 0.01)
    assert _kinds(before) == [(1, "slide_start"), (0, "slide_start")]
    np.testing.assert_allclose(before.event_times(), [0.1, 0.3], rtol=0, atol=EXACT_TOL)
    np.testing.assert_allclose(before.x_final[:2], [0.0, 0.0], rtol=0, atol=EXACT_TOL)
    with pytest.raises(
        RuntimeError,
        match=r"equivalent control undefined .* switching functions K = \[0, 1\] have no "
        r"solution alpha_K",
    ):
        reference_solution(model, x0, t_fold + 0.3)


# -- 9. bad input ----------------------------------------------------------------------


def test_model_outside_the_scalar_class() -> None:
    x = ca.SX.sym("x", 2)
    two_c = FilippovModel(x, c=x, fields=[[1, 0], [0, 1], [-1, 0], [0, -1]])
    with pytest.raises(ValueError, match=r"model: subsystem 0 has 2 switching functions"):
        reference_solution(two_c, [1.0, 1.0], 1.0)
    three_fields = FilippovModel(
        x, c=x, fields=[[1, 0], [0, 1], [-1, 0]], S=[[1, 1], [1, -1], [-1, 1]]
    )
    with pytest.raises(ValueError, match=r"model: .* 3 fields"):
        reference_solution(three_fields, [1.0, 1.0], 1.0)
    # The offending subsystem is named when the others are fine.
    mixed = FilippovModel(x, subsystems=[(x[0], [[1, 0], [-1, 0]]), (x, [[1, 0]] * 4)])
    with pytest.raises(ValueError, match=r"model: subsystem 1"):
        reference_solution(mixed, [1.0, 1.0], 1.0)
    with pytest.raises(ValueError, match=r"^model:"):
        reference_solution("not a model", [1.0], 1.0)  # type: ignore[arg-type]


def test_bad_arrays_and_numbers() -> None:
    model = _scalar_model(1.0, 3.0, with_control=True)
    with pytest.raises(ValueError, match=r"^x0: expected shape \(1,\)"):
        reference_solution(model, [1.0, 2.0], 1.0)
    with pytest.raises(ValueError, match=r"^x0: entries must be finite"):
        reference_solution(model, [math.nan], 1.0)
    with pytest.raises(ValueError, match=r"^t_final:"):
        reference_solution(model, [-1.0], math.inf)
    with pytest.raises(ValueError, match=r"^t_final:"):
        reference_solution(model, [-1.0], 0.0)
    with pytest.raises(ValueError, match=r"^u: entries must be finite"):
        reference_solution(model, [-1.0], 1.0, u=[[0.0], [math.inf]])
    with pytest.raises(ValueError, match=r"^u: expected shape"):
        reference_solution(model, [-1.0], 1.0, u=np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"^rtol:"):
        reference_solution(model, [-1.0], 1.0, rtol=1e-16)
    with pytest.raises(ValueError, match=r"^atol:"):
        reference_solution(model, [-1.0], 1.0, atol=-1.0)
    sol = reference_solution(model, [-1.0], 1.0)
    with pytest.raises(ValueError, match=r"^t:"):
        sol.state_at(1.5)
    with pytest.raises(ValueError, match=r"^kind:"):
        sol.event_times("bounce")


def test_event_is_a_value() -> None:
    # Events are frozen and compare by value, so tests can match them directly.
    event = ReferenceEvent(0.5, 0, "crossing")
    assert event == ReferenceEvent(0.5, 0, "crossing")
    with pytest.raises(AttributeError):
        event.t = 1.0  # type: ignore[misc]
