"""The science colour scale: one colour map and one rule for the range it spans.

Everything that colours science values (the MuJoCo terrain texture, the rendered sample
markers, the samples in the MCAP log's 3D scene, exported meshes) maps a terrain's values
through `science_colours` over `science_range(terrain)`, so one value has one colour
everywhere. It lives in the lowest layer because terrain exports need it too; matplotlib
figures use viridis, which this map follows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from terrains.base import Terrain

__all__ = ["MISSING_RGB", "RANGE_SAMPLES_PER_SIDE", "range_step", "science_colours", "science_range"]

#: Colour of a value with no data (NaN): mid grey, outside the colour map's hues.
MISSING_RGB = (0.5, 0.5, 0.5)

# A perceptually ordered colour map (dark violet - blue - teal - green - yellow, close to
# viridis), given by anchors and interpolated linearly between them.
_COLOUR_ANCHORS = np.array(
    [
        [0.27, 0.00, 0.33],
        [0.23, 0.32, 0.55],
        [0.13, 0.57, 0.55],
        [0.37, 0.79, 0.38],
        [0.99, 0.91, 0.14],
    ]
)


def science_colours(values: np.ndarray, *, value_range: tuple[float, float] | None = None) -> np.ndarray:
    """RGB colour of each science value.

    Args:
        values: (...) science values, any units; NaN means no data.
        value_range: (low, high) mapped to the two ends of the colour map; values outside
            are clipped. Default: the finite minimum and maximum of ``values``.
    Returns:
        (..., 3) float64 RGB in [0, 1]; `MISSING_RGB` where the value is not finite.
    """
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    if value_range is not None:
        low, high = float(value_range[0]), float(value_range[1])
    elif finite.any():
        low, high = float(values[finite].min()), float(values[finite].max())
    else:
        low, high = 0.0, 1.0
    # A constant field has no range; max() keeps the division finite and maps it to the low end.
    t = np.clip((np.where(finite, values, low) - low) / max(high - low, 1e-12), 0.0, 1.0)
    position = t * (len(_COLOUR_ANCHORS) - 1)
    lower = np.minimum(position.astype(np.int64), len(_COLOUR_ANCHORS) - 2)
    fraction = (position - lower)[..., None]
    rgb = _COLOUR_ANCHORS[lower] * (1.0 - fraction) + _COLOUR_ANCHORS[lower + 1] * fraction
    rgb[~finite] = MISSING_RGB
    return rgb


#: The range is taken on the elevation nodes, every k-th so that at most this many lie
#: along a side (a 1024-pixel texture shows no finer detail).
RANGE_SAMPLES_PER_SIDE = 1024


def science_range(terrain: Terrain) -> tuple[float, float]:
    """(low, high): the finite science values on ``terrain``'s elevation nodes (every
    k-th, as the texture samples them); (0, 1) where the field has no finite value."""
    elevation = terrain.elevation
    step = range_step(elevation.shape)
    grid = np.stack(np.meshgrid(elevation.x_m[::step], elevation.y_m[::step]), axis=-1)
    values = terrain.science_at(grid)
    if not np.isfinite(values).any():
        return 0.0, 1.0
    return float(np.nanmin(values)), float(np.nanmax(values))


def range_step(shape: tuple[int, ...]) -> int:
    """Every how many nodes the range (and the texture) samples a raster of ``shape``."""
    return max(1, max(shape) // RANGE_SAMPLES_PER_SIDE)
