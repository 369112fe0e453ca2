"""The safe-interval search: its heuristic (admissible, consistent, memoised) and exact hand-checked arrivals."""

from __future__ import annotations

import heapq
import math
import random

import numpy as np
import pytest
import shapely
from numba import int64 as numba_int64
from numba.typed import List

import planner.fleet.sipp as sipp_module
import planner.fleet.sipp_kernel as kernel
import planner.fleet.window_kernel as windows
import planner.fleet.window_store as stores
from planner.fleet.roadmap import Extension, Roadmap
from planner.fleet.schedule import (
    ScheduleSettings,
    move_duration,
    profile_duration,
    timed_path,
    turn_duration,
    wrap_angle,
)
from planner.fleet.sipp import SafeIntervalPlanner
from planner.fleet.traffic import Traffic
from planner.geometry import ConfigurationSpace
from planner.plan import RobotPlan
from planner.world import RobotModel

MODEL = RobotModel()
SETTINGS = ScheduleSettings()
RACKS = [[(2.0, 1.0), (6.0, 1.0), (6.0, 2.0), (2.0, 2.0)], [(2.0, 4.0), (6.0, 4.0), (6.0, 5.0), (2.0, 5.0)],
         [(8.0, 1.0), (9.0, 1.0), (9.0, 5.0), (8.0, 5.0)]]


def rack_planner(traffic: Traffic | None = None) -> SafeIntervalPlanner:
    cs = ConfigurationSpace.build((0.0, 0.0, 11.0, 6.0), [shapely.Polygon(r) for r in RACKS], 0.35)
    return SafeIntervalPlanner(Roadmap.build(cs), traffic or Traffic(0.7), MODEL, SETTINGS)


def brute_force_times(rm: Roadmap, dst: int) -> list[float]:
    """Independent reference: Bellman-Ford relaxation to a fixed point over every edge, fastest rest-to-rest
    drive time [s] from each node to dst (no turns)."""
    d = [math.inf] * len(rm)
    d[dst] = 0.0
    changed = True
    while changed:
        changed = False
        for u in range(len(rm)):
            for v, w in rm.adjacency[u].items():
                t = profile_duration(w, MODEL.max_speed, MODEL.max_acceleration) + d[v]
                if t < d[u] - 1e-12:
                    d[u], changed = t, True
    return d


def with_ends(sipp: SafeIntervalPlanner, start, goal, more=(), legs=()) -> tuple[Roadmap, Extension, int, int]:
    """The shared roadmap extended by the ends, more points and legs (Roadmap.extend), and the same as a Roadmap
    of its own (its links in neighbour dicts, for the brute forces); the ends' ids."""
    ext = sipp.roadmap.extend(np.asarray([start, goal], dtype=float), np.asarray(more, dtype=float), legs)
    shared = sipp.roadmap
    adjacency = [dict(shared.adjacency[u]) if u < len(shared) else {} for u in range(len(ext.points))]
    for u in range(len(ext.points)):
        for v in ext.o_nbr[ext.o_ptr[u]:ext.o_ptr[u + 1]].tolist():
            adjacency[u][v] = float(np.linalg.norm(ext.points[u] - ext.points[v]))
    src, dst = ext.ids
    return Roadmap(shared.cspace, ext.points, adjacency), ext, src, dst


def test_heuristic_is_the_true_fastest_roadmap_time_and_consistent():
    sipp = rack_planner()
    rm, ext, src, dst = with_ends(sipp, (1.0, 3.0), (10.2, 3.0))
    h = sipp._heuristic(ext, dst)
    ref = brute_force_times(rm, dst)
    assert h[dst] == 0.0
    for node in range(len(rm)):
        assert h[node] == pytest.approx(ref[node], abs=1e-9)
    # consistent: never drops by more than one drive, so A* pops states in arrival order
    for u in np.nonzero(np.isfinite(h))[0].tolist():
        for v in rm.adjacency[u]:
            assert h[u] <= move_duration(tuple(rm.points[u]), tuple(rm.points[v]), MODEL) + h[v] + 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_heuristic_with_a_robots_own_nodes_is_the_true_fastest_time(seed):
    # with seeded extra nodes of the robot's own (its path, detours) and goals, the times over the shared
    # roadmap and the own links together equal the brute force over everything
    sipp = rack_planner()
    rng = np.random.default_rng(seed)
    cs = sipp.roadmap.cspace
    free = rng.uniform((0.5, 0.5), (10.5, 5.5), size=(200, 2))
    free = free[cs.points_free(free)]
    for _ in range(3):
        start, goal, *extra = free[rng.choice(len(free), size=int(rng.integers(3, 14)), replace=False)]
        rm, ext, src, dst = with_ends(sipp, tuple(start), tuple(goal), more=extra)
        h = sipp._heuristic(ext, dst)
        ref = brute_force_times(rm, dst)
        for node in range(len(rm)):
            assert h[node] == pytest.approx(ref[node], abs=1e-9)


