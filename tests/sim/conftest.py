"""Fixtures shared by the simulator's tests: random timed paths and a controller's state, for the tests that
hold a controller to its reference (test_pursuit_reference, test_fleet_control)."""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import pytest

from planner.fleet.schedule import ScheduleSettings, timed_path
from planner.world import RobotModel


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
