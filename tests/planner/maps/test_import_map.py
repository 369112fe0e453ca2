"""Map import: exact polygons from drawn grids, outward simplification, holes and rooms, the three formats,
robots, CLI."""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from shapely.geometry import Point, Polygon, box

from planner import load_world
from planner.errors import WorldError
from planner.geometry import ConfigurationSpace, path_clearance
from planner.maps.__main__ import main
from planner.maps.convert import ImportSettings, convert_map, polygonize_grid, world_from_map
from planner.maps.polygonize import grid_polygons, simplify_outward, split_holes, vertex_count
from planner.maps.readers import cell_centre, read_grid, read_scenario
from planner.scenarios import random_tasks, synthetic_grid

ROOT = Path(__file__).resolve().parents[3]
MAPF = ROOT / "worlds" / "maps" / "mapf"  # vendored copy of ../shared/benchmarks/mapf (MIT, hog2)
WAREHOUSE = MAPF / "warehouse-10-20-10-2-1.map"
WAREHOUSE_SCEN = MAPF / "warehouse-10-20-10-2-1-random-1.scen"


# -- helpers: an independent brute-force reference (cell squares unioned by shapely) -----------------------------


def cell_union(blocked: np.ndarray):
    """The union of the blocked cells' unit squares, built cell by cell (cell units, row 0 at the top)."""
    return shapely.union_all([box(c, r, c + 1, r + 1) for r, c in zip(*np.nonzero(blocked))])


def grid_from(rows: list[str]) -> np.ndarray:
    return np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)


def write_map(path: Path, rows: list[str]) -> Path:
    text = f"type octile\nheight {len(rows)}\nwidth {len(rows[0])}\nmap\n" + "\n".join(rows) + "\n"
    path.write_text(text)
    return path


def write_scen(path: Path, map_name: str, size: tuple[int, int], agents: list[tuple[int, int, int, int]]) -> Path:
    lines = ["version 1"] + [f"0\t{map_name}\t{size[0]}\t{size[1]}\t{sx}\t{sy}\t{gx}\t{gy}\t1.0"
                             for sx, sy, gx, gy in agents]
    path.write_text("\n".join(lines) + "\n")
    return path


# -- exact polygons ------------------------------------------------------------------------------------------------


#: 10 x 8 cells: a 3 x 2 block, an L, a single cell, and two cells touching only at a corner.
DRAWN = [
    "..........",
    ".###......",
    ".###...#..",
    "..........",
    ".#....#...",
    ".###...#..",
    "..........",
    "........#.",
]


def test_drawn_grid_polygons_are_exactly_the_cells():
    blocked = grid_from(DRAWN)
    found = grid_polygons(blocked)
    # block, L, single, and the diagonal pair split into two polygons
    assert sorted(p.area for p in found.polygons) == [1.0, 1.0, 1.0, 1.0, 4.0, 6.0]
    assert found.outer == 5 and found.holes == 0  # OpenCV sees the diagonal pair as one 8-connected outline
    assert sorted(len(p.exterior.coords) - 1 for p in found.polygons) == [4, 4, 4, 4, 4, 6]
    union = shapely.union_all(found.polygons)
    assert union.symmetric_difference(cell_union(blocked)).area == 0.0
    block = next(p for p in found.polygons if p.area == 6.0)
    assert block.bounds == (1.0, 1.0, 4.0, 3.0)


def test_every_occupied_cell_covered_and_no_free_cell_centre_covered():
    blocked = grid_from(DRAWN)
    union = shapely.union_all(grid_polygons(blocked).polygons)
    rows, cols = blocked.shape
    cc, rr = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
    inside = shapely.contains_xy(union, cc.ravel(), rr.ravel()).reshape(rows, cols)
    assert (inside == blocked).all()


