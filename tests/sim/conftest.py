"""Fixtures shared by the simulator's tests: random timed paths and a controller's state, for the tests that
hold a controller to its reference (test_pursuit_reference, test_fleet_control), and a monitor fed a walk
(test_observation, test_monitor_kernel)."""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import numpy as np
import pybullet as p
import pytest

from planner.fleet.schedule import ScheduleSettings, timed_path
from planner.plan import RobotPlan
from planner.world import RobotModel
from sim.config import PhysicsConfig
from sim.monitor import Monitor
from sim.scene import build_scene


def random_timed_paths(seed: int, count: int, *, min_hops: int = 1) -> list[tuple[list, list]]:
    """count random timed paths: a random polyline of min_hops to 6 hops (some corners sharp, some vertices
    repeated as waits, some hops of millimetres), timed by the planner's schedule for the default robot, with a
    few late departures (waits)."""
    rng = random.Random(seed)
    out = []
    for _ in range(count):
        pts = [(rng.uniform(-1, 1), rng.uniform(-1, 1))]
        for _ in range(rng.randint(min_hops, 6)):
            x, y = pts[-1]
            a = rng.uniform(-math.pi, math.pi)
            d = rng.choice([0.0, 0.005, rng.uniform(0.2, 3.0)])
            pts.append((x + d * math.cos(a), y + d * math.sin(a)))
        s = timed_path(pts, RobotModel(), ScheduleSettings(), start_heading=rng.uniform(-math.pi, math.pi))
        times = list(s.times)
        for k in range(1, len(times)):  # a few late departures: waits
            if rng.random() < 0.2:
                shift = rng.uniform(0.5, 2.0)
                times[k:] = [t + shift for t in times[k:]]
        out.append((list(s.points), times))
    return out


def controller_state(c) -> tuple:
    """A PurePursuit's state, every field the update changes."""
    return (c.target, c.done, c.rotating, c.v, c.omega, c.speed, tuple(c.reached_at))


@pytest.fixture
def timed_paths() -> Callable[..., list[tuple[list, list]]]:
    """random_timed_paths(seed, count, min_hops=1)."""
    return random_timed_paths


@pytest.fixture
def state() -> Callable[..., tuple]:
    """controller_state(controller)."""
    return controller_state


def monitor_fed(world, xy, *, plans=None, config: PhysicsConfig | None = None, screen: bool = True,
                min_screen: bool = True, every_step: bool = False,
                finished: np.ndarray | None = None) -> tuple[Monitor, list[int]]:
    """A monitor of world's scene fed the walk xy (steps, n, 2) [m], one row per physics step: the monitor after
    the last flush and the steps (0-based) it read contacts on. As the simulation loop feeds it (every robot at
    the control steps, only monitor.watch in between), or every_step: every robot at every step. plans: the
    robots' plans (default: each straight from start to goal in 10 s); screen: Monitor.box_screen; min_screen:
    Monitor.min_screen; finished: Monitor's finished (default: every robot finished)."""
    config = config or PhysicsConfig()
    if plans is None:
        plans = [RobotPlan(r.id, (r.start, r.goal), (0.0, 10.0), 0.0) for r in world.robots]
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(world, config, client=client)
        monitor = Monitor(world, plans, [-1 - i for i in range(len(plans))], scene, config, finished=finished)
        monitor.box_screen = screen
        monitor.min_screen = min_screen
        read = []
        for j in range(len(xy)):
            before = monitor.contact_reads
            step, watch = j + 1, monitor.watch
            if every_step or watch is None or step % config.steps_per_control == 0:
                monitor.step(step * config.dt, [(x, y, 0.1) for x, y in xy[j]])
            else:
                monitor.step(step * config.dt, [(xy[j, i, 0], xy[j, i, 1], 0.1) for i in watch], watch)
            if monitor.contact_reads > before:
                read.append(j)
        monitor.flush()
    finally:
        p.disconnect(client)
    return monitor, read


@pytest.fixture
def fed_monitor() -> Callable[..., tuple[Monitor, list[int]]]:
    """monitor_fed(world, xy, plans=None, config=None, screen=True, min_screen=True, every_step=False,
    finished=None)."""
    return monitor_fed
