"""The execution layer without physics: the dependency graph orders every close pair, is acyclic, and the gate
holds robots so that a stalled robot is never run into (checked by an independent sampler), while open
execution lets the same stall bring robots together (the negative control)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planner import load_world, plan_fleet
from planner.plan import RobotPlan
from planner.scenarios import warehouse
from sim.execution import GRAZE_TOLERANCE, Dependency, DependencyGraph, ExecutionGate, build_dependency_graph
from sim.faults import Fault, random_stalls

ROOT = Path(__file__).resolve().parents[2]


def positions(plan: RobotPlan, t: np.ndarray) -> np.ndarray:
    """The plan's position at each time (linear between vertices; at the start before, at the goal after)."""
    ts = np.asarray(plan.times, dtype=float)
    pts = np.asarray(plan.path, dtype=float)
    return np.column_stack([np.interp(t, ts, pts[:, 0]), np.interp(t, ts, pts[:, 1])])


@pytest.fixture(scope="module")
def fleets():
    out = {}
    for name, world in (("warehouse", load_world(ROOT / "worlds" / "warehouse.json")),
                        ("random-20", warehouse(20, seed=3, algorithm="oca"))):
        plan = plan_fleet(world)
        distance = 2 * world.robot.radius + plan.schedule.margin
        out[name] = (plan, distance, build_dependency_graph(plan.robots, distance))
    return out


@pytest.mark.parametrize("name", ["warehouse", "random-20"])
def test_the_graph_is_acyclic(fleets, name):
    plan, _, graph = fleets[name]
    graph.check_acyclic()
    assert graph.fallback_pairs == 0 and len(graph.edges) > 0
    assert all(e.first_time <= e.then_time + 1e-9 for e in graph.edges)  # edges follow planned time


def test_the_acyclic_check_can_fail():
    """Negative control: a hand-made pair of dependencies that wait on each other is a deadlock."""
    graph = DependencyGraph(("a", "b"), (Dependency(0, 5.0, 1, 1.0), Dependency(1, 5.0, 0, 1.0)), 0, 0, 0, 0)
    with pytest.raises(RuntimeError, match="cycle"):
        graph.check_acyclic()


def test_a_dependency_back_in_plan_time_is_checked_by_sorting():
    """A dependency that goes back in plan time is not proven acyclic by the time order: the events are sorted,
    which accept it alone (no cycle: b's earlier point waits on a's later one) and reject it where a forward
    dependency closes a loop through it."""
    back = Dependency(0, 5.0, 1, 1.0)
    DependencyGraph(("a", "b"), (back,), 0, 0, 0, 0).check_acyclic()
    with pytest.raises(RuntimeError, match="cycle"):  # b then a, both forward in their own order, close it:
        # a reached 5 -> b passed 1 -> b reached 2 -> a passed 4 -> a reached 5
        DependencyGraph(("a", "b"), (back, Dependency(1, 2.0, 0, 4.0)), 0, 0, 0, 0).check_acyclic()


@pytest.mark.parametrize("name", ["warehouse", "random-20"])
def test_every_pair_of_robots_whose_plans_come_close_is_ordered(fleets, name):
    """Independent sampler: whenever robot i is at a point at time ti and robot j comes within
    2 radius + margin - graze of that point later, at tj > ti, some dependency makes j wait there until i has
    come that far: (i, f) -> (j, t) with f >= ti and t <= tj."""
    plan, distance, graph = fleets[name]
    horizon = max(r.arrival_time for r in plan.robots)
    t = np.arange(0.0, horizon + 0.1, 0.1)
    pos = [positions(r, t) for r in plan.robots]
    edges: dict[tuple[int, int], np.ndarray] = {}
    for e in graph.edges:
        edges.setdefault((e.first, e.then), []).append((e.first_time, e.then_time))
    checked = 0
    for i in range(len(plan.robots)):
        for j in range(len(plan.robots)):
            if i == j:
                continue
            d = np.hypot(pos[i][:, None, 0] - pos[j][None, :, 0], pos[i][:, None, 1] - pos[j][None, :, 1])
            ki, kj = np.nonzero((d < distance - GRAZE_TOLERANCE) & (t[:, None] < t[None, :]))
            # moments after a robot parked for ever at its goal need nothing: it never moves again
            moving = t[ki] < plan.robots[i].arrival_time
            ki, kj = ki[moving], kj[moving]
            if not len(ki):
                continue
            pairs = np.asarray(edges.get((i, j), []), dtype=float).reshape(-1, 2)
            assert len(pairs), (plan.robots[i].id, plan.robots[j].id)
            ok = ((pairs[None, :, 0] >= t[ki, None] - 1e-9) & (pairs[None, :, 1] <= t[kj, None] + 1e-9)).any(axis=1)
            assert ok.all(), (plan.robots[i].id, plan.robots[j].id, t[ki[~ok][:3]], t[kj[~ok][:3]])
            checked += len(ki)
    assert checked > 100  # the fleets do share space


