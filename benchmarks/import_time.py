"""How long ``import fesd`` takes, against ``import casadi`` (its floor) in the same run.

Each import runs in a fresh interpreter (``python -c``), alternating between the
modules so that the machine's load affects both alike; the time is measured inside
the interpreter around the import statement alone (interpreter start-up excluded).
As after an install, the imports use cached bytecode: the children write it to a
temporary ``PYTHONPYCACHEPREFIX`` (nothing is written next to the sources) in one
warm-up import each, not counted, even where ``PYTHONDONTWRITEBYTECODE`` is set.
``--no-bytecode-cache`` measures with every module compiled from source instead
(what a checkout with ``PYTHONDONTWRITEBYTECODE`` gets; casadi's installed
bytecode is still used).
Prints the median, minimum and maximum of ``--repeats`` runs per module and the
median difference fesd minus casadi (fesd's own share: numpy and casadi are part of
the casadi time). Also lists the modules a plain ``import fesd`` leaves out that are
loaded on first use (``scipy.optimize``, ``fesd.mpcc.active_set``, Matplotlib, ...).

The acceptance bound of issue 20: median ``import fesd`` under 0.8 s on the
development machine (2 cores, shared; ``import casadi`` about 0.4 s there).

Examples
--------
    python benchmarks/import_time.py [--repeats 7] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

#: Modules that must not be loaded by ``import fesd`` alone (loaded on first use).
LAZY = (
    "scipy",
    "scipy.optimize",
    "scipy.sparse",
    "scipy.integrate",
    "matplotlib",
    "fesd.mpcc.active_set",
    "fesd.plot",
    "fesd.reference",
    "fesd.systems",
    "fesd.gallery.ocp_examples",
)

_TIMER = "import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)"


def _child_env(cache: str | None) -> dict[str, str]:
    env = dict(os.environ)
    if cache is not None:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = cache
    return env


def import_seconds(module: str, env: dict[str, str]) -> float:
    """Wall seconds of ``import module`` in a fresh interpreter."""
    proc = subprocess.run(
        [sys.executable, "-c", _TIMER.format(module=module)],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
        env=env,
    )
    return float(proc.stdout.strip().splitlines()[-1])


def loaded_after_import(module: str, candidates: tuple[str, ...], env: dict[str, str]) -> list[str]:
    """Which of ``candidates`` are in ``sys.modules`` after ``import module``."""
    code = f"import sys, {module}; print(' '.join(m for m in {candidates!r} if m in sys.modules))"
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
        env=env,
    )
    return proc.stdout.split()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="fresh processes per module")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    parser.add_argument(
        "--no-bytecode-cache", action="store_true", help="compile fesd from source every time"
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="fesd-pycache-") as cache:
        env = _child_env(None if args.no_bytecode_cache else cache)
        if args.no_bytecode_cache:
            env["PYTHONDONTWRITEBYTECODE"] = "1"
        times: dict[str, list[float]] = {"casadi": [], "fesd": []}
        for module in times:
            import_seconds(module, env)  # warm-up: writes the bytecode cache
        for _ in range(args.repeats):
            for module in times:
                times[module].append(import_seconds(module, env))
        eager = loaded_after_import("fesd", LAZY, env)
    med = {m: statistics.median(v) for m, v in times.items()}
    for module, values in times.items():
        print(
            f"import {module:<7} median {med[module]:.3f} s  "
            f"(min {min(values):.3f}, max {max(values):.3f}, {len(values)} fresh processes)"
        )
    print(f"fesd's own share (median difference): {med['fesd'] - med['casadi']:.3f} s")
    cached = "compiled from source" if args.no_bytecode_cache else "from cached bytecode"
    print(f"fesd {cached}")
    print(f"loaded by import fesd of {', '.join(LAZY)}: {', '.join(eager) or 'none'}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {"times": times, "median": med, "eager": eager, "bytecode": cached}, fh, indent=2
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
