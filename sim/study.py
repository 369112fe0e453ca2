"""Sweep studies: the study file (YAML or JSON) as frozen dataclasses, validated like a world, and its grid of cells.

A study names worlds (files, globs, or generated warehouse fleets), algorithms, executions, faults, seeds and
simulator overrides; the grid is their product, and each point is a :class:`Cell`, one plan-and-simulate run
with a stable id built from its parameters. Every problem raises :class:`StudyError` naming the study file
and the field, e.g. ``studies/x.yaml: algorithms[1]: must be one of vg, ca, oca, got 'dijkstra'``.

>>> study = study_from_dict({"name": "t", "worlds": [{"scenario": "warehouse", "robots": [2], "seeds": [0]}],
...                          "algorithms": ["vg", "oca"], "seeds": [0, 1]}, source="t.yaml")
>>> [c.id for c in grid(study)]
['warehouse-2-seed0__oca__adg__none__seed0', 'warehouse-2-seed0__oca__adg__none__seed1', \
'warehouse-2-seed0__vg__adg__none__seed0', 'warehouse-2-seed0__vg__adg__none__seed1']
>>> study_from_dict({"name": "t", "worlds": [], "algorithm": ["vg"]}, source="t.yaml")
Traceback (most recent call last):
...
sim.study.StudyError: t.yaml: (top level): unknown field 'algorithm' (allowed: name, worlds, algorithms, \
executions, faults, seeds, sim, video)
"""

from __future__ import annotations

import glob
import hashlib
import itertools
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from planner import load_world
from planner.errors import WorldError
from planner.world import ALGORITHMS, World
from sim.config import EXECUTION_MODES, sim_config_from_dict
from sim.faults import check_robots, parse_fault

#: Top-level keys of a study file; anything else is a typo and is rejected.
STUDY_KEYS = ("name", "worlds", "algorithms", "executions", "faults", "seeds", "sim", "video")
#: Keys of a generated-fleet entry of ``worlds``.
FLEET_KEYS = ("scenario", "robots", "seeds")
#: Scenario generators a fleet entry may name (planner.scenarios).
SCENARIOS = ("warehouse",)
#: Study defaults (the README's table is written from these).
DEFAULT_ALGORITHMS = ("oca",)
DEFAULT_EXECUTIONS = ("adg",)
DEFAULT_FAULTS = ("none",)
DEFAULT_SEEDS = (0,)
#: The execution mode a world gets when its sim section says nothing (not written into the world).
DEFAULT_EXECUTION = "adg"
#: sim keys a study sets through its own keys, never through the sim overrides.
RESERVED_SIM_KEYS = ("execution", "faults")
#: Files a study may be written in.
STUDY_SUFFIXES = (".yaml", ".yml", ".json")
#: Separator of the parts of a cell id.
ID_SEPARATOR = "__"


class StudyError(WorldError):
    """A study file is unusable: names the file, the field and the problem (exit code 2)."""


@dataclass(frozen=True)
class WorldSource:
    """Where a cell's world comes from: a world file, or a generated warehouse fleet (robots, seed)."""

    name: str
    """The world's name: its file's ``name`` field (or stem), or the generator's ``warehouse-N-seedS``."""
    path: str | None = None
    """World file (absolute), or None for a generated fleet."""
    scenario: str | None = None
    robots: int = 0
    """Fleet size: robots in the file, or robots to generate."""
    seed: int | None = None
    """Generator seed of a generated fleet."""

    @property
    def family(self) -> str:
        """The series a fleet-size chart joins this world to: the scenario of a generated fleet, else the
        world's name less a trailing fleet size and seed (family_of)."""
        return self.scenario if self.scenario else family_of(self.name)

    def load(self) -> World:
        """The validated World (loaded again, or generated again with the same seed)."""
        if self.path is not None:
            return load_world(self.path)
        from planner.scenarios import warehouse  # the one scenario generator (cv2 and the map reader on import)

        return warehouse(self.robots, seed=int(self.seed or 0))


