"""Map-import benchmark: conversion time and vertex counts for the MAPF warehouse and synthetic grids.

    python benchmarks/bench_maps.py [--grid-size 1024] [--repeat 3] [--no-worst-case]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from text_tables import format_table

from planner.maps.convert import ImportSettings, MapPolygons, convert_grid, convert_map, polygonize_grid
from planner.maps.readers import OccupancyGrid, read_grid
from planner.scenarios import synthetic_grid

ROOT = Path(__file__).resolve().parents[1]


def import_benchmark(*, mapf_dir: str | Path | None = None, grid_size: int = 1024, seed: int = 0, repeat: int = 3,
                     worst_case: bool = True) -> list[dict[str, Any]]:
    """Conversion time [s] and vertex counts for the MAPF warehouse and synthetic grid_size^2 grids.

    Rows: the warehouse polygonised exactly, and as a whole world (its scenario's first 10 agents, validation
    included); smooth random blobs (~30 % blocked, walls around) exactly and with a one-cell tolerance, and
    as a whole world (4 random robots, validated); with worst_case, salt noise (20 % of cells blocked
    independently: tens of thousands of tiny polygons, many touching only at corners). Polygon times are
    the best of ``repeat`` runs, world times and the worst case one run (wall clock, this machine).
    """
    mapf_dir = Path(mapf_dir) if mapf_dir is not None else ROOT / "worlds" / "maps" / "mapf"
    warehouse = mapf_dir / "warehouse-10-20-10-2-1.map"
    scen = mapf_dir / "warehouse-10-20-10-2-1-random-1.scen"
    rows: list[dict[str, Any]] = []
    grid = read_grid(warehouse)
    rows.append(_bench_row("mapf warehouse-10-20-10-2-1 polygons", _best(lambda: polygonize_grid(grid), repeat)))
    conversion = convert_map(warehouse, ImportSettings(scen=str(scen), agents=10))
    rows.append(_bench_row("mapf warehouse-10-20-10-2-1 world (10 agents, validated)", conversion.polygons,
                           total_s=conversion.seconds))
    blobs = synthetic_grid(grid_size, seed=seed)
    for tol in (0.0, 1.0):
        rows.append(_bench_row(f"synthetic {grid_size}x{grid_size} blobs polygons (tolerance {tol:g} cell)",
                               _best(partial(polygonize_grid, blobs, tolerance=tol), repeat)))
    conversion = convert_grid(blobs, ImportSettings(simplify=1.0, robots=4, seed=seed))
    rows.append(_bench_row(
        f"synthetic {grid_size}x{grid_size} blobs world (tolerance 1 cell, 4 random robots, validated)",
        conversion.polygons, total_s=conversion.seconds))
    if worst_case:
        rng = np.random.default_rng(seed)
        occupied = rng.random((grid_size, grid_size)) < 0.2
        noise = OccupancyGrid(occupied, np.zeros_like(occupied), 1.0, (0.0, 0.0), f"<salt noise {grid_size}>", "image")
        rows.append(_bench_row(f"synthetic {grid_size}x{grid_size} salt noise 20 % polygons (worst case)",
                               polygonize_grid(noise)))
    return rows


def _best(run, repeat: int) -> MapPolygons:
    """The run with the smallest polygonize time of ``repeat`` (all give the same polygons)."""
    return min((run() for _ in range(max(1, repeat))), key=lambda p: p.seconds)


def _bench_row(case: str, polys: MapPolygons, *, total_s: float | None = None) -> dict[str, Any]:
    row = {
        "case": case, "cells": polys.rows * polys.cols, "blocked_cells": polys.blocked_cells,
        "outer_contours": polys.outer_contours, "hole_contours": polys.hole_contours,
        "vertices_exact": polys.vertices_exact, "vertices_simplified": polys.vertices_simplified,
        "obstacles": len(polys.obstacles), "vertices_world": polys.vertices_world,
        "tolerance_m": polys.tolerance, "polygonize_s": round(polys.seconds, 4),
    }
    if total_s is not None:
        row["total_s"] = round(total_s, 4)
    return row


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/bench_maps.py", description=__doc__.splitlines()[0])
    parser.add_argument("--grid-size", type=int, default=1024,
                        help="side of the synthetic grids in cells (default 1024)")
    parser.add_argument("--repeat", type=int, default=3, help="polygonize runs per case; the best is kept (default 3)")
    parser.add_argument("--no-worst-case", action="store_true", help="skip the salt-noise grid")
    args = parser.parse_args(argv)
    rows = import_benchmark(grid_size=args.grid_size, repeat=args.repeat, worst_case=not args.no_worst_case)
    print(format_table(rows), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
