"""Fleet planning: hand-made cases with known answers, an unseparable fleet, and an independent sampling
checker run on every shipped world and on seeded warehouse fleets."""

from __future__ import annotations

import glob
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner import load_world, make_planner
from planner.fleet import UnresolvableConflictError, plan_fleet
from planner.fleet.conflicts import find_conflicts
from planner.fleet.improve import improve
from planner.fleet.order import precedence_order, priority_order
from planner.fleet.schedule import ScheduleSettings, schedule_settings
from planner.fleet.scheduler import FleetScheduler, Motion
from planner.fleet.traffic import Traffic
from planner.plan import fleet_plan_to_dict
from planner.scenarios import warehouse
from planner.world import world_from_dict

WORLDS = sorted(glob.glob(str(Path(__file__).resolve().parents[3] / "worlds" / "*.json")))
assert len(WORLDS) >= 10, "the shipped worlds were not found: tests over them would silently vanish"


def sampled_violations(robots, allowed: float, dt: float = 0.01) -> tuple[float, list[tuple[str, str, float, float]]]:
    """Independent check: every pair at every dt [s] from 0 until all are parked (+1 s), parked at start before
    the first time and at the goal after the last. Returns (smallest distance, pairs closer than allowed)."""
    end = max(r.times[-1] for r in robots) + 1.0
    t = np.arange(0.0, end + dt, dt)
    pos = np.stack([np.stack([np.interp(t, r.times, [p[0] for p in r.path]),
                              np.interp(t, r.times, [p[1] for p in r.path])], axis=1) for r in robots])
    smallest, bad = math.inf, []
    for i in range(len(robots)):
        d = np.linalg.norm(pos[i + 1:] - pos[i][None], axis=2)
        if d.size:
            smallest = min(smallest, float(d.min()))
            for k, j in enumerate(range(i + 1, len(robots))):
                close = np.nonzero(d[k] < allowed - 1e-6)[0]
                if len(close):
                    bad.append((robots[i].id, robots[j].id, float(t[close[0]]), float(d[k].min())))
    return smallest, bad


def assert_separated(plan, world):
    allowed = schedule_settings(world).allowed_distance(world.robot.radius)
    smallest, bad = sampled_violations(plan.robots, allowed)
    assert not bad, bad[:5]
    assert smallest >= allowed - 1e-6
    assert find_conflicts(plan.robots, world.robot.radius, schedule_settings(world).margin) == []
    for r in plan.robots:
        assert len(r.path) == len(r.times) and all(b >= a for a, b in zip(r.times, r.times[1:]))
        assert r.path[0] == next(t.start for t in world.robots if t.id == r.id)
        assert r.path[-1] == next(t.goal for t in world.robots if t.id == r.id)


def open_world(robots, bounds=(0, 0, 10, 10), obstacles=(), schedule=None):
    return world_from_dict({"name": "hand", "bounds": list(bounds), "obstacles": list(obstacles),
                            "robots": robots, "schedule": schedule or {}})


# ----------------------------------------------------------------------------------------------------------------
# Hand-made cases


CROSSING = [{"id": "a", "start": [0.5, 5], "goal": [9.5, 5]}, {"id": "b", "start": [5, 0.5], "goal": [5, 9.5]}]


