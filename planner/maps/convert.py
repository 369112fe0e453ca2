"""Worlds from occupancy-grid maps (ROS map_server, MAPF benchmark .map/.scen, plain images).

The map is read by planner.maps.readers, its blocked cells become polygons by planner.maps.polygonize (exact cell
outlines from OpenCV contours, outward simplification, hole-free pieces), the polygons are placed in metres
(x = origin_x + column * resolution, y = origin_y + (rows - row) * resolution: row 0 is the top of the file,
y points up in the world), robots come from a .scen file (cell centres) or are drawn at random with a seed,
and the result is validated by planner.world like any world file. The CLI is planner/maps/__main__.py.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from planner.errors import FieldError, WorldError
from planner.maps.polygonize import grid_polygons, simplify_outward, split_holes, vertex_count
from planner.maps.readers import OccupancyGrid, ScenarioAgent, cell_centre, read_grid, read_scenario
from planner.scenarios import random_tasks
from planner.validation import check_number
from planner.world import PlannerSettings, RobotModel, RobotTask, World, settings_dict, world_from_dict

log = logging.getLogger(__name__)

#: Decimals kept for vertex and robot coordinates [m] in the world (1e-9 m: removes float noise of origin + k * res).
COORD_DECIMALS = 9

UNKNOWN_CHOICES = ("occupied", "free")


@dataclass(frozen=True)
class ImportSettings:
    """How a map becomes a world; the CLI's defaults are these fields."""

    resolution: float | None = None
    """Cell side [m] for .map files and plain images (None: 1 m); a ROS YAML always uses its own."""
    simplify: float | None = None
    """Outward simplification tolerance [m]: obstacles grow by at most this (None: one cell for ROS maps,
    0 otherwise)."""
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
    crop: bool = True
    """Crop the world to the bounding box of the free cells plus one robot diameter (whole cells), keeping the
    map's coordinates; False: the whole map."""

    def __post_init__(self) -> None:
        """Raises FieldError naming the field (the CLI turns it into a message naming the map and the option)."""
        check_number(self.resolution, where="resolution", minimum=0, exclusive_minimum=True, allow_none=True)
        for name in ("simplify", "safety_distance"):
            check_number(getattr(self, name), where=name, minimum=0, allow_none=True)
        check_number(self.radius, where="radius", minimum=0, exclusive_minimum=True)
        check_number(self.robots, where="robots", integer=True, minimum=1)
        check_number(self.seed, where="seed", integer=True, minimum=0)  # numpy's default_rng takes no negative seed
        if self.scen is not None:
            if self.agents is None:
                raise FieldError("agents", "a scenario needs the number of agents to take (a positive integer)")
            check_number(self.agents, where="agents", integer=True, minimum=1)
        if self.scen is None and self.agents is not None:
            raise FieldError("agents", "only meaningful with a scenario (scen)")
        if self.unknown not in UNKNOWN_CHOICES:
            raise FieldError("unknown", f"must be one of {', '.join(UNKNOWN_CHOICES)}, got {self.unknown!r}")
        check_number(self.random_margin, where="random_margin", minimum=0)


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
class Crop:
    """The part of a map a world keeps: whole cells, rows counted from the top as in the file."""

    rows: tuple[int, int]
    """First row and the row after the last kept (0 is the top of the file)."""
    cols: tuple[int, int]
    """First column and the column after the last kept."""
    margin_cells: int
    """Cells kept around the free cells' bounding box: one robot diameter, rounded up to whole cells."""
    full_bounds: tuple[float, float, float, float]
    """The whole map's bounds [m]."""
    bounds: tuple[float, float, float, float]
    """The kept part's bounds [m], in the map's frame."""

    @property
    def cropped(self) -> bool:
        """Whether anything was cut away."""
        return self.bounds != self.full_bounds

    def describe(self) -> str:
        """One sentence for reports: what was kept, or that nothing was cut."""
        if not self.cropped:
            return "none (the free cells' bounding box plus one robot diameter is the whole map)"
        (r0, r1), (c0, c1) = self.rows, self.cols
        return (f"columns {c0}-{c1 - 1}, rows {r0}-{r1 - 1} (free cells' bounding box + {self.margin_cells} "
                f"cells, >= one robot diameter): bounds {list(self.bounds)} m of the map's {list(self.full_bounds)} m")


