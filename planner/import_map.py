"""Worlds from occupancy-grid maps (ROS map_server, MAPF benchmark .map/.scen, plain images), and its CLI.

    python -m planner.import_map MAP [--resolution M] [--robots N --seed S | --scen FILE.scen --agents N]
                                 [--simplify TOL] [--radius R] [--unknown occupied|free] -o worlds/NAME.json

The map is read by planner.maps, its blocked cells become polygons by planner.polygonize (exact cell
outlines from OpenCV contours, outward simplification, hole-free pieces), the polygons are placed in metres
(x = origin_x + column * resolution, y = origin_y + (rows - row) * resolution: row 0 is the top of the file,
y points up in the world), robots come from a .scen file (cell centres) or are drawn at random with a seed,
and the result is validated by planner.world like any world file. The CLI writes the world atomically and
prints what the conversion found; errors exit with status 2 and one message.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon

from planner.errors import WorldError
from planner.geometry import ConfigurationSpace, polygon_parts
from planner.maps import OccupancyGrid, ScenarioAgent, cell_centre, read_grid, read_scenario
from planner.polygonize import grid_polygons, simplify_outward, split_holes, vertex_count
from planner.world import PlannerSettings, RobotModel, RobotTask, World, settings_dict, world_from_dict

log = logging.getLogger(__name__)

#: Decimals kept for vertex and robot coordinates [m] in the world (1e-9 m: removes float noise of origin + k * res).
COORD_DECIMALS = 9

#: Random points drawn per batch when placing random robots; a start whose piece of free space takes no goal
#: within DRAW_STALL batches is dropped; give up after DRAW_STALL batches place nothing, or DRAW_BATCHES in all.
DRAW_BATCH = 512
DRAW_STALL = 20
DRAW_BATCHES = 1000

UNKNOWN_CHOICES = ("occupied", "free")


@dataclass(frozen=True)
class ImportSettings:
    """How a map becomes a world; the CLI's defaults are these fields."""

    resolution: float | None = None
    """Cell side [m] for .map files and plain images (None: 1 m); a ROS YAML always uses its own."""
    simplify: float | None = None
    """Outward simplification tolerance [m]: obstacles grow by at most this (None: one cell for ROS maps, 0 otherwise)."""
    robots: int = 4
    """Random robots to draw when no scenario is given."""
    seed: int = 0
    """Seed of the random robots."""
    scen: str | None = None
    """A MAPF .scen file: robots are its first ``agents`` start/goal cell centres."""
    agents: int | None = None
    """How many scenario agents to take (required with scen)."""
    radius: float = RobotModel.radius
    """Robot footprint radius [m]."""
    unknown: str = "occupied"
    """What unknown cells of a ROS map are: 'occupied' (never plan through unexplored space) or 'free'."""
    random_margin: float = 0.05
    """Extra gap [m] random robots keep from obstacles, walls and each other beyond the radius / a body."""
    safety_distance: float | None = None
    """OCA D_s [m] (None: for .map grids half the gap a cell-centred robot leaves in a one-cell aisle,
    (resolution / 2 - radius) / 2, capped at the planner default; otherwise the planner default)."""
    name: str | None = None
    """World name (None: 'map-' + the map file's stem)."""

    def __post_init__(self) -> None:
        for name in ("resolution", "simplify", "safety_distance"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                                      or value < 0 or (name == "resolution" and value == 0)):
                raise ValueError(f"{name}: must be a {'positive' if name == 'resolution' else 'non-negative'} number, got {value!r}")
        if not (isinstance(self.radius, (int, float)) and math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius: must be a positive number, got {self.radius!r}")
        if isinstance(self.robots, bool) or not isinstance(self.robots, int) or self.robots < 1:
            raise ValueError(f"robots: must be a positive integer, got {self.robots!r}")
        if self.scen is not None and (self.agents is None or self.agents < 1):
            raise ValueError("agents: a scenario needs the number of agents to take (a positive integer)")
        if self.scen is None and self.agents is not None:
            raise ValueError("agents: only meaningful with a scenario (scen)")
        if self.unknown not in UNKNOWN_CHOICES:
            raise ValueError(f"unknown: must be one of {', '.join(UNKNOWN_CHOICES)}, got {self.unknown!r}")
        if self.random_margin < 0:
            raise ValueError(f"random_margin: must be >= 0, got {self.random_margin!r}")


@dataclass(frozen=True)
class MapPolygons:
    """Obstacle polygons of one grid in metres, with the figures of each conversion step."""

    obstacles: tuple[Polygon, ...]
    """Hole-free obstacle polygons [m], as they go into the world."""
    rows: int
    cols: int
    blocked_cells: int
    """Cells turned into obstacles (occupied, plus unknown when they count as occupied)."""
    unknown_cells: int
    outer_contours: int
    hole_contours: int
    contour_points: int
    """Pixels OpenCV traced (on the doubled lattice), before merging collinear runs."""
    vertices_exact: int
    """Vertices of the exact cell outlines (corners only), holes included."""
    vertices_simplified: int
    """Vertices after outward simplification."""
    vertices_world: int
    """Vertices of the hole-free pieces written to the world."""
    tolerance: float
    """Simplification tolerance used [m]."""
    seconds: float
    """Wall time of contours + simplification + hole splitting [s]."""


@dataclass(frozen=True)
class MapConversion:
    """A converted map: the validated world, its JSON form (with a description) and the figures."""

    world: World
    data: dict[str, Any]
    polygons: MapPolygons
    robots_from: str
    """Where the robots came from (scenario lines or random seed), for messages."""
    seconds: float
    """Wall time of the whole conversion, validation included [s]."""


def default_tolerance(grid: OccupancyGrid) -> float:
    """The default simplification tolerance [m]: one cell for ROS (SLAM) maps, whose walls are noisy staircases,
    and 0 for MAPF grids and images, whose cells are meant exactly."""
    return grid.resolution if grid.kind == "ros" else 0.0


def polygonize_grid(grid: OccupancyGrid, *, tolerance: float = 0.0, unknown_is_occupied: bool = True) -> MapPolygons:
    """The grid's blocked cells as hole-free polygons [m], simplified outward by at most tolerance [m]."""
    started = time.perf_counter()
    blocked = grid.blocked(unknown_is_occupied=unknown_is_occupied)
    rows, cols = grid.shape
    found = grid_polygons(blocked)
    tol_cells = tolerance / grid.resolution
    simplified = [simplify_outward(p, tol_cells) for p in found.polygons] if tol_cells > 0 else list(found.polygons)
    pieces = [piece for p in simplified for piece in split_holes(p)]
    ox, oy = grid.origin
    res = grid.resolution

    def to_metres(coords: np.ndarray) -> np.ndarray:
        out = np.empty_like(coords)
        out[:, 0] = ox + coords[:, 0] * res
        out[:, 1] = oy + (rows - coords[:, 1]) * res
        return np.round(out, COORD_DECIMALS)

    obstacles = tuple(shapely.orient_polygons(shapely.transform(np.asarray(pieces, dtype=object), to_metres))) if pieces else ()
    return MapPolygons(
        obstacles=obstacles, rows=rows, cols=cols, blocked_cells=int(blocked.sum()),
        unknown_cells=int(grid.unknown.sum()), outer_contours=found.outer, hole_contours=found.holes,
        contour_points=found.contour_points, vertices_exact=vertex_count(found.polygons),
        vertices_simplified=vertex_count(simplified), vertices_world=vertex_count(obstacles),
        tolerance=float(tolerance), seconds=time.perf_counter() - started,
    )


def robot_model(radius: float) -> RobotModel:
    """The default robot with the given radius [m]; track and wheels shrink with a smaller body so it stays valid."""
    default = RobotModel()
    if radius >= default.radius:
        return RobotModel(radius=radius)
    scale = radius / default.radius
    return RobotModel(radius=radius, track_width=default.track_width * scale, wheel_radius=default.wheel_radius * scale)


def scenario_robots(grid: OccupancyGrid, agents: Sequence[ScenarioAgent]) -> list[RobotTask]:
    """Robots at the centres of the agents' start and goal cells, ids a0, a1, ... in file order."""
    tasks = []
    for k, agent in enumerate(agents):
        start = cell_centre(grid, *agent.start)
        goal = cell_centre(grid, *agent.goal)
        tasks.append(RobotTask(id=f"a{k}", start=_rounded(start), goal=_rounded(goal)))
    return tasks


def random_robots(source: str, bounds: Sequence[float], obstacles: Sequence[Polygon], *, count: int, radius: float,
                  seed: int, margin: float = 0.05) -> list[RobotTask]:
    """count robots drawn uniformly in free space with numpy's default_rng(seed).

    Every start and goal keeps radius + margin [m] from obstacles and walls and 2 * radius + margin from every
    other start and goal, and each goal lies in the same connected piece of free space as its start (so it
    is reachable). Raises WorldError when the free space cannot hold them.
    """
    cspace = ConfigurationSpace.build(bounds, list(obstacles), radius + margin)
    parts = polygon_parts(cspace.free)
    if not parts:
        raise WorldError(source, "", f"no free space wide enough for a robot of radius {radius:g} m")
    tree = shapely.STRtree(parts)
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = cspace.inner_bounds
    separation = 2 * radius + margin
    chosen: list[tuple[float, float]] = []
    tasks: list[RobotTask] = []
    pending_start: tuple[tuple[float, float], int] | None = None
    stalled = 0
    for _ in range(DRAW_BATCHES):
        if stalled >= DRAW_STALL:
            if pending_start is None:
                break
            chosen.remove(pending_start[0])  # its piece of free space is too small for a goal: start again
            pending_start, stalled = None, 0
        placed = len(chosen)
        pts = np.column_stack([rng.uniform(x0, x1, DRAW_BATCH), rng.uniform(y0, y1, DRAW_BATCH)])
        pts = np.round(pts, 3)  # millimetres: readable world files
        free = cspace.points_free(pts)
        part_of = np.full(len(pts), -1)
        hit_pt, hit_part = tree.query(shapely.points(pts), predicate="intersects")
        part_of[hit_pt] = hit_part
        for p, ok, part in zip(pts, free, part_of):
            if not ok or part < 0:
                continue
            point = (float(p[0]), float(p[1]))
            if chosen and np.min(np.hypot(*(np.asarray(chosen) - point).T)) < separation:
                continue
            if pending_start is None:
                pending_start = (point, int(part))
                chosen.append(point)
            elif part == pending_start[1]:
                chosen.append(point)
                tasks.append(RobotTask(id=f"r{len(tasks)}", start=pending_start[0], goal=point))
                pending_start = None
                if len(tasks) == count:
                    return tasks
        stalled = stalled + 1 if len(chosen) == placed else 0
    raise WorldError(source, "robots", f"could place only {len(tasks)} of {count} random robots (radius {radius:g} m) "
                                       f"in the free space; ask for fewer robots or a smaller radius")


def convert_map(path: str | Path, settings: ImportSettings = ImportSettings(), *, command: str | None = None) -> MapConversion:
    """Read, polygonise, populate and validate: the world of a map file. Raises WorldError for a bad map.

    command, when given, is recorded in the world's description (the CLI passes the command line).
    """
    started = time.perf_counter()
    grid = read_grid(path, resolution=settings.resolution)
    return convert_grid(grid, settings, command=command, started=started)


def convert_grid(grid: OccupancyGrid, settings: ImportSettings = ImportSettings(), *, command: str | None = None,
                 started: float | None = None) -> MapConversion:
    """The world of an already-read grid (see convert_map); settings.resolution is not applied here."""
    started = time.perf_counter() if started is None else started
    source = grid.source
    rows, cols = grid.shape
    unknown_is_occupied = settings.unknown == "occupied"
    blocked = grid.blocked(unknown_is_occupied=unknown_is_occupied)
    if blocked.all():
        raise WorldError(source, "", f"no free space: all {rows * cols} cells are blocked"
                                     + (" (unknown cells count as blocked; try --unknown free)" if grid.unknown.any() else ""))
    tolerance = default_tolerance(grid) if settings.simplify is None else float(settings.simplify)
    polys = polygonize_grid(grid, tolerance=tolerance, unknown_is_occupied=unknown_is_occupied)
    bounds = grid.bounds

    if settings.scen is not None:
        if settings.radius >= grid.resolution / 2:
            raise WorldError(settings.scen, "", f"a robot of radius {settings.radius:g} m does not fit in a {grid.resolution:g} m cell "
                                                f"between blocked neighbours; pass --radius below {grid.resolution / 2:g}")
        agents = read_scenario(settings.scen, grid, agents=settings.agents)
        tasks = scenario_robots(grid, agents)
        lines = f"lines {agents[0].line}-{agents[-1].line}" if len(agents) > 1 else f"line {agents[0].line}"
        robots_from = f"the first {len(agents)} agents of {Path(settings.scen).name} ({lines}) at cell centres"
    else:
        tasks = random_robots(source, bounds, polys.obstacles, count=settings.robots, radius=settings.radius,
                              seed=settings.seed, margin=settings.random_margin)
        robots_from = f"{len(tasks)} random robots, seed {settings.seed}"

    if settings.safety_distance is not None:
        safety = float(settings.safety_distance)
    elif grid.kind == "mapf":
        safety = min(PlannerSettings.safety_distance, max(0.0, (grid.resolution / 2 - settings.radius) / 2))
    else:
        safety = PlannerSettings.safety_distance
    planner_settings = PlannerSettings(safety_distance=round(safety, COORD_DECIMALS), adaptive_safety_distance=True)
    name = settings.name or f"map-{Path(source).stem}"
    description = describe(grid, polys, robots_from, settings.radius, safety, command)
    data: dict[str, Any] = {
        "name": name,
        "description": description,
        "bounds": [float(v) for v in bounds],
        "obstacles": [{"id": f"m{k}", "polygon": [[float(x), float(y)] for x, y in np.asarray(p.exterior.coords)[:-1]]}
                      for k, p in enumerate(polys.obstacles)],
        "robots": [{"id": t.id, "start": list(t.start), "goal": list(t.goal)} for t in tasks],
        "robot": settings_dict(robot_model(settings.radius)),
        "planner": settings_dict(planner_settings),
    }
    world = world_from_dict(data, source=source, default_name=name)
    log.info("%s: %d cells, %d blocked; %d outer and %d hole contours; vertices %d exact, %d simplified, %d in %d obstacles",
             source, rows * cols, polys.blocked_cells, polys.outer_contours, polys.hole_contours, polys.vertices_exact,
             polys.vertices_simplified, polys.vertices_world, len(polys.obstacles))
    return MapConversion(world=world, data=data, polygons=polys, robots_from=robots_from,
                         seconds=time.perf_counter() - started)


def world_from_map(path: str | Path, settings: ImportSettings = ImportSettings()) -> World:
    """The validated World of a map file (defaults: 1 m cells for .map/images, 4 random robots, seed 0)."""
    return convert_map(path, settings).world


def describe(grid: OccupancyGrid, polys: MapPolygons, robots_from: str, radius: float, safety: float,
             command: str | None) -> str:
    """One paragraph for the world's description: origin, cells, contours, vertices, robots, the command."""
    unknown = f", {polys.unknown_cells} unknown" if polys.unknown_cells else ""
    text = (
        f"Converted from {Path(grid.source).name} ({grid.kind}): {polys.cols} x {polys.rows} cells of {grid.resolution:g} m, "
        f"{polys.blocked_cells} blocked{unknown}; map row 0 is the top (y up in the world), bottom-left corner at "
        f"({grid.origin[0]:g}, {grid.origin[1]:g}) m. OpenCV contours: {polys.outer_contours} outer, {_count(polys.hole_contours, 'hole')}; "
        f"vertices {polys.vertices_exact} exact, {polys.vertices_simplified} after outward simplification "
        f"(tolerance {polys.tolerance:g} m), {polys.vertices_world} in {len(polys.obstacles)} hole-free obstacles. "
        f"Robots: {robots_from}, radius {radius:g} m; OCA safety distance {safety:g} m (adaptive)."
    )
    if command:
        text += f" Made by: {command}"
    return text


def import_benchmark(*, mapf_dir: str | Path | None = None, grid_size: int = 1024, seed: int = 0, repeat: int = 3,
                     worst_case: bool = True) -> list[dict[str, Any]]:
    """Conversion time [s] and vertex counts for the MAPF warehouse and synthetic grid_size^2 grids.

    Rows: the warehouse polygonised exactly, and as a whole world (its scenario's first 10 agents, validation
    included); smooth random blobs (~30 % blocked, walls around) exactly and with a one-cell tolerance, and
    as a whole world (4 random robots, validated); with worst_case, salt noise (20 % of cells blocked
    independently: tens of thousands of tiny polygons, many touching only at corners). Polygon times are
    the best of ``repeat`` runs, world times and the worst case one run (wall clock, this machine).
    """
    mapf_dir = Path(mapf_dir) if mapf_dir is not None else Path(__file__).resolve().parents[1] / "worlds" / "maps" / "mapf"
    warehouse = mapf_dir / "warehouse-10-20-10-2-1.map"
    scen = mapf_dir / "warehouse-10-20-10-2-1-random-1.scen"
    rows: list[dict[str, Any]] = []
    grid = read_grid(warehouse)
    rows.append(_bench_row("mapf warehouse-10-20-10-2-1 polygons", _best(lambda: polygonize_grid(grid), repeat)))
    conversion = convert_map(warehouse, ImportSettings(scen=str(scen), agents=10))
    rows.append(_bench_row("mapf warehouse-10-20-10-2-1 world (10 agents, validated)", conversion.polygons, total_s=conversion.seconds))
    blobs = synthetic_grid(grid_size, seed=seed)
    for tol in (0.0, 1.0):
        rows.append(_bench_row(f"synthetic {grid_size}x{grid_size} blobs polygons (tolerance {tol:g} cell)",
                               _best(lambda: polygonize_grid(blobs, tolerance=tol), repeat)))
    conversion = convert_grid(blobs, ImportSettings(simplify=1.0, robots=4, seed=seed))
    rows.append(_bench_row(f"synthetic {grid_size}x{grid_size} blobs world (tolerance 1 cell, 4 random robots, validated)",
                           conversion.polygons, total_s=conversion.seconds))
    if worst_case:
        rng = np.random.default_rng(seed)
        occupied = rng.random((grid_size, grid_size)) < 0.2
        noise = OccupancyGrid(occupied, np.zeros_like(occupied), 1.0, (0.0, 0.0), f"<salt noise {grid_size}>", "image")
        rows.append(_bench_row(f"synthetic {grid_size}x{grid_size} salt noise 20 % polygons (worst case)", polygonize_grid(noise)))
    return rows


def _best(run, repeat: int) -> MapPolygons:
    """The run with the smallest polygonize time of ``repeat`` (all give the same polygons)."""
    return min((run() for _ in range(max(1, repeat))), key=lambda p: p.seconds)


def _bench_row(case: str, polys: MapPolygons, *, total_s: float | None = None) -> dict[str, Any]:
    row = {
        "case": case, "cells": polys.rows * polys.cols, "blocked_cells": polys.blocked_cells,
        "outer_contours": polys.outer_contours, "hole_contours": polys.hole_contours,
        "vertices_exact": polys.vertices_exact, "vertices_simplified": polys.vertices_simplified,
        "obstacles": len(polys.obstacles), "vertices_world": polys.vertices_world,
        "tolerance_m": polys.tolerance, "polygonize_s": round(polys.seconds, 4),
    }
    if total_s is not None:
        row["total_s"] = round(total_s, 4)
    return row


def synthetic_grid(size: int = 1024, *, seed: int = 0, blocked_fraction: float = 0.3) -> OccupancyGrid:
    """A reproducible size x size test grid of 1 m cells: smoothed random noise thresholded into blobs, walled in."""
    import cv2

    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.random((size, size)).astype(np.float32), (0, 0), sigmaX=size / 128)
    occupied = noise > np.quantile(noise, 1 - blocked_fraction)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    return OccupancyGrid(occupied, np.zeros_like(occupied), 1.0, (0.0, 0.0), f"<synthetic {size}x{size} seed {seed}>", "image")


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _rounded(point: tuple[float, float]) -> tuple[float, float]:
    return (round(point[0], COORD_DECIMALS), round(point[1], COORD_DECIMALS))


