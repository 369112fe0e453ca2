"""A run a person can read at a glance: the recorder's definitions, the top view, contact markers, near misses,
holds, the run figure and the trace (issue 12)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from types import SimpleNamespace

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pytest

import sim.run as run
from planner import load_world, plan_fleet
from planner.errors import WorldError
from planner.plan import RobotPlan
from planner.world import world_from_dict
from sim.config import RenderConfig, sim_config_from_dict
from sim.faults import Fault
from sim.figure import PANEL_TITLES, run_figure
from sim.monitor import ContactEvent
from sim.recorder import Recorder
from sim.render import CONTACT_HOLD_S, VideoRenderer
from sim.robot import robot_rgba
from sim.trace import TRACE_COLUMNS, trace_text

ROOT = Path(__file__).resolve().parents[2]

# A 10 m x 6 m room with one 2 m x 2 m block at x 4..6, y 2..4; D_s 0.2 m, radius 0.3 m.
ROOM = {"name": "room", "bounds": [0, 0, 10, 6],
        "obstacles": [{"id": "block", "polygon": [[4, 2], [6, 2], [6, 4], [4, 4]]}],
        "robots": [{"id": "a", "start": [1, 1], "goal": [9, 1]}, {"id": "b", "start": [1, 5], "goal": [9, 5]},
                   {"id": "c", "start": [8, 3], "goal": [9, 3]}],
        "planner": {"algorithm": "oca", "safety_distance": 0.2}}


def red_mask(image: np.ndarray) -> np.ndarray:
    """Red pixels (BGR): only contact markers, their labels, a non-zero contact count and the legend are red."""
    b, g, r = (image[:, :, k].astype(int) for k in range(3))
    return (r >= 180) & (g <= 80) & (b <= 80)


def room():
    world = world_from_dict(ROOM)
    plans = [RobotPlan(r.id, (r.start, r.goal), (0.0, 8.0), 8.0) for r in world.robots]
    return world, plans


def observe(recorder, t, pose, *, modes=None, holding=None, faults=None, events=(), counts=None):
    n = len(pose)
    return recorder.observe(t, np.asarray(pose, float), np.zeros(n), modes=modes or ["drive"] * n,
                            holding=holding or [False] * n, faults=faults or [""] * n, progress=[0.0] * n,
                            planned=[0.0] * n, counts=counts or {"robot_obstacle": 0, "robot_robot": 0},
                            events=list(events))


# -- the recorder's definitions -------------------------------------------------------------------------------------


def test_near_miss_is_a_gap_below_half_the_safety_distance_without_touching():
    world, plans = room()
    rec = Recorder(world, plans, tolerance_s=1.0)
    # a: centre 0.39 m west of the block (gap 0.09 < D_s/2 = 0.1); b: 0.41 m east (gap 0.11); c: touching its top
    seen = observe(rec, 0.0, [(3.61, 3.0, 0.0), (6.41, 3.0, 0.0), (5.0, 4.3, 0.0)])
    assert seen.gap_obstacle.round(6).tolist() == [0.09, 0.11, 0.0]
    assert seen.near_miss.tolist() == [True, False, False]
    assert seen.near_misses == 1
    # robots: a and b centres 0.69 m apart: robot gap 0.09 < 0.1 -> both near; the event counts b only once more
    seen = observe(rec, 0.1, [(1.0, 1.0, 0.0), (1.69, 1.0, 0.0), (8.0, 5.0, 0.0)])
    assert seen.gap_robot.round(6).tolist()[:2] == [0.09, 0.09]
    assert seen.near_miss.tolist() == [True, True, False] and seen.near_misses == 2  # a's state went on, b's is new


def test_hold_kinds_fault_over_execution_over_plan_wait_and_late_robots():
    world, plans = room()
    rec = Recorder(world, plans, tolerance_s=1.0)
    pose = [(1, 1, 0), (1, 5, 0), (8, 3, 0)]
    seen = observe(rec, 8.5, pose, modes=["wait", "held", "wait"], holding=[False, False, True],
                   faults=["", "", "stall"])
    assert seen.hold == ("wait", "execution", "fault")
    assert seen.late == 0  # planned arrival 8 s + tolerance 1 s not yet passed
    seen = observe(rec, 9.1, pose, modes=["drive", "done", "drive"])
    assert seen.hold == ("", "", "") and seen.late == 2  # a and c are not done after 9 s
    assert observe(rec, 9.2, pose, modes=["done", "done", "done"]).late == 2  # once late, always counted


# -- the top view -----------------------------------------------------------------------------------------------


def picture(video, image: np.ndarray) -> np.ndarray:
    """The frame without its legend strip (which shows what the red contact marker means)."""
    return image[:image.shape[0] - video.legend_px]


def renderer(tmp_path):
    world, plans = room()
    return VideoRenderer(tmp_path / "v.mp4", world, plans, RenderConfig(), client=-1), world, plans


def test_top_view_projection_is_orthographic_to_scale(tmp_path):
    video, world, _ = renderer(tmp_path)
    top = video.top
    # 640 x 480 with a 42 px banner, a 23 px legend and 6 px margins: 10 m x 6 m fit 628 px wide (62.8 px/m),
    # 376.8 px high, centred in the 403 px left between the strips: the top wall at 42 + 6 + 13.1 = 61.1 px
    assert (video.banner_px, video.legend_px) == (42, 23)
    assert top.scale == pytest.approx(62.8)
    corners = top.project(np.array([[0.0, 0.0, 0.0], [10.0, 6.0, 0.0], [4.0, 2.0, 0.25]]))  # z is ignored
    assert corners.ravel().tolist() == pytest.approx([6.0, 437.9, 634.0, 61.1, 6.0 + 4 * 62.8, 437.9 - 2 * 62.8])
    video.close()


def test_top_frame_shows_every_robot_at_its_projected_pose(tmp_path):
    video, world, plans = renderer(tmp_path)
    rec = Recorder(world, plans, tolerance_s=1.0)
    pose = np.array([(2.0, 1.0, 0.0), (7.5, 5.0, math.pi / 2), (8.0, 2.5, math.pi)])
    image = video.draw(1.0, pose, observe(rec, 1.0, pose))
    rad = world.robot.radius * video.top.scale  # 18.84 px: the true footprint
    for i, (x, y, yaw) in enumerate(pose):
        cx, cy = video.project(np.array([[x, y]]))[0]
        color = np.array(video.colors[i])
        hits = 0
        for ang in np.linspace(0, 2 * math.pi, 16, endpoint=False):
            if abs(((ang + yaw + math.pi) % (2 * math.pi)) - math.pi) < 0.5:  # skip the heading line's end
                continue
            px = image[int(round(cy - rad * math.sin(ang))), int(round(cx + rad * math.cos(ang)))].astype(int)
            hits += int(np.abs(px - color).max() <= 40)
        assert hits >= 12, (i, hits)
        # and the heading tick points along yaw: the point half a radius ahead is the robot's colour
        hx, hy = cx + 0.5 * rad * math.cos(yaw), cy - 0.5 * rad * math.sin(yaw)
        assert np.abs(image[int(round(hy)), int(round(hx))].astype(int) - color).max() <= 40
    assert not red_mask(picture(video, image)).any()  # no contact, no red (the legend strip shows the red marker)
    video.close()


def test_contact_marker_at_the_contact_point_for_a_second_and_near_miss_in_amber(tmp_path):
    video, world, plans = renderer(tmp_path)
    rec = Recorder(world, plans, tolerance_s=1.0)
    event = ContactEvent(2.0, "robot_obstacle", "a", "block", (3.999, 3.0, 0.05), 0.0, 10.0)
    pose = np.array([(3.7, 3.0, 0.0), (1.0, 5.0, 0.0), (3.0, 5.0, 0.0)])
    cx, cy = (int(round(v)) for v in video.project(np.array([event.position]))[0])
    for t, expected in ((1.9, False), (2.0, True), (2.0 + CONTACT_HOLD_S - 0.05, True), (2.0 + CONTACT_HOLD_S, False)):
        seen = observe(rec, t, pose, events=[event] if t >= 2.0 else [], counts={"robot_obstacle": 1})
        image = video.draw(t, pose, seen)
        assert red_mask(image)[cy - 3:cy + 4, cx - 3:cx + 4].all() == expected, t
    near = np.array([(1.0, 1.0, 0.0), (1.0, 5.0, 0.0), (6.38, 3.0, 0.0)])  # gap 0.08 m to the block's east side
    seen = observe(Recorder(world, plans, tolerance_s=1.0), 0.0, near)
    assert seen.near_miss.tolist() == [False, False, True]
    image = video.draw(0.0, near, seen)
    x, y = video.project(near[2:3])[0]
    ring = world.robot.radius * video.top.scale + 4  # the amber ring: 3 px wide, 3 px outside the footprint
    amber = [image[int(round(y - ring * math.sin(a))), int(round(x + ring * math.cos(a)))] for a in (0.5, 2.0, 4.0)]
    assert all(abs(int(px[0]) - 0) < 60 and abs(int(px[1]) - 191) < 60 and int(px[2]) > 200 for px in amber)
    video.close()


def test_view_is_a_checked_sim_setting():
    assert sim_config_from_dict({"view": "3d"}).render.view == "3d"
    assert sim_config_from_dict({}).render.view == "top"
    with pytest.raises(WorldError, match=r"sim.view: must be one of top, 3d, got 'side'"):
        sim_config_from_dict({"view": "side"})


# -- the figure and the trace, from a hand-made record ------------------------------------------------------------


def hand_made_result():
    world, plans = room()
    rec = Recorder(world, plans, tolerance_s=1.0)
    for k in range(31):
        t = 0.1 * k
        pose = [(1 + 0.2 * k, 1.0, 0.0), (1 + 0.1 * k, 5.0, 0.0), (8.0, 3.0, 0.0)]
        rec.record(rec.observe(t, np.array(pose), np.array([2.0, 1.0, 0.0]), modes=["drive", "drive", "wait"],
                               holding=[False, k > 20, False], faults=["", "", ""],
                               progress=[0.2 * k, 0.1 * k, 0.0], planned=[0.2 * k, 0.2 * k, 0.0],
                               counts={"robot_obstacle": 0, "robot_robot": 0}, events=[]))
    events = ({"time_s": 1.5, "kind": "robot_obstacle", "a": "a", "b": "block", "position": [4.0, 2.0, 0.05]},)
    result = SimpleNamespace(recording=rec.recording(), contact_events=events, passed=False, world="room",
                             algorithm="vg", robot_obstacle_contacts=1, robot_robot_contacts=0, sim_time_s=3.0,
                             faults=(Fault("b", "stall", 1.0, 0.5),))
    return world, SimpleNamespace(robots=plans), result


def test_run_figure_has_its_three_panels():
    world, plan, result = hand_made_result()
    fig = run_figure(world, plan, result, top_k=2)
    assert len(fig.axes) == 3
    assert tuple(ax.get_title() for ax in fig.axes) == PANEL_TITLES
    ax_map, ax_gap, ax_dev = fig.axes
    contact = [line for line in ax_map.lines if line.get_label() == "contact"]
    assert len(contact) == 1 and contact[0].get_xydata().tolist() == [[4.0, 2.0]]
    # highlighted: a (in a contact) then b (0.7 m from the north wall, c is 1.7 m from everything)
    assert [t.get_text() for t in ax_map.get_legend().get_texts()] == ["a", "b", "contact"]
    levels = sorted(round(line.get_ydata()[0], 6) for line in ax_gap.lines if len(set(line.get_ydata())) == 1
                    and len(line.get_ydata()) == 2)
    assert levels == [0.3, 0.4, 0.5]  # radius, radius + D_s/2, radius + D_s
    # b lags (progress 0.1 k against 0.2 k): the worst deviation, -3.0 m at 3 s
    assert ax_dev.get_legend().get_texts()[0].get_text() == "b"
    b = [line for line in ax_dev.lines if line.get_label() == "b"][0]
    assert b.get_ydata()[-1] == pytest.approx(-3.0)
    held = [line for line in ax_dev.lines if line.get_linewidth() == 7 and len(line.get_xdata())]
    assert len(held) == 1 and held[0].get_xdata()[0] == pytest.approx(2.1)  # b held by execution from 2.1 s
    assert len(ax_dev.patches) == 1  # the stall of b, shaded
    plt.close(fig)


def test_trace_has_one_row_per_robot_per_tenth_of_a_second():
    _, _, result = hand_made_result()
    rows = list(csv.reader(trace_text(result.recording).splitlines()))
    assert tuple(rows[0]) == TRACE_COLUMNS
    assert len(rows) == 1 + 31 * 3
    assert [r[:3] for r in rows[1:4]] == [["0.000", "a", "1.0000"], ["0.000", "b", "1.0000"], ["0.000", "c", "8.0000"]]
    assert rows[-3][0] == "3.000" and rows[-2][7] == "execution" and rows[-1][6] == "wait"
    assert rows[-2][10] == "-3.0000"  # b at 3 s: actual progress 0.1 x 30 = 3 m, planned 0.2 x 30 = 6 m


# -- in physics -------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def failing_run(tmp_path_factory):
    """VG on the warehouse touches a rack (first contact at about 7.3 s): run to 9 s with video, figure, trace."""
    out = tmp_path_factory.mktemp("vg")
    code = run.main([str(ROOT / "worlds" / "warehouse.json"), "--algorithm", "vg", "--out", str(out),
                     "--video", str(out / "vg.mp4"), "--trace", str(out / "trace.csv"), "--time-limit", "9"])
    return code, out


def frame_at(video: Path, index: int) -> np.ndarray:
    cap = cv2.VideoCapture(str(video))
    try:
        cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, image = cap.read()
    finally:
        cap.release()
    assert ok
    return image


@pytest.mark.slow
def test_failing_run_marks_the_first_contact_where_and_when_it_happens(failing_run, tmp_path):
    code, out = failing_run
    assert code == 1
    metrics = json.loads((out / "metrics.json").read_text())
    first = metrics["contacts"]["events"][0]
    world = load_world(ROOT / "worlds" / "warehouse.json")
    plan = plan_fleet(world, algorithm="vg")
    config = RenderConfig()
    with VideoRenderer(tmp_path / "p.mp4", world, plan.robots, config, client=-1) as projector:
        cx, cy = (int(round(v)) for v in projector.project(np.array([first["position"]]))[0])
    dt = 1 / 240
    k = math.ceil((first["time_s"] + dt) * config.fps)  # the first frame drawn at or after the contact
    assert red_mask(frame_at(out / "vg.mp4", k))[cy - 2:cy + 3, cx - 2:cx + 3].sum() >= 20
    before = frame_at(out / "vg.mp4", k - 2)  # 0.1 s earlier: no marker yet anywhere
    assert not red_mask(before)[:480 - 23].any()  # above the legend strip


@pytest.mark.slow
def test_failing_run_writes_the_figure_and_a_10_hz_trace(failing_run):
    code, out = failing_run
    image = cv2.imread(str(out / "run.png"))
    assert image.shape == (750, 1500, 3)
    rows = list(csv.DictReader((out / "trace.csv").read_text().splitlines()))
    ids = [r.id for r in load_world(ROOT / "worlds" / "warehouse.json").robots]
    times = sorted({r["time_s"] for r in rows}, key=float)
    assert times == [f"{0.1 * k:.3f}" for k in range(len(times))]
    sim_time = json.loads((out / "metrics.json").read_text())["sim_time_s"]
    assert len(times) == math.floor(sim_time / 0.1 + 1e-9) + 1 == 91
    for t in times:
        assert [r["robot"] for r in rows if r["time_s"] == t] == ids
    assert {r["mode"] for r in rows} <= {"wait", "drive", "rotate", "held", "done"}


@pytest.mark.slow
def test_clean_run_has_no_red_pixels_and_shows_every_robot(tmp_path):
    video = tmp_path / "oca.mp4"
    assert run.main([str(ROOT / "worlds" / "warehouse.json"), "--out", str(tmp_path), "--video", str(video),
                     "--no-figure"]) == 0
    cap = cv2.VideoCapture(str(video))
    frames = red = 0
    first = None
    try:
        while True:
            ok, image = cap.read()
            if not ok:
                break
            first = image if first is None else first
            frames += 1
            red += int(red_mask(image[:480 - 23]).sum())  # above the legend strip
    finally:
        cap.release()
    assert frames > 800 and red == 0
    world = load_world(ROOT / "worlds" / "warehouse.json")
    plan = plan_fleet(world)
    with VideoRenderer(tmp_path / "p.mp4", world, plan.robots, RenderConfig(), client=-1) as projector:
        scale = projector.top.scale
        centres = projector.project(np.array([r.path[0] for r in plan.robots]))
    rad = world.robot.radius * scale
    for i, (cx, cy) in enumerate(centres):
        color = np.array(robot_rgba(i)[:3][::-1]) * 255
        ring = [first[int(round(cy - rad * math.sin(a))), int(round(cx + rad * math.cos(a)))].astype(int)
                for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
        assert sum(np.abs(px - color).max() <= 60 for px in ring) >= 7, plan.robots[i].id


def test_bad_view_and_trace_folder_exit_2(tmp_path, capsys):
    world = tmp_path / "room.json"
    world.write_text(json.dumps(ROOM))
    assert run.main([str(world), "--view", "side", "--no-video"]) == 2
    assert "argument --view: invalid choice: 'side'" in capsys.readouterr().err
    assert run.main([str(world), "--no-video", "--out", str(tmp_path / "o"), "--trace", str(tmp_path)]) == 2
    assert capsys.readouterr().err == f"error: --trace: {tmp_path} is a folder; expected a file such as run.csv\n"
    world.write_text(json.dumps({**ROOM, "sim": {"view": "side"}}))
    assert run.main([str(world), "--no-video"]) == 2
    assert capsys.readouterr().err == f"error: {world}: sim.view: must be one of top, 3d, got 'side'\n"
    assert not (tmp_path / "o").exists()


def test_gif_with_one_shared_palette(tmp_path):
    from PIL import Image

    from sim.render import video_to_gif

    video = tmp_path / "c.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (160, 120))
    for k in range(20):
        image = np.full((120, 160, 3), 236, np.uint8)
        cv2.circle(image, (20 + 6 * k, 60), 10, (200, 80, 20), -1)
        writer.write(image)
    writer.release()
    assert video_to_gif(video, tmp_path / "c.gif", duration_s=2.0, fps=5, width=80, colors=16) == 10
    gif = Image.open(tmp_path / "c.gif")
    assert (gif.n_frames, gif.size, gif.info["duration"]) == (10, (80, 60), 200)
    assert len(gif.convert("RGB").getcolors(256)) <= 16
