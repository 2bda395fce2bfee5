"""DEMs and science maps through GDAL: every layout and compression GDAL writes, ISIS3 and
PDS4, reads as the same terrain as the uncompressed GeoTIFF, bit for bit; the body comes
from the CRS; a swath centred at a map point or a latitude and longitude reads only its
window; bad input is one line naming the file.

Each variant is written here with rasterio (GDAL itself), never shipped.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
import rasterio.warp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rover_sim.cli import main
from terrains.base import MOON_SOUTH_POLAR_STEREOGRAPHIC, Raster, TerrainError
from terrains.geotiff import read_geotiff, read_projection, terrain_from_geotiff, write_geotiff
from terrains.rasters import body_of_crs, map_xy_m_of_lon_lat
from tests.test_geotiff import MARS_NORTH_POLAR

MOON = "IAU_2015:30135"  # the Moon's south polar stereographic (PROJ's IAU register)
PIXEL_M = 10.0
ROWS, COLS = 90, 110
# The DEM's north-west corner: about 87.4 deg S on the 45 deg E meridian, binary-exact.
LEFT_M, TOP_M = 54_000.0, 55_000.0
ISIS_NULL_INT16 = -32768  # ISIS3's NULL special pixel for 16-bit signed data (ISIS special pixels)

#: (id, stored dtype, GDAL driver, creation options, file suffix).
VARIANTS = [
    ("lzw-predictor2", "int16", "GTiff", {"compress": "lzw", "predictor": 2}, ".tif"),
    ("deflate-predictor2", "int16", "GTiff", {"compress": "deflate", "predictor": 2}, ".tif"),
    ("zstd-predictor2", "int16", "GTiff", {"compress": "zstd", "predictor": 2}, ".tif"),
    ("deflate-predictor3", "float32", "GTiff", {"compress": "deflate", "predictor": 3}, ".tif"),
    ("lzw-predictor3", "float32", "GTiff", {"compress": "lzw", "predictor": 3}, ".tif"),
    ("zstd-predictor3", "float32", "GTiff", {"compress": "zstd", "predictor": 3}, ".tif"),
    ("tiled", "float32", "GTiff", {"tiled": True, "blockxsize": 32, "blockysize": 32}, ".tif"),
    ("striped", "int16", "GTiff", {"blockysize": 7, "compress": "packbits"}, ".tif"),
    ("bigtiff", "float32", "GTiff", {"BIGTIFF": "YES", "compress": "deflate"}, ".tif"),
    ("cog", "int16", "COG", {"compress": "deflate", "predictor": 2, "blocksize": 128}, ".tif"),
    ("isis3", "int16", "ISIS3", {}, ".cub"),
    ("pds4", "float32", "PDS4", {"VAR_TARGET": "Moon", "VAR_TARGET_TYPE": "Satellite"}, ".xml"),
]


def _north_up(left: float, top: float, x_size: float, y_size: float):
    """A north-up geotransform, as rasterio's from_origin (which trips a deprecation inside
    rasterio's own arithmetic)."""
    return rasterio.transform.Affine(x_size, 0.0, left, 0.0, -y_size, top)


def _surface() -> np.ndarray:
    """(ROWS, COLS) heights in metres, north row first, with three gaps (NaN); whole
    half-metres, so int16 half-metre counts and float32 metres hold them exactly."""
    rows, cols = np.mgrid[0:ROWS, 0:COLS]
    heights = np.round(2.0 * (40.0 * np.sin(cols / 9.0) + 25.0 * np.cos(rows / 7.0) - 3000.0)) / 2.0
    heights[5, 7] = heights[40, 60] = heights[ROWS - 1, 0] = np.nan
    return heights


def _write(path: Path, heights: np.ndarray, dtype: str, driver: str, options: dict) -> None:
    """Write ``heights`` (north row first) with GDAL: int16 half-metre counts with GDAL's
    scale 0.5 (ISIS3: its NULL as nodata), or float32 metres with nodata -9999."""
    gaps = np.isnan(heights)
    if dtype == "int16":
        nodata = ISIS_NULL_INT16 if driver == "ISIS3" else 32767
        data = np.where(gaps, nodata, np.nan_to_num(heights) / 0.5).astype(np.int16)
        scale = 0.5
    else:
        nodata, scale = -9999.0, 1.0
        data = np.where(gaps, nodata, heights).astype(np.float32)
    transform = _north_up(LEFT_M, TOP_M, PIXEL_M, PIXEL_M)
    with rasterio.open(
        path, "w", driver=driver, width=COLS, height=ROWS, count=1, dtype=dtype, crs=MOON,
        transform=transform, nodata=nodata, **options,
    ) as dataset:  # fmt: skip
        dataset.scales, dataset.offsets = (scale,), (0.0,)
        dataset.write(data, 1)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """The uncompressed reference (this project's own writer) and every variant."""
    folder = tmp_path_factory.mktemp("variants")
    heights = _surface()
    reference = folder / "reference.tif"
    south_first = heights[::-1]
    write_geotiff(
        reference,
        Raster(south_first, LEFT_M + PIXEL_M / 2, TOP_M - PIXEL_M * (ROWS - 0.5), PIXEL_M, PIXEL_M),
        dtype="float32",
        nodata=-9999.0,
        projection=MOON_SOUTH_POLAR_STEREOGRAPHIC,
    )
    paths = {"reference": reference}
    for name, dtype, driver, options, suffix in VARIANTS:
        paths[name] = folder / f"{name}{suffix}"
        _write(paths[name], heights, dtype, driver, options)
    assert not list(folder.glob("*.aux.xml"))
    return paths


