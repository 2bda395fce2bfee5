"""Rasters read through GDAL (rasterio): DEMs and science maps in any format GDAL reads.

GDAL decodes the pixels, so every compression and predictor it writes reads here: deflate,
LZW and zstd with horizontal (2) or floating-point (3) predictors, tiled or striped,
BigTIFF, cloud-optimised GeoTIFF (COG); and the planetary formats: ISIS3 cubes, PDS4
labels and PDS3 images (GDAL drivers ISIS3, PDS4 and PDS; https://gdal.org/drivers/raster/).
Nodata, scale and offset are GDAL's for the band (GDAL_NODATA and GDAL_METADATA in a
GeoTIFF, the label's special values and Multiplier/Base or scaling_factor/value_offset in
ISIS3 and PDS4). The CRS is GDAL's too, except for a GeoTIFF's `terrains.base.Projection`,
which `terrains.geotiff` reads from its GeoKeys (see there why).

Only a window of a large file is read when a caller asks for one (`read_window`): GDAL
decodes only the tiles or strips that cover it, so a swath of a 20,000 x 20,000 map costs
the swath's memory, not the map's (`scripts/bench.py`'s raster row measures it).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import re
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from terrains.base import Projection, TerrainError

__all__ = [
    "SUPPORTED_DRIVERS",
    "RasterInfo",
    "body_of_crs",
    "lon_lat_crs_of",
    "lon_lat_of_map_xy_m",
    "map_xy_m_of_lon_lat",
    "open_raster",
    "projection_of_crs",
    "raster_info",
    "read_gaps",
    "read_window",
]

#: GDAL drivers whose files this reads, and what they are (https://gdal.org/drivers/raster/).
SUPPORTED_DRIVERS: dict[str, str] = {
    "GTiff": "GeoTIFF, BigTIFF and cloud-optimised GeoTIFF",
    "COG": "cloud-optimised GeoTIFF",
    "ISIS3": "ISIS3 cube (USGS ISIS)",
    "PDS4": "PDS4 label and its data file",
    "PDS": "PDS3 image (e.g. HiRISE DTMs)",
}

#: The largest window read into memory (4 GiB): a header may declare any size, so refuse
#: before allocating rather than run out of memory.
MAX_RASTER_BYTES = 4 << 30

#: GDAL's settings while a file is read: no .aux.xml sidecar is ever written next to the
#: user's file (PAM off, https://gdal.org/user/configoptions.html#persistent-auxiliary-metadata),
#: and the block cache is bounded, so a windowed read's memory is the window's.
GDAL_SETTINGS: dict[str, object] = {"GDAL_PAM_ENABLED": False, "GDAL_CACHEMAX": 256}  # MiB

#: Mean radii of the bodies the simulator knows, metres (IAU WGCCRE 2015, Archinal et al.
#: 2018, Celest. Mech. Dyn. Astr. 130:22; Earth: WGS 84's semi-major axis), to name a body
#: from a CRS that states only its ellipsoid. Within 1 %: the Moon's LOLA sphere (1,737,150
#: m) and Mars's polar and equatorial radii (3,376,200 .. 3,396,190 m) all match.
BODY_RADII_M: dict[str, float] = {"moon": 1_737_400.0, "mars": 3_389_500.0, "earth": 6_378_137.0}
#: NAIF body codes, the first digits of an IAU_2015 CRS code (IAU_2015:30135 is the Moon's
#: 301; PROJ's IAU register, https://proj.org/en/latest/operations/projections/index.html).
NAIF_BODIES: dict[str, str] = {"301": "moon", "499": "mars", "399": "earth"}


@dataclasses.dataclass(frozen=True)
class RasterInfo:
    """What a raster file holds, from its header alone.

    Attributes:
        driver: GDAL's driver name, one of `SUPPORTED_DRIVERS`.
        rows, cols: the band's size, pixels.
        bands: how many bands.
        dtype: numpy name of the stored samples ("bool" for 1-bit data).
        left_m, top_m: the north-west corner of pixel (0, 0) (file row 0 is the northern
            edge for a north-up file), map metres.
        dx_m: pixel width, metres (> 0).
        dy_m: pixel height, metres: > 0 north-up (file rows run south), < 0 south-up.
        crs_wkt: GDAL's CRS as WKT; None when the file states none.
    """

    driver: str
    rows: int
    cols: int
    bands: int
    dtype: str
    left_m: float
    top_m: float
    dx_m: float
    dy_m: float
    crs_wkt: str | None


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _gdal_says(error: BaseException) -> str:
    """GDAL's own words for ``error``, on one line: rasterio raises "Read failed. See
    previous exception for details." with GDAL's error as its cause."""
    cause = error.__cause__ or error.__context__
    if cause is not None and "previous exception" in str(error):
        error = cause
    message = error.args[-1] if type(error).__name__.startswith("CPLE_") and error.args else error
    return f"{type(error).__name__}: {_one_line(message)}"


