"""The core is one-way: no import cycle, and nothing in it imports a driver, a node or ROS;
the vehicle side needs no simulator; each package.xml declares what its modules import.

The graph is built from the sources with ``ast`` (module-level, function-level and
``TYPE_CHECKING`` imports all count), so it sees imports no test happens to execute. Core =
``quad_control.core``, ``quad_sim.core`` and every ``quad_common`` module but the ROS glue
(:data:`GLUE`). Drivers, nodes and CLIs live outside it (``quad_control.experiments``, study,
robustness, sweep, tuning, reproduce*, analysis, ``*.nodes``).
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"
PACKAGES = ("quad_common", "quad_sim", "quad_control")
#: quad_common modules that are rclpy glue (QoS, parameters, node base, message classes).
GLUE = frozenset(
    f"quad_common.{name}"
    for name in ("conversions", "diagnostics", "node_common", "qos", "ros_params", "schedule")
)
#: Top-level packages of the ROS runtime and its messages: never imported by the core.
ROS = frozenset(
    (
        "rclpy",
        "rcl_interfaces",
        "rosidl_runtime_py",
        "ament_index_python",
        "builtin_interfaces",
        "std_msgs",
        "nav_msgs",
        "geometry_msgs",
        "diagnostic_msgs",
        "rosgraph_msgs",
        "quad_interfaces",
    )
)
#: The vehicle side of the core: what the controller, reference and recorder nodes and the
#: analysis load. It must not reach the simulator (quad_sim).
LAWS = "quad_control.core.controllers"
VEHICLE_SIDE = (
    LAWS,
    "quad_control.core.safety",
    "quad_control.core.reference",
    "quad_control.core.noise",
    "quad_control.core.metrics",
)


def module_files(src: Path = SRC) -> dict[str, Path]:
    """Dotted name -> source file of every first-party module (a package is its __init__)."""
    out = {}
    for pkg in PACKAGES:
        root = src / pkg
        for path in sorted((root / pkg).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def is_core(name: str) -> bool:
    """True for a module of the one-way core (module docstring); the packages' top-level
    ``__init__`` files run before any of their modules, so they count as core too."""
    if name in PACKAGES or (name.startswith("quad_common.") and name not in GLUE):
        return True
    return any(
        name == p or name.startswith(p + ".") for p in ("quad_control.core", "quad_sim.core")
    )


def imports_of(
    name: str, source: str, modules: Iterable[str], is_package: bool = False
) -> set[str]:
    """Modules that executing ``source`` (module ``name``) imports, anywhere in its body:
    a first-party import resolves to the longest known module prefix, plus each parent
    package that is not already one of ``name``'s own; anything else to its top-level name."""
    known = set(modules)
    own = {".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)}
    if is_package:
        own.add(name)
    found: set[str] = set()

    def add(dotted: str) -> None:
        parts = dotted.split(".")
        if parts[0] not in PACKAGES:
            found.add(parts[0])
            return
        for i in range(len(parts), 0, -1):
            prefix = ".".join(parts[:i])
            if prefix in known:
                found.add(prefix)
                found.update(
                    ".".join(parts[:j]) for j in range(1, i) if ".".join(parts[:j]) not in own
                )
                return
        found.add(dotted)  # a first-party name no source defines: reported as unknown

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                add(sub if sub in known else target)
    found.discard(name)
    return found


def import_graph(src: Path = SRC, keep=is_core) -> dict[str, set[str]]:
    """Module -> the modules it imports (first-party dotted names, other top levels), for
    the modules ``keep`` accepts (default: the core)."""
    files = module_files(src)
    return {
        name: imports_of(name, path.read_text(encoding="utf-8"), files, path.name == "__init__.py")
        for name, path in files.items()
        if keep(name)
    }


def find_cycle(graph: Mapping[str, Iterable[str]]) -> list[str] | None:
    """One cycle of ``graph`` as [a, b, ..., a], or None (edges to unknown nodes ignored)."""
    state: dict[str, int] = {}  # 1 on the DFS stack, 2 done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in graph:
                continue
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt) :], nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            cycle = visit(start)
            if cycle:
                return cycle
    return None


