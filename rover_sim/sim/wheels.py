"""The soil model in MuJoCo: each wheel's load, slip and sinkage, and the model values that
carry the soil's forces, updated every `UPDATE_EVERY` control periods.

How the soil acts (the design, and why). The wheel's joint is its rim, which rolls on a
rigid contact whose Coulomb friction is the soil's, tan phi. Between the rim and the motor
sits the soil's shear: the motor turns at omega_hub (what its encoder reads), the rim at
omega_rim = omega_hub (1 - s), and the lab's slip s is the difference. Then:

- **Thrust.** The shear acts as a damper b between hub and rim; b = r H(s) / (s omega_hub)
  makes it carry the torque r H(s) of the Janosi-Hanamoto thrust at that slip. The motor's
  velocity servo (gain k_v) and that damper are in series, so the drive acting on the rim
  is one velocity servo of gain k_v b / (k_v + b), through which the same torque flows as
  through the motor (so the motor's torque limit is the drive's). MuJoCo integrates a
  velocity actuator implicitly, so this stiff, slip-dependent coupling is stable at any
  step, and it needs no joint of its own: the model has exactly the rigid rover's degrees
  of freedom. The hub's speed follows as omega_rim + tau / b; its angle is integrated
  here, for odometry and the lab's slip, and the motor's power is tau omega_hub, so the
  energy includes what shearing the soil costs. Updating b is a fixed-point iteration
  (secant) toward the slip where thrust meets the load: its map s -> s D / H(s) has
  slope 1 - s H'(s) / H(s), between 0 and 1 for the concave thrust curve. Forces applied
  by Python and held between updates would be unstable at this stiffness, and a Python
  callback every physics step would cost more than the physics.
- **Resistance** (compaction and bulldozing) is dry friction on the rim's rotation, the
  joint's frictionloss r (R_c + R_b). MuJoCo solves dry friction as a constraint, so it
  also holds a standing rover.
- **Sinkage** follows from the load and sets the contact length that thrust depends on.
  The rover rides lower by it: the rim's collision sphere grows to r + z and its contact
  acts only 2 z deep (a negative margin), so the axle sits z lower while the contact point,
  midway through the overlap, stays r below it and the rim rolls at its own radius. The
  ride height follows the sinkage over `RIDE_HEIGHT_SMOOTHING_S`, in steps of at least
  `RIDE_STEP_M` (a contact reshaped at every update jitters the wheel it carries).
- **Loads** are the contact normal forces, smoothed over `LOAD_SMOOTHING_S`, which keeps a
  bouncing wheel from flickering the soil terms.

All values are Python floats. A soil update costs about as much as one physics step (about
25 us on the development machine); it is made every second control period (10 Hz at the
default 20 Hz). Slip changes on that time scale (the fixed point settles in a few
updates), and the soil's forces act at every step in between, through MuJoCo.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from rover_sim.sim.soil import Soil, rover_wheel_model
from rover_sim.sim.wong_reece import ReeceSoil, WongReeceWheelOnSoil

__all__ = ["WheelSoilCoupling", "LOAD_SMOOTHING_S", "SLIP_SPEED_FLOOR_M_S", "UPDATE_EVERY"]

#: Time constant of the smoothing of each wheel's normal load.
LOAD_SMOOTHING_S = 0.1
#: Below this wheel surface speed, slip is measured against it instead of the hub's speed
#: (slip is undefined at rest; the floor keeps a standing wheel's coupling stiff).
SLIP_SPEED_FLOOR_M_S = 0.01
#: How far above the ground a wheel's contact is found (it acts only at the wheel's sinkage), m.
CONTACT_DETECTION_M = 0.002
#: Time constant with which the ride height follows the wheels' sinkage, s.
RIDE_HEIGHT_SMOOTHING_S = 0.5
#: The ride height moves in steps of at least this, m: a contact reshaped at every update
#: jitters the wheel it carries.
RIDE_STEP_M = 0.0005
#: Control periods per soil update.
UPDATE_EVERY = 2
#: Shear damping of a wheel without load (in the air), N m s: the motor then spins free.
MIN_SLIP_DAMPING_NM_S = 1e-4


class WheelSoilCoupling:
    """Each wheel's soil state in a scene built on deformable ground, and its update.

    Attributes (one entry per wheel, in ``rover.wheel_names`` order):
        load_n: smoothed normal load.
        slip: slip over the last update interval, 1 - v / (omega r) (signed).
        sinkage_m: sinkage.
        thrust_n, resistance_n: soil thrust and resistance (compaction and bulldozing).
        hub_angle_rad: each motor's angle (what its encoder reads): the rim's plus the
            shear's, integrated every control period.
    """

    def __init__(self, scene, soil: Soil | ReeceSoil, *, gravity_m_s2: float, period_s: float) -> None:  # type: ignore[no-untyped-def]
        self.soil = soil
        self.gravity_m_s2 = float(gravity_m_s2)
        self.control_period_s = float(period_s)
        self.period_s = UPDATE_EVERY * self.control_period_s  # between soil updates
        self._scene = scene
        model = scene.model
        rover = scene.rover
        self.names = rover.wheel_names
        self._radius_m = rover.wheel_radius_m
        self._motor_gain_nm_s = rover.motor_gain_nm_s
        self._wheel = rover_wheel_model(rover, soil, gravity_m_s2=self.gravity_m_s2)
        # A Wong-Reece wheel's motor pays the arc's own torque T(s) (shearing the soil), on
        # top of what moves the rim: the difference is added to the drive's power.
        self._pays_soil_torque = isinstance(self._wheel, WongReeceWheelOnSoil)

        def ident(kind: mujoco.mjtObj, name: str) -> int:
            return int(mujoco.mj_name2id(model, kind, name))

        joint, geom, actuator = (
            mujoco.mjtObj.mjOBJ_JOINT,
            mujoco.mjtObj.mjOBJ_GEOM,
            mujoco.mjtObj.mjOBJ_ACTUATOR,
        )
        self._qpos = [int(model.jnt_qposadr[ident(joint, f"wheel_{n}")]) for n in self.names]
        self._dof = np.array([model.jnt_dofadr[ident(joint, f"wheel_{n}")] for n in self.names])
        self._drive = np.array([ident(actuator, f"drive_{n}") for n in self.names])
        self._wheel_geom = np.array([ident(geom, f"wheel_{n}") for n in self.names])
        self._rim_radius_m = model.geom_size[self._wheel_geom, 0].copy()
        self._wheel_of_geom = {ident(geom, f"wheel_{n}"): i for i, n in enumerate(self.names)}
        self._force = np.zeros(6)
        self._alpha = self.period_s / (LOAD_SMOOTHING_S + self.period_s)
        self._ride_alpha = self.period_s / (RIDE_HEIGHT_SMOOTHING_S + self.period_s)
        count = len(self.names)
        self.static_load_n = rover.total_mass_kg * self.gravity_m_s2 / count
        self.load_n = [self.static_load_n] * count
        self.slip = [0.0] * count
        self.sinkage_m = [0.0] * count
        self.thrust_n = [0.0] * count
        self.resistance_n = [0.0] * count
        self.hub_angle_rad = [0.0] * count
        self._damping = [MIN_SLIP_DAMPING_NM_S] * count
        self._extra_torque = [0.0] * count
        self.reset()

    def reset(self) -> None:
        """Start from the rover at rest on level ground (after it is placed)."""
        qpos = self._scene.data.qpos.tolist()
        self._last_rim = [qpos[i] for i in self._qpos]
        self.hub_angle_rad = list(self._last_rim)
        self._since_rim = list(self._last_rim)
        self._since_hub = list(self.hub_angle_rad)
        count = len(self.names)
        self.load_n = [self.static_load_n] * count
        self.slip = [0.0] * count
        self._calls = 0
        self._ride_sinkage_m, self._ride_filter_m = [0.0] * count, [0.0] * count
        self._apply(hub_rates=[0.0] * count, ride_alpha=1.0)  # placed at the static sinkage at once
        self._stepped_damping, self._stepped_extra_torque = self._damping, list(self._extra_torque)

    def update(self) -> None:
        """After each control period of physics steps: advance the motors' angles; every
        `UPDATE_EVERY`-th call, also measure loads and slip and set the soil terms."""
        data = self._scene.data
        # The damping and extra torque the last steps ran with: what the motors' torque now
        # was computed under, and so what their speed and power are read with until the
        # next steps (an update below sets the values those steps will use).
        self._stepped_damping, self._stepped_extra_torque = self._damping, list(self._extra_torque)
        qpos = data.qpos.tolist()
        rim = [qpos[i] for i in self._qpos]
        torque = data.actuator_force[self._drive].tolist()
        dt = self.control_period_s
        self.hub_angle_rad = [
            h + (r - last) + t / b * dt
            for h, r, last, t, b in zip(
                self.hub_angle_rad, rim, self._last_rim, torque, self._damping, strict=True
            )
        ]
        self._last_rim = rim
        self._calls += 1
        if self._calls % UPDATE_EVERY:
            return
        model = self._scene.model
        loads = [0.0] * len(self.names)
        wheel_of = self._wheel_of_geom
        for k, pair in enumerate(data.contact.geom[: data.ncon].tolist()):
            wheel = wheel_of.get(pair[0], wheel_of.get(pair[1]))
            if wheel is not None:
                mujoco.mj_contactForce(model, data, k, self._force)
                loads[wheel] += float(self._force[0])
        alpha = self._alpha
        self.load_n = [old + alpha * (new - old) for old, new in zip(self.load_n, loads, strict=True)]
        floor = SLIP_SPEED_FLOOR_M_S / self._radius_m * self.period_s
        rates = []
        hub = self.hub_angle_rad
        for i in range(len(self.names)):
            turned = hub[i] - self._since_hub[i]
            slipped = turned - (rim[i] - self._since_rim[i])
            # s = (omega_hub - omega_rim) / omega_hub, against the floor when the hub barely turns.
            reference = turned if abs(turned) > floor else math.copysign(floor, turned)
            self.slip[i] = slipped / reference
            rates.append(turned / self.period_s)
        self._since_hub, self._since_rim = list(hub), rim
        self._apply(hub_rates=rates)

    @property
    def extra_torque_nm(self) -> list[float]:
        """Each motor's torque beyond what its actuator carries: on a Wong-Reece soil, the
        arc's torque less the rim's thrust and resistance (the soil's shear work); else 0."""
        return list(self._extra_torque)

    def drive_power_w(self) -> float:
        """Mechanical power the drive motors deliver now, sum of max(tau omega_hub, 0), W,
        with each motor's speed omega_hub the rim's plus the shear's, tau / b, under the b
        the last steps computed tau with (not the one an update has just set for the next)."""
        data = self._scene.data
        rim = data.actuator_velocity[self._drive].tolist()
        torque = data.actuator_force[self._drive].tolist()
        damping = self._stepped_damping
        if not self._pays_soil_torque:
            return sum([max(t * (w + t / b), 0.0) for w, t, b in zip(rim, torque, damping, strict=True)])
        return sum(
            [
                max((t + e) * (w + t / b), 0.0)
                for w, t, b, e in zip(rim, torque, damping, self._stepped_extra_torque, strict=True)
            ]
        )

    def _apply(self, *, hub_rates: list[float], ride_alpha: float | None = None) -> None:
        model = self._scene.model
        r = self._radius_m
        floor_rate = SLIP_SPEED_FLOOR_M_S / r
        wheel, pays_soil_torque = self._wheel, self._pays_soil_torque
        motor = self._motor_gain_nm_s
        damping, gain, friction, sinkage = [], [], [], []
        for i, (load, slip) in enumerate(zip(self.load_n, self.slip, strict=True)):
            if pays_soil_torque:
                # The soil's terms and the arc's torque from one table lookup.
                z, _, thrust, compaction, bulldozing, per_slip, soil_torque = wheel.terms_and_torque(
                    load, slip
                )
                # The arc's torque beyond what the rim's thrust and resistance take.
                self._extra_torque[i] = soil_torque - r * (thrust + compaction)
            else:
                z, _, thrust, compaction, bulldozing, per_slip = wheel.terms(load, slip)
            self.thrust_n[i] = thrust
            self.resistance_n[i] = compaction + bulldozing
            # b = r H(s) / (s omega_hub), with H(s) / s from the patch (see the module docstring).
            b = max(MIN_SLIP_DAMPING_NM_S, r * per_slip / max(abs(hub_rates[i]), floor_rate))
            damping.append(b)
            gain.append(motor * b / (motor + b))
            friction.append(r * (compaction + bulldozing))
            sinkage.append(z)
        self._damping = damping
        self.sinkage_m = sinkage
        # One write per model array: all are read by MuJoCo's next step.
        model.actuator_gainprm[self._drive, 0] = gain
        model.actuator_biasprm[self._drive, 2] = [-k for k in gain]
        model.dof_frictionloss[self._dof] = friction
        # The rover rides lower by the sinkage z: the rim's collision sphere grows to r + z
        # and its contact acts only 2 z deep (a negative margin), so its centre sits at
        # r - z above the rigid ground, and the contact point, midway through the overlap,
        # stays r below it: the rim still rolls at its own radius.
        ride = self._ride_alpha if ride_alpha is None else ride_alpha
        self._ride_filter_m = [
            old + ride * (z - old) for old, z in zip(self._ride_filter_m, sinkage, strict=True)
        ]
        moved = max(abs(a - b) for a, b in zip(self._ride_filter_m, self._ride_sinkage_m, strict=True))
        if ride < 1.0 and moved < RIDE_STEP_M:
            return  # within a step of where it rides: the contact is left alone
        self._ride_sinkage_m = list(self._ride_filter_m)
        z = np.array(self._ride_sinkage_m)
        model.geom_size[self._wheel_geom, 0] = self._rim_radius_m + z
        model.geom_rbound[self._wheel_geom] = self._rim_radius_m + 3.0 * z
        model.geom_margin[self._wheel_geom] = -2.0 * z
        model.geom_gap[self._wheel_geom] = 2.0 * z + CONTACT_DETECTION_M