@settings(max_examples=150, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 9), st.integers(1, 9))), st.floats(0.0, 2.5))
def test_random_grids_convert_exactly_and_simplify_outward(blocked, tolerance):
    found = grid_polygons(blocked)
    assert all(p.is_valid for p in found.polygons)
    assert sum(p.area for p in found.polygons) == pytest.approx(float(blocked.sum()))  # disjoint...
    exact = shapely.union_all(found.polygons) if found.polygons else Polygon()
    assert exact.symmetric_difference(cell_union(blocked) if blocked.any() else Polygon()).area < 1e-9  # ...and exact
    for polygon in found.polygons:
        simple = simplify_outward(polygon, tolerance)
        assert simple.is_valid
        assert simple.buffer(1e-9).covers(polygon)                 # never shrinks: every cell still covered
        assert polygon.buffer(tolerance + 1e-9).covers(simple)     # grows by at most the tolerance
        assert vertex_count([simple]) <= vertex_count([polygon])
        pieces = split_holes(simple)
        assert all(p.is_valid and not p.interiors for p in pieces)
        assert shapely.union_all(pieces).symmetric_difference(simple).area < 1e-9
        assert sum(p.area for p in pieces) == pytest.approx(simple.area)  # pieces only share edges


def test_staircase_simplification_numbers():
    stairs = Polygon([(0, 0), (4, 0), (4, 1), (3, 1), (3, 2), (2, 2), (2, 3), (1, 3), (1, 4), (0, 4)])
    # the notches lie 1/sqrt(2) = 0.707 cells inside the chord through the convex corners
    assert simplify_outward(stairs, 0.70).equals(stairs)
    filled = simplify_outward(stairs, 0.71)
    assert filled.equals(Polygon([(0, 0), (4, 0), (4, 1), (1, 4), (0, 4)]))
    assert filled.area == pytest.approx(stairs.area + 3 * 0.5)
    # a rectangle has only convex corners: no tolerance changes it
    assert simplify_outward(box(0, 0, 10, 2), 5.0).equals(box(0, 0, 10, 2))


def test_simplified_map_covers_occupied_cells_and_no_free_cell_beyond_tolerance():
    grid = synthetic_grid(96, seed=3)
    exact = polygonize_grid(grid, tolerance=0.0)
    tol = 1.5  # [m], cells are 1 m
    simple = polygonize_grid(grid, tolerance=tol)
    assert simple.vertices_simplified < exact.vertices_simplified
    rows, cols = grid.shape
    cc, rr = np.meshgrid(np.arange(cols) + 0.5, rows - np.arange(rows) - 0.5)  # metres, y up
    union = shapely.union_all(simple.obstacles)
    covered = shapely.contains_xy(union, cc.ravel(), rr.ravel()).reshape(rows, cols)
    assert covered[grid.occupied].all()
    assert shapely.union_all(exact.obstacles).difference(union).area < 1e-9  # whole cells, not just centres
    # free cells that became obstacle lie within the tolerance of an occupied cell (brute force over cells)
    occupied_centres = np.column_stack([cc[grid.occupied], rr[grid.occupied]])
    for x, y in zip(cc[covered & ~grid.occupied], rr[covered & ~grid.occupied]):
        nearest = np.abs(occupied_centres - (x, y)).max(axis=1).min() - 0.5  # gap to the nearest occupied cell square
        assert nearest <= tol


# -- holes and rooms -----------------------------------------------------------------------------------------------


ROOMS = [
    "..............",
    ".############.",
    ".#....#.....#.",
    ".#.##.#.....#.",
    ".#.##.#.....#.",
    ".#....#.....#.",
    ".######.....#.",
    ".#..........#.",
    ".#####..#####.",
    "..............",
]


def test_holes_stay_free_and_islands_stay_blocked():
    blocked = grid_from(ROOMS)
    found = grid_polygons(blocked)
    # the walls (one region: the left room closed, the right one with a door at the bottom) and the island
    assert (found.outer, found.holes) == (2, 1)
    ring = max(found.polygons, key=lambda p: p.area)
    assert len(ring.interiors) == 1 and ring.interiors[0].bounds == (2.0, 2.0, 6.0, 6.0)
    pieces = split_holes(ring)  # cut at x = 4 through the closed room: left U, right part, bottom stub of row 8
    assert all(not p.interiors for p in pieces) and sorted(len(p.exterior.coords) - 1 for p in pieces) == [4, 12, 14]
    union = shapely.union_all(pieces + [p for p in found.polygons if p is not ring])
    assert union.symmetric_difference(cell_union(blocked)).area == 0.0
    # inside the closed room, outside the island: free; the island's cells: blocked
    assert not union.contains(Point(2.5, 2.5)) and union.contains(Point(3.5, 3.5))


