"""The adaptive observation (sim.monitor): robots read only at the control steps while nothing can happen to them,
with the same minima, contact reads and arrival times as every step's reads; negative controls (a robot left
unread regardless, or with its move bound taken away) miss the near misses and contacts these tests place
between two control steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sim.monitor as monitor_module
from planner.errors import WorldError
from planner.plan import FleetPlan, RobotPlan
from planner.world import world_from_dict
from sim.config import PhysicsConfig, SimConfig, sim_config_from_dict
from sim.monitor import PARKED_SPEED, Monitor
from sim.monitor_kernel import unwatched
from sim.simulation import simulate

RADIUS = 0.3
#: A 10 m x 10 m room with a 1 m box centred at (5, 5): its faces at x, y = 4.5 and 5.5.
ROOM = {"name": "room", "bounds": [0, 0, 10, 10], "robot": {"radius": RADIUS},
        "obstacles": [{"id": "box", "box": {"center": [5, 5], "size": [1, 1]}}]}
STEPS_PER_CONTROL = PhysicsConfig().steps_per_control
DT = PhysicsConfig().dt


def room(robots):
    return world_from_dict({**ROOM, "robots": robots})


def walk(points, speed=1.0):
    """(steps, 2) positions [m] along the polyline points at speed [m/s], one per physics step (from the step
    after points[0])."""
    out = []
    for a, b in zip(points, points[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        steps = int(round(math.dist(a, b) / (speed * DT)))
        out.extend(a + (b - a) * (k / steps) for k in range(1, steps + 1))
    return np.array(out)


def plans_of(world, paths):
    return [RobotPlan(r.id, tuple(map(tuple, path)), tuple(float(k) for k in range(len(path))), 0.0)
            for r, path in zip(world.robots, paths)]


def every_step():
    return PhysicsConfig(adaptive_observation=False)


def left_unread(monkeypatch, *, bound=None):
    """Negative control: the decision overruled, every robot left unread between control steps (and with
    bound=0.0 also its possible move taken out of the contact gate)."""
    real = monitor_module.next_reads

    def forced(*args):
        moved, allowed, beyond, watch, parked, _ = real(*args)
        args[4][:] = True  # unread
        if bound is not None:
            args[6][:] = bound
        return moved, allowed, beyond & False, np.empty(0, dtype=np.int64), parked, False

    monkeypatch.setattr(monitor_module, "next_reads", forced)


# -- the decision, with hand-checkable numbers ---------------------------------------------------------------

def decide(xy, *, min_gap=(0.0,), min_robot_gap=(np.inf,), places=None, parked=None, bound=1.5):
    """unwatched in ROOM's bounds without obstacles: a move of bound / 30 s = 5 cm per robot; margin 2 cm."""
    xy = np.asarray(xy, float)
    n = len(xy)
    places = np.zeros((0, 2)) if places is None else np.asarray(places, float)
    offsets = np.array([0] + [len(places)] * n)  # every place belongs to robot 0
    return unwatched(xy, (0.0, 0.0, 10.0, 10.0), RADIUS, np.zeros((n, 2)), np.full(n, np.inf), False,
                     np.broadcast_to(np.asarray(min_gap, float), (n,)).copy(),
                     np.broadcast_to(np.asarray(min_robot_gap, float), (n,)).copy(), np.full(n, bound), 1 / 30,
                     0.02, places, offsets, 0.12, np.zeros(n, bool),
                     np.zeros(n, bool) if parked is None else np.asarray(parked), 1e-9).tolist()


