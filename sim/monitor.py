"""Run checks, every physics step: contacts, clearance, and actual vs planned arrival at every path vertex.

The monitor measures independently of the controller (it never asks the controller where it thinks it is).

* **Contacts**: every contact point PyBullet reports with a signed distance <= ``contact_distance`` and a
  normal force >= ``contact_force`` between a
  robot and an obstacle, a wall or another robot (the ground, touched only by wheels and casters, is
  excluded). A contact *event* is a pair of bodies starting to touch; events are counted and the first
  ``max_contact_events`` kept in full. Bodies that touch in the world's initial state (a start exactly on an
  obstacle's boundary, which worlds allow) are exempt until they have once been ``contact_check_margin``
  apart; from then on any touch counts.
* **Clearance**: the robot chassis is a cylinder of the footprint radius, so the gap between a robot and
  the obstacles is the distance from its centre to the nearest obstacle or wall minus the radius (shapely,
  vectorised over the fleet), and between two robots the centre distance minus two radii. The exact
  obstacle distance is recomputed only for robots whose lower bound (last exact gap minus the distance
  travelled since) could set a new minimum, so the minimum is exact at every step at a fraction of the cost.
* Contacts are read from PyBullet on every step where some gap is within ``contact_check_margin``; on the
  other steps no contact is geometrically possible (the bodies are farther apart than any tilt can close).
* **Arrivals**: a vertex is visited when the robot's centre comes within ``vertex_tolerance`` of it, or
  crosses the perpendicular through it while within one footprint radius. A vertex driven through is
  passed at the closest approach; where the plan stops (start, turns in place, waits, goal: a vertex
  repeated with later times) the robot arrives when it comes to rest there and leaves when it starts off
  again, and the first and last copies' planned times are compared with those.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p
import shapely

from sim.config import PhysicsConfig

SAME_PLACE = 1e-9
#: Path vertices closer than this [m] are measured as one place (twice the controller's 1 cm stop precision).
MERGE_DISTANCE = 0.02
#: Below this speed [m/s] a robot counts as at rest (arrived, or not yet left).
REST_SPEED = 0.02


@dataclass(frozen=True)
class ContactEvent:
    """Two bodies starting to touch."""

    time_s: float
    kind: str
    """"robot_obstacle" or "robot_robot"."""
    a: str
    """Robot id."""
    b: str
    """Other robot id, obstacle id, or wall name."""
    position: tuple[float, float, float]
    """Contact point on a [m]."""
    depth_m: float
    """Penetration depth [m] (0 when just touching)."""
    force_n: float
    """Normal force [N] at the contact point."""

    def to_dict(self) -> dict:
        return {"time_s": round(self.time_s, 4), "kind": self.kind, "a": self.a, "b": self.b,
                "position": [round(v, 4) for v in self.position], "depth_m": round(self.depth_m, 5),
                "force_n": round(self.force_n, 2)}


def vertex_groups(path: Sequence[Sequence[float]], merge: float = SAME_PLACE) -> list[list[int]]:
    """Indices of the path's vertices grouped by place: consecutive vertices within merge [m] of the group's first
    vertex are one place (a repeated vertex is a wait; a few millimetres apart cannot be told apart in physics).

    >>> vertex_groups([(0, 0), (1, 0), (1, 0), (2, 0)])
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


