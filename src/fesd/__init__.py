"""fesd: Finite Elements with Switch Detection for nonsmooth dynamical systems.

Simulation and optimal control of Filippov systems with the FESD method.
The modules `fesd.plot` (Matplotlib), `fesd.reference`, `fesd.systems`,
`fesd.gallery` and `fesd.optimal_control` (with `Ocp`, `OcpOptions`, `Constraint`,
`Cost`, `FreeTime` and the methods `Fesd`, `TimeStepping`, `Smoothing`) are
loaded on first access, as are SciPy and the active-set MPCC method, so
``import fesd`` stays fast and imports neither SciPy nor Matplotlib;
``fesd.plot.plot_ocp(...)`` and ``fesd.Ocp(...)`` work after ``import fesd``.

References
----------
Docstrings cite these works by key, with the paper's equation (``(31)``)
or section (``§5``) numbers, e.g. ``[FESD (31)]``.

[FESD] A. Nurkanović, M. Sperl, S. Albrecht, M. Diehl, "Finite elements
with switch detection for direct optimal control of nonsmooth systems",
Numerische Mathematik 156(3):1115–1162, 2024. doi:10.1007/s00211-024-01412-z,
arXiv:2205.05337.

[HEAV] A. Nurkanović, A. Pozharskiy, J. Frey, M. Diehl, "Finite elements
with switch detection for numerical optimal control of nonsmooth dynamical
systems with set-valued Heaviside step functions", Nonlinear Analysis:
Hybrid Systems 54:101518, 2024. arXiv:2307.03482.

[MPCC] A. Nurkanović, A. Pozharskiy, M. Diehl, "Solving mathematical
programs with complementarity constraints arising in nonsmooth optimal
control", Vietnam Journal of Mathematics, 2024. arXiv:2312.11022.

[Stewart 1990] D. E. Stewart, "A high accuracy method for solving ODEs with
discontinuous right-hand side", Numerische Mathematik 58(1):299–328, 1990
(the dynamic complementarity system, DCS).
"""

import importlib

from fesd.discretization import DiscretizationOptions
from fesd.model import FilippovModel, FilippovSubsystem
from fesd.mpcc import HomotopyOptions, HomotopySolver, Mpcc, MpccResult, load_nosbench
from fesd.progress import Progress, ProgressPrinter
from fesd.results import OcpResult, Sensitivities, SimResult, StepStats
from fesd.rk import ButcherTableau, tableau
from fesd.simulation import SimulationOptions, Simulator, simulate
from fesd.status import Interrupted, Status

__version__ = "0.1.0"

__all__ = [
    "ButcherTableau",
    "Constraint",
    "Cost",
    "FreeTime",
    "DiscretizationOptions",
    "Fesd",
    "FilippovModel",
    "FilippovSubsystem",
    "HomotopyOptions",
    "HomotopySolver",
    "Interrupted",
    "Mpcc",
    "MpccResult",
    "Ocp",
    "OcpOptions",
    "OcpResult",
    "Progress",
    "ProgressPrinter",
    "Sensitivities",
    "SimResult",
    "SimulationOptions",
    "Simulator",
    "Smoothing",
    "Status",
    "StepStats",
    "TimeStepping",
    "load_nosbench",
    "simulate",
    "tableau",
]

#: Submodules imported on first attribute access (PEP 562): Matplotlib and
#: SciPy's integrators are only loaded when a user reaches for them.
LAZY_SUBMODULES = (
    "contact",
    "gallery",
    "optimal_control",
    "plot",
    "reference",
    "systems",
)
#: Top-level names loaded on first access, by the submodule that defines them.
LAZY_NAMES = {
    name: "optimal_control"
    for name in (
        "Constraint",
        "Cost",
        "Fesd",
        "FreeTime",
        "Ocp",
        "OcpOptions",
        "Smoothing",
        "TimeStepping",
    )
}


def __getattr__(name: str) -> object:
    if name in LAZY_SUBMODULES:
        # import_module also binds the submodule as an attribute of fesd.
        return importlib.import_module(f"fesd.{name}")
    if name in LAZY_NAMES:
        value = getattr(importlib.import_module(f"fesd.{LAZY_NAMES[name]}"), name)
        globals()[name] = value  # later accesses do not come here
        return value
    raise AttributeError(f"module 'fesd' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(LAZY_SUBMODULES) | set(LAZY_NAMES))
