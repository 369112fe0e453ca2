"""Continuous-time conflict checks between timed paths: analytic closest approach per pair of linear pieces.

Every robot is a disc moving linearly between consecutive schedule points. It sits at its start from -inf
until it departs and at its goal for ever after it arrives, so those stays are pieces too (with infinite
ends). Two robots conflict while their centres are closer than ``2 radius + margin``. For each pair of pieces
that overlap in time, the squared distance of the two centres is a quadratic in time: its minimum and the
window where it is below the allowed distance squared are solved in closed form, for all pairs at once with
numpy. Pairs are prefiltered in space by one STRtree ``dwithin`` query on the pieces' swept segments and then in
time by interval overlap, so a fleet of 50 costs milliseconds, not a sampling loop.

The paper's rule (compare arrival times at shared vertices) is reported as one more kind, ``vertex``. The index
of committed trajectories one more robot is checked against is planner.fleet.traffic.Traffic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import shapely

from planner.fleet.windows import merge_windows, quadratic_roots
from planner.geometry import Point2
from planner.plan import Conflict, RobotPlan


class PieceState(IntEnum):
    """What a robot does during a piece of its trajectory (the values stored in Pieces.state)."""

    MOVING = 0
    WAITING = 1
    """Standing mid-path (turning in place or waiting)."""
    START = 2
    """Standing at its start, not yet departed (from -inf)."""
    GOAL = 3
    """Parked at its goal (to +inf)."""

    @property
    def label(self) -> str:
        """The conflict kind named after this state: "waiting", "start" or "goal" (and "moving")."""
        return self.name.lower()


#: Conflict kinds: how the two robots met at their closest approach.
KINDS = ("crossing", "following", "head-on", "waiting", "start", "goal", "vertex")

#: Distances [m] short of the allowed one by less than this count as touching, not as a conflict.
DISTANCE_TOLERANCE = 1e-9
#: Too-close windows [s] of one robot pair at most this far apart merge into one conflict.
MERGE_TOLERANCE = 1e-9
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
    """A PieceState per piece."""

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

    def geometries(self) -> np.ndarray:
        """Swept segment of each piece (a point when standing: GEOS mis-indexes zero-length lines)."""
        out = np.empty(len(self), dtype=object)
        standing = np.all(self.p0 == self.p1, axis=1)
        if standing.any():
            out[standing] = shapely.points(self.p0[standing])
        if (~standing).any():
            out[~standing] = shapely.linestrings(np.stack([self.p0[~standing], self.p1[~standing]], axis=1))
        return out


def piece_arrays(path: Sequence[Point2], times: Sequence[float], robot: int) -> Pieces:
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
    state = np.where(moving, PieceState.MOVING, PieceState.WAITING)
    # a stand before the first move happens at the start: the robot has not departed yet
    first_move = int(np.argmax(moving)) if moving.any() else len(moving)
    state[:first_move] = PieceState.START
    t0 = np.concatenate([[-math.inf], t0, [ts[-1]]])
    t1 = np.concatenate([[ts[0]], t1, [math.inf]])
    a = np.concatenate([pts[:1], a, pts[-1:]])
    b = np.concatenate([pts[:1], b, pts[-1:]])
    v = np.concatenate([np.zeros((1, 2)), v, np.zeros((1, 2))])
    state = np.concatenate([[PieceState.START], state, [PieceState.GOAL]])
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
        oa = np.where(a.state[i] == PieceState.MOVING, ref - a.t0[i], 0.0)[:, None]
        ob = np.where(b.state[j] == PieceState.MOVING, ref - b.t0[j], 0.0)[:, None]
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
    with np.errstate(invalid="ignore"):
        s1, s2, _ = quadratic_roots(np.where(moving, qa, 1.0), qb, qc - allowed * allowed)
    s1, s2 = np.where(moving, s1, slo), np.where(moving, s2, shi)
    w0 = np.maximum(s1, slo) + ref
    w1 = np.minimum(s2, shi) + ref
    return Approach(i=i, j=j, time=s_star + ref, distance=dist, w0=w0, w1=w1, hit=hit)


def candidate_pairs(a: Pieces, b: Pieces, allowed: float, *, tree: shapely.STRtree | None = None,
                    same: bool = False, counted: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i into a, j into b) of pieces of different robots that come within allowed in space and share time.

    With same=True, a and b are the same set and each unordered pair is returned once (robot[i] < robot[j]).
    tree: an STRtree over b's swept segments; counted: a mask of b's pieces to pair (None: all). The pairs whose
    boxes come within allowed are narrowed by robot, time and counted before the distance test (a traffic holds
    many pieces that share no time with a's, or are hidden), in the order of tree.query's dwithin.
    """
    if not len(a) or not len(b):
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    if tree is None:
        tree = shapely.STRtree(b.geometries())
    mine = a.geometries()
    x0, y0, x1, y1 = shapely.bounds(mine).T
    ia, jb = tree.query(shapely.box(x0 - allowed, y0 - allowed, x1 + allowed, y1 + allowed))
    keep = a.robot[ia] < b.robot[jb] if same else a.robot[ia] != b.robot[jb]
    keep &= np.maximum(a.t0[ia], b.t0[jb]) < np.minimum(a.t1[ia], b.t1[jb])
    if counted is not None:
        keep &= counted[jb]
    ia, jb = ia[keep], jb[keep]
    near = shapely.dwithin(mine[ia], tree.geometries[jb], allowed)
    return ia[near], jb[near]


