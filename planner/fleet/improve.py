"""Local search on a conflict-free fleet: adaptive large neighbourhood search after MAPF-LNS (Li et al. 2021).

Each iteration picks a neighbourhood kind (planner.fleet.neighbourhoods: blocked, place, random) with
probability proportional to its weight and a group size from LNS_SIZES, takes the kind's group out of the
traffic (Traffic.hide) and re-plans it, in the group's order, against everyone else. The change is kept only
when the group's sum of travel times drops (so the fleet's does: the others are untouched) and every robot
fits; otherwise the old motions are put back (Traffic.show). The weights adapt as in MAPF-LNS's ALNS: a kept
change moves its kind's weight towards the gain per robot re-planned (LNS_REACTION), a dropped one decays it
(LNS_DECAY); a kind that gives a group already tried (same robots, same order: not tried again) decays too.

``schedule.improve_iterations`` groups are tried at most: an iteration count, not the clock, and every random
choice comes from one numpy Generator seeded by LNS_SEED, so the same input gives the same plan.

Then ``schedule.polish_sweeps`` sweeps of single-robot re-plans polish the fleet: every delayed robot (over its
lower bound by more than neighbourhoods.MIN_DELAY), most delayed first (ties in world order), is taken out and
planned again alone against every other robot, its search bounded by its arrival and on the ladder's top rung
alone (it never gives up OCA's safety distance for time), and kept when it arrives earlier; a sweep that improves
no robot ends them. On the generated 100-robot warehouses the groups above keep a few
changes in their 16 iterations while one sweep improves some 70 robots (the sum ratio 2.47 -> 2.21 on seed 1);
on the 50-robot ones, where the groups find more, a sweep still gains 0.4 to 2.3 %.

The search continues from the prioritised pass's state (planner.fleet.scheduler.Resolved: its traffic, with
every robot committed, and its safe-interval planners, whose window caches stay valid across hide and show).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from planner.fleet.neighbourhoods import KINDS, FleetView
from planner.fleet.scheduler import FleetScheduler, LowerBounds, Motion, Planners, Resolved, Stuck
from planner.fleet.traffic import Traffic
from planner.plan import RobotPlan

log = logging.getLogger(__name__)

#: Group sizes an iteration draws from (uniformly) for the place and random kinds: small groups are cheap and
#: fix one encounter, large ones reorder a crowded aisle (blocked takes as many as the encounters give, up to
#: neighbourhoods.BLOCKED_GROUP).
LNS_SIZES = (2, 4, 8)
#: A change is kept only when the sum of travel times drops by more than this [s].
LNS_MIN_GAIN = 1e-6
#: ALNS (reweighted): a kept change sets its kind's weight to LNS_REACTION x (gain [s] per robot) + (1 -
#: LNS_REACTION) x the old weight; a dropped one multiplies it by 1 - LNS_DECAY. MAPF-LNS reacts by 0.01 over
#: thousands of iterations; the budget here is tens, so the weights move faster.
LNS_REACTION = 0.1
LNS_DECAY = 0.05
#: Smallest weight a kind decays to (about 500 failures in a row from 1).
LNS_FLOOR = 1e-12
#: The kinds' starting weights. blocked gains most per search early on (the pass leaves its delayed robots
#: behind the robots planned before them); place and random find what blocked no longer does (blocked alone runs
#: out of new groups after some 60 iterations on the 50-robot warehouses), so they start low, not at 0, and take
#: over as blocked's weight decays (a group it gives that was tried already counts as a failure). On those
#: warehouses (seeds 0-4, mean sum ratio at 16 / 32 / 64 iterations): these weights 1.208 / 1.186 / 1.175;
#: 0.25 for place and random 1.224 / 1.199 / 1.177; all at 1 1.234 / 1.217 / 1.186; blocked alone 1.208 / 1.199.
LNS_WEIGHTS = {"blocked": 1.0, "place": 0.05, "random": 0.05}
#: Seed of the search's random choices (a constant: the same input gives the same plan).
LNS_SEED = 0
#: Draws per iteration of the budget before the search gives up finding a group not tried yet.
LNS_DRAWS = 8


@dataclass(frozen=True)
class Improved:
    """The local search's result: every robot's motion, the order in which the final motions were last planned
    (kept groups move to the end), the groups tried and the groups kept."""

    motions: dict[str, Motion]
    order: list[str]
    iterations: int
    improvements: int
    sweeps: int = 0
    """Polish sweeps run (schedule.polish_sweeps at most; fewer when one improved no robot)."""
    polished: int = 0
    """Robots the polish sweeps re-planned to arrive earlier (a robot improved in two sweeps counts twice)."""


class Replanned(NamedTuple):
    """A group planned again: its motions and plans (None when one did not fit or the budget was exceeded) and
    the traffic indices of the trajectories committed on the way (to hide again when the change is dropped)."""

    motions: dict[str, Motion] | None
    plans: dict[str, RobotPlan] | None
    added: list[int]


def improve(scheduler: FleetScheduler, base: dict[str, Motion], resolved: Resolved,
            lower: LowerBounds) -> Improved:
    """Large neighbourhood search on the conflict-free fleet resolved (continued in its traffic, which it
    changes), for scheduler.settings.improve_iterations groups at most, then scheduler.settings.polish_sweeps
    sweeps of single-robot re-plans (polish).

    base: each robot's planner path; lower: each robot's lower bound and fastest lone motion.
    """
    motions, order = dict(resolved.motions), list(resolved.order)
    plans = {rid: scheduler.robot_plan(rid, motions[rid]) for rid in scheduler.ids}
    traffic = resolved.traffic  # every robot committed; a group is hidden while it is re-planned
    slot = dict(resolved.slots) if resolved.slots is not None else {rid: k for k, rid in enumerate(traffic.ids)}
    # (without slots, each robot's last entry is its motion: a kept start comes first)
    view = FleetView(scheduler, traffic, plans, lower.travel_time, lower.fastest, order)
    rng = np.random.default_rng(LNS_SEED)
    kinds = list(KINDS)
    weights = np.asarray([LNS_WEIGHTS.get(k, 1.0) for k in kinds], dtype=float)
    tabu: set[str] = set()
    tried: set[tuple[str, ...]] = set()
    iterations = improvements = 0
    for _ in range(scheduler.settings.improve_iterations * LNS_DRAWS):
        if iterations >= scheduler.settings.improve_iterations:
            break
        k = int(rng.choice(len(kinds), p=weights / weights.sum()))
        size = int(rng.choice(LNS_SIZES))
        group = KINDS[kinds[k]](view, rng, size, tabu)
        if group is None:
            break  # no robot is delayed
        if tuple(group) in tried:
            weights[k] = reweighted(weights[k], 0.0, len(group))  # nothing new from this kind: as a failure
            continue
        tried.add(tuple(group))
        iterations += 1
        old_sum = sum(plans[r].times[-1] for r in group)
        old = [slot[r] for r in group]
        traffic.hide(old)
        new = _replan(scheduler, base, group, traffic, resolved.planners, lower, old_sum - LNS_MIN_GAIN)
        if new.motions is None or new.plans is None:
            traffic.retire(new.added)  # for good: the searches leave them out
            traffic.show(old)
            weights[k] = reweighted(weights[k], 0.0, len(group))
            continue
        new_sum = sum(p.times[-1] for p in new.plans.values())
        log.info("local search (%s): %s re-planned, sum %.2f s -> %.2f s", kinds[k], group, old_sum, new_sum)
        weights[k] = reweighted(weights[k], old_sum - new_sum, len(group))
        traffic.retire(old)
        motions.update(new.motions)
        plans.update(new.plans)
        slot.update(zip(group, new.added))
        order = [r for r in order if r not in group] + list(group)
        view.order = order
        view.forget()
        tabu.clear()
        improvements += 1
    sweeps = polished = 0
    while sweeps < scheduler.settings.polish_sweeps:
        sweeps += 1
        kept = 0
        for rid in sorted(view.delays(), key=lambda r: -(plans[r].times[-1] - lower.travel_time[r])):
            old_arrival = plans[rid].times[-1]
            traffic.hide([slot[rid]])
            new = _replan(scheduler, base, [rid], traffic, resolved.planners, lower, old_arrival - LNS_MIN_GAIN,
                          top_rung=True)
            if new.motions is None or new.plans is None:
                traffic.retire(new.added)
                traffic.show([slot[rid]])
                continue
            log.info("polish: %s re-planned, %.2f s -> %.2f s", rid, old_arrival, new.plans[rid].times[-1])
            traffic.retire([slot[rid]])
            motions.update(new.motions)
            plans.update(new.plans)
            slot[rid] = new.added[0]
            order = [r for r in order if r != rid] + [rid]
            kept += 1
        polished += kept
        log.info("polish sweep %d: %d robots earlier", sweeps, kept)
        if not kept:
            break
    return Improved(motions=motions, order=order, iterations=iterations, improvements=improvements,
                    sweeps=sweeps, polished=polished)


def reweighted(weight: float, gain: float, size: int) -> float:
    """A kind's ALNS weight after one of its groups of size robots: gain [s] > 0 (kept) moves it towards the
    gain per robot, LNS_REACTION of the way; otherwise (dropped) it decays by LNS_DECAY (MAPF-LNS's rule).

    A weight never decays below LNS_FLOOR (so the weights never all underflow to 0, whatever the budget).

    >>> reweighted(1.0, 20.0, 4), reweighted(1.0, 0.0, 4), reweighted(LNS_FLOOR, 0.0, 4) == LNS_FLOOR
    (1.4, 0.95, True)
    """
    if gain > 0.0:
        return float(LNS_REACTION * gain / size + (1.0 - LNS_REACTION) * weight)
    return float(max((1.0 - LNS_DECAY) * weight, LNS_FLOOR))


def _replan(scheduler: FleetScheduler, base: dict[str, Motion], group: Sequence[str], traffic: Traffic,
            planners: Planners, lower: LowerBounds, budget: float, *, top_rung: bool = False) -> Replanned:
    """The group (hidden in traffic) planned one by one, in the given order, against every other robot and
    committed. Fails when one does not fit or the group's sum of travel times cannot stay under budget [s]:
    each robot may arrive no later than what the budget leaves after the robots planned so far and the lower
    bounds [s] of the rest.

    Where the scheduler searches one roadmap (VG, CA: its clearance ladder has one rung) that limit bounds the
    search itself, which then gives up early. Where it has lower rungs (OCA), the search runs unbounded and the
    limit is checked after: a bounded search that finds nothing in time on a rung goes down to the next, less
    clearance, and so a group re-planned for time alone would give up OCA's safety distance where no other robot
    asks for it (the pass searches lower rungs only where a robot cannot get past at all). top_rung (the polish):
    bounded on the ladder's top rung alone, which never gives up clearance for time and spares the unbounded
    searches (generated OCA 100, seed 0, under load: 133 s of CPU unbounded, 117 s bounded)."""
    lower_bounds = lower.travel_time
    motions: dict[str, Motion] = {}
    out: dict[str, RobotPlan] = {}
    added: list[int] = []
    bounded = top_rung or len(scheduler.ladder()) == 1
    for k, rid in enumerate(group):
        left = budget - sum(p.times[-1] for p in out.values()) - sum(lower_bounds[r] for r in group[k + 1:])
        if left < lower_bounds[rid]:
            return Replanned(None, None, added)
        try:
            motions[rid] = scheduler.fit(rid, base[rid], traffic, planners, max_arrival=left if bounded else math.inf,
                                         fastest=lower.fastest[rid], rungs=1 if top_rung else None)
        except Stuck:
            return Replanned(None, None, added)
        out[rid] = scheduler.robot_plan(rid, motions[rid])
        if out[rid].times[-1] > left:
            return Replanned(None, None, added)
        added.append(traffic.add(out[rid]))
    return Replanned(motions, out, added)
