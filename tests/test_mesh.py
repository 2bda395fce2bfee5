"""Terrain meshes: geometry from the elevation raster, colours from the science field, and
each export format read back through trimesh's own loader."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from terrains.base import Raster, TerrainError
from terrains.colours import MISSING_RGB, science_colours, science_range
from terrains.mesh import EXPORT_FORMATS, export_terrain, terrain_mesh


def _raster_bounds(raster: Raster) -> np.ndarray:
    """(2, 3) [[x_min, y_min, z_min], [x_max, y_max, z_max]] of a raster's nodes, metres."""
    x_min, x_max, y_min, y_max = raster.extent_m
    z = raster.values
    return np.array([[x_min, y_min, np.nanmin(z)], [x_max, y_max, np.nanmax(z)]])


def test_mesh_has_one_vertex_per_node_and_faces_up(small_parabola):
    mesh = terrain_mesh(small_parabola)
    raster = small_parabola.elevation
    rows, cols = raster.shape
    assert mesh.vertices.shape == (rows * cols, 3)
    assert mesh.faces.shape == (2 * (rows - 1) * (cols - 1), 3)
    # Row-major, row 0 south: vertex (r, c) is node (x_m[c], y_m[r]) at values[r, c].
    r, c = 2, 5
    np.testing.assert_allclose(
        mesh.vertices[r * cols + c], [raster.x_m[c], raster.y_m[r], raster.values[r, c]]
    )
    np.testing.assert_allclose(mesh.bounds, _raster_bounds(raster))
    # Every triangle faces the sky, so renderers light the top of the terrain.
    assert np.all(mesh.face_normals[:, 2] > 0)
    assert mesh.visual.vertex_colors.shape == (rows * cols, 4)


def test_vertex_colours_follow_the_science_field(small_parabola):
    mesh = terrain_mesh(small_parabola)
    values = small_parabola.science_at(mesh.vertices[:, :2])
    expected = science_colours(values, value_range=science_range(small_parabola))
    np.testing.assert_allclose(mesh.visual.vertex_colors[:, :3] / 255, expected, atol=1 / 255)
    # The parabola's minimum (centre) is the dark end of the map, its corners the bright end.
    centre = np.argmin(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]))
    corner = np.argmax(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]))
    assert mesh.visual.vertex_colors[centre, :3].sum() < mesh.visual.vertex_colors[corner, :3].sum()


def test_science_colours_range_and_missing_values():
    values = np.array([[0.0, 0.5], [1.0, np.nan]])
    rgb = science_colours(values)
    assert rgb.shape == (2, 2, 3) and np.all((rgb >= 0) & (rgb <= 1))
    np.testing.assert_allclose(rgb[1, 1], MISSING_RGB)
    # Lightness grows with the value (a perceptual map runs dark to light).
    assert rgb[0, 0].sum() < rgb[0, 1].sum() < rgb[1, 0].sum()
    # A fixed range clips: everything above it takes the top colour.
    np.testing.assert_allclose(science_colours(np.array([5.0]), value_range=(0, 1)), rgb[1, 0][None])
    # Constant and all-missing inputs do not divide by zero.
    assert np.all(np.isfinite(science_colours(np.full(3, 2.0))))
    np.testing.assert_allclose(science_colours(np.full(2, np.nan)), [MISSING_RGB] * 2)


def test_large_rasters_are_decimated_by_striding_and_keep_their_extent(small_parabola):
    raster = small_parabola.elevation
    rows, cols = raster.shape
    budget = (rows * cols) // 5
    mesh = terrain_mesh(small_parabola, max_vertices=budget)
    assert 4 <= len(mesh.vertices) <= budget
    np.testing.assert_allclose(mesh.bounds[:, :2], _raster_bounds(raster)[:, :2])
    # Strided vertices are raster nodes, so their heights are the raster's own.
    np.testing.assert_allclose(mesh.vertices[:, 2], small_parabola.height_at(mesh.vertices[:, :2]), atol=1e-9)
    with pytest.raises(TerrainError, match="max_vertices"):
        terrain_mesh(small_parabola, max_vertices=3)


def test_nodes_without_elevation_are_left_out(small_parabola):
    raster = small_parabola.elevation
    values = raster.values.copy()
    values[:3, :3] = np.nan
    holed = dataclasses.replace(
        small_parabola, elevation=Raster(values, raster.x0_m, raster.y0_m, raster.dx_m, raster.dy_m)
    )
    mesh = terrain_mesh(holed)
    assert len(mesh.vertices) == values.size - 9
    assert np.all(np.isfinite(mesh.vertices))
    assert mesh.faces.max() < len(mesh.vertices)
    # The 3x3 cells touching a missing node (each with its south-west node missing) lose both triangles.
    rows, cols = values.shape
    assert len(mesh.faces) == 2 * ((rows - 1) * (cols - 1) - 9)


@pytest.mark.parametrize("format", EXPORT_FORMATS)
def test_export_round_trips_through_trimesh(small_parabola, tmp_path, format):
    path = export_terrain(small_parabola, tmp_path / f"terrain.{format}", format.upper())
    assert path == tmp_path / f"terrain.{format}" and path.stat().st_size > 0
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left behind
    loaded = trimesh.load(path, force="mesh")
    raster = small_parabola.elevation
    assert len(loaded.vertices) == raster.values.size
    assert len(loaded.faces) == 2 * (raster.shape[0] - 1) * (raster.shape[1] - 1)
    # STL and glb store float32; a millimetre is far below the raster's spacing.
    np.testing.assert_allclose(loaded.bounds, _raster_bounds(raster), atol=1e-3)
    if format in ("glb", "ply"):
        assert loaded.visual.kind == "vertex"
        original = terrain_mesh(small_parabola)
        # Loaders may reorder vertices; match each loaded vertex to its original by position.
        order = np.lexsort(original.vertices.T[::-1])
        loaded_order = np.lexsort(np.asarray(loaded.vertices).T[::-1])
        np.testing.assert_array_equal(
            np.asarray(loaded.visual.vertex_colors)[loaded_order, :3],
            original.visual.vertex_colors[order, :3],
        )


def test_export_replaces_an_existing_file(small_parabola, tmp_path):
    path = tmp_path / "terrain.ply"
    path.write_bytes(b"old")
    export_terrain(small_parabola, path, "ply")
    assert path.read_bytes()[:3] == b"ply"


def test_unknown_format_names_the_accepted_ones(small_parabola, tmp_path):
    with pytest.raises(TerrainError, match="glb, ply, stl"):
        export_terrain(small_parabola, tmp_path / "terrain.obj", "obj")
    assert not any(tmp_path.iterdir())
