"""Planner benchmark: build and query times, lengths against the VG optimum, and the public peers on the same input.

Run ``python benchmarks/bench_planners.py [--repeat N] [--quick]``. It prints, in order:

1. For each shipped world (``worlds/*.json``) and each algorithm (vg, ca, oca): the median graph build time
   and the median per-query time over ``--repeat`` runs, the total path length, that length over the VG
   optimum at the same clearance (VG grown by radius for CA, by radius + the D_s OCA kept for OCA), the
   obstacles considered, fallbacks, and the algorithm's total time over VG's.
2. A synthetic warehouse of ``--racks`` rectangular racks (200 racks = 800 vertices) with seeded random
   queries, the same columns, and, where the peers are available, pyvisgraph and extremitypathfinder timed
   on the same grown obstacles and queries, their lengths checked against ours (1e-6 relative), and our
   time over theirs.
3. The fleet figures (benchmarks/bench_fleet.py) and map-import figures (benchmarks/bench_maps.py).
4. The issue's targets, each with the figure reached.

Peers: pyvisgraph (imports tqdm without declaring it) and extremitypathfinder (2.7.2 on Python 3.11, which
pins numpy < 2) live in their own virtual environment, by default ``.venv-peers`` at the repository root::

    python -m venv .venv-peers
    .venv-peers/bin/pip install pyvisgraph tqdm extremitypathfinder shapely networkx "numpy<2"

The bench runs the peers in a subprocess of that interpreter (``--peers PYTHON`` picks another, ``--peers
off`` skips them); if they import in the current interpreter they run in-process. The subprocess runs
``benchmarks/peers.py``, which imports the standard library only.
Timings are wall clock on whatever machine runs it; nothing here is asserted in a test.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import statistics
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import peers
from bench_fleet import fleet_benchmark
from bench_maps import import_benchmark
from text_tables import format_table

from planner import load_world
from planner.errors import NoPathError, TestbedError
from planner.geometry import grow, polygon_parts
from planner.paths import make_planner
from planner.paths.vg import VGPlanner
from planner.scenarios import warehouse

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PEER_VENV = ROOT / ".venv-peers"
ALGORITHMS = ("vg", "ca", "oca")
#: Relative length difference below which two shortest paths count as the same optimum.
AGREE_REL = 1e-6

#: Synthetic warehouse: rack footprint [m], aisle between rack rows [m], gap between racks in a row [m].
RACK_SIZE = (4.0, 1.0)
RACK_AISLE = 2.0
RACK_GAP = 1.5
RACKS_PER_ROW = 10
RACK_BORDER = 2.0


# ----------------------------------------------------------------------------------------------------------------
# Worlds and queries


def rack_warehouse(racks: int = 200, *, seed: int = 0, queries: int = 10):
    """The synthetic VG benchmark world: ``racks`` 4 m x 1 m racks in rows of RACKS_PER_ROW, 1.5 m apart in a row,
    2 m between rows and from the walls (grown by the 0.3 m radius they stay apart, so the grown obstacles have
    exactly 4 * racks vertices), with ``queries`` seeded random robots whose trips span a quarter of the hall.

    >>> w = rack_warehouse(20, queries=2)
    >>> w.bounds, len(w.obstacles), len(w.robots)
    ((0.0, 0.0, 57.5, 8.0), 20, 2)
    >>> from planner.geometry import ConfigurationSpace
    >>> grown = ConfigurationSpace.build(w.bounds, w.obstacle_polygons(), 0.3).obstacles
    >>> sum(len(p.exterior.coords) - 1 for p in grown)
    80
    """
    rows = math.ceil(racks / RACKS_PER_ROW)
    width = 2 * RACK_BORDER + RACKS_PER_ROW * RACK_SIZE[0] + (RACKS_PER_ROW - 1) * RACK_GAP
    return warehouse(queries, seed=seed, racks=racks, rows=rows, columns=RACKS_PER_ROW, rack_size=RACK_SIZE,
                     aisle=RACK_AISLE, cross_aisle=RACK_GAP, border=RACK_BORDER, min_trip=0.25 * width,
                     name=f"racks{racks}")


# ----------------------------------------------------------------------------------------------------------------
# Our planners


def _median(values: Sequence[float]) -> float:
    return float(statistics.median(values)) if values else math.nan


def bench_world(world, *, repeat: int, algorithms: Sequence[str] = ALGORITHMS) -> list[dict[str, Any]]:
    """One row per algorithm: median build [s], median query [s], lengths and their ratio to the VG optimum."""
    radius = world.robot.radius
    optimum_at: dict[float, Any] = {}

    def optimum(task, clearance: float) -> float | None:
        key = round(clearance, 12)
        if key not in optimum_at:
            optimum_at[key] = VGPlanner(world, clearance=clearance)
        try:
            return optimum_at[key].plan(task.id, task.start, task.goal).length
        except NoPathError:
            return None

    rows = []
    vg_total = None
    for algorithm in algorithms:
        builds, queries, results = [], [], {}
        failures = 0
        for _ in range(repeat):
            planner = make_planner(world, algorithm)
            builds.append(planner.build_time_s)
            for task in world.robots:
                try:
                    result = planner.plan(task.id, task.start, task.goal)
                except NoPathError:
                    failures += 1
                    continue
                queries.append(result.planning_time_s)
                results[task.id] = result
        ratios, lengths, considered, fell_back, at_radius = [], [], [], 0, 0
        for task in world.robots:
            result = results.get(task.id)
            if result is None:
                continue
            lengths.append(result.length)
            considered.append(result.obstacles_considered)
            fell_back += bool(result.fell_back)
            clearance = radius + (result.safety_distance_m if algorithm == "oca" else 0.0)
            best = optimum(task, clearance)
            if best is None:  # an end is closer than radius + D_s: compare with the radius optimum
                best, at_radius = optimum(task, radius), at_radius + 1
            if best:
                ratios.append(result.length / best)
        build, query = _median(builds), _median(queries)
        total = build + query * len(world.robots)
        if algorithm == "vg":
            vg_total = total
        rows.append({
            "world": world.name, "algorithm": algorithm, "obstacles": len(world.obstacles),
            "robots": len(world.robots), "build_ms": build * 1e3, "query_ms": query * 1e3,
            "length_m": sum(lengths), "vs_vg_opt_mean": sum(ratios) / len(ratios) if ratios else math.nan,
            "vs_vg_opt_max": max(ratios) if ratios else math.nan,
            "considered": sum(considered) / len(considered) if considered else math.nan,
            "fell_back": fell_back, "no_path": failures // max(repeat, 1),
            "time_vs_vg": total / vg_total if vg_total else math.nan, "opt_at_radius": at_radius,
        })
    return rows


# ----------------------------------------------------------------------------------------------------------------
# Peers: pyvisgraph and extremitypathfinder on the same grown obstacles


def peer_case(world, *, name: str, merged: bool = True) -> dict[str, Any]:
    """The grown obstacles, free-region boundary and queries of a world, as plain JSON for the peer worker.

    merged=True gives the peers our merged grown obstacles (what our VG searches); merged=False gives each
    obstacle grown on its own, overlaps and shared edges left in: the degenerate input they must handle.
    """

    cs = VGPlanner(world).cspace
    parts = polygon_parts(cs.free)
    x0, y0, x1, y1 = cs.inner_bounds
    walls_free = len(parts) == 1 and len(cs.obstacles) == len(parts[0].interiors)
    shapes = cs.obstacles if merged else grow(world.obstacle_polygons(), world.robot.radius)
    holes = [[list(map(float, c)) for c in list(o.exterior.coords)[:-1]] for o in shapes]
    return {
        "name": name,
        "obstacles": holes,
        # pyvisgraph has no walls: it is exact only when no grown obstacle reaches the shrunk bounds
        "pyvisgraph_ok": walls_free,
        "boundary": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
        "queries": [[*r.start, *r.goal] for r in world.robots],
        "vertices": int(sum(len(h) for h in holes)),
        "merges": len(cs.obstacles) < len(world.obstacles),
    }


def run_peers(cases: list[dict[str, Any]], how: str) -> tuple[list[dict[str, Any]], str]:
    """Run the peers where they are: here, in the peer venv's interpreter, or not at all. Returns (rows, where)."""
    if how == "off" or not cases:
        return [], "skipped (--peers off)" if how == "off" else "no cases"
    here = peers.available_peers_here() if how == "auto" else []
    if len(here) == 2:
        return peers.run_peers_here(cases, here), f"in-process ({sys.executable})"
    python = Path(how) if how != "auto" else DEFAULT_PEER_VENV / "bin" / "python"
    if not python.exists():
        if here:
            return peers.run_peers_here(cases, here), f"in-process, only {', '.join(here)}"
        return [], f"not installed (no {python}; see the module docstring)"
    job = json.dumps({"cases": cases})
    proc = subprocess.run([str(python), str(Path(peers.__file__).resolve())], input=job,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        return [], f"peer worker failed: {proc.stderr.strip().splitlines()[-1:] or proc.returncode}"
    return json.loads(proc.stdout), f"subprocess ({python})"


def compare_with_peers(ours: dict[str, dict[str, Any]], peer_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per case and peer: their build/query medians, our time over theirs, and how many lengths agree with VG."""
    rows = []
    for p in peer_rows:
        mine = ours[p["case"]]
        lengths = p["lengths"]
        agree = sum(1 for a, b in zip(mine["lengths"], lengths)
                    if a is not None and b is not None and abs(a - b) <= AGREE_REL * max(1.0, a))
        worse = [f"{k}:{b if b is None else round(b, 4)}!={round(a, 4)}"
                 for k, (a, b) in enumerate(zip(mine["lengths"], lengths))
                 if b is None or abs(a - b) > AGREE_REL * max(1.0, a)]
        build = p["build_s"]
        query = _median(p["query_s"]) if p["query_s"] else None
        rows.append({
            "case": p["case"], "peer": p["peer"],
            "build_ms": math.nan if build is None else build * 1e3,
            "query_ms": math.nan if query is None else query * 1e3,
            "ours_build_ms": mine["build_s"] * 1e3, "ours_query_ms": mine["query_s"] * 1e3,
            "build_ours/theirs": mine["build_s"] / build if build else math.nan,
            "query_ours/theirs": mine["query_s"] / query if query else math.nan,
            "agree": f"{agree}/{len(mine['lengths'])}" if not p["error"] else "-",
            "note": p["error"] or (" ".join(worse[:3]) + (" ..." if len(worse) > 3 else "")),
        })
    return rows


def vg_figures(world, *, repeat: int) -> dict[str, Any]:
    """Our VG's median build and per-query time [s] and its lengths, for the peer comparison."""

    builds, queries, lengths = [], [], []
    for k in range(repeat):
        vg = VGPlanner(world)
        builds.append(vg.build_time_s)
        for task in world.robots:
            result = vg.plan(task.id, task.start, task.goal)
            queries.append(result.planning_time_s)
            if k == 0:
                lengths.append(result.length)
    return {"build_s": _median(builds), "query_s": _median(queries), "lengths": lengths}


# ----------------------------------------------------------------------------------------------------------------
# Targets


def targets(world_rows: list[dict[str, Any]], synthetic_rows: list[dict[str, Any]], peer_table: list[dict[str, Any]],
            synthetic_name: str) -> list[dict[str, Any]]:
    """The issue's targets with the figure reached (ratios; 'met' is yes/no/-)."""
    out = []
    peers = [p for p in peer_table if p["case"] == synthetic_name and p["agree"] != "-"]
    if peers:
        fastest_build = min(peers, key=lambda p: p["build_ms"])
        fastest_query = min(peers, key=lambda p: p["query_ms"])
        speed_b = fastest_build["build_ms"] / fastest_build["ours_build_ms"]
        speed_q = fastest_query["query_ms"] / fastest_query["ours_query_ms"]
        out.append({"target": f"{synthetic_name}: VG build >= 50x faster than the fastest peer "
                              f"({fastest_build['peer']})",
                    "reached": f"{speed_b:.1f}x", "met": "yes" if speed_b >= 50 else "no"})
        out.append({"target": f"{synthetic_name}: VG query >= 20x faster than the fastest peer "
                              f"({fastest_query['peer']})",
                    "reached": f"{speed_q:.1f}x", "met": "yes" if speed_q >= 20 else "no"})
    else:
        out.append({"target": "VG >= 50x (build) / 20x (query) faster than the fastest peer",
                    "reached": "peers not run", "met": "-"})
    for rows in (world_rows, synthetic_rows):
        for r in rows:
            if r["algorithm"] == "ca" and r["world"] in ("warehouse", synthetic_name):
                out.append({"target": f"{r['world']}: CA time <= 0.25x VG's (build + queries)",
                            "reached": f"{r['time_vs_vg']:.3f}x", "met": "yes" if r["time_vs_vg"] <= 0.25 else "no"})
    oca = [r for r in world_rows + synthetic_rows if r["algorithm"] == "oca" and not math.isnan(r["vs_vg_opt_max"])]
    if oca:
        worst = max(oca, key=lambda r: r["vs_vg_opt_max"])
        over = [r["world"] for r in oca if r["vs_vg_opt_max"] > 1.10]
        out.append({"target": "OCA length <= 1.10x VG optimum at the same clearance (worst robot, all worlds)",
                    "reached": f"{worst['vs_vg_opt_max']:.3f}x ({worst['world']})",
                    "met": "yes" if not over else f"no: {', '.join(over)}"})
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/bench_planners.py", description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5,
                        help="runs per world and algorithm; medians are reported (default 5)")
    parser.add_argument("--quick", action="store_true",
                        help="1 run, 50 racks, 3 queries, small fleet figures: a smoke run")
    parser.add_argument("--racks", type=int, default=200,
                        help="racks in the synthetic warehouse (4 vertices each; default 200)")
    parser.add_argument("--queries", type=int, default=10,
                        help="random queries on the synthetic warehouse (default 10)")
    parser.add_argument("--worlds", nargs="*", default=None, help="world files (default: worlds/*.json)")
    parser.add_argument("--peers", default="auto",
                        help=f"auto (in-process or {DEFAULT_PEER_VENV.name}/bin/python), off, or a Python "
                             "interpreter path")
    parser.add_argument("--peer-max-vertices", type=int, default=300,
                        help="also run the peers on shipped worlds whose grown obstacles have at most this many "
                             "vertices (default 300)")
    args = parser.parse_args(argv)


    repeat = 1 if args.quick else max(1, args.repeat)
    racks = 50 if args.quick else args.racks
    nq = 3 if args.quick else args.queries
    files = args.worlds if args.worlds is not None else sorted(glob.glob(str(ROOT / "worlds" / "*.json")))
    print(f"planner bench: repeat {repeat}, python {sys.version.split()[0]}, {os.cpu_count()} CPUs\n", flush=True)

    world_rows, peer_cases, ours = [], [], {}
    for path in files:
        try:
            world = load_world(path)
        except TestbedError as exc:
            print(f"skipping {path}: {exc}", file=sys.stderr)
            continue
        world_rows += bench_world(world, repeat=repeat)
        case = peer_case(world, name=world.name)
        if case["vertices"] <= args.peer_max_vertices:
            peer_cases.append(case)
            ours[world.name] = vg_figures(world, repeat=repeat)
            if case["merges"]:  # also hand the peers the unmerged grown obstacles (overlaps, shared edges)
                peer_cases.append(peer_case(world, name=f"{world.name}/unmerged", merged=False))
                ours[f"{world.name}/unmerged"] = ours[world.name]
    print(format_table(world_rows, "Shipped worlds (times are medians; vs_vg_opt = length / VG optimum at the same "
                                   "clearance)"), flush=True)

    synthetic = rack_warehouse(racks, queries=nq)
    synthetic_rows = bench_world(synthetic, repeat=repeat)
    print(format_table(synthetic_rows, f"Synthetic warehouse: {racks} racks, {4 * racks} vertices, "
                                       f"{nq} random queries"), flush=True)
    peer_cases.append(peer_case(synthetic, name=synthetic.name))
    ours[synthetic.name] = vg_figures(synthetic, repeat=repeat)

    peer_rows, where = run_peers(peer_cases, args.peers)
    peer_table = compare_with_peers(ours, peer_rows)
    print(format_table(peer_table, f"Peers on the same grown obstacles and queries [{where}]; agree = lengths within "
                                   f"{AGREE_REL:g} relative of our VG; ours/theirs < 1 means we are faster") or
          f"Peers: {where}\n", flush=True)

    rows = fleet_benchmark(sizes=(10,) if args.quick else (10, 20, 50))
    print(format_table(rows, "Fleet (benchmarks/bench_fleet.py)"), flush=True)
    try:
        rows = import_benchmark(grid_size=256 if args.quick else 1024)
    except (OSError, TestbedError) as exc:
        print(f"Map import figures: not run ({exc})\n")
    else:
        print(format_table(rows, "Map import (benchmarks/bench_maps.py)"), flush=True)

    print(format_table(targets(world_rows, synthetic_rows, peer_table, synthetic.name), "Targets"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
