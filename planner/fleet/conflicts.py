"""Continuous-time conflict checks between timed paths: analytic closest approach per pair of linear pieces.

Every robot is a disc moving linearly between consecutive schedule points. It sits at its start from -inf
until it departs and at its goal for ever after it arrives, so those stays are pieces too (with infinite
ends). Two robots conflict while their centres are closer than ``2 radius + margin``. For each pair of pieces
that overlap in time, the squared distance of the two centres is a quadratic in time: its minimum and the
window where it is below the allowed distance squared are solved in closed form, for all pairs at once with
numpy. Pairs are prefiltered in space by one STRtree ``dwithin`` query on the pieces' swept segments and then in
time by interval overlap, so a fleet of 50 costs milliseconds, not a sampling loop.

The paper's rule (compare arrival times at shared vertices) is reported as one more kind, ``vertex``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from planner.geometry import Point2
from planner.plan import Conflict, RobotPlan

MOVING, WAITING, START, GOAL = 0, 1, 2, 3
STATE_NAMES = ("moving", "waiting", "start", "goal")

#: Conflict kinds: how the two robots met at their closest approach.
KINDS = ("crossing", "following", "head-on", "waiting", "start", "goal", "vertex")

#: Distances [m] short of the allowed one by less than this count as touching, not as a conflict.
DISTANCE_TOLERANCE = 1e-9
#: Angle cosine beyond which two moving robots count as following (same way) or head-on (opposite ways).
PARALLEL_COS = 0.5


# ----------------------------------------------------------------------------------------------------------------
# Pieces


@dataclass(frozen=True, eq=False)
class Pieces:
    """Linear pieces of many robots' trajectories, as flat arrays: robot index, time span, start point, velocity."""

    robot: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    p0: np.ndarray
    """(n, 2) position [m] at t0 (any time for a standing piece)."""
    p1: np.ndarray
    """(n, 2) position [m] at t1."""
    v: np.ndarray
    """(n, 2) velocity [m/s]; zero for standing pieces."""
    state: np.ndarray
    """MOVING, WAITING, START or GOAL."""

    def __len__(self) -> int:
        return len(self.robot)

    @classmethod
    def of(cls, plans: Sequence[RobotPlan], indices: Sequence[int] | None = None) -> Pieces:
        """The pieces of each plan, robot index = position in plans (or the given indices)."""
        idx = range(len(plans)) if indices is None else indices
        return cls.concat([piece_arrays(p.path, p.times, int(i)) for i, p in zip(idx, plans)])

    @classmethod
    def concat(cls, parts: Sequence[Pieces]) -> Pieces:
        if not parts:
            e2, e1 = np.zeros((0, 2)), np.zeros(0)
            return cls(np.zeros(0, dtype=int), e1, e1, e2, e2, e2, np.zeros(0, dtype=int))
        return cls(*(np.concatenate([getattr(p, name) for p in parts]) for name in
                     ("robot", "t0", "t1", "p0", "p1", "v", "state")))

    def take(self, mask: np.ndarray) -> Pieces:
        return Pieces(self.robot[mask], self.t0[mask], self.t1[mask], self.p0[mask], self.p1[mask], self.v[mask], self.state[mask])

    def geometries(self) -> np.ndarray:
        """Swept segment of each piece (a point when standing: GEOS mis-indexes zero-length lines)."""
        out = np.empty(len(self), dtype=object)
        standing = np.all(self.p0 == self.p1, axis=1)
        if standing.any():
            out[standing] = shapely.points(self.p0[standing])
        if (~standing).any():
            out[~standing] = shapely.linestrings(np.stack([self.p0[~standing], self.p1[~standing]], axis=1))
        return out


def piece_arrays(path: Sequence[Point2], times: Sequence[float], robot: int, *, parked_ends: bool = True) -> Pieces:
    """The linear pieces of one schedule, plus the stay at the start from -inf and at the goal to +inf."""
    pts = np.asarray(path, dtype=float).reshape(-1, 2)
    ts = np.asarray(times, dtype=float)
    a, b = pts[:-1], pts[1:]
    t0, t1 = ts[:-1], ts[1:]
    keep = t1 > t0
    a, b, t0, t1 = a[keep], b[keep], t0[keep], t1[keep]
    dt = (t1 - t0)[:, None]
    v = (b - a) / dt
    moving = np.any(a != b, axis=1)
    v[~moving] = 0.0
    state = np.where(moving, MOVING, WAITING)
    # a stand before the first move happens at the start: the robot has not departed yet
    first_move = int(np.argmax(moving)) if moving.any() else len(moving)
    state[:first_move] = START
    if parked_ends:
        t0 = np.concatenate([[-math.inf], t0, [ts[-1]]])
        t1 = np.concatenate([[ts[0]], t1, [math.inf]])
        a = np.concatenate([pts[:1], a, pts[-1:]])
        b = np.concatenate([pts[:1], b, pts[-1:]])
        v = np.concatenate([np.zeros((1, 2)), v, np.zeros((1, 2))])
        state = np.concatenate([[START], state, [GOAL]])
    return Pieces(np.full(len(t0), robot, dtype=int), t0, t1, a, b, v, state.astype(int))


