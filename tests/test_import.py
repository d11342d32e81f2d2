"""``import fesd`` loads the simulation core only; SciPy, Matplotlib, the OCP layer and
the active-set MPCC method load on first use, behind the same public names.

(How long the import takes is measured by benchmarks/import_time.py, not here.)
"""

from __future__ import annotations

import subprocess
import sys

import fesd
import fesd.mpcc

#: Loaded by none of ``import fesd``: each took a large part of its 2.4-2.9 s before.
HEAVY = (
    "scipy",
    "matplotlib",
    "fesd.optimal_control",
    "fesd.mpcc.active_set",
    "fesd.mpcc.methods",
    "concurrent.futures",
)


def _run(code: str) -> list[str]:
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split()


def test_import_fesd_loads_no_heavy_module() -> None:
    loaded = _run(f"import sys, fesd; print(*[m for m in {HEAVY!r} if m in sys.modules])")
    assert loaded == []


def test_a_simulation_needs_no_scipy() -> None:
    code = (
        "import sys, casadi as ca, fesd\n"
        "x = ca.SX.sym('x')\n"
        "r = fesd.simulate(fesd.FilippovModel(x, c=x, fields=[1.0, 3.0]), [-1.0], 1.0, 4)\n"
        "print(r.status, *[m for m in ('scipy', 'fesd.optimal_control') if m in sys.modules])\n"
    )
    assert _run(code) == ["solved"]


def test_lazy_names_resolve_to_their_definitions() -> None:
    from fesd.mpcc import active_set, methods
    from fesd.optimal_control import Constraint, Cost, FreeTime, Ocp, OcpOptions

    assert (fesd.Ocp, fesd.OcpOptions, fesd.Constraint, fesd.Cost, fesd.FreeTime) == (
        Ocp,
        OcpOptions,
        Constraint,
        Cost,
        FreeTime,
    )
    assert fesd.mpcc.ActiveSetOptions is active_set.ActiveSetOptions
    assert fesd.mpcc.ActiveSetSolver is active_set.ActiveSetSolver
    assert fesd.mpcc.classify_stationarity is active_set.classify_stationarity
    # The function, not a module of that name.
    assert fesd.mpcc.solve is methods.solve and callable(fesd.mpcc.solve)
    assert fesd.mpcc.METHODS is methods.METHODS
    assert fesd.mpcc.DEFAULT_METHOD == "active_set"


def test_every_public_name_resolves_and_is_listed_by_dir() -> None:
    for module in (fesd, fesd.mpcc):
        for name in module.__all__:
            assert getattr(module, name) is not None, name
        assert set(module.__all__) <= set(dir(module))


def test_from_imports_of_lazy_names_in_a_fresh_process() -> None:
    # Before any attribute access: from-imports go through the module __getattr__.
    code = (
        "from fesd import Ocp, OcpOptions\n"
        "from fesd.mpcc import solve, METHODS, ActiveSetOptions\n"
        "import fesd.mpcc\n"
        "print(Ocp.__name__, callable(solve), sorted(METHODS)[0], ActiveSetOptions.__name__,\n"
        "      fesd.mpcc.solve is solve)\n"
    )
    assert _run(code) == ["Ocp", "True", "active_set", "ActiveSetOptions", "True"]


def test_unknown_names_still_raise_attribute_error() -> None:
    for module, prefix in ((fesd, "fesd"), (fesd.mpcc, "fesd.mpcc")):
        try:
            module.no_such_name  # noqa: B018
        except AttributeError as err:
            assert str(err) == f"module '{prefix}' has no attribute 'no_such_name'"
        else:
            raise AssertionError(f"{prefix}.no_such_name did not raise")
