"""``rover-sim suggest``: a recorded grid run's samples, fed one by one, give that run's
waypoints; its files read back through GDAL (rasterio) in the DEM's CRS; bad input is an
error or a recorded rejection, never a silent wrong answer.

The DEM is a small analytic bump in the Moon's south polar stereographic (80 km from the
pole), 9x9 planning cells 100 m apart, so every position is an exact binary number and a
grid run's samples go into the CSV and come back bit for bit.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.warp import transform as warp_transform

from rover_sim.cli import main
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import execute, load_terrain
from rover_sim.runs.suggest import read_measurements, suggest
from terrains.base import MOON_SOUTH_POLAR_STEREOGRAPHIC, Projection, Raster
from terrains.geotiff import write_geotiff

#: The lattice: a 800 m swath at 100 m, centred on (56600, 56600) m of the DEM's CRS.
LATTICE = ["--swath-m", "800", "--spacing-m", "100"]
ORIGIN = np.array([56600.0, 56600.0])
SPACING_M = 100.0
SAMPLES = 14
#: The Moon's CRS as PROJ names it, and its geographic base (planetocentric lon/lat).
MOON_CRS = "IAU_2015:30135"
MOON_LON_LAT = "IAU_2015:30100"
#: The recorded runs: name -> (horizon, seed, run options). The BNN (few iterations, to be
#: quick) continues from its previous weights at every fit, so only the same sequence of
#: fits gives its predictions.
RUNS: dict[str, tuple[str, int, dict]] = {
    "active-global": ("global", 3, {}),
    "active-nn": ("nn", 5, {}),
    "bnn-active-local": (
        "local",
        2,
        {"model": "bnn", "model_options": {"iterations": 200, "mc_samples": 50}},
    ),
}


def _dem(path: Path, projection: Projection | None = MOON_SOUTH_POLAR_STEREOGRAPHIC) -> Path:
    count = 49
    axis = 25.0 * np.arange(count) - 600.0
    x, y = np.meshgrid(axis, axis)
    heights = 20 * np.exp(-((x - 150) ** 2 + (y + 100) ** 2) / (2 * 250.0**2)) + 0.01 * x
    write_geotiff(path, Raster(heights, 56000.0, 56000.0, 25.0, 25.0), projection=projection)
    return path


def _config(dem: Path, horizon: str, seed: int, **more) -> RunConfig:  # type: ignore[no-untyped-def]
    options = {"samples": SAMPLES, **more}
    return RunConfig(
        dem=str(dem), swath_m=800.0, spacing_m=100.0, mode="grid", strategy="active", horizon=horizon,
        seed=seed, render=False, **options,
    )  # fmt: skip


@pytest.fixture(scope="module")
def field(tmp_path_factory):  # type: ignore[no-untyped-def]
    """The DEM and two recorded grid runs on it (their metrics.json)."""
    folder = tmp_path_factory.mktemp("suggest")
    dem = _dem(folder / "dem.tif")
    runs = {}
    for name, (horizon, seed, options) in RUNS.items():
        runs[name] = execute(_config(dem, horizon, seed, **options), folder / name, record=False)
    return {"folder": folder, "dem": dem, "runs": runs, "terrain": load_terrain(_config(dem, "nn", 0))}


def _csv(path: Path, rows, header: str = "x,y,value") -> Path:  # type: ignore[no-untyped-def]
    lines = [header] + [
        ",".join(repr(float(v)) if not isinstance(v, str) else v for v in row) for row in rows
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def _map(xy) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.asarray(xy, dtype=np.float64) + ORIGIN


def _at(xy) -> str:  # type: ignore[no-untyped-def]
    """``--at`` for a run's position (terrain frame), in the DEM's CRS."""
    return ",".join(repr(float(v)) for v in _map(xy))


def _samples_csv(path: Path, samples) -> Path:  # type: ignore[no-untyped-def]
    return _csv(path, [(*_map(s["xy"]), s["value"]) for s in samples])


def _suggested(field, name: str, samples, at, tmp_path: Path, *, next_n: int = 1):  # type: ignore[no-untyped-def]
    horizon, seed, options = RUNS[name]
    terrain = field["terrain"]
    table = read_measurements(_samples_csv(tmp_path / "m.csv", samples), terrain)
    assert not table.rejected
    config = _config(field["dem"], horizon, seed, **options)
    return suggest(config, table, tuple(_map(at)), terrain=terrain, next_n=next_n)


SCHEMA = json.loads((Path(__file__).resolve().parents[1] / "docs" / "suggest.schema.json").read_text())


def _summary(out: Path) -> dict:
    """``suggest.json`` of ``out``, validated against its schema by an independent validator."""
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    document = json.loads((out / "suggest.json").read_text())
    jsonschema.Draft202012Validator(SCHEMA).validate(document)
    return document


def _run(*arguments: str) -> int:
    return main(["suggest", *arguments])


def _cli(field, csv: Path, at: str, out: Path, *more: str) -> int:  # type: ignore[no-untyped-def]
    return _run(
        "--dem", str(field["dem"]), *LATTICE, "--strategy", "active", "--horizon", "global", "--seed", "3",
        "--measurements", str(csv), "--at", at, "--out", str(out), *more,
    )  # fmt: skip


# -- the recorded run, one sample at a time ----------------------------------------------


@pytest.mark.parametrize("name", sorted(RUNS))
def test_feeding_a_runs_samples_one_by_one_gives_its_next_waypoints(field, name, tmp_path):
    samples = field["runs"][name]["samples"]
    assert len(samples) == SAMPLES
    for k in range(SAMPLES - 1):
        result = _suggested(field, name, samples[: k + 1], samples[k]["xy"], tmp_path)
        (first,) = result.suggestions
        # Exactly: grid mode measures at the planning cell, and positions are exact here.
        assert first.xy_map_m == tuple(_map(samples[k + 1]["xy"])), f"after sample {k}"
        assert first.waypoint_map_m == tuple(_map(samples[k + 1]["planned_xy"])), f"after sample {k}"
        assert (result.mean is not None) == (k + 1 >= 10), "the model fits from the seed samples on"
        # The strategy was asked before every measurement, as in the run.
        assert [tuple(p) for p in result.replayed] == [tuple(_map(s["planned_xy"])) for s in samples[: k + 1]]


@pytest.mark.parametrize("name", sorted(RUNS))
def test_after_all_of_a_runs_samples_the_model_is_the_runs_to_the_bit(field, name, tmp_path):
    """The fits are the run's own, not merely close enough to pick the same cells: after
    all its samples the prediction is the run's final one (prediction.npz) bit for bit."""
    horizon, seed, options = RUNS[name]
    samples = field["runs"][name]["samples"]
    terrain = field["terrain"]
    table = read_measurements(_samples_csv(tmp_path / "m.csv", samples), terrain)
    config = _config(field["dem"], horizon, seed, samples=SAMPLES + 1, **options)  # room for one suggestion
    result = suggest(config, table, tuple(_map(samples[-1]["xy"])), terrain=terrain)
    recorded = np.load(field["folder"] / name / "prediction.npz")
    np.testing.assert_array_equal(result.mean, recorded["mean"])
    np.testing.assert_array_equal(result.variance, recorded["variance"])