def test_closed_room_is_unreachable_and_a_door_opens_it(tmp_path):
    closed = write_map(tmp_path / "closed.map", [r.replace("#", "T") for r in ROOMS])
    scen = write_scen(tmp_path / "closed.scen", "closed.map", (14, 10), [(2, 2, 0, 9)])  # from the left room out
    with pytest.raises(WorldError, match="cannot be reached"):
        convert_map(closed, ImportSettings(scen=str(scen), agents=1))
    # the big room has a 2-cell door at the bottom: its inside is reachable from outside
    scen = write_scen(tmp_path / "open.scen", "closed.map", (14, 10), [(9, 3, 0, 9)])
    world = convert_map(closed, ImportSettings(scen=str(scen), agents=1)).world
    assert world.robots[0].start == (9.5, 6.5) and world.robots[0].goal == (0.5, 0.5)


# -- MAPF format ---------------------------------------------------------------------------------------------------


def test_mapf_map_cells_and_y_axis(tmp_path):
    path = write_map(tmp_path / "tiny.map", ["T...", "..@.", "...."])
    grid = read_grid(path)
    assert grid.shape == (3, 4) and grid.resolution == 1.0 and grid.bounds == (0.0, 0.0, 4.0, 3.0)
    assert grid.occupied.tolist() == [[True, False, False, False], [False, False, True, False], [False] * 4]
    polys = polygonize_grid(grid)
    # row 0 is the top of the file and the top of the world: cell (0, 0) covers x 0..1, y 2..3
    assert sorted(p.bounds for p in polys.obstacles) == [(0.0, 2.0, 1.0, 3.0), (2.0, 1.0, 3.0, 2.0)]
    assert cell_centre(grid, 0, 0) == (0.5, 2.5)
    half = read_grid(path, resolution=0.5)
    assert polygonize_grid(half).obstacles[0].bounds in {(0.0, 1.0, 0.5, 1.5), (1.0, 0.5, 1.5, 1.0)}
    assert half.bounds == (0.0, 0.0, 2.0, 1.5)


def test_scen_cell_centres_use_the_same_axes(tmp_path):
    path = write_map(tmp_path / "tiny.map", ["T.....", "......", "......", "......"])
    scen = write_scen(tmp_path / "tiny.scen", "tiny.map", (6, 4), [(1, 0, 5, 3), (0, 3, 4, 0)])
    world = convert_map(path, ImportSettings(scen=str(scen), agents=2)).world
    assert [(r.id, r.start, r.goal) for r in world.robots] == [("a0", (1.5, 3.5), (5.5, 0.5)),
                                                               ("a1", (0.5, 0.5), (4.5, 3.5))]
    blocked_cell = world.obstacles[0].polygon
    assert blocked_cell.bounds == (0.0, 3.0, 1.0, 4.0)
    assert Point(world.robots[0].start).distance(blocked_cell) == pytest.approx(0.5)


