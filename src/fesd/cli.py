"""Command line interface: ``fesd <command> ...`` (also ``python -m fesd``).

Every subcommand is one `Subcommand` entry in `SUBCOMMANDS`: a function
adding its arguments to an `argparse` sub-parser and a function running it
on the parsed namespace and returning the exit code. Adding a command is
adding one entry.

Exit codes: 0 success, 1 the computation failed (its message is printed),
2 usage errors (from argparse, or a ``ValueError`` raised by fesd for an
invalid option value, printed as ``error: <message>``), 130 interrupted by
Ctrl-C (one line on stderr; ``fesd simulate --save`` writes the steps done).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fesd import __version__
from fesd.discretization import (
    CROSS_COMP_MODES,
    STEP_EQUILIBRATION_MODES,
    DiscretizationOptions,
)
from fesd.gallery import ocp_examples
from fesd.mpcc import DEFAULT_METHOD, METHODS, HomotopyOptions
from fesd.progress import ProgressPrinter
from fesd.reformulation import REFORMULATIONS
from fesd.results import SAVE_FORMATS, SimResult
from fesd.rk import SCHEMES
from fesd.simulation import simulate
from fesd.status import Interrupted, Status
from fesd.systems import SYSTEMS, Benchmark

__all__ = ["SUBCOMMANDS", "Subcommand", "build_parser", "main"]


@dataclass(frozen=True)
class Subcommand:
    """One ``fesd`` subcommand.

    Parameters
    ----------
    help : str
        One line for ``fesd --help``.
    add_arguments : callable
        ``add_arguments(parser)`` adds the command's arguments.
    run : callable
        ``run(args) -> int`` executes it and returns the exit code. A
        ``ValueError`` it raises is reported as a usage error (code 2).
    """

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# -- fesd simulate ------------------------------------------------------------

#: Defaults per built-in system where they differ from the general ones.
SIMULATE_DEFAULTS: dict[str, Any] = {
    "scheme": "radau_iia",
    "n_stages": 2,
    "n_elements": 2,
    "n_steps": 20,
}
SYSTEM_DEFAULTS: dict[str, dict[str, Any]] = {
    "spiral": {"n_steps": 30, "n_stages": 3},
}

_LABEL = 16  # label column width of the printed tables, as in SimResult.summary()


def _add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", choices=sorted(SYSTEMS), help="built-in benchmark system")
    parser.add_argument(
        "--plot",
        metavar="FILE",
        type=Path,
        help="save a plot of the result (format from the extension: .png, .pdf, .svg, ...)",
    )
    _add_output_arguments(parser, "the result")
    g = parser.add_argument_group("discretization")
    g.add_argument(
        "--scheme",
        metavar="S",
        help=f"Runge-Kutta scheme, one of {', '.join(SCHEMES)} (default: radau_iia)",
    )
    g.add_argument(
        "--n-stages",
        metavar="N",
        type=int,
        help="RK stages (default: 2; spiral: 3; rk4, heun, explicit_euler: their own)",
    )
    g.add_argument(
        "--n-elements", metavar="N", type=int, help="finite elements per step (default: 2)"
    )
    g.add_argument(
        "--n-steps", metavar="N", type=int, help="integration steps (default: 20; spiral: 30)"
    )
    g.add_argument(
        "--t-final", metavar="T", type=float, help="end time (default: the system's horizon)"
    )
    g.add_argument(
        "--standard",
        action="store_true",
        help="standard time stepping (fixed step sizes) instead of FESD",
    )
    _add_reformulation_argument(g)
    g.add_argument(
        "--cross-comp",
        metavar="MODE",
        help=f"cross complementarity, one of {', '.join(CROSS_COMP_MODES)}",
    )
    g.add_argument(
        "--step-equilibration",
        metavar="MODE",
        help=f"step equilibration, one of {', '.join(STEP_EQUILIBRATION_MODES)}",
    )
    s = parser.add_argument_group("solver")
    s.add_argument(
        "--comp-tol", metavar="TOL", type=float, help="complementarity tolerance (default: 1e-9)"
    )
    s.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="solver output on stderr: -v one table row per homotopy NLP, -vv also IPOPT's "
        "log (stdout keeps the tables or the --json object alone)",
    )


def _add_reformulation_argument(group) -> None:
    group.add_argument(
        "--reformulation",
        metavar="NAME",
        choices=sorted(REFORMULATIONS),
        default="stewart",
        help=f"DCS reformulation, one of {', '.join(sorted(REFORMULATIONS))} (default: stewart)",
    )


def _add_output_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the tables"
    )
    parser.add_argument(
        "--save",
        metavar="FILE",
        type=Path,
        help=f"save {what}: FILE.npz (NumPy) or FILE.json, by the suffix",
    )
    parser.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress lines on stderr (by default one a second once a run takes over 1 s)",
    )


def _check_save_path(path: Path | None) -> None:
    """Reject a ``--save`` target before any computation (ValueError: exit code 2)."""
    if path is not None:
        if path.suffix.lower() not in SAVE_FORMATS:
            raise ValueError(
                f"--save: expected a file name ending in {' or '.join(SAVE_FORMATS)}, got '{path}'"
            )
        if not path.parent.is_dir():
            raise ValueError(f"--save: directory '{path.parent}' does not exist")


def _note(text: str, args: argparse.Namespace) -> None:
    # With --json, stdout holds the JSON object alone.
    print(text, file=sys.stderr if args.json else sys.stdout)


def _save(result, args: argparse.Namespace) -> int:
    try:
        result.save(args.save)
    except OSError as err:
        print(f"error: cannot write {args.save}: {err}", file=sys.stderr)
        return 1
    _note(f"\nresult saved to {args.save}", args)
    return 0


def _flush_c_stdio() -> None:
    # Native libraries (HiGHS, MUMPS) print through C's buffered stdout.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def _solver_output_to_stderr() -> Iterator[None]:
    """Send everything written to stdout while solving to stderr: Python's
    ``sys.stdout`` (where CasADi writes IPOPT's log) and file descriptor 1
    (native libraries). stdout then holds the command's own output alone,
    the tables or the ``--json`` object, at every verbosity."""
    sys.stdout.flush()
    try:
        fd_out, fd_err = sys.stdout.fileno(), sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # captured streams without descriptors
        with contextlib.redirect_stdout(sys.stderr):
            yield
        return
    _flush_c_stdio()
    saved = os.dup(fd_out)
    os.dup2(fd_err, fd_out)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stderr.flush()
        _flush_c_stdio()
        os.dup2(saved, fd_out)
        os.close(saved)


def _json_value(value: object) -> object:
    """``value`` as JSON: arrays as lists, non-finite floats as None."""
    if isinstance(value, np.ndarray):
        return [_json_value(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_json_value(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, (float, np.floating)):
        return _finite_or_none(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def _print_json(data: dict) -> None:
    print(json.dumps(_json_value(data), allow_nan=False))


class _CtrlC:
    """Ctrl-C while a command solves: the first press is recorded, and the run stops
    where fesd's own Python code next reports progress (after the step of a
    simulation, the NLP of an OCP), by the ``KeyboardInterrupt`` that `check` raises
    there, where the partial result is kept. Raised at once by Python's default
    handler, it lands wherever the run is, also inside CasADi's Python callbacks
    (the NaN guard, the deadline), which hand their errors to CasADi, not to the
    caller. A second press raises at once."""

    def __init__(self) -> None:
        self.pressed = False

    def _handler(self, signum: int, frame: object) -> None:
        if self.pressed:
            raise KeyboardInterrupt
        self.pressed = True

    def check(self) -> None:
        if self.pressed:
            raise KeyboardInterrupt

    def installed(self) -> contextlib.AbstractContextManager[None]:
        return _on_sigint(self._handler)


@contextlib.contextmanager
def _on_sigint(handler) -> Iterator[None]:
    """``handler`` for SIGINT while the block runs, unless Ctrl-C is ignored (a
    shell's background job, ``cmd &``: kept so) or this is not the main thread."""
    try:
        previous = signal.getsignal(signal.SIGINT)
        if previous is signal.SIG_IGN:
            yield
            return
        signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread (main() called from a thread)
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _exit_on_ctrl_c(command: str) -> contextlib.AbstractContextManager[None]:
    """Ctrl-C during a run with no partial result to keep (``fesd mpcc``): one line,
    exit code 130, at once. The MPCC solvers run inside CasADi, which turns a
    ``KeyboardInterrupt`` raised in its Python callbacks (the NaN guard, the
    deadline) into its own error report, so the handler ends the process itself
    instead of raising (nothing is left to clean up: no file is being written)."""

    def handler(signum: int, frame: object) -> None:
        sys.stdout.flush()
        print(f"interrupted: fesd {command} stopped by Ctrl-C", file=sys.stderr, flush=True)
        os._exit(130)

    return _on_sigint(handler)


def _progress(args: argparse.Namespace, ctrl_c: _CtrlC | None = None):
    """The ``progress`` argument: a `ProgressPrinter` unless ``--quiet`` (silent
    for the first second: only long runs report), and the check for Ctrl-C."""
    printer = None if args.quiet else ProgressPrinter(sys.stderr)
    if ctrl_c is None:
        return False if printer is None else printer

    def report(progress) -> None:
        if printer is not None:
            printer(progress)
        ctrl_c.check()

    return report


def _simulate_settings(args: argparse.Namespace) -> dict[str, Any]:
    """Effective options: command line over per-system defaults over general defaults."""
    given = {
        key: getattr(args, key)
        for key in ("scheme", "n_stages", "n_elements", "n_steps")
        if getattr(args, key) is not None
    }
    if args.standard:
        for key in ("cross_comp", "step_equilibration"):
            if getattr(args, key) is not None:
                # Accepted and ignored, it would label a run with an option it did not use.
                what = key.replace("_", " ")
                raise ValueError(
                    f"--{key.replace('_', '-')}: {what} is part of FESD; standard time "
                    "stepping (--standard) has none, so give one of the two"
                )
    defaults = {**SIMULATE_DEFAULTS, **SYSTEM_DEFAULTS.get(args.system, {})}
    return ocp_examples.with_defaults(defaults, given)


def _fmt(value: float) -> str:
    return f"{value:.12g}"


def _table(title: str, rows: list[tuple[str, str]]) -> str:
    return "\n".join([title] + [f"  {k:<{_LABEL}}{v}" for k, v in rows])


def accuracy(result: SimResult, bench: Benchmark, t_final: float) -> dict[str, Any]:
    """Errors against the exact solution: final state, grid, switch times.

    For each exact switch time in ``[0, t_final]`` the nearest detected one
    is compared with it (``detected`` and ``error`` None if none was).
    """
    x_exact = np.asarray(bench.exact(t_final), dtype=float)
    err_grid = max(
        float(np.max(np.abs(xn - np.asarray(bench.exact(float(tn)), dtype=float))))
        for tn, xn in zip(result.t, result.x, strict=True)
    )
    detected = np.asarray(result.switch_times, dtype=float)
    switches = []
    for ts in (float(ts) for ts in bench.switch_times if ts <= t_final):
        nearest = float(detected[np.argmin(np.abs(detected - ts))]) if detected.size else None
        error = None if nearest is None else abs(nearest - ts)
        switches.append({"exact": ts, "detected": nearest, "error": error})
    return {
        "x_exact": x_exact,
        "final_error": float(np.max(np.abs(result.x_final - x_exact))),
        "grid_error": err_grid,
        "switches": switches,
        "n_detected": int(detected.size),
    }


def accuracy_rows(result: SimResult, bench: Benchmark, t_final: float) -> list[tuple[str, str]]:
    """`accuracy` as the rows of the printed table."""
    acc = accuracy(result, bench, t_final)
    rows = [
        ("x*(T)", np.array2string(acc["x_exact"], precision=12, separator=", ")),
        ("|x(T) - x*(T)|", f"{acc['final_error']:.3e}  (inf-norm)"),
        ("max_n |x - x*|", f"{acc['grid_error']:.3e}  (over all element boundaries)"),
    ]
    for sw in acc["switches"]:
        if sw["detected"] is None:
            found = "not detected"
        else:
            found = f"detected {_fmt(sw['detected'])}  error {sw['error']:.3e}"
        rows.append(("switch t*", f"{_fmt(sw['exact'])}  {found}"))
    if acc["n_detected"] > len(acc["switches"]):
        rows.append(("switches", f"{acc['n_detected']} detected, {len(acc['switches'])} exact"))
    return rows


def _check_plot_path(path: Path | None) -> None:
    """Reject a ``--plot`` target before any computation (ValueError: exit code 2)."""
    if path is not None:
        from fesd.plot import save_format

        try:
            save_format(path)
        except ValueError as err:
            raise ValueError(f"--plot: {str(err).removeprefix('path: ')}") from None
        if not path.parent.is_dir():
            raise ValueError(f"--plot: directory '{path.parent}' does not exist")


def _run_simulate(args: argparse.Namespace) -> int:
    cfg = _simulate_settings(args)
    _check_plot_path(args.plot)
    _check_save_path(args.save)
    factory = SYSTEMS[args.system]
    bench = factory() if args.t_final is None else factory(t_final=args.t_final)
    disc = DiscretizationOptions(
        scheme=cfg["scheme"],
        n_stages=cfg["n_stages"],
        n_elements=cfg["n_elements"],
        fesd=not args.standard,
        **{
            key: getattr(args, key)
            for key in ("cross_comp", "step_equilibration")
            if getattr(args, key) is not None
        },
    )
    solver_kw: dict[str, Any] = {"verbose": min(args.verbose, 2)}
    if args.comp_tol is not None:
        solver_kw["comp_tol"] = args.comp_tol
    solver = HomotopyOptions(**solver_kw)
    t_final = bench.t_final
    ctrl_c = _CtrlC()
    try:
        with ctrl_c.installed(), _solver_output_to_stderr():
            result = simulate(
                bench.model,
                bench.x0,
                t_final,
                cfg["n_steps"],
                discretization=disc,
                solver=solver,
                progress=_progress(args, ctrl_c),
                reformulation=args.reformulation,
            )
    except Interrupted as stop:
        partial = stop.result
        assert isinstance(partial, SimResult)  # simulate raises it with its result
        line = partial.message
        if args.save is not None:
            try:
                partial.save(args.save)
                line += f"; the steps done saved to {args.save}"
            except OSError as err:
                line += f"; cannot write {args.save}: {err}"
        print(line, file=sys.stderr)
        return 130

    method = "standard time stepping" if args.standard else "FESD"
    if args.json:
        _print_json(
            {
                "system": bench.name,
                "method": "time_stepping" if args.standard else "fesd",
                "reformulation": args.reformulation,
                "scheme": disc.scheme,
                "n_stages": disc.tableau.n_stages,
                "n_steps": cfg["n_steps"],
                "n_elements": disc.n_elements,
                "t_final": t_final,
                "cross_comp": None if args.standard else disc.cross_comp,
                "step_equilibration": None if args.standard else disc.step_equilibration,
                "comp_tol": solver.comp_tol,
                "status": result.status,
                "message": result.message,
                "elements": len(result.h),
                "t_end": float(result.t[-1]),
                "x_final": result.x_final,
                "switch_times": result.switch_times,
                "nlp_solves": result.nlp_solves,
                "ipopt_iterations": result.ipopt_iterations,
                "build_time": result.build_time,
                "solve_time": result.solve_time,
                "accuracy": accuracy(result, bench, t_final) if result.success else None,
            }
        )
    else:
        settings = [
            ("system", f"{bench.name}: {bench.description.replace('``', '')}"),
            ("method", method),
            ("reformulation", args.reformulation),
            ("scheme", f"{disc.scheme}, {disc.tableau.n_stages} stages"),
            ("n_steps", str(cfg["n_steps"])),
            ("n_elements", f"{disc.n_elements} per step"),
            ("t_final", _fmt(t_final)),
        ]
        if not args.standard:
            settings += [
                ("cross_comp", disc.cross_comp),
                ("step_equilib.", disc.step_equilibration),
            ]
        settings.append(("comp_tol", f"{solver.comp_tol:g}"))
        print(_table("settings", settings))
        print()
        # SimResult.summary() is already a table; indent it like the others.
        print("\n".join(["result"] + ["  " + line for line in result.summary().splitlines()]))
    if not result.success:
        print(f"simulation failed: {result.message}", file=sys.stderr)
        # Saved all the same: the result holds the steps done before.
        if args.save is not None:
            _save(result, args)
        return 1
    if not args.json:
        print()
        print(_table("accuracy (vs exact solution x*)", accuracy_rows(result, bench, t_final)))
    if args.save is not None and _save(result, args):
        return 1

    if args.plot is not None:
        from fesd.plot import plot_simulation

        title = (
            f"{bench.name}: {method}, {disc.scheme} ($n_s$ = {disc.tableau.n_stages}), "
            f"{cfg['n_steps']} steps \u00d7 {disc.n_elements} elements"
        )
        try:
            plot_simulation(
                result,
                exact=bench.exact,
                model=bench.model,
                phase_plane=bench.model.n_x == 2,  # e.g. the spiral around its unit circle
                path=args.plot,
                title=title,
            )
        except OSError as err:
            print(f"error: cannot write {args.plot}: {err}", file=sys.stderr)
            return 1
        _note(f"\nplot written to {args.plot}", args)
    return 0


# -- fesd ocp -------------------------------------------------------------------


def _sliding_mode_statement(cfg: dict[str, Any]) -> list[tuple[str, str]]:
    return [
        ("minimize", "int_0^4 u'u + v'v dt"),
        ("dynamics", "qdot = -sign(c(q)) + v, vdot = u,  x = (q, v) in R^4, u in R^2"),
        ("switching", "c(q) = (q1 + 0.15 q2^2, 0.05 q1^3 + q2)"),
        ("constraints", "x(0) = (2pi/3, pi/3, 0, 0), q(4) = (-pi/6, -pi/4),"),
        ("", "|v| <= 2, |u| <= 10"),
        ("grid", _grid(cfg) + ", both methods"),
        ("reformulation", str(cfg.get("reformulation", "stewart"))),
    ]


def _stewart_anitescu_statement(cfg: dict[str, Any]) -> list[tuple[str, str]]:
    ex = ocp_examples
    return [
        ("minimize", "int_0^2 x^2 dt + (x(2) - 5/3)^2"),
        ("dynamics", "xdot = 2 - sign(x), -6 <= x(0) <= 0 free"),
        ("optimum", f"x0* = {_fmt(ex.X0_STAR)}, V* = {_fmt(ex.V_STAR)}  (exact)"),
        ("grid", _grid(cfg) + ", all methods"),
        ("reformulation", f"{cfg.get('reformulation', 'stewart')} (smoothing: its own)"),
        ("initial guess", "x(t) = x0 guess (constant)"),
    ]


def _sliding_mode_plot_title(cfg: dict[str, Any], data: dict, rows: list[dict]) -> str:
    return (
        f"sliding-mode OCP, {' vs '.join(data['results'])}: {cfg['n_intervals']} intervals "
        f"\u00d7 {cfg['n_elements']} elements, {cfg['scheme']} $n_s$ = {cfg['n_stages']}"
    )


def _stewart_anitescu_plot_title(cfg: dict[str, Any], data: dict, rows: list[dict]) -> str:
    n_guesses = len({r["guess"] for r in rows})
    # Which of the plotted solutions are the optimum: a solved OCP is only a
    # local solution of its discrete problem, time stepping's are spurious.
    x0_star = ocp_examples.X0_STAR
    found, spurious = [], []
    for name, res in data["results"].items():
        x0 = float(np.ravel(res.x0)[0])
        if abs(x0 - x0_star) <= ocp_examples.SA_FOUND_TOL:
            found.append(name)
        else:
            spurious.append(f"{name} (x0 = {x0:.4f})")
    verdict = "; ".join(
        part
        for part in (
            f"at x0*: {', '.join(found)}" if found else "",
            f"spurious points: {', '.join(spurious)}" if spurious else "",
        )
        if part
    )
    return (
        f"Stewart-Anitescu OCP, lowest cost of {n_guesses} initial guesses per method\n"
        f"{cfg['n_elements']} elements, {cfg['scheme']} $n_s$ = {cfg['n_stages']}; "
        f"exact optimum x0* = {x0_star:.8g}, V* = {ocp_examples.V_STAR:.8g}\n{verdict}"
    )


@dataclass(frozen=True)
class OcpProblem:
    """A built-in problem of ``fesd ocp``: the `fesd.gallery.ocp_examples` functions it runs.

    Parameters
    ----------
    description : str
        One line for ``fesd ocp --help``.
    title : str
        Heading of the printed problem statement.
    defaults : dict
        Default discretisation (``n_intervals``, ``n_elements``, ``n_stages``, ``scheme``).
    build : callable
        ``build(**options)`` builds the OCP: it raises ValueError for bad options
        before any output.
    compare : callable
        ``compare(progress=..., **options)``: the rows, one per solve.
    statement : callable
        ``statement(cfg)``: the rows of the printed problem statement.
    tables : callable
        ``tables(rows)``: the printed comparison.
    plot_data : callable
        ``plot_data(rows)``: the keyword arguments of `fesd.plot.plot_ocp`.
    plot_title : callable
        ``plot_title(cfg, data, rows)``.
    """

    description: str
    title: str
    defaults: dict[str, Any]
    build: Callable[..., object]
    compare: Callable[..., list[dict]]
    statement: Callable[[dict[str, Any]], list[tuple[str, str]]]
    tables: Callable[[list[dict]], str]
    plot_data: Callable[[list[dict]], dict]
    plot_title: Callable[[dict[str, Any], dict, list[dict]], str]


#: Built-in optimal control problems, by name.
OCP_PROBLEMS: dict[str, OcpProblem] = {
    "sliding-mode": OcpProblem(
        description="FESD vs standard time stepping on the sliding-mode OCP, terminal errors "
        "of the controls from the independent reference integrator",
        title="sliding-mode OCP",
        defaults=ocp_examples.SLIDING_MODE_DEFAULTS,
        build=ocp_examples.sliding_mode_ocp,
        compare=ocp_examples.compare_sliding_mode,
        statement=_sliding_mode_statement,
        tables=lambda rows: (
            "FESD vs standard time stepping on the same grid\n" + ocp_examples.format_table(rows)
        ),
        plot_data=ocp_examples.sliding_mode_plot_data,
        plot_title=_sliding_mode_plot_title,
    ),
    "stewart-anitescu": OcpProblem(
        description="FESD, time stepping and smoothing on the Stewart-Anitescu OCP from 7 "
        "initial guesses",
        title="Stewart-Anitescu OCP",
        defaults=ocp_examples.STEWART_ANITESCU_DEFAULTS,
        build=ocp_examples.stewart_anitescu_ocp,
        compare=ocp_examples.compare_stewart_anitescu,
        statement=_stewart_anitescu_statement,
        tables=lambda rows: (
            ocp_examples.format_guess_table(rows) + "\n\n" + ocp_examples.format_verdicts(rows)
        ),
        plot_data=ocp_examples.stewart_anitescu_plot_data,
        plot_title=_stewart_anitescu_plot_title,
    ),
}

_OCP_OPTIONS = ("n_intervals", "n_elements", "n_stages", "scheme")


def _add_ocp_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "problem",
        choices=list(OCP_PROBLEMS),
        help="; ".join(f"{name}: {prob.description}" for name, prob in OCP_PROBLEMS.items()),
    )
    parser.add_argument(
        "--plot",
        metavar="FILE",
        type=Path,
        help="save a plot comparing the methods' solutions (format from the extension)",
    )
    _add_output_arguments(parser, "the FESD solution (the one --plot draws)")
    g = parser.add_argument_group("discretization (the same for every method)")
    sm, sa = (OCP_PROBLEMS[k].defaults for k in ("sliding-mode", "stewart-anitescu"))
    g.add_argument(
        "--n-intervals",
        metavar="N",
        type=int,
        help=f"control intervals (default: {sm['n_intervals']}; stewart-anitescu: "
        f"{sa['n_intervals']})",
    )
    g.add_argument(
        "--n-elements",
        metavar="N",
        type=int,
        help=f"finite elements per control interval (default: {sm['n_elements']}; "
        f"stewart-anitescu: {sa['n_elements']})",
    )
    g.add_argument(
        "--n-stages",
        metavar="N",
        type=int,
        help=f"RK stages (default: {sm['n_stages']}; stewart-anitescu: {sa['n_stages']})",
    )
    g.add_argument(
        "--scheme",
        metavar="S",
        help=f"Runge-Kutta scheme, one of {', '.join(SCHEMES)} (default: {sm['scheme']}; "
        f"stewart-anitescu: {sa['scheme']})",
    )
    _add_reformulation_argument(g)
    # Gone since the terminal error is measured by the reference integrator,
    # which has no grid to refine; kept hidden to say so instead of "unrecognized".
    parser.add_argument("--refine", type=int, help=argparse.SUPPRESS)