def test_crossing_at_a_shared_vertex_exactly_one_waits_by_the_expected_amount():
    world = open_world(CROSSING)
    scheduler = FleetScheduler(world, ScheduleSettings())
    base = {"a": Motion.straight([(0.5, 5), (5, 5), (9.5, 5)]), "b": Motion.straight([(5, 0.5), (5, 5), (5, 9.5)])}
    lone = [scheduler.robot_plan(r, m) for r, m in base.items()]
    assert lone[0].times[-1] == lone[1].times[-1] == 10.0  # 9 m: 1 s up, 8 s cruise, 1 s down
    kinds = sorted(c.kind for c in find_conflicts(lone, 0.3, 0.1))
    assert kinds == ["crossing", "vertex"]  # both at (5, 5) at t = 5 s: the paper's rule sees it too
    resolved = scheduler.resolve(base, ["a", "b"])
    assert resolved.orders_tried == 1 and resolved.order == ["a", "b"]
    motions = resolved.motions
    assert motions["a"].waits == (0.0, 0.0, 0.0)
    # both cruise at 1 m/s through (5, 5): b, delayed by w, passes at w / sqrt(2) m: w = 0.7 sqrt(2) s
    # (0.7 m = 2 x radius 0.3 m + the default margin 0.1 m)
    expected = 0.7 * math.sqrt(2)
    wb = motions["b"].waits
    assert wb[1:] == (0.0, 0.0) and expected <= wb[0] <= expected + 0.001
    # the same through the public entry point (straight VG paths, no shared waypoint)
    plan = plan_fleet(world, algorithm="vg")
    assert plan.robot("a").extras["waiting_s"] == 0.0
    assert expected <= plan.robot("b").extras["waiting_s"] <= expected + 0.001
    assert plan.metrics["sum_of_travel_times_s"] == pytest.approx(20.0 + plan.robot("b").extras["waiting_s"])
    assert plan.metrics["conflicts_found"] == 1 and plan.metrics["conflicts_resolved"] == 1
    assert_separated(plan, world)


def pocket_corridor(pocket_x: float | None):
    """A 0.7 m corridor (one robot wide) along y = 0..0.7, optionally with a 1.4 m x 1.8 m side pocket."""
    if pocket_x is None:
        obstacles = [{"id": "wall", "box": {"center": [6, 1.6], "size": [12, 1.8]}}]
    else:
        left, right = pocket_x - 0.7, pocket_x + 0.7  # the pocket's walls
        obstacles = [{"id": "left", "box": {"center": [left / 2, 1.6], "size": [left, 1.8]}},
                     {"id": "right", "box": {"center": [(12 + right) / 2, 1.6], "size": [12 - right, 1.8]}}]
    robots = [{"id": "a", "start": [0.5, 0.35], "goal": [11.5, 0.35]},
              {"id": "b", "start": [11.5, 0.35], "goal": [0.5, 0.35]}]
    return open_world(robots, bounds=(0, 0, 12, 2.5), obstacles=obstacles)


def test_head_on_swap_in_a_corridor_one_uses_the_side_pocket():
    world = pocket_corridor(9.0)
    plan = plan_fleet(world, algorithm="vg")
    a, b = plan.robot("a"), plan.robot("b")
    assert a.extras["waiting_s"] == 0.0 and not a.extras["corrected"] and a.times[-1] == 12.0  # 11 m alone
    assert b.extras["corrected"] and b.extras["correction"] == "sipp"
    deepest = max(p[1] for p in b.path)
    assert deepest >= 0.35 + 0.65  # fully out of the corridor while a passes
    assert all(8.3 + 0.3 - 1e-9 <= p[0] <= 9.7 - 0.3 + 1e-9 for p in b.path if p[1] > 0.7)  # inside the pocket
    assert plan.metrics["corrections"] == 1
    assert_separated(plan, world)


def test_head_on_swap_without_a_pocket_cannot_be_separated():
    world = pocket_corridor(None)
    with pytest.raises(UnresolvableConflictError) as err:
        plan_fleet(world, algorithm="vg")
    assert err.value.robots in (("a", "b"), ("b", "a"))
    first, second = err.value.robots
    assert str(err.value).startswith(f"robots '{first}' and '{second}' cannot be separated: ")


def test_robots_that_start_too_close_get_the_clear_error():
    world = open_world([{"id": "a", "start": [2, 2], "goal": [8, 2]}, {"id": "b", "start": [2, 2.62], "goal": [8, 8]}])
    with pytest.raises(UnresolvableConflictError) as err:
        plan_fleet(world, algorithm="vg")
    assert str(err.value) == ("robots 'a' and 'b' cannot be separated: they start 0.620 m apart, closer than the "
                              "allowed 0.7 m (2 x radius + schedule.margin)")
    # with no margin they are 0.02 m clear of touching and the fleet plans
    loose = open_world([{"id": "a", "start": [2, 2], "goal": [8, 2]}, {"id": "b", "start": [2, 2.62], "goal": [8, 8]}],
                       schedule={"margin": 0.0})
    assert_separated(plan_fleet(loose, algorithm="vg"), loose)


