"""One sweep cell: load (or generate) its world, apply the study's overrides, plan, simulate; and its record,
``DIR/cells/<cell id>/metrics.json``, written whole or not at all by the sweep's driver process (so a Ray
cluster's results land on the driver's disk whatever node ran the cell).

The cell's execution and faults go into the world's raw ``sim`` section (``execution`` only when it is not the
default ``adg``, ``faults`` only when there are some), so the simulator reads them like any world setting.
``random:N`` faults are drawn after planning, from the planned makespan and the cell's seed. A cell that
raises returns an ``error`` outcome with the message and leaves no metrics, so a rerun tries it again.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planner import PLANNERS
from planner.atomic import write_json_atomically
from planner.errors import PlanningError
from sim.config import sim_config
from sim.faults import random_stalls
from sim.run import plan_world
from sim.simulation import simulate
from sim.study import DEFAULT_EXECUTION, Cell

log = logging.getLogger(__name__)

#: The file a complete cell leaves in its folder.
METRICS_FILE = "metrics.json"


@dataclass(frozen=True)
class CellOutcome:
    """What one cell gave back to the sweep: its metrics (None when it raised) or the error message."""

    cell_id: str
    metrics: dict[str, Any] | None
    error: str | None = None
    wall_time_s: float | None = None
    """How long the cell ran before it raised [s] (error outcomes; a finished cell's is in its metrics)."""


def cell_dir(out: str | Path, cell: Cell) -> Path:
    """DIR/cells/<cell id>/."""
    return Path(out) / "cells" / cell.id


def complete_metrics(out: str | Path, cell: Cell) -> dict[str, Any] | None:
    """The cell's metrics from an earlier run when they are complete (readable, and recorded with exactly this
    cell's parameters, sim overrides included), else None."""
    path = cell_dir(out, cell) / METRICS_FILE
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(metrics, dict) or metrics.get("cell") != cell.parameters() or "passed" not in metrics:
        return None
    return metrics


def cell_world(cell: Cell):
    """The cell's World with the study's sim overrides and the cell's execution mode in its sim section."""
    world = cell.world.load()
    sim = {**world.sim, **dict(cell.sim)}
    if cell.execution != DEFAULT_EXECUTION:
        sim["execution"] = cell.execution
    return dataclasses.replace(world, sim=sim)


def fault_specs(cell: Cell, robot_ids: list[str], makespan_s: float) -> list[str]:
    """The cell's fault strings: its explicit ones, or random:N stalls drawn from the cell's seed."""
    if cell.faults.random:
        return [f.spec() for f in random_stalls(cell.faults.random, robot_ids, makespan_s, seed=cell.seed)]
    return list(cell.faults.specs)


def path_figures(world, plan) -> dict[str, Any]:
    """Table 1: the planner built afresh (``build_time_s``, once per world) and per robot its own path (length,
    obstacles considered, query time, fell back) and the VG optimum at the same clearance (the radius for VG
    and CA; radius + the D_s the path kept for OCA), timed apart from the planner.

    Where an end lies closer to an obstacle than OCA's clearance (no optimum exists there), the path is compared
    with the optimum at the radius, as benchmarks/bench_planners.py does; null when there is none at all.
    """
    planner = PLANNERS[plan.algorithm](world)
    optimum_at: dict[float, Any] = {}

    def optimum(task, clearance: float) -> float | None:
        key = round(clearance, 9)
        if key not in optimum_at:
            optimum_at[key] = PLANNERS["vg"](world, clearance=clearance)
        try:
            return float(optimum_at[key].plan(task.id, task.start, task.goal).length)
        except PlanningError:
            return None

    rows = []
    for task in world.robots:
        try:
            path = planner.plan(task.id, task.start, task.goal)
        except PlanningError:
            rows.append({"id": task.id, "length_m": None, "optimal_length_m": None, "obstacles_considered": None,
                         "planning_time_s": None, "fell_back": None})
            continue
        kept = (path.safety_distance_m or 0.0) if plan.algorithm == "oca" else 0.0
        best = optimum(task, world.robot.radius + kept)
        if best is None and kept > 0:
            best = optimum(task, world.robot.radius)
        rows.append({"id": task.id, "length_m": round(float(path.length), 6),
                     "optimal_length_m": None if best is None else round(best, 6),
                     "obstacles_considered": int(path.obstacles_considered),
                     "planning_time_s": round(float(path.planning_time_s), 6), "fell_back": bool(path.fell_back)})
    return {"build_time_s": round(float(planner.build_time_s), 6), "robots": rows}


def plan_figures(plan) -> dict[str, Any]:
    """The fleet plan's figures metrics.json keeps: planned makespan and sum of travel times, and its timing."""
    keys = ("makespan_s", "sum_of_travel_times_s", "total_waiting_s", "corrections", "conflicts_resolved",
            "build_time_s", "planning_time_s", "scheduling_time_s", "total_time_s")
    return {k: (round(float(v), 6) if isinstance(v, float) and math.isfinite(v) else v)
            for k, v in plan.metrics.items() if k in keys}


def write_metrics(out: str | Path, cell: Cell, metrics: dict[str, Any]) -> Path:
    """DIR/cells/<cell id>/metrics.json, whole or not at all (planner.atomic)."""
    path = cell_dir(out, cell) / METRICS_FILE
    write_json_atomically(path, metrics)
    return path


def simulate_cell(cell: Cell, out: str | Path) -> dict[str, Any]:
    """Plan and simulate one cell (the video, when asked, goes to its folder); returns the metrics.json data
    (raises on any error)."""
    started = time.perf_counter()
    world = cell_world(cell)
    sim_config(world)  # a sim section the simulator rejects fails here, before the planning time is spent
    plan_started = time.perf_counter()
    plan = plan_world(world, cell.algorithm, jobs=1)  # a sweep runs its cells side by side: one process each
    plan_time = time.perf_counter() - plan_started
    faults = fault_specs(cell, [r.id for r in world.robots], float(plan.metrics.get("makespan_s", 0.0)))
    if faults:
        world = dataclasses.replace(world, sim={**world.sim, "faults": faults})
    folder = cell_dir(out, cell)
    video = folder / f"{world.name}.mp4" if cell.video else None
    if video is not None:
        folder.mkdir(parents=True, exist_ok=True)
    result = simulate(world, plan, seed=cell.seed, video=video, title=f"{world.name} / {cell.algorithm}")
    metrics = result.to_metrics()
    metrics.update({
        "cell": cell.parameters(),
        "passed": result.passed,
        "failures": list(result.failures),
        "injected_faults": faults,
        "video": None if video is None else str(video.name),
        "plan": {**plan_figures(plan), "wall_time_s": round(plan_time, 4)},
        "paths": path_figures(world, plan),
        "cell_wall_time_s": round(time.perf_counter() - started, 3),
    })
    return metrics


def run_cell(cell: Cell, out: str) -> CellOutcome:
    """The sweep's unit of work (a process-pool or Ray task): run the cell; never raises, so one bad cell
    cannot stop the sweep."""
    started = time.perf_counter()
    try:
        return CellOutcome(cell.id, simulate_cell(cell, out))
    except Exception as exc:  # any failure of one cell is recorded in its row
        log.debug("cell %s raised:\n%s", cell.id, traceback.format_exc())
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        return CellOutcome(cell.id, None, error=f"{type(exc).__name__}: {message}" if message else type(exc).__name__,
                           wall_time_s=round(time.perf_counter() - started, 3))
