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

from planner.kernel_cache import keep_consistent


@njit(cache=True)
def could_touch(xyz, last, last_gap, last_robot_gap, floor_gap, floor_robot_gap, margin, sqrt2_up, slack,
                pre_test, speed_bound, read_t, t):
    """Whether some gap could be within margin [m] at time t [s]: the lower bound of the last evaluated gaps
    (last_gap, last_robot_gap at positions last (n, 2)) minus the moves since. xyz (n, 3) [m] holds each robot's
    position at its last read, at time read_t (n,) [s]; a robot not read at t may be up to speed_bound (n,) [m/s]
    times t - read_t farther (0 for a robot read at t). First the fleet-wide pre-test (the smallest gaps
    floor_gap, floor_robot_gap minus sqrt2_up times the largest move along an axis plus the largest of those
    distances; skipped unless pre_test), then the per-robot bound. The pre-test lies below the bound (slack [m]
    covers the rounding), so it decides nothing the bound would not."""
    n = last.shape[0]
    hi = -math.inf
    lo = math.inf
    unseen = 0.0
    for i in range(n):
        for a in range(2):
            d = xyz[i, a] - last[i, a]
            hi = max(hi, d)
            lo = min(lo, d)
        unseen = max(unseen, speed_bound[i] * (t - read_t[i]))
    far = sqrt2_up * max(hi, -lo) + unseen
    if pre_test and min(floor_gap, floor_robot_gap - far) - far > margin + slack:
        return False
    largest = -math.inf
    moved = np.empty(n)
    for i in range(n):
        moved[i] = np.hypot(xyz[i, 0] - last[i, 0], xyz[i, 1] - last[i, 1]) + speed_bound[i] * (t - read_t[i])
        largest = max(largest, moved[i])
    bound = math.inf
    for i in range(n):
        bound = min(bound, min(last_gap[i], last_robot_gap[i] - largest) - moved[i])
    return bound <= margin


@njit(cache=True)
def lone_toucher(xyz, last, last_gap, last_robot_gap, margin, speed_bound, read_t, t):
    """After could_touch found some gap could be within margin [m] at time t [s]: the one robot that could be that
    close to an obstacle or a wall, or -1 when there is not exactly one or some robot could be that close to
    another robot. could_touch's per-robot bound (same arguments, same floats) split into its obstacle part
    (last_gap minus the robot's move) and its robot part (last_robot_gap minus the largest move and its own)."""
    n = last.shape[0]
    moved = np.empty(n)
    largest = -math.inf
    for i in range(n):
        moved[i] = np.hypot(xyz[i, 0] - last[i, 0], xyz[i, 1] - last[i, 1]) + speed_bound[i] * (t - read_t[i])
        largest = max(largest, moved[i])
    found = -1
    for i in range(n):
        if last_robot_gap[i] - largest - moved[i] <= margin:
            return -1
        if last_gap[i] - moved[i] <= margin:
            if found >= 0:
                return -1
            found = i
    return found


@njit(cache=True)
def take_and_gate(values, read, now, previous, previous_t, read_t, t, xyz_row, read_ts_row, gated, last, last_gap,
                  last_robot_gap, floor_gap, floor_robot_gap, margin, sqrt2_up, slack, pre_test, speed_bound):
    """One physics step's intake, in one compiled call (the monitor's per-step cost is mostly calls): take the
    positions (take), then the contact gate (could_touch) unless gated is False, when the contacts must be read
    whatever the gaps. Returns whether they must be read."""
    take(values, read, now, previous, previous_t, read_t, t, xyz_row, read_ts_row)
    if not gated:
        return True
    return could_touch(now, last, last_gap, last_robot_gap, floor_gap, floor_robot_gap, margin, sqrt2_up, slack,
                       pre_test, speed_bound, read_t, t)


