"""The local search (adaptive large neighbourhood search): its neighbourhood kinds on a seeded fleet, a
conflict-free fleet (exact check and independent sampling) whose sum never rises, the same plan twice, the
weight rule, the polish sweeps (every robot no later, only the polished ones changed), and negative controls
(the acceptance rule taken away, a kind or a polish that changes the traffic)."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from planner import make_planner
from planner.fleet import plan_fleet
from planner.fleet.conflicts import find_conflicts
from planner.fleet.neighbourhoods import BLOCKED_GROUP, KINDS, MIN_DELAY, FleetView
from planner.fleet.schedule import ScheduleSettings, schedule_settings
from planner.fleet.scheduler import FleetScheduler, Motion
from planner.scenarios import warehouse
from planner.world import world_from_dict

search = importlib.import_module("planner.fleet.improve")  # the module (the package binds the name to the function)

#: A seeded fleet the local search improves (20 robots: a few seconds to plan).
FLEET = (20, 1)


class Fleet:
    """A seeded warehouse fleet up to the local search: the pass resolved, fresh for every call of start()."""

    def __init__(self, n: int, seed: int, iterations: int, sampled_gap, sweeps: int = 1):
        self.sampled_gap = sampled_gap
        self.world = warehouse(n, seed=seed)
        self.settings = ScheduleSettings(improve_iterations=iterations, polish_sweeps=sweeps)
        self.planner = make_planner(self.world, "vg")
        paths = {t.id: self.planner.plan(t.id, t.start, t.goal).path for t in self.world.robots}
        self.base = {rid: Motion.straight(p) for rid, p in paths.items()}

    def start(self):
        """A scheduler, the pass's result and the lower bounds, all fresh (the search changes the traffic)."""
        scheduler = FleetScheduler(self.world, self.settings, cspace=self.planner.cspace, graph=self.planner.graph)
        lone = {rid: scheduler.schedule(rid, m).duration for rid, m in self.base.items()}
        lower = scheduler.lower_bounds(self.base, lone)
        resolved = scheduler.resolve(self.base, list(scheduler.ids), lower.fastest)
        return scheduler, resolved, lower

    def total(self, scheduler, motions) -> float:
        return sum(scheduler.schedule(rid, m).duration for rid, m in motions.items())

    def check_separated(self, scheduler, motions) -> None:
        plans = [scheduler.robot_plan(rid, motions[rid]) for rid in scheduler.ids]
        allowed = scheduler.allowed
        assert find_conflicts(plans, self.world.robot.radius, self.settings.margin) == []
        assert self.sampled_gap(plans) >= allowed - 1e-6
        for plan, task in zip(plans, self.world.robots):
            assert plan.path[0] == task.start and plan.path[-1] == task.goal


@pytest.fixture(scope="module")
def fleet(sampled_gap):
    return Fleet(*FLEET, iterations=24, sampled_gap=sampled_gap)


@pytest.fixture(scope="module")
def searched(fleet):
    scheduler, resolved, lower = fleet.start()
    before = fleet.total(scheduler, resolved.motions)
    return scheduler, before, search.improve(scheduler, fleet.base, resolved, lower)


# ----------------------------------------------------------------------------------------------------------------
# The search on a seeded fleet


def test_the_search_keeps_the_fleet_separated_and_lowers_its_sum(fleet, searched):
    scheduler, before, improved = searched
    assert 0 < improved.improvements <= improved.iterations <= 24
    fleet.check_separated(scheduler, improved.motions)
    after = fleet.total(scheduler, improved.motions)
    assert after < before - 1.0  # it finds something on this fleet, and never raises the sum
    assert sorted(improved.order) == sorted(scheduler.ids)


def test_the_search_gives_the_same_plan_twice(fleet, searched):
    _, _, first = searched
    scheduler, resolved, lower = fleet.start()
    second = search.improve(scheduler, fleet.base, resolved, lower)
    assert second.motions == first.motions and second.order == first.order
    assert (second.iterations, second.improvements) == (first.iterations, first.improvements)


