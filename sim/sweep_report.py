"""What a sweep reports: one results.csv row per cell, the summary table per world x algorithm x execution, and
summary.png (matplotlib, Agg) with the pass rate and the makespan against fleet size or faults.

>>> row = error_row({"cell": "w__oca__adg__none__seed0", "world": "w", "family": "w", "algorithm": "oca",
...                  "execution": "adg", "faults": "none", "seed": 0, "robots": 2}, "PlanningError: no path")
>>> row["verdict"], row["error"], row["makespan_s"]
('error', 'PlanningError: no path', None)
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from statistics import fmean
from typing import Any

from planner.atomic import write_atomically

#: results.csv columns: the issue's list first, in its order, then the extra figures.
REQUIRED_COLUMNS = (
    "cell", "world", "algorithm", "execution", "faults", "seed", "robots", "verdict", "robot_obstacle_contacts",
    "robot_robot_contacts", "reached", "makespan_s", "sum_of_costs_s", "min_clearance_m", "max_arrival_deviation_s",
    "plan_time_s", "sim_time_s", "wall_time_s", "error",
)
EXTRA_COLUMNS = (
    "family", "planned_makespan_s", "planned_sum_of_costs_s", "path_length_m", "optimal_length_m",
    "length_ratio_max", "obstacles_considered", "path_time_s", "fell_back", "failures",
)
COLUMNS = REQUIRED_COLUMNS + EXTRA_COLUMNS
#: Columns measured with a clock: the only ones allowed to differ between two runs of one study.
TIMING_COLUMNS = ("plan_time_s", "wall_time_s", "path_time_s")
#: Parameter columns copied from the cell.
PARAMETER_COLUMNS = ("cell", "world", "family", "algorithm", "execution", "faults", "seed", "robots")


def _r(value: float | None, digits: int = 4) -> float | None:
    return None if value is None or not math.isfinite(value) else round(float(value), digits)


def error_row(parameters: Mapping[str, Any], message: str, *, wall_time_s: float | None = None) -> dict[str, Any]:
    """The row of a cell that raised: its parameters, verdict ``error``, the message and how long it ran before
    it raised [s]; no other figures."""
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update({k: parameters[k] for k in PARAMETER_COLUMNS})
    row.update({"verdict": "error", "error": message, "wall_time_s": wall_time_s})
    return row


def result_row(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The row of a cell that ran, from its metrics.json alone (a skipped cell's row is rebuilt the same way).

    makespan_s and sum_of_costs_s are the simulated ones (latest and summed goal arrivals, every robot starting
    at 0 s); both are empty when a robot did not reach its goal. plan_time_s is the planner's own timing of the
    fleet plan (build, paths, schedule); path_time_s the single-robot planner alone (its build once per world
    plus every robot's query); wall_time_s the whole cell (load, plan, simulate, video).
    """
    robots = metrics["robots"]
    arrivals = [r["arrival_time_s"] for r in robots]
    reached = sum(1 for r in robots if r["reached"])
    finished = reached == len(robots) and all(a is not None for a in arrivals)
    deviations = [r["max_arrival_deviation_s"] for r in robots if r["max_arrival_deviation_s"] is not None]
    paths = metrics.get("paths", {}).get("robots", [])
    path_build = metrics.get("paths", {}).get("build_time_s", 0.0)
    lengths = [p["length_m"] for p in paths]
    optima = [p["optimal_length_m"] for p in paths]
    ratios = [a / b for a, b in zip(lengths, optima) if a is not None and b]
    considered = [p["obstacles_considered"] for p in paths if p["obstacles_considered"] is not None]
    plan = metrics.get("plan", {})
    planned_sum = plan.get("sum_of_travel_times_s")
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update({k: metrics["cell"][k] for k in PARAMETER_COLUMNS})
    row.update({
        "verdict": "pass" if metrics["passed"] else "fail",
        "robot_obstacle_contacts": metrics["contacts"]["robot_obstacle"],
        "robot_robot_contacts": metrics["contacts"]["robot_robot"],
        "reached": reached,
        "makespan_s": _r(max(arrivals, default=0.0)) if finished else None,
        "sum_of_costs_s": _r(sum(arrivals)) if finished else None,
        "min_clearance_m": _r(min((r["min_clearance_m"] for r in robots), default=None)),
        "max_arrival_deviation_s": _r(max(deviations, default=None)),
        "plan_time_s": _r(plan.get("total_time_s")),
        "sim_time_s": _r(metrics["sim_time_s"]),
        "wall_time_s": _r(metrics.get("cell_wall_time_s")),
        "error": None,
        "planned_makespan_s": _r(plan.get("makespan_s")),
        "planned_sum_of_costs_s": _r(planned_sum),
        "path_length_m": _r(sum(lengths)) if lengths and None not in lengths else None,
        "optimal_length_m": _r(sum(optima)) if optima and None not in optima else None,
        "length_ratio_max": _r(max(ratios), 6) if ratios else None,
        "obstacles_considered": _r(fmean(considered), 3) if considered else None,
        "path_time_s": _r(path_build + sum(p["planning_time_s"] for p in paths if p["planning_time_s"] is not None),
                          6) if paths else None,
        "fell_back": sum(1 for p in paths if p["fell_back"]) if paths else None,
        "failures": "; ".join(metrics.get("failures", [])) or None,
    })
    return row


