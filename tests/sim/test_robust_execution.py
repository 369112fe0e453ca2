"""Deviation in physics: a stall run into under open execution (the negative control) and waited for under the
dependency graph; seeded random stalls on fleets; every bad fault refused; robots sized by their radius alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import sim.run as run
from planner import load_world, plan_fleet
from planner.scenarios import warehouse
from sim.config import SimConfig
from sim.faults import Fault, random_stalls
from sim.simulation import allowance, default_time_limit, simulate

ROOT = Path(__file__).resolve().parents[2]
#: Two robots whose straight paths cross at (5, 5); the plan sends one through first.
CROSSING = {"name": "crossing", "bounds": [0, 0, 10, 10], "obstacles": [],
            "robots": [{"id": "a", "start": [1, 5], "goal": [9, 5]}, {"id": "b", "start": [5, 1], "goal": [5, 9]}]}


def write(tmp_path, data, name="w.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def crossing_stall(tmp_path):
    """A 6 s stall of the robot that crosses first, on the crossing: without coordination the other runs into it."""
    world = load_world(write(tmp_path, CROSSING))
    plan = plan_fleet(world)
    def passes_centre(robot):  # when the robot's plan reaches the crossing
        ts = np.linspace(0.0, robot.arrival_time, 2000)
        x = np.interp(ts, robot.times, [q[0] for q in robot.path])
        y = np.interp(ts, robot.times, [q[1] for q in robot.path])
        return float(ts[np.flatnonzero(np.hypot(x - 5, y - 5) <= 0.1)[0]])

    first = min(plan.robots, key=passes_centre)
    return world, first.id, f"{first.id}:stall:{passes_centre(first):.2f}:6"


@pytest.mark.slow
def test_a_stall_under_open_execution_is_run_into_and_exits_1(tmp_path, capsys):
    world, stalled, fault = crossing_stall(tmp_path)
    out = tmp_path / "open"
    code = run.main([str(tmp_path / "w.json"), "--no-video", "--out", str(out), "--execution", "open",
                     "--fault", fault])
    metrics = json.loads((out / "metrics.json").read_text())
    assert code == 1 and metrics["contacts"]["robot_robot"] > 0
    assert metrics["execution"] == "open" and metrics["faults"][0]["robot"] == stalled
    assert "robot-robot contact" in capsys.readouterr().out


@pytest.mark.slow
def test_the_same_stall_under_adg_is_waited_for_and_exits_0(tmp_path):
    world, stalled, fault = crossing_stall(tmp_path)
    out = tmp_path / "adg"
    code = run.main([str(tmp_path / "w.json"), "--no-video", "--out", str(out), "--fault", fault])
    metrics = json.loads((out / "metrics.json").read_text())
    assert code == 0, metrics
    assert metrics["contacts"]["robot_robot"] == 0 and metrics["contacts"]["robot_obstacle"] == 0
    assert all(r["reached"] for r in metrics["robots"])
    other = next(r for r in metrics["robots"] if r["id"] != stalled)
    assert other["dependency_wait_s"] > 2.0  # it waited for the stalled robot instead of driving into it
    assert metrics["execution_graph"]["dependencies"] >= 1


@pytest.mark.slow
@pytest.mark.parametrize("fleet, seed", [("warehouse", 0), ("warehouse", 1), ("random-20", 0), ("random-20", 1)])
def test_seeded_random_stalls_leave_no_contact_under_adg(fleet, seed):
    world = load_world(ROOT / "worlds" / "warehouse.json") if fleet == "warehouse" else warehouse(
        20, seed=2, algorithm="oca")
    plan = plan_fleet(world)
    makespan = max(r.arrival_time for r in plan.robots)
    faults = random_stalls(3, [r.id for r in plan.robots], makespan, seed=seed)
    result = simulate(world, plan, config=SimConfig().with_changes(faults=faults))
    assert result.robot_robot_contacts == 0 and result.robot_obstacle_contacts == 0, result.contact_events
    assert all(r.reached for r in result.robots) and result.passed, result.failures


@pytest.mark.parametrize("fault, message", [
    ("zz:stall:1:2", "--fault[0]: unknown robot 'zz'"),
    ("a:stall:-1:2", "start_s must be a finite number >= 0"),
    ("a:stall:nan:2", "start_s must be a finite number >= 0"),
    ("a:stall:1:inf", "duration_s must be a finite number >= 0"),
    ("a:fly:1:2", "unknown fault kind 'fly'"),
    ("a:slow:1:2:3", "out of range for slow"),
    ("a:slip:1:2:-1", "out of range for slip"),
    ("a:stall", "expected ROBOT:KIND:START_S:DURATION_S[:VALUE]"),
])
def test_every_bad_fault_exits_2_with_one_message(tmp_path, capsys, fault, message):
    path = write(tmp_path, CROSSING)
    assert run.main([str(path), "--no-video", "--out", str(tmp_path / "o"), "--fault", fault]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("faults, message", [
    ([{"robot": "zz", "kind": "stall", "start_s": 1, "duration_s": 2}], "sim.faults[0]: unknown robot 'zz'"),
    (["a:stall:1:2", {"robot": "a", "kind": "slow", "start_s": 1, "duration_s": 2, "value": 0}],
     "sim.faults[1]: VALUE 0 is out of range for slow"),
    ({"robot": "a"}, "sim.faults: must be a list of faults"),
])
def test_bad_world_faults_exit_2(tmp_path, capsys, faults, message):
    path = write(tmp_path, {**CROSSING, "sim": {"faults": faults}})
    assert run.main([str(path), "--no-video", "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err


def test_random_faults_must_not_be_negative(tmp_path, capsys):
    path = write(tmp_path, CROSSING)
    assert run.main([str(path), "--no-video", "--random-faults", "-1"]) == 2
    assert "--random-faults: must be >= 0" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("radius", [0.1, 0.2, 0.5])
def test_a_world_that_gives_only_the_radius_plans_and_simulates(tmp_path, radius):
    data = {"name": f"r{radius}", "bounds": [0, 0, 12, 8],
            "obstacles": [{"id": "box", "box": {"center": [6, 4], "size": [2, 2]}}],
            "robots": [{"id": "a", "start": [1.5, 4], "goal": [10.5, 4]}, {"id": "b", "start": [10.5, 1.5],
                                                                          "goal": [1.5, 6.5]}],
            "robot": {"radius": radius}}
    out = tmp_path / "out"
    assert run.main([str(write(tmp_path, data)), "--no-video", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert all(r["reached"] for r in metrics["robots"]) and metrics["contacts"]["robot_obstacle"] == 0


def test_fault_allowance_counts_durations_and_one_stop_and_start_per_stall():
    world = load_world(ROOT / "worlds" / "paper.json")
    plan = plan_fleet(world)
    faults = (Fault("R1", "stall", 1.0, 4.0), Fault("R2", "slow", 0, 3.0, 0.5))
    # 4 s stall + 1 m/s / 1 m/s^2 to stop and start again, and the 3 s slow-down
    assert allowance(world, faults) == pytest.approx(8.0)
    assert default_time_limit(plan, allowance(world, faults)) == pytest.approx(default_time_limit(plan) + 8.0)
