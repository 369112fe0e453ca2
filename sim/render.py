"""Headless video: TinyRenderer camera frames with an OpenCV overlay (paths, goals, labels, clock) to mp4.

Frames are taken at a fixed video rate (``RenderConfig.fps`` frames per simulated second), independent of
the physics rate; the simulation loop calls :meth:`VideoRenderer.frame` when a frame is due. The overlay
projects world points with the same view and projection matrices the camera uses, so drawn paths sit
exactly on the rendered floor.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from planner.errors import TestbedError
from sim.config import RenderConfig
from sim.robot import robot_rgba

#: MPEG-4 Part 2 in an mp4 container: written by every OpenCV build with FFmpeg, decoded by OpenCV,
#: VLC, mpv, QuickTime and ffmpeg-based players.
FOURCC = "mp4v"


class VideoError(TestbedError):
    """The video file cannot be written."""


def _bgr(rgba: Sequence[float], scale: float = 1.0) -> tuple[int, int, int]:
    r, g, b = (min(255, int(255 * c * scale)) for c in rgba[:3])
    return (b, g, r)


class Camera:
    """A fixed camera over the world's bounds, and the projection of world points to pixels."""

    def __init__(self, bounds: Sequence[float], config: RenderConfig, *, height: float = 0.5):
        xmin, ymin, xmax, ymax = bounds
        self.width, self.height = config.width, config.height
        target = [(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0]
        aspect = self.width / self.height
        corners = np.array([[x, y, z, 1.0] for x in (xmin, xmax) for y in (ymin, ymax) for z in (0.0, height)])
        distance = 0.5 * max(xmax - xmin, ymax - ymin) / math.tan(math.radians(config.camera_fov_deg) / 2)
        for _ in range(60):  # back off until the whole bounds box is in view with a small border
            view = p.computeViewMatrixFromYawPitchRoll(target, distance, 0.0, config.camera_pitch_deg, 0.0, 2)
            proj = p.computeProjectionMatrixFOV(config.camera_fov_deg, aspect, 0.1, distance * 4)
            self.view, self.proj = view, proj
            self._m = np.asarray(proj).reshape(4, 4).T @ np.asarray(view).reshape(4, 4).T
            clip = corners @ self._m.T
            ndc = clip[:, :2] / clip[:, 3:4]
            if np.all(np.abs(ndc) <= 0.94):
                break
            distance *= 1.06

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (n, 2) of world points (n, 3) [m]."""
        pts = np.c_[np.asarray(points, dtype=float).reshape(-1, 3), np.ones(len(points))]
        clip = pts @ self._m.T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1) * 0.5 * self.width, (1 - ndc[:, 1]) * 0.5 * self.height]

    def capture(self, client: int) -> np.ndarray:
        """One BGR frame from the tiny (CPU) renderer."""
        _, _, rgba, _, _ = p.getCameraImage(
            self.width, self.height, self.view, self.proj, renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK, shadow=0, lightDirection=[0.3, -0.4, 1.0], physicsClientId=client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)[:, :, :3]
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)


class VideoRenderer:
    """Writes the frames of one run to an mp4 file; use as a context manager (closes the file)."""

    def __init__(self, path: str | Path, world, plans, config: RenderConfig, *, client: int, title: str = ""):
        self.path = Path(path)
        self.config = config
        self.client = client
        self.title = title
        self.camera = Camera(world.bounds, config)
        self.frames = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*FOURCC), float(config.fps),
                                      (config.width, config.height))
        if not self.writer.isOpened():
            raise VideoError(f"{self.path}: OpenCV cannot open an {FOURCC} video writer")
        self.colors = [_bgr(robot_rgba(i)) for i in range(len(plans))]
        self.ids = [plan.id for plan in plans]
        z = 0.01
        self.paths = [self.camera.project(np.c_[np.asarray(plan.path, float), np.full(len(plan.path), z)])
                      for plan in plans]
        self.goals = [self.camera.project(np.array([[*plan.path[-1], z]]))[0] for plan in plans]
        self.robot_height = float(world.robot.height)
        self.robot_radius = float(world.robot.radius)
        self.font_scale = max(0.35, min(0.6, config.height / 900))

    def frame(self, t: float, poses: np.ndarray) -> None:
        """Render, annotate and write the frame for simulated time t [s]; poses is (n, 2+) robot centres [m]."""
        image = self.camera.capture(self.client)
        overlay = image.copy()
        for pts, color in zip(self.paths, self.colors):
            cv2.polylines(overlay, [np.round(pts).astype(np.int32)], False, color, 2, cv2.LINE_AA)
        image = cv2.addWeighted(overlay, 0.6, image, 0.4, 0)
        for (gx, gy), color in zip(self.goals, self.colors):
            c = (int(round(gx)), int(round(gy)))
            cv2.circle(image, c, 7, color, 2, cv2.LINE_AA)
            cv2.drawMarker(image, c, color, cv2.MARKER_CROSS, 8, 1, cv2.LINE_AA)
        top = np.c_[poses[:, :2], np.full(len(poses), self.robot_height)]
        centres = self.camera.project(top)
        rims = self.camera.project(top + np.array([self.robot_radius, 0.0, 0.0]))
        fs = self.font_scale
        for (cx, cy), (rx, ry), rid, color in zip(centres, rims, self.ids, self.colors):
            c = (int(round(cx)), int(round(cy)))
            rad = max(3, int(round(math.hypot(rx - cx, ry - cy))))
            cv2.circle(image, c, rad + 1, (0, 0, 0), 2, cv2.LINE_AA)
            cv2.circle(image, c, rad, color, 2, cv2.LINE_AA)
            org = (c[0] + rad + 2, c[1] - rad)
            cv2.putText(image, rid, org, cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(image, rid, org, cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)
        text = f"t = {t:6.2f} s"
        if self.title:
            text = f"{self.title}   {text}"
        cv2.rectangle(image, (0, 0), (self.config.width, int(28 * fs / 0.5)), (0, 0, 0), -1)
        cv2.putText(image, text, (8, int(20 * fs / 0.5)), cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)
        self.writer.write(image)
        self.frames += 1

    def close(self) -> None:
        self.writer.release()

    def __enter__(self) -> VideoRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def video_to_gif(video: str | Path, gif: str | Path, *, start_s: float = 0.0, duration_s: float = 12.0,
                 fps: float = 10.0, width: int = 480, speed: float = 1.0) -> int:
    """Write a GIF excerpt of an mp4 (OpenCV's animation writer); returns the number of frames written.

    fps frames per second of the video are kept, shown speed times faster than real time.
    """
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise VideoError(f"{video}: cannot be read")
    src_fps = cap.get(cv2.CAP_PROP_FPS) or fps
    every = max(1, int(round(src_fps / fps)))
    frames, index = [], 0
    try:
        while True:
            ok, image = cap.read()
            if not ok:
                break
            t = index / src_fps
            if t >= start_s + duration_s:
                break
            if t >= start_s and (index % every) == 0:
                h = int(round(image.shape[0] * width / image.shape[1])) // 2 * 2
                frames.append(cv2.resize(image, (width, h), interpolation=cv2.INTER_AREA))
            index += 1
    finally:
        cap.release()
    if not frames:
        raise VideoError(f"{video}: no frames between {start_s} s and {start_s + duration_s} s")
    animation = cv2.Animation()
    animation.frames = frames
    animation.durations = [max(20, int(round(1000 * every / src_fps / speed)))] * len(frames)
    if not cv2.imwriteanimation(str(gif), animation):
        raise VideoError(f"{gif}: OpenCV cannot write the GIF")
    return len(frames)