@dataclass(frozen=True)
class FaultSet:
    """One value of the study's ``faults``: none, N random stalls, or explicit fault strings."""

    label: str
    """As written in the study and in results.csv: ``none``, ``random:N`` or the specs joined by ``+``."""
    random: int = 0
    """Random stalls drawn per cell (sim.faults.random_stalls, seeded with the cell's seed)."""
    specs: tuple[str, ...] = ()
    """Explicit fault strings ROBOT:KIND:START_S:DURATION_S[:VALUE]."""

    @property
    def slug(self) -> str:
        """The cell-id part: ``none``, ``randomN``, or ``faults-`` and 8 hex digits of the specs' SHA-1.

        >>> FaultSet("none").slug, FaultSet("random:3", random=3).slug
        ('none', 'random3')
        >>> FaultSet("r1:stall:4:5", specs=("r1:stall:4:5",)).slug
        'faults-62ea10dd'
        """
        if self.random:
            return f"random{self.random}"
        if self.specs:
            return "faults-" + hashlib.sha1("+".join(self.specs).encode()).hexdigest()[:8]
        return "none"


@dataclass(frozen=True)
class Study:
    """A validated study file."""

    name: str
    source: str
    """The study file, used in messages."""
    worlds: tuple[WorldSource, ...]
    algorithms: tuple[str, ...] = DEFAULT_ALGORITHMS
    executions: tuple[str, ...] = DEFAULT_EXECUTIONS
    faults: tuple[FaultSet, ...] = (FaultSet("none"),)
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    sim: Mapping[str, Any] = field(default_factory=dict)
    """Overrides for every world's sim section (validated by sim.config)."""
    video: bool | str = False


@dataclass(frozen=True)
class Cell:
    """One plan-and-simulate run of the grid."""

    world: WorldSource
    algorithm: str
    execution: str
    faults: FaultSet
    seed: int
    sim: tuple[tuple[str, Any], ...] = ()
    """The study's sim overrides, as sorted (key, value) pairs."""
    video: bool = False
    """Render this cell's video (the first cell of its world x algorithm when the study says video: first)."""

    @property
    def id(self) -> str:
        """``<world>__<algorithm>__<execution>__<faults slug>__seed<seed>``, characters outside [A-Za-z0-9._-]
        replaced by ``_``: stable across runs, backends and machines, and a folder name."""
        parts = (self.world.name, self.algorithm, self.execution, self.faults.slug, f"seed{self.seed}")
        return ID_SEPARATOR.join(re.sub(r"[^A-Za-z0-9._-]", "_", p) for p in parts)

    def parameters(self) -> dict[str, Any]:
        """The cell's parameters as metrics.json records them; a rerun skips a cell only when they match."""
        return {"cell": self.id, "world": self.world.name, "family": self.world.family,
                "world_file": self.world.path, "scenario": self.world.scenario, "world_seed": self.world.seed,
                "algorithm": self.algorithm, "execution": self.execution, "faults": self.faults.label,
                "seed": self.seed, "robots": self.world.robots, "sim": dict(self.sim)}


def family_of(world: str) -> str:
    """A world name less a trailing fleet size and seed.

    >>> family_of("warehouse-20-seed3"), family_of("mapf-warehouse-10"), family_of("paper")
    ('warehouse', 'mapf-warehouse', 'paper')
    """
    return re.sub(r"(-\d+)?(-seed\d+)?$", "", world) or world


def grid(study: Study) -> list[Cell]:
    """Every cell of the study (worlds x algorithms x executions x faults x seeds), ordered by cell id."""
    overrides = tuple(sorted(study.sim.items()))
    cells = [Cell(w, a, e, f, s, overrides) for w, a, e, f, s in itertools.product(
        study.worlds, study.algorithms, study.executions, study.faults, study.seeds)]
    cells.sort(key=lambda c: c.id)
    seen: dict[str, Cell] = {}
    for cell in cells:
        if cell.id in seen:
            raise StudyError(study.source, "worlds", f"two cells share the id {cell.id!r}: rename a world")
        seen[cell.id] = cell
    if study.video == "first":
        firsts: set[tuple[str, str]] = set()
        for k, cell in enumerate(cells):
            key = (cell.world.name, cell.algorithm)
            if key not in firsts:
                firsts.add(key)
                cells[k] = replace(cell, video=True)
    return cells


