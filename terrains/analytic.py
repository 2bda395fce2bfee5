"""The paper's analytic benchmark surfaces, where the terrain *is* the science field.

The rover drives over a surface shaped like y(x1, x2) and measures y. Horizontal scale
(metres per paper unit) and vertical scale (metres of relief per unit of y) are options;
the defaults keep the driving surface at or under 15 degrees on the parabola and 20 degrees
on Townsend, gentle enough for a small planetary rover.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from terrains.base import Raster, Terrain, TerrainError, lattice_axis, positive_number, terrain_from_rasters

__all__ = ["parabola", "townsend", "parabola_field", "townsend_field", "random_field", "RANDOM_FIELD_SPLITS"]


def parabola_field(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """y = x1^2 + x2^2 (paper Eq. 8), in paper units."""
    return x1**2 + x2**2


def townsend_field(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """y = -cos((x1 - 0.1) x2)^2 - x1 sin(3 x1 + x2) (paper Eq. 9), in paper units."""
    return -(np.cos((x1 - 0.1) * x2) ** 2) - x1 * np.sin(3 * x1 + x2)


def _fine_axis(half_m: float, spacing_m: float, resolution_m: float) -> np.ndarray:
    """The driving surface's node coordinates, m: one grid spacing past the grid, at about
    ``resolution_m``. Fine nodes fall on every planning-grid node, so the grid's truth is
    exact, not interpolated."""
    per_cell = max(1, int(round(spacing_m / resolution_m)))
    return lattice_axis(half_m + spacing_m, spacing_m / per_cell)


def _analytic(
    name: str,
    function: Callable[[np.ndarray, np.ndarray], np.ndarray],
    *,
    half_extent_units: float,
    metres_per_unit: float,
    vertical_scale_m: float | None,
    resolution_m: float,
    grid_size: int,
    science_blind_stride: int,
    world_scale: float,
    max_slope_deg: float | None = None,
) -> Terrain:
    """The terrain of ``function`` (paper units in and out), its ground ``vertical_scale_m``
    times the field, or (``vertical_scale_m=None``) scaled so that the steepest slope
    between the driving surface's nodes is ``max_slope_deg``."""
    world_scale = positive_number("world_scale", world_scale)
    # Shrinking the world scales both axes alike, so slopes are unchanged.
    metres_per_unit = positive_number("metres_per_unit", metres_per_unit) * world_scale
    if vertical_scale_m is not None:
        vertical_scale_m = positive_number("vertical_scale_m", vertical_scale_m) * world_scale
    resolution_m = positive_number("resolution_m", resolution_m)
    if int(grid_size) != grid_size or grid_size < 3:
        raise TerrainError(f"grid_size must be an integer of at least 3, got {grid_size!r}")
    grid_size = int(grid_size)
    half_m = half_extent_units * metres_per_unit
    spacing_m = 2 * half_m / (grid_size - 1)
    fine = _fine_axis(half_m, spacing_m, resolution_m)
    x, y = np.meshgrid(fine, fine)
    field_values = function(x / metres_per_unit, y / metres_per_unit)
    step = float(fine[1] - fine[0])
    origin = float(fine[0])
    if vertical_scale_m is None:
        assert max_slope_deg is not None
        # Per metre, between neighbouring nodes: as `Terrain.max_slope_deg` measures it.
        gy, gx = np.gradient(field_values, step, step)
        vertical_scale_m = math.tan(math.radians(max_slope_deg)) / float(np.max(np.hypot(gx, gy)))
    science = Raster(field_values, origin, origin, step, step)
    elevation = Raster(vertical_scale_m * field_values, origin, origin, step, step)
    return terrain_from_rasters(
        name,
        elevation,
        science,
        centre_xy_m=(0.0, 0.0),
        grid_size=grid_size,
        grid_spacing_m=spacing_m,
        metres_per_unit=metres_per_unit,
        science_blind_stride=science_blind_stride,
        margin_m=spacing_m,
        field_name=f"{name} y(x1, x2)",
        field_units="",
    )


