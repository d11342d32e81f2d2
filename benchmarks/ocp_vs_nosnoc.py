"""Optimal-control benchmark: fesd against the nosnoc_py yardstick on the sliding-mode OCP.

The lecture's sliding-mode OCP (identical data for both packages)::

    x = (q, v) in R^4, u in R^2,  q_i' = -sign(c_i(q)) + v_i,  v' = u
    c(q) = (q1 + 0.15 q2^2, 0.05 q1^3 + q2)
    x(0) = (2pi/3, pi/3, 0, 0),  q(4) = (-pi/6, -pi/4)
    -2 <= v <= 2,  -10 <= u <= 10,  minimize int_0^4 u'u + v'v dt

is solved with 6 piecewise-constant control intervals by fesd (``fesd.Ocp``, public API)
and by nosnoc_py 0.2.0 (``NosnocModel`` + ``NosnocOcp`` + ``NosnocSolver``, in its own
virtual environment, through ``nosnoc_ocp_runner.py``), on two discretisations:

* ``example grid``: Radau IIA n_s = 2, 6 finite elements per control interval (the grid of
  nosnoc_py's own examples/sliding_mode_ocp.py);
* ``lecture grid``: Radau IIA n_s = 3, 2 finite elements per control interval.

nosnoc runs twice per discretisation: with the options of its sliding-mode example
(``config=example``: DIFFERENTIAL IRK representation, HEURISTIC_MEAN step equilibration,
rho_h = 10) and with its NosnocOpts defaults (``config=default``: INTEGRAL, HEURISTIC_DELTA,
rho_h = 1); both with its default cross complementarity and homotopy, comp_tol = 1e-9.

For every run the table shows the wall time (best of R repeats of the solve, the one-time
build excluded), the build time and the first-call total, the cost, the complementarity
residual, the constraint violation, NLP solves and IPOPT iterations, and the terminal error
``max |q(4) - q_target|`` after *re-simulating* the optimal controls with fesd's own
simulator on a 40x finer grid (Radau IIA n_s = 4), the same re-simulation for both
packages; also the ratio nosnoc wall / fesd wall.

Usage::

    python benchmarks/ocp_vs_nosnoc.py [--repeats R] [--json out.json]
                                       [--resim-refine K] [--check-refine K2]

Set ``NOSNOC_PYTHON`` to an interpreter that already has nosnoc 0.2.0 to skip the venv.
The report goes to stdout, progress messages to stderr. The report layout, environment
details and CLI helpers shared with ``simulate_vs_nosnoc.py`` are in ``report.py``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

import fesd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from nosnoc_venv import NosnocRunError, run_nosnoc  # noqa: E402
from report import (  # noqa: E402
    Table,
    add_json_argument,
    add_repeats_argument,
    check_repeats,
    environment,
    fmt,
    header_lines,
    nosnoc_python,
    notes_lines,
    progress,
    write_json,
)

PROG = "ocp_vs_nosnoc"

DEFAULT_REPEATS = 3
OCP_RUNNER = Path(__file__).resolve().parent / "nosnoc_ocp_runner.py"

# ----------------------------------------------------------------------------- problem data

T_FINAL = 4.0
N_INTERVALS = 6
X0 = np.array([2.0 * math.pi / 3.0, math.pi / 3.0, 0.0, 0.0])
Q_TARGET = np.array([-math.pi / 6.0, -math.pi / 4.0])
U_MAX = 10.0
V_MAX = 2.0
C_A = 0.15  # c1 = q1 + C_A q2^2
C_B = 0.05  # c2 = C_B q1^3 + q2
COMP_TOL = 1e-9

#: Re-simulation: fesd.simulate, Radau IIA with this many stages and elements per step, on a
#: grid ``refine`` times finer than the control grid.
RESIM_STAGES = 4
RESIM_ELEMENTS = 2
RESIM_REFINE = 40
CHECK_REFINE = 80
#: The re-simulated terminal error counts as grid-converged when K and K2 agree this well.
RESIM_AGREEMENT = 1e-9


def problem_data() -> dict[str, Any]:
    """The OCP data above as JSON values (sent to the nosnoc runner, written to --json)."""
    return {
        "t_final": T_FINAL,
        "x0": X0.tolist(),
        "q_target": Q_TARGET.tolist(),
        "u_max": U_MAX,
        "v_max": V_MAX,
        "c_a": C_A,
        "c_b": C_B,
    }


@dataclass(frozen=True)
class Case:
    """One discretisation both packages use: Radau IIA, n_s stages, n_fe elements/interval."""

    name: str
    n_s: int
    n_fe: int
    scheme: str = "radau_iia"
    n_intervals: int = N_INTERVALS

    def describe(self) -> str:
        return (
            f"{self.scheme} n_s={self.n_s}, {self.n_intervals} control intervals x "
            f"{self.n_fe} finite elements, T={T_FINAL:g}, comp_tol={COMP_TOL:.0e}"
        )


CASES = (
    Case("example grid", n_s=2, n_fe=6),
    Case("lecture grid", n_s=3, n_fe=2),
)
#: nosnoc configurations (runner spec value, label).
NOSNOC_CONFIGS = (
    ("example", "example (HEURISTIC_MEAN)"),
    ("default", "default (HEURISTIC_DELTA)"),
)


@dataclass
class Row:
    """One line of the table: one package (and configuration) on one case."""

    package: str
    config: str
    ok: bool
    status: str
    wall_s: float | None = None
    build_s: float | None = None
    first_call_s: float | None = None
    solve_times_s: list[float] = field(default_factory=list)
    cost: float | None = None
    comp_own: float | None = None
    comp_min: float | None = None
    violation: float | None = None
    nlp_solves: int | None = None
    branch_nlps: int | None = None
    ipopt_iterations: int | None = None
    counts_consistent: bool | None = None
    terminal_error_nlp: float | None = None
    u: list[list[float]] = field(default_factory=list)
    x_stage_boundaries: list[list[float]] = field(default_factory=list)
    resim: dict[str, Any] = field(default_factory=dict)
    resim_check: dict[str, Any] = field(default_factory=dict)
    ratio: float | None = None
    details: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------------------- fesd side


def sliding_mode_model() -> tuple[fesd.FilippovModel, ca.SX, ca.SX, ca.SX]:
    q, v, u = ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("u", 2)
    x = ca.vertcat(q, v)
    c1 = q[0] + C_A * q[1] ** 2
    c2 = C_B * q[0] ** 3 + q[1]
    e1, e2 = ca.DM([1, 0, 0, 0]), ca.DM([0, 1, 0, 0])
    model = fesd.FilippovModel(
        x, u=u, subsystems=[(c1, [-e1, e1]), (c2, [-e2, e2])], f0=ca.vertcat(v, u)
    )
    return model, q, v, u


def sliding_mode_ocp(case: Case) -> fesd.Ocp:
    model, q, v, u = sliding_mode_model()
    ocp = fesd.Ocp(
        model,
        t_final=T_FINAL,
        n_intervals=case.n_intervals,
        n_elements=case.n_fe,
        scheme=case.scheme,
        n_stages=case.n_s,
    )
    ocp.minimize(ocp.integral(ca.sumsqr(u) + ca.sumsqr(v)))
    ocp.subject_to(ocp.at_t0(model.x) == X0)
    ocp.subject_to(ocp.bounded(-V_MAX, v, V_MAX))
    ocp.subject_to(ocp.bounded(-U_MAX, u, U_MAX))
    ocp.subject_to(ocp.at_tf(q) == Q_TARGET)
    return ocp


class BranchNlpCounter:
    """Counts fesd's branch NLPs (the polishing IPOPT solves), which ``OcpResult.nlp_stats``
    does not list, by wrapping ``fesd.mpcc.BranchNlp.solve`` while active."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, int]] = []
        self.available = False
        self._cls: Any = None
        self._orig: Any = None

    def __enter__(self) -> BranchNlpCounter:
        cls = getattr(getattr(fesd, "mpcc", None), "BranchNlp", None)
        if cls is None or not callable(getattr(cls, "solve", None)):
            return self
        self._cls, self._orig, self.available = cls, cls.solve, True
        orig, calls = cls.solve, self.calls

        def solve(inner: Any, *args: Any, **kwargs: Any) -> Any:
            out = orig(inner, *args, **kwargs)
            if isinstance(out, tuple) and len(out) >= 3:
                calls.append((str(out[1]), int(out[2])))
            else:
                calls.append(("unknown", 0))
            return out

        cls.solve = solve
        return self

    def __exit__(self, *exc: object) -> None:
        if self._cls is not None:
            self._cls.solve = self._orig

    def reset(self) -> None:
        self.calls.clear()


