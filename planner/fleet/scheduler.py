"""The prioritised pass: robots fitted one by one, in a priority order, around the robots already committed.

Each robot gets its earliest-arriving motion around the committed robots from a safe-interval path planning
search (SIPP, Phillips and Likhachev 2011; planner.fleet.sipp) over the visibility roadmap of the planner's
configuration space (planner.fleet.roadmap), extended with the robot's own planner path, waiting spots (every
vertex of the free region, e.g. the back of a side pocket) and detour nodes around committed robots' goals: it
waits only where it must, and only takes another route where that arrives earlier. A motion that drives
exactly the planner path keeps the planner's waypoints (waits only); any other is a correction (``"sipp"``).
Every motion is checked again by the exact analytic test (planner.fleet.traffic) before it is committed; one
that fails it is repaired with waits (planner.fleet.repair).

A robot that cannot be fitted moves just before the committed robot that blocks it (or to the front) and the
fleet is planned again from there, up to ``max_orders`` orders (fewer when the same two robots block each other
again: STOP_ON_REPEAT); then UnresolvableConflictError names the robots. Every order is planned on one traffic
(planner.fleet.traffic.SharedTraffic), each robot's turn counting the robots fitted before it (and the kept
starts): a motion kept from an order before is committed once, so the departure windows the searches solved
against it carry over to the next order; the plans of an order left behind are retired. The pass hands that
traffic and its search caches on (Resolved) to the local search (planner.fleet.improve).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import shapely

from planner.errors import PlanningError
from planner.fleet.conflicts import PieceState
from planner.fleet.order import reorders
from planner.fleet.repair import wait_out
from planner.fleet.roadmap import Roadmap, detour_nodes
from planner.fleet.schedule import Schedule, ScheduleSettings, timed_path
from planner.fleet.sipp import MAX_EXPANSIONS, SafeIntervalPlanner, TimedRoute
from planner.fleet.traffic import SharedTraffic, Traffic
from planner.forked import map_forked
from planner.geometry import ConfigurationSpace, Point2, path_length
from planner.plan import Conflict, RobotPlan
from planner.world import RobotTask, World

log = logging.getLogger(__name__)

#: Detour nodes are placed around committed goals within allowed + this distance [m] of the robot's own path.
DETOUR_REACH = 0.3
#: A pass of the prioritised pass ends when a robot is stuck behind a robot it was stuck with before in that pass
#: (either way round): the orders after it cycle between the two. On the generated warehouses of 50 to 100 robots
#: (23 fleets, and the MAPF warehouse's 50 to 200) no pass in which a pair came back separated the fleet; the
#: pass's orders after it (up to max_orders) only cost time.
STOP_ON_REPEAT = True


class UnresolvableConflictError(PlanningError):
    """The fleet cannot be separated: names the robots and the conflict that stayed.

    >>> str(UnresolvableConflictError(("a", "b"), "they start 0.620 m apart"))
    "robots 'a' and 'b' cannot be separated: they start 0.620 m apart"
    """

    def __init__(self, robots: Sequence[str], problem: str, conflict: Conflict | None = None, *,
                 orders_tried: int = 0, search_nodes: int = 0):
        self.robots = tuple(robots)
        self.problem = problem
        self.conflict = conflict
        self.orders_tried = orders_tried
        """Priority orders the pass tried before giving up (0: the fleet failed up front)."""
        self.search_nodes = search_nodes
        """Nodes the priority-based search generated before giving up (planner.fleet.pbs; 0: it did not run)."""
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


class Stuck(Exception):
    """A robot that cannot be fitted around the committed ones: the robot (other) and conflict that block it."""

    def __init__(self, robot: str, other: str, conflict: Conflict | None, why: str):
        super().__init__(why)
        self.robot, self.other, self.conflict, self.why = robot, other, conflict, why


Planners = dict[int, SafeIntervalPlanner]
"""The safe-interval planners of one traffic, by id() of the roadmap each searches (their window caches)."""


@dataclass(frozen=True)
class Resolved:
    """The outcome of the prioritised pass: a conflict-free motion per robot, the order that worked, how many
    orders were tried, and (for the local search) the traffic with every motion committed and its planners."""

    motions: dict[str, Motion]
    order: list[str]
    orders_tried: int
    traffic: Traffic
    """Every robot's motion committed and counted (at slots); every other plan committed on the way retired."""
    planners: Planners
    kept_starts: bool = False
    """Whether the pass kept the starts of the robots not fitted yet (see FleetScheduler._run)."""
    search_nodes: int = 0
    """Nodes the priority-based search generated (planner.fleet.pbs; 0: the prioritised pass separated it), over
    all its attempts."""
    search_restarts: int = 0
    """Times the priority-based search started again with a new order after failing (planner.fleet.pbs.separate)."""
    slots: dict[str, int] | None = None
    """Each robot's motion's index in traffic (None: its last entry; a shared traffic holds many)."""


