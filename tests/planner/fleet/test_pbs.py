"""Priority-based search: the search on a hand-checkable pair, a seeded fleet no order of the prioritised pass
separates (checked exactly and by independent sampling) with its negative controls, determinism, the setting."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from planner.errors import WorldError
from planner.fleet import UnresolvableConflictError, pbs, plan_fleet
from planner.fleet.conflicts import find_conflicts
from planner.fleet.pbs import PrioritySearch
from planner.fleet.schedule import ScheduleSettings, schedule_settings
from planner.fleet.scheduler import FleetScheduler, Motion
from planner.geometry import path_clearance, wall_clearance
from planner.scenarios import warehouse
from planner.world import world_from_dict

#: A seeded fleet that both passes of the prioritised pass (12 orders) fail to separate and the search does.
HARD = (80, 1)


def with_schedule(world, **schedule):
    return replace(world, schedule={**dict(world.schedule), **schedule})


# ----------------------------------------------------------------------------------------------------------------
# The search itself, on two robots crossing at (5, 5) at t = 5 s


def crossing():
    world = world_from_dict({"name": "cross", "bounds": [0, 0, 10, 10], "obstacles": [], "robots": [
        {"id": "a", "start": [0.5, 5], "goal": [9.5, 5]}, {"id": "b", "start": [5, 0.5], "goal": [5, 9.5]}]})
    scheduler = FleetScheduler(world, ScheduleSettings())
    base = {"a": Motion.straight([(0.5, 5), (9.5, 5)]), "b": Motion.straight([(5, 0.5), (5, 9.5)])}
    return scheduler, base


def test_the_search_branches_on_the_one_conflict_and_takes_the_cheaper_child():
    scheduler, base = crossing()
    search = PrioritySearch(scheduler, base, {}, ["a", "b"], dict(base), [])
    node = search.run(10)
    # the root (one crossing conflict) and both children: a before b (b waits) and b before a (a waits); equal
    # sums of travel times (the same wait, 0.7 sqrt(2) s), so the tie goes to fewer conflicts, then the first made
    assert search.nodes == 3
    assert not node.conflicts and list(node.above.edges) == [("a", "b")]
    motions = search.motions_of(node)
    assert motions["a"] == base["a"]
    wait = sum(motions["b"].waits)
    assert 0.7 * math.sqrt(2) <= wait <= 0.7 * math.sqrt(2) + 0.001
    plans = [scheduler.robot_plan(r, m) for r, m in motions.items()]
    assert find_conflicts(plans, 0.3, 0.1) == []
    assert node.cost == pytest.approx(20.0 + wait)


@pytest.mark.parametrize("later_yields, edge, waits", [(True, ("a", "b"), "b"), (False, ("b", "a"), "a")])
def test_a_lazy_search_makes_only_the_child_it_dives_into(later_yields, edge, waits):
    # the group's order is a, b: the robot later (b) or earlier (a) in it yields, the other child is never made
    scheduler, base = crossing()
    search = PrioritySearch(scheduler, base, {}, ["a", "b"], dict(base), [])
    node = search.run(10, later_yields=later_yields)
    assert search.nodes == 2
    assert not node.conflicts and list(node.above.edges) == [edge]
    motions = search.motions_of(node)
    other = "a" if waits == "b" else "b"
    assert motions[other] == base[other]
    assert 0.7 * math.sqrt(2) <= sum(motions[waits].waits) <= 0.7 * math.sqrt(2) + 0.001
    assert find_conflicts([scheduler.robot_plan(r, m) for r, m in motions.items()], 0.3, 0.1) == []


def test_the_search_prunes_a_child_whose_pair_closes_a_cycle_and_stops_at_its_budget():
    scheduler, base = crossing()
    search = PrioritySearch(scheduler, base, {}, ["a", "b"], dict(base), [])
    with pytest.raises(Exception) as err:
        search.run(1)  # the root only: its conflict stays
    assert type(err.value).__name__ == "SearchExhausted" and err.value.nodes == 1
    root = PrioritySearch(scheduler, base, {}, ["a", "b"], dict(base), [])._root()
    root.above.add_edge("b", "a")  # b already before a: a before b would close a cycle
    search2 = PrioritySearch(scheduler, base, {}, ["a", "b"], dict(base), [])
    assert search2._child(root, "a", "b") is None and search2.nodes == 0


def corridor():
    """Two robots that must pass each other in a corridor too narrow for it: no priority order separates them."""
    world = world_from_dict({"name": "corridor", "bounds": [0, 0, 10, 1.2], "obstacles": [], "robots": [
        {"id": "a", "start": [1, 0.6], "goal": [8, 0.6]}, {"id": "b", "start": [9, 0.6], "goal": [2, 0.6]}]})
    base = {"a": Motion.straight([(1, 0.6), (8, 0.6)]), "b": Motion.straight([(9, 0.6), (2, 0.6)])}
    return FleetScheduler(world, ScheduleSettings()), base


def test_a_search_that_makes_its_whole_tree_fails_alike_in_every_child_order():
    # the root's head-on conflict, and both children pruned (neither robot gets past the other): one child at a
    # time the search makes both and says it made the whole tree; the other orders make the same three nodes
    scheduler, base = corridor()
    failed = []
    for later in (False, True, None):
        search = PrioritySearch(scheduler, base, {}, ["a", "b"], dict(base), [])
        with pytest.raises(pbs.SearchExhausted) as err:
            search.run(10, later_yields=later)
        failed.append((err.value.nodes, err.value.pruned))
    assert failed == [(3, True), (3, True), (3, False)]  # both at once, an empty stack may be the budget's
    search = PrioritySearch(scheduler, base, {}, ["a", "b"], dict(base), [])
    with pytest.raises(pbs.SearchExhausted) as err:
        search.run(2, later_yields=False)  # the budget stops it before the second child: not the whole tree
    assert not err.value.pruned


def test_the_repair_does_not_search_again_a_tree_it_made_whole(monkeypatch):
    scheduler, base = corridor()
    runs = []
    run = PrioritySearch.run

    def counted(self, max_nodes, *, later_yields=None):
        runs.append((tuple(self.rank), tuple(self.start[r] for r in self.rank), later_yields))
        return run(self, max_nodes, later_yields=later_yields)

    monkeypatch.setattr(PrioritySearch, "run", counted)
    with pytest.raises(UnresolvableConflictError):
        pbs.repair(scheduler, base, ["a", "b"], {}, max_nodes=100)
    # each tree made whole at once, never again in another child order (a root keeping the starts is another tree)
    assert runs and all(later is False for *_, later in runs)
    assert len(set(runs)) == len(runs)


# ----------------------------------------------------------------------------------------------------------------
# A seeded fleet the prioritised pass cannot separate


@pytest.fixture(scope="module")
def hard_world():
    n, seed = HARD
    return warehouse(n, seed=seed)


@pytest.fixture(scope="module")
def hard_plan(hard_world):
    return plan_fleet(hard_world, algorithm="vg")


def test_a_fleet_no_priority_order_separates_is_separated_by_the_search(hard_world, hard_plan, sampled_gap):
    settings = schedule_settings(hard_world)
    m = hard_plan.metrics
    # both passes of the prioritised pass failed (each after max_orders orders at most, STOP_ON_REPEAT), so the
    # search ran
    assert 2 <= m["priority_orders_tried"] <= 2 * settings.max_orders
    assert 0 < m["priority_search_nodes"] <= settings.max_search_nodes
    allowed = settings.allowed_distance(hard_world.robot.radius)
    assert find_conflicts(hard_plan.robots, hard_world.robot.radius, settings.margin) == []
    assert sampled_gap(hard_plan.robots) >= allowed - 1e-6
    tasks = {t.id: t for t in hard_world.robots}
    for r in hard_plan.robots:
        assert r.path[0] == tasks[r.id].start and r.path[-1] == tasks[r.id].goal
        assert all(b >= a for a, b in zip(r.times, r.times[1:]))
    assert m["sum_ratio"] >= 1.0 - 1e-9


def test_without_the_search_or_with_a_budget_of_one_node_the_same_fleet_fails(hard_world):
    for nodes in (0, 1):
        with pytest.raises(UnresolvableConflictError) as err:
            plan_fleet(with_schedule(hard_world, max_search_nodes=nodes), algorithm="vg")
        assert len(err.value.robots) == 2


def test_the_searches_for_one_robot_set_aside_stop_at_their_own_budget(hard_world, monkeypatch):
    # the pass sets r57, r25, r78, r15, r70 aside; r57's group (6 robots) separates after 5 nodes. With two
    # nodes per robot set aside its first search makes the root and one child and stops, and the fleet fails
    # on r57, far from the budget over all groups (schedule.max_search_nodes, 500)
    monkeypatch.setattr(pbs, "NODES_PER_ASIDE", 2)
    with pytest.raises(UnresolvableConflictError) as err:
        plan_fleet(with_schedule(hard_world, search_restarts=0), algorithm="vg")
    assert err.value.robots[0] == "r57"
    assert "(after 12 priority orders and 2 priority search nodes, 2 of them for r57, a group of 6)" in str(err.value)


def test_a_group_search_stops_at_its_nodes_per_robot(hard_world, hard_plan, monkeypatch):
    # by default every group separates (40 nodes in all: 5, 5, 11, 10, 9); with one node per group robot r57's
    # and r25's groups still separate (5 nodes each), r78's and r15's after searching again keeping their starts
    # (39 and 25), and r70's group of 7 fails: each of its searches stops at 7 nodes, three child orders
    # (earlier yields, later yields, both at once) twice (the second keeping its starts): 6 x 7 = 42 nodes
    assert hard_plan.metrics["priority_search_nodes"] == 40
    monkeypatch.setattr(pbs, "NODES_PER_ROBOT", 1)
    with pytest.raises(UnresolvableConflictError) as err:
        plan_fleet(with_schedule(hard_world, search_restarts=0), algorithm="vg")
    assert err.value.robots[0] == "r70"
    assert ("(after 12 priority orders and 116 priority search nodes, 42 of them for r70, a group of 7)"
            in str(err.value))


def test_a_failed_search_starts_again_with_the_robots_it_failed_on_first(hard_world, monkeypatch):
    # two nodes per robot set aside: every attempt fails (the first on r57, see above); each restart runs the
    # repair on the order before with the two robots named moved to the front, after those of earlier failures
    monkeypatch.setattr(pbs, "NODES_PER_ASIDE", 2)
    attempts = []
    repair = pbs.repair

    def recorded(scheduler, base, order, fastest, **kw):
        attempts.append([list(order), None, 0])
        try:
            return repair(scheduler, base, order, fastest, **kw)
        except UnresolvableConflictError as exc:
            attempts[-1][1:] = [exc.robots, exc.search_nodes]
            raise

    monkeypatch.setattr(pbs, "repair", recorded)
    with pytest.raises(UnresolvableConflictError) as err:
        plan_fleet(hard_world, algorithm="vg")
    restarts = ScheduleSettings().search_restarts
    assert len(attempts) == restarts + 1 and attempts[0][1][0] == "r57"
    front: list[str] = []
    for (order, failed, _), (after, *_) in zip(attempts, attempts[1:]):
        front += [r for r in failed if r not in front]
        assert after == front + [r for r in attempts[0][0] if r not in front]
        assert after != order
    assert err.value.robots == attempts[-1][1]
    assert err.value.search_nodes == sum(nodes for *_, nodes in attempts) > attempts[-1][2]
    assert str(err.value).endswith(f", then {restarts} restarts of the search with the robots it failed on first "
                                   f"({err.value.search_nodes} nodes in all)")
    # without restarts the first failure stands, as it was
    attempts.clear()
    with pytest.raises(UnresolvableConflictError) as first:
        plan_fleet(with_schedule(hard_world, search_restarts=0), algorithm="vg")
    assert len(attempts) == 1 and first.value.robots == attempts[0][1] and "restart" not in str(first.value)


#: A seeded fleet, planned with OCA at D_s = the tracking margin (0.05 m), whose first priority search fails and
#: whose first restart separates it (of the 100-robot halls at that D_s, seeds 0-19, 9 fail without restarts).
RESTARTED = (90, 0)


@pytest.fixture(scope="module")
def restarted_world():
    n, seed = RESTARTED
    return warehouse(n, seed=seed, algorithm="oca").with_planner(safety_distance=0.05)


def test_a_fleet_the_first_search_fails_on_is_separated_by_a_restart(restarted_world, sampled_gap):
    world = restarted_world
    plan = plan_fleet(world)
    m = plan.metrics
    assert m["priority_search_restarts"] == 1 and m["priority_search_nodes"] > 0
    settings = schedule_settings(world)
    allowed = settings.allowed_distance(world.robot.radius)
    assert find_conflicts(plan.robots, world.robot.radius, settings.margin) == []
    assert sampled_gap(plan.robots) >= allowed - 1e-6
    tasks = {t.id: t for t in world.robots}
    assert all(r.path[0] == tasks[r.id].start and r.path[-1] == tasks[r.id].goal for r in plan.robots)
    # the restart keeps the physical margin: every final path >= radius + 0.05 m from racks and walls
    polygons = world.obstacle_polygons()
    keep = world.robot.radius + world.robot.tracking_margin - 1e-6
    for r in plan.robots:
        assert min(path_clearance(r.path, polygons), wall_clearance(r.path, world.bounds)) >= keep, r.id
    # control: without restarts the same fleet cannot be separated
    with pytest.raises(UnresolvableConflictError) as err:
        plan_fleet(with_schedule(world, search_restarts=0))
    assert "restart" not in str(err.value) and err.value.search_nodes > 0


def test_the_restarts_stop_when_a_failure_names_only_robots_already_first():
    front = pbs.restarted_front([], ("b", "c"))
    assert front == ["b", "c"]  # the next attempt's order: b, c, then the rest as given
    assert pbs.restarted_front(front, ("c", "b")) is None  # the next attempt would be the last one again
    assert pbs.restarted_front(front, ("a", "c")) == ["b", "c", "a"]


def test_a_fleet_the_first_search_separates_reports_no_restart(hard_plan):
    assert hard_plan.metrics["priority_search_restarts"] == 0


def test_the_search_gives_the_same_plan_twice(hard_world, hard_plan):
    again = plan_fleet(hard_world, algorithm="vg")
    assert [(r.id, r.path, r.times) for r in again.robots] == [(r.id, r.path, r.times) for r in hard_plan.robots]
    assert again.metrics["priority_search_nodes"] == hard_plan.metrics["priority_search_nodes"]


# ----------------------------------------------------------------------------------------------------------------
# The setting


BAD_SETTINGS = [("max_search_nodes", value, f"must be an integer from 0 to 100000, got {shown}")
                for value, shown in ((-1, "-1"), (2.5, "2.5"), (100001, "100001"), (True, "true"))] + \
               [("search_restarts", value, f"must be an integer from 0 to 100, got {shown}")
                for value, shown in ((-1, "-1"), (1.5, "1.5"), (101, "101"), (False, "false"))]


@pytest.mark.parametrize("field, value, problem", BAD_SETTINGS)
def test_a_bad_node_budget_or_restart_count_names_the_field(field, value, problem):
    world = world_from_dict({"bounds": [0, 0, 4, 4], "obstacles": [], "robots": [
        {"id": "a", "start": [1, 1], "goal": [3, 3]}], "schedule": {field: value}})
    with pytest.raises(WorldError) as err:
        schedule_settings(world)
    assert str(err.value).endswith(f"schedule.{field}: {problem}")
    with pytest.raises(ValueError, match=f"^{field}: "):
        ScheduleSettings(**{field: value})


def test_the_search_settings_default_to_500_nodes_and_4_restarts_and_may_be_0():
    assert (ScheduleSettings().max_search_nodes, ScheduleSettings().search_restarts) == (500, 4)
    assert ScheduleSettings(max_search_nodes=0, search_restarts=0).search_restarts == 0
