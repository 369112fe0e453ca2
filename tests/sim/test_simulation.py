"""Physics runs: shipped worlds pass, the checks catch contacts and missing waits, runs are deterministic."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

import sim.scene
from planner import load_world
from planner.fleet import plan_fleet
from planner.fleet.schedule import ScheduleSettings, timed_path
from planner.plan import FleetPlan, RobotPlan
from planner.world import world_from_dict
from sim.config import SimConfig
from sim.robot import FleetDrive
from sim.simulation import simulate

WORLDS = sorted(Path(__file__).resolve().parents[2].glob("worlds/*.json"))
assert len(WORLDS) >= 10, "the shipped worlds were not found: tests over them would silently vanish"
TOLERANCE = SimConfig().physics.arrival_tolerance_s
#: Two robots whose straight paths cross at (5, 5).
CROSSING = [{"id": "a", "start": [1, 5], "goal": [9, 5]}, {"id": "b", "start": [5, 1], "goal": [5, 9]}]


def small_world(obstacles=(), robots=None, **extra):
    data = {"name": "small", "bounds": [0, 0, 10, 10], "obstacles": list(obstacles),
            "robots": robots or [{"id": "r", "start": [1, 5], "goal": [9, 5]}]}
    data.update(extra)
    return world_from_dict(data)


def timed_plan(world, paths, *, algorithm="test"):
    """Plans built by hand from paths with the planner's own timing (no conflict resolution)."""
    robots = []
    for task, path in zip(world.robots, paths):
        s = timed_path(path, world.robot, ScheduleSettings(), start_heading=task.start_heading)
        length = sum(math.dist(a, b) for a, b in zip(path, path[1:]))
        robots.append(RobotPlan(task.id, s.points, s.times, length, task.start_heading))
    return FleetPlan(world.name, algorithm, tuple(robots))


@pytest.mark.slow
@pytest.mark.parametrize("path", WORLDS, ids=[p.stem for p in WORLDS])
def test_every_shipped_world_runs_clean_under_adg_and_open_alike(path):
    """adg (the default) passes with 0 contacts; open execution (no coordination) gives the same verdict and
    nearly the same arrival times when nothing goes wrong."""
    world = load_world(path)
    plan = plan_fleet(world)
    result = simulate(world, plan)
    assert result.execution == "adg" and result.graph is not None
    assert result.robot_obstacle_contacts == 0, result.contact_events
    assert result.robot_robot_contacts == 0, result.contact_events
    for r in result.robots:
        assert r.reached, r.id
        assert r.max_arrival_deviation_s <= TOLERANCE, r.id
        assert r.min_obstacle_clearance_m >= -0.001, r.id  # at most solver-level (< 1 mm) penetration
    assert result.passed, result.failures
    baseline = simulate(world, plan, config=SimConfig().with_changes(execution="open", **_sim(world)))
    assert baseline.passed == result.passed, baseline.failures
    for a, b in zip(result.robots, baseline.robots):
        assert abs(a.arrival_time_s - b.arrival_time_s) <= 1.0, a.id


def _sim(world) -> dict:
    return {k: v for k, v in world.sim.items() if k != "execution"}


@pytest.mark.slow
def test_single_robot_straight_line_measured_in_physics(monkeypatch):
    world = small_world()
    plan = timed_plan(world, [[(1.0, 5.0), (9.0, 5.0)]])
    wheel = []
    drive = FleetDrive.__call__

    def recording(self, left, right):  # at every control step, before the new wheel targets
        wheel.extend(abs(w) for robot in self.robots for w in robot.wheel_speeds())  # measured, not commanded
        drive(self, left, right)

    monkeypatch.setattr(FleetDrive, "__call__", recording)
    result = simulate(world, plan)
    r = result.robots[0]
    assert result.passed, result.failures
    assert plan.robots[0].arrival_time == pytest.approx(9.0)  # 1 s up, 7 s at 1 m/s, 1 s down
    assert r.arrival_time_s == pytest.approx(9.0, abs=0.2)
    assert r.distance_travelled_m == pytest.approx(8.0, abs=0.03)
    assert r.min_obstacle_clearance_m == pytest.approx(1.0 - 0.3, abs=0.01)  # start and goal 1 m from a wall
    assert r.min_robot_clearance_m is None
    assert max(wheel) <= world.robot.max_wheel_speed * 1.01


@pytest.mark.slow
def test_l_turn_and_curve_in_physics():
    world = small_world(robots=[{"id": "l", "start": [1, 1], "goal": [8, 8], "start_heading": 0.0},
                                {"id": "c", "start": [5, 2], "goal": [5, 8], "start_heading": 0.0}])
    curve = [(5.0 + 3.0 * math.sin(a), 5.0 - 3.0 * math.cos(a)) for a in [k * math.pi / 30 for k in range(31)]]
    plan = timed_plan(world, [[(1.0, 1.0), (8.0, 1.0), (8.0, 8.0)], curve])
    result = simulate(world, plan)
    assert result.robot_robot_contacts == 0 and result.robot_obstacle_contacts == 0
    for r in result.robots:
        assert r.reached and r.max_arrival_deviation_s <= TOLERANCE, (r.id, r.max_arrival_deviation_s)
    assert result.robots[0].distance_travelled_m == pytest.approx(14.0, abs=0.05)
    assert result.robots[1].distance_travelled_m == pytest.approx(30 * 2 * 3.0 * math.sin(math.pi / 60), abs=0.05)


