"""The vectorised gaps against shapely, point by point, and the monitor's blocks against a step-by-step monitor."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import shapely
from shapely.geometry import Point, box

from planner.plan import RobotPlan
from planner.world import world_from_dict
from sim.clearance import Obstacles, centre_distances, obstacle_gaps, robot_gaps, robot_gaps_of, wall_gaps
from sim.config import PhysicsConfig
from sim.monitor import Monitor
from sim.monitor_kernel import box_block_gaps, box_distances
from sim.scene import build_scene

BOUNDS = (0.0, 0.0, 10.0, 6.0)
RADIUS = 0.3
OBSTACLES = [[[2, 1], [4, 1], [4, 2], [2, 2]], [[6, 3], [8, 3], [8, 5], [7, 5], [7, 4], [6, 4]]]  # a box and an L


def random_block(rng, k=7, n=5):
    return rng.uniform([0.2, 0.2], [9.8, 5.8], (k, n, 2))


def test_gaps_of_a_block_equal_shapely_point_by_point():
    rng = np.random.default_rng(3)
    xy = random_block(rng)
    union = shapely.union_all([shapely.Polygon(q) for q in OBSTACLES])
    walls = box(*BOUNDS).exterior
    obstacle, wall = obstacle_gaps(xy, union, RADIUS), wall_gaps(xy, BOUNDS, RADIUS)
    robot = robot_gaps(centre_distances(xy), RADIUS)
    assert obstacle.shape == wall.shape == robot.shape == (7, 5)
    for j in range(7):
        for i in range(5):
            here = Point(xy[j, i])
            assert obstacle[j, i] == pytest.approx(here.distance(union) - RADIUS, abs=1e-12)
            assert wall[j, i] == pytest.approx(here.distance(walls) - RADIUS, abs=1e-12)
            others = [here.distance(Point(xy[j, m])) for m in range(5) if m != i]
            assert robot[j, i] == pytest.approx(min(others) - 2 * RADIUS, abs=1e-12)


@pytest.mark.parametrize("by_parts", [True, False])
def test_gaps_part_by_part_equal_the_unions(by_parts):
    """Obstacles.gaps (the rectangles as their boxes, then the other part with the nearest box, then those whose
    boxes are nearer) equals obstacle_gaps on the union within 1e-12 m, exactly inside and on the boundaries;
    measuring only the nearest box's part does not (the L's box is nearest to points in its notch, whose nearest
    obstacle is the L's arm or the box)."""
    rng = np.random.default_rng(9)
    shapes = [shapely.Polygon(q) for q in OBSTACLES] + [box(4.5, 1.0, 5.0, 5.0), box(5.0, 2.0, 5.2, 2.2)]
    union = shapely.union_all(shapes)
    corners = shapely.get_coordinates(union)
    xy = np.concatenate([rng.uniform([0, 0], [10, 6], (3000, 2)), corners,
                         corners[rng.integers(0, len(corners), 3000)] + rng.normal(0, 0.02, (3000, 2))])
    field = Obstacles(union)
    assert field.by_parts and len(field.parts) == 3  # the touching boxes merge into one part
    field.by_parts = by_parts
    gaps, reference = field.gaps(xy.reshape(-1, 3, 2), RADIUS), obstacle_gaps(xy.reshape(-1, 3, 2), union, RADIUS)
    assert np.abs(gaps - reference).max() < 1e-12
    inside = reference <= -RADIUS  # in or on an obstacle: 0 from both
    assert inside.sum() > 100 and (gaps[inside] == -RADIUS).all()
    nearest_box_only = shapely.distance(shapely.points(xy), field.parts[box_distances(xy, field.boxes)[1]])
    assert (nearest_box_only - RADIUS > obstacle_gaps(xy, union, RADIUS)).any()


