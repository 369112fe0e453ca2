"""Dependencies point one way: sim imports planner, never the reverse; planner never loads PyBullet."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_planner_never_imports_pybullet_or_sim():
    offenders = {p.name: imported_modules(p) & {"pybullet", "pybullet_data", "sim"}
                 for p in (ROOT / "planner").glob("*.py")}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_importing_every_planner_module_loads_no_pybullet():
    modules = sorted(p.stem for p in (ROOT / "planner").glob("*.py") if p.stem not in {"__main__", "__init__"})
    code = ("import importlib, sys\n"
            f"for m in {modules!r}: importlib.import_module('planner.' + m)\n"
            "assert 'pybullet' not in sys.modules, 'pybullet loaded'\n"
            "assert not any(k == 'sim' or k.startswith('sim.') for k in sys.modules), 'sim loaded'\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_sim_holds_no_planning_logic():
    # the simulator consumes plans; it must not build roadmaps or search graphs itself
    for path in (ROOT / "sim").glob("*.py"):
        used = imported_modules(path)
        assert "networkx" not in used, f"{path.name} imports networkx"
        text = path.read_text(encoding="utf-8")
        for planner_internal in ("planner.visibility", "planner.ca", "planner.oca", "planner.vg", "planner.conflicts"):
            assert f"from {planner_internal} import" not in text and f"import {planner_internal}" not in text, (
                f"{path.name} reaches into {planner_internal}")