def test_heuristic_for_a_goal_joined_by_its_leg_alone():
    # a goal inside the roadmap's inflation (OCA's D_s) is linked only by its planner leg to an own node: the
    # times still equal the brute force, the goal seeding the search from itself
    sipp = rack_planner()
    # (1.0, 3.0) -> (4.0, 2.2), 0.2 m from a rack: inside the 0.35 m inflation; its leg to (4.0, 3.0)
    rm, ext, src, dst = with_ends(sipp, (1.0, 3.0), (4.0, 2.2), more=[(4.0, 3.0)], legs=[((4.0, 2.2), (4.0, 3.0))])
    assert len(rm.adjacency[dst]) == 1
    h = sipp._heuristic(ext, dst)
    ref = brute_force_times(rm, dst)
    assert h[dst] == 0.0 and math.isfinite(h[src])
    for node in range(len(rm)):
        assert h[node] == pytest.approx(ref[node], abs=1e-9)


def test_heuristic_never_exceeds_the_searched_arrival_from_any_node():
    """Admissible: from every roadmap node, alone and facing any way, the search's arrival (turns included)
    is at least the heuristic."""
    sipp = rack_planner()
    goal = (10.2, 3.0)
    rng = random.Random(3)
    nodes = rng.sample(range(sipp.static), 12)
    for node in nodes:
        start = tuple(map(float, sipp.roadmap.points[node]))
        rm, ext, src, dst = with_ends(sipp, start, goal)
        h = sipp._heuristic(ext, dst)
        route = sipp.plan(start, goal, start_heading=rng.uniform(-math.pi, math.pi))
        assert route is not None
        assert h[src] <= route.arrival + 1e-9


def test_alone_in_the_open_the_arrival_is_the_drive_plus_the_first_turn():
    cs = ConfigurationSpace.build((-1.0, -1.0, 11.0, 1.0), [], 0.3)
    sipp = SafeIntervalPlanner(Roadmap.build(cs), Traffic(0.7), MODEL, SETTINGS)
    ahead = sipp.plan((0.0, 0.0), (10.0, 0.0), start_heading=0.0)
    assert ahead.path == ((0.0, 0.0), (10.0, 0.0)) and ahead.arrival == pytest.approx(11.0)  # 1 s up, 9, 1 down
    sideways = sipp.plan((0.0, 0.0), (10.0, 0.0), start_heading=math.pi / 2)
    # a quarter turn at 2 rad/s, 4 rad/s^2: 0.5 s ramps + (pi/2 - 1 rad) / 2 rad/s cruise = pi/4 + 0.5 s
    assert turn_duration(math.pi / 2, MODEL) == pytest.approx(math.pi / 4 + 0.5)
    assert sideways.arrival == pytest.approx(11.0 + math.pi / 4 + 0.5)


def test_a_robot_parked_on_the_line_until_t_makes_the_search_wait_exactly_for_it():
    """A robot stands at (5, 0) until t = 20 s and then leaves down to (5, -5) at 1 m/s over 5 s (0.7 m apart
    allowed). In a 2 m corridor the other cannot pass it, so it leaves (0, 0) exactly when the drive's closest
    approach clears: the arrival is the lower bound of that departure, checked by the exact conflict test."""
    blocks = [shapely.box(-1.0, -6.0, 4.0, -1.0), shapely.box(6.0, -6.0, 11.0, -1.0)]
    cs = ConfigurationSpace.build((-1.0, -6.0, 11.0, 1.0), blocks, 0.3)
    traffic = Traffic(0.7)
    traffic.add(RobotPlan("p", ((5.0, 0.0), (5.0, 0.0), (5.0, -5.0)), (0.0, 20.0, 25.0), 5.0))
    sipp = SafeIntervalPlanner(Roadmap.build(cs), traffic, MODEL, SETTINGS)
    route = sipp.plan((0.0, 0.0), (10.0, 0.0), start_heading=0.0)
    assert route is not None and route.arrival > 20.0
    sched = timed_path(route.path, MODEL, SETTINGS, waits=route.waits, stops=(True,) * len(route.path),
                       start_heading=0.0)
    assert sched.duration == pytest.approx(route.arrival, abs=1e-9)
    mine = RobotPlan("m", sched.points, sched.times, 10.0)
    assert traffic.conflicts(mine) == []
    # and no earlier: the same route leaving 0.05 s sooner runs into p
    early = [max(0.0, w - 0.05) if k == 0 else w for k, w in enumerate(route.waits)]
    sooner = timed_path(route.path, MODEL, SETTINGS, waits=tuple(early), stops=(True,) * len(route.path),
                        start_heading=0.0)
    if sooner.duration < sched.duration - 1e-6:
        assert traffic.conflicts(RobotPlan("m", sooner.points, sooner.times, 10.0))


