"""Monitors and scene pieces with hand-checkable numbers: arrival tracking, convex parts, config validation."""

from __future__ import annotations

import math

import pybullet as p
import pytest
from shapely.geometry import Polygon

from planner.errors import WorldError
from planner.world import world_from_dict
from sim.config import PhysicsConfig, RenderConfig, SimConfig, sim_config, sim_config_from_dict
from sim.monitor import ArrivalTracker, vertex_groups, vertex_times
from sim.scene import build_scene, convex_parts, is_convex, prism_mesh

DT = 1.0 / 240.0


def feed(tracker, samples):
    """samples: (t, x, y) with speeds from the differences."""
    last = None
    for t, x, y in samples:
        speed = 0.0 if last is None else math.dist((x, y), last[1:]) / (t - last[0])
        tracker.update(t, x, y, speed)
        last = (t, x, y)
    tracker.finish()


def straight_motion(t0, t1, x0, x1, y=0.0):
    n = int(round((t1 - t0) / DT))
    return [(t0 + k * DT, x0 + (x1 - x0) * k / n, y) for k in range(1, n + 1)]


def rest(t0, t1, x, y=0.0):
    n = int(round((t1 - t0) / DT))
    return [(t0 + k * DT, x, y) for k in range(1, n + 1)]


def test_groups_and_vertex_times():
    assert vertex_groups([(0, 0), (0, 0), (1, 0), (2, 0), (2, 0), (2, 0)]) == [[0, 1], [2], [3, 4, 5]]
    # start left at 0.5 (planned 1.0), pass-through at 2.0, goal arrival 3.1 (planned 3.0)
    assert vertex_times([0.0, 1.0, 2.0, 3.0, 3.5], [[0, 1], [2], [3, 4]], [0.0, 2.0, 3.1], [0.5, 2.0, None]) == \
        [0.0, 0.5, 2.0, 3.1, 3.5]


def test_arrivals_at_constant_speed_are_exact():
    # 1 m/s along x: pass (1, 0) at t = 1 s, rest at (2, 0) from t = 2 s
    tracker = ArrivalTracker([(0, 0), (1, 0), (2, 0)], [0.0, 1.0, 2.0], tolerance=0.1, radius=0.3)
    feed(tracker, [(0.0, 0.0, 0.0)] + straight_motion(0.0, 2.0, 0.0, 2.0) + rest(2.0, 3.0, 2.0))
    times = tracker.vertex_times()
    assert times[0] == pytest.approx(0.0)            # left the start at once
    assert times[1] == pytest.approx(1.0, abs=DT)    # closest approach to (1, 0)
    assert times[2] == pytest.approx(2.0 + DT, abs=DT)  # first sample at rest
    assert tracker.reached_goal
    assert tracker.max_deviation() == pytest.approx(0.0, abs=2 * DT)


def test_a_wait_is_measured_at_arrival_and_departure():
    # plan: at (1, 0) from 1 s to 4 s; robot: arrives at 1.5 s, leaves at 3.0 s (early: deviation 1.0 s)
    tracker = ArrivalTracker([(0, 0), (1, 0), (1, 0), (2, 0)], [0.0, 1.0, 4.0, 5.0], tolerance=0.1, radius=0.3)
    samples = [(0.0, 0.0, 0.0)] + rest(0.0, 0.5, 0.0) + straight_motion(0.5, 1.5, 0.0, 1.0) + rest(1.5, 3.0, 1.0) \
        + straight_motion(3.0, 4.0, 1.0, 2.0) + rest(4.0, 5.0, 2.0)
    feed(tracker, samples)
    times = tracker.vertex_times()
    assert times[0] == pytest.approx(0.5, abs=DT)
    assert times[1] == pytest.approx(1.5, abs=2 * DT)
    assert times[2] == pytest.approx(3.0, abs=2 * DT)
    assert tracker.max_deviation() == pytest.approx(1.0, abs=2 * DT)


def test_never_reaching_the_goal_is_reported():
    tracker = ArrivalTracker([(0, 0), (5, 0)], [0.0, 5.0], tolerance=0.1, radius=0.3)
    feed(tracker, [(0.0, 0.0, 0.0)] + straight_motion(0.0, 2.0, 0.0, 2.0))
    assert not tracker.reached_goal
    assert tracker.vertex_times()[1] is None


def test_driving_over_the_goal_without_stopping_is_not_arriving():
    tracker = ArrivalTracker([(0, 0), (1, 0)], [0.0, 1.0], tolerance=0.1, radius=0.3)
    feed(tracker, [(0.0, 0.0, 0.0)] + straight_motion(0.0, 3.0, 0.0, 3.0))
    assert not tracker.reached_goal


# -- scene -------------------------------------------------------------------------------------------------