def test_gaps_of_racks_by_box_arithmetic_equal_the_parts_to_the_bit():
    """box_block_gaps (every part its own box) gives Obstacles.gaps's floats exactly, and GEOS's within 1e-12 m;
    a field with the L is not all boxes, and box arithmetic there misses its notch (negative control)."""
    rng = np.random.default_rng(12)
    xy = rng.uniform([0, 0], [10, 6], (9, 400, 2))
    racks = Obstacles(shapely.union_all([shapely.Polygon(q) for q in BOXES]))
    assert racks.all_boxes
    by_arithmetic = box_block_gaps(xy, racks.boxes, RADIUS)
    assert by_arithmetic.tolist() == racks.gaps(xy, RADIUS).tolist()
    assert np.abs(by_arithmetic - obstacle_gaps(xy, racks.union, RADIUS)).max() < 1e-12
    with_l = Obstacles(shapely.union_all([shapely.Polygon(q) for q in OBSTACLES]))
    assert not with_l.all_boxes
    assert (obstacle_gaps(xy, with_l.union, RADIUS) - box_block_gaps(xy, with_l.boxes, RADIUS)).max() > 0.1


def test_a_part_that_is_its_own_box_is_as_far_as_its_box():
    """box_parts marks the parts that are their own bounding box (the box, and two touching boxes merged into a
    larger rectangle), not the L or a rotated square; from such a part every point is as far as from its box (the
    upper bound sim.monitor_kernel.min_screen takes), within 1e-12 m. Negative control: from the L, points in its
    notch are farther than from its box by up to half a metre."""
    rng = np.random.default_rng(4)
    diamond = shapely.Polygon([(1.0, 4.0), (1.5, 3.5), (2.0, 4.0), (1.5, 4.5)])
    shapes = [shapely.Polygon(q) for q in OBSTACLES] + [box(4.5, 1.0, 5.0, 2.0), box(5.0, 1.0, 5.5, 2.0), diamond]
    field = Obstacles(shapely.union_all(shapes))
    kinds = {(tuple(b), bool(e)) for b, e in zip(field.boxes.tolist(), field.box_parts)}
    assert kinds == {((2.0, 1.0, 4.0, 2.0), True), ((4.5, 1.0, 5.5, 2.0), True), ((6.0, 3.0, 8.0, 5.0), False),
                     ((1.0, 3.5, 2.0, 4.5), False)}
    xy = rng.uniform([0, 0], [10, 6], (4000, 2))
    to_box = box_distances(xy, field.boxes)[0]
    to_part = shapely.distance(shapely.points(xy)[:, None], field.parts[None, :])
    assert np.abs(to_part - to_box)[:, field.box_parts].max() < 1e-12
    notch = rng.uniform([6.0, 4.0], [7.0, 5.0], (200, 2))
    the_l = int(np.flatnonzero(field.boxes[:, 0] == 6.0)[0])
    assert (shapely.distance(shapely.points(notch), field.parts[the_l]) - box_distances(notch, field.boxes)[0][:, the_l]
            ).max() > 0.4


def test_robot_gaps_of_some_entries_equal_the_whole_table_to_the_bit():
    rng = np.random.default_rng(5)
    xy = random_block(rng, k=9, n=6)
    table = robot_gaps(centre_distances(xy), RADIUS)
    steps, robots = rng.integers(0, 9, 30), rng.integers(0, 6, 30)
    assert robot_gaps_of(xy, steps, robots, RADIUS).tolist() == table[steps, robots].tolist()


def test_a_lone_robot_has_no_robot_gap():
    assert robot_gaps(centre_distances(np.array([[1.0, 1.0]])), RADIUS).tolist() == [np.inf]


def walk(rng, steps, n):
    """A random walk of n robots, 5 mm per step at most, kept inside the bounds (obstacles may be crossed)."""
    xy = [rng.uniform([1.0, 1.0], [9.0, 5.0], (n, 2))]
    for _ in range(steps - 1):
        xy.append(np.clip(xy[-1] + rng.uniform(-0.0035, 0.0035, (n, 2)), 0.3, [9.7, 5.7]))
    return np.array(xy)


#: Racks only: every part of the union is its own bounding box (the monitor's box-arithmetic path).
BOXES = [[[2, 1], [4, 1], [4, 2], [2, 2]], [[6, 3], [8, 3], [8, 3.6], [6, 3.6]],
         [[5, 0.5], [5.4, 0.5], [5.4, 5], [5, 5]]]


