"""Built-in benchmark systems with exact reference solutions, and the IRMA network.

Each factory returns a `Benchmark`: the model, its initial state, horizon,
and the exact switching times and final state for tests and benchmarks.
`irma` is a larger system written with step functions (no closed form over
long horizons; `fesd.reference` is its referee).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fesd.model import FilippovModel

__all__ = [
    "IRMA_GAMMA",
    "IRMA_THRESHOLDS",
    "IRMA_X0",
    "SYSTEMS",
    "Benchmark",
    "crossing",
    "irma",
    "sliding",
    "sliding_exit",
    "spiral",
    "system",
]


@dataclass(frozen=True)
class Benchmark:
    """A model with an exactly known solution on ``[0, t_final]``."""

    name: str
    description: str
    model: FilippovModel
    x0: np.ndarray
    t_final: float
    switch_times: np.ndarray
    exact: Callable[[float], np.ndarray]

    @property
    def x_final(self) -> np.ndarray:
        return self.exact(self.t_final)


def _description(factory: Callable[..., object]) -> str:
    """The first paragraph of a factory's docstring on one line (for tables)."""
    paragraph = inspect.cleandoc(factory.__doc__ or "").split("\n\n")[0]
    return " ".join(paragraph.split())


def crossing(t_final: float = 1.0) -> Benchmark:
    """``xdot = 3`` for ``x < 0``, ``1`` for ``x > 0``, ``x0 = -1``: crosses at ``t = 1/3``."""
    x = ca.SX.sym("x")
    model = FilippovModel(x, c=x, fields=[1.0, 3.0], name="crossing")

    def exact(t: float) -> np.ndarray:
        return np.array([3.0 * t - 1.0 if t <= 1 / 3 else t - 1 / 3])

    return Benchmark(
        "crossing",
        _description(crossing),
        model,
        np.array([-1.0]),
        t_final,
        np.array([1 / 3]),
        exact,
    )


def sliding(t_final: float = 1.0) -> Benchmark:
    """``xdot = 3`` for ``x < 0``, ``-1`` for ``x > 0``, ``x0 = -1``: slides on 0 after 1/3."""
    x = ca.SX.sym("x")
    model = FilippovModel(x, c=x, fields=[-1.0, 3.0], name="sliding")

    def exact(t: float) -> np.ndarray:
        return np.array([min(3.0 * t - 1.0, 0.0)])

    return Benchmark(
        "sliding",
        _description(sliding),
        model,
        np.array([-1.0]),
        t_final,
        np.array([1 / 3]),
        exact,
    )


def spiral(t_final: float = math.pi / 2) -> Benchmark:
    """``A1 x`` inside the unit circle, ``A2 x`` outside; switch at ``t = 1``: the spiral of
    Nurkanović, Sperl, Albrecht, Diehl, Numer. Math. 2024, eq. (47)."""
    x = ca.SX.sym("x", 2)
    two_pi = 2 * math.pi
    A1 = ca.DM([[1, two_pi], [-two_pi, 1]])
    A2 = ca.DM([[1, -two_pi], [two_pi, 1]])
    c = x[0] ** 2 + x[1] ** 2 - 1
    model = FilippovModel(x, c=c, fields=[A2 @ x, A1 @ x], name="spiral")

    def exact(t: float) -> np.ndarray:
        # Radius e^(t-1); clockwise rotation at 2 pi inside, counter-clockwise outside.
        if t <= 1.0:
            r, phi = math.exp(t - 1.0), -two_pi * t
        else:
            r, phi = math.exp(t - 1.0), -two_pi + two_pi * (t - 1.0)
        return np.array([r * math.cos(phi), r * math.sin(phi)])

    return Benchmark(
        "spiral",
        _description(spiral),
        model,
        np.array([math.exp(-1.0), 0.0]),
        t_final,
        np.array([1.0]),
        exact,
    )


