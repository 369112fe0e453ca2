"""The top view: an orthographic top-down picture of the world drawn with OpenCV from its geometry (no camera).

The world's bounds are fitted into the frame between a banner strip at the top and a legend strip at the
bottom, with the same scale [px/m] on both axes and the y axis pointing up, so a robot's footprint is a circle
of ``radius * scale`` pixels and any world point projects by one affine map (:meth:`TopView.project`). The
static part (floor, walls, obstacles, scale bar) is drawn once; each frame starts from a copy of it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

#: Fixed-point bits OpenCV's drawing functions get (sub-pixel positions: 1/16 px).
SHIFT = 4
FLOOR_BGR = (236, 238, 238)
OUTSIDE_BGR = (90, 90, 90)
WALL_BGR = (60, 60, 60)
OBSTACLE_BGR = (120, 140, 165)
OBSTACLE_EDGE_BGR = (60, 75, 95)


def fixed(points: np.ndarray) -> np.ndarray:
    """Pixel coordinates as OpenCV's fixed-point int32 (with SHIFT fractional bits)."""
    return np.round(np.asarray(points, dtype=float) * (1 << SHIFT)).astype(np.int32)


def point(xy: Sequence[float]) -> tuple[int, int]:
    """One pixel position as the fixed-point tuple OpenCV's drawing functions take (with shift=SHIFT)."""
    return (int(round(float(xy[0]) * (1 << SHIFT))), int(round(float(xy[1]) * (1 << SHIFT))))


class TopView:
    """Orthographic projection of the world's bounds into a width x height frame, and its static picture."""

    def __init__(self, bounds: Sequence[float], width: int, height: int, *, top: int = 0, bottom: int = 0,
                 margin: int = 6):
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        self.width, self.height = int(width), int(height)
        self.bounds = (xmin, ymin, xmax, ymax)
        avail_w = self.width - 2 * margin
        avail_h = self.height - top - bottom - 2 * margin
        self.scale = min(avail_w / (xmax - xmin), avail_h / (ymax - ymin))
        """Pixels per metre."""
        self.x0 = (self.width - self.scale * (xmax - xmin)) / 2
        self.y0 = top + margin + (avail_h - self.scale * (ymax - ymin)) / 2

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (n, 2) of world points (n, 2) or (n, 3) [m] (z is ignored).

        >>> TopView((0, 0, 10, 5), 120, 70, margin=10).project(np.array([[0.0, 0.0], [10.0, 5.0]])).tolist()
        [[10.0, 60.0], [110.0, 10.0]]
        """
        pts = np.asarray(points, dtype=float)
        pts = pts.reshape(-1, pts.shape[-1] if pts.ndim > 1 else 2)
        xmin, _, _, ymax = self.bounds
        return np.c_[self.x0 + (pts[:, 0] - xmin) * self.scale, self.y0 + (ymax - pts[:, 1]) * self.scale]

    def background(self, obstacles: Sequence[np.ndarray]) -> np.ndarray:
        """The static picture: floor, obstacles (polygons (k, 2) [m]), walls and a scale bar (BGR uint8)."""
        image = np.full((self.height, self.width, 3), OUTSIDE_BGR, dtype=np.uint8)
        xmin, ymin, xmax, ymax = self.bounds
        corners = self.project(np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]]))
        cv2.fillPoly(image, [fixed(corners)], FLOOR_BGR, cv2.LINE_AA, SHIFT)
        rings = [fixed(self.project(np.asarray(poly, dtype=float))) for poly in obstacles]
        if rings:
            cv2.fillPoly(image, rings, OBSTACLE_BGR, cv2.LINE_AA, SHIFT)
            cv2.polylines(image, rings, True, OBSTACLE_EDGE_BGR, 1, cv2.LINE_AA, SHIFT)
        cv2.polylines(image, [fixed(corners)], True, WALL_BGR, 2, cv2.LINE_AA, SHIFT)
        self._scale_bar(image, corners)
        return image

    def _scale_bar(self, image: np.ndarray, corners: np.ndarray) -> None:
        """A bar of a round length (1, 2, 5 x 10^k m) about a sixth of the world's width, at the bottom left."""
        span = (self.bounds[2] - self.bounds[0]) / 6
        k = 10 ** math.floor(math.log10(span))
        length = max(m * k for m in (1, 2, 5) if m * k <= span)
        x, y = corners[0][0] + 6, corners[0][1] - 6
        px = length * self.scale
        cv2.line(image, point((x, y)), point((x + px, y)), (0, 0, 0), 2, cv2.LINE_AA, SHIFT)
        for end in (x, x + px):
            cv2.line(image, point((end, y - 3)), point((end, y + 3)), (0, 0, 0), 1, cv2.LINE_AA, SHIFT)
        label = f"{length:g} m"
        cv2.putText(image, label, (int(x + px + 4), int(y + 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1,
                    cv2.LINE_AA)
