"""Safe-interval path planning (SIPP, Phillips and Likhachev 2011) on a visibility roadmap, in continuous time.

One robot is planned around the committed robots' timed trajectories (planner.fleet.traffic.Traffic). A search
state is a roadmap node, one of its *safe intervals* (when a robot standing there is clear of every committed
robot) and the node it came from (the heading decides the time to turn in place before the next move). A
move is a rest-to-rest straight drive to a node it sees, timed exactly like planner.fleet.schedule times a run
(trapezoidal profile, ramp breakpoints), after turning in place; the robot may wait at a node only inside a
safe interval. The search is A* on arrival time with a consistent heuristic (fastest roadmap time to the goal),
so the first goal state popped in the goal's last (endless) safe interval is the earliest arrival over the
roadmap given the committed robots.

Both the node safe intervals and the unsafe *departure windows* of a move are solved in closed form
(planner.fleet.windows), with numpy, against the committed linear pieces near the node or edge (STRtree
prefilter). Both are cached per node and per directed edge and updated with only the
pieces committed since, so a fleet is planned without any forward scanning in time. The departure windows of
all out-edges of an expanded node are solved in one vectorised pass, after an STRtree envelope query per edge
and an envelope test per pair of pieces. Each cached window records the committed robot it comes from, so a
robot the local search takes out of the traffic (Traffic.hide) is skipped on reading, and the caches stay valid
when it is put back. ``max_arrival`` bounds a search (states whose arrival plus heuristic exceed it are pruned).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import networkx as nx
import numpy as np
import shapely

from planner.fleet.conflicts import PieceState
from planner.fleet.schedule import ScheduleSettings, move_duration, ramp_breakpoints, turn_duration, wrap_angle
from planner.fleet.traffic import Traffic
from planner.fleet.windows import departure_windows, earliest_outside, safe_intervals, standing_windows
from planner.geometry import ConfigurationSpace, Point2, polygon_parts
from planner.paths.visibility import VisibilityGraph

#: Extra distance [m] the search keeps beyond the allowed one, so its plans pass the exact check with room.
SAFETY_SLACK = 1e-6
#: States expanded before the search gives up.
MAX_EXPANSIONS = 20000


# ----------------------------------------------------------------------------------------------------------------
# The roadmap


class Roadmap:
    """The visibility roadmap searched in time: the reduced visibility graph, every free-region vertex (waiting
    spots such as the back of a side pocket) linked to every node it sees, and straight runs along collinear
    edge chains (so a row of corners is driven through in one run, as a schedule would)."""

    def __init__(self, cspace: ConfigurationSpace, points: np.ndarray, adjacency: list[dict[int, float]]):
        self.cspace = cspace
        self.points = points
        self.adjacency = adjacency

    @classmethod
    def build(cls, cspace: ConfigurationSpace, graph: Any = None) -> Roadmap:
        """From a planner.visibility.VisibilityGraph of cspace (built here when not given or for another cspace)."""
        if graph is None or getattr(graph, "cspace", None) is not cspace:
            graph = VisibilityGraph(cspace)
        g = graph.graph
        corner_ids = [n for n in g.nodes if isinstance(n, (int, np.integer))]
        index = {n: k for k, n in enumerate(corner_ids)}
        points = np.asarray([g.nodes[n]["pos"] for n in corner_ids], dtype=float).reshape(-1, 2)
        adjacency: list[dict[int, float]] = [{} for _ in corner_ids]
        for u, v, w in g.edges(data="weight"):
            if u in index and v in index and u != v:
                adjacency[index[u]][index[v]] = float(w)
                adjacency[index[v]][index[u]] = float(w)
        roadmap = cls(cspace, points, adjacency)
        roadmap.add_points(free_region_vertices(cspace))
        roadmap.add_straight_runs()
        return roadmap

    @classmethod
    def chain(cls, cspace: ConfigurationSpace, path: Sequence[Point2]) -> Roadmap:
        """Only the given path: consecutive points linked (and collinear runs straight), for waits-only timing."""
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        roadmap = cls(cspace, np.zeros((0, 2)), [])
        ids = roadmap.add_points(pts, link=False)
        for a, b in zip(ids, ids[1:]):
            if a != b:
                w = float(np.linalg.norm(roadmap.points[a] - roadmap.points[b]))
                roadmap.adjacency[a][b] = roadmap.adjacency[b][a] = w
        roadmap.add_straight_runs()
        return roadmap

    def __len__(self) -> int:
        return len(self.points)

    def add_points(self, new: np.ndarray, *, link: bool = True) -> list[int]:
        """Add points (deduplicated; free ones only when linking), linked to every node they see; their ids."""
        new = np.asarray(new, dtype=float).reshape(-1, 2)
        if not len(new):
            return []
        if link:
            new = new[self.cspace.points_free(new)]
        existing = {(round(x, 9), round(y, 9)): k for k, (x, y) in enumerate(self.points.tolist())}
        ids: list[int] = []
        fresh: list[list[float]] = []
        for p in new.tolist():
            key = (round(p[0], 9), round(p[1], 9))
            if key not in existing:
                existing[key] = len(self.points) + len(fresh)
                fresh.append(p)
            ids.append(existing[key])
        if not fresh:
            return ids
        start = len(self.points)
        self.points = np.concatenate([self.points, np.asarray(fresh, dtype=float)])
        self.adjacency.extend({} for _ in fresh)
        if not link:
            return ids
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
                self.adjacency[a][b] = w
                self.adjacency[b][a] = w
        return ids

    def add_straight_runs(self) -> None:
        """Link the two ends of every chain of collinear edges directly (the straight run is free: it is the chain)."""
        changed = True
        while changed:
            changed = False
            for v in range(len(self.points)):
                nbrs = list(self.adjacency[v])
                if len(nbrs) < 2:
                    continue
                d = self.points[nbrs] - self.points[v]
                u = d / np.linalg.norm(d, axis=1)[:, None]
                cross = u[:, None, 0] * u[None, :, 1] - u[:, None, 1] * u[None, :, 0]
                dot = u @ u.T
                i, j = np.nonzero((np.abs(cross) < 1e-9) & (dot < -1 + 1e-9))
                for a, b in zip(i.tolist(), j.tolist()):
                    x, y = nbrs[a], nbrs[b]
                    if x < y and y not in self.adjacency[x]:
                        w = float(np.linalg.norm(self.points[x] - self.points[y]))
                        self.adjacency[x][y] = self.adjacency[y][x] = w
                        changed = True

    def copy(self) -> Roadmap:
        return Roadmap(self.cspace, self.points.copy(), [dict(a) for a in self.adjacency])


def free_region_vertices(cspace: ConfigurationSpace) -> np.ndarray:
    """Every vertex of the free region's rings (convex and concave): where a robot can step aside and wait."""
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


