"""Saving and loading `SimResult` and `OcpResult` (.npz, .json, dicts)."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import fesd
from fesd.cli import main
from fesd.gallery.ocp_examples import SA_GUESSES, stewart_anitescu_ocp
from fesd.systems import crossing, spiral


def assert_same(a, b) -> None:
    """Every field equal: arrays bit for bit with dtype and shape, NaN equal to NaN."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray):
            assert isinstance(vb, np.ndarray), f.name
            assert va.dtype == vb.dtype and va.shape == vb.shape, f.name
            assert np.array_equal(va, vb, equal_nan=True), f.name
        elif dataclasses.is_dataclass(va):  # e.g. OcpResult.tableau
            assert_same(va, vb)
        elif isinstance(va, float) and math.isnan(va):
            assert isinstance(vb, float) and math.isnan(vb), f.name
        else:
            assert va == vb, f.name
            assert type(va) is type(vb), f.name


def json_round_trip(result):
    text = json.dumps(result.to_dict(), allow_nan=False)  # strict JSON
    return type(result).from_dict(json.loads(text))


@pytest.fixture(scope="module")
def sim_result() -> fesd.SimResult:
    bench = spiral()
    return fesd.simulate(
        bench.model, bench.x0, bench.t_final, 30, scheme="radau_iia", n_stages=3, n_elements=2
    )


@pytest.fixture(scope="module")
def ocp_result() -> fesd.OcpResult:
    result = stewart_anitescu_ocp(n_elements=10).solve(x_guess=[-3.0])
    assert result.success, result.message
    return result


def test_sim_result_round_trips(sim_result: fesd.SimResult, tmp_path: Path) -> None:
    assert sim_result.success and sim_result.switch_times.size == 1
    assert_same(json_round_trip(sim_result), sim_result)
    for name in ("r.npz", "r.json", "R.NPZ"):
        sim_result.save(tmp_path / name)
        assert_same(fesd.SimResult.load(tmp_path / name), sim_result)
    sim_result.to_npz(tmp_path / "plain")  # to_npz writes the name it is given
    assert_same(fesd.SimResult.from_npz(tmp_path / "plain"), sim_result)


def test_sim_result_dict_is_plain_data(sim_result: fesd.SimResult) -> None:
    d = sim_result.to_dict()
    assert d["format"] == "fesd.SimResult" and d["version"] == 1
    assert d["x"][0] == list(sim_result.x[0]) and d["shapes"]["x"] == [61, 2]
    assert d["active"][0] == sorted(sim_result.active[0])
    assert d["step_stats"][0]["method"] == sim_result.step_stats[0].method


def test_empty_failed_result_keeps_its_shapes(tmp_path: Path) -> None:
    bench = crossing()
    result = fesd.simulate(bench.model, bench.x0, 1.0, 10, total_time_limit=1e-12)
    assert result.status == "time_limit" and result.x_stages.shape == (0, 2, 1)
    assert_same(json_round_trip(result), result)
    result.save(tmp_path / "empty.npz")
    assert_same(fesd.SimResult.load(tmp_path / "empty.npz"), result)


def test_non_finite_values_survive_strict_json(sim_result: fesd.SimResult) -> None:
    stats = list(sim_result.step_stats)
    stats[0] = dataclasses.replace(stats[0], comp_residual=math.nan, cpu_time=math.inf)
    x = sim_result.x.copy()
    x[3, 1] = -math.inf
    odd = dataclasses.replace(sim_result, x=x, step_stats=tuple(stats), build_time=math.nan)
    back = json_round_trip(odd)
    assert_same(back, odd)
    assert back.x[3, 1] == -math.inf and math.isinf(back.step_stats[0].cpu_time)


def _with_sensitivities() -> list[fesd.SimResult]:
    # With parameters (dx_dp has columns) and without (n_p = 0: empty last axes).
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p")
    model = fesd.FilippovModel(x, c=x - p, fields=[u - 1.0, u + 1.0], u=u, p=p)
    with_p = fesd.simulate(model, [-1.0], 2.0, 8, u=[0.5], p=[0.2], sensitivities=True)
    bench = spiral()
    without = fesd.simulate(bench.model, bench.x0, bench.t_final, 10, sensitivities=True)
    return [with_p, without]


def test_results_with_sensitivities_round_trip(tmp_path: Path) -> None:
    # TypeError: Object of type Sensitivities is not JSON serializable (both formats).
    for result in _with_sensitivities():
        assert result.success, result.message
        sens = result.sensitivities
        assert sens is not None and sens.dx_dx0.size > 0
        assert_same(json_round_trip(result), result)  # assert_same recurses into it
        for name in ("s.npz", "s.json"):
            result.save(tmp_path / name)
            loaded = fesd.SimResult.load(tmp_path / name)
            assert_same(loaded, result)
            np.testing.assert_array_equal(loaded.dx_dp, result.dx_dp)
        # In a .npz file the derivatives are arrays of their own, as they are.
        with np.load(tmp_path / "s.npz", allow_pickle=False) as data:
            assert np.array_equal(data["sensitivities.dx_dx0"], sens.dx_dx0)
            assert data["sensitivities.dx_dp"].shape == sens.dx_dp.shape
    # A result without them still loads as one without them.
    plain = fesd.simulate(spiral().model, spiral().x0, 1.0, 4)
    assert plain.sensitivities is None
    assert json_round_trip(plain).sensitivities is None
    plain.save(tmp_path / "p.npz")
    assert fesd.SimResult.load(tmp_path / "p.npz").sensitivities is None