@contextlib.contextmanager
def open_raster(path: Path) -> Iterator[Any]:
    """The open rasterio dataset of ``path``, under `GDAL_SETTINGS`. Whatever GDAL reports
    while opening it is a TerrainError of one line naming the file, and a driver outside
    `SUPPORTED_DRIVERS` is refused; errors inside the ``with`` block pass unchanged."""
    import rasterio

    with rasterio.Env(**GDAL_SETTINGS), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # GDAL's warnings are logged, not raised
        try:
            dataset = rasterio.open(path)
        except Exception as error:  # noqa: BLE001 - GDAL reports corrupt files in many ways
            raise TerrainError(f"{path} is not a readable raster ({_gdal_says(error)})") from None
        with dataset:
            if dataset.driver not in SUPPORTED_DRIVERS:
                raise TerrainError(
                    f"{path} is a {dataset.driver} raster (GDAL driver {dataset.driver!r}); supported: "
                    + "; ".join(f"{name} ({what})" for name, what in SUPPORTED_DRIVERS.items())
                )
            yield dataset


def raster_info(dataset: Any, path: Path) -> RasterInfo:
    """The header of an open dataset (`open_raster`).

    Raises:
        TerrainError: no georeferencing, ground control points only, a rotated, sheared,
            mirrored or non-finite geotransform.
    """
    transform = dataset.transform
    # GDAL gives the identity geotransform (and rasterio a NotGeoreferencedWarning at
    # open) exactly when a file states none: no real map has 1 m pixels, south-up, at 0, 0.
    if transform.is_identity:
        gcps, _ = dataset.gcps
        if gcps:
            raise TerrainError(
                f"{path} has tiepoints but no pixel scale (ground control points); not supported"
            )
        raise TerrainError(f"{path} has no georeferencing (ModelPixelScale and ModelTiepoint tags)")
    a, b, c, d, e, f = (float(v) for v in transform[:6])
    if not all(math.isfinite(v) for v in (a, b, c, d, e, f)):
        raise TerrainError(f"{path}: georeferencing holds non-finite numbers")
    if b != 0.0 or d != 0.0:
        raise TerrainError(
            f"{path} is rotated or sheared (its geotransform); only north-up rasters are supported"
        )
    if a <= 0 or e == 0:
        raise TerrainError(f"{path}: pixel scale ({a:g}, {-e:g}) is mirrored or zero; not supported")
    dtype = str(dataset.dtypes[0])
    if dataset.tags(1, ns="IMAGE_STRUCTURE").get("NBITS") == "1":
        dtype = "bool"
    return RasterInfo(
        driver=dataset.driver,
        rows=int(dataset.height),
        cols=int(dataset.width),
        bands=int(dataset.count),
        dtype=dtype,
        left_m=c,
        top_m=f,
        dx_m=a,
        dy_m=-e,
        crs_wkt=None if dataset.crs is None else dataset.crs.to_wkt(),
    )