SWATH = {"swath_m": 600.0, "spacing_m": 50.0}

#: LOLA's gridded polar DEMs (LRO-L-LOLA-4-GDR-V1.0, e.g. LDEM_80S_20M) are PDS3 images of
#: 16-bit LSB integers: radius = stored * SCALING_FACTOR (0.5 m) + OFFSET (1,737,400 m),
#: MISSING_CONSTANT -32768, on the 1,737.4 km sphere in south polar stereographic with the
#: projection offsets in pixels and MAP_SCALE in km/pixel. GDAL cannot write PDS3, so the
#: test writes such a label itself, laid out as those products are.
LOLA_OFFSET_M = 1_737_400.0
LOLA_MISSING = -32768


def _write_lola_pds3(folder: Path, heights: np.ndarray) -> Path:
    """A detached PDS3 label and its raw image of ``heights`` (north row first, metres
    above the 1,737.4 km sphere) as a LOLA polar LDEM holds them."""
    gaps = np.isnan(heights)
    counts = np.where(gaps, LOLA_MISSING, np.nan_to_num(heights) / 0.5).astype("<i2")
    image = folder / "LDEM_TEST.IMG"
    image.write_bytes(counts.tobytes())
    # GDAL's PDS driver puts pixel (0, 0)'s centre at x = -SAMPLE_PROJECTION_OFFSET * scale,
    # y = LINE_PROJECTION_OFFSET * scale.
    sample_offset = -(LEFT_M + PIXEL_M / 2) / PIXEL_M
    line_offset = (TOP_M - PIXEL_M / 2) / PIXEL_M
    label = folder / "LDEM_TEST.LBL"
    label.write_text(
        "\r\n".join([
            'PDS_VERSION_ID = "PDS3"',
            'DATA_SET_ID = "LRO-L-LOLA-4-GDR-V1.0"',
            'PRODUCT_ID = "LDEM_TEST"',
            "TARGET_NAME = MOON",
            "RECORD_TYPE = FIXED_LENGTH",
            f"RECORD_BYTES = {COLS * 2}",
            f"FILE_RECORDS = {ROWS}",
            '^IMAGE = "LDEM_TEST.IMG"',
            "OBJECT = IMAGE",
            "  NAME = HEIGHT",
            f"  LINES = {ROWS}",
            f"  LINE_SAMPLES = {COLS}",
            "  SAMPLE_TYPE = LSB_INTEGER",
            "  SAMPLE_BITS = 16",
            "  UNIT = METER",
            "  SCALING_FACTOR = 0.5",
            f"  OFFSET = {LOLA_OFFSET_M:.1f}",
            f"  MISSING_CONSTANT = {LOLA_MISSING}",
            "END_OBJECT = IMAGE",
            "OBJECT = IMAGE_MAP_PROJECTION",
            '  MAP_PROJECTION_TYPE = "POLAR STEREOGRAPHIC"',
            "  A_AXIS_RADIUS = 1737.4 <KM>",
            "  B_AXIS_RADIUS = 1737.4 <KM>",
            "  C_AXIS_RADIUS = 1737.4 <KM>",
            '  POSITIVE_LONGITUDE_DIRECTION = "EAST"',
            "  CENTER_LATITUDE = -90.0 <DEG>",
            "  CENTER_LONGITUDE = 0.0 <DEG>",
            "  LINE_FIRST_PIXEL = 1",
            f"  LINE_LAST_PIXEL = {ROWS}",
            "  SAMPLE_FIRST_PIXEL = 1",
            f"  SAMPLE_LAST_PIXEL = {COLS}",
            "  MAP_PROJECTION_ROTATION = 0.0",
            f"  MAP_SCALE = {PIXEL_M / 1000:.3f} <KM/PIXEL>",
            f"  LINE_PROJECTION_OFFSET = {line_offset:.1f} <PIXEL>",
            f"  SAMPLE_PROJECTION_OFFSET = {sample_offset:.1f} <PIXEL>",
            '  COORDINATE_SYSTEM_TYPE = "BODY-FIXED ROTATING"',
            '  COORDINATE_SYSTEM_NAME = "MEAN EARTH/POLAR AXIS OF DE421"',
            "END_OBJECT = IMAGE_MAP_PROJECTION",
            "END",
            "",
        ])
    )  # fmt: skip
    return label


def test_a_lola_style_pds3_dem_reads_as_the_same_ground_on_the_moons_sphere(files, tmp_path):
    label = _write_lola_pds3(tmp_path, _surface())
    with rasterio.open(label) as dataset:
        assert dataset.driver == "PDS"
        assert tuple(dataset.transform)[:6] == (PIXEL_M, 0.0, LEFT_M, 0.0, -PIXEL_M, TOP_M)
    reference = terrain_from_geotiff(files["reference"], **SWATH)
    terrain = terrain_from_geotiff(label, **SWATH)
    # Radii, not heights: the reference's heights plus the sphere's radius, exactly.
    assert np.array_equal(
        terrain.elevation.values, reference.elevation.values + LOLA_OFFSET_M, equal_nan=True
    )
    assert np.isnan(terrain.elevation.values).sum() == np.isnan(reference.elevation.values).sum()
    assert np.array_equal(terrain.grid_xy_m, reference.grid_xy_m)
    assert np.array_equal(terrain.origin_world_m, reference.origin_world_m)
    assert terrain.gravity_m_s2 == 1.62 and terrain.projection.semi_major_axis_m == 1_737_400.0
    # A swath at a latitude and longitude, through PROJ, on the label's own sphere.
    lon, lat = rasterio.warp.transform(MOON, MOON_LON_LAT, [LEFT_M + 555.0], [TOP_M - 455.0])
    centred = terrain_from_geotiff(label, dem_center_lat_lon=f"{lat[0]!r},{lon[0]!r}", **SWATH)
    assert np.allclose(centred.origin_world_m, (LEFT_M + 555.0, TOP_M - 455.0), atol=1e-6)