# ----------------------------------------------------------------------------------------------------------------
# Reading and validation


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (YAML or JSON); raises StudyError. World files load (and are validated)
    here, so a bad world stops the sweep before any cell runs; relative paths are taken from the study's folder."""
    source = str(path)
    path = Path(path)
    if path.suffix.lower() not in STUDY_SUFFIXES:
        raise StudyError(source, "", f"a study is a {', '.join(STUDY_SUFFIXES)} file")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StudyError(source, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(source, "", f"cannot read file: {exc}") from None
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise StudyError(source, "", f"not valid JSON: line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    else:
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f": line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
            raise StudyError(source, "", f"not valid YAML{where}: {getattr(exc, 'problem', None) or exc}") from None
    return study_from_dict(data, source=source, base=path.parent, default_name=path.stem)


def study_from_dict(data: Any, *, source: str = "<memory>", base: str | Path = ".",
                    default_name: str = "study") -> Study:
    """A Study from parsed YAML/JSON, checking every field; world files resolve against base."""
    if not isinstance(data, dict):
        raise StudyError(source, "", f"the top level must be a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - set(STUDY_KEYS))
    if unknown:
        raise StudyError(source, "(top level)", f"unknown field {unknown[0]!r} (allowed: {', '.join(STUDY_KEYS)})")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise StudyError(source, "name", f"must be a non-empty string, got {name!r}")
    if "worlds" not in data:
        raise StudyError(source, "worlds", "missing")
    algorithms = _choices(source, "algorithms", data.get("algorithms", list(DEFAULT_ALGORITHMS)), ALGORITHMS)
    executions = _choices(source, "executions", data.get("executions", list(DEFAULT_EXECUTIONS)), EXECUTION_MODES)
    seeds = _integers(source, "seeds", data.get("seeds", list(DEFAULT_SEEDS)), minimum=0)
    sim = _sim_overrides(source, data.get("sim", {}))
    video = data.get("video", False)
    if video is not False and video != "first":
        raise StudyError(source, "video", f"must be false or first, got {video!r}")
    worlds = _worlds(source, data["worlds"], Path(base))
    faults = _faults(source, data.get("faults", list(DEFAULT_FAULTS)), worlds)
    study = Study(name=name, source=source, worlds=worlds, algorithms=algorithms, executions=executions,
                  faults=faults, seeds=seeds, sim=sim, video=video)
    grid(study)  # distinct cell ids
    return study


def _list(source: str, where: str, value: Any) -> list:
    if not isinstance(value, list) or not value:
        raise StudyError(source, where, f"must be a non-empty list, got {value!r}")
    return value


def _unique(source: str, where: str, values: Sequence[Any]) -> None:
    for k, v in enumerate(values):
        if v in values[:k]:
            raise StudyError(source, f"{where}[{k}]", f"{v!r} is listed twice")


def _choices(source: str, where: str, value: Any, allowed: Sequence[str]) -> tuple[str, ...]:
    items = _list(source, where, value)
    for k, item in enumerate(items):
        if item not in allowed or not isinstance(item, str):
            raise StudyError(source, f"{where}[{k}]", f"must be one of {', '.join(allowed)}, got {item!r}")
    _unique(source, where, items)
    return tuple(items)


def _integers(source: str, where: str, value: Any, *, minimum: int) -> tuple[int, ...]:
    items = _list(source, where, value)
    for k, item in enumerate(items):
        if isinstance(item, bool) or not isinstance(item, int) or item < minimum:
            raise StudyError(source, f"{where}[{k}]", f"must be an integer >= {minimum}, got {item!r}")
    _unique(source, where, items)
    return tuple(items)


def _sim_overrides(source: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise StudyError(source, "sim", f"must be a mapping of sim fields, got {value!r}")
    for key in RESERVED_SIM_KEYS:
        if key in value:
            study_key = "faults" if key == "faults" else "executions"
            raise StudyError(source, f"sim.{key}", f"set it with the study's {study_key} key")
    try:
        sim_config_from_dict(value, source=source)
    except WorldError as exc:
        raise StudyError(source, exc.where, exc.problem) from None
    return dict(value)


def _worlds(source: str, value: Any, base: Path) -> tuple[WorldSource, ...]:
    items = _list(source, "worlds", value)
    worlds: list[WorldSource] = []
    for k, item in enumerate(items):
        where = f"worlds[{k}]"
        if isinstance(item, str):
            worlds.extend(_world_files(source, where, item, base))
        elif isinstance(item, dict):
            worlds.extend(_fleets(source, where, item))
        else:
            raise StudyError(source, where, f"must be a world file, a glob or a generated fleet, got {item!r}")
    names = [w.name for w in worlds]
    for k, name in enumerate(names):
        if name in names[:k]:
            raise StudyError(source, "worlds", f"two worlds are named {name!r} (cell ids need distinct names)")
    return tuple(worlds)


def _world_files(source: str, where: str, pattern: str, base: Path) -> list[WorldSource]:
    full = pattern if Path(pattern).is_absolute() else str(base / pattern)
    if glob.has_magic(pattern):
        paths = sorted(glob.glob(full))
        if not paths:
            raise StudyError(source, where, f"{pattern!r} matches no file")
    else:
        paths = [full]
    out = []
    for p in paths:
        if not Path(p).is_file():
            raise StudyError(source, where, f"{p}: world file not found")
        try:
            world = load_world(p)
        except WorldError as exc:
            raise StudyError(source, where, str(exc)) from None
        out.append(WorldSource(name=world.name, path=str(Path(p).resolve()), robots=len(world.robots)))
    return out


def _fleets(source: str, where: str, item: dict) -> list[WorldSource]:
    unknown = sorted(set(item) - set(FLEET_KEYS))
    if unknown:
        raise StudyError(source, where, f"unknown field {unknown[0]!r} (allowed: {', '.join(FLEET_KEYS)})")
    scenario = item.get("scenario")
    if scenario not in SCENARIOS:
        raise StudyError(source, f"{where}.scenario", f"must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
    if "robots" not in item:
        raise StudyError(source, f"{where}.robots", "missing")
    sizes = _integers(source, f"{where}.robots", item["robots"], minimum=1)
    seeds = _integers(source, f"{where}.seeds", item.get("seeds", [0]), minimum=0)
    out = []
    for n, s in itertools.product(sizes, seeds):
        ws = WorldSource(name=f"{scenario}-{n}-seed{s}", scenario=scenario, robots=n, seed=s)
        try:
            ws.load()  # the generator validates the fleet (e.g. too many robots for the hall)
        except WorldError as exc:
            raise StudyError(source, where, str(exc)) from None
        out.append(ws)
    return out


def _faults(source: str, value: Any, worlds: Sequence[WorldSource]) -> tuple[FaultSet, ...]:
    items = _list(source, "faults", value)
    sets: list[FaultSet] = []
    for k, item in enumerate(items):
        where = f"faults[{k}]"
        if item == "none":
            sets.append(FaultSet("none"))
            continue
        if isinstance(item, str) and item.startswith("random:"):
            count = item.partition(":")[2]
            if not count.isdigit() or int(count) < 1:
                raise StudyError(source, where, f"random:N needs an integer N >= 1, got {item!r}")
            sets.append(FaultSet(f"random:{int(count)}", random=int(count)))
            continue
        specs = [item] if isinstance(item, str) else item
        if not isinstance(specs, list) or not specs or not all(isinstance(s, str) for s in specs):
            raise StudyError(source, where, "must be none, random:N, a fault string ROBOT:KIND:START_S:DURATION_S"
                                            f"[:VALUE] or a list of them, got {item!r}")
        try:
            parsed = [parse_fault(s) for s in specs]
        except ValueError as exc:
            raise StudyError(source, where, str(exc)) from None
        for w in worlds:
            try:
                check_robots(parsed, [r.id for r in w.load().robots], source=source, where=where)
            except WorldError as exc:
                raise StudyError(source, exc.where, f"{exc.problem} in world {w.name!r}") from None
        sets.append(FaultSet("+".join(specs), specs=tuple(specs)))
    _unique(source, "faults", [f.label for f in sets])
    return tuple(sets)
