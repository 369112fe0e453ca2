"""Fault benchmark: every single-robot stall, under open and adg execution, against the nominal run.

    python benchmarks/bench_faults.py [--stall 5] [--jobs 2] [--robots 20] [--seed 2] [--quick]

For each fleet (``worlds/warehouse.json`` and a seeded ``planner.scenarios.warehouse`` fleet, planned once with
OCA), each robot is stalled for ``--stall`` seconds, once at each of three start times: 4 s, and a third and two
thirds of that robot's planned arrival (while it is on its way). Each stall is simulated under ``open``
execution (every robot on its own clock: the baseline) and ``adg`` (the dependency graph). Reported per fleet
and mode: the runs with contacts, the runs that passed, and the makespan increase (latest actual arrival) over
the nominal run of the same mode, mean and maximum, with the share of runs whose increase stays at or below
the stall (and at or below the stall + 1 s, the cost of one stop and start at 1 m/s and 1 m/s^2), then every
adg run that failed with its first failure. Also the time to build the dependency graph for 50 robots
(median of 5).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from text_tables import format_table

from planner import load_world, plan_fleet
from planner.scenarios import warehouse
from sim.config import SimConfig
from sim.execution import build_dependency_graph
from sim.faults import Fault
from sim.simulation import separation, simulate

ROOT = Path(__file__).resolve().parents[1]


def _run(job: tuple[Any, Any, str, Fault | None]) -> dict[str, Any]:
    world, plan, mode, fault = job
    config = SimConfig().with_changes(execution=mode, faults=() if fault is None else (fault,))
    result = simulate(world, plan, config=config)
    arrivals = [r.arrival_time_s for r in result.robots]
    return {"world": world.name, "mode": mode, "fault": None if fault is None else fault.spec(),
            "contacts": result.robot_obstacle_contacts + result.robot_robot_contacts, "passed": result.passed,
            "failure": result.failures[0] if result.failures else "",
            "makespan": max(arrivals) if all(a is not None for a in arrivals) else None}


def fleets(robots: int, seed: int) -> list[tuple[Any, Any]]:
    out = []
    for world in (load_world(ROOT / "worlds" / "warehouse.json"), warehouse(robots, seed=seed, algorithm="oca")):
        out.append((world, plan_fleet(world)))
    return out


def stall_jobs(world, plan, stall: float, quick: bool) -> list[tuple[Any, Any, str, Fault | None]]:
    jobs = [(world, plan, mode, None) for mode in ("open", "adg")]
    robots = plan.robots[:3] if quick else plan.robots
    for r in robots:
        for start in (4.0, r.arrival_time / 3, 2 * r.arrival_time / 3):
            fault = Fault(r.id, "stall", round(start, 3), stall)
            jobs += [(world, plan, mode, fault) for mode in ("open", "adg")]
    return jobs


def summarise(rows: list[dict[str, Any]], stall: float) -> list[dict[str, Any]]:
    out = []
    for world in sorted({r["world"] for r in rows}):
        for mode in ("open", "adg"):
            mine = [r for r in rows if r["world"] == world and r["mode"] == mode]
            nominal = next(r for r in mine if r["fault"] is None)
            stalls = [r for r in mine if r["fault"] is not None]
            rises = [r["makespan"] - nominal["makespan"] for r in stalls
                     if r["makespan"] is not None and nominal["makespan"] is not None]
            out.append({
                "world": world, "mode": mode, "runs": len(stalls),
                "with_contacts": sum(r["contacts"] > 0 for r in stalls),
                "passed": sum(r["passed"] for r in stalls), "not_arrived": sum(r["makespan"] is None for r in stalls),
                "nominal_makespan_s": nominal["makespan"], "nominal_passed": nominal["passed"],
                "mean_increase_s": statistics.fmean(rises) if rises else None,
                "max_increase_s": max(rises) if rises else None,
                "within_stall": f"{sum(x <= stall + 1e-9 for x in rises)}/{len(rises)}",
                "within_stall_1s": f"{sum(x <= stall + 1.0 + 1e-9 for x in rises)}/{len(rises)}",
            })
    return out


def graph_build_time(robots: int = 50, seed: int = 1, repeat: int = 5) -> dict[str, Any]:
    world = warehouse(robots, seed=seed, algorithm="oca")
    plan = plan_fleet(world)
    times, graph = [], None
    for _ in range(repeat):
        started = time.perf_counter()
        graph = build_dependency_graph(plan.robots, separation(world, plan))
        times.append(time.perf_counter() - started)
    return {"robots": robots, "dependencies": len(graph.edges), "pieces": graph.pieces,
            "build_ms_median": round(1000 * statistics.median(times), 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/bench_faults.py", description=__doc__.splitlines()[0])
    ap.add_argument("--stall", type=float, default=5.0, help="stall duration [s] (default 5)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: the cores)")
    ap.add_argument("--robots", type=int, default=20, help="robots of the seeded warehouse fleet (default 20)")
    ap.add_argument("--seed", type=int, default=2, help="seed of the warehouse fleet (default 2)")
    ap.add_argument("--quick", action="store_true", help="three robots per fleet only")
    args = ap.parse_args(argv)
    jobs = [job for world, plan in fleets(args.robots, args.seed)
            for job in stall_jobs(world, plan, args.stall, args.quick)]
    print(f"{len(jobs)} runs on {args.jobs} processes", file=sys.stderr, flush=True)
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(_run, jobs, chunksize=1))
    print(format_table(summarise(rows, args.stall), f"Single-robot stalls of {args.stall:g} s "
                                                    f"({time.perf_counter() - started:.0f} s wall)"))
    failed = [{"world": r["world"], "mode": r["mode"], "fault": r["fault"], "failure": r["failure"][:90]}
              for r in rows if r["mode"] == "adg" and not r["passed"]]
    print(format_table(failed, "adg runs that failed, and why"))
    print(format_table([graph_build_time()], "Dependency graph build"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
