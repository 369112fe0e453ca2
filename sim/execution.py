"""The execution layer: an action dependency graph built from the conflict-free fleet plan, and the gate that
holds a robot before a motion whose predecessors are not done.

After Hönig et al., "Persistent and Robust Execution of MAPF Schedules in Warehouses" (RA-L 2019), in
continuous space and time, with the sparse (dominance-reduced) edge set of arXiv 2412.01277:

* Each robot's timed path is cut into pieces: a straight drive or a stay (a turn in place or a wait) between
  two consecutive plan vertices, over its planned time interval [t0, t1].
* Two pieces of two robots whose swept footprints come within ``2 radius + margin`` (centre distance of the
  swept segments below that, the fleet's conflict distance; shapely's STRtree ``dwithin`` then exact
  distances) are *ordered*: if one ends, in the plan, before the other starts, an edge says the later robot
  may not pass its plan point at the later piece's start until the earlier robot has reached its plan point
  at the earlier piece's end (finished it, and so left the shared region). Pieces whose planned intervals
  overlap (a robot following another, a crossing grazed at the allowed distance) are split at their time
  midpoint, the longer first, until every close pair is ordered; past MAX_SPLIT_DEPTH halvings the pair is
  ordered start-to-start (the earlier starter first), counted in ``fallback_pairs``.
* Every edge goes from a plan time to a plan time no earlier, and a robot may always reach the plan point
  it is held at, so the graph is acyclic by construction and execution cannot deadlock
  (``DependencyGraph.check_acyclic`` verifies it).
* Between two robots an edge implied by a stronger one (it asks the first robot to have come less far, for a
  point of the second robot no earlier) is dropped.

At run time (``ExecutionGate``), each robot follows its own schedule clock. A robot's clock runs with
simulated time but never beyond the first plan time whose predecessors are not done; the controller gets a
hold point (the plan position at that time) it must not drive past. While held, the clock stands still, so the
robot's schedule is shifted by the delay it inherited and schedule keeping does not make it race to catch up.
That delay is the physical one: around a hold point the plan drives through, the clock runs as an ideal robot of
the drive limits moves (braking to the hold point, and after the release getting back up to the plan's speed,
each about v/(2a) the plan does not have), never behind where the robot measurably is, and at rate 1 wherever
the plan itself is at rest (its own stops and starts are in its times). A predecessor is done when its robot's
measured progress along its path reaches the plan position at that time (and, inside a stay, its own clock has
reached the time too). ``open`` mode is the baseline without coordination: every clock is the simulated time.
"""

from __future__ import annotations

import bisect
import graphlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import shapely

from planner.plan import RobotPlan
from sim.arrivals import vertex_times
from sim.kinematics import arc_lengths, progress_at

#: Halvings of an overlapping close pair before it is ordered start-to-start.
MAX_SPLIT_DEPTH = 40
#: While ordering an overlapping close pair by halving it, a sub-pair that keeps the distance less this
#: [m] whatever the timing needs no edge: under delays the robots keep at least 2 radius + margin - this.
GRAZE_TOLERANCE = 0.01
#: Progress slack [m]: a robot within this of a plan point along its path has reached it.
PROGRESS_TOLERANCE = 0.01
#: Time slack [s] comparing planned times.
TIME_EPS = 1e-9


class Dependency(NamedTuple):
    """Robot ``then`` may not pass its plan point at ``then_time`` [s] before robot ``first`` has reached its
    plan point at ``first_time`` [s]."""

    first: int
    first_time: float
    then: int
    then_time: float


