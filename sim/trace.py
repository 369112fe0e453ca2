"""The run trace: every robot's pose, speed, mode and hold at 10 Hz as one CSV file (for people's own tools).

One row per robot per sample, sorted by time then by the robot's place in the plan; the columns
(``TRACE_COLUMNS``, documented in the README):

``time_s`` simulated time [s] (multiples of 0.1), ``robot`` id, ``x_m`` ``y_m`` position [m] (world frame),
``yaw_rad`` heading [rad], ``speed_m_s`` planar speed [m/s], ``mode`` the controller's mode (wait, drive,
rotate, held, done), ``hold`` the hold kind (wait, execution, fault or empty; see sim.recorder),
``gap_obstacle_m`` ``gap_robot_m`` footprint gaps [m] to the nearest obstacle or wall and to the nearest other
robot (empty for a lone robot), ``deviation_m`` actual minus planned progress along the path [m].
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from planner.atomic import write_atomically
from sim.recorder import Recording

TRACE_COLUMNS = ("time_s", "robot", "x_m", "y_m", "yaw_rad", "speed_m_s", "mode", "hold", "gap_obstacle_m",
                 "gap_robot_m", "deviation_m")


def _num(value: float, digits: int) -> str:
    return "" if not math.isfinite(value) else f"{value:.{digits}f}"


def trace_text(recording: Recording) -> str:
    """The CSV text of a recording (header + one row per robot per sample)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(TRACE_COLUMNS)
    r = recording
    for k, t in enumerate(r.time_s):
        for i, rid in enumerate(r.ids):
            writer.writerow([f"{t:.3f}", rid, _num(r.x[k, i], 4), _num(r.y[k, i], 4), _num(r.yaw[k, i], 4),
                             _num(r.speed[k, i], 4), r.mode[k, i], r.hold[k, i], _num(r.gap_obstacle[k, i], 4),
                             _num(r.gap_robot[k, i], 4), _num(r.deviation[k, i], 4)])
    return out.getvalue()


def write_trace(path: str | Path, recording: Recording) -> int:
    """Write the trace CSV whole or not at all; returns the number of data rows."""
    write_atomically(path, trace_text(recording))
    return len(recording.time_s) * len(recording.ids)
