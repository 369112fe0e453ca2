"""Headless video to mp4: a top-down view (sim.topview) or TinyRenderer camera frames, with an OpenCV overlay.

Frames are taken at a fixed video rate (``RenderConfig.fps`` frames per simulated second), independent of
the physics rate; the simulation loop calls :meth:`VideoRenderer.frame` when a frame is due, with the
recorder's observation (sim.recorder). The overlay projects world points with the view's own projection (the
top view's affine map, or the camera's view and projection matrices), so drawn paths sit exactly on the
rendered floor and a contact marker exactly on the contact point.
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
from sim.recorder import HOLD_KINDS, Observation
from sim.robot import robot_rgba
from sim.topview import SHIFT, TopView, fixed, point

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


#: Overlay colours (BGR). Robot colours (sim.robot.robot_rgba) avoid the red and amber hues.
CONTACT_BGR = (0, 0, 255)
NEAR_MISS_BGR = (0, 191, 255)
EXECUTION_BGR = (230, 140, 0)
FAULT_BGR = (230, 0, 230)
WAIT_BGR = (255, 255, 255)
#: How long [s of simulated time] a contact marker stays on screen after the contact event.
CONTACT_HOLD_S = 1.0
#: The legend's entries, left to right.
LEGEND = (("contact", "contact"), ("near", "near miss (gap < D_s/2)"), ("wait", "plan wait"),
          ("execution", "held by execution"), ("fault", "fault"))


class VideoRenderer:
    """Writes the frames of one run to an mp4 file; use as a context manager (closes the file).

    ``config.view`` picks the picture: "top" (sim.topview, drawn from the world's geometry) or "3d" (the
    TinyRenderer camera). Both get the same overlay, projected with the view's own projection: planned paths
    and goals, each robot's footprint circle of its true radius with its heading and id, a glyph for a held
    robot (plan wait, execution-layer hold, fault), an amber ring on a near miss, a red marker with the two
    bodies' names on every kept contact event for CONTACT_HOLD_S after it, a banner with the clock and the
    verdict so far, and a legend.
    """

    def __init__(self, path: str | Path, world, plans, config: RenderConfig, *, client: int, title: str = ""):
        self.path = Path(path)
        self.config = config
        self.client = client
        self.title = title
        self.frames = 0
        self.font_scale = fs = max(0.35, min(0.5, config.height / 960))
        self.line_px = int(round(17 * fs / 0.45))
        self.banner_px = 2 * self.line_px + 4
        self.legend_px = self.line_px + 4
        self.colors = [_bgr(robot_rgba(i)) for i in range(len(plans))]
        self.ids = [plan.id for plan in plans]
        self.robot_height = float(world.robot.height)
        self.robot_radius = float(world.robot.radius)
        self.top: TopView | None = None
        self.camera: Camera | None = None
        if config.view == "top":
            self.top = TopView(world.bounds, config.width, config.height, top=self.banner_px, bottom=self.legend_px)
            self.project = self.top.project
            polygons = [np.asarray(poly.exterior.coords)[:-1] for poly in world.obstacle_polygons()]
            self.static = self._with_plans(self.top.background(polygons), plans)
        else:
            self.camera = Camera(world.bounds, config)
            self.project = self.camera.project
            self.static = None
        self._plans = plans
        self.legend = self._legend()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*FOURCC), float(config.fps),
                                      (config.width, config.height))
        if not self.writer.isOpened():
            raise VideoError(f"{self.path}: OpenCV cannot open an {FOURCC} video writer")

    # -- the picture ----------------------------------------------------------------------------------

    def _with_plans(self, image: np.ndarray, plans) -> np.ndarray:
        """image with the planned paths (blended) and the goals drawn on it."""
        overlay = image.copy()
        z = 0.01
        for plan, color in zip(plans, self.colors):
            pts = self.project(np.c_[np.asarray(plan.path, float), np.full(len(plan.path), z)])
            cv2.polylines(overlay, [fixed(pts)], False, color, 2, cv2.LINE_AA, SHIFT)
        image = cv2.addWeighted(overlay, 0.6, image, 0.4, 0)
        for plan, color in zip(plans, self.colors):
            c = self.project(np.array([[*plan.path[-1], z]]))[0]
            cv2.drawMarker(image, (int(round(c[0])), int(round(c[1]))), color, cv2.MARKER_TILTED_CROSS, 9, 2,
                           cv2.LINE_AA)
        return image

    def picture(self) -> np.ndarray:
        """This frame's picture before the robots: the top view's static image, or a camera image with plans."""
        if self.static is not None:
            return self.static.copy()
        return self._with_plans(self.camera.capture(self.client), self._plans)

    def draw(self, t: float, poses: np.ndarray, seen: Observation | None = None) -> np.ndarray:
        """The annotated frame (BGR) for simulated time t [s]; poses is (n, 2+) robot centres [m], seen the
        recorder's observation (headings, holds, near misses, contacts; None: robots only)."""
        image = self.picture()
        self._robots(image, np.asarray(poses, dtype=float), seen)
        if seen is not None:
            self._contacts(image, t, seen)
        self._banner(image, t, seen)
        image[self.config.height - self.legend_px:] = self.legend
        return image

    def frame(self, t: float, poses: np.ndarray, seen: Observation | None = None) -> None:
        """Draw the frame for simulated time t [s] (see draw) and write it to the video."""
        self.writer.write(self.draw(t, poses, seen))
        self.frames += 1

    def _robots(self, image: np.ndarray, poses: np.ndarray, seen: Observation | None) -> None:
        n = len(poses)
        xy = poses[:, :2]
        r, h = self.robot_radius, self.robot_height
        centres = self.project(np.c_[xy, np.full(n, h)])
        yaw = seen.pose[:, 2] if seen is not None else (poses[:, 2] if poses.shape[1] > 2 else None)
        if self.top is not None:
            rings = None
            rad_px = np.full(n, r * self.top.scale)
        else:  # the footprint at the chassis top, projected: an ellipse-like ring of the true radius
            angles = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
            ring = np.c_[np.cos(angles), np.sin(angles)] * r
            pts = (xy[:, None, :] + ring[None, :, :]).reshape(-1, 2)
            rings = self.project(np.c_[pts, np.full(len(pts), h)]).reshape(n, len(angles), 2)
            rad_px = np.abs(rings[:, :, 0] - centres[:, None, 0]).max(axis=1)
        tips = None
        if yaw is not None:
            tips = self.project(np.c_[xy + r * np.c_[np.cos(yaw), np.sin(yaw)], np.full(n, h)])
        fs = self.font_scale
        for i in range(n):
            c = point(centres[i])
            color = self.colors[i]
            rad = max(2.0, float(rad_px[i]))
            if seen is not None and seen.near_miss[i]:
                cv2.circle(image, c, int(round((rad + 3) * 16)), NEAR_MISS_BGR, 3, cv2.LINE_AA, SHIFT)
            if rings is None:
                cv2.circle(image, c, int(round((rad + 0.5) * 16)), (0, 0, 0), 4, cv2.LINE_8, SHIFT)  # outline
                cv2.circle(image, c, int(round(rad * 16)), color, 2, cv2.LINE_AA, SHIFT)
            else:
                cv2.polylines(image, [fixed(rings[i])], True, (0, 0, 0), 3, cv2.LINE_AA, SHIFT)
                cv2.polylines(image, [fixed(rings[i])], True, color, 2, cv2.LINE_AA, SHIFT)
            if tips is not None:
                cv2.line(image, c, point(tips[i]), color, 2, cv2.LINE_AA, SHIFT)
            if seen is not None and seen.hold[i]:
                at = (int(round(centres[i][0])), int(round(centres[i][1])))
                _glyph(image, seen.hold[i], at, max(2, int(rad * 0.5)))  # inside the footprint ring
            org = (int(centres[i][0] + rad + 2), int(centres[i][1] - rad))
            cv2.putText(image, self.ids[i], org, cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(image, self.ids[i], org, cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)

    def _contacts(self, image: np.ndarray, t: float, seen: Observation) -> None:
        """A red marker and the two bodies' names on every kept contact event of the last CONTACT_HOLD_S."""
        fs = self.font_scale
        for event in seen.events:
            if not (event.time_s - 1e-9 <= t < event.time_s + CONTACT_HOLD_S):
                continue
            c = self.project(np.array([event.position], dtype=float))[0]
            cv2.circle(image, point(c), 7 << SHIFT, (0, 0, 0), 2, cv2.LINE_AA, SHIFT)
            cv2.circle(image, point(c), 6 << SHIFT, CONTACT_BGR, -1, cv2.LINE_AA, SHIFT)
            text = f"{event.a} x {event.b}"
            width = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)[0][0]
            x = c[0] + 9 if c[0] + 9 + width < self.config.width else c[0] - 9 - width  # keep it in the frame
            org = (int(x), int(min(c[1] + 14, self.config.height - self.legend_px - 4)))
            cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, fs, CONTACT_BGR, 1, cv2.LINE_AA)

    def _banner(self, image: np.ndarray, t: float, seen: Observation | None) -> None:
        """Clock and title on the first line; the verdict so far on the second."""
        fs, line = self.font_scale, self.line_px
        cv2.rectangle(image, (0, 0), (self.config.width, self.banner_px), (0, 0, 0), -1)
        text = f"t = {t:6.2f} s"
        if self.title:
            text = f"{self.title}   {text}"
        cv2.putText(image, text, (6, line - 4), cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)
        if seen is None:
            return
        obstacle, robot = seen.contacts
        held = {kind: seen.hold.count(kind) for kind in HOLD_KINDS}
        parts = [(f"contacts: obstacle {obstacle}, robot {robot}", CONTACT_BGR if obstacle + robot else WHITE),
                 (f"late {seen.late}", NEAR_MISS_BGR if seen.late else WHITE),
                 (f"near misses {seen.near_misses}", NEAR_MISS_BGR if seen.near_misses else WHITE),
                 (f"held: execution {held['execution']}, fault {held['fault']}, wait {held['wait']}", WHITE)]
        x = 6
        for label, color in parts:
            cv2.putText(image, label, (x, 2 * line - 2), cv2.FONT_HERSHEY_SIMPLEX, fs, color, 1, cv2.LINE_AA)
            x += cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)[0][0] + 14

    def _legend(self) -> np.ndarray:
        """The legend strip (drawn once): each marker the overlay uses and what it means."""
        strip = np.zeros((self.legend_px, self.config.width, 3), dtype=np.uint8)
        fs = self.font_scale
        x, y = 10, self.legend_px // 2
        for kind, label in LEGEND:
            if kind == "contact":
                cv2.circle(strip, (x, y), 5, CONTACT_BGR, -1, cv2.LINE_AA)
            elif kind == "near":
                cv2.circle(strip, (x, y), 5, NEAR_MISS_BGR, 2, cv2.LINE_AA)
            else:
                _glyph(strip, kind, (x, y), 5)
            x += 9
            cv2.putText(strip, label, (x, y + 4), cv2.FONT_HERSHEY_SIMPLEX, fs * 0.9, (255, 255, 255), 1, cv2.LINE_AA)
            x += cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, fs * 0.9, 1)[0][0] + 16
        return strip

    def close(self) -> None:
        self.writer.release()

    def __enter__(self) -> VideoRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


