"""Filippov models: what the user writes.

A piecewise smooth system (PSS) is given by switching functions ``c(x)``, a
sign matrix ``S`` and one vector field per region,

    xdot = f_i(x, u)   for x in R_i = { x : S_ij c_j(x) > 0 for all j },

and is understood in Filippov's sense on the region boundaries. A model may
be a sum of independent subsystems plus a smooth part,
``xdot = f0(x, u) + sum_k F^k(x, u) theta^k``.

A model can instead be written with set-valued step functions: the user
gives ``f(x, u, alpha)`` and ``c(x)``, where ``alpha_j`` stands for the step
of ``c_j`` (1 where ``c_j > 0``, 0 where ``c_j < 0``), without enumerating
regions [HEAV]. That keeps systems with many switching functions small: the
Heaviside reformulation needs ``m`` step multipliers, Stewart's ``2^m``
regions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, overload

import casadi as ca
import numpy as np

from fesd._validate import check_symbols, symbol_id, symbol_vector
from fesd.numeric import NumericFunction

__all__ = ["FilippovModel", "FilippovSubsystem", "FiniteCheck", "StepForm", "as_column"]

#: Longest expression text quoted in a message.
_EXPR_CHARS = 60

#: Most switching functions a step-form model enumerates regions for (Stewart's
#: reformulation, reported Filippov weights): 2^12 regions.
MAX_ENUMERATED_STEPS = 12


def as_column(expr: ca.SX | ca.DM | np.ndarray | float | Sequence[Any], name: str) -> ca.SX:
    """Turn a scalar, list or CasADi expression into an ``SX`` column vector."""
    if isinstance(expr, ca.MX):
        raise ValueError(f"{name}: expected a CasADi SX expression, got MX")
    if isinstance(expr, ca.SX):
        out = expr
    elif isinstance(expr, ca.DM):
        out = ca.SX(expr)
    elif isinstance(expr, (list, tuple)):
        out = ca.vertcat(*[as_column(e, f"{name}[{i}]") for i, e in enumerate(expr)])
    else:
        try:
            arr = np.asarray(expr, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"{name}: expected a CasADi SX expression or numbers, got {type(expr).__name__}"
            ) from err
        out = ca.SX(ca.DM(arr.reshape(-1, 1)))
    if out.size2() != 1:
        if out.size1() == 1:
            out = out.T
        else:
            raise ValueError(f"{name}: expected a vector, got shape {out.shape}")
    _check_finite_constants(out, name)
    return out


def _check_finite_constants(expr: ca.SX, name: str) -> None:
    # Constant entries are the only place a user can write inf/nan by accident.
    for k in range(expr.numel()):
        e = expr[k]
        if e.is_constant() and not np.isfinite(float(ca.DM(e))):
            raise ValueError(f"{name}: entry {k} is not finite ({float(ca.DM(e))})")


@dataclass(frozen=True)
class FilippovSubsystem:
    """One Filippov subsystem ``F(x, u) theta`` with its switching functions.

    Parameters
    ----------
    c : SX, shape (m,)
        Switching functions.
    S : ndarray, shape (n_f, m)
        Sign matrix with entries +1, -1 or 0; row ``i`` defines region
        ``R_i = {x : S_ij c_j(x) > 0 for all j with S_ij != 0}``. A zero entry
        makes the region a union of basic regions (it does not depend on
        that ``c_j``). Rows must describe disjoint regions.
    fields : tuple of SX, each shape (n_x,)
        Vector field of each region, in the order of the rows of ``S``.
    """

    c: ca.SX
    S: np.ndarray
    fields: tuple[ca.SX, ...]

    @property
    def n_c(self) -> int:
        return int(self.c.numel())

    @property
    def n_f(self) -> int:
        return len(self.fields)

    @property
    def F(self) -> ca.SX:
        """Matrix ``[f_1, ..., f_nf]`` of shape (n_x, n_f)."""
        return ca.horzcat(*self.fields)

    def region_weights(self, alpha: ca.SX) -> ca.SX:
        """Weight of every region from the steps ``alpha`` of ``c``, shape (n_f,).

        ``theta_i = prod_{j: S_ij != 0} ((1 - S_ij)/2 + S_ij alpha_j)``: the product
        of ``alpha_j`` where ``S_ij = +1`` and ``1 - alpha_j`` where ``S_ij = -1``;
        a union of basic regions (zeros in its row) sums their products [HEAV].
        """
        return region_weights(self.S, alpha)


def region_weights(S: np.ndarray, alpha: ca.SX) -> ca.SX:
    """``theta_i = prod_{j: S_ij != 0} ((1 - S_ij)/2 + S_ij alpha_j)`` for every row of ``S``."""
    S = np.asarray(S)
    if S.size == 0:
        return ca.SX(S.shape[0], 1)
    # Column by column over all rows at once (a step-form model has 2^m rows): the
    # factor of column j is alpha_j, 1 - alpha_j or 1, multiplied in the order of
    # j as a loop over the rows would (x * 1 simplifies to x: the same expressions).
    prod = None
    for j in range(S.shape[1]):
        col = S[:, j]
        if not np.any(col):
            continue
        pos, neg = ca.DM((col > 0).astype(float)), ca.DM((col < 0).astype(float))
        one = ca.DM((col == 0).astype(float))
        factor = pos * alpha[j] + neg * (1 - alpha[j]) + one
        prod = factor if prod is None else prod * factor
    return ca.SX.ones(S.shape[0], 1) if prod is None else prod


@dataclass(frozen=True)
class StepForm:
    """A right-hand side written with the steps of the switching functions.

    ``f(x, u, p, alpha)``: ``alpha_j`` is the set-valued step of ``c_j``
    (1 where ``c_j > 0``, 0 where ``c_j < 0``, in ``[0, 1]`` on the surface).
    ``f`` is affine in every ``alpha_j`` separately (products of different
    steps are fine), so its values at the corners ``alpha in {0, 1}^m`` are
    the fields of the basic regions.
    """

    alpha: ca.SX
    f: ca.SX


class FilippovModel:
    """A Filippov system ``xdot = f0(x, u) + sum_k F^k(x, u) theta^k``.

    The single-switching-function case is a one-liner::

        x = ca.SX.sym("x")
        model = FilippovModel(x, c=x, fields=[1.0, 3.0])  # xdot = 1 if x > 0, 3 if x < 0

    With one switching function and two fields, ``S`` defaults to
    ``[[1], [-1]]``: the first field acts where ``c > 0``, the second where
    ``c < 0``. With ``m`` switching functions and ``2**m`` fields, ``S``
    defaults to all sign combinations in binary order with ``+1`` first
    (``[[1, 1], [1, -1], [-1, 1], [-1, -1]]`` for ``m = 2``).

    Or with step functions, without enumerating regions::

        alpha = ca.SX.sym("alpha")
        model = FilippovModel(x, c=x, alpha=alpha, f=3 - 2 * alpha)  # the same system

    The regions of a step-form model are the ``2**m`` sign combinations in
    the default order, with the corner values of ``f`` as fields; Stewart's
    reformulation enumerates them (up to 12 switching functions), the
    Heaviside reformulation uses ``f`` itself.

    Parameters
    ----------
    x : SX, shape (n_x,)
        Differential states (purely symbolic).
    c, fields, S
        One subsystem given directly (see `FilippovSubsystem`). Mutually
        exclusive with ``subsystems``.
    subsystems : sequence of (c, fields) or (c, fields, S) tuples
        Several independent Filippov subsystems whose contributions add up.
    alpha : SX, shape (m,), optional
        Symbols standing for the steps of ``c`` (with ``f``; exclusive with
        ``fields``, ``S``, ``subsystems`` and ``f0``).
    f : SX, shape (n_x,), optional
        Right-hand side in terms of ``x``, ``u``, ``p`` and ``alpha``, affine in
        every ``alpha_j`` separately (see `StepForm`).
    u : SX, optional
        Controls (purely symbolic).
    p : SX, optional
        Parameters (purely symbolic).
    f0 : SX, shape (n_x,), optional
        Smooth part of the right-hand side, default zero.
    t : SX, optional
        The time: a scalar symbol of its own (not among ``x``, ``u``, ``p``).
        With it the switching functions, fields, ``f0`` and ``f`` may depend
        on time (a forcing ``F(t)``, a moving surface ``c(x, t)``); time is
        the model's time unit, ``t = 0`` at the start of a simulation or of
        an optimal control problem's horizon.
    name : str
        Used in messages and plots.

    Raises
    ------
    ValueError
        Naming the argument: ``S`` not +-1, rows not distinct, row count not
        equal to the number of fields, field dimension not ``len(x)``,
        ``c`` or a field depending on symbols that are not states, controls,
        parameters or the time, non-finite constants, ``f`` not affine in a
        step, ``t`` not a scalar symbol of its own.
    """

    def __init__(
        self,
        x: ca.SX,
        *,
        c: ca.SX | Sequence | None = None,
        fields: Sequence | None = None,
        S: Sequence | np.ndarray | None = None,
        subsystems: Sequence[tuple] | None = None,
        u: ca.SX | None = None,
        p: ca.SX | None = None,
        f0: ca.SX | Sequence | None = None,
        alpha: ca.SX | None = None,
        f: ca.SX | Sequence | None = None,
        t: ca.SX | None = None,
        name: str = "model",
    ) -> None:
        self.name = name
        self.x = symbol_vector(x, "x")
        self.u = symbol_vector(u, "u") if u is not None else ca.SX(0, 1)
        self.p = symbol_vector(p, "p") if p is not None else ca.SX(0, 1)
        inputs = ca.vertcat(self.x, self.u, self.p)
        ids = [symbol_id(inputs[i]) for i in range(inputs.numel())]
        if len(set(ids)) != len(ids):
            raise ValueError("x, u, p: a symbol occurs twice among states, controls and parameters")
        self._allowed = set(ids)
        self.t = ca.SX(0, 1) if t is None else self._time_symbol(t)
        self._allowed |= {symbol_id(self.t[i]) for i in range(self.t.numel())}

        self.step_form: StepForm | None = None
        self._subsystems: tuple[FilippovSubsystem, ...] | None = None
        if alpha is not None or f is not None:
            self._init_step_form(c, alpha, f, fields, S, subsystems, f0)
            return
        if subsystems is not None and (c is not None or fields is not None or S is not None):
            raise ValueError("subsystems: give either c/fields/S or subsystems, not both")
        if subsystems is None:
            if c is None or fields is None:
                raise ValueError("c, fields: a model needs switching functions and fields")
            subsystems = [(c, fields, S)]
        if len(subsystems) == 0:
            raise ValueError("subsystems: at least one Filippov subsystem is required")
        self._subsystems = tuple(
            self._make_subsystem(spec, k, len(subsystems)) for k, spec in enumerate(subsystems)
        )

        if f0 is None:
            self.f0 = ca.SX.zeros(self.n_x, 1)
        else:
            self.f0 = self._field(f0, "f0")

    # -- the step form ----------------------------------------------------------

    def _init_step_form(self, c, alpha, f, fields, S, subsystems, f0) -> None:
        given = [n for n, v in (("fields", fields), ("S", S), ("subsystems", subsystems)) if v]
        given += ["f0"] if f0 is not None else []
        if given:
            raise ValueError(
                f"{', '.join(given)}: a model written with step functions (alpha, f) has no "
                "regions or smooth part of its own; put everything into f"
            )
        if c is None or alpha is None or f is None:
            missing = [n for n, v in (("c", c), ("alpha", alpha), ("f", f)) if v is None]
            raise ValueError(
                f"{', '.join(missing)}: a step-form model needs c, alpha and f together"
            )
        self._c = as_column(c, "c")
        if self._c.numel() == 0:
            raise ValueError("c: at least one switching function is required")
        self._check_dependencies(self._c, "c")
        alpha = symbol_vector(alpha, "alpha")
        m = int(self._c.numel())
        if alpha.numel() != m:
            raise ValueError(
                f"alpha: expected one step per switching function ({m}), got {alpha.numel()}"
            )
        ids = [symbol_id(alpha[i]) for i in range(m)]
        if len(set(ids)) != m or set(ids) & self._allowed:
            raise ValueError("alpha: its symbols must be distinct and not states, controls or p")
        self._allowed = self._allowed | set(ids)
        rhs = self._field(f, "f")
        for j in range(m):
            curvature = ca.jacobian(ca.jacobian(rhs, alpha[j]), alpha[j])
            if not ca.simplify(curvature).is_zero():
                raise ValueError(
                    f"f: must be affine in every step alpha_j separately; it is not in "
                    f"alpha[{j}] (products of different steps are fine, powers are not)"
                )
        self._allowed = self._allowed - set(ids)
        self.step_form = StepForm(alpha=alpha, f=rhs)
        self.f0 = ca.SX.zeros(self.n_x, 1)

    @property
    def subsystems(self) -> tuple[FilippovSubsystem, ...]:
        """The Filippov subsystems; for a step-form model its ``2^m`` basic regions
        with the corner values of ``f`` as fields (enumerated on first use)."""
        if self._subsystems is None:
            self._subsystems = (self._enumerate_regions(),)
        return self._subsystems

    def _enumerate_regions(self) -> FilippovSubsystem:
        form = self.step_form
        assert form is not None
        m = int(form.alpha.numel())
        if m > MAX_ENUMERATED_STEPS:
            raise ValueError(
                f"model: {m} switching functions make 2^{m} regions, too many to enumerate "
                f'(at most {MAX_ENUMERATED_STEPS}); use reformulation="heaviside", which '
                "needs only the steps"
            )
        S = _default_sign_matrix(m)
        fields = tuple(
            ca.substitute(form.f, form.alpha, ca.DM((row + 1) / 2.0)) for row in S.astype(float)
        )
        return FilippovSubsystem(c=self._c, S=S, fields=fields)

    @property
    def c(self) -> ca.SX:
        """All switching functions, subsystems concatenated, shape (n_c,)."""
        if self._subsystems is None:
            return self._c
        return ca.vertcat(*[s.c for s in self._subsystems])

    # -- construction helpers -------------------------------------------------

    def _make_subsystem(self, spec: tuple, k: int, n_sub: int) -> FilippovSubsystem:
        prefix = f"subsystems[{k}]." if n_sub > 1 else ""
        if not isinstance(spec, (tuple, list)) or len(spec) not in (2, 3):
            raise ValueError(f"subsystems[{k}]: expected a tuple (c, fields) or (c, fields, S)")
        c_raw, fields_raw = spec[0], spec[1]
        S_raw = spec[2] if len(spec) == 3 else None
        c = as_column(c_raw, f"{prefix}c")
        if c.numel() == 0:
            raise ValueError(f"{prefix}c: at least one switching function is required")
        self._check_dependencies(c, f"{prefix}c")
        if isinstance(fields_raw, (ca.SX, np.ndarray)) or not isinstance(fields_raw, (list, tuple)):
            raise ValueError(f"{prefix}fields: expected a list with one vector field per region")
        fields = tuple(self._field(f, f"{prefix}fields[{i}]") for i, f in enumerate(fields_raw))
        m = int(c.numel())
        if S_raw is None and len(fields) != 2**m:
            raise ValueError(
                f"{prefix}S: must be given when the number of fields ({len(fields)}) is not "
                f"2**len(c) = {2**m}"
            )
        S = _default_sign_matrix(m) if S_raw is None else _sign_matrix(S_raw, f"{prefix}S")
        if S.shape[1] != m:
            raise ValueError(
                f"{prefix}S: expected {m} columns (one per switching function), got {S.shape[1]}"
            )
        if S.shape[0] != len(fields):
            raise ValueError(
                f"{prefix}S: has {S.shape[0]} rows but {len(fields)} fields were given; "
                "expected one row per field"
            )
        return FilippovSubsystem(c=c, S=S, fields=fields)

    def _field(self, f: ca.SX | Sequence, name: str) -> ca.SX:
        col = as_column(f, name)
        if col.numel() != self.n_x:
            raise ValueError(f"{name}: expected dimension len(x) = {self.n_x}, got {col.numel()}")
        self._check_dependencies(col, name)
        return col

    def _time_symbol(self, t: object) -> ca.SX:
        if not isinstance(t, ca.SX):
            raise ValueError(
                f"t: expected a scalar CasADi SX symbol (ca.SX.sym('t')), got {type(t).__name__}"
            )
        if t.numel() != 1:
            raise ValueError(f"t: expected a scalar symbol (ca.SX.sym('t')), got shape {t.shape}")
        if not t.is_symbolic():
            raise ValueError(f"t: must be a plain symbol (ca.SX.sym('t')), got the expression {t}")
        for name, vec in (("x", self.x), ("u", self.u), ("p", self.p)):
            for i in range(vec.numel()):
                if symbol_id(vec[i]) == symbol_id(t):
                    raise ValueError(
                        f"t: {t} is also {name}[{i}]; the time must be a symbol of its own, "
                        "not a state, control or parameter"
                    )
        return ca.SX(t)

    def _check_dependencies(self, expr: ca.SX, name: str) -> None:
        what = "states, controls or parameters"
        if self.time_dependent:
            what = "states, controls, parameters or the time t"
        check_symbols(name, expr, self._allowed, f"{what} of the model")

    # -- sizes and accessors --------------------------------------------------

    @property
    def n_x(self) -> int:
        return int(self.x.numel())

    @property
    def n_u(self) -> int:
        return int(self.u.numel())

    @property
    def n_p(self) -> int:
        return int(self.p.numel())

    @property
    def time_dependent(self) -> bool:
        """Whether the model has a time symbol ``t`` (`FilippovModel` argument ``t``)."""
        return self.t.numel() == 1

    @property
    def pt(self) -> ca.SX:
        """The parameters followed by the time, ``vertcat(p, t)``, shape (n_p [+ 1],).

        What every function of a reformulation takes as its parameter
        argument: the discretisation passes the time of each point along
        (`with_time`). ``p`` itself for a model without time.
        """
        return ca.vertcat(self.p, self.t) if self.time_dependent else self.p

    @overload
    def with_time(self, p: np.ndarray, t: float) -> np.ndarray: ...

    @overload
    def with_time(self, p: ca.SX, t: float | ca.SX | None) -> ca.SX: ...

    @overload
    def with_time(self, p: np.ndarray | ca.SX, t: float | ca.SX | None) -> np.ndarray | ca.SX: ...

    def with_time(self, p: np.ndarray | ca.SX, t: float | ca.SX | None) -> np.ndarray | ca.SX:
        """The `pt` vector of parameter values ``p`` at time ``t``: ``p`` itself for a
        model without time (``t`` is not used, and may be None), else ``p`` followed
        by ``t``.

        ``p``, ``t`` may be numbers (a NumPy vector comes back) or CasADi expressions.
        """
        if not self.time_dependent:
            return p
        if t is None:
            raise ValueError("t: the model depends on time; give the time of the point")
        if isinstance(p, ca.SX):
            return ca.vertcat(p, t)
        if isinstance(t, ca.SX):
            return ca.vertcat(ca.SX(p), t)
        return np.append(np.asarray(p, dtype=float), float(t))

    @property
    def n_subsystems(self) -> int:
        """Number of Filippov subsystems (1 for a step-form model)."""
        return 1 if self._subsystems is None else len(self._subsystems)

    @property
    def n_theta(self) -> int:
        """Total number of Filippov multipliers over all subsystems."""
        return sum(s.n_f for s in self.subsystems)

    @property
    def n_c(self) -> int:
        if self._subsystems is None:
            return int(self._c.numel())
        return sum(s.n_c for s in self._subsystems)

    def rhs(self, thetas: Sequence[ca.SX]) -> ca.SX:
        """``f0 + sum_k F^k theta^k`` for given multiplier vectors."""
        out = self.f0
        for sub, theta in zip(self.subsystems, thetas, strict=True):
            out = out + ca.mtimes(sub.F, theta)
        return out

    def expressions(self) -> list[tuple[str, ca.SX]]:
        """Every model expression by its argument name: switching functions, fields, ``f0``.

        Entries of vectors are named with an index, e.g. ``fields[1][0]``;
        with several subsystems the names start with ``subsystems[k].``.
        """
        out: list[tuple[str, ca.SX]] = []

        def add(name: str, expr: ca.SX) -> None:
            n = int(expr.numel())
            out.extend((name if n == 1 else f"{name}[{j}]", expr[j]) for j in range(n))

        form = self.step_form
        if form is not None:
            add("c", self.c)
            # Every step term must be finite: f with all steps at 1/2 has them all.
            half = ca.DM.ones(form.alpha.numel()) / 2
            add("f", ca.substitute(form.f, form.alpha, half))
            return out
        for k, sub in enumerate(self.subsystems):
            prefix = f"subsystems[{k}]." if len(self.subsystems) > 1 else ""
            add(f"{prefix}c", sub.c)
            for i, field in enumerate(sub.fields):
                add(f"{prefix}fields[{i}]", field)
        add("f0", self.f0)
        return out

    def __repr__(self) -> str:
        sizes = f"n_x={self.n_x}, n_u={self.n_u}, n_p={self.n_p}"
        if self.time_dependent:
            sizes += f", t={self.t}"
        if self.step_form is not None:
            return f"FilippovModel({self.name!r}, {sizes}, steps={self.n_c})"
        subs = ", ".join(f"(m={s.n_c}, n_f={s.n_f})" for s in self.subsystems)
        return f"FilippovModel({self.name!r}, {sizes}, subsystems=[{subs}])"


class FiniteCheck:
    """Finds the model expressions that are not finite at a point.

    Stewart's reformulation uses ``F(x, u) theta`` with every field of a
    subsystem, so every field is evaluated at every state, also outside its
    own region (where its weight is zero, and ``0 * nan`` is ``nan``). A
    field or switching function that is not finite at a state the solution
    visits makes the discretised equations undefined there; this names it.
    Built once per model, evaluated per point.
    """

    def __init__(self, model: FilippovModel) -> None:
        named = model.expressions()
        self._names = [name for name, _ in named]
        self._texts = [_short(str(expr)) for _, expr in named]
        self._is_field = [
            "fields[" in name or name == "f" or name.startswith("f[") for name in self._names
        ]
        self._model = model
        self._fn = NumericFunction(
            ca.Function(
                "model_values",
                [model.x, model.u, model.pt],
                [ca.vertcat(*[expr for _, expr in named])],
            )
        )

    def __call__(
        self,
        x: np.ndarray,
        u: np.ndarray,
        p: np.ndarray,
        *,
        t: float = 0.0,
        nan_only: bool = False,
    ) -> str | None:
        """``None`` if every expression is finite at ``(x, u, p)`` and time ``t``, else
        what is not (``t`` only matters for a time-dependent model).

        ``nan_only``: report only NaN (a point outside an expression's domain,
        such as ``sqrt`` of a negative number), not infinities, which a
        solver's diverging iterate reaches by overflow whatever the model.
        """
        (values,) = self._fn(x, u, self._model.with_time(p, t), copy=False)
        bad = np.flatnonzero(np.isnan(values) if nan_only else ~np.isfinite(values))
        if bad.size == 0:
            return None
        i = int(bad[0])
        where = f"x = {_fmt_vector(x)}"
        if self._model.time_dependent:
            where = f"t = {float(t):.6g}, {where}"
        if np.size(u):
            where += f", u = {_fmt_vector(u)}"
        if np.size(p):
            where += f", p = {_fmt_vector(p)}"
        text = f"{self._names[i]} = {self._texts[i]} is {values[i]} at {where}"
        if bad.size > 1:
            text += f" ({bad.size - 1} more expressions are not finite there)"
        if self._is_field[i]:
            text += (
                "; every field is evaluated at every state, also outside its region: "
                "it must be finite wherever the solution goes"
            )
        return text


def _short(text: str) -> str:
    return text if len(text) <= _EXPR_CHARS else text[: _EXPR_CHARS - 3] + "..."


def _fmt_vector(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(e):.6g}" for e in np.ravel(v)) + "]"


def _sign_matrix(S: Sequence | np.ndarray, name: str) -> np.ndarray:
    try:
        arr = np.atleast_2d(np.asarray(S, dtype=float))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected a matrix of +1/-1/0 entries") from err
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D matrix, got {arr.ndim} dimensions")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: entries must be finite (+1, -1 or 0)")
    if not np.all(np.isin(arr, (-1.0, 0.0, 1.0))):
        raise ValueError(
            f"{name}: entries must be +1, -1 or 0, got {sorted(set(arr.ravel().tolist()))}"
        )
    if len({tuple(r) for r in arr}) != arr.shape[0]:
        raise ValueError(f"{name}: rows must be distinct (each row defines one region)")
    for i in range(arr.shape[0]):
        for k in range(i + 1, arr.shape[0]):
            # Two rows overlap unless some c_j has opposite signs in them.
            if not np.any(arr[i] * arr[k] < 0):
                rows = f"{arr[i].astype(int).tolist()} and {arr[k].astype(int).tolist()}"
                raise ValueError(
                    f"{name}: rows {i} and {k} describe overlapping regions ({rows}); regions "
                    "must be disjoint: some switching function must have opposite signs in "
                    "every two rows"
                )
    out = arr.astype(int)
    out.setflags(write=False)
    return out


def _default_sign_matrix(m: int) -> np.ndarray:
    rows = [[1 - 2 * ((i >> (m - 1 - j)) & 1) for j in range(m)] for i in range(2**m)]
    out = np.array(rows, dtype=int)
    out.setflags(write=False)
    return out
