"""Named, structured containers for the unknowns of a discretised problem.

Every block of decision variables is created through `VariableRegistry`,
which records its name and position in the stacked vector ``w``. The
structured containers (`StagePoint`, `Element`, `Interval`) hold the CasADi
symbols by meaning, so that any quantity can be read back from a solution
by name instead of by integer offsets.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fesd._validate import symbol_id

__all__ = [
    "BoundaryPoint",
    "Element",
    "ExitCondition",
    "Interval",
    "ParameterRegistry",
    "StagePoint",
    "VariableRegistry",
]


class VariableRegistry:
    """Collects decision-variable blocks with bounds and initial guesses."""

    def __init__(self) -> None:
        self._symbols: list[ca.SX] = []
        self._lb: list[np.ndarray] = []
        self._ub: list[np.ndarray] = []
        self._init: list[np.ndarray] = []
        self._slices: dict[str, slice] = {}
        self._n = 0
        # Position in w of every symbol (by identity), and its (block, offset).
        self._positions: dict[int, int] = {}
        self._block_of: list[tuple[int, int]] = []

    def add(
        self,
        name: str,
        size: int,
        lb: float | np.ndarray = -np.inf,
        ub: float | np.ndarray = np.inf,
        init: float | np.ndarray = 0.0,
    ) -> ca.SX:
        """Create a block of ``size`` symbols and return it as an SX column."""
        if name in self._slices:
            raise ValueError(f"variable block {name!r} exists already")
        sym = ca.SX.sym(name, size)
        self._symbols.append(sym)
        self._lb.append(np.broadcast_to(np.asarray(lb, dtype=float), (size,)).copy())
        self._ub.append(np.broadcast_to(np.asarray(ub, dtype=float), (size,)).copy())
        self._init.append(np.broadcast_to(np.asarray(init, dtype=float), (size,)).copy())
        self._slices[name] = slice(self._n, self._n + size)
        block = len(self._symbols) - 1
        for i in range(size):
            self._positions[symbol_id(sym[i])] = self._n + i
            self._block_of.append((block, i))
        self._n += size
        return sym

    def index(self, expr: ca.SX | float) -> np.ndarray:
        """Positions in ``w`` of the entries of a matrix of decision-variable symbols
        (a number, such as a fixed step size, is none)."""
        if not isinstance(expr, ca.SX):
            raise ValueError(f"expected decision-variable symbols, got the number {expr!r}")
        out = np.empty(expr.shape, dtype=int)
        for r in range(expr.size1()):
            for c in range(expr.size2()):
                e = expr[r, c]
                pos = self._positions.get(symbol_id(e)) if e.is_symbolic() else None
                if pos is None:
                    raise ValueError(f"entry ({r}, {c}) is not a decision variable")
                out[r, c] = pos
        return out

    def set_bounds(self, expr: ca.SX, lb: np.ndarray, ub: np.ndarray) -> None:
        """Intersect the bounds of the decision variables in ``expr`` with ``[lb, ub]``."""
        idx = self.index(ca.vec(expr)).ravel()
        lb = np.broadcast_to(np.asarray(lb, dtype=float), idx.shape)
        ub = np.broadcast_to(np.asarray(ub, dtype=float), idx.shape)
        for i, lo, hi in zip(idx, lb, ub, strict=True):
            block, offset = self._block_of[int(i)]
            self._lb[block][offset] = max(self._lb[block][offset], lo)
            self._ub[block][offset] = min(self._ub[block][offset], hi)

    def __len__(self) -> int:
        return self._n

    def slice_of(self, name: str) -> slice:
        return self._slices[name]

    @property
    def w(self) -> ca.SX:
        return ca.vertcat(*self._symbols) if self._symbols else ca.SX(0, 1)

    @property
    def lbw(self) -> np.ndarray:
        return np.concatenate(self._lb) if self._lb else np.zeros(0)

    @property
    def ubw(self) -> np.ndarray:
        return np.concatenate(self._ub) if self._ub else np.zeros(0)

    @property
    def w0(self) -> np.ndarray:
        return np.concatenate(self._init) if self._init else np.zeros(0)


class ParameterRegistry:
    """Collects parameter blocks with default values."""

    def __init__(self) -> None:
        self._symbols: list[ca.SX] = []
        self._values: list[np.ndarray] = []
        self._slices: dict[str, slice] = {}
        self._n = 0

    def add(self, name: str, size: int, value: float | np.ndarray = 0.0) -> ca.SX:
        if name in self._slices:
            raise ValueError(f"parameter block {name!r} exists already")
        sym = ca.SX.sym(name, size)
        self._symbols.append(sym)
        self._values.append(np.broadcast_to(np.asarray(value, dtype=float), (size,)).copy())
        self._slices[name] = slice(self._n, self._n + size)
        self._n += size
        return sym

    def slice_of(self, name: str) -> slice:
        return self._slices[name]

    @property
    def p(self) -> ca.SX:
        return ca.vertcat(*self._symbols) if self._symbols else ca.SX(0, 1)

    @property
    def p0(self) -> np.ndarray:
        return np.concatenate(self._values) if self._values else np.zeros(0)


@dataclass(frozen=True)
class StagePoint:
    """One RK stage: its state, its algebraic blocks (by reformulation name) and the
    parameters its model functions see (`FilippovModel.pt`: ``p``, followed by the
    stage time ``t_n + c_i h_n`` for a time-dependent model)."""

    x: ca.SX
    alg: Mapping[str, ca.SX]
    pt: ca.SX


@dataclass(frozen=True)
class BoundaryPoint:
    """Multipliers at an element boundary (blocks of the reformulation's point layout).

    ``side_end``, ``side_sum`` and ``point_sum`` describe the element that
    ends here (its stage side at the right end, e.g. ``theta(t_b^-)``, and
    the sums of its stage and point sides); ``None`` where nothing precedes
    the boundary. The exit condition of the element that starts here uses
    them.
    """

    alg: Mapping[str, ca.SX]
    side_end: ca.SX | None = None
    side_sum: ca.SX | None = None
    point_sum: ca.SX | None = None


@dataclass(frozen=True)
class ExitCondition:
    """``xi * side_end = 0`` at the left boundary of element ``element`` of an interval.

    ``xi`` is the reformulation's exit indicator, ``side_end`` the stage side
    of the preceding element at the boundary (``theta(t_b^-)``).
    """

    element: int
    xi: ca.SX
    side_end: ca.SX


@dataclass(frozen=True)
class Element:
    """A finite element ``[t_n, t_n + h_n]``.

    ``start`` holds the left-boundary multipliers (``lambda_{n,0}``),
    ``end`` the right ones: the last stage for stiffly accurate tableaus, an
    extra right boundary point otherwise (Gauss–Legendre), or ``None`` for
    standard time stepping where boundary multipliers are not used.
    ``projected_end``: the end point also carries weights and is projected
    onto sliding surfaces (Gauss–Legendre FESD). ``h`` is a number where the
    step sizes are fixed (standard time stepping).
    """

    h: ca.SX | float
    x_start: ca.SX
    x_end: ca.SX
    stages: tuple[StagePoint, ...]
    start: BoundaryPoint | None
    end: BoundaryPoint | None
    rhs: tuple[ca.SX, ...]
    projected_end: bool = False

    @property
    def weighted_points(self) -> tuple[Mapping[str, ca.SX], ...]:
        """Algebraics of every point with Filippov weights: the stages, and the
        end point where it is projected onto sliding surfaces."""
        pts = [s.alg for s in self.stages]
        if self.projected_end and self.end is not None:
            pts.append(self.end.alg)
        return tuple(pts)

    @property
    def points(self) -> tuple[Mapping[str, ca.SX], ...]:
        """Algebraics of every point of the element: boundaries and stages, in time order.

        The last stage of a stiffly accurate tableau *is* the right boundary,
        so it is not repeated.
        """
        pts: list[Mapping[str, ca.SX]] = []
        if self.start is not None:
            pts.append(self.start.alg)
        pts.extend(s.alg for s in self.stages)
        if self.end is not None and not self._end_is_last_stage:
            pts.append(self.end.alg)
        return tuple(pts)

    @property
    def _end_is_last_stage(self) -> bool:
        return self.end is not None and self.end.alg is self.stages[-1].alg


@dataclass(frozen=True)
class Interval:
    """``N_FE`` consecutive finite elements covering one integration interval.

    ``step_equilibration`` holds ``(eta_n, dh_n)`` for every interior element
    boundary under exact step equilibration (empty otherwise): the switch
    indicator and the normalised step-size difference of [FESD (31)].
    ``exits`` holds the exit condition of every boundary (FESD only).
    """

    elements: tuple[Element, ...]
    u: ca.SX
    length: ca.SX | float
    step_equilibration: tuple[tuple[ca.SX, ca.SX | float], ...] = ()
    exits: tuple[ExitCondition, ...] = ()

    @property
    def x_start(self) -> ca.SX:
        return self.elements[0].x_start

    @property
    def x_end(self) -> ca.SX:
        return self.elements[-1].x_end

    @property
    def end(self) -> BoundaryPoint | None:
        return self.elements[-1].end

    def boundary_states(self) -> ca.SX:
        """States at all element boundaries, shape (N_FE + 1, n_x)."""
        xs = [self.elements[0].x_start] + [e.x_end for e in self.elements]
        return ca.horzcat(*xs).T

    def stage_block(self, name: str) -> ca.SX:
        """Stacked stage values of one algebraic block, shape (N_FE * n_s, size)."""
        return ca.horzcat(*[s.alg[name] for e in self.elements for s in e.stages]).T

    def stage_states(self) -> ca.SX:
        return ca.horzcat(*[s.x for e in self.elements for s in e.stages]).T

    def step_sizes(self) -> ca.SX:
        return ca.vertcat(*[e.h for e in self.elements])

    def quadrature(self, integrand, weights) -> ca.SX:
        """``sum_n h_n sum_i b_i L(x_{n,i}, u)`` for ``integrand(x, u)``, RK weights ``b``."""
        total = ca.SX(0)
        for e in self.elements:
            total = total + e.h * sum(
                float(b) * integrand(s.x, self.u) for b, s in zip(weights, e.stages, strict=True)
            )
        return total


def stack(blocks: Sequence[ca.SX]) -> ca.SX:
    """Vertically stack a sequence of SX blocks (empty-safe)."""
    return ca.vertcat(*blocks) if blocks else ca.SX(0, 1)
