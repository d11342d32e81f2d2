"""Programs with complementarity constraints: data, relaxations, homotopy, branch solves.

The active-set method (`ActiveSetSolver`, `ActiveSetOptions`,
`classify_stationarity`) and the method dispatch (`solve`, `METHODS`,
`DEFAULT_METHOD`) are loaded on first access: a simulation needs neither,
and ``import fesd`` stays fast.
"""

import importlib
from typing import TYPE_CHECKING

from fesd.mpcc.branch import (
    BranchDerivative,
    BranchNewton,
    BranchNlp,
    BranchSolution,
    bound_anchors,
    branch_by_trend,
    branch_ipopt,
    branch_of,
    separable_support,
    side_floors,
)
from fesd.mpcc.homotopy import (
    HomotopyOptions,
    HomotopyRun,
    HomotopySolver,
    HomotopyState,
    MpccResult,
    NlpSolveStats,
    PhaseStats,
    Relaxation,
)
from fesd.mpcc.ipopt_stats import succeeded as ipopt_succeeded
from fesd.mpcc.problem import Mpcc, example_mpcc, load_nosbench, save_nosbench
from fesd.mpcc.relaxations import RELAXATIONS, relax

__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "RELAXATIONS",
    "ActiveSetOptions",
    "ActiveSetSolver",
    "PhaseStats",
    "classify_stationarity",
    "solve",
    "branch_of",
    "BranchDerivative",
    "BranchNewton",
    "BranchNlp",
    "BranchSolution",
    "HomotopyOptions",
    "HomotopyRun",
    "HomotopySolver",
    "HomotopyState",
    "InfeasibilityCertificate",
    "Mpcc",
    "MpccResult",
    "MpccSolver",
    "NlpSolveStats",
    "Relaxation",
    "example_mpcc",
    "ipopt_succeeded",
    "load_nosbench",
    "minimise_violation",
    "relax",
    "save_nosbench",
    "bound_anchors",
    "branch_by_trend",
    "branch_ipopt",
    "separable_support",
    "side_floors",
]

if TYPE_CHECKING:  # the names below, as type checkers see them
    from fesd.mpcc.active_set import ActiveSetOptions, ActiveSetSolver, classify_stationarity
    from fesd.mpcc.infeasibility import InfeasibilityCertificate, minimise_violation
    from fesd.mpcc.methods import DEFAULT_METHOD, METHODS, MpccSolver, solve

#: Names loaded on first access (PEP 562), by the submodule that defines them.
_LAZY = {
    "ActiveSetOptions": "active_set",
    "ActiveSetSolver": "active_set",
    "classify_stationarity": "active_set",
    "DEFAULT_METHOD": "methods",
    "InfeasibilityCertificate": "infeasibility",
    "minimise_violation": "infeasibility",
    "METHODS": "methods",
    "MpccSolver": "methods",
    "solve": "methods",
}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        value = getattr(importlib.import_module(f"fesd.mpcc.{_LAZY[name]}"), name)
        globals()[name] = value  # later accesses do not come here
        return value
    raise AttributeError(f"module 'fesd.mpcc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
