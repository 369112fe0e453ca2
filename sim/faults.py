"""Faults injected into a physics run: a robot stalls, slows down or slips for a while (pure data + parsing).

A fault is ``ROBOT:KIND:START_S:DURATION_S[:VALUE]`` on the command line (``--fault``, repeatable) or an
object ``{"robot", "kind", "start_s", "duration_s", "value"}`` (or that same string) in the world's
``sim.faults`` list. Kinds:

* ``stall``: from START_S for DURATION_S [s] the robot's wheels are commanded to zero; it holds (no VALUE);
* ``slow``: the robot's speed limit is multiplied by VALUE, 0 < VALUE <= 1;
* ``slip``: the driven wheels' friction coefficient becomes VALUE, 0 <= VALUE <= 10.

``random_stalls(n, ...)`` draws n stalls from a seed: the robot uniform over the fleet, the start uniform over
[0, planned makespan), the duration uniform over [1, 8] s. ``fault_allowance`` is what the pass criterion
forgives a run with faults: the sum of every fault's duration, and per stall one stop and start.

>>> parse_fault("r1:stall:4:5")
Fault(robot='r1', kind='stall', start_s=4.0, duration_s=5.0, value=None)
>>> parse_fault("dock:2:slow:1.5:3:0.5").robot   # a robot id may itself contain colons
'dock:2'
>>> parse_fault("r1:stall:4")
Traceback (most recent call last):
...
ValueError: 'r1:stall:4': expected ROBOT:KIND:START_S:DURATION_S[:VALUE] with KIND one of stall, slow, slip
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.errors import WorldError

#: The fault kinds, in the order the README documents them.
FAULT_KINDS = ("stall", "slow", "slip")
#: Allowed VALUE range per kind (None: the kind takes no VALUE).
VALUE_RANGES: dict[str, tuple[float, float] | None] = {"stall": None, "slow": (0.0, 1.0), "slip": (0.0, 10.0)}
#: Duration range [s] of random stalls.
RANDOM_STALL_S = (1.0, 8.0)
#: The keys of a fault object in a world file.
FAULT_KEYS = ("robot", "kind", "start_s", "duration_s", "value")


@dataclass(frozen=True)
class Fault:
    """One injected fault: robot id, kind, start [s] and duration [s] of simulated time, and its VALUE."""

    robot: str
    kind: str
    start_s: float
    duration_s: float
    value: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r} (allowed: {', '.join(FAULT_KINDS)})")
        for name in ("start_s", "duration_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.duration_s <= 0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s!r}")
        bounds = VALUE_RANGES[self.kind]
        if bounds is None:
            if self.value is not None:
                raise ValueError(f"a {self.kind} takes no VALUE, got {self.value!r}")
            return
        lo, hi = bounds
        v = self.value
        if v is None:
            raise ValueError(f"a {self.kind} needs a VALUE ({self._range_text()})")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"VALUE must be a finite number ({self._range_text()}), got {v!r}")
        low_ok = v > lo if self.kind == "slow" else v >= lo
        if not (low_ok and v <= hi):
            raise ValueError(f"VALUE {v!r} is out of range for {self.kind} ({self._range_text()})")

    def _range_text(self) -> str:
        lo, hi = VALUE_RANGES[self.kind]  # type: ignore[misc]
        return f"{lo:g} < VALUE <= {hi:g}" if self.kind == "slow" else f"{lo:g} <= VALUE <= {hi:g}"

    @property
    def end_s(self) -> float:
        """When the fault ends [s]."""
        return self.start_s + self.duration_s

    def active(self, t: float) -> bool:
        """Whether the fault acts at simulated time t [s] (start inclusive, end exclusive)."""
        return self.start_s <= t < self.end_s

    def to_dict(self) -> dict[str, Any]:
        """The fault as metrics.json and world files write it."""
        return {"robot": self.robot, "kind": self.kind, "start_s": round(float(self.start_s), 6),
                "duration_s": round(float(self.duration_s), 6), "value": self.value}

    def spec(self) -> str:
        """The command-line form ROBOT:KIND:START_S:DURATION_S[:VALUE]."""
        tail = "" if self.value is None else f":{self.value:g}"
        return f"{self.robot}:{self.kind}:{self.start_s:g}:{self.duration_s:g}{tail}"


def _usage(text: str) -> ValueError:
    return ValueError(f"{text!r}: expected ROBOT:KIND:START_S:DURATION_S[:VALUE] with KIND one of "
                      f"{', '.join(FAULT_KINDS)}")


def _number(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{name} {text!r} is not a number") from None


def parse_fault(text: str) -> Fault:
    """A Fault from ROBOT:KIND:START_S:DURATION_S[:VALUE]; raises ValueError saying what is wrong."""
    parts = str(text).split(":")
    if len(parts) >= 5 and parts[-4] in FAULT_KINDS:
        robot, kind, start, duration, value = ":".join(parts[:-4]), *parts[-4:]
    elif len(parts) >= 4 and parts[-3] in FAULT_KINDS:
        robot, kind, start, duration, value = ":".join(parts[:-3]), *parts[-3:], None
    else:
        kinds = [p for p in parts[1:] if p not in FAULT_KINDS and p.isalpha()]
        if len(parts) >= 4 and kinds:
            raise ValueError(f"{text!r}: unknown fault kind {kinds[0]!r} (allowed: {', '.join(FAULT_KINDS)})")
        raise _usage(text)
    if not robot:
        raise ValueError(f"{text!r}: the robot id is empty")
    try:
        return Fault(robot, kind, _number(start, "START_S"), _number(duration, "DURATION_S"),
                     None if value is None else _number(value, "VALUE"))
    except ValueError as exc:
        raise ValueError(f"{text!r}: {exc}") from None


def fault_from_data(data: Any) -> Fault:
    """A Fault from a world file's sim.faults entry: the command-line string or an object with FAULT_KEYS."""
    if isinstance(data, str):
        return parse_fault(data)
    if not isinstance(data, dict):
        raise ValueError(f"must be a fault string or object, got {type(data).__name__}")
    unknown = sorted(set(data) - set(FAULT_KEYS))
    if unknown:
        raise ValueError(f"unknown field {unknown[0]!r} (allowed: {', '.join(FAULT_KEYS)})")
    missing = [k for k in ("robot", "kind", "start_s", "duration_s") if k not in data]
    if missing:
        raise ValueError(f"missing field {missing[0]!r}")
    if not isinstance(data["robot"], str) or not data["robot"]:
        raise ValueError(f"robot must be a non-empty string, got {data['robot']!r}")
    if not isinstance(data["kind"], str):
        raise ValueError(f"kind must be a string, got {data['kind']!r}")
    return Fault(data["robot"], data["kind"], data["start_s"], data["duration_s"], data.get("value"))


