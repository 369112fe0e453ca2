"""Fleet benchmark: seeded warehouse fleets of 10, 20, 50 robots, planned and separated, against the lower bound."""

from __future__ import annotations

import math
import random
import time
from dataclasses import replace
from typing import Any, Sequence

from planner.fleet import plan_fleet
from planner.geometry import ConfigurationSpace
from planner.schedule import ScheduleSettings
from planner.world import RobotModel, World, world_from_dict

#: Rack rows and columns of the generated warehouse, rack size [m], aisle and cross-aisle widths [m].
RACK_ROWS, RACK_COLUMNS = 6, 4
RACK_SIZE = (5.0, 1.0)
AISLE, CROSS_AISLE, BORDER = 1.6, 2.0, 3.0


def warehouse_world(n_robots: int, *, seed: int, algorithm: str = "vg", rows: int = RACK_ROWS,
                    columns: int = RACK_COLUMNS) -> World:
    """A warehouse (rows of rack boxes, aisles between, open borders) with n_robots seeded tasks.

    Starts and goals are sampled uniformly in free space, at least the robot radius plus 5 cm from racks and
    walls, and at least 2 x radius + 0.1 m from each other (starts among starts, goals among goals).

    >>> w = warehouse_world(10, seed=1)
    >>> len(w.robots), len(w.obstacles), w.bounds
    (10, 24, (0.0, 0.0, 32.0, 20.0))
    """
    width = 2 * BORDER + columns * RACK_SIZE[0] + (columns - 1) * CROSS_AISLE
    height = 2 * BORDER + rows * RACK_SIZE[1] + (rows - 1) * AISLE
    obstacles = []
    for r in range(rows):
        for c in range(columns):
            cx = BORDER + c * (RACK_SIZE[0] + CROSS_AISLE) + RACK_SIZE[0] / 2
            cy = BORDER + r * (RACK_SIZE[1] + AISLE) + RACK_SIZE[1] / 2
            obstacles.append({"id": f"rack-{r}-{c}", "box": {"center": [cx, cy], "size": list(RACK_SIZE)}})
    model = RobotModel()
    bounds = (0.0, 0.0, float(width), float(height))
    cspace = ConfigurationSpace.build(bounds, [_box(o) for o in obstacles], model.radius + 0.05)
    rng = random.Random(seed)
    spacing = 2 * model.radius + 0.1

    def sample(taken: list[tuple[float, float]]) -> tuple[float, float]:
        for _ in range(10000):
            p = (round(rng.uniform(0, width), 3), round(rng.uniform(0, height), 3))
            if cspace.point_free(p) and all(math.dist(p, q) >= spacing for q in taken):
                taken.append(p)
                return p
        raise RuntimeError("warehouse too full for the requested fleet")

    starts: list[tuple[float, float]] = []
    goals: list[tuple[float, float]] = []
    robots = []
    for k in range(n_robots):
        s = sample(starts)
        g = sample(goals)
        robots.append({"id": f"r{k:02d}", "start": list(s), "goal": list(g)})
    return world_from_dict({"name": f"warehouse-{n_robots}-seed{seed}", "bounds": list(bounds), "obstacles": obstacles,
                            "robots": robots, "planner": {"algorithm": algorithm}}, source=f"<warehouse {n_robots} seed {seed}>")


def _box(o: dict):
    from shapely.geometry import box

    (cx, cy), (w, h) = o["box"]["center"], o["box"]["size"]
    return box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)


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
        "time_s": round(elapsed, 3), "paths_s": round(m["planning_time_s"], 3), "schedule_s": round(m["scheduling_time_s"], 3),
        "sum_ratio": round(m["sum_ratio"], 4),
        "sum_vs_paths": round(m["sum_of_travel_times_s"] / m["planner_path_sum_s"], 4) if m["planner_path_sum_s"] > 0 else 1.0,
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
            out.append(fleet_row(warehouse_world(n, seed=seed, algorithm=algorithm), algorithm=algorithm,
                                 improve_iterations=improve_iterations))
    return out


def format_rows(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as an aligned text table."""
    if not rows:
        return ""
    keys = list(rows[0])
    widths = {k: max(len(k), *(len(str(r.get(k, ""))) for r in rows)) for k in keys}
    lines = ["  ".join(k.rjust(widths[k]) for k in keys)]
    lines += ["  ".join(str(r.get(k, "")).rjust(widths[k]) for k in keys) for r in rows]
    return "\n".join(lines)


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
    print(format_rows(fleet_benchmark(sizes=args.sizes, seeds=args.seeds, algorithm=args.algorithm,
                                      improve_iterations=args.improve_iterations)))
