"""The traffic's incremental index: committing one trajectory at a time (the big STRtree built again only
now and then, the newest pieces in a second tree) finds exactly the conflicts the all-pairs check finds."""

from __future__ import annotations

import numpy as np

from planner.fleet import traffic as traffic_module
from planner.fleet.conflicts import find_conflicts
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
