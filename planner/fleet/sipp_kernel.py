"""The safe-interval search's inner loop, compiled with numba: A* over states on the windows of
planner.fleet.window_kernel.

planner.fleet.sipp prepares one search (the roadmap as arrays, the committed robots' pieces and a grid over
them) and calls ``search`` here; everything a search does per state runs compiled: A* on arrival time over
states (node, safe interval, node it came from), with lazy edges (an expanded state's moves enter the heap one
at a time, cheapest optimistic f first; a move's departure windows and its target's safe intervals are solved
when it is popped) and an exact dominance test (a state is skipped where one in the same interval arrived
early enough to turn to its heading by now). The heuristic is a Dijkstra on the same arrays (fastest_times).

Every edge's departure windows are kept from one search to the next (planner.fleet.window_store): the shared
roadmap's and the robots' own links', each of those under a key its caller keeps for the two points it joins (a
robot searched again has the same start, goal and path nodes, and detours round the same goals). A search solves
an edge only against the pieces committed since it was last solved and the trajectories the edge deferred that
count now (a trajectory hidden when the edge is solved is deferred), and reads its windows without those of
hidden robots (Traffic.hide). Node safe intervals are solved afresh in each search, once, where it needs them;
each edge's windows are merged once per search (union_windows), so a move's earliest departure is a binary
search. Compiled on first use and cached on disk (``cache=True``), so later runs load it.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit

from planner.fleet.window_kernel import (
    found_windows,
    near_split,
    node_windows,
    profile,
    safe_intervals,
    trajectory_marks,
    union_windows,
)
from planner.fleet.window_store import WindowStore, add_windows, defer, live_windows, take_deferred
from planner.kernel_cache import keep_consistent

#: Result codes of search.
FOUND, NO_ROUTE, EXHAUSTED = 0, 1, 2

_STATE, _MOVE = 0, 1


@njit(cache=True)
def turn_time(a: float, b: float, rate: float, accel: float) -> float:
    """Time [s] to turn in place from heading a to b [rad] (0 where either is NaN: no heading yet)."""
    if math.isnan(a) or math.isnan(b):
        return 0.0
    return profile(abs((b - a + math.pi) % (2.0 * math.pi) - math.pi), rate, accel)


@njit(cache=True)
def _earliest(u_lo: list, u_hi: list, first: int, count: int, t: float, latest: float) -> float:
    """The earliest time >= t and <= latest outside the merged windows u_lo/u_hi[first:first + count], or NaN
    (a binary search for the last window starting before t)."""
    a, b = first, first + count  # the last window with lo < t is at a - 1 once a == b
    while a < b:
        mid = (a + b) // 2
        if u_lo[mid] < t:
            a = mid + 1
        else:
            b = mid
    if a > first and t < u_hi[a - 1]:
        t = u_hi[a - 1]
    return t if t <= latest else math.nan


@njit(cache=True)
def fastest_times(points: np.ndarray, s_ptr: np.ndarray, s_nbr: np.ndarray, o_ptr: np.ndarray, o_nbr: np.ndarray,
                  dst: int, top: float, accel: float) -> np.ndarray:
    """Fastest time [s] from every node to dst over the (symmetric) links, each a rest-to-rest drive and no
    turns (inf where dst cannot be reached): the search's consistent heuristic, by Dijkstra from dst."""
    times = np.full(len(points), math.inf)
    times[dst] = 0.0
    heap = [(0.0, dst)]
    while len(heap):
        t, u = heapq.heappop(heap)
        if t > times[u]:
            continue
        for ptr, nbrs in ((s_ptr, s_nbr), (o_ptr, o_nbr)):
            for m in range(ptr[u], ptr[u + 1]):
                v = nbrs[m]
                tv = t + profile(math.hypot(points[v, 0] - points[u, 0], points[v, 1] - points[u, 1]), top, accel)
                if tv < times[v]:
                    times[v] = tv
                    heapq.heappush(heap, (tv, v))
    return times