def test_a_grid_run_on_a_lola_style_pds3_dem_plans_as_on_the_geotiff(files, tmp_path):
    label = _write_lola_pds3(tmp_path, _surface())
    # The same heights as radii in a GeoTIFF: the run must not care which file held them.
    shifted = tmp_path / "radii.tif"
    heights = _surface()
    with rasterio.open(files["reference"]) as source:
        profile = source.profile
    with rasterio.open(shifted, "w", **profile) as dataset:
        dataset.write(np.where(np.isnan(heights), -9999.0, heights + LOLA_OFFSET_M).astype(np.float64).astype(
            profile["dtype"]), 1)  # fmt: skip
    pds3 = _grid_run(label, tmp_path / "pds3")
    geotiff = _grid_run(shifted, tmp_path / "geotiff")
    assert [s["cell"] for s in pds3["samples"]] == [s["cell"] for s in geotiff["samples"]]
    assert pds3["projection"]["semi_major_axis_m"] == 1_737_400.0


def _assert_same_terrain(terrain, reference) -> None:
    assert np.array_equal(terrain.elevation.values, reference.elevation.values, equal_nan=True)
    for attribute in ("x0_m", "y0_m", "dx_m", "dy_m"):
        assert getattr(terrain.elevation, attribute) == getattr(reference.elevation, attribute)
    assert np.array_equal(terrain.truth, reference.truth)
    assert np.array_equal(terrain.grid_xy_m, reference.grid_xy_m)
    assert np.array_equal(terrain.origin_world_m, reference.origin_world_m)
    assert terrain.gravity_m_s2 == reference.gravity_m_s2 == 1.62  # the CRS says: the Moon


@pytest.mark.parametrize("variant", [v[0] for v in VARIANTS])
def test_every_variant_reads_as_the_uncompressed_terrain_bit_for_bit(files, variant):
    reference = terrain_from_geotiff(files["reference"], **SWATH)
    terrain = terrain_from_geotiff(files[variant], **SWATH)
    _assert_same_terrain(terrain, reference)
    assert terrain.projection.same_definition(MOON_SOUTH_POLAR_STEREOGRAPHIC)
    assert terrain.projection.authority_code == "IAU_2015:30135"
    assert np.isnan(read_geotiff(files[variant]).values).sum() == 3


#: metrics.json fields that name the file or time the run, so differ between equal runs.
NOT_COMPARED = {"terrain", "terrain_options", "wall_seconds", "fit_seconds", "predict_seconds", "numerics"}


def _grid_run(path: Path, out: Path, *more: str) -> dict:
    """metrics.json of a run on the DEM at ``path`` (12 grid samples, or as ``more`` says),
    less what names the file or times the run."""
    status = main(["run", "--dem", str(path), "--swath-m", "600", "--spacing-m", "50", "--mode", "grid",
                   "--samples", "12", "--quiet", "--no-render", "--out", str(out), *more])  # fmt: skip
    assert status == 0
    document = json.loads((out / "metrics.json").read_text())
    return _without_timings({k: v for k, v in document.items() if k not in NOT_COMPARED})


#: The runs each variant is held to: a grid run of 12 samples and a physics run of 3.
RUN_MODES = {"grid": (), "physics": ("--mode", "physics", "--seed-samples", "2", "--samples", "3")}


@pytest.fixture(scope="module")
def reference_runs(files, tmp_path_factory) -> dict:
    """The uncompressed file's run in each of `RUN_MODES`, made when a test first asks."""

    class Runs(dict):
        def __missing__(self, mode: str) -> dict:
            self[mode] = _grid_run(
                files["reference"], tmp_path_factory.mktemp(f"reference-{mode}"), *RUN_MODES[mode]
            )
            return self[mode]

    return Runs()


@pytest.mark.parametrize("mode", list(RUN_MODES))
@pytest.mark.parametrize("variant", [v[0] for v in VARIANTS])
def test_a_run_on_each_variant_matches_the_uncompressed_ones(files, reference_runs, tmp_path, variant, mode):
    document = _grid_run(files[variant], tmp_path, *RUN_MODES[mode])
    assert document["projection"]["authority_code"] == "IAU_2015:30135"
    assert document["mode"] == mode and len(document["samples"]) == (12 if mode == "grid" else 3)
    if mode == "physics":
        assert document["physical_distance_m"][-1] > 0  # the rover drove on the DEM
    assert document == reference_runs[mode]


def _without_timings(value):
    """``value`` with every wall-clock field (``wall_s``, ``*_wall_s``) left out."""
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if not k.endswith("wall_s")}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


# ---------------------------------------------------------------------------------------
# The body from the CRS
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("crs", "body"),
    [
        ("IAU_2015:30135", "moon"),
        ("IAU_2015:49900", "mars"),  # Mars (2015) - Sphere / Ocentric
        ("EPSG:32633", "earth"),
        ("+proj=eqc +R=3396190 +units=m", "mars"),  # an unnamed sphere the size of Mars
        ("+proj=stere +lat_0=-90 +R=1737151.4 +units=m", "moon"),  # LOLA's older sphere
        ("+proj=eqc +R=2439400 +units=m", None),  # Mercury: not a body the simulator knows
    ],
)
def test_the_body_comes_from_the_crs(crs, body):
    assert body_of_crs(rasterio.crs.CRS.from_string(crs).to_wkt()) == body


