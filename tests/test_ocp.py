"""Optimal control with FESD against analytic optima and the independent reference integrator."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import fesd
from fesd.gallery import ocp_examples
from fesd.reference import ReferenceSolution, reference_solution
from fesd.reformulation import REFORMULATIONS

# -- Stewart & Anitescu tutorial OCP (fesd-method.md §8) -------------------------

X0_STAR = (9 - math.sqrt(417)) / 8
V_STAR = 1385 / 288 - 139 * math.sqrt(417) / 864


def _stewart_anitescu(method: str, reformulation: str = "stewart") -> fesd.Ocp:
    # The problem as the package defines it (1 interval x 25 elements, Gauss-Legendre n_s = 2).
    if method == "smoothing":
        return ocp_examples.stewart_anitescu_ocp(method)
    return ocp_examples.stewart_anitescu_ocp(method, reformulation=reformulation)


GUESSES = np.linspace(-2.0, -0.8, 7)


def test_stewart_anitescu_fesd_finds_the_optimum_from_every_guess(reformulation: str) -> None:
    ocp = _stewart_anitescu("fesd", reformulation)
    for guess in GUESSES:
        result = ocp.solve(x_guess=[guess])
        assert result.success, result.message
        # The trajectory is piecewise linear and FESD puts the switch on an
        # element boundary, so the discretisation is exact: what is left is
        # the NLP tolerance. 1e-6 is the bound.
        assert abs(result.x0[0] - X0_STAR) <= 1e-6, guess
        assert abs(result.cost - V_STAR) <= 1e-6, guess
        assert result.comp_residual <= 1e-9


def test_given_ipopt_options_keep_the_tuned_barrier_settings() -> None:
    # One added IPOPT option must not discard the OCP's barrier tuning:
    # the same NLP iterates, so the same iteration counts and optimum.
    ocp = _stewart_anitescu("fesd")
    tuned = ocp.solve(x_guess=[-1.0])
    added = ocp.solve(x_guess=[-1.0], ipopt_options={"print_frequency_iter": 1})
    assert added.success, added.message
    assert [s.iterations for s in added.nlp_stats] == [s.iterations for s in tuned.nlp_stats]
    assert added.cost == tuned.cost
    # An explicit HomotopyOptions is taken as it is (IPOPT's own defaults).
    plain = ocp.solve(x_guess=[-1.0], solver=fesd.mpcc.HomotopyOptions())
    assert [s.iterations for s in plain.nlp_stats] != [s.iterations for s in tuned.nlp_stats]
    # default_solver() is what a solve without solver= runs (the benchmarks print it).
    default = ocp.solve(x_guess=[-1.0], solver=fesd.optimal_control.default_solver())
    assert [s.iterations for s in default.nlp_stats] == [s.iterations for s in tuned.nlp_stats]
    assert default.cost == tuned.cost


def test_stewart_anitescu_time_stepping_has_artificial_minima(reformulation: str) -> None:
    ocp = _stewart_anitescu("time_stepping", reformulation)
    ends = [ocp.solve(x_guess=[g]).x0[0] for g in GUESSES]
    # The lecture's point: fixed-step time stepping stops away from x0*.
    assert max(abs(e - X0_STAR) for e in ends) > 1e-2


def test_stewart_anitescu_smoothing_runs() -> None:
    result = _stewart_anitescu("smoothing").solve(x_guess=[-1.0])
    assert result.success, result.message
    assert result.comp_residual == 0.0  # no complementarity left
    assert -6 <= result.x0[0] <= 0


# -- the lecture's sliding-mode OCP ----------------------------------------------

# The problem as the package defines it; the referee below is independent of it.
Q_TARGET, X0 = ocp_examples.Q_TARGET, ocp_examples.X0


def _sliding_mode_ocp(method: str, reformulation: str) -> tuple[fesd.Ocp, fesd.FilippovModel]:
    # The default grid: 6 control intervals x 2 elements, Radau IIA n_s = 3.
    ocp = ocp_examples.sliding_mode_ocp(method, reformulation=reformulation)
    return ocp, ocp.model


def _reference_terminal_error(model: fesd.FilippovModel, u: np.ndarray) -> float:
    # Independent referee: the event-driven reference integrator (DOP853 at
    # rtol = atol = 1e-13, exact event location), never fesd's own simulation.
    sol = reference_solution(model, X0, 4.0, u=u)
    return float(np.max(np.abs(sol.x_final[:2] - Q_TARGET)))


@pytest.fixture(scope="module", params=sorted(REFORMULATIONS))
def sliding_mode_solutions(request: pytest.FixtureRequest) -> dict:
    out = {}
    for method in ("fesd", "time_stepping"):
        ocp, model = _sliding_mode_ocp(method, request.param)
        result = ocp.solve()
        out[method] = (result, _reference_terminal_error(model, result.u))
    return out


def test_sliding_mode_optimum_is_the_same_with_both_reformulations() -> None:
    costs = {}
    for name in sorted(REFORMULATIONS):
        ocp, model = _sliding_mode_ocp("fesd", name)
        result = ocp.solve()
        assert result.success and result.polished, result.message
        # The same bound for both, from the independent reference integrator.
        assert _reference_terminal_error(model, result.u) <= 1e-8
        costs[name] = result.cost
    # The two DCS have the same solutions on this grid (one switching
    # function per subsystem: alpha = theta_1, lambda_p - lambda_n = c); what
    # can differ is the NLP tolerance (1e-9 and below). The bound.
    assert abs(costs["heaviside"] - costs["stewart"]) <= 1e-5


def test_sliding_mode_fesd_controls_reach_the_target(sliding_mode_solutions) -> None:
    result, error = sliding_mode_solutions["fesd"]
    assert result.success, result.message
    assert result.comp_residual <= 1e-9
    # Referee changed from fesd's fine-grid simulation (which allowed 1e-5)
    # to the reference integrator: measured 6.7e-16, so 1e-8 leaves room for
    # the NLP tolerance (comp_tol 1e-9) without hiding a wrong sliding mode.
    assert error <= 1e-8
    # The optimal trajectory slides on both surfaces at times.
    assert result.switch_times.size >= 2


def test_sliding_mode_time_stepping_is_far_worse(sliding_mode_solutions) -> None:
    _, fesd_error = sliding_mode_solutions["fesd"]
    ts_result, ts_error = sliding_mode_solutions["time_stepping"]
    assert ts_result.success, ts_result.message
    assert ts_error >= 100 * fesd_error


# -- the flagship comparison (fesd.gallery.ocp_examples), judged by the reference -----------


@pytest.fixture(scope="module")
def flagship_rows() -> dict:
    # The default grid: 6 control intervals x 2 elements, Radau IIA n_s = 3.
    return {r["method"]: r for r in ocp_examples.compare_sliding_mode()}


def test_flagship_terminal_errors_come_from_the_reference(flagship_rows) -> None:
    fesd_row, ts_row = flagship_rows["fesd"], flagship_rows["time_stepping"]
    assert fesd_row["options"] == ocp_examples.SLIDING_MODE_DEFAULTS
    for row in (fesd_row, ts_row):
        assert row["status"] == "solved", row["message"]
        assert isinstance(row["reference"], ReferenceSolution)
        # The column is the reference's terminal error, recomputed here from
        # scratch with fesd.reference (not through ocp_examples).
        sol = reference_solution(ocp_examples.sliding_mode_model(), X0, 4.0, u=row["result"].u)
        assert row["terminal_error"] == float(np.max(np.abs(sol.x_final[:2] - Q_TARGET)))
    # Measured: FESD 6.7e-16 (the grid integrates this trajectory exactly;
    # what is left is the NLP tolerance), time stepping 1.6e-3.
    assert fesd_row["terminal_error"] <= 1e-8
    assert ts_row["terminal_error"] > 1e-4


def test_flagship_fesd_switch_times_match_the_reference_events(flagship_rows) -> None:
    row = flagship_rows["fesd"]
    # Slide on c2, then c1, leave c2, leave c1: four events, and FESD's
    # switches land on them (measured 3.9e-13); time stepping's are off the
    # reference's by up to 0.3 (grid points instead of event times).
    events = row["reference"].event_times()
    assert events.size == 4
    np.testing.assert_allclose(row["switch_times"], events, rtol=0, atol=1e-8)
    ts = flagship_rows["time_stepping"]
    assert np.max(np.abs(ts["switch_times"] - ts["reference"].event_times())) > 1e-2


def test_flagship_table_names_the_reference(flagship_rows) -> None:
    text = ocp_examples.format_table(list(flagship_rows.values()))
    assert ocp_examples.ERROR_COLUMN in text
    assert "independent reference integrator fesd.reference" in text
    assert "not to fesd's own simulation" in text
    assert "By the reference" in text


def test_reference_resimulate_checks_the_controls() -> None:
    model = ocp_examples.sliding_mode_model()
    with pytest.raises(ValueError, match=r"^u: expected shape \(N, 2\)"):
        ocp_examples.reference_resimulate(model, X0, 4.0, [0.0, 0.0])
    sol = ocp_examples.reference_resimulate(model, X0, 4.0, np.zeros((3, 2)))
    assert isinstance(sol, ReferenceSolution)
    assert ocp_examples.terminal_error(sol) == float(
        np.max(np.abs(sol.x_final[:2] - ocp_examples.Q_TARGET))
    )


def test_failed_reference_marks_the_row_failed(monkeypatch: pytest.MonkeyPatch) -> None:
    def failing(*args, **kwargs):
        raise RuntimeError("a switching event was missed")

    monkeypatch.setattr(ocp_examples, "reference_resimulate", failing)
    (row,) = ocp_examples.compare_sliding_mode(("time_stepping",))
    assert row["status"] == "failed"
    assert row["message"] == "reference integration failed: a switching event was missed"
    assert math.isnan(row["terminal_error"])
    assert row["reference"] is None
    assert "-" in ocp_examples.format_table([row])


# -- time-optimal control with a state-dependent switch ---------------------------


def _gain_switch_ocp(reformulation: str = "stewart") -> tuple[fesd.Ocp, ca.SX, ca.SX]:
    """x1' = x2, x2' = k(x2) u with k = 1 below speed 1 and 2 above, |u| <= 1, minimal T
    from rest to x1 = 2.5."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    model = fesd.FilippovModel(
        x, u=u, c=x[1] - 1, fields=[ca.vertcat(x[1], 2 * u), ca.vertcat(x[1], u)]
    )
    ocp = fesd.Ocp(
        model,
        t_final=fesd.FreeTime(guess=3.0, lb=0.5, ub=10.0),
        n_intervals=4,
        reformulation=reformulation,
    )
    ocp.minimize(ocp.T)
    ocp.subject_to(ocp.at_t0(x) == [0.0, 0.0])
    ocp.subject_to(ocp.bounded(-1, u, 1))
    ocp.subject_to(ocp.at_tf(x[0]) == 2.5)
    return ocp, x, u