def test_ocp_result_round_trips(ocp_result: fesd.OcpResult, tmp_path: Path) -> None:
    assert ocp_result.nlp_stats and ocp_result.w.size > 0
    assert_same(json_round_trip(ocp_result), ocp_result)
    for name in ("o.npz", "o.json"):
        ocp_result.save(tmp_path / name)
        loaded = fesd.OcpResult.load(tmp_path / name)
        assert_same(loaded, ocp_result)
        assert loaded.summary() == ocp_result.summary()


def test_loading_rejects_the_wrong_thing(
    sim_result: fesd.SimResult, ocp_result: fesd.OcpResult, tmp_path: Path
) -> None:
    ocp_result.save(tmp_path / "o.json")
    ocp_result.save(tmp_path / "o.npz")
    for name in ("o.json", "o.npz"):
        with pytest.raises(ValueError, match="expected format 'fesd.SimResult', got 'fesd.Ocp"):
            fesd.SimResult.load(tmp_path / name)
    with pytest.raises(ValueError, match=r"path: expected a file name ending in \.npz or \.json"):
        sim_result.save(tmp_path / "r.txt")
    np.savez(tmp_path / "other.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match="not a saved fesd result"):
        fesd.SimResult.load(tmp_path / "other.npz")
    d = sim_result.to_dict()
    del d["status"]
    with pytest.raises(ValueError, match=r"data: missing fields \['status'\]"):
        fesd.SimResult.from_dict(d)
    d = sim_result.to_dict()
    d["shapes"]["x"] = [5, 5]
    with pytest.raises(ValueError, match="x: 122 values do not fit shape"):
        fesd.SimResult.from_dict(d)


# -- command line ------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_cli_simulate_save(suffix: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / f"crossing{suffix}"
    assert main(["simulate", "crossing", "--save", str(path)]) == 0
    assert f"result saved to {path}" in capsys.readouterr().out
    bench = crossing()
    # The command's defaults: radau_iia, 2 stages, 2 elements, 20 steps.
    expected = fesd.simulate(bench.model, bench.x0, bench.t_final, 20, n_stages=2)
    loaded = fesd.SimResult.load(path)
    for name in ("t", "x", "theta", "switch_times"):
        assert np.array_equal(getattr(loaded, name), getattr(expected, name)), name


def test_cli_ocp_save(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "sa.json"
    assert main(["ocp", "stewart-anitescu", "--n-elements", "10", "--save", str(path)]) == 0
    assert f"result saved to {path}" in capsys.readouterr().out
    loaded = fesd.OcpResult.load(path)
    # The FESD solution from the first guess, the one --plot draws.
    expected = stewart_anitescu_ocp(n_elements=10).solve(x_guess=[SA_GUESSES[0]])
    np.testing.assert_array_equal(loaded.w, expected.w)
    assert loaded.cost == expected.cost


@pytest.mark.parametrize(
    ("command", "target", "message"),
    [
        (["simulate", "crossing"], "out.txt", "--save: expected a file name ending in .npz or"),
        (["ocp", "sliding-mode"], "out.csv", "--save: expected a file name ending in .npz or"),
        (["simulate", "crossing"], "missing/out.npz", "--save: directory"),
    ],
)
def test_cli_save_rejects_bad_targets_first(
    command: list[str], target: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert main([*command, "--save", str(tmp_path / target)]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(f"error: {message}")
    assert captured.out == ""  # before any computation


def test_branch_stats_record_every_branch_nlp(ocp_result: fesd.OcpResult) -> None:
    # The polishing IPOPT solves are in the result (not counted by wrapping BranchNlp).
    stats = ocp_result.branch_stats
    assert ocp_result.polished and len(stats) >= ocp_result.branch_solves >= 1
    assert stats[-1].status == "Solve_Succeeded" and stats[-1].success
    assert all(math.isnan(s.sigma) and s.iterations > 0 for s in stats)
    assert_same(json_round_trip(ocp_result), ocp_result)
    # A result saved before the field existed loads with no branch statistics.
    old = ocp_result.to_dict()
    del old["branch_stats"]
    assert fesd.OcpResult.from_dict(old).branch_stats == ()


def test_summary_returns_the_table_and_prints_nothing(
    sim_result: fesd.SimResult, ocp_result: fesd.OcpResult, capsys: pytest.CaptureFixture
) -> None:
    # As documented (tests/test_docs.py): a string of "label  value" rows.
    capsys.readouterr()
    for result, rows in ((sim_result, 10), (ocp_result, 10)):
        text = result.summary()
        assert isinstance(text, str)
        lines = text.splitlines()
        assert len(lines) == rows and lines[0].startswith("status          solved")
        assert all(re.match(r"[\w()/ ]{15} \S", line) for line in lines), lines
    assert capsys.readouterr() == ("", "")