@pytest.mark.slow
def test_driving_into_an_obstacle_is_caught():
    world = small_world(obstacles=[{"id": "crate", "box": {"center": [5, 5], "size": [1, 1]}}],
                        robots=[{"id": "r", "start": [1, 5], "goal": [9, 5.0]}])
    # a plan straight through the crate: the robot is stopped by it and never arrives
    plan = timed_plan(world, [[(1.0, 5.0), (9.0, 5.0)]])
    result = simulate(world, plan, time_limit_s=15.0)
    assert result.robot_obstacle_contacts >= 1
    event = result.contact_events[0]
    assert (event["kind"], event["a"], event["b"]) == ("robot_obstacle", "r", "crate")
    assert event["position"][0] == pytest.approx(4.5, abs=0.02)  # the crate's west face
    assert not result.robots[0].reached
    assert result.robots[0].min_obstacle_clearance_m <= 0.0
    assert not result.passed and any("robot-obstacle" in f for f in result.failures)


@pytest.mark.slow
def test_removing_the_waits_lets_robots_collide():
    world = small_world(robots=CROSSING)
    resolved = plan_fleet(world)
    lone = plan_fleet(world, resolve=False)  # the same paths and timing without the fleet's waits
    assert any(r.arrival_time > alone.arrival_time + 0.5 for r, alone in zip(resolved.robots, lone.robots))
    good = simulate(world, resolved)
    assert good.passed, good.failures
    assert good.robot_robot_contacts == 0 and min(r.min_robot_clearance_m for r in good.robots) > 0.0
    bad = simulate(world, lone)
    assert bad.robot_robot_contacts >= 1
    assert {bad.contact_events[0]["a"], bad.contact_events[0]["b"]} == {"a", "b"}
    assert not bad.passed


@pytest.mark.slow
def test_same_world_and_seed_give_the_same_metrics():
    world = small_world(robots=CROSSING, sim={"start_position_noise": 0.02})
    plan = plan_fleet(world)

    def metrics(seed):
        m = simulate(world, plan, seed=seed).to_metrics()
        m.pop("wall_time_s"), m.pop("real_time_factor")
        return m

    first = metrics(7)
    assert metrics(7) == first
    assert metrics(8) != first  # the seed does reach the run (start offsets)


def test_a_run_without_the_renderer_has_the_same_physics(monkeypatch):
    """simulate unloads PyBullet's renderer when no camera image is taken (sim.scene.without_camera): the
    robots and the scene are made quicker, and every measured figure stays the same as with it loaded."""
    world = small_world(obstacles=[{"id": "box", "box": {"center": [5, 7.5], "size": [2, 1]}}], robots=CROSSING)
    plan = plan_fleet(world)

    def metrics():
        m = simulate(world, plan).to_metrics()
        m.pop("wall_time_s"), m.pop("real_time_factor")
        return m

    unloaded = []
    monkeypatch.setattr(sim.scene, "without_camera", lambda client: unloaded.append(client))
    kept = metrics()
    monkeypatch.undo()
    assert unloaded, "simulate did not ask for the renderer to be unloaded"
    assert metrics() == kept


def test_without_camera_unloads_the_renderer():
    """A body made after without_camera is not in a camera image; made before it (the control), it is."""
    view = p.computeViewMatrix([0, 0, 3], [0, 0, 0], [0, 1, 0])
    projection = p.computeProjectionMatrixFOV(60, 1, 0.1, 10)
    seen = {}
    for unload in (False, True):
        client = p.connect(p.DIRECT)
        try:
            if unload:
                sim.scene.without_camera(client)
            shape = p.createCollisionShape(p.GEOM_SPHERE, radius=0.5, physicsClientId=client)
            p.createMultiBody(1.0, shape, physicsClientId=client)
            _, _, rgba, _, _ = p.getCameraImage(16, 16, view, projection, renderer=p.ER_TINY_RENDERER,
                                                physicsClientId=client)
            seen[unload] = int(np.asarray(rgba, dtype=np.uint8).reshape(16, 16, 4)[8, 8, 3])
        finally:
            p.disconnect(client)
    assert seen == {False: 255, True: 0}


@pytest.mark.slow
def test_a_start_touching_an_obstacle_is_exempt_only_until_the_robot_leaves():
    world = small_world(obstacles=[{"id": "wall_block", "box": {"center": [2.0, 5.0], "size": [1.0, 2.0]}}],
                        robots=[{"id": "r", "start": [2.8, 5.0], "goal": [5.0, 5.0]}])  # starts touching (0.3 m)
    away = timed_plan(world, [[(2.8, 5.0), (5.0, 5.0)]])
    result = simulate(world, away)
    assert result.passed, result.failures
    assert result.robots[0].min_obstacle_clearance_m == pytest.approx(0.0, abs=1e-3)
    # away and back into the block: that touch is counted
    back = timed_plan(world, [[(2.8, 5.0), (4.0, 5.0), (2.2, 5.0)]])
    result = simulate(world, back, time_limit_s=12.0)
    assert result.robot_obstacle_contacts >= 1
    assert result.contact_events[0]["time_s"] > 2.0 and result.contact_events[0]["b"] == "wall_block"


@pytest.mark.slow
@pytest.mark.parametrize("turn_deg", [45, 90, 135])
def test_a_plan_ending_in_a_4_cm_leg_after_a_turn_arrives_in_physics(turn_deg):
    """The depot-map case: the plan turns in place at (5, 5) and ends 4 cm further on; the robot that stands on
    its goal has arrived (the verdict once said it had not)."""
    a = math.radians(turn_deg)
    goal = (5 + 0.04 * math.cos(a), 5 + 0.04 * math.sin(a))
    world = small_world(robots=[{"id": "r", "start": [1, 5], "goal": list(goal)}])
    result = simulate(world, timed_plan(world, [[(1.0, 5.0), (5.0, 5.0), goal]]))
    (robot,) = result.robots
    assert robot.reached and result.passed, result.failures
    assert robot.arrival_time_s == pytest.approx(robot.planned_arrival_time_s, abs=TOLERANCE)
