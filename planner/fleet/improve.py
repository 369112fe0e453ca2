"""Local search on a conflict-free fleet: large neighbourhood search after MAPF-LNS (Li et al. 2021).

Each iteration takes the robot with the largest delay over its lower bound (not yet tried with the same group)
and the committed robots its fastest lone motion runs into (up to LNS_GROUP in all, the earliest encounters
first), takes them out of the traffic (Traffic.hide) and re-plans that group against everyone else: the
delayed robot first, then the others in their current order. The change is kept only when the group's sum of
travel times drops (so the fleet's does: the others are untouched) and every robot fits; otherwise the old
motions are put back (Traffic.show). ``schedule.improve_iterations`` groups are tried at most: an iteration
count, not the clock, so the same input gives the same plan.

The search continues from the prioritised pass's state (planner.fleet.scheduler.Resolved: its traffic, with
every robot committed, and its safe-interval planners, whose window caches stay valid across hide and show).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from planner.fleet.scheduler import FleetScheduler, LowerBounds, Motion, Planners, Resolved, Stuck
from planner.fleet.traffic import Traffic
from planner.plan import RobotPlan

log = logging.getLogger(__name__)

#: Robots re-planned together (the delayed one and those its lone motion runs into).
LNS_GROUP = 6
#: Robots delayed less than this [s] over their lower bound are not worth a group.
LNS_MIN_DELAY = 0.05
#: A change is kept only when the sum of travel times drops by more than this [s].
LNS_MIN_GAIN = 1e-6


@dataclass(frozen=True)
class Improved:
    """The local search's result: every robot's motion, the order in which the final motions were last planned
    (kept groups move to the end), the groups tried and the groups kept."""

    motions: dict[str, Motion]
    order: list[str]
    iterations: int
    improvements: int


class Replanned(NamedTuple):
    """A group planned again: its motions and plans (None when one did not fit or the budget was exceeded) and
    the traffic indices of the trajectories committed on the way (to hide again when the change is dropped)."""

    motions: dict[str, Motion] | None
    plans: dict[str, RobotPlan] | None
    added: list[int]


def improve(scheduler: FleetScheduler, base: dict[str, Motion], resolved: Resolved,
            lower: LowerBounds) -> Improved:
    """Large neighbourhood search on the conflict-free fleet resolved (continued in its traffic, which it
    changes), for scheduler.settings.improve_iterations groups at most.

    base: each robot's planner path; lower: each robot's lower bound and fastest lone motion.
    """
    motions, order = dict(resolved.motions), list(resolved.order)
    plans = {rid: scheduler.robot_plan(rid, motions[rid]) for rid in scheduler.ids}
    index = {rid: k for k, rid in enumerate(scheduler.ids)}
    traffic = resolved.traffic  # every robot committed; a group is hidden while it is re-planned
    slot = dict(resolved.slots) if resolved.slots is not None else {rid: k for k, rid in enumerate(traffic.ids)}
    # (without slots, each robot's last entry is its motion: a kept start comes first)
    lower_bounds = lower.travel_time
    tried: set[tuple[str, frozenset[str]]] = set()
    iterations = improvements = 0
    for _ in range(scheduler.settings.improve_iterations):
        delays = sorted((-(plans[r].times[-1] - lower_bounds[r]), index[r], r) for r in scheduler.ids)
        group = None
        for neg, _, rid in delays:
            if -neg <= LNS_MIN_DELAY:
                break
            group = neighbourhood(scheduler, rid, lower.fastest[rid], traffic, order)
            if (rid, frozenset(group)) not in tried:
                break
            group = None
        if group is None:
            break
        tried.add((group[0], frozenset(group)))
        iterations += 1
        old_sum = sum(plans[r].times[-1] for r in group)
        old = [slot[r] for r in group]
        traffic.hide(old)
        new = _replan(scheduler, base, group, traffic, resolved.planners, lower, old_sum - LNS_MIN_GAIN)
        if new.motions is None or new.plans is None:
            traffic.retire(new.added)  # for good: the searches leave them out
            traffic.show(old)
            continue
        new_sum = sum(p.times[-1] for p in new.plans.values())
        log.info("local search: %s re-planned, sum %.2f s -> %.2f s", group, old_sum, new_sum)
        traffic.retire(old)
        motions.update(new.motions)
        plans.update(new.plans)
        slot.update(zip(group, new.added))
        order = [r for r in order if r not in group] + list(group)
        improvements += 1
    return Improved(motions=motions, order=order, iterations=iterations, improvements=improvements)


def neighbourhood(scheduler: FleetScheduler, rid: str, lone: Motion, traffic: Traffic,
                  order: Sequence[str]) -> list[str]:
    """rid and the robots its fastest lone motion (lone) runs into (earliest first), up to LNS_GROUP robots;
    the others in their current order."""
    group = [rid]
    for c in traffic.conflicts(scheduler.robot_plan(rid, lone)):
        other = c.robot_b if c.robot_a == rid else c.robot_a
        if c.robot_a == c.robot_b or other in group:
            continue  # its own committed trajectory
        group.append(other)
        if len(group) >= LNS_GROUP:
            break
    rank = {r: k for k, r in enumerate(order)}
    return [rid] + sorted(group[1:], key=lambda r: rank[r])


def _replan(scheduler: FleetScheduler, base: dict[str, Motion], group: Sequence[str], traffic: Traffic,
            planners: Planners, lower: LowerBounds, budget: float) -> Replanned:
    """The group (hidden in traffic) planned one by one, in the given order, against every other robot and
    committed. Fails when one does not fit or the group's sum of travel times cannot stay under budget [s]:
    each search is bounded by what the budget leaves after the robots planned so far and the lower bounds [s]
    of the rest."""
    lower_bounds = lower.travel_time
    motions: dict[str, Motion] = {}
    out: dict[str, RobotPlan] = {}
    added: list[int] = []
    for k, rid in enumerate(group):
        left = budget - sum(p.times[-1] for p in out.values()) - sum(lower_bounds[r] for r in group[k + 1:])
        if left < lower_bounds[rid]:
            return Replanned(None, None, added)
        try:
            motions[rid] = scheduler.fit(rid, base[rid], traffic, planners, max_arrival=left,
                                         fastest=lower.fastest[rid])
        except Stuck:
            return Replanned(None, None, added)
        out[rid] = scheduler.robot_plan(rid, motions[rid])
        if out[rid].times[-1] > left:
            return Replanned(None, None, added)
        added.append(traffic.add(out[rid]))
    return Replanned(motions, out, added)
