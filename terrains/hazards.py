"""Hazards no orbital map shows: rocks and small fresh craters below its resolution.

`with_hazards` takes a `Terrain` and returns one whose ``elevation`` carries a seeded draw
of rocks and small craters (so the physics heightfield, the renders and the GeoTIFF export
all have them) and whose ``mapped_elevation`` is the ground without them: what an orbiter
could have mapped. Every terrain takes the options of `HazardOptions` (``rock_abundance``,
``small_craters``, ``hazard_seed``, ``hazard_min_diameter_m``, ``hazard_max_diameter_m``)
beside its own; `split_hazard_options` separates them, and the registry applies them.

The populations come from published size-frequency distributions:

* Rocks: the exponential model of Golombek & Rapp (1997, JGR 102(E2), 4117-4129), used
  for landing-site safety by Golombek et al. (2003, JGR 108(E12), 8086): the cumulative
  fractional area covered by rocks of diameter >= D is ``F_k(D) = k exp(-q(k) D)``, with
  ``q(k) = 1.79 + 0.152 / k`` per metre and ``k`` the total rock abundance (the area
  fraction of all rocks). A rock's plan-view area is pi D^2 / 4, so the number of rocks
  per square metre per metre of diameter is ``-dF/dD / (pi D^2 / 4)``. Each rock is a
  half-buried ellipsoid of base diameter D and height 0.5 D: Golombek et al. (2003) take
  rock height as half the diameter, from the rocks measured at the Viking and Pathfinder
  sites (Li et al. 2017 measured a height-diameter relation at Chang'e-3 too).
* Small craters: the lunar equilibrium ("steady-state") population of small craters,
  cumulative ``N(>D) = 10^-1.1 D^-2`` per square metre for D in metres (Trask 1966, in
  JPL Tech. Rep. 32-800, Ranger VIII and IX; Shoemaker 1965), times ``small_craters``, the
  fraction of equilibrium the surface has reached (1: a surface old enough to be saturated
  with small craters, as most lunar regolith is at metre scale). Each crater gets the fresh
  simple bowl of `terrains.lunar` (the generated crater's own profile, class 0): depth 0.2
  D (Pike 1977, in Impact and Explosion Cratering, 489-509: d/D ~ 0.2 for fresh simple
  lunar craters), rim height 0.04 D (Pike 1977's h ~ 0.036 D), with its ejecta apron.
  Real small craters are mostly degraded; a fresh bowl is the steepest, so the worst case.

What a raster can show: a rock narrower than ``ROCK_MIN_NODES`` node spacings, or a crater
narrower than ``CRATER_MIN_NODES``, cannot be drawn on the driving surface (a rock between
nodes would vanish or become one spike), so the lower cut is never below that, whatever
``hazard_min_diameter_m`` says. On the generated lunar swath at true scale (5 m nodes)
this leaves no rocks and only craters of 20 m and more; at ``world_scale`` 0.05 (0.25 m
nodes) rocks from 0.5 m and craters from 1 m. The upper cut, ``hazard_max_diameter_m``,
should be the smallest feature the orbital map resolves.

World scale: hazards are drawn at true size, whatever the terrain's ``world_scale``. The
rover is not shrunk with the world, so the rocks and craters it meets must have the sizes
and densities a real rover meets; ``world_scale`` compresses the kilometre-scale landscape
so that a planning grid fits a drive, it does not make the regolith's rocks smaller.

Randomness comes only from ``np.random.default_rng(hazard_seed)``: the same terrain and
options give bitwise the same hazards, and a terrain with no hazard options (or with both
populations at zero) is returned unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from terrains.base import Raster, Terrain, TerrainError

# The fresh crater profile, depth and rim of the generated crater's superposed craters:
# one definition of a fresh bowl in this package.
from terrains.lunar import (
    CRATER_PATCH_RADII,
    FRESH_DEPTH_PER_DIAMETER,
    FRESH_RIM_HEIGHT_PER_DIAMETER,
    PROFILE_SAMPLES_PER_RADIUS,
    _crater_profile_tables,
)

__all__ = [
    "CRATER_MIN_NODES",
    "HAZARD_OPTION_NAMES",
    "HazardOptions",
    "Hazards",
    "ROCK_MIN_NODES",
    "draw_hazards",
    "hazard_heights_m",
    "rock_cumulative_area_fraction",
    "rock_number_density_per_m2_per_m",
    "small_crater_cumulative_per_m2",
    "split_hazard_options",
    "with_hazards",
]

# --- Rocks: Golombek & Rapp (1997); Golombek et al. (2003) ---------------------------------
#: q(k) = ROCK_DECAY_BASE_PER_M + ROCK_DECAY_ABUNDANCE_PER_M / k, per metre of diameter.
ROCK_DECAY_BASE_PER_M = 1.79
ROCK_DECAY_ABUNDANCE_PER_M = 0.152
#: Accepted total rock abundance k (area fraction). Published values: Mars landing sites
#: 0.05-0.20 (Viking 1 and 2, Pathfinder; Golombek et al. 2003), the rockiest Martian
#: areas about 0.35 (Christensen 1986, Icarus 68, thermal-inertia rock abundance); the Moon
#: far less: Diviner finds most regolith below 0.01 for rocks of about a metre and more
#: (Bandfield et al. 2011, JGR 116, E00H02), rover images give 0.0021 at the Chang'e-4
#: site (Wu et al. 2021, EPSL 553, 116666), and the Chang'e-3 site's rocks fit this
#: exponential form (Li et al. 2017, Planet. Space Sci.). The model was fitted on
#: Mars; a lunar k is the same area fraction put into that shape.
ROCK_ABUNDANCE_RANGE = (0.0, 0.4)
#: Rock height over diameter: half buried (Golombek et al. 2003, height ~ 0.5 D).
ROCK_HEIGHT_PER_DIAMETER = 0.5
#: A rock must span this many raster node spacings to be drawn at all.
ROCK_MIN_NODES = 2

# --- Small craters: lunar equilibrium (Trask 1966; Shoemaker 1965) -------------------------
#: N(>D) = EQUILIBRIUM_CRATERS_PER_M2_ABOVE_1M * D^-EQUILIBRIUM_CUMULATIVE_EXPONENT per m^2.
EQUILIBRIUM_CRATERS_PER_M2_ABOVE_1M = 10.0**-1.1
EQUILIBRIUM_CUMULATIVE_EXPONENT = 2.0
#: Accepted fraction of the equilibrium density: 0 (none) to 1 (saturated: equilibrium is
#: the most a surface keeps, new craters erasing as many as they add; Gault 1970, Radio
#: Sci. 5(2)).
SMALL_CRATERS_RANGE = (0.0, 1.0)
#: A crater must span this many node spacings (as `terrains.lunar`'s smallest craters).
CRATER_MIN_NODES = 4

# --- Sizes ---------------------------------------------------------------------------------
#: Default upper cut, metres: about the smallest crater a 1-2 m NAC stereo DTM resolves
#: (a feature needs a few posts across); LOLA-class maps (5-20 m) miss far larger ones.
DEFAULT_MAX_DIAMETER_M = 5.0
#: The size tables for the inverse-CDF draws: log-spaced nodes per decade of diameter.
SIZE_TABLE_NODES_PER_DECADE = 400
#: More expected hazards than this is an error (a diameter range that would take minutes).
MAX_HAZARDS = 500_000


@dataclass(frozen=True)
class HazardOptions:
    """The hazard options every terrain takes, checked when made.

    Attributes:
        rock_abundance: total rock abundance k, area fraction in `ROCK_ABUNDANCE_RANGE`;
            0 draws no rocks.
        small_craters: fraction of the lunar equilibrium crater density, in
            `SMALL_CRATERS_RANGE` (``True`` is 1, ``False`` is 0); 0 draws no craters.
        hazard_seed: non-negative integer seeding the draw.
        hazard_min_diameter_m: lower diameter cut, metres (e.g. the rover's smallest
            obstacle); None: only the raster's (`ROCK_MIN_NODES`, `CRATER_MIN_NODES`),
            which is applied in any case.
        hazard_max_diameter_m: upper diameter cut, metres: the smallest feature the
            orbital map shows.
    """

    rock_abundance: float = 0.0
    small_craters: float = 0.0
    hazard_seed: int = 0
    hazard_min_diameter_m: float | None = None
    hazard_max_diameter_m: float = DEFAULT_MAX_DIAMETER_M

    def __post_init__(self) -> None:
        craters = self.small_craters
        if isinstance(craters, (bool, np.bool_)):
            craters = float(craters)
        for name, value, (low, high) in (
            ("rock_abundance", self.rock_abundance, ROCK_ABUNDANCE_RANGE),
            ("small_craters", craters, SMALL_CRATERS_RANGE),
        ):
            object.__setattr__(self, name, _number_in(name, value, low, high))
        seed = self.hazard_seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise TerrainError(f"hazard_seed must be a non-negative integer, got {seed!r}")
        object.__setattr__(self, "hazard_seed", int(seed))
        object.__setattr__(
            self,
            "hazard_max_diameter_m",
            _number_in("hazard_max_diameter_m", self.hazard_max_diameter_m, 0, math.inf),
        )
        if self.hazard_min_diameter_m is not None:
            low = _number_in("hazard_min_diameter_m", self.hazard_min_diameter_m, 0, math.inf)
            if low >= self.hazard_max_diameter_m:
                raise TerrainError(
                    f"hazard_min_diameter_m ({low:g} m) must be below hazard_max_diameter_m "
                    f"({self.hazard_max_diameter_m:g} m)"
                )
            object.__setattr__(self, "hazard_min_diameter_m", low)

    @property
    def active(self) -> bool:
        """Whether anything is drawn at all."""
        return self.rock_abundance > 0 or self.small_craters > 0

    def label(self) -> str:
        """The options that differ from the defaults, for a terrain's name."""
        given = [
            f"{f.name}={getattr(self, f.name):g}"
            for f in dataclasses.fields(self)
            if getattr(self, f.name) is not None and getattr(self, f.name) != f.default
        ]
        return f"hazards({', '.join(given)})"


