"""One finite element: RK stage equations plus the DCS conditions at its points.

Written once for every reformulation: the reformulation supplies the
algebraic blocks and conditions, this module the Runge–Kutta structure
(integral form, stage states as unknowns):

    x_{n,i} = x_n + h_n sum_j a_ij f(x_{n,j}, z_{n,j}),
    x_{n+1} = x_n + h_n sum_i b_i f(x_{n,i}, z_{n,i}).
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca

from fesd.discretization.builder import HOMOTOPY, ProblemBuilder
from fesd.discretization.variables import BoundaryPoint, Element, StagePoint
from fesd.reformulation import Reformulation, VarSpec
from fesd.rk import ButcherTableau

__all__ = ["add_point_variables", "build_element", "weighted_sum"]


def weighted_sum(weights, terms) -> ca.SX:
    """``sum_i weights[i] * terms[i]`` of equally shaped SX terms, skipping zero weights."""
    terms = list(terms)
    return sum(
        (float(w) * t for w, t in zip(weights, terms, strict=True) if w != 0.0),
        ca.SX.zeros(terms[0].shape),
    )


def add_point_variables(
    builder: ProblemBuilder, layout: tuple[VarSpec, ...], label: str
) -> dict[str, ca.SX]:
    """Create one block of decision variables per entry of a reformulation layout."""
    return {
        spec.name: builder.variables.add(
            f"{label}.{spec.name}", spec.size, spec.lb, spec.ub, spec.init
        )
        for spec in layout
    }


def build_element(
    builder: ProblemBuilder,
    reformulation: Reformulation,
    tab: ButcherTableau,
    *,
    x_start: ca.SX,
    h: ca.SX | float,
    u: ca.SX,
    p: ca.SX,
    start: BoundaryPoint | None,
    boundary_point: bool | None,
    label: str,
    t_start: ca.SX | float | None = None,
) -> Element:
    """Add the unknowns and equations of one finite element to ``builder``.

    Parameters
    ----------
    x_start : SX, shape (n_x,)
        State at the left boundary (a variable or parameter of the caller).
    h : SX or float
        Element length (a decision variable for FESD).
    start : BoundaryPoint or None
        Left-boundary multipliers (continuity with the previous element);
        ``None`` for standard time stepping.
    boundary_point : bool or None
        ``None``: no right-boundary multipliers (standard time stepping).
        ``False``: the last stage's multipliers serve as the right boundary
        (exact for stiffly accurate tableaus). ``True``: add a right
        boundary point with its own multipliers [FESD (33)].
    t_start : SX or float, optional
        Time at the left boundary, required for a time-dependent model: its
        functions see ``t_start + c_i h`` at stage ``i`` and ``t_start + h`` at
        the right boundary (an expression of the element lengths for FESD).
    """
    model = reformulation.model
    if model.time_dependent and t_start is None:
        raise ValueError("t_start: the model depends on time; give the element's start time")
    n_x = int(x_start.numel())
    n_s = tab.n_stages
    stages = []
    for i in range(n_s):
        x_i = builder.variables.add(f"{label}.x{i + 1}", n_x)
        alg_i = add_point_variables(builder, reformulation.stage_layout(), f"{label}.s{i + 1}")
        t_i = None if t_start is None else t_start + float(tab.c[i]) * h
        stages.append(StagePoint(x=x_i, alg=alg_i, pt=model.with_time(p, t_i)))
    # The parameters (and time) the right boundary's functions see.
    p_end = model.with_time(p, None if t_start is None else t_start + h)
    rhs = tuple(reformulation.rhs(s.x, u, s.pt, s.alg) for s in stages)

    for i, stage in enumerate(stages):
        builder.equal(stage.x - x_start - h * weighted_sum(tab.A[i], rhs))
        builder.equal(reformulation.stage_conditions(stage.x, stage.pt, stage.alg))

    sides = [reformulation.stage_side(s.alg) for s in stages]
    side_end = weighted_sum(tab.end_weights, sides)
    # Projection of the end point onto a sliding surface (see below).
    projected = (
        bool(boundary_point) and not tab.is_stiffly_accurate and bool(reformulation.end_layout())
    )
    alg_projection: dict[str, ca.SX] = {}
    if tab.is_stiffly_accurate:
        x_end = stages[-1].x
    else:
        x_end = builder.variables.add(f"{label}.x_end", n_x)
        increment = weighted_sum(tab.b, rhs)
        if projected:
            # Gauss-Legendre's end point drifts off a sliding manifold (its stages
            # lie on it, the end does not), while the boundary multipliers ask it
            # to lie on it: one equation too many per sliding element. The end
            # point is moved along the fields of the regions active in the
            # element, F (theta_end - theta(1)), with weights theta_end at the end
            # that are complementary to the element's multipliers: no move
            # outside sliding modes, a projection onto the surface in them.
            alg_projection = add_point_variables(
                builder, reformulation.end_layout(), f"{label}.end"
            )
            builder.equal(reformulation.end_conditions(alg_projection))
            increment = increment + reformulation.end_correction(
                x_end, u, p_end, alg_projection, side_end
            )
            # A relaxed homotopy would use the move as one more control while its
            # weights are smeared, so its NLPs do without it (plain
            # Gauss-Legendre); the branch solves that finish it project.
            move = reformulation.stage_side(alg_projection) - side_end
            builder.equal(move, group=HOMOTOPY)
        builder.equal(x_end - x_start - h * increment)

    end: BoundaryPoint | None
    if boundary_point is None:
        end = None
    else:
        points = [start.alg] if start is not None else []
        points += [s.alg for s in stages]
        alg_end: Mapping[str, ca.SX]
        if boundary_point:
            alg_end = add_point_variables(builder, reformulation.point_layout(), f"{label}.end")
            builder.equal(reformulation.point_conditions(x_end, p_end, alg_end))
            points.append(alg_end)
            if projected:
                alg_end = {**alg_end, **alg_projection}
                side_end = reformulation.stage_side(alg_end)
                sides.append(side_end)
        else:
            alg_end = stages[-1].alg
        end = BoundaryPoint(
            alg=alg_end,
            side_end=side_end,
            side_sum=sum(sides, ca.SX(0)),
            point_sum=sum((reformulation.point_side(a) for a in points), ca.SX(0)),
        )

    return Element(
        h=h,
        x_start=x_start,
        x_end=x_end,
        stages=tuple(stages),
        start=start,
        end=end,
        rhs=rhs,
        projected_end=projected,
    )
