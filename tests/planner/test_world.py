"""World files: every kind of bad input gets one exact message naming the file, the robot or obstacle and the
problem."""

from __future__ import annotations

import copy
import glob
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from planner import load_world
from planner.errors import WorldError
from planner.world import world_from_dict

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(glob.glob(str(ROOT / "worlds" / "*.json")))
assert len(SHIPPED) >= 10, "the shipped worlds were not found: tests over them would silently vanish"

#: A small valid world: a 2 m block in the middle of a 10 m room, two robots crossing diagonally.
BASE = {
    "bounds": [0.0, 0.0, 10.0, 10.0],
    "obstacles": [{"id": "block", "polygon": [[4, 4], [6, 4], [6, 6], [4, 6]]}],
    "robots": [
        {"id": "r1", "start": [1.0, 1.0], "goal": [9.0, 9.0]},
        {"id": "r2", "start": [1.0, 9.0], "goal": [9.0, 1.0]},
    ],
}


def write(tmp_path: Path, data, name: str = "bad.json") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return path


def error_of(tmp_path: Path, change) -> tuple[str, str]:
    """Load BASE after change(data) from a file; return (message, file path)."""
    data = copy.deepcopy(BASE)
    change(data)
    path = write(tmp_path, data)
    with pytest.raises(WorldError) as info:
        load_world(path)
    return str(info.value), str(path)


def test_base_world_is_valid(tmp_path):
    world = load_world(write(tmp_path, BASE, "good.json"))
    assert world.name == "good"
    assert [r.id for r in world.robots] == ["r1", "r2"]
    assert world.obstacles[0].vertices == ((4.0, 4.0), (6.0, 4.0), (6.0, 6.0), (4.0, 6.0))
    assert world.robot.radius == 0.3 and world.planner.algorithm == "oca"


# -- file level ------------------------------------------------------------------------------------------------


def test_not_json(tmp_path):
    path = write(tmp_path, '{"bounds": [0, 0, 10, 10],\n  robots: []}')
    with pytest.raises(WorldError) as info:
        load_world(path)
    assert str(info.value) == (f"{path}: not valid JSON: line 2 column 3: "
                               "Expecting property name enclosed in double quotes")


def test_file_not_found(tmp_path):
    path = tmp_path / "nowhere.json"
    with pytest.raises(WorldError) as info:
        load_world(path)
    assert str(info.value) == f"{path}: file not found"


def test_top_level_not_an_object(tmp_path):
    path = write(tmp_path, "[1, 2]")
    with pytest.raises(WorldError) as info:
        load_world(path)
    assert str(info.value) == f"{path}: the top level must be a JSON object, got list"


# -- missing and unknown fields ----------------------------------------------------------------------------------


def test_missing_bounds(tmp_path):
    message, path = error_of(tmp_path, lambda d: d.pop("bounds"))
    assert message == f"{path}: bounds: missing"


def test_missing_robot_goal_names_the_robot(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][1].pop("goal"))
    assert message == f"{path}: robots[1] (id 'r2').goal: missing"


def test_missing_obstacle_id(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["obstacles"][0].pop("id"))
    assert message == f"{path}: obstacles[0].id: missing"


def test_obstacle_without_shape(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["obstacles"][0].pop("polygon"))
    assert message == f"{path}: obstacles[0] (id 'block'): needs exactly one of 'polygon' or 'box'"


def test_unknown_top_level_field(tmp_path):
    message, path = error_of(tmp_path, lambda d: d.update(colour="red"))
    assert message.startswith(f"{path}: (top level): unknown field 'colour' (allowed: name, description,")


def test_unknown_robot_field_names_the_robot(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][1].update(speed=2))
    assert message == f"{path}: robots[1]: unknown field 'speed' (allowed: id, start, goal, start_heading)"


def test_unknown_planner_setting(tmp_path):
    message, path = error_of(tmp_path, lambda d: d.update(planner={"delat": 0.1}))
    assert message == (f"{path}: planner: unknown field 'delat' "
                       "(allowed: algorithm, delta, safety_distance, adaptive_safety_distance)")


