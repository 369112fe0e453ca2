"""Safe-interval path planning (SIPP, Phillips and Likhachev 2011) on a visibility roadmap, in continuous time.

One robot is planned around the committed robots' timed trajectories (planner.conflicts.Traffic). A search
state is a roadmap node, one of its *safe intervals* (when a robot standing there is clear of every committed
robot) and the node it came from (the heading decides the time to turn in place before the next move). A
move is a rest-to-rest straight drive to a node it sees, timed exactly like planner.schedule times a run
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
pieces committed since, so a fleet is planned without any forward scanning in time. Edges are evaluated
lazily: a successor is queued with its optimistic departure and its edge checked when it comes off the queue.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import Any, Sequence

import networkx as nx
import numpy as np
import shapely

from planner.conflicts import MOVING, Pieces, Traffic
from planner.geometry import ConfigurationSpace, Point2, polygon_parts
from planner.schedule import ScheduleSettings, move_duration, ramp_breakpoints, turn_duration, wrap_angle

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
    """The earliest time >= t and <= latest outside every merged open window (lo, hi), or None.

    >>> lo, hi = np.array([1.0, 5.0]), np.array([2.0, 7.0])
    >>> earliest_outside(lo, hi, 0.5, 9.0), earliest_outside(lo, hi, 1.5, 9.0), earliest_outside(lo, hi, 5.5, 6.0)
    (0.5, 2.0, None)
    """
    k = int(np.searchsorted(hi, t, side="right"))
    if k < len(lo) and lo[k] < t:
        t = float(hi[k])
    return t if t <= latest else None


def standing_windows(point: np.ndarray, q: np.ndarray, v: np.ndarray, t0: np.ndarray, t1: np.ndarray,
                     moving: np.ndarray, allowed: float) -> tuple[np.ndarray, np.ndarray]:
    """Open windows [s] when a robot standing at point is closer than allowed to each piece.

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
        length = t1[m] - t0[m]
        vv = np.einsum("ij,ij->i", vm, vm)
        wwm = ww[m]
        best_lo = np.full(len(em), np.inf)
        best_hi = np.full(len(em), -np.inf)

        def take(value: np.ndarray, ok: np.ndarray) -> None:
            np.minimum(best_lo, np.where(ok, value, np.inf), out=best_lo)
            np.maximum(best_hi, np.where(ok, value, -np.inf), out=best_hi)

        for x0 in (np.zeros(len(em)), hm):  # sides x = 0 and x = h: a quadratic in y
            f = em + wm * x0[:, None]
            y1, y2, ok = _interval_1d(vv, -2.0 * np.einsum("ij,ij->i", f, vm), np.einsum("ij,ij->i", f, f) - r2, length)
            take(y1 - x0, ok)
            take(y2 - x0, ok)
        for y0 in (np.zeros(len(em)), length):  # sides y = 0 and y = t1 - t0: a quadratic in x
            g = em - vm * y0[:, None]
            x1, x2, ok = _interval_1d(wwm, 2.0 * np.einsum("ij,ij->i", g, wm), np.einsum("ij,ij->i", g, g) - r2, hm)
            take(y0 - x2, ok)
            take(y0 - x1, ok)
        # interior: the ellipse |e + M z| = allowed, M = [w, -v], at its extremes of y - x
        det = vm[:, 0] * wm[:, 1] - wm[:, 0] * vm[:, 1]
        nx_, ny_ = vm[:, 1] - wm[:, 1], wm[:, 0] - vm[:, 0]
        norm = np.hypot(nx_, ny_)
        good = (np.abs(det) > 1e-15) & (norm > 0)
        if good.any():
            d_, n0, n1 = det[good], nx_[good] / norm[good], ny_[good] / norm[good]
            eg, wg, vg = em[good], wm[good], vm[good]
            for sign in (1.0, -1.0):
                r0 = sign * allowed * n0 - eg[:, 0]
                r1 = sign * allowed * n1 - eg[:, 1]
                x = (-vg[:, 1] * r0 + vg[:, 0] * r1) / d_
                y = (-wg[:, 1] * r0 + wg[:, 0] * r1) / d_
                inside = (x >= 0) & (x <= hm[good]) & (y >= 0) & (y <= length[good])
                value = np.full(len(em), np.nan)
                ok = np.zeros(len(em), dtype=bool)
                value[good], ok[good] = y - x, inside
                take(np.nan_to_num(value), ok)
        off = t0[m] - s0[m]
        ok = best_lo < best_hi
        lo[m] = np.where(ok, off + best_lo, np.inf)
        hi[m] = np.where(ok, off + best_hi, -np.inf)
    return lo, hi


