"""Discretisation of DCS intervals: RK elements, time stepping and FESD."""

from fesd.discretization.builder import ProblemBuilder
from fesd.discretization.interval import build_interval
from fesd.discretization.options import (
    CROSS_COMP_MODES,
    STEP_EQUILIBRATION_MODES,
    DiscretizationOptions,
)
from fesd.discretization.variables import (
    BoundaryPoint,
    Element,
    ExitCondition,
    Interval,
    StagePoint,
)

__all__ = [
    "CROSS_COMP_MODES",
    "STEP_EQUILIBRATION_MODES",
    "BoundaryPoint",
    "DiscretizationOptions",
    "Element",
    "ExitCondition",
    "Interval",
    "ProblemBuilder",
    "StagePoint",
    "build_interval",
]
