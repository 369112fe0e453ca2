"""Fleet plan: each robot's timed path (the contract between planner/ and sim/), and its JSON form."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from planner.geometry import Point2
from planner.world import World, settings_dict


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
class Conflict:
    """Two robots closer than allowed during [t_start, t_end] [s]; the closest moment, place and distance."""

    robot_a: str
    robot_b: str
    kind: str
    """One of KINDS: crossing, following, head-on (both moving), waiting, start, goal (one stands), vertex (paper)."""
    t_start: float
    t_end: float
    """End of the window [s]; inf when a robot is parked on the other's goal for ever."""
    time: float
    """Moment of closest approach [s]."""
    place: Point2
    """Midpoint of the two centres at closest approach (the shared vertex for kind vertex) [m]."""
    min_distance: float | None
    """Smallest centre distance [m]; None for the vertex rule, which compares times only."""
    allowed: float
    """Distance [m] the centres must keep (vertex rule: the time window [s])."""
    parked: str | None = None
    """For waiting/start/goal: the robot that stands still."""


def conflict_to_dict(conflict: Conflict) -> dict[str, Any]:
    """The conflict as JSON-ready data (an infinite end becomes null).

    >>> conflict_to_dict(Conflict("a", "b", "goal", 2.0, math.inf, 2.5, (1.0, 2.0), 0.1, 0.65, "b"))["t_end"] is None
    True
    """
    def num(x: float | None) -> float | None:
        return None if x is None or not math.isfinite(x) else round(float(x), 6)

    return {
        "robots": [conflict.robot_a, conflict.robot_b], "kind": conflict.kind,
        "t_start": num(conflict.t_start), "t_end": num(conflict.t_end), "time": num(conflict.time),
        "place": [round(float(conflict.place[0]), 6), round(float(conflict.place[1]), 6)],
        "min_distance": num(conflict.min_distance), "allowed": num(conflict.allowed), "parked": conflict.parked,
    }



@dataclass(frozen=True)
class FleetPlan:
    """Timed paths for the whole fleet of one world, with the fleet figures."""

    world: str
    algorithm: str
    robots: tuple[RobotPlan, ...]
    metrics: dict[str, Any] = field(default_factory=dict, compare=False)
    conflicts: tuple[Conflict, ...] | None = field(default=None, compare=False)
    """Conflict list when the plan was left unresolved (resolve=False), else None."""
    schedule: Any = field(default=None, compare=False)
    """The planner.fleet.schedule.ScheduleSettings the plan was timed with (None for a hand-made plan)."""

    def robot(self, robot_id: str) -> RobotPlan:
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise KeyError(robot_id)


#: Per-robot extras copied into the plan JSON (in this order, when present).
ROBOT_JSON_EXTRAS = (
    "travel_time_s", "lower_bound_s", "planner_path_time_s", "waiting_s", "turning_s", "waits", "waypoints",
    "corrected", "correction", "priority", "planning_time_s", "obstacles_considered", "graph_nodes", "graph_edges",
    "fell_back", "clearance_m", "safety_distance_m", "note",
)


def _plain(value: Any) -> Any:
    """JSON-ready copy: tuples become lists, numpy scalars floats, non-finite floats null."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return number if math.isfinite(number) else None


def robot_plan_to_dict(plan: RobotPlan) -> dict[str, Any]:
    """One robot's entry of the plan JSON: id, path, length, times, start_heading, then its figures."""
    entry: dict[str, Any] = {
        "id": plan.id,
        "path": [[float(x), float(y)] for x, y in plan.path],
        "length": float(plan.length),
        "times": [float(t) for t in plan.times],
        "start_heading": plan.start_heading,
    }
    for key in ROBOT_JSON_EXTRAS:
        if key in plan.extras:
            entry[key] = _plain(plan.extras[key])
    return entry


def fleet_plan_to_dict(plan: FleetPlan, world: World) -> dict[str, Any]:
    """The plan JSON: world name, algorithm, robot model, planner and schedule settings, robots, metrics.

    Adds a "conflicts" list when the plan was left unresolved. Infinite times (a robot parked for ever)
    become null.
    """
    data: dict[str, Any] = {
        "world": plan.world,
        "algorithm": plan.algorithm,
        "robot": settings_dict(world.robot),
        "planner": settings_dict(world.planner),
        "schedule": None if plan.schedule is None else settings_dict(plan.schedule),
        "robots": [robot_plan_to_dict(r) for r in plan.robots],
        "metrics": _plain(plan.metrics),
    }
    if plan.conflicts is not None:
        data["conflicts"] = [conflict_to_dict(c) for c in plan.conflicts]
    return data
