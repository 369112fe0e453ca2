"""Fleets at warehouse scale (issue 10): 50 agents of the MAPF benchmark warehouse and a 50-robot generated
warehouse, planned, checked by an independent sampler and then judged by physics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planner import plan_fleet
from planner.fleet.schedule import schedule_settings
from planner.maps.convert import ImportSettings, convert_map
from planner.scenarios import warehouse
from sim.simulation import simulate

MAPF = Path(__file__).resolve().parents[2] / "worlds" / "maps" / "mapf"


def mapf_world(agents: int):
    settings = ImportSettings(scen=str(MAPF / "warehouse-10-20-10-2-1-random-1.scen"), agents=agents,
                              name=f"mapf-warehouse-{agents}")
    return convert_map(MAPF / "warehouse-10-20-10-2-1.map", settings).world


def smallest_sampled_gap(plan, allowed: float, dt: float = 0.02) -> float:
    """Every pair at every dt [s] (each robot at its start before its first time, at its goal after its last):
    the smallest centre distance minus allowed [m]."""
    end = max(r.times[-1] for r in plan.robots) + 1.0
    t = np.arange(0.0, end + dt, dt)
    pos = np.stack([np.stack([np.interp(t, r.times, [p[0] for p in r.path]),
                              np.interp(t, r.times, [p[1] for p in r.path])], axis=1) for r in plan.robots])
    smallest = np.inf
    for i in range(len(pos) - 1):
        smallest = min(smallest, float(np.linalg.norm(pos[i + 1:] - pos[i][None], axis=2).min()))
    return smallest - allowed


def separated_and_passed_in_physics(world, plan) -> None:
    """The plan keeps every pair apart under the independent sampler, and its run in physics (no video) has 0
    contacts, every robot arrived and on time, and passes."""
    allowed = schedule_settings(world).allowed_distance(world.robot.radius)
    assert smallest_sampled_gap(plan, allowed) >= -1e-6
    result = simulate(world, plan)
    assert result.robot_obstacle_contacts == 0 and result.robot_robot_contacts == 0
    assert all(r.reached for r in result.robots)
    assert result.passed, result.failures[:3]


def scale_world(name: str):
    """mapf-50; generated-50: OCA at its default D_s (seed 1); generated-50-tracking-margin: OCA with D_s lowered
    to the robot's tracking margin, the least any plan handed to the simulator keeps (seed 0)."""
    if name == "mapf-50":
        return mapf_world(50)
    if name == "generated-50":
        return warehouse(50, seed=1, algorithm="oca")
    world = warehouse(50, seed=0, algorithm="oca")
    return world.with_planner(safety_distance=world.robot.tracking_margin)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["mapf-50", "generated-50", "generated-50-tracking-margin"])
def test_a_fleet_of_50_is_separated_and_physics_sees_no_contact(name):
    world = scale_world(name)
    plan = plan_fleet(world)
    assert plan.metrics["conflicts_remaining"] == 0
    if name == "mapf-50":  # issue 10's quality bound (the generated hall's lower bound is far looser: 1.4x)
        assert plan.metrics["sum_ratio"] <= 1.10
    separated_and_passed_in_physics(world, plan)


@pytest.mark.slow
def test_control_the_same_fleet_at_the_bare_radius_touches_racks_in_physics():
    """The negative control of the case above: VG plans the same 50 robots at the bare radius (the paper's
    setting), separated from each other as strictly, and physics sees them touch the racks."""
    world = warehouse(50, seed=0, algorithm="vg")
    plan = plan_fleet(world)
    allowed = schedule_settings(world).allowed_distance(world.robot.radius)
    assert plan.metrics["conflicts_remaining"] == 0 and smallest_sampled_gap(plan, allowed) >= -1e-6
    result = simulate(world, plan)
    assert result.robot_obstacle_contacts >= 1 and not result.passed
    assert result.robot_robot_contacts == 0


@pytest.mark.slow
def test_a_90_robot_fleet_separated_after_a_restart_passes_in_physics():
    """The generated 90-robot hall at D_s = tracking margin, seed 0: its first priority search fails and a restart
    separates it (planner.fleet.pbs.separate). In physics: 0 contacts, every robot arrived and on time, and the run
    passes. This run failed before two fixes it showed up: a robot the execution layer held 4 cm short of its
    goal was taken as parked and left unread, and broke the adaptive observation's bound when let go (Monitor.
    finished); and final approaches crawled or overran (sim.pure_pursuit's regulation and braking)."""
    world = warehouse(90, seed=0, algorithm="oca")
    world = world.with_planner(safety_distance=world.robot.tracking_margin)
    plan = plan_fleet(world)
    assert plan.metrics["priority_search_restarts"] == 1 and plan.metrics["conflicts_remaining"] == 0
    separated_and_passed_in_physics(world, plan)
