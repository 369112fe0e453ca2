"""The fleet-wide control step gives the references' very bits: FleetPursuit against one PurePursuit per robot,
FleetGate against ExecutionGate, on seeded random paths, poses, times and stalls, and py_hypot against math.hypot.

Every comparison is exact (==, no tolerance): the compiled kernels use the float operations of the references in
the same order. The negative controls show the comparisons would see a one-ulp difference.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from numba import njit

from planner import plan_fleet
from planner.plan import RobotPlan
from planner.scenarios import warehouse
from planner.world import RobotModel
from sim.config import ControllerConfig
from sim.execution import Dependency, DependencyGraph, ExecutionGate, build_dependency_graph
from sim.faults import Fault, random_stalls
from sim.fleet_control import MODES, FleetGate, FleetPursuit
from sim.kinematics import integrate_unicycle
from sim.pure_pursuit import DriveLimits, PurePursuit
from sim.pursuit_kernel import py_hypot, py_max, py_min

MODEL = RobotModel()
LIMITS = DriveLimits.from_robot(MODEL)
DT = 1.0 / 30.0


@njit
def _hypots(a, b, out):
    for i in range(len(a)):
        out[i] = py_hypot(a[i], b[i])


def test_py_hypot_is_pythons_to_the_bit():
    rng = np.random.default_rng(5)
    a = rng.normal(0.0, 1.0, 100_000) * np.exp(rng.uniform(-30, 30, 100_000))
    b = rng.normal(0.0, 1.0, 100_000) * np.exp(rng.uniform(-30, 30, 100_000))
    special = [0.0, -0.0, 5e-324, -1e-310, 2.2250738585072014e-308, 3.0, 4.0, 1e308, math.inf, -math.inf]
    a = np.concatenate([a, np.repeat(special, len(special))])
    b = np.concatenate([b, np.tile(special, len(special))])
    out = np.empty_like(a)
    _hypots(a, b, out)
    expected = np.array([math.hypot(x, y) for x, y in zip(a.tolist(), b.tolist())])
    assert np.array_equal(out, expected)
    assert py_hypot(3.0, 4.0) == 5.0 and math.isnan(py_hypot(math.nan, 1.0))
    assert py_hypot(math.nan, math.inf) == math.inf == math.hypot(math.nan, math.inf)
    # negative control: the C library's hypot (numpy's, numba's math.hypot) differs from Python's on some of them,
    # which is why the kernel carries its own
    assert np.count_nonzero(np.hypot(a, b) != expected) > 10


def test_py_min_and_max_keep_pythons_choice_on_a_tie():
    assert math.copysign(1.0, py_max(-0.0, 0.0)) == math.copysign(1.0, max(-0.0, 0.0)) == -1.0
    assert math.copysign(1.0, py_min(0.0, -0.0)) == math.copysign(1.0, min(0.0, -0.0)) == 1.0
    assert py_min(2.0, 1.0) == 1.0 and py_max(1.0, 2.0) == 2.0


def assert_same(fleet: FleetPursuit, refs: list[PurePursuit], commands: list, state) -> None:
    modes = fleet.modes()
    for i, (ref, cmd) in enumerate(zip(refs, commands)):
        assert (fleet.v[i], fleet.omega[i], fleet.left[i], fleet.right[i], modes[i]) == tuple(cmd), i
        assert fleet.state(i) == state(ref), i


CONFIGS = [ControllerConfig(), ControllerConfig(lookahead_distance=0.2, rotate_in_place_angle=0.3, min_speed=0.1),
           ControllerConfig(desired_linear_velocity=0.6, max_angular_velocity=1.0)]


@pytest.mark.parametrize("config", CONFIGS, ids=["default", "tight", "slow"])
def test_random_poses_give_the_reference_commands(config, timed_paths, state):
    """A fleet of 30 random paths; at each of 150 steps every robot gets a random pose near its path, its own
    random schedule time, hold point (or none), speed limit (a slow-down) and a stall (v, omega zeroed after the
    update), one dt for all: commands, modes, progress, planned progress and every piece of state equal."""
    rng = random.Random(11)
    plans = timed_paths(4, 30, min_hops=0)
    refs = [PurePursuit(p, t, limits=LIMITS, config=config) for p, t in plans]
    fleet = FleetPursuit([PurePursuit(p, t, limits=LIMITS, config=config) for p, t in plans])
    clock = [0.0] * len(refs)
    for _ in range(150):
        poses, holds = [], []
        dt = rng.choice([DT, DT, 1.0 / 60.0])
        for i, (path, _) in enumerate(plans):
            k = rng.randrange(len(path))
            poses.append((path[k][0] + rng.gauss(0, 0.05), path[k][1] + rng.gauss(0, 0.05), rng.uniform(-4, 4)))
            clock[i] += rng.choice([0.0, DT, 0.3, -0.1])
            holds.append(rng.choice([None, None, rng.uniform(0.0, refs[i].arc[-1] + 0.1)]))
            fleet.speed[i] = refs[i].speed = rng.choice([LIMITS.max_speed, 0.5 * LIMITS.max_speed])
        pose_array = np.array(poses)
        assert fleet.progress(pose_array).tolist() == [r.progress(q[:2]) for r, q in zip(refs, poses)]
        commands = [r.update(q, c, dt, hold_s=h) for r, q, c, h in zip(refs, poses, clock, holds)]
        fleet.update(pose_array, np.array(clock), dt, np.array([math.nan if h is None else h for h in holds]))
        assert_same(fleet, refs, commands, state)
        for i in range(len(refs)):
            if rng.random() < 0.1:  # a stall, as the simulation applies it
                refs[i].v = refs[i].omega = 0.0
                fleet.v[i] = fleet.omega[i] = 0.0
        t = rng.uniform(-1.0, 20.0)
        assert fleet.reference(t) == [r.reference(t) for r in refs]


def test_closed_loop_gives_the_reference_commands(timed_paths, state):
    """The fleet driven to its goals on the exact unicycle, each robot with a slow spell, a hold point, a stall and
    its clock held for a while: every command equal at every step, every mode seen, the final approach and the
    parking included."""
    rng = random.Random(3)
    plans = timed_paths(2, 25, min_hops=0)
    n = len(plans)
    refs = [PurePursuit(p, t, limits=LIMITS) for p, t in plans]
    fleet = FleetPursuit.from_plans([RobotPlan(str(i), p, t, t[-1]) for i, (p, t) in enumerate(plans)],
                                    limits=LIMITS)
    poses = [(float(p[0][0]) + 0.01, float(p[0][1]) - 0.01, rng.uniform(-math.pi, math.pi)) for p, _ in plans]
    spells = [sorted(rng.uniform(0, 12) for _ in range(8)) for _ in range(n)]
    hold_at = [rng.uniform(0, r.arc[-1]) for r in refs]
    clock = [0.0] * n
    modes = set()
    t, steps = 0.0, 0
    while t < max(p[1][-1] for p in plans) + 20.0 and not (all(r.done for r in refs) and steps > 60):
        holds = []
        for i in range(n):
            s = spells[i]
            fleet.speed[i] = refs[i].speed = 0.4 if s[0] <= t < s[1] else LIMITS.max_speed
            holds.append(hold_at[i] if s[2] <= t < s[3] else None)
            clock[i] += 0.0 if s[6] <= t < s[7] else DT
        commands = [r.update(q, c, DT, hold_s=h) for r, q, c, h in zip(refs, poses, clock, holds)]
        fleet.update(np.array(poses), np.array(clock), DT, np.array([math.nan if h is None else h for h in holds]))
        assert_same(fleet, refs, commands, state)
        for i in range(n):
            modes.add(commands[i].mode)
            v, omega = commands[i].v, commands[i].omega
            if spells[i][4] <= t < spells[i][5]:  # stalled: the wheels held at zero
                refs[i].v = refs[i].omega = fleet.v[i] = fleet.omega[i] = v = omega = 0.0
            poses[i] = integrate_unicycle(poses[i], v, omega, DT)
        t += DT
        steps += all(r.done for r in refs)
    assert fleet.all_done and all(r.done for r in refs)
    assert modes == set(MODES)  # every branch was compared


def test_a_one_ulp_change_is_seen(timed_paths):
    """Negative control: poses one ulp off in x change some commands of the random-pose fleet (the comparisons
    above would see a kernel that rounds once differently)."""
    plans = timed_paths(4, 30, min_hops=0)
    refs = [PurePursuit(p, t, limits=LIMITS) for p, t in plans]
    fleet = FleetPursuit([PurePursuit(p, t, limits=LIMITS) for p, t in plans])
    rng = random.Random(1)
    differs = 0
    for step in range(100):
        poses = [(p[k][0] + rng.gauss(0, 0.05), p[k][1] + rng.gauss(0, 0.05), rng.uniform(-4, 4))
                 for p, _ in plans for k in [rng.randrange(len(p))]]
        commands = [r.update(q, step * DT, DT) for r, q in zip(refs, poses)]
        off = np.array(poses)
        off[:, 0] = np.nextafter(off[:, 0], np.inf)
        fleet.update(off, np.full(len(refs), step * DT), DT, np.full(len(refs), math.nan))
        differs += sum((fleet.v[i], fleet.omega[i]) != (c.v, c.omega) for i, c in enumerate(commands))
        for i, c in enumerate(commands):  # back onto the reference's state, so each step tests one ulp alone
            fleet.v[i], fleet.omega[i] = c.v, c.omega
    assert differs > 0


def test_a_fleet_needs_one_config():
    with pytest.raises(ValueError, match="same limits and config"):
        FleetPursuit([PurePursuit([(0, 0), (1, 0)], [0, 1], limits=LIMITS),
                      PurePursuit([(0, 0), (1, 0)], [0, 1], limits=LIMITS, config=ControllerConfig(min_speed=0.1))])


# -- the gate ------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fleet20():
    world = warehouse(20, seed=3, algorithm="oca")
    plan = plan_fleet(world)
    return plan, build_dependency_graph(plan.robots, 2 * world.robot.radius + plan.schedule.margin)


def lockstep(plans, graph, stalls, *, max_acceleration, dt=0.05, horizon=None):
    """ExecutionGate and FleetGate driven with the same progress (robots that follow their clocks, stalled ones
    standing, late ones catching up at twice the pace), compared after every step; returns the reference."""
    ref = ExecutionGate(plans, graph, max_acceleration=max_acceleration, min_speed=0.05)
    new = FleetGate(plans, graph, max_acceleration=max_acceleration, min_speed=0.05)
    n = len(plans)
    phys = [0.0] * n
    horizon = horizon or max(p.arrival_time for p in plans) + sum(f.duration_s for f in stalls) + 20.0
    index = {p.id: k for k, p in enumerate(plans)}
    t = 0.0
    step = 0
    while t < horizon:
        progress = [ref.schedules[k].arc(phys[k]) for k in range(n)]
        holds = ref.advance(dt if step else 0.0, progress)
        assert new.advance(dt if step else 0.0, progress) == holds
        assert new.clock.tolist() == ref.clock and new.held_s.tolist() == ref.held_s
        assert new.holding.tolist() == ref.holding and new._speed.tolist() == ref._speed
        assert new._next.tolist() == ref._next and new._history == ref._history and new.time == ref.time
        for k in range(n):
            if any(f.active(t) and index[f.robot] == k for f in stalls):
                continue
            phys[k] = min(ref.clock[k], phys[k] + (2 * dt if phys[k] < ref.clock[k] - dt else dt))
        t += dt
        step += 1
    return ref


@pytest.mark.parametrize("max_acceleration", [math.inf, 1.0])
def test_the_compiled_gate_gives_the_reference_clocks(fleet20, max_acceleration):
    """The 20-robot fleet with seeded random stalls: every hold point, clock, held time, ideal-robot speed and the
    delay history equal at every step, and robots were held (clocks that never stop would test little)."""
    plan, graph = fleet20
    makespan = max(r.arrival_time for r in plan.robots)
    held = []
    for seed in (1, 2):
        stalls = random_stalls(6, [r.id for r in plan.robots], makespan, seed=seed)
        ref = lockstep(plan.robots, graph, stalls, max_acceleration=max_acceleration)
        held.append(max(ref.held_s))
    assert max(held) > 0.5, held


def test_the_compiled_gate_brakes_and_restarts_as_the_reference():
    """One robot held mid-drive (the hold costs a stop and a restart at 1 m/s^2) behind a stalled one, with
    dt of 1 ms: the same clocks to the bit."""
    plans = [RobotPlan("a", ((20.0, 0.0), (21.0, 0.0)), (0.0, 1.0), 1.0),
             RobotPlan("b", ((0.0, 0.0), (10.0, 0.0), (10.0, 0.0), (12.0, 0.0)), (0.0, 10.0, 11.0, 13.0), 13.0)]
    graph = DependencyGraph(("a", "b"), (Dependency(0, 1.0, 1, 5.0), Dependency(0, 1.0, 1, 10.5)), 2, 1, 0, 0)
    ref = lockstep(plans, graph, [Fault("a", "stall", 0.0, 8.0)], max_acceleration=1.0, dt=0.01, horizon=25.0)
    assert ref.held_s[1] > 2.0 and ref.delay_at(1, 25.0) > ref.held_s[1]  # held, and the restart cost time


def test_a_gate_without_a_graph_holds_nobody():
    plans = [RobotPlan("a", ((0.0, 0.0), (1.0, 0.0)), (0.0, 1.0), 1.0)]
    gate = FleetGate(plans, None, max_acceleration=1.0)
    assert gate.advance(0.5, [0.2]) == [None] and gate.clock.tolist() == [0.5] and gate.time == 0.5
