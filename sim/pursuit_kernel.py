"""The fleet's pure-pursuit step compiled with numba: every robot's controller update in one loop over arrays.

sim.pure_pursuit.PurePursuit is the readable controller (one object per robot, plain float maths) and the
reference the tests pin; sim.fleet_control keeps the same state for the whole fleet in arrays and calls
:func:`pursuit_update` once per control step instead of one ``update`` per robot. Every quantity is formed by
the very float operations of PurePursuit.update, in the same order, so the commands are its bits
(tests/sim/test_fleet_control.py):

* ``min`` and ``max`` are Python's (:func:`py_min`, :func:`py_max`: the first argument on a tie, which keeps the
  sign of a zero where Python keeps it);
* ``math.hypot`` is CPython's (:func:`py_hypot`, its ``vector_norm``: the C library's ``hypot``, which numba
  calls, differs from it in the last bit for about 0.6 % of arguments);
* ``bisect`` is done by hand over each robot's slice of the flat tables.

The fleet's tables are flat: robot i's places are rows ``place_off[i]:place_off[i + 1]`` of ``points``, ``arc``,
``t_arrive``, ``t_depart``, ``stop`` and ``stop_from`` (a place index within the robot's own places), its plan
vertices rows ``ref_off[i]:ref_off[i + 1]`` of ``ref_t`` and ``ref_s``; ``target`` is a place index within the
robot's own places, ``reached_at`` holds NaN for a place not reached (PurePursuit's None), ``holds`` NaN for no
hold point. The scalar settings come in ``params``, indexed by the P_* constants below (set by
sim.fleet_control, so that a change of a default never meets a stale compiled constant).
"""

from __future__ import annotations

import math

from numba import njit

from planner.kernel_cache import keep_consistent

#: Indices into the params array of :func:`pursuit_update`.
P_LOOKAHEAD, P_HORIZON, P_MIN_SPEED, P_MIN_TURNING_RADIUS, P_ROTATE_ANGLE, P_HEADING_GAIN = 0, 1, 2, 3, 4, 5
P_GOAL_TOLERANCE, P_MAX_OMEGA, P_MAX_ACC, P_MAX_ANG_ACC, P_WHEEL_RADIUS, P_TRACK, P_MAX_WHEEL = 6, 7, 8, 9, 10, 11, 12
P_STOP_PRECISION, P_ALIGN_ANGLE, P_HOLD_GAIN, P_TIME_EPS = 13, 14, 15, 16
N_PARAMS = 17
#: Mode codes of :func:`pursuit_update` (sim.fleet_control.MODES names them).
WAIT, DRIVE, ROTATE, HELD, DONE = 0, 1, 2, 3, 4

#: 2**27 + 1: Veltkamp's splitting constant for doubles.
_SPLIT = 134217729.0
#: The smallest normal double.
_DBL_MIN = 2.2250738585072014e-308


@njit(cache=True)
def py_min(a, b):
    """Python's min(a, b) of two floats: b only if b < a."""
    return b if b < a else a


@njit(cache=True)
def py_max(a, b):
    """Python's max(a, b) of two floats: b only if b > a."""
    return b if b > a else a


@njit(cache=True)
def _two_product_lo(x, y):
    """The rounding error of x * y (Dekker's product with Veltkamp's split: exact, the value fma(x, y, -x*y)
    gives, for |x|, |y| well inside the double range)."""
    z = x * y
    tx = _SPLIT * x
    xh = tx - (tx - x)
    xl = x - xh
    ty = _SPLIT * y
    yh = ty - (ty - y)
    yl = y - yh
    return xh * yh - z + xh * yl + xl * yh + xl * yl


@njit(cache=True)
def _add_product(csum, frac1, frac2, x, y):
    """One term of vector_norm's compensated sum: csum + x * y, its rounding errors gathered in frac1, frac2."""
    hi = x * y
    lo = _two_product_lo(x, y)
    s = csum + hi
    frac2 += (csum - s) + hi
    frac1 += lo
    return s, frac1, frac2


