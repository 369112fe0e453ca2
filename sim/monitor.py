"""Run checks, every physics step: contacts and clearance (and the arrival tracking fed from here).

The monitor measures independently of the controller (it never asks the controller where it thinks it is).

* **Contacts**: every contact point PyBullet reports with a signed distance <= ``contact_distance`` and a
  normal force >= ``contact_force`` between a
  robot and an obstacle, a wall or another robot (the ground, touched only by wheels and casters, is
  excluded). A contact *event* is a pair of bodies starting to touch; events are counted and the first
  ``max_contact_events`` kept in full. Bodies that touch in the world's initial state (a start exactly on an
  obstacle's boundary, which worlds allow) are exempt until they have once been ``contact_check_margin``
  apart; from then on any touch counts.
* **Clearance**: the robot chassis is a cylinder of the footprint radius, so the gap between a robot and
  the obstacles is the distance from its centre to the nearest obstacle or wall minus the radius, and
  between two robots the centre distance minus two radii (``sim.clearance``). The minimum is exact over
  every physics step: the exact obstacle distance (shapely) is computed for the steps where a lower bound
  (the last exact gap minus how far the robot has moved from there) could set a new minimum, and the
  nearest-robot gap likewise (the last gap minus the robot's move and the fleet's largest move since).
* Contacts are read from PyBullet on every step where some gap could be within ``contact_check_margin``;
  on the other steps no contact is geometrically possible (the bodies are farther apart than any tilt can
  close). The gate is a lower bound on every gap after every step: the gaps at the last evaluated step
  minus how far each robot has moved since (gaps are 1-Lipschitz in the positions), tried first fleet-wide
  (the smallest gaps minus the largest possible move: a few numpy calls settle most steps).
* **Blocks**: the positions after each step are buffered, and the clearance, the contacts read and the
  arrivals are evaluated ``block_steps`` steps at a time (one pass instead of one per step, the bounds and
  the gate as compiled loops in sim.monitor_kernel; :meth:`Monitor.flush` evaluates what is buffered on
  demand). Every step is still evaluated, in order.
* **Arrivals**: every step's measured positions and speeds also go to :class:`sim.arrivals.Arrivals`,
  which times the visits to every path vertex.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain

import numpy as np
import pybullet as p
import shapely

from sim.arrivals import Arrivals
from sim.clearance import Obstacles, centre_distances, robot_gaps
from sim.config import PhysicsConfig
from sim.monitor_kernel import block_gaps, could_touch, nearest_robot_gaps, obstacle_bounds, step_lengths

#: Physics steps the monitor buffers and evaluates together (the contact gate still runs after every step).
BLOCK_STEPS = 16
#: Slightly above sqrt(2): a move of at most a [m] along each axis is at most SQRT2_UP * a [m] long.
SQRT2_UP = 1.4142135623731
#: Slack [m] of the gate's fleet-wide pre-test over float rounding (it may only ever skip what the per-robot
#: bound skips).
GATE_SLACK = 1e-9
#: Slack [m] of the robot-gap bound over float rounding: a step whose bound comes this close to a robot's
#: minimum gets its exact gap.
ROBOT_GAP_SLACK = 1e-9


@dataclass(frozen=True)
class ContactEvent:
    """Two bodies starting to touch."""

    time_s: float
    kind: str
    """"robot_obstacle" or "robot_robot"."""
    a: str
    """Robot id."""
    b: str
    """Other robot id, obstacle id, or wall name."""
    position: tuple[float, float, float]
    """Contact point on a [m]."""
    depth_m: float
    """Penetration depth [m] (0 when just touching)."""
    force_n: float
    """Normal force [N] at the contact point."""

    def to_dict(self) -> dict:
        return {"time_s": round(self.time_s, 4), "kind": self.kind, "a": self.a, "b": self.b,
                "position": [round(v, 4) for v in self.position], "depth_m": round(self.depth_m, 5),
                "force_n": round(self.force_n, 2)}


class Monitor:
    """Contacts, clearance and distance for a fleet, and its arrival tracking, fed after every physics step."""

    def __init__(self, world, plans, robot_bodies: Sequence[int], scene, config: PhysicsConfig, *,
                 block_steps: int = BLOCK_STEPS):
        self.config = config
        self.client = scene.client
        self.body_to_robot = {body: plan.id for body, plan in zip(robot_bodies, plans)}
        self.body_index = {body: i for i, body in enumerate(robot_bodies)}
        # Contacts the world starts with (a start exactly on an obstacle's boundary or next to another robot,
        # which worlds allow) are not counted until those bodies have been apart by contact_check_margin.
        self._exempt_obstacle: np.ndarray | None = None
        self._exempt_pairs: set[tuple[int, int]] = set()
        self.scene = scene
        self.ground = scene.ground
        self.radius = world.robot.radius
        self.bounds = tuple(float(v) for v in world.bounds)  # one compiled signature (sim.monitor_kernel)
        polygons = world.obstacle_polygons()
        self.obstacles = Obstacles(shapely.union_all(polygons)) if polygons else None
        n = len(plans)
        self.arrivals = Arrivals(plans, tolerance=config.vertex_tolerance, radius=self.radius)
        self.min_obstacle_gap = np.full(n, np.inf)
        self.min_robot_gap = np.full(n, np.inf)
        self.distance = np.zeros(n)
        self.counts = {"robot_obstacle": 0, "robot_robot": 0}
        self.events: list[ContactEvent] = []
        self.touching: set[tuple[int, int]] = set()
        self.contact_reads = 0
        """Physics steps on which PyBullet's contact list was read (the others could not have a contact)."""
        self.pre_test = True
        """Whether the contact gate tries its fleet-wide pre-test before the per-robot bound (off: the bound alone
        decides, on the very same steps; tests compare both)."""
        # The block buffered since the last evaluation: times [s], positions [m], contacts read after each step.
        self._t = np.zeros(block_steps)
        self._xyz = np.zeros((block_steps, n, 3))
        self._flat = self._xyz.reshape(block_steps, 3 * n)  # the same buffer, one row per step
        self._rows = 0
        self._read: dict[int, list[tuple]] = {}
        # The last evaluated step: positions [m] and gaps [m] there (to obstacles and walls, to the nearest robot).
        self._last: np.ndarray | None = None
        self._last_gap = np.full(n, -np.inf)
        self._last_robot_gap = np.full(n, -np.inf)
        self._floor = (-np.inf, -np.inf)  # the fleet's smallest of each
        # Where each robot's obstacle gap was last computed exactly, and that gap [m].
        self._exact_xy = np.zeros((n, 2))
        self._exact_gap = np.full(n, -np.inf)
        self._no_exemption = np.zeros(n, dtype=bool)

    def step(self, t: float, positions: Sequence[Sequence[float]]) -> None:
        """Take the state after the physics step that ended at time t [s]: positions, one (x, y, z) [m] per robot.

        Reads PyBullet's contacts now when some body could touch; evaluates when the block is full.
        """
        j = self._rows
        self._t[j] = t
        flat = self._flat[j]
        flat[:] = np.fromiter(chain.from_iterable(positions), float, len(flat))  # ~2x faster than from tuples
        self._rows = j + 1
        margin = self.config.contact_check_margin
        if margin < 0 or self._last is None or could_touch(self._xyz[j], self._last, self._last_gap,
                                                           self._last_robot_gap, *self._floor, margin, SQRT2_UP,
                                                           GATE_SLACK, self.pre_test):
            self.contact_reads += 1
            self._read[j] = self._contact_points()
        if self._rows == len(self._t) or self._last is None:  # the first step alone: the gate's reference
            self.flush()

    def _contact_points(self) -> list[tuple]:
        """The contacts PyBullet reports now that involve a robot and are not with the ground, robot first:
        (robot body, other body, position on the robot, signed distance [m], normal force [N])."""
        robots, ground = self.body_to_robot, self.ground
        limit, force = self.config.contact_distance, self.config.contact_force
        out = []
        for cp in p.getContactPoints(physicsClientId=self.client):
            a, b = cp[1], cp[2]
            if a == ground or b == ground or a == b or cp[8] > limit or cp[9] < force:
                continue
            if a in robots:
                out.append((a, b, cp[5], cp[8], cp[9]))
            elif b in robots:
                out.append((b, a, cp[6], cp[8], cp[9]))
        return out

    def flush(self) -> None:
        """Evaluate the buffered steps, in order: distance, clearance, contact events and arrivals."""
        k = self._rows
        if not k:
            return
        xy = self._xyz[:k, :, :2]
        n = xy.shape[1]
        steps = step_lengths(xy, xy[0] if self._last is None else self._last)  # (k, n) [m]
        self.distance += steps.sum(axis=0)
        obstacle = self._obstacle_gaps(xy) if self.obstacles is not None else None
        gap = block_gaps(xy, self.bounds, self.radius, obstacle, self.min_obstacle_gap)
        distances = None
        if n > 1 and (self._last is None or self._exempt_pairs):  # every pair's distance is read
            distances = centre_distances(xy)
            robot_gap = robot_gaps(distances, self.radius)
            np.minimum(self.min_robot_gap, robot_gap.min(axis=0), out=self.min_robot_gap)
        elif n > 1:
            robot_gap = nearest_robot_gaps(xy, self._last, self._last_robot_gap, self.min_robot_gap, self.radius,
                                           ROBOT_GAP_SLACK)
        else:
            robot_gap = np.full(gap.shape, np.inf)
        self._contact_events(gap, distances)
        self.arrivals.steps(self._t[:k], xy, steps / self.config.dt)
        self._last = xy[-1].copy()
        self._last_gap, self._last_robot_gap = gap[-1].copy(), robot_gap[-1].copy()
        self._floor = (float(self._last_gap.min()), float(self._last_robot_gap.min()))
        self._rows = 0
        self._read = {}

    def _obstacle_gaps(self, xy: np.ndarray) -> np.ndarray:
        """(k, n) gaps [m] to the obstacles over a block: exact (shapely) for every step where the lower bound
        could set a robot's new minimum or end an exemption, and at the block's last step; the bound elsewhere."""
        bound, need = obstacle_bounds(xy, self._exact_xy, self._exact_gap, self.min_obstacle_gap,
                                      self._no_exemption if self._exempt_obstacle is None else self._exempt_obstacle,
                                      self._exempt_obstacle is None)
        bound[need] = self.obstacles.gaps(xy[need], self.radius)
        self._exact_xy, self._exact_gap = xy[-1].copy(), bound[-1].copy()
        return bound

    def _contact_events(self, gap: np.ndarray, distances: np.ndarray | None) -> None:
        """Step by step through the block: end the exemptions the gaps end, then count the contacts read."""
        margin = max(self.config.contact_check_margin, 0.0)
        last_read = max(self._read, default=-1)
        for j in range(len(gap)):
            if self._exempt_obstacle is None:  # the first step: the contacts the world starts with
                self._exempt_obstacle = gap[j] <= margin
                if distances is not None:
                    close = np.argwhere(np.triu(distances[j] - 2 * self.radius <= margin, 1))
                    self._exempt_pairs = {(int(a), int(b)) for a, b in close}
            else:
                if self._exempt_obstacle.any():
                    self._exempt_obstacle &= gap[j] <= margin
                if self._exempt_pairs:
                    d = distances[j]
                    self._exempt_pairs = {(a, b) for a, b in self._exempt_pairs if d[a, b] - 2 * self.radius <= margin}
            if j in self._read:
                self._contacts(float(self._t[j]), self._read[j])
            elif self.touching:
                self.touching = set()
            if j >= last_read and not self.touching and not self._exempt_pairs and not self._exempt_obstacle.any():
                return  # nothing left in this block can change

    def _contacts(self, t: float, contacts: list[tuple]) -> None:
        now: set[tuple[int, int]] = set()
        robots = self.body_to_robot
        for a, b, pos, distance, force in contacts:
            pair = (min(a, b), max(a, b))
            if pair in now:
                continue
            now.add(pair)
            if pair in self.touching:
                continue
            kind = "robot_robot" if b in robots else "robot_obstacle"
            ia = self.body_index[a]
            if kind == "robot_obstacle" and self._exempt_obstacle[ia]:
                continue
            if kind == "robot_robot" and tuple(sorted((ia, self.body_index[b]))) in self._exempt_pairs:
                continue
            self.counts[kind] += 1
            if len(self.events) < self.config.max_contact_events:
                other = robots[b] if b in robots else self.scene.name(b)
                self.events.append(ContactEvent(t, kind, robots[a], other, tuple(float(v) for v in pos),
                                                float(max(-distance, 0.0)), float(force)))
        self.touching = now
