"""Independent pieces of work spread over forked processes: what a planner built stays shared, nothing is
pickled but the results.

map_forked(fn, items, jobs) calls fn on every item and returns the results in the items' order. With jobs > 1
(and where the platform can fork) jobs - 1 child processes are forked: each inherits everything built so far
(a planner's configuration space, its indexes and graphs: no rebuilding, no pickling of them) and takes every
jobs-th item, the parent takes the first share. A child sends back only its results (pickled). The results
are the same as one process gives: fn must not depend on state that an earlier item leaves behind other
than caches (a child's caches are its own).

An item whose call raises in a child is called again in the parent, so its exception is raised here, the
same one a single process raises, and in the items' order (the first failing item's). A child that dies
(killed, out of memory) has its share done in the parent.

default_jobs() is the cores this process may run on, or PLANNER_JOBS from the environment (a positive
integer; 1 plans in this process only, as a sweep's workers do).
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from planner.errors import WorldError

T = TypeVar("T")
R = TypeVar("R")

#: The environment variable that sets default_jobs.
JOBS_VARIABLE = "PLANNER_JOBS"
#: Items per process below which forking costs more than it saves.
MIN_ITEMS_PER_JOB = 4

_MISSING = object()


def default_jobs() -> int:
    """PLANNER_JOBS when set (a positive integer, else WorldError naming it), else the cores this process may
    run on.

    >>> os.environ[JOBS_VARIABLE] = "3"; default_jobs()
    3
    >>> os.environ[JOBS_VARIABLE] = "0"; default_jobs()
    Traceback (most recent call last):
    ...
    planner.errors.WorldError: environment: PLANNER_JOBS: must be a positive integer, got '0'
    >>> del os.environ[JOBS_VARIABLE]
    """
    value = os.environ.get(JOBS_VARIABLE)
    if value is not None:
        try:
            jobs = int(value)
        except ValueError:
            jobs = 0
        if jobs < 1:
            raise WorldError("environment", JOBS_VARIABLE, f"must be a positive integer, got {value!r}")
        return jobs
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def map_forked(fn: Callable[[T], R], items: Sequence[T], jobs: int) -> list[R]:
    """[fn(item) for item in items], the items spread over jobs processes (see the module docstring)."""
    jobs = min(jobs, len(items) // MIN_ITEMS_PER_JOB)
    if jobs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return [fn(item) for item in items]
    context = multiprocessing.get_context("fork")
    children = []
    try:
        for k in range(1, jobs):
            receive, send = context.Pipe(duplex=False)
            child = context.Process(target=_share, args=(fn, items, k, jobs, send), daemon=True)
            child.start()
            send.close()
            children.append((k, child, receive))
        results: list[Any] = [_MISSING] * len(items)
        for i in range(0, len(items), jobs):
            results[i] = _call(fn, items[i])
        for k, _, receive in children:
            try:
                share = pickle.loads(receive.recv_bytes())
            except (EOFError, OSError, pickle.UnpicklingError):  # the child died: its share is done here
                share = []
            for i, (done, result) in zip(range(k, len(items), jobs), share):
                if done:
                    results[i] = result
    finally:
        for _, child, receive in children:
            receive.close()
            child.join(timeout=10)
            if child.is_alive():  # pragma: no cover - a child that hangs after sending
                child.kill()
    # an item that raised (or was not done) is called here, in order: the first failure raises as it would alone
    return [fn(item) if result is _MISSING else result for item, result in zip(items, results)]


def _call(fn: Callable[[T], R], item: T) -> Any:
    """fn(item), or _MISSING where it raises (the parent calls it again to raise it in order)."""
    try:
        return fn(item)
    except Exception:
        return _MISSING


def _share(fn: Callable[[T], R], items: Sequence[T], k: int, jobs: int, send: Any) -> None:
    """A child's work: every jobs-th item from k, sent back pickled as (done, result) pairs."""
    out = [_call(fn, items[i]) for i in range(k, len(items), jobs)]
    try:
        send.send_bytes(pickle.dumps([(r is not _MISSING, None if r is _MISSING else r) for r in out],
                                     protocol=pickle.HIGHEST_PROTOCOL))
    finally:
        send.close()
