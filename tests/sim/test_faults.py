"""Fault specifications: the command-line and world-file forms, every bad input named, the random stalls."""

from __future__ import annotations

import pytest

from planner.errors import WorldError
from sim.faults import Fault, check_robots, fault_allowance, fault_from_data, parse_fault, random_stalls


def test_the_three_kinds_parse_exactly():
    assert parse_fault("r1:stall:4:5") == Fault("r1", "stall", 4.0, 5.0)
    assert parse_fault("r1:slow:0:2.5:0.5") == Fault("r1", "slow", 0.0, 2.5, 0.5)
    assert parse_fault("r1:slip:10:1:0.05") == Fault("r1", "slip", 10.0, 1.0, 0.05)
    assert parse_fault("r1:slow:0:2.5:0.5").spec() == "r1:slow:0:2.5:0.5"
    assert fault_from_data({"robot": "r1", "kind": "slow", "start_s": 1, "duration_s": 2, "value": 0.5}) == \
        Fault("r1", "slow", 1, 2, 0.5)
    assert fault_from_data("r1:stall:4:5") == Fault("r1", "stall", 4.0, 5.0)


@pytest.mark.parametrize("text, message", [
    ("r1:stall:4", "expected ROBOT:KIND:START_S:DURATION_S[:VALUE]"),
    ("r1:jump:4:5", "unknown fault kind 'jump'"),
    ("r1:stall:-1:5", "start_s must be a finite number >= 0"),
    ("r1:stall:nan:5", "start_s must be a finite number >= 0"),
    ("r1:stall:inf:5", "start_s must be a finite number >= 0"),
    ("r1:stall:1:0", "duration_s must be > 0"),
    ("r1:stall:1:x", "DURATION_S 'x' is not a number"),
    ("r1:stall:1:2:0.5", "a stall takes no VALUE"),
    ("r1:slow:1:2", "a slow needs a VALUE"),
    ("r1:slow:1:2:0", "VALUE 0.0 is out of range for slow (0 < VALUE <= 1)"),
    ("r1:slow:1:2:1.5", "out of range for slow"),
    ("r1:slip:1:2:-0.1", "out of range for slip (0 <= VALUE <= 10)"),
    (":stall:1:2", "the robot id is empty"),
])
def test_every_bad_fault_is_named(text, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                       .replace("]", r"\]")):
        parse_fault(text)


def test_bad_world_entries_are_named():
    with pytest.raises(ValueError, match="unknown field 'when'"):
        fault_from_data({"robot": "r1", "kind": "stall", "start_s": 1, "duration_s": 2, "when": 3})
    with pytest.raises(ValueError, match="missing field 'duration_s'"):
        fault_from_data({"robot": "r1", "kind": "stall", "start_s": 1})
    with pytest.raises(ValueError, match="must be a fault string or object"):
        fault_from_data(3)
    with pytest.raises(WorldError, match=r"w.json: sim.faults\[1\]: unknown robot 'r9'"):
        check_robots([Fault("r1", "stall", 1, 2), Fault("r9", "stall", 1, 2)], ["r1", "r2"], source="w.json",
                     where="sim.faults")


def test_random_stalls_follow_the_documented_distribution():
    ids = [f"r{k}" for k in range(10)]
    faults = random_stalls(400, ids, 50.0, seed=7)
    assert faults == random_stalls(400, ids, 50.0, seed=7) and faults != random_stalls(400, ids, 50.0, seed=8)
    assert {f.kind for f in faults} == {"stall"} and {f.robot for f in faults} == set(ids)
    assert all(0 <= f.start_s < 50 and 1 <= f.duration_s <= 8 for f in faults)
    starts = sorted(f.start_s for f in faults)
    assert starts[100] < 20 < starts[300]  # spread over the whole makespan, not bunched
    assert list(starts) == [f.start_s for f in faults]
    assert fault_allowance(faults[:2]) == pytest.approx(faults[0].duration_s + faults[1].duration_s)
