"""Departure and standing windows against the traffic, compiled with numba (the safe-interval search's
geometry and timing; planner.fleet.sipp_kernel searches on them).

- **The traffic grid** (build_grid): square cells, each listing the committed pieces whose swept segment passes
  through it, so the pieces near a node or an edge are found by walking a few cells (no tree query per move:
  near_pieces; near_split, the live ones apart from the hidden ones' trajectories).
- **Windows in closed form**, one pair of pieces at a time: when a robot standing at a node is closer than
  allowed to a piece (``standing``), and at which departure times a rest-to-rest drive runs into one
  (``departure``: the extent of y - x over the convex set where the two centres are too close, from the
  rectangle's four sides and the ellipse's two extreme points).
- **A drive's pieces** (drive_pieces), timed like a schedule's run; a node's windows and safe intervals, an
  edge's windows (node_windows, safe_intervals, edge_windows), each trajectory's union of them (found_windows
  merging: what the search stores), and their union (union_windows).

A traffic is the tuple (p0, p1, v, t0, t1, moving, live, x0, y0, cell, nx, ny, ptr, items): the committed pieces
(swept segment p0 - p1, velocity, time span, whether moving, whether it counts: Traffic.hide) and their grid.
Compiled on first use and cached on disk (``cache=True``), so later runs load it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.kernel_cache import keep_consistent


@njit(cache=True)
def profile(distance: float, top: float, accel: float) -> float:
    """Rest-to-rest time [s] over distance (planner.fleet.schedule.profile_duration)."""
    if distance <= 0.0:
        return 0.0
    if distance >= top * top / accel:
        return distance / top + top / accel
    return 2.0 * math.sqrt(distance / accel)


@njit(cache=True)
def _negative(a: float, b: float, c: float, top: float) -> tuple[float, float, bool]:
    """Where a x^2 + b x + c < 0 within [0, top]: (x1, x2, nonempty), between the distinct roots; empty where
    a <= 0."""
    if a <= 0.0:
        return 0.0, 0.0, False
    disc = b * b - 4.0 * a * c
    root = math.sqrt(max(disc, 0.0))
    x1 = max((-b - root) / (2.0 * a), 0.0)
    x2 = min((-b + root) / (2.0 * a), top)
    return x1, x2, disc > 0.0 and x1 < x2


@njit(cache=True)
def standing(px: float, py: float, qx: float, qy: float, vx: float, vy: float, t0: float, t1: float,
             moving: bool, allowed: float) -> tuple[float, float]:
    """The open window (lo, hi) [s] when a robot standing at p is closer than allowed to the piece at
    q + v (t - t0) over [t0, t1] (standing: v = 0, ends may be infinite); empty where lo >= hi."""
    fx, fy = qx - px, qy - py
    c = fx * fx + fy * fy - allowed * allowed
    if not moving:
        if c < 0.0:
            return t0, t1
        return math.inf, -math.inf
    a = vx * vx + vy * vy
    y1, y2, ok = _negative(a, 2.0 * (fx * vx + fy * vy), c, t1 - t0)
    if ok:
        return t0 + y1, t0 + y2
    return math.inf, -math.inf


@njit(cache=True)
def departure(ax: float, ay: float, wx: float, wy: float, s0: float, h: float, qx: float, qy: float, vx: float,
              vy: float, t0: float, t1: float, moving: bool, allowed: float) -> tuple[float, float]:
    """Departure times d [s] (one open window, empty where lo >= hi) for which my piece, at a + w x for
    x = s - s0 in [0, h] (s: time since departure), runs closer than allowed to theirs at q + v y for
    y = t - t0 in [0, t1 - t0] (standing: v = 0, ends may be infinite): d = t0 - s0 + (y - x) over the
    convex set where the centres are too close, whose extremes lie on the (x, y) rectangle's sides or at the
    ellipse's two extreme points."""
    r2 = allowed * allowed
    ex, ey = ax - qx, ay - qy
    if not moving:
        x1, x2, ok = _negative(wx * wx + wy * wy, 2.0 * (wx * ex + wy * ey), ex * ex + ey * ey - r2, h)
        if ok:
            return t0 - s0 - x2, t1 - s0 - x1
        return math.inf, -math.inf
    length = t1 - t0
    lo, hi = math.inf, -math.inf
    for side in range(4):  # x = 0, x = h (a quadratic in y); y = 0, y = length (a quadratic in x)
        if side < 2:
            fixed = 0.0 if side == 0 else h
            ox, oy, dx, dy, top, sign, base = ex + wx * fixed, ey + wy * fixed, -vx, -vy, length, 1.0, -fixed
        else:
            fixed = 0.0 if side == 2 else length
            ox, oy, dx, dy, top, sign, base = ex - vx * fixed, ey - vy * fixed, wx, wy, h, -1.0, fixed
        r1, r2_, ok = _negative(dx * dx + dy * dy, 2.0 * (ox * dx + oy * dy), ox * ox + oy * oy - r2, top)
        if ok:
            v1, v2 = base + sign * r1, base + sign * r2_
            lo = min(lo, min(v1, v2))
            hi = max(hi, max(v1, v2))
    det = vx * wy - wx * vy  # interior: the ellipse |e + [w, -v] z| = allowed at its two extremes of y - x
    n0, n1 = vy - wy, wx - vx
    norm = math.hypot(n0, n1)
    if abs(det) > 1e-15 and norm > 0.0:
        n0, n1 = n0 / norm, n1 / norm
        for sgn in (1.0, -1.0):
            a0 = sgn * allowed * n0 - ex
            a1 = sgn * allowed * n1 - ey
            x = (-vy * a0 + vx * a1) / det
            y = (-wy * a0 + wx * a1) / det
            if 0.0 <= x <= h and 0.0 <= y <= length:
                lo = min(lo, y - x)
                hi = max(hi, y - x)
    if lo < hi:
        shift = t0 - s0
        return shift + lo, shift + hi
    return math.inf, -math.inf