def stage_boundary_states(t: np.ndarray, x: np.ndarray, t_final: float, n: int) -> np.ndarray:
    """States at the control-interval boundaries, picked from element-boundary data."""
    out = []
    for t_k in np.linspace(0.0, t_final, n + 1):
        i = int(np.argmin(np.abs(t - t_k)))
        if abs(t[i] - t_k) > 1e-8:
            raise RuntimeError(f"no element boundary at t = {t_k} (nearest {t[i]})")
        out.append(x[i])
    return np.asarray(out, dtype=float)


def run_fesd(case: Case, repeats: int) -> Row:
    """Build once (on the first solve), solve ``repeats`` times; best solve time."""
    ocp = sliding_mode_ocp(case)
    results, branch_logs = [], []
    first_call = math.nan
    with BranchNlpCounter() as counter:
        for i in range(repeats):
            counter.reset()
            t0 = time.perf_counter()
            res = ocp.solve(comp_tol=COMP_TOL)
            elapsed = time.perf_counter() - t0
            if i == 0:
                first_call = elapsed
            results.append(res)
            branch_logs.append(list(counter.calls))
    res = results[-1]
    branch = branch_logs[-1]
    counts = {
        (len(r.nlp_stats), sum(s.iterations for s in r.nlp_stats), tuple(b))
        for r, b in zip(results, branch_logs, strict=True)
    }
    ipopt_it = sum(int(s.iterations) for s in res.nlp_stats) + sum(n for _, n in branch)
    status = f"{res.status}: {res.message}" + ("" if res.polished else " (not polished)")
    x_b = stage_boundary_states(res.t, res.x, res.t_final, case.n_intervals)
    return Row(
        package="fesd",
        config="exact step eq.",
        ok=res.success,
        status=status,
        wall_s=min(r.solve_time for r in results),
        build_s=res.build_time,
        first_call_s=first_call,
        solve_times_s=[r.solve_time for r in results],
        cost=res.cost,
        comp_own=res.comp_residual,
        comp_min=res.comp_residual,
        violation=res.constraint_violation,
        nlp_solves=len(res.nlp_stats) + len(branch),
        branch_nlps=len(branch) if counter.available else None,
        ipopt_iterations=ipopt_it,
        counts_consistent=len(counts) == 1,
        terminal_error_nlp=float(np.max(np.abs(res.x[-1][:2] - Q_TARGET))),
        u=np.asarray(res.u, dtype=float).tolist(),
        x_stage_boundaries=x_b.tolist(),
        details={
            "polished": res.polished,
            "message": res.message,
            "homotopy_nlps": [
                {"sigma": s.sigma, "iterations": s.iterations, "status": s.status}
                for s in res.nlp_stats
            ],
            "branch_nlps": [{"status": s, "iterations": n} for s, n in branch],
            "branch_nlps_counted": counter.available,
            "switch_times": np.asarray(res.switch_times, dtype=float).tolist(),
            "h_min": float(np.min(res.h)),
        },
    )


