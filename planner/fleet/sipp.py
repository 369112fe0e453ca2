"""Safe-interval path planning (SIPP, Phillips and Likhachev 2011) on a visibility roadmap, in continuous time.

One robot is planned around the committed robots' timed trajectories (planner.conflicts.Traffic). A search
state is a roadmap node, one of its *safe intervals* (when a robot standing there is clear of every committed
robot) and the node it came from (the heading decides the time to turn in place before the next move). A
move is a rest-to-rest straight drive to a node it sees, timed exactly like planner.fleet.schedule times a run
(trapezoidal profile, ramp breakpoints), after turning in place; the robot may wait at a node only inside a
safe interval. The search is A* on arrival time with a consistent heuristic (fastest roadmap time to the goal),
so the first goal state popped in the goal's last (endless) safe interval is the earliest arrival over the
roadmap given the committed robots.

Both the node safe intervals and the unsafe *departure windows* of a move are solved in closed form, with
numpy, against the committed linear pieces near the node or edge (STRtree prefilter): a standing robot is too
close while a quadratic in time is negative; a move departing at d runs into a piece for d in one open
interval, found as the extent of ``t - s`` over the convex set {(s, t): the two centres are closer than
allowed} within the rectangle of both pieces' time spans (extremes on the rectangle's sides or at the
ellipse's two extreme points). Both are cached per node and per directed edge and updated with only the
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

from planner.fleet.conflicts import MOVING, Traffic
from planner.fleet.schedule import ScheduleSettings, move_duration, ramp_breakpoints, turn_duration, wrap_angle
from planner.geometry import ConfigurationSpace, Point2, polygon_parts
from planner.paths.visibility import VisibilityGraph

#: Extra distance [m] the search keeps beyond the allowed one, so its plans pass the exact check with room.
SAFETY_SLACK = 1e-6
#: Departure windows closer than this [s] merge into one.
MERGE_TOLERANCE = 1e-9
#: States expanded before the search gives up.
MAX_EXPANSIONS = 20000


# ----------------------------------------------------------------------------------------------------------------
# Closed-form windows (pure math on arrays)


def merge_windows(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted, disjoint union of the open windows (lo[k], hi[k]); windows that touch merge.

    >>> merge_windows(np.array([3.0, 0.0, 1.0, 8.0]), np.array([4.0, 2.0, 2.5, 9.0]))
    (array([0., 3., 8.]), array([2.5, 4. , 9. ]))
    """
    keep = lo < hi
    lo, hi = lo[keep], hi[keep]
    if len(lo) < 2:
        return lo.astype(float), hi.astype(float)
    order = np.argsort(lo, kind="stable")
    lo, hi = lo[order], hi[order]
    run = np.maximum.accumulate(hi)
    new = np.concatenate([[True], lo[1:] > run[:-1] + MERGE_TOLERANCE])
    starts = np.nonzero(new)[0]
    return lo[starts], np.maximum.reduceat(hi, starts)


def earliest_outside(lo: np.ndarray, hi: np.ndarray, t: float, latest: float) -> float | None:
    """The earliest time >= t and <= latest outside every open window (lo[k], hi[k]) (any order, may overlap), or None.

    >>> lo, hi = np.array([5.0, 1.0, 1.5]), np.array([7.0, 2.0, 3.0])
    >>> earliest_outside(lo, hi, 0.5, 9.0), earliest_outside(lo, hi, 1.2, 9.0), earliest_outside(lo, hi, 5.5, 6.0)
    (0.5, 3.0, None)
    """
    if not len(lo):
        return t if t <= latest else None
    while True:
        inside = (lo < t) & (hi > t)
        if not inside.any():
            return t if t <= latest else None
        t = float(hi[inside].max())
        if t > latest:
            return None