@dataclass(frozen=True)
class DependencyGraph:
    """The ordering of a fleet plan: dependencies between robots' plan times, and how they were found."""

    robots: tuple[str, ...]
    edges: tuple[Dependency, ...]
    pieces: int
    """Pieces (drives and stays) the plans were cut into."""
    close_pairs: int
    """Pairs of pieces of two robots whose swept footprints come within the distance (before splitting)."""
    splits: int
    """Piece halvings done to order overlapping close pairs."""
    fallback_pairs: int
    """Close pairs still overlapping after MAX_SPLIT_DEPTH halvings, ordered start-to-start."""

    def incoming(self, robot: int) -> list[Dependency]:
        """The dependencies robot waits on, by its plan time."""
        return sorted((e for e in self.edges if e.then == robot), key=lambda e: (e.then_time, e.first))

    def check_acyclic(self) -> None:
        """Raise RuntimeError if execution could deadlock: a cycle among the events "robot reached plan time"
        and "robot passed it", linked by each robot's own time order and by the dependencies (first reached
        -> then passed). There is none by construction: every link goes forward in plan time.

        When every dependency's then_time is no earlier than its first_time, that is the proof: ordered by (plan
        time, reached before passed), each robot's own links and each dependency go strictly forward, so no
        cycle can close (one comparison per edge, not a topological sort). Otherwise the events are sorted."""
        if all(e.then_time >= e.first_time for e in self.edges):
            return
        events: dict[int, set[float]] = {}
        for e in self.edges:
            events.setdefault(e.first, set()).add(e.first_time)
            events.setdefault(e.then, set()).add(e.then_time)
        sorter: graphlib.TopologicalSorter = graphlib.TopologicalSorter()
        for robot, times in events.items():
            ordered = sorted(times)
            for k, t in enumerate(ordered):
                sorter.add((robot, t, "passed"), (robot, t, "reached"))
                if k:
                    sorter.add((robot, t, "reached"), (robot, ordered[k - 1], "passed"))
        for e in self.edges:
            sorter.add((e.then, e.then_time, "passed"), (e.first, e.first_time, "reached"))
        try:
            sorter.prepare()
        except graphlib.CycleError as exc:
            raise RuntimeError(f"the execution graph has a cycle: {exc.args[1]}") from None

    def to_dict(self) -> dict:
        """The figures metrics.json reports (counts only: the same plan gives the same figures)."""
        return {"dependencies": len(self.edges), "pieces": self.pieces, "close_pairs": self.close_pairs,
                "splits": self.splits, "fallback_pairs": self.fallback_pairs}


