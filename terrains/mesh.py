"""A terrain as a triangle mesh, coloured by its science field, and its export to files.

The mesh lies in the terrain's local frame: x east, y north, z up, all in metres, one
vertex per elevation node (fewer when the raster is too large, see `terrain_mesh`).
Vertex colours follow the project's one colour rule, `terrains.colours`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from terrains.atomic import atomic_path
from terrains.base import Terrain, TerrainError
from terrains.colours import science_colours, science_range

if TYPE_CHECKING:  # trimesh is imported only when a mesh is built: colours need numpy alone
    import trimesh

__all__ = ["EXPORT_FORMATS", "export_terrain", "terrain_mesh"]

#: File formats `export_terrain` writes. STL stores no colours.
EXPORT_FORMATS = ("glb", "ply", "stl")


def _strided_indices(count: int, stride: int) -> np.ndarray:
    """Every ``stride``-th index of ``range(count)``, always ending on the last one.

    Keeping the last node keeps the mesh's extent equal to the raster's, at the price of
    one narrower final row or column of triangles.
    """
    indices = np.arange(0, count, stride)
    if indices[-1] != count - 1:
        indices = np.append(indices, count - 1)
    return indices


def terrain_mesh(terrain: Terrain, *, max_vertices: int = 1_000_000) -> trimesh.Trimesh:
    """The terrain's elevation raster as a triangle mesh, vertex-coloured by the science field.

    Vertices sit on the elevation nodes, (x, y, z) in metres in the terrain's local frame;
    each raster cell becomes two triangles facing up (+z). Rasters with more than
    ``max_vertices`` nodes are decimated by taking every k-th row and column (the smallest
    k that fits, the last row and column always kept, so the extent is unchanged). Nodes
    without elevation data (NaN) are left out together with the triangles touching them.

    Colours: the science field sampled (bilinearly) at each vertex through
    `science_colours` over `science_range(terrain)`, as everywhere; no data is grey.

    Args:
        terrain: the terrain to mesh.
        max_vertices: upper bound on the vertex count, at least 4.
    Returns:
        A `trimesh.Trimesh` with ``(n, 3)`` float64 vertices, ``(f, 3)`` int faces and
        ``(n, 4)`` uint8 RGBA vertex colours; unprocessed, so vertex order is row-major
        over the (possibly strided) raster with row 0 south.
    Raises:
        TerrainError: ``max_vertices`` is below 4, or no cell of the raster has data.
    """
    import trimesh

    if int(max_vertices) != max_vertices or max_vertices < 4:
        raise TerrainError(f"max_vertices must be an integer of at least 4, got {max_vertices!r}")
    raster = terrain.elevation
    rows, cols = raster.shape
    stride = 1
    while True:
        row_index = _strided_indices(rows, stride)
        col_index = _strided_indices(cols, stride)
        if len(row_index) * len(col_index) <= max_vertices:
            break
        stride += 1
    z = raster.values[np.ix_(row_index, col_index)]
    x = raster.x_m[col_index]
    y = raster.y_m[row_index]
    grid_x, grid_y = np.meshgrid(x, y)
    vertices = np.column_stack([grid_x.ravel(), grid_y.ravel(), z.ravel()])

    # Two triangles per cell, counter-clockwise seen from above: with x growing along a
    # row and y along a column, (sw, se, ne) and (sw, ne, nw) both have +z normals.
    n_rows, n_cols = z.shape
    node = np.arange(n_rows * n_cols).reshape(n_rows, n_cols)
    sw, se = node[:-1, :-1].ravel(), node[:-1, 1:].ravel()
    nw, ne = node[1:, :-1].ravel(), node[1:, 1:].ravel()
    faces = np.concatenate([np.column_stack([sw, se, ne]), np.column_stack([sw, ne, nw])])

    valid = np.isfinite(vertices[:, 2])
    if not valid.all():
        # Drop gaps and renumber: exporters cannot write NaN coordinates.
        faces = faces[valid[faces].all(axis=1)]
        renumber = np.full(len(vertices), -1, dtype=np.int64)
        renumber[valid] = np.arange(int(valid.sum()))
        vertices = vertices[valid]
        faces = renumber[faces]
    if len(faces) == 0:
        raise TerrainError(f"terrain {terrain.name!r} has no elevation cell with data to mesh")

    science = terrain.science.sample(vertices[:, :2])
    rgba = np.empty((len(vertices), 4), dtype=np.uint8)
    rgba[:, :3] = np.round(science_colours(science, value_range=science_range(terrain)) * 255).astype(
        np.uint8
    )
    rgba[:, 3] = 255
    # process=False: keep the vertices exactly as built (no merging or reordering), so that
    # vertex i is a known raster node.
    return trimesh.Trimesh(vertices=vertices, faces=faces, vertex_colors=rgba, process=False)


def export_terrain(
    terrain: Terrain, path: str | os.PathLike[str], format: str, *, max_vertices: int = 1_000_000
) -> Path:
    """Write `terrain_mesh` of ``terrain`` to ``path`` as ``glb``, ``ply`` or ``stl``.

    glb and ply (binary) keep the vertex colours; STL has no colours. The file is written
    to a temporary name in the same folder and moved into place, so a reader never sees a
    partial file and a failed export leaves an earlier file intact.

    Args:
        terrain: the terrain to export.
        path: destination file; its folder must exist.
        format: one of `EXPORT_FORMATS` (case-insensitive, a leading dot allowed).
        max_vertices: passed to `terrain_mesh`.
    Returns:
        The path written.
    Raises:
        TerrainError: the format is not one of `EXPORT_FORMATS`.
    """
    kind = str(format).lower().lstrip(".")
    if kind not in EXPORT_FORMATS:
        raise TerrainError(f"unknown mesh format {format!r}; expected one of {', '.join(EXPORT_FORMATS)}")
    path = Path(path)
    data = terrain_mesh(terrain, max_vertices=max_vertices).export(file_type=kind)
    if isinstance(data, str):  # trimesh returns text for text formats; ours are all binary
        data = data.encode()
    with atomic_path(path) as temporary:
        temporary.write_bytes(data)
    return path
