"""Wait-based repair: the shortest extra waits that clear one robot of the committed traffic.

Only a repair. The safe-interval search (planner.fleet.sipp) keeps a little slack so that its motions pass the
exact conflict check; a searched motion that still fails it (by a rounding hair) is repaired here, and the
scheduler logs that it happened. The robot waits longer at the last waypoint it reaches before the earliest
conflict (or one of the WAIT_VERTICES_TRIED before it): the shortest such wait is found by doubling a first
trial delay until the conflict clears, then by bisection to ``schedule.wait_tolerance``.

The repair changes only waits, so it works on the tuple of waits per waypoint and is handed the function
that times them (TimeWaits): it knows nothing of how the scheduler builds motions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from planner.fleet.traffic import Traffic
from planner.plan import RobotPlan

#: Delay rounds (one conflict cleared each) before giving up.
MAX_WAIT_ROUNDS = 40
#: Waypoints tried, from the last one before the conflict backwards, for a wait that clears it.
WAIT_VERTICES_TRIED = 3
#: First trial delay [s] of the shortest-wait search (then doubled until the conflict clears).
FIRST_DELAY = 0.25

TimeWaits = Callable[[tuple[float, ...]], RobotPlan]
"""The robot's timed plan with the given wait [s] at each of its waypoints (extras["vertex_of"] filled in)."""


def wait_out(rid: str, waits: tuple[float, ...], timed: TimeWaits, traffic: Traffic, *, max_wait: float,
             tolerance: float) -> tuple[float, ...] | None:
    """Waits [s] per waypoint (the given ones, some made longer) that keep robot rid clear of the traffic, or None.

    max_wait [s]: the total wait allowed; tolerance [s]: the precision of each wait found.
    """
    for _ in range(MAX_WAIT_ROUNDS):
        plan = timed(waits)
        found = traffic.conflicts(plan)
        if not found:
            return waits
        c = found[0]
        other = c.robot_b if c.robot_a == rid else c.robot_a
        if (c.kind == "goal" and c.parked == other) or (c.kind == "start" and c.parked == rid):
            return None  # waiting cannot help: the other stays for ever, or this one should have left already
        k = wait_vertex(plan.times, plan.extras["vertex_of"], c.t_start)
        if k is None:
            return None
        if c.parked == rid and c.kind == "waiting":
            k -= 1  # standing longer where it is run into cannot help: arrive there later
        budget = max_wait - sum(waits)
        for vertex in range(k, max(-1, k - WAIT_VERTICES_TRIED), -1):
            delay = shortest_delay(waits, vertex, timed, traffic, other, budget=budget, until=c.t_end,
                                   tolerance=tolerance)
            if delay is not None:
                waits = with_wait(waits, vertex, delay)
                break
        else:
            return None
    return None


def shortest_delay(waits: tuple[float, ...], k: int, timed: TimeWaits, traffic: Traffic, other: str, *,
                   budget: float, until: float, tolerance: float) -> float | None:
    """Shortest extra wait [s] at waypoint k (within budget [s]) that clears the robot from robot other until
    the encounter (ending at until [s]) has passed: no conflict with other starting before until + the wait."""

    def clear(delay: float) -> bool:
        found = traffic.conflicts(timed(with_wait(waits, k, delay)), only=other)
        return not any(c.t_start < until + delay for c in found)

    if budget <= 0:
        return None
    lo, hi, delay = 0.0, None, min(FIRST_DELAY, budget)
    while True:
        if clear(delay):
            hi = delay
            break
        lo = delay
        if delay >= budget:
            return None
        delay = min(2.0 * delay, budget)
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if clear(mid):
            hi = mid
        else:
            lo = mid
    return hi


def with_wait(waits: tuple[float, ...], k: int, extra: float) -> tuple[float, ...]:
    """The waits with extra [s] more at waypoint k.

    >>> with_wait((0.0, 1.0, 0.0), 1, 0.5)
    (0.0, 1.5, 0.0)
    """
    out = list(waits)
    out[k] += extra
    return tuple(out)


def wait_vertex(times: Sequence[float], vertex_of: Sequence[int], t: float) -> int | None:
    """The waypoint to wait at so as to be later at time t [s]: the last one reached before t, never the goal.

    times [s] and vertex_of are a schedule's (the waypoint each point sits at, -1 for a ramp breakpoint).

    >>> wait_vertex((0.0, 1.0, 2.0, 3.0), (0, -1, 1, 2), 2.5), wait_vertex((0.0, 1.0, 2.0, 3.0), (0, -1, 1, 2), 9.0)
    (1, 1)
    """
    n_way = max(vertex_of) + 1
    if n_way < 2:
        return None
    last = 0
    for tp, v in zip(times, vertex_of):
        if tp > t + 1e-12:
            break
        if v >= 0:
            last = v
    return min(last, n_way - 2)
