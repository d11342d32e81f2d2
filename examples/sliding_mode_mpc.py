"""Model predictive control of the sliding-mode system, cold and warm re-solves.

At every closed-loop step the sliding-mode OCP of `fesd.gallery.ocp_examples` (horizon
T = 4 in N = 6 control intervals, Radau IIA n_s = 2 with 3 elements each) is
solved from the plant's current state; its first control is applied for one
interval, T / N, and the plant is simulated by `fesd.simulate` (the exact
nonsmooth dynamics, its own grid). The horizon recedes by one interval per step.

The loop runs twice from the same start: with cold re-solves (`Ocp.solve(x0=x)`,
the initial guess of a first solve) and with warm ones
(`Ocp.solve(x0=x, warm_start=previous, shift=1)`). Both reuse one build: the
initial state is a parameter of the transcription. The table compares IPOPT
iterations and wall time per re-solve and how far the two closed loops differ.

Run:  python examples/sliding_mode_mpc.py [--steps 20] [--plot sliding_mode_mpc.png]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fesd
from fesd.gallery.ocp_examples import Q_TARGET, T_FINAL, X0, sliding_mode_ocp

N_INTERVALS = 6
GRID = {"n_elements": 3, "scheme": "radau_iia", "n_stages": 2}


def iterations(result: fesd.OcpResult) -> int:
    """IPOPT iterations of a solve, homotopy and branch NLPs together."""
    return sum(s.iterations for s in result.nlp_stats + result.branch_stats)


def closed_loop(ocp: fesd.Ocp, n_steps: int, warm: bool) -> dict[str, np.ndarray]:
    """Run the loop; per step the state, the applied control, iterations and time."""
    dt = T_FINAL / N_INTERVALS
    x = np.array(X0, dtype=float)
    previous = None
    xs, us, its, secs, costs = [x], [], [], [], []
    for _ in range(n_steps):
        t0 = time.perf_counter()
        if warm and previous is not None:
            result = ocp.solve(x0=x, warm_start=previous, shift=1)
        else:
            result = ocp.solve(x0=x)
        secs.append(time.perf_counter() - t0)
        if not result.success:
            raise RuntimeError(f"re-solve failed: {result.message}")
        its.append(iterations(result))
        costs.append(result.cost)
        u = np.asarray(result.u)[0]
        plant = fesd.simulate(ocp.model, x, t_final=dt, n_steps=1, u=u, **GRID)
        x = np.asarray(plant.x)[-1]
        xs.append(x)
        us.append(u)
        previous = result
    return {
        "x": np.array(xs),
        "u": np.array(us),
        "iterations": np.array(its),
        "seconds": np.array(secs),
        "cost": np.array(costs),
    }


def plot(cold: dict, warm: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fesd.gallery.ocp_examples import C_A, C_B

    dt = T_FINAL / N_INTERVALS
    fig, (ax_q, ax_u) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    s = np.linspace(-1.5, 2.5, 200)
    ax_q.plot(-C_A * s**2, s, color="0.7", lw=1, label="$c_1 = 0$")
    ax_q.plot(s, -C_B * s**3, color="0.7", lw=1, ls="--", label="$c_2 = 0$")
    for run, style, name in ((cold, "-o", "cold re-solves"), (warm, "x", "warm re-solves")):
        ax_q.plot(run["x"][:, 0], run["x"][:, 1], style, ms=4, label=name)
    ax_q.plot(*Q_TARGET, "k*", ms=10, label="target")
    ax_q.set(xlabel="$q_1$", ylabel="$q_2$", xlim=(-1.5, 2.5), ylim=(-1.5, 1.5))
    ax_q.set_title("closed-loop states (one point per interval)")
    ax_q.legend(fontsize=8, loc="lower left")
    t = dt * np.arange(len(cold["u"]) + 1)
    for i in range(cold["u"].shape[1]):
        line = ax_u.step(t, np.r_[cold["u"][:, i], cold["u"][-1, i]], where="post")
        ax_u.plot(t[:-1], warm["u"][:, i], "x", color=line[0].get_color(), label=f"$u_{i + 1}$")
    ax_u.set(xlabel="t", ylabel="applied control", title="applied controls (x: warm)")
    ax_u.legend(fontsize=8)
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20, help="closed-loop steps")
    parser.add_argument("--plot", default="sliding_mode_mpc.png", help="figure to write")
    args = parser.parse_args()

    ocp = sliding_mode_ocp(n_intervals=N_INTERVALS, **GRID)
    cold = closed_loop(ocp, args.steps, warm=False)
    warm = closed_loop(ocp, args.steps, warm=True)

    print(f"MPC of the sliding-mode system: N = {N_INTERVALS}, T = {T_FINAL}, {args.steps} steps")
    print(f"{'step':>4}  {'cold its':>8} {'warm its':>8} {'ratio':>6}  {'cold s':>7} {'warm s':>7}")
    for k in range(args.steps):
        ci, wi = cold["iterations"][k], warm["iterations"][k]
        cs, ws = cold["seconds"][k], warm["seconds"][k]
        print(f"{k:>4}  {ci:>8} {wi:>8} {wi / ci:>6.2f}  {cs:>7.3f} {ws:>7.3f}")
    re = slice(1, None)  # the first solve is cold in both loops
    ratio_its = warm["iterations"][re].sum() / cold["iterations"][re].sum()
    ratio_s = warm["seconds"][re].sum() / cold["seconds"][re].sum()
    print(
        f"re-solves (steps 1-{args.steps - 1}), warm / cold: {ratio_its:.2f} in IPOPT iterations,"
    )
    print(f"  {ratio_s:.2f} in wall time")
    print(f"closed loops differ by at most {np.max(np.abs(cold['x'] - warm['x'])):.1e} in x,")
    print(f"  {np.max(np.abs(cold['u'] - warm['u'])):.1e} in u")
    plot(cold, warm, args.plot)
    print(f"plot written to {args.plot}")


if __name__ == "__main__":
    main()
