"""Where sweep cells run: in this process, on a local process pool, or as Ray tasks; each backend yields the
cells' outcomes as they finish (the sweep orders the rows by cell id afterwards)."""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from planner.errors import TestbedError
from sim.cell import CellOutcome, run_cell
from sim.study import Cell

log = logging.getLogger(__name__)

BACKENDS = ("local", "ray")


class BackendError(TestbedError):
    """A backend cannot start (Ray not installed, no cluster at the address...)."""


def default_jobs() -> int:
    """Worker processes of the local backend: the cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def run_local(cells: Sequence[Cell], out: str, *, jobs: int) -> Iterator[CellOutcome]:
    """Cells on a pool of ``jobs`` processes (spawned: each worker imports the project afresh, no PyBullet or
    thread state is inherited), yielded as they finish; jobs 1 runs them here, one after another."""
    if jobs <= 1 or len(cells) <= 1:
        for cell in cells:
            yield run_cell(cell, out)
        return
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(cells)), mp_context=context)
    try:
        pending = {pool.submit(run_cell, cell, out): cell for cell in cells}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                cell = pending.pop(future)
                try:
                    yield future.result()
                except Exception as exc:  # the worker died (e.g. a crash inside PyBullet): an error row
                    yield CellOutcome(cell.id, None, error=f"{type(exc).__name__}: {exc}")
    finally:  # interrupted: drop the cells not started yet, let the running ones finish
        pool.shutdown(wait=True, cancel_futures=True)


def run_ray(cells: Sequence[Cell], out: str, *, address: str | None, jobs: int | None) -> Iterator[CellOutcome]:
    """Cells as Ray tasks of one CPU each, yielded as they finish (ray.wait). ``address`` joins a running
    cluster ("auto": the one this machine belongs to); None starts a local instance with ``jobs`` CPUs
    (default: all). Every node must have the project installed: tasks import sim.cell there.

    Ray is imported and connected here, before the first outcome is asked for, so a missing Ray or an
    unreachable cluster raises BackendError at once.
    """
    try:
        import ray
    except ImportError:
        raise BackendError('the ray backend needs Ray: pip install -e ".[ray]"') from None
    started_here = not ray.is_initialized()
    if started_here:
        options = {"include_dashboard": False, "log_to_driver": False}
        try:
            if address is None:
                ray.init(num_cpus=jobs, **options)
            else:
                ray.init(address=address, **options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise BackendError(f"cannot start Ray (address {address or 'local'}): {exc}") from None
    return _ray_outcomes(ray, cells, out, shutdown=started_here)


def _ray_outcomes(ray, cells: Sequence[Cell], out: str, *, shutdown: bool) -> Iterator[CellOutcome]:
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        pending = {task.remote(cell, out): cell for cell in cells}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                cell = pending.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as exc:  # the task's worker died: an error row
                    yield CellOutcome(cell.id, None, error=f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
    finally:
        if shutdown:
            ray.shutdown()
