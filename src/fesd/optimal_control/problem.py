"""Direct optimal control of Filippov systems with FESD [FESD §5].

Problems are written as on paper, in the style of CasADi's Opti stack::

    ocp = fesd.Ocp(model, t_final=4.0, n_intervals=6, n_stages=3)
    ocp.minimize(ocp.integral(ca.sumsqr(u)) + ocp.at_tf(ca.sumsqr(x)))
    ocp.subject_to(ocp.at_t0(x) == x0)
    ocp.subject_to(ocp.bounded(-10, u, 10))
    ocp.subject_to(ocp.at_tf(x[:2]) == [0, 0])
    result = ocp.solve()

The horizon has ``n_intervals`` control intervals with piecewise-constant
controls, each discretised by one FESD interval (or by standard time
stepping, or by the smoothing baseline: ``method``). Everything becomes one
`Mpcc`, solved by the relaxation homotopy and finished by a branch NLP.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import casadi as ca
import numpy as np

from fesd._validate import (
    as_vector,
    check_int,
    check_positive,
    check_symbols,
    is_number,
    symbol_ids,
)
from fesd.discretization import (
    DiscretizationOptions,
    split_options,
)
from fesd.model import FilippovModel, as_column
from fesd.mpcc import HomotopyOptions
from fesd.optimal_control.methods import METHODS, as_method
from fesd.optimal_control.options import OCP_IPOPT, FreeTime, OcpOptions, default_solver
from fesd.optimal_control.solver import OcpSolver
from fesd.optimal_control.syntax import (
    Constraint,
    Cost,
    Evaluated,
    OcpData,
    as_cost,
    as_values,
    parse_comparison,
    short,
    term_of,
)
from fesd.optimal_control.transcription import Transcription
from fesd.progress import ProgressArg, reporter
from fesd.reformulation import (
    ReformulationFactory,
    StewartReformulation,
    check_factory,
)
from fesd.results import OcpResult


class Ocp:
    """An optimal control problem for a `FilippovModel`.

    Parameters
    ----------
    model : FilippovModel
    t_final : float or FreeTime
        Horizon length, or a free final time.
    n_intervals : int
        Number of control intervals ``N`` (piecewise-constant controls).
    discretization : DiscretizationOptions, optional
    options : OcpOptions, optional
    reformulation : str or callable, optional
        ``"stewart"`` (default) or ``"heaviside"``, or a callable: the model ->
        the `Reformulation` to transcribe with (methods `Fesd` and
        `TimeStepping`).
        `Smoothing` builds its own (its sigma is a parameter).
    **kwargs
        Fields of `DiscretizationOptions` or `OcpOptions` by name
        (``n_elements``, ``n_stages``, ``scheme``, ``method``, ...):
        ``method=Fesd()`` (default), ``TimeStepping()``,
        ``Smoothing(sigmas=...)`` or their names.
    """

    def __init__(
        self,
        model: FilippovModel,
        *,
        t_final: float | FreeTime,
        n_intervals: int,
        discretization: DiscretizationOptions | None = None,
        options: OcpOptions | None = None,
        reformulation: ReformulationFactory | None = None,
        **kwargs,
    ) -> None:
        if not isinstance(model, FilippovModel):
            raise ValueError(f"model: expected a FilippovModel, got {type(model).__name__}")
        n_intervals = check_int("n_intervals", n_intervals, 1)
        if not isinstance(t_final, FreeTime):
            if not is_number(t_final):
                raise ValueError(f"t_final: expected a number > 0 or FreeTime, got {t_final!r}")
            check_positive("t_final", t_final)
        kw_d, kw_o = split_options(kwargs, DiscretizationOptions, OcpOptions)
        d = discretization or DiscretizationOptions()
        o = options or OcpOptions()
        o = replace(o, **kw_o) if kw_o else o
        # One replace: options valid only without FESD (n_elements=1) are checked
        # together with the method.
        method = o.method
        d = replace(d, **{**kw_d, "fesd": method.uses_fesd})
        if reformulation is not None and not method.accepts_reformulation:
            takes = [m for m in METHODS if as_method(m).accepts_reformulation]
            raise ValueError(
                f"reformulation: method {method.name!r} builds its own reformulation; "
                f"give a reformulation with method {' or '.join(map(repr, takes))}"
            )
        self.reformulation = check_factory(reformulation or StewartReformulation)
        self.model = model
        self.options = o
        self.discretization = d
        self.n_intervals = n_intervals
        self.t_final = t_final
        self.x, self.u, self.p = model.x, model.u, model.p
        #: The final time: a symbol usable in costs and constraints when free.
        self.T = ca.SX.sym("T") if isinstance(t_final, FreeTime) else ca.SX(float(t_final))
        self._cost: Cost | None = None
        self._constraints: list[Constraint] = []
        # None until set_parameters: a model's parameters have no silent default.
        self._p_values: np.ndarray | None = np.zeros(0) if model.n_p == 0 else None
        self._built: OcpSolver | None = None

    # -- writing the problem -------------------------------------------------

    def integral(self, expr) -> Cost:
        """``int_0^T expr(x, u) dt`` (``expr`` a scalar, it may hold ``p`` and ``T``), by
        the RK quadrature of every element."""
        return term_of("integral", self._check_expr(expr, "integral", allow_T=True))

    def at_t0(self, expr) -> Evaluated:
        """An expression in ``x`` evaluated at ``t = 0``."""
        return Evaluated(self._check_expr(expr, "at_t0", allow_T=True), "t0")

    def at_tf(self, expr) -> Evaluated:
        """An expression in ``x``, ``u`` and ``T`` evaluated at ``t = T``."""
        return Evaluated(self._check_expr(expr, "at_tf", allow_T=True), "tf")

    def bounded(self, lb, expr, ub) -> Constraint:
        """``lb <= expr <= ub``: a path constraint, or at t0/tf for ``at_t0/at_tf(...)``."""
        where = "path"
        if isinstance(expr, Evaluated):
            where, expr = expr.where, expr.expr
        else:
            expr = self._check_expr(expr, "bounded", allow_T=True)
        n = int(expr.numel())
        lb_arr, ub_arr = as_values(lb, n, "lb"), as_values(ub, n, "ub")
        if np.any(lb_arr > ub_arr):
            i = int(np.argmax(lb_arr > ub_arr))
            raise ValueError(f"lb: exceeds ub at entry {i} ({lb_arr[i]} > {ub_arr[i]})")
        return Constraint(expr, lb_arr, ub_arr, where)

    def minimize(self, cost) -> None:
        """Set the objective.

        Parameters
        ----------
        cost : Cost, at_t0/at_tf term, CasADi expression or number
            Built from ``integral(...)``, ``at_t0(...)``, ``at_tf(...)``, ``T``,
            parameters and numbers by ``+ - * / **``. An expression in the
            states or controls outside those wrappers has no time to be
            evaluated at, so it is refused (the message says which wrapper).
        """
        self._cost = self._check_cost(as_cost(cost))
        self._built = None

    def _check_cost(self, cost: Cost) -> Cost:
        xu = set(symbol_ids(self.x)) | set(symbol_ids(self.u))
        known = xu | set(symbol_ids(self.p)) | set(symbol_ids(self.T))
        for raw in cost.raw:
            ids = symbol_ids(raw)
            if xu & set(ids):
                text = short(raw)
                raise ValueError(
                    f"minimize: {text} is in the states or controls but not inside a cost "
                    f"term, so it has no time to be evaluated at: write ocp.integral({text}) "
                    f"for a running cost, ocp.at_tf({text}) for its value at the final time "
                    f"or ocp.at_t0({text}) at the initial time"
                )
            foreign = sorted(name for k, name in ids.items() if k not in known)
            if foreign:
                raise ValueError(
                    f"minimize: {short(raw)} depends on {foreign}, which are not "
                    "parameters or the final time of the problem"
                )
        for term in cost.terms:
            foreign = sorted(name for k, name in symbol_ids(term.expr).items() if k not in known)
            if foreign:
                raise ValueError(
                    f"minimize: {term.label} depends on {foreign}, which are not states, "
                    "controls, parameters or the final time of the problem (a term of "
                    "another Ocp?)"
                )
        return cost

    def subject_to(self, constraint: Constraint | ca.SX) -> None:
        """Add a constraint: ``bounded(...)``, ``at_t0/at_tf(...) == / <= / >= value``
        or a CasADi comparison of path expressions (``v <= 2``)."""
        if isinstance(constraint, ca.SX):
            constraint = parse_comparison(self._check_expr(constraint, "constraint", True))
        if not isinstance(constraint, Constraint):
            raise ValueError(
                f"constraint: expected a Constraint or a CasADi comparison, got {constraint!r}"
            )
        if np.any(constraint.lb > constraint.ub):
            i = int(np.argmax(constraint.lb > constraint.ub))
            raise ValueError(f"lb: exceeds ub at entry {i}")
        self._constraints.append(constraint)
        self._built = None

    def set_parameters(self, values) -> None:
        """Numeric values of the model parameters ``p`` (required before `solve` when the
        model has parameters: there is no default)."""
        arr = np.asarray(values, dtype=float).ravel()
        if arr.size != self.model.n_p or not np.all(np.isfinite(arr)):
            raise ValueError(f"p: expected {self.model.n_p} finite values, got {values!r}")
        self._p_values = arr

    def _check_expr(self, expr, name: str, allow_T: bool) -> ca.SX:
        if isinstance(expr, (list, tuple, np.ndarray, int, float, ca.DM)):
            expr = as_column(expr, name)
        if not isinstance(expr, ca.SX):
            raise ValueError(f"{name}: expected a CasADi SX expression, got {type(expr).__name__}")
        allowed = [self.x, self.u, self.p] + ([self.T] if allow_T and self.T.is_symbolic() else [])
        known = {k for a in allowed for k in symbol_ids(a)}
        what = "states, controls, parameters or the final time of the problem"
        check_symbols(name, expr, known, what)
        return ca.vec(expr)

    # -- transcription -------------------------------------------------------

    def data(self) -> OcpData:
        """The problem as written so far (what a transcription is built from)."""
        if self._cost is None:
            raise ValueError("cost: call minimize(...) before solve()")
        return OcpData(
            model=self.model,
            t_final=self.t_final,
            n_intervals=self.n_intervals,
            discretization=self.discretization,
            options=self.options,
            reformulation=self.reformulation,
            cost=self._cost,
            constraints=tuple(self._constraints),
            T=self.T,
        )

    def _build(self) -> OcpSolver:
        if self._built is None:
            if self._cost is None:
                raise ValueError("cost: call minimize(...) before solve()")
            self._built = OcpSolver(Transcription(self.data()))
        return self._built

    def transcribe(self) -> Transcription:
        """The transcription of the problem as written: its variables, MPCCs, readout
        and initial guess.

        Built on first use (by this or by `solve`) and again after `minimize` or
        `subject_to`; until then every call and every solve uses this one object.
        """
        return self._build().tr

    @property
    def parameter_values(self) -> np.ndarray | None:
        """The model parameters' values `set_parameters` gave (None until then, for a
        model with parameters): what `Transcription.parameters` takes."""
        return None if self._p_values is None else self._p_values.copy()

    def solve(
        self,
        *,
        x_guess: Sequence[float] | Callable[[float], np.ndarray] | None = None,
        u_guess: Sequence[float] | np.ndarray | None = None,
        solver: HomotopyOptions | None = None,
        progress: ProgressArg = False,
        x0: Sequence[float] | np.ndarray | None = None,
        warm_start: OcpResult | None = None,
        shift: int = 0,
        **solver_options,
    ) -> OcpResult:
        """Solve the problem.

        Parameters
        ----------
        x_guess : array (n_x,) or callable t -> array, optional
            Initial guess of the state trajectory (default: zeros, or the
            fixed initial state).
        u_guess : array (n_u,) or (n_intervals, n_u), optional
        solver : HomotopyOptions, optional
            Default: `default_solver()` (IPOPT's adaptive barrier strategy,
            ``nlp_tol=1e-6`` and ``kappa=0.01``; the final branch NLP is solved to 1e-10).
        progress : bool or callable, optional
            ``True``: a line on ``sys.stderr`` at most once per second once the
            solve has taken a second (`fesd.ProgressPrinter`); a callable is
            called with a `fesd.Progress` (task ``"ocp"``, unit ``"NLP"``)
            after every homotopy and branch NLP. Default: silent.
        x0 : array (n_x,), optional
            The initial state, in place of the value of the problem's
            ``at_t0(x) == value`` constraint (which must fix the whole state):
            a re-solve from another state without a new build.
        warm_start : OcpResult, optional
            A previous solution of this problem (same grid): the initial guess,
            primal, in place of ``x_guess, u_guess``. The relaxation homotopy
            still runs from its first level (see benchmarks/README.md for what
            starting it lower measured: no gain, other local optima).
        shift : int
            Move ``warm_start`` this many control intervals earlier first
            (a receding horizon: the last intervals repeat the last one).
        **solver_options
            Fields of `HomotopyOptions` by name (``comp_tol``, ``max_iter``,
            ``verbose``, ...). Without ``solver``, ``ipopt_options`` are
            added to (and override by name) the default barrier settings.

        Returns
        -------
        OcpResult
            ``status`` is ``"failed"`` when the MPCC could not be solved, or
            when a model expression is not finite at a point of the initial
            guess (the message names it, with the time and state).
        """
        if self._p_values is None:
            names = [str(self.p[i]) for i in range(self.model.n_p)]
            raise ValueError(
                f"p: the model has {self.model.n_p} parameter(s) {names}; call "
                "ocp.set_parameters(values) before solve()"
            )
        (kw,) = split_options(solver_options, HomotopyOptions)
        s_opts = solver or default_solver()
        if solver is None and isinstance(kw.get("ipopt_options"), Mapping):
            # Given IPOPT options add to the tuned barrier settings, as one
            # more option (a print level, say) should not discard them.
            kw["ipopt_options"] = {**OCP_IPOPT, **kw["ipopt_options"]}
        s_opts = replace(s_opts, **kw) if kw else s_opts
        report = reporter(progress)
        built = self._build()
        tr = built.tr
        if x0 is not None:
            if tr.fixed_x0 is None:
                raise ValueError(
                    "x0: the problem has no constraint at_t0(x) == value fixing the whole "
                    "initial state, so there is no initial state to replace"
                )
            x0 = as_vector(x0, self.model.n_x, "x0")
        shift = check_int("shift", shift, 0)
        if warm_start is not None:
            n_w = tr.mpcc_relaxed.n_w
            if not isinstance(warm_start, OcpResult) or np.size(warm_start.w) != n_w:
                raise ValueError(
                    f"warm_start: expected an OcpResult of this problem ({n_w} variables), "
                    f"got {type(warm_start).__name__}"
                    + (
                        f" with {np.size(warm_start.w)}"
                        if isinstance(warm_start, OcpResult)
                        else ""
                    )
                )
            if shift >= self.n_intervals:
                raise ValueError(
                    f"shift: expected fewer than n_intervals = {self.n_intervals}, got {shift}"
                )
            if shift and isinstance(self.t_final, FreeTime):
                raise ValueError("shift: a free final time has no fixed interval to shift by")
        elif shift:
            raise ValueError("shift: only with warm_start")
        # The whole homotopy runs from the previous solution. Measured on the
        # sliding-mode MPC (examples/sliding_mode_mpc.py, benchmarks/README.md):
        # starting it lower (at sqrt(sigma_first sigma_last) of the previous solve)
        # or at the exact problem (the previous active set's branch NLP) found other
        # local optima and took more IPOPT iterations overall, or diverged.
        start = None if warm_start is None else tr.shifted(np.asarray(warm_start.w, float), shift)
        return built.solve(x_guess, u_guess, self._p_values, s_opts, report, x0=x0, start=start)
