"""The stepping loop: each step predicted or solved by the homotopy, split where it fails."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from fesd.progress import Progress
from fesd.results import (
    Sensitivities,
    SimResult,
    StageStates,
    StepStats,
    element_times,
    failure_hint,
    grid_of,
)
from fesd.simulation.sensitivity import StepChain
from fesd.simulation.step_problem import (
    BEFORE,
    FusedStep,
    LastElement,
    StepProblem,
    StepReadout,
)
from fesd.simulation.strategy import solve_step as _solve_step
from fesd.status import Interrupted, Status


@dataclass
class _Run:
    """Where a run is: the state, time and stage guess the next step starts from,
    what the previous step's last element says, and what the run has collected."""

    x: np.ndarray
    trajectory: _Trajectory
    chain: StepChain | None
    alg: dict[str, np.ndarray] | None = None
    before: LastElement | None = None
    t_now: float = 0.0
    stats: list[StepStats] = field(default_factory=list)
    #: Steps that were split into shorter ones.
    n_split: int = 0
    #: The blocks of the last stage of the step just done (None before the first).
    last: dict[str, np.ndarray] | None = None
    #: The fused predicted step the next step tries first (None: none), and whether
    #: its `FusedStep.state` holds where the run is (then ``x``, ``alg``,
    #: ``before`` and ``last`` are not kept up to date: `sync` sets them).
    fused: FusedStep | None = None
    in_fused: bool = False

    def advance(self, problem: StepProblem, w: np.ndarray, out: StepReadout, p: np.ndarray) -> None:
        """Start the next step at the end of the solved step (or part of one) ``w``."""
        self.x = out.x[-1]
        self.before = out.last
        self.t_now += float(out.h.sum())
        self.last = problem.last_stage(w)
        self.alg = problem.reformulation.next_stage_guess(
            self.x, np.asarray(problem.model.with_time(p, self.t_now)), self.last
        )

    def enter_fused(self, problem: StepProblem) -> None:
        """Let the next step start in `fused` (its state from where the run is)."""
        fused = self.fused
        assert fused is not None and self.last is not None and self.before is not None
        parts = {"x0": self.x}
        parts.update({f"last.{n}": v for n, v in self.last.items()})
        parts.update({f"start.{n}": getattr(self.before, n) for n in BEFORE})
        for name, sl in fused.state_slices.items():
            fused.state[sl] = parts[name]
        self.in_fused = True

    def sync(self, problem: StepProblem, p: np.ndarray) -> None:
        """Where the run is, from the state of the fused step (after fused steps)."""
        if not self.in_fused:
            return
        fused = self.fused
        assert fused is not None
        state = {name: fused.state[sl].copy() for name, sl in fused.state_slices.items()}
        self.x = state["x0"]
        self.before = LastElement(*(state[f"start.{n}"] for n in BEFORE))
        self.last = {n[5:]: v for n, v in state.items() if n.startswith("last.")}
        self.alg = problem.reformulation.next_stage_guess(
            self.x, np.asarray(problem.model.with_time(p, self.t_now)), self.last
        )
        self.in_fused = False