def crop_to_free(grid: OccupancyGrid, *, free: np.ndarray, margin: float) -> Crop:
    """The crop that keeps every free cell and margin [m] around their bounding box (rounded up to whole
    cells, within the map); free is the (rows, cols) bool of free cells (at least one).

    >>> from planner.maps.readers import OccupancyGrid
    >>> occupied = np.ones((6, 8), bool); occupied[2:4, 3:5] = False
    >>> g = OccupancyGrid(occupied, np.zeros((6, 8), bool), 0.5, (-2.0, 3.0), "m.yaml", "ros")
    >>> c = crop_to_free(g, free=~occupied, margin=0.6)
    >>> c.rows, c.cols, c.margin_cells, c.bounds
    ((0, 6), (1, 7), 2, (-1.5, 3.0, 1.5, 6.0))
    """
    rows, cols = grid.shape
    res = grid.resolution
    m = max(0, math.ceil(margin / res - 1e-9))
    used_rows = np.flatnonzero(free.any(axis=1))
    used_cols = np.flatnonzero(free.any(axis=0))
    r0, r1 = max(0, int(used_rows[0]) - m), min(rows, int(used_rows[-1]) + 1 + m)
    c0, c1 = max(0, int(used_cols[0]) - m), min(cols, int(used_cols[-1]) + 1 + m)
    ox, oy = grid.origin
    left, bottom = round(ox + c0 * res, COORD_DECIMALS), round(oy + (rows - r1) * res, COORD_DECIMALS)
    bounds = (left, bottom, round(left + (c1 - c0) * res, COORD_DECIMALS),
              round(bottom + (r1 - r0) * res, COORD_DECIMALS))
    if (r0, r1, c0, c1) == (0, rows, 0, cols):
        bounds = grid.bounds
    return Crop(rows=(r0, r1), cols=(c0, c1), margin_cells=m, full_bounds=grid.bounds, bounds=bounds)


def cropped_grid(grid: OccupancyGrid, crop: Crop) -> OccupancyGrid:
    """The grid's kept cells, placed where they are in the map's frame."""
    if not crop.cropped:
        return grid
    (r0, r1), (c0, c1) = crop.rows, crop.cols
    return replace(grid, occupied=grid.occupied[r0:r1, c0:c1], unknown=grid.unknown[r0:r1, c0:c1],
                   origin=(crop.bounds[0], crop.bounds[1]))


@dataclass(frozen=True)
class MapConversion:
    """A converted map: the validated world, its JSON form (with a description) and the figures."""

    world: World
    data: dict[str, Any]
    polygons: MapPolygons
    robots_from: str
    """Where the robots came from (scenario lines or random seed), for messages."""
    crop: Crop | None
    """What the world keeps of the map (None: --no-crop, the whole map)."""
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

    obstacles = (tuple(shapely.orient_polygons(shapely.transform(np.asarray(pieces, dtype=object), to_metres)))
                 if pieces else ())
    return MapPolygons(
        obstacles=obstacles, rows=rows, cols=cols, blocked_cells=int(blocked.sum()),
        unknown_cells=int(grid.unknown.sum()), outer_contours=found.outer, hole_contours=found.holes,
        contour_points=found.contour_points, vertices_exact=vertex_count(found.polygons),
        vertices_simplified=vertex_count(simplified), vertices_world=vertex_count(obstacles),
        tolerance=float(tolerance), seconds=time.perf_counter() - started,
    )


def scenario_robots(grid: OccupancyGrid, agents: Sequence[ScenarioAgent]) -> list[RobotTask]:
    """Robots at the centres of the agents' start and goal cells, ids a0, a1, ... in file order."""
    tasks = []
    for k, agent in enumerate(agents):
        start = cell_centre(grid, *agent.start)
        goal = cell_centre(grid, *agent.goal)
        tasks.append(RobotTask(id=f"a{k}", start=_rounded(start), goal=_rounded(goal)))
    return tasks