def pixel_window(
    info: RasterInfo, bounds_m: tuple[float, float, float, float] | None
) -> tuple[int, int, int, int]:
    """(row_off, col_off, rows, cols) of the file's pixels whose nodes cover ``bounds_m``
    = (x_min, x_max, y_min, y_max) with one pixel to spare on each side (for bilinear
    sampling at the edge), clipped to the file; the whole file for None. Empty (0 rows or
    cols) when the bounds miss the file."""
    if bounds_m is None:
        return 0, 0, info.rows, info.cols
    x_min, x_max, y_min, y_max = bounds_m
    # Node of column j: left + (j + 0.5) dx; of file row i: top - (i + 0.5) dy.
    col_lo = math.floor((x_min - info.left_m) / info.dx_m - 0.5) - 1
    col_hi = math.ceil((x_max - info.left_m) / info.dx_m - 0.5) + 1
    if info.dy_m > 0:
        row_lo = math.floor((info.top_m - y_max) / info.dy_m - 0.5) - 1
        row_hi = math.ceil((info.top_m - y_min) / info.dy_m - 0.5) + 1
    else:
        row_lo = math.floor((y_min - info.top_m) / -info.dy_m - 0.5) - 1
        row_hi = math.ceil((y_max - info.top_m) / -info.dy_m - 0.5) + 1
    col_lo, col_hi = max(col_lo, 0), min(col_hi, info.cols - 1)
    row_lo, row_hi = max(row_lo, 0), min(row_hi, info.rows - 1)
    return row_lo, col_lo, max(row_hi - row_lo + 1, 0), max(col_hi - col_lo + 1, 0)


def check_size(path: Path, rows: int, cols: int, dtype: str) -> None:
    """TerrainError when reading ``rows`` x ``cols`` samples would pass `MAX_RASTER_BYTES`."""
    itemsize = np.dtype(dtype).itemsize if dtype in np.sctypeDict else 16
    declared = rows * cols * itemsize
    if declared > MAX_RASTER_BYTES:
        raise TerrainError(
            f"{path}: reading {rows}x{cols} {dtype} pixels ({declared / 2**30:.1f} GiB) is refused: over "
            f"{MAX_RASTER_BYTES / 2**30:.0f} GiB (give a swath centre, --dem-center-xy-m or "
            "--dem-center-lat-lon, to read only a window, or crop it first, e.g. with gdal_translate -srcwin)"
        )


def read_gaps(dataset: Any, path: Path, *, band: int, window: tuple[int, int, int, int]) -> np.ndarray | None:
    """(rows, cols) bool, True where GDAL's mask band for ``band`` says a pixel has no
    data, for masks that are more than the nodata value: a GeoTIFF's internal mask or
    alpha band, and the ISIS3 driver's mask of NULL and the four saturation special
    pixels (https://gdal.org/drivers/raster/isis3.html), which a single nodata value
    cannot state. None when the mask is "all valid" or only the nodata value, which the
    caller compares itself (so that a nodata override applies).
    """
    from rasterio.enums import MaskFlags
    from rasterio.windows import Window

    flags = set(dataset.mask_flag_enums[band])
    if MaskFlags.all_valid in flags or flags == {MaskFlags.nodata}:
        return None
    row_off, col_off, rows, cols = window
    try:
        mask = dataset.read_masks(band + 1, window=Window(col_off, row_off, cols, rows))
    except Exception as error:  # noqa: BLE001 - a corrupt mask block: GDAL's error, on one line
        raise TerrainError(f"{path}: its mask cannot be read ({_gdal_says(error)})") from None
    return np.asarray(mask) == 0


def read_window(
    dataset: Any,
    info: RasterInfo,
    path: Path,
    *,
    band: int,
    window: tuple[int, int, int, int],
) -> np.ndarray:
    """The stored samples of ``band`` (0-based) in ``window`` (`pixel_window`), as the
    file holds them (file row 0 first).

    Raises:
        TerrainError: a band that does not exist, a window over `MAX_RASTER_BYTES`, or a
            block GDAL cannot decode (a truncated or corrupt file).
    """
    from rasterio.windows import Window

    if band >= info.bands:
        raise TerrainError(f"{path} has {info.bands} band(s); band {band} does not exist")
    row_off, col_off, rows, cols = window
    check_size(path, rows, cols, info.dtype)
    import rasterio

    try:
        with rasterio.Env(**GDAL_SETTINGS):
            return np.asarray(dataset.read(band + 1, window=Window(col_off, row_off, cols, rows)))
    except Exception as error:  # noqa: BLE001 - a corrupt block: GDAL's error, on one line
        raise TerrainError(f"{path}: its pixels cannot be read ({_gdal_says(error)})") from None


# ---------------------------------------------------------------------------------------
# CRS
# ---------------------------------------------------------------------------------------

