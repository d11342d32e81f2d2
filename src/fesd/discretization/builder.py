"""Collects variables, parameters, constraints, complementarity pairs and cost."""

from __future__ import annotations

import casadi as ca
import numpy as np

from fesd.discretization.variables import ParameterRegistry, VariableRegistry, stack

__all__ = ["ProblemBuilder"]


class ProblemBuilder:
    """Accumulates the pieces of a program with complementarity constraints.

    ``min f(w, p)  s.t.  lbw <= w <= ubw,  lbg <= g(w, p) <= ubg,
    0 <= G(w, p) ⟂ H(w, p) >= 0``.
    """

    def __init__(self) -> None:
        self.variables = VariableRegistry()
        self.parameters = ParameterRegistry()
        self._g: list[ca.SX] = []
        self._lbg: list[np.ndarray] = []
        self._ubg: list[np.ndarray] = []
        self._pairs: dict[str, tuple[list[ca.SX], list[ca.SX]]] = {}
        self.objective: ca.SX = ca.SX(0)

    def equal(self, expr: ca.SX, rhs: float | np.ndarray = 0.0) -> None:
        """Add ``expr == rhs``."""
        n = int(expr.numel())
        val = np.broadcast_to(np.asarray(rhs, dtype=float), (n,))
        self._g.append(ca.vec(expr))
        self._lbg.append(val.copy())
        self._ubg.append(val.copy())

    def bound(self, expr: ca.SX, lb: float | np.ndarray, ub: float | np.ndarray) -> None:
        """Add ``lb <= expr <= ub``."""
        n = int(expr.numel())
        self._g.append(ca.vec(expr))
        self._lbg.append(np.broadcast_to(np.asarray(lb, dtype=float), (n,)).copy())
        self._ubg.append(np.broadcast_to(np.asarray(ub, dtype=float), (n,)).copy())

    def complementarity(self, G: ca.SX, H: ca.SX, group: str = "dcs") -> None:
        """Add ``0 <= G ⟂ H >= 0`` elementwise.

        ``group`` lets a solver treat kinds of pairs differently (e.g. the
        ``"step_equilibration"`` pairs of exact FESD).
        """
        if G.numel() != H.numel():
            raise ValueError("complementarity: G and H must have the same size")
        Gs, Hs = self._pairs.setdefault(group, ([], []))
        Gs.append(ca.vec(G))
        Hs.append(ca.vec(H))

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(self._pairs)

    def pairs(self, *groups: str) -> tuple[ca.SX, ca.SX]:
        """Stacked ``(G, H)`` of the given groups (all groups if none are named)."""
        names = groups or tuple(self._pairs)
        Gs = [g for n in names for g in self._pairs.get(n, ([], []))[0]]
        Hs = [h for n in names for h in self._pairs.get(n, ([], []))[1]]
        return stack(Gs), stack(Hs)

    def add_cost(self, term: ca.SX) -> None:
        self.objective = self.objective + term

    @property
    def g(self) -> ca.SX:
        return stack(self._g)

    @property
    def lbg(self) -> np.ndarray:
        return np.concatenate(self._lbg) if self._lbg else np.zeros(0)

    @property
    def ubg(self) -> np.ndarray:
        return np.concatenate(self._ubg) if self._ubg else np.zeros(0)

    @property
    def G(self) -> ca.SX:
        return self.pairs()[0]

    @property
    def H(self) -> ca.SX:
        return self.pairs()[1]

    def mpcc_fields(self, *, penalized: tuple[str, ...] = (), weight: float = 1.0) -> dict:
        """Keyword arguments for `fesd.mpcc.Mpcc` of the collected problem.

        Pairs of the ``penalized`` groups are moved into the cost as
        ``weight * G^T H`` (an exact l1 penalty of their complementarity for
        a large enough weight) instead of being kept as pairs.
        """
        kept = tuple(g for g in self.groups if g not in penalized)
        G, H = self.pairs(*kept) if kept else (ca.SX(0, 1), ca.SX(0, 1))
        f = self.objective
        present = tuple(g for g in penalized if g in self.groups)
        if present:
            Gp, Hp = self.pairs(*present)
            f = f + weight * ca.dot(Gp, Hp)
        return {
            "w": self.variables.w,
            "p": self.parameters.p,
            "f": f,
            "g": self.g,
            "lbg": self.lbg,
            "ubg": self.ubg,
            "G": G,
            "H": H,
            "lbw": self.variables.lbw,
            "ubw": self.variables.ubw,
            "w0": self.variables.w0,
            "p0": self.parameters.p0,
        }
