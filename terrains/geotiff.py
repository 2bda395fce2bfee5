"""GeoTIFF rasters in and out, and terrains built from a DEM and a science GeoTIFF.

Files are north-up (file row 0 is the northern edge) and georeferenced the usual way: a
ModelPixelScaleTag and a ModelTiepointTag, with a GeoKeyDirectoryTag saying whether the
tiepoint names a pixel's corner (PixelIsArea, GDAL's default and what `write_geotiff`
writes) or its centre (PixelIsPoint). Nodata and scale/offset follow GDAL's private tags:
GDAL_NODATA (42113, ASCII, in stored units) and GDAL_METADATA (42112, XML items with roles
"scale" and "offset"; physical = stored * scale + offset).

Rasters in memory (`terrains.base.Raster`) hold node values south-first; a pixel's node is
its centre, so a PixelIsArea tiepoint at a corner maps to a node half a pixel inside.

The paper's original data used these conventions: a 5 m Shoemaker DEM stored as int16
half-metres with nodata 32767 and no scale tag (read it with ``scale=0.5``), and a 250 m
LAMP on/off-ratio map as float32 with nodata -9999. `terrains.lunar.write_crater_geotiffs` writes the
generated crater the same way.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import tifffile

from terrains.atomic import atomic_path
from terrains.base import (
    GRAVITY_M_S2,
    Raster,
    Terrain,
    TerrainError,
    overlap_extent_m,
    positive_number,
    swath_centre_m,
    terrain_from_rasters,
)

__all__ = ["read_geotiff", "write_geotiff", "write_raster_pair", "terrain_from_geotiff"]

MODEL_PIXEL_SCALE_TAG = 33550
MODEL_TIEPOINT_TAG = 33922
MODEL_TRANSFORMATION_TAG = 34264
GEO_KEY_DIRECTORY_TAG = 34735
GDAL_METADATA_TAG = 42112
GDAL_NODATA_TAG = 42113

GT_MODEL_TYPE_GEO_KEY = 1024
GT_RASTER_TYPE_GEO_KEY = 1025
PROJECTED_CS_TYPE_GEO_KEY = 3072
PROJ_LINEAR_UNITS_GEO_KEY = 3076
MODEL_TYPE_PROJECTED = 1
RASTER_PIXEL_IS_AREA = 1
RASTER_PIXEL_IS_POINT = 2
USER_DEFINED = 32767
LINEAR_METER = 9001

# The original Shoemaker files' conventions.
ORIGINAL_DEM_DTYPE = "int16"
ORIGINAL_DEM_SCALE_M = 0.5  # metres per stored count
ORIGINAL_DEM_NODATA = 32767
ORIGINAL_SCIENCE_DTYPE = "float32"
ORIGINAL_SCIENCE_NODATA = -9999.0

DEFAULT_MIN_SPACING_M = 250.0  # without a science raster: at least this ...
DEFAULT_SPACING_DEM_PIXELS = 10  # ... or this many DEM pixels, whichever is larger
DEFAULT_MAX_SWATH_M = 6000.0  # the paper's largest swath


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
    # PixelIsArea: the tiepoint is the north-west corner of pixel (0, 0), half a pixel
    # beyond the first node in x and y.
    tiepoint = (0.0, 0.0, 0.0, raster.x0_m - raster.dx_m / 2, north_m + raster.dy_m / 2, 0.0)
    keys = [
        (GT_MODEL_TYPE_GEO_KEY, 0, 1, MODEL_TYPE_PROJECTED),
        (GT_RASTER_TYPE_GEO_KEY, 0, 1, RASTER_PIXEL_IS_AREA),
        (PROJECTED_CS_TYPE_GEO_KEY, 0, 1, USER_DEFINED),
        (PROJ_LINEAR_UNITS_GEO_KEY, 0, 1, LINEAR_METER),
    ]
    directory = [1, 1, 0, len(keys)] + [number for key in keys for number in key]
    extratags = [
        (MODEL_PIXEL_SCALE_TAG, "d", 3, (raster.dx_m, raster.dy_m, 0.0), True),
        (MODEL_TIEPOINT_TAG, "d", 6, tiepoint, True),
        (GEO_KEY_DIRECTORY_TAG, "H", len(directory), tuple(directory), True),
    ]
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
    scale_tags: bool = False,
) -> tuple[Path, Path]:
    """Write an elevation and a science raster as two GeoTIFFs in ``folder``.

    With ``original_conventions`` the DEM is int16 half-metres with nodata 32767 (and no
    scale tag unless ``scale_tags``), as the original Shoemaker DEM; otherwise float32
    metres. The science raster is float32 with nodata -9999 either way.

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
        )
    else:
        write_geotiff(dem_path, elevation, dtype="float32", nodata=ORIGINAL_SCIENCE_NODATA)
    write_geotiff(science_path, science, dtype=ORIGINAL_SCIENCE_DTYPE, nodata=ORIGINAL_SCIENCE_NODATA)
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
        The raster, nodata as NaN, node coordinates in the file's projected units.
    Raises:
        TerrainError: a missing, unreadable or corrupt file; no or unsupported
            georeferencing; a non-numeric type; a raster under 2x2 or holding only nodata.
            The message names the file.
    """
    path = Path(path)
    if isinstance(band, bool) or not isinstance(band, (int, np.integer)) or band < 0:
        raise TerrainError(f"band must be a non-negative integer, got {band!r}")
    for name, value in (("scale", scale), ("offset", offset), ("nodata", nodata)):
        if value is not None and not isinstance(value, (int, float, np.integer, np.floating)):
            raise TerrainError(f"{name} must be a number or None, got {value!r}")
    if scale is not None and not (math.isfinite(scale) and scale != 0):
        raise TerrainError(f"scale must be a finite, non-zero number, got {scale!r}")
    if offset is not None and not math.isfinite(offset):
        raise TerrainError(f"offset must be finite, got {offset!r}")
    if not path.exists():
        raise TerrainError(f"GeoTIFF {path} does not exist")
    if not path.is_file():
        raise TerrainError(f"GeoTIFF {path} is not a file")
    try:
        with _quiet_tifffile_nodata_warning(), tifffile.TiffFile(path) as tif:
            stored, tags = _read_band(tif, int(band), path)
    except TerrainError:
        raise
    except Exception as error:  # noqa: BLE001 - tifffile reports corrupt files in many ways
        raise TerrainError(
            f"{path} is not a readable TIFF file ({type(error).__name__}: {error})".replace("\n", " ")
        ) from None

    if stored.dtype.kind not in "iuf":
        raise TerrainError(
            f"{path} holds {stored.dtype} samples; only integer and float rasters are supported"
        )
    if stored.ndim != 2 or stored.shape[0] < 2 or stored.shape[1] < 2:
        raise TerrainError(f"{path} is a {'x'.join(map(str, stored.shape))} raster; need at least 2x2")

    file_scale, file_offset = _gdal_scale_offset(tags.get(GDAL_METADATA_TAG), int(band), path)
    scale = file_scale if scale is None else float(scale)
    offset = file_offset if offset is None else float(offset)
    if nodata is None:
        nodata = _gdal_nodata(tags.get(GDAL_NODATA_TAG), path)

    gaps = ~np.isfinite(stored) if stored.dtype.kind == "f" else np.zeros(stored.shape, dtype=bool)
    if nodata is not None:
        gaps |= _matches_nodata(stored, float(nodata))
    values = stored.astype(np.float64) * scale + offset
    values[gaps] = np.nan
    if gaps.all():
        raise TerrainError(
            f"{path} holds only nodata" + (f" ({_format_number(nodata)})" if nodata is not None else "")
        )

    x0, y0, dx, dy, south_up = _georeference(tags, stored.shape, path)
    if not south_up:
        values = values[::-1]
    try:
        return Raster(values, x0, y0, dx, dy)
    except TerrainError as error:
        raise TerrainError(f"{path}: {error}") from None


class _DropNodataWarnings(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return "parsing GDAL_NODATA tag" not in record.getMessage()


@contextlib.contextmanager
def _quiet_tifffile_nodata_warning():  # type: ignore[no-untyped-def]
    """Silence tifffile's own GDAL_NODATA parsing while a file is read.

    tifffile warns that 32767 "is not castable to int16" (it checks the value's smallest
    unsigned type), which is the original DEM's nodata. This module parses the tag
    itself, so the warning is noise; the filter is removed again afterwards.
    """
    log = logging.getLogger("tifffile")
    quiet = _DropNodataWarnings()
    log.addFilter(quiet)
    try:
        yield
    finally:
        log.removeFilter(quiet)


#: The largest raster band read into memory (4 GiB).
MAX_RASTER_BYTES = 4 << 30


def _read_band(tif: tifffile.TiffFile, band: int, path: Path) -> tuple[np.ndarray, dict[int, object]]:
    """The stored 2-D array of ``band`` and the first page's tag values by code."""
    # Skip reduced-resolution pages (overviews), which are not bands.
    pages = [page for page in tif.pages if not (int(getattr(page, "subfiletype", 0)) & 1)]
    if not pages:
        raise TerrainError(f"{path} contains no image")
    first = pages[0]
    # A header may declare any size; refuse before allocating rather than run out of memory.
    declared = math.prod(int(v) for v in first.shape) * np.dtype(first.dtype or np.uint8).itemsize
    if declared > MAX_RASTER_BYTES:
        raise TerrainError(
            f"{path} declares a {'x'.join(map(str, first.shape))} {first.dtype} image ({declared / 2**30:.1f} GiB); "
            f"rasters over {MAX_RASTER_BYTES / 2**30:.0f} GiB are refused (crop it first, e.g. with gdal_translate -srcwin)"
        )
    tags = {tag.code: tag.value for tag in first.tags}
    axes = first.axes
    if "S" in axes and first.shape[axes.index("S")] > 1:
        samples = first.shape[axes.index("S")]
        if band >= samples:
            raise TerrainError(f"{path} has {samples} bands; band {band} does not exist")
        data = np.take(first.asarray(), band, axis=axes.index("S"))
    else:
        if band >= len(pages):
            raise TerrainError(f"{path} has {len(pages)} band(s); band {band} does not exist")
        page = pages[band]
        if page.shape != first.shape:
            raise TerrainError(f"{path}: page {band} is {page.shape}, unlike the first page {first.shape}")
        data = page.asarray()
    data = np.asarray(data)
    if data.ndim != 2:
        data = np.squeeze(data)
    if data.ndim != 2:
        raise TerrainError(f"{path} holds a {data.ndim}-D image (axes {axes}); expected a 2-D raster")
    return data, tags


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