@dataclass(frozen=True)
class LowerBounds:
    """Each robot alone: a lower bound on its travel time [s] and the fastest lone motion that reaches it."""

    travel_time: dict[str, float]
    fastest: dict[str, Motion]


class FleetScheduler:
    """Schedules and separates one world's fleet; holds the robot model, settings and the search roadmaps."""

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
        self._roadmap_order: list[Roadmap | None] = []
        self._later: Callable[[int], Roadmap] = self.build_roadmap
        self._start_plans: dict[str, RobotPlan] = {}
        self._fastest_plans: dict[str, tuple[Motion, RobotPlan]] = {}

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

    def lower_bounds(self, base: dict[str, Motion], lone: dict[str, float], *, jobs: int = 1) -> LowerBounds:
        """Each robot alone [s]: the faster of its planner path (lone [s]) and its fastest route on the roadmap
        (which may turn less than the shortest path). The searches are independent: jobs > 1 runs them in that
        many processes (planner.forked), forked once the roadmap they search is built."""
        empty = Traffic(self.allowed)
        planners: Planners = {}
        if jobs > 1 and self.settings.corrections:
            roadmap = next(self._roadmaps_in_order())  # built before forking: shared, not built per process
            planners[id(roadmap)] = SafeIntervalPlanner(roadmap, empty, self.model, self.settings)
        found_of = dict(zip(self.ids, map_forked(lambda rid: self._sipp(rid, base[rid], empty, planners, weight=1.0),
                                                 self.ids, jobs, warm=1)))  # the first compiles the search
        travel_time, fastest = {}, {}
        for rid in self.ids:
            found = found_of[rid]
            alone = self.schedule(rid, found).duration if found is not None else math.inf
            fastest[rid] = found if found is not None and alone <= lone[rid] else base[rid]
            travel_time[rid] = float(min(lone[rid], alone))
        return LowerBounds(travel_time=travel_time, fastest=fastest)

    # -- the prioritised pass ---------------------------------------------------------------------------------

    def resolve(self, base: dict[str, Motion], order: Sequence[str], fastest: dict[str, Motion] | None = None, *,
                shared: tuple[SharedTraffic, Planners] | None = None) -> Resolved:
        """Conflict-free motions for every robot, fitted one by one in order (fastest: each robot's fastest lone
        motion, LowerBounds.fastest, kept without a search where it is clear; see fit).

        A robot that cannot be fitted is moved just before the committed robot that blocks it (or to the
        front) and the fleet is planned again from there; the robots before that point keep their motions.
        After settings.max_orders orders the pass starts again from the given order keeping the starts
        (see _run): every robot then also keeps clear of the starts of the robots not fitted yet, so none is
        boxed in at its start by the ones before it (revised prioritised planning). Raises
        UnresolvableConflictError when that fails too, after another settings.max_orders orders. Either pass ends
        sooner when a robot is stuck behind one it was stuck with before in it (STOP_ON_REPEAT).

        shared: the traffic and planners to plan on (a new pair when not given); once the pass has failed, only
        the kept starts (start_plan) are left in it unretired.
        """
        self._check_ends()
        tried: list[tuple[bool, tuple[str, ...]]] = []
        last: Stuck | None = None
        given = list(order)
        shared = shared if shared is not None else (SharedTraffic(self.allowed), {})
        for keep_starts in (False, True):
            order = list(given)
            memo: dict[tuple[str, ...], Motion] = {}
            plans: dict[tuple[str, ...], RobotPlan] = {}
            stuck_pairs: set[frozenset[str]] = set()
            for _ in range(self.settings.max_orders):
                tried.append((keep_starts, tuple(order)))
                try:
                    resolved = self._run(base, order, memo, plans, fastest or {}, shared, keep_starts=keep_starts)
                    return replace(resolved, orders_tried=len(tried))
                except Stuck as stuck:
                    last = stuck
                    log.info("order %d: robot %s stuck behind %s (%s)", len(tried), stuck.robot, stuck.other,
                             stuck.why)
                    pair = frozenset((stuck.robot, stuck.other))
                    if STOP_ON_REPEAT and pair in stuck_pairs:
                        break  # the two were reordered once already and block each other still: the pass cycles
                    stuck_pairs.add(pair)
                    candidates = reorders(order, stuck.robot, stuck.other)
                    fresh = [c for c in candidates if (keep_starts, tuple(c)) not in tried]
                    if not fresh:
                        break
                    order = fresh[0]
                    _retire_off(shared[0], plans, order)
            _retire_off(shared[0], plans, [])
        assert last is not None
        raise UnresolvableConflictError((last.robot, last.other), f"{last.why} (after {len(tried)} priority orders)",
                                        last.conflict, orders_tried=len(tried))

    def start_plan(self, rid: str) -> RobotPlan:
        """The robot standing at its start for all time (a kept start), one plan per robot: so a shared traffic
        commits it once and the windows solved against it carry over."""
        plan = self._start_plans.get(rid)
        if plan is None:
            plan = self._start_plans[rid] = self.robot_plan(rid, Motion.straight([self.tasks[rid].start]))
        return plan

    def _fastest_plan(self, rid: str, fastest: Motion) -> RobotPlan:
        """robot_plan of the robot's fastest lone motion, for fit's check only (never committed: a shared traffic
        commits each plan object once), kept per robot: every fit of it checks the same motion."""
        kept = self._fastest_plans.get(rid)
        if kept is None or not (kept[0] is fastest or kept[0] == fastest):
            kept = self._fastest_plans[rid] = (fastest, self.robot_plan(rid, fastest))
        return kept[1]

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

    def _run(self, base: dict[str, Motion], order: Sequence[str], memo: dict[tuple[str, ...], Motion],
             plans: dict[tuple[str, ...], RobotPlan], fastest: dict[str, Motion],
             shared: tuple[SharedTraffic, Planners], *, keep_starts: bool = False) -> Resolved:
        """Fit the robots one by one in order; memo holds the motion fitted after each order prefix, plans its
        plan as committed to the shared traffic (each turn counting the robots fitted before it).

        keep_starts: every robot not fitted yet stands at its start for all time in the traffic (start_plan), so a
        robot stuck behind one moves before it; its own leaves when its turn comes, and so do the starts too close
        to its goal (it could never park there otherwise: that robot must leave first)."""
        traffic, planners = shared
        out: dict[str, Motion] = {}
        fitted: list[RobotPlan] = []
        waiting = list(order) if keep_starts else []
        for k, rid in enumerate(order):
            prefix = tuple(order[:k + 1])
            if keep_starts:
                waiting.remove(rid)
            if prefix not in memo:
                goal = self.tasks[rid].goal
                kept = [self.start_plan(r) for r in waiting if math.dist(self.tasks[r].start, goal) >= self.allowed]
                memo[prefix] = self.fit(rid, base[rid], traffic.counting([*fitted, *kept]), planners,
                                        fastest=fastest.get(rid))
            out[rid] = memo[prefix]
            if prefix not in plans:
                plans[prefix] = self.robot_plan(rid, out[rid])
            fitted.append(plans[prefix])
        # the local search goes on in this traffic: the kept starts left out for good too (the plans of the orders
        # before are retired already)
        if keep_starts:
            traffic.retire(self.start_plan(r) for r in order)
        final = traffic.counting(fitted)
        return Resolved(motions=out, order=list(order), orders_tried=1, traffic=final, planners=planners,
                        kept_starts=keep_starts, slots={rid: traffic.slot(p) for rid, p in zip(order, fitted)})

    def fit(self, rid: str, motion: Motion, traffic: Traffic, planners: Planners, *, max_arrival: float = math.inf,
            max_expansions: int = MAX_EXPANSIONS, fastest: Motion | None = None, rungs: int | None = None) -> Motion:
        """The robot's earliest-arriving motion around the committed ones (SIPP), checked by the exact test.

        fastest: the robot's fastest lone motion (LowerBounds.fastest). When the exact test finds it clear of
        every committed robot it is returned without a search: it arrives at the robot's lower bound, which no
        searched route around the traffic can beat. max_arrival [s]: the search gives up on routes arriving
        later (the local search's bound). rungs: search only the first rungs roadmaps of the ladder (None: all, as
        needed). Raises Stuck when neither a searched motion nor the planner path (motion) fits."""
        if fastest is not None and traffic.clear(self._fastest_plan(rid, fastest), remember=True):
            return fastest
        fitted = self._sipp(rid, motion, traffic, planners, max_arrival=max_arrival, max_expansions=max_expansions,
                            rungs=rungs)
        if fitted is not None:
            if traffic.clear(self.robot_plan(rid, fitted)):
                return fitted
            log.warning("robot %s: the searched motion fails the exact check; repairing it with waits", rid)
            searched = fitted

            def timed(waits: tuple[float, ...]) -> RobotPlan:
                return self.robot_plan(rid, replace(searched, waits=waits))

            waits = wait_out(rid, fitted.waits, timed, traffic, max_wait=self.settings.max_wait,
                             tolerance=self.settings.wait_tolerance)
            if waits is not None:
                return replace(fitted, waits=waits)
        found = traffic.conflicts(self.robot_plan(rid, motion))
        if not found:
            return motion  # e.g. every searched route waited longer than max_wait, but the planner path is clear
        parked = [c for c in found if c.kind == "goal" and c.parked != rid]
        blocker = (parked or found)[0]
        other = blocker.robot_b if blocker.robot_a == rid else blocker.robot_a
        where = f"({blocker.place[0]:.2f}, {blocker.place[1]:.2f})"
        raise Stuck(rid, other, blocker, f"{blocker.kind} conflict at {where} from t = {blocker.t_start:.2f} s"
                                         f" (closest {blocker.min_distance:.3f} m of {self.allowed:g} m)")

    # -- safe-interval path planning ---------------------------------------------------------------------------

    def ladder(self) -> list[float]:
        """The clearances [m] of the roadmaps to search, most first (see _roadmaps_in_order)."""
        radius, margin = self.model.radius, self.model.tracking_margin
        top = self._cspace.clearance if self._cspace is not None else radius + margin
        floor = radius + margin if top >= radius + margin - 1e-9 else top
        out = [top] if self._cspace is not None else []
        for clearance in ((top + floor) / 2, (top + 3 * floor) / 4, floor):
            if all(abs(c - clearance) > 1e-9 for c in out):
                out.append(clearance)
        return out

    def build_roadmap(self, k: int) -> Roadmap:
        """The roadmap at the k-th clearance of the ladder, built (on the planner's own space and graph at its
        clearance). plan_fleet builds them in other processes too, and hands them over by adopt_roadmaps."""
        if k == 0 and self._cspace is not None:
            return Roadmap.build(self._cspace, self._graph)
        return Roadmap.build(self._space(self.ladder()[k]))

    def adopt_roadmaps(self, built: dict[int, Roadmap], *, later: Callable[[int], Roadmap] | None = None) -> None:
        """Use these roadmaps (ladder index -> build_roadmap's result) instead of building them; later, when
        given, is asked for each of the others on its first use instead of build_roadmap (e.g. a Pending
        result of planner.forked.in_background building them in another process)."""
        if not self._roadmap_order:
            self._roadmap_order = [None] * len(self.ladder())
        for k, roadmap in built.items():
            self._roadmap_order[k] = roadmap
        if later is not None:
            self._later = later

    def _roadmaps_in_order(self) -> Iterator[Roadmap]:
        """Roadmaps to search, most clearance first: the planner's own (OCA: radius + D_s), then, where that is
        more than radius + tracking margin, one halfway down to it and one a quarter of the way, then radius +
        tracking margin itself (ladder). Each is built on first use (build_roadmap, or adopt_roadmaps' later)
        unless adopted.

        A fleet may need the extra room of a smaller clearance (passing a robot parked in an aisle), but a route
        at the bare radius grazes obstacles in physics (pure pursuit tracks to a few centimetres), so no
        correction goes below radius + robot.tracking_margin. A planner that plans at the bare radius (VG, CA
        asked for explicitly, as in the paper) is searched on its own roadmap only."""
        if not self._roadmap_order:
            self._roadmap_order = [None] * len(self.ladder())
        for k in range(len(self._roadmap_order)):
            if self._roadmap_order[k] is None:
                self._roadmap_order[k] = self._later(k)
            yield self._roadmap_order[k]

    def _space(self, clearance: float) -> ConfigurationSpace:
        """The world's configuration space at clearance [m]."""
        return ConfigurationSpace.build(self.world.bounds, self.world.obstacle_polygons(), clearance)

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

    def _sipp(self, rid: str, motion: Motion, traffic: Traffic, planners: Planners, *,
              max_arrival: float = math.inf, max_expansions: int = MAX_EXPANSIONS,
              weight: float | None = None, rungs: int | None = None) -> Motion | None:
        """The earliest-arriving motion over the roadmap (or, without corrections, along the planner path); with
        weight (default: schedule.search_weight) > 1, one arriving at most weight times the earliest; rungs: on
        the ladder's first rungs roadmaps only (None: all)."""
        task = self.tasks[rid]
        weight = self.settings.search_weight if weight is None else weight
        if not self.settings.corrections:
            chain = Roadmap.chain(self._cspace or self._space(self.model.radius + self.model.tracking_margin),
                                   motion.path)
            planner = SafeIntervalPlanner(chain, traffic, self.model, self.settings)
            route = planner.plan(task.start, task.goal, start_heading=task.start_heading,
                                 legs=self._legs(chain, motion), max_wait=self.settings.max_wait,
                                 max_arrival=max_arrival, max_expansions=max_expansions, weight=weight)
        else:
            pieces = traffic.pieces
            goals = pieces.p0[(pieces.state == PieceState.GOAL) & traffic.live(pieces.robot)]
            if len(goals):
                line = shapely.linestrings(motion.path) if len(motion.path) > 1 else shapely.points(motion.path[0])
                goals = goals[shapely.distance(line, shapely.points(goals)) <= DETOUR_REACH + self.allowed]
            extra = np.concatenate([np.asarray(motion.path, dtype=float).reshape(-1, 2),
                                    detour_nodes(goals, self.allowed)])
            route = None
            # most clearance first (OCA keeps D_s; an end inside the inflation joins by its planner leg, which is
            # free at radius + tracking margin unless the end itself is closer); less only where that finds nothing
            for rung, roadmap in enumerate(self._roadmaps_in_order()):
                if rungs is not None and rung >= rungs:
                    break
                if id(roadmap) not in planners:
                    planners[id(roadmap)] = SafeIntervalPlanner(roadmap, traffic, self.model, self.settings)
                route = planners[id(roadmap)].plan(task.start, task.goal, start_heading=task.start_heading,
                                                   extra=extra, legs=self._legs(roadmap, motion),
                                                   max_wait=self.settings.max_wait, max_arrival=max_arrival,
                                                   max_expansions=max_expansions, weight=weight)
                if route is not None:
                    break
        if route is None:
            return None
        return motion_of_route(route, motion)


def _retire_off(traffic: SharedTraffic, plans: dict[tuple[str, ...], RobotPlan], order: Sequence[str]) -> None:
    """Retire (SharedTraffic.retire) the plans of the prefixes that are not prefixes of order, and forget them:
    no turn of that order counts them (the memo keeps their motions; one used again is committed again)."""
    off = [prefix for prefix in plans if tuple(order[:len(prefix)]) != prefix]
    traffic.retire(plans.pop(prefix) for prefix in off)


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