def run_steps(
    problem: StepProblem,
    x0: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    build_time: float,
    report: Callable[[Progress], object] | None,
    chain: StepChain | None = None,
) -> SimResult:
    opts = problem.simulation
    n_steps = u.shape[0]
    t_start = time.perf_counter()
    run = _Run(x=x0, trajectory=_Trajectory(problem, x0, n_steps), chain=chain)
    status, message = Status.SOLVED, f"{n_steps} steps"
    # Steps done; a Ctrl-C (KeyboardInterrupt) ends the run with these (`Interrupted`).
    done = 0
    # Fused predicted steps (`StepProblem.fused_call`); not with sensitivities,
    # whose chain needs each step's solution.
    fused = (
        _FusedSteps(problem, run, u, p)
        if chain is None and opts.predict_active_set and opts.step_solver != "python"
        else None
    )
    try:
        for k in range(n_steps):
            if time.perf_counter() - t_start > opts.total_time_limit:
                limit = opts.total_time_limit
                status, message = Status.TIME_LIMIT, f"time limit of {limit} s reached at step {k}"
                break
            if fused is not None and run.fused is not None and fused.step(k):
                done = k + 1
                if report is not None:
                    elapsed = time.perf_counter() - t_start
                    report(Progress("simulate", "step", k + 1, n_steps, elapsed, run.t_now))
                continue
            run.sync(problem, p)
            failed = _step(problem, run, k, u, p)
            if failed is not None:
                status, message = failed
                break
            done = k + 1
            if report is not None:
                elapsed = time.perf_counter() - t_start
                report(Progress("simulate", "step", k + 1, n_steps, elapsed, run.t_now))
    except KeyboardInterrupt:
        # Inside a step or in the progress callback: the result is the elements
        # done (a split step's finished halves included), raised with the interrupt;
        # no sensitivities, whose chain may stop mid-step.
        result = _assemble(problem, run, Status.INTERRUPTED, "", build_time, t_start)
        raise Interrupted(
            replace(
                result, message=f"interrupted at step {done} of {n_steps}, t = {result.t[-1]:.6g}"
            )
        ) from None
    if status.success and run.n_split:
        message += f" ({run.n_split} split into shorter steps)"
    if report is not None:
        elapsed = time.perf_counter() - t_start
        note = "" if status.success else f"failed: {message}"
        n_pieces = run.trajectory.n_pieces
        report(Progress("simulate", "step", n_pieces, n_steps, elapsed, run.t_now, note, True))
    sens = None if chain is None else chain.result()
    return _assemble(problem, run, status, message, build_time, t_start, sens)


def _step(
    problem: StepProblem, run: _Run, k: int, u: np.ndarray, p: np.ndarray
) -> tuple[Status, str] | None:
    """Step ``k`` of the run, or its halves where it fails (see
    `SimulationOptions.max_step_splits`); the status and message of a failure, else None."""
    opts = problem.simulation
    todo = [(problem, 0, k == 0 or not np.array_equal(u[k], u[k - 1]))]
    # Time of failed attempts of a split step: counted with the first half.
    lost = 0.0
    while todo:
        step_problem, depth, jump = todo.pop()
        t_now = run.t_now
        undefined = step_problem.finite(run.x, u[k], p, t=t_now)
        if undefined is not None:
            return Status.FAILED, f"step {k} (t = {t_now:.6g}): {undefined}"
        if run.alg is None:
            run.alg = step_problem.reformulation.stage_guess(
                run.x, np.asarray(problem.model.with_time(p, t_now))
            )
        step_t0 = time.perf_counter()
        pvec = step_problem.parameters(run.x, u[k], p, run.before, control_jump=jump, t0=t_now)
        w_guess = step_problem.guess(run.x, run.alg)
        can_split = depth < opts.max_step_splits
        w, step_stat, tried, nonfinite, out = _solve_step(
            step_problem, k, t_now, w_guess, pvec, can_split
        )
        step_stat = replace(step_stat, cpu_time=time.perf_counter() - step_t0 + lost)
        lost = 0.0
        if not step_stat.success:
            # Undefined where the solution goes: shorter steps go there too.
            if can_split and not nonfinite:
                lost = step_stat.cpu_time
                # The second half continues the first: no control jump between them.
                half = step_problem.half()
                todo += [(half, depth + 1, False), (half, depth + 1, jump)]
                run.n_split += depth == 0
                continue
            run.stats.append(step_stat)
            text = f"step {k} (t = {t_now:.6g}): {step_stat.message}"
            text += _failure_hint(step_problem, [w, *tried], pvec, u[k], p)
            if depth:
                text += f" (also as {2**depth} steps of 1/{2**depth} the length)"
            return step_stat.status, text
        run.stats.append(step_stat)
        if out is None:
            out = step_problem.readout(w, pvec)
        run.trajectory.add(out)
        if run.chain is not None:
            # A predicted step held its step sizes at the (equidistant) guess.
            predicted = step_stat.method == "predicted"
            held = step_problem.fixed_when_predicted if predicted else None
            run.chain.add_step(w, pvec, held, step_problem)
        run.advance(step_problem, w, out, p)
        # The next step tries the fused step of the branch this one kept.
        entry = step_stat.method == "predicted" and step_problem is problem and not todo
        run.fused = problem.fused_call(w_guess, pvec) if entry and run.chain is None else None
        if run.fused is not None:
            run.enter_fused(problem)
    return None