def kinematic_run(plan, graph, faults, *, dt=0.05, max_acceleration=math.inf, gate_class=ExecutionGate):
    """Robots that track their schedule clock perfectly, except that a stalled robot stops and afterwards
    catches up at twice the plan's pace; the gate (graph, its clocks stopping and
    starting at max_acceleration [m/s^2]) or no gate (None) sets the clocks. Returns the
    positions over time and the gate."""
    n = len(plan.robots)
    gate = gate_class(plan.robots, graph, max_acceleration=max_acceleration, min_speed=0.05)
    phys = [0.0] * n  # the plan time each robot has physically reached
    horizon = max(r.arrival_time for r in plan.robots) + sum(f.duration_s for f in faults) + 30.0
    index = {r.id: k for k, r in enumerate(plan.robots)}
    trace = []
    t = 0.0
    while t < horizon:
        progress = [gate.schedules[k].arc(phys[k]) for k in range(n)]
        if graph is None:
            gate.clock = [t] * n
        else:
            gate.advance(dt, progress)
        for k in range(n):
            if any(f.active(t) and index[f.robot] == k for f in faults):
                continue
            phys[k] = min(gate.clock[k], phys[k] + (2 * dt if phys[k] < gate.clock[k] - dt else dt))
        trace.append([positions(plan.robots[k], np.array([phys[k]]))[0] for k in range(n)])
        if graph is not None:  # the invariant: no robot beyond a plan point whose predecessors are not done
            for e in graph.edges:
                if gate.schedules[e.then].arc(phys[e.then]) > gate.schedules[e.then].arc(e.then_time) + 1e-6:
                    assert gate.reached(e.first, e.first_time), e
        t += dt
    return np.asarray(trace), gate


def min_gap(trace: np.ndarray) -> float:
    n = trace.shape[1]
    best = math.inf
    for i in range(n):
        for j in range(i + 1, n):
            best = min(best, float(np.min(np.hypot(*(trace[:, i] - trace[:, j]).T))))
    return best


def test_a_stall_is_waited_for_under_adg_and_run_into_under_open(fleets):
    plan, distance, graph = fleets["warehouse"]
    # dock2 stopped for 6 s at t = 8 s: under open execution a robot that passes its place later drives into it
    found = None
    for robot in plan.robots:
        for start in (4.0, 8.0, 12.0):
            stall = [Fault(robot.id, "stall", start, 6.0)]
            open_trace, _ = kinematic_run(plan, None, stall)
            if min_gap(open_trace) < 2 * 0.3:
                found = stall
                break
        if found:
            break
    assert found is not None, "no single stall makes open execution collide: the negative control is missing"
    adg_trace, gate = kinematic_run(plan, graph, found)
    assert min_gap(adg_trace) >= distance - GRAZE_TOLERANCE - 0.05  # sampled every 0.05 s at <= 1 m/s
    assert max(gate.held_s) > 0.5  # somebody did wait for the stalled robot


@pytest.mark.parametrize("max_acceleration", [math.inf, 1.0])  # the clock standing still, or stopping and starting
def test_seeded_random_stalls_never_bring_robots_together_under_adg(fleets, max_acceleration):
    plan, distance, graph = fleets["random-20"]
    makespan = max(r.arrival_time for r in plan.robots)
    for seed in range(3):
        faults = random_stalls(3, [r.id for r in plan.robots], makespan, seed=seed)
        trace, _ = kinematic_run(plan, graph, faults, max_acceleration=max_acceleration)
        assert min_gap(trace) >= distance - GRAZE_TOLERANCE - 0.05, (seed, faults)


class EveryClockRated(ExecutionGate):
    """The gate without its shortcut for free robots: every clock through _rate and the schedule look-ups."""

    def _runs_on(self, i, limit):
        return False


