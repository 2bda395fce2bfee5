"""A six-wheeled rocker-bogie rover, sized and weighted like NASA's Sojourner.

Sojourner (Mars Pathfinder, 1997), the published figures this model follows:
10.6 kg, 65 cm long, 48 cm wide, 30 cm tall, six 13 cm wheels on a rocker-bogie
suspension, each wheel driven. Its top speed was 1 cm/s; our default speed limit is
higher (see `rover_sim.sim.controller`) so that simulated campaigns stay short, and is an
option. Like Sojourner, the four corner wheels steer, so the rover turns on the spot
without skidding (a skid-steer rover this long for its width cannot turn on a slope).

The two rockers are joined by a differential (an equality constraint: left angle =
-right angle), so the chassis pitch is the mean of the two sides, as on the real rover.
"""

from __future__ import annotations

from dataclasses import dataclass

from rover_sim.errors import UserError
from rover_sim.registry import resolve

__all__ = ["RoverSpec", "SOJOURNER", "add_rover", "make_rover", "WHEEL_NAMES"]

WHEEL_NAMES = ("front_left", "middle_left", "rear_left", "front_right", "middle_right", "rear_right")
#: Wheels with a steering joint; their actuators follow the six drives, in this order.
STEER_NAMES = ("front_left", "rear_left", "front_right", "rear_right")


@dataclass(frozen=True)
class RoverSpec:
    """Dimensions (metres), masses (kg), friction and motor limits of the rover.

    Attributes:
        chassis_size_m: full (length, width, height) of the warm electronics box.
        chassis_mass_kg: mass of the box and everything in it.
        wheel_radius_m, wheel_width_m, wheel_mass_kg: each of the six wheels.
        suspension_mass_kg: each rocker and each bogie.
        wheelbase_m: front to rear wheel axle distance.
        track_m: left to right wheel centre distance.
        pivot_height_m: rocker pivot above the wheel axles.
        friction: wheel-soil sliding friction coefficient (regolith: about tan 30-35°).
        motor_torque_limit_nm: peak torque of each wheel motor.
        motor_gain_nm_s: velocity-servo gain, torque per rad/s of speed error.
        steer_gain_nm_per_rad: position-servo gain of each corner wheel's steering
            actuator, torque per rad of steering-angle error.
        steer_damping_nm_s: damping of the steering servo, torque per rad/s.
        steer_torque_limit_nm: peak torque of each steering actuator.
    """

    chassis_size_m: tuple[float, float, float] = (0.42, 0.30, 0.10)
    chassis_mass_kg: float = 7.1
    wheel_radius_m: float = 0.065
    wheel_width_m: float = 0.07
    wheel_mass_kg: float = 0.35
    suspension_mass_kg: float = 0.35
    wheelbase_m: float = 0.50
    track_m: float = 0.41
    pivot_height_m: float = 0.11
    friction: float = 0.65
    motor_torque_limit_nm: float = 1.5
    motor_gain_nm_s: float = 2.0
    steer_gain_nm_per_rad: float = 8.0
    steer_damping_nm_s: float = 0.5
    steer_torque_limit_nm: float = 3.0

    def wheel_positions_m(self) -> dict[str, tuple[float, float]]:
        """(x forward, y left) of each wheel's contact under its axle, chassis frame, metres."""
        half_base, half_track = self.wheelbase_m / 2, self.track_m / 2
        along = {"front": half_base, "middle": 0.0, "rear": -half_base}
        return {name: (along[name.split("_")[0]], half_track if name.endswith("left") else -half_track)
                for name in WHEEL_NAMES}  # fmt: skip

    @property
    def total_mass_kg(self) -> float:
        return self.chassis_mass_kg + 6 * self.wheel_mass_kg + 4 * self.suspension_mass_kg

    @property
    def ride_height_m(self) -> float:
        """Chassis centre above flat ground with the suspension level."""
        return self.wheel_radius_m + self.pivot_height_m


SOJOURNER = RoverSpec()