@njit(cache=True)
def _intervals(node: int, points: np.ndarray, traffic, allowed: float, stamp: np.ndarray, mark: int,
               iv_at: np.ndarray, iv_len: np.ndarray, iv_start: list, iv_end: list, iv_rec: list,
               iv_closed: list) -> None:
    """Solve node's safe intervals into the search's pools (once): iv_at[node] is the global index of its
    first, iv_len[node] how many; each gets an empty record chain (iv_rec) and closed chain (iv_closed)."""
    if iv_at[node] >= 0:
        return
    lo, hi = node_windows(traffic, points[node, 0], points[node, 1], allowed, stamp, mark)
    starts, ends = safe_intervals(lo, hi)
    iv_at[node], iv_len[node] = len(iv_start), len(starts)
    for m in range(len(starts)):
        iv_start.append(starts[m])
        iv_end.append(ends[m])
        iv_rec.append(-1)
        iv_closed.append(-1)


@njit(cache=True)
def _is_closed(g: int, prev: int, iv_closed: list, cl_prev: list, cl_next: list) -> bool:
    """Whether the state (interval g, came from prev) was expanded."""
    c = iv_closed[g]
    while c >= 0:
        if cl_prev[c] == prev:
            return True
        c = cl_next[c]
    return False


@njit(cache=True)
def _first_open(iv_end: list, first: int, count: int, duration: float, ready: float) -> int:
    """The first of the safe intervals iv_end[first:first + count] (sorted, disjoint) that a drive of duration [s],
    ready to leave at ready [s], could still arrive in: the earlier ones end before ready + duration (end -
    duration < ready), and no departure could reach them (a binary search; a busy node has dozens)."""
    lo, hi = 0, count
    while lo < hi:
        mid = (lo + hi) // 2
        if iv_end[first + mid] - duration < ready:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _reachable(iv_start: list, iv_end: list, first: int, count: int, ready: float, end: float, duration: float,
               h: float, moved: float, max_wait: float, max_arrival: float, prev: int, iv_closed: list, cl_prev: list,
               cl_next: list) -> bool:
    """Whether a drive of duration [s], ready to leave at ready and no later than end [s], could arrive in one of
    the target's safe intervals iv_start/iv_end[first:first + count] in a state not expanded yet (coming from
    prev) within max_wait and max_arrival (h: the target's heuristic; moved: the time moved on arriving [s]),
    if its departure windows let it leave at once: where not, no departure they allow can either (a later one
    only waits longer and arrives later)."""
    for j in range(_first_open(iv_end, first, count, duration, ready), count):
        s, e = iv_start[first + j], iv_end[first + j]
        if s - duration > end:
            break
        lo_d = max(ready, s - duration)
        if lo_d > min(end, e - duration) or _is_closed(first + j, prev, iv_closed, cl_prev, cl_next):
            continue
        if lo_d + duration - moved > max_wait + 1e-9 or lo_d + duration + h > max_arrival + 1e-9:
            continue
        return True
    return False


