"""The execution gate's clock step compiled with numba: every robot's hold point and schedule clock in one call.

sim.execution.ExecutionGate.advance is the readable version and the reference the tests pin; this is the same
step written as loops over the fleet's flat tables, with the very float operations of the reference in the same
order (Python's min and max on a tie, bisect by hand), so every clock, hold point and held time is its bits
(tests/sim/test_fleet_control.py). sim.fleet_control.FleetGate holds the tables:

* robot i's schedule (sim.execution._Schedule): plan times and arc lengths in rows ``times_off[i]:times_off[i+1]``
  of ``times``, ``arcs``; its pieces of positive duration (start, end, planned speed) in rows
  ``piece_off[i]:piece_off[i+1]`` of ``t0``, ``t1``, ``piece_speed``; its rests in rows of ``rest_t``;
* the dependencies robot i waits on, by its plan time, in rows ``pend_off[i]:pend_off[i+1]`` of ``pend_first``,
  ``pend_first_time``, ``pend_then_time``; ``next_``: each robot's first one not yet known done (within its rows);
* ``scalars``: max_acceleration [m/s^2], min_speed [m/s], TIME_EPS [s], PROGRESS_TOLERANCE [m].
"""

from __future__ import annotations

import math

from numba import njit

from planner.kernel_cache import keep_consistent
from sim.pursuit_kernel import progress_at, py_max, py_min


@njit(cache=True)
def _bisect_right(values, lo, hi, x):
    while lo < hi:
        mid = (lo + hi) // 2
        if x < values[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _bisect_left(values, lo, hi, x):
    while lo < hi:
        mid = (lo + hi) // 2
        if values[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _arc(i, t, times, arcs, times_off):
    """_Schedule.arc: planned arc length [m] of robot i at plan time t [s]."""
    return progress_at(times, arcs, times_off[i], times_off[i + 1], t)


@njit(cache=True)
def _stays_at(i, t, times, arcs, times_off, eps):
    """_Schedule.stays_at."""
    return t > times[times_off[i]] + eps and abs(_arc(i, t, times, arcs, times_off)
                                                 - _arc(i, t - 1e-6, times, arcs, times_off)) < 1e-12


@njit(cache=True)
def _time_at(i, s, times, arcs, times_off):
    """_Schedule.time_at: the first plan time [s] robot i's plan has come s [m]."""
    lo, hi = times_off[i], times_off[i + 1]
    k = _bisect_left(arcs, lo, hi, s)
    if k == lo:
        return times[lo]
    if k == hi:
        return times[hi - 1]
    s0, s1 = arcs[k - 1], arcs[k]
    return times[k - 1] + (times[k] - times[k - 1]) * (s - s0) / (s1 - s0)


@njit(cache=True)
def _speed_at(i, t, t0, t1, piece_speed, piece_off, eps):
    """_Schedule.speed: planned speed [m/s] of robot i just after plan time t [s]."""
    lo = piece_off[i]
    k = _bisect_right(t0, lo, piece_off[i + 1], t) - 1
    return piece_speed[k] if k >= lo and t < t1[k] - eps else 0.0


@njit(cache=True)
def _at_rest(i, t, times, arcs, times_off, t0, t1, piece_speed, piece_off, eps):
    """_Schedule.at_rest."""
    return (_speed_at(i, t, t0, t1, piece_speed, piece_off, eps) == 0.0
            or _stays_at(i, t, times, arcs, times_off, eps) or t <= times[times_off[i]] + eps)


@njit(cache=True)
def _rests_between(i, a, b, rest_t, rest_off, eps):
    """_Schedule.rests_between: whether robot i's plan comes to rest at a plan time in [a, b] [s]."""
    hi = rest_off[i + 1]
    k = _bisect_left(rest_t, rest_off[i], hi, a - eps)
    return k < hi and rest_t[k] <= b + eps


@njit(cache=True)
def gate_advance(dt, time, progress_in, progress, clock, held_s, holding, next_, speed, limits, lost, before, holds,
                 times, arcs, times_off, t0, t1, piece_speed, piece_off, rest_t, rest_off, pend_first,
                 pend_first_time, pend_then_time, pend_off, scalars):
    """ExecutionGate.advance by dt [s] from simulated time time [s], given each robot's measured progress
    progress_in (n,) [m]: progress, clock, held_s, holding, next_ and speed (the ideal robot's, inf: on the plan)
    updated in place; holds (n,) the hold points [m] (NaN: none); lost (n,) [s] the part of dt each clock lost,
    before (n,) [s] its delay before this step (for the history, kept in Python). Returns the new time [s]."""
    a = scalars[0]
    min_speed = scalars[1]
    eps = scalars[2]
    tolerance = scalars[3]
    n = len(clock)
    for i in range(n):
        progress[i] = py_max(progress[i], progress_in[i])
    for i in range(n):  # hold_time(i): every robot's before any clock moves
        k = pend_off[i] + next_[i]
        hi = pend_off[i + 1]
        while k < hi:
            r = pend_first[k]
            ft = pend_first_time[k]
            if progress[r] + tolerance < _arc(r, ft, times, arcs, times_off):
                break
            if _stays_at(r, ft, times, arcs, times_off, eps) and not clock[r] + eps >= ft:
                break
            k += 1
        next_[i] = k - pend_off[i]
        limits[i] = pend_then_time[k] if k < hi else math.inf
    now = time + dt
    for i in range(n):
        limit = limits[i]
        old = clock[i]
        held = 0.0
        if limit == math.inf and (math.isinf(a) or speed[i] == math.inf):  # _runs_on
            new = old + dt
        else:
            # _rate(i, old, limit, dt)
            if math.isinf(a) or _at_rest(i, old, times, arcs, times_off, t0, t1, piece_speed, piece_off, eps):
                speed[i] = math.inf
                rate = 1.0
            else:
                planned = _speed_at(i, old, t0, t1, piece_speed, piece_off, eps)
                u = speed[i]
                if not math.isinf(u):
                    u = u + a * dt
                    if u >= planned:
                        u = math.inf
                if not math.isinf(limit) and not _rests_between(i, old, limit, rest_t, rest_off, eps):
                    brake = py_max(math.sqrt(2.0 * a * py_max(_arc(i, limit, times, arcs, times_off)
                                                              - _arc(i, old, times, arcs, times_off), 0.0)), min_speed)
                    if brake < py_min(u, planned):
                        u = brake
                speed[i] = u
                rate = py_min(1.0, u / planned)
            new = py_max(old, py_min(py_min(old + dt, limit),
                                     py_max(old + rate * dt, _time_at(i, progress[i], times, arcs, times_off))))
            if new >= limit and not _at_rest(i, limit, times, arcs, times_off, t0, t1, piece_speed, piece_off, eps):
                speed[i] = 0.0
            if new >= limit:
                held = dt - (new - old) / rate if rate > 0 else dt
        lost[i] = dt - (new - old)
        before[i] = now - dt - old
        held = py_max(held, 0.0)
        held_s[i] += held
        clock[i] = new
        holding[i] = held > eps
        holds[i] = math.nan if math.isinf(limit) else _arc(i, limit, times, arcs, times_off)
    return now


keep_consistent(globals())