# ----------------------------------------------------------------------------- nosnoc side


def run_nosnoc_case(case: Case, config: str, label: str, repeats: int, python: Path) -> Row:
    spec = {
        "config": config,
        "scheme": case.scheme,
        "n_s": case.n_s,
        "n_fe": case.n_fe,
        "n_stages": case.n_intervals,
        "comp_tol": COMP_TOL,
        "repeats": repeats,
        **problem_data(),
    }
    try:
        raw = run_nosnoc(spec, python, runner=OCP_RUNNER)
    except NosnocRunError as err:
        row = Row("nosnoc", label, False, f"error: {str(err).splitlines()[0]}")
        row.details = {"error": str(err)}
        return row
    x_b = np.asarray(raw["x_stage_boundaries"], dtype=float)
    if not np.allclose(x_b[0], X0, rtol=0, atol=1e-14):
        raise RuntimeError(f"nosnoc runner used x0 = {x_b[0]}, expected {X0}")
    failed = [
        s
        for s in raw["ipopt_statuses"]
        if s not in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    ]
    ok = raw["status"] == "SUCCESS" and raw["comp_residual_nosnoc"] <= COMP_TOL
    status = f"{raw['status']}" + (f", {len(failed)} IPOPT call(s) not converged" if failed else "")
    return Row(
        package="nosnoc",
        config=label,
        ok=ok,
        status=status,
        wall_s=float(raw["wall_time_s"]),
        build_s=float(raw["build_time_s"]),
        first_call_s=float(raw["first_call_total_s"]),
        solve_times_s=[float(t) for t in raw["solve_times_s"]],
        cost=float(raw["cost"]),
        comp_own=float(raw["comp_residual_nosnoc"]),
        comp_min=float(raw["comp_residual_min_pairwise"]),
        violation=float(raw["constraint_violation"]),
        nlp_solves=int(raw["nlp_solves"]),
        branch_nlps=0,
        ipopt_iterations=int(raw["ipopt_iterations"]),
        counts_consistent=bool(raw["counts_consistent_across_repeats"]),
        terminal_error_nlp=float(raw["terminal_error_nlp"]),
        u=[[float(v) for v in u_k] for u_k in raw["u"]],
        x_stage_boundaries=x_b.tolist(),
        details=raw,
    )


