"""Occupancy raster to obstacle polygons: exact cell outlines by OpenCV contours, outward simplification,
hole-free pieces.

All functions here work in CELL units with (x, y) = (column, row), row 0 at the top, cell (c, r) covering
[c, c + 1] x [r, r + 1]; planner.maps.convert maps them to metres. Three steps:

1. ``grid_polygons``: OpenCV ``findContours`` (RETR_CCOMP: outer boundaries and their holes) on a doubled
   lattice that holds every cell's closed square, so the traced outlines run exactly along cell edges: the
   polygons cover every blocked cell and nothing else (cells touching only at a corner are kept apart).
2. ``simplify_outward``: Douglas-Peucker that only ever moves a boundary outward (into free space): each
   polygon still covers every cell it replaced, and grows by at most ``tolerance`` [cells].
3. ``split_holes``: world obstacles must be simple polygons, so a region with free holes inside is cut
   along vertical lines through its holes into hole-free pieces whose union is exactly the region.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon, box

from planner.geometry import polygon_parts

#: Slack [cells] for the outward test of a shortcut and for the final cover check (absorbs float noise).
EPS = 1e-9


@dataclass(frozen=True)
class Contours:
    """What ``grid_polygons`` found: the polygons and the raw contour figures."""

    polygons: tuple[Polygon, ...]
    """Exact outlines of the blocked regions (with holes), in cell units."""
    outer: int
    """Outer boundaries OpenCV traced."""
    holes: int
    """Hole boundaries OpenCV traced."""
    contour_points: int
    """Points of the raw contours (one per traced lattice pixel, before merging collinear runs)."""


def grid_polygons(blocked: np.ndarray) -> Contours:
    """Polygons (cell units) whose union is exactly the union of the blocked cells' squares.

    The raster is doubled: lattice pixel (2r + i, 2c + j) for i, j in 0..2 is the closed square of cell (r, c),
    so the foreground is the closed union of blocked cells and every contour pixel lies on its boundary.
    OpenCV's border following cuts each concave corner with one diagonal step; the corner pixel (the only
    foreground pixel of the two candidates) is put back, which makes the outline exact. Cells that share only
    a corner give an outline touching itself at a point; ``buffer(0)`` splits it into separate polygons.

    >>> g = np.zeros((4, 5), bool); g[1, 1:4] = True; g[2, 1] = True    # an L of 4 cells
    >>> c = grid_polygons(g); [p.area for p in c.polygons], len(c.polygons[0].exterior.coords) - 1
    ([4.0], 6)
    """
    blocked = np.asarray(blocked, dtype=bool)
    rows, cols = blocked.shape
    lattice = np.zeros((2 * rows + 3, 2 * cols + 3), dtype=np.uint8)  # one pixel of zero padding on each side
    lattice[2:-1:2, 2:-1:2] = blocked
    lattice = cv2.dilate(lattice, np.ones((3, 3), np.uint8))
    contours, hierarchy = cv2.findContours(lattice, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return Contours((), 0, 0, 0)
    hierarchy = hierarchy.reshape(-1, 4)  # next, previous, first child, parent
    rings = _exact_rings([c.reshape(-1, 2) for c in contours], lattice)
    polygons: list[Polygon] = []
    outer = holes = 0
    for i, ring in enumerate(rings):
        if hierarchy[i, 3] >= 0:
            holes += 1
            continue
        outer += 1
        inner = []
        child = hierarchy[i, 2]
        while child >= 0:
            inner.append(rings[child])
            child = hierarchy[child, 0]
        polygon = Polygon(ring, inner)
        if not polygon.is_valid:
            # the outline touches itself at corner points (diagonal contacts): buffer(0) splits it there; the
            # rings never cross, so nothing is lost (make_valid's default 'linework' method is 5x slower)
            polygon = polygon.buffer(0)
        polygons.extend(polygon_parts(polygon))
    points = int(sum(len(c) for c in contours))
    return Contours(tuple(polygons), outer, holes, points)


def _ring_neighbours(lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For rings stored one after another, the index of each point's successor and predecessor in its ring."""
    n = int(lengths.sum())
    starts = np.repeat(np.cumsum(lengths) - lengths, lengths)
    local = np.arange(n) - starts
    size = np.repeat(lengths, lengths)
    return starts + (local + 1) % size, starts + (local - 1) % size