def parabola(
    *,
    metres_per_unit: float = 20.0,
    vertical_scale_m: float = 1.7,
    resolution_m: float = 0.25,
    grid_size: int = 21,
    world_scale: float = 1.0,
) -> Terrain:
    """Parabola on [-1, 1]^2 paper units: by default a 40 m square, 2 m grid, 3.4 m relief.

    The driving surface extends one grid spacing past the grid, where the slope is
    steepest: atan(1.7 * 2 * 1.1 * sqrt(2) / 20) = 14.8 degrees by default.
    """
    return _analytic(
        "parabola",
        parabola_field,
        half_extent_units=1.0,
        metres_per_unit=metres_per_unit,
        vertical_scale_m=vertical_scale_m,
        resolution_m=resolution_m,
        grid_size=grid_size,
        science_blind_stride=2,
        world_scale=world_scale,
    )


def townsend(
    *,
    metres_per_unit: float = 20.0,
    vertical_scale_m: float = 0.9,
    resolution_m: float = 0.25,
    grid_size: int = 21,
    world_scale: float = 1.0,
) -> Terrain:
    """Townsend on [-1.75, 1.75]^2 paper units: by default a 70 m square, 3.5 m grid.

    The field's steepest gradient is about 7.5 per unit, so the driving surface peaks at
    atan(0.9 * 7.5 / 20) = 18.7 degrees with 3.4 m of relief.
    """
    return _analytic(
        "townsend",
        townsend_field,
        half_extent_units=1.75,
        metres_per_unit=metres_per_unit,
        vertical_scale_m=vertical_scale_m,
        resolution_m=resolution_m,
        grid_size=grid_size,
        science_blind_stride=4,
        world_scale=world_scale,
    )


def ramp(
    *,
    slope_deg: float = 15.0,
    length_m: float = 40.0,
    resolution_m: float = 0.25,
    grid_size: int = 11,
) -> Terrain:
    """A plane rising at ``slope_deg`` toward +x (north-south level): a mobility test bed.

    A square of ``length_m`` with a flat run-in of one grid spacing at the low (west) end
    before the slope starts, so a rover set down there starts level. The science field
    is the paper's parabola (Eq. 8) over the square, so the ramp is also a world to explore.
    """
    slope_deg = float(slope_deg)
    if not (math.isfinite(slope_deg) and 0 <= slope_deg <= 45):
        raise TerrainError(f"slope_deg must be in [0, 45] degrees, got {slope_deg!r}")
    length_m = positive_number("length_m", length_m)
    resolution_m = positive_number("resolution_m", resolution_m)
    if int(grid_size) != grid_size or grid_size < 3:
        raise TerrainError(f"grid_size must be an integer of at least 3, got {grid_size!r}")
    grid_size = int(grid_size)
    half_m = length_m / 2
    spacing_m = length_m / (grid_size - 1)
    per_cell = max(1, int(round(spacing_m / resolution_m)))
    fine = lattice_axis(half_m + spacing_m, spacing_m / per_cell)
    x, y = np.meshgrid(fine, fine)
    start_m = -half_m
    heights = math.tan(math.radians(slope_deg)) * np.clip(x - start_m, 0.0, None)
    step = float(fine[1] - fine[0])
    origin = float(fine[0])
    science = Raster(parabola_field(x / half_m, y / half_m), origin, origin, step, step)
    return terrain_from_rasters(
        "ramp",
        Raster(heights, origin, origin, step, step),
        science,
        centre_xy_m=(0.0, 0.0),
        grid_size=grid_size,
        grid_spacing_m=spacing_m,
        metres_per_unit=half_m,
        science_blind_stride=2,
        margin_m=spacing_m,
        field_name="parabola y(x1, x2) over the ramp",
        field_units="",
    )


#: The random-field family's splits: each draws its fields from its own random stream
#: (the spawn key of `numpy.random.SeedSequence`), so no field of one is a field of another.
RANDOM_FIELD_SPLITS = {"train": 0, "test": 1}
#: Random Fourier features of each random field: enough that a draw's one-point
#: distribution is Gaussian to within a few per cent (Rahimi & Recht 2007).
RANDOM_FIELD_FEATURES = 512


