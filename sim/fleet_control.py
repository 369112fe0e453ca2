"""The fleet's control step in arrays: every robot's pure pursuit and the execution gate, one compiled call each.

The simulation updates every controller at the control rate. :class:`sim.pure_pursuit.PurePursuit` and
:class:`sim.execution.ExecutionGate` are the readable versions and the references the tests pin (one Python
object per robot doing scalar maths, or one loop over robots); here the same state is held in arrays over the
fleet and stepped by sim.pursuit_kernel and sim.gate_kernel, with the very float operations of the references,
so every command, clock and hold point is theirs to the bit (tests/sim/test_fleet_control.py):

* :class:`FleetPursuit` is built from one PurePursuit per robot (their tables, flattened) and answers, for all
  robots at once, what PurePursuit.update, progress and reference answer for each;
* :class:`FleetGate` is an ExecutionGate whose :meth:`FleetGate.advance` runs compiled; the rest (the delays,
  the clock readings, the deviations after the run) is ExecutionGate's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from planner.plan import RobotPlan
from sim.control_kernel import control_step
from sim.execution import PROGRESS_TOLERANCE, DependencyGraph, ExecutionGate
from sim.execution import TIME_EPS as GATE_TIME_EPS
from sim.gate_kernel import gate_advance
from sim.kinematics import progress_at
from sim.pure_pursuit import ALIGN_ANGLE, HOLD_GAIN, STOP_PRECISION, TIME_EPS, PurePursuit
from sim.pursuit_kernel import (
    N_PARAMS,
    P_ALIGN_ANGLE,
    P_GOAL_TOLERANCE,
    P_HEADING_GAIN,
    P_HOLD_GAIN,
    P_HORIZON,
    P_LOOKAHEAD,
    P_MAX_ACC,
    P_MAX_ANG_ACC,
    P_MAX_OMEGA,
    P_MAX_WHEEL,
    P_MIN_SPEED,
    P_MIN_TURNING_RADIUS,
    P_ROTATE_ANGLE,
    P_STOP_PRECISION,
    P_TIME_EPS,
    P_TRACK,
    P_WHEEL_RADIUS,
    pursuit_progress,
    pursuit_update,
)

#: The mode names of the kernel's codes (sim.pursuit_kernel: WAIT, DRIVE, ROTATE, HELD, DONE), as Command.mode.
MODES = ("wait", "drive", "rotate", "held", "done")


def _offsets(lengths: Sequence[int]) -> np.ndarray:
    """Row offsets of consecutive slices of the given lengths (n + 1 of them)."""
    return np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int64)


class FleetPursuit:
    """Every robot's PurePursuit state in arrays over the fleet, updated by one compiled call per control step.

    Built from one PurePursuit per robot in their current state (one set of limits and one config for all);
    :attr:`speed` is each robot's speed limit [m/s] (the loop scales it during a 'slow' fault), :attr:`v` and
    :attr:`omega` each one's last command [m/s], [rad/s] (the loop zeroes them during a stall, as it does a
    PurePursuit's)."""

    def __init__(self, controllers: Sequence[PurePursuit]):
        if not controllers:
            raise ValueError("a fleet needs at least one controller")
        first = controllers[0]
        if any(c.limits != first.limits or c.config != first.config for c in controllers):
            raise ValueError("every controller of a fleet must have the same limits and config")
        cfg = first.config
        n = len(controllers)
        self.place_off = _offsets([len(c.points) for c in controllers])
        self.ref_off = _offsets([len(c._ref_t) for c in controllers])
        self.points = np.array([p for c in controllers for p in c.points], dtype=float).reshape(-1, 2)
        self.arc = np.array([a for c in controllers for a in c.arc], dtype=float)
        self.t_arrive = np.array([a for c in controllers for a in c.t_arrive], dtype=float)
        self.t_depart = np.array([a for c in controllers for a in c.t_depart], dtype=float)
        self.stop = np.array([s for c in controllers for s in c.stop], dtype=bool)
        self.stop_from = np.array([s for c in controllers for s in c._stop_from], dtype=np.int64)
        self.ref_t = np.array([a for c in controllers for a in c._ref_t], dtype=float)
        self.ref_s = np.array([a for c in controllers for a in c._ref_s], dtype=float)
        self._ref_lists = [(c._ref_t, c._ref_s) for c in controllers]
        self.target = np.array([c.target for c in controllers], dtype=np.int64)
        self.v = np.array([c.v for c in controllers], dtype=float)
        self.omega = np.array([c.omega for c in controllers], dtype=float)
        self.rotating = np.array([c.rotating for c in controllers], dtype=bool)
        self.done = np.array([c.done for c in controllers], dtype=bool)
        self.reached_at = np.array([math.nan if r is None else r for c in controllers for r in c.reached_at],
                                   dtype=float)
        self.speed = np.array([c.speed for c in controllers], dtype=float)
        params = np.zeros(N_PARAMS)
        params[P_LOOKAHEAD] = cfg.lookahead_distance
        params[P_HORIZON] = cfg.schedule_horizon
        params[P_MIN_SPEED] = cfg.min_speed
        params[P_MIN_TURNING_RADIUS] = cfg.min_turning_radius
        params[P_ROTATE_ANGLE] = cfg.rotate_in_place_angle
        params[P_HEADING_GAIN] = cfg.heading_gain
        params[P_GOAL_TOLERANCE] = cfg.goal_tolerance
        params[P_MAX_OMEGA] = first.max_omega
        params[P_MAX_ACC] = first._max_acc
        params[P_MAX_ANG_ACC] = first._max_ang_acc
        params[P_WHEEL_RADIUS] = first._wheel_radius
        params[P_TRACK] = first._track
        params[P_MAX_WHEEL] = first._max_wheel
        params[P_STOP_PRECISION] = STOP_PRECISION
        params[P_ALIGN_ANGLE] = ALIGN_ANGLE
        params[P_HOLD_GAIN] = HOLD_GAIN
        params[P_TIME_EPS] = TIME_EPS
        self.params = params
        self.left = np.zeros(n)
        """The last update's left wheel speeds [rad/s]."""
        self.right = np.zeros(n)
        """The last update's right wheel speeds [rad/s]."""
        self.mode = np.zeros(n, dtype=np.int8)
        """The last update's mode codes (MODES names them)."""
        self._progress = np.zeros(n)

    @classmethod
    def from_plans(cls, plans: Sequence[RobotPlan], *, limits, config=None) -> FleetPursuit:
        """A fresh fleet: one PurePursuit per robot plan, flattened."""
        return cls([PurePursuit(p.path, p.times, limits=limits, config=config) for p in plans])

    def __len__(self) -> int:
        return len(self.target)

    @property
    def all_done(self) -> bool:
        """Whether every robot has reached its goal (its controller's done)."""
        return bool(self.done.all())

    def progress(self, xy: np.ndarray) -> np.ndarray:
        """PurePursuit.progress of every robot at positions xy (n, >= 2) [m]: arc lengths [m] (a new array)."""
        out = np.empty(len(self))
        pursuit_progress(np.asarray(xy, dtype=float), self.target, self.points, self.arc, self.place_off, out)
        return out

    def reference(self, t: float) -> list[float]:
        """PurePursuit.reference of every robot: planned progress [m] at time t [s]."""
        return [progress_at(times, arcs, t) for times, arcs in self._ref_lists]

    def update(self, poses: np.ndarray, clock: np.ndarray, dt: float, holds: np.ndarray) -> None:
        """PurePursuit.update of every robot: poses (n, 3) (x [m], y [m], yaw [rad]) at schedule times clock (n,)
        [s] with hold points holds (n,) [m] (NaN: none), for the next dt [s]. The commands land in :attr:`v`,
        :attr:`omega`, :attr:`left`, :attr:`right` and :attr:`mode`."""
        pursuit_update(poses, clock, holds, float(dt), self.speed, self.target, self.v, self.omega, self.rotating,
                       self.done, self.reached_at, self.points, self.arc, self.t_arrive, self.t_depart, self.stop,
                       self.stop_from, self.place_off, self.ref_t, self.ref_s, self.ref_off, self.params,
                       self.left, self.right, self.mode)

    def modes(self) -> list[str]:
        """The last update's mode names."""
        return [MODES[m] for m in self.mode.tolist()]

    def state(self, i: int) -> tuple:
        """Robot i's controller state as PurePursuit holds it: (target, done, rotating, v, omega, speed,
        reached_at with None for a place not reached)."""
        o, e = int(self.place_off[i]), int(self.place_off[i + 1])
        reached = tuple(None if math.isnan(r) else r for r in self.reached_at[o:e].tolist())
        return (int(self.target[i]), bool(self.done[i]), bool(self.rotating[i]), float(self.v[i]),
                float(self.omega[i]), float(self.speed[i]), reached)


