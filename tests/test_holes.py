"""Holes in a DEM: filled smoothly to drive on, kept unknown for the metrics, and never a NaN
in metrics.json."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rover_sim.cli import main
from rover_sim.episode.metrics import NULL_REASONS_KEY, distance_3d, null_non_finite
from rover_sim.records.report import rebuildable_reasons
from rover_sim.sim.physics import PhysicsMover
from terrains.base import Raster, fill_holes, terrain_from_rasters
from terrains.geotiff import write_geotiff

SLOPE_DEG = 1.0
RESOLUTION_M = 0.25


def _plane_with_hole(hole_half_width_m: float = 1.0) -> tuple[Raster, Raster]:
    """A 1° plane rising to the east, 48 m square, with a square hole of no data at the origin."""
    axis = np.arange(-24.0, 24.0 + 1e-9, RESOLUTION_M)
    x, y = np.meshgrid(axis, axis)
    z = math.tan(math.radians(SLOPE_DEG)) * x
    z[(np.abs(x) <= hole_half_width_m) & (np.abs(y) <= hole_half_width_m)] = np.nan
    elevation = Raster(z, axis[0], axis[0], RESOLUTION_M, RESOLUTION_M)
    science = Raster(x / 48 + 0.5, axis[0], axis[0], RESOLUTION_M, RESOLUTION_M)
    return elevation, science


def test_a_filled_hole_is_the_smooth_surface_of_its_edges():
    elevation, _ = _plane_with_hole(hole_half_width_m=3.0)
    filled = fill_holes(elevation.values)
    known = ~elevation.missing
    assert np.array_equal(filled[known], elevation.values[known]), "data are kept exactly"
    x, _ = np.meshgrid(elevation.x_m, elevation.y_m)
    plane = math.tan(math.radians(SLOPE_DEG)) * x
    # A plane is the membrane through its own edges: the fill finds it again.
    assert np.max(np.abs(filled - plane)) < 0.01 * math.tan(math.radians(SLOPE_DEG)) * 6
    holed = elevation.values.copy()
    holed[10:20, 10:20] = np.nan  # a second hole, at the raster's edge region
    again = fill_holes(holed)
    assert np.all(np.isfinite(again))
    assert np.nanmin(holed) - 1e-9 <= again.min() and again.max() <= np.nanmax(holed) + 1e-9, (
        "no new pits or peaks"
    )


def test_a_leg_across_a_hole_drives_over_it_as_over_ground():
    elevation, science = _plane_with_hole()
    terrain = terrain_from_rasters("holed", elevation, science, centre_xy_m=(0.0, 0.0), grid_size=9,
                                   grid_spacing_m=5.0, metres_per_unit=1.0, science_blind_stride=1)  # fmt: skip
    assert np.isnan(terrain.height_at(np.zeros(2))), "the hole stays unknown in the data"
    assert terrain.ground_at(np.zeros(2)) == pytest.approx(0.0, abs=0.01), "and is filled to drive on"
    mover = PhysicsMover()
    mover.reset(terrain, np.array([-6.0, 0.0]))
    move = mover.move(np.array([6.0, 0.0]))  # straight through the hole
    # Before the fill the hole was a pit down to the raster's minimum and this leg tipped over.
    assert move.leg.fault is None and move.reached
    assert move.leg.max_tilt_deg < 5.0


def test_a_3d_distance_through_an_unknown_height_is_null_with_its_reason():
    xy = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0], [9.0, 12.0]])
    lengths, reason = distance_3d(xy, np.array([0.0, 0.0, np.nan, 0.0]))
    assert lengths == [0.0, 5.0, None, None]
    assert "sample 2" in reason and "(6.0, 8.0)" in reason
    assert distance_3d(xy, np.zeros(4)) == ([0.0, 5.0, 10.0, 15.0], None)


def test_no_metric_is_ever_nan():
    document = {"rms": [None, 0.5, float("nan")], "convergence": {"rms": float("inf")}, "slip": 0.1}
    cleaned = null_non_finite(document, {"grid_distance_3d_m": "given reason"})
    json.dumps(cleaned, allow_nan=False)
    assert cleaned["rms"] == [None, 0.5, None] and cleaned["convergence"]["rms"] is None
    assert cleaned[NULL_REASONS_KEY] == {
        "grid_distance_3d_m": "given reason",
        "rms": "computed as nan (not a finite number)",
        "convergence.rms": "computed as inf (not a finite number)",
    }
    assert NULL_REASONS_KEY not in null_non_finite({"rms": [0.5]})


INTO_THE_HOLE = """
class IntoTheHole:
    '''Start on the cells, then drive to the middle of the hole, then back out.'''

    def reset(self, grid, start, rng):
        self.grid = grid

    def propose(self, obs):
        if obs.step == 2:
            return (0.0, 0.0)  # no data here: the rover stops over the hole
        free = [i for i in range(len(self.grid.xy_m)) if not obs.sampled_mask[i]]
        return tuple(self.grid.xy_m[free[0]])
