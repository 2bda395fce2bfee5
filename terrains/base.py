"""The terrain value: driving elevation, science field and the paper's planning grid.

Coordinates are metres in a local, east-north frame whose origin is the centre of the
planning grid. Every raster stores row 0 at the *smallest* y (south) and column 0 at the
smallest x (west), the order MuJoCo uses for heightfields; GeoTIFF readers flip north-up
files on the way in.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "GRAVITY_M_S2",
    "MOON_RADIUS_M",
    "MOON_SOUTH_POLAR_STEREOGRAPHIC",
    "Projection",
    "Raster",
    "fill_holes",
    "Terrain",
    "TerrainError",
    "lattice_axis",
    "overlap_extent_m",
    "positive_number",
    "swath_centre_m",
    "centre_of_valid_nodes",
    "overlap_of_extents_m",
    "terrain_from_rasters",
]


class TerrainError(ValueError):
    """A terrain could not be built from the given data or options (a user mistake)."""


#: Surface gravity of the bodies a terrain may lie on, m/s^2 (NASA planetary fact sheets:
#: Moon 1.62, Mars 3.71, Earth 9.81 standard gravity rounded).
GRAVITY_M_S2: dict[str, float] = {"moon": 1.62, "mars": 3.71, "earth": 9.81}

#: The Moon's radius, metres: the sphere of the IAU 2015 report (Archinal et al. 2018,
#: Celest. Mech. Dyn. Astr. 130:22), the one PROJ's IAU_2015:30100 and its projections use.
MOON_RADIUS_M = 1_737_400.0


@dataclass(frozen=True)
class Projection:
    """The map projection of a terrain's source coordinates, as a GeoTIFF states it.

    A value to record and to write back, not a projection engine: no field changes how
    coordinates are read, which are metres on the map either way.

    Attributes:
        name: the projected CRS's name (the GeoTIFF's PCS or GT citation), or None.
        kind: ``"projected"`` (an EPSG code or a coordinate transformation is stated) or
            ``"unknown"`` (metric map coordinates whose projection the file does not say).
        method: the coordinate transformation, e.g. ``"polar_stereographic"``; None
            when not stated (an EPSG code implies it).
        epsg: EPSG code of the projected CRS; None when user-defined.
        authority_code: the same CRS in another register, e.g. ``"IAU_2015:30135"``. A
            GeoTIFF cannot store it: the reader fills it in when the definition matches
            one it knows (`terrains.geotiff.KNOWN_PROJECTIONS`).
        geographic_name: name of the base geographic CRS (the body's lat/lon), or None.
        geographic_epsg: EPSG code of the base geographic CRS; None when user-defined.
        semi_major_axis_m, semi_minor_axis_m: the body's ellipsoid, metres (equal for a
            sphere); None when the file gives them only through an EPSG code.
        prime_meridian_deg: longitude of the prime meridian, degrees.
        parameters: the method's parameters as sorted ``(name, value)`` pairs; names
            end in their unit (``_deg``, ``_m``; scale factors have none).
        linear_unit: unit of the map coordinates; always ``"metre"`` (others are refused).
    """

    name: str | None
    kind: str = "projected"
    method: str | None = None
    epsg: int | None = None
    authority_code: str | None = None
    geographic_name: str | None = None
    geographic_epsg: int | None = None
    semi_major_axis_m: float | None = None
    semi_minor_axis_m: float | None = None
    prime_meridian_deg: float = 0.0
    parameters: tuple[tuple[str, float], ...] = ()
    linear_unit: str = "metre"

    def __post_init__(self) -> None:
        if self.kind not in ("projected", "unknown"):
            raise TerrainError(f"projection kind must be 'projected' or 'unknown', got {self.kind!r}")
        pairs = tuple(sorted((str(name), float(value)) for name, value in dict(self.parameters).items()))
        object.__setattr__(self, "parameters", pairs)

    def same_definition(self, other: Projection) -> bool:
        """True when both define the same coordinates, whatever they are called: the same
        EPSG code, or the same method, parameters and body (to a part in 10^12)."""
        if self.kind != other.kind or self.linear_unit != other.linear_unit:
            return False
        if self.epsg is not None or other.epsg is not None:
            return self.epsg == other.epsg
        if self.method != other.method or dict(self.parameters).keys() != dict(other.parameters).keys():
            return False
        numbers = [(a, b) for (_, a), (_, b) in zip(self.parameters, other.parameters, strict=True)]
        numbers.append((self.prime_meridian_deg, other.prime_meridian_deg))
        for mine, theirs in (
            (self.semi_major_axis_m, other.semi_major_axis_m),
            (self.semi_minor_axis_m, other.semi_minor_axis_m),
        ):
            if (mine is None) != (theirs is None):
                return False
            if mine is not None:
                numbers.append((mine, theirs))
        return all(math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-9) for a, b in numbers)

    def as_dict(self) -> dict[str, object]:
        """A JSON-ready dict: every attribute, ``parameters`` as a ``{name: value}`` object."""
        return {
            "name": self.name,
            "kind": self.kind,
            "method": self.method,
            "epsg": self.epsg,
            "authority_code": self.authority_code,
            "geographic_name": self.geographic_name,
            "geographic_epsg": self.geographic_epsg,
            "semi_major_axis_m": self.semi_major_axis_m,
            "semi_minor_axis_m": self.semi_minor_axis_m,
            "prime_meridian_deg": self.prime_meridian_deg,
            "parameters": dict(self.parameters),
            "linear_unit": self.linear_unit,
        }


#: The Moon's south polar stereographic projection on the IAU 2015 sphere: PROJ's
#: IAU_2015:30135, "Moon (2015) - Sphere / Ocentric / South Polar" (EPSG method 9810,
#: Polar Stereographic variant A: origin at the pole, scale 1 there, no false origin).
#: Grid y points from the pole along the prime meridian, grid x along 90 deg E.
MOON_SOUTH_POLAR_STEREOGRAPHIC = Projection(
    name="Moon (2015) - Sphere / Ocentric / South Polar",
    method="polar_stereographic",
    authority_code="IAU_2015:30135",
    geographic_name="Moon (2015) - Sphere / Ocentric",
    semi_major_axis_m=MOON_RADIUS_M,
    semi_minor_axis_m=MOON_RADIUS_M,
    parameters=(
        ("latitude_of_natural_origin_deg", -90.0),
        ("longitude_of_natural_origin_deg", 0.0),
        ("scale_factor_at_natural_origin", 1.0),
        ("false_easting_m", 0.0),
        ("false_northing_m", 0.0),
    ),
)

#: Smoothing passes of `fill_holes` at each level of its pyramid.
FILL_PASSES = 40


def fill_holes(values: np.ndarray) -> np.ndarray:
    """``values`` (rows, cols) with every NaN replaced by a smooth surface from the data
    around it; data values are kept exactly.

    The fill approximates the membrane (Laplace) interpolation that MATLAB's
    ``regionfill`` solves exactly: each missing node ends near the mean of its four
    neighbours, so a hole is bridged by the smoothest surface that meets its edges, with
    no new pits or peaks. It is computed coarse to fine: the raster is halved (2x2 means
    of the nodes with data) until a level has no hole, each level's fill seeds the next
    finer one, and `FILL_PASSES` Jacobi passes over the missing nodes smooth it there.
    A hole of any size thus costs a few passes per level, not thousands.

    Raises:
        TerrainError: no value at all has data.
    """
    values = np.asarray(values, dtype=np.float64)
    missing = ~np.isfinite(values)
    if not missing.any():
        return values.copy()
    if missing.all():
        raise TerrainError("a raster with no data at all cannot be filled")
    rows, cols = values.shape
    if min(rows, cols) < 2:
        seed = np.full_like(values, float(np.nanmean(values)))  # the coarsest level: the mean
    else:
        # The next coarser level: means of 2x2 blocks (padded with NaN), ignoring gaps.
        padded = np.full((rows + rows % 2, cols + cols % 2), np.nan)
        padded[:rows, :cols] = values
        blocks = padded.reshape(padded.shape[0] // 2, 2, padded.shape[1] // 2, 2)
        counts = np.isfinite(blocks).sum(axis=(1, 3))
        coarse = np.where(counts > 0, np.nansum(blocks, axis=(1, 3)) / np.maximum(counts, 1), np.nan)
        seed = np.repeat(np.repeat(fill_holes(coarse), 2, axis=0), 2, axis=1)[:rows, :cols]
    filled = np.where(missing, seed, values)
    for _ in range(FILL_PASSES):
        edged = np.pad(filled, 1, mode="edge")
        neighbours = (edged[:-2, 1:-1] + edged[2:, 1:-1] + edged[1:-1, :-2] + edged[1:-1, 2:]) / 4
        filled = np.where(missing, neighbours, values)
    return filled


@dataclass(frozen=True)
class Raster:
    """A regular raster of values at node positions.

    Attributes:
        values: (rows, cols) float64; row 0 is the southern edge. NaN means no data.
        x0_m, y0_m: coordinates of node ``values[0, 0]``, metres.
        dx_m, dy_m: node spacing along x (columns) and y (rows), metres, both > 0.
    """

    values: np.ndarray
    x0_m: float
    y0_m: float
    dx_m: float
    dy_m: float

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=np.float64)
        if values.ndim != 2 or values.shape[0] < 2 or values.shape[1] < 2:
            raise TerrainError(f"a raster needs at least 2x2 values, got shape {values.shape}")
        for name in ("dx_m", "dy_m"):
            spacing = getattr(self, name)
            if not (math.isfinite(spacing) and spacing > 0):
                raise TerrainError(f"raster {name} must be a positive number, got {spacing!r}")
        for name in ("x0_m", "y0_m"):
            if not math.isfinite(getattr(self, name)):
                raise TerrainError(f"raster {name} must be finite, got {getattr(self, name)!r}")
        values = values.copy()
        values[~np.isfinite(values)] = np.nan
        values.setflags(write=False)
        object.__setattr__(self, "values", values)

    @property
    def shape(self) -> tuple[int, int]:
        return self.values.shape  # type: ignore[return-value]

    @property
    def x_m(self) -> np.ndarray:
        """(cols,) node x coordinates, metres."""
        return self.x0_m + self.dx_m * np.arange(self.shape[1])

    @property
    def y_m(self) -> np.ndarray:
        """(rows,) node y coordinates, metres."""
        return self.y0_m + self.dy_m * np.arange(self.shape[0])

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the node positions, metres."""
        rows, cols = self.shape
        return (
            self.x0_m,
            self.x0_m + self.dx_m * (cols - 1),
            self.y0_m,
            self.y0_m + self.dy_m * (rows - 1),
        )

    def sample(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear interpolation at points.

        Args:
            xy: (..., 2) positions, metres.
        Returns:
            (...) values; NaN outside the raster or where a neighbouring node has no data.
        """
        xy = np.asarray(xy, dtype=np.float64)
        rows, cols = self.shape
        # Continuous (fractional) column and row indices of each point.
        u = (xy[..., 0] - self.x0_m) / self.dx_m
        v = (xy[..., 1] - self.y0_m) / self.dy_m
        # A point within a hair of the last node belongs to the last cell, not outside.
        eps = 1e-9
        inside = (u >= -eps) & (u <= cols - 1 + eps) & (v >= -eps) & (v <= rows - 1 + eps)
        u = np.clip(np.nan_to_num(u), 0.0, cols - 1.0)
        v = np.clip(np.nan_to_num(v), 0.0, rows - 1.0)
        c0 = np.minimum(np.floor(u).astype(np.int64), cols - 2)
        r0 = np.minimum(np.floor(v).astype(np.int64), rows - 2)
        fu = u - c0
        fv = v - r0
        z = self.values
        out = np.zeros(np.broadcast(fu, fv).shape)
        for rows_at, cols_at, weight in (
            (r0, c0, (1 - fu) * (1 - fv)),
            (r0, c0 + 1, fu * (1 - fv)),
            (r0 + 1, c0, (1 - fu) * fv),
            (r0 + 1, c0 + 1, fu * fv),
        ):
            # A node with zero weight must not matter: NaN * 0 would turn a point exactly on
            # a valid node into a gap whenever a neighbouring node has no data.
            out = out + np.where(weight > 0, z[rows_at, cols_at] * weight, 0.0)
        return np.where(inside, out, np.nan)

    @property
    def missing(self) -> np.ndarray:
        """(rows, cols) bool: nodes without data."""
        return np.isnan(self.values)

    def filled(self) -> Raster:
        """This raster with its holes filled smoothly from their edges (`fill_holes`): a
        surface to drive on; `missing` of the original still says where data lacked."""
        if not self.missing.any():
            return self
        return Raster(fill_holes(self.values), self.x0_m, self.y0_m, self.dx_m, self.dy_m)

    def crop(self, x_min: float, x_max: float, y_min: float, y_max: float) -> Raster:
        """The smallest sub-raster whose nodes cover [x_min, x_max] x [y_min, y_max]."""
        x, y = self.x_m, self.y_m
        c0 = max(int(np.searchsorted(x, x_min, side="right")) - 1, 0)
        c1 = min(int(np.searchsorted(x, x_max, side="left")), len(x) - 1)
        r0 = max(int(np.searchsorted(y, y_min, side="right")) - 1, 0)
        r1 = min(int(np.searchsorted(y, y_max, side="left")), len(y) - 1)
        c1 = max(c1, c0 + 1)
        r1 = max(r1, r0 + 1)
        return Raster(
            self.values[r0 : r1 + 1, c0 : c1 + 1],
            float(x[c0]),
            float(y[r0]),
            self.dx_m,
            self.dy_m,
        )

    def shifted(self, dx_m: float, dy_m: float) -> Raster:
        """The same raster with its origin moved by (dx_m, dy_m)."""
        return Raster(self.values, self.x0_m + dx_m, self.y0_m + dy_m, self.dx_m, self.dy_m)


def lattice_axis(half_extent_m: float, spacing_m: float) -> np.ndarray:
    """Node coordinates -half..+half at ``spacing_m``, exact multiples of the spacing."""
    count = int(round(2 * half_extent_m / spacing_m)) + 1
    return (np.arange(count) - (count - 1) / 2) * spacing_m


@dataclass(frozen=True)
class Terrain:
    """One world: what the rover drives on, what it measures, and where it may sample.

    Attributes:
        name: registry name or a description of the source files.
        elevation: driving surface, metres above the datum (fine resolution).
        science: the science field y(x, y) in ``field_units`` (any resolution).
        grid_xy_m: (m, 2) planning-grid cell positions, metres. Cells without data are
            left out, so m can be below rows * cols.
        grid_cells: (m, 2) int (row, col) lattice index of each cell; row 0 is south.
        grid_shape: (rows, cols) of the full lattice.
        grid_spacing_m: lattice spacing Δr, metres.
        truth: (m,) noiseless science value at each cell.
        true_min_xy_m: (2,) position of the cell with the smallest truth, metres.
        metres_per_unit: metres per unit of the paper's coordinates (the paper's numbers
            are ``metres / metres_per_unit``; 1000 for the lunar swaths, whose paper unit
            is the kilometre).
        default_samples: the paper's stopping count for this surface.
        science_blind_stride: d_sample of the snake and spiral paths, in cells.
        gravity_m_s2: gravity magnitude for physics.
        default_soil: the soil a physics run drives on unless told otherwise (a soil
            name, see ``rover-sim list``). Every built-in terrain keeps ``rigid``, the
            ground their published results were made on, so those stay reproducible.
        field_name, field_units: what the science field is, for labels.
        origin_world_m: (2,) where the local origin lies in the source data's frame.
        projection: the map projection of that frame (`Projection`), or None when it is
            no map (the analytic terrains) or the source did not say which.
        mapped_elevation: the ground as an orbiter could map it, before the map product's
            own resolution and error: the elevation without what no orbital map shows
            (rocks and fresh craters below its resolution, `terrains.hazards`); None when
            the map would show all of `elevation`.
    """

    name: str
    elevation: Raster
    science: Raster
    grid_xy_m: np.ndarray
    grid_cells: np.ndarray
    grid_shape: tuple[int, int]
    grid_spacing_m: float
    truth: np.ndarray
    true_min_xy_m: np.ndarray
    metres_per_unit: float
    default_samples: int
    science_blind_stride: int
    gravity_m_s2: float = 9.81
    default_soil: str = "rigid"
    field_name: str = "science value"
    field_units: str = ""
    origin_world_m: np.ndarray = field(default_factory=lambda: np.zeros(2))
    projection: Projection | None = None
    mapped_elevation: Raster | None = None

    def __post_init__(self) -> None:
        arrays = {
            "grid_xy_m": np.asarray(self.grid_xy_m, dtype=np.float64),
            "grid_cells": np.asarray(self.grid_cells, dtype=np.int64),
            "truth": np.asarray(self.truth, dtype=np.float64),
            "true_min_xy_m": np.asarray(self.true_min_xy_m, dtype=np.float64),
            "origin_world_m": np.asarray(self.origin_world_m, dtype=np.float64),
        }
        m = arrays["grid_xy_m"].shape[0]
        if arrays["grid_xy_m"].shape != (m, 2) or arrays["grid_cells"].shape != (m, 2):
            raise TerrainError("grid_xy_m and grid_cells must both have shape (m, 2)")
        if arrays["truth"].shape != (m,):
            raise TerrainError(f"truth must have shape ({m},), got {arrays['truth'].shape}")
        rows, cols = self.grid_shape
        if rows < 3 or cols < 3:
            raise TerrainError(f"the planning grid must be at least 3x3, got {rows}x{cols}")
        if m < 3:
            raise TerrainError(f"the planning grid has only {m} cells with data; need at least 3")
        for value in arrays.values():
            value.setflags(write=False)
            if not np.all(np.isfinite(value)):
                raise TerrainError("terrain arrays must be finite")
        for key, value in arrays.items():
            object.__setattr__(self, key, value)

    @property
    def num_cells(self) -> int:
        return int(self.grid_xy_m.shape[0])

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the planning grid cells, metres."""
        x, y = self.grid_xy_m[:, 0], self.grid_xy_m[:, 1]
        return float(x.min()), float(x.max()), float(y.min()), float(y.max())

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """Measured elevation (metres) at (..., 2) positions; NaN off the map or in a data hole."""
        return self.elevation.sample(xy)

    @functools.cached_property
    def driving_surface(self) -> Raster:
        """The elevation with its holes filled smoothly from their edges (`Raster.filled`):
        the ground the rover drives on. Where the data lacked stays unknown in `elevation`
        (`height_at`), for the planner, the metrics and the figures."""
        return self.elevation.filled()

    def ground_at(self, xy: np.ndarray) -> np.ndarray:
        """Height (metres) of the ground the rover drives on at (..., 2) positions; NaN off the map."""
        return self.driving_surface.sample(xy)

    @property
    def orbital_source(self) -> Raster:
        """What an orbital map of this terrain is made from: `mapped_elevation`, else the
        elevation itself."""
        return self.elevation if self.mapped_elevation is None else self.mapped_elevation

    def science_at(self, xy: np.ndarray) -> np.ndarray:
        """Noiseless science value at (..., 2) positions; NaN off the map or in gaps."""
        return self.science.sample(xy)

    def max_slope_deg(self) -> float:
        """Steepest slope of the driving surface between neighbouring nodes, degrees."""
        z = self.elevation.values
        gy, gx = np.gradient(z, self.elevation.dy_m, self.elevation.dx_m)
        return float(np.degrees(np.arctan(np.nanmax(np.hypot(gx, gy)))))


