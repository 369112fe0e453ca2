"""Planner properties: VG equals an independent brute-force shortest path; CA/OCA are never shorter and never collide.

The reference here shares nothing with planner.paths.visibility but the grown polygons (planner.geometry.grow):
its own merge (shapely.union_all), its own free region, ALL vertices of that region as nodes (convex,
concave and collinear ones alike), an O(n^2) pair x O(n) obstacle visibility test with shapely's DE-9IM
relate, and its own heap Dijkstra. Clearance is always measured against the ORIGINAL polygons.
"""

from __future__ import annotations

import functools
import glob
import heapq
import math
import os
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import shapely.affinity
from shapely.geometry import LineString, Point, Polygon, box

from planner import load_world
from planner.errors import NoPathError, WorldError
from planner.forked import MIN_ITEMS_PER_JOB, map_forked
from planner.geometry import ConfigurationSpace, grow, parts
from planner.paths import make_planner, visibility
from planner.paths.ca import Baseline, nearest_free_on_ray, waypoints_around
from planner.paths.vg import VGPlanner
from planner.world import World, world_from_dict

ROOT = Path(__file__).resolve().parents[3]
WORLD_FILES = sorted(glob.glob(str(ROOT / "worlds" / "*.json")))
assert len(WORLD_FILES) >= 10, "the shipped worlds were not found: tests over them would silently vanish"
HARD_WORLDS = ["u_trap", "corridor", "offset_block", "cluttered", "degenerate", "far_origin"]
ALGORITHMS = ["vg", "ca", "oca"]
#: Distance slack [m] for clearance checks (the planners' own geometric tolerance is 1e-6 m).
TOL = 1e-6

sys.path.insert(0, str(ROOT / "worlds"))
try:
    from generate import DEGENERATE_LENGTHS  # the hand-computed lengths, documented next to the world
finally:
    sys.path.pop(0)


# ----------------------------------------------------------------------------------------------------------------
# The independent reference


def _parts(geometry) -> list[Polygon]:
    if geometry.is_empty:
        return []
    if geometry.geom_type == "Polygon":
        return [geometry]
    return [g for g in geometry.geoms if g.geom_type == "Polygon" and not g.is_empty]


def brute_force_shortest(bounds, polygons, clearance, start, goal) -> float | None:
    """Shortest start -> goal length [m] over the full visibility graph of all free-region vertices, or None.

    A segment is visible when, for every merged grown obstacle, shapely.relate says its interior does not
    meet the obstacle's interior; where relate says it does, the hit counts only if the segment reaches
    deeper than TOL inside (float noise of a segment along a grown side is not a crossing).
    """
    grown = grow(polygons, clearance)
    obstacles = _parts(shapely.union_all(grown)) if grown else []
    x0, y0, x1, y1 = bounds
    inner = box(x0 + clearance, y0 + clearance, x1 - clearance, y1 - clearance)
    free = inner.difference(shapely.union_all(obstacles)) if obstacles else inner
    nodes = [tuple(map(float, start)), tuple(map(float, goal))]
    seen = set(nodes)
    for part in _parts(free):
        for ring in [part.exterior, *part.interiors]:
            for v in ring.coords[:-1]:
                v = (float(v[0]), float(v[1]))
                if v not in seen:
                    seen.add(v)
                    nodes.append(v)
    n = len(nodes)
    pts = np.asarray(nodes)
    i, j = np.triu_indices(n, k=1)
    visible = np.ones(len(i), dtype=bool)
    if obstacles:
        lines = shapely.linestrings(np.stack([pts[i], pts[j]], axis=1))
        obs = np.asarray(obstacles, dtype=object)
        matrices = shapely.relate(lines[:, None], obs[None, :])            # (pairs, obstacles) DE-9IM
        interior_hit = np.vectorize(lambda m: m[0] != "F")(matrices)
        shrunk = np.asarray([shapely.union_all(_parts(o.buffer(-TOL, join_style="mitre"))) for o in obstacles],
                            dtype=object)
        rows, cols = np.nonzero(interior_hit)
        deep = shapely.intersects(lines[rows], shrunk[cols])
        visible[np.unique(rows[deep])] = False
    weight = np.full((n, n), np.inf)
    d = np.linalg.norm(pts[i] - pts[j], axis=1)
    weight[i[visible], j[visible]] = d[visible]
    weight[j[visible], i[visible]] = d[visible]
    # Dijkstra with a binary heap, node 0 = start, node 1 = goal
    dist = np.full(n, np.inf)
    dist[0] = 0.0
    heap = [(0.0, 0)]
    done = np.zeros(n, dtype=bool)
    while heap:
        du, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        if u == 1:
            return float(du)
        for v in np.nonzero(np.isfinite(weight[u]) & ~done)[0]:
            nd = du + weight[u, v]
            if nd < dist[v]:
                dist[v] = nd
                heapq.heappush(heap, (nd, int(v)))
    return None