@pytest.mark.parametrize("max_acceleration", [math.inf, 1.0])
def test_the_shortcut_for_free_robots_gives_the_very_same_clocks(fleets, max_acceleration):
    plan, _, graph = fleets["random-20"]
    makespan = max(r.arrival_time for r in plan.robots)
    faults = random_stalls(3, [r.id for r in plan.robots], makespan, seed=1)
    _, fast = kinematic_run(plan, graph, faults, max_acceleration=max_acceleration)
    _, rated = kinematic_run(plan, graph, faults, max_acceleration=max_acceleration, gate_class=EveryClockRated)
    assert fast.clock == rated.clock and fast.held_s == rated.held_s and fast._history == rated._history
    assert max(fast.held_s) > 0.0  # somebody was held (clocks that never stop would test little)
    # negative control: a shortcut that wrongly calls every robot free drives one past a hold point (the run's
    # invariant fails)
    wrong = type("AlwaysFree", (ExecutionGate,), {"_runs_on": lambda self, i, limit: True})
    with pytest.raises(AssertionError):
        kinematic_run(plan, graph, faults, max_acceleration=max_acceleration, gate_class=wrong)


def test_without_faults_adg_holds_nobody_long(fleets):
    """On the nominal plan the dependencies are met in time: clocks stay within a control step of real time."""
    plan, _, graph = fleets["random-20"]
    _, gate = kinematic_run(plan, graph, [])
    assert max(gate.held_s) <= 0.1