PARKER = [{"id": "p", "start": [5, 5], "goal": [5, 1]}, {"id": "q", "start": [0.5, 1], "goal": [9.5, 1]}]


def test_robot_parked_at_its_goal_on_anothers_path_waits_for_it_to_pass():
    world = open_world(PARKER, bounds=(0, 0, 10, 6))
    plan = plan_fleet(world, algorithm="vg")
    p, q = plan.robot("p"), plan.robot("q")
    assert plan.metrics["priority_order"] == ["q", "p"]  # p's goal is on q's path: q goes first
    assert q.extras["waiting_s"] == 0.0 and q.times[-1] == 10.0  # q drives its 9 m as if alone
    assert p.extras["waiting_s"] > 0 and not p.extras["corrected"]
    # q leaves p's goal disc (x >= 5.65) at t = 5.65 s: p, coming down at the end, is not there before
    assert p.times[-1] > 5.65
    assert_separated(plan, world)


def test_robot_parked_at_its_goal_first_makes_the_other_detour():
    world = open_world(PARKER, bounds=(0, 0, 10, 6))
    scheduler = FleetScheduler(world, ScheduleSettings())
    base = {"p": Motion.straight([(5, 5), (5, 1)]), "q": Motion.straight([(0.5, 1), (9.5, 1)])}
    motions = scheduler.resolve(base, ["p", "q"]).motions  # p parks first (at t = 5 s)
    assert motions["p"].waits == (0.0, 0.0)
    q = motions["q"]
    assert q.correction == "sipp"
    plans = [scheduler.robot_plan(r, m) for r, m in motions.items()]
    near = [pt for pt in plans[1].path if abs(pt[0] - 5) < 0.5]
    assert near and min(math.dist(pt, (5, 1)) for pt in near) >= 0.65 - 1e-9
    smallest, bad = sampled_violations(plans, 0.65)
    assert not bad and smallest >= 0.65 - 1e-6


def test_local_search_undoes_a_bad_order_and_keeps_only_a_lower_sum():
    # p parked first forces q round it; the local search re-plans q (the delayed robot) first, then p: q drives
    # its 9 m as if alone (10 s) and p waits for it, as in the precedence order; the sum drops, so it is kept
    world = open_world(PARKER, bounds=(0, 0, 10, 6))
    scheduler = FleetScheduler(world, ScheduleSettings())
    base = {"p": Motion.straight([(5, 5), (5, 1)]), "q": Motion.straight([(0.5, 1), (9.5, 1)])}
    lone = {r: scheduler.schedule(r, m).duration for r, m in base.items()}
    lower = scheduler.lower_bounds(base, lone)
    assert lower.travel_time == {"p": 5.0, "q": 10.0}  # 4 m and 9 m from rest to rest, no turns
    assert all(lower.fastest[r].path == base[r].path for r in base)  # alone, each drives its planner path
    detour = scheduler.resolve(base, ["p", "q"])
    detour_sum = sum(scheduler.schedule(r, m).duration for r, m in detour.motions.items())
    improved = improve(scheduler, base, detour, lower)
    assert detour.orders_tried == 1 and improved.order == ["q", "p"]
    # kept: q's group (q first); then p, now waiting, is the only delayed robot: its groups (p first, then q;
    # p alone) are tried and dropped, and no other group is left
    assert (improved.iterations, improved.improvements) == (3, 1)
    motions = improved.motions
    q, p = scheduler.schedule("q", motions["q"]), scheduler.schedule("p", motions["p"])
    assert motions["q"].correction == "" and q.duration == 10.0 and q.waiting == 0.0
    assert p.waiting > 0 and p.duration + q.duration < detour_sum
    plans = [scheduler.robot_plan(r, m) for r, m in motions.items()]
    smallest, bad = sampled_violations(plans, 0.65)
    assert not bad and smallest >= 0.65 - 1e-6
    # with the good order there is nothing to gain: the local search keeps the plan
    again = FleetScheduler(world, ScheduleSettings())
    kept = improve(again, base, again.resolve(base, ["q", "p"]), again.lower_bounds(base, lone))
    assert kept.improvements == 0 and kept.order == ["q", "p"]
    assert kept.motions["q"].waits == (0.0, 0.0) and kept.motions["p"] == motions["p"]


