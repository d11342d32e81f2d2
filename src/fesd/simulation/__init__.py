"""Simulation: one step problem built once, then stepped (`simulate`, `Simulator`).

Rooms: `options` (`SimulationOptions`), `step_problem` (the MPCC of one step, its
switch prediction and readout), `stepping` (the loop: predicted steps, homotopy
steps, split steps, the result), `batch` (runs on executors), `simulator` (the
entry points) and `sensitivity` (derivatives of the discrete map).
"""

from fesd.simulation.options import COMPILE_AFTER, STEP_SOLVERS, SimulationOptions
from fesd.simulation.simulator import Simulator, simulate
from fesd.simulation.step_problem import StepProblem

__all__ = [
    "COMPILE_AFTER",
    "STEP_SOLVERS",
    "SimulationOptions",
    "Simulator",
    "StepProblem",
    "simulate",
]