@pytest.mark.parametrize("weight", [1.25, 2.0])
def test_a_weighted_search_arrives_within_its_weight_of_the_earliest(weight):
    # seeded robots committed on the rack roadmap; each new robot's weighted arrival lies between the earliest
    # (w = 1) and w times it
    rng = np.random.default_rng(7)
    traffic = Traffic(0.7)
    cs = rack_planner().roadmap.cspace
    free = rng.uniform((0.5, 0.5), (10.5, 5.5), size=(400, 2))
    free = free[cs.points_free(free)]
    checked = 0
    for k in range(8):
        start, goal = (tuple(map(float, p)) for p in free[rng.choice(len(free), 2, replace=False)])
        exact = rack_planner(traffic).plan(start, goal, start_heading=0.0)
        weighted = rack_planner(traffic).plan(start, goal, start_heading=0.0, weight=weight)
        assert (exact is None) == (weighted is None)
        if exact is None:
            continue
        assert exact.arrival - 1e-9 <= weighted.arrival <= weight * exact.arrival + 1e-9
        checked += 1
        times = [0.0]
        for a, b, w in zip(exact.path, exact.path[1:], exact.waits):
            times.append(times[-1] + w + move_duration(a, b, MODEL) + 1.0)
        traffic.add(RobotPlan(f"r{k}", exact.path, tuple(times), 0.0))
    assert checked >= 5


