"""The benchmarks (benchmarks/, outside the packages) produce their rows: the figures are real, not asserted on time."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[2]
MAPF = ROOT / "worlds" / "maps" / "mapf"
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_fleet
import bench_maps
import bench_planners
import bench_sim


def test_fleet_benchmark_rows():
    (row,) = bench_fleet.fleet_benchmark(sizes=(10,), seeds=(2,))
    assert row["robots"] == 10 and row["algorithm"] == "vg"
    assert set(row) >= {"time_s", "sum_ratio", "makespan_ratio", "conflicts_found", "waiting_s", "corrections"}
    assert row["jobs"] == bench_fleet.processes(10, bench_fleet.default_jobs())  # the processes the paths took
    assert row["sum_ratio"] >= 1.0 - 1e-9  # the lower bound is a bound


def test_the_overrides_reach_the_plan():
    # the polish off (and the local search): nothing polished; a plan with it on is no worse
    (off,) = bench_fleet.fleet_benchmark(sizes=(30,), seeds=(2,), improve_iterations=0, polish_sweeps=0)
    (on,) = bench_fleet.fleet_benchmark(sizes=(30,), seeds=(2,), improve_iterations=0, polish_sweeps=2)
    assert off["polished"] == 0 and off["lns"] == "0/0" and on["polished"] >= 1
    assert on["sum_ratio"] < off["sum_ratio"]


def test_the_obstacle_gap_is_measured_on_the_geometry():
    """One path 0.5 m above the top face of rack-0-0 (x 3..8, y 3..4) and 1.1 m below the next row: 0.5 - 0.3."""
    world = bench_fleet.warehouse(2, seed=0)
    above = SimpleNamespace(path=((3.0, 4.5), (8.0, 4.5)))
    far = SimpleNamespace(path=((16.0, 4.8),))  # a robot that stays put, 0.8 m from the racks
    assert abs(bench_fleet.obstacle_gap(world, [above, far]) - 0.2) < 1e-9
    wall = SimpleNamespace(path=((1.0, 1.0), (0.4, 1.0)))  # 0.4 m from the left wall
    assert abs(bench_fleet.obstacle_gap(world, [above, wall]) - 0.1) < 1e-9


def test_the_safety_distance_reaches_the_plan_and_oca_keeps_the_margin():
    """OCA at D_s = the tracking margin keeps that margin from the racks on every final path; VG, planned at the
    bare radius as in the paper, does not (the control: the column can show a plan that would touch)."""
    (oca,) = bench_fleet.fleet_benchmark(sizes=(10,), seeds=(2,), algorithm="oca", safety_distance=0.05)
    (default,) = bench_fleet.fleet_benchmark(sizes=(10,), seeds=(2,), algorithm="oca")
    (vg,) = bench_fleet.fleet_benchmark(sizes=(10,), seeds=(2,))
    margin = bench_fleet.warehouse(10, seed=2).robot.tracking_margin
    assert oca["obstacle_gap_m"] >= margin - 1e-4 and default["obstacle_gap_m"] >= margin - 1e-4
    assert vg["obstacle_gap_m"] < 0.01
    assert oca["sum_ratio"] != default["sum_ratio"]  # another D_s, another plan


def test_bench_sim_refuses_a_negative_safety_distance_before_simulating(capsys):
    assert bench_sim.main(["--sizes", "8", "--safety-distance", "-1"]) == 2
    assert "safety_distance: must be >= 0, got -1.0" in capsys.readouterr().err


def test_the_gap_columns_split_the_gap_over_the_bound():
    (row,) = bench_fleet.fleet_benchmark(sizes=(10,), seeds=(2,), gap=True)
    assert row["gap_s"] >= 0.0 and row["gap_wait_s"] >= 0.0 and 0 <= row["delayed"] <= 10
    assert abs(row["gap_wait_s"] + row["gap_route_s"] - row["gap_s"]) <= 0.011  # each rounded to 0.01 s
    assert row["worst_s"] <= row["gap_s"] + 0.01


def test_mapf_benchmark_rows_are_checked_plans():
    (row,) = bench_fleet.mapf_benchmark(sizes=(4,), repeat=2)  # the medians of two runs of the same plan
    assert row["robots"] == 4 and row["algorithm"] == "oca"
    assert row["exact_conflicts"] == 0 and row["sampled_gap_m"] >= -1e-6  # conflict-free, checked by sampling
    assert row["sum_ratio"] >= 1.0 - 1e-9


def test_import_benchmark_rows():
    rows = bench_maps.import_benchmark(mapf_dir=MAPF, grid_size=128, repeat=1)
    by_case = {r["case"]: r for r in rows}
    assert len(by_case) == 6
    warehouse = by_case["mapf warehouse-10-20-10-2-1 polygons"]
    figures = ("cells", "vertices_exact", "vertices_world", "obstacles")
    assert tuple(warehouse[k] for k in figures) == (10143, 808, 816, 202)
    exact = by_case["synthetic 128x128 blobs polygons (tolerance 0 cell)"]
    simple = by_case["synthetic 128x128 blobs polygons (tolerance 1 cell)"]
    assert exact["cells"] == 128 * 128 and exact["vertices_exact"] == simple["vertices_exact"]
    assert simple["vertices_simplified"] < exact["vertices_simplified"]


def test_rack_warehouse_has_four_grown_vertices_per_rack():
    world = bench_planners.rack_warehouse(30, queries=3)
    assert len(world.obstacles) == 30 and len(world.robots) == 3
    assert bench_planners.peer_case(world, name="w")["vertices"] == 4 * 30
