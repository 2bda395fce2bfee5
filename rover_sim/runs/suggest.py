"""``rover-sim suggest``: the learner on measurements taken in the field.

Given the measurements so far (a CSV), the DEM and where the rover is, fit the configured
model and propose the next waypoint (or the next N) with the configured strategy, exactly
as a ``--mode grid --dem`` run would at that point: the terrain, the orbital map, the model
and the strategy are assembled by `rover_sim.runs.run.start_run` from the same run options,
and the measurements are booked into its `rover_sim.episode.Episode` one by one
(`Episode.record`), which fits after each from the seed samples on, as a run does. The
strategy is asked for a waypoint before each measurement too, as in a run, so a strategy
with state (a science-blind path's place along it, the seeding walk's random draws) is
where a run's would be. Feeding it a recorded grid run's samples therefore gives that
run's next waypoint (tests/test_suggest.py holds it to that).

Coordinates: the CSV and ``--at`` are in the DEM's CRS (x, y in metres) or in longitude
and latitude (degrees) on the DEM's body, which PROJ converts to it (`_dem_crs`).
Inside, positions are the terrain's frame (the DEM's less ``terrain.origin_world_m``), as
in a run. Outputs are in the DEM's CRS. docs/suggest.md says what is accepted, what is
rejected and why, and what each output holds.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rover_sim.errors import UserError
from rover_sim.registry import options_of
from rover_sim.runs.options import RunConfig
from terrains.base import Projection, Raster, Terrain

__all__ = [
    "COORDINATE_COLUMNS",
    "SAME_POINT_M",
    "SUGGEST_FILES",
    "Measurement",
    "MeasurementTable",
    "Rejection",
    "Suggestion",
    "SuggestResult",
    "lattice_raster",
    "parse_position",
    "read_measurements",
    "suggest",
    "write_suggestions",
]

#: The header names accepted for each kind of coordinates (lower case; first is canonical).
COORDINATE_COLUMNS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "map": (("x",), ("y",)),
    "lon_lat": (("lon", "longitude"), ("lat", "latitude")),
}
VALUE_COLUMNS = ("value",)
#: Two measurements closer than this are of the same point, metres.
SAME_POINT_M = 1e-3
#: What ``rover-sim suggest`` writes into its output folder.
SUGGEST_FILES = (
    "suggest.json",
    "suggestions.geojson",
    "prediction.npz",
    "mean.tif",
    "variance.tif",
    "map.png",
)
#: How many rejections a summary line quotes.
QUOTED = 3


@dataclass(frozen=True)
class Measurement:
    """One accepted row: ``row`` its line in the file (the header is line 1), ``xy_map_m``
    where it was taken in the DEM's CRS, metres, and the measured ``value``."""

    row: int
    xy_map_m: tuple[float, float]
    value: float


@dataclass(frozen=True)
class Rejection:
    """One row left out: its line, why, and the row as read (column -> text)."""

    row: int
    reason: str
    fields: dict[str, str]


@dataclass(frozen=True)
class MeasurementTable:
    """A measurements CSV as read (`read_measurements`).

    Attributes:
        path: the file.
        coordinates: "map" (x, y in the DEM's CRS, metres) or "lon_lat" (degrees).
        columns: the header's names of the two coordinates and the value, as written.
        ignored_columns: other columns of the header, not read.
        accepted: the usable rows, in the file's order (the order they were taken).
        rejected: the rows left out, with their reasons.
    """

    path: str
    coordinates: str
    columns: tuple[str, str, str]
    ignored_columns: tuple[str, ...]
    accepted: tuple[Measurement, ...]
    rejected: tuple[Rejection, ...]


@functools.lru_cache(maxsize=8)
def _crs_of(projection: Projection) -> Any:
    from terrains.geotiff import crs_of_projection
    from terrains.rasters import lon_lat_crs_of

    crs = crs_of_projection(projection)
    lon_lat_crs_of(crs)  # raises when the CRS states no body to take degrees on
    return crs


