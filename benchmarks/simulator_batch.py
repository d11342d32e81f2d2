"""Build once, run many: `fesd.Simulator` against `fesd.simulate`, serial and in parallel.

Simulates the spiral of fesd-method.md §8 (Radau IIA n_s = 3, 2 elements per step, 30
steps, T = pi/2) from ``--runs`` initial states on a ring of radii 0.25 ... 0.6 (each
crosses the unit circle at its own time, t = -ln r), and reports:

* ``simulate`` per call: build and run, what every call cost before `Simulator`;
* the `Simulator`'s one build, and the per-run time (``SimResult.solve_time``, build
  excluded) of its first run and the median of its later runs;
* runs per second of: ``simulate`` in a loop; ``Simulator.run_batch`` serially; on a
  local process pool of ``--workers`` processes, once including the pool start and the
  workers' builds (a new pool) and once more on the same pool (workers built);
  optionally on a Dask cluster (``--scheduler ADDRESS``, one batch to build, one timed);
* the cost of progress reports: a long run (``--progress-steps``) with ``progress``
  off and with a `fesd.ProgressPrinter` (to a discarded stream), best of ``--repeats``,
  and the time of one report alone against the time of one step.

Every batch result is checked to be bitwise identical to the serial one (x, t, switch
times). Wall times are best of ``--repeats``. The machine's other load shows in the
numbers: compare ratios, not absolute times, across machines.

Examples
--------
    python benchmarks/simulator_batch.py [--runs 60] [--workers 2] [--repeats 3]
        [--scheduler tcp://127.0.0.1:8786] [--json out.json]
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import fesd
from fesd.systems import spiral

sys.path.insert(0, str(Path(__file__).resolve().parent))
from runner_common import best_of  # noqa: E402  (stdlib/numpy/casadi only)

SETTINGS = {"scheme": "radau_iia", "n_stages": 3, "n_elements": 2}
N_STEPS = 30


def initial_states(n: int) -> np.ndarray:
    """``n`` states with radii 0.25 ... 0.6 at angles spread over the circle."""
    radius = np.linspace(0.25, 0.6, n)
    angle = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def best_wall(fn, repeats: int):
    """(best wall seconds, last return value) of ``repeats`` calls."""
    return best_of(fn, repeats, time.perf_counter)


def identical(a: list[fesd.SimResult], b: list[fesd.SimResult]) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(x.x, y.x)
        and np.array_equal(x.t, y.t)
        and np.array_equal(x.switch_times, y.switch_times)
        for x, y in zip(a, b, strict=True)
    )


def measure(args: argparse.Namespace) -> dict:
    bench = spiral()
    model, t_final = bench.model, bench.t_final
    x0s = initial_states(args.runs)
    out: dict = {
        "runs": args.runs,
        "workers": args.workers,
        "cpus": os.cpu_count(),
        "load_before": os.getloadavg()[0],  # other processes compete for the cores
    }

    # simulate(): build and run in every call.
    n_loop = min(args.runs, args.simulate_calls)
    wall, loop = best_wall(
        lambda: [fesd.simulate(model, x0, t_final, N_STEPS, **SETTINGS) for x0 in x0s[:n_loop]],
        args.repeats,
    )
    out["simulate_per_call"] = wall / n_loop
    out["simulate_build"] = statistics.median(r.build_time for r in loop)
    out["simulate_solve"] = statistics.median(r.solve_time for r in loop)

    # Simulator: one build, then runs.
    start = time.perf_counter()
    sim = fesd.Simulator(model, t_final, N_STEPS, **SETTINGS)
    out["simulator_build"] = time.perf_counter() - start
    runs = [sim.run(x0) for x0 in x0s]
    assert all(r.success for r in runs), [r.message for r in runs if not r.success]
    assert identical(runs[:n_loop], loop), "Simulator.run differs from simulate"
    out["first_run"] = runs[0].solve_time
    out["later_runs"] = statistics.median(r.solve_time for r in runs[1:])

    wall, serial = best_wall(lambda: sim.run_batch(x0s), args.repeats)
    out["serial_wall"] = wall
    assert identical(serial, runs)

    def new_pool():
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            return sim.run_batch(x0s, executor=pool)

    wall, pooled = best_wall(new_pool, args.repeats)
    out["pool_cold_wall"] = wall
    out["pool_identical"] = identical(pooled, serial)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        sim.run_batch(x0s[: args.workers * 2], executor=pool)  # start and build each worker
        wall, pooled = best_wall(lambda: sim.run_batch(x0s, executor=pool), args.repeats)
    out["pool_warm_wall"] = wall
    out["pool_identical"] = out["pool_identical"] and identical(pooled, serial)

    if args.scheduler:
        import distributed

        with distributed.Client(args.scheduler, timeout="20s") as client:
            out["dask_workers"] = len(client.scheduler_info()["workers"])
            sim.run_batch(x0s, executor=client)  # every worker builds once
            wall, dasked = best_wall(lambda: sim.run_batch(x0s, executor=client), args.repeats)
        out["dask_wall"] = wall
        out["dask_identical"] = identical(dasked, serial)

    # Progress reports on a long run: off, and a printer (throttled, to a discarded stream).
    long = fesd.Simulator(model, t_final, args.progress_steps, **SETTINGS)
    quiet, loud = math.inf, math.inf
    for _ in range(args.repeats):  # alternated, so that load changes hit both alike
        quiet = min(quiet, long.run(bench.x0).solve_time)
        printer = fesd.ProgressPrinter(io.StringIO(), interval=1.0, delay=1.0)
        loud = min(loud, long.run(bench.x0, progress=printer).solve_time)
    out["progress_steps"] = args.progress_steps
    out["progress_off"] = quiet
    out["progress_on"] = loud
    # What a report itself costs (a Progress and a throttled printer call), without the
    # noise of two whole runs: the same calls as in the stepping loop, timed alone.
    printer = fesd.ProgressPrinter(io.StringIO(), interval=1.0, delay=1.0)
    n_calls = 100_000
    start = time.perf_counter()
    for k in range(n_calls):
        printer(fesd.Progress("simulate", "step", k + 1, n_calls, 0.5, 0.25))
    out["report_cost"] = (time.perf_counter() - start) / n_calls
    out["step_time"] = quiet / args.progress_steps
    out["load_after"] = os.getloadavg()[0]
    return out


def report(m: dict) -> str:
    n = m["runs"]
    rps = {
        "simulate() per call": 1.0 / m["simulate_per_call"],
        "Simulator.run_batch, serial": n / m["serial_wall"],
        f"process pool ({m['workers']}), new pool": n / m["pool_cold_wall"],
        f"process pool ({m['workers']}), started": n / m["pool_warm_wall"],
    }
    if "dask_wall" in m:
        rps[f"Dask cluster ({m['dask_workers']} workers)"] = n / m["dask_wall"]
    base = rps["Simulator.run_batch, serial"]
    lines = [
        f"spiral, radau_iia n_s = 3, 2 elements, {N_STEPS} steps; {n} initial states; "
        f"{m['cpus']} CPUs, load average {m['load_before']:.1f} before, "
        f"{m['load_after']:.1f} after",
        "",
        f"{'per run':<34}{'ms':>9}",
        f"{'simulate(): build':<34}{1e3 * m['simulate_build']:>9.1f}",
        f"{'simulate(): run':<34}{1e3 * m['simulate_solve']:>9.1f}",
        f"{'simulate(): whole call':<34}{1e3 * m['simulate_per_call']:>9.1f}",
        f"{'Simulator: build (once)':<34}{1e3 * m['simulator_build']:>9.1f}",
        f"{'Simulator: first run':<34}{1e3 * m['first_run']:>9.1f}",
        f"{'Simulator: later runs (median)':<34}{1e3 * m['later_runs']:>9.1f}",
        "",
        f"{'throughput':<34}{'runs/s':>9}{'vs serial':>11}",
    ]
    for name, value in rps.items():
        lines.append(f"{name:<34}{value:>9.1f}{value / base:>10.2f}x")
    lines += [
        "",
        f"simulate() call / Simulator later run: {m['simulate_per_call'] / m['later_runs']:.1f}x",
        f"batch results bitwise identical to serial: process pool "
        f"{'yes' if m['pool_identical'] else 'NO'}"
        + (f", Dask {'yes' if m['dask_identical'] else 'NO'}" if "dask_wall" in m else ""),
        f"progress reports, {m['progress_steps']} steps: off {m['progress_off']:.3f} s, "
        f"printer {m['progress_on']:.3f} s ({m['progress_on'] / m['progress_off'] - 1:+.1%}); "
        f"one report {1e6 * m['report_cost']:.2f} us = "
        f"{m['report_cost'] / m['step_time']:.2%} of a step",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=60, help="initial states (default 60)")
    parser.add_argument("--workers", type=int, default=2, help="pool processes (default 2)")
    parser.add_argument("--repeats", type=int, default=3, help="best of R walls (default 3)")
    parser.add_argument(
        "--simulate-calls",
        type=int,
        default=20,
        help="simulate() calls timed for its per-call cost (default 20)",
    )
    parser.add_argument(
        "--progress-steps", type=int, default=3000, help="steps of the progress run (3000)"
    )
    parser.add_argument("--scheduler", metavar="ADDRESS", help="also run on this Dask cluster")
    parser.add_argument("--json", metavar="FILE", help="write the numbers as JSON")
    args = parser.parse_args(argv)
    for name in ("runs", "workers", "repeats", "simulate_calls", "progress_steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')}: expected an integer >= 1")
    m = measure(args)
    print(report(m))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(m, fh, indent=1)
    return 0 if m["pool_identical"] and m.get("dask_identical", True) else 1


if __name__ == "__main__":
    sys.exit(main())