"""


def test_a_physics_run_that_stops_over_a_hole_keeps_its_metrics(tmp_path):
    elevation, science = _plane_with_hole()
    write_geotiff(tmp_path / "dem.tif", elevation, nodata=-9999.0)
    write_geotiff(tmp_path / "science.tif", science)
    (tmp_path / "into_hole.py").write_text(INTO_THE_HOLE)
    out = tmp_path / "run"
    status = main([
        "run", "--dem", str(tmp_path / "dem.tif"), "--science", str(tmp_path / "science.tif"),
        "--swath-m", "20", "--spacing-m", "5", "--strategy", f"{tmp_path / 'into_hole.py'}:IntoTheHole",
        "--samples", "5", "--seed-samples", "3", "--no-render", "--quiet", "--out", str(out),
    ])  # fmt: skip
    assert status == 0
    text = (out / "metrics.json").read_text()
    document = json.loads(text, parse_constant=lambda name: pytest.fail(f"metrics.json holds {name}"))
    assert document["samples"][2]["reached"], "it drove into the hole and stopped there"
    assert (
        document["grid_distance_3d_m"][:2] != [None, None]
        and document["grid_distance_3d_m"][2:] == [None] * 3
    )
    assert "sample 2 stopped at" in document[NULL_REASONS_KEY]["grid_distance_3d_m"]
    assert document["failed_legs"] == {"stuck": 0, "timeout": 0, "tip_over": 0, "unstable": 0}
    # The report rebuilds the same metrics from the log, nulls and reasons included.
    assert main(["report", str(out)]) == 0
    report = json.loads((out / "report" / "metrics.json").read_text())
    assert report["grid_distance_3d_m"] == document["grid_distance_3d_m"]
    assert report[NULL_REASONS_KEY] == rebuildable_reasons(document[NULL_REASONS_KEY])


def test_a_geotiff_grid_keeps_a_spacing_of_ground_beyond_its_cells(tmp_path: Path):
    from rover_sim.registry import make_terrain
    from terrains.geotiff import terrain_from_geotiff

    # The README's own round trip: export the lunar swath, read it back without a grid given.
    status = main(["terrain", "export", "lunar-3km", "--out", str(tmp_path)])
    assert status == 0
    dem, science = tmp_path / "lunar-3km_dem.tif", tmp_path / "lunar-3km_science.tif"
    default = terrain_from_geotiff(dem, science, dem_scale=0.5, dem_nodata=32767)
    printed = terrain_from_geotiff(dem, science, dem_scale=0.5, dem_nodata=32767, swath_m=3000, spacing_m=250)
    original = make_terrain("lunar-3km")
    assert default.grid_shape == printed.grid_shape == original.grid_shape == (13, 13)
    assert np.allclose(default.grid_xy_m, printed.grid_xy_m)
    x_min, x_max, y_min, y_max = default.elevation.extent_m
    xy = default.grid_xy_m
    assert (
        min(xy[:, 0].min() - x_min, x_max - xy[:, 0].max(), xy[:, 1].min() - y_min, y_max - xy[:, 1].max())
        >= 250
    )