def test_time_optimal_double_integrator_with_gain_switch(reformulation: str) -> None:
    # x1' = x2, x2' = k(x2) u with k = 1 below speed 1 and 2 above, |u| <= 1,
    # from rest to x1 = 2.5. Optimal: u = 1 throughout; speed 1 is reached at
    # t = 1 (x1 = 0.5), then x1 = 0.5 + s + s^2 = 2.5 at s = 1: T* = 2.
    ocp, x, u = _gain_switch_ocp(reformulation)
    result = ocp.solve(u_guess=[0.5])
    assert result.success, result.message
    # Piecewise-quadratic exact solution, integrated exactly by Radau IIA on
    # elements that start and end at the switch: only solver tolerance remains.
    assert abs(result.t_final - 2.0) <= 1e-6
    assert abs(result.switch_times[0] - 1.0) <= 1e-6
    np.testing.assert_allclose(result.u, 1.0, atol=1e-6)


# -- a start on a switching surface --------------------------------------------------

# A block with Coulomb friction: q' = v, v' = u - mu sign(v) (unit mass), from rest, so
# the initial state lies on the switching surface c = v = 0.
BLOCK_T, BLOCK_N, BLOCK_Q = 2.0, 20, 1.0


def _block_ocp(reformulation: str | None, mu: float, x0=(0.0, 0.0), **kwargs) -> fesd.Ocp:
    q, v, u = ca.SX.sym("q"), ca.SX.sym("v"), ca.SX.sym("u")
    x = ca.vertcat(q, v)
    fields = [ca.vertcat(v, u - mu), ca.vertcat(v, u + mu)]
    model = fesd.FilippovModel(x, u=u, c=v, fields=fields, name="block")
    ocp = fesd.Ocp(
        model, t_final=BLOCK_T, n_intervals=BLOCK_N, reformulation=reformulation, **kwargs
    )
    ocp.minimize(ocp.integral(u**2))
    ocp.subject_to(ocp.at_t0(x) == list(x0))
    ocp.subject_to(ocp.bounded(-5, u, 5))
    ocp.subject_to(ocp.at_tf(q) == BLOCK_Q)
    return ocp