@njit(cache=True)
def unwatched(xy, bounds, radius, exact_xy, exact_gap, obstacles, min_gap, min_robot_gap, speed_bound, horizon,
              margin, places, offsets, reach, exempt, parked, slack):
    """Which robots need no read for the next horizon [s] (sim.monitor's adaptive observation), from every
    robot's position xy (n, 2) [m] now: robot i may move speed_bound[i] * horizon [m] before its next read, and
    is left unread only if, even so, its gap to the walls of bounds and to the obstacles (the last exact gap
    exact_gap at exact_xy minus the move from there; obstacles False: none) stays above both its minimum so far
    min_gap and margin [m], its gap to every other robot (which may move by its own bound) above both robots'
    minima min_robot_gap and margin, and its distance to every place of its path (places[offsets[i]:offsets[i +
    1]] (m, 2) [m]) above reach [m]; never an exempt robot. A parked robot (parked (n,), one the arrival tracker
    keeps parked on its goal within its bound) is held to margin alone: its own minima are not kept (a robot
    near it keeps its own), and its places are the tracker's business. slack [m] covers the rounding."""
    n = xy.shape[0]
    xmin, ymin, xmax, ymax = bounds
    free = np.empty(n, dtype=np.bool_)
    for i in range(n):
        x, y = xy[i, 0], xy[i, 1]
        move = speed_bound[i] * horizon
        g = min(min(x - xmin, xmax - x), min(y - ymin, ymax - y)) - radius
        if obstacles:
            g = min(g, exact_gap[i] - np.hypot(x - exact_xy[i, 0], y - exact_xy[i, 1]))
        ok = not exempt[i] and g - move > max(-math.inf if parked[i] else min_gap[i], margin) + slack
        q = offsets[i + 1] if parked[i] else offsets[i]
        while ok and q < offsets[i + 1]:
            ok = np.hypot(x - places[q, 0], y - places[q, 1]) - move > reach + slack
            q += 1
        free[i] = ok
    for i in range(n):
        for o in range(i + 1, n):
            if not (free[i] or free[o]):
                continue
            d = np.hypot(xy[i, 0] - xy[o, 0], xy[i, 1] - xy[o, 1]) - 2.0 * radius
            own = -math.inf if parked[i] else min_robot_gap[i]
            other = -math.inf if parked[o] else min_robot_gap[o]
            need = max(max(own, other), margin) + slack
            if not d - (speed_bound[i] + speed_bound[o]) * horizon > need:
                free[i] = False
                free[o] = False
    return free


@njit(cache=True)
def take(values, read, now, previous, previous_t, read_t, t, xyz_row, read_ts_row):
    """Store the positions values (3 m,) (x, y, z [m] per robot) of the robots read (m,) at time t [s] in now
    (n, 3) [m] and their read times read_t (n,) [s], the positions and times they replace in previous (n, 2) [m]
    and previous_t (n,) [s]; then copy now and read_t into the buffer's rows xyz_row (n, 3) and read_ts_row
    (n,)."""
    for c in range(read.shape[0]):
        i = read[c]
        previous[i, 0] = now[i, 0]
        previous[i, 1] = now[i, 1]
        previous_t[i] = read_t[i]
    for c in range(read.shape[0]):
        i = read[c]
        now[i, 0] = values[3 * c]
        now[i, 1] = values[3 * c + 1]
        now[i, 2] = values[3 * c + 2]
        read_t[i] = t
    for i in range(now.shape[0]):  # loops, not slice assignments: no broadcasting (and its error paths) to compile
        xyz_row[i, 0], xyz_row[i, 1], xyz_row[i, 2] = now[i, 0], now[i, 1], now[i, 2]
        read_ts_row[i] = read_t[i]


