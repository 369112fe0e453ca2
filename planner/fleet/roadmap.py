"""The visibility roadmap the safe-interval search runs on, and the extra nodes it gets per robot.

The roadmap of a configuration space is its reduced visibility graph (planner.paths.visibility), plus every
vertex of the free region (waiting spots such as the back of a side pocket) linked to every node it sees,
plus straight runs along collinear edge chains (so a row of corners is driven through in one run, as a
schedule would). Without corrections a robot searches only the chain of its own planner path. Per robot the
search adds its planner path and detour nodes around committed robots' goals (detour_nodes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from planner.fleet.codes import CodeMemo
from planner.geometry import ConfigurationSpace, Point2, polygon_parts
from planner.paths.visibility import VisibilityGraph

#: Half-width [rad] of the angle window in which add_straight_runs looks for opposite directions (the exact test,
#: on unit vectors, then decides; a direction within 1e-9 of opposite lies well inside it).
RUN_ANGLE = 1e-6


class Roadmap:
    """The visibility roadmap searched in time: the reduced visibility graph, every free-region vertex (waiting
    spots such as the back of a side pocket) linked to every node it sees, and straight runs along collinear
    edge chains (so a row of corners is driven through in one run, as a schedule would)."""

    def __init__(self, cspace: ConfigurationSpace, points: np.ndarray, adjacency: list[dict[int, float]]):
        self.cspace = cspace
        self.points = points
        self.adjacency = adjacency
        self._keys: dict[tuple[float, float], int] | None = None  # rounded point -> id (built on first use)
        self._sight: dict[tuple[float, float], np.ndarray] = {}  # an extra point -> the nodes it sees (extend)
        self._own_numbers: dict[tuple[float, float], int] = {}  # an extra point -> its number (_pairs_free)
        self._pairs = CodeMemo(bool)  # pairs of extra points tested, and whether the segment between them is free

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
        existing = self._id_table()
        ids: list[int] = []
        fresh: list[list[float]] = []
        for p in new.tolist():
            key = (round(p[0], 9), round(p[1], 9))
            k = existing.get(key)
            if k is None:
                k = existing[key] = len(self.points) + len(fresh)
                fresh.append(p)
            ids.append(k)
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
                self.link(a, b, w)
        return ids

    def _id_table(self) -> dict[tuple[float, float], int]:
        """Point (rounded to 1e-9 m) -> id, built on first use."""
        if self._keys is None:
            self._keys = {(round(x, 9), round(y, 9)): k for k, (x, y) in enumerate(self.points.tolist())}
        return self._keys

    def link(self, a: int, b: int, w: float) -> None:
        """Link nodes a and b at length w [m]."""
        self.adjacency[a][b] = w
        self.adjacency[b][a] = w

    def add_straight_runs(self) -> None:
        """Link the two ends of every chain of collinear edges directly (the straight run is free: it is the chain).

        Until nothing changes: at each node, every two neighbours in opposite directions on one line (unit
        directions with |cross| < 1e-9 and dot < -1 + 1e-9) are linked. The links this gives do not depend on the
        order the nodes are looked at in (linking only adds links), so all nodes are looked at together, one
        round per length of chain: a round pairs only the links made in the round before with every link at
        their node, whose directions come sorted by angle so that each finds its opposites by a binary search.
        (The searches' neighbour order is sorted by id, so the order of the links in adjacency is irrelevant.)
        """
        points, adjacency = self.points, self.adjacency
        src = np.fromiter((v for v in range(len(points)) for _ in adjacency[v]), dtype=np.int64)
        dst = np.fromiter((x for v in range(len(points)) for x in adjacency[v]), dtype=np.int64)
        fresh = np.arange(len(src))  # the directed links to pair up in this round
        while len(fresh):
            d = points[dst] - points[src]
            u = d / np.linalg.norm(d, axis=1)[:, None]
            angle = np.mod(np.arctan2(u[:, 1], u[:, 0]), 2 * math.pi)
            order = np.lexsort((angle, src))
            key = src[order] * 8.0 + angle[order]  # by node, then angle in [0, 2 pi)
            q = np.repeat(fresh, 3)
            target = np.mod(angle[fresh] + math.pi, 2 * math.pi)  # the opposite direction, and its 2 pi twins
            target = (target[:, None] + np.array([0.0, -2 * math.pi, 2 * math.pi])[None, :]).ravel()
            lo = np.searchsorted(key, src[q] * 8.0 + target - RUN_ANGLE)
            hi = np.searchsorted(key, src[q] * 8.0 + target + RUN_ANGLE, side="right")
            count = np.maximum(hi - lo, 0)
            q = np.repeat(q, count)
            r = order[np.repeat(lo, count) + np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)]
            cross = u[q, 0] * u[r, 1] - u[q, 1] * u[r, 0]
            dot = u[q, 0] * u[r, 0] + u[q, 1] * u[r, 1]
            keep = (np.abs(cross) < 1e-9) & (dot < -1 + 1e-9) & (src[q] == src[r]) & (dst[q] != dst[r])
            x, y = np.minimum(dst[q], dst[r])[keep], np.maximum(dst[q], dst[r])[keep]
            pairs = np.unique(x * len(points) + y)
            ends = (v.tolist() for v in np.divmod(pairs, len(points)))
            new = [(a, b) for a, b in zip(*ends) if b not in adjacency[a]]
            if not new:
                return
            a, b = np.asarray(new).T
            for (x_, y_), w in zip(new, np.linalg.norm(points[a] - points[b], axis=1).tolist()):
                self.link(x_, y_, w)
            fresh = np.arange(len(src), len(src) + 2 * len(new))
            src, dst = np.concatenate([src, a, b]), np.concatenate([dst, b, a])

    def extend(self, ends: np.ndarray, more: np.ndarray, legs: Sequence[tuple[Point2, Point2]] = ()) -> Extension:
        """This roadmap with one robot's own nodes, left unchanged: the two ends (start, goal), the free points of
        more (its planner path, detours) and the ends of its legs, each linked to every node it sees, and the legs
        (segments known to be free at the robot's clearance) linked as given.

        A point within 1e-9 m of a node (or of an own point before it) is that node. An own point that is not
        free (an end inside the inflated obstacles) sees nothing: only a leg links it. The links of a free own
        point to this roadmap's nodes are kept by its coordinates (``_sight``): the obstacles do not change, and
        a robot searched again has the same ends, path and detours, so the visibility test runs once per point
        (and once per pair of own points, _pairs_free).
        Gives the same nodes and links as adding the points to a copy of this roadmap one group at a time (ends,
        more, then each leg's ends: add_points, link) would.
        """
        n0 = len(self.points)
        ends, more = (np.asarray(x, dtype=float).reshape(-1, 2) for x in (ends, more))
        legs_at = np.asarray([p for leg in legs for p in leg], dtype=float).reshape(-1, 2)
        given = np.concatenate([ends, more, legs_at])
        free = self.cspace.points_free(given)
        keep = np.ones(len(given), dtype=bool)
        keep[len(ends):len(ends) + len(more)] = free[len(ends):len(ends) + len(more)]
        existing, own = self._id_table(), {}
        ids: list[int] = []
        fresh: list[list[float]] = []
        sees: list[bool] = []
        for p, kept, ok in zip(given.tolist(), keep.tolist(), free.tolist()):
            if not kept:
                ids.append(-1)
                continue
            key = (round(p[0], 9), round(p[1], 9))
            k = existing.get(key)
            if k is None:
                k = own.get(key)
            if k is None:
                k = own[key] = n0 + len(fresh)
                fresh.append(p)
                sees.append(ok)
            ids.append(k)
        points = np.concatenate([self.points, np.asarray(fresh, dtype=float).reshape(-1, 2)])
        a_parts, b_parts = [], []
        seeing = [n0 + j for j, ok in enumerate(sees) if ok]
        for a, nodes in zip(seeing, self._sight_of(points[seeing])):
            a_parts.append(np.full(len(nodes), a, dtype=np.int64))
            b_parts.append(nodes)
        # own points with each other: every pair of which one sees (a point that does not is never seen either)
        i, j = np.triu_indices(len(fresh), 1)
        sight = np.asarray(sees, dtype=bool)
        pair = sight[i] | sight[j] if len(fresh) else np.zeros(0, dtype=bool)
        i, j = i[pair] + n0, j[pair] + n0
        ok = self._pairs_free(points, i, j)
        a_parts.append(i[ok])
        b_parts.append(j[ok])
        first = len(ends) + len(more)
        for m, (a, b) in enumerate(legs):
            ia, ib = ids[first + 2 * m], ids[first + 2 * m + 1]
            if ia != ib and math.dist(a, b) > 0 and not (ia < n0 and ib < n0 and ib in self.adjacency[ia]):
                a_parts.append(np.asarray([ia], dtype=np.int64))
                b_parts.append(np.asarray([ib], dtype=np.int64))
        a_idx, b_idx = np.concatenate(a_parts), np.concatenate(b_parts)
        code = np.unique(np.concatenate([a_idx * len(points) + b_idx, b_idx * len(points) + a_idx]))
        u, v = np.divmod(code, len(points))  # sorted by node, then neighbour
        ptr = np.zeros(len(points) + 1, dtype=np.int64)
        ptr[1:] = np.cumsum(np.bincount(u, minlength=len(points)))
        return Extension(points=points, ids=ids[:len(ends)], o_ptr=ptr, o_nbr=v)

    def _pairs_free(self, points: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Whether the segment between extra points points[i] and points[j] (distinct ones) is free, kept by the
        two points' coordinates: a robot searched again has the same path and detours, so each pair is tested
        once (one visibility test for all the pairs not tested before)."""
        if not len(i):
            return np.zeros(0, dtype=bool)
        numbers, n0 = self._own_numbers, len(self.points)
        number = np.asarray([numbers.setdefault(p, len(numbers)) for p in map(tuple, points[n0:].tolist())],
                            dtype=np.int64)
        a, b = number[i - n0], number[j - n0]
        code = (np.minimum(a, b) << 32) | np.maximum(a, b)
        hit, out = self._pairs.find(code)
        new = np.nonzero(~hit)[0]
        if len(new):
            pa, pb = points[i[new]], points[j[new]]
            out[new] = self.cspace.segments_free(pa, pb) & np.any(pa != pb, axis=1)
            self._pairs.add(code[new], out[new])
        return out

    def _sight_of(self, points: np.ndarray) -> list[np.ndarray]:
        """The nodes of this roadmap each (free) point sees (sorted ids, none at the point itself), kept by the
        point's coordinates: one visibility test for all the points not seen before."""
        keys = [(p[0], p[1]) for p in points.tolist()]
        todo = [k for k in dict.fromkeys(keys) if k not in self._sight]
        if todo:
            n = len(self.points)
            pts = np.asarray(todo, dtype=float)
            a_idx = np.repeat(np.arange(len(todo)), n)
            b_idx = np.tile(np.arange(n), len(todo))
            ok = self.cspace.segments_free(pts[a_idx], self.points[b_idx])
            ok &= np.any(pts[a_idx] != self.points[b_idx], axis=1)
            for m, key in enumerate(todo):
                self._sight[key] = b_idx[m * n:(m + 1) * n][ok[m * n:(m + 1) * n]]
        return [self._sight[k] for k in keys]


class Extension(NamedTuple):
    """A roadmap with one robot's own nodes (Roadmap.extend): every node's point (the roadmap's, then the own
    ones), the ids of the two ends, and the links the roadmap does not have, as rows: node u's are
    o_nbr[o_ptr[u]:o_ptr[u + 1]] (sorted; an own node's row holds all its links, a roadmap node's its links to
    own nodes and along legs)."""

    points: np.ndarray
    ids: list[int]
    o_ptr: np.ndarray
    o_nbr: np.ndarray

def free_region_vertices(cspace: ConfigurationSpace) -> np.ndarray:
    """Every vertex of the free region's rings (convex and concave): where a robot can step aside and wait."""
    pts = []
    for part in polygon_parts(cspace.free):
        for ring in [part.exterior, *part.interiors]:
            pts.append(np.asarray(ring.coords)[:-1])
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def detour_nodes(centres: np.ndarray, allowed: float) -> np.ndarray:
    """Octagon corners around each centre whose sides all keep allowed [m] from it (circumradius
    allowed / cos(pi/8))."""
    if not len(centres):
        return np.zeros((0, 2))
    radius = (allowed + 1e-3) / math.cos(math.pi / 8)
    ang = np.arange(8) * math.pi / 4 + math.pi / 8
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1) * radius
    return (np.asarray(centres, dtype=float)[:, None, :] + ring[None, :, :]).reshape(-1, 2)