def test_another_seed_draws_other_groups_and_is_as_safe(fleet, searched, monkeypatch):
    # the control of the test above: the draws do depend on the generator's seed (so "the same plan twice" is
    # the seed's doing, not a search that draws nothing), and another seed's plan is as safe and never worse
    scheduler, before, first = searched
    monkeypatch.setattr(search, "LNS_SEED", 1)
    scheduler, resolved, lower = fleet.start()
    other = search.improve(scheduler, fleet.base, resolved, lower)
    assert other.motions != first.motions
    fleet.check_separated(scheduler, other.motions)
    assert fleet.total(scheduler, other.motions) < before


def test_each_kind_gives_distinct_robots_a_delayed_one_first(fleet):
    scheduler, resolved, lower = fleet.start()
    plans = {rid: scheduler.robot_plan(rid, resolved.motions[rid]) for rid in scheduler.ids}
    view = FleetView(scheduler, resolved.traffic, plans, lower.travel_time, lower.fastest, resolved.order)
    delays = view.delays()
    assert delays and all(d > MIN_DELAY for d in delays.values())
    rng = np.random.default_rng(0)
    for name in ("blocked", "place", "random"):
        tabu: set[str] = set()
        for size in (2, 4, 8):
            group = KINDS[name](view, rng, size, tabu)
            assert group and len(set(group)) == len(group) and group[0] in delays
            assert len(group) <= (BLOCKED_GROUP if name == "blocked" else size)
            if name == "random":
                assert set(group) <= set(delays)
    # blocked: the most delayed robot first (then the next, on the tabu list), with the robots it runs into
    tabu = set()
    first = KINDS["blocked"](view, rng, 8, tabu)
    worst = max(delays, key=lambda r: delays[r])
    assert first[0] == worst and set(first[1:]) == set(view.blockers(worst)[:BLOCKED_GROUP - 1])
    assert KINDS["blocked"](view, rng, 8, tabu)[0] != worst and tabu >= {worst}


def test_the_weight_rule():
    # a kept change: towards the gain per robot; a dropped one: decays
    assert search.reweighted(1.0, 10.0, 5) == pytest.approx(search.LNS_REACTION * 2.0 + (1 - search.LNS_REACTION))
    assert search.reweighted(1.0, 0.0, 5) == pytest.approx(1 - search.LNS_DECAY)


# ----------------------------------------------------------------------------------------------------------------
# The polish sweeps

#: A seeded fleet the pass (in world order, without the groups after it: improve_iterations 0) leaves robots to
#: polish, in more than one sweep.
POLISH_FLEET = (40, 3)


@pytest.fixture(scope="module")
def polish_fleet(sampled_gap):
    return Fleet(*POLISH_FLEET, iterations=0, sampled_gap=sampled_gap, sweeps=4)


def arrivals(scheduler, motions) -> dict[str, float]:
    return {rid: scheduler.schedule(rid, m).duration for rid, m in motions.items()}


def test_a_polish_moves_each_robot_alone_and_only_ever_earlier(polish_fleet, caplog):
    caplog.set_level("INFO", logger="planner.fleet.improve")
    scheduler, resolved, lower = polish_fleet.start()
    before = arrivals(scheduler, resolved.motions)
    polished = search.improve(scheduler, polish_fleet.base, resolved, lower)
    after = arrivals(scheduler, polished.motions)
    changed = {rid for rid in before if polished.motions[rid] != resolved.motions[rid]}
    assert polished.iterations == polished.improvements == 0 and polished.polished >= len(changed) >= 2
    assert all(after[rid] < before[rid] - search.LNS_MIN_GAIN for rid in changed)  # the polished: earlier
    assert all(after[rid] == before[rid] for rid in before if rid not in changed)  # the others: untouched
    logged = [r for r in caplog.records if r.msg.startswith("polish:")]
    assert len(logged) == polished.polished and {r.args[0] for r in logged} == changed
    polish_fleet.check_separated(scheduler, polished.motions)
    # the sweeps end when one improves no robot, or at the budget
    sweeps = [r.args[1] for r in caplog.records if r.msg.startswith("polish sweep")]
    assert len(sweeps) == polished.sweeps and sum(sweeps) == polished.polished and sweeps[0] >= 1
    assert 0 not in sweeps[:-1] and (sweeps[-1] == 0 or polished.sweeps == 4)