def test_reference_on_a_hand_checked_world():
    # a 2 m box, grown by 0.5 m to [3.5, 6.5]^2; start and goal level with its centre: over the top corners
    length = brute_force_shortest((0, 0, 10, 10), [box(4, 4, 6, 6)], 0.5, (1.0, 5.0), (9.0, 5.0))
    assert length == pytest.approx(2 * math.hypot(2.5, 1.5) + 3.0, abs=1e-12)
    # a wall from floor to ceiling: no path at all
    assert brute_force_shortest((0, 0, 10, 10), [box(4, 0, 5, 10)], 0.3, (1.0, 5.0), (9.0, 5.0)) is None
    # the straight line runs along the grown side: visible (touching is allowed)
    assert brute_force_shortest((0, 0, 10, 10), [box(4, 4, 6, 6)], 0.5, (3.5, 1.0), (3.5, 9.0)) == pytest.approx(8.0)


def test_reference_does_not_slip_between_a_shared_edge():
    # two boxes sharing the edge x = 6, no growth: the line x = 6 runs between them, through the union
    polys = [box(4, 2, 6, 4), box(6, 2, 8, 4)]
    length = brute_force_shortest((0, 0, 12, 8), polys, 0.0, (6.0, 1.0), (6.0, 5.0))
    assert length == pytest.approx(2 * math.hypot(2.0, 1.0) + 2.0, abs=1e-12)


# ----------------------------------------------------------------------------------------------------------------
# Seeded random worlds


def random_polygon(rng: np.random.Generator, cx: float, cy: float, size: float) -> Polygon:
    """A convex hull of random points, or a star-shaped concave polygon, about size [m] across."""
    if rng.random() < 0.5:
        ang = rng.uniform(0, 2 * math.pi, int(rng.integers(4, 8)))
        rad = rng.uniform(0.25, 0.5, len(ang)) * size
        return Polygon(np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], axis=1)).convex_hull
    n = int(rng.integers(3, 6)) * 2
    ang = np.sort(rng.uniform(0, 2 * math.pi, n))
    rad = np.where(np.arange(n) % 2 == 0, 0.5, rng.uniform(0.15, 0.3, n)) * size
    return Polygon(np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], axis=1))


def random_world(seed: int, *, shift: float = 0.0) -> World:
    """4-9 random polygons (may overlap or reach the walls, so grown ones merge), radius 0.2-0.45 m.

    Robot a crosses from the west strip to the east strip, robot b from the south strip to the north, so
    most straight lines are blocked and the paths bend around several obstacles.
    """
    rng = np.random.default_rng(seed)
    radius = float(rng.choice([0.2, 0.3, 0.45]))
    w, h = 12.0, 9.0
    for attempt in range(2000):
        if attempt % 100 == 0:  # new obstacles every 100 attempts (these may have cut the room in two)
            polys: list[Polygon] = []
            count = int(rng.integers(4, 10))
            while len(polys) < count:
                cx, cy = rng.uniform((1.0, 1.0), (w - 1.0, h - 1.0))
                p = random_polygon(rng, float(cx), float(cy), float(rng.uniform(1.0, 3.5)))
                p = Polygon(np.round(np.asarray(p.exterior.coords)[:-1], 3))
                if p.is_valid and p.area > 0.05 and box(0, 0, w, h).contains(p):
                    polys.append(p)
            obstacles = [{"id": f"P{k}", "polygon": [[x + shift, y] for x, y in p.exterior.coords[:-1]]}
                         for k, p in enumerate(polys)]
        a0, a1 = (0.6, rng.uniform(0.6, h - 0.6)), (w - 0.6, rng.uniform(0.6, h - 0.6))
        b0, b1 = (rng.uniform(0.6, w - 0.6), 0.6), (rng.uniform(0.6, w - 0.6), h - 0.6)
        data = {
            "name": f"random{seed}", "bounds": [shift, 0.0, w + shift, h], "obstacles": obstacles,
            "robots": [{"id": "a", "start": [a0[0] + shift, a0[1]], "goal": [a1[0] + shift, a1[1]]},
                       {"id": "b", "start": [b0[0] + shift, b0[1]], "goal": [b1[0] + shift, b1[1]]}],
            "robot": {"radius": radius, "track_width": radius},
            "planner": {"delta": 0.1, "safety_distance": 0.15, "adaptive_safety_distance": True},
        }
        try:
            return world_from_dict(data, source=f"random{seed}")
        except WorldError:
            continue
    raise AssertionError(f"seed {seed}: no valid robots found")


RANDOM_SEEDS = list(range(30))
FAR_SEEDS = [100, 101, 102, 103, 104]


@functools.cache
def random_case(seed: int) -> World:
    return random_world(seed, shift=20000.0 if seed in FAR_SEEDS else 0.0)


@functools.cache
def planner_for(key: str, algorithm: str):
    """Planners are built once per (world, algorithm) for the whole module: the build is per world."""
    world = random_case(int(key[1:])) if key.startswith("#") else load_world(key)
    return make_planner(world, algorithm)


@functools.cache
def vg_at(key: str, clearance: float) -> VGPlanner:
    """VG with obstacles grown by clearance [m] (OCA's optimum at radius + D_s), built once per key."""
    world = random_case(int(key[1:])) if key.startswith("#") else load_world(key)
    return VGPlanner(world, clearance=clearance)


