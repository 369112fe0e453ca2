"""The monitor's per-step contact gate and per-block gap bounds, compiled with numba (one loop, not ~10 small
numpy calls each), and the bounding-box distances sim.clearance.Obstacles prunes the obstacles' parts with.

sim.monitor decides after every physics step whether PyBullet's contact list must be read, and evaluates a
block of steps at a time: how far each robot moved, the lower bounds that say where the exact obstacle gap
(shapely) and the exact nearest-robot gap are needed, and the gaps themselves. The rules and their proofs are
sim.monitor's; here they are written as plain loops over robots and steps, with the same float operations in
the same order as the array expressions they replace (numpy's hypot is the C library's, as numba's is: equal
to the bit), so every gap, minimum and decision is the same.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def could_touch(xyz, last, last_gap, last_robot_gap, floor_gap, floor_robot_gap, margin, sqrt2_up, slack,
                pre_test):
    """Whether some gap could be within margin [m] at positions xyz (n, 3) [m]: the lower bound of the last
    evaluated gaps (last_gap, last_robot_gap at positions last (n, 2)) minus the moves since. First the
    fleet-wide pre-test (the smallest gaps floor_gap, floor_robot_gap minus sqrt2_up times the largest move along
    an axis; skipped unless pre_test), then the per-robot bound. The pre-test lies below the bound (slack [m]
    covers the rounding), so it decides nothing the bound would not."""
    n = last.shape[0]
    hi = -math.inf
    lo = math.inf
    for i in range(n):
        for a in range(2):
            d = xyz[i, a] - last[i, a]
            hi = max(hi, d)
            lo = min(lo, d)
    far = sqrt2_up * max(hi, -lo)
    if pre_test and min(floor_gap, floor_robot_gap - far) - far > margin + slack:
        return False
    largest = -math.inf
    moved = np.empty(n)
    for i in range(n):
        moved[i] = np.hypot(xyz[i, 0] - last[i, 0], xyz[i, 1] - last[i, 1])
        largest = max(largest, moved[i])
    bound = math.inf
    for i in range(n):
        bound = min(bound, min(last_gap[i], last_robot_gap[i] - largest) - moved[i])
    return bound <= margin


@njit(cache=True)
def step_lengths(xy, last):
    """(k, n) distance [m] each robot moved in each step of a block xy (k, n, 2) [m], from last (n, 2) [m]."""
    k, n = xy.shape[0], xy.shape[1]
    out = np.empty((k, n))
    for i in range(n):
        px, py = last[i, 0], last[i, 1]
        for j in range(k):
            x, y = xy[j, i, 0], xy[j, i, 1]
            out[j, i] = np.hypot(x - px, y - py)
            px, py = x, y
    return out


@njit(cache=True)
def obstacle_bounds(xy, exact_xy, exact_gap, min_gap, exempt, every):
    """(k, n) lower bounds [m] on the obstacle gaps over a block (the last exact gap minus the move from where
    it was taken) and (k, n) where the exact gap is needed: where the bound is below the robot's minimum so
    far, for an exempt robot, at the block's last step, and everywhere when every is set."""
    k, n = xy.shape[0], xy.shape[1]
    bound = np.empty((k, n))
    need = np.empty((k, n), dtype=np.bool_)
    for i in range(n):
        ex, ey = exact_xy[i, 0], exact_xy[i, 1]
        for j in range(k):
            b = exact_gap[i] - np.hypot(xy[j, i, 0] - ex, xy[j, i, 1] - ey)
            bound[j, i] = b
            need[j, i] = every or b < min_gap[i] or exempt[i] or j == k - 1
    return bound, need


@njit(cache=True)
def block_gaps(xy, bounds, radius, obstacle, min_gap):
    """(k, n) gaps [m] to the walls of bounds (xmin, ymin, xmax, ymax) [m] and to obstacle (k, n) [m] (exact or
    a bound that cannot set a minimum; None: no obstacles), the smaller of both; min_gap (n,) lowered in place."""
    k, n = xy.shape[0], xy.shape[1]
    xmin, ymin, xmax, ymax = bounds
    gap = np.empty((k, n))
    for j in range(k):
        for i in range(n):
            x, y = xy[j, i, 0], xy[j, i, 1]
            g = min(min(x - xmin, xmax - x), min(y - ymin, ymax - y)) - radius
            if obstacle is not None:
                g = min(g, obstacle[j, i])
            gap[j, i] = g
            min_gap[i] = min(min_gap[i], g)
    return gap


@njit(cache=True)
def nearest_robot_gaps(xy, last, last_robot_gap, min_robot_gap, radius, slack):
    """(k, n) gaps [m] to the nearest robot over a block xy (k, n, 2) [m]: exact at the block's last step and
    wherever the lower bound (the gap at last (n, 2) minus the robot's move and the fleet's largest move since)
    comes within slack [m] of the robot's minimum; inf elsewhere. min_robot_gap (n,) lowered in place."""
    k, n = xy.shape[0], xy.shape[1]
    gap = np.full((k, n), np.inf)
    moved = np.empty(n)
    for j in range(k):
        largest = -math.inf
        for i in range(n):
            moved[i] = np.hypot(xy[j, i, 0] - last[i, 0], xy[j, i, 1] - last[i, 1])
            largest = max(largest, moved[i])
        for i in range(n):
            if j < k - 1 and not last_robot_gap[i] - moved[i] - largest < min_robot_gap[i] + slack:
                continue
            x, y = xy[j, i, 0], xy[j, i, 1]
            nearest = math.inf
            for o in range(n):
                if o != i:
                    nearest = min(nearest, np.hypot(x - xy[j, o, 0], y - xy[j, o, 1]))
            gap[j, i] = nearest - 2.0 * radius
    for i in range(n):
        for j in range(k):
            min_robot_gap[i] = min(min_robot_gap[i], gap[j, i])
    return gap


@njit(cache=True)
def box_distances(xy, boxes):
    """(N, m) distance [m] from each point of xy (N, 2) [m] to each box (m, 4) (xmin, ymin, xmax, ymax) [m] (0
    inside), and (N,) the nearest box of each point: lower bounds on the distance to whatever lies in a box."""
    count, m = xy.shape[0], boxes.shape[0]
    out = np.empty((count, m))
    nearest = np.zeros(count, dtype=np.int64)
    for q in range(count):
        x, y = xy[q, 0], xy[q, 1]
        best = math.inf
        for b in range(m):
            dx = max(boxes[b, 0] - x, 0.0, x - boxes[b, 2])
            dy = max(boxes[b, 1] - y, 0.0, y - boxes[b, 3])
            d = np.hypot(dx, dy)
            out[q, b] = d
            if d < best:
                best, nearest[q] = d, b
    return out, nearest


@njit(cache=True)
def box_candidates(lower, nearest, best, slack):
    """The (point, box) pairs of lower (N, m) [m] nearer than best[point] + slack [m], other than the point's
    nearest box: the parts still to measure, as row and column indices."""
    count = 0
    for q in range(lower.shape[0]):
        for b in range(lower.shape[1]):
            if lower[q, b] < best[q] + slack and b != nearest[q]:
                count += 1
    rows = np.empty(count, dtype=np.int64)
    cols = np.empty(count, dtype=np.int64)
    c = 0
    for q in range(lower.shape[0]):
        for b in range(lower.shape[1]):
            if lower[q, b] < best[q] + slack and b != nearest[q]:
                rows[c], cols[c] = q, b
                c += 1
    return rows, cols