def test_unknown_box_field_names_the_obstacle(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["obstacles"].append(
        {"id": "crate", "box": {"center": [8, 5], "size": [1, 1], "angle": 0.5}}))
    assert message == f"{path}: obstacles[1] (id 'crate').box: unknown field 'angle' (allowed: center, size, yaw)"


# -- values ------------------------------------------------------------------------------------------------------


def test_point_not_a_pair(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][0].update(start="1,1"))
    assert message == f'{path}: robots[0] (id \'r1\').start: must be [x, y], got "1,1"'


def test_coordinate_not_finite(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["obstacles"][0]["polygon"][2].__setitem__(0, "6"))
    assert message == f'{path}: obstacles[0] (id \'block\').polygon[2][0]: must be a finite number, got "6"'


def test_bounds_inverted(tmp_path):
    message, path = error_of(tmp_path, lambda d: d.update(bounds=[10, 0, 0, 10]))
    assert message == f"{path}: bounds: needs xmin < xmax and ymin < ymax, got [10, 0, 0, 10]"


def test_negative_radius(tmp_path):
    message, path = error_of(tmp_path, lambda d: d.update(robot={"radius": -0.3}))
    assert message == f"{path}: robot.radius: must be > 0, got -0.3"


def test_settings_name_the_section_and_the_field(tmp_path):
    message, path = error_of(tmp_path, lambda d: d.update(robot={"max_speed": True}))
    assert message == f"{path}: robot.max_speed: must be a finite number, got true"
    message, path = error_of(tmp_path, lambda d: d.update(robot={"track_width": 0.7}))
    assert message == f"{path}: robot.track_width: 0.7 m must be less than the footprint diameter 0.6 m"
    message, path = error_of(tmp_path, lambda d: d.update(planner={"delta": -0.1}))
    assert message == f"{path}: planner.delta: must be >= 0, got -0.1"


def test_box_size_and_heading_are_checked(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["obstacles"].append(
        {"id": "crate", "box": {"center": [8, 5], "size": [1, 0]}}))
    assert message == f"{path}: obstacles[1] (id 'crate').box.size[1]: must be > 0, got 0"
    message, path = error_of(tmp_path, lambda d: d["robots"][1].update(start_heading="east"))
    assert message == f'{path}: robots[1] (id \'r2\').start_heading: must be a finite number or null, got "east"'


def test_unknown_algorithm(tmp_path):
    message, path = error_of(tmp_path, lambda d: d.update(planner={"algorithm": "rrt"}))
    assert message == f"{path}: planner.algorithm: must be one of vg, ca, oca, got 'rrt'"


# -- polygons ----------------------------------------------------------------------------------------------------


def test_self_intersecting_polygon_names_the_obstacle_and_the_crossing(tmp_path):
    bowtie = [[4, 4], [6, 6], [6, 4], [4, 6]]  # the two diagonals cross at (5, 5)
    message, path = error_of(tmp_path, lambda d: d["obstacles"][0].update(polygon=bowtie))
    assert message == f"{path}: obstacles[0] (id 'block').polygon: is not a simple polygon: Self-intersection[5 5]"


def test_too_few_vertices(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["obstacles"][0].update(polygon=[[4, 4], [6, 4]]))
    assert message == f"{path}: obstacles[0] (id 'block').polygon: must be a list of at least 3 [x, y] vertices"


def test_zero_area_polygon(tmp_path):
    flat = [[4, 4], [5, 4], [6, 4]]
    message, path = error_of(tmp_path, lambda d: d["obstacles"][0].update(polygon=flat))
    assert message.startswith(f"{path}: obstacles[0] (id 'block').polygon: ")
    assert "zero area" in message or "not a simple polygon" in message


def test_closed_ring_is_accepted(tmp_path):
    data = copy.deepcopy(BASE)
    data["obstacles"][0]["polygon"].append([4, 4])
    world = load_world(write(tmp_path, data, "closed.json"))
    assert len(world.obstacles[0].vertices) == 4


