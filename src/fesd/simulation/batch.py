"""Batch runs of a `Simulator` on executors: its spec pickled, built once per worker thread."""

from __future__ import annotations

import pickle
import threading
import time
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from fesd.progress import Progress
from fesd.results import SimResult
from fesd.simulation.step_problem import StepProblem, StepSpec
from fesd.simulation.stepping import run_steps

#: A run's checked inputs: ``x0``, ``u`` of shape (n_steps, n_u), ``p``.
Job = tuple[np.ndarray, np.ndarray, np.ndarray]

#: CasADi's pickle contexts are process-wide: one (un)pickling at a time.
_PICKLE_LOCK = threading.Lock()
#: Per worker thread: (key, step problem, build time) of the last batch task it ran.
_WORKER = threading.local()


def pickled(spec: StepSpec) -> bytes:
    """``spec`` pickled (SX needs CasADi's pickle context)."""
    with _PICKLE_LOCK, ca.global_pickle_context():
        return pickle.dumps(spec)


def unpickled(data: bytes) -> StepSpec:
    """The `StepSpec` of `pickled`."""
    with _PICKLE_LOCK, ca.global_unpickle_context():
        return pickle.loads(data)


def run_jobs(data: bytes, jobs: Sequence[Job]) -> list[SimResult]:
    """A batch task on a worker: build (once per thread and spec), then run."""
    import hashlib  # here: a worker's import, not every user's

    key = hashlib.sha256(data).digest()
    cached = getattr(_WORKER, "built", None)
    if cached is None or cached[0] != key:
        cached = (key, *unpickled(data).build())
        _WORKER.built = cached
    _, problem, build_time = cached
    return [run_steps(problem, x0, u, p, build_time, None) for x0, u, p in jobs]


def run_here(
    problem: StepProblem,
    build_time: float,
    jobs: Sequence[Job],
    report: Callable[[Progress], object] | None,
) -> list[SimResult]:
    """The runs one after the other in this process."""
    t_start = time.perf_counter()
    results: list[SimResult] = []
    for x0, u, p in jobs:
        results.append(run_steps(problem, x0, u, p, build_time, None))
        report_batch(report, len(results), len(jobs), t_start, False)
    report_batch(report, len(results), len(jobs), t_start, True)
    return results


def submit(
    executor,
    data: bytes,
    chunks: Sequence[Sequence[Job]],
    n_runs: int,
    report: Callable[[Progress], object] | None,
) -> list[SimResult]:
    """The chunks as tasks of ``executor``; results in order (all cancelled on an error)."""
    t_start = time.perf_counter()
    futures = [executor.submit(run_jobs, data, chunk) for chunk in chunks]
    results: list[SimResult] = []
    try:
        for fut in futures:
            results.extend(fut.result())
            report_batch(report, len(results), n_runs, t_start, False)
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    report_batch(report, len(results), n_runs, t_start, True)
    return results


def report_batch(
    report: Callable[[Progress], object] | None,
    done: int,
    total: int,
    t_start: float,
    finished: bool,
) -> None:
    if report is not None:
        elapsed = time.perf_counter() - t_start
        report(Progress("batch", "run", done, total, elapsed, finished=finished))
