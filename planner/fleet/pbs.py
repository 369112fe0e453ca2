"""Priority-based search (PBS, Ma, Harabor, Stuckey, Li and Koenig, AAAI 2019) for the robots the prioritised
pass cannot fit: a depth-first search over partial priority orders of a group of robots.

A robot parked at its goal in a 1.6 m aisle closes it for good, so a dense fleet is an ordering puzzle: who
leaves its start first, who parks last. When no order of the prioritised pass (planner.fleet.scheduler)
separates the fleet, ``repair`` fits every robot it can in the given order (keeping the starts of the robots
not fitted yet, as the pass's second pass does) and sets the others aside; then,
for each robot set aside, a PBS runs over a *group*: that robot and the fitted robots its fastest lone motion
runs into (more when it cannot be fitted even around the rest), every other robot (the background) kept as it
is and above the whole group.

A search node holds a set of priority pairs among the group (a directed acyclic graph, networkx: an edge a -> b
means b keeps clear of a) and a motion per group robot consistent with it: each keeps clear of the background
and of every group robot above it (its ancestors), and of no other. The root has no pairs: each robot's motion
from the pass, the one set aside fitted around the background alone. Expanding a node picks its earliest
conflict between two group robots a and b (neither above the other); its two children are a before b and b
before a; a child plans the robot that now yields again (FleetScheduler.fit: the pass's safe-interval search,
robots parked at their goals for good) and then, in topological order, every robot below it whose motion now
conflicts with one above it. A child whose re-planning fails, or whose pair would close a cycle, is pruned. The
search is depth first and the first node without conflicts separates the group. The paper makes both children
and searches the smaller sum of travel times first; here (CHILD_ORDERS) a search first makes only the child
in which the robot earlier in the group's order yields, the other only when it comes back to the node, and,
that search failing, one in which the later robot yields, then the paper's. The searches that separate a
group dive (about two nodes per conflict resolved), so making one child where the paper makes two halves the
re-plannings; on the generated 100-robot warehouses the sums of travel times come out about 10 % longer. A
node's children depend on the node alone, so a search that made its whole tree without a conflict-free node
is not repeated in the other child orders (nor with the same root again): they would make the same tree.
A group whose tree is pruned empty grows by the background robots that blocked its
re-plannings (GROW at a time, up to MAX_GROUP), or is searched once more with the robot set aside starting on a
motion that keeps clear of the group's starts. With the paper's root (every robot on its lone path, no
background) the same search on a 100-robot warehouse starts from some 400 conflicts and does not finish within
thousands of nodes; the pass leaves a handful of robots, each with a small group.

The search is incomplete (each robot set aside is searched in its group around a fixed rest), so ``separate``
runs the whole repair again where it fails, ``schedule.search_restarts`` times at most, each time on the order
with the two robots the failure names moved to the front, after those of the failures before (restarted_front):
the robots that could not be fitted late are fitted early. On the generated 100-robot warehouses planned at
D_s = the tracking margin, 9 of 20 seeds failed without restarts and none with them (1 to 3 restarts).

The search is bounded by the nodes it generates, never by the clock (the same input gives the same plan):
``schedule.max_search_nodes`` over all groups, NODES_PER_ROBOT times its size for one search of a group, and
NODES_PER_ASIDE for all the searches for one robot set aside, so a fleet that cannot be separated fails on
the first robot no search of its growing group orders, not after the whole budget on ever larger groups.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import networkx as nx
import numpy as np
import shapely

from planner.fleet.conflicts import Pieces, closest_approach, conflicts_from, piece_arrays
from planner.fleet.scheduler import FleetScheduler, Motion, Planners, Resolved, Stuck, UnresolvableConflictError
from planner.fleet.traffic import SharedTraffic, Traffic
from planner.plan import Conflict, RobotPlan

log = logging.getLogger(__name__)

#: Largest group one search re-plans (the robot set aside and the robots that block it).
MAX_GROUP = 24
#: Background robots added to a group whose search failed (those that blocked its pruned children most often).
GROW = 3
#: The searches of one group, in turn while they fail (PrioritySearch.run's later_yields): the earlier robot
#: yielding first, the later one, then both children made at once (the paper's).
CHILD_ORDERS = (False, True, None)
#: Nodes one search of a group may generate, per robot of the group. The searches that separate a group dive
#: (hardly any backtracking): on the generated 100-robot warehouses (seeds 0-2, 30 separated groups of 3 to
#: 16), making both children, none took more than 4.7 per robot (making one, about half); a search past this
#: many backtracks in a group it will not order, so the next search or a larger group (or failing) comes first.
NODES_PER_ROBOT = 8
#: Nodes all the searches for one robot set aside may generate (its group growing); then the fleet fails. There
#: (both children made) the robots separated took at most 75, failed searches of their group included; the one
#: that failed (seed 0, r49) took the rest of the 500-node budget, minutes of searching, growing to 18 robots.
NODES_PER_ASIDE = 150


class SearchExhausted(Exception):
    """A priority search found no conflict-free node within its node budget (or its tree ran out)."""

    def __init__(self, nodes: int, conflict: Conflict | None, why: str, *, pruned: bool = False):
        super().__init__(why)
        self.nodes, self.conflict, self.why = nodes, conflict, why
        self.pruned = pruned
        """Whether the search made every node of its tree (none conflict-free): a node's children depend on
        the node alone, so a search of the same group and root in another child order makes the same tree."""


@dataclass(frozen=True)
class PriorityNode:
    """One node of the search: its priority pairs, each group robot's motion (an id into PrioritySearch's
    motions) and the conflicts left (each robot pair's earliest one) with the group's sum of travel times [s]."""

    above: nx.DiGraph
    """Priority pairs: an edge a -> b means b keeps clear of a (never changed once the node is made)."""
    motion: dict[str, int]
    conflicts: dict[frozenset[str], Conflict]
    cost: float
    depth: int


class PrioritySearch:
    """One priority-based search over a group of robots, around a fixed background: every motion planned so far
    (by motion id) with its plan, its linear pieces and swept segments (for the conflict checks).

    shared: the traffic (and its planners) the search commits to and searches on, taking turns with the other
    searches of a repair (their window caches carry over); a traffic of its own when not given."""

    def __init__(self, scheduler: FleetScheduler, base: dict[str, Motion], fastest: dict[str, Motion],
                 group: Sequence[str], start: dict[str, Motion], background: Sequence[RobotPlan], *,
                 shared: tuple[SharedTraffic, Planners] | None = None):
        self.scheduler = scheduler
        self.base = base
        self.fastest = fastest
        self.rank = {rid: k for k, rid in enumerate(group)}
        self.start = start
        self.background = list(background)
        self.allowed = scheduler.allowed
        self.motions: list[Motion] = []
        self.plans: list[RobotPlan] = []
        self._pieces: list[Pieces] = []
        self._segments: list[np.ndarray] = []
        self._boxes: list[tuple[float, float, float, float]] = []
        self.shared, self.planners = shared if shared is not None else (SharedTraffic(self.allowed), {})
        self.nodes = 0
        self.last: Conflict | None = None
        self.blockers: dict[str, int] = {}
        """Background robots that blocked a pruned child's re-planning, with how often (to grow the group)."""

    # -- the search ---------------------------------------------------------------------------------------------

    def run(self, max_nodes: int, *, later_yields: bool | None = None) -> PriorityNode:
        """The first conflict-free node, depth first; raises SearchExhausted after max_nodes nodes (the root
        counts) or when every branch is pruned.

        later_yields None: a node's two children are made at once and the cheaper one searched first (the
        paper's PBS). True or False: only the child in which the robot later (True) or earlier (False) in the
        group's order yields is made, the other only when the search comes back to it (a search that dives
        then re-plans half as often)."""
        stack: list[PriorityNode | tuple[PriorityNode, str, str]] = [self._root()]
        while stack and self.nodes < max_nodes:
            node = stack.pop()
            if isinstance(node, tuple):  # a child not made yet: (parent, high, low)
                node = self._child(*node)
                if node is None:
                    continue
            if not node.conflicts:
                return node
            self.last = self._pick(node)
            pairs = [(self.last.robot_a, self.last.robot_b), (self.last.robot_b, self.last.robot_a)]
            if later_yields is not None:
                pairs.sort(key=lambda pair: self.rank[pair[0]], reverse=not later_yields)
                stack.append((node, *pairs[1]))
                first = self._child(node, *pairs[0])
                if first is not None:
                    stack.append(first)
                continue
            children = []
            for high, low in pairs:
                child = self._child(node, high, low) if self.nodes < max_nodes else None
                if child is not None:
                    children.append(child)
            children.sort(key=lambda c: (c.cost, len(c.conflicts)), reverse=True)  # the cheaper one popped first
            stack.extend(children)
        made = [node for node in stack if isinstance(node, PriorityNode)]
        for node in reversed(made):  # the budget ran out with a conflict-free node just made
            if not node.conflicts:
                return node
        last = self.last
        why = (f"{last.kind} conflict at ({last.place[0]:.2f}, {last.place[1]:.2f}) from t = {last.t_start:.2f} s"
               if last is not None else "no conflict-free priority order")
        # one child at a time, a search that comes back to a node always makes its other child: an empty stack
        # is the whole tree; both at once, a child left unmade for the budget leaves the stack empty too
        raise SearchExhausted(self.nodes, last, why + ("" if stack else ", every branch pruned"),
                              pruned=not stack and later_yields is not None)

    def motions_of(self, node: PriorityNode) -> dict[str, Motion]:
        return {rid: self.motions[mid] for rid, mid in node.motion.items()}

    def order_of(self, node: PriorityNode) -> list[str]:
        """The group in an order consistent with the node's pairs, ties by the group's order."""
        return list(nx.lexicographical_topological_sort(node.above, key=lambda r: self.rank[r]))

    # -- nodes --------------------------------------------------------------------------------------------------

    def _root(self) -> PriorityNode:
        self.nodes += 1
        above = nx.DiGraph()
        above.add_nodes_from(self.rank)
        motion = {rid: self._commit(rid, self.start[rid]) for rid in self.rank}
        conflicts: dict[frozenset[str], Conflict] = {}
        for rid in self.rank:
            self._update_conflicts(conflicts, rid, motion)
        return PriorityNode(above=above, motion=motion, conflicts=conflicts, cost=self._cost(motion), depth=0)

    def _child(self, node: PriorityNode, high: str, low: str) -> PriorityNode | None:
        """node with high before low, low (and every robot below it that now conflicts with one above it)
        planned again; None when the pair closes a cycle or a robot cannot be fitted."""
        if nx.has_path(node.above, low, high):
            return None
        self.nodes += 1
        above = node.above.copy()
        above.add_edge(high, low)
        below = nx.descendants(above, low) | {low}
        motion = dict(node.motion)
        conflicts = dict(node.conflicts)
        for rid in nx.lexicographical_topological_sort(above.subgraph(below), key=lambda r: self.rank[r]):
            ancestors = sorted(nx.ancestors(above, rid), key=lambda r: self.rank[r])
            if rid != low and not any(frozenset((rid, a)) in conflicts for a in ancestors):
                continue
            try:
                fitted = self.scheduler.fit(rid, self.base[rid], self._traffic(motion[a] for a in ancestors),
                                            self.planners, fastest=self.fastest.get(rid))
            except Stuck as stuck:
                log.debug("priority search: %s before %s: %s cannot be fitted (%s)", high, low, rid, stuck.why)
                if stuck.other not in self.rank:
                    self.blockers[stuck.other] = self.blockers.get(stuck.other, 0) + 1
                return None
            motion[rid] = self._commit(rid, fitted)
            self._update_conflicts(conflicts, rid, motion)
        return PriorityNode(above=above, motion=motion, conflicts=conflicts, cost=self._cost(motion),
                            depth=node.depth + 1)

    def _pick(self, node: PriorityNode) -> Conflict:
        """The conflict to branch on: the earliest, ties by the robots' ranks in the group."""
        def key(c: Conflict) -> tuple[float, int, int]:
            ranks = sorted((self.rank[c.robot_a], self.rank[c.robot_b]))
            return (c.t_start, ranks[0], ranks[1])
        return min(node.conflicts.values(), key=key)

    # -- motions and their checks ---------------------------------------------------------------------------------

    def _commit(self, rid: str, motion: Motion) -> int:
        """A new motion id for rid's motion, its plan, pieces, swept segments and box kept for the checks."""
        plan = self.scheduler.robot_plan(rid, motion)
        pieces = piece_arrays(plan.path, plan.times, -1)
        self.motions.append(motion)
        self.plans.append(plan)
        self._pieces.append(pieces)
        self._segments.append(pieces.geometries())
        lo, hi = np.minimum(pieces.p0, pieces.p1).min(axis=0), np.maximum(pieces.p0, pieces.p1).max(axis=0)
        self._boxes.append((float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))
        return len(self.motions) - 1

    def _traffic(self, mids: Iterable[int]) -> Traffic:
        """The shared traffic counting the background and exactly these motions (motion ids): every plan is
        committed to it once and the others hidden (Traffic.count_only), so the window caches stay valid."""
        return self.shared.counting([*self.background, *(self.plans[mid] for mid in mids)])

    def _update_conflicts(self, conflicts: dict[frozenset[str], Conflict], rid: str, motion: dict[str, int]) -> None:
        """conflicts with rid's entries replaced by those of its motion (motion[rid]) with the other robots'."""
        for pair in [p for p in conflicts if rid in p]:
            del conflicts[pair]
        for c in self._conflicts_of(rid, motion):
            pair = frozenset((c.robot_a, c.robot_b))
            if pair not in conflicts or c.t_start < conflicts[pair].t_start:
                conflicts[pair] = c

    def _conflicts_of(self, rid: str, motion: dict[str, int]) -> list[Conflict]:
        """The exact conflicts (planner.fleet.conflicts) of rid's motion with the other group robots' whose
        swept box comes within the allowed distance of its own."""
        mine_id = motion[rid]
        x0, y0, x1, y1 = self._boxes[mine_id]
        pad = self.allowed
        others = [(r, mid) for r, mid in motion.items() if r != rid and self._boxes[mid][0] <= x1 + pad
                  and x0 <= self._boxes[mid][2] + pad and self._boxes[mid][1] <= y1 + pad
                  and y0 <= self._boxes[mid][3] + pad]
        if not others:
            return []
        mine = self._pieces[mine_id]
        theirs = Pieces.concat([replace(self._pieces[mid], robot=np.full(len(self._pieces[mid]), k))
                                for k, (_, mid) in enumerate(others)])
        j, i = shapely.STRtree(self._segments[mine_id]).query(
            np.concatenate([self._segments[mid] for _, mid in others]), predicate="dwithin", distance=self.allowed)
        overlap = np.maximum(mine.t0[i], theirs.t0[j]) < np.minimum(mine.t1[i], theirs.t1[j])
        i, j = i[overlap], j[overlap]
        ids = [r for r, _ in others] + [rid]  # mine has robot index -1: the last name
        return conflicts_from(mine, theirs, closest_approach(mine, theirs, i, j, self.allowed), ids, self.allowed)

    def _cost(self, motion: dict[str, int]) -> float:
        return float(sum(self.plans[mid].times[-1] for mid in motion.values()))


def separate(scheduler: FleetScheduler, base: dict[str, Motion], order: Sequence[str],
             fastest: dict[str, Motion] | None = None) -> Resolved:
    """The prioritised pass (FleetScheduler.resolve, both passes); where it fails and schedule.max_search_nodes
    > 0, the priority-based repair (repair), started again where it fails (restarted_front) up to
    schedule.search_restarts times. Raises UnresolvableConflictError (the last failure's robots; its
    search_nodes over every attempt)."""
    settings = scheduler.settings
    try:
        return scheduler.resolve(base, order, fastest)
    except UnresolvableConflictError as exc:
        if settings.max_search_nodes == 0 or exc.orders_tried == 0:
            raise  # off, or the fleet fails up front (ends closer than allowed)
        log.info("the prioritised pass failed (%s); priority-based search", exc)
        orders_tried = exc.orders_tried
    nodes = 0
    front: list[str] = []
    attempt = list(order)
    for restart in range(settings.search_restarts + 1):
        try:
            # on a traffic of its own: the orders' traffic holds hundreds of plans retired, which every check and
            # search of the repair would still sift through (its STRtree, its pieces)
            resolved = repair(scheduler, base, attempt, fastest or {}, max_nodes=settings.max_search_nodes,
                              orders_tried=orders_tried)
            return replace(resolved, search_nodes=nodes + resolved.search_nodes, search_restarts=restart)
        except UnresolvableConflictError as exc:
            nodes += exc.search_nodes
            failed = exc
            front = restarted_front(front, exc.robots)
            if front is None or restart == settings.search_restarts:
                break
            attempt = [*front, *(r for r in order if r not in front)]
            log.info("priority search failed (%s); restart %d, the robots it failed on first", exc, restart + 1)
    if restart == 0:
        raise failed
    raise UnresolvableConflictError(failed.robots, f"{failed.problem}, then {restart} restart"
                                                   f"{'s' if restart > 1 else ''} of the search with the robots it "
                                                   f"failed on first ({nodes} nodes in all)",
                                    failed.conflict, orders_tried=orders_tried, search_nodes=nodes)


def restarted_front(front: Sequence[str], failed: Sequence[str]) -> list[str] | None:
    """The robots a restart puts first, in this order (the rest follow in the order given): front, the robots of
    the failures before, then those of the failure just made (failed) not among them; None when it named none
    new (the next attempt would repeat the last).

    >>> restarted_front([], ("c", "a")), restarted_front(["c", "a"], ("d", "c")), restarted_front(["c", "a"], "ac")
    (['c', 'a'], ['c', 'a', 'd'], None)
    """
    new = [r for r in dict.fromkeys(failed) if r not in front]
    return [*front, *new] if new else None


def repair(scheduler: FleetScheduler, base: dict[str, Motion], order: Sequence[str], fastest: dict[str, Motion],
           *, max_nodes: int, orders_tried: int = 0) -> Resolved:
    """Conflict-free motions for every robot: the prioritised pass in order, each robot it cannot fit then
    separated by a priority search over its group (see the module docstring), max_nodes nodes over all groups.

    orders_tried: the prioritised pass's orders before this (reported in Resolved). Raises
    UnresolvableConflictError naming the robot set aside and the robot of the last conflict."""
    motions: dict[str, Motion] = {}
    plans: dict[str, RobotPlan] = {}
    # one traffic for every check and search below, each counting its own plans: the windows the searches solve
    # against a plan carry over to every later search that counts it
    shared: tuple[SharedTraffic, Planners] = (SharedTraffic(scheduler.allowed), {})
    aside: list[str] = []
    tasks = scheduler.tasks
    starts = {rid: scheduler.start_plan(rid) for rid in order}
    waiting = list(order)
    for rid in order:  # the pass keeping the starts (FleetScheduler._run), a robot that does not fit set aside
        waiting.remove(rid)
        kept = [starts[r] for r in waiting if math.dist(tasks[r].start, tasks[rid].goal) >= scheduler.allowed]
        traffic = shared[0].counting([*plans.values(), *kept])
        try:
            motions[rid] = scheduler.fit(rid, base[rid], traffic, shared[1], fastest=fastest.get(rid))
        except Stuck:
            aside.append(rid)
            continue
        plans[rid] = scheduler.robot_plan(rid, motions[rid])
    log.info("priority search: the pass fits %d robots, sets %s aside", len(motions), aside)
    rank = {rid: k for k, rid in enumerate(order)}
    planned = [rid for rid in order if rid in motions]  # the order in which the motions were last planned
    nodes = 0
    for rid in aside:
        group, start = _group(scheduler, base, fastest, rid, motions, plans, rank, shared)
        kept = False
        spent = 0  # nodes of the searches for rid
        while True:
            background = [plans[r] for r in planned if r not in group]
            node: PriorityNode | None = None
            blockers: dict[str, int] = {}
            for later in CHILD_ORDERS:
                search = PrioritySearch(scheduler, base, fastest, group, start, background, shared=shared)
                try:
                    node = search.run(min(max_nodes - nodes, NODES_PER_ROBOT * len(group), NODES_PER_ASIDE - spent),
                                      later_yields=later)
                except SearchExhausted as failed:
                    exc = failed
                chosen = set(node.motion.values()) if node is not None else set()
                shared[0].retire(p for mid, p in enumerate(search.plans) if mid not in chosen)  # never named again
                nodes += search.nodes
                spent += search.nodes
                for r, k in search.blockers.items():
                    blockers[r] = blockers.get(r, 0) + k
                if node is not None or nodes >= max_nodes or spent >= NODES_PER_ASIDE:
                    break
                if exc.pruned:  # the whole tree, none conflict-free: the other child orders make it again
                    break
            if node is not None:
                break
            grow = sorted(blockers, key=lambda r: (-blockers[r], rank[r]))
            grow = grow[:max(0, min(GROW, MAX_GROUP - len(group)))]
            left = nodes < max_nodes and spent < NODES_PER_ASIDE
            if not grow and not kept and left:
                # the group alone cannot order itself: once more, the robot set aside starting on a motion
                # that keeps clear of the group's starts (they can leave before it comes)
                kept = True
                around = _kept_starts_fit(scheduler, base, fastest, rid, group,
                                          [plans[r] for r in planned if r not in group], shared, starts)
                if around is not None and around != start[rid]:  # the same root would make the same tree
                    log.info("priority search: %s: group of %d failed, again keeping its starts", rid,
                             len(group))
                    start[rid] = around
                    continue
            if not grow or not left:
                c = exc.conflict
                other = next((r for r in (c.robot_a, c.robot_b) if r != rid), rid) if c else group[-1]
                raise UnresolvableConflictError(
                    (rid, other), f"{exc.why} (after {orders_tried} priority orders and {nodes} priority "
                                  f"search nodes, {spent} of them for {rid}, a group of {len(group)})",
                    c, orders_tried=orders_tried, search_nodes=nodes) from None
            log.info("priority search: %s: group of %d failed, adding %s", rid, len(group), grow)
            group = sorted([*group, *grow], key=lambda r: rank[r])
            start.update({r: motions[r] for r in grow})
            kept = False
        log.info("priority search: %s separated in a group of %d after %d nodes", rid, len(group), spent)
        motions.update(search.motions_of(node))
        shared[0].retire(plans[r] for r in group if r in plans)  # the group's motions before
        plans.update({r: search.plans[mid] for r, mid in node.motion.items()})
        planned = [r for r in planned if r not in group] + search.order_of(node)
    final = shared[0].counting(plans[rid] for rid in planned)
    return Resolved(motions={rid: motions[rid] for rid in planned}, order=planned, orders_tried=orders_tried,
                    traffic=final, planners=shared[1], search_nodes=nodes,
                    slots={rid: shared[0].slot(plans[rid]) for rid in planned})


def _kept_starts_fit(scheduler: FleetScheduler, base: dict[str, Motion], fastest: dict[str, Motion], rid: str,
                     group: Sequence[str], background: Sequence[RobotPlan], shared: tuple[SharedTraffic, Planners],
                     starts: dict[str, RobotPlan]) -> Motion | None:
    """rid's motion around the background and the starts (each robot standing at its start for good: starts) of
    the rest of its group, on the shared traffic (None when there is none)."""
    traffic = shared[0].counting([*background, *(starts[r] for r in group if r != rid)])
    try:
        return scheduler.fit(rid, base[rid], traffic, shared[1], fastest=fastest.get(rid))
    except Stuck:
        return None


def _group(scheduler: FleetScheduler, base: dict[str, Motion], fastest: dict[str, Motion], rid: str,
           motions: dict[str, Motion], plans: dict[str, RobotPlan], rank: dict[str, int],
           shared: tuple[SharedTraffic, Planners]) -> tuple[list[str], dict[str, Motion]]:
    """The group of a robot set aside, and its root motions: the robot and the fitted robots (plans) its fastest
    lone motion runs into, and, while it cannot be fitted around the rest, the robot that blocks it; each
    fitted robot on its motion (motions, plans), the robot itself fitted around the rest (its lone motion when
    it never fits). Checked and searched on the shared traffic."""
    lone = fastest.get(rid, base[rid])
    everyone = shared[0].counting(plans.values())
    group = {rid}
    for c in everyone.conflicts(scheduler.robot_plan(rid, lone)):
        if len(group) < MAX_GROUP:
            group.add(c.robot_b if c.robot_a == rid else c.robot_a)
    start: dict[str, Motion] = {}
    while True:
        rest = shared[0].counting(plan for r, plan in plans.items() if r not in group)
        try:
            start[rid] = scheduler.fit(rid, base[rid], rest, shared[1], fastest=fastest.get(rid))
            break
        except Stuck as stuck:
            if stuck.other in group or stuck.other not in plans or len(group) >= MAX_GROUP:
                start[rid] = lone
                break
            group.add(stuck.other)
    start.update({r: motions[r] for r in group if r != rid})
    return sorted(group, key=lambda r: rank[r]), start