def test_without_polish_sweeps_the_search_leaves_the_fleet_as_it_is(polish_fleet, monkeypatch):
    monkeypatch.setattr(polish_fleet, "settings", ScheduleSettings(improve_iterations=0, polish_sweeps=0))
    scheduler, resolved, lower = polish_fleet.start()
    none = search.improve(scheduler, polish_fleet.base, resolved, lower)
    assert none.motions == resolved.motions and (none.sweeps, none.polished) == (0, 0)


# ----------------------------------------------------------------------------------------------------------------
# Negative controls: take a safeguard away, watch the checks catch it

PARKER = [{"id": "p", "start": [5, 5], "goal": [5, 1]}, {"id": "q", "start": [0.5, 1], "goal": [9.5, 1]}]


def parker_fleet():
    world = world_from_dict({"name": "hand", "bounds": [0, 0, 10, 6], "obstacles": [], "robots": PARKER})
    scheduler = FleetScheduler(world, schedule_settings(world))
    base = {"p": Motion.straight([(5, 5), (5, 1)]), "q": Motion.straight([(0.5, 1), (9.5, 1)])}
    lower = scheduler.lower_bounds(base, {r: scheduler.schedule(r, m).duration for r, m in base.items()})
    return scheduler, base, lower


def kept_changes(caplog) -> list[tuple[float, float]]:
    """(old sum, new sum) [s] of every change the search kept, from its log."""
    return [(float(r.args[2]), float(r.args[3])) for r in caplog.records
            if r.name == "planner.fleet.improve" and r.msg.startswith("local search")]


def test_without_the_acceptance_rule_the_sum_rises_and_the_check_sees_it(monkeypatch, caplog):
    # q first, p waits for it (q drives its 9 m in 10 s): the best order. p is delayed, so its groups are
    # tried (p first: p parks at 5 s and q must detour round it); the rule drops them, the plan stays
    caplog.set_level("INFO", logger="planner.fleet.improve")
    scheduler, base, lower = parker_fleet()
    good = scheduler.resolve(base, ["q", "p"])
    best = sum(scheduler.schedule(r, m).duration for r, m in good.motions.items())
    kept = search.improve(scheduler, base, good, lower)
    assert kept.improvements == 0 and kept.iterations >= 1 and kept_changes(caplog) == []
    assert sum(scheduler.schedule(r, m).duration for r, m in kept.motions.items()) == best
    # the rule taken away (any group that fits is kept): a kept change raises the sum, which the check sees
    caplog.clear()
    scheduler, base, lower = parker_fleet()
    monkeypatch.setattr(search, "LNS_MIN_GAIN", -1e9)
    worse = search.improve(scheduler, base, scheduler.resolve(base, ["q", "p"]), lower)
    changes = kept_changes(caplog)
    assert worse.improvements == len(changes) >= 1
    assert any(new > old + 1.0 for old, new in changes)


def test_every_kept_change_lowers_the_sum(fleet, caplog):
    caplog.set_level("INFO", logger="planner.fleet.improve")
    scheduler, resolved, lower = fleet.start()
    improved = search.improve(scheduler, fleet.base, resolved, lower)
    changes = kept_changes(caplog)
    assert len(changes) == improved.improvements >= 1
    assert all(new < old for old, new in changes)


