"""Fleet benchmark: seeded warehouse fleets of 10, 20, 50 robots, planned and separated, against the lower bound."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from text_tables import format_table

from planner.fleet import plan_fleet
from planner.fleet.schedule import ScheduleSettings
from planner.scenarios import warehouse
from planner.world import World


def fleet_row(world: World, *, algorithm: str | None = None, improve_iterations: int | None = None) -> dict[str, Any]:
    """One printable benchmark row for a world: time, ratios over the lower bound (sum_vs_paths: over each robot
    alone on its planner path, the bound as first defined), conflicts found/resolved; improve_iterations
    overrides the world's schedule.improve_iterations (local search) when given."""
    if improve_iterations is not None:
        world = replace(world, schedule={**dict(world.schedule), "improve_iterations": improve_iterations})
    started = time.perf_counter()
    plan = plan_fleet(world, algorithm=algorithm)
    elapsed = time.perf_counter() - started
    m = plan.metrics
    return {
        "world": world.name, "algorithm": plan.algorithm, "robots": m["robots"],
        "time_s": round(elapsed, 3), "paths_s": round(m["planning_time_s"], 3),
        "schedule_s": round(m["scheduling_time_s"], 3),
        "sum_ratio": round(m["sum_ratio"], 4),
        "sum_vs_paths": (round(m["sum_of_travel_times_s"] / m["planner_path_sum_s"], 4)
                         if m["planner_path_sum_s"] > 0 else 1.0),
        "makespan_ratio": round(m["makespan_ratio"], 4),
        "conflicts_found": m["conflicts_found"], "conflicts_resolved": m["conflicts_resolved"],
        "waiting_s": round(m["total_waiting_s"], 2), "corrections": m["corrections"],
        "orders": m["priority_orders_tried"],
        "lns": f'{m["improvements"]}/{m["improve_iterations"]}',
    }


def fleet_benchmark(rows: list[dict[str, Any]] | None = None, *, sizes: Sequence[int] = (10, 20, 50),
                    seeds: Sequence[int] = (0,), algorithm: str = "vg",
                    improve_iterations: int | None = None) -> list[dict[str, Any]]:
    """Benchmark rows for generated warehouse fleets of each size and seed; appended to rows when given.

    improve_iterations: local-search iterations (None: the schedule default)."""
    out = rows if rows is not None else []
    for n in sizes:
        for seed in seeds:
            out.append(fleet_row(warehouse(n, seed=seed, algorithm=algorithm), algorithm=algorithm,
                                 improve_iterations=improve_iterations))
    return out


if __name__ == "__main__":  # pragma: no cover  (CLI entry point: prints)
    import argparse

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algorithm", default="vg")
    parser.add_argument("--improve-iterations", type=int, default=None,
                        help="local-search iterations (schedule.improve_iterations; default: "
                             f"{ScheduleSettings().improve_iterations}); 0: the prioritised pass only")
    args = parser.parse_args()
    print(format_table(fleet_benchmark(sizes=args.sizes, seeds=args.seeds, algorithm=args.algorithm,
                                       improve_iterations=args.improve_iterations)), end="")
