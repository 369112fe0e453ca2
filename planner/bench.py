"""Planner benchmark: build and query times, lengths against the VG optimum, and the public peers on the same input.

Run ``python -m planner.bench [--repeat N] [--quick]``. It prints, in order:

1. For each shipped world (``worlds/*.json``) and each algorithm (vg, ca, oca): the median graph build time
   and the median per-query time over ``--repeat`` runs, the total path length, that length over the VG
   optimum at the same clearance (VG grown by radius for CA, by radius + the D_s OCA kept for OCA), the
   obstacles considered, fallbacks, and the algorithm's total time over VG's.
2. A synthetic warehouse of ``--racks`` rectangular racks (200 racks = 800 vertices) with seeded random
   queries, the same columns, and, where the peers are available, pyvisgraph and extremitypathfinder timed
   on the same grown obstacles and queries, their lengths checked against ours (1e-6 relative), and our
   time over theirs.
3. The fleet figures (planner.bench_fleet.fleet_benchmark) and map-import figures
   (planner.import_map.import_benchmark), where those modules are present.
4. The issue's targets, each with the figure reached.

Peers: pyvisgraph (imports tqdm without declaring it) and extremitypathfinder (2.7.2 on Python 3.11, which
pins numpy < 2) live in their own virtual environment, by default ``.venv-peers`` at the repository root::

    python -m venv .venv-peers
    .venv-peers/bin/pip install pyvisgraph tqdm extremitypathfinder shapely networkx "numpy<2"

The bench runs the peers in a subprocess of that interpreter (``--peers PYTHON`` picks another, ``--peers
off`` skips them); if they import in the current interpreter they run in-process. The subprocess runs this
file as a script (``--peer-worker``), which is why the top-level imports are stdlib and numpy only.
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
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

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


# ----------------------------------------------------------------------------------------------------------------
# Worlds and queries


def rack_warehouse(racks: int = 200, *, seed: int = 0, queries: int = 10):
    """A World of ``racks`` rectangular racks in rows of RACKS_PER_ROW, with ``queries`` seeded random robots.

    Racks are 4 m x 1 m, 1.5 m apart in a row and 2 m between rows, 2 m from the walls: grown by the 0.3 m
    radius they stay apart (no merging), so the grown obstacles have exactly 4 * racks vertices. Robots
    start and end at random points of the aisles (one robot per query; validated like any world).

    >>> w = rack_warehouse(20, queries=2)
    >>> w.bounds, len(w.obstacles), len(w.robots)
    ((0.0, 0.0, 57.5, 8.0), 20, 2)
    >>> from planner.geometry import ConfigurationSpace
    >>> sum(len(p.exterior.coords) - 1 for p in ConfigurationSpace.build(w.bounds, w.obstacle_polygons(), 0.3).obstacles)
    80
    """
    from planner.world import world_from_dict

    rows = math.ceil(racks / RACKS_PER_ROW)
    w, h = RACK_SIZE
    margin = 2.0
    width = 2 * margin + RACKS_PER_ROW * w + (RACKS_PER_ROW - 1) * RACK_GAP
    height = 2 * margin + rows * h + (rows - 1) * RACK_AISLE
    obstacles = []
    for k in range(racks):
        r, c = divmod(k, RACKS_PER_ROW)
        x0, y0 = margin + c * (w + RACK_GAP), margin + r * (h + RACK_AISLE)
        obstacles.append({"id": f"rack{k:03d}", "polygon": [[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]]})
    rng = np.random.default_rng(seed)
    robots: list[dict[str, Any]] = []
    while len(robots) < queries:
        # a point in an aisle (between rack rows, or the margin) at a random x: always free of racks
        def aisle_point():
            row = int(rng.integers(0, rows + 1))
            y = margin - 1.0 if row == 0 else margin + row * (h + RACK_AISLE) - RACK_AISLE / 2
            return [round(float(rng.uniform(1.0, width - 1.0)), 3), round(y, 3)]

        start, goal = aisle_point(), aisle_point()
        if math.dist(start, goal) < 0.25 * width or any(math.dist(start, r["start"]) < 0.7 or math.dist(goal, r["goal"]) < 0.7 for r in robots):
            continue
        robots.append({"id": f"q{len(robots)}", "start": start, "goal": goal})
    data = {"name": f"racks{racks}", "bounds": [0.0, 0.0, width, height], "obstacles": obstacles, "robots": robots,
            "planner": {"algorithm": "vg", "delta": 0.1, "safety_distance": 0.2}}
    return world_from_dict(data, source=f"<synthetic {racks}-rack warehouse>")


# ----------------------------------------------------------------------------------------------------------------
# Our planners


def _median(values: Sequence[float]) -> float:
    return float(statistics.median(values)) if values else math.nan


def bench_world(world, *, repeat: int, algorithms: Sequence[str] = ALGORITHMS) -> list[dict[str, Any]]:
    """One row per algorithm: median build [s], median query [s], lengths and their ratio to the VG optimum."""
    from planner.base import make_planner
    from planner.errors import NoPathError
    from planner.vg import VGPlanner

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
    from planner.geometry import grow, polygon_parts
    from planner.vg import VGPlanner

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


def run_peers_here(cases: list[dict[str, Any]], peers: Sequence[str]) -> list[dict[str, Any]]:
    """Time each available peer on each case in this interpreter; lengths None where a peer failed."""
    out = []
    for case in cases:
        for peer in peers:
            entry: dict[str, Any] = {"case": case["name"], "peer": peer, "build_s": None, "query_s": [], "lengths": [], "error": ""}
            try:
                if peer == "pyvisgraph":
                    if not case["pyvisgraph_ok"]:
                        raise RuntimeError("obstacles reach the walls (pyvisgraph has no boundary)")
                    _pyvisgraph(case, entry)
                else:
                    _extremitypathfinder(case, entry)
            except Exception as exc:  # a peer's own failure is a result to report, not a crash of the bench
                entry["error"] = f"{type(exc).__name__}: {exc}"[:160]
            out.append(entry)
    return out


def _pyvisgraph(case: dict[str, Any], entry: dict[str, Any]) -> None:
    import pyvisgraph as pvg

    polys = [[pvg.Point(x, y) for x, y in hole] for hole in case["obstacles"]]
    graph = pvg.VisGraph()
    t = time.perf_counter()
    graph.build(polys, workers=1, status=False)
    entry["build_s"] = time.perf_counter() - t
    for sx, sy, gx, gy in case["queries"]:
        t = time.perf_counter()
        try:
            path = graph.shortest_path(pvg.Point(sx, sy), pvg.Point(gx, gy))
        except Exception:
            path = None
        entry["query_s"].append(time.perf_counter() - t)
        entry["lengths"].append(None if not path else sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(path, path[1:])))


def _extremitypathfinder(case: dict[str, Any], entry: dict[str, Any]) -> None:
    from extremitypathfinder import PolygonEnvironment

    def ccw(ring):
        area = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(ring, ring[1:] + ring[:1]))
        return ring if area > 0 else ring[::-1]

    boundary = ccw([tuple(p) for p in case["boundary"]])
    holes = [ccw([tuple(p) for p in hole])[::-1] for hole in case["obstacles"]]  # holes clockwise
    env = PolygonEnvironment()
    t = time.perf_counter()
    env.store(boundary, holes, validate=False)
    env.prepare()
    entry["build_s"] = time.perf_counter() - t
    for sx, sy, gx, gy in case["queries"]:
        t = time.perf_counter()
        try:
            _, length = env.find_shortest_path((sx, sy), (gx, gy))
        except Exception:
            length = None
        entry["query_s"].append(time.perf_counter() - t)
        entry["lengths"].append(None if length is None or not math.isfinite(length) else float(length))


def available_peers_here() -> list[str]:
    found = []
    for name in ("pyvisgraph", "extremitypathfinder"):
        try:
            __import__(name)
            found.append(name)
        except Exception:
            pass
    return found


def run_peers(cases: list[dict[str, Any]], how: str) -> tuple[list[dict[str, Any]], str]:
    """Run the peers where they are: here, in the peer venv's interpreter, or not at all. Returns (rows, where)."""
    if how == "off" or not cases:
        return [], "skipped (--peers off)" if how == "off" else "no cases"
    here = available_peers_here() if how == "auto" else []
    if len(here) == 2:
        return run_peers_here(cases, here), f"in-process ({sys.executable})"
    python = Path(how) if how != "auto" else DEFAULT_PEER_VENV / "bin" / "python"
    if not python.exists():
        if here:
            return run_peers_here(cases, here), f"in-process, only {', '.join(here)}"
        return [], f"not installed (no {python}; see the module docstring)"
    job = json.dumps({"cases": cases})
    proc = subprocess.run([str(python), str(Path(__file__).resolve()), "--peer-worker"], input=job,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        return [], f"peer worker failed: {proc.stderr.strip().splitlines()[-1:] or proc.returncode}"
    return json.loads(proc.stdout), f"subprocess ({python})"


def peer_worker() -> int:
    """Read a job on stdin, time the peers importable here, write the rows on stdout (the subprocess side)."""
    job = json.loads(sys.stdin.read())
    json.dump(run_peers_here(job["cases"], available_peers_here()), sys.stdout)
    return 0


def compare_with_peers(ours: dict[str, dict[str, Any]], peer_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per case and peer: their build/query medians, our time over theirs, and how many lengths agree with VG."""
    rows = []
    for p in peer_rows:
        mine = ours[p["case"]]
        lengths = p["lengths"]
        agree = sum(1 for a, b in zip(mine["lengths"], lengths)
                    if a is not None and b is not None and abs(a - b) <= AGREE_REL * max(1.0, a))
        worse = [f"{k}:{b if b is None else round(b, 4)}!={round(a, 4)}" for k, (a, b) in enumerate(zip(mine["lengths"], lengths))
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
    from planner.vg import VGPlanner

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
# Output


def format_table(rows: Sequence[dict[str, Any]], title: str = "") -> str:
    """An aligned text table of dict rows (floats with 4 significant digits, NaN as '-').

    >>> print(format_table([{"a": 1, "b": 0.123456}, {"a": 22, "b": float("nan")}]), end="")
     a       b
     1  0.1235
    22       -
    """
    if not rows:
        return f"{title}\n  (none)\n" if title else ""
    keys = list(dict.fromkeys(k for r in rows for k in r))

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "-" if math.isnan(v) else f"{v:.4g}" if abs(v) < 1e5 else f"{v:.0f}"
        return str(v)

    cells = [[cell(r.get(k, "")) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    lines = [title] if title else []
    lines.append("  ".join(k.rjust(w) for k, w in zip(keys, widths)))
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines) + "\n"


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
        out.append({"target": f"{synthetic_name}: VG build >= 50x faster than the fastest peer ({fastest_build['peer']})",
                    "reached": f"{speed_b:.1f}x", "met": "yes" if speed_b >= 50 else "no"})
        out.append({"target": f"{synthetic_name}: VG query >= 20x faster than the fastest peer ({fastest_query['peer']})",
                    "reached": f"{speed_q:.1f}x", "met": "yes" if speed_q >= 20 else "no"})
    else:
        out.append({"target": "VG >= 50x (build) / 20x (query) faster than the fastest peer", "reached": "peers not run", "met": "-"})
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
    parser = argparse.ArgumentParser(prog="python -m planner.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per world and algorithm; medians are reported (default 5)")
    parser.add_argument("--quick", action="store_true", help="1 run, 50 racks, 3 queries, small fleet figures: a smoke run")
    parser.add_argument("--racks", type=int, default=200, help="racks in the synthetic warehouse (4 vertices each; default 200)")
    parser.add_argument("--queries", type=int, default=10, help="random queries on the synthetic warehouse (default 10)")
    parser.add_argument("--worlds", nargs="*", default=None, help="world files (default: worlds/*.json)")
    parser.add_argument("--peers", default="auto", help=f"auto (in-process or {DEFAULT_PEER_VENV.name}/bin/python), off, or a Python interpreter path")
    parser.add_argument("--peer-max-vertices", type=int, default=300,
                        help="also run the peers on shipped worlds whose grown obstacles have at most this many vertices (default 300)")
    parser.add_argument("--peer-worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.peer_worker:
        return peer_worker()

    from planner.errors import TestbedError
    from planner.world import load_world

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
    print(format_table(world_rows, "Shipped worlds (times are medians; vs_vg_opt = length / VG optimum at the same clearance)"), flush=True)

    synthetic = rack_warehouse(racks, queries=nq)
    synthetic_rows = bench_world(synthetic, repeat=repeat)
    print(format_table(synthetic_rows, f"Synthetic warehouse: {racks} racks, {4 * racks} vertices, {nq} random queries"), flush=True)
    peer_cases.append(peer_case(synthetic, name=synthetic.name))
    ours[synthetic.name] = vg_figures(synthetic, repeat=repeat)

    peer_rows, where = run_peers(peer_cases, args.peers)
    peer_table = compare_with_peers(ours, peer_rows)
    print(format_table(peer_table, f"Peers on the same grown obstacles and queries [{where}]; agree = lengths within "
                                   f"{AGREE_REL:g} relative of our VG; ours/theirs < 1 means we are faster") or
          f"Peers: {where}\n", flush=True)

    try:
        from planner.bench_fleet import fleet_benchmark
    except ImportError:
        print("Fleet figures: planner.bench_fleet not available\n")
    else:
        rows = fleet_benchmark(sizes=(10,) if args.quick else (10, 20, 50))
        print(format_table(rows, "Fleet (planner.bench_fleet.fleet_benchmark)"), flush=True)
    try:
        from planner.import_map import import_benchmark
    except ImportError:
        print("Map import figures: planner.import_map not available\n")
    else:
        try:
            rows = import_benchmark(grid_size=256 if args.quick else 1024)
        except (OSError, TestbedError) as exc:
            print(f"Map import figures: not run ({exc})\n")
        else:
            print(format_table(rows, "Map import (planner.import_map.import_benchmark)"), flush=True)

    print(format_table(targets(world_rows, synthetic_rows, peer_table, synthetic.name), "Targets"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
