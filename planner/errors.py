"""Typed errors of the planner library; only CLI entry points turn them into messages and exit codes."""

from __future__ import annotations


class TestbedError(Exception):
    """Base of every error this project raises on purpose."""


class WorldError(TestbedError, ValueError):
    """A world (or map) file is unusable: names the file, the JSON path and the problem.

    >>> str(WorldError("worlds/a.json", "robots[1].goal", "missing"))
    'worlds/a.json: robots[1].goal: missing'
    """

    def __init__(self, source: str, where: str, problem: str):
        self.source = source
        self.where = where
        self.problem = problem
        super().__init__(f"{source}: {where}: {problem}" if where else f"{source}: {problem}")


class PlanningError(TestbedError):
    """A planner could not produce a path (or a fleet plan) for a reason the user must see."""


class NoPathError(PlanningError):
    """No collision-free path exists for a robot at the requested clearance."""

    def __init__(self, robot_id: str, problem: str):
        self.robot_id = robot_id
        super().__init__(f"robot '{robot_id}': {problem}")