#: PROJ's projection names (``+proj=``) and the `Projection` method names they are.
PROJ_METHODS: dict[str, str] = {
    "tmerc": "transverse_mercator",
    "utm": "transverse_mercator",
    "merc": "mercator",
    "lcc": "lambert_conformal_conic_2sp",
    "laea": "lambert_azimuthal_equal_area",
    "aea": "albers_equal_area",
    "aeqd": "azimuthal_equidistant",
    "eqdc": "equidistant_conic",
    "sterea": "oblique_stereographic",
    "eqc": "equirectangular",
    "cass": "cassini_soldner",
    "gnom": "gnomonic",
    "mill": "miller_cylindrical",
    "ortho": "orthographic",
    "poly": "polyconic",
    "robin": "robinson",
    "sinu": "sinusoidal",
    "vandg": "van_der_grinten",
    "cea": "cylindrical_equal_area",
}
#: PROJ parameters and the `Projection` parameter names (units in the names).
PROJ_PARAMETERS: dict[str, str] = {
    "lat_0": "latitude_of_natural_origin_deg",
    "lon_0": "longitude_of_natural_origin_deg",
    "lat_1": "latitude_of_standard_parallel_1_deg",
    "lat_2": "latitude_of_standard_parallel_2_deg",
    "lat_ts": "latitude_of_standard_parallel_1_deg",
    "k": "scale_factor_at_natural_origin",
    "k_0": "scale_factor_at_natural_origin",
    "x_0": "false_easting_m",
    "y_0": "false_northing_m",
}


def _wkt_name(wkt: str, *keywords: str) -> str | None:
    """The quoted name after the first of ``keywords`` in ``wkt`` (WKT1 or WKT2)."""
    for keyword in keywords:
        match = re.search(rf'\b{keyword}\["([^"]*)"', wkt)
        if match:
            return match.group(1)
    return None


