"""Differential-drive kinematics: body velocities to wheel speeds and back, saturation, exact unicycle motion, the
yaw of a measured orientation, and a timed path's planned progress.

Pure math (no pybullet), so the controller can be tested with plain numbers; angles wrap with
``planner.geometry.wrap_angle``.

>>> body_to_wheels(1.0, 0.0, wheel_radius=0.05, track_width=0.4)
(20.0, 20.0)
>>> body_to_wheels(0.0, 1.0, wheel_radius=0.05, track_width=0.4)
(-4.0, 4.0)
>>> wheels_to_body(-4.0, 4.0, wheel_radius=0.05, track_width=0.4)
(0.0, 1.0)
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

from planner.geometry import wrap_angle

Pose = tuple[float, float, float]
"""(x [m], y [m], yaw [rad])"""


def yaw_of(quaternion: Sequence[float]) -> float:
    """Yaw [rad] of an (x, y, z, w) quaternion, as PyBullet reports a body's orientation.

    >>> round(yaw_of((0.0, 0.0, math.sin(0.5), math.cos(0.5))), 9)
    1.0
    """
    x, y, z, w = quaternion
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def body_to_wheels(v: float, omega: float, *, wheel_radius: float, track_width: float) -> tuple[float, float]:
    """Left and right wheel angular speeds [rad/s] for linear speed v [m/s] and yaw rate omega [rad/s]."""
    half = track_width / 2.0
    return (float((v - omega * half) / wheel_radius), float((v + omega * half) / wheel_radius))


def wheels_to_body(left: float, right: float, *, wheel_radius: float, track_width: float) -> tuple[float, float]:
    """Linear speed [m/s] and yaw rate [rad/s] from left and right wheel angular speeds [rad/s]."""
    return (float(wheel_radius * (left + right) / 2.0), float(wheel_radius * (right - left) / track_width))


def saturate_wheels(left: float, right: float, limit: float) -> tuple[float, float]:
    """Both wheel speeds scaled by one factor so neither exceeds limit [rad/s]; keeps the path curvature.

    >>> saturate_wheels(30.0, 10.0, 15.0)
    (15.0, 5.0)
    >>> saturate_wheels(3.0, -2.0, 15.0)
    (3.0, -2.0)
    """
    peak = max(abs(left), abs(right))
    if peak <= limit:
        return (float(left), float(right))
    scale = limit / peak
    return (float(left * scale), float(right * scale))


def rate_limit(current: float, target: float, max_change: float) -> float:
    """target, moved toward from current by at most max_change (an acceleration limit times dt).

    >>> rate_limit(0.0, 1.0, 0.25), rate_limit(1.0, -1.0, 0.5), rate_limit(0.2, 0.3, 0.5)
    (0.25, 0.5, 0.3)
    """
    return float(min(max(target, current - max_change), current + max_change))


def integrate_unicycle(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """The pose after moving dt [s] at constant v [m/s] and omega [rad/s] (exact arc, not Euler).

    >>> x, y, yaw = integrate_unicycle((0.0, 0.0, 0.0), 1.0, math.pi / 2, 1.0)
    >>> round(x, 6), round(y, 6), round(yaw, 6)
    (0.63662, 0.63662, 1.570796)
    """
    x, y, yaw = pose
    if abs(omega) < 1e-9:
        return (float(x + v * dt * math.cos(yaw)), float(y + v * dt * math.sin(yaw)), float(yaw))
    new_yaw = yaw + omega * dt
    radius = v / omega
    return (
        float(x + radius * (math.sin(new_yaw) - math.sin(yaw))),
        float(y - radius * (math.cos(new_yaw) - math.cos(yaw))),
        wrap_angle(new_yaw),
    )


def arc_lengths(path: Sequence[Sequence[float]]) -> list[float]:
    """Cumulative length [m] of a path at each of its vertices (a repeated vertex adds nothing).

    >>> arc_lengths([(0, 0), (3, 4), (3, 4), (3, 5)])
    [0.0, 5.0, 5.0, 6.0]
    """
    pts = np.asarray(path, dtype=float).reshape(-1, 2)
    steps = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    return [float(s) for s in np.concatenate([[0.0], np.cumsum(steps)])]


def progress_at(times: Sequence[float], arcs: Sequence[float], t: float) -> float:
    """Planned progress [m] at time t [s] of a path that is at arcs[k] at times[k], linear in between (at the
    start before times[0], at the end after times[-1]).

    >>> progress_at([0.0, 5.0, 7.0, 8.0], [0.0, 5.0, 5.0, 6.0], 6.0), progress_at([0.0, 5.0], [0.0, 5.0], 9.0)
    (5.0, 5.0)
    """
    k = bisect.bisect_right(times, t)
    if k == 0:
        return arcs[0]
    if k == len(times):
        return arcs[-1]
    t0, t1 = times[k - 1], times[k]
    return arcs[k - 1] + (arcs[k] - arcs[k - 1]) * (t - t0) / (t1 - t0)
