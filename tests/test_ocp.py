"""Optimal control with FESD against analytic optima and re-simulation."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import fesd

# -- Stewart & Anitescu tutorial OCP (fesd-method.md §8) -------------------------

X0_STAR = (9 - math.sqrt(417)) / 8
V_STAR = 1385 / 288 - 139 * math.sqrt(417) / 864


def _stewart_anitescu(method: str) -> fesd.Ocp:
    x = ca.SX.sym("x")
    model = fesd.FilippovModel(x, c=x, fields=[1.0, 3.0])  # xdot = 2 - sign(x)
    ocp = fesd.Ocp(
        model,
        t_final=2.0,
        n_intervals=1,
        n_elements=25,
        scheme="gauss_legendre",
        n_stages=2,
        method=method,
    )
    ocp.minimize(ocp.integral(x**2) + ocp.at_tf((x - 5 / 3) ** 2))
    ocp.subject_to(ocp.bounded(-6, ocp.at_t0(x), 0))
    return ocp


GUESSES = np.linspace(-2.0, -0.8, 7)


def test_stewart_anitescu_fesd_finds_the_optimum_from_every_guess() -> None:
    ocp = _stewart_anitescu("fesd")
    for guess in GUESSES:
        result = ocp.solve(x_guess=[guess])
        assert result.success, result.message
        # The trajectory is piecewise linear and FESD puts the switch on an
        # element boundary, so the discretisation is exact: what is left is
        # the NLP tolerance. 1e-6 is the bound.
        assert abs(result.x0[0] - X0_STAR) <= 1e-6, guess
        assert abs(result.cost - V_STAR) <= 1e-6, guess
        assert result.comp_residual <= 1e-9


def test_stewart_anitescu_time_stepping_has_artificial_minima() -> None:
    ocp = _stewart_anitescu("time_stepping")
    ends = [ocp.solve(x_guess=[g]).x0[0] for g in GUESSES]
    # The lecture's point: fixed-step time stepping stops away from x0*.
    assert max(abs(e - X0_STAR) for e in ends) > 1e-2


def test_stewart_anitescu_smoothing_runs() -> None:
    result = _stewart_anitescu("smoothing").solve(x_guess=[-1.0])
    assert result.success, result.message
    assert result.comp_residual == 0.0  # no complementarity left
    assert -6 <= result.x0[0] <= 0


# -- the lecture's sliding-mode OCP ----------------------------------------------

Q_TARGET = np.array([-math.pi / 6, -math.pi / 4])
X0 = np.array([2 * math.pi / 3, math.pi / 3, 0.0, 0.0])


def _sliding_mode_model() -> tuple[fesd.FilippovModel, ca.SX, ca.SX, ca.SX]:
    q, v, u = ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("u", 2)
    x = ca.vertcat(q, v)
    c1 = q[0] + 0.15 * q[1] ** 2
    c2 = 0.05 * q[0] ** 3 + q[1]
    e1, e2 = ca.DM([1, 0, 0, 0]), ca.DM([0, 1, 0, 0])
    model = fesd.FilippovModel(
        x, u=u, subsystems=[(c1, [-e1, e1]), (c2, [-e2, e2])], f0=ca.vertcat(v, u)
    )
    return model, q, v, u


def _sliding_mode_ocp(method: str) -> tuple[fesd.Ocp, fesd.FilippovModel]:
    model, q, v, u = _sliding_mode_model()
    ocp = fesd.Ocp(
        model,
        t_final=4.0,
        n_intervals=6,
        n_elements=2,
        scheme="radau_iia",
        n_stages=3,
        method=method,
    )
    ocp.minimize(ocp.integral(ca.sumsqr(u) + ca.sumsqr(v)))
    ocp.subject_to(ocp.at_t0(model.x) == X0)
    ocp.subject_to(ocp.bounded(-2, v, 2))
    ocp.subject_to(ocp.bounded(-10, u, 10))
    ocp.subject_to(ocp.at_tf(q) == Q_TARGET)
    return ocp, model


def _resimulated_terminal_error(model: fesd.FilippovModel, u: np.ndarray) -> float:
    # Independent check: fesd's simulation with Radau IIA n_s = 4 on a grid 40
    # times finer than the OCP's (order 7; refining further changes the
    # terminal error by < 1e-10).
    refine = 40
    sim = fesd.simulate(model, X0, 4.0, len(u) * refine, u=np.repeat(u, refine, axis=0), n_stages=4)
    assert sim.success, sim.message
    return float(np.max(np.abs(sim.x[-1][:2] - Q_TARGET)))


@pytest.fixture(scope="module")
def sliding_mode_solutions() -> dict:
    out = {}
    for method in ("fesd", "time_stepping"):
        ocp, model = _sliding_mode_ocp(method)
        result = ocp.solve()
        out[method] = (result, _resimulated_terminal_error(model, result.u))
    return out


def test_sliding_mode_fesd_controls_reach_the_target(sliding_mode_solutions) -> None:
    result, error = sliding_mode_solutions["fesd"]
    assert result.success, result.message
    assert result.comp_residual <= 1e-9
    assert error <= 1e-5
    # The optimal trajectory slides on both surfaces at times.
    assert result.switch_times.size >= 2


def test_sliding_mode_time_stepping_is_far_worse(sliding_mode_solutions) -> None:
    _, fesd_error = sliding_mode_solutions["fesd"]
    ts_result, ts_error = sliding_mode_solutions["time_stepping"]
    assert ts_result.success, ts_result.message
    assert ts_error >= 100 * fesd_error


# -- time-optimal control with a state-dependent switch ---------------------------


def test_time_optimal_double_integrator_with_gain_switch() -> None:
    # x1' = x2, x2' = k(x2) u with k = 1 below speed 1 and 2 above, |u| <= 1,
    # from rest to x1 = 2.5. Optimal: u = 1 throughout; speed 1 is reached at
    # t = 1 (x1 = 0.5), then x1 = 0.5 + s + s^2 = 2.5 at s = 1: T* = 2.
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    model = fesd.FilippovModel(
        x, u=u, c=x[1] - 1, fields=[ca.vertcat(x[1], 2 * u), ca.vertcat(x[1], u)]
    )
    ocp = fesd.Ocp(model, t_final=fesd.FreeTime(guess=3.0, lb=0.5, ub=10.0), n_intervals=4)
    ocp.minimize(ocp.T)
    ocp.subject_to(ocp.at_t0(x) == [0.0, 0.0])
    ocp.subject_to(ocp.bounded(-1, u, 1))
    ocp.subject_to(ocp.at_tf(x[0]) == 2.5)
    result = ocp.solve(u_guess=[0.5])
    assert result.success, result.message
    # Piecewise-quadratic exact solution, integrated exactly by Radau IIA on
    # elements that start and end at the switch: only solver tolerance remains.
    assert abs(result.t_final - 2.0) <= 1e-6
    assert abs(result.switch_times[0] - 1.0) <= 1e-6
    np.testing.assert_allclose(result.u, 1.0, atol=1e-6)


# -- bad input and failure -----------------------------------------------------


def _simple_model() -> tuple[fesd.FilippovModel, ca.SX, ca.SX]:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return fesd.FilippovModel(x, u=u, c=x, fields=[u - 1, u + 1]), x, u


def test_bad_ocp_input_names_the_argument() -> None:
    model, x, u = _simple_model()
    with pytest.raises(ValueError, match="^n_intervals:"):
        fesd.Ocp(model, t_final=1.0, n_intervals=0)
    with pytest.raises(ValueError, match="^t_final:"):
        fesd.Ocp(model, t_final=-1.0, n_intervals=2)
    with pytest.raises(ValueError, match="^method:"):
        fesd.Ocp(model, t_final=1.0, n_intervals=2, method="shooting")
    with pytest.raises(ValueError, match="^n_elemets: unknown option"):
        fesd.Ocp(model, t_final=1.0, n_intervals=2, n_elemets=3)
    ocp = fesd.Ocp(model, t_final=1.0, n_intervals=2)
    with pytest.raises(ValueError, match="^lb: expected 1 entries"):
        ocp.bounded([-1, -2], u, 1)
    with pytest.raises(ValueError, match="^lb: exceeds ub"):
        ocp.bounded(2, u, 1)
    ghost = ca.SX.sym("ghost")
    with pytest.raises(ValueError, match="^at_tf: depends on"):
        ocp.at_tf(ghost)
    with pytest.raises(ValueError, match="^integral: depends on"):
        ocp.integral(ghost**2)
    with pytest.raises(ValueError, match="^cost: call minimize"):
        ocp.solve()
    with pytest.raises(ValueError, match="^constraint: expected"):
        ocp.subject_to("x <= 1")
    with pytest.raises(ValueError, match="^t_final:"):
        fesd.FreeTime(guess=1.0, lb=2.0, ub=3.0)


def test_comparison_constraints_are_parsed() -> None:
    model, x, u = _simple_model()
    ocp = fesd.Ocp(model, t_final=1.0, n_intervals=4)
    ocp.minimize(ocp.integral(u**2))
    ocp.subject_to(ocp.at_t0(x) == 0.5)
    ocp.subject_to(u <= 3)
    ocp.subject_to(-3 <= u)
    ocp.subject_to(ocp.at_tf(x) >= 1.5)
    result = ocp.solve()
    assert result.success, result.message
    assert result.x[-1][0] >= 1.5 - 1e-8
    assert np.all(np.abs(result.u) <= 3 + 1e-8)


def test_infeasible_problem_fails_without_hanging() -> None:
    model, x, u = _simple_model()
    ocp = fesd.Ocp(model, t_final=1.0, n_intervals=2)
    ocp.minimize(ocp.integral(u**2))
    ocp.subject_to(ocp.at_t0(x) == 0.0)
    ocp.subject_to(ocp.bounded(-1, u, 1))
    ocp.subject_to(ocp.at_tf(x) == 100.0)  # |xdot| <= 2: unreachable
    result = ocp.solve(max_iter=200, max_cpu_time=20.0)
    assert result.status == "failed"
    assert not result.success
    assert result.message