def _grid(cfg: dict[str, Any]) -> str:
    n, ne = cfg["n_intervals"], cfg["n_elements"]
    return (
        f"{n} control interval{'s' if n != 1 else ''} x {ne} element{'s' if ne != 1 else ''}, "
        f"{cfg['scheme']} n_s = {cfg['n_stages']}"
    )


def _report_failures(rows: list[dict]) -> int:
    failed = [r for r in rows if r["status"] != Status.SOLVED]
    for r in failed:
        name = ocp_examples.METHOD_NAMES.get(r["method"], r["method"])
        where = f" (x0 guess {r['guess']:g})" if "guess" in r else ""
        print(f"{name}{where} failed: {r['message']}", file=sys.stderr)
    return 1 if failed else 0


def _plot_comparison(path: Path, title: str, data: dict, args: argparse.Namespace) -> int:
    from fesd.plot import plot_ocp

    try:
        plot_ocp(**data, path=path, title=title)
    except OSError as err:
        print(f"error: cannot write {path}: {err}", file=sys.stderr)
        return 1
    _note(f"\nplot written to {path}", args)
    return 0


#: Row entries left out of ``fesd ocp --json``: objects, and the options given once.
_NOT_JSON = ("result", "reference", "options")


def _run_ocp(args: argparse.Namespace) -> int:
    _check_plot_path(args.plot)
    _check_save_path(args.save)
    problem = OCP_PROBLEMS[args.problem]
    options = {k: getattr(args, k) for k in _OCP_OPTIONS if getattr(args, k) is not None}
    options["reformulation"] = args.reformulation
    cfg = ocp_examples.with_defaults(problem.defaults, options)
    if args.refine is not None:
        raise ValueError(
            "--refine: no longer an option; the sliding-mode terminal error comes from the "
            "independent reference integrator (fesd.reference), which has no grid to refine"
        )
    problem.build(**options)  # invalid options: ValueError before any output
    if not args.json:
        print(_table(problem.title, problem.statement(cfg)))
        print()
    ctrl_c = _CtrlC()
    with ctrl_c.installed(), _solver_output_to_stderr():
        rows = problem.compare(progress=_progress(args, ctrl_c), **options)
    if args.json:
        rows_out = [{k: v for k, v in r.items() if k not in _NOT_JSON} for r in rows]
        _print_json({"problem": args.problem, "options": cfg, "rows": rows_out})
    else:
        print(problem.tables(rows))
    code = _report_failures(rows)
    if args.save is not None:
        code = max(code, _save(next(r["result"] for r in rows if r["method"] == "fesd"), args))
    # Only with --plot: the plot data include reference integrations.
    data = problem.plot_data(rows) if args.plot is not None else {"results": {}}
    if data["results"]:
        title = problem.plot_title(cfg, data, rows)
        code = max(code, _plot_comparison(args.plot, title, data, args))
    return code


