"""CLI: plan a world's fleet, simulate it in PyBullet, check it, and write metrics.json, run.png and a video.

    python -m sim.run WORLD [--algorithm vg|ca|oca] [--out DIR] [--no-video] [--video FILE] [--view top|3d]
                            [--fps N] [--size WxH] [--seed N] [--time-limit S] [--no-figure] [--trace FILE.csv]
                            [--execution adg|open] [--fault ROBOT:KIND:START_S:DURATION_S[:VALUE] ...]
                            [--random-faults N]

Exit codes: 0 the run passed every check, 1 a check failed (the summary says which) or no plan keeps the
required clearance, 2 bad input (unreadable or invalid world, bad option, bad fault).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Sequence
from pathlib import Path

from planner import load_world, plan_fleet
from planner.atomic import write_json_atomically
from planner.errors import PlanningError, TestbedError
from planner.plan import FleetPlan
from planner.world import ALGORITHMS
from sim.config import EXECUTION_MODES, VIEWS, ExecutionConfig, PhysicsConfig, RenderConfig, sim_config
from sim.faults import RANDOM_STALL_S, Fault, check_robots, parse_fault, random_stalls

#: Where generated output goes unless --out / --video say otherwise.
VIDEO_DIR = Path("videos")
#: Most robot rows the summary prints (the rest are counted), so it fits on one screen.
SUMMARY_ROWS = 20


class UsageError(TestbedError):
    """A command-line value is unusable."""


def plan_world(world, algorithm: str, *, jobs: int | None = None) -> FleetPlan:
    """The conflict-free timed fleet plan (planner.plan_fleet, its lone paths in jobs processes, default
    PLANNER_JOBS or every core); the simulator never plans by itself."""
    return plan_fleet(world, algorithm=algorithm, jobs=jobs)


def output_stem(world_name: str, algorithm: str, seed: int, execution: str = "adg",
                faults: Sequence[Fault] = ()) -> str:
    """Output name from world, algorithm, seed, execution and faults; the defaults (OCA, seed 0, adg, no
    faults) give just the world's name. Faults add a stable hash of their specifications.

    >>> output_stem("warehouse", "oca", 0), output_stem("warehouse", "vg", 3)
    ('warehouse', 'warehouse-vg-seed3')
    >>> output_stem("warehouse", "oca", 0, "open", [Fault("dock1", "stall", 4.0, 5.0)])
    'warehouse-oca-seed0-open-faults-cc2df4c2'
    """
    if (algorithm, seed, execution, tuple(faults)) == ("oca", 0, "adg", ()):
        return world_name
    stem = f"{world_name}-{algorithm}-seed{seed}" + ("" if execution == "adg" else f"-{execution}")
    if faults:
        stem += "-faults-" + hashlib.sha1(";".join(f.spec() for f in faults).encode()).hexdigest()[:8]
    return stem


def parse_size(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480).

    >>> parse_size("640x480")
    (640, 480)
    """
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--size: expected WIDTHxHEIGHT such as 640x480, got {text!r}") from None
    return (w, h)


def _cli_fault(text: str) -> Fault:
    try:
        return parse_fault(text)
    except ValueError as exc:
        raise UsageError(f"--fault: {exc}") from None


