"""Footprint gaps of a fleet, vectorised over robots and over a block of physics steps (pure geometry, no pybullet).

A robot's chassis is a cylinder of the footprint radius, so every gap is a centre distance minus radii: to a
wall (the world's bounds), to the obstacles (shapely's distance to their union) and to another robot (centre
distance minus two radii). Positions come as ``(..., n, 2)`` arrays [m]: one step ``(n, 2)`` or a block of
steps ``(k, n, 2)``; every gap is returned with the same leading shape, ``(..., n)``.

Each gap is 1-Lipschitz in the robot's position (a robot that moved d [m] has a gap changed by at most d, and a
pair's gap by at most the sum of both moves), which is what lets the monitor bound the gaps between exact
evaluations.
"""

from __future__ import annotations

import numpy as np
import shapely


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