def random_field(
    *,
    field_seed: int = 0,
    split: str = "train",
    length_scale_min_units: float = 0.25,
    length_scale_max_units: float = 0.75,
    max_slope_deg: float = 15.0,
    metres_per_unit: float = 20.0,
    resolution_m: float = 0.25,
    grid_size: int = 21,
    world_scale: float = 1.0,
) -> Terrain:
    """A new world per ``field_seed``: a draw from a Gaussian-process prior on
    [-1, 1]^2 paper units, which is both the science field and the ground (as the paper's
    surfaces; by default a 40 m square with a 2 m grid).

    The prior has a zero mean, unit variance and a squared-exponential kernel whose length
    scale is drawn per field, log-uniform on [``length_scale_min_units``,
    ``length_scale_max_units``] paper units; the draw is a sum of
    `RANDOM_FIELD_FEATURES` random Fourier features (Rahimi & Recht 2007), so it is
    smooth and defined everywhere, not only on the planning grid. The ground is the field
    scaled so that its steepest slope over the driving surface is ``max_slope_deg``.

    ``split`` (`RANDOM_FIELD_SPLITS`) picks the random stream: the ``train`` and ``test``
    fields of any seeds are independent draws, so a policy trained on one split is tested
    on fields it never saw. The same seed and split give bitwise the same rasters on one
    machine (numpy's vectorised cosine may differ in the last bit between CPU families).
    """
    if split not in RANDOM_FIELD_SPLITS:
        raise TerrainError(f"unknown split {split!r}; expected one of {', '.join(RANDOM_FIELD_SPLITS)}")
    if isinstance(field_seed, bool) or not isinstance(field_seed, (int, np.integer)) or field_seed < 0:
        raise TerrainError(f"field_seed must be a non-negative integer, got {field_seed!r}")
    low = positive_number("length_scale_min_units", length_scale_min_units)
    high = positive_number("length_scale_max_units", length_scale_max_units)
    if high < low:
        raise TerrainError(
            f"length_scale_max_units ({high!r}) must be at least length_scale_min_units ({low!r})"
        )
    max_slope_deg = float(max_slope_deg)
    if not (math.isfinite(max_slope_deg) and 0 < max_slope_deg < 45):
        raise TerrainError(f"max_slope_deg must be in (0, 45) degrees, got {max_slope_deg!r}")
    # The lattice's options are checked where they are used (`_analytic`).
    rng = np.random.default_rng(
        np.random.SeedSequence(int(field_seed), spawn_key=(RANDOM_FIELD_SPLITS[split],))
    )
    length_scale = float(np.exp(rng.uniform(math.log(low), math.log(high))))
    count = RANDOM_FIELD_FEATURES
    # A squared-exponential kernel's spectral density is a Gaussian of sd 1 / length scale.
    frequencies = rng.normal(0.0, 1.0 / length_scale, size=(count, 2))
    phases = rng.uniform(0.0, 2.0 * math.pi, size=count)
    amplitude = math.sqrt(2.0 / count)

    def field(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
        points = np.stack([np.ravel(x1), np.ravel(x2)], axis=1)
        return (amplitude * np.cos(points @ frequencies.T + phases).sum(axis=1)).reshape(np.shape(x1))

    # Named by what sets the world, as the lunar swaths are (the defaults left out).
    suffix = [f"field_seed={int(field_seed)}"] if field_seed else []
    suffix += [] if split == "train" else [f"split={split}"]
    label = "random-field" + (f"({', '.join(suffix)})" if suffix else "")
    return _analytic(
        label,
        field,
        half_extent_units=1.0,
        metres_per_unit=metres_per_unit,
        vertical_scale_m=None,
        max_slope_deg=max_slope_deg,
        resolution_m=resolution_m,
        grid_size=grid_size,
        science_blind_stride=2,
        world_scale=world_scale,
    )