def build_parser() -> argparse.ArgumentParser:
    render, physics = RenderConfig(), PhysicsConfig()
    ap = argparse.ArgumentParser(
        prog="python -m sim.run", description=__doc__.split("\n\n")[0],
        epilog="Exit codes: 0 passed, 1 a check failed, 2 bad input.")
    ap.add_argument("world", help="world JSON file (or a map file planner.load_world reads)")
    ap.add_argument("--algorithm", choices=ALGORITHMS, default=None,
                    help="planner variant (default: the world's planner.algorithm, which defaults to oca)")
    ap.add_argument("--out", type=Path, default=None,
                    help=f"folder for metrics.json (default: {VIDEO_DIR}/<world>[-<algorithm>-seed<N>]/)")
    ap.add_argument("--no-video", action="store_true", help="do not render (fastest)")
    ap.add_argument("--video", type=Path, default=None,
                    help=f"video file (default: <out>/<name>.mp4 with --out, else {VIDEO_DIR}/<name>.mp4)")
    ap.add_argument("--view", choices=VIEWS, default=None,
                    help=f"top: orthographic top-down drawing; 3d: TinyRenderer camera (default: the world's "
                         f"sim.view, else {render.view})")
    ap.add_argument("--no-figure", action="store_true", help="do not write <out>/run.png")
    ap.add_argument("--trace", type=Path, default=None, metavar="FILE.csv",
                    help="write every robot's pose, speed and mode at 10 Hz to FILE.csv")
    ap.add_argument("--fps", type=int, default=None, help=f"video frames per simulated second (default {render.fps})")
    ap.add_argument("--size", default=None, help=f"video frame size WxH (default {render.width}x{render.height})")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of the random start offsets (sim.start_position_noise; default 0)")
    time_limit_default = (": sim.time_limit_s, else 1.5 x latest planned arrival + 10 s" if physics.time_limit_s is None
                          else f" {physics.time_limit_s}")
    ap.add_argument("--time-limit", type=float, default=None,
                    help=f"simulated time limit [s] (default{time_limit_default}, plus the faults' allowance)")
    ap.add_argument("--execution", choices=EXECUTION_MODES, default=None,
                    help=f"adg: robots wait for the robots their plan comes after; open: each follows its own clock "
                         f"(default: the world's sim.execution, else {ExecutionConfig().execution})")
    ap.add_argument("--fault", action="append", default=[], metavar="ROBOT:KIND:START_S:DURATION_S[:VALUE]",
                    help="inject a fault (repeatable; added to the world's sim.faults): stall (wheels held at zero), "
                         "slow (speed limit x VALUE, 0 < VALUE <= 1), slip (wheel friction VALUE, 0..10)")
    lo, hi = RANDOM_STALL_S
    ap.add_argument("--random-faults", type=int, default=0, metavar="N",
                    help=f"add N stalls drawn from --seed: robot uniform over the fleet, start uniform over the "
                         f"planned makespan, duration uniform over {lo:g}-{hi:g} s")
    return ap


