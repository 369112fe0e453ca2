"""The map import CLI: an occupancy-grid map to a world file.

    python -m planner.maps MAP [--resolution M] [--robots N --seed S | --scen FILE.scen --agents N]
                           [--simplify TOL] [--radius R] [--unknown occupied|free] [--no-crop] -o worlds/NAME.json

Writes the world atomically and prints what the conversion found; bad input exits with status 2 and one message.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from planner.atomic import write_json_atomically
from planner.errors import FieldError, WorldError
from planner.maps.convert import UNKNOWN_CHOICES, ImportSettings, MapConversion, convert_map, counted
from planner.world import PlannerSettings


def _parser() -> argparse.ArgumentParser:
    d = ImportSettings()
    p = argparse.ArgumentParser(
        prog="python -m planner.maps",
        description="Convert an occupancy-grid map (ROS map_server .yaml, MAPF .map, or a black-and-white image) "
                    "into a world file.",
    )
    p.add_argument("map", help="map file: .yaml/.yml (ROS map_server), .map (MAPF benchmark), "
                               "or an image (.png .pgm .bmp .jpg .tif)")
    p.add_argument("-o", "--output", required=True, help="world JSON to write (atomically), e.g. worlds/NAME.json")
    p.add_argument("--resolution", type=float, default=d.resolution, metavar="M_PER_CELL",
                   help="cell side [m] for .map files and images (default 1; ROS maps use their YAML's)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--robots", type=int, default=None, metavar="N",
                       help=f"random robots to draw (default {d.robots})")
    group.add_argument("--scen", default=d.scen, metavar="FILE.scen",
                       help="MAPF scenario: robots at its agents' cell centres")
    p.add_argument("--seed", type=int, default=None, help=f"seed of the random robots (default {d.seed})")
    p.add_argument("--agents", type=int, default=d.agents, metavar="N",
                   help="scenario agents to take: the first N (required with --scen)")
    p.add_argument("--simplify", type=float, default=d.simplify, metavar="TOL",
                   help="outward simplification tolerance [m]: obstacles still cover every occupied cell and grow "
                        "by at most TOL (default: one cell for ROS maps, 0 for .map and images)")
    p.add_argument("--radius", type=float, default=d.radius, help=f"robot radius [m] (default {d.radius:g})")
    p.add_argument("--unknown", choices=UNKNOWN_CHOICES, default=d.unknown,
                   help=f"ROS maps: what unknown cells are (default {d.unknown})")
    p.add_argument("--safety-distance", type=float, default=d.safety_distance, metavar="DS",
                   help="OCA safety distance [m] written to the world (default: (resolution/2 - radius)/2 for "
                        f".map grids, capped at {PlannerSettings.safety_distance:g}; "
                        f"{PlannerSettings.safety_distance:g} otherwise)")
    p.add_argument("--name", default=d.name, help="world name (default: map-<map file stem>)")
    p.add_argument("--no-crop", action="store_true",
                   help="keep the whole map (default: crop the world to the free cells' bounding box plus one robot "
                        "diameter, in the map's coordinates)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: returns the exit code (0 written, 2 bad input)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(args_list)
    if args.scen is None and args.agents is not None:
        parser.error("--agents needs --scen")
    if args.scen is not None and args.agents is None:
        parser.error("--scen needs --agents N (how many of its agents to take)")
    if args.scen is not None and args.seed is not None:
        parser.error("--seed is for random robots; a scenario fixes the robots")
    output = Path(args.output)
    if output.suffix.lower() != ".json":
        parser.error(f"the output must be a .json world file, got '{output}'")
    try:
        settings = ImportSettings(
            resolution=args.resolution, simplify=args.simplify,
            robots=ImportSettings.robots if args.robots is None else args.robots,
            seed=ImportSettings.seed if args.seed is None else args.seed,
            scen=args.scen, agents=args.agents, radius=args.radius, unknown=args.unknown,
            safety_distance=args.safety_distance, name=args.name or output.stem, crop=not args.no_crop,
        )
    except FieldError as exc:  # a bad option: named as typed, for the map it was given with
        print(f"error: {WorldError(args.map, '--' + exc.where.replace('_', '-'), exc.problem)}", file=sys.stderr)
        return 2
    command = "python -m planner.maps " + " ".join(shlex.quote(a) for a in args_list)
    try:
        conversion = convert_map(args.map, settings, command=command)
    except WorldError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    data = conversion.world.to_dict()
    data = {"name": data["name"], "description": conversion.data["description"],
            **{k: v for k, v in data.items() if k != "name"}}
    try:
        write_json_atomically(output, data, indent=1)
    except OSError as exc:
        print(f"error: {output}: cannot write: {exc}", file=sys.stderr)
        return 2
    print(summary(conversion, output))
    return 0


def summary(conversion: MapConversion, output: Path) -> str:
    """The CLI's report: cells, contours, vertices before and after simplification, robots, times."""
    p = conversion.polygons
    w = conversion.world
    unknown = f", {p.unknown_cells} unknown" if p.unknown_cells else ""
    free = p.rows * p.cols - p.blocked_cells
    return "\n".join([
        f"map       {conversion.world.source}: {p.cols} x {p.rows} cells, {p.blocked_cells} blocked{unknown}, "
        f"{free} free",
        f"bounds    {list(w.bounds)} m",
        f"crop      {'off (--no-crop): the whole map' if conversion.crop is None else conversion.crop.describe()}",
        f"contours  {p.outer_contours} outer, {counted(p.hole_contours, 'hole')} "
        f"({p.contour_points} traced lattice points)",
        f"vertices  {p.vertices_exact} exact -> {p.vertices_simplified} simplified (tolerance {p.tolerance:g} m) "
        f"-> {p.vertices_world} in {len(w.obstacles)} hole-free obstacles",
        f"robots    {conversion.robots_from}, radius {w.robot.radius:g} m",
        f"time      {p.seconds:.3f} s polygons, {conversion.seconds:.3f} s total with validation",
        f"wrote     {output}",
    ])


if __name__ == "__main__":
    sys.exit(main())