def test_a_mars_dem_gets_mars_gravity_and_body_overrides(tmp_path):
    path = tmp_path / "mars.tif"
    transform = _north_up(0.0, 1000.0, 10.0, 10.0)
    with rasterio.open(path, "w", driver="GTiff", width=60, height=60, count=1, dtype="float32",
                       crs="IAU_2015:49910", transform=transform) as dataset:  # fmt: skip
        dataset.write(np.fromfunction(lambda r, c: r + c, (60, 60), dtype=np.float32), 1)
    assert terrain_from_geotiff(path, swath_m=300.0, spacing_m=50.0).gravity_m_s2 == 3.71
    assert terrain_from_geotiff(path, swath_m=300.0, spacing_m=50.0, body="moon").gravity_m_s2 == 1.62
    out = tmp_path / "run"
    assert main(["run", "--dem", str(path), "--swath-m", "300", "--spacing-m", "50", "--mode", "grid",
                 "--seed-samples", "2", "--samples", "4", "--quiet", "--no-render", "--out", str(out)]) == 0  # fmt: skip


# ---------------------------------------------------------------------------------------
# A swath from a large map
# ---------------------------------------------------------------------------------------


def test_a_swath_at_a_map_point_reads_only_its_window_and_matches_the_whole_read(files, monkeypatch):
    from terrains import rasters

    centre = (LEFT_M + 555.0, TOP_M - 455.0)
    windows = []
    original = rasters.read_window

    def spy(dataset, info, path, *, band, window):
        windows.append(window)
        return original(dataset, info, path, band=band, window=window)

    monkeypatch.setattr("terrains.geotiff.read_window", spy)
    windowed = terrain_from_geotiff(
        files["tiled"], dem_center_xy_m=f"{centre[0]},{centre[1]}", swath_m=300.0, spacing_m=50.0
    )
    _, _, rows, cols = windows[-1]
    assert rows * cols < ROWS * COLS / 3  # a window, not the file
    assert tuple(windowed.origin_world_m) == centre
    # The same swath cut from the whole raster: the same cells, heights and field.
    whole = Raster(
        read_geotiff(files["tiled"]).values, LEFT_M + 5.0, TOP_M - PIXEL_M * (ROWS - 0.5), 10.0, 10.0
    )
    heights = whole.sample(windowed.grid_xy_m + np.array(centre))
    assert np.array_equal(heights, windowed.height_at(windowed.grid_xy_m))
    assert windowed.grid_shape == (7, 7)


def _science_in_the_dems_crs(
    path: Path, *, pixel_m: float, left: float, top: float, shape: tuple[int, int]
) -> None:
    rows, cols = shape
    field = np.add.outer(np.arange(rows) * 0.3, np.sin(np.arange(cols) / 5.0)).astype(np.float32)
    field[2, 3] = -9999.0
    with rasterio.open(path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float32", crs=MOON,
                       transform=_north_up(left, top, pixel_m, pixel_m), nodata=-9999.0) as dataset:  # fmt: skip
        dataset.write(field, 1)


def _terrains_equal(a, b) -> bool:
    return (
        np.array_equal(a.elevation.values, b.elevation.values, equal_nan=True)
        and (a.elevation.x0_m, a.elevation.y0_m) == (b.elevation.x0_m, b.elevation.y0_m)
        and np.array_equal(a.truth, b.truth, equal_nan=True)
        and np.array_equal(a.grid_xy_m, b.grid_xy_m)
        and np.array_equal(a.origin_world_m, b.origin_world_m)
    )


