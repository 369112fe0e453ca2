"""The controller alone (pure math, no physics): straight line, L-turn and curve, limits, schedule keeping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from planner.fleet.schedule import ScheduleSettings, timed_path
from planner.geometry import wrap_angle
from planner.world import RobotModel
from sim.config import ControllerConfig
from sim.kinematics import body_to_wheels, integrate_unicycle, rate_limit, saturate_wheels, wheels_to_body
from sim.pure_pursuit import (
    STOP_PRECISION,
    DriveLimits,
    PurePursuit,
    braking_speed,
    pursuit_curvature,
    regulated_speed,
    tracking_speed,
    turn_angle,
)

MODEL = RobotModel()  # radius 0.3, 1 m/s, 1 m/s^2, 2 rad/s, 4 rad/s^2, wheel 0.06, track 0.4
LIMITS = DriveLimits.from_robot(MODEL)
DT = 1.0 / 60.0


def drive(path, times, *, heading=None, config=None, t_max=60.0):
    """Integrate the exact unicycle under the controller; returns the trace."""
    c = PurePursuit(path, times, limits=LIMITS, config=config)
    if heading is None:
        heading = math.atan2(path[1][1] - path[0][1], path[1][0] - path[0][0])
    pose = (float(path[0][0]), float(path[0][1]), heading)
    trace = {"t": [], "pose": [], "v": [], "omega": [], "left": [], "right": [], "mode": []}
    t = 0.0
    done_at = None
    while t < t_max:
        cmd = c.update(pose, t, DT)
        for key, value in (("t", t), ("pose", pose), ("v", cmd.v), ("omega", cmd.omega), ("left", cmd.left),
                           ("right", cmd.right), ("mode", cmd.mode)):
            trace[key].append(value)
        if c.done and done_at is None:
            done_at = t
        if done_at is not None and t >= done_at + 1.0:  # keep going a second: it must stay parked
            break
        pose = integrate_unicycle(pose, cmd.v, cmd.omega, DT)
        t += DT
    trace["controller"] = c
    trace["done_at"] = done_at
    return trace


def schedule(path, heading=None):
    s = timed_path(path, MODEL, ScheduleSettings(), start_heading=heading)
    return s.points, s.times


# -- kinematics -------------------------------------------------------------------------------------------

def test_wheel_speeds_round_trip_exactly():
    left, right = body_to_wheels(0.5, 1.0, wheel_radius=0.05, track_width=0.4)
    assert (left, right) == pytest.approx((6.0, 14.0))
    assert wheels_to_body(left, right, wheel_radius=0.05, track_width=0.4) == pytest.approx((0.5, 1.0))


def test_saturation_keeps_curvature():
    left, right = saturate_wheels(20.0, 30.0, 15.0)
    assert (left, right) == (10.0, 15.0)
    assert right / left == pytest.approx(30.0 / 20.0)


def test_rate_limit_and_wrap():
    assert rate_limit(0.0, 5.0, 0.1) == 0.1
    assert rate_limit(1.0, -5.0, 0.1) == 0.9
    assert wrap_angle(math.pi) == -math.pi
    assert wrap_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)


def test_unicycle_quarter_circle():
    x, y, yaw = integrate_unicycle((0.0, 0.0, 0.0), 1.0, 1.0, math.pi / 2)  # radius 1
    assert (x, y, yaw) == pytest.approx((1.0, 1.0, math.pi / 2))


# -- regulation helpers ----------------------------------------------------------------------------------

def test_helpers_exact():
    assert turn_angle((0, 0), (1, 0), (0, 0)) == pytest.approx(math.pi)
    alpha, dist, kappa = pursuit_curvature((0.0, 0.0, math.pi / 2), (0.0, 2.0))
    assert (alpha, dist, kappa) == pytest.approx((0.0, 2.0, 0.0))
    assert regulated_speed(1.0, 10.0, 0.5) == pytest.approx(0.2)
    assert braking_speed(2.0, 1.0) == pytest.approx(2.0)
    assert tracking_speed(2.0, 1.5, 0.25) == pytest.approx(2.0)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="lookahead_distance"):
        ControllerConfig(lookahead_distance=0)
    with pytest.raises(ValueError, match="rotate_in_place_angle"):
        ControllerConfig(rotate_in_place_angle=4.0)


# -- following ---------------------------------------------------------------------------------------------

def check_run(trace, path, times, *, max_lateral):
    c = trace["controller"]
    assert c.done
    x, y, _ = trace["pose"][-1]
    assert math.dist((x, y), path[-1]) <= ControllerConfig().goal_tolerance
    wheel = np.abs(np.r_[trace["left"], trace["right"]])
    assert wheel.max() <= MODEL.max_wheel_speed + 1e-9
    assert np.abs(trace["v"]).max() <= MODEL.max_speed + 1e-9
    assert np.abs(trace["omega"]).max() <= MODEL.max_angular_speed + 1e-9
    dv = np.abs(np.diff(trace["v"]))
    assert dv.max() <= MODEL.max_acceleration * DT + 1e-9
    line = LineString(path)
    lateral = max(line.distance(Point(p[:2])) for p in trace["pose"])
    assert lateral <= max_lateral
    # not at the goal before its planned time (the 1 cm stop precision is 0.14 s of braking at 1 m/s^2)
    assert trace["done_at"] >= times[-1] - math.sqrt(2 * 0.01 / MODEL.max_acceleration) - DT
    assert trace["done_at"] <= times[-1] + 1.0


def test_straight_line():
    path, times = schedule([(0.0, 0.0), (6.0, 0.0)])
    trace = drive(path, times)
    check_run(trace, path, times, max_lateral=0.01)  # only the stop at the end: overshoot < 1 cm
    assert max(abs(p[1]) for p in trace["pose"]) == 0.0
    # the plan is a trapezoid 1 s up, 5 s at 1 m/s, 1 s down (7 s); the robot is done within the 1 cm stop band of it
    assert times[-1] == pytest.approx(7.0)
    assert 7.0 - 0.15 <= trace["done_at"] <= 7.0 + 0.1


def test_l_turn_stops_and_turns_in_place():
    path, times = schedule([(0.0, 0.0), (3.0, 0.0), (3.0, 3.0)], heading=0.0)
    trace = drive(path, times, heading=0.0)
    check_run(trace, path, times, max_lateral=0.02)
    # at the corner the robot turned on the spot: rotate mode with zero linear speed near (3, 0)
    turning = [p for p, m, v in zip(trace["pose"], trace["mode"], trace["v"]) if m == "rotate" and v == 0.0]
    assert turning and all(math.dist(p[:2], (3.0, 0.0)) < 0.02 for p in turning)


def test_curve_without_stops():
    # a half circle of radius 3 m through 40 vertices: every turn < turn_tolerance? no: 4.6 deg each, so the
    # schedule stops at each; with turn_in_place off it is one smooth run the controller follows by pursuit
    angles = np.linspace(0.0, math.pi, 40)
    path = [(3.0 * math.cos(a), 3.0 * math.sin(a)) for a in angles]
    s = timed_path(path, MODEL, ScheduleSettings(turn_in_place=False))
    trace = drive(list(s.points), list(s.times), heading=math.pi / 2)
    check_run(trace, list(s.points), list(s.times), max_lateral=0.02)
    assert "rotate" not in trace["mode"][5:]  # after the first alignment it steers, never stops to turn


def test_rotates_in_place_toward_a_path_behind():
    path, times = schedule([(0.0, 0.0), (2.0, 0.0)], heading=math.pi)
    trace = drive(path, times, heading=math.pi)
    assert trace["mode"][1] == "rotate" and trace["v"][1] == 0.0
    check_run(trace, path, times, max_lateral=0.01)


def test_waits_until_the_planned_departure():
    # straight 2 m, wait 3 s at (2, 0), then 2 m more
    path = [(0.0, 0.0), (2.0, 0.0), (2.0, 0.0), (4.0, 0.0)]
    times = [0.0, 2.5, 5.5, 8.0]
    trace = drive(path, times)
    t = np.array(trace["t"])
    x = np.array([p[0] for p in trace["pose"]])
    # never past the wait vertex (plus the 1 cm stop precision) before 5.5 s, and there by 3.5 s
    assert x[t < 5.5].max() <= 2.0 + 0.011
    assert x[(t > 3.5) & (t < 5.5)].min() >= 2.0 - 0.011
    assert trace["controller"].done


def test_a_wait_before_a_short_run_faces_the_run_not_past_its_stop():
    # 2 m east, a 2 s wait at (2, 0), then a 0.2 m run at 135 deg (shorter than the 0.35 m lookahead) to a sharp
    # corner and 1 m east. Waiting, the robot turns to the run (not to a point past its stop, 48 deg off), so it
    # leaves on time facing the run and reaches the corner on time (the lookahead past the stop: it leaves
    # 0.8 s late, turning again, and reaches the corner 0.63 s late)
    corner = (2.0 + 0.2 * math.cos(math.radians(135)), 0.2 * math.sin(math.radians(135)))
    s = timed_path([(0.0, 0.0), (2.0, 0.0), corner, (corner[0] + 1.0, corner[1])], MODEL, ScheduleSettings(),
                   waits=[0.0, 2.0, 0.0, 0.0])
    departure = s.times[s.points.index((2.0, 0.0)) + 1]
    trace = drive(list(s.points), list(s.times))
    left = next((t, pose) for t, pose in zip(trace["t"], trace["pose"])
                if t > 3.0 and math.dist(pose[:2], (2.0, 0.0)) > STOP_PRECISION)
    assert departure <= left[0] <= departure + 0.25
    assert abs(math.degrees(left[1][2]) - 135.0) < 3.0
    ctrl = trace["controller"]
    k = ctrl.points.index(corner)
    assert abs(ctrl.reached_at[k] - ctrl.t_arrive[k]) < 0.3
    assert ctrl.done


def test_never_reaches_a_vertex_early_and_catches_up_when_late():
    # a plan slower than the robot: 4 m in 10 s; it must not arrive before 10 s
    trace = drive([(0.0, 0.0), (4.0, 0.0)], [0.0, 10.0])
    assert trace["done_at"] >= 10.0 - DT
    # a plan that starts 2 s late at the second vertex: the robot hurries at top speed, within limits
    path, times = schedule([(0.0, 0.0), (8.0, 0.0)])
    shifted = [0.0] + [t - 1.0 for t in times[1:]]  # "should already be further": robot starts late
    trace = drive(path, shifted)
    assert max(trace["v"]) == pytest.approx(MODEL.max_speed)
    assert np.abs(np.r_[trace["left"], trace["right"]]).max() <= MODEL.max_wheel_speed + 1e-9


def test_braking_ahead_of_a_command_held_a_control_period_does_not_overrun_the_stop():
    """A speed commanded at each control step and held for the period, changed by at most a dt per step and
    capped by braking_speed(d, a, step): braking a whole period ahead, the robot stops short of the stop; half a
    period ahead (the controller's), it overruns by a fraction of a millimetre. The control, capped by the
    continuous sqrt(2 a d) (step 0), overruns by 5 to 41 mm from 0.05 to 3 m away."""
    a, dt = LIMITS.max_acceleration, 1.0 / 30.0

    def overrun(step: float, d0: float) -> float:
        d, v = d0, braking_speed(d0, a, step)
        for _ in range(4000):
            v = max(0.0, min(v + a * dt, max(v - a * dt, braking_speed(d, a, step))))
            d -= v * dt
            if v == 0.0 or d < -0.05:
                break
        return -d

    for d0 in (0.05, 0.2, 0.5, 1.0, 3.0):
        assert overrun(dt, d0) <= 1e-9
        assert overrun(dt / 2, d0) <= 5e-4
        assert overrun(0.0, d0) > 0.005
    assert braking_speed(0.5, 1.0, dt) < braking_speed(0.5, 1.0, dt / 2) < braking_speed(0.5, 1.0)


@pytest.mark.parametrize("length, offset, heading", [(0.15, 0.02, 0.3), (0.12, 0.01, 0.4)])
def test_a_short_run_begun_off_its_line_is_not_slowed_to_a_crawl(length, offset, heading):
    """A short run to a stop begun a centimetre or two off its line and turned 0.3-0.4 rad away (as after a turn
    in place that left an error): done within 0.45 s of the plan's arrival. Regulated by the arc to the look-ahead
    point itself, stopped at the stop point, the arc tightened as the robot came near: 2.33 s and 2.87 s for
    plans of 0.78 s and 0.69 s (the controller before 2026-12-22)."""
    path, times = schedule([(0.0, 0.0), (length, 0.0)], heading=0.0)
    c = PurePursuit(path, times, limits=LIMITS)
    pose, t = (0.0, offset, heading), 0.0
    while not c.done and t < 10.0:
        cmd = c.update(pose, t, 1.0 / 30.0)
        pose = integrate_unicycle(pose, cmd.v, cmd.omega, 1.0 / 30.0)
        t += 1.0 / 30.0
    assert c.done and t <= times[-1] + 0.45, (t, times[-1])