def _gdal_nodata(value: object, path: Path) -> float | None:
    if value is None:
        return None
    text = value.decode("ascii", "replace") if isinstance(value, bytes) else str(value)
    text = text.strip("\x00 \t\r\n")
    if not text:
        return None
    try:
        return float(text)
    except ValueError:
        raise TerrainError(f"{path}: GDAL_NODATA tag {text!r} is not a number") from None


def _gdal_scale_offset(value: object, band: int, path: Path) -> tuple[float, float]:
    """(scale, offset) for ``band`` from a GDAL_METADATA XML string; (1, 0) when absent."""
    scale, offset = 1.0, 0.0
    if value is None:
        return scale, offset
    text = value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)
    text = text.strip("\x00 \t\r\n")
    if not text:
        return scale, offset
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise TerrainError(f"{path}: GDAL_METADATA tag is not valid XML ({error})") from None
    for item in root.iter("Item"):
        role = (item.get("role") or "").lower()
        sample = item.get("sample")
        if role not in ("scale", "offset") or (sample is not None and sample.strip() != str(band)):
            continue
        try:
            number = float((item.text or "").strip())
        except ValueError:
            raise TerrainError(f"{path}: GDAL_METADATA {role} {item.text!r} is not a number") from None
        if role == "scale":
            scale = number
        else:
            offset = number
    if not (math.isfinite(scale) and scale != 0 and math.isfinite(offset)):
        raise TerrainError(f"{path}: GDAL_METADATA scale {scale!r} / offset {offset!r} are not usable")
    return scale, offset


