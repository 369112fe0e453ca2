"""Footprint gaps of a fleet, vectorised over robots and over a block of physics steps (pure geometry, no pybullet).

A robot's chassis is a cylinder of the footprint radius, so every gap is a centre distance minus radii: to a
wall (the world's bounds), to the obstacles (shapely's distance to their union) and to another robot (centre
distance minus two radii). Positions come as ``(..., n, 2)`` arrays [m]: one step ``(n, 2)`` or a block of
steps ``(k, n, 2)``; every gap is returned with the same leading shape, ``(..., n)``.

:class:`Obstacles` gives the obstacle gaps of :func:`obstacle_gaps`, measuring each point against the few parts
of the union its bounding boxes leave, and a part that is its own bounding box (a rack, a crate) as that box, by
arithmetic instead of GEOS (one concern: the same distance, found cheaper; equal to the bit but where GEOS rounds
a point-to-segment distance differently, and within 1e-12 m there: tested).

Each gap is 1-Lipschitz in the robot's position (a robot that moved d [m] has a gap changed by at most d, and a
pair's gap by at most the sum of both moves), which is what lets the monitor bound the gaps between exact
evaluations.
"""

from __future__ import annotations

import numpy as np
import shapely

from sim.monitor_kernel import box_candidates, box_distances, nearest_parts

#: Slack [m] over float rounding when a part of the obstacles is ruled out by its bounding box (a part whose box
#: is this close to the best exact distance found is measured too).
BOX_SLACK = 1e-9
#: Obstacles are measured part by part when their parts fill at least this share of their bounding boxes
#: (racks, crates); below it (a map's walls as one ring, long L-shapes) most boxes overlap most points and the
#: whole union is measured at once, which is then cheaper.
BOX_FILL = 0.7


def wall_gaps(xy: np.ndarray, bounds: tuple[float, float, float, float], radius: float) -> np.ndarray:
    """Gap [m] from each footprint to the nearest wall of bounds (xmin, ymin, xmax, ymax) [m].

    >>> wall_gaps(np.array([[1.0, 2.0], [9.5, 5.0]]), (0.0, 0.0, 10.0, 10.0), 0.25).tolist()
    [0.75, 0.25]
    """
    xmin, ymin, xmax, ymax = bounds
    x, y = xy[..., 0], xy[..., 1]
    return np.minimum(np.minimum(x - xmin, xmax - x), np.minimum(y - ymin, ymax - y)) - radius


def obstacle_gaps(xy: np.ndarray, obstacles, radius: float) -> np.ndarray:
    """Gap [m] from each footprint to obstacles (one shapely geometry, best prepared), one GEOS call for all.

    >>> from shapely.geometry import box
    >>> obstacle_gaps(np.array([[0.0, 0.0], [3.0, 4.0]]), box(3, -1, 4, 1), 0.5).tolist()
    [2.5, 2.5]
    """
    xy = np.asarray(xy, dtype=float)
    flat = xy.reshape(-1, 2)
    gaps = shapely.distance(shapely.points(flat), obstacles) - radius
    return np.asarray(gaps, dtype=float).reshape(xy.shape[:-1])


