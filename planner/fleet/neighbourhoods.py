"""The local search's neighbourhoods: which robots to re-plan together, after MAPF-LNS (Li et al. 2021).

A neighbourhood is a group of robots the local search (planner.fleet.improve) takes out of the traffic and plans
again, in the group's order, against everyone else. Each kind starts from a *delayed* robot (travel time over its
lower bound by more than MIN_DELAY):

- ``blocked`` (MAPF-LNS's agent-based kind): the most delayed robot not yet used (a tabu list, emptied when every
  delayed robot is on it, or the fleet changes) and the robots its fastest lone motion runs into, earliest first,
  up to BLOCKED_GROUP in all. The paper pads the group to its size by a random walk from the delayed agent's
  path; here padding with the robots the blockers run into made the search worse for its cost (blocked alone
  on the 50-robot warehouses, seeds 0-4, 16 iterations: mean sum ratio 1.230 padded to 6 robots, 1.216 up to 6
  unpadded, 1.208 up to 8 unpadded), so the group is as large as the encounters make it.
- ``place`` (the intersection kind): a delayed robot drawn with probability proportional to its delay, the place
  and moment of its first blocking encounter, and the robots whose plans pass within PLACE_REACH of that place,
  nearest that moment first (the robots crowding one aisle mouth, whoever blocks whom).
- ``random``: delayed robots drawn with probability proportional to their delay.

The group's order (the order it is planned again in): the seed robot first, then for ``blocked`` the others in
the order they were last planned in (the delayed robot gets its best motion, the rest yield to it as before),
for ``place`` in a random order; ``random`` draws the whole order. Randomness comes only from the numpy
Generator the search passes in (seeded by a constant): the same input gives the same groups. Pure choice:
nothing here changes the traffic.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import shapely

from planner.fleet.scheduler import FleetScheduler, Motion
from planner.fleet.traffic import Traffic
from planner.geometry import Point2
from planner.plan import Conflict, RobotPlan

#: Robots delayed less than this [s] over their lower bound are not worth a group.
MIN_DELAY = 0.05
#: The place kind takes robots whose plans pass within this distance [m] of the chosen encounter.
PLACE_REACH = 3.0
#: Largest blocked group (the delayed robot and the robots its fastest lone motion runs into).
BLOCKED_GROUP = 8


class FleetView:
    """What the neighbourhoods read of the local search's state: the plans, delays and, per delayed robot, the
    encounters of its fastest lone motion with the traffic (cached until the traffic changes: forget)."""

    def __init__(self, scheduler: FleetScheduler, traffic: Traffic, plans: dict[str, RobotPlan],
                 lower: dict[str, float], fastest: dict[str, Motion], order: Sequence[str]):
        self.scheduler = scheduler
        self.order = list(order)
        """The order in which the current motions were last planned (the local search keeps it up to date)."""
        self.traffic = traffic
        self.plans = plans
        self.lower = lower
        self.fastest = fastest
        self._encounters: dict[str, list[Conflict]] = {}

    def delays(self) -> dict[str, float]:
        """Each delayed robot's travel time over its lower bound [s] (more than MIN_DELAY), in world order."""
        out = {}
        for rid in self.scheduler.ids:
            d = self.plans[rid].times[-1] - self.lower[rid]
            if d > MIN_DELAY:
                out[rid] = float(d)
        return out

    def encounters(self, rid: str) -> list[Conflict]:
        """Conflicts of rid's fastest lone motion with the other robots in the traffic, earliest first."""
        if rid not in self._encounters:
            found = self.traffic.conflicts(self.scheduler.robot_plan(rid, self.fastest[rid]))
            self._encounters[rid] = [c for c in found if c.robot_a != c.robot_b]
        return self._encounters[rid]

    def blockers(self, rid: str) -> list[str]:
        """The robots rid's fastest lone motion runs into, earliest first, each once."""
        out: list[str] = []
        for c in self.encounters(rid):
            other = c.robot_b if c.robot_a == rid else c.robot_a
            if other != rid and other not in out:
                out.append(other)
        return out

    def forget(self) -> None:
        """The traffic changed: every cached encounter is stale."""
        self._encounters.clear()


def weighted_pick(rng: np.random.Generator, items: Sequence[str], weights: Sequence[float]) -> str:
    """One item drawn with probability proportional to its weight."""
    w = np.asarray(weights, dtype=float)
    return items[int(rng.choice(len(items), p=w / w.sum()))]


