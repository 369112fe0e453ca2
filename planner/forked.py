"""Independent pieces of work spread over forked processes: what a planner built stays shared, nothing is
pickled but the results.

map_forked(fn, items, jobs) calls fn on every item and returns the results in the items' order. With jobs > 1
(and where the platform can fork) jobs - 1 child processes are forked: each inherits everything built so far
(a planner's configuration space, its indexes and graphs: no rebuilding, no pickling of them); every process,
the parent too, takes the next item not taken yet, one at a time, until none is left (so a few long items,
placed first, are shared out evenly with many short ones). A child sends back only its results (pickled).
The results are the same as one process gives: fn must not depend on state that an earlier item leaves
behind other than caches (a child's caches are its own).

An item whose call raises in a child is called again in the parent, so its exception is raised here, the
same one a single process raises, and in the items' order (the first failing item's). A child that dies
(killed, out of memory) has the items it took done in the parent.

in_background(fn, items, jobs) starts the same work in one forked child while this process goes on: its
Pending result hands item i over when asked (get(i) waits for that item only; the child sends each result as
it is done). Where there is no second process (jobs 1, no fork) get(i) calls fn(items[i]) here, on first
asking, and only then. The same failure rules hold: an item that raised in the child, or was lost with it,
is called again here.

default_jobs() is the cores this process may run on, or PLANNER_JOBS from the environment (a positive
integer; 1 plans in this process only, as a sweep's workers do).
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import queue
import threading
from collections.abc import Callable, Sequence
from typing import Any, Generic, TypeVar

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


def can_fork() -> bool:
    """Whether this process may fork workers: the platform forks, and this process is not itself one of
    map_forked's or in_background's children (daemonic processes, which may not have children: work asked for
    there, such as OCA's graph first built in a forked planner's child, runs in that child alone)."""
    return "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon


def processes(items: int, jobs: int) -> int:
    """How many processes map_forked uses for that many items: jobs, fewer where the items are few
    (MIN_ITEMS_PER_JOB each at least), 1 where this process cannot fork (can_fork).

    >>> processes(100, 2), processes(7, 2), processes(8, 2), processes(100, 1)
    (2, 1, 2, 1)
    """
    if not can_fork():
        return 1
    return max(1, min(jobs, items // MIN_ITEMS_PER_JOB))


def map_forked(fn: Callable[[T], R], items: Sequence[T], jobs: int, *, warm: int = 0) -> list[R]:
    """[fn(item) for item in items], the items spread over jobs processes (see the module docstring).

    warm: how many of the first items this process does before it forks, so that what they compile or load
    on first use (numba kernels) is the children's too, not compiled again in each."""
    jobs = processes(len(items), jobs)
    if jobs <= 1:
        return [fn(item) for item in items]
    warm = min(warm, len(items))
    first = [_call(fn, item) for item in items[:warm]]
    rest = _map_forked(fn, items[warm:], jobs) if len(items) > warm else []
    return [fn(item) if result is _MISSING else result for item, result in zip(items, first + rest)]


def _map_forked(fn: Callable[[T], R], items: Sequence[T], jobs: int) -> list[Any]:
    """map_forked's work over jobs processes: the results, _MISSING for the items that raised or were lost."""
    context = multiprocessing.get_context("fork")
    taken = context.Value("l", 0)  # the next item to take, shared: each process takes one at a time
    children = []
    results: list[Any] = [_MISSING] * len(items)
    try:
        for _ in range(1, jobs):
            receive, send = context.Pipe(duplex=False)
            child = context.Process(target=_share, args=(fn, items, taken, send), daemon=True)
            child.start()
            send.close()
            children.append((child, receive))
        for i, result in _work(fn, items, taken):
            results[i] = result
        for _, receive in children:
            try:
                share = pickle.loads(receive.recv_bytes())
            except (EOFError, OSError, pickle.UnpicklingError):  # the child died: its items are done here
                share = []
            for i, result in share:
                results[i] = result
    finally:
        for child, receive in children:
            receive.close()
            child.join(timeout=10)
            if child.is_alive():  # pragma: no cover - a child that hangs after sending
                child.kill()
    return results  # an item that raised (or was lost) is called again by map_forked, in order


