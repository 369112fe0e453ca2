"""What a run looked like, robot by robot: one observation per video frame and a 10 Hz record for the figure and trace.

The simulation loop hands :meth:`Recorder.observe` the robots' measured poses and speeds, the controllers'
modes, the execution layer's holds, the active faults and the monitor's contacts; the result, an
:class:`Observation`, is what the video draws (``sim.render``), and every ``1 / rate_hz`` s of simulated time
it is also kept (:meth:`Recorder.record`) for ``sim.figure`` and ``sim.trace``.

Definitions (documented in the README):

* **clearance to obstacles** ``gap_obstacle`` [m]: the footprint gap, centre distance to the nearest obstacle
  or wall minus the radius (as ``sim.monitor`` measures it); **to robots** ``gap_robot``: centre distance to the
  nearest other robot minus two radii (inf for a lone robot).
* **near miss**: a robot whose gap to an obstacle, a wall or another robot is below D_s / 2
  (``planner.safety_distance`` of the world, whatever the algorithm), i.e. its centre is closer than
  radius + D_s / 2 to an obstacle (radius + radius + D_s / 2 to another robot's centre), without touching
  (gap > 0; touching is a contact). A near-miss *event* is a robot entering that state at an observation.
* **hold kind** of a robot: ``fault`` while one of its injected faults is active, else ``execution`` while
  the execution layer holds its schedule clock (or its controller stands at the hold point), else ``wait``
  while its controller waits at a stop point of its plan (a planned wait or the start before departure),
  else empty.
* **schedule deviation** ``deviation`` [m]: actual progress along its path (the controller's projection of the
  measured position) minus the plan's progress at the simulated time; negative: behind the plan.
* **late**: a robot that has not arrived (controller not done) after its planned arrival + the arrival
  tolerance (+ the faults' allowance when faults are injected). Once late, a robot stays counted.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely

#: The hold kinds, in the order the legend shows them ("" means not held).
HOLD_KINDS = ("wait", "execution", "fault")
#: Default record rate [Hz] (the trace's rate).
RECORD_HZ = 10.0


@dataclass(frozen=True)
class Observation:
    """Every robot at one moment, plus the run's verdict so far: what one video frame shows."""

    time_s: float
    pose: np.ndarray
    """(n, 3) x [m], y [m], yaw [rad]."""
    speed: np.ndarray
    """(n,) planar speed [m/s]."""
    mode: tuple[str, ...]
    """The controller's mode per robot (wait, drive, rotate, held, done)."""
    hold: tuple[str, ...]
    """Hold kind per robot: one of HOLD_KINDS or ""."""
    fault: tuple[str, ...]
    """The active fault kinds per robot, joined by "+" ("" when none)."""
    gap_obstacle: np.ndarray
    """(n,) footprint gap [m] to the nearest obstacle or wall."""
    gap_robot: np.ndarray
    """(n,) footprint gap [m] to the nearest other robot (inf for a lone robot)."""
    deviation: np.ndarray
    """(n,) actual minus planned progress along the path [m]."""
    near_miss: np.ndarray
    """(n,) bool: gap below D_s / 2 and above 0."""
    contacts: tuple[int, int]
    """Contact events so far: (robot-obstacle, robot-robot)."""
    events: tuple
    """The contact events kept so far (sim.monitor.ContactEvent)."""
    late: int
    """Robots late so far."""
    near_misses: int
    """Near-miss events so far."""


@dataclass(frozen=True)
class Recording:
    """The record of a run at rate_hz: arrays of shape (samples, robots)."""

    ids: tuple[str, ...]
    time_s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    mode: np.ndarray
    """(samples, robots) str."""
    hold: np.ndarray
    """(samples, robots) str: hold kinds."""
    gap_obstacle: np.ndarray
    gap_robot: np.ndarray
    deviation: np.ndarray
    radius: float
    safety_distance: float
    """D_s [m] the near-miss threshold is half of."""


