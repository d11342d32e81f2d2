"""FESD simulation against exact solutions (fesd-method.md §8), with every reformulation."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import fesd
from fesd.gallery.lecture import order_sweep
from fesd.systems import crossing, sliding, spiral


def _first_switch(result: fesd.SimResult) -> float:
    assert result.switch_times.size >= 1, "no switch detected"
    return float(result.switch_times[0])


@pytest.mark.parametrize("predict", [True, False], ids=["predicted", "homotopy"])
@pytest.mark.parametrize("make", [crossing, sliding], ids=["crossing", "sliding"])
def test_one_dimensional_switch_exact(make, predict: bool, reformulation: str) -> None:
    bench = make()
    result = fesd.simulate(
        bench.model,
        bench.x0,
        bench.t_final,
        10,
        scheme="radau_iia",
        n_stages=2,
        n_elements=2,
        predict_active_set=predict,
        reformulation=reformulation,
    )
    assert result.success, result.message
    # The fields are constant, so every RK method is exact on each side of
    # the switch; FESD puts the switch on an element boundary. What is left
    # is the solver tolerance (comp_tol 1e-9, Newton 1e-12): 1e-8 is the
    # issue's bound with margin for both paths.
    assert abs(_first_switch(result) - 1 / 3) <= 1e-8
    assert np.max(np.abs(result.x[-1] - bench.x_final)) <= 1e-8
    assert result.switch_times.size == 1
    if not predict:
        assert result.nlp_solves >= 1  # the homotopy path itself was exercised


def test_sliding_mode_weights(reformulation: str) -> None:
    bench = sliding()
    result = fesd.simulate(bench.model, bench.x0, bench.t_final, 10, reformulation=reformulation)
    sliding_elements = result.t[:-1] > 1 / 3 + 1e-9
    # Filippov's convex combination on x = 0: theta = (3/4 for -1, 1/4 for 3).
    assert sliding_elements.sum() >= 10
    weights = result.theta[sliding_elements].reshape(-1, 2)
    np.testing.assert_allclose(weights, np.tile([0.75, 0.25], (len(weights), 1)), atol=1e-10)


def test_spiral_accuracy_and_switch(reformulation: str) -> None:
    bench = spiral()
    result = fesd.simulate(
        bench.model,
        bench.x0,
        bench.t_final,
        30,
        scheme="radau_iia",
        n_stages=3,
        n_elements=2,
        reformulation=reformulation,
    )
    assert result.success, result.message
    assert np.max(np.abs(result.x[-1] - bench.x_final)) <= 1e-5
    assert abs(_first_switch(result) - 1.0) <= 1e-6
    assert result.switch_times.size == 1


def test_spiral_with_gauss_legendre_right_boundary_point(reformulation: str) -> None:
    bench = spiral()
    result = fesd.simulate(
        bench.model,
        bench.x0,
        bench.t_final,
        30,
        scheme="gauss_legendre",
        n_stages=3,
        reformulation=reformulation,
    )
    assert result.success, result.message
    # Gauss–Legendre n_s = 3 has order 6; at h = pi/120 the error is ~3e-8
    # (measured), the bound leaves a factor 30.
    assert np.max(np.abs(result.x[-1] - bench.x_final)) <= 1e-6
    assert abs(_first_switch(result) - 1.0) <= 1e-8


def _observed_order(
    n_stages: int,
    use_fesd: bool,
    steps: list[int],
    scheme: str = "radau_iia",
    reformulation: str = "stewart",
) -> float:
    # The spiral sweep of the integration-order experiment of fesd lecture.
    sweep = order_sweep(scheme, n_stages, use_fesd, steps, reformulation=reformulation)
    assert not sweep["messages"], sweep["messages"]
    return sweep["order"]


STEPS = [16, 24, 32, 48, 64]


@pytest.mark.parametrize("n_stages", [2, 3])
def test_fesd_recovers_full_order(n_stages: int, reformulation: str) -> None:
    # Least-squares slope over five step sizes; 0.5 absorbs the error
    # constant's dependence on where the switch falls inside a step.
    order = _observed_order(n_stages, True, STEPS, reformulation=reformulation)
    assert abs(order - (2 * n_stages - 1)) <= 0.5


def test_fesd_gauss_legendre_order(reformulation: str) -> None:
    # Order 2 n_s = 4 with the right-boundary-point treatment [FESD (33)].
    order = _observed_order(2, True, STEPS, "gauss_legendre", reformulation)
    assert abs(order - 4) <= 0.5


@pytest.mark.parametrize("n_stages", [2, 3])
def test_standard_time_stepping_is_first_order_at_best(n_stages: int, reformulation: str) -> None:
    assert _observed_order(n_stages, False, STEPS, reformulation=reformulation) <= 1.5


@pytest.mark.parametrize(
    "options",
    [
        {"cross_comp": "fe_fe"},
        {"cross_comp": "stage_fe"},
        {"cross_comp": "fe_stage"},
        {"step_equilibration": "heuristic_mean"},
        {"step_equilibration": "heuristic_diff"},
        {"step_equilibration": "l2_relaxed"},
        {"step_equilibration": "l2_relaxed_scaled"},
        {"scheme": "lobatto_iiia", "n_stages": 3},
        {"scheme": "gauss_legendre", "n_stages": 2},
        {"predict_active_set": False},
        {"predict_active_set": False, "cross_comp": "fe_fe"},
    ],
)
def test_variants_agree_on_the_spiral(options: dict, reformulation: str) -> None:
    bench = spiral()
    options = {"n_stages": 3, "reformulation": reformulation, **options}
    result = fesd.simulate(bench.model, bench.x0, bench.t_final, 30, **options)
    assert result.success, result.message
    # Every variant is an FESD method of order >= 4 here; the order-4 ones
    # (Gauss–Legendre 2, Lobatto IIIA 3) reach ~1e-4 at h = pi/120.
    assert np.max(np.abs(result.x[-1] - bench.x_final)) <= 3e-4
    assert abs(_first_switch(result) - 1.0) <= 1e-4


def test_two_subsystems_sum_form(reformulation: str) -> None:
    # xdot_i = -sign(x_i) + 0.5: each component reaches 0 and slides there.
    x = ca.SX.sym("x", 2)
    e1, e2 = ca.DM([1, 0]), ca.DM([0, 1])
    model = fesd.FilippovModel(
        x,
        subsystems=[(x[0], [-e1, e1]), (x[1], [-e2, e2])],
        f0=ca.DM([0.5, 0.5]),
    )
    result = fesd.simulate(model, [1.0, -0.5], 3.0, 12, reformulation=reformulation)
    assert result.success, result.message
    # x1 hits 0 at t = 1 / 0.5 = 2, x2 at t = 0.5 / 1.5 = 1/3.
    np.testing.assert_allclose(np.sort(result.switch_times), [1 / 3, 2.0], atol=1e-9)
    np.testing.assert_allclose(result.x[-1], [0.0, 0.0], atol=1e-9)


def test_controls_and_parameters_enter_the_model(reformulation: str) -> None:
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p")
    model = fesd.FilippovModel(x, c=x - p, fields=[u, 2 * u], u=u, p=p)
    # xdot = 2u below p, u above: from 0 with u = 1, p = 0.5 -> switch at 0.25.
    result = fesd.simulate(model, [0.0], 1.0, 8, u=[1.0], p=[0.5], reformulation=reformulation)
    assert result.success, result.message
    assert abs(_first_switch(result) - 0.25) <= 1e-9
    assert abs(result.x[-1][0] - (0.5 + 0.75)) <= 1e-9


def test_result_fields_are_consistent() -> None:
    bench = crossing()
    result = fesd.simulate(bench.model, bench.x0, bench.t_final, 5, n_stages=2, n_elements=3)
    n_el = 15
    assert result.t.shape == (n_el + 1,)
    assert result.x.shape == (n_el + 1, 1)
    assert result.h.shape == (n_el,)
    assert result.theta.shape == (n_el, 2, 2)
    assert result.lam.shape == (n_el, 2, 2)
    assert result.mu.shape == (n_el, 2, 1)
    assert len(result.step_stats) == 5
    np.testing.assert_allclose(np.diff(result.t), result.h)
    assert abs(result.t[-1] - 1.0) <= 1e-12
    assert "switch times" in result.summary()


# -- bad input -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"x0": [1.0, 2.0]}, "x0"),
        ({"x0": [math.nan]}, "x0"),
        ({"t_final": 0.0}, "t_final"),
        ({"t_final": math.inf}, "t_final"),
        ({"n_steps": 0}, "n_steps"),
        ({"n_steps": 2.5}, "n_steps"),
        ({"scheme": "euler"}, "scheme"),
        ({"n_stages": 0}, "n_stages"),
        ({"cross_comp": "all"}, "cross_comp"),
        ({"step_equilibration": "exactly"}, "step_equilibration"),
        ({"gamma_h": 2.0}, "gamma_h"),
        ({"comp_tol": -1.0}, "comp_tol"),
        ({"kappa": 1.5}, "kappa"),
        ({"n_elemnts": 3}, "n_elemnts"),
        ({"time_limit": 0.0}, "time_limit"),
        ({"total_time_limit": -1.0}, "total_time_limit"),
    ],
)
def test_bad_input_names_the_argument(kwargs: dict, name: str) -> None:
    bench = crossing()
    args = {"x0": bench.x0, "t_final": 1.0, "n_steps": 2}
    args.update({k: v for k, v in kwargs.items() if k in args})
    options = {k: v for k, v in kwargs.items() if k not in args}
    with pytest.raises(ValueError, match=rf"^{name}:"):
        fesd.simulate(bench.model, args["x0"], args["t_final"], args["n_steps"], **options)


def test_unknown_option_lists_valid_ones() -> None:
    bench = crossing()
    with pytest.raises(ValueError, match="valid options are"):
        fesd.simulate(bench.model, bench.x0, 1.0, 2, tolerance=1e-3)


def test_failed_step_is_reported_not_hidden() -> None:
    # Standard time stepping, prediction off, and one IPOPT iteration per NLP:
    # the switch step cannot be solved.
    bench = crossing()
    result = fesd.simulate(
        bench.model,
        bench.x0,
        1.0,
        10,
        fesd=False,
        predict_active_set=False,
        max_iter=1,
    )
    assert result.status == "failed"
    assert not result.success
    assert "step 0" in result.message
    assert not result.step_stats[-1].success


def test_time_limit_stops_the_simulation() -> None:
    bench = spiral()
    result = fesd.simulate(bench.model, bench.x0, bench.t_final, 30, total_time_limit=1e-9)
    assert result.status == "time_limit"
    assert "time limit" in result.message


def test_options_objects_are_not_shared_between_problems() -> None:
    bench = crossing()
    a = fesd.DiscretizationOptions(n_stages=3)
    r1 = fesd.simulate(bench.model, bench.x0, 1.0, 4, discretization=a)
    r2 = fesd.simulate(bench.model, bench.x0, 1.0, 4, discretization=a, n_stages=1)
    assert a.n_stages == 3  # overrides made a copy
    assert r1.theta.shape[1] == 3 and r2.theta.shape[1] == 1
    with pytest.raises(AttributeError):
        a.n_stages = 2  # type: ignore[misc]
