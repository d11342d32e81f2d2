"""Tests for :mod:`fesd.plot`.

Plot content is checked through the returned Matplotlib objects (lines and
patches found by their ``gid``, labels, axis scales), never through pixels.
Plotted data are compared with the result arrays they come from, so exact
equality (or a few ulps) is expected unless a tolerance says otherwise.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from fesd import simulate
from fesd.gallery import ocp_examples
from fesd.plot import (
    plot_ocp,
    plot_phase_plane,
    plot_simulation,
    region_color,
)
from fesd.results import COLLAPSED_RELATIVE
from fesd.rk import lobatto_iiic
from fesd.simulation import SimulationOptions
from fesd.systems import system

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _by_gid(ax, gid: str) -> list:
    """Lines, patches, collections and texts of ``ax`` whose gid is ``gid``."""
    artists = [*ax.get_lines(), *ax.patches, *ax.collections, *ax.texts]
    return [a for a in artists if a.get_gid() == gid]


def _axis(fig: Figure, gid: str):
    (ax,) = [ax for ax in fig.axes if ax.get_gid() == gid]
    return ax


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
            xs = [line.get_xdata()[0] for line in _by_gid(ax, "switch")]
            assert np.allclose(xs, res.switch_times)
        # States through the element boundaries (marked) and the stage points;
        # one theta curve per region, in the region's colour.
        (state,) = [ln for ln in ax_x.get_lines() if ln.get_label() == "$x$"]
        xs = state.get_xdata()
        assert set(res.t) <= set(xs[state.get_markevery()])
        assert set(res.t_stages.ravel()) <= set(xs)
        assert len(ax_th.patches) == res.theta.shape[2]
        for j, patch in enumerate(ax_th.patches):
            assert patch.get_edgecolor() == pytest.approx(region_color(j))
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
    assert res.status == "time_limit" and res.h.size == 0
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
    assert path.read_bytes().startswith(PNG_MAGIC)
    ax_x, ax_u, ax_ev, ax_h = fig.axes
    assert [ax.get_gid() for ax in fig.axes] == ["states:0", "controls", "events", "steps"]
    # The title gives the cost of the solution (not "optimum": it may be a local one).
    assert fig.get_suptitle() == f"ocp\ncost: V = {res.cost:.8g}"
    for ax in fig.axes:
        xs = [line.get_xdata()[0] for line in _by_gid(ax, "switch:solution")]
        assert np.allclose(xs, res.switch_times)
    # One switch marker per switch time (no model: unlabelled).
    markers = _by_gid(ax_ev, "event:solution")
    assert [m.get_xdata()[0] for m in markers] == pytest.approx(res.switch_times)
    # States through the element boundaries and stage points.
    (state,) = _by_gid(ax_x, "state:solution:0")
    assert set(np.round(res.t, 12)) <= set(np.round(state.get_xdata(), 12))
    assert set(np.round(res.t_stages.ravel(), 12)) <= set(np.round(state.get_xdata(), 12))
    # One control stair over the control intervals, one step-size stair.
    (stairs,) = ax_u.patches
    np.testing.assert_allclose(stairs.get_data().edges, res.t_controls)
    np.testing.assert_allclose(stairs.get_data().values, res.u[:, 0])
    assert [t.get_text() for t in ax_u.get_legend().get_texts()] == ["$w$"]
    (h_stairs,) = _by_gid(ax_h, "h:solution")
    np.testing.assert_allclose(h_stairs.get_data().values, res.h)
    assert "h" in ax_h.get_ylabel() and "t" in ax_h.get_xlabel()
    plt.close(fig)


def test_plot_ocp_without_controls_and_bad_labels(ocp_result) -> None:
    res = replace(ocp_result, u=np.zeros((4, 0)))
    fig = plot_ocp(res, state_labels=["$q$"])
    try:
        assert len(fig.axes) == 3  # states, switches, step sizes
        assert "$q$" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="state_labels"):
        plot_ocp(ocp_result, state_labels=["a", "b"], path=None)


# -- states at stage points ----------------------------------------------------------------


def _element_of(t: np.ndarray, s: float) -> int:
    return int(np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2))


def test_ocp_states_follow_the_collocation_polynomial(ocp_result) -> None:
    """Within each element the curve is the polynomial through x_n and the stage values.

    Radau IIA (2 stages) is a collocation method: the degree-2 polynomial
    through (0, x_n), (c_j, X_j) is the method's solution in the element.
    It is rebuilt here with numpy.polyfit (exact interpolation, 3 points,
    degree 2) and compared at the curve's points; 1e-12 is rounding on O(1)
    values.
    """
    res = ocp_result
    assert res.tableau is not None and res.tableau.is_collocation
    fig = plot_ocp(res)
    try:
        (line,) = _by_gid(fig.axes[0], "state:solution:0")
        tc, xc = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
        # More points than boundaries and stages: the polynomial is drawn densely.
        assert tc.size > res.t.size + res.t_stages.size
        # The marked points are the computed ones, with their values.
        marked = np.asarray(line.get_markevery())
        for tn, xn in zip(res.t, res.x[:, 0], strict=True):
            k = np.flatnonzero(np.isclose(tc[marked], tn, rtol=0, atol=1e-14))
            assert k.size and np.allclose(xc[marked][k], xn, rtol=0, atol=1e-12)
        checked = 0
        for n in range(len(res.h)):
            tau = np.concatenate([[0.0], (res.t_stages[n] - res.t[n]) / res.h[n]])
            vals = np.concatenate([[res.x[n, 0]], res.x_stages[n, :, 0]])
            coef = np.polyfit(tau, vals, len(tau) - 1)
            inside = (tc > res.t[n]) & (tc < res.t[n + 1])
            expect = np.polyval(coef, (tc[inside] - res.t[n]) / res.h[n])
            np.testing.assert_allclose(xc[inside], expect, rtol=0, atol=1e-12)
            checked += int(inside.sum())
        assert checked >= len(res.h) * 10
    finally:
        plt.close(fig)


def test_ocp_states_without_collocation_join_the_computed_points(ocp_result) -> None:
    """Without a collocation method: straight segments through the computed points.

    The result keeps its Radau stage points (c = 1/3, 1) but claims a
    non-collocation tableau: the curve is then exactly the boundaries and
    the interior stage points (c = 1 is the boundary), nothing in between.
    """
    res = replace(ocp_result, tableau=lobatto_iiic(2))
    fig = plot_ocp(res)
    try:
        (line,) = _by_gid(fig.axes[0], "state:solution:0")
        t_expect = np.column_stack([res.t[:-1], res.t_stages[:, 0]]).ravel()
        x_expect = np.column_stack([res.x[:-1, 0], res.x_stages[:, 0, 0]]).ravel()
        np.testing.assert_allclose(line.get_xdata(), [*t_expect, res.t[-1]], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(line.get_ydata(), [*x_expect, res.x[-1, 0]])
    finally:
        plt.close(fig)


# -- the flagship comparison ---------------------------------------------------------------


@pytest.fixture(scope="module")
def sliding_rows():
    rows = ocp_examples.compare_sliding_mode()
    assert all(r["status"] == "solved" for r in rows)
    return rows


@pytest.fixture(scope="module")
def sliding_figure(sliding_rows, tmp_path_factory):
    path = tmp_path_factory.mktemp("plots") / "sliding_mode.png"
    fig = plot_ocp(**ocp_examples.sliding_mode_plot_data(sliding_rows), path=path, title="sm")
    return fig, path


def test_sliding_mode_plot_layout_and_title(sliding_rows, sliding_figure) -> None:
    fig, path = sliding_figure
    assert path.read_bytes().startswith(PNG_MAGIC)
    assert [ax.get_gid() for ax in fig.axes] == [
        "states:0",
        "states:1",
        "controls",
        "distance",
        "events",
        "steps",
    ]
    costs = {r["method"]: r["cost"] for r in sliding_rows}
    assert fig.get_suptitle() == (
        f"sm\ncost: FESD V = {costs['fesd']:.8g}, time stepping V = {costs['time_stepping']:.8g}"
    )
    # Every axis is labelled; the legends name both methods.
    assert all(ax.get_ylabel() for ax in fig.axes)
    for gid in ("states:0", "controls", "steps"):
        texts = [t.get_text() for t in _axis(fig, gid).get_legend().get_texts()]
        assert "FESD" in texts and "time stepping" in texts


def test_sliding_mode_plot_states_references_and_target(sliding_rows, sliding_figure) -> None:
    fig, _ = sliding_figure
    ax_q, ax_v = _axis(fig, "states:0"), _axis(fig, "states:1")
    for row in sliding_rows:
        name = ocp_examples.METHOD_NAMES[row["method"]]
        res, ref = row["result"], row["reference"]
        for ax, idx in ((ax_q, (0, 1)), (ax_v, (2, 3))):
            for i in idx:
                (line,) = _by_gid(ax, f"state:{name}:{i}")
                # Through the stage points, with the stage values.
                tc, xc = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
                for tn, xn in zip(res.t_stages.ravel(), res.x_stages[:, :, i].ravel(), strict=True):
                    k = np.argmin(np.abs(tc - tn))
                    assert abs(tc[k] - tn) < 1e-14 and abs(xc[k] - xn) < 1e-12
                # The reference re-simulation of this method's controls.
                (band,) = _by_gid(ax, f"reference:{name}:{i}")
                tr, xr = band.get_xdata(), band.get_ydata()
                assert tr[0] == 0.0 and tr[-1] == ocp_examples.T_FINAL
                assert xr[-1] == ref.x_final[i]
                assert xr[len(xr) // 3] == ref.state_at(tr[len(xr) // 3])[i]
        # Methods keep their line style in every axis.
    styles = {_by_gid(ax_q, f"state:{n}:0")[0].get_linestyle() for n in ("FESD", "time stepping")}
    assert len(styles) == 2
    for i, q in enumerate(ocp_examples.Q_TARGET):
        (star,) = _by_gid(ax_q, f"target:{i}")
        assert star.get_marker() == "*"
        assert (star.get_xdata()[0], star.get_ydata()[0]) == (ocp_examples.T_FINAL, q)
    assert not _by_gid(ax_v, "target:2")


def test_sliding_mode_plot_bounds(sliding_figure) -> None:
    fig, _ = sliding_figure
    ax_v, ax_u = _axis(fig, "states:1"), _axis(fig, "controls")
    # v stays in [-1.8, 0]: the bound -2 is drawn, +2 (a data span away) is named.
    drawn = sorted(line.get_ydata()[0] for line in _by_gid(ax_v, "bound"))
    assert drawn == [-ocp_examples.V_MAX]
    texts = [t.get_text() for t in ax_v.get_legend().get_texts()]
    assert "bounds of $v_1$, $v_2$: [-2, 2] (2 off scale)" in texts
    # |u| <= 10 would flatten the controls (|u| < 1): named only, not drawn.
    assert not _by_gid(ax_u, "bound")
    texts = [t.get_text() for t in ax_u.get_legend().get_texts()]
    assert "bounds of $u_1$, $u_2$: [-10, 10] (-10, 10 off scale)" in texts
    lo, hi = ax_u.get_ylim()
    assert -1.0 < lo and hi < 0.0


def test_sliding_mode_plot_controls_are_steps(sliding_rows, sliding_figure) -> None:
    fig, _ = sliding_figure
    ax_u = _axis(fig, "controls")
    for row in sliding_rows:
        name = ocp_examples.METHOD_NAMES[row["method"]]
        for j in range(2):
            (stairs,) = _by_gid(ax_u, f"control:{name}:{j}")
            np.testing.assert_array_equal(stairs.get_data().edges, row["result"].t_controls)
            np.testing.assert_array_equal(stairs.get_data().values, row["result"].u[:, j])


def test_sliding_mode_plot_distance_to_reference(sliding_rows, sliding_figure) -> None:
    """The distance axis is max_i |x_i - x_ref,i| at the computed points, on a log scale.

    Recomputed here at the element boundaries from the result and the
    reference's dense output; both are the same numbers, so 0 tolerance
    except the floor. The legend carries the terminal error of `format_table`.
    """
    fig, _ = sliding_figure
    ax = _axis(fig, "distance")
    assert ax.get_yscale() == "log"
    for row in sliding_rows:
        name = ocp_examples.METHOD_NAMES[row["method"]]
        res, ref = row["result"], row["reference"]
        (line,) = _by_gid(ax, f"distance:{name}")
        td, dd = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
        for tn, xn in zip(res.t, res.x, strict=True):
            k = np.flatnonzero(td == tn)
            assert k.size
            expect = np.max(np.abs(xn - ref.state_at(min(tn, ref.t_final))))
            assert dd[k[0]] == max(expect, 1e-16)
        label = line.get_label()
        assert label == f"{name}\nterminal error {row['terminal_error']:.1e}"
    # The point of the example: FESD follows its reference, time stepping does not.
    d_fesd = _by_gid(ax, "distance:FESD")[0].get_ydata()
    d_ts = _by_gid(ax, "distance:time stepping")[0].get_ydata()
    assert np.max(d_fesd) < 1e-9 < 1e-4 < np.max(d_ts)


def test_sliding_mode_plot_switch_labels(sliding_rows, sliding_figure) -> None:
    """Each switch is marked once per row and names the switching function that changed.

    The discrete solution's labels come from its active sets and the sign
    matrices; the reference rows from the event-driven integrator. For FESD
    they must agree (same function, same kind, time within 1e-6).
    """
    fig, _ = sliding_figure
    ax = _axis(fig, "events")
    markers = {"slide_start": "v", "slide_end": "^", "crossing": "D"}
    for row in sliding_rows:
        name = ocp_examples.METHOD_NAMES[row["method"]]
        res, ref = row["result"], row["reference"]
        disc = _by_gid(ax, f"event:{name}")
        assert [m.get_xdata()[0] for m in disc] == pytest.approx(res.switch_times, abs=0)
        refs = _by_gid(ax, f"event:{name}: reference")
        assert [m.get_xdata()[0] for m in refs] == [e.t for e in ref.events]
        ref_labels = [f"$c_{e.subsystem + 1}$" for e in ref.events]
        texts = [t.get_text() for t in _by_gid(ax, f"event-label:{name}: reference")]
        assert texts == ref_labels
        assert [m.get_marker() for m in refs] == [markers[e.kind] for e in ref.events]
        # Vertical switch lines of the method on every axis.
        for a in fig.axes:
            lines = _by_gid(a, f"switch:{name}")
            assert [ln.get_xdata()[0] for ln in lines] == list(res.switch_times)
    fesd = next(r for r in sliding_rows if r["method"] == "fesd")
    texts = [t.get_text() for t in _by_gid(ax, "event-label:FESD")]
    assert texts == [f"$c_{e.subsystem + 1}$" for e in fesd["reference"].events]
    kinds = [m.get_marker() for m in _by_gid(ax, "event:FESD")]
    assert kinds == [markers[e.kind] for e in fesd["reference"].events]
    np.testing.assert_allclose(
        fesd["result"].switch_times, [e.t for e in fesd["reference"].events], atol=1e-6
    )


def test_sliding_mode_plot_step_sizes(sliding_rows, sliding_figure) -> None:
    fig, _ = sliding_figure
    ax = _axis(fig, "steps")
    # FESD's elements span 4.7e-4 .. 0.67: more than a decade, so log scale.
    assert ax.get_yscale() == "log"
    for row in sliding_rows:
        name = ocp_examples.METHOD_NAMES[row["method"]]
        (stairs,) = _by_gid(ax, f"h:{name}")
        np.testing.assert_array_equal(stairs.get_data().values, row["result"].h)
        np.testing.assert_array_equal(stairs.get_data().edges, row["result"].t)
        assert not _by_gid(ax, f"collapsed:{name}")  # none here
    h = next(r["result"].h for r in sliding_rows if r["method"] == "fesd")
    lo, hi = ax.get_ylim()
    assert lo <= h.min() and h.max() <= hi


def _with_collapsed(res, b: int):
    """``res`` with a zero-length element inserted at boundary ``b`` (as FESD may leave)."""
    t = np.insert(res.t, b, res.t[b])
    x = np.insert(res.x, b, res.x[b], axis=0)
    h = np.insert(res.h, b, 0.0)
    t_stages = np.insert(res.t_stages, b, np.full(res.t_stages.shape[1], res.t[b]), axis=0)
    x_stages = np.insert(res.x_stages, b, np.repeat(res.x[b][None, :], 2, axis=0), axis=0)
    theta = np.insert(res.theta, b, res.theta[b - 1], axis=0)
    return replace(res, t=t, x=x, h=h, t_stages=t_stages, x_stages=x_stages, theta=theta)


def test_collapsed_elements_are_marked_not_spikes(ocp_result) -> None:
    res = _with_collapsed(ocp_result, 3)
    assert np.sum(res.h <= COLLAPSED_RELATIVE * res.h.max()) == 1
    fig = plot_ocp({"FESD": res, "same": ocp_result})
    try:
        ax = _axis(fig, "steps")
        (stairs,) = _by_gid(ax, "h:FESD")
        values = stairs.get_data().values
        assert np.isnan(values[3]) and not np.isnan(np.delete(values, 3)).any()
        (cross,) = _by_gid(ax, "collapsed:FESD")
        assert list(cross.get_xdata()) == [res.t[3]]
        assert cross.get_label() == "FESD: 1 of 9 elements collapsed ($h \\approx 0$)"
        assert cross.get_label() in [t.get_text() for t in ax.get_legend().get_texts()]
        # The axis is not stretched down to the zero length (all others are 0.25).
        assert np.allclose(ocp_result.h, 0.25, rtol=0, atol=1e-6) and ax.get_ylim()[0] > 0.2
        # The state curve has no extra interior at the collapsed element and
        # still passes all boundaries; the switch times are unchanged.
        (line,) = _by_gid(_axis(fig, "states:0"), "state:FESD:0")
        assert set(np.round(res.t, 12)) <= set(np.round(line.get_xdata(), 12))
        assert [e.get_xdata()[0] for e in _by_gid(_axis(fig, "events"), "event:FESD")] == list(
            res.switch_times
        )
    finally:
        plt.close(fig)


# -- saving, validation -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("suffix", "magic"), [(".png", PNG_MAGIC), (".pdf", b"%PDF"), (".svg", b"<?xml")]
)
def test_saved_format_follows_the_extension(tmp_path: Path, ocp_result, suffix, magic) -> None:
    path = tmp_path / f"ocp{suffix}"
    plot_ocp(ocp_result, path=path)
    assert path.read_bytes().startswith(magic)


def test_bad_arguments_raise_value_error(tmp_path: Path, ocp_result) -> None:
    with pytest.raises(ValueError, match=r"path: Matplotlib cannot save '\.txt' files"):
        plot_ocp(ocp_result, path=tmp_path / "ocp.txt")
    assert not (tmp_path / "ocp.txt").exists()
    with pytest.raises(ValueError, match="references: 'TS' is not a name of results"):
        plot_ocp({"FESD": ocp_result}, references={"TS": None})
    with pytest.raises(ValueError, match="results"):
        plot_ocp({})
    with pytest.raises(ValueError, match="switch_labels: need the model"):
        plot_ocp(ocp_result, switch_labels=["$c$"])
    with pytest.raises(ValueError, match=r"state_bounds\[0\]: expected lower <= upper"):
        plot_ocp(ocp_result, state_bounds={0: (1.0, -1.0)})
    with pytest.raises(ValueError, match="targets: expected indices in"):
        plot_ocp(ocp_result, targets={1: 0.0})
    with pytest.raises(ValueError, match="state_groups"):
        plot_ocp(ocp_result, state_groups=[("x", [0, 1])])


# -- the spiral: phase plane and region colours ------------------------------------------


@pytest.fixture(scope="module")
def spiral():
    bench = system("spiral")
    return bench, simulate(bench.model, bench.x0, bench.t_final, 30, n_stages=3)


def test_spiral_phase_plane(tmp_path: Path, spiral) -> None:
    bench, res = spiral
    fig = plot_simulation(
        res, exact=bench.exact, model=bench.model, phase_plane=True, path=tmp_path / "s.png"
    )
    ax_x, ax_h, ax_th, ax_pp = fig.axes
    assert ax_pp.get_gid() == "phase_plane"
    assert (ax_pp.get_xlabel(), ax_pp.get_ylabel()) == ("$x_{1}$", "$x_{2}$")
    # The switching surface c = 0 is the unit circle. The contour is linear
    # interpolation on a 301-point grid over ~3.5 units: radius error
    # O(spacing^2) ~ 1e-4, so 2e-3 is tight yet safe.
    (surface,) = _by_gid(ax_pp, "surface:0")
    pts = np.vstack(surface.allsegs[0])
    assert pts.shape[0] > 100
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 1.0, atol=2e-3)
    # The trajectory is coloured by region: R2 (theta_2, c < 0) inside the
    # circle, R1 outside, in the same colours as the weights over time.
    inside = _by_gid(ax_pp, "trajectory:1")
    outside = _by_gid(ax_pp, "trajectory:0")
    assert inside and outside
    r_in = np.concatenate([np.hypot(ln.get_xdata(), ln.get_ydata()) for ln in inside])
    r_out = np.concatenate([np.hypot(ln.get_xdata(), ln.get_ydata()) for ln in outside])
    assert r_in.max() <= 1.0 + 1e-6 and r_out.min() >= 1.0 - 1e-6
    for j, lines in ((0, outside), (1, inside)):
        assert all(to_rgba(ln.get_color()) == region_color(j) for ln in lines)
        assert ax_th.patches[j].get_edgecolor() == pytest.approx(region_color(j))
    # The switch is labelled with its switching function and kind.
    (label,) = _by_gid(ax_x, "switch-label")
    assert label.get_text() == "$c$: crossing"
    texts = [t.get_text() for t in ax_th.get_legend().get_texts()]
    assert texts == [r"$\theta_{1}$ ($R_{1}$: $c > 0$)", r"$\theta_{2}$ ($R_{2}$: $c < 0$)"]


def test_region_colours_shared_by_all_plots(spiral) -> None:
    bench, res = spiral
    fig_a = plot_simulation(res, model=bench.model, path=None)
    fig_b = plot_phase_plane(res, model=bench.model)
    try:
        (ax_pp,) = fig_b.axes
        for j in range(2):
            assert fig_a.axes[2].patches[j].get_edgecolor() == pytest.approx(region_color(j))
            assert all(
                to_rgba(ln.get_color()) == region_color(j)
                for ln in _by_gid(ax_pp, f"trajectory:{j}")
            )
        # Distinct regions, distinct colours, apart from the state colours C0, C1.
        assert region_color(0) != region_color(1)
        assert {region_color(0), region_color(1)}.isdisjoint({to_rgba("C0"), to_rgba("C1")})
    finally:
        plt.close(fig_a)
        plt.close(fig_b)
    with pytest.raises(ValueError, match="phase_plane"):
        plot_phase_plane(res, states=(0, 0))
    crossing = system("crossing")
    one = simulate(crossing.model, crossing.x0, crossing.t_final, 5)
    with pytest.raises(ValueError, match="phase_plane"):
        plot_simulation(one, phase_plane=True)


# -- the command line's plots ----------------------------------------------------------------


def test_cli_sliding_mode_plots_the_comparison(tmp_path: Path, monkeypatch) -> None:
    import fesd.plot
    from fesd.cli import main

    figures = []

    def spy(*args, **kwargs):
        figures.append(plot_ocp(*args, **kwargs))
        return figures[-1]

    monkeypatch.setattr(fesd.plot, "plot_ocp", spy)
    path = tmp_path / "sliding_mode.png"
    assert main(["ocp", "sliding-mode", "--plot", str(path)]) == 0
    assert path.read_bytes().startswith(PNG_MAGIC)
    (fig,) = figures
    ax_q = _axis(fig, "states:0")
    for name in ("FESD", "time stepping"):
        assert _by_gid(ax_q, f"state:{name}:0") and _by_gid(ax_q, f"reference:{name}:0")
    assert _by_gid(_axis(fig, "events"), "event-label:FESD")
    assert "cost: FESD V = " in fig.get_suptitle()


def test_cli_spiral_plot_has_a_phase_plane(tmp_path: Path, monkeypatch) -> None:
    import fesd.plot
    from fesd.cli import main

    figures = []

    def spy(*args, **kwargs):
        figures.append(plot_simulation(*args, **kwargs))
        return figures[-1]

    monkeypatch.setattr(fesd.plot, "plot_simulation", spy)
    path = tmp_path / "spiral.png"
    assert main(["simulate", "spiral", "--plot", str(path)]) == 0
    (fig,) = figures
    assert [ax.get_gid() for ax in fig.axes][-1] == "phase_plane"
    assert _by_gid(fig.axes[-1], "surface:0")
