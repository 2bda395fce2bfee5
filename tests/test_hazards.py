"""Rocks and small craters below the map's resolution (`terrains.hazards`)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_sim.errors import UserError
from rover_sim.registry import make_terrain, registry
from terrains.base import Raster, TerrainError
from terrains.hazards import (
    ROCK_HEIGHT_PER_DIAMETER,
    HazardOptions,
    Hazards,
    draw_hazards,
    hazard_heights_m,
    rock_cumulative_area_fraction,
    small_crater_cumulative_per_m2,
    split_hazard_options,
    with_hazards,
)


def _flat(side_m: float, spacing_m: float) -> Raster:
    """A flat raster ``side_m`` across at ``spacing_m``, centred on the origin."""
    nodes = int(round(side_m / spacing_m)) + 1
    return Raster(np.zeros((nodes, nodes)), -side_m / 2, -side_m / 2, spacing_m, spacing_m)


def _area_m2(hazards: Hazards) -> float:
    x0, x1, y0, y1 = hazards.extent_m
    return (x1 - x0) * (y1 - y0)


# --- The size-frequency distributions -------------------------------------------------------


def test_drawn_rocks_cover_the_area_golombek_and_rapp_predict():
    # 200 m x 200 m at 0.1 m: rocks from 0.2 m; k = 0.1 gives tens of thousands of them.
    k = 0.1
    hazards = draw_hazards(_flat(200.0, 0.1), HazardOptions(rock_abundance=k, hazard_max_diameter_m=3.0))
    area = _area_m2(hazards)
    low, high = hazards.rock_range_m
    assert low == pytest.approx(0.2) and high == 3.0
    diameters = hazards.rock_diameter_m
    assert len(diameters) > 10_000 and diameters.min() >= low and diameters.max() <= high
    for threshold in (0.2, 0.4, 0.8, 1.2):
        rock_area = math.pi * diameters[diameters >= threshold] ** 2 / 4
        expected = float(rock_cumulative_area_fraction(threshold, k) - rock_cumulative_area_fraction(high, k))
        # The drawn area is a compound Poisson sum: its variance is the sum of squared areas.
        sigma = math.sqrt(float(np.sum(rock_area**2)) + (math.pi * threshold**2 / 4) ** 2) / area
        assert abs(rock_area.sum() / area - expected) < 4 * sigma, threshold
    # The number of rocks: -dF/dD over pi D^2 / 4, integrated here on a plain linear grid.
    d = np.linspace(0.4, high, 400_001)
    q = 1.79 + 0.152 / k
    density = k * q * np.exp(-q * d) / (math.pi * d**2 / 4)
    expected_count = area * float(np.sum(0.5 * (density[1:] + density[:-1]) * np.diff(d)))
    count = int(np.sum(diameters >= 0.4))
    assert abs(count - expected_count) < 4 * math.sqrt(expected_count)


def test_drawn_craters_follow_the_lunar_equilibrium():
    hazards = draw_hazards(_flat(400.0, 0.25), HazardOptions(small_craters=0.5, hazard_max_diameter_m=20.0))
    area = _area_m2(hazards)
    low, high = hazards.crater_range_m
    assert low == pytest.approx(1.0)  # four nodes across
    for threshold in (1.0, 2.0, 5.0, 10.0):
        expected = area * float(
            small_crater_cumulative_per_m2(threshold, 0.5) - small_crater_cumulative_per_m2(high, 0.5)
        )
        count = int(np.sum(hazards.crater_diameter_m >= threshold))
        assert abs(count - expected) < 4 * math.sqrt(expected) + 1, threshold
    # Trask's equilibrium: 10^-1.1 craters of 1 m and more per square metre.
    assert small_crater_cumulative_per_m2(1.0) == pytest.approx(10**-1.1)
    assert small_crater_cumulative_per_m2(10.0) == pytest.approx(10**-3.1)


def test_positions_are_uniform_over_the_widened_extent():
    hazards = draw_hazards(_flat(100.0, 0.1), HazardOptions(rock_abundance=0.1, small_craters=1))
    x0, x1, y0, y1 = hazards.extent_m
    assert x0 < -50 and x1 > 50  # an apron, so that the raster's edges see the full density
    xy = hazards.rock_xy_m
    assert np.all((xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1))
    counts, _ = np.histogram(xy[:, 0], bins=4, range=(x0, x1))
    assert np.all(np.abs(counts - counts.mean()) < 5 * np.sqrt(counts.mean()))


def test_hazards_smaller_than_the_raster_can_show_are_not_drawn():
    # 0.25 m nodes: rocks from 2 nodes (0.5 m), craters from 4 (1 m), whatever is asked.
    options = HazardOptions(rock_abundance=0.2, small_craters=1, hazard_min_diameter_m=0.1)
    hazards = draw_hazards(_flat(60.0, 0.25), options)
    assert hazards.rock_range_m[0] == 0.5 and hazards.crater_range_m[0] == 1.0
    assert hazards.rock_diameter_m.min() >= 0.5 and hazards.crater_diameter_m.min() >= 1.0
    # A coarse raster (5 m nodes, the lunar swath at true scale) shows none below 5 m.
    coarse = draw_hazards(_flat(2000.0, 5.0), options)
    assert len(coarse.rock_diameter_m) == 0 and len(coarse.crater_diameter_m) == 0
    # A larger lower cut is kept.
    raised = draw_hazards(_flat(60.0, 0.25), HazardOptions(rock_abundance=0.2, hazard_min_diameter_m=1.0))
    assert raised.rock_range_m[0] == 1.0


# --- Shapes ---------------------------------------------------------------------------------


def _one(rock_d_m: float = 0.0, crater_d_m: float = 0.0, xy=(0.0, 0.0)) -> Hazards:
    rocks = np.array([rock_d_m]) if rock_d_m else np.zeros(0)
    craters = np.array([crater_d_m]) if crater_d_m else np.zeros(0)
    return Hazards(
        rock_xy_m=np.array([xy] * len(rocks)).reshape(-1, 2),
        rock_diameter_m=rocks,
        crater_xy_m=np.array([xy] * len(craters)).reshape(-1, 2),
        crater_diameter_m=craters,
        rock_range_m=(0.0, 1.0),
        crater_range_m=(0.0, 1.0),
        extent_m=(-1.0, 1.0, -1.0, 1.0),
    )


def test_a_rock_is_a_half_buried_ellipsoid_half_as_high_as_it_is_wide():
    raster = _flat(4.0, 0.05)
    height = hazard_heights_m(raster, _one(rock_d_m=1.0))
    assert height.max() == pytest.approx(ROCK_HEIGHT_PER_DIAMETER * 1.0) == pytest.approx(0.5)
    x, y = np.meshgrid(raster.x_m, raster.y_m)
    r = np.hypot(x, y)
    assert np.all(height[r >= 0.5] == 0)  # nothing beyond its radius
    inside = r < 0.5
    np.testing.assert_allclose(height[inside], 0.5 * np.sqrt(1 - (r[inside] / 0.5) ** 2), atol=1e-12)


def test_overlapping_rocks_show_the_higher_one_not_their_sum():
    raster = _flat(4.0, 0.05)
    pile = Hazards(
        rock_xy_m=np.array([[0.0, 0.0], [0.2, 0.0]]),
        rock_diameter_m=np.array([1.0, 0.6]),
        crater_xy_m=np.zeros((0, 2)),
        crater_diameter_m=np.zeros(0),
        rock_range_m=(0.0, 1.0),
        crater_range_m=(0.0, 1.0),
        extent_m=(-1.0, 1.0, -1.0, 1.0),
    )
    height = hazard_heights_m(raster, pile)
    assert height.max() == pytest.approx(0.5)
    big = hazard_heights_m(raster, _one(rock_d_m=1.0))
    assert np.all(height >= big) and np.all(height <= big + 0.3)


def test_a_small_crater_is_a_fresh_bowl_with_a_raised_rim():
    raster = _flat(30.0, 0.05)
    height = hazard_heights_m(raster, _one(crater_d_m=4.0))
    centre = height[raster.shape[0] // 2, raster.shape[1] // 2]
    assert centre == pytest.approx(-0.2 * 4.0, rel=0.01)  # depth 0.2 D (Pike 1977)
    # Rim 0.04 D, its crest a little rounded by the profile's smoothing.
    assert 0.85 * 0.04 * 4.0 < height.max() <= 1.02 * 0.04 * 4.0
    x, y = np.meshgrid(raster.x_m, raster.y_m)
    assert np.all(height[np.hypot(x, y) > 6.0] == 0)  # the ejecta ends within 3 radii


# --- Terrains with hazards ------------------------------------------------------------------

HAZARDS = {"rock_abundance": 0.2, "small_craters": 1.0, "hazard_seed": 3}


def test_the_ground_carries_the_hazards_and_the_map_does_not():
    base = make_terrain("parabola")
    rocky = make_terrain("parabola", **HAZARDS)
    assert rocky.name == "parabola+hazards(rock_abundance=0.2, small_craters=1, hazard_seed=3)"
    assert base.mapped_elevation is None and base.orbital_source is base.elevation
    # The map: the ground without hazards, bit for bit.
    assert np.array_equal(rocky.mapped_elevation.values, base.elevation.values)
    assert rocky.orbital_source is rocky.mapped_elevation
    # The ground the physics drives on: the hazards on top.
    added = rocky.elevation.values - base.elevation.values
    assert added.max() > 0.2 and added.min() < -0.2
    assert np.array_equal(rocky.driving_surface.values, rocky.elevation.values)
    # Everything else is the terrain's own.
    np.testing.assert_array_equal(rocky.truth, base.truth)
    assert np.array_equal(rocky.science.values, base.science.values, equal_nan=True)


def test_the_same_seed_gives_the_same_terrain_and_another_seed_another():
    first = make_terrain("parabola", **HAZARDS)
    again = make_terrain("parabola", **HAZARDS)
    other = make_terrain("parabola", **{**HAZARDS, "hazard_seed": 4})
    assert first.elevation.values.tobytes() == again.elevation.values.tobytes()
    assert first.elevation.values.tobytes() != other.elevation.values.tobytes()


def test_hazards_off_give_the_terrain_unchanged():
    base = make_terrain("parabola")
    for options in ({}, {"rock_abundance": 0, "small_craters": False, "hazard_seed": 7}):
        same = make_terrain("parabola", **options)
        assert same.name == base.name and same.mapped_elevation is None
        assert same.elevation.values.tobytes() == base.elevation.values.tobytes()
    assert with_hazards(base, HazardOptions()) is base
    assert split_hazard_options({"seed": 1}) == ({"seed": 1}, None)


def test_hazards_on_a_hazardous_terrain_keep_the_original_map():
    base = make_terrain("parabola")
    twice = with_hazards(make_terrain("parabola", **HAZARDS), rock_abundance=0.1, hazard_seed=9)
    assert np.array_equal(twice.mapped_elevation.values, base.elevation.values)


def test_the_heightfield_meets_a_rock_where_the_terrain_has_it():
    from rover_sim.sim.scene import build_scene

    # A level ramp with one 2 m rock put on by hand at the origin.
    base = make_terrain("ramp", slope_deg=0.0)
    hazards = _one(rock_d_m=2.0, xy=(0.0, 0.0))
    elevation = base.elevation
    rocky = Raster(
        elevation.values + hazard_heights_m(elevation, hazards),
        elevation.x0_m,
        elevation.y0_m,
        elevation.dx_m,
        elevation.dy_m,
    )
    terrain = dataclasses.replace(base, elevation=rocky, mapped_elevation=elevation)
    scene = build_scene(terrain)
    ground = float(base.ground_at(np.array([5.0, 5.0])))
    heights = scene.ray_height(np.array([[0.0, 0.0], [5.0, 5.0]]))
    assert heights[0] == pytest.approx(ground + ROCK_HEIGHT_PER_DIAMETER * 2.0, abs=2e-3)
    assert heights[1] == pytest.approx(ground, abs=2e-3)


def test_the_geotiff_export_carries_the_hazards(tmp_path):
    from rover_sim.cli import main
    from terrains.geotiff import read_geotiff

    flags = [f"{key}={value}" for key, value in HAZARDS.items()]
    command = ["terrain", "export", "parabola", "--out", str(tmp_path)]
    assert main([*command, *(part for flag in flags for part in ("--terrain-option", flag))]) == 0
    rocky = make_terrain("parabola", **HAZARDS)
    written = read_geotiff(tmp_path / f"{rocky.name}_dem.tif")
    np.testing.assert_allclose(written.values, rocky.elevation.values, atol=1e-5)


# --- Options --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"rock_abundance": 0.5}, r"rock_abundance must be in \[0, 0.4\], got 0.5"),
        ({"rock_abundance": -0.01}, r"rock_abundance must be in \[0, 0.4\], got -0.01"),
        ({"rock_abundance": float("nan")}, r"rock_abundance must be in \[0, 0.4\], got nan"),
        ({"rock_abundance": "lots"}, r"rock_abundance must be in \[0, 0.4\], got 'lots'"),
        ({"small_craters": 2}, r"small_craters must be in \[0, 1\], got 2"),
        ({"hazard_seed": -1}, r"hazard_seed must be a non-negative integer, got -1"),
        ({"hazard_seed": 1.5}, r"hazard_seed must be a non-negative integer, got 1.5"),
        ({"hazard_max_diameter_m": 0}, r"hazard_max_diameter_m must be a positive number, got 0"),
        ({"hazard_min_diameter_m": -1.0}, r"hazard_min_diameter_m must be a positive number, got -1.0"),
        (
            {"hazard_min_diameter_m": 6.0},
            r"hazard_min_diameter_m \(6 m\) must be below hazard_max_diameter_m \(5 m\)",
        ),
    ],
)
def test_bad_hazard_options_are_terrain_errors_naming_value_and_range(options, message):
    with pytest.raises(TerrainError, match=message):
        make_terrain("parabola", **{"rock_abundance": 0.1, **options})


def test_an_unknown_option_lists_the_hazard_options_too():
    with pytest.raises(UserError, match=r"no option 'rocks'.*rock_abundance.*world_scale"):
        make_terrain("parabola", rocks=0.1)


@pytest.mark.parametrize("name", registry("terrain").names())
def test_every_registered_terrain_passes_the_contract_with_hazards(name):
    from rover_sim.testing import check_terrain

    options = dict(HAZARDS)
    if name.startswith("lunar"):
        options["world_scale"] = 0.01  # 0.05 m nodes: the hazards are drawn
        options["hazard_max_diameter_m"] = 1.0
    assert check_terrain(name, options) == []
    terrain = make_terrain(name, **options)
    assert terrain.mapped_elevation is not None
    assert not np.array_equal(terrain.elevation.values, terrain.mapped_elevation.values)


def test_a_geotiff_terrain_takes_the_hazard_options(tmp_path):
    from rover_sim.cli import main
    from rover_sim.runs.options import RunConfig
    from rover_sim.runs.run import load_terrain

    assert main(["terrain", "export", "parabola", "--out", str(tmp_path)]) == 0
    dem, science = tmp_path / "parabola_dem.tif", tmp_path / "parabola_science.tif"
    files = {"dem": str(dem), "science": str(science), "swath_m": 40.0, "spacing_m": 2.0, "mode": "grid"}
    plain = load_terrain(RunConfig(**files))
    rocky = load_terrain(RunConfig(**files, terrain_options=HAZARDS))
    assert rocky.name.endswith("+hazards(rock_abundance=0.2, small_craters=1, hazard_seed=3)")
    assert np.array_equal(rocky.mapped_elevation.values, plain.elevation.values)
    assert not np.array_equal(rocky.elevation.values, plain.elevation.values)
