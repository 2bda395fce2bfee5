"""Figures of one run: maps of the final model, learning curves and the trajectory.

`run_figures` reads a run's ``metrics.json`` document and ``prediction.npz`` arrays (both
described in the README's run folders and docs/metrics.md) and writes three PNGs in the style of the paper's Figures 5-7:

- ``maps.png``: truth, predicted mean, predictive variance and absolute error over the
  planning grid, with the sample positions overlaid;
- ``curves.png``: RMS error and mean variance against the number of samples (log axis),
  and the distance travelled (grid chords, and the rover's own path in physics mode);
- ``trajectory.png``: the planned waypoints and the driven path over the field or terrain.
- ``legs.png`` (physics mode): each leg's driving slip and skid as a lab measures them,
  two series, and, where the wheels sank, their sinkage, with the failed legs marked.

Figures are drawn on `matplotlib.figure.Figure` objects with an Agg canvas attached
directly, so nothing here touches pyplot's global state or the user's chosen backend.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rover_sim.episode.leg import LegReport
from rover_sim.files import atomic_path
from rover_sim.records.metrics_file import MetricsDocument

__all__ = [
    "run_figures",
    "build_run_figures",
    "grid_image",
    "FIGURE_NAMES",
    "new_figure",
    "save_figure",
    "suggestion_map",
]

#: Files `run_figures` writes, in order.
FIGURE_NAMES = ("maps.png", "curves.png", "trajectory.png")
#: What it adds in physics mode: each leg's driving slip, skid and sinkage; the error against the
#: battery energy and mission time, the energy's terms, and the path over the slope map.
PHYSICS_FIGURE_NAMES = ("legs.png", "energy.png")

# Colour maps: all perceptually uniform. Truth and prediction share one so they can be
# compared; variance, error and elevation each get their own, so that the eye does not
# compare a variance colour with a field colour.
FIELD_CMAP = "viridis"
VARIANCE_CMAP = "magma"
ERROR_CMAP = "inferno"
ELEVATION_CMAP = "cividis"
# Cells without data are left transparent over a hatched background: any flat colour would
# also occur in some colour map (grey is the middle of cividis, cream the top of magma).
MISSING_HATCH = "////"
MISSING_HATCH_COLOUR = "0.7"

# Keys physics mode adds to the document; their presence is what marks a physics run.
_PHYSICS_DISTANCES = {
    "physical_distance_m": ("rover path (3D)", "tab:red", "-"),
    "wheel_distance_m": ("wheel odometry", "tab:orange", ":"),
}
_GRID_DISTANCES = {
    "grid_distance_m": ("grid chords (plane, Eq. 13)", "tab:blue", "-"),
    "grid_distance_3d_m": ("grid chords (3D)", "tab:cyan", "--"),
}


class ElevationLike(Protocol):
    """What the trajectory figure needs of an elevation raster (`terrains.base.Raster`)."""

    values: np.ndarray  # (rows, cols) metres, row 0 south

    @property
    def extent_m(self) -> tuple[float, float, float, float]: ...  # node x_min, x_max, y_min, y_max

    @property
    def dx_m(self) -> float: ...

    @property
    def dy_m(self) -> float: ...


def run_figures(
    document: Mapping[str, Any],
    prediction: Mapping[str, np.ndarray],
    out_dir: Path,
    *,
    terrain_elevation: ElevationLike | None = None,
    track_xy: np.ndarray | None = None,
    field_label: str = "science value",
    dpi: int = 120,
) -> list[Path]:
    """Write ``maps.png``, ``curves.png`` and ``trajectory.png`` for one run (and, in
    physics mode, ``legs.png`` and ``energy.png``).

    Args:
        document, prediction, terrain_elevation, track_xy, field_label: as for
            `build_run_figures`.
        out_dir: folder for the PNGs; created if missing. Existing figures are replaced
            (each atomically, so a reader never sees half a file).
        dpi: resolution of the PNGs.

    Returns:
        The paths written, in the order of `FIGURE_NAMES`, then `PHYSICS_FIGURE_NAMES`.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = build_run_figures(
        document, prediction, terrain_elevation=terrain_elevation, track_xy=track_xy, field_label=field_label
    )
    return [save_figure(figure, out_dir / name, dpi) for name, figure in figures.items()]


def build_run_figures(
    document: Mapping[str, Any],
    prediction: Mapping[str, np.ndarray],
    *,
    terrain_elevation: ElevationLike | None = None,
    track_xy: np.ndarray | None = None,
    field_label: str = "science value",
) -> dict[str, Any]:
    """The run's figures, unsaved: file name to `matplotlib.figure.Figure`, in the order
    `run_figures` writes them.

    Args:
        document: the run's ``metrics.json`` content (grid or physics mode).
        prediction: the run's ``prediction.npz`` arrays: ``grid_xy_m`` (m, 2) metres,
            ``grid_cells`` (m, 2) int (row, col), ``truth``, ``mean``, ``variance`` (m,).
            ``mean`` and ``variance`` may be all NaN when the model was never fit.
        terrain_elevation: the terrain's elevation raster; when given, the trajectory is
            drawn over it instead of over the science field on the grid.
        track_xy: (n, 2) dense pose track of the chassis, metres: the path driven.
        field_label: how to label the science field's colour bar (name and units).
    """
    run = _RunView(document, prediction)
    figures = dict(
        zip(
            FIGURE_NAMES,
            (
                _maps_figure(run, field_label),
                _curves_figure(run),
                _trajectory_figure(run, terrain_elevation, track_xy, field_label),
            ),
            strict=True,
        )
    )
    if run.record.mode == "physics":
        figures[PHYSICS_FIGURE_NAMES[0]] = _legs_figure(run.record)
        if run.record.spent is not None:
            figures[PHYSICS_FIGURE_NAMES[1]] = _energy_figure(run, terrain_elevation, track_xy)
    return figures


