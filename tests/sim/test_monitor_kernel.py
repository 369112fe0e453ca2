"""The monitor's compiled gate and block bounds against the numpy expressions they replaced, to the bit, and
negative controls: a bound weakened by a few millimetres misses a clearance minimum or a contact read."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import shapely

import sim.monitor as monitor_module
from planner.plan import RobotPlan
from planner.world import world_from_dict
from sim.clearance import centre_distances, obstacle_gaps, robot_gaps, robot_gaps_of, wall_gaps
from sim.config import PhysicsConfig
from sim.monitor import GATE_SLACK, ROBOT_GAP_SLACK, SQRT2_UP, Monitor
from sim.monitor_kernel import (
    block_gaps,
    block_speeds,
    box_screen,
    could_touch,
    lone_toucher,
    min_screen,
    nearest_robot_gaps,
    obstacle_bounds,
    step_lengths,
    take_and_gate,
)
from sim.scene import build_scene

BOUNDS = (0.0, 0.0, 10.0, 6.0)
RADIUS = 0.3
OBSTACLES = [[[2, 1], [4, 1], [4, 2], [2, 2]], [[6, 3], [8, 3], [8, 5], [7, 5], [7, 4], [6, 4]]]  # a box and an L


def block(rng, k, n, step=0.004):
    """A (k, n, 2) random walk [m] and the positions (n, 2) it starts from, inside a (k, n, 3) buffer."""
    start = rng.uniform([0.5, 0.5], [9.5, 5.5], (n, 2))
    xy = start + np.cumsum(rng.uniform(-step, step, (k, n, 2)), axis=0)
    xyz = np.zeros((k, n, 3))
    xyz[..., :2] = xy
    return xyz, start


# -- the numpy expressions the kernels replaced (sim.monitor before them), verbatim ---------------------------

def reference_could_touch(xy, last, last_gap, last_robot_gap, floor, margin):
    moved = xy - last
    far = SQRT2_UP * max(float(moved.max()), -float(moved.min()))
    gap, robot_gap = floor
    if min(gap, robot_gap - far) - far > margin + GATE_SLACK:
        return False
    moved = np.hypot(*(xy - last).T)
    return float((np.minimum(last_gap, last_robot_gap - moved.max()) - moved).min()) <= margin


def reference_robot_gaps(xy, last, last_robot_gap, min_robot_gap):
    moved = np.hypot(*np.moveaxis(xy - last, -1, 0))
    bound = last_robot_gap - moved - moved.max(axis=1, keepdims=True)
    need = bound < min_robot_gap + ROBOT_GAP_SLACK
    need[-1] = True
    steps, robots = np.nonzero(need)
    gap = np.full(bound.shape, np.inf)
    gap[steps, robots] = robot_gaps_of(xy, steps, robots, RADIUS)
    return gap


@pytest.mark.parametrize("seed", range(6))
def test_the_kernels_equal_the_array_expressions_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    k, n = 16, 1 + seed * 3
    xyz, last = block(rng, k, n)
    xy = xyz[..., :2]
    union = shapely.union_all([shapely.Polygon(q) for q in OBSTACLES])
    # how far each robot moved in each step
    want = np.hypot(*np.moveaxis(np.diff(xy, axis=0, prepend=last[None]), -1, 0))
    assert step_lengths(xy, last).tolist() == want.tolist()
    # the obstacle bound and where the exact gap is needed
    exact_xy = last + rng.uniform(-0.01, 0.01, last.shape)
    exact_gap = obstacle_gaps(exact_xy, union, RADIUS)
    min_gap = exact_gap + rng.uniform(-0.02, 0.01, n)
    exempt = rng.random(n) < 0.2
    bound, need = obstacle_bounds(xy, exact_xy, exact_gap, min_gap, exempt, False)
    want_bound = exact_gap - np.hypot(*np.moveaxis(xy - exact_xy, -1, 0))
    want_need = (want_bound < min_gap) | exempt
    want_need[-1] = True
    assert bound.tolist() == want_bound.tolist() and need.tolist() == want_need.tolist()
    assert obstacle_bounds(xy, exact_xy, exact_gap, min_gap, exempt, True)[1].all()
    # the gaps to walls and obstacles, and the minima
    obstacle = obstacle_gaps(xy, union, RADIUS)
    lowest = np.full(n, 0.4)
    gap = block_gaps(xy, BOUNDS, RADIUS, obstacle, lowest)
    want_gap = np.minimum(wall_gaps(xy, BOUNDS, RADIUS), obstacle)
    assert gap.tolist() == want_gap.tolist()
    assert lowest.tolist() == np.minimum(0.4, want_gap.min(axis=0)).tolist()
    assert block_gaps(xy, BOUNDS, RADIUS, None, np.full(n, np.inf)).tolist() == wall_gaps(xy, BOUNDS, RADIUS).tolist()
    # the nearest-robot gaps where the bound needs them
    last_robot_gap = robot_gaps(centre_distances(last), RADIUS)
    min_robot = last_robot_gap + rng.uniform(-0.01, 0.002, n)
    lowered = min_robot.copy()
    got = nearest_robot_gaps(xy, last, last_robot_gap, lowered, RADIUS, ROBOT_GAP_SLACK)
    want_robot = reference_robot_gaps(xy, last, last_robot_gap, min_robot)
    assert got.tolist() == want_robot.tolist()
    assert lowered.tolist() == np.minimum(min_robot, want_robot.min(axis=0)).tolist()
    # the contact gate, with and without its pre-test, at every step of the block and several margins
    last_gap = np.minimum(obstacle_gaps(last, union, RADIUS), wall_gaps(last, BOUNDS, RADIUS))
    floor = (float(last_gap.min()), float(last_robot_gap.min()))
    for margin in (0.0, 0.02, 0.1, 0.5):
        for j in range(k):
            want_touch = reference_could_touch(xy[j], last, last_gap, last_robot_gap, floor, margin)
            for pre in (True, False):  # every robot read at t: nothing unseen, the very decisions
                assert could_touch(xyz[j], last, last_gap, last_robot_gap, *floor, margin, SQRT2_UP, GATE_SLACK,
                                   pre, np.full(n, 1.5), np.full(n, 0.5), 0.5) == want_touch
    # robots unread for a while: the gate adds what each may have moved since its read, bound x elapsed time
    speed_bound, read_t, t = rng.uniform(1.0, 2.0, n), 0.5 - rng.integers(0, 8, n) / 240, 0.5
    unseen = speed_bound * (t - read_t)
    for margin in (0.0, 0.02, 0.1, 0.5):
        for j in range(k):
            moved = np.hypot(*(xy[j] - last).T) + unseen
            want_touch = float((np.minimum(last_gap, last_robot_gap - moved.max()) - moved).min()) <= margin
            for pre in (True, False):
                assert could_touch(xyz[j], last, last_gap, last_robot_gap, *floor, margin, SQRT2_UP, GATE_SLACK,
                                   pre, speed_bound, read_t, t) == want_touch


def fleet_world(n):
    return world_from_dict({"name": "c", "bounds": list(BOUNDS), "robot": {"radius": RADIUS},
                            "robots": [{"id": f"r{i}", "start": [1 + i, 0.5], "goal": [1 + i, 5.5]} for i in range(n)],
                            "obstacles": [{"id": f"o{k}", "polygon": q} for k, q in enumerate(OBSTACLES)]})


def there_and_back(rng, start, target, steps=393):
    """To target and back: the closest approach at step steps - 1, in the middle of a 16-step block (the
    block's last step is always exact, so a minimum there would be found whatever the bound)."""
    xy = walk_towards(rng, np.array(start, dtype=float), np.array(target, dtype=float), steps)
    return np.concatenate([xy, xy[-2::-1]])


def walk_towards(rng, start, target, steps):
    """Robots walking from start (n, 2) straight to target (n, 2) [m] in steps, with a little noise."""
    f = np.linspace(0.0, 1.0, steps)[:, None, None]
    return start + f * (target - start) + rng.uniform(-0.0005, 0.0005, (steps, len(start), 2))


def test_a_weakened_obstacle_bound_misses_the_clearance_minimum(monkeypatch, fed_monitor):
    """Negative control: the bound raised by 5 mm (a wrong Lipschitz step) claims steps cannot set a minimum
    that do, and the minimum is missed; the true bound finds it exactly."""
    rng = np.random.default_rng(2)
    xy = there_and_back(rng, [[3.0, 0.5], [5.0, 3.0]], [[3.0, 0.68], [5.0, 3.0]])  # to 2 cm of the box and back
    world = fleet_world(2)
    union = shapely.union_all([shapely.Polygon(q) for q in OBSTACLES])
    expected = np.minimum(obstacle_gaps(xy, union, RADIUS), wall_gaps(xy, BOUNDS, RADIUS)).min(axis=0)
    assert fed_monitor(world, xy, every_step=True)[0].min_obstacle_gap.tolist() == expected.tolist()
    real = obstacle_bounds

    def weakened(xy, exact_xy, exact_gap, min_gap, exempt, every):
        bound, need = real(xy, exact_xy, exact_gap, min_gap, exempt, every)
        bound = bound + 0.005
        need = need & ((bound < min_gap) | exempt | every)
        need[-1] = True
        return bound, need

    monkeypatch.setattr(monitor_module, "obstacle_bounds", weakened)
    assert fed_monitor(world, xy, every_step=True)[0].min_obstacle_gap[0] > expected[0]


def test_a_weakened_robot_gap_bound_misses_the_robot_minimum(monkeypatch, fed_monitor):
    """Negative control: a slack of -5 cm (the bound trusted 5 cm beyond what it proves) misses the two robots'
    closest approach."""
    rng = np.random.default_rng(4)
    xy = there_and_back(rng, [[5.0, 3.0], [6.5, 3.0]], [[5.0, 3.0], [5.65, 3.0]])
    world = fleet_world(2)
    expected = robot_gaps(centre_distances(xy), RADIUS).min(axis=0)
    assert fed_monitor(world, xy, every_step=True)[0].min_robot_gap.tolist() == expected.tolist()
    monkeypatch.setattr(monitor_module, "ROBOT_GAP_SLACK", -0.05)
    assert fed_monitor(world, xy, every_step=True)[0].min_robot_gap[0] > expected[0]


def test_a_weakened_contact_gate_skips_steps_where_bodies_are_within_the_margin(monkeypatch, fed_monitor):
    """Negative control: the gate's margin taken 1 cm smaller than the check margin skips steps on which a
    robot is within contact_check_margin of the box (where a contact may exist and must be read)."""
    rng = np.random.default_rng(6)
    xy = walk_towards(rng, np.array([[3.0, 0.4], [5.0, 3.0]]), np.array([[3.0, 0.7], [5.0, 3.0]]), 300)
    world = fleet_world(2)
    union = shapely.union_all([shapely.Polygon(q) for q in OBSTACLES])
    gaps = np.minimum(obstacle_gaps(xy, union, RADIUS), wall_gaps(xy, BOUNDS, RADIUS)).min(axis=1)
    within = set(np.flatnonzero(gaps <= PhysicsConfig().contact_check_margin).tolist())
    assert len(within) > 10
    assert within <= set(fed_monitor(world, xy, every_step=True)[1])
    real = take_and_gate  # its margin is argument 15
    monkeypatch.setattr(monitor_module, "take_and_gate", lambda *a: real(*a[:15], a[15] - 0.01, *a[16:]))
    assert not within <= set(fed_monitor(world, xy, every_step=True)[1])


def test_block_speeds_equal_the_array_expression_to_the_bit():
    """Moves over the physics steps they span: robots read on some steps only (their read time repeats), each
    read after unread steps a mean speed since the read before."""
    rng = np.random.default_rng(8)
    k, n, hz = 16, 7, 240
    steps = rng.uniform(0.0, 0.004, (k, n))
    t = 5.0 + np.arange(1, k + 1) / hz
    last = 5.0 - rng.integers(0, 8, n) / hz
    read = rng.random((k, n)) < 0.4
    read_ts = np.empty((k, n))
    for j in range(k):
        read_ts[j] = np.where(read[j], t[j], read_ts[j - 1] if j else last)
    want = steps / (PhysicsConfig().dt * np.maximum(np.rint(np.diff(read_ts, axis=0, prepend=last[None]) * hz), 1.0))
    before = last.copy()
    assert block_speeds(steps, read_ts, before, float(hz), PhysicsConfig().dt).tolist() == want.tolist()
    assert before.tolist() == read_ts[-1].tolist()
    assert not read.all() and read.any()  # both kinds of step were compared


def test_the_box_screen_clears_only_steps_no_box_lets_set_a_minimum():
    """Robot 0 is 2 m from the only box (a gap of at least 1.75 m with radius 0.25): its minimum 1.7 m cannot be
    beaten, so its exact gaps are not needed, except at the block's last step; robot 1, 0.5 m from it, can beat
    its 0.3 m. A minimum of 1.75 m is within the slack of the box bound: kept. An exempt robot keeps them all."""
    boxes = np.array([[0.0, 0.0, 1.0, 1.0]])
    xy = np.tile(np.array([[3.0, 0.5], [1.5, 0.5]]), (3, 1, 1))
    bound, need = np.zeros((3, 2)), np.ones((3, 2), dtype=bool)
    assert box_screen(xy, bound, need, boxes, 0.25, np.array([1.7, 0.3]), np.zeros(2, dtype=bool), 1e-9) == 2
    assert need.tolist() == [[False, True], [False, True], [True, True]]
    assert bound.tolist() == [[1.75 - 1e-9, 0.0], [1.75 - 1e-9, 0.0], [0.0, 0.0]]
    need = np.ones((3, 2), dtype=bool)
    assert box_screen(xy, np.zeros((3, 2)), need, boxes, 0.25, np.array([1.75, 0.3]), np.zeros(2, dtype=bool),
                      1e-9) == 0
    need = np.ones((3, 2), dtype=bool)
    assert box_screen(xy, np.zeros((3, 2)), need, boxes, 0.25, np.array([1.7, 0.3]), np.array([True, False]),
                      1e-9) == 0 and need.all()


def screened(monkeypatch):
    """Count the steps the box screen clears."""
    cleared = [0]
    real = box_screen

    def counting(*args):
        cleared[0] += real(*args)
        return cleared[0]

    monkeypatch.setattr(monitor_module, "box_screen", counting)
    return cleared


def shapely_minima(xy):
    """(n,) each robot's smallest gap [m] over the steps xy (k, n, 2), shapely point by point (obstacles, walls)."""
    union = shapely.union_all([shapely.Polygon(q) for q in OBSTACLES])
    return np.minimum(obstacle_gaps(xy, union, RADIUS), wall_gaps(xy, BOUNDS, RADIUS)).min(axis=0)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("screen", ["screen", "min_screen"])
def test_each_screen_gives_the_same_monitor(monkeypatch, seed, screen, fed_monitor):
    """Robots walking to within millimetres of the box and the L and back, and wandering: with the box screen (or
    the min screen) and without it, the same minima, distances, contact reads and arrivals, to the bit, as
    shapely point by point; and the screen did clear steps."""
    rng = np.random.default_rng(seed)
    world = fleet_world(3)
    approach = there_and_back(rng, [[3.0, 0.5], [5.0, 3.0], [6.5, 5.6]], [[3.0, 0.695], [5.0, 3.0], [6.5, 4.31]])
    wander = np.array([[3.0, 0.6], [5.5, 3.5], [7.5, 5.4]]) + np.cumsum(rng.uniform(-0.003, 0.003, (200, 3, 2)), axis=0)
    xy = np.concatenate([approach, wander])
    cleared = (screened if screen == "screen" else min_screened)(monkeypatch)
    on, read_on = fed_monitor(world, xy, every_step=True)
    by_screen = cleared[0]
    off, read_off = fed_monitor(world, xy, every_step=True, **{screen: False})
    assert by_screen > 50 and cleared[0] == by_screen  # it cleared steps, and none with it off
    assert on.min_obstacle_gap.tolist() == off.min_obstacle_gap.tolist()
    assert on.min_robot_gap.tolist() == off.min_robot_gap.tolist() and on.distance.tolist() == off.distance.tolist()
    assert read_on == read_off and on.arrivals.finish() == off.arrivals.finish()
    assert on.min_obstacle_gap.tolist() == shapely_minima(xy).tolist()


def test_the_min_screen_keeps_only_the_steps_that_could_hold_the_blocks_minimum():
    """Robot 0 passes the box [0, 1] x [0, 1] at 2.0, 1.5 and 1.8 m (the last step) from it, its gap asked for at
    all three: only the 1.5 m step can hold the block's minimum (the 2.0 m step's lower bound 1.75 m - slack lies
    above the 1.25 m + slack the 1.5 m step has at most); the last step stays. Robot 1 is asked at one step only,
    robot 2 is exempt: both keep theirs. The same box as a part that is not its own box proves no upper bound."""
    boxes = np.array([[0.0, 0.0, 1.0, 1.0]])
    xy = np.array([[[3.0, 0.5], [1.5, 0.5], [1.2, 0.5]], [[2.5, 0.5], [1.5, 0.5], [1.2, 0.5]],
                   [[2.8, 0.5], [1.5, 0.5], [1.2, 0.5]]])
    need = np.array([[True, False, True], [True, False, True], [True, True, True]])
    bound = np.zeros((3, 3))
    exempt = np.array([False, False, True])
    assert min_screen(xy, bound, need, boxes, np.array([True]), 0.25, exempt, 1e-9) == 1
    assert need.tolist() == [[False, False, True], [True, False, True], [True, True, True]]
    assert bound.tolist() == [[1.75 - 1e-9, 0.0, 0.0], [0.0] * 3, [0.0] * 3]
    need = np.ones((3, 3), dtype=bool)
    assert min_screen(xy, np.zeros((3, 3)), need, boxes, np.array([False]), 0.25, exempt, 1e-9) == 0 and need.all()


def min_screened(monkeypatch, slack=None):
    """Count the steps the min screen clears (with its slack replaced by slack, if given)."""
    cleared = [0]
    real = min_screen

    def counting(*args):
        cleared[0] += real(*args) if slack is None else real(*args[:-1], slack)
        return cleared[0]

    monkeypatch.setattr(monitor_module, "min_screen", counting)
    return cleared


@pytest.mark.parametrize("screen", ["screen", "min_screen"])
def test_a_screen_without_its_slack_misses_the_clearance_minimum(monkeypatch, screen, fed_monitor):
    """Negative control: a screen's bounds trusted 5 mm beyond what they prove (the box screen's bound; the min
    screen's upper bound taken 5 mm low and lower bound 5 mm high) clear the steps of the closest approach (in
    the middle of a block), and the minimum is missed."""
    rng = np.random.default_rng(2)
    xy = there_and_back(rng, [[3.0, 0.5], [5.0, 3.0]], [[3.0, 0.68], [5.0, 3.0]])
    world = fleet_world(2)
    expected = shapely_minima(xy)
    assert fed_monitor(world, xy, every_step=True)[0].min_obstacle_gap.tolist() == expected.tolist()
    if screen == "screen":
        monkeypatch.setattr(monitor_module, "BOX_SLACK", -0.005)
    else:
        min_screened(monkeypatch, slack=-0.005)
    assert fed_monitor(world, xy, every_step=True)[0].min_obstacle_gap[0] > expected[0]


def test_take_and_gate_is_take_then_the_gate():
    """The per-step intake stores the positions as take does and answers as could_touch does on them; ungated
    it answers True (the contacts must be read) and still stores them."""
    rng = np.random.default_rng(11)
    n = 6
    xyz, last = block(rng, 2, n)
    union = shapely.union_all([shapely.Polygon(q) for q in OBSTACLES])
    last_gap = np.minimum(obstacle_gaps(last, union, RADIUS), wall_gaps(last, BOUNDS, RADIUS))
    last_robot_gap = robot_gaps(centre_distances(last), RADIUS)
    floor = (float(last_gap.min()), float(last_robot_gap.min()))
    read = np.array([0, 2, 5])
    bound = np.full(n, 0.75)
    answers = set()
    for margin in (0.0, 0.02, 0.2, 1.0):
        for gated in (True, False):
            state = [np.array(xyz[0]), np.zeros((n, 2)), np.zeros(n), np.full(n, 4.99), np.zeros((n, 3)), np.zeros(n)]
            values = xyz[1][read].reshape(-1)
            got = take_and_gate(values, read, *state[:4], 5.0, *state[4:], gated, last, last_gap, last_robot_gap,
                                *floor, margin, SQRT2_UP, GATE_SLACK, True, bound)
            now = np.array(xyz[0])
            now[read] = xyz[1][read]
            assert state[0].tolist() == now.tolist() and state[4].tolist() == now.tolist()
            want = could_touch(now, last, last_gap, last_robot_gap, *floor, margin, SQRT2_UP, GATE_SLACK, True, bound,
                               state[3], 5.0)
            assert got == (want if gated else True)
            answers.add(want)
    assert answers == {True, False}  # both answers were compared


def test_the_lone_toucher_is_the_one_robot_near_an_obstacle_and_none_near_a_robot():
    """Three robots read now (no unseen move), each 1 cm from where the gaps were taken; margin 2 cm: an obstacle
    gap of 0.025 m is within it (0.025 - 0.01), 0.035 m is not; robot gaps of 0.5 m are far (0.5 - 2 x 0.01)."""
    last = np.array([[1.0, 1.0], [3.0, 1.0], [5.0, 1.0]])
    xyz = np.zeros((3, 3))
    xyz[:, :2] = last + [0.0, 0.01]
    still, now = np.zeros(3), np.full(3, 0.5)

    def alone(last_gap, last_robot_gap):
        return lone_toucher(xyz, last, np.array(last_gap), np.array(last_robot_gap), 0.02, still, now, 0.5)

    assert alone([0.5, 0.025, 0.5], [0.5, 0.5, 0.5]) == 1  # only robot 1 near an obstacle or a wall
    assert alone([0.5, 0.035, 0.5], [0.5, 0.5, 0.5]) == -1  # none (could_touch would not ask)
    assert alone([0.025, 0.025, 0.5], [0.5, 0.5, 0.5]) == -1  # two: every contact is read
    assert alone([0.5, 0.025, 0.5], [0.5, 0.5, 0.035]) == -1  # robot 2 within 2 cm of a robot: every contact
    assert alone([0.5, 0.025, 0.5], [0.5, 0.5, 0.045]) == 1  # 0.045 - 0.01 - 0.01 = 0.025: not within


def test_a_lone_robot_s_contacts_are_those_of_every_contact_robot_first():
    """In PyBullet: a robot (a sphere) resting against a box and another far away. Asking for the one robot's
    contacts gives the very tuples of filtering every contact (the robot first, the point on the robot), whichever
    body PyBullet lists first; with the other robot asked for, none."""
    world = fleet_world(2)
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(world, PhysicsConfig(), client=client)
        shape = p.createCollisionShape(p.GEOM_SPHERE, radius=RADIUS, physicsClientId=client)
        near = p.createMultiBody(1.0, shape, basePosition=[3.0, 2.0 + RADIUS - 0.001, RADIUS], physicsClientId=client)
        far = p.createMultiBody(1.0, shape, basePosition=[5.0, 5.0, RADIUS], physicsClientId=client)
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.stepSimulation(physicsClientId=client)
        plans = [RobotPlan(r.id, (r.start, r.goal), (0.0, 10.0), 0.0) for r in world.robots]
        monitor = Monitor(world, plans, [near, far], scene, PhysicsConfig())
        every = monitor._contact_points()
        assert len(every) >= 1 and all(c[0] == near and c[1] in scene.obstacles for c in every)
        assert monitor._contact_points(near) == every
        assert monitor._contact_points(far) == []
    finally:
        p.disconnect(client)
