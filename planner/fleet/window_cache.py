"""The unsafe windows of a roadmap's nodes and edges against the traffic, cached and brought up to date lazily.

The safe-interval search (planner.fleet.sipp) asks, per roadmap node, when a robot standing there is too close
to a committed robot (standing windows) and, per directed edge, at which departure times the drive along it
runs into one (departure windows). Both are solved in closed form (planner.fleet.windows) against the
committed pieces near the node or edge (STRtree prefilter: a dwithin query per node, an envelope query per
edge and an envelope test per pair of pieces), and cached with the number of pieces they have seen: as more
robots are committed, only the new pieces are solved and appended, so a fleet is planned without any forward
scanning in time. The windows of all out-edges of an expanded node are solved in one vectorised pass.

Each cached window records the committed robot it comes from, so a robot the local search takes out of the
traffic (Traffic.hide) is skipped on reading, and the caches stay valid when it is put back. Nodes numbered
from ``static`` are one robot's own (its start, goal, planner path, detours): forget drops their entries
after its search.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import shapely

from planner.fleet.conflicts import PieceState
from planner.fleet.roadmap import Roadmap
from planner.fleet.schedule import ScheduleSettings, move_duration, ramp_breakpoints
from planner.fleet.traffic import Traffic
from planner.fleet.windows import departure_windows, standing_windows
from planner.world import RobotModel

#: Extra distance [m] the search keeps beyond the allowed one, so its plans pass the exact check with room.
SAFETY_SLACK = 1e-6


class CachedWindows(NamedTuple):
    """The cached unsafe windows (lo, hi) [s] of one node or directed edge, against the first seen committed
    pieces; who: each window's committed robot (an index into Traffic.ids)."""

    seen: int
    lo: np.ndarray
    hi: np.ndarray
    who: np.ndarray


class Drive(NamedTuple):
    """The rest-to-rest straight drive between two nodes as linear pieces (start points, velocities, start
    times [s] and durations [s] since departure), its total time [s] and its heading [rad]."""

    points: np.ndarray
    velocities: np.ndarray
    starts: np.ndarray
    durations: np.ndarray
    duration: float
    heading: float