def _dem_crs(terrain: Terrain) -> Any:
    """GDAL's CRS of the DEM (`terrains.geotiff.crs_of_projection`), in which PROJ places
    longitudes and latitudes on the CRS's own body (`terrains.rasters.map_xy_m_of_lon_lat`).

    Raises:
        TerrainError: the DEM states no CRS, or one with no body (no ellipsoid).
    """
    from terrains.base import TerrainError

    projection = terrain.projection
    if projection is None or projection.kind == "unknown":
        stated = "no CRS" if projection is None else "map coordinates in metres but no named projection"
        raise TerrainError(
            f"the DEM states {stated}, so longitude and latitude cannot be placed on it; give x and y in "
            "the DEM's own metres, or a DEM whose CRS states its projection"
        )
    return _crs_of(projection)


def _map_xy(terrain: Terrain, coordinates: str, first: float, second: float) -> tuple[float, float]:
    """(x, y) in the DEM's CRS of a pair in ``coordinates`` (lon/lat: degrees, by PROJ)."""
    if coordinates == "map":
        return float(first), float(second)
    from terrains.rasters import map_xy_m_of_lon_lat

    return map_xy_m_of_lon_lat(_dem_crs(terrain), first, second)


def _geographic_problem(longitude: float, latitude: float) -> str | None:
    if not -90.0 <= latitude <= 90.0:
        return f"latitude {latitude:g} is not in [-90, 90] degrees"
    if not -180.0 <= longitude <= 360.0:
        return f"longitude {longitude:g} is not in [-180, 360] degrees"
    return None


def _swath_problem(terrain: Terrain, xy_map_m: tuple[float, float]) -> str | None:
    """Why a point in the DEM's CRS lies in no planning cell, else None.

    A point belongs to the cell whose square (one spacing wide, centred on the cell) holds
    it: the cells a run samples. Beyond them the model would see a measurement no cell
    stands for, and a cell that stands for it would be marked sampled wrongly.
    """
    local = np.asarray(xy_map_m, dtype=np.float64) - terrain.origin_world_m
    half = terrain.grid_spacing_m / 2 * (1 + 1e-9)
    offsets = np.abs(terrain.grid_xy_m - local)
    if np.any(np.all(offsets <= half, axis=1)):
        return None
    ox, oy = terrain.origin_world_m
    x_min, x_max, y_min, y_max = terrain.bounds_m
    span = (
        f"the planning cells span x {x_min + ox:.6g}..{x_max + ox:.6g}, y {y_min + oy:.6g}..{y_max + oy:.6g} m "
        f"in the DEM's CRS, each {terrain.grid_spacing_m:g} m square"
    )
    inside = x_min - half <= local[0] <= x_max + half and y_min - half <= local[1] <= y_max + half
    where = f"({xy_map_m[0]:.6g}, {xy_map_m[1]:.6g})"
    if inside:
        return (
            f"{where} lies in a lattice cell without data (the DEM or science raster has none there); {span}"
        )
    return f"{where} is off the planning swath: {span} (--swath-m and --spacing-m set them)"


def _header(names: list[str], path: Path) -> tuple[str, dict[str, int], tuple[str, ...]]:
    """The coordinates' kind, the column index of x/y (or lon/lat) and value, and the
    columns not read; UserError for a header without them."""
    normal = [name.strip().lower() for name in names]
    repeated = sorted({n for n in normal if normal.count(n) > 1 and n})
    accepted = "x,y,value (metres in the DEM's CRS) or lon,lat,value (degrees; also longitude,latitude)"
    if repeated:
        raise UserError(
            f"{path}: the header names {', '.join(map(repr, repeated))} more than once; expected {accepted}"
        )
    found = {}
    for kind, (firsts, seconds) in COORDINATE_COLUMNS.items():
        first = next((normal.index(n) for n in firsts if n in normal), None)
        second = next((normal.index(n) for n in seconds if n in normal), None)
        if first is not None and second is not None:
            found[kind] = (first, second)
    value = next((normal.index(n) for n in VALUE_COLUMNS if n in normal), None)
    if len(found) > 1:
        raise UserError(f"{path}: the header has both x,y and lon,lat columns; give one pair ({accepted})")
    if not found or value is None:
        raise UserError(f"{path}: the header {','.join(names)!r} lacks the columns {accepted}")
    kind, (first, second) = next(iter(found.items()))
    used = {first, second, value}
    ignored = tuple(names[i] for i in range(len(names)) if i not in used)
    return kind, {"first": first, "second": second, "value": value}, ignored