@njit(cache=True)
def search(points: np.ndarray, s_ptr: np.ndarray, s_nbr: np.ndarray, o_ptr: np.ndarray, o_nbr: np.ndarray,
           o_key: np.ndarray, h: np.ndarray, src: int, dst: int, start_heading: float, traffic, owner: np.ndarray,
           retired: np.ndarray, allowed: float, motion: np.ndarray, pieces: int, turning: bool, max_wait: float,
           max_arrival: float, max_expansions: int, weight: float,
           store: WindowStore) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, WindowStore]:
    """The earliest arrival at dst (in its last, endless safe interval) from src at time 0 over the roadmap.

    points (n, 2); the drives out of node u are to s_nbr[s_ptr[u]:s_ptr[u + 1]] (the shared roadmap) and
    o_nbr[o_ptr[u]:o_ptr[u + 1]] (this robot's own links), whose windows are kept in the store at o_key (a
    link between the same two points keeps its key from one search to the next); h [s]: the heuristic (inf
    where the goal cannot be reached); start_heading [rad] or NaN; traffic: (p0, p1, v, t0, t1, moving, live,
    x0, y0, cell, nx, ny, ptr, items), the pieces and their grid; owner: the trajectory of each piece (its index
    in Traffic.ids, ascending; a trajectory's windows on an edge are stored as their union); retired: whether each
    trajectory is retired (Traffic.retired: a deferred one is dropped); motion: (max speed, max
    acceleration, max yaw rate, max yaw acceleration); store: planner.fleet.window_store's, with room for len(s_nbr)
    shared edges and every o_key, the edges' windows, brought up to date here.
    Returns (FOUND, nodes, arrivals, departures) of the route from src, else (NO_ROUTE or EXHAUSTED, empty
    arrays), and the store (grown where it filled up: pass that one on)."""
    top, accel, rate, yaw_accel = motion[0], motion[1], motion[2], motion[3]
    n = len(points)
    n_static = len(s_nbr)
    stamp = np.zeros(len(traffic[0]), dtype=np.int64)
    groups = trajectory_marks(owner)
    marks = 0
    # per node: safe intervals (pool offsets); per node: its drives (pool offsets); per edge slot: windows
    iv_at = np.full(n, -1, dtype=np.int64)
    iv_len = np.zeros(n, dtype=np.int64)
    iv_start = [0.0 for _ in range(0)]
    iv_end = [0.0 for _ in range(0)]
    iv_rec = [0 for _ in range(0)]  # per interval: its last (arrival, heading) record, chained by rec_next
    iv_closed = [0 for _ in range(0)]  # per interval: its last expanded state, chained by cl_next
    out_at = np.full(n, -1, dtype=np.int64)
    out_len = np.zeros(n, dtype=np.int64)
    out_nbr = [0 for _ in range(0)]
    out_slot = [0 for _ in range(0)]
    out_dur = [0.0 for _ in range(0)]
    out_head = [0.0 for _ in range(0)]
    out_cost = [0.0 for _ in range(0)]
    committed = len(traffic[0])
    p0, p1, live = traffic[0], traffic[1], traffic[6]
    # per edge slot (shared, then own): the union of its live windows in this search (pool offsets)
    u_at = np.full(n_static + len(o_nbr), -1, dtype=np.int64)
    u_len = np.zeros(n_static + len(o_nbr), dtype=np.int64)
    u_lo = [0.0 for _ in range(0)]
    u_hi = [0.0 for _ in range(0)]
    # visits (closed states): node, parent visit, arrival, departure from the parent
    vis_node = [0 for _ in range(0)]
    vis_parent = [0 for _ in range(0)]
    vis_arr = [0.0 for _ in range(0)]
    vis_dep = [0.0 for _ in range(0)]
    cl_prev = [0 for _ in range(0)]
    cl_next = [0 for _ in range(0)]
    rec_next = [0 for _ in range(0)]
    rec_arr = [0.0 for _ in range(0)]
    rec_head = [0.0 for _ in range(0)]
    # heap payloads: states (node, interval, prev, moved, parent visit, departure); lazy moves (pending, k)
    st_node = [0 for _ in range(0)]
    st_iv = [0 for _ in range(0)]
    st_prev = [0 for _ in range(0)]
    st_moved = [0.0 for _ in range(0)]
    st_parent = [0 for _ in range(0)]
    st_dep = [0.0 for _ in range(0)]
    pd_visit = [0 for _ in range(0)]
    pd_node = [0 for _ in range(0)]
    pd_arr = [0.0 for _ in range(0)]
    pd_head = [0.0 for _ in range(0)]
    pd_moved = [0.0 for _ in range(0)]
    pd_end = [0.0 for _ in range(0)]
    pd_at = [0 for _ in range(0)]
    pd_len = [0 for _ in range(0)]
    rank_pool = [0 for _ in range(0)]
    f_pool = [0.0 for _ in range(0)]

    empty_i = np.zeros(0, dtype=np.int64)
    empty_f = np.zeros(0)
    counter = 0
    st_node.append(src)
    st_iv.append(0)
    st_prev.append(-1)
    st_moved.append(0.0)
    st_parent.append(-1)
    st_dep.append(0.0)
    heap = [(weight * h[src], 0.0, counter, _STATE, 0, 0)]
    expansions = 0
    while len(heap) and expansions < max_expansions:
        f_top, arrival, _, kind, idx, k = heapq.heappop(heap)
        if kind == _MOVE:
            # -- a lazy move: solve the pending state's k-th cheapest drive against the traffic ------------------
            length = pd_len[idx]
            if k + 1 < length:
                counter += 1
                heapq.heappush(heap, (f_pool[pd_at[idx] + k + 1] - 1e-9, arrival, counter, _MOVE, idx, k + 1))
            node, end, heading = pd_node[idx], pd_end[idx], pd_head[idx]
            e = rank_pool[pd_at[idx] + k]
            nbr, slot, duration = out_nbr[e], out_slot[e], out_dur[e]
            ready = arrival + (turn_time(heading, out_head[e], rate, yaw_accel) if turning else 0.0)
            if ready > end:
                continue
            if iv_at[nbr] < 0:
                marks += 1
                _intervals(nbr, points, traffic, allowed, stamp, marks, iv_at, iv_len, iv_start, iv_end, iv_rec,
                           iv_closed)
            mv0 = pd_moved[idx] + (ready - arrival) + duration  # moved [s] on arriving by this drive
            if u_at[slot] < 0 and not _reachable(iv_start, iv_end, iv_at[nbr], iv_len[nbr], ready, end, duration,
                                                 h[nbr], mv0, max_wait, max_arrival, node, iv_closed, cl_prev,
                                                 cl_next):
                continue  # no safe interval there this drive could arrive in, whatever its windows: none solved
            if u_at[slot] < 0:  # this edge's windows, first needed in this search: solved against the pieces
                marks += 1  # committed since and the deferred ones that count now, stored; then its live ones read
                key = slot if slot < n_static else o_key[slot - n_static]
                solve = [0 for _ in range(0)]  # the deferred ones that count now, then the live ones since
                take_deferred(store, key, owner, live, retired, p0, p1, points[node, 0], points[node, 1],
                              points[nbr, 0], points[nbr, 1], allowed, solve)
                hidden = [0 for _ in range(0)]  # the hidden trajectories near it, deferred
                near_split(traffic, points[node, 0], points[node, 1], points[nbr, 0], points[nbr, 1], allowed, stamp,
                           marks, store.seen[key], owner, groups, solve, hidden)
                store = defer(store, key, hidden)
                marks += 1
                lo, hi, who = found_windows(traffic, owner, groups, solve, points[node, 0], points[node, 1],
                                            points[nbr, 0], points[nbr, 1], top, accel, pieces, allowed, marks,
                                            True)
                store = add_windows(store, key, lo, hi, who, committed)
                lo, hi = live_windows(store, key, live)
                lo, hi = union_windows(lo, hi)
                u_at[slot], u_len[slot] = len(u_lo), len(lo)
                for m in range(len(lo)):
                    u_lo.append(lo[m])
                    u_hi.append(hi[m])
            for j in range(_first_open(iv_end, iv_at[nbr], iv_len[nbr], duration, ready), iv_len[nbr]):
                s, e_ = iv_start[iv_at[nbr] + j], iv_end[iv_at[nbr] + j]
                if s - duration > end:
                    break
                lo_d = max(ready, s - duration)
                hi_d = min(end, e_ - duration)
                if lo_d > hi_d or _is_closed(iv_at[nbr] + j, node, iv_closed, cl_prev, cl_next):
                    continue
                lo_d = _earliest(u_lo, u_hi, u_at[slot], u_len[slot], lo_d, hi_d)
                if math.isnan(lo_d):
                    continue
                arr = lo_d + duration
                mv = pd_moved[idx] + (ready - arrival) + duration
                if arr - mv > max_wait + 1e-9 or arr + h[nbr] > max_arrival + 1e-9:
                    continue
                st_node.append(nbr)
                st_iv.append(j)
                st_prev.append(node)
                st_moved.append(mv)
                st_parent.append(pd_visit[idx])
                st_dep.append(lo_d)
                counter += 1
                heapq.heappush(heap, (arr + weight * h[nbr], arr, counter, _STATE, len(st_node) - 1, 0))
            continue
        # -- a state ------------------------------------------------------------------------------------------
        node, iv, prev = st_node[idx], st_iv[idx], st_prev[idx]
        if iv_at[node] < 0:  # the start (every other state's node was solved when it was reached)
            marks += 1
            _intervals(node, points, traffic, allowed, stamp, marks, iv_at, iv_len, iv_start, iv_end, iv_rec,
                       iv_closed)
        if iv >= iv_len[node]:
            continue  # the start outside its first interval (checked by the caller)
        g = iv_at[node] + iv
        if _is_closed(g, prev, iv_closed, cl_prev, cl_next):
            continue
        if prev >= 0:
            heading = math.atan2(points[node, 1] - points[prev, 1], points[node, 0] - points[prev, 0])
        else:
            heading = start_heading
        # dominated: a state here in this interval arrived early enough to turn to this heading by now
        r = iv_rec[g]
        dominated = False
        while r >= 0:
            if rec_arr[r] + (turn_time(rec_head[r], heading, rate, yaw_accel) if turning else 0.0) <= arrival + 1e-9:
                dominated = True
                break
            r = rec_next[r]
        if dominated:
            continue
        rec_next.append(iv_rec[g])
        rec_arr.append(arrival)
        rec_head.append(heading)
        iv_rec[g] = len(rec_arr) - 1
        cl_next.append(iv_closed[g])
        cl_prev.append(prev)
        iv_closed[g] = len(cl_prev) - 1
        visit = len(vis_node)
        vis_node.append(node)
        vis_parent.append(st_parent[idx])
        vis_arr.append(arrival)
        vis_dep.append(st_dep[idx])
        expansions += 1
        end = iv_end[iv_at[node] + iv]
        if node == dst and not math.isfinite(end):
            chain = [visit]
            while vis_parent[chain[-1]] >= 0:
                chain.append(vis_parent[chain[-1]])
            m = len(chain)
            nodes, arrivals, departures = np.empty(m, dtype=np.int64), np.empty(m), np.empty(m)
            for q in range(m):
                c = chain[m - 1 - q]
                nodes[q], arrivals[q], departures[q] = vis_node[c], vis_arr[c], vis_dep[c]
            return FOUND, nodes, arrivals, departures, store
        if out_at[node] < 0:  # the drives out of node to nodes that reach the goal
            out_at[node] = len(out_nbr)
            for part in range(2):
                ptr, nbrs, base = (s_ptr, s_nbr, 0) if part == 0 else (o_ptr, o_nbr, n_static)
                for m in range(ptr[node], ptr[node + 1]):
                    v = nbrs[m]
                    if not math.isfinite(h[v]):
                        continue
                    dx, dy = points[v, 0] - points[node, 0], points[v, 1] - points[node, 1]
                    duration = profile(math.hypot(dx, dy), top, accel)
                    out_nbr.append(v)
                    out_slot.append(base + m)
                    out_dur.append(duration)
                    out_head.append(math.atan2(dy, dx))
                    out_cost.append(duration + h[v])
            out_len[node] = len(out_nbr) - out_at[node]
        a0, count = out_at[node], out_len[node]
        if count == 0:
            continue
        f = np.empty(count)
        ok = np.zeros(count, dtype=np.bool_)
        for m in range(count):
            ready = arrival + (turn_time(heading, out_head[a0 + m], rate, yaw_accel) if turning else 0.0)
            f[m] = ready + out_cost[a0 + m]
            ok[m] = ready <= end + 1e-9 and f[m] <= max_arrival + 1e-9
            if weight != 1.0:
                f[m] += (weight - 1.0) * h[out_nbr[a0 + m]]
        rank = np.nonzero(ok)[0]
        if not len(rank):
            continue
        rank = rank[np.argsort(f[rank], kind="mergesort")]
        pending = len(pd_node)
        pd_visit.append(visit)
        pd_node.append(node)
        pd_arr.append(arrival)
        pd_head.append(heading)
        pd_moved.append(st_moved[idx])
        pd_end.append(end)
        pd_at.append(len(rank_pool))
        pd_len.append(len(rank))
        for m in rank:
            rank_pool.append(a0 + m)
            f_pool.append(f[m])
        counter += 1
        heapq.heappush(heap, (f[rank[0]] - 1e-9, arrival, counter, _MOVE, pending, 0))
    code = EXHAUSTED if expansions >= max_expansions else NO_ROUTE
    return code, empty_i, empty_f, empty_f, store


keep_consistent(globals())
