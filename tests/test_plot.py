"""Tests for :mod:`fesd.plot`."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure

from fesd import simulate
from fesd.plot import plot_simulation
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