def test_a_robot_is_left_unread_only_where_its_move_cannot_reach_anything():
    # walls: the gap 0.3 - 0.3 = 0 ... at x = 0.38 the wall gap is 0.08: 8 cm - 5 cm = 3 cm > margin 2 cm
    assert decide([(0.38, 5.0)]) == [True]
    assert decide([(0.36, 5.0)]) == [False]  # 6 cm - 5 cm = 1 cm: could come within the margin
    # its minimum so far: a gap of 1 m, 5 cm of it possibly gone, stays above a minimum of 0.94 m, not of 0.96 m
    assert decide([(1.3, 5.0)], min_gap=0.94) == [True]
    assert decide([(1.3, 5.0)], min_gap=0.96) == [False]
    # a place of its path within reach (0.12 m + its 5 cm): 0.18 m away no, 0.16 m away yes
    assert decide([(5.0, 2.0)], places=[(5.18, 2.0)]) == [True]
    assert decide([(5.0, 2.0)], places=[(5.16, 2.0)]) == [False]
    # two robots: both may move 5 cm; a gap of 1.0 m against minima of 0.85 m and 0.91 m (the larger counts)
    pair = [(3.0, 5.0), (4.6, 5.0)]
    assert decide(pair, min_robot_gap=(0.85, 0.85)) == [True, True]
    assert decide(pair, min_robot_gap=(0.85, 0.91)) == [False, False]
    # a parked robot keeps no minimum of its own (its neighbour's counts) but keeps the margin
    assert decide(pair, min_robot_gap=(0.91, 0.85), parked=[True, False]) == [True, True]
    assert decide([(0.36, 5.0)], parked=[True], bound=PARKED_SPEED) == [True]  # 6 cm - 0.3 mm


# -- minima, contact reads and arrivals between two control steps ---------------------------------------------

def near_miss_of_the_box():
    """One robot from (5, 2) up to 2 cm below the box and back at 1 m/s after a 3-step wait: the closest approach
    on step 526, between two control steps."""
    world = room([{"id": "a", "start": [5, 2], "goal": [9, 2]}])
    there = walk([(5.0, 2.0), (5.0, 4.18)])
    xy = np.concatenate([np.tile([5.0, 2.0], (3, 1)), there, there[-2::-1]])[:, None, :]
    return world, plans_of(world, [[(5.0, 2.0), (9.0, 2.0)]]), xy


def test_a_near_miss_between_control_steps_gives_the_same_minimum_and_contact_reads(fed_monitor):
    world, plans, xy = near_miss_of_the_box()
    closest = int(np.argmax(xy[:, 0, 1])) + 1
    assert closest % STEPS_PER_CONTROL != 0  # the closest approach lies between two control steps
    exact, exact_read = fed_monitor(world, xy, plans=plans, config=every_step())
    adaptive, read = fed_monitor(world, xy, plans=plans)
    assert exact.min_obstacle_gap[0] == pytest.approx(0.02, abs=1e-9)
    assert adaptive.min_obstacle_gap.tolist() == exact.min_obstacle_gap.tolist()
    assert read == exact_read and len(read) > 0
    # driving at the box every step sets a new minimum: read every step; back from it, mostly unread
    assert adaptive.reads < 0.7 * exact.reads
    assert adaptive.distance[0] == pytest.approx(exact.distance[0], abs=1e-9)  # a straight walk: chords are exact


def test_negative_control_a_robot_left_unread_regardless_misses_the_near_miss(monkeypatch, fed_monitor):
    world, plans, xy = near_miss_of_the_box()
    exact, _ = fed_monitor(world, xy, plans=plans, config=every_step())
    left_unread(monkeypatch)
    blind, _ = fed_monitor(world, xy, plans=plans)
    assert blind.min_obstacle_gap[0] > exact.min_obstacle_gap[0] + 0.005  # the closest approach fell between reads


def touching_the_box():
    """One robot from (5, 2) into contact with the box (gap 0 at y = 4.2) and back after a 3-step wait: the
    steps within the contact margin lie around step 531, between control steps."""
    world = room([{"id": "a", "start": [5, 2], "goal": [9, 2]}])
    there = walk([(5.0, 2.0), (5.0, 4.2)])
    xy = np.concatenate([np.tile([5.0, 2.0], (3, 1)), there, there[-2::-1]])[:, None, :]
    gap = 4.5 - xy[:, 0, 1] - RADIUS
    within = set(np.flatnonzero(gap <= PhysicsConfig().contact_check_margin + 1e-12).tolist())
    return world, plans_of(world, [[(5.0, 2.0), (9.0, 2.0)]]), xy, within


