"""Tests for :mod:`fesd.cli` (``fesd simulate``).

Each simulation here takes well under a second; the printed numbers are
checked only to the digits the table shows.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from nosbench_data import MISSING, nosbench_problems

import fesd
from fesd import cli
from fesd.cli import SUBCOMMANDS, build_parser, main
from fesd.gallery import ocp_examples
from fesd.simulation import SimulationOptions

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_simulate_crossing_prints_switch_time(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing"]) == 0
    out = capsys.readouterr().out
    assert "0.333333333333" in out
    for block in ("settings", "result", "accuracy"):
        assert block in out
    assert "radau_iia, 2 stages" in out
    assert "|x(T) - x*(T)|" in out


def test_simulate_plot_writes_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "crossing.png"
    assert main(["simulate", "crossing", "--plot", str(path)]) == 0
    data = path.read_bytes()
    assert len(data) > 1000
    assert data.startswith(PNG_MAGIC)
    assert str(path) in capsys.readouterr().out


def test_unknown_system_is_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "no_such_system"]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_invalid_option_value_returns_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--n-stages", "0"]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("error: ")
    assert "n_stages" in captured.err


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--scheme", "nope"], "scheme"),
        (["--cross-comp", "nope"], "cross_comp"),
        (["--step-equilibration", "nope"], "step_equilibration"),
        (["--comp-tol", "-1"], "comp_tol"),
        (["--n-steps", "0"], "n_steps"),
        (["--t-final", "0"], "t_final"),
        (["--plot", "out.nope"], "--plot"),
    ],
)
def test_invalid_values_name_the_option(
    args: list[str], name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["simulate", "crossing", *args]) == 2
    assert name in capsys.readouterr().err


def test_unparsable_number_is_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--n-steps", "many"]) == 2
    assert "--n-steps" in capsys.readouterr().err


def test_standard_time_stepping(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--standard", "--n-steps", "10"]) == 0
    out = capsys.readouterr().out
    assert "standard time stepping" in out
    # Fixed grid h = 1/20: the switch is found only up to the grid.
    assert "switch t*" in out


def test_options_are_passed_through(capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "simulate",
        "sliding",
        "--scheme",
        "gauss_legendre",
        "--n-stages",
        "1",
        "--n-elements",
        "3",
        "--n-steps",
        "5",
        "--t-final",
        "0.5",
        "--comp-tol",
        "1e-8",
        "--cross-comp",
        "fe_fe",
        "--step-equilibration",
        "heuristic_mean",
    ]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)  # one JSON object, nothing else
    assert (out["scheme"], out["n_stages"], out["n_elements"]) == ("gauss_legendre", 1, 3)
    assert (out["cross_comp"], out["step_equilibration"]) == ("fe_fe", "heuristic_mean")
    assert out["comp_tol"] == 1e-8
    assert out["elements"] == 15
    assert out["t_final"] == 0.5


def test_simulate_json_matches_the_tables(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "solved" and out["method"] == "fesd"
    # The exact switch time of the crossing system is 1/3; FESD finds it to rounding.
    (switch,) = out["accuracy"]["switches"]
    assert switch["exact"] == pytest.approx(1.0 / 3.0, abs=1e-15)
    assert switch["error"] <= 1e-12
    assert out["accuracy"]["final_error"] <= 1e-12
    assert main(["simulate", "crossing"]) == 0
    assert f"{out['accuracy']['final_error']:.3e}  (inf-norm)" in capsys.readouterr().out


def test_simulate_with_the_heaviside_reformulation(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--reformulation", "heaviside", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reformulation"] == "heaviside" and out["status"] == "solved"
    # The same exact switch time as with Stewart's reformulation.
    assert out["accuracy"]["switches"][0]["error"] <= 1e-12
    assert main(["simulate", "crossing", "--reformulation", "heaviside"]) == 0
    assert "reformulation   heaviside" in capsys.readouterr().out


def test_unknown_reformulation_is_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--reformulation", "stuart"]) == 2
    assert "--reformulation: invalid choice: 'stuart'" in capsys.readouterr().err


def test_spiral_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "spiral", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["scheme"], out["n_stages"], out["n_steps"]) == ("radau_iia", 3, 30)


def test_switch_after_horizon_is_not_compared(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "crossing", "--t-final", "0.2", "--n-steps", "4"]) == 0
    assert "switch t*" not in capsys.readouterr().out


def test_failed_simulation_returns_1(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def failing(*args, **kwargs):
        return fesd.simulate(*args, simulation=SimulationOptions(total_time_limit=1e-12), **kwargs)

    monkeypatch.setattr(cli, "simulate", failing)
    assert main(["simulate", "crossing"]) == 1
    captured = capsys.readouterr()
    assert "status          time_limit" in captured.out
    assert "time limit" in captured.err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert fesd.__version__ in capsys.readouterr().out


def test_no_command_is_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().err


def test_help_lists_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out


def test_parser_has_one_subparser_per_registry_entry() -> None:
    parser = build_parser()
    args = parser.parse_args(["simulate", "crossing"])
    assert args.command == "simulate"
    assert args._run is SUBCOMMANDS["simulate"].run


def test_python_dash_m() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "fesd", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0
    assert fesd.__version__ in proc.stdout


# -- fesd ocp ---------------------------------------------------------------------
# The printed numbers are checked only where they are robust.


def test_ocp_sliding_mode_compares_methods_and_plots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "sliding_mode.png"
    assert main(["ocp", "sliding-mode", "--plot", str(path)]) == 0
    out = capsys.readouterr().out
    for text in ("FESD ", "time stepping ", "terminal error (reference)", "switch times"):
        assert text in out
    # The legend names the referee (was: fesd's own 30-step re-simulation).
    assert "independent reference integrator fesd.reference" in out
    assert "6 control intervals x 2 elements, radau_iia n_s = 3" in out
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 1000
    assert str(path) in out


def test_ocp_sliding_mode_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "fesd.json"
    assert main(["ocp", "sliding-mode", "--json", "--save", str(path)]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)  # one JSON object: the save note is on stderr
    assert str(path) in captured.err and path.is_file()
    assert out["problem"] == "sliding-mode"
    assert out["options"] == {
        "n_intervals": 6,
        "scheme": "radau_iia",
        "n_stages": 3,
        "n_elements": 2,
        "reformulation": "stewart",
    }
    rows = {r["method"]: r for r in out["rows"]}
    assert rows["fesd"]["status"] == rows["time_stepping"]["status"] == "solved"
    # By the reference integrator (the referee since fesd's own re-simulation
    # was retired, so the FESD bound tightens from 1e-4 to 1e-8; measured
    # 6.7e-16 and 1.6e-3), FESD hits the target, time stepping misses it.
    assert rows["fesd"]["terminal_error"] <= 1e-8 < 1e-4 < rows["time_stepping"]["terminal_error"]


def test_ocp_stewart_anitescu(capsys: pytest.CaptureFixture[str]) -> None:
    # 10 elements: quick, and no element collapses onto the switch (with very
    # few elements and gamma_h = 1 one can, and FESD may stop 1e-4 off x0*).
    assert main(["ocp", "stewart-anitescu", "--n-elements", "10"]) == 0
    out = capsys.readouterr().out
    assert "x0* = -1.42757223208" in out
    for name in ("FESD", "time stepping", "smoothing"):
        assert name in out
    assert main(["ocp", "stewart-anitescu", "--n-elements", "10", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert {r["method"] for r in rows} == {"fesd", "time_stepping", "smoothing"}
    fesd_rows = [r for r in rows if r["method"] == "fesd"]
    # Every one of the 7 guesses reaches x0* (the verdict "FESD: 7/7 reach x0*").
    assert len(fesd_rows) == 7
    assert all(
        r["status"] == "solved" and r["x0_error"] <= ocp_examples.SA_FOUND_TOL for r in fesd_rows
    )


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["sliding-mode", "--n-intervals", "0"], "n_intervals"),
        (["stewart-anitescu", "--n-intervals", "0"], "n_intervals"),
        (["sliding-mode", "--n-elements", "0"], "n_elements"),
        (["sliding-mode", "--scheme", "nope"], "scheme"),
        # --refine is gone (the reference integrator has no grid): still a
        # usage error that names it, for both problems.
        (["sliding-mode", "--refine", "0"], "--refine"),
        (["stewart-anitescu", "--refine", "5"], "--refine"),
        (["sliding-mode", "--plot", "out.nope"], "--plot"),
    ],
)
def test_ocp_invalid_values_return_2(
    args: list[str], name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["ocp", *args]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("error: ")
    assert name in captured.err
    assert captured.out == ""  # rejected before any computation


def test_ocp_refine_is_retired(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ocp", "sliding-mode", "--refine", "40"]) == 2
    err = capsys.readouterr().err
    assert "no longer an option" in err
    assert "fesd.reference" in err


def test_ocp_unknown_problem_is_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ocp", "no-such-problem"]) == 2
    assert "invalid choice" in capsys.readouterr().err


# -- fesd mpcc ------------------------------------------------------------------


def _smallest_nosbench_problem() -> Path:
    d = nosbench_problems()
    if d is None:
        pytest.skip(MISSING)
    files = [p for p in d.iterdir() if p.name.endswith((".json", ".json.gz"))]
    return min(files, key=lambda p: (p.stat().st_size, p.name))


def test_mpcc_default_method_on_the_smallest_dev_problems(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # The six smallest problems of the dev subset through `fesd mpcc` with the
    # default method (active set). The status must be honest on each (solved
    # exactly when the point meets the suite's criterion, exit code to match);
    # they are CLS1D instances 002 (solved by every method) and 003 (by none
    # of those measured), so three must be solved.
    d = nosbench_problems()
    if d is None:
        pytest.skip(MISSING)
    files = sorted(
        (p for p in d.iterdir() if p.name.endswith((".json", ".json.gz"))),
        key=lambda p: (p.stat().st_size, p.name),
    )[:6]
    solved = 0
    for path in files:
        code = main(["mpcc", str(path), "--time-limit", "60", "--json"])
        out = json.loads(capsys.readouterr().out)
        meets = out["constraint_violation"] <= 1e-6 and out["comp_residual"] <= 1e-9
        assert out["method"] == "active_set"
        assert out["solved"] == meets and code == (0 if meets else 1), path.name
        solved += meets
    assert solved >= 3


def test_mpcc_json(capsys: pytest.CaptureFixture[str]) -> None:
    path = _smallest_nosbench_problem()
    args = ["mpcc", str(path), "--method", "scholtes", "--time-limit", "30", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)  # one JSON object, nothing else
    assert out["problem"] == path.name.removesuffix(".gz").removesuffix(".json")
    assert out["method"] == "scholtes"
    assert out["status"] == "solved" and out["solved"] is True
    assert out["comp_residual"] <= 1e-9
    assert out["constraint_violation"] <= 1e-6
    assert isinstance(out["objective"], float)
    assert out["stationarity"] in ("S", "B", "M", "C", "W", "unknown")
    assert isinstance(out["n_biactive"], int)
    assert out["time"] > 0
    assert [ph["name"] for ph in out["phases"]] == ["homotopy"]
    assert out["phases"][0]["nlps"] >= 1


def test_mpcc_tables(capsys: pytest.CaptureFixture[str]) -> None:
    path = _smallest_nosbench_problem()
    assert main(["mpcc", str(path), "--time-limit", "30"]) == 0
    out = capsys.readouterr().out
    for label in ("status", "objective", "comp. residual", "violation", "stationarity"):
        assert label in out
    assert "n_biactive" in out and "phases" in out and "LPECs" in out
    assert "active_set" in out  # the default method


def test_mpcc_not_solved_returns_1(capsys: pytest.CaptureFixture[str]) -> None:
    path = _smallest_nosbench_problem()
    args = ["mpcc", str(path), "--method", "scholtes", "--time-limit", "0.001", "--json"]
    assert main(args) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["solved"] is False
    assert "not solved" in captured.err


def test_mpcc_missing_file_is_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "NOPE_001.json.gz"
    assert main(["mpcc", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(missing) in err


def test_mpcc_unreadable_file_is_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "BAD_001.json"
    bad.write_text("{}")
    assert main(["mpcc", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["--method", "newton"], "invalid choice"),
        (["--time-limit", "soon"], "--time-limit"),
        (["--time-limit", "-1"], "--time-limit"),
    ],
)
def test_mpcc_bad_options_are_usage_errors(
    tmp_path: Path, args: list[str], text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "X_001.json"
    path.write_text("{}")
    assert main(["mpcc", str(path), *args]) == 2
    assert text in capsys.readouterr().err


def test_mpcc_method_choices_come_from_methods() -> None:
    from fesd.mpcc import METHODS

    sub = build_parser()._subparsers._group_actions[0].choices["mpcc"]
    (action,) = [a for a in sub._actions if a.dest == "method"]
    assert list(action.choices) == list(METHODS)