def test_convex_parts_of_concave_polygons_tile_them():
    u = Polygon([(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)])  # a U, area 7
    parts = convex_parts(u)
    assert all(is_convex(q) for q in parts)
    assert sum(q.area for q in parts) == pytest.approx(7.0)
    assert 3 <= len(parts) <= 4
    assert convex_parts(Polygon([(0, 0), (2, 0), (1, 1)]))[0].area == pytest.approx(1.0)


def test_prism_mesh_counts():
    vertices, indices = prism_mesh(Polygon([(0, 0), (1, 0), (1, 1), (0, 1)]), 0.5)
    assert len(vertices) == 8 and len(indices) == 3 * (2 * 2 + 4 * 2)
    assert {v[2] for v in vertices} == {0.0, 0.5}


def test_scene_surfaces_are_exact():
    """A probe sphere reports the true gap to a concave obstacle's faces (the hull margin is compensated)."""
    world = world_from_dict({"name": "l", "bounds": [0, 0, 10, 10], "robots": [{"id": "r", "start": [1, 1], "goal": [9, 1]}],
                             "obstacles": [{"id": "L", "polygon": [[4, 4], [7, 4], [7, 5], [5, 5], [5, 7], [4, 7]]}]})
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(world, PhysicsConfig(), client=client)
        assert set(scene.obstacles.values()) == {"L"} and len(scene.obstacles) == 2
        sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=0.1, physicsClientId=client)
        for xy, expected in (((3.5, 4.5), 0.4), ((6.0, 6.0), 0.9), ((7.3, 4.5), 0.2)):
            probe = p.createMultiBody(0, sphere, basePosition=[*xy, 0.25], physicsClientId=client)
            gaps = [c[8] for body in scene.obstacles for c in p.getClosestPoints(probe, body, 2.0, physicsClientId=client)]
            assert min(gaps) == pytest.approx(expected, abs=1e-4)
        probe = p.createMultiBody(0, sphere, basePosition=[0.05, 5.0, 0.25], physicsClientId=client)  # 0.05 from west wall
        gaps = [c[8] for body in scene.walls for c in p.getClosestPoints(probe, body, 2.0, physicsClientId=client)]
        assert min(gaps) == pytest.approx(-0.05, abs=1e-4)
    finally:
        p.disconnect(client)


# -- config ------------------------------------------------------------------------------------------------

def test_sim_section_defaults_and_errors():
    assert sim_config_from_dict({}) == SimConfig()
    cfg = sim_config_from_dict({"obstacle_height": 1.0, "width": 320, "height": 240, "lookahead_distance": 0.5})
    assert (cfg.physics.obstacle_height, cfg.render.width, cfg.controller.lookahead_distance) == (1.0, 320, 0.5)
    assert cfg.physics.steps_per_control == 8 and cfg.physics.dt == 1 / 240
    for section, field in (({"fps": 0}, "sim.fps"), ({"bogus": 1}, "sim.bogus"), ({"control_hz": 70}, "sim.control_hz"),
                           ({"width": 63}, "sim.width"), ({"obstacle_height": "tall"}, "sim.obstacle_height")):
        with pytest.raises(WorldError) as err:
            sim_config_from_dict(section, source="w.json")
        assert err.value.where == field and err.value.source == "w.json"


def test_world_sim_section_is_read():
    world = world_from_dict({"name": "s", "bounds": [0, 0, 5, 5], "obstacles": [], "sim": {"fps": 12},
                             "robots": [{"id": "r", "start": [1, 1], "goal": [4, 1]}]})
    assert sim_config(world).render.fps == 12
    assert RenderConfig().fps == 20


def test_a_stop_place_is_not_left_for_a_next_place_lying_back_along_a_sharp_turn():
    # wait at (1, 0) from 1 s to 3 s, then turn back toward (0.93, 0.03), 7.6 cm away (inside the 0.1 m disc)
    path = [(0, 0), (1, 0), (1, 0), (0.93, 0.03), (0.0, 0.5)]
    tracker = ArrivalTracker(path, [0.0, 1.0, 3.0, 3.1, 4.1], tolerance=0.1, radius=0.3)
    samples = [(0.0, 0.0, 0.0)] + straight_motion(0.0, 1.0, 0.0, 1.0) + rest(1.0, 3.0, 1.0)
    n = 24  # 0.1 s back to (0.93, 0.03)
    samples += [(3.0 + k * DT, 1.0 - 0.07 * k / n, 0.03 * k / n) for k in range(1, n + 1)]
    samples += [(3.1 + k * DT, 0.93 - 0.93 * k / 240, 0.03 + 0.47 * k / 240) for k in range(1, 241)]
    samples += rest(4.1, 5.0, 0.0, 0.5)
    feed(tracker, samples)
    times = tracker.vertex_times()
    assert times[1] == pytest.approx(1.0, abs=2 * DT)  # arrived at rest
    assert times[2] == pytest.approx(3.0, abs=2 * DT)  # left when it started off again
    assert tracker.reached_goal and tracker.max_deviation() < 0.05
