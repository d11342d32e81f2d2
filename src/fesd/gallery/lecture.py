"""The lecture's experiments as a runnable gallery (``fesd lecture <name> [--out DIR]``).

Lecture 6 of the 2023 summer school on nonsmooth optimal control (Diehl and
Nurkanović, "Finite Elements with Switch Detection for Filippov Systems")
argues its case with a handful of numerical experiments. Each function
below redoes one of them with fesd and returns an `Experiment`: the
numbers behind the figure (also printed by the command line) and the PNG it
wrote. Their defaults are the lecture's settings; smaller arguments give the
fast variants the tests run. `docs/lecture.md` shows every figure.

Exact references are used wherever they exist: the closed-form value
function of the Stewart–Anitescu problem (`fesd.gallery.ocp_examples`), the exact
spiral solution (`fesd.systems`), a closed form for the order-loss example,
and the independent event-driven integrator `fesd.reference` for optimal
controls. Nothing here is imported by the rest of fesd.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from fesd.gallery.ocp_examples import (
    SA_T_FINAL,
    SA_X_TARGET,
    V_STAR,
    X0_STAR,
    stewart_anitescu_model,
    stewart_anitescu_ocp,
    stewart_anitescu_value,
)
from fesd.model import FilippovModel
from fesd.reformulation import StewartReformulation
from fesd.results import OcpResult, SimResult
from fesd.rk import tableau
from fesd.simulation import simulate

if TYPE_CHECKING:  # Matplotlib is imported on first use (see _Figure)
    from matplotlib.figure import Figure

__all__ = [
    "EXPERIMENTS",
    "MIDPOINT",
    "ORDER_FLOOR",
    "ORDER_LOSS_CONSTANTS",
    "ORDER_NOTES",
    "ORDER_SCHEMES",
    "Experiment",
    "collocation_curve",
    "count_local_minima",
    "fesd_value_function",
    "fitted_order",
    "integration_order",
    "multipliers",
    "ocp_benchmark",
    "order_loss",
    "order_loss_exact",
    "order_loss_model",
    "order_sweep",
    "run",
    "smoothed_value",
    "smoothing",
    "step_equilibration",
    "stewart_anitescu_dvalue",
    "switch_indicator",
    "time_stepping_value",
    "value_function",
]

#: The midpoint rule: Gauss–Legendre with one stage.
MIDPOINT: dict[str, Any] = {"scheme": "gauss_legendre", "n_stages": 1}


@dataclass(frozen=True)
class Experiment:
    """What one experiment computed.

    Attributes
    ----------
    name : str
        Its name on the command line.
    title : str
    numbers : dict
        The numbers behind the figure (arrays, tables, fitted values).
    lines : list of str
        The same, as printed by ``fesd lecture``.
    figure : Path or None
        The PNG written (None when called with ``out=None``).
    seconds : float
        Wall-clock time it took.
    """

    name: str
    title: str
    numbers: dict
    lines: list[str]
    figure: Path | None
    seconds: float = 0.0

    def report(self) -> str:
        head = f"== {self.name}: {self.title}"
        tail = [f"figure: {self.figure}"] if self.figure is not None else []
        return "\n".join([head, *self.lines, *tail])


@dataclass
class _Figure:
    """A free-standing Matplotlib figure (Agg canvas, no pyplot state).

    Matplotlib is imported here, not with the module, so that the command
    line can list the experiments without loading it.
    """

    rows: int
    cols: int
    size: tuple[float, float]
    width_ratios: Sequence[float] | None = None
    fig: Figure = field(init=False)
    axes: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.fig = Figure(figsize=self.size, layout="constrained")
        FigureCanvasAgg(self.fig)
        self.axes = self.fig.subplots(
            self.rows, self.cols, squeeze=False, width_ratios=self.width_ratios
        )

    def save(self, out: Path | None, name: str, title: str) -> Path | None:
        from fesd.plot import DPI

        self.fig.suptitle(title)
        for ax in self.axes.ravel():
            if ax.axison:
                ax.grid(True, lw=0.4, alpha=0.5)
        if out is None:
            return None
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{name}.png"
        self.fig.savefig(path, dpi=DPI)
        return path


def _out_dir(out: str | Path | None) -> Path | None:
    return None if out is None else Path(out)


def count_local_minima(values: np.ndarray) -> int:
    """Strict interior local minima of a sampled curve (``v[i-1] > v[i] < v[i+1]``)."""
    v = np.asarray(values, dtype=float)
    return int(np.count_nonzero((v[1:-1] < v[:-2]) & (v[1:-1] < v[2:])))


def stewart_anitescu_dvalue(x0: float) -> float:
    """``dV/dx0`` of `fesd.gallery.ocp_examples.stewart_anitescu_value` (closed form)."""
    if not -6.0 <= x0 < 0.0:
        raise ValueError(f"x0: expected a value in [-6, 0), got {x0!r}")
    return -(x0**2) / 3.0 + (2.0 + x0 / 3.0) ** 2 / 3.0 + 2.0 * (1.0 + x0) / 9.0


def value_function(
    x0s: Sequence[float] | np.ndarray,
    step: float,
    *,
    fesd: bool,
    scheme: str = "gauss_legendre",
    n_stages: int = 1,
    n_elements: int | None = None,
    derivative: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The discrete Stewart–Anitescu cost ``V_h(x0)`` by `fesd.simulate`, and ``dV_h/dx0``.

    ``V_h = sum_n h_n sum_i b_i x_{n,i}^2 + (x_N - 5/3)^2``, the RK
    quadrature of the OCP's Lagrange term (as `fesd.Ocp` writes it) along
    the simulated trajectory. Standard time stepping has one element per
    step of length ``step``; FESD ``n_elements`` (default 2) per step, of
    nominal length ``step``. ``derivative``: also ``dV_h/dx0`` from the
    exact sensitivities of the discrete map (``simulate(...,
    sensitivities=True)``), else None.
    """
    n_el = (2 if n_elements is None else n_elements) if fesd else 1
    n_steps = round(SA_T_FINAL / (step * n_el))
    if not math.isclose(n_steps * n_el * step, SA_T_FINAL, rel_tol=1e-9):
        raise ValueError(f"step: {SA_T_FINAL} is not a multiple of {step} * {n_el}")
    b = np.asarray(tableau(scheme, n_stages).b, dtype=float)
    model = stewart_anitescu_model()
    V = np.empty(len(x0s))
    dV = np.empty(len(x0s)) if derivative else None
    for k, x0 in enumerate(x0s):
        r = simulate(
            model,
            [float(x0)],
            SA_T_FINAL,
            n_steps,
            scheme=scheme,
            n_stages=n_stages,
            n_elements=n_el,
            fesd=fesd,
            sensitivities=derivative,
        )
        if not r.success:
            raise RuntimeError(f"simulation from x0 = {x0} failed: {r.message}")
        xs, xN = r.x_stages[:, :, 0], r.x[-1, 0]
        V[k] = r.h @ (xs**2 @ b) + (xN - SA_X_TARGET) ** 2
        if dV is not None:
            s = r.sensitivities
            if s is None:  # asked for: simulate gives them with sensitivities=True
                raise RuntimeError(f"simulation from x0 = {x0}: no sensitivities")
            dxs = s.dx_stages_dx0[:, :, 0, 0]
            dV[k] = (
                s.dh_dx0[:, 0] @ (xs**2 @ b)
                + r.h @ ((2.0 * xs * dxs) @ b)
                + 2.0 * (xN - SA_X_TARGET) * s.dx_dx0[-1, 0, 0]
            )
    return V, dV


def _exact_values(x0s: np.ndarray) -> np.ndarray:
    return np.array([stewart_anitescu_value(float(x)) for x in x0s])


# -- 1. time stepping on the Stewart–Anitescu OCP -----------------------------