def test_the_reproduction_fails_when_the_feature_is_broken(field, tmp_path):
    """The test above has teeth: the last sample dropped, or the rover placed where it was a
    sample earlier, and some proposal no longer is the run's."""
    samples = field["runs"]["active-nn"]["samples"]
    dropped = moved = 0
    for k in range(1, SAMPLES - 1):
        expected = tuple(_map(samples[k + 1]["xy"]))
        without_last = _suggested(field, "active-nn", samples[:k], samples[k]["xy"], tmp_path)
        dropped += without_last.suggestions[0].xy_map_m != expected
        elsewhere = _suggested(field, "active-nn", samples[: k + 1], samples[k - 1]["xy"], tmp_path)
        moved += elsewhere.suggestions[0].xy_map_m != expected
    assert dropped > 0 and moved > 0


def test_the_nearest_neighbour_horizon_proposes_beside_the_rover_wherever_it_is(field, tmp_path):
    samples = field["runs"]["active-nn"]["samples"][:12]
    at = np.array([-400.0, 400.0])  # a corner cell far from every sample
    result = _suggested(field, "active-nn", samples, at, tmp_path)
    step = np.asarray(result.suggestions[0].xy_map_m) - _map(at)
    assert 0 < np.hypot(*step) <= math.sqrt(2) * SPACING_M + 1e-9


# -- next N -------------------------------------------------------------------------------