def test_a_kind_that_changes_the_traffic_gives_conflicts_the_checks_catch(fleet, monkeypatch, sampled_gap):
    # sabotage: a blocked kind that also takes every robot out of the traffic (count nothing), so the group is
    # re-planned as if alone; the kept changes then run into the others, which both checks see
    def sabotaged(view, rng, size, tabu):
        view.traffic.count_only([])
        return KINDS["blocked"](view, rng, size, tabu)

    monkeypatch.setattr(search, "KINDS", {"blocked": sabotaged})
    scheduler, resolved, lower = fleet.start()
    bad = search.improve(scheduler, fleet.base, resolved, lower)
    assert bad.improvements >= 1
    assert_the_checks_catch(fleet, scheduler, bad.motions, sampled_gap)


def assert_the_checks_catch(fleet, scheduler, motions, sampled_gap) -> None:
    """The motions run into each other: the exact check and the sampler both see it, and so does the fleet's
    check."""
    plans = [scheduler.robot_plan(rid, motions[rid]) for rid in scheduler.ids]
    assert find_conflicts(plans, fleet.world.robot.radius, fleet.settings.margin)
    assert sampled_gap(plans) < scheduler.allowed - 0.05
    with pytest.raises(AssertionError):
        fleet.check_separated(scheduler, motions)


def test_a_polish_that_changes_the_traffic_gives_conflicts_the_checks_catch(polish_fleet, monkeypatch, sampled_gap):
    # sabotage: each robot polished as if alone (the traffic counts no other robot while it is re-planned); the
    # kept re-plans then run into the others, which both checks see
    replan = search._replan

    def sabotaged(scheduler, base, group, traffic, *args, **kwargs):
        traffic.count_only([])
        return replan(scheduler, base, group, traffic, *args, **kwargs)

    monkeypatch.setattr(search, "_replan", sabotaged)
    scheduler, resolved, lower = polish_fleet.start()
    bad = search.improve(scheduler, polish_fleet.base, resolved, lower)
    assert bad.polished >= 1
    assert_the_checks_catch(polish_fleet, scheduler, bad.motions, sampled_gap)


def polished_below_the_top_rung(caplog, world) -> tuple[int, list[str]]:
    """Plan world; how many robots the polish made earlier, and those whose route (but the legs that join its
    start and goal) comes closer to an obstacle than the planner's clearance (OCA: radius + D_s)."""
    caplog.clear()
    plan = plan_fleet(world)
    polished = {r.args[0] for r in caplog.records if r.msg.startswith("polish:")}
    assert len(polished) == plan.metrics["polished"]
    top = make_planner(world).cspace
    below = []
    for robot in plan.robots:
        if robot.id in polished:
            inner = [tuple(p) for p in robot.extras["waypoints"]][1:-1]  # the route (its path adds ramp points)
            if not (inner and all(top.point_free(p) for p in inner) and (len(inner) < 2 or top.path_free(inner))):
                below.append(robot.id)
    return len(polished), below


def test_the_polish_keeps_ocas_safety_distance(caplog, monkeypatch):
    # an OCA fleet: a robot polished for time is searched on the ladder's top rung alone, so its new route keeps
    # radius + D_s from every obstacle but on the legs that join a start or goal lying closer (the pass may use
    # the lower rungs where a robot cannot get past at all; the polish never does)
    caplog.set_level("INFO", logger="planner.fleet.improve")
    world = warehouse(50, seed=1, algorithm="oca")
    assert make_planner(world).cspace.clearance > world.robot.radius + world.robot.tracking_margin + 0.05
    polished, below = polished_below_the_top_rung(caplog, world)
    assert polished >= 3 and below == []
    # the control: polished as the groups are (unbounded, down the ladder where the top finds nothing in time),
    # a robot gives up D_s for time, and the check sees it
    replan = search._replan
    monkeypatch.setattr(search, "_replan", lambda *args, **kwargs: replan(*args, **{**kwargs, "top_rung": False}))
    polished, below = polished_below_the_top_rung(caplog, world)
    assert polished >= 3 and below