#: The option names a terrain takes for hazards (`HazardOptions`'s fields).
HAZARD_OPTION_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(HazardOptions))


def _number_in(name: str, value: object, low: float, high: float) -> float:
    """``value`` as a float in [low, high] (``high`` may be inf; a 0 ``low`` of a size is
    open), or a TerrainError naming the value and the range."""
    accepted = f"[{low:g}, {high:g}]" if math.isfinite(high) else "a positive number"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TerrainError(f"{name} must be {'in ' if math.isfinite(high) else ''}{accepted}, got {value!r}")
    number = float(value)
    finite = math.isfinite(high)
    ok = math.isfinite(number) and low <= number <= high and (finite or number > low)
    if not ok:
        raise TerrainError(f"{name} must be {'in ' if finite else ''}{accepted}, got {value!r}")
    return number


def split_hazard_options(options: Mapping[str, Any]) -> tuple[dict[str, Any], HazardOptions | None]:
    """(the terrain's own options, the `HazardOptions` among them or None if none is given).

    Raises:
        TerrainError: a hazard option is out of range.
    """
    own = {k: v for k, v in options.items() if k not in HAZARD_OPTION_NAMES}
    given = {k: v for k, v in options.items() if k in HAZARD_OPTION_NAMES}
    return own, (HazardOptions(**given) if given else None)


