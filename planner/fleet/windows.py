"""Time windows in closed form on arrays, for the exact conflict check: quadratic roots and window unions.

A window is an open interval of time (lo, hi) [s]; arrays of them may overlap and come in any order. The
continuous-time conflict check (planner.fleet.conflicts) finds where the squared distance of two linearly
moving discs, a quadratic in time, drops below the allowed distance squared (quadratic_roots), and merges
windows (merge_windows). The safe-interval search solves its own windows one pair at a time, compiled
(planner.fleet.sipp_kernel).
"""

from __future__ import annotations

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
