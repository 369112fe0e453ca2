"""Configuration space: obstacles grown by a clearance, the one "segment is free" predicate, corners, clearance.

Everything geometric the planners need goes through ``ConfigurationSpace`` so that VG, CA and OCA agree on
what "free" means: a segment is free when it does not enter the interior of any grown obstacle and stays in
the bounds shrunk by the same clearance. Running along an obstacle's side or touching its corner is allowed:
that is where shortest paths go, and the growth already keeps the robot's body clear.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Point, Polygon, box

Point2 = tuple[float, float]

#: A segment may dip into a grown obstacle by at most this much [m] and still count as free. It absorbs
#: floating-point noise of segments that run exactly along a grown side, also far from the origin.
GEOMETRY_TOLERANCE = 1e-6

#: GEOS mitre limit for growing: a mitred corner never lies closer than the growth distance to the
#: original polygon, and is bevelled beyond this ratio so that sharp spikes stay bounded.
MITRE_LIMIT = 2.0

#: Cells per side of the occupancy raster used to reject clearly blocked segments before the exact test.
RASTER_CELLS = 1024
#: Points sampled along each segment for the raster rejection (more only makes rejection more eager).
RASTER_SAMPLES = 16


def grow(polygons: Iterable[Polygon], distance: float) -> list[Polygon]:
    """Each polygon grown by distance [m] with mitred corners (a superset of the disc Minkowski sum).

    Mitred corners keep a rectangle a rectangle (4 vertices, not 4 arcs), which keeps the visibility graph
    small, and every point of the grown boundary is at least ``distance`` from the original polygon.

    >>> grow([box(0, 0, 1, 1)], 0.5)[0].bounds
    (-0.5, -0.5, 1.5, 1.5)
    """
    if distance <= 0:
        return [Polygon(p.exterior) for p in polygons]
    return list(shapely.buffer(np.asarray(polygons, dtype=object), distance, join_style="mitre",
                               mitre_limit=MITRE_LIMIT))


def parts(geometry, kind: str) -> list:
    """The non-empty pieces of one geometry type ("Polygon", "LineString"...) in a geometry or collection."""
    if geometry.is_empty:
        return []
    if geometry.geom_type == kind:
        return [geometry]
    return [g for part in getattr(geometry, "geoms", []) for g in parts(part, kind)]


def polygon_parts(geometry) -> list[Polygon]:
    """The non-empty polygons of a (multi)polygon or collection."""
    return parts(geometry, "Polygon")


def parts_array(geometries: np.ndarray, index: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """parts for an array of geometries in a few vectorised calls: the non-empty pieces of one geometry type, and
    for each piece the entry of index (one per geometry) of the geometry it came from; in no particular order.

    >>> pieces, of = parts_array(np.array([shapely.from_wkt("GEOMETRYCOLLECTION (POINT (0 0), "
    ...     "MULTILINESTRING ((0 0, 1 0), (2 0, 3 0)))"), shapely.from_wkt("LINESTRING (5 5, 6 6)"),
    ...     shapely.from_wkt("LINESTRING EMPTY")]), np.array([7, 8, 9]), "LineString")
    >>> sorted(zip(of.tolist(), [p.wkt for p in pieces]))
    [(7, 'LINESTRING (0 0, 1 0)'), (7, 'LINESTRING (2 0, 3 0)'), (8, 'LINESTRING (5 5, 6 6)')]
    """
    wanted = shapely.GeometryType[kind.upper()]
    geometries, index = np.asarray(geometries, dtype=object), np.asarray(index)
    pieces, pieces_of = [], []
    while len(geometries):  # one level of collections per round
        types = shapely.get_type_id(geometries)
        keep = (types == wanted) & ~shapely.is_empty(geometries)
        pieces.append(geometries[keep]), pieces_of.append(index[keep])
        collection = types >= shapely.GeometryType.MULTIPOINT  # Multi* and GeometryCollection
        geometries, inner = shapely.get_parts(geometries[collection], return_index=True)
        index = index[collection][inner]
    if not pieces:
        return np.zeros(0, dtype=object), index
    return np.concatenate(pieces), np.concatenate(pieces_of)


def _convex_ring(polygon: Polygon) -> np.ndarray | None:
    """The polygon's exterior ring (closed, counter-clockwise) when it is convex without holes, else None.

    >>> _convex_ring(box(0, 0, 2, 1)).shape, _convex_ring(Polygon([(0, 0), (2, 0), (1, 0.5), (2, 1), (0, 1)]))
    ((5, 2), None)
    """
    if polygon.interiors or polygon.is_empty:
        return None
    ring = np.asarray(polygon.exterior.coords, dtype=float)
    if not polygon.exterior.is_ccw:
        ring = ring[::-1]
    e = np.diff(ring, axis=0)
    turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    scale = np.hypot(e[:, 0], e[:, 1]) * np.roll(np.hypot(e[:, 0], e[:, 1]), -1)
    return ring if bool(np.all(turn >= -1e-12 * scale)) else None


@dataclass(frozen=True, eq=False)
class ConfigurationSpace:
    """Obstacles grown by ``clearance`` and merged, the free region, and a vectorised visibility predicate."""

    bounds: tuple[float, float, float, float]
    """The original bounds [m] (walls)."""
    clearance: float
    """Growth distance [m]: robot radius, plus D_s for OCA."""
    obstacles: tuple[Polygon, ...]
    """Grown obstacles after merging overlaps (a shared edge or overlap makes one obstacle)."""
    members: tuple[tuple[int, ...], ...]
    """For each merged obstacle, the indices of the original obstacles it contains."""
    free: Polygon | MultiPolygon
    """The closed free region: shrunk bounds minus grown obstacles."""
    inner_bounds: tuple[float, float, float, float]
    """Bounds shrunk by the clearance: where a robot's centre may be."""
    _blockers: tuple[Polygon, ...]
    _owners: np.ndarray
    _tree: shapely.STRtree
    _raster: InteriorRaster | None

    @classmethod
    def build(cls, bounds: Sequence[float], polygons: Sequence[Polygon], clearance: float) -> ConfigurationSpace:
        """Grow, merge and index the obstacles once per world and clearance."""
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        inner = (xmin + clearance, ymin + clearance, xmax - clearance, ymax - clearance)
        grown = grow(polygons, clearance)
        merged = polygon_parts(shapely.union_all(grown)) if grown else []
        merged = [shapely.remove_repeated_points(shapely.orient_polygons(p)) for p in merged]
        members: list[tuple[int, ...]] = []
        if merged:
            part_tree = shapely.STRtree(merged)
            owner = {}
            for i, g in enumerate(grown):
                hits = part_tree.query(g.representative_point(), predicate="intersects")
                owner[i] = int(hits[0]) if len(hits) else -1
            members = [tuple(i for i, k in owner.items() if k == j) for j in range(len(merged))]
        if inner[0] < inner[2] and inner[1] < inner[3]:
            region = box(*inner)
            free = region.difference(MultiPolygon(merged)) if merged else region  # merged parts are disjoint
            free_parts = polygon_parts(free)
            free = MultiPolygon(free_parts) if len(free_parts) != 1 else free_parts[0]
        else:
            free = MultiPolygon()
        blockers: list[Polygon] = []
        owners: list[int] = []
        shrunk = (shapely.buffer(np.asarray(merged, dtype=object), -GEOMETRY_TOLERANCE, join_style="mitre")
                  if merged else [])
        for j, p in enumerate(shrunk):
            for q in polygon_parts(p):
                blockers.append(q)
                owners.append(j)
        return cls(
            bounds=(xmin, ymin, xmax, ymax), clearance=float(clearance), obstacles=tuple(merged),
            members=tuple(members), free=free, inner_bounds=inner, _blockers=tuple(blockers),
            _owners=np.asarray(owners, dtype=int), _tree=shapely.STRtree(blockers),
            _raster=InteriorRaster.build((xmin, ymin, xmax, ymax), blockers),
        )

    # -- points ---------------------------------------------------------------------------------------------

    def in_bounds(self, points: np.ndarray) -> np.ndarray:
        """Which points (n, 2) lie inside the shrunk bounds (boundary included, within tolerance)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        x0, y0, x1, y1 = self.inner_bounds
        t = GEOMETRY_TOLERANCE
        return (pts[:, 0] >= x0 - t) & (pts[:, 0] <= x1 + t) & (pts[:, 1] >= y0 - t) & (pts[:, 1] <= y1 + t)

    def points_free(self, points: np.ndarray) -> np.ndarray:
        """Which points (n, 2) a robot centre may occupy: in bounds and not inside a grown obstacle."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        ok = self.in_bounds(pts)
        if len(self._blockers) and len(pts):
            hits = self._intersecting(shapely.points(pts))
            ok[hits[0]] = False
        return ok

    def _intersecting(self, geometries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(input index, blocker index) of every pair of an input geometry and a shrunk blocker that intersect, as
        STRtree.query(geometries, predicate="intersects") gives them: the index's envelope candidates, then the exact
        intersects test on the candidates with each blocker prepared once (rather than each input per query)."""
        of, blocker = self._tree.query(geometries)
        keep = shapely.intersects(self._prepared_blockers[blocker], np.asarray(geometries, dtype=object)[of])
        return of[keep], blocker[keep]

    @cached_property
    def _prepared_blockers(self) -> np.ndarray:
        """The shrunk blockers as an object array, prepared for repeated exact tests (built once per process: a
        pickled copy, such as a roadmap built in a forked child, prepares its own, see __getstate__)."""
        blockers = np.asarray(self._blockers, dtype=object)
        shapely.prepare(blockers)
        return blockers

    def __getstate__(self) -> dict:
        """What pickling keeps: everything but the prepared blockers (a geometry's prepared form is not pickled,
        so an unpickled copy would test unprepared ones; it prepares them again on first use instead)."""
        return {k: v for k, v in self.__dict__.items() if k != "_prepared_blockers"}

    def point_free(self, point: Point2) -> bool:
        return bool(self.points_free(np.asarray([point]))[0])

    def connected(self, a: Point2, b: Point2) -> bool:
        """Whether a and b lie in the same connected piece of the free region (a path exists between them)."""
        pa, pb = Point(a), Point(b)
        for part in self._free_parts_grown:
            if part.covers(pa):
                return bool(part.covers(pb))
        return False

    @cached_property
    def _free_parts_grown(self) -> tuple[Polygon, ...]:
        """The free region's pieces, each grown by GEOMETRY_TOLERANCE and prepared: buffering a hall with hundreds
        of holes costs milliseconds, and connected() asks twice per robot."""
        grown = tuple(part.buffer(GEOMETRY_TOLERANCE) for part in polygon_parts(self.free))
        shapely.prepare(np.asarray(grown, dtype=object))
        return grown

    # -- segments -------------------------------------------------------------------------------------------

    def segments_free(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Which segments starts[i] -> ends[i] are free: one vectorised STRtree query for all of them.

        The segment's endpoints must be in the shrunk bounds (a box is convex, so the whole segment is then);
        it must not enter the interior of a grown obstacle deeper than GEOMETRY_TOLERANCE.
        """
        a = np.asarray(starts, dtype=float).reshape(-1, 2)
        b = np.asarray(ends, dtype=float).reshape(-1, 2)
        ok = self.in_bounds(a) & self.in_bounds(b)
        if not len(a) or not len(self._blockers):
            return ok
        if self._raster is not None:
            ok[ok] = ~self._raster.surely_blocked(a[ok], b[ok])
        todo = np.nonzero(ok)[0]
        if len(todo):
            lines = shapely.linestrings(np.stack([a[todo], b[todo]], axis=1))
            hits = self._intersecting(lines)
            ok[todo[hits[0]]] = False
        return ok

    def segment_free(self, a: Point2, b: Point2) -> bool:
        """Whether one segment is free; see segments_free.

        >>> cs = ConfigurationSpace.build((0, 0, 10, 10), [box(4, 4, 6, 6)], 0.5)
        >>> cs.segment_free((3.5, 1), (3.5, 9))    # along the grown side: allowed
        True
        >>> cs.segment_free((1, 1), (9, 9))        # through the obstacle
        False
        >>> cs.segment_free((1, 9), (3.5, 6.5))    # ends on a grown corner
        True
        >>> cs.segment_free((0.2, 1), (3, 1))      # starts outside the shrunk bounds
        False
        """
        return bool(self.segments_free(np.asarray([a]), np.asarray([b]))[0])

    def path_free(self, path: Sequence[Point2]) -> bool:
        pts = np.asarray(path, dtype=float)
        if len(pts) == 1:
            return self.point_free(tuple(pts[0]))
        return bool(self.segments_free(pts[:-1], pts[1:]).all())

    def obstacles_containing(self, points: np.ndarray) -> list[int]:
        """Indices of the merged obstacles whose interior holds any of the points (n, 2)."""
        hits = self._intersecting(shapely.points(np.asarray(points, dtype=float).reshape(-1, 2)))
        return sorted({int(k) for k in self._owners[hits[1]]})

    def obstacles_crossed(self, line) -> list[int]:
        """Indices of the merged obstacles whose interior the geometry enters, in index order."""
        return sorted({int(k) for k in self._owners[self._tree.query(line, predicate="intersects")]})

    def blocking(self, a: Point2, b: Point2) -> list[int]:
        """Indices of the merged obstacles whose interior the segment a -> b enters, sorted along it."""
        return self.blocking_all(np.asarray([a], dtype=float), np.asarray([b], dtype=float))[0]

    def blocking_all(self, starts: np.ndarray, ends: np.ndarray) -> list[list[int]]:
        """blocking for each segment starts[i] -> ends[i], with one spatial query and one distance call for all:
        per segment, the obstacles it enters by distance from its start (index order on a tie)."""
        a = np.asarray(starts, dtype=float).reshape(-1, 2)
        lines = shapely.linestrings(np.stack([a, np.asarray(ends, dtype=float).reshape(-1, 2)], axis=1))
        line_of, blocker = self._intersecting(lines)
        crossed = np.unique(line_of * len(self.obstacles) + self._owners[blocker])  # by segment, then obstacle
        line_of, obstacle = np.divmod(crossed, max(len(self.obstacles), 1))
        away = shapely.distance(shapely.points(a[line_of]), self.obstacle_array[obstacle]).tolist()
        out: list[list[int]] = [[] for _ in range(len(a))]
        for i, k, dist in zip(line_of.tolist(), obstacle.tolist(), away):
            out[i].append((dist, k))
        return [[k for _, k in sorted(hits, key=lambda hit: hit[0])] for hits in out]

    def ray_spans(self, origins: np.ndarray, directions: np.ndarray,
                  lengths: np.ndarray) -> list[list[tuple[float, float]]]:
        """For each ray origins[i] + t directions[i], 0 <= t <= lengths[i] (unit directions, t [m]): the sorted
        (t_min, t_max) of every line piece it shares with a merged obstacle whose interior it enters.

        A ray that only runs along an obstacle (or touches it) is not cut by it; pieces that are points are left
        out. One spatial query for all rays, then the pieces of every (ray, obstacle) pair it finds (cut_pieces).
        """
        o = np.asarray(origins, dtype=float).reshape(-1, 2)
        d = np.asarray(directions, dtype=float).reshape(-1, 2)
        spans: list[list[tuple[float, float]]] = [[] for _ in range(len(o))]
        if not len(o) or not len(self._blockers):
            return spans
        lengths = np.asarray(lengths, dtype=float).reshape(-1)
        rays = shapely.linestrings(np.stack([o, o + d * lengths[:, None]], axis=1))
        ray_of, blocker = self._intersecting(rays)
        pairs = np.unique(ray_of * len(self.obstacles) + self._owners[blocker])  # by ray, then obstacle
        ray_of, obstacle = np.divmod(pairs, len(self.obstacles))
        pair, lows, highs = self.cut_pieces(o[ray_of], d[ray_of], lengths[ray_of], obstacle)
        for r, t0, t1 in zip(ray_of[pair].tolist(), lows.tolist(), highs.tolist()):
            spans[r].append((t0, t1))
        for r in set(ray_of[pair].tolist()):
            spans[r].sort()
        return spans

    def cut_pieces(self, origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
                   obstacles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pieces that segment i, origins[i] + t directions[i] for 0 <= t <= lengths[i] (unit directions),
        shares with the closed merged obstacle obstacles[i], which it must enter (not only run along a side, as
        obstacles_crossed and blocking find them): (i, t_min, t_max) per piece, pieces that are points left out.

        A convex obstacle (most are: grown boxes) is cut in closed form against the half-planes of its sides
        (Cyrus-Beck), all pairs at once; any other by shapely's intersection, t being each piece vertex's
        (x - origin) @ direction. Both agree to rounding (tested against shapely on every kind of crossing).
        """
        o = np.asarray(origins, dtype=float).reshape(-1, 2)
        d = np.asarray(directions, dtype=float).reshape(-1, 2)
        length = np.asarray(lengths, dtype=float).reshape(-1)
        k = np.asarray(obstacles, dtype=np.int64).reshape(-1)
        corner, normal = self._convex_sides
        convex = np.nonzero(self._is_convex[k])[0]
        # side j of obstacle k bounds the closed half-plane normal . (x - corner) <= 0: t * den <= num
        num = np.einsum("psc,psc->ps", normal[k[convex]], corner[k[convex]] - o[convex, None, :])
        den = np.einsum("psc,pc->ps", normal[k[convex]], d[convex])
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = num / den
        low = np.max(np.where(den < 0, bound, -np.inf), axis=1, initial=0.0)
        high = np.min(np.where(den > 0, bound, np.inf), axis=1, initial=np.inf)
        high = np.minimum(high, length[convex])
        inside = ~np.any((den == 0) & (num < 0), axis=1) & (high > low)
        pair, t0, t1 = [convex[inside]], [low[inside]], [high[inside]]
        other = np.nonzero(~self._is_convex[k])[0]
        if len(other):
            lines = shapely.linestrings(np.stack([o[other], o[other] + d[other] * length[other, None]], axis=1))
            pieces, of = parts_array(shapely.intersection(self.obstacle_array[k[other]], lines), other, "LineString")
            if len(pieces):
                coords, vertex_of = shapely.get_coordinates(pieces, return_index=True)
                t = np.einsum("vc,vc->v", coords - o[of[vertex_of]], d[of[vertex_of]])
                first = np.searchsorted(vertex_of, np.arange(len(pieces)))
                pair.append(of), t0.append(np.minimum.reduceat(t, first)), t1.append(np.maximum.reduceat(t, first))
        return np.concatenate(pair), np.concatenate(t0), np.concatenate(t1)

    @cached_property
    def _convex_rings(self) -> tuple[np.ndarray | None, ...]:
        """Each merged obstacle's ring when it is convex without holes (see _convex_ring), else None (built once)."""
        return tuple(_convex_ring(p) for p in self.obstacles)

    @cached_property
    def _is_convex(self) -> np.ndarray:
        """Which merged obstacles are convex polygons without holes (every turn of the ring one way or straight)."""
        return np.asarray([r is not None for r in self._convex_rings], dtype=bool)

    @cached_property
    def _convex_sides(self) -> tuple[np.ndarray, np.ndarray]:
        """For every merged obstacle, padded to the most sides of a convex one: each side's first corner and its
        outward normal, (obstacles, sides, 2) each; zero normals (no constraint) for padding and non-convex ones."""
        rings = self._convex_rings
        sides = max((len(r) - 1 for r in rings if r is not None), default=1)
        corner = np.zeros((len(rings), sides, 2))
        normal = np.zeros((len(rings), sides, 2))
        for k, ring in enumerate(rings):
            if ring is None:
                continue
            e = np.diff(ring, axis=0)
            corner[k, :len(e)] = ring[:-1]
            normal[k, :len(e)] = np.stack([e[:, 1], -e[:, 0]], axis=1)  # outward for a counter-clockwise ring
        return corner, normal

    @cached_property
    def obstacle_array(self) -> np.ndarray:
        """The merged obstacles as a numpy object array, for shapely's vectorised functions (built once)."""
        return np.asarray(self.obstacles, dtype=object)

    @cached_property
    def obstacle_vertices(self) -> tuple[np.ndarray, ...]:
        """Every vertex (n, 2) of each merged obstacle, exterior and holes (read-only; built once)."""
        verts = tuple(shapely.get_coordinates(p) for p in self.obstacles)
        for v in verts:
            v.flags.writeable = False
        return verts

    # -- corners --------------------------------------------------------------------------------------------

    def corners_of(self, obstacles: Sequence[int]) -> list[np.ndarray]:
        """The free convex corners (see corners) of the given merged obstacles."""
        return list(self._corners[0][np.isin(self._corner_owner, list(obstacles))])

    def corners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Convex corners of the grown obstacles that lie in the free region: the visibility graph's nodes.

        Returns (points, previous neighbour, next neighbour), each (n, 2). Only vertices where the free region
        turns (a reflex free-space angle) can be on a shortest path; straight-through and concave vertices
        and corners outside the shrunk bounds are left out. Computed once per configuration space.
        """
        return self._corners

    @cached_property
    def _corner_owner(self) -> np.ndarray:
        """For each corner, the index of the merged obstacle it belongs to (-1: none)."""
        tree = shapely.STRtree(list(self.obstacles))
        inp, obs = tree.query(shapely.points(self._corners[0]), predicate="dwithin", distance=10 * GEOMETRY_TOLERANCE)
        owner = np.full(len(self._corners[0]), -1)
        owner[inp] = obs
        return owner

    @cached_property
    def _corners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pts, prev, nxt = [], [], []
        for part in polygon_parts(self.free):
            part = shapely.orient_polygons(part)
            for ring in [part.exterior, *part.interiors]:
                c = np.asarray(ring.coords)[:-1]
                if len(c) < 3:
                    continue
                p, n = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
                u, v = c - p, n - c
                cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
                scale = np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)
                reflex = cross < -1e-9 * np.maximum(scale, 1e-300)  # right turn with the free region on the left
                pts.append(c[reflex]), prev.append(p[reflex]), nxt.append(n[reflex])
        if not pts:
            empty = np.zeros((0, 2))
            return empty, empty, empty
        return np.concatenate(pts), np.concatenate(prev), np.concatenate(nxt)


@dataclass(frozen=True, eq=False)
class InteriorRaster:
    """Cells lying wholly inside an obstacle, to reject blocked segments fast; the exact test decides the rest.

    A segment with a sample point in such a cell surely enters an obstacle's interior, so it is rejected
    without the exact (and, for long diagonal segments, costly) shapely test. The raster never accepts.
    """

    origin: tuple[float, float]
    cell: float
    """Cell side [m]."""
    inside: np.ndarray
    """(rows, cols) bool: cell wholly inside an obstacle."""

    @classmethod
    def build(cls, bounds: Sequence[float], polygons: Sequence[Polygon]) -> InteriorRaster | None:
        if not polygons:
            return None
        xmin, ymin, xmax, ymax = bounds
        cell = max(xmax - xmin, ymax - ymin) / RASTER_CELLS
        cols, rows = int(math.ceil((xmax - xmin) / cell)) + 1, int(math.ceil((ymax - ymin) / cell)) + 1
        image = np.zeros((rows, cols), dtype=np.uint8)
        shift = 8  # sub-pixel bits of cv2.fillPoly
        # erode by 2 cells: any cell OpenCV fills then lies wholly inside the polygon, whatever its fill rule
        for eroded in shapely.buffer(np.asarray(polygons, dtype=object), -2 * cell, join_style="mitre"):
            for part in polygon_parts(eroded):
                rings = [part.exterior, *part.interiors]
                pts = [np.round((np.asarray(r.coords) - (xmin, ymin)) / cell * (1 << shift)
                                - 0.5 * (1 << shift)).astype(np.int32)
                       for r in rings]
                cv2.fillPoly(image, [pts[0]], 1, lineType=cv2.LINE_8, shift=shift)
                if len(pts) > 1:
                    cv2.fillPoly(image, pts[1:], 0, lineType=cv2.LINE_8, shift=shift)
        if not image.any():
            return None
        # holes filled with 0 may have cleared cells near their rim that are inside: only ever safer
        return cls(origin=(xmin, ymin), cell=cell, inside=image.astype(bool))

    def surely_blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """For segments a[i] -> b[i], True where a sample point falls in a wholly-inside cell."""
        if not len(a):
            return np.zeros(0, dtype=bool)
        t = ((np.arange(RASTER_SAMPLES) + 0.5) / RASTER_SAMPLES).astype(np.float32)
        ca = ((a - self.origin) / self.cell).astype(np.float32)  # endpoints in cell units
        cb = ((b - self.origin) / self.cell).astype(np.float32)
        rows, cols = self.inside.shape
        c = np.clip((ca[:, None, 0] + (cb[:, None, 0] - ca[:, None, 0]) * t).astype(np.int32), 0, cols - 1)
        r = np.clip((ca[:, None, 1] + (cb[:, None, 1] - ca[:, None, 1]) * t).astype(np.int32), 0, rows - 1)
        hit = self.inside[r, c]
        return hit.any(axis=1)


def path_length(path: Sequence[Point2]) -> float:
    """Total Euclidean length [m] of a polyline."""
    pts = np.asarray(path, dtype=float)
    if len(pts) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def path_clearance(path: Sequence[Point2], polygons: Sequence[Polygon]) -> float:
    """Smallest distance [m] between the polyline and any of the (original) polygons; inf without polygons."""
    if not polygons:
        return math.inf
    line = shapely.linestrings(path) if len(path) > 1 else Point(path[0])
    return float(min(line.distance(p) for p in polygons))


def wall_clearance(path: Sequence[Point2], bounds: Sequence[float]) -> float:
    """Smallest distance [m] between the polyline's vertices and the walls (a box is convex, so vertices suffice)."""
    pts = np.asarray(path, dtype=float)
    xmin, ymin, xmax, ymax = bounds
    return float(np.min(np.concatenate([pts[:, 0] - xmin, xmax - pts[:, 0], pts[:, 1] - ymin, ymax - pts[:, 1]])))


def wrap_angle(angle: float) -> float:
    """The angle [rad] wrapped to [-pi, pi) (the one angle wrap of the planner's timing and the simulator).

    >>> wrap_angle(3 * math.pi / 2) == -math.pi / 2, wrap_angle(math.pi) == -math.pi, wrap_angle(-0.5)
    (True, True, -0.5)
    """
    return float((angle + math.pi) % (2.0 * math.pi) - math.pi)
