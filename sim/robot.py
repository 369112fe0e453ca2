"""Differential-drive robots built in code from the world's RobotModel; the only code touching wheel joints.

Each robot is one PyBullet multibody:

* base: a cylinder chassis of exactly the planner's radius (footprint = configuration-space growth) from
  ``CHASSIS_CLEARANCE`` above the ground to ``height``, plus two frictionless support spheres (ball
  casters) front and back, in one compound shape;
* two driven wheels (sphere collision, cylinder visual) on revolute joints about the lateral axis, at
  +-track_width/2, driven only by velocity control with the model's torque limit.

Masses: each wheel ``WHEEL_MASS_FRACTION`` of the total, the chassis the rest, so the body weighs ``mass``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pybullet as p

from sim.kinematics import Pose

#: Gap [m] between the ground and the underside of the chassis cylinder.
CHASSIS_CLEARANCE = 0.05
#: Share of the total mass in each driven wheel.
WHEEL_MASS_FRACTION = 0.04
#: Largest caster sphere radius [m].
CASTER_RADIUS = 0.025
#: Height [m] of the caster spheres above the ground when the robot stands level: the weight rests on the
#: driven wheels (traction) and a caster only touches when the body pitches.
CASTER_GAP = 0.002
#: Wheel visual width [m].
WHEEL_WIDTH = 0.03

LEFT, RIGHT = 0, 1
"""Joint indices of the two driven wheels."""
WHEELS = (LEFT, RIGHT)
#: The target positions a wheel command passes to reach its velocities positionally (unused under velocity control).
UNUSED_POSITIONS = (0.0, 0.0)


def robot_rgba(index: int) -> tuple[float, float, float, float]:
    """A distinct, stable colour for robot number index (golden-angle hues, kept between yellow-green and
    magenta: red is the video's contact colour and amber its near-miss colour)."""
    hue = 0.25 + 0.6 * ((index * 0.618033988749895) % 1.0)
    h6 = hue * 6.0
    c, x = 0.85, 0.85 * (1 - abs(h6 % 2 - 1))
    r, g, b = [(c, x, 0), (x, c, 0), (0, c, x), (0, x, c), (x, 0, c), (c, 0, x)][int(h6) % 6]
    return (r + 0.1, g + 0.1, b + 0.1, 1.0)


@dataclass
class Robot:
    """One robot body in one client: spawn, command its wheels, read their speeds (the loop reads all poses at once)."""

    id: str
    body: int
    client: int
    max_wheel_torque: float

    def __post_init__(self) -> None:
        self._forces = (self.max_wheel_torque, self.max_wheel_torque)

    @classmethod
    def spawn(cls, robot_id: str, model, pose: Pose, *, client: int, index: int = 0,
              wheel_friction: float = 1.0, caster_friction: float = 0.0, visual: bool = True) -> Robot:
        """Create the multibody at pose (x, y, yaw) resting on the ground; visual False: without visual shapes
        (nothing renders it: no video; the physics is the same, and each robot is ~0.8 ms quicker to make)."""
        r, wr, track, height = model.radius, model.wheel_radius, model.track_width, model.height
        wheel_mass = WHEEL_MASS_FRACTION * model.mass
        chassis_mass = model.mass - 2 * wheel_mass
        # Base frame at axle height; chassis cylinder from CHASSIS_CLEARANCE to height.
        chassis_len = height - CHASSIS_CLEARANCE
        chassis_z = CHASSIS_CLEARANCE + chassis_len / 2 - wr
        caster_r = min(CASTER_RADIUS, wr)
        caster_x = max(r - caster_r - 0.03, caster_r)
        caster_z = caster_r - wr + CASTER_GAP
        base_shape = p.createCollisionShapeArray(
            shapeTypes=[p.GEOM_CYLINDER, p.GEOM_SPHERE, p.GEOM_SPHERE],
            radii=[r, caster_r, caster_r], lengths=[chassis_len, 0.0, 0.0],
            collisionFramePositions=[[0, 0, chassis_z], [caster_x, 0, caster_z], [-caster_x, 0, caster_z]],
            physicsClientId=client)
        wheel_shape = p.createCollisionShape(p.GEOM_SPHERE, radius=wr, physicsClientId=client)
        base_visual = wheel_visual = -1
        if visual:
            base_visual = p.createVisualShape(p.GEOM_CYLINDER, radius=r, length=chassis_len,
                                              rgbaColor=robot_rgba(index), visualFramePosition=[0, 0, chassis_z],
                                              physicsClientId=client)
            wheel_visual = p.createVisualShape(
                p.GEOM_CYLINDER, radius=wr, length=WHEEL_WIDTH, rgbaColor=(0.1, 0.1, 0.1, 1),
                visualFrameOrientation=p.getQuaternionFromEuler([math.pi / 2, 0, 0]), physicsClientId=client)
        x, y, yaw = pose
        body = p.createMultiBody(
            baseMass=chassis_mass, baseCollisionShapeIndex=base_shape, baseVisualShapeIndex=base_visual,
            basePosition=[x, y, wr], baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]),
            baseInertialFramePosition=[0, 0, chassis_z],
            linkMasses=[wheel_mass, wheel_mass],
            linkCollisionShapeIndices=[wheel_shape, wheel_shape],
            linkVisualShapeIndices=[wheel_visual, wheel_visual],
            linkPositions=[[0, track / 2, 0], [0, -track / 2, 0]],
            linkOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0], [0, 0, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
            linkParentIndices=[0, 0], linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_REVOLUTE],
            linkJointAxis=[[0, 1, 0], [0, 1, 0]],
            physicsClientId=client)
        p.changeDynamics(body, -1, lateralFriction=caster_friction, rollingFriction=0.0, spinningFriction=0.0,
                         restitution=0.0, physicsClientId=client)
        for joint in (LEFT, RIGHT):
            p.changeDynamics(body, joint, lateralFriction=wheel_friction, rollingFriction=0.0,
                             spinningFriction=0.0, restitution=0.0, physicsClientId=client)
        robot = cls(robot_id, body, client, float(model.max_wheel_torque))
        robot.drive(0.0, 0.0)
        return robot

    def drive(self, left: float, right: float) -> None:
        """Velocity targets [rad/s] for the left and right wheels, each limited to max_wheel_torque [N m].

        The arguments go positionally (keywords cost about a quarter of the call, which runs for every robot at
        every control step), so target positions come before the velocities: under VELOCITY_CONTROL PyBullet
        reads only the velocities and forces of the command (and its default velocity gain)."""
        p.setJointMotorControlArray(self.body, WHEELS, p.VELOCITY_CONTROL, UNUSED_POSITIONS, (left, right),
                                    self._forces, physicsClientId=self.client)

    def set_wheel_friction(self, friction: float) -> None:
        """Change the driven wheels' friction coefficient on the ground (a slip fault, and its end)."""
        for joint in (LEFT, RIGHT):
            p.changeDynamics(self.body, joint, lateralFriction=friction, physicsClientId=self.client)

    def wheel_speeds(self) -> tuple[float, float]:
        """Measured left and right wheel angular speeds [rad/s]."""
        states = p.getJointStates(self.body, [LEFT, RIGHT], physicsClientId=self.client)
        return (float(states[0][1]), float(states[1][1]))


class FleetDrive:
    """Robot.drive for a whole fleet at once: robots[i]'s wheels to left[i], right[i] [rad/s], one PyBullet call per
    robot (the fewest it allows) and no Python method call between them (this runs for every robot at every control
    step)."""

    def __init__(self, robots: list[Robot]):
        self.robots = robots
        self._commands = [(r.body, r._forces, r.client) for r in robots]

    def __call__(self, left: list[float], right: list[float]) -> None:
        command, velocity = p.setJointMotorControlArray, p.VELOCITY_CONTROL
        for (body, forces, client), lw, rw in zip(self._commands, left, right):
            command(body, WHEELS, velocity, UNUSED_POSITIONS, (lw, rw), forces, physicsClientId=client)
