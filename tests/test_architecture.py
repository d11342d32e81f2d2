"""The layout of the package (docs/architecture.md), read from the source's imports.

Every module of ``src/fesd`` sits in a layer; a module imports only from its own
layer or earlier ones (model -> reformulation -> discretization -> MPCC ->
results -> applications -> plotting -> gallery -> CLI), the import graph has no
cycle, a package is entered through its ``__init__`` from outside it, and no
module reads another module's underscored names.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
ROOT = SRC.parent

#: The layers, earliest first: a module's layer is that of the longest prefix listed.
LAYERS: tuple[tuple[str, ...], ...] = (
    # What the user writes, and what everything checks and counts with.
    (
        "fesd._validate",
        "fesd.numeric",
        "fesd.status",
        "fesd.progress",
        "fesd.codegen",
        "fesd.model",
        "fesd.systems",
        "fesd.reference",
        "fesd.contact.model",
        "fesd.contact.reference",
    ),
    # Model -> complementarity system (Stewart, Heaviside, smoothing; time freezing).
    ("fesd.reformulation", "fesd.contact.time_freezing"),
    # Runge-Kutta tableaus, elements, FESD intervals.
    ("fesd.rk", "fesd.discretization"),
    # MPCC data and solvers.
    ("fesd.mpcc",),
    # Result objects and the trajectory core.
    ("fesd.results",),
    # Applications.
    ("fesd.simulation", "fesd.optimal_control"),
    # Applications for mechanical systems, built on the ones above.
    ("fesd.contact.simulate", "fesd.contact.ocp", "fesd.contact"),
    # Figures.
    ("fesd.plot", "fesd.contact.plot"),
    # The lecture's experiments and examples (with their figures).
    ("fesd.gallery",),
    # The command line.
    ("fesd.cli", "fesd.__main__"),
)

#: Packages whose modules are their front doors (the folder has no re-exports).
FOLDERS = ("fesd.gallery",)
#: Modules that are front doors of their own beside their package's: each has its API
#: page, and stays out of the package's __init__ so that ``import fesd.contact`` loads
#: neither SciPy nor Matplotlib.
OWN_DOORS = ("fesd.contact.reference", "fesd.contact.plot")


def _modules() -> dict[str, Path]:
    found = {}
    for path in sorted((SRC / "fesd").rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


MODULES = _modules()
PACKAGES = {name for name, path in MODULES.items() if path.name == "__init__.py"}


def _imports(path: Path) -> list[tuple[int, str, list[str]]]:
    """(line, module, names) of every ``fesd`` import, at any depth of the file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fesd"):
            found.append((node.lineno, node.module, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("fesd"):
                    found.append((node.lineno, alias.name, []))
    return found


def _targets(module: str, names: list[str]) -> list[str]:
    """The modules an import loads: ``from fesd.a import b`` is ``fesd.a.b`` if that is
    a module, else ``fesd.a``."""
    subs = [f"{module}.{n}" for n in names if f"{module}.{n}" in MODULES]
    return subs if subs and len(subs) == len(names) else [module, *subs]


def _layer(module: str) -> int:
    best, rank = -1, None
    for i, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), i
    if rank is None:
        raise AssertionError(f"{module} is in no layer: add it to LAYERS (docs/architecture.md)")
    return rank


def _package(module: str) -> str:
    """The package a module belongs to (a package's __init__ belongs to itself)."""
    return module if module in PACKAGES else module.rpartition(".")[0]


GRAPH = {
    name: [(line, t) for line, mod, names in _imports(path) for t in _targets(mod, names)]
    for name, path in MODULES.items()
}


def test_every_module_has_a_layer() -> None:
    for name in MODULES:
        if name != "fesd":
            _layer(name)


@pytest.mark.parametrize("name", sorted(set(MODULES) - {"fesd"}))
def test_no_module_imports_a_later_layer(name: str) -> None:
    upward = [
        f"line {line}: {target}"
        for line, target in GRAPH[name]
        if target in MODULES and target != "fesd" and _layer(target) > _layer(name)
    ]
    assert not upward, f"{name} (layer {_layer(name)}) imports later layers: {upward}"


def test_the_import_graph_has_no_cycle() -> None:
    edges = {n: {t for _, t in GRAPH[n] if t in MODULES and t != n} for n in MODULES}
    # A package importing its own modules is its front door, not a cycle; a module
    # importing its own package's __init__ would be one.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt) :] + [nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state and node != "fesd":
            visit(node)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_other_packages_are_entered_through_their_init(name: str) -> None:
    here = _package(name)
    past_the_door = []
    for line, target in GRAPH[name]:
        if target not in MODULES or target in PACKAGES or target in OWN_DOORS:
            continue
        there = _package(target)
        if there in (here, "fesd") or there in FOLDERS or name == "fesd":
            continue
        # A subpackage may use its parent package's modules.
        if here.startswith(there + "."):
            continue
        past_the_door.append(f"line {line}: {target}")
    assert not past_the_door, f"{name} imports past a package's __init__: {past_the_door}"


def _python_files() -> list[Path]:
    files = [*MODULES.values()]
    for folder in ("benchmarks", "examples"):
        files += sorted((ROOT / folder).glob("*.py"))
    return files


def test_no_underscored_name_is_imported_from_another_module() -> None:
    found = []
    for path in _python_files():
        for line, module, names in _imports(path):
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private:
                found.append(f"{path.relative_to(ROOT)}:{line}: {module} {private}")
    assert not found, found