def standing_windows(point: np.ndarray, q: np.ndarray, v: np.ndarray, t0: np.ndarray, t1: np.ndarray,
                     moving: np.ndarray, allowed: float) -> tuple[np.ndarray, np.ndarray]:
    """Open windows [s] when a robot standing at point (one, or one per piece) is closer than allowed to each piece.

    A piece is at q + v (t - t0) over [t0, t1] (standing: at q, ends may be infinite).

    >>> lo, hi = standing_windows(np.array([5.0, 0.0]), np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]),
    ...                           np.array([0.0]), np.array([10.0]), np.array([True]), 0.65)
    >>> [round(float(x), 6) for x in (lo[0], hi[0])]
    [4.35, 5.65]
    """
    f = q - point
    a = np.einsum("ij,ij->i", v, v)
    b = 2.0 * np.einsum("ij,ij->i", f, v)
    c = np.einsum("ij,ij->i", f, f) - allowed * allowed
    lo = np.full(len(q), np.inf)
    hi = np.full(len(q), -np.inf)
    still = ~moving
    inside = still & (c < 0)
    lo[inside], hi[inside] = t0[inside], t1[inside]
    m = moving & (a > 0)
    if m.any():
        disc = b[m] * b[m] - 4.0 * a[m] * c[m]
        ok = disc > 0
        root = np.sqrt(np.maximum(disc, 0.0))
        y1 = np.maximum((-b[m] - root) / (2.0 * a[m]), 0.0)
        y2 = np.minimum((-b[m] + root) / (2.0 * a[m]), t1[m] - t0[m])
        ok &= y1 < y2
        lo_m, hi_m = np.where(ok, t0[m] + y1, np.inf), np.where(ok, t0[m] + y2, -np.inf)
        lo[m], hi[m] = lo_m, hi_m
    return lo, hi