def sliding_exit(t_final: float = 2.0) -> Benchmark:
    """``x' = v - sign(x)``, ``v' = -1``, ``(x, v)(0) = (1, 0.5)``: slides on ``x = 0`` from
    ``t = 1`` until ``v`` reaches ``-1`` at ``t = 1.5`` (a tangential exit); ``x(2) = -1/8``."""
    xv = ca.SX.sym("x", 2)
    model = FilippovModel(
        xv,
        c=xv[0],
        fields=[ca.vertcat(-1.0, 0.0), ca.vertcat(1.0, 0.0)],
        f0=ca.vertcat(xv[1], -1.0),
        name="sliding_exit",
    )

    def exact(t: float) -> np.ndarray:
        v = 0.5 - t
        if t <= 1.0:
            return np.array([1.0 - 0.5 * t - 0.5 * t**2, v])
        if t <= 1.5:
            return np.array([0.0, v])
        # Leaves into x < 0 with x' = v + 1 = 1.5 - t: only at second order in time.
        return np.array([-0.5 * (t - 1.5) ** 2, v])

    return Benchmark(
        "sliding_exit",
        _description(sliding_exit),
        model,
        np.array([1.0, 0.5]),
        t_final,
        np.array([1.0, 1.5]),
        exact,
    )


SYSTEMS: dict[str, Callable[..., Benchmark]] = {
    "crossing": crossing,
    "sliding": sliding,
    "sliding_exit": sliding_exit,
    "spiral": spiral,
}


def system(name: str) -> Benchmark:
    """Look up a built-in system by name."""
    if name not in SYSTEMS:
        raise ValueError(f"name: unknown system {name!r}; expected one of {sorted(SYSTEMS)}")
    return SYSTEMS[name]()


# -- the IRMA gene regulatory network --------------------------------------------------

#: Initial concentrations of the five gene products (Cbf1, Gal4, Swi5, Ash1, Gal80).
IRMA_X0 = np.array([0.011, 0.09, 0.04, 0.05, 0.015])
#: Degradation rates gamma_i (1/min).
IRMA_GAMMA = np.array([0.05, 0.04, 0.05, 0.02, 0.6])
#: The seven thresholds: (state index, threshold) of each switching function.
IRMA_THRESHOLDS = ((0, 0.01), (1, 0.01), (1, 0.06), (1, 0.08), (2, 0.035), (3, 0.04), (4, 0.01))


def irma(switch_on: bool = True) -> FilippovModel:
    """The IRMA synthetic gene regulatory network in yeast, written with step functions.

    Piecewise-linear model of Acary, de Jong & Brogliato (Physica D 269,
    2014), parameters as in [HEAV] section 7.1; 5 concentrations, time in
    minutes, 7 switching functions ``c_j = x_i - theta_j`` whose steps
    ``alpha_j`` switch synthesis terms on and off::

        x1' = 1.1e-4 + 9e-4  alpha_6                     - 0.05 x1
        x2' = 3e-4   + 0.15  alpha_1 (1 - (1 - u) alpha_7) - 0.04 x2
        x3' = 6e-4   + 0.018 alpha_3                     - 0.05 x3
        x4' = 5e-4   + 0.03  alpha_2 (1 - alpha_5)       - 0.02 x4
        x5' = 7.5e-4 + 0.015 alpha_4                     - 0.6 x5

    with ``u = 1`` (galactose present: the "switch-on" experiment) or ``u =
    0`` ("switch-off"), and thresholds `IRMA_THRESHOLDS`. Stewart's
    reformulation needs its ``2^7 = 128`` regions, the Heaviside one 7 steps.
    """
    x = ca.SX.sym("x", 5)
    alpha = ca.SX.sym("alpha", len(IRMA_THRESHOLDS))
    c = ca.vertcat(*[x[i] - theta for i, theta in IRMA_THRESHOLDS])
    galactose = 1.0 if switch_on else 0.0
    synthesis = ca.vertcat(
        1.1e-4 + 9e-4 * alpha[5],
        3e-4 + 0.15 * alpha[0] * (1 - (1 - galactose) * alpha[6]),
        6e-4 + 0.018 * alpha[2],
        5e-4 + 0.03 * alpha[1] * (1 - alpha[4]),
        7.5e-4 + 0.015 * alpha[3],
    )
    f = synthesis - ca.DM(IRMA_GAMMA) * x
    return FilippovModel(x, c=c, alpha=alpha, f=f, name="IRMA")
