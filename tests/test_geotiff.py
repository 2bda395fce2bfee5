"""GeoTIFF reading and writing, and terrains built from GeoTIFF files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import tifffile

from terrains import geotiff
from terrains.base import Projection, Raster, TerrainError
from terrains.geotiff import read_geotiff, terrain_from_geotiff, write_geotiff
from terrains.lunar import lunar_3km, write_crater_geotiffs

#: A user-defined projection (no EPSG code): Mars's north polar stereographic on its sphere.
MARS_NORTH_POLAR = Projection(
    name="Mars north polar",
    method="polar_stereographic",
    geographic_name="Mars (2015) - Sphere / Ocentric",
    semi_major_axis_m=3_396_190.0,
    semi_minor_axis_m=3_396_190.0,
    parameters=(("latitude_of_natural_origin_deg", 90.0), ("longitude_of_natural_origin_deg", 0.0)),
)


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


# ---------------------------------------------------------------------------------------
# Map projection
# ---------------------------------------------------------------------------------------


def _tag_geo_keys(path) -> dict[int, object]:
    """GeoKeys by number, decoded from tifffile's raw tag values alone (not this
    project's reader): SHORTs in the directory, doubles and text in their tags."""
    with tifffile.TiffFile(path) as tif:
        tags = tif.pages[0].tags
        directory = list(tags[34735].value)
        doubles = list(tags[34736].value) if 34736 in tags else []
        text = tags[34737].value if 34737 in tags else ""
    version, count = directory[:3], directory[3]
    assert version == [1, 1, 1], "GeoTIFF 1.1 key directory"
    keys = {}
    for i in range(count):
        key, location, length, value = directory[4 + 4 * i : 8 + 4 * i]
        if location == 0:
            keys[key] = value
        elif location == 34736:
            keys[key] = doubles[value]
        else:
            assert location == 34737 and text[value + length - 1] == "|"
            keys[key] = text[value : value + length - 1]
    assert list(keys) == sorted(keys), "keys must be sorted"
    return keys


def _south_polar_lat_lon(x_m: float, y_m: float, radius_m: float) -> tuple[float, float]:
    """Inverse spherical polar stereographic, south pole (Snyder 1987, ch. 21)."""
    rho = np.hypot(x_m, y_m)
    return float(np.degrees(2 * np.arctan(rho / (2 * radius_m)) - np.pi / 2)), float(
        np.degrees(np.arctan2(x_m, y_m))
    )