def safe_intervals(lo: np.ndarray, hi: np.ndarray) -> list[tuple[float, float]]:
    """The complement over [0, inf) of merged open windows: the safe intervals [s] of a node.

    >>> safe_intervals(np.array([-np.inf, 4.0]), np.array([1.0, 6.0]))
    [(1.0, 4.0), (6.0, inf)]
    """
    out, t = [], 0.0
    for w0, w1 in zip(lo.tolist(), hi.tolist()):
        if w1 <= t:
            continue
        if w0 > t:
            out.append((t, w0))
        t = w1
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
    def build(cls, cspace: ConfigurationSpace, graph: Any = None) -> "Roadmap":
        """From a planner.visibility.VisibilityGraph of cspace (built here when not given or for another cspace)."""
        from planner.visibility import VisibilityGraph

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
    def chain(cls, cspace: ConfigurationSpace, path: Sequence[Point2]) -> "Roadmap":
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

    def copy(self) -> "Roadmap":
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
        self._graph = nx.Graph()
        for u, nbrs in enumerate(roadmap.adjacency):
            for v, w in nbrs.items():
                if u < v:
                    self._graph.add_edge(u, v, time=move_duration((0.0, 0.0), (w, 0.0), model))
        self.expansions = 0

    # -- windows ---------------------------------------------------------------------------------------------

    def _new_pieces(self, geometry, seen: int) -> tuple[Pieces, np.ndarray, int]:
        pieces = self.traffic.pieces
        n = len(pieces)
        if n == seen:
            return pieces, np.zeros(0, dtype=int), n
        idx = self.traffic.tree.query(geometry, predicate="dwithin", distance=self.allowed)
        return pieces, idx[idx >= seen], n

    def node_windows(self, rm: Roadmap, node: int) -> tuple[np.ndarray, np.ndarray]:
        seen, lo, hi = self._nodes.get(node, (0, np.zeros(0), np.zeros(0)))
        pieces, idx, n = self._new_pieces(shapely.points(rm.points[node]), seen)
        if len(idx):
            nlo, nhi = standing_windows(rm.points[node], pieces.p0[idx], pieces.v[idx], pieces.t0[idx], pieces.t1[idx],
                                        pieces.state[idx] == MOVING, self.allowed)
            lo, hi = merge_windows(np.concatenate([lo, nlo]), np.concatenate([hi, nhi]))
        if n != seen:
            self._nodes[node] = (n, lo, hi)
        return lo, hi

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
        return move

    def edge_windows(self, rm: Roadmap, u: int, v: int) -> tuple[np.ndarray, np.ndarray]:
        """Merged open windows of departure times [s] at which the drive u -> v runs into a committed robot."""
        entry = self._edges.get((u, v))
        n = len(self.traffic.pieces)
        if entry is not None and entry[0] == n:
            return entry[1], entry[2]
        seen, lo, hi = entry if entry is not None else (0, np.zeros(0), np.zeros(0))
        pieces, idx, n = self._new_pieces(shapely.linestrings(rm.points[[u, v]]), seen)
        if len(idx):
            a, w, s0, h, _, _ = self._move(rm, u, v)
            k = np.repeat(np.arange(len(a)), len(idx))
            j = np.tile(idx, len(a))
            nlo, nhi = departure_windows(a[k], w[k], s0[k], h[k], pieces.p0[j], pieces.v[j], pieces.t0[j], pieces.t1[j],
                                         pieces.state[j] == MOVING, self.allowed)
            lo, hi = merge_windows(np.concatenate([lo, nlo]), np.concatenate([hi, nhi]))
        self._edges[(u, v)] = (n, lo, hi)
        return lo, hi

    def _edge_current(self, u: int, v: int) -> bool:
        entry = self._edges.get((u, v))
        return entry is not None and entry[0] == len(self.traffic.pieces)

    def forget(self, nodes_from: int) -> None:
        """Drop the cached windows of nodes numbered from nodes_from (one robot's own nodes)."""
        self._nodes = {k: x for k, x in self._nodes.items() if k < nodes_from}
        self._edges = {k: x for k, x in self._edges.items() if k[0] < nodes_from and k[1] < nodes_from}
        self._moves = {k: x for k, x in self._moves.items() if k[0] < nodes_from and k[1] < nodes_from}

    # -- search ----------------------------------------------------------------------------------------------

    def plan(self, start: Point2, goal: Point2, *, start_heading: float | None, extra: np.ndarray | None = None,
             max_wait: float = math.inf) -> Route | None:
        """The earliest-arriving timed route from start to goal around the traffic, or None.

        extra: more nodes for this robot only (its planner path, detour nodes), linked to every node they see;
        max_wait [s]: routes that wait longer in total are pruned.
        """
        rm = self.roadmap.copy()
        ends = np.asarray([start, goal], dtype=float)
        if not rm.cspace.points_free(ends).all():
            return None
        src, dst = rm.add_points(ends)
        if extra is not None and len(extra):
            rm.add_points(np.asarray(extra, dtype=float).reshape(-1, 2))
        try:
            route = self._search(rm, src, dst, start_heading, max_wait)
        finally:
            self.forget(self.static)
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

    def _search(self, rm: Roadmap, src: int, dst: int, start_heading: float | None, max_wait: float) -> Route | None:
        h = self._heuristic(rm, dst)
        if src not in h:
            return None
        memo: dict[int, list[tuple[float, float]]] = {}
        start_iv = self.intervals(rm, src, memo)
        if not start_iv or start_iv[0][0] > 0.0:
            return None
        model, turning = self.model, self.settings.turn_in_place
        pts = rm.points
        counter = itertools.count()
        # heap entry: (f, arrival, tie, node, interval, prev, motion time, parent key, departure, latest departure, checked)
        heap: list[tuple] = [(h[src], 0.0, next(counter), src, 0, -1, 0.0, None, 0.0, 0.0, True)]
        closed: set[tuple[int, int, int]] = set()
        reached: dict[tuple[int, int], list[tuple[float, float | None]]] = {}
        parent: dict[tuple[int, int, int], tuple[Any, float, float]] = {}
        expansions = 0

        def turn(a: float | None, b: float | None) -> float:
            if not turning or a is None or b is None:
                return 0.0
            return turn_duration(wrap_angle(b - a), model)

        while heap and expansions < MAX_EXPANSIONS:
            f, arrival, _, node, iv, prev, moved, from_key, depart, latest, checked = heapq.heappop(heap)
            key = (node, iv, prev)
            if key in closed:
                continue
            if not checked:
                lo, hi = self.edge_windows(rm, prev, node)
                real = earliest_outside(lo, hi, depart, latest)
                if real is None:
                    continue
                if real > depart + 1e-12:
                    arr = real + (arrival - depart)
                    heapq.heappush(heap, (arr + h[node], arr, next(counter), node, iv, prev, moved, from_key, real, latest, True))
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
            for nbr in rm.adjacency[node]:
                if nbr not in h:
                    continue
                move = self._move(rm, node, nbr)
                duration = move[4]
                ready = arrival + turn(heading, move[5])
                if ready > end:
                    continue
                current = self._edge_current(node, nbr)
                for j, (s, e) in enumerate(self.intervals(rm, nbr, memo)):
                    if s - duration > end:
                        break
                    lo_d = max(ready, s - duration)
                    hi_d = min(end, e - duration)
                    if lo_d > hi_d or (nbr, j, node) in closed:
                        continue
                    if current:
                        lo, hi = self.edge_windows(rm, node, nbr)
                        lo_d = earliest_outside(lo, hi, lo_d, hi_d)
                        if lo_d is None:
                            continue
                    arr = lo_d + duration
                    mv = moved + (ready - arrival) + duration
                    if arr - mv > max_wait + 1e-9:
                        continue
                    heapq.heappush(heap, (arr + h[nbr], arr, next(counter), nbr, j, node, mv, key, lo_d, hi_d, current))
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
