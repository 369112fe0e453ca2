"""Arrival tracking: the actual time at every path vertex, measured every physics step, against the plan's times.

Fed only measured positions and speeds, independently of the controller (it never asks the controller where
it thinks it is).

* A path's vertices are grouped into places: consecutive vertices within ``MERGE_DISTANCE`` of the group's
  first are one place (a repeated vertex is a wait; a few millimetres apart cannot be told apart in physics).
  The start, the goal and every place where the plan rests (turns in place, waits: it moves slower than
  ``REST_SPEED`` between two of the place's vertices) are stop places; the ramp points of a short move, a few
  millimetres apart, are driven through.
* A place is visited when the robot's centre comes within ``tolerance`` of it, or crosses the perpendicular
  through it while within one footprint ``radius``; the visit ends when the robot leaves that disc (once it
  has rested in it, ``LEAVE_MARGIN`` beyond it) or reaches the next place. A stop place the robot rested in
  and went out of is resumed if it comes back into the disc before reaching the next place (pushed out by
  station keeping before it got there: it has not left).
* A place driven through is passed at the closest approach; at a stop place the robot arrives when it comes
  to rest there (speed below ``rest_speed``) and leaves when it last rested there, and the first and last
  copies' planned times are compared with those. Both are what the plan's times mean, so nothing is biased
  by the disc. A stop place's visit is handed on only after the robot rested within ``NEAR_REST`` of it.
* A robot at rest within ``tolerance`` of its goal at the end has arrived, whatever the place sequence made
  of the vertices before it (a leg shorter than the tolerance, a vertex never come near): its arrival is when
  that last rest began (not an earlier stop inside the goal's disc, such as the turn before a 4 cm last leg).

One implementation for the fleet: during a visit the closest approach and the times at rest are kept in
arrays, a block of steps is scanned robot by robot in compiled code (sim.arrivals_kernel: observing the visit
and finding the first step where something can happen, leaving the visited place's disc or coming within reach
of the next place), and the per-robot rules of entering, handing over and leaving a place run in Python only
on those steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim.arrivals_kernel import scan, watch_and_scan

#: Path vertices closer than this [m] are measured as one place (twice the controller's 1 cm stop precision).
MERGE_DISTANCE = 0.02
#: Below this speed [m/s] a robot counts as at rest (arrived, or not yet left).
REST_SPEED = 0.02
#: A robot that has rested in a place's disc leaves it only this far [m] beyond the tolerance: at rest on the
#: disc's edge (held there by the execution layer), station keeping and the solver move it by millimetres, which
#: would otherwise end the visit and lose its departure.
LEAVE_MARGIN = 0.02
#: A stop place is handed over only once the robot, having rested in its disc, is this far [m] beyond the
#: closest it came: moving away from it, not still coming in (held by the execution layer at the disc's edge, a
#: robot rests there and then drives on into the place, through the disc of a next place closer than 2 x the
#: tolerance, which must not take the visit).
AWAY_MARGIN = 0.01
#: A stop place is handed over only once the robot has rested within this distance [m] of it (5 x the
#: controller's 1 cm stop precision): held short of a wait place, a robot that overshoots its hold point into
#: the place's disc stops there for an instant as it reverses, and station keeping pushes it back toward a next
#: place lying back along a sharp turn, which must not take the visit; a robot that stops at the place itself
#: comes within a centimetre of it.
NEAR_REST = 0.05
#: ``visiting`` of a robot between two places.
NO_VISIT = -1


def vertex_groups(path: Sequence[Sequence[float]], merge: float) -> list[list[int]]:
    """Indices of the path's vertices grouped by place: consecutive vertices within merge [m] of the group's first
    vertex are one place.

    >>> vertex_groups([(0, 0), (1, 0), (1, 0), (2, 0)], merge=0.0)
    [[0], [1, 2], [3]]
    >>> vertex_groups([(0, 0), (1, 0), (1, 0.003), (2, 0)], merge=0.02)
    [[0], [1, 2], [3]]
    """
    groups: list[list[int]] = [[0]]
    for k in range(1, len(path)):
        if math.dist(path[k], path[groups[-1][0]]) <= merge:
            groups[-1].append(k)
        else:
            groups.append([k])
    return groups


def rests_in(path: Sequence[Sequence[float]], times: Sequence[float], members: Sequence[int],
             rest_speed: float = REST_SPEED) -> bool:
    """Whether the plan is at rest somewhere in a place: between two of its consecutive vertices it moves slower
    than rest_speed [m/s] (a wait or a turn in place repeats a vertex), not merely through vertices a few
    millimetres apart (the ramp points of a short move, 6 and 18 mm apart at 0.05 to 0.17 m/s, are driven
    through).

    >>> rests_in([(0, 0), (0.01, 0), (0.01, 0)], [0.0, 0.1, 2.0], [1, 2])
    True
    >>> rests_in([(0, 0), (0.006, 0), (0.024, 0)], [0.0, 0.11, 0.22], [0, 1, 2])
    False
    """
    return any(math.dist(path[a], path[b]) < rest_speed * (times[b] - times[a])
               for a, b in zip(members, members[1:]))


def vertex_times(times: Sequence[float], groups: list[list[int]], arrive: Sequence[float | None],
                 depart: Sequence[float | None]) -> list[float | None]:
    """Actual time of each path vertex: a place's first copy at arrival, its last copy at departure, middle
    copies at their planned time clipped into [arrival, departure]; the start's only copy at departure.

    >>> vertex_times([0.0, 1.0, 3.0, 4.0], [[0], [1, 2], [3]], [0.0, 1.2, 4.5], [0.1, 3.1, None])
    [0.1, 1.2, 3.1, 4.5]
    """
    out: list[float | None] = [None] * len(times)
    last = len(groups) - 1
    for g, members in enumerate(groups):
        a, d = arrive[g], depart[g]
        for j, k in enumerate(members):
            if j == len(members) - 1 and g != last and (j > 0 or g == 0):
                out[k] = d  # leaving the place (None: never left)
            elif j == 0:
                out[k] = a
            elif a is not None:
                out[k] = min(max(times[k], a), d if d is not None and g != last else math.inf)
    return out


@dataclass(frozen=True, eq=False)
class Places:
    """One robot's timed path seen as places (groups of vertices within MERGE_DISTANCE)."""

    times: tuple[float, ...]
    """Planned time [s] of each path vertex."""
    groups: list[list[int]]
    """The path's vertex indices of each place."""
    xy: np.ndarray
    """(places, 2) position [m] of each place (its first vertex)."""
    stops: tuple[bool, ...]
    """Whether the plan stops at each place: the start, the goal, turns in place and waits."""

    @classmethod
    def of(cls, path: Sequence[Sequence[float]], times: Sequence[float]) -> Places:
        groups = vertex_groups(path, MERGE_DISTANCE)
        last = len(groups) - 1
        return cls(times=tuple(float(t) for t in times), groups=groups,
                   xy=np.asarray([path[g[0]] for g in groups], dtype=float),
                   stops=tuple(g == 0 or g == last or rests_in(path, times, members)
                               for g, members in enumerate(groups)))

    @property
    def goal(self) -> int:
        """Index of the last place."""
        return len(self.stops) - 1


