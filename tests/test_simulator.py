"""`fesd.Simulator` (build once, run many), batches, and progress reports."""

from __future__ import annotations

import functools
import io
import pickle

import casadi as ca
import numpy as np
import pytest
from mpcc_cases import corner_mpcc

import fesd
from fesd import cli
from fesd.mpcc import HomotopyOptions, HomotopySolver
from fesd.simulation.step_problem import BEFORE, LastElement, StepReadout
from fesd.systems import crossing, sliding, spiral

SPIRAL = {"scheme": "radau_iia", "n_stages": 3, "n_elements": 2}
#: Fields that must agree bit for bit between a run and `simulate`.
SAME = ("t", "x", "h", "x_stages", "theta", "lam", "mu", "switch_times")


def assert_identical(a: fesd.SimResult, b: fesd.SimResult) -> None:
    """Bitwise equality of every numeric field (the same arithmetic, in the same order)."""
    for name in SAME:
        va, vb = getattr(a, name), getattr(b, name)
        assert va.shape == vb.shape, name
        assert np.array_equal(va, vb), f"{name} differs by {np.max(np.abs(va - vb)):.3e}"
    assert a.active == b.active
    assert (a.status, a.message) == (b.status, b.message)
    assert [s.method for s in a.step_stats] == [s.method for s in b.step_stats]


def spiral_starts() -> np.ndarray:
    # Different radii inside the unit circle: each run switches at its own time.
    bench = spiral()
    return np.array([bench.x0, 1.3 * bench.x0, [0.0, 0.5], [0.2, -0.3]])


