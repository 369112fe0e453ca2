"""Scene pieces and settings with hand-checkable numbers: convex parts, exact surfaces, config validation.

(Arrival tracking is tested in test_arrivals.py.)
"""

from __future__ import annotations

import pybullet as p
import pytest
from shapely.geometry import Polygon

from planner.errors import WorldError
from planner.world import world_from_dict
from sim.config import PhysicsConfig, RenderConfig, SimConfig, sim_config, sim_config_from_dict
from sim.scene import build_scene, convex_parts, is_convex, prism_mesh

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
    world = world_from_dict({"name": "l", "bounds": [0, 0, 10, 10],
                             "robots": [{"id": "r", "start": [1, 1], "goal": [9, 1]}],
                             "obstacles": [{"id": "L", "polygon": [[4, 4], [7, 4], [7, 5], [5, 5], [5, 7], [4, 7]]}]})
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(world, PhysicsConfig(), client=client)
        assert set(scene.obstacles.values()) == {"L"} and len(scene.obstacles) == 2
        sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=0.1, physicsClientId=client)
        for xy, expected in (((3.5, 4.5), 0.4), ((6.0, 6.0), 0.9), ((7.3, 4.5), 0.2)):
            probe = p.createMultiBody(0, sphere, basePosition=[*xy, 0.25], physicsClientId=client)
            gaps = [c[8] for body in scene.obstacles
                    for c in p.getClosestPoints(probe, body, 2.0, physicsClientId=client)]
            assert min(gaps) == pytest.approx(expected, abs=1e-4)
        # 0.05 m from the west wall
        probe = p.createMultiBody(0, sphere, basePosition=[0.05, 5.0, 0.25], physicsClientId=client)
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
