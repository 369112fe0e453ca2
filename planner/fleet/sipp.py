"""Safe-interval path planning (SIPP, Phillips and Likhachev 2011) on a visibility roadmap, in continuous time.

One robot is planned around the committed robots' timed trajectories (planner.fleet.traffic.Traffic) on a
planner.fleet.roadmap.Roadmap. A search state is a roadmap node, one of its *safe intervals* (when a robot
standing there is clear of every committed robot) and the node it came from (the heading decides the time to
turn in place before the next move). A move is a rest-to-rest straight drive to a node it sees, timed exactly
like planner.fleet.schedule times a run (trapezoidal profile, ramp breakpoints), after turning in place; the
robot may wait at a node only inside a safe interval. The search is A* on arrival time with a consistent
heuristic (fastest roadmap time to the goal), so the first goal state popped in the goal's last (endless) safe
interval is the earliest arrival over the roadmap given the committed robots.

The node safe intervals come from the standing windows of each node and the unsafe *departure windows* of
each move from its edge's, both solved in closed form (planner.fleet.windows) and cached across robots
(planner.fleet.window_cache). ``max_arrival`` bounds a search (states whose arrival plus heuristic exceed it
are pruned).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import networkx as nx
import numpy as np

from planner.fleet.roadmap import Roadmap
from planner.fleet.schedule import ScheduleSettings, move_duration, turn_duration, wrap_angle
from planner.fleet.traffic import Traffic
from planner.fleet.window_cache import WindowCache
from planner.fleet.windows import earliest_outside, safe_intervals
from planner.geometry import Point2
from planner.world import RobotModel

#: States expanded before the search gives up.
MAX_EXPANSIONS = 20000


@dataclass(frozen=True)
class TimedRoute:
    """A timed route found by the search: stop points, the wait [s] at each (beyond turning), arrival [s]."""

    path: tuple[Point2, ...]
    waits: tuple[float, ...]
    arrival: float


class State(NamedTuple):
    """A search state: a roadmap node, the index of one of its safe intervals, the node it came from (-1: none)."""

    node: int
    interval: int
    prev: int


class Visit(NamedTuple):
    """How a state was reached: the state before it (None at the start), arrival [s], departure from there [s]."""

    parent: State | None
    arrival: float
    departure: float


class _Entry(NamedTuple):
    """A heap entry, ordered by f = arrival + heuristic [s], then arrival [s], then push order (unique)."""

    f: float
    arrival: float
    tie: int
    state: State
    moved: float
    """Time [s] spent driving and turning so far (the rest is waiting)."""
    parent: State | None
    departure: float


class SafeIntervalPlanner:
    """SIPP for one robot at a time against a growing Traffic; node and edge windows cached across robots.

    Node ids below ``static`` belong to the shared roadmap and keep their cached windows from one robot to
    the next (updated with the pieces committed since); a robot's own extra nodes (start, goal, detours)
    are cached for that robot only. The heuristic's graph (fastest drive times) is built once.
    """

    def __init__(self, roadmap: Roadmap, traffic: Traffic, model: RobotModel, settings: ScheduleSettings):
        self.roadmap = roadmap
        self.static = len(roadmap)
        self.model = model
        self.settings = settings
        self.windows = WindowCache(self.static, traffic, model, settings)
        self._graph = nx.Graph()
        for u, nbrs in enumerate(roadmap.adjacency):
            for v, w in nbrs.items():
                if u < v:
                    self._graph.add_edge(u, v, time=move_duration((0.0, 0.0), (w, 0.0), model))

    def plan(self, start: Point2, goal: Point2, *, start_heading: float | None, extra: np.ndarray | None = None,
             legs: Sequence[tuple[Point2, Point2]] = (), max_wait: float = math.inf, max_arrival: float = math.inf,
             max_expansions: int = MAX_EXPANSIONS) -> TimedRoute | None:
        """The earliest-arriving timed route from start to goal around the traffic, or None.

        extra: more nodes for this robot only (its planner path, detour nodes), linked to every node they see;
        legs: segments known to be free at the robot's own clearance (its planner path's first and last links)
        that join a start or goal lying inside the roadmap's inflated obstacles (OCA's D_s) to the roadmap: such
        an end is linked by its leg only, so the route keeps D_s everywhere else;
        max_wait [s]: routes that wait longer in total are pruned.
        """
        rm = self.roadmap.copy()
        ends = np.asarray([start, goal], dtype=float)
        free_ends = rm.cspace.points_free(ends)
        if not free_ends.all() and not legs:
            return None
        src, dst = (rm.add_points(end[None, :], link=bool(ok))[0] for end, ok in zip(ends, free_ends.tolist()))
        if extra is not None and len(extra):
            rm.add_points(np.asarray(extra, dtype=float).reshape(-1, 2))
        for a, b in legs:
            ia, ib = (rm.add_points(np.asarray([p], dtype=float), link=rm.cspace.point_free(p))[0] for p in (a, b))
            w = math.dist(a, b)
            if ia != ib and w > 0:
                rm.adjacency[ia][ib] = rm.adjacency[ib][ia] = w
        try:
            route = self._search(rm, src, dst, start_heading, max_wait, max_arrival, max_expansions)
        finally:
            self.windows.forget()
        if route is not None:  # the exact start and goal, not a roadmap node within 1e-9 m of them
            path = (tuple(map(float, start)), *route.path[1:-1], tuple(map(float, goal)))
            route = replace(route, path=path if len(route.path) > 1 else path[:1])
        return route

    def _intervals(self, rm: Roadmap, node: int,
                   memo: dict[int, list[tuple[float, float]]]) -> list[tuple[float, float]]:
        """The safe intervals [s] of node (memoised for one search)."""
        if node not in memo:
            memo[node] = safe_intervals(*self.windows.node_windows(rm, node))
        return memo[node]

    def _heuristic(self, rm: Roadmap, dst: int) -> dict[int, float]:
        """Fastest roadmap time [s] from each node to dst (rest-to-rest drives, no turns): consistent for A*."""
        g, base = self._graph, self.static
        added = [(u, v) for u in range(base, len(rm)) for v in rm.adjacency[u] if not g.has_edge(u, v)]
        for u, v in added:
            g.add_edge(u, v, time=move_duration((0.0, 0.0), (rm.adjacency[u][v], 0.0), self.model))
        try:
            return nx.single_source_dijkstra_path_length(g, dst, weight="time")
        finally:
            g.remove_nodes_from([n for n in range(base, len(rm)) if n in g])

    def _search(self, rm: Roadmap, src: int, dst: int, start_heading: float | None, max_wait: float,
                max_arrival: float = math.inf, max_expansions: int = MAX_EXPANSIONS) -> TimedRoute | None:
        h = self._heuristic(rm, dst)
        if src not in h or h[src] > max_arrival + 1e-9:
            return None
        memo: dict[int, list[tuple[float, float]]] = {}
        start_iv = self._intervals(rm, src, memo)
        if not start_iv or start_iv[0][0] > 0.0:
            return None
        model, turning = self.model, self.settings.turn_in_place
        counter = itertools.count()
        heap: list[_Entry] = [_Entry(h[src], 0.0, next(counter), State(src, 0, -1), 0.0, None, 0.0)]
        closed: set[State] = set()
        reached: dict[tuple[int, int], list[tuple[float, float | None]]] = {}  # (node, interval): (arrival, heading)
        visits: dict[State, Visit] = {}
        expansions = 0

        def turn(a: float | None, b: float | None) -> float:
            if not turning or a is None or b is None:
                return 0.0
            return turn_duration(wrap_angle(b - a), model)

        while heap and expansions < max_expansions:
            _, arrival, _, key, moved, from_key, depart = heapq.heappop(heap)
            if key in closed:
                continue
            node, iv, prev = key
            heading = self.windows.drive(rm, prev, node).heading if prev >= 0 else start_heading
            # dominated: a state here in this interval arrived early enough to turn to this heading by now
            others = reached.setdefault((node, iv), [])
            if any(t + turn(hd, heading) <= arrival + 1e-9 for t, hd in others):
                continue
            others.append((arrival, heading))
            closed.add(key)
            visits[key] = Visit(from_key, arrival, depart)
            expansions += 1
            end = self._intervals(rm, node, memo)[iv][1]
            if node == dst and not math.isfinite(end):
                return self._route(rm, key, visits, start_heading)
            nbrs = [v for v in rm.adjacency[node] if v in h]
            self.windows.prepare_nodes(rm, [v for v in nbrs if v not in memo])
            self.windows.prepare_edges(rm, node, nbrs)
            for nbr in nbrs:
                move = self.windows.drive(rm, node, nbr)
                duration = move.duration
                ready = arrival + turn(heading, move.heading)
                if ready > end:
                    continue
                wlo, whi = self.windows.departures(node, nbr)
                for j, (s, e) in enumerate(self._intervals(rm, nbr, memo)):
                    if s - duration > end:
                        break
                    lo_d = max(ready, s - duration)
                    hi_d = min(end, e - duration)
                    if lo_d > hi_d:
                        continue
                    state = State(nbr, j, node)
                    if state in closed:
                        continue
                    lo_d = earliest_outside(wlo, whi, lo_d, hi_d)
                    if lo_d is None:
                        continue
                    arr = lo_d + duration
                    mv = moved + (ready - arrival) + duration
                    if arr - mv > max_wait + 1e-9 or arr + h[nbr] > max_arrival + 1e-9:
                        continue
                    heapq.heappush(heap, _Entry(arr + h[nbr], arr, next(counter), state, mv, key, lo_d))
        return None

    def _route(self, rm: Roadmap, key: State, visits: dict[State, Visit], start_heading: float | None) -> TimedRoute:
        chain: list[tuple[int, Visit]] = []  # (node, how it was reached), from the start
        at: State | None = key
        while at is not None:
            visit = visits[at]
            chain.append((at.node, visit))
            at = visit.parent
        chain.reverse()
        pts = rm.points
        heading = start_heading
        waits = [0.0] * len(chain)
        for k in range(len(chain) - 1):
            d = pts[chain[k + 1][0]] - pts[chain[k][0]]
            out = math.atan2(float(d[1]), float(d[0]))
            turn = 0.0
            if self.settings.turn_in_place and heading is not None:
                turn = turn_duration(wrap_angle(out - heading), self.model)
            waits[k] = max(0.0, chain[k + 1][1].departure - chain[k][1].arrival - turn)
            heading = out
        path = tuple((float(pts[n][0]), float(pts[n][1])) for n, _ in chain)
        return TimedRoute(path=path, waits=tuple(waits), arrival=float(chain[-1][1].arrival))