# ----------------------------------------------------------------------------------------------------------------
# CLI


def _parser() -> argparse.ArgumentParser:
    d = ImportSettings()
    p = argparse.ArgumentParser(
        prog="python -m planner.import_map",
        description="Convert an occupancy-grid map (ROS map_server .yaml, MAPF .map, or a black-and-white image) into a world file.",
    )
    p.add_argument("map", help="map file: .yaml/.yml (ROS map_server), .map (MAPF benchmark), or an image (.png .pgm .bmp .jpg .tif)")
    p.add_argument("-o", "--output", required=True, help="world JSON to write (atomically), e.g. worlds/NAME.json")
    p.add_argument("--resolution", type=float, default=d.resolution, metavar="M_PER_CELL",
                   help="cell side [m] for .map files and images (default 1; ROS maps use their YAML's)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--robots", type=int, default=None, metavar="N", help=f"random robots to draw (default {d.robots})")
    group.add_argument("--scen", default=d.scen, metavar="FILE.scen", help="MAPF scenario: robots at its agents' cell centres")
    p.add_argument("--seed", type=int, default=None, help=f"seed of the random robots (default {d.seed})")
    p.add_argument("--agents", type=int, default=d.agents, metavar="N", help="scenario agents to take: the first N (required with --scen)")
    p.add_argument("--simplify", type=float, default=d.simplify, metavar="TOL",
                   help="outward simplification tolerance [m]: obstacles still cover every occupied cell and grow by at most TOL "
                        "(default: one cell for ROS maps, 0 for .map and images)")
    p.add_argument("--radius", type=float, default=d.radius, help=f"robot radius [m] (default {d.radius:g})")
    p.add_argument("--unknown", choices=UNKNOWN_CHOICES, default=d.unknown,
                   help=f"ROS maps: what unknown cells are (default {d.unknown})")
    p.add_argument("--safety-distance", type=float, default=d.safety_distance, metavar="DS",
                   help="OCA safety distance [m] written to the world (default: (resolution/2 - radius)/2 for .map grids, "
                        f"capped at {PlannerSettings.safety_distance:g}; {PlannerSettings.safety_distance:g} otherwise)")
    p.add_argument("--name", default=d.name, help="world name (default: map-<map file stem>)")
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
            safety_distance=args.safety_distance, name=args.name or output.stem,
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    command = "python -m planner.import_map " + " ".join(_quote(a) for a in args_list)
    try:
        conversion = convert_map(args.map, settings, command=command)
    except WorldError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    data = conversion.world.to_dict()
    data = {"name": data["name"], "description": conversion.data["description"], **{k: v for k, v in data.items() if k != "name"}}
    try:
        write_atomically(output, json.dumps(data, indent=1) + "\n")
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
        f"map       {conversion.world.source}: {p.cols} x {p.rows} cells, {p.blocked_cells} blocked{unknown}, {free} free",
        f"bounds    {list(w.bounds)} m",
        f"contours  {p.outer_contours} outer, {_count(p.hole_contours, 'hole')} ({p.contour_points} traced lattice points)",
        f"vertices  {p.vertices_exact} exact -> {p.vertices_simplified} simplified (tolerance {p.tolerance:g} m) "
        f"-> {p.vertices_world} in {len(w.obstacles)} hole-free obstacles",
        f"robots    {conversion.robots_from}, radius {w.robot.radius:g} m",
        f"time      {p.seconds:.3f} s polygons, {conversion.seconds:.3f} s total with validation",
        f"wrote     {output}",
    ])


def write_atomically(path: Path, text: str) -> None:
    """Write text to path through a temporary file in the same folder and a rename: never a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; give it the mode a plain open() would
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _quote(arg: str) -> str:
    import shlex

    return shlex.quote(arg)


if __name__ == "__main__":
    sys.exit(main())
