"""Fleet planning: a path per robot, its schedule, and a conflict-free fleet by safe-interval path planning.

Prioritised planning in continuous time. Robots are taken one by one in a priority order (documented rule:
``schedule.priority``, default shortest lone travel time first, ties by world order, then adjusted so that a
robot whose start lies on another's path goes first and one whose goal lies on another's path goes last).
Each robot gets its earliest-arriving motion around the robots already committed from a safe-interval path
planning search (SIPP, Phillips and Likhachev 2011; planner.fleet.sipp) over the visibility roadmap of the
planner's configuration space, extended with the robot's own planner path, waiting spots (every vertex of the
free region, e.g. the back of a side pocket) and detour nodes around committed robots' goals: it waits only
where it must, and only takes another route where that arrives earlier. A motion that drives exactly the
planner path keeps the planner's waypoints (waits only); any other is a correction (``"sipp"``). Every
motion is checked again by the exact analytic test (planner.fleet.conflicts) before it is committed.

A robot that cannot be fitted moves just before the committed robot that blocks it (or to the front) and the
fleet is planned again from there, up to ``max_orders`` orders; then UnresolvableConflictError names the
robots.

The conflict-free fleet is then improved by a local search (large neighbourhood search, after MAPF-LNS, Li et
al. 2021) for ``schedule.improve_iterations`` iterations: the most delayed robot and the robots its fastest
lone motion runs into are re-planned, the delayed one first, and the change is kept only when their sum of
travel times drops. Iteration counts, not the clock, decide, so the same input gives the same plan.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import shapely

from planner.errors import PlanningError
from planner.fleet.conflicts import PieceState, find_conflicts
from planner.fleet.schedule import Schedule, ScheduleSettings, schedule_settings, timed_path
from planner.fleet.roadmap import Roadmap, detour_nodes
from planner.fleet.sipp import MAX_EXPANSIONS, SafeIntervalPlanner, TimedRoute
from planner.fleet.traffic import Traffic
from planner.geometry import ConfigurationSpace, Point2, path_length
from planner.paths import make_planner
from planner.plan import Conflict, FleetPlan, RobotPlan
from planner.world import RobotTask, World

log = logging.getLogger(__name__)

#: Repair only (a searched motion failing the exact check): delay rounds before giving up.
MAX_WAIT_ROUNDS = 40
#: Repair: waypoints tried, from the last one before the conflict backwards, for a wait that clears it.
WAIT_VERTICES_TRIED = 3
#: Repair: first trial delay [s] of the shortest-wait search (then doubled until the conflict clears).
FIRST_DELAY = 0.25
#: Detour nodes are placed around committed goals within allowed + this distance [m] of the robot's own path.
DETOUR_REACH = 0.3
#: Local search: robots re-planned together (the delayed one and those its lone motion runs into).
LNS_GROUP = 6
#: Local search: robots delayed less than this [s] over their lower bound are not worth a group.
LNS_MIN_DELAY = 0.05
#: Local search: a change is kept only when the sum of travel times drops by more than this [s].
LNS_MIN_GAIN = 1e-6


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
    def straight(cls, path: Sequence[Point2]) -> Motion:
        pts = tuple((float(x), float(y)) for x, y in path)
        return cls(path=pts, waits=(0.0,) * len(pts))

    def with_wait(self, k: int, extra: float) -> Motion:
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
    planner = make_planner(world, algorithm)
    results = {task.id: planner.plan(task.id, task.start, task.goal) for task in world.robots}
    planned = time.perf_counter()
    scheduler = FleetScheduler(world, settings, cspace=planner.cspace, graph=getattr(planner, "graph", None))
    base = {rid: Motion.straight(r.path) for rid, r in results.items()}
    lone = {rid: scheduler.schedule(rid, m) for rid, m in base.items()}
    lone_plans = [scheduler.robot_plan(rid, base[rid], lone[rid]) for rid in scheduler.ids]
    bound = scheduler.lower_bounds(base, {rid: s.duration for rid, s in lone.items()})
    found = find_conflicts(lone_plans, world.robot.radius, settings.margin, vertex_window=settings.window(world.robot))
    continuous = [c for c in found if c.kind != "vertex"]
    order = priority_order(world, {rid: s.duration for rid, s in lone.items()}, settings.priority)
    order = precedence_order(world, {rid: m.path for rid, m in base.items()}, order, scheduler.allowed)
    if resolve:
        motions, orders_tried, order = scheduler.resolve(base, order, bounds=bound)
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
            "travel_time_s": sched.duration, "lower_bound_s": bound[rid],
            "planner_path_time_s": lone[rid].duration, "waiting_s": sched.waiting,
            "turning_s": sched.turning, "waits": list(sched.waits), "waypoints": [list(p) for p in motion.path],
            "corrected": bool(motion.correction), "correction": motion.correction, "priority": rank_of[rid],
            "planning_time_s": result.planning_time_s, "obstacles_considered": result.obstacles_considered,
            "graph_nodes": result.graph_nodes, "graph_edges": result.graph_edges, "fell_back": result.fell_back,
            "clearance_m": result.clearance_m, "safety_distance_m": result.safety_distance_m, "note": result.note,
        }
        robots.append(scheduler.robot_plan(rid, motion, sched, extras=extras))
    remaining = None if resolve else found
    metrics = fleet_metrics(robots, bound, settings, world)
    metrics["planner_path_sum_s"] = float(sum(s.duration for s in lone.values()))
    metrics.update({
        "conflicts_found": len(continuous),
        "vertex_conflicts_found": len(found) - len(continuous),
        "conflicts_resolved": len(continuous) if resolve else 0,
        "conflicts_remaining": 0 if resolve else len(continuous),
        "priority_rule": settings.priority,
        "priority_order": list(order),
        "priority_orders_tried": orders_tried,
        "improve_iterations": scheduler.iterations_run,
        "improvements": scheduler.improvements,
        "build_time_s": float(planner.build_time_s),
        "planning_time_s": planned - started,
        "scheduling_time_s": finished - planned,
        "total_time_s": finished - started,
    })
    return FleetPlan(world=world.name, algorithm=planner.name, robots=tuple(robots), metrics=metrics,
                     conflicts=None if remaining is None else tuple(remaining), schedule=settings)


def fleet_metrics(robots: Sequence[RobotPlan], lower: dict[str, float], settings: ScheduleSettings,
                  world: World) -> dict[str, Any]:
    """Sum of travel times, makespan, waiting and corrections, against the lower bound lower [s] per robot."""
    travel = [r.times[-1] for r in robots]
    bound = [lower[r.id] for r in robots]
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


# ----------------------------------------------------------------------------------------------------------------
# The scheduler


class FleetScheduler:
    """Schedules and separates one world's fleet; holds the robot model, settings and the search roadmap."""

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
        self._roadmap_spaces: list[ConfigurationSpace] = []
        self._roadmap_order: list[Roadmap | None] = []
        self._traffic = Traffic(self.allowed)
        self._planners: dict[int, SafeIntervalPlanner] = {}
        self.stuck: list[_Stuck] = []
        self.fastest: dict[str, Motion] = {}
        """Each robot's fastest lone motion on the roadmap (filled by lower_bounds; seeds the local search)."""
        self.improvements = 0
        self.iterations_run = 0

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

    def lower_bounds(self, base: dict[str, Motion], lone: dict[str, float]) -> dict[str, float]:
        """Each robot alone [s]: the faster of its planner path (lone [s]) and its fastest route on the roadmap
        (which may turn less than the shortest path)."""
        empty = Traffic(self.allowed)
        planners: dict[int, SafeIntervalPlanner] = {}
        out = {}
        for rid in self.ids:
            fastest = self._sipp(rid, base[rid], empty, planners)
            alone = self.schedule(rid, fastest).duration if fastest is not None else math.inf
            self.fastest[rid] = fastest if fastest is not None and alone <= lone[rid] else base[rid]
            out[rid] = float(min(lone[rid], alone))
        return out

    # -- resolution -------------------------------------------------------------------------------------------

    def resolve(self, base: dict[str, Motion], order: Sequence[str], *,
                bounds: dict[str, float] | None = None) -> tuple[dict[str, Motion], int, list[str]]:
        """Conflict-free motions for every robot; (motions, orders tried, the order that worked).

        A robot that cannot be fitted is moved just before the committed robot that blocks it (or to the
        front) and the fleet is planned again from there; the robots before that point keep their motions.
        With bounds (each robot's lower bound [s], from lower_bounds) the result is then improved by the local
        search (improve), up to settings.improve_iterations; the order returned is then the order in which the
        final motions were last planned.
        """
        motions, tried, order = self._prioritised(base, order)
        if bounds is not None and self.settings.improve_iterations > 0:
            motions, order = self.improve(base, motions, order, bounds)
        return motions, tried, order

    def _prioritised(self, base: dict[str, Motion], order: Sequence[str]) -> tuple[dict[str, Motion], int, list[str]]:
        self._check_ends()
        tried: list[tuple[str, ...]] = []
        order = list(order)
        memo: dict[tuple[str, ...], Motion] = {}
        last: _Stuck | None = None
        while len(tried) < self.settings.max_orders:
            tried.append(tuple(order))
            try:
                return self._run(base, order, memo), len(tried), order
            except _Stuck as stuck:
                last = stuck
                self.stuck.append(stuck)
                log.info("order %d: robot %s stuck behind %s (%s)", len(tried), stuck.robot, stuck.other, stuck.why)
                rest = [r for r in order if r != stuck.robot]
                candidates = []
                if stuck.other in rest:  # just before the robot that blocks it
                    k = rest.index(stuck.other)
                    candidates.append(rest[:k] + [stuck.robot] + rest[k:])
                candidates.append([stuck.robot] + rest)  # to the front
                if stuck.other in rest:  # first already: just behind the one it conflicts with, that one first
                    others = [r for r in rest if r != stuck.other]
                    candidates.append([stuck.other, stuck.robot] + others)
                fresh = [c for c in candidates if tuple(c) not in tried]
                if not fresh:
                    break
                order = fresh[0]
        assert last is not None
        raise UnresolvableConflictError((last.robot, last.other), f"{last.why} (after {len(tried)} priority orders)",
                                        last.conflict)

    def improve(self, base: dict[str, Motion], motions: dict[str, Motion], order: Sequence[str],
                bounds: dict[str, float]) -> tuple[dict[str, Motion], list[str]]:
        """Large neighbourhood search (after MAPF-LNS, Li et al. 2021) on a conflict-free fleet; (motions, order).

        Each iteration takes the robot with the largest delay over its lower bound (not yet tried with the
        same group) and the committed robots its fastest lone motion runs into (up to LNS_GROUP in all, the
        earliest encounters first), and re-plans that group against everyone else: the delayed robot first,
        then the others in their current order. The change is kept only when the group's sum of travel times
        drops (so the fleet's does: the others are untouched) and every robot fits. settings.improve_iterations
        groups are tried at most: an iteration count, so the result is deterministic.
        """
        motions, order = dict(motions), list(order)
        plans = {rid: self.robot_plan(rid, motions[rid]) for rid in self.ids}
        index = {rid: k for k, rid in enumerate(self.ids)}
        traffic = self._traffic  # every robot committed; a group is hidden while it is re-planned
        slot = {rid: k for k, rid in enumerate(traffic.ids)}
        tried: set[tuple[str, frozenset[str]]] = set()
        for _ in range(self.settings.improve_iterations):
            delays = sorted((-(plans[r].times[-1] - bounds[r]), index[r], r) for r in self.ids)
            group = None
            for neg, _, rid in delays:
                if -neg <= LNS_MIN_DELAY:
                    break
                group = self._neighbourhood(rid, traffic, order)
                if (rid, frozenset(group)) not in tried:
                    break
                group = None
            if group is None:
                break
            tried.add((group[0], frozenset(group)))
            self.iterations_run += 1
            old_sum = sum(plans[r].times[-1] for r in group)
            old = [slot[r] for r in group]
            traffic.hide(old)
            new, added = self._replan(base, group, traffic, bounds, old_sum - LNS_MIN_GAIN)
            if new is None:
                traffic.hide(added)
                traffic.show(old)
                continue
            new_sum = sum(p.times[-1] for p in new[1].values())
            log.info("local search: %s re-planned, sum %.2f s -> %.2f s", group, old_sum, new_sum)
            motions.update(new[0])
            plans.update(new[1])
            slot.update(zip(group, added))
            order = [r for r in order if r not in group] + list(group)
            self.improvements += 1
        return motions, order

    def _neighbourhood(self, rid: str, traffic: Traffic, order: Sequence[str]) -> list[str]:
        """rid and the robots its fastest lone motion runs into (earliest first), up to LNS_GROUP robots."""
        task = self.tasks[rid]
        lone = self.fastest.get(rid) or Motion.straight([task.start, task.goal])
        group = [rid]
        for c in traffic.conflicts(self.robot_plan(rid, lone)):
            other = c.robot_b if c.robot_a == rid else c.robot_a
            if c.robot_a == c.robot_b or other in group:
                continue  # its own committed trajectory
            group.append(other)
            if len(group) >= LNS_GROUP:
                break
        rank = {r: k for k, r in enumerate(order)}
        return [rid] + sorted(group[1:], key=lambda r: rank[r])

    def _replan(self, base: dict[str, Motion], group: Sequence[str], traffic: Traffic, bounds: dict[str, float],
                budget: float) -> tuple[tuple[dict[str, Motion], dict[str, RobotPlan]] | None, list[int]]:
        """The group (hidden in traffic) planned one by one, in the given order, against every other robot and
        committed; ((motions, plans) or None, the traffic indices added). None when one does not fit or the
        group's sum of travel times cannot stay under budget [s]: each search is bounded by what the budget
        leaves after the robots planned so far and the lower bounds of the rest."""
        motions: dict[str, Motion] = {}
        out: dict[str, RobotPlan] = {}
        added: list[int] = []
        for k, rid in enumerate(group):
            left = budget - sum(p.times[-1] for p in out.values()) - sum(bounds[r] for r in group[k + 1:])
            if left < bounds[rid]:
                return None, added
            try:
                motions[rid] = self._fit(rid, base[rid], traffic, self._planners, max_arrival=left)
            except _Stuck:
                return None, added
            out[rid] = self.robot_plan(rid, motions[rid])
            if out[rid].times[-1] > left:
                return None, added
            added.append(traffic.add(out[rid]))
        return (motions, out), added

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

    def _run(self, base: dict[str, Motion], order: Sequence[str], memo: dict[tuple[str, ...], Motion]) -> dict[str, Motion]:
        """Fit the robots one by one in order; memo holds the motion fitted after each order prefix."""
        traffic = Traffic(self.allowed)
        planners: dict[int, SafeIntervalPlanner] = {}
        out: dict[str, Motion] = {}
        for k, rid in enumerate(order):
            prefix = tuple(order[:k + 1])
            if prefix not in memo:
                memo[prefix] = self._fit(rid, base[rid], traffic, planners)
            out[rid] = memo[prefix]
            traffic.add(self.robot_plan(rid, out[rid]))
        self._traffic, self._planners = traffic, planners  # kept for the local search (its caches too)
        return out

    def _fit(self, rid: str, motion: Motion, traffic: Traffic, planners: dict[int, SafeIntervalPlanner], *,
             max_arrival: float = math.inf, max_expansions: int = MAX_EXPANSIONS) -> Motion:
        """The robot's earliest-arriving motion around the committed ones (SIPP), checked by the exact test.

        max_arrival [s]: the search gives up on routes arriving later (the local search's bound)."""
        fitted = self._sipp(rid, motion, traffic, planners, max_arrival=max_arrival, max_expansions=max_expansions)
        if fitted is not None:
            if not traffic.conflicts(self.robot_plan(rid, fitted)):
                return fitted
            log.warning("robot %s: the searched motion fails the exact check; repairing it with waits", rid)
            fitted, _ = self._wait_out(rid, fitted, traffic)
            if fitted is not None:
                return fitted
        found = traffic.conflicts(self.robot_plan(rid, motion))
        if not found:
            return motion  # e.g. every searched route waited longer than max_wait, but the planner path is clear
        parked = [c for c in found if c.kind == "goal" and c.parked != rid]
        blocker = (parked or found)[0]
        other = blocker.robot_b if blocker.robot_a == rid else blocker.robot_a
        where = f"({blocker.place[0]:.2f}, {blocker.place[1]:.2f})"
        raise _Stuck(rid, other, blocker, f"{blocker.kind} conflict at {where} from t = {blocker.t_start:.2f} s"
                                          f" (closest {blocker.min_distance:.3f} m of {self.allowed:g} m)")

    def _wait_out(self, rid: str, motion: Motion, traffic: Traffic) -> tuple[Motion | None, Conflict | None]:
        """Insert waits until the robot is clear of the traffic; (motion, None) or (None, the conflict that stays).

        Only a repair, for a searched motion that fails the exact check by a rounding hair.
        """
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

    # -- safe-interval path planning ---------------------------------------------------------------------------

    def _roadmaps_in_order(self) -> Iterator[Roadmap]:
        """Roadmaps to search, most clearance first: the planner's own (OCA: radius + D_s), then, where that is
        more than the radius, one halfway to it and one a quarter of the way, then the plain radius one. Built
        once, on first use.

        A fleet may need the extra room of a smaller clearance (passing a robot parked in an aisle), but a route
        at the bare radius grazes obstacles in physics, so the halfway roadmap is tried before it."""
        if not self._roadmap_order:
            radius = self.model.radius
            spaces = [self._cspace] if self._cspace is not None else []
            top = self._cspace.clearance if self._cspace is not None else radius
            for clearance in ((top + radius) / 2, (top + 3 * radius) / 4, radius):
                if all(abs(cs.clearance - clearance) > 1e-9 for cs in spaces):
                    spaces.append(ConfigurationSpace.build(self.world.bounds, self.world.obstacle_polygons(), clearance))
            self._roadmap_spaces = spaces
            self._roadmap_order = [None] * len(spaces)
        for k, cs in enumerate(self._roadmap_spaces):
            if self._roadmap_order[k] is None:
                self._roadmap_order[k] = Roadmap.build(cs, self._graph if cs is self._cspace else None)
            yield self._roadmap_order[k]

    def _legs(self, roadmap: Roadmap, motion: Motion) -> list[tuple[Point2, Point2]]:
        """The planner path's first/last links where its start/goal lies inside the roadmap's inflated obstacles."""
        path = motion.path
        legs = []
        if len(path) >= 2:
            if not roadmap.cspace.point_free(path[0]):
                legs.append((tuple(path[0]), tuple(path[1])))
            if not roadmap.cspace.point_free(path[-1]):
                legs.append((tuple(path[-2]), tuple(path[-1])))
        return legs

    def _sipp(self, rid: str, motion: Motion, traffic: Traffic, planners: dict[int, SafeIntervalPlanner], *,
              max_arrival: float = math.inf, max_expansions: int = MAX_EXPANSIONS) -> Motion | None:
        """The earliest-arriving motion over the roadmap (or, without corrections, along the planner path)."""
        task = self.tasks[rid]
        if not self.settings.corrections:
            cspace = self._cspace or ConfigurationSpace.build(self.world.bounds, self.world.obstacle_polygons(), self.model.radius)
            chain = Roadmap.chain(cspace, motion.path)
            planner = SafeIntervalPlanner(chain, traffic, self.model, self.settings)
            route = planner.plan(task.start, task.goal, start_heading=task.start_heading, legs=self._legs(chain, motion),
                                 max_wait=self.settings.max_wait, max_arrival=max_arrival, max_expansions=max_expansions)
        else:
            pieces = traffic.pieces
            goals = pieces.p0[(pieces.state == PieceState.GOAL) & traffic.live(pieces.robot)]
            if len(goals):
                line = shapely.linestrings(motion.path) if len(motion.path) > 1 else shapely.points(motion.path[0])
                goals = goals[shapely.distance(line, shapely.points(goals)) <= DETOUR_REACH + self.allowed]
            extra = np.concatenate([np.asarray(motion.path, dtype=float).reshape(-1, 2), detour_nodes(goals, self.allowed)])
            route = None
            # most clearance first (OCA keeps D_s; an end inside the inflation joins by its planner leg, which is
            # free at the radius); less clearance only where that finds nothing
            for roadmap in self._roadmaps_in_order():
                if id(roadmap) not in planners:
                    planners[id(roadmap)] = SafeIntervalPlanner(roadmap, traffic, self.model, self.settings)
                planner = planners[id(roadmap)]
                route = planner.plan(task.start, task.goal, start_heading=task.start_heading, extra=extra,
                                     legs=self._legs(roadmap, motion), max_wait=self.settings.max_wait,
                                     max_arrival=max_arrival, max_expansions=max_expansions)
                if route is not None:
                    break
        if route is None:
            return None
        return motion_of_route(route, motion)