# -- fesd mpcc ------------------------------------------------------------------


def _add_mpcc_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file",
        metavar="FILE.json[.gz]",
        type=Path,
        nargs="?",
        help="a NOSBENCH problem (.json or .json.gz; fesd.mpcc.save_nosbench writes one)",
    )
    parser.add_argument(
        "--example",
        action="store_true",
        help="solve fesd.mpcc.example_mpcc(), a small MPCC with known solutions, instead of FILE",
    )
    parser.add_argument(
        "--method",
        choices=list(METHODS),
        default=DEFAULT_METHOD,
        help=f"MPCC method (default: {DEFAULT_METHOD})",
    )
    parser.add_argument(
        "--time-limit",
        metavar="S",
        type=float,
        help="seconds for the whole solve, also the limit of each NLP (default: none)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the tables"
    )


def _finite_or_none(value: float | np.floating) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _load_mpcc(path: Path):
    from fesd.mpcc import load_nosbench

    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    try:
        return load_nosbench(path)
    except (OSError, EOFError, KeyError, RuntimeError, ValueError) as err:
        raise ValueError(f"{path}: not a readable NOSBENCH problem ({err})") from err


def _run_mpcc(args: argparse.Namespace) -> int:
    from fesd.mpcc import example_mpcc, solve

    if args.file is None and not args.example:
        raise ValueError("FILE: expected a NOSBENCH problem file, or --example for a built-in one")
    if args.file is not None and args.example:
        raise ValueError(f"--example: solves a built-in problem, not '{args.file}'; give one")

    # Any: mypy would match float values against solve's w0 and p.
    options: dict[str, Any] = {}
    if args.time_limit is not None:
        if not args.time_limit > 0:
            raise ValueError(f"--time-limit: expected a positive number, got {args.time_limit}")
        options = {"time_limit": args.time_limit}
        if math.isfinite(args.time_limit):
            options["max_cpu_time"] = args.time_limit
    mpcc = example_mpcc() if args.example else _load_mpcc(args.file)
    source = "built in: fesd.mpcc.example_mpcc()" if args.example else str(args.file)
    start = time.perf_counter()
    with _exit_on_ctrl_c("mpcc"), _solver_output_to_stderr():
        result = solve(mpcc, args.method, **options)
    wall = time.perf_counter() - start
    phases: list[dict[str, Any]] = [
        {
            "name": ph.name,
            "nlps": int(ph.nlps),
            "lpecs": int(ph.lpecs),
            "ipopt_iterations": int(ph.ipopt_iterations),
            "time": _finite_or_none(ph.time),
        }
        for ph in result.phases
    ]
    solved = result.status == Status.SOLVED
    if args.json:
        out = {
            "problem": mpcc.name,
            "file": source,
            "method": args.method,
            "n_w": mpcc.n_w,
            "n_comp": mpcc.n_comp,
            "status": result.status,
            "solved": solved,
            "message": result.message,
            "objective": _finite_or_none(result.f),
            "comp_residual": _finite_or_none(result.comp_residual),
            "constraint_violation": _finite_or_none(result.constraint_violation),
            "stationarity": result.stationarity,
            "n_biactive": int(result.n_biactive),
            "time": _finite_or_none(result.cpu_time),
            "wall_time": wall,
            "phases": phases,
        }
        print(json.dumps(out, allow_nan=False))
    else:
        problem = [
            ("name", mpcc.name),
            ("file", source),
            (
                "size",
                f"{mpcc.n_w} variables, {int(mpcc.g.numel())} constraints, "
                f"{mpcc.n_comp} complementarity pairs",
            ),
            ("method", args.method),
        ]
        if args.time_limit is not None:
            problem.append(("time limit", f"{args.time_limit:g} s"))
        print(_table("problem", problem))
        print()
        rows = [
            ("status", result.status),
            ("message", result.message),
            ("objective", _fmt(result.f)),
            ("comp. residual", f"{result.comp_residual:.3e}  (max_i min(|G_i|, |H_i|))"),
            ("violation", f"{result.constraint_violation:.3e}  (bounds, g, G >= 0, H >= 0)"),
            ("stationarity", result.stationarity),
            ("n_biactive", str(result.n_biactive)),
            ("time", f"{result.cpu_time:.3f} s"),
        ]
        print(_table("result", rows))
        if phases:
            print()
            print(
                _table(
                    "phases",
                    [
                        (
                            ph["name"],
                            f"{ph['nlps']} NLPs, {ph['lpecs']} LPECs, "
                            f"{ph['ipopt_iterations']} IPOPT iterations, "
                            f"{ph['time'] or 0.0:.3f} s",
                        )
                        for ph in phases
                    ],
                )
            )
    if not solved:
        print(f"not solved ({result.status}): {result.message}", file=sys.stderr)
        return 1
    return 0


