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
  (the last exact gap minus how far the robot has moved from there; where that is not enough, the distance to
  the nearest bounding box of the obstacles' parts, less BOX_SLACK) could set a new minimum, and of those only
  at the steps that could hold the robot's smallest gap of the block (a part that is its own bounding box is
  exactly as far as that box, which bounds the gaps from above: sim.monitor_kernel.min_screen) and at the
  block's last step; the nearest-robot gap likewise (the last gap minus the robot's move and the fleet's
  largest move since).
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
* **Adaptive observation** (``adaptive_observation``): every robot is read at every control step (its
  controller needs the pose); in between, only the robots in :attr:`Monitor.watch`. At each control step a
  robot is left unread until the next one when, even if it moved ``observation_speed_factor`` x the larger of
  its max_speed and its measured speed the whole time (and every other robot by its own bound), no gap of it
  could come within ``contact_check_margin`` or reach its minimum so far, no robot pair involving it could
  reach either robot's minimum, and it could not come within reach of any place of its path (the arrival
  tracker's discs and crossings, with the leave margin). An unread robot's last read position stands in its
  buffer rows: those rows give the same minima, contact reads and arrival events as every step's reads (its
  real and held gaps both stay above the minima, and nothing of the arrival tracker happens far from the
  places), and the contact gate counts its possible move since. What changes is ``distance_travelled_m``, the
  sum of chords between reads instead of every step's move (shorter by the path's wiggle between control
  steps). At every control step an unread robot's move is checked against its bound; a robot found farther
  fails the run (sim.simulation), since the bound's conclusions would not hold.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain

import numpy as np
import pybullet as p
import shapely

from sim.arrivals import LEAVE_MARGIN, REST_SPEED, Arrivals
from sim.clearance import BOX_SLACK, Obstacles, centre_distances
from sim.config import PhysicsConfig
from sim.monitor_kernel import (
    box_block_gaps,
    box_screen,
    evaluate_block,
    lone_toucher,
    min_screen,
    next_reads,
    obstacle_bounds,
    take_and_gate,
)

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
#: Slack [m] of the adaptive observation's bounds over float rounding (and of its move check).
WATCH_SLACK = 1e-9
#: The speed bound [m/s] of a parked robot left unread (half the arrival tracker's rest speed); it qualifies
#: only while both its measured speed and its wheel targets are below half of this, once it has rested on its
#: goal for PARK_SETTLE_S, and once its controller has finished its path (Monitor.finished: a robot held by the
#: execution layer a few centimetres short of its goal rests in the goal's disc and drives on when let go).
PARKED_SPEED = REST_SPEED / 2
#: How long [s] a robot must have rested on its goal before it may be left unread: a robot that has just come to
#: rest still settles (in the 20-robot benchmark fleet up to 0.018 m/s in its first second at rest, below
#: 0.0025 m/s in the second, below 0.0004 m/s after).
PARK_SETTLE_S = 1.0