def _kind(a: Pieces, b: Pieces, i: int, j: int, names: tuple[str, str]) -> tuple[str, str | None]:
    sa, sb = int(a.state[i]), int(b.state[j])
    if sa != PieceState.MOVING or sb != PieceState.MOVING:
        for state in (PieceState.GOAL, PieceState.START, PieceState.WAITING):
            if sa == state:
                return state.label, names[0]
            if sb == state:
                return state.label, names[1]
    va, vb = a.v[i], b.v[j]
    cos = float(np.dot(va, vb) / (np.linalg.norm(va) * np.linalg.norm(vb)))
    if cos > PARALLEL_COS:
        return "following", None
    if cos < -PARALLEL_COS:
        return "head-on", None
    return "crossing", None


def _conflict(a: Pieces, b: Pieces, pi: int, pj: int, ids: Sequence[str], allowed: float, *, t: float,
              distance: float, t_start: float, t_end: float) -> Conflict:
    """The Conflict of pieces a[pi] and b[pj]: closest (distance [m]) at t [s], too close from t_start to t_end [s]."""
    swap = a.robot[pi] > b.robot[pj]
    pa = a.p0[pi] + (a.v[pi] * (t - a.t0[pi]) if a.state[pi] == PieceState.MOVING else 0.0)
    pb = b.p0[pj] + (b.v[pj] * (t - b.t0[pj]) if b.state[pj] == PieceState.MOVING else 0.0)
    names = (ids[int(a.robot[pi])], ids[int(b.robot[pj])])
    kind, parked = _kind(a, b, pi, pj, names)
    first, second = (names[1], names[0]) if swap else names
    place = (pa + pb) / 2.0
    return Conflict(robot_a=first, robot_b=second, kind=kind, t_start=t_start, t_end=t_end, time=max(t, 0.0),
                    place=(float(place[0]), float(place[1])), min_distance=distance, allowed=float(allowed),
                    parked=parked)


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
    new_pair = np.nonzero((np.diff(lo_r[order]) != 0) | (np.diff(hi_r[order]) != 0))[0] + 1
    out: list[Conflict] = []
    for pair in np.split(order, new_pair):  # one robot pair, by window start
        merged = merge_windows(w0[pair], w1[pair], tolerance=MERGE_TOLERANCE)
        ends = [*merged.first[1:].tolist(), len(pair)]
        for r, (start, stop) in enumerate(zip(merged.first.tolist(), ends)):
            g = pair[merged.order[start:stop]]
            low = g[dist[g] <= dist[g].min() + 1e-9]
            both_moving = (a.state[i[low]] == PieceState.MOVING) & (b.state[j[low]] == PieceState.MOVING)
            best = int(low[np.argmax(both_moving)])  # on a tie, name the kind from a moment both move
            out.append(_conflict(a, b, int(i[best]), int(j[best]), ids, allowed, t=float(tmin[best]),
                                 distance=float(dist[best]), t_start=max(float(w0[g].min()), 0.0),
                                 t_end=float(merged.hi[r])))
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