def plain_earliest_arrival(sipp: SafeIntervalPlanner, rm: Roadmap, src: int, dst: int,
                           start_heading: float) -> float | None:
    """Independent reference for the compiled search: a plain Dijkstra on arrival time over every state (node,
    safe interval, node it came from), every move solved when its state is expanded (no heuristic, no lazy
    moves, no dominance test, no grid), on the planner's closed-form windows."""
    pts = [tuple(map(float, p)) for p in rm.points]
    intervals = [sipp.safe_intervals_at(p) for p in pts]
    if not intervals[src] or intervals[src][0][0] > 0.0:
        return None
    best: dict[tuple[int, int, int], float] = {(src, 0, -1): 0.0}
    heap = [(0.0, src, 0, -1)]
    while heap:
        arrival, node, iv, prev = heapq.heappop(heap)
        if arrival > best[(node, iv, prev)]:
            continue
        end = intervals[node][iv][1]
        if node == dst and end == math.inf:
            return arrival
        heading = start_heading if prev < 0 else math.atan2(pts[node][1] - pts[prev][1], pts[node][0] - pts[prev][0])
        for nbr in rm.adjacency[node]:
            out = math.atan2(pts[nbr][1] - pts[node][1], pts[nbr][0] - pts[node][0])
            ready = arrival + turn_duration(wrap_angle(out - heading), MODEL)
            duration = move_duration(pts[node], pts[nbr], MODEL)
            lo, hi = sipp.departure_windows(pts[node], pts[nbr])
            for j, (s, e) in enumerate(intervals[nbr]):
                t, latest = max(ready, s - duration), min(end, e - duration)
                moved = True
                while moved and t <= latest:  # the earliest departure outside every window
                    inside = [b for a, b in zip(lo.tolist(), hi.tolist()) if a < t < b]
                    moved = bool(inside)
                    t = max(inside, default=t)
                if t > latest:
                    continue
                key = (nbr, j, node)
                if t + duration < best.get(key, math.inf):
                    best[key] = t + duration
                    heapq.heappush(heap, (t + duration, nbr, j, node))
    return None


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_search_arrives_as_early_as_a_plain_dijkstra_over_every_state(seed):
    # seeded robots committed on the rack roadmap (one hidden again); each new robot's searched arrival equals
    # the reference's, and its route passes the exact conflict check; some are delayed by the traffic
    rng = np.random.default_rng(seed)
    traffic = Traffic(0.7)
    cs = rack_planner().roadmap.cspace
    free = rng.uniform((0.5, 0.5), (10.5, 5.5), size=(400, 2))
    free = free[cs.points_free(free)]
    left, right = free[free[:, 0] < 2.5], free[free[:, 0] > 8.5]
    compared = delayed = 0
    for k in range(9):
        if k == 5:
            traffic.hide([1])
        ends = (left[rng.integers(len(left))], right[rng.integers(len(right))])  # across the racks, both ways
        start, goal = (tuple(map(float, p)) for p in (ends if k % 2 else ends[::-1]))
        heading = float(rng.uniform(-math.pi, math.pi))
        sipp = rack_planner(traffic)
        if seed == 0:  # a store with room for one window: the search grows it as it goes
            sipp._store = stores.window_store(len(sipp._links[1]), capacity=1)
        route = sipp.plan(start, goal, start_heading=heading)
        rm, _, src, dst = with_ends(sipp, start, goal)
        reference = plain_earliest_arrival(sipp, rm, src, dst, heading)
        assert (route is None) == (reference is None)
        if route is None:
            continue
        assert route.arrival == pytest.approx(reference, abs=1e-9)
        compared += 1
        alone = rack_planner().plan(start, goal, start_heading=heading)
        delayed += route.arrival > alone.arrival + 1e-6  # the traffic made it wait or go round
        sched = timed_path(route.path, MODEL, SETTINGS, waits=route.waits, stops=(True,) * len(route.path),
                           start_heading=heading)
        assert sched.duration == pytest.approx(route.arrival, abs=1e-9)
        mine = RobotPlan(f"r{k}", sched.points, sched.times, 0.0)
        assert traffic.conflicts(mine) == []
        traffic.add(mine)
    assert compared >= 6 and delayed >= 2


def test_the_traffic_grid_finds_every_live_piece_near_a_segment_once():
    rng = np.random.default_rng(11)
    p0 = rng.uniform(0, 30, size=(300, 2))
    p1 = p0 + rng.normal(0, 4, size=(300, 2)) * (rng.random((300, 1)) < 0.7)  # some standing (p1 = p0)
    live = rng.random(300) < 0.8
    x0, y0, nx, ny, ptr, items = windows.build_grid(p0, p1, 1.5, np.ones(300, dtype=bool))
    traffic = (p0, p1, np.zeros_like(p0), np.zeros(300), np.ones(300), np.ones(300, dtype=bool), live,
               x0, y0, 1.5, nx, ny, ptr, items)
    pieces = shapely.linestrings(np.stack([p0, p1], axis=1))
    stamp = np.zeros(300, dtype=np.int64)
    met = 0
    for mark in range(1, 60):
        a = rng.uniform(-2, 32, 2)
        b = a if mark % 5 == 0 else a + rng.normal(0, 6, 2)
        query = shapely.points(a) if mark % 5 == 0 else shapely.linestrings([a, b])
        found = list(windows.near_pieces(traffic, *a, *b, 0.7, stamp, mark, 0, True))
        assert len(found) == len(set(found)) and all(live[found])
        near = np.nonzero(live & (shapely.distance(pieces, query) <= 0.7))[0]
        assert set(near.tolist()) <= set(found)
        met += len(near)
    assert met > 200  # the queries do meet pieces


