"""The CLI (exit codes, metrics.json written whole with exactly its fields) and the headless video."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

import sim.run as run
from planner.atomic import write_json_atomically
from planner.fleet.schedule import ScheduleSettings, timed_path
from planner.plan import FleetPlan, RobotPlan
from sim.config import RenderConfig
from sim.render import Camera, video_to_gif

ROOT = Path(__file__).resolve().parents[2]

WORLD = {"name": "tiny", "bounds": [0, 0, 6, 4],
         "obstacles": [{"id": "box", "box": {"center": [3, 2], "size": [1, 1]}}],
         "robots": [{"id": "r1", "start": [1, 1], "goal": [5, 3]}, {"id": "r2", "start": [5, 1], "goal": [1, 3]}]}

TOP_FIELDS = {"world", "algorithm", "sim_time_s", "wall_time_s", "real_time_factor", "execution", "execution_graph",
              "faults", "contacts", "robots"}
ROBOT_FIELDS = {"id", "reached", "arrival_time_s", "planned_arrival_time_s", "delay_s", "dependency_wait_s",
                "max_arrival_deviation_s", "min_clearance_m", "distance_travelled_m"}


def write_world(tmp_path, data=WORLD, name="tiny.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_bad_input_exits_2(tmp_path, capsys):
    assert run.main([str(tmp_path / "missing.json"), "--no-video", "--out", str(tmp_path)]) == 2
    assert "file not found" in capsys.readouterr().err
    bad = write_world(tmp_path, {**WORLD, "sim": {"fps": -1}}, "bad.json")
    assert run.main([str(bad), "--no-video", "--out", str(tmp_path)]) == 2
    assert "sim.fps" in capsys.readouterr().err
    good = write_world(tmp_path)
    assert run.main([str(good), "--size", "big", "--out", str(tmp_path)]) == 2
    assert "--size" in capsys.readouterr().err
    assert run.main([str(good), "--size", "30x30", "--out", str(tmp_path)]) == 2
    assert run.main([str(good), "--algorithm", "nope"]) == 2
    assert not list(tmp_path.glob("*/metrics.json")) and not (tmp_path / "metrics.json").exists()


def test_help_exits_0(capsys):
    assert run.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert f"default {RenderConfig().fps}" in text and f"{RenderConfig().width}x{RenderConfig().height}" in text


def test_output_names_come_from_world_algorithm_and_seed():
    assert run.output_stem("warehouse", "oca", 0) == "warehouse"
    assert run.output_stem("warehouse", "ca", 2) == "warehouse-ca-seed2"


def test_atomic_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "m" / "metrics.json"
    write_json_atomically(target, {"a": 1})
    with pytest.raises(TypeError):
        write_json_atomically(target, {"a": object()})  # not serialisable: the old file must survive
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in target.parent.iterdir()] == ["metrics.json"]


@pytest.mark.slow
def test_run_passes_writes_metrics_and_summary(tmp_path, capsys):
    world = write_world(tmp_path)
    out = tmp_path / "out"
    assert run.main([str(world), "--no-video", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == TOP_FIELDS
    assert set(metrics["contacts"]) == {"robot_obstacle", "robot_robot", "events"}
    assert [set(r) for r in metrics["robots"]] == [ROBOT_FIELDS, ROBOT_FIELDS]
    assert (metrics["world"], metrics["algorithm"]) == ("tiny", "oca")
    assert all(r["reached"] for r in metrics["robots"])
    assert metrics["real_time_factor"] == pytest.approx(metrics["sim_time_s"] / metrics["wall_time_s"], rel=0.02)
    text = capsys.readouterr().out
    assert "tiny · oca · seed 0: PASS" in text and re.search(r"r1\s+yes", text)
    assert "contacts: robot-obstacle 0, robot-robot 0" in text


@pytest.mark.slow
def test_run_into_an_obstacle_exits_1(tmp_path, monkeypatch, capsys):
    """A plan straight through the box (injected in place of the planner): contact counted, exit code 1."""
    world_path = write_world(tmp_path, {**WORLD, "robots": [{"id": "r1", "start": [1, 2], "goal": [5, 2]}]}, "hit.json")

    def straight_through(world, algorithm):
        s = timed_path([(1.0, 2.0), (5.0, 2.0)], world.robot, ScheduleSettings())
        return FleetPlan(world.name, algorithm, (RobotPlan("r1", s.points, s.times, 4.0),))

    monkeypatch.setattr(run, "plan_world", straight_through)
    out = tmp_path / "hit"
    assert run.main([str(world_path), "--no-video", "--out", str(out), "--time-limit", "8"]) == 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["contacts"]["robot_obstacle"] >= 1
    assert metrics["contacts"]["events"][0]["b"] == "box"
    assert metrics["robots"][0]["reached"] is False
    text = capsys.readouterr().out
    assert "FAIL" in text and "FAILED: robot r1 did not reach its goal" in text and "robot-obstacle contact" in text


@pytest.mark.slow
def test_video_is_decodable(tmp_path):
    world = write_world(tmp_path)
    video = tmp_path / "clip.mp4"
    assert run.main([str(world), "--out", str(tmp_path / "v"), "--video", str(video), "--fps", "10",
                     "--size", "320x240", "--time-limit", "3"]) == 1  # 3 s is too short to arrive: exit 1
    cap = cv2.VideoCapture(str(video))
    assert cap.isOpened()
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    assert len(frames) == 3 * 10 + 1  # frames at 0.0, 0.1, ..., 2.9 s and the final state
    assert frames[0].shape == (240, 320, 3)
    assert all(f.mean() > 40 for f in frames)  # not black: floor, walls, overlay
    assert not np.array_equal(frames[1], frames[-1])  # robots moved, clock changed
    gif = tmp_path / "clip.gif"
    assert video_to_gif(video, gif, duration_s=2.0, fps=5, width=160) == 10
    assert gif.stat().st_size > 0


def test_camera_sees_the_whole_world():
    cam = Camera((0, 0, 30, 20), RenderConfig())
    corners = cam.project(np.array([[0, 0, 0], [30, 0, 0], [30, 20, 0], [0, 20, 0], [15, 10, 0.5]], float))
    assert np.all(corners[:, 0] > 0) and np.all(corners[:, 0] < 640)
    assert np.all(corners[:, 1] > 0) and np.all(corners[:, 1] < 480)
    # the near edge (y = 0) is lower in the image than the far edge (y = 20)
    assert corners[0, 1] > corners[3, 1]
