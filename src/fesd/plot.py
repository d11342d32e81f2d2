"""Matplotlib helpers for FESD results.

Figures are built without touching global pyplot state when they are only
saved (``path`` given): they get a non-interactive Agg canvas, so scripts and
the command line never open windows or accumulate open figures. Without a
``path`` the figure is created through `matplotlib.pyplot`, so that
``plt.show()`` displays it.

Helpers prefixed with ``_`` (figure creation, switch-time markers, saving)
are shared by all plot functions of this module.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from os import PathLike

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from fesd.results import SimResult

__all__ = ["plot_simulation"]

#: Resolution of saved PNG files.
DPI = 120

#: Number of points at which an exact solution is sampled.
N_EXACT = 1000

_SWITCH_STYLE = {"color": "0.45", "linestyle": "--", "linewidth": 0.9, "zorder": 0}


def _new_figure(n_axes: int, *, managed: bool, height: float = 2.3) -> tuple[Figure, list[Axes]]:
    """A figure with ``n_axes`` stacked axes sharing the time axis.

    ``managed=True`` creates it with pyplot (shown by ``plt.show()``);
    otherwise it is a free-standing figure with an Agg canvas.
    """
    size = (7.5, 1.2 + height * n_axes)
    if managed:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=size)
    else:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fig = Figure(figsize=size)
        FigureCanvasAgg(fig)
    axes = fig.subplots(n_axes, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _mark_switches(axes: Sequence[Axes], switch_times: np.ndarray) -> None:
    """Vertical dashed lines at ``switch_times`` on every axis (legend entry on the first)."""
    for i, ax in enumerate(axes):
        for k, ts in enumerate(np.asarray(switch_times, dtype=float).ravel()):
            label = "switch" if i == 0 and k == 0 else None
            ax.axvline(ts, label=label, **_SWITCH_STYLE)


def _time_label(symbol: str, name: str, time_unit: str | None) -> str:
    unit = f" [{time_unit}]" if time_unit else ""
    return f"{name} ${symbol}${unit}"


def _finish(fig: Figure, path: str | PathLike | None, title: str | None) -> Figure:
    """Title, tight layout and, if ``path`` is given, save as PNG."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, format="png", dpi=DPI)
    return fig


def plot_simulation(
    result: SimResult,
    *,
    exact: Callable[[float], np.ndarray] | None = None,
    path: str | PathLike | None = None,
    title: str | None = None,
    time_unit: str | None = None,
) -> Figure:
    """Plot states, step sizes and Filippov weights of a simulation.

    Three stacked axes over time: the states at the element boundaries
    (markers), the step size of every finite element (stairs) and, per
    region, the largest Filippov weight over the stages of each element
    (stairs). The detected switch times are dashed vertical lines on all
    axes.

    Parameters
    ----------
    result : SimResult
        Output of `fesd.simulate`.
    exact : callable, optional
        Exact solution ``exact(t) -> ndarray of shape (n_x,)``, drawn as a
        wide light curve under each state, sampled at 1000 points of
        ``[0, result.t[-1]]``.
    path : str or path-like, optional
        Save the figure there as PNG (dpi 120). The figure is then built
        with an Agg canvas and not registered with pyplot.
    title : str, optional
        Figure title.
    time_unit : str, optional
        Unit of time (e.g. ``"s"``) for the labels of ``t`` and ``h``;
        the built-in systems are dimensionless, so none by default.

    Returns
    -------
    matplotlib.figure.Figure
        The figure, with three axes: states, step sizes, weights.

    Examples
    --------
    >>> from fesd import simulate
    >>> from fesd.systems import system
    >>> b = system("crossing")
    >>> res = simulate(b.model, b.x0, b.t_final, 20)
    >>> fig = plot_simulation(res, exact=b.exact, path="crossing.png")  # doctest: +SKIP
    """
    t = np.asarray(result.t, dtype=float)
    x = np.asarray(result.x, dtype=float).reshape(len(t), -1)
    h = np.asarray(result.h, dtype=float)
    theta = np.asarray(result.theta, dtype=float)
    n_x = x.shape[1]

    fig, (ax_x, ax_h, ax_th) = _new_figure(3, managed=path is None)

    # States at the element boundaries, over the exact solution.
    colors = [f"C{i % 10}" for i in range(n_x)]
    sub = (lambda i: f"$x_{{{i + 1}}}$") if n_x > 1 else (lambda i: "$x$")
    if exact is not None and t[-1] > t[0]:
        ts = np.linspace(t[0], t[-1], N_EXACT)
        xs = np.array([np.asarray(exact(float(s)), dtype=float).ravel() for s in ts])
        for i in range(n_x):
            ax_x.plot(
                ts, xs[:, i], color=colors[i], lw=4, alpha=0.25, solid_capstyle="butt", zorder=1
            )
        # One legend entry for all exact curves.
        ax_x.plot([], [], color="0.3", lw=4, alpha=0.25, label="exact")
    for i in range(n_x):
        ax_x.plot(t, x[:, i], color=colors[i], lw=1.0, marker="o", ms=2.5, label=sub(i), zorder=2)
    ax_x.set_ylabel("state $x$")

    # Step sizes: one stair per element.
    if h.size:
        ax_h.stairs(h, t, color="0.15", lw=1.2, label="$h_n$", baseline=None)
        lo, hi = h.min(), h.max()
        pad = max(0.1 * (hi - lo), 0.05 * hi)
        ax_h.set_ylim(max(lo - pad, 0.0), hi + pad)
    ax_h.set_ylabel(_time_label("h", "step size", time_unit))

    # Filippov weights: largest stage value per element and region.
    if theta.size:
        th_max = theta.max(axis=1)
        n_th = th_max.shape[1]
        for j in range(n_th):
            ax_th.stairs(
                th_max[:, j],
                t,
                color=f"C{(n_x + j) % 10}",
                lw=1.2,
                baseline=None,
                label=rf"$\theta_{{{j + 1}}}$",
            )
    ax_th.set_ylim(-0.05, 1.05)
    ax_th.set_ylabel(r"Filippov weight $\theta$")
    ax_th.set_xlabel(_time_label("t", "time", time_unit))
    ax_th.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)

    axes = (ax_x, ax_h, ax_th)
    _mark_switches(axes, result.switch_times)
    for ax in axes:
        ax.grid(True, lw=0.4, alpha=0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(
                loc="best",
                fontsize="small",
                framealpha=0.85,
                title="max over stages" if ax is ax_th else None,
                title_fontsize="small",
            )
    return _finish(fig, path, title)
