"""The interface every DCS reformulation provides to the discretisation.

A reformulation turns the Filippov inclusion into algebraic variables and
conditions at two kinds of points of a finite element:

* *stage points* (RK stages), where the dynamics are evaluated and both
  sides of the complementarity live (Stewart: ``theta`` and ``lambda``);
* *boundary points* (element boundaries), where only the continuous
  multipliers live (Stewart: ``lambda`` and ``mu``).

Cross complementarity pairs the *stage side* of every stage with the
*point side* of every stage and boundary point of the same element.

What the layers above may rely on (and nothing else: the discretisation,
`fesd.simulate` and `fesd.ocp` never name a block):

* blocks: `stage_layout` and `point_layout` name the algebraic blocks of a
  stage point and of a boundary point (`VarSpec`: name, size, bounds, start);
  dicts of algebraics (`StageAlgebraics`, `PointAlgebraics`, and the NumPy
  dicts of `point_values`, `stage_guess`, `next_stage_guess`) have exactly
  these keys. The Stewart blocks are ``theta`` (``n_theta``), ``lam``
  (``n_theta``) and ``mu`` (one per subsystem) at a stage, ``lam`` and ``mu``
  at a boundary point; the smoothing reformulation has none.
* sides: `stage_side` and `point_side` are vectors of one length ``n_side``
  whose entries are grouped (`active_sets`: one group per subsystem for
  Stewart); an entry is *active* where its stage side is positive.
* results: `stage_outputs` gives what a simulation reports per stage
  (`SimResult.theta`, ``lam``, ``mu``), `filippov_multipliers` the weights.
* parameters and time: every ``p`` argument is the model's `FilippovModel.pt`,
  the parameters followed by the time of the point for a time-dependent
  model (``p`` alone otherwise); the discretisation passes each point its
  own time (``t_n + c_i h_n`` at a stage), so a reformulation builds its
  functions of ``model.pt`` and never sees time apart from that.
* guesses (simulation): `stage_guess` and `next_stage_guess` start each
  step; by default every block at its `VarSpec` start value.
* switch prediction (simulation, optional): a reformulation that also
  derives from `SwitchPrediction` (`switch_options`: "which entries could
  enter or leave from here"; `switch_guess`) lets the stepping loop locate
  a switch by branch solves without knowing what the entries mean. One
  without it needs only the abstract methods of `Reformulation`: every step
  that the carried-over active set does not solve goes to the homotopy.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fesd.model import FilippovModel

__all__ = [
    "PointAlgebraics",
    "Reformulation",
    "StageAlgebraics",
    "SwitchOption",
    "SwitchPrediction",
    "VarSpec",
    "predicts_switches",
]


@dataclass(frozen=True)
class VarSpec:
    """Name, size, bounds and default initial value of one block of variables."""

    name: str
    size: int
    lb: float
    ub: float
    init: float | np.ndarray


@dataclass(frozen=True)
class SwitchOption:
    """A switch that a failed prediction points to, in one group of the sides.

    ``group``: which group (Stewart: subsystem) switches; ``sets``: the
    active sets of that group to try, most likely first; ``entering`` /
    ``leaving``: boolean masks over the side entries whose sign went wrong
    (point side negative: wants to enter; stage side negative: wants to
    leave), from which the stepping loop estimates the switch time.
    """

    group: int
    sets: tuple[frozenset[int], ...]
    entering: np.ndarray
    leaving: np.ndarray


#: Values of a point's algebraic variables by block name (SX or numbers).
StageAlgebraics = Mapping[str, ca.SX]
PointAlgebraics = Mapping[str, ca.SX]


class Reformulation(ABC):
    """A dynamic complementarity system (DCS) for a `FilippovModel` (``model``)."""

    name: str
    model: FilippovModel

    @abstractmethod
    def stage_layout(self) -> tuple[VarSpec, ...]:
        """Algebraic variable blocks of one stage point."""

    @abstractmethod
    def point_layout(self) -> tuple[VarSpec, ...]:
        """Algebraic variable blocks of one boundary point."""

    @abstractmethod
    def rhs(self, x: ca.SX, u: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        """State derivative at a stage point."""

    @abstractmethod
    def stage_conditions(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        """Algebraic equations (``= 0``) at a stage point."""

    @abstractmethod
    def point_conditions(self, x: ca.SX, p: ca.SX, alg: PointAlgebraics) -> ca.SX:
        """Algebraic equations (``= 0``) at a boundary point."""

    @abstractmethod
    def stage_side(self, alg: StageAlgebraics) -> ca.SX:
        """Stage side of the complementarity (Stewart: ``theta``)."""

    @abstractmethod
    def point_side(self, alg: StageAlgebraics | PointAlgebraics) -> ca.SX:
        """Point side of the complementarity (Stewart: ``lambda``)."""

    @abstractmethod
    def point_values(self, x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """Boundary multipliers of a known state (used for the initial point)."""

    @abstractmethod
    def switch_indicator(
        self,
        back_stage: ca.SX,
        back_point: ca.SX,
        fwd_stage: ca.SX,
        fwd_point: ca.SX,
    ) -> ca.SX:
        """``upsilon`` of [FESD (31)] from per-element sums of both sides.

        Zero in some component exactly when the active set changes across
        the boundary between the backward and the forward element.
        """

    def end_layout(self) -> tuple[VarSpec, ...]:
        """Weight blocks of a projected end point (none: no projection)."""
        return ()

    def end_conditions(self, alg: PointAlgebraics) -> ca.SX:
        """Equations (``= 0``) of the end point's weights."""
        return ca.SX(0, 1)

    def end_correction(
        self, x: ca.SX, u: ca.SX, p: ca.SX, alg: PointAlgebraics, side_end: ca.SX
    ) -> ca.SX:
        """Move of the end point per unit step, from its weights and the stage side
        extrapolated to the end (``side_end``); zero outside sliding modes."""
        return ca.SX.zeros(x.shape)

    @abstractmethod
    def exit_indicator(
        self, back_stage: ca.SX, back_point: ca.SX, fwd_stage: ca.SX, fwd_point: ca.SX
    ) -> ca.SX:
        """``xi`` of the exit condition ``xi_j * theta_j(t_b^-) = 0`` at a boundary ``t_b``.

        From per-element sums of both sides before and after the boundary
        (as in `switch_indicator`). Positive in entry ``j``
        exactly when ``j`` is inactive after the boundary and nothing enters
        its group there (a *pure exit*, such as the end of a sliding mode);
        zero otherwise. A pure exit is tangential: the leaving weight reaches
        zero continuously, and this condition is what places it.
        """

    @abstractmethod
    def pure_exits(self, before: frozenset[int], after: frozenset[int]) -> frozenset[int]:
        """Entries of the stage side active ``before`` a boundary that leave in a pure exit.

        ``before``/``after``: active entries (indices into the stage side) of
        the elements on either side. An entry leaves in a pure exit when it
        is inactive after and no entry of its group becomes active.
        """

    def stage_guess(
        self,
        x: np.ndarray,
        p: np.ndarray,
        active: list[frozenset[int]] | None = None,
        inactive_floor: float = 0.0,
    ) -> dict[str, np.ndarray]:
        """A consistent guess of the stage algebraics at a known state, optionally
        with given active regions (one set per subsystem); point-side values of
        inactive regions are at least ``inactive_floor``. By default every block
        (stage and end point) at its `VarSpec` start value, whatever the state."""
        return {
            spec.name: np.broadcast_to(np.asarray(spec.init, dtype=float), (spec.size,)).copy()
            for spec in (*self.stage_layout(), *self.end_layout())
        }

    @abstractmethod
    def filippov_multipliers(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        """Convex-combination weights ``theta`` of all regions, concatenated."""

    def stage_outputs(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> dict[str, ca.SX]:
        """What a simulation reports at a stage: ``theta`` (Filippov weights,
        ``n_theta``), ``lam`` (multipliers of the regions, ``n_theta``) and ``mu``
        (one per subsystem). By default the weights and zero multipliers."""
        theta = self.filippov_multipliers(x, p, alg)
        return {
            "theta": theta,
            "lam": ca.SX.zeros(theta.shape),
            "mu": ca.SX.zeros(self.model.n_subsystems),
        }

    def active_sets(self, side: np.ndarray, threshold: float) -> list[frozenset[int]]:
        """Active entries of one stage's stage side, one set per group (indices
        local to the group); an entry is active above ``threshold``. By default
        one group holding every entry."""
        return [frozenset(np.flatnonzero(np.asarray(side) > threshold).tolist())]

    def next_stage_guess(
        self, x: np.ndarray, p: np.ndarray, last: Mapping[str, np.ndarray]
    ) -> dict[str, np.ndarray]:
        """Stage algebraics to start the next step from, at its initial state
        ``x``, given the blocks of the last stage of the step just done. By
        default `stage_guess` at ``x``."""
        return self.stage_guess(x, p)

    def symbolic_point_values(self, x: ca.SX, p: ca.SX) -> dict[str, ca.SX] | None:
        """`point_values` as expressions of ``x, p`` (the same operations, so the same
        numbers); None where the reformulation does not give them (a simulation
        then prepares each step in Python)."""
        return None

    def symbolic_next_guess(
        self, x: ca.SX, p: ca.SX, last: Mapping[str, ca.SX]
    ) -> dict[str, ca.SX] | None:
        """`next_stage_guess` as expressions of ``x, p`` and the last stage's blocks
        ``last`` (the same operations, so the same numbers); None where the
        reformulation does not give it (by default: `stage_guess` chooses its
        active set in Python)."""
        return None


class SwitchPrediction(ABC):
    """The optional part of a `Reformulation`: locating a switch by branch solves.

    Derive a reformulation from both (``class R(Reformulation,
    SwitchPrediction)``) to let a simulation step that the carried-over
    active set does not solve try the switches `switch_options` points to,
    with `switch_guess` as starting points, before the homotopy (step
    method ``"predicted_switch"``). Without it such a step goes to the
    homotopy at once.
    """

    @abstractmethod
    def switch_options(
        self,
        active: list[frozenset[int]],
        side_min: np.ndarray,
        point_min: np.ndarray,
        tol: float,
    ) -> list[SwitchOption]:
        """Which entries could enter or leave from here.

        ``active``: the active sets (`active_sets`) a prediction carried over
        the step; ``side_min``, ``point_min``: the smallest value of every
        entry of the stage and point sides over the stages of that failed
        prediction; ``tol``: how negative a value must be to count. None
        (an empty list) sends the step to the homotopy.
        """

    @abstractmethod
    def switch_guess(
        self,
        x: np.ndarray,
        p: np.ndarray,
        sets: list[frozenset[int]],
        active: list[frozenset[int]],
        side_before: np.ndarray,
        inactive_floor: float,
    ) -> dict[str, np.ndarray]:
        """Stage algebraics at ``x`` with ``sets`` active, for an element after a
        switch from ``active``; ``side_before`` is the stage side the previous
        step ended with (zeros at the initial time)."""


def predicts_switches(reformulation: Reformulation) -> bool:
    """Whether ``reformulation`` provides switch prediction (`SwitchPrediction`)."""
    return isinstance(reformulation, SwitchPrediction)
