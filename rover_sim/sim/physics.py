"""The physics mover: the rover drives to each waypoint in MuJoCo and reports where it stopped.

Each leg runs the waypoint controller at ``control_period_s`` (the physics steps in between
run inside MuJoCo in C), then stops the rover and waits for it to come to rest before the
measurement. A leg ends in one of: ``reached``, or a fault, which is an outcome and not a
crash: ``stuck`` (no progress toward the target for ``stuck_window_s``, or slip above
``slip_limit`` over ``slip_window_s`` of driving, as a rover's slip check stops a drive),
``timeout`` (the
leg's simulated or wall-clock budget ran out), ``tip_over`` (tilt past ``tip_over_deg``) or
``unstable`` (non-finite state or a MuJoCo warning). After a fault the rover is recovered,
set down upright where it can stand (`PhysicsMover._recover`), and the run goes on. A leg
given `LegLimits` (what is left of the run's budgets) also stops where the rover is once
it has spent one of them: ``stopped_by`` names which; that is not a fault.

Each control period's checks and measurements are monitors (`rover_sim.sim.monitors`),
one per concern, run in order; a new fault is one more monitor given to the mover.

Energy is counted twice: ``energy_j``, the motors' mechanical work, and ``drive_energy_j``,
what the battery pays for it through the rover's `PowerModel` (motor and gear efficiency,
and each drive motor's no-load power while it is commanded to turn). The hotel load is
the ledger's (`rover_sim.episode.budget`), over ``drive_time_s``.

Slip is measured as the lab does, s = 1 - v / (omega r): the chassis's advance along its
heading against the wheels' rolled distance (hub angle times radius), over steady driving
only (straight, at speed, after ``steady_after_s``), so turns and starts do not count.
Where the drive motors push (mean torque positive) it is the driving slip, where they
brake downhill the skid, negative when the chassis goes further than the wheels roll;
each is measured over its own periods, never averaged with the other.
On deformable soil (`rover_sim.sim.soil`) the wheels' soil state follows every control
period and their soil terms every second one (`rover_sim.sim.wheels`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from rover_sim.episode import Move
from rover_sim.episode.budget import LegLimits
from rover_sim.episode.leg import LegReport, StoppedBy
from rover_sim.sim.controller import ControllerParams, drive_command, wheel_commands
from rover_sim.sim.monitors import (
    Energy,
    Instability,
    LegMonitor,
    LegState,
    LegTimeout,
    Odometry,
    Progress,
    Sinkage,
    SlipCheck,
    Tilt,
    TipOver,
)
from rover_sim.sim.rover import SOJOURNER, RoverSpec
from rover_sim.sim.scene import Scene, build_scene
from rover_sim.sim.soil import RIGID, Ground
from rover_sim.sim.timing import DEFAULT_TIMESTEP_S
from rover_sim.sim.wheels import WheelSoilCoupling
from terrains.base import Terrain

__all__ = ["PhysicsOptions", "PhysicsMover", "PhysicsObserver"]
#: Steering error (rad) below which the drive wheels may turn.
STEER_READY_RAD = 0.15
#: Tilt below which a pose counts as level enough to recover to (and to stand after recovery).
LEVEL_POSE_TILT_DEG = 15.0
#: A recovery sets the rover down at least this far back from where it failed, in rover
#: lengths (wheelbase): at the very spot where it tipped it would tip again.
RECOVERY_BACKOFF_WHEELBASES = 2.0
#: MuJoCo warnings that mean the simulation can no longer be trusted.
_BAD_WARNINGS = tuple(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQPOS,
    )
)


@dataclass(frozen=True)
class PhysicsOptions:
    """How legs are driven and when they fail.

    Attributes:
        controller: the waypoint follower's gains and limits.
        control_period_s: time between controller updates (and telemetry samples).
        settle_speed_m_s: the rover is at rest below this chassis speed.
        settle_max_s: longest wait for the rover to come to rest after a leg.
        stuck_window_s: a leg is stuck after this long without ``stuck_progress_m`` of
            progress toward its target.
        stuck_progress_m: progress that resets the stuck clock.
        leg_time_base_s, leg_time_per_m_s: simulated budget of a leg: base + per metre of
            straight-line distance (default: a quarter of the speed limit, plus a minute).
        leg_wall_s, leg_wall_per_simulated_s: wall-clock budget of a leg, a guard against a
            simulation that crawls: base + this fraction of the leg's simulated budget (so
            a long leg on a slow or busy machine still ends on its simulated budget, and a
            run's outcome does not depend on the machine: 10 % asks for at least 10x real time).
        tip_over_deg: tilt (angle between chassis up and world up) that ends a leg.
        timestep_s: physics step.
        gravity_m_s2: gravity; default the terrain's.
        slip_limit: slip (fraction) that, held over ``slip_window_s`` of driving, ends a
            leg ``stuck``. Ours; MER and MSL drivers set such a limit for each drive,
            checked against visual odometry.
        slip_window_s: driving time over which slip is checked against the limit.
        steady_after_s: straight driving at speed counts as steady (for the measured
            slip) after this long.
    """

    controller: ControllerParams = field(default_factory=ControllerParams)
    control_period_s: float = 0.05
    settle_speed_m_s: float = 0.01
    settle_max_s: float = 3.0
    stuck_window_s: float = 20.0
    stuck_progress_m: float = 0.05
    leg_time_base_s: float = 60.0
    leg_time_per_m_s: float = 20.0
    leg_wall_s: float = 120.0
    leg_wall_per_simulated_s: float = 0.1
    tip_over_deg: float = 60.0
    timestep_s: float = DEFAULT_TIMESTEP_S
    gravity_m_s2: float | None = None
    slip_limit: float = 0.6
    slip_window_s: float = 10.0
    steady_after_s: float = 1.0


class PhysicsObserver(Protocol):
    """Watches the simulation (telemetry, rendering); must not change it.

    ``on_physics_reset`` is called once the rover is placed at the start;
    ``on_physics_step`` after every control period, with the leg's target (2,) in metres.
    """

    def on_physics_reset(self, scene: Scene) -> None: ...

    def on_physics_step(self, scene: Scene, target_xy_m: np.ndarray) -> None: ...


def _yaw_and_tilt(quaternion: Sequence[float]) -> tuple[float, float]:
    w, x, y, z = quaternion
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    cos_tilt = max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))
    return yaw, math.degrees(math.acos(cos_tilt))


class PhysicsMover:
    """Drives the rover in MuJoCo. One scene per run, built in `reset`.

    ``soil``: the ground, rigid contact (`rover_sim.sim.soil.RIGID`, the default) or a
    deformable `rover_sim.sim.soil.Soil`. ``monitors``: more `rover_sim.sim.monitors`
    checks, run after the built-in ones every control period (a new fault is one of them).
    """

    mode = "physics"

    def __init__(
        self,
        *,
        rover: RoverSpec = SOJOURNER,
        soil: Ground = RIGID,
        options: PhysicsOptions | None = None,
        observers: Sequence[PhysicsObserver] = (),
        monitors: Sequence[LegMonitor] = (),
    ) -> None:
        self.rover = rover
        self.extra_monitors = tuple(monitors)
        self.soil = soil
        self.options = options or PhysicsOptions()
        self.observers = tuple(observers)
        self.scene: Scene | None = None

    @property
    def brake_reserve_s(self) -> float:
        """Longest a leg stopped short takes to come to rest, s: what a budget holds back."""
        return self.options.settle_max_s

    # -- set-up ------------------------------------------------------------------------

    def reset(self, terrain: Terrain, start_xy_m: np.ndarray) -> None:
        options = self.options
        self.scene = build_scene(
            terrain,
            rover=self.rover,
            ground=self.soil,
            gravity_m_s2=options.gravity_m_s2,
            timestep_s=options.timestep_s,
        )
        model, data = self.scene.model, self.scene.data
        wheels, steered = self.rover.wheel_names, self.rover.steer_names
        # qpos addresses of the wheel spin joints (each side) and of the steering joints.
        self._wheel_qpos = [int(model.jnt_qposadr[self._joint(f"wheel_{n}")]) for n in wheels]
        # Positions in the wheel list of each side's wheels.
        self._sides = tuple([i for i, n in enumerate(wheels) if side in n] for side in ("left", "right"))
        self._steering = [(int(model.jnt_qposadr[self._joint(f"steer_{n}")]), n) for n in steered]
        self._warning_numbers = data.warning.number  # a view: it sees MuJoCo's counts as they change
        self._wheel_xy = self.rover.wheel_positions_m()
        self._steps = max(1, int(round(options.control_period_s / model.opt.timestep)))
        self._period_s = self._steps * model.opt.timestep
        self._coupling: WheelSoilCoupling | None = None
        if self.soil.deformable:
            gravity = float(-model.opt.gravity[2])
            self._coupling = WheelSoilCoupling(
                self.scene, self.soil, gravity_m_s2=gravity, period_s=self._period_s
            )
            self.scene.wheels = self._coupling
        self.max_tilt_deg = 0.0
        self._place(np.asarray(start_xy_m, dtype=np.float64), yaw=0.0)
        observers, self.observers = self.observers, ()  # the initial drop onto the ground is not shown
        self._settle(2.0)
        self.observers = observers
        x, y, yaw, _ = self._pose()
        self._rest = (x, y, yaw)  # where the rover last stood at rest and level: x, y (m), heading
        for observer in self.observers:
            observer.on_physics_reset(self.scene)

    def _joint(self, name: str) -> int:
        return mujoco.mj_name2id(self.scene.model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def _place(self, xy: np.ndarray, yaw: float) -> None:
        """Put the rover upright at (x, y) with heading ``yaw``, just above the ground, at rest."""
        model, data = self.scene.model, self.scene.data
        ground = float(self.scene.terrain.ground_at(xy))
        if not math.isfinite(ground):
            ground = float(self.scene.hfield_z0_m)
        # Clear the highest ground under the rover's footprint, not just under its centre.
        reach = 0.5 * math.hypot(self.rover.wheelbase_m, self.rover.track_m) + self.rover.wheel_radius_m
        ring = xy + reach * np.stack(
            [np.cos(np.linspace(0, 2 * np.pi, 12)), np.sin(np.linspace(0, 2 * np.pi, 12))], 1
        )
        ground = max(ground, float(np.nanmax(np.append(self.scene.terrain.ground_at(ring), ground))))
        data.qpos[:] = model.qpos0
        data.qpos[0:3] = [xy[0], xy[1], ground + self.rover.ride_height_m + 0.03]
        data.qpos[3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        data.qvel[:] = 0.0
        data.ctrl[:] = 0.0
        data.warning.number[:] = 0
        mujoco.mj_forward(model, data)
        if self._coupling is not None:
            self._coupling.reset()

    def _pose(self) -> tuple[float, float, float, float]:
        data = self.scene.data
        yaw, tilt = _yaw_and_tilt(data.qpos[3:7])
        return float(data.qpos[0]), float(data.qpos[1]), yaw, tilt

    def _settle(self, seconds: float) -> None:
        data = self.scene.data
        data.ctrl[: len(self.rover.wheel_names)] = 0.0  # stop the wheels, leave the steering where it is
        here = data.qpos[:2].copy()
        for _ in range(int(seconds / self._period_s)):
            mujoco.mj_step(self.scene.model, data, nstep=self._steps)
            if self._coupling is not None:
                self._coupling.update()
            for observer in self.observers:
                observer.on_physics_step(self.scene, here)
            if np.linalg.norm(data.qvel[:3]) < self.options.settle_speed_m_s:
                break

    # -- one leg -----------------------------------------------------------------------

    def _monitors(self) -> tuple[Instability, Tilt, TipOver, list[LegMonitor]]:
        """One leg's monitors: the instability check, which reads the raw state; the tilt
        and tip-over ones, whose records the mover reads after the leg; and every monitor
        after the instability check, in order (`rover_sim.sim.monitors`), the caller's last."""
        options, rover = self.options, self.rover
        tilt, tip_over = Tilt(), TipOver(options.tip_over_deg, LEVEL_POSE_TILT_DEG)
        monitors: list[LegMonitor] = [
            Odometry(self._sides, rover.wheel_radius_m),
            Energy(self._wheel_power, rover.power.drive_w),
            tilt,
        ]
        if self._coupling is not None:
            coupling = self._coupling
            monitors.append(Sinkage(lambda: coupling.sinkage_m))
        monitors += [
            tip_over,
            SlipCheck(
                fast_m_s=0.5 * options.controller.speed_limit_m_s, track_m=rover.track_m,
                wheel_radius_m=rover.wheel_radius_m, steady_after_s=options.steady_after_s,
                slip_limit=options.slip_limit,
                window_periods=int(round(options.slip_window_s / self._period_s)),
                drive_torque_nm=self._drive_torque_nm,
            ),
            Progress(options.stuck_window_s, options.stuck_progress_m),
            LegTimeout(),
            *self.extra_monitors,
        ]  # fmt: skip
        return Instability(self.scene.data, self._warning_count), tilt, tip_over, monitors

    def move(self, target_xy_m: np.ndarray, limits: LegLimits | None = None) -> Move:
        """Drive to ``target_xy_m`` (2,), stop, and report the measured stop; ``limits``:
        what the leg may spend (battery energy with the hotel load, time, distance)."""
        options = self.options
        hotel_w = self.rover.power.hotel_w
        limit_energy_j = limit_time_s = limit_distance_m = math.inf
        if limits is not None:
            limit_energy_j = math.inf if limits.energy_j is None else limits.energy_j
            limit_time_s = math.inf if limits.time_s is None else limits.time_s
            limit_distance_m = math.inf if limits.distance_m is None else limits.distance_m
        stopped_by: StoppedBy | None = None
        model, data = self.scene.model, self.scene.data
        target = np.asarray(target_xy_m, dtype=np.float64)
        target_x, target_y = float(target[0]), float(target[1])
        start_wall = time.perf_counter()
        start_time = data.time
        x, y, yaw, tilt = self._pose()
        straight = math.hypot(target_x - x, target_y - y)
        budget_s = options.leg_time_base_s + options.leg_time_per_m_s * straight
        # The loop reads the state once per control period as Python floats: at 20 Hz a
        # handful of small numpy calls would cost as much as the physics steps between them.
        qpos = data.qpos.tolist()
        command = drive_command(x, y, yaw, target_x, target_y, options.controller)
        leg = LegState(
            target_x_m=target_x, target_y_m=target_y, start_time_s=start_time, start_wall_s=start_wall,
            period_s=self._period_s, budget_s=budget_s,
            wall_budget_s=options.leg_wall_s + options.leg_wall_per_simulated_s * budget_s,
            time_s=data.time, qpos=qpos, previous_qpos=qpos, x_m=x, y_m=y, yaw_rad=yaw, tilt_deg=tilt,
            command=command, steering_ready=False, turned_rad=self._wheel_angles(qpos),
        )  # fmt: skip
        instability, tilt_monitor, tip_over, monitors = self._monitors()
        instability.start(leg)
        for monitor in monitors:
            monitor.start(leg)
        fault: str | None = None
        reached = False
        radius = self.rover.wheel_radius_m
        wheels, steered = self.rover.wheel_names, self.rover.steer_names
        coupling = self._coupling

        while True:
            if command.arrived:
                reached = True
                break
            if leg.battery_j + hotel_w * (data.time - start_time) >= limit_energy_j:
                stopped_by = "energy"
                break
            if data.time - start_time >= limit_time_s:
                stopped_by = "time"
                break
            if leg.path_m >= limit_distance_m:
                stopped_by = "distance"
                break
            angles, speeds = wheel_commands(command, self._wheel_xy, steered, wheel_radius_m=radius)
            # Wheels wait while the corners swing round, so they never drive sideways.
            ready = all(abs(qpos[i] - angles[n]) <= STEER_READY_RAD for i, n in self._steering)
            drives = [speeds[n] if ready else 0.0 for n in wheels]
            data.ctrl[:] = drives + [angles[n] for n in steered]
            mujoco.mj_step(model, data, nstep=self._steps)
            if coupling is not None:
                coupling.update()
            for observer in self.observers:
                observer.on_physics_step(self.scene, target)
            leg.previous_qpos, qpos = qpos, data.qpos.tolist()
            leg.qpos, leg.time_s, leg.drives_rad_s = qpos, data.time, drives
            fault = instability.after_period(leg)
            if fault is not None:
                break
            # What the other monitors read: the wheels' turn, the pose, this period's command.
            turned_before, leg.turned_rad = leg.turned_rad, self._wheel_angles(qpos)
            leg.steps_rad = [a - b for a, b in zip(leg.turned_rad, turned_before, strict=True)]
            x, y = qpos[0], qpos[1]
            yaw, tilt = _yaw_and_tilt(qpos[3:7])
            leg.x_m, leg.y_m, leg.yaw_rad, leg.tilt_deg = x, y, yaw, tilt
            leg.steering_ready = ready
            for monitor in monitors:
                fault = monitor.after_period(leg)
                if fault is not None:
                    break
            if fault is not None:
                break
            command = drive_command(x, y, yaw, target_x, target_y, options.controller)
            leg.command = command

        if fault in ("tip_over", "unstable"):
            self._recover(tip_over.level_trail, failed_at=(x, y))
        self._settle(options.settle_max_s)
        drive_time = data.time - start_time
        x, y, yaw, tilt = self._pose()
        if tilt < LEVEL_POSE_TILT_DEG and math.isfinite(x + y):
            self._rest = (x, y, yaw)
        self.max_tilt_deg = max(self.max_tilt_deg, tilt_monitor.max_tilt_deg)
        stop = np.array([x, y])
        measured: dict[str, object] = {}
        for monitor in monitors:
            measured.update(monitor.report())
        report = LegReport(
            reached=reached and fault is None,
            fault=fault,
            distance_m=leg.path_m,
            drive_time_s=drive_time,
            drive_energy_j=leg.battery_j,
            stopped_by=stopped_by,
            miss_m=float(np.linalg.norm(stop - target)),
            wall_s=time.perf_counter() - start_wall,
            **measured,  # type: ignore[arg-type]
        )
        return Move(stop, reached=report.reached, leg=report, stopped_by=stopped_by)

    def _recover(
        self, level_trail: list[tuple[float, float, float]], *, failed_at: tuple[float, float]
    ) -> None:
        """Set the rover down upright where it can stand after a tip-over or an unstable leg.

        The candidates, in order: the last level pose of the leg at least
        `RECOVERY_BACKOFF_WHEELBASES` rover lengths back from where it failed, then where it
        last stood at rest (this leg's start, or earlier). The first one where the rover,
        set down and settled, stands level is taken; at the spot of the fault itself, or on
        the last good pose just short of it (a cliff edge), it would fail again on the next
        leg.
        """
        backoff_m = RECOVERY_BACKOFF_WHEELBASES * self.rover.wheelbase_m
        fault_x, fault_y = failed_at if all(map(math.isfinite, failed_at)) else self._rest[:2]
        back = next(
            (
                pose
                for pose in reversed(level_trail)
                if math.hypot(pose[0] - fault_x, pose[1] - fault_y) >= backoff_m
            ),
            None,
        )
        for pose in (back, self._rest):
            if pose is None:
                continue
            self._place(np.array(pose[:2]), pose[2])
            self._settle(self.options.settle_max_s)
            x, y, yaw, tilt = self._pose()
            if math.isfinite(x + y + tilt) and tilt < LEVEL_POSE_TILT_DEG:
                self._rest = (x, y, yaw)
                return

    def _wheel_angles(self, qpos: list[float]) -> list[float]:
        """Each drive motor's angle (what its encoder reads), rad, in wheel order: on rigid
        ground the wheel's; on soil the hub's, the rim's plus the soil's shear."""
        if self._coupling is not None:
            return self._coupling.hub_angle_rad
        return [qpos[i] for i in self._wheel_qpos]

    def _wheel_power(self) -> float:
        """Mechanical power all motors (drive and steering) deliver now, W.

        Braking counts as zero: the rover is assumed not to regenerate. On soil a drive
        motor turns at the hub's speed (`rover_sim.sim.wheels`), faster than its wheel.
        """
        data = self.scene.data
        power = (data.actuator_force * data.actuator_velocity).tolist()
        if self._coupling is not None:
            drives = len(self.rover.wheel_names)
            return self._coupling.drive_power_w() + sum([p if p > 0.0 else 0.0 for p in power[drives:]])
        return sum([p if p > 0.0 else 0.0 for p in power])

    def _drive_torque_nm(self) -> float:
        """The drive motors' mean torque now, N m: positive where the wheels push the rover
        forward, negative where they hold it back (braking downhill). On soil it is the
        torque through the shear to the rim (`rover_sim.sim.wheels`), which has the same sign."""
        drives = len(self.rover.wheel_names)  # the drive actuators come first, in wheel order
        # np.mean's own sum and division (the same bits), without its Python-level dispatch,
        # which costs more than the sum at four numbers and runs every period of steady driving.
        return float(np.add.reduce(self.scene.data.actuator_force[:drives])) / drives

    def _warning_count(self) -> int:
        counts = self._warning_numbers.tolist()
        return sum([counts[w] for w in _BAD_WARNINGS])
