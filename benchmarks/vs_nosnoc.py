"""fesd against the nosnoc_py yardstick: ``vs_nosnoc.py simulate`` and ``vs_nosnoc.py ocp``.

``simulate``: the spiral, sliding and crossing systems of ``fesd.systems``, same IRK
scheme, stages, elements and steps for both packages, errors against the exact solutions.
``ocp``: the sliding-mode OCP of ``fesd.gallery.ocp_examples`` on two grids, both packages'
optimal controls judged by ``fesd.gallery.ocp_examples.reference_resimulate``.

nosnoc_py 0.2.0 runs in its own interpreter (``NOSNOC_PYTHON`` or ``benchmarks/.nosnoc-venv``,
made by the two commands in benchmarks/README.md) through ``nosnoc_runner.py``, whose spec
field ``mode`` is ``simulate`` or ``ocp``: one JSON spec in on stdin, one JSON result out.
What every column means, and how both packages are set up, is in benchmarks/README.md.

Usage::

    python benchmarks/vs_nosnoc.py simulate [--repeats R] [--quick] [--cases spiral,sliding]
                                            [--json out.json]
    python benchmarks/vs_nosnoc.py ocp [--repeats R] [--check-tol TOL] [--json out.json]
    python benchmarks/vs_nosnoc.py ocp --sweep [--sizes 6 12 24 48 96] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import textwrap
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

import fesd
from fesd import DiscretizationOptions, HomotopyOptions
from fesd.gallery import ocp_examples
from fesd.gallery.ocp_examples import C_A, C_B, Q_TARGET, T_FINAL, U_MAX, V_MAX, X0
from fesd.optimal_control import default_solver
from fesd.systems import Benchmark, system

sys.path.insert(0, str(Path(__file__).resolve().parent))
from runner_common import jsonable  # noqa: E402  (stdlib/numpy/casadi only, no nosnoc)

PROG = "vs_nosnoc"
#: Width of the wrapped bullets of the notes section.
NOTES_WIDTH = 92

# ----------------------------------------------------------------------------- the peer

BENCHMARKS_DIR = Path(__file__).resolve().parent
DEFAULT_VENV = BENCHMARKS_DIR / ".nosnoc-venv"
RUNNER = BENCHMARKS_DIR / "nosnoc_runner.py"
NOSNOC_VERSION = "0.2.0"
#: The two commands that create the default environment (run from the repository root).
SETUP = (
    "python3 -m venv benchmarks/.nosnoc-venv\n"
    "benchmarks/.nosnoc-venv/bin/pip install "
    f"nosnoc=={NOSNOC_VERSION} casadi numpy scipy matplotlib"
)
ENV_OVERRIDE = "NOSNOC_PYTHON"
DEFAULT_TIMEOUT_S = 1800.0

_CHECK = (
    "import importlib.metadata as m, nosnoc, casadi, numpy; "
    f"assert m.version('nosnoc') == {NOSNOC_VERSION!r}, m.version('nosnoc')"
)


class NosnocRunError(RuntimeError):
    """The nosnoc environment is unusable or a nosnoc run failed."""


def _isolated_env() -> dict[str, str]:
    """Environment for the child interpreter without this interpreter's path settings."""
    env = dict(os.environ)
    for key in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP"):
        env.pop(key, None)
    env["PYTHONNOUSERSITE"] = "1"
    return env


def venv_python(venv: Path) -> Path:
    """Path of the python executable inside ``venv``."""
    if os.name == "nt":
        return venv / "Scripts" / "python.exe"
    return venv / "bin" / "python"