#: The battery energy terms as the energy figure stacks them: key, label, colour.
ENERGY_TERM_STYLES = (
    ("drive_j", "drive (motors, gears, no-load)", "tab:red"),
    ("hotel_j", "hotel load", "tab:gray"),
    ("measurement_j", "measurements", "tab:green"),
    ("compute_j", "learner's computing", "tab:purple"),
    ("recovery_j", "failed legs' recovery (hotel load)", "tab:orange"),
)
#: Faults as the slope map marks them.
FAULT_MARKERS = {"stuck": "X", "timeout": "v", "tip_over": "^", "unstable": "D"}


def _energy_figure(run: _RunView, elevation: ElevationLike | None, track_xy: np.ndarray | None) -> Any:
    """RMS against battery energy and mission time, the energy's terms per sample, and the
    path over the slope map with the failed legs marked. Each panel's legend sits under it,
    where it hides no data."""
    record, spent = run.record, run.record.spent
    assert spent is not None  # build_run_figures draws this figure only then
    figure = new_figure(13.2, 5.4)
    # One subfigure per panel, so that each legend goes under its own panel.
    panels = figure.subfigures(1, 3, width_ratios=[1.0, 1.0, 1.1])
    ax_error, ax_terms, ax_map = (panel.subplots() for panel in panels)
    terms = spent.energy_terms_j
    total_kj = np.array(terms.total_j, dtype=np.float64) / 1000
    hours = np.array(spent.time_terms_s.total_s, dtype=np.float64) / 3600
    rms = run.series("rms")
    known = np.isfinite(rms) & (rms > 0)
    if known.any():
        ax_error.plot(
            total_kj[known], rms[known], "o-", ms=3, lw=1.3, color="tab:blue", label="RMS vs energy"
        )
        ax_error.set_yscale("log")
        twin = ax_error.twiny()
        twin.plot(hours[known], rms[known], ":", lw=1.0, color="tab:orange", label="RMS vs mission time")
        twin.set_xlabel("mission time (h), dotted", color="tab:orange")
        twin.tick_params(axis="x", colors="tab:orange")
        index = run.converged_index
        if index is not None and index < len(total_kj) and known[index]:
            ax_error.plot(total_kj[index], rms[index], "*", ms=13, color="tab:green", mec="black",
                          label=f"converged after {total_kj[index]:.3g} kJ")  # fmt: skip
        keys = [*ax_error.get_legend_handles_labels()[0], *twin.get_legend_handles_labels()[0]]
        panels[0].legend(handles=keys, loc="outside lower center", fontsize=8, ncol=2)
    else:
        _no_data_note(ax_error, "no model fit yet")
    budget_j = record.budget.energy_j
    if budget_j is not None:
        ax_error.axvline(budget_j / 1000, color="black", ls="--", lw=1.0)
        ax_error.text(budget_j / 1000, 0.02, " budget", transform=ax_error.get_xaxis_transform(),
                      fontsize=8, ha="left")  # fmt: skip
    ax_error.set_xlabel("battery energy spent (kJ)")
    ax_error.set_ylabel("RMS error (field units)")
    ax_error.set_title(f"error against energy (ended by {record.ended_by})")
    ax_error.grid(True, which="both", alpha=0.3)

    x = run.sample_number
    # A term that was never spent (no failed leg to recover) stays out of the stack and its legend.
    styles = [style for style in ENERGY_TERM_STYLES if style[0] != "recovery_j" or any(terms.recovery_j)]
    stacked = [np.array(getattr(terms, key), dtype=np.float64) / 1000 for key, _, _ in styles]
    ax_terms.stackplot(x, *stacked, labels=[label for _, label, _ in styles],
                       colors=[colour for _, _, colour in styles], alpha=0.8)  # fmt: skip
    ax_terms.set_xlabel("samples taken")
    ax_terms.set_ylabel("cumulative battery energy (kJ)")
    ax_terms.set_title("where the energy went")
    panels[1].legend(*ax_terms.get_legend_handles_labels(), loc="outside lower center", fontsize=8, ncol=2)
    ax_terms.grid(True, alpha=0.3)
    if run.count:
        ax_terms.set_xlim(0.5, max(run.count, 1) + 0.5)

    if elevation is not None:
        values = np.asarray(elevation.values, dtype=np.float64)
        grad_y, grad_x = np.gradient(values, elevation.dy_m, elevation.dx_m)
        slope = np.degrees(np.arctan(np.hypot(grad_x, grad_y)))
        x_min, x_max, y_min, y_max = elevation.extent_m
        half_x, half_y = elevation.dx_m / 2, elevation.dy_m / 2
        shade = ax_map.imshow(slope, origin="lower", cmap=_cmap("YlOrBr"), vmin=0,
                              vmax=max(5.0, float(np.nanpercentile(slope, 99))) if np.isfinite(slope).any() else 5.0,
                              extent=(x_min - half_x, x_max + half_x, y_min - half_y, y_max + half_y))  # fmt: skip
        panels[2].colorbar(shade, ax=ax_map, label="slope (°)", shrink=0.85)
    else:
        _no_data_note(ax_map, "no elevation raster")
    keys = _mark_run(ax_map, run, track_xy=track_xy, path=True)
    ax_map.set_xlim(run.extent[:2])
    ax_map.set_ylim(run.extent[2:])
    _label_map_axes(ax_map)
    ax_map.set_title("path over the slope map")  # the legend names the failed legs
    if keys:
        _legend_below(panels[2], keys, ncol=3)
    _suptitle(figure, run.title())
    return figure