def test_scen_errors(tmp_path):
    path = write_map(tmp_path / "tiny.map", ["T...", "....", "...."])
    grid = read_grid(path)
    other = write_scen(tmp_path / "a.scen", "maze-32-32-2.map", (4, 3), [(1, 0, 3, 2)])
    with pytest.raises(WorldError, match="the scenario is for map 'maze-32-32-2.map', not 'tiny.map'") as info:
        read_scenario(other, grid)
    assert info.value.source == str(other) and info.value.where == "line 2"
    size = write_scen(tmp_path / "b.scen", "tiny.map", (5, 3), [(1, 0, 3, 2)])
    with pytest.raises(WorldError, match="5 x 3 cells, the map is 4 x 3"):
        read_scenario(size, grid)
    on_wall = write_scen(tmp_path / "c.scen", "tiny.map", (4, 3), [(1, 0, 3, 2), (0, 0, 2, 2)])
    with pytest.raises(WorldError, match=r"line 3 start: cell \(0, 0\) is blocked"):
        read_scenario(on_wall, grid)
    assert len(read_scenario(on_wall, grid, agents=1)) == 1  # only the first line is read
    two = write_scen(tmp_path / "d.scen", "tiny.map", (4, 3), [(1, 0, 3, 2), (2, 0, 3, 1)])
    with pytest.raises(WorldError, match="asked for 5 agents but the scenario holds only 2"):
        read_scenario(two, grid, agents=5)


def test_real_warehouse_map_and_scenario():
    grid = read_grid(WAREHOUSE)
    assert grid.shape == (63, 161) and int(grid.occupied.sum()) == 4444
    polys = polygonize_grid(grid)
    # 200 shelves of 10 x 2 cells and the border ring (one hole: the whole floor), cut into two U pieces
    assert (polys.outer_contours, polys.hole_contours) == (201, 1)
    vertices = (polys.vertices_exact, polys.vertices_simplified, polys.vertices_world, len(polys.obstacles))
    assert vertices == (808, 808, 816, 202)
    shelves = [p for p in polys.obstacles if p.area == 20.0]
    assert len(shelves) == 200 and all(len(p.exterior.coords) == 5 for p in shelves)
    agents = read_scenario(WAREHOUSE_SCEN, grid, agents=20)
    assert (agents[0].start, agents[0].goal, agents[0].line) == ((143, 57), (10, 16), 2)
    assert cell_centre(grid, 143, 57) == (143.5, 5.5)


# -- ROS map_server format -----------------------------------------------------------------------------------------


def ros_image() -> np.ndarray:
    """6 x 8 pixels: white free, black occupied at row 0 col 0 and row 4 cols 5-6, grey (unknown) at row 2 col 3."""
    image = np.full((6, 8), 254, np.uint8)
    image[0, 0] = 0
    image[4, 5:7] = 0
    image[2, 3] = 128
    return image


def write_ros(tmp_path: Path, image: np.ndarray, *, negate: int = 0, origin=(-2.0, 3.0, 0.0), name="m.pgm",
              **extra) -> Path:
    cv2.imwrite(str(tmp_path / name), image)
    fields = {"image": name, "resolution": 0.5, "origin": list(origin), "negate": negate,
              "occupied_thresh": 0.65, "free_thresh": 0.196, **extra}
    path = tmp_path / "m.yaml"
    path.write_text("\n".join(f"{k}: {json.dumps(v)}" for k, v in fields.items()) + "\n")
    return path


def test_ros_origin_resolution_and_row_zero_at_the_top(tmp_path):
    grid = read_grid(write_ros(tmp_path, ros_image()))
    assert grid.kind == "ros" and grid.resolution == 0.5 and grid.origin == (-2.0, 3.0)
    assert grid.bounds == (-2.0, 3.0, 2.0, 6.0)
    assert np.argwhere(grid.occupied).tolist() == [[0, 0], [4, 5], [4, 6]]
    assert np.argwhere(grid.unknown).tolist() == [[2, 3]]
    polys = polygonize_grid(grid, tolerance=0.0)
    # pixel (row 0, col 0) is the top-left corner of the map: x -2..-1.5, y 5.5..6
    assert sorted(p.bounds for p in polys.obstacles) == [(-2.0, 5.5, -1.5, 6.0), (-0.5, 4.5, 0.0, 5.0),
                                                         (0.5, 3.5, 1.5, 4.0)]
    free = polygonize_grid(grid, tolerance=0.0, unknown_is_occupied=False)
    assert len(free.obstacles) == 2


