"""Simulation and optimal control see a reformulation only through `Reformulation`.

The test double `Renamed` is Stewart's reformulation with every block under
another name: if any layer above the reformulation named a block (``theta``,
``lam``, ``mu``) or used a Stewart-only method, it would fail on it. Its
results must be Stewart's to the last bit, since it computes the same
expressions. The smoothing reformulation is a second, genuinely different
reformulation (no algebraic variables, no complementarity). `Minimal` is
Stewart's through the abstract methods only (no `SwitchPrediction`, no
guesses): switch prediction is optional, and a step it would have located
goes to the homotopy.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import fesd
from fesd.reformulation import (
    Reformulation,
    SmoothedReformulation,
    StewartReformulation,
    SwitchOption,
    SwitchPrediction,
    VarSpec,
    predicts_switches,
)
from fesd.systems import crossing, sliding_exit

_NAMES = {"theta": "weights", "lam": "gaps", "mu": "shift"}
_BACK = {v: k for k, v in _NAMES.items()}


def _out(d):
    return {_NAMES[k]: v for k, v in d.items()}


def _in(d):
    return {_BACK[k]: v for k, v in d.items()}


def _specs(specs: tuple[VarSpec, ...]) -> tuple[VarSpec, ...]:
    return tuple(replace(s, name=_NAMES[s.name]) for s in specs)


class _Indicators:
    """What a wrapper of Stewart's (``_inner``) passes on as it is: the indicators
    and exits, which see only sums of the sides, never a block."""

    _inner: StewartReformulation

    def switch_indicator(self, *sums):
        return self._inner.switch_indicator(*sums)

    def exit_indicator(self, *sums):
        return self._inner.exit_indicator(*sums)

    def pure_exits(self, before, after):
        return self._inner.pure_exits(before, after)


class Renamed(_Indicators, Reformulation, SwitchPrediction):
    """Stewart under other block names, through the abstract interface only."""

    name = "renamed"

    def __init__(self, model: fesd.FilippovModel) -> None:
        self.model = model
        self._inner = StewartReformulation(model)

    def stage_layout(self):
        return _specs(self._inner.stage_layout())

    def point_layout(self):
        return _specs(self._inner.point_layout())

    def end_layout(self):
        return _specs(self._inner.end_layout())

    def rhs(self, x, u, p, alg):
        return self._inner.rhs(x, u, p, _in(alg))

    def stage_conditions(self, x, p, alg):
        return self._inner.stage_conditions(x, p, _in(alg))

    def point_conditions(self, x, p, alg):
        return self._inner.point_conditions(x, p, _in(alg))

    def end_conditions(self, alg):
        return self._inner.end_conditions(_in(alg))

    def end_correction(self, x, u, p, alg, side_end):
        return self._inner.end_correction(x, u, p, _in(alg), side_end)

    def stage_side(self, alg):
        return self._inner.stage_side(_in(alg))

    def point_side(self, alg):
        return self._inner.point_side(_in(alg))

    def filippov_multipliers(self, x, p, alg):
        return self._inner.filippov_multipliers(x, p, _in(alg))

    def stage_outputs(self, x, p, alg):
        return self._inner.stage_outputs(x, p, _in(alg))

    def point_values(self, x, p):
        return _out(self._inner.point_values(x, p))

    def stage_guess(self, x, p, active=None, inactive_floor=0.0):
        return _out(self._inner.stage_guess(x, p, active, inactive_floor))

    def switch_guess(self, x, p, sets, active, side_before, inactive_floor):
        return _out(self._inner.switch_guess(x, p, sets, active, side_before, inactive_floor))

    def next_stage_guess(self, x, p, last):
        return _out(self._inner.next_stage_guess(x, p, _in(last)))

    def active_sets(self, side, threshold):
        return self._inner.active_sets(side, threshold)

    def switch_options(self, active, side_min, point_min, tol) -> list[SwitchOption]:
        return self._inner.switch_options(active, side_min, point_min, tol)


class Minimal(_Indicators, Reformulation):
    """Stewart through the abstract methods of `Reformulation` only."""

    name = "minimal"

    def __init__(self, model: fesd.FilippovModel) -> None:
        self.model = model
        self._inner = StewartReformulation(model)

    def stage_layout(self):
        return self._inner.stage_layout()

    def point_layout(self):
        return self._inner.point_layout()

    def rhs(self, x, u, p, alg):
        return self._inner.rhs(x, u, p, alg)

    def stage_conditions(self, x, p, alg):
        return self._inner.stage_conditions(x, p, alg)

    def point_conditions(self, x, p, alg):
        return self._inner.point_conditions(x, p, alg)

    def stage_side(self, alg):
        return self._inner.stage_side(alg)

    def point_side(self, alg):
        return self._inner.point_side(alg)

    def point_values(self, x, p):
        return self._inner.point_values(x, p)

    def filippov_multipliers(self, x, p, alg):
        return self._inner.filippov_multipliers(x, p, alg)


def _same(a, b) -> None:
    for name in ("t", "x", "h", "x_stages", "theta", "lam", "mu"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.active == b.active and a.status == b.status == "solved"


@pytest.mark.parametrize("bench", [crossing(), sliding_exit()], ids=lambda b: b.name)
def test_simulate_with_renamed_blocks_is_stewart(bench) -> None:
    kw = {"t_final": bench.t_final, "n_steps": 10}
    stewart = fesd.simulate(bench.model, bench.x0, **kw)
    renamed = fesd.simulate(bench.model, bench.x0, reformulation=Renamed, **kw)
    _same(stewart, renamed)
    methods = [s.method for s in renamed.step_stats]
    assert methods == [s.method for s in stewart.step_stats]
    # The switch was located by the interface's switch prediction, not a homotopy.
    assert "predicted_switch" in methods


def test_switch_prediction_is_optional() -> None:
    # xdot = 3 for x < 0, 1 for x > 0 from x0 = -1: the switch is at t = 1/3 and
    # x(1) = 2/3 exactly. Piecewise constant fields are integrated exactly by any
    # RK scheme once the switch is on an element boundary, so what is left is the
    # solver's tolerance (IPOPT's and the branch solve's, below 1e-9).
    bench = crossing()
    kw = {"t_final": bench.t_final, "n_steps": 10}
    minimal = fesd.simulate(bench.model, bench.x0, reformulation=Minimal, **kw)
    stewart = fesd.simulate(bench.model, bench.x0, **kw)
    assert minimal.status == "solved", minimal.message
    assert not predicts_switches(Minimal(bench.model))
    assert predicts_switches(StewartReformulation(bench.model))
    # No guesses: the default ones (the blocks' start values) do not solve a
    # carried-over step, and no switch prediction: every step is a homotopy.
    assert {s.method for s in minimal.step_stats} == {"homotopy"}
    assert "predicted_switch" in {s.method for s in stewart.step_stats}
    np.testing.assert_allclose(minimal.switch_times, [1 / 3], atol=1e-9)
    np.testing.assert_allclose(minimal.x_final, [2 / 3], atol=1e-9)
    # Against the exact solution x(t) = -1 + 3 t, then (t - 1/3), on the whole grid.
    exact = np.where(minimal.t < 1 / 3, -1 + 3 * minimal.t, minimal.t - 1 / 3)
    np.testing.assert_allclose(minimal.x[:, 0], exact, atol=1e-9)
    np.testing.assert_allclose(minimal.t, stewart.t, atol=1e-9)


def test_ocp_with_renamed_blocks_is_stewart() -> None:
    x = ca.SX.sym("x")
    model = fesd.FilippovModel(x, c=x, fields=[1.0, 3.0])  # xdot = 2 - sign(x)

    def solve(**kw):
        ocp = fesd.Ocp(model, t_final=2.0, n_intervals=1, n_elements=25, **kw)
        ocp.minimize(ocp.integral(x**2) + ocp.at_tf((x - 5 / 3) ** 2))
        ocp.subject_to(ocp.bounded(-6, ocp.at_t0(x), 0))
        return ocp.solve(x_guess=[-1.0])

    stewart, renamed = solve(), solve(reformulation=Renamed)
    assert stewart.success and renamed.success
    np.testing.assert_array_equal(renamed.x, stewart.x)
    np.testing.assert_array_equal(renamed.theta, stewart.theta)
    assert renamed.cost == stewart.cost and renamed.polished == stewart.polished


def test_simulate_with_the_smoothing_reformulation() -> None:
    # xdot = 3 for x < 0, 1 for x > 0 from x0 = -1: x(1) = 2/3 exactly. The smoothed
    # ODE xdot = 2 - tanh(x / sigma) ends 0.366 sigma above it (the integral of
    # 1/xdot_sigma - 1/xdot over the layer); stepping across the layer with
    # h = 25 sigma adds less than sigma (0.85 sigma in all here). A wrong weight
    # anywhere would be off by O(h) = 5 sigma or more.
    bench = crossing()
    sigma = 1e-3
    result = fesd.simulate(
        bench.model,
        bench.x0,
        1.0,
        200,
        reformulation=functools.partial(SmoothedReformulation, sigma=sigma),
        fesd=False,
        n_elements=1,
    )
    assert result.status == "solved", result.message
    assert abs(result.x_final[0] - 2 / 3) < 1.5 * sigma
    assert result.theta.shape == (200, 2, 2)
    # The weights are the smooth ones: a convex combination, one region at each end.
    np.testing.assert_allclose(result.theta.sum(axis=2), 1.0, atol=1e-12)
    assert result.active[0] == {1} and result.active[-1] == {0}
    assert not result.lam.any() and not result.mu.any()


def test_reformulation_argument_is_checked() -> None:
    bench = crossing()
    with pytest.raises(ValueError, match=r"^reformulation: expected a name in"):
        fesd.simulate(
            bench.model, bench.x0, 1.0, 2, reformulation=StewartReformulation(bench.model)
        )
    other = crossing().model
    with pytest.raises(ValueError, match=r"^reformulation: expected a Reformulation of the model"):
        fesd.simulate(bench.model, bench.x0, 1.0, 2, reformulation=lambda m: Renamed(other))
    with pytest.raises(ValueError, match=r"^reformulation: method 'smoothing'"):
        fesd.Ocp(bench.model, t_final=1.0, n_intervals=2, method="smoothing", reformulation=Renamed)
