"""The traffic's incremental index: committing one trajectory at a time (the big STRtree built again only
now and then, the newest pieces in a second tree) finds exactly the conflicts the all-pairs check finds."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from planner.fleet import traffic as traffic_module
from planner.fleet.conflicts import Pieces, candidate_pairs, find_conflicts, piece_arrays
from planner.fleet.traffic import Traffic
from planner.plan import RobotPlan

ALLOWED = 0.65


def seeded_plans(count: int, seed: int) -> list[RobotPlan]:
    """Robots driving 4 straight legs across a 20 m square at 1 m/s, each leaving at a seeded time."""
    rng = np.random.default_rng(seed)
    plans = []
    for k in range(count):
        pts = rng.uniform(0.0, 20.0, size=(5, 2))
        legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        times = float(rng.uniform(0.0, 20.0)) + np.concatenate([[0.0], np.cumsum(legs)])
        plans.append(RobotPlan(f"r{k:02d}", tuple(map(tuple, pts.tolist())), tuple(times.tolist()), float(legs.sum())))
    return plans


def reference(committed: list[RobotPlan], probe: RobotPlan, hidden: set[str]) -> list[tuple]:
    """The probe's conflicts with the shown committed robots by the all-pairs check (no vertex rule)."""
    shown = [p for p in committed if p.id not in hidden]
    found = find_conflicts([*shown, probe], ALLOWED / 2, 0.0, vertex_rule=False)
    return sorted(key(c) for c in found if probe.id in (c.robot_a, c.robot_b))


def key(c) -> tuple:
    """A conflict without the order of its two names (the checks number the probe differently)."""
    return (*sorted((c.robot_a, c.robot_b)), c.kind, round(c.t_start, 9), round(c.t_end, 9), round(c.min_distance, 9))


def test_committing_one_at_a_time_finds_what_the_all_pairs_check_finds():
    # (and Traffic.clear says whether there is any, without making them)
    plans = seeded_plans(70, seed=4)
    probes = seeded_plans(3, seed=5)
    probes = [RobotPlan(f"p{k}", p.path, p.times, p.length) for k, p in enumerate(probes)]
    traffic = Traffic(ALLOWED)
    trees_seen, compared, found = set(), 0, 0
    for k, plan in enumerate(plans):
        traffic.add(plan)
        if k == 30:
            traffic.hide([3, 17])
        if k == 50:
            traffic.show([3])
        hidden = {plans[i].id for i in traffic.hidden}
        for probe in probes:
            got = sorted(key(c) for c in traffic.conflicts(probe))
            assert got == reference(plans[:k + 1], probe, hidden), (k, probe.id)
            assert traffic.clear(probe) == (not got)
            compared += 1
            found += len(got)
        trees_seen.add(len(traffic._trees()))
    assert compared == 210 and found > 100
    # 70 robots of 6 pieces: past TAIL (256) pieces the big tree was built, with newer pieces in the second one
    assert len(traffic.pieces) == 70 * 6 > traffic_module.TAIL
    assert trees_seen == {1, 2}


def test_a_robot_only_check_and_the_pieces_in_commit_order():
    plans = seeded_plans(60, seed=7)
    traffic = Traffic(ALLOWED)
    for plan in plans:
        traffic.add(plan)
    probe = RobotPlan("p", plans[0].path, tuple(t + 0.3 for t in plans[0].times), plans[0].length)
    everyone = traffic.conflicts(probe)
    assert any(c.robot_a == "r00" or c.robot_b == "r00" for c in everyone)
    only = traffic.conflicts(probe, only="r00")
    assert only and {frozenset((c.robot_a, c.robot_b)) for c in only} == {frozenset(("r00", "p"))}
    assert [key(c) for c in only] == [key(c) for c in everyone if "r00" in (c.robot_a, c.robot_b)]
    pieces = traffic.pieces
    assert pieces.robot.tolist() == sorted(pieces.robot.tolist())  # robot index = commit order
    assert np.array_equal(np.bincount(pieces.robot), np.full(60, 6))


def test_a_shared_traffic_counts_exactly_the_plans_each_turn_names():
    # turns naming seeded subsets of 40 plans (each committed once, by identity) find what the all-pairs check
    # finds among those alone; negative control: the plain hide/show state of the turn before would count the
    # plans it named, and does find other conflicts
    plans = seeded_plans(40, seed=6)
    probe = seeded_plans(1, seed=7)[0]
    probe = RobotPlan("p", probe.path, probe.times, probe.length)
    shared = traffic_module.SharedTraffic(ALLOWED)
    rng = np.random.default_rng(8)
    before: list[RobotPlan] = []
    differs, ever = 0, set()
    for _ in range(12):
        named = [p for p in plans if rng.random() < 0.5]
        ever.update(p.id for p in named)
        stale = sorted(key(c) for c in shared.counting(before).conflicts(probe)) if before else []
        traffic = shared.counting(named)
        got = sorted(key(c) for c in traffic.conflicts(probe))
        assert got == reference(named, probe, set())
        differs += stale != got
        before = named
    assert sorted(shared.traffic.ids) == sorted(ever)  # each plan committed once, however often named
    assert differs >= 6