def test_terrain_export_writes_the_moons_south_polar_stereographic_and_reads_it_back(tmp_path):
    from rover_sim.cli import main
    from terrains.base import MOON_SOUTH_POLAR_STEREOGRAPHIC
    from terrains.geotiff import read_projection

    assert main(["terrain", "export", "lunar-3km", "--out", str(tmp_path)]) == 0
    dem, science = tmp_path / "lunar-3km_dem.tif", tmp_path / "lunar-3km_science.tif"
    generated = lunar_3km()
    for path, pixel_m in ((dem, 5.0), (science, 250.0)):
        keys = _tag_geo_keys(path)
        # Projected (1), PixelIsArea (1), all of it user-defined (32767) but the units.
        assert keys[1024] == 1 and keys[1025] == 1
        assert keys[3072] == keys[3074] == 32767  # ProjectedCSType, Projection
        assert keys[3075] == 15  # ProjCoordTrans: CT_PolarStereographic
        assert keys[3076] == 9001  # ProjLinearUnits: metre
        assert keys[3081] == -90.0  # ProjNatOriginLat: the south pole
        assert keys[3095] == 0.0  # ProjStraightVertPoleLong: central meridian
        assert keys[3092] == 1.0  # ProjScaleAtNatOrigin
        assert keys[3082] == keys[3083] == 0.0  # false easting, northing
        assert keys[2048] == keys[2050] == keys[2056] == 32767  # GCS, datum, ellipsoid
        assert keys[2057] == keys[2058] == 1_737_400.0  # the IAU 2015 Moon sphere
        assert keys[2054] == 9102 and keys[2061] == 0.0  # degrees; prime meridian at 0
        # GTCitation names the CRS; GDAL's writer (the export is a COG that GDAL writes)
        # leaves out the optional PCSCitation, which must agree where present.
        assert keys[1026] == keys.get(3073, keys[1026]) == "Moon (2015) - Sphere / Ocentric / South Polar"
        assert keys[2049].startswith("GCS Name = Moon (2015) - Sphere / Ocentric|")
        assert "Datum = Moon (2015) - Sphere|" in keys[2049]

        with tifffile.TiffFile(path) as tif:
            pixel_scale = tif.pages[0].tags[33550].value
            tiepoint = tif.pages[0].tags[33922].value
            rows, cols = tif.pages[0].shape
        assert tuple(pixel_scale) == (pixel_m, pixel_m, 0.0)
        # The raster's middle is the swath centre, at its true place on the Moon.
        centre_x = tiepoint[3] + pixel_m * cols / 2
        centre_y = tiepoint[4] - pixel_m * rows / 2
        assert (centre_x, centre_y) == tuple(generated.origin_world_m)
        latitude, longitude = _south_polar_lat_lon(centre_x, centre_y, 1_737_400.0)
        assert latitude == pytest.approx(-87.377, abs=1e-3) and longitude == pytest.approx(45.0)

        assert read_projection(path) == MOON_SOUTH_POLAR_STEREOGRAPHIC

    # The DEM's scale tag says what GDAL needs to read metres from the int16 counts.
    with tifffile.TiffFile(dem) as tif:
        metadata = tif.pages[0].tags[42112].value
    assert 'role="scale">0.5<' in metadata and 'role="offset">0<' in metadata
    # Read back without the original's overrides: the tag suffices.
    terrain = terrain_from_geotiff(dem, science, swath_m=3000.0, spacing_m=250.0)
    assert terrain.projection == MOON_SOUTH_POLAR_STEREOGRAPHIC == generated.projection
    assert terrain.projection.as_dict()["authority_code"] == "IAU_2015:30135"
    assert np.max(np.abs(terrain.elevation.values - generated.elevation.values)) <= 0.25 + 1e-9


def test_a_run_on_the_exported_swath_records_its_projection_and_an_analytic_export_has_none(tmp_path):
    import json

    from rover_sim.cli import main

    assert main(["terrain", "export", "lunar-3km", "--out", str(tmp_path)]) == 0
    assert main(["terrain", "export", "parabola", "--out", str(tmp_path)]) == 0
    assert _tag_geo_keys(tmp_path / "parabola_dem.tif").get(3075) is None  # no map: no projection
    for name, swath, spacing in (("lunar-3km", "3000", "250"), ("parabola", "40", "2")):
        out = tmp_path / f"run-{name}"
        status = main(["run", "--dem", str(tmp_path / f"{name}_dem.tif"), "--science",
                       str(tmp_path / f"{name}_science.tif"), "--swath-m", swath, "--spacing-m", spacing,
                       "--mode", "grid", "--samples", "11", "--quiet", "--no-render", "--out", str(out)])  # fmt: skip
        assert status == 0
        recorded = json.loads((out / "metrics.json").read_text())["projection"]
        if name == "lunar-3km":
            assert recorded["authority_code"] == "IAU_2015:30135"
            assert recorded["semi_major_axis_m"] == 1_737_400.0
            assert recorded["parameters"]["latitude_of_natural_origin_deg"] == -90.0
        else:
            assert recorded["kind"] == "unknown" and recorded["name"] is None