def test_contacts_are_read_on_every_step_within_the_margin_even_when_unread(fed_monitor):
    """The contact gate counts an unread robot's possible move: even left unread regardless, every step within
    the margin is read; with that move taken away too (bound 0), steps within the margin go unread."""
    world, plans, xy, within = touching_the_box()
    assert len(within) >= 8
    assert within <= set(fed_monitor(world, xy, plans=plans)[1])
    with pytest.MonkeyPatch.context() as mp:
        left_unread(mp)
        assert within <= set(fed_monitor(world, xy, plans=plans)[1])
    with pytest.MonkeyPatch.context() as mp:
        left_unread(mp, bound=0.0)
        assert not within <= set(fed_monitor(world, xy, plans=plans)[1])


def two_robots_passing():
    """Two robots head on along y = 3, to a gap of 1 cm and back, the closest approach between control steps."""
    world = room([{"id": "a", "start": [2, 3], "goal": [2, 8]}, {"id": "b", "start": [8, 3], "goal": [8, 8]}])
    a, b = walk([(2.0, 3.0), (4.695, 3.0)]), walk([(8.0, 3.0), (5.305, 3.0)])
    k = min(len(a), len(b))
    xy = np.stack([a[:k], b[:k]], axis=1)
    xy = np.concatenate([np.tile(xy[:1], (3, 1, 1)), xy, xy[-2::-1]])
    return world, plans_of(world, [[(2.0, 3.0), (2.0, 8.0)], [(8.0, 3.0), (8.0, 8.0)]]), xy


def test_two_robots_passing_between_control_steps_keep_their_exact_minimum(monkeypatch, fed_monitor):
    world, plans, xy = two_robots_passing()
    exact, _ = fed_monitor(world, xy, plans=plans, config=every_step())
    adaptive, _ = fed_monitor(world, xy, plans=plans)
    assert exact.min_robot_gap[0] == pytest.approx(0.01, abs=0.005)
    assert adaptive.min_robot_gap.tolist() == exact.min_robot_gap.tolist()
    assert adaptive.reads < 0.8 * exact.reads  # read every step on the way in (new minima), less on the way back
    left_unread(monkeypatch)  # negative control
    assert fed_monitor(world, xy, plans=plans)[0].min_robot_gap[0] > exact.min_robot_gap[0] + 0.005


def through_a_vertex():
    """A robot driving straight through the middle vertex (5, 2) of its path at 1 m/s, then resting on its goal."""
    world = room([{"id": "a", "start": [1, 2], "goal": [9, 2]}])
    xy = walk([(1.0, 2.0), (9.0, 2.0)])
    xy = np.concatenate([np.tile([1.0, 2.0], (5, 1)), xy, np.tile([9.0, 2.0], (960, 1))])[:, None, :]
    return world, plans_of(world, [[(1.0, 2.0), (5.0, 2.0), (9.0, 2.0)]]), xy


def test_vertex_times_and_the_arrival_are_those_of_every_step(monkeypatch, fed_monitor):
    world, plans, xy = through_a_vertex()
    exact, _ = fed_monitor(world, xy, plans=plans, config=every_step())
    adaptive, _ = fed_monitor(world, xy, plans=plans)
    want = exact.arrivals.finish()
    assert want[0].vertex_times_s[1] == pytest.approx(4.0 + 5 * DT, abs=DT)
    assert want[0].arrival_time_s is not None
    assert adaptive.arrivals.finish() == want
    assert adaptive.reads < 0.5 * exact.reads  # the drive between the vertices and the rest on the goal
    left_unread(monkeypatch)  # negative control: the passage is timed at a control step instead
    assert fed_monitor(world, xy, plans=plans)[0].arrivals.finish()[0].vertex_times_s[1] != want[0].vertex_times_s[1]