@dataclass(frozen=True)
class BoundExceeded:
    """An unread robot found farther from its last read than the adaptive observation's speed bound allows."""

    time_s: float
    robot: str
    moved_m: float
    """How far [m] it moved since its last read."""
    bound_m: float
    """How far [m] the bound let it move."""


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
                 block_steps: int = BLOCK_STEPS, max_speed: float | None = None, finished: np.ndarray | None = None):
        """max_speed [m/s]: the adaptive observation's speed floor (default: the world's robot max_speed);
        finished (n,): whether each robot's controller has finished its path, kept up to date by the caller (the
        simulation passes sim.fleet_control.FleetPursuit.done); default every robot, for a feed of positions
        without controllers."""
        self.config = config
        self.client = scene.client
        self.body_to_robot = {body: plan.id for body, plan in zip(robot_bodies, plans)}
        self.body_index = {body: i for i, body in enumerate(robot_bodies)}
        self._bodies = list(robot_bodies)
        # Contacts the world starts with (a start exactly on an obstacle's boundary or next to another robot,
        # which worlds allow) are not counted until those bodies have been apart by contact_check_margin.
        self._exempt_obstacle: np.ndarray | None = None
        self._exempting = True  # some robot may still be exempt from obstacle contacts (the first step: not known)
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
        self.box_screen = True
        """Whether a step the obstacle bound cannot rule out is first tried against the obstacles' bounding boxes
        (sim.monitor_kernel.box_screen) before shapely measures it (off: shapely measures every such step; the same
        minima either way, tests compare both)."""
        self.min_screen = True
        """Whether, of the steps of a block where a robot's exact obstacle gap is still needed, only those that could
        hold its smallest gap of the block are measured (sim.monitor_kernel.min_screen: bounds from the parts that
        are their own bounding boxes; off: every such step; the same minima either way, tests compare both)."""
        # The block buffered since the last evaluation: times [s], positions [m], contacts read after each step.
        self._t = np.zeros(block_steps)
        self._xyz = np.zeros((block_steps, n, 3))
        self._xyz_rows = list(self._xyz)  # its rows (n, 3), and those of _read_ts below: views made once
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
        # Adaptive observation: each robot's latest read position [m] and its time [s], the speed bound [m/s]
        # until its next read, the robots left unread until the next control step and where they were left.
        self.adaptive = bool(config.adaptive_observation)
        self.watch: np.ndarray | None = None
        """The robots to read after the next physics step unless it is a control step (None: all of them)."""
        self.reads = 0
        """Robot poses read (the robot-steps of the run, less the ones the adaptive observation left out)."""
        self.exceeded: list[BoundExceeded] = []
        self._now = np.zeros((n, 3))
        self._previous = np.zeros((n, 2))  # each robot's position at its read before the latest, and its time [s]
        self._previous_t = np.full(n, -np.inf)
        self._everyone = np.arange(n)
        self._read_t = np.zeros(n)
        self._read_ts = np.zeros((block_steps, n))  # each buffered step's read times [s]
        self._read_ts_rows = list(self._read_ts)
        self._hz, self._steps_per_control = config.physics_hz, config.steps_per_control
        self._margin = config.contact_check_margin
        self._last_read_ts = np.zeros(n)
        self._floor_speed = float(world.robot.max_speed if max_speed is None else max_speed)
        self._bound = np.full(n, config.observation_speed_factor * self._floor_speed)
        self._unread = np.zeros(n, dtype=bool)
        self._left_xy = np.zeros((n, 2))
        self._ids = [plan.id for plan in plans]
        self.finished = np.ones(n, dtype=bool) if finished is None else finished
        """Whether each robot's controller has finished its path (the array given, read at every decision): only
        a finished robot is ever taken as parked (a robot held or waiting short of its goal, inside the goal's
        disc, drives on when let go)."""
        self.commanded = np.zeros(n)
        """Each robot's wheel targets as a ground speed [m/s] (the larger wheel's), set by the simulation at each
        control step: what PyBullet is told to drive, not what the controller believes (default 0)."""
        # Every place of each robot's path (the arrival tracker's), flat, and where each robot's begin.
        places = self.arrivals.places
        self._places = np.concatenate([pl.xy for pl in places]).reshape(-1, 2)
        self._offsets = np.cumsum([0] + [len(pl.xy) for pl in places])
        tol = config.vertex_tolerance
        self._reach = max(tol + LEAVE_MARGIN, self.radius)
        # next_reads' arguments but the time, the exact gaps' reference and the exemptions (the arrays are updated
        # in place: the same objects the whole run)
        tracker = self.arrivals
        self._decision_reads = (self._now, self._previous, self._previous_t)
        self._decision_state = (
            self._unread, self._left_xy, self._bound, config.steps_per_control * config.dt,
            config.observation_speed_factor, self._floor_speed, self.commanded, self.finished, tracker._visiting,
            tracker._goal, tracker._rest0, tracker.goal_rest_s)
        self._decision_fixed = (tracker.goal_xy, tracker.goal_place_xy, tol, PARKED_SPEED, self.bounds, self.radius)
        self._decision_minima = (self.obstacles is not None, self.min_obstacle_gap, self.min_robot_gap,
                                 max(config.contact_check_margin, 0.0), self._places, self._offsets, self._reach)

    def step(self, t: float, positions: Sequence[Sequence[float]], read: np.ndarray | None = None) -> None:
        """Take the state after the physics step that ended at time t [s]: positions, one (x, y, z) [m] per robot,
        or per robot of read (indices; the others were not read and keep their last read position).

        Reads PyBullet's contacts now when some body could touch; evaluates when the block is full; at a control
        step with every robot read, decides :attr:`watch`.
        """
        j = self._rows
        self._t[j] = t
        now = self._now
        deciding = read is None and self.adaptive and round(t * self._hz) % self._steps_per_control == 0
        read = self._everyone if read is None else read
        margin = self._margin
        gated = margin >= 0 and self._last is not None
        # one flat fromiter: ~2x faster than from the tuples
        if take_and_gate(np.fromiter(chain.from_iterable(positions), float, 3 * len(read)), read, now,
                         self._previous, self._previous_t, self._read_t, t, self._xyz_rows[j], self._read_ts_rows[j],
                         gated, self._last if gated else self._exact_xy, self._last_gap, self._last_robot_gap,
                         *self._floor, margin, SQRT2_UP, GATE_SLACK, self.pre_test, self._bound):
            self.contact_reads += 1
            alone = -1 if not gated else lone_toucher(now, self._last, self._last_gap, self._last_robot_gap, margin,
                                                      self._bound, self._read_t, t)
            self._read[j] = self._contact_points(-1 if alone < 0 else self._bodies[alone])
        self.reads += len(read)
        self._rows = j + 1
        if self._rows == len(self._t) or self._last is None:  # the first step alone: the gate's reference
            self.flush()
        if deciding:
            self._observe_next(t)

    def _observe_next(self, t: float) -> None:
        """At a control step, every robot just read: check the unread robots' moves against their bounds, then
        decide which robots the steps up to the next control step must read (:attr:`watch`;
        sim.monitor_kernel.next_reads)."""
        exempt = self._no_exemption if self._exempt_obstacle is None else self._exempt_obstacle
        moved, allowed, beyond, watch, _, any_beyond = next_reads(
            *self._decision_reads, t, *self._decision_state, t - PARK_SETTLE_S, *self._decision_fixed,
            self._exact_xy, self._exact_gap, *self._decision_minima, exempt,
            self._last is None or bool(self._exempt_pairs) or bool(self.exceeded), WATCH_SLACK)
        if len(watch) < len(self._now) and not any_beyond:
            self.watch = watch
            return
        self.watch = None
        if any_beyond:
            for i in np.flatnonzero(beyond):
                self.exceeded.append(BoundExceeded(t, self._ids[i], float(moved[i]), float(allowed[i])))
            self._unread[:] = False

    def _contact_points(self, body: int = -1) -> list[tuple]:
        """The contacts PyBullet reports now that involve a robot and are not with the ground, robot first:
        (robot body, other body, position on the robot, signed distance [m], normal force [N]). body: only that
        robot's (the one robot that could touch anything: the same list, in the same order, from a shorter one;
        PyBullet then reports the body first)."""
        robots, ground = self.body_to_robot, self.ground
        limit, force = self.config.contact_distance, self.config.contact_force
        out = []
        points = p.getContactPoints(physicsClientId=self.client) if body < 0 else \
            p.getContactPoints(body, physicsClientId=self.client)
        for cp in points:
            a, b = cp[1], cp[2]
            if a == ground or b == ground or a == b or cp[8] > limit or cp[9] < force:
                continue
            if a in robots:
                out.append((a, b, cp[5], cp[8], cp[9]))
            elif b in robots:
                out.append((b, a, cp[6], cp[8], cp[9]))
        return out

    def flush(self) -> None:
        """Evaluate the buffered steps, in order: distance, clearance, contact events and arrivals (one compiled
        call, sim.monitor_kernel.evaluate_block). At the first step, and while robots that started too close to
        each other are exempt, every step's robot gaps are exact (the reference gap -inf: no bound skips one)
        and every pair's distance is read for the exemptions."""
        k = self._rows
        if not k:
            return
        xy = self._xyz[:k, :, :2]
        pairs = self._last is None or bool(self._exempt_pairs)
        if self._last is None:
            self._last = xy[0].copy()  # the first step: nothing moved before it
        reference = np.full(len(self._last_robot_gap), -np.inf) if pairs else self._last_robot_gap
        obstacle = self._obstacle_gaps(xy) if self.obstacles is not None else None
        gap, robot_gap, speeds, *self._floor = evaluate_block(
            xy, self._last, self.distance, self.bounds, self.radius, obstacle, self.min_obstacle_gap,
            reference, self.min_robot_gap, ROBOT_GAP_SLACK, self._read_ts[:k], self._last_read_ts,
            float(self.config.physics_hz), self.config.dt, self._last_gap)
        if pairs:
            self._last_robot_gap = robot_gap[-1].copy()
        self._contact_events(gap, centre_distances(xy) if pairs else None)
        self.arrivals.steps(self._t[:k], xy, speeds)
        self._rows = 0
        self._read = {}

    def _obstacle_gaps(self, xy: np.ndarray) -> np.ndarray:
        """(k, n) gaps [m] to the obstacles over a block: exact (shapely) for every step where the lower bound
        could set a robot's new minimum or end an exemption, and at the block's last step; the bound elsewhere.
        Obstacles that are all their own bounding boxes: exact at every step (box arithmetic costs less than the
        bounds and screens that would spare it)."""
        if self.obstacles.all_boxes:
            gaps = box_block_gaps(xy, self.obstacles.boxes, self.radius)
            self._exact_xy, self._exact_gap = xy[-1].copy(), gaps[-1].copy()
            return gaps
        bound, need = obstacle_bounds(xy, self._exact_xy, self._exact_gap, self.min_obstacle_gap,
                                      self._no_exemption if self._exempt_obstacle is None else self._exempt_obstacle,
                                      self._exempt_obstacle is None)
        if self._exempt_obstacle is not None and self.box_screen:
            box_screen(xy, bound, need, self.obstacles.boxes, self.radius, self.min_obstacle_gap,
                       self._exempt_obstacle, BOX_SLACK)
        if self._exempt_obstacle is not None and self.min_screen:
            min_screen(xy, bound, need, self.obstacles.boxes, self.obstacles.box_parts, self.radius,
                       self._exempt_obstacle, BOX_SLACK)
        bound[need] = self.obstacles.gaps(xy[need], self.radius)
        self._exact_xy, self._exact_gap = xy[-1].copy(), bound[-1].copy()
        return bound

    def _contact_events(self, gap: np.ndarray, distances: np.ndarray | None) -> None:
        """Step by step through the block: end the exemptions the gaps end, then count the contacts read."""
        # Whether some robot is still exempt from obstacle contacts: exemptions only ever end, so once none is
        # left none comes back (asked of the array only while some are).
        exempt = self._exempting
        if not exempt and not self._read and not self.touching and not self._exempt_pairs:
            return  # the usual block: no contact read, none going on, no exemption to end
        margin = max(self.config.contact_check_margin, 0.0)
        last_read = max(self._read, default=-1)
        for j in range(len(gap)):
            if self._exempt_obstacle is None:  # the first step: the contacts the world starts with
                self._exempt_obstacle = gap[j] <= margin
                exempt = bool(self._exempt_obstacle.any())
                if distances is not None:
                    close = np.argwhere(np.triu(distances[j] - 2 * self.radius <= margin, 1))
                    self._exempt_pairs = {(int(a), int(b)) for a, b in close}
            else:
                if exempt:
                    self._exempt_obstacle &= gap[j] <= margin
                    exempt = bool(self._exempt_obstacle.any())
                if self._exempt_pairs:
                    d = distances[j]
                    self._exempt_pairs = {(a, b) for a, b in self._exempt_pairs if d[a, b] - 2 * self.radius <= margin}
            if j in self._read:
                self._contacts(float(self._t[j]), self._read[j])
            elif self.touching:
                self.touching = set()
            self._exempting = exempt
            if j >= last_read and not self.touching and not self._exempt_pairs and not exempt:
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
