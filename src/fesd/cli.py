"""Command line interface: ``fesd <command> ...`` (also ``python -m fesd``).

Every subcommand is one `Subcommand` entry in `SUBCOMMANDS`: a function
adding its arguments to an `argparse` sub-parser and a function running it
on the parsed namespace and returning the exit code. Adding a command is
adding one entry.

Exit codes: 0 success, 1 the computation failed (its message is printed),
2 usage errors (from argparse, or a ``ValueError`` raised by fesd for an
invalid option value, printed as ``error: <message>``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fesd import __version__
from fesd.discretization.options import (
    CROSS_COMP_MODES,
    STEP_EQUILIBRATION_MODES,
    DiscretizationOptions,
)
from fesd.mpcc import HomotopyOptions
from fesd.results import SimResult
from fesd.rk import SCHEMES
from fesd.simulate import simulate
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
SIMULATE_DEFAULTS: dict[str, object] = {
    "scheme": "radau_iia",
    "n_stages": 2,
    "n_elements": 2,
    "n_steps": 20,
}
SYSTEM_DEFAULTS: dict[str, dict[str, object]] = {
    "spiral": {"n_steps": 30, "n_stages": 3},
}

_LABEL = 16  # label column width of the printed tables, as in SimResult.summary()


def _add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", choices=sorted(SYSTEMS), help="built-in benchmark system")
    parser.add_argument(
        "--plot", metavar="FILE.png", type=Path, help="save a plot of the result as PNG"
    )
    g = parser.add_argument_group("discretization")
    g.add_argument(
        "--scheme",
        metavar="S",
        help=f"Runge-Kutta scheme, one of {', '.join(SCHEMES)} (default: radau_iia)",
    )
    g.add_argument("--n-stages", metavar="N", type=int, help="RK stages (default: 2; spiral: 3)")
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


def _simulate_settings(args: argparse.Namespace) -> dict[str, object]:
    """Effective options: command line over per-system defaults over general defaults."""
    out = {**SIMULATE_DEFAULTS, **SYSTEM_DEFAULTS.get(args.system, {})}
    for key in ("scheme", "n_stages", "n_elements", "n_steps"):
        value = getattr(args, key)
        if value is not None:
            out[key] = value
    return out


def _fmt(value: float) -> str:
    return f"{value:.12g}"


def _table(title: str, rows: list[tuple[str, str]]) -> str:
    return "\n".join([title] + [f"  {k:<{_LABEL}}{v}" for k, v in rows])


def accuracy_rows(result: SimResult, bench: Benchmark, t_final: float) -> list[tuple[str, str]]:
    """Errors against the exact solution: final state, grid, switch times.

    For each exact switch time in ``[0, t_final]`` the nearest detected one
    is compared with it.
    """
    x_exact = np.asarray(bench.exact(t_final), dtype=float)
    err_final = float(np.max(np.abs(result.x_final - x_exact)))
    err_grid = max(
        float(np.max(np.abs(xn - np.asarray(bench.exact(float(tn)), dtype=float))))
        for tn, xn in zip(result.t, result.x, strict=True)
    )
    rows = [
        ("x*(T)", np.array2string(x_exact, precision=12, separator=", ")),
        ("|x(T) - x*(T)|", f"{err_final:.3e}  (inf-norm)"),
        ("max_n |x - x*|", f"{err_grid:.3e}  (over all element boundaries)"),
    ]
    detected = np.asarray(result.switch_times, dtype=float)
    expected = [float(ts) for ts in bench.switch_times if ts <= t_final]
    for ts in expected:
        if detected.size:
            nearest = float(detected[np.argmin(np.abs(detected - ts))])
            found = f"detected {_fmt(nearest)}  error {abs(nearest - ts):.3e}"
        else:
            found = "not detected"
        rows.append(("switch t*", f"{_fmt(ts)}  {found}"))
    extra = detected.size - len(expected)
    if extra > 0:
        rows.append(("switches", f"{detected.size} detected, {len(expected)} exact"))
    return rows


def _run_simulate(args: argparse.Namespace) -> int:
    cfg = _simulate_settings(args)
    if args.plot is not None:
        if args.plot.suffix.lower() != ".png":
            raise ValueError(f"--plot: expected a file name ending in .png, got '{args.plot}'")
        if not args.plot.parent.is_dir():
            raise ValueError(f"--plot: directory '{args.plot.parent}' does not exist")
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
    solver = HomotopyOptions() if args.comp_tol is None else HomotopyOptions(comp_tol=args.comp_tol)
    t_final = bench.t_final
    result = simulate(
        bench.model, bench.x0, t_final, cfg["n_steps"], discretization=disc, solver=solver
    )

    method = "standard time stepping" if args.standard else "FESD"
    settings = [
        ("system", f"{bench.name}: {bench.description.replace('``', '')}"),
        ("method", method),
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
        return 1
    print()
    print(_table("accuracy (vs exact solution x*)", accuracy_rows(result, bench, t_final)))

    if args.plot is not None:
        from fesd.plot import plot_simulation

        title = (
            f"{bench.name}: {method}, {disc.scheme} ($n_s$ = {disc.tableau.n_stages}), "
            f"{cfg['n_steps']} steps \u00d7 {disc.n_elements} elements"
        )
        try:
            plot_simulation(result, exact=bench.exact, path=args.plot, title=title)
        except OSError as err:
            print(f"error: cannot write {args.plot}: {err}", file=sys.stderr)
            return 1
        print(f"\nplot written to {args.plot}")
    return 0


# -- registry and entry point -------------------------------------------------

#: All subcommands, by name. Add a command by adding an entry.
SUBCOMMANDS: dict[str, Subcommand] = {
    "simulate": Subcommand(
        help="simulate a built-in system and compare with its exact solution",
        add_arguments=_add_simulate_arguments,
        run=_run_simulate,
    ),
}


def build_parser() -> argparse.ArgumentParser:
    """The ``fesd`` argument parser with one sub-parser per entry of `SUBCOMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="fesd",
        description="Finite Elements with Switch Detection for Filippov systems.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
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
        Exit code: 0 success, 1 computation failed, 2 usage error.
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


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
