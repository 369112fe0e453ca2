"""The traffic: committed robots' trajectories, indexed once, that one more robot is checked and searched against.

The fleet is planned one robot at a time; every motion committed so far is held here as linear pieces
(planner.fleet.conflicts.Pieces) with an STRtree over their swept segments. The exact conflict check of a
new robot (conflicts) and the safe-interval search's window caches (planner.fleet.sipp) read it. The local
search takes committed robots out again (hide) and puts them back (show) without re-indexing: their pieces
stay, so windows cached against them stay valid, but no check counts them.

Committing is incremental: each trajectory's pieces and swept segments are made once, and the STRtree covers
the pieces up to some point, the ones committed since (at most a quarter of all, or TAIL) sitting in a second,
small tree; the big one is built again over all only when the second outgrows that. (The priority search,
planner.fleet.pbs, commits hundreds of motions into one traffic and checks one after each: a tree built
again over every piece at each check cost it seconds.)
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import shapely

from planner.fleet.conflicts import (
    Approach,
    Pieces,
    candidate_pairs,
    closest_approach,
    conflicts_from,
    piece_arrays,
)
from planner.plan import Conflict, RobotPlan

#: Pieces committed since the big STRtree was built that a second, small tree holds (or a quarter of all pieces,
#: when more) before the big one is built again over all.
TAIL = 256


class Traffic:
    """Committed robots' trajectories, indexed once, for checking one more robot against all of them."""

    def __init__(self, allowed: float):
        self.allowed = float(allowed)
        self.ids: list[str] = []
        self._parts: list[Pieces] = []
        self._pieces: Pieces | None = None
        self._joined = 0  # parts in _pieces
        self._segments = np.empty(0, dtype=object)  # swept segment of each piece in _pieces
        self._tree: shapely.STRtree | None = None  # over the pieces before _indexed
        self._indexed = 0
        self._tail: shapely.STRtree | None = None  # over the pieces from _indexed to _tail_to
        self._tail_to = 0
        self.hidden: set[int] = set()
        """Indices (into ids) of committed trajectories taken out again (the local search re-plans them): their
        pieces stay indexed, so windows cached against them stay valid, but no check counts them."""
        self._dead = np.zeros(0, dtype=bool)
        self.retired = np.zeros(0, dtype=bool)
        """Per committed trajectory: hidden for good (retire)."""
        self.retirements = 0
        self._hits: dict[int, tuple[RobotPlan, np.ndarray]] = {}  # clear(remember=True): id(plan) -> (plan, hit)

    def add(self, plan: RobotPlan) -> int:
        """Commit one more trajectory; its index (into ids)."""
        self._parts.append(piece_arrays(plan.path, plan.times, len(self.ids)))
        self.ids.append(plan.id)
        self._dead = np.append(self._dead, False)
        self.retired = np.append(self.retired, False)
        return len(self.ids) - 1

    def hide(self, indices: Iterable[int]) -> None:
        """Take committed trajectories (indices into ids) out of every check; show() puts them back."""
        self.hidden.update(int(k) for k in indices)
        self._dead[list(self.hidden)] = True

    def retire(self, indices: Iterable[int]) -> None:
        """Hide committed trajectories for good (no check counts them again, show and count_only refuse them), so
        the searches leave their pieces out of what they solve from now on; the pieces stay, numbered as they were."""
        k = sorted({int(i) for i in indices})
        if k:
            self.hide(k)
            self.retired[k] = True
            self.retirements += 1

    def show(self, indices: Iterable[int]) -> None:
        indices = [int(k) for k in indices]
        self._refuse_retired(indices)
        self.hidden.difference_update(indices)
        self._dead[:] = False
        self._dead[list(self.hidden)] = True

    def count_only(self, indices: Iterable[int]) -> None:
        """Count exactly these committed trajectories (indices into ids): every other one hidden."""
        keep = {int(k) for k in indices}
        self._refuse_retired(keep)
        self.hidden = set(range(len(self.ids))) - keep
        self._dead[:] = True
        self._dead[sorted(keep)] = False

    def _refuse_retired(self, indices: Iterable[int]) -> None:
        back = [k for k in indices if self.retired[k]]
        if back:
            raise ValueError(f"retired trajectories cannot be counted again: {back}")

    def live(self, robot: np.ndarray) -> np.ndarray:
        """Mask of robot indices (per piece or window) that still count (not hidden)."""
        if not self.hidden:
            return np.ones(len(robot), dtype=bool)
        return ~self._dead[robot]

    @property
    def pieces(self) -> Pieces:
        """Every committed piece, hidden robots' included (robot index = position in ids), in commit order."""
        if self._pieces is None or self._joined < len(self._parts):
            new = Pieces.concat(self._parts[self._joined:])
            self._pieces = new if self._pieces is None else Pieces.concat([self._pieces, new])
            self._segments = np.concatenate([self._segments, new.geometries()])
            self._joined = len(self._parts)
        return self._pieces

    def _trees(self) -> list[tuple[shapely.STRtree, int, int]]:
        """The STRtrees over every committed piece's swept segment, each with the pieces it holds (from, to)."""
        n = len(self.pieces)
        if n - self._indexed > max(TAIL, n // 4):
            self._tree, self._indexed = shapely.STRtree(self._segments), n
        if self._tail_to != n:
            self._tail = shapely.STRtree(self._segments[self._indexed:]) if n > self._indexed else None
            self._tail_to = n
        return [(tree, a, b) for tree, a, b in ((self._tree, 0, self._indexed), (self._tail, self._indexed, n))
                if tree is not None]

    def conflicts(self, plan: RobotPlan, *, only: str | None = None) -> list[Conflict]:
        """Conflicts of plan with the committed robots (or with robot only), sorted by start time."""
        found = self._approach(plan, only)
        if found is None:
            return []
        mine, theirs, approach = found
        ids = [*self.ids, plan.id]  # the new robot has index -1, i.e. the last name
        return conflicts_from(mine, theirs, approach, ids, self.allowed)

    def clear(self, plan: RobotPlan, *, remember: bool = False) -> bool:
        """Whether plan has no conflict with the committed robots (not self.conflicts(plan), without making the
        conflicts: only whether any piece pair comes too close).

        remember: keep which committed trajectories this plan object comes too close to (a plan checked again
        and again, as each robot's fastest lone motion is): while one of them still counts, the plan is not clear
        without a check (a committed trajectory never changes, so neither does the conflict)."""
        known = self._hits.get(id(plan)) if remember else None
        if known is not None and not self._dead[known[1]].all():
            return False
        found = self._approach(plan, None)
        if found is None:
            return True
        approach = found[2]
        if not approach.hit.any():
            return True
        if remember:  # the plan held with its hits, so no other plan takes its id
            self._hits[id(plan)] = (plan, np.unique(found[1].robot[approach.j[approach.hit]]))
        return False

    def _approach(self, plan: RobotPlan, only: str | None) -> tuple[Pieces, Pieces, Approach] | None:
        """plan's pieces, the committed ones, and the closest approach of each counted pair that comes within the
        allowed distance in space and shares time (None: nothing committed)."""
        theirs = self.pieces
        if not len(theirs):
            return None
        mine = piece_arrays(plan.path, plan.times, -1)
        found_i, found_j = [], []
        counted = self.live(theirs.robot)
        for tree, a, b in self._trees():
            i, j = candidate_pairs(mine, _slice(theirs, a, b), self.allowed, tree=tree, counted=counted[a:b])
            found_i.append(i)
            found_j.append(j + a)
        i, j = np.concatenate(found_i), np.concatenate(found_j)
        keep = self.live(theirs.robot[j])
        if only is not None:
            keep &= np.asarray([self.ids[r] == only for r in theirs.robot[j].tolist()], dtype=bool)
        i, j = i[keep], j[keep]
        return mine, theirs, closest_approach(mine, theirs, i, j, self.allowed)


class SharedTraffic:
    """One Traffic that several checks and searches take turns on: each plan committed once (by identity), each
    turn counting only the plans it names (Traffic.count_only), so what is cached against the traffic (the
    safe-interval planners' departure windows) carries over from one turn to the next."""

    def __init__(self, allowed: float):
        self.traffic = Traffic(allowed)
        self._slots: dict[int, int] = {}  # id(plan) -> its index in traffic
        self._plans: list[RobotPlan] = []  # held, so no other plan gets a committed one's id

    def slot(self, plan: RobotPlan) -> int:
        """plan's index in the traffic (committed on first use)."""
        k = self._slots.get(id(plan))
        if k is None:
            k = self._slots[id(plan)] = self.traffic.add(plan)
            self._plans.append(plan)
        return k

    def counting(self, plans: Iterable[RobotPlan]) -> Traffic:
        """The traffic counting exactly these plans (committed where they are not yet)."""
        self.traffic.count_only([self.slot(plan) for plan in plans])
        return self.traffic

    def retire(self, plans: Iterable[RobotPlan]) -> None:
        """Plans no turn will name again (Traffic.retire; those never committed are left out)."""
        self.traffic.retire(self._slots[id(p)] for p in plans if id(p) in self._slots)


def _slice(pieces: Pieces, a: int, b: int) -> Pieces:
    """Pieces a to b (views)."""
    return Pieces(pieces.robot[a:b], pieces.t0[a:b], pieces.t1[a:b], pieces.p0[a:b], pieces.p1[a:b],
                  pieces.v[a:b], pieces.state[a:b])