def test_next_n_proposes_distinct_unsampled_cells_with_exact_gp_variance(field, tmp_path):
    samples = field["runs"]["active-nn"]["samples"][:12]
    result = _suggested(field, "active-nn", samples, samples[-1]["xy"], tmp_path, next_n=3)
    points = [s.xy_map_m for s in result.suggestions]
    assert len(points) == 2, "the run's 14 samples leave two"
    assert len(set(points)) == len(points)
    assert not set(points) & {tuple(_map(s["xy"])) for s in samples}
    assert [s.chosen_from for s in result.suggestions] == ["fit", "conditioned"]
    for before, after in zip([_map(samples[-1]["xy"]), *points], points, strict=False):
        assert np.hypot(*(np.asarray(after) - before)) <= math.sqrt(2) * SPACING_M + 1e-9  # one nn step


def test_gp_conditioning_is_the_exact_posterior_and_keeps_the_mean():
    from models.gp import GPModel

    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (12, 2))
    model = GPModel()
    model.fit(X, np.sin(3 * X[:, 0]) + X[:, 1] ** 2)
    grid = rng.uniform(-1, 1, (40, 2))
    pending = np.array([[0.1, 0.2], [-0.5, 0.4]])
    mean, variance = model.predict(grid)
    joint = model.predict_covariance(np.vstack([grid, pending]))
    noise = model.hyperparameters()["noise"]
    # Rasmussen and Williams (2006), Eq. 2.24, with the pending points observed with noise.
    block = joint[-2:, -2:] + noise * np.eye(2)
    expected = np.diag(joint[:-2, :-2] - joint[:-2, -2:] @ np.linalg.solve(block, joint[-2:, :-2]))
    conditioned = copy.deepcopy(model)
    assert conditioned.condition(pending, model.predict(pending)[0])
    new_mean, new_variance = conditioned.predict(grid)
    np.testing.assert_allclose(new_variance, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(new_mean, mean, rtol=0, atol=1e-10)
    assert np.all(new_variance <= variance + 1e-15)


def test_the_bnn_plans_ahead_by_refitting_with_its_mean_as_the_pending_value(field, tmp_path):
    samples = field["runs"]["bnn-active-local"]["samples"][:12]
    result = _suggested(field, "bnn-active-local", samples, samples[-1]["xy"], tmp_path, next_n=2)
    assert [s.chosen_from for s in result.suggestions] == ["fit", "refit"]
    assert result.suggestions[0].xy_map_m == tuple(
        _map(field["runs"]["bnn-active-local"]["samples"][12]["xy"])
    )


def test_a_model_that_cannot_condition_is_fitted_again_and_says_so(field, tmp_path):
    samples = field["runs"]["active-global"]["samples"][:11]
    csv = _samples_csv(tmp_path / "m.csv", samples)
    out = tmp_path / "out"
    assert _cli(field, csv, _at(samples[-1]["xy"]), out, "--next", "3",
                "--model", "rover_sim.testing:NearestSampleModel") == 0  # fmt: skip
    chosen = [s["chosen_from"] for s in _summary(out)["suggestions"]]
    assert chosen == ["fit", "refit", "refit"]


# -- the files, read back by GDAL -----------------------------------------------------------


@pytest.fixture(scope="module")
def written(field):  # type: ignore[no-untyped-def]
    samples = field["runs"]["active-global"]["samples"][:12]
    folder = field["folder"]
    csv = _samples_csv(folder / "twelve.csv", samples)
    out = folder / "suggested"
    at = _at(samples[-1]["xy"])
    assert _cli(field, csv, at, out, "--next", "2") == 0
    return out


def _identity_m(source: CRS, target: CRS, xy: np.ndarray) -> float:
    """How far PROJ moves points from ``source`` to ``target``: 0 for the same CRS."""
    x, y = warp_transform(source, target, xy[:, 0].tolist(), xy[:, 1].tolist())
    return float(np.max(np.hypot(np.asarray(x) - xy[:, 0], np.asarray(y) - xy[:, 1])))


def test_gdal_reads_the_mean_and_variance_in_the_dems_crs_on_the_lattice(field, written):
    prediction = np.load(written / "prediction.npz")
    document = _summary(written)
    with rasterio.open(field["dem"]) as dem:
        dem_crs = dem.crs
    cells = prediction["grid_cells"]
    for name in ("mean", "variance"):
        with rasterio.open(written / f"{name}.tif") as raster:
            assert raster.count == 1 and raster.dtypes[0] == "float64"
            assert raster.shape == (9, 9)
            assert _identity_m(raster.crs, dem_crs, prediction["grid_xy_map_m"]) < 1e-6
            assert _identity_m(raster.crs, CRS.from_user_input(MOON_CRS), prediction["grid_xy_map_m"]) < 1e-6
            half = 4 * SPACING_M + SPACING_M / 2
            assert raster.transform.almost_equals(
                rasterio.Affine(SPACING_M, 0, ORIGIN[0] - half, 0, -SPACING_M, ORIGIN[1] + half)
            )
            values = raster.read(1)
            # File row 0 is north; lattice row 0 is south.
            np.testing.assert_array_equal(values[8 - cells[:, 0], cells[:, 1]], prediction[name])
            for xy, value in zip(prediction["grid_xy_map_m"], prediction[name], strict=True):
                row, col = raster.index(*xy)
                assert raster.xy(row, col) == pytest.approx(tuple(xy), abs=1e-9)
                assert values[row, col] == value
            for item in document["suggestions"]:
                if item["chosen_from"] == "fit":
                    assert values[raster.index(*item["xy_map_m"])] == item[name]


def test_the_geojson_points_are_lattice_cells_in_the_dems_crs(field, written):
    document = json.loads((written / "suggestions.geojson").read_text())
    summary = _summary(written)
    assert document["type"] == "FeatureCollection"
    crs = CRS.from_user_input(document["crs"]["properties"]["name"])
    points = np.array([f["geometry"]["coordinates"] for f in document["features"]])
    assert len(points) == 2
    with rasterio.open(field["dem"]) as dem:
        assert _identity_m(crs, dem.crs, points) < 1e-6
    with rasterio.open(written / "mean.tif") as raster:
        for (x, y), feature in zip(points, document["features"], strict=True):
            assert raster.xy(*raster.index(x, y)) == pytest.approx((x, y), abs=1e-9)  # a cell centre
            properties = feature["properties"]
            lon, lat = warp_transform(crs, CRS.from_user_input(MOON_LON_LAT), [x], [y])
            assert (properties["lon_deg"], properties["lat_deg"]) == pytest.approx((lon[0], lat[0]), abs=1e-9)
    assert [f["properties"]["order"] for f in document["features"]] == [1, 2]
    assert [s["xy_map_m"] for s in summary["suggestions"]] == points.tolist()
    assert summary["model"]["fitted"] and summary["model"]["hyperparameters"]["lengthscales"]


def test_lon_lat_measurements_give_the_same_suggestions(field, written, tmp_path):
    samples = field["runs"]["active-global"]["samples"][:12]
    xy = np.array([_map(s["xy"]) for s in samples])
    lon, lat = warp_transform(
        CRS.from_user_input(MOON_CRS), CRS.from_user_input(MOON_LON_LAT), xy[:, 0], xy[:, 1]
    )
    csv = _csv(
        tmp_path / "ll.csv",
        [(o, a, s["value"]) for o, a, s in zip(lon, lat, samples, strict=True)],
        "Longitude,Latitude,value",
    )
    out = tmp_path / "out"
    assert _cli(field, csv, f"{lon[-1]!r},{lat[-1]!r}", out, "--next", "2") == 0
    by_lon_lat = _summary(out)
    by_xy = _summary(written)
    assert by_lon_lat["inputs"]["coordinates"] == "lon_lat"
    np.testing.assert_allclose(
        [m["xy_map_m"] for m in by_lon_lat["accepted"]], xy, rtol=0, atol=1e-6
    )  # our projection against PROJ's
    assert [s["cell"] for s in by_lon_lat["suggestions"]] == [s["cell"] for s in by_xy["suggestions"]]


def test_the_same_inputs_give_the_same_files(field, written, tmp_path):
    samples = field["runs"]["active-global"]["samples"][:12]
    csv = _samples_csv(tmp_path / "m.csv", samples)
    out = tmp_path / "again"
    assert _cli(field, csv, _at(samples[-1]["xy"]), out, "--next", "2") == 0
    for name in ("suggestions.geojson", "mean.tif", "variance.tif"):
        assert (out / name).read_bytes() == (written / name).read_bytes(), name
    first, second = (_summary(d) for d in (written, out))
    first["inputs"].pop("measurements"), second["inputs"].pop("measurements")
    assert first == second


# -- bad input --------------------------------------------------------------------------------


def _bad(field, tmp_path, capsys, rows, at: str = "56600.0,56600.0", *more: str, header: str = "x,y,value"):  # type: ignore[no-untyped-def]
    csv = _csv(tmp_path / "bad.csv", rows, header)
    out = tmp_path / "out"
    code = _cli(field, csv, at, out, *more)
    message = capsys.readouterr().err
    assert code == 2, message
    assert not out.exists(), "nothing is written on error"
    return message


def _good_rows(field, count: int = 11):  # type: ignore[no-untyped-def]
    return [(*_map(s["xy"]), s["value"]) for s in field["runs"]["active-global"]["samples"][:count]]


def test_a_header_without_the_columns_is_an_error_naming_what_is_accepted(field, tmp_path, capsys):
    message = _bad(field, tmp_path, capsys, [(56600.0, 56600.0, 1.0)], header="east,north,value")
    assert "'east,north,value'" in message and "x,y,value" in message and "lon,lat,value" in message


def test_lon_lat_on_a_dem_without_a_named_crs_is_an_error(field, tmp_path, capsys):
    dem = _dem(tmp_path / "local.tif", projection=None)
    csv = _csv(tmp_path / "ll.csv", [(45.0, -87.4, 1.0)], "lon,lat,value")
    code = _run(
        "--dem",
        str(dem),
        *LATTICE,
        "--measurements",
        str(csv),
        "--at",
        "45,-87.4",
        "--out",
        str(tmp_path / "o"),
    )
    message = capsys.readouterr().err
    assert code == 2 and not (tmp_path / "o").exists()
    assert "lon,lat" in message and "no named projection" in message and "x and y" in message


def test_lon_lat_on_a_dem_in_a_utm_zone_lands_where_proj_puts_it(field, tmp_path):
    utm = Projection(name="WGS 84 / UTM zone 33N", epsg=32633)
    dem = _dem(tmp_path / "utm.tif", projection=utm)
    cells = [(56200.0, 56300.0), (56400.0, 56500.0), (56700.0, 56600.0), (56600.0, 56900.0)]
    xs, ys = zip(*cells, strict=True)
    lon, lat = warp_transform(CRS.from_epsg(32633), CRS.from_epsg(4326), list(xs), list(ys))
    csv = _csv(tmp_path / "ll.csv", [(o, a, float(i)) for i, (o, a) in enumerate(zip(lon, lat, strict=True))],
               "lon,lat,value")  # fmt: skip
    out = tmp_path / "o"
    assert _run("--dem", str(dem), *LATTICE, "--measurements", str(csv), "--at", f"{lon[-1]!r},{lat[-1]!r}",
                "--seed-samples", "2", "--out", str(out)) == 0  # fmt: skip
    summary = _summary(out)
    np.testing.assert_allclose([m["xy_map_m"] for m in summary["accepted"]], cells, rtol=0, atol=1e-6)
    features = json.loads((out / "suggestions.geojson").read_text())["features"]
    for feature in features:
        x, y = feature["geometry"]["coordinates"]
        back_lon, back_lat = warp_transform(CRS.from_epsg(32633), CRS.from_epsg(4326), [x], [y])
        assert (feature["properties"]["lon_deg"], feature["properties"]["lat_deg"]) == pytest.approx(
            (back_lon[0], back_lat[0]), abs=1e-9
        )


def test_rows_all_off_the_swath_are_an_error_that_suspects_the_crs(field, tmp_path, capsys):
    in_km = [(x / 1000, y / 1000, v) for x, y, v in _good_rows(field, 4)]
    message = _bad(field, tmp_path, capsys, in_km)
    assert "none of its 4 rows is usable" in message and "row 2:" in message
    assert "off the planning swath" in message and MOON_CRS in message


def test_a_position_off_the_map_is_an_error(field, tmp_path, capsys):
    message = _bad(field, tmp_path, capsys, _good_rows(field), "60000,60000")
    assert "--at 60000,60000" in message and "off the planning swath" in message


def test_a_position_that_is_not_two_numbers_is_an_error(field, tmp_path, capsys):
    message = _bad(field, tmp_path, capsys, _good_rows(field), "56600")
    assert "--at takes X,Y" in message and "'56600'" in message


def test_one_point_with_two_values_is_an_error_naming_both_rows(field, tmp_path, capsys):
    rows = _good_rows(field)
    rows.append((rows[3][0], rows[3][1], rows[3][2] + 1))
    message = _bad(field, tmp_path, capsys, rows)
    assert f"rows 5 and {len(rows) + 1}" in message and "the same point" in message


def test_strict_makes_a_rejected_row_an_error(field, tmp_path, capsys):
    rows = _good_rows(field)
    rows.insert(2, (56600.0, 56700.0, "nan"))
    message = _bad(field, tmp_path, capsys, rows, "56600.0,56600.0", "--strict")
    assert "row 4" in message and "'nan', not a finite number" in message


def test_a_distance_budget_spent_by_the_measurements_is_an_error(field, tmp_path, capsys):
    message = _bad(field, tmp_path, capsys, _good_rows(field), "56600.0,56600.0", "--budget-distance", "300")
    assert "the distance budget is spent before row" in message and "--budget-distance 300 m" in message


def test_suggestions_stop_where_the_distance_budget_ends(field, tmp_path):
    samples = field["runs"]["active-nn"]["samples"][:12]
    driven = sum(math.dist(a["xy"], b["xy"]) for a, b in zip(samples, samples[1:], strict=False))
    csv = _samples_csv(tmp_path / "m.csv", samples)
    out = tmp_path / "out"
    budget = f"{driven + 1.5 * SPACING_M!r}"  # room for one more leg of one cell, not two
    assert _run("--dem", str(field["dem"]), *LATTICE, "--strategy", "active", "--horizon", "nn", "--seed", "5",
                "--measurements", str(csv), "--at", _at(samples[-1]["xy"]), "--next", "3", "--samples", "30",
                "--budget-distance", budget, "--out", str(out)) == 0  # fmt: skip
    document = _summary(out)
    # The second leg is longer than what is left: a run would stop short there and end.
    assert [s["within_budget"] for s in document["suggestions"]] == [True, False]
    assert document["stopped"] == "the mission ends after 2 suggestions: its distance budget is spent"


def test_an_existing_folder_is_not_overwritten_without_asking(field, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    csv = _csv(tmp_path / "m.csv", _good_rows(field))
    assert _cli(field, csv, "56600.0,56600.0", out) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_bad_rows_are_rejected_with_their_reasons_and_change_nothing_else(field, written, tmp_path, capsys):
    samples = field["runs"]["active-global"]["samples"][:12]
    rows = [(*_map(s["xy"]), s["value"]) for s in samples]
    bad = [
        (56600.0, 56700.0, "nan"),  # a NaN value
        (56600.0, 56700.0, "inf"),  # an infinite one
        ("east", 56700.0, 1.0),  # text for a coordinate
        (70000.0, 56600.0, 1.0),  # off the DEM and its swath
        (*rows[0][:2], rows[0][2]),  # a copy of the first row
        (56600.0, 56700.0),  # a field short
    ]
    mixed = rows[:5] + bad + rows[5:]
    csv = _csv(tmp_path / "mixed.csv", mixed)
    out = tmp_path / "out"
    at = _at(samples[-1]["xy"])
    assert _cli(field, csv, at, out, "--next", "2") == 0
    assert "6 of 18 rows rejected" in capsys.readouterr().err
    document = _summary(out)
    reasons = {r["row"]: r["reason"] for r in document["rejected"]}
    assert sorted(reasons) == [7, 8, 9, 10, 11, 12]
    assert "value is 'nan'" in reasons[7] and "value is 'inf'" in reasons[8]
    assert "x 'east' is not a number" in reasons[9]
    assert "off the planning swath" in reasons[10]
    assert "a copy" in reasons[11] and "row 2" in reasons[11]
    assert "has 2 fields, the header 3" in reasons[12]
    assert document["inputs"]["rows_accepted"] == 12
    clean = _summary(written)
    assert document["suggestions"] == clean["suggestions"]


def test_no_measurements_yet_proposes_where_the_rover_stands_and_writes_no_rasters(field, tmp_path):
    csv = _csv(tmp_path / "none.csv", [])
    out = tmp_path / "out"
    assert _cli(field, csv, "56700.0,56500.0", out, "--next", "2") == 0
    document = _summary(out)
    assert [s["xy_map_m"] for s in document["suggestions"]] == [[56700.0, 56500.0]]
    assert "no model yet" in document["stopped"]
    assert not (out / "mean.tif").exists() and (out / "map.png").exists()