def test_ros_negate_flips_the_meaning_of_grey(tmp_path):
    plain = read_grid(write_ros(tmp_path, ros_image()))
    negated = read_grid(write_ros(tmp_path, 254 - ros_image() + 0, negate=1))
    assert (negated.occupied == plain.occupied).all() and (negated.unknown == plain.unknown).all()
    inverted = read_grid(write_ros(tmp_path, ros_image(), negate=1))  # same pixels, negated: white is occupied
    assert int(inverted.occupied.sum()) == 6 * 8 - 4 and (inverted.unknown == plain.unknown).all()


def test_ros_thresholds_and_png(tmp_path):
    image = np.array([[0, 89, 90, 205, 206, 255]], np.uint8)  # p = 1, 0.651, 0.647, 0.19608, 0.19216, 0
    grid = read_grid(write_ros(tmp_path, image, name="t.png"))
    assert grid.occupied.tolist() == [[True, True, False, False, False, False]]
    assert grid.unknown.tolist() == [[False, False, True, True, False, False]]


def test_ros_errors_name_the_file_and_problem(tmp_path):
    path = write_ros(tmp_path, ros_image())
    (tmp_path / "m.pgm").unlink()
    with pytest.raises(WorldError, match=r"image: image file '.*m\.pgm' not found") as info:
        read_grid(path)
    assert info.value.source == str(path)
    with pytest.raises(WorldError, match=r"origin\[2\]: yaw 0.5 rad is not supported"):
        read_grid(write_ros(tmp_path, ros_image(), origin=(0, 0, 0.5)))
    path.write_text("image: m.pgm\nresolution: 0.05\n")
    with pytest.raises(WorldError, match="origin: missing"):
        read_grid(path)
    with pytest.raises(WorldError, match="a ROS map sets its own resolution"):
        read_grid(write_ros(tmp_path, ros_image()), resolution=0.1)


def test_map_numbers_are_checked_like_world_numbers(tmp_path):
    """Every number a map file holds gets planner.validation's message, naming the file and the field."""
    cases = [
        ({"resolution": 0}, "resolution: must be > 0, got 0"),
        ({"resolution": "fine"}, 'resolution: must be a finite number, got "fine"'),
        ({"origin": (0, True)}, "origin[1]: must be a finite number, got true"),
        ({"occupied_thresh": 1.5}, "occupied_thresh: must be from 0 to 1, got 1.5"),
        ({"free_thresh": 0.7}, "free_thresh: must be <= occupied_thresh (0.65), got 0.7"),
    ]
    for fields, problem in cases:
        path = write_ros(tmp_path, ros_image(), **fields)
        with pytest.raises(WorldError) as info:
            read_grid(path)
        assert str(info.value) == f"{path}: {problem}"
    bad = tmp_path / "bad.map"
    for header, problem in (("height 2.5", 'header height: must be an integer >= 1, got "2.5"'),
                            ("height 0", "header height: must be an integer >= 1, got 0")):
        bad.write_text(f"type octile\n{header}\nwidth 3\nmap\n...\n...\n")
        with pytest.raises(WorldError) as info:
            read_grid(bad)
        assert str(info.value) == f"{bad}: {problem}"
    with pytest.raises(WorldError) as info:
        read_grid(write_map(tmp_path / "m.map", ["...."]), resolution=-1)
    assert str(info.value) == f"{tmp_path / 'm.map'}: resolution: must be > 0, got -1"
    grid = read_grid(tmp_path / "m.map")
    scen = tmp_path / "m.scen"
    scen.write_text("version 1\n0\tm.map\t4\t1\t0\tx\t3\t0\t3.0\n")
    with pytest.raises(WorldError) as info:
        read_scenario(scen, grid)
    assert str(info.value) == f'{scen}: line 2 start y: must be an integer, got "x"'