def csv_text(rows: Iterable[Mapping[str, Any]]) -> str:
    """results.csv: COLUMNS, one line per row in cell-id order, empty fields for missing values."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in sorted(rows, key=lambda r: r["cell"]):
        writer.writerow({k: "" if row[k] is None else row[k] for k in COLUMNS})
    return buffer.getvalue()


def write_results(path, rows: Iterable[Mapping[str, Any]]) -> None:
    """DIR/results.csv, whole or not at all."""
    write_atomically(path, csv_text(rows))


# ----------------------------------------------------------------------------------------------------------------
# The summary table


def _group_key(row: Mapping[str, Any]) -> tuple[str, str, str]:
    return (row["world"], row["algorithm"], row["execution"])


def summary_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per world x algorithm x execution: cells, passed, errors, pass rate, contact events (both kinds), mean and
    worst simulated makespan [s] (over the cells with one), summed wall time [s].

    >>> base = {"world": "w", "algorithm": "oca", "execution": "adg", "robot_obstacle_contacts": 0,
    ...         "robot_robot_contacts": 0, "wall_time_s": 1.0}
    >>> s = summary_rows([{**base, "verdict": "pass", "makespan_s": 10.0},
    ...                   {**base, "verdict": "fail", "makespan_s": 14.0, "robot_robot_contacts": 2}])
    >>> s[0]["pass_rate"], s[0]["contacts"], s[0]["makespan_mean_s"], s[0]["makespan_worst_s"]
    (0.5, 2, 12.0, 14.0)
    """
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(_group_key(row), []).append(row)
    out = []
    for (world, algorithm, execution), members in sorted(groups.items()):
        spans = [r["makespan_s"] for r in members if r.get("makespan_s") is not None]
        passed = sum(1 for r in members if r["verdict"] == "pass")
        out.append({
            "world": world, "algorithm": algorithm, "execution": execution, "cells": len(members),
            "passed": passed, "errors": sum(1 for r in members if r["verdict"] == "error"),
            "pass_rate": passed / len(members),
            "contacts": sum((r.get("robot_obstacle_contacts") or 0) + (r.get("robot_robot_contacts") or 0)
                            for r in members),
            "makespan_mean_s": fmean(spans) if spans else None, "makespan_worst_s": max(spans) if spans else None,
            "wall_time_s": sum(r.get("wall_time_s") or 0.0 for r in members),
        })
    return out


