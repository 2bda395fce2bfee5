"""The Wong-Reece rigid wheel: normal and shear stress over the contact arc, integrated.

A rigid wheel of radius r and width b sinks into the soil to the entry angle theta_1
(measured from the vertical through the axle, positive toward the direction of travel;
sinkage z = r (1 - cos theta_1)) and leaves it at the rear angle theta_2 <= 0. Over that
arc (Wong & Reece 1967, "Prediction of rigid wheel performance based on the analysis of
soil-wheel stresses", Part I, J. Terramechanics 4(1), 81-98; Wong, *Theory of Ground
Vehicles*, 4th ed., 2008, section 2.7):

- **Normal stress** rises from the entry to the angle of maximum stress
  theta_m = (c_1 + c_2 |s|) theta_1 and falls from there to the rear, each side following
  the pressure-sinkage law at the local sinkage r (cos theta - cos theta_1), the rear side
  mapped onto the front one:
  sigma(theta) = k (r / b)^n (cos theta - cos theta_1)^n                (theta_m <= theta <= theta_1)
  sigma(theta) = k (r / b)^n (cos theta* - cos theta_1)^n,
  theta* = theta_1 - (theta - theta_2) / (theta_m - theta_2) (theta_1 - theta_m)   (theta_2 <= theta < theta_m)
- **The pressure-sinkage law in Reece's dimensionless form** (Reece 1965, "Principles of
  soil-vehicle mechanics", Proc. IMechE 180(2A), 45-66): p = (c k'_c + rho g b k'_phi)(z / b)^n,
  so k = c k'_c + rho g b k'_phi. The soil's own weight rho g is in its strength: on the Moon
  the same soil carries a sixth of the pressure at the same sinkage, which is the
  gravitational offset that a test on Earth with a lightened rover misses.
- **Shear displacement in the wheel form**, the integral of the slip velocity of a point of
  the rim from where it entered the soil (Wong & Reece 1967, eq. for j(theta)):
  j(theta) = r_s [(theta_1 - theta) - (1 - s)(sin theta_1 - sin theta)],
  with s = 1 - v / (omega r_s) the slip. The same kinematics hold for a braked wheel
  (s < 0, the wheel turning slower than it rolls, Wong & Reece 1967, Part II, J.
  Terramechanics 4(2), 7-25): there j runs negative over the rear of the arc, where the
  shear stress brakes. The shear stress follows Janosi and Hanamoto's law, odd in j:
  tau = sign(j) (c + sigma tan phi)(1 - exp(-|j| / K)).
- **Grousers** (cleats, lugs): the soil between closely spaced grousers moves with the
  wheel, so it shears on the surface through the grouser tips. Following Ding et al. 2011
  ("Experimental study and analysis on driving wheels' performance for planetary
  exploration rovers moving in deformable soil", J. Terramechanics 48(1), 27-45), the shear
  acts at an equivalent radius r_s = r + lambda h (h the grouser height); the normal stress
  acts on the rim.
- **Forces** per wheel, integrated over the arc:
  W = b ∫ (sigma r cos theta + tau r_s sin theta) dtheta   (the load it carries),
  H = b r_s ∫ tau cos theta dtheta                            (thrust),
  R = b r ∫ sigma sin theta dtheta                            (compaction resistance),
  DP = H - R (drawbar pull), T = b r_s^2 ∫ tau dtheta (driving torque).

`solve` finds the entry angle at which the arc carries a given load, and so the sinkage
and the forces at that load and slip. Every function takes numpy arrays, so that a table
over loads and slips is one call.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ReeceSoil",
    "PublishedRange",
    "STRESS_SHAPE_RANGES",
    "StressShape",
    "Wheel",
    "WheelTable",
    "WongReeceWheelOnSoil",
    "driven_drawbar_pull_n",
    "without_towed_pull",
    "ArcForces",
    "arc_forces",
    "solve",
]

#: Gauss-Legendre nodes and weights on [-1, 1] for each side of the arc (front, rear); 24
#: points per side integrate the stress curves to 1e-6 of the load (tested).
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(24)


@dataclass(frozen=True)
class PublishedRange:
    """Where one soil parameter's value comes from, and the range the literature gives it.

    Attributes:
        low, high: the published range, in the parameter's own unit (its name says which).
        source: the paper, table or data set, and how the value was read or derived.
        fitted: the value was fitted (``source`` names the data; ``low``-``high`` is then the
            search range, and a fit that ends on either bound is a warning, not a result).
    """

    low: float
    high: float
    source: str
    fitted: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ValueError(f"a published range needs finite low <= high, got {self.low!r}, {self.high!r}")

    def holds(self, value: float) -> bool:
        """Whether ``value`` lies in the range (a fitted value must lie strictly inside)."""
        if self.fitted and self.low < self.high:
            return self.low < value < self.high
        return self.low <= value <= self.high


@dataclass(frozen=True)
class ReeceSoil:
    """A soil in the Wong-Reece model (SI units; each preset cites its values).

    Attributes:
        cohesion_pa: Mohr-Coulomb cohesion c, Pa.
        friction_angle_deg: internal friction angle phi, degrees.
        k_c: Reece's cohesive modulus k'_c (dimensionless).
        k_phi: Reece's frictional modulus k'_phi (dimensionless).
        sinkage_exponent: n (dimensionless).
        shear_modulus_m: Janosi-Hanamoto shear deformation modulus K, m.
        density_kg_m3: bulk density rho, kg/m^3.
        shape: where the stresses peak and end on the arc.
        reference_gravity_m_s2: the gravity under which the moduli were measured or derived
            (9.81 for a lab soil; the Moon's for values inferred from lunar traverses).
        weight_in_strength: Reece's law, the soil's weight rho g in its strength under the
            run's gravity (the default). False holds the strength at what it is under
            ``reference_gravity_m_s2`` whatever the gravity, as Bekker's law does: the switch
            that shows what the soil's own weight does (the gravitational offset).
        source: where the values come from, in a line (`rover-sim list` shows it).
        published: each parameter's `PublishedRange`, by field name (the presets carry one
            for every parameter; a plugin soil may carry none).
    """

    cohesion_pa: float
    friction_angle_deg: float
    k_c: float
    k_phi: float
    sinkage_exponent: float
    shear_modulus_m: float
    density_kg_m3: float
    shape: StressShape = field(default_factory=lambda: StressShape())
    source: str = ""
    reference_gravity_m_s2: float = 9.81
    weight_in_strength: bool = True
    published: tuple[tuple[str, PublishedRange], ...] = field(default=(), compare=False, repr=False)

    @property
    def deformable(self) -> bool:
        return True

    @property
    def contact_friction(self) -> float:
        """Coulomb friction of the wheel's contact on this soil, tan phi (as `rover_sim.sim.soil.Soil`'s)."""
        return math.tan(math.radians(self.friction_angle_deg))

    def __post_init__(self) -> None:
        for name in ("cohesion_pa", "k_c", "k_phi"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        for name in ("sinkage_exponent", "shear_modulus_m", "density_kg_m3", "reference_gravity_m_s2"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)!r}")
        if not 0 < self.friction_angle_deg < 60:
            raise ValueError(f"friction_angle_deg must be in (0, 60), got {self.friction_angle_deg!r}")
        if self.sinkage_exponent >= 3:
            raise ValueError(
                f"sinkage_exponent must be < 3 (soils span about 0.5-1.5), got {self.sinkage_exponent!r}"
            )

    def strength_gravity_m_s2(self, gravity_m_s2: float) -> float:
        """The gravity the soil's weight carries its strength under: the run's, or the
        reference gravity where the soil's weight is switched out of its strength."""
        return gravity_m_s2 if self.weight_in_strength else self.reference_gravity_m_s2

    def modulus_pa(self, width_m: float, gravity_m_s2: float) -> float:
        """k = c k'_c + rho g b k'_phi, Pa: the pressure at a sinkage of one wheel width."""
        g = self.strength_gravity_m_s2(gravity_m_s2)
        return self.cohesion_pa * self.k_c + self.density_kg_m3 * g * width_m * self.k_phi

    def parameter(self, name: str) -> float:
        """The value of a parameter a `PublishedRange` may name: a field, or one of the stress shape's."""
        return getattr(self.shape, name) if name in _SHAPE_PARAMETERS else getattr(self, name)

    def out_of_range(self) -> list[str]:
        """The parameters whose value lies outside their published range (or, fitted, on a
        bound of their search range), each as ``name=value not in [low, high]``."""
        bad = []
        for name, published in self.published:
            value = self.parameter(name)
            if not published.holds(value):
                bad.append(f"{name}={value!r} not in [{published.low!r}, {published.high!r}]")
        return bad