def test_a_clear_fastest_motion_is_kept_without_a_search_and_arrives_no_later_than_one():
    # the prioritised pass on a seeded fleet, each robot fitted twice: with its fastest lone motion offered (kept
    # when the exact test finds it clear) and by the search alone; the shortcut never arrives later
    world = warehouse(12, seed=3)
    scheduler = FleetScheduler(world, schedule_settings(world))
    planner = make_planner(world, "vg")
    base = {t.id: Motion.straight(planner.plan(t.id, t.start, t.goal).path) for t in world.robots}
    lower = scheduler.lower_bounds(base, {rid: scheduler.schedule(rid, m).duration for rid, m in base.items()})
    traffic, planners = Traffic(scheduler.allowed), {}
    kept = searched = 0
    for rid in scheduler.ids:
        quick = scheduler.fit(rid, base[rid], traffic, planners, fastest=lower.fastest[rid])
        slow = scheduler.fit(rid, base[rid], traffic, planners)
        clear = not traffic.conflicts(scheduler.robot_plan(rid, lower.fastest[rid]))
        assert (quick == lower.fastest[rid]) == clear  # kept exactly when clear: else searched, and clear itself
        kept += clear
        searched += not clear
        assert not traffic.conflicts(scheduler.robot_plan(rid, quick))
        assert scheduler.schedule(rid, quick).duration <= scheduler.schedule(rid, slow).duration + 1e-9
        assert scheduler.schedule(rid, quick).duration >= lower.travel_time[rid] - 1e-9
        traffic.add(scheduler.robot_plan(rid, quick))
    assert kept and searched  # both branches ran: some robots are clear, some must be searched around others


def test_local_search_is_deterministic_and_never_worse():
    world = warehouse(20, seed=1)
    first, second = plan_fleet(world, algorithm="vg"), plan_fleet(world, algorithm="vg")
    assert first.metrics["improve_iterations"] > 0
    assert [(r.path, r.times) for r in first.robots] == [(r.path, r.times) for r in second.robots]
    assert first.metrics["priority_order"] == second.metrics["priority_order"]
    plain = plan_fleet(replace(world, schedule={"improve_iterations": 0, "polish_sweeps": 0}), algorithm="vg")
    assert plain.metrics["improve_iterations"] == 0 and plain.metrics["improvements"] == 0
    assert plain.metrics["polish_sweeps"] == 0 and plain.metrics["polished"] == 0
    assert first.metrics["sum_of_travel_times_s"] <= plain.metrics["sum_of_travel_times_s"]
    if first.metrics["improvements"] or first.metrics["polished"]:
        assert first.metrics["sum_of_travel_times_s"] < plain.metrics["sum_of_travel_times_s"]
    assert_separated(first, world)


def test_unresolved_plan_lists_the_conflicts_and_json_round_trips():
    world = open_world(CROSSING)
    raw = plan_fleet(world, algorithm="vg", resolve=False)
    data = json.loads(json.dumps(fleet_plan_to_dict(raw, world)))
    assert [c["kind"] for c in data["conflicts"]] == ["crossing"]
    assert data["conflicts"][0]["robots"] == ["a", "b"] and data["conflicts"][0]["place"] == [5.0, 5.0]
    assert data["metrics"]["conflicts_remaining"] == 1
    plan = plan_fleet(world, algorithm="vg")
    data = json.loads(json.dumps(fleet_plan_to_dict(plan, world)))
    assert "conflicts" not in data
    assert data["world"] == "hand" and data["algorithm"] == "vg"
    assert data["robot"]["radius"] == 0.3 and data["planner"]["algorithm"] == "oca"
    assert data["schedule"]["margin"] == 0.1 and data["schedule"]["priority"] == "shortest_first"
    for r in data["robots"]:
        assert len(r["times"]) == len(r["path"]) and r["times"] == sorted(r["times"]) and r["times"][0] == 0.0
        assert {"id", "length", "waypoints", "waits", "planning_time_s", "graph_nodes", "fell_back", "note"} <= set(r)
    m = data["metrics"]
    assert m["lower_bound_sum_s"] == 20.0 and m["sum_ratio"] == pytest.approx(m["sum_of_travel_times_s"] / 20.0)
    assert m["makespan_s"] == max(r["times"][-1] for r in data["robots"])