@functools.cache
def plan_of(key: str, algorithm: str, robot_id: str):
    planner = planner_for(key, algorithm)
    task = next(r for r in planner.world.robots if r.id == robot_id)
    return planner.plan(task.id, task.start, task.goal)


@pytest.mark.parametrize("seed", RANDOM_SEEDS + FAR_SEEDS)
def test_vg_length_equals_brute_force(seed):
    world = random_case(seed)
    vg = planner_for(f"#{seed}", "vg")
    for task in world.robots:
        expected = brute_force_shortest(world.bounds, world.obstacle_polygons(), world.robot.radius, task.start,
                                        task.goal)
        assert expected is not None  # the world validated reachability
        got = vg.plan(task.id, task.start, task.goal)
        assert got.length == pytest.approx(expected, rel=1e-9, abs=1e-9), f"seed {seed} robot {task.id}"
        assert got.path[0] == task.start and got.path[-1] == task.goal


@pytest.mark.parametrize("seed", RANDOM_SEEDS[:10])
def test_vg_at_a_larger_clearance_equals_brute_force(seed):
    world = random_case(seed)
    clearance = world.robot.radius + world.planner.safety_distance
    vg = VGPlanner(world, clearance=clearance)
    for task in world.robots:
        expected = brute_force_shortest(world.bounds, world.obstacle_polygons(), clearance, task.start, task.goal)
        if expected is None or not vg.cspace.point_free(task.start) or not vg.cspace.point_free(task.goal):
            with pytest.raises(NoPathError):
                vg.plan(task.id, task.start, task.goal)
            continue
        assert vg.plan(task.id, task.start, task.goal).length == pytest.approx(expected, rel=1e-9, abs=1e-9)


# ----------------------------------------------------------------------------------------------------------------
# Properties every planner keeps, on every shipped world and on random worlds


def check_path(world: World, result) -> None:
    """Starts at start, ends at goal, length is the polyline's, clearance from ORIGINAL polygons and walls."""
    task = next(r for r in world.robots if r.id == result.robot_id)
    path = np.asarray(result.path, dtype=float)
    assert tuple(path[0]) == pytest.approx(task.start, abs=1e-9)
    assert tuple(path[-1]) == pytest.approx(task.goal, abs=1e-9)
    assert result.length == pytest.approx(float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()), rel=1e-9)
    radius = world.robot.radius
    required = radius
    if result.algorithm == "oca":
        required = radius + result.safety_distance_m
        ends_room = min((Point(end).distance(p) for end in (task.start, task.goal) for p in world.obstacle_polygons()),
                        default=math.inf)
        if ends_room < required:
            required = radius  # the start or goal itself is closer than radius + D_s: only the radius can hold
        assert result.clearance_m >= radius - TOL
    line = LineString(path) if len(path) > 1 else Point(path[0])
    for obstacle in world.obstacles:
        gap = line.distance(obstacle.polygon)
        who = f"{result.algorithm} {result.robot_id}"
        assert gap >= required - TOL, f"{who}: {gap:.6f} m from '{obstacle.id}' < {required:.6f} m"
        assert gap >= result.clearance_m - TOL, f"{who}: reported clearance {result.clearance_m} not kept"
    xmin, ymin, xmax, ymax = world.bounds
    wall = min((path[:, 0] - xmin).min(), (xmax - path[:, 0]).min(),
               (path[:, 1] - ymin).min(), (ymax - path[:, 1]).min())
    assert wall >= radius - TOL, f"{result.algorithm} {result.robot_id}: {wall:.6f} m from the wall"


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("path", WORLD_FILES, ids=lambda p: Path(p).stem)
def test_shipped_world_paths_keep_clearance_and_bounds(path, algorithm):
    world = load_world(path)
    for task in world.robots:
        check_path(world, plan_of(path, algorithm, task.id))


@pytest.mark.parametrize("algorithm", ["ca", "oca"])
@pytest.mark.parametrize("seed", RANDOM_SEEDS + FAR_SEEDS)
def test_random_world_paths_keep_clearance_and_are_never_shorter_than_vg(seed, algorithm):
    world = random_case(seed)
    for task in world.robots:
        result = plan_of(f"#{seed}", algorithm, task.id)
        check_path(world, result)
        optimum = plan_of(f"#{seed}", "vg", task.id).length
        assert result.length >= optimum - 1e-9 * max(1.0, optimum)


@pytest.mark.parametrize("algorithm", ["ca", "oca"])
@pytest.mark.parametrize("path", WORLD_FILES, ids=lambda p: Path(p).stem)
def test_vg_never_longer_than_ca_or_oca_on_the_same_grown_obstacles(path, algorithm):
    world = load_world(path)
    for task in world.robots:
        result = plan_of(path, algorithm, task.id)
        optimum = plan_of(path, "vg", task.id).length
        assert optimum <= result.length + 1e-9 * max(1.0, optimum), (
            f"{task.id}: VG {optimum} > {algorithm} {result.length}")
        if algorithm == "oca" and result.clearance_m >= world.robot.radius + result.safety_distance_m - TOL:
            # OCA's obstacles are grown by radius + D_s: VG at that clearance is its optimum
            at_clearance = vg_at(path, world.robot.radius + result.safety_distance_m)
            best = at_clearance.plan(task.id, task.start, task.goal).length
            assert best <= result.length + 1e-9 * max(1.0, best)


