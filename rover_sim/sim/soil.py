"""Wheel-soil relations: how loose ground carries, resists and pushes a rigid wheel.

The classic semi-empirical terramechanics of a rigid wheel on deformable soil, in closed
form so that six wheels cost a few microseconds per control period:

- **Sinkage** from the wheel's normal load through Bekker's pressure-sinkage relation
  p = (k_c / b + k_phi) z^n, integrated over a rigid wheel's contact arc (Bekker 1969,
  *Introduction to Terrain-Vehicle Systems*; Wong, *Theory of Ground Vehicles*, 4th ed.,
  2008, section 2.4, eq. 2.62 ("static sinkage of a rigid wheel")).
- **Slip sinkage**: a driven wheel digs in as it slips. Lyasko's relation scales the static
  sinkage by (1 + i) / (1 - 0.5 i) at slip i (M. Lyasko, "Slip sinkage effect in
  soil-vehicle mechanics", *J. Terramechanics* 47(1), 2010, 21-31).
- **Thrust** from the Janosi-Hanamoto shear-stress relation
  tau = (c + p tan phi)(1 - exp(-j / K)), with the shear displacement j growing linearly
  along a contact patch of length L at slip i, integrated over the patch
  (Janosi & Hanamoto 1961; Wong 2008, eq. 2.56):
  H = (A c + W tan phi) [1 - K / (i L) (1 - exp(-i L / K))].
- **Compaction resistance**, the work of pressing a rut of depth z:
  R_c = b (k_c / b + k_phi) z^(n + 1) / (n + 1) (Bekker; Wong 2008, eq. 2.64).
- **Bulldozing resistance**, the soil pushed ahead of a sunken wheel, from passive earth
  pressure with Terzaghi's bearing-capacity factors (Bekker; Wong 2008, eq. 2.68 with
  Hegedus's coefficients K_pc = (N_c - tan phi) cos^2 phi and
  K_pgamma = (2 N_gamma / tan phi + 1) cos^2 phi):
  R_b = b (0.67 c z K_pc + 0.5 z^2 gamma K_pgamma), gamma = rho g.

A wheel's drawbar pull is H - R_c - R_b. Gravity enters twice: through the load, and
through the soil's own weight (gamma) in the bulldozing term, which is why a test on
Earth with a lightened rover is not a test on the Moon.

`RigidContact` is the other kind of ground: MuJoCo's rigid Coulomb contact, the ground
every run had before soils existed, kept so that those runs stay reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

from rover_sim.errors import UserError
from rover_sim.registry import resolve
from rover_sim.sim.wong_reece import (
    STRESS_SHAPE_RANGES,
    PublishedRange,
    ReeceSoil,
    Wheel,
    WheelTable,
    WongReeceWheelOnSoil,
)

if TYPE_CHECKING:  # rover.py imports this module
    from rover_sim.sim.rover import RoverSpec

__all__ = [
    "Soil",
    "RigidContact",
    "Ground",
    "RIGID",
    "LUNAR_REGOLITH",
    "GRC_1",
    "DRY_SAND",
    "GRC_3",
    "JSC_1A",
    "MARS_REGOLITH",
    "MOON_GRAVITY_M_S2",
    "bekker_to_reece",
    "bekker_equivalent",
    "WheelSoil",
    "wheel_soil",
    "thrust_n",
    "static_sinkage_m",
    "thrust_fraction",
    "WheelOnSoil",
    "bulldozing_per_width",
    "make_soil",
    "SoilDraw",
    "drawn_soil",
    "wheel_model",
    "rover_wheel_model",
]

#: Slip beyond which the slip-sinkage relation is held at its value (it diverges at i = 2).
SLIP_SINKAGE_LIMIT = 1.0


@dataclass(frozen=True)
class RigidContact:
    """MuJoCo's rigid contact with the rover preset's Coulomb friction: no sinkage, and
    slip only where the needed traction exceeds friction times load."""

    @property
    def deformable(self) -> bool:
        return False


RIGID = RigidContact()


@dataclass(frozen=True)
class Soil:
    """A deformable soil's Bekker-Wong parameters.

    Attributes:
        cohesion_pa: Mohr-Coulomb cohesion c.
        friction_angle_deg: internal friction angle phi.
        k_c_n_m_n1: Bekker cohesive modulus of deformation k_c, N / m^(n+1).
        k_phi_n_m_n2: Bekker frictional modulus of deformation k_phi, N / m^(n+2).
        sinkage_exponent: Bekker exponent n (dimensionless).
        shear_modulus_m: Janosi-Hanamoto shear deformation modulus K: the shear
            displacement at which the shear stress reaches 63 % of its limit.
        density_kg_m3: bulk density (the soil's weight, gamma = rho g, in bulldozing).
        bulldozing: whether the wheel also pushes a wedge of soil ahead of it (Bekker's
            bulldozing resistance). Off in the presets: at their sinkages (millimetres)
            its cohesion term, linear in sinkage, dominates: on lunar regolith at lunar
            gravity it alone costs a Sojourner wheel a third of its load, more than the
            thrust the soil gives it at any slip, so the rover could not drive on flat
            ground. Bekker derived it for blades and for wheels that sink deep.
        slip_sinkage: whether sinkage grows with slip (Lyasko 2010). Off in the presets:
            against the MGRU3 slope data it makes resistance grow too fast with slip (the
            slope bench shows it with a plugin soil).
        source: where the values come from.
    """

    cohesion_pa: float
    friction_angle_deg: float
    k_c_n_m_n1: float
    k_phi_n_m_n2: float
    sinkage_exponent: float
    shear_modulus_m: float
    density_kg_m3: float
    bulldozing: bool = False
    slip_sinkage: bool = False
    source: str = ""

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if item.name in ("bulldozing", "slip_sinkage", "source"):
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"soil {item.name} must be a finite number, got {value!r}")
        positive = ("sinkage_exponent", "shear_modulus_m", "density_kg_m3")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"soil {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("cohesion_pa", "k_c_n_m_n1", "k_phi_n_m_n2"):
            if getattr(self, name) < 0:
                raise ValueError(f"soil {name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 < self.friction_angle_deg < 60:
            raise ValueError(
                f"soil friction_angle_deg must be in (0, 60) degrees, got {self.friction_angle_deg!r}"
            )
        if self.sinkage_exponent >= 3:
            raise ValueError(
                f"soil sinkage_exponent must be < 3 (Bekker's wheel formula), got {self.sinkage_exponent!r}"
            )

    @property
    def deformable(self) -> bool:
        return True

    @property
    def contact_friction(self) -> float:
        """Coulomb friction of the wheel-ground contact on this soil: tan phi, the soil's own
        shear limit per unit load. Along the wheel the soil model's thrust stays below it, so
        the rim rolls; across the wheel it is the soil's resistance to side slip."""
        return math.tan(math.radians(self.friction_angle_deg))

    def shear_limit(self, load_n: float, area_m2: float) -> float:
        """Largest shear force the contact can carry, A c + W tan phi, N."""
        return area_m2 * self.cohesion_pa + load_n * self.contact_friction


#: The ground under the wheels: the rigid contact, a Bekker-Wong soil in closed form, or a
#: Wong-Reece soil (`rover_sim.sim.wong_reece`).
Ground = Soil | RigidContact | ReeceSoil


@dataclass(frozen=True)
class WheelSoil:
    """One wheel's soil terms at one load and slip (forces in N, lengths in m)."""

    sinkage_m: float
    contact_length_m: float
    thrust_n: float
    compaction_n: float
    bulldozing_n: float

    @property
    def resistance_n(self) -> float:
        return self.compaction_n + self.bulldozing_n

    @property
    def drawbar_pull_n(self) -> float:
        return self.thrust_n - self.resistance_n


def static_sinkage_m(soil: Soil, load_n: float, *, radius_m: float, width_m: float) -> float:
    """Sinkage of a rigid wheel under ``load_n`` at rest (Bekker; Wong 2008, eq. 2.62), m."""
    return WheelOnSoil(soil, radius_m=radius_m, width_m=width_m, gravity_m_s2=0.0).static_sinkage_m(load_n)


def _fraction_and_ratio(x: float) -> tuple[float, float]:
    """(f, f / x) with f = 1 - (1 - e^-x) / x: the Janosi-Hanamoto shear stress averaged
    over a patch whose far end has sheared x shear moduli (x = i L / K), as a fraction of
    its limit. Near 0 both come from the series f = x/2 - x^2/6 + x^3/24, which avoids
    the cancellation and gives f / x its limit 1/2."""
    if x < 1e-3:
        return x / 2 - x * x / 6 + x**3 / 24, 0.5 - x / 6 + x * x / 24
    fraction = 1.0 - (-math.expm1(-x)) / x
    return fraction, fraction / x


def thrust_fraction(x: float) -> float:
    """1 - (1 - e^-x) / x: the mean shear stress over the patch as a fraction of its limit."""
    return _fraction_and_ratio(x)[0]


def _thrust(shear_limit_n: float, slip: float, length_per_modulus: float) -> tuple[float, float]:
    """(thrust H, thrust per unit slip H / s) in N for a patch of L / K = ``length_per_modulus``."""
    fraction, ratio = _fraction_and_ratio(abs(slip) * length_per_modulus)
    return math.copysign(shear_limit_n * fraction, slip), shear_limit_n * length_per_modulus * ratio


def thrust_n(shear_limit_n: float, slip: float, contact_length_m: float, shear_modulus_m: float) -> float:
    """Janosi-Hanamoto thrust over a patch of ``contact_length_m`` at ``slip`` (signed), N.

    Odd in slip: a wheel turning slower than it rolls (skid, slip < 0) is braked by the soil.
    """
    return _thrust(shear_limit_n, slip, contact_length_m / shear_modulus_m)[0]


def _bulldozing_coefficients(soil: Soil, gravity_m_s2: float) -> tuple[float, float]:
    """(a, b) of the bulldozing resistance per metre of width, a z + b z^2 (Bekker; Wong
    2008, eq. 2.68, with Terzaghi's factors N_q = e^(pi tan phi) tan^2(45 + phi / 2),
    N_c = (N_q - 1) cot phi and N_gamma = 2 (N_q + 1) tan phi)."""
    phi = math.radians(soil.friction_angle_deg)
    tan_phi = math.tan(phi)
    n_q = math.exp(math.pi * tan_phi) * math.tan(math.pi / 4 + phi / 2) ** 2
    n_c = (n_q - 1.0) / tan_phi
    n_gamma = 2.0 * (n_q + 1.0) * tan_phi
    cos2 = math.cos(phi) ** 2
    k_pc = (n_c - tan_phi) * cos2
    k_pgamma = (2.0 * n_gamma / tan_phi + 1.0) * cos2
    gamma = soil.density_kg_m3 * gravity_m_s2
    return 0.67 * soil.cohesion_pa * k_pc, 0.5 * gamma * k_pgamma


def bulldozing_per_width(soil: Soil, sinkage_m: float, gravity_m_s2: float) -> float:
    """Bulldozing resistance per metre of wheel width at ``sinkage_m``, N/m (whether or not
    ``soil.bulldozing`` is on)."""
    a, b = _bulldozing_coefficients(soil, gravity_m_s2)
    return a * sinkage_m + b * sinkage_m**2


class WheelOnSoil:
    """One wheel (radius, width) on one soil under one gravity, with every factor that does
    not depend on load or slip worked out once: `terms` is the per-period computation of
    the coupling, in plain floats, and `wheel_soil` is `terms` as a `WheelSoil`."""

    def __init__(self, soil: Soil, *, radius_m: float, width_m: float, gravity_m_s2: float) -> None:
        n = soil.sinkage_exponent
        modulus = soil.k_c_n_m_n1 / width_m + soil.k_phi_n_m_n2
        self.soil = soil
        self.radius_m = radius_m
        self._sinkage_scale = 3.0 / ((3.0 - n) * width_m * modulus * math.sqrt(2.0 * radius_m))
        self._sinkage_power = 2.0 / (2.0 * n + 1.0)
        self._compaction_scale = width_m * modulus / (n + 1.0)
        self._compaction_power = n + 1.0
        self._width_m = width_m
        self._shear_limit = soil.shear_limit  # one definition of A c + W tan phi
        a, b = _bulldozing_coefficients(soil, gravity_m_s2) if soil.bulldozing else (0.0, 0.0)
        self._bulldozing = (width_m * a, width_m * b)
        self._shear_modulus_m = soil.shear_modulus_m
        self._slip_sinkage = soil.slip_sinkage

    def static_sinkage_m(self, load_n: float) -> float:
        """Bekker's rigid-wheel sinkage, z = [3 W / ((3 - n) b k sqrt(D))]^(2 / (2n + 1)), m."""
        return (self._sinkage_scale * load_n) ** self._sinkage_power if load_n > 0 else 0.0

    def terms(self, load_n: float, slip: float) -> tuple[float, float, float, float, float, float]:
        """(sinkage m, contact length m, thrust N, compaction N, bulldozing N, thrust per
        unit slip H / s N) under ``load_n`` at ``slip`` (signed)."""
        if load_n <= 0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        r = self.radius_m
        z = self.static_sinkage_m(load_n)
        if self._slip_sinkage and slip > 0:
            i = min(slip, SLIP_SINKAGE_LIMIT)
            z *= (1.0 + i) / (1.0 - 0.5 * i)
        z = min(z, r)
        # Contact arc from the bottom of the wheel to where the soil meets it (entry angle).
        length = r * math.acos(1.0 - z / r)
        limit = self._shear_limit(load_n, self._width_m * length)
        thrust, per_slip = _thrust(limit, slip, length / self._shear_modulus_m)
        compaction = self._compaction_scale * z**self._compaction_power
        bulldozing = self._bulldozing[0] * z + self._bulldozing[1] * z * z
        return z, length, thrust, compaction, bulldozing, per_slip


def wheel_soil(
    soil: Soil, load_n: float, slip: float, *, radius_m: float, width_m: float, gravity_m_s2: float
) -> WheelSoil:
    """The soil terms of one wheel under ``load_n`` at ``slip`` (signed; 1 - v / (omega r))."""
    wheel = WheelOnSoil(soil, radius_m=radius_m, width_m=width_m, gravity_m_s2=gravity_m_s2)
    return WheelSoil(*wheel.terms(load_n, slip)[:5])


#: The Moon's surface gravity, m/s^2: the gravity lunar-traverse values were inferred under.
MOON_GRAVITY_M_S2 = 1.62


def _preset(
    source: str,
    *,
    reference_gravity_m_s2: float = 9.81,
    **parameters: tuple[float, PublishedRange],
) -> ReeceSoil:
    """A built-in `ReeceSoil` from ``name=(value, PublishedRange)`` for each of its numeric
    parameters, on Wong and Reece's stress shape for sand (whose ranges it carries too)."""
    values = {name: value for name, (value, _) in parameters.items()}
    published = tuple((name, published) for name, (_, published) in parameters.items())
    return ReeceSoil(
        **values,
        source=source,
        reference_gravity_m_s2=reference_gravity_m_s2,
        published=published + STRESS_SHAPE_RANGES,
    )


def bekker_to_reece(
    k_c_n_m_n1: float,
    k_phi_n_m_n2: float,
    *,
    sinkage_exponent: float,
    cohesion_pa: float,
    density_kg_m3: float,
    gravity_m_s2: float,
    plate_width_m: float,
) -> tuple[float, float]:
    """Reece's (k'_c, k'_phi) that give Bekker's pressure (k_c / b + k_phi) z^n at width b
    and gravity g: k'_c = k_c b^(n-1) / c, k'_phi = k_phi b^(n-1) / (rho g) (term by term;
    exact at every width when n = 1). k'_c is 0 for a cohesionless soil."""
    scale = plate_width_m ** (sinkage_exponent - 1.0)
    k_c = k_c_n_m_n1 * scale / cohesion_pa if cohesion_pa > 0 else 0.0
    return k_c, k_phi_n_m_n2 * scale / (density_kg_m3 * gravity_m_s2)


def bekker_equivalent(soil: ReeceSoil, *, width_m: float, gravity_m_s2: float) -> Soil:
    """The closed-form Bekker-Wong `Soil` with ``soil``'s pressure under a wheel ``width_m``
    wide at ``gravity_m_s2`` (k_c = c k'_c b^(1-n), k_phi = rho g k'_phi b^(1-n)) and its shear
    strength: what the Wong-Reece arc adds over the closed form, with the soil held alike."""
    scale = width_m ** (1.0 - soil.sinkage_exponent)
    g = soil.strength_gravity_m_s2(gravity_m_s2)
    return Soil(
        cohesion_pa=soil.cohesion_pa,
        friction_angle_deg=soil.friction_angle_deg,
        k_c_n_m_n1=soil.cohesion_pa * soil.k_c * scale,
        k_phi_n_m_n2=soil.density_kg_m3 * g * soil.k_phi * scale,
        sinkage_exponent=soil.sinkage_exponent,
        shear_modulus_m=soil.shear_modulus_m,
        density_kg_m3=soil.density_kg_m3,
        source=f"closed-form equivalent at b = {width_m:g} m, g = {gravity_m_s2:g} m/s^2 of: {soil.source}",
    )


#: Bekker's lunar soil (Bekker 1969; the set Wong tabulates, Terramechanics and Off-Road
#: Vehicle Engineering, 2nd ed., 2010, and that lunar-rover studies since the LRV use):
#: k_c = 1.4 kN/m^2, k_phi = 820 kN/m^3, n = 1, K = 1.78 cm, with the cohesion and
#: friction angle the Apollo 17 LRV's tracks gave (0.17 kPa, 35 deg; Mitchell et al., NASA
#: SP-330, 1973). Those moduli describe the soil on the Moon, so Reece's form takes them at
#: lunar gravity (`bekker_to_reece`, exact at n = 1): the same pressures as Bekker's law on
#: the Moon, and a soil that would be stiffer under Earth's gravity.
_LUNAR_K_C, _LUNAR_K_PHI = bekker_to_reece(
    1.4e3, 820e3, sinkage_exponent=1.0, cohesion_pa=170.0, density_kg_m3=1600.0,
    gravity_m_s2=MOON_GRAVITY_M_S2, plate_width_m=0.2,
)  # fmt: skip
LUNAR_REGOLITH = _preset(
    "Apollo in situ: c and phi from the Apollo 17 LRV tracks (NASA SP-330), density from the Lunar "
    "Sourcebook ch. 9, Bekker's lunar moduli (Wong 2010) at lunar gravity",
    reference_gravity_m_s2=MOON_GRAVITY_M_S2,
    cohesion_pa=(170.0, PublishedRange(
        100.0, 1000.0, "Apollo LRV tracks 0-0.29 kPa (A15), 0.17 (A17); Lunar Sourcebook ch. 9: 0.1-1 kPa near the surface")),
    friction_angle_deg=(35.0, PublishedRange(
        30.0, 50.0, "Apollo 17 LRV tracks 35 deg, Apollo 15 LRV 38.5-41 (SP-330, SP-289); Lunar Sourcebook: 30-50 deg")),
    k_c=(_LUNAR_K_C, PublishedRange(
        0.0, 10.0, "Bekker's k_c 1.4 kN/m^2 over the cohesion 0.17 kPa (k'_c = k_c / c at n = 1); 0 for a cohesionless soil")),
    k_phi=(_LUNAR_K_PHI, PublishedRange(
        276.0, 350.0, "Bekker's k_phi 820 kN/m^3 over rho g on the Moon (k'_phi = k_phi / (rho g)), rho over 1,450-1,830 kg/m^3")),
    sinkage_exponent=(1.0, PublishedRange(1.0, 1.0, "Bekker's lunar soil, n = 1 (Wong 2010)")),
    shear_modulus_m=(0.0178, PublishedRange(
        0.01, 0.025, "Bekker's lunar soil 1.78 cm (Wong 2010); 1-2.5 cm for sands (Wong 2008, sec. 2.5)")),
    density_kg_m3=(1600.0, PublishedRange(
        1450.0, 1830.0, "Lunar Sourcebook ch. 9: 1.50 +- 0.05 g/cm^3 at 0-15 cm, 1.58 at 0-30; Apollo 15 LRV tracks 1.63-1.83")),
)  # fmt: skip

#: The Wong-Reece moduli fitted to the TREC single-wheel test on GRC-3 (below), which GRC-1
#: borrows: no Bekker or Reece moduli of GRC-1 are published, and both are NASA Glenn's
#: blends of the same Best Sand (GRC-3 adds a silt), so the slope bench on `grc-1` is a
#: prediction from another soil and another wheel load, never a fit.
GRC3_FIT = {
    "friction_angle_deg": 38.307265625,
    "k_phi": 61.23127161545894,
    "shear_modulus_m": 0.00848522467092602,
    "density_kg_m3": 1639.9231956845238,
}
_GRC3_FIT_SOURCE = (
    "fitted by scripts/calibrate_soil.py to the TREC single-wheel drawbar pull on GRC-3 (5-60 % slip)"
)
#: The fitted moduli as every soil that carries them states them (value, range).
_FITTED_K_PHI = (
    GRC3_FIT["k_phi"],
    PublishedRange(5.0, 2000.0, _GRC3_FIT_SOURCE + "; searched 5-2,000", fitted=True),
)
_FITTED_K = (
    GRC3_FIT["shear_modulus_m"],
    PublishedRange(0.001, 0.05, _GRC3_FIT_SOURCE + "; searched 1-50 mm", fitted=True),
)
#: The sinkage exponent of the soils that borrow GRC-3's fit.
_HELD_LINEAR = (1.0, PublishedRange(1.0, 1.0, "held at Reece's linear law, as GRC-3's fit holds it"))

#: GRC-1 (Oravec, Zeng & Asnani 2010, "Design and characterization of GRC-1: a soil for
#: lunar terramechanics testing in Earth-ambient conditions", J. Terramechanics 47,
#: 361-377), prepared as in the MGRU3 slope tests that Hu et al. (2024, arXiv:2405.11001)
#: simulate: 1,660 kg/m^3 with a friction angle of 33.4 deg and no cohesion (their
#: scripts' GRC-1 at its loosest; 37.2 deg at 1,730 and 38.4 at 1,760). k'_phi and K are
#: GRC-3's fitted ones (`GRC3_FIT`); n = 1 as GRC-3's fit holds it.
GRC_1 = _preset(
    "GRC-1 (Oravec et al. 2010) at Hu et al.'s 1,660 kg/m^3, 33.4 deg, cohesionless; k'_phi and K "
    "from GRC-3's single-wheel fit",
    cohesion_pa=(0.0, PublishedRange(0.0, 0.0, "cohesionless (Oravec et al. 2010; Hu et al. 2024 take c = 0)")),
    friction_angle_deg=(33.4, PublishedRange(
        33.4, 38.4, "33.4 deg at 1,660, 37.2 at 1,730, 38.4 at 1,760 kg/m^3 (the states Hu et al. 2024 simulate)")),
    k_c=(0.0, PublishedRange(0.0, 0.0, "no cohesion, so k'_c does nothing")),
    k_phi=_FITTED_K_PHI,
    sinkage_exponent=_HELD_LINEAR,
    shear_modulus_m=_FITTED_K,
    density_kg_m3=(1660.0, PublishedRange(
        1600.0, 1890.0, "GRC-1's minimum and maximum bulk density, 1.60-1.89 g/cm^3 (Oravec et al. 2010)")),
)  # fmt: skip

#: GRC-3, NASA Glenn's lunar simulant. Published: friction angle 37.8-47.8 deg over
#: 1,520-1,940 kg/m^3 (He, Zeng et al. 2013, "Geotechnical properties of GRC-3 lunar
#: simulant", J. Aerospace Eng. 26(3), 528-534; the states Hu et al. 2024 simulate: 37.8 deg
#: at 1,627, 42.0 at 1,734, 47.8 at 1,839 kg/m^3); cohesion not published (taken as 0, so
#: k'_c does nothing). Fitted by scripts/calibrate_soil.py to the TREC single-wheel drawbar
#: pull on GRC-3 (scripts/data/trec-grc3-single-wheel.csv, slips 5-60 %; mean error 0.025 W,
#: largest 0.057 W), none on a bound of its search range: k'_phi 61.2 (searched 5-2,000), K
#: 8.49 mm (1-50 mm), friction angle 38.3 deg (37.8-38.4: the loosest published state and
#: just above, as drawbar pull does not separate the angle from the moduli), the density
#: along the published states (1,640 kg/m^3). Held: n = 1 (Reece's linear law; drawbar pull
#: does not pin it), and Wong and Reece's stress shape for sand (c_1 0.43, c_2 0.32). The
#: sinkage (about 2 cm under TREC's 171.7 N) is not validated: no sinkage data.
GRC_3 = _preset(
    "GRC-3 (He et al. 2013) in Wong-Reece form; k'_phi, K, phi fitted to the TREC single-wheel test",
    cohesion_pa=(0.0, PublishedRange(0.0, 0.0, "not published (He et al. 2013); taken as cohesionless")),
    friction_angle_deg=(GRC3_FIT["friction_angle_deg"], PublishedRange(
        37.8, 38.4, _GRC3_FIT_SOURCE + "; searched 37.8-38.4 within the published 37.8-47.8 (He et al. 2013)",
        fitted=True)),
    k_c=(0.0, PublishedRange(0.0, 0.0, "no cohesion, so k'_c does nothing")),
    k_phi=_FITTED_K_PHI,
    sinkage_exponent=(1.0, PublishedRange(1.0, 1.0, "held at Reece's linear law (drawbar pull does not pin it)")),
    shear_modulus_m=_FITTED_K,
    density_kg_m3=(GRC3_FIT["density_kg_m3"], PublishedRange(
        1520.0, 1940.0, "He et al. 2013, 1.52-1.94 g/cm^3; here along the published states at the fitted angle")),
)  # fmt: skip

#: JSC-1A, the lunar mare simulant (Orbitec for NASA, 2006), at the state whose shear strength
#: is published: 1,630 kg/m^3, friction angle 42.9-48.8 deg and cohesion 1.4-2.4 kPa from
#: triaxial tests (Alshibli & Hasan 2009, "Strength properties of JSC-1A lunar regolith
#: simulant", J. Geotech. Geoenviron. Eng. 135(5), 673-679). No Bekker or Reece moduli of
#: JSC-1A are published: k'_phi and K are GRC-3's fitted ones (`GRC3_FIT`), and k'_c is 0
#: (the pressure from the soil's weight alone; Wong & Reece's sands span 0-200).
JSC_1A = _preset(
    "JSC-1A at 1,630 kg/m^3 (Alshibli & Hasan 2009: 45.9 deg, 1.9 kPa); k'_phi and K from GRC-3's single-wheel fit",
    cohesion_pa=(1.9e3, PublishedRange(1.4e3, 2.4e3, "Alshibli & Hasan 2009, triaxial, 1.4-2.4 kPa")),
    friction_angle_deg=(45.9, PublishedRange(42.9, 48.8, "Alshibli & Hasan 2009, triaxial, 42.9-48.8 deg")),
    k_c=(0.0, PublishedRange(0.0, 200.0, "not published for JSC-1A; Wong & Reece 1967's sands: 0 (loose) to 200 (compact)")),
    k_phi=_FITTED_K_PHI,
    sinkage_exponent=_HELD_LINEAR,
    shear_modulus_m=_FITTED_K,
    density_kg_m3=(1630.0, PublishedRange(
        1550.0, 2000.0, "Alshibli & Hasan 2009 tested at 1.63 g/cm^3; JSC-1A beds are prepared at 1.55-2.00")),
)  # fmt: skip

#: The Mars Pathfinder landing site's soil, as Sojourner's wheels measured it: friction
#: angle 36.6 deg and cohesion 0.24 kPa site-wide (Rover Team 1997, "Characterization of
#: the Martian surface deposits by the Mars Pathfinder rover, Sojourner", Science 278,
#: 1765-1768); per deposit, 34-39 deg for the cloddy soils and 26-28 deg for the drift,
#: cohesions small (Moore et al. 1999, "Soil-like deposits observed by Sojourner, the
#: Pathfinder rover", JGR 104(E4), 8729-8746). Bulk density 1,500 kg/m^3, within the
#: 1.1-1.6 g/cm^3 of the Viking and Pathfinder sites (Moore & Jakosky 1989, Icarus 81;
#: Moore et al. 1999). No moduli were measured on Mars: k'_phi and K are GRC-3's fitted ones
#: (`GRC3_FIT`), measured under Earth's gravity, so the soil's weight in it is Mars's.
MARS_REGOLITH = _preset(
    "Mars Pathfinder soil (Rover Team 1997: 36.6 deg, 0.24 kPa; Moore et al. 1999); k'_phi and K "
    "from GRC-3's single-wheel fit",
    cohesion_pa=(240.0, PublishedRange(0.0, 300.0, "Rover Team 1997: 0.24 kPa site-wide; Moore et al. 1999: small")),
    friction_angle_deg=(36.6, PublishedRange(
        26.0, 39.0, "Rover Team 1997: 36.6 deg; Moore et al. 1999: 26-28 (drift) to 34-39 (cloddy)")),
    k_c=(0.0, PublishedRange(0.0, 200.0, "not measured on Mars; Wong & Reece 1967's sands: 0 (loose) to 200 (compact)")),
    k_phi=_FITTED_K_PHI,
    sinkage_exponent=_HELD_LINEAR,
    shear_modulus_m=_FITTED_K,
    density_kg_m3=(1500.0, PublishedRange(
        1100.0, 1600.0, "Viking and Pathfinder landing sites, 1.1-1.6 g/cm^3 (Moore & Jakosky 1989; Moore et al. 1999)")),
)  # fmt: skip

#: Dry sand of the US Army Land Locomotion Laboratory, as tabulated by Wong (2008, Theory
#: of Ground Vehicles, 4th ed., Table 2.3 of Bekker parameters): n = 1.1, k_c = 0.99
#: kN/m^(n+1), k_phi = 1528.43 kN/m^(n+2), c = 1.04 kPa, phi = 28 deg, measured on Earth.
#: In Reece's form (`bekker_to_reece`) at a 0.1 m plate (at n = 1.1 the conversion moves by
#: b^0.1, 7 % from a 5 cm to a 30 cm plate, the published ranges below).
_SAND_K_C, _SAND_K_PHI = bekker_to_reece(
    0.99e3, 1528.43e3, sinkage_exponent=1.1, cohesion_pa=1.04e3, density_kg_m3=1600.0,
    gravity_m_s2=9.81, plate_width_m=0.1,
)  # fmt: skip
DRY_SAND = _preset(
    "LLL dry sand (Wong 2008, Table 2.3) in Reece's form; K and density typical of dry sands",
    cohesion_pa=(1.04e3, PublishedRange(1.04e3, 1.04e3, "Wong 2008, Table 2.3")),
    friction_angle_deg=(28.0, PublishedRange(28.0, 28.0, "Wong 2008, Table 2.3")),
    k_c=(_SAND_K_C, PublishedRange(
        0.71, 0.84, "Wong's k_c 0.99 kN/m^2.1 in Reece's form over 5-30 cm plates (k'_c = k_c b^(n-1) / c)")),
    k_phi=(_SAND_K_PHI, PublishedRange(
        72.0, 86.0, "Wong's k_phi 1,528.43 kN/m^3.1 in Reece's form over 5-30 cm plates at 1,600 kg/m^3")),
    sinkage_exponent=(1.1, PublishedRange(1.1, 1.1, "Wong 2008, Table 2.3")),
    shear_modulus_m=(0.01, PublishedRange(0.01, 0.025, "Wong 2008, sec. 2.5: 1-2.5 cm for dry sands")),
    density_kg_m3=(1600.0, PublishedRange(1500.0, 1700.0, "dry quartz sands, loose to medium dense")),
)  # fmt: skip


def wheel_model(
    soil: Soil | ReeceSoil,
    *,
    radius_m: float,
    width_m: float,
    gravity_m_s2: float,
    grouser_height_m: float = 0.0,
    static_load_n: float | None = None,
) -> WheelOnSoil | WongReeceWheelOnSoil:
    """One wheel's soil terms (``terms(load_n, slip)``) on ``soil``: Bekker-Wong in closed
    form for a `Soil`; for a `ReeceSoil`, the Wong-Reece arc tabulated around
    ``static_load_n`` (N, the wheel's share of the rover's weight), on a rim of
    ``radius_m - grouser_height_m`` with its grousers."""
    if isinstance(soil, Soil):
        return WheelOnSoil(soil, radius_m=radius_m, width_m=width_m, gravity_m_s2=gravity_m_s2)
    if static_load_n is None:
        raise ValueError("a Wong-Reece wheel needs static_load_n, the load its table is built around")
    wheel = Wheel(radius_m=radius_m - grouser_height_m, width_m=width_m, grouser_height_m=grouser_height_m)
    return WongReeceWheelOnSoil(
        WheelTable(soil, wheel, gravity_m_s2=gravity_m_s2, static_load_n=static_load_n)
    )


def rover_wheel_model(
    rover: RoverSpec, soil: Soil | ReeceSoil, *, gravity_m_s2: float
) -> WheelOnSoil | WongReeceWheelOnSoil:
    """`wheel_model` for one wheel of ``rover`` (its radius, width and grousers), tabulated
    around its share of the rover's weight under ``gravity_m_s2``: the wheel the coupling, the
    cost prior and the slope bench all read."""
    return wheel_model(
        soil,
        radius_m=rover.wheel_radius_m,
        width_m=rover.wheel_width_m,
        gravity_m_s2=gravity_m_s2,
        grouser_height_m=rover.grouser_height_m,
        static_load_n=rover.total_mass_kg * gravity_m_s2 / len(rover.wheel_names),
    )


#: How each parameter moves with the soil's relative density in a draw (`drawn_soil`): +1
#: with it, -1 against it; a parameter not named is drawn on its own. Denser regolith is
#: stronger, in both cohesion and friction angle (Carrier, Olhoeft & Mendell 1991, *Lunar
#: Sourcebook*, sec. 9.1, cohesion and friction angle of lunar soil against its relative
#: density, from the Apollo soil mechanics experiments), stiffer in pressure-sinkage (Wong 2008, sec.
#: 2.4: moduli rise with compaction), reaches its shear strength at a shorter shear
#: displacement (a smaller K: Wong 2008, sec. 2.5, dense against loose sand), and peaks its
#: normal stress further forward on the arc (Wong & Reece 1967, Table 1: c1 0.43 on compact
#: sand, 0.18 on loose).
DENSITY_TRENDS: dict[str, int] = {
    "density_kg_m3": 1,
    "friction_angle_deg": 1,
    "cohesion_pa": 1,
    "k_c": 1,
    "k_phi": 1,
    "shear_modulus_m": -1,
    "max_stress_c1": 1,
}
#: A range spanning at least this ratio (high / low, low > 0) is drawn evenly in its logarithm.
LOG_DRAW_RATIO = 10.0


@dataclass(frozen=True)
class SoilDraw:
    """One soil drawn from a preset's published ranges (`drawn_soil`).

    Attributes:
        relative_density: the draw's quantile of density, 0 (the loosest the ranges allow)
            to 1 (the densest), which sets every parameter of `DENSITY_TRENDS`.
        parameters: every drawn parameter's value, by the name its `PublishedRange` has
            (units in the names; a fitted parameter and a range of one value keep the preset's).
        held: the parameters kept at the preset's value, with why.
    """

    relative_density: float
    parameters: dict[str, float]
    held: dict[str, str]

    def as_dict(self) -> dict[str, Any]:
        return {"relative_density": self.relative_density, "parameters": dict(self.parameters),
                "held": dict(self.held)}  # fmt: skip


def drawn_soil(soil: ReeceSoil, rng: Any) -> tuple[ReeceSoil, SoilDraw]:
    """A soil the rover does not know: ``soil`` with each parameter drawn from its
    published range (``rng``: a numpy Generator; the same state gives the same soil).

    One relative density, uniform on [0, 1], places every parameter of `DENSITY_TRENDS` at
    that quantile of its range (or the opposite one), so a draw is a physically consistent
    soil, loose and weak or dense and strong, not an independent mix; the others are
    uniform on their ranges, in the logarithm where the range spans `LOG_DRAW_RATIO` or
    more. A fitted parameter keeps its value: its range is a search range, not a spread of
    the soil's, and the fit's own uncertainty was not measured.

    Raises:
        UserError: the soil carries no published ranges to draw from.
    """
    if not soil.published:
        raise UserError(
            f"the soil {soil.source or type(soil).__name__!r} carries no published parameter ranges, so "
            "--soil-variation has nothing to draw from; give a soil that does (see `rover-sim list`)"
        )
    density = float(rng.uniform())
    shape_names = {f.name for f in fields(soil.shape)}
    fields_of_soil, shape_fields, parameters, held = {}, {}, {}, {}
    for name, published in soil.published:
        if published.fitted:
            held[name] = "fitted: its range is the fit's search range"
            continue
        if published.low == published.high:
            held[name] = "its published range is one value"
            continue
        trend = DENSITY_TRENDS.get(name)
        quantile = float(rng.uniform()) if trend is None else (density if trend > 0 else 1.0 - density)
        low, high = published.low, published.high
        if low > 0 and high / low >= LOG_DRAW_RATIO:
            value = low * (high / low) ** quantile
        else:
            value = low + quantile * (high - low)
        parameters[name] = value
        (shape_fields if name in shape_names else fields_of_soil)[name] = value
    drawn = replace(
        soil,
        **fields_of_soil,
        shape=replace(soil.shape, **shape_fields),
        source=f"{soil.source} (drawn from its published ranges at relative density {density:.3f})",
    )
    return drawn, SoilDraw(relative_density=density, parameters=parameters, held=held)


def make_soil(spec: str) -> Ground:
    """A soil (`Soil` or `RIGID`) by name or plugin spec; a target that is a function is
    called with no arguments to make it."""
    soil = resolve(spec, "soil")
    if callable(soil) and not isinstance(soil, (Soil, RigidContact, ReeceSoil)):
        try:
            soil = soil()
        except UserError:
            raise
        except ValueError as error:  # the soil's own checks refused a value: the user's to fix
            raise UserError(f"soil {spec!r}: {error}") from error
    if not isinstance(soil, (Soil, RigidContact, ReeceSoil)):
        raise UserError(
            f"soil {spec!r} is {type(soil).__name__}, not a rover_sim.sim.soil.Soil or "
            "rover_sim.sim.wong_reece.ReeceSoil"
        )
    return soil


def presets_table() -> str:
    """The built-in soils' parameters, published ranges and sources as a Markdown document
    (docs/soils.md is this: ``python -m rover_sim.sim.soil > docs/soils.md``)."""
    from rover_sim.sim import SOILS

    lines = [
        "# Soils",
        "",
        "Every built-in soil's parameters, each with the range the literature gives it and where",
        "it comes from; a fitted value's range is its search range, and it lies strictly inside.",
        "Generated from `rover_sim/sim/soil.py` (`python -m rover_sim.sim.soil > docs/soils.md`);",
        "a test keeps it fresh.",
    ]
    for name, (target, description) in SOILS.items():
        soil = resolve(target, "soil")
        if not isinstance(soil, ReeceSoil):
            continue
        lines += ["", f"## `{name}`", "", f"{description}. Source: {soil.source}.", ""]
        lines += [
            f"Moduli measured or derived under g = {soil.reference_gravity_m_s2:g} m/s².",
            "",
            "| parameter | value | range | source |",
            "|---|---|---|---|",
        ]
        for parameter, published in soil.published:
            value = soil.parameter(parameter)
            kind = " (fitted; search range)" if published.fitted else ""
            lines.append(
                f"| `{parameter}` | {value:.4g} | {published.low:g} to {published.high:g}{kind} | {published.source} |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(presets_table(), end="")
