"""The arrival tracker's block scans, compiled with numba: per robot, one pass over a block of physics steps.

sim.arrivals feeds the fleet's measured positions and speeds a block of steps at a time. What it does with
them on every step is the same for every robot and depends on nothing but that robot's own column, so it is
written here as one loop per robot over the block, compiled (the numpy version it replaces spent ~50 small
array calls per block, ~25 us per physics step at 20 robots):

- **scan** finds each robot's first *event* of the block (leaving the visited place's disc, a handover to the
  next place, crossing it, or coming back into the stop place just left; the per-robot rules of sim.arrivals
  then run in Python there) and, up to it, observes the visit: the first strict closest approach and the first
  and last step at rest.
- **goal_watch**: since when each robot rests within tolerance of its goal, after the block.

Every quantity is formed by the same float operations as sim.arrivals' array rules it mirrors (numpy's hypot
is the C library's, as numba's is: equal to the bit), so the times are the same.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.kernel_cache import keep_consistent


@njit(cache=True)
def scan(times, xy, speeds, robots, visiting, goal, visit_xy, next_xy, prev_xy, visit_stop, next_stop,
         next_reach, left, left_xy, best_d, best_t, rest0, rest1, near, tolerance, radius, rest_speed,
         leave_margin, away_margin, near_rest, no_visit):
    """For each robot robots[c]: the index of its first event in the block (len(times): none), observing the
    visit up to it (best_d, best_t, rest0, rest1 and near, rested within near_rest, updated in place). xy
    (k, n, 2) [m] and speeds (k, n) [m/s] hold all robots; the state arrays are indexed by robot."""
    k = len(times)
    first = np.full(len(robots), k, dtype=np.int64)
    for c in range(len(robots)):
        i = robots[c]
        vis = visiting[i] != no_visit
        vx, vy = visit_xy[i, 0], visit_xy[i, 1]
        nx, ny = next_xy[i, 0], next_xy[i, 1]
        px, py = prev_xy[i, 0], prev_xy[i, 1]
        lx, ly = left_xy[i, 0], left_xy[i, 1]
        comeback = (not vis) and left[i] != no_visit  # coming back into the stop place just left resumes it
        had_rest = not math.isnan(rest0[i])
        at_stop = vis and visit_stop[i]
        at_goal = visiting[i] == goal[i]
        parked = at_goal and had_rest
        settle = at_goal and not parked
        reach = next_reach[i]
        stop_next = next_stop[i]
        at_rest = False  # rested in the disc at this step or before (within the block)
        observing = vis and not parked
        m = math.inf
        mj = -1
        r0 = -1
        r1 = -1
        near_seen = near[i]  # rested within near_rest of the visited place, before this step
        for j in range(k):
            x, y = xy[j, i, 0], xy[j, i, 1]
            sp = speeds[j, i]
            dv = np.hypot(x - vx, y - vy)
            dn = np.hypot(x - nx, y - ny)
            rested_before = at_rest or had_rest
            if vis and sp < rest_speed:
                at_rest = True
            leave = tolerance + (leave_margin if rested_before else 0.0)
            here = dv if (vis and dv <= leave) else math.inf
            passing = (not at_stop) or (near_seen and sp >= rest_speed and here > min(best_d[i], m) + away_margin)
            short = sp < rest_speed and stop_next and not at_stop
            handover = dn <= tolerance and ((dn < here and passing) or short)
            past = (x - nx) * (nx - px) + (y - ny) * (ny - py) >= 0.0
            crossing = dn <= radius and past and passing
            back = comeback and np.hypot(x - lx, y - ly) <= tolerance
            if (vis and dv > leave) or (dn <= reach and (handover or crossing)) or back:
                first[c] = j
                break
            if observing:
                if dv < m:
                    m, mj = dv, j
                if sp < rest_speed:
                    if r0 < 0:
                        r0 = j
                    r1 = j
                    if dv <= near_rest:
                        near_seen = True
                    if settle:
                        observing = False  # came to rest at its goal: observed up to this step
        if mj >= 0 and m < best_d[i]:
            best_d[i], best_t[i] = m, times[mj]
        if r0 >= 0:
            if math.isnan(rest0[i]):
                rest0[i] = times[r0]
            rest1[i] = times[r1]
        if near_seen:
            near[i] = True
    return first


@njit(cache=True)
def goal_watch(times, xy, speeds, goal_xy, goal_rest, tolerance, rest_speed):
    """goal_rest (n,) [s] after the block: when each robot's last run of rest within tolerance of its goal
    began (NaN: not at rest there at the block's last step), updated in place."""
    k = len(times)
    for i in range(len(goal_rest)):
        gx, gy = goal_xy[i, 0], goal_xy[i, 1]
        calm = -1  # the last step not at rest in the goal's disc
        resting = False
        for j in range(k):
            resting = np.hypot(xy[j, i, 0] - gx, xy[j, i, 1] - gy) <= tolerance and speeds[j, i] < rest_speed
            if not resting:
                calm = j
        if not resting:
            goal_rest[i] = math.nan
        elif calm >= 0:
            goal_rest[i] = times[min(calm + 1, k - 1)]
        elif math.isnan(goal_rest[i]):
            goal_rest[i] = times[0]


@njit(cache=True)
def watch_and_scan(times, xy, speeds, robots, goal_xy, goal_rest, visiting, goal, visit_xy, next_xy, prev_xy,
                   visit_stop, next_stop, next_reach, left, left_xy, best_d, best_t, rest0, rest1, near, tolerance,
                   radius, rest_speed, leave_margin, away_margin, near_rest, no_visit):
    """goal_watch, then scan, in one call (a block's first pass over every robot): scan's first events and how
    many of the robots have one in the block."""
    goal_watch(times, xy, speeds, goal_xy, goal_rest, tolerance, rest_speed)
    first = scan(times, xy, speeds, robots, visiting, goal, visit_xy, next_xy, prev_xy, visit_stop, next_stop,
                 next_reach, left, left_xy, best_d, best_t, rest0, rest1, near, tolerance, radius, rest_speed,
                 leave_margin, away_margin, near_rest, no_visit)
    events = 0
    for c in range(len(first)):
        if first[c] < len(times):
            events += 1
    return first, events


keep_consistent(globals())