@dataclass(frozen=True)
class StressShape:
    """Where the stresses peak and end on the arc (Wong & Reece 1967).

    Attributes:
        max_stress_c1, max_stress_c2: theta_m = (c_1 + c_2 |s|) theta_1. Wong and Reece
            measured c_1 = 0.43, c_2 = 0.32 for sand (their defaults here).
        rear_angle_ratio: theta_2 = -ratio * theta_1, the rebound behind the axle; 0: the
            soil leaves the wheel at the bottom (the usual assumption for sands).
    """

    max_stress_c1: float = 0.43
    max_stress_c2: float = 0.32
    rear_angle_ratio: float = 0.0

    def __post_init__(self) -> None:
        if not (0 < self.max_stress_c1 < 1 and 0 <= self.max_stress_c2 < 1):
            raise ValueError(
                f"max_stress_c1 must be in (0, 1) and max_stress_c2 in [0, 1), got "
                f"{self.max_stress_c1!r}, {self.max_stress_c2!r}"
            )
        if not 0 <= self.rear_angle_ratio < 1:
            raise ValueError(f"rear_angle_ratio must be in [0, 1), got {self.rear_angle_ratio!r}")


#: The stress shape's parameters, as `ReeceSoil.parameter` names them.
_SHAPE_PARAMETERS = ("max_stress_c1", "max_stress_c2", "rear_angle_ratio")

