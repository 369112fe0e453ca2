"""Fleet planning: a path per robot, its schedule, and a conflict-free fleet by waits and path corrections.

Prioritised planning in continuous time. Robots are taken one by one in a priority order (documented rule:
``schedule.priority``, default longest lone travel time first, ties by world order); each is fitted around the
robots already committed:

1. Waits. Its schedule is checked against the committed ones (planner.conflicts); at the earliest conflict it
   waits at the last waypoint before it, for the shortest time (exponential search, then bisection to
   ``wait_tolerance``) that clears it from that other robot; repeat.
2. Path correction, where waiting cannot help (the other robot is parked on its way for ever, it would have
   to leave its start earlier than time 0, or the waits exceed ``max_wait``): a safe-interval path planning
   search (SIPP, Phillips and Likhachev 2011) over the visibility roadmap, extended with waiting spots (every
   vertex of the free region, e.g. the back of a side pocket) and detour nodes around committed robots'
   goals, plans around the committed robots' timed trajectories and waits only where it must.
3. Another priority order: a robot that still cannot be fitted moves to the front and the fleet is planned
   again, up to ``max_orders`` orders; then UnresolvableConflictError names the robots.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import time
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np
import shapely

from planner.conflicts import GOAL, Conflict, Traffic, find_conflicts
from planner.errors import PlanningError
from planner.geometry import ConfigurationSpace, Point2, path_length
from planner.plan import FleetPlan, RobotPlan
from planner.schedule import (
    Schedule, ScheduleSettings, move_duration, ramp_breakpoints, schedule_settings, timed_path, turn_duration,
    wrap_angle,
)
from planner.world import RobotTask, World

log = logging.getLogger(__name__)

#: Delay rounds per robot before its path is corrected instead.
MAX_WAIT_ROUNDS = 40
#: Waypoints tried, from the last one before the conflict backwards, when looking for a wait that clears it.
WAIT_VERTICES_TRIED = 3
#: First trial delay [s] of the shortest-wait search (then doubled until the conflict clears).
FIRST_DELAY = 0.25
#: SIPP: states expanded before the search gives up.
SIPP_MAX_EXPANSIONS = 4000
#: SIPP: first step [s] when scanning departure times along a blocked edge (grows by half each try).
SIPP_STEP = 0.1
#: SIPP: departure times tried per edge and safe interval before the edge counts as blocked (steps cover ~90 s).
SIPP_MAX_TRIES = 15
#: SIPP: precision [s] of a departure found by bisection (a later departure only makes the robot safer).
SIPP_TOLERANCE = 0.01
#: Detour nodes are placed around committed goals within this distance [m] of the robot's own path.
DETOUR_REACH = 1.5


class UnresolvableConflictError(PlanningError):
    """The fleet cannot be separated: names the robots and the conflict that stayed.

    >>> str(UnresolvableConflictError(("a", "b"), "they start 0.620 m apart"))
    "robots 'a' and 'b' cannot be separated: they start 0.620 m apart"
    """

    def __init__(self, robots: Sequence[str], problem: str, conflict: Conflict | None = None):
        self.robots = tuple(robots)
        self.problem = problem
        self.conflict = conflict
        names = " and ".join(f"'{r}'" for r in self.robots)
        super().__init__(f"robots {names} cannot be separated: {problem}")


@dataclass(frozen=True)
class Motion:
    """What the scheduler chooses for one robot: waypoints, the wait [s] at each, and forced stops."""

    path: tuple[Point2, ...]
    waits: tuple[float, ...]
    stops: tuple[bool, ...] | None = None
    correction: str = ""
    """"" (planner's path), or "sipp" (corrected by the safe-interval search)."""

    @classmethod
    def straight(cls, path: Sequence[Point2]) -> "Motion":
        pts = tuple((float(x), float(y)) for x, y in path)
        return cls(path=pts, waits=(0.0,) * len(pts))

    def with_wait(self, k: int, extra: float) -> "Motion":
        waits = list(self.waits)
        waits[k] += extra
        return replace(self, waits=tuple(waits))


class _Stuck(Exception):
    def __init__(self, robot: str, other: str, conflict: Conflict | None, why: str):
        super().__init__(why)
        self.robot, self.other, self.conflict, self.why = robot, other, conflict, why


# ----------------------------------------------------------------------------------------------------------------
# Public entry point


def plan_fleet(world: World, *, algorithm: str | None = None, resolve: bool = True) -> FleetPlan:
    """Plan every robot with make_planner(world, algorithm), schedule it, and (resolve=True) separate the fleet.

    With resolve=False the lone schedules are returned as they are, with FleetPlan.conflicts listing their
    conflicts. Raises WorldError for a bad "schedule" section, NoPathError, UnresolvableConflictError.
    """
    settings = schedule_settings(world)
    started = time.perf_counter()
    planner = _make_planner(world, algorithm)
    results = {task.id: planner.plan(task.id, task.start, task.goal) for task in world.robots}
    planned = time.perf_counter()
    scheduler = FleetScheduler(world, settings, cspace=planner.cspace, graph=getattr(planner, "graph", None))
    base = {rid: Motion.straight(r.path) for rid, r in results.items()}
    lone = {rid: scheduler.schedule(rid, m) for rid, m in base.items()}
    lone_plans = [scheduler.robot_plan(rid, base[rid], lone[rid]) for rid in scheduler.ids]
    found = find_conflicts(lone_plans, world.robot.radius, settings.margin, vertex_window=settings.window(world.robot))
    continuous = [c for c in found if c.kind != "vertex"]
    order = priority_order(world, {rid: s.duration for rid, s in lone.items()}, settings.priority)
    order = precedence_order(world, {rid: m.path for rid, m in base.items()}, order, scheduler.allowed)
    if resolve:
        motions, orders_tried, order = scheduler.resolve(base, order)
    else:
        motions, orders_tried = base, 0
    finished = time.perf_counter()

    robots = []
    rank_of = {rid: k for k, rid in enumerate(order)}
    for rid in scheduler.ids:
        motion = motions[rid]
        sched = scheduler.schedule(rid, motion)
        result = results[rid]
        extras = {
            "travel_time_s": sched.duration, "lower_bound_s": lone[rid].duration, "waiting_s": sched.waiting,
            "turning_s": sched.turning, "waits": list(sched.waits), "waypoints": [list(p) for p in motion.path],
            "corrected": bool(motion.correction), "correction": motion.correction, "priority": rank_of[rid],
            "planning_time_s": result.planning_time_s, "obstacles_considered": result.obstacles_considered,
            "graph_nodes": result.graph_nodes, "graph_edges": result.graph_edges, "fell_back": result.fell_back,
            "clearance_m": result.clearance_m, "safety_distance_m": result.safety_distance_m, "note": result.note,
        }
        robots.append(scheduler.robot_plan(rid, motion, sched, extras=extras))
    remaining = None if resolve else found
    metrics = fleet_metrics(robots, lone, settings, world)
    metrics.update({
        "conflicts_found": len(continuous),
        "vertex_conflicts_found": len(found) - len(continuous),
        "conflicts_resolved": len(continuous) if resolve else 0,
        "conflicts_remaining": 0 if resolve else len(continuous),
        "priority_rule": settings.priority,
        "priority_order": list(order),
        "priority_orders_tried": orders_tried,
        "build_time_s": float(planner.build_time_s),
        "planning_time_s": planned - started,
        "scheduling_time_s": finished - planned,
        "total_time_s": finished - started,
    })
    return FleetPlan(world=world.name, algorithm=planner.name, robots=tuple(robots), metrics=metrics,
                     conflicts=None if remaining is None else tuple(remaining))


def fleet_metrics(robots: Sequence[RobotPlan], lone: dict[str, Schedule], settings: ScheduleSettings,
                  world: World) -> dict[str, Any]:
    """Sum of travel times, makespan, waiting and corrections, against the lower bound (each robot alone)."""
    travel = [r.times[-1] for r in robots]
    bound = [lone[r.id].duration for r in robots]
    total, makespan = float(sum(travel)), float(max(travel))
    lb_total, lb_makespan = float(sum(bound)), float(max(bound))
    return {
        "robots": len(robots),
        "sum_of_travel_times_s": total,
        "makespan_s": makespan,
        "total_waiting_s": float(sum(r.extras.get("waiting_s", 0.0) for r in robots)),
        "corrections": int(sum(1 for r in robots if r.extras.get("corrected"))),
        "lower_bound_sum_s": lb_total,
        "lower_bound_makespan_s": lb_makespan,
        "sum_ratio": total / lb_total if lb_total > 0 else 1.0,
        "makespan_ratio": makespan / lb_makespan if lb_makespan > 0 else 1.0,
        "sum_of_lengths_m": float(sum(r.length for r in robots)),
        "allowed_distance_m": settings.allowed_distance(world.robot.radius),
        "margin_m": settings.margin,
        "linearisation_error_m": float(max((r.extras.get("linearisation_error_m", 0.0) for r in robots), default=0.0)),
    }


def priority_order(world: World, durations: dict[str, float], rule: str) -> list[str]:
    """Robot ids in planning order: longest_first / shortest_first by lone travel time, or world_order; ties by world order.

    >>> from planner.world import world_from_dict
    >>> w = world_from_dict({"bounds": [0, 0, 9, 9], "obstacles": [], "robots": [
    ...     {"id": "a", "start": [1, 1], "goal": [2, 1]}, {"id": "b", "start": [1, 3], "goal": [8, 3]},
    ...     {"id": "c", "start": [1, 5], "goal": [2, 5]}]})
    >>> priority_order(w, {"a": 2.0, "b": 8.0, "c": 2.0}, "longest_first")
    ['b', 'a', 'c']
    >>> priority_order(w, {"a": 2.0, "b": 8.0, "c": 2.0}, "shortest_first")
    ['a', 'c', 'b']
    """
    index = {t.id: k for k, t in enumerate(world.robots)}
    if rule == "world_order":
        return [t.id for t in world.robots]
    sign = -1.0 if rule == "longest_first" else 1.0
    return sorted(index, key=lambda rid: (sign * durations[rid], index[rid]))


def precedence_order(world: World, paths: dict[str, Sequence[Point2]], order: Sequence[str], allowed: float) -> list[str]:
    """Adjust a priority order so parked robots do not block others: start on a path first, goal on a path last.

    A robot whose goal lies within allowed [m] of another's path is planned after it (it can wait for the
    other to pass before parking, while the reverse would need a detour); one whose start lies on another's
    path is planned before it (it leaves first instead of being run into). Constraints that would close a
    cycle are dropped; otherwise the given order decides.

    >>> from planner.world import world_from_dict
    >>> w = world_from_dict({"bounds": [0, 0, 10, 4], "obstacles": [], "robots": [
    ...     {"id": "parker", "start": [1, 3], "goal": [5, 1]}, {"id": "passer", "start": [0.5, 1], "goal": [9.5, 1]}]})
    >>> paths = {"parker": [(1, 3), (5, 1)], "passer": [(0.5, 1), (9.5, 1)]}
    >>> precedence_order(w, paths, ["parker", "passer"], 0.65)
    ['passer', 'parker']
    """
    import networkx as nx

    ids = list(order)
    rank = {rid: k for k, rid in enumerate(ids)}
    tasks = {t.id: t for t in world.robots}
    lines = [shapely.linestrings(paths[r]) if len(paths[r]) > 1 else shapely.points(paths[r][0]) for r in ids]
    dag = nx.DiGraph()
    dag.add_nodes_from(ids)
    wanted: list[tuple[int, str, str]] = []
    for key, goal_side in (("goal", True), ("start", False)):
        points = shapely.points([getattr(tasks[r], key) for r in ids])
        tree = shapely.STRtree(points)
        path_idx, point_idx = tree.query(np.asarray(lines, dtype=object), predicate="dwithin", distance=allowed)
        for a, b in zip(path_idx.tolist(), point_idx.tolist()):
            if a == b:
                continue
            mover, parker = ids[a], ids[b]
            edge = (mover, parker) if goal_side else (parker, mover)
            wanted.append((min(rank[mover], rank[parker]), *edge))
    for _, u, v in sorted(wanted):
        if not dag.has_edge(u, v) and not nx.has_path(dag, v, u):
            dag.add_edge(u, v)
    return list(nx.lexicographical_topological_sort(dag, key=lambda r: rank[r]))


def _make_planner(world: World, algorithm: str | None):
    """make_planner, tolerating variants whose modules have not landed yet when another one is asked for."""
    from planner.base import PLANNERS, make_planner

    try:
        return make_planner(world, algorithm)
    except ModuleNotFoundError:
        import planner.vg  # noqa: F401  (registers "vg")

        name = algorithm or world.planner.algorithm
        if name not in PLANNERS:
            raise
        return PLANNERS[name](world)


# ----------------------------------------------------------------------------------------------------------------
# The scheduler


class FleetScheduler:
    """Schedules and separates one world's fleet; holds the robot model, settings and the correction roadmap."""

    def __init__(self, world: World, settings: ScheduleSettings, *, cspace: ConfigurationSpace | None = None,
                 graph: Any = None):
        self.world = world
        self.settings = settings
        self.model = world.robot
        self.tasks: dict[str, RobotTask] = {t.id: t for t in world.robots}
        self.ids = [t.id for t in world.robots]
        self.allowed = settings.allowed_distance(world.robot.radius)
        self._cspace = cspace
        self._graph = graph
        self._roadmaps: dict[int, "Roadmap"] = {}
        self.stuck: list[_Stuck] = []

    # -- schedules --------------------------------------------------------------------------------------------

    def schedule(self, rid: str, motion: Motion) -> Schedule:
        return timed_path(motion.path, self.model, self.settings, waits=motion.waits, stops=motion.stops,
                          start_heading=self.tasks[rid].start_heading)

    def robot_plan(self, rid: str, motion: Motion, sched: Schedule | None = None, *,
                   extras: dict[str, Any] | None = None) -> RobotPlan:
        sched = sched or self.schedule(rid, motion)
        data = {"vertex_of": list(sched.vertex_of), "linearisation_error_m": sched.error}
        data.update(extras or {})
        return RobotPlan(id=rid, path=sched.points, times=sched.times, length=path_length(motion.path),
                         start_heading=self.tasks[rid].start_heading, extras=data)

    # -- resolution -------------------------------------------------------------------------------------------

    def resolve(self, base: dict[str, Motion], order: Sequence[str]) -> tuple[dict[str, Motion], int, list[str]]:
        """Conflict-free motions for every robot; (motions, orders tried, the order that worked)."""
        self._check_ends()
        tried: list[tuple[str, ...]] = []
        order = list(order)
        last: _Stuck | None = None
        while len(tried) < self.settings.max_orders:
            tried.append(tuple(order))
            try:
                return self._run(base, order), len(tried), order
            except _Stuck as stuck:
                last = stuck
                self.stuck.append(stuck)
                log.info("order %d: robot %s stuck behind %s (%s)", len(tried), stuck.robot, stuck.other, stuck.why)
                order = [stuck.robot] + [r for r in order if r != stuck.robot]
                if tuple(order) in tried:
                    # the stuck robot is first already: try it just behind the one it conflicts with
                    order = [r for r in order if r != stuck.other]
                    order.insert(0, stuck.other)
                    if tuple(order) in tried:
                        break
        assert last is not None
        raise UnresolvableConflictError((last.robot, last.other), f"{last.why} (after {len(tried)} priority orders)",
                                        last.conflict)

    def _check_ends(self) -> None:
        """Robots that start or end closer than allowed can never be separated: say so up front."""
        tasks = list(self.tasks.values())
        for key, verb in (("start", "start"), ("goal", "end")):
            pts = np.asarray([getattr(t, key) for t in tasks], dtype=float)
            for i in range(len(tasks)):
                d = np.linalg.norm(pts[i + 1:] - pts[i], axis=1)
                for k in np.nonzero(d < self.allowed - 1e-9)[0]:
                    j = i + 1 + int(k)
                    raise UnresolvableConflictError(
                        (tasks[i].id, tasks[j].id),
                        f"they {verb} {float(d[k]):.3f} m apart, closer than the allowed {self.allowed:g} m "
                        f"(2 x radius + schedule.margin)")

    def _run(self, base: dict[str, Motion], order: Sequence[str]) -> dict[str, Motion]:
        traffic = Traffic(self.allowed)
        out: dict[str, Motion] = {}
        for rid in order:
            motion = self._fit(rid, base[rid], traffic)
            out[rid] = motion
            traffic.add(self.robot_plan(rid, motion))
        return out

    def _fit(self, rid: str, motion: Motion, traffic: Traffic) -> Motion:
        fitted, blocker = self._wait_out(rid, motion, traffic)
        if fitted is not None:
            return fitted
        log.debug("robot %s: waiting cannot clear %s", rid, blocker)
        if self.settings.corrections:
            corrected = self._sipp(rid, motion, traffic)
            if corrected is not None:
                fitted, _ = self._wait_out(rid, corrected, traffic)
                if fitted is not None:
                    return fitted
        assert blocker is not None
        other = blocker.robot_b if blocker.robot_a == rid else blocker.robot_a
        where = f"({blocker.place[0]:.2f}, {blocker.place[1]:.2f})"
        raise _Stuck(rid, other, blocker, f"{blocker.kind} conflict at {where} from t = {blocker.t_start:.2f} s"
                                          f" (closest {blocker.min_distance:.3f} m of {self.allowed:g} m)")

    def _wait_out(self, rid: str, motion: Motion, traffic: Traffic) -> tuple[Motion | None, Conflict | None]:
        """Insert waits until the robot is clear of the traffic; (motion, None) or (None, the conflict that stays)."""
        for _ in range(MAX_WAIT_ROUNDS):
            sched = self.schedule(rid, motion)
            found = traffic.conflicts(self.robot_plan(rid, motion, sched))
            if not found:
                return motion, None
            c = found[0]
            other = c.robot_b if c.robot_a == rid else c.robot_a
            if (c.kind == "goal" and c.parked == other) or (c.kind == "start" and c.parked == rid):
                return None, c  # waiting cannot help: the other stays for ever, or this one should have left already
            k = wait_vertex(sched, c.t_start)
            if k is None:
                return None, c
            if c.parked == rid and c.kind == "waiting":
                k -= 1  # standing longer where it is run into cannot help: arrive there later
            budget = self.settings.max_wait - sum(motion.waits)
            for vertex in range(k, max(-1, k - WAIT_VERTICES_TRIED), -1):
                delay = self._shortest_delay(rid, motion, vertex, other, traffic, budget, c.t_end)
                if delay is not None:
                    motion = motion.with_wait(vertex, delay)
                    break
            else:
                return None, c
        return None, c

    def _shortest_delay(self, rid: str, motion: Motion, k: int, other: str, traffic: Traffic,
                        budget: float, until: float) -> float | None:
        """Shortest extra wait [s] at waypoint k (within budget) that clears rid from other until the encounter
        (ending at until [s]) has passed: no conflict with other starting before until + the wait."""

        def clear(delay: float) -> bool:
            m = motion.with_wait(k, delay)
            found = traffic.conflicts(self.robot_plan(rid, m), only=other)
            return not any(c.t_start < until + delay for c in found)

        if budget <= 0:
            return None
        lo, hi, delay = 0.0, None, min(FIRST_DELAY, budget)
        while True:
            if clear(delay):
                hi = delay
                break
            lo = delay
            if delay >= budget:
                return None
            delay = min(2.0 * delay, budget)
        while hi - lo > self.settings.wait_tolerance:
            mid = 0.5 * (lo + hi)
            if clear(mid):
                hi = mid
            else:
                lo = mid
        return hi

    # -- path correction (SIPP) -------------------------------------------------------------------------------

    def _roadmap(self, rid: str) -> "Roadmap | None":
        task = self.tasks[rid]
        candidates = []
        if self._cspace is not None:
            candidates.append(self._cspace)
        candidates.append(None)  # the plain radius configuration space, built on demand
        for cs in candidates:
            key = id(cs)
            if key not in self._roadmaps:
                if cs is None:
                    cs = ConfigurationSpace.build(self.world.bounds, self.world.obstacle_polygons(), self.model.radius)
                    graph = None
                else:
                    graph = self._graph
                self._roadmaps[key] = Roadmap.build(cs, graph)
            roadmap = self._roadmaps[key]
            if roadmap.cspace.point_free(task.start) and roadmap.cspace.point_free(task.goal):
                return roadmap
        return None

    def _sipp(self, rid: str, motion: Motion, traffic: Traffic) -> Motion | None:
        """A corrected motion around the committed robots, or None."""
        roadmap = self._roadmap(rid)
        if roadmap is None:
            return None
        pieces = traffic.pieces
        goals = pieces.p0[pieces.state == GOAL]
        if len(goals):
            near = shapely.distance(shapely.linestrings(motion.path) if len(motion.path) > 1 else shapely.points(motion.path[0]),
                                    shapely.points(goals))
            goals = goals[near <= DETOUR_REACH + self.allowed]
        search = SafeIntervalSearch(roadmap, traffic, self.model, self.settings, self.tasks[rid], detour_around=goals)
        return search.run()


def wait_vertex(sched: Schedule, t: float) -> int | None:
    """The waypoint to wait at so as to be later at time t [s]: the last one reached before t, never the goal."""
    n_way = max(sched.vertex_of) + 1
    if n_way < 2:
        return None
    last = 0
    for p, (tp, v) in enumerate(zip(sched.times, sched.vertex_of)):
        if tp > t + 1e-12:
            break
        if v >= 0:
            last = v
    return min(last, n_way - 2)


# ----------------------------------------------------------------------------------------------------------------
# Safe-interval path planning on the visibility roadmap


class Roadmap:
    """The visibility roadmap used for corrections: the reduced visibility graph plus waiting spots."""

    def __init__(self, cspace: ConfigurationSpace, points: np.ndarray, adjacency: list[list[tuple[int, float]]]):
        self.cspace = cspace
        self.points = points
        self.adjacency = adjacency

    @classmethod
    def build(cls, cspace: ConfigurationSpace, graph: Any = None) -> "Roadmap":
        """Corners and tangent edges of the visibility graph, plus every free-region vertex, linked by sight."""
        from planner.visibility import VisibilityGraph

        if graph is None or getattr(graph, "cspace", None) is not cspace:
            graph = VisibilityGraph(cspace)
        g = graph.graph
        corner_ids = [n for n in g.nodes if isinstance(n, (int, np.integer))]
        index = {n: k for k, n in enumerate(corner_ids)}
        points = [g.nodes[n]["pos"] for n in corner_ids]
        adjacency: list[list[tuple[int, float]]] = [[] for _ in corner_ids]
        for u, v, w in g.edges(data="weight"):
            if u in index and v in index:
                adjacency[index[u]].append((index[v], float(w)))
                adjacency[index[v]].append((index[u], float(w)))
        roadmap = cls(cspace, np.asarray(points, dtype=float).reshape(-1, 2), adjacency)
        roadmap.add_points(free_region_vertices(cspace))
        return roadmap

    def add_points(self, new: np.ndarray) -> list[int]:
        """Add points (deduplicated, free only), linked to every node they see; returns their node ids."""
        new = np.asarray(new, dtype=float).reshape(-1, 2)
        if not len(new):
            return []
        keep = self.cspace.points_free(new)
        new = new[keep]
        ids: list[int] = []
        existing = {(round(x, 9), round(y, 9)): k for k, (x, y) in enumerate(self.points.tolist())}
        fresh = []
        for p in new.tolist():
            key = (round(p[0], 9), round(p[1], 9))
            if key in existing:
                ids.append(existing[key])
            else:
                existing[key] = len(self.points) + len(fresh)
                ids.append(existing[key])
                fresh.append(p)
        if not fresh:
            return ids
        start = len(self.points)
        self.points = np.concatenate([self.points, np.asarray(fresh)])
        self.adjacency.extend([] for _ in fresh)
        n = len(self.points)
        a_idx, b_idx = np.meshgrid(np.arange(start, n), np.arange(n), indexing="ij")
        a_idx, b_idx = a_idx.ravel(), b_idx.ravel()
        keep = (b_idx < start) | (b_idx > a_idx)
        a_idx, b_idx = a_idx[keep], b_idx[keep]
        free = self.cspace.segments_free(self.points[a_idx], self.points[b_idx])
        a_idx, b_idx = a_idx[free], b_idx[free]
        lengths = np.linalg.norm(self.points[a_idx] - self.points[b_idx], axis=1)
        for a, b, w in zip(a_idx.tolist(), b_idx.tolist(), lengths.tolist()):
            if w > 0:
                self.adjacency[a].append((b, w))
                self.adjacency[b].append((a, w))
        return ids

    def copy(self) -> "Roadmap":
        return Roadmap(self.cspace, self.points.copy(), [list(a) for a in self.adjacency])


def free_region_vertices(cspace: ConfigurationSpace) -> np.ndarray:
    """Every vertex of the free region's rings (convex and concave): where a robot can step aside and wait."""
    from planner.geometry import polygon_parts

    pts = []
    for part in polygon_parts(cspace.free):
        for ring in [part.exterior, *part.interiors]:
            pts.append(np.asarray(ring.coords)[:-1])
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def detour_nodes(centres: np.ndarray, allowed: float) -> np.ndarray:
    """Octagon corners around each centre whose sides all keep allowed [m] from it (circumradius allowed / cos(pi/8))."""
    if not len(centres):
        return np.zeros((0, 2))
    radius = (allowed + 1e-3) / math.cos(math.pi / 8)
    ang = np.arange(8) * math.pi / 4 + math.pi / 8
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1) * radius
    return (np.asarray(centres, dtype=float)[:, None, :] + ring[None, :, :]).reshape(-1, 2)