def test_box_shorthand_corners(tmp_path):
    data = copy.deepcopy(BASE)
    data["obstacles"][0] = {"id": "block", "box": {"center": [5, 5], "size": [2, 1], "yaw": math.pi / 2}}
    world = load_world(write(tmp_path, data, "box.json"))
    corners = sorted((round(x, 9), round(y, 9)) for x, y in world.obstacles[0].vertices)
    assert corners == [(4.5, 4.0), (4.5, 6.0), (5.5, 4.0), (5.5, 6.0)]


# -- starts and goals --------------------------------------------------------------------------------------------


def test_start_inside_obstacle(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][0].update(start=[5.0, 5.0]))
    assert message == f"{path}: robots[0] (id 'r1').start: [5, 5] is inside obstacle 'block'"


def test_goal_inside_obstacle(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][1].update(goal=[4.5, 5.5]))
    assert message == f"{path}: robots[1] (id 'r2').goal: [4.5, 5.5] is inside obstacle 'block'"


def test_start_closer_to_obstacle_than_radius(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][0].update(start=[3.8, 5.0]))
    assert message == (f"{path}: robots[0] (id 'r1').start: [3.8, 5] is 0.200 m from obstacle 'block', "
                       "closer than the robot radius 0.3 m")


def test_start_exactly_radius_from_obstacle_is_accepted(tmp_path):
    data = copy.deepcopy(BASE)
    data["robots"][0]["start"] = [3.7, 5.0]  # on the grown boundary: touching is allowed
    assert load_world(write(tmp_path, data, "touch.json")).robots[0].start == (3.7, 5.0)


def test_goal_closer_to_wall_than_radius(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][0].update(goal=[9.9, 9.0]))
    assert message == (f"{path}: robots[0] (id 'r1').goal: [9.9, 9] is 0.100 m from the wall, "
                       "closer than the robot radius 0.3 m")


def test_start_outside_bounds(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][1].update(start=[11.0, 5.0]))
    assert message == f"{path}: robots[1] (id 'r2').start: [11, 5] is outside the bounds [0.0, 0.0, 10.0, 10.0]"


def test_two_robots_start_on_top_of_each_other(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][1].update(start=[1.0, 1.2]))
    assert message == (f"{path}: robots (ids 'r1' and 'r2').start: the two robots start 0.200 m apart, "
                       "closer than a body (2 x radius = 0.6 m): they overlap")


def test_two_robots_share_a_goal(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][1].update(goal=[9.0, 9.0]))
    assert message == (f"{path}: robots (ids 'r1' and 'r2').goal: the two robots end 0.000 m apart, "
                       "closer than a body (2 x radius = 0.6 m): they overlap")


def test_unreachable_goal_behind_a_wall(tmp_path):
    wall = {"id": "wall", "polygon": [[7, 0], [7.5, 0], [7.5, 10], [7, 10]]}
    message, path = error_of(tmp_path, lambda d: d["obstacles"].append(wall))
    assert message == (f"{path}: robots[0] (id 'r1').goal: [9.0, 9.0] cannot be reached from the start [1.0, 1.0]: "
                       "no gap wide enough for a robot of radius 0.3 m")


def test_unreachable_goal_behind_a_gap_narrower_than_the_robot(tmp_path):
    # a 0.5 m gap between two wall pieces: narrower than the 0.6 m body, so the east side is cut off
    walls = [{"id": "wall_s", "polygon": [[7, 0], [7.5, 0], [7.5, 4.75], [7, 4.75]]},
             {"id": "wall_n", "polygon": [[7, 5.25], [7.5, 5.25], [7.5, 10], [7, 10]]}]
    message, path = error_of(tmp_path, lambda d: d["obstacles"].extend(walls))
    assert message.startswith(f"{path}: robots[0] (id 'r1').goal: [9.0, 9.0] cannot be reached")
    data = copy.deepcopy(BASE)
    data["obstacles"].extend(walls)
    data["robot"] = {"radius": 0.2, "track_width": 0.3}  # a smaller robot fits through the 0.5 m gap
    assert load_world(write(tmp_path, data, "small.json")).robot.radius == 0.2