# ----------------------------------------------------------------------------- re-simulation


def resimulate(model: fesd.FilippovModel, u: np.ndarray, refine: int) -> dict[str, Any]:
    """Simulate the piecewise-constant controls ``u`` with fesd on a ``refine``x finer grid."""
    u = np.asarray(u, dtype=float)
    n = len(u)
    t0 = time.perf_counter()
    sim = fesd.simulate(
        model,
        X0,
        T_FINAL,
        n * refine,
        u=np.repeat(u, refine, axis=0),
        scheme="radau_iia",
        n_stages=RESIM_STAGES,
        n_elements=RESIM_ELEMENTS,
        comp_tol=COMP_TOL,
    )
    elapsed = time.perf_counter() - t0
    reached = bool(sim.success and math.isclose(sim.t[-1], T_FINAL, rel_tol=1e-9))
    out: dict[str, Any] = {
        "refine": refine,
        "ok": reached,
        "status": sim.status,
        "message": sim.message,
        "t_reached": float(sim.t[-1]),
        "x_final": np.asarray(sim.x[-1], dtype=float).tolist(),
        "time_s": elapsed,
        "nlp_solves": int(sim.nlp_solves),
        "switch_times": np.asarray(sim.switch_times, dtype=float).tolist(),
        "terminal_error": None,
        "cost": None,
        "x_stage_boundaries": None,
    }
    if reached:
        out["terminal_error"] = float(np.max(np.abs(sim.x[-1][:2] - Q_TARGET)))
        out["x_stage_boundaries"] = stage_boundary_states(sim.t, sim.x, T_FINAL, n).tolist()
        # int u'u + v'v dt of the re-simulated trajectory, by the simulator's quadrature
        b = np.asarray(fesd.tableau("radau_iia", RESIM_STAGES).b, dtype=float)
        v_stages = np.asarray(sim.x_stages, dtype=float)[:, :, 2:]
        int_vv = float(np.sum(np.asarray(sim.h) * (np.sum(v_stages**2, axis=2) @ b)))
        int_uu = float(np.sum(u**2) * T_FINAL / n)
        out["cost"] = int_uu + int_vv
    return out