class _FusedSteps:
    """Predicted steps of a run by its fused step (`Run.fused`), while they keep their
    branch: one compiled call per step, its output copied into the trajectory."""

    def __init__(self, problem: StepProblem, run: _Run, u: np.ndarray, p: np.ndarray) -> None:
        self.problem, self.run = problem, run
        # Per step, the `FusedStep.step` input (the same layout for every branch),
        # but for the start time (known as the run gets there).
        layout = problem.step_layout()
        columns = _layout_slices(layout)
        self.inputs = np.zeros((u.shape[0], sum(layout.values())))
        self.inputs[:, columns["u"]] = u
        self.inputs[:, columns["p"]] = np.asarray(p, dtype=float)
        # Whether the control jumps at each step's start (as in `_step`; `!=` is
        # true where either is NaN, as `np.array_equal` is false).
        jump = self.inputs[:, columns["start.control_jump"].start]
        jump[:] = 1.0
        jump[1:] = np.any(u[1:] != u[:-1], axis=1)
        self.t0 = columns["t0"].start if problem.model.time_dependent else None

    def step(self, k: int) -> bool:
        """Step ``k`` by the fused step; False (nothing done) where it does not solve it."""
        run = self.run
        fused = run.fused
        assert fused is not None
        step_t0 = time.perf_counter()
        step = fused.step
        step[:] = self.inputs[k]
        if self.t0 is not None:
            step[self.t0] = run.t_now
        if not run.in_fused:
            run.enter_fused(self.problem)
        out = fused.call.evaluate()
        # How the last predicted step was solved (see `SimulationOptions.step_solver`).
        self.problem.step_solver_status = fused.call.status
        if not out[0]:
            return False
        fused.state[:] = out[fused.next_state]
        t_now = run.t_now
        h = out[fused.h]
        # NumPy sums fewer than 8 numbers in order, as `sum` does (the same bits as
        # `advance`, at a tenth of the cost).
        run.t_now = t_now + (sum(h.tolist()) if h.size < 8 else float(h.sum()))
        run.trajectory.add_rows(out[fused.rows])
        run.stats.append(
            StepStats(
                step=k,
                t_start=t_now,
                method="predicted",
                polished=False,
                nlp_solves=0,
                ipopt_iterations=0,
                newton_iterations=int(out[1]),
                comp_residual=float(out[2]),
                cpu_time=time.perf_counter() - step_t0,
                status=Status.SOLVED,
                message="branch solution accepted",
            )
        )
        return True


def _layout_slices(sizes: dict[str, int]) -> dict[str, slice]:
    """Per part of a vector of the parts of these sizes, in order: its slice."""
    ends = np.cumsum([0, *sizes.values()])
    return {n: slice(int(a), int(b)) for n, a, b in zip(sizes, ends[:-1], ends[1:], strict=True)}


def _failure_hint(
    problem: StepProblem, tried: list[np.ndarray], pvec: np.ndarray, u: np.ndarray, p: np.ndarray
) -> str:
    """What a failed step's message adds: a model expression that was not finite at a
    state the solver tried, or a known limitation of the scheme."""
    c = problem.options.tableau.c
    t0 = problem.start_time(pvec)

    def stage_states() -> Iterator[StageStates]:
        # One readout per point tried, as the search reaches it.
        for w in tried:
            out = problem.readout(w, pvec)
            t_stages = element_times(out.h, c, t0)[1].ravel()
            yield StageStates(out.x_stages, t_stages, np.broadcast_to(u, (t_stages.size, len(u))))

    where = "at a stage state the solver tried"
    return failure_hint(problem.finite, p, stage_states(), problem.options, where)