def _legs_figure(record: MetricsDocument) -> Any:
    """Per leg: the driving slip (where the motors pushed) and the skid (where they braked
    downhill) as two series, each with the run's own line, never averaged together; and,
    where the wheels sank at all, their mean and largest sinkage. Rigid ground measures no
    sinkage: then slip is the only panel."""
    legs = [(i + 1, s.leg) for i, s in enumerate(record.samples) if isinstance(s.leg, LegReport)]
    mean = np.array([1000 * leg.sinkage_mean_m for _, leg in legs])
    largest = np.array([1000 * leg.sinkage_max_m for _, leg in legs])
    sank = bool(np.any(largest > 0))
    figure = new_figure(11.0 if sank else 7.0, 4.2)
    axes = figure.subplots(1, 2 if sank else 1, squeeze=False)[0]
    ax_slip = axes[0]
    number = np.array([n for n, _ in legs], dtype=float)

    def percent(values: list[float | None]) -> np.ndarray:
        return np.array([np.nan if v is None else 100 * v for v in values], dtype=float)

    driving = percent([leg.driving_slip for _, leg in legs])
    skid = percent([leg.skid for _, leg in legs])
    failed = [(n, leg.fault) for n, leg in legs if leg.fault]
    physics = record.physics
    for values, run_value, marker, colour, name in (
        (driving, None if physics is None else physics.driving_slip, "o", "tab:red", "driving slip"),
        (skid, None if physics is None else physics.skid, "v", "tab:blue", "skid (braking)"),
    ):
        if not np.isfinite(values).any():
            continue
        # Markers only: a leg without this kind of driving leaves a gap, not a line across it.
        ax_slip.plot(number, values, marker, color=colour, ms=5, ls="none", label=f"{name}, per leg")
        if run_value is not None:
            ax_slip.axhline(
                100 * run_value, color=colour, ls="--", lw=0.8, label=f"{name}, run: {100 * run_value:+.1f} %"
            )
    ax_slip.axhline(0.0, color="0.6", lw=0.6)
    if sank:
        ax_sink = axes[1]
        ax_sink.plot(number, mean, ".-", color="tab:brown", lw=0.8, ms=4, label="mean")
        ax_sink.plot(number, largest, ":", color="tab:brown", lw=0.8, label="largest wheel")
        ax_sink.set_ylabel("sinkage (mm)")
        ax_sink.set_title("Wheel sinkage per leg")
    for ax in axes:
        for k, (n, _fault) in enumerate(failed):
            ax.axvline(n, color="tab:purple", alpha=0.4, lw=1, label="failed leg" if k == 0 else None)
        ax.set_xlabel("sample (its leg)")
        ax.grid(alpha=0.3)
        if len(number):
            ax.legend(fontsize=8)
    if not (np.isfinite(driving).any() or np.isfinite(skid).any()):
        _no_data_note(ax_slip, "no leg drove straight at speed long enough to measure slip")
    ax_slip.set_ylabel("1 − v / (ω r) (%): slip > 0, skid < 0")
    soil = "rigid" if physics is None else physics.soil
    ax_slip.set_title(
        f"Driving slip and skid per leg on {soil}" + ("" if sank else " (the wheels did not sink)")
    )
    return figure


def grid_image(values: np.ndarray, cells: np.ndarray, shape: Sequence[int]) -> np.ndarray:
    """Scatter per-cell values onto the full lattice.

    Args:
        values: (m,) one value per planning cell.
        cells: (m, 2) int (row, col) of each cell; row 0 is south.
        shape: (rows, cols) of the lattice.
    Returns:
        (rows, cols) float64, NaN where the lattice has no cell (no data there).
    """
    image = np.full(tuple(int(n) for n in shape), np.nan)
    cells = np.asarray(cells, dtype=np.int64)
    image[cells[:, 0], cells[:, 1]] = np.asarray(values, dtype=np.float64)
    return image


class _RunView:
    """The parts of a run the figures draw, as arrays, with nulls turned into NaN."""

    def __init__(self, document: Mapping[str, Any], prediction: Mapping[str, np.ndarray]) -> None:
        self.record = record = MetricsDocument.from_json(document)
        samples = record.samples
        self.count = len(samples)
        self.sample_number = np.arange(1, self.count + 1)  # x axis: samples taken so far
        self.planned_xy = _points([s.planned_xy for s in samples])
        self.driven_xy = _points([s.xy for s in samples])
        self.reached = np.array([s.reached for s in samples], dtype=bool)
        self.seed_samples = int(record.seed_samples or 0)
        self.start_xy = _point(record.start_xy)
        self.true_min_xy = _point(record.true_min_xy)
        self.physics = record.mode == "physics" or record.physics is not None

        self.grid_xy = np.asarray(prediction["grid_xy_m"], dtype=np.float64).reshape(-1, 2)
        self.cells = np.asarray(prediction["grid_cells"], dtype=np.int64).reshape(-1, 2)
        shape = record.grid_shape
        if shape is None:  # older or hand-made documents: the lattice the cells span
            shape = (int(self.cells[:, 0].max()) + 1, int(self.cells[:, 1].max()) + 1)
        self.shape = (int(shape[0]), int(shape[1]))
        self.spacing = float(record.grid_spacing_m or _spacing_from(self.grid_xy, self.cells))
        self.truth = np.asarray(prediction["truth"], dtype=np.float64)
        self.mean = np.asarray(prediction["mean"], dtype=np.float64)
        self.variance = np.asarray(prediction["variance"], dtype=np.float64)
        self.fitted = bool(np.isfinite(self.mean).any())

        # Lattice origin: every cell satisfies xy = origin + spacing * (col, row), so the
        # median over cells is exact and ignores nothing but rounding.
        self.origin = np.median(self.grid_xy - self.spacing * self.cells[:, ::-1], axis=0)
        half = self.spacing / 2
        rows, cols = self.shape
        # imshow extent: cell centres sit on lattice nodes, so pixels reach half a cell out.
        self.extent = (
            self.origin[0] - half,
            self.origin[0] + self.spacing * (cols - 1) + half,
            self.origin[1] - half,
            self.origin[1] + self.spacing * (rows - 1) + half,
        )
        #: height / width of the grid's map, for sizing figures around equal-aspect axes.
        self.aspect = rows / cols

        index = record.convergence.index
        self.converged_index = int(index) if record.convergence.converged and index is not None else None

    def series(self, key: str) -> np.ndarray:
        """(count,) per-sample list ``key`` of the record (or its physics metrics) as float64,
        NaN for null or missing entries."""
        values = getattr(self.record, key, None)
        if values is None and self.record.physics is not None:
            values = getattr(self.record.physics, key, None)
        if not isinstance(values, Sequence):
            return np.full(self.count, np.nan)
        out = np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
        # Guard against a list of another length, so plotting never fails on shapes.
        padded = np.full(self.count, np.nan)
        padded[: min(len(out), self.count)] = out[: self.count]
        return padded

    def image(self, values: np.ndarray) -> np.ndarray:
        return grid_image(values, self.cells, self.shape)

    def title(self) -> str:
        d = self.record
        terrain = str(d.terrain)
        # A GeoTIFF terrain is named by its path; the file name is what a reader needs.
        if "/" in terrain or os.sep in terrain:
            terrain = Path(terrain).name
        strategy = str(d.strategy)
        options = d.strategy_options
        if "horizon" in options:
            strategy += f" ({options['horizon']})"
        noise = d.noise_variance
        noise_text = f", noise var {noise:g}" if isinstance(noise, (int, float)) and noise > 0 else ""
        return (
            f"{terrain} | model {d.model} | strategy {strategy} | {d.mode} mode | seed {d.seed}{noise_text}"
        )


