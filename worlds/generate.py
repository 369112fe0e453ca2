"""Writes the shipped world files (worlds/*.json) reproducibly: `python worlds/generate.py` rewrites them all.

Each world is built by one small function from fixed numbers or a fixed seed, then checked with
planner.world.world_from_dict (bounds, clearances, reachability) before it is written, so a shipped file
always loads. Coordinates are rounded to 1e-4 m (cluttered) or written exactly as given, so the JSON is
stable across runs and machines.

Worlds and what each one exercises (README, "Shipped worlds", has the long form):

- warehouse:    30 m x 20 m, two blocks of shelving racks, a cross aisle, pillars, docks; 10 robots.
- paper:        the paper's scenario (Figs 4-6): 3 robots, 3 goals, 6 obstacles, baselines cross some of them.
- u_trap:       a concave U that opens toward the start (CA's waypoints fall inside the U).
- corridor:     two halves, each crossed by one corridor; the upper one is too narrow for radius + D_s.
- offset_block: obstacles that do not cross the baseline but sit on CA's offset waypoints and links.
- cluttered:    120 random non-overlapping polygons (convex and concave), 6 robots.
- degenerate:   collinear vertices, a shared edge, merged grown obstacles, a start on a grown boundary,
                a goal on a grown corner; every robot's shortest length is hand-checkable.
- far_origin:   degenerate shifted by +20000 m in x (floating-point robustness far from the origin).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Polygon

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run as a script from anywhere: find the planner package

from planner.scenarios import RADIUS, box, dock_warehouse, poly, robot  # noqa: E402
from planner.world import world_from_dict  # noqa: E402

# ----------------------------------------------------------------------------------------------------------------


def paper() -> dict[str, Any]:
    """The paper's scenario: 3 robots on the west, 3 goals on the east, 6 obstacles.

    The three baselines cross at the middle obstacle O3; O1, O2, O4, O5 sit on one or two baselines and O6
    on none, so CA considers a subset of the obstacles for each robot while VG considers all six.
    """
    obstacles = [
        poly("O1", [(5.0, 5.6), (7.0, 5.4), (7.3, 7.0), (5.4, 7.4)]),            # on R1's baseline
        box("O2", 4.5, 14.6, 1.6, 1.6, yaw=0.3),                                  # on R3's baseline
        poly("O3", [(9.0, 9.0), (11.2, 9.2), (11.0, 11.0), (9.8, 11.6), (8.8, 10.6)]),  # on all three
        poly("O4", [(14.0, 13.8), (16.0, 14.2), (15.0, 16.2)]),                   # on R1's baseline
        box("O5", 15.5, 6.0, 1.4, 2.2),                                           # on R3's baseline
        poly("O6", [(9.0, 16.0), (12.0, 16.0), (12.0, 17.5), (9.0, 17.5)]),       # on none
    ]
    robots = [
        robot("R1", (1.0, 2.0), (19.0, 18.0)),
        robot("R2", (1.0, 10.0), (19.0, 10.0)),
        robot("R3", (1.0, 18.0), (19.0, 2.0)),
    ]
    return {
        "name": "paper",
        "description": "The paper's scenario (Figs 4-6, Table 1): 3 robots, 3 goals, 6 obstacles; each baseline "
                       "crosses a subset of the obstacles.",
        "bounds": [0.0, 0.0, 20.0, 20.0],
        "obstacles": obstacles,
        "robots": robots,
        "robot": {"radius": RADIUS},
        "planner": {"algorithm": "oca", "delta": 0.2, "safety_distance": 0.2},
    }


def u_trap() -> dict[str, Any]:
    """A U (0.5 m walls, 4 m x 4 m) opening west toward the start, and a second robot crossing it diagonally.

    The baseline enters the U's mouth: CA's crossing is the back wall, and its waypoints offset by
    m + delta from the arms' tips must get the robot out around an arm, not into the pocket.
    """
    u = [(5.0, 3.0), (9.0, 3.0), (9.0, 7.0), (5.0, 7.0), (5.0, 6.5), (8.5, 6.5), (8.5, 3.5), (5.0, 3.5)]
    robots = [
        robot("into_mouth", (1.5, 5.0), (12.5, 5.0), 0.0),
        robot("diagonal", (2.0, 1.0), (12.0, 9.0)),
        robot("inside_out", (7.0, 5.0), (12.5, 8.5)),  # starts in the pocket
    ]
    return {
        "name": "u_trap",
        "description": "A concave U obstacle opening toward the start: the straight line runs into the pocket.",
        "bounds": [0.0, 0.0, 14.0, 10.0],
        "obstacles": [poly("U", u)],
        "robots": robots,
        "robot": {"radius": RADIUS},
        "planner": {"algorithm": "oca", "delta": 0.1, "safety_distance": 0.2},
    }


def corridor() -> dict[str, Any]:
    """A divider splits the world in two; a 4 m thick barrier in each half leaves one corridor.

    South corridor 1.2 m wide: fits radius 0.3 + D_s 0.2 on both sides (1.0 m). North corridor 0.8 m wide:
    fits the bare robot (0.6 m) but not radius + D_s, and it is the north robot's only way, so OCA must say
    it cannot keep D_s; with adaptive_safety_distance it keeps at most (0.8 / 2 - 0.3) = 0.1 m.
    """
    obstacles = [
        box("divider", 10.0, 5.0, 20.0, 0.4),                # y 4.8..5.2, wall to wall
        poly("south_barrier_low", [(8.0, 0.0), (12.0, 0.0), (12.0, 1.9), (8.0, 1.9)]),
        poly("south_barrier_high", [(8.0, 3.1), (12.0, 3.1), (12.0, 4.8), (8.0, 4.8)]),  # corridor y 1.9..3.1
        poly("north_barrier_low", [(8.0, 5.2), (12.0, 5.2), (12.0, 7.1), (8.0, 7.1)]),
        poly("north_barrier_high", [(8.0, 7.9), (12.0, 7.9), (12.0, 10.0), (8.0, 10.0)]),  # corridor y 7.1..7.9
    ]
    robots = [
        robot("south_wide", (1.5, 1.0), (18.5, 4.0)),
        robot("north_narrow", (1.5, 6.0), (18.5, 9.0)),
    ]
    return {
        "name": "corridor",
        "description": "Two corridors 4 m long: 1.2 m (fits radius + D_s) and 0.8 m (fits only the bare robot).",
        "bounds": [0.0, 0.0, 20.0, 10.0],
        "obstacles": obstacles,
        "robots": robots,
        "robot": {"radius": RADIUS},
        "planner": {"algorithm": "oca", "delta": 0.1, "safety_distance": 0.2, "adaptive_safety_distance": True},
    }


def offset_block() -> dict[str, Any]:
    """Obstacles off the baseline that block CA's offset waypoints or the links between them.

    South robot, baseline y = 5: block A crosses it at x 8..10 (|y - 5| <= 1.5). Four small blocks above and
    below the baseline, none touching it even when grown, sit on the links start -> A's waypoints and
    A's waypoints -> goal. North robot, baseline y = 15: block G crosses it (|y - 15| <= 1); plates H and H2
    0.65 m beyond G (grown gap 0.05 m, so they stay separate) cover every place the waypoints of Eq. (1)
    can land (m + delta beyond G, delta = 0.5), so each of those waypoints falls inside another obstacle.
    """
    obstacles = [
        box("A", 9.0, 5.0, 2.0, 3.0),
        box("link_NW", 4.5, 6.3, 1.0, 0.8), box("link_SW", 4.5, 3.7, 1.0, 0.8),
        box("link_NE", 13.5, 6.3, 1.0, 0.8), box("link_SE", 13.5, 3.7, 1.0, 0.8),
        box("G", 9.0, 15.0, 2.0, 2.0),
        poly("H", [(6.5, 16.65), (11.5, 16.65), (11.5, 18.0), (6.5, 18.0)]),
        poly("H2", [(6.5, 12.0), (11.5, 12.0), (11.5, 13.35), (6.5, 13.35)]),
    ]
    robots = [
        robot("south", (1.0, 5.0), (17.0, 5.0), 0.0),
        robot("north", (1.0, 15.0), (17.0, 15.0), 0.0),
    ]
    return {
        "name": "offset_block",
        "description": "Obstacles that do not cross the baseline block CA's offset waypoints and links.",
        "bounds": [0.0, 0.0, 18.0, 20.0],
        "obstacles": obstacles,
        "robots": robots,
        "robot": {"radius": RADIUS},
        "planner": {"algorithm": "oca", "delta": 0.5, "safety_distance": 0.15, "adaptive_safety_distance": True},
    }


def random_polygon(rng: np.random.Generator, cx: float, cy: float, size: float) -> Polygon:
    """A convex (hull of random points) or concave (star) polygon around (cx, cy), about size [m] across."""
    if rng.random() < 0.5:
        n = int(rng.integers(5, 9))
        ang = rng.uniform(0, 2 * math.pi, n)
        rad = rng.uniform(0.3, 0.5, n) * size
        pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], axis=1)
        return Polygon(np.round(pts, 4)).convex_hull
    n = int(rng.integers(4, 7)) * 2
    ang = np.sort(rng.uniform(0, 2 * math.pi, n))
    rad = np.where(np.arange(n) % 2 == 0, 0.5, rng.uniform(0.18, 0.3)) * size
    pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], axis=1)
    return Polygon(np.round(pts, 4))


def cluttered(seed: int = 7, count: int = 120) -> dict[str, Any]:
    """count random polygons, convex and concave, at least 0.15 m apart (some merge when grown); 6 robots."""
    rng = np.random.default_rng(seed)
    bounds = (0.0, 0.0, 30.0, 30.0)
    placed: list[Polygon] = []
    while len(placed) < count:
        size = float(rng.uniform(0.8, 2.0))
        cx, cy = (float(v) for v in rng.uniform(3.0, 27.0, 2))
        p = random_polygon(rng, cx, cy, size)
        if not p.is_valid or p.area < 0.05:
            continue
        if any(p.distance(q) < 0.15 for q in placed):
            continue
        placed.append(p)
    obstacles = [poly(f"P{k:03d}", list(p.exterior.coords)[:-1]) for k, p in enumerate(placed)]
    ys = [3.0, 8.0, 13.0, 18.0, 23.0, 27.0]
    robots = [robot(f"r{k + 1}", (0.8, y), (29.2, 30.0 - y)) for k, y in enumerate(ys)]
    robots.append(robot("r7", (15.0, 0.8), (15.0, 29.2)))
    return {
        "name": "cluttered",
        "description": f"{count} random non-overlapping polygons (convex and star-shaped concave), seed {seed}.",
        "bounds": list(bounds),
        "obstacles": obstacles,
        "robots": robots,
        "robot": {"radius": RADIUS},
        "planner": {"algorithm": "oca", "delta": 0.1, "safety_distance": 0.15, "adaptive_safety_distance": True},
    }


#: Hand-computed shortest lengths [m] of degenerate.json (and far_origin.json) at clearance = radius 0.3 m.
#: r_along:     runs along B's grown side x = 9.7 from y 5.5 to 9.0 (starts on the grown boundary): 3.5.
#: r_shared:    A and B2 share the edge x = 6; grown union [3.7, 8.3] x [1.7, 4.3]; around it:
#:              2 * hypot(2.3, 0.7) + 2.6.
#: r_collinear: C has midpoints on every side; grown [13.7, 16.3] x [1.7, 4.3]: 2 * hypot(1.3, 0.7) + 2.6.
#: r_merged:    D and E 0.4 m apart merge when grown: [3.7, 8.7] x [7.7, 10.3]: 2 * hypot(2.5, 0.7) + 2.6.
#: r_corner:    ends on B's mitred grown corner (12.3, 7.3), straight: hypot(5.7, 2.7).
DEGENERATE_LENGTHS = {
    "r_along": 3.5,
    "r_shared": 2 * math.hypot(2.3, 0.7) + 2.6,
    "r_collinear": 2 * math.hypot(1.3, 0.7) + 2.6,
    "r_merged": 2 * math.hypot(2.5, 0.7) + 2.6,
    "r_corner": math.hypot(5.7, 2.7),
}


def degenerate(dx: float = 0.0, name: str = "degenerate") -> dict[str, Any]:
    """Degenerate geometry with hand-checkable shortest lengths (DEGENERATE_LENGTHS), shifted by dx [m] in x."""
    def s(points):
        return [(x + dx, y) for x, y in points]

    obstacles = [
        poly("A", s([(4.0, 2.0), (6.0, 2.0), (6.0, 4.0), (4.0, 4.0)])),
        poly("B2", s([(6.0, 2.0), (8.0, 2.0), (8.0, 4.0), (6.0, 4.0)])),                 # shares A's east edge
        poly("B", s([(10.0, 5.0), (12.0, 5.0), (12.0, 7.0), (10.0, 7.0)])),
        poly("C", s([(14.0, 2.0), (15.0, 2.0), (16.0, 2.0), (16.0, 3.0), (16.0, 4.0),    # collinear vertices
                     (15.0, 4.0), (14.0, 4.0), (14.0, 3.0)])),
        poly("D", s([(4.0, 8.0), (6.0, 8.0), (6.0, 10.0), (4.0, 10.0)])),
        poly("E", s([(6.4, 8.0), (8.4, 8.0), (8.4, 10.0), (6.4, 10.0)])),                 # 0.4 m from D: merges
    ]
    robots = [
        robot("r_along", (9.7 + dx, 5.5), (9.7 + dx, 9.0)),      # start exactly on B's grown boundary
        robot("r_shared", (6.0 + dx, 1.0), (6.0 + dx, 5.0)),     # straight line runs along the shared edge
        robot("r_collinear", (15.0 + dx, 1.0), (15.0 + dx, 5.0)),
        robot("r_merged", (6.2 + dx, 7.0), (6.2 + dx, 11.0)),    # straight line through the merged gap
        robot("r_corner", (18.0 + dx, 10.0), (12.3 + dx, 7.3)),  # goal on B's grown (mitred) corner
    ]
    return {
        "name": name,
        "description": "Degenerate geometry with hand-checkable lengths: collinear vertices, a shared edge, "
                       "merged grown obstacles, a start on a grown boundary, a goal on a grown corner"
                       + (f"; shifted {dx:g} m in x" if dx else "") + ".",
        "bounds": [0.0 + dx, 0.0, 20.0 + dx, 12.0],
        "obstacles": obstacles,
        "robots": robots,
        "robot": {"radius": RADIUS},
        "planner": {"algorithm": "oca", "delta": 0.1, "safety_distance": 0.2, "adaptive_safety_distance": True},
    }


def far_origin() -> dict[str, Any]:
    return degenerate(dx=20000.0, name="far_origin")


WORLDS = {
    "warehouse": dock_warehouse,
    "paper": paper,
    "u_trap": u_trap,
    "corridor": corridor,
    "offset_block": offset_block,
    "cluttered": cluttered,
    "degenerate": degenerate,
    "far_origin": far_origin,
}


def write_all(directory: Path = HERE, names: list[str] | None = None) -> list[Path]:
    """Build, validate and write each world; returns the paths written. Raises WorldError on a bad world."""
    written = []
    for name in names or list(WORLDS):
        data = WORLDS[name]()
        path = directory / f"{name}.json"
        world_from_dict(data, source=str(path))  # validate before writing
        path.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"worlds to write (default: all of {', '.join(WORLDS)})")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in WORLDS]
    if unknown:
        parser.error(f"unknown world {unknown[0]!r}; choose from {', '.join(WORLDS)}")
    for path in write_all(names=args.names or None):
        print(path.relative_to(HERE.parent))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