def test_ros_map_becomes_a_world_with_unknown_space_blocked(tmp_path):
    image = np.full((40, 60), 205, np.uint8)      # unknown everywhere...
    image[5:35, 5:55] = 254                       # ...but a 25 m x 15 m explored room
    image[15:25, 20:22] = 0                       # with a wall stub
    path = write_ros(tmp_path, image)
    conversion = convert_map(path, ImportSettings(robots=3, seed=1, radius=0.3))
    world = conversion.world
    cs = ConfigurationSpace.build(world.bounds, world.obstacle_polygons(), world.robot.radius)
    room = box(-2 + 5 * 0.5, 3 + 5 * 0.5, -2 + 55 * 0.5, 3 + 35 * 0.5)
    for r in world.robots:
        assert room.contains(Point(r.start)) and room.contains(Point(r.goal)) and cs.connected(r.start, r.goal)
    assert conversion.polygons.tolerance == 0.5  # one cell by default for ROS maps
    assert conversion.polygons.hole_contours == 1


# -- plain images --------------------------------------------------------------------------------------------------


def test_plain_image_dark_pixels_are_obstacles(tmp_path):
    image = np.full((20, 30), 255, np.uint8)
    cv2.rectangle(image, (10, 4), (19, 7), 0, thickness=-1)   # columns 10..19, rows 4..7
    image[15, 3] = 127                                          # just dark enough
    image[15, 5] = 128                                          # just light enough
    path = tmp_path / "plan.png"
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
    polys = polygonize_grid(read_grid(path, resolution=0.1))
    bounds = sorted(tuple(round(v, 9) for v in p.bounds) for p in polys.obstacles)
    assert bounds == [(0.3, 0.4, 0.4, 0.5), (1.0, 1.2, 2.0, 1.6)]
    assert polys.vertices_world == 8


# -- random robots -------------------------------------------------------------------------------------------------


def test_random_robots_are_reachable_apart_and_seeded():
    # two rooms joined by nothing: every robot's start and goal must share a room
    bounds = (0.0, 0.0, 20.0, 10.0)
    walls = [box(9.5, 0, 10.5, 10)]
    tasks = random_tasks("t", bounds, walls, count=8, radius=0.3, seed=5, margin=0.05)
    assert tasks == random_tasks("t", bounds, walls, count=8, radius=0.3, seed=5, margin=0.05)
    assert tasks != random_tasks("t", bounds, walls, count=8, radius=0.3, seed=6, margin=0.05)
    cs = ConfigurationSpace.build(bounds, walls, 0.35)
    points = [p for t in tasks for p in (t.start, t.goal)]
    for t in tasks:
        assert cs.point_free(t.start) and cs.point_free(t.goal) and cs.connected(t.start, t.goal)
        assert (t.start[0] < 10) == (t.goal[0] < 10)
    gaps = [np.hypot(a[0] - b[0], a[1] - b[1]) for i, a in enumerate(points) for b in points[i + 1:]]
    assert min(gaps) >= 0.65
    with pytest.raises(WorldError, match="could place only"):
        random_tasks("t", (0, 0, 3, 3), [], count=20, radius=0.3, seed=0)  # 40 bodies in 2.3 m x 2.3 m


def test_default_conversion_through_load_world(tmp_path):
    path = write_map(tmp_path / "hall.map", ["..........", "...TT.....", "...TT...T.", ".........."])
    world = load_world(path)  # world.py dispatches map files here: 4 random robots, seed 0
    assert len(world.robots) == 4 and world.source == str(path) and world.name == "map-hall"
    assert world == world_from_map(path)


# -- errors --------------------------------------------------------------------------------------------------------


