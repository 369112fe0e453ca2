"""The static PyBullet scene: ground, walls on the bounds, and obstacles extruded from their polygons.

Concave obstacle polygons are split into convex parts (constrained Delaunay triangles merged greedily while
the union stays convex), each extruded into a static convex-hull prism: Bullet's convex-convex collision is
exact and cheap, where a concave triangle mesh would be neither. All parts of one obstacle report that
obstacle's id.
"""

from __future__ import annotations

from dataclasses import dataclass

import pybullet as p
import shapely
import shapely.affinity
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from sim.config import PhysicsConfig

#: A part counts as convex when its area is within this fraction of its convex hull's.
CONVEX_TOLERANCE = 1e-9

#: Collision margin [m] Bullet adds around convex-hull shapes (measured: a sphere reports 1 mm less gap).
MESH_MARGIN = 0.001

GROUND_RGBA = (0.82, 0.82, 0.80, 1.0)
WALL_RGBA = (0.35, 0.35, 0.40, 1.0)
OBSTACLE_RGBA = (0.55, 0.42, 0.30, 1.0)

#: PyBullet's built-in CPU renderer, which every DIRECT client loads; it keeps a render copy of each body made.
RENDERER_PLUGIN = "tinyRendererPlugin"


def without_camera(client: int) -> None:
    """Unload the renderer of a client that will never take a camera image (no video, or one drawn from the
    geometry alone): bodies made afterwards get no render copy, so a robot (cylinder and spheres) is made in
    about a fifth of the time. The physics is the same; a camera image of the client shows none of them. (Loading
    the plugin again gives the id of the one loaded; a PyBullet built without it gives -1: nothing to unload.)"""
    plugin = p.loadPlugin(RENDERER_PLUGIN, physicsClientId=client)
    if plugin >= 0:
        p.unloadPlugin(plugin, physicsClientId=client)


def is_convex(polygon: Polygon) -> bool:
    """True when the polygon equals its convex hull (up to float noise).

    >>> square, notched = [(0, 0), (2, 0), (2, 2), (0, 2)], [(0, 0), (2, 0), (2, 2), (1, 1), (0, 2)]
    >>> is_convex(Polygon(square)), is_convex(Polygon(notched))
    (True, False)
    """
    hull = polygon.convex_hull.area
    return hull - polygon.area <= CONVEX_TOLERANCE * max(hull, 1.0)


def convex_parts(polygon: Polygon) -> list[Polygon]:
    """The polygon as a list of convex polygons that tile it exactly (itself when already convex).

    >>> parts = convex_parts(Polygon([(0, 0), (3, 0), (3, 1), (1, 1), (1, 3), (0, 3)]))  # an L
    >>> len(parts), round(sum(q.area for q in parts), 9), all(is_convex(q) for q in parts)
    (2, 5.0, True)
    """
    polygon = orient(shapely.normalize(polygon), 1.0)
    if is_convex(polygon):
        return [polygon]
    triangles = [orient(t, 1.0) for t in shapely.constrained_delaunay_triangles(polygon).geoms if t.area > 0]
    parts: list[Polygon] = list(triangles)
    merged = True
    while merged:  # Hertel-Mehlhorn style: merge neighbours while the result stays convex
        merged = False
        parts.sort(key=lambda q: -q.area)
        for i in range(len(parts)):
            for j in range(i + 1, len(parts)):
                shared = parts[i].intersection(parts[j])
                if shared.length <= 0:
                    continue
                union = shapely.union(parts[i], parts[j])
                if isinstance(union, Polygon) and is_convex(union):
                    parts[i] = orient(shapely.simplify(union, 0.0), 1.0)
                    del parts[j]
                    merged = True
                    break
            if merged:
                break
    return parts


def prism_mesh(polygon: Polygon, height: float) -> tuple[list[tuple[float, float, float]], list[int]]:
    """Vertices and triangle indices (counter-clockwise seen from outside) of a convex polygon extruded to
    height [m]."""
    ring = list(orient(polygon, 1.0).exterior.coords)[:-1]
    n = len(ring)
    vertices = [(float(x), float(y), 0.0) for x, y in ring] + [(float(x), float(y), float(height)) for x, y in ring]
    indices: list[int] = []
    for k in range(1, n - 1):
        indices += [0, k + 1, k]              # bottom, facing down
        indices += [n, n + k, n + k + 1]      # top, facing up
    for k in range(n):
        a, b = k, (k + 1) % n
        indices += [a, b, n + b, a, n + b, n + a]
    return vertices, indices


