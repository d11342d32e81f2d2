"""The lecture's experiments (fast variants): their conclusions hold with our numbers.

Every reference is exact or independent of fesd's discretisation: the
closed-form Stewart–Anitescu value function and its derivative, the exact
spiral solution, the closed form of the order-loss example, a NumPy
midpoint integration of the smoothed ODE, and the event-driven reference
integrator for optimal controls.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fesd.cli import main
from fesd.gallery import lecture
from fesd.gallery.ocp_examples import stewart_anitescu_value


@pytest.fixture(scope="module")
def time_stepping(tmp_path_factory):
    out = tmp_path_factory.mktemp("lecture")
    return lecture.time_stepping_value(out, steps=(0.1,), n_points=41)


def test_time_stepping_value_has_spurious_minima(time_stepping):
    (row,) = time_stepping.numbers["rows"]
    # The exact V is convex on [-2, -1] (one minimum at x0* = -1.4276).
    assert lecture.count_local_minima(time_stepping.numbers["exact"]) == 1
    assert row["h"] == 0.1 and row["local_minima"] >= 3
    assert time_stepping.figure.is_file()


def test_smoothing_tends_to_nonsmooth_time_stepping(time_stepping):
    # The smoothed midpoint rule (NumPy, no complementarity) with sigma << h
    # gives fesd's complementarity time stepping: the lecture's "h >> sigma".
    x0s = time_stepping.numbers["x0"]
    V_ts = time_stepping.numbers["values"][0.1]
    assert np.max(np.abs(lecture.smoothed_value(x0s, 0.1, 1e-9) - V_ts)) < 1e-6
    # With sigma >> h the smoothed problem has a single minimum.
    assert lecture.count_local_minima(lecture.smoothed_value(x0s, 0.1, 0.5)) == 1


def test_fesd_value_function_and_derivative_are_exact():
    # 20 points on [-2, -1], none where the switch time -x0/3 is a step boundary.
    x0s = np.linspace(-2.0, -1.0, 20)
    V, dV = lecture.value_function(
        x0s, 0.1, fesd=True, scheme="gauss_legendre", n_stages=2, derivative=True
    )
    exact = np.array([stewart_anitescu_value(x) for x in x0s])
    d_exact = np.array([lecture.stewart_anitescu_dvalue(x) for x in x0s])
    assert np.max(np.abs(V - exact)) < 1e-6
    assert lecture.count_local_minima(V) == 1
    assert np.max(np.abs(dV - d_exact)) < 1e-4
    # Time stepping's derivative of its own map is wrong by O(1).
    _, dV_ts = lecture.value_function(
        x0s, 0.1, fesd=False, scheme="gauss_legendre", n_stages=2, derivative=True
    )
    assert np.max(np.abs(dV_ts - d_exact)) > 0.5


def test_stewart_anitescu_dvalue_is_the_derivative():
    for x0 in (-1.9, -1.4, -1.1):
        fd = (stewart_anitescu_value(x0 + 1e-6) - stewart_anitescu_value(x0 - 1e-6)) / 2e-6
        assert abs(lecture.stewart_anitescu_dvalue(x0) - fd) < 1e-8


def test_order_loss(tmp_path):
    res = lecture.order_loss(tmp_path)
    rows, t_s = res.numbers["rows"], res.numbers["switch_time"]
    assert 0.3 < t_s < 0.4  # inside the fourth step of 0.1
    ts, fe = rows["time stepping"], rows["FESD"]
    # Both exact (a parabola) before the switch; only FESD keeps Radau IIA's order after it.
    assert ts["error_before_switch"] < 1e-12 and fe["error_before_switch"] < 1e-12
    assert ts["error_T"] > 1e-3
    assert fe["error_T"] < 1e-6
    assert abs(fe["switch_times"][0] - t_s) < 1e-9
    assert res.figure.is_file()


def test_multipliers_through_the_command_line(tmp_path, capsys):
    assert main(["lecture", "multipliers", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "multipliers.png").is_file()
    assert "FESD, boundary t = 0.333333333333" in out
    assert "time:" in out


def test_multipliers_cross_complementarity(tmp_path):
    res = lecture.multipliers(None)
    rows = res.numbers["rows"]
    i1 = res.numbers["regions"][r"$R_1$: $x < 0$"]
    # FESD: both multipliers vanish on the switch boundary, which is at t = 1/3.
    fe = rows["FESD"]
    assert abs(fe["boundary"] - 1.0 / 3.0) < 1e-12
    assert max(abs(v) for v in fe["lam_at_boundary"]) < 1e-12
    # Time stepping: inside the switching element R1 has a positive weight at
    # one stage and a positive multiplier at another.
    ts = rows["time stepping"]
    assert max(th[i1] for th in ts["theta_stages"]) > 0.1
    assert max(lam[i1] for lam in ts["lam_stages"]) > 0.1
    assert res.figure is None


def test_step_equilibration_equidistant_between_switches():
    res = lecture.step_equilibration(None, n_elements=3, n_stages=2)
    rows = res.numbers["rows"]

    def steps_across(row):
        # (eta, h before, h after) at every interior boundary of a control interval.
        t, h = np.array(row["t"]), np.array(row["h_over_hbar"])
        k = np.searchsorted(t, row["eta_times"])
        assert np.allclose(t[k], row["eta_times"], atol=1e-12)
        return np.array(row["eta"]), h[k - 1], h[k]

    eta, before, after = steps_across(rows["exact"])
    no_switch = eta > 1e-8
    # eta vanishes at the switches on interior boundaries; where it is positive,
    # exact step equilibration makes the neighbouring steps equal.
    assert np.count_nonzero(~no_switch) >= 1
    assert np.max(np.abs(before - after)[no_switch]) < 1e-8
    eta, before, after = steps_across(rows["none"])
    assert np.max(np.abs(before - after)[eta > 1e-8]) > 1e-2
    # Both place the switches, so both controls are accurate (reference integrator).
    assert rows["exact"]["terminal_error"] < 1e-6 and rows["none"]["terminal_error"] < 1e-6


def test_fitted_order():
    h = np.array([0.1, 0.05, 0.025, 0.0125])
    assert abs(lecture.fitted_order(h, 3.0 * h**4) - 4.0) < 1e-12
    # Failures (NaN) and values at the rounding floor are left out; fewer than 3 left: NaN.
    with_failure = np.concatenate([3.0 * h[:3] ** 4, [math.nan]])
    assert abs(lecture.fitted_order(h, with_failure) - 4.0) < 1e-12
    assert math.isnan(lecture.fitted_order(h, [1e-3, 1e-5, 1e-14, 1e-15]))


def test_ocp_benchmark_fesd_wins_at_equal_cpu(tmp_path):
    res = lecture.ocp_benchmark(tmp_path, stages=(2, 3), elements=(2,))
    best = res.numbers["best"]
    assert all(r["status"] == "solved" for r in res.numbers["rows"])
    assert best["time_stepping"] >= 1000 * best["fesd"], best
    assert res.figure.is_file()


def test_unknown_experiment():
    with pytest.raises(ValueError, match="name: unknown experiment 'nope'"):
        lecture.run("nope")
    assert main(["lecture", "nope"]) == 2