def summary(result, *, seed: int, metrics_path: Path, render=None, extra: Sequence[str] = ()) -> str:
    """The one-screen report: verdict, per-robot rows, contacts, outputs, failures."""
    verdict = "PASS" if result.passed else "FAIL"
    lines = [f"{result.world} · {result.algorithm} · seed {seed}: {verdict}   "
             f"(simulated {result.sim_time_s:.2f} s in {result.wall_time_s:.2f} s wall, "
             f"{result.real_time_factor:.1f}x real time)"]
    lines.append(f"{'robot':<12} {'reached':>7} {'arrival':>9} {'planned':>9} {'max dev':>8} {'held':>7} "
                 f"{'gap obst':>9} {'gap robot':>9} {'travelled':>9}")

    def order(r):
        return (r.reached, -(r.max_arrival_deviation_s or 0.0))

    rows = sorted(result.robots, key=order) if len(result.robots) > SUMMARY_ROWS else list(result.robots)
    for r in rows[:SUMMARY_ROWS]:
        arr = f"{r.arrival_time_s:.2f} s" if r.arrival_time_s is not None else "-"
        dev = f"{r.max_arrival_deviation_s:.2f} s" if r.max_arrival_deviation_s is not None else "-"
        rg = f"{r.min_robot_clearance_m:.3f} m" if r.min_robot_clearance_m is not None else "-"
        lines.append(f"{r.id[:12]:<12} {'yes' if r.reached else 'NO':>7} {arr:>9} {r.planned_arrival_time_s:>7.2f} s "
                     f"{dev:>8} {r.dependency_wait_s:>5.2f} s {r.min_obstacle_clearance_m:>7.3f} m {rg:>9} "
                     f"{r.distance_travelled_m:>7.2f} m")
    if len(rows) > SUMMARY_ROWS:
        lines.append(f"... {len(rows) - SUMMARY_ROWS} more robots (the rows above are the worst)")
    lines.append(f"contacts: robot-obstacle {result.robot_obstacle_contacts}, robot-robot {result.robot_robot_contacts}"
                 f"   (arrival tolerance {result.arrival_tolerance_s:g} s, time limit {result.time_limit_s:.1f} s)")
    graph = f"{len(result.graph.edges)} dependencies" if result.graph is not None else "no dependency graph"
    faults = "; ".join(f.spec() for f in result.faults) or "none"
    lines.append(f"execution: {result.execution} ({graph}); faults: {faults}")
    if result.video:
        size = f", {render.fps} fps, {render.width}x{render.height}" if render is not None else ""
        view = f", {render.view} view" if render is not None else ""
        lines.append(f"video: {result.video} ({result.frames} frames{size}{view})")
    lines.append(f"metrics: {metrics_path}")
    lines.extend(extra)
    for failure in result.failures:
        lines.append(f"FAILED: {failure}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 passed, 1 a check failed, 2 bad input)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, already printed by argparse)
        return int(exc.code or 0)
    from sim.simulation import simulate  # after parsing: --help stays instant

    try:
        world = load_world(args.world)
        algorithm = args.algorithm or world.planner.algorithm
        changes = {}
        if args.fps is not None:
            changes["fps"] = args.fps
        if args.view is not None:
            changes["view"] = args.view
        if args.size is not None:
            changes["width"], changes["height"] = parse_size(args.size)
        if args.time_limit is not None:
            changes["time_limit_s"] = args.time_limit
        if args.execution is not None:
            changes["execution"] = args.execution
        base = sim_config(world)  # a bad "sim" section is the world's error (WorldError naming sim.<field>)
        try:
            config = base.with_changes(**changes)
        except ValueError as exc:
            raise UsageError(f"bad option: {exc}") from None
        faults = list(config.execution.faults) + [_cli_fault(text) for text in args.fault]
        check_robots(faults[len(config.execution.faults):], [r.id for r in world.robots], source="--fault",
                     where="--fault")
        if args.trace is not None and args.trace.is_dir():
            raise UsageError(f"--trace: {args.trace} is a folder; expected a file such as run.csv")
        if args.random_faults < 0:
            raise UsageError(f"--random-faults: must be >= 0, got {args.random_faults}")
    except TestbedError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        plan = plan_world(world, algorithm)
    except PlanningError as exc:
        print(f"error: {world.source}: {exc}", file=sys.stderr)
        return 1
    except TestbedError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.random_faults:
        makespan = max((r.arrival_time for r in plan.robots), default=0.0)
        faults += random_stalls(args.random_faults, [r.id for r in plan.robots], makespan, seed=args.seed)
    config = config.with_changes(faults=tuple(faults))
    stem = output_stem(world.name, algorithm, args.seed, config.execution.execution, config.execution.faults)
    out = args.out if args.out is not None else VIDEO_DIR / stem
    video = None
    if not args.no_video:
        video = args.video if args.video is not None else (
            out / f"{stem}.mp4" if args.out is not None else VIDEO_DIR / f"{stem}.mp4")

    from tqdm import tqdm

    # The bar runs to the latest planned arrival (the expected end), not to the time limit.
    total = round(max((r.arrival_time for r in plan.robots), default=0.0), 1) or 1.0
    with tqdm(total=total, unit="sim s", desc=f"{world.name} ({algorithm})", file=sys.stderr,
              bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]", mininterval=0.5) as bar:
        def progress(t: float) -> None:
            if t > bar.total:  # running late: stretch the bar rather than overflow it
                bar.total = round(t + 1.0, 1)
            if t > bar.n:
                bar.update(t - bar.n)

        try:
            result = simulate(world, plan, config=config, seed=args.seed, video=video, progress=progress,
                              title=f"{world.name} / {algorithm}",
                              record=not args.no_figure or args.trace is not None)
        except TestbedError as exc:
            bar.close()
            print(f"error: {exc}", file=sys.stderr)
            return 2
        bar.total = round(result.sim_time_s, 1)
        bar.update(max(bar.total - bar.n, 0.0))
    metrics_path = out / "metrics.json"
    write_json_atomically(metrics_path, result.to_metrics())
    extra = []
    if not args.no_figure:
        from sim.figure import write_run_figure  # matplotlib only when a figure is asked for
        write_run_figure(out / "run.png", world, plan, result)
        extra.append(f"figure: {out / 'run.png'}")
    if args.trace is not None:
        from sim.trace import write_trace
        rows = write_trace(args.trace, result.recording)
        extra.append(f"trace: {args.trace} ({rows} rows)")
    print(summary(result, seed=args.seed, metrics_path=metrics_path, render=config.render, extra=extra))
    return 0 if result.passed else 1


if __name__ == "__main__":
    sys.exit(main())
