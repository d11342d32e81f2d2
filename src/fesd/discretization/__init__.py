"""Discretisation of DCS intervals: RK elements, time stepping and FESD."""

from fesd.discretization.builder import BRANCH, EXACT, HOMOTOPY, MAIN, ProblemBuilder
from fesd.discretization.element import add_point_variables
from fesd.discretization.interval import build_interval
from fesd.discretization.options import (
    CROSS_COMP_MODES,
    LOBATTO_IIIC_LIMITATION,
    STEP_EQUILIBRATION_MODES,
    DiscretizationOptions,
    split_options,
)
from fesd.discretization.variables import (
    BoundaryPoint,
    Element,
    ExitCondition,
    Interval,
    StagePoint,
)

__all__ = [
    "BRANCH",
    "EXACT",
    "HOMOTOPY",
    "LOBATTO_IIIC_LIMITATION",
    "MAIN",
    "add_point_variables",
    "split_options",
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
