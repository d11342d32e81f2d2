"""Protocol plumbing of the nosnoc runner script ``nosnoc_runner.py``.

The runner runs INSIDE the separate virtual environment that has the published
``nosnoc==0.2.0`` installed (see ``README.md``) and speaks one protocol in both its modes: one JSON
spec in (``--spec`` or stdin), one JSON result object out on stdout, nosnoc's own output
redirected to stderr. This module holds the parts of that protocol and of the result that
its two modes have in common:

* ``serve``: stdout redirection, spec reading, error reporting and the JSON result;
* ``jsonable``: conversion of enums, dataclasses, numpy values and non-finite floats to
  plain JSON (also used by ``vs_nosnoc.py`` on the fesd side);
* ``apply_options``: set the chosen options on ``NosnocOpts`` and report them;
* ``enum_member``: case-insensitive lookup of an option enum by name;
* ``result_preamble`` (``package_versions``, ``effective_settings``): the fields every
  result starts with, what it reports about the environment and the nosnoc options;
* ``timing_fields``: the timing fields of the result (build once, best of repeats);
* ``best_of``: the best time of repeated calls (also used by ``contact.py`` and
  ``simulator_batch.py``);
* ``theta_jump_times``: switch detection from theta jumps between finite elements.

It uses only the standard library, numpy and casadi (never fesd, and not nosnoc itself, whose
version is read from the package metadata). The runner is executed as a script, so its
directory, which is also this module's, is ``sys.path[0]`` and ``import runner_common`` works.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from enum import Enum
from importlib.metadata import version
from typing import Any

import casadi as ca
import numpy as np

#: Threshold on the change of theta between consecutive finite elements that marks a switch
#: (the value nosnoc uses in ``get_results_from_primal_vector``).
SWITCH_THETA_JUMP = 0.1

#: ``NosnocOpts`` attributes reported in a result's ``settings_effective``: their values after
#: ``opts.preprocess()`` (explicitly set ones and nosnoc's defaults).
EFFECTIVE_SETTINGS = (
    "pss_mode",
    "irk_scheme",
    "irk_representation",
    "n_s",
    "N_finite_elements",
    "terminal_time",
    "use_fesd",
    "cross_comp_mode",
    "mpcc_mode",
    "constraint_handling",
    "step_equilibration",
    "rho_h",
    "gamma_h",
    "use_upper_bound_h",
    "comp_tol",
    "sigma_0",
    "sigma_N",
    "homotopy_update_rule",
    "homotopy_update_slope",
    "max_iter_homotopy",
    "initialization_strategy",
    "do_polishing_step",
    "print_level",
)


def jsonable(value: Any) -> Any:
    """Convert enums, dataclasses, numpy scalars/arrays and non-finite floats (-> None) to
    plain JSON values."""
    if isinstance(value, Enum):
        return value.name
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return jsonable(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def enum_member(enum_cls: Any, name: Any) -> Any:
    """The member of ``enum_cls`` called ``name`` (case-insensitive); ValueError otherwise."""
    try:
        return enum_cls[str(name).upper()]
    except KeyError:
        members = [m.name for m in enum_cls]
        raise ValueError(f"{name!r} is not a {enum_cls.__name__}: {members}") from None


def apply_options(opts: Any, explicit: dict[str, Any]) -> dict[str, Any]:
    """Set the options ``explicit`` on ``opts``; return them as JSON (``settings_used``)."""
    for key, value in explicit.items():
        setattr(opts, key, value)
    return {k: jsonable(v) for k, v in explicit.items()}


def package_versions() -> dict[str, str]:
    """Versions of nosnoc, casadi, numpy and python in this (the nosnoc) environment."""
    return {
        "nosnoc_version": version("nosnoc"),
        "casadi_version": ca.__version__,
        "numpy_version": np.__version__,
        "python_version": platform.python_version(),
    }


def effective_settings(opts: Any, extra_keys: Iterable[str] = ()) -> dict[str, Any]:
    """``EFFECTIVE_SETTINGS`` and ``extra_keys`` of a (preprocessed) ``NosnocOpts``, plus the
    IPOPT options under ``"ipopt"``."""
    out = {k: jsonable(getattr(opts, k)) for k in (*EFFECTIVE_SETTINGS, *extra_keys)}
    out["ipopt"] = {k: jsonable(v) for k, v in opts.opts_casadi_nlp["ipopt"].items()}
    return out


def result_preamble(
    spec: dict[str, Any],
    opts: Any,
    explicit: dict[str, Any],
    notes: list[str],
    extra_setting_keys: Iterable[str] = (),
) -> dict[str, Any]:
    """The fields a successful result starts with.

    ``ok``, the normalized ``spec``, the package versions, ``settings_used`` (the options
    the runner set, ``explicit``), ``settings_effective`` (see ``effective_settings``) and
    the runner's ``notes``.
    """
    return {
        "ok": True,
        "spec": spec,
        **package_versions(),
        "settings_used": explicit,
        "settings_effective": effective_settings(opts, extra_setting_keys),
        "notes": notes,
    }


def best_of(
    run: Callable[[], Any], repeats: int, clock: Callable[[], float] = time.process_time
) -> tuple[float, Any]:
    """(best seconds by ``clock``, last return value) of ``repeats`` calls of ``run``."""
    best, out = math.inf, None
    for _ in range(repeats):
        start = clock()
        out = run()
        best = min(best, clock() - start)
    return best, out


def timing_fields(build_time: float, solve_times: Sequence[float]) -> dict[str, Any]:
    """Timing fields of a result: the one-time build and the best of the repeated solves."""
    best = min(solve_times)
    return {
        "build_time_s": build_time,
        "solve_time_s": best,
        "solve_times_s": list(solve_times),
        "wall_time_s": best,
    }


def theta_jump_times(thetas: Iterable[Any], t_grid: np.ndarray) -> list[float]:
    """Times ``t_grid[k]`` of the finite-element boundaries across which theta jumps.

    ``thetas`` holds one theta vector per finite element (in time order); a switch is
    recorded at boundary ``k`` when some component changes by more than
    ``SWITCH_THETA_JUMP`` from element ``k - 1`` to element ``k``.
    """
    per_fe = [np.ravel(th) for th in thetas]
    return [
        float(t_grid[k])
        for k in range(1, len(per_fe))
        if np.max(np.abs(per_fe[k] - per_fe[k - 1])) > SWITCH_THETA_JUMP
    ]


def read_spec(argv: list[str] | None, description: str) -> dict[str, Any]:
    """The JSON spec object from ``--spec`` or, when that is omitted, from stdin.

    Empty input is the empty spec ``{}``.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--spec", help="JSON spec; read from stdin when omitted")
    args = parser.parse_args(argv)
    text = args.spec if args.spec is not None else sys.stdin.read()
    spec = json.loads(text) if text.strip() else {}
    if not isinstance(spec, dict):
        raise ValueError("the spec must be a JSON object")
    return spec


def serve(
    handle: Callable[[dict[str, Any]], dict[str, Any]],
    argv: list[str] | None,
    description: str,
) -> int:
    """Run ``handle(spec)`` on the spec and write its result as one JSON line to stdout.

    Everything else written to file descriptor 1 while this runs (Python prints and C/C++
    output of casadi/IPOPT) goes to stderr instead. Any exception (including a bad spec) is
    reported as ``{"ok": false, "error": ..., "traceback": ...}``; the return value is the
    exit status, 0 on success and 1 on failure.
    """
    # Keep a private handle on the real stdout for the single JSON result.
    sys.stdout.flush()
    result_fd = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    status = 0
    try:
        result = handle(read_spec(argv, description))
    except Exception as err:  # report any failure as JSON, too
        result = {"ok": False, "error": f"{type(err).__name__}: {err}"}
        result["traceback"] = traceback.format_exc()
        status = 1
    sys.stderr.flush()
    with os.fdopen(result_fd, "w") as result_stream:
        result_stream.write(json.dumps(jsonable(result), allow_nan=False) + "\n")
    return status