def motion_of_route(route: TimedRoute, base: Motion) -> Motion:
    """The route as a Motion: on the planner's waypoints (correction "") when it drives exactly the planner's
    path (skipping only collinear waypoints), else on its own stop points (correction "sipp").

    Every route point is a stop (the search times rest-to-rest drives); skipped collinear waypoints are driven
    through, exactly as the route's straight run.

    >>> r = TimedRoute(path=((0.0, 0.0), (4.0, 0.0)), waits=(1.5, 0.0), arrival=6.5)
    >>> m = motion_of_route(r, Motion.straight([(0, 0), (2, 0), (4, 0)]))
    >>> m.path, m.waits, m.stops, m.correction
    (((0.0, 0.0), (2.0, 0.0), (4.0, 0.0)), (1.5, 0.0, 0.0), (True, False, True), '')
    """
    idx = _on_path(route.path, base.path)
    if idx is None:
        return Motion(path=route.path, waits=route.waits, stops=(True,) * len(route.path), correction="sipp")
    waits = [0.0] * len(base.path)
    stops = [False] * len(base.path)
    for k, w in zip(idx, route.waits):
        waits[k], stops[k] = w, True
    return Motion(path=base.path, waits=tuple(waits), stops=tuple(stops), correction="")


def _on_path(route: Sequence[Point2], path: Sequence[Point2], tol: float = 1e-9) -> list[int] | None:
    """Indices of path matching each route point, in order, when the route drives exactly along path."""
    out: list[int] = []
    j = 0
    for p in route:
        while j < len(path) and math.dist(path[j], p) > tol:
            j += 1
        if j == len(path):
            return None
        if out:
            a, b = np.asarray(path[out[-1]]), np.asarray(path[j])
            ab = b - a
            for q in path[out[-1] + 1:j]:  # skipped waypoints must lie on the straight run a -> b
                t = float(np.dot(np.asarray(q) - a, ab) / max(float(np.dot(ab, ab)), 1e-300))
                if not 0.0 < t < 1.0 or float(np.linalg.norm(a + t * ab - np.asarray(q))) > tol:
                    return None
        out.append(j)
        j += 1
    return out if out and out[0] == 0 and out[-1] == len(path) - 1 else None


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