# ----------------------------------------------------------------------------------------------------------------
# Closest approach (pure math on arrays)


@dataclass(frozen=True, eq=False)
class Approach:
    """Closest approach of piece pairs i[k], j[k] over their common time span, and the too-close window."""

    i: np.ndarray
    j: np.ndarray
    time: np.ndarray
    distance: np.ndarray
    w0: np.ndarray
    w1: np.ndarray
    hit: np.ndarray
    """True where the distance drops below the allowed one (window [w0, w1] valid there)."""


def closest_approach(a: Pieces, b: Pieces, i: np.ndarray, j: np.ndarray, allowed: float) -> Approach:
    """Closest approach of pieces a[i] and b[j] (same length), in closed form.

    Over the common span [lo, hi], the relative position is r0 + dv s with s = t - lo, so
    |r|^2 = |dv|^2 s^2 + 2 (r0 . dv) s + |r0|^2: minimum at s = -(r0 . dv) / |dv|^2 clamped to the span; the
    too-close window is where that quadratic is below allowed^2.
    """
    lo = np.maximum(a.t0[i], b.t0[j])
    hi = np.minimum(a.t1[i], b.t1[j])
    ref = np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi), hi, 0.0))
    va, vb = a.v[i], b.v[j]
    with np.errstate(invalid="ignore"):
        oa = np.where(a.state[i] == MOVING, ref - a.t0[i], 0.0)[:, None]
        ob = np.where(b.state[j] == MOVING, ref - b.t0[j], 0.0)[:, None]
        r0 = (a.p0[i] + va * oa) - (b.p0[j] + vb * ob)
    dv = va - vb
    qa = np.einsum("ij,ij->i", dv, dv)
    qb = 2.0 * np.einsum("ij,ij->i", r0, dv)
    qc = np.einsum("ij,ij->i", r0, r0)
    slo, shi = lo - ref, hi - ref
    moving = qa > 1e-18
    with np.errstate(divide="ignore", invalid="ignore"):
        s_star = np.where(moving, -qb / (2.0 * np.where(moving, qa, 1.0)), 0.0)
    s_star = np.clip(s_star, slo, shi)
    s_star = np.where(np.isfinite(s_star), s_star, 0.0)
    rel = r0 + dv * s_star[:, None]
    dist = np.sqrt(np.einsum("ij,ij->i", rel, rel))
    hit = dist < allowed - DISTANCE_TOLERANCE
    c = qc - allowed * allowed
    disc = np.maximum(qb * qb - 4.0 * qa * c, 0.0)
    root = np.sqrt(disc)
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = np.where(moving, (-qb - root) / (2.0 * np.where(moving, qa, 1.0)), slo)
        s2 = np.where(moving, (-qb + root) / (2.0 * np.where(moving, qa, 1.0)), shi)
    w0 = np.maximum(s1, slo) + ref
    w1 = np.minimum(s2, shi) + ref
    return Approach(i=i, j=j, time=s_star + ref, distance=dist, w0=w0, w1=w1, hit=hit)


