"""The package's layers: nothing imports upward, and no modules import each other in a circle.

From the ground up: ``errors``, ``files``, the compiled ``_kernels``, ``_compat``,
``_deprecations``, ``_progress``; ``model``; ``control``; ``references``; ``sim``;
``studies``; ``plot``; ``viz``; ``ros2``; ``cli``. The package's ``__init__`` (the public
API) sits on top. Every import counts, function-level ones included, and so does a module
named as a literal to ``importlib.import_module`` or ``__import__``. A private name (a
module or a name that starts with one underscore) is private to the package that holds it:
``lumptrack.model._inertia`` may be imported inside ``lumptrack.model`` only,
``lumptrack._kernels`` anywhere in the package.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "lumptrack"

LAYERS = (
    (
        "errors",
        "files",
        "_kernels",
        "_compat",
        "_deprecations",
        "_progress",
        "_lifetime",
        "_numbers",
    ),
    ("model",),
    ("control",),
    ("references",),
    ("sim",),
    ("studies",),
    ("plot",),
    ("viz",),
    ("ros2",),
    ("cli", "__main__"),
)
TOP = len(LAYERS)  # the package's own __init__: the public API


def layer_of(module: str) -> int:
    """Layer of a dotted module name inside the package (``lumptrack.sim.plant`` -> 4)."""
    parts = module.split(".")
    if parts[0] != "lumptrack":
        raise ValueError(module)
    if len(parts) == 1:
        return TOP
    for level, names in enumerate(LAYERS):
        if parts[1] in names:
            return level
    raise AssertionError(f"{module} is in no layer: add it to LAYERS in {Path(__file__).name}")


def imported_names(module: str, source: str, known: set[str]) -> set[str]:
    """Every dotted name ``source`` imports (``lumptrack.sim.plant.Plant``), at any depth."""
    package = _package_of(module, known)
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.update(f"{base}.{alias.name}" for alias in node.names)
        elif _imports_by_name(node):  # importlib.import_module("lumptrack.plot") counts too
            found.add(node.args[0].value)
    return found


def _imports_by_name(node: ast.AST) -> bool:
    """``import_module("a.b")`` or ``__import__("a.b")`` with the module named as a literal."""
    if not (isinstance(node, ast.Call) and node.args):
        return False
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
    first = node.args[0]
    return (
        name in ("import_module", "__import__")
        and isinstance(first, ast.Constant)
        and isinstance(first.value, str)
    )


def _package_of(module: str, known: set[str]) -> str:
    return module if module in _packages(known) else module.rsplit(".", 1)[0]


def imported_modules(module: str, source: str, known: set[str]) -> set[str]:
    """Every package module that ``source`` imports, at any depth of the code."""
    found: set[str] = set()
    for name in imported_names(module, source, known):
        while name and name not in known:  # `from module import function` -> module
            name = name.rpartition(".")[0]
        if name and name != module:
            found.add(name)
    return found


def _packages(known: set[str]) -> set[str]:
    return {m.rpartition(".")[0] for m in known if "." in m}


def import_graph(sources: dict[str, str]) -> dict[str, set[str]]:
    known = set(sources)
    return {m: imported_modules(m, s, known) for m, s in sources.items()}


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    return sorted(
        f"{m} (layer {layer_of(m)}) imports {d} (layer {layer_of(d)})"
        for m, deps in graph.items()
        for d in deps
        if layer_of(d) > layer_of(m)
    )


def private_imports(sources: dict[str, str]) -> list[str]:
    """Imports of a private name from outside the package it is private to."""
    known = set(sources)
    found = []
    for module, source in sources.items():
        package = _package_of(module, known)
        for name in imported_names(module, source, known):
            owner = _private_to(name, known)
            if owner is not None and not (package == owner or package.startswith(owner + ".")):
                found.append(f"{module} imports {name}, private to {owner}")
    return sorted(found)


def _private_to(name: str, known: set[str]) -> str | None:
    """The package a dotted name is private to (its first ``_part``'s holder), or None."""
    parts = name.split(".")
    for i, part in enumerate(parts):
        if part.startswith("_") and not part.startswith("__"):
            return _package_of(".".join(parts[:i]), known)
    return None


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Import circles (strongly connected components of more than one module)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(m: str) -> None:
        index[m] = low[m] = len(index)
        stack.append(m)
        for d in graph.get(m, ()):
            if d not in index:
                visit(d)
                low[m] = min(low[m], low[d])
            elif d in stack:
                low[m] = min(low[m], index[d])
        if low[m] == index[m]:
            component = []
            while True:
                x = stack.pop()
                component.append(x)
                if x == m:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for m in sorted(graph):
        if m not in index:
            visit(m)
    return found


def package_sources() -> dict[str, str]:
    sources = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = ("lumptrack", *path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        sources[".".join(parts)] = path.read_text()
    return sources


def test_every_module_has_a_layer():
    for module in package_sources():
        layer_of(module)


def test_no_module_imports_from_a_higher_layer():
    assert upward_imports(import_graph(package_sources())) == []


def test_no_import_circles():
    assert circles(import_graph(package_sources())) == []


def test_no_private_name_is_imported_across_packages():
    assert private_imports(package_sources()) == []


def test_the_checks_can_fail():
    sources = package_sources()
    sources["lumptrack.model.robots"] += "\nfrom lumptrack.sim.plant import Plant\n"
    sources["lumptrack.sim.io"] += "\ndef f():\n    from lumptrack.sim import metrics\n"
    graph = import_graph(sources)
    assert upward_imports(graph) == [
        "lumptrack.model.robots (layer 1) imports lumptrack.sim.plant (layer 4)"
    ]
    circle = {"lumptrack.sim.io", "lumptrack.sim.metrics", "lumptrack.sim.simulate"}
    assert any(circle <= set(c) for c in circles(graph))
    sources["lumptrack.control.tuning"] += "\nfrom lumptrack.model._inertia import x\n"
    sources["lumptrack.sim.plant"] += "\ndef g():\n    from ..model.robots import _home\n"
    sources["lumptrack.model.robots"] += "\nfrom lumptrack import _kernels\n"  # allowed
    assert private_imports(sources) == [
        "lumptrack.control.tuning imports lumptrack.model._inertia.x, private to lumptrack.model",
        "lumptrack.sim.plant imports lumptrack.model.robots._home, private to lumptrack.model",
    ]


def test_a_result_that_imported_plotting_by_name_would_be_caught():
    # the seam of SimulationResult.plot: the core must not reach lumptrack.plot by any
    # route, an import statement or a module named as data to importlib
    sources = package_sources()
    known = set(sources)
    assert "lumptrack.plot" in imported_modules("lumptrack", sources["lumptrack"], known)
    core = "lumptrack.sim.simulate"
    assert upward_imports({core: imported_modules(core, sources[core], known)}) == []
    for call, target in (
        ('importlib.import_module("lumptrack.plot")', "lumptrack.plot"),
        ('__import__("lumptrack.plot.paper")', "lumptrack.plot.paper"),
        ("import_module('lumptrack.plot')", "lumptrack.plot"),
    ):
        changed = sources[core] + f"\ndef plot(result):\n    return {call}\n"
        assert upward_imports({core: imported_modules(core, changed, known)}) == [
            f"{core} (layer 4) imports {target} (layer 6)"
        ]


@pytest.mark.parametrize(
    ("module", "source", "expected"),
    [
        (
            "lumptrack.sim.plant",
            "from lumptrack import _kernels as kernels",
            {"lumptrack._kernels"},
        ),
        ("lumptrack.sim.plant", "from . import friction", {"lumptrack.sim.friction"}),
        ("lumptrack.sim.plant", "from ..model.robots import Robot", {"lumptrack.model.robots"}),
        ("lumptrack.cli", "def f():\n    import lumptrack.viz", {"lumptrack.viz"}),
        ("lumptrack.sim.plant", "import numpy as np", set()),
    ],
)
def test_imports_are_read_in_every_form(module, source, expected):
    assert imported_modules(module, source, set(package_sources())) == expected


def test_the_public_api_is_listed_once_and_every_name_resolves():
    import lumptrack

    assert len(lumptrack.__all__) == len(set(lumptrack.__all__))
    for name in lumptrack.__all__:
        assert getattr(lumptrack, name) is not None
    assert "paper_scenario" not in lumptrack.__all__  # studies are not the toolkit
    with pytest.warns(DeprecationWarning, match="lumptrack.studies.paper"):
        from lumptrack.studies.paper import paper_scenario

        assert lumptrack.paper_scenario is paper_scenario