def _exact_rings(contours: list[np.ndarray], lattice: np.ndarray) -> list[np.ndarray]:
    """Traced contours (lattice pixels, padded) as their corner vertices in cell units, all rings at once."""
    lengths = np.array([len(c) for c in contours])
    pixels = np.concatenate(contours)
    succ, _ = _ring_neighbours(lengths)
    nxt = pixels[succ]
    step = nxt - pixels
    diagonal = (np.abs(step[:, 0]) == 1) & (np.abs(step[:, 1]) == 1)
    # of the two pixels between a diagonal step, exactly one is foreground: the concave corner
    cand_a = np.stack([nxt[:, 0], pixels[:, 1]], axis=1)
    cand_b = np.stack([pixels[:, 0], nxt[:, 1]], axis=1)
    use_a = lattice[cand_a[:, 1], cand_a[:, 0]] > 0
    inserted = np.where(use_a[:, None], cand_a, cand_b)
    both = np.stack([pixels, inserted], axis=1).reshape(-1, 2)
    keep = np.stack([np.ones(len(pixels), bool), diagonal], axis=1).reshape(-1)
    chain = both[keep]
    ring_of = np.repeat(np.arange(len(lengths)), lengths)
    lengths = lengths + np.bincount(ring_of, weights=diagonal, minlength=len(lengths)).astype(int)
    succ, pred = _ring_neighbours(lengths)
    # keep only the corners: where the direction of travel changes
    corner = np.any(chain - chain[pred] != chain[succ] - chain, axis=1)
    vertices = (chain - 1) / 2.0
    bounds = np.cumsum(lengths)
    groups = np.split(corner, bounds[:-1])
    return [v[c] for v, c in zip(np.split(vertices, bounds[:-1]), groups)]


def simplify_outward(polygon: Polygon, tolerance: float) -> Polygon:
    """Fewer vertices, never smaller: the result covers ``polygon`` and lies within ``tolerance`` of it.

    Douglas-Peucker on each ring, but a shortcut chord from vertex i to j is taken only if every vertex in
    between lies on the obstacle's side of the chord (so the cut-off sliver is free space that becomes
    obstacle, never the reverse), no farther than ``tolerance`` from it, and within the chord's span. Convex
    corners therefore always stay; staircase notches and small dents are filled. Holes shrink the same way
    and vanish when they collapse. If the result is not a valid polygon (a shortcut crossing another part of
    the outline), the holes and then the shell fall back to their exact rings, so the guarantee always holds.

    >>> stairs = Polygon([(0, 0), (4, 0), (4, 1), (3, 1), (3, 2), (2, 2), (2, 3), (1, 3), (1, 4), (0, 4)])
    >>> s = simplify_outward(stairs, 0.75); len(s.exterior.coords) - 1, s.covers(stairs)
    (5, True)
    >>> simplify_outward(stairs, 0.5).equals(stairs)                    # the notches are 0.707 deep
    True
    """
    if tolerance <= 0:
        return polygon
    polygon = shapely.orient_polygons(polygon)  # shell counter-clockwise, holes clockwise: obstacle on the left
    shell = _simplify_ring(np.asarray(polygon.exterior.coords)[:-1], tolerance)
    holes = [_simplify_ring(np.asarray(r.coords)[:-1], tolerance) for r in polygon.interiors]
    holes = [h for h in holes if len(h) >= 3 and abs(_ring_area(h)) > EPS]
    exact_holes = [np.asarray(r.coords)[:-1] for r in polygon.interiors]
    for candidate in (Polygon(shell, holes), Polygon(shell, exact_holes)):
        if candidate.is_valid and candidate.buffer(EPS, join_style="mitre").covers(polygon):
            return candidate
    return polygon


