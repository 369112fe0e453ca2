"""The house rules, read from the source: one-way dependencies, no import cycle (imports inside functions
counted), planner free of PyBullet and sim, no benchmark code inside the packages, modules of one concern."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planner", "sim")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imported_names(path: Path, package: str) -> set[str]:
    """Every module named by an import statement anywhere in the file (functions included), made absolute."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def import_graph() -> nx.DiGraph:
    """Edges module -> project module it imports (a name resolves to its longest project-module prefix)."""
    mods = project_modules()
    graph = nx.DiGraph()
    graph.add_nodes_from(mods)
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for target in imported_names(path, package):
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target != name:
                graph.add_edge(name, target)
    return graph


def test_no_import_cycle_anywhere():
    cycles = [sorted(c) for c in nx.strongly_connected_components(import_graph()) if len(c) > 1]
    assert cycles == []


def test_the_cycle_check_can_fail(tmp_path):
    """Negative control: two modules importing each other inside functions are a cycle for this parser."""
    a = tmp_path / "a.py"
    a.write_text("def f():\n    from planner.world import World\n")
    assert "planner.world" in imported_names(a, "planner")
    graph = nx.DiGraph([("planner.world", "planner.fleet"), ("planner.fleet", "planner.world")])
    assert [c for c in nx.strongly_connected_components(graph) if len(c) > 1]


def test_layers_point_one_way():
    """fleet -> paths -> geometry -> world; plan.py (the planner/sim contract) imports nothing above it."""
    graph = import_graph()
    below = {
        "planner.world": {"planner.errors", "planner.geometry", "planner.validation"},
        "planner.validation": {"planner.errors"},
        "planner.geometry": set(),
        "planner.plan": {"planner.geometry", "planner.world"},
    }
    for module, allowed in below.items():
        assert set(graph.successors(module)) <= allowed, module
    for module in graph:
        targets = set(graph.successors(module))
        if module.startswith("planner.paths"):
            assert not {t for t in targets if t.startswith(("planner.fleet", "planner.maps"))}, module
        if module.startswith("planner.") and not module.startswith("planner.__"):
            assert not {t for t in targets if t == "planner" or t.startswith("sim")}, module


def test_planner_never_imports_pybullet_or_sim():
    offenders = {}
    for name, path in project_modules().items():
        if name.startswith("planner"):
            bad = {n for n in imported_names(path, name) if n.split(".")[0] in {"pybullet", "pybullet_data", "sim"}}
            if bad:
                offenders[name] = bad
    assert offenders == {}


def test_importing_every_planner_module_loads_no_pybullet():
    modules = sorted(m for m in project_modules() if m.startswith("planner") and not m.endswith("__main__"))
    code = ("import importlib, sys\n"
            f"for m in {modules!r}: importlib.import_module(m)\n"
            "assert 'pybullet' not in sys.modules, 'pybullet loaded'\n"
            "assert not any(k == 'sim' or k.startswith('sim.') for k in sys.modules), 'sim loaded'\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_sim_holds_no_planning_logic():
    """The simulator consumes plans: it reaches planner only through its public API and data modules (and the
    scenario generator, for the fleets a sweep study generates, and the numba cache's guard its kernels share)."""
    allowed = {"planner", "planner.plan", "planner.world", "planner.errors", "planner.geometry", "planner.atomic",
               "planner.validation", "planner.scenarios", "planner.kernel_cache"}
    graph = import_graph()
    for module in graph:
        if module.startswith("sim"):
            reached = {t for t in graph.successors(module) if t.startswith("planner")}
            assert reached <= allowed, (module, reached - allowed)
            assert "networkx" not in {n.split(".")[0] for n in imported_names(project_modules()[module], module)}


def test_no_benchmark_code_inside_the_packages():
    assert [m for m in project_modules() if "bench" in m.rpartition(".")[2]] == []
    assert (ROOT / "benchmarks" / "bench_planners.py").exists()
