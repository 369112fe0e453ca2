"""Reduced visibility graph on networkx: tangent edges between convex grown corners, built once per world.

Only edges a shortest path can use are kept: both ends at convex corners of the grown obstacles and the
line tangent to the obstacle at both ends. This is the classic reduced (tangent) visibility graph; it gives
the same shortest paths as the full graph over all vertex pairs with a fraction of the edges. Candidates
are filtered with numpy and checked with one vectorised STRtree query per block of pairs.
Node ids are ints 0..n-1 with attribute ``pos``; edges carry ``weight`` = Euclidean length [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import networkx as nx
import numpy as np
import shapely

from planner.geometry import ConfigurationSpace, Point2, tangent_at

#: How many candidate pairs are checked per vectorised query (bounds memory on large maps).
PAIR_BLOCK = 200_000

START, GOAL = "start", "goal"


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

    def __init__(self, cspace: ConfigurationSpace):
        self.cspace = cspace
        self.points, self._prev, self._next = cspace.corners()
        self.graph = nx.Graph()
        for i, p in enumerate(self.points):
            self.graph.add_node(i, pos=(float(p[0]), float(p[1])))
        self._add_corner_edges()

    def _add_corner_edges(self) -> None:
        n = len(self.points)
        if n < 2:
            return
        iu, ju = np.triu_indices(n, k=1)
        for lo in range(0, len(iu), PAIR_BLOCK):
            i, j = iu[lo:lo + PAIR_BLOCK], ju[lo:lo + PAIR_BLOCK]
            pi, pj = self.points[i], self.points[j]
            keep = tangent_at(pi, self._prev[i], self._next[i], pj) & tangent_at(pj, self._prev[j], self._next[j], pi)
            i, j = i[keep], j[keep]
            free = self.cspace.segments_free(self.points[i], self.points[j])
            i, j = i[free], j[free]
            keep = ~self._passes_through_corner(i, j)
            i, j = i[keep], j[keep]
            weights = np.linalg.norm(self.points[i] - self.points[j], axis=1)
            self.graph.add_weighted_edges_from(zip(i.tolist(), j.tolist(), weights.tolist()))

    def _passes_through_corner(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Edges i-j that pass through a third corner: redundant, the two shorter edges via it are kept.

        Rows of racks put dozens of corners on one line; dropping these edges halves the graph without
        changing any shortest-path length.
        """
        if not len(i):
            return np.zeros(0, dtype=bool)
        tree = shapely.STRtree(shapely.points(self.points))
        lines = shapely.linestrings(np.stack([self.points[i], self.points[j]], axis=1))
        line_idx, node_idx = tree.query(lines)  # envelope candidates only; the exact test is vector math
        inner = (node_idx != i[line_idx]) & (node_idx != j[line_idx])
        line_idx, node_idx = line_idx[inner], node_idx[inner]
        a, b, p = self.points[i[line_idx]], self.points[j[line_idx]], self.points[node_idx]
        d, e = b - a, p - a
        length = np.linalg.norm(d, axis=1)
        off_line = np.abs(d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]) / length  # distance of p from line a-b [m]
        inner = off_line <= 1e-9 * np.maximum(1.0, length)
        through = np.zeros(len(i), dtype=bool)
        through[line_idx[inner]] = True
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


def shortest_subsequence(cspace: ConfigurationSpace, path: Sequence[Point2]) -> tuple[Point2, ...]:
    """The shortest path through a subsequence of the given waypoints (ends kept) whose links are all free.

    Removes redundant waypoints (OCA's last step): Dijkstra over the DAG of free shortcuts i -> j, i < j.
    """
    pts = np.asarray(path, dtype=float)
    n = len(pts)
    if n <= 2:
        return tuple(tuple(map(float, p)) for p in pts)
    i, j = np.triu_indices(n, k=1)
    free = cspace.segments_free(pts[i], pts[j])
    free |= (j == i + 1)  # the given links are free already
    dag = nx.DiGraph()
    w = np.linalg.norm(pts[i] - pts[j], axis=1)
    dag.add_weighted_edges_from(zip(i[free].tolist(), j[free].tolist(), w[free].tolist()))
    order = nx.dijkstra_path(dag, 0, n - 1, weight="weight")
    return tuple((float(pts[k][0]), float(pts[k][1])) for k in order)