@njit(cache=True)
def _segment_distance_sq(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Squared distance [m^2] from p to the segment a - b (the grid's cell tests compare it with a squared reach:
    no libm hypot per cell, which cost about 4 % of a 100-robot plan)."""
    dx, dy = bx - ax, by - ay
    dd = dx * dx + dy * dy
    t = 0.0 if dd <= 0.0 else min(max(((px - ax) * dx + (py - ay) * dy) / dd, 0.0), 1.0)
    ex, ey = px - ax - t * dx, py - ay - t * dy
    return ex * ex + ey * ey


@njit(cache=True)
def segments_distance_sq(ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float,
                         dy: float) -> float:
    """Squared distance [m^2] between the segments a - b and c - d (0 where they cross)."""
    ux, uy, wx, wy = bx - ax, by - ay, dx - cx, dy - cy
    d1 = ux * (cy - ay) - uy * (cx - ax)  # the sides of a - b that c and d lie on, and of c - d for a and b
    d2 = ux * (dy - ay) - uy * (dx - ax)
    d3 = wx * (ay - cy) - wy * (ax - cx)
    d4 = wx * (by - cy) - wy * (bx - cx)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and ((d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)):
        return 0.0
    return min(min(_segment_distance_sq(cx, cy, ax, ay, bx, by), _segment_distance_sq(dx, dy, ax, ay, bx, by)),
               min(_segment_distance_sq(ax, ay, cx, cy, dx, dy), _segment_distance_sq(bx, by, cx, cy, dx, dy)))


@njit(cache=True)
def build_grid(p0: np.ndarray, p1: np.ndarray, cell: float,
               keep: np.ndarray) -> tuple[float, float, int, int, np.ndarray, np.ndarray]:
    """Square cells of side cell [m] over the swept segments p0 - p1 (n, 2) of the pieces kept (keep: a mask):
    (x0, y0, nx, ny, ptr, items), cell (i, j) listing items[ptr[k]:ptr[k + 1]] for k = j nx + i. A piece is
    listed in every cell its segment passes through (the cell's centre within half a diagonal of it: a few more,
    never fewer)."""
    n = len(p0)
    if n == 0:
        return 0.0, 0.0, 1, 1, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
    x0 = min(p0[:, 0].min(), p1[:, 0].min()) - cell
    y0 = min(p0[:, 1].min(), p1[:, 1].min()) - cell
    nx = int((max(p0[:, 0].max(), p1[:, 0].max()) + cell - x0) / cell) + 1
    ny = int((max(p0[:, 1].max(), p1[:, 1].max()) + cell - y0) / cell) + 1
    reach2 = (0.5 * math.sqrt(2.0) * cell + 1e-9) ** 2
    ptr = np.zeros(nx * ny + 1, dtype=np.int64)
    items = np.zeros(0, dtype=np.int64)
    fill = np.zeros(0, dtype=np.int64)
    for sweep in range(2):  # count, then fill
        for k in range(n):
            if not keep[k]:
                continue
            ax, ay, bx, by = p0[k, 0], p0[k, 1], p1[k, 0], p1[k, 1]
            for j in range(int((min(ay, by) - y0) / cell), int((max(ay, by) - y0) / cell) + 1):
                for i in range(int((min(ax, bx) - x0) / cell), int((max(ax, bx) - x0) / cell) + 1):
                    if _segment_distance_sq(x0 + (i + 0.5) * cell, y0 + (j + 0.5) * cell, ax, ay, bx, by) <= reach2:
                        c = j * nx + i
                        if sweep == 0:
                            ptr[c + 1] += 1
                        else:
                            items[fill[c]] = k
                            fill[c] += 1
        if sweep == 0:
            ptr = np.cumsum(ptr)
            items = np.empty(ptr[-1], dtype=np.int64)
            fill = ptr[:-1].copy()
    return x0, y0, nx, ny, ptr, items


@njit(cache=True)
def near_pieces(traffic, ax: float, ay: float, bx: float, by: float, reach: float, stamp: np.ndarray, mark: int,
                first: int, only_live: bool) -> list[int]:
    """The pieces numbered from first (live ones only, or all) listed in cells within reach [m] of the segment
    a - b, each once (stamp, mark). A cell lists its pieces in ascending order, so it is read from its end."""
    out = [0 for _ in range(0)]
    _collect_near(traffic, ax, ay, bx, by, reach, stamp, mark, first, only_live, out, np.zeros(0, dtype=np.int64),
                  np.zeros((2, 0), dtype=np.int64), out, False)
    return out


@njit(cache=True)
def near_split(traffic, ax: float, ay: float, bx: float, by: float, reach: float, stamp: np.ndarray, mark: int,
               first: int, owner: np.ndarray, groups: np.ndarray, live_out: list, hidden_out: list) -> None:
    """near_pieces' pieces split: the live ones appended to live_out, and the trajectory of each hidden one
    (owner: the trajectory of each piece) to hidden_out, once (groups[0] marked with mark)."""
    _collect_near(traffic, ax, ay, bx, by, reach, stamp, mark, first, True, live_out, owner, groups, hidden_out,
                  True)


@njit(cache=True)
def _collect_near(traffic, ax: float, ay: float, bx: float, by: float, reach: float, stamp: np.ndarray, mark: int,
                  first: int, only_live: bool, out: list, owner: np.ndarray, groups: np.ndarray, hidden: list,
                  split: bool) -> None:
    """near_pieces (split False) or near_split (split True, only_live True)."""
    p0, p1, v, t0, t1, moving, live, x0, y0, cell, nx, ny, ptr, items = traffic
    if not len(items):
        return
    i0 = max(int((min(ax, bx) - reach - x0) / cell), 0)
    i1 = min(int((max(ax, bx) + reach - x0) / cell), nx - 1)
    j0 = max(int((min(ay, by) - reach - y0) / cell), 0)
    j1 = min(int((max(ay, by) + reach - y0) / cell), ny - 1)
    near2 = (reach + 0.5 * math.sqrt(2.0) * cell + 1e-9) ** 2
    point = ax == bx and ay == by
    for j in range(j0, j1 + 1):
        for i in range(i0, i1 + 1):
            k = j * nx + i
            if ptr[k + 1] == ptr[k] or items[ptr[k + 1] - 1] < first:
                continue
            if not point and _segment_distance_sq(x0 + (i + 0.5) * cell, y0 + (j + 0.5) * cell, ax, ay, bx, by) > near2:
                continue
            for m in range(ptr[k + 1] - 1, ptr[k] - 1, -1):
                piece = items[m]
                if piece < first:
                    break
                if stamp[piece] == mark:
                    continue
                if live[piece] or not only_live:
                    stamp[piece] = mark
                    out.append(piece)
                elif split:
                    stamp[piece] = mark
                    o = owner[piece]
                    if groups[0, o] != mark:
                        groups[0, o] = mark
                        hidden.append(o)


@njit(cache=True)
def safe_intervals(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The complement over [0, inf) of open windows (any order, may overlap; touching ones merge): starts
    and ends [s] of the safe intervals."""
    order = np.argsort(lo, kind="mergesort")  # the one sort the kernels compile (any order of ties merges alike)
    starts, ends = np.empty(len(lo) + 1), np.empty(len(lo) + 1)
    starts[0] = 0.0
    m = 0  # merged windows ending after 0
    k = 0
    while k < len(order):
        a, b = lo[order[k]], hi[order[k]]
        k += 1
        while k < len(order) and not lo[order[k]] > b:
            b = max(b, hi[order[k]])
            k += 1
        if b > 0.0:
            ends[m] = a
            starts[m + 1] = b
            m += 1
    ends[m] = math.inf
    keep = starts[:m + 1] < ends[:m + 1]
    return starts[:m + 1][keep], ends[:m + 1][keep]


@njit(cache=True)
def node_windows(traffic, px: float, py: float, allowed: float, stamp: np.ndarray,
                 mark: int) -> tuple[np.ndarray, np.ndarray]:
    """Open windows [s] when a robot standing at p is closer than allowed to a live piece (non-empty ones)."""
    p0, p1, v, t0, t1, moving, live, x0, y0, cell, nx, ny, ptr, items = traffic
    found = near_pieces(traffic, px, py, px, py, allowed, stamp, mark, np.int64(0), np.bool_(True))  # not literals:
    lo, hi = np.empty(len(found)), np.empty(len(found))
    m = 0
    for piece in found:
        a, b = standing(px, py, p0[piece, 0], p0[piece, 1], v[piece, 0], v[piece, 1], t0[piece], t1[piece],
                        moving[piece], allowed)
        if a < b and b > 0.0:
            lo[m], hi[m] = a, b
            m += 1
    return lo[:m], hi[:m]


@njit(cache=True)
def drive_pieces(ax: float, ay: float, bx: float, by: float, top: float, accel: float,
                 pieces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rest-to-rest drive a -> b as linear pieces, timed like a schedule's run (its ramps cut into pieces
    equal-time pieces, planner.fleet.schedule.ramp_breakpoints): start points (k, 2), velocities (k, 2),
    start times and durations [s]."""
    length = math.hypot(bx - ax, by - ay)
    total = profile(length, top, accel)
    ramp = min(top / accel, math.sqrt(length / accel))
    s = [0.0]
    t = [0.0]
    if pieces > 0:
        for k in range(1, pieces + 1):
            tk = ramp * k / pieces
            sk = 0.5 * accel * tk * tk
            if 0.0 < sk < length:
                s.append(sk)
                t.append(tk)
        last = pieces - 1 if total - ramp <= ramp + 1e-12 else pieces
        for k in range(last, 0, -1):
            tk = ramp * k / pieces
            sk = length - 0.5 * accel * tk * tk
            if 0.0 < sk < length:
                s.append(sk)
                t.append(total - tk)
    s.append(length)
    t.append(total)
    ux, uy = (bx - ax) / length, (by - ay) / length
    n = len(s) - 1
    pts, vel, starts, durations = np.empty((n, 2)), np.empty((n, 2)), np.empty(n), np.empty(n)
    for k in range(n):
        xa, ya = ax + s[k] * ux, ay + s[k] * uy
        xb, yb = ax + s[k + 1] * ux, ay + s[k + 1] * uy
        dt = t[k + 1] - t[k]
        pts[k, 0], pts[k, 1] = xa, ya
        vel[k, 0], vel[k, 1] = (xb - xa) / dt, (yb - ya) / dt
        starts[k], durations[k] = t[k], dt
    return pts, vel, starts, durations


@njit(cache=True)
def edge_windows(traffic, ax: float, ay: float, bx: float, by: float, top: float, accel: float, pieces: int,
                 allowed: float, stamp: np.ndarray, mark: int, first: int,
                 only_live: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Open windows (lo, hi) of departure times [s] at which the drive a -> b runs into a piece numbered from
    first (live ones only, or all), and the piece of each (non-empty windows ending after 0; may overlap)."""
    alone = np.zeros(len(traffic[0]), dtype=np.int64)  # one trajectory: the windows unmerged
    found = near_pieces(traffic, ax, ay, bx, by, allowed, stamp, mark, first, only_live)
    return found_windows(traffic, alone, trajectory_marks(alone), found, ax, ay, bx, by, top, accel, pieces, allowed,
                         mark, False)


@njit(cache=True)
def trajectory_marks(owner: np.ndarray) -> np.ndarray:
    """Room for found_windows (and near_split) to group pieces by trajectory (owner: the trajectory of each
    piece): per trajectory the mark of the call that last met it and its group in that call."""
    return np.zeros((2, owner.max() + 1 if len(owner) else 1), dtype=np.int64)


@njit(cache=True)
def found_windows(traffic, owner: np.ndarray, groups: np.ndarray, found: list, ax: float, ay: float, bx: float,
                  by: float, top: float, accel: float, pieces: int, allowed: float, mark: int,
                  merge: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The departure windows of the drive a -> b against the pieces found (distinct; in any order: the windows,
    and each trajectory's union, are the same), with the piece of each; merge: each trajectory's windows merged
    (its union as union_windows makes it, each merged window with one piece of the trajectory: what the search
    stores of an edge, fewer windows to store and read, and the same union of those of any set of trajectories,
    hiding being by trajectory). mark: distinct from every earlier call's with these groups.

    Of the pieces found, those in the box round all the drive's pieces' boxes (grown by allowed; a piece outside
    has no window whatever the departure, a test that only skips pairs the pieces' own would) are taken trajectory
    by trajectory (a counting sort on groups, the trajectories' marks: no sort of the pieces), each against the
    drive's pieces from the last (a drive's later pieces meet a piece at earlier departures, and a trajectory's
    pieces are timed in order, so its windows come nearly sorted by lo); a pair whose boxes do not meet is
    skipped too. Merging sorts each trajectory's windows by lo in place (insertion) and merges them as
    union_windows does: no sort of all the edge's windows. A union does not depend on the order its windows come
    in (ties in lo merge alike)."""
    p0, p1, v, t0, t1, moving, live, x0, y0, cell, nx, ny, ptr, items = traffic
    if not len(found):
        return np.empty(0), np.empty(0), np.empty(0, dtype=np.int64)
    pts, vel, starts, durations = drive_pieces(ax, ay, bx, by, top, accel, pieces)
    n = len(pts)
    box = np.empty((n, 4))  # each drive piece's box grown by allowed: x min, x max, y min, y max
    for k in range(n):
        xa, ya = pts[k, 0], pts[k, 1]
        xb, yb = xa + vel[k, 0] * durations[k], ya + vel[k, 1] * durations[k]
        box[k, 0], box[k, 1] = min(xa, xb) - allowed, max(xa, xb) + allowed
        box[k, 2], box[k, 3] = min(ya, yb) - allowed, max(ya, yb) + allowed
    lx, hx, ly, hy = box[:, 0].min(), box[:, 1].max(), box[:, 2].min(), box[:, 3].max()
    near = np.empty(len(found), dtype=np.int64)  # the pieces in the drive's box
    ends = np.zeros(len(found) + 1, dtype=np.int64)  # per trajectory, in the order met: its count, then end
    count, trajectories = 0, 0
    for piece in found:
        if (max(p0[piece, 0], p1[piece, 0]) < lx or min(p0[piece, 0], p1[piece, 0]) > hx
                or max(p0[piece, 1], p1[piece, 1]) < ly or min(p0[piece, 1], p1[piece, 1]) > hy):
            continue
        o = owner[piece]
        if groups[0, o] != mark:
            groups[0, o], groups[1, o] = mark, trajectories
            trajectories += 1
        ends[groups[1, o] + 1] += 1
        near[count] = piece
        count += 1
    for k in range(trajectories):
        ends[k + 1] += ends[k]
    fill = ends[:trajectories].copy()
    grouped = np.empty(count, dtype=np.int64)  # by trajectory (a counting sort), each one's pieces reversed
    for k in range(count - 1, -1, -1):  # from the order met (a cell's pieces come last first): nearly ascending
        j = groups[1, owner[near[k]]]
        grouped[fill[j]] = near[k]
        fill[j] += 1
    lo, hi = np.empty(count * n), np.empty(count * n)
    who = np.empty(count * n, dtype=np.int64)
    m = 0
    for group in range(trajectories):
        start = m
        for g in range(ends[group], ends[group + 1]):
            piece = grouped[g]
            qx0, qx1 = min(p0[piece, 0], p1[piece, 0]), max(p0[piece, 0], p1[piece, 0])
            qy0, qy1 = min(p0[piece, 1], p1[piece, 1]), max(p0[piece, 1], p1[piece, 1])
            for k in range(n - 1, -1, -1):
                if qx1 < box[k, 0] or qx0 > box[k, 1] or qy1 < box[k, 2] or qy0 > box[k, 3]:
                    continue
                a, b = departure(pts[k, 0], pts[k, 1], vel[k, 0], vel[k, 1], starts[k], durations[k],
                                 p0[piece, 0], p0[piece, 1], v[piece, 0], v[piece, 1], t0[piece], t1[piece],
                                 moving[piece], allowed)
                if a < b and b > 0.0:
                    lo[m], hi[m], who[m] = a, b, piece
                    m += 1
        if not merge or m == start:
            continue
        for k in range(start + 1, m):  # insertion sort by lo
            a, b = lo[k], hi[k]
            j = k - 1
            while j >= start and lo[j] > a:
                lo[j + 1], hi[j + 1] = lo[j], hi[j]
                j -= 1
            lo[j + 1], hi[j + 1] = a, b
        last = start
        for k in range(start + 1, m):
            if lo[k] < hi[last]:
                hi[last] = max(hi[last], hi[k])
            else:
                last += 1
                lo[last], hi[last] = lo[k], hi[k]
        for k in range(start, last + 1):
            who[k] = who[start]  # a piece of this trajectory (the sort moves lo and hi only)
        m = last + 1
    return lo[:m], hi[:m], who[:m]


@njit(cache=True)
def union_windows(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The union of open windows as disjoint open windows, sorted: overlapping windows merge, touching ones do
    not (the instant between them is outside both). A connected union of open windows is one open window, so
    a time lies in the union exactly when it lies in one of these, and the earliest time from t outside every
    window is the end of the merged window holding t (or t)."""
    order = np.argsort(lo, kind="mergesort")
    out_lo, out_hi = np.empty(len(lo)), np.empty(len(lo))
    m = -1
    for k in order:
        if m >= 0 and lo[k] < out_hi[m]:
            out_hi[m] = max(out_hi[m], hi[k])
        else:
            m += 1
            out_lo[m], out_hi[m] = lo[k], hi[k]
    return out_lo[:m + 1], out_hi[:m + 1]


keep_consistent(globals())