class ArrivalTracker:
    """One robot's visits to its path's places, from measured positions and speeds.

    A visit to a place starts when the centre comes within ``tolerance`` of it (or crosses the perpendicular
    through it within ``radius``) and ends when it leaves that disc or reaches the next place. A place
    where the plan stops (start, goal, waits and turns in place) is arrived at when the robot comes to rest
    there (speed below ``rest_speed``) and left when it last rested there; a place driven through is passed
    at the robot's closest approach. Both are what the plan's times mean, so nothing is biased by the disc.
    """

    def __init__(self, path: Sequence[Sequence[float]], times: Sequence[float], *, tolerance: float, radius: float,
                 rest_speed: float = REST_SPEED):
        self.times = [float(t) for t in times]
        self.groups = vertex_groups(path, MERGE_DISTANCE)
        self.places = np.asarray([path[g[0]] for g in self.groups], dtype=float)
        n = len(self.groups)
        self.stops = [g == 0 or g == n - 1 or len(members) > 1 for g, members in enumerate(self.groups)]
        self.tolerance = tolerance
        self.radius = radius
        self.rest_speed = rest_speed
        self.arrive: list[float | None] = [None] * n
        self.depart: list[float | None] = [None] * n
        self.visiting: int | None = 0
        self.next = 1
        self._best = (math.inf, 0.0)  # (distance, time) of the closest approach in the visit
        self._rest: list[float] = []  # first and last time at rest in the visit

    def update(self, t: float, x: float, y: float, speed: float) -> None:
        """Feed the measured position [m] and speed [m/s] at time t [s]."""
        here = math.inf
        if self.visiting is not None:
            px, py = self.places[self.visiting]
            here = math.hypot(x - px, y - py)
            if here > self.tolerance:
                self._close()
                here = math.inf
            else:
                self._observe(t, here, speed)
        if self.next < len(self.places):
            g = self.next
            px, py = self.places[g]
            dist = math.hypot(x - px, y - py)
            # Places closer than tolerance: hand over midway, or to a stop place where the robot comes to rest.
            resting_short = speed < self.rest_speed and self.stops[g] and (
                self.visiting is None or not self.stops[self.visiting])  # stopped short of a stop place
            # A stop place is handed over only once the robot has rested there and moves again (before that,
            # a next place lying back along a sharp turn must not steal the visit).
            passing = self.visiting is None or not self.stops[self.visiting] or (
                bool(self._rest) and speed >= self.rest_speed)
            handover = (dist < here and passing) or resting_short
            if dist <= self.tolerance and handover:
                self._close()
                self.visiting, self.next = g, g + 1
                self._observe(t, dist, speed)
            else:
                qx, qy = self.places[g - 1]
                if passing and dist <= self.radius and (x - px) * (px - qx) + (y - py) * (py - qy) >= 0.0:
                    self._close()  # passed it off to the side: the crossing is the closest approach
                    self.arrive[g] = self.depart[g] = t
                    self.next = g + 1

    def _observe(self, t: float, dist: float, speed: float) -> None:
        if dist < self._best[0]:
            self._best = (dist, t)
        if speed < self.rest_speed:
            if not self._rest:
                self._rest = [t, t]
            self._rest[1] = t

    def _close(self) -> None:
        """End the current visit and record its times."""
        g = self.visiting
        if g is None:
            return
        closest = self._best[1]
        if self.stops[g] and self._rest:
            self.arrive[g], self.depart[g] = self._rest
        else:
            self.arrive[g] = self.depart[g] = closest
        if g == len(self.places) - 1 and not self._rest:
            self.arrive[g] = None  # drove over the goal without stopping: not reached (yet)
        self.visiting = None
        self._best = (math.inf, 0.0)
        self._rest = []

    def finish(self) -> None:
        """Close a visit still open at the end of the run (the goal, or a robot stuck at a place)."""
        if self.visiting is not None:
            g = self.visiting
            self._close()
            if g < len(self.places) - 1:
                self.depart[g] = None  # never left

    @property
    def reached_goal(self) -> bool:
        """Came to rest within tolerance of the goal (the visit may still be open)."""
        return self.arrive[-1] is not None or (self.visiting == len(self.places) - 1 and bool(self._rest))

    def vertex_times(self) -> list[float | None]:
        return vertex_times(self.times, self.groups, self.arrive, self.depart)

    def max_deviation(self) -> float | None:
        """Largest |actual - planned| [s] over the vertices reached (None if none)."""
        devs = [abs(a - p) for a, p in zip(self.vertex_times(), self.times) if a is not None]
        return max(devs) if devs else None


