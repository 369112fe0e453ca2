"""Safe-interval path planning (SIPP, Phillips and Likhachev 2011) on a visibility roadmap, in continuous time.

One robot is planned around the committed robots' timed trajectories (planner.fleet.traffic.Traffic) on a
planner.fleet.roadmap.Roadmap. A search state is a roadmap node, one of its *safe intervals* (when a robot
standing there is clear of every committed robot) and the node it came from (the heading decides the time to
turn in place before the next move). A move is a rest-to-rest straight drive to a node it sees, timed exactly
like planner.fleet.schedule times a run (trapezoidal profile, ramp breakpoints), after turning in place; the
robot may wait at a node only inside a safe interval. The search is A* on arrival time with a consistent
heuristic (fastest roadmap time to the goal), so the first goal state popped in the goal's last (endless) safe
interval is the earliest arrival over the roadmap given the committed robots.

The search itself runs compiled (planner.fleet.sipp_kernel, on planner.fleet.window_kernel): the node safe
intervals and the unsafe *departure windows* of each move are solved there in closed form against the
committed pieces near the node or edge (a grid over the traffic), only where the search needs them; the shared
roadmap's departure windows are kept from one search to the next and brought up to date with the pieces
committed since (a trajectory hidden then is deferred until a search counts it), and so are those of the robots'
own links, each kept under the two points it joins (the retired trajectories' windows and deferrals dropped from
the store each time it has doubled, from COMPACT_AT on). This
module prepares a search (the robot's own nodes and links, the traffic's arrays), and turns the kernel's chain
of visits into a TimedRoute. ``max_arrival`` bounds a search (states whose arrival
plus heuristic exceed it are pruned).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

import planner.fleet.sipp_kernel as kernel
import planner.fleet.window_kernel as windows
import planner.fleet.window_store as stores
from planner.fleet.codes import CodeMemo
from planner.fleet.conflicts import PieceState
from planner.fleet.roadmap import Extension, Roadmap
from planner.fleet.schedule import ScheduleSettings, turn_duration, wrap_angle
from planner.fleet.traffic import Traffic
from planner.geometry import Point2
from planner.world import RobotModel

#: States expanded before the search gives up.
MAX_EXPANSIONS = 20000
#: Extra distance [m] the search keeps beyond the allowed one, so its plans pass the exact check with room.
SAFETY_SLACK = 1e-6
#: Side [m] of the cells of the grid over the committed pieces that the search finds nearby pieces by.
GRID_CELL = 1.5
#: Windows and deferred trajectories a planner's store holds before it is first rid of the retired trajectories'
#: (then again each time it has doubled since): a shared traffic retires hundreds (the orders given up, the
#: priority search's nodes).
COMPACT_AT = 1 << 18


@dataclass(frozen=True)
class TimedRoute:
    """A timed route found by the search: stop points, the wait [s] at each (beyond turning), arrival [s]."""

    path: tuple[Point2, ...]
    waits: tuple[float, ...]
    arrival: float


class SafeIntervalPlanner:
    """SIPP for one robot at a time against a growing Traffic, on one shared roadmap.

    Node ids below ``static`` belong to the shared roadmap, whose links are held as arrays (built once) with
    the store of their departure windows; a robot's own extra nodes (start, goal, detours) and their links are
    added per search. The traffic's pieces and their grid are rebuilt when robots are committed, and which of
    them count (Traffic.hide) is read at every search.
    """

    def __init__(self, roadmap: Roadmap, traffic: Traffic, model: RobotModel, settings: ScheduleSettings):
        self.roadmap = roadmap
        self.static = len(roadmap)
        self.traffic = traffic
        self.model = model
        self.settings = settings
        self.allowed = traffic.allowed + SAFETY_SLACK
        self._links = _csr([sorted(a) for a in roadmap.adjacency])
        self._store = stores.window_store(len(self._links[1]))  # every edge's windows, across searches
        self._point_ids: dict[tuple[float, float], int] = {}  # own points' numbers by their coordinates
        self._own_keys = CodeMemo(np.int64)  # own links' codes seen, and their store keys
        self._motion = np.asarray([model.max_speed, model.max_acceleration, model.max_angular_speed,
                                   model.max_angular_acceleration], dtype=float)
        self._pieces_seen = (-1, 0)
        self._pieces: tuple = ()
        self._compact_at = COMPACT_AT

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
        ends = np.asarray([start, goal], dtype=float)
        if not legs and not self.roadmap.cspace.points_free(ends).all():
            return None
        more = np.asarray(extra if extra is not None else (), dtype=float).reshape(-1, 2)
        ext = self.roadmap.extend(ends, more, legs)
        src, dst = ext.ids
        route = self._search(ext, src, dst, start_heading, max_wait, max_arrival, max_expansions, weight)
        if route is not None:  # the exact start and goal, not a roadmap node within 1e-9 m of them
            path = (tuple(map(float, start)), *route.path[1:-1], tuple(map(float, goal)))
            route = replace(route, path=path if len(route.path) > 1 else path[:1])
        return route

    def safe_intervals_at(self, point: Point2) -> list[tuple[float, float]]:
        """The safe intervals [s] of a robot standing at point: when it is clear of every counted committed
        robot (by the allowed distance plus SAFETY_SLACK)."""
        return self._intervals_at(self._traffic(), point)

    def _intervals_at(self, traffic: tuple, point: Point2) -> list[tuple[float, float]]:
        """safe_intervals_at on the traffic as _traffic gives it (read once per search)."""
        stamp = np.zeros(len(traffic[0]), dtype=np.int64)
        lo, hi = windows.node_windows(traffic, float(point[0]), float(point[1]), self.allowed, stamp, 1)
        starts, ends = windows.safe_intervals(lo, hi)
        return list(zip(starts.tolist(), ends.tolist()))

    def departure_windows(self, a: Point2, b: Point2) -> tuple[np.ndarray, np.ndarray]:
        """The open windows (lo, hi) of departure times [s] at which the rest-to-rest drive a -> b runs into a
        counted committed robot (may overlap; only those ending after 0)."""
        traffic = self._traffic()
        stamp = np.zeros(len(traffic[0]), dtype=np.int64)
        lo, hi, _ = windows.edge_windows(traffic, float(a[0]), float(a[1]), float(b[0]), float(b[1]),
                                        self.model.max_speed, self.model.max_acceleration,
                                        self.settings.ramp_pieces, self.allowed, stamp, 1, 0, True)
        return lo, hi

    def _traffic(self) -> tuple:
        """The committed pieces as the kernel reads them, with their grid (rebuilt when robots were committed or
        retired: the grid leaves retired robots' pieces out, so no search solves them) and which of them count now
        (Traffic.hide)."""
        pieces = self.traffic.pieces
        if self._pieces_seen != (len(pieces), self.traffic.retirements):
            p0, p1 = (np.ascontiguousarray(x, dtype=float).reshape(-1, 2) for x in (pieces.p0, pieces.p1))
            grid = windows.build_grid(p0, p1, GRID_CELL, ~self.traffic.retired[pieces.robot])
            self._pieces = (p0, p1, np.ascontiguousarray(pieces.v, dtype=float).reshape(-1, 2),
                            np.ascontiguousarray(pieces.t0, dtype=float), np.ascontiguousarray(pieces.t1, dtype=float),
                            pieces.state == PieceState.MOVING, *grid,
                            np.ascontiguousarray(pieces.robot, dtype=np.int64), self.traffic.retired.copy())
            self._pieces_seen = (len(pieces), self.traffic.retirements)
            if self._store.size.sum() > self._compact_at:  # the retired trajectories' windows are never read again
                self._store = stores.compacted(self._store, self.traffic.retired[pieces.robot], self.traffic.retired)
                self._compact_at = max(COMPACT_AT, 2 * int(self._store.size.sum()))
        arrays, (x0, y0, *cells) = self._pieces[:6], self._pieces[6:-2]
        return (*arrays, self.traffic.live(pieces.robot), x0, y0, GRID_CELL, *cells)

    def _heuristic(self, ext: Extension, dst: int, links: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
        """Fastest roadmap time [s] from each node of the extended roadmap ext to dst (rest-to-rest drives, no turns;
        inf where dst cannot be reached): consistent for A*. links: ext's links as the search holds them
        (_links_of), when already made."""
        return kernel.fastest_times(ext.points, *(links if links is not None else self._links_of(ext)), dst,
                                    self.model.max_speed, self.model.max_acceleration)

    def _search(self, ext: Extension, src: int, dst: int, start_heading: float | None, max_wait: float,
                max_arrival: float = math.inf, max_expansions: int = MAX_EXPANSIONS,
                weight: float = 1.0) -> TimedRoute | None:
        """Check the ends, then run the compiled A* (planner.fleet.sipp_kernel.search) and read its route."""
        traffic = self._traffic()
        points = ext.points
        start_iv = self._intervals_at(traffic, points[src])
        if not start_iv or start_iv[0][0] > 0.0:
            return None
        goal_iv = self._intervals_at(traffic, points[dst])
        if not goal_iv or math.isfinite(goal_iv[-1][1]) or goal_iv[-1][0] > max_arrival + 1e-9:
            return None  # the goal is never clear for good (a committed robot parks too close), or not in time
        links = self._links_of(ext)
        h = self._heuristic(ext, dst, links)  # after the checks above: a hopeless search costs no Dijkstra
        if not h[src] <= max_arrival + 1e-9:
            return None
        heading = math.nan if start_heading is None else float(start_heading)
        keys = self._own_keys_of(points, ext.o_ptr, ext.o_nbr)
        self._store = stores.with_edges(self._store, len(self._links[1]) + len(self._own_keys))
        code, nodes, arrivals, departures, self._store = kernel.search(
            points, *links, keys, h, src, dst, heading, traffic, *self._pieces[-2:], self.allowed,
            self._motion, self.settings.ramp_pieces, self.settings.turn_in_place, float(max_wait),
            float(max_arrival), int(max_expansions), float(weight), self._store)
        if code != kernel.FOUND:
            return None
        return self._route(points, nodes.tolist(), arrivals.tolist(), departures.tolist(), start_heading)

    def _links_of(self, ext: Extension) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The extended roadmap's links as the kernel reads them: the shared roadmap's (s_ptr, s_nbr), padded for
        the own nodes, and this robot's (o_ptr, o_nbr: Extension's rows)."""
        s_ptr, s_nbr = self._links
        s_ptr = np.concatenate([s_ptr, np.full(len(ext.points) - self.static, s_ptr[-1], dtype=np.int64)])
        return s_ptr, s_nbr, ext.o_ptr, ext.o_nbr

    def _own_keys_of(self, points: np.ndarray, o_ptr: np.ndarray, o_nbr: np.ndarray) -> np.ndarray:
        """The store key of each own link (o_nbr's order): the key of the link between the same two points in an
        earlier search, or a new one (after the shared roadmap's edges, in o_nbr's order).

        Each point has a number (a shared node its id; an own point one kept by its coordinates, after them), a
        link the code of its two points' numbers, and the codes seen are kept sorted, each with its key."""
        own = [self._point_ids.setdefault(p, self.static + len(self._point_ids))
               for p in map(tuple, points[self.static:].tolist())]
        number = np.concatenate([np.arange(self.static, dtype=np.int64), np.asarray(own, dtype=np.int64)])
        src = np.repeat(np.arange(len(o_ptr) - 1), np.diff(o_ptr))
        code = (number[src] << 32) | number[o_nbr]
        hit, out = self._own_keys.find(code)
        new = np.nonzero(~hit)[0]
        out[new] = len(self._links[1]) + len(self._own_keys) + np.arange(len(new))
        self._own_keys.add(code[new], out[new])
        return out

    def _route(self, pts: np.ndarray, nodes: list[int], arrivals: list[float], departures: list[float],
               start_heading: float | None) -> TimedRoute:
        """The kernel's chain of visits (node, arrival, departure from the node before; pts: every node's point)
        as a TimedRoute."""
        heading = start_heading
        waits = [0.0] * len(nodes)
        for k in range(len(nodes) - 1):
            d = pts[nodes[k + 1]] - pts[nodes[k]]
            out = math.atan2(float(d[1]), float(d[0]))
            turn = 0.0
            if self.settings.turn_in_place and heading is not None:
                turn = turn_duration(wrap_angle(out - heading), self.model)
            waits[k] = max(0.0, departures[k + 1] - arrivals[k] - turn)
            heading = out
        path = tuple((float(pts[n][0]), float(pts[n][1])) for n in nodes)
        return TimedRoute(path=path, waits=tuple(waits), arrival=float(arrivals[-1]))


def _csr(rows: Sequence[Sequence[int]]) -> tuple[np.ndarray, np.ndarray]:
    """Lists of neighbours as arrays: row u is nbr[ptr[u]:ptr[u + 1]]."""
    ptr = np.zeros(len(rows) + 1, dtype=np.int64)
    ptr[1:] = np.cumsum([len(r) for r in rows])
    nbr = np.fromiter((v for r in rows for v in r), dtype=np.int64, count=int(ptr[-1]))
    return ptr, nbr