# ---------------------------------------------------------------------------------------
# The size-frequency distributions
# ---------------------------------------------------------------------------------------


def _rock_decay_per_m(rock_abundance: float) -> float:
    return ROCK_DECAY_BASE_PER_M + ROCK_DECAY_ABUNDANCE_PER_M / rock_abundance


def rock_cumulative_area_fraction(diameter_m: np.ndarray | float, rock_abundance: float) -> np.ndarray:
    """F_k(D): fraction of the ground covered by rocks of diameter >= D (Golombek & Rapp 1997).

    Args:
        diameter_m: (...) diameters, metres.
        rock_abundance: k, the total area fraction (> 0).
    Returns:
        (...) area fractions.
    """
    return rock_abundance * np.exp(
        -_rock_decay_per_m(rock_abundance) * np.asarray(diameter_m, dtype=np.float64)
    )


def rock_number_density_per_m2_per_m(diameter_m: np.ndarray, rock_abundance: float) -> np.ndarray:
    """Rocks per square metre per metre of diameter at D: -dF_k/dD over a rock's area pi D^2/4.

    Args:
        diameter_m: (...) diameters, metres, > 0.
    Returns:
        (...) number densities, 1/(m^2 m).
    """
    diameter_m = np.asarray(diameter_m, dtype=np.float64)
    q = _rock_decay_per_m(rock_abundance)
    return rock_abundance * q * np.exp(-q * diameter_m) / (math.pi * diameter_m**2 / 4)


