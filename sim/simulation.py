"""The simulation loop: one PyBullet client, 240 Hz fixed steps, control at a divisor rate, checks every step.

``simulate(world, plan)`` builds the scene and the robots, follows the plan's timed paths with one
pure-pursuit controller per robot (all of them, and the execution gate, stepped as one compiled call per control
step: sim.fleet_control), monitors every physics step, optionally renders a video, and returns a
:class:`SimResult`. It never plans: the paths and times come from ``planner`` as a FleetPlan.

Execution (``sim.execution``): under ``adg`` (the default) each controller follows its robot's schedule clock,
which the dependency graph holds while the robots its plan comes after have not got far enough; under
``open`` every clock is the simulated time. Faults (``sim.faults``) act at the control rate: a stall commands
the wheels to zero, a slow-down scales the controller's speed limit, a slip changes the wheels' friction.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from itertools import chain
from pathlib import Path

import numpy as np
import pybullet as p

from planner.plan import FleetPlan, RobotPlan
from sim.config import SimConfig, sim_config
from sim.execution import DependencyGraph, ExecutionGate, build_dependency_graph
from sim.faults import Fault, fault_allowance
from sim.fleet_control import FleetGate, FleetPursuit, FleetStep
from sim.kinematics import yaw_of
from sim.monitor import Monitor
from sim.pure_pursuit import DriveLimits
from sim.recorder import Recorder, Recording
from sim.robot import FleetDrive, Robot

log = logging.getLogger(__name__)

#: Default time limit: this factor times the latest planned arrival, plus TIME_LIMIT_MARGIN_S.
TIME_LIMIT_FACTOR = 1.5
TIME_LIMIT_MARGIN_S = 10.0


@dataclass(frozen=True)
class RobotResult:
    """What one robot did, measured in physics."""

    id: str
    reached: bool
    arrival_time_s: float | None
    planned_arrival_time_s: float
    max_arrival_deviation_s: float | None
    min_clearance_m: float
    """Smallest gap [m] to any obstacle, wall or robot."""
    min_obstacle_clearance_m: float
    min_robot_clearance_m: float | None
    distance_travelled_m: float
    vertex_times_s: tuple[float | None, ...]
    """Actual time at each plan vertex (None: not reached)."""
    dependency_wait_s: float = 0.0
    """Time [s] the execution layer held the robot's schedule clock (waiting for robots its plan comes after)."""

    @property
    def delay_s(self) -> float | None:
        """Actual minus planned arrival [s] (None when it did not arrive)."""
        return None if self.arrival_time_s is None else self.arrival_time_s - self.planned_arrival_time_s

    def to_metrics(self) -> dict:
        """The per-robot fields of metrics.json."""
        def r(v, nd=4):
            return None if v is None else round(float(v), nd)
        return {"id": self.id, "reached": self.reached, "arrival_time_s": r(self.arrival_time_s),
                "planned_arrival_time_s": r(self.planned_arrival_time_s), "delay_s": r(self.delay_s),
                "dependency_wait_s": r(self.dependency_wait_s),
                "max_arrival_deviation_s": r(self.max_arrival_deviation_s),
                "min_clearance_m": r(self.min_clearance_m), "distance_travelled_m": r(self.distance_travelled_m)}