class FleetGate(ExecutionGate):
    """An ExecutionGate whose advance runs compiled over the fleet (sim.gate_kernel), with its state in arrays:
    the same clocks, hold points, held times and delay history as ExecutionGate.advance, to the bit."""

    def __init__(self, plans: Sequence[RobotPlan], graph: DependencyGraph | None, *,
                 max_acceleration: float = math.inf, min_speed: float = 0.0):
        super().__init__(plans, graph, max_acceleration=max_acceleration, min_speed=min_speed)
        sched = self.schedules
        self._times_off = _offsets([len(s.times) for s in sched])
        self._times = np.array([t for s in sched for t in s.times], dtype=float)
        self._arcs = np.array([a for s in sched for a in s.arcs], dtype=float)
        self._piece_off = _offsets([len(s._t0) for s in sched])
        self._t0 = np.array([t for s in sched for t in s._t0], dtype=float)
        self._t1 = np.array([t for s in sched for t in s._t1], dtype=float)
        self._piece_speed = np.array([v for s in sched for v in s._speed], dtype=float)
        self._rest_off = _offsets([len(s._rests) for s in sched])
        self._rest_t = np.array([t for s in sched for t in s._rests], dtype=float)
        self._pend_off = _offsets([len(p) for p in self._pending])
        self._pend_first = np.array([e.first for p in self._pending for e in p], dtype=np.int64)
        self._pend_first_time = np.array([e.first_time for p in self._pending for e in p], dtype=float)
        self._pend_then_time = np.array([e.then_time for p in self._pending for e in p], dtype=float)
        n = len(plans)
        self.clock = np.array(self.clock, dtype=float)
        self.held_s = np.array(self.held_s, dtype=float)
        self.progress = np.array(self.progress, dtype=float)
        self.holding = np.array(self.holding, dtype=bool)
        self._next = np.array(self._next, dtype=np.int64)
        self._speed = np.array(self._speed, dtype=float)
        self._limits = np.zeros(n)
        self._lost = np.zeros(n)
        self._before = np.zeros(n)
        self.holds = np.full(n, math.nan)
        """The last advance's hold points [m] (NaN: free to go)."""
        self._scalars = np.array([self.max_acceleration, self.min_speed, GATE_TIME_EPS, PROGRESS_TOLERANCE])

    def advance(self, dt: float, progress: Sequence[float]) -> list[float | None]:
        """ExecutionGate.advance, compiled; also leaves the hold points in :attr:`holds` (NaN: none)."""
        self.advance_fleet(dt, np.asarray(progress, dtype=float))
        return [None if math.isnan(h) else h for h in self.holds.tolist()]

    def advance_fleet(self, dt: float, progress: np.ndarray) -> np.ndarray:
        """ExecutionGate.advance given every robot's progress (n,) [m]; returns :attr:`holds` (NaN: none)."""
        start = self.time
        self.time = gate_advance(
            float(dt), start, progress, self.progress, self.clock, self.held_s, self.holding, self._next,
            self._speed, self._limits, self._lost, self._before, self.holds, self._times, self._arcs,
            self._times_off, self._t0, self._t1, self._piece_speed, self._piece_off, self._rest_t, self._rest_off,
            self._pend_first, self._pend_first_time, self._pend_then_time, self._pend_off, self._scalars)
        self.keep_history(dt)
        return self.holds

    def keep_history(self, dt: float) -> None:
        """After an advance by dt [s]: the delay history ExecutionGate.advance keeps, for each clock that lost
        more than TIME_EPS (from the same floats)."""
        lost = np.flatnonzero(self._lost > GATE_TIME_EPS)
        for i in lost.tolist():  # the delay grew
            history, before = self._history[i], float(self._before[i])
            if history[-1][0] < self.time - dt - GATE_TIME_EPS:
                history.append((self.time - dt, before))
            history.append((self.time, before + float(self._lost[i])))