def add_resimulations(rows: list[Row], model: fesd.FilippovModel, refine: int, check: int):
    for row in rows:
        if not row.u:
            continue
        progress(PROG, f"  re-simulating {row.package} {row.config} (x{refine})")
        row.resim = resimulate(model, np.asarray(row.u), refine)
        if row.resim["ok"] and row.x_stage_boundaries:
            dev = np.asarray(row.x_stage_boundaries) - np.asarray(row.resim["x_stage_boundaries"])
            row.resim["max_dev_stage_boundaries"] = float(np.max(np.abs(dev)))
        if check:
            progress(PROG, f"  re-simulating {row.package} {row.config} (x{check}, check)")
            row.resim_check = resimulate(model, np.asarray(row.u), check)


# ----------------------------------------------------------------------------- report


TABLE = Table(
    ("package", "<", 6),
    ("configuration", "<", 25),
    ("wall s", ">", 7),
    ("build s", ">", 7),
    ("1st s", ">", 6),
    ("cost", ">", 9),
    ("comp own", ">", 8),
    ("comp min", ">", 8),
    ("viol", ">", 7),
    ("NLPs", ">", 5),
    ("IPOPT it", ">", 8),
    ("resim err", ">", 9),
    ("check err", ">", 9),
    ("resim cost", ">", 10),
    ("nosnoc/fesd", ">", 11),
)


def _resim_cell(resim: dict[str, Any]) -> str:
    if not resim:
        return "-"
    if not resim["ok"]:
        return f"fail@{resim['t_reached']:.2f}"
    return f"{resim['terminal_error']:.1e}"


def format_row(row: Row) -> str:
    nlps = "n/a" if row.nlp_solves is None else str(row.nlp_solves)
    if row.branch_nlps:
        nlps = f"{row.nlp_solves - row.branch_nlps}+{row.branch_nlps}"
    ratio = "-" if row.ratio is None else f"{row.ratio:.2f}x"
    cells = [
        row.package,
        row.config,
        fmt(row.wall_s, ".3f"),
        fmt(row.build_s, ".3f"),
        fmt(row.first_call_s, ".2f"),
        fmt(row.cost, ".5f"),
        fmt(row.comp_own, ".1e"),
        fmt(row.comp_min, ".1e"),
        fmt(row.violation, ".0e"),
        nlps,
        fmt(row.ipopt_iterations, "d"),
        _resim_cell(row.resim),
        _resim_cell(row.resim_check),
        fmt(row.resim.get("cost") if row.resim else None, ".5f"),
        ratio,
    ]
    return TABLE.line(cells)


def _flags(row: Row) -> list[str]:
    out = []
    name = f"{row.package} {row.config}"
    if not row.ok:
        out.append(f"  ! {name}: {row.status}")
    elif row.package == "fesd" and not row.details.get("polished"):
        out.append(f"  ! {name}: {row.status}")
    if row.violation is not None and row.violation > 1e-6:
        out.append(f"  ! {name}: constraint violation {row.violation:.2e} at the returned point")
    if row.counts_consistent is False:
        out.append(f"  ! {name}: NLP/IPOPT counts differ between repeats")
    for label, resim in (("re-simulation", row.resim), ("check re-simulation", row.resim_check)):
        if resim and not resim["ok"]:
            out.append(f"  ! {name}: {label} x{resim['refine']} failed: {resim['message']}")
    return out


