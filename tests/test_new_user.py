"""What a new user hits first: undefined model expressions, option combinations
that cannot work, silent defaults, plot formats and CLI usage messages.

Each test fails on the behaviour before the fix (a traceback, a silent
default, a misleading message or PNG bytes in a .pdf) and checks the
message the user now gets.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

import fesd
from fesd.cli import main
from fesd.discretization.options import LOBATTO_IIIC_LIMITATION
from fesd.gallery import ocp_examples
from fesd.model import FiniteCheck
from fesd.plot import plot_simulation
from fesd.rk import tableau
from fesd.systems import crossing, spiral

# -- 1. model expressions that are not finite where they are evaluated ----------


def _x() -> ca.SX:
    return ca.SX.sym("x")


def test_nonfinite_switching_function_is_a_failed_status_naming_it() -> None:
    x = _x()
    model = fesd.FilippovModel(x, c=x + np.nan, fields=[1.0, 3.0])
    result = fesd.simulate(model, [-1.0], 1.0, 10)
    assert result.status == "failed"
    assert result.message.startswith("step 0 (t = 0): c = (x+nan) is nan at x = [-1]")
    assert result.t.tolist() == [0.0]  # no step was taken


def test_field_undefined_outside_its_region_is_a_failed_status_naming_it() -> None:
    # sqrt(x) + 1 acts only where x > 0, but Stewart's F theta evaluates it at
    # x0 = -1 too (with weight 0, and 0 * nan is nan).
    x = _x()
    model = fesd.FilippovModel(x, c=x, fields=[ca.sqrt(x) + 1, 3.0])
    result = fesd.simulate(model, [-1.0], 1.0, 10)
    assert result.status == "failed"
    assert result.message.startswith("step 0 (t = 0): fields[0] = (sqrt(x)+1) is nan at x = [-1]")
    assert "also outside its region" in result.message


def test_field_undefined_after_a_crossing_names_the_state_the_solver_tried() -> None:
    # x' = -(sqrt(x) + 1) for x > 0, -1 for x < 0, from x = 1: finite at every
    # step start until the crossing (x = 0 at t = 2 - 2 ln 2 = 0.614), whose
    # stages lie in x < 0, where the first field is nan.
    x = _x()
    model = fesd.FilippovModel(x, c=x, fields=[-(ca.sqrt(x) + 1), -1.0])
    result = fesd.simulate(model, [1.0], 2.0, 10)
    assert result.status == "failed"
    assert result.message.startswith("step 3 (t = 0.6): ")
    assert "at a stage state the solver tried, fields[0] = (-(sqrt(x)+1)) is nan at x = [-" in (
        result.message
    )
    # The steps before the crossing are kept.
    assert len(result.t) == 3 * 2 + 1 and result.x[-1, 0] > 0


@pytest.mark.parametrize(
    ("make_c", "make_fields", "name"),
    [
        (lambda x: x + np.nan, lambda x: [1.0, 3.0], "c = (x+nan)"),
        (lambda x: x, lambda x: [ca.sqrt(x) + 1, 3.0], "fields[0] = (sqrt(x)+1)"),
    ],
    ids=["c", "field"],
)
def test_ocp_with_undefined_expression_is_a_failed_status_naming_it(
    make_c, make_fields, name: str
) -> None:
    x = _x()
    model = fesd.FilippovModel(x, c=make_c(x), fields=make_fields(x))
    ocp = fesd.Ocp(model, t_final=2.0, n_intervals=1, n_elements=5)
    ocp.minimize(ocp.integral(x**2))
    ocp.subject_to(ocp.bounded(-6, ocp.at_t0(x), 0))
    result = ocp.solve(x_guess=[-1.0])
    assert result.status == "failed"
    assert result.message.startswith(f"initial guess at t = 0: {name} is nan at x = [-1]")


def test_finite_check_names_subsystem_entries() -> None:
    x = ca.SX.sym("x", 2)
    model = fesd.FilippovModel(
        x,
        subsystems=[(x[0], [[1.0, 0.0], [-1.0, 0.0]]), (x[1], [[0.0, 1.0], [0.0, ca.log(x[0])]])],
    )
    check = FiniteCheck(model)
    assert check(np.array([2.0, 1.0]), np.zeros(0), np.zeros(0)) is None
    message = check(np.array([-2.0, 1.0]), np.zeros(0), np.zeros(0))
    assert message.startswith("subsystems[1].fields[1][1] = log(x_0) is nan at x = [-2, 1]")
    # log(0) = -inf: not finite, but no NaN (what a diverging iterate's overflow gives).
    zero = np.array([0.0, 1.0])
    assert "is -inf" in check(zero, np.zeros(0), np.zeros(0))
    assert check(zero, np.zeros(0), np.zeros(0), nan_only=True) is None


# -- 2. FESD with one element per interval ----------------------------------------


def test_fesd_with_one_element_is_rejected_with_the_reason() -> None:
    with pytest.raises(ValueError, match=r"^n_elements: FESD needs at least 2 .* got 1; .*sum h"):
        fesd.DiscretizationOptions(n_elements=1)
    bench = crossing()
    with pytest.raises(ValueError, match=r"^n_elements:"):
        fesd.simulate(bench.model, bench.x0, bench.t_final, 10, n_elements=1)
    with pytest.raises(ValueError, match=r"^n_elements:"):
        fesd.Ocp(bench.model, t_final=1.0, n_intervals=2, n_elements=1)


def test_one_element_stays_available_to_standard_time_stepping() -> None:
    bench = crossing()
    result = fesd.simulate(bench.model, bench.x0, bench.t_final, 10, n_elements=1, fesd=False)
    assert result.success, result.message
    # Radau IIA(2), h = 0.1, x(0.3) = -0.1 exact. In [0.3, 0.4] the first stage
    # lands on x = 0 (5/12 v1 - 1/12 v2 = 1 with v2 = 1 outside: v1 = 2.6), so
    # x(0.4) = -0.1 + 0.1 (3/4 2.6 + 1/4) = 0.12 instead of 1/15, and the
    # constant field keeps the error 0.12 - 1/15 = 4/75 to the end.
    assert abs(result.x_final[0] - bench.x_final[0] - 4 / 75) <= 1e-12
    ocp = fesd.Ocp(bench.model, t_final=1.0, n_intervals=2, n_elements=1, method="time_stepping")
    assert ocp.discretization.n_elements == 1 and not ocp.discretization.fesd


# -- 3. Lobatto IIIC with 3 stages on the spiral ----------------------------------


@pytest.mark.parametrize(("n_s", "outward"), [(2, True), (3, False), (4, False)])
def test_lobatto_iiic_first_stage_displacement_at_the_spiral_switch(
    n_s: int, outward: bool
) -> None:
    # After the switch at (1, 0) the solution follows x' = A2 x outward. The
    # first stage of the next element, at c = 0, is x_n + h sum_j a_1j v_j
    # with the exact stage slopes v_j = A2 x(c_j h): for 3 and 4 stages it
    # points back into the circle (the region just left), which is why FESD's
    # cross complementarity is infeasible there; for 2 stages it points out.
    w = 2 * math.pi
    A2 = np.array([[1.0, -w], [w, 1.0]])
    h = math.pi / 2 / 30 / 2
    tab = tableau("lobatto_iiic", n_s)
    v = [A2 @ expm(A2 * c * h) @ np.array([1.0, 0.0]) for c in tab.c]
    radial = h * sum(a * vj for a, vj in zip(tab.A[0], v, strict=True))[0]
    assert bool(radial > 0) is outward


def test_lobatto_iiic_failure_names_the_limitation() -> None:
    bench = spiral()
    result = fesd.simulate(
        bench.model, bench.x0, bench.t_final, 30, scheme="lobatto_iiic", n_stages=3
    )
    assert result.status == "failed"
    # The step that contains the switch at t = 1.
    assert result.message.startswith("step 19 (t = 0.994838): ")
    assert LOBATTO_IIIC_LIMITATION in result.message
    assert "lobatto_iiic" in fesd.DiscretizationOptions.__doc__


# -- 4. simulate a model with controls without u -------------------------------------


def test_controls_without_u_are_rejected() -> None:
    x, u = _x(), ca.SX.sym("u")
    model = fesd.FilippovModel(x, u=u, c=x, fields=[u - 1, u + 1])
    with pytest.raises(ValueError, match=r"^u: the model has 1 control\(s\) \['u'\]"):
        fesd.simulate(model, [-1.0], 1.0, 4)
    assert fesd.simulate(model, [-1.0], 1.0, 4, u=[2.0]).success


# -- 6. options that a run would not honour ---------------------------------------


@pytest.mark.parametrize(("scheme", "n_s"), [("rk4", 3), ("heun", 4), ("explicit_euler", 2)])
def test_explicit_scheme_rejects_another_stage_count(scheme: str, n_s: int) -> None:
    with pytest.raises(ValueError, match=rf"^n_stages: {scheme} has a fixed number of stages"):
        fesd.DiscretizationOptions(scheme=scheme, n_stages=n_s)
    bench = crossing()
    with pytest.raises(ValueError, match=r"^n_stages:"):
        fesd.simulate(bench.model, bench.x0, 1.0, 4, scheme=scheme, n_stages=n_s)


def test_explicit_scheme_without_n_stages_uses_its_own_count() -> None:
    assert fesd.DiscretizationOptions(scheme="rk4").tableau.n_stages == 4
    assert fesd.DiscretizationOptions(scheme="rk4", n_stages=4).tableau.n_stages == 4
    assert fesd.DiscretizationOptions().tableau.n_stages == 2
    # The examples' default n_stages (3) gives way to the scheme's own.
    ocp = ocp_examples.stewart_anitescu_ocp(scheme="heun", n_elements=4)
    assert ocp.discretization.tableau.n_stages == 2


def test_cli_rejects_n_stages_a_fixed_scheme_cannot_run(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--scheme", "rk4", "--n-stages", "3"]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("error: n_stages: rk4 has a fixed number of stages (4)")
    assert captured.out == ""


def test_cli_fixed_scheme_ignores_the_default_n_stages(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--scheme", "rk4"]) == 0
    assert "rk4, 4 stages" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("option", "value"), [("--cross-comp", "fe_fe"), ("--step-equilibration", "none")]
)
def test_cli_rejects_fesd_options_with_standard(
    option: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["simulate", "crossing", "--standard", option, value]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(f"error: {option}: ")
    assert "--standard" in captured.err
    assert captured.out == ""


@pytest.fixture(scope="module")
def crossing_result():
    bench = crossing()
    return bench, fesd.simulate(bench.model, bench.x0, bench.t_final, 10)


@pytest.mark.parametrize(("suffix", "magic"), [("pdf", b"%PDF-"), ("svg", b"<?xml"), ("png", None)])
def test_plot_saves_in_the_format_of_the_extension(
    tmp_path: Path, crossing_result, suffix: str, magic: bytes | None
) -> None:
    bench, res = crossing_result
    path = tmp_path / f"out.{suffix}"
    plot_simulation(res, exact=bench.exact, path=path)
    data = path.read_bytes()
    assert data.startswith(magic or b"\x89PNG\r\n\x1a\n")
    if suffix == "svg":
        assert b"<svg" in data[:1000]


def test_plot_rejects_an_unknown_format_before_drawing(tmp_path: Path, crossing_result) -> None:
    _, res = crossing_result
    path = tmp_path / "out.nope"
    with pytest.raises(ValueError, match=r"^path: Matplotlib cannot save '\.nope' files.*\.pdf"):
        plot_simulation(res, path=path)
    assert not path.exists()


def test_cli_plot_honours_the_extension(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "crossing.pdf"
    assert main(["simulate", "crossing", "--plot", str(path)]) == 0
    assert path.read_bytes().startswith(b"%PDF-")


# -- 7. usage errors of a subcommand ----------------------------------------------


@pytest.mark.parametrize(
    ("argv", "command"),
    [
        (["simulate", "crossing", "--bogus"], "simulate"),
        (["simulate", "--bogus", "crossing"], "simulate"),
        (["ocp", "sliding-mode", "--bogus"], "ocp"),
    ],
)
def test_unknown_argument_shows_the_subcommand_usage(
    argv: list[str], command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: fesd {command} [-h]")
    assert err.rstrip().endswith(f"fesd {command}: error: unrecognized arguments: --bogus")


def test_unknown_top_level_argument_keeps_the_top_level_usage(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["--bogus", "simulate", "crossing"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: fesd [-h]")
    assert "unrecognized arguments: --bogus" in err
