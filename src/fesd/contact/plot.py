"""Plots of contact simulations and optimal control solutions in physical time (the plot layer).

`plot_contact` draws a `ContactSimResult` or `ContactOcpResult`: the
configuration and the velocity against physical time (the velocity jumps at
impacts), every impact as a vertical line, the contact phases of every
contact as shaded bands (free unshaded, sliding and sticking in their
colours), and the clock against numerical time, flat where it froze.
Artists carry a ``gid`` (``"q<i>"``, ``"v<i>"``, ``"clock"``, ``"impact"``,
``"phase-<kind>"``) so tests find them.
"""

from __future__ import annotations

from os import PathLike

from matplotlib.figure import Figure

from fesd.contact.ocp import ContactOcpResult
from fesd.contact.simulate import ContactSimResult
from fesd.plot import check_path, finish_figure, new_figure

__all__ = ["PHASE_COLORS", "plot_contact"]

#: Shading of the contact phases (free motion is not shaded).
PHASE_COLORS = {"sliding": (0.2, 0.5, 0.9, 0.15), "sticking": (0.9, 0.4, 0.1, 0.2)}


def plot_contact(
    result: ContactSimResult | ContactOcpResult,
    path: str | PathLike | None = None,
    *,
    title: str | None = None,
) -> Figure:
    """Configuration, velocity and clock of a contact result.

    Parameters
    ----------
    result : ContactSimResult or ContactOcpResult
    path : str or path-like, optional
        Save the figure there (format from the extension) on an Agg canvas;
        without it the figure is made by pyplot (``plt.show()`` displays it).
    title : str, optional

    Returns
    -------
    Figure
    """
    if not isinstance(result, (ContactSimResult, ContactOcpResult)):
        raise ValueError(
            f"result: expected a ContactSimResult or ContactOcpResult, got {type(result).__name__}"
        )
    check_path(path)
    fig, (ax_q, ax_v), _ = new_figure([2.2, 2.2], managed=path is None)
    t, q, v = result.t, result.q, result.v
    for i in range(q.shape[1]):
        ax_q.plot(t, q[:, i], color=f"C{i}", gid=f"q{i}", label=f"$q_{i}$")
        ax_v.plot(t, v[:, i], color=f"C{i}", gid=f"v{i}", label=f"$v_{i}$")
    for imp in result.impacts:
        for ax in (ax_q, ax_v):
            ax.axvline(imp.t, color="0.5", lw=0.8, ls=":", gid="impact")
    for ph in result.phases:
        if ph.kind in PHASE_COLORS:
            ax_q.axvspan(ph.t_start, ph.t_end, color=PHASE_COLORS[ph.kind], gid=f"phase-{ph.kind}")
    ax_q.set_ylabel("configuration $q$")
    ax_v.set_ylabel("velocity $v$")
    ax_v.set_xlabel("physical time $t$")
    ax_q.legend(loc="best", fontsize="small")
    ax_v.legend(loc="best", fontsize="small")
    inset = ax_q.inset_axes((0.72, 0.6, 0.26, 0.34))
    inset.plot(result.tau, t, color="k", lw=1.0, gid="clock")
    inset.set_xlabel(r"$\tau$", fontsize="x-small", labelpad=0)
    inset.set_ylabel("$t$", fontsize="x-small", labelpad=0)
    inset.tick_params(labelsize="xx-small")
    inset.set_title("clock", fontsize="x-small", pad=2)
    return finish_figure(fig, path, title or "contact model in physical time")
