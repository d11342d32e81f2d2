"""Direct optimal control of Filippov systems with FESD [FESD §5] (`Ocp`).

Rooms: `syntax` (costs, constraints, `OcpData`), `options` (`OcpOptions`,
`FreeTime`, `default_solver`), `problem` (`Ocp`: the problem as written on
paper), `transcription` (its MPCCs, readout and initial guess) and `solver`
(the homotopy and the branch NLPs that finish it).
"""

from fesd.optimal_control.options import METHODS, FreeTime, OcpOptions, default_solver
from fesd.optimal_control.problem import Ocp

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

__all__ = [
    "METHODS",
    "Constraint",
    "Cost",
    "CostTerm",
    "Evaluated",
    "FreeTime",
    "Ocp",
    "OcpData",
    "OcpOptions",
    "as_cost",
    "default_solver",
    "parse_comparison",
    "term_of",
]