def _call(fn: Callable[[T], R], item: T) -> Any:
    """fn(item), or _MISSING where it raises (map_forked calls it again, in order, to raise it there)."""
    try:
        return fn(item)
    except Exception:
        return _MISSING


def _work(fn: Callable[[T], R], items: Sequence[T], taken: Any) -> list[tuple[int, Any]]:
    """Take items one at a time until none is left: [(index, fn(item))], leaving out those that raised."""
    done = []
    while True:
        with taken.get_lock():
            i = taken.value
            taken.value = i + 1
        if i >= len(items):
            return done
        result = _call(fn, items[i])
        if result is not _MISSING:  # one that raised is called again by map_forked, in order, to raise there
            done.append((i, result))


def _share(fn: Callable[[T], R], items: Sequence[T], taken: Any, send: Any) -> None:
    """A child's work: the items it takes, sent back pickled as (index, result) pairs (none where a result
    cannot be pickled: the parent does them, and no traceback is printed from here)."""
    done = _work(fn, items, taken)
    try:
        data = pickle.dumps(done, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:
        data = pickle.dumps([], protocol=pickle.HIGHEST_PROTOCOL)
    try:
        send.send_bytes(data)
    finally:
        send.close()


class Pending(Generic[T, R]):
    """fn over items, done in a forked child started by in_background (or here, on first asking, without
    one). get(i) is fn(items[i]); close() (or leaving a with block) stops a child still at work."""

    def __init__(self, fn: Callable[[T], R], items: Sequence[T], child: Any = None, receive: Any = None):
        self._fn, self._items = fn, items
        self._child, self._receive = child, receive
        self._pid = os.getpid()
        self._results: dict[int, Any] = {}
        self._open = receive is not None

    def get(self, i: int) -> R:
        """fn(items[i]): the child's result once it has sent it (waiting for it, not for the rest), else (no
        child, a child that died, an item that raised there, another process asking) called here."""
        while i not in self._results and self._open and os.getpid() == self._pid:
            try:
                k, result = pickle.loads(self._receive.recv_bytes())
            except (EOFError, OSError, pickle.UnpicklingError):  # the child is done or died: the rest here
                self._open = False
                break
            self._results[k] = result
        result = self._results.get(i, _MISSING)
        if result is _MISSING:
            result = self._results[i] = self._fn(self._items[i])  # raises here as in one process
        return result

    def close(self) -> None:
        """Stop the child (its remaining items are never needed) and close the pipe."""
        if self._child is not None and os.getpid() == self._pid:
            self._receive.close()
            if self._child.is_alive():
                self._child.kill()
            self._child.join()
            self._child, self._open = None, False

    def __enter__(self) -> Pending[T, R]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def in_background(fn: Callable[[T], R], items: Sequence[T], jobs: int) -> Pending[T, R]:
    """fn over items in one forked child while this process goes on (see the module docstring); with jobs 1,
    where this process cannot fork (can_fork), or without items, nothing is started and Pending.get calls fn
    here."""
    if jobs <= 1 or not items or not can_fork():
        return Pending(fn, items)
    context = multiprocessing.get_context("fork")
    receive, send = context.Pipe(duplex=False)
    child = context.Process(target=_send_each, args=(fn, items, send), daemon=True)
    child.start()
    send.close()
    return Pending(fn, items, child, receive)


def _send_each(fn: Callable[[T], R], items: Sequence[T], send: Any) -> None:
    """A background child's work: each item's (index, result) sent pickled as soon as it is done; an item
    that raises, or whose result cannot be pickled, is left out (the parent calls it again).

    The sending is a thread of its own: a pipe holds only some kilobytes, and the parent reads a result only
    when it needs it, so a child that sent from its working thread would stand still until then."""
    outbox: queue.SimpleQueue = queue.SimpleQueue()

    def post() -> None:
        while (data := outbox.get()) is not None:
            try:
                send.send_bytes(data)
            except OSError:  # the parent closed the pipe: nothing is needed any more
                return

    poster = threading.Thread(target=post, daemon=True)
    poster.start()
    try:
        for i, item in enumerate(items):
            result = _call(fn, item)
            if result is _MISSING:
                continue
            try:
                outbox.put(pickle.dumps((i, result), protocol=pickle.HIGHEST_PROTOCOL))
            except Exception:
                continue
    finally:
        outbox.put(None)
        poster.join()
        send.close()