def test_the_grid_split_gives_the_live_pieces_near_a_segment_and_each_hidden_trajectory_once():
    # near_split against near_pieces taking every piece (hidden ones too): the live ones, the same set, and the
    # trajectories of the hidden ones, each once
    rng = np.random.default_rng(12)
    p0 = rng.uniform(0, 30, size=(300, 2))
    p1 = p0 + rng.normal(0, 4, size=(300, 2)) * (rng.random((300, 1)) < 0.7)
    owner = np.sort(rng.integers(0, 40, 300))  # pieces in commit order, several per trajectory
    live = (rng.random(40) < 0.6)[owner]
    x0, y0, nx, ny, ptr, items = windows.build_grid(p0, p1, 1.5, np.ones(300, dtype=bool))
    traffic = (p0, p1, np.zeros_like(p0), np.zeros(300), np.ones(300), np.ones(300, dtype=bool), live,
               x0, y0, 1.5, nx, ny, ptr, items)
    stamp, groups = np.zeros(300, dtype=np.int64), windows.trajectory_marks(owner)
    hidden_met = 0
    for mark in range(1, 120, 2):
        a = rng.uniform(-2, 32, 2)
        b = a + rng.normal(0, 6, 2)
        first = 0 if mark % 3 else 150
        every = list(windows.near_pieces(traffic, *a, *b, 0.7, stamp, mark, first, False))
        live_out, hidden_out = List.empty_list(numba_int64), List.empty_list(numba_int64)
        windows.near_split(traffic, *a, *b, 0.7, stamp, mark + 1, first, owner, groups, live_out, hidden_out)
        assert sorted(live_out) == sorted(q for q in every if live[q])
        assert sorted(hidden_out) == sorted({int(owner[q]) for q in every if not live[q]})
        hidden_met += len(hidden_out)
    assert hidden_met > 30


def test_the_distance_between_two_segments_is_shapelys():
    rng = np.random.default_rng(13)
    for k in range(2000):
        a, b, c, d = rng.uniform(0, 10, size=(4, 2))
        if k % 7 == 0:
            d = c  # a point
        if k % 11 == 0:
            c, d = a + 0.5 * (b - a), a + 0.5 * (b - a) + rng.normal(0, 1, 2)  # touching at its middle
        got = math.sqrt(windows.segments_distance_sq(*a, *b, *c, *d))
        want = shapely.distance(shapely.linestrings([a, b]), shapely.linestrings([c, d]) if k % 7 else
                                shapely.points(c))
        assert got == pytest.approx(want, abs=1e-9)


def test_an_edges_windows_per_trajectory_are_each_trajectorys_union_of_its_pieces_windows():
    """found_windows merged (what the search stores of an edge) against edge_windows' windows merged by hand, one
    trajectory at a time (union_windows): bit for bit the same windows, each with a piece of its trajectory.
    The robots criss-cross one square, waiting on the way, so their windows on an edge overlap: a union over
    all of them (which hiding one could not undo) would differ, and each trajectory has windows that merge."""
    rng = np.random.default_rng(8)
    traffic = Traffic(0.7)
    for k in range(14):
        path = [tuple(p) for p in rng.uniform(0.5, 10.5, size=(4, 2))]
        sched = timed_path(path, MODEL, SETTINGS, waits=rng.choice([0.0, 1.5], 4).tolist())
        traffic.add(RobotPlan(f"r{k}", sched.points, sched.times, 0.0))
    sipp = rack_planner(traffic)
    arrays, owner = sipp._traffic(), sipp._pieces[-2]
    stamp, groups = np.zeros(len(owner), dtype=np.int64), windows.trajectory_marks(owner)
    across = merged = 0
    for mark in range(1, 120, 2):
        a = rng.uniform(0.5, 10.5, 2)
        b = a + rng.normal(0, 3, 2)
        first = 0 if mark % 3 else len(owner) // 2
        args = (*a, *b, MODEL.max_speed, MODEL.max_acceleration, SETTINGS.ramp_pieces, sipp.allowed, stamp)
        lo, hi, who = windows.edge_windows(arrays, *args, mark, first, False)
        expected = []
        for o in np.unique(owner[who]).tolist():
            u_lo, u_hi = windows.union_windows(lo[owner[who] == o], hi[owner[who] == o])
            expected += [(o, x, y) for x, y in zip(u_lo.tolist(), u_hi.tolist())]
            merged += len(u_lo) < np.count_nonzero(owner[who] == o)
        found = windows.near_pieces(arrays, *a, *b, sipp.allowed, stamp, mark + 1, first, False)
        t_lo, t_hi, t_who = windows.found_windows(arrays, owner, groups, found, *args[:-1], mark + 1, True)
        assert sorted(zip(owner[t_who].tolist(), t_lo.tolist(), t_hi.tolist())) == sorted(expected)
        across += len(windows.union_windows(t_lo, t_hi)[0]) < len(t_lo)
    assert across >= 20 and merged >= 100


