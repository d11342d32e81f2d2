"""The stepping loop: each step predicted or solved by the homotopy, split where it fails."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from fesd.discretization import LOBATTO_IIIC_LIMITATION
from fesd.progress import Progress
from fesd.results import SimResult, StepStats, active_sets, switch_times_of
from fesd.simulation.sensitivity import StepChain
from fesd.simulation.step_problem import BEFORE, StepProblem
from fesd.simulation.strategy import solve_step as _solve_step
from fesd.status import Interrupted, Status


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
    model = problem.model
    n_steps = u.shape[0]
    t_start = time.perf_counter()
    x = x0
    alg = None
    trajectory = _Trajectory(problem, x0, n_steps)
    stats: list[StepStats] = []
    status, message = Status.SOLVED, f"{n_steps} steps"
    t_now = 0.0
    before = None
    n_split = 0
    # Steps done; a Ctrl-C (KeyboardInterrupt) ends the run with these (`Interrupted`).
    done = 0
    try:
        for k in range(n_steps):
            if time.perf_counter() - t_start > opts.total_time_limit:
                limit = opts.total_time_limit
                status, message = Status.TIME_LIMIT, f"time limit of {limit} s reached at step {k}"
                break
            # The step, or its halves where it fails (see SimulationOptions.max_step_splits).
            todo = [(problem, 0, k == 0 or not np.array_equal(u[k], u[k - 1]))]
            failed = None
            # Time of failed attempts of a split step: counted with the first half.
            lost = 0.0
            while todo:
                step_problem, depth, jump = todo.pop()
                undefined = step_problem.finite(x, u[k], p, t=t_now)
                if undefined is not None:
                    failed = (Status.FAILED, f"step {k} (t = {t_now:.6g}): {undefined}")
                    break
                if alg is None:
                    alg = step_problem.reformulation.stage_guess(x, model.with_time(p, t_now))
                step_t0 = time.perf_counter()
                pvec = step_problem.parameters(x, u[k], p, before, control_jump=jump, t0=t_now)
                w_guess = step_problem.guess(x, alg)
                can_split = depth < opts.max_step_splits
                w, step_stat, tried, nonfinite, out = _solve_step(
                    step_problem, k, t_now, w_guess, pvec, can_split
                )
                step_stat = replace(step_stat, cpu_time=time.perf_counter() - step_t0 + lost)
                lost = 0.0
                if not step_stat.success:
                    # Undefined where the solution goes: shorter steps go there too.
                    if depth < opts.max_step_splits and not nonfinite:
                        lost = step_stat.cpu_time
                        # The second half continues the first: no control jump between them.
                        half = step_problem.half()
                        todo += [(half, depth + 1, False), (half, depth + 1, jump)]
                        n_split += depth == 0
                        continue
                    stats.append(step_stat)
                    text = f"step {k} (t = {t_now:.6g}): {step_stat.message}"
                    text += _failure_hint(step_problem, [w, *tried], pvec, u[k], p)
                    if depth:
                        text += f" (also as {2**depth} steps of 1/{2**depth} the length)"
                    failed = (step_stat.status, text)
                    break
                stats.append(step_stat)
                if out is None:
                    out = step_problem.readout(w, pvec)
                trajectory.add(out)
                if chain is not None:
                    # A predicted step held its step sizes at the (equidistant) guess.
                    predicted = step_stat.method == "predicted"
                    held = step_problem.fixed_when_predicted if predicted else None
                    chain.add_step(w, pvec, held, step_problem)
                x = out["x"][-1]
                before = {name: out[name] for name in BEFORE}
                t_now += float(out["h"].sum())
                alg = step_problem.reformulation.next_stage_guess(
                    x, model.with_time(p, t_now), step_problem.last_stage(w)
                )
            if failed is not None:
                status, message = failed
                break
            done = k + 1
            if report is not None:
                elapsed = time.perf_counter() - t_start
                report(Progress("simulate", "step", k + 1, n_steps, elapsed, t_now))
    except KeyboardInterrupt:
        # Inside a step or in the progress callback: the result is the elements
        # done (a split step's finished halves included), raised with the interrupt;
        # no sensitivities, whose chain may stop mid-step.
        result = _assemble(problem, trajectory, stats, Status.INTERRUPTED, "", build_time, t_start)
        raise Interrupted(
            replace(
                result, message=f"interrupted at step {done} of {n_steps}, t = {result.t[-1]:.6g}"
            )
        ) from None
    if status.success and n_split:
        message += f" ({n_split} split into shorter steps)"
    if report is not None:
        elapsed = time.perf_counter() - t_start
        note = "" if status.success else f"failed: {message}"
        report(
            Progress("simulate", "step", trajectory.n_pieces, n_steps, elapsed, t_now, note, True)
        )
    sens = None if chain is None else chain.result()
    return _assemble(problem, trajectory, stats, status, message, build_time, t_start, sens)


def _failure_hint(
    problem: StepProblem, tried: list[np.ndarray], pvec: np.ndarray, u: np.ndarray, p: np.ndarray
) -> str:
    """What a failed step's message adds: a model expression that was not finite at a
    state the solver tried, or a known limitation of the scheme."""
    tab = problem.options.tableau
    for w in tried:
        out = problem.readout(w, pvec)
        starts = problem.start_time(pvec) + np.concatenate([[0.0], np.cumsum(out["h"])[:-1]])
        t_stages = (starts[:, None] + out["h"][:, None] * np.asarray(tab.c)[None, :]).ravel()
        for x, t in zip(out["x_stages"], t_stages, strict=True):
            undefined = problem.finite(x, u, p, t=t, nan_only=True)
            if undefined is not None:
                return f"; at a stage state the solver tried, {undefined}"
    opts = problem.options
    if opts.fesd and opts.scheme == "lobatto_iiic":
        return f" (possibly a known limitation: {LOBATTO_IIIC_LIMITATION})"
    return ""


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
        # Sizes as the reformulation reports them (a step-form model too large to
        # enumerate its regions reports the weights of the two sides of each surface).
        names = StepProblem.READOUT
        n_th = problem.readout_function.size_out(names.index("theta"))[1]
        n_sub = problem.readout_function.size_out(names.index("mu"))[1]
        # Per element, the trailing shape of every array.
        self._shapes = {
            "x": (problem.model.n_x,),
            "h": (),
            "x_stages": (n_s, problem.model.n_x),
            "theta": (n_s, n_th),
            "lam": (n_s, n_th),
            "mu": (n_s, n_sub),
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

    def add(self, out: dict[str, np.ndarray]) -> None:
        """Append the elements of one solved step (a `StepProblem.readout`)."""
        n_fe = int(out["h"].size)
        lo, hi = self.n_elements, self.n_elements + n_fe
        if hi > self._capacity:
            self._grow(max(hi, 2 * self._capacity))
        for name, shape in self._shapes.items():
            rows = slice(lo + 1, hi + 1) if name == "x" else slice(lo, hi)
            value = out["x"][1:] if name == "x" else out[name]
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
    problem, trajectory, stats, status, message, build_time, t_start, sensitivities=None
) -> SimResult:
    tab = problem.options.tableau
    arrays = trajectory.arrays()
    h, x, xs = arrays["h"], arrays["x"], arrays["x_stages"]
    theta, lam, mu = arrays["theta"], arrays["lam"], arrays["mu"]
    t = np.concatenate([[0.0], np.cumsum(h)])
    t_stages = t[:-1, None] + h[:, None] * np.asarray(tab.c)[None, :]
    sets = active_sets(theta)
    return SimResult(
        t=t,
        x=x,
        h=h,
        t_stages=t_stages,
        x_stages=xs,
        theta=theta,
        lam=lam,
        mu=mu,
        active=sets,
        switch_times=switch_times_of(t, sets),
        status=status,
        message=message,
        step_stats=tuple(stats),
        build_time=build_time,
        solve_time=time.perf_counter() - t_start,
        sensitivities=sensitivities,
    )
