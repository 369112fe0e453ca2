"""OCA (Optimisation Central Algorithm): CA on obstacles inflated by a safety distance, then redundant waypoints
removed.

How it differs from VG: obstacles are grown by radius + D_s (overlapping inflated obstacles merge), CA's
waypoints are built on them, and the path is shortened to the shortest subsequence of its waypoints whose
straight links are free (the paper's OCA path has fewer waypoints than CA's).

Where it goes beyond the paper:
- A physical margin, always: D_s is at least the robot's ``tracking_margin`` (a smaller D_s is raised to it,
  and the note says so), because a path at the bare radius grazes obstacles in physics.
- A start or goal closer than D_s to an obstacle (allowed: the world only requires the radius) is first
  joined to the nearest point of the inflated free region by a straight leg checked at radius + tracking
  margin (at the radius only where the start or goal itself is closer than that); the reported clearance
  then is the smallest along those legs. A leg shorter than SHORT_LEG is dropped where the neighbouring link
  can run straight to the end and keeps the margin: no centimetre leg with a turn in place at the end.
- Where no path keeps the full D_s (a gap narrower than the inflated robot), OCA says so, or, with
  ``planner.adaptive_safety_distance``, bisects for the largest D_s that still admits a path (never below the
  tracking margin), uses it for that robot and reports the clearance it kept.
"""

from __future__ import annotations

import math
import time

from shapely.geometry import Point
from shapely.ops import nearest_points

from planner.errors import NoPathError
from planner.forked import default_jobs
from planner.geometry import ConfigurationSpace, Point2, path_clearance, path_length, wall_clearance
from planner.paths.base import PathResult, Planner, check_ends
from planner.paths.ca import central_roadmap
from planner.paths.visibility import VisibilityGraph, shortest_subsequence, shortest_via

#: Bisection steps for the adaptive safety distance (D_s / 2^12 resolution).
ADAPT_STEPS = 12
#: A leg joining a start or goal that is shorter than this [m] is dropped where the neighbouring link can take
#: its place (the simulator's vertex tolerance is 0.1 m: a shorter leg after a turn is needless motion).
SHORT_LEG = 0.1


def tighten(cs: ConfigurationSpace, path: tuple[Point2, ...], considered: frozenset[int]) -> tuple[Point2, ...]:
    """Shortest path over CA's waypoints and the convex corners of the obstacles CA considered.

    The inflated obstacles already keep D_s, so the path may touch them: this takes the slack of the m + delta
    offsets out without looking at any obstacle CA discarded (every link is still checked against all).
    """
    return shortest_via(cs, list(path) + cs.corners_of(sorted(considered)), len(path))