WHITE = (255, 255, 255)


def _glyph(image: np.ndarray, kind: str, c: tuple[int, int], size: int) -> None:
    """The mark of a held robot at pixel c: plan wait two white bars (pause), execution-layer hold a blue
    square (stop), fault a magenta triangle (warning); size is the half-width [px]."""
    x, y = c
    if kind == "wait":
        w = max(1, size // 2)
        for dx in (-size + w // 2, size - w - w // 2):
            cv2.rectangle(image, (x + dx - 1, y - size - 1), (x + dx + w + 1, y + size + 1), (0, 0, 0), -1)
            cv2.rectangle(image, (x + dx, y - size), (x + dx + w, y + size), WAIT_BGR, -1)
    elif kind == "execution":
        cv2.rectangle(image, (x - size - 1, y - size - 1), (x + size + 1, y + size + 1), (255, 255, 255), -1)
        cv2.rectangle(image, (x - size, y - size), (x + size, y + size), EXECUTION_BGR, -1)
    elif kind == "fault":
        tri = np.array([[x, y - size - 1], [x + size + 1, y + size], [x - size - 1, y + size]], dtype=np.int32)
        cv2.fillPoly(image, [tri], (255, 255, 255), cv2.LINE_AA)
        cv2.fillPoly(image, [np.array([[x, y - size + 1], [x + size - 1, y + size - 1], [x - size + 1, y + size - 1]],
                                      dtype=np.int32)], FAULT_BGR, cv2.LINE_AA)


def video_to_gif(video: str | Path, gif: str | Path, *, start_s: float = 0.0, duration_s: float = 12.0,
                 fps: float = 10.0, width: int = 480, speed: float = 1.0, colors: int | None = None) -> int:
    """Write a GIF excerpt of an mp4 (OpenCV's animation writer); returns the number of frames written.

    fps frames per second of the video are kept, shown speed times faster than real time. colors, when given
    (2-256), maps every frame to one shared palette of that many colours without dithering (Pillow, which
    matplotlib brings): flat drawings such as the top view then lose the video's compression noise and
    the GIF shrinks several times.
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
    delay = max(20, int(round(1000 * every / src_fps / speed)))
    if colors is not None:
        _write_paletted_gif(gif, frames, colors=colors, delay_ms=delay)
        return len(frames)
    animation = cv2.Animation()
    animation.frames = frames
    animation.durations = [delay] * len(frames)
    if not cv2.imwriteanimation(str(gif), animation):
        raise VideoError(f"{gif}: OpenCV cannot write the GIF")
    return len(frames)


def _write_paletted_gif(gif: str | Path, frames: list[np.ndarray], *, colors: int, delay_ms: int) -> None:
    """frames (BGR) as a looping GIF with one palette of colors colours (octree over a montage of 8 frames)."""
    from PIL import Image  # Pillow: a dependency of matplotlib

    if not 2 <= colors <= 256:
        raise VideoError(f"{gif}: colors must be between 2 and 256, got {colors}")
    images = [Image.fromarray(cv2.cvtColor(f, cv2.COLOR_BGR2RGB)) for f in frames]
    montage = Image.fromarray(np.concatenate([np.asarray(im) for im in images[::max(1, len(images) // 8)]]))
    palette = montage.quantize(min(colors, 255), method=Image.Quantize.FASTOCTREE)
    paletted = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    try:
        paletted[0].save(str(gif), format="GIF", save_all=True, append_images=paletted[1:], duration=delay_ms,
                         loop=0, optimize=True)
    except OSError as exc:
        raise VideoError(f"{gif}: cannot write the GIF: {exc}") from None