def test_the_kernels_drive_is_timed_like_the_schedules_run():
    for length in (0.1, 0.6, 1.0, 2.5, 9.0):
        for pieces in (0, 1, 2, 4):
            settings = ScheduleSettings(ramp_pieces=pieces)
            a, b = (1.0, 2.0), (1.0 + 0.6 * length, 2.0 + 0.8 * length)
            sched = timed_path([a, b], MODEL, settings, start_heading=math.atan2(0.8, 0.6))
            pts, vel, starts, durations = windows.drive_pieces(*a, *b, MODEL.max_speed, MODEL.max_acceleration, pieces)
            assert starts.tolist() == pytest.approx(list(sched.times[:-1]), abs=1e-12)
            assert (starts + durations).tolist() == pytest.approx(list(sched.times[1:]), abs=1e-12)
            assert pts.tolist() == [pytest.approx(p, abs=1e-12) for p in sched.points[:-1]]
            ends = pts + vel * durations[:, None]
            assert ends.tolist() == [pytest.approx(p, abs=1e-12) for p in sched.points[1:]]


def test_the_earliest_time_outside_windows_read_from_their_union_is_the_iterative_one():
    """The search reads an edge's windows merged (union_windows) with a binary search; the definition is the
    iteration 'while t lies in a window, jump to its end'. Seeded windows on a coarse grid, so that many touch
    (the instant between two touching open windows is outside both) or coincide."""
    rng = np.random.default_rng(4)
    for _ in range(400):
        n = int(rng.integers(0, 9))
        lo = rng.integers(0, 20, n) / 2.0
        hi = lo + rng.integers(1, 6, n) / 2.0
        u_lo, u_hi = windows.union_windows(lo, hi)
        assert np.all(u_lo[1:] >= u_hi[:-1]) and np.all(u_lo < u_hi)
        for t in np.arange(-0.5, 14.0, 0.25):
            latest = float(rng.uniform(t, t + 8.0))
            expected = t
            while any(a < expected < b for a, b in zip(lo, hi)):
                expected = max(b for a, b in zip(lo, hi) if a < expected < b)
            got = kernel._earliest(u_lo, u_hi, 0, len(u_lo), float(t), latest)  # arrays stand in for the pool
            if expected <= latest:
                assert got == expected
            else:
                assert math.isnan(got)


@pytest.mark.parametrize("seed", range(2))
def test_one_planner_searching_again_and_again_arrives_as_a_fresh_one_does(seed):
    # one planner (its store: shared and own links' windows, merged per trajectory) searching the same four
    # starts and goals again and again through a growing traffic (robots driving along an aisle, then away), with
    # robots hidden and shown again: each route arrives as a fresh planner's and passes the exact check;
    # negative control: a store that takes every edge as up to date with the traffic (no windows of the pieces
    # committed since) gives routes that run into them
    rng = np.random.default_rng(20 + seed)
    traffic = Traffic(0.7)
    cs = rack_planner().roadmap.cspace
    free = rng.uniform((0.5, 0.5), (10.5, 5.5), size=(400, 2))
    free = free[cs.points_free(free)]
    left, right = free[free[:, 0] < 1.5], free[free[:, 0] > 9.5]
    pairs = [(tuple(map(float, left[rng.integers(len(left))])), tuple(map(float, right[rng.integers(len(right))])))
             for _ in range(4)]
    reused, stale = rack_planner(traffic), rack_planner(traffic)
    compared = clashes = 0
    for k in range(14):
        if k == 8:
            traffic.hide([1, 3])
        if k == 11:
            traffic.show([1])
        start, goal = pairs[k % 4] if k % 2 else pairs[k % 4][::-1]
        route = reused.plan(start, goal, start_heading=0.0)
        fresh = rack_planner(traffic).plan(start, goal, start_heading=0.0)
        assert (route is None) == (fresh is None)
        if route is not None:
            assert route.arrival == pytest.approx(fresh.arrival, abs=1e-9)
            assert traffic.conflicts(RobotPlan("me", *timed(route))) == []
            compared += 1
        stale._store = stale._store._replace(seen=np.full_like(stale._store.seen, len(traffic.pieces)))
        wrong = stale.plan(start, goal, start_heading=0.0)
        clashes += wrong is not None and bool(traffic.conflicts(RobotPlan("me", *timed(wrong))))
        y = float(rng.choice([0.5, 3.0, 5.5]))  # one more robot along an aisle, at a seeded time, then away
        x0, x1 = (0.5, 10.5) if rng.random() < 0.5 else (10.5, 0.5)
        t0 = float(rng.uniform(0.0, 12.0))
        traffic.add(RobotPlan(f"a{k}", ((x0, y), (x0, y), (x1, y), (x1, 100.0)),
                              (0.0, t0, t0 + 10.0, t0 + 10.0 + abs(100.0 - y)), 0.0))
    assert compared >= 10 and clashes >= 1
    alone = rack_planner()  # the four searches once each, with no traffic: as many own links, each kept once
    for k in range(4):
        alone.plan(*(pairs[k] if k % 2 else pairs[k][::-1]), start_heading=0.0)
    assert len(reused._own_keys) == len(alone._own_keys) > 0


