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


class FieldError(TestbedError, ValueError):
    """One field of a settings block is unusable: names the field and the problem, not the file.

    Settings dataclasses raise it (they do not know where their values came from); whoever read the file turns it
    into a WorldError with ``in_file``.

    >>> err = FieldError("margin", "must be >= 0, got -1")
    >>> str(err), str(err.in_file("w.json", "schedule"))
    ('margin: must be >= 0, got -1', 'w.json: schedule.margin: must be >= 0, got -1')
    """

    def __init__(self, where: str, problem: str):
        self.where = where
        self.problem = problem
        super().__init__(f"{where}: {problem}")

    def in_file(self, source: str, section: str = "") -> WorldError:
        """The same problem as a WorldError of file source, the field under section (e.g. "robot")."""
        return WorldError(source, f"{section}.{self.where}" if section else self.where, self.problem)


class PlanningError(TestbedError):
    """A planner could not produce a path (or a fleet plan) for a reason the user must see."""


class NoPathError(PlanningError):
    """No collision-free path exists for a robot at the requested clearance."""

    def __init__(self, robot_id: str, problem: str):
        self.robot_id = robot_id
        super().__init__(f"robot '{robot_id}': {problem}")
