"""Programs with complementarity constraints: data, relaxations, homotopy, branch solves."""

from fesd.mpcc.homotopy import HomotopyOptions, HomotopySolver, MpccResult, NlpSolveStats
from fesd.mpcc.polish import BranchNewton, BranchSolution
from fesd.mpcc.problem import Mpcc, load_nosbench
from fesd.mpcc.relaxations import RELAXATIONS, relax

__all__ = [
    "RELAXATIONS",
    "BranchNewton",
    "BranchSolution",
    "HomotopyOptions",
    "HomotopySolver",
    "Mpcc",
    "MpccResult",
    "NlpSolveStats",
    "load_nosbench",
    "relax",
]