# ----------------------------------------------------------------------------------------------------------------
# Shipped worlds and seeded fleets, checked by sampling


@pytest.mark.parametrize("path", WORLDS, ids=[Path(p).stem for p in WORLDS])
def test_shipped_world_is_separated(path):
    world = load_world(path)
    try:
        plan = plan_fleet(world, algorithm="vg")
    except UnresolvableConflictError as exc:  # allowed only with the robots named
        assert len(exc.robots) == 2
        pytest.fail(f"{Path(path).name}: {exc}")
    assert_separated(plan, world)
    assert plan.metrics["sum_ratio"] >= 0.95


@pytest.mark.parametrize("n, seed", [(10, 0), (10, 1), (20, 0), (20, 2)])
def test_seeded_warehouse_fleet_is_separated(n, seed):
    world = warehouse(n, seed=seed)
    plan = plan_fleet(world, algorithm="vg")
    assert_separated(plan, world)
    assert not plan.metrics["starts_kept"]


def test_a_fleet_plain_priorities_cannot_separate_is_separated_keeping_the_starts():
    # 50 seeded robots, starts packed 0.7-1.2 m apart: every order of the plain pass boxes some robot in at its
    # start; the pass that keeps the starts of the robots not fitted yet separates them
    world = warehouse(50, seed=0)
    plan = plan_fleet(world, algorithm="vg")
    assert plan.metrics["starts_kept"]
    assert plan.metrics["priority_orders_tried"] > schedule_settings(world).max_orders  # the plain ones failed
    assert_separated(plan, world)


def test_a_pass_that_cycles_between_two_robots_ends_and_the_orders_it_skips_fail_too(monkeypatch):
    # 100 seeded robots no order separates (the priority search off): the pass keeping the starts finds the same
    # robot stuck behind the same one twice and ends there, after 2 of its orders; its 4 orders more, tried with
    # the rule off, fail too, on the same two robots
    world = warehouse(100, seed=5)
    world = replace(world, schedule={**dict(world.schedule), "max_search_nodes": 0, "improve_iterations": 0})
    with pytest.raises(UnresolvableConflictError) as cut:
        plan_fleet(world, algorithm="vg")
    monkeypatch.setattr("planner.fleet.scheduler.STOP_ON_REPEAT", False)
    with pytest.raises(UnresolvableConflictError) as full:
        plan_fleet(world, algorithm="vg")
    max_orders = schedule_settings(world).max_orders
    assert cut.value.orders_tried == max_orders + 2 and full.value.orders_tried == 2 * max_orders
    assert set(cut.value.robots) == set(full.value.robots)


def test_the_orders_share_one_traffic_and_fit_each_robot_as_a_fresh_traffic_would():
    # the same 50 robots: seven orders on one shared traffic (each robot's turn counting those before it, the
    # windows solved against them carried over); every robot's motion is the one a fresh traffic and fresh
    # planners give it around the robots before it in the order that worked and the starts it kept
    world = warehouse(50, seed=0)
    scheduler = FleetScheduler(world, schedule_settings(world))
    planner = make_planner(world, "vg")
    base = {t.id: Motion.straight(planner.plan(t.id, t.start, t.goal).path) for t in world.robots}
    lone = {rid: scheduler.schedule(rid, m).duration for rid, m in base.items()}
    lower = scheduler.lower_bounds(base, lone)
    order = precedence_order(world, {rid: m.path for rid, m in base.items()},
                             priority_order(world, lone, scheduler.settings.priority), scheduler.allowed)
    resolved = scheduler.resolve(base, order, lower.fastest)
    assert resolved.kept_starts and resolved.orders_tried > scheduler.settings.max_orders
    traffic = resolved.traffic
    counted = set(range(len(traffic.ids))) - traffic.hidden
    assert counted == set(resolved.slots.values()) and traffic.retired.sum() == len(traffic.ids) - len(counted)
    tasks = scheduler.tasks
    for k, rid in enumerate(resolved.order):
        assert traffic.ids[resolved.slots[rid]] == rid
        fresh = Traffic(scheduler.allowed)
        for r in resolved.order[:k]:
            fresh.add(scheduler.robot_plan(r, resolved.motions[r]))
        for r in resolved.order[k + 1:]:
            if math.dist(tasks[r].start, tasks[rid].goal) >= scheduler.allowed:
                fresh.add(scheduler.start_plan(r))
        assert scheduler.fit(rid, base[rid], fresh, {}, fastest=lower.fastest[rid]) == resolved.motions[rid]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2])
