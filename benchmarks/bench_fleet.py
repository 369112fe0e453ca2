"""Fleet benchmark: seeded warehouse fleets of 10, 20, 50 robots, and the first N agents of the vendored MAPF
warehouse scenario, planned and separated, against the lower bound; each plan also checked by sampling."""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from text_tables import format_table

from planner.errors import FieldError
from planner.fleet import UnresolvableConflictError, plan_fleet
from planner.fleet.conflicts import find_conflicts
from planner.fleet.schedule import ScheduleSettings
from planner.forked import default_jobs, processes
from planner.geometry import path_clearance, wall_clearance
from planner.maps.convert import ImportSettings, convert_map
from planner.scenarios import warehouse
from planner.world import PlannerSettings, World


def fleet_row(world: World, *, algorithm: str | None = None, improve_iterations: int | None = None,
              polish_sweeps: int | None = None, repeat: int = 1, gap: bool = False) -> dict[str, Any]:
    """One printable benchmark row for a world: time, ratios over the lower bound (sum_vs_paths: over each robot
    alone on its planner path, the bound as first defined), conflicts found/resolved; improve_iterations
    overrides the world's schedule.improve_iterations (local search) when given, polish_sweeps its
    schedule.polish_sweeps. cpu_s is the CPU time [s] of
    this process and the processes it forked (jobs: how many planned the lone paths, planner.forked): on a
    shared machine the wall clock (time_s) also counts the other processes. With repeat > 1 the world is
    planned that many times and time_s / cpu_s are the medians (the plans are the same: planning is
    deterministic, which the row checks). gap=True adds where the sum's gap over the lower bound lies (gap_columns).
    """
    for field, value in (("improve_iterations", improve_iterations), ("polish_sweeps", polish_sweeps)):
        if value is not None:
            world = replace(world, schedule={**dict(world.schedule), field: value})
    walls, cpus, sums = [], [], set()
    jobs = processes(len(world.robots), default_jobs())
    for _ in range(repeat):
        started, cpu = time.perf_counter(), _cpu()
        try:
            plan = plan_fleet(world, algorithm=algorithm)
        except UnresolvableConflictError as exc:  # a figure too: how long it took to give up, and why
            return {"world": world.name, "algorithm": algorithm or world.planner.algorithm,
                    "robots": len(world.robots), "time_s": round(time.perf_counter() - started, 3),
                    "cpu_s": round(_cpu() - cpu, 3), "jobs": jobs, "failed": str(exc)}
        walls.append(time.perf_counter() - started)
        cpus.append(_cpu() - cpu)
        sums.add(plan.metrics["sum_of_travel_times_s"])
    assert len(sums) == 1, f"{world.name}: planning the same world twice gave different plans"
    elapsed, cpu = float(np.median(walls)), float(np.median(cpus))
    m = plan.metrics
    settings = plan.schedule
    allowed = settings.allowed_distance(world.robot.radius)
    row = {
        "world": world.name, "algorithm": plan.algorithm, "robots": m["robots"],
        "time_s": round(elapsed, 3), "cpu_s": round(cpu, 3), "jobs": jobs, "paths_s": round(m["planning_time_s"], 3),
        "schedule_s": round(m["scheduling_time_s"], 3),
        "sum_ratio": round(m["sum_ratio"], 4),
        "sum_vs_paths": (round(m["sum_of_travel_times_s"] / m["planner_path_sum_s"], 4)
                         if m["planner_path_sum_s"] > 0 else 1.0),
        "makespan_ratio": round(m["makespan_ratio"], 4),
        "conflicts_found": m["conflicts_found"], "conflicts_resolved": m["conflicts_resolved"],
        "waiting_s": round(m["total_waiting_s"], 2), "corrections": m["corrections"],
        "orders": m["priority_orders_tried"], "pbs_nodes": m["priority_search_nodes"],
        "restarts": m["priority_search_restarts"],
        "lns": f'{m["improvements"]}/{m["improve_iterations"]}', "polished": m["polished"],
        "exact_conflicts": len(find_conflicts(plan.robots, world.robot.radius, settings.margin)),
        "sampled_gap_m": round(sampled_min_distance(plan.robots) - allowed, 4),
        "obstacle_gap_m": round(obstacle_gap(world, plan.robots), 4),
    }
    return {**row, **gap_columns(plan.robots)} if gap else row


def obstacle_gap(world: World, robots) -> float:
    """The physical margin the plans keep, checked on the geometry: the smallest distance [m] from any robot's
    final path (every waypoint and the straight runs between) to an obstacle or the world's walls
    (planner.geometry's path_clearance and wall_clearance), less the robot's radius. The planners that keep a
    margin (OCA, every fleet correction) keep robot.tracking_margin; VG and CA plan at the bare radius (about 0),
    which touches in physics."""
    polygons = world.obstacle_polygons()
    return min(min(path_clearance(r.path, polygons), wall_clearance(r.path, world.bounds))
               for r in robots) - world.robot.radius


def gap_columns(robots) -> dict[str, Any]:
    """Where the sum of travel times' gap over the lower bound lies: gap_s (sum over the bound's sum) [s], of it
    gap_wait_s waiting and gap_route_s the rest (routes longer or turning more than each robot's fastest alone),
    delayed (robots more than 0.05 s over their bound) and worst_s (the largest delay of one robot) [s]."""
    delays = [r.times[-1] - r.extras["lower_bound_s"] for r in robots]
    waiting = float(sum(r.extras.get("waiting_s", 0.0) for r in robots))
    total = float(sum(delays))
    return {"gap_s": round(total, 2), "gap_wait_s": round(waiting, 2), "gap_route_s": round(total - waiting, 2),
            "delayed": sum(1 for d in delays if d > 0.05), "worst_s": round(max(delays, default=0.0), 2)}