def read_measurements(path: str | Path, terrain: Terrain) -> MeasurementTable:
    """Read a measurements CSV against ``terrain`` (the DEM's, `rover_sim.runs.run.load_terrain`).

    The header names the columns: ``x,y,value`` (metres in the DEM's CRS) or
    ``lon,lat,value`` (degrees, east positive; ``longitude,latitude`` too), in any order
    and case; other columns are ignored (and listed). Rows are the measurements in the
    order they were taken; blank lines are skipped.

    A row is rejected, with its reason, when it has the wrong number of fields, a
    coordinate or value that is not a finite number (NaN, inf, text), a latitude or
    longitude out of range, a point in no planning cell (off the DEM's swath, or in a
    cell without data), or the same point and value as an earlier row (a copy: the first
    is kept).

    Raises:
        UserError: an unreadable file; a header without the columns; longitude and
            latitude on a DEM whose CRS cannot take them; two rows that give the same
            point different values (which to keep is the user's call); rows given but
            none usable (with a hint where every one is off the swath: a CRS mismatch).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise UserError(f"measurements file {str(path)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as error:
        raise UserError(f"cannot read measurements file {str(path)!r}: {error}") from None
    reader = csv.reader(text.splitlines())
    names = next((row for row in reader if any(cell.strip() for cell in row)), None)
    if names is None:
        raise UserError(f"{path}: the file is empty; expected a header line x,y,value or lon,lat,value")
    kind, index, ignored = _header(names, path)
    if kind == "lon_lat":
        from terrains.base import TerrainError

        try:
            _dem_crs(terrain)
        except TerrainError as error:  # the DEM's CRS cannot take lon/lat
            raise UserError(f"{path} gives lon,lat: {error}") from None
    columns = (names[index["first"]].strip(), names[index["second"]].strip(), names[index["value"]].strip())
    accepted: list[Measurement] = []
    rejected: list[Rejection] = []
    for row in reader:
        line = reader.line_num
        if not any(cell.strip() for cell in row):
            continue
        fields = {names[i].strip(): cell for i, cell in enumerate(row) if i < len(names)}
        if len(row) != len(names):
            rejected.append(Rejection(line, f"has {len(row)} fields, the header {len(names)}", fields))
            continue
        numbers, problem = [], None
        for key, name in zip(("first", "second", "value"), columns, strict=True):
            raw = row[index[key]].strip()
            try:
                number = float(raw)
            except ValueError:
                problem = f"{name} {raw!r} is not a number"
                break
            if not math.isfinite(number):
                problem = f"{name} is {raw!r}, not a finite number"
                break
            numbers.append(number)
        if problem is None and kind == "lon_lat":
            problem = _geographic_problem(numbers[0], numbers[1])
        if problem is not None:
            rejected.append(Rejection(line, problem, fields))
            continue
        xy = _map_xy(terrain, kind, numbers[0], numbers[1])
        problem = _swath_problem(terrain, xy)
        if problem is not None:
            rejected.append(Rejection(line, problem, fields))
            continue
        value = numbers[2]
        earlier = next((m for m in accepted if math.dist(m.xy_map_m, xy) < SAME_POINT_M), None)
        if earlier is not None:
            if earlier.value != value:
                raise UserError(
                    f"{path}: rows {earlier.row} and {line} give the same point ({xy[0]:.6g}, {xy[1]:.6g}) the "
                    f"values {earlier.value!r} and {value!r} (points closer than {SAME_POINT_M:g} m are one): "
                    "keep one, or average them with your instrument's error model, and run again"
                )
            rejected.append(
                Rejection(
                    line,
                    f"the same point and value as row {earlier.row}: a copy (row {earlier.row} is kept)",
                    fields,
                )
            )
            continue
        accepted.append(Measurement(line, xy, value))
    if rejected and not accepted:
        off = all("off the planning swath" in r.reason for r in rejected)
        hint = (
            f"; are the coordinates in the DEM's CRS ({_crs_words(terrain)})? lon,lat columns are converted to it"
            if off and kind == "map"
            else ""
        )
        raise UserError(f"{path}: none of its {len(rejected)} rows is usable: {_quote(rejected)}{hint}")
    return MeasurementTable(str(path), kind, columns, ignored, tuple(accepted), tuple(rejected))


def _crs_words(terrain: Terrain) -> str:
    projection = terrain.projection
    if projection is None:
        return "none stated"
    return (
        projection.authority_code
        or (f"EPSG:{projection.epsg}" if projection.epsg else None)
        or projection.name
        or "unnamed, metres"
    )


def _quote(rejected: Sequence[Rejection]) -> str:
    quoted = "; ".join(f"row {r.row}: {r.reason}" for r in rejected[:QUOTED])
    return quoted + (f"; and {len(rejected) - QUOTED} more" if len(rejected) > QUOTED else "")


def parse_position(text: str, coordinates: str, terrain: Terrain) -> tuple[float, float]:
    """``--at`` as (x, y) in the DEM's CRS: two numbers ``A,B`` in the CSV's coordinates
    (x,y metres, or lon,lat degrees).

    Raises:
        UserError: not two finite numbers, out of range, or in no planning cell.
    """
    what = "X,Y in metres in the DEM's CRS" if coordinates == "map" else "LON,LAT in degrees (as the CSV)"
    parts = [part.strip() for part in str(text).split(",")]
    try:
        first, second = (float(part) for part in parts)
    except ValueError:
        raise UserError(f"--at takes {what}, got {text!r}") from None
    if not (math.isfinite(first) and math.isfinite(second)):
        raise UserError(f"--at takes two finite numbers ({what}), got {text!r}")
    if coordinates == "lon_lat" and (problem := _geographic_problem(first, second)) is not None:
        raise UserError(f"--at {text}: {problem}")
    xy = _map_xy(terrain, coordinates, first, second)
    problem = _swath_problem(terrain, xy)
    if problem is not None:
        raise UserError(f"--at {text}: the rover's position {problem}")
    return xy


@dataclass(frozen=True)
class Suggestion:
    """One proposed waypoint.

    Attributes:
        order: 1 for the next waypoint, 2 for the one after, ...
        xy_map_m: the planning cell the rover would measure at, in the DEM's CRS, metres.
        cell: its (row, col) on the lattice, row 0 south.
        waypoint_map_m: the strategy's waypoint, in the DEM's CRS (the cell's centre for
            every built-in strategy).
        mean, variance: the model's prediction at the cell when it was chosen (None before
            the first fit).
        chosen_from: "fit" (the model fitted to the measurements), "conditioned" (the
            same, conditioned on the earlier suggestions at their predicted mean:
            `models.base.Model.condition`), "refit" (fitted again with those
            pseudo-measurements: a model that cannot condition), or "no model" (seeding).
        rejected_waypoint: the strategy's raw proposal when it was unusable and replaced
            by the nearest unsampled cell, else None.
        within_budget: whether the leg there fits in the distance budget left (None
            without one); a run sent beyond it stops where the budget runs out and
            measures there, which ends it.
    """

    order: int
    xy_map_m: tuple[float, float]
    cell: tuple[int, int]
    waypoint_map_m: tuple[float, float]
    mean: float | None
    variance: float | None
    chosen_from: str
    rejected_waypoint: str | None
    within_budget: bool | None = None


@dataclass(frozen=True)
class SuggestResult:
    """What `suggest` found: the terrain, the proposals, and what they were made from.

    Attributes:
        terrain: the DEM's terrain. config: the run options used (grid mode).
        table: the measurements as read. at_map_m: the rover's position (DEM's CRS).
        suggestions: the proposals, in order.
        mean, variance: (m,) the fitted model's prediction on the planning cells, None
            before the first fit (fewer measurements than ``seed_samples``).
        replayed: per accepted measurement, the waypoint (DEM's CRS) the strategy proposed
            before it, as it would have in a run.
        model_options, strategy_options, hyperparameters: as recorded.
        stopped: why fewer than the asked-for suggestions were made, else None.
    """

    terrain: Terrain
    config: RunConfig
    table: MeasurementTable
    at_map_m: tuple[float, float]
    suggestions: tuple[Suggestion, ...]
    mean: np.ndarray | None
    variance: np.ndarray | None
    replayed: tuple[tuple[float, float], ...]
    model_options: dict[str, Any]
    strategy_options: dict[str, Any]
    hyperparameters: dict[str, Any] | None
    stopped: str | None


def _pending_fitter(chosen: list[str]):  # type: ignore[no-untyped-def]
    """The fit of a pending waypoint's pseudo-measurement (the model's own mean there):
    the model conditioned on it where it can (`models.base.Model.condition`), else fitted
    again; ``chosen`` gets which."""

    def fit(model: Any, X: np.ndarray, y: np.ndarray) -> float:
        condition = getattr(model, "condition", None)
        if callable(condition) and condition(X[-1:], y[-1:]):
            chosen.append("conditioned")
        else:
            model.fit(X, y)
            chosen.append("refit")
        return 0.0

    return fit


def suggest(
    config: RunConfig,
    table: MeasurementTable,
    at_map_m: tuple[float, float],
    *,
    terrain: Terrain,
    next_n: int = 1,
) -> SuggestResult:
    """The next ``next_n`` waypoints after ``table``'s measurements, the rover at
    ``at_map_m`` (the DEM's CRS), with ``config``'s model and strategy on ``terrain``.

    The run is assembled as `rover_sim.runs.run.start_run` assembles a grid run, starting
    at the first measurement (at ``at_map_m`` when there is none); each measurement is
    booked in turn (`rover_sim.episode.Episode.record`) after the strategy was asked for
    the waypoint before it; then the rover stands at ``at_map_m`` (`Episode.relocate`)
    and the strategy proposes. Suggestions after the first are planned without new
    measurements: each pending one is booked with the model's mean there as its value
    and the model conditioned on it (see `Suggestion.chosen_from`).

    Raises:
        UserError: bad options, more samples than the lattice has cells, or a distance
            budget the measurements have already spent.
    """
    from rover_sim.runs.run import start_run

    if isinstance(next_n, bool) or not isinstance(next_n, int) or next_n < 1:
        raise UserError(f"--next must be a whole number >= 1, got {next_n!r}")
    measured = len(table.accepted)
    needed = measured + next_n
    if needed > terrain.num_cells:
        raise UserError(
            f"{measured} measurements and {next_n} suggestions need {needed} planning cells; the swath has "
            f"{terrain.num_cells}"
        )
    samples = config.samples
    if samples is None:
        samples = min(terrain.num_cells, max(terrain.default_samples, needed, config.seed_samples))
    elif samples <= measured:
        raise UserError(
            f"--samples {samples} (the mission's sample count) leaves nothing to suggest after {measured} "
            f"measurements; give at least {measured + 1}"
        )
    config = dataclasses.replace(config, mode="grid", samples=samples)
    origin = terrain.origin_world_m

    def local(xy_map: tuple[float, float]) -> np.ndarray:
        return np.asarray(xy_map, dtype=np.float64) - origin

    def mapped(xy: np.ndarray) -> tuple[float, float]:
        return (float(xy[0] + origin[0]), float(xy[1] + origin[1]))

    start = local(table.accepted[0].xy_map_m if table.accepted else at_map_m)
    run = start_run(config, None, terrain=terrain, record=False, start_xy_m=start)
    episode, strategy, model = run.episode, run.strategy, run.model
    episode.reset_strategy(strategy)
    replayed = []
    for measurement in table.accepted:
        if episode.observation is None:
            raise UserError(_spent(config, episode, measurement.row))
        waypoint, _ = episode.waypoint(strategy.propose(episode.observation))
        replayed.append(mapped(waypoint))
        episode.record(local(measurement.xy_map_m), measurement.value)
    if episode.observation is None:
        raise UserError(_spent(config, episode, None))
    episode.relocate(local(at_map_m))
    mean = None if episode.mean is None else episode.mean.copy()
    variance = None if episode.variance is None else episode.variance.copy()
    method = getattr(model, "hyperparameters", None)
    hyperparameters = dict(method()) if callable(method) and mean is not None else None

    suggestions: list[Suggestion] = []
    chosen: list[str] = []
    stopped = None
    fitter = _pending_fitter(chosen)
    for order in range(1, next_n + 1):
        observation = episode.observation
        if observation is None:
            ended = (
                f"its {samples} samples (--samples) are taken"
                if episode.ended_by == "samples"
                else f"its {episode.ended_by} budget is spent"
            )
            made = f"{order - 1} suggestion{'' if order == 2 else 's'}"
            stopped = f"the mission ends after {made}: {ended}"
            break
        if order > 1 and observation.mean is None:
            stopped = (
                f"no model yet ({measured} measurements, fewer than the {config.seed_samples} seed samples): "
                "a suggestion after the first would need a measured value"
            )
            break
        waypoint, rejection = episode.waypoint(strategy.propose(observation))
        cell = episode.grid.nearest(waypoint)
        xy = episode.grid.xy_m[cell]
        predicted = observation.mean is not None and observation.variance is not None
        left_m = observation.budget_left.distance_m
        leg_m = float(np.hypot(*(xy - observation.position_xy_m)))
        suggestions.append(
            Suggestion(
                order=order,
                xy_map_m=mapped(xy),
                cell=(int(episode.grid.cells[cell, 0]), int(episode.grid.cells[cell, 1])),
                waypoint_map_m=mapped(waypoint),
                mean=float(observation.mean[cell]) if predicted else None,
                variance=float(observation.variance[cell]) if predicted else None,
                chosen_from="no model" if not predicted else ("fit" if order == 1 else chosen[-1]),
                rejected_waypoint=rejection,
                within_budget=None if left_m is None else bool(leg_m <= left_m + 1e-9),
            )
        )
        if order < next_n and predicted:
            # The pending waypoint's pseudo-measurement: the model's own mean there (a
            # GP's mean does not move when conditioned on it; its variance is exact).
            episode.record(xy, float(observation.mean[cell]), planned_xy_m=waypoint, fitter=fitter)
    return SuggestResult(
        terrain=terrain,
        config=config,
        table=table,
        at_map_m=(float(at_map_m[0]), float(at_map_m[1])),
        suggestions=tuple(suggestions),
        mean=mean,
        variance=variance,
        replayed=tuple(replayed),
        model_options=options_of(model),
        strategy_options=run.strategy_options,
        hyperparameters=hyperparameters,
        stopped=stopped,
    )


def _spent(config: RunConfig, episode: Any, row: int | None) -> str:
    where = f"before row {row}" if row is not None else "by the measurements' legs"
    if episode.ended_by == "samples":
        return f"the run's {config.samples} samples are used up {where}; give a larger --samples"
    return (
        f"the {episode.ended_by} budget is spent {where} (--budget-distance {config.budget_distance_m:g} m): "
        "nothing is left to suggest"
    )


# -- outputs ----------------------------------------------------------------------------


def lattice_raster(terrain: Terrain, values: np.ndarray) -> Raster:
    """(m,) per-cell ``values`` as a raster on the planning lattice in the DEM's CRS: one
    pixel per lattice node (row 0 south), NaN where the lattice has no cell."""
    from rover_sim.records.figures import grid_image

    cells, xy, spacing = terrain.grid_cells, terrain.grid_xy_m, terrain.grid_spacing_m
    x0 = float(xy[0, 0] - cells[0, 1] * spacing + terrain.origin_world_m[0])
    y0 = float(xy[0, 1] - cells[0, 0] * spacing + terrain.origin_world_m[1])
    return Raster(grid_image(values, cells, terrain.grid_shape), x0, y0, spacing, spacing)


def _crs_member(terrain: Terrain) -> dict[str, Any] | None:
    """GeoJSON 2008's named ``crs`` member for the DEM's CRS (GDAL and QGIS read it), or
    None where the DEM names none."""
    projection = terrain.projection
    if projection is None or projection.kind != "projected":
        return None
    if projection.epsg is not None:
        name = f"urn:ogc:def:crs:EPSG::{projection.epsg}"
    elif projection.authority_code is not None:
        name = projection.authority_code
    else:
        return None
    return {"type": "name", "properties": {"name": name}}


def _lon_lat(terrain: Terrain, xy_map_m: tuple[float, float]) -> tuple[float, float] | None:
    """(longitude, latitude) in degrees of a point in the DEM's CRS, by PROJ; None where
    the CRS cannot say (`_dem_crs`)."""
    from terrains.base import TerrainError
    from terrains.rasters import lon_lat_of_map_xy_m

    try:
        return lon_lat_of_map_xy_m(_dem_crs(terrain), *xy_map_m)
    except TerrainError:
        return None


def geojson_document(result: SuggestResult) -> dict[str, Any]:
    """The suggestions as a GeoJSON FeatureCollection of Points in the DEM's CRS."""
    terrain = result.terrain
    features = []
    for item in result.suggestions:
        properties: dict[str, Any] = {
            "order": item.order,
            "cell_row": item.cell[0],
            "cell_col": item.cell[1],
            "mean": item.mean,
            "variance": item.variance,
            "chosen_from": item.chosen_from,
        }
        if item.within_budget is not None:
            properties["within_budget"] = item.within_budget
        geographic = _lon_lat(terrain, item.xy_map_m)
        if geographic is not None:
            properties["lon_deg"], properties["lat_deg"] = geographic
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": list(item.xy_map_m)},
                "properties": properties,
            }
        )
    document: dict[str, Any] = {"type": "FeatureCollection"}
    crs = _crs_member(terrain)
    if crs is not None:
        document["crs"] = crs
    else:
        document["rover_sim_crs"] = "the DEM's map frame, metres, which names no CRS"
    document["features"] = features
    return document