def test_duplicate_robot_id(tmp_path):
    message, path = error_of(tmp_path, lambda d: d["robots"][1].update(id="r1"))
    assert message == f"{path}: robots[1].id: duplicate id 'r1'"


def test_duplicate_obstacle_id(tmp_path):
    crate = {"id": "block", "box": {"center": [8, 5], "size": [0.5, 0.5]}}
    message, path = error_of(tmp_path, lambda d: d["obstacles"].append(crate))
    assert message == f"{path}: obstacles[1].id: duplicate id 'block'"


def test_error_carries_parts():
    with pytest.raises(WorldError) as info:
        world_from_dict({**BASE, "robots": []}, source="mem.json")
    err = info.value
    assert (err.source, err.where, err.problem) == ("mem.json", "robots", "must be a non-empty list")
    assert isinstance(err, ValueError)


def test_cli_reports_a_bad_world_with_exit_code_2(tmp_path):
    data = copy.deepcopy(BASE)
    data["robots"][0]["start"] = [5.0, 5.0]
    path = write(tmp_path, data)
    proc = subprocess.run([sys.executable, "-m", "planner", str(path)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert f"{path}: robots[0] (id 'r1').start: [5, 5] is inside obstacle 'block'" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


# -- shipped worlds ----------------------------------------------------------------------------------------------


def test_all_required_worlds_are_shipped():
    names = {Path(p).stem for p in SHIPPED}
    assert {"warehouse", "paper", "u_trap", "corridor", "offset_block", "cluttered", "degenerate",
            "far_origin"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: Path(p).stem)
def test_shipped_world_loads_and_round_trips(path):
    world = load_world(path)
    again = world_from_dict(world.to_dict(), source=path)
    assert again.obstacles == world.obstacles and again.robots == world.robots
    assert again.robot == world.robot and again.planner == world.planner and again.bounds == world.bounds


def test_generator_reproduces_the_shipped_files(tmp_path):
    sys.path.insert(0, str(ROOT / "worlds"))
    try:
        import generate
    finally:
        sys.path.pop(0)
    for written in generate.write_all(tmp_path):
        shipped = ROOT / "worlds" / written.name
        assert written.read_text() == shipped.read_text(), f"{shipped.name} differs from `python worlds/generate.py`"


def test_warehouse_is_realistic():
    world = load_world(ROOT / "worlds" / "warehouse.json")
    xmin, ymin, xmax, ymax = world.bounds
    assert (xmax - xmin, ymax - ymin) == (30.0, 20.0)
    assert len(world.robots) >= 8
    racks = [o.polygon for o in world.obstacles if o.id.startswith("rack")]
    assert len(racks) == 10
    for rack in racks:
        x0, y0, x1, y1 = rack.bounds
        assert (round(x1 - x0, 9), round(y1 - y0, 9)) == (10.0, 1.0)
    # every two racks are at least 2 m apart (aisles wide enough for two robots of radius 0.3 m to pass)
    gaps = [a.distance(b) for i, a in enumerate(racks) for b in racks[i + 1:]]
    assert min(gaps) == pytest.approx(2.0)
    assert 2 * (world.robot.radius + world.planner.safety_distance) < min(gaps)


def test_paper_world_matches_the_paper():
    world = load_world(ROOT / "worlds" / "paper.json")
    assert (len(world.robots), len(world.obstacles)) == (3, 6)
    from shapely.geometry import LineString

    crossed = {r.id: {o.id for o in world.obstacles if LineString([r.start, r.goal]).intersects(o.polygon)}
               for r in world.robots}
    assert crossed == {"R1": {"O1", "O3", "O4"}, "R2": {"O3"}, "R3": {"O2", "O3", "O5"}}
