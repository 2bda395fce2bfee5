"""Contract tests over every registered terrain, and the analytic surfaces' known facts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import terrains
from rover_sim.registry import make_terrain
from terrains.base import Raster, TerrainError


@pytest.fixture(scope="module", params=sorted(terrains.BUILTINS))
def terrain(request):
    return make_terrain(request.param)


def test_contract_shapes_and_grid(terrain):
    m = terrain.num_cells
    rows, cols = terrain.grid_shape
    assert rows >= 3 and cols >= 3 and 3 <= m <= rows * cols
    assert terrain.grid_xy_m.shape == (m, 2) and terrain.grid_cells.shape == (m, 2)
    assert terrain.truth.shape == (m,)
    # Cells sit on the lattice: position = (col, row) offsets times the spacing, centred.
    expected_x = (terrain.grid_cells[:, 1] - (cols - 1) / 2) * terrain.grid_spacing_m
    expected_y = (terrain.grid_cells[:, 0] - (rows - 1) / 2) * terrain.grid_spacing_m
    np.testing.assert_allclose(terrain.grid_xy_m, np.stack([expected_x, expected_y], 1), atol=1e-9)
    assert len({tuple(c) for c in terrain.grid_cells}) == m
    assert 0 < terrain.default_samples <= m
    assert terrain.default_samples == rows * cols // 2
    assert terrain.science_blind_stride >= 1 and terrain.metres_per_unit > 0


def test_contract_truth_is_the_science_field_on_the_grid(terrain):
    np.testing.assert_allclose(terrain.science_at(terrain.grid_xy_m), terrain.truth, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(terrain.true_min_xy_m, terrain.grid_xy_m[np.argmin(terrain.truth)])


def test_contract_the_rover_can_drive_everywhere_on_the_grid(terrain):
    heights = terrain.height_at(terrain.grid_xy_m)
    assert np.all(np.isfinite(heights))
    x_min, x_max, y_min, y_max = terrain.elevation.extent_m
    bx0, bx1, by0, by1 = terrain.bounds_m
    assert x_min <= bx0 and x_max >= bx1 and y_min <= by0 and y_max >= by1
    assert np.isnan(terrain.height_at(np.array([[x_max + 1e3, 0.0]])))[0]


def test_contract_terrains_are_frozen(terrain):
    with pytest.raises(dataclasses.FrozenInstanceError):
        terrain.name = "other"  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        terrain.truth[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        terrain.elevation.values[0, 0] = 1.0


def test_contract_deterministic(terrain):
    again = make_terrain(terrain.name)
    np.testing.assert_array_equal(again.truth, terrain.truth)
    np.testing.assert_array_equal(again.elevation.values, terrain.elevation.values)


def test_parabola_minimum_and_slope():
    parabola = make_terrain("parabola")
    np.testing.assert_allclose(parabola.true_min_xy_m / parabola.metres_per_unit, [0.0, 0.0])
    assert parabola.truth.min() == pytest.approx(0.0, abs=1e-12) and parabola.truth.max() == pytest.approx(
        2.0
    )
    assert parabola.max_slope_deg() <= 15.0
    assert parabola.grid_spacing_m / parabola.metres_per_unit == pytest.approx(0.1)


def test_townsend_minimum_and_slope():
    townsend = make_terrain("townsend")
    np.testing.assert_allclose(townsend.true_min_xy_m / townsend.metres_per_unit, [-1.75, -1.75])
    assert townsend.max_slope_deg() <= 20.0
    assert townsend.grid_spacing_m / townsend.metres_per_unit == pytest.approx(0.175)
    # The field itself: -cos((x1-0.1) x2)^2 - x1 sin(3 x1 + x2) at a known point.
    x1, x2 = 1.75, -0.35
    cell = np.argmin(np.sum((townsend.grid_xy_m / 20.0 - [x1, x2]) ** 2, axis=1))
    expected = -(np.cos((x1 - 0.1) * x2) ** 2) - x1 * np.sin(3 * x1 + x2)
    assert townsend.truth[cell] == pytest.approx(expected)


def test_analytic_terrain_is_the_field_scaled():
    parabola = make_terrain("parabola", vertical_scale_m=2.0, metres_per_unit=10.0)
    xy = np.array([[3.0, -4.0], [0.0, 0.0], [9.5, 9.5]])
    np.testing.assert_allclose(parabola.height_at(xy), 2.0 * np.sum((xy / 10.0) ** 2, axis=1), atol=2e-3)


def test_raster_bilinear_interpolation_and_row_order():
    # Row 0 is the south edge: value = y, so sampling at larger y gives larger values.
    values = np.array([[0.0, 0.0], [10.0, 10.0]])
    raster = Raster(values, x0_m=0.0, y0_m=0.0, dx_m=1.0, dy_m=1.0)
    np.testing.assert_allclose(raster.sample(np.array([[0.5, 0.25], [1.0, 1.0]])), [2.5, 10.0])
    assert np.isnan(raster.sample(np.array([[2.0, 0.0]])))[0]


def test_bad_terrain_options_name_the_value():
    with pytest.raises(TerrainError, match="grid_size"):
        make_terrain("parabola", grid_size=2)
    with pytest.raises(TerrainError, match="metres_per_unit"):
        make_terrain("townsend", metres_per_unit=-1.0)


# -- the random-field family: a new world per seed ---------------------------------------------


def _field(seed: int, split: str = "train", **options) -> np.ndarray:  # type: ignore[no-untyped-def]
    return make_terrain("random-field", field_seed=seed, split=split, resolution_m=2.0, **options).truth


def test_a_random_field_is_the_same_for_its_seed_and_split_and_new_for_any_other():
    np.testing.assert_array_equal(_field(3), _field(3))
    fields = [_field(seed, split) for split in ("train", "test") for seed in range(30)]
    distinct = {field.tobytes() for field in fields}
    assert len(distinct) == len(fields)
    # Independent draws: no training field is close to a test field, as no two draws are.
    train, test = np.array(fields[:30]), np.array(fields[30:])
    correlation = np.corrcoef(np.vstack([train, test]))[:30, 30:]
    assert np.max(np.abs(correlation)) < 0.9


def test_a_random_field_is_a_draw_from_its_prior():
    # Zero mean and unit variance at any point, over draws: here the grid's centre and a
    # corner over 300 training fields (4 sigma limits).
    draws = np.array([_field(seed) for seed in range(300)])
    for point in (draws[:, 220], draws[:, 0]):
        assert abs(point.mean()) < 4 / np.sqrt(300)
        assert abs(point.var() - 1.0) < 4 * np.sqrt(2 / 300)

    # A shorter length scale varies faster from cell to cell.
    def roughness(scale: float) -> float:
        cells = np.array(
            [_field(s, length_scale_min_units=scale, length_scale_max_units=scale) for s in range(40)]
        )
        grid = cells.reshape(40, 21, 21)
        return float(np.mean(np.abs(np.diff(grid, axis=2))))

    assert roughness(0.25) > 2 * roughness(0.75)


def test_a_random_fields_ground_is_the_field_at_its_steepest_slope():
    terrain = make_terrain("random-field", field_seed=4, max_slope_deg=12.0)
    assert terrain.max_slope_deg() == pytest.approx(12.0, abs=0.05)
    heights = terrain.height_at(terrain.grid_xy_m)
    # The ground is the field times one positive scale.
    scale = np.polyfit(terrain.truth, heights - heights.mean(), 1)[0]
    assert scale > 0
    np.testing.assert_allclose(
        heights - heights.mean(), scale * (terrain.truth - terrain.truth.mean()), atol=1e-9
    )


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"split": "validation"}, "unknown split 'validation'; expected one of train, test"),
        ({"field_seed": -1}, "field_seed must be a non-negative integer, got -1"),
        ({"field_seed": 1.5}, "field_seed must be a non-negative integer, got 1.5"),
        ({"length_scale_min_units": 0.5, "length_scale_max_units": 0.2}, "must be at least"),
        ({"max_slope_deg": 50}, "max_slope_deg must be in (0, 45) degrees, got 50.0"),
    ],
)
def test_bad_random_field_options_name_the_value(options, named):
    with pytest.raises(TerrainError) as error:
        make_terrain("random-field", **options)
    assert named in str(error.value)
