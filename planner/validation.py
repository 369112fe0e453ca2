"""Number checks: the one place that decides whether a value is the number a field asks for.

World files, settings blocks (robot, planner, schedule, sim), map files and the map importer's settings all
check their numbers here, so every bad number gets the same kind of message: what the field needs, then what
it got, shown as it would be written in a JSON file.

- ``check_number(value, where=..., ...)``: a Python value (parsed JSON or YAML, a dataclass field);
- ``parse_number(text, where=..., ...)``: the same for a number written as text (map headers, scenario columns).

Both raise ``FieldError(where, problem)`` (a ValueError), or, given the file as ``source``,
``WorldError(source, where, problem)``. Booleans are not numbers here (JSON ``true`` is not 1), and NaN and
the infinities are rejected.

>>> check_number(0.5, where="margin", minimum=0), check_number(3, where="fps", integer=True, minimum=1)
(0.5, 3)
>>> check_number(-1, where="margin", minimum=0)
Traceback (most recent call last):
...
planner.errors.FieldError: margin: must be >= 0, got -1
>>> check_number(True, where="robot.radius", source="w.json", minimum=0, exclusive_minimum=True)
Traceback (most recent call last):
...
planner.errors.WorldError: w.json: robot.radius: must be a finite number, got true
>>> check_number(2.0, where="ramp_pieces", integer=True, minimum=0, maximum=16)
Traceback (most recent call last):
...
planner.errors.FieldError: ramp_pieces: must be an integer from 0 to 16, got 2.0
"""

from __future__ import annotations

import json
import math
from typing import Any

from planner.errors import FieldError, WorldError


def check_number(value: Any, *, where: str, source: str | None = None, minimum: float | None = None,
                 maximum: float | None = None, integer: bool = False, exclusive_minimum: bool = False,
                 allow_none: bool = False) -> Any:
    """value as a float (as an int with integer=True), once it is known to be a finite number within the limits.

    - where: the field, named in the message; source: the file, when known (the error is then a WorldError);
    - minimum, maximum: inclusive limits; exclusive_minimum makes the lower one strict (> instead of >=);
    - integer: the value must be an int (2.0 is not one);
    - allow_none: None is let through and returned as None.

    The messages, one per kind of problem:

    >>> check_number(None, where="vertex_window", minimum=0, allow_none=True) is None
    True
    >>> check_number("6", where="polygon[2][0]")
    Traceback (most recent call last):
    ...
    planner.errors.FieldError: polygon[2][0]: must be a finite number, got "6"
    >>> check_number(float("nan"), where="vertex_window", minimum=0, allow_none=True)
    Traceback (most recent call last):
    ...
    planner.errors.FieldError: vertex_window: must be a finite number or null, got NaN
    >>> check_number(0, where="radius", minimum=0, exclusive_minimum=True)
    Traceback (most recent call last):
    ...
    planner.errors.FieldError: radius: must be > 0, got 0
    >>> check_number(4, where="turn_tolerance", minimum=0, maximum=math.pi)
    Traceback (most recent call last):
    ...
    planner.errors.FieldError: turn_tolerance: must be from 0 to 3.14159, got 4
    >>> check_number(0, where="max_orders", integer=True, minimum=1)
    Traceback (most recent call last):
    ...
    planner.errors.FieldError: max_orders: must be an integer >= 1, got 0
    """
    if value is None and allow_none:
        return None
    limits = _limits(minimum, maximum, exclusive_minimum)
    need = f"must be an integer{limits}" if integer else "must be a finite number"
    if integer:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(source, where, need + (" or null" if allow_none else ""), value)
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(source, where, need + (" or null" if allow_none else ""), value)
    too_low = minimum is not None and (value <= minimum if exclusive_minimum else value < minimum)
    too_high = maximum is not None and value > maximum
    if too_low or too_high:
        _fail(source, where, f"must be an integer{limits}" if integer else f"must be{limits}", value)
    return int(value) if integer else float(value)


def parse_number(text: str, *, where: str, source: str | None = None, minimum: float | None = None,
                 maximum: float | None = None, integer: bool = False, exclusive_minimum: bool = False) -> Any:
    """The number written in text (Python's int() or float() syntax), checked as check_number checks a value.

    >>> parse_number(" 32", where="header height", integer=True, minimum=1)
    32
    >>> parse_number("3.5", where="header height", source="m.map", integer=True, minimum=1)
    Traceback (most recent call last):
    ...
    planner.errors.WorldError: m.map: header height: must be an integer >= 1, got "3.5"
    >>> parse_number("inf", where="line 2 optimal length")
    Traceback (most recent call last):
    ...
    planner.errors.FieldError: line 2 optimal length: must be a finite number, got Infinity
    """
    try:
        value: Any = int(text) if integer else float(text)
    except ValueError:
        value = text  # not a number at all: check_number rejects it with the field's requirement
    return check_number(value, where=where, source=source, minimum=minimum, maximum=maximum, integer=integer,
                        exclusive_minimum=exclusive_minimum)


def shown(value: Any) -> str:
    """A value as it would be written in a JSON file (its repr() where JSON cannot hold it).

    >>> shown("6"), shown(True), shown(None), shown(-0.1), shown(float("inf")), shown(object)
    ('"6"', 'true', 'null', '-0.1', 'Infinity', "<class 'object'>")
    """
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _limits(minimum: float | None, maximum: float | None, exclusive_minimum: bool) -> str:
    """' >= 0', ' > 0', ' <= 1', ' from 0 to 16', ' > 0 and <= 1', or '' without limits."""
    low = None if minimum is None else f"{'>' if exclusive_minimum else '>='} {minimum:g}"
    if maximum is None:
        return "" if low is None else f" {low}"
    if low is None:
        return f" <= {maximum:g}"
    return f" {low} and <= {maximum:g}" if exclusive_minimum else f" from {minimum:g} to {maximum:g}"


def _fail(source: str | None, where: str, need: str, value: Any) -> None:
    problem = f"{need}, got {shown(value)}"
    raise FieldError(where, problem) if source is None else WorldError(source, where, problem)
