"""planner.validation: one number check for every settings block and file reader, one message per problem."""

from __future__ import annotations

import math

import pytest

from planner.errors import FieldError, WorldError
from planner.validation import check_number, parse_number


@pytest.mark.parametrize(("value", "rules", "problem"), [
    ("6", {}, 'must be a finite number, got "6"'),
    (True, {}, "must be a finite number, got true"),
    (False, {"integer": True}, "must be an integer, got false"),
    (None, {}, "must be a finite number, got null"),
    ([1, 2], {}, "must be a finite number, got [1, 2]"),
    (math.nan, {}, "must be a finite number, got NaN"),
    (-math.inf, {"minimum": 0}, "must be a finite number, got -Infinity"),
    ("x", {"minimum": 0, "allow_none": True}, 'must be a finite number or null, got "x"'),
    (-0.1, {"minimum": 0}, "must be >= 0, got -0.1"),
    (0, {"minimum": 0, "exclusive_minimum": True}, "must be > 0, got 0"),
    (2, {"maximum": 1}, "must be <= 1, got 2"),
    (4, {"minimum": 0, "maximum": math.pi}, "must be from 0 to 3.14159, got 4"),
    (1e-7, {"minimum": 1e-6, "maximum": 1.0}, "must be from 1e-06 to 1, got 1e-07"),
    (0, {"minimum": 0, "maximum": 1, "exclusive_minimum": True}, "must be > 0 and <= 1, got 0"),
    (2.0, {"integer": True, "minimum": 0, "maximum": 16}, "must be an integer from 0 to 16, got 2.0"),
    (17, {"integer": True, "minimum": 0, "maximum": 16}, "must be an integer from 0 to 16, got 17"),
    (0, {"integer": True, "minimum": 0, "exclusive_minimum": True}, "must be an integer > 0, got 0"),
    (2.5, {"integer": True, "minimum": 1, "allow_none": True}, "must be an integer >= 1 or null, got 2.5"),
])
def test_each_problem_has_one_message(value, rules, problem):
    with pytest.raises(FieldError) as info:
        check_number(value, where="f", **rules)
    assert (info.value.where, info.value.problem, str(info.value)) == ("f", problem, f"f: {problem}")
    assert isinstance(info.value, ValueError)


def test_good_values_come_back_as_float_or_int():
    assert check_number(3, where="f") == 3.0 and isinstance(check_number(3, where="f"), float)
    assert check_number(3, where="f", integer=True) == 3 and isinstance(check_number(3, where="f", integer=True), int)
    assert check_number(0, where="f", minimum=0) == 0.0
    assert check_number(math.pi, where="f", minimum=0, maximum=math.pi) == math.pi
    assert check_number(None, where="f", allow_none=True) is None


def test_a_source_makes_it_a_world_error():
    with pytest.raises(WorldError) as info:
        check_number(-1, where="schedule.margin", source="w.json", minimum=0)
    assert str(info.value) == "w.json: schedule.margin: must be >= 0, got -1"
    assert FieldError("margin", "p").in_file("w.json", "schedule").where == "schedule.margin"
    assert str(FieldError("margin", "p").in_file("w.json")) == "w.json: margin: p"


def test_parse_number_reads_text_like_int_and_float():
    assert parse_number("12", where="f", integer=True, minimum=1) == 12
    assert parse_number("0.5e1", where="f") == 5.0
    for text, rules, problem in (("1.5", {"integer": True}, 'must be an integer, got "1.5"'),
                                 ("abc", {}, 'must be a finite number, got "abc"'),
                                 ("nan", {}, "must be a finite number, got NaN"),
                                 ("0", {"integer": True, "minimum": 1}, "must be an integer >= 1, got 0")):
        with pytest.raises(WorldError) as info:
            parse_number(text, where="header width", source="m.map", **rules)
        assert str(info.value) == f"m.map: header width: {problem}"
