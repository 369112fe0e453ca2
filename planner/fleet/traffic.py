"""The traffic: committed robots' trajectories, indexed once, that one more robot is checked and searched against.

The fleet is planned one robot at a time; every motion committed so far is held here as linear pieces
(planner.fleet.conflicts.Pieces) with an STRtree over their swept segments. The exact conflict check of a
new robot (conflicts) and the safe-interval search's window caches (planner.fleet.sipp) read it. The local
search takes committed robots out again (hide) and puts them back (show) without re-indexing: their pieces
stay, so windows cached against them stay valid, but no check counts them.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import shapely

from planner.fleet.conflicts import Pieces, candidate_pairs, closest_approach, conflicts_from, piece_arrays
from planner.plan import Conflict, RobotPlan


class Traffic:
    """Committed robots' trajectories, indexed once, for checking one more robot against all of them."""

    def __init__(self, allowed: float):
        self.allowed = float(allowed)
        self.ids: list[str] = []
        self._parts: list[Pieces] = []
        self._pieces: Pieces | None = None
        self._tree: shapely.STRtree | None = None
        self.hidden: set[int] = set()
        """Indices (into ids) of committed trajectories taken out again (the local search re-plans them): their
        pieces stay indexed, so windows cached against them stay valid, but no check counts them."""
        self._dead = np.zeros(0, dtype=bool)
        self._envelopes: tuple[np.ndarray, np.ndarray] | None = None

    def add(self, plan: RobotPlan) -> int:
        """Commit one more trajectory; its index (into ids)."""
        self._parts.append(piece_arrays(plan.path, plan.times, len(self.ids)))
        self.ids.append(plan.id)
        self._dead = np.append(self._dead, False)
        self._pieces = None
        self._tree = None
        self._envelopes = None
        return len(self.ids) - 1

    def hide(self, indices: Iterable[int]) -> None:
        """Take committed trajectories (indices into ids) out of every check; show() puts them back."""
        self.hidden.update(int(k) for k in indices)
        self._dead[list(self.hidden)] = True

    def show(self, indices: Iterable[int]) -> None:
        self.hidden.difference_update(int(k) for k in indices)
        self._dead[:] = False
        self._dead[list(self.hidden)] = True

    def live(self, robot: np.ndarray) -> np.ndarray:
        """Mask of robot indices (per piece or window) that still count (not hidden)."""
        if not self.hidden:
            return np.ones(len(robot), dtype=bool)
        return ~self._dead[robot]

    @property
    def pieces(self) -> Pieces:
        """Every committed piece, hidden robots' included (robot index = position in ids)."""
        if self._pieces is None:
            self._pieces = Pieces.concat(self._parts)
            self._tree = shapely.STRtree(self._pieces.geometries()) if len(self._pieces) else None
        return self._pieces

    @property
    def envelopes(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners (n, 2) [m] of every committed piece's swept segment (built with the pieces)."""
        if self._envelopes is None or len(self._envelopes[0]) != len(self.pieces):
            pieces = self.pieces
            self._envelopes = (np.minimum(pieces.p0, pieces.p1), np.maximum(pieces.p0, pieces.p1))
        return self._envelopes

    @property
    def tree(self) -> shapely.STRtree | None:
        """STRtree over the committed pieces' swept segments (indices into pieces); None while empty."""
        _ = self.pieces  # builds the tree with the pieces
        return self._tree

    def conflicts(self, plan: RobotPlan, *, only: str | None = None) -> list[Conflict]:
        """Conflicts of plan with the committed robots (or with robot only), sorted by start time."""
        theirs = self.pieces
        if not len(theirs):
            return []
        mine = piece_arrays(plan.path, plan.times, -1)
        i, j = candidate_pairs(mine, theirs, self.allowed, tree=self._tree)
        keep = self.live(theirs.robot[j])
        if only is not None:
            keep &= np.asarray([self.ids[r] == only for r in theirs.robot[j].tolist()], dtype=bool)
        i, j = i[keep], j[keep]
        ids = [*self.ids, plan.id]  # the new robot has index -1, i.e. the last name
        return conflicts_from(mine, theirs, closest_approach(mine, theirs, i, j, self.allowed), ids, self.allowed)