def _interval_1d(a: np.ndarray, b: np.ndarray, c: np.ndarray, top: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a x^2 + b x + c < 0 within [0, top] (a > 0): (x1, x2, nonempty)."""
    disc = b * b - 4.0 * a * c
    ok = (disc > 0) & (a > 0)
    safe_a = np.where(a > 0, a, 1.0)
    root = np.sqrt(np.maximum(disc, 0.0))
    x1 = np.maximum((-b - root) / (2.0 * safe_a), 0.0)
    x2 = np.minimum((-b + root) / (2.0 * safe_a), top)
    return x1, x2, ok & (x1 < x2)


def departure_windows(a: np.ndarray, w: np.ndarray, s0: np.ndarray, h: np.ndarray, q: np.ndarray, v: np.ndarray,
                      t0: np.ndarray, t1: np.ndarray, moving: np.ndarray, allowed: float) -> tuple[np.ndarray, np.ndarray]:
    """Departure times d [s] for which my piece k runs closer than allowed to their piece j (pairs k[i], j[i]).

    My piece (after departing at d) is at a + w x for x = s - s0 in [0, h], s the time since departure; theirs
    at q + v y for y = t - t0 in [0, t1 - t0] (standing: v = 0, ends may be infinite). They are too close for
    d in one open window (lo, hi): d = t0 - s0 + (y - x) over the convex set {|a - q + w x - v y| < allowed}
    of the (x, y) rectangle; its extremes lie on the rectangle's four sides or at the ellipse's extreme points.
    Arrays are per pair; an empty window has lo >= hi.

    >>> # crossing at (5, 5) at 1 m/s: my 10 m piece from (0, 5) vs theirs from (5, 0) at t = 0 -> too close
    >>> # for |d| < 0.65 sqrt(2)
    >>> lo, hi = departure_windows(np.array([[0.0, 5.0]]), np.array([[1.0, 0.0]]), np.array([0.0]), np.array([10.0]),
    ...                            np.array([[5.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([0.0]), np.array([10.0]),
    ...                            np.array([True]), 0.65)
    >>> round(float(lo[0]), 6), round(float(hi[0]), 6), round(0.65 * math.sqrt(2), 6)
    (-0.919239, 0.919239, 0.919239)
    """
    n = len(a)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    r2 = allowed * allowed
    e = a - q
    ww = np.einsum("ij,ij->i", w, w)
    still = ~moving
    if still.any():
        es, ws = e[still], w[still]
        x1, x2, ok = _interval_1d(ww[still], 2.0 * np.einsum("ij,ij->i", ws, es), np.einsum("ij,ij->i", es, es) - r2, h[still])
        lo_s = np.where(ok, t0[still] - s0[still] - x2, np.inf)
        hi_s = np.where(ok, t1[still] - s0[still] - x1, -np.inf)
        lo[still], hi[still] = lo_s, hi_s
    if moving.any():
        m = moving
        em, wm, vm, hm = e[m], w[m], v[m], h[m]
        p = len(em)
        length = t1[m] - t0[m]
        zero = np.zeros(p)
        # the four sides, stacked: x = 0, x = h (a quadratic in y); y = 0, y = t1 - t0 (a quadratic in x)
        fixed = np.concatenate([zero, hm, zero, length])
        on_x = np.arange(4 * p) < 2 * p
        ev, wv, vv4, top = np.tile(em, (4, 1)), np.tile(wm, (4, 1)), np.tile(vm, (4, 1)), np.concatenate([length, length, hm, hm])
        off = np.where(on_x[:, None], ev + wv * fixed[:, None], ev - vv4 * fixed[:, None])
        dirv = np.where(on_x[:, None], -vv4, wv)
        qa = dirv[:, 0] * dirv[:, 0] + dirv[:, 1] * dirv[:, 1]
        qb = 2.0 * (off[:, 0] * dirv[:, 0] + off[:, 1] * dirv[:, 1])
        qc = off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1] - r2
        r1, r2_, ok = _interval_1d(qa, qb, qc, top)
        # objective y - x at both roots: sides x = c: root - c; sides y = c: c - root
        sign = np.where(on_x, 1.0, -1.0)
        base = np.where(on_x, -fixed, fixed)
        v1, v2 = base + sign * r1, base + sign * r2_
        cand_lo = np.where(ok, np.minimum(v1, v2), np.inf).reshape(4, p).min(axis=0)
        cand_hi = np.where(ok, np.maximum(v1, v2), -np.inf).reshape(4, p).max(axis=0)
        # interior: the ellipse |e + M z| = allowed, M = [w, -v], at its two extremes of y - x
        det = vm[:, 0] * wm[:, 1] - wm[:, 0] * vm[:, 1]
        n0, n1 = vm[:, 1] - wm[:, 1], wm[:, 0] - vm[:, 0]
        norm = np.hypot(n0, n1)
        good = (np.abs(det) > 1e-15) & (norm > 0)
        if good.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                safe_det = np.where(good, det, 1.0)
                n0, n1 = n0 / np.where(good, norm, 1.0), n1 / np.where(good, norm, 1.0)
                for sgn in (1.0, -1.0):
                    a0 = sgn * allowed * n0 - em[:, 0]
                    a1 = sgn * allowed * n1 - em[:, 1]
                    x = (-vm[:, 1] * a0 + vm[:, 0] * a1) / safe_det
                    y = (-wm[:, 1] * a0 + wm[:, 0] * a1) / safe_det
                    inside = good & (x >= 0) & (x <= hm) & (y >= 0) & (y <= length)
                    val = np.where(inside, y - x, 0.0)
                    cand_lo = np.where(inside, np.minimum(cand_lo, val), cand_lo)
                    cand_hi = np.where(inside, np.maximum(cand_hi, val), cand_hi)
        shift = t0[m] - s0[m]
        ok = cand_lo < cand_hi
        lo[m] = np.where(ok, shift + cand_lo, np.inf)
        hi[m] = np.where(ok, shift + cand_hi, -np.inf)
    return lo, hi


def safe_intervals(lo: np.ndarray, hi: np.ndarray) -> list[tuple[float, float]]:
    """The complement over [0, inf) of open windows (any order, may overlap): the safe intervals [s] of a node.

    >>> safe_intervals(np.array([4.0, -np.inf, 4.5]), np.array([5.0, 1.0, 6.0]))
    [(1.0, 4.0), (6.0, inf)]
    """
    out, t = [], 0.0
    order = np.argsort(lo, kind="stable")
    for w0, w1 in zip(lo[order].tolist(), hi[order].tolist()):
        if w1 <= t:
            continue
        if w0 > t:
            out.append((t, w0))
        t = max(t, w1)
        if not math.isfinite(t):
            return out
    out.append((t, math.inf))
    return out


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
                                  pieces.state[pj] == MOVING, self.allowed)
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
                                   pieces.t0[theirs], pieces.t1[theirs], pieces.state[theirs] == MOVING, self.allowed)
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
