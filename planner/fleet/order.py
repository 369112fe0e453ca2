"""Planning order of the fleet: a documented priority rule, adjusted so parked robots do not block others, and the
orders the prioritised pass tries next when a robot cannot be fitted (reorders)."""

from __future__ import annotations

from collections.abc import Sequence

import networkx as nx
import numpy as np
import shapely

from planner.geometry import Point2
from planner.world import World


def priority_order(world: World, durations: dict[str, float], rule: str) -> list[str]:
    """Robot ids in planning order: longest_first / shortest_first by lone travel time, or world_order; ties by
    world order.

    >>> from planner.world import world_from_dict
    >>> w = world_from_dict({"bounds": [0, 0, 9, 9], "obstacles": [], "robots": [
    ...     {"id": "a", "start": [1, 1], "goal": [2, 1]}, {"id": "b", "start": [1, 3], "goal": [8, 3]},
    ...     {"id": "c", "start": [1, 5], "goal": [2, 5]}]})
    >>> priority_order(w, {"a": 2.0, "b": 8.0, "c": 2.0}, "longest_first")
    ['b', 'a', 'c']
    >>> priority_order(w, {"a": 2.0, "b": 8.0, "c": 2.0}, "shortest_first")
    ['a', 'c', 'b']
    """
    index = {t.id: k for k, t in enumerate(world.robots)}
    if rule == "world_order":
        return [t.id for t in world.robots]
    sign = -1.0 if rule == "longest_first" else 1.0
    return sorted(index, key=lambda rid: (sign * durations[rid], index[rid]))


def precedence_order(world: World, paths: dict[str, Sequence[Point2]], order: Sequence[str],
                     allowed: float) -> list[str]:
    """Adjust a priority order so parked robots do not block others: start on a path first, goal on a path last.

    A robot whose goal lies within allowed [m] of another's path is planned after it (it can wait for the
    other to pass before parking, while the reverse would need a detour); one whose start lies on another's
    path is planned before it (it leaves first instead of being run into). Constraints that would close a
    cycle are dropped; otherwise the given order decides.

    >>> from planner.world import world_from_dict
    >>> w = world_from_dict({"bounds": [0, 0, 10, 4], "obstacles": [], "robots": [
    ...     {"id": "parker", "start": [1, 3], "goal": [5, 1]}, {"id": "passer", "start": [0.5, 1], "goal": [9.5, 1]}]})
    >>> paths = {"parker": [(1, 3), (5, 1)], "passer": [(0.5, 1), (9.5, 1)]}
    >>> precedence_order(w, paths, ["parker", "passer"], 0.65)
    ['passer', 'parker']
    """
    ids = list(order)
    rank = {rid: k for k, rid in enumerate(ids)}
    tasks = {t.id: t for t in world.robots}
    lines = [shapely.linestrings(paths[r]) if len(paths[r]) > 1 else shapely.points(paths[r][0]) for r in ids]
    dag = nx.DiGraph()
    dag.add_nodes_from(ids)
    wanted: list[tuple[int, str, str]] = []
    for key, goal_side in (("goal", True), ("start", False)):
        points = shapely.points([getattr(tasks[r], key) for r in ids])
        tree = shapely.STRtree(points)
        path_idx, point_idx = tree.query(np.asarray(lines, dtype=object), predicate="dwithin", distance=allowed)
        for a, b in zip(path_idx.tolist(), point_idx.tolist()):
            if a == b:
                continue
            mover, parker = ids[a], ids[b]
            edge = (mover, parker) if goal_side else (parker, mover)
            wanted.append((min(rank[mover], rank[parker]), *edge))
    for _, u, v in sorted(wanted):
        if not dag.has_edge(u, v) and not nx.has_path(dag, v, u):
            dag.add_edge(u, v)
    return list(nx.lexicographical_topological_sort(dag, key=lambda r: rank[r]))


def reorders(order: Sequence[str], robot: str, other: str) -> list[list[str]]:
    """The orders to try next when robot cannot be fitted because of other, best first: other after robot (a
    start kept for a robot not fitted yet blocks it): other just before robot; other before robot (committed):
    robot just before other; robot to the front; other then robot at the front.

    >>> reorders(["a", "b", "c", "d"], "b", "d")[0]   # d's kept start blocks b: d goes just before b
    ['a', 'd', 'b', 'c']
    >>> reorders(["a", "b", "c", "d"], "d", "b")[:2]  # b (committed) blocks d: d just before b, or first
    [['a', 'd', 'b', 'c'], ['d', 'a', 'b', 'c']]
    """
    order = list(order)
    rest = [r for r in order if r != robot]
    candidates = []
    if other in order and order.index(other) > order.index(robot):
        others = [r for r in order if r != other]
        k = others.index(robot)
        candidates.append(others[:k] + [other] + others[k:])
    if other in rest:  # just before the robot that blocks it
        k = rest.index(other)
        candidates.append(rest[:k] + [robot] + rest[k:])
    candidates.append([robot] + rest)  # to the front
    if other in rest:  # first already: just behind the one it conflicts with, that one first
        candidates.append([other, robot] + [r for r in rest if r != other])
    return candidates
