"""The departure windows a safe-interval planner keeps from one search to the next, compiled with numba.

Every edge's windows are kept (planner.fleet.sipp_kernel brings them up to date where a search needs them): the
shared roadmap's edges and the robots' own links, each under a key its caller keeps for the two points it joins.
Per edge the store holds how many of the traffic's pieces (numbered in commit order) it has been solved against,
its windows merged per committed trajectory (a trajectory's union, with one piece of it), and the trajectories it
has deferred: a trajectory hidden when the edge is solved (Traffic.hide) is not solved then but kept on the edge's
list, and solved by the first later solve of the edge in which it counts (a retired one is dropped). The
priority search (planner.fleet.pbs) commits hundreds of candidate motions, most hidden in every later search and
retired at the end: on the generated 100-robot hall at D_s 0.05 they were 46 % of its window pairs, and 80 % of
those were never counted again.

Windows and deferrals are chained per edge (each entry names the edge's entry before it), in pools that grow by
doubling; compacted drops the retired trajectories' entries. Compiled on first use and cached on disk
(``cache=True``), so later runs load it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from planner.fleet.window_kernel import segments_distance_sq
from planner.kernel_cache import keep_consistent

#: Slack [m] beyond the allowed distance within which a deferred trajectory's pieces are solved (a piece farther
#: than allowed from an edge has no departure window on it).
DEFERRED_SLACK = 1e-6


class WindowStore(NamedTuple):
    """Every edge's windows and deferred trajectories (edges numbered by key; pools of entries chained per edge)."""

    head: np.ndarray
    """Per edge: its last window (-1: none)."""
    seen: np.ndarray
    """Per edge: how many pieces (from the first committed) it has been solved against."""
    lo: np.ndarray
    """Per window: its start [s] (an open window of departure times)."""
    hi: np.ndarray
    """Per window: its end [s]."""
    who: np.ndarray
    """Per window: a piece of its trajectory."""
    before: np.ndarray
    """Per window: the edge's window before it (-1: none)."""
    deferred: np.ndarray
    """Per edge: its last deferred entry (-1: none)."""
    trajectory: np.ndarray
    """Per deferred entry: the trajectory (index in Traffic.ids)."""
    deferred_before: np.ndarray
    """Per deferred entry: the edge's entry before it (-1: none)."""
    size: np.ndarray
    """Windows, then deferred entries, stored (the pools' entries in use, unlinked ones included)."""


def window_store(edges: int, capacity: int = 4096) -> WindowStore:
    """An empty store for edges edges, its pools with room for capacity entries (they grow as needed)."""
    return WindowStore(np.full(edges, -1, dtype=np.int64), np.zeros(edges, dtype=np.int64), np.empty(capacity),
                       np.empty(capacity), np.empty(capacity, dtype=np.int64), np.empty(capacity, dtype=np.int64),
                       np.full(edges, -1, dtype=np.int64), np.empty(capacity, dtype=np.int64),
                       np.empty(capacity, dtype=np.int64), np.zeros(2, dtype=np.int64))


