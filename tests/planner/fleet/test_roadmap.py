"""Roadmap.add_straight_runs against the straightforward sweep it replaces (every pair of every node, every sweep):
the same links with the same weights (their order in adjacency is not used: the search sorts neighbours by id)."""

from __future__ import annotations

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


class _DeepCopy(Roadmap):
    def copy(self) -> Roadmap:  # the reference: every neighbour dict copied up front
        return Roadmap(self.cspace, self.points.copy(), [dict(a) for a in self.adjacency])


@pytest.mark.parametrize("seed", range(3))
def test_a_copy_extends_like_a_deep_copy_and_leaves_the_original_alone(seed):
    """Copy on write: points added to a copy (some already in the roadmap, some twice) and links made on it
    give the links and ids of a deep copy, and the original's links, points and ids stay as they were."""
    rng = np.random.default_rng(seed)
    racks = [box(3 + 6 * c, 2 + 2.5 * r, 8 + 6 * c, 3 + 2.5 * r) for r in range(3) for c in range(3)]
    cs = ConfigurationSpace.build((0, 0, 24, 11), racks, 0.3)
    original = Roadmap.build(cs)
    before = ([list(a.items()) for a in original.adjacency], original.points.copy())
    reference = _DeepCopy(cs, original.points, original.adjacency).copy()
    new = np.concatenate([rng.uniform((0.5, 0.5), (23.5, 10.5), (12, 2)), original.points[[0, 5]]])
    new = np.concatenate([new, new[:3]])
    copies = []
    for rm in (original.copy(), reference):
        ids = rm.add_points(new)
        rm.link(ids[0], 3, 9.0)
        copies.append((ids, [list(a.items()) for a in rm.adjacency], rm.points))
    assert copies[0][0] == copies[1][0] and copies[0][1] == copies[1][1]
    np.testing.assert_array_equal(copies[0][2], copies[1][2])
    assert [list(a.items()) for a in original.adjacency] == before[0]
    np.testing.assert_array_equal(original.points, before[1])
    assert original.add_points(new[:1], link=False) == [len(before[1])]  # the copy's points are not the original's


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
