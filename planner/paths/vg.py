"""VG: the shortest path on the (reduced) visibility graph of all grown obstacles, the optimal reference.

Differs from the paper's VG only in that the graph keeps just the tangent edges between convex corners
(which cannot change any shortest path) and that obstacles are grown by the robot radius first, so a path
touching a grown corner keeps the body clear.
"""

from __future__ import annotations

import time

from planner.errors import NoPathError
from planner.geometry import ConfigurationSpace, Point2
from planner.paths.base import PathResult, Planner, check_ends
from planner.paths.visibility import VisibilityGraph


class VGPlanner(Planner):
    """Visibility graph over every obstacle; Dijkstra-family search (A* with the straight-line bound)."""

    name = "vg"

    def __init__(self, world, *, clearance: float | None = None):
        self._clearance = world.robot.radius if clearance is None else clearance
        super().__init__(world)

    def _build(self) -> None:
        self._cspace = ConfigurationSpace.build(self.world.bounds, self.world.obstacle_polygons(), self._clearance)
        self.graph = VisibilityGraph(self._cspace)

    @property
    def cspace(self) -> ConfigurationSpace:
        return self._cspace

    def plan(self, robot_id: str, start: Point2, goal: Point2) -> PathResult:
        started = time.perf_counter()
        check_ends(self._cspace, robot_id, start, goal, self._clearance)
        route = self.graph.query(start, goal)
        if route is None:
            raise NoPathError(robot_id, f"no path keeps {self._clearance:g} m from every obstacle")
        return PathResult(
            robot_id=robot_id, algorithm=self.name, path=route.path, length=route.length,
            obstacles_considered=len(self.world.obstacles), graph_nodes=route.graph_nodes,
            graph_edges=route.graph_edges, planning_time_s=time.perf_counter() - started,
            clearance_m=self._clearance, safety_distance_m=self._clearance - self.world.robot.radius,
        )
