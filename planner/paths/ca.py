"""CA (Central Algorithm): waypoints around only the obstacles the start-goal line (central baseline) crosses.

How it differs from VG: VG links all obstacle corners; CA draws the central baseline S -> G, takes the
obstacles it crosses, and for each places four waypoints by Eq. (1): the entry and exit points of the
baseline on the obstacle, offset perpendicular to the baseline on both sides by m + delta, where m is the
largest distance from the baseline of that obstacle's vertices on that side. Dijkstra then runs on the
graph of those waypoints.

Where it goes beyond the paper (which leaves these gaps open):
- A link between waypoints may be blocked by an obstacle that does not cross the baseline. The
  construction is applied again to that link, as its own baseline (around its first obstacle; the rest
  is refined when needed), up to ``MAX_DEPTH`` levels. Links are checked lazily, best first, so only the
  links a candidate shortest path uses are checked and refined.
- An offset waypoint may fall inside another obstacle or beyond the walls. It then slides along its own
  perpendicular to the nearest free stretch (a gap between obstacles, or just inside the wall); only a
  side with no free stretch at all is dropped.
- If no path is found this way but one exists, VG answers and the result says it fell back.
Every link is checked with the one shared predicate, so CA never returns a path through an obstacle.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import networkx as nx
import numpy as np

from planner.errors import NoPathError
from planner.geometry import ConfigurationSpace, Point2, path_length
from planner.paths.base import PathResult, Planner, check_ends
from planner.paths.vg import VGPlanner
from planner.paths.visibility import drop_short_hops

#: How many times a blocked link is itself treated as a baseline (recursion depth of the construction).
MAX_DEPTH = 16
#: Upper bound on waypoints per query, a guard against runaway refinement in pathological worlds.
MAX_WAYPOINTS = 400
#: Upper bound on refinement rounds per query (each refines every blocked link on the optimistic path).
MAX_REFINEMENTS = 200


@dataclass(frozen=True)
class CentralRoadmap:
    """The outcome of one CA query: the shortest free path on the waypoint graph, if any, and its size."""

    path: tuple[Point2, ...] | None
    """Start to goal through free links; None when the construction gave up."""
    length: float
    """[m], inf without a path."""
    nodes: int
    edges: int
    considered: frozenset[int]
    """Indices of merged obstacles whose waypoints were placed."""


class Baseline(NamedTuple):
    """A link that Eq. (1) goes round: start -> end [m], and the merged obstacles it crosses that get waypoints."""

    start: np.ndarray
    end: np.ndarray
    obstacles: Sequence[int]


def waypoints_around(cs: ConfigurationSpace, baselines: Sequence[Baseline],
                     delta: float) -> list[list[list[tuple[np.ndarray, np.ndarray]]]]:
    """Eq. (1) for every obstacle of every baseline: per baseline, per obstacle crossed by baseline p -> q, the
    [(in, out)] pairs of waypoints, one per usable side.

    u = entry/exit point on the baseline, u' = u +/- (m + delta) n, with n the baseline's unit normal and
    m the largest distance from the baseline of the obstacle's vertices on that side. Where u' is not free
    (inside another obstacle or beyond the walls), it moves along the same normal ray to the nearest free
    stretch (``nearest_free_on_ray``): it stays on the paper's perpendicular, as close to m + delta as the
    free space allows. A side with no free stretch is dropped. One batch of vectorised calls serves
    all of them: the baselines' pieces on the obstacles, the candidates' free test, the rays along which the
    blocked candidates move (CA refines all blocked links of a round)."""
    jobs = []  # (baseline, position on it, obstacle) of every obstacle on a baseline of non-zero length
    lengths, frames = [], []  # per baseline: its length, its unit direction e and normal n
    for b, (p, q, obstacles) in enumerate(baselines):
        d = q - p
        length = float(np.hypot(*d))
        lengths.append(length)
        if length == 0.0:
            frames.append(None)
            continue
        e = d / length
        frames.append((e, np.array([-e[1], e[0]])))
        jobs.extend((b, j, k) for j, k in enumerate(obstacles))
    out = [[[] for _ in obstacles] for _, _, obstacles in baselines]
    if not jobs:
        return out
    of_job = [b for b, _, _ in jobs]
    job, lows, highs = cs.cut_pieces([baselines[b].start for b in of_job], [frames[b][0] for b in of_job],
                                     [lengths[b] for b in of_job], [k for _, _, k in jobs])
    entry, exit_ = np.full(len(jobs), np.inf), np.full(len(jobs), -np.inf)  # the extent of the pieces on each
    np.minimum.at(entry, job, lows)
    np.maximum.at(exit_, job, highs)
    flat = []  # (job, side, u, target, normal): the four candidates u + side * target * n of each crossed obstacle
    for job, ((b, _, k), t_in, t_out) in enumerate(zip(jobs, entry.tolist(), exit_.tolist())):
        if t_in > t_out:  # no piece: it only touches the baseline
            continue
        p = baselines[b].start
        e, n = frames[b]
        u_in, u_out = p + e * t_in, p + e * t_out
        across = (cs.obstacle_vertices[k] - p) @ n  # exterior and holes
        for side, m in ((1.0, float(across.max())), (-1.0, float(-across.min()))):  # -min = max of -across
            target = max(0.0, m) + delta
            flat.extend((job, side, u, target, n) for u in (u_in, u_out))
    if not flat:
        return out
    scale = np.array([side * target for _, side, _, target, _ in flat])
    candidates = np.array([u for _, _, u, _, _ in flat]) + scale[:, None] * np.array([n for *_, n in flat])
    moved = np.nonzero(~cs.points_free(candidates))[0].tolist()
    ends: list[np.ndarray | None] = list(candidates)
    rays = nearest_free_on_rays(cs, [flat[i][2] for i in moved], [flat[i][1] * flat[i][4] for i in moved],
                                [flat[i][3] for i in moved], delta)
    for i, end in zip(moved, rays):
        ends[i] = end
    for i in range(0, len(flat), 2):  # (in, out) of one side
        if ends[i] is not None and ends[i + 1] is not None:
            b, j, _ = jobs[flat[i][0]]
            out[b][j].append((ends[i], ends[i + 1]))
    return out


def nearest_free_on_ray(cs: ConfigurationSpace, origin: np.ndarray, direction: np.ndarray, target: float,
                        margin: float) -> np.ndarray | None:
    """The free point on the ray origin + t * direction (t > 0) nearest to t = target, kept margin inside its
    free stretch (the first such stretch on a tie).

    The ray is cut at the shrunk bounds; the obstacles it meets (from the spatial index) cut out the
    stretches that are blocked. Only a first length of the ray is cut up, doubled until the answer is known:
    nothing beyond it can be nearer to target than the best point found (on a large map the ray crosses
    the whole hall, and most of it is beside the point). See nearest_free_on_rays for several rays.
    """
    return nearest_free_on_rays(cs, [origin], [direction], [target], margin)[0]


def nearest_free_on_rays(cs: ConfigurationSpace, origins: Sequence[np.ndarray], directions: Sequence[np.ndarray],
                         targets: Sequence[float], margin: float) -> list[np.ndarray | None]:
    """nearest_free_on_ray for each ray, the rays still undecided cut up together (one batch per doubling)."""
    found: list[np.ndarray | None] = [None] * len(origins)
    if not len(origins):
        return found
    x0, y0, x1, y1 = cs.inner_bounds
    o = np.asarray(origins, dtype=float).reshape(-1, 2)
    d = np.asarray(directions, dtype=float).reshape(-1, 2)
    goal = np.asarray(targets, dtype=float).reshape(-1)
    with np.errstate(divide="ignore", invalid="ignore"):  # where the ray leaves the shrunk bounds, per axis
        exits = np.where(d != 0.0, (np.where(d > 0, (x1, y1), (x0, y0)) - o) / d, np.inf)
    reach = np.minimum(exits[:, 0], exits[:, 1])
    length = np.minimum(reach, 2.0 * goal + 4.0 * margin + 1.0)
    pending = np.nonzero(reach > 0)[0]
    while len(pending):
        spans = cs.ray_spans(o[pending], d[pending], length[pending])
        undecided = []
        for i, blocked in zip(pending.tolist(), spans):
            whole = bool(length[i] >= reach[i])
            t = _nearest_within(blocked, float(goal[i]), margin, float(length[i]), whole=whole)
            if t is not None:
                found[i] = None if t[0] is None else o[i] + d[i] * t[0]
            elif not whole:
                length[i] = min(reach[i], 2.0 * length[i])
                undecided.append(i)
        pending = np.asarray(undecided, dtype=int)
    return found


def _nearest_within(blocked: list[tuple[float, float]], target: float, margin: float, length: float, *,
                    whole: bool) -> tuple[float | None] | None:
    """nearest_free_on_ray's answer from the ray's first length [m] (whole: the ray ends there), cut by the sorted
    blocked (t0, t1) stretches, as a 1-tuple (the point's distance t [m] along the ray, or None when no stretch is
    free); None when the rest of the ray could still hold a nearer point."""
    stretches, t = [], 0.0
    for b0, b1 in blocked:
        if b0 > t:
            stretches.append((t, b0))
        if b1 > t:
            t = b1
    if t < length - (0.0 if whole else 1e-9):  # a cut within 1 nm of a blocked end: not known to be free
        stretches.append((t, length))
    best, best_gap = None, math.inf
    for t0, t1 in stretches:
        if not whole and t1 >= length:  # cut here, not blocked: its end lies further on
            if t1 - t0 < 2.0 * margin or max(target, t0 + margin) > t1 - margin:
                return None  # where the stretch ends decides its point
            t = max(target, t0 + margin)
        else:
            inset = min(margin, 0.5 * (t1 - t0))
            t = min(max(target, t0 + inset), t1 - inset)
        gap = abs(t - target)
        if gap < best_gap:
            best, best_gap = t, gap
    if not whole and not best_gap <= length - target:
        return None  # a stretch beyond the cut could be nearer
    return (best,)


def central_roadmap(cs: ConfigurationSpace, start: Point2, goal: Point2, delta: float) -> CentralRoadmap:
    """Build the CA graph of one query, refining lazily until its shortest path is free.

    The baseline start -> goal is refined first: the paper's CA. Links follow the paper's succession
    (start -> entry waypoints, entry -> exit on the same side, exit -> next obstacle's entry waypoints,
    last exit -> goal). Links are checked lazily, best first: a shortest path (A* with the straight-line
    bound, so Dijkstra's path) runs over the links not known to be blocked, unchecked or still refinable ones
    counted at their straight length (a lower bound of any detour); the unchecked links on that path are
    checked, and each blocked one is refined by the same construction with the link as its baseline. It stops
    when the shortest path uses free links only.
    """
    if math.dist(start, goal) == 0.0:  # already there (a robot parked from the start)
        return CentralRoadmap(path=(tuple(start), tuple(goal)), length=0.0, nodes=1, edges=0, considered=frozenset())
    roadmap = _Roadmap(cs, start, goal, delta)
    away = roadmap.to_goal

    def to_goal(u, _target) -> float:  # admissible and consistent: straight-line distance [m]
        return away[u]

    for _ in range(MAX_REFINEMENTS):
        try:
            order = nx.astar_path(roadmap.graph, 0, 1, heuristic=to_goal, weight="weight")
        except nx.NetworkXNoPath:
            break
        links = [(min(a, b), max(a, b)) for a, b in zip(order, order[1:])]
        roadmap.check([ln for ln in links if roadmap.state[ln] is None])
        blocked = [ln for ln in links if roadmap.state[ln] is False and roadmap.graph.has_edge(*ln)]
        if all(roadmap.state[ln] for ln in links):
            return roadmap.result(order)
        roadmap.refine(blocked)
        if len(roadmap.points) >= MAX_WAYPOINTS:
            break
    return roadmap.result(None)


class _Roadmap:
    """Mutable state of one CA query: waypoints, links with their state (None unchecked, True free, False blocked)."""

    def __init__(self, cs: ConfigurationSpace, start: Point2, goal: Point2, delta: float):
        self.cs, self.delta = cs, delta
        self.points: list[np.ndarray] = []
        self.xy: list[Point2] = []
        """The waypoints as float pairs (points[k] == xy[k]), for the per-link arithmetic."""
        self.depth: list[int] = []
        self.to_goal: list[float] = []
        """Each waypoint's straight-line distance [m] to the goal (the search's heuristic, computed once)."""
        self._goal = goal
        self.keys: dict[tuple[float, float], int] = {}
        self.graph = nx.Graph()
        self.state: dict[tuple[int, int], bool | None] = {}
        self.considered: set[int] = set()
        self._new_nodes: list[int] = []  # waypoints and links made since the graph was last updated
        self._new_links: list[tuple[int, int, dict]] = []
        s, g = self.node(np.asarray(start, float), 0), self.node(np.asarray(goal, float), 0)
        self.link(s, g)
        self._update_graph()

    def node(self, p: np.ndarray, depth: int) -> int:
        x, y = float(p[0]), float(p[1])
        key = (round(x, 9), round(y, 9))
        k = self.keys.get(key)
        if k is None:
            k = self.keys[key] = len(self.points)
            self.points.append(np.asarray(p, float))
            self.xy.append((x, y))
            self.depth.append(depth)
            gx, gy = self._goal
            self.to_goal.append(math.hypot(gx - x, gy - y))
            self._new_nodes.append(k)
        return k

    def link(self, a: int, b: int) -> None:
        if a == b:
            return
        ln = (min(a, b), max(a, b))
        if ln not in self.state:
            self.state[ln] = None
            self._new_links.append((*ln, {"weight": math.dist(self.xy[a], self.xy[b])}))

    def _update_graph(self) -> None:
        """Add the waypoints and links made since the last call to the graph, in the order they were made (the
        graph is then the same as if each had been added at once: a link removed meanwhile was not among them)."""
        self.graph.add_nodes_from(self._new_nodes)
        self.graph.add_edges_from(self._new_links)
        self._new_nodes.clear()
        self._new_links.clear()

    def check(self, links: list[tuple[int, int]]) -> None:
        """Check unchecked links in one vectorised call; blocked links stay only while they can be refined."""
        if not links:
            return
        xy = self.xy
        a, b = np.array([xy[i] for i, _ in links]), np.array([xy[j] for _, j in links])
        for ln, ok in zip(links, self.cs.segments_free(a, b).tolist()):
            self.state[ln] = ok
            if not ok and max(self.depth[ln[0]], self.depth[ln[1]]) >= MAX_DEPTH:
                self.graph.remove_edge(*ln)

    def refine(self, links: Sequence[tuple[int, int]]) -> None:
        """Apply Eq. (1) to each blocked link a -> b as its own baseline and link the waypoints in succession.

        The geometry of all links is computed in one batch (waypoints_around); the graph then changes link by
        link, in order, as if each were refined on its own."""
        if not links:
            return
        ends = [(self.points[a], self.points[b]) for a, b in links]
        baselines = []
        for (a, b), (pa, pb), blockers in zip(links, ends, self.cs.blocking_all([pa for pa, _ in ends],
                                                                               [pb for _, pb in ends])):
            if max(self.depth[a], self.depth[b]) >= 1:  # a sub-link: go round its first obstacle, what lies
                blockers = blockers[:1]                    # beyond is refined on demand
            baselines.append(Baseline(pa, pb, blockers))
        for (a, b), baseline, waypoints in zip(links, baselines, waypoints_around(self.cs, baselines, self.delta)):
            self.graph.remove_edge(a, b)
            depth = max(self.depth[a], self.depth[b]) + 1
            self.considered.update(baseline.obstacles)
            previous = [a]
            for around in waypoints:
                pairs = [(self.node(w_in, depth), self.node(w_out, depth)) for w_in, w_out in around]
                if not pairs:
                    continue
                for u in previous:
                    for w_in, _ in pairs:
                        self.link(u, w_in)
                for w_in, w_out in pairs:
                    self.link(w_in, w_out)
                previous = [w_out for _, w_out in pairs]
            for u in previous:
                if u != a:
                    self.link(u, b)
        self._update_graph()

    def result(self, order: list[int] | None) -> CentralRoadmap:
        """The query's outcome; order is the node sequence of a path whose links are all free, or None."""
        path = None if order is None else tuple(self.xy[k] for k in order)
        length = math.inf if order is None else float(sum(self.graph[a][b]["weight"] for a, b in zip(order, order[1:])))
        return CentralRoadmap(path=path, length=length, nodes=self.graph.number_of_nodes(),
                              edges=self.graph.number_of_edges(), considered=frozenset(self.considered))


