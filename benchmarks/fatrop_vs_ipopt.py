"""Would CasADi's structure-exploiting fatrop solve relaxed FESD-type OCPs faster than IPOPT?

fatrop (shipped with CasADi) factorises the KKT system stage by stage (a
Riccati recursion) instead of as one sparse matrix (IPOPT with MUMPS). It needs
the NLP in stage order: the variables of each stage after its state, and
every stage's gap-closing rows ``x_{k+1} - F(x_k, stage variables) = 0`` before
its path rows. fesd's transcription is not in that order (fatrop's structure
detection rejects it), so this script builds the sliding-mode OCP of
`fesd.gallery.ocp_examples` in that layout itself: Stewart's reformulation of both
switching functions, Radau IIA, fixed equal steps (time stepping, the simplest
relaxed MPCC of this family), Scholtes' ``theta_i lambda_i <= sigma`` at every
stage; the control of an interval is carried as a state to its later elements.
Every bound is a constraint row, so both solvers see the same NLP.

Printed per grid (6 control intervals times elements per interval):

* the time per iteration of both solvers at a fixed budget of 25 iterations
  from the same start (sigma = 1e-2), best of ``--repeats``;
* a homotopy sigma = 1e-1, 1e-2, 1e-3, each NLP started from the last one's
  solution: status, iterations, wall time and objective of both.

    python benchmarks/fatrop_vs_ipopt.py [--repeats R] [--intervals 6 48]
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

from fesd.gallery.ocp_examples import C_A, C_B, Q_TARGET, T_FINAL, U_MAX, V_MAX, X0
from fesd.mpcc._quiet import quiet_stdout as quiet  # fatrop prints at print_level 0
from fesd.rk import tableau

N_INTERVALS = 6
GRIDS = ((2, 3), (6, 2))  # (elements per interval, Radau IIA stages)
SIGMAS = (1e-1, 1e-2, 1e-3)
TOL = 1e-8
BUDGET = 25


def switching(q: ca.SX) -> ca.SX:
    return ca.vertcat(q[0] + C_A * q[1] ** 2, C_B * q[0] ** 3 + q[1])


class StageNlp:
    """The relaxed time-stepping OCP in fatrop's stage layout, and a start for it."""

    def __init__(self, n_fe: int, n_s: int, n_intervals: int = N_INTERVALS) -> None:
        tab = tableau("radau_iia", n_s)
        A, b = np.asarray(tab.A), np.asarray(tab.b)
        n_el = n_intervals * n_fe
        h = T_FINAL / n_el
        sigma = ca.SX.sym("sigma")
        w, rows, lbg, ubg = [], [], [], []
        self.stage_x, self.alg = [], []  # (element, variable) symbols for the start

        def row(expr, lo, hi) -> None:
            expr = ca.vec(expr)
            n = expr.numel()
            rows.append(expr)
            lbg.append(np.broadcast_to(np.asarray(lo, float), (n,)))
            ubg.append(np.broadcast_to(np.asarray(hi, float), (n,)))

        cost = 0
        # State of a stage: q, v and the control carried from the interval's start.
        x = ca.SX.sym("x0", 6)
        w.append(x)
        for k in range(n_el):
            u = ca.SX.sym(f"u{k}", 2)
            X = ca.SX.sym(f"X{k}", 4, n_s)
            theta = ca.SX.sym(f"theta{k}", 4, n_s)
            lam = ca.SX.sym(f"lam{k}", 4, n_s)
            mu = ca.SX.sym(f"mu{k}", 2, n_s)
            w += [u, ca.vec(X), ca.vec(theta), ca.vec(lam), ca.vec(mu)]
            self.stage_x.append(X)
            self.alg.append((theta, lam))  # mu starts at 0
            path = []
            if k == 0:
                path.append((x[:4], X0, X0))
            if k % n_fe:
                path.append((u - x[4:], 0.0, 0.0))
            # -sign(c_j) = theta_j[0] - theta_j[1]: region 0 is c_j < 0.
            F = [
                ca.vertcat(
                    theta[0, s] - theta[1, s] + X[2, s],
                    theta[2, s] - theta[3, s] + X[3, s],
                    u,
                )
                for s in range(n_s)
            ]
            for s in range(n_s):
                path.append((X[:, s] - x[:4] - h * sum(A[s, m] * F[m] for m in range(n_s)), 0, 0))
                cost += h * b[s] * (ca.sumsqr(u) + ca.sumsqr(X[2:, s]))
                c = switching(X[:2, s])
                for j in range(2):
                    g = ca.vertcat(c[j], -c[j])
                    path.append((g - lam[2 * j : 2 * j + 2, s] - mu[j, s], 0, 0))
                    path.append((ca.sum1(theta[2 * j : 2 * j + 2, s]), 1, 1))
            path += [
                (theta, 0, np.inf),
                (lam, 0, np.inf),
                (theta * lam - sigma, -np.inf, 0),
                (X[2:, :], -V_MAX, V_MAX),
                (u, -U_MAX, U_MAX),
            ]
            x_next = ca.SX.sym(f"x{k + 1}", 6)
            w.append(x_next)
            x_end = x[:4] + h * sum(b[s] * F[s] for s in range(n_s))
            row(x_next - ca.vertcat(x_end, u), 0, 0)  # the gap rows first
            for expr, lo, hi in path:
                row(expr, lo, hi)
            x = x_next
        row(x[:2], Q_TARGET, Q_TARGET)
        self.nlp = {"x": ca.vertcat(*w), "p": sigma, "f": cost, "g": ca.vertcat(*rows)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.h, self.n_s, self.c = h, n_s, np.asarray(tab.c)
        self.states = w[0::6]

    def start(self) -> np.ndarray:
        """q from X0 to the target linearly, v = u = 0; theta = 1/2, lambda = max(g, 0) + 0.01."""
        values = []  # (symbol, value): SX symbols do not hash

        def q_at(t: float) -> np.ndarray:
            return X0[:2] + (Q_TARGET - X0[:2]) * t / T_FINAL

        for k, x in enumerate(self.states):
            values.append((x, np.concatenate([q_at(k * self.h), [0, 0, 0, 0]])))
        for k, (X, (theta, lam)) in enumerate(zip(self.stage_x, self.alg, strict=True)):
            qs = [q_at((k + c) * self.h) for c in self.c]
            values.append((X, np.column_stack([np.concatenate([q, [0, 0]]) for q in qs])))
            values.append((theta, np.full((4, self.n_s), 0.5)))
            g = [np.array(ca.evalf(switching(ca.DM(q)))).ravel() for q in qs]
            lam_0 = [np.maximum([gs[0], -gs[0], gs[1], -gs[1]], 0) + 1e-2 for gs in g]
            values.append((lam, np.column_stack(lam_0)))
        w0 = np.zeros(self.nlp["x"].numel())
        # Symbol names are unique here: they place each value.
        position = {str(self.nlp["x"][i]): i for i in range(self.nlp["x"].numel())}
        for sym, value in values:
            value = np.asarray(value, dtype=float).ravel(order="F")
            for i in range(sym.numel()):
                w0[position[str(sym[i])]] = value[i]
        return w0


def solvers(problem: StageNlp, max_iter: int) -> dict[str, ca.Function]:
    equality = list(problem.lbg == problem.ubg)
    ipopt = {
        "tol": TOL,
        "max_iter": max_iter,
        "print_level": 0,
        "sb": "yes",
        "mu_strategy": "adaptive",
    }
    fatrop = {"tol": TOL, "max_iter": max_iter, "print_level": 0}
    common = {"print_time": False}
    with quiet():
        return {
            "ipopt": ca.nlpsol("ipopt", "ipopt", problem.nlp, {**common, "ipopt": ipopt}),
            "fatrop": ca.nlpsol(
                "fatrop",
                "fatrop",
                problem.nlp,
                {
                    **common,
                    "structure_detection": "auto",
                    "equality": equality,
                    "expand": True,
                    "fatrop": fatrop,
                },
            ),
        }


def run(solver: ca.Function, problem: StageNlp, w0: np.ndarray, sigma: float):
    with quiet():
        t0 = time.perf_counter()
        sol = solver(x0=w0, p=sigma, lbg=problem.lbg, ubg=problem.ubg)
        elapsed = time.perf_counter() - t0
    st = solver.stats()
    return np.asarray(sol["x"]).ravel(), float(sol["f"]), st, elapsed


def per_iteration(problem: StageNlp, repeats: int) -> None:
    w0 = problem.start()
    ms = {}
    for name, solver in solvers(problem, BUDGET).items():
        best = min(run(solver, problem, w0, 1e-2)[3] for _ in range(repeats))
        iterations = int(solver.stats()["iter_count"])
        ms[name] = 1e3 * best / max(iterations, 1)
        print(f"   {name:<7} {iterations:>3} iterations, {ms[name]:6.2f} ms per iteration")
    print(f"   per iteration, fatrop / IPOPT: {ms['fatrop'] / ms['ipopt']:.2f}")


def homotopy(problem: StageNlp) -> None:
    print(f"   homotopy, tol {TOL:g}:  sigma  status                 iters  wall s  objective")
    for name, solver in solvers(problem, 1000).items():
        w = problem.start()
        for sigma in SIGMAS:
            w, f, st, elapsed = run(solver, problem, w, sigma)
            # fatrop reports a return flag (0: converged), IPOPT a name.
            status = f"{'ok' if st.get('success') else 'failed'} ({st.get('return_status')})"
            print(
                f"   {name:<7} {sigma:>20.0e}  {status[:22]:<22} {int(st['iter_count']):>5} "
                f"{elapsed:7.3f}  {f:.8f}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--intervals", type=int, nargs="+", default=[N_INTERVALS], help="control intervals N"
    )
    args = parser.parse_args()
    print(f"CasADi {ca.__version__}; IPOPT with MUMPS against fatrop")
    for (n_fe, n_s), n in ((g, n) for n in args.intervals for g in GRIDS):
        problem = StageNlp(n_fe, n_s, n)
        print(
            f"\n== {n} intervals x {n_fe} elements, Radau IIA n_s={n_s}: "
            f"{problem.nlp['x'].numel()} variables, {problem.nlp['g'].numel()} rows"
        )
        per_iteration(problem, args.repeats)
        homotopy(problem)


if __name__ == "__main__":
    main()