# ----------------------------------------------------------------------------------------------------------------
# CA and OCA on the worlds made hard for them


@pytest.mark.parametrize("algorithm", ["ca", "oca"])
@pytest.mark.parametrize("name", HARD_WORLDS)
def test_hard_world_path_wherever_vg_finds_one(name, algorithm):
    path = str(ROOT / "worlds" / f"{name}.json")
    world = load_world(path)
    vg_free = planner_for(path, "vg").cspace
    for task in world.robots:
        plan_of(path, "vg", task.id)  # VG finds one (the world validated reachability)
        result = plan_of(path, algorithm, task.id)
        assert result.algorithm == algorithm and len(result.path) >= 2
        assert vg_free.path_free(result.path), f"{algorithm} {task.id} passes through a grown obstacle"
        if result.fell_back:
            assert result.note, "a fallback must say why"


@pytest.mark.parametrize("algorithm", ["ca", "oca"])
def test_paper_world_ca_considers_a_subset_without_falling_back(algorithm):
    path = str(ROOT / "worlds" / "paper.json")
    considered = {}
    for task in load_world(path).robots:
        result = plan_of(path, algorithm, task.id)
        assert not result.fell_back, result.note
        considered[task.id] = result.obstacles_considered
        assert plan_of(path, "vg", task.id).obstacles_considered == 6
    # each baseline crosses: R1 O1, O3, O4; R2 O3; R3 O2, O3, O5 (see worlds/generate.py): CA must consider
    # at least those, and (the paper's point) fewer than VG's six
    crossed = {"R1": 3, "R2": 1, "R3": 3}
    assert all(crossed[r] <= k < 6 for r, k in considered.items()), considered


def test_u_trap_ca_leaves_the_pocket_around_an_arm():
    path = str(ROOT / "worlds" / "u_trap.json")
    result = plan_of(path, "ca", "into_mouth")
    # the U spans x 5..9, y 3..7: the path must pass beyond an arm (y < 3 - r or y > 7 + r) to get past x = 9
    ys = [y for x, y in result.path if 4.7 <= x <= 9.3]
    assert any(y <= 2.7 + TOL or y >= 7.3 - TOL for y in ys)


def test_corridor_oca_lowers_the_safety_distance_only_for_the_narrow_robot():
    path = str(ROOT / "worlds" / "corridor.json")
    wide, narrow = plan_of(path, "oca", "south_wide"), plan_of(path, "oca", "north_narrow")
    assert wide.safety_distance_m == pytest.approx(0.2) and wide.clearance_m >= 0.5 - TOL
    # the north corridor is 0.8 m wide: at most (0.8 / 2 - 0.3) = 0.1 m of D_s fits
    assert 0.09 <= narrow.safety_distance_m <= 0.1 + 1e-9
    assert narrow.clearance_m == pytest.approx(0.3 + narrow.safety_distance_m, abs=1e-6)
    assert "D_s" in narrow.note


def test_corridor_oca_without_adaptation_says_it_cannot_keep_the_safety_distance():
    world = load_world(ROOT / "worlds" / "corridor.json").with_planner(adaptive_safety_distance=False)
    oca = make_planner(world, "oca")
    task = world.robots[1]
    with pytest.raises(NoPathError) as info:
        oca.plan(task.id, task.start, task.goal)
    assert info.value.robot_id == "north_narrow"
    assert "D_s = 0.2 m" in str(info.value)
    assert oca.plan(world.robots[0].id, world.robots[0].start, world.robots[0].goal).safety_distance_m == 0.2


# ----------------------------------------------------------------------------------------------------------------
# Degenerate geometry, with exact expected lengths


@pytest.mark.parametrize("name,tol", [("degenerate", 1e-9), ("far_origin", 1e-6)])
def test_degenerate_vg_lengths_are_exact(name, tol):
    path = str(ROOT / "worlds" / f"{name}.json")
    for task in load_world(path).robots:
        assert plan_of(path, "vg", task.id).length == pytest.approx(DEGENERATE_LENGTHS[task.id], abs=tol), task.id


def test_far_origin_paths_are_the_degenerate_paths_shifted():
    near, far = str(ROOT / "worlds" / "degenerate.json"), str(ROOT / "worlds" / "far_origin.json")
    for task in load_world(near).robots:
        if task.id in ("r_shared", "r_collinear", "r_merged"):
            continue  # symmetric: going left or right is equally short, either is right
        a = np.asarray(plan_of(near, "vg", task.id).path)
        b = np.asarray(plan_of(far, "vg", task.id).path) - (20000.0, 0.0)
        assert a.shape == b.shape and np.abs(a - b).max() <= 1e-6, task.id


def test_start_on_grown_boundary_runs_along_the_side():
    result = plan_of(str(ROOT / "worlds" / "degenerate.json"), "vg", "r_along")
    assert result.path == ((9.7, 5.5), (9.7, 9.0)) and result.length == pytest.approx(3.5, abs=1e-12)


