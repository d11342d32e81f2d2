"""Provision and call the nosnoc_py yardstick, isolated in its own virtual environment.

fesd is benchmarked against the published ``nosnoc==0.2.0`` (nosnoc_py). nosnoc is only a
yardstick: it is never a dependency of fesd and is never imported into fesd's interpreter.
It lives in a separate venv and is driven through ``benchmarks/nosnoc_runner.py`` in a
subprocess that exchanges JSON. This module uses the standard library only.

    from nosnoc_venv import ensure_nosnoc_venv, run_nosnoc

    python = ensure_nosnoc_venv()
    result = run_nosnoc({"problem": "spiral", "n_s": 3, "n_fe": 2, "n_steps": 30}, python)
    print(result["x_final"], result["ms_per_step"], result["nlp_solves_total"])

Set ``NOSNOC_PYTHON`` to the python executable of an existing environment that has nosnoc
0.2.0 installed to skip creating ``benchmarks/.nosnoc-venv``. The spec and result fields
are documented in ``nosnoc_runner.py``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

BENCHMARKS_DIR = Path(__file__).resolve().parent
DEFAULT_VENV = BENCHMARKS_DIR / ".nosnoc-venv"
RUNNER = BENCHMARKS_DIR / "nosnoc_runner.py"
NOSNOC_VERSION = "0.2.0"
REQUIREMENTS = (f"nosnoc=={NOSNOC_VERSION}", "casadi", "numpy", "scipy", "matplotlib")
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


def ensure_nosnoc_venv(path: Path = DEFAULT_VENV) -> Path:
    """Return a python executable that has nosnoc 0.2.0, creating a venv at ``path`` if needed.

    If the environment variable ``NOSNOC_PYTHON`` is set, that interpreter is used (and only
    checked, never modified). Otherwise the venv at ``path`` is created with
    ``python -m venv`` when missing, and ``nosnoc==0.2.0 casadi numpy scipy matplotlib`` are
    pip-installed into it when ``import nosnoc`` fails there.
    """
    override = os.environ.get(ENV_OVERRIDE)
    if override:
        python = Path(override)
        if not has_nosnoc(python):
            raise NosnocRunError(
                f"{ENV_OVERRIDE}={override} cannot import nosnoc=={NOSNOC_VERSION}, casadi, numpy"
            )
        return python

    path = Path(path)
    python = venv_python(path)
    if has_nosnoc(python):
        return python
    try:
        if not python.exists():
            subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
        subprocess.run(
            [str(python), "-m", "pip", "install", *REQUIREMENTS],
            check=True,
            env=_isolated_env(),
        )
    except (OSError, subprocess.CalledProcessError) as err:
        raise NosnocRunError(f"could not set up the nosnoc venv at {path}: {err}") from err
    if not has_nosnoc(python):
        raise NosnocRunError(f"nosnoc=={NOSNOC_VERSION} still not importable with {python}")
    return python


def run_nosnoc(
    spec: dict[str, Any],
    python: Path | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    runner: Path | None = None,
) -> dict[str, Any]:
    """Run ``nosnoc_runner.py`` on ``spec`` with ``python`` and return its JSON result.

    The spec is sent as JSON on stdin; the runner prints one JSON object on stdout (nosnoc's
    own output goes to stderr). ``python`` defaults to ``ensure_nosnoc_venv()``. ``runner``
    selects another runner script with the same JSON protocol (default ``RUNNER``, the
    simulation runner; e.g. ``nosnoc_ocp_runner.py`` for optimal control). Raises
    ``NosnocRunError`` on timeout, a non-zero exit status or a result with ``ok`` false.
    """
    if python is None:
        python = ensure_nosnoc_venv()
    try:
        proc = subprocess.run(
            [str(python), str(RUNNER if runner is None else runner)],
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


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python benchmarks/nosnoc_venv.py '<json spec>'`` (or the spec on stdin)."""
    args = sys.argv[1:] if argv is None else argv
    spec = json.loads(args[0] if args else sys.stdin.read())
    print(json.dumps(run_nosnoc(spec), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
