"""Numba's on-disk cache of the compiled kernels, kept in step with the kernels they inline.

A function compiled with ``njit(cache=True)`` is stored on disk and its entry is checked against the
modification time and size of *its own* source file only. A kernel that calls a kernel of another module
compiles that callee into its own machine code, so when only the callee's file changes (a ``git pull``
or an edit on an editable install), numba loads the caller's old entry and runs the old callee: a silently
stale plan or controller. Seen here: after an edit to ``window_kernel.py`` alone, the safe-interval search
still returned the routes of the previous departure test.

:func:`keep_consistent`, called at the end of every kernel module, closes that gap. It fingerprints the
module's source together with the fingerprints of the modules whose kernels it calls and of the modules of
its own package it imports (numba freezes their constants in too); a kernel module counts with its own
registered fingerprint, so the dependency is followed transitively, any other module by its source. The
fingerprint is kept beside numba's cache files, and when it differs the module's cache entries are emptied,
so the next call compiles afresh and stores the new code.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import sys
import tempfile
from collections.abc import Mapping
from types import ModuleType

from numba.core.caching import Cache
from numba.core.dispatcher import Dispatcher

LOG = logging.getLogger(__name__)

#: Fingerprint of every checked kernel module by module name: its source and its callees' fingerprints.
FINGERPRINTS: dict[str, str] = {}

_SUFFIX = ".kernel-deps"


def _source_digest(path: str) -> str:
    """SHA-256 (hex) of a source file's bytes."""
    with open(path, "rb") as handle:
        return hashlib.sha256(handle.read()).hexdigest()


def _module_digest(name: str) -> str:
    """A callee module's fingerprint: the registered one, or the digest of its source file."""
    if name in FINGERPRINTS:
        return FINGERPRINTS[name]
    path = getattr(sys.modules.get(name), "__file__", None)
    return _source_digest(path) if path else name


_FROM_IMPORT = re.compile(r"^from\s+([A-Za-z_][\w.]*)\s+import\b", re.M)
_IMPORT = re.compile(r"^import\s+([\w.]+(?:\s*,\s*[\w.]+)*)", re.M)


def _package_imports(source: str, name: str) -> set[str]:
    """The modules of name's own top-level package that source imports at its top level (unindented lines;
    a regular expression, about 15x quicker than parsing the module; at worst it counts one module too many).

    >>> source = "import math\\nfrom sim.pursuit_kernel import (\\n    py_max,\\n)\\nimport sim.config, os\\n"
    >>> source += "from planner import world\\n    from sim.render import draw\\n"
    >>> sorted(_package_imports(source, "sim.gate_kernel"))
    ['sim.config', 'sim.pursuit_kernel']
    """
    package = name.partition(".")[0]
    found = set(_FROM_IMPORT.findall(source))
    for names in _IMPORT.findall(source):
        found.update(module.strip() for module in names.split(","))
    return {module for module in found if module.partition(".")[0] == package}


def fingerprint(namespace: Mapping[str, object]) -> str:
    """The fingerprint of a kernel module from its globals: its source and the modules its kernels may inline.

    Those are the modules of every compiled function the module can name (its own and those it imported) and
    the modules of its own package it imports or holds (numba freezes an imported constant into the machine code
    too), so a change to any of their sources changes the fingerprint.
    """
    name = str(namespace["__name__"])
    path = str(namespace["__file__"])
    with open(path, "rb") as handle:
        source = handle.read()
    package = name.partition(".")[0]
    callees = _package_imports(source.decode("utf-8"), name)
    for value in namespace.values():
        if isinstance(value, Dispatcher):
            callees.add(value.py_func.__module__)
        elif isinstance(value, ModuleType) and value.__name__.partition(".")[0] == package:
            callees.add(value.__name__)  # from sim import gate_kernel: its kernels, called as attributes
    callees = sorted(callees - {name})
    digest = hashlib.sha256(hashlib.sha256(source).hexdigest().encode())
    for callee in callees:
        digest.update(f"\0{callee}\0{_module_digest(callee)}".encode())
    return digest.hexdigest()


def cached_kernels(namespace: Mapping[str, object]) -> list[Dispatcher]:
    """The module's own compiled functions that numba caches on disk."""
    name = namespace["__name__"]
    return [value for value in namespace.values()
            if isinstance(value, Dispatcher) and value.py_func.__module__ == name
            and isinstance(getattr(value, "_cache", None), Cache)]


def keep_consistent(namespace: Mapping[str, object]) -> bool:
    """Empty the module's numba cache when its source or a callee's changed; call as ``keep_consistent(globals())``.

    Returns True when the cache was emptied (or could not be checked and was switched off for this process),
    False when the stored entries are current.
    """
    name = str(namespace["__name__"])
    current = fingerprint(namespace)
    FINGERPRINTS[name] = current
    kernels = cached_kernels(namespace)
    if not kernels:
        return False
    stamp = os.path.join(kernels[0]._cache.cache_path, name + _SUFFIX)
    try:
        with open(stamp, encoding="ascii") as handle:
            if handle.read().strip() == current:
                return False
    except OSError:
        pass
    try:
        for kernel in kernels:
            kernel._cache.flush()
        handle, temporary = tempfile.mkstemp(dir=os.path.dirname(stamp), suffix=".tmp")
        with os.fdopen(handle, "w", encoding="ascii") as out:
            out.write(current + "\n")
        os.replace(temporary, stamp)
    except OSError as error:
        LOG.warning("numba cache of %s could not be refreshed (%s); compiling in memory", name, error)
        for kernel in kernels:
            kernel._cache.disable()
    else:
        LOG.debug("numba cache of %s emptied: its source or a callee's changed", name)
    return True
