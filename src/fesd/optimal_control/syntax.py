"""The pieces an `Ocp` is written with: costs, constraints and what the problem holds
once written (`OcpData`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fesd._validate import (
    as_vector,
    symbol_id,
)
from fesd.discretization import (
    DiscretizationOptions,
)
from fesd.model import FilippovModel
from fesd.optimal_control.options import FreeTime, OcpOptions
from fesd.reformulation import (
    ReformulationFactory,
)


@dataclass(frozen=True)
class CostTerm:
    """One term of a `Cost`: ``integral(expr)``, ``at_t0(expr)`` or ``at_tf(expr)``.

    ``symbol`` stands for the term's value in `Cost.expr`; the transcription
    puts the discrete value there (the quadrature, or ``expr`` at the initial
    or the final point).
    """

    kind: str  # "integral", "t0" or "tf"
    expr: ca.SX
    symbol: ca.SX

    @property
    def label(self) -> str:
        """The term as it was written (for messages)."""
        name = "integral" if self.kind == "integral" else f"at_{self.kind}"
        return f"{name}({short(self.expr)})"


class Cost:
    """An objective: a scalar expression in the values of its terms, the model
    parameters ``p`` and the final time ``T``.

    Written with ``ocp.integral(...)``, ``ocp.at_t0(...)``, ``ocp.at_tf(...)``,
    ``ocp.T``, parameters and numbers, combined by ``+``, ``-``, ``*``, ``/``
    and ``**``. Every term is a scalar. ``expr`` holds each term as its
    `CostTerm.symbol`; ``raw`` are the CasADi expressions written outside any
    term (`Ocp.minimize` accepts them only in ``p`` and ``T``).
    """

    # NumPy scalars (2 * cost with a np.float64) defer to Cost's reflected operators.
    __array_ufunc__ = None

    def __init__(
        self, expr: ca.SX, terms: tuple[CostTerm, ...] = (), raw: tuple[ca.SX, ...] = ()
    ) -> None:
        self.expr, self.terms, self.raw = expr, terms, raw

    def __repr__(self) -> str:
        return f"Cost({short(self.expr, 60)}; {', '.join(t.label for t in self.terms)})"

    def _combine(self, other: object, op: Callable, reflected: bool = False) -> Cost:
        o = as_cost(other)
        a, b = (o, self) if reflected else (self, o)
        seen = {symbol_id(t.symbol) for t in a.terms}
        terms = a.terms + tuple(t for t in b.terms if symbol_id(t.symbol) not in seen)
        return Cost(op(a.expr, b.expr), terms, a.raw + b.raw)

    def __add__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a + b)

    def __radd__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a + b, reflected=True)

    def __sub__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a - b)

    def __rsub__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a - b, reflected=True)

    def __mul__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a * b)

    def __rmul__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a * b, reflected=True)

    def __truediv__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a / b)

    def __rtruediv__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a / b, reflected=True)

    def __pow__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a**b)

    def __rpow__(self, other: object) -> Cost:
        return self._combine(other, lambda a, b: a**b, reflected=True)

    def __neg__(self) -> Cost:
        return Cost(-self.expr, self.terms, self.raw)

    def __pos__(self) -> Cost:
        return self

    def _not_a_constraint(self, value) -> Constraint:
        raise ValueError(
            f"constraint: {self!r} is a cost expression, not a constraint; compare one "
            "term with a value instead: ocp.at_t0(expr) or ocp.at_tf(expr) == / <= / >= "
            "value, ocp.bounded(lb, expr, ub), or a path comparison such as x[1] <= 2"
        )

    __eq__ = __le__ = __ge__ = __lt__ = __gt__ = _not_a_constraint  # type: ignore[assignment]
    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Constraint:
    """``lb <= expr <= ub`` evaluated ``where`` (``"t0"``, ``"tf"`` or ``"path"``)."""

    expr: ca.SX
    lb: np.ndarray
    ub: np.ndarray
    where: str


class Evaluated:
    """An expression in ``x, u`` (and ``T``) evaluated at the start or end of the horizon:
    a boundary constraint when compared with a value, a cost term in arithmetic."""

    __array_ufunc__ = None

    def __init__(self, expr: ca.SX, where: str) -> None:
        self.expr, self.where = expr, where

    @property
    def label(self) -> str:
        return f"at_{self.where}({short(self.expr)})"

    def _constraint(self, op: str, lb, ub) -> Constraint:
        # Messages name what the user wrote (at_t0(x) == value), not lb or ub.
        n, name = int(self.expr.numel()), f"{self.label} {op} value"
        value = as_values(ub if op == "<=" else lb, n, name)
        if op == "==":
            return Constraint(self.expr, value, value.copy(), self.where)
        if op == "<=":
            return Constraint(self.expr, np.full(n, -math.inf), value, self.where)
        return Constraint(self.expr, value, np.full(n, math.inf), self.where)

    def __eq__(self, value) -> Constraint:  # type: ignore[override]
        return self._constraint("==", value, value)

    def __le__(self, value) -> Constraint:
        return self._constraint("<=", -math.inf, value)

    def __ge__(self, value) -> Constraint:
        return self._constraint(">=", value, math.inf)

    __hash__ = None  # type: ignore[assignment]

    def __add__(self, other: object) -> Cost:
        return as_cost(self) + other

    def __radd__(self, other: object) -> Cost:
        return other + as_cost(self)

    def __sub__(self, other: object) -> Cost:
        return as_cost(self) - other

    def __rsub__(self, other: object) -> Cost:
        return other - as_cost(self)

    def __mul__(self, other: object) -> Cost:
        return as_cost(self) * other

    def __rmul__(self, other: object) -> Cost:
        return other * as_cost(self)

    def __truediv__(self, other: object) -> Cost:
        return as_cost(self) / other

    def __rtruediv__(self, other: object) -> Cost:
        return other / as_cost(self)

    def __pow__(self, other: object) -> Cost:
        return as_cost(self) ** other

    def __rpow__(self, other: object) -> Cost:
        return other ** as_cost(self)

    def __neg__(self) -> Cost:
        return -as_cost(self)

    def __pos__(self) -> Cost:
        return as_cost(self)


def short(expr: ca.SX, width: int = 40) -> str:
    text = str(expr[0] if expr.numel() == 1 else expr)
    return text if len(text) <= width else text[: width - 3] + "..."


def term_of(kind: str, expr: ca.SX) -> Cost:
    """A cost of one scalar term (a vector is refused here, naming the term)."""
    symbol = ca.SX.sym(f"{kind}term")
    term = CostTerm(kind, expr, symbol)
    if expr.numel() != 1:
        raise ValueError(
            f"cost: {term.label} has {expr.numel()} entries, but a cost term is a scalar "
            "(sum the entries, e.g. ca.sumsqr(...))"
        )
    return Cost(symbol, (term,))


def as_cost(term: object) -> Cost:
    """``term`` as a `Cost`: a cost itself, an `Evaluated` expression, a number or a
    scalar CasADi expression (anything else is refused, naming what it is)."""
    if isinstance(term, Cost):
        return term
    if isinstance(term, Evaluated):
        return term_of(term.where, term.expr)
    if isinstance(term, (bool, np.bool_)):
        raise ValueError(f"cost: expected a number, got {term!r}")
    if isinstance(term, (int, float, np.integer, np.floating)):
        return Cost(ca.SX(float(term)))
    if isinstance(term, ca.DM) and term.numel() == 1:
        return Cost(ca.SX(term))
    if isinstance(term, ca.SX):
        if term.numel() != 1:
            raise ValueError(
                f"cost: {short(term)} has {term.numel()} entries, but a cost is a scalar"
            )
        return Cost(term, (), (term,))
    raise ValueError(
        "cost: expected integral(...), at_t0(...), at_tf(...), ocp.T, a parameter or a "
        f"number, got {type(term).__name__}"
    )


def as_values(value, n: int, name: str) -> np.ndarray:
    # Bounds and guesses: one number stands for all entries, +-inf is no bound.
    return as_vector(value, n, name, broadcast=True, finite=False)


def parse_comparison(expr: ca.SX) -> Constraint:
    """Read ``a <= b``, ``a >= b`` or ``a == b`` (one side constant) into a path constraint."""
    rows: list[ca.SX] = []
    bounds: list[tuple[float, float]] = []
    for i in range(int(expr.numel())):
        e = expr[i]
        if e.is_op(ca.OP_LE) or e.is_op(ca.OP_LT):
            a, b = e.dep(0), e.dep(1)
            if b.is_constant():
                rows.append(a)
                bounds.append((-math.inf, float(ca.DM(b))))
            elif a.is_constant():
                rows.append(b)
                bounds.append((float(ca.DM(a)), math.inf))
            else:
                rows.append(a - b)
                bounds.append((-math.inf, 0.0))
        elif e.is_op(ca.OP_EQ):
            a, b = e.dep(0), e.dep(1)
            rows.append(a - b)
            bounds.append((0.0, 0.0))
        else:
            raise ValueError(
                f"constraint: expected a comparison (<=, >=, ==) of CasADi expressions, got {e}"
            )
    lbs = np.array([lb for lb, _ in bounds], dtype=float)
    ubs = np.array([ub for _, ub in bounds], dtype=float)
    return Constraint(ca.vertcat(*rows), lbs, ubs, "path")


@dataclass(frozen=True)
class OcpData:
    """What an `Ocp` holds once written: everything its transcription is built from.

    ``x``, ``u``, ``p`` are the model's symbols and ``T`` the final time (a
    symbol when free); ``cost`` and ``constraints`` are in those symbols.
    """

    model: FilippovModel
    t_final: float | FreeTime
    n_intervals: int
    discretization: DiscretizationOptions
    options: OcpOptions
    reformulation: ReformulationFactory
    cost: Cost
    constraints: tuple[Constraint, ...]
    T: ca.SX

    @property
    def x(self) -> ca.SX:
        return self.model.x

    @property
    def u(self) -> ca.SX:
        return self.model.u

    @property
    def p(self) -> ca.SX:
        return self.model.p
