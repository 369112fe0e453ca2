"""The figure of a run (``OUT/run.png``): where robots drove, how close they came, how far off schedule they ran.

Three panels, drawn with matplotlib (Agg) from the run's 10 Hz record (sim.recorder):

1. **paths**: top-down, each robot's driven path over its planned path (dashed), obstacles, contact points (red x);
2. **clearance**: each robot's distance [m] from its centre to the nearest obstacle or wall (solid) and to the
   nearest other robot's body (centre distance minus a radius, dotted) over time, with the radius (contact),
   radius + D_s / 2 (near miss) and radius + D_s lines and the contacts marked;
3. **schedule deviation**: each robot's actual minus planned progress along its path [m] over time, with the
   faults shaded (the fault's robot named) and the execution layer's holds of the highlighted robots shaded
   along their curves.

Readable for 50 robots: in each panel the ``top_k`` worst robots (panels 1-2: contacts first, then smallest
clearance; panel 3: largest absolute deviation) are drawn in their colours and named in the legend, the
rest faint grey.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the headless backend)
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from planner.atomic import write_atomically  # noqa: E402
from sim.recorder import Recording  # noqa: E402
from sim.robot import robot_rgba  # noqa: E402

#: Robots highlighted per panel.
TOP_K = 5
#: Panel titles, in order (the tests read them back).
PANEL_TITLES = ("paths: driven (solid) over planned (dashed)", "clearance over time",
                "schedule deviation: actual - planned progress")
FAINT = (0.6, 0.6, 0.6, 0.35)


def worst_by_clearance(recording: Recording, events, k: int) -> list[int]:
    """Robot indices: those in a contact first, then by smallest clearance (obstacle or robot), at most k."""
    index = {rid: i for i, rid in enumerate(recording.ids)}
    touched = {index[e["a"]] for e in events if e["a"] in index} | {index[e["b"]] for e in events if e["b"] in index}
    gap = np.minimum(recording.gap_obstacle, recording.gap_robot).min(axis=0) if len(recording.time_s) else \
        np.zeros(len(recording.ids))
    order = sorted(range(len(recording.ids)), key=lambda i: (i not in touched, float(gap[i])))
    return order[:k]


def worst_by_deviation(recording: Recording, k: int) -> list[int]:
    """Robot indices by largest absolute schedule deviation, at most k."""
    if not len(recording.time_s):
        return list(range(min(k, len(recording.ids))))
    dev = np.abs(recording.deviation).max(axis=0)
    return [int(i) for i in np.argsort(-dev, kind="stable")[:k]]


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) sample indices of each run of True in mask."""
    padded = np.r_[False, mask, False].astype(np.int8)
    change = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b) - 1) for a, b in zip(change[::2], change[1::2])]