def summary_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The end-of-sweep table, one line per world x algorithm x execution."""
    def num(v: float | None, fmt: str = ".1f") -> str:
        return "-" if v is None else format(v, fmt)

    entries = summary_rows(rows)
    width = max([len("world")] + [len(e["world"]) for e in entries])
    lines = [f"{'world':<{width}}  alg  exec  cells  pass   rate  errors  contacts  makespan mean  worst [s]  wall [s]"]
    for e in entries:
        lines.append(f"{e['world']:<{width}}  {e['algorithm']:<3}  {e['execution']:<4}  {e['cells']:>5}"
                     f"  {e['passed']:>4}  {e['pass_rate']:>5.0%}  {e['errors']:>6}  {e['contacts']:>8}"
                     f"  {num(e['makespan_mean_s']):>13}  {num(e['makespan_worst_s']):>9}  {num(e['wall_time_s']):>8}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------------------------
# summary.png


def _fault_order(label: str) -> tuple[int, int, str]:
    if label == "none":
        return (0, 0, label)
    if label.startswith("random:"):
        return (1, int(label.partition(":")[2]), label)
    return (2, 0, label)


def chart_axis(rows: Sequence[Mapping[str, Any]]) -> str:
    """What summary.png puts on x: ``robots`` when the study varies the fleet size, else ``faults`` when it varies
    the faults, else ``world``."""
    if len({r["robots"] for r in rows}) > 1:
        return "robots"
    if len({r["faults"] for r in rows}) > 1:
        return "faults"
    return "world"


def chart_series(rows: Sequence[Mapping[str, Any]], axis: str) -> dict[str, list[tuple[Any, float, float | None,
                                                                                        float | None]]]:
    """Lines of summary.png: label -> [(x, pass rate, mean makespan, worst makespan)], x in axis order. A line is
    one algorithm x execution (and, against fleet size, one world family)."""
    lines: dict[str, dict[Any, list[Mapping[str, Any]]]] = {}
    for row in rows:
        label = f"{row['algorithm']} / {row['execution']}"
        if axis == "robots":
            label = f"{row['family']}: {label}"
        lines.setdefault(label, {}).setdefault(row[axis], []).append(row)
    order = (lambda x: x) if axis == "robots" else (_fault_order if axis == "faults" else str)
    out = {}
    for label in sorted(lines):
        points = []
        for x in sorted(lines[label], key=order):
            members = lines[label][x]
            spans = [r["makespan_s"] for r in members if r.get("makespan_s") is not None]
            rate = sum(1 for r in members if r["verdict"] == "pass") / len(members)
            points.append((x, rate, fmean(spans) if spans else None, max(spans) if spans else None))
        out[label] = points
    return out


def write_chart(path, rows: Sequence[Mapping[str, Any]], *, title: str) -> str:
    """summary.png (written whole): pass rate and makespan (mean, worst dotted) against the chart axis;
    returns the axis used."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axis = chart_axis(rows)
    series = chart_series(rows, axis)
    categories: list[Any] = []
    if axis != "robots":
        seen = {x for points in series.values() for x, *_ in points}
        key = _fault_order if axis == "faults" else str
        categories = sorted(seen, key=key)
    fig, (ax_pass, ax_span) = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True, constrained_layout=True)
    joined = axis != "world"  # worlds are unordered categories: markers only, side by side
    for k, (label, points) in enumerate(series.items()):
        color = f"C{k % 10}"
        shift = 0.0 if joined else 0.08 * (k - (len(series) - 1) / 2)
        xs = [x if axis == "robots" else categories.index(x) + shift for x, *_ in points]
        ax_pass.plot(xs, [100 * p[1] for p in points], "o-" if joined else "o", color=color, label=label)
        with_span = [(x, p) for x, p in zip(xs, points) if p[2] is not None]
        if with_span:
            ax_span.plot([x for x, _ in with_span], [p[2] for _, p in with_span], "o-" if joined else "o",
                         color=color, label=label)
            ax_span.plot([x for x, _ in with_span], [p[3] for _, p in with_span], "v:" if joined else "v",
                         color=color, alpha=0.7)
    names = {"robots": "fleet size [robots]", "faults": "faults", "world": "world"}
    for ax, ylabel in ((ax_pass, "pass rate [%]"), (ax_span, "simulated makespan [s] (mean; worst dotted)")):
        ax.set_xlabel(names[axis])
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if categories:
            ax.set_xticks(range(len(categories)), [str(c) for c in categories], rotation=20, ha="right")
    ax_pass.set_ylim(-5, 105)
    ax_pass.legend(fontsize=8, loc="lower left")
    fig.suptitle(title)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    write_atomically(path, buffer.getvalue())
    return axis
