"""The benchmarks (benchmarks/, outside the packages) produce their rows: the figures are real, not asserted on time."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MAPF = ROOT / "worlds" / "maps" / "mapf"
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_fleet
import bench_maps
import bench_planners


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