def _points(items: Sequence[Any]) -> np.ndarray:
    """(n, 2) float64 from a list of [x, y] (None → NaN row)."""
    out = np.full((len(items), 2), np.nan)
    for i, item in enumerate(items):
        if item is not None:
            out[i] = np.asarray(item, dtype=np.float64)[:2]
    return out


def _point(item: Any) -> np.ndarray | None:
    return None if item is None else np.asarray(item, dtype=np.float64)[:2]


def _spacing_from(grid_xy: np.ndarray, cells: np.ndarray) -> float:
    """Lattice spacing from two cells in different columns (fallback when not recorded)."""
    cols = cells[:, 1]
    if cols.max() == cols.min():
        return 1.0
    a, b = int(np.argmin(cols)), int(np.argmax(cols))
    return float((grid_xy[b, 0] - grid_xy[a, 0]) / (cols[b] - cols[a]))


def new_figure(width_in: float, height_in: float) -> Any:
    """A standalone figure with an Agg canvas: no pyplot, no backend switch."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save_figure(figure: Any, path: Path, dpi: int) -> Path:
    """Render to a temporary file beside ``path``, then rename it into place."""
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=dpi, format="png")
    return path


def _cmap(name: str) -> Any:
    from matplotlib import colormaps

    return colormaps[name].with_extremes(bad=(0.0, 0.0, 0.0, 0.0))


def _finite_range(*arrays: np.ndarray) -> tuple[float, float]:
    finite = np.concatenate([a[np.isfinite(a)].ravel() for a in arrays])
    if finite.size == 0:
        return 0.0, 1.0
    low, high = float(finite.min()), float(finite.max())
    if high <= low:  # a constant map still needs a non-empty colour range
        pad = max(abs(low) * 1e-3, 1e-12)
        low, high = low - pad, high + pad
    return low, high


def _metres(value: float) -> str:
    """A distance for a caption: three significant digits, no exponent below 1 km."""
    return f"{value:.0f} m" if abs(value) >= 100 else f"{value:.3g} m"


def _log_norm(image: np.ndarray, *, min_decades: float = 2.0) -> Any:
    """A log colour scale when the positive values span ``min_decades`` or more, else None.

    A GP's variance collapses by orders of magnitude near its samples; on a linear scale
    everything but the far corners would be one colour.
    """
    from matplotlib.colors import LogNorm

    positive = image[np.isfinite(image) & (image > 0)]
    if positive.size == 0:
        return None
    low, high = float(positive.min()), float(positive.max())
    if high < low * 10**min_decades:
        return None
    # Zeros (exact interpolation) would be masked as missing; clip them to the floor instead.
    return LogNorm(low, high, clip=True)


def _label_map_axes(ax: Any, *, left: bool = True, bottom: bool = True) -> None:
    ax.set_aspect("equal")
    # Shows through the transparent pixels of cells without data.
    ax.patch.set_facecolor("white")
    ax.patch.set_hatch(MISSING_HATCH)
    ax.patch.set_edgecolor(MISSING_HATCH_COLOUR)
    if bottom:
        ax.set_xlabel("x east (m)")
    if left:
        ax.set_ylabel("y north (m)")


#: What `_mark_run` draws on a map, with its layer (zorder): above the background and its
#: contours (1), the path above the planned legs so that it shows where they coincide, the
#: samples above the path, the single points above everything.
_MARK_LAYERS = {"planned": 3, "path": 4, "samples": 5, "misses": 6, "points": 7}
#: The pose track: the path the chassis drove, drawn over the planned legs.
TRACK_STYLE = {"color": "tab:red", "linewidth": 1.8}


def _mark_run(ax: Any, run: _RunView, *, track_xy: np.ndarray | None = None, path: bool = False) -> list[Any]:
    """Draw the run's marks on a map and return their legend keys, one per kind drawn.

    Every map gets the samples (seed samples hollow, chosen samples filled), the start and
    the true minimum. With ``path`` also the planned legs, the path driven (the pose track
    ``track_xy`` (n, 2) metres where there is one, else the chords between the samples),
    the unreached waypoints, the failed legs and the last sample.
    """
    from matplotlib import patheffects
    from matplotlib.lines import Line2D

    def key(label: str, **style: Any) -> None:
        keys.append(Line2D([], [], linestyle=style.pop("linestyle", "none"), label=label, **style))

    keys: list[Any] = []
    xy = run.driven_xy
    if path and run.count:
        ax.plot(run.planned_xy[:, 0], run.planned_xy[:, 1], color="white", linewidth=2.6,
                linestyle=(0, (4, 2)), marker="o", markersize=7, markerfacecolor="none",
                markeredgecolor="white", markeredgewidth=1.3, zorder=_MARK_LAYERS["planned"],
                gid="planned")  # fmt: skip
        key("planned waypoints", color="white", linestyle=(0, (4, 2)), linewidth=2.6, marker="o",
            markersize=7, markerfacecolor="none", markeredgecolor="white")  # fmt: skip
    if path and track_xy is not None and len(track_xy):
        track = np.asarray(track_xy, dtype=np.float64).reshape(-1, 2)
        ax.plot(track[:, 0], track[:, 1], zorder=_MARK_LAYERS["path"], gid="pose track", **TRACK_STYLE)
        key("pose track (driven)", linestyle="-", **TRACK_STYLE)
    elif path and run.count:
        ax.plot(xy[:, 0], xy[:, 1], zorder=_MARK_LAYERS["path"], gid="chords", **TRACK_STYLE)
        key("driven (chords between samples)", linestyle="-", **TRACK_STYLE)

    seed = min(run.seed_samples, run.count)
    if seed:
        hollow = ax.scatter(xy[:seed, 0], xy[:seed, 1], s=20, facecolors="none", edgecolors="white",
                            linewidths=1.1, zorder=_MARK_LAYERS["samples"])  # fmt: skip
        # A dark halo keeps a white ring visible over the bright end of every colour map.
        hollow.set_path_effects([patheffects.withStroke(linewidth=2.4, foreground="black")])
        key("seed samples", marker="o", markersize=5, markerfacecolor="none", markeredgecolor="white",
            markeredgewidth=1.1, path_effects=[patheffects.withStroke(linewidth=2.4, foreground="black")])  # fmt: skip
    if run.count > seed:
        ax.scatter(xy[seed:, 0], xy[seed:, 1], s=14, c="white", edgecolors="black", linewidths=0.5,
                   zorder=_MARK_LAYERS["samples"])  # fmt: skip
        key("chosen samples", marker="o", markersize=4.5, markerfacecolor="white", markeredgecolor="black")

    if path and run.count:
        missed = ~run.reached
        if missed.any():
            # A yellow cross over a wider black one: visible on light and dark ground alike.
            for colour, width in (("black", 2.2), ("yellow", 1.0)):
                ax.scatter(run.planned_xy[missed, 0], run.planned_xy[missed, 1], marker="x", s=70,
                           color=colour, linewidths=width, zorder=_MARK_LAYERS["misses"])  # fmt: skip
            key(f"unreached waypoint ({int(missed.sum())})", marker="x", color="yellow",
                markeredgecolor="black", markersize=8)  # fmt: skip
        legs = [s.leg for s in run.record.samples]
        for fault, marker in FAULT_MARKERS.items():
            where = [i for i, leg in enumerate(legs) if isinstance(leg, LegReport) and leg.fault == fault]
            if where:
                ax.scatter(xy[where, 0], xy[where, 1], marker=marker, s=60, color="tab:purple",
                           edgecolors="white", linewidths=0.8, zorder=_MARK_LAYERS["misses"])  # fmt: skip
                key(f"{fault.replace('_', ' ')} ({len(where)})", marker=marker, color="tab:purple",
                    markeredgecolor="white", markersize=8)  # fmt: skip
        ax.plot(*xy[-1], marker="s", markersize=8, color="tab:red", markeredgecolor="white",
                zorder=_MARK_LAYERS["points"])  # fmt: skip
        key("last sample", marker="s", color="tab:red", markeredgecolor="white", markersize=8)

    start = run.start_xy if run.start_xy is not None else (xy[0] if run.count else None)
    if start is not None:
        ax.plot(*start, marker="*", markersize=14, color="gold", markeredgecolor="black",
                zorder=_MARK_LAYERS["points"])  # fmt: skip
        key("start", marker="*", color="gold", markeredgecolor="black", markersize=12)
    if run.true_min_xy is not None:
        ax.plot(*run.true_min_xy, marker="P", markersize=10, color="cyan", markeredgecolor="black",
                zorder=_MARK_LAYERS["points"])  # fmt: skip
        key("true minimum", marker="P", color="cyan", markeredgecolor="black", markersize=9)
    return keys


def _legend_below(owner: Any, keys: list[Any], *, ncol: int) -> Any:
    """A legend under a figure's or subfigure's panels, where it covers no data; the grey
    frame keeps the white keys legible. The constrained layout makes room for it."""
    legend = owner.legend(handles=keys, loc="outside lower center", ncol=max(1, min(ncol, len(keys))),
                          fontsize=8, facecolor="0.6", framealpha=1.0)  # fmt: skip
    legend.get_frame().set_edgecolor("0.3")
    return legend


def _suptitle(figure: Any, text: str, *, fontsize: float = 11) -> Any:
    """The figure's title, each line wrapped where it would be wider than the figure: after
    a ``|`` or a comma if it can, else at a space. A title is never cut at the edges."""
    title = figure.suptitle(text, fontsize=fontsize)
    renderer = figure.canvas.get_renderer()
    limit_px = 0.97 * figure.bbox.width

    def fits(candidate: str) -> bool:
        title.set_text(candidate)
        return title.get_window_extent(renderer).width <= limit_px

    lines: list[str] = []
    for line in text.split("\n"):
        current = ""
        # Pieces end at a separator; a piece too wide on its own is split into words.
        for piece in re.split(r"(?<=[|,]) ", line):
            for word in [piece] if fits(piece) else piece.split(" "):
                joined = f"{current} {word}" if current else word
                if current and not fits(joined):
                    lines.append(current)
                    current = word
                else:
                    current = joined
        lines.append(current)
    title.set_text("\n".join(lines))
    return title


def _no_data_note(ax: Any, text: str) -> None:
    ax.text(
        0.5,
        0.5,
        text,
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize=11,
        bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.5"},
        zorder=5,
    )


def _maps_figure(run: _RunView, field_label: str) -> Any:
    """Paper Figs 5-7: truth, mean, variance and |error| over the planning grid."""
    from matplotlib.colors import Normalize

    figure = new_figure(10.0, 2 * 3.8 * run.aspect + 1.4)
    axes = figure.subplots(2, 2, sharex=True, sharey=True)
    truth = run.image(run.truth)
    mean = run.image(run.mean)
    variance = run.image(run.variance)
    error = np.abs(mean - truth)

    # Truth and prediction share one colour scale, or their colours could not be compared.
    # The scale is the truth's; a prediction that overshoots it shows as the end colours,
    # which the colour bar's arrows then admit.
    low, high = _finite_range(truth)
    over = run.fitted and np.nanmax(mean) > high
    under = run.fitted and np.nanmin(mean) < low
    extend = {(False, False): "neither", (True, False): "max", (False, True): "min"}.get(
        (over, under), "both"
    )

    panels = [
        (axes[0, 0], truth, "truth", FIELD_CMAP, (low, high), field_label, "neither"),
        (axes[0, 1], mean, "prediction (mean)", FIELD_CMAP, (low, high), field_label, extend),
        (
            axes[1, 0],
            variance,
            "uncertainty (variance)",
            VARIANCE_CMAP,
            "log",
            "predictive variance",
            "neither",
        ),
        (axes[1, 1], error, "absolute error |mean − truth|", ERROR_CMAP, None, "absolute error", "neither"),
    ]
    for ax, image, title, cmap, limits, label, arrows in panels:
        norm = _log_norm(image) if limits == "log" else None
        if norm is None:
            vmin, vmax = limits if isinstance(limits, tuple) else _finite_range(image)
            norm = Normalize(vmin, vmax)
        shown = ax.imshow(
            image,
            origin="lower",  # row 0 is south
            extent=run.extent,
            cmap=_cmap(cmap),
            norm=norm,
            interpolation="nearest",  # one flat pixel per planning cell, as the model sees it
        )
        colorbar = figure.colorbar(shown, ax=ax, label=label, shrink=0.85, extend=arrows)
        ax.set_title(title)
        keys = _mark_run(ax, run)  # the same marks on every panel: one legend for all
        if image is not truth and not run.fitted:
            _no_data_note(ax, "no model fit yet")
            colorbar.set_ticks([])  # a scale for nothing would only mislead
    for (row, col), ax in np.ndenumerate(axes):
        _label_map_axes(ax, left=col == 0, bottom=row == 1)
        ax.set_xlim(run.extent[:2])
        ax.set_ylim(run.extent[2:])

    summary = f"after {run.count} samples"
    rms = run.series("rms")
    if run.count and np.isfinite(rms[-1]):
        summary += f": RMS error {rms[-1]:.3g}, mean variance {run.series('mean_variance')[-1]:.3g}"
    location = run.record.min_location_error_m
    if isinstance(location, (int, float)) and math.isfinite(location):
        summary += f", minimum located {_metres(location)} off"
    if len(run.cells) < run.shape[0] * run.shape[1]:
        from matplotlib.patches import Patch

        keys.append(Patch(facecolor="white", edgecolor=MISSING_HATCH_COLOUR, hatch=MISSING_HATCH,
                          label="no data"))  # fmt: skip
    _legend_below(figure, keys, ncol=len(keys))
    _suptitle(figure, f"{run.title()}\n{summary}")
    return figure


def _curves_figure(run: _RunView) -> Any:
    """RMS error and mean variance vs samples (log y), and distance travelled."""
    figure = new_figure(11.0, 4.6)
    ax_error, ax_distance = figure.subplots(1, 2)
    x = run.sample_number
    rms = run.series("rms")
    spread = run.series("mean_variance")

    if run.seed_samples > 1:
        # Before the seed samples are in there is no model, hence no curve: say why.
        for ax in (ax_error, ax_distance):
            ax.axvspan(0.5, min(run.seed_samples, max(run.count, 1)) + 0.5, color="0.92", zorder=0)
        ax_error.text(
            0.5 + min(run.seed_samples, max(run.count, 1)) / 2,
            0.98,
            "seed\nsamples",
            transform=ax_error.get_xaxis_transform(),
            ha="center",
            va="top",
            fontsize=8,
            color="0.4",
        )

    plotted = False
    for values, label, colour, marker in (
        (rms, "RMS error (Eq. 1)", "tab:blue", "o"),
        (spread, "mean predictive variance", "tab:purple", "s"),
    ):
        # Log axes cannot show zero or negative values; leave those out rather than fail.
        positive = np.where(values > 0, values, np.nan)
        if np.isfinite(positive).any():
            ax_error.plot(x, positive, marker=marker, markersize=3, linewidth=1.4, color=colour, label=label)
            plotted = True
    if plotted:
        ax_error.set_yscale("log")
    else:
        _no_data_note(ax_error, "no model fit yet")
        ax_error.set_yticks([])
    ax_error.set_xlabel("samples taken")
    ax_error.set_ylabel("RMS error, mean variance (field units, units²)")
    ax_error.set_title("learning curves")
    ax_error.grid(True, which="major", alpha=0.4)
    ax_error.grid(True, which="minor", alpha=0.15)

    index = run.converged_index
    if index is not None and index < run.count:
        for ax in (ax_error, ax_distance):
            ax.axvline(index + 1, color="tab:green", linestyle="--", linewidth=1.2, zorder=1)
        if np.isfinite(rms[index]) and rms[index] > 0:
            ax_error.plot(
                index + 1,
                rms[index],
                marker="*",
                markersize=13,
                color="tab:green",
                markeredgecolor="black",
                linestyle="none",
                label=f"converged at sample {index + 1} (e = {rms[index]:.3g})",
                zorder=4,
            )
    elif run.count:
        ax_error.plot([], [], linestyle="none", label="not converged (2 % settling)")
    if plotted or index is not None:
        ax_error.legend(loc="upper right", fontsize=8)

    # The grid's chords are the paper's distance; physics adds the path the rover drove.
    distances = dict(_GRID_DISTANCES)
    if run.physics:
        distances.update(_PHYSICS_DISTANCES)
    for key, (label, colour, style) in distances.items():
        values = run.series(key)
        if np.isfinite(values).any():
            ax_distance.plot(x, values, linestyle=style, linewidth=1.5, color=colour, label=label)
    ax_distance.set_xlabel("samples taken")
    ax_distance.set_ylabel("cumulative distance (m)")
    ax_distance.set_title("distance: grid vs physical" if run.physics else "distance on the grid")
    ax_distance.grid(True, alpha=0.4)
    if ax_distance.get_lines():
        ax_distance.legend(loc="upper left", fontsize=8)
    if run.physics:
        facts = []
        physics = run.record.physics
        # Driving slip and skid apart: one number over both would average opposite signs.
        for name, key in (("driving slip", "driving_slip"), ("skid", "skid")):
            value = None if physics is None else getattr(physics, key)
            if isinstance(value, (int, float)) and math.isfinite(value):
                facts.append(f"{name} {value:+.1%}")
        reached = None if physics is None else physics.waypoints_reached
        if isinstance(reached, (int, float)) and math.isfinite(reached):
            facts.append(f"waypoints reached {reached:.0%}")
        energy = run.series("energy_j")
        if run.count and np.isfinite(energy[-1]):
            facts.append(f"energy {energy[-1]:.3g} J")
        if facts:
            ax_distance.text(
                0.98,
                0.03,
                ", ".join(facts),
                transform=ax_distance.transAxes,
                ha="right",
                va="bottom",
                fontsize=8,
            )
    for ax in (ax_error, ax_distance):
        ax.set_xlim(0.5, max(run.count, 1) + 0.5)
    _suptitle(figure, run.title())
    return figure


def _trajectory_figure(
    run: _RunView, elevation: ElevationLike | None, track_xy: np.ndarray | None, field_label: str
) -> Any:
    """Overhead map: planned waypoints and driven path over the field or the terrain."""
    figure = new_figure(8.0, 6.0 * run.aspect + 1.6)
    ax = figure.subplots()
    if elevation is not None:
        values = np.asarray(elevation.values, dtype=np.float64)
        x_min, x_max, y_min, y_max = elevation.extent_m
        half_x, half_y = elevation.dx_m / 2, elevation.dy_m / 2
        background = ax.imshow(
            values,
            origin="lower",
            extent=(x_min - half_x, x_max + half_x, y_min - half_y, y_max + half_y),
            cmap=_cmap(ELEVATION_CMAP),
            interpolation="bilinear",
        )
        figure.colorbar(background, ax=ax, label="elevation (m)", shrink=0.8)
        # Contours make slopes readable where colour alone only shows height.
        if np.isfinite(values).sum() > 3 and np.nanmax(values) > np.nanmin(values):
            ax.contour(
                np.linspace(x_min, x_max, values.shape[1]),
                np.linspace(y_min, y_max, values.shape[0]),
                values,
                levels=12,
                colors="white",
                linewidths=0.5,
                alpha=0.45,
                zorder=1,
            )
    else:
        background = ax.imshow(
            run.image(run.truth),
            origin="lower",
            extent=run.extent,
            cmap=_cmap(FIELD_CMAP),
            interpolation="nearest",
        )
        figure.colorbar(background, ax=ax, label=f"{field_label} (truth)", shrink=0.8)
    # Keep the view on the planning grid even when the elevation raster has a margin.
    ax.set_xlim(run.extent[:2])
    ax.set_ylim(run.extent[2:])

    keys = _mark_run(ax, run, track_xy=track_xy, path=True)
    _label_map_axes(ax)
    _legend_below(figure, keys, ncol=3)
    where = "terrain elevation" if elevation is not None else "science field on the grid"
    _suptitle(figure, f"{run.title()}\ntrajectory over the {where}, {run.count} samples")
    return figure


def comparison_figure(
    documents: Sequence[Mapping[str, Any]], labels: Sequence[str], path: Path, *, dpi: int = 120
) -> Path:
    """One figure comparing strategies and models over seeds: ``comparison.png``.

    Left: RMS error against samples, mean over seeds with the range shaded, one line per
    strategy × model (a run that a budget ended early counts up to its last sample). Right:
    distance until the end of the run in metres, grid and (physics) driven, mean ± sd over
    seeds.

    Args:
        documents: run documents (``metrics.json`` contents).
        labels: the strategy label of each document, same order.
        path: the PNG to write.
    """
    figure = new_figure(13.0, 5.0)
    curves, bars = figure.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    records = [MetricsDocument.from_json(document) for document in documents]
    groups: dict[tuple[str, str], list[MetricsDocument]] = {}
    for record, label in zip(records, labels, strict=True):
        groups.setdefault((label, str(record.model)), []).append(record)
    from matplotlib import colormaps

    palette = colormaps["tab10"]
    models = list(dict.fromkeys(model for _, model in groups))  # line style per model, first seen first
    names = []
    for k, ((label, model), group) in enumerate(groups.items()):
        # Runs a budget ended early have fewer samples: each seed counts up to where it ended.
        longest = max(len(d.rms) for d in group)
        errors = np.full((len(group), longest), np.nan)
        for row, d in zip(errors, group, strict=True):
            row[: len(d.rms)] = [np.nan if e is None else e for e in d.rms]
        x = np.arange(1, longest + 1)
        colour = palette(k % 10)
        style = ("-", "--", ":", "-.")[models.index(model) % 4]
        with warnings.catch_warnings():
            # Samples before the first fit have no error in any seed: NaN, as intended.
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, low, high = (f(errors, axis=0) for f in (np.nanmean, np.nanmin, np.nanmax))
        curves.plot(x, mean, style, color=colour, label=f"{label} · {model.upper()}")
        if len(group) > 1:
            curves.fill_between(x, low, high, color=colour, alpha=0.15)
        names.append(f"{label}\n{model.upper()}")
        grid = [d.grid_distance_m[-1] for d in group]
        bars.bar(k - 0.2, np.mean(grid), 0.4, yerr=np.std(grid), color=colour, alpha=0.55, capsize=3)
        physical = [d.physics for d in group]
        if all(p is not None for p in physical):
            driven = [p.physical_distance_m[-1] for p in physical]
            bars.bar(k + 0.2, np.mean(driven), 0.4, yerr=np.std(driven), color=colour, capsize=3, hatch="//")
    curves.set_yscale("log")
    curves.set_xlabel("sample")
    curves.set_ylabel("RMS error over the grid")
    curves.grid(True, which="both", alpha=0.3)
    curves.legend(fontsize=8, ncol=2)
    bars.set_xticks(range(len(names)), names, fontsize=8)
    bars.set_ylabel("distance travelled (m)")
    bars.set_title("grid distance (light) and driven distance (hatched)", fontsize=10)
    first = records[0]
    figure.suptitle(f"{first.terrain} | {first.mode} mode | {len({d.seed for d in records})} seed(s)")
    return save_figure(figure, path, dpi)


def suggestion_map(
    path: Path,
    *,
    grid_xy_m: np.ndarray,
    cells: np.ndarray,
    shape: Sequence[int],
    mean: np.ndarray | None,
    variance: np.ndarray | None,
    samples_xy_m: np.ndarray,
    rover_xy_m: np.ndarray,
    suggestions_xy_m: np.ndarray,
    field_label: str,
    title: str,
    dpi: int = 110,
) -> Path:
    """``rover-sim suggest``'s map: the model's mean and variance on the planning lattice
    (blank before the first fit), with the measurements, the rover and the numbered
    suggestions, in the DEM's map coordinates.

    Args:
        grid_xy_m: (m, 2) cell centres, metres in the DEM's CRS; ``cells`` (m, 2) their
            (row, col), ``shape`` the lattice's (rows, cols).
        mean, variance: (m,) the prediction on the cells, or None.
        samples_xy_m: (n, 2) the measurements; rover_xy_m: (2,); suggestions_xy_m: (k, 2).
    """
    from matplotlib.colors import Normalize

    grid_xy_m = np.asarray(grid_xy_m, dtype=np.float64)
    spacing = _spacing_from(grid_xy_m, np.asarray(cells))
    x0 = float(np.min(grid_xy_m[:, 0])) - spacing / 2
    y0 = float(np.min(grid_xy_m[:, 1])) - spacing / 2
    rows, cols = (int(n) for n in shape)
    first_col, first_row = int(np.min(cells[:, 1])), int(np.min(cells[:, 0]))
    extent = (
        x0 - first_col * spacing,
        x0 + (cols - first_col) * spacing,
        y0 - first_row * spacing,
        y0 + (rows - first_row) * spacing,
    )
    figure = new_figure(10.0, 5.0)
    axes = figure.subplots(1, 2, sharex=True, sharey=True)
    panels = [
        (axes[0], mean, "prediction (mean)", FIELD_CMAP, field_label, False),
        (axes[1], variance, "uncertainty (variance)", VARIANCE_CMAP, "predictive variance", True),
    ]
    for ax, values, label, cmap, bar, log in panels:
        if values is not None:
            image = grid_image(values, cells, shape)
            norm = (_log_norm(image) if log else None) or Normalize(*_finite_range(image))
            shown = ax.imshow(image, origin="lower", extent=extent, cmap=_cmap(cmap), norm=norm,
                              interpolation="nearest")  # fmt: skip
            figure.colorbar(shown, ax=ax, label=bar, shrink=0.85)
        else:
            _no_data_note(ax, "no model fit yet")
        ax.set_title(label)
        samples = np.asarray(samples_xy_m, dtype=np.float64).reshape(-1, 2)
        ax.scatter(samples[:, 0], samples[:, 1], s=14, c="white", edgecolors="black", linewidths=0.6,
                   label="measurements", zorder=5)  # fmt: skip
        ax.scatter([rover_xy_m[0]], [rover_xy_m[1]], marker="^", s=90, c="tab:red", edgecolors="black",
                   label="rover", zorder=7)  # fmt: skip
        suggestions = np.asarray(suggestions_xy_m, dtype=np.float64).reshape(-1, 2)
        if len(suggestions):
            ax.plot(
                np.r_[rover_xy_m[0], suggestions[:, 0]], np.r_[rover_xy_m[1], suggestions[:, 1]],
                color="tab:orange", linewidth=1.2, zorder=6,
            )  # fmt: skip
            ax.scatter(suggestions[:, 0], suggestions[:, 1], marker="*", s=160, c="tab:orange",
                       edgecolors="black", label="suggestions", zorder=8)  # fmt: skip
            for order, (x, y) in enumerate(suggestions, start=1):
                ax.annotate(str(order), (x, y), xytext=(5, 5), textcoords="offset points", fontsize=9,
                            fontweight="bold", zorder=9)  # fmt: skip
        _label_map_axes(ax, left=ax is axes[0])
        ax.set_xlabel("x (m, the DEM's CRS)")
        if ax is axes[0]:
            ax.set_ylabel("y (m, the DEM's CRS)")
        ax.set_xlim(extent[:2])
        ax.set_ylim(extent[2:])
    handles, labels = axes[0].get_legend_handles_labels()
    _legend_below(figure, handles, ncol=len(handles))
    _suptitle(figure, title)
    return save_figure(figure, path, dpi)
