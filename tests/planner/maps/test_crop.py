"""Imported maps are framed to where robots can go: the crop to the free cells' bounding box plus one robot diameter."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
from shapely.geometry import box

from planner import load_world
from planner.maps.__main__ import main
from planner.maps.convert import ImportSettings, convert_map, crop_to_free
from planner.maps.readers import read_grid

ROOT = Path(__file__).resolve().parents[3]
RES = 0.5
ORIGIN = (-2.0, 3.0)


def arena_yaml(tmp_path: Path) -> Path:
    """A ROS map of 80 x 60 pixels (40 m x 30 m) of unknown space around a 12 m x 8 m explored arena
    (rows 20-35, columns 30-53) with a wall and a pillar in it."""
    image = np.full((60, 80), 205, np.uint8)   # unknown
    image[20:36, 30:54] = 254                  # free arena
    image[19, 29:55] = image[36, 29:55] = 0    # walls above and below, known occupied
    image[26:30, 40:42] = 0                    # a pillar
    cv2.imwrite(str(tmp_path / "arena.pgm"), image)
    path = tmp_path / "arena.yaml"
    path.write_text(f"image: arena.pgm\nresolution: {RES}\norigin: [{ORIGIN[0]}, {ORIGIN[1]}, 0.0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return path


def cell_box(row: int, col: int, rows: int) -> box:
    """The square of cell (row from the top, col) in the map's frame [m]."""
    x0, y0 = ORIGIN[0] + col * RES, ORIGIN[1] + (rows - row - 1) * RES
    return box(x0, y0, x0 + RES, y0 + RES)


def test_crop_holds_every_free_cell_and_the_bounds_shrink(tmp_path):
    path = arena_yaml(tmp_path)
    grid = read_grid(path)
    full = convert_map(path, ImportSettings(robots=2, seed=0, crop=False)).world
    conversion = convert_map(path, ImportSettings(robots=2, seed=0))
    world = conversion.world
    assert full.bounds == (-2.0, 3.0, 38.0, 33.0)  # 80 x 60 cells of 0.5 m from (-2, 3)
    # free cells: rows 20-35, columns 30-53; one diameter (0.6 m) is 2 cells: rows 18-37, columns 28-55
    assert conversion.crop.rows == (18, 38) and conversion.crop.cols == (28, 56) and conversion.crop.margin_cells == 2
    assert world.bounds == (-2.0 + 28 * RES, 3.0 + (60 - 38) * RES, -2.0 + 56 * RES, 3.0 + (60 - 18) * RES)
    assert world.bounds == (12.0, 14.0, 26.0, 24.0)
    area = (world.bounds[2] - world.bounds[0]) * (world.bounds[3] - world.bounds[1])
    assert area == 140.0 < 0.2 * (40 * 30)
    frame = box(*world.bounds)
    free = np.argwhere(~grid.blocked())
    assert len(free) == 16 * 24 - 8
    assert all(frame.contains(cell_box(r, c, 60)) for r, c in free)
    # at least one robot diameter between the free cells and the bounds, on every side
    xs = [ORIGIN[0] + c * RES for c in (30, 54)]
    ys = [ORIGIN[1] + (60 - r) * RES for r in (36, 20)]
    assert xs[0] - world.bounds[0] >= 0.6 and world.bounds[2] - xs[1] >= 0.6
    assert ys[0] - world.bounds[1] >= 0.6 and world.bounds[3] - ys[1] >= 0.6
    # map-frame coordinates kept: the pillar (rows 26-29, columns 40-41) is where it was
    pillar = box(ORIGIN[0] + 40 * RES, ORIGIN[1] + 30 * RES, ORIGIN[0] + 42 * RES, ORIGIN[1] + 34 * RES)
    assert any(p.equals(pillar) for p in world.obstacle_polygons())
    assert all(frame.contains(box(*p.bounds)) for p in world.obstacle_polygons())
    for r in world.robots:
        assert frame.contains(box(*r.start, *r.start))


def test_crop_of_a_map_without_unknown_border_changes_nothing():
    grid = read_grid(ROOT / "worlds" / "maps" / "mapf" / "warehouse-10-20-10-2-1.map")
    crop = crop_to_free(grid, free=~grid.blocked(), margin=0.6)
    assert not crop.cropped and crop.bounds == grid.bounds == (0.0, 0.0, 161.0, 63.0)


def test_cli_reports_the_crop_and_no_crop_keeps_the_map(tmp_path, capsys):
    path = arena_yaml(tmp_path)
    out = tmp_path / "arena.json"
    assert main([str(path), "--robots", "2", "-o", str(out)]) == 0
    report = capsys.readouterr().out
    assert ("crop      columns 28-55, rows 18-37 (free cells' bounding box + 2 cells, >= one robot diameter): "
            "bounds [12.0, 14.0, 26.0, 24.0] m of the map's [-2.0, 3.0, 38.0, 33.0] m") in report
    data = json.loads(out.read_text())
    assert data["bounds"] == [12.0, 14.0, 26.0, 24.0] and "Cropped to columns 28-55" in data["description"]
    assert main([str(path), "--robots", "2", "--no-crop", "-o", str(out)]) == 0
    assert "crop      off (--no-crop): the whole map" in capsys.readouterr().out
    assert json.loads(out.read_text())["bounds"] == [-2.0, 3.0, 38.0, 33.0]


def plot_height(path: Path, png: Path) -> int:
    proc = subprocess.run([sys.executable, "-m", "planner", str(path), "--algorithm", "vg", "--plot", str(png)],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return cv2.imread(str(png)).shape[0]


def test_planner_plot_frames_the_crop(tmp_path):
    path = arena_yaml(tmp_path)
    assert load_world(path).bounds == (12.0, 14.0, 26.0, 24.0)  # a map loaded directly is cropped too
    whole = tmp_path / "whole.json"
    assert main([str(path), "--robots", "4", "--no-crop", "-o", str(whole)]) == 0
    # planner.plot fits the bounds' width into 1600 - 2 x 40 - 260 px and is (ymax - ymin) * scale + 140 px high:
    # the 14 m x 10 m crop at 90 px/m, the 40 m x 30 m map at 31.5 px/m
    assert plot_height(path, tmp_path / "crop.png") == 10 * 90 + 140
    assert plot_height(whole, tmp_path / "whole.png") == 945 + 140
