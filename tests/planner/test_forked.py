"""planner.forked: work spread over forked processes gives what one process gives, fails as one process fails."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from planner.errors import NoPathError, WorldError
from planner.fleet import plan_fleet
from planner.fleet.scheduler import FleetScheduler
from planner.forked import JOBS_VARIABLE, MIN_ITEMS_PER_JOB, default_jobs, in_background, map_forked
from planner.paths import make_planner
from planner.scenarios import box, robot, warehouse
from planner.world import world_from_dict

ROOT = Path(__file__).resolve().parents[2]


def _square_and_pid(x: int) -> tuple[int, int]:
    time.sleep(0.05)  # long enough for every process to take items
    return x * x, os.getpid()


@pytest.mark.parametrize("jobs", [1, 2, 3])
def test_the_results_come_back_in_order_from_more_than_one_process(jobs):
    items = list(range(MIN_ITEMS_PER_JOB * 3 + 1))
    got = map_forked(_square_and_pid, items, jobs)
    assert [v for v, _ in got] == [x * x for x in items]
    pids = {pid for _, pid in got}
    assert len(pids) == jobs and os.getpid() in pids  # really forked (and the parent took its share)


def test_warm_items_are_done_here_before_forking():
    items = list(range(MIN_ITEMS_PER_JOB * 3))
    got = map_forked(_square_and_pid, items, 2, warm=2)
    assert [v for v, _ in got] == [x * x for x in items]
    assert [pid for _, pid in got[:2]] == [os.getpid()] * 2 and len({pid for _, pid in got}) == 2
    with pytest.raises(ValueError, match="item 3"):  # failures still raise in the items' order
        map_forked(_fails_at_odd_and_at_six, list(range(12)), 2, warm=5)


def test_too_few_items_stay_in_this_process():
    got = map_forked(_square_and_pid, list(range(2 * MIN_ITEMS_PER_JOB - 1)), 2)
    assert {pid for _, pid in got} == {os.getpid()}


def _fails_at_odd_and_at_six(x: int) -> int:
    if x in (3, 6):
        raise ValueError(f"item {x}")
    return x


def test_the_first_failing_item_raises_even_when_a_child_met_it():
    # whichever process meets item 3 or 6, one process raises at item 3
    with pytest.raises(ValueError, match="item 3"):
        map_forked(_fails_at_odd_and_at_six, list(range(12)), 2)


def _dies_in_a_child(parent: int):
    def fn(x: int) -> int:
        if os.getpid() != parent:
            os._exit(3)  # killed mid-share: sends nothing
        return -x
    return fn


def test_a_child_that_dies_has_its_share_done_here():
    items = list(range(12))
    assert map_forked(_dies_in_a_child(os.getpid()), items, 2) == [-x for x in items]


UNPICKLABLE = """
import os, time
from planner.forked import map_forked
parent = os.getpid()
def fn(x):
    time.sleep(0.02)
    return x if os.getpid() == parent else (lambda: x)  # a lambda cannot be pickled back