def _block_discrete_optimum(mu: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact discrete optimum (controls, speeds at the interval ends), by hand.

    If the block moves (v > 0) on all of (0, T], the discrete problem is a QP:
    with u_k constant on [t_k, t_k + h], q'' = u_k - mu is a quadratic polynomial,
    which Radau IIA (order 3 and more) integrates exactly on any element grid, and
    so is the quadrature of u^2. So q(T) = sum_k (u_k - mu) h w_k with
    w_k = T - t_k - h/2, and min h sum u_k^2 subject to q(T) = Q has
    u_k = w_k (Q + mu T^2 / 2) / (h sum w_k^2) (sum h w_k = T^2 / 2). The caller
    checks the premise v > 0 on the speeds it returns.
    """
    h = BLOCK_T / BLOCK_N
    w = BLOCK_T - (np.arange(BLOCK_N) + 0.5) * h
    u = w * (BLOCK_Q + mu * BLOCK_T**2 / 2) / (h * np.sum(w**2))
    return u, np.cumsum(h * (u - mu))


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_a_start_on_a_switching_surface_keeps_every_element(reformulation: str, mu: float) -> None:
    # From rest the block starts on its switching surface. With mu = 0.5 the relaxed
    # first element kept weight on the far side (it lowers the friction) and was read
    # as a sliding mode, which only a zero length satisfies: Stewart's branch NLP
    # collapsed it (h = 5.6e-11, the first interval had one element) and its controls
    # were 1.8e-4 off. With the start's multipliers as unknowns (all zero on the
    # surface, bounds active on top of the equations fixing x0) IPOPT's multipliers
    # reached 1e9 and its scaled stopping test passed controls 2.8e-6 off (mu = 0.2,
    # Heaviside).
    u_exact, v_ends = _block_discrete_optimum(mu)
    assert v_ends.min() > 0.05  # the premise of the closed form: the block never stops
    result = _block_ocp(reformulation, mu).solve()
    assert result.success, result.message
    # The issue asks for no element shorter than 1e-9 of nominal, but that is h's own
    # lower bound (MIN_STEP_FRACTION), where a collapsed element sits. Stronger and
    # exact: nothing switches on (0, T], so step equilibration makes every element
    # nominal (the branch NLP's h are equal to rounding).
    np.testing.assert_allclose(result.h, BLOCK_T / result.h.size, rtol=1e-12)
    assert result.switch_times.size == 0
    # The branch NLP is solved to 1e-10; the controls are within 3e-10 of the QP's.
    np.testing.assert_allclose(result.u[:, 0], u_exact, rtol=0, atol=1e-8)
    np.testing.assert_allclose(result.cost, BLOCK_T / BLOCK_N * np.sum(u_exact**2), rtol=1e-12)


def test_a_re_solve_onto_a_switching_surface_takes_the_start_from_the_given_x0(
    reformulation: str,
) -> None:
    # Written moving back (v = -0.5, off the surface), re-solved from rest: the first
    # element's left multipliers must be those of the given x0 (on the surface), not
    # of the written one, or the first element sees the wrong active set at t = 0.
    mu = 0.5
    u_exact, _ = _block_discrete_optimum(mu)
    ocp = _block_ocp(reformulation, mu, x0=(0.0, -0.5))
    written = ocp.solve()
    assert written.success, written.message
    result = ocp.solve(x0=[0.0, 0.0])
    assert result.success, result.message
    np.testing.assert_allclose(result.x[0], [0.0, 0.0], rtol=0, atol=1e-15)  # x0 = x0_value
    # As in the test above: every element nominal, the branch NLP's 1e-10 against
    # the closed form (from the written x0's multipliers a Stewart element sat at
    # h's lower bound, the controls 1.4e-5 off).
    np.testing.assert_allclose(result.h, BLOCK_T / result.h.size, rtol=1e-12)
    np.testing.assert_allclose(result.u[:, 0], u_exact, rtol=0, atol=1e-8)


def test_a_smoothing_re_solve_keeps_the_given_x0_at_every_sigma() -> None:
    # The smoothing method solves once per sigma; each of those NLPs must start from
    # the x0 given to solve, not from the one the problem was written with.
    ocp = _block_ocp(None, 0.5, x0=(0.0, 0.5), method="smoothing")
    moved = ocp.solve(x0=[0.0, 0.0])
    written = _block_ocp(None, 0.5, method="smoothing").solve()
    assert moved.success and written.success, (moved.message, written.message)
    np.testing.assert_allclose(moved.x[0], [0.0, 0.0], rtol=0, atol=1e-15)  # x0 = x0_value
    # The same NLPs from the same guess: IPOPT's tolerance 1e-8 is the margin.
    assert abs(moved.cost - written.cost) <= 1e-8
    np.testing.assert_allclose(moved.u, written.u, atol=1e-6)


# -- re-solves: another initial state, warm starts ---------------------------------

# The MPC grid of examples/sliding_mode_mpc.py: 6 intervals x 3 elements, Radau IIA n_s = 2.
MPC_GRID = {"n_intervals": 6, "n_elements": 3, "scheme": "radau_iia", "n_stages": 2}
# A state the plant reaches one interval into the horizon (first control of the
# optimum applied for T / 6), rounded: any nearby state would do.
X1 = (1.3952607, 0.3346437, -0.0974033, -0.1376616)


def _sliding_mode_from(x0) -> fesd.Ocp:
    """The sliding-mode OCP on the MPC grid, its initial state written as ``x0``."""
    model = ocp_examples.sliding_mode_model()
    x, u = model.x, model.u
    ocp = fesd.Ocp(model, t_final=4.0, **MPC_GRID)
    ocp.minimize(ocp.integral(ca.sumsqr(u) + ca.sumsqr(x[2:])))
    ocp.subject_to(ocp.at_t0(x) == list(x0))
    ocp.subject_to(ocp.bounded(-2, x[2:], 2))
    ocp.subject_to(ocp.bounded(-10, u, 10))
    ocp.subject_to(ocp.at_tf(x[:2]) == Q_TARGET)
    return ocp


@pytest.fixture(scope="module")
def mpc_solutions() -> dict:
    ocp = _sliding_mode_from(X0)
    first = ocp.solve()
    transcription = ocp.transcribe()
    moved = ocp.solve(x0=X1)
    return {
        "ocp": ocp,
        "first": first,
        "moved": moved,
        "same_build": ocp.transcribe() is transcription,
    }


def test_a_new_initial_state_is_solved_without_a_new_build(mpc_solutions) -> None:
    moved = mpc_solutions["moved"]
    assert mpc_solutions["same_build"]
    assert moved.success, moved.message
    np.testing.assert_array_equal(moved.x[0], X1)
    # The same problem written with x(0) = X1 from the start: the same optimum (both
    # are IPOPT solutions of the same branch NLP to 1e-10; 1e-7 leaves the margin
    # of the different homotopy paths).
    written = _sliding_mode_from(X1).solve()
    assert written.success, written.message
    assert abs(moved.cost - written.cost) <= 1e-7
    np.testing.assert_allclose(moved.u, written.u, atol=1e-6)
    # Judged by the reference integrator from X1: the target is reached.
    sol = reference_solution(mpc_solutions["ocp"].model, X1, 4.0, u=moved.u)
    assert np.max(np.abs(sol.x_final[:2] - Q_TARGET)) <= 1e-8


def test_warm_start_from_a_solution_returns_it(mpc_solutions) -> None:
    first = mpc_solutions["first"]
    again = mpc_solutions["ocp"].solve(warm_start=first)
    assert again.success, again.message
    assert abs(again.cost - first.cost) <= 1e-8
    np.testing.assert_allclose(again.u, first.u, atol=1e-6)


def test_shifted_warm_start_solves_the_receding_horizon(mpc_solutions) -> None:
    ocp, first = mpc_solutions["ocp"], mpc_solutions["first"]
    shifted = ocp.transcribe().shifted(np.asarray(first.w), 1)
    blocks = ocp.transcribe().interval_blocks
    # Interval k takes interval k + 1's values, the last repeats the last.
    np.testing.assert_array_equal(shifted[blocks[0]], np.asarray(first.w)[blocks[1]])
    np.testing.assert_array_equal(shifted[blocks[-1]], np.asarray(first.w)[blocks[-1]])
    warm = ocp.solve(x0=X1, warm_start=first, shift=1)
    assert warm.success, warm.message
    sol = reference_solution(ocp.model, X1, 4.0, u=warm.u)
    assert np.max(np.abs(sol.x_final[:2] - Q_TARGET)) <= 1e-8
    # A local optimum as good as the cold re-solve's (another branch may be lower).
    assert warm.cost <= mpc_solutions["moved"].cost + 1e-7


def test_bad_re_solve_input_names_the_argument(mpc_solutions) -> None:
    ocp, first = mpc_solutions["ocp"], mpc_solutions["first"]
    with pytest.raises(ValueError, match="^x0: expected 4 entries"):
        ocp.solve(x0=[1.0, 2.0])
    with pytest.raises(ValueError, match="^warm_start: expected an OcpResult"):
        ocp.solve(warm_start=np.zeros(3))
    with pytest.raises(ValueError, match="^shift: expected fewer than n_intervals = 6"):
        ocp.solve(warm_start=first, shift=6)
    with pytest.raises(ValueError, match="^shift: only with warm_start"):
        ocp.solve(shift=1)
    model, x, u = _simple_model()
    free = fesd.Ocp(model, t_final=1.0, n_intervals=2)
    free.minimize(free.integral(u**2))
    free.subject_to(free.at_tf(x) == 0.5)
    with pytest.raises(ValueError, match="^x0: the problem has no constraint at_t0"):
        free.solve(x0=[0.0])
    small = fesd.Ocp(model, t_final=1.0, n_intervals=2)
    small.minimize(small.integral(u**2))
    small.subject_to(small.at_t0(x) == 0.5)
    with pytest.raises(ValueError, match="^warm_start: expected an OcpResult of this problem"):
        small.solve(warm_start=first)


# -- costs: an algebra of terms ------------------------------------------------------

# The block from rest, its friction mu a model parameter: 10 intervals of 0.2 on [0, 2].
COST_T, COST_N, COST_MU = 2.0, 10, 0.2


def _block_with_parameter(u_bound: float | None = 5.0):
    q, v, u, mu = ca.SX.sym("q"), ca.SX.sym("v"), ca.SX.sym("u"), ca.SX.sym("mu")
    x = ca.vertcat(q, v)
    model = fesd.FilippovModel(
        x, u=u, p=mu, c=v, fields=[ca.vertcat(v, u - mu), ca.vertcat(v, u + mu)], name="block"
    )
    ocp = fesd.Ocp(model, t_final=COST_T, n_intervals=COST_N)
    ocp.subject_to(ocp.at_t0(x) == [0.0, 0.0])
    if u_bound is not None:
        ocp.subject_to(ocp.bounded(-u_bound, u, u_bound))
    ocp.set_parameters([COST_MU])
    return ocp, q, v, u, mu


# Costs a * int u^2 - b * q(T) + c, each written another way: (a, b, c, cost).
COSTS = {
    "negation": (1.0, 1.0, 0.0, lambda o, q, v, u, mu: -o.at_tf(q) + o.integral(u**2)),
    "quotient, difference": (
        0.5,
        1.0,
        0.0,
        lambda o, q, v, u, mu: o.integral(u**2) / 2 - o.at_tf(q),
    ),
    "times T and a NumPy number": (
        2.0,
        3.0,
        0.0,
        lambda o, q, v, u, mu: o.T * o.integral(u**2) - np.float64(3) * o.at_tf(q),
    ),
    "times and over a parameter": (
        COST_MU,
        1.0,
        0.0,
        lambda o, q, v, u, mu: (o.integral(u**2) - o.at_tf(q) / mu) * mu,
    ),
    "at_t0 and numbers": (
        1.0,
        1.0,
        3.0,
        lambda o, q, v, u, mu: 2 * o.at_t0(v + 1) - (o.at_tf(q) - o.integral(u**2)) + 1,
    ),
}


@pytest.mark.parametrize("form", sorted(COSTS))
def test_costs_combine_like_numbers(form: str) -> None:
    a, b, c, cost = COSTS[form]
    ocp, q, v, u, mu = _block_with_parameter()
    ocp.minimize(cost(ocp, q, v, u, mu))
    result = ocp.solve()
    assert result.success, result.message
    # The exact discrete optimum, by hand: while the block moves (v > 0), Radau IIA
    # and the quadrature are exact (see _block_discrete_optimum), q(T) =
    # sum_k (u_k - mu) h w_k with w_k = T - t_k - h/2, so the cost is
    # a h sum u_k^2 - b q(T) + c and its minimiser u_k = b w_k / (2 a).
    h = COST_T / COST_N
    w = COST_T - (np.arange(COST_N) + 0.5) * h
    u_exact = b * w / (2 * a)
    assert np.cumsum(h * (u_exact - COST_MU)).min() > 0.1  # the premise: it never stops
    q_T = np.sum((u_exact - COST_MU) * h * w)
    # The branch NLP is solved to 1e-10: the controls agree to 1e-8.
    np.testing.assert_allclose(result.u[:, 0], u_exact, rtol=0, atol=1e-8)
    assert abs(result.x[-1, 0] - q_T) <= 1e-8
    assert abs(result.cost - (a * h * np.sum(u_exact**2) - b * q_T + c)) <= 1e-8


def test_a_raw_expression_in_a_cost_is_refused_naming_the_wrappers() -> None:
    # minimize(u**2) was taken as a terminal term: "solved", meaningless controls.
    ocp, q, v, u, mu = _block_with_parameter()
    with pytest.raises(ValueError, match=r"^minimize: sq\(u\) is in the states or controls") as err:
        ocp.minimize(u**2)
    for wrapper in ("ocp.integral(sq(u))", "ocp.at_tf(sq(u))", "ocp.at_t0(sq(u))"):
        assert wrapper in str(err.value)
    with pytest.raises(ValueError, match=r"^minimize: q is in the states or controls"):
        ocp.minimize(ocp.integral(u**2) + q)
    # Parameters, T and numbers are no trouble outside a term.
    ocp.minimize(ocp.integral(u**2) + mu * ocp.T + 1)


def test_bad_cost_terms_are_refused_up_front_naming_them() -> None:
    ocp, q, v, u, mu = _block_with_parameter()
    x = ca.vertcat(q, v)
    # A vector integral failed at solve time inside CasADi (input size mismatch).
    with pytest.raises(ValueError, match=r"^cost: integral\(\[q, v\]\) has 2 entries"):
        ocp.integral(x)
    with pytest.raises(ValueError, match=r"^cost: at_tf\(\[q, v\]\) has 2 entries"):
        ocp.minimize(2 * ocp.at_tf(x))
    # A foreign symbol gave CasADi's "variables [y] are free".
    y = ca.SX.sym("y")
    with pytest.raises(ValueError, match=r"^minimize: y depends on \['y'\], which are not"):
        ocp.minimize(ocp.integral(u**2) + y)
    with pytest.raises(ValueError, match=r"^integral: depends on \['y'\]"):
        ocp.integral(y * u)
    with pytest.raises(ValueError, match="^cost: expected integral"):
        ocp.minimize("u**2")
    # A sum of terms compared with a value is not a constraint.
    with pytest.raises(ValueError, match=r"^constraint: .* is a cost expression"):
        ocp.subject_to(ocp.at_tf(q) - ocp.at_t0(q) == 1)


def test_boundary_constraint_messages_name_what_was_written() -> None:
    # at_t0(x) == [0, 0, 0] for two states said "lb: expected 2 entries".
    ocp, q, v, u, mu = _block_with_parameter()
    x = ca.vertcat(q, v)
    with pytest.raises(
        ValueError, match=r"^at_t0\(\[q, v\]\) == value: expected 2 entries, got 3$"
    ):
        ocp.at_t0(x) == [0, 0, 0]  # noqa: B015 - the comparison raises
    with pytest.raises(ValueError, match=r"^at_tf\(q\) <= value: expected 1 entries, got 2$"):
        ocp.at_tf(q) <= [1, 2]  # noqa: B015
    with pytest.raises(ValueError, match=r"^at_tf\(v\) >= value: expected numbers"):
        ocp.at_tf(v) >= "fast"  # noqa: B015


def test_an_ocp_of_a_model_with_parameters_needs_them() -> None:
    # The parameters were silently 0, as in simulation.
    ocp, q, v, u, mu = _block_with_parameter()
    fresh = fesd.Ocp(ocp.model, t_final=COST_T, n_intervals=COST_N)
    fresh.minimize(fresh.integral(u**2))
    with pytest.raises(ValueError, match=r"^p: the model has 1 parameter\(s\) \['mu'\]; call "):
        fresh.solve()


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


def _failed_block(*constraints) -> fesd.OcpResult:
    ocp, q, v, u, mu = _block_with_parameter()
    ocp.minimize(ocp.integral(u**2))
    for make in constraints:
        ocp.subject_to(make(ocp, q, v))
    return ocp.solve()


def _first_failure(result: fesd.OcpResult) -> str:
    # Where the homotopy failed: its first NLP here (the retries relax it further).
    first = result.nlp_stats[0]
    assert not first.success
    return f"IPOPT returned {first.status} at sigma = {first.sigma:.3g} (the first NLP); "


def test_contradicting_initial_conditions_are_named() -> None:
    # Said only "Infeasible_Problem_Detected at sigma = 1e+06" (a sigma of the retries).
    result = _failed_block(lambda o, q, v: o.at_t0(q) == 1.0)  # and at_t0(x) == [0, 0]
    assert result.status == "failed"
    assert result.message.startswith(_first_failure(result))
    assert result.nlp_stats[0].sigma == fesd.optimal_control.default_solver().sigma_0
    # Both equalities on q(0), each violated by the distance of the returned q(0).
    q0 = result.x[0, 0]
    assert 1e-3 < q0 < 1 - 1e-3
    assert f"at_t0 #1 entry 0 (q == 0) by {abs(q0):.2g}" in result.message
    assert f"at_t0 #2 (q == 1) by {abs(q0 - 1):.2g}" in result.message


def test_a_path_bound_against_a_terminal_equality_is_named() -> None:
    # |v| <= 1 from rest cannot reach q(2) = 5 (q(2) <= 2).
    result = _failed_block(lambda o, q, v: o.bounded(-1, v, 1), lambda o, q, v: o.at_tf(q) == 5.0)
    assert result.status == "failed"
    assert result.message.startswith(_first_failure(result))
    q_T = result.x[-1, 0]
    assert f"at_tf #1 (q == 5) by {abs(q_T - 5):.2g}" in result.message
    # The bound holds at the returned point, on its bound: named as such.
    assert abs(np.max(np.abs(result.x[:, 1])) - 1) <= 1e-7
    assert "inequalities at a bound there: path bound on v (in [-1, 1])" in result.message


def test_an_unbounded_cost_names_the_variables_that_run_away() -> None:
    ocp, q, v, u, mu = _block_with_parameter(u_bound=None)  # max q(2) is unbounded
    ocp.minimize(-ocp.at_tf(q))
    # A short run: IPOPT's iterates are past 1e8 within 200 iterations.
    result = ocp.solve(max_iter=200, max_retries=0)
    assert result.status == "failed"
    assert "Maximum_Iterations_Exceeded" in result.message
    assert "the iterate runs away (an unbounded problem?): |u| reaches " in result.message
    q_all = np.concatenate([result.x[:, 0], result.x_stages[..., 0].ravel()])
    for name, values in (("u", result.u), ("q", q_all)):
        assert f"|{name}| reaches {np.max(np.abs(values)):.2g}" in result.message


def test_value_evaluates_expressions_on_the_solution_grid(tmp_path) -> None:
    # The time-optimal problem above: free T, two states, one control.
    ocp, x, u = _gain_switch_ocp()
    result = ocp.solve(u_guess=[0.5])
    assert result.success, result.message
    # Independent of the transcription: the arrays of the result, by hand.
    n_fe = result.h.size // result.u.shape[0]
    u_at = result.u[np.minimum(np.arange(result.h.size + 1) // n_fe, result.u.shape[0] - 1), 0]
    np.testing.assert_array_equal(result.value(x[0]), result.x[:, 0])
    np.testing.assert_array_equal(result.value(x), result.x)
    np.testing.assert_allclose(
        result.value(x[1] ** 2 + 3 * u * ocp.T),
        result.x[:, 1] ** 2 + 3 * u_at * result.t_final,
        rtol=1e-15,
        atol=1e-15,
    )
    both = result.value(ca.vertcat(x[1], u))
    assert both.shape == (result.h.size + 1, 2)
    np.testing.assert_array_equal(both[:, 1], u_at)
    with pytest.raises(ValueError, match=r"^expr: depends on \['y'\]"):
        result.value(ca.SX.sym("y"))
    result.save(tmp_path / "r.json")
    with pytest.raises(ValueError, match=r"^expr: this result has no problem symbols"):
        fesd.OcpResult.load(tmp_path / "r.json").value(x[0])
