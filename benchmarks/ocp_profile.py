"""Where an FESD optimal control solve spends its time: the sliding-mode OCP on the two
grids of ``vs_nosnoc.py ocp``.

Prints, per grid:

* every NLP of the solve (homotopy NLPs, then branch NLPs): sigma, IPOPT
  iterations, time, and the share of it in function and derivative
  evaluations (`fesd.mpcc.NlpSolveStats.function_time`; the rest is IPOPT's
  own work, mostly its linear systems);
* branch identification along the homotopy: after each relaxed NLP, how many
  of the pairs the point's branch (`BranchNlp.branch_at`, which side of each
  pair is zero) decides differently from the final solution's, and the cost
  of the relaxed point against the final one;
* the solve started from the optimum's own states and controls: a floor of
  what any initial guess (a simulated trajectory included) can give;
* the simulated trajectory of the initial control guess (u = 0) on the same
  grid: its switch times against the optimum's, i.e. whether a simulation
  would hand the solver the optimum's active set.

The second item reruns the homotopy one NLP at a time on the problem's
`Transcription` (`Ocp.transcribe`) and tries the branch NLP of each point
(`OcpSolver.branch_nlp`): a diagnostic of how the solver works.

    python benchmarks/ocp_profile.py
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import fesd
from fesd.gallery import ocp_examples
from fesd.mpcc import HomotopySolver
from fesd.optimal_control import OcpSolver, default_solver

sys.path.insert(0, str(Path(__file__).resolve().parent))
from vs_nosnoc import COMP_TOL, OCP_CASES, OcpCase, sliding_mode_ocp  # noqa: E402


def _share(function_time: float, total: float) -> str:
    return f"{100 * function_time / total:5.1f}%" if total > 0 else "    -"


def profile(case: OcpCase) -> None:
    print(f"\n== {case.name}: {case.describe()}")
    ocp = sliding_mode_ocp(case)
    ocp.solve(comp_tol=COMP_TOL)  # builds; the timed solve is the next one
    result = ocp.solve(comp_tol=COMP_TOL)
    mpcc = ocp.transcribe().mpcc_homotopy
    print(
        f"   {mpcc.n_w} variables, {mpcc.g.numel()} constraints besides the "
        f"{mpcc.n_comp} complementarity pairs"
    )
    print(f"   {'NLP':<10}{'sigma':>9}{'iters':>7}{'time/s':>9}{'ms/iter':>9}{'functions':>11}")
    in_ipopt = 0.0
    for st in result.nlp_stats:
        in_ipopt += st.cpu_time
        print(
            f"   {'homotopy':<10}{st.sigma:>9.0e}{st.iterations:>7d}{st.cpu_time:>9.3f}"
            f"{1e3 * st.cpu_time / max(st.iterations, 1):>9.2f}"
            f"{_share(st.function_time, st.cpu_time):>11}"
        )
    for st in result.branch_stats:
        in_ipopt += st.cpu_time
        print(
            f"   {'branch':<10}{'':>9}{st.iterations:>7d}{st.cpu_time:>9.3f}"
            f"{1e3 * st.cpu_time / max(st.iterations, 1):>9.2f}{'':>11}"
        )
    iterations = sum(s.iterations for s in (*result.nlp_stats, *result.branch_stats))
    print(
        f"   solve {result.solve_time:.3f} s, of it {in_ipopt:.3f} s in IPOPT; "
        f"{iterations} IPOPT iterations; cost {result.cost:.10f}"
    )
    identification(ocp, result)
    from_the_optimum(ocp, result)
    simulated(case, result)


def identification(ocp: fesd.Ocp, result) -> None:
    """Branch choices of each relaxed point that differ from the final solution's."""
    tr = ocp.transcribe()
    solver = OcpSolver(tr)
    p = tr.parameters(ocp.parameter_values)
    options = replace(default_solver(), comp_tol=COMP_TOL)  # what profile's solves used
    final = solver.branch_at(result.w, p, options)
    one_nlp = HomotopySolver(tr.mpcc_homotopy, replace(options, max_homotopy_iter=1))
    # The homotopy again, one NLP at a time, from the solve's own start.
    w, run, sigma = tr.initial_guess(None, None, p), None, options.sigma_0
    print("   branch along the homotopy (pairs decided unlike the final solution):")
    for _ in range(len(result.nlp_stats)):
        run = one_nlp.solve(
            w,
            p,
            sigma_0=sigma,
            lam_x0=None if run is None else run.lam_x,
            lam_g0=None if run is None else run.lam_g,
        )
        w = run.w
        wrong = int(np.count_nonzero(solver.branch_at(w, p, options) != final))
        f_relaxed = tr.mpcc_exact.objective_value(w, p)
        # The OCP's branch NLP from this point (it also picks the boundaries
        # of equal steps), whether or not the solve tried it there.
        w_b, status = solver.branch_nlp(w, p, options)
        f_branch = tr.mpcc_exact.objective_value(w_b, p)
        print(
            f"     sigma {sigma:7.0e}: residual {run.comp_residual:8.2e}, {wrong:4d} of "
            f"{final.size} pairs differ, relaxed cost {f_relaxed:.6f} "
            f"({100 * (f_relaxed - result.cost) / result.cost:+.2f}% of the optimum); "
            f"its branch NLP: {status}, cost {f_branch:.6f}"
        )
        sigma *= options.kappa


def from_the_optimum(ocp: fesd.Ocp, result) -> None:
    """A floor of the IPOPT path: the solve started from the optimum's own states
    and controls (what no initial guess can beat), with the default homotopy and
    from smaller first relaxations."""
    t_opt, x_opt = result.t, result.x

    def x_guess(t: float) -> np.ndarray:
        return np.array([np.interp(t, t_opt, x_opt[:, i]) for i in range(x_opt.shape[1])])

    print("   started from the optimum's x(t) and u:")
    for sigma_0 in (None, 1e-2, 1e-4):
        kw = {} if sigma_0 is None else {"sigma_0": sigma_0}
        t0 = time.perf_counter()
        res = ocp.solve(comp_tol=COMP_TOL, x_guess=x_guess, u_guess=result.u, **kw)
        elapsed = time.perf_counter() - t0
        iterations = [s.iterations for s in res.nlp_stats], [s.iterations for s in res.branch_stats]
        print(
            f"     sigma_0 {'default' if sigma_0 is None else f'{sigma_0:.0e}':>7}: "
            f"{elapsed:.3f} s, IPOPT iterations {iterations[0]} + branch {iterations[1]}, "
            f"cost {res.cost:.10f} ({res.status})"
        )


def simulated(case: OcpCase, result) -> None:
    """Switch times of the simulation with the initial control guess u = 0."""
    model = ocp_examples.sliding_mode_model()
    t0 = time.perf_counter()
    sim = fesd.simulate(
        model,
        ocp_examples.X0,
        ocp_examples.T_FINAL,
        n_steps=case.n_intervals,
        u=np.zeros(model.n_u),
        n_elements=case.n_fe,
        n_stages=case.n_s,
        scheme=case.scheme,
    )
    elapsed = time.perf_counter() - t0
    print(
        f"   simulation with u = 0 ({elapsed:.2f} s with its build): switches at "
        f"{np.round(sim.switch_times, 4).tolist()}; the optimum's at "
        f"{np.round(result.switch_times, 4).tolist()}"
    )


def main() -> None:
    for case in OCP_CASES:
        profile(case)


if __name__ == "__main__":
    main()