def test_projection_as_dict_is_json_and_round_trips_through_any_writer(tmp_path):
    import json

    from terrains.base import MOON_SOUTH_POLAR_STEREOGRAPHIC, Projection
    from terrains.geotiff import read_projection

    document = json.loads(json.dumps(MOON_SOUTH_POLAR_STEREOGRAPHIC.as_dict()))
    assert document["parameters"] == {
        "false_easting_m": 0.0,
        "false_northing_m": 0.0,
        "latitude_of_natural_origin_deg": -90.0,
        "longitude_of_natural_origin_deg": 0.0,
        "scale_factor_at_natural_origin": 1.0,
    }
    assert (document["semi_major_axis_m"], document["linear_unit"]) == (1_737_400.0, "metre")
    utm = Projection(name="WGS 84 / UTM zone 33N", epsg=32633)
    mars = MARS_NORTH_POLAR
    for projection in (utm, mars):
        write_geotiff(tmp_path / "p.tif", _raster(), projection=projection)
        assert read_projection(tmp_path / "p.tif") == projection
    # No projection given: "projected, in metres" and nothing more, as before.
    write_geotiff(tmp_path / "local.tif", _raster())
    local = read_projection(tmp_path / "local.tif")
    assert (local.kind, local.name, local.method, local.epsg) == ("unknown", None, None, None)
    # The Moon's projection under other names is still recognised as IAU_2015:30135.
    renamed = dataclasses.replace(MOON_SOUTH_POLAR_STEREOGRAPHIC, name="moon sps", authority_code=None)
    write_geotiff(tmp_path / "renamed.tif", _raster(), projection=renamed)
    assert read_projection(tmp_path / "renamed.tif").authority_code == "IAU_2015:30135"
    _assert_only_terrain_error(
        write_geotiff,
        tmp_path / "x.tif",
        _raster(),
        projection=Projection(name="x", method="peirce_quincuncial"),
    )


def _with_geo_keys(path, keys, doubles=(), text=""):
    """A 4x5 float raster with a 0.01 pixel scale at (45, -87) and the given GeoKeys."""
    directory = [1, 1, 1, len(keys)] + [n for key in sorted(keys) for n in (key, *keys[key])]
    tags = [
        (33550, "d", 3, (0.01, 0.01, 0.0), True),
        (33922, "d", 6, (0, 0, 0, 45.0, -87.0, 0), True),
        (34735, "H", len(directory), tuple(directory), True),
    ]
    if doubles:
        tags.append((34736, "d", len(doubles), tuple(doubles), True))
    if text:
        tags.append((34737, "s", 0, text, True))
    tifffile.imwrite(
        path, np.ones((4, 5), dtype=np.float32), photometric="minisblack", metadata=None, extratags=tags
    )
    return path


GEOGRAPHIC_MOON = {
    1024: (0, 1, 2),  # GTModelTypeGeoKey: geographic
    1025: (0, 1, 1),
    2048: (0, 1, 32767),
    2049: (34737, 32, 0),
    2054: (0, 1, 9102),  # degrees
    2057: (34736, 1, 0),
    2058: (34736, 1, 1),
}


@pytest.mark.parametrize(
    "keys",
    [
        pytest.param(GEOGRAPHIC_MOON, id="model-type-geographic"),
        pytest.param({2048: (0, 1, 4326)}, id="only-a-geographic-crs"),
        pytest.param({1024: (0, 1, 1), 3072: (0, 1, 32767), 3076: (0, 1, 9102)}, id="units-in-degrees"),
    ],
)
def test_rasters_in_geographic_degrees_are_refused_with_how_to_reproject(tmp_path, keys):
    from terrains.geotiff import read_projection

    path = _with_geo_keys(
        tmp_path / "lonlat.tif",
        keys,
        doubles=(1_737_400.0, 1_737_400.0),
        text="Moon (2015) - Sphere / Ocentric|",
    )
    for call in (read_geotiff, read_projection, terrain_from_geotiff):
        error = _assert_only_terrain_error(call, path)
        message = str(error)
        assert "lonlat.tif" in message and "geographic" in message and "degrees" in message
        assert "gdalwarp" in message and "IAU_2015:30135" in message and "\n" not in message