class OCAPlanner(Planner):
    """Central Algorithm with a safety distance and waypoint pruning."""

    name = "oca"

    def _build(self) -> None:
        self._polygons = self.world.obstacle_polygons()
        self._spaces: dict[float, ConfigurationSpace] = {}
        self._graphs: dict[float, VisibilityGraph] = {}
        self._margin = self.world.robot.tracking_margin
        self._main = self._space(max(self.world.planner.safety_distance, self._margin))

    @property
    def cspace(self) -> ConfigurationSpace:
        return self._main

    @property
    def graph(self) -> VisibilityGraph:
        """The visibility graph of cspace (D_s kept), built on first use: the fallback where CA finds no path,
        and the fleet's roadmap (planner.fleet.roadmap builds on it rather than building it again). Its sight tests
        are spread over planner.forked.default_jobs() processes (plan_fleet builds it before anything else), but
        where it is first asked for in a forked planner's child, which may not fork again, in that child alone
        (planner.forked.can_fork)."""
        return self._graph_at(max(self.world.planner.safety_distance, self._margin), jobs=default_jobs())

    def _graph_at(self, safety: float, *, jobs: int = 1) -> VisibilityGraph:
        if safety not in self._graphs:
            self._graphs[safety] = VisibilityGraph(self._space(safety), jobs=jobs)
        return self._graphs[safety]

    def _space(self, safety: float) -> ConfigurationSpace:
        if safety not in self._spaces:
            self._spaces[safety] = ConfigurationSpace.build(
                self.world.bounds, self._polygons, self.world.robot.radius + safety)
        return self._spaces[safety]

    def _leg_space(self, end: Point2) -> ConfigurationSpace:
        """Where a leg from a start or goal must be free: at radius + tracking margin, or at the radius when the
        end itself lies closer than that to an obstacle (the world only requires the radius). That space is built
        on first use: most worlds never ask (their ends are free at radius + D_s)."""
        tracked = self._space(self._margin)
        return tracked if tracked.point_free(end) else self._space(0.0)

    def _entry(self, cs: ConfigurationSpace, point: Point2) -> Point2 | None:
        """Where a robot at point joins the inflated free region: itself, or the nearest free point by a leg free
        at radius + tracking margin (the radius for an end closer than that)."""
        if cs.point_free(point):
            return tuple(point)
        if cs.free.is_empty:
            return None
        near = nearest_points(cs.free, Point(point))[0]
        entry = (float(near.x), float(near.y))
        return entry if self._leg_space(point).segment_free(point, entry) else None

    def _ends(self, safety: float, start: Point2, goal: Point2) -> tuple[Point2, Point2] | None:
        cs = self._space(safety)
        s_in, g_in = self._entry(cs, start), self._entry(cs, goal)
        if s_in is None or g_in is None or not cs.connected(s_in, g_in):
            return None
        return s_in, g_in

    def _clearance_of(self, segment: tuple[Point2, Point2]) -> float:
        """Smallest distance [m] of a segment to the original obstacles and the walls."""
        return min(path_clearance(segment, self._polygons), wall_clearance(segment, self.world.bounds))

    def _join_ends(self, core: list[Point2], start: Point2, goal: Point2,
                   full: float) -> tuple[list[Point2], float, int]:
        """Join a start/goal that lies inside the inflation to the core path: (path, clearance kept [m], legs used).

        The straight leg to the nearest inflated-free point is the default. The entry point is dropped where the
        neighbouring link can run straight to the start or goal instead (free where the leg must be, and no
        closer to any obstacle than that leg; for a leg shorter than SHORT_LEG, no closer than the tracking
        margin): no centimetre hop with a turn in place on it.
        """
        path, clearance, legs = list(core), full, 0
        tracked = self.world.robot.radius + self._margin
        for at_start, end in ((True, start), (False, goal)):
            entry = path[0] if at_start else path[-1]
            if entry == end:
                continue
            legs += 1
            leg_clearance = self._clearance_of((end, entry))
            if len(path) >= 2:
                neighbour = path[1] if at_start else path[-2]
                direct = (end, neighbour)
                needed = leg_clearance
                if math.dist(end, entry) < SHORT_LEG:
                    needed = min(leg_clearance, tracked)
                direct_clearance = self._clearance_of(direct)
                if self._leg_space(end).segment_free(*direct) and direct_clearance >= needed - 1e-12:
                    path[0 if at_start else -1] = end
                    clearance = min(clearance, leg_clearance, direct_clearance)
                    continue
            path.insert(0, end) if at_start else path.append(end)
            clearance = min(clearance, leg_clearance)
        return path, clearance, legs

    def plan(self, robot_id: str, start: Point2, goal: Point2) -> PathResult:
        started = time.perf_counter()
        radius = self.world.robot.radius
        if not (self._main.point_free(start) and self._main.point_free(goal)):  # else free at the radius too
            check_ends(self._space(0.0), robot_id, start, goal, radius)
        safety, note = self.world.planner.safety_distance, ""
        if safety < self._margin:
            note = (f"D_s raised from {safety:g} m to the tracking margin {self._margin:g} m: a plan for physics "
                    "keeps at least radius + tracking margin")
            safety = self._margin
        ends = self._ends(safety, start, goal)
        if ends is None:
            if not self.world.planner.adaptive_safety_distance:
                raise NoPathError(robot_id, (
                    f"no path keeps the safety distance D_s = {safety:g} m (clearance {radius + safety:g} m): "
                    "a passage on every route is narrower; set planner.adaptive_safety_distance to true to use "
                    "the largest D_s that fits"))
            if self._ends(self._margin, start, goal) is None:
                raise NoPathError(robot_id, (
                    f"no path keeps radius + tracking margin = {radius + self._margin:g} m from every obstacle "
                    f"(robot.tracking_margin {self._margin:g} m): a passage on every route is narrower"))
            lo, hi = self._margin, safety
            for _ in range(ADAPT_STEPS):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if self._ends(mid, start, goal) is not None else (lo, mid)
            note = f"D_s lowered from {safety:g} m to {lo:.4f} m: no path keeps the full safety distance"
            safety = lo
            ends = self._ends(safety, start, goal)
        cs = self._space(safety)
        s_in, g_in = ends
        roadmap = central_roadmap(cs, s_in, g_in, self.world.planner.delta)
        fell_back = roadmap.path is None
        nodes, edges = roadmap.nodes, roadmap.edges
        considered = len({i for k in roadmap.considered for i in cs.members[k]})
        if fell_back:
            route = self._graph_at(safety).query(s_in, g_in)
            if route is None:  # connected() said yes; the free-region test and the graph must agree
                raise NoPathError(robot_id,
                                  "inconsistent free space: connected, but the visibility graph found no path")
            core, nodes, edges, considered = route.path, route.graph_nodes, route.graph_edges, len(self.world.obstacles)
            note = "; ".join(x for x in (note, "CA waypoints gave no path; VG answered") if x)
        else:
            core = tighten(cs, roadmap.path, roadmap.considered)
        core = shortest_subsequence(cs, core)
        path, clearance, legs = self._join_ends(list(core), tuple(start), tuple(goal), radius + safety)
        if legs:
            ends = " and ".join(label for label, p, q in (("start", start, s_in), ("goal", goal, g_in)) if p != q)
            note = "; ".join(x for x in (note, (
                f"the {ends} lies closer than radius + D_s = {radius + safety:g} m to an obstacle or wall: "
                f"it is joined straight to the inflated free region, so the path keeps {clearance:.3f} m there")) if x)
        return PathResult(
            robot_id=robot_id, algorithm=self.name, path=tuple(path), length=path_length(path),
            obstacles_considered=considered, graph_nodes=nodes, graph_edges=edges,
            planning_time_s=time.perf_counter() - started, fell_back=fell_back,
            clearance_m=float(clearance), safety_distance_m=float(safety), note=note,
        )
