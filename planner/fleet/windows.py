"""Time windows in closed form (pure maths on arrays): quadratic roots, window unions, safe intervals, departures.

A window is an open interval of time (lo, hi) [s]; arrays of them may overlap and come in any order. The
continuous-time conflict check (planner.fleet.conflicts) and the safe-interval search (planner.fleet.sipp)
both find their windows here: where the squared distance of two linearly moving discs, a quadratic in time,
drops below the allowed distance squared (quadratic_roots, negative_interval), and how windows combine
(merge_windows, safe_intervals, earliest_outside).

A standing robot is too close to a committed piece while a quadratic in time is negative (standing_windows);
a move departing at d runs into a piece for d in one open interval, found as the extent of ``t - s`` over the
convex set {(s, t): the two centres are closer than allowed} within the rectangle of both pieces' time spans:
its extremes lie on the rectangle's sides or at the ellipse's two extreme points (departure_windows).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


def quadratic_roots(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roots x1 <= x2 of a x^2 + b x + c (a > 0) per element, and where they are distinct (discriminant > 0).

    The quadratic is negative exactly between distinct roots. Where the discriminant is not positive both
    roots are -b / 2a. The caller puts a harmless a (say 1) where its a is not positive and ignores those.

    >>> x1, x2, real = quadratic_roots(np.array([1.0, 1.0]), np.array([0.0, 0.0]), np.array([-4.0, 1.0]))
    >>> x1.tolist(), x2.tolist(), real.tolist()
    ([-2.0, -0.0], [2.0, 0.0], [True, False])
    """
    disc = b * b - 4.0 * a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    return (-b - root) / (2.0 * a), (-b + root) / (2.0 * a), disc > 0