class CAPlanner(Planner):
    """Central Algorithm on obstacles grown by the robot radius; VG fallback where it finds nothing."""

    name = "ca"

    def __init__(self, world, *, clearance: float | None = None):
        self._clearance = world.robot.radius if clearance is None else clearance
        self._fallback = None
        super().__init__(world)

    def _build(self) -> None:
        self._cspace = ConfigurationSpace.build(self.world.bounds, self.world.obstacle_polygons(), self._clearance)

    @property
    def cspace(self) -> ConfigurationSpace:
        return self._cspace

    def _vg(self):
        if self._fallback is None:
            self._fallback = VGPlanner(self.world, clearance=self._clearance)
        return self._fallback

    def _considered_originals(self, merged: frozenset[int]) -> int:
        return len({i for k in merged for i in self._cspace.members[k]})

    def plan(self, robot_id: str, start: Point2, goal: Point2) -> PathResult:
        started = time.perf_counter()
        cs = self._cspace
        check_ends(cs, robot_id, start, goal, self._clearance)
        roadmap = central_roadmap(cs, start, goal, self.world.planner.delta)
        common = dict(robot_id=robot_id, algorithm=self.name, clearance_m=self._clearance,
                      safety_distance_m=self._clearance - self.world.robot.radius)
        if roadmap.path is None:
            return self._fall_back(robot_id, start, goal, started, roadmap, common)
        path = drop_short_hops(cs, roadmap.path)
        return PathResult(
            path=path, length=path_length(path), obstacles_considered=self._considered_originals(roadmap.considered),
            graph_nodes=roadmap.nodes, graph_edges=roadmap.edges,
            planning_time_s=time.perf_counter() - started, **common,
        )

    def _fall_back(self, robot_id, start, goal, started, roadmap, common) -> PathResult:
        route = self._vg().graph.query(start, goal)
        if route is None:
            raise NoPathError(robot_id, f"no path keeps {self._clearance:g} m from every obstacle")
        return PathResult(
            path=route.path, length=route.length, obstacles_considered=len(self.world.obstacles),
            graph_nodes=route.graph_nodes, graph_edges=route.graph_edges,
            planning_time_s=time.perf_counter() - started, fell_back=True,
            note=f"{self.name.upper()} waypoints ({roadmap.nodes} nodes) gave no path; VG answered",
            **common,
        )
