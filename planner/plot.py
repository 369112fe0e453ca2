"""Figure of a world and its planned paths (OpenCV, PNG): obstacles, grown and inflated shapes, baselines,
waypoints, legend."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
import shapely

from planner.atomic import write_atomically
from planner.geometry import grow, polygon_parts
from planner.paths.base import PathResult
from planner.world import World

#: BGR colours per algorithm, chosen to stay apart for colour-blind readers (blue, orange, green).
ALGORITHM_COLOURS = {"vg": (178, 114, 0), "ca": (0, 159, 230), "oca": (115, 158, 0)}
OBSTACLE = (110, 110, 110)
GROWN = (200, 170, 120)
INFLATED = (170, 200, 230)
BASELINE = (140, 140, 140)
TEXT = (30, 30, 30)


class Canvas:
    """Maps world metres to pixels (y up in the world, down in the image) and draws anti-aliased shapes."""

    def __init__(self, bounds: Sequence[float], width: int, margin: int = 40, panel: int = 260):
        xmin, ymin, xmax, ymax = bounds
        self.bounds, self.margin = bounds, margin
        self.scale = (width - 2 * margin - panel) / (xmax - xmin)  # [px/m]
        self.map_right = width - margin - panel
        height = max(int(math.ceil((ymax - ymin) * self.scale)) + 2 * margin + 60, 320)
        self.image = np.full((height, width, 3), 255, dtype=np.uint8)

    def px(self, points) -> np.ndarray:
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        xmin, _, _, ymax = self.bounds
        u = (pts[:, 0] - xmin) * self.scale + self.margin
        v = (ymax - pts[:, 1]) * self.scale + self.margin + 30
        return np.round(np.stack([u, v], axis=1) * 16).astype(np.int32)  # 4 bits of sub-pixel precision

    def polygon(self, coords, colour, *, fill: bool = False, thickness: int = 1) -> None:
        pts = self.px(coords)
        if fill:
            cv2.fillPoly(self.image, [pts], colour, cv2.LINE_AA, shift=4)
        else:
            cv2.polylines(self.image, [pts], True, colour, thickness, cv2.LINE_AA, shift=4)

    def line(self, coords, colour, *, thickness: int = 2, dashed: bool = False) -> None:
        pts = np.asarray(coords, dtype=float)
        if dashed:
            dash = 8 / self.scale  # [m] of one dash
            for a, b in zip(pts, pts[1:]):
                n = max(1, int(np.linalg.norm(b - a) / dash))
                for k in range(0, n, 2):
                    self.line([a + (b - a) * k / n, a + (b - a) * min(k + 1, n) / n], colour, thickness=thickness)
            return
        cv2.polylines(self.image, [self.px(pts)], False, colour, thickness, cv2.LINE_AA, shift=4)

    def dot(self, point, colour, radius_px: int, *, filled: bool = True) -> None:
        c = self.px(point)[0]
        cv2.circle(self.image, (int(c[0]), int(c[1])), radius_px * 16, colour, -1 if filled else 1, cv2.LINE_AA,
                   shift=4)

    def text(self, point, label: str, colour=TEXT, *, scale: float = 0.45, offset=(6, -6)) -> None:
        c = self.px(point)[0] // 16
        cv2.putText(self.image, label, (int(c[0]) + offset[0], int(c[1]) + offset[1]), cv2.FONT_HERSHEY_SIMPLEX,
                    scale, colour, 1, cv2.LINE_AA)


def draw_world(world: World, results: Mapping[str, Sequence[PathResult]], *, width: int = 1600) -> np.ndarray:
    """The figure as a BGR image: world, grown (radius) and inflated (radius + D_s) obstacles, baselines, paths."""
    canvas = Canvas(world.bounds, width)
    xmin, ymin, xmax, ymax = world.bounds
    radius, safety = world.robot.radius, world.planner.safety_distance
    polygons = world.obstacle_polygons()
    if "oca" in results and safety > 0:
        for part in polygon_parts(shapely.union_all(grow(polygons, radius + safety))):
            canvas.polygon(part.exterior.coords, INFLATED, fill=True)
    for part in polygon_parts(shapely.union_all(grow(polygons, radius))):
        canvas.polygon(part.exterior.coords, GROWN, fill=True)
        for ring in part.interiors:
            canvas.polygon(ring.coords, (255, 255, 255), fill=True)
    for poly in polygons:
        canvas.polygon(poly.exterior.coords, OBSTACLE, fill=True)
    canvas.polygon([(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)], TEXT, thickness=3)
    for task in world.robots:
        canvas.line([task.start, task.goal], BASELINE, thickness=1, dashed=True)
    for algorithm, paths in results.items():
        colour = ALGORITHM_COLOURS.get(algorithm, (60, 60, 200))
        for result in paths:
            canvas.line(result.path, colour, thickness=2)
            for p in result.path[1:-1]:
                canvas.dot(p, colour, 3)
    for task in world.robots:
        canvas.dot(task.start, (40, 40, 40), 6)
        canvas.dot(task.goal, (40, 40, 200), 6, filled=False)
        canvas.text(task.start, task.id)
    _legend(canvas, world, list(results))
    return canvas.image


def _legend(canvas: Canvas, world: World, algorithms: list[str]) -> None:
    img = canvas.image
    title = (f"{world.name}: {len(world.obstacles)} obstacles, {len(world.robots)} robots, "
             f"radius {world.robot.radius:g} m")
    if "oca" in algorithms:
        title += f", D_s {world.planner.safety_distance:g} m"
    cv2.putText(img, title, (canvas.margin, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.6, TEXT, 1, cv2.LINE_AA)
    entries = [(a.upper() + " path", ALGORITHM_COLOURS.get(a, (60, 60, 200)), "line") for a in algorithms]
    entries += [("obstacle", OBSTACLE, "box"), ("grown by radius", GROWN, "box")]
    if "oca" in algorithms:
        entries.append(("inflated by radius + D_s", INFLATED, "box"))
    entries += [("baseline start-goal", BASELINE, "dash"), ("start", (40, 40, 40), "dot"),
                ("goal", (40, 40, 200), "ring")]
    x0 = canvas.map_right + 40
    y0 = 70
    cv2.rectangle(img, (x0 - 10, y0 - 5), (x0 + 225, y0 + 20 * len(entries) + 5), (255, 255, 255), -1)
    cv2.rectangle(img, (x0 - 10, y0 - 5), (x0 + 225, y0 + 20 * len(entries) + 5), TEXT, 1)
    for k, (label, colour, kind) in enumerate(entries):
        y = y0 + 20 * k + 10
        if kind == "line":
            cv2.line(img, (x0, y), (x0 + 30, y), colour, 2, cv2.LINE_AA)
        elif kind == "dash":
            for s in range(0, 30, 8):
                cv2.line(img, (x0 + s, y), (x0 + s + 4, y), colour, 1, cv2.LINE_AA)
        elif kind == "box":
            cv2.rectangle(img, (x0, y - 6), (x0 + 30, y + 6), colour, -1)
        elif kind == "dot":
            cv2.circle(img, (x0 + 15, y), 6, colour, -1, cv2.LINE_AA)
        else:
            cv2.circle(img, (x0 + 15, y), 6, colour, 1, cv2.LINE_AA)
        cv2.putText(img, label, (x0 + 40, y + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, TEXT, 1, cv2.LINE_AA)
    # scale bar: a round number of metres near 1/6 of the width
    span = (world.bounds[2] - world.bounds[0]) / 6
    metres = 10 ** math.floor(math.log10(span))
    metres *= 5 if span / metres >= 5 else 2 if span / metres >= 2 else 1
    y = img.shape[0] - 12
    cv2.line(img, (canvas.margin, y), (canvas.margin + int(metres * canvas.scale), y), TEXT, 3)
    cv2.putText(img, f"{metres:g} m", (canvas.margin + int(metres * canvas.scale) + 8, y + 5),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, TEXT, 1, cv2.LINE_AA)


def save_png(image: np.ndarray, path: str | Path) -> None:
    """Write the PNG whole or not at all (planner.atomic)."""
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode the PNG")
    write_atomically(path, encoded.tobytes())