def test_bad_maps_raise_world_errors(tmp_path):
    with pytest.raises(WorldError, match="file not found"):
        load_world(tmp_path / "missing.map")
    with pytest.raises(WorldError, match="unknown map format '.gif'"):
        read_grid(tmp_path / "x.gif")
    full = write_map(tmp_path / "full.map", ["TTT", "T@T"])
    with pytest.raises(WorldError, match="no free space: all 6 cells are blocked"):
        load_world(full)
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n")
    with pytest.raises(WorldError, match="line 6: unknown terrain character 'x'"):
        load_world(bad)
    bad.write_text("type octile\nheight 3\nwidth 3\nmap\n...\n...\n")
    with pytest.raises(WorldError, match="the header says height 3 but 2 rows follow"):
        load_world(bad)
    with pytest.raises(WorldError, match="missing.png: file not found"):
        load_world(tmp_path / "missing.png")
    (tmp_path / "noise.png").write_bytes(b"not a png")
    with pytest.raises(WorldError, match="is not an image OpenCV can read"):
        load_world(tmp_path / "noise.png")
    tight = write_map(tmp_path / "tight.map", ["....", "...."])
    scen = write_scen(tmp_path / "t.scen", "tight.map", (4, 2), [(0, 0, 3, 1)])
    with pytest.raises(WorldError, match="radius 0.6 m does not fit in a 1 m cell"):
        convert_map(tight, ImportSettings(scen=str(scen), agents=1, radius=0.6))


def run_cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "planner.maps", *args], cwd=cwd, capture_output=True, text=True)


def test_cli_bad_input_exits_2_with_one_message_and_writes_nothing(tmp_path):
    out = tmp_path / "w.json"
    proc = run_cli(str(tmp_path / "none.map"), "-o", str(out))
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip() == f"error: {tmp_path / 'none.map'}: file not found"
    write_map(tmp_path / "m.map", ["....", "...."])
    write_scen(tmp_path / "m.scen", "other.map", (4, 2), [(0, 0, 3, 1)])
    proc = run_cli(str(tmp_path / "m.map"), "--scen", str(tmp_path / "m.scen"), "--agents", "1", "-o", str(out))
    assert proc.returncode == 2 and "the scenario is for map 'other.map', not 'm.map'" in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    proc = run_cli(str(tmp_path / "m.map"), "--scen", str(tmp_path / "m.scen"), "-o", str(out))
    assert proc.returncode == 2 and "--scen needs --agents N" in proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".w.json*"))


def test_cli_bad_option_names_the_map_and_the_option(tmp_path):
    out = tmp_path / "w.json"
    write_map(tmp_path / "m.map", ["....", "...."])
    for option, problem in ((["--radius", "-1"], "--radius: must be > 0, got -1.0"),
                            (["--seed", "-1"], "--seed: must be an integer >= 0, got -1")):
        proc = run_cli(str(tmp_path / "m.map"), *option, "-o", str(out))
        assert (proc.returncode, proc.stdout, proc.stderr) == (2, "", f"error: {tmp_path / 'm.map'}: {problem}\n")
    assert not out.exists()


