"""The relaxation homotopy for MPCCs [MPCC]: a sequence of warm-started NLPs.

``sigma_{k+1} = kappa sigma_k`` from ``sigma_0`` until the complementarity
residual ``max_i min(|G_i|, |H_i|)`` meets ``comp_tol``. Each NLP starts from
the previous solution, primal *and* dual. The NLP solver is built once per
MPCC; ``sigma`` and the MPCC parameters are NLP parameters.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from fesd._validate import check_choice, check_fraction, check_int, check_positive
from fesd.mpcc import ipopt_stats
from fesd.mpcc.deadline import STOPPED, Deadline
from fesd.mpcc.equalities import excess
from fesd.mpcc.guard import guarded_nlpsol
from fesd.mpcc.problem import Mpcc
from fesd.mpcc.relaxations import RELAXATIONS, relax
from fesd.status import Outcome, Status

if TYPE_CHECKING:  # SciPy, which the infeasibility search needs, loads on first use
    from fesd.mpcc.infeasibility import InfeasibilityCertificate

__all__ = [
    "HomotopyOptions",
    "HomotopyRun",
    "HomotopySolver",
    "HomotopyState",
    "MpccResult",
    "NlpSolveStats",
    "PhaseStats",
    "Relaxation",
    "homotopy_phase",
]

#: IPOPT's status for a NaN or Inf it found itself (in a derivative, or at the start).
_INVALID = "Invalid_Number_Detected"


@dataclass(frozen=True)
class HomotopyOptions:
    """Options of the MPCC homotopy.

    Parameters
    ----------
    relaxation : str
        One of `fesd.mpcc.relaxations.RELAXATIONS`.
    sigma_0 : float
        First relaxation parameter.
    kappa : float
        Reduction factor, ``0 < kappa < 1``.
    comp_tol : float
        Stop as soon as ``max_i min(|G_i|, |H_i|) <= comp_tol``.
    max_homotopy_iter : int
        At most this many NLPs per homotopy.
    max_retries : int
        After a failed NLP, go back to the last solved one and continue with
        ``kappa <- sqrt(kappa)``, at most this many times. If no NLP has been
        solved yet, start again from ``w0`` with ``sigma <- sigma / kappa``
        (a looser relaxation is easier to solve from a poor start).
    nlp_tol : float
        IPOPT's ``tol`` for every NLP.
    max_iter : int
        IPOPT iteration limit per NLP.
    max_cpu_time : float
        IPOPT CPU-time limit per NLP, seconds.
    time_limit : float
        Wall-clock limit of one homotopy, seconds, checked between NLPs
        (``max_cpu_time`` bounds each NLP).
    warm_start_duals : bool
        Pass the previous multipliers to the next NLP.
    ipopt_options : mapping
        Further IPOPT options (names as in IPOPT's documentation).
    jit : bool
        Compile the NLP functions with CasADi's JIT (needs a C compiler).
    verbose : int
        0: silent; 1: a table on ``sys.stderr`` with one row per NLP of every
        homotopy (sigma, complementarity residual, IPOPT iterations, time,
        status); 2: also IPOPT's own iteration log (``print_level`` 5, on
        stdout; the CLI sends it to stderr).
    """

    relaxation: str = "scholtes"
    sigma_0: float = 1.0
    kappa: float = 0.1
    comp_tol: float = 1e-9
    max_homotopy_iter: int = 20
    max_retries: int = 3
    nlp_tol: float = 1e-10
    max_iter: int = 1000
    max_cpu_time: float = 60.0
    time_limit: float = math.inf
    warm_start_duals: bool = True
    ipopt_options: Mapping[str, object] = field(default_factory=dict)
    jit: bool = False
    verbose: int = 0

    def __post_init__(self) -> None:
        check_choice("relaxation", self.relaxation, RELAXATIONS)
        check_positive("sigma_0", self.sigma_0)
        check_fraction("kappa", self.kappa)
        check_positive("comp_tol", self.comp_tol)
        check_positive("max_homotopy_iter", self.max_homotopy_iter, integer=True)
        check_int("max_retries", self.max_retries, 0)
        check_positive("nlp_tol", self.nlp_tol)
        check_positive("max_iter", self.max_iter, integer=True)
        check_positive("max_cpu_time", self.max_cpu_time, finite=False)
        check_positive("time_limit", self.time_limit, finite=False)
        # A level, not a number: 1.0 and True are mistakes (``in (0, 1, 2)`` would take them).
        if isinstance(self.verbose, (bool, float)) or self.verbose not in (0, 1, 2):
            raise ValueError(f"verbose: expected 0, 1 or 2, got {self.verbose!r}")
        if not isinstance(self.ipopt_options, Mapping):
            raise ValueError("ipopt_options: expected a mapping of IPOPT option names to values")
        # Freeze a private copy: options are immutable per problem.
        object.__setattr__(self, "ipopt_options", dict(self.ipopt_options))


@dataclass(frozen=True)
class NlpSolveStats:
    """One NLP of the homotopy.

    ``cpu_time`` is IPOPT's wall time of the solve (seconds), ``function_time``
    the part of it spent evaluating the NLP's functions and derivatives (the
    rest is IPOPT's own work, mostly its linear systems); NaN where not measured.
    """

    sigma: float
    comp_residual: float
    iterations: int
    cpu_time: float
    status: str
    success: bool
    function_time: float = math.nan


@dataclass(frozen=True)
class HomotopyState:
    """The last solved NLP of a homotopy: enough to continue it (`HomotopySolver.solve`).

    ``w`` and ``extra`` (the relaxation's own variables, such as the elastic
    slack) are its solution, ``lam_x`` (of ``w`` and ``extra``) and ``lam_g``
    its multipliers, ``sigma`` its relaxation parameter.
    """

    w: np.ndarray
    extra: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    sigma: float


@dataclass(frozen=True)
class PhaseStats:
    """Work of one phase of an MPCC method (``"homotopy"``, ``"branch"``, ``"lpec"``,
    ``"infeasibility"``: the violation measure's NLPs and LPECs)."""

    name: str
    nlps: int = 0
    lpecs: int = 0
    ipopt_iterations: int = 0
    time: float = 0.0


@dataclass(frozen=True)
class MpccResult(Outcome):
    """Outcome of an MPCC solve.

    ``status`` is a `Status` (`fesd.status`): ``"solved"`` (complementarity
    met, NLPs converged), ``"failed"`` (an NLP failed), ``"not_converged"``
    (homotopy ended above ``comp_tol``), ``"time_limit"`` or ``"infeasible"``
    (the active-set method: ``w`` is a stationary point of the l1 constraint
    violation with a positive value, evidence in ``infeasibility``, a
    `fesd.mpcc.infeasibility.InfeasibilityCertificate`). `fesd.mpcc.solve`
    sets ``"solved"`` only when the returned point itself meets the tolerances.

    ``constraint_violation`` (bounds, ``g``, signs of ``G`` and ``H``) and
    ``comp_residual`` (``max_i min(|G_i|, |H_i|)``) are measured at ``w``;
    ``stationarity`` is ``"S"``, ``"B"``, ``"M"``, ``"C"``, ``"W"`` or
    ``"unknown"``, ``n_biactive`` the number of pairs with both sides zero,
    ``phases`` the work per phase. ``finished``: the homotopy's caller
    gave ``w`` (a branch solve, `HomotopyRun.finish`). ``last_solved``: the homotopy's last solved
    NLP (``None`` if none was solved, or not from a homotopy). ``nonfinite``:
    the ``w`` at which an NLP function was first not finite, which ended
    the homotopy at once (``None`` if none was).
    """

    w: np.ndarray
    f: float
    comp_residual: float
    status: Status
    message: str
    lam_x: np.ndarray
    lam_g: np.ndarray
    nlp_stats: tuple[NlpSolveStats, ...]
    cpu_time: float
    constraint_violation: float = math.nan
    stationarity: str = "unknown"
    n_biactive: int = 0
    phases: tuple[PhaseStats, ...] = ()
    finished: bool = False
    last_solved: HomotopyState | None = None
    infeasibility: InfeasibilityCertificate | None = None
    nonfinite: np.ndarray | None = None

    @property
    def n_nlp(self) -> int:
        return len(self.nlp_stats)

    @property
    def iterations(self) -> int:
        return sum(s.iterations for s in self.nlp_stats)


class HomotopySolver:
    """Solves one `Mpcc` by a relaxation homotopy; build once, call `solve` (or
    `iterate`, one NLP at a time) many times."""

    def __init__(self, mpcc: Mpcc, options: HomotopyOptions | None = None) -> None:
        self.mpcc = mpcc
        self.options = options or HomotopyOptions()
        opts = self.options
        nlp = relax(mpcc, opts.relaxation)
        self._lbg, self._ubg = nlp.lbg, nlp.ubg
        # Variables the relaxation adds after w (the elastic slack).
        self._extra = (nlp.lbx_extra, nlp.ubx_extra, nlp.x0_extra)
        base = {
            "print_level": 5 if opts.verbose >= 2 else 0,
            "tol": opts.nlp_tol,
            "max_iter": opts.max_iter,
            "max_cpu_time": opts.max_cpu_time,
            "sb": "yes",
            # IPOPT's default relaxes bounds by 1e-8, which caps the reachable
            # complementarity residual far above comp_tol.
            "bound_relax_factor": 0.0,
            **opts.ipopt_options,
        }
        # Stops an NLP once the homotopy's time limit has passed (see `Deadline`).
        self._deadline = Deadline(
            "homotopy_deadline", int(nlp.x.numel()), int(nlp.g.numel()), int(nlp.p.numel())
        )
        casadi_opts: dict = {
            "print_time": False,
            "error_on_fail": False,
            "record_time": True,
            "iteration_callback": self._deadline,
        }
        if opts.jit:
            casadi_opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": "-O2"}})
        problem = {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g}
        # Guarded: a NaN or Inf in f or g stops IPOPT at once, without CasADi's warnings.
        self._cold = guarded_nlpsol("homotopy_cold", problem, {**casadi_opts, "ipopt": base})
        # Later homotopy steps start close to the solution: a warm interior
        # point and a small barrier parameter avoid walking back to the centre.
        warm = {
            **base,
            "warm_start_init_point": "yes",
            "warm_start_bound_push": 1e-9,
            "warm_start_bound_frac": 1e-9,
            "warm_start_slack_bound_push": 1e-9,
            "warm_start_slack_bound_frac": 1e-9,
            "warm_start_mult_bound_push": 1e-9,
            "mu_init": 1e-5,
            **opts.ipopt_options,
        }
        self._warm = guarded_nlpsol("homotopy_warm", problem, {**casadi_opts, "ipopt": warm})
        self._n_g = int(nlp.g.numel())

    def iterate(
        self,
        w0: np.ndarray | None = None,
        p: np.ndarray | None = None,
        *,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        lbw: np.ndarray | None = None,
        ubw: np.ndarray | None = None,
        sigma_0: float | None = None,
        resume: HomotopyState | None = None,
        kappa: float | None = None,
        max_retries: int | None = None,
        time_limit: float | None = None,
        run_limit: float | None = None,
    ) -> HomotopyRun:
        """The homotopy from ``w0`` (default: the MPCC's ``w0``), one NLP at a time.

        Iterating the returned `HomotopyRun` solves the NLPs and yields each
        one's `Relaxation` (failed ones too, ``solved`` False); it ends where
        the homotopy ends (`solve`). A caller may stop earlier (its own rule:
        a branch solve that finished the homotopy, say) and ask the run for
        its `HomotopyRun.result` or `HomotopyRun.finish` with a point of its own.

        ``lam_x0, lam_g0`` warm-start the first NLP's multipliers (then the
        warm-start solver is used from the first NLP on); ``lbw, ubw``
        override the variable bounds; ``sigma_0`` the first relaxation;
        ``time_limit`` (seconds) the options' one, if shorter; ``run_limit``
        is the limit of the whole run this solve is the rest of (a caller's
        budget less what it spent), which a time-limit message names
        (default: the limit this solve had).
        ``resume`` continues a homotopy from its last solved NLP (a
        `MpccResult.last_solved`), primal and dual, with the next ``sigma``
        its ``sigma`` times ``kappa`` (default the options' ``kappa``, which
        also reduces ``sigma`` from then on); ``w0, lam_x0, lam_g0,
        sigma_0`` are then ignored. ``max_retries`` overrides the options'.
        """
        return HomotopyRun(
            self,
            w0,
            p,
            lam_x0=lam_x0,
            lam_g0=lam_g0,
            lbw=lbw,
            ubw=ubw,
            sigma_0=sigma_0,
            resume=resume,
            kappa=kappa,
            max_retries=max_retries,
            time_limit=time_limit,
            run_limit=run_limit,
        )

    def solve(
        self,
        w0: np.ndarray | None = None,
        p: np.ndarray | None = None,
        *,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        lbw: np.ndarray | None = None,
        ubw: np.ndarray | None = None,
        sigma_0: float | None = None,
        resume: HomotopyState | None = None,
        kappa: float | None = None,
        max_retries: int | None = None,
        time_limit: float | None = None,
        run_limit: float | None = None,
    ) -> MpccResult:
        """Run the homotopy to its end: `iterate` (the same arguments) to the last NLP."""
        run = self.iterate(
            w0,
            p,
            lam_x0=lam_x0,
            lam_g0=lam_g0,
            lbw=lbw,
            ubw=ubw,
            sigma_0=sigma_0,
            resume=resume,
            kappa=kappa,
            max_retries=max_retries,
            time_limit=time_limit,
            run_limit=run_limit,
        )
        for _ in run:
            pass
        return run.result()

    def _solve_nlp(self, warm: bool, deadline: float, **args: np.ndarray) -> _NlpOutcome:
        """One NLP from ``args`` (x0, p, bounds, multipliers), stopped at ``deadline``."""
        solver = self._warm if warm else self._cold
        # Set before every NLP: runs of this solver may interleave.
        self._deadline.until(deadline)
        self._deadline.stop_on(solver.record)
        sol = solver(lbg=self._lbg, ubg=self._ubg, **args)
        st = solver.stats()
        return _NlpOutcome(
            x=np.asarray(sol["x"], dtype=float).ravel(),
            lam_x=np.asarray(sol["lam_x"], dtype=float).ravel(),
            lam_g=np.asarray(sol["lam_g"], dtype=float).ravel(),
            status=str(st.get("return_status", "unknown")),
            iterations=ipopt_stats.iterations(st),
            wall_time=float(st.get("t_wall_total", math.nan)),
            function_time=ipopt_stats.function_time(st),
            nonfinite=solver.nonfinite,
        )

    def _overdetermined(self, lbx: np.ndarray, ubx: np.ndarray) -> str:
        """Why IPOPT cannot solve the relaxed NLP with these bounds ("" if it can): more
        equality constraints than variables. IPOPT would stop at once, after CasADi's
        warning "NLP is overconstrained"."""
        over = excess(lbx, ubx, self._lbg, self._ubg)
        if over <= 0:
            return ""
        rows = int(np.count_nonzero(self._lbg == self._ubg))
        fixed = int(np.count_nonzero(lbx == ubx))
        why = (
            f"the {self.options.relaxation} NLP has {rows + fixed} equality constraints for "
            f"{lbx.size} variables ({rows} rows of g with equal bounds, {fixed} fixed "
            f"variable{'s' if fixed != 1 else ''}), which IPOPT cannot solve"
        )
        if self.options.relaxation == "smoothing":
            why += (
                f"; {self.mpcc.n_comp} of the rows are its G_i H_i = sigma, one per pair: "
                "relaxations by inequalities (scholtes, the default active_set) add none"
            )
        return why

    def _print_header(self) -> None:
        mpcc = self.mpcc
        print(
            f"homotopy ({self.options.relaxation}) of {mpcc.name}: {mpcc.n_w} variables, "
            f"{self._n_g} constraints, {mpcc.n_comp} complementarity pairs\n"
            f"  {'NLP':>4} {'sigma':>9} {'comp. res.':>10} {'iters':>6} {'time/s':>8}  status",
            file=sys.stderr,
            flush=True,
        )

    @staticmethod
    def _print_row(k: int, st: NlpSolveStats) -> None:
        print(
            f"  {k:>4} {st.sigma:>9.2e} {st.comp_residual:>10.2e} {st.iterations:>6} "
            f"{st.cpu_time:>8.3f}  {st.status}",
            file=sys.stderr,
            flush=True,
        )


@dataclass(frozen=True)
class _NlpOutcome:
    """What one IPOPT solve of the relaxed NLP returned."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    status: str
    iterations: int
    wall_time: float
    function_time: float
    nonfinite: np.ndarray | None


@dataclass(frozen=True)
class Relaxation:
    """One NLP of a homotopy, as `HomotopyRun` yields it.

    ``w`` is its solution (its last iterate if it failed), ``comp_residual``
    ``max_i min(|G_i|, |H_i|)`` there, ``stats`` its `NlpSolveStats` (IPOPT's
    status, iterations, time). ``solved``: IPOPT converged; ``converged``:
    also ``comp_residual <= comp_tol``, the homotopy ends with it. ``state``
    continues the homotopy from it (`HomotopySolver.iterate` ``resume``;
    ``None`` if it failed).
    """

    sigma: float
    w: np.ndarray
    comp_residual: float
    stats: NlpSolveStats
    solved: bool
    converged: bool = False
    state: HomotopyState | None = None

    @property
    def status(self) -> str:
        """IPOPT's return status."""
        return self.stats.status


class HomotopyRun:
    """One run of a `HomotopySolver` (`HomotopySolver.iterate`): iterate it for the NLPs.

    All the run's state lives here, none on the solver, so runs of one solver
    may follow or interleave each other.
    """

    def __init__(
        self,
        solver: HomotopySolver,
        w0: np.ndarray | None,
        p: np.ndarray | None,
        *,
        lam_x0: np.ndarray | None,
        lam_g0: np.ndarray | None,
        lbw: np.ndarray | None,
        ubw: np.ndarray | None,
        sigma_0: float | None,
        resume: HomotopyState | None,
        kappa: float | None,
        max_retries: int | None,
        time_limit: float | None,
        run_limit: float | None,
    ) -> None:
        self._solver = solver
        opts = self._options = solver.options
        mpcc = self._mpcc = solver.mpcc
        self._w = np.array(mpcc.w0 if w0 is None else w0, dtype=float)
        self._p = np.array(mpcc.p0 if p is None else p, dtype=float)
        lb_extra, ub_extra, extra = solver._extra
        self._extra = extra
        self._lbx = np.concatenate([mpcc.lbw if lbw is None else lbw, lb_extra])
        self._ubx = np.concatenate([mpcc.ubw if ubw is None else ubw, ub_extra])
        n_x = mpcc.n_w + extra.size
        self._lam_x = np.zeros(n_x) if lam_x0 is None else np.array(lam_x0, dtype=float)
        self._lam_g = np.zeros(solver._n_g) if lam_g0 is None else np.array(lam_g0, dtype=float)
        self._warm = lam_x0 is not None and lam_g0 is not None
        self._sigma = opts.sigma_0 if sigma_0 is None else float(sigma_0)
        self._residual = math.inf
        self._kappa = opts.kappa if kappa is None else check_fraction("kappa", kappa)
        self._last_ok_sigma: float | None = None
        self._last_solved = resume
        if resume is not None:
            # As after a solved NLP of this run: warm, and a failure retries from it.
            self._w = np.array(resume.w, dtype=float)
            self._extra = np.array(resume.extra, dtype=float)
            self._lam_x = np.array(resume.lam_x, dtype=float)
            self._lam_g = np.array(resume.lam_g, dtype=float)
            self._warm, self._last_ok_sigma = True, resume.sigma
            self._sigma = resume.sigma * self._kappa
            self._residual = mpcc.complementarity_residual(self._w, self._p)
        self._t_start = time.perf_counter()
        self._stats: list[NlpSolveStats] = []
        #: ``None`` while the homotopy goes on (or a caller stopped it).
        self._status: Status | None = None
        self._message = ""
        self._nonfinite: np.ndarray | None = None
        self._retries = 0
        # The NLP whose failure the retries try to get past: (sigma, IPOPT status),
        # and the sigmas retried since (the message reports where it failed, not
        # where the retries ended).
        self._failed_at: tuple[float, str] | None = None
        self._retried: list[float] = []
        self._max_retries = opts.max_retries if max_retries is None else max_retries
        check_int("max_retries", self._max_retries, 0)
        if opts.verbose:
            solver._print_header()
        self._limit = opts.time_limit if time_limit is None else min(opts.time_limit, time_limit)
        # What the user set, not the remainder of it that this solve had.
        self._named = self._limit if run_limit is None else run_limit
        self._reported = False

    @property
    def nlp_stats(self) -> tuple[NlpSolveStats, ...]:
        """The NLPs solved so far."""
        return tuple(self._stats)

    def __iter__(self) -> Iterator[Relaxation]:
        opts = self._options
        overdetermined = self._solver._overdetermined(self._lbx, self._ubx)
        if overdetermined:
            self._status, self._message = Status.FAILED, overdetermined
            return
        for _ in range(opts.max_homotopy_iter):
            if self._limit - (time.perf_counter() - self._t_start) <= 0:
                self._status = Status.TIME_LIMIT
                self._message = f"time limit of {self._named:.3g} s reached"
                return
            step, outcome = self._next_nlp()
            if step.solved:
                yield self._accepted(step, outcome)
                if self._status is not None:
                    return
                self._sigma *= self._kappa
                continue
            go_on = self._failed(step, outcome)
            yield step
            if not go_on:
                return
        # Earlier NLPs may have failed and been retried: the count ended it.
        self._status = Status.NOT_CONVERGED
        self._message = (
            f"{opts.max_homotopy_iter} NLPs solved, complementarity residual "
            f"{self._residual:.2e} > {opts.comp_tol:.1e}"
        )

    def _next_nlp(self) -> tuple[Relaxation, _NlpOutcome]:
        """Solve the NLP at the current ``sigma``; its `Relaxation` (no state yet)."""
        mpcc = self._mpcc
        out = self._solver._solve_nlp(
            self._warm,
            self._t_start + self._limit,
            x0=np.concatenate([self._w, self._extra]),
            p=np.concatenate([self._p, [self._sigma]]),
            lbx=self._lbx,
            ubx=self._ubx,
            lam_x0=self._lam_x,
            lam_g0=self._lam_g,
        )
        ok = ipopt_stats.succeeded(out.status)
        w_new = out.x[: mpcc.n_w]
        res_new = mpcc.complementarity_residual(w_new, self._p)
        stats = NlpSolveStats(
            sigma=self._sigma,
            comp_residual=res_new,
            iterations=out.iterations,
            cpu_time=out.wall_time,
            status=out.status,
            success=ok,
            function_time=out.function_time,
        )
        self._stats.append(stats)
        if self._options.verbose:
            self._solver._print_row(len(self._stats), stats)
        return Relaxation(self._sigma, w_new, res_new, stats, ok), out

    def _accepted(self, step: Relaxation, out: _NlpOutcome) -> Relaxation:
        """Take a solved NLP as the run's point; the step with its state."""
        opts = self._options
        self._w, self._residual = step.w, step.comp_residual
        self._extra = out.x[self._mpcc.n_w :]
        self._last_ok_sigma = step.sigma
        self._failed_at, self._retried = None, []
        state = HomotopyState(self._w.copy(), self._extra.copy(), out.lam_x, out.lam_g, step.sigma)
        self._last_solved = state
        if opts.warm_start_duals:
            self._lam_x, self._lam_g, self._warm = out.lam_x, out.lam_g, True
        converged = self._residual <= opts.comp_tol
        if converged:
            self._status = Status.SOLVED
            self._message = f"complementarity residual {self._residual:.2e} <= {opts.comp_tol:.1e}"
        return replace(step, w=self._w.copy(), converged=converged, state=state)

    def _failed(self, step: Relaxation, out: _NlpOutcome) -> bool:
        """Handle a failed NLP: whether the homotopy retries (else it ends)."""
        sigma, ipopt_status = step.sigma, step.status
        if out.nonfinite is not None or ipopt_status == _INVALID:
            # The functions are undefined where the iterates go: a retry (another
            # sigma, another start) evaluates them there again.
            point = out.nonfinite if out.nonfinite is not None else out.x
            self._nonfinite = np.array(point[: self._mpcc.n_w], dtype=float)
            self._status = Status.FAILED
            self._message = f"an NLP function was not finite (NaN or Inf) at sigma = {sigma:.3g}"
            self._keep_if_first(step)
            return False
        timed_out = "CpuTime" in ipopt_status or ipopt_status == STOPPED
        status = Status.TIME_LIMIT if timed_out else Status.FAILED
        if ipopt_status == STOPPED:
            self._message = (
                f"time limit of {self._named:.3g} s reached in the NLP at sigma = {sigma:.3g}"
            )
        else:
            if self._failed_at is None:
                self._failed_at = (sigma, ipopt_status)
            else:
                self._retried.append(sigma)
            self._message = _failure_message(
                self._failed_at, self._retried, ipopt_status, self._last_ok_sigma
            )
        if status is Status.FAILED and self._retries < self._max_retries:
            self._retry()
            return True
        self._status = status
        self._keep_if_first(step)
        return False

    def _retry(self) -> None:
        self._retries += 1
        if self._last_ok_sigma is not None:
            # Too long a step in sigma: go back and take a shorter one,
            # from the last solution but with fresh multipliers.
            self._kappa = math.sqrt(self._kappa)
            self._sigma = self._last_ok_sigma * self._kappa
        else:
            # The first NLP failed (IPOPT ran out of iterations or found
            # the relaxation locally infeasible from w0): relax more. The
            # start w is still w0; the multipliers start afresh.
            self._sigma /= self._kappa
        self._lam_x, self._lam_g = np.zeros_like(self._lam_x), np.zeros_like(self._lam_g)
        self._warm = False

    def _keep_if_first(self, step: Relaxation) -> None:
        # Without a solved NLP the failed one's point is the run's.
        if self._last_ok_sigma is None:
            self._w, self._residual = step.w, step.comp_residual

    def result(self) -> MpccResult:
        """The outcome so far: the homotopy's end, or where its caller stopped it."""
        status, message = self._status, self._message
        if status is None:
            status = Status.NOT_CONVERGED
            message = (
                f"stopped after {len(self._stats)} NLPs, complementarity residual "
                f"{self._residual:.2e} > {self._options.comp_tol:.1e}"
            )
        return self._outcome(self._w, self._residual, status, message, finished=False)

    def finish(self, w: np.ndarray, message: str = "finished by a branch solve") -> MpccResult:
        """The outcome with the caller's exactly complementary point ``w`` (a branch
        solve's, say) in place of the homotopy's: status ``"solved"``, ``finished``."""
        w = np.asarray(w, dtype=float)
        residual = self._mpcc.complementarity_residual(w, self._p)
        return self._outcome(w, residual, Status.SOLVED, message, finished=True)

    def _outcome(
        self, w: np.ndarray, residual: float, status: Status, message: str, *, finished: bool
    ) -> MpccResult:
        if self._options.verbose and not self._reported:
            print(f"  -> {status}: {message}", file=sys.stderr, flush=True)
            self._reported = True
        return MpccResult(
            w=w,
            # The MPCC's objective: the relaxed NLP's adds the penalty of the
            # l1 and elastic relaxations.
            f=self._mpcc.objective_value(w, self._p),
            comp_residual=residual,
            status=status,
            message=message,
            lam_x=self._lam_x,
            lam_g=self._lam_g,
            nlp_stats=tuple(self._stats),
            cpu_time=time.perf_counter() - self._t_start,
            finished=finished,
            last_solved=self._last_solved,
            nonfinite=self._nonfinite,
        )


def homotopy_phase(nlp_stats: tuple[NlpSolveStats, ...]) -> PhaseStats:
    """The `PhaseStats` of a homotopy's NLPs (time: those that measured it)."""
    return PhaseStats(
        "homotopy",
        nlps=len(nlp_stats),
        ipopt_iterations=sum(s.iterations for s in nlp_stats),
        time=sum(s.cpu_time for s in nlp_stats if math.isfinite(s.cpu_time)),
    )


def _failure_message(
    failed_at: tuple[float, str], retried: list[float], last_status: str, last_ok: float | None
) -> str:
    """Where a homotopy's NLP failed (its sigma and IPOPT status), and the retries."""
    sigma, status = failed_at
    where = "the first NLP" if last_ok is None else f"after the NLP at sigma = {last_ok:.3g}"
    message = f"IPOPT returned {status} at sigma = {sigma:.3g} ({where})"
    if retried:
        how = "more relaxed" if last_ok is None else "shorter steps"
        message += (
            f"; {len(retried)} {'retry' if len(retried) == 1 else 'retries'} ({how}: sigma = "
            f"{', '.join(f'{s:.3g}' for s in retried)}) failed too, the last with {last_status}"
        )
    return message
