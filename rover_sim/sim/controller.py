"""A waypoint follower: heading and speed feedback for a rover that steers its corner wheels.

`drive_command` is a pure function of the rover's planar pose and the target: it returns
the forward speed and turn rate to command, and whether the rover has arrived;
`wheel_commands` turns those into each corner wheel's steering angle and every wheel's
speed (Ackermann-style about the turn centre, on the spot when only turning). Turning in
place first when the target is well off the nose keeps the path close to the straight
line between waypoints, which is what the planner assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ControllerParams", "DriveCommand", "drive_command", "wheel_commands"]


@dataclass(frozen=True)
class ControllerParams:
    """Gains and limits of the waypoint follower.

    Attributes:
        speed_limit_m_s: top forward speed (Sojourner: 0.01 m/s; VIPER: about 0.2 m/s).
        arrival_tolerance_m: the waypoint counts as reached within this distance.
        slow_radius_m: the speed ramps down linearly inside this distance of the target.
        heading_gain_per_s: turn rate per radian of heading error.
        max_turn_rate_rad_s: turn-rate limit.
        turn_in_place_rad: above this heading error the rover stops and turns on the spot.
    """

    speed_limit_m_s: float = 0.2
    arrival_tolerance_m: float = 0.15
    slow_radius_m: float = 0.6
    heading_gain_per_s: float = 2.0
    max_turn_rate_rad_s: float = 0.8
    turn_in_place_rad: float = 0.5

    def __post_init__(self) -> None:
        for name in ("speed_limit_m_s", "arrival_tolerance_m", "slow_radius_m", "heading_gain_per_s",
                     "max_turn_rate_rad_s", "turn_in_place_rad"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class DriveCommand:
    """Forward speed (m/s), turn rate (rad/s, counter-clockwise) and arrival."""

    forward_m_s: float
    turn_rad_s: float
    arrived: bool
    distance_m: float


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def drive_command(
    x_m: float, y_m: float, yaw_rad: float, target_x_m: float, target_y_m: float, params: ControllerParams
) -> DriveCommand:
    """Command for a rover at (x, y) heading ``yaw`` toward a target; zero once arrived."""
    dx, dy = target_x_m - x_m, target_y_m - y_m
    distance = math.hypot(dx, dy)
    if distance <= params.arrival_tolerance_m:
        return DriveCommand(0.0, 0.0, True, distance)
    error = _wrap(math.atan2(dy, dx) - yaw_rad)
    turn = max(
        -params.max_turn_rate_rad_s, min(params.max_turn_rate_rad_s, params.heading_gain_per_s * error)
    )
    if abs(error) > params.turn_in_place_rad:
        return DriveCommand(0.0, turn, False, distance)
    # Slow down near the target and while the heading is still off.
    speed = params.speed_limit_m_s * min(1.0, distance / params.slow_radius_m) * math.cos(error)
    speed = max(speed, 0.2 * params.speed_limit_m_s)
    return DriveCommand(speed, turn, False, distance)


def wheel_commands(
    command: DriveCommand,
    wheel_positions_m: dict[str, tuple[float, float]],
    steerable: tuple[str, ...],
    *,
    wheel_radius_m: float,
) -> tuple[dict[str, float], dict[str, float]]:
    """Steering angles (rad) and wheel speeds (rad/s) that realise a (forward, turn) command.

    Each wheel is pointed along the velocity its contact point has in a rigid body moving
    at ``forward`` and turning at ``turn`` about the chassis centre, and spun to match it.
    A steerable wheel turns at most 90 degrees and spins backwards instead; a wheel that
    cannot steer (the middle pair) simply spins at its share of the motion, so the rover
    turns on the spot without skidding.
    """
    angles: dict[str, float] = {}
    speeds: dict[str, float] = {}
    for name, (x, y) in wheel_positions_m.items():
        vx = command.forward_m_s - command.turn_rad_s * y
        vy = command.turn_rad_s * x
        if name in steerable:
            if abs(vx) < 1e-9 and abs(vy) < 1e-9:
                angles[name], speeds[name] = 0.0, 0.0
                continue
            angle = math.atan2(vy, vx)
            speed = math.hypot(vx, vy)
            if angle > math.pi / 2:
                angle, speed = angle - math.pi, -speed
            elif angle < -math.pi / 2:
                angle, speed = angle + math.pi, -speed
            angles[name], speeds[name] = angle, speed / wheel_radius_m
        else:
            speeds[name] = vx / wheel_radius_m
    return angles, speeds