print(map_forked(fn, list(range(12)), 2) == list(range(12)))
"""


def test_a_result_that_cannot_come_back_is_done_here_without_a_traceback():
    proc = subprocess.run([sys.executable, "-c", UNPICKLABLE], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "True"
    assert "Traceback" not in proc.stderr, proc.stderr


def test_planner_jobs_from_the_environment(monkeypatch):
    monkeypatch.setenv(JOBS_VARIABLE, "2")
    assert default_jobs() == 2
    for bad in ("0", "-1", "two", ""):
        monkeypatch.setenv(JOBS_VARIABLE, bad)
        with pytest.raises(WorldError, match=f"{JOBS_VARIABLE}: must be a positive integer, got {bad!r}"):
            default_jobs()


def test_a_bad_planner_jobs_is_exit_code_2_with_one_message():
    env = {**os.environ, JOBS_VARIABLE: "many"}
    proc = subprocess.run([sys.executable, "-m", "planner", str(ROOT / "worlds" / "paper.json")], capture_output=True,
                          text=True, cwd=ROOT, timeout=120, env=env)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: environment: {JOBS_VARIABLE}: must be a positive integer, got 'many'"
    assert "Traceback" not in proc.stderr + proc.stdout


@pytest.mark.parametrize("algorithm", ["oca", "ca", "vg"])
def test_paths_planned_in_two_processes_are_the_ones_one_process_plans(algorithm):
    world = warehouse(20, seed=1, algorithm=algorithm)
    one, two = (make_planner(world).plan_all(jobs=jobs) for jobs in (1, 2))
    strip = [(r.robot_id, r.path, r.length, r.fell_back, r.graph_nodes, r.clearance_m, r.note) for r in one]
    assert strip == [(r.robot_id, r.path, r.length, r.fell_back, r.graph_nodes, r.clearance_m, r.note) for r in two]


def test_a_fleet_planned_with_two_jobs_is_the_same_plan():
    world = warehouse(20, seed=2, algorithm="oca")
    one, two = plan_fleet(world, jobs=1), plan_fleet(world, jobs=2)
    assert [(r.id, r.path, r.times) for r in one.robots] == [(r.id, r.path, r.times) for r in two.robots]
    assert [r.extras["lower_bound_s"] for r in one.robots] == [r.extras["lower_bound_s"] for r in two.robots]


def _square_then_hang_at(last: int):
    def fn(x: int) -> tuple[int, int]:
        if x == last:
            time.sleep(30)  # still at work when the parent asks for the others, and when it closes
        return x * x, os.getpid()
    return fn


def test_a_background_result_is_handed_over_as_soon_as_it_is_done():
    # the child is still at the last item when the first two are asked for: get waits for its item only
    with in_background(_square_then_hang_at(2), [0, 1, 2], 2) as pending:
        assert pending.get(1)[0] == 1 and pending.get(0)[0] == 0
        assert pending.get(0)[1] == pending.get(1)[1] != os.getpid()  # done in the child
        child = pending._child
        assert child.is_alive()  # busy with item 2
    assert not child.is_alive()  # closing stopped it: nothing waits for its last item


def _big_then_mark(marker: Path):
    def fn(x: int) -> bytes:
        if x == 1:
            marker.write_text("started")  # the child got to its second item
        return bytes(4_000_000) if x == 0 else b""  # far more than a pipe holds
    return fn


def test_a_background_child_goes_on_while_its_results_wait_to_be_read(tmp_path):
    # nothing is read from the child until its second item has started: a child sending from its working
    # thread would stand still in the send of the first (4 MB) until the parent reads, and never start it
    marker = tmp_path / "second"
    with in_background(_big_then_mark(marker), [0, 1], 2) as pending:
        for _ in range(600):
            if marker.exists():
                break
            time.sleep(0.05)
        assert marker.exists()
        assert len(pending.get(0)) == 4_000_000 and pending.get(1) == b""


def test_without_a_second_process_only_the_items_asked_for_are_done_here():
    calls = []

    def fn(x: int) -> int:
        calls.append(x)
        return -x

    pending = in_background(fn, [0, 1, 2, 3], 1)
    assert pending.get(2) == -2 and pending.get(2) == -2 and pending.get(0) == 0
    assert calls == [2, 0]  # on first asking, once, in this process
    assert in_background(fn, [], 2).get  # no items: nothing started


def test_background_failures_raise_here_and_a_dead_child_has_its_items_done_here():
    with in_background(_fails_at_odd_and_at_six, [2, 3, 4], 2) as pending:
        assert pending.get(2) == 4
        with pytest.raises(ValueError, match="item 3"):  # raised in the child: called again here, raised here
            pending.get(1)
    with in_background(_dies_in_a_child(os.getpid()), [1, 2, 3], 2) as pending:
        assert [pending.get(i) for i in range(3)] == [-1, -2, -3]


def test_a_fleet_builds_its_lower_rungs_in_the_background_and_plans_the_same(monkeypatch):
    # an OCA fleet whose searches need a lower-clearance rung (the pass's, rung 1; the local search, which
    # searches unbounded on a ladder, no longer goes further down for time): the same plan with one process
    # and with two, the rungs below the first built in another process only with two
    built: list[tuple[int, int]] = []
    build = FleetScheduler.build_roadmap

    def recorded(self, k):
        built.append((k, os.getpid()))
        return build(self, k)

    monkeypatch.setattr(FleetScheduler, "build_roadmap", recorded)
    world = warehouse(20, seed=1, algorithm="oca")
    one = plan_fleet(world, jobs=1)
    assert [k for k, _ in built] == [0, 1] and {pid for _, pid in built} == {os.getpid()}
    built.clear()
    two = plan_fleet(world, jobs=2)
    assert [(r.id, r.path, r.times) for r in one.robots] == [(r.id, r.path, r.times) for r in two.robots]
    assert {k for k, _ in built} <= {0}  # rung 0 here or in a lone-path child (unrecorded); never a lower one here


def test_the_first_robot_without_a_path_is_named_as_in_one_process():
    # 20 robots crossing an empty hall, robots 5 and 14 without a path: whichever process meets them, r05 is named
    robots = [robot(f"r{k:02d}", (2.0 + 2.0 * k, 2.0), (2.0 + 2.0 * k, 12.0)) for k in range(20)]
    walls = [(0, 0.8, 1.8, 0.2), (0, -0.8, 1.8, 0.2), (0.8, 0, 0.2, 1.8), (-0.8, 0.65, 0.2, 0.5),
             (-0.8, -0.65, 0.2, 0.5)]
    obstacles = [box(f"cage{k}-{i}", 2.0 + 2.0 * k + dx, 12.0 + dy, w, h)  # walled in, the way in 0.8 m wide:
                 for k in (5, 14) for i, (dx, dy, w, h) in enumerate(walls)]  # too narrow for 0.6 m clearance
    world = world_from_dict({"bounds": [0, 0, 42, 16], "obstacles": obstacles, "robots": robots,
                             "planner": {"algorithm": "oca", "safety_distance": 0.3,
                                         "adaptive_safety_distance": False}})
    errors = []
    for jobs in (1, 2):
        with pytest.raises(NoPathError) as info:
            make_planner(world).plan_all(jobs=jobs)
        errors.append(str(info.value))
    assert errors[0] == errors[1] and "r05" in errors[0]