def terrain_from_rasters(
    name: str,
    elevation: Raster,
    science: Raster,
    *,
    centre_xy_m: tuple[float, float],
    grid_size: int,
    grid_spacing_m: float,
    metres_per_unit: float,
    science_blind_stride: int,
    default_samples: int | None = None,
    margin_m: float | None = None,
    **terrain_fields: object,
) -> Terrain:
    """Build a terrain: lay the square planning grid, sample the field, drop empty cells.

    The grid has ``grid_size`` x ``grid_size`` cells at ``grid_spacing_m``, centred on
    ``centre_xy_m`` (in the rasters' frame); the result is re-centred so that this point
    becomes the origin. The elevation raster is cropped to the grid plus ``margin_m``
    (default: one grid spacing) so that a large DEM does not become a large scene.
    A cell is kept where both the science field and the elevation have data.

    ``default_samples`` defaults to the paper's rule: half the full lattice, rounded down.
    """
    if grid_size < 3:
        raise TerrainError(f"the planning grid must be at least 3x3, got {grid_size}x{grid_size}")
    if not (math.isfinite(grid_spacing_m) and grid_spacing_m > 0):
        raise TerrainError(f"grid spacing must be a positive number of metres, got {grid_spacing_m!r}")
    cx, cy = float(centre_xy_m[0]), float(centre_xy_m[1])
    half = grid_spacing_m * (grid_size - 1) / 2
    axis = (np.arange(grid_size) - (grid_size - 1) / 2) * grid_spacing_m
    rows_idx, cols_idx = np.meshgrid(np.arange(grid_size), np.arange(grid_size), indexing="ij")
    cells = np.stack([rows_idx.ravel(), cols_idx.ravel()], axis=1)
    local_xy = np.stack([axis[cells[:, 1]], axis[cells[:, 0]]], axis=1)
    source_xy = local_xy + np.array([cx, cy])

    values = science.sample(source_xy)
    heights = elevation.sample(source_xy)
    keep = np.isfinite(values) & np.isfinite(heights)
    if not keep.any():
        raise TerrainError(
            f"no planning cell of the {grid_size}x{grid_size} grid centred at ({cx:.1f}, {cy:.1f}) m "
            "has both elevation and science data: the rasters do not overlap there or hold only nodata"
        )
    margin = grid_spacing_m if margin_m is None else margin_m
    driving = elevation.crop(cx - half - margin, cx + half + margin, cy - half - margin, cy + half + margin)
    field_raster = science.crop(
        cx - half - margin, cx + half + margin, cy - half - margin, cy + half + margin
    )
    truth = values[keep]
    grid_xy = local_xy[keep]
    return Terrain(
        name=name,
        elevation=driving.shifted(-cx, -cy),
        science=field_raster.shifted(-cx, -cy),
        grid_xy_m=grid_xy,
        grid_cells=cells[keep],
        grid_shape=(grid_size, grid_size),
        grid_spacing_m=float(grid_spacing_m),
        truth=truth,
        true_min_xy_m=grid_xy[int(np.argmin(truth))],
        metres_per_unit=float(metres_per_unit),
        default_samples=int(default_samples if default_samples is not None else grid_size**2 // 2),
        science_blind_stride=int(science_blind_stride),
        origin_world_m=np.array([cx, cy]),
        **terrain_fields,  # type: ignore[arg-type]
    )


def positive_number(name: str, value: object) -> float:
    """``value`` as a finite float > 0, or TerrainError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TerrainError(f"{name} must be a positive number, got {value!r}")
    number = float(value)
    if not (math.isfinite(number) and number > 0):
        raise TerrainError(f"{name} must be a positive number, got {value!r}")
    return number


def overlap_extent_m(
    a: Raster, b: Raster, *, labels: tuple[str, str] = ("elevation", "science")
) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) shared by the node extents of two rasters, metres.

    Raises:
        TerrainError: the rasters do not overlap; the message gives both extents.
    """
    return overlap_of_extents_m(a.extent_m, b.extent_m, labels=labels)


def overlap_of_extents_m(
    a: tuple[float, float, float, float],
    b: tuple[float, float, float, float],
    *,
    labels: tuple[str, str] = ("elevation", "science"),
) -> tuple[float, float, float, float]:
    """`overlap_extent_m` of two node extents (x_min, x_max, y_min, y_max), metres."""
    ax0, ax1, ay0, ay1 = a
    bx0, bx1, by0, by1 = b
    x_min, x_max = max(ax0, bx0), min(ax1, bx1)
    y_min, y_max = max(ay0, by0), min(ay1, by1)
    if x_min > x_max or y_min > y_max:
        raise TerrainError(
            f"the {labels[0]} raster (x {ax0:.1f}..{ax1:.1f} m, y {ay0:.1f}..{ay1:.1f} m) and the "
            f"{labels[1]} raster (x {bx0:.1f}..{bx1:.1f} m, y {by0:.1f}..{by1:.1f} m) do not overlap"
        )
    return x_min, x_max, y_min, y_max


def swath_centre_m(
    elevation: Raster, science: Raster, *, labels: tuple[str, str] = ("elevation", "science")
) -> tuple[float, float]:
    """The paper's swath centre: the science node nearest the mean position of valid DEM data.

    Only DEM nodes with data inside the overlap of the two rasters count. The science
    node is searched in the whole science raster (it need not have data itself).

    Returns:
        (x, y) of that science node, metres, in the rasters' frame.
    Raises:
        TerrainError: the rasters do not overlap, or the DEM has no data in the overlap.
    """
    x_min, x_max, y_min, y_max = overlap_extent_m(elevation, science, labels=labels)
    x, y = elevation.x_m, elevation.y_m
    columns = (x >= x_min) & (x <= x_max)
    rows = (y >= y_min) & (y <= y_max)
    valid = np.isfinite(elevation.values[np.ix_(rows, columns)])
    science_grid = (
        science.x0_m,
        science.dx_m,
        science.shape[1],
        science.y0_m,
        science.dy_m,
        science.shape[0],
    )
    return centre_of_valid_nodes(
        x[columns], y[rows], valid.sum(axis=0), valid.sum(axis=1), science_grid, labels=labels
    )


def centre_of_valid_nodes(
    x_m: np.ndarray,
    y_m: np.ndarray,
    column_counts: np.ndarray,
    row_counts: np.ndarray,
    science_grid: tuple[float, float, int, float, float, int],
    *,
    labels: tuple[str, str] = ("elevation", "science"),
) -> tuple[float, float]:
    """`swath_centre_m` from counts: the science node nearest the mean position of the
    DEM nodes with data, given the overlap's node coordinates (``x_m``, ``y_m``) and how
    many valid nodes each of its columns and rows holds. The counts can be summed block by
    block (`terrains.geotiff` does for a DEM too large to hold), and give the same centre,
    bit for bit, as the whole raster's. ``science_grid`` is (x0_m, dx_m, cols, y0_m, dy_m,
    rows) of the science raster's nodes."""
    count = int(column_counts.sum())
    if count == 0:
        raise TerrainError(f"the {labels[0]} raster has no data where it overlaps the {labels[1]} raster")
    mean_x = float(column_counts @ x_m) / count
    mean_y = float(row_counts @ y_m) / count
    x0_m, dx_m, science_cols, y0_m, dy_m, science_rows = science_grid
    col = int(np.clip(np.round((mean_x - x0_m) / dx_m), 0, science_cols - 1))
    row = int(np.clip(np.round((mean_y - y0_m) / dy_m), 0, science_rows - 1))
    return float(x0_m + dx_m * np.arange(science_cols)[col]), float(
        y0_m + dy_m * np.arange(science_rows)[row]
    )