def test_seeded_warehouse_fleet_of_40_is_separated(seed):
    world = warehouse(40, seed=seed)
    plan = plan_fleet(world, algorithm="vg")
    assert_separated(plan, world)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["ca", "oca"])
def test_shipped_warehouse_with_other_planners(algorithm):
    world = load_world(next(p for p in WORLDS if Path(p).stem == "warehouse"))
    assert_separated(plan_fleet(world, algorithm=algorithm), world)


def test_a_correction_keeps_ocas_safety_distance_beyond_the_start_leg():
    """b starts 0.35 m from a crate (inside OCA's radius + D_s = 0.5 m) and must go round a parked at its goal:
    the corrected route leaves by its planner leg and keeps the full 0.5 m everywhere else."""
    from planner.geometry import path_clearance
    from planner.paths import make_planner

    world = world_from_dict({
        "name": "hand", "bounds": [0, 0, 20, 10],
        "obstacles": [{"id": "crate", "box": {"center": [3, 6.1], "size": [2, 1.5]}}],
        "robots": [{"id": "a", "start": [10, 8], "goal": [10, 5]},
                   {"id": "b", "start": [3, 5], "goal": [17, 5]}],
        "planner": {"algorithm": "oca", "safety_distance": 0.2},
    })
    plan = plan_fleet(world, algorithm="oca")
    assert_separated(plan, world)
    b = plan.robot("b")
    assert b.extras["correction"] == "sipp"  # a sits on b's straight line for ever
    crate = world.obstacle_polygons()
    leg_end = make_planner(world, "oca").plan("b", (3, 5), (17, 5)).path[1]  # where OCA's start leg joins D_s
    k = b.path.index(leg_end)
    assert path_clearance(b.path[:k + 1], crate) == pytest.approx(0.35)  # the start leg: what the start allows
    assert path_clearance(b.path[k:], crate) >= 0.5 - 1e-6


def test_a_correction_gives_up_safety_distance_only_as_far_as_it_must():
    """A 2 m wide hall (walls on the bounds); p is parked at (10, 0.85), q drives through. Past p, q's centre
    must be at y >= 0.85 + 0.7 = 1.55: outside OCA's band (y <= 2 - 0.5 = 1.5) but inside the band of the
    halfway clearance 0.4 m (y <= 1.6). So q's route keeps at least 0.4 m from the walls; on the bare-radius
    roadmap it would pass over the top of p's detour octagon, 0.39 m from the wall."""
    from planner.geometry import wall_clearance

    world = world_from_dict({
        "name": "hall", "bounds": [0, 0, 20, 2], "obstacles": [],
        "robots": [{"id": "p", "start": [10, 0.85], "goal": [10, 0.85]},
                   {"id": "q", "start": [1, 1.0], "goal": [19, 1.0]}],
        "planner": {"algorithm": "oca", "safety_distance": 0.2},
    })
    plan = plan_fleet(world, algorithm="oca")
    assert_separated(plan, world)
    q = plan.robot("q")
    assert q.extras["correction"] == "sipp"
    kept = wall_clearance(q.path, world.bounds)
    assert 0.4 - 1e-6 <= kept < 0.5  # less than radius + D_s, but never down to the bare radius 0.3 m