def _geo_key(directory: object, key: int) -> int | None:
    """A SHORT-valued GeoKey from a GeoKeyDirectoryTag value, or None."""
    if directory is None:
        return None
    numbers = [int(n) for n in np.asarray(directory).ravel()]
    if len(numbers) < 4:
        return None
    count = numbers[3]
    for i in range(count):
        entry = numbers[4 + 4 * i : 8 + 4 * i]
        if len(entry) == 4 and entry[0] == key and entry[1] == 0:
            return entry[3]
    return None


def _georeference(
    tags: dict[int, object], shape: tuple[int, int], path: Path
) -> tuple[float, float, float, float, bool]:
    """(x0, y0, dx, dy, south_up) of the node of south-first row 0, column 0.

    ``south_up`` is True when the file's rows already run south to north (a negative
    y pixel scale), so no flip is needed.
    """
    rows, _ = shape
    scale_tag = tags.get(MODEL_PIXEL_SCALE_TAG)
    tiepoint_tag = tags.get(MODEL_TIEPOINT_TAG)
    transform_tag = tags.get(MODEL_TRANSFORMATION_TAG)
    if scale_tag is not None and tiepoint_tag is not None:
        scale_values = [float(v) for v in np.asarray(scale_tag, dtype=np.float64).ravel()]
        tie = [float(v) for v in np.asarray(tiepoint_tag, dtype=np.float64).ravel()]
        if len(scale_values) < 2 or len(tie) < 6:
            raise TerrainError(f"{path}: malformed ModelPixelScale or ModelTiepoint tag")
        sx, sy = scale_values[0], scale_values[1]
        tie_col, tie_row, tie_x, tie_y = tie[0], tie[1], tie[3], tie[4]
    elif transform_tag is not None:
        matrix = [float(v) for v in np.asarray(transform_tag, dtype=np.float64).ravel()]
        if len(matrix) != 16:
            raise TerrainError(f"{path}: malformed ModelTransformation tag")
        if matrix[1] != 0.0 or matrix[4] != 0.0:
            raise TerrainError(
                f"{path} is rotated or sheared (ModelTransformationTag); only north-up rasters are supported"
            )
        sx, sy = matrix[0], -matrix[5]
        tie_col, tie_row, tie_x, tie_y = 0.0, 0.0, matrix[3], matrix[7]
    elif tiepoint_tag is not None:
        raise TerrainError(f"{path} has tiepoints but no pixel scale (ground control points); not supported")
    else:
        raise TerrainError(f"{path} has no georeferencing (ModelPixelScale and ModelTiepoint tags)")
    if not all(math.isfinite(v) for v in (sx, sy, tie_col, tie_row, tie_x, tie_y)):
        raise TerrainError(f"{path}: georeferencing tags hold non-finite numbers")
    if sx <= 0 or sy == 0:
        raise TerrainError(f"{path}: pixel scale ({sx:g}, {sy:g}) is mirrored or zero; not supported")
    raster_type = _geo_key(tags.get(GEO_KEY_DIRECTORY_TAG), GT_RASTER_TYPE_GEO_KEY)
    # PixelIsArea (the default): the tiepoint is a pixel corner and nodes are pixel
    # centres, half a pixel in. PixelIsPoint: the tiepoint is the node itself.
    half = 0.0 if raster_type == RASTER_PIXEL_IS_POINT else 0.5
    x0 = tie_x + (0.0 - tie_col + half) * sx
    if sy > 0:  # north-up: y falls with the file row; south-first row 0 is the last one
        y0 = tie_y - (rows - 1 - tie_row + half) * sy
        return x0, y0, sx, sy, False
    y0 = tie_y - (0.0 - tie_row + half) * sy
    return x0, y0, sx, -sy, True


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
    metres_per_unit: float = 1000.0,
    science_blind_stride: int = 2,
    default_samples: int | None = None,
    body: str = "moon",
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
        metres_per_unit, science_blind_stride, default_samples: as in
            `terrains.base.Terrain`; default_samples defaults to half the grid.
        body: the body the DEM maps, which sets gravity (`terrains.base.GRAVITY_M_S2`:
            moon, mars or earth). A GeoTIFF does not say; the default is the Moon, the
            body this simulator is built for.
        gravity_m_s2: gravity, m/s^2, overriding the body's.
        name, field_name, field_units: labels; defaults name the files.
    Raises:
        TerrainError: unreadable files, rasters that do not overlap, a grid under 3x3,
            no cell with data, or bad options.
    """
    metres_per_unit = positive_number("metres_per_unit", metres_per_unit)
    if body not in GRAVITY_M_S2:
        raise TerrainError(f"unknown body {body!r}; expected one of {', '.join(GRAVITY_M_S2)}")
    gravity_m_s2 = positive_number(
        "gravity_m_s2", GRAVITY_M_S2[body] if gravity_m_s2 is None else gravity_m_s2
    )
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

    dem_path = Path(dem_path)
    elevation = read_geotiff(dem_path, scale=dem_scale, offset=dem_offset, nodata=dem_nodata)
    if science_path is None:
        science = elevation
        labels = (f"DEM {dem_path}", f"DEM {dem_path}")
    else:
        science_path = Path(science_path)
        science = read_geotiff(
            science_path, scale=science_scale, offset=science_offset, nodata=science_nodata
        )
        labels = (f"DEM {dem_path}", f"science {science_path}")

    if spacing_m is None:
        if science_path is None:
            spacing_m = max(
                DEFAULT_MIN_SPACING_M, DEFAULT_SPACING_DEM_PIXELS * max(elevation.dx_m, elevation.dy_m)
            )
        else:
            spacing_m = max(science.dx_m, science.dy_m)
    spacing_m = positive_number("spacing_m", spacing_m)

    x_min, x_max, y_min, y_max = overlap_extent_m(elevation, science, labels=labels)
    centre_x, centre_y = swath_centre_m(elevation, science, labels=labels)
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
        swath_m = positive_number("swath_m", swath_m)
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
    )
