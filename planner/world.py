"""World model: frozen dataclasses for bounds, obstacles, robots and settings, loaded from JSON and validated."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import shapely
from shapely.geometry import Point, Polygon
from shapely.validation import explain_validity

from planner.errors import FieldError, WorldError
from planner.geometry import ConfigurationSpace
from planner.validation import check_number

Point2 = tuple[float, float]

ALGORITHMS = ("vg", "ca", "oca")

#: Top-level keys a world file may hold. Everything else is a typo and is rejected.
WORLD_KEYS = (
    "name", "description", "source", "bounds", "obstacles", "robots", "robot", "planner", "schedule", "sim",
)
OBSTACLE_KEYS = ("id", "polygon", "box")
ROBOT_TASK_KEYS = ("id", "start", "goal", "start_heading")
BOX_KEYS = ("center", "size", "yaw")

#: Distances below this [m] count as touching when validating (absorbs float noise of a grown boundary).
VALIDATION_TOLERANCE = 1e-7


#: The radius [m] the default robot sizes are given for; other sizes scale with radius / REFERENCE_RADIUS.
REFERENCE_RADIUS = 0.3


@dataclass(frozen=True)
class RobotModel:
    """The differential-drive robot shared by the fleet; the planner uses radius, speed limits and the tracking
    margin. Sizes not given follow the radius (a 0.3 m robot gets the defaults below)."""

    radius: float = 0.3
    """Footprint radius [m]: obstacles are grown by it (configuration space)."""
    max_speed: float = 1.0
    """Top linear speed [m/s]."""
    max_acceleration: float = 1.0
    """Linear acceleration and deceleration limit [m/s^2]."""
    max_angular_speed: float = 2.0
    """Top yaw rate when turning in place [rad/s]."""
    max_angular_acceleration: float = 4.0
    """Yaw acceleration limit [rad/s^2]."""
    wheel_radius: float | None = None
    """Radius of each driven wheel [m]; None: 0.06 m x radius / 0.3 m."""
    track_width: float | None = None
    """Distance between the two driven wheels' contact points [m]; None: 0.4 m x radius / 0.3 m."""
    mass: float | None = None
    """Total mass of the robot [kg]; None: 12 kg x (radius / 0.3 m)^2 (the footprint's area)."""
    height: float | None = None
    """Chassis top height above the ground [m]; None: 0.25 m, or 2.5 wheel radii for a larger wheel."""
    max_wheel_torque: float | None = None
    """Torque limit of each wheel motor [N m]; None: 4 N m x (radius / 0.3 m)^3 (mass times wheel radius)."""
    tracking_margin: float = 0.05
    """Clearance [m] beyond the radius that plans handed to the simulator keep from obstacles and walls (OCA and
    every fleet correction): pure pursuit tracks a path to within 0.037 m in physics (the largest cross-track
    error measured on the shipped worlds), so a path at the bare radius grazes obstacles. VG and CA asked for
    explicitly still plan at the bare radius, as the paper does."""

    def __post_init__(self) -> None:
        check_number(self.radius, where="radius", minimum=0, exclusive_minimum=True)
        scale = self.radius / REFERENCE_RADIUS
        derived = {"wheel_radius": 0.06 * scale, "track_width": 0.4 * scale, "mass": 12.0 * scale ** 2,
                   "max_wheel_torque": 4.0 * scale ** 3}
        for name, value in derived.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        if self.height is None:
            wheel = check_number(self.wheel_radius, where="wheel_radius", minimum=0, exclusive_minimum=True)
            object.__setattr__(self, "height", max(0.25, 2.5 * wheel))
        for f in fields(self):
            if f.name != "tracking_margin":
                check_number(getattr(self, f.name), where=f.name, minimum=0, exclusive_minimum=True)
        check_number(self.tracking_margin, where="tracking_margin", minimum=0)
        if self.track_width >= 2 * self.radius:
            raise FieldError("track_width", f"{self.track_width} m must be less than the footprint diameter "
                                            f"{2 * self.radius} m")
        if self.wheel_radius >= self.height:
            raise FieldError("wheel_radius", f"{self.wheel_radius} m must be less than the height {self.height} m")

    @property
    def max_wheel_speed(self) -> float:
        """Wheel angular speed [rad/s] that gives max_speed on a straight line."""
        return self.max_speed / self.wheel_radius


