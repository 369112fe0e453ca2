"""Seeded scenarios: the warehouses and random fleets that worlds/generate.py, the benchmarks and the tests use.

- ``warehouse(n_robots, seed=...)``: a grid of rack rows (any size: the fleet benchmark's 6 x 4 hall, the planner
  benchmark's 200 racks) with n random tasks from ``random_tasks``;
- ``dock_warehouse()``: the hand-laid hall of ``worlds/warehouse.json`` (docks, pillars, a cross aisle);
- ``random_tasks(...)``: the one random start/goal sampler (also the map importer's ``--robots N``);
- ``synthetic_grid(size, seed=...)``: a reproducible occupancy grid of random blobs (map import tests and benchmark).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon

from planner.errors import WorldError
from planner.geometry import ConfigurationSpace, polygon_parts
from planner.maps.readers import OccupancyGrid
from planner.world import RobotModel, RobotTask, World, world_from_dict

#: Robot radius [m] of the shipped worlds (the RobotModel default).
RADIUS = RobotModel.radius


# ----------------------------------------------------------------------------------------------------------------
# World-format builders


def box(oid: str, cx: float, cy: float, w: float, h: float, yaw: float | None = None) -> dict[str, Any]:
    """A box obstacle in the world format's shorthand (centre, size [m], yaw [rad])."""
    entry: dict[str, Any] = {"id": oid, "box": {"center": [cx, cy], "size": [w, h]}}
    if yaw is not None:
        entry["box"]["yaw"] = yaw
    return entry


def poly(oid: str, vertices: list[tuple[float, float]]) -> dict[str, Any]:
    """A polygon obstacle in the world format."""
    return {"id": oid, "polygon": [[float(x), float(y)] for x, y in vertices]}


def robot(rid: str, start: tuple[float, float], goal: tuple[float, float],
          heading: float | None = None) -> dict[str, Any]:
    """A robot task in the world format (start_heading [rad] only when given)."""
    entry: dict[str, Any] = {"id": rid, "start": [float(start[0]), float(start[1])],
                             "goal": [float(goal[0]), float(goal[1])]}
    if heading is not None:
        entry["start_heading"] = heading
    return entry


# ----------------------------------------------------------------------------------------------------------------
# The shipped hall (worlds/warehouse.json)


def dock_warehouse() -> dict[str, Any]:
    """Two blocks of 5 rack rows (10 m x 1 m) with 2 m aisles, a 3 m cross aisle with pillars, 8 docks.

    Aisles are 2 m: grown by radius + D_s = 0.5 m on both racks they leave 1.0 m, so OCA fits, and two
    robots of radius 0.3 m can pass each other (1.2 m needed). Docks are bays between 0.2 m bumpers along
    the south wall; robots go from docks to rack faces and across the hall.
    """
    obstacles = []
    rack_rows = [4.5, 7.5, 10.5, 13.5, 16.5]  # rack centre lines [m]; racks 1 m deep -> aisles 2 m wide
    for k, y in enumerate(rack_rows):
        obstacles.append(box(f"rack_W{k + 1}", 7.0, y, 10.0, 1.0))   # x 2..12
        obstacles.append(box(f"rack_E{k + 1}", 22.0, y, 10.0, 1.0))  # x 17..27 (cross aisle x 12..17)
    # pillars in the cross aisle, in line with the racks (leave 2 m on each side), and two in the dock area
    for k, y in enumerate([4.5, 10.5, 16.5]):
        obstacles.append(box(f"pillar_{k + 1}", 14.5, y, 0.5, 0.5))
    obstacles.append(box("pillar_4", 8.0, 2.3, 0.5, 0.5, yaw=math.pi / 4))
    obstacles.append(box("pillar_5", 21.0, 2.3, 0.5, 0.5, yaw=math.pi / 4))
    # dock bumpers on the south wall; bays between them at x = 4.5, 7.5, ..., 25.5
    for k, x in enumerate([3.0, 6.0, 9.0, 12.0, 18.0, 21.0, 24.0, 27.0]):
        obstacles.append(box(f"dock_bumper_{k + 1}", x, 0.6, 0.2, 1.2))
    robots = [
        robot("dock1", (4.5, 0.8), (6.0, 6.0), math.pi / 2),
        robot("dock2", (7.5, 0.8), (20.0, 9.0), math.pi / 2),
        robot("dock3", (10.5, 0.8), (25.0, 15.0), math.pi / 2),
        robot("dock4", (13.5, 1.0), (3.0, 12.0), math.pi / 2),
        robot("dock5", (16.0, 1.0), (9.0, 18.5), math.pi / 2),
        robot("dock6", (19.5, 0.8), (22.0, 6.0), math.pi / 2),
        robot("dock7", (22.5, 0.8), (5.0, 15.0), math.pi / 2),
        robot("dock8", (25.5, 0.8), (18.0, 12.0), math.pi / 2),
        robot("across_W", (1.0, 9.0), (29.0, 12.0), 0.0),
        robot("across_E", (29.0, 18.5), (1.0, 3.0), math.pi),
    ]
    return {
        "name": "warehouse",
        "description": "30 m x 20 m warehouse: 10 shelving racks (10 m x 1 m) in two blocks with 2 m aisles, "
                       "a 5 m cross aisle with pillars, 8 dock bays on the south wall; 8 robots from docks to "
                       "shelves, 2 across the hall.",
        "bounds": [0.0, 0.0, 30.0, 20.0],
        "obstacles": obstacles,
        "robots": robots,
        "robot": {"radius": RADIUS, "max_speed": 1.0},
        "planner": {"algorithm": "oca", "delta": 0.1, "safety_distance": 0.2},
    }


