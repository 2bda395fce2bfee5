"""The orbiter's map: what the strategies know of the ground, which is not the ground.

A rover's planner knows the terrain from an orbital map product (a laser-altimetry or
stereo DEM), not from the ground it will drive on. `orbital_map` makes that product from a
terrain's `terrains.base.Terrain.orbital_source` (the ground less what no orbital map shows,
`Terrain.mapped_elevation`, else the elevation itself) with the product's own posting and
height error (`MapProduct`); `terrain_view` derives the strategies' `TerrainView` from it.

- **Posting.** The map's nodes lie every ``resolution_m`` on a lattice through the
  terrain's origin (the centre of the planning grid). Each node is the area average of the
  source surface (bilinear between its nodes) over the square pixel of side
  ``resolution_m`` centred on it, as a gridded DEM product averages the shots or matches
  that fall in a pixel. Beyond the source's edge the surface is held at its edge value; a
  pixel with less than half its weight on source nodes that have data has none itself.
- **Height error.** Gaussian, zero mean, standard deviation ``noise_m``, independent from
  one map node to the next, so that the map (bilinear between its nodes) carries an error
  correlated over one posting. A product's posting is chosen about as fine as its data
  resolve, which is also the scale over which its errors are independent; correlating them
  further would only pretend to a coarser product. The error is the map's relative
  (pixel-to-pixel) error: a constant offset of the whole map changes no slope or grade.
- **The exact map** (neither set) is the orbital source itself, the same raster object:
  on a terrain without unseen hazards, the ground the physics drives on, as before there
  was a map product.

The map's noise is drawn from its own stream of the run's seed (`map_seed`), so the same
seed makes the same map and no other stream of the run (start cell, measurement noise,
strategy) changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_sim.errors import UserError
from strategies.base import TerrainView
from terrains.base import Raster, Terrain

__all__ = [
    "MAP_PRESETS",
    "MAP_STREAM",
    "MapProduct",
    "area_average",
    "map_product",
    "map_seed",
    "orbital_map",
    "rough_slope_deg",
    "terrain_view",
]

#: The fraction of a map pixel's weight that must fall on source nodes with data for the
#: pixel to have data.
MIN_DATA_FRACTION = 0.5

#: The map's stream of a run's seed: ``SeedSequence(seed)``'s child number 3, after the
#: three children the episode spawns (start cell, strategy, measurement noise;
#: `rover_sim.episode.Episode`), so drawing the map changes none of them.
MAP_STREAM = 3


@dataclass(frozen=True)
class MapProduct:
    """An orbital map product's posting and height error, in the terrain's metres.

    Attributes:
        resolution_m: the map's posting (pixel size), metres; None: the orbital source's
            own posting, not resampled.
        noise_m: standard deviation of the map's height error, metres; None (or 0): none.
    """

    resolution_m: float | None = None
    noise_m: float | None = None

    def __post_init__(self) -> None:
        for name, low_open in (("resolution_m", True), ("noise_m", False)):
            value = getattr(self, name)
            if value is None:
                continue
            number = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
            if number is None or not math.isfinite(number) or number < 0 or (low_open and number == 0):
                accepted = "a finite number > 0" if low_open else "a finite number >= 0"
                raise UserError(f"map {name} must be {accepted} (metres) or None, got {value!r}")
            object.__setattr__(self, name, number)

    @property
    def exact(self) -> bool:
        """The map is the orbital source itself: no resampling, no height error."""
        return self.resolution_m is None and not self.noise_m

    def scaled(self, world_scale: float) -> MapProduct:
        """The product of a world shrunk by ``world_scale`` (both axes and heights, slopes
        kept): its posting and its height error shrink by the same factor."""
        return MapProduct(
            resolution_m=None if self.resolution_m is None else self.resolution_m * world_scale,
            noise_m=None if self.noise_m is None else self.noise_m * world_scale,
        )

    def as_dict(self) -> dict[str, float | None]:
        """``{"resolution_m": ..., "noise_m": ...}``, as the run records them."""
        return {"resolution_m": self.resolution_m, "noise_m": self.noise_m}


#: Map products like those a lunar rover's planners have, at full scale (a terrain shrunk
#: by ``world_scale`` gets them shrunk alike, `MapProduct.scaled`):
#:
#: - ``exact``: the orbital source itself (today's terrains: the ground).
#: - ``lola``: a Lunar Orbiter Laser Altimeter polar gridded DEM. 20 m posting: the
#:   gridded product that covers every south-polar site (80-90 deg S; the 5 m/px products
#:   near the pole are about 90 % interpolated between tracks, Barker et al. 2021, PSS 203,
#:   105119). 1 m height error: LOLA's radial accuracy after crossover adjustment (Smith et
#:   al. 2010, GRL 37, L18204; Smith et al. 2017, Icarus 283, 70-91), against its ~10 cm
#:   ranging precision; Barker et al. 2021 find 0.3-0.5 m RMS in their re-adjusted 5 m maps.
#: - ``nac``: an LROC Narrow Angle Camera stereo DTM. 2 m posting and 0.5 m height error:
#:   NAC DTMs are posted at 2-5 m with relative vertical precision better than their pixel
#:   scale (Henriksen et al. 2017, Icarus 283, 122-137); 0.5 m is a typical expected
#:   precision of a 2 m DTM.
MAP_PRESETS: dict[str, MapProduct] = {
    "exact": MapProduct(),
    "lola": MapProduct(resolution_m=20.0, noise_m=1.0),
    "nac": MapProduct(resolution_m=2.0, noise_m=0.5),
}


def map_product(
    preset: str = "exact",
    *,
    resolution_m: float | None = None,
    noise_m: float | None = None,
    world_scale: float = 1.0,
) -> MapProduct:
    """The map product a run asks for: the ``preset`` (`MAP_PRESETS`) shrunk by
    ``world_scale``, with ``resolution_m`` and ``noise_m`` (metres of the terrain as
    built, not scaled) replacing its posting and error where given.

    Raises:
        UserError: an unknown preset, or a bad value.
    """
    if preset not in MAP_PRESETS:
        raise UserError(f"unknown map product {preset!r}; expected one of {', '.join(MAP_PRESETS)}")
    base = MAP_PRESETS[preset].scaled(world_scale)
    return MapProduct(
        resolution_m=base.resolution_m if resolution_m is None else resolution_m,
        noise_m=base.noise_m if noise_m is None else noise_m,
    )


def map_seed(seed: int) -> np.random.SeedSequence:
    """The map's own stream of a run's ``seed`` (`MAP_STREAM`)."""
    return np.random.SeedSequence(seed, spawn_key=(MAP_STREAM,))


def _hat_integrals(
    nodes_m: np.ndarray, low_m: np.ndarray, high_m: np.ndarray, spacing_m: float
) -> np.ndarray:
    """(n, k) integrals over [low_m[i], high_m[i]] of the linear-interpolation basis of each
    of the k ``nodes_m`` (a hat of half-width ``spacing_m``), metres. The first and the
    last basis are held at 1 beyond the nodes, so the surface keeps its edge value there."""

    def antiderivative(u: np.ndarray) -> np.ndarray:
        """Integral of max(0, 1 - |t|) from -inf to u, in units of the spacing."""
        u = np.clip(u, -1.0, 1.0)
        return np.where(u <= 0, (u + 1) ** 2 / 2, 1 - (1 - u) ** 2 / 2)

    upper = (high_m[:, None] - nodes_m[None, :]) / spacing_m
    lower = (low_m[:, None] - nodes_m[None, :]) / spacing_m
    # The edge bases' outer halves are replaced by the constant 1 added below.
    upper[:, 0], lower[:, 0] = np.maximum(upper[:, 0], 0.0), np.maximum(lower[:, 0], 0.0)
    upper[:, -1], lower[:, -1] = np.minimum(upper[:, -1], 0.0), np.minimum(lower[:, -1], 0.0)
    weights = (antiderivative(upper) - antiderivative(lower)) * spacing_m
    # Beyond the edge nodes: the length of each interval that lies outside, on the edge node.
    weights[:, 0] += np.clip(np.minimum(high_m, nodes_m[0]) - low_m, 0.0, None)
    weights[:, -1] += np.clip(high_m - np.maximum(low_m, nodes_m[-1]), 0.0, None)
    return weights


def _map_axis(first_m: float, last_m: float, resolution_m: float) -> np.ndarray:
    """Map node coordinates: multiples of ``resolution_m`` covering [first_m, last_m]."""
    start = math.floor(first_m / resolution_m + 1e-9)
    stop = math.ceil(last_m / resolution_m - 1e-9)
    return np.arange(start, stop + 1) * resolution_m


def area_average(raster: Raster, resolution_m: float) -> Raster:
    """``raster`` resampled to ``resolution_m`` pixels by area averaging (see the module).

    Args:
        raster: the source, (rows, cols) nodes, bilinear between them; NaN: no data.
        resolution_m: the new posting, metres (> 0; finer or coarser than the source's).
    Returns:
        A raster at ``resolution_m`` whose nodes are multiples of it and cover the
        source's extent; NaN where less than `MIN_DATA_FRACTION` of a pixel's weight
        falls on source nodes with data.
    """
    x_min, x_max, y_min, y_max = raster.extent_m
    half = resolution_m / 2
    axes = []
    for first, last, nodes, spacing in ((x_min, x_max, raster.x_m, raster.dx_m),
                                        (y_min, y_max, raster.y_m, raster.dy_m)):  # fmt: skip
        centres = _map_axis(first, last, resolution_m)
        axes.append((centres, _hat_integrals(nodes, centres - half, centres + half, spacing) / resolution_m))
    (x_nodes, weight_x), (y_nodes, weight_y) = axes
    has_data = np.isfinite(raster.values)
    values = np.where(has_data, raster.values, 0.0)
    total = weight_y @ values @ weight_x.T
    on_data = weight_y @ has_data.astype(np.float64) @ weight_x.T
    with np.errstate(invalid="ignore", divide="ignore"):
        averaged = np.where(on_data >= MIN_DATA_FRACTION, total / on_data, np.nan)
    return Raster(averaged, float(x_nodes[0]), float(y_nodes[0]), resolution_m, resolution_m)


def _swath_m(terrain: Terrain) -> float:
    """The planning grid's larger edge, node to node, metres."""
    x_min, x_max, y_min, y_max = terrain.bounds_m
    return max(x_max - x_min, y_max - y_min)


def orbital_map(terrain: Terrain, product: MapProduct, *, seed: np.random.SeedSequence | int) -> Raster:
    """The orbiter's map of ``terrain``: its `Terrain.orbital_source` at the product's
    posting (`area_average`) with the product's height error (see the module).

    Args:
        terrain: the world; only its orbital source and planning grid are read.
        product: the posting and error (`MapProduct`); exact: the orbital source itself.
        seed: the map's stream (`map_seed` of the run's seed), or an integer for it.
    Returns:
        The map, heights in metres; the very ``terrain.orbital_source`` when exact.
    Raises:
        UserError: a posting coarser than the whole swath, which would map it as one pixel.
    """
    source = terrain.orbital_source
    if product.exact:
        return source
    if product.resolution_m is not None:
        swath_m = _swath_m(terrain)
        if product.resolution_m > swath_m:
            raise UserError(
                f"map resolution {product.resolution_m:g} m is coarser than the whole {swath_m:g} m swath "
                f"of {terrain.name!r}: the map would be a single pixel; give at most {swath_m:g} m"
            )
        source = area_average(source, product.resolution_m)
    if not product.noise_m:
        return source
    generator = np.random.default_rng(seed if isinstance(seed, np.random.SeedSequence) else map_seed(seed))
    error = product.noise_m * generator.standard_normal(source.shape)
    return Raster(source.values + error, source.x0_m, source.y0_m, source.dx_m, source.dy_m)


def _slope_gradient(terrain: Terrain, elevation: Raster) -> tuple[np.ndarray, np.ndarray]:
    """(m,) the map's height gradients d z / d x and d z / d y at the grid cells over one
    grid spacing (central differences; one-sided at the map's edge or beside a hole)."""
    xy = terrain.grid_xy_m
    half = terrain.grid_spacing_m / 2
    here = elevation.sample(xy)
    gradients = []
    for axis in (0, 1):
        step = np.zeros(2)
        step[axis] = half
        ahead, behind = elevation.sample(xy + step), elevation.sample(xy - step)
        central = (ahead - behind) / (2 * half)
        gradients.append(
            np.where(
                np.isfinite(central),
                central,
                np.where(np.isfinite(ahead), (ahead - here) / half, (here - behind) / half),
            )
        )
    return gradients[0], gradients[1]


def rough_slope_deg(terrain: Terrain, raster: Raster) -> np.ndarray:
    """(m,) the 90th percentile of the map's own slopes (at its pixel spacing) within each
    cell's square (one grid spacing on a side), degrees; NaN where the square has no data."""
    grad_y, grad_x = np.gradient(raster.values, raster.dy_m, raster.dx_m)
    pixel_slope = np.degrees(np.arctan(np.hypot(grad_x, grad_y)))
    half = terrain.grid_spacing_m / 2
    rows, cols = raster.shape
    out = np.full(terrain.num_cells, np.nan)
    for i, (x, y) in enumerate(terrain.grid_xy_m):
        c0 = max(0, int(np.ceil((x - half - raster.x0_m) / raster.dx_m - 1e-9)))
        c1 = min(cols - 1, int(np.floor((x + half - raster.x0_m) / raster.dx_m + 1e-9)))
        r0 = max(0, int(np.ceil((y - half - raster.y0_m) / raster.dy_m - 1e-9)))
        r1 = min(rows - 1, int(np.floor((y + half - raster.y0_m) / raster.dy_m + 1e-9)))
        square = pixel_slope[r0 : r1 + 1, c0 : c1 + 1]
        known = square[np.isfinite(square)]
        if known.size:
            out[i] = float(np.percentile(known, 90))
    return out


def terrain_view(terrain: Terrain, elevation_map: Raster | None = None) -> TerrainView:
    """The terrain as an orbiter maps it, on the planning grid: elevation, slope over one
    grid spacing, aspect (the downhill compass direction, 0 north, 90 east) and the
    roughness within each cell (`strategies.base.TerrainView`), all from the map.

    Args:
        terrain: the world; only its planning grid is read, and its orbital source when
            no map is given.
        elevation_map: the orbital map (`orbital_map`), metres; default the exact map,
            ``terrain.orbital_source``. The physics ground is never read.
    """
    heights = terrain.orbital_source if elevation_map is None else elevation_map
    elevation = heights.sample(terrain.grid_xy_m)
    grad_x, grad_y = _slope_gradient(terrain, heights)
    steepness = np.hypot(grad_x, grad_y)
    slope = np.degrees(np.arctan(steepness))
    aspect = np.degrees(np.arctan2(-grad_x, -grad_y)) % 360.0
    aspect = np.where(slope < 0.01, 0.0, aspect)
    aspect = np.where(np.isfinite(slope), aspect, np.nan)
    rough = rough_slope_deg(terrain, heights)
    for values in (elevation, slope, aspect, rough):
        values.setflags(write=False)
    return TerrainView(elevation_m=elevation, slope_deg=slope, aspect_deg=aspect, rough_slope_deg=rough)