def test_a_stay_is_satisfied_only_when_its_time_has_come():
    """A robot waiting at a vertex has reached a plan time inside the wait only once its own clock has."""
    plan = RobotPlan("a", ((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (2.0, 0.0)), (0.0, 1.0, 3.0, 4.0), 2.0)
    gate = ExecutionGate([plan], None)
    gate.progress = [1.0]
    gate.clock = [1.5]
    assert gate.reached(0, 1.0) and not gate.reached(0, 2.5)
    gate.clock = [2.5]
    assert gate.reached(0, 2.5) and not gate.reached(0, 3.5)


# -- the restart a hold costs --------------------------------------------------------------------------------------
#: Robot "b" drives 10 m at 1 m/s in 10 s and may not pass its plan point at 5 s before robot "a" (which stands
#: in for any predecessor) has reached the end of its plan.
HOLD_PLANS = [RobotPlan("a", ((20.0, 0.0), (21.0, 0.0)), (0.0, 1.0), 1.0),
              RobotPlan("b", ((0.0, 0.0), (10.0, 0.0)), (0.0, 10.0), 10.0)]
HOLD_GRAPH = DependencyGraph(("a", "b"), (Dependency(0, 1.0, 1, 5.0),), 2, 1, 0, 0)


def held_robot(release_s: float, *, max_acceleration: float = 1.0, top_speed=lambda t: 1.0, accel: float = 1.0,
               overshoot: float = 0.0, dt: float = 0.001):
    """Robot b as a point of the drive limits (1 m/s^2), given an independent rule: as fast as it may (at most
    top_speed(t) [m/s]) without passing the hold point, braking to it at the limit; robot a is done from release_s
    [s] on. b speeds up at accel [m/s^2], is measured overshoot [m] ahead while at the hold point, starts at the
    plan's 1 m/s and drives through its last point, as the plan does. Returns when b passed its last point [s],
    the gate, and b's largest lead over its clock's plan position [m]."""
    gate = ExecutionGate(HOLD_PLANS, HOLD_GRAPH, max_acceleration=max_acceleration, min_speed=0.05)
    s = t = 0.0
    v = 1.0
    holds: list[float | None] = [None, None]
    lead = -math.inf
    while s < 10.0 - 1e-9:
        measured = s + (overshoot if holds[1] is not None and s >= holds[1] else 0.0) if t else s
        holds = gate.advance(dt if t else 0.0, [1.0 if t >= release_s else 0.0, measured])
        brake = math.inf if holds[1] is None else max(math.sqrt(2.0 * 1.0 * max(holds[1] - s, 0.0)), 0.05)
        v = min(v + accel * dt, top_speed(t), brake)
        if holds[1] is not None and s + v * dt >= holds[1]:
            s, v = holds[1], 0.0  # at the hold point: at rest
        s += v * dt
        t += dt
        lead = max(lead, s - gate.schedules[1].arc(gate.clock[1]))
    return t, gate, lead


@pytest.mark.parametrize("release_s, arrival_s, inherited_s", [
    (8.0, 13.5, 3.5),  # at rest at the hold point from 5.5 s, waits to 8 s, 1 s back up to speed costs 0.5 s
    (5.5, 11.0, 1.0),  # let go as it comes to rest: 0.5 s lost braking, 0.5 s getting back up to speed
    (0.0, 10.0, 0.0),  # never held: on the plan
])
def test_the_clock_after_a_hold_counts_the_stop_and_the_restart(release_s, arrival_s, inherited_s):
    """A held robot brakes before the hold point and starts again from rest: its schedule clock runs as such a
    robot moves, so the delay it inherits is the physical one and its deviation from that schedule is ~0."""
    arrival, gate, lead = held_robot(release_s)
    assert arrival == pytest.approx(arrival_s, abs=0.02)
    assert gate.delay_at(1, arrival) == pytest.approx(inherited_s, abs=0.02)
    assert abs(gate.clock_at(1, arrival) - 10.0) < 0.02  # on its shifted schedule at the goal
    assert lead < 0.01  # and never ahead of its clock: the clock does not hold back a robot that can go
    assert gate.held_s[1] == pytest.approx(max(release_s - 5.5, 0.0), abs=0.03)  # stood still at 5 m only


def test_a_robot_quicker_than_the_ideal_one_is_not_held_back_by_its_clock():
    """A robot that gets back up to speed at 2 m/s^2 (the gate assumes 1) loses 0.25 s restarting, not 0.5 s:
    its clock is never behind where it is, so it inherits 3.25 s and is on its schedule at the goal."""
    arrival, gate, lead = held_robot(8.0, accel=2.0)
    assert arrival == pytest.approx(13.25, abs=0.02)
    assert gate.delay_at(1, arrival) == pytest.approx(3.25, abs=0.02)
    assert lead < 0.01


def test_a_robot_measured_past_its_hold_point_restarts_from_rest_on_its_clock():
    """Physical robots stop a centimetre or two past a hold point: its clock comes up to that place, but the
    ideal robot still starts from rest, so the restart is inherited and the robot is on its schedule."""
    arrival, gate, _ = held_robot(8.0, overshoot=0.02)
    assert arrival == pytest.approx(13.5, abs=0.02)
    assert abs(gate.clock_at(1, arrival) - 10.0) < 0.05


def test_without_the_restart_the_held_robot_is_off_its_schedule():
    """Negative control: a clock that only stands still while held (no acceleration limit) leaves the stop and the
    restart unaccounted: 0.5 s off at the goal, as much again at every further hold."""
    arrival, gate, _ = held_robot(8.0, max_acceleration=math.inf)
    assert arrival == pytest.approx(13.5, abs=0.02)
    assert gate.delay_at(1, arrival) == pytest.approx(3.0, abs=0.02)
    assert arrival - gate.delay_at(1, arrival) - 10.0 == pytest.approx(0.5, abs=0.02)


@pytest.mark.parametrize("release_s, slow_from_s, inherited_s", [(8.0, 8.0, 3.5), (0.0, 0.0, 0.0)])
def test_a_robot_slow_of_itself_is_still_late_on_its_clock(release_s, slow_from_s, inherited_s):
    """Negative control: a robot at half speed from slow_from_s (a fault, no dependency) inherits only what an
    ideal robot would have lost to the hold, so its own lateness shows against its schedule."""
    arrival, gate, _ = held_robot(release_s, top_speed=lambda t: 0.5 if t >= slow_from_s else 1.0)
    assert gate.delay_at(1, arrival) == pytest.approx(inherited_s, abs=0.02)
    assert gate.clock_at(1, arrival) - 10.0 > 4.0  # more than 4 s late on its shifted schedule


#: A drive to (1, 0), a stay there from 1 s to 3 s (the vertex three times: arrival, a middle copy, departure),
#: a drive on to (2, 0) by 4 s.
STAY_PLAN = RobotPlan("a", ((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (1.0, 0.0), (2.0, 0.0)), (0.0, 1.0, 2.0, 3.0, 4.0), 4.0)
STAY_GROUPS = [[0], [1, 2, 3], [4]]


@pytest.mark.parametrize("depart_s, deviation_s", [(5.0, 0.0), (6.0, 1.0)])
def test_a_stays_middle_copy_is_read_on_the_clock(depart_s, deviation_s):
    """The robot inherited 2 s before the stay and arrives at 3 s (1 s on its clock); its middle copy (planned
    at 2 s) is on time if it is still there when its clock reads 2 s: 0 s off when it leaves at 5 s (3 s on its
    clock), and a departure 1 s late is 1 s off."""
    gate = ExecutionGate([STAY_PLAN], None)
    gate._history[0] += [(0.2, 0.0), (0.5, 2.0)]  # held 2 s by 0.5 s
    assert gate.deviation(0, STAY_GROUPS, [0.0, 3.0, 6.0 + depart_s - 5.0], [0.0, depart_s, None]) == (
        pytest.approx(deviation_s))
    # Negative control, the old reading: the middle copy clipped into the stay in simulated time (at 3 s, 1 s
    # on the clock) is 1 s early though the robot stood there all along.
    middle = min(max(2.0, 3.0), depart_s)
    assert abs(gate.clock_at(0, middle) - 2.0) == pytest.approx(1.0)