def timed(route) -> tuple:
    """A route's points and times (from heading 0), as RobotPlan's path and times, and length 0."""
    sched = timed_path(route.path, MODEL, SETTINGS, waits=route.waits, stops=(True,) * len(route.path),
                       start_heading=0.0)
    return sched.points, sched.times, 0.0


def test_the_search_grid_leaves_retired_robots_pieces_out():
    # a robot parked in the aisle between the racks makes the search go round; retired, the search goes
    # through as on an empty traffic, and the grid lists none of its pieces; negative control: merely hidden, its
    # pieces stay listed
    traffic = Traffic(0.7)
    traffic.add(RobotPlan("parked", ((4.0, 3.0), (4.0, 3.0)), (0.0, 1.0), 0.0))
    planner = rack_planner(traffic)
    start, goal = (1.0, 3.0), (7.0, 3.0)
    alone = rack_planner().plan(start, goal, start_heading=0.0)
    blocked = planner.plan(start, goal, start_heading=0.0)
    assert blocked is None or blocked.arrival > alone.arrival + 1.0
    traffic.hide([0])
    assert 0 in planner._traffic()[-1].tolist()  # items of the grid: piece 0 still listed
    traffic.retire([0])
    assert planner._traffic()[-1].tolist() == []
    assert planner.plan(start, goal, start_heading=0.0).arrival == pytest.approx(alone.arrival, abs=1e-9)


def deferred_trajectories(store: tuple) -> set[int]:
    """The trajectories on every edge's list of deferred ones in a planner's store."""
    out = set()
    for d in store.deferred.tolist():
        while d >= 0:
            out.add(int(store.trajectory[d]))
            d = store.deferred_before[d]
    return out


def stored_trajectories(store: tuple, owner: np.ndarray) -> set[int]:
    """The trajectories some stored window of a planner's store belongs to."""
    return set(owner[store.who[:store.size[0]]].tolist())


def test_a_trajectory_hidden_when_its_edges_are_solved_is_solved_by_the_first_search_that_counts_it():
    # a robot parked in the aisle between the racks, hidden: the search drives through the aisle, solves none of
    # its pieces and keeps it on the edges' deferred lists; shown again, the same planner goes round or waits, as a
    # fresh one does, and its route keeps clear of it. Negative control: the same planner with its deferred lists
    # dropped (as a store that solved only the live pieces and forgot the rest would be) drives into it. A
    # robot passing, hidden and then retired, is dropped from the lists by the next search and by compaction.
    traffic = Traffic(0.7)
    traffic.add(RobotPlan("parked", ((4.0, 3.0), (4.0, 3.0)), (0.0, 1.0), 0.0))
    planner, forgetful = rack_planner(traffic), rack_planner(traffic)
    start, goal = (1.0, 3.0), (7.0, 3.0)
    alone = rack_planner().plan(start, goal, start_heading=0.0)
    traffic.hide([0])
    for p in (planner, forgetful):
        assert p.plan(start, goal, start_heading=0.0).arrival == pytest.approx(alone.arrival, abs=1e-9)
    owner = traffic.pieces.robot
    assert deferred_trajectories(planner._store) == {0} and 0 not in stored_trajectories(planner._store, owner)
    forgetful._store = forgetful._store._replace(deferred=np.full_like(forgetful._store.deferred, -1))
    traffic.show([0])
    route = planner.plan(start, goal, start_heading=0.0)
    fresh = rack_planner(traffic).plan(start, goal, start_heading=0.0)
    assert route is not None and fresh is not None
    assert route.arrival == pytest.approx(fresh.arrival, abs=1e-9) and route.arrival > alone.arrival + 1.0
    assert traffic.conflicts(RobotPlan("me", *timed(route))) == []
    assert 0 in stored_trajectories(planner._store, owner) and deferred_trajectories(planner._store) == set()
    wrong = forgetful.plan(start, goal, start_heading=0.0)
    assert wrong.arrival == pytest.approx(alone.arrival, abs=1e-9)
    assert traffic.conflicts(RobotPlan("me", *timed(wrong)))
    # a robot along the aisle and away, hidden when the edges are solved, then retired
    traffic.add(RobotPlan("passing", ((0.5, 3.0), (0.5, 3.0), (10.5, 3.0), (10.5, 100.0)),
                          (0.0, 30.0, 40.0, 137.0), 0.0))
    traffic.hide([1])
    planner.plan(goal, start, start_heading=math.pi)
    assert deferred_trajectories(planner._store) == {1}
    traffic.retire([1])
    dead = traffic.retired[traffic.pieces.robot]
    assert deferred_trajectories(stores.compacted(planner._store, dead, traffic.retired)) == set()
    planner.plan(goal, start, start_heading=math.pi)
    assert deferred_trajectories(planner._store) == set()
    assert 1 not in stored_trajectories(planner._store, traffic.pieces.robot)