#: The stress shape's published ranges, which every preset on the default shape carries.
STRESS_SHAPE_RANGES: tuple[tuple[str, PublishedRange], ...] = (
    (
        "max_stress_c1",
        PublishedRange(
            0.18,
            0.43,
            "Wong & Reece 1967, Table 1: 0.43 on compact sand, 0.18 on loose sand; 0.40 on a lunar "
            "simulant (Ishigami et al. 2007)",
        ),
    ),
    (
        "max_stress_c2",
        PublishedRange(
            0.15,
            0.32,
            "Wong & Reece 1967, Table 1: 0.32 on both sands; 0.15 on a lunar simulant (Ishigami et al. 2007)",
        ),
    ),
    (
        "rear_angle_ratio",
        PublishedRange(
            0.0, 0.2, "0 for dry sands, which do not spring back behind the axle (Wong 2008, sec. 2.7)"
        ),
    ),
)


@dataclass(frozen=True)
class Wheel:
    """A rigid wheel with optional grousers.

    Attributes:
        radius_m: the rim's radius r, m.
        width_m: b, m.
        grouser_height_m: h, m (0: a smooth rim).
        grouser_shear_ratio: lambda in r_s = r + lambda h (Ding et al. 2011): 1 when the
            soil between the grousers moves with the wheel and shears at their tips.
    """

    radius_m: float
    width_m: float
    grouser_height_m: float = 0.0
    grouser_shear_ratio: float = 1.0

    def __post_init__(self) -> None:
        if not (self.radius_m > 0 and self.width_m > 0 and self.grouser_height_m >= 0):
            raise ValueError(
                f"a wheel needs radius_m > 0, width_m > 0 and grouser_height_m >= 0, got {self!r}"
            )
        if not 0 <= self.grouser_shear_ratio <= 1:
            raise ValueError(f"grouser_shear_ratio must be in [0, 1], got {self.grouser_shear_ratio!r}")

    @property
    def shear_radius_m(self) -> float:
        """r_s = r + lambda h: where the soil shears."""
        return self.radius_m + self.grouser_shear_ratio * self.grouser_height_m


@dataclass(frozen=True)
class ArcForces:
    """The forces over one contact arc, arrays of one shape (N, N m, m, rad).

    Attributes:
        load_n: W, the vertical load the arc carries.
        thrust_n: H, the horizontal component of the shear.
        resistance_n: R, the horizontal component of the normal stress (compaction).
        torque_nm: T, the torque the shear needs from the axle.
        sinkage_m: z = r (1 - cos theta_1).
        entry_angle_rad: theta_1.
    """

    load_n: np.ndarray
    thrust_n: np.ndarray
    resistance_n: np.ndarray
    torque_nm: np.ndarray
    sinkage_m: np.ndarray
    entry_angle_rad: np.ndarray

    @property
    def drawbar_pull_n(self) -> np.ndarray:
        """DP = H - R."""
        return self.thrust_n - self.resistance_n


