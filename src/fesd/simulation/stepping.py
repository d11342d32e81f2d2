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
from fesd.simulation.step_problem import LastElement, StepProblem, StepReadout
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

    def advance(self, problem: StepProblem, w: np.ndarray, out: StepReadout, p: np.ndarray) -> None:
        """Start the next step at the end of the solved step (or part of one) ``w``."""
        self.x = out.x[-1]
        self.before = out.last
        self.t_now += float(out.h.sum())
        self.alg = problem.reformulation.next_stage_guess(
            self.x, np.asarray(problem.model.with_time(p, self.t_now)), problem.last_stage(w)
        )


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
    try:
        for k in range(n_steps):
            if time.perf_counter() - t_start > opts.total_time_limit:
                limit = opts.total_time_limit
                status, message = Status.TIME_LIMIT, f"time limit of {limit} s reached at step {k}"
                break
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
    return None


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
    """The elements solved so far, in arrays that grow by doubling.

    Per element: its length, its end state, its stage states and what a
    result reports per stage (`REPORTED`). A step's readout is copied in
    and dropped, so a run holds no object per step but its `StepStats`:
    memory per step is the numbers themselves (see
    benchmarks/memory_per_step.py).
    """

    def __init__(self, problem: StepProblem, x0: np.ndarray, n_steps: int) -> None:
        n_s = problem.options.tableau.n_stages
        widths = problem.stage_widths
        # Per element, the trailing shape of every array.
        self._shapes: dict[str, tuple[int, ...]] = {
            "x": (problem.model.n_x,),
            "h": (),
            "x_stages": (n_s, problem.model.n_x),
            "theta": (n_s, widths["theta"]),
            "lam": (n_s, widths["lam"]),
            "mu": (n_s, widths["mu"]),
        }
        # Room for every element of an unsplit run (split steps add elements);
        # "x" holds the initial state first, one row more.
        self._capacity = n_steps * problem.options.n_elements
        self._arrays = {
            name: np.empty((self._capacity + (name == "x"), *shape))
            for name, shape in self._shapes.items()
        }
        self._arrays["x"][0] = x0
        self.n_elements = 0
        #: Steps (or parts of split steps) added.
        self.n_pieces = 0

    def add(self, out: StepReadout) -> None:
        """Append the elements of one solved step (a `StepProblem.readout`)."""
        n_fe = int(out.h.size)
        lo, hi = self.n_elements, self.n_elements + n_fe
        if hi > self._capacity:
            self._grow(max(hi, 2 * self._capacity))
        for name, shape in self._shapes.items():
            rows = slice(lo + 1, hi + 1) if name == "x" else slice(lo, hi)
            value = out.x[1:] if name == "x" else getattr(out, name)
            self._arrays[name][rows] = np.reshape(value, (n_fe, *shape))
        self.n_elements, self.n_pieces = hi, self.n_pieces + 1

    def _grow(self, capacity: int) -> None:
        for name, arr in self._arrays.items():
            extra = name == "x"
            bigger = np.empty((capacity + extra, *arr.shape[1:]))
            bigger[: self.n_elements + extra] = arr[: self.n_elements + extra]
            self._arrays[name] = bigger
        self._capacity = capacity

    def arrays(self) -> dict[str, np.ndarray]:
        """The elements stored: ``x`` of shape (n_el + 1, n_x) from the initial state on,
        the others with one row per element (copies where the buffers have room left)."""
        n = self.n_elements
        if n == self._capacity:
            return dict(self._arrays)
        return {name: arr[: n + (name == "x")].copy() for name, arr in self._arrays.items()}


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
