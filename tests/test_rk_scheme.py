"""``scheme=`` takes a `ButcherTableau` as well as a name."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

import fesd
from fesd.discretization import DiscretizationOptions
from fesd.gallery import ocp_examples
from fesd.rk import ButcherTableau, radau_iia, tableau
from fesd.systems import crossing, spiral


def _copy(tab: ButcherTableau) -> ButcherTableau:
    """The same coefficients in a new object (not the cached one)."""
    return ButcherTableau(
        name="mine", A=tab.A.copy(), b=tab.b.copy(), c=tab.c.copy(), order=tab.order
    )


#: Radau IIA with two stages, typed in from [HW2] Table IV.5.5.
RADAU_2 = ButcherTableau(
    name="radau_iia_by_hand",
    A=[[5 / 12, -1 / 12], [3 / 4, 1 / 4]],
    b=[3 / 4, 1 / 4],
    c=[1 / 3, 1.0],
    order=3,
)

_G = 1.0 - 1.0 / math.sqrt(2.0)
#: Alexander's two-stage SDIRK (order 2, L-stable, stiffly accurate, c_2 = 1): no
#: scheme of `fesd.rk.SCHEMES`, and not a collocation method.
SDIRK_2 = ButcherTableau(
    name="sdirk2", A=[[_G, 0.0], [1.0 - _G, _G]], b=[1.0 - _G, _G], c=[_G, 1.0], order=2
)


def test_a_copy_of_a_named_tableau_gives_bit_identical_results() -> None:
    bench = crossing()
    kw = {"t_final": bench.t_final, "n_steps": 6, "n_stages": 3}
    named = fesd.simulate(bench.model, bench.x0, scheme="radau_iia", **kw)
    kw.pop("n_stages")
    mine = fesd.simulate(bench.model, bench.x0, scheme=_copy(radau_iia(3)), **kw)
    assert named.status == mine.status == "solved"
    # A Simulator takes it the same way (and runs the same steps).
    again = fesd.Simulator(bench.model, scheme=_copy(radau_iia(3)), **kw).run(bench.x0)
    for name in ("t", "x", "h", "x_stages", "theta", "lam", "mu", "switch_times"):
        np.testing.assert_array_equal(getattr(mine, name), getattr(named, name), err_msg=name)
        np.testing.assert_array_equal(getattr(again, name), getattr(named, name), err_msg=name)


def test_a_copy_of_a_named_tableau_in_an_ocp_is_bit_identical() -> None:
    def solve(**kw):
        # The Stewart-Anitescu OCP (xdot = 2 - sign(x) on [0, 2]).
        ocp = ocp_examples.stewart_anitescu_ocp(n_elements=10, **kw)
        return ocp.solve(x_guess=[-1.0])

    named = solve(scheme="gauss_legendre", n_stages=2)
    mine = solve(scheme=_copy(tableau("gauss_legendre", 2)))
    assert named.success and mine.success
    np.testing.assert_array_equal(mine.x, named.x)
    np.testing.assert_array_equal(mine.theta, named.theta)
    assert mine.cost == named.cost
    # The result carries the tableau it was computed with (saved with it).
    assert mine.tableau is not None and mine.tableau.name == "mine"
    back = fesd.OcpResult.from_dict(mine.to_dict())
    assert back.tableau is not None and back.tableau.name == "mine"
    np.testing.assert_array_equal(back.tableau.A, mine.tableau.A)


def test_radau_typed_in_by_hand_matches_the_named_scheme() -> None:
    # The computed and the typed-in coefficients agree to a few ulps, so the
    # solutions agree to the solver's tolerances (1e-9) and both hit the exact
    # switch of the spiral's radius at t = 1.
    bench = spiral()
    kw = {"t_final": bench.t_final, "n_steps": 8, "n_elements": 2}
    np.testing.assert_allclose(RADAU_2.A, radau_iia(2).A, rtol=0, atol=1e-15)
    by_hand = fesd.simulate(bench.model, bench.x0, scheme=RADAU_2, **kw)
    named = fesd.simulate(bench.model, bench.x0, scheme="radau_iia", n_stages=2, **kw)
    assert by_hand.status == named.status == "solved"
    np.testing.assert_allclose(by_hand.x, named.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(by_hand.switch_times, named.switch_times, rtol=0, atol=1e-9)


def test_a_custom_tableau_converges_at_its_order() -> None:
    # SDIRK2 has order 2: halving the step divides the spiral's final error and
    # that of its switch time (exactly 1) by about 4 (measured 3.9 to 4.0; 3.4 to
    # 4.6 allows for the constant's drift). A scheme used wrongly (another
    # tableau, c ignored) would not be second order with this error constant.
    bench = spiral()
    errors, switch_errors = [], []
    for n_steps in (32, 64):
        res = fesd.simulate(
            bench.model, bench.x0, bench.t_final, n_steps, scheme=SDIRK_2, n_elements=2
        )
        assert res.status == "solved", res.message
        errors.append(float(np.linalg.norm(res.x_final - bench.x_final)))
        switch_errors.append(float(np.max(np.abs(res.switch_times - bench.switch_times))))
    assert 3.4 < errors[0] / errors[1] < 4.6, errors
    assert 3.4 < switch_errors[0] / switch_errors[1] < 4.6, switch_errors
    assert errors[1] < 0.02 and switch_errors[1] < 1e-3


def test_scheme_object_options() -> None:
    opts = DiscretizationOptions(scheme=SDIRK_2)
    assert opts.tableau is SDIRK_2 and opts.n_stages is None
    assert not opts.uses_right_boundary_point  # stiffly accurate
    assert DiscretizationOptions(scheme=SDIRK_2, n_stages=2).tableau is SDIRK_2
    # Options with a tableau travel to batch workers.
    assert pickle.loads(pickle.dumps(opts)).tableau.name == "sdirk2"


def test_scheme_object_errors() -> None:
    with pytest.raises(
        ValueError, match=r"^scheme: expected one of .* or a fesd.rk.ButcherTableau"
    ):
        DiscretizationOptions(scheme=3)
    with pytest.raises(ValueError, match=r"^scheme: expected one of"):
        DiscretizationOptions(scheme="radau")
    shifted = ButcherTableau(name="bad_c", A=RADAU_2.A, b=RADAU_2.b, c=[0.5, 1.0], order=3)
    with pytest.raises(ValueError, match=r"^scheme: tableau 'bad_c' is inconsistent: c must"):
        DiscretizationOptions(scheme=shifted)
    heavy = ButcherTableau(name="bad_b", A=RADAU_2.A, b=[1.0, 0.25], c=RADAU_2.c, order=3)
    with pytest.raises(ValueError, match=r"^scheme: tableau 'bad_b' is inconsistent: the weights"):
        fesd.simulate(crossing().model, [-1.0], 1.0, 2, scheme=heavy)
    with pytest.raises(ValueError, match=r"^n_stages: the tableau 'sdirk2' given as scheme has 2"):
        DiscretizationOptions(scheme=SDIRK_2, n_stages=3)
    # Shapes are the tableau's own check.
    with pytest.raises(ValueError, match=r"^A must have shape \(2, 2\)"):
        ButcherTableau(name="bad_A", A=[[1.0]], b=[0.5, 0.5], c=[0.0, 1.0], order=1)