# ----------------------------------------------------------------------------------------------------------------
# Rack-grid warehouses with random fleets


def warehouse(n_robots: int, *, seed: int, algorithm: str = "vg", rows: int = 6, columns: int = 4,
              racks: int | None = None, rack_size: tuple[float, float] = (5.0, 1.0), aisle: float = 1.6,
              cross_aisle: float = 2.0, border: float = 3.0, min_trip: float = 0.0, name: str | None = None) -> World:
    """A warehouse of rack boxes in ``rows`` x ``columns`` (the first ``racks`` of them, row by row, when given),
    ``aisle`` [m] between rows, ``cross_aisle`` [m] between racks of a row, ``border`` [m] to the walls, and
    ``n_robots`` seeded tasks from random_tasks: starts and goals at least radius + 5 cm from racks and walls,
    2 x radius + 0.1 m (the default schedule margin) from each other, goals ``min_trip`` [m] from their start.

    >>> w = warehouse(10, seed=1)
    >>> len(w.robots), len(w.obstacles), w.bounds
    (10, 24, (0.0, 0.0, 32.0, 20.0))
    >>> w = warehouse(2, seed=0, racks=20, rows=2, columns=10, rack_size=(4.0, 1.0), aisle=2.0, cross_aisle=1.5,
    ...               border=2.0)
    >>> w.bounds, len(w.obstacles), len(w.robots)
    ((0.0, 0.0, 57.5, 8.0), 20, 2)
    """
    w, h = rack_size
    width = 2 * border + columns * w + (columns - 1) * cross_aisle
    height = 2 * border + rows * h + (rows - 1) * aisle
    obstacles = []
    for k in range(rows * columns if racks is None else racks):
        r, c = divmod(k, columns)
        cx = border + c * (w + cross_aisle) + w / 2
        cy = border + r * (h + aisle) + h / 2
        obstacles.append(box(f"rack-{r}-{c}", cx, cy, w, h))
    bounds = (0.0, 0.0, float(width), float(height))
    name = name or f"warehouse-{n_robots}-seed{seed}"
    polygons = [shapely.box(o["box"]["center"][0] - w / 2, o["box"]["center"][1] - h / 2,
                            o["box"]["center"][0] + w / 2, o["box"]["center"][1] + h / 2) for o in obstacles]
    tasks = random_tasks(name, bounds, polygons, count=n_robots, radius=RADIUS, seed=seed, margin=0.05,
                         separation=2 * RADIUS + 0.1, min_trip=min_trip, id_format="r{:02d}")
    robots = [robot(t.id, t.start, t.goal) for t in tasks]
    return world_from_dict({"name": name, "bounds": list(bounds), "obstacles": obstacles, "robots": robots,
                            "planner": {"algorithm": algorithm}}, source=f"<warehouse {n_robots} seed {seed}>")


#: Random points drawn per batch when placing random robots; a start whose piece of free space takes no goal
#: within DRAW_STALL batches is dropped; give up after DRAW_STALL batches place nothing, or DRAW_BATCHES in all.
DRAW_BATCH = 512
DRAW_STALL = 20
DRAW_BATCHES = 1000



def random_tasks(source: str, bounds: Sequence[float], obstacles: Sequence[Polygon], *, count: int, radius: float,
                 seed: int, margin: float = 0.05, separation: float | None = None, min_trip: float = 0.0,
                 id_format: str = "r{}") -> list[RobotTask]:
    """count robots drawn uniformly in free space with numpy's default_rng(seed).

    Every start and goal keeps radius + margin [m] from obstacles and walls and ``separation`` (default
    2 * radius + margin) [m] from every other start and goal, each goal lies at least ``min_trip`` [m] from its
    start and in the same connected piece of free space (so it is reachable). Robot k is named
    ``id_format.format(k)``. Raises WorldError when the free space cannot hold them.
    """
    cspace = ConfigurationSpace.build(bounds, list(obstacles), radius + margin)
    parts = polygon_parts(cspace.free)
    if not parts:
        raise WorldError(source, "", f"no free space wide enough for a robot of radius {radius:g} m")
    tree = shapely.STRtree(parts)
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = cspace.inner_bounds
    separation = 2 * radius + margin if separation is None else separation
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
            elif part == pending_start[1] and math.dist(point, pending_start[0]) >= min_trip:
                chosen.append(point)
                tasks.append(RobotTask(id=id_format.format(len(tasks)), start=pending_start[0], goal=point))
                pending_start = None
                if len(tasks) == count:
                    return tasks
        stalled = stalled + 1 if len(chosen) == placed else 0
    raise WorldError(source, "robots", f"could place only {len(tasks)} of {count} random robots (radius {radius:g} m) "
                                       f"in the free space; ask for fewer robots or a smaller radius")


def synthetic_grid(size: int = 1024, *, seed: int = 0, blocked_fraction: float = 0.3) -> OccupancyGrid:
    """A reproducible size x size test grid of 1 m cells: smoothed random noise thresholded into blobs, walled in."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.random((size, size)).astype(np.float32), (0, 0), sigmaX=size / 128)
    occupied = noise > np.quantile(noise, 1 - blocked_fraction)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    name = f"<synthetic {size}x{size} seed {seed}>"
    return OccupancyGrid(occupied, np.zeros_like(occupied), 1.0, (0.0, 0.0), name, "image")