def controlled_model() -> fesd.FilippovModel:
    """xdot = u - sign(x - p): a switch at x = p, sliding there when |u| < 1."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p")
    return fesd.FilippovModel(x, c=x - p, fields=[u - 1.0, u + 1.0], u=u, p=p, name="ctrl")


# -- build once, run many --------------------------------------------------------


def test_run_matches_simulate_bitwise_in_any_order() -> None:
    bench = spiral()
    sim = fesd.Simulator(bench.model, bench.t_final, 30, **SPIRAL)
    starts = spiral_starts()
    expected = [fesd.simulate(bench.model, x0, bench.t_final, 30, **SPIRAL) for x0 in starts]
    # Later runs reuse everything the earlier ones touched (solvers, caches):
    # running again in another order must not change a bit.
    for i in [0, 1, 2, 3, 2, 0]:
        result = sim.run(starts[i])
        assert result.success, result.message
        assert_identical(result, expected[i])
    assert len({r.switch_times[0] for r in expected[:2]}) == 2  # the runs differ


def test_run_with_homotopy_steps_matches_simulate() -> None:
    # Without the prediction every step is a homotopy (IPOPT, then a branch solve).
    bench = crossing()
    opts = {"predict_active_set": False, "n_stages": 2}
    sim = fesd.Simulator(bench.model, bench.t_final, 10, **opts)
    for x0 in ([-1.0], [-0.5], [-1.0]):
        result = sim.run(x0)
        assert result.nlp_solves >= 10
        assert_identical(result, fesd.simulate(bench.model, x0, bench.t_final, 10, **opts))


def test_run_with_controls_and_parameters() -> None:
    model = controlled_model()
    sim = fesd.Simulator(model, 2.0, 8, n_stages=2)
    u = np.array([0.5, 0.5, 0.5, -0.5, -0.5, 2.0, 2.0, 2.0])[:, None]
    for x0, uu, p in (([-1.0], u, [0.2]), ([1.0], [0.0], [-0.3]), ([-1.0], u, [0.2])):
        result = sim.run(x0, u=uu, p=p)
        assert result.success, result.message
        assert_identical(result, fesd.simulate(model, x0, 2.0, 8, u=uu, p=p, n_stages=2))
    # x0 = -1, p = 0.2: xdot = 1.5 up to x(0.75) = 0.125, then (u = -0.5) xdot = 0.5
    # until x = p at t = 0.9; sliding until u = 2 at t = 1.25 pushes x up and away.
    first = sim.run([-1.0], u=u, p=[0.2])
    np.testing.assert_allclose(first.switch_times, [0.9, 1.25], rtol=0, atol=1e-8)


def test_parameters_without_p_are_rejected_like_controls_without_u() -> None:
    # p = 0 in place of a forgotten p simulated another system and said "solved".
    model = controlled_model()
    match = r"^{}: the model has 1 parameter\(s\) \['p'\]; expected {} of shape \(1,\)"
    with pytest.raises(ValueError, match=match.format("p", "p")):
        fesd.simulate(model, [-1.0], 2.0, 8, u=[0.5])
    sim = fesd.Simulator(model, 2.0, 8, n_stages=2)
    with pytest.raises(ValueError, match=match.format("p", "p")):
        sim.run([-1.0], u=[0.5])
    with pytest.raises(ValueError, match=match.format(r"ps\[0\]", r"ps\[0\]")):
        sim.run_batch([[-1.0]], us=[[0.5]])
    # With p given it runs (and p = 0 is no default: it is given here).
    assert sim.run([-1.0], u=[0.5], p=[0.0]).success


def test_simulator_options_and_attributes() -> None:
    bench = crossing()
    sim = fesd.Simulator(bench.model, bench.t_final, 10, n_stages=3, comp_tol=1e-10)
    assert sim.discretization.n_stages == 3
    assert sim.solver.comp_tol == 1e-10
    assert sim.n_steps == 10 and sim.t_final == bench.t_final
    assert sim.build_time > 0
    assert sim.run(bench.x0).build_time == sim.build_time
    with pytest.raises(ValueError, match="n_stagez"):
        fesd.Simulator(bench.model, 1.0, 10, n_stagez=3)
    with pytest.raises(ValueError, match="n_steps: expected an integer >= 1"):
        fesd.Simulator(bench.model, 1.0, 0)
    with pytest.raises(ValueError, match="x0: expected 1 entries, got 2"):
        sim.run([1.0, 2.0])


def test_simulator_pickles_as_its_model_and_options() -> None:
    bench = spiral()
    sim = fesd.Simulator(bench.model, bench.t_final, 30, **SPIRAL)
    copy = pickle.loads(pickle.dumps(sim))
    assert copy.discretization == sim.discretization
    assert_identical(copy.run(bench.x0), sim.run(bench.x0))


# -- batches ---------------------------------------------------------------------


def test_batch_serial_and_process_pool_match_simulate() -> None:
    bench = spiral()
    starts = spiral_starts()
    expected = [fesd.simulate(bench.model, x0, bench.t_final, 30, **SPIRAL) for x0 in starts]
    sim = fesd.Simulator(bench.model, bench.t_final, 30, **SPIRAL)
    for kwargs in ({}, {"executor": "processes", "max_workers": 2, "chunk_size": 3}):
        results = sim.run_batch(starts, **kwargs)
        assert len(results) == len(starts)
        for got, want in zip(results, expected, strict=True):
            assert_identical(got, want)


def test_batch_broadcasts_one_initial_state_over_parameters() -> None:
    model = controlled_model()
    sim = fesd.Simulator(model, 2.0, 8, n_stages=2)
    ps = [[-0.5], [0.0], [0.4]]
    results = sim.run_batch([[-1.0]], us=[[0.5]], ps=ps)
    for p, got in zip(ps, results, strict=True):
        assert_identical(got, fesd.simulate(model, [-1.0], 2.0, 8, u=[0.5], p=p, n_stages=2))
    # The switch at x = p: t = (p + 1) / 1.5.
    for p, got in zip(ps, results, strict=True):
        assert abs(got.switch_times[0] - (p[0] + 1.0) / 1.5) <= 1e-8


def test_batch_dask_local_cluster() -> None:
    distributed = pytest.importorskip(
        "distributed", reason="dask.distributed is not installed (pip install 'fesd[dask]')"
    )
    bench = spiral()
    starts = spiral_starts()
    sim = fesd.Simulator(bench.model, bench.t_final, 30, **SPIRAL)
    expected = [sim.run(x0) for x0 in starts]
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        results = sim.run_batch(starts, executor=client)
        again = sim.run_batch(starts[::-1], executor=client)  # workers reuse their build
    for got, want in zip(results, expected, strict=True):
        assert_identical(got, want)
    for got, want in zip(again, expected[::-1], strict=True):
        assert_identical(got, want)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"x0s": None}, "x0s: expected a sequence of initial states"),
        ({"x0s": 1.0}, "x0s: expected a sequence with one entry per run"),
        ({"x0s": [[0.1, 0.0], [0.2]]}, r"x0s\[1\]: expected 2 entries, got 1"),
        ({"x0s": [[0.1, 0.0]] * 3, "ps": [[], []]}, "ps: expected 1 or 3 entries"),
        ({"x0s": [[0.1, 0.0]], "executor": "threads"}, "executor: expected None, 'processes'"),
        ({"x0s": [[0.1, 0.0]], "max_workers": 2}, "max_workers: only used with"),
        ({"x0s": [[0.1, 0.0]], "chunk_size": 0}, "chunk_size: expected an integer >= 1"),
        ({"x0s": [[0.1, 0.0]], "progress": "yes"}, "progress: expected True, False"),
    ],
)
def test_batch_rejects_bad_input(kwargs: dict, match: str) -> None:
    bench = spiral()
    sim = fesd.Simulator(bench.model, bench.t_final, 2, **SPIRAL)
    x0s = kwargs.pop("x0s")
    with pytest.raises(ValueError, match=match):
        sim.run_batch(x0s, **kwargs)


def test_empty_batch() -> None:
    bench = spiral()
    assert fesd.Simulator(bench.model, bench.t_final, 2, **SPIRAL).run_batch([]) == []


# -- progress ----------------------------------------------------------------------


def test_progress_callable_sees_every_step() -> None:
    bench = crossing()
    reports: list[fesd.Progress] = []
    result = fesd.simulate(bench.model, bench.x0, bench.t_final, 10, progress=reports.append)
    assert [r.done for r in reports] == list(range(1, 11)) + [10]
    assert [r.finished for r in reports] == [False] * 10 + [True]
    assert all(r.task == "simulate" and r.unit == "step" and r.total == 10 for r in reports)
    # The time reached after step k is the end of that step's elements (summed per
    # step there, cumulatively here: rounding of 20 additions of numbers <= 1).
    ends = result.t[2::2]  # two elements per step
    np.testing.assert_allclose([r.t for r in reports], [*ends, ends[-1]], rtol=0, atol=1e-14)
    elapsed = [r.elapsed for r in reports]
    assert elapsed == sorted(elapsed)


def test_progress_does_not_change_the_result() -> None:
    bench = spiral()
    quiet = fesd.simulate(bench.model, bench.x0, bench.t_final, 30, **SPIRAL)
    stream = io.StringIO()
    printer = fesd.ProgressPrinter(stream, interval=1e-9, delay=0.0)
    loud = fesd.simulate(bench.model, bench.x0, bench.t_final, 30, progress=printer, **SPIRAL)
    assert_identical(quiet, loud)
    lines = stream.getvalue().splitlines()
    assert lines[-1].startswith("simulate: step 30/30 (100%), t = 1.5708, done in ")


def test_progress_failure_is_reported() -> None:
    bench = crossing()
    reports: list[fesd.Progress] = []
    result = fesd.simulate(
        bench.model, bench.x0, 1.0, 10, total_time_limit=1e-12, progress=reports.append
    )
    assert not result.success
    assert len(reports) == 1 and reports[0].finished and reports[0].done == 0
    assert reports[0].detail == f"failed: {result.message}"


def test_progress_line_format() -> None:
    p = fesd.Progress("simulate", "step", 250, 1000, 2.0, t=0.5)
    assert p.line() == "simulate: step 250/1000 (25%), t = 0.5, 2.0 s elapsed, about 6 s left"
    p = fesd.Progress("ocp", "NLP", 4, None, 3.25, detail="sigma = 1e-03")
    assert p.line() == "ocp: NLP 4, sigma = 1e-03, 3.2 s elapsed"
    p = fesd.Progress("batch", "run", 10, 10, 12.0, finished=True)
    assert p.line() == "batch: run 10/10 (100%), done in 12.0 s"


def test_progress_printer_throttles_and_stays_silent_on_short_tasks() -> None:
    stream = io.StringIO()
    printer = fesd.ProgressPrinter(stream, interval=3600.0, delay=1.0)
    for k in range(1, 6):  # under the delay: nothing, not even the final line
        printer(fesd.Progress("a", "step", k, 100, 0.1 * k))
    printer(fesd.Progress("a", "step", 6, 100, 0.6, finished=True))
    assert stream.getvalue() == ""
    for k in range(1, 100):  # one line, then the interval holds the rest back
        printer(fesd.Progress("b", "step", k, 100, 1.0 + k))
    printer(fesd.Progress("b", "step", 100, 100, 101.0, finished=True))
    assert stream.getvalue().splitlines() == [
        "b: step 1/100 (1%), 2.0 s elapsed, about 198 s left",
        "b: step 100/100 (100%), done in 101.0 s",
    ]
    with pytest.raises(ValueError, match="interval: expected a finite number > 0"):
        fesd.ProgressPrinter(interval=0)
    with pytest.raises(ValueError, match="delay: expected a finite number >= 0"):
        fesd.ProgressPrinter(delay=-1)


def test_progress_true_prints_on_stderr_only_for_long_runs(
    capsys: pytest.CaptureFixture[str],
) -> None:
    bench = crossing()
    fesd.simulate(bench.model, bench.x0, bench.t_final, 10, progress=True)
    assert capsys.readouterr().err == ""  # well under the one-second delay


def test_batch_progress_counts_runs() -> None:
    bench = spiral()
    sim = fesd.Simulator(bench.model, bench.t_final, 4, **SPIRAL)
    reports: list[fesd.Progress] = []
    sim.run_batch(spiral_starts(), progress=reports.append)
    assert [(r.task, r.unit, r.done, r.total) for r in reports] == [
        ("batch", "run", k, 4) for k in (1, 2, 3, 4, 4)
    ]
    assert reports[-1].finished and not any(r.finished for r in reports[:-1])


def test_ocp_progress_reports_every_nlp() -> None:
    from fesd.gallery.ocp_examples import stewart_anitescu_ocp

    ocp = stewart_anitescu_ocp(n_elements=10)
    reports: list[fesd.Progress] = []
    result = ocp.solve(x_guess=[-3.0], progress=reports.append)
    assert result.success, result.message
    steps, final = reports[:-1], reports[-1]
    assert len(steps) == result.nlp_solves + result.branch_solves
    assert [r.done for r in steps] == list(range(1, len(steps) + 1))
    assert sum(r.detail.startswith("homotopy sigma") for r in steps) == result.nlp_solves
    assert sum(r.detail.startswith("branch NLP") for r in steps) == result.branch_solves
    assert final.finished and final.detail == f"cost {result.cost:.10g}"


# -- solver verbosity ----------------------------------------------------------------


def test_homotopy_verbose_prints_one_row_per_nlp(capsys: pytest.CaptureFixture[str]) -> None:
    mpcc = corner_mpcc(w0=(0.5, 0.2), ub=10.0, name="tiny")
    silent = HomotopySolver(mpcc, HomotopyOptions()).solve()
    assert capsys.readouterr().err == ""
    result = HomotopySolver(mpcc, HomotopyOptions(verbose=1)).solve()
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("homotopy (scholtes) of tiny: 2 variables")
    rows = err[2:-1]
    assert len(rows) == result.n_nlp == silent.n_nlp
    for row, st in zip(rows, result.nlp_stats, strict=True):
        assert row.split()[1] == f"{st.sigma:.2e}" and row.split()[-1] == st.status
    assert err[-1] == f"  -> solved: {result.message}"
    for bad in (3, -1, True, 1.0):
        with pytest.raises(ValueError, match="verbose: expected 0, 1 or 2"):
            HomotopyOptions(verbose=bad)


# -- command line ----------------------------------------------------------------------


def test_cli_progress_on_stderr_and_quiet(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # A printer without delay and throttle stands for a long run.
    eager = functools.partial(fesd.ProgressPrinter, delay=0.0, interval=1e-9)
    monkeypatch.setattr(cli, "ProgressPrinter", eager)
    assert cli.main(["simulate", "crossing"]) == 0
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert lines[0].startswith("simulate: step 1/20 (5%), t = 0.05, ")
    assert lines[-1].startswith("simulate: step 20/20 (100%), t = 1, done in ")
    assert "simulate:" not in captured.out
    assert cli.main(["simulate", "crossing", "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_cli_verbose_reaches_the_solver(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    seen = {}

    def fake_simulate(model, x0, t_final, n_steps, *, solver, progress, **kw):
        seen["verbose"], seen["progress"] = solver.verbose, progress
        raise ValueError("stop here")

    monkeypatch.setattr(cli, "simulate", fake_simulate)
    assert cli.main(["simulate", "crossing", "-vv", "-q"]) == 2
    assert seen["verbose"] == 2
    capsys.readouterr()
    # -q: the progress callable (kept for the Ctrl-C check) reports nothing, even
    # long after the start, when a printer would.
    seen["progress"](fesd.Progress("simulate", "step", 5, 10, 100.0, t=1.0))
    assert capsys.readouterr() == ("", "")


def test_a_step_readout_is_named_data() -> None:
    """`StepProblem.readout` of a guess: named arrays in the documented shapes, and
    its `LastElement` is what the next step's exit conditions are given."""
    bench = sliding()
    problem = fesd.Simulator(bench.model, 1.0, 10, n_elements=2).problem
    x0, u, p = bench.x0, np.zeros(0), np.zeros(0)
    pvec = problem.parameters(x0, u, p)
    w = problem.guess(x0, problem.reformulation.stage_guess(x0, p))
    out = problem.readout(w, pvec)
    assert isinstance(out, StepReadout) and isinstance(out.last, LastElement)
    n_fe, n_s = 2, problem.options.tableau.n_stages
    # The guess extrapolates x0 over equal elements.
    np.testing.assert_array_equal(out.x, np.tile(x0, (n_fe + 1, 1)))
    np.testing.assert_array_equal(out.x_stages, np.tile(x0, (n_fe * n_s, 1)))
    np.testing.assert_array_equal(out.h, [0.05, 0.05])
    n_theta = bench.model.n_theta
    assert out.theta.shape == out.lam.shape == (n_fe * n_s, n_theta)
    assert out.mu.shape == (n_fe * n_s, 1)
    assert problem.stage_widths == {"theta": n_theta, "lam": n_theta, "mu": 1}
    assert out.side.shape == out.point.shape == (n_fe * n_s, out.point_start.size)
    after = problem.parameters(x0, u, p, out.last)
    for name in BEFORE:
        np.testing.assert_array_equal(
            after[problem.param_slice(f"start.{name}")], getattr(out.last, name)
        )
