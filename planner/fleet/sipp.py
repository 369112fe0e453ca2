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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import networkx as nx
import numpy as np

from planner.fleet.roadmap import Roadmap
from planner.fleet.schedule import (
    ScheduleSettings,
    move_duration,
    profile_duration,
    profile_durations,
    turn_duration,
    wrap_angle,
)
from planner.fleet.traffic import Traffic
from planner.fleet.window_cache import WindowCache
from planner.fleet.windows import earliest_outside, safe_intervals
from planner.geometry import Point2
from planner.world import RobotModel

#: States expanded before the search gives up.
MAX_EXPANSIONS = 20000
#: Moves of one expanded state solved together against the traffic when the first of them is popped.
EDGE_BATCH = 16
#: Heuristics (one per robot's goal and own nodes) memoised per planner.
HEURISTIC_MEMO = 256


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


class OutEdges(NamedTuple):
    """The drives out of one node in one search: target nodes, drive times [s], headings [rad], and drive time
    plus the target's heuristic [s]."""

    nbrs: np.ndarray
    durations: np.ndarray
    headings: np.ndarray
    cost: np.ndarray
    h: np.ndarray


class Pending(NamedTuple):
    """An expanded state whose moves wait in the heap, one at a time: rank orders its OutEdges by optimistic
    f [s] (f, ascending); heading [rad] on arrival, moved [s] driving and turning so far, end [s] of its safe
    interval."""

    state: State
    arrival: float
    heading: float | None
    moved: float
    end: float
    rank: np.ndarray
    f: np.ndarray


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
            for v in nbrs:
                if u < v:
                    self._graph.add_edge(u, v, time=self._drive_time(roadmap, u, v))
        self._h_memo: dict[tuple, dict[int, float]] = {}
        self._goal_memo: dict[tuple, dict[int, float]] = {}
        self._static: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def plan(self, start: Point2, goal: Point2, *, start_heading: float | None, extra: np.ndarray | None = None,
             legs: Sequence[tuple[Point2, Point2]] = (), max_wait: float = math.inf, max_arrival: float = math.inf,
             max_expansions: int = MAX_EXPANSIONS, weight: float = 1.0) -> TimedRoute | None:
        """The earliest-arriving timed route from start to goal around the traffic, or None.

        extra: more nodes for this robot only (its planner path, detour nodes), linked to every node they see;
        legs: segments known to be free at the robot's own clearance (its planner path's first and last links)
        that join a start or goal lying inside the roadmap's inflated obstacles (OCA's D_s) to the roadmap: such
        an end is linked by its leg only, so the route keeps D_s everywhere else;
        max_wait [s]: routes that wait longer in total are pruned; weight w >= 1: the heap orders states by
        arrival + w x heuristic (weighted A*), so the route found arrives at most w times the earliest.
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
            key = (src, dst, rm.points[self.static:].tobytes(), tuple(map(tuple, legs)))
            route = self._search(rm, src, dst, start_heading, max_wait, max_arrival, max_expansions, key, weight)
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

    def _heuristic(self, rm: Roadmap, dst: int, key: tuple | None = None) -> dict[int, float]:
        """Fastest roadmap time [s] from each node to dst (rest-to-rest drives, no turns): consistent for A*.

        The exact shortest times over the roadmap with this robot's nodes, in two steps: a reverse Dijkstra
        from the goal over the shared roadmap and the goal alone (memoised per goal and its links: the
        robot's other nodes, e.g. detours around committed goals, change from one search to the next), then
        the robot's own nodes are joined and every time they shorten is carried on from them. key (the robot's
        own nodes and legs) memoises the whole, as a robot is searched again with the same nodes (lower bound,
        prioritised pass, local search)."""
        if key is not None and key in self._h_memo:
            return self._h_memo[key]
        h = dict(self._goal_times(rm, dst))
        own = [n for n in range(self.static, len(rm)) if n != dst]
        for n in own:  # joined from their neighbours' times, then carried on (a label-correcting Dijkstra)
            h[n] = min((self._drive_time(rm, n, v) + h[v] for v in rm.adjacency[n] if v in h), default=math.inf)
        heap = [(t, n) for n, t in zip(own, (h[n] for n in own)) if math.isfinite(t)]
        heapq.heapify(heap)
        while heap:
            t, u = heapq.heappop(heap)
            if t > h[u]:
                continue
            for v in rm.adjacency[u]:
                tv = t + self._drive_time(rm, u, v)
                if tv < h.get(v, math.inf) - 1e-12:
                    h[v] = tv
                    heapq.heappush(heap, (tv, v))
        h = {n: t for n, t in h.items() if math.isfinite(t)}
        if key is not None:
            if len(self._h_memo) >= HEURISTIC_MEMO:
                self._h_memo.pop(next(iter(self._h_memo)))
            self._h_memo[key] = h
        return h

    def _goal_times(self, rm: Roadmap, dst: int) -> dict[int, float]:
        """Fastest time [s] to dst from each shared roadmap node over the shared roadmap and dst's links to it
        (a reverse Dijkstra, memoised per goal node, its point and those links: the times are keyed by node)."""
        links = tuple(sorted(v for v in rm.adjacency[dst] if v < self.static)) if dst >= self.static else ()
        key = (dst, tuple(rm.points[dst].tolist()), links)
        got = self._goal_memo.get(key)
        if got is None:
            g = self._graph
            if dst >= self.static:
                for v in links:
                    g.add_edge(dst, v, time=self._drive_time(rm, dst, v))
            try:  # a goal linked by its planner leg alone (inside the inflation) starts from itself only
                got = nx.single_source_dijkstra_path_length(g, dst, weight="time") if dst in g else {dst: 0.0}
            finally:
                if dst >= self.static and dst in g:
                    g.remove_node(dst)
            if len(self._goal_memo) >= HEURISTIC_MEMO:
                self._goal_memo.pop(next(iter(self._goal_memo)))
            self._goal_memo[key] = got
        return got

    def _drive_time(self, rm: Roadmap, u: int, v: int) -> float:
        """Rest-to-rest drive time [s] of the roadmap link u - v (its length at full profile)."""
        return profile_duration(rm.adjacency[u][v], self.model.max_speed, self.model.max_acceleration)

    def _out_edges(self, rm: Roadmap, node: int, h: np.ndarray, memo: dict[int, OutEdges]) -> OutEdges:
        """The drives out of node to the nodes that reach the goal (h [s] finite), as arrays (memoised for one
        search; a shared roadmap node's drives to shared nodes are kept across searches)."""
        out = memo.get(node)
        if out is None:
            if node < self.static:
                ids, durations, headings = self._static_out(node)
                more = sorted(rm.adjacency[node].keys() - self.roadmap.adjacency[node].keys())
            else:
                ids, durations, headings = (np.zeros(0, dtype=int), np.zeros(0), np.zeros(0))
                more = sorted(rm.adjacency[node])
            if more:
                ids = np.concatenate([ids, np.asarray(more, dtype=int)])
                durations = np.concatenate([durations, [self._duration(rm, node, v) for v in more]])
                d = rm.points[more] - rm.points[node]
                headings = np.concatenate([headings, np.arctan2(d[:, 1], d[:, 0])])
            cost = durations + h[ids]
            keep = np.isfinite(cost)
            out = memo[node] = OutEdges(ids[keep], durations[keep], headings[keep], cost[keep], h[ids][keep])
        return out

    def _static_out(self, node: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Targets, drive times [s] and headings [rad] of the shared roadmap's drives out of node (cached)."""
        got = self._static.get(node)
        if got is None:
            rm = self.roadmap
            nbrs = sorted(rm.adjacency[node])
            ids = np.asarray(nbrs, dtype=int)
            durations = np.asarray([self._duration(rm, node, v) for v in nbrs], dtype=float)
            d = rm.points[ids].reshape(-1, 2) - rm.points[node]
            got = self._static[node] = (ids, durations, np.arctan2(d[:, 1], d[:, 0]))
        return got

    def _duration(self, rm: Roadmap, u: int, v: int) -> float:
        """The rest-to-rest drive time [s] u -> v (the same number as WindowCache.drive(...).duration)."""
        return move_duration(tuple(rm.points[u]), tuple(rm.points[v]), self.model)

    def _search(self, rm: Roadmap, src: int, dst: int, start_heading: float | None, max_wait: float,
                max_arrival: float = math.inf, max_expansions: int = MAX_EXPANSIONS,
                key: tuple | None = None, weight: float = 1.0) -> TimedRoute | None:
        """A* with lazy edges: an expanded state's moves enter the heap one at a time, cheapest optimistic f
        (arrival + turn + drive + heuristic, no traffic) first, and a move's departure windows and its target's
        safe intervals are solved only when it is popped. Its real successors' f are never below the optimistic
        one, so states still leave the heap in f order and the first goal state popped is the earliest."""
        memo: dict[int, list[tuple[float, float]]] = {}
        outs: dict[int, OutEdges] = {}
        start_iv = self._intervals(rm, src, memo)
        if not start_iv or start_iv[0][0] > 0.0:
            return None
        goal_iv = self._intervals(rm, dst, memo)
        if not goal_iv or math.isfinite(goal_iv[-1][1]) or goal_iv[-1][0] > max_arrival + 1e-9:
            return None  # the goal is never clear for good (a committed robot parks too close), or not in time
        h = self._heuristic(rm, dst, key)  # after the checks above: a hopeless search costs no Dijkstra
        if src not in h or h[src] > max_arrival + 1e-9:
            return None
        hvec = np.full(len(rm), math.inf)
        hvec[list(h)] = list(h.values())
        model, turning = self.model, self.settings.turn_in_place
        rate, accel = model.max_angular_speed, model.max_angular_acceleration
        counter = itertools.count()
        heap: list[tuple] = [(weight * h[src], 0.0, next(counter), State(src, 0, -1), 0.0, None, 0.0)]
        closed: set[State] = set()
        reached: dict[tuple[int, int], list[tuple[float, float | None]]] = {}  # (node, interval): (arrival, heading)
        visits: dict[State, Visit] = {}
        expansions = 0

        def turn(a: float | None, b: float | None) -> float:
            if not turning or a is None or b is None:
                return 0.0
            return turn_duration(wrap_angle(b - a), model)

        while heap and expansions < max_expansions:
            entry = heapq.heappop(heap)
            if len(entry) == 5:  # a lazy move: (f, arrival, tie, Pending, rank)
                self._relax(rm, entry[3], entry[4], heap, counter, h, memo, outs, closed, max_wait, max_arrival,
                            weight)
                continue
            _, arrival, _, key, moved, from_key, depart = entry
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
            out = self._out_edges(rm, node, hvec, outs)
            if not len(out.nbrs):
                continue
            if turning and heading is not None:
                turns = profile_durations(np.abs((out.headings - heading + math.pi) % (2.0 * math.pi) - math.pi),
                                          rate, accel)
            else:
                turns = np.zeros(len(out.nbrs))
            ready = arrival + turns
            f = ready + out.cost
            ok = (ready <= end + 1e-9) & (f <= max_arrival + 1e-9)
            rank = np.nonzero(ok)[0]
            if not len(rank):
                continue
            if weight != 1.0:
                f = f + (weight - 1.0) * out.h
            rank = rank[np.argsort(f[rank], kind="stable")]
            pending = Pending(key, arrival, heading, moved, end, rank, f[rank])
            heapq.heappush(heap, (float(pending.f[0]) - 1e-9, arrival, next(counter), pending, 0))
        return None

    def _relax(self, rm: Roadmap, pending: Pending, k: int, heap: list, counter: Iterator[int], h: dict[int, float],
               memo: dict[int, list[tuple[float, float]]], outs: dict[int, OutEdges], closed: set[State],
               max_wait: float, max_arrival: float, weight: float = 1.0) -> None:
        """Solve the pending state's k-th cheapest move against the traffic (its real successors into the heap)
        and put its next move in line."""
        if k + 1 < len(pending.rank):
            heapq.heappush(heap, (float(pending.f[k + 1]) - 1e-9, pending.arrival, next(counter), pending, k + 1))
        key, arrival, end = pending.state, pending.arrival, pending.end
        node = key.node
        out = outs[node]
        e = int(pending.rank[k])
        nbr = int(out.nbrs[e])
        move = self.windows.drive(rm, node, nbr)
        duration = move.duration
        turning = self.settings.turn_in_place and pending.heading is not None
        ready = arrival + (turn_duration(wrap_angle(move.heading - pending.heading), self.model) if turning else 0.0)
        if ready > end:
            return
        if k % EDGE_BATCH == 0:  # solve this move and the next few of the same state in one vectorised pass
            batch = out.nbrs[pending.rank[k:k + EDGE_BATCH]].tolist()
            self.windows.prepare_nodes(rm, [v for v in batch if v not in memo])
            self.windows.prepare_edges(rm, node, batch)
        wlo, whi = self.windows.departures(node, nbr)
        for j, (s, e_) in enumerate(self._intervals(rm, nbr, memo)):
            if s - duration > end:
                break
            lo_d = max(ready, s - duration)
            hi_d = min(end, e_ - duration)
            if lo_d > hi_d:
                continue
            state = State(nbr, j, node)
            if state in closed:
                continue
            lo_d = earliest_outside(wlo, whi, lo_d, hi_d)
            if lo_d is None:
                continue
            arr = lo_d + duration
            mv = pending.moved + (ready - arrival) + duration
            if arr - mv > max_wait + 1e-9 or arr + h[nbr] > max_arrival + 1e-9:
                continue
            heapq.heappush(heap, (arr + weight * h[nbr], arr, next(counter), state, mv, key, lo_d))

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