def small_crater_cumulative_per_m2(diameter_m: np.ndarray | float, density_factor: float = 1.0) -> np.ndarray:
    """N(>D): small craters of diameter >= D per square metre, the lunar equilibrium
    (Trask 1966) times ``density_factor``. ``diameter_m``: (...) metres."""
    diameter_m = np.asarray(diameter_m, dtype=np.float64)
    return density_factor * EQUILIBRIUM_CRATERS_PER_M2_ABOVE_1M * diameter_m**-EQUILIBRIUM_CUMULATIVE_EXPONENT


def _crater_number_density_per_m2_per_m(diameter_m: np.ndarray, density_factor: float) -> np.ndarray:
    """-dN/dD of `small_crater_cumulative_per_m2`, 1/(m^2 m)."""
    exponent = EQUILIBRIUM_CUMULATIVE_EXPONENT
    return density_factor * EQUILIBRIUM_CRATERS_PER_M2_ABOVE_1M * exponent * diameter_m ** -(exponent + 1)


# ---------------------------------------------------------------------------------------
# Drawing
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Hazards:
    """One draw of rocks and craters over a raster (positions in the raster's frame).

    Attributes:
        rock_xy_m: (n, 2) rock centres, metres.
        rock_diameter_m: (n,) rock diameters, metres; heights are
            ``ROCK_HEIGHT_PER_DIAMETER`` times these.
        crater_xy_m: (c, 2) crater centres, metres.
        crater_diameter_m: (c,) rim-to-rim diameters, metres.
        rock_range_m, crater_range_m: the (lowest, highest) diameters drawn, metres, after
            the raster's cut; equal bounds mean that kind could not be drawn.
        extent_m: (x_min, x_max, y_min, y_max) over which centres were placed: the
            raster's node extent plus an apron so that its edges get the full density.
    """

    rock_xy_m: np.ndarray
    rock_diameter_m: np.ndarray
    crater_xy_m: np.ndarray
    crater_diameter_m: np.ndarray
    rock_range_m: tuple[float, float]
    crater_range_m: tuple[float, float]
    extent_m: tuple[float, float, float, float]


