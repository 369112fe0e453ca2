"""Pure pursuit path tracking with schedule keeping for a differential-drive robot (pure math, no pybullet).

The controller follows one robot's timed path (``path[k]`` at ``times[k]``) and answers, at each control
step, the body velocities and wheel speeds to command:

* **Pure pursuit** (parameters named as in MATLAB's ``controllerPurePursuit``): steer along the arc through
  the look-ahead point ``lookahead_distance`` ahead on the path, ``omega = v * 2 sin(alpha) / L``.
* **Stop points**: sharp corners (turning more than ``corner_angle``), wait vertices and the goal. The
  look-ahead point never passes the next stop point, so corners are not cut; the speed is limited so the
  robot can brake to it from half a control period ahead (``v^2 <= 2 a (d - v dt / 2)``, dt the period a
  command holds for: with ``sqrt(2 a d)`` a robot of a 90-robot run reached its goal still at 0.17 m/s, overran
  it and backed onto it, at rest 0.45 s late; braking a whole period ahead made every stop later, the largest
  arrival deviation of the 50-robot benchmark fleet 0.74 s against 0.67 s); at a corner it turns on the spot.
* **Rotate in place** while the heading error to the look-ahead point exceeds ``rotate_in_place_angle``
  (with hysteresis: until it is below a third of it).
* **Regulation**: speed scaled down when the pursuit arc is tighter than ``min_turning_radius`` (the arc to
  a point ``lookahead_distance`` away on the look-ahead point's bearing, where that point has come nearer at a
  stop: the robot slows for its heading error, not for the point's nearness).
* **Schedule keeping**: the speed chases the plan's progress a short horizon ahead,
  ``v = (s_ref(t + h) - s) / h``: a late robot hurries (up to the speed limit), an early one slows down,
  the next vertex is never reached before its planned time (``v <= d / (t_k - t)``), and a robot waits at
  a wait vertex (the plan's turn-in-place stays are waits too) until its planned departure.
* Acceleration limits on v and omega, and both wheel speeds saturated by one factor to ``max_wheel_speed``.
* Station keeping: at the goal and while waiting, a slow push (at most ``min_speed``) along the heading
  holds the robot on its place; velocity-controlled wheels otherwise creep by a few mm/s under the solver.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from planner.geometry import wrap_angle
from sim.arrivals import vertex_groups
from sim.config import ControllerConfig
from sim.kinematics import Pose, arc_lengths, progress_at

#: Heading error [rad] a robot waiting at a vertex turns away before it leaves.
ALIGN_ANGLE = 0.02
#: A stop point (corner, wait, goal) counts as reached this close [m] (or when overshot within goal_tolerance).
STOP_PRECISION = 0.01
#: Gain [1/s] of station keeping at the goal and at wait vertices (velocity-controlled wheels creep slowly).
HOLD_GAIN = 2.0
#: Time slack [s] when comparing the clock with planned times.
TIME_EPS = 1e-9


@dataclass(frozen=True)
class DriveLimits:
    """The robot's limits the controller respects (taken from planner.world.RobotModel)."""

    max_speed: float
    """[m/s]"""
    max_acceleration: float
    """[m/s^2]"""
    max_angular_speed: float
    """[rad/s]"""
    max_angular_acceleration: float
    """[rad/s^2]"""
    wheel_radius: float
    """[m]"""
    track_width: float
    """[m]"""

    @classmethod
    def from_robot(cls, robot) -> DriveLimits:
        return cls(robot.max_speed, robot.max_acceleration, robot.max_angular_speed,
                   robot.max_angular_acceleration, robot.wheel_radius, robot.track_width)

    @property
    def max_wheel_speed(self) -> float:
        """[rad/s]"""
        return self.max_speed / self.wheel_radius