def run_figure(world, plan, result, *, top_k: int = TOP_K) -> Figure:
    """The three-panel figure of a finished run (result.recording must be set: simulate(..., record=True))."""
    rec: Recording = result.recording
    events = list(result.contact_events)
    n = len(rec.ids)
    colors = [robot_rgba(i) for i in range(n)]
    r, ds = rec.radius, rec.safety_distance
    fig = plt.figure(figsize=(15, 7.5), dpi=100, layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.15, 1.0))
    ax_map = fig.add_subplot(grid[:, 0])
    ax_gap = fig.add_subplot(grid[0, 1])
    ax_dev = fig.add_subplot(grid[1, 1], sharex=ax_gap)
    verdict = "PASS" if result.passed else "FAIL"
    fig.suptitle(f"{result.world} / {result.algorithm}: {verdict} - {result.robot_obstacle_contacts} robot-obstacle, "
                 f"{result.robot_robot_contacts} robot-robot contacts, {n} robots, {result.sim_time_s:.1f} s")

    # (1) paths
    xmin, ymin, xmax, ymax = world.bounds
    ax_map.add_patch(plt.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, lw=2, ec="0.25"))
    for poly in world.obstacle_polygons():
        ax_map.fill(*np.asarray(poly.exterior.coords).T, fc=(0.65, 0.55, 0.45), ec=(0.35, 0.3, 0.25), lw=0.6)
    hot = worst_by_clearance(rec, events, top_k)
    for i in [i for i in range(n) if i not in hot] + hot:
        mine = i in hot
        planned = np.asarray(plan.robots[i].path, dtype=float)
        color = colors[i] if mine else FAINT
        ax_map.plot(planned[:, 0], planned[:, 1], ls="--", lw=1.0, color=color, alpha=0.8 if mine else 0.3)
        ax_map.plot(rec.x[:, i], rec.y[:, i], lw=2.0 if mine else 0.8, color=color,
                    label=rec.ids[i] if mine else None, zorder=3 if mine else 2)
    if events:
        pos = np.array([e["position"][:2] for e in events], dtype=float)
        ax_map.plot(pos[:, 0], pos[:, 1], "x", color="red", ms=10, mew=2.5, zorder=5, label="contact")
    ax_map.set_aspect("equal")
    ax_map.set_xlim(xmin - 0.5, xmax + 0.5)
    ax_map.set_ylim(ymin - 0.5, ymax + 0.5)
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    ax_map.set_title(PANEL_TITLES[0])
    ax_map.legend(loc="upper right", fontsize=8, title=f"closest {len(hot)} of {n}", title_fontsize=8)

    # (2) clearance: centre to the nearest obstacle surface, and to the nearest other body
    t = rec.time_s
    for i in [i for i in range(n) if i not in hot] + hot:
        mine = i in hot
        color = colors[i] if mine else FAINT
        ax_gap.plot(t, rec.gap_obstacle[:, i] + r, lw=1.5 if mine else 0.7, color=color,
                    label=rec.ids[i] if mine else None)
        if n > 1:
            ax_gap.plot(t, rec.gap_robot[:, i] + r, lw=1.2 if mine else 0.6, ls=":", color=color)
    ax_gap.axhline(r, color="red", lw=1.2, label=f"radius {r:g} m (contact)")
    ax_gap.axhline(r + ds / 2, color="orange", lw=1.2, ls="--", label="radius + D_s/2 (near miss)")
    ax_gap.axhline(r + ds, color="green", lw=1.2, ls="--", label=f"radius + D_s = {r + ds:g} m")
    for e in events:
        ax_gap.plot(e["time_s"], r, "x", color="red", ms=9, mew=2.5, zorder=5)
    ax_gap.set_ylim(0.0, r + max(4 * ds, 1.0))
    ax_gap.set_ylabel("distance from centre [m]\n(solid: obstacles, dotted: robots)")
    ax_gap.set_title(PANEL_TITLES[1])
    ax_gap.legend(loc="upper right", fontsize=7, ncol=2)

    # (3) schedule deviation, holds and faults shaded
    late = worst_by_deviation(rec, top_k)
    for i in [i for i in range(n) if i not in late] + late:
        mine = i in late
        ax_dev.plot(t, rec.deviation[:, i], lw=1.5 if mine else 0.7, color=colors[i] if mine else FAINT,
                    label=rec.ids[i] if mine else None)
        if mine:
            for a, b in _spans(rec.hold[:, i] == "execution"):
                ax_dev.plot(t[a:b + 1], rec.deviation[a:b + 1, i], lw=7, color=colors[i], alpha=0.25,
                            solid_capstyle="butt")
    for k, fault in enumerate(result.faults):
        ax_dev.axvspan(fault.start_s, fault.start_s + fault.duration_s, color="magenta", alpha=0.12,
                       label="fault" if k == 0 else None)
        ax_dev.text(fault.start_s, 1.0, f" {fault.robot} {fault.kind}", transform=ax_dev.get_xaxis_transform(),
                    fontsize=7, va="top", color="purple")
    ax_dev.plot([], [], lw=7, color="0.5", alpha=0.35, label="held by execution")
    ax_dev.axhline(0.0, color="0.3", lw=0.8)
    ax_dev.set_xlabel("simulated time [s]")
    ax_dev.set_ylabel("actual - planned progress [m]\n(negative: behind)")
    ax_dev.set_title(PANEL_TITLES[2])
    ax_dev.legend(loc="lower left", fontsize=7, ncol=2)
    return fig


def write_run_figure(path: str | Path, world, plan, result, *, top_k: int = TOP_K) -> None:
    """Draw the run's figure and write it as PNG, whole or not at all."""
    fig = run_figure(world, plan, result, top_k=top_k)
    try:
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png")
    finally:
        plt.close(fig)
    write_atomically(path, buffer.getvalue())
