"""CLI: run a study (worlds x algorithms x executions x faults x seeds), one plan-and-simulate run per cell, on
this machine's cores or on a Ray cluster, and write results.csv, summary.png and a summary table.

    python -m sim.sweep STUDY.yaml [--out DIR] [--backend local|ray] [--jobs N] [--address ADDR] [--force]

Exit codes: 0 every cell passed, 1 a cell failed a check or raised, 2 a bad study or option.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planner.errors import TestbedError
from sim.backends import BACKENDS, default_jobs, run_local, run_ray
from sim.cell import CellOutcome, complete_metrics, write_metrics
from sim.study import Cell, Study, grid, load_study
from sim.sweep_report import error_row, result_row, summary_table, write_chart, write_results

#: Where a study's output goes unless --out says otherwise: sweeps/<study name>/.
SWEEP_DIR = Path("sweeps")
RESULTS_FILE = "results.csv"
CHART_FILE = "summary.png"
#: Most errors printed at the end (results.csv has all of them).
ERRORS_SHOWN = 10


class UsageError(TestbedError):
    """A command-line value is unusable."""


@dataclass(frozen=True)
class SweepOutcome:
    """A finished sweep: every cell's row (in cell-id order), how many ran and how many were skipped."""

    rows: tuple[dict[str, Any], ...]
    ran: int
    skipped: int
    wall_time_s: float

    @property
    def exit_code(self) -> int:
        """0 when every cell passed, else 1."""
        return 0 if all(r["verdict"] == "pass" for r in self.rows) else 1


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m sim.sweep", description=__doc__.split("\n\n")[0],
        epilog="Exit codes: 0 every cell passed, 1 a cell failed or raised, 2 a bad study or option.")
    ap.add_argument("study", help="study file (.yaml, .yml or .json)")
    ap.add_argument("--out", type=Path, default=None, help=f"output folder (default: {SWEEP_DIR}/<study name>/)")
    ap.add_argument("--backend", choices=BACKENDS, default="local",
                    help="local: a process pool on this machine; ray: Ray tasks (default: local)")
    ap.add_argument("--jobs", type=int, default=None,
                    help=f"worker processes (local) or CPUs of a Ray instance started here (default: the core count, "
                         f"{default_jobs()} here)")
    ap.add_argument("--address", default=None,
                    help="Ray cluster to join ('auto': the one this machine is part of; default: start a local one)")
    ap.add_argument("--force", action="store_true", help="run every cell again, also the complete ones")
    return ap


def outcomes(cells: Sequence[Cell], out: Path, *, backend: str, jobs: int | None,
             address: str | None) -> Iterator[CellOutcome]:
    """The cells' outcomes from the chosen backend, as they finish."""
    if backend == "ray":
        return run_ray(cells, str(out), address=address, jobs=jobs)
    return run_local(cells, str(out), jobs=jobs or default_jobs())


def run_sweep(study: Study, out: Path, *, backend: str = "local", jobs: int | None = None,
              address: str | None = None, force: bool = False, progress: bool = True) -> SweepOutcome:
    """Run the study's cells that are not complete (all with force), record each finished cell's metrics.json on
    arrival, and write results.csv and summary.png; returns every cell's row."""
    from tqdm import tqdm

    started = time.perf_counter()
    cells = grid(study)
    rows: dict[str, dict[str, Any]] = {}
    to_run: list[Cell] = []
    for cell in cells:
        earlier = None if force else complete_metrics(out, cell)
        if earlier is not None:
            rows[cell.id] = result_row(earlier)
        else:
            to_run.append(cell)
    skipped = len(rows)
    by_id = {c.id: c for c in cells}
    failed = 0
    finished = outcomes(to_run, out, backend=backend, jobs=jobs, address=address) if to_run else iter(())
    with tqdm(total=len(to_run), unit="cell", desc=study.name, file=sys.stderr, smoothing=0.0,
              disable=not progress or not to_run, dynamic_ncols=True) as bar:
        for outcome in finished:
            cell = by_id[outcome.cell_id]
            if outcome.metrics is not None:
                write_metrics(out, cell, outcome.metrics)
                rows[cell.id] = result_row(outcome.metrics)
            else:
                rows[cell.id] = error_row(cell.parameters(), outcome.error or "unknown error",
                                          wall_time_s=outcome.wall_time_s)
            failed += rows[cell.id]["verdict"] != "pass"
            bar.set_postfix_str(f"{failed} not passed" if failed else "all passed", refresh=False)
            bar.update(1)
    ordered = tuple(rows[c.id] for c in cells)
    write_results(out / RESULTS_FILE, ordered)
    write_chart(out / CHART_FILE, ordered, title=f"{study.name}: {len(cells)} cells")
    return SweepOutcome(ordered, ran=len(to_run), skipped=skipped, wall_time_s=time.perf_counter() - started)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 every cell passed, 1 a cell failed or raised, 2 bad input)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, already printed by argparse)
        return int(exc.code or 0)
    try:
        if args.jobs is not None and args.jobs < 1:
            raise UsageError(f"--jobs: must be at least 1, got {args.jobs}")
        if args.address is not None and args.backend != "ray":
            raise UsageError("--address: only with --backend ray")
        study = load_study(args.study)
        out = args.out if args.out is not None else SWEEP_DIR / study.name
        print(f"study {study.name}: {len(grid(study))} cells -> {out}", flush=True)
        outcome = run_sweep(study, out, backend=args.backend, jobs=args.jobs, address=args.address,
                            force=args.force)
    except TestbedError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: the cells that finished are recorded; run the same command again to resume",
              file=sys.stderr)
        return 130
    counts = {v: sum(1 for r in outcome.rows if r["verdict"] == v) for v in ("pass", "fail", "error")}
    print(summary_table(outcome.rows))
    print(f"{len(outcome.rows)} cells: {outcome.ran} run, {outcome.skipped} skipped (complete); "
          f"{counts['pass']} pass, {counts['fail']} fail, {counts['error']} error; {outcome.wall_time_s:.1f} s")
    errors = [r for r in outcome.rows if r["verdict"] == "error"]
    for row in errors[:ERRORS_SHOWN]:
        print(f"ERROR {row['cell']}: {row['error']}")
    if len(errors) > ERRORS_SHOWN:
        print(f"... {len(errors) - ERRORS_SHOWN} more errors (results.csv has every one)")
    print(f"results: {out / RESULTS_FILE}\nchart: {out / CHART_FILE}")
    return outcome.exit_code


if __name__ == "__main__":
    sys.exit(main())