def _side(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss nodes (..., q) on [lower, upper] and their weights, scaled."""
    half = 0.5 * (upper - lower)[..., None]
    middle = 0.5 * (upper + lower)[..., None]
    return middle + half * _NODES, half * _WEIGHTS


def arc_forces(
    soil: ReeceSoil,
    wheel: Wheel,
    entry_angle_rad: np.ndarray | float,
    slip: np.ndarray | float,
    *,
    gravity_m_s2: float,
    shape: StressShape | None = None,
) -> ArcForces:
    """The forces of the arc that ends at ``entry_angle_rad`` (theta_1, > 0) at ``slip``
    (1 - v / (omega r_s), signed: negative for a braked wheel); broadcast together.
    ``shape``: where the stresses peak and end (default: the soil's)."""
    shape = soil.shape if shape is None else shape
    theta_1, s = np.broadcast_arrays(
        np.asarray(entry_angle_rad, dtype=np.float64), np.asarray(slip, dtype=np.float64)
    )
    r, b, r_s = wheel.radius_m, wheel.width_m, wheel.shear_radius_m
    n = soil.sinkage_exponent
    scale = soil.modulus_pa(b, gravity_m_s2) * (r / b) ** n
    theta_m = np.minimum(shape.max_stress_c1 + shape.max_stress_c2 * np.abs(s), 0.999) * theta_1
    theta_2 = -shape.rear_angle_ratio * theta_1
    cos_1, sin_1 = np.cos(theta_1)[..., None], np.sin(theta_1)[..., None]
    tan_phi = math.tan(math.radians(soil.friction_angle_deg))

    def stresses(theta: np.ndarray, front: bool) -> tuple[np.ndarray, np.ndarray]:
        if front:
            equivalent = theta
        else:  # the rear side mapped onto the front one (Wong & Reece 1967)
            span = (theta_m - theta_2)[..., None]
            equivalent = (
                theta_1[..., None] - (theta - theta_2[..., None]) / span * (theta_1 - theta_m)[..., None]
            )
        sigma = scale * np.maximum(np.cos(equivalent) - cos_1, 0.0) ** n
        j = r_s * ((theta_1[..., None] - theta) - (1.0 - s[..., None]) * (sin_1 - np.sin(theta)))
        tau = np.sign(j) * (soil.cohesion_pa + sigma * tan_phi) * -np.expm1(-np.abs(j) / soil.shear_modulus_m)
        return sigma, tau

    load = np.zeros(theta_1.shape)
    thrust = np.zeros(theta_1.shape)
    resistance = np.zeros(theta_1.shape)
    torque = np.zeros(theta_1.shape)
    for front, (lower, upper) in ((True, (theta_m, theta_1)), (False, (theta_2, theta_m))):
        theta, weight = _side(lower, upper)
        sigma, tau = stresses(theta, front)
        cos, sin = np.cos(theta), np.sin(theta)
        load += b * np.sum(weight * (sigma * r * cos + tau * r_s * sin), axis=-1)
        thrust += b * r_s * np.sum(weight * tau * cos, axis=-1)
        resistance += b * r * np.sum(weight * sigma * sin, axis=-1)
        torque += b * r_s * r_s * np.sum(weight * tau, axis=-1)
    return ArcForces(
        load_n=load,
        thrust_n=thrust,
        resistance_n=resistance,
        torque_nm=torque,
        sinkage_m=r * (1.0 - np.cos(theta_1)),
        entry_angle_rad=theta_1,
    )


#: The deepest entry angle `solve` searches: the wheel sunk to 1 - cos(70 deg) = 66 % of its radius.
MAX_ENTRY_ANGLE_RAD = math.radians(70.0)


def solve(
    soil: ReeceSoil,
    wheel: Wheel,
    load_n: np.ndarray | float,
    slip: np.ndarray | float,
    *,
    gravity_m_s2: float,
    shape: StressShape | None = None,
    relative_tolerance: float = 1e-9,
) -> ArcForces:
    """The arc that carries ``load_n`` (N, > 0) at ``slip``, to ``relative_tolerance``:
    bisection on theta_1, with the load increasing in the entry angle. Loads the deepest arc cannot carry get that arc
    (its ``load_n`` says what it carries).

    Raises:
        ValueError: a load that is not positive and finite.
    """
    target, s = np.broadcast_arrays(np.asarray(load_n, dtype=np.float64), np.asarray(slip, dtype=np.float64))
    if not np.all(np.isfinite(target) & (target > 0)):
        raise ValueError(f"load_n must be finite and > 0, got {load_n!r}")
    low = np.full(target.shape, 1e-9)
    high = np.full(target.shape, MAX_ENTRY_ANGLE_RAD)
    # 60 halvings take the angle to 1e-18 rad; stop earlier once every load is met.
    for _ in range(60):
        middle = 0.5 * (low + high)
        carried = arc_forces(soil, wheel, middle, s, gravity_m_s2=gravity_m_s2, shape=shape).load_n
        below = carried < target
        low = np.where(below, middle, low)
        high = np.where(below, high, middle)
        if np.all(np.abs(carried - target) <= relative_tolerance * target):
            break
    return arc_forces(soil, wheel, 0.5 * (low + high), s, gravity_m_s2=gravity_m_s2, shape=shape)


def driven_drawbar_pull_n(
    soil: ReeceSoil,
    wheel: Wheel,
    load_n: np.ndarray | float,
    slip: np.ndarray | float,
    *,
    gravity_m_s2: float,
) -> np.ndarray:
    """The drawbar pull the simulation's wheel delivers, N: DP(s) - max(DP(0), 0).

    A deeply sunk wheel of this model pulls even when towed (s = 0: its shear displacement
    is positive along the whole arc), which no towed wheel does; the coupling
    (`WheelTable`) drops that pull, and so does every fit and check against it."""
    target, s = np.broadcast_arrays(np.asarray(load_n, dtype=np.float64), np.asarray(slip, dtype=np.float64))
    pull = solve(soil, wheel, target, s, gravity_m_s2=gravity_m_s2).drawbar_pull_n
    towed = solve(soil, wheel, target, np.zeros_like(s), gravity_m_s2=gravity_m_s2).drawbar_pull_n
    return without_towed_pull(pull, towed)


def without_towed_pull(pull_n: np.ndarray, towed_pull_n: np.ndarray) -> np.ndarray:
    """``pull_n`` less the pull the same wheel would have towed (s = 0), where it has one."""
    return pull_n - np.maximum(towed_pull_n, 0.0)


#: The table's slips: dense near zero, where the thrust curve bends most.
TABLE_SLIPS = tuple(
    float(s)
    for s in np.unique(
        np.round(
            np.concatenate(
                [
                    np.linspace(-0.9, -0.1, 9),
                    np.linspace(-0.08, 0.08, 17),
                    np.linspace(0.1, 0.95, 18),
                ]
            ),
            6,
        )
    )
)
#: The table's loads, as multiples of the wheel's static load (geometric spacing).
TABLE_LOAD_FACTORS = tuple(float(f) for f in np.geomspace(0.02, 6.0, 36))


class WheelTable:
    """One wheel on one soil under one gravity: the Wong-Reece forces tabulated once over
    loads and slips, and read back by bilinear interpolation (in log load and slip) at the
    cost of a few microseconds, as `rover_sim.sim.wheels.WheelSoilCoupling` needs each
    soil update.

    The coupling splits the drawbar pull into a thrust that vanishes at zero slip and a
    resistance that does not depend on it: thrust(s) = DP(s) - DP(0) and resistance =
    -DP(0), the pull a towed wheel (s = 0) needs (Wong 2008 calls it the wheel's motion
    resistance). Their difference is the Wong-Reece drawbar pull at every slip, except
    where the model's towed wheel would pull by itself (deep sinkage): that pull is dropped,
    and the resistance is zero. The torque the motor pays is the model's own, T(s).
    """

    def __init__(
        self,
        soil: ReeceSoil,
        wheel: Wheel,
        *,
        gravity_m_s2: float,
        static_load_n: float,
        shape: StressShape | None = None,
    ) -> None:
        if not (math.isfinite(static_load_n) and static_load_n > 0):
            raise ValueError(f"static_load_n must be finite and > 0, got {static_load_n!r}")
        self.soil, self.wheel, self.shape = soil, wheel, soil.shape if shape is None else shape
        self.gravity_m_s2 = float(gravity_m_s2)
        loads = static_load_n * np.array(TABLE_LOAD_FACTORS)
        slips = np.array(TABLE_SLIPS)
        forces = solve(
            soil, wheel, loads[:, None], slips[None, :], gravity_m_s2=gravity_m_s2, shape=self.shape
        )
        zero = int(np.flatnonzero(slips == 0.0)[0])
        pull = forces.drawbar_pull_n
        towed = pull[:, zero : zero + 1]
        # A deeply sunk wheel of this model pulls even at zero slip (its shear displacement
        # is positive along the whole arc at s = 0), which no towed wheel does: that pull is
        # dropped, so the thrust is zero at zero slip in every case and the resistance never
        # pushes.
        resistance = np.maximum(-towed, 0.0)
        thrust = without_towed_pull(pull, towed) + resistance  # = pull - towed
        # Thrust per unit slip; at s = 0 the slope of the thrust curve through its neighbours.
        with np.errstate(divide="ignore", invalid="ignore"):
            per_slip = np.where(slips != 0.0, thrust / slips, 0.0)
        per_slip[:, zero] = (thrust[:, zero + 1] - thrust[:, zero - 1]) / (slips[zero + 1] - slips[zero - 1])
        self._log_loads = np.log(loads).tolist()
        self._slips = slips.tolist()
        self._rows = [
            list(zip(*columns, strict=True))
            for columns in zip(
                forces.sinkage_m.tolist(),
                thrust.tolist(),
                np.broadcast_to(resistance, thrust.shape).tolist(),
                forces.torque_nm.tolist(),
                np.maximum(per_slip, 0.0).tolist(),
                strict=True,
            )
        ]
        self.radius_m = wheel.radius_m

    def lookup(self, load_n: float, slip: float) -> tuple[float, float, float, float, float]:
        """(sinkage m, thrust N, resistance N, torque N m, thrust per unit slip N) at
        ``load_n`` and ``slip``, interpolated; loads beyond the table scale its ends
        linearly, slips beyond it take its end values."""
        if load_n <= 0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        log_loads, slips = self._log_loads, self._slips
        x = math.log(load_n)
        scale = 1.0
        if x <= log_loads[0]:
            scale, x = load_n / math.exp(log_loads[0]), log_loads[0]
        elif x >= log_loads[-1]:
            scale, x = load_n / math.exp(log_loads[-1]), log_loads[-1]
        i = min(max(bisect_right(log_loads, x) - 1, 0), len(log_loads) - 2)
        u = (x - log_loads[i]) / (log_loads[i + 1] - log_loads[i])
        s = min(max(slip, slips[0]), slips[-1])
        k = min(max(bisect_right(slips, s) - 1, 0), len(slips) - 2)
        v = (s - slips[k]) / (slips[k + 1] - slips[k])
        low, high = self._rows[i], self._rows[i + 1]
        w_a, w_b, w_c, w_d = (1 - u) * (1 - v), (1 - u) * v, u * (1 - v), u * v
        # Each column's bilinear sum, in the same order; the corners zipped rather than indexed
        # column by column (the coupling reads this for every wheel at every soil update).
        z, thrust, resistance, torque, per_slip = [
            w_a * a + w_b * b + w_c * c + w_d * d
            for a, b, c, d in zip(low[k], low[k + 1], high[k], high[k + 1], strict=True)
        ]
        # Forces scale with the load past the table's ends; sinkage is held at the end's.
        return z, scale * thrust, scale * resistance, scale * torque, scale * per_slip


class WongReeceWheelOnSoil:
    """A `WheelTable` in the shape the coupling and the cost prior read
    (`rover_sim.sim.soil.WheelOnSoil.terms`), and the torque the soil takes from the motor."""

    def __init__(self, table: WheelTable) -> None:
        self.table = table
        self.radius_m = table.wheel.radius_m
        self.shear_radius_m = table.wheel.shear_radius_m

    def terms(self, load_n: float, slip: float) -> tuple[float, float, float, float, float, float]:
        """(sinkage m, contact length m, thrust N, resistance N, bulldozing N (none: the
        Wong-Reece arc has no wedge ahead of it), thrust per unit slip N)."""
        return self.terms_and_torque(load_n, slip)[:6]

    def terms_and_torque(
        self, load_n: float, slip: float
    ) -> tuple[float, float, float, float, float, float, float]:
        """`terms` followed by `torque_nm`, from one table lookup: the coupling reads both
        for every wheel at every soil update."""
        z, thrust, resistance, torque, per_slip = self.table.lookup(load_n, slip)
        r = self.radius_m
        length = r * math.acos(max(-1.0, 1.0 - z / r))
        return z, length, thrust, resistance, 0.0, per_slip, torque

    def torque_nm(self, load_n: float, slip: float) -> float:
        """The driving torque the arc needs at ``load_n`` and ``slip``, N m (Wong-Reece T)."""
        return self.table.lookup(load_n, slip)[3]