def time_stepping_value(
    out: str | Path | None = ".",
    *,
    steps: Sequence[float] = (0.2, 0.1, 0.04, 0.02, 0.01),
    n_points: int = 301,
) -> Experiment:
    """``V_h(x0)`` on ``[-2, -1]`` with the midpoint rule (standard time stepping).

    Against the exact ``V``: artificial local minima, and a smaller step
    does not remove them (the lecture's "decreasing the step size might
    worsen the situation").
    """
    name, title = "time-stepping", "Time stepping (midpoint rule) on the Stewart–Anitescu OCP"
    x0s = np.linspace(-2.0, -1.0, n_points)
    exact = _exact_values(x0s)
    rows, curves = [], {}
    for h in steps:
        V, _ = value_function(x0s, h, fesd=False, **MIDPOINT)
        curves[h] = V
        i = int(np.argmin(V))
        rows.append(
            {
                "h": h,
                "local_minima": count_local_minima(V),
                "argmin": float(x0s[i]),
                "min": float(V[i]),
                "max_error": float(np.max(np.abs(V - exact))),
            }
        )
    fig = _Figure(1, 3, (13.0, 4.3))
    ax, ax_min, ax_err = fig.axes[0]
    ax.plot(x0s, exact, color="k", lw=2.2, label="exact $V$")
    for k, h in enumerate(steps):
        ax.plot(x0s, curves[h], color=f"C{k}", lw=1.1, label=f"$h = {h:g}$")
    ax.plot([X0_STAR], [V_STAR], "k*", ms=11, label="exact optimum $x_0^*$")
    ax.set_xlabel("initial state $x_0$")
    ax.set_ylabel("objective $V_h(x_0)$")
    ax.set_title("value function of the discretised OCP")
    ax.legend(fontsize="small", ncol=2)
    hs = np.array([r["h"] for r in rows])
    ax_min.semilogx(hs, [r["local_minima"] for r in rows], "o-", color="C3")
    ax_min.set_xlabel("step size $h$")
    ax_min.set_ylabel("strict local minima of $V_h$ on $[-2, -1]$")
    ax_min.set_title("spurious minima")
    ax_min.invert_xaxis()
    errs = np.array([r["max_error"] for r in rows])
    ax_err.loglog(hs, errs, "o-", color="C0", label=r"$\max |V_h - V|$")
    ax_err.loglog(hs, errs[0] * hs / hs[0], "--", color="0.5", label="slope 1: $O(h)$")
    ax_err.set_xlabel("step size $h$")
    ax_err.set_ylabel("largest error on $[-2, -1]$")
    ax_err.set_title("accuracy")
    ax_err.invert_xaxis()
    ax_err.legend(fontsize="small")
    path = fig.save(_out_dir(out), name, title)
    lines = [
        f"V_h(x0) on [-2, -1] at {n_points} points, midpoint rule (gauss_legendre n_s = 1), "
        "standard time stepping; exact x0* = "
        f"{X0_STAR:.10f}, V* = {V_STAR:.10f}",
        f"  {'h':>6}  {'N':>4}  {'strict local minima':>19}  {'argmin x0':>10}  "
        f"{'min V_h':>10}  {'max |V_h - V|':>13}",
    ]
    for r in rows:
        lines.append(
            f"  {r['h']:>6g}  {round(SA_T_FINAL / r['h']):>4d}  {r['local_minima']:>19d}  "
            f"{r['argmin']:>10.4f}  {r['min']:>10.6f}  {r['max_error']:>13.2e}"
        )
    numbers = {"x0": x0s, "exact": exact, "values": curves, "rows": rows}
    return Experiment(name, title, numbers, lines, path)


# -- 2. smoothing -------------------------------------------------------------


def smoothed_value(x0s: np.ndarray, step: float, sigma: float) -> np.ndarray:
    """``V_sigma(x0)`` of ``xdot = 2 - tanh(x / sigma)`` with the midpoint rule.

    The smooth ODE needs no complementarity: each midpoint stage
    ``y = x_n + (h/2)(2 - tanh(y/sigma))`` is one scalar equation with a
    monotone left side (derivative >= 1), solved for all ``x0`` at once by
    Newton's method safeguarded by bisection on its bracket
    ``[x_n + h/2, x_n + 3h/2]`` (``tanh`` lies in ``[-1, 1]``).
    """
    x = np.asarray(x0s, dtype=float).copy()
    n_steps = round(SA_T_FINAL / step)
    cost = np.zeros_like(x)
    for _ in range(n_steps):
        lo, hi = x + 0.5 * step, x + 1.5 * step
        y = x + step
        for _ in range(200):
            t = np.tanh(y / sigma)
            F = y - x - 0.5 * step * (2.0 - t)
            lo = np.where(F < 0, y, lo)
            hi = np.where(F > 0, y, hi)
            y_new = y - F / (1.0 + 0.5 * step * (1.0 - t**2) / sigma)
            outside = (y_new <= lo) | (y_new >= hi)
            y_new = np.where(outside, 0.5 * (lo + hi), y_new)
            if np.max(np.abs(y_new - y)) <= 1e-15 * max(1.0, float(np.max(np.abs(y)))):
                y = y_new
                break
            y = y_new
        cost += step * y**2
        x = 2.0 * y - x  # x_{n+1} = x_n + h v with h v / 2 = y - x_n
    return cost + (x - SA_X_TARGET) ** 2


def smoothing(
    out: str | Path | None = ".",
    *,
    steps: Sequence[float] = (0.05, 0.025),
    sigmas: Sequence[float] = (0.1, 0.05, 0.025, 0.0125, 0.00625),
    n_points: int = 301,
) -> Experiment:
    """``V_sigma(x0)`` with ``tanh(x / sigma)`` and the midpoint rule, next to nonsmooth
    time stepping at the same step: when ``h >> sigma`` the two coincide."""
    name, title = "smoothing", "Smoothing sign(x) by tanh(x/σ), midpoint rule"
    x0s = np.linspace(-2.0, -1.0, n_points)
    exact = _exact_values(x0s)
    fig = _Figure(1, len(steps), (5.6 * len(steps), 4.4))
    rows = []
    curves: dict[tuple[float, float], np.ndarray] = {}
    nonsmooth: dict[float, np.ndarray] = {}
    for j, h in enumerate(steps):
        ax = fig.axes[0, j]
        V_ts, _ = value_function(x0s, h, fesd=False, **MIDPOINT)
        nonsmooth[h] = V_ts
        ax.plot(x0s, exact, color="k", lw=2.2, label="exact $V$ (nonsmooth)")
        ax.plot(x0s, V_ts, color="0.55", lw=3.0, alpha=0.6, label="nonsmooth time stepping")
        for k, sigma in enumerate(sigmas):
            V = smoothed_value(x0s, h, sigma)
            curves[(h, sigma)] = V
            i = int(np.argmin(V))
            rows.append(
                {
                    "h": h,
                    "sigma": sigma,
                    "h_over_sigma": h / sigma,
                    "local_minima": count_local_minima(V),
                    "argmin": float(x0s[i]),
                    "from_exact": float(np.max(np.abs(V - exact))),
                    "from_time_stepping": float(np.max(np.abs(V - V_ts))),
                }
            )
            ax.plot(x0s, V, color=f"C{k}", lw=1.1, label=rf"$\sigma = {sigma:g}$")
        ax.set_title(f"$h = {h:g}$ ($N = {round(SA_T_FINAL / h)}$)")
        ax.set_xlabel("initial state $x_0$")
        ax.set_ylabel(r"objective $V_\sigma(x_0)$")
        ax.legend(fontsize="small")
    path = fig.save(_out_dir(out), name, title)
    lines = [
        f"V_sigma(x0) on [-2, -1] at {n_points} points, xdot = 2 - tanh(x/sigma), midpoint rule;"
        " 'from TS': max |V_sigma - V_h| against nonsmooth time stepping at the same h",
        f"  {'h':>6}  {'sigma':>8}  {'h/sigma':>7}  {'local minima':>12}  {'argmin x0':>10}  "
        f"{'max |V_s - V|':>13}  {'from TS':>9}",
    ]
    for r in rows:
        lines.append(
            f"  {r['h']:>6g}  {r['sigma']:>8g}  {r['h_over_sigma']:>7.1f}  {r['local_minima']:>12d}"
            f"  {r['argmin']:>10.4f}  {r['from_exact']:>13.2e}  {r['from_time_stepping']:>9.2e}"
        )
    for h in steps:
        lines.append(
            f"  nonsmooth time stepping, h = {h:g}: {count_local_minima(nonsmooth[h])} strict "
            "local minima"
        )
    numbers = {"x0": x0s, "exact": exact, "values": curves, "time_stepping": nonsmooth}
    numbers["rows"] = rows
    return Experiment(name, title, numbers, lines, path)


