"""Arrival tracking with hand-checkable numbers: places, vertex times, waits, goals not reached, sharp turns.

The samples go through Arrivals.step, the same fleet path the simulator feeds every physics step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.plan import RobotPlan
from sim.arrivals import Arrivals, vertex_groups, vertex_times

DT = 1.0 / 240.0


def track(path, times, samples):
    """One robot's Arrival from samples (t, x, y), with speeds from the differences (vertex tolerance 0.1 m,
    radius 0.3 m)."""
    arrivals = Arrivals([RobotPlan("r", tuple(path), tuple(times), 0.0)], tolerance=0.1, radius=0.3)
    last = None
    for t, x, y in samples:
        speed = 0.0 if last is None else math.dist((x, y), last[1:]) / (t - last[0])
        arrivals.step(t, np.array([[x, y]], dtype=float), np.array([speed]))
        last = (t, x, y)
    (arrival,) = arrivals.finish()
    return arrival


def straight_motion(t0, t1, x0, x1, y=0.0):
    n = int(round((t1 - t0) / DT))
    return [(t0 + k * DT, x0 + (x1 - x0) * k / n, y) for k in range(1, n + 1)]


def rest(t0, t1, x, y=0.0):
    n = int(round((t1 - t0) / DT))
    return [(t0 + k * DT, x, y) for k in range(1, n + 1)]


def test_groups_and_vertex_times():
    assert vertex_groups([(0, 0), (0, 0), (1, 0), (2, 0), (2, 0), (2, 0)], merge=0.02) == [[0, 1], [2], [3, 4, 5]]
    # start left at 0.5 (planned 1.0), pass-through at 2.0, goal arrival 3.1 (planned 3.0)
    assert vertex_times([0.0, 1.0, 2.0, 3.0, 3.5], [[0, 1], [2], [3, 4]], [0.0, 2.0, 3.1], [0.5, 2.0, None]) == \
        [0.0, 0.5, 2.0, 3.1, 3.5]


def test_arrivals_at_constant_speed_are_exact():
    # 1 m/s along x: pass (1, 0) at t = 1 s, rest at (2, 0) from t = 2 s
    arrival = track([(0, 0), (1, 0), (2, 0)], [0.0, 1.0, 2.0],
                    [(0.0, 0.0, 0.0)] + straight_motion(0.0, 2.0, 0.0, 2.0) + rest(2.0, 3.0, 2.0))
    times = arrival.vertex_times_s
    assert times[0] == pytest.approx(0.0)            # left the start at once
    assert times[1] == pytest.approx(1.0, abs=DT)    # closest approach to (1, 0)
    assert times[2] == pytest.approx(2.0 + DT, abs=DT)  # first sample at rest
    assert arrival.reached_goal and arrival.arrival_time_s == times[2]
    assert arrival.max_deviation_s == pytest.approx(0.0, abs=2 * DT)


def test_a_wait_is_measured_at_arrival_and_departure():
    # plan: at (1, 0) from 1 s to 4 s; robot: arrives at 1.5 s, leaves at 3.0 s (early: deviation 1.0 s)
    samples = [(0.0, 0.0, 0.0)] + rest(0.0, 0.5, 0.0) + straight_motion(0.5, 1.5, 0.0, 1.0) + rest(1.5, 3.0, 1.0) \
        + straight_motion(3.0, 4.0, 1.0, 2.0) + rest(4.0, 5.0, 2.0)
    arrival = track([(0, 0), (1, 0), (1, 0), (2, 0)], [0.0, 1.0, 4.0, 5.0], samples)
    times = arrival.vertex_times_s
    assert times[0] == pytest.approx(0.5, abs=DT)
    assert times[1] == pytest.approx(1.5, abs=2 * DT)
    assert times[2] == pytest.approx(3.0, abs=2 * DT)
    assert arrival.max_deviation_s == pytest.approx(1.0, abs=2 * DT)


def test_a_robot_held_at_rest_on_the_edge_of_a_wait_place_does_not_leave_it_by_a_millimetre():
    """Held 9.8 cm short of a wait place (the execution layer's hold point), the robot comes to rest in its
    0.1 m disc, is pushed 3 mm back out of it by station keeping, then moves up to the place, waits there and
    leaves at its planned 3 s: it left at 3 s, not when the push took it 2 mm beyond the disc."""
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 0.902, 0.0, 0.902) + rest(0.902, 1.5, 0.902)
    samples += straight_motion(1.5, 1.6, 0.902, 0.899) + rest(1.6, 2.0, 0.899)
    samples += straight_motion(2.0, 2.1, 0.899, 1.0) + rest(2.1, 3.0, 1.0)
    samples += straight_motion(3.0, 4.0, 1.0, 2.0) + rest(4.0, 5.0, 2.0)
    arrival = track([(0, 0), (1, 0), (1, 0), (2, 0)], [0.0, 1.0, 3.0, 4.0], samples)
    times = arrival.vertex_times_s
    assert times[1] == pytest.approx(0.902 + DT, abs=2 * DT)  # came to rest inside the disc
    assert times[2] == pytest.approx(3.0, abs=2 * DT)  # and left it at 3 s (before: at 1.5 s, 1.5 s early)
    # Negative control: pushed 2.1 cm beyond the disc (farther than the margin), then driving off to the next
    # place (1, 1) without coming back into the disc, is leaving when it last rested there.
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 0.902, 0.0, 0.902) + rest(0.902, 1.5, 0.902)
    samples += straight_motion(1.5, 1.6, 0.902, 0.879) + rest(1.6, 2.0, 0.879)
    samples += [(2.0 + k * DT, 0.879 + 0.121 * k / 240, k / 240) for k in range(1, 241)] + rest(3.0, 4.0, 1.0, 1.0)
    left = track([(0, 0), (1, 0), (1, 0), (1, 1)], [0.0, 1.0, 3.0, 4.0], samples)
    assert left.vertex_times_s[2] == pytest.approx(1.5, abs=2 * DT)


def test_a_robot_pushed_back_out_of_a_wait_place_before_getting_there_has_not_left_it():
    """Held 12.5 cm short of a wait place A = (1, 0), the robot overshoots its hold point 2.7 cm into A's 0.1 m
    disc, stops there for an instant (the reversal) and is pushed back to 12.4 cm out, beyond the disc and its
    margin, by station keeping; released at 2 s, it drives into A, waits, and leaves at its planned 3 s. It has
    not left A at 1 s: the visit resumes when it comes back in (the generated 100-robot fleet's r28 and r60
    were judged 1.66 s and 1.49 s early that way)."""
    path, times = [(0, 0), (1, 0), (1, 0), (2, 0)], [0.0, 1.0, 3.0, 4.0]
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 0.9, 0.0, 0.902) + rest(0.9, 0.91, 0.902)
    samples += straight_motion(0.91, 1.0, 0.902, 0.876) + rest(1.0, 2.0, 0.876)
    samples += straight_motion(2.0, 2.2, 0.876, 1.0) + rest(2.2, 3.0, 1.0)
    samples += straight_motion(3.0, 4.0, 1.0, 2.0) + rest(4.0, 5.0, 2.0)
    arrival = track(path, times, samples)
    assert arrival.vertex_times_s[1] == pytest.approx(0.9 + DT, abs=2 * DT)  # at rest in A's disc
    assert arrival.vertex_times_s[2] == pytest.approx(3.0, abs=2 * DT)  # and left A at 3 s (before: at 0.91 s)
    assert arrival.reached_goal and arrival.max_deviation_s < 0.15
    # Negative control: had it not come back into A's disc (driving off to (1, 1) from where it was pushed to),
    # it left A at 0.91 s, when it last rested there.
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 0.9, 0.0, 0.902) + rest(0.9, 0.91, 0.902)
    samples += straight_motion(0.91, 1.0, 0.902, 0.876) + rest(1.0, 2.0, 0.876)
    samples += [(2.0 + k * DT, 0.876 + 0.124 * k / 240, k / 240) for k in range(1, 241)] + rest(3.0, 4.0, 1.0, 1.0)
    left = track([(0, 0), (1, 0), (1, 0), (1, 1)], times, samples)
    assert left.vertex_times_s[2] == pytest.approx(0.91, abs=2 * DT)


def test_a_robot_pushed_back_toward_a_next_place_along_a_sharp_turn_has_not_left_a_wait_place():
    """Held at H = (0.875, 0), 12.5 cm short of a wait place A = (1, 0) whose next place N = (0.894, 0.066) lies
    back along a sharp turn, 6.9 cm from H: the robot overshoots 2.5 cm into A's disc, stops for an instant as
    it reverses and is pushed back to 11.9 cm out (inside the leave margin), moving toward N, whose disc it
    is in; released at 2 s, it drives into A, waits and leaves for N at its planned 3 s. It left A at 3 s: a
    stop place is handed on only after the robot rested at it (the generated 100-robot fleet's r81, seed 1,
    was judged 2.3 s early when the push-back took the visit to N)."""
    path = [(0, 0), (0.875, 0), (1, 0), (1, 0), (0.894, 0.066), (0.0, 1.0)]
    times = [0.0, 0.875, 1.0, 3.0, 3.3, 4.6]
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 0.9, 0.0, 0.9006) + rest(0.9, 0.905, 0.9006)
    samples += straight_motion(0.905, 1.2, 0.9006, 0.8806) + rest(1.2, 2.0, 0.8806)
    samples += straight_motion(2.0, 2.2, 0.8806, 1.0) + rest(2.2, 3.0, 1.0)
    samples += [(3.0 + k * DT, 1.0 - 0.106 * k / 72, 0.066 * k / 72) for k in range(1, 73)]
    samples += [(3.3 + k * DT, 0.894 * (1 - k / 312), 0.066 + 0.934 * k / 312) for k in range(1, 313)]
    samples += rest(4.6, 5.5, 0.0, 1.0)
    arrival = track(path, times, samples)
    assert arrival.vertex_times_s[3] == pytest.approx(3.0, abs=2 * DT)  # left A at 3 s (before: at 0.9 s)
    assert arrival.vertex_times_s[4] == pytest.approx(3.3, abs=0.05)  # and N passed on the way
    assert arrival.reached_goal and arrival.max_deviation_s < 0.15
    # Negative control: resting at A itself and leaving for N at 1.5 s, early, is read as leaving at 1.5 s.
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 1.0, 0.0, 1.0) + rest(1.0, 1.5, 1.0)
    samples += [(1.5 + k * DT, 1.0 - 0.106 * k / 72, 0.066 * k / 72) for k in range(1, 73)]
    samples += [(1.8 + k * DT, 0.894 * (1 - k / 312), 0.066 + 0.934 * k / 312) for k in range(1, 313)]
    samples += rest(3.1, 4.0, 0.0, 1.0)
    early = track(path, times, samples)
    assert early.vertex_times_s[3] == pytest.approx(1.5, abs=2 * DT)


def test_the_ramp_points_of_a_short_move_are_driven_through_not_stopped_at():
    """A 4.9 cm move from the start as the plan times it: ramp points 6, 18, 18 and 6 mm apart, then a wait at
    its end until 2.14 s and on, turning back, 12.5 cm to (0.0156, -0.121). The robot stops 1.3 cm short of
    the wait (the controller's precision), waits and leaves on time. The ramp points are driven through, not
    stop places 2.4 cm apart: taken for a stay, the ramp point it stopped nearer held the visit until the
    robot drove off, the wait was never reached and every place after it was lost (the generated 100-robot
    fleet's r30 was judged 14.6 s off its plan that way)."""
    path = [(0.0, 0.0), (0.0061, 0.0), (0.0243, 0.0), (0.0425, 0.0), (0.0486, 0.0), (0.0486, 0.0), (0.0156, -0.121),
            (0.0156, -1.0)]
    times = [0.0, 0.11, 0.221, 0.331, 0.441, 2.14, 2.64, 4.0]
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 0.4, 0.0, 0.0356) + rest(0.4, 2.14, 0.0356)
    samples += [(2.14 + k * DT, 0.0356 - 0.02 * k / 120, -0.121 * k / 120) for k in range(1, 121)]
    samples += [(2.64 + k * DT, 0.0156, -0.121 - 0.879 * k / 326) for k in range(1, 327)]
    samples += rest(4.0, 5.0, 0.0156, -1.0)
    arrival = track(path, times, samples)
    assert all(t is not None for t in arrival.vertex_times_s)
    assert arrival.vertex_times_s[5] == pytest.approx(2.14, abs=2 * DT)  # left the wait on time
    assert arrival.reached_goal and arrival.max_deviation_s < 0.2

def test_never_reaching_the_goal_is_reported():
    arrival = track([(0, 0), (5, 0)], [0.0, 5.0], [(0.0, 0.0, 0.0)] + straight_motion(0.0, 2.0, 0.0, 2.0))
    assert not arrival.reached_goal
    assert arrival.vertex_times_s[1] is None


def test_driving_over_the_goal_without_stopping_is_not_arriving():
    arrival = track([(0, 0), (1, 0)], [0.0, 1.0], [(0.0, 0.0, 0.0)] + straight_motion(0.0, 3.0, 0.0, 3.0))
    assert not arrival.reached_goal


def test_a_stop_place_is_not_left_for_a_next_place_lying_back_along_a_sharp_turn():
    # wait at (1, 0) from 1 s to 3 s, then turn back toward (0.93, 0.03), 7.6 cm away (inside the 0.1 m disc)
    path = [(0, 0), (1, 0), (1, 0), (0.93, 0.03), (0.0, 0.5)]
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 1.0, 0.0, 1.0) + rest(1.0, 3.0, 1.0)
    n = 24  # 0.1 s back to (0.93, 0.03)
    samples += [(3.0 + k * DT, 1.0 - 0.07 * k / n, 0.03 * k / n) for k in range(1, n + 1)]
    samples += [(3.1 + k * DT, 0.93 - 0.93 * k / 240, 0.03 + 0.47 * k / 240) for k in range(1, 241)]
    samples += rest(4.1, 5.0, 0.0, 0.5)
    arrival = track(path, [0.0, 1.0, 3.0, 3.1, 4.1], samples)
    times = arrival.vertex_times_s
    assert times[1] == pytest.approx(1.0, abs=2 * DT)  # arrived at rest
    assert times[2] == pytest.approx(3.0, abs=2 * DT)  # left when it started off again
    assert arrival.reached_goal and arrival.max_deviation_s < 0.05


def test_a_next_place_whose_disc_the_way_in_crosses_does_not_take_a_wait_place_visit():
    """Wait at A = (1, 0) from 1 s to 3 s, then 12 cm on to B = (1, 0.12) (the two discs overlap). Held at rest
    on the edge of A's disc, 9.9 cm out at (0.93, 0.07), where B is nearer (8.6 cm), the robot then drives on
    into A, waits, and leaves for B at 3 s: A was left at 3 s and B passed at 3.3 s, not both at 1.5 s when it
    moved on from the edge (the generated 100-robot fleet's r77 was judged 3.9 s early that way)."""
    path = [(0.5, 0.5), (1.0, 0.0), (1.0, 0.0), (1.0, 0.12), (1.0, 1.0)]
    samples = [(0.0, 0.5, 0.5)]
    samples += [(k * DT, 0.5 + 0.43 * k / 216, 0.5 - 0.43 * k / 216) for k in range(1, 217)]  # in 0.9 s
    samples += rest(0.9, 1.5, 0.93, 0.07)
    samples += [(1.5 + k * DT, 0.93 + 0.07 * k / 24, 0.07 - 0.07 * k / 24) for k in range(1, 25)]  # into A
    samples += rest(1.6, 3.0, 1.0, 0.0)
    samples += [(3.0 + k * DT, 1.0, 0.12 * k / 72) for k in range(1, 73)]  # to B in 0.3 s
    samples += [(3.3 + k * DT, 1.0, 0.12 + 0.88 * k / 240) for k in range(1, 241)]
    samples += rest(4.3, 5.0, 1.0, 1.0)
    arrival = track(path, [0.0, 1.0, 3.0, 3.3, 4.3], samples)
    times = arrival.vertex_times_s
    assert times[1] == pytest.approx(0.9, abs=2 * DT)  # at rest in A's disc (held at its edge)
    assert times[2] == pytest.approx(3.0, abs=2 * DT)  # left A when it drove off to B
    assert times[3] == pytest.approx(3.3, abs=0.05)  # B passed on the way out
    assert arrival.reached_goal and arrival.max_deviation_s < 0.15


def test_a_fleet_is_tracked_robot_by_robot():
    """Two robots fed together measure exactly what each measures alone; the fleet has arrived once both rest."""
    a = ([(0, 0), (1, 0), (2, 0)], [0.0, 1.0, 2.0],
         [(0.0, 0.0, 0.0)] + straight_motion(0.0, 2.0, 0.0, 2.0) + rest(2.0, 3.5, 2.0))
    b_moves = [(0.0, 0.0, 1.0)] + straight_motion(0.0, 1.0, 0.0, 1.0, 1.0) + rest(1.0, 2.0, 1.0, 1.0) \
        + straight_motion(2.0, 3.0, 1.0, 2.0, 1.0) + rest(3.0, 3.5, 2.0, 1.0)
    b = ([(0, 1), (1, 1), (1, 1), (2, 1)], [0.0, 1.0, 2.0, 3.0],
         [(ta, x, y) for (ta, _, _), (_, x, y) in zip(a[2], b_moves)])  # the fleet shares one clock
    plans = [RobotPlan(rid, tuple(path), tuple(times), 0.0) for rid, (path, times, _) in zip("ab", (a, b))]
    fleet = Arrivals(plans, tolerance=0.1, radius=0.3)
    last = None
    first_all = None
    for sa, sb in zip(a[2], b[2]):
        t = sa[0]
        before = last or (sa, sb)
        speeds = [0.0 if last is None else math.dist(now[1:], then[1:]) / (t - then[0])
                  for now, then in zip((sa, sb), before)]
        fleet.step(t, np.array([sa[1:], sb[1:]], dtype=float), np.array(speeds))
        if first_all is None and fleet.all_reached_goal():
            first_all = t
        last = (sa, sb)
    alone = (track(*a), track(*b))
    assert fleet.finish() == alone
    assert alone[0].arrival_time_s < alone[1].arrival_time_s == first_all  # all arrived when the later one did


def test_a_robot_resting_on_its_goal_has_arrived_whatever_happened_before():
    """The path's middle vertex (5, 3) is never come near (the robot drives straight to the goal): the place
    sequence is stuck there, but the robot rests on its goal from t = 10 s, so it has arrived then."""
    path, times = [(0.0, 0.0), (5.0, 3.0), (10.0, 0.0)], [0.0, 5.0, 10.0]
    samples = straight_motion(0.0, 10.0, 0.0, 10.0) + rest(10.0, 12.0, 10.0)
    arrival = track(path, times, samples)
    assert arrival.reached_goal and arrival.arrival_time_s == pytest.approx(10.0 + DT)
    assert arrival.vertex_times_s[1] is None  # the vertex itself stays unreached: nothing is invented
    # negative control: stopping 0.2 m short of the goal (outside its 0.1 m disc) is not arriving
    short = straight_motion(0.0, 10.0, 0.0, 9.8) + rest(10.0, 12.0, 9.8)
    assert not track(path, times, short).reached_goal


def test_a_plan_ending_in_a_4_cm_leg_after_a_turn_is_reached():
    """Turn in place at (5, 0), then 4 cm north to the goal: the robot rests at the corner, then on the goal."""
    path = [(0.0, 0.0), (5.0, 0.0), (5.0, 0.0), (5.0, 0.04)]
    times = [0.0, 5.0, 5.8, 6.2]
    samples = straight_motion(0.0, 5.0, 0.0, 5.0) + rest(5.0, 5.8, 5.0)
    samples += [(5.8 + k * DT, 5.0, 0.04 * k / 96) for k in range(1, 97)] + rest(6.2, 8.0, 5.0, 0.04)
    arrival = track(path, times, samples)
    assert arrival.reached_goal
    assert arrival.arrival_time_s == pytest.approx(6.2 + DT, abs=0.02)
    assert arrival.max_deviation_s < 0.05


def test_a_stop_inside_the_goal_disc_is_not_the_arrival():
    """The plan turns in place at (5, 0) and ends 4 cm on, with ramp breakpoints between (as timed_path makes
    them): the turn happens inside the goal's 0.1 m disc, yet the arrival is when the robot rests on the goal."""
    path = [(0.0, 0.0), (5.0, 0.0), (5.0, 0.0), (5.004, 0.0), (5.014, 0.0), (5.025, 0.0), (5.04, 0.0)]
    times = [0.0, 5.0, 5.9, 6.0, 6.1, 6.2, 6.3]
    samples = straight_motion(0.0, 5.0, 0.0, 5.0) + rest(5.0, 5.9, 5.0)
    samples += straight_motion(5.9, 6.3, 5.0, 5.04) + rest(6.3, 8.0, 5.04)
    arrival = track(path, times, samples)
    assert arrival.arrival_time_s == pytest.approx(6.3 + DT, abs=0.02)
    # the ramp breakpoints inside the corner's 2 cm place are read at its departure, 5.9 s: 0.2 s off at worst
    assert arrival.max_deviation_s == pytest.approx(0.2)