def check_robots(faults: Iterable[Fault], robot_ids: Sequence[str], *, source: str, where: str) -> None:
    """Raise WorldError when a fault names a robot the fleet does not have."""
    known = set(robot_ids)
    for k, fault in enumerate(faults):
        if fault.robot not in known:
            shown = ", ".join(list(robot_ids)[:8]) + (", ..." if len(robot_ids) > 8 else "")
            raise WorldError(source, f"{where}[{k}]", f"unknown robot {fault.robot!r} (the fleet: {shown})")


def random_stalls(count: int, robot_ids: Sequence[str], makespan_s: float, *, seed: int) -> tuple[Fault, ...]:
    """count stalls drawn with numpy's default_rng(seed): a robot uniform over the fleet, a start uniform over
    [0, makespan_s), a duration uniform over RANDOM_STALL_S [s]; rounded to milliseconds, sorted by start.

    >>> [f.spec() for f in random_stalls(2, ["a", "b", "c"], 30.0, seed=1)]
    ['b:stall:28.459:3.183', 'b:stall:28.514:2.009']
    """
    if count < 0:
        raise ValueError(f"the number of random faults must be >= 0, got {count}")
    rng = np.random.default_rng(seed)
    faults = []
    for _ in range(count):
        robot = robot_ids[int(rng.integers(0, len(robot_ids)))]
        start = round(float(rng.uniform(0.0, max(makespan_s, 1e-9))), 3)
        duration = round(float(rng.uniform(*RANDOM_STALL_S)), 3)
        faults.append(Fault(robot, "stall", start, duration))
    return tuple(sorted(faults, key=lambda f: (f.start_s, f.robot)))


def fault_allowance(faults: Iterable[Fault], *, stop_and_go_s: float = 0.0) -> float:
    """Seconds [s] a run with these faults may arrive late: every fault's duration (for a slow-down or a slip, an
    upper bound on what it costs), and per stall also stop_and_go_s, what one stop from top speed and the start
    back to it cost (max_speed / max_acceleration: braking and accelerating each lose half of it).

    >>> fault_allowance([Fault("a", "stall", 4.0, 5.0), Fault("b", "slow", 0.0, 2.0, 0.5)], stop_and_go_s=1.0)
    8.0
    """
    return float(sum(f.duration_s + (stop_and_go_s if f.kind == "stall" else 0.0) for f in faults))
