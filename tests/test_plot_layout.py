"""Layout and labelling of `fesd.plot`: text that must not overlap or leave the figure,
the states drawn, legend entries, and what a comparison of OCP solutions claims.

Figures are saved (Agg canvas) and checked through their artists: text and
legend extents in display units after drawing, labels and colours.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgba

import fesd
from fesd.gallery import ocp_examples
from fesd.plot import plot_ocp, plot_phase_plane, plot_simulation
from fesd.systems import system


def _by_gid(ax, gid: str) -> list:
    artists = [*ax.get_lines(), *ax.patches, *ax.collections, *ax.texts]
    return [a for a in artists if a.get_gid() == gid]


def _inside(box, fig) -> bool:
    outer = fig.bbox
    return outer.x0 <= box.x0 and box.x1 <= outer.x1 and outer.y0 <= box.y0 and box.y1 <= outer.y1


def _drawn_states(ax) -> list[int]:
    """Indices of the state curves of a `plot_simulation` state axis (gid ``state:<i>``)."""
    gids = [ln.get_gid() or "" for ln in ax.get_lines()]
    return sorted(int(g.split(":")[1]) for g in gids if g.startswith("state:"))


def _legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


@pytest.fixture(scope="module")
def block():
    """The friction block under 1.5 sin t with a hand-made clock state (q, v, clock):
    it slips at asin(2/3) = 0.73, sticks at 3.32, slips again at 3.87 and sticks at
    6.46, so a "slide starts" and a "slide ends" label are 0.55 apart."""
    q, v, clock = ca.SX.sym("q"), ca.SX.sym("v"), ca.SX.sym("clock")
    x = ca.vertcat(q, v, clock)
    force = 1.5 * ca.sin(clock)
    model = fesd.FilippovModel(
        x, c=v, fields=[ca.vertcat(v, force - 1, 1), ca.vertcat(v, force + 1, 1)], name="block"
    )
    result = fesd.simulate(model, [0.0, 0.0, 0.0], 7.0, 35, n_stages=3)
    assert result.success, result.message
    assert np.min(np.diff(result.switch_times)) < 0.6
    return model, result


def test_close_switch_labels_do_not_overlap(block, tmp_path: Path) -> None:
    model, result = block
    fig = plot_simulation(result, model=model, path=tmp_path / "block.png")
    try:
        fig.draw_without_rendering()
        labels = _by_gid(fig.axes[0], "switch-label")
        assert [t.get_text() for t in labels] == [
            "$c$: slide ends",
            "$c$: slide starts",
            "$c$: slide ends",
            "$c$: slide starts",
        ]
        boxes = [t.get_window_extent() for t in labels]
        for a, b in itertools.combinations(boxes, 2):
            assert not a.overlaps(b), (a, b)
        assert all(_inside(box, fig) for box in boxes)
        # Still above the state axis, and each at its switch.
        top = fig.axes[0].get_window_extent().y1
        assert all(box.y0 >= top for box in boxes)
        for text, ts in zip(labels, result.switch_times, strict=True):
            assert text.get_position()[0] == ts
    finally:
        plt.close(fig)


def test_phase_plane_legends_are_inside_the_figure(block, tmp_path: Path) -> None:
    model, result = block
    spiral = system("spiral")
    res_spiral = fesd.simulate(spiral.model, spiral.x0, spiral.t_final, 30, n_stages=3)
    figures = [
        plot_simulation(result, model=model, phase_plane=True, path=tmp_path / "a.png"),
        plot_simulation(
            res_spiral,
            model=spiral.model,
            exact=spiral.exact,
            phase_plane=True,
            path=tmp_path / "b.png",
        ),
        plot_phase_plane(res_spiral, model=spiral.model, path=tmp_path / "c.png"),
    ]
    try:
        for fig in figures:
            fig.draw_without_rendering()
            (ax_pp,) = [ax for ax in fig.axes if ax.get_gid() == "phase_plane"]
            legend = ax_pp.get_legend()
            assert "switching surface $c(x) = 0$" in _legend_texts(ax_pp)
            assert _inside(legend.get_window_extent(), fig)
            # Below the plane, not over it.
            assert legend.get_window_extent().y1 <= ax_pp.get_window_extent().y0
            # Every legend of the figure is inside it.
            for ax in fig.axes:
                if ax.get_legend() is not None:
                    assert _inside(ax.get_legend().get_window_extent(), fig)
    finally:
        for fig in figures:
            plt.close(fig)


def test_states_chooses_the_states_drawn(block) -> None:
    model, result = block
    # Not saved (nothing is drawn): a pyplot figure, closed at once.
    for states in (["q", "v"], ("v", 0), [np.int64(1), 0]):
        fig = plot_simulation(result, model=model, states=states)
        try:
            ax_x = fig.axes[0]
            assert _drawn_states(ax_x) == [0, 1]
            assert "$x_{3}$" not in _legend_texts(ax_x)
            # The clock (up to 7) no longer sets the scale: |q|, |v| < 1.
            assert ax_x.get_ylim()[1] < 1.5
            # The other axes and the switch lines stay.
            assert len(_by_gid(ax_x, "switch")) == result.switch_times.size
        finally:
            plt.close(fig)
    fig = plot_simulation(result, model=model, states="clock")
    try:
        assert _drawn_states(fig.axes[0]) == [2]
        (line,) = _by_gid(fig.axes[0], "state:2")
        # Through the element boundaries: the clock's values there.
        at_t = np.interp(result.t, line.get_xdata(), line.get_ydata())
        np.testing.assert_allclose(at_t, result.x[:, 2], rtol=0, atol=1e-12)
    finally:
        plt.close(fig)


@pytest.mark.parametrize(
    ("states", "with_model", "message"),
    [
        ([], True, "states: expected at least one state index or name, got none"),
        ([3], True, "states: index 3 out of range, expected 0 to 2"),
        ([-1], True, "states: index -1 out of range, expected 0 to 2"),
        (["w"], True, r"states: no state is named 'w'; the model's states: \['q', 'v', 'clock'\]"),
        (["q"], False, r"states: the name 'q' needs the model \(plot_simulation\(\.\.\., model="),
        ([0, "q"], True, "states: state 0 given more than once"),
        ([1.0], True, r"states: expected state indices \(int\) or names \(str\), got 1.0 "),
        ([True], True, r"states: expected state indices .* got True \(bool\)"),
        (5.5, True, "states: expected a sequence of state indices or names, got 5.5"),
    ],
)
def test_states_are_checked(block, states, with_model: bool, message: str) -> None:
    model, result = block
    with pytest.raises(ValueError, match=f"^{message}"):
        plot_simulation(result, model=model if with_model else None, states=states)


def test_a_state_name_given_twice_in_the_model_needs_an_index() -> None:
    a, b = ca.SX.sym("x"), ca.SX.sym("x")
    model = fesd.FilippovModel(ca.vertcat(a, b), c=a, fields=[ca.vertcat(-1, 0), ca.vertcat(1, 0)])
    result = fesd.simulate(model, [0.5, 0.0], 1.0, 4)
    with pytest.raises(ValueError, match=r"^states: 2 states are named 'x' \(indices \[0, 1\]\)"):
        plot_simulation(result, model=model, states=["x"])


def test_switch_lines_have_a_legend_entry(block) -> None:
    model, result = block
    fig = plot_simulation(result, model=model, states=[0, 1])
    try:
        ax_x = fig.axes[0]
        (handle,) = [h for h in ax_x.get_legend().legend_handles if h.get_label() == "switch"]
        line = _by_gid(ax_x, "switch")[0]
        assert handle.get_linestyle() == line.get_linestyle()
        assert to_rgba(handle.get_color()) == to_rgba(line.get_color())
    finally:
        plt.close(fig)


# -- the Stewart-Anitescu comparison ------------------------------------------------------


@pytest.fixture(scope="module")
def stewart_anitescu():
    # One guess per method (x(t) = -1): FESD reaches x0*, time stepping and
    # smoothing stop at spurious points of their discrete problems (the
    # example's table: seven guesses, the same outcome).
    rows = ocp_examples.compare_stewart_anitescu(guesses=[-1.0])
    assert all(r["status"] == "solved" for r in rows)
    return rows


def test_stewart_anitescu_plot_claims_no_spurious_optimum(stewart_anitescu, tmp_path) -> None:
    from fesd.cli import OCP_PROBLEMS

    rows = stewart_anitescu
    problem = OCP_PROBLEMS["stewart-anitescu"]
    data = problem.plot_data(rows)
    cfg = ocp_examples.with_defaults(problem.defaults, {})
    title = problem.plot_title(cfg, data, rows)
    fig = plot_ocp(**data, title=title, path=tmp_path / "sa.png")
    try:
        suptitle = fig.get_suptitle()
        assert "optimum found" not in suptitle
        costs = ", ".join(f"{name} V = {res.cost:.8g}" for name, res in data["results"].items())
        assert suptitle.endswith(f"\ncost: {costs}")
        # Which solutions are the optimum, judged by the closed form x0*.
        verdict = suptitle.split("\n")[2]
        x0_star = (9.0 - math.sqrt(417.0)) / 8.0
        at_optimum = [
            n for n, r in data["results"].items() if abs(float(r.x0[0]) - x0_star) <= 1e-6
        ]
        spurious = [n for n in data["results"] if n not in at_optimum]
        assert at_optimum == ["FESD"] and spurious == ["time stepping", "smoothing"]
        assert verdict.startswith("at x0*: FESD; spurious points: ")
        for name in spurious:
            x0 = float(data["results"][name].x0[0])
            assert f"{name} (x0 = {x0:.4f})" in verdict
    finally:
        plt.close(fig)


def test_stewart_anitescu_plot_draws_each_method_in_its_colour(stewart_anitescu, tmp_path) -> None:
    data = ocp_examples.stewart_anitescu_plot_data(stewart_anitescu)
    fig = plot_ocp(**data, path=tmp_path / "sa.png")
    try:
        ax_x = fig.axes[0]
        names = list(data["results"])
        assert len(names) == 3
        colors = {}
        for name in names:
            (line,) = _by_gid(ax_x, f"state:{name}:0")
            (band,) = _by_gid(ax_x, f"reference:{name}:0")
            colors[name] = to_rgba(line.get_color())
            # A method's reference in the method's colour.
            assert to_rgba(band.get_color())[:3] == colors[name][:3]
        assert len(set(colors.values())) == 3
        # The legend names the methods in those colours and the state in its title.
        legend = ax_x.get_legend()
        assert legend.get_title().get_text() == "$x$"
        by_label = {h.get_label(): h for h in legend.legend_handles}
        for name in names:
            assert to_rgba(by_label[name].get_color()) == colors[name]
        # The switch lines of each method that switches, in its style.
        for name in names:
            if _by_gid(ax_x, f"switch:{name}"):
                assert f"{name}: switch" in by_label
    finally:
        plt.close(fig)
