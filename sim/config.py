"""Simulator settings: frozen parameter dataclasses for physics, controller and video, read from a world's "sim"
section.

The world file's optional ``"sim"`` object is flat: each key is a field of exactly one of
:class:`PhysicsConfig`, :class:`ControllerConfig`, :class:`RenderConfig` or :class:`ExecutionConfig` (the
names are unique across them). Unknown keys and bad values raise ``WorldError(world.source, "sim.<field>", problem)``.

>>> cfg = sim_config_from_dict({"lookahead_distance": 0.5, "fps": 24})
>>> cfg.controller.lookahead_distance, cfg.render.fps, cfg.physics.physics_hz
(0.5, 24, 240)
>>> sim_config_from_dict({"physics_hz": 200, "control_hz": 50}).physics.steps_per_control
4
>>> sim_config_from_dict({"control_hz": 70})
Traceback (most recent call last):
...
planner.errors.WorldError: <memory>: sim.control_hz: physics_hz 240 must be a multiple of control_hz 70
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from planner.errors import FieldError, WorldError
from planner.validation import check_number
from sim.faults import Fault, check_robots, fault_from_data

#: Video views: "top" (orthographic, drawn with OpenCV from the world and the poses; the default) or "3d"
#: (the TinyRenderer camera).
VIEWS = ("top", "3d")
#: Execution modes: "adg" (the dependency graph holds robots, the default) or "open" (each on its own clock).
EXECUTION_MODES = ("adg", "open")


def _check(name: str, value: Any, *, integer: bool = False, allow_zero: bool = False) -> None:
    """value must be a positive number (an integer with integer=True; zero allowed with allow_zero=True)."""
    check_number(value, where=name, minimum=0, exclusive_minimum=not allow_zero, integer=integer)


@dataclass(frozen=True)
class PhysicsConfig:
    """The PyBullet scene, the loop rates and the pass criteria."""

    physics_hz: int = 240
    """Fixed physics step rate [Hz] (PyBullet's default time step is 1/240 s)."""
    control_hz: int = 30
    """Controller rate [Hz]; physics_hz must be a multiple of it."""
    solver_iterations: int = 10
    """Constraint solver iterations per physics step (PyBullet's default is 50; 10 is plenty for rolling robots)."""
    obstacle_height: float = 0.5
    """Height [m] of the prisms extruded from the obstacle polygons (taller than any robot)."""
    wall_height: float = 0.5
    """Height [m] of the walls on the bounds."""
    wall_thickness: float = 0.2
    """Thickness [m] of the walls, built outside the bounds so the inner faces lie exactly on them."""
    wheel_friction: float = 1.0
    """Lateral (Coulomb) friction coefficient of the driven wheels on the ground."""
    caster_friction: float = 0.0
    """Friction coefficient of the two support spheres (frictionless ball casters)."""
    start_position_noise: float = 0.0
    """Standard deviation [m] of a random offset of each start position, drawn from --seed (0: exact starts)."""
    time_limit_s: float | None = None
    """Simulated time limit [s]; None: 1.5 x the latest planned arrival + 10 s."""
    arrival_tolerance_s: float = 1.0
    """A run passes only if every vertex is reached within this many seconds [s] of its planned time."""
    vertex_tolerance: float = 0.1
    """A path vertex counts as reached within this distance [m], or when its perpendicular is crossed."""
    contact_distance: float = 0.0
    """Contact points with a signed distance at or below this [m] count as contacts (0: touching or penetrating)."""
    contact_force: float = 0.0
    """... and with a normal force at or above this [N] (0: any touch counts)."""
    contact_check_margin: float = 0.02
    """PyBullet's contact list is read on every step where some robot is within this gap [m] of an obstacle, a
    wall or another robot (footprint distance); farther apart, no contact is possible. Negative: read every step."""
    max_contact_events: int = 10
    """How many contact events metrics.json keeps in full (all are counted)."""
    adaptive_observation: bool = True
    """Read a robot's pose only at the control steps while nothing can happen to it before its next read (no
    contact, no new clearance minimum, no arrival event: sim.monitor's bound); robots near something are read
    every physics step. False: every robot on every physics step."""
    observation_speed_factor: float = 1.5
    """The adaptive observation's speed bound between two reads: this factor times the larger of the robot's
    max_speed and its speed measured at the last read [m/s]; at least 1. A read that finds a robot farther than
    the bound lets it move fails the run."""

    def __post_init__(self) -> None:
        for name in ("physics_hz", "control_hz", "solver_iterations", "max_contact_events"):
            _check(name, getattr(self, name), integer=True)
        for name in ("obstacle_height", "wall_height", "wall_thickness", "arrival_tolerance_s", "vertex_tolerance"):
            _check(name, getattr(self, name))
        for name in ("wheel_friction", "caster_friction", "start_position_noise", "contact_force"):
            _check(name, getattr(self, name), allow_zero=True)
        if self.time_limit_s is not None:
            _check("time_limit_s", self.time_limit_s)
        check_number(self.contact_check_margin, where="contact_check_margin")
        if not isinstance(self.adaptive_observation, bool):
            raise FieldError("adaptive_observation", f"must be true or false, got {self.adaptive_observation!r}")
        check_number(self.observation_speed_factor, where="observation_speed_factor", minimum=1.0)
        check_number(self.contact_distance, where="contact_distance")
        if self.physics_hz % self.control_hz:
            raise FieldError("control_hz",
                               f"physics_hz {self.physics_hz} must be a multiple of control_hz {self.control_hz}")

    @property
    def dt(self) -> float:
        """Physics time step [s]."""
        return 1.0 / self.physics_hz

    @property
    def steps_per_control(self) -> int:
        """Physics steps between two controller updates."""
        return self.physics_hz // self.control_hz


@dataclass(frozen=True)
class ControllerConfig:
    """Pure pursuit with schedule keeping; names as in MATLAB's controllerPurePursuit where they exist."""

    lookahead_distance: float = 0.35
    """Pure pursuit look-ahead distance along the path [m]."""
    desired_linear_velocity: float | None = None
    """Cruise speed [m/s]; None: the robot's max_speed (the planner's schedule assumes it)."""
    max_angular_velocity: float | None = None
    """Yaw-rate limit [rad/s]; None: the robot's max_angular_speed."""
    rotate_in_place_angle: float = 0.5
    """Heading error [rad] above which the robot stops and turns on the spot toward the path."""
    corner_angle: float = 0.35
    """Path corners turning more than this [rad] are driven to, and turned on the spot (no corner cutting)."""
    min_turning_radius: float = 0.5
    """Curvature regulation: below this pursuit-arc radius [m] speed is scaled by radius / min_turning_radius."""
    min_speed: float = 0.05
    """Crawl speed [m/s] kept while approaching a stop point or the goal, so the robot really gets there."""
    heading_gain: float = 4.0
    """Proportional gain [1/s] of the in-place turn on the heading error."""
    schedule_horizon: float = 0.25
    """Schedule keeping [s]: the robot drives to be where the plan will be this far ahead (small: tight tracking)."""
    goal_tolerance: float = 0.05
    """A stop point (corner, wait, goal) overshot by the robot counts as reached within this distance [m];
    otherwise the robot drives to within 1 cm of it."""

    def __post_init__(self) -> None:
        for name in ("lookahead_distance", "rotate_in_place_angle", "corner_angle", "min_turning_radius",
                     "min_speed", "heading_gain", "schedule_horizon", "goal_tolerance"):
            _check(name, getattr(self, name))
        for name in ("desired_linear_velocity", "max_angular_velocity"):
            if getattr(self, name) is not None:
                _check(name, getattr(self, name))
        if self.rotate_in_place_angle >= math.pi:
            raise FieldError("rotate_in_place_angle", f"must be below pi, got {self.rotate_in_place_angle!r}")


@dataclass(frozen=True)
class RenderConfig:
    """Headless video at a fixed video rate: a top-down OpenCV drawing or TinyRenderer frames, with an overlay."""

    view: str = "top"
    """"top": orthographic top-down view drawn with OpenCV (crisp, to scale, cheap); "3d": TinyRenderer camera."""
    fps: int = 20
    """Video frame rate [frames per simulated second], independent of the physics rate."""
    width: int = 640
    """Frame width [px]."""
    height: int = 480
    """Frame height [px]."""
    camera_pitch_deg: float = -70.0
    """Camera pitch [deg] (-90 looks straight down)."""
    camera_fov_deg: float = 45.0
    """Vertical field of view [deg]."""

    def __post_init__(self) -> None:
        if self.view not in VIEWS:
            raise FieldError("view", f"must be one of {', '.join(VIEWS)}, got {self.view!r}")
        for name in ("fps", "width", "height"):
            _check(name, getattr(self, name), integer=True)
        if self.width < 64 or self.height < 64 or self.width % 2 or self.height % 2:
            raise FieldError("width" if self.width < 64 or self.width % 2 else "height",
                               f"frame size must be even and at least 64 x 64, got {self.width} x {self.height}")
        check_number(self.camera_pitch_deg, where="camera_pitch_deg", minimum=-90.0, maximum=-10.0)
        check_number(self.camera_fov_deg, where="camera_fov_deg", minimum=10.0, maximum=120.0)


@dataclass(frozen=True)
class ExecutionConfig:
    """How the fleet executes its plan, and the faults injected into the run."""

    execution: str = "adg"
    """"adg": robots wait for the robots their plan comes after (sim.execution); "open": every robot follows its
    own clock (the baseline without coordination)."""
    faults: tuple[Fault, ...] = ()
    """Faults injected (sim.faults): fault strings ROBOT:KIND:START_S:DURATION_S[:VALUE] or objects."""

    def __post_init__(self) -> None:
        if self.execution not in EXECUTION_MODES:
            raise FieldError("execution", f"must be one of {', '.join(EXECUTION_MODES)}, got {self.execution!r}")
        if not isinstance(self.faults, (list, tuple)):
            raise FieldError("faults", f"must be a list of faults, got {type(self.faults).__name__}")
        parsed = []
        for k, entry in enumerate(self.faults):
            try:
                parsed.append(entry if isinstance(entry, Fault) else fault_from_data(entry))
            except ValueError as exc:
                raise FieldError(f"faults[{k}]", str(exc)) from None
        object.__setattr__(self, "faults", tuple(parsed))


@dataclass(frozen=True)
class SimConfig:
    """Everything the simulator reads from a world's "sim" section."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def with_changes(self, **changes: Any) -> SimConfig:
        """A copy with flat field overrides (e.g. from the CLI); raises ValueError for bad values."""
        grouped: dict[str, dict[str, Any]] = {name: {} for name in _SECTIONS}
        for key, value in changes.items():
            owner = _OWNER.get(key)
            if owner is None:
                raise FieldError(key, f"unknown field (allowed: {', '.join(sorted(_OWNER))})")
            grouped[owner][key] = value
        # one replace per component, so cross-field checks see all of its new values together
        parts = {name: replace(getattr(self, name), **values) for name, values in grouped.items()}
        return SimConfig(**parts)


_SECTIONS = {"physics": PhysicsConfig, "controller": ControllerConfig, "render": RenderConfig,
             "execution": ExecutionConfig}
_OWNER = {f.name: section for section, cls in _SECTIONS.items() for f in fields(cls)}


def sim_config_from_dict(data: Mapping[str, Any], *, source: str = "<memory>") -> SimConfig:
    """Validate a world's flat "sim" section; raises WorldError naming "sim.<field>"."""
    if not isinstance(data, Mapping):
        raise WorldError(source, "sim", "must be an object")
    try:
        return SimConfig().with_changes(**dict(data))
    except FieldError as exc:
        raise exc.in_file(source, "sim") from None
    except TypeError as exc:  # pragma: no cover - replace() with an unexpected type
        raise WorldError(source, "sim", str(exc)) from None


def sim_config(world: Any) -> SimConfig:
    """The validated simulator settings of a planner.world.World (faults checked against its robots)."""
    config = sim_config_from_dict(world.sim, source=world.source)
    check_robots(config.execution.faults, [r.id for r in world.robots], source=world.source, where="sim.faults")
    return config