def first_nosnoc_result(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """The raw result of the first successful nosnoc run, ``{}`` if there is none."""
    return next((r.details for c in cases for r in c["rows"] if r.package == "nosnoc" and r.ok), {})


def report(env: dict[str, Any], cases: list[dict[str, Any]], args: argparse.Namespace) -> str:
    title = "fesd vs nosnoc_py: sliding-mode optimal control benchmark"
    out = header_lines(title, env, args.repeats, show_load=True)
    out += [
        f"resim   fesd.simulate radau_iia n_s={RESIM_STAGES}, {RESIM_ELEMENTS} elements/step, "
        f"{args.resim_refine} (check: {args.check_refine or '-'}) steps per control interval",
        "",
    ]
    for c in cases:
        case = Case(**c["case"])
        out.append(f"{case.name}: {case.describe()}")
        out.extend(TABLE.header())
        out.extend(format_row(r) for r in c["rows"])
        for r in c["rows"]:
            out.extend(_flags(r))
        out.append("")

    out.append("speed ratio nosnoc wall / fesd wall (> 1: fesd faster):")
    for c in cases:
        for r in c["rows"]:
            if r.package == "nosnoc":
                valid = r.ok and c["rows"][0].ok
                flag = "" if valid else "  (a run failed: not like-for-like)"
                out.append(
                    f"  {c['case']['name']:<13} nosnoc {r.config:<26} {fmt(r.ratio, '.2f')}x{flag}"
                )
    out.append("")
    out.extend(controls_section(cases))
    out.append("")
    out.extend(notes(cases, args))
    return "\n".join(out)


def controls_section(cases: list[dict[str, Any]]) -> list[str]:
    out = ["optimal controls u_k = (u1, u2) per control interval"]
    for c in cases:
        out.append(f"  {c['case']['name']}:")
        ref = np.asarray(c["rows"][0].u) if c["rows"][0].u else None
        for r in c["rows"]:
            if not r.u:
                continue
            u = np.asarray(r.u)
            cells = " ".join(f"({a:+.4f},{b:+.4f})" for a, b in u)
            diff = ""
            if ref is not None and r.package != "fesd":
                diff = f"  max|du| vs fesd {np.max(np.abs(u - ref)):.1e}"
            out.append(f"    {r.package:<6} {r.config:<26} {cells}{diff}")
    return out


def notes(cases: list[dict[str, Any]], args: argparse.Namespace) -> list[str]:
    eff = first_nosnoc_result(cases).get("settings_effective", {})
    nosnoc_homotopy = (
        f"sigma_0={eff.get('sigma_0')}, slope {eff.get('homotopy_update_slope')} "
        f"({eff.get('homotopy_update_rule')}), at most {eff.get('max_iter_homotopy')} NLPs, "
        f"cross complementarity {eff.get('cross_comp_mode')}, {eff.get('mpcc_mode')}, IPOPT "
        f"tol {fmt(eff.get('ipopt', {}).get('tol'), '.0e')}"
        if eff
        else "unknown (no successful nosnoc run)"
    )
    h = fesd.HomotopyOptions()
    check_lines = []
    for c in cases:
        for r in c["rows"]:
            a, b = r.resim, r.resim_check
            if not a or not b:
                continue
            name = f"{c['case']['name']} {r.package} {r.config.split(' ')[0]}"
            if a["ok"] and b["ok"]:
                d = abs(a["terminal_error"] - b["terminal_error"])
                dq = float(np.max(np.abs(np.subtract(a["x_final"][:2], b["x_final"][:2]))))
                verdict = "agree" if max(d, dq) <= RESIM_AGREEMENT else "do NOT agree"
                check_lines.append(
                    f"{name}: |err_{a['refine']} - err_{b['refine']}| = {d:.1e}, "
                    f"max|q_{a['refine']}(4) - q_{b['refine']}(4)| = {dq:.1e} ({verdict} "
                    f"to {RESIM_AGREEMENT:.0e})"
                )
            else:
                check_lines.append(
                    f"{name}: x{a['refine']} {'ok' if a['ok'] else 'failed'}, "
                    f"x{b['refine']} {'ok' if b['ok'] else 'failed'}"
                )
    dev_lines = [
        f"{c['case']['name']} {r.package} {r.config.split(' ')[0]}: "
        f"{r.resim['max_dev_stage_boundaries']:.1e}"
        for c in cases
        for r in c["rows"]
        if r.resim.get("max_dev_stage_boundaries") is not None
    ]
    bullets = [
        "Compared: the same OCP data (dynamics, c(q), x(0), target, bounds, cost, T = 4, six "
        "piecewise-constant controls), the same IRK scheme, stages and finite elements per "
        "control interval, comp_tol = 1e-9. Both packages transcribe the whole horizon into "
        "one MPCC and solve it by a Scholtes relaxation homotopy with IPOPT (via CasADi). nosnoc "
        "gets the model as two Filippov subsystems (lists c = [c1, c2], S = [[[1],[-1]]]*2, "
        "F = [[-e1, e1], [-e2, e2]]) plus the smooth part f_0 = (v, u), exactly as fesd's "
        "FilippovModel(subsystems=..., f0=...).",
        f"wall s: best of {args.repeats} repeat(s) of the solve only. fesd: ocp.solve() called "
        "repeatedly on the same Ocp (its transcription is built in the first call and cached; "
        "the first call also creates the IPOPT solver objects inside its solve_time, so with "
        "R >= 2 the best is a warm call); build s = OcpResult.build_time; 1st s = first "
        "ocp.solve() call in total. nosnoc: NosnocSolver(opts, model, ocp) once (= build s), "
        "then solver.solve() R times; 1st s = build + first solve. Timed inside each process "
        "with perf_counter; runs are sequential.",
        "cost: int u'u + v'v dt as written, by each package's own RK quadrature on its own "
        "grid (for nosnoc without its step-equilibration penalty, which is in the JSON as "
        "step_equilibration_penalty). resim cost: the same integral along the re-simulated "
        "trajectory (u'u exact, v'v by the simulator's quadrature) - a common yardstick.",
        "comp own: each package's own complementarity measure at the returned point: fesd's "
        "max_i min(|G_i|, |H_i|) of its exact MPCC; nosnoc's comp_res = max over the "
        "cross-complementarity PRODUCTS theta*lambda. comp min: max_i min(|G_i|, |H_i|) "
        "recomputed for nosnoc from its theta/lambda pairs (for fesd the same as comp own). "
        "Because nosnoc stops when the products are <= comp_tol, its min-based residual is "
        "typically ~sqrt-level larger; fesd's test (min <= 1e-9) is the stricter one and makes "
        "its homotopy run down to smaller sigma.",
        "viol: largest constraint violation at the returned point. fesd: OcpResult."
        "constraint_violation of its exact problem, which includes the exact step-equilibration "
        "rows eta*(h_n+1 - h_n) = 0 (imposed only by the final branch NLP; an unpolished "
        "homotopy point does not satisfy them). nosnoc: its NLP's g (its step equilibration is "
        "a cost penalty, so nothing comparable is checked).",
        "NLPs / IPOPT it: IPOPT solves and their iterations in the (last) solve. fesd 'a+b' = "
        "a homotopy NLPs + b branch (polishing) NLPs; the branch NLPs are counted by wrapping "
        "fesd.mpcc.BranchNlp.solve, since OcpResult.nlp_stats lists only the homotopy. fesd "
        f"homotopy: {h.relaxation}, sigma_0={h.sigma_0}, kappa={h.kappa}, stop at comp_tol, at "
        f"most {h.max_homotopy_iter} NLPs, IPOPT tol {h.nlp_tol}. nosnoc homotopy: "
        f"{nosnoc_homotopy}.",
        "nosnoc configurations: 'example' = the options of nosnoc_py's own "
        "examples/sliding_mode_ocp.py (IrkRepresentation.DIFFERENTIAL, StepEquilibrationMode."
        "HEURISTIC_MEAN with rho_h = 10, homotopy slope 0.1); 'default' = NosnocOpts defaults "
        "(INTEGRAL, HEURISTIC_DELTA, rho_h = 1). Both use nosnoc's default cross "
        "complementarity SUM_LAMBDAS_COMPLEMENT_WITH_EVERY_THETA and default homotopy. The "
        "example itself differs from this problem (its c2 = q2 - 0.05 q1^3, cost v'v only, "
        "and u entered in both subsystems' fields, i.e. v' = 2u); here the lecture's data "
        "are used for both packages. With DIFFERENTIAL, nosnoc bounds v only at finite-element "
        "ends; fesd and nosnoc INTEGRAL bound every stage value too.",
        f"resim err: max|q(4) - q_target| after re-simulating each package's optimal controls "
        f"with fesd.simulate (radau_iia, n_s={RESIM_STAGES}, {RESIM_ELEMENTS} elements per "
        f"step, {args.resim_refine} steps per control interval, comp_tol 1e-9), identical for "
        f"both packages. check err: the same with {args.check_refine or '-'} steps per "
        "interval. 'fail@t' = the re-simulation stopped at time t (a failed step).",
        "Grid check of the re-simulation: " + ("; ".join(check_lines) or "not run") + ".",
        "Max deviation between each package's own state at the 7 control-interval boundaries "
        "and the re-simulated one (consistency of the two models): "
        + ("; ".join(dev_lines) or "n/a")
        + ".",
        "nosnoc_py 0.2.0 is a yardstick only: it is not a dependency of fesd; it runs in its "
        "own virtual environment in a subprocess (benchmarks/nosnoc_ocp_runner.py) with the "
        "settings above, not tuned for speed. Timings are wall-clock on a shared machine and "
        "vary between runs.",
    ]
    return notes_lines(bullets)


# ----------------------------------------------------------------------------- CLI


def run_case(case: Case, args: argparse.Namespace, python: Path) -> dict[str, Any]:
    progress(PROG, f"{case.name}: fesd ({args.repeats} repeats)")
    rows = [run_fesd(case, args.repeats)]
    for config, label in NOSNOC_CONFIGS:
        progress(PROG, f"{case.name}: nosnoc {label} ({args.repeats} repeats)")
        rows.append(run_nosnoc_case(case, config, label, args.repeats, python))
    fesd_wall = rows[0].wall_s
    for row in rows[1:]:
        if row.wall_s is not None and fesd_wall:
            row.ratio = row.wall_s / fesd_wall
    model, *_ = sliding_mode_model()
    add_resimulations(rows, model, args.resim_refine, args.check_refine)
    return {"case": asdict(case), "rows": rows}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="Solve the lecture's sliding-mode OCP with fesd and with nosnoc_py "
        "(yardstick) and print a side-by-side table.",
    )
    add_repeats_argument(
        parser,
        DEFAULT_REPEATS,
        f"solves per run, the best time is reported (default {DEFAULT_REPEATS})",
    )
    parser.add_argument(
        "--resim-refine",
        type=int,
        default=RESIM_REFINE,
        help=f"re-simulation steps per control interval (default {RESIM_REFINE})",
    )
    parser.add_argument(
        "--check-refine",
        type=int,
        default=CHECK_REFINE,
        help=f"steps per control interval of the check re-simulation, 0 = skip "
        f"(default {CHECK_REFINE})",
    )
    add_json_argument(parser)
    args = parser.parse_args(argv)
    check_repeats(parser, args.repeats)
    if args.resim_refine < 1 or args.check_refine < 0:
        parser.error("--resim-refine must be >= 1 and --check-refine >= 0")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    python = nosnoc_python(PROG)
    if python is None:
        return 2
    cases = [run_case(case, args, python) for case in CASES]
    env = environment(python, first_nosnoc_result(cases))
    print(report(env, cases, args))
    if args.json is not None:
        payload = {
            "environment": env,
            "repeats": args.repeats,
            "resim": {
                "stages": RESIM_STAGES,
                "elements": RESIM_ELEMENTS,
                "refine": args.resim_refine,
                "check_refine": args.check_refine,
            },
            "problem": {**problem_data(), "n_intervals": N_INTERVALS, "comp_tol": COMP_TOL},
            "cases": cases,
        }
        write_json(PROG, args.json, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
