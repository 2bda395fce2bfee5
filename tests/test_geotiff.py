"""GeoTIFF reading and writing, and terrains built from GeoTIFF files."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile

from terrains import geotiff
from terrains.base import Raster, TerrainError
from terrains.geotiff import read_geotiff, terrain_from_geotiff, write_geotiff
from terrains.lunar import lunar_3km, write_crater_geotiffs


def _raster(rows: int = 12, cols: int = 17, *, seed: int = 0, gaps: bool = True) -> Raster:
    rng = np.random.default_rng(seed)
    values = rng.uniform(-40.0, 60.0, (rows, cols))
    if gaps:
        values[2, 3] = values[rows - 1, 0] = values[0, cols - 1] = np.nan
    # Binary-exact coordinates, so node positions must come back bit for bit.
    return Raster(values, 1234.5, -500.0, 2.5, 4.0)


def _georeferenced(path, data, *, raster_type=1, transform=None, photometric="minisblack", planar=None):
    """Write a TIFF by hand with a pixel scale of 10 m and a tiepoint at (1000, 2000)."""
    directory = (1, 1, 0, 2, 1024, 0, 1, 1, 1025, 0, 1, raster_type)
    tags = [(34735, "H", len(directory), directory, True)]
    if transform is None:
        tags += [
            (33550, "d", 3, (10.0, 10.0, 0.0), True),
            (33922, "d", 6, (0, 0, 0, 1000.0, 2000.0, 0), True),
        ]
    else:
        tags += [(34264, "d", 16, transform, True)]
    tifffile.imwrite(path, data, photometric=photometric, planarconfig=planar, metadata=None, extratags=tags)


def _assert_only_terrain_error(call, *args, match=None, **kwargs) -> TerrainError:
    with pytest.raises(Exception) as error:
        call(*args, **kwargs)
    assert type(error.value) is TerrainError, f"{type(error.value).__name__}: {error.value}"
    if match is not None:
        assert match in str(error.value)
    return error.value


def test_float32_round_trip_keeps_nodes_values_and_gaps(tmp_path):
    raster = _raster()
    path = tmp_path / "float.tif"
    write_geotiff(path, raster, nodata=-9999.0)
    back = read_geotiff(path)
    assert back.shape == raster.shape
    assert (back.x0_m, back.y0_m, back.dx_m, back.dy_m) == (
        raster.x0_m,
        raster.y0_m,
        raster.dx_m,
        raster.dy_m,
    )
    assert np.array_equal(np.isnan(back.values), np.isnan(raster.values))
    assert np.allclose(back.values, raster.values.astype(np.float32), equal_nan=True, rtol=0, atol=0)


def test_file_is_north_up_and_pixel_is_area(tmp_path):
    raster = _raster(gaps=False)
    path = tmp_path / "orientation.tif"
    write_geotiff(path, raster, dtype="float64")
    with tifffile.TiffFile(path) as tif:
        page = tif.pages[0]
        stored = page.asarray()
        tiepoint = page.tags[33922].value
        pixel_scale = page.tags[33550].value
    assert np.array_equal(stored[0], raster.values[-1])  # file row 0 is the northern edge
    assert pixel_scale[:2] == (2.5, 4.0)
    # The tiepoint is the north-west corner of the north-west pixel.
    assert tiepoint[3] == raster.x0_m - 1.25
    assert tiepoint[4] == raster.extent_m[3] + 2.0


def test_int16_round_trip_with_scale_and_nodata(tmp_path):
    raster = _raster()
    tagged = tmp_path / "tagged.tif"
    write_geotiff(tagged, raster, dtype="int16", scale=0.5, nodata=32767)
    back = read_geotiff(tagged)  # the file's GDAL_METADATA and GDAL_NODATA suffice
    assert np.array_equal(np.isnan(back.values), np.isnan(raster.values))
    assert np.nanmax(np.abs(back.values - raster.values)) <= 0.25 + 1e-12
    assert back.extent_m == raster.extent_m

    # Like the original Shoemaker DEM: no scale tag, so the reader must be told.
    untagged = tmp_path / "untagged.tif"
    write_geotiff(untagged, raster, dtype="int16", scale=0.5, nodata=32767, scale_tags=False)
    raw = read_geotiff(untagged)
    assert np.nanmax(np.abs(raw.values - 2 * raster.values)) <= 0.5 + 1e-12
    told = read_geotiff(untagged, scale=0.5, nodata=32767)
    assert np.array_equal(told.values, back.values, equal_nan=True)
    # An explicit override wins over the file's tags.
    assert np.allclose(read_geotiff(tagged, scale=1.0).values, raw.values, equal_nan=True)


def test_offset_and_unsigned_types_round_trip(tmp_path):
    raster = _raster(gaps=False)
    path = tmp_path / "offset.tif"
    write_geotiff(path, raster, dtype="uint16", scale=0.01, offset=-50.0)
    back = read_geotiff(path)
    assert np.max(np.abs(back.values - raster.values)) <= 0.005 + 1e-9


def test_nodata_override_and_nan_nodata(tmp_path):
    raster = _raster()
    path = tmp_path / "nan.tif"
    write_geotiff(path, raster)  # float without nodata: gaps are stored as NaN
    assert np.array_equal(np.isnan(read_geotiff(path).values), np.isnan(raster.values))
    first = np.float32(raster.values[0, 0])
    masked = read_geotiff(path, nodata=float(first))
    assert np.isnan(masked.values[0, 0]) and np.isfinite(masked.values[0, 1])


def test_pixel_is_point_tiepoint_is_the_node(tmp_path):
    data = np.arange(12, dtype=np.float32).reshape(3, 4)
    area, point = tmp_path / "area.tif", tmp_path / "point.tif"
    _georeferenced(area, data, raster_type=1)
    _georeferenced(point, data, raster_type=2)
    a, p = read_geotiff(area), read_geotiff(point)
    assert (p.x0_m, p.extent_m[3]) == (1000.0, 2000.0)
    assert (a.x0_m, a.extent_m[3]) == (1005.0, 1995.0)
    assert np.array_equal(p.values[-1], data[0])  # flipped to south-first


def test_transformation_without_rotation_is_read_and_rotation_is_refused(tmp_path):
    data = np.ones((3, 4), dtype=np.float32)
    plain = tmp_path / "plain.tif"
    _georeferenced(plain, data, transform=(10.0, 0, 0, 1000.0, 0, -10.0, 0, 2000.0, 0, 0, 0, 0, 0, 0, 0, 1))
    assert read_geotiff(plain).x0_m == 1005.0
    rotated = tmp_path / "rotated.tif"
    _georeferenced(
        rotated, data, transform=(10.0, 1.0, 0, 1000.0, 1.0, -10.0, 0, 2000.0, 0, 0, 0, 0, 0, 0, 0, 1)
    )
    _assert_only_terrain_error(read_geotiff, rotated, match="rotated")


def test_multi_band_files_take_the_requested_band(tmp_path):
    bands = np.stack([np.full((5, 6), float(b), dtype=np.float32) for b in range(3)])
    planar = tmp_path / "planar.tif"
    _georeferenced(planar, bands, planar="separate")
    contig = tmp_path / "contig.tif"
    _georeferenced(contig, np.moveaxis(bands, 0, -1), planar="contig")
    for path in (planar, contig):
        assert np.all(read_geotiff(path, band=2).values == 2.0)
        assert np.all(read_geotiff(path).values == 0.0)
        _assert_only_terrain_error(read_geotiff, path, band=3, match="band 3")


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda p: None, id="missing"),
        pytest.param(lambda p: p.write_bytes(np.random.default_rng(0).bytes(4096)), id="random-bytes"),
        pytest.param(lambda p: p.write_bytes(b"II*\x00" + b"\x07" * 64), id="bad-first-page"),
        pytest.param(lambda p: p.write_bytes(b""), id="empty"),
        pytest.param(lambda p: p.mkdir(), id="directory"),
    ],
)
def test_unreadable_files_are_terrain_errors(tmp_path, make):
    path = tmp_path / "bad.tif"
    make(path)
    error = _assert_only_terrain_error(read_geotiff, path)
    assert "bad.tif" in str(error) and "\n" not in str(error)


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.01])
def test_truncated_files_are_terrain_errors(tmp_path, keep):
    path = tmp_path / "whole.tif"
    write_geotiff(path, _raster(200, 300, gaps=False))
    data = path.read_bytes()
    cut = tmp_path / "cut.tif"
    cut.write_bytes(data[: int(len(data) * keep)])
    _assert_only_terrain_error(read_geotiff, cut, match="cut.tif")


def test_files_without_georeferencing_or_numbers_are_refused(tmp_path):
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, np.ones((4, 4), dtype=np.float32), metadata=None)
    _assert_only_terrain_error(read_geotiff, plain, match="no georeferencing")
    complex_values = tmp_path / "complex.tif"
    _georeferenced(complex_values, np.ones((4, 4), dtype=np.complex64))
    _assert_only_terrain_error(read_geotiff, complex_values, match="complex64")
    thin = tmp_path / "thin.tif"
    _georeferenced(thin, np.ones((1, 5), dtype=np.float32))
    _assert_only_terrain_error(read_geotiff, thin, match="2x2")


def test_all_nodata_is_refused(tmp_path):
    path = tmp_path / "empty.tif"
    write_geotiff(path, Raster(np.full((20, 20), -9999.0), 0.0, 0.0, 250.0, 250.0), nodata=-9999.0)
    _assert_only_terrain_error(read_geotiff, path, match="nodata")
    _assert_only_terrain_error(terrain_from_geotiff, path, match="nodata")


def test_a_failed_write_leaves_the_old_file_alone(tmp_path, monkeypatch):
    path = tmp_path / "keep.tif"
    write_geotiff(path, _raster())
    before = path.read_bytes()

    def broken_write(*args, **kwargs):
        with open(args[0], "wb") as handle:
            handle.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(geotiff.tifffile, "imwrite", broken_write)
    with pytest.raises(OSError):
        write_geotiff(path, _raster(seed=1))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.tif"]


def test_bad_write_options_are_terrain_errors(tmp_path):
    raster = _raster()
    _assert_only_terrain_error(write_geotiff, tmp_path / "a.tif", raster, dtype="int16", match="nodata")
    _assert_only_terrain_error(
        write_geotiff, tmp_path / "b.tif", raster, dtype="int8", scale=0.1, nodata=-128, match="fit"
    )
    _assert_only_terrain_error(
        write_geotiff, tmp_path / "c.tif", raster, dtype="complex64", match="complex64"
    )
    _assert_only_terrain_error(write_geotiff, tmp_path / "missing" / "d.tif", raster, match="does not exist")
    assert not any(tmp_path.iterdir())


def test_generated_crater_read_back_matches_lunar_3km(tmp_path):
    dem_path, science_path = write_crater_geotiffs(tmp_path, swath_m=3000.0, seed=0)
    with tifffile.TiffFile(dem_path) as tif:
        assert tif.pages[0].dtype == np.int16
        assert 42112 not in tif.pages[0].tags  # no scale tag, like the original
    with tifffile.TiffFile(science_path) as tif:
        assert tif.pages[0].dtype == np.float32
        assert tif.pages[0].tags[42113].value.strip("\x00") == "-9999"
    from_files = terrain_from_geotiff(dem_path, science_path, dem_scale=0.5, dem_nodata=32767, swath_m=3000.0)
    generated = lunar_3km()
    assert from_files.grid_shape == generated.grid_shape == (13, 13)
    assert from_files.grid_spacing_m == generated.grid_spacing_m
    assert np.array_equal(from_files.grid_xy_m, generated.grid_xy_m)
    assert np.array_equal(from_files.grid_cells, generated.grid_cells)
    assert np.array_equal(from_files.origin_world_m, generated.origin_world_m)
    assert np.allclose(from_files.truth, generated.truth, rtol=1e-6, atol=0)
    assert np.array_equal(from_files.true_min_xy_m, generated.true_min_xy_m)
    assert from_files.elevation.shape == generated.elevation.shape
    assert np.max(np.abs(from_files.elevation.values - generated.elevation.values)) <= 0.25 + 1e-9
    assert from_files.default_samples == generated.default_samples == 84


def test_rasters_of_different_resolution_and_extent(tmp_path):
    # DEM: 10 m over x 0..3000, y 0..2800. Science: 200 m over x 1100..4900, y -1000..2800.
    dem_x, dem_y = np.arange(0.0, 3001.0, 10.0), np.arange(0.0, 2801.0, 10.0)
    dem = Raster(0.01 * dem_x[None, :] + 0.02 * dem_y[:, None], 0.0, 0.0, 10.0, 10.0)
    sci_x, sci_y = 1100.0 + 200.0 * np.arange(20), -1000.0 + 200.0 * np.arange(20)
    science = Raster(1.0 + 1e-4 * sci_x[None, :] + 2e-4 * sci_y[:, None], 1100.0, -1000.0, 200.0, 200.0)
    write_geotiff(tmp_path / "dem.tif", dem)
    write_geotiff(tmp_path / "sci.tif", science, dtype="float64")
    t = terrain_from_geotiff(tmp_path / "dem.tif", tmp_path / "sci.tif")
    # Overlap x 1100..3000, y 0..2800; valid-DEM mean (2050, 1400); nearest science node (2100, 1400).
    assert tuple(t.origin_world_m) == (2100.0, 1400.0)
    assert t.grid_spacing_m == 200.0
    # 900 m of room to the east, one spacing of it kept as ground beyond the cells: 3 cells each way.
    assert t.grid_shape == (7, 7) and t.num_cells == 49
    world = t.grid_xy_m + t.origin_world_m
    assert np.allclose(t.truth, 1.0 + 1e-4 * world[:, 0] + 2e-4 * world[:, 1])
    assert np.allclose(t.height_at(t.grid_xy_m), 0.01 * world[:, 0] + 0.02 * world[:, 1])
    assert t.default_samples == 24

    shifted = terrain_from_geotiff(tmp_path / "dem.tif", tmp_path / "sci.tif", swath_m=800.0, spacing_m=100.0)
    assert shifted.grid_shape == (9, 9) and shifted.grid_spacing_m == 100.0


def test_rasters_that_do_not_overlap_are_refused(tmp_path):
    write_geotiff(tmp_path / "dem.tif", Raster(np.zeros((10, 10)), 0.0, 0.0, 10.0, 10.0))
    write_geotiff(tmp_path / "sci.tif", Raster(np.ones((10, 10)), 5000.0, 0.0, 250.0, 250.0))
    error = _assert_only_terrain_error(terrain_from_geotiff, tmp_path / "dem.tif", tmp_path / "sci.tif")
    assert "do not overlap" in str(error)
    assert "0.0..90.0" in str(error) and "5000.0..7250.0" in str(error)


def test_grids_that_are_too_small_or_misaligned_are_refused(tmp_path):
    write_geotiff(tmp_path / "dem.tif", Raster(np.zeros((50, 50)), 0.0, 0.0, 10.0, 10.0))
    _assert_only_terrain_error(terrain_from_geotiff, tmp_path / "dem.tif", match="3x3")
    _assert_only_terrain_error(
        terrain_from_geotiff, tmp_path / "dem.tif", spacing_m=100.0, swath_m=300.0, match="300"
    )
    _assert_only_terrain_error(terrain_from_geotiff, tmp_path / "dem.tif", spacing_m=-1.0, match="-1.0")
    _assert_only_terrain_error(
        terrain_from_geotiff, tmp_path / "dem.tif", metres_per_unit=0, match="metres_per_unit"
    )


def test_elevation_only_makes_the_elevation_the_field(tmp_path):
    x, y = np.arange(0.0, 4001.0, 20.0), np.arange(0.0, 4001.0, 20.0)
    dem = Raster(-2000.0 + 0.05 * x[None, :] - 0.03 * y[:, None], 10_000.0, 20_000.0, 20.0, 20.0)
    write_geotiff(tmp_path / "dem.tif", dem)
    t = terrain_from_geotiff(tmp_path / "dem.tif")
    assert t.grid_spacing_m == 250.0  # larger of 250 m and 10 DEM pixels
    # 4000 m of DEM, 2000 m each side of the centre, less one spacing of ground beyond the cells.
    assert t.grid_shape == (15, 15)
    assert (t.field_name, t.field_units) == ("elevation", "m")
    assert np.allclose(t.truth, t.height_at(t.grid_xy_m))
    assert tuple(t.origin_world_m) == (12_000.0, 22_000.0)