def negative_interval(a: np.ndarray, b: np.ndarray, c: np.ndarray,
                      top: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a x^2 + b x + c < 0 within [0, top] (where a > 0): (x1, x2, nonempty); empty wherever a <= 0.

    >>> x1, x2, ok = negative_interval(np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([-4.0, -1.0]),
    ...                                np.array([1.5, 9.0]))
    >>> float(x1[0]), float(x2[0]), ok.tolist()
    (0.0, 1.5, [True, False])
    """
    x1, x2, real = quadratic_roots(np.where(a > 0, a, 1.0), b, c)
    x1, x2 = np.maximum(x1, 0.0), np.minimum(x2, top)
    return x1, x2, real & (a > 0) & (x1 < x2)


class MergedWindows(NamedTuple):
    """The union of windows as disjoint windows lo[r] < hi[r], sorted, and which input windows each one holds."""

    lo: np.ndarray
    hi: np.ndarray
    order: np.ndarray
    """The input windows sorted by lo (stable): merged window r holds order[first[r]:first[r + 1]]."""
    first: np.ndarray


def merge_windows(lo: np.ndarray, hi: np.ndarray, *, tolerance: float = 0.0) -> MergedWindows:
    """Sorted, disjoint union of the windows (lo[k], hi[k]) (any order, may overlap, lo[k] <= hi[k]); windows
    that touch, or are at most tolerance [s] apart, merge.

    >>> m = merge_windows(np.array([3.0, 0.0, 1.0, 8.0]), np.array([4.0, 2.0, 2.5, 9.0]))
    >>> m.lo.tolist(), m.hi.tolist(), m.order.tolist(), m.first.tolist()
    ([0.0, 3.0, 8.0], [2.5, 4.0, 9.0], [1, 2, 0, 3], [0, 2, 3])
    >>> merge_windows(np.array([0.0, 1.0]), np.array([1.0, 2.0])).hi.tolist()   # touching
    [2.0]
    """
    order = np.argsort(lo, kind="stable")
    lo, hi = lo[order], hi[order]
    if not len(lo):
        return MergedWindows(lo.astype(float), hi.astype(float), order, np.zeros(0, dtype=int))
    run = np.maximum.accumulate(hi)
    first = np.nonzero(np.concatenate([[True], lo[1:] > run[:-1] + tolerance]))[0]
    return MergedWindows(lo[first], np.maximum.reduceat(hi, first), order, first)


def safe_intervals(lo: np.ndarray, hi: np.ndarray) -> list[tuple[float, float]]:
    """The complement over [0, inf) of open windows (any order, may overlap): the safe intervals [s] of a node.

    >>> safe_intervals(np.array([4.0, -np.inf, 4.5]), np.array([5.0, 1.0, 6.0]))
    [(1.0, 4.0), (6.0, inf)]
    """
    merged = merge_windows(lo, hi)
    keep = merged.hi > 0.0
    starts = np.concatenate([[0.0], merged.hi[keep]])
    ends = np.concatenate([merged.lo[keep], [math.inf]])
    gap = starts < ends
    return list(zip(starts[gap].tolist(), ends[gap].tolist()))


def earliest_outside(lo: np.ndarray, hi: np.ndarray, t: float, latest: float) -> float | None:
    """The earliest time >= t and <= latest outside every open window (lo[k], hi[k]) (any order, may overlap),
    or None.

    >>> lo, hi = np.array([5.0, 1.0, 1.5]), np.array([7.0, 2.0, 3.0])
    >>> earliest_outside(lo, hi, 0.5, 9.0), earliest_outside(lo, hi, 1.2, 9.0), earliest_outside(lo, hi, 5.5, 6.0)
    (0.5, 3.0, None)
    """
    if not len(lo):
        return t if t <= latest else None
    while True:
        inside = (lo < t) & (hi > t)
        if not inside.any():
            return t if t <= latest else None
        t = float(hi[inside].max())
        if t > latest:
            return None


def standing_windows(point: np.ndarray, q: np.ndarray, v: np.ndarray, t0: np.ndarray, t1: np.ndarray,
                     moving: np.ndarray, allowed: float) -> tuple[np.ndarray, np.ndarray]:
    """Open windows [s] when a robot standing at point (one, or one per piece) is closer than allowed to each
    piece.

    A piece is at q + v (t - t0) over [t0, t1] (standing: at q, ends may be infinite).

    >>> lo, hi = standing_windows(np.array([5.0, 0.0]), np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]),
    ...                           np.array([0.0]), np.array([10.0]), np.array([True]), 0.65)
    >>> [round(float(x), 6) for x in (lo[0], hi[0])]
    [4.35, 5.65]
    """
    f = q - point
    a = np.einsum("ij,ij->i", v, v)
    b = 2.0 * np.einsum("ij,ij->i", f, v)
    c = np.einsum("ij,ij->i", f, f) - allowed * allowed
    lo = np.full(len(q), np.inf)
    hi = np.full(len(q), -np.inf)
    still = ~moving
    inside = still & (c < 0)
    lo[inside], hi[inside] = t0[inside], t1[inside]
    m = moving & (a > 0)
    if m.any():
        y1, y2, ok = negative_interval(a[m], b[m], c[m], t1[m] - t0[m])
        lo[m], hi[m] = np.where(ok, t0[m] + y1, np.inf), np.where(ok, t0[m] + y2, -np.inf)
    return lo, hi


def departure_windows(a: np.ndarray, w: np.ndarray, s0: np.ndarray, h: np.ndarray, q: np.ndarray, v: np.ndarray,
                      t0: np.ndarray, t1: np.ndarray, moving: np.ndarray,
                      allowed: float) -> tuple[np.ndarray, np.ndarray]:
    """Departure times d [s] for which my piece k runs closer than allowed to their piece j (pairs k[i], j[i]).

    My piece (after departing at d) is at a + w x for x = s - s0 in [0, h], s the time since departure; theirs
    at q + v y for y = t - t0 in [0, t1 - t0] (standing: v = 0, ends may be infinite). They are too close for
    d in one open window (lo, hi): d = t0 - s0 + (y - x) over the convex set {|a - q + w x - v y| < allowed}
    of the (x, y) rectangle; its extremes lie on the rectangle's four sides or at the ellipse's extreme points.
    Arrays are per pair; an empty window has lo >= hi.

    >>> # crossing at (5, 5) at 1 m/s: my 10 m piece from (0, 5) vs theirs from (5, 0) at t = 0 -> too close
    >>> # for |d| < 0.65 sqrt(2)
    >>> lo, hi = departure_windows(np.array([[0.0, 5.0]]), np.array([[1.0, 0.0]]), np.array([0.0]),
    ...                            np.array([10.0]), np.array([[5.0, 0.0]]), np.array([[0.0, 1.0]]),
    ...                            np.array([0.0]), np.array([10.0]), np.array([True]), 0.65)
    >>> round(float(lo[0]), 6), round(float(hi[0]), 6), round(0.65 * math.sqrt(2), 6)
    (-0.919239, 0.919239, 0.919239)
    """
    n = len(a)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    r2 = allowed * allowed
    e = a - q
    ww = np.einsum("ij,ij->i", w, w)
    still = ~moving
    if still.any():
        es, ws = e[still], w[still]
        x1, x2, ok = negative_interval(ww[still], 2.0 * np.einsum("ij,ij->i", ws, es),
                                       np.einsum("ij,ij->i", es, es) - r2, h[still])
        lo_s = np.where(ok, t0[still] - s0[still] - x2, np.inf)
        hi_s = np.where(ok, t1[still] - s0[still] - x1, -np.inf)
        lo[still], hi[still] = lo_s, hi_s
    if moving.any():
        lo[moving], hi[moving] = _moving_departures(e[moving], w[moving], v[moving], h[moving],
                                                    t0[moving] - s0[moving], t1[moving] - t0[moving], allowed)
    return lo, hi


def _moving_departures(em: np.ndarray, wm: np.ndarray, vm: np.ndarray, hm: np.ndarray, shift: np.ndarray,
                       length: np.ndarray, allowed: float) -> tuple[np.ndarray, np.ndarray]:
    """departure_windows for pairs where theirs moves: e = a - q, shift = t0 - s0, length = t1 - t0."""
    p = len(em)
    r2 = allowed * allowed
    zero = np.zeros(p)
    # the four sides, stacked: x = 0, x = h (a quadratic in y); y = 0, y = t1 - t0 (a quadratic in x)
    fixed = np.concatenate([zero, hm, zero, length])
    on_x = np.arange(4 * p) < 2 * p
    ev, wv, vv4 = np.tile(em, (4, 1)), np.tile(wm, (4, 1)), np.tile(vm, (4, 1))
    top = np.concatenate([length, length, hm, hm])
    off = np.where(on_x[:, None], ev + wv * fixed[:, None], ev - vv4 * fixed[:, None])
    dirv = np.where(on_x[:, None], -vv4, wv)
    qa = dirv[:, 0] * dirv[:, 0] + dirv[:, 1] * dirv[:, 1]
    qb = 2.0 * (off[:, 0] * dirv[:, 0] + off[:, 1] * dirv[:, 1])
    qc = off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1] - r2
    r1, r2_, ok = negative_interval(qa, qb, qc, top)
    # objective y - x at both roots: sides x = c: root - c; sides y = c: c - root
    sign = np.where(on_x, 1.0, -1.0)
    base = np.where(on_x, -fixed, fixed)
    v1, v2 = base + sign * r1, base + sign * r2_
    cand_lo = np.where(ok, np.minimum(v1, v2), np.inf).reshape(4, p).min(axis=0)
    cand_hi = np.where(ok, np.maximum(v1, v2), -np.inf).reshape(4, p).max(axis=0)
    # interior: the ellipse |e + M z| = allowed, M = [w, -v], at its two extremes of y - x
    det = vm[:, 0] * wm[:, 1] - wm[:, 0] * vm[:, 1]
    n0, n1 = vm[:, 1] - wm[:, 1], wm[:, 0] - vm[:, 0]
    norm = np.hypot(n0, n1)
    good = (np.abs(det) > 1e-15) & (norm > 0)
    if good.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            safe_det = np.where(good, det, 1.0)
            n0, n1 = n0 / np.where(good, norm, 1.0), n1 / np.where(good, norm, 1.0)
            for sgn in (1.0, -1.0):
                a0 = sgn * allowed * n0 - em[:, 0]
                a1 = sgn * allowed * n1 - em[:, 1]
                x = (-vm[:, 1] * a0 + vm[:, 0] * a1) / safe_det
                y = (-wm[:, 1] * a0 + wm[:, 0] * a1) / safe_det
                inside = good & (x >= 0) & (x <= hm) & (y >= 0) & (y <= length)
                val = np.where(inside, y - x, 0.0)
                cand_lo = np.where(inside, np.minimum(cand_lo, val), cand_lo)
                cand_hi = np.where(inside, np.maximum(cand_hi, val), cand_hi)
    ok = cand_lo < cand_hi
    return np.where(ok, shift + cand_lo, np.inf), np.where(ok, shift + cand_hi, -np.inf)
