"""Visibility-graph path planning (VG, CA, OCA) and continuous-time fleet scheduling; pure Python, no PyBullet.

The public API: load a world, pick a planner, plan the fleet, write the plan.

>>> import planner
>>> sorted(planner.PLANNERS)
['ca', 'oca', 'vg']
"""

from __future__ import annotations

from pathlib import Path

from planner.errors import NoPathError, PlanningError, TestbedError, WorldError
from planner.fleet import UnresolvableConflictError, plan_fleet
from planner.maps.convert import world_from_map
from planner.maps.readers import MAP_SUFFIXES
from planner.paths import PLANNERS, PathResult, Planner, make_planner
from planner.plan import FleetPlan, RobotPlan, fleet_plan_to_dict
from planner.world import World, read_world, world_from_dict


def load_world(path: str | Path) -> World:
    """A validated World from a world JSON file, or from a map file (converted with the importer's defaults).

    Map files are recognised by their ending (MAP_SUFFIXES); raises WorldError naming the file.
    """
    if Path(path).suffix.lower() in MAP_SUFFIXES:
        return world_from_map(path)
    return read_world(path)


__all__ = [
    "PLANNERS", "FleetPlan", "NoPathError", "PathResult", "Planner", "PlanningError", "RobotPlan", "TestbedError",
    "UnresolvableConflictError", "World", "WorldError", "fleet_plan_to_dict", "load_world", "make_planner",
    "plan_fleet", "read_world", "world_from_dict", "world_from_map",
]