def candidate_pairs(a: Pieces, b: Pieces, allowed: float, *, tree: shapely.STRtree | None = None,
                    same: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i into a, j into b) of pieces of different robots that come within allowed in space and share time.

    With same=True, a and b are the same set and each unordered pair is returned once (robot[i] < robot[j]).
    """
    if not len(a) or not len(b):
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    if tree is None:
        tree = shapely.STRtree(b.geometries())
    ia, jb = tree.query(a.geometries(), predicate="dwithin", distance=allowed)
    keep = a.robot[ia] < b.robot[jb] if same else a.robot[ia] != b.robot[jb]
    ia, jb = ia[keep], jb[keep]
    overlap = np.maximum(a.t0[ia], b.t0[jb]) < np.minimum(a.t1[ia], b.t1[jb])
    return ia[overlap], jb[overlap]


def _kind(a: Pieces, b: Pieces, i: int, j: int, names: tuple[str, str]) -> tuple[str, str | None]:
    sa, sb = int(a.state[i]), int(b.state[j])
    if sa != MOVING or sb != MOVING:
        for state in (GOAL, START, WAITING):
            if sa == state:
                return STATE_NAMES[state], names[0]
            if sb == state:
                return STATE_NAMES[state], names[1]
    va, vb = a.v[i], b.v[j]
    cos = float(np.dot(va, vb) / (np.linalg.norm(va) * np.linalg.norm(vb)))
    if cos > PARALLEL_COS:
        return "following", None
    if cos < -PARALLEL_COS:
        return "head-on", None
    return "crossing", None


def conflicts_from(a: Pieces, b: Pieces, approach: Approach, ids: Sequence[str], allowed: float) -> list[Conflict]:
    """Group the too-close piece pairs by robot pair, merge touching windows, one Conflict per merged window."""
    hit = approach.hit
    if not hit.any():
        return []
    i, j = approach.i[hit], approach.j[hit]
    ra, rb = a.robot[i], b.robot[j]
    lo_r, hi_r = np.minimum(ra, rb), np.maximum(ra, rb)
    w0, w1 = approach.w0[hit], approach.w1[hit]
    dist, tmin = approach.distance[hit], approach.time[hit]
    order = np.lexsort((w0, hi_r, lo_r))
    out: list[Conflict] = []
    k = 0
    while k < len(order):
        group = [order[k]]
        end = w1[order[k]]
        m = k + 1
        while m < len(order) and lo_r[order[m]] == lo_r[order[k]] and hi_r[order[m]] == hi_r[order[k]] \
                and w0[order[m]] <= end + 1e-9:
            group.append(order[m])
            end = max(end, w1[order[m]])
            m += 1
        g = np.asarray(group)
        low = g[dist[g] <= dist[g].min() + 1e-9]
        both_moving = (a.state[i[low]] == MOVING) & (b.state[j[low]] == MOVING)
        best = int(low[np.argmax(both_moving)])  # on a tie, name the kind from a moment both move
        pi, pj = int(i[best]), int(j[best])
        swap = a.robot[pi] > b.robot[pj]
        t = float(tmin[best])
        pa = a.p0[pi] + (a.v[pi] * (t - a.t0[pi]) if a.state[pi] == MOVING else 0.0)
        pb = b.p0[pj] + (b.v[pj] * (t - b.t0[pj]) if b.state[pj] == MOVING else 0.0)
        names = (ids[int(a.robot[pi])], ids[int(b.robot[pj])])
        kind, parked = _kind(a, b, pi, pj, names)
        first, second = (names[1], names[0]) if swap else names
        place = (pa + pb) / 2.0
        out.append(Conflict(robot_a=first, robot_b=second, kind=kind, t_start=max(float(w0[g].min()), 0.0),
                            t_end=float(end), time=max(t, 0.0), place=(float(place[0]), float(place[1])), min_distance=float(dist[best]),
                            allowed=float(allowed), parked=parked))
        k = m
    out.sort(key=lambda c: (c.t_start, c.robot_a, c.robot_b))
    return out


# ----------------------------------------------------------------------------------------------------------------
# Public checks


def find_conflicts(robots: Sequence[RobotPlan], radius: float, margin: float, *,
                   vertex_window: float | None = None, vertex_rule: bool = True) -> list[Conflict]:
    """Every conflict between every pair of robots, sorted by start time; the vertex rule's ones after the others.

    radius [m] is the body radius, margin [m] the extra gap; vertex_window [s] defaults to the allowed distance
    over the fastest piece speed, which makes every vertex-rule conflict a continuous one too.

    >>> a = RobotPlan("a", ((0.0, 0.0), (4.0, 0.0)), (0.0, 4.0), 4.0)
    >>> b = RobotPlan("b", ((2.0, -2.0), (2.0, 2.0)), (0.0, 4.0), 4.0)
    >>> [(c.kind, round(c.t_start, 4), round(c.t_end, 4), c.min_distance) for c in find_conflicts([a, b], 0.5, 0.0)]
    [('crossing', 1.2929, 2.7071, 0.0)]
    """
    allowed = 2.0 * radius + margin
    ids = [r.id for r in robots]
    pieces = Pieces.of(robots)
    i, j = candidate_pairs(pieces, pieces, allowed, same=True)
    out = conflicts_from(pieces, pieces, closest_approach(pieces, pieces, i, j, allowed), ids, allowed)
    if vertex_rule:
        if vertex_window is None:
            speed = float(np.max(np.linalg.norm(pieces.v, axis=1))) if len(pieces) else 0.0
            vertex_window = allowed / speed if speed > 0 else 0.0
        out += vertex_conflicts(robots, vertex_window)
    return out


def vertex_conflicts(robots: Sequence[RobotPlan], window: float) -> list[Conflict]:
    """The paper's rule: two robots at a shared waypoint with stays less than window [s] apart.

    A robot's stay at a waypoint runs from its arrival to its departure (from -inf at its start, to +inf at
    its goal). Waypoints are the points marked in extras["vertex_of"] (all points when absent).

    >>> a = RobotPlan("a", ((0.0, 0.0), (1.0, 0.0), (2.0, 0.0)), (0.0, 1.0, 2.0), 2.0)
    >>> b = RobotPlan("b", ((1.0, -1.0), (1.0, 0.0), (1.0, 1.0)), (0.0, 1.5, 2.5), 2.0)
    >>> [(c.kind, c.place, c.t_start, c.t_end) for c in vertex_conflicts([a, b], 1.0)]
    [('vertex', (1.0, 0.0), 1.0, 1.5)]
    >>> vertex_conflicts([a, b], 0.5)
    []
    """
    stays: dict[tuple[float, float], list[tuple[float, float, int]]] = {}
    for r_idx, plan in enumerate(robots):
        marks = plan.extras.get("vertex_of") if plan.extras else None
        n = len(plan.path)
        k = 0
        while k < n:
            m = k
            while m + 1 < n and plan.path[m + 1] == plan.path[k]:
                m += 1
            if marks is None or marks[k] >= 0:
                t0 = -math.inf if k == 0 else plan.times[k]
                t1 = math.inf if m == n - 1 else plan.times[m]
                key = (round(plan.path[k][0], 6), round(plan.path[k][1], 6))
                stays.setdefault(key, []).append((t0, t1, r_idx))
            k = m + 1
    out: list[Conflict] = []
    for place, entries in stays.items():
        for x in range(len(entries)):
            for y in range(x + 1, len(entries)):
                (a0, a1, ra), (b0, b1, rb) = entries[x], entries[y]
                if ra == rb:
                    continue
                gap = max(a0, b0) - min(a1, b1)  # > 0: time between one leaving and the other arriving
                if gap < window:
                    first, second = sorted((ra, rb))
                    t_start, t_end = min(a1, b1), max(a0, b0)
                    if t_start > t_end:
                        t_start, t_end = t_end, t_start
                    out.append(Conflict(robot_a=robots[first].id, robot_b=robots[second].id, kind="vertex",
                                        t_start=float(t_start), t_end=float(t_end),
                                        time=float(t_start if math.isfinite(t_start) else t_end),
                                        place=(float(place[0]), float(place[1])), min_distance=None,
                                        allowed=float(window)))
    out.sort(key=lambda c: (c.t_start, c.robot_a, c.robot_b))
    return out


class Traffic:
    """Committed robots' trajectories, indexed once, for checking one more robot against all of them."""

    def __init__(self, allowed: float):
        self.allowed = float(allowed)
        self.ids: list[str] = []
        self._parts: list[Pieces] = []
        self._pieces: Pieces | None = None
        self._tree: shapely.STRtree | None = None
        self.hidden: set[int] = set()
        """Indices (into ids) of committed trajectories taken out again (the local search re-plans them): their
        pieces stay indexed, so windows cached against them stay valid, but no check counts them."""
        self._dead = np.zeros(0, dtype=bool)

    def add(self, plan: RobotPlan) -> int:
        """Commit one more trajectory; its index (into ids)."""
        self._parts.append(piece_arrays(plan.path, plan.times, len(self.ids)))
        self.ids.append(plan.id)
        self._dead = np.append(self._dead, False)
        self._pieces = None
        self._tree = None
        return len(self.ids) - 1

    def hide(self, indices) -> None:
        """Take committed trajectories (indices into ids) out of every check; show() puts them back."""
        self.hidden.update(int(k) for k in indices)
        self._dead[list(self.hidden)] = True

    def show(self, indices) -> None:
        self.hidden.difference_update(int(k) for k in indices)
        self._dead[:] = False
        self._dead[list(self.hidden)] = True

    def live(self, robot: np.ndarray) -> np.ndarray:
        """Mask of robot indices (per piece or window) that still count (not hidden)."""
        if not self.hidden:
            return np.ones(len(robot), dtype=bool)
        return ~self._dead[robot]

    @property
    def pieces(self) -> Pieces:
        if self._pieces is None:
            self._pieces = Pieces.concat(self._parts)
            self._tree = shapely.STRtree(self._pieces.geometries()) if len(self._pieces) else None
        return self._pieces

    @property
    def tree(self) -> shapely.STRtree | None:
        """STRtree over the committed pieces' swept segments (indices into pieces); None while empty."""
        self.pieces
        return self._tree

    def conflicts(self, plan: RobotPlan, *, only: str | None = None) -> list[Conflict]:
        """Conflicts of plan with the committed robots (or with robot only), sorted by start time."""
        return self._check(piece_arrays(plan.path, plan.times, -1), plan.id, only=only)

    def _check(self, mine: Pieces, my_id: str, *, only: str | None = None) -> list[Conflict]:
        theirs = self.pieces
        if not len(theirs):
            return []
        i, j = candidate_pairs(mine, theirs, self.allowed, tree=self._tree)
        keep = self.live(theirs.robot[j])
        if only is not None:
            keep &= np.asarray([self.ids[r] == only for r in theirs.robot[j].tolist()], dtype=bool)
        i, j = i[keep], j[keep]
        ids = [*self.ids, my_id]  # the new robot has index -1, i.e. the last name
        return conflicts_from(mine, theirs, closest_approach(mine, theirs, i, j, self.allowed), ids, self.allowed)

    def near(self, path: Sequence[Point2]) -> np.ndarray:
        """Indices of committed pieces whose swept segment comes within the allowed distance of the polyline."""
        theirs = self.pieces
        if not len(theirs):
            return np.zeros(0, dtype=int)
        line = shapely.linestrings(path) if len(set(map(tuple, path))) > 1 else shapely.points(path[0])
        return np.unique(self._tree.query(line, predicate="dwithin", distance=self.allowed))

    def motion_free(self, path: Sequence[Point2], times: Sequence[float], *, near: np.ndarray | None = None) -> bool:
        """Whether a stretch of motion (no parked ends) keeps clear of every committed robot.

        near: the pieces to test (from near(path)), to skip the spatial query when one stretch is tried at
        many departure times.
        """
        theirs = self.pieces
        if not len(theirs):
            return True
        mine = piece_arrays(path, times, -1, parked_ends=False)
        if not len(mine):
            return True
        if near is None:
            i, j = candidate_pairs(mine, theirs, self.allowed, tree=self._tree)
        else:
            if not len(near):
                return True
            i = np.repeat(np.arange(len(mine)), len(near))
            j = np.tile(near, len(mine))
            overlap = np.maximum(mine.t0[i], theirs.t0[j]) < np.minimum(mine.t1[i], theirs.t1[j])
            i, j = i[overlap], j[overlap]
        keep = self.live(theirs.robot[j])
        i, j = i[keep], j[keep]
        if not len(i):
            return True
        return not bool(closest_approach(mine, theirs, i, j, self.allowed).hit.any())

    def unsafe_windows(self, point: Point2) -> list[tuple[float, float]]:
        """Merged time windows [s] when a robot standing at point would be too close to a committed robot."""
        theirs = self.pieces
        if not len(theirs):
            return []
        hits = self._tree.query(shapely.points([point]), predicate="dwithin", distance=self.allowed)[1]
        hits = hits[self.live(theirs.robot[hits])]
        if not len(hits):
            return []
        me = Pieces(np.array([-1]), np.array([-math.inf]), np.array([math.inf]), np.asarray([point], dtype=float),
                    np.asarray([point], dtype=float), np.zeros((1, 2)), np.array([WAITING]))
        ap = closest_approach(me, theirs, np.zeros(len(hits), dtype=int), hits, self.allowed)
        windows = sorted(zip(ap.w0[ap.hit].tolist(), ap.w1[ap.hit].tolist()))
        merged: list[tuple[float, float]] = []
        for w0, w1 in windows:
            if merged and w0 <= merged[-1][1] + 1e-9:
                merged[-1] = (merged[-1][0], max(merged[-1][1], w1))
            else:
                merged.append((w0, w1))
        return merged
