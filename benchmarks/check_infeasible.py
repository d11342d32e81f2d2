"""Check the ``infeasible`` claims of a NOSBENCH run by enumerating branches (independent of fesd).

For every line of a `nosbench.py` results file with status ``infeasible`` on a problem with
at most ``--max-pairs`` complementarity pairs, the problem file is read here with CasADi
alone (not `fesd.mpcc.load_nosbench`), and the branches (which side of each pair is zero)
are searched depth first: a node fixes the branches of the first ``k`` pairs and leaves the
others as plain ``G, H >= 0``, and minimises the l1 violation of its constraints (elastic
slacks on ``g``, ``G`` and ``H``) over the variables' bounds widened by ``--bound-tol``
(default 9.9e-7: NOSBENCH accepts bounds violated by up to 1e-6, less a margin for the
rounding of the widened bounds; IPOPT's own bound relaxation is off) by IPOPT from the
start of the problem and from the claimed point. A node whose minimum exceeds
``--feasible`` cannot lead to a feasible branch (up to the local nature of IPOPT) and is
pruned; a leaf whose point meets NOSBENCH's strict check (violation <= 1e-6, bounds
included, and ``max_i min(|G_i|, |H_i|) <= 1e-9``) refutes the claim (``refuted``).
Reports per problem: nodes solved, leaves reached, the least violation over the leaves,
the claimed one.

    python benchmarks/check_infeasible.py RESULTS.jsonl DIR [--max-pairs 15]
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np


def _load(path: Path) -> dict:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        data = json.load(fh)
    w = ca.SX.deserialize(data["w"])
    p = ca.SX.deserialize(data["p"])

    def call(key: str) -> ca.SX:
        return ca.Function.deserialize(data[key])(w, p)

    return {
        "w": w,
        "p": p,
        "g": call("g_fun"),
        "G": call("G_fun"),
        "H": call("H_fun"),
        **{k: np.asarray(data[k], dtype=float) for k in ("lbg", "ubg", "lbw", "ubw", "w0", "p0")},
    }


class Elastic:
    """``min sum(slacks)`` s.t. ``g, G, H`` within per-call bounds, each row elastic both ways."""

    def __init__(self, prob: dict, bound_tol: float = 0.0) -> None:
        self.prob = prob
        self.lbw, self.ubw = prob["lbw"] - bound_tol, prob["ubw"] + bound_tol
        rows = ca.vertcat(prob["g"], prob["G"], prob["H"])
        self.m = int(rows.numel())
        self.n = int(prob["w"].numel())
        self.nc = int(prob["G"].numel())
        e = ca.SX.sym("e", 2 * self.m)
        nlp = {
            "x": ca.vertcat(prob["w"], e),
            "p": prob["p"],
            "f": ca.sum1(e),
            "g": rows + e[: self.m] - e[self.m :],
        }
        opts = {
            "print_level": 0,
            "sb": "yes",
            "tol": 1e-10,
            "max_iter": 500,
            "bound_relax_factor": 0.0,
        }
        self.solver = ca.nlpsol(
            "check", "ipopt", nlp, {"print_time": False, "error_on_fail": False, "ipopt": opts}
        )
        self.rows = ca.Function("rows", [prob["w"], prob["p"]], [rows])
        self.sides = ca.Function("sides", [prob["w"], prob["p"]], [prob["G"], prob["H"]])

    def strict(self, w: np.ndarray) -> tuple[float, float]:
        """NOSBENCH's measures at ``w``: largest violation (bounds, g, signs), and
        ``max_i min(|G_i|, |H_i|)``."""
        prob = self.prob
        g = np.asarray(self.rows(w, prob["p0"])).ravel()[: self.m - 2 * self.nc]
        G, H = (np.asarray(x).ravel() for x in self.sides(w, prob["p0"]))
        viol = max(
            np.max(np.maximum(prob["lbw"] - w, 0), initial=0),
            np.max(np.maximum(w - prob["ubw"], 0), initial=0),
            np.max(np.maximum(prob["lbg"] - g, 0), initial=0),
            np.max(np.maximum(g - prob["ubg"], 0), initial=0),
            np.max(np.maximum(-G, 0), initial=0),
            np.max(np.maximum(-H, 0), initial=0),
        )
        return float(viol), float(np.max(np.minimum(np.abs(G), np.abs(H)), initial=0))

    def bounds(self, fixed: list[bool]) -> tuple[np.ndarray, np.ndarray]:
        """Row bounds with the first ``len(fixed)`` pairs on their branch (True: ``G = 0``)."""
        nc = self.nc
        lo = np.concatenate([self.prob["lbg"], np.zeros(2 * nc)])
        hi = np.concatenate([self.prob["ubg"], np.full(2 * nc, np.inf)])
        g_rows = self.m - 2 * nc
        for i, zero_G in enumerate(fixed):
            hi[g_rows + (i if zero_G else nc + i)] = 0.0
        return lo, hi

    def violation(self, w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
        v = np.asarray(self.rows(w, self.prob["p0"])).ravel()
        return float(np.sum(np.maximum(lo - v, 0.0) + np.maximum(v - hi, 0.0)))

    def solve(self, w0: np.ndarray, fixed: list[bool]) -> tuple[float, np.ndarray]:
        lo, hi = self.bounds(fixed)
        w0 = np.clip(w0, self.lbw, self.ubw)
        v = np.asarray(self.rows(w0, self.prob["p0"])).ravel()
        e0 = np.concatenate([np.maximum(lo - v, 0.0), np.maximum(v - hi, 0.0)])
        e0 = np.where(np.isfinite(e0), e0, 0.0)
        sol = self.solver(
            x0=np.concatenate([w0, e0]),
            p=self.prob["p0"],
            lbx=np.concatenate([self.lbw, np.zeros(2 * self.m)]),
            ubx=np.concatenate([self.ubw, np.full(2 * self.m, np.inf)]),
            lbg=lo,
            ubg=hi,
        )
        w = np.asarray(sol["x"]).ravel()[: self.n]
        return self.violation(w, lo, hi), w


def check(
    path: Path, claimed_w: np.ndarray, feasible: float, budget: float, bound_tol: float = 0.0
) -> dict:
    prob = _load(path)
    el = Elastic(prob, bound_tol)
    starts = [prob["w0"], claimed_w]
    t0 = time.perf_counter()
    out = {"nodes": 0, "leaves": 0, "least": np.inf, "refuted": False, "complete": True}

    def node(fixed: list[bool], w_parent: list[np.ndarray]) -> None:
        if out["refuted"]:
            return
        if time.perf_counter() - t0 > budget:
            out["complete"] = False
            return
        best, points = np.inf, []
        for w0 in w_parent:
            v, w = el.solve(w0, fixed)
            out["nodes"] += 1
            points.append(w)
            best = min(best, v)
        if len(fixed) == el.nc:
            out["leaves"] += 1
            out["least"] = min(out["least"], best)
            # Refuted only by a point that NOSBENCH's strict check accepts.
            for w in points:
                viol, res = el.strict(w)
                if viol <= 1e-6 and res <= 1e-9:
                    out["refuted"] = True
                    out["point"] = (viol, res)
            return
        if best > feasible:
            return  # no feasible branch below this node (locally)
        for zero_G in (True, False):
            node([*fixed, zero_G], points)

    node([], starts)
    out["time"] = time.perf_counter() - t0
    out["pairs"] = el.nc
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="check_infeasible.py", description=__doc__.split("\n")[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("dir", type=Path)
    parser.add_argument("--max-pairs", type=int, default=15)
    parser.add_argument(
        "--feasible", type=float, default=1e-6, help="violation of a feasible leaf (1e-6)"
    )
    parser.add_argument("--budget", type=float, default=600.0, help="seconds per problem")
    parser.add_argument(
        "--bound-tol",
        type=float,
        default=9.9e-7,
        help="the variables' bounds widened by this (9.9e-7; NOSBENCH accepts 1e-6)",
    )
    args = parser.parse_args(argv)
    records = {}
    for line in args.results.read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            records[(rec["problem"], rec["method"])] = rec
    claims = [r for r in records.values() if r.get("status") == "infeasible"]
    if not claims:
        print("no infeasible claims")
        return 0
    print(f"{'problem':<42} pairs  nodes  leaves  least leaf viol  claimed l1  verdict  time s")
    for rec in sorted(claims, key=lambda r: r["problem"]):
        files = [args.dir / f"{rec['problem']}{s}" for s in (".json.gz", ".json")]
        path = next((f for f in files if f.exists()), None)
        if path is None:
            print(f"{rec['problem']}: file not found", file=sys.stderr)
            continue
        w = np.asarray(rec.get("w") or _load(path)["w0"], dtype=float)  # (older lines: w0)
        n_pairs = int(_load(path)["G"].numel())
        claimed = (rec.get("infeasibility") or {}).get("violation", float("nan"))
        if n_pairs > args.max_pairs:
            print(f"{rec['problem']:<42} {n_pairs:>5}  (more than --max-pairs: not checked)")
            continue
        out = check(path, w, args.feasible, args.budget, args.bound_tol)
        verdict = "REFUTED" if out["refuted"] else ("confirmed" if out["complete"] else "partial")
        if out["refuted"]:
            verdict += " (viol {:.1e}, res {:.1e})".format(*out["point"])
        print(
            f"{rec['problem']:<42} {out['pairs']:>5} {out['nodes']:>6} {out['leaves']:>7}"
            f"  {out['least']:>15.3e}  {claimed:>10.3e}  {verdict:>7}  {out['time']:>6.1f}",
            flush=True,
        )
    print(
        "\nconfirmed: no branch gave a point that meets the strict check (depth-first over "
        "the branches, nodes pruned where IPOPT's least l1 violation of the partly fixed "
        f"problem, bounds widened by {args.bound_tol:.1e}, exceeds --feasible; IPOPT is "
        "local, from the problem's start and the claimed point)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