def test_shared_edge_no_path_slips_between_at_any_clearance():
    world = load_world(ROOT / "worlds" / "degenerate.json")
    for clearance in (0.0, 0.3):
        cs = ConfigurationSpace.build(world.bounds, world.obstacle_polygons()[:2], clearance)
        assert len(cs.obstacles) == 1, "A and B2 share an edge: one obstacle"
        assert not cs.segment_free((6.0, 1.0), (6.0, 5.0))
    bare = VGPlanner(world, clearance=0.0)
    # with no growth the union of A and B2 is [4, 8] x [2, 4]: around a corner pair
    assert bare.plan("r_shared", (6.0, 1.0), (6.0, 5.0)).length == pytest.approx(2 * math.hypot(2, 1) + 2, abs=1e-9)


def test_merged_grown_obstacles_and_collinear_vertices():
    world = load_world(ROOT / "worlds" / "degenerate.json")
    cs = VGPlanner(world).cspace
    members = sorted(tuple(sorted(world.obstacles[i].id for i in m)) for m in cs.members)
    assert members == [("A", "B2"), ("B",), ("C",), ("D", "E")]
    corners, _, _ = cs.corners()
    in_c = [tuple(np.round(p, 9)) for p in corners if 13.0 <= p[0] <= 17.0 and p[1] <= 5.0]
    # C's midpoints on each side are straight-through vertices: only its 4 grown corners are graph nodes
    assert sorted(in_c) == [(13.7, 1.7), (13.7, 4.3), (16.3, 1.7), (16.3, 4.3)]


@pytest.mark.parametrize("algorithm", ["ca", "oca"])
@pytest.mark.parametrize("name", ["degenerate", "far_origin"])
def test_degenerate_ca_oca_never_slip_through(name, algorithm):
    path = str(ROOT / "worlds" / f"{name}.json")
    for task in load_world(path).robots:
        result = plan_of(path, algorithm, task.id)
        assert result.length >= DEGENERATE_LENGTHS[task.id] - 1e-6, task.id


def test_oca_says_so_when_an_end_is_closer_than_the_safety_distance():
    """r_along starts 0.3 m from B (on the radius-grown boundary), so no path can keep radius + D_s = 0.5 m.

    OCA may still answer (it joins the start to the inflated free region at the radius), but the result must
    not look like a full-D_s path: the clearance it reports is the radius, and the note says why.
    """
    path = str(ROOT / "worlds" / "degenerate.json")
    result = plan_of(path, "oca", "r_along")
    assert result.clearance_m == pytest.approx(0.3, abs=1e-9)
    assert result.note, "OCA kept only 0.3 m of the 0.5 m it was asked for and did not say so"


def _nearest_free_on_whole_ray(cs, origin, direction, target, margin):
    """Reference for ca.nearest_free_on_ray: the whole ray to the shrunk bounds cut up at once, then the free
    stretch nearest to target (margin inside it; the first on a tie)."""
    x0, y0, x1, y1 = cs.inner_bounds
    exits = [((x1 if direction[0] > 0 else x0) - origin[0]) / direction[0] if direction[0] else math.inf,
             ((y1 if direction[1] > 0 else y0) - origin[1]) / direction[1] if direction[1] else math.inf]
    reach = min(exits)
    if not reach > 0:
        return None
    ray = LineString([tuple(origin), tuple(origin + direction * reach)])
    blocked = sorted((float(ts.min()), float(ts.max())) for ob in cs.obstacles
                      for line in shapely.get_parts(ob.intersection(ray))
                      if line.geom_type == "LineString" and not line.is_empty
                      for ts in [(np.asarray(line.coords) - origin) @ direction])
    stretches, t = [], 0.0
    for b0, b1 in blocked:
        if b0 > t:
            stretches.append((t, b0))
        t = max(t, b1)
    if t < reach:
        stretches.append((t, reach))
    best, gap = None, math.inf
    for t0, t1 in stretches:
        inset = min(margin, 0.5 * (t1 - t0))
        t = min(max(target, t0 + inset), t1 - inset)
        if abs(t - target) < gap:
            best, gap = origin + direction * t, abs(t - target)
    return best


@pytest.mark.parametrize("seed", range(6))
def test_nearest_free_point_on_a_ray_equals_cutting_up_the_whole_ray(seed):
    # CA's Eq. (1) waypoint moved along its normal: the ray is cut up a first length at a time; on a seeded field
    # of boxes the answer is the whole ray's, from random origins, directions, targets and margins
    rng = np.random.default_rng(seed)
    boxes = [box(x, y, x + w, y + h) for x, y, w, h in zip(rng.uniform(1, 55, 60), rng.uniform(1, 35, 60),
                                                           rng.uniform(0.3, 4, 60), rng.uniform(0.3, 4, 60))]
    cs = ConfigurationSpace.build((0, 0, 60, 40), boxes, 0.3)
    checked = 0
    for _ in range(150):
        origin = rng.uniform((1, 1), (59, 39))
        angle = rng.uniform(0, 2 * math.pi)
        direction = np.array([math.cos(angle), math.sin(angle)])
        if rng.random() < 0.2:
            direction = np.array([1.0, 0.0]) if rng.random() < 0.5 else np.array([0.0, -1.0])
        target, margin = float(rng.uniform(0, 12)), float(rng.choice([0.0, 0.05, 0.2, 1.0]))
        got = nearest_free_on_ray(cs, origin, direction, target, margin)
        want = _nearest_free_on_whole_ray(cs, origin, direction, target, margin)
        assert (got is None) == (want is None)
        if want is not None:
            assert np.allclose(got, want, atol=1e-9), (origin, direction, target, margin)
            checked += 1
    assert checked > 100