def _simplify_ring(ring: np.ndarray, tolerance: float) -> np.ndarray:
    """Outward Douglas-Peucker of a closed ring (no repeated end vertex), obstacle on the left."""
    n = len(ring)
    if n < 4:
        return ring  # a triangle has only convex corners
    far = int(np.argmax(np.linalg.norm(ring - ring[0], axis=1)))
    keep = np.zeros(n + 1, dtype=bool)
    keep[[0, far, n]] = True
    closed = np.vstack([ring, ring[:1]])
    stack = [(0, far), (far, n)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = closed[i], closed[j]
        mid = closed[i + 1:j]
        chord = b - a
        length = float(np.hypot(chord[0], chord[1]))
        rel = mid - a
        if length <= EPS:  # a chord of zero length cannot shortcut anything; split in the middle
            k = (i + j) // 2
        else:
            side = (chord[0] * rel[:, 1] - chord[1] * rel[:, 0]) / length  # > 0: left, the obstacle side
            along = (rel @ chord) / length
            violation = np.maximum.reduce([-side - EPS, side - tolerance, -along - EPS, along - length - EPS])
            worst = int(np.argmax(violation))
            if violation[worst] <= 0:
                continue
            k = i + 1 + worst
        keep[k] = True
        stack.append((i, k))
        stack.append((k, j))
    return ring[keep[:n]]


def _ring_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def split_holes(polygon: Polygon) -> list[Polygon]:
    """Hole-free polygons whose union is exactly ``polygon`` (they share the cut edges).

    A vertical line through a hole (at a hole vertex's x strictly inside the hole's span, nearest its middle,
    so the cut adds few vertices; else at a cell edge) splits the region into a left and a right part; each part
    is split again until no holes remain. The cut is made at the median hole, so the recursion depth grows with
    log(holes).

    >>> ring = Polygon([(0, 0), (6, 0), (6, 4), (0, 4)], [[(1, 1), (5, 1), (5, 3), (1, 3)]])
    >>> parts = split_holes(ring); len(parts), sum(p.area for p in parts), all(not p.interiors for p in parts)
    (2, 16.0, True)
    """
    result: list[Polygon] = []
    todo = [polygon]
    while todo:
        current = todo.pop()
        if not current.interiors:
            result.append(current)
            continue
        x = _cut_x(current)
        xmin, ymin, xmax, ymax = current.bounds
        margin = 1.0 + (xmax - xmin) + (ymax - ymin)
        left = box(xmin - margin, ymin - margin, x, ymax + margin)
        right = box(x, ymin - margin, xmax + margin, ymax + margin)
        for half in (left, right):
            for part in polygon_parts(current.intersection(half)):
                part = shapely.simplify(part, 0.0)  # drop collinear vertices the cut leaves
                if part.area > EPS:
                    todo.append(part)
    return result


def _cut_x(polygon: Polygon) -> float:
    """An x strictly inside the median hole's x span: one of its vertices' x, else a cell edge, else its middle."""
    spans = sorted((ring.bounds[0] + ring.bounds[2]) / 2 for ring in polygon.interiors)
    target = spans[len(spans) // 2]
    for ring in polygon.interiors:
        x0, _, x1, _ = ring.bounds
        if (x0 + x1) / 2 == target:
            xs = np.unique(np.asarray(ring.coords)[:, 0])
            inside = xs[(xs > x0 + EPS) & (xs < x1 - EPS)]
            if len(inside):
                return float(inside[np.argmin(np.abs(inside - target))])
            for grid_line in (np.floor(target), np.ceil(target)):  # a cell edge keeps the new vertices on the grid
                if x0 + EPS < grid_line < x1 - EPS:
                    return float(grid_line)
            return float(target)
    return float(target)  # pragma: no cover - the loop always finds the median ring


def vertex_count(polygons) -> int:
    """Total vertices of the polygons' rings (the closing repeat not counted)."""
    geoms = np.asarray(list(polygons), dtype=object)
    if not len(geoms):
        return 0
    rings = len(geoms) + int(shapely.get_num_interior_rings(geoms).sum())
    return int(shapely.get_num_coordinates(geoms).sum()) - rings
