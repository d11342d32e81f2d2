"""Optimal control of contact models in physical time (an application of `fesd.contact`).

`ContactOcp` is written like `fesd.Ocp`, in the contact model's own symbols
``q, v, u, p`` and the physical time ``t``; it builds a `fesd.Ocp` over the
time-freezing reformulation and adds what makes its control grid live in
physical time:

* the **speed of time** ``s_k`` (`TimeFreezingOptions.speed_of_time`): one
  more control, constant per control interval, that scales the whole
  right-hand side, bounded by ``speed_bounds``;
* the **numerical time** ``tau`` as a state (``tau' = 1`` in every mode) and
  the **clock constraints** ``t(tau_k) = tau_k`` at every control-interval
  boundary ``tau_k = k T / N``. The numerical horizon is the physical one,
  ``T``, so the control grid is equidistant in physical time: control ``u_k``
  acts on ``[k T/N, (k+1) T/N]`` of physical time. Inside an interval with
  an impact (where the clock stands still) or with persistent contact (where
  it runs slower) the speed of time is larger than 1 and makes up for it;
* the initial virtual depths ``s = 0``, clock ``t = 0`` and ``tau = 0``.

Costs and constraints refer to physical time: `ContactOcp.integral` is
``int_0^T L dt`` in physical time (a quadrature state that stands still
during impacts), path constraints hold at the control-interval boundaries
(physical times ``k T / N``), and with a free horizon ``T`` is the physical
final time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from fesd._validate import as_vector, check_number, check_symbols, symbol_ids
from fesd.contact.model import ContactModel
from fesd.contact.simulate import ContactPhase, ContactTrajectory, Impact, contact_events
from fesd.contact.time_freezing import TimeFreezing, TimeFreezingOptions
from fesd.model import as_column
from fesd.optimal_control import (
    Constraint,
    Cost,
    CostTerm,
    Evaluated,
    FreeTime,
    Ocp,
    as_cost,
    parse_comparison,
    term_of,
)
from fesd.results import OcpResult
from fesd.status import Status

__all__ = ["SPEED_BOUNDS", "ContactOcp", "ContactOcpResult"]

#: Default bounds of the speed of time. Never below 1: free motion advances
#: the clock at the rate 1, contact phases slower and impacts not at all, so an
#: interval always needs at least its physical length of numerical time; an
#: impact or contact phase may take up to 1 - 1/25 of an interval's numerical
#: time.
SPEED_BOUNDS = (1.0, 25.0)


@dataclass(frozen=True, eq=False)
class ContactOcpResult(ContactTrajectory):
    """A `ContactOcp` solution, read in physical time.

    Attributes
    ----------
    ocp : OcpResult
        The solution of the reformulated problem (numerical time).
    time_freezing : TimeFreezing
    tau, t : ndarray, shape (n_el + 1,)
        Numerical and physical time of every element boundary.
    q, v : ndarray, shape (n_el + 1, n_q)
    u : ndarray, shape (N, n_u)
        Controls of the contact model per control interval.
    speed : ndarray, shape (N,)
        Speed of time per control interval.
    t_controls : ndarray, shape (N + 1,)
        Physical time (the clock) at the control-interval boundaries.
    T : float
        Physical horizon.
    impacts, phases : tuple
        As in `ContactSimResult`.
    """

    ocp: OcpResult
    time_freezing: TimeFreezing
    tau: np.ndarray
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    speed: np.ndarray
    t_controls: np.ndarray
    T: float
    impacts: tuple[Impact, ...]
    phases: tuple[ContactPhase, ...]

    @property
    def status(self) -> Status:
        return self.ocp.status

    @property
    def message(self) -> str:
        return self.ocp.message

    @property
    def cost(self) -> float:
        return self.ocp.cost

    @property
    def q0(self) -> np.ndarray:
        return self.q[0]

    @property
    def v0(self) -> np.ndarray:
        return self.v[0]

    @property
    def grid_error(self) -> float:
        """``max_k |t_k - k T / N|``: how far the control grid is from equidistant
        in physical time."""
        N = len(self.t_controls) - 1
        return float(np.max(np.abs(self.t_controls - np.linspace(0.0, self.T, N + 1))))


class ContactOcp:
    """An optimal control problem for a `ContactModel`, in physical time.

    Parameters
    ----------
    model : ContactModel
    t_final : float or FreeTime
        Physical horizon ``T``, or a free one (its bounds and guess in
        physical time).
    n_intervals : int
        Control intervals ``N``, equidistant in physical time.
    time_freezing : TimeFreezingOptions, optional
        Constants of the auxiliary dynamics (``speed_of_time`` is set here).
    speed_bounds : (float, float)
        Bounds of the speed of time, ``0 < lb <= 1 <= ub``.
    reformulation : str or callable
        ``"heaviside"`` (default: the reformulation's steps need no region
        enumeration) or ``"stewart"``.
    **kwargs
        Options of `fesd.Ocp` by name (``n_elements``, ``n_stages``,
        ``method``, ...). ``constraints_everywhere`` is not supported: the
        clock constraints hold at control-interval boundaries only.

    Attributes
    ----------
    q, v, u, p : SX
        The contact model's symbols.
    t : SX
        The physical time, usable in path and terminal constraints and the
        Mayer cost.
    T : SX
        The physical horizon: a number, or a symbol when free.
    """

    def __init__(
        self,
        model: ContactModel,
        *,
        t_final: float | FreeTime,
        n_intervals: int,
        time_freezing: TimeFreezingOptions | None = None,
        speed_bounds: tuple[float, float] = SPEED_BOUNDS,
        reformulation: str | Callable = "heaviside",
        **kwargs,
    ) -> None:
        if not isinstance(model, ContactModel):
            raise ValueError(f"model: expected a ContactModel, got {type(model).__name__}")
        if time_freezing is not None and not isinstance(time_freezing, TimeFreezingOptions):
            raise ValueError(
                f"time_freezing: expected TimeFreezingOptions, got {type(time_freezing).__name__}"
            )
        if kwargs.get("constraints_everywhere", False):
            raise ValueError(
                "constraints_everywhere: not supported for contact models; the clock "
                "constraints hold at control-interval boundaries only"
            )
        lb, ub = _speed_bounds(speed_bounds)
        self.contact = model
        self.time_freezing_options = replace(
            time_freezing or TimeFreezingOptions(), speed_of_time=True
        )
        self.speed_bounds = (lb, ub)
        self.q, self.v, self.u, self.p = model.q, model.v, model.u, model.p
        self.t = ca.SX.sym("t")
        # Checked now, so that a bad option fails here and not at solve.
        self._probe = Ocp(
            TimeFreezing(model, self.time_freezing_options, numerical_time=True).filippov,
            t_final=t_final,
            n_intervals=n_intervals,
            reformulation=reformulation,
            **kwargs,
        )
        self.n_intervals = self._probe.n_intervals
        self.t_final = t_final
        self.T = ca.SX.sym("T") if isinstance(t_final, FreeTime) else ca.SX(float(t_final))
        self._reformulation = reformulation
        self._kwargs = kwargs
        self._cost: Cost | None = None
        self._constraints: list[Constraint] = []
        self._p_values = np.zeros(model.n_p)
        self._built: tuple[TimeFreezing, Ocp] | None = None

    # -- writing the problem ----------------------------------------------------

    def integral(self, expr) -> Cost:
        """``int_0^T expr(q, v, u, p) dt`` over physical time."""
        return term_of("integral", self._check_expr(expr, "integral", allow_t=False))

    def at_t0(self, expr) -> Evaluated:
        """An expression in ``q, v, u, p`` evaluated at ``t = 0``."""
        return Evaluated(self._check_expr(expr, "at_t0", allow_t=True), "t0")

    def at_tf(self, expr) -> Evaluated:
        """An expression in ``q, v, u, p, t`` and ``T`` evaluated at ``t = T``."""
        return Evaluated(self._check_expr(expr, "at_tf", allow_t=True), "tf")

    def bounded(self, lb, expr, ub) -> Constraint:
        """``lb <= expr <= ub``: a path constraint (at the control-interval
        boundaries), or at t0/tf for ``at_t0/at_tf(...)``."""
        where = "path"
        if isinstance(expr, Evaluated):
            where, expr = expr.where, expr.expr
        else:
            expr = self._check_expr(expr, "bounded", allow_t=True)
        n = int(expr.numel())
        lb_arr = as_vector(lb, n, "lb", broadcast=True, finite=False)
        ub_arr = as_vector(ub, n, "ub", broadcast=True, finite=False)
        if np.any(lb_arr > ub_arr):
            i = int(np.argmax(lb_arr > ub_arr))
            raise ValueError(f"lb: exceeds ub at entry {i} ({lb_arr[i]} > {ub_arr[i]})")
        return Constraint(expr, lb_arr, ub_arr, where)

    def minimize(self, cost) -> None:
        """Set the objective: ``integral(...)``, ``at_t0/at_tf(...)``, ``T``,
        parameters and numbers combined by ``+ - * / **`` (as `fesd.Ocp.minimize`)."""
        # Expressions outside the terms are checked by fesd.Ocp at build.
        self._cost = as_cost(cost)
        self._built = None

    def subject_to(self, constraint: Constraint | ca.SX) -> None:
        """Add a constraint: ``bounded(...)``, ``at_t0/at_tf(...) == / <= / >= value``
        or a CasADi comparison of path expressions."""
        if isinstance(constraint, ca.SX):
            constraint = parse_comparison(self._check_expr(constraint, "constraint", True))
        if not isinstance(constraint, Constraint):
            raise ValueError(
                f"constraint: expected a Constraint or a CasADi comparison, got {constraint!r}"
            )
        self._constraints.append(constraint)
        self._built = None

    def set_parameters(self, values) -> None:
        """Numeric values of the model parameters ``p``."""
        self._p_values = as_vector(values, self.contact.n_p, "p")

    def _check_expr(self, expr, name: str, allow_t: bool) -> ca.SX:
        if isinstance(expr, (list, tuple, np.ndarray, int, float, ca.DM)):
            expr = as_column(expr, name)
        if not isinstance(expr, ca.SX):
            raise ValueError(f"{name}: expected a CasADi SX expression, got {type(expr).__name__}")
        allowed = [self.q, self.v, self.u, self.p]
        if allow_t:
            allowed.append(self.t)
            if self.T.is_symbolic():
                allowed.append(self.T)
        known = {k for a in allowed for k in symbol_ids(a)}
        where = "q, v, u, p" + (", t or T" if allow_t else " (an integral may not use t)")
        check_symbols(name, expr, known, where)
        return ca.vec(expr)

    # -- the reformulated problem -----------------------------------------------

    def build(self) -> tuple[TimeFreezing, Ocp]:
        """The time-freezing reformulation and the `fesd.Ocp` over it (built once
        per problem as written)."""
        if self._built is not None:
            return self._built
        if self._cost is None:
            raise ValueError("cost: call minimize(...) before solve()")
        integrals = [term for term in self._cost.terms if term.kind == "integral"]
        quadrature = ca.vertcat(*[term.expr for term in integrals]) if integrals else None
        tf = TimeFreezing(
            self.contact,
            self.time_freezing_options,
            quadrature=quadrature,
            numerical_time=True,
        )
        ocp = Ocp(
            tf.filippov,
            t_final=self.t_final,
            n_intervals=self.n_intervals,
            reformulation=self._reformulation,
            **self._kwargs,
        )
        x = tf.filippov.x
        tau_index = tf.tau_index
        assert tau_index is not None  # numerical_time=True above
        clock, tau = x[tf.clock_index], x[tau_index]
        mine = ca.vertcat(self.t, *([self.T] if self.T.is_symbolic() else []))
        theirs = ca.vertcat(clock, *([ocp.T] if self.T.is_symbolic() else []))

        def translate(expr: ca.SX) -> ca.SX:
            return ca.substitute(expr, mine, theirs)

        # The same objective over the reformulated model: an integral over
        # physical time is the final value of its quadrature state, boundary
        # terms see the clock as t.
        quadrature_slice = tf.quadrature_slice
        ell = ca.SX(0, 1) if quadrature_slice is None else x[quadrature_slice]
        terms, j = [], 0
        for term in self._cost.terms:
            if term.kind == "integral":
                terms.append(CostTerm("tf", ell[j], term.symbol))
                j += 1
            else:
                terms.append(CostTerm(term.kind, translate(term.expr), term.symbol))
        ocp.minimize(
            Cost(
                translate(self._cost.expr),
                tuple(terms),
                tuple(translate(r) for r in self._cost.raw),
            )
        )
        for con in self._constraints:
            ocp.subject_to(Constraint(translate(con.expr), con.lb, con.ub, con.where))
        lb, ub = self.speed_bounds
        ocp.subject_to(ocp.bounded(lb, tf.speed, ub))
        # Valid for the exact solution (s is zero outside impacts and negative
        # during them; q is frozen on the surface during impacts, so no gap is
        # ever negative), and what keeps a relaxed one from trading a virtual
        # depth s > 0 against a body inside the obstacle. Both are bounds of
        # states, so they hold at every stage point.
        ocp.subject_to(ocp.bounded(-np.inf, x[tf.s_slice], 0.0))
        ocp.subject_to(ocp.bounded(0.0, self.contact.f_c, np.inf))
        extra = [x[tf.s_slice], clock, tau]
        if ell is not None:
            extra.append(ell)
        ocp.subject_to(ocp.at_t0(ca.vertcat(*extra)) == 0)
        # The clock constraints: physical time equals numerical time at every
        # control-interval boundary (path constraints are imposed at the start
        # of every interval; the end of the last one is the terminal condition).
        ocp.subject_to(ocp.bounded(0.0, clock - tau, 0.0))
        ocp.subject_to(ocp.at_tf(clock - tau) == 0)
        ocp.set_parameters(self._p_values)
        self._built = (tf, ocp)
        return self._built

    def solve(
        self,
        *,
        q_guess: Sequence[float] | Callable[[float], np.ndarray] | None = None,
        v_guess: Sequence[float] | Callable[[float], np.ndarray] | None = None,
        u_guess: Sequence[float] | np.ndarray | None = None,
        **solver_options,
    ) -> ContactOcpResult:
        """Solve the problem.

        Parameters
        ----------
        q_guess, v_guess : array (n_q,) or callable t -> array, optional
            Guesses of the configuration and velocity (of physical time,
            taken equal to numerical time); default zeros.
        u_guess : array (n_u,) or (N, n_u), optional
            Guess of the contact model's controls (the speed of time starts at 1).
        **solver_options
            As `fesd.Ocp.solve` (``solver``, ``progress``, fields of
            `HomotopyOptions`).
        """
        tf, ocp = self.build()
        model = self.contact
        q_at = _guess(q_guess, model.n_q, "q_guess")
        v_at = _guess(v_guess, model.n_q, "v_guess")

        def x_guess(tau: float) -> np.ndarray:
            x = np.zeros(tf.n_x)
            x[tf.q_slice] = q_at(tau)
            x[tf.v_slice] = v_at(tau)
            x[tf.clock_index] = tau
            x[tf.tau_index] = tau
            return x

        N = self.n_intervals
        u_rows = np.zeros((N, model.n_u))
        if u_guess is not None:
            arr = np.asarray(u_guess, dtype=float)
            u_rows = np.tile(arr.ravel(), (N, 1)) if arr.ndim <= 1 else arr
            if u_rows.shape != (N, model.n_u):
                raise ValueError(
                    f"u_guess: expected shape ({model.n_u},) or ({N}, {model.n_u}), got {arr.shape}"
                )
        u_full = np.column_stack([u_rows, np.ones(N)])
        res = ocp.solve(x_guess=x_guess, u_guess=u_full, **solver_options)
        return _read(tf, res, self.n_intervals, ocp.discretization.n_elements)


def _read(tf: TimeFreezing, res: OcpResult, N: int, n_fe: int) -> ContactOcpResult:
    x = res.x
    clock = x[:, tf.clock_index]
    n_u = tf.contact.n_u
    impacts, phases = contact_events(tf, res)
    return ContactOcpResult(
        ocp=res,
        time_freezing=tf,
        tau=np.asarray(res.t, dtype=float),
        t=clock.copy(),
        q=x[:, tf.q_slice].copy(),
        v=x[:, tf.v_slice].copy(),
        u=np.asarray(res.u[:, :n_u], dtype=float).reshape(N, n_u),
        speed=np.asarray(res.u[:, n_u], dtype=float).copy(),
        t_controls=clock[::n_fe].copy() if len(clock) == N * n_fe + 1 else clock[[0, -1]],
        T=float(clock[-1]),
        impacts=impacts,
        phases=phases,
    )


def _speed_bounds(bounds) -> tuple[float, float]:
    try:
        lb, ub = bounds
    except (TypeError, ValueError) as err:
        raise ValueError(f"speed_bounds: expected (lb, ub), got {bounds!r}") from err
    lb = check_number("speed_bounds[0]", lb, low=0.0, low_open=True)
    ub = check_number("speed_bounds[1]", ub, finite=False)
    if not lb <= 1.0 <= ub:
        raise ValueError(
            f"speed_bounds: expected lb <= 1 <= ub (free motion runs at speed 1), got ({lb}, {ub})"
        )
    return lb, ub


def _guess(value, n: int, name: str) -> Callable[[float], np.ndarray]:
    if callable(value):
        return lambda t: as_vector(value(t), n, name)
    arr = np.zeros(n) if value is None else as_vector(value, n, name)
    return lambda t: arr
