"""The transcription of an `OcpData`: variables, MPCCs, readout and initial guess."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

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
    Interval,
    ProblemBuilder,
    add_point_variables,
    build_interval,
)
from fesd.model import FiniteCheck
from fesd.mpcc import Mpcc
from fesd.numeric import NumericFunction
from fesd.optimal_control.options import FreeTime
from fesd.optimal_control.syntax import OcpData, as_values, short
from fesd.reformulation import (
    SmoothedReformulation,
    reformulation_of,
)

#: A region counts as active for the branch NLP when its weight exceeds this
#: at some stage: far above what a relaxation leaves in inactive regions
#: once the homotopy is near its end, far below an active region's weight.
BRANCH_ACTIVE = 1e-3


class UndefinedGuess(Exception):
    """A model expression is not finite at a point of the initial guess (the message)."""


class Transcription:
    """The discretised problem of an `OcpData`, built once: variables, MPCCs, readout.

    Reads only its `OcpData`; the model parameters' values come with each solve.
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
        if o.method == "smoothing":
            self._sigma = b.parameters.add("smoothing_sigma", 1, o.smoothing_sigmas[0])
            reform = SmoothedReformulation(model, self._sigma)
        else:
            self._sigma = None
            reform = reformulation_of(data.reformulation, model)
        self.reformulation = reform
        self._finite = FiniteCheck(model)

        free_time = isinstance(data.t_final, FreeTime)
        if free_time:
            ft = data.t_final
            T = reg.add("T", 1, ft.lb, ft.ub, ft.guess)
            T_nominal = ft.guess
        else:
            T = float(data.t_final)
            T_nominal = T
        self.T, self.T_nominal = T, T_nominal
        T_sub = T if free_time else ca.SX(T)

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
            b.equal(reform.point_conditions(x0, model.with_time(p_model, 0.0), alg0))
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
            if x0_value is not None and i is not None and lb == ub == self.fixed_x0[i]:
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
        self._step_eq = [
            (k * n_fe + n, k * n_fe + n + 1, dh)
            for k, iv in enumerate(intervals)
            for n, (_, dh) in enumerate(iv.step_equilibration)
        ]
        # (element before, element after, theta(t_b^-)) of every boundary with an
        # exit condition, by global element index (interval boundaries included).
        self._exits = [
            (k * n_fe + c.element - 1, k * n_fe + c.element, c.side_end)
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
        self._elements = elements
        self._user_rows, self._user_values = _user_constraints(self, T_sub)
        self.build_time = time.perf_counter() - t_build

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
        """The parameter vector: the model's ``p_values``, the smoothing ``sigma`` and the
        fixed initial state ``x0`` (default: the value the problem was written with)."""
        b = self.builder
        p = b.parameters.p0.copy()
        p[b.parameters.slice_of("p")] = p_values
        if x0 is not None:
            p[b.parameters.slice_of("x0_value")] = x0
        if self._sigma is not None:
            p[b.parameters.slice_of("smoothing_sigma")] = (
                self.data.options.smoothing_sigmas[0] if sigma is None else sigma
            )
        return p

    def start_values(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Indices in ``w`` of the first element's left multipliers and their values at
        the fixed initial state in ``p``, which branch NLPs hold; None if the problem
        has none or that x0 is on no switching surface."""
        if not self._start_alg:
            return None
        reform, x0 = self.reformulation, self.x0_of(p)
        pt0 = self.data.model.with_time(self.p_model_of(p), 0.0)
        # Only on a switching surface (a group with more than one active entry at
        # x0): elsewhere the unknowns are not degenerate, and held they take the
        # branch NLP elsewhere (the shifted MPC warm start ended 1e-6 off).
        guess = reform.stage_guess(x0, pt0)
        side = np.asarray(reform.stage_side({k: ca.DM(v) for k, v in guess.items()})).ravel()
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
        [tr.x0] + [st.x for e in tr._elements for st in e.stages] + [e.x_end for e in tr._elements]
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


def initial_guess(tr: Transcription, x_guess, u_guess, p: np.ndarray) -> np.ndarray:
    """The start of the homotopy from the guesses of x (array or t -> array) and u."""
    ocp, reg = tr.data, tr.builder.variables
    model = ocp.model
    w = tr.mpcc_relaxed.w0.copy()
    if callable(x_guess):
        x_at = x_guess
    else:
        fixed = tr.x0_of(p)
        x_const = (
            np.zeros(model.n_x) if x_guess is None else as_values(x_guess, model.n_x, "x_guess")
        )
        if x_guess is None and fixed is not None:
            x_const = fixed
        x_at = lambda t: x_const  # noqa: E731 - constant guess
    N, T = ocp.n_intervals, tr.T_nominal
    u_rows = np.zeros((N, model.n_u))
    if u_guess is not None:
        u_arr = np.asarray(u_guess, dtype=float)
        u_arr = np.tile(u_arr.ravel(), (N, 1)) if u_arr.ndim <= 1 else u_arr
        if u_arr.shape != (N, model.n_u):
            raise ValueError(
                f"u_guess: expected shape ({model.n_u},) or ({N}, {model.n_u}), got {u_arr.shape}"
            )
        for k, u_k in enumerate(tr.us):
            w[reg.index(u_k).ravel()] = u_arr[k]
        u_rows = u_arr
    tab = ocp.discretization.tableau
    p_model = tr.p_model_of(p)
    n_fe = ocp.discretization.n_elements
    hbar = T / (N * n_fe)

    def defined(t: float, x: np.ndarray, k: int) -> None:
        # The stage guesses need the active region, which is undefined there.
        undefined = tr._finite(x, u_rows[k], p_model, t=t)
        if undefined is not None:
            raise UndefinedGuess(f"initial guess at t = {t:.6g}: {undefined}")

    x0 = np.asarray(x_at(0.0), dtype=float).ravel()
    defined(0.0, x0, 0)
    fixed = tr.x0_of(p)
    if fixed is not None:
        # The start's multipliers are computed from the fixed initial state.
        defined(0.0, fixed, 0)
    for n, e in enumerate(tr._elements):
        for c_i, st in zip(tab.c, e.stages, strict=True):
            x_i = np.asarray(x_at((n + c_i) * hbar), dtype=float).ravel()
            defined((n + c_i) * hbar, x_i, n // n_fe)
            w[reg.index(st.x).ravel()] = x_i
            guess = tr.reformulation.stage_guess(x_i, model.with_time(p_model, (n + c_i) * hbar))
            for name, value in guess.items():
                w[reg.index(st.alg[name]).ravel()] = value
                if e.end is not None and e.end.alg is not st.alg and name in e.end.alg:
                    w[reg.index(e.end.alg[name]).ravel()] = value
        w[reg.index(e.x_end).ravel()] = np.asarray(x_at((n + 1) * hbar), dtype=float).ravel()
        if ocp.discretization.fesd:
            w[reg.index(e.h).ravel()] = hbar
    w[reg.index(tr.x0).ravel()] = x0
    if ocp.discretization.fesd:
        first = tr.intervals[0].elements[0].start
        at = x0 if fixed is None else fixed
        for name, value in tr.reformulation.point_values(at, model.with_time(p_model, 0.0)).items():
            w[reg.index(first.alg[name]).ravel()] = value
    return np.clip(w, tr.mpcc_relaxed.lbw, tr.mpcc_relaxed.ubw)


def _subst(expr: ca.SX, ocp: OcpData, x: ca.SX, u: ca.SX, p: ca.SX, T: ca.SX) -> ca.SX:
    syms = [ocp.x, ocp.u, ocp.p]
    vals = [x, u, p]
    if ocp.T.is_symbolic():
        syms.append(ocp.T)
        vals.append(T)
    return ca.substitute(expr, ca.vertcat(*syms), ca.vertcat(*vals))