class SafeIntervalSearch:
    """SIPP for one robot: A* over (roadmap node, safe interval) states with arrival time as cost.

    Moves are rest-to-rest straight drives with a turn in place before each, timed exactly as
    planner.schedule times them, and checked against the committed robots by the analytic conflict test;
    departures are scanned forward and bisected to ``wait_tolerance`` where an edge is blocked at first.
    The incoming heading rides along with each state (turn times depend on it), so the earliest-arrival
    pruning per (node, interval) is a heuristic; the result is checked again by the caller.
    """

    def __init__(self, roadmap: Roadmap, traffic: Traffic, model, settings: ScheduleSettings, task: RobotTask,
                 *, detour_around: np.ndarray):
        self.traffic = traffic
        self.model = model
        self.settings = settings
        self.task = task
        self.roadmap = roadmap.copy()
        centres = np.asarray(detour_around, dtype=float).reshape(-1, 2)
        ids = self.roadmap.add_points(np.concatenate([np.asarray([task.start, task.goal], dtype=float),
                                                      detour_nodes(centres, traffic.allowed)]))
        self.start, self.goal = ids[0], ids[1]
        self._intervals: dict[int, list[tuple[float, float]]] = {}
        self._edges: dict[tuple[int, int], tuple[tuple[Point2, ...], tuple[float, ...], np.ndarray]] = {}
        self.expansions = 0
        ends = traffic.pieces.t0[np.isfinite(traffic.pieces.t0)]
        self.horizon = float(ends.max()) if len(ends) else 0.0

    def intervals(self, node: int) -> list[tuple[float, float]]:
        """Safe intervals [s] of a node over [0, inf)."""
        if node not in self._intervals:
            unsafe = self.traffic.unsafe_windows(tuple(self.roadmap.points[node]))
            safe, t = [], 0.0
            for w0, w1 in unsafe:
                if w1 < t:
                    continue
                if w0 > t:
                    safe.append((t, w0))
                t = max(t, w1)
                if not math.isfinite(t):
                    break
            if math.isfinite(t):
                safe.append((t, math.inf))
            self._intervals[node] = safe
        return self._intervals[node]

    def _edge(self, u: int, v: int) -> tuple[tuple[Point2, ...], tuple[float, ...], np.ndarray]:
        """Points and times (from departure) of the rest-to-rest drive u -> v, ramp breakpoints included,
        and the committed pieces near it."""
        if (u, v) not in self._edges:
            a, b = self.roadmap.points[u], self.roadmap.points[v]
            length = float(np.linalg.norm(b - a))
            marks = ramp_breakpoints(length, self.model.max_speed, self.model.max_acceleration, self.settings.ramp_pieces)
            pts = [tuple(map(float, a))] + [tuple(map(float, a + (b - a) * s / length)) for s, _ in marks] + [tuple(map(float, b))]
            times = [0.0] + [t for _, t in marks] + [move_duration(tuple(a), tuple(b), self.model)]
            self._edges[(u, v)] = (tuple(pts), tuple(times), self.traffic.near([pts[0], pts[-1]]))
        return self._edges[(u, v)]

    def _free(self, u: int, v: int, depart: float) -> bool:
        pts, times, near = self._edge(u, v)
        return self.traffic.motion_free(pts, [depart + t for t in times], near=near)

    def _earliest_departure(self, u: int, v: int, lo: float, hi: float) -> float | None:
        if self._free(u, v, lo):
            return lo
        hi = min(hi, max(lo, self.horizon) + 1e-6)
        prev, t, step = lo, lo, SIPP_STEP
        for _ in range(SIPP_MAX_TRIES):
            if t >= hi:
                break
            t = min(t + step, hi)
            if self._free(u, v, t):
                while t - prev > max(self.settings.wait_tolerance, SIPP_TOLERANCE):
                    mid = 0.5 * (prev + t)
                    if self._free(u, v, mid):
                        t = mid
                    else:
                        prev = mid
                return t
            prev = t
            step *= 1.5
        return None

    def run(self) -> Motion | None:
        """The corrected motion, or None when no safe route exists on the roadmap."""
        pts = self.roadmap.points
        start_safe = self.intervals(self.start)
        if not start_safe or start_safe[0][0] > 0.0:
            return None
        goal_xy = pts[self.goal]
        vmax = self.model.max_speed

        def h(node: int) -> float:
            return float(np.linalg.norm(pts[node] - goal_xy)) / vmax

        counter = itertools.count()
        # state: (node, safe interval index); heap entry: (f, arrival, tie, node, interval, heading, parent, departure)
        best: dict[tuple[int, int], float] = {(self.start, 0): 0.0}
        parent: dict[tuple[int, int], tuple[tuple[int, int] | None, float, float]] = {}
        heap = [(h(self.start), 0.0, next(counter), self.start, 0, self.task.start_heading, None, 0.0)]
        closed: set[tuple[int, int]] = set()
        while heap and self.expansions < SIPP_MAX_EXPANSIONS:
            _, arrival, _, node, iv, heading, from_key, departed = heapq.heappop(heap)
            key = (node, iv)
            if key in closed:
                continue
            closed.add(key)
            parent[key] = (from_key, arrival, departed)
            self.expansions += 1
            end = self.intervals(node)[iv][1]
            if node == self.goal and not math.isfinite(end):
                return self._motion(key, parent)
            for nbr, length in self.roadmap.adjacency[node]:
                d = pts[nbr] - pts[node]
                out = math.atan2(float(d[1]), float(d[0]))
                turn = 0.0
                if self.settings.turn_in_place and heading is not None:
                    turn = turn_duration(wrap_angle(out - heading), self.model)
                duration = move_duration(tuple(pts[node]), tuple(pts[nbr]), self.model)
                for j, (s, e) in enumerate(self.intervals(nbr)):
                    lo = max(arrival + turn, s - duration)
                    hi = min(end, e - duration)
                    if s - duration > end:
                        break
                    if lo > hi or (nbr, j) in closed:
                        continue
                    depart = self._earliest_departure(node, nbr, lo, hi)
                    if depart is None:
                        continue
                    arrive = depart + duration
                    if arrive < best.get((nbr, j), math.inf) - 1e-12:
                        best[(nbr, j)] = arrive
                        heapq.heappush(heap, (arrive + h(nbr), arrive, next(counter), nbr, j, out, key, depart))
        return None

    def _motion(self, key: tuple[int, int] | None, parent: dict) -> Motion:
        """Waypoints and waits from the chain of states ending at key."""
        chain = []  # (node, arrival, departure from the previous state)
        while key is not None:
            from_key, arrival, departed = parent[key]
            chain.append((key[0], arrival, departed))
            key = from_key
        chain.reverse()
        pts = self.roadmap.points
        path = [tuple(map(float, pts[node])) for node, _, _ in chain]
        waits = [0.0] * len(chain)
        headings_in: list[float | None] = [self.task.start_heading]
        for idx in range(1, len(chain)):
            d = pts[chain[idx][0]] - pts[chain[idx - 1][0]]
            headings_in.append(math.atan2(float(d[1]), float(d[0])))
        for idx in range(len(chain) - 1):
            arrival = chain[idx][1]
            depart = chain[idx + 1][2]
            out = headings_in[idx + 1]
            turn = 0.0
            if self.settings.turn_in_place and headings_in[idx] is not None:
                turn = turn_duration(wrap_angle(out - headings_in[idx]), self.model)
            waits[idx] = max(0.0, depart - arrival - turn)
        return Motion(path=tuple(path), waits=tuple(waits), stops=(True,) * len(path), correction="sipp")
