"""One integration interval of ``N_FE`` finite elements: time stepping or FESD.

Standard time stepping fixes ``h_n = T / N_FE`` and imposes stage-wise
complementarity. FESD [FESD §3] makes ``h_n`` unknowns with ``sum h_n = T``,
carries boundary multipliers across elements, imposes cross
complementarity between every stage of an element and every point of it,
and removes the spurious freedom in ``h_n`` by step equilibration.
"""

from __future__ import annotations

import casadi as ca

from fesd.discretization.builder import BRANCH, EXACT, ProblemBuilder
from fesd.discretization.element import build_element, weighted_sum
from fesd.discretization.modes import (
    CROSS_COMPLEMENTARITY,
    STEP_EQUILIBRATION,
    StepEquilibrationData,
    element_sums,
)
from fesd.discretization.options import DiscretizationOptions
from fesd.discretization.variables import BoundaryPoint, Element, ExitCondition, Interval
from fesd.reformulation import Reformulation
from fesd.rk import ButcherTableau

__all__ = ["build_interval"]


def build_interval(
    builder: ProblemBuilder,
    reformulation: Reformulation,
    options: DiscretizationOptions,
    *,
    x_start: ca.SX,
    u: ca.SX,
    p: ca.SX,
    length: ca.SX | float,
    start: BoundaryPoint | None,
    label: str,
    control_jump: ca.SX | float = 1.0,
    t_start: ca.SX | float | None = None,
) -> Interval:
    """Add one interval of length ``length`` starting at ``x_start``.

    ``control_jump`` is 1 where the control may change at the interval's
    start and 0 where it is continuous (a parameter in simulation): it picks
    the exit condition there (see `_exit_conditions`).

    ``start`` holds the multipliers at the interval's left boundary (from
    the previous interval, or from ``x_start`` for the first one); it is
    ignored for standard time stepping.

    ``t_start`` is the time at the interval's start, required for a
    time-dependent model (see `build_element`); element ``n`` starts at
    ``t_start + h_0 + ... + h_{n-1}``.
    """
    tab = options.tableau
    n_fe = options.n_elements
    hbar = length / n_fe
    fesd = options.fesd
    boundary_point = options.uses_right_boundary_point if fesd else None

    elements: list[Element] = []
    x_n = x_start
    start_n = start if fesd else None
    t_n = t_start
    for n in range(n_fe):
        h_n = _step_size(builder, options, hbar, f"{label}.h{n}") if fesd else hbar
        element = build_element(
            builder,
            reformulation,
            tab,
            x_start=x_n,
            h=h_n,
            u=u,
            p=p,
            start=start_n,
            boundary_point=boundary_point,
            label=f"{label}.e{n}",
            t_start=t_n,
        )
        t_n = None if t_n is None else t_n + h_n
        elements.append(element)
        x_n = element.x_end
        start_n = element.end

    if fesd:
        builder.equal(sum((e.h for e in elements), ca.SX(0)) - length)
        cross_complementarity = CROSS_COMPLEMENTARITY[options.cross_comp]
        for element in elements:
            cross_complementarity(builder, reformulation, element)
        equilibration = STEP_EQUILIBRATION[options.step_equilibration](
            StepEquilibrationData(
                builder, reformulation, elements, hbar, options.rho_h, options.rho_h_homotopy
            )
        )
        exits = _exit_conditions(builder, reformulation, tab, elements, control_jump)
    else:
        equilibration = exits = ()
        for element in elements:
            for stage in element.stages:
                builder.complementarity(
                    reformulation.stage_side(stage.alg), reformulation.point_side(stage.alg)
                )
    return Interval(
        elements=tuple(elements),
        u=u,
        length=length,
        step_equilibration=equilibration,
        exits=exits,
    )


def _step_size(
    builder: ProblemBuilder, options: DiscretizationOptions, hbar: ca.SX | float, name: str
) -> ca.SX:
    lo, hi = options.step_bounds
    if isinstance(hbar, ca.SX):
        # Free interval length (time-optimal problems): bounds become constraints.
        h = builder.variables.add(name, 1, 0.0, float("inf"), 0.0)
        builder.bound(h - lo * hbar, 0.0, float("inf"))
        builder.bound(h - hi * hbar, -float("inf"), 0.0)
        return h
    return builder.variables.add(name, 1, lo * hbar, hi * hbar, hbar)


def _exit_conditions(
    builder: ProblemBuilder,
    reformulation: Reformulation,
    tab: ButcherTableau,
    elements: list[Element],
    control_jump: ca.SX | float,
) -> tuple[ExitCondition, ...]:
    """Add the exit conditions at every element's left boundary that has a past.

    Cross complementarity places a boundary where a region *enters*
    (``lambda_i(t_b) = 0``). A pure exit, such as the end of a sliding mode,
    has no such equation: the leaving region's multiplier is zero on the
    surface anyway, and the exit is tangential, so the polynomial of the next
    element can leave early, run on the wrong side of the surface and come
    back before its first stage. With a continuous control what is missing
    is the continuity of the leaving weight, ``xi_j * theta_j(t_b^-) = 0``
    (zero at a true exit; see docs/sliding-exits.md). Where the control
    jumps, the weights may jump too and only the direction is left: the
    leaving multiplier must not decrease, ``xi_j theta_j(t_b^-) lambda_j'(t_b^+)
    >= 0``. Like exact step equilibration they belong to the exact problem:
    branch solves impose them, homotopies leave them out.
    """
    slope = tab.start_slope_weights
    out = []
    for n, element in enumerate(elements):
        back = element.start
        if back is None or back.side_end is None:
            continue
        if back.side_sum is None or back.point_sum is None:
            raise ValueError(f"element {n}: its start point has no side sums")
        fwd_stage, fwd_point = element_sums(reformulation, element)
        xi = reformulation.exit_indicator(back.side_sum, back.point_sum, fwd_stage, fwd_point)
        if int(xi.numel()) == 0:
            continue
        jump = control_jump if n == 0 else 0.0
        if not (isinstance(jump, float) and jump == 1.0):
            builder.equal((1.0 - jump) * xi * back.side_end, group=EXACT)
            out.append(ExitCondition(element=n, xi=xi, side_end=back.side_end))
        if not (isinstance(jump, float) and jump == 0.0):
            sides = [reformulation.point_side(back.alg)]
            sides += [reformulation.point_side(s.alg) for s in element.stages]
            lam_slope = weighted_sum(slope, sides)
            builder.bound(jump * xi * back.side_end * lam_slope, 0.0, float("inf"), group=BRANCH)
    return tuple(out)
