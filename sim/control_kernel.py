"""The fleet's whole control step in one compiled call: poses, progress, execution gate, pure pursuit, wheel targets.

sim.fleet_control holds every controller and the execution gate in arrays, and each part has its own compiled
step that the tests pin to the readable references (sim.pursuit_kernel, sim.gate_kernel). Called one after the
other from Python, at every control step, they cost a dispatch each and a few small numpy calls between them
(about a third of the control step at 20 robots); :func:`control_step` runs the same functions in the same
order inside one compiled call, so every pose, clock, hold point and command is the same float.
"""

from __future__ import annotations

import math

from numba import njit

from planner.kernel_cache import keep_consistent
from sim.gate_kernel import gate_advance
from sim.pursuit_kernel import poses_of, pursuit_progress, pursuit_update


@njit(cache=True)
def control_step(states, t, dt, control_dt, time, gated, poses, progress, clock, holds, commanded, wheel_radius,
                 speed, target, v, omega, rotating, done, reached_at, points, arc, t_arrive, t_depart, stop,
                 stop_from, place_off, ref_t, ref_s, ref_off, params, left, right, mode,
                 gate_progress, held_s, holding, next_, gate_speed, limits, lost, before, times, arcs, times_off,
                 t0, t1, piece_speed, piece_off, rest_t, rest_off, pend_first, pend_first_time, pend_then_time,
                 pend_off, scalars):
    """One control step of the fleet at simulated time t [s] from PyBullet's states (n, 7) (base position and
    orientation per robot): the poses (n, 3) (sim.pursuit_kernel.poses_of); when gated, every robot's progress
    (pursuit_progress, into progress) and the gate's advance by dt [s] from its time time [s] (gate_advance: clock,
    holds and the gate's state in place), else every clock t and no hold point (open execution); the pursuit
    update for the next control_dt [s] (pursuit_update: v, omega, left, right, mode and the controllers' state in
    place); commanded (n,) each robot's wheel targets as a ground speed [m/s] (the larger wheel's |rad/s| times
    wheel_radius [m]). Returns (the gate's new time [s] (time when not gated), whether some clock lost more than
    the gate's TIME_EPS (scalars[2]) of dt: its delay history needs an entry, whether every robot is done)."""
    poses_of(states, poses)
    n = len(clock)
    lost_some = False
    if gated:
        pursuit_progress(poses, target, points, arc, place_off, progress)
        time = gate_advance(dt, time, progress, gate_progress, clock, held_s, holding, next_, gate_speed, limits,
                            lost, before, holds, times, arcs, times_off, t0, t1, piece_speed, piece_off, rest_t,
                            rest_off, pend_first, pend_first_time, pend_then_time, pend_off, scalars)
        for i in range(n):
            if lost[i] > scalars[2]:
                lost_some = True
    else:
        for i in range(n):
            clock[i] = t
            holds[i] = math.nan
    pursuit_update(poses, clock, holds, control_dt, speed, target, v, omega, rotating, done, reached_at, points, arc,
                   t_arrive, t_depart, stop, stop_from, place_off, ref_t, ref_s, ref_off, params, left, right, mode)
    all_done = True
    for i in range(n):
        a, b = abs(left[i]), abs(right[i])
        commanded[i] = (a if a >= b else b) * wheel_radius  # np.maximum's choice (no NaN here)
        all_done = all_done and done[i]
    return time, lost_some, all_done


keep_consistent(globals())
