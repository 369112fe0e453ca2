"""Fleet planning: a path per robot, its schedule, and a conflict-free fleet by safe-interval path planning.

plan_fleet is the entry point. It plans every robot's path (planner.paths; in as many processes as there are
cores, planner.forked, with the search roadmap built beside them and its lower-clearance rungs in the background),
times it (schedule), finds the lone schedules' conflicts (conflicts), orders the fleet (order: the
``schedule.priority`` rule, default shortest lone travel time first, ties by world order, then adjusted so that a
robot whose start lies on another's path goes first and one whose goal lies on another's path goes last), fits the
robots one by one around the ones already committed (scheduler: the prioritised pass; safe-interval path planning
on the visibility roadmap in sipp, its compiled core sipp_kernel + window_kernel and roadmap; a wait repair in
repair; where no order of the pass separates the fleet, a priority-based search over the robots it cannot fit,
pbs) and improves the conflict-free fleet by an adaptive large neighbourhood search (improve, its groups from
neighbourhoods) for ``schedule.improve_iterations`` iterations, then ``schedule.polish_sweeps`` sweeps of
single-robot re-plans. Iteration counts and seeded draws, not the clock,
decide, so the same input gives the same plan.

Submodules never import this package, and among them imports point one way: schedule, windows, roadmap and
order use no other fleet module, nor does window_kernel (numba); sipp_kernel uses window_kernel; conflicts
uses windows; traffic uses conflicts; sipp builds on those and the two kernels; repair uses traffic;
scheduler uses sipp and repair; pbs uses scheduler; neighbourhoods (the local search's groups) uses scheduler
and traffic, and improve uses neighbourhoods.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from planner.fleet.conflicts import find_conflicts
from planner.fleet.improve import improve
from planner.fleet.order import precedence_order, priority_order
from planner.fleet.pbs import separate
from planner.fleet.schedule import ScheduleSettings, schedule_settings
from planner.fleet.scheduler import FleetScheduler, Motion, UnresolvableConflictError
from planner.forked import default_jobs, in_background, map_forked, processes
from planner.paths import make_planner
from planner.plan import FleetPlan, RobotPlan
from planner.world import World

__all__ = ["UnresolvableConflictError", "fleet_metrics", "plan_fleet"]


def plan_fleet(world: World, *, algorithm: str | None = None, resolve: bool = True,
               jobs: int | None = None) -> FleetPlan:
    """Plan every robot with make_planner(world, algorithm), schedule it, and (resolve=True) separate the fleet.

    With resolve=False the lone schedules are returned as they are, with FleetPlan.conflicts listing their
    conflicts. jobs: processes the robots' lone paths and lower bounds are planned in (default
    planner.forked.default_jobs()); the plan is the same for any jobs. Raises WorldError for a bad "schedule"
    section or PLANNER_JOBS, NoPathError, UnresolvableConflictError.
    """
    settings = schedule_settings(world)
    jobs = default_jobs() if jobs is None else jobs
    started = time.perf_counter()
    planner = make_planner(world, algorithm)
    # the roadmap's visibility graph, when the planner has one (VG; OCA builds it here): before the lone paths,
    # so the processes planning them share it for their fallbacks
    graph = getattr(planner, "graph", None) if settings.corrections else None
    scheduler = FleetScheduler(world, settings, cspace=planner.cspace, graph=graph)
    # where the lone paths are planned in several processes, the planner's own roadmap is built beside them and
    # the ladder's lower rungs in another process while this one goes on (they serve only the searches that
    # fail on the rungs above, late in the pass if at all)
    rungs = []
    if settings.corrections and resolve and processes(len(world.robots), jobs) > 1:
        rungs = list(range(len(scheduler.ladder())))
    tasks = [*rungs[:1], *world.robots]
    done = map_forked(lambda task: scheduler.build_roadmap(task) if isinstance(task, int) else
                      planner.plan(task.id, task.start, task.goal), tasks, jobs)
    results = {r.robot_id: r for r in done[len(rungs[:1]):]}
    planned = time.perf_counter()
    base = {rid: Motion.straight(r.path) for rid, r in results.items()}
    lone = {rid: scheduler.schedule(rid, m) for rid, m in base.items()}
    lone_plans = [scheduler.robot_plan(rid, base[rid], lone[rid]) for rid in scheduler.ids]
    with in_background(scheduler.build_roadmap, rungs[1:], jobs) as lower_rungs:
        scheduler.adopt_roadmaps(dict(zip(rungs[:1], done)),
                                 later=(lambda k: lower_rungs.get(k - 1)) if rungs else None)
        lower = scheduler.lower_bounds(base, {rid: s.duration for rid, s in lone.items()}, jobs=jobs)
        found = find_conflicts(lone_plans, world.robot.radius, settings.margin,
                               vertex_window=settings.window(world.robot))
        continuous = [c for c in found if c.kind != "vertex"]
        order = priority_order(world, {rid: s.duration for rid, s in lone.items()}, settings.priority)
        order = precedence_order(world, {rid: m.path for rid, m in base.items()}, order, scheduler.allowed)
        motions, orders_tried, iterations, improvements, kept_starts, search_nodes = base, 0, 0, 0, False, 0
        sweeps = polished = restarts = 0
        if resolve:
            resolved = separate(scheduler, base, order, lower.fastest)
            motions, orders_tried, order = resolved.motions, resolved.orders_tried, resolved.order
            kept_starts, search_nodes = resolved.kept_starts, resolved.search_nodes
            restarts = resolved.search_restarts
            if settings.improve_iterations > 0 or settings.polish_sweeps > 0:
                improved = improve(scheduler, base, resolved, lower)
                motions, order = improved.motions, improved.order
                iterations, improvements = improved.iterations, improved.improvements
                sweeps, polished = improved.sweeps, improved.polished
    finished = time.perf_counter()

    robots = []
    rank_of = {rid: k for k, rid in enumerate(order)}
    for rid in scheduler.ids:
        motion = motions[rid]
        sched = scheduler.schedule(rid, motion)
        result = results[rid]
        extras = {
            "travel_time_s": sched.duration, "lower_bound_s": lower.travel_time[rid],
            "planner_path_time_s": lone[rid].duration, "waiting_s": sched.waiting,
            "turning_s": sched.turning, "waits": list(sched.waits), "waypoints": [list(p) for p in motion.path],
            "corrected": bool(motion.correction), "correction": motion.correction, "priority": rank_of[rid],
            "planning_time_s": result.planning_time_s, "obstacles_considered": result.obstacles_considered,
            "graph_nodes": result.graph_nodes, "graph_edges": result.graph_edges, "fell_back": result.fell_back,
            "clearance_m": result.clearance_m, "safety_distance_m": result.safety_distance_m, "note": result.note,
        }
        robots.append(scheduler.robot_plan(rid, motion, sched, extras=extras))
    metrics = fleet_metrics(robots, lower.travel_time, settings, world)
    metrics["planner_path_sum_s"] = float(sum(s.duration for s in lone.values()))
    metrics.update({
        "conflicts_found": len(continuous),
        "vertex_conflicts_found": len(found) - len(continuous),
        "conflicts_resolved": len(continuous) if resolve else 0,
        "conflicts_remaining": 0 if resolve else len(continuous),
        "priority_rule": settings.priority,
        "priority_order": list(order),
        "priority_orders_tried": orders_tried,
        "starts_kept": kept_starts,
        "priority_search_nodes": search_nodes,
        "priority_search_restarts": restarts,
        "improve_iterations": iterations,
        "improvements": improvements,
        "polish_sweeps": sweeps,
        "polished": polished,
        "build_time_s": float(planner.build_time_s),
        "planning_time_s": planned - started,
        "scheduling_time_s": finished - planned,
        "total_time_s": finished - started,
    })
    return FleetPlan(world=world.name, algorithm=planner.name, robots=tuple(robots), metrics=metrics,
                     conflicts=None if resolve else tuple(found), schedule=settings)


def fleet_metrics(robots: Sequence[RobotPlan], lower: dict[str, float], settings: ScheduleSettings,
                  world: World) -> dict[str, Any]:
    """Sum of travel times, makespan, waiting and corrections, against the lower bound lower [s] per robot."""
    travel = [r.times[-1] for r in robots]
    lower_bounds = [lower[r.id] for r in robots]
    total, makespan = float(sum(travel)), float(max(travel))
    lb_total, lb_makespan = float(sum(lower_bounds)), float(max(lower_bounds))
    errors = (r.extras.get("linearisation_error_m", 0.0) for r in robots)
    return {
        "robots": len(robots),
        "sum_of_travel_times_s": total,
        "makespan_s": makespan,
        "total_waiting_s": float(sum(r.extras.get("waiting_s", 0.0) for r in robots)),
        "corrections": int(sum(1 for r in robots if r.extras.get("corrected"))),
        "lower_bound_sum_s": lb_total,
        "lower_bound_makespan_s": lb_makespan,
        "sum_ratio": total / lb_total if lb_total > 0 else 1.0,
        "makespan_ratio": makespan / lb_makespan if lb_makespan > 0 else 1.0,
        "sum_of_lengths_m": float(sum(r.length for r in robots)),
        "allowed_distance_m": settings.allowed_distance(world.robot.radius),
        "margin_m": settings.margin,
        "linearisation_error_m": float(max(errors, default=0.0)),
    }