# -- 3. FESD on the Stewart–Anitescu OCP ---------------------------------------


def _exact_trajectory(x0: float) -> Callable[[float], np.ndarray]:
    """The exact Stewart–Anitescu trajectory from ``x0 < 0`` (an OCP initial guess)."""
    t_s = -x0 / 3.0
    return lambda t: np.array([x0 + 3.0 * t if t < t_s else t - t_s])


def _ocp_from_guesses(
    method: str, guesses: Sequence[float] | np.ndarray, sigma_0: float, step: float, **scheme
) -> list[dict]:
    """Solve the Stewart–Anitescu OCP (one interval of ``2 / step`` elements) from each guess.

    Each guess is the exact trajectory from ``x0 = guess``, so that the
    solver starts where that initial value lies on the value function.
    """
    ocp = stewart_anitescu_ocp(method, n_elements=round(SA_T_FINAL / step), **scheme)
    rows = []
    for g in guesses:
        res = ocp.solve(x_guess=_exact_trajectory(float(g)), sigma_0=sigma_0)
        rows.append(
            {
                "guess": float(g),
                "x0": float(res.x0[0]),
                "cost": res.cost,
                "status": res.status,
                "seconds": res.solve_time,
            }
        )
    return rows


def fesd_value_function(
    out: str | Path | None = ".",
    *,
    step: float = 0.1,
    n_points: int = 200,
    n_guesses: int = 11,
    sigmas: Sequence[float] = (1.0, 1e-3),
    scheme: str = "gauss_legendre",
    n_stages: int = 2,
) -> Experiment:
    """FESD on the Stewart–Anitescu OCP: ``V(x0)`` and ``dV/dx0`` match the exact ones.

    FESD and standard time stepping with the same Runge–Kutta method
    (default Gauss–Legendre with 2 stages, exact for this problem once the
    switch is on an element boundary) at nominal step ``step``:
    ``V_h(x0)`` and its derivative from the exact sensitivities of the
    discrete map, against the closed forms; then the OCP solved from
    ``n_guesses`` initial guesses in ``[-2, -1]``, once with the default
    homotopy (``sigma_0 = 1``) and once started almost at exact
    complementarity (``sigma_0 = 1e-3``).
    """
    name, title = "fesd-value", "FESD on the Stewart–Anitescu OCP: value function and derivative"
    # n_points = 200 keeps the grid away from x0 = -1.2 and -1.8, where the switch
    # falls exactly on a simulation step boundary (a kink of the discrete map).
    x0s = np.linspace(-2.0, -1.0, n_points)
    exact = _exact_values(x0s)
    d_exact = np.array([stewart_anitescu_dvalue(float(x)) for x in x0s])
    rk: dict[str, Any] = {"scheme": scheme, "n_stages": n_stages}
    V_f, dV_f = value_function(x0s, step, fesd=True, derivative=True, **rk)
    V_t, dV_t = value_function(x0s, step, fesd=False, derivative=True, **rk)
    guesses = np.linspace(-2.0, -1.0, n_guesses)
    ocp_rows = {
        (method, s0): _ocp_from_guesses(method, guesses, s0, step, **rk)
        for method in ("fesd", "time_stepping")
        for s0 in sigmas
    }

    fig = _Figure(1, 3, (14.0, 4.4))
    ax_v, ax_d, ax_o = fig.axes[0]
    ax_v.plot(x0s, exact, color="k", lw=4.0, alpha=0.35, label="exact $V$")
    ax_v.plot(x0s, V_t, color="C1", lw=1.1, label="time stepping")
    ax_v.plot(x0s, V_f, color="C0", lw=1.2, ls="--", label="FESD")
    ax_v.plot([X0_STAR], [V_STAR], "k*", ms=11, label="exact optimum $x_0^*$")
    ax_v.set_xlabel("initial state $x_0$")
    ax_v.set_ylabel("objective $V_h(x_0)$")
    ax_v.set_title("value function")
    ax_v.legend(fontsize="small")
    ax_d.plot(x0s, d_exact, color="k", lw=4.0, alpha=0.35, label="exact $dV/dx_0$")
    ax_d.plot(x0s, dV_t, color="C1", lw=1.0, label="time stepping")
    ax_d.plot(x0s, dV_f, color="C0", lw=1.2, ls="--", label="FESD")
    ax_d.axhline(0.0, color="0.4", lw=0.8)
    ax_d.set_xlabel("initial state $x_0$")
    ax_d.set_ylabel("$dV_h/dx_0$")
    ax_d.set_title("derivative (sensitivities of the discrete map)")
    ax_d.legend(fontsize="small")
    markers = {"fesd": ("C0", "o"), "time_stepping": ("C1", "s")}
    for (method, s0), rows in ocp_rows.items():
        color, marker = markers[method]
        filled = s0 == max(sigmas)
        label = f"{'FESD' if method == 'fesd' else 'time stepping'}, $\\sigma_0 = {s0:g}$"
        ax_o.plot(
            [r["guess"] for r in rows],
            [r["x0"] for r in rows],
            marker=marker,
            ls="none",
            ms=6 if filled else 11,
            mfc=color if filled else "none",
            mec=color,
            label=label,
        )
    ax_o.axhline(X0_STAR, color="k", lw=1.0, label="exact $x_0^*$")
    ax_o.plot(guesses, guesses, color="0.6", lw=0.8, ls=":", label="found = guess")
    ax_o.set_xlabel("initial guess of $x_0$")
    ax_o.set_ylabel("$x_0$ found by the OCP solver")
    ax_o.set_title("optimal control from many guesses")
    ax_o.legend(fontsize="small")
    path = fig.save(_out_dir(out), name, title)

    def summary(label: str, V: np.ndarray, dV: np.ndarray | None) -> str:
        if dV is None:  # value_function(..., derivative=True) gives it
            raise RuntimeError(f"{label}: no derivative of the value function")
        i = int(np.argmin(V))
        return (
            f"  {label:<14}  {np.max(np.abs(V - exact)):>13.2e}"
            f"  {np.max(np.abs(dV - d_exact)):>14.2e}"
            f"  {count_local_minima(V):>12d}  {x0s[i]:>10.4f}"
        )

    n_el = SA_T_FINAL / step
    lines = [
        f"{scheme} n_s = {n_stages}, nominal step h = {step:g} ({n_el:.0f} elements); "
        f"{n_points} points on [-2, -1]; dV/dx0 from simulate(..., sensitivities=True)",
        f"  {'method':<14}  {'max |V_h - V|':>13}  {'max |dV_h - dV|':>14}  {'local minima':>12}"
        f"  {'argmin x0':>10}",
        summary("FESD", V_f, dV_f),
        summary("time stepping", V_t, dV_t),
        f"OCP ({n_el:.0f} elements) from {n_guesses} guesses in [-2, -1] (exact trajectories); "
        f"exact x0* = {X0_STAR:.10f}",
    ]
    for (method, s0), rows in ocp_rows.items():
        found = np.array([r["x0"] for r in rows])
        ok = sum(r["status"] == "solved" for r in rows)
        lines.append(
            f"  {'FESD' if method == 'fesd' else 'time stepping':<14} sigma_0 = {s0:<6g} "
            f"max |x0 - x0*| = {np.max(np.abs(found - X0_STAR)):.1e}, "
            f"distinct end points {np.unique(np.round(found, 6)).size}, "
            f"max |x0 - guess| = {np.max(np.abs(found - guesses)):.2f}, {ok}/{len(rows)} solved"
        )
    numbers = {
        "x0": x0s,
        "exact": exact,
        "d_exact": d_exact,
        "fesd": V_f,
        "d_fesd": dV_f,
        "time_stepping": V_t,
        "d_time_stepping": dV_t,
        "ocp": ocp_rows,
    }
    return Experiment(name, title, numbers, lines, path)


# -- 4. why time stepping loses order --------------------------------------------