def _draw_sizes(
    rng: np.random.Generator,
    density_per_m2_per_m: Callable[[np.ndarray], np.ndarray],
    low_m: float,
    high_m: float,
    area_m2: float,
    what: str,
) -> np.ndarray:
    """A Poisson number of diameters on ``area_m2`` from a number density over [low, high].

    The density is integrated on a log-spaced table (trapezoids); the count is Poisson
    with that mean and the diameters come from the table's inverse CDF. This is the same
    draw as a Poisson count per table bin (the Poisson splitting property).
    """
    if not high_m > low_m:
        return np.zeros(0)
    nodes = max(int(math.ceil(SIZE_TABLE_NODES_PER_DECADE * math.log10(high_m / low_m))), 8) + 1
    diameters = np.geomspace(low_m, high_m, nodes)
    density = density_per_m2_per_m(diameters)
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(diameters))])
    expected = area_m2 * float(cumulative[-1])
    if expected > MAX_HAZARDS:
        raise TerrainError(
            f"{expected:.0f} {what} expected between {low_m:g} and {high_m:g} m over {area_m2:.0f} m^2, "
            f"more than {MAX_HAZARDS}: raise hazard_min_diameter_m or lower the density"
        )
    count = int(rng.poisson(expected))
    return np.interp(rng.random(count) * cumulative[-1], cumulative, diameters)


def draw_hazards(raster: Raster, options: HazardOptions) -> Hazards:
    """Draw the rocks and craters ``options`` ask for over ``raster``'s extent.

    The diameter cuts are ``options``' and, from below, what the raster can show
    (`ROCK_MIN_NODES`, `CRATER_MIN_NODES` node spacings). Centres are uniform over the
    node extent widened by the largest hazard's reach, so the edges see the full density.
    """
    rng = np.random.default_rng(options.hazard_seed)
    node_m = max(raster.dx_m, raster.dy_m)
    floor_m = options.hazard_min_diameter_m or 0.0
    high_m = options.hazard_max_diameter_m
    rock_low = min(max(floor_m, ROCK_MIN_NODES * node_m), high_m)
    crater_low = min(max(floor_m, CRATER_MIN_NODES * node_m), high_m)
    apron_m = 0.5 * high_m * CRATER_PATCH_RADII
    x0, x1, y0, y1 = raster.extent_m
    extent = (x0 - apron_m, x1 + apron_m, y0 - apron_m, y1 + apron_m)
    area_m2 = (extent[1] - extent[0]) * (extent[3] - extent[2])

    def place(count: int) -> np.ndarray:
        return np.stack(
            [rng.uniform(extent[0], extent[1], count), rng.uniform(extent[2], extent[3], count)], axis=1
        )

    # Rocks first, then craters, each a fixed sequence of draws: a seed is one terrain.
    rocks = np.zeros(0)
    if options.rock_abundance > 0:
        k = options.rock_abundance
        rocks = _draw_sizes(
            rng, lambda d: rock_number_density_per_m2_per_m(d, k), rock_low, high_m, area_m2, "rocks"
        )
    rock_xy = place(len(rocks))
    craters = np.zeros(0)
    if options.small_craters > 0:
        factor = options.small_craters
        craters = _draw_sizes(
            rng,
            lambda d: _crater_number_density_per_m2_per_m(d, factor),
            crater_low,
            high_m,
            area_m2,
            "craters",
        )
    crater_xy = place(len(craters))
    return Hazards(
        rock_xy_m=rock_xy,
        rock_diameter_m=rocks,
        crater_xy_m=crater_xy,
        crater_diameter_m=craters,
        rock_range_m=(rock_low, high_m),
        crater_range_m=(crater_low, high_m),
        extent_m=extent,
    )


def _windows(raster: Raster, xy_m: np.ndarray, reach_m: np.ndarray) -> list[tuple[int, slice, slice]]:
    """(index, rows, cols) of the nodes within ``reach_m`` of each centre, inside the raster."""
    rows, cols = raster.shape
    c0 = np.maximum(np.floor((xy_m[:, 0] - reach_m - raster.x0_m) / raster.dx_m), 0).astype(np.int64)
    c1 = np.minimum(np.ceil((xy_m[:, 0] + reach_m - raster.x0_m) / raster.dx_m) + 1, cols).astype(np.int64)
    r0 = np.maximum(np.floor((xy_m[:, 1] - reach_m - raster.y0_m) / raster.dy_m), 0).astype(np.int64)
    r1 = np.minimum(np.ceil((xy_m[:, 1] + reach_m - raster.y0_m) / raster.dy_m) + 1, rows).astype(np.int64)
    keep = np.flatnonzero((c1 > c0) & (r1 > r0))
    return [(int(i), slice(int(r0[i]), int(r1[i])), slice(int(c0[i]), int(c1[i]))) for i in keep]