@dataclass(frozen=True)
class PlannerSettings:
    """Which planner runs and its distances."""

    algorithm: str = "oca"
    """One of vg, ca, oca."""
    delta: float = 0.1
    """CA safe distance of Eq. (1) [m]: waypoints sit this far beyond the obstacle's extreme vertex."""
    safety_distance: float = 0.2
    """OCA D_s [m]: obstacles are inflated by it on top of the robot radius."""
    adaptive_safety_distance: bool = False
    """Where no path keeps the full D_s, use the largest safety distance that still admits one."""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise FieldError("algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        for name in ("delta", "safety_distance"):
            check_number(getattr(self, name), where=name, minimum=0)
        if not isinstance(self.adaptive_safety_distance, bool):
            raise FieldError("adaptive_safety_distance",
                             f"must be true or false, got {self.adaptive_safety_distance!r}")


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle: a simple polygon (convex or concave, no holes), vertices in metres."""

    id: str
    vertices: tuple[Point2, ...]

    @property
    def polygon(self) -> Polygon:
        return Polygon(self.vertices)


@dataclass(frozen=True)
class RobotTask:
    """One robot of the fleet: where it starts, its heading there [rad], and where it must go."""

    id: str
    start: Point2
    goal: Point2
    start_heading: float | None = None
    """Initial yaw [rad]; None means facing its first path segment."""


@dataclass(frozen=True)
class World:
    """A validated world: everything the planners and the simulator read."""

    name: str
    bounds: tuple[float, float, float, float]
    obstacles: tuple[Obstacle, ...]
    robots: tuple[RobotTask, ...]
    robot: RobotModel = field(default_factory=RobotModel)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    schedule: Mapping[str, Any] = field(default_factory=dict)
    """Raw settings of the fleet scheduler, validated by planner.fleet.schedule."""
    sim: Mapping[str, Any] = field(default_factory=dict)
    """Raw settings of the simulator, validated by sim.config (planner/ never reads them)."""
    source: str = "<memory>"
    """Where the world came from (file path), used in messages."""

    def obstacle_polygons(self) -> list[Polygon]:
        return [o.polygon for o in self.obstacles]

    def with_planner(self, **changes: Any) -> World:
        """A copy with some planner settings replaced (e.g. algorithm)."""
        return replace(self, planner=replace(self.planner, **changes))

    def to_dict(self) -> dict[str, Any]:
        """The world as JSON-ready data, defaults filled in (the inverse of world_from_dict)."""
        data: dict[str, Any] = {
            "name": self.name,
            "bounds": list(self.bounds),
            "obstacles": [{"id": o.id, "polygon": [list(v) for v in o.vertices]} for o in self.obstacles],
            "robots": [],
            "robot": settings_dict(self.robot),
            "planner": settings_dict(self.planner),
        }
        for r in self.robots:
            entry: dict[str, Any] = {"id": r.id, "start": list(r.start), "goal": list(r.goal)}
            if r.start_heading is not None:
                entry["start_heading"] = r.start_heading
            data["robots"].append(entry)
        if self.schedule:
            data["schedule"] = dict(self.schedule)
        if self.sim:
            data["sim"] = dict(self.sim)
        return data


def settings_dict(settings: Any) -> dict[str, Any]:
    """A frozen settings dataclass as a plain dict (field order kept)."""
    return {f.name: getattr(settings, f.name) for f in fields(settings)}


# ----------------------------------------------------------------------------------------------------------------
# Loading and validation


def read_world(path: str | Path) -> World:
    """Read and validate a world JSON file; raises WorldError. (planner.load_world also reads map files.)"""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise WorldError(source, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(source, "", f"cannot read file: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise WorldError(source, "", f"not valid JSON: line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    return world_from_dict(data, source=source, default_name=Path(path).stem)


def world_from_dict(data: Any, *, source: str = "<memory>", default_name: str = "world") -> World:
    """Build a World from parsed JSON, checking every field, then the geometry, then reachability."""
    if not isinstance(data, dict):
        raise WorldError(source, "", f"the top level must be a JSON object, got {type(data).__name__}")
    _reject_unknown(source, "", data, WORLD_KEYS)
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise WorldError(source, "name", "must be a non-empty string")

    bounds = _parse_bounds(source, _require(source, "", data, "bounds"))
    robot = _parse_settings(source, "robot", data.get("robot", {}), RobotModel)
    planner_settings = _parse_settings(source, "planner", data.get("planner", {}), PlannerSettings)
    schedule = data.get("schedule", {})
    if not isinstance(schedule, dict):
        raise WorldError(source, "schedule", "must be an object")
    sim_settings = data.get("sim", {})
    if not isinstance(sim_settings, dict):
        raise WorldError(source, "sim", "must be an object")

    raw_obstacles = _require(source, "", data, "obstacles")
    if not isinstance(raw_obstacles, list):
        raise WorldError(source, "obstacles", "must be a list")
    obstacles = tuple(_parse_obstacle(source, i, o) for i, o in enumerate(raw_obstacles))
    _check_unique(source, "obstacles", [o.id for o in obstacles])

    raw_robots = _require(source, "", data, "robots")
    if not isinstance(raw_robots, list) or not raw_robots:
        raise WorldError(source, "robots", "must be a non-empty list")
    robots = tuple(_parse_robot(source, i, r) for i, r in enumerate(raw_robots))
    _check_unique(source, "robots", [r.id for r in robots])

    world = World(
        name=name, bounds=bounds, obstacles=obstacles, robots=robots, robot=robot,
        planner=planner_settings, schedule=schedule, sim=sim_settings, source=source,
    )
    validate_geometry(world)
    return world


def validate_geometry(world: World) -> None:
    """Check starts and goals against bounds, obstacles and each other, and that every goal is reachable."""
    source, radius = world.source, world.robot.radius
    xmin, ymin, xmax, ymax = world.bounds
    if min(xmax - xmin, ymax - ymin) <= 2 * radius:
        raise WorldError(source, "bounds", f"the area is narrower than the robot diameter {2 * radius:g} m")
    polygons = world.obstacle_polygons()
    tree = shapely.STRtree(polygons)
    for i, task in enumerate(world.robots):
        for key in ("start", "goal"):
            where = f"robots[{i}] (id '{task.id}').{key}"
            x, y = getattr(task, key)
            wall = min(x - xmin, xmax - x, y - ymin, ymax - y)
            if wall < 0:
                raise WorldError(source, where, f"[{x:g}, {y:g}] is outside the bounds {list(world.bounds)}")
            if wall < radius - VALIDATION_TOLERANCE:
                raise WorldError(source, where, f"[{x:g}, {y:g}] is {wall:.3f} m from the wall, "
                                                f"closer than the robot radius {radius:g} m")
            point = Point(x, y)
            near = tree.query(point, predicate="dwithin", distance=radius - VALIDATION_TOLERANCE)
            for k in near:
                obstacle = world.obstacles[int(k)]
                gap = point.distance(polygons[int(k)])
                if polygons[int(k)].covers(point):
                    raise WorldError(source, where, f"[{x:g}, {y:g}] is inside obstacle '{obstacle.id}'")
                raise WorldError(source, where, f"[{x:g}, {y:g}] is {gap:.3f} m from obstacle '{obstacle.id}', "
                                                f"closer than the robot radius {radius:g} m")
    for key in ("start", "goal"):
        for i, a in enumerate(world.robots):
            for b in world.robots[i + 1:]:
                gap = math.dist(getattr(a, key), getattr(b, key))
                if gap < 2 * radius - VALIDATION_TOLERANCE:
                    verb = "start" if key == "start" else "end"
                    raise WorldError(source, f"robots (ids '{a.id}' and '{b.id}').{key}",
                                     f"the two robots {verb} {gap:.3f} m apart, closer than a body "
                                     f"(2 x radius = {2 * radius:g} m): they overlap")
    cspace = ConfigurationSpace.build(world.bounds, polygons, radius)
    for i, task in enumerate(world.robots):
        if not cspace.connected(task.start, task.goal):
            raise WorldError(source, f"robots[{i}] (id '{task.id}').goal",
                             f"{list(task.goal)} cannot be reached from the start {list(task.start)}: "
                             f"no gap wide enough for a robot of radius {radius:g} m")


def _require(source: str, where: str, data: dict, key: str) -> Any:
    if key not in data:
        raise WorldError(source, f"{where}.{key}" if where else key, "missing")
    return data[key]


def _reject_unknown(source: str, where: str, data: dict, allowed: Sequence[str]) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise WorldError(source, where or "(top level)",
                         f"unknown field {unknown[0]!r} (allowed: {', '.join(allowed)})")


def _point(source: str, where: str, value: Any) -> Point2:
    if not isinstance(value, list) or len(value) != 2:
        raise WorldError(source, where, f"must be [x, y], got {json.dumps(value)}")
    x, y = (check_number(v, where=f"{where}[{i}]", source=source) for i, v in enumerate(value))
    return (x, y)


def _parse_bounds(source: str, value: Any) -> tuple[float, float, float, float]:
    if not isinstance(value, list) or len(value) != 4:
        raise WorldError(source, "bounds", f"must be [xmin, ymin, xmax, ymax], got {json.dumps(value)}")
    xmin, ymin, xmax, ymax = (check_number(v, where=f"bounds[{i}]", source=source) for i, v in enumerate(value))
    if xmax <= xmin or ymax <= ymin:
        raise WorldError(source, "bounds", f"needs xmin < xmax and ymin < ymax, got {json.dumps(value)}")
    return (xmin, ymin, xmax, ymax)


def _parse_settings(source: str, section: str, value: Any, cls: type) -> Any:
    if not isinstance(value, dict):
        raise WorldError(source, section, "must be an object")
    names = [f.name for f in fields(cls)]
    _reject_unknown(source, section, value, names)
    try:
        return cls(**value)
    except FieldError as exc:
        raise exc.in_file(source, section) from None


def _entry(source: str, where: str, value: Any, keys: Sequence[str]) -> tuple[str, str]:
    """Check one entry of the obstacles or robots list: an object of known keys with an id.

    Returns the id and the entry's path with it ("robots[1] (id 'r2')"), which every later message uses.
    """
    if not isinstance(value, dict):
        raise WorldError(source, where, "must be an object")
    _reject_unknown(source, where, value, keys)
    ident = value.get("id")
    if not isinstance(ident, (str, int)) or isinstance(ident, bool) or ident == "":
        raise WorldError(source, f"{where}.id", "missing" if ident is None else "must be a non-empty string")
    return str(ident), f"{where} (id '{ident}')"


def _parse_obstacle(source: str, index: int, value: Any) -> Obstacle:
    oid, where = _entry(source, f"obstacles[{index}]", value, OBSTACLE_KEYS)
    if ("polygon" in value) == ("box" in value):
        raise WorldError(source, where, "needs exactly one of 'polygon' or 'box'")
    if "box" in value:
        vertices = _box_vertices(source, f"{where}.box", value["box"])
    else:
        raw = value["polygon"]
        if not isinstance(raw, list) or len(raw) < 3:
            raise WorldError(source, f"{where}.polygon", "must be a list of at least 3 [x, y] vertices")
        vertices = [_point(source, f"{where}.polygon[{k}]", v) for k, v in enumerate(raw)]
        if len(vertices) > 3 and vertices[0] == vertices[-1]:
            vertices = vertices[:-1]  # a closed ring written out; drop the repeated vertex
    polygon = Polygon(vertices)
    if not polygon.is_valid:
        raise WorldError(source, f"{where}.polygon", f"is not a simple polygon: {explain_validity(polygon)}")
    if polygon.area <= 0:
        raise WorldError(source, f"{where}.polygon", "has zero area")
    return Obstacle(id=oid, vertices=tuple(vertices))


def _box_vertices(source: str, where: str, value: Any) -> list[Point2]:
    """Corners of a box given as centre, size and yaw [rad], counter-clockwise."""
    if not isinstance(value, dict):
        raise WorldError(source, where, "must be an object with center, size and optional yaw")
    _reject_unknown(source, where, value, BOX_KEYS)
    cx, cy = _point(source, f"{where}.center", _require(source, where, value, "center"))
    size = _require(source, where, value, "size")
    w, h = _point(source, f"{where}.size", size)
    for i, side in enumerate(size):  # checked as written, so the message shows the file's number
        check_number(side, where=f"{where}.size[{i}]", source=source, minimum=0, exclusive_minimum=True)
    yaw = check_number(value.get("yaw", 0.0), where=f"{where}.yaw", source=source)
    c, s = math.cos(yaw), math.sin(yaw)
    corners = [(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)]
    return [(cx + c * dx - s * dy, cy + s * dx + c * dy) for dx, dy in corners]


def _parse_robot(source: str, index: int, value: Any) -> RobotTask:
    rid, where = _entry(source, f"robots[{index}]", value, ROBOT_TASK_KEYS)
    start = _point(source, f"{where}.start", _require(source, where, value, "start"))
    goal = _point(source, f"{where}.goal", _require(source, where, value, "goal"))
    heading = check_number(value.get("start_heading"), where=f"{where}.start_heading", source=source,
                           allow_none=True)
    return RobotTask(id=rid, start=start, goal=goal, start_heading=heading)


def _check_unique(source: str, where: str, ids: list[str]) -> None:
    seen: set[str] = set()
    for i, ident in enumerate(ids):
        if ident in seen:
            raise WorldError(source, f"{where}[{i}].id", f"duplicate id '{ident}'")
        seen.add(ident)