def forbidden(graph: Mapping[str, Iterable[str]]) -> list[str]:
    """'module -> target' for every import of a core module that leaves the core: a
    first-party module outside it (a driver, node, CLI or ROS glue) or the ROS runtime."""
    bad = []
    for name, targets in sorted(graph.items()):
        for t in sorted(targets):
            top = t.split(".")[0]
            if (top in PACKAGES and not is_core(t)) or top in ROS:
                bad.append(f"{name} -> {t}")
    return bad


def with_laws(graph: Mapping[str, Iterable[str]], roots: Iterable[str]) -> list[str]:
    """``roots`` plus every module of the controllers package (the law registry imports its
    modules by name, which no import statement shows)."""
    laws = [m for m in graph if m.startswith(LAWS + ".")]
    return [*roots, *sorted(laws)]


def reachable(graph: Mapping[str, Iterable[str]], roots: Iterable[str]) -> dict[str, str]:
    """Every module reachable from ``roots`` -> the module that first imports it."""
    via: dict[str, str] = {r: r for r in roots}
    todo = list(via)
    while todo:
        node = todo.pop()
        for nxt in sorted(graph.get(node, ())):
            if nxt not in via:
                via[nxt] = node
                todo.append(nxt)
    return via


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph()


def test_the_graph_covers_the_core_packages(graph):
    """The parse found the core (so the checks below are not vacuous)."""
    for expected in (
        "quad_control.core.scenario",
        "quad_control.core.controllers.base",
        "quad_sim.core.plant",
        "quad_common.schema",
    ):
        assert expected in graph
    assert not any(n.startswith("quad_control.experiments") for n in graph)
    assert "quad_control.core.observer" in graph["quad_control.core.controllers.base"]


def test_core_has_no_import_cycle(graph):
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle in the core: " + " -> ".join(cycle)


def test_core_imports_no_driver_node_or_ros(graph):
    bad = forbidden(graph)
    assert not bad, "the core imports outside itself:\n" + "\n".join(bad)


def test_vehicle_side_of_the_core_does_not_reach_the_simulator(graph):
    """Controllers, safety layer, reference, sensor noise and metrics load without quad_sim
    (the in-process runner and scenario.load_run build the plant; they may)."""
    via = reachable(graph, with_laws(graph, VEHICLE_SIDE))
    sim = sorted(m for m in via if m == "quad_sim" or m.startswith("quad_sim."))
    assert not sim, "vehicle side reaches the simulator: " + ", ".join(
        f"{via[m]} -> {m}" for m in sim
    )


