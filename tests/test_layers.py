"""The plan of the house, held: every module of the package imports only from its own layer
or the layers below (README's Layout), and no import runs in a circle.

The graph is read from the source with ``ast``: every ``import`` and ``from … import`` of a
``qprender`` module, and every ``"qprender.module:attribute"`` string (a registry's lazy
target is an import that runs later). Imports under ``if TYPE_CHECKING:`` are type-level:
they must go downward like any other, but never run, so they are left out of the circle
check (the device schemas' methods take the run they belong to).

The layers, bottom up: the rendering core (0), the devices and the loop (1), the
application (2). The package's ``__init__`` is the façade: it may name the device layer
lazily (``qprender.load_device``), never the application.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

from .helpers import ROOT

PACKAGE = ROOT / "qprender"

#: module prefixes of each layer (a module belongs to the first prefix that matches it)
LAYERS: dict[int, tuple[str, ...]] = {
    0: ("qprender.arrays", "qprender.errors", "qprender.state", "qprender.linalg",
        "qprender.validation", "qprender.kernels", "qprender.problem", "qprender.plan",
        "qprender.strategies", "qprender.constraints", "qprender.solvers", "qprender.render",
        "qprender.guard", "qprender.projection", "qprender.passivity", "qprender.registry"),
    1: ("qprender.kinematics", "qprender.device", "qprender.device_description",
        "qprender.sim", "qprender.can", "qprender.stiffness", "qprender.scenarios",
        "qprender.control", "qprender.batch", "qprender.resources", "qprender.yamlio",
        "qprender.outputs"),
    2: ("qprender.app", "qprender.__main__"),
}
FACADE = "qprender"
LAYER_NAMES = {0: "the rendering core", 1: "the devices and the loop", 2: "the application"}
TARGET = re.compile(r"^(qprender(?:\.\w+)+):[\w.]+$")


def module_name(path: Path, root: Path = PACKAGE) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _type_checking_lines(tree: ast.Module) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                for sub in ast.walk(child):
                    if hasattr(sub, "lineno"):
                        lines.add(sub.lineno)
    return lines


def imports(root: Path = PACKAGE) -> dict[str, dict[str, bool]]:
    """module → {imported module: runs at import or call time (False: type-level only)}."""
    files = {module_name(p, root): p for p in root.rglob("*.py")}
    graph: dict[str, dict[str, bool]] = {}
    for name, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        typed = _type_checking_lines(tree)
        is_package = path.name == "__init__.py"
        out: dict[str, bool] = {}

        def add(target: str, runs: bool, out: dict[str, bool] = out,
                name: str = name) -> None:
            while target and target not in files:
                target = target.rpartition(".")[0]  # an attribute of a module
            if target and target != name:
                out[target] = out.get(target, False) or runs

        for node in ast.walk(tree):
            runs = getattr(node, "lineno", 0) not in typed
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("qprender"):
                        add(alias.name, runs)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                if not module.startswith("qprender"):
                    continue
                for alias in node.names:
                    add(f"{module}.{alias.name}", runs)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                match = TARGET.match(node.value)
                if match:
                    add(match.group(1), True)  # a registry's target: imported when used
        graph[name] = out
    return graph


def layer_of(module: str) -> int | None:
    if module == FACADE:
        return None
    for layer, prefixes in LAYERS.items():
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return layer
    raise AssertionError(f"{module} is in no layer: add it to tests/test_layers.py LAYERS "
                         "(and README's Layout)")


def upward(graph: Mapping[str, Mapping[str, bool]]) -> list[str]:
    """Every import that runs back up, and every façade import of the application."""
    found = []
    for module, targets in graph.items():
        for target in targets:
            a, b = layer_of(module), layer_of(target)
            if a is None:
                if b == 2:
                    found.append(f"{module} (the façade) -> {target} ({LAYER_NAMES[2]})")
            elif b is not None and b > a:
                found.append(f"{module} ({LAYER_NAMES[a]}) -> {target} ({LAYER_NAMES[b]})")
    return sorted(found)


def circles(graph: Mapping[str, Mapping[str, bool]]) -> list[list[str]]:
    """The import circles among the imports that run (Tarjan's strongly connected
    components of more than one module, or a module that imports itself)."""
    edges = {m: [t for t, runs in ts.items() if runs] for m, ts in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, []):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in edges:
        if v not in index:
            visit(v)
    return found


def planted(graph: Mapping[str, Mapping[str, bool]],
            extra: Iterable[tuple[str, str]]) -> dict[str, dict[str, bool]]:
    out = {m: dict(ts) for m, ts in graph.items()}
    for a, b in extra:
        out[a][b] = True
    return out


GRAPH = imports()


def test_every_module_has_a_layer() -> None:
    for module in GRAPH:
        layer_of(module)


def test_no_import_runs_back_up() -> None:
    assert upward(GRAPH) == []


def test_no_import_circle() -> None:
    assert circles(GRAPH) == []


def test_the_core_registry_names_nothing_in_the_application() -> None:
    assert not any(t.startswith("qprender.app") for t in GRAPH["qprender.registry"])


@pytest.mark.parametrize("edge, expected", [
    (("qprender.state", "qprender.app.config"),
     "qprender.state (the rendering core) -> qprender.app.config (the application)"),
    (("qprender.strategies.actuator_space", "qprender.kinematics.hand"),
     "qprender.strategies.actuator_space (the rendering core) -> qprender.kinematics.hand "
     "(the devices and the loop)"),
    (("qprender.sim.simulator", "qprender.app.schemas.devices"),
     "qprender.sim.simulator (the devices and the loop) -> qprender.app.schemas.devices "
     "(the application)"),
])
def test_a_planted_upward_import_is_found(edge: tuple[str, str], expected: str) -> None:
    assert upward(planted(GRAPH, [edge])) == [expected]


def test_a_planted_circle_is_found() -> None:
    assert circles(planted(GRAPH, [("qprender.linalg", "qprender.state")])) == [
        ["qprender.linalg", "qprender.state"]]


def test_a_registry_target_string_is_an_import(tmp_path: Path) -> None:
    """A registry table in the core naming a schema of the application (as
    ``qprender/registry.py`` did before the schemas got rooms of their own) is found."""
    package = tmp_path / "qprender"
    (package / "app").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "app" / "__init__.py").write_text("")
    (package / "app" / "config.py").write_text("class NaiveSchema: ...\n")
    (package / "registry.py").write_text(
        'TABLE = {"naive": "qprender.app.config:NaiveSchema"}\n')
    assert imports(package)["qprender.registry"] == {"qprender.app.config": True}


#: What the study's report and figures may import from the study package: its data
#: (results), and the figures (the report draws them). Everything else there computes.
STUDY = "qprender.app.study"
REPORTING = {f"{STUDY}.report", f"{STUDY}.figures"}
REPORTING_MAY_IMPORT = {f"{STUDY}.results", f"{STUDY}.figures"}


def computing_imports(graph: Mapping[str, Mapping[str, bool]]) -> list[str]:
    """Every import of the report or the figures of a study module that computes (the
    runner, the experiment, the statistics, the reachable set, ...), at run time."""
    return sorted(f"{module} -> {target}" for module in REPORTING
                  for target, runs in graph[module].items()
                  if runs and target.startswith(STUDY) and target not in REPORTING_MAY_IMPORT)


def test_the_study_report_and_figures_import_nothing_that_computes() -> None:
    """The study computes, then reports: the report and the figures read a StudyResult
    (before, the report imported the runner's trajectories and reachable set and the
    figures the experiment's energy curve)."""
    assert computing_imports(GRAPH) == []


def test_a_planted_computing_import_of_the_report_is_found() -> None:
    assert computing_imports(planted(GRAPH, [(f"{STUDY}.report", f"{STUDY}.runner")])) == [
        f"{STUDY}.report -> {STUDY}.runner"]


#: The tests mirror the code: a module ``qprender.<package>.<module>`` of the core or of the
#: device layer is tested in ``tests/test_<package>.py`` (where the package is the unit:
#: the strategies, the constraints, the solvers, ...), ``tests/test_<module>.py`` or
#: ``tests/test_<package>_<module>.py``; a top-level module in ``tests/test_<module>.py``.
TEST_FILES = frozenset(p.name for p in (ROOT / "tests").glob("test_*.py"))


def untested(modules: Iterable[str], test_files: frozenset[str] = TEST_FILES) -> list[str]:
    """The modules of layers 0 and 1 (packages' ``__init__`` aside) without a test file."""
    out = []
    for module in modules:
        parts = module.split(".")[1:]
        if (module == FACADE or layer_of(module) == 2
                or (PACKAGE.joinpath(*parts) / "__init__.py").is_file()):
            continue
        names = {f"test_{parts[0]}.py", f"test_{parts[-1]}.py", f"test_{'_'.join(parts)}.py"}
        if not names & test_files:
            out.append(module)
    return sorted(out)


def test_every_core_and_device_module_has_its_test_file() -> None:
    assert untested(GRAPH) == []


def test_a_module_without_a_test_file_is_found() -> None:
    assert untested([*GRAPH, "qprender.can.rogue", "qprender.control.rogue"]) == [
        "qprender.can.rogue", "qprender.control.rogue"]
    # a package with a file of its own is the unit: any of its modules is covered
    assert untested(["qprender.kinematics.rogue"]) == []
    assert untested(["qprender.can.codec"], TEST_FILES - {"test_can_codec.py"}) == [
        "qprender.can.codec"]


def layout_names(readme: str) -> set[str]:
    """The files and folders README's Layout section names (``state.py``, ``sim/``)."""
    section = readme.split("## Layout", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"`(?:qprender/)?(\w+(?:\.py|/))`", section))


def test_readme_layout_names_every_module_and_package_of_the_tree() -> None:
    tree = {p.name + "/" if p.is_dir() else p.name for p in PACKAGE.iterdir()
            if (p.suffix == ".py" or (p / "__init__.py").is_file())
            and p.name not in ("__init__.py", "__main__.py")}
    named = layout_names((ROOT / "README.md").read_text(encoding="utf-8"))
    assert sorted(tree - named) == [], "README's Layout does not name these"
    files = {p.name for p in PACKAGE.rglob("*.py")}
    assert sorted(n for n in named if n.endswith(".py") and n not in files) == [], \
        "README's Layout names files that are not in the package"
