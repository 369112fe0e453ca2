"""The one interface every planner variant implements and its result type (PLANNERS and make_planner, which
pick a variant by name, are in planner/paths/__init__.py)."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

from planner.errors import NoPathError
from planner.forked import map_forked
from planner.geometry import ConfigurationSpace, Point2
from planner.world import RobotTask, World


@dataclass(frozen=True)
class PathResult:
    """One robot's path from one planner, with the figures the paper's Table 1 reports and more."""

    robot_id: str
    algorithm: str
    path: tuple[Point2, ...]
    """Waypoints from start to goal [m]."""
    length: float
    """[m]"""
    obstacles_considered: int
    """Original obstacles the planner built its graph from (VG: all of them)."""
    graph_nodes: int
    graph_edges: int
    planning_time_s: float
    """Wall time of this query [s] (excludes the once-per-world graph build, reported by the planner)."""
    fell_back: bool = False
    """True where CA/OCA found no path and VG answered instead."""
    clearance_m: float = 0.0
    """Distance [m] the path keeps from every obstacle by construction: radius, plus D_s for OCA."""
    safety_distance_m: float = 0.0
    """The D_s [m] actually used (OCA may lower it with adaptive_safety_distance)."""
    note: str = ""
    """Human-readable remark (why it fell back, why D_s was lowered)."""


def check_ends(cspace: ConfigurationSpace, robot_id: str, start: Point2, goal: Point2, clearance: float) -> None:
    """Raise NoPathError when the start or the goal is not free in cspace (closer than clearance [m] to an
    obstacle or wall): no planner can leave from or arrive at it."""
    for label, p in (("start", start), ("goal", goal)):
        if not cspace.point_free(p):
            raise NoPathError(robot_id, f"{label} {list(p)} is closer than {clearance:g} m to an obstacle or wall")


class Planner(ABC):
    """Built once per world (grows obstacles, builds indexes), then answers one query per robot."""

    name: ClassVar[str]
    build_time_s: float

    def __init__(self, world: World):
        self.world = world
        started = time.perf_counter()
        self._build()
        self.build_time_s = time.perf_counter() - started

    @abstractmethod
    def _build(self) -> None:
        """Prepare what every query shares (configuration space, graphs)."""

    @abstractmethod
    def plan(self, robot_id: str, start: Point2, goal: Point2) -> PathResult:
        """A collision-free path; raises NoPathError when there is none."""

    def plan_all(self, *, jobs: int = 1) -> list[PathResult]:
        """Paths for every robot of the world, in the world's order; jobs > 1 plans them in that many processes
        (planner.forked: forked after the build, so each shares it), with the same results and the same first
        NoPathError."""
        return map_forked(self._plan_task, self.world.robots, jobs)

    def _plan_task(self, task: RobotTask) -> PathResult:
        return self.plan(task.id, task.start, task.goal)

    @property
    @abstractmethod
    def cspace(self) -> ConfigurationSpace:
        """The configuration space this planner's paths are free in."""