def with_edges(store: WindowStore, edges: int) -> WindowStore:
    """store with room for at least edges edges (the new ones without windows), grown by half at least."""
    if edges <= len(store.head):
        return store
    more = max(edges - len(store.head), len(store.head) // 2)
    return store._replace(head=np.concatenate([store.head, np.full(more, -1, dtype=np.int64)]),
                          seen=np.concatenate([store.seen, np.zeros(more, dtype=np.int64)]),
                          deferred=np.concatenate([store.deferred, np.full(more, -1, dtype=np.int64)]))


@njit(cache=True)
def grown(a: np.ndarray, need: int) -> np.ndarray:
    """a, or a copy at least twice as long when need elements do not fit."""
    if need <= len(a):
        return a
    out = np.empty(max(2 * len(a), need), dtype=a.dtype)
    for k in range(len(a)):  # a loop, not out[:len(a)] = a: no broadcasting (and its error paths) to compile
        out[k] = a[k]
    return out


@njit(cache=True)
def take_deferred(store: WindowStore, key: int, owner: np.ndarray, live: np.ndarray, retired: np.ndarray,
                  p0: np.ndarray, p1: np.ndarray, ax: float, ay: float, bx: float, by: float, allowed: float,
                  solve: list) -> None:
    """Walk edge key's deferred trajectories (the edge a - b): each that counts now (live: per piece) is taken off
    the list and its pieces within allowed + DEFERRED_SLACK [m] of the edge (swept segments p0 - p1; near_pieces
    finds every piece within the allowed distance, and a piece farther has no window) appended to solve (owner:
    each piece's trajectory, ascending); each retired one (retired: per trajectory) is taken off; the others
    stay."""
    d, last = store.deferred[key], -1
    reach2 = (allowed + DEFERRED_SLACK) ** 2
    while d >= 0:
        o, before = store.trajectory[d], store.deferred_before[d]
        first = np.searchsorted(owner, o)
        if live[first] or retired[o]:
            if live[first]:
                for piece in range(first, np.searchsorted(owner, o, side="right")):
                    if segments_distance_sq(ax, ay, bx, by, p0[piece, 0], p0[piece, 1], p1[piece, 0],
                                            p1[piece, 1]) <= reach2:
                        solve.append(piece)
            if last < 0:
                store.deferred[key] = before
            else:
                store.deferred_before[last] = before
        else:
            last = d
        d = before


@njit(cache=True)
def defer(store: WindowStore, key: int, hidden: list) -> WindowStore:
    """store with the trajectories hidden (distinct, none on the list already) put on edge key's deferred list
    (its pools grown where they filled up: use the store returned)."""
    n = store.size[1]
    trajectory = grown(store.trajectory, n + len(hidden))
    deferred_before = grown(store.deferred_before, n + len(hidden))
    for o in hidden:
        trajectory[n], deferred_before[n] = o, store.deferred[key]
        store.deferred[key] = n
        n += 1
    store.size[1] = n
    return WindowStore(store.head, store.seen, store.lo, store.hi, store.who, store.before, store.deferred, trajectory,
                       deferred_before, store.size)


@njit(cache=True)
def add_windows(store: WindowStore, key: int, lo: np.ndarray, hi: np.ndarray, who: np.ndarray,
                seen: int) -> WindowStore:
    """store with the windows lo, hi [s] (each with a piece of its trajectory, who) added to edge key's, which has
    now been solved against the first seen pieces (its pools grown where they filled up: use the store
    returned)."""
    n = store.size[0]
    s_lo, s_hi = grown(store.lo, n + len(lo)), grown(store.hi, n + len(lo))
    s_who, s_before = grown(store.who, n + len(lo)), grown(store.before, n + len(lo))
    for m in range(len(lo)):
        s_lo[n], s_hi[n], s_who[n], s_before[n] = lo[m], hi[m], who[m], store.head[key]
        store.head[key] = n
        n += 1
    store.size[0] = n
    store.seen[key] = seen
    return WindowStore(store.head, store.seen, s_lo, s_hi, s_who, s_before, store.deferred, store.trajectory,
                       store.deferred_before, store.size)


@njit(cache=True)
def live_windows(store: WindowStore, key: int, live: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge key's stored windows whose trajectories count (live: per piece), lo and hi [s], newest first."""
    count = 0
    w = store.head[key]
    while w >= 0:
        count += live[store.who[w]]
        w = store.before[w]
    lo, hi = np.empty(count), np.empty(count)
    w, m = store.head[key], 0
    while w >= 0:
        if live[store.who[w]]:
            lo[m], hi[m] = store.lo[w], store.hi[w]
            m += 1
        w = store.before[w]
    return lo, hi


@njit(cache=True)
def compacted(store: WindowStore, dead: np.ndarray, retired: np.ndarray) -> WindowStore:
    """store without the windows of dead pieces (dead: a mask over the pieces, e.g. those of retired
    trajectories, which no search counts again) and without the deferred entries of retired trajectories
    (retired: a mask over the trajectories): every edge keeps its other windows and deferred trajectories, in the
    same order, and how many pieces it has seen. The windows a search reads of any edge are the same."""
    keep = np.empty(store.size[0], dtype=np.bool_)
    for w in range(store.size[0]):
        keep[w] = not dead[store.who[w]]
    head, before, old = _kept_chains(store.head, store.before, keep)
    lo, hi, who = np.empty(len(before)), np.empty(len(before)), np.empty(len(before), dtype=np.int64)
    for m in range(len(old)):
        lo[m], hi[m], who[m] = store.lo[old[m]], store.hi[old[m]], store.who[old[m]]
    keep = np.empty(store.size[1], dtype=np.bool_)
    for d in range(store.size[1]):
        keep[d] = not retired[store.trajectory[d]]
    deferred, deferred_before, d_old = _kept_chains(store.deferred, store.deferred_before, keep)
    trajectory = np.empty(len(deferred_before), dtype=np.int64)
    for k in range(len(d_old)):
        trajectory[k] = store.trajectory[d_old[k]]
    size = np.zeros(2, dtype=np.int64)
    size[0], size[1] = len(old), len(d_old)
    return WindowStore(head, store.seen.copy(), lo, hi, who, before, deferred, trajectory, deferred_before, size)


@njit(cache=True)
def _kept_chains(head: np.ndarray, nxt: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-edge chains (head: each edge's last entry, nxt: each entry's one before, -1 ending them) without the
    entries not kept (keep: a mask over the entries), renumbered chain by chain in the same order: the new heads,
    the new links (room for twice the entries, 4096 at least) and the old entry of each new one."""
    count = 0
    for e in range(len(head)):
        w = head[e]
        while w >= 0:
            count += keep[w]
            w = nxt[w]
    n_head = np.full(len(head), -1, dtype=np.int64)
    n_next = np.empty(max(2 * count, 4096), dtype=np.int64)
    old = np.empty(count, dtype=np.int64)
    m = 0
    for e in range(len(head)):
        w, last = head[e], -1
        while w >= 0:
            if keep[w]:
                old[m], n_next[m] = w, -1
                if last < 0:
                    n_head[e] = m
                else:
                    n_next[last] = m
                last = m
                m += 1
            w = nxt[w]
    return n_head, n_next, old


keep_consistent(globals())
