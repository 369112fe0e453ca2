"""The controller's scalar rewrite gives the very commands of the controller it replaced (kept here verbatim).

PurePursuit.update inlines the small pure functions of sim.pure_pursuit and sim.kinematics for speed (it runs
for every robot at the control rate); ReferencePursuit below is the class as it was before, calling them. Both
are driven with the same poses, times, hold points and speed limits (random ones, and closed loop on the
exact unicycle) and must agree exactly: commands, modes, progress and every piece of state.
"""

from __future__ import annotations

import bisect
import math
import random
from collections.abc import Sequence

import numpy as np
import pytest

from planner.world import RobotModel
from sim.arrivals import vertex_groups
from sim.config import ControllerConfig
from sim.kinematics import (
    Pose,
    arc_lengths,
    body_to_wheels,
    integrate_unicycle,
    progress_at,
    rate_limit,
    saturate_wheels,
    wheels_to_body,
)
from sim.pure_pursuit import (
    ALIGN_ANGLE,
    HOLD_GAIN,
    STOP_PRECISION,
    TIME_EPS,
    Command,
    DriveLimits,
    PurePursuit,
    braking_speed,
    pursuit_curvature,
    regulated_speed,
    tracking_speed,
    turn_angle,
)

MODEL = RobotModel()
LIMITS = DriveLimits.from_robot(MODEL)
DT = 1.0 / 30.0


class ReferencePursuit:
    """The controller as it was before its scalar rewrite (commit a3f955f), kept verbatim as the reference, but
    for two changes made to both since (2026-12-22): the speed regulation's arc near a stop, and the braking
    speed from half a control period ahead."""

    def __init__(self, path: Sequence[Sequence[float]], times: Sequence[float], *, limits: DriveLimits,
                 config: ControllerConfig | None = None):
        if len(path) != len(times) or not len(path):
            raise ValueError("path and times must be non-empty and of equal length")
        config = config if config is not None else ControllerConfig()
        self.limits = limits
        self.config = config
        self.speed = config.desired_linear_velocity or limits.max_speed
        self.speed = min(self.speed, limits.max_speed)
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
        self.target = 1 if n > 1 else 0
        """Index of the next place not yet reached (the robot is on the segment target-1 -> target)."""
        self.v = 0.0
        self.omega = 0.0
        self.rotating = False
        self.done = False
        self.reached_at: list[float | None] = [float(self._ref_t[0])] + [None] * (n - 1)
        """When the controller considered each place reached [s] (diagnostic; the monitor measures independently)."""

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
        g = bisect.bisect_left(self.arc, s)
        g = min(max(g, 1), len(self.arc) - 1)
        (ax, ay), (bx, by) = self.points[g - 1], self.points[g]
        length = self.arc[g] - self.arc[g - 1]
        f = 0.0 if length <= 0 else min(max((s - self.arc[g - 1]) / length, 0.0), 1.0)
        return (ax + f * (bx - ax), ay + f * (by - ay))

    def _next_stop(self) -> int:
        g = self.target
        while not self.stop[g]:
            g += 1
        return g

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
        lim, cfg = self.limits, self.config
        xy = (float(pose[0]), float(pose[1]))
        if not self.done:
            self._advance(xy, t)
        if self.done:
            return self._command(self._hold(pose, self.points[-1]), 0.0, dt, "done")

        g = self.target
        stop = self._next_stop()
        s = self.progress(xy)
        holding = self.reached_at[g] is not None  # at a wait vertex before its departure time
        limit_s = self.arc[stop] if hold_s is None else min(self.arc[stop], hold_s)
        if hold_s is not None and not holding and hold_s - s <= STOP_PRECISION:
            return self._command(self._hold(pose, self._point_at(hold_s)), 0.0, dt, "held")
        look = self._point_at(min(s + cfg.lookahead_distance, max(limit_s, s)))
        if holding:
            # Face the way out while waiting: the next run's way, no further than its stop.
            nxt = g + 1
            while not self.stop[nxt]:
                nxt += 1
            look = self._point_at(min(self.arc[g] + cfg.lookahead_distance, self.arc[nxt]))
        alpha, _, kappa = pursuit_curvature(pose, look)

        # Speed limits: schedule tracking, arrive-not-early caps, braking to the next stop, curvature.
        v = min(max(tracking_speed(self.reference(t + cfg.schedule_horizon), s, cfg.schedule_horizon), 0.0), self.speed)
        if self.t_arrive[g] > t + TIME_EPS and self.reached_at[g] is None:
            v = min(v, max(self.arc[g] - s, 0.0) / (self.t_arrive[g] - t))
        d_stop = limit_s - s
        brake = braking_speed(d_stop, lim.max_acceleration, 0.5 * dt)  # (2026-12-22) half a period ahead
        if d_stop > 0.5 * STOP_PRECISION:
            brake = max(brake, cfg.min_speed)
        v = min(v, brake)
        if holding:
            v = 0.0
        # (2026-12-22) regulated by the arc to a point at the look-ahead distance on the look-ahead point's bearing
        reach = cfg.lookahead_distance
        c, sn = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = look[0] - pose[0], look[1] - pose[1]
        ly = -sn * dx + c * dy
        near = math.hypot(c * dx + sn * dy, ly)
        regulation = 2.0 * ly / (near * reach) if 1e-12 <= near < reach else kappa  # omega keeps the arc's own
        v = regulated_speed(v, regulation, cfg.min_turning_radius)

        # Waiting at a vertex (the plan's turn-in-place stays are waits): face the way out precisely.
        threshold = ALIGN_ANGLE if holding else cfg.rotate_in_place_angle
        if abs(alpha) > threshold or (self.rotating and abs(alpha) > min(threshold, cfg.rotate_in_place_angle / 3)):
            self.rotating = True
            turn = min(cfg.heading_gain * abs(alpha), self.max_omega,
                       math.sqrt(2.0 * lim.max_angular_acceleration * abs(alpha)))
            return self._command(0.0, math.copysign(turn, alpha), dt, "rotate")
        self.rotating = False
        if holding and v == 0.0:
            return self._command(self._hold(pose, self.points[g]), 0.0, dt, "wait")
        return self._command(v, v * kappa, dt, "drive" if v > 0 else "wait")

    def _hold(self, pose: Pose, place: tuple[float, float]) -> float:
        """Station keeping [m/s]: a slow push along the heading back onto place (wheel motors hold speed, not
        position)."""
        ex, ey = place[0] - pose[0], place[1] - pose[1]
        along = ex * math.cos(pose[2]) + ey * math.sin(pose[2])
        return max(-self.config.min_speed, min(self.config.min_speed, HOLD_GAIN * along))

    def _command(self, v: float, omega: float, dt: float, mode: str) -> Command:
        lim = self.limits
        omega = max(-self.max_omega, min(self.max_omega, omega))
        v = rate_limit(self.v, v, lim.max_acceleration * dt)
        omega = rate_limit(self.omega, omega, lim.max_angular_acceleration * dt)
        left, right = body_to_wheels(v, omega, wheel_radius=lim.wheel_radius, track_width=lim.track_width)
        left, right = saturate_wheels(left, right, lim.max_wheel_speed)
        self.v, self.omega = wheels_to_body(left, right, wheel_radius=lim.wheel_radius, track_width=lim.track_width)
        return Command(self.v, self.omega, left, right, mode)