def projection_of_crs(crs: Any, path: Path) -> Projection | None:
    """A `Projection` of GDAL's CRS for a file without GeoKeys (ISIS3, PDS4, PDS3).

    Raises:
        TerrainError: a geographic CRS (degrees) or map units other than metres.
    """
    if crs is None:
        return None
    from terrains.geotiff import REPROJECT_EXAMPLE, _geographic_error

    if crs.is_geographic:
        raise _geographic_error(path, "its CRS is geographic")
    if not crs.is_projected:
        raise TerrainError(
            f"{path} states a CRS that is neither projected nor geographic; reproject it first, e.g. "
            + REPROJECT_EXAMPLE
        )
    units, factor = crs.linear_units_factor
    # GDAL's ISIS3 driver names its unit "unknown" with factor 1: ISIS3's Mapping group
    # states the corner and PixelResolution in metres (https://gdal.org/drivers/raster/isis3.html).
    if factor != 1.0 or units.lower() not in ("metre", "meter", "m", "unknown"):
        raise TerrainError(
            f"{path} has map coordinates in {units}; only metres are supported: reproject it to the "
            "same projection in metres first, e.g. gdalwarp -t_srs '<its PROJ string> +units=m' IN.tif OUT.tif"
        )
    wkt = crs.to_wkt()
    authority = crs.to_authority()
    epsg = int(authority[1]) if authority and authority[0] == "EPSG" else None
    name = _wkt_name(wkt, "PROJCS", "PROJCRS")
    if epsg is not None:
        return Projection(name=name, epsg=epsg)
    definition = crs.to_dict()
    proj = definition.get("proj")
    parameters = {PROJ_PARAMETERS[k]: float(v) for k, v in definition.items() if k in PROJ_PARAMETERS}
    if proj == "stere" and abs(float(definition.get("lat_0", 0.0))) == 90.0:
        method = "polar_stereographic"
        # A standard parallel at the pole is variant A with scale 1 there (EPSG methods
        # 9810 and 9829 agree when the parallel is the pole): ISIS3 and PDS4 labels say so.
        if (
            parameters.get("latitude_of_standard_parallel_1_deg")
            == parameters["latitude_of_natural_origin_deg"]
        ):
            del parameters["latitude_of_standard_parallel_1_deg"]
            parameters.setdefault("scale_factor_at_natural_origin", 1.0)
    elif proj == "stere":
        method = "stereographic"
    else:
        method = PROJ_METHODS.get(str(proj), str(proj))
    if "R" in definition:
        semi_major = semi_minor = float(definition["R"])
    elif "a" in definition:
        semi_major = float(definition["a"])
        if "b" in definition:
            semi_minor = float(definition["b"])
        else:
            inverse = float(definition.get("rf", 0.0))
            semi_minor = semi_major * (1.0 - (1.0 / inverse if inverse else 0.0))
    else:
        semi_major = semi_minor = None
    projection = Projection(
        name=name,
        method=method,
        geographic_name=_wkt_name(wkt, "GEOGCS", "BASEGEOGCRS", "BASEGEODCRS"),
        semi_major_axis_m=semi_major,
        semi_minor_axis_m=semi_minor,
        prime_meridian_deg=float(definition.get("pm", 0.0)) if _number(definition.get("pm")) else 0.0,
        parameters=tuple(parameters.items()),
    )
    from terrains.geotiff import KNOWN_PROJECTIONS

    for known in KNOWN_PROJECTIONS:
        if projection.same_definition(known):
            return known
    return projection


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def body_of_crs(crs_wkt: str | None) -> str | None:
    """The body (a key of `terrains.base.GRAVITY_M_S2`) a CRS is on, or None when it does
    not say: an IAU code's NAIF body (IAU_2015:30135 is on 301, the Moon), an EPSG datum
    (EPSG registers only Earth's), the body's name in the datum's, or an ellipsoid within
    1 % of a body's radius (`BODY_RADII_M`)."""
    if not crs_wkt:
        return None
    for code in re.findall(r'(?:AUTHORITY|ID)\["IAU(?:_\d+)?",\s*"?(\d+)"?\]', crs_wkt):
        body = NAIF_BODIES.get(code[:-2])
        if body is not None:
            return body
    # EPSG registers only Earth's datums and ellipsoids (its units are anyone's).
    if re.search(
        r'(?:DATUM|SPHEROID|ELLIPSOID)\["[^"]*",[^\[\]]*(?:\[[^\]]*\][^\[\]]*)*?(?:AUTHORITY|ID)\["EPSG"',
        crs_wkt,
    ):
        return "earth"
    datum = _wkt_name(crs_wkt, "DATUM") or ""
    for body, words in (("moon", ("moon", "lunar")), ("mars", ("mars",)), ("earth", ("wgs", "earth"))):
        if any(word in datum.lower() for word in words):
            return body
    match = re.search(r'(?:SPHEROID|ELLIPSOID)\["[^"]*",\s*([0-9.eE+-]+)', crs_wkt)
    if match:
        radius = float(match.group(1))
        for body, body_radius in BODY_RADII_M.items():
            if abs(radius - body_radius) <= 0.01 * body_radius:
                return body
    return None


def lon_lat_crs_of(crs: Any) -> Any:
    """The longitude/latitude CRS on ``crs``'s own body and datum (degrees, east positive):
    planetocentric latitude on a sphere, the datum's geodetic latitude on an ellipsoid."""
    from rasterio.crs import CRS

    definition = {
        k: v for k, v in crs.to_dict().items() if k in ("R", "a", "b", "rf", "ellps", "datum", "pm")
    }
    if not definition:
        raise TerrainError(
            "the DEM's CRS states no ellipsoid, so longitude and latitude cannot be placed on it"
        )
    return CRS.from_dict({"proj": "longlat", **definition, "no_defs": True})


def map_xy_m_of_lon_lat(crs: Any, longitude_deg: float, latitude_deg: float) -> tuple[float, float]:
    """(x_m, y_m) in ``crs`` of a longitude and latitude on its body, by PROJ (through
    GDAL's `rasterio.warp.transform`)."""
    from rasterio.warp import transform

    xs, ys = transform(lon_lat_crs_of(crs), crs, [float(longitude_deg)], [float(latitude_deg)])
    return float(xs[0]), float(ys[0])


def lon_lat_of_map_xy_m(crs: Any, x_m: float, y_m: float) -> tuple[float, float]:
    """(longitude_deg, latitude_deg) on ``crs``'s body of a map point in ``crs``: the
    inverse of `map_xy_m_of_lon_lat`, by PROJ."""
    from rasterio.warp import transform

    longitudes, latitudes = transform(crs, lon_lat_crs_of(crs), [float(x_m)], [float(y_m)])
    return float(longitudes[0]), float(latitudes[0])
