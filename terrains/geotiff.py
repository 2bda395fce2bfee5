"""Rasters in and out, and terrains built from a DEM and a science map.

Reading goes through GDAL (`terrains.rasters`): any GeoTIFF GDAL reads (every compression
and predictor, tiled, striped, BigTIFF, COG), ISIS3 cubes, PDS4 and PDS3 products. GDAL
gives the pixels, nodata, scale and offset (physical = stored * scale + offset) and the
geotransform; a PixelIsPoint GeoTIFF's tiepoint is a node, a PixelIsArea one (GDAL's
default and what `write_geotiff` writes) a pixel's corner, as GDAL reads them.

Rasters in memory (`terrains.base.Raster`) hold node values south-first; a pixel's node is
its centre, half a pixel inside its corner.

The paper's original data used these conventions: a 5 m Shoemaker DEM stored as int16
half-metres with nodata 32767 and no scale tag (read it with ``scale=0.5``), and a 250 m
LAMP on/off-ratio map as float32 with nodata -9999. `terrains.lunar.write_crater_geotiffs`
writes the generated crater the same way.

Map projection. A GeoTIFF's GeoKey directory (34735, with its doubles in 34736 and text in
34737) says what the map coordinates are; `read_projection` reads it into a
`terrains.base.Projection` key for key, by hand (`_geo_keys_of` says why), and takes an
ISIS3 or PDS4 product's from GDAL's CRS. `write_geotiff` writes a Projection as GeoTIFF 1.1
keys the way GDAL reads a user-defined projected CRS (or an EPSG code when the projection
has one); `write_raster_pair`, and so ``rover-sim terrain export``, writes cloud-optimised
GeoTIFFs through GDAL in the Moon's south polar stereographic
(`terrains.base.MOON_SOUTH_POLAR_STEREOGRAPHIC`, PROJ's IAU_2015:30135) unless told
otherwise. `terrain_from_geotiff` puts the projection on the terrain as
``terrain.projection``. A DEM in geographic coordinates (latitude and longitude in
degrees) or in map units other than metres is refused with a message saying how to
reproject it; a science map in another CRS is warped onto the DEM's; a raster without a
CRS still reads, with no projection (None).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import tifffile

from terrains.atomic import atomic_path
from terrains.base import (
    GRAVITY_M_S2,
    MOON_SOUTH_POLAR_STEREOGRAPHIC,
    Projection,
    Raster,
    Terrain,
    TerrainError,
    centre_of_valid_nodes,
    overlap_extent_m,
    overlap_of_extents_m,
    positive_number,
    swath_centre_m,
    terrain_from_rasters,
)
from terrains.rasters import (
    RasterInfo,
    body_of_crs,
    check_size,
    map_xy_m_of_lon_lat,
    open_raster,
    pixel_window,
    projection_of_crs,
    raster_info,
    read_gaps,
    read_window,
)

__all__ = [
    "KNOWN_PROJECTIONS",
    "crs_of_projection",
    "read_geotiff",
    "read_projection",
    "write_geotiff",
    "write_raster_pair",
    "terrain_from_geotiff",
]

MODEL_PIXEL_SCALE_TAG = 33550
MODEL_TIEPOINT_TAG = 33922
MODEL_TRANSFORMATION_TAG = 34264
GEO_KEY_DIRECTORY_TAG = 34735
GEO_DOUBLE_PARAMS_TAG = 34736
GEO_ASCII_PARAMS_TAG = 34737
GDAL_METADATA_TAG = 42112
GDAL_NODATA_TAG = 42113

# GeoKeys and their codes: OGC GeoTIFF 1.1 (OGC 19-008r4). 1.1 renames a few keys
# (GeodeticCRSGeoKey for GeographicTypeGeoKey, ...) but keeps their numbers.
GEO_KEY_DIRECTORY_VERSION = (1, 1, 1)  # KeyDirectoryVersion, KeyRevision, MinorRevision: 1.1
GT_MODEL_TYPE_GEO_KEY = 1024
GT_RASTER_TYPE_GEO_KEY = 1025
GT_CITATION_GEO_KEY = 1026
GEOGRAPHIC_TYPE_GEO_KEY = 2048
GEOG_CITATION_GEO_KEY = 2049
GEOG_GEODETIC_DATUM_GEO_KEY = 2050
GEOG_PRIME_MERIDIAN_GEO_KEY = 2051
GEOG_LINEAR_UNITS_GEO_KEY = 2052
GEOG_ANGULAR_UNITS_GEO_KEY = 2054
GEOG_ELLIPSOID_GEO_KEY = 2056
GEOG_SEMI_MAJOR_AXIS_GEO_KEY = 2057
GEOG_SEMI_MINOR_AXIS_GEO_KEY = 2058
GEOG_INV_FLATTENING_GEO_KEY = 2059
GEOG_PRIME_MERIDIAN_LONG_GEO_KEY = 2061
PROJECTED_CS_TYPE_GEO_KEY = 3072
PCS_CITATION_GEO_KEY = 3073
PROJECTION_GEO_KEY = 3074
PROJ_COORD_TRANS_GEO_KEY = 3075
PROJ_LINEAR_UNITS_GEO_KEY = 3076
PROJ_LINEAR_UNIT_SIZE_GEO_KEY = 3077
PROJ_NAT_ORIGIN_LONG_GEO_KEY = 3080
PROJ_STRAIGHT_VERT_POLE_LONG_GEO_KEY = 3095
MODEL_TYPE_PROJECTED = 1
MODEL_TYPE_GEOGRAPHIC = 2
MODEL_TYPE_GEOCENTRIC = 3
RASTER_PIXEL_IS_AREA = 1
RASTER_PIXEL_IS_POINT = 2
USER_DEFINED = 32767
LINEAR_METER = 9001
ANGULAR_RADIAN = 9101
ANGULAR_DEGREE = 9102
ANGULAR_UNIT_CODES = range(9101, 9123)  # EPSG's angle units: radian 9101 .. degree 9122
LINEAR_UNIT_NAMES = {9001: "metre", 9002: "foot", 9003: "US survey foot", 9036: "kilometre"}

#: GeoTIFF coordinate transformation codes (ProjCoordTransGeoKey) and the names a
#: `Projection` gives them.
COORDINATE_TRANSFORMATIONS: dict[int, str] = {
    1: "transverse_mercator",
    2: "transverse_mercator_modified_alaska",
    3: "oblique_mercator",
    4: "oblique_mercator_laborde",
    5: "oblique_mercator_rosenmund",
    6: "oblique_mercator_spherical",
    7: "mercator",
    8: "lambert_conformal_conic_2sp",
    9: "lambert_conformal_conic_1sp",
    10: "lambert_azimuthal_equal_area",
    11: "albers_equal_area",
    12: "azimuthal_equidistant",
    13: "equidistant_conic",
    14: "stereographic",
    15: "polar_stereographic",
    16: "oblique_stereographic",
    17: "equirectangular",
    18: "cassini_soldner",
    19: "gnomonic",
    20: "miller_cylindrical",
    21: "orthographic",
    22: "polyconic",
    23: "robinson",
    24: "sinusoidal",
    25: "van_der_grinten",
    26: "new_zealand_map_grid",
    27: "transverse_mercator_south_oriented",
    28: "cylindrical_equal_area",
}
CT_POLAR_STEREOGRAPHIC = 15

#: Projection parameter GeoKeys (all doubles) and the `Projection` parameter names.
#: Angles are in GeogAngularUnits (degrees unless stated), lengths in ProjLinearUnits.
PARAMETER_GEO_KEYS: dict[int, str] = {
    3078: "latitude_of_standard_parallel_1_deg",
    3079: "latitude_of_standard_parallel_2_deg",
    3080: "longitude_of_natural_origin_deg",
    3081: "latitude_of_natural_origin_deg",
    3082: "false_easting_m",
    3083: "false_northing_m",
    3084: "longitude_of_false_origin_deg",
    3085: "latitude_of_false_origin_deg",
    3086: "easting_at_false_origin_m",
    3087: "northing_at_false_origin_m",
    3088: "longitude_of_centre_deg",
    3089: "latitude_of_centre_deg",
    3090: "easting_at_centre_m",
    3091: "northing_at_centre_m",
    3092: "scale_factor_at_natural_origin",
    3093: "scale_factor_at_centre",
    3094: "azimuth_deg",
    3095: "longitude_of_straight_vertical_pole_deg",
}

#: Projections the reader names by their register code when a file defines one of them
#: (a GeoTIFF has no key for an IAU code).
KNOWN_PROJECTIONS: tuple[Projection, ...] = (MOON_SOUTH_POLAR_STEREOGRAPHIC,)

#: How to reproject a raster that is in degrees, for the messages that refuse one.
REPROJECT_EXAMPLE = (
    "gdalwarp -s_srs IAU_2015:30100 -t_srs IAU_2015:30135 -r bilinear IN.tif OUT.tif "
    "(the Moon's south polar stereographic; GDAL 3.5 or later, older ones take "
    "-t_srs '+proj=stere +lat_0=-90 +lon_0=0 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m')"
)

# The original Shoemaker files' conventions.
ORIGINAL_DEM_DTYPE = "int16"
ORIGINAL_DEM_SCALE_M = 0.5  # metres per stored count
ORIGINAL_DEM_NODATA = 32767
ORIGINAL_SCIENCE_DTYPE = "float32"
ORIGINAL_SCIENCE_NODATA = -9999.0

DEFAULT_MIN_SPACING_M = 250.0  # without a science raster: at least this ...
DEFAULT_SPACING_DEM_PIXELS = 10  # ... or this many DEM pixels, whichever is larger
DEFAULT_MAX_SWATH_M = 6000.0  # the paper's largest swath
DEFAULT_BODY = "moon"  # a DEM whose CRS names no body: the one this simulator is built for


# ---------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------


def write_geotiff(
    path: str | os.PathLike[str],
    raster: Raster,
    *,
    dtype: str | np.dtype = "float32",
    scale: float = 1.0,
    offset: float = 0.0,
    nodata: float | None = None,
    scale_tags: bool = True,
    projection: Projection | None = None,
    cog: bool = False,
) -> None:
    """Write a raster as a single-band, north-up, PixelIsArea GeoTIFF.

    Args:
        path: file to write; replaced atomically (a temporary file in the same folder is
            renamed over it), so a failed write leaves any earlier file intact.
        raster: values in physical units; NaN is no data.
        dtype: stored sample type: a float or integer numpy type name.
        scale, offset: stored = (value - offset) / scale, rounded for integer types
            (physical = stored * scale + offset, GDAL's convention).
        nodata: stored value that marks no data (GDAL_NODATA). Needed for integer types
            when the raster has gaps; for float types NaN is stored when it is None. A
            valid value that stores as ``nodata`` reads back as no data, as in GDAL.
        scale_tags: write scale and offset to GDAL_METADATA when they are not 1 and 0.
            The original Shoemaker DEM has no such tag; pass False to mimic it.
        projection: the map projection of the raster's coordinates, written as GeoKeys:
            its EPSG code, or a user-defined CRS as GDAL reads one. None writes only
            "projected, in metres", as for a local frame.
        cog: write a cloud-optimised GeoTIFF through GDAL (`_write_cog`: tiled, deflate
            with a predictor, overviews) rather than this module's plain striped file.
    Raises:
        TerrainError: bad options, or values that do not fit the stored type.
    """
    path = Path(path)
    try:
        stored_type = np.dtype(dtype)
    except TypeError:
        raise TerrainError(f"dtype must be a numpy float or integer type name, got {dtype!r}") from None
    if stored_type.kind not in "iuf":
        raise TerrainError(f"dtype must be a float or integer type (e.g. float32, int16), got {stored_type}")
    scale = float(scale)
    offset = float(offset)
    if not (math.isfinite(scale) and scale != 0):
        raise TerrainError(f"scale must be a finite, non-zero number, got {scale!r}")
    if not math.isfinite(offset):
        raise TerrainError(f"offset must be finite, got {offset!r}")
    if not path.parent.is_dir():
        raise TerrainError(f"cannot write {path}: folder {path.parent} does not exist")

    values = raster.values[::-1]  # north-up: file row 0 is the northern edge
    gaps = np.isnan(values)
    stored = (values - offset) / scale
    if stored_type.kind == "f":
        data = stored.astype(stored_type)
        if nodata is not None:
            nodata = float(nodata)
            data[gaps] = nodata
    else:
        limits = np.iinfo(stored_type)
        if nodata is None and gaps.any():
            raise TerrainError(
                f"the raster has gaps, so an integer dtype ({stored_type}) needs a nodata value"
            )
        if nodata is not None:
            if not (float(nodata).is_integer() and limits.min <= nodata <= limits.max):
                raise TerrainError(f"nodata must be an integer within {stored_type}'s range, got {nodata!r}")
            nodata = int(nodata)
        counts = np.rint(np.where(gaps, 0.0, stored))
        valid_counts = counts[~gaps]
        if valid_counts.size and (valid_counts.min() < limits.min or valid_counts.max() > limits.max):
            raise TerrainError(
                f"values {np.nanmin(values):g}..{np.nanmax(values):g} do not fit {stored_type} with "
                f"scale {scale:g} and offset {offset:g}"
            )
        data = counts.astype(stored_type)
        if nodata is not None:
            data[gaps] = nodata

    rows, _ = raster.shape
    north_m = raster.y0_m + raster.dy_m * (rows - 1)
    if cog:
        _write_cog(
            path,
            data,
            left_m=raster.x0_m - raster.dx_m / 2,
            top_m=north_m + raster.dy_m / 2,
            pixel_m=(raster.dx_m, raster.dy_m),
            nodata=nodata,
            scale_offset=(scale, offset) if scale_tags and (scale != 1.0 or offset != 0.0) else None,
            projection=projection,
        )
        return
    # PixelIsArea: the tiepoint is the north-west corner of pixel (0, 0), half a pixel
    # beyond the first node in x and y.
    tiepoint = (0.0, 0.0, 0.0, raster.x0_m - raster.dx_m / 2, north_m + raster.dy_m / 2, 0.0)
    directory, doubles, text = _encode_geo_keys(_projection_geo_keys(projection))
    extratags = [
        (MODEL_PIXEL_SCALE_TAG, "d", 3, (raster.dx_m, raster.dy_m, 0.0), True),
        (MODEL_TIEPOINT_TAG, "d", 6, tiepoint, True),
        (GEO_KEY_DIRECTORY_TAG, "H", len(directory), tuple(directory), True),
    ]
    if doubles:
        extratags.append((GEO_DOUBLE_PARAMS_TAG, "d", len(doubles), tuple(doubles), True))
    if text:
        extratags.append((GEO_ASCII_PARAMS_TAG, "s", 0, text, True))
    if nodata is not None:
        extratags.append((GDAL_NODATA_TAG, "s", 0, _format_number(nodata), True))
    if scale_tags and (scale != 1.0 or offset != 0.0):
        metadata = (
            "<GDALMetadata>"
            f'<Item name="OFFSET" sample="0" role="offset">{_format_number(offset)}</Item>'
            f'<Item name="SCALE" sample="0" role="scale">{_format_number(scale)}</Item>'
            "</GDALMetadata>"
        )
        extratags.append((GDAL_METADATA_TAG, "s", 0, metadata, True))

    with atomic_path(path) as temporary:
        tifffile.imwrite(temporary, data, photometric="minisblack", metadata=None, extratags=extratags)


#: The exports' cloud-optimised GeoTIFF layout (GDAL's COG driver,
#: https://gdal.org/drivers/raster/cog.html): deflate with the predictor that suits the
#: sample type (2 for integers, 3 for floats), 512-pixel tiles, overviews, and GeoKeys in
#: GeoTIFF 1.1 as this module's own writer writes them (less the optional PCSCitationGeoKey;
#: GTCitationGeoKey names the CRS).
COG_OPTIONS = {"COMPRESS": "DEFLATE", "PREDICTOR": "YES", "GEOTIFF_VERSION": "1.1"}
#: GDAL's CRS for "projected, in metres, projection unstated" (a local frame).
LOCAL_METRES_WKT = 'LOCAL_CS["unnamed",UNIT["metre",1]]'


def _write_cog(
    path: Path,
    data: np.ndarray,
    *,
    left_m: float,
    top_m: float,
    pixel_m: tuple[float, float],
    nodata: float | None,
    scale_offset: tuple[float, float] | None,
    projection: Projection | None,
) -> None:
    """Write ``data`` (rows, cols; north row first, stored type) as a COG through GDAL.

    The CRS is the projection's register code where it has one (``IAU_2015:30135``,
    an EPSG code), which GDAL writes as the same GeoKeys `write_geotiff` does; a local
    frame is GDAL's local CRS in metres; any other projection is written by this
    module's GeoKeys first and GDAL copies the CRS it reads from them.
    """
    import rasterio
    from rasterio.crs import CRS
    from rasterio.transform import Affine

    from terrains.rasters import GDAL_SETTINGS

    # A north-up geotransform (rasterio's from_origin, written out: that helper trips
    # a deprecation inside rasterio's own arithmetic).
    transform = Affine(pixel_m[0], 0.0, left_m, 0.0, -pixel_m[1], top_m)
    crs = CRS.from_wkt(LOCAL_METRES_WKT) if projection is None else crs_of_projection(projection)
    with atomic_path(path) as temporary, rasterio.Env(**GDAL_SETTINGS):
        with rasterio.open(
            temporary, "w", driver="COG", width=data.shape[1], height=data.shape[0], count=1,
            dtype=data.dtype, crs=crs, transform=transform, nodata=nodata, **COG_OPTIONS,
        ) as dataset:  # fmt: skip
            if scale_offset is not None:
                dataset.scales, dataset.offsets = (scale_offset[0],), (scale_offset[1],)
            dataset.write(data, 1)


def crs_of_projection(projection: Projection) -> object:
    """GDAL's CRS (a `rasterio.crs.CRS`) of a `Projection`: its register code where it
    has one (``IAU_2015:30135``, an EPSG code); a local frame ("projected, in metres",
    kind ``"unknown"``) as GDAL's local CRS in metres; any other projection as GDAL
    reads it from the GeoKeys `write_geotiff` writes for it.

    Raises:
        TerrainError: a projection `write_geotiff` cannot state.
    """
    import rasterio
    from rasterio.crs import CRS

    from terrains.rasters import GDAL_SETTINGS

    if projection.kind == "unknown":
        return CRS.from_wkt(LOCAL_METRES_WKT)
    if projection.authority_code is not None:
        return CRS.from_user_input(projection.authority_code)
    if projection.epsg is not None:
        return CRS.from_epsg(projection.epsg)
    with tempfile.TemporaryDirectory() as folder, rasterio.Env(**GDAL_SETTINGS):
        plain = Path(folder) / "keys.tif"
        write_geotiff(plain, Raster(np.zeros((2, 2)), 0.0, 0.0, 1.0, 1.0), projection=projection)
        with rasterio.open(plain) as source:
            return source.crs


GeoKeyValue = int | float | str


def _projection_geo_keys(projection: Projection | None) -> dict[int, GeoKeyValue]:
    """The GeoKeys that state ``projection``: ints are SHORT values, floats go to the
    GeoDoubleParamsTag and strings to the GeoAsciiParamsTag.

    A user-defined projection is written as GDAL reads one in GeoTIFF 1.1: ProjectedCSType
    and Projection user-defined (32767), the coordinate transformation and its parameter
    keys, metres; a user-defined geographic CRS, datum, ellipsoid (its two semi-axes) and
    prime meridian (its longitude), degrees; the names as citations, the geographic one
    in GDAL's "GCS Name = ...|Datum = ...|" form so that GDAL names the datum too.
    """
    keys: dict[int, GeoKeyValue] = {
        GT_MODEL_TYPE_GEO_KEY: MODEL_TYPE_PROJECTED,
        GT_RASTER_TYPE_GEO_KEY: RASTER_PIXEL_IS_AREA,
        PROJECTED_CS_TYPE_GEO_KEY: USER_DEFINED,
        PROJ_LINEAR_UNITS_GEO_KEY: LINEAR_METER,
    }
    if projection is None:
        return keys
    if projection.linear_unit != "metre":
        raise TerrainError(f"only projections in metres can be written, got {projection.linear_unit!r}")
    if projection.name:
        keys[GT_CITATION_GEO_KEY] = projection.name
        keys[PCS_CITATION_GEO_KEY] = projection.name
    if projection.epsg is not None:
        keys[PROJECTED_CS_TYPE_GEO_KEY] = int(projection.epsg)
        return keys
    if projection.kind == "unknown":
        return keys
    codes = {name: code for code, name in COORDINATE_TRANSFORMATIONS.items()}
    if projection.method not in codes:
        raise TerrainError(
            f"cannot write projection method {projection.method!r}; expected an EPSG code or one of "
            + ", ".join(sorted(codes))
        )
    transform = codes[projection.method]
    keys[PROJECTION_GEO_KEY] = USER_DEFINED
    keys[PROJ_COORD_TRANS_GEO_KEY] = transform
    parameter_keys = {name: code for code, name in _parameter_names(transform).items()}
    for name, value in projection.parameters:
        if name not in parameter_keys:
            raise TerrainError(
                f"projection parameter {name!r} has no GeoKey; expected one of {', '.join(sorted(parameter_keys))}"
            )
        keys[parameter_keys[name]] = float(value)
    if projection.geographic_epsg is not None:
        keys[GEOGRAPHIC_TYPE_GEO_KEY] = int(projection.geographic_epsg)
        return keys
    if projection.semi_major_axis_m is None:
        raise TerrainError(
            "a user-defined projection needs its body's semi_major_axis_m (or a geographic_epsg)"
        )
    name = projection.geographic_name or "unnamed"
    keys.update(
        {
            GEOGRAPHIC_TYPE_GEO_KEY: USER_DEFINED,
            GEOG_CITATION_GEO_KEY: f"GCS Name = {name}|Datum = {_datum_name(name)}|"
            f"Ellipsoid = {_datum_name(name)}|Primem = Reference Meridian|",
            GEOG_GEODETIC_DATUM_GEO_KEY: USER_DEFINED,
            GEOG_PRIME_MERIDIAN_GEO_KEY: USER_DEFINED,
            GEOG_LINEAR_UNITS_GEO_KEY: LINEAR_METER,
            GEOG_ANGULAR_UNITS_GEO_KEY: ANGULAR_DEGREE,
            GEOG_ELLIPSOID_GEO_KEY: USER_DEFINED,
            GEOG_SEMI_MAJOR_AXIS_GEO_KEY: float(projection.semi_major_axis_m),
            GEOG_SEMI_MINOR_AXIS_GEO_KEY: float(
                projection.semi_major_axis_m
                if projection.semi_minor_axis_m is None
                else projection.semi_minor_axis_m
            ),
            GEOG_PRIME_MERIDIAN_LONG_GEO_KEY: float(projection.prime_meridian_deg),
        }
    )
    return keys


def _datum_name(geographic_name: str) -> str:
    """The datum's name from the geographic CRS's, PROJ's IAU style: "Moon (2015) - Sphere
    / Ocentric" has the datum (and ellipsoid) "Moon (2015) - Sphere"."""
    return geographic_name.split(" / ", 1)[0]