def test_the_first_open_interval_is_the_first_one_a_scan_from_the_start_would_not_reject():
    """The search starts a move's scan of its target's safe intervals at _first_open (a binary search); the
    scan from the first interval rejects every interval before it (it ends before the drive could arrive) and
    none after it. Seeded disjoint sorted intervals, some touching the probe times exactly."""
    rng = np.random.default_rng(5)
    for _ in range(300):
        count = int(rng.integers(0, 12))
        edges = np.sort(rng.integers(0, 40, 2 * count) / 2.0)
        ends = edges[1::2].tolist()  # (the starts, edges[0::2], do not enter)
        ends = ends[:-1] + [math.inf] if count else []
        pad = int(rng.integers(1, 4))  # the node's intervals sit after other nodes' in the search's pool
        pool = List([0.0] * pad + ends)  # a typed list, as the search's pool is (not a reflected Python list)
        for ready in np.arange(-1.0, 22.0, 0.5):
            duration = float(rng.choice([0.0, 0.5, 1.25]))
            first = kernel._first_open(pool, pad, count, duration, float(ready))
            scan = next((j for j in range(count) if not ends[j] - duration < ready), count)
            assert first == scan


def test_a_store_rid_of_the_retired_robots_windows_searches_as_a_full_one_and_a_fresh_one(monkeypatch):
    # robots along the aisles, one more each round, every third retired: a planner whose store is rid of the
    # retired robots' windows each time it is read (COMPACT_AT 1) arrives as one keeping them all and as a fresh
    # one, and holds none of a retired robot's windows, fewer than the full store
    rng = np.random.default_rng(7)
    traffic = Traffic(0.7)
    full = rack_planner(traffic)
    monkeypatch.setattr(sipp_module, "COMPACT_AT", 1)
    compact = rack_planner(traffic)
    ends = [((0.6, 0.5), (10.4, 5.5)), ((10.4, 3.0), (0.6, 3.0)), ((0.6, 5.5), (10.4, 0.5))]
    searched = 0
    for k in range(12):
        y = float(rng.choice([0.5, 3.0, 5.5]))
        x0, x1 = (0.5, 10.5) if rng.random() < 0.5 else (10.5, 0.5)
        t0 = float(rng.uniform(0.0, 12.0))
        traffic.add(RobotPlan(f"a{k}", ((x0, y), (x0, y), (x1, y), (x1, 100.0)),
                              (0.0, t0, t0 + 10.0, t0 + 10.0 + abs(100.0 - y)), 0.0))
        if k % 3 == 2:
            traffic.retire([k - 1])
        start, goal = ends[k % 3]
        routes = [p.plan(start, goal, start_heading=0.0) for p in (full, compact, rack_planner(traffic))]
        assert all((r is None) == (routes[0] is None) for r in routes)
        if routes[0] is not None:
            assert routes[1].arrival == pytest.approx(routes[0].arrival, abs=1e-12)
            assert routes[2].arrival == pytest.approx(routes[0].arrival, abs=1e-9)
            searched += 1
    owner = traffic.pieces.robot
    kept = compact._store.who[:compact._store.size[0]]
    assert searched >= 6 and not traffic.retired[owner[kept]].any()
    assert compact._store.size[0] < full._store.size[0]
    assert traffic.retired[owner[full._store.who[:full._store.size[0]]]].any()