CONFIGS = [ControllerConfig(), ControllerConfig(lookahead_distance=0.2, rotate_in_place_angle=0.3, min_speed=0.1),
           ControllerConfig(desired_linear_velocity=0.6, max_angular_velocity=1.0)]


@pytest.mark.parametrize("config", CONFIGS, ids=["default", "tight", "slow"])
def test_random_poses_give_the_reference_commands(config, timed_paths, state):
    """Poses scattered around the path at random times, with random hold points, speed limits and dt."""
    rng = random.Random(7)
    for path, times in timed_paths(1, 40):
        new = PurePursuit(path, times, limits=LIMITS, config=config)
        ref = ReferencePursuit(path, times, limits=LIMITS, config=config)
        t = 0.0
        for _ in range(200):
            k = rng.randrange(len(path))
            pose = (path[k][0] + rng.gauss(0, 0.05), path[k][1] + rng.gauss(0, 0.05), rng.uniform(-4, 4))
            t += rng.choice([0.0, DT, 0.3, -0.1])
            hold = rng.choice([None, None, rng.uniform(0.0, ref.arc[-1] + 0.1)])
            dt = rng.choice([DT, DT, 1.0 / 60.0])
            speed = rng.choice([ref.speed, 0.5 * LIMITS.max_speed])
            new.speed = ref.speed = speed
            a = new.update(pose, t, dt, hold_s=hold)
            b = ref.update(pose, t, dt, hold_s=hold)
            assert tuple(a) == tuple(b)
            assert state(new) == state(ref)
            assert new.progress(pose[:2]) == ref.progress(pose[:2])
            assert new.reference(t) == ref.reference(t)


def test_closed_loop_gives_the_reference_commands(timed_paths, state):
    """Each path driven to its goal on the exact unicycle (with a 'slow' spell and a hold point on the way):
    every command equal, including the modes and the final parking."""
    rng = random.Random(3)
    modes = set()
    for path, times in timed_paths(2, 25):
        new = PurePursuit(path, times, limits=LIMITS)
        ref = ReferencePursuit(path, times, limits=LIMITS)
        pose = (float(path[0][0]) + 0.01, float(path[0][1]) - 0.01, rng.uniform(-math.pi, math.pi))
        hold_from, hold_to, hold_at = rng.uniform(0, 5), rng.uniform(5, 10), rng.uniform(0, ref.arc[-1])
        t, steps = 0.0, 0
        while t < times[-1] + 20.0 and not (ref.done and steps > 60):
            new.speed = ref.speed = 0.4 if 2.0 <= t < 4.0 else LIMITS.max_speed
            hold = hold_at if hold_from <= t < hold_to else None
            a = new.update(pose, t, DT, hold_s=hold)
            b = ref.update(pose, t, DT, hold_s=hold)
            assert tuple(a) == tuple(b) and isinstance(a.left, float)
            assert state(new) == state(ref)
            modes.add(a.mode)
            pose = integrate_unicycle(pose, a.v, a.omega, DT)
            t += DT
            steps += ref.done
        assert new.done and ref.done
    assert modes == {"wait", "drive", "rotate", "held", "done"}  # every branch was compared


def test_command_is_a_named_record():
    c = Command(0.5, 0.1, 8.0, 9.0, "drive")
    assert (c.v, c.omega, c.left, c.right, c.mode) == (0.5, 0.1, 8.0, 9.0, "drive")