# ----------------------------------------------------------------------------------------------------------------
# The batched geometry of CA against the same geometry one ray, segment or obstacle at a time


def _box_field(rng, count=60, size=(60, 40)):
    """A seeded field of boxes, some overlapping (merged when grown), in a size[0] x size[1] hall [m]."""
    w, h = size
    xs, ys = rng.uniform(1, w - 5, count), rng.uniform(1, h - 5, count)
    return [box(x, y, x + bw, y + bh) for x, y, bw, bh in zip(xs, ys, rng.uniform(0.3, 4, count),
                                                               rng.uniform(0.3, 4, count))]


def _random_rays(rng, cs, count):
    """Rays from random origins and from obstacle vertices (touching, running along sides), random and axis
    directions, random lengths."""
    corners = np.concatenate([shapely.get_coordinates(p) for p in cs.obstacles])
    for _ in range(count):
        origin = corners[rng.integers(len(corners))] if rng.random() < 0.3 else rng.uniform((1, 1), (59, 39))
        angle = rng.choice([0.0, math.pi / 2, math.pi, 1.5 * math.pi]) if rng.random() < 0.3 else rng.uniform(0, 7)
        yield origin, np.array([math.cos(angle), math.sin(angle)]), float(rng.uniform(0.1, 30))


def _spans_one_ray(cs, origin, direction, length):
    """The stretches of one ray inside the obstacles it enters, cut one obstacle at a time (CA's first form)."""
    ray = LineString([tuple(origin), tuple(origin + direction * length)])
    spans = []
    for k in cs.obstacles_crossed(ray):
        for line in parts(cs.obstacles[k].intersection(ray), "LineString"):
            ts = (np.asarray(line.coords) - origin) @ direction
            spans.append((float(ts.min()), float(ts.max())))
    return sorted(spans)


def _same_spans(got, want, tol=1e-9) -> bool:
    """Per ray the same number of spans, each end within tol [m] (the closed-form cut rounds its own way)."""
    return len(got) == len(want) and all(
        len(g) == len(w) and (not g or np.allclose(np.asarray(g), np.asarray(w), rtol=0, atol=tol))
        for g, w in zip(got, want))


@pytest.mark.parametrize("seed", range(4))
def test_ray_spans_of_a_batch_are_each_ray_cut_on_its_own_by_shapely(seed):
    rng = np.random.default_rng(seed)
    cs = ConfigurationSpace.build((0, 0, 60, 40), _box_field(rng), 0.3)
    rays = list(_random_rays(rng, cs, 300))
    got = cs.ray_spans(np.array([o for o, _, _ in rays]), np.array([d for _, d, _ in rays]),
                       np.array([n for _, _, n in rays]))
    want = [_spans_one_ray(cs, o, d, n) for o, d, n in rays]
    assert _same_spans(got, want)
    assert sum(map(bool, want)) > 150 and sum(len(w) > 1 for w in want) > 50  # most rays are cut, many twice


@pytest.mark.parametrize("seed", range(4))
def test_blocking_of_a_batch_is_each_segment_on_its_own(seed):
    rng = np.random.default_rng(seed)
    cs = ConfigurationSpace.build((0, 0, 60, 40), _box_field(rng), 0.3)
    a, b = rng.uniform((1, 1), (59, 39), (200, 2)), rng.uniform((1, 1), (59, 39), (200, 2))
    want = [sorted(cs.obstacles_crossed(LineString([p, q])), key=lambda k, p=p: Point(p).distance(cs.obstacles[k]))
            for p, q in zip(a, b)]
    assert cs.blocking_all(a, b) == want
    assert [cs.blocking(tuple(p), tuple(q)) for p, q in zip(a[:20], b[:20])] == want[:20]
    assert sum(len(w) > 2 for w in want) > 50


def _offset_waypoints_one_obstacle(cs, p, q, k, delta):
    """Eq. (1) for one obstacle, its moved candidates one ray at a time (CA's first form)."""
    d = q - p
    e = d / float(np.hypot(*d))
    n = np.array([-e[1], e[0]])
    pieces = cs.obstacles[k].intersection(LineString([tuple(p), tuple(q)]))
    if pieces.is_empty:
        return []
    t = (shapely.get_coordinates(pieces) - p) @ e
    u_in, u_out = p + e * t.min(), p + e * t.max()
    verts = shapely.get_coordinates(cs.obstacles[k])
    offsets = {side: max(0.0, float(((verts - p) @ n * side).max())) + delta for side in (1.0, -1.0)}
    bases = [(side, u) for side in (1.0, -1.0) for u in (u_in, u_out)]
    candidates = np.array([u + side * offsets[side] * n for side, u in bases])
    ends = [w if ok else nearest_free_on_ray(cs, u, side * n, offsets[side], delta)
            for (side, u), w, ok in zip(bases, candidates, cs.points_free(candidates).tolist())]
    return [(ends[i], ends[i + 1]) for i in (0, 2) if ends[i] is not None and ends[i + 1] is not None]


