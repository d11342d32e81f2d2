"""Collects variables, parameters, constraints, complementarity pairs and cost."""

from __future__ import annotations

from collections.abc import Collection

import casadi as ca
import numpy as np

from fesd.discretization.variables import ParameterRegistry, VariableRegistry, stack

__all__ = ["BRANCH", "EXACT", "HOMOTOPY", "MAIN", "ProblemBuilder"]

#: Group of everything that belongs to the problem in every use.
MAIN = "main"
#: Conditions of the exact method that a homotopy leaves out and branch
#: solves impose (exact step equilibration, exit conditions).
EXACT = "exact"
#: Inequalities of the exact problem that branch solves impose as they are
#: and homotopies leave out (exit conditions across control jumps).
BRANCH = "branch"
#: Terms only a homotopy sees: they steer it without biasing the solution,
#: which a branch solve of the exact problem then gives.
HOMOTOPY = "homotopy"


class ProblemBuilder:
    """Accumulates the pieces of a program with complementarity constraints.

    ``min f(w, p)  s.t.  lbw <= w <= ubw,  lbg <= g(w, p) <= ubg,
    0 <= G(w, p) ⟂ H(w, p) >= 0``.

    Every constraint, pair and cost term carries a group label, so that one
    discretisation yields the exact problem (``MAIN`` + ``EXACT`` +
    ``BRANCH``), the problem a homotopy solves (``MAIN`` + ``HOMOTOPY``)
    and the one a branch NLP solves (``MAIN`` + ``BRANCH``, with ``EXACT``
    in branch form) over the same variables.
    """

    def __init__(self) -> None:
        self.variables = VariableRegistry()
        self.parameters = ParameterRegistry()
        self._rows: list[tuple[ca.SX, np.ndarray, np.ndarray, str]] = []
        self._pairs: list[tuple[ca.SX, ca.SX, str]] = []
        self._costs: list[tuple[ca.SX, str]] = []

    def equal(self, expr: ca.SX | float, rhs: float | np.ndarray = 0.0, group: str = MAIN) -> None:
        """Add ``expr == rhs``."""
        self.bound(expr, rhs, rhs, group)

    def bound(
        self,
        expr: ca.SX | float,
        lb: float | np.ndarray,
        ub: float | np.ndarray,
        group: str = MAIN,
    ) -> None:
        """Add ``lb <= expr <= ub`` (a number is a constant expression: a step
        size of standard time stepping in a sum, say)."""
        if not isinstance(expr, ca.SX):
            expr = ca.SX(expr)
        n = int(expr.numel())
        lb_arr = np.broadcast_to(np.asarray(lb, dtype=float), (n,)).copy()
        ub_arr = np.broadcast_to(np.asarray(ub, dtype=float), (n,)).copy()
        self._rows.append((ca.vec(expr), lb_arr, ub_arr, group))

    def complementarity(self, G: ca.SX, H: ca.SX, group: str = MAIN) -> None:
        """Add ``0 <= G ⟂ H >= 0`` elementwise."""
        if G.numel() != H.numel():
            raise ValueError("complementarity: G and H must have the same size")
        self._pairs.append((ca.vec(G), ca.vec(H), group))

    def add_cost(self, term: ca.SX | float, group: str = MAIN) -> None:
        self._costs.append((term if isinstance(term, ca.SX) else ca.SX(term), group))

    def g(self, groups: Collection[str] = (MAIN, EXACT, BRANCH)) -> ca.SX:
        return stack([r[0] for r in self._rows if r[3] in groups])

    def pairs(self, groups: Collection[str] = (MAIN, EXACT, BRANCH)) -> tuple[ca.SX, ca.SX]:
        """Stacked ``(G, H)`` of the given groups."""
        chosen = [p for p in self._pairs if p[2] in groups]
        return stack([p[0] for p in chosen]), stack([p[1] for p in chosen])

    def cost(self, groups: Collection[str] = (MAIN, EXACT, BRANCH)) -> ca.SX:
        return sum((c[0] for c in self._costs if c[1] in groups), ca.SX(0))

    def mpcc_fields(self, groups: Collection[str] = (MAIN, EXACT, BRANCH)) -> dict:
        """Keyword arguments for `fesd.mpcc.Mpcc` made of the given groups."""
        rows = [r for r in self._rows if r[3] in groups]
        G, H = self.pairs(groups)
        return {
            "w": self.variables.w,
            "p": self.parameters.p,
            "f": self.cost(groups),
            "g": stack([r[0] for r in rows]),
            "lbg": np.concatenate([r[1] for r in rows]) if rows else np.zeros(0),
            "ubg": np.concatenate([r[2] for r in rows]) if rows else np.zeros(0),
            "G": G,
            "H": H,
            "lbw": self.variables.lbw,
            "ubw": self.variables.ubw,
            "w0": self.variables.w0,
            "p0": self.parameters.p0,
        }