@njit(cache=True)
def next_reads(xyz, previous, previous_t, t, unread, left_xy, bound, horizon, factor, floor_speed, commanded,
               finished, visiting, goal, rest0, resting_since, settled, goal_xy, goal_place, tolerance, parked_speed,
               bounds,
               radius,
               exact_xy, exact_gap,
               obstacles, min_gap, min_robot_gap, margin, places, offsets, reach, exempt, forced, slack):
    """The adaptive observation's decision at a control step, every robot just read at xyz (n, 3) [m].

    First the check: how far each robot left unread since the last control step (unread (n,), then at left_xy
    (n, 2) [m]) moved, and whether that is beyond its bound (n,) [m/s] times horizon [s] (+ slack [m]). Then
    each robot's speed since its previous read (at previous (n, 2) [m] at time previous_t (n,) [s]; now is t
    [s]), and which robots are parked: their controller finished (finished (n,): a robot still held or waiting
    short of its goal moves on, however long it rests in the goal's disc), resting on their goal for the arrival
    tracker (visiting (n,) their goal place goal (n,), having rested in it, rest0 (n,) not NaN, and resting in
    the goal's disc since resting_since (n,) [s], not NaN: sim.arrivals.Arrivals.resting_on_goal) since settled
    [s] or before, measured speed and wheel targets commanded (n,) [m/s] both below parked_speed / 2, and within
    tolerance [m] of the
    goal_xy (n, 2) and its place goal_place (n, 2) with parked_speed x horizon to spare. The new bounds (bound,
    in place): parked_speed for a parked robot, else factor x the larger of floor_speed and the measured speed
    [m/s]; unread (in place) becomes the robots unwatched leaves unread (none when forced is set), left_xy (in
    place) the positions. Returns (moved (n,) [m], allowed (n,) [m]: what the old bound let it move, beyond
    (n,), watch: the robots to read, parked (n,), whether any is beyond: a numpy reduction on so small an array
    costs 10 to 17 us between physics steps)."""
    n = xyz.shape[0]
    xy = xyz[:, :2]
    moved = np.zeros(n)
    allowed = np.zeros(n)
    beyond = np.zeros(n, dtype=np.bool_)
    parked = np.zeros(n, dtype=np.bool_)
    spare = parked_speed * horizon + slack
    for i in range(n):
        if unread[i]:
            moved[i] = np.hypot(xy[i, 0] - left_xy[i, 0], xy[i, 1] - left_xy[i, 1])
            allowed[i] = bound[i] * horizon
            beyond[i] = moved[i] > allowed[i] + slack
        span = t - previous_t[i]
        speed = np.hypot(xy[i, 0] - previous[i, 0], xy[i, 1] - previous[i, 1]) / span if span > 0 else 0.0
        inside = tolerance - spare
        resting = visiting[i] == goal[i] and not math.isnan(rest0[i]) and not math.isnan(resting_since[i])
        parked[i] = (finished[i] and resting and resting_since[i] <= settled and speed < parked_speed / 2
                     and commanded[i] < parked_speed / 2
                     and np.hypot(xy[i, 0] - goal_xy[i, 0], xy[i, 1] - goal_xy[i, 1]) < inside
                     and np.hypot(xy[i, 0] - goal_place[i, 0], xy[i, 1] - goal_place[i, 1]) < inside)
        bound[i] = parked_speed if parked[i] else factor * max(speed, floor_speed)
    free = unwatched(xy, bounds, radius, exact_xy, exact_gap, obstacles, min_gap, min_robot_gap, bound, horizon,
                     margin, places, offsets, reach, exempt, parked, slack)
    any_beyond = False
    for i in range(n):
        unread[i] = free[i] and not forced
        left_xy[i, 0], left_xy[i, 1] = xy[i, 0], xy[i, 1]
        any_beyond = any_beyond or beyond[i]
    return moved, allowed, beyond, np.flatnonzero(~unread), parked, any_beyond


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
def block_speeds(steps, read_ts, last_read_ts, physics_hz, dt):
    """(k, n) speeds [m/s] over a block from the moves steps (k, n) [m] (step_lengths): each move over the physics
    steps it spans, max(1, rint(hz x the time since the robot's read before)) [s] with read times read_ts (k, n)
    [s] and last_read_ts (n,) [s] before the block (set to the block's last row, in place); the arrays
    ``steps / (dt * np.maximum(np.rint(np.diff(read_ts, axis=0, prepend=last[None]) * hz), 1.0))`` to the bit."""
    k, n = steps.shape[0], steps.shape[1]
    out = np.empty((k, n))
    for i in range(n):
        before = last_read_ts[i]
        for j in range(k):
            span = max(np.rint((read_ts[j, i] - before) * physics_hz), 1.0)
            out[j, i] = steps[j, i] / (dt * span)
            before = read_ts[j, i]
        last_read_ts[i] = before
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
def box_screen(xy, bound, need, boxes, radius, min_gap, exempt, slack):
    """Where obstacle_bounds asks for the exact obstacle gap at a step of the block xy (k, n, 2) [m] other than
    its last, for a robot not exempt: a second lower bound, the distance to the nearest of the obstacle parts'
    bounding boxes (m, 4) (xmin, ymin, xmax, ymax) [m] minus radius and slack [m] (a part lies inside its box;
    slack covers GEOS's rounding). Where that is not below the robot's minimum min_gap (n,) [m], the step cannot
    set a new one: need (k, n) is cleared and bound (k, n) raised to it, in place (never below the minimum, so
    the minima come out the same). Returns how many steps were cleared."""
    k, n, m = xy.shape[0], xy.shape[1], boxes.shape[0]
    cleared = 0
    for j in range(k - 1):
        for i in range(n):
            if not need[j, i] or exempt[i]:
                continue
            x, y = xy[j, i, 0], xy[j, i, 1]
            lowest = math.inf
            for b in range(m):
                dx = max(boxes[b, 0] - x, 0.0, x - boxes[b, 2])
                dy = max(boxes[b, 1] - y, 0.0, y - boxes[b, 3])
                lowest = min(lowest, np.hypot(dx, dy) - radius - slack)
                if lowest < min_gap[i]:
                    break
            if lowest >= min_gap[i]:
                need[j, i] = False
                bound[j, i] = max(bound[j, i], lowest)
                cleared += 1
    return cleared


