"""Single-robot path planners: VG (the optimal reference), CA (the paper's Central Algorithm) and OCA.

Every variant implements planner.paths.base.Planner and is picked by name from PLANNERS, a plain dict
(no registry filled at import time, so no variant can silently go missing).
"""

from __future__ import annotations

from planner.paths.base import PathResult, Planner
from planner.paths.ca import CAPlanner
from planner.paths.oca import OCAPlanner
from planner.paths.vg import VGPlanner
from planner.world import World

#: The planner variants by name: the names world files and command lines use.
PLANNERS: dict[str, type[Planner]] = {"vg": VGPlanner, "ca": CAPlanner, "oca": OCAPlanner}


def make_planner(world: World, algorithm: str | None = None) -> Planner:
    """The planner named by algorithm (default: the world's planner.algorithm), built for world."""
    name = algorithm or world.planner.algorithm
    if name not in PLANNERS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(sorted(PLANNERS))}")
    return PLANNERS[name](world)


__all__ = ["PLANNERS", "CAPlanner", "OCAPlanner", "PathResult", "Planner", "VGPlanner", "make_planner"]
