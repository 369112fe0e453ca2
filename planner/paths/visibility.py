"""Reduced visibility graph on networkx: tangent edges between convex grown corners, built once per world.

Only edges a shortest path can use are kept: both ends at convex corners of the grown obstacles and the
line tangent to the obstacle at both ends. This is the classic reduced (tangent) visibility graph; it gives
the same shortest paths as the full graph over all vertex pairs with a fraction of the edges. Candidates
are filtered with numpy and checked with one vectorised STRtree query per block of pairs.
Node ids are ints 0..n-1 with attribute ``pos``; edges carry ``weight`` = Euclidean length [m].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import networkx as nx
import numpy as np

from planner.forked import map_forked
from planner.geometry import ConfigurationSpace, Point2

#: How many candidate pairs are checked per vectorised query (bounds memory on large maps); the redundant edges
#: along rows of corners are found per block of that many pairs.
PAIR_BLOCK = 200_000
#: Pieces each block's sight tests are cut into (items for planner.forked, which a process takes one at a time).
CHUNKS_PER_BLOCK = 8

START, GOAL = "start", "goal"


#: |sin| of the angle under which a line counts as running along an obstacle side (tangent, not crossing).
TANGENT_TOLERANCE = 1e-9


def unit(v: np.ndarray) -> np.ndarray:
    """Rows of v scaled to length 1 (zero rows stay zero)."""
    n = np.hypot(v[..., 0], v[..., 1])
    return v / np.where(n > 0, n, 1.0)[..., None]


def opposite_sides(cross_a: np.ndarray, cross_b: np.ndarray) -> np.ndarray:
    """Whether a line crosses into the obstacle at a corner: its two sides lie strictly on opposite sides of it.

    cross_a, cross_b: cross products of the line's unit direction with the unit vectors along the two sides.
    """
    tol = TANGENT_TOLERANCE
    return ((cross_a > tol) & (cross_b < -tol)) | ((cross_a < -tol) & (cross_b > tol))


def tangent_at(corner: np.ndarray, prev: np.ndarray, nxt: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Whether the line from each corner to ``other`` is tangent to its obstacle there (both neighbours on one side).

    Shortest paths only bend around an obstacle at a corner where they touch it tangentially, so other edges
    can be dropped from the visibility graph without losing optimality. Arrays broadcast over (..., 2).

    >>> c, a, b = np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0])  # corner of the square [0,1]^2
    >>> bool(tangent_at(c, a, b, np.array([-1.0, 1.0]))), bool(tangent_at(c, a, b, np.array([-1.0, -1.0])))
    (True, False)
    >>> bool(tangent_at(c, a, b, np.array([-5.0, 0.0])))   # along a side: tangent
    True
    """
    e = unit(other - corner)
    ua, ub = unit(prev - corner), unit(nxt - corner)
    ca = e[..., 0] * ua[..., 1] - e[..., 1] * ua[..., 0]
    cb = e[..., 0] * ub[..., 1] - e[..., 1] * ub[..., 0]
    return ~opposite_sides(ca, cb)


@dataclass(frozen=True)
class Route:
    """A shortest path found on a roadmap."""

    path: tuple[Point2, ...]
    length: float
    """[m]"""
    graph_nodes: int
    graph_edges: int