class Recorder:
    """Observations of a fleet (see the module docstring for the definitions) and their 10 Hz record."""

    def __init__(self, world, plans: Sequence, *, tolerance_s: float, allowance_s: float = 0.0,
                 rate_hz: float = RECORD_HZ):
        self.ids = tuple(p.id for p in plans)
        self.radius = float(world.robot.radius)
        self.safety_distance = float(world.planner.safety_distance)
        self.bounds = tuple(float(v) for v in world.bounds)
        polygons = world.obstacle_polygons()
        self.obstacles = shapely.union_all(polygons) if polygons else None
        if self.obstacles is not None:
            shapely.prepare(self.obstacles)
        self.deadline = np.array([float(p.arrival_time) + tolerance_s + allowance_s for p in plans])
        self.period = 1.0 / rate_hz
        self._next = 0.0
        self._late = np.zeros(len(plans), dtype=bool)
        self._near = np.zeros(len(plans), dtype=bool)
        self._near_events = 0
        self.samples: list[Observation] = []

    def due(self, t: float, dt: float) -> bool:
        """Whether the record wants the state at simulated time t [s] (physics step dt [s])."""
        return t >= self._next - dt / 2

    def gaps(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Footprint gaps [m] of robots at xy (n, 2) to the obstacles and walls, and to the nearest other robot."""
        xmin, ymin, xmax, ymax = self.bounds
        x, y = xy[:, 0], xy[:, 1]
        gap = np.minimum.reduce([x - xmin, xmax - x, y - ymin, ymax - y]) - self.radius
        if self.obstacles is not None:
            gap = np.minimum(gap, shapely.distance(shapely.points(xy), self.obstacles) - self.radius)
        robot = np.full(len(xy), np.inf)
        if len(xy) > 1:
            d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
            np.fill_diagonal(d, np.inf)
            robot = d.min(axis=1) - 2 * self.radius
        return gap, robot

    def observe(self, t: float, pose: np.ndarray, speed: np.ndarray, *, modes: Sequence[str],
                holding: Sequence[bool], faults: Sequence[str], progress: Sequence[float],
                planned: Sequence[float], counts: Mapping[str, int], events: Sequence) -> Observation:
        """The observation at simulated time t [s]; counts and events are the monitor's so far."""
        pose = np.asarray(pose, dtype=float).reshape(-1, 3)
        gap_obstacle, gap_robot = self.gaps(pose[:, :2])
        hold = tuple("fault" if f else "execution" if (h or m == "held") else "wait" if m == "wait" else ""
                     for m, h, f in zip(modes, holding, faults))
        done = np.array([m == "done" for m in modes], dtype=bool)
        self._late |= (t > self.deadline) & ~done
        half = self.safety_distance / 2
        near = (np.minimum(gap_obstacle, gap_robot) < half) & (np.minimum(gap_obstacle, gap_robot) > 0)
        self._near_events += int(np.count_nonzero(near & ~self._near))
        self._near = near
        return Observation(
            time_s=float(t), pose=pose, speed=np.asarray(speed, dtype=float), mode=tuple(modes), hold=hold,
            fault=tuple(faults), gap_obstacle=gap_obstacle, gap_robot=gap_robot,
            deviation=np.asarray(progress, dtype=float) - np.asarray(planned, dtype=float), near_miss=near,
            contacts=(int(counts.get("robot_obstacle", 0)), int(counts.get("robot_robot", 0))),
            events=tuple(events), late=int(self._late.sum()), near_misses=self._near_events)

    def record(self, observation: Observation) -> None:
        """Keep observation as the next sample of the record."""
        self.samples.append(observation)
        self._next += self.period
        while self._next <= observation.time_s + 1e-9:  # a gap in the calls: never sample one moment twice
            self._next += self.period

    def recording(self) -> Recording:
        """The samples so far as arrays."""
        s = self.samples
        n = len(self.ids)

        def stack(name: str) -> np.ndarray:
            return np.array([getattr(o, name) for o in s], dtype=float).reshape(len(s), n)

        pose = np.array([o.pose for o in s], dtype=float).reshape(len(s), n, 3)
        return Recording(
            ids=self.ids, time_s=np.array([o.time_s for o in s], dtype=float), x=pose[:, :, 0], y=pose[:, :, 1],
            yaw=pose[:, :, 2], speed=stack("speed"), mode=np.array([o.mode for o in s], dtype=object).reshape(-1, n),
            hold=np.array([o.hold for o in s], dtype=object).reshape(-1, n), gap_obstacle=stack("gap_obstacle"),
            gap_robot=stack("gap_robot"), deviation=stack("deviation"), radius=self.radius,
            safety_distance=self.safety_distance)

