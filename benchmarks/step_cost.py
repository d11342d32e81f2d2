"""What a simulation step costs: the one-call (compiled) step solve against the Python Newton.

For the spiral (Radau IIA n_s = 3, 2 elements, 30 steps over pi/2, one switch), in one
process and interleaved, so that both step solvers see the same machine load:

* ``run ms``: a `fesd.Simulator` run of the 30 steps from a new start, the median over
  starts ``(r0, 0)``, ``r0`` in ``[0.25, 0.45]`` (every start switches at its own time:
  the switching step is part of it);
* ``step ms``: the median CPU time of a step that keeps its active set
  (``StepStats.cpu_time`` of the ``"predicted"`` steps), and ``ms/step`` of a run
  without a switch (from ``(0.2, 0)``, 300 steps over pi/2: stepping only);
* ``call us``: the compiled call of a fused predicted step alone (`FusedStep`: the guess,
  the parameters, the Newton solve, the readout and the next step's start in one call),
  and what the stepping loop adds around it (``ms/step`` less the call);
* ``build ms``: building a `fesd.Simulator` of a fresh model (nothing shared), and of the
  same model again (shared step problem);
* the largest difference of the trajectories of the two step solvers.

Also the relay systems and the sliding systems of `fesd.systems`: their build times.
Times are CPU times (``time.process_time``) unless marked wall.

Usage::

    python benchmarks/step_cost.py [--repeats 3] [--starts 9] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import fesd
from fesd.systems import SYSTEMS, spiral

SPIRAL = {"scheme": "radau_iia", "n_stages": 3, "n_elements": 2}
SOLVERS = ("compiled", "python")


def _cpu(fn):
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


def build_times(repeats: int) -> dict:
    """Build CPU ms per built-in system: a fresh model each time, and the same again."""
    out = {}
    for name, factory in SYSTEMS.items():
        fresh, again = [], []
        for _ in range(repeats):
            bench = factory()
            fresh.append(_cpu(lambda b=bench: fesd.Simulator(b.model, b.t_final, 10))[0])
            again.append(_cpu(lambda b=bench: fesd.Simulator(b.model, b.t_final, 10))[0])
        out[name] = {"fresh_ms": 1e3 * min(fresh), "same_model_ms": 1e3 * min(again)}
    return out


def spiral_costs(repeats: int, n_starts: int) -> dict:
    bench = spiral()
    sims = {
        s: fesd.Simulator(bench.model, bench.t_final, 30, step_solver=s, **SPIRAL) for s in SOLVERS
    }
    long_sims = {
        s: fesd.Simulator(bench.model, bench.t_final, 300, step_solver=s, **SPIRAL) for s in SOLVERS
    }
    starts = [np.array([r0, 0.0]) for r0 in np.linspace(0.25, 0.45, n_starts)]
    # First runs: compile (or load) the one-call solves of every branch met.
    for s in SOLVERS:
        for x0 in starts:
            sims[s].run(x0)
        long_sims[s].run([0.2, 0.0])
    runs = {s: [] for s in SOLVERS}
    steps = {s: [] for s in SOLVERS}
    quiet = {s: [] for s in SOLVERS}
    results = {s: [] for s in SOLVERS}
    for _ in range(repeats):
        for i, x0 in enumerate(starts):
            for s in SOLVERS:
                cpu, res = _cpu(lambda s=s, x0=x0: sims[s].run(x0))
                runs[s].append((i, cpu))
                steps[s].extend(st.cpu_time for st in res.step_stats if st.method == "predicted")
                results[s].append(res)
        for s in SOLVERS:
            cpu, res = _cpu(lambda s=s: long_sims[s].run([0.2, 0.0]))
            assert res.switch_times.size == 0, "the quiet start should not switch"
            quiet[s].append(cpu / 300)
    out = {}
    fused = [c for c in long_sims["compiled"].problem._fused_calls.values() if c is not None]
    if fused:
        call = fused[0].call
        n_calls = 2000
        out["fused_call_us"] = 1e6 * min(
            _cpu(lambda: [call.evaluate() for _ in range(n_calls)])[0] / n_calls
            for _ in range(max(repeats, 3))
        )
    for s in SOLVERS:
        # Per start the best repeat, then the median over the starts.
        best = [min(c for j, c in runs[s] if j == i) for i in range(len(starts))]
        out[s] = {
            "run_ms_median": 1e3 * float(np.median(best)),
            "run_ms_per_start": [1e3 * b for b in best],
            "predicted_step_ms_median_wall": 1e3 * float(np.median(steps[s])),
            "quiet_ms_per_step": 1e3 * min(quiet[s]),
            "status": sims[s].problem.step_solver_status,
        }
    a, b = results["compiled"], results["python"]
    out["max_difference"] = max(
        float(np.max(np.abs(getattr(x, f) - getattr(y, f))))
        for x, y in zip(a, b, strict=True)
        for f in ("t", "x", "theta", "lam", "mu")
    )
    out["switch_time_difference"] = max(
        float(np.max(np.abs(x.switch_times - y.switch_times), initial=0.0))
        for x, y in zip(a, b, strict=True)
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--starts", type=int, default=9)
    parser.add_argument("--json", help="write the numbers to this file")
    args = parser.parse_args()
    costs = spiral_costs(args.repeats, args.starts)
    print("spiral, radau_iia n_s=3, 2 elements, 30 steps (CPU times, same process, interleaved)")
    print(f"{'step solver':12} {'run ms':>8} {'step ms':>9} {'ms/step':>9}  status")
    for s in SOLVERS:
        c = costs[s]
        print(
            f"{s:12} {c['run_ms_median']:8.2f} {c['predicted_step_ms_median_wall']:9.4f} "
            f"{c['quiet_ms_per_step']:9.4f}  {c['status']}"
        )
    py, co = costs["python"], costs["compiled"]
    print(
        f"python/compiled: run {py['run_ms_median'] / co['run_ms_median']:.1f}x, "
        f"step {py['predicted_step_ms_median_wall'] / co['predicted_step_ms_median_wall']:.1f}x, "
        f"quiet ms/step {py['quiet_ms_per_step'] / co['quiet_ms_per_step']:.1f}x; "
        f"largest trajectory difference {costs['max_difference']:.1e}, "
        f"switch times {costs['switch_time_difference']:.1e}"
    )
    if "fused_call_us" in costs:
        call_us = costs["fused_call_us"]
        around = 1e3 * co["quiet_ms_per_step"] - call_us
        print(
            f"fused predicted step: the compiled call {call_us:.1f} us, around it {around:.1f} us"
        )
    builds = build_times(args.repeats)
    print("build ms (CPU): fresh model / same model again")
    for name, b in builds.items():
        print(f"  {name:13} {b['fresh_ms']:7.1f} {b['same_model_ms']:7.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"spiral": costs, "build": builds}, fh, indent=2)


if __name__ == "__main__":
    main()
