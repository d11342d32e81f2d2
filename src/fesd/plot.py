"""Matplotlib helpers for FESD results.

Figures are built without touching global pyplot state when they are only
saved (``path`` given): they get a non-interactive Agg canvas, so scripts and
the command line never open windows or accumulate open figures. Without a
``path`` the figure is created through `matplotlib.pyplot`, so that
``plt.show()`` displays it. Every function returns its `Figure`; the format
of a saved file follows the extension of ``path`` (`SAVE_FORMATS`).

Colours mean the same in every plot of this module: state ``x_i`` is
Matplotlib's colour ``C{i}``, Filippov region ``R_j`` (weight ``theta_j``)
is `region_color` ``(j)``, and a method of a comparison keeps its line style
(`METHOD_LINESTYLES`) and colour (`METHOD_COLORS`) in all axes.

States are drawn through the computed points of every element (its
boundaries and RK stage points); for a collocation method the curve within
an element is its collocation polynomial, the method's own continuous
solution, and for other methods straight segments join the points.

Helpers prefixed with ``_`` (figure creation, state curves, switch events,
saving) are shared by all plot functions of this module.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from os import PathLike, fspath
from pathlib import Path

import casadi as ca
import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.transforms import blended_transform_factory
from scipy.interpolate import BarycentricInterpolator

from fesd._validate import is_int
from fesd.model import FilippovModel
from fesd.reference import ReferenceSolution
from fesd.results import COLLAPSED_RELATIVE, OcpResult, SimResult, active_sets

__all__ = [
    "METHOD_COLORS",
    "METHOD_LINESTYLES",
    "REGION_CMAP",
    "SAVE_FORMATS",
    "plot_ocp",
    "plot_phase_plane",
    "plot_simulation",
    "region_color",
    "save_format",
]

#: Resolution of saved raster files.
DPI = 120

#: Number of points at which an exact or reference solution is sampled.
N_EXACT = 1000

#: Points per element at which a collocation polynomial is drawn.
N_POLY = 16

#: File extensions `path` may have (Matplotlib's; none means PNG).
SAVE_FORMATS = tuple(sorted(FigureCanvasBase.get_supported_filetypes()))

#: Colour map of the Filippov regions: region ``j`` is ``REGION_CMAP(j % 8)``.
#: A qualitative map apart from the states' ``C0, C1, ...``.
REGION_CMAP = colormaps["Dark2"]

#: Line style and colour of the i-th method of a comparison (cycled).
METHOD_LINESTYLES = ("-", "--", ":", "-.")
METHOD_COLORS = ("0.1", "#c0392b", "#2471a3", "#7d3c98")

#: Colours of the switching functions ``c_1, c_2, ...`` in event markers.
SWITCH_COLORS = ("#1f618d", "#b9770e", "#117a65", "#6c3483")

#: A distance to the reference below this is drawn at this level (log axis).
DISTANCE_FLOOR = 1e-16

# Marker of each kind of switch event (the kinds of fesd.reference).
_KIND_MARKERS = {"crossing": "D", "slide_start": "v", "slide_end": "^", None: "o"}
_KIND_NAMES = {"crossing": "crossing", "slide_start": "slide starts", "slide_end": "slide ends"}


def region_color(j: int) -> tuple[float, float, float, float]:
    """The colour of Filippov region ``j`` (weight ``theta_{j+1}``) in every plot.

    Parameters
    ----------
    j : int
        Region index from 0, over all subsystems (the column of ``theta``).

    Returns
    -------
    tuple of float
        RGBA.
    """
    return REGION_CMAP(int(j) % REGION_CMAP.N)


def _method_style(m: int) -> tuple[str, str]:
    return METHOD_LINESTYLES[m % len(METHOD_LINESTYLES)], METHOD_COLORS[m % len(METHOD_COLORS)]


# -- figures and saving ------------------------------------------------------------


def save_format(path: str | PathLike) -> str:
    """The Matplotlib format a figure saved at ``path`` gets: its extension, PNG without one.

    Raises ``ValueError`` naming ``path`` if Matplotlib cannot write that format.
    """
    suffix = Path(fspath(path)).suffix.lower().lstrip(".")
    if not suffix:
        return "png"
    if suffix not in SAVE_FORMATS:
        raise ValueError(
            f"path: Matplotlib cannot save '.{suffix}' files ('{path}'); expected one of "
            f"{', '.join('.' + f for f in SAVE_FORMATS)}"
        )
    return suffix


def check_path(path: str | PathLike | None) -> None:
    """Reject an unsupported file extension before any drawing."""
    if path is not None:
        save_format(path)


def new_figure(
    heights: Sequence[float], *, managed: bool, width: float = 7.5, side: float = 0.0
) -> tuple[Figure, list[Axes], Axes | None]:
    """A figure with stacked axes sharing the time axis, and optionally one on the right.

    ``heights`` are the heights of the stacked axes in inches; ``side`` is
    the width of an extra axis spanning all rows (0: none).
    ``managed=True`` creates the figure with pyplot (shown by ``plt.show()``);
    otherwise it is a free-standing figure with an Agg canvas.
    """
    size = (width + side, 1.3 + sum(heights))
    if managed:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=size)
    else:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fig = Figure(figsize=size)
        FigureCanvasAgg(fig)
    if side:
        gs = fig.add_gridspec(len(heights), 2, height_ratios=heights, width_ratios=[width, side])
    else:
        gs = fig.add_gridspec(len(heights), 1, height_ratios=heights)
    axes: list[Axes] = []
    for k in range(len(heights)):
        axes.append(fig.add_subplot(gs[k, 0], sharex=axes[0] if axes else None))
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    side_ax = fig.add_subplot(gs[:, 1]) if side else None
    return fig, axes, side_ax


def _time_label(symbol: str, name: str, time_unit: str | None) -> str:
    unit = f" [{time_unit}]" if time_unit else ""
    return f"{name} ${symbol}${unit}"


def finish_figure(
    fig: Figure,
    path: str | PathLike | None,
    title: str | None,
    *,
    label_axes: Sequence[Axes] = (),
    legend_axes: Sequence[Axes] = (),
) -> Figure:
    """Title, tight layout and, if ``path`` is given, save in the format of its extension.

    Where text sits outside the axes, the layout is fixed up after the tight
    layout, which places axes but cannot move text: the switch labels above
    each of ``label_axes`` are stacked so that none overlaps another
    (`_stack_switch_labels`), and each of ``legend_axes`` (its legend hangs
    below it) is shortened until its legend is inside the figure
    (`_fit_legend_below`).
    """
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if label_axes:
        for ax in label_axes:
            _stack_switch_labels(ax)
        # Stacked labels are taller: make room for them.
        fig.tight_layout()
    for ax in legend_axes:
        _fit_legend_below(fig, ax)
    if path is not None:
        fig.savefig(path, format=save_format(path), dpi=DPI)
    return fig


#: Gap between two switch labels, and between a label and the rows above, in points.
_LABEL_GAP = 3.0


def _stack_switch_labels(ax: Axes) -> None:
    """Put the switch labels above ``ax`` on rows so that no two overlap.

    Left to right, each label goes on the lowest row where it keeps
    `_LABEL_GAP` from every label already there; a row is as tall as its
    tallest label. Positions are in axes coordinates, so they hold as long as
    the axes keep their size (the tight layout run after this changes it
    little: the labels only get taller).
    """
    labels = sorted(
        (t for t in ax.texts if t.get_gid() == "switch-label"), key=lambda t: t.get_position()[0]
    )
    if len(labels) < 2:
        return
    fig = ax.get_figure()
    fig.draw_without_rendering()  # text extents need a renderer
    gap = _LABEL_GAP * fig.dpi / 72.0
    rows: list[list[tuple[float, float]]] = []  # per row: (x0, x1) in display units
    heights: list[float] = []
    placed: list[int] = []
    for text in labels:
        box = text.get_window_extent()
        row = next(
            (
                r
                for r, spans in enumerate(rows)
                if all(box.x1 + gap <= a or box.x0 >= b + gap for a, b in spans)
            ),
            len(rows),
        )
        if row == len(rows):
            rows.append([])
            heights.append(0.0)
        rows[row].append((box.x0, box.x1))
        heights[row] = max(heights[row], box.height)
        placed.append(row)
    bottoms = np.concatenate([[0.0], np.cumsum(np.asarray(heights) + gap)])
    ax_height = ax.get_window_extent().height
    y0 = labels[0].get_position()[1]
    for text, row in zip(labels, placed, strict=True):
        text.set_y(y0 + bottoms[row] / ax_height)


def _fit_legend_below(fig: Figure, ax: Axes) -> None:
    """Shorten ``ax`` from below until its legend (under it) is inside the figure.

    The phase plane keeps equal axis scales, so its box is the largest of
    that aspect inside its position: taking height off the bottom of the
    position lifts the box's bottom, and the legend with it, once the height
    is what limits the box (at once for a box at the top, anchor ``N``; a
    centred box takes a few rounds).
    """
    legend = ax.get_legend()
    if legend is None:
        return
    pad = _LABEL_GAP * fig.dpi / 72.0
    for _ in range(8):
        fig.draw_without_rendering()
        overflow = max(fig.bbox.y0 + pad - legend.get_window_extent().y0, 0.0)
        if overflow <= 0.5:  # half a pixel
            return
        pos = ax.get_position(original=True)
        box = ax.get_position(original=False)
        # Only height below the box counts while the width limits the box.
        slack = box.y0 - pos.y0
        lift = (overflow / fig.bbox.height) + slack
        if lift >= pos.height:
            return  # a legend taller than the figure: nothing to gain
        ax.set_position([pos.x0, pos.y0 + lift, pos.width, pos.height - lift])


def _legend(ax: Axes, handles=None, *, outside: bool = True, **kwargs) -> None:
    if handles is None:
        handles = ax.get_legend_handles_labels()[0]
    if not handles:
        return
    where = {"loc": "center left", "bbox_to_anchor": (1.01, 0.5)} if outside else {"loc": "best"}
    ax.legend(handles=handles, fontsize="small", framealpha=0.85, **where, **kwargs)


def _labels(given: Sequence[str] | None, n: int, symbol: str, name: str) -> list[str]:
    if given is None:
        return [f"${symbol}_{{{i + 1}}}$" for i in range(n)] if n > 1 else [f"${symbol}$"]
    labels = [str(s) for s in given]
    if len(labels) != n:
        raise ValueError(f"{name}: expected {n} labels, got {len(labels)}")
    return labels


# -- state curves ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Curve:
    """A state trajectory: dense curve ``(t, x)`` through the computed points.

    ``marks`` indexes the computed points (element boundaries and stage
    points) in the curve; ``element`` gives the element of every curve point
    (a boundary belongs to the element it ends, the first point to element 0).
    """

    t: np.ndarray
    x: np.ndarray
    marks: np.ndarray
    element: np.ndarray

    @property
    def t_points(self) -> np.ndarray:
        return self.t[self.marks]

    @property
    def x_points(self) -> np.ndarray:
        return self.x[self.marks]


def _state_curve(result: SimResult | OcpResult, dense: int = N_POLY) -> _Curve:
    """The states of ``result`` through boundary and stage points of each element.

    With a collocation tableau (``result.tableau.is_collocation``) each
    element is drawn as the polynomial through its left boundary, stage
    points and right boundary (the collocation polynomial: they lie on one
    polynomial of degree ``n_s``), sampled at ``dense`` points; otherwise
    straight segments join the points. Where a stage node repeats or
    coincides with a boundary (Radau's ``c = 1``, Lobatto's ``c = 0``, RK4)
    the boundary value is used: a repeated node's stage values are
    intermediate predictions, not the solution.
    """
    t = np.asarray(result.t, dtype=float)
    x = np.asarray(result.x, dtype=float).reshape(len(t), -1)
    n_el = len(t) - 1
    ts = np.asarray(result.t_stages, dtype=float)
    if n_el < 1 or ts.size == 0:
        idx = np.arange(len(t))
        return _Curve(t, x, idx, np.zeros(len(t), dtype=int))
    ts = ts.reshape(n_el, -1)
    xs = np.asarray(result.x_stages, dtype=float).reshape(n_el, ts.shape[1], -1)
    tab = getattr(result, "tableau", None)
    collocation = tab is not None and tab.is_collocation
    h = np.diff(t)
    scale = float(np.max(h, initial=0.0))
    tt, xx, marks, elem = [t[:1]], [x[:1]], [0], [0]
    count = 1
    for n in range(n_el):
        if h[n] <= COLLAPSED_RELATIVE * scale:
            # No interior: only the right boundary (at the left one's time).
            nodes, values, node_marks = np.array([1.0]), x[n + 1 : n + 2], np.array([0])
        else:
            tau = np.concatenate([[0.0, 1.0], (ts[n] - t[n]) / h[n]])
            vals = np.vstack([x[n], x[n + 1], xs[n]])
            # First occurrence of each node: the boundary values win (see above).
            _, first = np.unique(np.round(tau, 10), return_index=True)
            order = first[np.argsort(tau[first])]
            nodes, values = tau[order], vals[order]
            node_marks = np.arange(len(nodes))
            if collocation and len(nodes) > 2:
                grid = np.union1d(np.linspace(0.0, 1.0, dense), nodes)
                node_marks = np.searchsorted(grid, nodes)
                nodes, values = grid, BarycentricInterpolator(nodes, values)(grid)
            # The left boundary is already in the curve.
            nodes, values, node_marks = nodes[1:], values[1:], node_marks[1:] - 1
        tt.append(t[n] + h[n] * nodes)
        xx.append(values)
        marks.extend((count + node_marks).tolist())
        elem.extend([n] * len(nodes))
        count += len(nodes)
    return _Curve(
        np.concatenate(tt),
        np.vstack(xx),
        np.array(marks, dtype=int),
        np.array(elem, dtype=int),
    )


def _sample(
    fun: Callable[[float], np.ndarray], t0: float, t1: float, extra: Sequence[float] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """``fun`` at `N_EXACT` points of ``[t0, t1]`` and at the times ``extra`` (events)."""
    ts = np.union1d(np.linspace(t0, t1, N_EXACT), [e for e in extra if t0 <= e <= t1])
    xs = np.array([np.asarray(fun(float(s)), dtype=float).ravel() for s in ts])
    return ts, xs


def _reference_state(ref: ReferenceSolution, t: np.ndarray) -> np.ndarray:
    # Element boundaries are cumulative sums: the last may exceed t_final by an ulp.
    return np.array([ref.state_at(float(s)) for s in np.clip(t, 0.0, ref.t_final)])


# -- switch events ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Event:
    """A switch at time ``t``: the switching functions that changed and how."""

    t: float
    changes: tuple[tuple[int, str | None], ...]  # (switching function, kind)


def _blocks(model: FilippovModel) -> list[tuple[int, int, np.ndarray]]:
    """Per subsystem: first theta column, first switching function, sign matrix."""
    out, col, fun = [], 0, 0
    for sub in model.subsystems:
        out.append((col, fun, np.asarray(sub.S)))
        col += sub.n_f
        fun += sub.n_c
    return out


def _kind(before: set[int], after: set[int]) -> str | None:
    if len(before) == 1 and len(after) == 1:
        return "crossing"
    if len(before) == 1 and len(after) == 2:
        return "slide_start"
    if len(before) == 2 and len(after) == 1:
        return "slide_end"
    return None


def _discrete_events(result: SimResult | OcpResult, model: FilippovModel | None) -> list[_Event]:
    """The switches of a discrete solution (``result.switch_times``), with what changed.

    At each switch the active regions of the elements on either side (the
    nearest ones that have not collapsed, as in `fesd.results.switch_times_of`)
    are compared: switching function ``c_j`` changed where the signs
    ``S_ij`` of its subsystem's active regions differ (one sign to two:
    a slide starts on ``c_j = 0``; two to one: it ends; one to the other:
    a crossing). Without a model only the times are known.
    """
    times = np.asarray(result.switch_times, dtype=float).ravel()
    if times.size == 0:
        return []
    t = np.asarray(result.t, dtype=float)
    theta = np.asarray(result.theta, dtype=float)
    if model is None or theta.size == 0:
        return [_Event(float(ts), ()) for ts in times]
    if theta.shape[2] != model.n_theta:
        raise ValueError(
            f"model: has {model.n_theta} Filippov weights, the result {theta.shape[2]}"
        )
    sets = active_sets(theta)
    h = np.diff(t)
    kept = [n for n in range(len(sets)) if h[n] > COLLAPSED_RELATIVE * float(np.max(h))]
    events = []
    for a, b in zip(kept, kept[1:], strict=False):
        if sets[a] == sets[b] or not np.any(np.isclose(times, t[b], rtol=0, atol=1e-12)):
            continue
        changes = []
        for col, fun, S in _blocks(model):
            rows = range(col, col + S.shape[0])
            for j in range(S.shape[1]):
                before = {int(S[i - col, j]) for i in rows if i in sets[a]}
                after = {int(S[i - col, j]) for i in rows if i in sets[b]}
                if before != after:
                    changes.append((fun + j, _kind(before, after)))
        events.append(_Event(float(t[b]), tuple(changes)))
    return events


def _reference_events(ref: ReferenceSolution, model: FilippovModel | None) -> list[_Event]:
    """The mode changes of a reference solution, one event per time."""
    offsets = [f for _, f, _ in _blocks(model)] if model is not None else None
    by_time: dict[float, list[tuple[int, str | None]]] = {}
    for e in ref.events:
        fun = offsets[e.subsystem] if offsets is not None else e.subsystem
        by_time.setdefault(float(e.t), []).append((fun, e.kind))
    return [_Event(t, tuple(ch)) for t, ch in sorted(by_time.items())]


def _event_text(event: _Event, names: Sequence[str] | None) -> str:
    if names is None or not event.changes:
        return ""
    return ", ".join(names[j] for j, _ in event.changes)


def _switch_names(
    model: FilippovModel | None, switch_labels: Sequence[str] | None
) -> list[str] | None:
    if model is None:
        if switch_labels is not None:
            raise ValueError("switch_labels: need the model to know which function switched")
        return None
    return _labels(switch_labels, model.n_c, "c", "switch_labels")


def _mark_switches(axes: Sequence[Axes], times: Sequence[float], *, gid: str, **style) -> None:
    """Vertical lines at the switch ``times`` on every axis."""
    for ax in axes:
        for ts in times:
            ax.axvline(ts, gid=gid, zorder=0, **style)


# -- simulation -------------------------------------------------------------------------


def _draw_steps(
    ax: Axes,
    items: Sequence[tuple[str, str, np.ndarray, np.ndarray, str, str]],
    *,
    prefix: bool,
) -> None:
    """Element lengths: per ``(label, name, t, h, linestyle, colour)`` a stair and a dot each.

    Collapsed elements (``h <= COLLAPSED_RELATIVE * max h``) have no length
    worth drawing: a cross on the time axis each, counted in the legend
    (prefixed with ``name`` if ``prefix``). Log scale when the other lengths
    span more than a decade.
    """
    kept = []
    for label, name, t, h, ls, color in items:
        t, h = np.asarray(t, dtype=float), np.asarray(h, dtype=float)
        if not h.size:
            continue
        collapsed = h <= COLLAPSED_RELATIVE * float(h.max())
        shown = np.where(collapsed, np.nan, h)
        ax.stairs(shown, t, color=color, ls=ls, lw=1.3, baseline=None, gid=f"h:{name}")
        # A dot per element: short ones (a stair too narrow to see) stay visible.
        mid = 0.5 * (t[:-1] + t[1:])
        ax.plot(mid, shown, ls="none", marker="o", ms=2.5, color=color, gid=f"h-dots:{name}")
        ax.plot([], [], color=color, ls=ls, lw=1.3, marker="o", ms=2.5, label=label)
        kept.append(h[~collapsed])
        if collapsed.any():
            n = int(collapsed.sum())
            ax.plot(
                t[:-1][collapsed],
                np.zeros(n),
                ls="none",
                marker="x",
                ms=7,
                mew=1.6,
                color=color,
                transform=blended_transform_factory(ax.transData, ax.transAxes),
                clip_on=False,
                zorder=5,
                gid=f"collapsed:{name}",
                label=f"{name + ': ' if prefix else ''}{n} of {h.size} elements collapsed "
                "($h \\approx 0$)",
            )
    h_all = np.concatenate(kept) if kept else np.zeros(0)
    if h_all.size:
        lo, hi = float(h_all.min()), float(h_all.max())
        if hi > 10 * lo:
            ax.set_yscale("log")
            ax.set_ylim(lo / 2, hi * 2)
        else:
            pad = max(0.1 * (hi - lo), 0.05 * hi)
            ax.set_ylim(max(lo - pad, 0.0), hi + pad)


def _region_conditions(model: FilippovModel) -> list[str]:
    """``$R_j$: $c_1 > 0$, $c_2 < 0$`` per region (its sign row of ``S``)."""
    single = model.n_c == 1
    out = []
    for col, fun, S in _blocks(model):
        for i, row in enumerate(S):
            signs = ", ".join(
                f"$c{'' if single else f'_{fun + k + 1}'} {'>' if s > 0 else '<'} 0$"
                for k, s in enumerate(row)
            )
            out.append(rf"$R_{{{col + i + 1}}}$: {signs}")
    return out


def _region_names(model: FilippovModel | None, n_theta: int) -> list[str]:
    """``$theta_j$ ($R_j$: ...)`` per region, or ``$theta_j$`` without a matching model."""
    if model is None or model.n_theta != n_theta:
        return [rf"$\theta_{{{j + 1}}}$" for j in range(n_theta)]
    return [rf"$\theta_{{{j + 1}}}$ ({cond})" for j, cond in enumerate(_region_conditions(model))]


def plot_simulation(
    result: SimResult,
    *,
    exact: Callable[[float], np.ndarray] | None = None,
    model: FilippovModel | None = None,
    phase_plane: bool | tuple[int, int] = False,
    states: Sequence[int | str] | int | str | None = None,
    path: str | PathLike | None = None,
    title: str | None = None,
    time_unit: str | None = None,
) -> Figure:
    """Plot states, step sizes and Filippov weights of a simulation.

    Three stacked axes over time: the states (through the element
    boundaries, marked, and the RK stage points), the step size of every
    finite element (stairs) and, per region, the largest Filippov weight
    over the stages of each element (stairs, in `region_color`). The
    detected switch times are dashed vertical lines on all axes, labelled
    with the switching function that changed when ``model`` is given.
    Optionally a phase-plane view on the right (see `plot_phase_plane`).

    Parameters
    ----------
    result : SimResult
        Output of `fesd.simulate`.
    exact : callable, optional
        Exact solution ``exact(t) -> ndarray of shape (n_x,)``, drawn as a
        wide light curve under each state, sampled at 1000 points of
        ``[0, result.t[-1]]``.
    model : FilippovModel, optional
        The simulated model: names the regions and the switching function of
        each switch, and draws the switching surface in the phase plane.
    phase_plane : bool or (int, int)
        Add a phase-plane axis of states ``(0, 1)`` (``True``) or of the
        given pair of state indices.
    states : sequence of int or str, optional
        The states drawn on the state axis, by index (from 0) or by the name
        of the model's symbol (``model.x[i].name()``, needs ``model``); default
        all. A clock state, say, would otherwise set the scale for all.
    path : str or path-like, optional
        Save the figure there, in the format of its extension (`SAVE_FORMATS`,
        dpi 120). The figure is then built with an Agg canvas and not
        registered with pyplot.
    title : str, optional
        Figure title.
    time_unit : str, optional
        Unit of time (e.g. ``"s"``) for the labels of ``t`` and ``h``;
        the built-in systems are dimensionless, so none by default.

    Returns
    -------
    matplotlib.figure.Figure
        Axes states, step sizes, weights and, with ``phase_plane``, the
        phase plane.

    Raises
    ------
    ValueError
        Unsupported extension of ``path``; ``phase_plane`` states out of
        range; ``states`` empty, repeated, out of range or not names of the
        model's states; ``model`` not matching the result.

    Examples
    --------
    >>> from fesd import simulate
    >>> from fesd.systems import system
    >>> b = system("spiral")
    >>> res = simulate(b.model, b.x0, b.t_final, 30, n_stages=3)
    >>> fig = plot_simulation(res, exact=b.exact, model=b.model, phase_plane=True,
    ...                       path="spiral.png")  # doctest: +SKIP
    """
    check_path(path)
    t = np.asarray(result.t, dtype=float)
    x = np.asarray(result.x, dtype=float).reshape(len(t), -1)
    h = np.asarray(result.h, dtype=float)
    theta = np.asarray(result.theta, dtype=float)
    n_x = x.shape[1]
    pair = _phase_pair(phase_plane, n_x)
    if model is not None and model.n_x != n_x:
        raise ValueError(f"model: has {model.n_x} states, the result {n_x}")
    shown = _state_indices(states, n_x, model)

    fig, (ax_x, ax_h, ax_th), ax_pp = new_figure(
        [2.3, 2.3, 2.3], managed=path is None, side=5.2 if pair else 0.0
    )

    # States through boundary and stage points, over the exact solution.
    names = _labels(None, n_x, "x", "state_labels")
    if exact is not None and t[-1] > t[0]:
        ts, xs = _sample(exact, t[0], t[-1])
        for i in shown:
            ax_x.plot(
                ts, xs[:, i], color=f"C{i}", lw=4, alpha=0.25, solid_capstyle="butt", zorder=1
            )
        # One legend entry for all exact curves.
        ax_x.plot([], [], color="0.3", lw=4, alpha=0.25, label="exact")
    curve = _state_curve(result)
    for i in shown:
        ax_x.plot(
            curve.t,
            curve.x[:, i],
            color=f"C{i % 10}",
            lw=1.0,
            marker="o",
            ms=2.0,
            markevery=curve.marks.tolist(),
            label=names[i],
            zorder=2,
            gid=f"state:{i}",
        )
    ax_x.set_ylabel("state $x$")

    # Step sizes: one stair per element.
    _draw_steps(ax_h, [("$h_n$", "solution", t, h, "-", "0.15")], prefix=False)
    ax_h.set_ylabel(_time_label("h", "step size", time_unit))

    # Filippov weights: largest stage value per element and region.
    if theta.size:
        th_max = theta.max(axis=1)
        for j, label in enumerate(_region_names(model, th_max.shape[1])):
            ax_th.stairs(th_max[:, j], t, color=region_color(j), lw=1.4, baseline=None, label=label)
    ax_th.set_ylim(-0.05, 1.05)
    ax_th.set_ylabel(r"Filippov weight $\theta$")
    ax_th.set_xlabel(_time_label("t", "time", time_unit))
    ax_th.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)

    axes = (ax_x, ax_h, ax_th)
    events = _discrete_events(result, model)
    _mark_switches(axes, [e.t for e in events], gid="switch", color="0.45", ls="--", lw=0.9)
    if events:
        ax_x.plot([], [], color="0.45", ls="--", lw=0.9, label="switch")
    _annotate_switches(ax_x, events, _switch_names(model, None))
    for ax in axes:
        ax.grid(True, lw=0.4, alpha=0.5)
        _legend(
            ax,
            outside=False,
            title="max over stages" if ax is ax_th else None,
            title_fontsize="small",
        )
    legend_axes = []
    if pair is not None and ax_pp is not None:
        _draw_phase_plane(ax_pp, result, curve, model=model, exact=exact, states=pair)
        # At the top of its column: the legend below gets the height left.
        ax_pp.set_anchor("N")
        legend_axes.append(ax_pp)
    return finish_figure(fig, path, title, label_axes=[ax_x], legend_axes=legend_axes)


def _state_indices(
    states: Sequence[int | str] | int | str | None, n_x: int, model: FilippovModel | None
) -> list[int]:
    """The indices of ``states`` (indices or names of the model's state symbols)."""
    if states is None:
        return list(range(n_x))
    given = [states] if isinstance(states, (str, int, np.integer)) else states
    try:
        given = list(given)
    except TypeError:
        raise ValueError(
            f"states: expected a sequence of state indices or names, got {states!r}"
        ) from None
    if not given:
        raise ValueError("states: expected at least one state index or name, got none")
    names = None if model is None else [model.x[i].name() for i in range(model.n_x)]
    out = []
    for s in given:
        if isinstance(s, str):
            if names is None:
                raise ValueError(
                    f"states: the name {s!r} needs the model (plot_simulation(..., model=...)) "
                    f"to know the state names; or give indices in [0, {n_x})"
                )
            hits = [i for i, name in enumerate(names) if name == s]
            if not hits:
                raise ValueError(f"states: no state is named {s!r}; the model's states: {names}")
            if len(hits) > 1:
                raise ValueError(
                    f"states: {len(hits)} states are named {s!r} (indices {hits}); give an index"
                )
            out.append(hits[0])
        elif is_int(s):
            if not 0 <= int(s) < n_x:
                raise ValueError(f"states: index {s} out of range, expected 0 to {n_x - 1}")
            out.append(int(s))
        else:
            raise ValueError(
                f"states: expected state indices (int) or names (str), got {s!r} "
                f"({type(s).__name__})"
            )
    repeated = sorted({i for i in out if out.count(i) > 1})
    if repeated:
        raise ValueError(f"states: state {repeated[0]} given more than once")
    return out


def _annotate_switches(ax: Axes, events: Sequence[_Event], names: Sequence[str] | None) -> None:
    """Above the axis at each switch: which switching function changed, and how."""
    trans = blended_transform_factory(ax.transData, ax.transAxes)
    for e in events:
        text = (
            "\n".join(f"{names[j]}: {_KIND_NAMES.get(kind, 'switch')}" for j, kind in e.changes)
            if names is not None
            else ""
        )
        if text:
            ax.text(
                e.t,
                1.02,
                text,
                transform=trans,
                ha="center",
                va="bottom",
                fontsize="small",
                gid="switch-label",
            )


# -- phase plane ------------------------------------------------------------------------


def _phase_pair(phase_plane: bool | tuple[int, int] | Sequence[int], n_x: int):
    if phase_plane is False or phase_plane is None:
        return None
    pair = (0, 1) if phase_plane is True else tuple(int(i) for i in phase_plane)
    if len(pair) != 2 or pair[0] == pair[1] or not all(0 <= i < n_x for i in pair):
        raise ValueError(
            f"phase_plane: expected True or two distinct state indices in [0, {n_x}), "
            f"got {phase_plane!r}"
        )
    return pair


def _surface_function(model: FilippovModel, states: tuple[int, int]) -> ca.Function | None:
    """``c(x)`` as a function of the two plotted states, or None if it depends on others."""
    c = ca.vertcat(*[sub.c for sub in model.subsystems])
    others = [model.x[k] for k in range(model.n_x) if k not in states]
    others += [model.u[k] for k in range(model.n_u)] + [model.p[k] for k in range(model.n_p)]
    others += [model.t[k] for k in range(model.t.numel())]  # a moving surface
    if any(ca.depends_on(c, s) for s in others):
        return None
    return ca.Function("c", [model.x[states[0]], model.x[states[1]]], [c])


def _draw_phase_plane(
    ax: Axes,
    result: SimResult,
    curve: _Curve,
    *,
    model: FilippovModel | None,
    exact: Callable[[float], np.ndarray] | None,
    states: tuple[int, int],
) -> None:
    i, k = states
    t = np.asarray(result.t, dtype=float)
    theta = np.asarray(result.theta, dtype=float)
    handles: list = []

    xs = None
    if exact is not None and t[-1] > t[0]:
        _, xs = _sample(exact, t[0], t[-1])
        ax.plot(xs[:, i], xs[:, k], color="0.3", lw=5, alpha=0.22, solid_capstyle="butt")
        handles.append(Line2D([], [], color="0.3", lw=5, alpha=0.22, label="exact"))

    # The view: the trajectory (and exact solution) with a margin.
    pts = curve.x[:, [i, k]] if xs is None else np.vstack([curve.x[:, [i, k]], xs[:, [i, k]]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.12 * np.maximum(hi - lo, 1e-3 * np.maximum(np.abs(hi), 1.0))
    lo, hi = lo - pad, hi + pad

    # Regions (shaded in their colours) and switching surfaces c_j = 0.
    fun = _surface_function(model, states) if model is not None else None
    if model is not None and fun is None:
        handles.append(
            Line2D(
                [],
                [],
                ls="none",
                label="switching surface not drawn:\nc depends on other states, u or p",
            )
        )
    if fun is not None:
        n_grid = 301
        X, Y = np.meshgrid(np.linspace(lo[0], hi[0], n_grid), np.linspace(lo[1], hi[1], n_grid))
        C = np.asarray(fun.map(X.size)(X.ravel()[None, :], Y.ravel()[None, :]), dtype=float)
        C = C.reshape(model.n_c, *X.shape)
        if len(model.subsystems) == 1:
            S = np.asarray(model.subsystems[0].S)
            region = np.full(X.shape, -1.0)
            signs = np.sign(C)
            for r, row in enumerate(S):
                inside = np.all(signs == row[:, None, None], axis=0)
                region[inside] = r
            region = np.ma.masked_less(region, 0)
            ax.contourf(
                X,
                Y,
                region,
                levels=np.arange(S.shape[0] + 1) - 0.5,
                colors=[region_color(r) for r in range(S.shape[0])],
                alpha=0.13,
                zorder=0,
            )
            handles += [
                Patch(color=region_color(r), alpha=0.3, label=cond)
                for r, cond in enumerate(_region_conditions(model))
            ]
        for j in range(model.n_c):
            if C[j].min() < 0 < C[j].max():
                cs = ax.contour(X, Y, C[j], levels=[0.0], colors="k", linewidths=1.3, zorder=1)
                cs.set_gid(f"surface:{j}")
        single = model.n_c == 1
        handles.append(
            Line2D(
                [],
                [],
                color="k",
                lw=1.3,
                label=f"switching surface $c{'' if single else '_j'}(x) = 0$",
            )
        )

    # The trajectory, coloured by the active region of each element.
    sets = active_sets(theta) if theta.size else []
    colored: dict[object, str] = {}
    elem = curve.element
    for n in range(len(sets)):
        sel = np.flatnonzero(elem == n)
        if sel.size == 0:
            continue
        # Include the element's left boundary (the last point of the previous one).
        sel = np.concatenate([[max(sel[0] - 1, 0)], sel])
        active = sorted(sets[n])
        key = active[0] if len(active) == 1 else "several"
        # Sliding: grey, wider than the (black) switching surface it runs on.
        color = region_color(key) if key != "several" else "0.55"
        ax.plot(
            curve.x[sel, i],
            curve.x[sel, k],
            color=color,
            lw=1.5 if key != "several" else 3.0,
            marker="o",
            ms=2.5,
            markevery=[len(sel) - 1],  # the element's right boundary
            zorder=3,
            gid=f"trajectory:{key}",
        )
        colored.setdefault(key, color)
    ax.plot(*curve.x[0, [i, k]], "o", color="k", ms=6, zorder=5)
    ax.plot(*curve.x[-1, [i, k]], "s", color="k", ms=6, zorder=5)
    for key, color in sorted(colored.items(), key=lambda kv: str(kv[0])):
        label = (
            rf"trajectory, $\theta_{{{key + 1}}}$ active"
            if key != "several"
            else "trajectory, sliding (several\nregions active)"
        )
        lw = 1.5 if key != "several" else 3.0
        handles.append(Line2D([], [], color=color, lw=lw, label=label))
    handles += [
        Line2D([], [], marker="o", color="k", ls="none", ms=6, label=f"start, $t = {t[0]:g}$"),
        Line2D([], [], marker="s", color="k", ls="none", ms=6, label=f"end, $t = {t[-1]:.4g}$"),
    ]
    names = _labels(None, curve.x.shape[1], "x", "state_labels")
    ax.set_xlabel(names[i])
    ax.set_ylabel(names[k])
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_title("phase plane", fontsize="medium")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.set_gid("phase_plane")
    ax.legend(
        handles=handles,
        fontsize="small",
        framealpha=0.85,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.12),
        ncol=1,
    )


def plot_phase_plane(
    result: SimResult,
    *,
    model: FilippovModel | None = None,
    exact: Callable[[float], np.ndarray] | None = None,
    states: tuple[int, int] = (0, 1),
    path: str | PathLike | None = None,
    title: str | None = None,
) -> Figure:
    """Plot a simulated trajectory in the plane of two states.

    The trajectory goes through the element boundaries (marked) and RK
    stage points, coloured by the active region of each element
    (`region_color`, as the weights in `plot_simulation`; black where
    several regions are active, i.e. sliding). With a ``model`` whose
    switching functions depend only on the two states, the switching
    surfaces ``c_j(x) = 0`` are drawn and, for a single subsystem, the
    regions are shaded in their colours.

    Parameters
    ----------
    result : SimResult
        Output of `fesd.simulate`.
    model : FilippovModel, optional
        The simulated model.
    exact : callable, optional
        Exact solution ``exact(t) -> ndarray of shape (n_x,)``, drawn as a
        wide light curve.
    states : (int, int)
        Indices of the states on the horizontal and vertical axes.
    path : str or path-like, optional
        Save the figure there, in the format of its extension (`SAVE_FORMATS`).
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        With one axis, the phase plane.
    """
    check_path(path)
    x = np.asarray(result.x, dtype=float)
    n_x = x.reshape(len(result.t), -1).shape[1]
    pair = _phase_pair(tuple(states), n_x)
    if model is not None and model.n_x != n_x:
        raise ValueError(f"model: has {model.n_x} states, the result {n_x}")
    fig, (ax,), _ = new_figure([6.4], managed=path is None, width=5.6)
    _draw_phase_plane(ax, result, _state_curve(result), model=model, exact=exact, states=pair)
    return finish_figure(fig, path, title, legend_axes=[ax])


# -- optimal control ----------------------------------------------------------------------


def _as_results(results: OcpResult | Mapping[str, OcpResult]) -> dict[str, OcpResult]:
    if isinstance(results, OcpResult):
        return {"solution": results}
    if not isinstance(results, Mapping) or not results:
        raise ValueError(
            "results: expected an OcpResult or a non-empty mapping of names to OcpResult"
        )
    out = {}
    for name, res in results.items():
        if not isinstance(res, OcpResult):
            raise ValueError(f"results[{name!r}]: expected an OcpResult, got {type(res).__name__}")
        out[str(name)] = res
    return out


def _check_index_map(given: Mapping | None, n: int, name: str) -> dict:
    if given is None:
        return {}
    out = {}
    for i, value in given.items():
        if not is_int(i) or not 0 <= i < n:
            raise ValueError(f"{name}: expected indices in [0, {n}), got {i!r}")
        out[int(i)] = value
    return out


def _check_bounds(given: Mapping | None, n: int, name: str) -> dict[int, tuple[float, float]]:
    out = {}
    for i, b in _check_index_map(given, n, name).items():
        try:
            lb, ub = (float(v) for v in b)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name}[{i}]: expected a pair (lower, upper), got {b!r}") from err
        if not lb <= ub:
            raise ValueError(f"{name}[{i}]: expected lower <= upper, got {b!r}")
        out[i] = (lb, ub)
    return out


def _draw_bounds(
    ax: Axes,
    bounds: dict[int, tuple[float, float]],
    indices: Sequence[int],
    names: Sequence[str],
    data_lo: float,
    data_hi: float,
) -> list:
    """Bound lines (shaded beyond) where they are near the data, and the y-limits.

    A bound farther than the data's own span from the data would squash the
    curves to a line: it is not drawn but named in the legend as off scale.
    Returns legend handles.
    """
    span = max(data_hi - data_lo, 1e-9 * max(abs(data_hi), 1.0))
    lo, hi = data_lo - 0.08 * span, data_hi + 0.08 * span
    groups: dict[tuple[float, float], list[int]] = {}
    for i in indices:
        if i in bounds:
            groups.setdefault(bounds[i], []).append(i)
    handles = []
    for (lb, ub), members in groups.items():
        who = ", ".join(names[i] for i in members)
        shown, off = [], []
        for b in (lb, ub):
            if math.isfinite(b) and data_lo - span <= b <= data_hi + span:
                shown.append(b)
                lo, hi = min(lo, b - 0.08 * span), max(hi, b + 0.08 * span)
            elif math.isfinite(b):
                off.append(b)
        for b in shown:
            ax.axhline(b, color="0.25", lw=1.0, ls=(0, (6, 2)), zorder=1, gid="bound")
        text = f"bounds of {who}: [{lb:g}, {ub:g}]"
        if off:
            text += " (" + ", ".join(f"{b:g}" for b in off) + " off scale)"
        handles.append(Line2D([], [], color="0.25", lw=1.0, ls=(0, (6, 2)), label=text))
        # Shade the infeasible side of each bound that is drawn.
        for b in shown:
            if b == lb:
                ax.axhspan(lo - span, b, color="0.5", alpha=0.12, lw=0, zorder=0)
            else:
                ax.axhspan(b, hi + span, color="0.5", alpha=0.12, lw=0, zorder=0)
    ax.set_ylim(lo, hi)
    return handles


def _objective_line(results: Mapping[str, OcpResult]) -> str:
    """The cost of each solution. Not called an optimum: a solver's point is a local
    solution of its discrete problem, which may be spurious (time stepping's are)."""
    parts = []
    for name, res in results.items():
        text = f"V = {res.cost:.8g}" if name == "solution" else f"{name} V = {res.cost:.8g}"
        parts.append(text if res.success else f"{text} (failed)")
    return "cost: " + ", ".join(parts)


def plot_ocp(
    results: OcpResult | Mapping[str, OcpResult],
    *,
    references: Mapping[str, ReferenceSolution] | None = None,
    model: FilippovModel | None = None,
    targets: Mapping[int, float] | None = None,
    state_bounds: Mapping[int, tuple[float, float]] | None = None,
    control_bounds: Mapping[int, tuple[float, float]] | None = None,
    state_groups: Sequence[tuple[str, Sequence[int]]] | None = None,
    state_labels: Sequence[str] | None = None,
    control_labels: Sequence[str] | None = None,
    switch_labels: Sequence[str] | None = None,
    path: str | PathLike | None = None,
    title: str | None = None,
    time_unit: str | None = None,
) -> Figure:
    """Plot one optimal control solution, or compare several on the same axes.

    Stacked axes over time, from the top:

    * the states, one axis per group of ``state_groups``: each method's
      discrete solution (line style of the method, colour of the state)
      through its element boundaries and RK stage points (marked; the
      collocation polynomial in between for a collocation method), the
      ``references`` as wide light curves, the terminal ``targets`` as stars
      and the ``state_bounds`` (see below);
    * the piecewise-constant controls of each method (stairs; left out
      without controls), with ``control_bounds``;
    * with ``references``: the distance ``max_i |x_i - x_ref,i|`` between each
      method's discrete solution and its reference at the computed points
      (log scale; values below `DISTANCE_FLOOR` are drawn there), and the
      terminal error ``max_i |x_ref,i(t_f) - target_i|`` in its legend;
    * the switch events, one row per method and per reference: a marker at
      each switch (kind: slide starts, slide ends, crossing) labelled with
      the switching function that changed (needs ``model``);
    * the length of every finite element per method (log scale when the
      lengths span more than a decade). Collapsed elements (``h <=
      COLLAPSED_RELATIVE * max h``) are not drawn as lengths but as
      crosses on the time axis, counted in the legend.

    Each method's switch times are vertical lines (its style) on all axes.
    Bounds near the data are dashed lines with the infeasible side shaded;
    bounds far outside it are named in the legend as off scale. The title
    gets a line with the objective value of each solution.

    Parameters
    ----------
    results : OcpResult or mapping of str to OcpResult
        One solution (named ``"solution"``), or solutions by method name
        (e.g. ``{"FESD": ..., "time stepping": ...}``) on the same horizon.
    references : mapping of str to ReferenceSolution, optional
        For some names of ``results``: the trajectory of that method's
        optimal controls in an independent integration
        (`fesd.gallery.ocp_examples.reference_resimulate`).
    model : FilippovModel, optional
        The model: needed to say which switching function changed.
    targets : mapping of int to float, optional
        Terminal values ``x_i(t_f)`` by state index.
    state_bounds, control_bounds : mapping of int to (float, float), optional
        Bounds by state / control index.
    state_groups : sequence of (str, sequence of int), optional
        One state axis per ``(y label, state indices)``; default one axis
        with all states.
    state_labels, control_labels, switch_labels : sequence of str, optional
        Legend labels (matplotlib mathtext allowed); default ``$x_{i}$``,
        ``$u_{i}$``, ``$c_{j}$``.
    path : str or path-like, optional
        Save the figure there, in the format of its extension (`SAVE_FORMATS`,
        dpi 120). The figure is then built with an Agg canvas and not
        registered with pyplot.
    title : str, optional
        First line of the figure title.
    time_unit : str, optional
        Unit of time for the labels of ``t`` and ``h``.

    Returns
    -------
    matplotlib.figure.Figure
        Axes in the order above; each has a ``gid``: ``"states:<k>"``,
        ``"controls"``, ``"distance"``, ``"events"``, ``"steps"``.

    Raises
    ------
    ValueError
        Naming the argument: unsupported extension of ``path``, results of
        different sizes, a reference or index that does not exist, wrong
        number of labels, bounds not ordered.

    Examples
    --------
    >>> from fesd.gallery.ocp_examples import compare_sliding_mode, sliding_mode_plot_data
    >>> rows = compare_sliding_mode()  # doctest: +SKIP
    >>> fig = plot_ocp(**sliding_mode_plot_data(rows), path="sm.png")  # doctest: +SKIP
    """
    check_path(path)
    results = _as_results(results)
    n_x, n_u = _sizes(results)
    references = dict(references or {})
    for name in references:
        if name not in results:
            raise ValueError(
                f"references: {name!r} is not a name of results ({', '.join(results)})"
            )
    if model is not None and model.n_x != n_x:
        raise ValueError(f"model: has {model.n_x} states, the results {n_x}")
    cmp = _Comparison(
        results=results,
        references=references,
        styles={name: _method_style(m) for m, name in enumerate(results)},
        curves={name: _state_curve(res) for name, res in results.items()},
        events={name: _discrete_events(res, model) for name, res in results.items()},
        ref_events={name: _reference_events(ref, model) for name, ref in references.items()},
        ref_samples={
            name: _sample(ref.state_at, 0.0, ref.t_final, [e.t for e in ref.events])
            for name, ref in references.items()
        },
        x_names=_labels(state_labels, n_x, "x", "state_labels"),
        u_names=_labels(control_labels, n_u, "u", "control_labels"),
        c_names=_switch_names(model, switch_labels),
        targets={i: float(v) for i, v in _check_index_map(targets, n_x, "targets").items()},
    )
    s_bounds = _check_bounds(state_bounds, n_x, "state_bounds")
    u_bounds = _check_bounds(control_bounds, n_u, "control_bounds")
    groups = _state_groups(state_groups, n_x)
    rows = cmp.event_rows()

    heights = [2.4] * len(groups)
    heights += [1.9] if n_u else []
    heights += [1.9] if references else []
    heights += [0.45 + 0.32 * len(rows)] if any(ev for _, ev in rows) else []
    fig, axes, _ = new_figure([*heights, 1.9], managed=path is None, width=10.0)
    panels = iter(axes)
    for g, (label, idx) in enumerate(groups):
        _draw_ocp_states(next(panels), cmp, g, label, idx, s_bounds)
    if n_u:
        _draw_controls(next(panels), cmp, n_x, u_bounds)
    if references:
        _draw_distance(next(panels), cmp)
    if any(ev for _, ev in rows):
        _draw_events(next(panels), cmp, rows)

    ax_h = next(panels)
    ax_h.set_gid("steps")
    _draw_steps(
        ax_h,
        [
            (cmp.label(name, "$h_n$"), name, res.t, res.h, *cmp.styles[name])
            for name, res in results.items()
        ],
        prefix=cmp.many,
    )
    ax_h.set_ylabel(_time_label("h", "step size", time_unit))
    ax_h.set_xlabel(_time_label("t", "time", time_unit))
    t0, t_end = cmp.horizon()
    ax_h.set_xlim(t0, t_end if t_end > t0 else t0 + 1.0)
    _legend(ax_h)

    for name in results:
        ls, color = cmp.styles[name]
        times = [e.t for e in cmp.events[name]]
        _mark_switches(axes, times, gid=f"switch:{name}", color=color, ls=ls, lw=0.8, alpha=0.55)
    for ax in axes:
        ax.grid(True, lw=0.4, alpha=0.5, axis="x" if ax.get_gid() == "events" else "both")
    objective = _objective_line(results)
    return finish_figure(fig, path, f"{title}\n{objective}" if title else objective)


@dataclass(frozen=True)
class _Comparison:
    """What the panels of `plot_ocp` share: solutions by name and how to draw them."""

    results: dict[str, OcpResult]
    references: dict[str, ReferenceSolution]
    styles: dict[str, tuple[str, str]]  # name -> (line style, colour)
    curves: dict[str, _Curve]
    events: dict[str, list[_Event]]
    ref_events: dict[str, list[_Event]]
    ref_samples: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (t, x) of the reference
    x_names: list[str]
    u_names: list[str]
    c_names: list[str] | None
    targets: dict[int, float]

    @property
    def many(self) -> bool:
        return len(self.results) > 1

    def by_method(self, idx: Sequence[int]) -> bool:
        """Whether the curves of a state axis showing states ``idx`` take each method's
        colour: one state of several methods would otherwise be one colour."""
        return self.many and len(idx) == 1

    def state_color(self, name: str, i: int, idx: Sequence[int]) -> str:
        return self.styles[name][1] if self.by_method(idx) else f"C{i % 10}"

    def label(self, name: str, single: str) -> str:
        """``name``, or ``single`` for the one unnamed solution."""
        return name if self.many or name != "solution" else single

    def horizon(self) -> tuple[float, float]:
        res = self.results.values()
        t_end = max(
            float(r.t_final) if np.isfinite(r.t_final) else float(np.asarray(r.t)[-1]) for r in res
        )
        return min(float(np.asarray(r.t)[0]) for r in res), t_end

    def event_rows(self) -> list[tuple[str, list[_Event]]]:
        """Rows of the events axis: each method, then its reference."""
        rows = []
        for name in self.results:
            rows.append((name, self.events[name]))
            if name in self.references:
                rows.append((f"{name}: reference", self.ref_events[name]))
        return rows

    def method_handles(self, colored: bool = False) -> list[Line2D]:
        """A legend entry per method: its line style (and with ``colored`` its colour)."""
        return [
            Line2D(
                [],
                [],
                color=self.styles[n][1] if colored else "0.3",
                ls=self.styles[n][0],
                lw=1.3,
                label=n,
            )
            for n in self.results
        ]

    def switch_handles(self) -> list[Line2D]:
        """A legend entry for the switch lines of each method that has switches."""
        return [
            Line2D(
                [],
                [],
                color=self.styles[n][1],
                ls=self.styles[n][0],
                lw=0.8,
                alpha=0.55,
                label=f"{n}: switch" if self.many else "switch",
            )
            for n in self.results
            if self.events[n]
        ]


def _sizes(results: Mapping[str, OcpResult]) -> tuple[int, int]:
    """``(n_x, n_u)``, the same for every result."""

    def sizes(res: OcpResult) -> tuple[int, int]:
        u = np.asarray(res.u, dtype=float)
        n_x = np.asarray(res.x).reshape(len(res.t), -1).shape[1]
        return n_x, (u.reshape(len(u), -1).shape[1] if u.size else 0)

    first = sizes(next(iter(results.values())))
    for name, res in results.items():
        if sizes(res) != first:
            raise ValueError(
                f"results[{name!r}]: expected {first[0]} states and {first[1]} controls "
                "like the first result"
            )
    return first


def _state_groups(given: Sequence[tuple[str, Sequence[int]]] | None, n_x: int):
    if given is None:
        return [("state", list(range(n_x)))]
    groups = []
    for label, idx in given:
        idx = [int(i) for i in idx]
        if not idx or not all(0 <= i < n_x for i in idx):
            raise ValueError(f"state_groups: expected indices in [0, {n_x}), got {idx}")
        groups.append((str(label), idx))
    return groups


def _draw_ocp_states(
    ax: Axes,
    cmp: _Comparison,
    g: int,
    label: str,
    idx: Sequence[int],
    bounds: dict[int, tuple[float, float]],
) -> None:
    """One state axis: references (wide, light), solutions, targets, bounds.

    Curves take the colour of their state, or with one state of several
    methods the colour of their method (`_Comparison.by_method`).
    """
    ax.set_gid(f"states:{g}")
    data = []
    for name, (ts, xs) in cmp.ref_samples.items():
        data.append(xs[:, idx])
        for i in idx:
            ax.plot(
                ts,
                xs[:, i],
                color=cmp.state_color(name, i, idx),
                lw=5,
                alpha=0.2,
                solid_capstyle="butt",
                zorder=1,
                gid=f"reference:{name}:{i}",
            )
    for name, curve in cmp.curves.items():
        data.append(curve.x[:, idx])
        for i in idx:
            ax.plot(
                curve.t,
                curve.x[:, i],
                color=cmp.state_color(name, i, idx),
                ls=cmp.styles[name][0],
                lw=1.3,
                marker="o",
                ms=2.2,
                markevery=curve.marks.tolist(),
                zorder=3,
                gid=f"state:{name}:{i}",
            )
    t_end = cmp.horizon()[1]
    here = [i for i in idx if i in cmp.targets]
    for i in here:
        ax.plot(
            t_end,
            cmp.targets[i],
            ls="none",
            marker="*",
            ms=12,
            color=f"C{i % 10}",
            mec="k",
            mew=0.7,
            zorder=5,
            clip_on=False,
            gid=f"target:{i}",
        )
    if here:
        data.append(np.array([cmp.targets[i] for i in here]))

    colored = cmp.by_method(idx)
    handles: list = []
    if colored:
        # The state is named by the legend's title, the methods by their colours.
        handles += cmp.method_handles(colored=True)
    else:
        handles += [Line2D([], [], color=f"C{i % 10}", lw=1.6, label=cmp.x_names[i]) for i in idx]
        if g == 0 and (cmp.many or cmp.references):
            handles += cmp.method_handles()
    if g == 0:
        handles += cmp.switch_handles()
    if g == 0 and cmp.references:
        handles.append(
            Line2D(
                [],
                [],
                color="0.4",
                lw=5,
                alpha=0.25,
                label="reference re-simulation\nof each method's controls",
            )
        )
    if here:
        handles.append(
            Line2D(
                [], [], ls="none", marker="*", ms=10, color="0.6", mec="k", label="target at $t_f$"
            )
        )
    lo = min(float(np.min(d)) for d in data)
    hi = max(float(np.max(d)) for d in data)
    handles += _draw_bounds(ax, bounds, idx, cmp.x_names, lo, hi)
    ax.set_ylabel(label)
    _legend(ax, handles, title=cmp.x_names[idx[0]] if colored else None, title_fontsize="small")


def _draw_controls(
    ax: Axes, cmp: _Comparison, n_x: int, bounds: dict[int, tuple[float, float]]
) -> None:
    """Piecewise-constant controls of every method (colour after the states', or with
    one control of several methods the colour of the method, as for the states)."""
    ax.set_gid("controls")
    n_u = len(cmp.u_names)
    colored = cmp.by_method(range(n_u))
    lo, hi = math.inf, -math.inf
    for name, res in cmp.results.items():
        u = np.asarray(res.u, dtype=float).reshape(len(res.u), -1)
        for j in range(n_u):
            ax.stairs(
                u[:, j],
                res.t_controls,
                color=cmp.styles[name][1] if colored else f"C{(n_x + j) % 10}",
                ls=cmp.styles[name][0],
                lw=1.4,
                baseline=None,
                gid=f"control:{name}:{j}",
            )
        lo, hi = min(lo, float(u.min())), max(hi, float(u.max()))
    if colored:
        handles: list = cmp.method_handles(colored=True)
    else:
        handles = [
            Line2D([], [], color=f"C{(n_x + j) % 10}", lw=1.6, label=cmp.u_names[j])
            for j in range(n_u)
        ]
        if cmp.many:
            handles += cmp.method_handles()
    handles += _draw_bounds(ax, bounds, range(n_u), cmp.u_names, lo, hi)
    ax.set_ylabel("control")
    _legend(ax, handles, title=cmp.u_names[0] if colored else None, title_fontsize="small")


def _draw_distance(ax: Axes, cmp: _Comparison) -> None:
    """``max_i |x_i - x_ref,i|`` at each method's computed points (log scale)."""
    ax.set_gid("distance")
    for name, ref in cmp.references.items():
        ls, color = cmp.styles[name]
        curve = cmp.curves[name]
        tp = curve.t_points
        dist = np.max(np.abs(curve.x_points - _reference_state(ref, tp)), axis=1)
        label = name
        if cmp.targets:
            err = max(abs(float(ref.x_final[i]) - v) for i, v in cmp.targets.items())
            label += f"\nterminal error {err:.1e}"
        ax.plot(
            tp,
            np.maximum(dist, DISTANCE_FLOOR),
            color=color,
            ls=ls,
            lw=1.2,
            marker="o",
            ms=2.2,
            label=label,
            gid=f"distance:{name}",
        )
    ax.set_yscale("log")
    ax.set_ylim(DISTANCE_FLOOR / 3, max(ax.get_ylim()[1], 10 * DISTANCE_FLOOR))
    ax.set_ylabel("distance to\nreference\n" + r"$\max_i |x_i - x_{\mathrm{ref},i}|$")
    _legend(ax, title="discrete solution\nvs its reference", title_fontsize="small")


def _draw_events(ax: Axes, cmp: _Comparison, rows: list[tuple[str, list[_Event]]]) -> None:
    """One row of switch markers per method and reference (kind: marker, function: colour)."""
    ax.set_gid("events")
    kinds, funs = set(), set()
    for r, (row_name, evs) in enumerate(rows):
        y = len(rows) - 1 - r
        for e in evs:
            fun, kind = e.changes[0] if e.changes else (None, None)
            kinds.add(kind)
            funs.add(fun)
            color = SWITCH_COLORS[fun % len(SWITCH_COLORS)] if fun is not None else "0.2"
            ax.plot(
                e.t,
                y,
                ls="none",
                marker=_KIND_MARKERS.get(kind, "o"),
                ms=6,
                color=color,
                mec="k",
                mew=0.5,
                clip_on=False,
                gid=f"event:{row_name}",
            )
            text = _event_text(e, cmp.c_names)
            if text:
                ax.annotate(
                    text,
                    (e.t, y),
                    xytext=(4, 3),
                    textcoords="offset points",
                    fontsize="x-small",
                    color=color,
                    gid=f"event-label:{row_name}",
                )
    ax.set_yticks(range(len(rows)), [name for name, _ in rows][::-1], fontsize="small")
    ax.set_ylim(-0.7, len(rows) - 0.3)
    ax.set_ylabel("switches")
    handles: list = [
        Line2D(
            [], [], ls="none", marker=_KIND_MARKERS[kd], color="0.6", mec="k", mew=0.5, label=text
        )
        for kd, text in _KIND_NAMES.items()
        if kd in kinds
    ]
    if cmp.c_names is not None:
        handles += [
            Patch(color=SWITCH_COLORS[j % len(SWITCH_COLORS)], label=f"{cmp.c_names[j]} changed")
            for j in sorted(f for f in funs if f is not None)
        ]
    _legend(ax, handles)