def shuffled_after_first(rng: np.random.Generator, group: Sequence[str]) -> list[str]:
    """The group's first robot, then the others in a random order."""
    rest = list(group[1:])
    return [group[0]] + [rest[k] for k in rng.permutation(len(rest))]


def blocked(view: FleetView, rng: np.random.Generator, size: int, tabu: set[str]) -> list[str] | None:
    """The blocked kind (see the module docstring; its size is BLOCKED_GROUP, not size, and it draws nothing
    from rng); tabu: the seed robots used since it was last emptied (the search empties it when the fleet
    changes)."""
    delays = view.delays()
    if not delays:
        return None
    fresh = [r for r in delays if r not in tabu]
    if not fresh:
        tabu.clear()
        fresh = list(delays)
    seed = max(fresh, key=lambda r: delays[r])  # ties: world order (max keeps the first)
    tabu.add(seed)
    group = [seed]
    for other in view.blockers(seed):
        if len(group) >= BLOCKED_GROUP:
            break
        group.append(other)
    rank = {r: k for k, r in enumerate(view.order)}
    return [seed] + sorted(group[1:], key=lambda r: rank[r])


def place(view: FleetView, rng: np.random.Generator, size: int, tabu: set[str]) -> list[str] | None:
    """The place kind (see the module docstring)."""
    delays = view.delays()
    if not delays:
        return None
    ids = list(delays)
    seed = weighted_pick(rng, ids, [delays[r] for r in ids])
    found = view.encounters(seed)
    if not found:
        return [seed]
    where, when = found[0].place, found[0].time
    near = passing(view.plans, where, PLACE_REACH)
    near.pop(seed, None)
    close = sorted(near, key=lambda r: (abs(near[r] - when), r))
    return shuffled_after_first(rng, [seed] + close[:size - 1])


def random_kind(view: FleetView, rng: np.random.Generator, size: int, tabu: set[str]) -> list[str] | None:
    """The random kind (see the module docstring)."""
    delays = view.delays()
    if not delays:
        return None
    ids = list(delays)
    w = np.asarray([delays[r] for r in ids], dtype=float)
    k = min(size, len(ids))
    picked = rng.choice(len(ids), size=k, replace=False, p=w / w.sum())
    return [ids[int(i)] for i in picked]


def passing(plans: dict[str, RobotPlan], where: Point2, reach: float) -> dict[str, float]:
    """The robots whose plans pass within reach [m] of where, each with the moment [s] it is nearest there: at
    the point of its path nearest where (by arc length, linearly in time along the piece; a stay there: its
    first moment). A robot that never moves is there from 0 s.

    >>> a = RobotPlan("a", ((0.0, 0.0), (4.0, 0.0), (4.0, 0.0), (10.0, 0.0)), (0.0, 4.0, 6.0, 12.0), 10.0)
    >>> passing({"a": a}, (2.0, 1.0), 2.0), passing({"a": a}, (4.0, 1.0), 2.0), passing({"a": a}, (7.0, 1.0), 2.0)
    ({'a': 2.0}, {'a': 4.0}, {'a': 9.0})
    >>> passing({"a": a}, (2.0, 1.0), 0.5)
    {}
    """
    point = shapely.Point(where)
    out = {}
    for rid, plan in plans.items():
        if len(plan.path) < 2:
            if shapely.distance(shapely.Point(plan.path[0]), point) <= reach:
                out[rid] = 0.0
            continue
        line = shapely.LineString(plan.path)
        if shapely.distance(line, point) > reach:
            continue
        s = float(shapely.line_locate_point(line, point))
        steps = np.hypot(*np.diff(np.asarray(plan.path, dtype=float), axis=0).T)
        arc = np.concatenate([[0.0], np.cumsum(steps)])
        k = int(np.searchsorted(arc, s, side="left"))  # the first point at arc length s or beyond
        if k == 0:
            out[rid] = float(plan.times[0])
        else:
            k = min(k, len(arc) - 1)
            f = min(max((s - arc[k - 1]) / max(arc[k] - arc[k - 1], 1e-12), 0.0), 1.0)
            out[rid] = float(plan.times[k - 1] + f * (plan.times[k] - plan.times[k - 1]))
    return out


Kind = Callable[[FleetView, np.random.Generator, int, set[str]], "list[str] | None"]

#: The neighbourhood kinds, by name (the local search's adaptive choice weighs each).
KINDS: dict[str, Kind] = {"blocked": blocked, "place": place, "random": random_kind}
