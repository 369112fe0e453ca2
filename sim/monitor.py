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
  the obstacles is the distance from its centre to the nearest obstacle or wall minus the radius (shapely,
  vectorised over the fleet), and between two robots the centre distance minus two radii. The exact
  obstacle distance is recomputed only for robots whose lower bound (last exact gap minus the distance
  travelled since) could set a new minimum, so the minimum is exact at every step at a fraction of the cost.
* Contacts are read from PyBullet on every step where some gap is within ``contact_check_margin``; on the
  other steps no contact is geometrically possible (the bodies are farther apart than any tilt can close).
* **Arrivals**: every step's measured positions and speeds also go to :class:`sim.arrivals.Arrivals`,
  which times the visits to every path vertex.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p
import shapely

from sim.arrivals import Arrivals
from sim.config import PhysicsConfig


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
    """Contacts, clearance and distance for a fleet, and its arrival tracking, updated after every physics step."""

    def __init__(self, world, plans, robot_bodies: Sequence[int], scene, config: PhysicsConfig):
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
        self.bounds = world.bounds
        polygons = world.obstacle_polygons()
        self.obstacles = shapely.union_all(polygons) if polygons else None
        if self.obstacles is not None:
            shapely.prepare(self.obstacles)
        n = len(plans)
        self.arrivals = Arrivals(plans, tolerance=config.vertex_tolerance, radius=self.radius)
        self.min_obstacle_gap = np.full(n, np.inf)
        self.min_robot_gap = np.full(n, np.inf)
        self.distance = np.zeros(n)
        self.last: np.ndarray | None = None
        self.counts = {"robot_obstacle": 0, "robot_robot": 0}
        self.events: list[ContactEvent] = []
        self.touching: set[tuple[int, int]] = set()
        self.contact_reads = 0
        """Physics steps on which PyBullet's contact list was read (the others could not have a contact)."""
        # Exact obstacle gap at the last evaluation and distance travelled since: gap - travelled bounds the
        # gap from below, so the exact distance is recomputed only where the bound could set a new minimum.
        self._obstacle_gap = np.full(n, -np.inf)
        self._since = np.zeros(n)

    def step(self, t: float, positions: np.ndarray) -> None:
        """Check the state after the physics step that ended at time t [s]; positions is (n, 2) [m]."""
        step = np.hypot(*(positions - self.last).T) if self.last is not None else np.zeros(len(positions))
        self.distance += step
        self.last = positions.copy()
        nearest = self._clearance(positions, step)
        margin = self.config.contact_check_margin
        if margin < 0 or nearest <= margin:
            self.contact_reads += 1
            self._contacts(t)
        elif self.touching:
            self.touching = set()
        self.arrivals.step(t, positions, step / self.config.dt)

    def _contacts(self, t: float) -> None:
        now: set[tuple[int, int]] = set()
        robots, ground = self.body_to_robot, self.ground
        limit, force = self.config.contact_distance, self.config.contact_force
        for cp in p.getContactPoints(physicsClientId=self.client):
            a, b = cp[1], cp[2]
            if a == ground or b == ground or a == b or cp[8] > limit or cp[9] < force:
                continue
            if a not in robots:
                a, b = b, a
                pos = cp[6]
            else:
                pos = cp[5]
            if a not in robots:
                continue
            pair = (min(a, b), max(a, b))
            if pair in now:
                continue
            now.add(pair)
            if pair in self.touching:
                continue
            kind = "robot_robot" if b in robots else "robot_obstacle"
            ia = self.body_index[a]
            if kind == "robot_obstacle" and self._exempt_obstacle is not None and self._exempt_obstacle[ia]:
                continue
            if kind == "robot_robot" and tuple(sorted((ia, self.body_index[b]))) in self._exempt_pairs:
                continue
            self.counts[kind] += 1
            if len(self.events) < self.config.max_contact_events:
                other = robots[b] if b in robots else self.scene.name(b)
                self.events.append(ContactEvent(float(t), kind, robots[a], other,
                                                tuple(float(v) for v in pos), float(max(-cp[8], 0.0)),
                                                float(cp[9])))
        self.touching = now

    def _clearance(self, positions: np.ndarray, step: np.ndarray) -> float:
        """Update the minimum gaps; returns the smallest current gap bound over the fleet [m]."""
        xmin, ymin, xmax, ymax = self.bounds
        x, y = positions[:, 0], positions[:, 1]
        gap = np.minimum.reduce([x - xmin, xmax - x, y - ymin, ymax - y]) - self.radius
        if self.obstacles is not None:
            self._since += step
            bound = self._obstacle_gap - self._since
            need = np.flatnonzero((bound < self.min_obstacle_gap) | (bound <= self.config.contact_check_margin))
            if len(need):
                exact = shapely.distance(shapely.points(positions[need]), self.obstacles) - self.radius
                self._obstacle_gap[need] = exact
                self._since[need] = 0.0
                bound[need] = exact
            gap = np.minimum(gap, bound)
        np.minimum(self.min_obstacle_gap, gap, out=self.min_obstacle_gap)
        nearest = float(gap.min())
        margin = max(self.config.contact_check_margin, 0.0)
        first = self._exempt_obstacle is None
        if first:
            self._exempt_obstacle = gap <= margin
        elif self._exempt_obstacle.any():
            self._exempt_obstacle &= gap <= margin
        if len(positions) > 1:
            d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
            np.fill_diagonal(d, np.inf)
            robot_gap = d.min(axis=1) - 2 * self.radius
            np.minimum(self.min_robot_gap, robot_gap, out=self.min_robot_gap)
            nearest = min(nearest, float(robot_gap.min()))
            if first:
                close = np.argwhere(np.triu(d - 2 * self.radius <= margin, 1))
                self._exempt_pairs = {(int(i), int(j)) for i, j in close}
            elif self._exempt_pairs:
                self._exempt_pairs = {(i, j) for i, j in self._exempt_pairs if d[i, j] - 2 * self.radius <= margin}
        return nearest