def test_cli_writes_the_world_and_reports_the_figures(tmp_path):
    path = write_map(tmp_path / "hall.map", ["..........", "...TT.....", "...TT...T.", ".........."])
    out = tmp_path / "worlds" / "hall.json"
    assert main([str(path), "--robots", "2", "--seed", "4", "-o", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["name"] == "hall" and len(data["robots"]) == 2 and len(data["obstacles"]) == 2
    assert ("vertices 8 exact, 8 after outward simplification (tolerance 0 m), 8 in 2 hole-free obstacles"
            in data["description"])
    assert data["description"].endswith(f"Made by: python -m planner.maps {path} --robots 2 --seed 4 -o {out}")
    assert load_world(out).robots == world_from_map(path, ImportSettings(robots=2, seed=4, name="hall")).robots


# -- shipped worlds, planning, simulation --------------------------------------------------------------------------


SHIPPED = {"mapf-warehouse-10": 10, "mapf-warehouse-20": 20}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_warehouse_worlds_are_reproduced_by_their_command(name, tmp_path, monkeypatch):
    shipped = json.loads((ROOT / "worlds" / f"{name}.json").read_text())
    command = shipped["description"].split("Made by: ")[1]
    args = shlex.split(command)[3:]
    assert args[-2:] == ["-o", f"worlds/{name}.json"]
    monkeypatch.chdir(ROOT)
    assert main(args[:-1] + [str(tmp_path / f"{name}.json")]) == 0
    again = json.loads((tmp_path / f"{name}.json").read_text())
    del again["description"], shipped["description"]  # it records the command, whose -o differs here
    assert again == shipped
    world = load_world(ROOT / "worlds" / f"{name}.json")
    assert len(world.robots) == SHIPPED[name] and world.robot.radius == 0.3 and world.planner.safety_distance == 0.1


def clear_of_cells(path, blocked: np.ndarray) -> float:
    """Independent check: the path's distance [m] to the nearest blocked cell square of a 1 m grid (y up)."""
    key = blocked.tobytes() + bytes(blocked.shape)
    if key not in _CELLS:
        rows = blocked.shape[0]
        _CELLS[key] = shapely.STRtree([box(c, rows - r - 1, c + 1, rows - r) for r, c in zip(*np.nonzero(blocked))])
    tree = _CELLS[key]
    line = shapely.linestrings(path)
    return float(min(line.distance(tree.geometries[k]) for k in tree.query(line, predicate="dwithin", distance=1.0))) \
        if len(tree.query(line, predicate="dwithin", distance=1.0)) else math.inf


_CELLS: dict[bytes, shapely.STRtree] = {}


@pytest.mark.parametrize("algorithm", ["vg", "ca", "oca"])
def test_converted_warehouse_plans_clear_of_every_blocked_cell(algorithm):
    from planner.paths import make_planner

    world = load_world(ROOT / "worlds" / "mapf-warehouse-10.json")
    grid = read_grid(WAREHOUSE)
    results = make_planner(world, algorithm).plan_all()
    assert [r.robot_id for r in results] == [r.id for r in world.robots]
    for task, result in zip(world.robots, results):
        assert result.path[0] == task.start and result.path[-1] == task.goal
        assert clear_of_cells(result.path, grid.occupied) >= world.robot.radius - 1e-6
        assert path_clearance(result.path, world.obstacle_polygons()) >= world.robot.radius - 1e-6


@pytest.mark.parametrize("algorithm", ["vg", "ca", "oca"])
def test_converted_rooms_map_plans_through_the_door(algorithm, tmp_path):
    from planner.paths import make_planner

    path = write_map(tmp_path / "rooms.map", [r.replace("#", "T") for r in ROOMS])
    scen = write_scen(tmp_path / "rooms.scen", "rooms.map", (14, 10), [(9, 3, 0, 9), (13, 0, 10, 2)])
    world = convert_map(path, ImportSettings(scen=str(scen), agents=2)).world
    for result in make_planner(world, algorithm).plan_all():
        assert clear_of_cells(result.path, grid_from(ROOMS)) >= 0.3 - 1e-6
    # the first robot leaves the big room through its door (rows 8, columns 6-7: y 1..2, x 6..8)
    first = make_planner(world, "vg").plan_all()[0]
    crossing = shapely.linestrings(first.path).intersection(shapely.LineString([(0, 1.5), (14, 1.5)]))
    assert 6.3 - 1e-6 <= crossing.x <= 7.7 + 1e-6


def simulate(name: str, out: Path) -> tuple[int, dict]:
    from sim import run
    code = run.main([str(ROOT / "worlds" / f"{name}.json"), "--no-video", "--out", str(out)])
    return code, json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["mapf-warehouse-10"])
def test_shipped_warehouse_worlds_simulate_without_contacts(name, tmp_path):
    """The command line end to end on an imported world (exit code and metrics file). The smaller one only: the
    physics of every shipped world, both imported ones included, is judged by tests/sim/test_simulation.py
    (under adg and open execution), so the 20-robot one is not simulated a second time here."""
    code, metrics = simulate(name, tmp_path)
    assert metrics["contacts"]["robot_obstacle"] == 0 and metrics["contacts"]["robot_robot"] == 0
    assert len(metrics["robots"]) == SHIPPED[name]
    assert [r["id"] for r in metrics["robots"] if not r["reached"]] == []
    assert min(r["min_clearance_m"] for r in metrics["robots"]) > 0.0  # to obstacles and other robots
    assert code == 0
