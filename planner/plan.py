"""Fleet plan: each robot's timed path (the contract between planner/ and sim/), and its JSON form."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from planner.geometry import Point2


@dataclass(frozen=True)
class RobotPlan:
    """One robot's schedule: it is at path[k] at times[k] [s] and moves linearly in between.

    A wait is a vertex repeated with a later time. Before times[0] the robot sits at path[0];
    after times[-1] it is parked at path[-1] for ever.
    """

    id: str
    path: tuple[Point2, ...]
    times: tuple[float, ...]
    length: float
    """Geometric length of the path [m]."""
    start_heading: float | None = None
    """Initial yaw [rad] from the world file, None when the world gives none."""
    extras: dict[str, Any] = field(default_factory=dict, compare=False)
    """Planner figures for this robot (planning time, fell back, clearance...), copied into the plan JSON."""

    def __post_init__(self) -> None:
        if len(self.path) != len(self.times) or not self.path:
            raise ValueError(f"robot '{self.id}': path and times must be non-empty and of equal length")
        if any(b < a for a, b in zip(self.times, self.times[1:])):
            raise ValueError(f"robot '{self.id}': times must be non-decreasing")

    @property
    def arrival_time(self) -> float:
        """When the robot reaches its goal [s]."""
        return self.times[-1]


@dataclass(frozen=True)
class FleetPlan:
    """Timed paths for the whole fleet of one world, with the fleet figures."""

    world: str
    algorithm: str
    robots: tuple[RobotPlan, ...]
    metrics: dict[str, Any] = field(default_factory=dict, compare=False)

    def robot(self, robot_id: str) -> RobotPlan:
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise KeyError(robot_id)