def has_nosnoc(python: Path) -> bool:
    """True if ``python`` can import nosnoc (version 0.2.0), casadi and numpy."""
    if not Path(python).exists():
        return False
    try:
        proc = subprocess.run(
            [str(python), "-c", _CHECK],
            capture_output=True,
            text=True,
            timeout=300,
            env=_isolated_env(),
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


def find_nosnoc_python(path: Path = DEFAULT_VENV) -> Path:
    """The python executable that has nosnoc 0.2.0: ``NOSNOC_PYTHON`` if set, else the venv
    at ``path``. Nothing is installed here; `SETUP` is the command that makes the venv."""
    override = os.environ.get(ENV_OVERRIDE)
    python = Path(override) if override else venv_python(Path(path))
    if not has_nosnoc(python):
        where = f"{ENV_OVERRIDE}={override}" if override else str(python)
        raise NosnocRunError(
            f"{where} cannot import nosnoc=={NOSNOC_VERSION}, casadi, numpy; create the "
            f"environment with\n{SETUP}\nor set {ENV_OVERRIDE} to an interpreter that has them"
        )
    return python


def run_nosnoc(
    spec: dict[str, Any],
    python: Path | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
) -> dict[str, Any]:
    """Run ``nosnoc_runner.py`` on ``spec`` with ``python`` and return its JSON result.

    The spec is sent as JSON on stdin; the runner prints one JSON object on stdout (nosnoc's
    own output goes to stderr). The spec's ``mode`` (``"simulate"`` or ``"ocp"``) selects
    what the runner does. ``python`` defaults to ``find_nosnoc_python()``. Raises
    ``NosnocRunError`` on timeout, a non-zero exit status or a result with ``ok`` false.
    """
    if python is None:
        python = find_nosnoc_python()
    try:
        proc = subprocess.run(
            [str(python), str(RUNNER)],
            input=json.dumps(spec),
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=_isolated_env(),
        )
    except subprocess.TimeoutExpired as err:
        raise NosnocRunError(f"nosnoc run timed out after {timeout_s} s: {spec}") from err

    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    try:
        result = json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        result = None
    if proc.returncode != 0 or not isinstance(result, dict) or not result.get("ok"):
        detail = result.get("error") if isinstance(result, dict) else proc.stdout[-2000:]
        raise NosnocRunError(
            f"nosnoc run failed (exit status {proc.returncode}) for spec {spec}: {detail}\n"
            f"--- stderr (tail) ---\n{proc.stderr[-4000:]}"
        )
    return result


# ----------------------------------------------------------------------------- shared report


def progress(prog: str, message: str) -> None:
    """Print a progress message of script ``prog`` to stderr."""
    print(f"[{prog}] {message}", file=sys.stderr, flush=True)


def nosnoc_python(prog: str) -> Path | None:
    """The nosnoc interpreter (``find_nosnoc_python``), or None after printing why not."""
    progress(prog, "checking the nosnoc environment")
    try:
        return find_nosnoc_python()
    except NosnocRunError as err:
        print(f"{prog}: no usable nosnoc environment: {err}", file=sys.stderr)
        return None


def machine_info() -> dict[str, Any]:
    """CPU count (total and available), CPU model, platform and load average."""
    info: dict[str, Any] = {
        "nproc": os.cpu_count(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu": platform.processor() or "unknown",
    }
    if hasattr(os, "sched_getaffinity"):
        info["nproc_available"] = len(os.sched_getaffinity(0))
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    if hasattr(os, "getloadavg"):
        info["loadavg"] = [round(x, 2) for x in os.getloadavg()]
    return info


def environment(nosnoc_python: Path, raw: dict[str, Any]) -> dict[str, Any]:
    """Versions of fesd's and nosnoc's environments, the machine and the date.

    ``raw`` is one result of a nosnoc runner (its version fields), or ``{}`` if there was
    no successful run; the nosnoc versions are then ``"unknown"``.
    """
    return {
        "fesd_version": fesd.__version__,
        "casadi_version": ca.__version__,
        "numpy_version": np.__version__,
        "python_version": platform.python_version(),
        "python_executable": sys.executable,
        "nosnoc_version": raw.get("nosnoc_version", "unknown"),
        "nosnoc_casadi_version": raw.get("casadi_version", "unknown"),
        "nosnoc_numpy_version": raw.get("numpy_version", "unknown"),
        "nosnoc_python_version": raw.get("python_version", "unknown"),
        "nosnoc_python_executable": str(nosnoc_python),
        "machine": machine_info(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


# ----------------------------------------------------------------------------- report


def fmt(value: float | None, spec: str, missing: str = "n/a") -> str:
    """``format(value, spec)``, or ``missing`` when the value is None."""
    return missing if value is None else format(value, spec)


def header_lines(
    title: str, env: dict[str, Any], repeats: int, show_load: bool = False
) -> list[str]:
    """The report's title (underlined), versions, machine and timing lines.

    ``show_load`` appends the load average to the machine line.
    """
    m = env["machine"]
    nproc = f"{m['nproc']}" + (
        f" ({m['nproc_available']} available)"
        if m.get("nproc_available") not in (None, m["nproc"])
        else ""
    )
    load = ""
    if show_load and m.get("loadavg"):
        load = ", load avg " + "/".join(str(x) for x in m["loadavg"])
    return [
        title,
        "=" * len(title),
        f"fesd    {env['fesd_version']:<8} casadi {env['casadi_version']:<7} "
        f"numpy {env['numpy_version']:<7} python {env['python_version']}",
        f"nosnoc  {env['nosnoc_version']:<8} casadi {env['nosnoc_casadi_version']:<7} "
        f"numpy {env['nosnoc_numpy_version']:<7} python {env['nosnoc_python_version']}"
        f"  ({env['nosnoc_python_executable']})",
        f"machine nproc {nproc}, {m['cpu']}, {m['platform']}{load}",
        f"timing  best of {repeats} repeat(s); {env['date']}",
    ]


class Table:
    """A fixed-width text table; each column is ``(title, alignment "<" or ">", width)``."""

    def __init__(self, *columns: tuple[str, str, int]) -> None:
        self.columns = columns

    def line(self, cells: Sequence[str]) -> str:
        """One row: the cells aligned and padded to their columns, two spaces apart."""
        return "  ".join(
            format(c, f"{a}{w}") for c, (_, a, w) in zip(cells, self.columns, strict=True)
        )

    def header(self) -> list[str]:
        """The column titles and a rule of dashes under them."""
        titles = self.line([name for name, _, _ in self.columns])
        return [titles, "-" * len(titles)]


def notes_lines(bullets: Sequence[str]) -> list[str]:
    """The ``notes`` section: a heading and the bullets wrapped to ``NOTES_WIDTH``."""
    out = ["notes", "-----"]
    for text in bullets:
        out.extend(
            textwrap.wrap(text, width=NOTES_WIDTH, initial_indent="* ", subsequent_indent="  ")
        )
    return out


# ----------------------------------------------------------------------------- JSON and CLI


def write_json(prog: str, path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` as indented, strict JSON to ``path`` and say so on stderr."""
    path.write_text(json.dumps(jsonable(payload), indent=2, allow_nan=False) + "\n")
    progress(prog, f"wrote {path}")


# ----------------------------------------------------------------------------- simulate: problems

SIM_REPEATS = 5


@dataclass(frozen=True)
class SimCase:
    """One problem and the discretisation both packages use for it."""

    problem: str
    scheme: str
    n_s: int
    n_fe: int
    n_steps: int
    comp_tol: float = 1e-9

    def describe(self, t_final: float) -> str:
        return (
            f"{self.scheme} n_s={self.n_s}, n_fe={self.n_fe}, {self.n_steps} steps, "
            f"T={t_final:.6g}, comp_tol={self.comp_tol:.0e}"
        )


SIM_CASES: dict[str, SimCase] = {
    "spiral": SimCase("spiral", "radau_iia", n_s=3, n_fe=2, n_steps=30),
    "sliding": SimCase("sliding", "radau_iia", n_s=2, n_fe=2, n_steps=10),
    "crossing": SimCase("crossing", "radau_iia", n_s=2, n_fe=2, n_steps=10),
}
QUICK_CASES = ("spiral", "sliding")

#: nosnoc step-equilibration modes that are run: (runner spec value, label in the table).
#: The last one is the reference of the speed ratio.
NOSNOC_MODES = (
    ("exact", "exact (DIRECT)"),
    ("default", "default (HEURISTIC_DELTA)"),
)
RATIO_MODE = "default"


@dataclass
class SimRow:
    """One line of the table: one package (and mode) on one case."""

    package: str
    mode: str
    ok: bool
    status: str
    steps_run: int
    n_steps: int
    ms_per_step: float | None = None
    build_ms: float | None = None
    error_x: float | None = None
    error_switch: float | None = None
    switches_found: int | None = None
    switches_exact: int = 0
    calls_per_step: float | None = None
    ipopt_iterations: int | None = None
    failed_steps: int | None = None
    max_comp_residual: float | None = None
    counts_consistent: bool | None = None
    ratio: float | None = None
    ipopt_calls_per_step_list: list[int] = field(default_factory=list)
    switch_times: list[float] = field(default_factory=list)
    x_final: list[float] = field(default_factory=list)
    solve_times_s: list[float] = field(default_factory=list)
    build_times_s: list[float] = field(default_factory=list)
    message: str = ""


# ----------------------------------------------------------------------------- simulate: runs


def switch_time_error(found: np.ndarray, exact: np.ndarray) -> float | None:
    """Max over the exact switch times of the distance to the nearest detected one."""
    found, exact = np.asarray(found, float).ravel(), np.asarray(exact, float).ravel()
    if exact.size == 0:
        return 0.0 if found.size == 0 else None
    if found.size == 0:
        return None
    return float(max(np.min(np.abs(found - t)) for t in exact))


#: fesd's rows: `fesd.SimulationOptions.step_solver` and the label in the table. The
#: first is the reference of the speed ratio; "python" is the Newton loop in Python
#: (fesd before compiled step solves), for comparison in the same run.
FESD_STEP_SOLVERS = (("compiled", "exact, compiled step"), ("python", "exact, Newton in Python"))


def sim_fesd(
    case: SimCase, bench: Benchmark, repeats: int, step_solver: str = "compiled"
) -> SimRow:
    """Simulate ``repeats`` times with fesd (a first run first: with ``step_solver=
    "compiled"`` it compiles the step solves, or loads them from the disk cache);
    best stepping time, and the build time of the first `fesd.simulate` (later
    ones reuse the step problem of the same model and options)."""
    model = system(case.problem).model  # a model of its own: a fresh build
    results = []
    for _ in range(repeats + 1):
        results.append(
            fesd.simulate(
                model,
                bench.x0,
                bench.t_final,
                case.n_steps,
                scheme=case.scheme,
                n_stages=case.n_s,
                n_elements=case.n_fe,
                comp_tol=case.comp_tol,
                step_solver=step_solver,
            )
        )
    first_build = results[0].build_time
    results = results[1:]
    res = results[-1]
    stats = res.step_stats
    steps_run = len(stats)
    counts = {(r.nlp_solves, r.ipopt_iterations, len(r.step_stats)) for r in results}
    solve_times = [r.solve_time for r in results]
    build_times = [first_build]
    failed = sum(not s.success for s in stats)
    reached_end = res.success and math.isclose(res.t[-1], bench.t_final, rel_tol=1e-9)
    status = "ok" if res.success else f"failed: {res.message}"
    label = dict(FESD_STEP_SOLVERS)[step_solver]
    return SimRow(
        package="fesd",
        mode=label,
        ok=res.success,
        status=status,
        steps_run=steps_run,
        n_steps=case.n_steps,
        ms_per_step=1e3 * min(solve_times) / case.n_steps,
        build_ms=1e3 * min(build_times),
        error_x=float(np.max(np.abs(res.x[-1] - bench.x_final))) if reached_end else None,
        error_switch=switch_time_error(res.switch_times, bench.switch_times),
        switches_found=int(len(res.switch_times)),
        switches_exact=int(len(bench.switch_times)),
        calls_per_step=res.nlp_solves / max(steps_run, 1),
        ipopt_iterations=res.ipopt_iterations,
        failed_steps=failed,
        max_comp_residual=max((float(s.comp_residual) for s in stats), default=None),
        counts_consistent=len(counts) == 1,
        ipopt_calls_per_step_list=[int(s.nlp_solves) for s in stats],
        switch_times=[float(t) for t in res.switch_times],
        x_final=[float(v) for v in res.x[-1]],
        solve_times_s=solve_times,
        build_times_s=build_times,
        message=res.message,
    )


def sim_nosnoc(
    case: SimCase, bench: Benchmark, mode: str, label: str, repeats: int, python: Path
) -> tuple[SimRow, dict[str, Any] | None]:
    """Simulate with nosnoc (build once, step ``repeats`` times); row and raw result."""
    spec = {
        "mode": "simulate",
        "problem": case.problem,
        "scheme": case.scheme,
        "n_s": case.n_s,
        "n_fe": case.n_fe,
        "n_steps": case.n_steps,
        "t_final": bench.t_final,
        "comp_tol": case.comp_tol,
        "step_equilibration": mode,
        "repeats": repeats,
    }
    try:
        raw = run_nosnoc(spec, python)
    except NosnocRunError as err:
        first_line = str(err).splitlines()[0]
        row = SimRow("nosnoc", label, False, f"error: {first_line}", 0, case.n_steps)
        row.message = str(err)
        return row, None
    failed = int(raw["steps_failed"])
    # The runner reports the exact solution of its own model; check it is the same problem.
    x_exact_runner = np.asarray(raw["x_exact"], dtype=float)
    if not np.allclose(x_exact_runner, bench.x_final, rtol=0, atol=1e-12):
        raise RuntimeError(
            f"{case.problem}: nosnoc runner's exact x(T) {x_exact_runner} differs from "
            f"fesd.systems' {bench.x_final}: the two models are not the same problem"
        )
    x_final = np.asarray(raw["x_final"], dtype=float)
    row = SimRow(
        package="nosnoc",
        mode=label,
        ok=failed == 0,
        status="ok" if failed == 0 else f"{failed} step(s) failed (nosnoc continues)",
        steps_run=len(raw["nlp_solves_per_step_list"]),
        n_steps=case.n_steps,
        ms_per_step=float(raw["ms_per_step"]),
        build_ms=1e3 * float(raw["build_time_s"]),
        error_x=float(np.max(np.abs(x_final - bench.x_final))),
        error_switch=switch_time_error(raw["switch_times"], bench.switch_times),
        switches_found=len(raw["switch_times"]),
        switches_exact=int(len(bench.switch_times)),
        calls_per_step=float(raw["nlp_solves_per_step"]),
        ipopt_iterations=int(raw["ipopt_iterations_total"]),
        failed_steps=failed,
        max_comp_residual=raw.get("max_comp_residual"),
        counts_consistent=bool(raw["counts_consistent_across_repeats"]),
        ipopt_calls_per_step_list=[int(n) for n in raw["nlp_solves_per_step_list"]],
        switch_times=[float(t) for t in raw["switch_times"]],
        x_final=x_final.tolist(),
        solve_times_s=[float(t) for t in raw["solve_times_s"]],
        build_times_s=[float(raw["build_time_s"])],
        message="; ".join(raw.get("notes", [])),
    )
    return row, raw


def sim_case(case: SimCase, repeats: int, python: Path) -> dict[str, Any]:
    """All rows of one case plus the raw nosnoc results."""
    bench = system(case.problem)
    rows = []
    for step_solver, label in FESD_STEP_SOLVERS:
        progress(PROG, f"{case.problem}: fesd {label} ({repeats} repeats)")
        rows.append(sim_fesd(case, bench, repeats, step_solver))
    raw_nosnoc: dict[str, Any] = {}
    for mode, label in NOSNOC_MODES:
        progress(PROG, f"{case.problem}: nosnoc {label} ({repeats} repeats)")
        row, raw = sim_nosnoc(case, bench, mode, label, repeats, python)
        rows.append(row)
        raw_nosnoc[mode] = raw
    fesd_ms = rows[0].ms_per_step
    for row in rows[1:]:
        if row.ms_per_step is not None and fesd_ms:
            row.ratio = row.ms_per_step / fesd_ms
    n_fesd = len(FESD_STEP_SOLVERS)
    reference = rows[n_fesd + [m for m, _ in NOSNOC_MODES].index(RATIO_MODE)]
    return {
        "case": asdict(case),
        "t_final": bench.t_final,
        "switch_times_exact": [float(t) for t in bench.switch_times],
        "x_final_exact": [float(v) for v in bench.x_final],
        "rows": rows,
        "ratio": reference.ratio,
        "ratio_valid": rows[0].ok and reference.ok,
        "nosnoc_raw": raw_nosnoc,
    }


# ----------------------------------------------------------------------------- simulate: report


SIM_TABLE = Table(
    ("package", "<", 6),
    ("step equilibration", "<", 25),
    ("ms/step", ">", 8),
    ("build ms", ">", 8),
    ("|x(T)-x*|", ">", 9),
    ("|t_sw-t*|", ">", 9),
    ("sw", ">", 3),
    ("IPOPT/step", ">", 10),
    ("IPOPT it", ">", 8),
    ("failed", ">", 6),
    ("max comp", ">", 8),
    ("nosnoc/fesd", ">", 11),
)


def sim_format_row(row: SimRow, reference_mode: str) -> str:
    if row.ratio is None:
        ratio = "-"
    elif row.mode.startswith(reference_mode):
        ratio = f"{row.ratio:.1f}x"
    else:
        ratio = f"({row.ratio:.1f}x)"
    failed = "n/a" if row.failed_steps is None else f"{row.failed_steps}/{row.steps_run}"
    if row.package == "fesd" and row.steps_run < row.n_steps:
        failed += " stop"
    sw = "n/a" if row.switches_found is None else f"{row.switches_found}/{row.switches_exact}"
    cells = [
        row.package,
        row.mode,
        fmt(row.ms_per_step, ".2f"),
        fmt(row.build_ms, ".1f"),
        fmt(row.error_x, ".1e"),
        fmt(row.error_switch, ".1e", "none"),
        sw,
        fmt(row.calls_per_step, ".2f"),
        fmt(row.ipopt_iterations, "d"),
        failed,
        fmt(row.max_comp_residual, ".0e"),
        ratio,
    ]
    return SIM_TABLE.line(cells)


def sim_first_raw(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """The raw result of the first successful nosnoc run, ``{}`` if there is none."""
    return next((r for c in cases for r in c["nosnoc_raw"].values() if r), None) or {}


def sim_report(env: dict[str, Any], cases: list[dict[str, Any]], repeats: int) -> str:
    out = header_lines("fesd vs nosnoc_py: FESD simulation benchmark", env, repeats)
    out.append("")
    for c in cases:
        case = SimCase(**c["case"])
        exact_sw = ", ".join(f"{t:.6g}" for t in c["switch_times_exact"]) or "none"
        out.append(f"{case.problem}: {case.describe(c['t_final'])}; exact switch at t = {exact_sw}")
        out.extend(SIM_TABLE.header())
        out.extend(sim_format_row(r, RATIO_MODE) for r in c["rows"])
        for r in c["rows"]:
            if not r.ok:
                out.append(f"  ! {r.package} {r.mode}: {r.status}")
            if r.counts_consistent is False:
                out.append(f"  ! {r.package} {r.mode}: IPOPT counts differ between repeats")
        out.append("")

    out.append("speed ratio nosnoc default (HEURISTIC_DELTA) ms/step / fesd ms/step:")
    ratios = []
    for c in cases:
        flag = "" if c["ratio_valid"] else "  (a run failed: not a like-for-like ratio)"
        out.append(f"  {c['case']['problem']:<9} {fmt(c['ratio'], '.1f')}x{flag}")
        if c["ratio"] and c["ratio_valid"]:
            ratios.append(c["ratio"])
    if len(ratios) > 1:
        geo = math.exp(sum(math.log(r) for r in ratios) / len(ratios))
        out.append(f"  geometric mean {geo:.1f}x over {len(ratios)} cases")
    out.append("")
    out.extend(sim_notes(cases))
    return "\n".join(out)


# ----------------------------------------------------------------------------- ocp: problem

OCP_REPEATS = 3

# ----------------------------------------------------------------------------- problem data

# The problem as the package defines it (fesd.gallery.ocp_examples); the runner gets it as data.
N_INTERVALS = 6
COMP_TOL = 1e-9

#: Referee: fesd.reference.reference_solution (event-driven DOP853) at these tolerances, and
#: a check run at the looser CHECK_TOL (rtol = atol) to show the referee's own accuracy.
REF_TOL = 1e-13
CHECK_TOL = 1e-11
#: The reference's terminal error counts as converged when both tolerances agree this well.
REF_AGREEMENT = 1e-9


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
class OcpCase:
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


OCP_CASES = (
    OcpCase("example grid", n_s=2, n_fe=6),
    OcpCase("lecture grid", n_s=3, n_fe=2),
)
#: nosnoc configurations (runner spec value, label).
NOSNOC_CONFIGS = (
    ("example", "example (HEURISTIC_MEAN)"),
    ("default", "default (HEURISTIC_DELTA)"),
)


@dataclass
class OcpRow:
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
    ref: dict[str, Any] = field(default_factory=dict)
    ref_check: dict[str, Any] = field(default_factory=dict)
    ratio: float | None = None
    details: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------------------- fesd side


def sliding_mode_ocp(case: OcpCase) -> fesd.Ocp:
    return ocp_examples.sliding_mode_ocp(
        n_intervals=case.n_intervals, n_elements=case.n_fe, scheme=case.scheme, n_stages=case.n_s
    )


def stage_boundary_states(t: np.ndarray, x: np.ndarray, t_final: float, n: int) -> np.ndarray:
    """States at the control-interval boundaries, picked from element-boundary data."""
    out = []
    for t_k in np.linspace(0.0, t_final, n + 1):
        i = int(np.argmin(np.abs(t - t_k)))
        if abs(t[i] - t_k) > 1e-8:
            raise RuntimeError(f"no element boundary at t = {t_k} (nearest {t[i]})")
        out.append(x[i])
    return np.asarray(out, dtype=float)


def ocp_fesd(case: OcpCase, repeats: int) -> OcpRow:
    """Build once (on the first solve), solve ``repeats`` times; best solve time."""
    ocp = sliding_mode_ocp(case)
    results, branch_logs = [], []
    first_call = math.nan
    for i in range(repeats):
        t0 = time.perf_counter()
        res = ocp.solve(comp_tol=COMP_TOL)
        elapsed = time.perf_counter() - t0
        if i == 0:
            first_call = elapsed
        results.append(res)
        # The branch NLPs (the polishing IPOPT solves), which nlp_stats does not list.
        branch_logs.append([(s.status, s.iterations) for s in res.branch_stats])
    res = results[-1]
    branch = branch_logs[-1]
    counts = {
        (len(r.nlp_stats), sum(s.iterations for s in r.nlp_stats), tuple(b))
        for r, b in zip(results, branch_logs, strict=True)
    }
    ipopt_it = sum(int(s.iterations) for s in res.nlp_stats) + sum(n for _, n in branch)
    status = f"{res.status}: {res.message}" + ("" if res.polished else " (not polished)")
    x_b = stage_boundary_states(res.t, res.x, res.t_final, case.n_intervals)
    return OcpRow(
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
        branch_nlps=len(branch),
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
            "switch_times": np.asarray(res.switch_times, dtype=float).tolist(),
            "h_min": float(np.min(res.h)),
        },
    )


# ----------------------------------------------------------------------------- nosnoc side


def ocp_nosnoc(case: OcpCase, config: str, label: str, repeats: int, python: Path) -> OcpRow:
    spec = {
        "mode": "ocp",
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
        raw = run_nosnoc(spec, python)
    except NosnocRunError as err:
        row = OcpRow("nosnoc", label, False, f"error: {str(err).splitlines()[0]}")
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
    return OcpRow(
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


# ----------------------------------------------------------------------------- referee


def exact_cost(u: np.ndarray) -> float:
    """``int_0^T u'u + v'v dt`` of piecewise-constant controls, in closed form.

    ``v' = u`` does not depend on the switching, so ``v`` is piecewise linear in ``t``
    (from ``v(0) = X0[2:]``) and the integral is a sum of exact per-interval terms.
    """
    u = np.asarray(u, dtype=float)
    h = T_FINAL / len(u)
    v = X0[2:].astype(float).copy()
    total = 0.0
    for u_k in u:
        # int_0^h |u_k|^2 + |v + u_k s|^2 ds
        total += h * (u_k @ u_k) + h * (v @ v) + h**2 * (v @ u_k) + h**3 / 3.0 * (u_k @ u_k)
        v = v + h * u_k
    return float(total)


def reference_check(model: fesd.FilippovModel, u: np.ndarray, tol: float) -> dict[str, Any]:
    """Apply the piecewise-constant controls ``u`` to the reference integrator (rtol=atol=tol).

    The same referee for every package's controls: ``ocp_examples.reference_resimulate``.
    """
    u = np.asarray(u, dtype=float)
    n = len(u)
    out: dict[str, Any] = {
        "integrator": "fesd.reference.reference_solution (event-driven DOP853)",
        "tol": tol,
        "ok": False,
        "message": "",
        "x_final": None,
        "time_s": None,
        "events": [],
        "terminal_error": None,
        "cost": exact_cost(u),
        "x_stage_boundaries": None,
    }
    t0 = time.perf_counter()
    try:
        sol = ocp_examples.reference_resimulate(model, X0, T_FINAL, u, rtol=tol, atol=tol)
    except (RuntimeError, ValueError) as err:
        out["message"] = str(err)
        return out
    out["time_s"] = time.perf_counter() - t0
    out["ok"] = True
    out["x_final"] = np.asarray(sol.x_final, dtype=float).tolist()
    out["events"] = [{"t": e.t, "subsystem": e.subsystem, "kind": e.kind} for e in sol.events]
    out["terminal_error"] = ocp_examples.terminal_error(sol)
    t_b = np.linspace(0.0, T_FINAL, n + 1)
    out["x_stage_boundaries"] = [np.asarray(sol.state_at(t), dtype=float).tolist() for t in t_b]
    return out


def add_reference_checks(rows: list[OcpRow], model: fesd.FilippovModel, check_tol: float) -> None:
    for row in rows:
        if not row.u:
            continue
        progress(PROG, f"  reference solution of {row.package} {row.config} (tol {REF_TOL:.0e})")
        row.ref = reference_check(model, np.asarray(row.u), REF_TOL)
        if row.ref["ok"] and row.x_stage_boundaries:
            dev = np.asarray(row.x_stage_boundaries) - np.asarray(row.ref["x_stage_boundaries"])
            row.ref["max_dev_stage_boundaries"] = float(np.max(np.abs(dev)))
        if check_tol:
            progress(PROG, f"  reference check of {row.package} {row.config} (tol {check_tol:.0e})")
            row.ref_check = reference_check(model, np.asarray(row.u), check_tol)


# ----------------------------------------------------------------------------- ocp: report


OCP_TABLE = Table(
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
    ("ref err", ">", 9),
    ("check err", ">", 9),
    ("exact cost", ">", 10),
    ("nosnoc/fesd", ">", 11),
)


def _ocp_ref_cell(ref: dict[str, Any]) -> str:
    if not ref:
        return "-"
    if not ref["ok"]:
        return "failed"
    return f"{ref['terminal_error']:.1e}"


def ocp_format_row(row: OcpRow) -> str:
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
        _ocp_ref_cell(row.ref),
        _ocp_ref_cell(row.ref_check),
        fmt(row.ref.get("cost") if row.ref else None, ".5f"),
        ratio,
    ]
    return OCP_TABLE.line(cells)


def _ocp_flags(row: OcpRow) -> list[str]:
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
    for label, ref in (("reference solution", row.ref), ("reference check", row.ref_check)):
        if ref and not ref["ok"]:
            out.append(f"  ! {name}: {label} (tol {ref['tol']:.0e}) failed: {ref['message']}")
    return out


def ocp_first_raw(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """The raw result of the first successful nosnoc run, ``{}`` if there is none."""
    return next((r.details for c in cases for r in c["rows"] if r.package == "nosnoc" and r.ok), {})


def ocp_report(env: dict[str, Any], cases: list[dict[str, Any]], args: argparse.Namespace) -> str:
    title = "fesd vs nosnoc_py: sliding-mode optimal control benchmark"
    out = header_lines(title, env, args.repeats, show_load=True)
    out += [
        f"referee fesd.reference (event-driven DOP853, independent of fesd's discretisation), "
        f"rtol = atol = {REF_TOL:.0e} (check: {fmt(args.check_tol or None, '.0e', '-')}), "
        "the same for both packages",
        "",
    ]
    for c in cases:
        case = OcpCase(**c["case"])
        out.append(f"{case.name}: {case.describe()}")
        out.extend(OCP_TABLE.header())
        out.extend(ocp_format_row(r) for r in c["rows"])
        for r in c["rows"]:
            out.extend(_ocp_flags(r))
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
    out.extend(ocp_notes(cases))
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


def ocp_case(case: OcpCase, args: argparse.Namespace, python: Path) -> dict[str, Any]:
    progress(PROG, f"{case.name}: fesd ({args.repeats} repeats)")
    rows = [ocp_fesd(case, args.repeats)]
    for config, label in NOSNOC_CONFIGS:
        progress(PROG, f"{case.name}: nosnoc {label} ({args.repeats} repeats)")
        rows.append(ocp_nosnoc(case, config, label, args.repeats, python))
    fesd_wall = rows[0].wall_s
    for row in rows[1:]:
        if row.wall_s is not None and fesd_wall:
            row.ratio = row.wall_s / fesd_wall
    add_reference_checks(rows, ocp_examples.sliding_mode_model(), args.check_tol)
    return {"case": asdict(case), "rows": rows}


# ----------------------------------------------------------------------------- settings lines


def _nosnoc_homotopy(raw: dict[str, Any]) -> str:
    eff = raw.get("settings_effective", {})
    if not eff:
        return "unknown (no successful nosnoc run)"
    return (
        f"sigma_0={eff.get('sigma_0')}, slope {eff.get('homotopy_update_slope')} "
        f"({eff.get('homotopy_update_rule')}), at most {eff.get('max_iter_homotopy')} NLPs, "
        f"cross complementarity {eff.get('cross_comp_mode')}, {eff.get('mpcc_mode')}, IPOPT "
        f"tol {fmt(eff.get('ipopt', {}).get('tol'), '.0e')}"
    )


def _fesd_homotopy(h: HomotopyOptions | None = None) -> str:
    h = HomotopyOptions() if h is None else h
    return (
        f"{h.relaxation}, sigma_0={h.sigma_0}, kappa={h.kappa}, stop at comp_tol, at most "
        f"{h.max_homotopy_iter} NLPs, IPOPT tol {h.nlp_tol}"
    )


def sim_notes(cases: list[dict[str, Any]]) -> list[str]:
    """The settings behind the numbers; the columns are explained in benchmarks/README.md."""
    return notes_lines(
        [
            f"fesd homotopy (at a switch): {_fesd_homotopy()}; step equilibration "
            f"'{DiscretizationOptions().step_equilibration}'.",
            f"nosnoc homotopy (every step): {_nosnoc_homotopy(sim_first_raw(cases))}.",
            "Columns and setup: benchmarks/README.md, section vs_nosnoc.py simulate.",
        ]
    )


def ocp_notes(cases: list[dict[str, Any]]) -> list[str]:
    """Settings and the referee's own accuracy; the columns are explained in the README."""
    check_lines = []
    for c in cases:
        for r in c["rows"]:
            a, b = r.ref, r.ref_check
            if not a or not b:
                continue
            name = f"{c['case']['name']} {r.package} {r.config.split(' ')[0]}"
            if a["ok"] and b["ok"]:
                d = abs(a["terminal_error"] - b["terminal_error"])
                dq = float(np.max(np.abs(np.subtract(a["x_final"][:2], b["x_final"][:2]))))
                verdict = "agree" if max(d, dq) <= REF_AGREEMENT else "do NOT agree"
                check_lines.append(
                    f"{name}: |err(tol {a['tol']:.0e}) - err(tol {b['tol']:.0e})| = {d:.1e}, "
                    f"max|dq(4)| = {dq:.1e} ({verdict} to {REF_AGREEMENT:.0e})"
                )
            else:
                check_lines.append(
                    f"{name}: tol {a['tol']:.0e} {'ok' if a['ok'] else 'failed'}, "
                    f"tol {b['tol']:.0e} {'ok' if b['ok'] else 'failed'}"
                )
    dev_lines = [
        f"{c['case']['name']} {r.package} {r.config.split(' ')[0]}: "
        f"{r.ref['max_dev_stage_boundaries']:.1e}"
        for c in cases
        for r in c["rows"]
        if r.ref.get("max_dev_stage_boundaries") is not None
    ]
    fesd_solver = default_solver()
    return notes_lines(
        [
            f"fesd homotopy: {_fesd_homotopy(fesd_solver)}, then the finishing "
            "branch NLP (fesd.optimal_control.default_solver); "
            f"IPOPT {dict(fesd_solver.ipopt_options)}.",
            f"nosnoc homotopy: {_nosnoc_homotopy(ocp_first_raw(cases))}.",
            "Tolerance check of the reference: " + ("; ".join(check_lines) or "not run") + ".",
            "Max deviation of each package's own state at the control-interval boundaries "
            "from the reference solution's: " + ("; ".join(dev_lines) or "n/a") + ".",
            "Columns and setup: benchmarks/README.md, section vs_nosnoc.py ocp.",
        ]
    )


# ----------------------------------------------------------------------------- sweep over N

SWEEP_SIZES = (6, 12, 24, 48, 96)
#: The two grid families of the sweep (name, Radau IIA stages, elements per interval).
SWEEP_FAMILIES = (("A: n_s=2, 3 el.", 2, 3), ("B: n_s=3, 2 el.", 3, 2))
#: What a fesd user waits for, in a fresh interpreter: build + solve (the import is
#: reported beside it, as nosnoc's runner reports build and solve without its import).
_FESD_ONCE = """
import json, sys, time
t0 = time.perf_counter()
from fesd.gallery import ocp_examples
t_import = time.perf_counter() - t0
spec = json.loads(sys.argv[1])
t1 = time.perf_counter()
ocp = ocp_examples.sliding_mode_ocp(
    n_intervals=spec["n"], n_elements=spec["n_fe"], scheme="radau_iia", n_stages=spec["n_s"]
)
res = ocp.solve(comp_tol=spec["comp_tol"])
total = time.perf_counter() - t1
print(json.dumps({
    "import_s": t_import, "total_s": total, "build_s": res.build_time,
    "solve_s": res.solve_time, "success": bool(res.success), "status": str(res.status),
    "message": res.message, "cost": float(res.cost), "u": res.u.tolist(),
    "homotopy_iterations": [int(s.iterations) for s in res.nlp_stats],
    "branch_iterations": [int(s.iterations) for s in res.branch_stats],
}))
"""


def sweep_fesd(n: int, n_s: int, n_fe: int) -> dict[str, Any]:
    """One fesd build + solve in a fresh interpreter."""
    spec = json.dumps({"n": n, "n_s": n_s, "n_fe": n_fe, "comp_tol": COMP_TOL})
    proc = subprocess.run(
        [sys.executable, "-c", _FESD_ONCE, spec],
        capture_output=True,
        text=True,
        timeout=DEFAULT_TIMEOUT_S,
    )
    if proc.returncode != 0:
        return {"success": False, "status": "error", "message": proc.stderr[-500:]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def sweep_nosnoc(n: int, n_s: int, n_fe: int, python: Path) -> dict[str, Any]:
    """One nosnoc build + solve (its runner is a fresh interpreter per call)."""
    spec = {
        "mode": "ocp",
        "config": NOSNOC_CONFIGS[0][0],
        "scheme": "radau_iia",
        "n_s": n_s,
        "n_fe": n_fe,
        "n_stages": n,
        "comp_tol": COMP_TOL,
        "repeats": 1,
        **problem_data(),
    }
    try:
        raw = run_nosnoc(spec, python)
    except NosnocRunError as err:
        return {"success": False, "status": f"error: {str(err).splitlines()[0]}"}
    return {
        "success": raw["status"] == "SUCCESS" and raw["comp_residual_nosnoc"] <= COMP_TOL,
        "status": raw["status"],
        "total_s": float(raw["first_call_total_s"]),
        "build_s": float(raw["build_time_s"]),
        "cost": float(raw["cost"]),
        "u": raw["u"],
        "ipopt_iterations": int(raw["ipopt_iterations"]),
    }


def sweep_terminal_error(u: Any) -> float | None:
    """The referee's terminal error of piecewise-constant controls (None if it fails)."""
    try:
        sol = ocp_examples.reference_resimulate(
            ocp_examples.sliding_mode_model(), X0, T_FINAL, np.asarray(u, float)
        )
    except (RuntimeError, ValueError):
        return None
    return float(np.max(np.abs(np.asarray(sol.x_final)[:2] - Q_TARGET)))


def run_sweep(sizes: Sequence[int], python: Path) -> list[dict[str, Any]]:
    rows = []
    for family, n_s, n_fe in SWEEP_FAMILIES:
        for n in sizes:
            progress(PROG, f"sweep {family} N = {n}: fesd")
            f = sweep_fesd(n, n_s, n_fe)
            progress(PROG, f"sweep {family} N = {n}: nosnoc")
            g = sweep_nosnoc(n, n_s, n_fe, python)
            for side in (f, g):
                side["terminal_error"] = sweep_terminal_error(side["u"]) if "u" in side else None
            rows.append({"family": family, "n": n, "fesd": f, "nosnoc": g})
    return rows


def sweep_report(rows: list[dict[str, Any]]) -> str:
    lines = [
        "Sliding-mode OCP over N, each build + solve in a fresh process (fesd's import "
        "excluded and reported; nosnoc: build + first solve of its runner). Terminal error: "
        "the reference integrator (event-driven DOP853, 1e-13) under each package's controls.",
        "",
        "| family | N | fesd s | (import s) | nosnoc s | nosnoc/fesd | fesd its | "
        "term. err fesd | term. err nosnoc | cost fesd |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f, g = r["fesd"], r["nosnoc"]
        ratio = g["total_s"] / f["total_s"] if f.get("total_s") and g.get("total_s") else math.nan
        its = sum(f.get("homotopy_iterations", [])) + sum(f.get("branch_iterations", []))
        lines.append(
            f"| {r['family']} | {r['n']} | {fmt(f.get('total_s'), '.2f')}"
            f"{'' if f.get('success') else ' FAILED'} | {fmt(f.get('import_s'), '.2f')} | "
            f"{fmt(g.get('total_s'), '.2f')}{'' if g.get('success') else ' FAILED'} | "
            f"{ratio:.2f}x | {its} | {fmt(f.get('terminal_error'), '.1e')} | "
            f"{fmt(g.get('terminal_error'), '.1e')} | {fmt(f.get('cost'), '.10f')} |"
        )
    lines.append("")
    for family, *_ in SWEEP_FAMILIES:
        fam = [r for r in rows if r["family"] == family]
        if len(fam) < 2:
            continue
        lo, hi = fam[0], fam[-1]
        grid = hi["n"] / lo["n"]
        for pkg in ("fesd", "nosnoc"):
            a, b = lo[pkg].get("total_s"), hi[pkg].get("total_s")
            if a and b:
                slope = math.log(b / a) / math.log(grid)
                lines.append(
                    f"{family} {pkg}: t({hi['n']}) / t({lo['n']}) = {b / a:.1f} for {grid:.0f}x "
                    f"the grid (about N^{slope:.2f})"
                )
    return "\n".join(lines)


# ----------------------------------------------------------------------------- CLI


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="fesd against nosnoc_py (yardstick), side by side; see benchmarks/README.md."
    )
    sub = parser.add_subparsers(dest="benchmark", required=True)
    sim = sub.add_parser("simulate", help="the spiral, sliding and crossing systems")
    sim.add_argument(
        "--repeats",
        type=int,
        default=None,
        help=f"simulations per run, the best time is reported (default {SIM_REPEATS}, "
        "1 with --quick)",
    )
    sim.add_argument(
        "--quick",
        action="store_true",
        help="smoke run: 1 repeat and only the cases " + ",".join(QUICK_CASES) + " unless "
        "--repeats / --cases are given",
    )
    sim.add_argument(
        "--cases", default=None, help=f"comma-separated subset of {','.join(SIM_CASES)}"
    )
    ocp = sub.add_parser("ocp", help="the sliding-mode OCP on two grids")
    ocp.add_argument(
        "--repeats",
        type=int,
        default=OCP_REPEATS,
        help=f"solves per run, the best time is reported (default {OCP_REPEATS})",
    )
    ocp.add_argument(
        "--check-tol",
        type=float,
        default=CHECK_TOL,
        help=f"rtol = atol of the check run of the reference integrator, 0 = skip "
        f"(default {CHECK_TOL:.0e}; the referee itself runs at {REF_TOL:.0e})",
    )
    ocp.add_argument(
        "--sweep",
        action="store_true",
        help="N in --sizes on two grid families, each build + solve in a fresh process",
    )
    ocp.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=list(SWEEP_SIZES),
        help=f"control intervals of the sweep (default {' '.join(map(str, SWEEP_SIZES))})",
    )
    for p in (sim, ocp):
        p.add_argument("--json", type=Path, default=None, help="also write all results here")
    args = parser.parse_args(argv)
    here = sim if args.benchmark == "simulate" else ocp
    if args.benchmark == "simulate":
        if args.repeats is None:
            args.repeats = 1 if args.quick else SIM_REPEATS
        if args.cases is None:
            args.cases = list(QUICK_CASES) if args.quick else list(SIM_CASES)
        else:
            args.cases = [c.strip() for c in args.cases.split(",") if c.strip()]
            unknown = [c for c in args.cases if c not in SIM_CASES]
            if unknown or not args.cases:
                here.error(f"--cases: unknown {unknown}; choose from {','.join(SIM_CASES)}")
    else:
        min_tol = 100 * np.finfo(float).eps  # DOP853 cannot honour less (fesd.reference)
        if not (args.check_tol == 0 or min_tol <= args.check_tol < 1):
            here.error(f"--check-tol must be 0 (skip) or in [{min_tol:.2e}, 1)")
    if args.repeats < 1:
        here.error("--repeats must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    python = nosnoc_python(PROG)
    if python is None:
        return 2
    payload: dict[str, Any] = {"repeats": args.repeats}
    cases: list[dict[str, Any]] = []
    if args.benchmark == "simulate":
        cases = [sim_case(SIM_CASES[name], args.repeats, python) for name in args.cases]
        env = environment(python, sim_first_raw(cases))
        print(sim_report(env, cases, args.repeats))
    elif args.sweep:
        rows = run_sweep(args.sizes, python)
        print(sweep_report(rows))
        payload["sweep"] = rows
        env = environment(python, {})
    else:
        cases = [ocp_case(case, args, python) for case in OCP_CASES]
        env = environment(python, ocp_first_raw(cases))
        print(ocp_report(env, cases, args))
        payload["reference"] = {
            "integrator": "fesd.gallery.ocp_examples.reference_resimulate (event-driven DOP853)",
            "rtol": REF_TOL,
            "atol": REF_TOL,
            "check_tol": args.check_tol or None,
            "cost": "exact_cost: closed form of int u'u + v'v dt for the controls",
        }
        payload["problem"] = {**problem_data(), "n_intervals": N_INTERVALS, "comp_tol": COMP_TOL}
    if args.json is not None:
        write_json(PROG, args.json, {"environment": env, **payload, "cases": cases or []})
    return 0


if __name__ == "__main__":
    sys.exit(main())
