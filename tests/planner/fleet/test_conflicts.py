"""Conflicts: exact closest approaches and windows for hand-made schedules, kinds, the vertex rule, and a
brute-force sampling cross-check on random schedules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.fleet.conflicts import PieceState, find_conflicts, vertex_conflicts
from planner.fleet.roadmap import Roadmap
from planner.fleet.schedule import ScheduleSettings
from planner.fleet.sipp import SafeIntervalPlanner
from planner.fleet.traffic import Traffic
from planner.fleet.window_kernel import departure, safe_intervals, standing
from planner.fleet.windows import merge_windows
from planner.geometry import ConfigurationSpace
from planner.plan import RobotPlan, conflict_to_dict
from planner.world import RobotModel


def plan(rid, path, times):
    return RobotPlan(rid, tuple(map(tuple, path)), tuple(times), 0.0)


def standing_robot(rid, point):
    """A robot standing at point for all time (its start and its goal)."""
    return plan(rid, [point], [0.0])


def intervals(lo, hi):
    """The kernel's safe intervals of windows (lo, hi) as a list of (start, end)."""
    starts, ends = safe_intervals(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    return list(zip(starts.tolist(), ends.tolist()))


R, MARGIN = 0.3, 0.05  # allowed 0.65 m


def test_perpendicular_crossing_window_is_exact():
    a = plan("a", [(0, 0), (10, 0)], [0, 10])
    b = plan("b", [(5, -5), (5, 5)], [0, 10])
    (c,) = find_conflicts([a, b], R, MARGIN, vertex_rule=False)
    # |r(t)| = sqrt(2) |t - 5| < 0.65  <=>  |t - 5| < 0.65 / sqrt(2)
    half = 0.65 / math.sqrt(2)
    assert (c.robot_a, c.robot_b, c.kind) == ("a", "b", "crossing")
    assert c.t_start == pytest.approx(5 - half) and c.t_end == pytest.approx(5 + half)
    assert c.time == pytest.approx(5.0) and c.place == pytest.approx((5.0, 0.0))
    assert c.min_distance == pytest.approx(0.0)


def test_offset_crossing_that_just_clears_and_just_conflicts():
    a = plan("a", [(0, 0), (10, 0)], [0, 10])
    # b crosses 0.65 * sqrt(2) s later: closest distance exactly 0.65 m, which is allowed
    d = 0.65 * math.sqrt(2)
    b = plan("b", [(5, -5), (5, 5)], [d, 10 + d])
    assert find_conflicts([a, b], R, MARGIN, vertex_rule=False) == []
    b2 = plan("b", [(5, -5), (5, 5)], [d - 0.01, 10 + d - 0.01])
    (c,) = find_conflicts([a, b2], R, MARGIN, vertex_rule=False)
    assert c.min_distance == pytest.approx((d - 0.01) / math.sqrt(2))


def test_head_on_and_following_kinds():
    a = plan("a", [(0, 0), (10, 0)], [0, 10])
    b = plan("b", [(10, 0), (0, 0)], [0, 10])
    (c,) = find_conflicts([a, b], R, MARGIN, vertex_rule=False)
    assert c.kind == "head-on"
    assert (c.t_start, c.t_end) == pytest.approx((5 - 0.325, 5 + 0.325))  # closing at 2 m/s
    f = plan("f", [(-0.5, 0), (9.5, 0)], [0, 10])                          # 0.5 m behind a, same speed
    (c,) = find_conflicts([a, f], R, MARGIN, vertex_rule=False)
    assert c.kind == "following" and c.min_distance == pytest.approx(0.5)
    assert (c.t_start, c.t_end) == (0.0, math.inf)                        # both end 0.5 m apart, for ever


def test_identical_paths_offset_in_time_do_not_conflict():
    # the same waypoints (0, 0) -> (10, 0) at the same speed, b 2 s behind a; own start and goal spurs
    a = plan("a", [(0, -3), (0, 0), (10, 0), (10, 3)], [0, 3, 13, 16])
    b = plan("b", [(-3, 0), (0, 0), (10, 0), (13, 0)], [2, 5, 15, 18])
    assert find_conflicts([a, b], R, MARGIN) == []
    # only 0.6 s behind: too close, and closest where a turns away at (10, 0): 0.6 / sqrt(2) m
    c_ = plan("b", [(-3, 0), (0, 0), (10, 0), (13, 0)], [0.6, 3.6, 13.6, 16.6])
    (c,) = find_conflicts([a, c_], R, MARGIN, vertex_rule=False)
    assert c.min_distance == pytest.approx(0.6 / math.sqrt(2)) and c.time == pytest.approx(13.3)
    # the window opens as both near (0, 0): (t - 3)^2 + (t - 3.6)^2 = 0.65^2
    assert c.t_start == pytest.approx((13.2 - math.sqrt(13.2 ** 2 - 8 * (9 + 12.96 - 0.4225))) / 4)


def test_robot_parked_at_goal_is_a_goal_conflict_for_ever():
    parked = plan("p", [(0, 5), (5, 0)], [0, 2])         # arrives at (5, 0) at t = 2, stays
    passer = plan("q", [(0, 0), (10, 0)], [0, 10])       # reaches x = 5 at t = 5
    (c,) = find_conflicts([parked, passer], R, MARGIN, vertex_rule=False)
    assert (c.kind, c.parked) == ("goal", "p")
    assert (c.t_start, c.t_end) == pytest.approx((4.35, 5.65))
    stay = plan("s", [(5, 0), (5, 0.3)], [0, 1])          # ends 0.3 m off q's line: conflict until the end of time
    (c,) = find_conflicts([stay, passer], R, MARGIN, vertex_rule=False)
    assert c.kind == "goal" and c.min_distance == pytest.approx(0.3)


def test_robot_still_at_its_start_is_a_start_conflict():
    late = plan("late", [(5, 0), (5, 0), (5, 5)], [0, 8, 13])     # departs at t = 8
    passer = plan("q", [(0, 0), (10, 0)], [0, 10])
    (c,) = find_conflicts([late, passer], R, MARGIN, vertex_rule=False)
    assert (c.kind, c.parked) == ("start", "late")
    assert (c.t_start, c.t_end) == pytest.approx((4.35, 5.65))


def test_waiting_mid_path_is_a_waiting_conflict():
    w = plan("w", [(5, -3), (5, 0), (5, 0), (5, 3)], [0, 3, 9, 12])   # stands at (5, 0) from 3 s to 9 s
    passer = plan("q", [(0, 0), (10, 0)], [0, 10])
    (c,) = find_conflicts([w, passer], R, MARGIN, vertex_rule=False)
    assert (c.kind, c.parked, c.time) == ("waiting", "w", pytest.approx(5.0))


def test_vertex_rule_compares_arrival_times_at_shared_vertices():
    a = plan("a", [(0, 0), (5, 0), (5, 5)], [0, 5, 10])
    b = plan("b", [(10, 0), (5, 0), (5, -5)], [0, 5.5, 10.5])
    found = vertex_conflicts([a, b], 1.0)
    assert [(c.kind, c.place, c.t_start, c.t_end) for c in found] == [("vertex", (5.0, 0.0), 5.0, 5.5)]
    assert vertex_conflicts([a, b], 0.5) == []  # the paper's T_R2 > T_R3 case: far enough apart in time
    # default window: allowed distance over the fastest speed (1 m/s): 0.65 s, so 0.5 s apart conflicts
    kinds = [c.kind for c in find_conflicts([a, b], R, MARGIN)]
    assert kinds == ["crossing", "vertex"]  # a leaves north as b comes in from the east


def test_vertex_conflicts_are_continuous_ones_too():
    rng = np.random.default_rng(7)
    for _ in range(30):
        hub = (5.0, 5.0)
        plans = []
        for k in range(3):
            a, b = rng.uniform(0, 10, 2), rng.uniform(0, 10, 2)
            t1 = float(rng.uniform(4, 8))
            plans.append(plan(f"r{k}", [tuple(a), hub, tuple(b)], [0.0, t1, t1 + 6]))
        found = find_conflicts(plans, R, MARGIN)
        pairs_v = {(c.robot_a, c.robot_b) for c in found if c.kind == "vertex"}
        pairs_c = {(c.robot_a, c.robot_b) for c in found if c.kind != "vertex"}
        assert pairs_v <= pairs_c


def sampled_min_distance(a: RobotPlan, b: RobotPlan, dt: float = 0.002) -> float:
    """Brute force: positions by linear interpolation on a fine grid (parked before and after)."""
    end = max(a.times[-1], b.times[-1]) + 1.0
    t = np.arange(0.0, end, dt)

    def at(r: RobotPlan) -> np.ndarray:
        return np.stack([np.interp(t, r.times, [p[k] for p in r.path]) for k in (0, 1)], axis=1)

    return float(np.min(np.linalg.norm(at(a) - at(b), axis=1)))


def random_plan(rng, rid):
    n = int(rng.integers(2, 6))
    pts = rng.uniform(0, 6, size=(n, 2))
    gaps = rng.uniform(0.5, 3.0, size=n - 1)
    times = np.concatenate([[0.0], np.cumsum(gaps)])
    # sometimes a wait: repeat a vertex
    if rng.random() < 0.5:
        k = int(rng.integers(0, n - 1))
        pts = np.insert(pts, k + 1, pts[k], axis=0)
        times = np.insert(times, k + 1, times[k] + rng.uniform(0.5, 2.0))
        times[k + 2:] += times[k + 1] - times[k]
    return plan(rid, [tuple(p) for p in pts], times.tolist())


def test_analytic_minimum_matches_brute_force_sampling():
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(60):
        a, b = random_plan(rng, "a"), random_plan(rng, "b")
        sampled = sampled_min_distance(a, b)
        found = find_conflicts([a, b], R, MARGIN, vertex_rule=False)
        if sampled < 0.65 - 0.01:
            assert found, (a, b, sampled)
            assert min(c.min_distance for c in found) == pytest.approx(sampled, abs=0.01)
            checked += 1
        elif sampled > 0.65 + 0.01:
            assert not found
    assert checked > 10


def test_traffic_checks_one_robot_against_the_committed_ones():
    traffic = Traffic(0.65)
    traffic.add(plan("a", [(0, 0), (10, 0)], [0, 10]))
    traffic.add(plan("b", [(0, 3), (10, 3)], [3, 13]))  # at x = 5 at t = 8, when c gets to y = 3
    new = plan("c", [(5, -5), (5, 5)], [0, 10])
    found = traffic.conflicts(new)
    assert sorted((c.robot_a, c.robot_b) for c in found) == [("c", "a"), ("c", "b")]
    assert [c.kind for c in traffic.conflicts(new, only="b")] == ["crossing"]
    # standing at (5, 0): unsafe while a passes, |t - 5| < 0.65
    (c,) = traffic.conflicts(standing_robot("s", (5.0, 0.0)))
    assert (c.robot_b, c.t_start, c.t_end) == ("a", pytest.approx(4.35), pytest.approx(5.65))
    # 0.3 m from where a parks at t = 10: unsafe from t = 10 - ... for ever
    (c,) = traffic.conflicts(standing_robot("s", (10.0, -0.3)))
    assert c.t_start == pytest.approx(10 - math.sqrt(0.65 ** 2 - 0.09)) and c.t_end == math.inf
    # the same crossing after both have passed is clear
    assert traffic.conflicts(plan("c", [(5, -5), (5, 5)], [20, 30])) == []


def test_traffic_hides_a_committed_robot_and_shows_it_again():
    traffic = Traffic(0.65)
    assert traffic.add(plan("a", [(0, 0), (10, 0)], [0, 10])) == 0
    assert traffic.add(plan("b", [(0, 3), (10, 3)], [3, 13])) == 1
    new = plan("c", [(5, -5), (5, 5)], [0, 10])
    traffic.hide([0])
    assert [(c.robot_a, c.robot_b) for c in traffic.conflicts(new)] == [("c", "b")]
    assert traffic.conflicts(standing_robot("s", (5.0, 0.0))) == []  # only a came by there
    assert traffic.conflicts(plan("c", [(5, -5), (5, 1)], [0, 6])) == []
    assert traffic.add(plan("a", [(0, 0.5), (10, 0.5)], [0, 10])) == 2  # a again, 0.5 m further up
    assert sorted((c.robot_a, c.robot_b) for c in traffic.conflicts(new)) == [("c", "a"), ("c", "b")]
    # closest at t = 5.25 s: a at (5.25, 0.5), c at (5, 0.25): the new a only, not the hidden one at (5, 0)
    assert [c.place for c in traffic.conflicts(new, only="a")] == [pytest.approx((5.125, 0.375))]
    traffic.hide([1, 2])
    traffic.show([0])
    assert [(c.robot_a, c.robot_b, c.place[1]) for c in traffic.conflicts(new)] == [("c", "a", pytest.approx(0.0))]
    (c,) = traffic.conflicts(standing_robot("s", (5.0, 0.0)))
    assert (c.robot_b, c.t_start, c.t_end) == ("a", pytest.approx(4.35), pytest.approx(5.65))


def test_sipp_windows_skip_hidden_robots_and_return_when_shown():
    cs = ConfigurationSpace.build((-1.0, -6.0, 11.0, 6.0), [], 0.3)
    traffic = Traffic(0.65)
    traffic.add(plan("a", [(0, 0), (10, 0)], [0, 10]))
    sipp = SafeIntervalPlanner(Roadmap(cs, np.asarray([[5.0, 0.0], [5.0, 4.0]]), [{1: 4.0}, {0: 4.0}]), traffic,
                               RobotModel(), ScheduleSettings())
    passing_a = [(0.0, pytest.approx(4.35 - 1e-6)), (pytest.approx(5.65 + 1e-6), math.inf)]  # SAFETY_SLACK 1e-6
    assert sipp.safe_intervals_at((5.0, 0.0)) == passing_a
    before = [w.tolist() for w in sipp.departure_windows((5.0, 4.0), (5.0, 0.0))]
    assert before[0]  # driving down onto a's line runs into a for some departures
    traffic.hide([0])
    assert sipp.safe_intervals_at((5.0, 0.0)) == [(0.0, math.inf)]
    assert len(sipp.departure_windows((5.0, 4.0), (5.0, 0.0))[0]) == 0
    traffic.add(plan("b", [(0, 5), (0, 5)], [0, 0]))  # far from both nodes and the edge
    assert sipp.safe_intervals_at((5.0, 4.0)) == [(0.0, math.inf)]
    traffic.show([0])
    assert sipp.safe_intervals_at((5.0, 0.0)) == passing_a
    assert [w.tolist() for w in sipp.departure_windows((5.0, 4.0), (5.0, 0.0))] == before


def test_conflict_json():
    a = plan("a", [(0, 0), (10, 0)], [0, 10])
    b = plan("b", [(5, -5), (5, 5)], [0, 10])
    (c,) = find_conflicts([a, b], R, MARGIN, vertex_rule=False)
    d = conflict_to_dict(c)
    assert d["robots"] == ["a", "b"] and d["kind"] == "crossing" and d["place"] == [5.0, 0.0]
    assert d["t_start"] == round(5 - 0.65 / math.sqrt(2), 6) and d["allowed"] == 0.65


def test_sipp_departure_windows_match_brute_force_sampling():
    """Closed-form departure windows of one moving piece against one other piece (moving or standing), checked
    by sampling the distance over the common time span for each trial departure."""
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(300):
        a, w = rng.uniform(0, 4, 2), rng.uniform(-1, 1, 2)
        s0, h = float(rng.uniform(0, 2)), float(rng.uniform(0.2, 3))
        q = rng.uniform(0, 4, 2)
        moving = rng.random() < 0.7
        v = rng.uniform(-1, 1, 2) if moving else np.zeros(2)
        t0 = float(rng.uniform(-2, 4))
        t1 = t0 + float(rng.uniform(0.2, 4))
        lo, hi = departure(*a, *w, s0, h, *q, *v, t0, t1, moving, 0.65)
        for d in np.linspace(-8, 8, 161):
            t = np.linspace(max(d + s0, t0), min(d + s0 + h, t1), 400)
            if t[0] > t[-1]:
                dist = np.inf
            else:
                mine = a[None] + w[None] * (t - d - s0)[:, None]
                theirs = q[None] + v[None] * (t - t0)[:, None]
                dist = float(np.min(np.linalg.norm(mine - theirs, axis=1)))
            inside = lo < d < hi
            if dist < 0.65 - 0.01:
                assert inside, (d, dist, lo, hi)
                checked += 1
            elif dist > 0.65 + 0.01:
                assert not inside, (d, dist, lo, hi)
    assert checked > 200


def test_sipp_standing_windows_are_the_exact_checks_ones():
    """Two closed forms agree: the search's standing windows at a point (merged over every committed robot)
    and the exact check's conflicts of a robot standing there for all time (merged over the robots)."""
    traffic = Traffic(0.65)
    traffic.add(plan("a", [(0, 0), (10, 0)], [0, 10]))
    traffic.add(plan("b", [(5, -3), (5, 3)], [2, 8]))
    p = traffic.pieces
    expected = {(5.0, 0.0): [(4.35, 5.65)], (10.0, -0.3): [(10 - math.sqrt(0.65 ** 2 - 0.09), math.inf)]}
    for point in [(5.0, 0.0), (10.0, -0.3), (5.2, 0.4)]:
        lo, hi = np.asarray([standing(*point, *p.p0[k], *p.v[k], p.t0[k], p.t1[k], p.state[k] == PieceState.MOVING,
                                      0.65) for k in range(len(p))]).T
        keep = (lo < hi) & (hi > 0)
        windows = merge_windows(np.maximum(lo[keep], 0.0), hi[keep], tolerance=1e-9)
        found = traffic.conflicts(standing_robot("s", point))
        exact = merge_windows(np.asarray([c.t_start for c in found]), np.asarray([c.t_end for c in found]),
                              tolerance=1e-9)
        assert len(windows.lo) == len(exact.lo) >= 1
        assert windows.lo.tolist() == pytest.approx(exact.lo.tolist())
        assert windows.hi.tolist() == pytest.approx(exact.hi.tolist())
        if point in expected:
            assert list(zip(windows.lo.tolist(), windows.hi.tolist())) == [pytest.approx(w) for w in expected[point]]


def test_window_union_and_safe_intervals():
    lo, hi = np.array([6.0, 1.0, 2.0, 2.5 + 5e-10]), np.array([7.0, 2.0, 2.5, 3.0])
    merged = merge_windows(lo, hi)  # (1, 2) and (2, 2.5) touch; 2.5 + 5e-10 is a gap without a tolerance
    assert (merged.lo.tolist(), merged.hi.tolist()) == ([1.0, 2.5 + 5e-10, 6.0], [2.5, 3.0, 7.0])
    assert [merged.order[a:b].tolist() for a, b in zip(merged.first, [*merged.first[1:], 4])] == [[1, 2], [3], [0]]
    assert merge_windows(lo, hi, tolerance=1e-9).hi.tolist() == [3.0, 7.0]
    assert intervals(lo, hi) == [(0.0, 1.0), (2.5, 2.5 + 5e-10), (3.0, 6.0), (7.0, math.inf)]
    assert intervals([4.0, -np.inf, 4.5], [5.0, 1.0, 6.0]) == [(1.0, 4.0), (6.0, math.inf)]
    assert intervals([-1.0], [math.inf]) == []
    assert intervals([], []) == [(0.0, math.inf)]