class VisibilityGraph:
    """The reduced visibility graph of one configuration space; answer many start/goal queries on it."""

    def __init__(self, cspace: ConfigurationSpace, *, jobs: int = 1):
        """jobs > 1: the sight tests between corners (most of the build) are spread over that many processes
        (planner.forked); the graph is the same for any jobs."""
        self.cspace = cspace
        self.points, self._prev, self._next = cspace.corners()
        self.graph = nx.Graph()
        for i, p in enumerate(self.points):
            self.graph.add_node(i, pos=(float(p[0]), float(p[1])))
        self._add_corner_edges(jobs)

    def _add_corner_edges(self, jobs: int = 1) -> None:
        n = len(self.points)
        if n < 2:
            return
        rows_per_block = max(1, PAIR_BLOCK // n)
        step = max(1, rows_per_block // CHUNKS_PER_BLOCK)
        chunks = [(c0, min(r0 + rows_per_block, n - 1, c0 + step))  # row ranges, in order, within each block
                  for r0 in range(0, n - 1, rows_per_block) for c0 in range(r0, min(r0 + rows_per_block, n - 1), step)]
        found = map_forked(self._free_tangent_pairs, chunks, jobs)
        for r0 in range(0, n - 1, rows_per_block):  # a block's pairs in row-major order, as one array
            of_block = [pairs for (c0, _), pairs in zip(chunks, found) if r0 <= c0 < r0 + rows_per_block]
            i, j, length, along = (np.concatenate(parts) for parts in zip(*of_block))
            keep = np.ones(len(i), dtype=bool)  # only edges along an obstacle side can run through a row of corners
            keep[along] = ~self._passes_through_corner(i[along], j[along])
            self.graph.add_weighted_edges_from(zip(i[keep].tolist(), j[keep].tolist(), length[keep].tolist()))

    def _free_tangent_pairs(self, rows: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The corner pairs (i, j), i in the rows [r0, r1) and j > i, whose line is tangent at both ends and free, in
        row-major order: i, j, their length and whether it runs along an obstacle side at either end."""
        n = len(self.points)
        ua, ub = unit(self._prev - self.points), unit(self._next - self.points)  # obstacle sides at each corner
        x, y = self.points[:, 0], self.points[:, 1]
        rows = np.arange(*rows)
        # all pairs (row, column) of the rows at once, broadcast: no gathers over pair index arrays
        dx, dy = x[None, :] - x[rows, None], y[None, :] - y[rows, None]
        length = np.hypot(dx, dy)
        with np.errstate(invalid="ignore", divide="ignore"):
            ex, ey = dx / length, dy / length
        ci_a = ex * ua[rows, None, 1] - ey * ua[rows, None, 0]
        ci_b = ex * ub[rows, None, 1] - ey * ub[rows, None, 0]
        cj_a = ex * ua[None, :, 1] - ey * ua[None, :, 0]
        cj_b = ex * ub[None, :, 1] - ey * ub[None, :, 0]
        tangent = ~opposite_sides(ci_a, ci_b) & ~opposite_sides(cj_a, cj_b)
        tangent &= np.arange(n)[None, :] > rows[:, None]  # each pair once (column after row)
        bi, j = np.nonzero(tangent)
        i = rows[bi]
        free = self.cspace.segments_free(self.points[i], self.points[j])
        bi, i, j = bi[free], i[free], j[free]
        along = np.zeros(len(i), dtype=bool)
        for c in (ci_a, ci_b, cj_a, cj_b):
            along |= np.abs(c[bi, j]) <= TANGENT_TOLERANCE
        return i, j, length[bi, j], along

    def _passes_through_corner(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Edges i-j that pass through a third corner: redundant, the two shorter edges via it are kept.

        Rows of racks put dozens of corners on one line; dropping these edges halves the graph without
        changing any shortest-path length. Edges are grouped by their supporting line (direction and
        offset, quantised); within a line, an edge is redundant when another endpoint of that line lies
        strictly between its ends. Quantisation may split a line and leave a redundant edge: that costs
        speed, never correctness.
        """
        through = np.zeros(len(i), dtype=bool)
        if not len(i):
            return through
        a, b = self.points[i], self.points[j]
        flip = (b[:, 0] < a[:, 0]) | ((b[:, 0] == a[:, 0]) & (b[:, 1] < a[:, 1]))
        d = np.where(flip[:, None], a - b, b - a)
        e = unit(d)
        scale = max(1.0, float(np.abs(self.points).max()))
        offset = e[:, 0] * a[:, 1] - e[:, 1] * a[:, 0]  # signed distance of the line from the origin [m]
        keys = np.stack([np.round(e[:, 0] / 1e-9), np.round(e[:, 1] / 1e-9), np.round(offset / (1e-7 * scale))], axis=1)
        order = np.lexsort(keys.T[::-1])  # edges of one supporting line end up next to each other
        ta, tb = np.einsum("ij,ij->i", a, e), np.einsum("ij,ij->i", b, e)
        lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
        eps = 1e-9 * scale
        bounds = np.flatnonzero(np.any(np.diff(keys[order], axis=0) != 0, axis=1)) + 1
        for members in np.split(order, bounds):
            if len(members) < 2:
                continue
            ts = np.unique(np.concatenate([ta[members], tb[members]]))
            inside = np.searchsorted(ts, hi[members] - eps) - np.searchsorted(ts, lo[members] + eps, side="right")
            through[members] = inside > 0
        return through

    def visible_corners(self, point: Point2) -> tuple[np.ndarray, np.ndarray]:
        """Corners reachable in a straight free line from point, tangent at the corner: (indices, distances)."""
        if not len(self.points):
            return np.zeros(0, dtype=int), np.zeros(0)
        p = np.asarray(point, dtype=float)
        cand = np.nonzero(tangent_at(self.points, self._prev, self._next, p[None, :]))[0]
        d = np.linalg.norm(self.points[cand] - p, axis=1)
        free = self.cspace.segments_free(np.repeat(p[None, :], len(cand), axis=0), self.points[cand])
        at_corner = d <= 1e-12
        keep = free | at_corner
        return cand[keep], d[keep]

    def query(self, start: Point2, goal: Point2) -> Route | None:
        """Shortest free path start -> goal (Dijkstra), or None when there is none. start/goal must be free."""
        if self.cspace.segment_free(start, goal):
            return Route(path=(tuple(start), tuple(goal)), length=math.dist(start, goal),
                         graph_nodes=self.graph.number_of_nodes() + 2, graph_edges=self.graph.number_of_edges() + 1)
        g = self.graph
        try:
            for name, point in ((START, start), (GOAL, goal)):
                g.add_node(name, pos=(float(point[0]), float(point[1])))
                idx, dist = self.visible_corners(point)
                g.add_weighted_edges_from(zip([name] * len(idx), idx.tolist(), dist.tolist()))
            nodes, edges = g.number_of_nodes(), g.number_of_edges()
            pos = g.nodes
            gx, gy = pos[GOAL]["pos"]

            def to_goal(u, _target) -> float:  # admissible: straight-line distance [m]
                x, y = pos[u]["pos"]
                return math.hypot(gx - x, gy - y)

            try:
                names = nx.astar_path(g, START, GOAL, heuristic=to_goal, weight="weight")
            except nx.NetworkXNoPath:
                return None
            path = tuple(g.nodes[k]["pos"] for k in names)
            length = nx.path_weight(g, names, weight="weight")
            return Route(path=path, length=float(length), graph_nodes=nodes, graph_edges=edges)
        finally:
            g.remove_nodes_from([START, GOAL])


#: Links shorter than this [m] are merged into their neighbours where the merged link is free (no turn on a hop).
MIN_HOP = 0.01


def drop_short_hops(cspace: ConfigurationSpace, path: Sequence[Point2], *,
                    min_hop: float = MIN_HOP) -> tuple[Point2, ...]:
    """The path without inner waypoints that sit closer than min_hop [m] to the previous one (where the link
    skipping them is free).

    >>> from shapely.geometry import box
    >>> cs = ConfigurationSpace.build((0, 0, 10, 10), [box(4, 4, 6, 6)], 0.5)
    >>> drop_short_hops(cs, [(1, 1), (3, 1), (3.005, 1.0), (9, 1)])
    ((1, 1), (3, 1), (9, 1))
    """
    out = [tuple(path[0])]
    for k in range(1, len(path) - 1):
        if math.dist(out[-1], path[k]) < min_hop and cspace.segment_free(out[-1], path[k + 1]):
            continue
        out.append(tuple(path[k]))
    if len(path) > 1:
        if len(out) > 1 and math.dist(out[-1], path[-1]) < min_hop and cspace.segment_free(out[-2], path[-1]):
            out.pop()
        out.append(tuple(path[-1]))
    return tuple(out)


def shortest_via(cspace: ConfigurationSpace, points: Sequence[Point2], path_len: int, *,
                 in_order: bool = False) -> tuple[Point2, ...]:
    """Shortest free path from points[0] to points[path_len - 1] over every free link among the points.

    The first path_len points are a path whose own links are free already (so there always is an answer);
    any further points are extra candidates. in_order: only links i -> j with i < j, i.e. a subsequence.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if path_len <= 2 and len(pts) <= path_len:
        return tuple((float(p[0]), float(p[1])) for p in pts)
    i, j = np.triu_indices(len(pts), k=1)
    free = cspace.segments_free(pts[i], pts[j]) | ((j == i + 1) & (j < path_len))
    w = np.linalg.norm(pts[i] - pts[j], axis=1)
    graph = nx.DiGraph() if in_order else nx.Graph()
    graph.add_weighted_edges_from(zip(i[free].tolist(), j[free].tolist(), w[free].tolist()))
    order = nx.dijkstra_path(graph, 0, path_len - 1, weight="weight")
    return tuple((float(pts[k][0]), float(pts[k][1])) for k in order)


def shortest_subsequence(cspace: ConfigurationSpace, path: Sequence[Point2]) -> tuple[Point2, ...]:
    """The shortest path through a subsequence of the given waypoints (ends kept) whose links are all free.

    Removes redundant waypoints (OCA's last step): Dijkstra over the DAG of free shortcuts i -> j, i < j.
    """
    return shortest_via(cspace, path, len(path), in_order=True)
