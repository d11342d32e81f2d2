"""Direct optimal control of Filippov systems with FESD [FESD §5] (`Ocp`).

Rooms: `syntax` (costs, constraints, `OcpData`), `methods` (the
transcription methods `Fesd`, `TimeStepping`, `Smoothing`), `options`
(`OcpOptions`, `FreeTime`, `default_solver`), `problem` (`Ocp`: the problem
as written on paper), `transcription` (`Transcription`: its MPCCs, readout
`OcpReadout` and initial guess) and `solver` (`OcpSolver`: the homotopy and
the branch NLPs that finish it).
"""

from fesd.optimal_control.methods import METHODS, Fesd, OcpMethod, Smoothing, TimeStepping
from fesd.optimal_control.options import FreeTime, OcpOptions, default_solver
from fesd.optimal_control.problem import Ocp
from fesd.optimal_control.solver import OcpSolver

# The syntax pieces too, for problem front ends of other models (fesd.contact).
from fesd.optimal_control.syntax import (
    Constraint,
    Cost,
    CostTerm,
    Evaluated,
    OcpData,
    as_cost,
    parse_comparison,
    term_of,
)
from fesd.optimal_control.transcription import (
    ElementBoundary,
    OcpReadout,
    Transcription,
    UndefinedGuess,
)

__all__ = [
    "METHODS",
    "Constraint",
    "Cost",
    "CostTerm",
    "ElementBoundary",
    "Evaluated",
    "Fesd",
    "FreeTime",
    "Ocp",
    "OcpData",
    "OcpMethod",
    "OcpOptions",
    "OcpReadout",
    "OcpSolver",
    "Smoothing",
    "TimeStepping",
    "Transcription",
    "UndefinedGuess",
    "as_cost",
    "default_solver",
    "parse_comparison",
    "term_of",
]