class Monitor:
    """Contacts, clearance, arrivals and distance for a fleet, updated after every physics step."""

    def __init__(self, world, plans, robot_bodies: Sequence[int], scene, config: PhysicsConfig):
        self.config = config
        self.client = scene.client
        self.ids = [plan.id for plan in plans]
        self.body_to_robot = {body: plan.id for body, plan in zip(robot_bodies, plans)}
        self.body_index = {body: i for i, body in enumerate(robot_bodies)}
        # Contacts the world starts with (a start exactly on an obstacle's boundary or next to another robot,
        # which worlds allow) are not counted until those bodies have been apart by contact_check_margin.
        self._exempt_obstacle: np.ndarray | None = None
        self._exempt_pairs: set[tuple[int, int]] = set()
        self.scene = scene
        self.ground = scene.ground
        self.radius = world.robot.radius
        self.bounds = world.bounds
        polygons = world.obstacle_polygons()
        self.obstacles = shapely.union_all(polygons) if polygons else None
        if self.obstacles is not None:
            shapely.prepare(self.obstacles)
        n = len(plans)
        self.trackers = [ArrivalTracker(plan.path, plan.times, tolerance=config.vertex_tolerance, radius=self.radius)
                         for plan in plans]
        self.min_obstacle_gap = np.full(n, np.inf)
        self.min_robot_gap = np.full(n, np.inf)
        self.distance = np.zeros(n)
        self.last: np.ndarray | None = None
        self.counts = {"robot_obstacle": 0, "robot_robot": 0}
        self.events: list[ContactEvent] = []
        self.touching: set[tuple[int, int]] = set()
        self.contact_reads = 0
        """Physics steps on which PyBullet's contact list was read (the others could not have a contact)."""
        # Exact obstacle gap at the last evaluation and distance travelled since: gap - travelled bounds the
        # gap from below, so the exact distance is recomputed only where the bound could set a new minimum.
        self._obstacle_gap = np.full(n, -np.inf)
        self._since = np.zeros(n)
        # Arrival bookkeeping, vectorised over the fleet: the trackers run (in Python) only on events (entering
        # a place, leaving one); during a visit the closest approach and the rest times are kept here.
        self._visit_xy = np.zeros((n, 2))
        self._visit_mode = np.zeros(n, dtype=int)  # 0 no visit, 1 visiting, 2 parked at the goal
        self._visit_goal = np.zeros(n, dtype=bool)
        self._next_xy = np.zeros((n, 2))
        self._next_reach = np.full(n, -1.0)
        self._best_d = np.full(n, np.inf)
        self._best_t = np.zeros(n)
        self._rest0 = np.full(n, np.nan)
        self._rest1 = np.full(n, np.nan)
        self._arrived = np.zeros(n, dtype=bool)
        self._tolerance = config.vertex_tolerance
        for i in range(n):
            self._pull(i)

    def step(self, t: float, positions: np.ndarray) -> None:
        """Check the state after the physics step that ended at time t [s]; positions is (n, 2) [m]."""
        step = np.hypot(*(positions - self.last).T) if self.last is not None else np.zeros(len(positions))
        self.distance += step
        self.last = positions.copy()
        nearest = self._clearance(positions, step)
        margin = self.config.contact_check_margin
        if margin < 0 or nearest <= margin:
            self.contact_reads += 1
            self._contacts(t)
        elif self.touching:
            self.touching = set()
        speeds = step / self.config.dt
        dv = np.hypot(positions[:, 0] - self._visit_xy[:, 0], positions[:, 1] - self._visit_xy[:, 1])
        dn = np.hypot(positions[:, 0] - self._next_xy[:, 0], positions[:, 1] - self._next_xy[:, 1])
        mode = self._visit_mode
        event = ((mode > 0) & (dv > self._tolerance)) | (dn <= self._next_reach)
        observe = (mode == 1) & ~event
        better = observe & (dv < self._best_d)
        self._best_d[better] = dv[better]
        self._best_t[better] = t
        resting = observe & (speeds < REST_SPEED)
        if resting.any():
            first = resting & np.isnan(self._rest0)
            self._rest0[first] = t
            self._rest1[resting] = t
            parked = first & self._visit_goal
            if parked.any():  # came to rest at the goal: from now on only a push off it matters
                self._visit_mode[parked] = 2
        for i in np.flatnonzero(event):
            self._push(i)
            self.trackers[i].update(t, float(positions[i, 0]), float(positions[i, 1]), float(speeds[i]))
            self._pull(i)

    def _push(self, i: int) -> None:
        """Hand the vectorised visit state of robot i to its tracker."""
        tr = self.trackers[i]
        if tr.visiting is not None:
            tr._best = (float(self._best_d[i]), float(self._best_t[i]))
            tr._rest = [] if np.isnan(self._rest0[i]) else [float(self._rest0[i]), float(self._rest1[i])]

    def _pull(self, i: int) -> None:
        """Take robot i's tracker state back into the arrays (after it handled an event)."""
        tr = self.trackers[i]
        self._arrived[i] = tr.arrive[-1] is not None
        if tr.visiting is not None:
            self._visit_xy[i] = tr.places[tr.visiting]
            self._visit_goal[i] = tr.visiting == len(tr.places) - 1
            self._visit_mode[i] = 2 if self._visit_goal[i] and tr._rest else 1
            self._best_d[i], self._best_t[i] = tr._best
            self._rest0[i], self._rest1[i] = tr._rest if tr._rest else (np.nan, np.nan)
        else:
            self._visit_mode[i] = 0
            self._visit_goal[i] = False
        if tr.next < len(tr.places):
            self._next_xy[i] = tr.places[tr.next]
            at_stop = tr.visiting is not None and tr.stops[tr.visiting]  # no crossing handover from a stop place
            self._next_reach[i] = tr.tolerance if at_stop else max(tr.tolerance, tr.radius)
        else:
            self._next_reach[i] = -1.0

    def all_reached_goal(self) -> bool:
        """Every robot has come to rest at its goal (the visit may still be open)."""
        return bool(np.all(self._arrived | (self._visit_mode == 2)))

    def finish(self) -> None:
        """Close the open visits at the end of the run (the trackers then hold the final times)."""
        for i, tracker in enumerate(self.trackers):
            self._push(i)
            tracker.finish()

    def _contacts(self, t: float) -> None:
        now: set[tuple[int, int]] = set()
        robots, ground = self.body_to_robot, self.ground
        limit, force = self.config.contact_distance, self.config.contact_force
        for cp in p.getContactPoints(physicsClientId=self.client):
            a, b = cp[1], cp[2]
            if a == ground or b == ground or a == b or cp[8] > limit or cp[9] < force:
                continue
            if a not in robots:
                a, b = b, a
                pos = cp[6]
            else:
                pos = cp[5]
            if a not in robots:
                continue
            pair = (min(a, b), max(a, b))
            if pair in now:
                continue
            now.add(pair)
            if pair in self.touching:
                continue
            kind = "robot_robot" if b in robots else "robot_obstacle"
            ia = self.body_index[a]
            if kind == "robot_obstacle" and self._exempt_obstacle is not None and self._exempt_obstacle[ia]:
                continue
            if kind == "robot_robot" and tuple(sorted((ia, self.body_index[b]))) in self._exempt_pairs:
                continue
            self.counts[kind] += 1
            if len(self.events) < self.config.max_contact_events:
                other = robots[b] if b in robots else self.scene.name(b)
                self.events.append(ContactEvent(float(t), kind, robots[a], other,
                                                tuple(float(v) for v in pos), float(max(-cp[8], 0.0)),
                                                float(cp[9])))
        self.touching = now

    def _clearance(self, positions: np.ndarray, step: np.ndarray) -> float:
        """Update the minimum gaps; returns the smallest current gap bound over the fleet [m]."""
        xmin, ymin, xmax, ymax = self.bounds
        x, y = positions[:, 0], positions[:, 1]
        gap = np.minimum.reduce([x - xmin, xmax - x, y - ymin, ymax - y]) - self.radius
        if self.obstacles is not None:
            self._since += step
            bound = self._obstacle_gap - self._since
            need = np.flatnonzero((bound < self.min_obstacle_gap) | (bound <= self.config.contact_check_margin))
            if len(need):
                exact = shapely.distance(shapely.points(positions[need]), self.obstacles) - self.radius
                self._obstacle_gap[need] = exact
                self._since[need] = 0.0
                bound[need] = exact
            gap = np.minimum(gap, bound)
        np.minimum(self.min_obstacle_gap, gap, out=self.min_obstacle_gap)
        nearest = float(gap.min())
        margin = max(self.config.contact_check_margin, 0.0)
        first = self._exempt_obstacle is None
        if first:
            self._exempt_obstacle = gap <= margin
        elif self._exempt_obstacle.any():
            self._exempt_obstacle &= gap <= margin
        if len(positions) > 1:
            d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
            np.fill_diagonal(d, np.inf)
            robot_gap = d.min(axis=1) - 2 * self.radius
            np.minimum(self.min_robot_gap, robot_gap, out=self.min_robot_gap)
            nearest = min(nearest, float(robot_gap.min()))
            if first:
                close = np.argwhere(np.triu(d - 2 * self.radius <= margin, 1))
                self._exempt_pairs = {(int(i), int(j)) for i, j in close}
            elif self._exempt_pairs:
                self._exempt_pairs = {(i, j) for i, j in self._exempt_pairs if d[i, j] - 2 * self.radius <= margin}
        return nearest