@pytest.mark.parametrize("variant", ["reference", "cog", "isis3", "pds4", "striped"])
@pytest.mark.parametrize("science", [False, True])
@pytest.mark.parametrize("options", [{"spacing_m": 30.0}, SWATH])
def test_a_dem_too_large_to_hold_is_centred_block_by_block_as_the_whole_read_centres_it(
    files, tmp_path, monkeypatch, variant, science, options
):
    import terrains.geotiff as geotiff

    science_path = None
    if science:  # another grid in the DEM's CRS: 25 m pixels over the DEM's south-east part
        science_path = tmp_path / "science.tif"
        _science_in_the_dems_crs(
            science_path, pixel_m=25.0, left=LEFT_M + 200.0, top=TOP_M - 100.0, shape=(30, 36)
        )
    whole = terrain_from_geotiff(files[variant], science_path, **options)
    passes = []
    original = geotiff._paper_centre_by_blocks
    monkeypatch.setattr(geotiff, "WHOLE_READ_MAX_BYTES", 0)
    monkeypatch.setattr(geotiff, "CENTRE_BLOCK_BYTES", 8 * COLS * 7)  # 7 rows a block: 13 blocks
    monkeypatch.setattr(
        geotiff, "_paper_centre_by_blocks", lambda *a, **k: passes.append(1) or original(*a, **k)
    )
    windows = []
    read = geotiff.read_window
    monkeypatch.setattr(geotiff, "read_window", lambda *a, **k: windows.append(k["window"]) or read(*a, **k))
    blocks = terrain_from_geotiff(files[variant], science_path, **options)
    assert passes == [1]
    assert _terrains_equal(blocks, whole)
    # The centre's pass read the DEM in blocks of whole file blocks (7 rows or fewer), then
    # the swath's window.
    with rasterio.open(files[variant]) as dataset:
        file_block_rows = dataset.block_shapes[0][0]
    block_rows = file_block_rows * max(1, 7 // file_block_rows) if file_block_rows <= 14 else 7
    expected = [block_rows] * (ROWS // block_rows) + ([ROWS % block_rows] if ROWS % block_rows else [])
    assert [rows for _, _, rows, _ in windows[: len(expected)]] == expected
    assert len(expected) > 1


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(gaps=st.lists(st.tuples(st.integers(0, ROWS - 1), st.integers(0, COLS - 1)), max_size=400),
       block_rows=st.integers(2, 40))  # fmt: skip
def test_the_block_by_block_centre_is_the_whole_rasters_bit_for_bit(tmp_path, monkeypatch, gaps, block_rows):
    import terrains.geotiff as geotiff
    from terrains.base import swath_centre_m

    heights = _surface()
    for row, col in gaps:
        heights[row, col] = np.nan
    path = tmp_path / "gaps.tif"
    _write(path, heights, "float32", "GTiff", {"compress": "deflate"})
    raster = read_geotiff(path)
    monkeypatch.setattr(geotiff, "CENTRE_BLOCK_BYTES", 8 * COLS * block_rows)
    labels = ("DEM", "DEM")
    assert geotiff._paper_centre_by_blocks(
        path, geotiff._header(path)[0], None, scale=None, offset=None, nodata=None, labels=labels
    ) == swath_centre_m(raster, raster, labels=labels)


def test_a_swath_at_a_latitude_and_longitude_lands_where_proj_puts_it(files):
    # The DEM's middle, as latitude and longitude on the Moon's sphere (PROJ, inverse).
    middle = (LEFT_M + COLS * PIXEL_M / 2, TOP_M - ROWS * PIXEL_M / 2)
    crs = rasterio.crs.CRS.from_string(MOON)
    lon, lat = rasterio.warp.transform(crs, "+proj=longlat +R=1737400 +no_defs", [middle[0]], [middle[1]])
    terrain = terrain_from_geotiff(files["cog"], dem_center_lat_lon=f"{lat[0]!r},{lon[0]!r}", **SWATH)
    assert np.allclose(terrain.origin_world_m, middle, atol=1e-6)
    assert map_xy_m_of_lon_lat(crs, lon[0], lat[0]) == pytest.approx(middle, abs=1e-6)
    # The same, cross-checked by the spherical formula the crater generator is placed by.
    from terrains.lunar import south_polar_stereographic_xy_m

    x, y = south_polar_stereographic_xy_m(lat[0], lon[0])
    assert (float(x), float(y)) == pytest.approx(middle, abs=1e-6)


@pytest.mark.parametrize(
    ("options", "fragment"),
    [
        ({"dem_center_xy_m": "0,0"}, "outside the map"),
        ({"dem_center_lat_lon": "-80,45"}, "outside the map"),
        ({"dem_center_lat_lon": "north,45"}, "LAT,LON"),
        ({"dem_center_lat_lon": "-95,45"}, "[-90, 90]"),
        ({"dem_center_xy_m": "1,2,3"}, "X,Y"),
        ({"dem_center_xy_m": "55000,54000", "dem_center_lat_lon": "-87,45"}, "not both"),
    ],
)
def test_bad_swath_centres_are_one_line_naming_the_problem(files, options, fragment):
    with pytest.raises(TerrainError) as error:
        terrain_from_geotiff(files["cog"], **SWATH, **options)
    assert fragment in str(error.value) and "\n" not in str(error.value)


def test_a_swath_centre_on_the_command_line_and_bad_input_exits_2_writing_nothing(files, tmp_path, capsys):
    out = tmp_path / "run"
    centre = f"{LEFT_M + 555.0},{TOP_M - 455.0}"
    assert main(["run", "--dem", str(files["pds4"]), "--dem-center-xy-m", centre, "--swath-m", "600",
                 "--spacing-m", "50", "--mode", "grid", "--seed-samples", "2", "--samples", "4", "--quiet", "--no-render",
                 "--out", str(out)]) == 0  # fmt: skip
    document = json.loads((out / "metrics.json").read_text())
    assert document["projection"]["authority_code"] == "IAU_2015:30135"
    # The same point as a latitude and longitude (a negative latitude needs the = form).
    lon, lat = rasterio.warp.transform(MOON, MOON_LON_LAT, [LEFT_M + 555.0], [TOP_M - 455.0])
    by_lat_lon = tmp_path / "by-lat-lon"
    assert main(["run", "--dem", str(files["pds4"]), f"--dem-center-lat-lon={lat[0]!r},{lon[0]!r}",
                 "--swath-m", "600", "--spacing-m", "50", "--mode", "grid", "--seed-samples", "2",
                 "--samples", "4", "--quiet", "--no-render", "--out", str(by_lat_lon)]) == 0  # fmt: skip
    again = json.loads((by_lat_lon / "metrics.json").read_text())
    assert [s["planned_xy"] for s in again["samples"]] == [s["planned_xy"] for s in document["samples"]]
    bad = tmp_path / "bad"
    capsys.readouterr()
    assert main(["run", "--dem", str(files["pds4"]), "--dem-center-xy-m", "0,0", "--swath-m", "600",
                 "--spacing-m", "50", "--mode", "grid", "--quiet", "--no-render", "--out", str(bad)]) == 2  # fmt: skip
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and "pds4.xml" in lines[0] and "outside the map" in lines[0], lines
    assert not bad.exists() or not any(bad.iterdir())


def _campaign_file(folder: Path, terrains: str) -> Path:
    path = folder / "dem-campaign.toml"
    path.write_text(f"mode = 'grid'\nsamples = 4\nseed_samples = 2\nrender = false\nmodels = ['gp']\n"
                    f"seeds = [0]\nterrains = {terrains}\n[[strategies]]\nname = 'snake'\n")  # fmt: skip
    return path


def test_a_campaign_runs_a_dem_swath_at_a_latitude_and_longitude_as_the_command_line_does(files, tmp_path):
    from rover_sim.runs.campaign.spec import load_campaign

    folder = tmp_path / "study"
    folder.mkdir()
    (folder / "polar.tif").write_bytes(files["cog"].read_bytes())
    lon, lat = rasterio.warp.transform(MOON, MOON_LON_LAT, [LEFT_M + 555.0], [TOP_M - 455.0])
    path = _campaign_file(
        folder,
        f"[{{ dem = 'polar.tif', swath_m = 600, spacing_m = 50, dem_center_lat_lon = [{lat[0]!r}, {lon[0]!r}] }}, "
        f"{{ dem = 'polar.tif', label = 'by-xy', swath_m = 600, spacing_m = 50, "
        f"dem_center_xy_m = '{LEFT_M + 555.0!r},{TOP_M - 455.0!r}' }}]",
    )
    trials = {trial.environment: trial for trial in load_campaign(path)}
    assert sorted(trials) == ["by-xy", "polar"]  # the label defaults to the file's stem
    config = trials["polar"].config
    assert config.dem == str(folder / "polar.tif")  # relative to the campaign file
    assert config.dem_center_lat_lon == f"{lat[0]!r},{lon[0]!r}"
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    single = tmp_path / "single"
    assert main(["run", "--dem", str(files["cog"]), f"--dem-center-lat-lon={lat[0]!r},{lon[0]!r}",
                 "--swath-m", "600", "--spacing-m", "50", "--mode", "grid", "--seed-samples", "2",
                 "--samples", "4", "--strategy", "snake", "--quiet", "--no-render", "--out", str(single)]) == 0  # fmt: skip
    expected = json.loads((single / "metrics.json").read_text())["samples"]
    by_lat_lon, by_xy = (
        json.loads((out / "trials" / trials[environment].id / "metrics.json").read_text())["samples"]
        for environment in ("polar", "by-xy")
    )
    assert by_lat_lon == expected
    # The map point is the latitude and longitude's to PROJ's round trip (1e-9 m here).
    assert [(s["cell"], s["planned_xy"]) for s in by_xy] == [(s["cell"], s["planned_xy"]) for s in expected]
    assert [s["value"] for s in by_xy] == pytest.approx([s["value"] for s in expected], abs=1e-6)


@pytest.mark.parametrize(
    ("terrains", "fragment"),
    [
        ("[{ dem = 'polar.tif', name = 'parabola' }]", "a dem or a name, not both"),
        ("[{ name = 'parabola', swath_m = 600 }]", "'swath_m' belongs to a DEM's entry"),
        ("[{ dem = 'polar.tif', dem_center_lat_lon = [-87, 45, 3] }]", "must be two numbers"),
        ("[{ dem = 'polar.tif', swath_m = 'wide' }]", "'swath_m' must be a number, got 'wide'"),
        ("[{ dem = 'missing.tif' }]", "missing.tif"),
        ("[{ dem = 'polar.tif', dem_center_xy_m = '0,0' }]", "outside the map"),
    ],
)
def test_bad_dem_entries_in_a_campaign_are_one_line_errors(files, tmp_path, terrains, fragment):
    from rover_sim.errors import UserError
    from rover_sim.runs.campaign.spec import load_campaign

    (tmp_path / "polar.tif").write_bytes(files["cog"].read_bytes())
    with pytest.raises(UserError) as error:
        load_campaign(_campaign_file(tmp_path, terrains))
    assert fragment in str(error.value) and "\n" not in str(error.value)


# ---------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")  # the PNG written has none
def test_an_unsupported_driver_is_one_line_naming_it(tmp_path):
    path = tmp_path / "dem.png"
    with rasterio.open(path, "w", driver="PNG", width=8, height=8, count=1, dtype="uint8") as dataset:
        dataset.write(np.ones((8, 8), dtype=np.uint8), 1)
    with pytest.raises(TerrainError, match="dem.png is a PNG raster"):
        read_geotiff(path)


@pytest.mark.parametrize("variant", ["cog", "isis3", "zstd-predictor3"])
def test_truncated_variants_are_one_line_naming_the_file(files, tmp_path, variant):
    data = files[variant].read_bytes()
    cut = tmp_path / f"cut{files[variant].suffix}"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(TerrainError) as error:
        terrain_from_geotiff(cut, **SWATH)
    assert cut.name in str(error.value) and "\n" not in str(error.value)


def test_isis3_and_pds4_projections_read_as_the_moons(files):
    assert read_projection(files["pds4"]) == MOON_SOUTH_POLAR_STEREOGRAPHIC
    assert read_projection(files["isis3"]) == MOON_SOUTH_POLAR_STEREOGRAPHIC


def test_a_crs_in_degrees_or_unknown_to_proj_is_refused_with_one_line(tmp_path):
    from terrains.base import Projection

    lonlat = tmp_path / "lonlat.tif"
    transform = _north_up(40.0, -85.0, 0.01, 0.01)
    with rasterio.open(lonlat, "w", driver="GTiff", width=20, height=20, count=1, dtype="float32",
                       crs="IAU_2015:30100", transform=transform) as dataset:  # fmt: skip
        dataset.write(np.ones((20, 20), dtype=np.float32), 1)
    with pytest.raises(TerrainError, match="lonlat.tif is in geographic coordinates"):
        read_geotiff(lonlat)
    # An EPSG code no register holds: metres still drive, but no latitude can be placed.
    unknown = tmp_path / "unknown.tif"
    write_geotiff(
        unknown, Raster(np.zeros((40, 40)), 0.0, 0.0, 10.0, 10.0), projection=Projection("x", epsg=32000)
    )
    assert terrain_from_geotiff(unknown, swath_m=200.0, spacing_m=50.0).projection.epsg == 32000
    with pytest.raises(TerrainError) as error:
        terrain_from_geotiff(unknown, swath_m=200.0, spacing_m=50.0, dem_center_lat_lon="-89,0")
    assert "unknown.tif" in str(error.value) and "\n" not in str(error.value)


# ---------------------------------------------------------------------------------------
# A science map in another CRS
# ---------------------------------------------------------------------------------------

MOON_LON_LAT = "+proj=longlat +R=1737400 +no_defs"  # IAU_2015:30100's sphere, degrees


def _lon_lat_science(path: Path, *, west: float, north: float, crs: str = MOON_LON_LAT) -> None:
    """A science map in longitude and latitude, 0.005 deg pixels: the field is
    latitude + 0.1 longitude (degrees), linear, so a bilinear warp keeps it to rounding."""
    cols, rows = 400, 60
    lon = west + 0.005 * (np.arange(cols) + 0.5)
    lat = north - 0.005 * (np.arange(rows) + 0.5)
    field = (lat[:, None] + 0.1 * lon[None, :]).astype(np.float64)
    transform = _north_up(west, north, 0.005, 0.005)
    with rasterio.open(path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float64",
                       crs=crs, transform=transform, nodata=-9999.0) as dataset:  # fmt: skip
        dataset.write(field, 1)


def test_a_science_map_in_degrees_is_warped_bilinearly_onto_the_dems_crs(files, tmp_path):
    science = tmp_path / "lamp_lonlat.tif"
    _lon_lat_science(science, west=44.0, north=-87.25)
    terrain = terrain_from_geotiff(files["reference"], science, **SWATH)
    assert terrain.projection == MOON_SOUTH_POLAR_STEREOGRAPHIC  # the DEM's
    world = terrain.grid_xy_m + terrain.origin_world_m
    lon, lat = rasterio.warp.transform(MOON, MOON_LON_LAT, world[:, 0], world[:, 1])
    expected = np.asarray(lat) + 0.1 * np.asarray(lon)
    # GDAL's warper approximates the transform to 1/8 pixel (0.0006 deg of a field
    # whose gradient is about 1 per degree); bilinear is exact on a linear field.
    assert np.max(np.abs(terrain.truth - expected)) < 1e-3
    assert terrain.num_cells == 169  # the map covers the swath: every cell has a value
    assert not list(tmp_path.glob("*.aux.xml"))


def test_a_science_map_elsewhere_or_on_another_body_is_one_line(files, tmp_path):
    far = tmp_path / "far.tif"
    _lon_lat_science(far, west=-120.0, north=-80.0)
    with pytest.raises(TerrainError, match="do not overlap"):
        terrain_from_geotiff(files["reference"], far, **SWATH)
    mars = tmp_path / "mars.tif"
    _lon_lat_science(mars, west=44.0, north=-87.25, crs="IAU_2015:49900")
    with pytest.raises(TerrainError) as error:
        terrain_from_geotiff(files["reference"], mars, **SWATH)
    message = str(error.value)
    assert "mars.tif maps Mars and the DEM maps Moon" in message and "\n" not in message


# ---------------------------------------------------------------------------------------
# Exports
# ---------------------------------------------------------------------------------------


def test_terrain_export_is_a_cog_that_gdal_reads_with_its_crs_and_that_round_trips(tmp_path):
    from rasterio.crs import CRS

    from terrains.lunar import lunar_3km

    assert main(["terrain", "export", "lunar-3km", "--out", str(tmp_path)]) == 0
    dem, science = tmp_path / "lunar-3km_dem.tif", tmp_path / "lunar-3km_science.tif"
    for path in (dem, science):
        with rasterio.open(path) as dataset:
            # GDAL's own verdict on the layout: tiled, compressed, overviews first-class.
            assert dataset.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
            assert dataset.profile["tiled"] and dataset.compression.name == "deflate"
            if max(dataset.shape) > 512:  # above one tile, GDAL adds overviews (the DEM: 801 x 801)
                assert dataset.overviews(1)
            transform = rasterio.warp.transform(dataset.crs, CRS.from_user_input(MOON), [1.0], [2.0])
            assert np.allclose(transform, ([1.0], [2.0]), atol=1e-6)  # the Moon's south polar stereographic
        assert body_of_crs(dataset.crs.to_wkt()) == "moon"
        assert read_projection(path) == MOON_SOUTH_POLAR_STEREOGRAPHIC
    generated = lunar_3km()
    back = terrain_from_geotiff(dem, science, swath_m=3000.0, spacing_m=250.0)
    assert np.array_equal(back.grid_xy_m, generated.grid_xy_m)
    assert np.allclose(back.truth, generated.truth, rtol=1e-6, atol=0)
    assert np.max(np.abs(back.elevation.values - generated.elevation.values)) <= 0.25 + 1e-9
    assert back.gravity_m_s2 == generated.gravity_m_s2


def test_a_cog_of_a_user_defined_projection_keeps_its_crs_for_gdal(tmp_path):
    mars = MARS_NORTH_POLAR
    path = tmp_path / "mars.tif"
    raster = Raster(np.arange(30 * 40, dtype=np.float64).reshape(30, 40), 5.0, 5.0, 10.0, 10.0)
    write_geotiff(path, raster, projection=mars, cog=True)
    with rasterio.open(path) as dataset:
        assert dataset.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        definition = dataset.crs.to_dict()
    assert (definition["proj"], definition["lat_0"], definition["R"]) == ("stere", 90, 3_396_190)
    assert np.array_equal(read_geotiff(path).values, raster.values)
    assert terrain_from_geotiff(path, swath_m=100.0, spacing_m=25.0).gravity_m_s2 == 3.71
    assert [p.name for p in tmp_path.iterdir()] == ["mars.tif"]  # no temporary left behind


def test_gdal_masks_beyond_nodata_are_gaps_isis3_special_pixels_and_internal_masks(tmp_path):
    transform = _north_up(LEFT_M, TOP_M, PIXEL_M, PIXEL_M)
    data = np.full((20, 20), 100, dtype=np.int16)
    # ISIS3's 16-bit special pixels: NULL -32768, LRS -32767, LIS -32766, HIS -32765,
    # HRS -32764 (ISIS's SpecialPixel definitions); GDAL's nodata is only NULL.
    data[1, 1:6] = [-32768, -32767, -32766, -32765, -32764]
    cube = tmp_path / "specials.cub"
    with rasterio.open(cube, "w", driver="ISIS3", width=20, height=20, count=1, dtype="int16", crs=MOON,
                       transform=transform, nodata=-32768) as dataset:  # fmt: skip
        dataset.write(data, 1)
    values = read_geotiff(cube).values[::-1]  # north row first again
    assert np.isnan(values[1, 1:6]).all() and np.isnan(values).sum() == 5

    masked = tmp_path / "masked.tif"
    with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(
        masked, "w", driver="GTiff", width=20, height=20, count=1, dtype="int16", crs=MOON,
        transform=transform,
    ) as dataset:  # fmt: skip
        dataset.write(np.full((20, 20), 100, dtype=np.int16), 1)
        mask = np.full((20, 20), 255, dtype=np.uint8)
        mask[3, 4] = mask[10, 11] = 0
        dataset.write_mask(mask)
    values = read_geotiff(masked).values[::-1]
    assert np.isnan(values[3, 4]) and np.isnan(values[10, 11]) and np.isnan(values).sum() == 2
    assert [p.name for p in sorted(tmp_path.iterdir())] == ["masked.tif", "specials.cub"]


def test_a_gdal_complex_integer_raster_is_refused_by_type(tmp_path):
    path = tmp_path / "cint16.tif"
    transform = _north_up(LEFT_M, TOP_M, PIXEL_M, PIXEL_M)
    with rasterio.open(path, "w", driver="GTiff", width=8, height=8, count=1, dtype="complex_int16",
                       crs=MOON, transform=transform) as dataset:  # fmt: skip
        dataset.write(np.ones((8, 8), dtype=np.complex64), 1)
    with pytest.raises(TerrainError, match="cint16.tif holds complex_int16 samples"):
        read_geotiff(path)


@pytest.fixture(scope="module")
def planetary_bytes(files) -> dict[str, bytes]:
    return {name: files[name].read_bytes() for name in ("isis3", "cog")}


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    name=st.sampled_from(["isis3", "cog"]),
    edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=12),
    cut=st.one_of(st.none(), st.integers(0, 10**6)),
)
def test_mutated_cubes_and_cogs_load_or_are_one_line_user_errors(
    tmp_path_factory, planetary_bytes, name, edits, cut
):
    data = bytearray(planetary_bytes[name])
    for position, value in edits:
        data[position % len(data)] = value
    if cut is not None:
        data = data[: cut % (len(data) + 1)]
    path = tmp_path_factory.mktemp("fuzz") / f"mutated-{name}"
    path.write_bytes(bytes(data))
    try:
        terrain_from_geotiff(path, **SWATH)
    except TerrainError as error:
        assert "\n" not in str(error) and path.name in str(error)


