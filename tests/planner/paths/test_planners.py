"""Exact, hand-checkable cases for VG, CA (Eq. (1)) and OCA, the shared interface, and the planner CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
from shapely.geometry import LineString

import planner.paths.ca
from planner.__main__ import main
from planner.errors import NoPathError
from planner.geometry import path_clearance, path_length
from planner.paths import PLANNERS, make_planner
from planner.world import ALGORITHMS, world_from_dict


def approx_points(points):
    """Element-wise approx for a list of (x, y) points (pytest >= 9.2 no longer nests approx)."""
    return tuple(pytest.approx(p) for p in points)


def one_box_world(**planner_settings):
    """A 2 x 2 m box centred at (10, 4.8) across the line y = 5, and two boxes far from it."""
    return world_from_dict({
        "bounds": [0, 0, 20, 10],
        "obstacles": [
            {"id": "crossed", "box": {"center": [10, 4.8], "size": [2, 2]}},
            {"id": "far_a", "box": {"center": [4, 9], "size": [1, 0.5]}},
            {"id": "far_b", "box": {"center": [16, 1], "size": [1, 0.5]}},
        ],
        "robots": [{"id": "r", "start": [2, 5], "goal": [18, 5]}],
        "robot": {"radius": 0.5, "track_width": 0.4},
        "planner": {"delta": 0.1, "safety_distance": 0.2, **planner_settings},
    })


def test_ca_places_the_waypoints_of_equation_1():
    # grown box [8.5, 11.5] x [3.3, 6.3]; baseline y = 5 enters at x = 8.5 and leaves at x = 11.5;
    # m = 1.3 above, 1.7 below; delta 0.1 -> waypoints at y = 6.4 (shorter side) and y = 3.2
    result = make_planner(one_box_world(), "ca").plan("r", (2, 5), (18, 5))
    assert result.path == approx_points([(2, 5), (8.5, 6.4), (11.5, 6.4), (18, 5)])
    assert result.length == pytest.approx(2 * math.hypot(6.5, 1.4) + 3)
    assert result.obstacles_considered == 1
    assert not result.fell_back


def test_vg_touches_the_grown_corners():
    result = make_planner(one_box_world(), "vg").plan("r", (2, 5), (18, 5))
    assert result.path == approx_points([(2, 5), (8.5, 6.3), (11.5, 6.3), (18, 5)])
    assert result.length == pytest.approx(2 * math.hypot(6.5, 1.3) + 3)
    assert result.obstacles_considered == 3


def test_oca_hugs_the_inflated_obstacle_and_keeps_the_safety_distance():
    world = one_box_world()
    result = make_planner(world, "oca").plan("r", (2, 5), (18, 5))
    # inflated by 0.5 + 0.2: [8.3, 11.7] x [3.1, 6.5]
    assert result.path == approx_points([(2, 5), (8.3, 6.5), (11.7, 6.5), (18, 5)])
    assert result.length == pytest.approx(2 * math.hypot(6.3, 1.5) + 3.4)
    assert result.clearance_m == pytest.approx(0.7)
    assert path_clearance(result.path, world.obstacle_polygons()) >= 0.7 - 1e-9
    ca = make_planner(world, "ca").plan("r", (2, 5), (18, 5))
    assert len(result.path) <= len(ca.path)


def test_ca_link_blocked_off_the_baseline_is_refined_not_crossed():
    # a wall above the box blocks the link from the upper waypoints straight to the goal
    world = world_from_dict({
        "bounds": [0, 0, 20, 10],
        "obstacles": [
            {"id": "crossed", "box": {"center": [10, 4.8], "size": [2, 2]}},
            {"id": "blocker", "box": {"center": [14.5, 6.6], "size": [0.6, 1.6]}},
        ],
        "robots": [{"id": "r", "start": [2, 5], "goal": [18, 5]}],
        "robot": {"radius": 0.5, "track_width": 0.4},
    })
    cs = make_planner(world, "ca").cspace
    assert not cs.segment_free((11.5, 6.4), (18, 5))  # the paper's plain link would hit the blocker
    result = make_planner(world, "ca").plan("r", (2, 5), (18, 5))
    assert cs.path_free(result.path)
    assert path_clearance(result.path, world.obstacle_polygons()) >= 0.5 - 1e-9
    assert not result.fell_back


def test_ca_reports_its_fallback_to_vg(monkeypatch):
    monkeypatch.setattr(planner.paths.ca, "MAX_REFINEMENTS", 0)  # CA gives up at once
    world = one_box_world()
    result = make_planner(world, "ca").plan("r", (2, 5), (18, 5))
    assert result.fell_back and "VG answered" in result.note
    assert result.length == pytest.approx(make_planner(world, "vg").plan("r", (2, 5), (18, 5)).length)


def corridor_world(adaptive: bool):
    """A 1.5 m gap between two walls: fits the 0.5 m robot (1.0 m) but not radius + D_s = 0.9 m (1.8 m)."""
    return world_from_dict({
        "bounds": [0, 0, 20, 10],
        "obstacles": [
            {"id": "upper", "polygon": [[9, 5.75], [11, 5.75], [11, 10], [9, 10]]},
            {"id": "lower", "polygon": [[9, 0], [11, 0], [11, 4.25], [9, 4.25]]},
        ],
        "robots": [{"id": "r", "start": [2, 5], "goal": [18, 5]}],
        "robot": {"radius": 0.5, "track_width": 0.4},
        "planner": {"safety_distance": 0.4, "adaptive_safety_distance": adaptive},
    })


def test_oca_says_when_no_path_keeps_the_safety_distance():
    with pytest.raises(NoPathError, match=r"robot 'r': no path keeps the safety distance D_s = 0.4 m"):
        make_planner(corridor_world(False), "oca").plan("r", (2, 5), (18, 5))


@pytest.mark.parametrize("end, label", [((9.2, 2), "start"), ((8.6, 2), "start"), ((18, 9.7), "goal")])
def test_oca_refuses_an_end_closer_than_the_radius(end, label):
    # OCA checks an end at the radius only where it is not free at radius + D_s already: an end inside a wall,
    # within the radius of one, or within the radius of the hall's walls is still refused, and so named
    planner = make_planner(corridor_world(False), "oca")
    start, goal = (end, (18, 5)) if label == "start" else ((2, 5), end)
    with pytest.raises(NoPathError, match=rf"robot 'r': {label} \[.*\] is closer than 0.5 m to an obstacle or wall"):
        planner.plan("r", start, goal)


def test_oca_adaptive_safety_distance_uses_the_largest_that_fits():
    world = corridor_world(True)
    result = make_planner(world, "oca").plan("r", (2, 5), (18, 5))
    # the gap is 1.5 m: half of it, 0.75 m, is the largest clearance; D_s = 0.25 m (bisection resolution 0.4 / 2^12)
    assert result.safety_distance_m == pytest.approx(0.25, abs=0.4 / 2 ** 12)
    assert result.safety_distance_m <= 0.25
    assert "lowered" in result.note
    assert path_clearance(result.path, world.obstacle_polygons()) >= result.clearance_m - 1e-6
    assert result.clearance_m == pytest.approx(0.5 + result.safety_distance_m)


#: The variants the contract test runs, named explicitly (a list read from a registry can silently shrink).
CONTRACT_VARIANTS = ("vg", "ca", "oca")


def test_the_contract_covers_every_planner():
    assert set(CONTRACT_VARIANTS) == set(PLANNERS) == set(ALGORITHMS)


def test_pytest_collects_the_contract_test_for_all_three_planners():
    """What pytest really runs, not what the list says: collect the contract test and read its ids."""
    here = Path(__file__).resolve()
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
                           f"{here}::test_every_planner_honours_the_shared_contract"],
                          capture_output=True, text=True, cwd=here.parents[3])
    ids = sorted(line.split("[")[1].rstrip("]") for line in proc.stdout.splitlines() if "shared_contract[" in line)
    assert ids == ["ca", "oca", "vg"], proc.stdout + proc.stderr


@pytest.mark.parametrize("algorithm", CONTRACT_VARIANTS)
def test_every_planner_honours_the_shared_contract(algorithm):
    world = one_box_world()
    p = make_planner(world, algorithm)
    (result,) = p.plan_all()
    assert result.algorithm == algorithm and result.robot_id == "r"
    assert result.path[0] == (2, 5) and result.path[-1] == (18, 5)
    assert result.length == pytest.approx(path_length(result.path))
    assert result.graph_nodes >= 2 and result.planning_time_s > 0 and p.build_time_s > 0  # measured, not defaulted
    assert result.clearance_m >= world.robot.radius - 1e-9
    assert path_clearance(result.path, world.obstacle_polygons()) >= result.clearance_m - 1e-6
    assert p.cspace.path_free(result.path)
    assert not LineString(result.path).intersects(world.obstacles[0].polygon)


def test_start_exactly_on_a_grown_side_is_a_valid_query():
    world = one_box_world()
    for algorithm in ("vg", "ca", "oca"):
        r = make_planner(world, algorithm).plan("r", (8.5, 2.0), (11.5, 8.0))  # x = 8.5 is the grown left side
        assert r.path[0] == (8.5, 2.0)
        assert path_clearance(r.path, world.obstacle_polygons()) >= 0.5 - 1e-6


# ---- command line ------------------------------------------------------------------------------------------

def write_world(tmp_path, world):
    path = tmp_path / "w.json"
    path.write_text(json.dumps(world.to_dict()))
    return path


def test_cli_prints_table_1_for_all_planners(tmp_path, capsys):
    path = write_world(tmp_path, one_box_world())
    assert main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "Robot r: (2.00, 5.00) -> (18.00, 5.00)" in out
    assert "S -> (8.50, 6.40) -> (11.50, 6.40) -> G" in out  # CA's waypoint sequence
    for name in ("VG ", "CA ", "OCA"):
        assert name in out


def test_cli_json_plan_has_paths_times_and_settings(tmp_path, capsys):
    path = write_world(tmp_path, one_box_world())
    assert main([str(path), "--json", "--algorithm", "vg"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["algorithm"] == "vg" and plan["world"] == "world"  # the name inside the file wins
    assert plan["robot"]["radius"] == 0.5 and plan["planner"]["delta"] == 0.1
    (robot,) = plan["robots"]
    assert len(robot["path"]) == len(robot["times"])
    assert robot["times"] == sorted(robot["times"])
    assert robot["length"] == pytest.approx(2 * math.hypot(6.5, 1.3) + 3)


def test_cli_plot_writes_a_png(tmp_path, capsys):
    path = write_world(tmp_path, one_box_world())
    png = tmp_path / "fig.png"
    assert main([str(path), "--plot", str(png)]) == 0
    image = cv2.imread(str(png))
    assert image is not None and image.shape[1] == 1600 and (image < 250).any()


def test_cli_bad_input_exits_2_with_one_clear_line(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"bounds": [0, 0, 10, 10], "obstacles": [], "robots": [{"id": "a", "start": [1, 1]}]}')
    assert main([str(bad)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {bad}: robots[0] (id 'a').goal: missing\n"
    assert main([str(tmp_path / "missing.json")]) == 2
    assert "file not found" in capsys.readouterr().err


def test_cli_no_path_at_the_safety_distance_exits_1(tmp_path, capsys):
    path = write_world(tmp_path, corridor_world(False))
    assert main([str(path), "--algorithm", "oca"]) == 1
    assert "no path keeps the safety distance" in capsys.readouterr().err


@pytest.mark.parametrize("algorithm", ["vg", "ca", "oca"])
def test_a_robot_already_at_its_goal_gets_a_zero_length_path(algorithm):
    result = make_planner(one_box_world(), algorithm).plan("r", (2, 5), (2, 5))
    assert result.path[0] == result.path[-1] == (2, 5) and result.length == 0.0