# -- fesd lecture -------------------------------------------------------------


def _add_lecture_arguments(parser: argparse.ArgumentParser) -> None:
    from fesd.gallery.lecture import EXPERIMENTS

    parser.add_argument(
        "name",
        metavar="NAME",
        choices=[*EXPERIMENTS, "all"],
        help=f"one of {', '.join(EXPERIMENTS)}, or all (every one, in the lecture's order)",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        type=Path,
        default=Path("."),
        help="directory for the PNG files (created if missing; default: .)",
    )


def _run_lecture(args: argparse.Namespace) -> int:
    from fesd.gallery.lecture import EXPERIMENTS, run

    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out: '{args.out}' exists and is not a directory")
    timings = []
    for name in names:
        result = run(name, args.out)
        print(result.report())
        print(f"time: {result.seconds:.1f} s\n", flush=True)
        timings.append((name, result.seconds))
    if len(names) > 1:
        width = max(len(n) for n, _ in timings) + 2
        print("time per experiment")
        for n, t in [*timings, ("total", sum(t for _, t in timings))]:
            print(f"  {n:<{width}}{t:.1f} s")
    return 0


# -- registry and entry point -------------------------------------------------

#: All subcommands, by name. Add a command by adding an entry.
SUBCOMMANDS: dict[str, Subcommand] = {
    "simulate": Subcommand(
        help="simulate a built-in system and compare with its exact solution",
        add_arguments=_add_simulate_arguments,
        run=_run_simulate,
    ),
    "ocp": Subcommand(
        help="solve a built-in optimal control problem with FESD and standard time stepping",
        add_arguments=_add_ocp_arguments,
        run=_run_ocp,
    ),
    "mpcc": Subcommand(
        help="solve one NOSBENCH MPCC (.json or .json.gz) with a fesd.mpcc method",
        add_arguments=_add_mpcc_arguments,
        run=_run_mpcc,
    ),
    "lecture": Subcommand(
        help="rerun an experiment of the FESD lecture: print its numbers, write its PNG",
        add_arguments=_add_lecture_arguments,
        run=_run_lecture,
    ),
}


class _SubcommandParser(argparse.ArgumentParser):
    """A sub-parser that reports arguments it does not know with its own usage.

    argparse hands a sub-parser's unknown arguments up to the top-level
    parser, whose error shows the top-level usage, which does not list the
    subcommand's options.
    """

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras


def build_parser() -> argparse.ArgumentParser:
    """The ``fesd`` argument parser with one sub-parser per entry of `SUBCOMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="fesd",
        description="Finite Elements with Switch Detection for Filippov systems.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(
        dest="command", metavar="COMMAND", required=True, parser_class=_SubcommandParser
    )
    for name, cmd in SUBCOMMANDS.items():
        sub = subparsers.add_parser(name, help=cmd.help, description=cmd.help)
        cmd.add_arguments(sub)
        sub.set_defaults(_run=cmd.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``fesd`` command line.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: 0 success, 1 computation failed, 2 usage error, 130
        interrupted (Ctrl-C).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    try:
        return args._run(args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Ctrl-C where no partial result is kept (fesd ocp between solves, fesd mpcc,
        # fesd lecture): one line, the shell's code for SIGINT (128 + 2).
        print(f"interrupted: fesd {args.command} stopped by Ctrl-C", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
