"""One integration interval of ``N_FE`` finite elements: time stepping or FESD.

Standard time stepping fixes ``h_n = T / N_FE`` and imposes stage-wise
complementarity. FESD [FESD §3] makes ``h_n`` unknowns with ``sum h_n = T``,
carries boundary multipliers across elements, imposes cross
complementarity between every stage of an element and every point of it,
and removes the spurious freedom in ``h_n`` by step equilibration.
"""

from __future__ import annotations

import casadi as ca

from fesd.discretization.builder import BRANCH, EXACT, HOMOTOPY, ProblemBuilder
from fesd.discretization.element import build_element, weighted_sum
from fesd.discretization.options import DiscretizationOptions
from fesd.discretization.variables import BoundaryPoint, Element, ExitCondition, Interval
from fesd.reformulation.base import Reformulation
from fesd.rk import ButcherTableau

__all__ = ["build_interval"]

# Scale of the tanh in the "l2_relaxed_scaled" surrogate (as in the FESD paper).
_ETA_SCALE = 0.1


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
) -> Interval:
    """Add one interval of length ``length`` starting at ``x_start``.

    ``control_jump`` is 1 where the control may change at the interval's
    start and 0 where it is continuous (a parameter in simulation): it picks
    the exit condition there (see `_exit_conditions`).

    ``start`` holds the multipliers at the interval's left boundary (from
    the previous interval, or from ``x_start`` for the first one); it is
    ignored for standard time stepping.
    """
    tab = options.tableau
    n_fe = options.n_elements
    hbar = length / n_fe
    fesd = options.fesd
    boundary_point = options.uses_right_boundary_point if fesd else None

    elements: list[Element] = []
    x_n = x_start
    start_n = start if fesd else None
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
        )
        elements.append(element)
        x_n = element.x_end
        start_n = element.end

    if fesd:
        builder.equal(sum(e.h for e in elements) - length)
        for element in elements:
            _cross_complementarity(builder, reformulation, options.cross_comp, element)
        equilibration = _step_equilibration(builder, reformulation, options, elements, hbar)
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


def _element_sums(reformulation: Reformulation, element: Element) -> tuple[ca.SX, ca.SX]:
    stage_sum = sum(reformulation.stage_side(a) for a in element.weighted_points)
    point_sum = sum(reformulation.point_side(a) for a in element.points)
    return stage_sum, point_sum


def _cross_complementarity(
    builder: ProblemBuilder, reformulation: Reformulation, mode: str, element: Element
) -> None:
    stage_sides = [reformulation.stage_side(a) for a in element.weighted_points]
    point_sides = [reformulation.point_side(a) for a in element.points]
    if mode == "stage_stage":
        for th in stage_sides:
            for lam in point_sides:
                builder.complementarity(th, lam)
    elif mode == "stage_fe":
        lam_sum = sum(point_sides)
        for th in stage_sides:
            builder.complementarity(th, lam_sum)
    elif mode == "fe_stage":
        th_sum = sum(stage_sides)
        for lam in point_sides:
            builder.complementarity(th_sum, lam)
    else:  # "fe_fe"
        builder.complementarity(sum(stage_sides), sum(point_sides))


def _step_equilibration(
    builder: ProblemBuilder,
    reformulation: Reformulation,
    options: DiscretizationOptions,
    elements: list[Element],
    hbar: ca.SX | float,
) -> tuple[tuple[ca.SX, ca.SX], ...]:
    """Add step equilibration; return ``(eta_n, dh_n)`` of every interior boundary (exact mode)."""
    mode = options.step_equilibration
    rho = options.rho_h
    exact: list[tuple[ca.SX, ca.SX]] = []
    if mode == "none":
        return ()
    # Normalised by hbar so that the weights mean the same for every step size.
    deviation = sum(((e.h - hbar) / hbar) ** 2 for e in elements)
    if mode == "exact" and options.rho_h_homotopy > 0:
        # Homotopy steering (see DiscretizationOptions.rho_h_homotopy).
        builder.add_cost(options.rho_h_homotopy * deviation, group=HOMOTOPY)
    if mode == "heuristic_mean":
        builder.add_cost(rho * deviation)
        return ()
    dhs = [(elements[n].h - elements[n - 1].h) / hbar for n in range(1, len(elements))]
    if mode == "heuristic_diff":
        builder.add_cost(rho * sum(dh**2 for dh in dhs))
        return ()
    sums = [_element_sums(reformulation, e) for e in elements]
    for n, dh in enumerate(dhs, start=1):
        (back_stage, back_point), (fwd_stage, fwd_point) = sums[n - 1], sums[n]
        upsilon = reformulation.switch_indicator(back_stage, back_point, fwd_stage, fwd_point)
        eta = _product(upsilon)
        if mode == "exact":
            # The exact condition of [FESD (31)], in its own group: imposed while a
            # homotopy still smears the switch, it pins the grid and makes the
            # relaxed NLPs infeasible; a penalty surrogate instead biases the
            # optimum. Homotopies leave it out; branch solves impose it.
            builder.equal(eta * dh, group=EXACT)
            exact.append((eta, dh))
        elif mode == "l2_relaxed":
            builder.add_cost(rho * eta * dh**2)
        else:  # "l2_relaxed_scaled"
            builder.add_cost(rho * ca.tanh(eta / _ETA_SCALE) * dh**2)
    return tuple(exact)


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
        fwd_stage, fwd_point = _element_sums(reformulation, element)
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


def _product(v: ca.SX) -> ca.SX:
    out = v[0]
    for k in range(1, int(v.numel())):
        out = out * v[k]
    return out
