"""Contact models by time-freezing: CPU time per simulated impact and per OCP solve.

Cases (each against its closed form or the event-driven referee):

* ``ball``: the bouncing ball (``e = 0.8``, dropped from 1 m), five impacts,
  Radau IIA ``n_s = 3``, 2 elements per step, ``--steps`` steps: CPU seconds
  per impact, the largest error of impact times and final state;
* ``landing``: a block thrown onto the ground (``e = 0``, ``mu = 0.5``): one
  impact, sliding, sticking; CPU seconds per impact and the error of the rest
  time and position;
* ``ocp``: ``examples/push_box_ocp.py``'s problem (push a box with friction to
  rest at a target in physical time), FESD and time stepping: CPU seconds per
  solve, the terminal error by the referee, their ratio;
* ``ball_ocp``: a ball with thrust brought from rest at 1 m to rest at
  0.8 m through bounces (switched elastic impacts), FESD and time stepping;
* ``nosnoc`` (with ``--nosnoc``): nosnoc_py 0.2.0 simulating the same
  time-freezing bouncing ball (fesd's reformulation written out in Stewart
  form by ``nosnoc_contact_runner.py``: nosnoc_py has no time-freezing
  reformulation of its own) on the same grid. The OCPs are not posed in
  nosnoc_py (that would need the reformulated model written by hand).

Times are CPU times (``time.process_time``) of the solve, best of
``--repeats``; the machine may be shared.

Examples
--------
    python benchmarks/contact.py [--steps 320] [--repeats 1] [--nosnoc] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

from fesd.contact import ContactModel, elastic_constants, simulate_contact
from fesd.gallery import ocp_examples

sys.path.insert(0, str(Path(__file__).resolve().parent))
from runner_common import best_of  # noqa: E402  (stdlib/numpy/casadi only)

G = 9.81
HERE = Path(__file__).resolve().parent
NOSNOC_PYTHON = HERE / ".nosnoc-venv" / "bin" / "python"


def ball_closed_form(n: int, e: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    v = math.sqrt(2 * G)
    times, speeds = [v / G], [e * v]
    for _ in range(n - 1):
        times.append(times[-1] + 2 * speeds[-1] / G)
        speeds.append(e * speeds[-1])
    return np.array(times), np.array(speeds)


def ball_error(times, speeds, impact_times, t_final, y, v) -> float:
    """Largest error of the impact times and of (y, v) at t_final after the last impact."""
    dt = t_final - times[-1]
    exact = np.array([speeds[-1] * dt - G * dt**2 / 2, speeds[-1] - G * dt])
    err = float(np.max(np.abs(np.array([y, v]) - exact)))
    if len(impact_times) != len(times):
        return math.inf
    return max(err, float(np.max(np.abs(np.asarray(impact_times) - times))))


def best_cpu(repeats: int, run):
    """(best CPU seconds, last result) of ``repeats`` calls of ``run``."""
    return best_of(run, repeats, time.process_time)


def case_ball(steps: int, repeats: int) -> dict:
    y, v = ca.SX.sym("y"), ca.SX.sym("v")
    ball = ContactModel(y, v, f_c=y, f_v=-G, e=0.8)
    times, speeds = ball_closed_form(5)
    tau_final = times[-1] + 5 * 1.0 + 0.1
    cpu, res = best_cpu(
        repeats,
        lambda: simulate_contact(ball, [1.0], [0.0], tau_final, steps, n_stages=3, n_elements=2),
    )
    err = ball_error(times, speeds, res.impact_times, res.t_final, res.q_final[0], res.v_final[0])
    return {
        "status": str(res.status),
        "steps": steps,
        "tau_final": tau_final,
        "impacts": len(res.impacts),
        "cpu_s": cpu,
        "cpu_s_per_impact": cpu / max(len(res.impacts), 1),
        "error": err,
        "max_clock_drift": max(imp.clock_drift for imp in res.impacts),
    }


def case_landing(repeats: int) -> dict:
    q, v = ca.SX.sym("q", 2), ca.SX.sym("v", 2)
    block = ContactModel(q, v, f_c=q[1], f_v=[0.0, -G], e=0.0, mu=0.5)
    t1 = math.sqrt(2 / G)
    vx_plus = 3.0 - 0.5 * G * t1
    rest, x_rest = t1 + vx_plus / (0.5 * G), 3.0 * t1 + vx_plus**2 / G
    cpu, res = best_cpu(
        repeats,
        lambda: simulate_contact(block, [0, 1.0], [3.0, 0], 3.0, 20, n_stages=3, n_elements=2),
    )
    stick = res.phases_of(0, "sticking")[0].t_start
    return {
        "status": str(res.status),
        "impacts": len(res.impacts),
        "cpu_s": cpu,
        "cpu_s_per_impact": cpu / max(len(res.impacts), 1),
        "error_rest_time": abs(stick - rest),
        "error_rest_x": abs(res.q_final[0] - x_rest),
    }


def case_ocp(repeats: int, n_intervals: int) -> dict:
    box = ocp_examples.push_box_model()
    T = ocp_examples.PUSH_BOX["t_final"]
    out = {}
    for method in ("fesd", "time_stepping"):

        def solve(method=method):
            ocp, guess = ocp_examples.push_box_ocp(method, n_intervals, model=box)
            return ocp.solve(**guess)

        cpu, res = best_cpu(repeats, solve)
        _, err = ocp_examples.contact_referee(box, res, [0, 0], [0, 0], T)
        out[method] = {
            "status": str(res.status),
            "cpu_s_per_solve": cpu,
            "cost": res.cost,
            "terminal_error_by_referee": err,
            "grid_error": res.grid_error,
        }
    out["accuracy_ratio_ts_over_fesd"] = out["time_stepping"]["terminal_error_by_referee"] / max(
        out["fesd"]["terminal_error_by_referee"], 1e-16
    )
    return out


def case_ball_ocp(repeats: int) -> dict:
    """The ball with thrust of tests/test_contact.py (rest at 1 m to rest at 0.8 m,
    bouncing, switched elastic impacts), FESD and time stepping."""
    ball = ocp_examples.ball_thrust_model()
    T = ocp_examples.BALL_THRUST["t_final"]
    out = {}
    for method in ("fesd", "time_stepping"):

        def solve(method=method):
            ocp, guess = ocp_examples.ball_thrust_ocp(method, model=ball)
            return ocp.solve(**guess)

        cpu, res = best_cpu(repeats, solve)
        _, err = ocp_examples.contact_referee(ball, res, [1.0], [0.0], T)
        out[method] = {
            "status": str(res.status),
            "cpu_s_per_solve": cpu,
            "cost": res.cost,
            "impacts": res.impact_times.tolist(),
            "terminal_error_by_referee": err,
            "grid_error": res.grid_error,
        }
    return out


def case_nosnoc(steps: int) -> dict:
    times, speeds = ball_closed_form(5)
    k, d = elastic_constants(0.8, 1.0)
    spec = {"n_steps": steps, "tau_final": times[-1] + 5.1, "k": k, "d": d, "n_s": 3, "n_fe": 2}
    proc = subprocess.run(
        [str(NOSNOC_PYTHON), str(HERE / "nosnoc_contact_runner.py")],
        input=json.dumps(spec),
        capture_output=True,
        text=True,
        timeout=3600,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("{")]
    if proc.returncode != 0 or not lines:
        return {"ok": False, "error": proc.stderr[-2000:]}
    res = json.loads(lines[-1])
    clock = np.asarray(res["clock"])
    # Impacts: runs of element boundaries where the clock stands still.
    still = np.flatnonzero(np.abs(np.diff(clock)) < 1e-9)
    starts = [int(i) for j, i in enumerate(still) if j == 0 or still[j - 1] != i - 1]
    x = res["x_final"]
    err = ball_error(times, speeds, clock[starts], x[3], x[0], x[1])
    return {
        "ok": True,
        "impacts": len(starts),
        "cpu_s": res["cpu_time_s"],
        "cpu_s_per_impact": res["cpu_time_s"] / max(len(starts), 1),
        "build_time_s": res["build_time_s"],
        "error": err,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=320)
    parser.add_argument("--intervals", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--nosnoc", action="store_true", help="also run nosnoc_py")
    parser.add_argument("--json", help="write the results to this file")
    args = parser.parse_args(argv)
    report = {
        "ball": case_ball(args.steps, args.repeats),
        "landing": case_landing(args.repeats),
        "ocp": case_ocp(args.repeats, args.intervals),
        "ball_ocp": case_ball_ocp(args.repeats),
    }
    if args.nosnoc:
        report["nosnoc_ball"] = case_nosnoc(args.steps)
    print(json.dumps(report, indent=2, default=float))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