@njit(cache=True)
def _norm2(a, b, m):
    """CPython's vector_norm for two finite non-negative coordinates a, b with maximum m > 0, m normal."""
    e = math.frexp(m)[1]
    scale = math.ldexp(1.0, -e)
    x, y = a * scale, b * scale
    csum, frac1, frac2 = _add_product(1.0, 0.0, 0.0, x, x)
    csum, frac1, frac2 = _add_product(csum, frac1, frac2, y, y)
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    csum, frac1, frac2 = _add_product(csum, frac1, frac2, -h, h)  # the correction step
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


@njit(cache=True)
def py_hypot(x, y):
    """math.hypot(x, y) as CPython 3.11 computes it (Modules/mathmodule.c, vector_norm), to the bit."""
    a = abs(x)
    b = abs(y)
    if math.isinf(a) or math.isinf(b):
        return math.inf
    if math.isnan(a) or math.isnan(b):
        return math.nan
    m = 0.0
    if a > m:
        m = a
    if b > m:
        m = b
    if m == 0.0:
        return m
    if math.frexp(m)[1] < -1023:  # below 2**-1024: CPython scales by DBL_MIN first (ldexp would overflow)
        return _DBL_MIN * _norm2(a / _DBL_MIN, b / _DBL_MIN, m / _DBL_MIN)
    return _norm2(a, b, m)


@njit(cache=True)
def progress_at(times, arcs, lo, hi, t):
    """sim.kinematics.progress_at over rows lo:hi of times and arcs (bisect_right by hand)."""
    a, b = lo, hi
    while a < b:
        mid = (a + b) // 2
        if t < times[mid]:
            b = mid
        else:
            a = mid + 1
    if a == lo:
        return arcs[lo]
    if a == hi:
        return arcs[hi - 1]
    t0, t1 = times[a - 1], times[a]
    return arcs[a - 1] + (arcs[a] - arcs[a - 1]) * (t - t0) / (t1 - t0)