class _Trajectory:
    """The elements solved so far, one row of numbers per element, in a buffer that
    grows by doubling.

    Per element (`TRAJECTORY`, in this order in its row): its length, its end
    state, its stage states and what a result reports per stage (`REPORTED`).
    A step's readout is copied in and dropped, so a run holds no object per
    step but its `StepStats`: memory per step is the numbers themselves (see
    benchmarks/memory_per_step.py). A fused step's output holds its rows as
    they are stored (`FusedStep`): one copy per step.
    """

    def __init__(self, problem: StepProblem, x0: np.ndarray, n_steps: int) -> None:
        #: Per element, the trailing shape of every array (`StepProblem.element_shapes`).
        self._shapes = problem.element_shapes()
        widths = [int(np.prod(shape)) for shape in self._shapes.values()]
        ends = np.cumsum([0, *widths])
        self._columns = {
            name: slice(int(a), int(b))
            for name, a, b in zip(self._shapes, ends[:-1], ends[1:], strict=True)
        }
        # Room for every element of an unsplit run (split steps add elements).
        self._capacity = n_steps * problem.options.n_elements
        self._rows = np.empty((self._capacity, int(ends[-1])))
        self._x0 = np.array(x0, dtype=float)
        self.n_elements = 0
        #: Steps (or parts of split steps) added.
        self.n_pieces = 0

    def add(self, out: StepReadout) -> None:
        """Append the elements of one solved step (a `StepProblem.readout`)."""
        n_fe = int(out.h.size)
        rows = self._room(n_fe)
        for name in self._shapes:
            value = out.x[1:] if name == "x" else getattr(out, name)
            rows[:, self._columns[name]] = np.reshape(value, (n_fe, -1))
        self.n_elements, self.n_pieces = self.n_elements + n_fe, self.n_pieces + 1

    def add_rows(self, rows: np.ndarray) -> None:
        """Append the elements of one fused step: its rows, flat (`FusedStep.rows`)."""
        n_fe = rows.size // self._rows.shape[1]
        self._room(n_fe).reshape(-1)[:] = rows
        self.n_elements, self.n_pieces = self.n_elements + n_fe, self.n_pieces + 1

    def _room(self, n_fe: int) -> np.ndarray:
        """The rows of the next ``n_fe`` elements (a view), the buffer grown if needed."""
        lo, hi = self.n_elements, self.n_elements + n_fe
        if hi > self._capacity:
            self._capacity = max(hi, 2 * self._capacity)
            bigger = np.empty((self._capacity, self._rows.shape[1]))
            bigger[:lo] = self._rows[:lo]
            self._rows = bigger
        return self._rows[lo:hi]

    def arrays(self) -> dict[str, np.ndarray]:
        """The elements stored: ``x`` of shape (n_el + 1, n_x) from the initial state on,
        the others with one row per element (copies)."""
        n = self.n_elements
        out = {
            name: np.ascontiguousarray(self._rows[:n, self._columns[name]]).reshape(n, *shape)
            for name, shape in self._shapes.items()
        }
        out["x"] = np.vstack([self._x0[None, :], out["x"]])
        return out


def _assemble(
    problem: StepProblem,
    run: _Run,
    status: Status,
    message: str,
    build_time: float,
    t_start: float,
    sensitivities: Sensitivities | None = None,
) -> SimResult:
    tab = problem.options.tableau
    arrays = run.trajectory.arrays()
    grid = grid_of(arrays["h"], arrays["theta"], tab.c)
    return SimResult(
        t=grid.t,
        x=arrays["x"],
        h=grid.h,
        t_stages=grid.t_stages,
        x_stages=arrays["x_stages"],
        theta=arrays["theta"],
        lam=arrays["lam"],
        mu=arrays["mu"],
        active=grid.active,
        switch_times=grid.switch_times,
        status=status,
        message=message,
        step_stats=tuple(run.stats),
        build_time=build_time,
        solve_time=time.perf_counter() - t_start,
        sensitivities=sensitivities,
        tableau=tab,
    )