def test_a_parked_robot_that_moves_again_fails_the_bound_check(fed_monitor):
    """Parked on its goal and left unread, the robot is pushed 1 cm within one control period: the read at the
    next control step finds it farther than the parked bound allows (PARKED_SPEED x 1/30 s = 0.33 mm)."""
    world, plans, xy = through_a_vertex()
    calm, _ = fed_monitor(world, xy, plans=plans)
    assert calm.exceeded == []
    pushed = xy.copy()
    pushed[-20:, 0, 0] += 0.01
    monitor, _ = fed_monitor(world, pushed, plans=plans)
    (first, *_) = monitor.exceeded
    assert first.robot == "a" and first.moved_m == pytest.approx(0.01, abs=1e-6)
    assert first.bound_m == pytest.approx(PARKED_SPEED / 30)


def test_a_robot_resting_short_of_its_goal_is_parked_only_once_its_controller_has_finished(fed_monitor):
    """Held (by the execution layer) 4 cm short of its goal, inside the goal's disc, for 3 s, the robot then drives
    the last 4 cm at 0.1 m/s (3.3 mm per control period, ten times the parked bound). While its controller has
    not finished it is never taken as parked, so no bound is exceeded; the control, the same walk with the
    controller taken as finished (the rule before: resting on the goal was enough), is parked and fails the check."""
    world = room([{"id": "a", "start": [1, 2], "goal": [9, 2]}])
    plans = plans_of(world, [[(1.0, 2.0), (8.96, 2.0), (9.0, 2.0)]])
    xy = np.concatenate([np.tile([1.0, 2.0], (5, 1)), walk([(1.0, 2.0), (8.96, 2.0)]), np.tile([8.96, 2.0], (720, 1)),
                         walk([(8.96, 2.0), (9.0, 2.0)], speed=0.1), np.tile([9.0, 2.0], (240, 1))])[:, None, :]
    held, _ = fed_monitor(world, xy, plans=plans, finished=np.zeros(1, dtype=bool))
    assert held.exceeded == []
    assert held.arrivals.finish()[0].arrival_time_s is not None
    taken_as_finished, _ = fed_monitor(world, xy, plans=plans, finished=np.ones(1, dtype=bool))
    (first, *_) = taken_as_finished.exceeded
    assert first.robot == "a" and first.moved_m > 5 * first.bound_m
    assert first.bound_m == pytest.approx(PARKED_SPEED / 30)


# -- the config fields ----------------------------------------------------------------------------------------

def test_observation_fields_are_checked():
    assert SimConfig().physics.adaptive_observation is True
    assert SimConfig().physics.observation_speed_factor == 1.5
    cfg = sim_config_from_dict({"adaptive_observation": False, "observation_speed_factor": 2})
    assert (cfg.physics.adaptive_observation, cfg.physics.observation_speed_factor) == (False, 2)
    for section, message in (({"adaptive_observation": 1}, "must be true or false, got 1"),
                             ({"adaptive_observation": "yes"}, "must be true or false, got 'yes'"),
                             ({"observation_speed_factor": 0.9}, "must be >= 1, got 0.9"),
                             ({"observation_speed_factor": None}, "must be a finite number")):
        with pytest.raises(WorldError) as err:
            sim_config_from_dict(section, source="w.json")
        field = next(iter(section))
        assert err.value.where == f"sim.{field}" and err.value.source == "w.json"
        assert message in str(err.value)


# -- in physics ------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_a_robot_faster_than_the_bound_fails_the_run(monkeypatch):
    """Negative control of the bound itself: a speed floor of 0.2 m/s for a robot driving at 1 m/s lets it be left
    unread, and the next control step's read finds it beyond its bound: the run fails, saying why."""
    world = room([{"id": "r", "start": [1, 2], "goal": [9, 2]}])
    plan_path = ((1.0, 2.0), (9.0, 2.0))
    plan = FleetPlan("room", "test", (RobotPlan("r", plan_path, (0.0, 9.0), 8.0, 0.0),))
    assert simulate(world, plan).passed
    real = Monitor.__init__

    def slow_floor(self, *args, **kwargs):
        real(self, *args, **{**kwargs, "max_speed": 0.2})

    monkeypatch.setattr(Monitor, "__init__", slow_floor)
    result = simulate(world, plan, config=SimConfig().with_changes(observation_speed_factor=1.0))
    assert not result.passed
    assert any("more than the adaptive observation's bound" in f for f in result.failures), result.failures