class Obstacles:
    """The obstacles' union as its parts, for the gaps of :func:`obstacle_gaps` at a fraction of the cost: a
    point's distance to a union of polygons is the smallest of its distances to the parts, and a part whose
    bounding box lies farther than a distance already found cannot be nearer. A part that is its own bounding box
    (an axis-aligned rectangle: racks, crates) is as far as its box, which is arithmetic; each point is then
    measured (GEOS) against the other part with the nearest box where that box is nearer than what was found, then
    against the other parts whose boxes are still nearer (instead of every segment of the union). Equal to
    obstacle_gaps within GEOS's rounding of a point-to-segment distance. Other parts that fill less than BOX_FILL
    of their boxes are not worth measuring one by one (a map's outer wall as one ring, long L-shapes: their boxes
    overlap most points): then they are measured as one union, where their nearest box is nearer than the
    rectangles.

    >>> from shapely.geometry import box
    >>> field = Obstacles(shapely.union_all([box(3, -1, 4, 1), box(-5, 0, -4, 1)]))
    >>> field.gaps(np.array([[0.0, 0.0], [3.0, 4.0], [3.5, 0.0]]), 0.5).tolist()
    [2.5, 2.5, -0.5]
    """

    def __init__(self, union):
        self.union = union
        self.parts = shapely.get_parts(union)
        self.boxes = np.asarray(shapely.bounds(self.parts), dtype=float).reshape(-1, 4)
        self.box_parts = np.asarray(shapely.equals(self.parts, shapely.box(*self.boxes.T)), dtype=bool).reshape(-1)
        """Which parts are their own bounding box (the same point set: an axis-aligned rectangle), whose distance
        from a point is the distance to the box."""
        others, other_boxes = self.parts[~self.box_parts], self.boxes[~self.box_parts]
        box_area = float(((other_boxes[:, 2] - other_boxes[:, 0]) * (other_boxes[:, 3] - other_boxes[:, 1])).sum())
        self.by_parts = float(shapely.area(others).sum()) >= BOX_FILL * box_area
        """Whether the parts that are not rectangles are measured one by one (else as one union, rest)."""
        self.rest = shapely.union_all(others)
        shapely.prepare(self.rest)
        self.all_boxes = bool(self.box_parts.all())
        """Whether every part is its own bounding box (a warehouse of racks): then the gaps are box arithmetic alone
        (sim.monitor_kernel.box_block_gaps), cheap enough to take exactly at every step."""

    def gaps(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """Gap [m] from each footprint at xy (..., 2) [m] to the obstacles: obstacle_gaps(xy, union, radius)."""
        xy = np.asarray(xy, dtype=float)
        flat = np.ascontiguousarray(xy.reshape(-1, 2))
        lower, _ = box_distances(flat, self.boxes)
        best, other = nearest_parts(lower, self.box_parts)  # the box parts: exact already
        first = np.flatnonzero(other >= 0)
        first = first[lower[first, other[first]] < best[first] + BOX_SLACK]
        if len(first) and not self.by_parts:  # the other parts as one
            best[first] = np.minimum(best[first], shapely.distance(shapely.points(flat[first]), self.rest))
        elif len(first):  # the nearest other part, then the others whose boxes are nearer than what was found
            best[first] = np.minimum(best[first], shapely.distance(shapely.points(flat[first]),
                                                                   self.parts[other[first]]))
            rows, cols = box_candidates(lower, other, best, BOX_SLACK, self.box_parts)
            if len(rows):
                np.minimum.at(best, rows, shapely.distance(shapely.points(flat[rows]), self.parts[cols]))
        return (best - radius).reshape(xy.shape[:-1])


def centre_distances(xy: np.ndarray) -> np.ndarray:
    """(..., n, n) distances [m] between the robots' centres, inf on the diagonal (a robot and itself).

    >>> centre_distances(np.array([[0.0, 0.0], [3.0, 4.0]])).tolist()
    [[inf, 5.0], [5.0, inf]]
    """
    d = np.hypot(xy[..., :, None, 0] - xy[..., None, :, 0], xy[..., :, None, 1] - xy[..., None, :, 1])
    n = xy.shape[-2]
    d[..., np.arange(n), np.arange(n)] = np.inf
    return d


def robot_gaps(distances: np.ndarray, radius: float) -> np.ndarray:
    """Gap [m] from each footprint to the nearest other robot's, from :func:`centre_distances` (inf alone).

    >>> robot_gaps(centre_distances(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])), 0.25).tolist()
    [4.5, 0.5, 0.5]
    """
    return distances.min(axis=-1) - 2.0 * radius


def robot_gaps_of(xy: np.ndarray, steps: np.ndarray, robots: np.ndarray, radius: float) -> np.ndarray:
    """Gap [m] from robot robots[m] to the nearest other robot at step steps[m] of a block xy (k, n, 2) [m]:
    the entries of ``robot_gaps(centre_distances(xy), radius)`` at (steps, robots), computed alone and equal to
    the bit.

    >>> xy = np.array([[[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]]])
    >>> robot_gaps_of(xy, np.array([0, 0]), np.array([0, 2]), 0.25).tolist()
    [4.5, 0.5]
    """
    here = xy[steps, robots]
    d = np.hypot(here[:, None, 0] - xy[steps, :, 0], here[:, None, 1] - xy[steps, :, 1])
    d[np.arange(len(robots)), robots] = np.inf
    return d.min(axis=-1) - 2.0 * radius
