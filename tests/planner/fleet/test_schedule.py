"""Schedules: exact timing from speed, acceleration and turn limits; waits; settings validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.errors import WorldError
from planner.fleet.schedule import (
    ScheduleSettings,
    linearisation_error,
    profile_duration,
    profile_time_at,
    ramp_breakpoints,
    schedule_settings,
    timed_path,
    turn_angles,
    turn_duration,
)
from planner.world import RobotModel, world_from_dict

MODEL = RobotModel()  # v 1 m/s, a 1 m/s^2, w 2 rad/s, alpha 4 rad/s^2
PLAIN = ScheduleSettings(ramp_pieces=0)


def test_trapezoid_and_triangle_durations():
    assert profile_duration(10.0, 1.0, 1.0) == 11.0
    assert profile_duration(1.0, 1.0, 1.0) == 2.0           # exactly reaches top speed
    assert profile_duration(0.25, 1.0, 1.0) == 1.0           # 2 sqrt(0.25)
    assert profile_duration(4.0, 2.0, 0.5) == pytest.approx(2 * math.sqrt(8.0))  # top speed needs 8 m: triangle


def test_time_at_distance_is_the_inverse_profile():
    for s, t in ((0.0, 0.0), (0.125, 0.5), (0.5, 1.0), (5.0, 5.5), (9.5, 10.0), (9.875, 10.5), (10.0, 11.0)):
        assert profile_time_at(s, 10.0, 1.0, 1.0) == pytest.approx(t)


def test_turn_in_place_times():
    assert turn_duration(math.pi / 2, MODEL) == pytest.approx(math.pi / 4 + 0.5)
    assert turn_duration(math.pi, MODEL) == pytest.approx(math.pi / 2 + 0.5)
    assert turn_duration(0.5, MODEL) == pytest.approx(2 * math.sqrt(0.5 / 4))  # below w^2/alpha = 1 rad: triangle


def test_straight_run_times_and_ramp_points():
    s = timed_path([(0.0, 0.0), (10.0, 0.0)], MODEL, ScheduleSettings(ramp_pieces=2))
    assert s.points == ((0.0, 0.0), (0.125, 0.0), (0.5, 0.0), (9.5, 0.0), (9.875, 0.0), (10.0, 0.0))
    assert s.times == (0.0, 0.5, 1.0, 10.0, 10.5, 11.0)
    assert s.vertex_of == (0, -1, -1, -1, -1, 1)
    assert s.error == 0.03125
    assert linearisation_error(10.0, 1.0, 1.0, 0) == pytest.approx((10 / 11) ** 2 / 2)


def test_turns_are_stays_and_waits_add_up():
    path = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]
    s = timed_path(path, MODEL, PLAIN, start_heading=math.pi)
    turn_start, turn_corner = turn_duration(math.pi, MODEL), turn_duration(math.pi / 2, MODEL)
    drive = profile_duration(2.0, 1.0, 1.0)  # 3 s
    expected = [0.0, turn_start, turn_start + drive, turn_start + drive + turn_corner,
                turn_start + 2 * drive + turn_corner, turn_start + 2 * drive + 2 * turn_corner,
                turn_start + 3 * drive + 2 * turn_corner]
    assert s.points == ((0.0, 0.0), (0.0, 0.0), (2.0, 0.0), (2.0, 0.0), (2.0, 2.0), (2.0, 2.0), (0.0, 2.0))
    assert s.times == pytest.approx(expected)
    assert s.turning == pytest.approx(turn_start + 2 * turn_corner)
    w = timed_path(path, MODEL, PLAIN, start_heading=math.pi, waits=[1.0, 0.0, 2.5, 0.0])
    assert w.duration == pytest.approx(s.duration + 3.5)
    assert w.waiting == 3.5


def test_collinear_vertex_is_driven_through_unless_a_wait_stops_it():
    path = [(0.0, 0.0), (4.0, 0.0), (10.0, 0.0)]
    s = timed_path(path, MODEL, PLAIN)
    assert s.times == pytest.approx((0.0, 4.5, 11.0))          # one 10 m run: at 4 m after 1 + 3.5 s
    stopped = timed_path(path, MODEL, PLAIN, waits=[0.0, 1.0, 0.0])
    assert stopped.times == pytest.approx((0.0, 5.0, 6.0, 13.0))  # 4 m rest to rest, wait 1 s, 6 m rest to rest
    forced = timed_path(path, MODEL, PLAIN, stops=[True, True, True])
    assert forced.times == pytest.approx((0.0, 5.0, 12.0))


def test_linear_reading_never_exceeds_the_speed_limit_and_tracks_the_profile():
    rng = np.random.default_rng(3)
    for _ in range(20):
        path = [tuple(p) for p in rng.uniform(0, 20, size=(5, 2))]
        s = timed_path(path, MODEL, ScheduleSettings())
        pts, ts = np.asarray(s.points), np.asarray(s.times)
        dt = np.diff(ts)
        moving = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        assert np.all(dt >= 0)
        assert np.all(moving[dt == 0] == 0)
        speed = moving[dt > 0] / dt[dt > 0]
        assert speed.max() <= MODEL.max_speed + 1e-9
        assert s.error <= 0.03125 + 1e-12


def test_turn_angles_wrap():
    assert turn_angles([(0, 0), (1, 0), (1, -1)], None) == pytest.approx([0.0, math.pi / 2, 0.0])
    assert turn_angles([(0, 0), (1, 0)], 3 * math.pi / 2 + 0.1)[0] == pytest.approx(math.pi / 2 - 0.1)


def test_breakpoints_of_triangle_profile():
    assert ramp_breakpoints(1.0, 2.0, 1.0, 2) == [pytest.approx(p) for p in [(0.125, 0.5), (0.5, 1.0), (0.875, 1.5)]]


def _world(schedule):
    return world_from_dict({"bounds": [0, 0, 4, 4], "obstacles": [], "schedule": schedule,
                            "robots": [{"id": "a", "start": [1, 1], "goal": [3, 3]}]}, source="w.json")


def test_settings_defaults_and_values():
    assert schedule_settings(_world({})) == ScheduleSettings()
    s = schedule_settings(_world({"margin": 0.1, "priority": "world_order", "ramp_pieces": 0}))
    assert (s.margin, s.priority, s.ramp_pieces) == (0.1, "world_order", 0)
    assert s.allowed_distance(0.3) == pytest.approx(0.7)
    assert ScheduleSettings().window(MODEL) == pytest.approx(0.7)  # (2 x 0.3 m + 0.1 m) / 1 m/s


@pytest.mark.parametrize("schedule, message", [
    ({"margin": -0.1}, "w.json: schedule.margin: must be >= 0, got -0.1"),
    ({"priority": "random"},
     "w.json: schedule.priority: must be one of longest_first, shortest_first, world_order, got 'random'"),
    ({"ramp_pieces": 2.5}, "w.json: schedule.ramp_pieces: must be an integer from 0 to 16, got 2.5"),
    ({"turn_in_place": 1}, "w.json: schedule.turn_in_place: must be true or false, got 1"),
    ({"max_orders": 0}, "w.json: schedule.max_orders: must be an integer >= 1, got 0"),
    ({"improve_iterations": -1}, "w.json: schedule.improve_iterations: must be an integer from 0 to 10000, got -1"),
    ({"improve_iterations": 2.0}, "w.json: schedule.improve_iterations: must be an integer from 0 to 10000, got 2.0"),
    ({"polish_sweeps": -1}, "w.json: schedule.polish_sweeps: must be an integer from 0 to 100, got -1"),
    ({"polish_sweeps": True}, "w.json: schedule.polish_sweeps: must be an integer from 0 to 100, got true"),
    ({"search_weight": 0.9}, "w.json: schedule.search_weight: must be from 1 to 10, got 0.9"),
    ({"search_weight": "fast"}, 'w.json: schedule.search_weight: must be a finite number, got "fast"'),
    ({"speed": 1}, "w.json: schedule.speed: unknown field (allowed: margin, ramp_pieces, turn_in_place, "
                   "turn_tolerance, vertex_window, priority, max_wait, max_orders, max_search_nodes, search_restarts, "
                   "corrections, "
                   "wait_tolerance, improve_iterations, polish_sweeps, search_weight)"),
    ({"max_search_nodes": -1}, "w.json: schedule.max_search_nodes: must be an integer from 0 to 100000, got -1"),
])
def test_bad_settings_name_the_field(schedule, message):
    with pytest.raises(WorldError) as err:
        schedule_settings(_world(schedule))
    assert str(err.value) == message