@pytest.mark.parametrize("obstacles", ["box and L", "boxes"])
@pytest.mark.parametrize("block", [5, 16])
def test_blocks_give_the_step_by_step_minimum_exactly(block, obstacles):
    """Buffered blocks and a monitor that evaluates every step alone agree, and both equal the brute-force
    minimum over every step (the lower bound never hides a step that sets a minimum); with racks only, the
    monitor takes every step's gap by box arithmetic, and it agrees just the same."""
    shapes = OBSTACLES if obstacles == "box and L" else BOXES
    world = world_from_dict({"name": "c", "bounds": list(BOUNDS),
                             "robot": {"radius": RADIUS},
                             "robots": [{"id": f"r{i}", "start": [1 + i, 0.5], "goal": [1 + i, 5.5]} for i in range(4)],
                             "obstacles": [{"id": f"o{k}", "polygon": q} for k, q in enumerate(shapes)]})
    plans = [RobotPlan(r.id, (r.start, r.goal), (0.0, 10.0), 0.0) for r in world.robots]
    xy = walk(np.random.default_rng(7), 300, 4)
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(world, PhysicsConfig(), client=client)
        monitors = [Monitor(world, plans, [-1, -2, -3, -4], scene, PhysicsConfig(), block_steps=b) for b in (1, block)]
        for j in range(len(xy)):
            for monitor in monitors:
                monitor.step((j + 1) / 240, [(x, y, 0.1) for x, y in xy[j]])
        for monitor in monitors:
            monitor.flush()
    finally:
        p.disconnect(client)
    assert monitors[0].obstacles.all_boxes == (obstacles == "boxes")
    union = shapely.union_all([shapely.Polygon(q) for q in shapes])
    expected = np.minimum(obstacle_gaps(xy, union, RADIUS), wall_gaps(xy, BOUNDS, RADIUS)).min(axis=0)
    expected_robot = robot_gaps(centre_distances(xy), RADIUS).min(axis=0)
    travelled = np.hypot(*np.moveaxis(np.diff(xy, axis=0), -1, 0)).sum(axis=0)
    for monitor in monitors:
        assert monitor.min_obstacle_gap.tolist() == pytest.approx(expected.tolist(), abs=1e-12)
        assert monitor.min_robot_gap.tolist() == pytest.approx(expected_robot.tolist(), abs=1e-12)
        assert monitor.distance.tolist() == pytest.approx(travelled.tolist(), abs=1e-9)
    assert [a.vertex_times_s for a in monitors[0].arrivals.finish()] == \
        [a.vertex_times_s for a in monitors[1].arrivals.finish()]


def test_the_gates_pre_test_reads_contacts_on_exactly_the_steps_the_bound_does():
    """The fleet-wide pre-test only ever skips steps the per-robot lower bound skips: a monitor with it and
    one without read PyBullet's contacts on the very same steps (and some steps are read, some skipped)."""
    world = world_from_dict({"name": "c", "bounds": list(BOUNDS), "robot": {"radius": RADIUS},
                             "robots": [{"id": f"r{i}", "start": [1 + i, 0.5], "goal": [1 + i, 5.5]} for i in range(4)],
                             "obstacles": [{"id": f"o{k}", "polygon": q} for k, q in enumerate(OBSTACLES)]})
    plans = [RobotPlan(r.id, (r.start, r.goal), (0.0, 10.0), 0.0) for r in world.robots]
    rng = np.random.default_rng(11)
    xy = [np.array([[3.0, 0.66], [4.4, 1.5], [1.0, 3.0], [1.65, 3.0]])]  # 6 cm from the box; two robots 5 cm apart
    for _ in range(599):
        xy.append(np.clip(xy[-1] + rng.uniform(-0.0035, 0.0035, (4, 2)), 0.3, [9.7, 5.7]))
    client = p.connect(p.DIRECT)
    read: dict[str, list[int]] = {"pre-test": [], "bound alone": []}
    try:
        scene = build_scene(world, PhysicsConfig(), client=client)
        for name in read:
            monitor = Monitor(world, plans, [-1, -2, -3, -4], scene, PhysicsConfig())
            monitor.pre_test = name == "pre-test"
            for j in range(len(xy)):
                before = monitor.contact_reads
                monitor.step((j + 1) / 240, [(x, y, 0.1) for x, y in xy[j]])
                if monitor.contact_reads > before:
                    read[name].append(j)
    finally:
        p.disconnect(client)
    assert read["pre-test"] == read["bound alone"]
    assert 1 < len(read["pre-test"]) < len(xy) - 1