def _cpu() -> float:
    """CPU time [s] of this process and of its children that have ended (the forked planners)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def sampled_min_distance(robots, dt: float = 0.01) -> float:
    """The independent check: the smallest centre distance [m] of any pair, sampled every dt [s] until all are
    parked (+1 s), each parked at its start before its first time and at its goal after its last."""
    end = max(r.times[-1] for r in robots) + 1.0
    t = np.arange(0.0, end + dt, dt)
    pos = np.stack([np.stack([np.interp(t, r.times, [p[0] for p in r.path]),
                              np.interp(t, r.times, [p[1] for p in r.path])], axis=1) for r in robots])
    smallest = math.inf
    for i in range(len(robots) - 1):
        smallest = min(smallest, float(np.sqrt(((pos[i + 1:] - pos[i][None]) ** 2).sum(axis=2).min())))
    return smallest


MAPF_DIR = Path(__file__).resolve().parents[1] / "worlds" / "maps" / "mapf"
MAPF_MAP = "warehouse-10-20-10-2-1"


def mapf_world(agents: int, *, mapf_dir: Path = MAPF_DIR) -> World:
    """The vendored MAPF warehouse with the first agents of its random-1 scenario (as python -m planner.maps)."""
    settings = ImportSettings(scen=str(mapf_dir / f"{MAPF_MAP}-random-1.scen"), agents=agents,
                              name=f"mapf-{MAPF_MAP}-{agents}")
    return convert_map(mapf_dir / f"{MAPF_MAP}.map", settings).world


def generated_world(n: int, *, seed: int, algorithm: str, safety_distance: float | None = None) -> World:
    """The seeded generated warehouse of n robots planned with algorithm; safety_distance: OCA's D_s [m] (None:
    the default)."""
    world = warehouse(n, seed=seed, algorithm=algorithm)
    return world if safety_distance is None else world.with_planner(safety_distance=safety_distance)


def mapf_benchmark(rows: list[dict[str, Any]] | None = None, *, sizes: Sequence[int] = (50, 100, 200),
                   algorithm: str | None = None, polish_sweeps: int | None = None, repeat: int = 1,
                   gap: bool = False) -> list[dict[str, Any]]:
    """Benchmark rows for the MAPF warehouse's first N agents, for each N (the world's own planner: OCA)."""
    out = rows if rows is not None else []
    for n in sizes:
        out.append(fleet_row(mapf_world(n), algorithm=algorithm, polish_sweeps=polish_sweeps, repeat=repeat,
                             gap=gap))
    return out


def fleet_benchmark(rows: list[dict[str, Any]] | None = None, *, sizes: Sequence[int] = (10, 20, 50),
                    seeds: Sequence[int] = (0,), algorithm: str = "vg",
                    improve_iterations: int | None = None, polish_sweeps: int | None = None, repeat: int = 1,
                    gap: bool = False, safety_distance: float | None = None) -> list[dict[str, Any]]:
    """Benchmark rows for generated warehouse fleets of each size and seed; appended to rows when given.

    improve_iterations: local-search iterations, polish_sweeps: polish sweeps (None: the schedule defaults); gap:
    fleet_row's gap columns; safety_distance: OCA's D_s [m] in the generated worlds (None: the default)."""
    out = rows if rows is not None else []
    for n in sizes:
        for seed in seeds:
            world = generated_world(n, seed=seed, algorithm=algorithm, safety_distance=safety_distance)
            out.append(fleet_row(world, algorithm=algorithm,
                                 improve_iterations=improve_iterations, polish_sweeps=polish_sweeps, repeat=repeat,
                                 gap=gap))
    return out


if __name__ == "__main__":  # pragma: no cover  (CLI entry point: prints)
    import argparse

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algorithm", default="vg")
    parser.add_argument("--mapf", type=int, nargs="*", default=[],
                        help="also the first N agents of the vendored MAPF warehouse scenario, for each N given")
    parser.add_argument("--improve-iterations", type=int, default=None,
                        help="local-search iterations (schedule.improve_iterations; default: "
                             f"{ScheduleSettings().improve_iterations}); 0: the prioritised pass only")
    parser.add_argument("--polish-sweeps", type=int, default=None,
                        help="sweeps of single-robot re-plans after the local search (schedule.polish_sweeps; "
                             f"default: {ScheduleSettings().polish_sweeps}); 0: off")
    parser.add_argument("--repeat", type=int, default=1,
                        help="plan each world this many times; time_s and cpu_s are the medians")
    parser.add_argument("--gap", action="store_true",
                        help="also where the gap over the lower bound lies: waiting or longer routes, robots delayed")
    parser.add_argument("--safety-distance", type=float, default=None, metavar="M",
                        help="OCA's D_s [m] in the generated warehouses (planner.safety_distance; default: "
                             f"{PlannerSettings().safety_distance}); with --algorithm oca")
    args = parser.parse_args()
    try:
        if args.safety_distance is not None:
            PlannerSettings(safety_distance=args.safety_distance)
    except FieldError as exc:
        parser.error(f"argument --safety-distance: {exc.problem}")
    rows = fleet_benchmark(sizes=args.sizes, seeds=args.seeds, algorithm=args.algorithm,
                           improve_iterations=args.improve_iterations, polish_sweeps=args.polish_sweeps,
                           repeat=args.repeat, gap=args.gap, safety_distance=args.safety_distance)
    print(format_table(mapf_benchmark(rows, sizes=args.mapf, polish_sweeps=args.polish_sweeps, repeat=args.repeat,
                                      gap=args.gap)), end="")