@njit(cache=True)
def min_screen(xy, bound, need, boxes, box_parts, radius, exempt, slack):
    """Where the exact obstacle gap is still asked for at two or more steps of the block xy (k, n, 2) [m] for a
    robot not exempt (after obstacle_bounds and box_screen): only the steps that could hold the robot's smallest
    gap of the block keep it. A step's gap is at least its distance to the nearest of all the parts' bounding boxes
    (m, 4) [m] minus radius and slack [m]; and where a part is its own bounding box (box_parts (m,)), the distance
    to that box is the distance to the part, so a step's gap is at most its distance to the nearest such box minus
    radius plus slack (slack covers GEOS's rounding either way). A step other than the block's last whose lower
    bound exceeds the smallest upper bound of the robot's asked-for steps lies above the block's minimum: need
    (k, n) is cleared there and bound (k, n) raised to that lower bound, in place (above the minimum of the block,
    so the minima come out the same; the last step stays: it is the next block's reference). Returns how many
    steps were cleared."""
    k, n, m = xy.shape[0], xy.shape[1], boxes.shape[0]
    lower = np.empty(k)
    cleared = 0
    for i in range(n):
        if exempt[i]:
            continue
        asked = 0
        for j in range(k):
            if need[j, i]:
                asked += 1
        if asked < 2:
            continue
        upper = math.inf
        for j in range(k):
            if not need[j, i]:
                continue
            x, y = xy[j, i, 0], xy[j, i, 1]
            lo = math.inf
            up = math.inf
            for b in range(m):
                dx = max(boxes[b, 0] - x, 0.0, x - boxes[b, 2])
                dy = max(boxes[b, 1] - y, 0.0, y - boxes[b, 3])
                d = np.hypot(dx, dy)
                lo = min(lo, d)
                if box_parts[b]:
                    up = min(up, d)
            lower[j] = lo - radius - slack
            upper = min(upper, up - radius + slack)
        for j in range(k - 1):
            if need[j, i] and lower[j] > upper:
                need[j, i] = False
                bound[j, i] = max(bound[j, i], lower[j])
                cleared += 1
    return cleared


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
def evaluate_block(xy, last, distance, bounds, radius, obstacle, min_gap, last_robot_gap, min_robot_gap, robot_slack,
                   read_ts, last_read_ts, physics_hz, dt, last_gap):
    """A block's evaluation (sim.monitor's flush), one compiled call: the moves from last (n, 2) [m] (step_lengths)
    summed into distance (n,) [m] as numpy's sum over the steps does, the gaps (block_gaps, with obstacle (k, n)
    [m] or None), the nearest-robot gaps (nearest_robot_gaps from last and last_robot_gap, slack robot_slack [m];
    with last_robot_gap -inf every step's is exact, robot_gaps(centre_distances(xy)) to the bit) and the speeds
    (block_speeds); then the block's last step becomes the reference: last, last_gap and last_robot_gap (n,) [m]
    set to it, in place. Returns (gap (k, n), robot_gap (k, n), speeds (k, n) [m/s], the smallest of last_gap, of
    last_robot_gap)."""
    k, n = xy.shape[0], xy.shape[1]
    steps = step_lengths(xy, last)
    for i in range(n):
        total = steps[0, i]
        for j in range(1, k):
            total += steps[j, i]
        distance[i] += total
    gap = block_gaps(xy, bounds, radius, obstacle, min_gap)
    robot_gap = nearest_robot_gaps(xy, last, last_robot_gap, min_robot_gap, radius, robot_slack)
    speeds = block_speeds(steps, read_ts, last_read_ts, physics_hz, dt)
    floor_gap = math.inf
    floor_robot_gap = math.inf
    for i in range(n):
        last[i, 0], last[i, 1] = xy[k - 1, i, 0], xy[k - 1, i, 1]
        last_gap[i] = gap[k - 1, i]
        last_robot_gap[i] = robot_gap[k - 1, i]
        floor_gap = min(floor_gap, last_gap[i])
        floor_robot_gap = min(floor_robot_gap, last_robot_gap[i])
    return gap, robot_gap, speeds, floor_gap, floor_robot_gap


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
            d = math.sqrt(dx * dx + dy * dy)  # as GEOS measures a point from a corner
            out[q, b] = d
            if d < best:
                best, nearest[q] = d, b
    return out, nearest


