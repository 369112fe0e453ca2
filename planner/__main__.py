"""Command line: plan a world with VG, CA and/or OCA; print the paper's Table 1, a plan JSON, or a figure."""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Sequence

from planner import load_world
from planner.errors import PlanningError, WorldError
from planner.forked import default_jobs
from planner.paths import PathResult, make_planner
from planner.world import ALGORITHMS, World

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m planner",
        description="Plan collision-free paths for every robot of a world with VG, CA or OCA.",
        epilog="Exit codes: 0 planned, 1 no path / fleet cannot be separated, "
               "2 bad input (file, field, problem on stderr).",
    )
    parser.add_argument("world", help="world JSON file (or an occupancy-grid map: .map, .yaml, .png, .pgm)")
    parser.add_argument("--algorithm", choices=[*ALGORITHMS, "all"], default=None,
                        help="planner to run; default: all for the table, the world's planner.algorithm for --json")
    parser.add_argument("--json", action="store_true",
                        help="print the fleet plan (timed, conflict-free paths) as JSON on stdout")
    parser.add_argument("--show-conflicts", action="store_true",
                        help="print the plan JSON scheduled without resolving, with its conflicts listed "
                             "(implies --json)")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the world and the paths to a PNG")
    return parser.parse_args(argv)


def format_point(p) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f})"


def table(world: World, results: dict[str, list[PathResult]]) -> str:
    """The paper's Table 1, one block per robot: waypoint sequence, length, obstacles considered, time."""
    lines = []
    for task in world.robots:
        lines.append(f"Robot {task.id}: {format_point(task.start)} -> {format_point(task.goal)}")
        lines.append(f"  {'alg':<4} {'length [m]':>10} {'obstacles':>9} {'nodes':>6} {'time [ms]':>9}  waypoints")
        for algorithm, paths in results.items():
            r = next(x for x in paths if x.robot_id == task.id)
            waypoints = " -> ".join(["S", *(format_point(p) for p in r.path[1:-1]), "G"])
            flag = "  (fell back to VG)" if r.fell_back else ""
            lines.append(f"  {algorithm.upper():<4} {r.length:>10.3f} {r.obstacles_considered:>9d} {r.graph_nodes:>6d} "
                         f"{r.planning_time_s * 1e3:>9.2f}  {waypoints}{flag}")
            if r.note:
                lines.append(f"       note: {r.note}")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        world = load_world(args.world)
        if args.json or args.show_conflicts:
            return _print_plan(world, args)
        algorithms = list(ALGORITHMS) if args.algorithm in (None, "all") else [args.algorithm]
        results = {}
        for algorithm in algorithms:
            planner = make_planner(world, algorithm)
            results[algorithm] = planner.plan_all(jobs=default_jobs())
        print(table(world, results))
        for algorithm in algorithms:
            total = sum(r.length for r in results[algorithm])
            print(f"{algorithm.upper():<4} total length {total:.3f} m")
        if args.plot:
            _plot(world, results, args.plot)
    except WorldError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except PlanningError as exc:
        print(f"error: {args.world}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_OK


def _print_plan(world: World, args: argparse.Namespace) -> int:
    from planner.fleet import plan_fleet
    from planner.plan import fleet_plan_to_dict

    algorithm = world.planner.algorithm if args.algorithm in (None, "all") else args.algorithm
    plan = plan_fleet(world, algorithm=algorithm, resolve=not args.show_conflicts)
    if args.plot:
        results = {algorithm: [PathResult(robot_id=r.id, algorithm=algorithm, path=r.path, length=r.length,
                                          obstacles_considered=0, graph_nodes=0, graph_edges=0, planning_time_s=0.0)
                               for r in plan.robots]}
        _plot(world, results, args.plot)
    print(compact_json(fleet_plan_to_dict(plan, world)))
    return EXIT_OK


_NUMBER_LIST = re.compile(r"\[\s+((?:-?[\d.eE+-]+,\s+)*-?[\d.eE+-]+)\s+\]")


def compact_json(data) -> str:
    """Indented JSON with lists of plain numbers on one line (one point or one vector per line).

    >>> print(compact_json({"path": [[0, 1.5], [2, 3]]}))
    {
      "path": [
        [0, 1.5],
        [2, 3]
      ]
    }
    """
    text = json.dumps(data, indent=2)
    return _NUMBER_LIST.sub(lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text)


def _plot(world: World, results: dict[str, list[PathResult]], path: str) -> None:
    from planner.plot import draw_world, save_png

    save_png(draw_world(world, results), path)


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:  # stdout piped into head & co.
        sys.stderr.close()
        sys.exit(EXIT_OK)