# ----------------------------------------------------------------------------------------------------------------
# The search


@dataclass(frozen=True)
class Route:
    """A timed route found by the search: stop points, the wait [s] at each (beyond turning), arrival [s]."""

    path: tuple[Point2, ...]
    waits: tuple[float, ...]
    arrival: float
    expansions: int


class SafeIntervalPlanner:
    """SIPP for one robot at a time against a growing Traffic; node and edge windows cached across robots.

    Node ids below ``static`` belong to the shared roadmap and keep their cached windows from one robot to
    the next (updated with the pieces committed since); a robot's own extra nodes (start, goal, detours)
    are cached for that robot only.
    """

    def __init__(self, roadmap: Roadmap, traffic: Traffic, model, settings: ScheduleSettings):
        self.roadmap = roadmap
        self.static = len(roadmap)
        self.traffic = traffic
        self.model = model
        self.settings = settings
        self.allowed = traffic.allowed + SAFETY_SLACK
        self._nodes: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        self._edges: dict[tuple[int, int], tuple[int, np.ndarray, np.ndarray]] = {}
        self._moves: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]] = {}
        self._own: list[tuple[dict, Any]] = []  # cache entries of the current robot's own nodes (forget)
        self._graph = nx.Graph()
        for u, nbrs in enumerate(roadmap.adjacency):
            for v, w in nbrs.items():
                if u < v:
                    self._graph.add_edge(u, v, time=move_duration((0.0, 0.0), (w, 0.0), model))
        self.expansions = 0

    # -- windows ---------------------------------------------------------------------------------------------

    def prepare_nodes(self, rm: Roadmap, nodes: Sequence[int]) -> None:
        """Bring the cached standing windows of nodes up to date, in one query and one closed-form pass."""
        pieces, n = self.traffic.pieces, len(self.traffic.pieces)
        todo = [k for k in nodes if self._nodes.get(k, (-1,))[0] != n]
        if not todo:
            return
        empty = np.zeros(0)
        seen = np.asarray([self._nodes.get(k, (0,))[0] for k in todo])
        if n == 0:
            for k in todo:
                self._nodes[k] = (0, empty, empty, empty.astype(int))
                if k >= self.static:
                    self._own.append((self._nodes, k))
            return
        ni, pj = self.traffic.tree.query(shapely.points(rm.points[todo]), predicate="dwithin", distance=self.allowed)
        keep = pj >= seen[ni]
        ni, pj = ni[keep], pj[keep]
        lo, hi = standing_windows(rm.points[np.asarray(todo)[ni]], pieces.p0[pj], pieces.v[pj], pieces.t0[pj], pieces.t1[pj],
                                  pieces.state[pj] == PieceState.MOVING, self.allowed)
        self._store(self._nodes, todo, ni, lo, hi, pieces.robot[pj], n)

    def _store(self, cache: dict, keys: list, owner: np.ndarray, lo: np.ndarray, hi: np.ndarray, who: np.ndarray,
               n: int) -> None:
        """Append each key's new windows (owner: position in keys; who: the committed robot's index) to its
        cached ones, now seen up to n pieces."""
        keep = (lo < hi) & (hi > 0.0)
        owner, lo, hi, who = owner[keep], lo[keep], hi[keep], who[keep]
        order = np.argsort(owner, kind="stable")
        owner, lo, hi, who = owner[order], lo[order], hi[order], who[order]
        cuts = np.searchsorted(owner, np.arange(len(keys) + 1))
        static = self.static
        for k, key in enumerate(keys):
            a, b = cuts[k], cuts[k + 1]
            old = cache.get(key)
            if old is None and (key >= static if cache is self._nodes else max(key) >= static):
                self._own.append((cache, key))
            if old is None or old[0] == 0 or not len(old[1]):
                cache[key] = (n, lo[a:b], hi[a:b], who[a:b])
            elif a == b:
                cache[key] = (n, old[1], old[2], old[3])
            else:
                cache[key] = (n, np.concatenate([old[1], lo[a:b]]), np.concatenate([old[2], hi[a:b]]),
                              np.concatenate([old[3], who[a:b]]))

    def _live(self, entry: tuple) -> tuple[np.ndarray, np.ndarray]:
        """A cached entry's windows (lo, hi) of the committed robots that still count (Traffic.hide)."""
        _, lo, hi, who = entry
        if not self.traffic.hidden or not len(who):
            return lo, hi
        keep = self.traffic.live(who)
        return lo[keep], hi[keep]

    def node_windows(self, rm: Roadmap, node: int) -> tuple[np.ndarray, np.ndarray]:
        """Open windows [s] when a robot standing at node is too close to a committed robot (may overlap)."""
        self.prepare_nodes(rm, [node])
        return self._live(self._nodes[node])

    def intervals(self, rm: Roadmap, node: int, memo: dict[int, list[tuple[float, float]]]) -> list[tuple[float, float]]:
        if node not in memo:
            memo[node] = safe_intervals(*self.node_windows(rm, node))
        return memo[node]

    def _move(self, rm: Roadmap, u: int, v: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]:
        """My linear pieces of the rest-to-rest drive u -> v (start points, velocities, start times, durations),
        its total time [s] and heading [rad]."""
        key = (u, v)
        move = self._moves.get(key)
        if move is None:
            a, b = rm.points[u], rm.points[v]
            length = float(np.linalg.norm(b - a))
            marks = ramp_breakpoints(length, self.model.max_speed, self.model.max_acceleration, self.settings.ramp_pieces)
            total = move_duration(tuple(a), tuple(b), self.model)
            s = np.asarray([0.0] + [m for m, _ in marks] + [length])
            t = np.asarray([0.0] + [m for _, m in marks] + [total])
            unit = (b - a) / length
            pts = a[None, :] + s[:, None] * unit[None, :]
            dt = np.diff(t)
            vel = (pts[1:] - pts[:-1]) / dt[:, None]
            move = self._moves[key] = (pts[:-1], vel, t[:-1], dt, total, math.atan2(float(unit[1]), float(unit[0])))
            if u >= self.static or v >= self.static:
                self._own.append((self._moves, key))
        return move

    def prepare_edges(self, rm: Roadmap, u: int, targets: Sequence[int]) -> None:
        """Bring the cached departure windows of the drives u -> v (v in targets) up to date, all at once."""
        pieces, n = self.traffic.pieces, len(self.traffic.pieces)
        keys = [(u, v) for v in targets if self._edges.get((u, v), (-1,))[0] != n]
        if not keys:
            return
        empty = np.zeros(0)
        if n == 0:
            for key in keys:
                self._edges[key] = (0, empty, empty, empty.astype(int))
                if max(key) >= self.static:
                    self._own.append((self._edges, key))
            return
        seen = np.asarray([self._edges.get(key, (0,))[0] for key in keys])
        # prefilter by envelopes grown by the allowed distance (cheaper than an exact dwithin on long segments;
        # the closed form discards the rest)
        ends = rm.points[[v for _, v in keys]]
        lo_xy = np.minimum(rm.points[u][None], ends) - self.allowed
        hi_xy = np.maximum(rm.points[u][None], ends) + self.allowed
        tree = self.traffic.tree
        ei, pj = tree.query(shapely.box(lo_xy[:, 0], lo_xy[:, 1], hi_xy[:, 0], hi_xy[:, 1]))
        keep = pj >= seen[ei]  # hidden robots too: the cache must stay valid when they are shown again
        ei, pj = ei[keep], pj[keep]
        moves = [self._move(rm, *key) for key in keys]
        count = np.asarray([len(m[0]) for m in moves])
        offset = np.concatenate([[0], np.cumsum(count)[:-1]])
        a = np.concatenate([m[0] for m in moves])
        w = np.concatenate([m[1] for m in moves])
        s0 = np.concatenate([m[2] for m in moves])
        h = np.concatenate([m[3] for m in moves])
        reps = count[ei]
        total = int(reps.sum())
        first = np.repeat(np.cumsum(reps) - reps, reps)
        mine = np.repeat(offset[ei], reps) + (np.arange(total) - first)
        theirs = np.repeat(pj, reps)
        owner = np.repeat(ei, reps)
        if total:  # and per pair of pieces, by envelopes: a far pair has no window whatever the departure
            b = a + w * h[:, None]
            my_lo, my_hi = np.minimum(a, b) - self.allowed, np.maximum(a, b) + self.allowed
            their_lo, their_hi = np.minimum(pieces.p0, pieces.p1), np.maximum(pieces.p0, pieces.p1)
            near = np.all((my_lo[mine] <= their_hi[theirs]) & (their_lo[theirs] <= my_hi[mine]), axis=1)
            mine, theirs, owner = mine[near], theirs[near], owner[near]
        lo, hi = departure_windows(a[mine], w[mine], s0[mine], h[mine], pieces.p0[theirs], pieces.v[theirs],
                                   pieces.t0[theirs], pieces.t1[theirs], pieces.state[theirs] == PieceState.MOVING, self.allowed)
        self._store(self._edges, keys, owner, lo, hi, pieces.robot[theirs], n)

    def edge_windows(self, rm: Roadmap, u: int, v: int) -> tuple[np.ndarray, np.ndarray]:
        """Open windows of departure times [s] at which the drive u -> v runs into a committed robot (may overlap)."""
        self.prepare_edges(rm, u, [v])
        return self._live(self._edges[(u, v)])

    def forget(self) -> None:
        """Drop the cached windows and moves of one robot's own nodes (numbered from static)."""
        for cache, key in self._own:
            cache.pop(key, None)
        self._own = []

    # -- search ----------------------------------------------------------------------------------------------

    def plan(self, start: Point2, goal: Point2, *, start_heading: float | None, extra: np.ndarray | None = None,
             legs: Sequence[tuple[Point2, Point2]] = (), max_wait: float = math.inf, max_arrival: float = math.inf,
             max_expansions: int = MAX_EXPANSIONS) -> Route | None:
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
            self.forget()
        if route is not None:  # the exact start and goal, not a roadmap node within 1e-9 m of them
            path = (tuple(map(float, start)), *route.path[1:-1], tuple(map(float, goal)))
            route = Route(path=path if len(route.path) > 1 else path[:1], waits=route.waits, arrival=route.arrival,
                          expansions=route.expansions)
        return route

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
                max_arrival: float = math.inf, max_expansions: int = MAX_EXPANSIONS) -> Route | None:
        h = self._heuristic(rm, dst)
        if src not in h or h[src] > max_arrival + 1e-9:
            return None
        memo: dict[int, list[tuple[float, float]]] = {}
        start_iv = self.intervals(rm, src, memo)
        if not start_iv or start_iv[0][0] > 0.0:
            return None
        model, turning = self.model, self.settings.turn_in_place
        counter = itertools.count()
        # heap entry: (f, arrival, tie, node, interval, prev, motion time, parent key, departure)
        heap: list[tuple] = [(h[src], 0.0, next(counter), src, 0, -1, 0.0, None, 0.0)]
        closed: set[tuple[int, int, int]] = set()
        reached: dict[tuple[int, int], list[tuple[float, float | None]]] = {}
        parent: dict[tuple[int, int, int], tuple[Any, float, float]] = {}
        expansions = 0

        def turn(a: float | None, b: float | None) -> float:
            if not turning or a is None or b is None:
                return 0.0
            return turn_duration(wrap_angle(b - a), model)

        while heap and expansions < max_expansions:
            f, arrival, _, node, iv, prev, moved, from_key, depart = heapq.heappop(heap)
            key = (node, iv, prev)
            if key in closed:
                continue
            heading = self._move(rm, prev, node)[5] if prev >= 0 else start_heading
            # dominated: a state here in this interval arrived early enough to turn to this heading by now
            others = reached.setdefault((node, iv), [])
            if any(t + turn(hd, heading) <= arrival + 1e-9 for t, hd in others):
                continue
            others.append((arrival, heading))
            closed.add(key)
            parent[key] = (from_key, arrival, depart)
            expansions += 1
            end = self.intervals(rm, node, memo)[iv][1]
            if node == dst and not math.isfinite(end):
                self.expansions += expansions
                return self._route(rm, key, parent, start_heading, expansions)
            nbrs = [v for v in rm.adjacency[node] if v in h]
            self.prepare_nodes(rm, [v for v in nbrs if v not in memo])
            self.prepare_edges(rm, node, nbrs)
            for nbr in nbrs:
                move = self._move(rm, node, nbr)
                duration = move[4]
                ready = arrival + turn(heading, move[5])
                if ready > end:
                    continue
                wlo, whi = self._live(self._edges[(node, nbr)])
                for j, (s, e) in enumerate(self.intervals(rm, nbr, memo)):
                    if s - duration > end:
                        break
                    lo_d = max(ready, s - duration)
                    hi_d = min(end, e - duration)
                    if lo_d > hi_d or (nbr, j, node) in closed:
                        continue
                    lo_d = earliest_outside(wlo, whi, lo_d, hi_d)
                    if lo_d is None:
                        continue
                    arr = lo_d + duration
                    mv = moved + (ready - arrival) + duration
                    if arr - mv > max_wait + 1e-9 or arr + h[nbr] > max_arrival + 1e-9:
                        continue
                    heapq.heappush(heap, (arr + h[nbr], arr, next(counter), nbr, j, node, mv, key, lo_d))
        self.expansions += expansions
        return None

    def _route(self, rm: Roadmap, key, parent, start_heading: float | None, expansions: int) -> Route:
        chain = []  # (node, arrival, departure from the previous node)
        while key is not None:
            from_key, arrival, departed = parent[key]
            chain.append((key[0], arrival, departed))
            key = from_key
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
            waits[k] = max(0.0, chain[k + 1][2] - chain[k][1] - turn)
            heading = out
        path = tuple((float(pts[n][0]), float(pts[n][1])) for n, _, _ in chain)
        return Route(path=path, waits=tuple(waits), arrival=float(chain[-1][1]), expansions=expansions)
