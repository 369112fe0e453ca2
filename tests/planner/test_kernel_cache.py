"""planner.kernel_cache: a kernel that inlines another module's kernel is recompiled when only that module changes."""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from planner import kernel_cache

ROOT = Path(__file__).resolve().parents[2]

CALLEE = """
from numba import njit

@njit(cache=True)
def step(x):
    return x + {increment}
"""

CALLER = """
from numba import njit

from callee import step
{guard_import}

@njit(cache=True)
def twice(x):
    return step(step(x))
{guard_call}
"""


def _write_modules(folder: Path, *, increment: int, guarded: bool) -> None:
    (folder / "callee.py").write_text(CALLEE.format(increment=increment))
    caller = folder / "caller.py"
    if not caller.exists():  # the caller's file is written once: its own stamp never changes
        caller.write_text(CALLER.format(
            guard_import="from planner.kernel_cache import keep_consistent" if guarded else "",
            guard_call="keep_consistent(globals())" if guarded else ""))


def _run(folder: Path, program: str = "import caller; print(caller.twice(1))") -> int:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(folder), str(ROOT)]))
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("NUMBA_DISABLE_JIT", None)
    result = subprocess.run([sys.executable, "-c", program], cwd=folder,
                            env=env, capture_output=True, text=True, check=True)
    return int(result.stdout.strip())


def _cache_files(folder: Path) -> list[str]:
    return sorted(path.name for path in (folder / "__pycache__").glob("caller.*.nbi"))


@pytest.mark.parametrize("guarded, after_edit", [(True, 5), (False, 3)], ids=["guarded", "control-unguarded"])
def test_caller_follows_an_edit_of_its_callee_alone(tmp_path: Path, guarded: bool, after_edit: int) -> None:
    """twice(1) with step = x + 1 is 3; after step becomes x + 2 (callee.py alone edited) it must be 5.

    The control without keep_consistent shows numba's own check returning the stale 3 from the caller's
    cache, so the guarded case's 5 is the guard's doing, not a cache that was never used.
    """
    _write_modules(tmp_path, increment=1, guarded=guarded)
    assert _run(tmp_path) == 3
    assert _cache_files(tmp_path), "the caller was cached on disk"
    assert _run(tmp_path) == 3  # loaded from the cache
    stamp = (tmp_path / "caller.py").stat().st_mtime_ns
    _write_modules(tmp_path, increment=2, guarded=guarded)
    assert (tmp_path / "caller.py").stat().st_mtime_ns == stamp
    assert _run(tmp_path) == after_edit
    assert _run(tmp_path) == after_edit  # and the refreshed entry is what later runs load


LIMITS = """
LIMIT = {limit}
"""

CLAMP = """
from numba import njit

from pkg.limits import LIMIT
{guard_import}

@njit(cache=True)
def clamp(x):
    return min(x, LIMIT)
{guard_call}
"""


@pytest.mark.parametrize("guarded, after_edit", [(True, 2), (False, 1)], ids=["guarded", "control-unguarded"])
def test_kernel_follows_an_edit_of_a_constant_it_imports(tmp_path: Path, guarded: bool, after_edit: int) -> None:
    """numba freezes a global into the machine code: clamp(5) is 1 with LIMIT = 1 in pkg/limits.py, and must be 2
    once only that file says LIMIT = 2 (the unguarded control keeps returning the cached 1)."""
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "clamp.py").write_text(CLAMP.format(
        guard_import="from planner.kernel_cache import keep_consistent" if guarded else "",
        guard_call="keep_consistent(globals())" if guarded else ""))
    program = "from pkg.clamp import clamp; print(clamp(5))"
    (package / "limits.py").write_text(LIMITS.format(limit=1))
    assert _run(tmp_path, program) == 1
    assert _run(tmp_path, program) == 1
    (package / "limits.py").write_text(LIMITS.format(limit=2))
    assert _run(tmp_path, program) == after_edit


def test_a_cache_that_cannot_be_refreshed_is_switched_off(tmp_path: Path, monkeypatch) -> None:
    """When the fingerprint cannot be stored (a read-only cache, here a failing mkstemp), the module's kernels
    compile in memory for this process and save nothing, rather than risk loading a stale entry later."""
    (tmp_path / "lonely.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef inc(x):\n    return x + 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("lonely")
    def refuse(*args, **kwargs):
        raise PermissionError("read-only")
    monkeypatch.setattr(kernel_cache.tempfile, "mkstemp", refuse)
    assert kernel_cache.keep_consistent(vars(module)) is True
    assert module.inc(1) == 2
    assert not list((tmp_path / "__pycache__").glob("lonely.*.nbc"))  # compiled, not saved
    assert not list((tmp_path / "__pycache__").glob("*.kernel-deps"))
    monkeypatch.undo()
    sys.modules.pop("lonely", None)


def test_fingerprint_follows_callees_transitively() -> None:
    """control_kernel sees gate_kernel's and pursuit_kernel's kernels; gate_kernel sees pursuit_kernel's: a
    different fingerprint for pursuit_kernel changes both of theirs."""
    import sim.control_kernel as control
    import sim.gate_kernel as gate
    import sim.pursuit_kernel as pursuit

    before = {module.__name__: kernel_cache.fingerprint(vars(module)) for module in (control, gate, pursuit)}
    saved = kernel_cache.FINGERPRINTS[pursuit.__name__]
    try:
        kernel_cache.FINGERPRINTS[pursuit.__name__] = "edited"
        gate_after = kernel_cache.fingerprint(vars(gate))
        kernel_cache.FINGERPRINTS[gate.__name__] = gate_after
        assert gate_after != before[gate.__name__]
        assert kernel_cache.fingerprint(vars(control)) != before[control.__name__]
        assert kernel_cache.fingerprint(vars(pursuit)) == before[pursuit.__name__]  # its own source only
    finally:
        kernel_cache.FINGERPRINTS[pursuit.__name__] = saved
        kernel_cache.FINGERPRINTS[gate.__name__] = before[gate.__name__]


def _cached_kernel_modules() -> list[str]:
    names = []
    for package in ("planner", "sim"):
        for path in sorted((ROOT / package).rglob("*.py")):
            if re.search(r"^\s*@[\w.]*jit\(.*\bcache\s*=\s*True", path.read_text(), re.M):
                names.append(".".join(path.relative_to(ROOT).with_suffix("").parts))
    return names


def test_every_module_with_cached_kernels_is_checked() -> None:
    """A new kernel module that forgets keep_consistent(globals()) fails here (the list is read off the sources)."""
    names = _cached_kernel_modules()
    assert {"planner.fleet.sipp_kernel", "planner.fleet.window_kernel", "sim.control_kernel"} <= set(names)
    for name in names:
        module = importlib.import_module(name)
        assert kernel_cache.cached_kernels(vars(module)), name
        assert kernel_cache.FINGERPRINTS[name] == kernel_cache.fingerprint(vars(module)), name