@dataclass(frozen=True)
class Scene:
    """Body ids of the static scene in one PyBullet client."""

    client: int
    ground: int
    walls: dict[int, str]
    """Body id -> wall name ("wall:south" ...)."""
    obstacles: dict[int, str]
    """Body id -> obstacle id (several bodies per concave obstacle)."""

    def name(self, body: int) -> str:
        return self.walls.get(body) or self.obstacles.get(body) or ("ground" if body == self.ground else f"body {body}")


def build_scene(world, config: PhysicsConfig, *, client: int, visual: bool = True) -> Scene:
    """Create ground, walls and obstacles for world in the given client (visual False: without visual shapes,
    when nothing renders the scene; the same physics)."""
    xmin, ymin, xmax, ymax = world.bounds
    ground_shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    margin = config.wall_thickness + 0.5
    ground_visual = -1 if not visual else p.createVisualShape(
        p.GEOM_BOX, halfExtents=[(xmax - xmin) / 2 + margin, (ymax - ymin) / 2 + margin, 0.005],
        rgbaColor=GROUND_RGBA, visualFramePosition=[(xmin + xmax) / 2, (ymin + ymax) / 2, -0.005],
        physicsClientId=client)
    ground = p.createMultiBody(0, ground_shape, ground_visual, physicsClientId=client)
    p.changeDynamics(ground, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=client)

    walls: dict[int, str] = {}
    t, h = config.wall_thickness, config.wall_height
    w, d = xmax - xmin, ymax - ymin
    specs = {
        "wall:south": ((xmin + xmax) / 2, ymin - t / 2, w / 2 + t, t / 2),
        "wall:north": ((xmin + xmax) / 2, ymax + t / 2, w / 2 + t, t / 2),
        "wall:west": (xmin - t / 2, (ymin + ymax) / 2, t / 2, d / 2),
        "wall:east": (xmax + t / 2, (ymin + ymax) / 2, t / 2, d / 2),
    }
    for name, (cx, cy, hx, hy) in specs.items():
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, h / 2], physicsClientId=client)
        look = -1 if not visual else p.createVisualShape(p.GEOM_BOX, halfExtents=[hx, hy, h / 2], rgbaColor=WALL_RGBA,
                                                         physicsClientId=client)
        body = p.createMultiBody(0, shape, look, basePosition=[cx, cy, h / 2], physicsClientId=client)
        walls[body] = name

    obstacles: dict[int, str] = {}
    for obstacle in world.obstacles:
        for part in convex_parts(obstacle.polygon):
            body = _prism_body(part, config.obstacle_height, client, visual)
            obstacles[body] = obstacle.id
    return Scene(client=client, ground=ground, walls=walls, obstacles=obstacles)


def _prism_body(polygon: Polygon, height: float, client: int, visual: bool = True) -> int:
    """A static convex prism; vertices are given relative to the polygon's centroid (the body origin).

    Bullet adds a collision margin of MESH_MARGIN around a convex hull, so the collision hull is built from
    the polygon shrunk by that margin: its effective surface is the polygon itself.
    """
    cx, cy = polygon.centroid.x, polygon.centroid.y
    local = shapely.affinity.translate(polygon, -cx, -cy)
    vertices, indices = prism_mesh(local, height)
    inner = local.buffer(-MESH_MARGIN, join_style="mitre")
    if isinstance(inner, Polygon) and not inner.is_empty:
        hull, _ = prism_mesh(inner, height)
        hull = [(x, y, min(max(z, MESH_MARGIN), height - MESH_MARGIN)) for x, y, z in hull]
    else:  # a sliver thinner than two margins: keep it as it is
        hull = vertices
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=hull, physicsClientId=client)
    look = -1 if not visual else p.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices,
                                                     rgbaColor=OBSTACLE_RGBA, physicsClientId=client)
    return p.createMultiBody(0, shape, look, basePosition=[cx, cy, 0.0], physicsClientId=client)