@pytest.mark.parametrize("seed", range(3))
def test_waypoints_around_many_baselines_are_each_obstacle_on_its_own(seed):
    # a dense field, so that many candidates fall inside another obstacle and move along their rays
    rng = np.random.default_rng(seed)
    cs = ConfigurationSpace.build((0, 0, 60, 40), _box_field(rng, count=120), 0.3)
    ends = rng.uniform((1, 1), (59, 39), (40, 2, 2))
    baselines = [Baseline(p, q, cs.blocking(tuple(p), tuple(q))) for p, q in ends]
    got = waypoints_around(cs, baselines, 0.1)
    want = [[_offset_waypoints_one_obstacle(cs, p, q, k, 0.1) for k in ks] for p, q, ks in baselines]
    flat = lambda pairs: [np.concatenate(pair).tolist() for per in pairs for pair in per]  # noqa: E731
    assert _same_spans([flat(g) for g in got], [flat(w) for w in want])  # the closed-form cut rounds its own way
    assert [[len(x) for x in g] for g in got] == [[len(x) for x in w] for w in want]
    assert sum(len(flat(w)) for w in want) > 200


def _mixed_field(rng):
    """Boxes, rotated rectangles, triangles, L-shapes (not convex) and frames with a hole, some overlapping."""
    shapes = []
    for _ in range(50):
        x, y = rng.uniform((2, 2), (55, 35))
        kind = rng.integers(5)
        if kind == 0:
            shapes.append(box(x, y, x + rng.uniform(0.3, 4), y + rng.uniform(0.3, 4)))
        elif kind == 1:
            shapes.append(shapely.affinity.rotate(box(x, y, x + 3, y + 1), float(rng.uniform(0, 180))))
        elif kind == 2:
            shapes.append(Polygon(rng.uniform((x, y), (x + 4, y + 4), (3, 2))).convex_hull)
        elif kind == 3:
            shapes.append(Polygon([(x, y), (x + 4, y), (x + 4, y + 1), (x + 1, y + 1), (x + 1, y + 3), (x, y + 3)]))
        else:
            shapes.append(Polygon(box(x, y, x + 4, y + 4).exterior, [box(x + 1, y + 1, x + 3, y + 3).exterior.coords]))
    return [s for s in shapes if s.is_valid and s.area > 0.05]


@pytest.mark.parametrize("seed", range(4))
def test_cut_pieces_are_shapelys_intersection_for_convex_and_other_obstacles(seed):
    # the closed-form cut of convex obstacles (Cyrus-Beck) and shapely's for the rest, against shapely's
    # intersection pair by pair: segments from random points and from corners (along sides, through corners)
    rng = np.random.default_rng(seed)
    cs = ConfigurationSpace.build((0, 0, 60, 40), _mixed_field(rng), 0.3)
    rays = list(_random_rays(rng, cs, 400))
    o = np.array([r[0] for r in rays])
    d = np.array([r[1] for r in rays])
    n = np.array([r[2] for r in rays])
    # the callers' pairs: segments entering an obstacle's interior (one only running along a side is not cut)
    entered = [cs.obstacles_crossed(LineString([tuple(p), tuple(p + v * m)])) for p, v, m in rays]
    pairs = np.array([(i, k) for i, ks in enumerate(entered) for k in ks])
    got_pair, lows, highs = cs.cut_pieces(o[pairs[:, 0]], d[pairs[:, 0]], n[pairs[:, 0]], pairs[:, 1])
    got = [[] for _ in pairs]
    for j, t0, t1 in zip(got_pair.tolist(), lows.tolist(), highs.tolist()):
        got[j].append((t0, t1))
    want = []
    for i, k in pairs.tolist():
        line = LineString([tuple(o[i]), tuple(o[i] + d[i] * n[i])])
        pieces = [(np.asarray(piece.coords) - o[i]) @ d[i] for piece in parts(cs.obstacles[k].intersection(line),
                                                                            "LineString")]
        want.append(sorted((float(t.min()), float(t.max())) for t in pieces))
    assert _same_spans([sorted(g) for g in got], want)
    convex = cs._is_convex[pairs[:, 1]]
    assert convex.sum() > 40 and (~convex).sum() > 40  # both ways of cutting are exercised
    assert sum(len(w) > 1 for w in want) > 5  # non-convex obstacles cut some segments twice


def _graph_as_built(g: visibility.VisibilityGraph) -> tuple:
    """Everything of a visibility graph a search can see: nodes with positions, edges with weights, and each node's
    neighbours in their order (which decides among equally short paths)."""
    return (list(g.graph.nodes(data="pos")), list(g.graph.edges(data="weight")),
            [list(g.graph.adj[u]) for u in g.graph.nodes])