class Command(NamedTuple):
    """One control step's output (a NamedTuple: one is built per robot at every control step)."""

    v: float
    """Linear speed [m/s] after limits and wheel saturation."""
    omega: float
    """Yaw rate [rad/s] after limits and wheel saturation."""
    left: float
    """Left wheel speed [rad/s]."""
    right: float
    """Right wheel speed [rad/s]."""
    mode: str
    """"wait", "drive", "rotate", "held" (at the execution layer's hold point) or "done"."""


def turn_angle(a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> float:
    """How much [rad] the direction changes at b on the way a -> b -> c (0 straight on, pi a U-turn).

    >>> round(turn_angle((0, 0), (1, 0), (1, 1)), 6)
    1.570796
    >>> turn_angle((0, 0), (1, 0), (2, 0))
    0.0
    """
    h1 = math.atan2(b[1] - a[1], b[0] - a[0])
    h2 = math.atan2(c[1] - b[1], c[0] - b[0])
    return abs(wrap_angle(h2 - h1))


def pursuit_curvature(pose: Pose, target: Sequence[float]) -> tuple[float, float, float]:
    """Heading error alpha [rad], distance [m] and curvature [1/m] of the pursuit arc from pose to target.

    >>> alpha, dist, kappa = pursuit_curvature((0.0, 0.0, 0.0), (1.0, 1.0))
    >>> round(alpha, 6), round(dist, 6), round(kappa, 6)
    (0.785398, 1.414214, 1.0)
    """
    x, y, yaw = pose
    dx, dy = target[0] - x, target[1] - y
    c, s = math.cos(yaw), math.sin(yaw)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    dist = math.hypot(lx, ly)
    if dist < 1e-12:
        return (0.0, 0.0, 0.0)
    return (math.atan2(ly, lx), dist, 2.0 * ly / (dist * dist))


def regulated_speed(speed: float, curvature: float, min_turning_radius: float) -> float:
    """speed scaled by radius / min_turning_radius where the arc radius is below min_turning_radius.

    >>> regulated_speed(1.0, 4.0, 0.5), regulated_speed(1.0, 1.0, 0.5)
    (0.5, 1.0)
    """
    if abs(curvature) * min_turning_radius <= 1.0:
        return float(speed)
    return float(speed / (abs(curvature) * min_turning_radius))


def tracking_speed(target: float, progress: float, horizon: float) -> float:
    """Speed [m/s] that brings progress [m] to the plan's progress target [m] horizon [s] from now.

    Chasing where the plan will be (rather than matching its speed now) keeps a robot accelerating along
    the plan's trapezoid even though the plan is a piecewise-linear reading of it, and makes a late robot
    hurry in proportion to its lag (limited by the speed limit).

    >>> round(tracking_speed(1.3, 1.0, 0.3), 9), tracking_speed(1.0, 1.1, 0.3) < 0
    (1.0, True)
    """
    return float((target - progress) / horizon)


def braking_speed(distance: float, deceleration: float, step: float = 0.0) -> float:
    """The highest speed [m/s] from which the robot still stops within distance [m], for a speed held step [s]
    before braking starts: the v with v^2 = 2 a (d - v step) (step 0: the continuous sqrt(2 a d)). The controller
    brakes half a control period ahead (step = dt / 2, the middle of the period a command holds for).

    >>> braking_speed(0.5, 1.0), round(braking_speed(0.5, 1.0, 0.1), 6), braking_speed(0.0, 1.0, 0.1)
    (1.0, 0.904988, 0.0)
    """
    late = deceleration * step
    return float(math.sqrt(late * late + 2.0 * deceleration * max(distance, 0.0)) - late)


class PurePursuit:
    """State of one robot's controller along its timed path.

    :meth:`update` runs for every robot at the control rate, so it is written in plain float maths: the small
    functions above (pursuit_curvature, tracking_speed, braking_speed, regulated_speed, and sim.kinematics'
    rate_limit, body_to_wheels, saturate_wheels, wheels_to_body) are inlined there with the very same
    operations in the same order, so the commands are bit for bit theirs (tests/sim/test_pursuit_reference.py).
    """

    def __init__(self, path: Sequence[Sequence[float]], times: Sequence[float], *, limits: DriveLimits,
                 config: ControllerConfig | None = None):
        if len(path) != len(times) or not len(path):
            raise ValueError("path and times must be non-empty and of equal length")
        config = config if config is not None else ControllerConfig()
        self.limits = limits
        self.config = config
        self.speed = config.desired_linear_velocity or limits.max_speed
        self.speed = min(self.speed, limits.max_speed)
        """Speed limit [m/s] (the loop scales it during a 'slow' fault)."""
        self.max_omega = min(config.max_angular_velocity or limits.max_angular_speed, limits.max_angular_speed)
        # Schedule over the original vertices (waits are repeated vertices).
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        self._ref_s = np.asarray(arc_lengths(pts))
        self._ref_t = np.asarray(times, dtype=float)
        # Distinct places ("groups"), each with arrival and departure times.
        # Vertices within STOP_PRECISION of a place's first vertex are that place (a repeated vertex is a wait;
        # a hop of a few millimetres cannot be driven more precisely than the stop precision anyway).
        groups = vertex_groups(pts, STOP_PRECISION)
        keep = [members[0] for members in groups]
        last = [members[-1] for members in groups]
        # Plain floats from here on: this runs for every robot at the control rate.
        self.points = [(float(x), float(y)) for x, y in pts[keep]]
        self.points[-1] = (float(pts[-1][0]), float(pts[-1][1]))  # the goal itself, not a vertex millimetres off
        self.arc = [float(v) for v in self._ref_s[keep]]
        self.t_arrive = [float(v) for v in self._ref_t[keep]]
        self.t_depart = [float(v) for v in self._ref_t[last]]
        self._ref_s = [float(v) for v in self._ref_s]
        self._ref_t = [float(v) for v in self._ref_t]
        n = len(self.points)
        self.stop = [False] * n
        self.stop[-1] = True
        for g in range(1, n - 1):
            sharp = turn_angle(self.points[g - 1], self.points[g], self.points[g + 1]) > config.corner_angle
            self.stop[g] = sharp or self.t_depart[g] > self.t_arrive[g] + TIME_EPS
        # The first stop point at or after each place (the goal is one, so every place has one).
        self._stop_from = [0] * n
        nxt = n - 1
        for g in range(n - 1, -1, -1):
            if self.stop[g]:
                nxt = g
            self._stop_from[g] = nxt
        self.target = 1 if n > 1 else 0
        """Index of the next place not yet reached (the robot is on the segment target-1 -> target)."""
        self.v = 0.0
        self.omega = 0.0
        self.rotating = False
        self.done = False
        self.reached_at: list[float | None] = [float(self._ref_t[0])] + [None] * (n - 1)
        """When the controller considered each place reached [s] (diagnostic; the monitor measures independently)."""
        # The limits as plain floats, read at every update.
        self._max_acc = float(limits.max_acceleration)
        self._max_ang_acc = float(limits.max_angular_acceleration)
        self._wheel_radius = float(limits.wheel_radius)
        self._track = float(limits.track_width)
        self._max_wheel = limits.max_wheel_speed
        self._dt = None
        self._dv = self._domega = 0.0

    # -- schedule --------------------------------------------------------------------------------------

    def reference(self, t: float) -> float:
        """Planned progress along the path [m] at time t [s] (linear between the plan's vertices)."""
        return progress_at(self._ref_t, self._ref_s, t)

    def progress(self, xy: Sequence[float]) -> float:
        """Arc length [m] of the robot's projection on its current segment."""
        g = self.target
        if g == 0:
            return 0.0
        (ax, ay), (bx, by) = self.points[g - 1], self.points[g]
        length = self.arc[g] - self.arc[g - 1]
        u = ((xy[0] - ax) * (bx - ax) + (xy[1] - ay) * (by - ay)) / length if length > 0 else 0.0
        return self.arc[g - 1] + min(max(u, 0.0), length)

    def _point_at(self, s: float) -> tuple[float, float]:
        arc = self.arc
        g = bisect.bisect_left(arc, s)
        g = min(max(g, 1), len(arc) - 1)
        (ax, ay), (bx, by) = self.points[g - 1], self.points[g]
        length = arc[g] - arc[g - 1]
        f = 0.0 if length <= 0 else min(max((s - arc[g - 1]) / length, 0.0), 1.0)
        return (ax + f * (bx - ax), ay + f * (by - ay))

    def _next_stop(self) -> int:
        return self._stop_from[self.target]

    def _advance(self, xy: tuple[float, float], t: float) -> None:
        """Mark the places reached: a stop point within goal_tolerance, any other vertex past its perpendicular."""
        n = len(self.points)
        tol = self.config.goal_tolerance
        while self.target < n:
            g = self.target
            if self.reached_at[g] is None:
                px, py = self.points[g]
                if self.stop[g]:  # stop points: come within STOP_PRECISION (or overshoot it within tolerance)
                    qx, qy = self.points[g - 1]
                    d = math.hypot(xy[0] - px, xy[1] - py)
                    over = (xy[0] - px) * (px - qx) + (xy[1] - py) * (py - qy) >= 0.0
                    reached = d <= STOP_PRECISION or (d <= tol and over)
                else:  # driven through: passed when its perpendicular is crossed (the time cap keeps it on time)
                    qx, qy = self.points[g - 1]
                    reached = (xy[0] - px) * (px - qx) + (xy[1] - py) * (py - qy) >= 0.0
                if not reached:
                    return
                self.reached_at[g] = float(t)
            if g == n - 1:
                self.done = True
                return
            if self.stop[g] and t + TIME_EPS < self.t_depart[g]:
                return  # at a stop point before the plan leaves it: wait here
            self.target = g + 1

    # -- control ---------------------------------------------------------------------------------------

    def update(self, pose: Pose, t: float, dt: float, *, hold_s: float | None = None) -> Command:
        """Wheel speeds for the next dt [s] given the measured pose (x [m], y [m], yaw [rad]) at schedule time t [s].

        hold_s: an arc length [m] along the path the robot must not pass (the execution layer's hold point);
        the robot brakes to it and keeps station there, as at a stop point, until it is lifted.
        """
        cfg = self.config
        x, y, yaw = float(pose[0]), float(pose[1]), pose[2]
        xy = (x, y)
        if not self.done:
            self._advance(xy, t)
        cos, sin = math.cos(yaw), math.sin(yaw)
        if self.done:
            return self._command(self._push(x, y, cos, sin, self.points[-1]), 0.0, dt, "done")

        g = self.target
        arc = self.arc
        stop = self._stop_from[g]
        # progress(xy), inlined
        (ax, ay), (bx, by) = self.points[g - 1], self.points[g]
        length = arc[g] - arc[g - 1]
        u = ((xy[0] - ax) * (bx - ax) + (xy[1] - ay) * (by - ay)) / length if length > 0 else 0.0
        s = arc[g - 1] + min(max(u, 0.0), length)
        holding = self.reached_at[g] is not None  # at a wait vertex before its departure time
        limit_s = arc[stop] if hold_s is None else min(arc[stop], hold_s)
        if hold_s is not None and not holding and hold_s - s <= STOP_PRECISION:
            return self._command(self._push(x, y, cos, sin, self._point_at(hold_s)), 0.0, dt, "held")
        if holding:  # face the way out while waiting: the next run's way, no further than its stop
            lx, ly = self._point_at(min(arc[g] + cfg.lookahead_distance, arc[self._stop_from[g + 1]]))
        else:
            lx, ly = self._point_at(min(s + cfg.lookahead_distance, max(limit_s, s)))
        # pursuit_curvature(pose, look), inlined
        dx, dy = lx - x, ly - y
        lx, ly = cos * dx + sin * dy, -sin * dx + cos * dy
        dist = math.hypot(lx, ly)
        if dist < 1e-12:
            alpha = kappa = 0.0
        else:
            alpha, kappa = math.atan2(ly, lx), 2.0 * ly / (dist * dist)

        # Speed limits: schedule tracking, arrive-not-early caps, braking to the next stop, curvature.
        horizon = cfg.schedule_horizon
        v = min(max((progress_at(self._ref_t, self._ref_s, t + horizon) - s) / horizon, 0.0), self.speed)
        if self.t_arrive[g] > t + TIME_EPS and not holding:
            v = min(v, max(arc[g] - s, 0.0) / (self.t_arrive[g] - t))
        d_stop = limit_s - s
        late = self._max_acc * (0.5 * dt)  # braking_speed(d_stop, max_acc, dt / 2), inlined
        brake = math.sqrt(late * late + 2.0 * self._max_acc * max(d_stop, 0.0)) - late
        if d_stop > 0.5 * STOP_PRECISION:
            brake = max(brake, cfg.min_speed)
        v = min(v, brake)
        if holding:
            v = 0.0
        # regulated by the arc to a point as far as the look-ahead distance on the same bearing: where the point
        # stopped at a stop point comes nearer, its own arc tightens with any lateral offset (a centimetre at 2 cm
        # asks for a 2 cm radius) and slowed the last decimetres to a crawl of 1 to 2 s
        reach = cfg.lookahead_distance
        turning = abs(kappa if dist >= reach or dist < 1e-12 else 2.0 * ly / (dist * reach)) * cfg.min_turning_radius
        if turning > 1.0:
            v = v / turning

        # Waiting at a vertex (the plan's turn-in-place stays are waits): face the way out precisely.
        threshold = ALIGN_ANGLE if holding else cfg.rotate_in_place_angle
        error = abs(alpha)
        if error > threshold or (self.rotating and error > min(threshold, cfg.rotate_in_place_angle / 3)):
            self.rotating = True
            turn = min(cfg.heading_gain * error, self.max_omega, math.sqrt(2.0 * self._max_ang_acc * error))
            return self._command(0.0, math.copysign(turn, alpha), dt, "rotate")
        self.rotating = False
        if holding and v == 0.0:
            return self._command(self._push(x, y, cos, sin, self.points[g]), 0.0, dt, "wait")
        return self._command(v, v * kappa, dt, "drive" if v > 0 else "wait")

    def _hold(self, pose: Pose, place: tuple[float, float]) -> float:
        """Station keeping [m/s]: a slow push along the heading back onto place (wheel motors hold speed, not
        position)."""
        return self._push(pose[0], pose[1], math.cos(pose[2]), math.sin(pose[2]), place)

    def _push(self, x: float, y: float, cos: float, sin: float, place: tuple[float, float]) -> float:
        """_hold with the heading's cosine and sine already taken."""
        along = (place[0] - x) * cos + (place[1] - y) * sin
        limit = self.config.min_speed
        return max(-limit, min(limit, HOLD_GAIN * along))

    def _command(self, v: float, omega: float, dt: float, mode: str) -> Command:
        if dt != self._dt:  # the rate limits' steps [m/s], [rad/s] for this dt
            self._dt, self._dv, self._domega = dt, self._max_acc * dt, self._max_ang_acc * dt
        max_omega = self.max_omega
        omega = max(-max_omega, min(max_omega, omega))
        # rate_limit, body_to_wheels, saturate_wheels and wheels_to_body, inlined
        v = min(max(v, self.v - self._dv), self.v + self._dv)
        omega = min(max(omega, self.omega - self._domega), self.omega + self._domega)
        radius, track = self._wheel_radius, self._track
        half = track / 2.0
        left, right = (v - omega * half) / radius, (v + omega * half) / radius
        peak = max(abs(left), abs(right))
        if peak > self._max_wheel:
            scale = self._max_wheel / peak
            left, right = left * scale, right * scale
        self.v, self.omega = radius * (left + right) / 2.0, radius * (right - left) / track
        return Command(self.v, self.omega, left, right, mode)
