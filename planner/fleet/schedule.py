"""Timing: a path becomes a piecewise-linear schedule from the robot's speed, acceleration and turn-rate limits.

A differential-drive robot drives straight between stop vertices with a trapezoidal (or, when short, triangular)
speed profile from rest to rest, and turns in place at a vertex where its heading changes. A vertex where the
heading does not change (within ``turn_tolerance``) and no wait is asked is driven through without stopping.

The schedule is the contract with the simulator: the robot is at ``points[k]`` at ``times[k]`` and moves
linearly in between. To keep that linear reading close to the true trapezoidal motion, each acceleration and
deceleration ramp is cut into ``ramp_pieces`` equal-time pieces (collinear breakpoints on the segment); the
chord of a ramp piece of duration h is off the true position by at most ``a h^2 / 8`` [m]. A stay (turning in
place, or a wait asked by the fleet scheduler) is the vertex repeated with a later time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from planner.errors import WorldError
from planner.geometry import Point2, wrap_angle
from planner.validation import check_number
from planner.world import RobotModel, World

PRIORITY_RULES = ("longest_first", "shortest_first", "world_order")


@dataclass(frozen=True)
class ScheduleSettings:
    """Settings of the fleet scheduler: the world file's optional "schedule" section; defaults here only."""

    margin: float = 0.1
    """Extra gap [m] two bodies must keep: centres stay at least 2 x radius + margin apart."""
    ramp_pieces: int = 2
    """Equal-time linear pieces per acceleration or deceleration ramp (0: vertices only, no breakpoints)."""
    turn_in_place: bool = True
    """Add the time to turn in place at vertices where the heading changes (and from start_heading)."""
    turn_tolerance: float = 0.01
    """Heading change [rad] below which a vertex is driven through without stopping."""
    vertex_window: float | None = None
    """Paper's vertex rule [s]: arrivals at a shared vertex closer than this conflict; None: (2 r + margin) /
    max_speed."""
    priority: str = "shortest_first"
    """Priority rule: shortest_first (shortest lone travel time plans first: short trips park early and the long
    ones route around them), longest_first, world_order; ties by world order."""
    max_wait: float = 120.0
    """Total waiting [s] one robot may accumulate by delays before its path is corrected instead."""
    max_orders: int = 6
    """Priority orders tried (the rule's order, then each stuck robot moved to the front) before giving up."""
    max_search_nodes: int = 500
    """Node budget of the priority-based search (planner.fleet.pbs) that separates a fleet no order of the
    prioritised pass does (0: off, the pass's UnresolvableConflictError stands). A count, not a clock."""
    search_restarts: int = 4
    """Times the priority-based search starts again after it fails, each time on an order with the two robots it
    failed on moved to the front (after those of the failures before; it stops sooner when a failure names only
    robots already there), each attempt with the whole max_search_nodes budget (0: the first failure stands)."""
    corrections: bool = True
    """Allow path correction (safe-interval search on the roadmap) where waiting cannot separate two robots."""
    wait_tolerance: float = 0.001
    """Precision [s] of the shortest wait found by bisection."""
    improve_iterations: int = 16
    """Local-search budget (large neighbourhood search, MAPF-LNS style) after the prioritised pass: groups of
    robots re-planned in another order, each change kept only when the sum of travel times drops. An
    iteration count, not a wall-clock budget, so the same input gives the same plan (0: off)."""
    polish_sweeps: int = 1
    """Sweeps of single-robot re-plans after the local search (planner.fleet.improve): each delayed robot, most
    delayed first, planned again alone against every other robot and kept when it arrives earlier; a sweep that
    improves no robot ends them (0: off)."""
    search_weight: float = 1.05
    """Weight w on the safe-interval search's heuristic (weighted A*): each robot's searched arrival is at most w
    times the earliest one around the committed robots (1: the earliest). A larger w expands far fewer states
    where a robot must wait long. The lower bounds are always searched with w = 1."""

    def __post_init__(self) -> None:
        check_number(self.margin, where="margin", minimum=0.0)
        check_number(self.ramp_pieces, where="ramp_pieces", minimum=0, maximum=16, integer=True)
        for name in ("turn_in_place", "corrections"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: must be true or false, got {getattr(self, name)!r}")
        check_number(self.turn_tolerance, where="turn_tolerance", minimum=0.0, maximum=math.pi)
        check_number(self.vertex_window, where="vertex_window", minimum=0.0, allow_none=True)
        if self.priority not in PRIORITY_RULES:
            raise ValueError(f"priority: must be one of {', '.join(PRIORITY_RULES)}, got {self.priority!r}")
        check_number(self.max_wait, where="max_wait", minimum=0.0)
        check_number(self.max_orders, where="max_orders", minimum=1, integer=True)
        check_number(self.max_search_nodes, where="max_search_nodes", minimum=0, maximum=100000, integer=True)
        check_number(self.search_restarts, where="search_restarts", minimum=0, maximum=100, integer=True)
        check_number(self.wait_tolerance, where="wait_tolerance", minimum=1e-6, maximum=1.0)
        check_number(self.improve_iterations, where="improve_iterations", minimum=0, maximum=10000, integer=True)
        check_number(self.polish_sweeps, where="polish_sweeps", minimum=0, maximum=100, integer=True)
        check_number(self.search_weight, where="search_weight", minimum=1.0, maximum=10.0)

    def allowed_distance(self, radius: float) -> float:
        """Smallest allowed distance [m] between two robot centres."""
        return 2.0 * radius + self.margin

    def window(self, model: RobotModel) -> float:
        """The vertex-rule window [s] (see vertex_window)."""
        if self.vertex_window is not None:
            return float(self.vertex_window)
        return self.allowed_distance(model.radius) / model.max_speed


def schedule_settings(world: World) -> ScheduleSettings:
    """Validate the world's raw "schedule" section; raises WorldError naming schedule.<field>.

    >>> from planner.world import world_from_dict
    >>> w = world_from_dict({"bounds": [0, 0, 4, 4], "obstacles": [],
    ...                      "robots": [{"id": "a", "start": [1, 1], "goal": [3, 3]}], "schedule": {"margin": -1}})
    >>> schedule_settings(w)
    Traceback (most recent call last):
    ...
    planner.errors.WorldError: <memory>: schedule.margin: must be >= 0, got -1
    """
    raw = dict(world.schedule)
    names = [f.name for f in fields(ScheduleSettings)]
    for key in raw:
        if key not in names:
            raise WorldError(world.source, f"schedule.{key}", f"unknown field (allowed: {', '.join(names)})")
    try:
        return ScheduleSettings(**raw)
    except ValueError as exc:
        name, _, problem = str(exc).partition(": ")
        raise WorldError(world.source, f"schedule.{name}", problem) from None


# ----------------------------------------------------------------------------------------------------------------
# Profiles (pure math)


def profile_duration(distance: float, top: float, accel: float) -> float:
    """Time [s] to cover distance from rest to rest with speed limit top and acceleration limit accel.

    Works for metres (m/s, m/s^2) and for radians of an in-place turn alike.

    >>> profile_duration(10.0, 1.0, 1.0)   # 1 s up, 9 s cruise, 1 s down
    11.0
    >>> profile_duration(0.25, 1.0, 1.0)   # triangular: 0.5 s up, 0.5 s down
    1.0
    >>> profile_duration(0.0, 1.0, 1.0)
    0.0
    """
    if distance <= 0:
        return 0.0
    if distance >= top * top / accel:
        return distance / top + top / accel
    return 2.0 * math.sqrt(distance / accel)


def profile_time_at(s: float, distance: float, top: float, accel: float) -> float:
    """When [s] the rest-to-rest profile over distance has covered s (0 <= s <= distance).

    >>> [profile_time_at(s, 10.0, 1.0, 1.0) for s in (0.5, 5.0, 10.0)]
    [1.0, 5.5, 11.0]
    """
    total = profile_duration(distance, top, accel)
    ramp_time = min(top / accel, math.sqrt(distance / accel))
    ramp = 0.5 * accel * ramp_time * ramp_time
    peak = accel * ramp_time
    s = min(max(s, 0.0), distance)
    if s <= ramp:
        return math.sqrt(2.0 * s / accel)
    if s >= distance - ramp:
        return total - math.sqrt(max(0.0, 2.0 * (distance - s) / accel))
    return ramp_time + (s - ramp) / peak


def ramp_breakpoints(distance: float, top: float, accel: float, pieces: int) -> list[tuple[float, float]]:
    """Interior (s [m], t [s]) breakpoints cutting each ramp of the profile into equal-time pieces.

    >>> ramp_breakpoints(10.0, 1.0, 1.0, 2)
    [(0.125, 0.5), (0.5, 1.0), (9.5, 10.0), (9.875, 10.5)]
    >>> ramp_breakpoints(0.25, 1.0, 1.0, 1)   # triangular: one point, at the peak
    [(0.125, 0.5)]
    """
    if distance <= 0 or pieces <= 0:
        return []
    total = profile_duration(distance, top, accel)
    ramp_time = min(top / accel, math.sqrt(distance / accel))
    out: list[tuple[float, float]] = []
    for k in range(1, pieces + 1):
        t = ramp_time * k / pieces
        out.append((0.5 * accel * t * t, t))
    for k in range(pieces - 1, 0, -1) if total - ramp_time <= ramp_time + 1e-12 else range(pieces, 0, -1):
        t = ramp_time * k / pieces
        out.append((distance - 0.5 * accel * t * t, total - t))
    return [(float(s), float(t)) for s, t in out if 0.0 < s < distance]


def linearisation_error(distance: float, top: float, accel: float, pieces: int) -> float:
    """Largest gap [m] between the true profile and its piecewise-linear reading with ramp_pieces pieces.

    >>> linearisation_error(10.0, 1.0, 1.0, 2)   # a h^2 / 8 with h = 0.5 s
    0.03125
    """
    if distance <= 0:
        return 0.0
    ramp_time = min(top / accel, math.sqrt(distance / accel))
    if pieces <= 0:
        # one chord over the whole run at the mean speed u: the gap u t - a t^2 / 2 peaks at t = u / a
        mean = distance / profile_duration(distance, top, accel)
        return float(mean * mean / (2.0 * accel))
    h = ramp_time / pieces
    return float(accel * h * h / 8.0)


def turn_duration(angle: float, model: RobotModel) -> float:
    """Time [s] to turn in place by |angle| [rad] from rest to rest under the yaw-rate and yaw-acceleration limits."""
    return profile_duration(abs(angle), model.max_angular_speed, model.max_angular_acceleration)


# ----------------------------------------------------------------------------------------------------------------
# Schedules


@dataclass(frozen=True)
class Schedule:
    """A timed path: at points[k] at times[k] [s], linear in between; vertex_of[k] is the path vertex or -1."""

    points: tuple[Point2, ...]
    times: tuple[float, ...]
    vertex_of: tuple[int, ...]
    """For each point, the index of the planner waypoint it sits at, or -1 for a ramp breakpoint."""
    waits: tuple[float, ...]
    """Wait [s] asked at each waypoint (beyond turning)."""
    turning: float
    """Total time [s] spent turning in place."""
    error: float
    """Largest gap [m] between the linear reading and the true trapezoidal motion."""

    @property
    def duration(self) -> float:
        """Arrival time at the goal [s]."""
        return self.times[-1]

    @property
    def waiting(self) -> float:
        """Total wait [s] beyond turning."""
        return float(sum(self.waits))


def headings(path: Sequence[Point2]) -> list[float | None]:
    """Direction [rad] of each segment, None for a zero-length one."""
    out: list[float | None] = []
    for (x0, y0), (x1, y1) in zip(path, path[1:]):
        out.append(None if (x0, y0) == (x1, y1) else math.atan2(y1 - y0, x1 - x0))
    return out


def turn_angles(path: Sequence[Point2], start_heading: float | None = None) -> list[float]:
    """Heading change [rad, >= 0] at each vertex: at 0 from start_heading, at the goal 0."""
    heads = headings(path)
    out = [0.0] * len(path)
    current = start_heading
    for k, h in enumerate(heads):
        if h is None:
            continue
        if current is not None:
            out[k] = abs(wrap_angle(h - current))
        current = h
    return out


def timed_path(
    path: Sequence[Point2],
    model: RobotModel,
    settings: ScheduleSettings,
    *,
    waits: Sequence[float] | None = None,
    stops: Sequence[bool] | None = None,
    start_heading: float | None = None,
    start_time: float = 0.0,
) -> Schedule:
    """The schedule of one robot driving path: rest-to-rest runs between stop vertices, turns and waits in place.

    A vertex is a stop when it is the start or goal, a wait is asked there (waits[k] > 0), stops[k] is set,
    or the heading turns there by more than settings.turn_tolerance.

    >>> s = timed_path([(0.0, 0.0), (10.0, 0.0)], RobotModel(), ScheduleSettings(ramp_pieces=0))
    >>> s.points, s.times
    (((0.0, 0.0), (10.0, 0.0)), (0.0, 11.0))
    >>> s = timed_path([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)], RobotModel(), ScheduleSettings(ramp_pieces=0),
    ...                waits=[0.5, 0, 0])
    >>> [round(t, 4) for t in s.times]     # wait 0.5 s, drive 2 s, turn pi/2 in 1.2854 s, drive 2 s
    [0.0, 0.5, 2.5, 3.7854, 5.7854]
    """
    pts = [(float(x), float(y)) for x, y in path]
    n = len(pts)
    if n == 0:
        raise ValueError("timed_path: empty path")
    w = [0.0] * n if waits is None else [float(x) for x in waits]
    if len(w) != n or any(x < 0 or not math.isfinite(x) for x in w):
        raise ValueError("timed_path: waits must be finite, >= 0, one per vertex")
    forced = [False] * n if stops is None else [bool(x) for x in stops]
    angles = turn_angles(pts, start_heading) if settings.turn_in_place else [0.0] * n
    is_stop = [k == 0 or k == n - 1 or forced[k] or w[k] > 0 or angles[k] > settings.turn_tolerance for k in range(n)]
    turn = [turn_duration(a, model) if is_stop[k] and settings.turn_in_place else 0.0 for k, a in enumerate(angles)]

    points: list[Point2] = [pts[0]]
    times: list[float] = [float(start_time)]
    vertex_of: list[int] = [0]
    error = 0.0

    def stay(k: int) -> None:
        dwell = w[k] + turn[k]
        if dwell > 0:
            points.append(pts[k]), times.append(times[-1] + dwell), vertex_of.append(k)

    stay(0)
    k = 0
    while k < n - 1:
        m = k + 1
        while not is_stop[m]:
            m += 1
        seg = [math.dist(pts[i], pts[i + 1]) for i in range(k, m)]
        run = float(sum(seg))
        t0 = times[-1]
        # breakpoints of the run: pass-through vertices and ramp pieces, ordered by distance along it
        marks: list[tuple[float, float, int]] = []
        s_acc = 0.0
        for i in range(k + 1, m):
            s_acc += seg[i - k - 1]
            marks.append((s_acc, profile_time_at(s_acc, run, model.max_speed, model.max_acceleration), i))
        ramp = ramp_breakpoints(run, model.max_speed, model.max_acceleration, settings.ramp_pieces)
        marks += [(s, t, -1) for s, t in ramp]
        marks.sort(key=lambda x: (x[1], x[0]))
        for s, t, vid in marks:
            points.append(_along(pts, k, m, seg, s)), times.append(t0 + t), vertex_of.append(vid)
        arrival = t0 + profile_duration(run, model.max_speed, model.max_acceleration)
        points.append(pts[m]), times.append(arrival), vertex_of.append(m)
        error = max(error, linearisation_error(run, model.max_speed, model.max_acceleration, settings.ramp_pieces))
        if m < n - 1:
            stay(m)
        k = m
    return Schedule(points=tuple(points), times=tuple(times), vertex_of=tuple(vertex_of), waits=tuple(w),
                    turning=float(sum(turn)), error=float(error))


def _along(pts: list[Point2], k: int, m: int, seg: list[float], s: float) -> Point2:
    """The point at distance s [m] along the polyline pts[k..m]."""
    for i in range(k, m):
        length = seg[i - k]
        if s <= length or i == m - 1:
            f = 0.0 if length <= 0 else min(max(s / length, 0.0), 1.0)
            a, b = np.asarray(pts[i]), np.asarray(pts[i + 1])
            p = a + f * (b - a)
            return (float(p[0]), float(p[1]))
        s -= length
    return pts[m]


def move_duration(a: Point2, b: Point2, model: RobotModel) -> float:
    """Rest-to-rest driving time [s] of the straight segment a -> b."""
    return profile_duration(math.dist(a, b), model.max_speed, model.max_acceleration)