def _parameter_names(transform: int | None) -> dict[int, str]:
    """Parameter GeoKey -> name for coordinate transformation ``transform``.

    Polar stereographic keeps its central meridian in ProjStraightVertPoleLongGeoKey
    (what GDAL writes and libgeotiff reads for it); it is EPSG's "longitude of natural
    origin" of method 9810, and the name says so.
    """
    names = dict(PARAMETER_GEO_KEYS)
    if transform == CT_POLAR_STEREOGRAPHIC:
        del names[PROJ_NAT_ORIGIN_LONG_GEO_KEY]
        names[PROJ_STRAIGHT_VERT_POLE_LONG_GEO_KEY] = "longitude_of_natural_origin_deg"
    return names


def _encode_geo_keys(keys: dict[int, GeoKeyValue]) -> tuple[list[int], list[float], str]:
    """(GeoKeyDirectoryTag SHORTs, GeoDoubleParamsTag values, GeoAsciiParamsTag text).

    Keys are sorted by number, as the standard requires. Each string ends in "|", which
    stands for its terminating NUL, and its count includes it.
    """
    entries: list[int] = []
    doubles: list[float] = []
    text = ""
    for key in sorted(keys):
        value = keys[key]
        if isinstance(value, str):
            if "\x00" in value or not value.isascii():
                raise TerrainError(f"GeoKey {key} text must be plain ASCII, got {value!r}")
            entries += [key, GEO_ASCII_PARAMS_TAG, len(value) + 1, len(text)]
            text += value + "|"
        elif isinstance(value, float):
            entries += [key, GEO_DOUBLE_PARAMS_TAG, 1, len(doubles)]
            doubles.append(value)
        else:
            entries += [key, 0, 1, int(value)]
    return [*GEO_KEY_DIRECTORY_VERSION, len(keys), *entries], doubles, text


