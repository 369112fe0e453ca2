"""Benchmark: real-time factor without video for warehouse fleets of 8, 20 and 50 robots, and the render cost per frame.

    python benchmarks/bench_sim.py [--sizes 8 20 50] [--seed 1] [--algorithm oca] [--frames 40] [--size WxH]
                                   [--render-robots 50] [--mapf 100]

The fleets are planner.scenarios.warehouse fleets (racks in rows, random starts and goals), planned with
planner.fleet.plan_fleet (not timed here), then simulated headless; --mapf N adds the vendored MAPF warehouse with
the first N agents of its scenario (bench_fleet.mapf_world, OCA). reached counts the robots at their goals. The
real-time factor is simulated seconds per wall-clock second of the simulation alone; CPU seconds are shown too,
since on a shared machine the wall clock also counts other processes. step_s is the wall time inside PyBullet's
stepSimulation and wall_vs_step the run's wall time over it (1.0: the loop costs nothing beyond the physics); reads
is the share of robot-steps whose pose was read (1.0: every robot on every physics step; less under the adaptive
observation, sim.monitor). The render cost is the wall time of one video frame at the given size with the
--render-robots fleet in view, for each view (top: OpenCV drawing; 3d: TinyRenderer camera), once for drawing alone
and once with the mp4 encoding.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet as p
from bench_fleet import generated_world, mapf_world
from text_tables import format_table

from planner.fleet import plan_fleet
from planner.scenarios import warehouse
from planner.world import PlannerSettings, World
from sim.config import VIEWS, PhysicsConfig, RenderConfig, SimConfig, sim_config
from sim.recorder import Recorder
from sim.render import VideoRenderer
from sim.robot import Robot
from sim.run import parse_size
from sim.scene import build_scene
from sim.simulation import simulate, start_pose


def fleet_row(n: int, *, seed: int, algorithm: str, safety_distance: float | None = None) -> dict:
    """Plan and simulate one generated warehouse fleet without video (safety_distance: OCA's D_s [m], None: the
    default)."""
    return world_row(generated_world(n, seed=seed, algorithm=algorithm, safety_distance=safety_distance))


def world_row(world: World) -> dict:
    """Plan (with the world's planner) and simulate one world's fleet without video; the row's figures."""
    started = time.perf_counter()
    plan = plan_fleet(world)
    planned = time.perf_counter() - started
    cpu = time.process_time()
    result = simulate(world, plan)
    cpu = time.process_time() - cpu
    verdict = "pass" if result.passed else "FAIL: " + "; ".join(result.failures[:2])
    hz = sim_config(world).physics.physics_hz
    return {"world": world.name, "robots": len(world.robots), "plan_s": planned, "sim_s": result.sim_time_s,
            "wall_s": result.wall_time_s, "cpu_s": cpu, "rtf": result.real_time_factor,
            "step_s": result.physics_time_s,
            "wall_vs_step": result.wall_time_s / result.physics_time_s if result.physics_time_s > 0 else float("inf"),
            "cpu_rtf": result.sim_time_s / cpu if cpu > 0 else float("inf"),
            "reads": result.pose_reads / (len(result.robots) * round(result.sim_time_s * hz)),
            "max_dev_s": max((r.max_arrival_deviation_s or 0.0) for r in result.robots),
            "reached": sum(1 for r in result.robots if r.reached),
            "contacts": result.robot_obstacle_contacts + result.robot_robot_contacts, "verdict": verdict}


def render_cost(n: int, *, seed: int, algorithm: str, frames: int, config: RenderConfig) -> dict:
    """Milliseconds per video frame with an n-robot fleet in the scene, in config.view: drawing alone (picture,
    overlay) and drawing + mp4 encoding (what a run pays per frame)."""
    world = warehouse(n, seed=seed, algorithm=algorithm)
    plan = plan_fleet(world)
    client = p.connect(p.DIRECT)
    try:
        build_scene(world, PhysicsConfig(), client=client)
        for i, rplan in enumerate(plan.robots):
            Robot.spawn(rplan.id, world.robot, start_pose(rplan), client=client, index=i)
        poses = np.array([start_pose(r) for r in plan.robots])
        recorder = Recorder(world, plan.robots, tolerance_s=1.0)
        seen = recorder.observe(0.0, poses, np.zeros(n), modes=["wait"] * n, holding=[False] * n,
                                faults=[""] * n, progress=[0.0] * n, planned=[0.0] * n,
                                counts={"robot_obstacle": 0, "robot_robot": 0}, events=[])
        with tempfile.TemporaryDirectory() as tmp:
            with VideoRenderer(Path(tmp) / "bench.mp4", world, plan.robots, config, client=client) as video:
                video.frame(0.0, poses, seen)  # warm-up
                started = time.perf_counter()
                for k in range(frames):
                    video.draw(k / config.fps, poses, seen)
                drawn = time.perf_counter() - started
                started = time.perf_counter()
                for k in range(frames):
                    video.frame(k / config.fps, poses, seen)
                elapsed = time.perf_counter() - started
    finally:
        p.disconnect(client)
    per_frame = elapsed / frames
    return {"view": config.view, "robots": n, "size": f"{config.width}x{config.height}",
            "draw_ms": 1000 * drawn / frames, "draw_encode_ms": 1000 * per_frame, "fps": config.fps,
            "wall_per_sim_s": per_frame * config.fps}


def main(argv: Sequence[str] | None = None) -> int:
    defaults = SimConfig().render
    ap = argparse.ArgumentParser(prog="python benchmarks/bench_sim.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 20, 50], help="fleet sizes (default 8 20 50)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the generated fleets (default 1)")
    ap.add_argument("--algorithm", default="oca", help="planner variant (default oca)")
    ap.add_argument("--frames", type=int, default=40, help="frames timed for the render cost (default 40)")
    ap.add_argument("--size", default=f"{defaults.width}x{defaults.height}",
                    help="frame size WxH (default the video's)")
    ap.add_argument("--render-robots", type=int, default=50, help="fleet size of the render cost (default 50)")
    ap.add_argument("--mapf", type=int, nargs="*", default=[],
                    help="also the first N agents of the vendored MAPF warehouse scenario (OCA), for each N given")
    ap.add_argument("--safety-distance", type=float, default=None, metavar="M",
                    help="OCA's D_s [m] in the generated warehouses (planner.safety_distance; default: "
                         f"{PlannerSettings().safety_distance})")
    args = ap.parse_args(argv)
    try:
        width, height = parse_size(args.size)
        renders = [RenderConfig(view=view, width=width, height=height) for view in VIEWS]
        if args.safety_distance is not None:
            PlannerSettings(safety_distance=args.safety_distance)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = []
    for n in args.sizes:
        rows.append(fleet_row(n, seed=args.seed, algorithm=args.algorithm, safety_distance=args.safety_distance))
        print(f"simulated {n} robots", file=sys.stderr, flush=True)
    for n in args.mapf:
        rows.append(world_row(mapf_world(n)))
        print(f"simulated {n} MAPF agents", file=sys.stderr, flush=True)
    print(format_table(rows, "Real-time factor without video (rtf: simulated s per wall s; cpu_rtf: per CPU s)"))
    costs = [render_cost(args.render_robots, seed=args.seed, algorithm=args.algorithm, frames=args.frames,
                         config=render) for render in renders]
    print(format_table(costs, "Render cost per video frame (draw: picture + overlay; draw_encode: + mp4 encoding; "
                              "wall_per_sim_s at fps)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