def convert_map(path: str | Path, settings: ImportSettings = ImportSettings(), *,
                command: str | None = None) -> MapConversion:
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
        hint = " (unknown cells count as blocked; try --unknown free)" if grid.unknown.any() else ""
        raise WorldError(source, "", f"no free space: all {rows * cols} cells are blocked{hint}")
    tolerance = default_tolerance(grid) if settings.simplify is None else float(settings.simplify)
    crop = crop_to_free(grid, free=~blocked, margin=2 * settings.radius) if settings.crop else None
    kept = grid if crop is None else cropped_grid(grid, crop)
    polys = polygonize_grid(kept, tolerance=tolerance, unknown_is_occupied=unknown_is_occupied)
    bounds = kept.bounds

    if settings.scen is not None:
        if settings.radius >= grid.resolution / 2:
            raise WorldError(settings.scen, "", f"a robot of radius {settings.radius:g} m does not fit in a "
                                                f"{grid.resolution:g} m cell between blocked neighbours; "
                                                f"pass --radius below {grid.resolution / 2:g}")
        agents = read_scenario(settings.scen, grid, agents=settings.agents)
        tasks = scenario_robots(grid, agents)
        lines = f"lines {agents[0].line}-{agents[-1].line}" if len(agents) > 1 else f"line {agents[0].line}"
        robots_from = f"the first {len(agents)} agents of {Path(settings.scen).name} ({lines}) at cell centres"
    else:
        tasks = random_tasks(source, bounds, polys.obstacles, count=settings.robots, radius=settings.radius,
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
    description = describe(grid, polys, robots_from, settings.radius, safety, command, crop=crop)
    data: dict[str, Any] = {
        "name": name,
        "description": description,
        "bounds": [float(v) for v in bounds],
        "obstacles": [{"id": f"m{k}", "polygon": [[float(x), float(y)] for x, y in np.asarray(p.exterior.coords)[:-1]]}
                      for k, p in enumerate(polys.obstacles)],
        "robots": [{"id": t.id, "start": list(t.start), "goal": list(t.goal)} for t in tasks],
        "robot": settings_dict(RobotModel(radius=settings.radius)),
        "planner": settings_dict(planner_settings),
    }
    world = world_from_dict(data, source=source, default_name=name)
    log.info("%s: %d cells, %d blocked; %d outer and %d hole contours; "
             "vertices %d exact, %d simplified, %d in %d obstacles",
             source, rows * cols, polys.blocked_cells, polys.outer_contours, polys.hole_contours, polys.vertices_exact,
             polys.vertices_simplified, polys.vertices_world, len(polys.obstacles))
    return MapConversion(world=world, data=data, polygons=polys, robots_from=robots_from, crop=crop,
                         seconds=time.perf_counter() - started)


def world_from_map(path: str | Path, settings: ImportSettings = ImportSettings()) -> World:
    """The validated World of a map file (defaults: 1 m cells for .map/images, 4 random robots, seed 0)."""
    return convert_map(path, settings).world


def describe(grid: OccupancyGrid, polys: MapPolygons, robots_from: str, radius: float, safety: float,
             command: str | None, *, crop: Crop | None = None) -> str:
    """One paragraph for the world's description: origin, cells, crop, contours, vertices, robots, the command.

    The counts after the crop sentence are of the kept cells; a map the crop leaves whole reads as before."""
    unknown = f", {polys.unknown_cells} unknown" if polys.unknown_cells else ""
    rows, cols = grid.shape
    counts = f"{polys.blocked_cells} blocked{unknown}"
    cropped = ""
    if crop is not None and crop.cropped:
        cropped = f"Cropped to {crop.describe()}; the kept {polys.cols} x {polys.rows} cells: {counts}. "
        counts = "cropped below"
    text = (
        f"Converted from {Path(grid.source).name} ({grid.kind}): {cols} x {rows} cells of "
        f"{grid.resolution:g} m, {counts}; map row 0 is the top (y up in the world), "
        f"bottom-left corner at ({grid.origin[0]:g}, {grid.origin[1]:g}) m. "
        f"{cropped}OpenCV contours: {polys.outer_contours} outer, {counted(polys.hole_contours, 'hole')}; "
        f"vertices {polys.vertices_exact} exact, {polys.vertices_simplified} after outward simplification "
        f"(tolerance {polys.tolerance:g} m), {polys.vertices_world} in {len(polys.obstacles)} hole-free obstacles. "
        f"Robots: {robots_from}, radius {radius:g} m; OCA safety distance {safety:g} m (adaptive)."
    )
    if command:
        text += f" Made by: {command}"
    return text


def counted(n: int, noun: str) -> str:
    """"1 hole", "2 holes"."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"



def _rounded(point: tuple[float, float]) -> tuple[float, float]:
    return (round(point[0], COORD_DECIMALS), round(point[1], COORD_DECIMALS))
