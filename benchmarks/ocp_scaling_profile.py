"""How the cost of an FESD optimal control solve grows with the grid, by IPOPT's own timers.

For each N the sliding-mode OCP of `fesd.gallery.ocp_examples` (Radau IIA, ``--n-stages`` stages,
``--n-elements`` elements per interval) is built and solved once in a fresh process with
IPOPT's ``print_timing_statistics``. The script prints, per N:

* IPOPT iterations per NLP (homotopy NLPs, then branch NLPs);
* the time per IPOPT iteration, split as IPOPT reports it: the KKT systems
  (``PDSystemSolverTotal``: MUMPS factorises inside its solve call, so IPOPT's
  factorisation timer stays at zero), function and derivative evaluations, and the rest;
  beside them the barrier update (``UpdateBarrierParameter``: the adaptive strategy's
  quality-function search, which overlaps the KKT column: it solves KKT systems itself);
* the time outside the NLPs: the build, and the solve's time not inside an IPOPT run
  (NLP constructions, readouts, Python);

then the growth of each from the smallest to the largest N (exponent of a power law
through the two end points).

    python benchmarks/ocp_scaling_profile.py [--sizes 24 96] [--n-stages 2] [--n-elements 3]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys

_CHILD = """
import json, sys, time
from fesd.gallery import ocp_examples
n, n_s, n_fe = map(int, sys.argv[1:4])
ocp = ocp_examples.sliding_mode_ocp(
    n_intervals=n, n_elements=n_fe, scheme="radau_iia", n_stages=n_s
)
t0 = time.perf_counter()
res = ocp.solve(verbose=2, ipopt_options={"print_timing_statistics": "yes"})
wall = time.perf_counter() - t0
print("@@RESULT " + json.dumps({
    "status": str(res.status), "cost": float(res.cost), "build_s": res.build_time,
    "solve_s": res.solve_time, "wall_s": wall,
    "homotopy": [int(s.iterations) for s in res.nlp_stats],
    "branch": [int(s.iterations) for s in res.branch_stats],
}), flush=True)
"""

#: IPOPT timer names (as printed) and the column each is reported under.
_TIMERS = {
    "OverallAlgorithm": "ipopt",
    "PDSystemSolverTotal": "kkt",
    "Function Evaluations": "functions",
    "UpdateBarrierParameter": "barrier update",
}
_LINE = re.compile(r"^\s*([A-Za-z][A-Za-z ]*?)\.+:\s*([\d.]+) \(sys:\s*[\d.]+ wall:\s*([\d.]+)\)")
_ITERS = re.compile(r"^Number of Iterations\.*:\s*(\d+)")


def profile(n: int, n_s: int, n_fe: int) -> dict:
    """One fresh-process build + solve; IPOPT's timers summed over its NLPs."""
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(n), str(n_s), str(n_fe)],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"N = {n}: {proc.stderr[-800:]}")
    out = {key: 0.0 for key in _TIMERS.values()}
    iterations = 0
    result = None
    for line in (proc.stdout + "\n" + proc.stderr).splitlines():
        if line.startswith("@@RESULT "):
            result = json.loads(line[len("@@RESULT ") :])
            continue
        m = _LINE.match(line)
        if m and m.group(1).strip() in _TIMERS:
            out[_TIMERS[m.group(1).strip()]] += float(m.group(3))
        m = _ITERS.match(line)
        if m:
            iterations += int(m.group(1))
    if result is None:
        raise RuntimeError(f"N = {n}: no result line")
    out.update(result)
    out["iterations"] = iterations
    out["outside_nlps"] = result["solve_s"] - out["ipopt"]
    return out


def report(rows: dict[int, dict]) -> str:
    ms = 1000.0
    lines = [
        "| N | homotopy its | branch its | its | ms/it | KKT ms/it | functions ms/it | "
        "rest of IPOPT ms/it | (barrier update ms/it) | build s | solve outside NLPs s | "
        "solve s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n, r in rows.items():
        it = max(r["iterations"], 1)
        rest = r["ipopt"] - r["kkt"] - r["functions"]
        lines.append(
            f"| {n} | {'/'.join(map(str, r['homotopy']))} | {'/'.join(map(str, r['branch']))} | "
            f"{r['iterations']} | {ms * r['ipopt'] / it:.2f} | {ms * r['kkt'] / it:.2f} | "
            f"{ms * r['functions'] / it:.2f} | {ms * rest / it:.2f} | "
            f"({ms * r['barrier update'] / it:.2f}) | {r['build_s']:.2f} | "
            f"{r['outside_nlps']:.2f} | {r['solve_s']:.2f} |"
        )
    sizes = sorted(rows)
    if len(sizes) >= 2:
        lo, hi = rows[sizes[0]], rows[sizes[-1]]
        grid = sizes[-1] / sizes[0]

        def exponent(a: float, b: float) -> str:
            return f"N^{math.log(b / a) / math.log(grid):.2f}" if a > 0 and b > 0 else "n/a"

        def per_it(r: dict, key: str) -> float:
            return r[key] / max(r["iterations"], 1)

        lines += [
            "",
            f"growth from N = {sizes[0]} to N = {sizes[-1]} ({grid:g}x the grid): "
            f"iterations {exponent(lo['iterations'], hi['iterations'])}, "
            f"time per iteration {exponent(per_it(lo, 'ipopt'), per_it(hi, 'ipopt'))} "
            f"(KKT {exponent(per_it(lo, 'kkt'), per_it(hi, 'kkt'))}, functions "
            f"{exponent(per_it(lo, 'functions'), per_it(hi, 'functions'))}), "
            f"build {exponent(lo['build_s'], hi['build_s'])}, outside the NLPs "
            f"{exponent(lo['outside_nlps'], hi['outside_nlps'])}, solve "
            f"{exponent(lo['solve_s'], hi['solve_s'])}",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[24, 96])
    parser.add_argument("--n-stages", type=int, default=2)
    parser.add_argument("--n-elements", type=int, default=3)
    args = parser.parse_args(argv)
    rows = {}
    for n in args.sizes:
        print(f"[ocp_scaling_profile] N = {n}", file=sys.stderr, flush=True)
        rows[n] = profile(n, args.n_stages, args.n_elements)
    print(
        f"Sliding-mode OCP, Radau IIA n_s = {args.n_stages}, {args.n_elements} elements per "
        "interval, one fresh process per N (IPOPT's timers, wall clock)\n"
    )
    print(report(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