#: Constants of the order-loss example: ``x1'' = -a`` for ``x1 > 0`` (the switch
#: ``x1 = 0`` comes at ``t = 1/sqrt(a) = 0.354``, inside the fourth step of 0.1),
#: a damped spring ``x1'' = -k x1 - c x1'`` for ``x1 < 0``.
ORDER_LOSS_CONSTANTS = {"a": 8.0, "k": 50.0, "c": 2.0}


def order_loss_model(a: float, k: float, c: float) -> FilippovModel:
    """``x' = f1 = (x2, -a)`` for ``x1 > 0``, ``f2 = (x2, -k x1 - c x2)`` for ``x1 < 0``."""
    x = ca.SX.sym("x", 2)
    f1 = ca.vertcat(x[1], -a)
    f2 = ca.vertcat(x[1], -k * x[0] - c * x[1])
    return FilippovModel(x, c=x[0], fields=[f1, f2], name="order_loss")


def order_loss_exact(
    a: float, k: float, c: float, x1_0: float = 0.5
) -> tuple[Callable[[float], np.ndarray], float]:
    """Exact solution from ``(x1_0, 0)`` and its switch time: a parabola until
    ``x1 = 0`` at ``t_s = sqrt(2 x1_0 / a)``, then the matrix exponential of
    the damped spring."""
    from scipy.linalg import expm

    t_s = math.sqrt(2.0 * x1_0 / a)
    A = np.array([[0.0, 1.0], [-k, -c]])
    x_s = np.array([0.0, -a * t_s])

    def exact(t: float) -> np.ndarray:
        if t <= t_s:
            return np.array([x1_0 - 0.5 * a * t**2, -a * t])
        return expm(A * (t - t_s)) @ x_s

    return exact, t_s