def test_a_mutated_pds4_label_loads_or_is_one_line(files, tmp_path):
    label = files["pds4"].read_text()
    for i, (old, new) in enumerate(
        [("<", ""), ("Pixel_Scale", "Pixel"), ("Float", "Bogus"), ("metre", "furlong")]
    ):
        folder = tmp_path / str(i)
        folder.mkdir()
        (folder / files["pds4"].name).write_text(label.replace(old, new, 3))
        data_file = files["pds4"].with_suffix(".img")
        (folder / data_file.name).write_bytes(data_file.read_bytes())
        try:
            terrain_from_geotiff(folder / files["pds4"].name, **SWATH)
        except TerrainError as error:
            assert "\n" not in str(error) and "pds4.xml" in str(error)


def test_the_pages_of_a_multi_page_tiff_are_its_bands(tmp_path):
    import tifffile

    directory = (1, 1, 0, 2, 1024, 0, 1, 1, 1025, 0, 1, 1)
    tags = [
        (34735, "H", len(directory), directory, True),
        (33550, "d", 3, (10.0, 10.0, 0.0), True),
        (33922, "d", 6, (0, 0, 0, 1000.0, 2000.0, 0), True),
    ]
    path = tmp_path / "pages.tif"
    with tifffile.TiffWriter(path) as writer:
        for band in range(3):
            writer.write(np.full((5, 6), float(band), np.float32), photometric="minisblack", metadata=None,
                         extratags=tags)  # fmt: skip
    for band in range(3):
        raster = read_geotiff(path, band=band)
        assert np.all(raster.values == band) and raster.x0_m == 1005.0
    with pytest.raises(TerrainError, match="band 3 does not exist"):
        read_geotiff(path, band=3)