def hazard_heights_m(raster: Raster, hazards: Hazards) -> np.ndarray:
    """What the hazards add to ``raster``'s nodes: (rows, cols) metres.

    Craters add their profiles (bowl, rim and ejecta overlap by summing, as in
    `terrains.lunar`); rocks sit on that ground, and where rocks overlap the higher one
    shows (a rock pile, not a sum).
    """
    x_m, y_m = raster.x_m, raster.y_m
    added = np.zeros(raster.shape)
    bowl_tables, rim_tables = _crater_profile_tables()
    rho_table = np.arange(bowl_tables.shape[1]) / PROFILE_SAMPLES_PER_RADIUS
    fresh_bowl, fresh_rim = bowl_tables[0], rim_tables[0]
    crater_radius = 0.5 * hazards.crater_diameter_m
    for i, rows, cols in _windows(raster, hazards.crater_xy_m, crater_radius * CRATER_PATCH_RADII):
        cx, cy = hazards.crater_xy_m[i]
        rho = np.hypot((x_m[cols] - cx)[None, :], (y_m[rows] - cy)[:, None]) / crater_radius[i]
        diameter = hazards.crater_diameter_m[i]
        table = (
            FRESH_DEPTH_PER_DIAMETER * diameter * fresh_bowl
            + FRESH_RIM_HEIGHT_PER_DIAMETER * diameter * fresh_rim
        )
        added[rows, cols] += np.interp(rho, rho_table, table)  # zero beyond the patch
    rocks = np.zeros(raster.shape)
    rock_radius = 0.5 * hazards.rock_diameter_m
    for i, rows, cols in _windows(raster, hazards.rock_xy_m, rock_radius):
        cx, cy = hazards.rock_xy_m[i]
        rho2 = ((x_m[cols] - cx)[None, :] ** 2 + (y_m[rows] - cy)[:, None] ** 2) / rock_radius[i] ** 2
        height = (
            ROCK_HEIGHT_PER_DIAMETER * hazards.rock_diameter_m[i] * np.sqrt(np.clip(1.0 - rho2, 0.0, None))
        )
        np.maximum(rocks[rows, cols], height, out=rocks[rows, cols])
    return added + rocks


def with_hazards(terrain: Terrain, options: HazardOptions | None = None, **given: Any) -> Terrain:
    """``terrain`` with rocks and small craters on its elevation, and its ground without
    them kept as ``mapped_elevation`` (see the module docstring).

    Args:
        terrain: any terrain.
        options: the hazards; or pass the `HazardOptions` fields as keywords.
    Returns:
        A new terrain named ``"<name>+hazards(...)"``; ``terrain`` itself when nothing is
        drawn (both densities zero).
    Raises:
        TerrainError: an option is out of range.
    """
    if options is None:
        options = HazardOptions(**given)
    elif given:
        raise TerrainError("pass either a HazardOptions or its fields as keywords, not both")
    if not options.active:
        return terrain
    ground = terrain.elevation
    hazards = draw_hazards(ground, options)
    elevation = Raster(
        ground.values + hazard_heights_m(ground, hazards), ground.x0_m, ground.y0_m, ground.dx_m, ground.dy_m
    )
    return dataclasses.replace(
        terrain,
        name=f"{terrain.name}+{options.label()}",
        elevation=elevation,
        # A terrain that already carries hazards keeps the ground without any of them.
        mapped_elevation=terrain.orbital_source,
    )