def suggest_document(result: SuggestResult, *, version: str) -> dict[str, Any]:
    """``suggest.json``: the inputs, the rejections, the model and the proposals."""
    terrain, table, config = result.terrain, result.table, result.config
    projection = terrain.projection
    return {
        "rover_sim_version": version,
        "inputs": {
            "measurements": table.path,
            "coordinates": table.coordinates,
            "columns": list(table.columns),
            "ignored_columns": list(table.ignored_columns),
            "rows_accepted": len(table.accepted),
            "rows_rejected": len(table.rejected),
            "dem": str(config.dem),
            "crs": None if projection is None else projection.as_dict(),
            "at_map_m": list(result.at_map_m),
            "lattice": {
                "shape": list(terrain.grid_shape),
                "cells": terrain.num_cells,
                "spacing_m": terrain.grid_spacing_m,
                "origin_map_m": terrain.origin_world_m.tolist(),
            },
        },
        "accepted": [
            {"row": m.row, "xy_map_m": list(m.xy_map_m), "value": m.value, "replayed_proposal_map_m": list(p)}
            for m, p in zip(table.accepted, result.replayed, strict=True)
        ],
        "rejected": [{"row": r.row, "reason": r.reason, "fields": r.fields} for r in table.rejected],
        "model": {
            "name": config.model,
            "options": result.model_options,
            "hyperparameters": result.hyperparameters,
            "fitted": result.mean is not None,
        },
        "strategy": {"name": config.strategy, "options": result.strategy_options},
        "seed": config.seed,
        "seed_samples": config.seed_samples,
        "samples": config.samples,
        "noise_variance": config.noise_variance,
        "budget": config.budget.as_dict(),
        "next_method": "the first from the fitted model; each later one with the earlier ones booked at the "
        "model's mean there and the model conditioned on them at fixed hyperparameters (refit where it cannot)",
        "suggestions": [
            {
                "order": s.order,
                "xy_map_m": list(s.xy_map_m),
                "cell": list(s.cell),
                "waypoint_map_m": list(s.waypoint_map_m),
                "mean": s.mean,
                "variance": s.variance,
                "chosen_from": s.chosen_from,
                "rejected_waypoint": s.rejected_waypoint,
                "within_budget": s.within_budget,
            }
            for s in result.suggestions
        ],
        "stopped": result.stopped,
    }