class WindowCache:
    """Standing windows per node, departure windows and drives per directed edge, of one roadmap (ids below
    static; the current robot's own nodes above) against one growing Traffic."""

    def __init__(self, static: int, traffic: Traffic, model: RobotModel, settings: ScheduleSettings):
        self.static = static
        self.traffic = traffic
        self.model = model
        self.settings = settings
        self.allowed = traffic.allowed + SAFETY_SLACK
        self._nodes: dict[int, CachedWindows] = {}
        self._edges: dict[tuple[int, int], CachedWindows] = {}
        self._moves: dict[tuple[int, int], Drive] = {}
        # cache keys of the current robot's own nodes (dropped by forget)
        self._own_nodes: list[int] = []
        self._own_edges: list[tuple[int, int]] = []
        self._own_moves: list[tuple[int, int]] = []

    def prepare_nodes(self, rm: Roadmap, nodes: Sequence[int]) -> None:
        """Bring the cached standing windows of nodes up to date, in one query and one closed-form pass."""
        pieces, n = self.traffic.pieces, len(self.traffic.pieces)
        todo = [k for k in nodes if _seen(self._nodes, k, -1) != n]
        if not todo:
            return
        empty = np.zeros(0)
        seen = np.asarray([_seen(self._nodes, k, 0) for k in todo])
        if n == 0:
            for k in todo:
                self._nodes[k] = CachedWindows(0, empty, empty, empty.astype(int))
                if k >= self.static:
                    self._own_nodes.append(k)
            return
        ni, pj = self.traffic.tree.query(shapely.points(rm.points[todo]), predicate="dwithin", distance=self.allowed)
        keep = pj >= seen[ni]
        ni, pj = ni[keep], pj[keep]
        lo, hi = standing_windows(rm.points[np.asarray(todo)[ni]], pieces.p0[pj], pieces.v[pj], pieces.t0[pj],
                                  pieces.t1[pj], pieces.state[pj] == PieceState.MOVING, self.allowed)
        for k in todo:
            if k >= self.static and k not in self._nodes:
                self._own_nodes.append(k)
        self._store(self._nodes, todo, ni, lo, hi, pieces.robot[pj], n)

    @staticmethod
    def _store(cache: dict, keys: list, owner: np.ndarray, lo: np.ndarray, hi: np.ndarray, who: np.ndarray,
               n: int) -> None:
        """Append each key's new windows (owner: position in keys; who: the committed robot's index) to its
        cached ones, now seen up to n pieces."""
        keep = (lo < hi) & (hi > 0.0)
        owner, lo, hi, who = owner[keep], lo[keep], hi[keep], who[keep]
        order = np.argsort(owner, kind="stable")
        owner, lo, hi, who = owner[order], lo[order], hi[order], who[order]
        cuts = np.searchsorted(owner, np.arange(len(keys) + 1))
        for k, key in enumerate(keys):
            a, b = cuts[k], cuts[k + 1]
            old = cache.get(key)
            if old is None or old.seen == 0 or not len(old.lo):
                cache[key] = CachedWindows(n, lo[a:b], hi[a:b], who[a:b])
            elif a == b:
                cache[key] = old._replace(seen=n)
            else:
                cache[key] = CachedWindows(n, np.concatenate([old.lo, lo[a:b]]), np.concatenate([old.hi, hi[a:b]]),
                                           np.concatenate([old.who, who[a:b]]))

    def live(self, entry: CachedWindows) -> tuple[np.ndarray, np.ndarray]:
        """A cached entry's windows (lo, hi) of the committed robots that still count (Traffic.hide)."""
        if not self.traffic.hidden or not len(entry.who):
            return entry.lo, entry.hi
        keep = self.traffic.live(entry.who)
        return entry.lo[keep], entry.hi[keep]

    def node_windows(self, rm: Roadmap, node: int) -> tuple[np.ndarray, np.ndarray]:
        """Open windows [s] when a robot standing at node is too close to a committed robot (may overlap)."""
        self.prepare_nodes(rm, [node])
        return self.live(self._nodes[node])

    def drive(self, rm: Roadmap, u: int, v: int) -> Drive:
        """The rest-to-rest drive u -> v, timed like a schedule's run (cached)."""
        key = (u, v)
        move = self._moves.get(key)
        if move is None:
            a, b = rm.points[u], rm.points[v]
            ax, ay = a.tolist()
            bx, by = b.tolist()
            length = math.hypot(bx - ax, by - ay)
            marks = ramp_breakpoints(length, self.model.max_speed, self.model.max_acceleration,
                                     self.settings.ramp_pieces)
            total = move_duration((ax, ay), (bx, by), self.model)
            s = np.asarray([0.0] + [m for m, _ in marks] + [length])
            t = np.asarray([0.0] + [m for _, m in marks] + [total])
            unit = np.asarray([(bx - ax) / length, (by - ay) / length])
            pts = a[None, :] + s[:, None] * unit[None, :]
            dt = t[1:] - t[:-1]
            vel = (pts[1:] - pts[:-1]) / dt[:, None]
            move = self._moves[key] = Drive(pts[:-1], vel, t[:-1], dt, total, math.atan2(unit[1], unit[0]))
            if u >= self.static or v >= self.static:
                self._own_moves.append(key)
        return move

    def prepare_edges(self, rm: Roadmap, u: int, targets: Sequence[int]) -> None:
        """Bring the cached departure windows of the drives u -> v (v in targets) up to date, all at once."""
        pieces, n = self.traffic.pieces, len(self.traffic.pieces)
        keys = [(u, v) for v in targets if _seen(self._edges, (u, v), -1) != n]
        if not keys:
            return
        for key in keys:
            if max(key) >= self.static and key not in self._edges:
                self._own_edges.append(key)
        empty = np.zeros(0)
        if n == 0:
            for key in keys:
                self._edges[key] = CachedWindows(0, empty, empty, empty.astype(int))
            return
        seen = np.asarray([_seen(self._edges, key, 0) for key in keys])
        # prefilter by envelopes grown by the allowed distance (cheaper than an exact dwithin on long segments;
        # the closed form discards the rest)
        ends = rm.points[[v for _, v in keys]]
        lo_xy = np.minimum(rm.points[u][None], ends) - self.allowed
        hi_xy = np.maximum(rm.points[u][None], ends) + self.allowed
        tree = self.traffic.tree
        ei, pj = tree.query(shapely.box(lo_xy[:, 0], lo_xy[:, 1], hi_xy[:, 0], hi_xy[:, 1]))
        keep = pj >= seen[ei]  # hidden robots too: the cache must stay valid when they are shown again
        ei, pj = ei[keep], pj[keep]
        moves = [self.drive(rm, *key) for key in keys]
        count = np.asarray([len(m.points) for m in moves])
        offset = np.concatenate([[0], np.cumsum(count)[:-1]])
        a = np.concatenate([m.points for m in moves])
        w = np.concatenate([m.velocities for m in moves])
        s0 = np.concatenate([m.starts for m in moves])
        h = np.concatenate([m.durations for m in moves])
        reps = count[ei]
        total = int(reps.sum())
        first = np.repeat(np.cumsum(reps) - reps, reps)
        mine = np.repeat(offset[ei], reps) + (np.arange(total) - first)
        theirs = np.repeat(pj, reps)
        owner = np.repeat(ei, reps)
        if total:  # and per pair of pieces, by envelopes: a far pair has no window whatever the departure
            b = a + w * h[:, None]
            my_lo, my_hi = np.minimum(a, b) - self.allowed, np.maximum(a, b) + self.allowed
            their_lo, their_hi = self.traffic.envelopes
            near = np.all((my_lo[mine] <= their_hi[theirs]) & (their_lo[theirs] <= my_hi[mine]), axis=1)
            mine, theirs, owner = mine[near], theirs[near], owner[near]
        lo, hi = departure_windows(a[mine], w[mine], s0[mine], h[mine], pieces.p0[theirs], pieces.v[theirs],
                                   pieces.t0[theirs], pieces.t1[theirs], pieces.state[theirs] == PieceState.MOVING,
                                   self.allowed)
        self._store(self._edges, keys, owner, lo, hi, pieces.robot[theirs], n)

    def departures(self, u: int, v: int) -> tuple[np.ndarray, np.ndarray]:
        """Open windows of departure times [s] at which the drive u -> v runs into a committed robot (may
        overlap), as brought up to date by prepare_edges (not checked here: this is the search's inner loop)."""
        return self.live(self._edges[(u, v)])

    def forget(self) -> None:
        """Drop the cached windows and moves of one robot's own nodes (numbered from static)."""
        for cache, own in ((self._nodes, self._own_nodes), (self._edges, self._own_edges),
                           (self._moves, self._own_moves)):
            for key in own:
                cache.pop(key, None)
            own.clear()


def _seen(cache: dict, key: int | tuple[int, int], default: int) -> int:
    """How many committed pieces the cached windows of key have seen (default when not cached)."""
    entry = cache.get(key)
    return default if entry is None else entry.seen