class FleetStep:
    """The fleet's whole control step as one compiled call (sim.control_kernel.control_step) over a FleetPursuit
    and a FleetGate: the poses from PyBullet's states, the gate's advance (gated; else open execution: every clock
    the simulated time), the pursuit update and the wheel targets' ground speeds, the same floats as
    FleetGate.advance_fleet followed by FleetPursuit.update."""

    def __init__(self, fleet: FleetPursuit, gate: FleetGate, *, gated: bool, wheel_radius: float,
                 commanded: np.ndarray):
        """commanded (n,): where each step leaves the wheel targets as a ground speed [m/s] (the larger wheel's
        speed times wheel_radius [m])."""
        self.fleet, self.gate, self.gated = fleet, gate, gated
        n = len(fleet)
        self.poses = np.zeros((n, 3))
        """The last step's poses (x [m], y [m], yaw [rad])."""
        holds = gate.holds if gated else np.full(n, math.nan)
        self._args = (
            self.poses, fleet._progress, gate.clock, holds, commanded, float(wheel_radius),
            fleet.speed, fleet.target, fleet.v, fleet.omega, fleet.rotating, fleet.done, fleet.reached_at,
            fleet.points, fleet.arc, fleet.t_arrive, fleet.t_depart, fleet.stop, fleet.stop_from, fleet.place_off,
            fleet.ref_t, fleet.ref_s, fleet.ref_off, fleet.params, fleet.left, fleet.right, fleet.mode,
            gate.progress, gate.held_s, gate.holding, gate._next, gate._speed, gate._limits, gate._lost,
            gate._before, gate._times, gate._arcs, gate._times_off, gate._t0, gate._t1, gate._piece_speed,
            gate._piece_off, gate._rest_t, gate._rest_off, gate._pend_first, gate._pend_first_time,
            gate._pend_then_time, gate._pend_off, gate._scalars)
        self.holds = holds
        """The hold points the pursuit update gets [m] (NaN: none)."""

    def __call__(self, states: np.ndarray, t: float, dt: float, control_dt: float) -> bool:
        """Step at simulated time t [s] from states (n, 7) (PyBullet's base position and orientation per robot):
        the gate advanced by dt [s] (gated), the pursuit for the next control_dt [s]. Returns whether every robot
        is done (FleetPursuit.all_done)."""
        gate = self.gate
        time, lost, done = control_step(states, float(t), float(dt), float(control_dt), gate.time, self.gated,
                                        *self._args)
        if self.gated:
            gate.time = time
            if lost:
                gate.keep_history(dt)
        return done