def test_a_remembered_clear_check_agrees_with_the_full_one_and_skips_it_while_a_hit_counts(monkeypatch):
    # one probe checked again and again (as each robot's fastest lone motion is) on a shared traffic whose turns
    # name seeded subsets: remember=True gives the full check's answer every turn, and skips the check (no
    # closest approach made) only on turns that count a trajectory it was found to come too close to
    plans = seeded_plans(40, seed=11)
    probe = seeded_plans(1, seed=12)[0]
    probe = RobotPlan("p", probe.path, probe.times, probe.length)
    shared = traffic_module.SharedTraffic(ALLOWED)
    hits = {c.robot_b if c.robot_a == "p" else c.robot_a for c in shared.counting(plans).conflicts(probe)}
    assert len(hits) >= 3
    approaches = []
    full = traffic_module.Traffic._approach
    monkeypatch.setattr(traffic_module.Traffic, "_approach",
                        lambda self, plan, only: approaches.append(plan.id) or full(self, plan, only))
    rng = np.random.default_rng(13)
    skipped = checked_again = 0
    for turn in range(30):
        named = [p for p in plans if rng.random() < 0.3]
        traffic = shared.counting(named)
        before = len(approaches)
        remembered = traffic.clear(probe, remember=True)
        used = len(approaches) - before
        assert remembered == (not reference(named, probe, set()))
        if turn and used == 0:  # skipped: a trajectory found to come too close counts this turn
            skipped += 1
            assert not remembered
            assert {p.id for p in named} & hits
        checked_again += turn > 0 and used == 1
    assert skipped >= 5 and checked_again >= 5  # both ways taken
    # remembered hits that are all hidden no longer decide: the check runs again and finds the probe clear
    others = [p for p in plans if p.id not in hits]
    assert not reference(others, probe, set())
    before = len(approaches)
    assert shared.counting(others).clear(probe, remember=True)
    assert len(approaches) == before + 1


def test_candidate_pairs_narrowed_before_the_distance_test_are_the_dwithin_query_s():
    # the pairs (and their order) of the tree's own dwithin query, filtered by robot, time and the counted mask;
    # negative control: boxes not grown by the allowed distance miss pairs
    plans = seeded_plans(30, seed=9)
    theirs = Pieces.concat([piece_arrays(p.path, p.times, k) for k, p in enumerate(plans)])
    tree = shapely.STRtree(theirs.geometries())
    rng = np.random.default_rng(10)
    missed = 0
    for probe in seeded_plans(8, seed=11):
        mine = piece_arrays(probe.path, probe.times, -1)
        counted = rng.random(len(theirs)) < 0.7
        i, j = tree.query(mine.geometries(), predicate="dwithin", distance=ALLOWED)
        keep = (np.maximum(mine.t0[i], theirs.t0[j]) < np.minimum(mine.t1[i], theirs.t1[j])) & counted[j]
        got = candidate_pairs(mine, theirs, ALLOWED, tree=tree, counted=counted)
        assert got[0].tolist() == i[keep].tolist() and got[1].tolist() == j[keep].tolist()
        bare_i, bare_j = tree.query(mine.geometries())
        missed += len(set(zip(i[keep].tolist(), j[keep].tolist())) - set(zip(bare_i.tolist(), bare_j.tolist())))
    assert missed > 0


def test_a_retired_trajectory_is_never_counted_again():
    # retired: out of every check, and show / count_only refuse it; negative control: a hidden one comes back
    plans = seeded_plans(20, seed=12)
    probe = seeded_plans(1, seed=13)[0]
    probe = RobotPlan("p", probe.path, probe.times, probe.length)
    traffic = Traffic(ALLOWED)
    for plan in plans:
        traffic.add(plan)
    met = {c.robot_b if c.robot_a == "p" else c.robot_a for c in traffic.conflicts(probe)}
    assert met
    gone = sorted(int(r[1:]) for r in met)
    traffic.hide(gone)
    traffic.show(gone)
    assert {c.robot_a for c in traffic.conflicts(probe)} | {c.robot_b for c in traffic.conflicts(probe)} >= met
    traffic.retire(gone)
    assert not traffic.conflicts(probe)
    assert traffic.retired.tolist() == [k in gone for k in range(20)]
    for again in (traffic.show, traffic.count_only):
        with pytest.raises(ValueError, match="retired"):
            again(gone[:1])
    traffic.count_only([k for k in range(20) if k not in gone])
    assert traffic.conflicts(probe) == []