@njit(cache=True)
def box_block_gaps(xy, boxes, radius):
    """(k, n) gaps [m] of footprints of radius [m] at xy (k, n, 2) [m] to obstacles made of the axis-aligned boxes
    (m, 4) (xmin, ymin, xmax, ymax) [m] alone: the distance to the nearest box (0 inside) minus radius, the same
    floats as box_distances (the square root of the smallest square: sqrt is monotone, so it is the smallest of
    the roots, and one root per point instead of one per box)."""
    k, n, m = xy.shape[0], xy.shape[1], boxes.shape[0]
    out = np.empty((k, n))
    for j in range(k):
        for i in range(n):
            x, y = xy[j, i, 0], xy[j, i, 1]
            best = math.inf
            for b in range(m):
                dx = max(boxes[b, 0] - x, 0.0, x - boxes[b, 2])
                dy = max(boxes[b, 1] - y, 0.0, y - boxes[b, 3])
                best = min(best, dx * dx + dy * dy)
            out[j, i] = math.sqrt(best) - radius
    return out


@njit(cache=True)
def nearest_parts(lower, box_parts):
    """From lower (N, m), the distances [m] of N points to the parts' bounding boxes (box_distances): (N,) each
    point's distance [m] to the nearest part that is its own bounding box (box_parts (m,); its box distance is its
    distance; inf when there is none), and (N,) the part with the nearest box among the others (-1: none)."""
    count, m = lower.shape[0], lower.shape[1]
    best = np.full(count, math.inf)
    other = np.full(count, -1, dtype=np.int64)
    for q in range(count):
        near = math.inf
        for b in range(m):
            d = lower[q, b]
            if box_parts[b]:
                best[q] = min(best[q], d)
            elif d < near:
                near, other[q] = d, b
    return best, other


@njit(cache=True)
def box_candidates(lower, nearest, best, slack, skip):
    """The (point, box) pairs of lower (N, m) nearer than best[point] + slack [m], other than the point's nearest
    box and the boxes skip (m,) marks: the parts still to measure, as row and column indices."""
    count = 0
    for q in range(lower.shape[0]):
        for b in range(lower.shape[1]):
            if lower[q, b] < best[q] + slack and b != nearest[q] and not skip[b]:
                count += 1
    rows = np.empty(count, dtype=np.int64)
    cols = np.empty(count, dtype=np.int64)
    c = 0
    for q in range(lower.shape[0]):
        for b in range(lower.shape[1]):
            if lower[q, b] < best[q] + slack and b != nearest[q] and not skip[b]:
                rows[c], cols[c] = q, b
                c += 1
    return rows, cols


keep_consistent(globals())
