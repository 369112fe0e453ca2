"""The public peers (pyvisgraph, extremitypathfinder) timed on cases from bench_planners.py; standard library only.

Run by bench_planners.py in the peers' own interpreter: a JSON job on stdin, the rows as JSON on stdout.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from typing import Any


def run_peers_here(cases: list[dict[str, Any]], peers: Sequence[str]) -> list[dict[str, Any]]:
    """Time each available peer on each case in this interpreter; lengths None where a peer failed."""
    out = []
    for case in cases:
        for peer in peers:
            entry: dict[str, Any] = {"case": case["name"], "peer": peer, "build_s": None, "query_s": [],
                                     "lengths": [], "error": ""}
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
        length = None if not path else sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(path, path[1:]))
        entry["lengths"].append(length)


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


def peer_worker() -> int:
    """Read a job on stdin, time the peers importable here, write the rows on stdout (the subprocess side)."""
    job = json.loads(sys.stdin.read())
    json.dump(run_peers_here(job["cases"], available_peers_here()), sys.stdout)
    return 0



if __name__ == "__main__":
    raise SystemExit(peer_worker())