def _format_number(value: float) -> str:
    """GDAL-style text for a number: integers without a decimal point, else repr."""
    value = float(value)
    if math.isnan(value):
        return "nan"
    return str(int(value)) if value.is_integer() and abs(value) < 2**53 else repr(value)


def write_raster_pair(
    folder: str | os.PathLike[str],
    elevation: Raster,
    science: Raster,
    *,
    dem_name: str = "dem.tif",
    science_name: str = "science.tif",
    original_conventions: bool = False,
    scale_tags: bool = True,
    projection: Projection | None = MOON_SOUTH_POLAR_STEREOGRAPHIC,
) -> tuple[Path, Path]:
    """Write an elevation and a science raster as two GeoTIFFs in ``folder``.

    With ``original_conventions`` the DEM is int16 half-metres with nodata 32767, as the
    original Shoemaker DEM, plus GDAL's scale tag (metres = stored * 0.5) unless
    ``scale_tags`` is False (the original had none); otherwise float32 metres. The
    science raster is float32 with nodata -9999 either way. Both are cloud-optimised
    GeoTIFFs written by GDAL (`COG_OPTIONS`), and both carry ``projection``:
    by default the Moon's south polar stereographic, whose grid the rasters'
    coordinates are in (for the generated crater, `terrains.lunar`, they are).

    Returns:
        (dem_path, science_path) inside ``folder`` (created if missing).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    dem_path, science_path = folder / dem_name, folder / science_name
    if original_conventions:
        write_geotiff(
            dem_path,
            elevation,
            dtype=ORIGINAL_DEM_DTYPE,
            scale=ORIGINAL_DEM_SCALE_M,
            nodata=ORIGINAL_DEM_NODATA,
            scale_tags=scale_tags,
            projection=projection,
            cog=True,
        )
    else:
        write_geotiff(
            dem_path,
            elevation,
            dtype="float32",
            nodata=ORIGINAL_SCIENCE_NODATA,
            projection=projection,
            cog=True,
        )
    write_geotiff(
        science_path,
        science,
        dtype=ORIGINAL_SCIENCE_DTYPE,
        nodata=ORIGINAL_SCIENCE_NODATA,
        projection=projection,
        cog=True,
    )
    return dem_path, science_path


# ---------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------


def read_geotiff(
    path: str | os.PathLike[str],
    *,
    scale: float | None = None,
    offset: float | None = None,
    nodata: float | None = None,
    band: int = 0,
) -> Raster:
    """Read one band of a north-up GeoTIFF as a south-first raster in physical units.

    Args:
        path: the file.
        scale, offset: physical = stored * scale + offset; override the file's
            GDAL_METADATA (default 1 and 0 when the file has none).
        nodata: stored value that means no data; overrides the file's GDAL_NODATA.
        band: which band (sample of a multi-sample page, or page of a multi-page file).
    Returns:
        The raster, nodata as NaN, node coordinates in the file's map units (metres).
        `read_projection` says which projection they are in.
    Raises:
        TerrainError: a missing, unreadable or corrupt file; no or unsupported
            georeferencing; coordinates in degrees (a geographic raster) or in map units
            other than metres; a non-numeric type; a raster under 2x2 or holding only
            nodata. The message names the file.
    """
    return _read(path, scale=scale, offset=offset, nodata=nodata, band=band).raster


def read_projection(path: str | os.PathLike[str]) -> Projection | None:
    """The map projection a raster states, without reading its pixels: a GeoTIFF's
    GeoKeys (`_geo_keys_of`), or GDAL's CRS for the other formats
    (`terrains.rasters.projection_of_crs`).

    Returns:
        The projection; None when the file states none. A GeoTIFF whose keys say
        "projected" but name no projection gives kind ``"unknown"``. A known definition
        (`KNOWN_PROJECTIONS`) gets its ``authority_code``.
    Raises:
        TerrainError: as `read_geotiff` for the file and its CRS.
    """
    path = _existing_file(path)
    with open_raster(path) as dataset:
        return _file_projection(dataset, path)


def _existing_file(path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    if not path.exists():
        raise TerrainError(f"raster {path} does not exist")
    if not path.is_file():
        raise TerrainError(f"raster {path} is not a file")
    return path


def _geo_keys_of(path: Path) -> dict[int, GeoKeyValue | tuple[GeoKeyValue, ...]]:
    """A GeoTIFF's GeoKeys, from its first image's tags (no pixel is decoded).

    Why this stays hand-written while GDAL reads everything else: the `Projection` a
    terrain records (metrics.json's ``projection``) is the file's own statement, key for
    key, as `write_geotiff` wrote it; GDAL's CRS model fills in what a file leaves out
    (a scale factor, a standard parallel) and accepts, with a warning, key directories
    that are truncated or in units this simulator must refuse.
    """
    try:
        with _quiet_tifffile_nodata_warning(), tifffile.TiffFile(path) as tif:
            tags = {tag.code: tag.value for tag in tif.pages.first.tags}
    except Exception as error:  # noqa: BLE001 - tifffile reports corrupt files in many ways
        message = f"{path} is not a readable TIFF file ({type(error).__name__}: {error})"
        raise TerrainError(" ".join(message.split())) from None
    return _geo_keys(tags, path)


def _file_projection(dataset: object, path: Path) -> Projection | None:
    """The projection of an open dataset (`terrains.rasters.open_raster`)."""
    if dataset.driver in ("GTiff", "COG"):  # type: ignore[attr-defined]
        return _projection(_geo_keys_of(path), path)
    return projection_of_crs(dataset.crs, path)  # type: ignore[attr-defined]


@dataclasses.dataclass(frozen=True)
class _Band:
    """One band as `_read` gives it: the raster, its projection and the CRS's body."""

    raster: Raster
    projection: Projection | None
    body: str | None
    info: RasterInfo


def _check_read_options(scale: object, offset: object, nodata: object, band: object) -> None:
    if isinstance(band, bool) or not isinstance(band, (int, np.integer)) or band < 0:
        raise TerrainError(f"band must be a non-negative integer, got {band!r}")
    for name, value in (("scale", scale), ("offset", offset), ("nodata", nodata)):
        if value is not None and not isinstance(value, (int, float, np.integer, np.floating)):
            raise TerrainError(f"{name} must be a number or None, got {value!r}")
    if scale is not None and not (math.isfinite(scale) and scale != 0):
        raise TerrainError(f"scale must be a finite, non-zero number, got {scale!r}")
    if offset is not None and not math.isfinite(offset):
        raise TerrainError(f"offset must be finite, got {offset!r}")


def _read(
    path: str | os.PathLike[str],
    *,
    scale: float | None,
    offset: float | None,
    nodata: float | None,
    band: int,
    bounds_m: tuple[float, float, float, float] | None = None,
    onto: _Band | None = None,
) -> _Band:
    """`read_geotiff`'s raster, `read_projection`'s projection and the CRS's body from
    one opening; with ``bounds_m`` (x_min, x_max, y_min, y_max), only the pixels around
    them (`terrains.rasters.pixel_window`). With ``onto`` (the DEM, for a science map),
    a raster in another CRS is first reprojected into the DEM's (`_warped_onto`)."""
    _check_read_options(scale, offset, nodata, band)
    path = _existing_file(path)
    with contextlib.ExitStack() as stack:
        opened = stack.enter_context(open_raster(path))
        pages = opened.subdatasets if opened.driver == "GTiff" else []
        if band >= opened.count and opened.count == 1 and band < len(pages):
            # A multi-page TIFF: GDAL makes each page a subdataset (GTIFF_DIR:n:file,
            # https://gdal.org/drivers/raster/gtiff.html#subdatasets); page n is band n.
            opened = stack.enter_context(open_raster(pages[band]))
            band = 0
        dataset = opened
        warped = _warped_onto(opened, path, onto, nodata)
        if warped is not None:
            dataset = stack.enter_context(warped)
            projection = onto.projection  # type: ignore[union-attr]
            nodata = None  # the warp leaves NaN where there is no data
        else:
            # First, so that a raster in degrees is refused for that, whatever else is wrong.
            projection = _file_projection(dataset, path)
        if bounds_m is None:  # a header may declare any size: refuse before anything else
            check_size(path, dataset.height, dataset.width, str(dataset.dtypes[0]))
        info = raster_info(dataset, path)
        if info.dtype not in np.sctypeDict or np.dtype(info.dtype).kind not in "iuf":  # bool, complex_int16
            raise TerrainError(
                f"{path} holds {info.dtype} samples; only integer and float rasters are supported"
            )
        if info.rows < 2 or info.cols < 2:
            raise TerrainError(f"{path} is a {info.rows}x{info.cols} raster; need at least 2x2")
        window = pixel_window(info, bounds_m)
        row_off, col_off, rows, cols = window
        if rows < 2 or cols < 2:
            x_min, x_max, y_min, y_max = bounds_m  # type: ignore[misc]
            raise TerrainError(
                f"{path}: the swath x {x_min:.1f}..{x_max:.1f} m, y {y_min:.1f}..{y_max:.1f} m lies outside "
                f"the map ({_extent_text(info)})"
            )
        stored = read_window(dataset, info, path, band=int(band), window=window)
        masked = None if warped is not None else read_gaps(dataset, path, band=int(band), window=window)
        file_scale = float(opened.scales[int(band)]) if info.bands > band else 1.0
        file_offset = float(opened.offsets[int(band)]) if info.bands > band else 0.0
        file_nodata = None if warped is not None else dataset.nodatavals[int(band)]
        crs_wkt = info.crs_wkt
    body = body_of_crs(crs_wkt)
    scale, offset, nodata = _conversion(path, (file_scale, file_offset, file_nodata), scale, offset, nodata)
    values, gaps = _physical(stored, masked, scale, offset, nodata)
    if gaps.all():
        where = "" if bounds_m is None else " in the swath's window"
        raise TerrainError(
            f"{path} holds only nodata{where}"
            + (f" ({_format_number(nodata)})" if nodata is not None else "")
        )
    x0, y0, dy = _node_origin(info, window)
    if info.dy_m > 0:  # north-up: south-first row 0 is the window's last file row
        values = values[::-1]
    try:
        raster = Raster(values, x0, y0, info.dx_m, dy)
    except TerrainError as error:
        raise TerrainError(f"{path}: {error}") from None
    return _Band(raster, projection, body, info)


def _conversion(
    path: Path,
    stated: tuple[float, float, float | None],
    scale: float | None,
    offset: float | None,
    nodata: float | None,
) -> tuple[float, float, float | None]:
    """(scale, offset, nodata) to apply: the file's ``stated`` ones unless overridden."""
    file_scale, file_offset, file_nodata = stated
    if not (math.isfinite(file_scale) and file_scale != 0 and math.isfinite(file_offset)):
        raise TerrainError(f"{path}: scale {file_scale!r} / offset {file_offset!r} are not usable")
    scale = file_scale if scale is None else float(scale)
    offset = file_offset if offset is None else float(offset)
    if nodata is None and file_nodata is not None:
        nodata = float(file_nodata)
    return scale, offset, nodata


def _physical(
    stored: np.ndarray, masked: np.ndarray | None, scale: float, offset: float, nodata: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """(values, gaps): stored samples in physical units, NaN where there is no data (a
    non-finite float, the nodata value, GDAL's mask), and where that is."""
    gaps = ~np.isfinite(stored) if stored.dtype.kind == "f" else np.zeros(stored.shape, dtype=bool)
    if nodata is not None:
        gaps |= _matches_nodata(stored, float(nodata))
    if masked is not None:
        gaps |= masked
    values = stored.astype(np.float64) * scale + offset
    values[gaps] = np.nan
    return values, gaps


#: Without a swath centre, the DEM is read whole when its samples as float64 take at most
#: this; a larger one has the paper's centre found block by block (`_paper_centre_by_blocks`)
#: and then only the swath's window read, as with a centre given.
WHOLE_READ_MAX_BYTES = 512 << 20
#: How much of the DEM (as float64) the centre's pass holds at a time.
CENTRE_BLOCK_BYTES = 64 << 20


def _node_origin(info: RasterInfo, window: tuple[int, int, int, int]) -> tuple[float, float, float]:
    """(x0_m, y0_m, dy_m) of a window's south-first nodes: the node of a pixel is its
    centre, half a pixel in from the corner GDAL states."""
    row_off, col_off, rows, _ = window
    x0 = info.left_m + (col_off + 0.5) * info.dx_m
    if info.dy_m > 0:  # north-up: south-first row 0 is the window's last file row
        return x0, info.top_m - (row_off + rows - 0.5) * info.dy_m, info.dy_m
    return x0, info.top_m + (row_off + 0.5) * -info.dy_m, -info.dy_m


def _node_grid(info: RasterInfo) -> tuple[float, float, int, float, float, int]:
    """(x0_m, dx_m, cols, y0_m, dy_m, rows) of a whole file's nodes, south-first, as `_read`
    places them (`_node_origin`, so the same floats)."""
    x0, y0, dy = _node_origin(info, (0, 0, info.rows, info.cols))
    return x0, info.dx_m, info.cols, y0, dy, info.rows


def _paper_centre_by_blocks(
    dem_path: Path,
    info: RasterInfo,
    science_path: Path | None,
    *,
    scale: float | None,
    offset: float | None,
    nodata: float | None,
    labels: tuple[str, str],
) -> tuple[float, float]:
    """`terrains.base.swath_centre_m` of the whole DEM without holding it: the valid nodes
    of each row and column are counted a block of rows at a time (`CENTRE_BLOCK_BYTES`),
    and the counts give the same centre, bit for bit, as the whole raster
    (`terrains.base.centre_of_valid_nodes`). The science map (same CRS) gives only its
    node grid, from its header. ``info`` is the DEM's header (`_header`)."""
    grid = _node_grid(info)
    science_grid = grid if science_path is None else _node_grid(_header(science_path)[0])

    def extent(g: tuple[float, float, int, float, float, int]) -> tuple[float, float, float, float]:
        return g[0], g[0] + g[1] * (g[2] - 1), g[3], g[3] + g[4] * (g[5] - 1)

    x_min, x_max, y_min, y_max = overlap_of_extents_m(extent(grid), extent(science_grid), labels=labels)
    x = grid[0] + grid[1] * np.arange(grid[2])
    y = grid[3] + grid[4] * np.arange(grid[5])  # south-first
    columns = (x >= x_min) & (x <= x_max)
    in_overlap = (y >= y_min) & (y <= y_max)
    column_counts = np.zeros(int(columns.sum()), dtype=np.int64)
    row_counts = np.zeros(info.rows, dtype=np.int64)
    with open_raster(dem_path) as dataset:
        # Whole blocks of the file's own (tiles or strips), so that each is decoded once,
        # unless one of them is far over the budget (a file of one strip).
        file_block_rows = max(1, int(dataset.block_shapes[0][0]))
        rows_in_budget = max(2, CENTRE_BLOCK_BYTES // (8 * info.cols))
        if file_block_rows <= 2 * rows_in_budget:
            block_rows = file_block_rows * max(1, rows_in_budget // file_block_rows)
        else:
            block_rows = rows_in_budget
        stated = (float(dataset.scales[0]), float(dataset.offsets[0]), dataset.nodatavals[0])
        conversion = _conversion(dem_path, stated, scale, offset, nodata)
        for row_off in range(0, info.rows, block_rows):
            rows = min(block_rows, info.rows - row_off)
            window = (row_off, 0, rows, info.cols)
            stored = read_window(dataset, info, dem_path, band=0, window=window)
            masked = read_gaps(dataset, dem_path, band=0, window=window)
            valid = np.isfinite(_physical(stored, masked, *conversion)[0][:, columns])
            file_rows = np.arange(row_off, row_off + rows)
            south_first = info.rows - 1 - file_rows if info.dy_m > 0 else file_rows
            column_counts += valid[in_overlap[south_first]].sum(axis=0)
            row_counts[south_first] = valid.sum(axis=1)
    return centre_of_valid_nodes(
        x[columns], y[in_overlap], column_counts, row_counts[in_overlap], science_grid, labels=labels
    )


def _needs_the_block_pass(info: RasterInfo, dem_path: Path, science_path: Path | None) -> bool:
    """Whether a DEM (header ``info``) read without a swath centre takes
    `_paper_centre_by_blocks`: it is over `WHOLE_READ_MAX_BYTES` as float64 and its science
    map (if any) is in its own projection (a map to be warped is read whole, as before,
    within `terrains.rasters.MAX_RASTER_BYTES`)."""
    if info.rows * info.cols * 8 <= WHOLE_READ_MAX_BYTES or info.bands < 1:
        return False
    if science_path is None:
        return True
    dem_projection, science_projection = read_projection(dem_path), read_projection(science_path)
    return (
        dem_projection is not None
        and science_projection is not None
        and science_projection.kind == "projected"
        and dem_projection.same_definition(science_projection)
    )


#: How a science map in another CRS is brought onto the DEM's: GDAL's bilinear warp,
#: nodata pixels left out of each weighted mean (gdalwarp -r bilinear), at the resolution
#: GDAL suggests for the map in the DEM's CRS (about its own), so the default grid
#: spacing is still the map's pixel size.
SCIENCE_RESAMPLING = "bilinear"


def _warped_onto(dataset: object, path: Path, onto: _Band | None, nodata: float | None) -> object | None:
    """A WarpedVRT of ``dataset`` in the CRS of ``onto`` (the DEM) when the two CRSs differ
    (or this one is in degrees); None when no warp is needed or possible (either states no
    CRS: the rasters then share the one that is stated, `_shared_projection`).

    Raises:
        TerrainError: the two CRSs are on different bodies.
    """
    crs = dataset.crs  # type: ignore[attr-defined]
    if onto is None or onto.info.crs_wkt is None or crs is None:
        return None
    if not crs.is_geographic:
        mine = _file_projection(dataset, path)
        if mine is None or mine.kind != "projected" or onto.projection is None:
            return None
        if onto.projection.same_definition(mine):
            return None
    body, dem_body = body_of_crs(crs.to_wkt()), onto.body
    if body is not None and dem_body is not None and body != dem_body:
        raise TerrainError(
            f"{path} maps {body.capitalize()} and the DEM maps {dem_body.capitalize()}: a science map cannot "
            "be reprojected onto a DEM of another body"
        )
    from rasterio.crs import CRS
    from rasterio.enums import Resampling
    from rasterio.vrt import WarpedVRT

    source_nodata = nodata if nodata is not None else dataset.nodatavals[0]  # type: ignore[attr-defined]
    try:
        return WarpedVRT(
            dataset,
            crs=CRS.from_wkt(onto.info.crs_wkt),
            resampling=getattr(Resampling, SCIENCE_RESAMPLING),
            dtype="float64",
            src_nodata=source_nodata,
            nodata=float("nan"),
        )
    except Exception as error:  # noqa: BLE001 - GDAL's refusal, on one line
        raise TerrainError(
            f"{path} cannot be reprojected onto the DEM's CRS ({type(error).__name__}: {' '.join(str(error).split())})"
        ) from None


def _extent_text(info: RasterInfo) -> str:
    bottom = info.top_m - info.rows * info.dy_m
    y_lo, y_hi = sorted((bottom, info.top_m))
    return f"x {info.left_m:.1f}..{info.left_m + info.cols * info.dx_m:.1f} m, y {y_lo:.1f}..{y_hi:.1f} m"


class _DropNodataWarnings(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return "parsing GDAL_NODATA tag" not in record.getMessage()


@contextlib.contextmanager
def _quiet_tifffile_nodata_warning():  # type: ignore[no-untyped-def]
    """Silence tifffile's own GDAL_NODATA parsing while a file's tags are read.

    tifffile warns that 32767 "is not castable to int16" (it checks the value's smallest
    unsigned type), which is the original DEM's nodata. GDAL reads the tag; the warning
    is noise; the filter is removed again afterwards.
    """
    log = logging.getLogger("tifffile")
    quiet = _DropNodataWarnings()
    log.addFilter(quiet)
    try:
        yield
    finally:
        log.removeFilter(quiet)


def _matches_nodata(stored: np.ndarray, nodata: float) -> np.ndarray:
    """(rows, cols) bool: samples equal to ``nodata``, compared in the stored type."""
    if math.isnan(nodata):
        return np.isnan(stored) if stored.dtype.kind == "f" else np.zeros(stored.shape, dtype=bool)
    if stored.dtype.kind == "f":
        # GDAL writes nodata as decimal text; compare after rounding it to the stored type.
        return stored == stored.dtype.type(nodata)
    limits = np.iinfo(stored.dtype)
    if not (nodata.is_integer() and limits.min <= nodata <= limits.max):
        return np.zeros(stored.shape, dtype=bool)  # no stored value can equal it
    return stored == int(nodata)


def _geo_keys(tags: dict[int, object], path: Path) -> dict[int, GeoKeyValue | tuple[GeoKeyValue, ...]]:
    """Every GeoKey of the file by number, its value resolved from where it is stored:
    an int (SHORT in the directory), a float (or a tuple of them) from the
    GeoDoubleParamsTag, a str from the GeoAsciiParamsTag (its "|" terminator dropped).
    Empty when the file has no GeoKeyDirectoryTag.

    Raises:
        TerrainError: the directory is truncated or points outside its parameter tags.
    """
    directory = tags.get(GEO_KEY_DIRECTORY_TAG)
    if directory is None:
        return {}
    numbers = [int(n) for n in np.asarray(directory).ravel()]
    count = numbers[3] if len(numbers) >= 4 else 0
    if len(numbers) < 4 or len(numbers) < 4 + 4 * count:
        raise TerrainError(
            f"{path}: the GeoKeyDirectoryTag is truncated ({len(numbers)} values, "
            f"{count} keys declared); the file's georeferencing is corrupt"
        )
    doubles_tag = tags.get(GEO_DOUBLE_PARAMS_TAG)
    doubles = [] if doubles_tag is None else [float(v) for v in np.asarray(doubles_tag, np.float64).ravel()]
    text = tags.get(GEO_ASCII_PARAMS_TAG) or ""
    if isinstance(text, bytes):
        text = text.decode("ascii", "replace")
    keys: dict[int, GeoKeyValue | tuple[GeoKeyValue, ...]] = {}
    for index in range(count):
        key, location, length, value = numbers[4 + 4 * index : 8 + 4 * index]
        if location == 0:
            keys[key] = value
        elif location == GEO_DOUBLE_PARAMS_TAG:
            if length < 1 or value + length > len(doubles):
                raise TerrainError(f"{path}: GeoKey {key} points past the GeoDoubleParamsTag")
            keys[key] = doubles[value] if length == 1 else tuple(doubles[value : value + length])
        elif location == GEO_ASCII_PARAMS_TAG:
            if value + length > len(text) + 1:  # tifffile may drop the final NUL's "|"
                raise TerrainError(f"{path}: GeoKey {key} points past the GeoAsciiParamsTag")
            keys[key] = text[value : value + length].rstrip("|\x00")
        elif location == GEO_KEY_DIRECTORY_TAG:
            keys[key] = tuple(numbers[value : value + length])
        # Other locations are private tags; no key this module reads lives there.
    return keys


def _geographic_error(path: Path, why: str) -> TerrainError:
    return TerrainError(
        f"{path} is in geographic coordinates ({why}): latitude and longitude in degrees, not a "
        f"map projection in metres, so it cannot be driven on as it is; reproject it first, e.g. "
        f"{REPROJECT_EXAMPLE}"
    )


def _projection(keys: dict[int, object], path: Path) -> Projection | None:
    """The `Projection` the GeoKeys state; None without keys.

    Raises:
        TerrainError: a geographic or geocentric raster, map units in degrees, or a
            projection in linear units other than metres.
    """
    if not keys:
        return None
    model = keys.get(GT_MODEL_TYPE_GEO_KEY)
    pcs = keys.get(PROJECTED_CS_TYPE_GEO_KEY)
    transform = keys.get(PROJ_COORD_TRANS_GEO_KEY)
    if model is None and pcs is None and transform is None and GEOGRAPHIC_TYPE_GEO_KEY in keys:
        raise _geographic_error(path, "a GeographicTypeGeoKey and no projection")
    if model == MODEL_TYPE_GEOGRAPHIC:
        raise _geographic_error(path, f"GTModelTypeGeoKey = {MODEL_TYPE_GEOGRAPHIC}")
    if model == MODEL_TYPE_GEOCENTRIC:
        raise TerrainError(
            f"{path} is in geocentric coordinates (GTModelTypeGeoKey = 3, x y z from the body's "
            f"centre), not a map projection in metres; reproject it first, e.g. {REPROJECT_EXAMPLE}"
        )
    if model not in (None, MODEL_TYPE_PROJECTED, USER_DEFINED):
        raise TerrainError(
            f"{path}: GTModelTypeGeoKey = {model} is no model type GeoTIFF defines "
            "(1 projected, 2 geographic, 3 geocentric)"
        )
    unit = keys.get(PROJ_LINEAR_UNITS_GEO_KEY)
    if unit in ANGULAR_UNIT_CODES:
        raise _geographic_error(path, f"ProjLinearUnitsGeoKey = {unit}, an angle unit")
    unit_size = keys.get(PROJ_LINEAR_UNIT_SIZE_GEO_KEY)
    if unit == USER_DEFINED and unit_size == 1.0:
        unit = LINEAR_METER
    if unit is not None and unit != LINEAR_METER:
        name = LINEAR_UNIT_NAMES.get(
            unit, f"EPSG unit {unit}" if unit != USER_DEFINED else f"{unit_size!r} m"
        )
        raise TerrainError(
            f"{path} has map coordinates in {name} (ProjLinearUnitsGeoKey = {unit}); only metres are "
            "supported: reproject it to the same projection in metres first, e.g. "
            "gdalwarp -t_srs '<its PROJ string> +units=m' IN.tif OUT.tif"
        )

    epsg = int(pcs) if isinstance(pcs, int) and pcs not in (0, USER_DEFINED) else None
    transform = int(transform) if isinstance(transform, int) else None
    name = _text(keys.get(PCS_CITATION_GEO_KEY)) or _text(keys.get(GT_CITATION_GEO_KEY))
    if name == "unnamed" and _names_no_projection(keys):
        name = None  # GDAL's citation for a local frame it was given no name for
    geographic = keys.get(GEOGRAPHIC_TYPE_GEO_KEY)
    # Angles are degrees unless GeogAngularUnits says radians.
    to_degrees = math.degrees(1.0) if keys.get(GEOG_ANGULAR_UNITS_GEO_KEY) == ANGULAR_RADIAN else 1.0
    parameters = {}
    for key, parameter in _parameter_names(transform).items():
        value = keys.get(key)
        if isinstance(value, float):
            parameters[parameter] = value * to_degrees if parameter.endswith("_deg") else value
    if transform == CT_POLAR_STEREOGRAPHIC and "longitude_of_natural_origin_deg" not in parameters:
        value = keys.get(PROJ_NAT_ORIGIN_LONG_GEO_KEY)  # some writers use this key instead
        if isinstance(value, float):
            parameters["longitude_of_natural_origin_deg"] = value * to_degrees
    semi_major = keys.get(GEOG_SEMI_MAJOR_AXIS_GEO_KEY)
    semi_minor = keys.get(GEOG_SEMI_MINOR_AXIS_GEO_KEY)
    inverse_flattening = keys.get(GEOG_INV_FLATTENING_GEO_KEY)
    if isinstance(semi_major, float) and not isinstance(semi_minor, float):
        flattening = (
            1.0 / inverse_flattening if isinstance(inverse_flattening, float) and inverse_flattening else 0.0
        )
        semi_minor = semi_major * (1.0 - flattening)
    prime_meridian = keys.get(GEOG_PRIME_MERIDIAN_LONG_GEO_KEY)
    projection = Projection(
        name=name,
        kind="projected" if epsg is not None or transform is not None else "unknown",
        method=None
        if transform is None
        else COORDINATE_TRANSFORMATIONS.get(transform, f"geotiff_coordinate_transformation_{transform}"),
        epsg=epsg,
        geographic_name=_geographic_name(_text(keys.get(GEOG_CITATION_GEO_KEY))),
        geographic_epsg=int(geographic)
        if isinstance(geographic, int) and geographic != USER_DEFINED
        else None,
        semi_major_axis_m=semi_major if isinstance(semi_major, float) else None,
        semi_minor_axis_m=semi_minor if isinstance(semi_minor, float) else None,
        prime_meridian_deg=prime_meridian * to_degrees if isinstance(prime_meridian, float) else 0.0,
        parameters=tuple(parameters.items()),
    )
    for known in KNOWN_PROJECTIONS:
        if projection.same_definition(known):
            return dataclasses.replace(projection, authority_code=known.authority_code)
    return projection


def _names_no_projection(keys: dict[int, object]) -> bool:
    """True when the GeoKeys name no projected CRS and no coordinate transformation."""
    return (
        keys.get(PROJECTED_CS_TYPE_GEO_KEY) in (None, USER_DEFINED) and PROJ_COORD_TRANS_GEO_KEY not in keys
    )


def _text(value: object) -> str | None:
    """A GeoKey's text, stripped; None when absent, empty or not text."""
    if not isinstance(value, str):
        return None
    return value.strip() or None


def _geographic_name(citation: str | None) -> str | None:
    """The geographic CRS's name from a GeogCitationGeoKey, plain or in GDAL's
    "GCS Name = NAME|Datum = ...|" form."""
    if citation is None or "GCS Name = " not in citation:
        return citation
    return citation.split("GCS Name = ", 1)[1].split("|", 1)[0].strip() or None


# ---------------------------------------------------------------------------------------
# Terrains
# ---------------------------------------------------------------------------------------


def terrain_from_geotiff(
    dem_path: str | os.PathLike[str],
    science_path: str | os.PathLike[str] | None = None,
    *,
    dem_scale: float | None = None,
    dem_offset: float | None = None,
    dem_nodata: float | None = None,
    science_scale: float | None = None,
    science_offset: float | None = None,
    science_nodata: float | None = None,
    swath_m: float | None = None,
    spacing_m: float | None = None,
    dem_center_xy_m: str | tuple[float, float] | None = None,
    dem_center_lat_lon: str | tuple[float, float] | None = None,
    metres_per_unit: float = 1000.0,
    science_blind_stride: int = 2,
    default_samples: int | None = None,
    body: str | None = None,
    gravity_m_s2: float | None = None,
    name: str | None = None,
    field_name: str | None = None,
    field_units: str | None = None,
) -> Terrain:
    """A terrain from a DEM GeoTIFF and, optionally, a science GeoTIFF.

    The two rasters may differ in resolution and extent. Without a science raster the
    elevation is the field. The planning grid is square, ``swath_m`` wide at
    ``spacing_m``, centred (the paper's rule) on the science node nearest the mean
    position of the DEM's valid data inside the rasters' overlap.

    Args:
        dem_path, science_path: the files.
        dem_scale, dem_offset, dem_nodata, science_scale, science_offset, science_nodata:
            override the files' tags (see `read_geotiff`); nodata is in stored units.
            The original Shoemaker DEM needs ``dem_scale=0.5, dem_nodata=32767``.
        swath_m: grid side, metres; a multiple of 2 * spacing_m. Default: the largest
            such that fits in the overlap around the centre, at most 6000 m.
        spacing_m: grid spacing, metres. Default: the science pixel size; without a
            science raster, the larger of 250 m and 10 DEM pixels.
        dem_center_xy_m: the swath's centre as map x, y in the DEM's projection, metres
            (a pair or the text "X,Y"), instead of the paper's rule. Only the window
            around the swath is read from the files, so a swath of a map too large for
            memory works.
        dem_center_lat_lon: the same as latitude and longitude, degrees ("LAT,LON", east
            positive; planetocentric on a sphere, the CRS's geodetic latitude on an
            ellipsoid), converted by PROJ (GDAL's `rasterio.warp.transform`) into the
            DEM's CRS, which the file must state.
        metres_per_unit, science_blind_stride, default_samples: as in
            `terrains.base.Terrain`; default_samples defaults to half the grid.
        body: the body the DEM maps, which sets gravity (`terrains.base.GRAVITY_M_S2`:
            moon, mars or earth). Default: the body the DEM's CRS is on
            (`terrains.rasters.body_of_crs`: an IAU code, an EPSG datum, the datum's name
            or the ellipsoid's radius), else the Moon, the body this simulator is built for.
        gravity_m_s2: gravity, m/s^2, overriding the body's.
        name, field_name, field_units: labels; defaults name the files.
    Returns:
        The terrain; its ``projection`` is the files' (`read_projection`), None when
        neither has GeoKeys.
    Raises:
        TerrainError: unreadable files, rasters in degrees or in different projections,
            rasters that do not overlap, a grid under 3x3, no cell with data, or bad
            options.
    """
    metres_per_unit = positive_number("metres_per_unit", metres_per_unit)
    if body is not None and body not in GRAVITY_M_S2:
        raise TerrainError(f"unknown body {body!r}; expected one of {', '.join(GRAVITY_M_S2)}")
    if gravity_m_s2 is not None:
        gravity_m_s2 = positive_number("gravity_m_s2", gravity_m_s2)
    if isinstance(science_blind_stride, bool) or not isinstance(science_blind_stride, (int, np.integer)):
        raise TerrainError(f"science_blind_stride must be a positive integer, got {science_blind_stride!r}")
    if science_blind_stride < 1:
        raise TerrainError(f"science_blind_stride must be a positive integer, got {science_blind_stride!r}")
    if default_samples is not None and (
        isinstance(default_samples, bool)
        or not isinstance(default_samples, (int, np.integer))
        or default_samples < 1
    ):
        raise TerrainError(f"default_samples must be a positive integer or None, got {default_samples!r}")
    if dem_center_xy_m is not None and dem_center_lat_lon is not None:
        raise TerrainError("give the swath's centre once: dem_center_xy_m or dem_center_lat_lon, not both")
    centre_xy = _pair("dem_center_xy_m", dem_center_xy_m, "X,Y in metres")
    centre_lat_lon = _pair("dem_center_lat_lon", dem_center_lat_lon, "LAT,LON in degrees")
    if centre_lat_lon is not None and not (
        -90 <= centre_lat_lon[0] <= 90 and -360 <= centre_lat_lon[1] <= 360
    ):
        raise TerrainError(
            f"dem_center_lat_lon must be a latitude in [-90, 90] and a longitude in [-360, 360] degrees, "
            f"got {centre_lat_lon[0]:g},{centre_lat_lon[1]:g}"
        )
    if swath_m is not None:
        swath_m = positive_number("swath_m", swath_m)
    if spacing_m is not None:
        spacing_m = positive_number("spacing_m", spacing_m)

    dem_path = Path(dem_path)
    science_path = None if science_path is None else Path(science_path)
    bounds_m = None
    dem_header = None
    if centre_xy is None and centre_lat_lon is None:
        dem_header = _header(dem_path)
        if _needs_the_block_pass(dem_header[0], dem_path, science_path):
            centre_xy = _paper_centre_by_blocks(
                dem_path, dem_header[0], science_path, scale=dem_scale, offset=dem_offset, nodata=dem_nodata,
                labels=(f"DEM {dem_path}", "DEM" if science_path is None else f"science {science_path}"),
            )  # fmt: skip
    if centre_xy is not None or centre_lat_lon is not None:
        dem_info, dem_crs = dem_header or _header(dem_path)
        if centre_lat_lon is not None:
            centre_xy = _centre_of_lat_lon(dem_path, dem_crs, *centre_lat_lon)
        if spacing_m is None:
            if science_path is None:
                spacing_m = max(
                    DEFAULT_MIN_SPACING_M, DEFAULT_SPACING_DEM_PIXELS * max(dem_info.dx_m, abs(dem_info.dy_m))
                )
            else:
                science_info, _ = _header(science_path)
                spacing_m = max(science_info.dx_m, abs(science_info.dy_m))
        # The window: the swath, the ground kept beyond its outer cells (one spacing, as
        # `terrain_from_rasters` crops) and one spacing more for the default swath's fit.
        half_m = (DEFAULT_MAX_SWATH_M if swath_m is None else swath_m) / 2 + 2 * spacing_m
        cx, cy = centre_xy  # type: ignore[misc]
        bounds_m = (cx - half_m, cx + half_m, cy - half_m, cy + half_m)
        _check_inside(dem_path, dem_info, centre_xy)  # type: ignore[arg-type]

    dem = _read(dem_path, scale=dem_scale, offset=dem_offset, nodata=dem_nodata, band=0, bounds_m=bounds_m)
    elevation, projection = dem.raster, dem.projection
    if science_path is None:
        science = elevation
        labels = (f"DEM {dem_path}", f"DEM {dem_path}")
    else:
        science_band = _read(
            science_path,
            scale=science_scale,
            offset=science_offset,
            nodata=science_nodata,
            band=0,
            bounds_m=bounds_m,
            onto=dem,
        )
        science = science_band.raster
        labels = (f"DEM {dem_path}", f"science {science_path}")
        projection = _shared_projection(projection, science_band.projection, labels)
    body = body or dem.body or DEFAULT_BODY
    if body not in GRAVITY_M_S2:
        body = DEFAULT_BODY
    gravity_m_s2 = GRAVITY_M_S2[body] if gravity_m_s2 is None else gravity_m_s2

    if spacing_m is None:
        if science_path is None:
            spacing_m = max(
                DEFAULT_MIN_SPACING_M, DEFAULT_SPACING_DEM_PIXELS * max(elevation.dx_m, elevation.dy_m)
            )
        else:
            spacing_m = max(science.dx_m, science.dy_m)
    spacing_m = positive_number("spacing_m", spacing_m)

    x_min, x_max, y_min, y_max = overlap_extent_m(elevation, science, labels=labels)
    if centre_xy is None:
        centre_x, centre_y = swath_centre_m(elevation, science, labels=labels)
    else:
        centre_x, centre_y = centre_xy
    if swath_m is None:
        room_m = min(centre_x - x_min, x_max - centre_x, centre_y - y_min, y_max - centre_y)
        # Keep one spacing of driving surface beyond the outermost cells, as the analytic
        # terrains do: a rover sent to an edge cell must not drive off the data. A hair of
        # tolerance: an overlap edge that is a lattice node still counts.
        half_cells = int(math.floor(max(room_m - spacing_m, 0.0) / spacing_m + 1e-9))
        half_cells = min(half_cells, int(math.floor(DEFAULT_MAX_SWATH_M / (2 * spacing_m) + 1e-9)))
        if half_cells < 1:
            raise TerrainError(
                f"the overlap of the {labels[0]} and {labels[1]} rasters "
                f"(x {x_min:.1f}..{x_max:.1f} m, y {y_min:.1f}..{y_max:.1f} m) around the centre "
                f"({centre_x:.1f}, {centre_y:.1f}) m fits no 3x3 grid at {spacing_m:g} m spacing; "
                "pass a smaller spacing_m"
            )
    else:
        ratio = swath_m / (2 * spacing_m)
        half_cells = int(round(ratio))
        if abs(ratio - half_cells) > 1e-6 * max(1.0, ratio) or half_cells < 1:
            raise TerrainError(
                f"swath_m must be a positive multiple of 2 * spacing_m = {2 * spacing_m:g} m "
                f"(so the grid has a centre cell), got {swath_m!r}"
            )
    grid_size = 2 * half_cells + 1

    if science_path is None:
        default_name = f"geotiff:{dem_path.name}"
        default_field, default_units = "elevation", "m"
    else:
        default_name = f"geotiff:{dem_path.name}+{science_path.name}"
        default_field, default_units = science_path.stem, ""
    return terrain_from_rasters(
        name or default_name,
        elevation,
        science,
        centre_xy_m=(centre_x, centre_y),
        grid_size=grid_size,
        grid_spacing_m=spacing_m,
        metres_per_unit=metres_per_unit,
        science_blind_stride=int(science_blind_stride),
        default_samples=None if default_samples is None else int(default_samples),
        gravity_m_s2=gravity_m_s2,
        field_name=field_name if field_name is not None else default_field,
        field_units=field_units if field_units is not None else default_units,
        projection=projection,
    )


def _pair(name: str, value: str | tuple[float, float] | None, what: str) -> tuple[float, float] | None:
    """Two finite numbers from a pair or the text "A,B"; None for None."""
    if value is None:
        return None
    parts = (
        value.split(",")
        if isinstance(value, str)
        else list(value)
        if isinstance(value, (tuple, list))
        else None
    )
    try:
        numbers = tuple(float(part) for part in parts)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        numbers = ()
    if len(numbers) != 2 or not all(math.isfinite(n) for n in numbers):
        raise TerrainError(f'{name} must be {what} as two numbers, e.g. "-89.45,222.7", got {value!r}')
    return numbers  # type: ignore[return-value]


def _header(path: Path) -> tuple[RasterInfo, object]:
    """A raster's header (`terrains.rasters.raster_info`) and GDAL's CRS, no pixel read."""
    path = _existing_file(path)
    with open_raster(path) as dataset:
        _file_projection(dataset, path)  # a raster in degrees is refused for that first
        return raster_info(dataset, path), dataset.crs


def _centre_of_lat_lon(
    path: Path, crs: object, latitude_deg: float, longitude_deg: float
) -> tuple[float, float]:
    """The DEM's map x, y of a latitude and longitude (`terrains.rasters.map_xy_m_of_lon_lat`)."""
    if crs is None:
        raise TerrainError(
            f"{path} states no CRS, so a latitude and longitude cannot be placed on it; give "
            "--dem-center-xy-m in the DEM's own metres instead"
        )
    try:
        x, y = map_xy_m_of_lon_lat(crs, longitude_deg, latitude_deg)
    except TerrainError as error:
        raise TerrainError(f"{path}: {error}") from None
    except Exception as error:  # noqa: BLE001 - PROJ's refusal, on one line
        raise TerrainError(
            f"{path}: latitude {latitude_deg:g}, longitude {longitude_deg:g} cannot be converted to its CRS "
            f"({' '.join(str(error).split())})"
        ) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise TerrainError(
            f"{path}: latitude {latitude_deg:g}, longitude {longitude_deg:g} has no place in its projection"
        )
    return x, y


def _check_inside(path: Path, info: RasterInfo, centre_xy_m: tuple[float, float]) -> None:
    """TerrainError naming the file when the swath's centre is off its map."""
    x, y = centre_xy_m
    bottom = info.top_m - info.rows * info.dy_m
    y_lo, y_hi = sorted((bottom, info.top_m))
    if not (info.left_m <= x <= info.left_m + info.cols * info.dx_m and y_lo <= y <= y_hi):
        raise TerrainError(
            f"{path}: the swath's centre ({x:.1f}, {y:.1f}) m lies outside the map ({_extent_text(info)})"
        )


def _shared_projection(
    dem: Projection | None, science: Projection | None, labels: tuple[str, str]
) -> Projection | None:
    """The projection of two rasters that must share one: the one that states it (the
    DEM's when both do); TerrainError when both state projections that differ."""
    stated = [p for p in (dem, science) if p is not None and p.kind == "projected"]
    if len(stated) == 2 and not stated[0].same_definition(stated[1]):
        raise TerrainError(
            f"the {labels[0]} raster is in {stated[0].name or stated[0].method!r} and the {labels[1]} "
            f"raster in {stated[1].name or stated[1].method!r}: reproject one onto the other's grid first "
            "(e.g. gdalwarp -t_srs with the DEM's projection)"
        )
    if stated:
        return stated[0]
    return dem if dem is not None else science