def cli_markers(source: str) -> list[str]:
    """What makes a module a command-line program: an ``if __name__ == "__main__"`` block or
    an argparse import (the CLIs of the core's subjects live in ``quad_control.experiments``)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test):
            found.append(f"line {node.lineno}: if {ast.unparse(node.test)}")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
            if "argparse" in names:
                found.append(f"line {node.lineno}: imports argparse")
    return found


def test_core_holds_no_cli():
    files = module_files()
    bad = [
        f"{name}: {marker}"
        for name, path in files.items()
        if is_core(name)
        for marker in (["is a __main__ module"] if path.name == "__main__.py" else [])
        + cli_markers(path.read_text(encoding="utf-8"))
    ]
    assert not bad, "command-line programs inside the core:\n" + "\n".join(bad)
    assert cli_markers('import argparse\nif __name__ == "__main__":\n    pass\n')


def test_checks_fail_on_a_synthetic_cycle_and_driver_import():
    """The checks can fail: a three-module cycle is found and printed in order, a DAG is not
    a cycle, and a function-level import of a driver or rclpy is caught."""
    cyc = {"a": {"b"}, "b": {"c", "x"}, "c": {"a"}, "x": set()}
    assert find_cycle(cyc) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set(), "d": {"a", "c"}}) is None
    assert find_cycle({"a": {"a"}}) == ["a", "a"]
    modules = ["quad_control", "quad_control.core", "quad_control.core.m", "quad_control.study"]
    source = (
        "import numpy as np\n"
        "from . import m\n"
        "def run():\n"
        "    from quad_control.study import render\n"
        "    import rclpy.node\n"
    )
    found = imports_of("quad_control.core.x", source, modules)
    assert found == {"numpy", "quad_control.core.m", "quad_control.study", "rclpy"}
    assert forbidden({"quad_control.core.x": found}) == [
        "quad_control.core.x -> quad_control.study",
        "quad_control.core.x -> rclpy",
    ]
    assert (
        reachable({"a": {"b"}, "b": {"quad_sim.core.plant"}}, ["a"])["quad_sim.core.plant"] == "b"
    )


#: rosdep keys of the third-party Python imports (a ROS package's key is its own name).
PYTHON_KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "numba": "python3-numba",
    "matplotlib": "python3-matplotlib",
    "rosbags": "python3-rosbags-pip",
    "ruamel": "python3-ruamel.yaml",
}
#: Imports without a rosdep key (rosdistro's rosdep/python.yaml has none): not declared in
#: package.xml, pip-installed from requirements/python.txt (docs/deployment.md, Packages).
PIP_ONLY = frozenset({"dask", "distributed"})
#: What a controller-only install runs: the controller, reference and recorder nodes, the
#: analysis CLI and bagcheck (quad-analyze).
VEHICLE_ROOTS = (
    "quad_control.nodes.controller_node",
    "quad_control.nodes.reference_node",
    "quad_control.nodes.recorder_node",
    "quad_control.analysis",
    "quad_control.analysis.__main__",
    "quad_control.analysis.cli",
    "quad_control.bagcheck",
)


def manifest_depends(path: Path) -> dict[str, str | None]:
    """Run-time dependencies of a package.xml (format 3): name -> its ``condition`` (None:
    always)."""
    root = ET.parse(path).getroot()
    return {
        el.text.strip(): el.get("condition")
        for el in root
        if el.tag in ("depend", "exec_depend", "run_depend")
    }


def imported_keys(graph: Mapping[str, Iterable[str]], package: str) -> dict[str, str]:
    """rosdep key -> one module of ``package`` importing it (stdlib and first-party of the
    same package left out)."""
    out = {}
    for name, targets in sorted(graph.items()):
        for t in sorted(targets):
            top = t.split(".")[0]
            if top == package or top in sys.stdlib_module_names or top == "__future__":
                continue
            if top in PIP_ONLY:
                continue
            out.setdefault(PYTHON_KEYS.get(top, top), name)
    return out


@pytest.fixture(scope="module")
def full_graph() -> dict[str, set[str]]:
    return import_graph(keep=lambda _name: True)


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_every_import(package, full_graph):
    """Every ROS package or Python library a module of ``package`` imports (anywhere in it)
    is a run-time dependency in its package.xml."""
    declared = manifest_depends(SRC / package / "package.xml")
    own = {n: t for n, t in full_graph.items() if n.split(".")[0] == package}
    missing = {k: m for k, m in imported_keys(own, package).items() if k not in declared}
    assert not missing, f"{package}/package.xml lacks: " + ", ".join(
        f"{k} (imported by {m})" for k, m in sorted(missing.items())
    )


def test_controller_install_needs_no_simulator(full_graph):
    """Nothing the controller-only install runs imports quad_sim, even lazily, and
    quad_control's package.xml needs quad_sim only under a condition (not on a vehicle)."""
    via = reachable(full_graph, with_laws(full_graph, VEHICLE_ROOTS))
    assert all(r in full_graph for r in VEHICLE_ROOTS)
    sim = sorted(m for m in via if m.split(".")[0] == "quad_sim")
    assert not sim, "the controller install reaches the simulator: " + ", ".join(
        f"{via[m]} -> {m}" for m in sim
    )
    depends = manifest_depends(SRC / "quad_control" / "package.xml")
    assert depends.get("quad_common", "absent") is None
    assert depends.get("quad_sim") == "$QUAD_CONTROLLER_ONLY != 1"


def test_manifest_check_catches_an_undeclared_import(tmp_path):
    """The manifest checks can fail: an import missing from a package.xml is reported."""
    xml = tmp_path / "package.xml"
    xml.write_text(
        '<package format="3"><name>p</name><exec_depend>python3-numpy</exec_depend>'
        '<exec_depend condition="$X != 1">quad_sim</exec_depend></package>',
        encoding="utf-8",
    )
    declared = manifest_depends(xml)
    assert declared == {"python3-numpy": None, "quad_sim": "$X != 1"}
    keys = imported_keys({"p.a": {"numpy", "os", "rclpy", "p.b", "yaml"}}, "p")
    assert keys == {"python3-numpy": "p.a", "rclpy": "p.a", "python3-yaml": "p.a"}
    assert sorted(set(keys) - set(declared)) == ["python3-yaml", "rclpy"]
