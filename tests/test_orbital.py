"""The orbital map: a product with its own posting and height error, and the only thing a
strategy knows of the terrain. The physics ground never reaches a strategy."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rover_sim.cli import main
from rover_sim.episode import Episode
from rover_sim.episode.orbital import (
    MAP_PRESETS,
    MapProduct,
    area_average,
    map_product,
    map_seed,
    orbital_map,
    terrain_view,
)
from rover_sim.errors import UserError
from rover_sim.registry import make_terrain
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import run_metadata, start_run
from strategies.base import Observation, Strategy, TerrainView
from terrains.base import Raster

FIELDS = [f.name for f in dataclasses.fields(TerrainView)]
#: A map coarser than the parabola's 0.25 m raster, with an error: what a run may ask for.
PRODUCT = MapProduct(resolution_m=1.5, noise_m=0.05)


@pytest.fixture(scope="module")
def parabola():
    return make_terrain("parabola", grid_size=11)


def _bumpy(raster: Raster) -> Raster:
    """``raster`` with 0.3 m bumps of 1 m wavelength: rocks no orbital map shows."""
    x, y = np.meshgrid(raster.x_m, raster.y_m)
    bumps = 0.3 * np.sin(2 * np.pi * x) * np.sin(2 * np.pi * y)
    return Raster(raster.values + bumps, raster.x0_m, raster.y0_m, raster.dx_m, raster.dy_m)


@pytest.fixture(scope="module")
def hidden_rocks(parabola):
    """(the map-only world, a world whose ground has rocks its map lacks, one with other rocks)."""
    smooth = parabola.elevation
    rocky = dataclasses.replace(parabola, elevation=_bumpy(smooth), mapped_elevation=smooth)
    other = dataclasses.replace(
        rocky, elevation=Raster(rocky.elevation.values[::-1, ::-1] * 2, *_origin_and_spacing(smooth))
    )
    return parabola, rocky, other


def _origin_and_spacing(raster: Raster) -> tuple[float, float, float, float]:
    return raster.x0_m, raster.y0_m, raster.dx_m, raster.dy_m


def _assert_same_view(a: TerrainView, b: TerrainView) -> None:
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


def _differs(a: TerrainView, b: TerrainView) -> bool:
    return any(not np.array_equal(getattr(a, n), getattr(b, n), equal_nan=True) for n in FIELDS)


# -- the map product ------------------------------------------------------------------------


def _plane(xy_shape: tuple[int, int], spacing_m: float, origin_m: float) -> Raster:
    rows, cols = xy_shape
    x = origin_m + spacing_m * np.arange(cols)
    y = origin_m + spacing_m * np.arange(rows)
    xx, yy = np.meshgrid(x, y)
    return Raster(0.3 * xx - 0.2 * yy + 5.0, origin_m, origin_m, spacing_m, spacing_m)


@pytest.mark.parametrize("resolution_m", [0.1, 0.6, 2.0, 7.0])
def test_the_map_is_posted_at_its_resolution_and_keeps_a_plane(resolution_m):
    source = _plane((81, 101), 0.25, -10.0)
    mapped = area_average(source, resolution_m)
    assert mapped.dx_m == mapped.dy_m == resolution_m
    # Nodes on multiples of the posting, covering the source.
    for nodes in (mapped.x_m, mapped.y_m):
        assert np.allclose(nodes / resolution_m, np.round(nodes / resolution_m), atol=1e-9)
    x_min, x_max, y_min, y_max = mapped.extent_m
    sx_min, sx_max, sy_min, sy_max = source.extent_m
    assert x_min <= sx_min and x_max >= sx_max and y_min <= sy_min and y_max >= sy_max
    # The area average of a plane over a pixel inside the source is the plane at its centre.
    xx, yy = np.meshgrid(mapped.x_m, mapped.y_m)
    inside = (xx - resolution_m / 2 >= sx_min) & (xx + resolution_m / 2 <= sx_max)
    inside &= (yy - resolution_m / 2 >= sy_min) & (yy + resolution_m / 2 <= sy_max)
    assert inside.sum() >= 2
    assert np.allclose(mapped.values[inside], (0.3 * xx - 0.2 * yy + 5.0)[inside], atol=1e-12)


def test_the_area_average_is_the_integral_of_the_surface_by_hand():
    # Along x, nodes 1 m apart with values v; a 2 m pixel centred on node 2 spans [1, 3]:
    # (the trapezoids (v1 + v2) / 2 + (v2 + v3) / 2) / 2 m = (v1 + 2 v2 + v3) / 4.
    v = np.array([0.0, 1.0, 4.0, 9.0, 16.0, 25.0])
    source = Raster(np.tile(v, (6, 1)), 0.0, 0.0, 1.0, 1.0)
    mapped = area_average(source, 2.0)
    assert mapped.x_m.tolist() == [0.0, 2.0, 4.0, 6.0]
    assert mapped.values[1, 1] == pytest.approx((v[1] + 2 * v[2] + v[3]) / 4, abs=1e-12)
    assert mapped.values[1, 2] == pytest.approx((v[3] + 2 * v[4] + v[5]) / 4, abs=1e-12)
    # The edge pixel [-1, 1]: the edge value held beyond the edge, then the trapezoid.
    assert mapped.values[1, 0] == pytest.approx((v[0] * 1.0 + (v[0] + v[1]) / 2) / 2, abs=1e-12)


def test_a_pixel_mostly_over_a_hole_has_no_data():
    values = np.ones((41, 41))
    values[10:31, 10:31] = np.nan
    mapped = area_average(Raster(values, 0.0, 0.0, 0.25, 0.25), 1.0)
    assert np.isnan(mapped.sample(np.array([5.0, 5.0])))
    assert np.isfinite(mapped.values[0, 0]) and np.isfinite(mapped.values[-1, -1])
    assert np.nanmax(np.abs(mapped.values - 1.0)) < 1e-12  # the data that is there, averaged


def test_the_height_error_has_the_asked_spread_and_is_independent_between_pixels(parabola):
    flat = Raster(np.zeros(parabola.elevation.shape), *_origin_and_spacing(parabola.elevation))
    world = dataclasses.replace(parabola, mapped_elevation=flat)
    mapped = orbital_map(world, MapProduct(resolution_m=0.5, noise_m=0.2), seed=7)
    error = mapped.values  # the source is level at 0: the map is its error
    assert error.size > 7000
    assert abs(error.mean()) < 0.02
    assert error.std() == pytest.approx(0.2, rel=0.05)
    neighbours = np.corrcoef(error[:, :-1].ravel(), error[:, 1:].ravel())[0, 1]
    assert abs(neighbours) < 0.05


def test_the_same_seed_makes_the_same_map_and_another_seed_another(parabola):
    first = orbital_map(parabola, PRODUCT, seed=map_seed(3))
    assert np.array_equal(first.values, orbital_map(parabola, PRODUCT, seed=3).values)
    assert not np.array_equal(first.values, orbital_map(parabola, PRODUCT, seed=4).values)


def test_the_maps_stream_is_none_of_the_episodes():
    # The episode spawns three children of the run's seed: start, strategy, noise.
    episode_streams = np.random.SeedSequence(11).spawn(3)
    with_map = np.random.SeedSequence(11).spawn(4)
    for mine, theirs in zip(episode_streams, with_map[:3], strict=True):
        assert mine.generate_state(4).tolist() == theirs.generate_state(4).tolist()
    assert map_seed(11).generate_state(4).tolist() == with_map[3].generate_state(4).tolist()


def test_the_exact_map_is_the_orbital_source_itself(parabola, hidden_rocks):
    assert orbital_map(parabola, MapProduct(), seed=1) is parabola.elevation
    _, rocky, _ = hidden_rocks
    assert orbital_map(rocky, MAP_PRESETS["exact"], seed=1) is rocky.mapped_elevation
    # Today's view: the elevation sampled at the cells, bit for bit.
    view = terrain_view(parabola, orbital_map(parabola, MapProduct(), seed=1))
    assert np.array_equal(view.elevation_m, parabola.elevation.sample(parabola.grid_xy_m))
    _assert_same_view(view, terrain_view(parabola))


def test_presets_shrink_with_the_world_and_given_values_replace_them():
    assert map_product("lola", world_scale=0.05) == MapProduct(resolution_m=1.0, noise_m=0.05)
    config = RunConfig(terrain="lunar-3km", world_scale=0.05, map_product="nac")
    assert config.resolved_map.resolution_m == pytest.approx(0.1)
    assert config.resolved_map.noise_m == pytest.approx(0.025)
    half = RunConfig(terrain="lunar-3km", terrain_options={"world_scale": 0.5}, map_product="lola")
    assert half.resolved_map == MapProduct(resolution_m=10.0, noise_m=0.5)
    given = RunConfig(terrain="lunar-3km", world_scale=0.05, map_product="lola", map_noise_m=0.3)
    assert given.resolved_map == MapProduct(resolution_m=1.0, noise_m=0.3)  # a given value is not shrunk
    assert RunConfig().resolved_map.exact


# -- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--map-noise-m", "nan"], "--map-noise-m (map_noise_m) must be a finite number, got nan"),
        (["--map-noise-m", "-0.5"], "--map-noise-m (map_noise_m) must be >= 0 m, got -0.5"),
        (
            ["--map-resolution-m", "inf"],
            "--map-resolution-m (map_resolution_m) must be a finite number, got inf",
        ),
        (["--map-resolution-m", "0"], "--map-resolution-m (map_resolution_m) must be > 0 m, got 0.0"),
        (["--map", "hirise"], "unknown map_product 'hirise'; expected one of exact, lola, nac"),
        (
            ["--map-resolution-m", "41"],
            "map resolution 41 m is coarser than the whole 40 m swath of 'parabola'",
        ),
    ],
)
def test_bad_map_values_are_one_line_errors_and_write_nothing(flags, message, tmp_path, capsys):
    out = tmp_path / "run"
    status = main(["run", "--mode", "grid", "--terrain", "parabola", "--samples", "11", *flags,
                   "--no-render", "--quiet", "--out", str(out)])  # fmt: skip
    error = capsys.readouterr().err.strip()
    assert status == 2
    assert message in error and len(error.splitlines()) == 1, error
    assert not out.exists()


def test_a_map_product_refuses_values_it_cannot_use():
    for bad in (float("nan"), float("inf"), -1.0, 0.0, "5", True):
        with pytest.raises(UserError, match="map resolution_m must be a finite number > 0"):
            MapProduct(resolution_m=bad)
    with pytest.raises(UserError, match="map noise_m must be a finite number >= 0"):
        MapProduct(noise_m=-0.1)
    assert MapProduct(noise_m=0).exact


# -- strategies never read the ground -------------------------------------------------------


@pytest.mark.parametrize("product", [MapProduct(), PRODUCT], ids=["exact", "resampled-with-error"])
def test_the_view_is_the_maps_whatever_the_ground(hidden_rocks, product):
    map_only, rocky, other = hidden_rocks
    expected = terrain_view(map_only, orbital_map(map_only, product, seed=5))
    for world in (rocky, other):
        _assert_same_view(terrain_view(world, orbital_map(world, product, seed=5)), expected)
    # The grounds differ where a view would see it: a view of the ground itself is another.
    assert _differs(terrain_view(rocky, rocky.elevation), expected)
    assert _differs(terrain_view(other, other.elevation), terrain_view(rocky, rocky.elevation))


class _Recording(Strategy):
    """The active learner, keeping every observation it is given."""

    def __init__(self, inner: Strategy) -> None:
        self.inner, self.seen = inner, []

    def reset(self, grid, start_xy_m, rng) -> None:  # type: ignore[no-untyped-def]
        self.inner.reset(grid, start_xy_m, rng)

    def propose(self, observation: Observation) -> tuple[float, float]:
        self.seen.append(observation)
        return self.inner.propose(observation)


def _played(world, **options):  # type: ignore[no-untyped-def]
    config = RunConfig(terrain="parabola", mode="grid", samples=12, seed=2, seed_samples=4,
                       strategy="cost_aware", strategy_options={"max_slope_deg": 8.0}, **options)  # fmt: skip
    run = start_run(config, None, terrain=world, record=False)
    recording = _Recording(run.strategy)
    run.episode.play(recording)
    run.finish()
    return run, recording.seen


@pytest.mark.parametrize(
    "options", [{}, {"map_resolution_m": 1.5, "map_noise_m": 0.05}], ids=["exact", "noisy"]
)
def test_a_strategy_sees_the_map_and_nothing_of_the_ground(hidden_rocks, options):
    map_only, rocky, other = hidden_rocks
    config = RunConfig(terrain="parabola", seed=2, **options)
    expected = terrain_view(map_only, orbital_map(map_only, config.resolved_map, seed=map_seed(2)))
    runs = {}
    for label, world in (("rocky", rocky), ("other", other)):
        run, seen = _played(world, **options)
        assert len(seen) == 12
        for observation in seen:
            assert observation.terrain is run.map_view
        _assert_same_view(run.map_view, expected)
        runs[label] = [tuple(o.position_xy_m) for o in seen]
    assert runs["rocky"] == runs["other"]  # the same map, the same plan, whatever the ground


def test_a_physics_run_hands_the_strategy_the_maps_view(hidden_rocks):
    map_only, rocky, _ = hidden_rocks
    config = RunConfig(terrain="parabola", samples=12, seed=1, map_resolution_m=2.0, map_noise_m=0.1,
                       render=False)  # fmt: skip
    run = start_run(config, None, terrain=rocky, record=False)
    try:
        expected = terrain_view(map_only, orbital_map(map_only, config.resolved_map, seed=map_seed(1)))
        _assert_same_view(run.episode.observation.terrain, expected)
    finally:
        run.close()


def test_the_map_changes_no_other_stream_of_the_run(parabola):
    def values(**options):  # type: ignore[no-untyped-def]
        config = RunConfig(terrain="parabola", mode="grid", samples=11, seed=3, seed_samples=4, strategy="snake",
                           noise_variance=0.01, **options)  # fmt: skip
        run = start_run(config, None, terrain=parabola, record=False)
        run.episode.play(run.strategy)
        run.finish()
        return run.episode.start_xy_m.tolist(), [(s.value - s.truth, s.cell) for s in run.episode.samples]

    assert values() == values(map_product="lola", map_resolution_m=2.0)


def test_the_episode_refuses_a_view_of_another_terrain(parabola):
    other = terrain_view(make_terrain("parabola", grid_size=9))
    with pytest.raises(ValueError, match="planning cells"):
        Episode(parabola, None, seed=0, samples=5, view=other)  # type: ignore[arg-type]


# -- records and the environment ------------------------------------------------------------


def test_the_run_records_its_map(tmp_path):
    out = tmp_path / "run"
    status = main(["run", "--mode", "grid", "--terrain", "lunar-3km", "--world-scale", "0.05", "--map", "lola",
                   "--map-noise-m", "0.02", "--samples", "12", "--no-render", "--quiet", "--out", str(out)])  # fmt: skip
    assert status == 0
    document = json.loads((out / "metrics.json").read_text())
    assert document["orbital_map"] == {"product": "lola", "resolution_m": 1.0, "noise_m": 0.02}
    config = RunConfig(terrain="lunar-3km", world_scale=0.05, map_product="lola", map_noise_m=0.02)
    settings = run_metadata(config, model_options={}, strategy_options={})["config"]
    assert json.loads(settings["resolved_map"]) == document["orbital_map"]
    assert json.loads(settings["map_product"]) == "lola"


def test_the_environment_observes_each_episodes_map():
    from rover_sim.envs.task import TERRAIN_KEYS, ExploreTask

    task = ExploreTask(terrain="parabola", mode="grid", samples=11, terrain_options={"grid_size": 11},
                       map_resolution_m=1.5, map_noise_m=0.05)  # fmt: skip
    layers = {}
    for seed in (1, 2):
        observation = task.reset(seed)
        view = task.run.map_view
        cells = np.asarray(task.terrain.grid_cells)

        def on_grid(key: str) -> np.ndarray:
            return observation[key][cells[:, 0], cells[:, 1]]  # noqa: B023

        height = view.elevation_m - view.elevation_m.mean()
        np.testing.assert_allclose(on_grid("elevation"), height / np.abs(height).max(), atol=1e-6)
        np.testing.assert_allclose(on_grid("slope"), view.slope_deg / 90.0, atol=1e-6)
        np.testing.assert_allclose(on_grid("roughness"), view.rough_slope_deg / 90.0, atol=1e-6)
        aspect = np.radians(view.aspect_deg)
        np.testing.assert_allclose(on_grid("aspect_east"), np.sin(aspect), atol=1e-6)
        np.testing.assert_allclose(on_grid("aspect_north"), np.cos(aspect), atol=1e-6)
        layers[seed] = np.stack([observation[key] for key in TERRAIN_KEYS])
    task.close()
    assert not np.array_equal(layers[1], layers[2])  # each episode draws its map's error


def test_a_resampled_map_keeps_the_ramps_slope_and_aspect():
    ramp = make_terrain("ramp", slope_deg=5.0)
    view = terrain_view(ramp, orbital_map(ramp, MapProduct(resolution_m=2.0), seed=0))
    # Away from the level run-in's kink (one grid spacing, plus a pixel) and the far edge.
    x = ramp.grid_xy_m[:, 0]
    sloped = (x > x.min() + 2 * ramp.grid_spacing_m + 2.0) & (x < x.max())
    assert sloped.sum() >= 11
    np.testing.assert_allclose(view.slope_deg[sloped], 5.0, atol=1e-6)
    np.testing.assert_allclose(view.aspect_deg[sloped], 270.0, atol=1e-6)
    np.testing.assert_allclose(view.rough_slope_deg[sloped], 5.0, atol=1e-6)
