"""The transcription of an `OcpData`: variables, MPCCs, readout and initial guess."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np

from fesd._validate import (
    symbol_id,
)
from fesd.discretization import (
    BRANCH,
    EXACT,
    HOMOTOPY,
    MAIN,
    BoundaryPoint,
    Element,
    Interval,
    ProblemBuilder,
    add_point_variables,
    build_interval,
)
from fesd.model import FilippovModel, FiniteCheck
from fesd.mpcc import Mpcc
from fesd.numeric import NumericFunction
from fesd.optimal_control.methods import SMOOTHING_SIGMA
from fesd.optimal_control.options import FreeTime
from fesd.optimal_control.syntax import OcpData, as_values, short

__all__ = [
    "BRANCH_ACTIVE",
    "ElementBoundary",
    "OcpReadout",
    "Transcription",
    "UndefinedGuess",
]

#: A region counts as active for the branch NLP when its weight exceeds this
#: at some stage: far above what a relaxation leaves in inactive regions
#: once the homotopy is near its end, far below an active region's weight.
BRANCH_ACTIVE = 1e-3


class UndefinedGuess(Exception):
    """A model expression is not finite at a point of the initial guess (the message)."""


class ElementBoundary(NamedTuple):
    """A boundary between two elements that carries an exact condition."""

    #: Global index of the element before the boundary.
    before: int
    #: Global index of the element after it.
    after: int
    #: The switchable expression there: ``h_after - h_before`` of step
    #: equilibration, or the leaving side ``theta(t_b^-)`` of an exit condition.
    expr: ca.SX | float


@dataclass(frozen=True)
class OcpReadout:
    """What a point ``w`` of a `Transcription` says about the trajectory.

    With ``n_el = n_intervals * n_elements`` elements of ``n_s`` stages each.

    Attributes
    ----------
    xb : ndarray (n_el + 1, n_x)
        The state at ``t = 0`` and at the end of every element.
    xs : ndarray (n_el * n_s, n_x)
        The state at every stage, element by element.
    theta : ndarray (n_el * n_s, n_theta)
        The Filippov multipliers at every stage (`Reformulation.filippov_multipliers`).
    h : ndarray (n_el,)
        The element lengths.
    u : ndarray (n_intervals, n_u)
        The control of every interval.
    cost : float
        The objective.
    T : float
        The final time.
    """

    xb: np.ndarray
    xs: np.ndarray
    theta: np.ndarray
    h: np.ndarray
    u: np.ndarray
    cost: float
    T: float


class Transcription:
    """The discretised problem of an `OcpData`, built once: variables, MPCCs, readout.

    Reads only its `OcpData`; the model parameters' values come with each solve
    (`parameters`). `fesd.Ocp.transcribe` returns the one its solves use.

    Parameters
    ----------
    data : OcpData

    Attributes
    ----------
    data : OcpData
        The problem it transcribes.
    method : OcpMethod
        ``data.options.method``.
    reformulation : Reformulation
        The reformulation of the model it is transcribed with.
    builder : ProblemBuilder
        The variables (``builder.variables``, with ``index`` of a symbol in
        ``w``) and parameters (``builder.parameters``).
    mpcc_exact : Mpcc
        The exact problem: every complementarity, exact step equilibration and
        exit conditions (the residuals a result reports are of this one).
    mpcc_relaxed : Mpcc
        Without the exact conditions (its ``w0``, ``lbw``, ``ubw`` bound every guess).
    mpcc_branch : Mpcc
        The problem of the branch NLP: with the exact conditions in their
        switchable branch form (`step_equilibration`, `exits`).
    mpcc_homotopy : Mpcc
        The problem the relaxation homotopy solves.
    intervals : list of Interval
        The control intervals, in order.
    elements : list of Element
        Their elements, in order (global element index ``k * n_elements + n``).
    interval_blocks : list of slice
        Where each interval's variables lie in ``w``.
    step_equilibration : list of ElementBoundary
        Every interior boundary of an interval with exact step equilibration
        (``expr``: ``dh``).
    exits : list of ElementBoundary
        Every boundary with an exit condition, interval boundaries included
        (``expr``: ``theta(t_b^-)``).
    finite_check : FiniteCheck
        Which model expression is not finite at a point, if any.
    us : list of SX
        The control of every interval.
    x0, x_N : SX
        The state at ``t = 0`` and ``t = T``.
    p_model : SX
        The model parameters.
    T : SX or float
        The final time (a variable when it is free); ``T_nominal`` its guess.
    fixed_x0 : ndarray (n_x,) or None
        The initial state the problem fixes, if it fixes the whole of it.
    cost_expr : SX
        The objective.
    build_time : float
        Seconds the build took.
    """

    def __init__(self, data: OcpData) -> None:
        t_build = time.perf_counter()
        self.data = data
        model, d, o = data.model, data.discretization, data.options
        N = data.n_intervals
        b = ProblemBuilder()
        self.builder = b
        reg = b.variables
        p_model = b.parameters.add("p", model.n_p)
        self.method = o.method
        reform = o.method.reformulation(model, data.reformulation, b)
        self.reformulation = reform
        self.finite_check = FiniteCheck(model)

        free_time = isinstance(data.t_final, FreeTime)
        T: ca.SX | float
        if isinstance(data.t_final, FreeTime):
            ft = data.t_final
            T = reg.add("T", 1, ft.lb, ft.ub, ft.guess)
            T_nominal = ft.guess
        else:
            T = float(data.t_final)
            T_nominal = T
        self.T, self.T_nominal = T, T_nominal
        T_sub = T if isinstance(T, ca.SX) else ca.SX(T)

        x_lb, x_ub, u_lb, u_ub, rows = _sort_constraints(data)
        x0 = reg.add("x0", model.n_x)
        # A fixed initial state is a parameter, so that a re-solve from another
        # state (model predictive control) needs no new build.
        self.fixed_x0 = _fixed_x0(data)
        x0_value = (
            None
            if self.fixed_x0 is None
            else b.parameters.add("x0_value", model.n_x, self.fixed_x0)
        )
        start: BoundaryPoint | None = None
        # Indices in w of the first element's left multipliers, by name, where x0 is
        # fixed (see `start_values`).
        self._start_alg: dict[str, np.ndarray] = {}
        if d.fesd:
            # The first element's left multipliers follow from x0 [FESD §3]. They are
            # unknowns, relaxed in the homotopy like every other multiplier: held at
            # their exact values there (as data) the relaxed NLPs take another path,
            # which on the bouncing-ball OCP ended at a spurious point of the
            # discretisation (cost 290.6 for 47.56, 77 s for 4 s). With x0 fixed on a
            # switching surface the branch NLPs hold them at their values there
            # (`start_values`): free, they are zero with their bounds active on top of
            # the equations that fix x0, IPOPT's multipliers run off to 1e9 and its
            # scaled stopping test then passes controls that are off by 1e-6.
            alg0 = add_point_variables(b, reform.point_layout(), "x0")
            pt0 = model.with_time(p_model, 0.0)
            assert isinstance(pt0, ca.SX)  # symbolic in, symbolic out
            b.equal(reform.point_conditions(x0, pt0, alg0))
            start = BoundaryPoint(alg=alg0)
            if self.fixed_x0 is not None:
                self._start_alg = {name: reg.index(sym).ravel() for name, sym in alg0.items()}

        length = T / N
        tab = d.tableau
        intervals: list[Interval] = []
        us: list[ca.SX] = []
        # The cost's integrals, one quadrature each (their integrands may hold T).
        terms = data.cost.terms
        integrands = [t.expr for t in terms if t.kind == "integral"]
        t_args = [data.T] if free_time else []
        lagrange = ca.Function(
            "L", [model.x, model.u, model.p, *t_args], [ca.vertcat(ca.SX(0, 1), *integrands)]
        )
        t_vals = [T] if free_time else []
        integrals = ca.SX.zeros(len(integrands))
        x_k = x0
        everywhere = o.constraints_everywhere
        # Where each interval's variables lie in w (its control first): the
        # intervals have one layout, so a solution shifts by whole blocks.
        self.interval_blocks: list[slice] = []
        for k in range(N):
            first = len(reg)
            u_k = reg.add(f"u{k}", model.n_u, u_lb, u_ub, 0.0)
            us.append(u_k)
            for expr, lb, ub in rows["path"]:
                b.bound(_subst(expr, data, x_k, u_k, p_model, T_sub), lb, ub)
            iv = build_interval(
                b,
                reform,
                d,
                x_start=x_k,
                u=u_k,
                p=p_model,
                length=length,
                start=start,
                label=f"k{k}",
                t_start=k * length,
            )
            intervals.append(iv)
            if integrands:
                integrals = integrals + iv.quadrature(
                    lambda x, u: lagrange(x, u, p_model, *t_vals), tab.b
                )
            for e in iv.elements:
                for st in e.stages:
                    reg.set_bounds(st.x, x_lb, x_ub)
                    if everywhere:
                        for expr, lb, ub in rows["path"]:
                            b.bound(_subst(expr, data, st.x, u_k, p_model, T_sub), lb, ub)
                reg.set_bounds(e.x_end, x_lb, x_ub)
            x_k, start = iv.x_end, iv.end
            self.interval_blocks.append(slice(first, len(reg)))
        x_N, u_last = x_k, us[-1]
        reg.set_bounds(x0, x_lb, x_ub)
        x_pos = {symbol_id(model.x[i]): i for i in range(model.n_x)}
        for expr, lb, ub in rows["t0"]:
            i = x_pos.get(symbol_id(expr)) if expr.is_symbolic() else None
            fixed = self.fixed_x0
            if (
                x0_value is not None
                and fixed is not None
                and i is not None
                and lb == ub == fixed[i]
            ):
                b.equal(x0[i] - x0_value[i])
            else:
                b.bound(_subst(expr, data, x0, us[0], p_model, T_sub), lb, ub)
        for expr, lb, ub in rows["tf"]:
            b.bound(_subst(expr, data, x_N, u_last, p_model, T_sub), lb, ub)
        # Each term's discrete value in place of its symbol, and p and T in place of
        # the model's symbols.
        at = {"t0": (x0, us[0]), "tf": (x_N, u_last)}
        n_int = iter(range(len(integrands)))
        values = [
            integrals[next(n_int)]
            if t.kind == "integral"
            else _subst(t.expr, data, *at[t.kind], p_model, T_sub)
            for t in terms
        ]
        empty = ca.SX(0, 1)
        cost = ca.substitute(
            data.cost.expr,
            ca.vertcat(empty, *[t.symbol for t in terms]),
            ca.vertcat(empty, *values),
        )
        cost = _subst(cost, data, x_N, u_last, p_model, T_sub)
        b.add_cost(cost)
        self.cost_expr = cost
        self.intervals = intervals
        self.us, self.x0, self.x_N = us, x0, x_N
        self.p_model = p_model

        # The exact problem (residuals), and the one the homotopy and the branch
        # NLP solve: without exact step equilibration, which the branch NLP
        # imposes in its branch form instead.
        self.mpcc_exact = Mpcc(**b.mpcc_fields((MAIN, EXACT, BRANCH)), name="ocp")
        self.mpcc_relaxed = Mpcc(**b.mpcc_fields((MAIN,)), name="ocp")
        self.mpcc_branch = Mpcc(**b.mpcc_fields((MAIN, BRANCH)), name="ocp")
        self.mpcc_homotopy = Mpcc(**b.mpcc_fields((MAIN, HOMOTOPY)), name="ocp")
        # (element before, element after, dh) of every interior boundary with
        # exact step equilibration, by global element index.
        n_fe = d.n_elements
        self.step_equilibration = [
            ElementBoundary(k * n_fe + n, k * n_fe + n + 1, dh)
            for k, iv in enumerate(intervals)
            for n, (_, dh) in enumerate(iv.step_equilibration)
        ]
        # (element before, element after, theta(t_b^-)) of every boundary with an
        # exit condition, by global element index (interval boundaries included).
        self.exits = [
            ElementBoundary(k * n_fe + c.element - 1, k * n_fe + c.element, c.side_end)
            for k, iv in enumerate(intervals)
            for c in iv.exits
        ]
        # eta_n * dh_n of every such boundary: the exact condition's residual.
        self._step_eq_residual = NumericFunction(
            ca.Function(
                "step_eq",
                [reg.w, b.parameters.p],
                [ca.vertcat(*[eta * dh for iv in intervals for eta, dh in iv.step_equilibration])],
            )
        )
        # Readout of everything a result reports.
        elements = [e for iv in intervals for e in iv.elements]
        xb = ca.horzcat(x0, *[e.x_end for e in elements]).T
        xs = ca.horzcat(*[st.x for e in elements for st in e.stages]).T
        theta = ca.horzcat(
            *[reform.filippov_multipliers(st.x, st.pt, st.alg) for e in elements for st in e.stages]
        ).T
        h = ca.vertcat(*[e.h for e in elements])
        # Stage sides of the complementarity, per stage: what active sets and
        # pure exits are made of (for Stewart the weights, not for every
        # reformulation).
        sides = ca.horzcat(*[reform.stage_side(st.alg) for e in elements for st in e.stages]).T
        self._stage_sides = NumericFunction(
            ca.Function("ocp_stage_sides", [reg.w, b.parameters.p], [sides]), keep_shape=True
        )
        self._readout = NumericFunction(
            ca.Function(
                "ocp_readout",
                [reg.w, b.parameters.p],
                [xb, xs, theta, h, ca.horzcat(*us).T, cost, T_sub],
            ),
            keep_shape=True,
        )
        self.elements: list[Element] = elements
        self._user_rows, self._user_values = _user_constraints(self, T_sub)
        self.build_time = time.perf_counter() - t_build

    def readout(self, w: np.ndarray, p: np.ndarray) -> OcpReadout:
        """The trajectory at the point ``w`` with the parameter vector ``p``."""
        xb, xs, theta, h, u, cost, T = self._readout(w, p)
        return OcpReadout(
            xb=xb,
            xs=xs,
            theta=theta,
            h=np.ravel(h),
            u=u,
            cost=float(cost[0, 0]),
            T=float(T[0, 0]),
        )

    def stage_sides(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The stage sides of the complementarity (`Reformulation.stage_side`) at
        ``w``, shape ``(n_el * n_s, n_side)``: what active sets are read from."""
        (sides,) = self._stage_sides(w, p)
        return sides

    def step_equilibration_residual(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``eta_n * dh_n`` at every boundary of `step_equilibration`, at ``w``: the
        residual of exact step equilibration [FESD (31)], shape ``(n_boundaries,)``."""
        (residual,) = self._step_eq_residual(w, p)
        return residual

    def constraint_report(self, w: np.ndarray, p: np.ndarray) -> list[tuple[str, float, bool]]:
        """Every constraint entry as the user wrote it, at ``w``: (label, violation,
        an inequality at a bound), most violated first."""
        (values,) = self._user_values(w, p)
        out = []
        for row in self._user_rows:
            v = values[row.rows]
            violation = float(max(np.max(row.lb - v, initial=0.0), np.max(v - row.ub, initial=0.0)))
            # An inequality at a bound to 1e-7 relative, where IPOPT's iterate stops on
            # one (its bound_relax_factor is 1e-8); an equality is always at its bound.
            active = row.lb < row.ub and any(
                np.any(np.abs(v - b) <= 1e-7 * (1.0 + abs(b)))
                for b in (row.lb, row.ub)
                if math.isfinite(b)
            )
            out.append((row.label, violation, bool(active)))
        return sorted(out, key=lambda r: -r[1])

    def parameters(
        self, p_values: np.ndarray, sigma: float | None = None, x0: np.ndarray | None = None
    ) -> np.ndarray:
        """The parameter vector: the model's ``p_values``, the smoothing ``sigma`` (for a
        method with a continuation; default its first value) and the fixed initial
        state ``x0`` (default: the value the problem was written with)."""
        b = self.builder
        p = b.parameters.p0.copy()
        p[b.parameters.slice_of("p")] = p_values
        if x0 is not None:
            p[b.parameters.slice_of("x0_value")] = x0
        sigmas = self.method.continuation
        if sigmas:
            # A method with a continuation holds its parameter there (OcpMethod).
            p[b.parameters.slice_of(SMOOTHING_SIGMA)] = sigmas[0] if sigma is None else sigma
        return p

    def start_values(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Indices in ``w`` of the first element's left multipliers and their values at
        the fixed initial state in ``p``, which branch NLPs hold; None if the problem
        has none or that x0 is on no switching surface."""
        x0 = self.x0_of(p)
        if not self._start_alg or x0 is None:
            return None
        reform = self.reformulation
        pt0 = _pt_value(self.data.model, self.p_model_of(p), 0.0)
        # Only on a switching surface (a group with more than one active entry at
        # x0): elsewhere the unknowns are not degenerate, and held they take the
        # branch NLP elsewhere (the shifted MPC warm start ended 1e-6 off).
        guess = reform.stage_guess(x0, pt0)
        # stage_side is typed for symbols; numbers (DM) evaluate it.
        numeric = {k: ca.DM(v) for k, v in guess.items()}
        side = np.asarray(reform.stage_side(numeric)).ravel()  # type: ignore[arg-type]
        if all(len(a) <= 1 for a in reform.active_sets(side, BRANCH_ACTIVE)):
            return None
        values = reform.point_values(x0, pt0)
        index = np.concatenate([self._start_alg[name] for name in values])
        return index, np.concatenate([np.ravel(values[name]) for name in values])

    def x0_of(self, p: np.ndarray) -> np.ndarray | None:
        """The fixed initial state in a parameter vector (None if the problem has none)."""
        if self.fixed_x0 is None:
            return None
        return p[self.builder.parameters.slice_of("x0_value")]

    def shifted(self, w: np.ndarray, shift: int) -> np.ndarray:
        """A solution ``w`` moved ``shift`` control intervals earlier: interval ``k``
        takes interval ``k + shift``'s values, the last ``shift`` intervals repeat the
        last one, and the initial state is the state at the old ``t_shift``."""
        if shift == 0:
            return w.copy()
        blocks, reg = self.interval_blocks, self.builder.variables
        out = w.copy()
        N = len(blocks)
        for k, block in enumerate(blocks):
            out[block] = w[blocks[min(k + shift, N - 1)]]
        out[reg.index(self.x0).ravel()] = w[reg.index(self.intervals[shift - 1].x_end).ravel()]
        return out

    def p_model_of(self, p: np.ndarray) -> np.ndarray:
        """The model parameters in a parameter vector."""
        return p[self.builder.parameters.slice_of("p")]

    # -- initial guess -------------------------------------------------------

    def initial_guess(
        self,
        x_guess: Sequence[float] | np.ndarray | Callable[[float], np.ndarray] | None,
        u_guess: Sequence[float] | np.ndarray | None,
        p: np.ndarray,
    ) -> np.ndarray:
        """The start of the homotopy from guesses of the state and the control.

        Parameters
        ----------
        x_guess : array (n_x,), callable t -> array (n_x,), or None
            The state guess (None: the fixed initial state, else zeros).
        u_guess : array (n_u,) or (n_intervals, n_u), or None
            The control guess (None: zeros).
        p : ndarray
            The parameter vector (`parameters`).

        Returns
        -------
        ndarray (n_w,)
            Every state and step size from the guesses, the algebraic variables
            from the reformulation's stage guess there, within the bounds.

        Raises
        ------
        UndefinedGuess
            A model expression is not finite at a point of the guess.
        """
        reg = self.builder.variables
        model = self.data.model
        w = self.mpcc_relaxed.w0.copy()
        x_at = self._x_guess_of(x_guess, p)
        u_rows = self._u_rows_of(u_guess)
        if u_guess is not None:
            for k, u_k in enumerate(self.us):
                w[reg.index(u_k).ravel()] = u_rows[k]
        p_model = self.p_model_of(p)
        x0 = np.asarray(x_at(0.0), dtype=float).ravel()
        self._check_defined(0.0, x0, u_rows[0], p_model)
        fixed = self.x0_of(p)
        if fixed is not None:
            # The start's multipliers are computed from the fixed initial state.
            self._check_defined(0.0, fixed, u_rows[0], p_model)
        d = self.data.discretization
        hbar = self.T_nominal / (self.data.n_intervals * d.n_elements)
        for n, e in enumerate(self.elements):
            self._guess_element(w, n, e, x_at, u_rows[n // d.n_elements], p_model, hbar)
        w[reg.index(self.x0).ravel()] = x0
        if d.fesd:
            first = self.intervals[0].elements[0].start
            assert first is not None  # an FESD interval starts at a boundary point
            at = x0 if fixed is None else fixed
            pt0 = _pt_value(model, p_model, 0.0)
            for name, value in self.reformulation.point_values(at, pt0).items():
                w[reg.index(first.alg[name]).ravel()] = value
        return np.clip(w, self.mpcc_relaxed.lbw, self.mpcc_relaxed.ubw)

    def _x_guess_of(self, x_guess, p: np.ndarray) -> Callable[[float], np.ndarray]:
        """The state guess as a function of time."""
        if callable(x_guess):
            return x_guess
        n_x = self.data.model.n_x
        fixed = self.x0_of(p)
        if x_guess is not None:
            x_const = as_values(x_guess, n_x, "x_guess")
        else:
            x_const = np.zeros(n_x) if fixed is None else fixed
        return lambda t: x_const

    def _u_rows_of(self, u_guess) -> np.ndarray:
        """The control guess, one row per interval."""
        N, n_u = self.data.n_intervals, self.data.model.n_u
        if u_guess is None:
            return np.zeros((N, n_u))
        u_arr = np.asarray(u_guess, dtype=float)
        u_arr = np.tile(u_arr.ravel(), (N, 1)) if u_arr.ndim <= 1 else u_arr
        if u_arr.shape != (N, n_u):
            raise ValueError(f"u_guess: expected shape ({n_u},) or ({N}, {n_u}), got {u_arr.shape}")
        return u_arr

    def _check_defined(self, t: float, x: np.ndarray, u: np.ndarray, p_model: np.ndarray) -> None:
        # The stage guesses need the active region, which is undefined there.
        undefined = self.finite_check(x, u, p_model, t=t)
        if undefined is not None:
            raise UndefinedGuess(f"initial guess at t = {t:.6g}: {undefined}")

    def _guess_element(
        self,
        w: np.ndarray,
        n: int,
        e: Element,
        x_at: Callable[[float], np.ndarray],
        u: np.ndarray,
        p_model: np.ndarray,
        hbar: float,
    ) -> None:
        """Write the guess of element ``n`` (nominal length ``hbar``) into ``w``."""
        reg, model = self.builder.variables, self.data.model
        tab = self.data.discretization.tableau
        for c_i, st in zip(tab.c, e.stages, strict=True):
            t_i = (n + c_i) * hbar
            x_i = np.asarray(x_at(t_i), dtype=float).ravel()
            self._check_defined(t_i, x_i, u, p_model)
            w[reg.index(st.x).ravel()] = x_i
            guess = self.reformulation.stage_guess(x_i, _pt_value(model, p_model, t_i))
            for name, value in guess.items():
                w[reg.index(st.alg[name]).ravel()] = value
                if e.end is not None and e.end.alg is not st.alg and name in e.end.alg:
                    w[reg.index(e.end.alg[name]).ravel()] = value
        w[reg.index(e.x_end).ravel()] = np.asarray(x_at((n + 1) * hbar), dtype=float).ravel()
        if self.data.discretization.fesd:
            w[reg.index(e.h).ravel()] = hbar


def _sort_constraints(data: OcpData):
    """Split constraints into variable bounds (on x or u) and rows by location."""
    model = data.model
    x_lb, x_ub = np.full(model.n_x, -math.inf), np.full(model.n_x, math.inf)
    u_lb, u_ub = np.full(model.n_u, -math.inf), np.full(model.n_u, math.inf)
    x_pos = {symbol_id(model.x[i]): i for i in range(model.n_x)}
    u_pos = {symbol_id(model.u[i]): i for i in range(model.n_u)}
    rows: dict[str, list] = {"path": [], "t0": [], "tf": []}
    for con in data.constraints:
        for i in range(int(con.expr.numel())):
            e, lb, ub = con.expr[i], con.lb[i], con.ub[i]
            h = symbol_id(e) if e.is_symbolic() else None
            if con.where == "path" and h in x_pos:
                j = x_pos[h]
                x_lb[j], x_ub[j] = max(x_lb[j], lb), min(x_ub[j], ub)
            elif con.where == "path" and h in u_pos:
                j = u_pos[h]
                u_lb[j], u_ub[j] = max(u_lb[j], lb), min(u_ub[j], ub)
            else:
                rows[con.where].append((e, lb, ub))
    for name, lo, hi in (("x", x_lb, x_ub), ("u", u_lb, u_ub)):
        if np.any(lo > hi):
            j = int(np.argmax(lo > hi))
            raise ValueError(
                f"constraint: bounds on {name}[{j}] are inconsistent ({lo[j]} > {hi[j]})"
            )
    return x_lb, x_ub, u_lb, u_ub, rows


# -- solving -------------------------------------------------------------


@dataclass(frozen=True)
class _UserRow:
    """One entry of a user's constraint: its label, its rows among the values, bounds."""

    label: str
    rows: slice
    lb: float
    ub: float


def _relation(lb: float, ub: float) -> str:
    if lb == ub:
        return f"== {lb:.6g}"
    if lb == -math.inf:
        return f"<= {ub:.6g}"
    if ub == math.inf:
        return f">= {lb:.6g}"
    return f"in [{lb:.6g}, {ub:.6g}]"


def _user_constraints(tr: Transcription, T: ca.SX) -> tuple[list[_UserRow], NumericFunction]:
    """The user's constraints entry by entry, labelled as written (``at_t0 #2``,
    ``path bound on v``), and a function of ``(w, p)`` giving their values at every
    point where the transcription imposes them (for failure messages)."""
    data, reg = tr.data, tr.builder.variables
    model = data.model
    # The transcription's own symbol: slicing ``parameters.p`` would give 1x0, not
    # 0x1, for a model without parameters when p holds one other entry (sigma).
    p_model = tr.p_model
    x_pos = {symbol_id(model.x[i]): i for i in range(model.n_x)}
    u_pos = {symbol_id(model.u[i]): i for i in range(model.n_u)}
    all_x = (
        [tr.x0] + [st.x for e in tr.elements for st in e.stages] + [e.x_end for e in tr.elements]
    )
    starts = [(iv.x_start, iv.u) for iv in tr.intervals]
    if data.options.constraints_everywhere:
        starts += [(st.x, iv.u) for iv in tr.intervals for e in iv.elements for st in e.stages]
    rows: list[_UserRow] = []
    values: list[ca.SX] = []
    count = {"t0": 0, "tf": 0, "path": 0}
    for con in data.constraints:
        count[con.where] += 1
        n = int(con.expr.numel())
        for i in range(n):
            e, lb, ub = con.expr[i], float(con.lb[i]), float(con.ub[i])
            h = symbol_id(e) if e.is_symbolic() else None
            entry = f" entry {i}" if n > 1 else ""
            if con.where == "t0":
                label = f"at_t0 #{count['t0']}{entry} ({short(e)} {_relation(lb, ub)})"
                v = [_subst(e, data, tr.x0, tr.us[0], p_model, T)]
            elif con.where == "tf":
                label = f"at_tf #{count['tf']}{entry} ({short(e)} {_relation(lb, ub)})"
                v = [_subst(e, data, tr.x_N, tr.us[-1], p_model, T)]
            elif h in x_pos:
                label = f"path bound on {e} ({_relation(lb, ub)})"
                v = [x[x_pos[h]] for x in all_x]
            elif h in u_pos:
                label = f"path bound on {e} ({_relation(lb, ub)})"
                v = [u_k[u_pos[h]] for u_k in tr.us]
            else:
                label = f"path constraint #{count['path']}{entry} ({short(e)} {_relation(lb, ub)})"
                v = [_subst(e, data, x, u, p_model, T) for x, u in starts]
            first = sum(int(x.numel()) for x in values)
            values.append(ca.vertcat(*v))
            rows.append(_UserRow(label, slice(first, first + len(v)), lb, ub))
    fn = ca.Function(
        "ocp_user_constraints",
        [reg.w, tr.builder.parameters.p],
        [ca.vertcat(ca.SX(0, 1), *values)],
    )
    return rows, NumericFunction(fn)


def _fixed_x0(data: OcpData) -> np.ndarray | None:
    """The initial state if equalities ``at_t0(x[i]) == value`` fix all of it (in one
    constraint or component by component)."""
    model = data.model
    position = {symbol_id(model.x[i]): i for i in range(model.n_x)}
    fixed = np.full(model.n_x, np.nan)
    for con in data.constraints:
        if con.where != "t0":
            continue
        for i in range(int(con.expr.numel())):
            e = con.expr[i]
            if e.is_symbolic() and symbol_id(e) in position and con.lb[i] == con.ub[i]:
                fixed[position[symbol_id(e)]] = con.lb[i]
    return fixed if np.all(np.isfinite(fixed)) else None


def _pt_value(model: FilippovModel, p_model: np.ndarray, t: float) -> np.ndarray:
    """``model.with_time`` of numbers (a NumPy vector; it is typed for symbols too)."""
    return np.asarray(model.with_time(p_model, t), dtype=float)


def _subst(expr: ca.SX, ocp: OcpData, x: ca.SX, u: ca.SX, p: ca.SX, T: ca.SX) -> ca.SX:
    syms = [ocp.x, ocp.u, ocp.p]
    vals = [x, u, p]
    if ocp.T.is_symbolic():
        syms.append(ocp.T)
        vals.append(T)
    return ca.substitute(expr, ca.vertcat(*syms), ca.vertcat(*vals))
