"""
The package's layout rules: no import circle (lazy imports inside functions count), the rl-zoo
glue (``sb3_pg.zoo``) never importing the experiment tooling (``sb3_pg.experiments``), no module
over 400 lines. The import graph is read from the source (``ast``), not from what an import run
happened to load.
"""

import ast
import graphlib
from pathlib import Path

import pytest

import sb3_pg

PACKAGE_ROOT = Path(sb3_pg.__file__).parent
MAX_MODULE_LINES = 400


def module_files() -> dict[str, Path]:
    """:return: every module of the package by dotted name (a package by its ``__init__``)"""
    modules = {}
    for path in sorted(PACKAGE_ROOT.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE_ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def imported_modules(name: str, path: Path, known: set[str]) -> set[str]:
    """:return: the package's modules that ``name`` imports anywhere in its source, at module level or in a function"""
    is_package = path.name == "__init__.py"
    targets = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's own package upwards
                base_parts = name.split(".") if is_package else name.split(".")[:-1]
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            for alias in node.names:
                # `from package import submodule` imports the submodule; `from module import name`, the module
                targets.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base)
    return {target for target in targets if target in known and target != name}


def import_graph() -> dict[str, set[str]]:
    files = module_files()
    return {name: imported_modules(name, path, set(files)) for name, path in files.items()}


def test_the_graph_reader_sees_lazy_relative_and_submodule_imports(tmp_path):
    # The reader itself, on a module written here: an import inside a function, a relative one, a submodule
    source = tmp_path / "sample.py"
    source.write_text("import sb3_pg.zoo\nfrom . import cli\n\ndef f():\n    from sb3_pg.experiments import specs\n")
    known = {"sb3_pg.zoo", "sb3_pg.zoo.cli", "sb3_pg.experiments", "sb3_pg.experiments.specs", "sb3_pg.zoo.sample"}
    assert imported_modules("sb3_pg.zoo.sample", source, known) == {"sb3_pg.zoo", "sb3_pg.zoo.cli", "sb3_pg.experiments.specs"}


def test_the_package_has_no_import_circle():
    graph = import_graph()
    assert len(graph) > 40 and any(graph.values())
    try:
        order = list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as error:
        pytest.fail(f"import circle: {' -> '.join(error.args[1])}")
    print(f"\n{len(graph)} modules, {sum(map(len, graph.values()))} imports between them, no circle; "
          f"imported first: {', '.join(order[:5])}")


def test_a_circle_is_found():
    # The same check on a graph with a circle through a lazy import, as benchmark -> cluster -> benchmark was
    with pytest.raises(graphlib.CycleError):
        list(graphlib.TopologicalSorter({"benchmark": {"cluster"}, "cluster": {"benchmark"}}).static_order())


def test_the_zoo_glue_never_imports_the_experiment_tooling():
    graph = import_graph()
    crossing = sorted(f"{module} -> {target}" for module, targets in graph.items() if module.startswith("sb3_pg.zoo")
                      for target in targets if target.startswith("sb3_pg.experiments"))
    assert not crossing, crossing
    # Nor do the algorithms, their shared math and the toy envs import either
    tooling = ("sb3_pg.zoo", "sb3_pg.experiments", "sb3_pg.cli", "sb3_pg.__main__")
    inward = sorted(f"{module} -> {target}" for module, targets in graph.items() if not module.startswith(tooling)
                    for target in targets if target.startswith(tooling))
    assert not inward, inward


def test_no_module_is_over_400_lines():
    lengths = {name: len(path.read_text().splitlines()) for name, path in module_files().items()}
    assert not {name: n for name, n in lengths.items() if n > MAX_MODULE_LINES}
