"""Terrains: frozen `Terrain` values built by plain functions.

The registry maps a name to a ``"module:function"`` entry point, so listing names imports
nothing heavy; `rover_sim.registry` resolves them.
"""

from terrains.base import Raster, Terrain, TerrainError, terrain_from_rasters

#: Built-in terrain plugins: name -> ("module:attribute", one line for `rover-sim list`).
BUILTINS: dict[str, tuple[str, ...]] = {
    "parabola": (
        "terrains.analytic:parabola",
        "y = x1^2 + x2^2 on [-1, 1]^2; 40 m square, 21x21 grid, the terrain is the field",
    ),
    "townsend": (
        "terrains.analytic:townsend",
        "Townsend function on [-1.75, 1.75]^2; 70 m square, 21x21 grid, the terrain is the field",
    ),
    "ramp": (
        "terrains.analytic:ramp",
        "a plane at slope_deg (default 15) rising east; 40 m square, 11x11 grid: a mobility test bed",
    ),
    "random-field": (
        "terrains.analytic:random_field",
        "a Gaussian-process draw per field_seed (train or test split), the ground and the field; "
        "40 m square, 21x21 grid",
    ),
    "lunar-3km": (
        "terrains.lunar:lunar_3km",
        "generated polar crater swath, 3 km, 13x13 grid at 250 m; hydroxyl-like field",
    ),
    "lunar-6km": (
        "terrains.lunar:lunar_6km",
        "generated polar crater swath, 6 km, 25x25 grid at 250 m; hydroxyl-like field",
    ),
}

__all__ = ["BUILTINS", "Raster", "Terrain", "TerrainError", "terrain_from_rasters"]
