"""The FESD conditions that come in variants: cross complementarity and step equilibration.

Each variant is a function in a table, name -> implementation
(`CROSS_COMPLEMENTARITY`, `STEP_EQUILIBRATION`); the tables are the single
source of the valid names, for `DiscretizationOptions` and the command line.
A new variant is one function and one table entry.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

import casadi as ca

from fesd.discretization.builder import EXACT, HOMOTOPY, ProblemBuilder
from fesd.discretization.variables import Element
from fesd.reformulation import Reformulation

__all__ = ["CROSS_COMPLEMENTARITY", "STEP_EQUILIBRATION", "StepEquilibrationData", "element_sums"]

# Scale of the tanh in the "l2_relaxed_scaled" surrogate (as in the FESD paper).
_ETA_SCALE = 0.1


def element_sums(reformulation: Reformulation, element: Element) -> tuple[ca.SX, ca.SX]:
    """Quadrature-weighted stage sum and point sum of the complementarity sides."""
    stage_sum = sum((reformulation.stage_side(a) for a in element.weighted_points), ca.SX(0))
    point_sum = sum((reformulation.point_side(a) for a in element.points), ca.SX(0))
    return stage_sum, point_sum


# -- cross complementarity [FESD (28)] and its aggregated forms -------------------------


def _sides(reformulation: Reformulation, element: Element) -> tuple[list[ca.SX], list[ca.SX]]:
    stage_sides = [reformulation.stage_side(a) for a in element.weighted_points]
    point_sides = [reformulation.point_side(a) for a in element.points]
    return stage_sides, point_sides


def _stage_stage(builder: ProblemBuilder, reformulation: Reformulation, element: Element) -> None:
    stage_sides, point_sides = _sides(reformulation, element)
    for th in stage_sides:
        for lam in point_sides:
            builder.complementarity(th, lam)


def _stage_fe(builder: ProblemBuilder, reformulation: Reformulation, element: Element) -> None:
    stage_sides, point_sides = _sides(reformulation, element)
    lam_sum = sum(point_sides, ca.SX(0))
    for th in stage_sides:
        builder.complementarity(th, lam_sum)


def _fe_stage(builder: ProblemBuilder, reformulation: Reformulation, element: Element) -> None:
    stage_sides, point_sides = _sides(reformulation, element)
    th_sum = sum(stage_sides, ca.SX(0))
    for lam in point_sides:
        builder.complementarity(th_sum, lam)


def _fe_fe(builder: ProblemBuilder, reformulation: Reformulation, element: Element) -> None:
    stage_sides, point_sides = _sides(reformulation, element)
    builder.complementarity(sum(stage_sides, ca.SX(0)), sum(point_sides, ca.SX(0)))


#: Cross-complementarity variant -> what it adds for one element. ``"stage_stage"``
#: is [FESD (28)]; the others sum stage values per element (equivalent, since all
#: terms are nonnegative, with fewer constraints).
CROSS_COMPLEMENTARITY: Mapping[str, Callable[[ProblemBuilder, Reformulation, Element], None]] = (
    MappingProxyType(
        {
            "stage_stage": _stage_stage,
            "stage_fe": _stage_fe,
            "fe_stage": _fe_stage,
            "fe_fe": _fe_fe,
        }
    )
)


# -- step equilibration [FESD (31)] and the cheaper surrogates --------------------------


class StepEquilibrationData:
    """What every step-equilibration variant reads of one interval.

    ``deviation`` is ``sum_n ((h_n - hbar) / hbar)^2``, ``dhs`` the normalised
    differences ``(h_n - h_{n-1}) / hbar`` of neighbouring elements, and
    `etas` the switch indicators ``eta_n`` at the interior boundaries (built
    on first use: only the variants that need them pay for them).
    """

    def __init__(
        self,
        builder: ProblemBuilder,
        reformulation: Reformulation,
        elements: list[Element],
        hbar: ca.SX | float,
        rho_h: float,
        rho_h_homotopy: float,
    ) -> None:
        self.builder = builder
        self.reformulation = reformulation
        self.elements = elements
        self.rho_h = rho_h
        self.rho_h_homotopy = rho_h_homotopy
        # Normalised by hbar so that the weights mean the same for every step size.
        self.deviation = sum((((e.h - hbar) / hbar) ** 2 for e in elements), ca.SX(0))
        self.dhs = [(elements[n].h - elements[n - 1].h) / hbar for n in range(1, len(elements))]

    def etas(self) -> list[ca.SX]:
        ref = self.reformulation
        sums = [element_sums(ref, e) for e in self.elements]
        out = []
        for n in range(1, len(self.elements)):
            (back_stage, back_point), (fwd_stage, fwd_point) = sums[n - 1], sums[n]
            out.append(_product(ref.switch_indicator(back_stage, back_point, fwd_stage, fwd_point)))
        return out


_Pairs = tuple[tuple[ca.SX, ca.SX | float], ...]


def _none(d: StepEquilibrationData) -> _Pairs:
    return ()


def _heuristic_mean(d: StepEquilibrationData) -> _Pairs:
    d.builder.add_cost(d.rho_h * d.deviation)
    return ()


def _heuristic_diff(d: StepEquilibrationData) -> _Pairs:
    d.builder.add_cost(d.rho_h * sum((dh**2 for dh in d.dhs), ca.SX(0)))
    return ()


def _exact(d: StepEquilibrationData) -> _Pairs:
    if d.rho_h_homotopy > 0:
        # Homotopy steering (see DiscretizationOptions.rho_h_homotopy).
        d.builder.add_cost(d.rho_h_homotopy * d.deviation, group=HOMOTOPY)
    pairs = []
    for eta, dh in zip(d.etas(), d.dhs, strict=True):
        # The exact condition of [FESD (31)], in its own group: imposed while a
        # homotopy still smears the switch, it pins the grid and makes the
        # relaxed NLPs infeasible; a penalty surrogate instead biases the
        # optimum. Homotopies leave it out; branch solves impose it.
        d.builder.equal(eta * dh, group=EXACT)
        pairs.append((eta, dh))
    return tuple(pairs)


def _l2_relaxed(d: StepEquilibrationData) -> _Pairs:
    for eta, dh in zip(d.etas(), d.dhs, strict=True):
        d.builder.add_cost(d.rho_h * eta * dh**2)
    return ()


def _l2_relaxed_scaled(d: StepEquilibrationData) -> _Pairs:
    for eta, dh in zip(d.etas(), d.dhs, strict=True):
        d.builder.add_cost(d.rho_h * ca.tanh(eta / _ETA_SCALE) * dh**2)
    return ()


#: Step-equilibration variant -> what it adds for one interval; it returns
#: ``(eta_n, dh_n)`` of the interior boundaries where it imposes ``eta_n dh_n = 0``
#: exactly (``"exact"``), else nothing.
STEP_EQUILIBRATION: Mapping[str, Callable[[StepEquilibrationData], _Pairs]] = MappingProxyType(
    {
        "exact": _exact,
        "heuristic_mean": _heuristic_mean,
        "heuristic_diff": _heuristic_diff,
        "l2_relaxed": _l2_relaxed,
        "l2_relaxed_scaled": _l2_relaxed_scaled,
        "none": _none,
    }
)


def _product(v: ca.SX) -> ca.SX:
    out = v[0]
    for k in range(1, int(v.numel())):
        out = out * v[k]
    return out
