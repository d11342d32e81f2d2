"""Sliding-mode OCP: FESD against standard time stepping over N, n_s and elements.

Solves the lecture's sliding-mode OCP (`fesd.gallery.ocp_examples.sliding_mode_ocp`) with
``method="fesd"`` and ``method="time_stepping"`` over control intervals ``N``, Radau IIA
stages ``n_s`` and finite elements per interval, and reports for each run:

* status and cost of the discrete OCP solution;
* CPU: ``build_time + solve_time`` of the `OcpResult` (wall seconds); the JSON also has
  ``wall``, `time.perf_counter` around ``Ocp.solve()`` (which builds the NLP on first use);
* the reference terminal error ``max |q(T) - Q_TARGET|``, ``q(T)`` from applying the optimal
  piecewise-constant controls ``result.u`` to `fesd.reference.reference_solution`;
* ``min h / h_nom``: the shortest finite element relative to ``T / (N n_elements)``.

Notes
-----
The discrete problem enforces ``q(T) = Q_TARGET`` on its own grid, so its own terminal state
says nothing about accuracy. The referee shares nothing with either transcription but the
model definition: it integrates the Filippov system with DOP853 (tolerances 1e-13) and exact
event location of crossings, sliding starts and sliding ends. Neither fesd's simulation
(`fesd.simulate`) nor its RK machinery is used, so both methods face the same yardstick.

Examples
--------
    python benchmarks/sliding_mode_sweep.py [--N 6 10 15] [--n-stages 2 3 4] [--n-elements 2]
        [--methods fesd time_stepping] [--scheme radau_iia] [--json out.jsonl] [--markdown]
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from itertools import product
from pathlib import Path

import numpy as np

from fesd.gallery import ocp_examples as ex
from fesd.reference import reference_solution

sys.path.insert(0, str(Path(__file__).resolve().parent))
from runner_common import jsonable  # noqa: E402  (stdlib/numpy/casadi only)

LABELS = {"fesd": "FESD", "time_stepping": "TS"}
#: Reference errors below this are DOP853 (1e-13) and rounding noise: ratios use it as a floor.
NOISE = 1e-12


def run(method: str, N: int, n_stages: int, n_elements: int, scheme: str) -> dict:
    """Solve one OCP and judge its controls with the reference integrator."""
    row = {"N": N, "n_s": n_stages, "n_elements": n_elements, "method": method}
    try:
        ocp = ex.sliding_mode_ocp(
            method=method, n_intervals=N, scheme=scheme, n_stages=n_stages, n_elements=n_elements
        )
        start = time.perf_counter()
        res = ocp.solve()
        wall = time.perf_counter() - start
    except Exception as err:  # a crash inside fesd: record it, keep sweeping
        return {**row, "status": "crashed", "message": repr(err), "error": math.nan}
    row.update(status=res.status, message=res.message, cost=res.cost, error=math.nan)
    row.update(cpu=res.build_time + res.solve_time, wall=wall, build=res.build_time)
    row.update(min_h_rel=float(np.min(res.h)) / (ex.T_FINAL / (N * n_elements)))
    row.update(solve=res.solve_time, u=res.u, switch_times=res.switch_times)
    try:
        ref = reference_solution(ex.sliding_mode_model(), ex.X0, ex.T_FINAL, u=res.u)
        row["error"] = float(np.max(np.abs(ref.x_final[:2] - ex.Q_TARGET)))
    except (RuntimeError, ValueError) as err:
        row["reference_message"] = repr(err)
    return row


def cells(r: dict | None) -> list[str]:
    """Error, cost, CPU and min h / h_nom of one run (``*``: status != success)."""
    if r is None:
        return ["-"] * 4
    if r["status"] == "crashed":
        return ["crashed"] + ["-"] * 3
    flag = "" if r["status"] == "success" else "*"
    err = "ref. failed" if math.isnan(r["error"]) else f"{r['error']:.2e}{flag}"
    return [err, f"{r['cost']:.6f}", f"{r['cpu']:.2f}", f"{r['min_h_rel']:.3f}"]


def table(rows: list[dict], methods: list[str], markdown: bool) -> str:
    """One line per (N, n_s, n_elements), the methods side by side."""
    names = [LABELS.get(m, m) for m in methods]
    head = ["N", "n_s", "n_el"]
    for name in names:
        head += [f"{name} error", f"{name} cost", f"{name} CPU s", f"{name} min h/h_nom"]
    if ratio := len(methods) == 2:
        head.append(f"error {names[1]}/{names[0]}")
    by_key = {(r["N"], r["n_s"], r["n_elements"], r["method"]): r for r in rows}
    body = []
    for key in dict.fromkeys((r["N"], r["n_s"], r["n_elements"]) for r in rows):
        runs = [by_key.get((*key, m)) for m in methods]
        line = [str(k) for k in key] + [c for r in runs for c in cells(r)]
        if ratio:
            errs = [r["error"] if r else math.nan for r in runs]
            bound = ">" if errs[0] < NOISE else ""
            line.append(f"{bound}{errs[1] / max(errs[0], NOISE):.1e}")
        body.append(line)
    if markdown:
        out = [head, ["---:"] * len(head), *body]
        return "\n".join("| " + " | ".join(c) + " |" for c in out)
    widths = [max(len(c[k]) for c in [head, *body]) for k in range(len(head))]
    lines = ["  ".join(x.rjust(w) for x, w in zip(c, widths, strict=True)) for c in [head, *body]]
    return "\n".join([lines[0], "-" * len(lines[0]), *lines[1:]])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, nargs="+", default=[6, 10, 15])
    parser.add_argument("--n-stages", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--n-elements", type=int, nargs="+", default=[2])
    parser.add_argument("--methods", nargs="+", default=["fesd", "time_stepping"])
    parser.add_argument("--scheme", default="radau_iia")
    parser.add_argument("--json", type=Path, help="also write one JSON line per run here")
    parser.add_argument("--markdown", action="store_true", help="print a markdown table")
    args = parser.parse_args()
    rows = []
    for N, n_s, n_el, method in product(args.N, args.n_stages, args.n_elements, args.methods):
        rows.append(r := run(method, N, n_s, n_el, args.scheme))
        msg = f"N={N} n_s={n_s} n_el={n_el} {method}: {r['status']}, error {r['error']:.2e}"
        print(f"[sweep] {msg}", file=sys.stderr, flush=True)
    print("$ " + shlex.join(["python", *sys.argv]) + "\n")
    print(
        f"sliding-mode OCP, {args.scheme}, T = {ex.T_FINAL:g}; error = max |q(T) - Q_TARGET|"
        " with q(T) from fesd.reference.reference_solution(u = result.u)\n"
    )
    print(table(rows, args.methods, args.markdown))
    print(
        "\nTS: time stepping; CPU: build + solve seconds; min h/h_nom: shortest element"
        f" / (T / (N n_el)); >: error below {NOISE:.0e} (noise), ratio to {NOISE:.0e};"
        " *: status != success."
    )
    failed = [r for r in rows if r["status"] != "success" or "reference_message" in r]
    for r in failed:
        where = f"N={r['N']} n_s={r['n_s']} n_el={r['n_elements']} {r['method']}"
        extra = f" (reference: {r['reference_message']})" if "reference_message" in r else ""
        print(f"FAILED {where}: {r['status']}: {r['message']}{extra}")
    if args.json:
        args.json.write_text("".join(json.dumps(jsonable(r), allow_nan=False) + "\n" for r in rows))


if __name__ == "__main__":
    main()