@dataclass(frozen=True)
class SimResult:
    """A finished run: the figures of metrics.json plus the verdict."""

    world: str
    algorithm: str
    sim_time_s: float
    wall_time_s: float
    robots: tuple[RobotResult, ...]
    robot_obstacle_contacts: int
    robot_robot_contacts: int
    contact_events: tuple[dict, ...]
    failures: tuple[str, ...]
    """Why the run failed, one line per check (empty when it passed)."""
    arrival_tolerance_s: float
    time_limit_s: float
    frames: int = 0
    video: str | None = None
    execution: str = "adg"
    faults: tuple[Fault, ...] = ()
    """The faults applied, as injected."""
    graph: DependencyGraph | None = None
    """The execution layer's dependency graph (None under open execution)."""
    recording: Recording | None = None
    """The 10 Hz record of every robot (sim.recorder), when simulate was asked to record."""
    physics_time_s: float = 0.0
    """Wall time [s] spent inside PyBullet's stepSimulation (the rest of wall_time_s is ours)."""
    pose_reads: int = 0
    """Robot poses the monitor read (robots x physics steps with every step read; fewer under the adaptive
    observation, sim.monitor)."""

    @property
    def passed(self) -> bool:
        return not self.failures

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def to_metrics(self) -> dict:
        """metrics.json: exactly the fields of the spec."""
        return {
            "world": self.world, "algorithm": self.algorithm,
            "sim_time_s": round(self.sim_time_s, 4), "wall_time_s": round(self.wall_time_s, 3),
            "real_time_factor": round(self.real_time_factor, 2),
            "execution": self.execution, "execution_graph": None if self.graph is None else self.graph.to_dict(),
            "faults": [f.to_dict() for f in self.faults],
            "contacts": {"robot_obstacle": self.robot_obstacle_contacts, "robot_robot": self.robot_robot_contacts,
                         "events": list(self.contact_events)},
            "robots": [r.to_metrics() for r in self.robots],
        }


def start_pose(plan: RobotPlan) -> tuple[float, float, float]:
    """Where a robot starts: path[0], facing start_heading or else its first path segment.

    >>> start_pose(RobotPlan("a", ((0.0, 0.0), (0.0, 0.0), (0.0, 2.0)), (0.0, 1.0, 3.0), 2.0))
    (0.0, 0.0, 1.5707963267948966)
    """
    x, y = plan.path[0]
    if plan.start_heading is not None:
        return (float(x), float(y), float(plan.start_heading))
    for qx, qy in plan.path[1:]:
        if math.hypot(qx - x, qy - y) > 1e-9:
            return (float(x), float(y), math.atan2(qy - y, qx - x))
    return (float(x), float(y), 0.0)


def positions(states: list) -> np.ndarray:
    """(n, 2) centres [m] of PyBullet (position, orientation) states.

    >>> positions([((1.0, 2.0, 0.1), (0.0, 0.0, 0.0, 1.0))]).tolist()
    [[1.0, 2.0]]
    """
    return np.array([pos[:2] for pos, _ in states], dtype=float).reshape(-1, 2)


def default_time_limit(plan: FleetPlan, allowance_s: float = 0.0) -> float:
    """1.5 x the latest planned arrival + 10 s [s], plus the faults' allowance [s]."""
    latest = max((r.arrival_time for r in plan.robots), default=0.0)
    return TIME_LIMIT_FACTOR * latest + TIME_LIMIT_MARGIN_S + allowance_s


def allowance(world, faults: tuple[Fault, ...]) -> float:
    """How late [s] the faults may make a robot of world arrive (sim.faults.fault_allowance, one stop and start
    per stall taken from the robot's speed and acceleration limits)."""
    return fault_allowance(faults, stop_and_go_s=world.robot.max_speed / world.robot.max_acceleration)


def separation(world, plan: FleetPlan) -> float:
    """The centre distance [m] the plan keeps between robots (2 radius + the schedule margin), which the
    execution layer's dependency graph preserves; a hand-made plan without one: the bodies' 2 radius."""
    allowed = plan.metrics.get("allowed_distance_m")
    return float(allowed) if allowed is not None else 2.0 * world.robot.radius