def add_rover(root, spec: RoverSpec = SOJOURNER):  # type: ignore[no-untyped-def]
    """Add the rover to an ``mjcf.RootElement``; returns the chassis body element.

    Names: body ``chassis`` (free joint ``root``), hinge joints ``rocker_left/right``,
    ``bogie_left/right``, ``wheel_<name>`` and ``steer_<name>`` (corner wheels), velocity
    actuators ``drive_<name>`` then position actuators ``steer_<name>``, sites
    ``imu`` and ``chase_target``, and a ``chase`` camera that follows the chassis.
    """
    length, width, height = spec.chassis_size_m
    r = spec.wheel_radius_m
    half_base = spec.wheelbase_m / 2
    half_track = spec.track_m / 2
    pivot_z = spec.pivot_height_m  # pivots sit this far above the axles
    root.default.geom.condim = 3
    chassis = root.worldbody.add("body", name="chassis", pos=[0, 0, spec.ride_height_m + 0.02])
    chassis.add("freejoint", name="root")
    chassis.add(
        "geom",
        name="chassis",
        type="box",
        size=[length / 2, width / 2, height / 2],
        mass=spec.chassis_mass_kg,
        rgba=[0.85, 0.82, 0.75, 1],
        contype=1,
        conaffinity=0,
    )
    # Solar panel on top, a mast with a camera head: visual only, they give the rover its look.
    chassis.add(
        "geom",
        type="box",
        size=[length / 2 + 0.02, width / 2 + 0.02, 0.005],
        pos=[0, 0, height / 2 + 0.006],
        rgba=[0.12, 0.16, 0.35, 1],
        contype=0,
        conaffinity=0,
        mass=0,
    )
    chassis.add("geom", type="cylinder", size=[0.008, 0.08], pos=[length / 2 - 0.05, 0, height / 2 + 0.08],
                rgba=[0.6, 0.6, 0.6, 1], contype=0, conaffinity=0, mass=0)  # fmt: skip
    chassis.add("geom", type="box", size=[0.025, 0.04, 0.02], pos=[length / 2 - 0.05, 0, height / 2 + 0.17],
                rgba=[0.2, 0.2, 0.2, 1], contype=0, conaffinity=0, mass=0)  # fmt: skip
    chassis.add("site", name="imu", pos=[0, 0, 0], size=[0.01])
    chassis.add(
        "camera", name="chase", mode="trackcom", pos=[-1.6, -1.6, 1.3], xyaxes=[1, -1, 0, 0.45, 0.45, 1]
    )

    # Chassis frame: the axles sit pivot_z below the chassis centre when the rover is level.
    # The rocker pivots beside the chassis, slightly forward; it carries the front wheel
    # and, at its rear end, the bogie pivot midway between the middle and rear axles.
    pivot_x = 0.06
    bogie_x, bogie_z = -half_base / 2, -pivot_z / 2
    front = [half_base - pivot_x, 0, -pivot_z]
    bogie_pivot = [bogie_x - pivot_x, 0, bogie_z]
    middle = [-bogie_x, 0, -pivot_z - bogie_z]
    rear = [-half_base - bogie_x, 0, -pivot_z - bogie_z]
    strut = {"type": "capsule", "size": [0.012], "rgba": [0.7, 0.7, 0.72, 1], "contype": 0, "conaffinity": 0}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        rocker = chassis.add("body", name=f"rocker_{side}", pos=[pivot_x, sign * half_track, 0])
        rocker.add(
            "joint", name=f"rocker_{side}", type="hinge", axis=[0, 1, 0], range=[-0.6, 0.6], damping=0.5
        )
        rocker.add("geom", fromto=[0, 0, 0, *front], mass=spec.suspension_mass_kg / 2, **strut)
        rocker.add("geom", fromto=[0, 0, 0, *bogie_pivot], mass=spec.suspension_mass_kg / 2, **strut)
        bogie = rocker.add("body", name=f"bogie_{side}", pos=bogie_pivot)
        bogie.add("joint", name=f"bogie_{side}", type="hinge", axis=[0, 1, 0], range=[-0.8, 0.8], damping=0.3)
        bogie.add("geom", fromto=[0, 0, 0, *middle], mass=spec.suspension_mass_kg / 2, **strut)
        bogie.add("geom", fromto=[0, 0, 0, *rear], mass=spec.suspension_mass_kg / 2, **strut)
        for position, parent, pos in (
            ("front", rocker, front),
            ("middle", bogie, middle),
            ("rear", bogie, rear),
        ):
            name = f"{position}_{side}"
            if name in STEER_NAMES:
                # Corner wheels steer about the vertical, as Sojourner's did.
                parent = parent.add("body", name=f"steer_{name}", pos=pos)
                parent.add(
                    "joint",
                    name=f"steer_{name}",
                    type="hinge",
                    axis=[0, 0, 1],
                    range=[-1.75, 1.75],
                    damping=0.2,
                )
                parent.add("geom", type="box", size=[0.015, 0.015, 0.02], pos=[0, 0, 0.03], mass=0.05,
                           rgba=[0.5, 0.5, 0.55, 1], contype=0, conaffinity=0)  # fmt: skip
                pos = [0, 0, 0]
            wheel = parent.add("body", name=f"wheel_{name}", pos=pos)
            wheel.add("joint", name=f"wheel_{name}", type="hinge", axis=[0, 1, 0], damping=0.01)
            # Collision is a sphere of the wheel's radius (a third the cost of a cylinder on a
            # heightfield, and the contact sits under the axle either way); the cylinder is visual.
            wheel.add(
                "geom",
                name=f"wheel_{name}",
                type="sphere",
                size=[r],
                mass=spec.wheel_mass_kg,
                friction=[spec.friction, 0.005, 0.0001],
                rgba=[0.35, 0.35, 0.38, 0],
                contype=1,
                conaffinity=0,
                group=3,
            )
            wheel.add(
                "geom",
                type="cylinder",
                size=[r, spec.wheel_width_m / 2],
                zaxis=[0, 1, 0],
                mass=0,
                rgba=[0.35, 0.35, 0.38, 1],
                contype=0,
                conaffinity=0,
            )
            root.actuator.add(
                "velocity",
                name=f"drive_{name}",
                joint=f"wheel_{name}",
                kv=spec.motor_gain_nm_s,
                forcelimited="true",
                forcerange=[-spec.motor_torque_limit_nm, spec.motor_torque_limit_nm],
            )
            root.sensor.add("jointpos", name=f"angle_{name}", joint=f"wheel_{name}")
            root.sensor.add("jointvel", name=f"speed_{name}", joint=f"wheel_{name}")
            root.sensor.add("actuatorfrc", name=f"torque_{name}", actuator=f"drive_{name}")
    for name in STEER_NAMES:
        root.actuator.add(
            "position",
            name=f"steer_{name}",
            joint=f"steer_{name}",
            kp=spec.steer_gain_nm_per_rad,
            kv=spec.steer_damping_nm_s,
            forcelimited="true",
            forcerange=[-spec.steer_torque_limit_nm, spec.steer_torque_limit_nm],
        )
        root.sensor.add("jointpos", name=f"steer_angle_{name}", joint=f"steer_{name}")
    # The differential: the two rockers turn by equal and opposite angles.
    root.equality.add("joint", joint1="rocker_left", joint2="rocker_right", polycoef=[0, -1, 0, 0, 0])
    root.sensor.add("framepos", name="position", objtype="site", objname="imu")
    root.sensor.add("framequat", name="orientation", objtype="site", objname="imu")
    # Chassis up-axis in the world frame: tilt = acos(z component).
    root.sensor.add("framezaxis", name="up", objtype="site", objname="imu")
    root.sensor.add("gyro", name="gyro", site="imu")
    root.sensor.add("accelerometer", name="accelerometer", site="imu")
    return chassis


def make_rover(spec: str) -> RoverSpec:
    """A rover preset (`rover_sim.sim.rover.RoverSpec`) by name or plugin spec; a target
    that is a function is called with no arguments to make the preset."""
    rover = resolve(spec, "rover")
    if callable(rover) and not isinstance(rover, RoverSpec):
        rover = rover()
    if not isinstance(rover, RoverSpec):
        raise UserError(f"rover {spec!r} is {type(rover).__name__}, not a rover_sim.sim.rover.RoverSpec")
    return rover