def _segments(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Shapely segments from rows of start and end points (a stay is a zero-length segment)."""
    return shapely.linestrings(np.stack([p0, p1], axis=1))


def build_dependency_graph(plans: Sequence[RobotPlan], distance: float, *,
                           graze: float = GRAZE_TOLERANCE) -> DependencyGraph:
    """The dependency graph of a conflict-free fleet plan for the centre distance [m] (2 radius + margin).

    Pairs of pieces whose swept segments come closer than ``distance`` are ordered; while ordering an
    overlapping pair by halving it, a sub-pair that keeps ``distance - graze`` [m] whatever the timing needs no
    edge, so under any delays the robots keep at least distance - graze apart where their plans come close.
    """
    robot, t0, t1, p0, p1 = [], [], [], [], []
    for i, plan in enumerate(plans):
        pts = np.asarray(plan.path, dtype=float).reshape(-1, 2)
        ts = np.asarray(plan.times, dtype=float)
        k = np.flatnonzero(np.diff(ts) > TIME_EPS)
        robot.append(np.full(len(k), i))
        t0.append(ts[k])
        t1.append(ts[k + 1])
        p0.append(pts[k])
        p1.append(pts[k + 1])
    robot, t0, t1 = np.concatenate(robot), np.concatenate(t0), np.concatenate(t1)
    p0, p1 = np.concatenate(p0).reshape(-1, 2), np.concatenate(p1).reshape(-1, 2)
    firsts: list[np.ndarray] = []
    splits = fallbacks = close = 0
    if len(robot):
        geoms = _segments(p0, p1)
        # candidates: bounding boxes grown by the distance overlap (cheap), then exact distances
        lo, hi = np.minimum(p0, p1) - distance, np.maximum(p0, p1) + distance
        boxes = shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1])
        left, right = shapely.STRtree(boxes).query(boxes)
        keep = (left < right) & (robot[left] != robot[right])
        left, right = left[keep], right[keep]
        near = shapely.distance(geoms[left], geoms[right]) < distance
        left, right = left[near], right[near]
        close = int(len(left))
        # Pair state: robot, interval and end points of both sides (a: the left piece, b: the right one).
        a = [robot[left], t0[left], t1[left], p0[left], p1[left]]
        b = [robot[right], t0[right], t1[right], p0[right], p1[right]]
        depth = 0
        while len(a[0]):
            before = a[2] <= b[1] + TIME_EPS
            after = (b[2] <= a[1] + TIME_EPS) & ~before
            # columns: first robot, first time, then robot, then time (never before the first time)
            firsts.append(np.column_stack([a[0][before], a[2][before], b[0][before],
                                           np.maximum(b[1][before], a[2][before])]))
            firsts.append(np.column_stack([b[0][after], b[2][after], a[0][after],
                                           np.maximum(a[1][after], b[2][after])]))
            rest = ~before & ~after
            a = [col[rest] for col in a]
            b = [col[rest] for col in b]
            if not len(a[0]):
                break
            if depth >= MAX_SPLIT_DEPTH:  # never seen with graze > 0 on a conflict-free plan; kept monotone
                fallbacks = int(len(a[0]))
                a_first = (a[1] < b[1]) | ((a[1] == b[1]) & (a[0] < b[0]))
                firsts.append(np.column_stack([np.where(a_first, a[0], b[0]), np.minimum(a[1], b[1]),
                                               np.where(a_first, b[0], a[0]), np.maximum(a[1], b[1])]))
                break
            splits += int(len(a[0]))
            a, b = _halve(a, b)
            keep = shapely.distance(_segments(a[3], a[4]), _segments(b[3], b[4])) < distance - graze
            a = [col[keep] for col in a]
            b = [col[keep] for col in b]
            depth += 1
    table = sparse_table(np.concatenate(firsts) if firsts else np.zeros((0, 4)))
    edges = [Dependency(int(f), ft, int(th), tt) for f, ft, th, tt in table.tolist()]
    return DependencyGraph(robots=tuple(p.id for p in plans), edges=tuple(edges), pieces=len(robot),
                           close_pairs=close, splits=splits, fallback_pairs=fallbacks)


def _halve(a: list[np.ndarray], b: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Each pair becomes two: the side with the longer planned interval is cut at its time midpoint."""
    split_a = (a[2] - a[1]) >= (b[2] - b[1])

    def cut(side: list[np.ndarray], rows: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        r, s0, s1, q0, q1 = (col[rows] for col in side)
        mid = 0.5 * (s0 + s1)
        qm = 0.5 * (q0 + q1)  # linear motion: the time midpoint is the point midway
        return [r, s0, mid, q0, qm], [r, mid, s1, qm, q1]

    def take(side: list[np.ndarray], rows: np.ndarray) -> list[np.ndarray]:
        return [col[rows] for col in side]

    a_lo, a_hi = cut(a, split_a)
    b_lo, b_hi = cut(b, ~split_a)
    new_a = [np.concatenate(cols) for cols in zip(a_lo, a_hi, take(a, ~split_a), take(a, ~split_a), strict=True)]
    new_b = [np.concatenate(cols) for cols in zip(take(b, split_a), take(b, split_a), b_lo, b_hi, strict=True)]
    return new_a, new_b


def sparse_table(table: np.ndarray) -> np.ndarray:
    """Drop every dependency implied by another between the same two robots: rows (first, first_time, then,
    then_time); (first_time, then_time) is implied by (f', t') when f' >= first_time and t' <= then_time (the
    other asks the first robot to have come farther, for an earlier point of the second). Sorted by then,
    then_time.

    >>> sparse_table(np.array([[0, 1.0, 1, 5.0], [0, 2.0, 1, 4.0], [0, 3.0, 1, 6.0], [2, 1.0, 1, 5.0]])).tolist()
    [[0.0, 2.0, 1.0, 4.0], [2.0, 1.0, 1.0, 5.0], [0.0, 3.0, 1.0, 6.0]]
    """
    if not len(table):
        return table.reshape(0, 4)
    first, ftime, then, ttime = table.T
    order = np.lexsort((-ftime, ttime, first, then))
    first, ftime, then, ttime = first[order], ftime[order], then[order], ttime[order]
    group = np.concatenate([[0], np.cumsum((np.diff(first) != 0) | (np.diff(then) != 0))])
    # running maximum of first_time within each (then, first) group: offset the groups so one accumulate serves
    span = float(np.max(np.abs(ftime))) * 2 + 1.0
    running = np.maximum.accumulate(ftime + group * span) - group * span
    previous = np.concatenate([[-np.inf], running[:-1]])
    previous[np.concatenate([[True], group[1:] != group[:-1]])] = -np.inf
    keep = ftime > previous + TIME_EPS
    out = np.column_stack([first, ftime, then, ttime])[keep]
    return out[np.lexsort((out[:, 1], out[:, 0], out[:, 3], out[:, 2]))]


class _Schedule:
    """One robot's planned progress: arc length [m] at plan time, its planned speed, and where its stays are."""

    def __init__(self, plan: RobotPlan):
        self.times = [float(t) for t in plan.times]
        self.arcs = arc_lengths(plan.path)
        # The pieces of positive duration: start times, end times and planned speeds [m/s].
        keep = [k for k in range(len(self.times) - 1) if self.times[k + 1] > self.times[k] + TIME_EPS]
        self._t0 = [self.times[k] for k in keep]
        self._t1 = [self.times[k + 1] for k in keep]
        self._speed = [(self.arcs[k + 1] - self.arcs[k]) / (self.times[k + 1] - self.times[k]) for k in keep]
        # When the plan comes to rest: the start of every stay, and the arrival (it rests there for ever after).
        rests = [t0 for t0, v in zip(self._t0, self._speed, strict=True) if v < 1e-12]
        self._rests = sorted(set(rests + [self.times[-1]]))

    def arc(self, t: float) -> float:
        """Planned arc length [m] at plan time t [s]."""
        return progress_at(self.times, self.arcs, t)

    def stays_at(self, t: float) -> bool:
        """Whether the plan stands still just before plan time t (inside or at the end of a stay)."""
        return t > self.times[0] + TIME_EPS and abs(self.arc(t) - self.arc(t - 1e-6)) < 1e-12

    def time_at(self, s: float) -> float:
        """The first plan time [s] at which the plan has come s [m] along its path (the arrival, for a stay's
        place; the plan's last time beyond its end).

        >>> s = _Schedule(RobotPlan("a", ((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (3.0, 0.0)), (0.0, 1.0, 2.0, 3.0), 3.0))
        >>> s.time_at(0.5), s.time_at(1.0), s.time_at(2.0), s.time_at(9.0)
        (0.5, 1.0, 2.5, 3.0)
        """
        k = bisect.bisect_left(self.arcs, s)
        if k == 0:
            return self.times[0]
        if k == len(self.arcs):
            return self.times[-1]
        s0, s1 = self.arcs[k - 1], self.arcs[k]
        return self.times[k - 1] + (self.times[k] - self.times[k - 1]) * (s - s0) / (s1 - s0)

    def speed(self, t: float) -> float:
        """Planned speed [m/s] just after plan time t [s] (0 before the start, in a stay and after the end).

        >>> s = _Schedule(RobotPlan("a", ((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (3.0, 0.0)), (0.0, 1.0, 2.0, 3.0), 3.0))
        >>> s.speed(0.5), s.speed(1.0), s.speed(2.0), s.speed(3.0)
        (1.0, 0.0, 2.0, 0.0)
        """
        k = bisect.bisect_right(self._t0, t) - 1
        return self._speed[k] if k >= 0 and t < self._t1[k] - TIME_EPS else 0.0

    def at_rest(self, t: float) -> bool:
        """Whether the plan is at rest at plan time t [s]: in a stay, at either end of one, at the start or the
        goal (a restart from there is the plan's own, its acceleration in the plan's times).

        >>> s = _Schedule(RobotPlan("a", ((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (3.0, 0.0)), (0.0, 1.0, 2.0, 3.0), 3.0))
        >>> [s.at_rest(t) for t in (0.0, 0.5, 1.0, 2.0, 2.5, 3.0)]
        [True, False, True, True, False, True]
        """
        return self.speed(t) == 0.0 or self.stays_at(t) or t <= self.times[0] + TIME_EPS

    def rests_between(self, t0: float, t1: float) -> bool:
        """Whether the plan comes to rest at some plan time in [t0, t1] [s]."""
        k = bisect.bisect_left(self._rests, t0 - TIME_EPS)
        return k < len(self._rests) and self._rests[k] <= t1 + TIME_EPS


class ExecutionGate:
    """Per-robot schedule clocks and hold points from a dependency graph (``open`` mode: no holds).

    max_acceleration [m/s^2] and min_speed [m/s] are the robot's: with them, a robot's clock runs as an ideal
    robot of those limits would follow the plan when holds stop it (it brakes to a hold point mid-drive and
    gets back up to the plan's speed after the release), so the delay a robot inherits includes the stop and
    the start a hold costs; without (math.inf), the clock stands still at hold points only.
    """

    def __init__(self, plans: Sequence[RobotPlan], graph: DependencyGraph | None, *,
                 max_acceleration: float = math.inf, min_speed: float = 0.0):
        if not max_acceleration > 0 or min_speed < 0:
            raise ValueError(f"max_acceleration {max_acceleration} must be > 0 and min_speed {min_speed} >= 0")
        self.schedules = [_Schedule(p) for p in plans]
        self.max_acceleration = float(max_acceleration)
        self.min_speed = float(min_speed)
        self.clock = [0.0] * len(plans)
        """Each robot's schedule clock [s] (plan time): simulated time minus the delay it inherited."""
        self.held_s = [0.0] * len(plans)
        """Seconds [s] each robot's clock stood still at a hold point, waiting for a predecessor
        (dependency_wait_s; the inherited delay, ``delay_at``, adds the braking and restarting around it)."""
        self.progress = [0.0] * len(plans)
        self._pending = [graph.incoming(i) if graph is not None else [] for i in range(len(plans))]
        self._next = [0] * len(plans)
        self.holding = [False] * len(plans)
        """Whether each robot's clock is held now."""
        self.time = 0.0
        """Simulated time [s] the clocks have been advanced to."""
        self._history: list[list[tuple[float, float]]] = [[(0.0, 0.0)] for _ in plans]
        self._speed = [math.inf] * len(plans)
        """The ideal robot's speed [m/s] along the path after a hold; inf: on the plan (its clock at rate 1)."""

    def reached(self, robot: int, plan_time: float) -> bool:
        """Whether robot has physically reached its plan point at plan_time (and waited there long enough)."""
        sched = self.schedules[robot]
        if self.progress[robot] + PROGRESS_TOLERANCE < sched.arc(plan_time):
            return False
        return not sched.stays_at(plan_time) or self.clock[robot] + TIME_EPS >= plan_time

    def hold_time(self, robot: int) -> float:
        """The first plan time of robot whose predecessors are not all done (inf: none)."""
        pending, k = self._pending[robot], self._next[robot]
        while k < len(pending) and self.reached(pending[k].first, pending[k].first_time):
            k += 1
        self._next[robot] = k
        return pending[k].then_time if k < len(pending) else math.inf

    def advance(self, dt: float, progress: Sequence[float]) -> list[float | None]:
        """Move every clock on by dt [s] as far as its dependencies allow, given each robot's measured progress
        along its path [m]; returns each robot's hold point as arc length [m] (None: free to go)."""
        for i, s in enumerate(progress):
            self.progress[i] = max(self.progress[i], float(s))
        limits = [self.hold_time(i) for i in range(len(self.clock))]
        holds: list[float | None] = []
        self.time += dt
        for i, limit in enumerate(limits):
            old = self.clock[i]
            held = 0.0  # the part of dt the clock stood at the hold point
            if self._runs_on(i, limit):
                new = old + dt
            else:
                rate = self._rate(i, old, limit, dt)
                # never behind where the robot is: the ideal robot sets the pace, not a bound on a robot that did
                # better (its speed is left as it was: a robot's centimetre past a hold point is no speed to
                # restart with)
                new = max(old, min(old + dt, limit, max(old + rate * dt, self.schedules[i].time_at(self.progress[i]))))
                if new >= limit and not self.schedules[i].at_rest(limit):
                    self._speed[i] = 0.0  # stopped at a hold point mid-drive: the ideal robot starts again from rest
                if new >= limit:
                    held = dt - (new - old) / rate if rate > 0 else dt
            lost = dt - (new - old)
            if lost > TIME_EPS:
                before = self.time - dt - old
                if self._history[i][-1][0] < self.time - dt - TIME_EPS:
                    self._history[i].append((self.time - dt, before))  # the delay starts growing here
                self._history[i].append((self.time, before + lost))
            held = max(held, 0.0)
            self.held_s[i] += held
            self.clock[i] = new
            self.holding[i] = held > TIME_EPS
            holds.append(None if math.isinf(limit) else self.schedules[i].arc(limit))
        return holds

    def _runs_on(self, i: int, limit: float) -> bool:
        """Whether robot i's clock simply runs on by dt: no hold point ahead (limit inf) and on the plan. Then
        _rate is 1 and leaves the ideal robot's speed at inf, and the clock :meth:`advance` would compute is
        old + dt (min(old + dt, inf, max(old + dt, anything)), never below old), so the schedule look-ups are
        skipped."""
        return limit == math.inf and (math.isinf(self.max_acceleration) or self._speed[i] == math.inf)

    def _rate(self, i: int, clock: float, limit: float, dt: float) -> float:
        """How fast [s/s] robot i's clock may run over the next dt [s]: 1 on the plan; below 1 while the ideal
        robot (max_acceleration, min_speed) brakes to a hold point the plan drives through, or gets back up to
        the plan's speed after one, so the clock says where such a robot is."""
        a = self.max_acceleration
        sched = self.schedules[i]
        if math.isinf(a) or sched.at_rest(clock):
            self._speed[i] = math.inf  # the plan stands here: its own restart is in its times
            return 1.0
        planned = sched.speed(clock)
        u = self._speed[i]
        if not math.isinf(u):
            u = u + a * dt
            if u >= planned:
                u = math.inf  # back up to the plan's speed
        if not math.isinf(limit) and not sched.rests_between(clock, limit):
            brake = max(math.sqrt(2.0 * a * max(sched.arc(limit) - sched.arc(clock), 0.0)), self.min_speed)
            if brake < min(u, planned):
                u = brake
        self._speed[i] = u
        return min(1.0, u / planned)

    def delay_at(self, robot: int, t: float) -> float:
        """The delay [s] robot had inherited by simulated time t (its clock then read t minus this).

        >>> from planner.plan import RobotPlan
        >>> gate = ExecutionGate([RobotPlan("a", ((0.0, 0.0), (1.0, 0.0)), (0.0, 1.0), 1.0)], None)
        >>> gate._history[0] += [(2.0, 0.0), (3.0, 1.0)]
        >>> gate.delay_at(0, 1.0), gate.delay_at(0, 2.5), gate.delay_at(0, 9.0)
        (0.0, 0.5, 1.0)
        """
        times, held = zip(*self._history[robot], strict=True)
        return float(np.interp(t, times, held))

    def clock_at(self, robot: int, t: float | None) -> float | None:
        """What robot's schedule clock read [s] at simulated time t [s] (None stays None).

        >>> from planner.plan import RobotPlan
        >>> gate = ExecutionGate([RobotPlan("a", ((0.0, 0.0), (1.0, 0.0)), (0.0, 1.0), 1.0)], None)
        >>> gate._history[0] += [(2.0, 0.0), (3.0, 1.0)]
        >>> gate.clock_at(0, 2.5), gate.clock_at(0, 9.0), gate.clock_at(0, None)
        (2.0, 8.0, None)
        """
        return None if t is None else float(t) - self.delay_at(robot, t)

    def deviation(self, robot: int, groups: list[list[int]], arrive: Sequence[float | None],
                  depart: Sequence[float | None]) -> float | None:
        """Largest |actual - planned| [s] over robot's plan vertices on its schedule clock, from the arrival
        tracker's places (groups of vertex indices) and when it arrived at and left each [s] (None: did not):
        those read on the clock, then a stay's middle copies placed among them as sim.arrivals.vertex_times
        does (a middle copy's planned time clipped into the stay as the clock saw it, not as simulated time did).
        None if no vertex was reached."""
        times = self.schedules[robot].times
        on_clock = vertex_times(times, groups, [self.clock_at(robot, a) for a in arrive],
                                [self.clock_at(robot, d) for d in depart])
        devs = [abs(c - p) for c, p in zip(on_clock, times, strict=True) if c is not None]
        return max(devs) if devs else None