@dataclass(frozen=True)
class Arrival:
    """What one robot's arrival tracking measured over a whole run."""

    arrival_time_s: float | None
    """When the robot came to rest at its goal [s] (None: it did not)."""
    vertex_times_s: tuple[float | None, ...]
    """Actual time [s] at each plan vertex (None: not reached)."""
    max_deviation_s: float | None
    """Largest |actual - planned| [s] over the vertices reached (None if none)."""

    @property
    def reached_goal(self) -> bool:
        return self.arrival_time_s is not None


class Arrivals:
    """Arrival tracking of a fleet: feed :meth:`step` every physics step, then :meth:`finish` once."""

    def __init__(self, plans: Sequence, *, tolerance: float, radius: float, rest_speed: float = REST_SPEED):
        """plans: one object per robot with ``path`` and ``times`` (a planner.plan.RobotPlan)."""
        self.places = [Places.of(plan.path, plan.times) for plan in plans]
        self.tolerance = tolerance
        self.radius = radius
        self.rest_speed = rest_speed
        n = len(self.places)
        self.arrive: list[list[float | None]] = [[None] * len(pl.stops) for pl in self.places]
        self.depart: list[list[float | None]] = [[None] * len(pl.stops) for pl in self.places]
        # Per robot: the place being visited (NO_VISIT between places) and the next place not yet reached.
        self._visiting = np.zeros(n, dtype=int)
        self._next = np.ones(n, dtype=int)
        self._goal = np.array([pl.goal for pl in self.places], dtype=int)
        # The visit so far: closest approach (distance [m], time [s]), first and last time at rest (NaN: none).
        self._best_d = np.full(n, np.inf)
        self._best_t = np.zeros(n)
        self._rest0 = np.full(n, np.nan)
        self._rest1 = np.full(n, np.nan)
        self._near = np.zeros(n, dtype=bool)  # has rested within NEAR_REST of the place, this visit
        # Where the per-robot rules must run: beyond tolerance of _visit_xy, or within _next_reach of _next_xy.
        self._visit_xy = np.zeros((n, 2))
        self._next_xy = np.zeros((n, 2))
        # The stop place last left by going out of its disc, after resting there, while its next place is not yet
        # reached (NO_VISIT: none), and where: coming back into its disc resumes that visit.
        self._left = np.full(n, NO_VISIT, dtype=int)
        self._left_xy = np.zeros((n, 2))
        self._prev_xy = np.zeros((n, 2))
        self._visit_stop = np.zeros(n, dtype=bool)
        self._next_stop = np.zeros(n, dtype=bool)
        self._next_reach = np.full(n, -1.0)
        self._arrived = np.zeros(n, dtype=bool)
        # The goal watch: the goal itself (the path's last vertex) and since when the robot rests in its disc.
        self._goal_xy = np.asarray([plan.path[-1] for plan in plans], dtype=float).reshape(n, 2)
        self.goal_xy = self._goal_xy
        """(n, 2) each robot's goal [m] (its path's last vertex: the goal watch's centre)."""
        self.goal_place_xy = np.array([pl.xy[-1] for pl in self.places], dtype=float).reshape(n, 2)
        """(n, 2) each robot's goal place [m] (the first vertex of the goal's group: the visit's centre)."""
        self._goal_rest = np.full(n, np.nan)
        self._robots = np.arange(n)
        self._resting: np.ndarray | None = None  # resting_on_goal() since the last block (None: not taken yet)
        for i in range(n):
            self._refresh(i)

    def step(self, t: float, positions: np.ndarray, speeds: np.ndarray) -> None:
        """Feed the measured centres (n, 2) [m] and speeds (n,) [m/s] at time t [s]."""
        self.steps(np.array([t], dtype=float), positions[None], speeds[None])

    def steps(self, times: np.ndarray, positions: np.ndarray, speeds: np.ndarray) -> None:
        """Feed a block of consecutive steps: times (k,) [s], centres (k, n, 2) [m], speeds (k, n) [m/s]; the
        same as k calls of :meth:`step`, in one compiled scan (the per-robot rules run only where they must)."""
        robots = self._robots
        first, events = watch_and_scan(
            times, positions, speeds, robots, self._goal_xy, self._goal_rest, self._visiting, self._goal,
            self._visit_xy, self._next_xy, self._prev_xy, self._visit_stop, self._next_stop, self._next_reach,
            self._left, self._left_xy, self._best_d, self._best_t, self._rest0, self._rest1, self._near,
            self.tolerance, self.radius, self.rest_speed, LEAVE_MARGIN, AWAY_MARGIN, NEAR_REST, NO_VISIT)
        if events:  # the per-robot rules, where the scan stopped (as _block does)
            self._events(times, positions, speeds, robots, first)
        self._resting = None

    def _block(self, times: np.ndarray, xy: np.ndarray, speeds: np.ndarray, robots: np.ndarray) -> None:
        """The place rules over a block for the given robots (xy (k, n, 2) and speeds (k, n) hold all robots):
        observe every robot up to its first event (sim.arrivals_kernel.scan, the array rules below robot by
        robot), run that event, then the rest of its block again."""
        first = scan(times, xy, speeds, robots, self._visiting, self._goal, self._visit_xy, self._next_xy,
                     self._prev_xy, self._visit_stop, self._next_stop, self._next_reach, self._left, self._left_xy,
                     self._best_d, self._best_t, self._rest0, self._rest1, self._near, self.tolerance,
                     self.radius, self.rest_speed, LEAVE_MARGIN, AWAY_MARGIN, NEAR_REST, NO_VISIT)
        self._events(times, xy, speeds, robots, first)

    def _events(self, times: np.ndarray, xy: np.ndarray, speeds: np.ndarray, robots: np.ndarray,
                first: np.ndarray) -> None:
        """Run each robot's first event of the block (first: its step, len(times): none), then the rest of its
        block again (_block)."""
        k = len(times)
        for c in np.flatnonzero(first < k):
            i, j = int(robots[c]), int(first[c])
            self._event(i, float(times[j]), float(xy[j, i, 0]), float(xy[j, i, 1]), float(speeds[j, i]))
            self._refresh(i)
            if j + 1 < k:
                self._block(times[j + 1:], xy[j + 1:], speeds[j + 1:], np.array([i]))

    def resting_on_goal(self) -> np.ndarray:
        """(n,) which robots, at the last step fed, visit their goal, have rested in its place and rest in the
        goal's disc: nothing but leaving the disc (of the place or of the goal) or moving again can happen to
        them in the tracker."""
        if self._resting is None:
            self._resting = self._at_goal() & ~np.isnan(self._rest0) & ~np.isnan(self._goal_rest)
        return self._resting

    @property
    def goal_rest_s(self) -> np.ndarray:
        """(n,) since when [s] each robot rests in its goal's disc at the last step fed (NaN: it does not)."""
        return self._goal_rest

    def all_reached_goal(self) -> bool:
        """Every robot has come to rest at its goal (the visit may still be open)."""
        return bool(np.all(self._arrived | (self._at_goal() & ~np.isnan(self._rest0)) | ~np.isnan(self._goal_rest)))

    def finish(self) -> tuple[Arrival, ...]:
        """Close the visits still open at the end of the run (the goal, or a robot stuck at a place); per robot,
        what was measured."""
        for i, pl in enumerate(self.places):
            g = int(self._visiting[i])
            if g != NO_VISIT:
                self._close(i)
                if g < pl.goal:
                    self.depart[i][g] = None  # never left
        out = []
        for i, pl in enumerate(self.places):
            if not np.isnan(self._goal_rest[i]):  # resting on its goal at the end: arrived when that rest began
                self.arrive[i][-1] = float(self._goal_rest[i])
            times = vertex_times(pl.times, pl.groups, self.arrive[i], self.depart[i])
            devs = [abs(a - p) for a, p in zip(times, pl.times) if a is not None]
            out.append(Arrival(self.arrive[i][-1], tuple(times), max(devs) if devs else None))
        return tuple(out)

    # -- the rules ---------------------------------------------------------------------------------------------

    def _at_goal(self) -> np.ndarray:
        return self._visiting == self._goal

    def _observe(self, i: int, t: float, dist: float, speed: float) -> None:
        """During a visit: keep robot i's closest approach and first and last time at rest (dist [m] to the
        visited place, speed [m/s]; the per-step rule sim.arrivals_kernel.scan applies to a block, on scalars: a
        numpy index per field costs several microseconds between physics steps)."""
        if dist < self._best_d[i]:
            self._best_d[i] = dist
            self._best_t[i] = t
        if speed < self.rest_speed:
            if math.isnan(self._rest0[i]):
                self._rest0[i] = t
            self._rest1[i] = t
            if dist <= NEAR_REST:
                self._near[i] = True

    def _event(self, i: int, t: float, x: float, y: float, speed: float) -> None:
        """Robot i left its place's disc or came within reach of its next place: close, hand over or pass."""
        pl = self.places[i]
        here = math.inf
        visiting = int(self._visiting[i])
        if visiting != NO_VISIT:
            px, py = pl.xy[visiting]
            here = math.hypot(x - px, y - py)
            rested = not math.isnan(self._rest0[i])
            if here > self.tolerance + (LEAVE_MARGIN if rested else 0.0):
                self._close(i)
                if pl.stops[visiting] and rested and visiting < pl.goal:
                    self._left[i] = visiting  # may yet come back in (pushed out of it before it got there)
                here = math.inf
            else:
                self._observe(i, t, here, speed)
        g = int(self._next[i])
        if g > pl.goal:
            return
        px, py = pl.xy[g]
        dist = math.hypot(x - px, y - py)
        left = int(self._left[i])
        if self._visiting[i] == NO_VISIT and left != NO_VISIT:
            qx, qy = pl.xy[left]
            back = math.hypot(x - qx, y - qy)
            if back <= self.tolerance and (dist > self.tolerance or back <= dist):
                self._resume(i, left, t, back, speed)
                return
        visiting = int(self._visiting[i])
        at_stop = visiting != NO_VISIT and pl.stops[visiting]
        # Places closer than tolerance: hand over midway, or to a stop place where the robot comes to rest.
        resting_short = speed < self.rest_speed and pl.stops[g] and not at_stop  # stopped short of a stop place
        # A stop place is handed over only once the robot has rested at it and moves away again (before that,
        # a next place lying back along a sharp turn, or one whose disc the way in crosses, must not steal the
        # visit).
        passing = not at_stop or (bool(self._near[i]) and speed >= self.rest_speed
                                  and here > self._best_d[i] + AWAY_MARGIN)
        handover = (dist < here and passing) or resting_short
        if dist <= self.tolerance and handover:
            self._close(i)
            self._visiting[i], self._next[i], self._left[i] = g, g + 1, NO_VISIT
            self._observe(i, t, dist, speed)
        else:
            qx, qy = pl.xy[g - 1]
            if passing and dist <= self.radius and (x - px) * (px - qx) + (y - py) * (py - qy) >= 0.0:
                self._close(i)  # passed it off to the side: the crossing is the closest approach
                self.arrive[i][g] = self.depart[i][g] = t
                self._next[i], self._left[i] = g + 1, NO_VISIT

    def _resume(self, i: int, g: int, t: float, dist: float, speed: float) -> None:
        """Robot i came back into the disc of stop place g, which it had rested in and gone out of before reaching
        the next place: the visit goes on from the times at rest already measured there (held short of a wait
        place, a robot that overshoots its hold point into the place's disc, stops and is pushed back out by
        station keeping has not left the place: it drives in when released, and leaves it then). It has yet to
        rest at the place itself (NEAR_REST) before the visit is handed on."""
        self._visiting[i], self._left[i] = g, NO_VISIT
        self._rest0[i], self._rest1[i] = self.arrive[i][g], self.depart[i][g]
        self._observe(i, t, dist, speed)

    def _close(self, i: int) -> None:
        """End robot i's current visit and record its times."""
        g = int(self._visiting[i])
        if g == NO_VISIT:
            return
        pl = self.places[i]
        rested = not math.isnan(self._rest0[i])
        if pl.stops[g] and rested:
            self.arrive[i][g], self.depart[i][g] = float(self._rest0[i]), float(self._rest1[i])
        else:
            self.arrive[i][g] = self.depart[i][g] = float(self._best_t[i])
        if g == pl.goal and not rested:
            self.arrive[i][g] = None  # drove over the goal without stopping: not reached (yet)
        self._visiting[i] = NO_VISIT
        self._best_d[i], self._best_t[i] = math.inf, 0.0
        self._rest0[i] = self._rest1[i] = math.nan
        self._near[i] = False

    def _refresh(self, i: int) -> None:
        """Where robot i's rules must next run (after they ran)."""
        pl = self.places[i]
        visiting, g = int(self._visiting[i]), int(self._next[i])
        self._arrived[i] = self.arrive[i][-1] is not None
        if visiting != NO_VISIT:
            self._visit_xy[i] = pl.xy[visiting]
        if self._left[i] != NO_VISIT:
            self._left_xy[i] = pl.xy[self._left[i]]
        self._visit_stop[i] = visiting != NO_VISIT and pl.stops[visiting]
        self._next_stop[i] = g <= pl.goal and pl.stops[g]
        if g <= pl.goal:
            self._next_xy[i], self._prev_xy[i] = pl.xy[g], pl.xy[g - 1]
            at_stop = visiting != NO_VISIT and pl.stops[visiting]  # no crossing handover from a stop place
            self._next_reach[i] = self.tolerance if at_stop else max(self.tolerance, self.radius)
        else:
            self._next_reach[i] = -1.0
