"""Roadmap.add_straight_runs against the straightforward sweep it replaces (every pair of every node, every sweep):
the same links with the same weights (their order in adjacency is not used: the search sorts neighbours by id)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from planner.fleet.roadmap import Roadmap
from planner.geometry import ConfigurationSpace


def _straight_runs_every_pair(points: np.ndarray, adjacency: list[dict[int, float]]) -> None:
    """The reference: sweep until nothing changes, at each node test all pairs of its neighbours."""
    changed = True
    while changed:
        changed = False
        for v in range(len(points)):
            nbrs = list(adjacency[v])
            if len(nbrs) < 2:
                continue
            d = points[nbrs] - points[v]
            u = d / np.linalg.norm(d, axis=1)[:, None]
            cross = u[:, None, 0] * u[None, :, 1] - u[:, None, 1] * u[None, :, 0]
            i, j = np.nonzero((np.abs(cross) < 1e-9) & (u @ u.T < -1 + 1e-9))
            for a, b in zip(i.tolist(), j.tolist()):
                x, y = nbrs[a], nbrs[b]
                if x < y and y not in adjacency[x]:
                    adjacency[x][y] = adjacency[y][x] = float(np.linalg.norm(points[x] - points[y]))
                    changed = True


def _grid_roadmap(rng: np.random.Generator) -> tuple[np.ndarray, list[dict[int, float]]]:
    """Points on a shuffled 9 x 7 grid (rows, columns and diagonals of collinear points) plus a few off it,
    linked to random nearby points: chains of collinear edges of every length, crossing each other."""
    grid = np.array([(x * 1.5, y * 0.7) for x in range(9) for y in range(7)], dtype=float)
    points = rng.permutation(np.concatenate([grid, rng.uniform((0, 0), (12, 4.2), (15, 2))]))
    adjacency: list[dict[int, float]] = [{} for _ in points]
    for a in range(len(points)):
        near = np.argsort(np.linalg.norm(points - points[a], axis=1))[1:9]
        for b in rng.choice(near, size=4, replace=False).tolist():
            w = float(np.linalg.norm(points[a] - points[b]))
            adjacency[a][b] = adjacency[b][a] = w
    return points, adjacency


@pytest.mark.parametrize("seed", range(5))
def test_straight_runs_are_the_every_pair_sweeps_edges_and_weights(seed):
    points, adjacency = _grid_roadmap(np.random.default_rng(seed))
    want = [dict(a) for a in adjacency]
    _straight_runs_every_pair(points, want)
    roadmap = Roadmap(ConfigurationSpace.build((-1, -1, 13, 5), [], 0.1), points, [dict(a) for a in adjacency])
    roadmap.add_straight_runs()
    assert roadmap.adjacency == want
    assert sum(map(len, want)) > 1.3 * sum(map(len, adjacency))  # many runs were added


class _WithoutRuns(Roadmap):
    def add_straight_runs(self) -> None:  # build's roadmap before its straight runs
        pass


def test_straight_runs_of_a_warehouse_roadmap_are_the_every_pair_sweeps():
    racks = [box(3 + 6 * c, 2 + 2.5 * r, 8 + 6 * c, 3 + 2.5 * r) for r in range(4) for c in range(4)]
    cs = ConfigurationSpace.build((0, 0, 30, 14), racks, 0.3)
    base = _WithoutRuns.build(cs)
    want = [dict(a) for a in base.adjacency]
    _straight_runs_every_pair(base.points, want)
    got = Roadmap(cs, base.points, [dict(a) for a in base.adjacency])
    got.add_straight_runs()
    assert got.adjacency == want
    assert Roadmap.build(cs).adjacency == want
    assert sum(map(len, want)) > 1.5 * sum(map(len, base.adjacency))


def extended_by_hand(roadmap: Roadmap, ends, more=(), legs=()) -> tuple[Roadmap, list[int]]:
    """The reference for Roadmap.extend: a deep copy of the roadmap, the points added to it with add_points (each
    end linked when free, then the free points of more, then each leg's ends, linked when free) and each leg
    linked; the copy and the ends' ids."""
    rm = Roadmap(roadmap.cspace, roadmap.points.copy(), [dict(a) for a in roadmap.adjacency])
    ids = [rm.add_points(np.asarray([e], dtype=float), link=rm.cspace.point_free(e))[0] for e in ends]
    rm.add_points(np.asarray(more, dtype=float).reshape(-1, 2))
    for a, b in legs:
        ia, ib = (rm.add_points(np.asarray([q], dtype=float), link=rm.cspace.point_free(q))[0] for q in (a, b))
        if ia != ib and math.dist(a, b) > 0:
            rm.link(ia, ib, math.dist(a, b))
    return rm, ids


def links_of(roadmap: Roadmap, ext) -> list[set[int]]:
    """Every node's neighbours in an extension of roadmap: the roadmap's own links and the extension's rows."""
    return [(set(roadmap.adjacency[u]) if u < len(roadmap) else set())
            | set(ext.o_nbr[ext.o_ptr[u]:ext.o_ptr[u + 1]].tolist()) for u in range(len(ext.points))]


@pytest.mark.parametrize("seed", range(4))
def test_an_extension_has_the_nodes_and_links_of_the_points_added_to_a_copy(seed):
    """Roadmap.extend (own points seen through a per-point memo, own-own pairs through a per-pair one, legs in one
    pass) against
    add_points on a deep copy: the same points, ids and links, with ends inside the inflation joined by legs
    only, points given twice or lying on roadmap nodes, and the memo used again; the roadmap is left as it was."""
    rng = np.random.default_rng(seed)
    racks = [box(3 + 6 * c, 2 + 2.5 * r, 8 + 6 * c, 3 + 2.5 * r) for r in range(3) for c in range(3)]
    cs = ConfigurationSpace.build((0, 0, 24, 11), racks, 0.3)
    roadmap = Roadmap.build(cs)
    before = ([dict(a) for a in roadmap.adjacency], roadmap.points.copy())
    pool = rng.uniform((0.5, 0.5), (23.5, 10.5), (40, 2))
    checked = legged = 0
    for k in range(6):
        ends = [tuple(map(float, q)) for q in pool[rng.choice(len(pool), 2, replace=False)]]
        legs = []
        if k % 3 == 1:  # an end just inside a rack's inflation, joined by a leg to a free point straight out
            ends[1] = (4.0, 1.85)
            legs = [((4.0, 1.85), (4.0, 1.2))]
        more = np.concatenate([pool[rng.choice(len(pool), 8, replace=False)], roadmap.points[[0, 7]],
                               np.asarray([ends[0]])])
        ext = roadmap.extend(np.asarray(ends), more, legs)
        ref, ids = extended_by_hand(roadmap, ends, more, legs)
        assert ext.ids == ids
        np.testing.assert_array_equal(ext.points, ref.points)
        assert links_of(roadmap, ext) == [set(a) for a in ref.adjacency]
        for u in range(len(roadmap)):  # a roadmap node's row holds only the links the roadmap lacks
            assert not set(ext.o_nbr[ext.o_ptr[u]:ext.o_ptr[u + 1]].tolist()) & set(roadmap.adjacency[u])
        checked += 1
        legged += bool(legs) and not cs.point_free(ends[1]) and len(ref.adjacency[ids[1]]) == 1
    assert checked == 6 and legged == 2
    # the pools' points recur: fewer pairs tested than the six extensions hold
    assert 0 < len(roadmap._pairs) < 6 * 11 * 10 // 2
    assert [dict(a) for a in roadmap.adjacency] == before[0]
    np.testing.assert_array_equal(roadmap.points, before[1])


def test_straight_runs_find_opposites_across_the_angle_zero():
    # one direction just below angle 2 pi (y -1e-12), its opposite at pi: a chain y - v - x along the x axis,
    # and another along the y axis as a control
    points = np.array([[0.0, 0.0], [2.0, -1e-12], [-1.5, 0.0], [0.0, 1.0], [0.0, -3.0], [1.0, 1.0]])
    adjacency: list[dict[int, float]] = [{} for _ in points]
    for a, b in ((0, 1), (0, 2), (0, 3), (0, 4), (0, 5)):
        adjacency[a][b] = adjacency[b][a] = float(np.linalg.norm(points[a] - points[b]))
    want = [dict(a) for a in adjacency]
    _straight_runs_every_pair(points, want)
    assert 2 in want[1] and 4 in want[3] and 5 not in want[2]
    roadmap = Roadmap(ConfigurationSpace.build((-5, -5, 5, 5), [], 0.1), points, adjacency)
    roadmap.add_straight_runs()
    assert roadmap.adjacency == want