@pytest.mark.parametrize("seed", range(3))
def test_a_visibility_graph_built_in_several_processes_is_the_one_built_in_one(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    cs = ConfigurationSpace.build((0, 0, 60, 40), _box_field(rng, count=80), 0.3)
    n = len(cs.corners()[0])
    monkeypatch.setattr(visibility, "PAIR_BLOCK", 40 * n)  # several blocks, each cut into chunks
    full_blocks = (n - 1) // 40
    assert full_blocks * visibility.CHUNKS_PER_BLOCK >= 3 * MIN_ITEMS_PER_JOB  # pieces for 3 processes: it forks
    one = _graph_as_built(visibility.VisibilityGraph(cs))
    assert len(one[1]) > 3 * n  # a graph worth comparing
    for jobs in (2, 3):
        assert _graph_as_built(visibility.VisibilityGraph(cs, jobs=jobs)) == one, f"seed {seed}, {jobs} jobs"


@pytest.mark.parametrize("seed", range(4))
def test_the_exact_tests_on_prepared_blockers_find_what_the_index_predicate_finds(seed):
    # the sight tests ask the spatial index for envelope candidates and test those against the prepared blockers
    # (ConfigurationSpace._intersecting); the answer must be the index's own "intersects" query, pair for pair,
    # also for segments that touch a blocker, run along its side or end on its corner
    rng = np.random.default_rng(seed)
    cs = ConfigurationSpace.build((0, 0, 60, 40), _box_field(rng), 0.3)
    rays = list(_random_rays(rng, cs, 400))
    lines = shapely.linestrings([[o, o + d * n] for o, d, n in rays])
    corners = np.concatenate([shapely.get_coordinates(p) for p in cs._blockers])
    points = shapely.points(np.concatenate([corners, rng.uniform((0, 0), (60, 40), (300, 2))]))
    for geometries in (lines, points):
        got = {(int(i), int(k)) for i, k in zip(*cs._intersecting(geometries))}
        want = {(int(i), int(k)) for i, k in zip(*cs._tree.query(geometries, predicate="intersects"))}
        candidates = len(cs._tree.query(geometries)[0])
        assert got == want
        assert 50 < len(want) < candidates  # many hits, and envelope candidates that the exact test turned down


def test_a_pickled_configuration_space_tests_on_prepared_blockers_of_its_own():
    # a roadmap built in a forked child comes back pickled, with its configuration space: the copy must not test
    # on the unprepared geometries a pickle gives back (same answers, but slower), it prepares them again
    rng = np.random.default_rng(7)
    cs = ConfigurationSpace.build((0, 0, 60, 40), _box_field(rng), 0.3)
    rays = list(_random_rays(rng, cs, 200))
    a, b = np.array([o for o, _, _ in rays]), np.array([o + d * n for o, d, n in rays])
    before = cs.segments_free(a, b)
    assert shapely.is_prepared(cs._prepared_blockers).all()
    copy = pickle.loads(pickle.dumps(cs))
    assert "_prepared_blockers" not in copy.__dict__
    assert np.array_equal(copy.segments_free(a, b), before) and 0 < before.sum() < len(before)
    assert shapely.is_prepared(copy._prepared_blockers).all()


@pytest.mark.parametrize("seed", range(4))
def test_a_point_free_at_a_larger_clearance_is_free_at_a_smaller_one(seed):
    # OCA checks a robot's ends at the bare radius only where they are not free at radius + D_s: the grown
    # obstacles (and shrunk bounds) of the larger clearance must hold those of the smaller one
    rng = np.random.default_rng(seed)
    boxes = _box_field(rng)
    small, large = (ConfigurationSpace.build((0, 0, 60, 40), boxes, c) for c in (0.3, 0.3 + rng.uniform(0.01, 0.5)))
    near = np.concatenate([shapely.get_coordinates(p) for cs in (small, large) for p in cs.obstacles])
    points = np.concatenate([near, near + rng.normal(0, 1e-5, near.shape), rng.uniform((0, 0), (60, 40), (3000, 2))])
    free_small, free_large = small.points_free(points), large.points_free(points)
    assert not (free_large & ~free_small).any()
    assert (free_small & ~free_large).sum() > 100  # the other way round does not hold: the test can tell


def _pid_and_oca_graph_size(world: World) -> tuple[int, int]:
    return os.getpid(), make_planner(world, "oca").graph.graph.number_of_edges()


def test_oca_builds_its_graph_in_a_forked_planners_child_without_forking_again(monkeypatch):
    # a forked planner's child may not fork (its processes are daemons): where OCA's graph is first asked for
    # there, the child builds it alone, rather than failing and leaving its robots to the parent
    monkeypatch.setenv("PLANNER_JOBS", "2")
    monkeypatch.setattr(visibility, "PAIR_BLOCK", 1)  # one row per piece: the graph would be spread if it could
    world = random_case(0)
    got = map_forked(_pid_and_oca_graph_size, [world] * (2 * MIN_ITEMS_PER_JOB), 2)
    assert len({pid for pid, _ in got}) == 2 and len({size for _, size in got}) == 1