def test_a_raster_in_degrees_stops_a_run_with_one_line(tmp_path):
    import subprocess
    import sys

    path = _with_geo_keys(
        tmp_path / "lonlat.tif",
        GEOGRAPHIC_MOON,
        doubles=(1_737_400.0, 1_737_400.0),
        text="Moon (2015) - Sphere / Ocentric|",
    )
    result = subprocess.run(
        [sys.executable, "-m", "rover_sim", "run", "--dem", str(path), "--mode", "grid", "--samples", "12"]
        + ["--out", str(tmp_path / "run"), "--quiet", "--no-render"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "geographic" in lines[0] and "gdalwarp" in lines[0], lines
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_other_map_units_and_mixed_projections_are_refused(tmp_path):
    from terrains.base import MOON_SOUTH_POLAR_STEREOGRAPHIC, Projection

    feet = _with_geo_keys(tmp_path / "feet.tif", {1024: (0, 1, 1), 3072: (0, 1, 32767), 3076: (0, 1, 9002)})
    _assert_only_terrain_error(read_geotiff, feet, match="foot")
    geocentric = _with_geo_keys(tmp_path / "xyz.tif", {1024: (0, 1, 3)})
    _assert_only_terrain_error(read_geotiff, geocentric, match="geocentric")
    truncated = tmp_path / "cut.tif"
    directory = (1, 1, 1, 3, 1024, 0, 1, 1)  # three keys declared, one given
    tifffile.imwrite(
        truncated,
        np.ones((4, 5), dtype=np.float32),
        metadata=None,
        extratags=[
            (33550, "d", 3, (10.0, 10.0, 0.0), True),
            (33922, "d", 6, (0, 0, 0, 0.0, 0.0, 0), True),
            (34735, "H", len(directory), directory, True),
        ],
    )
    _assert_only_terrain_error(read_geotiff, truncated, match="truncated")

    raster = Raster(np.zeros((40, 40)), 0.0, 0.0, 50.0, 50.0)
    other = Projection(name="WGS 84 / UTM zone 33N", epsg=32633)
    write_geotiff(tmp_path / "dem.tif", raster, projection=MOON_SOUTH_POLAR_STEREOGRAPHIC)
    write_geotiff(tmp_path / "sci.tif", raster, projection=other)
    _assert_only_terrain_error(
        terrain_from_geotiff, tmp_path / "dem.tif", tmp_path / "sci.tif", spacing_m=250.0, match="reproject"
    )
    # One file that says nothing takes the other's projection.
    write_geotiff(tmp_path / "plain.tif", raster)
    assert terrain_from_geotiff(tmp_path / "dem.tif", tmp_path / "plain.tif", spacing_m=250.0).projection == (
        MOON_SOUTH_POLAR_STEREOGRAPHIC
    )


def test_rasters_without_geo_keys_still_read_with_no_projection(tmp_path):
    from terrains.geotiff import read_projection

    path = tmp_path / "bare.tif"
    tifffile.imwrite(
        path,
        np.arange(600, dtype=np.float32).reshape(20, 30),
        metadata=None,
        extratags=[
            (33550, "d", 3, (100.0, 100.0, 0.0), True),
            (33922, "d", 6, (0, 0, 0, 0.0, 2000.0, 0), True),
        ],
    )
    assert read_projection(path) is None
    assert read_geotiff(path).x0_m == 50.0
    assert terrain_from_geotiff(path, spacing_m=250.0).projection is None


def test_gdal_and_proj_place_the_export_on_the_moon(tmp_path):
    import rasterio
    from rasterio.crs import CRS
    from rasterio.warp import transform

    from rover_sim.cli import main
    from terrains.rasters import lon_lat_crs_of

    assert main(["terrain", "export", "lunar-3km", "--out", str(tmp_path)]) == 0
    with rasterio.open(tmp_path / "lunar-3km_dem.tif") as dataset:
        crs = dataset.crs
        assert dataset.scales == (0.5,) and dataset.nodata == 32767
        centre = (
            (dataset.bounds.left + dataset.bounds.right) / 2,
            (dataset.bounds.bottom + dataset.bounds.top) / 2,
        )
    assert crs.to_dict()["R"] == 1_737_400.0  # the Moon's sphere (IAU 2015)
    xs, ys = transform(crs, CRS.from_user_input("IAU_2015:30135"), [centre[0]], [centre[1]])
    assert np.allclose((xs[0], ys[0]), centre, atol=1e-6)
    (longitude,), (latitude,) = transform(crs, lon_lat_crs_of(crs), [centre[0]], [centre[1]])
    assert latitude == pytest.approx(-87.377, abs=1e-3) and longitude == pytest.approx(45.0)