@njit(cache=True)
def _progress(x, y, o, g, points, arc):
    """PurePursuit.progress: arc length [m] of (x, y) projected on the segment to place g (rows from o)."""
    if g == 0:
        return 0.0
    ax, ay = points[o + g - 1, 0], points[o + g - 1, 1]
    bx, by = points[o + g, 0], points[o + g, 1]
    length = arc[o + g] - arc[o + g - 1]
    u = ((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / length if length > 0 else 0.0
    return arc[o + g - 1] + py_min(py_max(u, 0.0), length)


@njit(cache=True)
def pursuit_progress(xy, target, points, arc, place_off, out):
    """Every robot's PurePursuit.progress at positions xy (n, >= 2) [m], into out (n,) [m]."""
    for i in range(len(target)):
        out[i] = _progress(xy[i, 0], xy[i, 1], place_off[i], target[i], points, arc)


@njit(cache=True)
def poses_of(states, out):
    """Every robot's pose (x [m], y [m], yaw [rad]) into out (n, 3) from states (n, 7): PyBullet's base position
    (x, y, z) and orientation (x, y, z, w) per row, the yaw as sim.kinematics.yaw_of takes it."""
    for i in range(len(out)):
        x, y, z, w = states[i, 3], states[i, 4], states[i, 5], states[i, 6]
        out[i, 0] = states[i, 0]
        out[i, 1] = states[i, 1]
        out[i, 2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit(cache=True)
def _point_at(s, o, m, points, arc):
    """PurePursuit._point_at: the path point at arc length s [m] (a robot's m places from row o)."""
    a, b = 0, m  # bisect_left over arc[o:o + m]
    while a < b:
        mid = (a + b) // 2
        if arc[o + mid] < s:
            a = mid + 1
        else:
            b = mid
    g = py_min(py_max(a, 1), m - 1)
    ax, ay = points[o + g - 1, 0], points[o + g - 1, 1]
    bx, by = points[o + g, 0], points[o + g, 1]
    length = arc[o + g] - arc[o + g - 1]
    f = 0.0 if length <= 0 else py_min(py_max((s - arc[o + g - 1]) / length, 0.0), 1.0)
    return ax + f * (bx - ax), ay + f * (by - ay)


@njit(cache=True)
def _push(x, y, cos, sin, px, py, params):
    """PurePursuit._push: station keeping [m/s] toward (px, py)."""
    along = (px - x) * cos + (py - y) * sin
    limit = params[P_MIN_SPEED]
    return py_max(-limit, py_min(limit, params[P_HOLD_GAIN] * along))


@njit(cache=True)
def _command(i, v_in, omega_in, dt, v, omega, left, right, params):
    """PurePursuit._command for robot i: limits, wheel speeds into left[i], right[i]; v[i], omega[i] updated."""
    dv = params[P_MAX_ACC] * dt
    domega = params[P_MAX_ANG_ACC] * dt
    max_omega = params[P_MAX_OMEGA]
    w = py_max(-max_omega, py_min(max_omega, omega_in))
    s = py_min(py_max(v_in, v[i] - dv), v[i] + dv)
    w = py_min(py_max(w, omega[i] - domega), omega[i] + domega)
    radius, track = params[P_WHEEL_RADIUS], params[P_TRACK]
    half = track / 2.0
    lw, rw = (s - w * half) / radius, (s + w * half) / radius
    peak = py_max(abs(lw), abs(rw))
    max_wheel = params[P_MAX_WHEEL]
    if peak > max_wheel:
        scale = max_wheel / peak
        lw, rw = lw * scale, rw * scale
    v[i] = radius * (lw + rw) / 2.0
    omega[i] = radius * (rw - lw) / track
    left[i] = lw
    right[i] = rw


@njit(cache=True)
def _advance(i, x, y, t, o, m, target, done, reached_at, points, stop, t_depart, params):
    """PurePursuit._advance for robot i (m places from row o)."""
    tol = params[P_GOAL_TOLERANCE]
    precision = params[P_STOP_PRECISION]
    while target[i] < m:
        g = target[i]
        if math.isnan(reached_at[o + g]):
            px, py = points[o + g, 0], points[o + g, 1]
            qx, qy = points[o + g - 1, 0], points[o + g - 1, 1]
            if stop[o + g]:
                d = py_hypot(x - px, y - py)
                over = (x - px) * (px - qx) + (y - py) * (py - qy) >= 0.0
                reached = d <= precision or (d <= tol and over)
            else:
                reached = (x - px) * (px - qx) + (y - py) * (py - qy) >= 0.0
            if not reached:
                return
            reached_at[o + g] = t
        if g == m - 1:
            done[i] = True
            return
        if stop[o + g] and t + params[P_TIME_EPS] < t_depart[o + g]:
            return
        target[i] = g + 1


@njit(cache=True)
def pursuit_update(poses, clock, holds, dt, speed, target, v, omega, rotating, done, reached_at, points, arc,
                   t_arrive, t_depart, stop, stop_from, place_off, ref_t, ref_s, ref_off, params, left, right,
                   mode):
    """PurePursuit.update for every robot i: pose poses[i] (x [m], y [m], yaw [rad]) at schedule time clock[i]
    [s], hold point holds[i] [m] (NaN: none), for the next dt [s]; the command's v, omega in v[i], omega[i],
    wheel speeds [rad/s] in left[i], right[i], the mode code in mode[i]; the state updated in place."""
    lookahead = params[P_LOOKAHEAD]
    horizon = params[P_HORIZON]
    precision = params[P_STOP_PRECISION]
    eps = params[P_TIME_EPS]
    rotate_angle = params[P_ROTATE_ANGLE]
    for i in range(len(target)):
        x, y, yaw = poses[i, 0], poses[i, 1], poses[i, 2]
        t = clock[i]
        o = place_off[i]
        m = place_off[i + 1] - o
        if not done[i]:
            _advance(i, x, y, t, o, m, target, done, reached_at, points, stop, t_depart, params)
        cos, sin = math.cos(yaw), math.sin(yaw)
        if done[i]:
            push = _push(x, y, cos, sin, points[o + m - 1, 0], points[o + m - 1, 1], params)
            _command(i, push, 0.0, dt, v, omega, left, right, params)
            mode[i] = DONE
            continue
        g = target[i]
        stop_g = stop_from[o + g]
        s = _progress(x, y, o, g, points, arc)
        holding = not math.isnan(reached_at[o + g])
        hold = holds[i]
        has_hold = not math.isnan(hold)
        limit_s = arc[o + stop_g] if not has_hold else py_min(arc[o + stop_g], hold)
        if has_hold and not holding and hold - s <= precision:
            px, py = _point_at(hold, o, m, points, arc)
            _command(i, _push(x, y, cos, sin, px, py, params), 0.0, dt, v, omega, left, right, params)
            mode[i] = HELD
            continue
        if holding:  # the next run's way, no further than its stop
            lx, ly = _point_at(py_min(arc[o + g] + lookahead, arc[o + stop_from[o + g + 1]]), o, m, points, arc)
        else:
            lx, ly = _point_at(py_min(s + lookahead, py_max(limit_s, s)), o, m, points, arc)
        dx, dy = lx - x, ly - y
        lx, ly = cos * dx + sin * dy, -sin * dx + cos * dy
        dist = py_hypot(lx, ly)
        if dist < 1e-12:
            alpha = 0.0
            kappa = 0.0
        else:
            alpha, kappa = math.atan2(ly, lx), 2.0 * ly / (dist * dist)
        r0, r1 = ref_off[i], ref_off[i + 1]
        u = py_min(py_max((progress_at(ref_t, ref_s, r0, r1, t + horizon) - s) / horizon, 0.0), speed[i])
        if t_arrive[o + g] > t + eps and not holding:
            u = py_min(u, py_max(arc[o + g] - s, 0.0) / (t_arrive[o + g] - t))
        d_stop = limit_s - s
        late = params[P_MAX_ACC] * (0.5 * dt)
        brake = math.sqrt(late * late + 2.0 * params[P_MAX_ACC] * py_max(d_stop, 0.0)) - late
        if d_stop > 0.5 * precision:
            brake = py_max(brake, params[P_MIN_SPEED])
        u = py_min(u, brake)
        if holding:
            u = 0.0
        near = dist < lookahead and dist >= 1e-12  # the arc to a point at the look-ahead distance, same bearing
        turning = abs(2.0 * ly / (dist * lookahead) if near else kappa) * params[P_MIN_TURNING_RADIUS]
        if turning > 1.0:
            u = u / turning
        threshold = params[P_ALIGN_ANGLE] if holding else rotate_angle
        error = abs(alpha)
        if error > threshold or (rotating[i] and error > py_min(threshold, rotate_angle / 3)):
            rotating[i] = True
            turn = py_min(py_min(params[P_HEADING_GAIN] * error, params[P_MAX_OMEGA]),
                          math.sqrt(2.0 * params[P_MAX_ANG_ACC] * error))
            _command(i, 0.0, math.copysign(turn, alpha), dt, v, omega, left, right, params)
            mode[i] = ROTATE
            continue
        rotating[i] = False
        if holding and u == 0.0:
            push = _push(x, y, cos, sin, points[o + g, 0], points[o + g, 1], params)
            _command(i, push, 0.0, dt, v, omega, left, right, params)
            mode[i] = WAIT
            continue
        _command(i, u, u * kappa, dt, v, omega, left, right, params)
        mode[i] = DRIVE if u > 0 else WAIT


keep_consistent(globals())
