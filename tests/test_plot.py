"""Tests for :mod:`fesd.plot`."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure

from fesd import simulate
from fesd.plot import plot_ocp, plot_simulation
from fesd.simulate import SimulationOptions
from fesd.systems import system


@pytest.fixture(scope="module")
def crossing():
    bench = system("crossing")
    return bench, simulate(bench.model, bench.x0, bench.t_final, 10)


def test_returns_figure_with_three_axes(crossing) -> None:
    bench, res = crossing
    fig = plot_simulation(res, exact=bench.exact, title="crossing")
    try:
        assert isinstance(fig, Figure)
        ax_x, ax_h, ax_th = fig.axes
        assert len(fig.axes) == 3
        assert fig.get_suptitle() == "crossing"
        # Switch line on every axis.
        for ax in fig.axes:
            xs = [line.get_xdata()[0] for line in ax.get_lines() if line.get_linestyle() == "--"]
            assert np.allclose(xs, res.switch_times)
        # States at the element boundaries, one theta curve per region.
        (state,) = [ln for ln in ax_x.get_lines() if ln.get_label() == "$x$"]
        np.testing.assert_array_equal(state.get_xdata(), res.t)
        assert len(ax_th.patches) == res.theta.shape[2]
        assert "t" in ax_th.get_xlabel()
        assert "h" in ax_h.get_ylabel()
    finally:
        plt.close(fig)


def test_saves_png(tmp_path: Path, crossing) -> None:
    bench, res = crossing
    path = tmp_path / "sim.png"
    n_open = len(plt.get_fignums())
    fig = plot_simulation(res, exact=bench.exact, path=path, time_unit="s")
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 3
    assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert path.stat().st_size > 1000
    # Saving only: nothing is registered with pyplot.
    assert len(plt.get_fignums()) == n_open
    assert fig.axes[2].get_xlabel().endswith("[s]")


def test_two_states_without_exact(tmp_path: Path) -> None:
    bench = system("spiral")
    res = simulate(bench.model, bench.x0, bench.t_final, 10, n_stages=3)
    fig = plot_simulation(res, path=tmp_path / "spiral.png")
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "$x_{1}$" in labels and "$x_{2}$" in labels
    assert "exact" not in labels


def test_failed_empty_result(tmp_path: Path) -> None:
    bench = system("crossing")
    res = simulate(
        bench.model,
        bench.x0,
        bench.t_final,
        5,
        simulation=SimulationOptions(total_time_limit=1e-12),
    )
    assert res.status == "failed" and res.h.size == 0
    fig = plot_simulation(res, exact=bench.exact, path=tmp_path / "empty.png")
    assert len(fig.axes) == 3


@pytest.fixture(scope="module")
def ocp_result():
    """A small OCP with a switch: xdot = u - sign(x) from -1 to 0.5 in 4 intervals."""
    import casadi as ca

    from fesd import FilippovModel, Ocp

    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = FilippovModel(x, u=u, c=x, fields=[-1.0, 1.0], f0=u)
    ocp = Ocp(model, t_final=2.0, n_intervals=4, n_elements=2)
    ocp.minimize(ocp.integral(u**2))
    ocp.subject_to(ocp.at_t0(x) == -1.0)
    ocp.subject_to(ocp.at_tf(x) == 0.5)
    ocp.subject_to(ocp.bounded(-5.0, u, 5.0))
    res = ocp.solve()
    assert res.success and res.switch_times.size
    return res


def test_plot_ocp_axes(tmp_path: Path, ocp_result) -> None:
    res = ocp_result
    path = tmp_path / "ocp.png"
    n_open = len(plt.get_fignums())
    fig = plot_ocp(res, path=path, title="ocp", control_labels=["$w$"])
    assert isinstance(fig, Figure)
    assert len(plt.get_fignums()) == n_open
    assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    ax_x, ax_u, ax_h = fig.axes
    assert fig.get_suptitle() == "ocp"
    for ax in fig.axes:
        xs = [line.get_xdata()[0] for line in ax.get_lines() if line.get_linestyle() == "--"]
        assert np.allclose(xs, res.switch_times)
    # States through the element boundaries (and stage points).
    (state,) = [ln for ln in ax_x.get_lines() if ln.get_label() == "$x$"]
    assert set(np.round(res.t, 12)) <= set(np.round(state.get_xdata(), 12))
    # One control stair over the control intervals, one step-size stair.
    (stairs,) = ax_u.patches
    np.testing.assert_allclose(stairs.get_data().edges, res.t_controls)
    np.testing.assert_allclose(stairs.get_data().values, res.u[:, 0])
    assert [t.get_text() for t in ax_u.get_legend().get_texts()] == ["$w$"]
    np.testing.assert_allclose(ax_h.patches[0].get_data().values, res.h)
    assert "h" in ax_h.get_ylabel() and "t" in ax_h.get_xlabel()
    plt.close(fig)


def test_plot_ocp_without_controls_and_bad_labels(ocp_result) -> None:
    from dataclasses import replace

    res = replace(ocp_result, u=np.zeros((4, 0)))
    fig = plot_ocp(res, state_labels=["$q$"])
    try:
        assert len(fig.axes) == 2  # states, step sizes
        assert "$q$" in [ln.get_label() for ln in fig.axes[0].get_lines()]
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="state_labels"):
        plot_ocp(ocp_result, state_labels=["a", "b"], path=None)