def simulate(world, plan: FleetPlan, *, config: SimConfig | None = None, seed: int = 0,
             time_limit_s: float | None = None, video: str | Path | None = None,
             progress: Callable[[float], None] | None = None, title: str = "", record: bool = False) -> SimResult:
    """Simulate the fleet following plan in world; returns the measured result (never raises on a failed check).

    progress, when given, is called with the simulated time [s] about ten times per simulated second.
    record: keep a 10 Hz record of every robot (SimResult.recording, for sim.figure and sim.trace).
    """
    cfg = config or sim_config(world)
    phys = cfg.physics
    faults = cfg.execution.faults
    limit = time_limit_s or phys.time_limit_s or default_time_limit(plan, allowance(world, faults))
    graph = None
    if cfg.execution.execution == "adg":
        graph = build_dependency_graph(plan.robots, separation(world, plan))
        graph.check_acyclic()
    dt = phys.dt
    steps_per_control = phys.steps_per_control
    control_dt = dt * steps_per_control
    max_steps = int(math.ceil(limit * phys.physics_hz - 1e-9))
    rng = np.random.default_rng(seed)
    started = time.perf_counter()
    client = p.connect(p.DIRECT)
    renderer = None
    try:
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
        p.setPhysicsEngineParameter(fixedTimeStep=dt, numSubSteps=0, numSolverIterations=phys.solver_iterations,
                                    deterministicOverlappingPairs=1, enableConeFriction=0,
                                    contactBreakingThreshold=0.001, physicsClientId=client)
        from sim.scene import build_scene, without_camera  # local: keeps `import sim.simulation` light for --help
        if video is None or cfg.render.view != "3d":  # only the 3d view's frames are camera images
            without_camera(client)
        scene = build_scene(world, phys, client=client, visual=video is not None)
        robots: list[Robot] = []
        limits = DriveLimits.from_robot(world.robot)
        for i, rplan in enumerate(plan.robots):
            x, y, yaw = start_pose(rplan)
            if phys.start_position_noise > 0:
                x, y = (float(v) for v in np.array([x, y]) + rng.normal(0.0, phys.start_position_noise, 2))
            robots.append(Robot.spawn(rplan.id, world.robot, (x, y, yaw), client=client, index=i,
                                      wheel_friction=phys.wheel_friction, caster_friction=phys.caster_friction,
                                      visual=video is not None))
        fleet = FleetPursuit.from_plans(plan.robots, limits=limits, config=cfg.controller)
        monitor = Monitor(world, plan.robots, [r.body for r in robots], scene, phys, finished=fleet.done)
        if video is not None:
            from sim.render import VideoRenderer
            renderer = VideoRenderer(video, world, plan.robots, cfg.render, client=client, title=title)
        frame_period = 1.0 / cfg.render.fps
        next_frame = 0.0
        progress_every = max(1, phys.physics_hz // 10)
        recorder = None
        if record or renderer is not None:
            recorder = Recorder(world, plan.robots, tolerance_s=phys.arrival_tolerance_s,
                                allowance_s=allowance(world, faults))
        n = len(plan.robots)
        faulted = [""] * n

        bodies = [r.body for r in robots]
        get_pose = p.getBasePositionAndOrientation

        def read_states() -> list:
            """Every robot's (position, orientation): one call per body, the fewest PyBullet allows (the client
            passed positionally: a keyword costs ~15% of the call)."""
            return [get_pose(body, client) for body in bodies]

        gate = FleetGate(plan.robots, graph, max_acceleration=limits.max_acceleration,
                         min_speed=cfg.controller.min_speed)
        index = {r.id: k for k, r in enumerate(plan.robots)}
        by_robot: list[list[Fault]] = [[] for _ in plan.robots]
        for fault in faults:
            by_robot[index[fault.robot]].append(fault)
        with_faults = [i for i in range(n) if by_robot[i]]  # a robot without keeps its speed, friction and label
        speed = fleet.speed.copy()
        slipping = [False] * n
        # the control step: poses, gate, pursuit and the wheel targets as ground speeds [m/s] (monitor.commanded)
        control = FleetStep(fleet, gate, gated=graph is not None, wheel_radius=world.robot.wheel_radius,
                            commanded=monitor.commanded)
        commanded = monitor.commanded
        drive = FleetDrive(robots)

        def observe(t: float, states: list):
            monitor.flush()  # the counts and events up to now
            pose = [(pos[0], pos[1], yaw_of(orn)) for pos, orn in states]
            speeds = [math.hypot(*p.getBaseVelocity(body, physicsClientId=client)[0][:2]) for body in bodies]
            return recorder.observe(t, pose, speeds, modes=fleet.modes(), holding=gate.holding, faults=faulted,
                                    progress=fleet.progress(np.array(pose).reshape(-1, 3)).tolist(),
                                    planned=fleet.reference(t), counts=monitor.counts, events=monitor.events)

        perf_counter, step_simulation = time.perf_counter, p.stepSimulation
        observing = renderer is not None or record  # a video frame or the record may fall due on a step
        states = read_states()
        watch: np.ndarray | None = None  # the robots read between control steps (None: all)
        watched: list[int] | None = None  # their bodies
        all_done = False
        step = 0
        t = 0.0
        physics = 0.0
        while step < max_steps:
            t = step * dt
            if step % steps_per_control == 0:  # the fleet's control step (sim.fleet_control)
                stalled = []
                for i in with_faults:
                    active = [f for f in by_robot[i] if f.active(t)]
                    faulted[i] = "+".join(f.kind for f in active)
                    slow = [f.value for f in active if f.kind == "slow"]
                    fleet.speed[i] = speed[i] * min(slow, default=1.0)
                    slip = [f.value for f in active if f.kind == "slip"]
                    if bool(slip) != slipping[i]:
                        robots[i].set_wheel_friction(slip[0] if slip else phys.wheel_friction)
                        slipping[i] = bool(slip)
                    if any(f.kind == "stall" for f in active):
                        stalled.append(i)
                all_done = control(np.fromiter(chain.from_iterable(chain.from_iterable(states)), float,
                                               7 * n).reshape(n, 7), t, control_dt if step else 0.0, control_dt)
                left, right = fleet.left, fleet.right
                for i in stalled:  # the wheels are held at zero: the robot stands
                    fleet.v[i] = fleet.omega[i] = left[i] = right[i] = commanded[i] = 0.0
                drive(left.tolist(), right.tolist())
            # -- observation (sim.recorder): the video frame and the 10 Hz record ------------------------
            if observing:
                frame_due = renderer is not None and t >= next_frame - dt / 2
                record_due = record and recorder.due(t, dt)
            if observing and (frame_due or record_due):
                if watch is not None:  # some poses were left unread: the frame and the record show all
                    states = read_states()
                seen = observe(t, states)
                if record_due:
                    recorder.record(seen)
                if frame_due:
                    renderer.frame(t, positions(states), seen)
                    next_frame += frame_period
            tick = perf_counter()
            step_simulation(client)
            physics += perf_counter() - tick
            step += 1
            t = step * dt
            if watch is None or step % steps_per_control == 0:
                states = read_states()
                monitor.step(t, [pos for pos, _ in states])
                if monitor.watch is not watch:
                    watch = monitor.watch
                    watched = None if watch is None else [bodies[i] for i in watch]
            else:  # the robots nothing can happen to before the next control step stay unread (sim.monitor)
                monitor.step(t, [get_pose(body, client)[0] for body in watched], watch)
            if progress is not None and step % progress_every == 0:
                progress(t)
            if all_done:  # the arrivals must be up to date to end on the very step the last robot came to rest
                monitor.flush()
                if monitor.arrivals.all_reached_goal():
                    break
        monitor.flush()
        if watch is not None:
            states = read_states()
        poses = positions(states)
        if record and recorder.due(t, dt):  # the final state, when it falls on the record's clock
            recorder.record(observe(t, states))
        if renderer is not None:
            renderer.frame(t, poses, observe(t, states))  # the final state
        sim_time = step * dt
        frames = renderer.frames if renderer is not None else 0
    finally:
        if renderer is not None:
            renderer.close()
        p.disconnect(physicsClientId=client)
    wall = time.perf_counter() - started
    log.debug("simulated %.2f s of %s in %.2f s wall (%d contact reads)", sim_time, world.name, wall,
              monitor.contact_reads)
    result = _result(world, plan, monitor, poses, sim_time, wall, limit, phys.arrival_tolerance_s,
                     frames, None if video is None else str(video), cfg, graph, gate, physics)
    return replace(result, recording=recorder.recording()) if record else result


def _result(world, plan: FleetPlan, monitor: Monitor, poses: np.ndarray, sim_time: float,
            wall: float, limit: float, tolerance: float, frames: int, video: str | None, cfg: SimConfig,
            graph: DependencyGraph | None, gate: ExecutionGate, physics_s: float = 0.0) -> SimResult:
    robots: list[RobotResult] = []
    failures: list[str] = []
    goal_tol = monitor.config.vertex_tolerance
    faults = cfg.execution.faults
    late_by = allowance(world, faults)
    arrivals = monitor.arrivals.finish()
    for i, (rplan, arrival) in enumerate(zip(plan.robots, arrivals)):
        gx, gy = rplan.path[-1]
        parked = math.hypot(poses[i, 0] - gx, poses[i, 1] - gy) <= goal_tol
        reached = arrival.reached_goal and parked
        deviation = arrival.max_deviation_s
        if graph is not None:  # against the robot's schedule clock: plan + inherited delay (0 if never held)
            tracked = monitor.arrivals
            deviation = gate.deviation(i, tracked.places[i].groups, tracked.arrive[i], tracked.depart[i])
        robot_gap = float(monitor.min_robot_gap[i]) if len(plan.robots) > 1 else None
        obstacle_gap = float(monitor.min_obstacle_gap[i])
        robots.append(RobotResult(
            id=rplan.id, reached=reached, arrival_time_s=arrival.arrival_time_s if reached else None,
            planned_arrival_time_s=float(rplan.arrival_time), max_arrival_deviation_s=deviation,
            min_clearance_m=min(obstacle_gap, robot_gap if robot_gap is not None else math.inf),
            min_obstacle_clearance_m=obstacle_gap, min_robot_clearance_m=robot_gap,
            distance_travelled_m=float(monitor.distance[i]), vertex_times_s=arrival.vertex_times_s,
            dependency_wait_s=float(gate.held_s[i])))
        if not reached:
            where = f"{math.hypot(poses[i, 0] - gx, poses[i, 1] - gy):.2f} m from it"
            failures.append(f"robot {rplan.id} did not reach its goal within {limit:.1f} s ({where})")
        elif faults:  # the plan's times cannot hold: each arrival may be late by the faults' time, no more
            latest = rplan.arrival_time + late_by + tolerance
            if arrival.arrival_time_s > latest + 1e-9:
                failures.append(f"robot {rplan.id} arrived at {arrival.arrival_time_s:.2f} s, later than planned "
                                f"{rplan.arrival_time:.2f} s + faults {late_by:.2f} s + tolerance {tolerance:g} s")
        elif deviation is not None and deviation > tolerance:
            failures.append(f"robot {rplan.id}: arrival deviation {deviation:.2f} s exceeds {tolerance:g} s")
    for x in monitor.exceeded[:3]:
        failures.append(f"robot {x.robot} moved {x.moved_m * 1e3:.3f} mm between two reads by {x.time_s:.3f} s, "
                        f"more than the adaptive observation's bound {x.bound_m * 1e3:.3f} mm: the checks cannot be "
                        f"trusted (set sim.adaptive_observation to false)")
    for kind, label in (("robot_obstacle", "robot-obstacle"), ("robot_robot", "robot-robot")):
        if monitor.counts[kind]:
            failures.append(f"{monitor.counts[kind]} {label} contact event(s)")
    return SimResult(
        world=world.name, algorithm=plan.algorithm, sim_time_s=sim_time, wall_time_s=wall, robots=tuple(robots),
        robot_obstacle_contacts=monitor.counts["robot_obstacle"], robot_robot_contacts=monitor.counts["robot_robot"],
        contact_events=tuple(e.to_dict() for e in monitor.events), failures=tuple(failures),
        arrival_tolerance_s=tolerance, time_limit_s=limit, frames=frames, video=video,
        execution=cfg.execution.execution, faults=faults, graph=graph, physics_time_s=physics_s,
        pose_reads=monitor.reads)
