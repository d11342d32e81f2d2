"""The interface every DCS reformulation provides to the discretisation.

A reformulation turns the Filippov inclusion into algebraic variables and
conditions at two kinds of points of a finite element:

* *stage points* (RK stages), where the dynamics are evaluated and both
  sides of the complementarity live (Stewart: ``theta`` and ``lambda``);
* *boundary points* (element boundaries), where only the continuous
  multipliers live (Stewart: ``lambda`` and ``mu``).

Cross complementarity pairs the *stage side* of every stage with the
*point side* of every stage and boundary point of the same element.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["PointAlgebraics", "Reformulation", "StageAlgebraics", "VarSpec"]


@dataclass(frozen=True)
class VarSpec:
    """Name, size, bounds and default initial value of one block of variables."""

    name: str
    size: int
    lb: float
    ub: float
    init: float | np.ndarray


#: Values of a point's algebraic variables by block name (SX or numbers).
StageAlgebraics = Mapping[str, ca.SX]
PointAlgebraics = Mapping[str, ca.SX]


class Reformulation(ABC):
    """A dynamic complementarity system (DCS) for a `FilippovModel`."""

    name: str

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
        inactive regions are at least ``inactive_floor``."""
        return {}

    @abstractmethod
    def filippov_multipliers(self, x: ca.SX, p: ca.SX, alg: StageAlgebraics) -> ca.SX:
        """Convex-combination weights ``theta`` of all regions, concatenated."""