def collocation_curve(result: SimResult, n_per_element: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """The RK collocation polynomials of a simulation, sampled densely.

    On each element the polynomial of degree ``n_s`` through the element's
    boundaries and its stage states (times ``t_n + c_i h_n``): this is the
    function the Runge–Kutta method approximates the solution by
    (`fesd.results.Trajectory.evaluate`), at ``n_per_element`` equidistant
    points of each element, its boundaries included.
    """
    tau = np.linspace(0.0, 1.0, n_per_element)
    t = np.asarray(result.t, dtype=float)
    tt = t[:-1, None] + np.diff(t)[:, None] * tau[None, :]
    tt[:, 0], tt[:, -1] = t[:-1], t[1:]  # the boundaries at their own times
    tt = tt.ravel()
    return tt, result.evaluate(tt)


def order_loss(
    out: str | Path | None = ".",
    *,
    n_stages: int = 4,
    n_steps: int = 5,
    t_final: float = 0.5,
    constants: dict[str, float] | None = None,
) -> Experiment:
    """Standard Radau IIA time stepping against FESD on a system with one crossing.

    The lecture's example: ``x0 = (0.5, 0)``, Radau IIA with 4 stages (order
    7), 5 steps on ``[0, 0.5]``; with `ORDER_LOSS_CONSTANTS` the switch lies
    inside the fourth step. Time stepping fits one smooth polynomial across
    the kink; FESD puts an element boundary on the switch (its 5 elements
    form one simulation step of length 0.5).
    """
    name, title = "order-loss", "Why time stepping loses order: one kink inside a step"
    const = dict(ORDER_LOSS_CONSTANTS if constants is None else constants)
    model = order_loss_model(**const)
    exact, t_s = order_loss_exact(**const)
    x0 = [0.5, 0.0]
    rk: dict[str, Any] = {"scheme": "radau_iia", "n_stages": n_stages}
    runs = {
        "time stepping": simulate(model, x0, t_final, n_steps, fesd=False, n_elements=1, **rk),
        "FESD": simulate(model, x0, t_final, 1, n_elements=n_steps, **rk),
    }
    colors = {"time stepping": "C1", "FESD": "C0"}
    fig = _Figure(2, 2, (12.0, 7.6))
    t_fine = np.linspace(0.0, t_final, 801)
    x_fine = np.array([exact(t) for t in t_fine])
    rows = {}
    for j, (label, r) in enumerate(runs.items()):
        if not r.success:
            raise RuntimeError(f"{label}: {r.message}")
        tt, xx = collocation_curve(r)
        err = np.max(np.abs(xx - np.array([exact(t) for t in tt])), axis=1)
        ax = fig.axes[0, j]
        for i in range(2):
            ax.plot(t_fine, x_fine[:, i], color=f"C{2 + i}", lw=5, alpha=0.3)
            ax.plot(tt, xx[:, i], color=f"C{2 + i}", lw=1.2, label=f"$x_{i + 1}$ ({label})")
            ax.plot(r.t_stages.ravel(), r.x_stages[:, :, i].ravel(), "o", color=f"C{2 + i}", ms=3)
        ax.plot([], [], color="0.4", lw=5, alpha=0.3, label="exact")
        for tb in r.t:
            ax.axvline(tb, color="0.75", lw=0.8, zorder=0)
        ax.axvline(t_s, color="k", lw=1.0, ls="--", label=f"switch $t_s = {t_s:.4f}$")
        ax.set_xlabel("time $t$")
        ax.set_ylabel("state")
        ax.set_title(
            f"{label}: element boundaries (grey) at " + ", ".join(f"{tb:.3f}" for tb in r.t[1:-1])
        )
        ax.legend(fontsize="small", loc="lower left")
        # Zoom on x2 around the switch, where its slope jumps from -a to -c x2.
        ax_z = fig.axes[1, 0]
        near = (tt > t_s - 0.06) & (tt < t_s + 0.06)
        ax_z.plot(tt[near], xx[near, 1], color=colors[label], lw=1.3, label=label)
        ax_e = fig.axes[1, 1]
        # Below 1e-16 is rounding: drawn at that floor.
        ax_e.semilogy(tt, np.maximum(err, 1e-16), color=colors[label], lw=1.1, label=label)
        i_T = -1
        rows[label] = {
            "error_T": float(np.max(np.abs(r.x[i_T] - exact(t_final)))),
            "max_error": float(err.max()),
            "boundaries": r.t.tolist(),
            "switch_times": r.switch_times.tolist(),
            "error_before_switch": float(err[tt < r.t[np.searchsorted(r.t, t_s) - 1]].max()),
        }
    ax_z = fig.axes[1, 0]
    near = (t_fine > t_s - 0.06) & (t_fine < t_s + 0.06)
    ax_z.plot(t_fine[near], x_fine[near, 1], color="k", lw=4, alpha=0.3, label="exact")
    ax_z.axvline(t_s, color="k", lw=1.0, ls="--", label="switch")
    ax_z.set_xlabel("time $t$")
    ax_z.set_ylabel("$x_2$")
    ax_z.set_title("zoom on the kink of $x_2$")
    ax_z.legend(fontsize="small")
    ax_e = fig.axes[1, 1]
    ax_e.axvline(t_s, color="k", lw=1.0, ls="--", label="switch")
    ax_e.set_xlabel("time $t$")
    ax_e.set_ylabel(r"$\max_i |x_i(t) - x_i^*(t)|$ along the polynomials")
    ax_e.set_title("error (rounding level drawn at 1e-16)")
    ax_e.set_ylim(bottom=5e-17)
    ax_e.legend(fontsize="small")
    path = fig.save(_out_dir(out), name, title)
    a, k, c = const["a"], const["k"], const["c"]
    lines = [
        f"a = {a:g}, k = {k:g}, c = {c:g}: switch at t_s = 1/sqrt(a) = {t_s:.6f} "
        f"(step {int(t_s // (t_final / n_steps)) + 1} of {n_steps}); "
        f"Radau IIA n_s = {n_stages} (order {2 * n_stages - 1})",
        f"  {'method':<14}  {'|x(T) - x*(T)|':>14}  {'max error':>10}  {'before switch':>13}  "
        "active set changes at",
    ]
    for label, row in rows.items():
        found = ", ".join(f"{ts:.10f}" for ts in row["switch_times"]) or "-"
        lines.append(
            f"  {label:<14}  {row['error_T']:>14.2e}  {row['max_error']:>10.2e}  "
            f"{row['error_before_switch']:>13.2e}  {found}"
        )
    lines.append(
        "  (errors: inf-norm, 'max' and 'before switch' along the collocation polynomials)"
    )
    numbers = {"constants": const, "switch_time": t_s, "rows": rows}
    return Experiment(name, title, numbers, lines, path)


# -- 5. multipliers ---------------------------------------------------------------


def multipliers(
    out: str | Path | None = ".",
    *,
    step: float = 0.1,
    n_stages: int = 2,
    t_final: float = 1.0,
) -> Experiment:
    """``theta`` and ``lambda`` over time on the crossing ``xdot = 2 - sign(x)``, ``x0 = -1``.

    Radau IIA (its last stage is the element's right boundary), nominal step
    ``step``. Standard time stepping imposes complementarity stage by stage,
    so inside the element with the switch a region can have a positive
    weight at one stage and a positive multiplier at another; FESD's cross
    complementarity forbids that, and since ``lambda`` is continuous, both
    multipliers vanish at the element boundary where the active set changes:
    that boundary is on the switching surface (exact switch time 1/3).
    """
    from fesd.systems import crossing

    name, title = "multipliers", "Multipliers of time stepping and FESD at a crossing"
    bench = crossing(t_final)
    model = bench.model
    n = round(t_final / step)
    rk: dict[str, Any] = {"scheme": "radau_iia", "n_stages": n_stages}
    runs = {
        "time stepping": simulate(model, bench.x0, t_final, n, fesd=False, n_elements=1, **rk),
        "FESD": simulate(model, bench.x0, t_final, n // 2, n_elements=2, **rk),
    }
    # Region 1 (x < 0, field 3) is active first: entry 1 of theta; region 2 (x > 0): entry 0.
    regions = {r"$R_1$: $x < 0$": 1, r"$R_2$: $x > 0$": 0}
    reform = StewartReformulation(model)
    lam0 = reform.point_values(bench.x0, np.zeros(0))["lam"]
    fig = _Figure(2, 2, (12.0, 7.0))
    rows: dict[str, dict] = {}
    t_switch = float(bench.switch_times[0])
    for j, (label, r) in enumerate(runs.items()):
        if not r.success:
            raise RuntimeError(f"{label}: {r.message}")
        ax_th, ax_lam = fig.axes[0, j], fig.axes[1, j]
        ts = r.t_stages.ravel()
        fesd_run = label == "FESD"
        for k, (rname, i) in enumerate(regions.items()):
            th = r.theta[:, :, i].ravel()
            ax_th.plot(ts, th, "o:", color=f"C{k}", ms=4, lw=1.0, label=rf"$\theta$ of {rname}")
            lam = r.lam[:, :, i].ravel()
            t_lam, v_lam = ts, lam
            if fesd_run:  # the boundary multipliers at t = 0 belong to FESD's discretisation
                t_lam, v_lam = np.concatenate([[0.0], ts]), np.concatenate([[lam0[i]], lam])
            ax_lam.plot(
                t_lam, v_lam, "o-", color=f"C{k}", ms=4, lw=1.0, label=rf"$\lambda$ of {rname}"
            )
        for ax in (ax_th, ax_lam):
            for tb in r.t:
                ax.axvline(tb, color="0.8", lw=0.8, zorder=0)
            ax.axvline(t_switch, color="k", ls="--", lw=1.0, label="exact switch $t = 1/3$")
            ax.set_xlabel("time $t$")
            ax.legend(fontsize="small", loc="upper right" if ax is ax_lam else "center right")
        # Room above the curves for the legend and the annotation.
        ax_lam.set_ylim(-0.1, 1.45 * float(np.max(r.lam)) + 0.2)
        ax_th.set_ylabel(r"Filippov weight $\theta$ (stage values)")
        ax_lam.set_ylabel(r"multiplier $\lambda$")
        ax_th.set_title(f"{label}: weights (element boundaries grey)")
        ax_lam.set_title(f"{label}: multipliers")
        # The element where the active set changes (time stepping) or the boundary it
        # changes at (FESD).
        e = int(np.searchsorted(r.t, t_switch, side="right")) - 1
        row: dict[str, Any] = {"error_T": float(abs(r.x[-1, 0] - bench.exact(t_final)[0]))}
        i1 = regions[r"$R_1$: $x < 0$"]
        if fesd_run:
            b = int(np.argmin(np.abs(r.t - r.switch_times[0])))
            row["boundary"] = float(r.t[b])
            row["lam_at_boundary"] = r.lam[b - 1, -1, :].tolist()
            ax_lam.annotate(
                "both multipliers zero on the\nboundary where the active set\nchanges "
                f"($t = {r.t[b]:.6f}$)",
                xy=(r.t[b], 0.0),
                xytext=(0.38, 0.6),
                textcoords="axes fraction",
                fontsize="small",
                arrowprops={"arrowstyle": "->", "color": "0.3"},
            )
        else:
            row["element"] = (float(r.t[e]), float(r.t[e + 1]))
            row["theta_stages"] = r.theta[e].tolist()
            row["lam_stages"] = r.lam[e].tolist()
            m_lam = int(np.argmax(r.lam[e, :, i1]))
            m_th = int(np.argmax(r.theta[e, :, i1]))
            ax_lam.annotate(
                f"$\\lambda$ of $R_1$ = {r.lam[e, m_lam, i1]:.2f} > 0 while $\\theta$ of "
                f"$R_1$ = {r.theta[e, m_th, i1]:.2f}\nat another stage of the same element",
                xy=(r.t_stages[e, m_lam], r.lam[e, m_lam, i1]),
                xytext=(0.3, 0.62),
                textcoords="axes fraction",
                fontsize="small",
                arrowprops={"arrowstyle": "->", "color": "0.3"},
            )
        rows[label] = row
    path = fig.save(_out_dir(out), name, title)
    ts_row, fe_row = rows["time stepping"], rows["FESD"]
    i1, i2 = regions.values()
    lines = [
        f"xdot = 2 - sign(x), x0 = -1, T = {t_final:g}, Radau IIA n_s = {n_stages}, h = {step:g}; "
        "region R1 = {x < 0} active first",
        f"  time stepping, element [{ts_row['element'][0]:.3f}, {ts_row['element'][1]:.3f}] "
        "(contains the switch):",
    ]
    for m, (th, lam) in enumerate(zip(ts_row["theta_stages"], ts_row["lam_stages"], strict=True)):
        lines.append(
            f"    stage {m + 1}: theta(R1) = {th[i1]:.4f}, theta(R2) = {th[i2]:.4f}, "
            f"lambda(R1) = {lam[i1]:.4f}, lambda(R2) = {lam[i2]:.4f}"
        )
    lam_b = fe_row["lam_at_boundary"]
    lines += [
        f"  FESD, boundary t = {fe_row['boundary']:.12f} (active set changes): "
        f"lambda(R1) = {lam_b[i1]:.1e}, lambda(R2) = {lam_b[i2]:.1e}",
        f"  |x(T) - x*(T)|: time stepping {ts_row['error_T']:.2e}, FESD {fe_row['error_T']:.2e}",
    ]
    return Experiment(name, title, {"rows": rows, "regions": regions}, lines, path)


# -- 6. step equilibration ------------------------------------------------------


def switch_indicator(
    result: OcpResult, model: FilippovModel, n_elements: int
) -> tuple[np.ndarray, np.ndarray]:
    """``eta_n`` of [FESD (31)] at every interior element boundary of an FESD OCP solution.

    From the element sums of the weights (stages) and of the multipliers
    (the element's boundary and stage points), with the reformulation's own
    ``switch_indicator``; multipliers follow from the states (``lambda =
    g(x) - min g(x)``, `Reformulation.point_values`), since at an exactly
    complementary point some weight of every point is positive. Boundaries
    between control intervals have no step equilibration and are skipped.
    Returns ``(times, eta)``.
    """
    reform = StewartReformulation(model)
    p = np.zeros(model.n_p)
    n_el = len(result.h)
    end_extra = not np.isclose(result.t_stages[0, -1], result.t[1])  # Gauss–Legendre

    def lam(x: np.ndarray) -> np.ndarray:
        return reform.point_values(x, p)["lam"]

    stage_sum = result.theta.sum(axis=1)
    point_sum = np.array(
        [
            lam(result.x[n])
            + sum(lam(xs) for xs in result.x_stages[n])
            + (lam(result.x[n + 1]) if end_extra else 0.0)
            for n in range(n_el)
        ]
    )
    times, eta = [], []
    for n in range(1, n_el):
        if n % n_elements == 0:
            continue  # a control interval boundary
        upsilon = reform.switch_indicator(
            stage_sum[n - 1], point_sum[n - 1], stage_sum[n], point_sum[n]
        )
        times.append(result.t[n])
        eta.append(float(np.prod(upsilon)))
    return np.array(times), np.array(eta)


def step_equilibration(
    out: str | Path | None = ".",
    *,
    n_elements: int = 5,
    n_stages: int = 2,
    n_intervals: int = 6,
) -> Experiment:
    """The indicator ``eta`` and the step sizes of the sliding-mode OCP's FESD solution,
    with exact step equilibration and without it.

    Without it the step sizes are free wherever nothing switches and the
    optimiser sets them at will; with it the grid is equidistant between
    switches (``eta > 0``) and jumps only where ``eta = 0``.
    """
    from fesd.gallery.ocp_examples import T_FINAL, X0, reference_resimulate, sliding_mode_ocp
    from fesd.gallery.ocp_examples import terminal_error as sliding_terminal_error

    name, title = "step-equilibration", "Step equilibration on the sliding-mode OCP (FESD)"
    modes = {"exact": "exact step equilibration", "none": "without step equilibration"}
    fig = _Figure(2, 2, (12.0, 6.6))
    rows = {}
    hbar = T_FINAL / (n_intervals * n_elements)
    for j, (mode, label) in enumerate(modes.items()):
        ocp = sliding_mode_ocp(
            "fesd",
            n_intervals=n_intervals,
            n_elements=n_elements,
            n_stages=n_stages,
            step_equilibration=mode,
        )
        res = ocp.solve()
        if not res.success:
            raise RuntimeError(f"{label}: {res.message}")
        ref = reference_resimulate(ocp.model, X0, T_FINAL, res.u)
        t_b, eta = switch_indicator(res, ocp.model, n_elements)
        ax_eta, ax_h = fig.axes[0, j], fig.axes[1, j]
        floor = 1e-16
        ax_eta.semilogy(t_b, np.maximum(eta, floor), "o", color="C0", ms=5, label=r"$\eta_n$")
        ax_eta.set_ylabel(r"switch indicator $\eta_n$ (zero drawn at 1e-16)")
        ax_eta.set_ylim(floor / 10, None)
        ax_h.stairs(res.h / hbar, res.t, color="0.15", lw=1.3, baseline=None, label="$h_n$")
        ax_h.plot(0.5 * (res.t[:-1] + res.t[1:]), res.h / hbar, "o", color="0.15", ms=3)
        ax_h.set_ylabel(r"step size $h_n / \bar h$")
        ax_h.set_ylim(0.0, 2.1)
        for ax in (ax_eta, ax_h):
            for tk in res.t_controls:
                ax.axvline(tk, color="0.8", lw=0.8, zorder=0)
            for k, ts in enumerate(res.switch_times):
                ax.axvline(ts, color="C3", ls="--", lw=1.0, label="switch" if k == 0 else None)
            ax.set_xlabel("time $t$")
            ax.legend(fontsize="small", loc="lower right")
        ax_eta.set_title(f"{label}: indicator (control intervals grey)")
        ax_h.set_title(f"{label}: step sizes ($\\bar h = {hbar:.4f}$)")
        rows[mode] = {
            "cost": res.cost,
            "terminal_error": sliding_terminal_error(ref),
            "switch_times": res.switch_times.tolist(),
            "t": res.t.tolist(),
            "h_over_hbar": (res.h / hbar).tolist(),
            "eta_times": t_b.tolist(),
            "eta": eta.tolist(),
            "distinct_steps": int(np.unique(np.round(res.h / hbar, 6)).size),
        }
    path = fig.save(_out_dir(out), name, title)
    lines = [
        f"sliding-mode OCP, FESD, Radau IIA n_s = {n_stages}, N = {n_intervals} intervals x "
        f"{n_elements} elements (hbar = {hbar:.4f}); terminal error from fesd.reference",
    ]
    for mode, row in rows.items():
        zero = sum(e < 1e-12 for e in row["eta"])
        lines.append(
            f"  {modes[mode]:<27} cost {row['cost']:.8f}, terminal error "
            f"{row['terminal_error']:.2e}, {len(row['switch_times'])} switches, "
            f"{row['distinct_steps']} distinct step sizes, eta = 0 at {zero} of "
            f"{len(row['eta'])} interior boundaries"
        )
        lines.append("    h / hbar: " + " ".join(f"{v:.3f}" for v in row["h_over_hbar"]))
    return Experiment(name, title, {"rows": rows, "hbar": hbar}, lines, path)


# -- 7. integration order -----------------------------------------------------------

#: Schemes of the order study: (scheme, n_stages or None for an explicit scheme).
ORDER_SCHEMES: tuple[tuple[str, int | None], ...] = (
    *(("radau_iia", n) for n in (1, 2, 3, 4)),
    *(("gauss_legendre", n) for n in (1, 2, 3, 4)),
    *(("lobatto_iiic", n) for n in (2, 3, 4, 5)),
    ("explicit_euler", None),
    ("heun", None),
    ("rk4", None),
)
#: Errors below this are rounding (the exact solution is evaluated in floating
#: point, and the switch time is located to about 1e-14): left out of order fits.
ORDER_FLOOR = 1e-12

#: Why a scheme does not show its order on the spiral with FESD (the mechanism;
#: the measured failures are printed with the results).
_EULER_NOTE = (
    "first order with a large error constant: each step damps (implicit) or amplifies "
    "(explicit) the 2 pi rotation, which moves the switch by O(h) with a large constant, and "
    "the rotation after the switch turns that into an O(1) phase error at T; the asymptotic "
    "regime lies below the steps of this sweep"
)
_PREDICTOR_NOTE = (
    "a stage that is not a point of the solution can lie across the switching surface when "
    "the element ends on it, and cross complementarity (every stage of the element in one "
    "region) is then infeasible"
)
_LOBATTO_NOTE = (
    "its first stage (c = 0) is displaced from the element's start state; "
    + _PREDICTOR_NOTE
    + " (fesd's documented limitation of lobatto_iiic)"
)
ORDER_NOTES: dict[tuple[str, int | None], str] = {
    ("radau_iia", 1): "implicit Euler: " + _EULER_NOTE,
    ("explicit_euler", None): "explicit Euler: " + _EULER_NOTE,
    ("heun", None): "its second stage x_n + h f(x_n) is a predictor: on the outward spiral "
    "it lies outside the circle when the element ends on it; " + _PREDICTOR_NOTE,
    **{("lobatto_iiic", n): _LOBATTO_NOTE for n in (2, 3, 4)},
}


#: The same, in a few words (under the figure's table).
ORDER_SHORT_NOTES = {
    ("radau_iia", 1): "pre-asymptotic (large error constant)",
    ("explicit_euler", None): "pre-asymptotic (large error constant)",
    ("heun", None): "predictor stage across the surface",
    ("lobatto_iiic", 2): "first stage across the surface (coarse h)",
    ("lobatto_iiic", 3): "first stage across the surface",
    ("lobatto_iiic", 4): "first stage across the surface",
}


def fitted_order(h: np.ndarray, errors: np.ndarray, floor: float = ORDER_FLOOR) -> float:
    """Least-squares slope of ``log error`` over ``log h``, from the finite errors above
    ``floor``; NaN with fewer than 3 of them."""
    h, e = np.asarray(h, dtype=float), np.asarray(errors, dtype=float)
    ok = np.isfinite(e) & (e > floor)
    if ok.sum() < 3:
        return math.nan
    return float(np.polyfit(np.log(h[ok]), np.log(e[ok]), 1)[0])


def order_sweep(
    scheme: str,
    n_stages: int | None,
    use_fesd: bool,
    steps: Sequence[int],
    n_elements: int = 2,
    reformulation: str = "stewart",
) -> dict:
    """Errors on the spiral (fesd-method.md §8) over a sweep of step counts.

    ``steps``: numbers of simulation steps, each of ``n_elements`` elements
    (FESD and standard time stepping on the same grid). Returns ``h`` (the
    nominal element lengths), ``errors`` (``max |x(T) - x*(T)|``, NaN where a
    step failed), ``switch_errors`` (distance of the nearest detected switch
    to ``t = 1``), ``order`` (`fitted_order`), ``messages`` (of failed runs).
    """
    from fesd.systems import spiral

    bench = spiral()
    kw: dict[str, Any] = {} if n_stages is None else {"n_stages": n_stages}
    errors, switch_errors, messages = [], [], []
    for n in steps:
        r = simulate(
            bench.model,
            bench.x0,
            bench.t_final,
            n,
            scheme=scheme,
            fesd=use_fesd,
            n_elements=n_elements,
            reformulation=reformulation,
            **kw,
        )
        if not r.success:
            errors.append(math.nan)
            switch_errors.append(math.nan)
            messages.append(f"{n} steps: {r.message}")
            continue
        errors.append(float(np.max(np.abs(r.x[-1] - bench.x_final))))
        sw = r.switch_times
        switch_errors.append(float(np.min(np.abs(sw - 1.0))) if sw.size else math.nan)
    h = bench.t_final / (np.asarray(steps, dtype=float) * n_elements)
    return {
        "h": h,
        "errors": np.array(errors),
        "switch_errors": np.array(switch_errors),
        "order": fitted_order(h, np.array(errors)),
        "messages": messages,
    }


def _scheme_label(scheme: str, n_stages: int | None) -> str:
    return scheme if n_stages is None else f"{scheme} {n_stages}"


def integration_order(
    out: str | Path | None = ".",
    *,
    schemes: Sequence[tuple[str, int | None]] = ORDER_SCHEMES,
    steps: Sequence[int] = (8, 12, 16, 24, 32, 48, 64, 128, 256),
) -> Experiment:
    """Error at ``T = pi/2`` on the spiral against the step size, FESD and standard,
    with the fitted orders beside the plot."""
    name, title = "integration-order", "Integration order on the spiral: FESD and time stepping"
    sweeps = {}
    for scheme, n_s in schemes:
        for use_fesd in (True, False):
            sweeps[(scheme, n_s, use_fesd)] = order_sweep(scheme, n_s, use_fesd, steps)
    fig = _Figure(1, 3, (16.0, 6.4), width_ratios=(1.0, 1.0, 0.9))
    axes = list(fig.axes[0, :2])
    axes[1].sharey(axes[0])
    ax_tab = fig.axes[0, 2]
    style = _order_styles(schemes)
    markers = "osD^v<>ph*"
    for j, use_fesd in enumerate((True, False)):
        ax = axes[j]
        for k, (scheme, n_s) in enumerate(schemes):
            sw = sweeps[(scheme, n_s, use_fesd)]
            ax.loglog(
                sw["h"],
                np.where(sw["errors"] > ORDER_FLOOR / 10, sw["errors"], np.nan),
                marker=markers[k % len(markers)],
                ms=4,
                lw=1.1,
                color=style[(scheme, n_s)],
                label=_scheme_label(scheme, n_s),
            )
        h_ref = np.array([min(sw["h"]), max(sw["h"])])
        ax.loglog(h_ref, 0.5 * h_ref / h_ref[-1], "k--", lw=0.9, label="slope 1")
        ax.axhline(ORDER_FLOOR, color="0.5", lw=0.8, ls=":", label="rounding floor of the fit")
        ax.set_xlabel("nominal step size $h$")
        ax.set_title("FESD" if use_fesd else "standard time stepping")
        ax.invert_xaxis()
    axes[0].set_ylabel(r"error $\max_i |x_i(T) - x_i^*(T)|$ at $T = \pi/2$")
    axes[1].legend(fontsize="x-small", loc="lower left", ncol=2)
    table_rows = _order_table_rows(schemes, sweeps)
    ax_tab.axis("off")
    tab = ax_tab.table(
        cellText=table_rows,
        colLabels=["scheme", "order", "FESD", "standard"],
        loc="upper center",
        cellLoc="center",
        colWidths=[0.42, 0.16, 0.2, 0.22],
    )
    tab.auto_set_font_size(False)
    tab.set_fontsize(9)
    tab.scale(1.0, 1.35)
    ax_tab.set_title("fitted orders (slope of log error over log h)")
    notes = []
    for row, key in zip(table_rows, schemes, strict=True):
        fitted = sweeps[(key[0], key[1], True)]["order"]
        if math.isnan(fitted) or abs(fitted - int(row[1])) > 0.5:
            notes.append(f"{row[0]}: {ORDER_SHORT_NOTES.get(key, 'see the printed notes')}")
    if notes:
        ax_tab.text(
            0.0,
            0.0,
            "FESD off its order:\n" + "\n".join(notes),
            transform=ax_tab.transAxes,
            fontsize=9,
            va="bottom",
            wrap=True,
        )
    path = fig.save(_out_dir(out), name, title)
    lines = _order_lines(schemes, sweeps, steps, table_rows)
    numbers = {
        "steps": list(steps),
        "sweeps": {
            f"{_scheme_label(s, n)} {'fesd' if fe else 'standard'}": v
            for (s, n, fe), v in sweeps.items()
        },
        "table": table_rows,
    }
    return Experiment(name, title, numbers, lines, path)


def _order_styles(schemes: Sequence[tuple[str, int | None]]) -> dict:
    """The colour of every scheme of `integration_order`: a shade of its family's map."""
    from matplotlib import colormaps

    family_colors = {
        "radau_iia": "Blues",
        "gauss_legendre": "Greens",
        "lobatto_iiic": "Purples",
        "explicit": "Reds",
    }
    per_family: dict[str, list] = {}
    for scheme, n_s in schemes:
        fam = "explicit" if n_s is None else scheme
        per_family.setdefault(fam, []).append((scheme, n_s))
    style = {}
    for fam, members in per_family.items():
        cmap = colormaps[family_colors[fam]]
        for k, key in enumerate(members):
            style[key] = cmap(0.45 + 0.55 * k / max(len(members) - 1, 1))
    return style


def _order_table_rows(schemes: Sequence[tuple[str, int | None]], sweeps: dict) -> list[list[str]]:
    """Per scheme: label, theoretical order, fitted FESD and standard orders."""
    table_rows = []
    for scheme, n_s in schemes:
        theory = tableau(scheme, n_s).order if n_s is not None else tableau(scheme).order
        f = sweeps[(scheme, n_s, True)]["order"]
        t = sweeps[(scheme, n_s, False)]["order"]
        table_rows.append(
            [
                _scheme_label(scheme, n_s),
                str(theory),
                "failed" if math.isnan(f) else f"{f:.2f}",
                "failed" if math.isnan(t) else f"{t:.2f}",
            ]
        )
    return table_rows


def _order_lines(
    schemes: Sequence[tuple[str, int | None]],
    sweeps: dict,
    steps: Sequence[int],
    table_rows: list[list[str]],
) -> list[str]:
    """The printed table of `integration_order`, with why a scheme is off its order."""
    lines = [
        f"spiral, T = pi/2, 2 elements per step, steps {list(steps)}; error = max |x(T) - x*(T)|;"
        f" orders fitted over errors > {ORDER_FLOOR:.0e}",
        f"  {'scheme':<18}{'order':>6}{'FESD':>8}{'standard':>10}   FESD errors",
    ]
    for row, (scheme, n_s) in zip(table_rows, schemes, strict=True):
        errs = " ".join(f"{e:8.1e}" for e in sweeps[(scheme, n_s, True)]["errors"])
        lines.append(f"  {row[0]:<18}{row[1]:>6}{row[2]:>8}{row[3]:>10}   {errs}")
    lines.append("  (nan: a step failed)")
    for scheme, n_s in schemes:
        fesd_sweep = sweeps[(scheme, n_s, True)]
        note = ORDER_NOTES.get((scheme, n_s))
        failed = fesd_sweep["messages"]
        if note is None and not failed:
            continue
        lines.append(f"  {_scheme_label(scheme, n_s)}:")
        if note is not None:
            lines.append(f"    why: {note}")
        if np.isfinite(fesd_sweep["switch_errors"]).any():
            k = int(np.flatnonzero(np.isfinite(fesd_sweep["switch_errors"]))[-1])
            lines.append(
                f"    switch-time error {fesd_sweep['switch_errors'][k]:.1e} at {steps[k]} steps"
            )
        if failed:
            counts = [m.split(" steps:", 1)[0] for m in failed]
            first = failed[0].split(" (possibly a known limitation", 1)[0]
            lines.append(f"    FESD failed with {', '.join(counts)} steps; first: {first}")
    return lines


# -- 8. optimal control benchmark ------------------------------------------------


def _best_within(rows: list[dict], budget: float, floor: float) -> float:
    """Smallest terminal error (at least ``floor``) of the runs with CPU time <= ``budget``."""
    errs = [max(r["terminal_error"], floor) for r in rows if r["cpu_time"] <= budget]
    return min(errs) if errs else math.nan


def ocp_benchmark(
    out: str | Path | None = ".",
    *,
    stages: Sequence[int] = (1, 2, 3, 4),
    elements: Sequence[int] = (2, 3, 4, 5, 6),
    n_intervals: int = 6,
) -> Experiment:
    """The sliding-mode OCP with FESD and standard time stepping over ``n_s`` and elements.

    Every optimal control is applied to the independent reference
    integrator (`fesd.gallery.ocp_examples.compare_sliding_mode`); its terminal
    error ``max |q(4) - q_target|`` is plotted against the CPU time of the
    solve and against the number of stage points. The ratio of the two
    methods' best errors within the same CPU budget is reported at the
    largest budget both reach.
    """
    from fesd.gallery.ocp_examples import ROUNDING_LEVEL, compare_sliding_mode

    name, title = "ocp-benchmark", "Sliding-mode OCP: FESD against time stepping (Radau IIA)"
    rows = []
    for n_s in stages:
        for n_el in elements:
            for r in compare_sliding_mode(
                n_intervals=n_intervals, n_stages=n_s, n_elements=n_el, scheme="radau_iia"
            ):
                rows.append(
                    {
                        "method": r["method"],
                        "n_s": n_s,
                        "n_elements": n_el,
                        "stage_points": n_intervals * n_el * n_s,
                        "terminal_error": r["terminal_error"],
                        "cpu_time": r["cpu_time"],
                        "status": r["status"],
                        "cost": r["cost"],
                    }
                )
    ok = [r for r in rows if r["status"] == "solved" and np.isfinite(r["terminal_error"])]
    by_method = {m: [r for r in ok if r["method"] == m] for m in ("fesd", "time_stepping")}
    labels = {"fesd": "FESD", "time_stepping": "time stepping"}
    colors = {"fesd": "C0", "time_stepping": "C1"}
    markers = dict(zip(stages, "os^Dv<>", strict=False))
    # The largest budget both methods' runs cover; where their CPU ranges do not
    # overlap, the smallest budget at which both have a run.
    budget = max(
        min(max(r["cpu_time"] for r in by_method[m]) for m in by_method),
        max(min(r["cpu_time"] for r in by_method[m]) for m in by_method),
    )
    best = {m: _best_within(by_method[m], budget, ROUNDING_LEVEL) for m in by_method}
    ratio = best["time_stepping"] / best["fesd"]
    fig = _Figure(1, 2, (13.0, 5.6))
    ax_cpu, ax_pts = fig.axes[0]
    for m, mine in by_method.items():
        for n_s in stages:
            pts = [r for r in mine if r["n_s"] == n_s]
            if not pts:
                continue
            kw = {"color": colors[m], "marker": markers[n_s], "ls": "none", "ms": 6}
            label = f"{labels[m]}, $n_s = {n_s}$"
            ax_cpu.loglog(
                [r["cpu_time"] for r in pts],
                [max(r["terminal_error"], ROUNDING_LEVEL / 10) for r in pts],
                label=label,
                **kw,
            )
            ax_pts.loglog(
                [r["stage_points"] for r in pts],
                [max(r["terminal_error"], ROUNDING_LEVEL / 10) for r in pts],
                label=label,
                **kw,
            )
        # Best error reached within each CPU budget (the Pareto front).
        order = sorted(mine, key=lambda r: r["cpu_time"])
        front = np.minimum.accumulate(
            [max(r["terminal_error"], ROUNDING_LEVEL / 10) for r in order]
        )
        ax_cpu.step(
            [r["cpu_time"] for r in order], front, where="post", color=colors[m], lw=1.0, alpha=0.6
        )
    for ax in (ax_cpu, ax_pts):
        ax.axhline(
            ROUNDING_LEVEL,
            color="0.5",
            ls=":",
            lw=0.9,
            label=f"reference noise {ROUNDING_LEVEL:.0e} "
            f"(below: drawn at {ROUNDING_LEVEL / 10:.0e})",
        )
        ax.set_ylabel(r"terminal error $\max |q(T) - q_{target}|$ (reference integrator)")
    ax_cpu.axvline(budget, color="k", ls="--", lw=0.9, label=f"common budget {budget:.2f} s")
    ax_cpu.set_xlabel("CPU time of Ocp.solve [s]")
    bound = ">= " if best["fesd"] <= ROUNDING_LEVEL else ""
    ax_cpu.set_title(f"accuracy against CPU time: ratio {bound}{ratio:.1e} at {budget:.2f} s")
    ax_pts.set_xlabel("stage points $N \\cdot N_{FE} \\cdot n_s$")
    ax_pts.set_title("accuracy against discretisation size")
    from matplotlib.ticker import ScalarFormatter

    ax_pts.xaxis.set_major_formatter(ScalarFormatter())
    ax_pts.xaxis.set_minor_formatter(ScalarFormatter())
    handles, names = ax_cpu.get_legend_handles_labels()
    fig.fig.legend(handles, names, loc="outside lower center", ncol=5, fontsize="small")
    path = fig.save(_out_dir(out), name, title)
    lines = [
        f"sliding-mode OCP, Radau IIA, N = {n_intervals}; terminal error of the optimal controls "
        "applied to fesd.reference (DOP853 1e-13, exact events); CPU = Ocp.solve wall clock",
        f"  {'n_s':>3} {'n_el':>4}  {'FESD error':>10} {'CPU s':>6}  {'TS error':>10} {'CPU s':>6}",
    ]
    for n_s in stages:
        for n_el in elements:
            cells = []
            for m in ("fesd", "time_stepping"):
                r = next(
                    r for r in rows if (r["method"], r["n_s"], r["n_elements"]) == (m, n_s, n_el)
                )
                err = "failed" if r["status"] != "solved" else f"{r['terminal_error']:.2e}"
                cells.append(f"{err:>10} {r['cpu_time']:>6.2f}")
            lines.append(f"  {n_s:>3} {n_el:>4}  " + "  ".join(cells))
    lines.append(
        f"  largest common CPU budget {budget:.2f} s: best FESD error {best['fesd']:.2e}, "
        f"best time-stepping error {best['time_stepping']:.2e}, ratio {bound}{ratio:.1e} "
        f"(errors floored at the reference noise level {ROUNDING_LEVEL:.0e})"
    )
    numbers = {"rows": rows, "budget": budget, "best": best, "ratio": ratio}
    return Experiment(name, title, numbers, lines, path)


# -- registry -------------------------------------------------------------------

#: Experiments by command-line name, in the lecture's order.
EXPERIMENTS: dict[str, Callable[..., Experiment]] = {
    "time-stepping": time_stepping_value,
    "smoothing": smoothing,
    "fesd-value": fesd_value_function,
    "order-loss": order_loss,
    "multipliers": multipliers,
    "step-equilibration": step_equilibration,
    "integration-order": integration_order,
    "ocp-benchmark": ocp_benchmark,
}


def run(name: str, out: str | Path | None = ".") -> Experiment:
    """Run one experiment by name (see `EXPERIMENTS`), timing it."""
    if name not in EXPERIMENTS:
        raise ValueError(f"name: unknown experiment {name!r}; expected one of {list(EXPERIMENTS)}")
    start = time.perf_counter()
    result = EXPERIMENTS[name](out)
    return Experiment(**{**result.__dict__, "seconds": time.perf_counter() - start})
