"""Programs with complementarity constraints: data, relaxations, homotopy, branch solves."""

from fesd.mpcc.homotopy import HomotopyOptions, HomotopySolver, MpccResult, NlpSolveStats
from fesd.mpcc.polish import (
    BranchNewton,
    BranchNlp,
    BranchSolution,
    branch_of,
    separable_support,
)
from fesd.mpcc.problem import Mpcc, load_nosbench
from fesd.mpcc.relaxations import RELAXATIONS, relax

__all__ = [
    "RELAXATIONS",
    "branch_of",
    "BranchNewton",
    "BranchNlp",
    "BranchSolution",
    "HomotopyOptions",
    "HomotopySolver",
    "Mpcc",
    "MpccResult",
    "NlpSolveStats",
    "load_nosbench",
    "relax",
    "separable_support",
]