def prepare_suggest_dir(out: Path, *, overwrite: bool, check_only: bool = False) -> None:
    """Refuse an existing non-empty ``out`` unless ``overwrite`` (which removes only what
    `SUGGEST_FILES` names); ``check_only``: create nothing."""
    if out.exists() and not out.is_dir():
        raise UserError(f"output path {str(out)!r} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise UserError(f"{str(out)!r} is not empty; pass --overwrite or choose another --out")
    if check_only:
        return
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name in SUGGEST_FILES:
            (out / name).unlink(missing_ok=True)
    except OSError as error:
        raise UserError(f"cannot write to output folder {str(out)!r}: {error.strerror or error}") from error


def write_suggestions(result: SuggestResult, out: Path, *, overwrite: bool) -> list[Path]:
    """Write ``result`` into ``out`` (`SUGGEST_FILES`; the GeoTIFFs only after a fit), each
    file atomically; returns the paths written."""
    from rover_sim.files import write_json_atomic, write_npz_atomic
    from rover_sim.records.figures import suggestion_map
    from rover_sim.runs.run import rover_sim_version
    from terrains.geotiff import write_geotiff

    prepare_suggest_dir(out, overwrite=overwrite)
    terrain = result.terrain
    written = []
    write_json_atomic(out / "suggestions.geojson", geojson_document(result))
    written.append(out / "suggestions.geojson")
    if result.mean is not None and result.variance is not None:
        for name, values in (("mean", result.mean), ("variance", result.variance)):
            write_geotiff(
                out / f"{name}.tif",
                lattice_raster(terrain, values),
                dtype="float64",
                projection=terrain.projection,
                cog=True,
            )
            written.append(out / f"{name}.tif")
        write_npz_atomic(
            out / "prediction.npz",
            grid_xy_map_m=terrain.grid_xy_m + terrain.origin_world_m,
            grid_cells=terrain.grid_cells,
            mean=result.mean,
            variance=result.variance,
        )
        written.append(out / "prediction.npz")
    suggestion_map(
        out / "map.png",
        grid_xy_m=terrain.grid_xy_m + terrain.origin_world_m,
        cells=terrain.grid_cells,
        shape=terrain.grid_shape,
        mean=result.mean,
        variance=result.variance,
        samples_xy_m=np.array([m.xy_map_m for m in result.table.accepted]).reshape(-1, 2),
        rover_xy_m=np.asarray(result.at_map_m),
        suggestions_xy_m=np.array([s.xy_map_m for s in result.suggestions]).reshape(-1, 2),
        field_label=terrain.field_name,
        title=f"{result.config.model} + {result.config.strategy}: next {len(result.suggestions)} "
        f"after {len(result.table.accepted)} measurements",
    )
    written.append(out / "map.png")
    write_json_atomic(out / "suggest.json", suggest_document(result, version=rover_sim_version()))
    written.append(out / "suggest.json")
    return written
