"""Reports from a run's telemetry: read ``run.mcap`` back and rebuild its metrics.

`read_run` reads a file written by `rover_sim.records.recorder.McapRecorder`, finished or not: a
run that was killed leaves a file without a summary section, cut off somewhere in a chunk,
and it is read up to the last complete chunk (the recorder closes one after every sample).
`metrics_from_log` recomputes the grid and physical metrics from what was read, the same
way the episode loop does, so that for a complete run they equal ``metrics.json``.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.stream_reader import CRCValidationError

from rover_sim.episode.leg import LegReport
from rover_sim.episode.metrics import (
    NULL_REASONS_KEY,
    budget_metrics,
    common_error_metrics,
    cumulative_path_length,
    distance_3d,
    min_location_error,
    null_non_finite,
    physical_metrics,
    settling_convergence,
    slip_null_reasons,
)
from rover_sim.records.schemas import (
    FAULTS_TOPIC,
    GRID_TOPIC,
    MEAN_TOPIC,
    METRICS_TOPIC,
    POSE_TOPIC,
    SUMMARY_RECORD,
    VARIANCE_TOPIC,
)

__all__ = [
    "NOT_REBUILT",
    "RunLog",
    "decode_grid",
    "metrics_from_log",
    "LogChannel",
    "LogMessage",
    "RecordedLog",
    "read_log",
    "read_messages",
    "read_metadata",
    "read_run",
    "rebuildable_reasons",
]

#: The metrics a report rebuilt from the log leaves out, with their null reasons: the error
#: by roughness needs the terrain's elevation raster, which the log does not hold.
NOT_REBUILT = ("rms_by_roughness",)


def rebuildable_reasons(reasons: dict[str, str]) -> dict[str, str]:
    """A run's null reasons less those of the metrics a report cannot rebuild (`NOT_REBUILT`):
    what a report rebuilt from the log says of the same run."""
    return {key: why for key, why in reasons.items() if key.split(".")[0] not in NOT_REBUILT}


#: What the mcap reader raises on a file that stops short: EndOfFile (an McapError) where a
#: record or chunk is cut off, struct.error where a fixed-size field (the magic, a length)
#: is, UnicodeDecodeError where a string is cut inside a character; CRCValidationError for
#: a damaged record. Reading stops at the first of these.
READ_ERRORS = (McapError, CRCValidationError, struct.error, UnicodeDecodeError)
#: Foxglove NumericType FLOAT64, the only cell type the recorder writes.
_FLOAT64 = 8


@dataclass(frozen=True)
class RunLog:
    """What a run's telemetry holds, as far as it could be read.

    Attributes:
        path: the file.
        metadata: metadata records, name -> {key: value} (``config``, ``versions``, and
            ``summary`` once the run ended).
        grid: the ``/grid`` message (planning grid, truth, true minimum, start), or None
            if the file stops before it.
        samples: ``/metrics`` messages, one per sample, by index.
        faults: ``/faults`` messages, in order.
        mean, variance: the last ``/model/mean`` and ``/model/variance`` grids as
            (rows, cols) float64, row 0 south, NaN where the lattice has no cell; None
            before the first fit.
        prediction_index: the sample those grids follow, or None.
        pose: (n, 4) pose track: log time (s), x, y, z (m).
        message_counts: messages read per topic.
        finished: the file ends with its footer (the writer finished it).
        complete: finished, with the ``summary`` record: the run ran to its end.
        samples_read: number of samples read.
        error: why reading stopped early (the reader's error), or None.
    """

    path: Path
    metadata: dict[str, dict[str, str]]
    grid: dict[str, Any] | None
    samples: list[dict[str, Any]]
    faults: list[dict[str, Any]]
    mean: np.ndarray | None
    variance: np.ndarray | None
    prediction_index: int | None
    pose: np.ndarray
    message_counts: dict[str, int]
    finished: bool
    complete: bool
    samples_read: int
    error: str | None

    @property
    def total_samples(self) -> int | None:
        """Samples the run set out to take, if the grid message was read."""
        return None if self.grid is None else int(self.grid["total_samples"])

    def cell_values(self, raster: np.ndarray) -> np.ndarray:
        """A (rows, cols) grid such as `mean` as (m,) values on the planning cells."""
        if self.grid is None:
            raise ValueError(f"{self.path} has no planning grid to map cells with")
        cells = np.asarray(self.grid["cells"], dtype=np.int64).reshape(-1, 2)
        return np.asarray(raster, dtype=np.float64)[cells[:, 0], cells[:, 1]]


def decode_grid(message: dict[str, Any]) -> np.ndarray:
    """A foxglove.Grid message's first field as a (rows, cols) float64 array."""
    field = message["fields"][0]
    if field["type"] != _FLOAT64:
        raise ValueError(f"grid field {field['name']!r} has type {field['type']}, expected FLOAT64")
    raw = base64.b64decode(message["data"])
    row_stride, cell_stride = int(message["row_stride"]), int(message["cell_stride"])
    rows, cols = len(raw) // row_stride, int(message["column_count"])
    cells = np.ndarray(
        (rows, cols), dtype="<f8", buffer=raw, offset=int(field["offset"]), strides=(row_stride, cell_stride)
    )
    return cells.astype(np.float64)


def _stream(path: Path, items: Callable[[NonSeekingReader], Iterable[Any]]) -> tuple[list[Any], str | None]:
    """Everything ``items(reader)`` yields from a non-seeking reader, up to the first read error.

    The non-seeking reader walks the file record by record and only yields the contents of
    a chunk once the whole chunk has been read, so a file cut off mid-chunk gives
    everything before that chunk, then an error: reading stops there, cleanly.

    Returns:
        the items, and the error that stopped the reading (None if the file ended properly).
    """
    found: list[Any] = []
    with open(path, "rb") as stream:
        try:
            for item in items(NonSeekingReader(stream)):
                found.append(item)
        except READ_ERRORS as error:
            return found, f"{type(error).__name__}: {error}"
    return found, None


@dataclass(frozen=True)
class LogChannel:
    """A log's channel: its topic and its message schema (name, encoding, definition)."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema: bytes


@dataclass(frozen=True)
class LogMessage:
    """One message of a log: its topic, log time in ns and JSON bytes."""

    topic: str
    log_time_ns: int
    data: bytes


@dataclass(frozen=True)
class RecordedLog:
    """Every channel of a log (with messages or not) and its messages in file order (log
    time never decreases on a topic), up to where a cut-off file stops, and the reader's
    error there (None for a whole file)."""

    channels: tuple[LogChannel, ...]
    messages: tuple[LogMessage, ...]
    error: str | None


def read_log(path: str | Path) -> RecordedLog:
    """Read a run's log record by record, finished or cut short, without raising on a
    cut-off file: a chunk's messages are only taken once the whole chunk has been read, so
    a file cut mid-chunk gives everything before that chunk (the recorder closes one after
    every sample).

    Raises:
        OSError: the file cannot be opened.
    """
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, Schema] = {}
    channels: dict[int, LogChannel] = {}
    messages: list[LogMessage] = []
    error: str | None = None
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel) and record.id not in channels:
                    schema = schemas.get(record.schema_id)
                    channels[record.id] = LogChannel(
                        record.topic, schema.name if schema else "", schema.encoding if schema else "",
                        schema.data if schema else b"",
                    )  # fmt: skip
                elif isinstance(record, Message) and record.channel_id in channels:
                    messages.append(
                        LogMessage(channels[record.channel_id].topic, record.log_time, record.data)
                    )
        except READ_ERRORS as exc:
            error = f"{type(exc).__name__}: {exc}"
    return RecordedLog(tuple(channels.values()), tuple(messages), error)


def read_messages(path: str | Path) -> tuple[list[tuple[str, int, bytes]], str | None]:
    """Every message of a run's log as (topic, log time in ns, JSON bytes), in file order (log
    time never decreases on a topic), up to where a cut-off file stops (`read_log`).

    Returns:
        the messages, and why reading stopped early (the reader's error), or None.

    Raises:
        OSError: the file cannot be opened.
    """
    log = read_log(path)
    return [(m.topic, m.log_time_ns, m.data) for m in log.messages], log.error


def read_metadata(path: str | Path) -> tuple[dict[str, dict[str, str]], str | None]:
    """A run log's metadata records, name -> {key: value} (``config``, ``versions``, and
    ``summary`` once the run ended), and why reading stopped early, or None.

    Raises:
        OSError: the file cannot be opened.
    """
    records, error = _stream(Path(path), lambda reader: reader.iter_metadata())
    return {record.name: dict(record.metadata) for record in records}, error


def _summary_counts(path: Path) -> dict[str, int] | None:
    """Message counts per topic from the summary section's statistics (finished files only)."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None or summary.statistics is None:
        return None
    topics = {channel.id: channel.topic for channel in summary.channels.values()}
    counts: dict[str, int] = {}
    for channel_id, count in summary.statistics.channel_message_counts.items():
        topic = topics.get(channel_id, f"#{channel_id}")
        counts[topic] = counts.get(topic, 0) + count
    return counts


def read_run(path: str | Path) -> RunLog:
    """Read a run's ``run.mcap``, complete or cut short, without raising on a cut-off file.

    Raises:
        OSError: the file cannot be opened.
    """
    path = Path(path)
    messages, error = read_messages(path)
    metadata, metadata_error = read_metadata(path)
    finished = error is None and metadata_error is None
    counts: dict[str, int] = {}
    grid = mean_message = variance_message = None
    samples: list[dict[str, Any]] = []
    faults: list[dict[str, Any]] = []
    poses: list[tuple[float, float, float, float]] = []
    for topic, log_time, data in messages:
        counts[topic] = counts.get(topic, 0) + 1
        # Only decode what the report uses; the scene messages are the bulk of the file.
        if topic == METRICS_TOPIC:
            samples.append(json.loads(data))
        elif topic == POSE_TOPIC:
            position = json.loads(data)["pose"]["position"]
            poses.append((log_time / 1e9, position["x"], position["y"], position["z"]))
        elif topic == FAULTS_TOPIC:
            faults.append(json.loads(data))
        elif topic == GRID_TOPIC:
            grid = json.loads(data)
        elif topic == MEAN_TOPIC:
            mean_message = data
        elif topic == VARIANCE_TOPIC:
            variance_message = data
    if finished:
        # Two readers of one file: the summary section must agree with what was streamed.
        expected = _summary_counts(path)
        if expected is not None and expected != counts:
            finished = False
            error = f"summary statistics {expected} disagree with the messages read {counts}"
    samples.sort(key=lambda s: s["index"])
    mean = None if mean_message is None else decode_grid(json.loads(mean_message))
    variance = None if variance_message is None else decode_grid(json.loads(variance_message))
    fitted = [s["index"] for s in samples if s["rms"] is not None]
    return RunLog(
        path=path,
        metadata=metadata,
        grid=grid,
        samples=samples,
        faults=faults,
        mean=mean,
        variance=variance,
        prediction_index=fitted[-1] if fitted and mean is not None else None,
        pose=np.array(poses, dtype=np.float64).reshape(-1, 4),
        message_counts=counts,
        finished=finished,
        complete=finished and SUMMARY_RECORD in metadata,
        samples_read=len(samples),
        error=error or metadata_error,
    )


def _sample_entry(message: dict[str, Any]) -> dict[str, Any]:
    """A ``/metrics`` message as the ``samples`` entry of ``metrics.json``."""
    entry = {key: message[key] for key in ("index", "planned_xy", "xy", "cell", "value", "truth", "reached")}
    if message["rejected_waypoint"] is not None:
        entry["rejected_waypoint"] = message["rejected_waypoint"]
    if message["leg"] is not None:
        entry["leg"] = message["leg"]
    if message.get("cost") is not None:
        entry["cost"] = message["cost"]
    return entry


def metrics_from_log(log: RunLog) -> dict[str, Any]:
    """The run's metrics rebuilt from its telemetry, keyed as in ``metrics.json``.

    Holds the per-sample lists (``samples``, ``rms``, ``mean_variance``,
    ``grid_distance_m``, ``grid_distance_3d_m``), ``convergence``, ``rejected_waypoints``,
    the grid's description (``terrain``, ``metres_per_unit``, ``grid_spacing_m``,
    ``grid_shape``, ``grid_cells``, ``start_xy``, ``true_min_xy``),
    ``min_location_error_m`` (from the last mean grid), and in physics mode the physical
    metrics. For a complete log each equals ``metrics.json``; for a cut-off log they
    describe the run up to where it was cut (convergence of the curve so far).
    """
    samples = log.samples
    rms = [s["rms"] for s in samples]
    visited = np.array([s["xy"] for s in samples], dtype=np.float64).reshape(-1, 2)
    heights = np.array([np.nan if s["height_m"] is None else s["height_m"] for s in samples])
    grid_distance = cumulative_path_length(visited).tolist()
    grid_distance_3d, unknown_height = distance_3d(visited, heights)
    # Convergence exactly as the loop computes it: over the fitted part of the curve.
    fitted = [e for e in rms if e is not None]
    settled = settling_convergence(fitted)
    index = None if settled.index is None else len(rms) - len(fitted) + settled.index
    document: dict[str, Any] = {}
    if log.grid is not None:
        grid = log.grid
        document.update(
            terrain=grid["terrain"],
            metres_per_unit=grid["metres_per_unit"],
            grid_spacing_m=grid["spacing_m"],
            grid_shape=list(grid["shape"]),
            grid_cells=len(grid["cells"]),
            start_xy=grid["start_xy"],
            true_min_xy=grid["true_min_xy"],
        )
    document.update(
        samples=[_sample_entry(s) for s in samples],
        rms=rms,
        mean_variance=[s["mean_variance"] for s in samples],
        grid_distance_m=grid_distance,
        grid_distance_3d_m=grid_distance_3d,
        convergence={
            "converged": settled.converged,
            "index": index,
            "rms": settled.rms,
            "grid_distance_m": None if index is None else grid_distance[index],
            "grid_distance_3d_m": None if index is None else grid_distance_3d[index],
        },
        min_location_error_m=None
        if log.mean is None or log.grid is None
        else min_location_error(
            np.asarray(log.grid["xy"], dtype=np.float64),
            log.cell_values(log.mean),
            np.asarray(log.grid["true_min_xy"], dtype=np.float64),
        ),
        rejected_waypoints=sum(s["rejected_waypoint"] is not None for s in samples),
    )
    legs = [s["leg"] for s in samples]
    reasons = {} if unknown_height is None else {"grid_distance_3d_m": unknown_height}
    physics = bool(legs) and all(leg is not None and "distance_m" in leg for leg in legs)
    if physics:
        leg_reports = [LegReport.from_dict(leg) for leg in legs]
        physical = physical_metrics(leg_reports, index)
        document["convergence"]["physical_distance_m"] = physical.pop("physical_distance_m_at_convergence")
        document.update(physical)
        reasons.update(slip_null_reasons(physical, leg_reports))  # as the run's own document has them
    costs = [s.get("cost") for s in samples]
    if physics and all(cost is not None for cost in costs):  # logs from before budgets have none
        driven = np.cumsum([leg["distance_m"] for leg in legs]).tolist()
        spent, spent_reasons = budget_metrics(
            rms=rms, costs=costs, driven_m=driven, failed_legs=sum(document["failed_legs"].values()),
            convergence_index=index,
        )  # fmt: skip
        document["convergence"].update(spent.pop("convergence"))
        document.update(spent)
        document["compute_flop"] = [s.get("compute_flop") for s in samples]
        reasons.update(spent_reasons)
    return null_non_finite(document, reasons)


def report_document(log: RunLog) -> dict[str, Any]:
    """A ``metrics.json``-like document from the log alone: the run's settings and its metrics."""
    config = {key: json.loads(value) for key, value in log.metadata.get("config", {}).items()}
    document: dict[str, Any] = {
        "model": config.get("model"),
        "model_options": config.get("resolved_model_options", {}),
        "strategy": config.get("strategy"),
        "strategy_options": config.get("resolved_strategy_options", {}),
        "seed": config.get("seed"),
        "noise_variance": config.get("noise_variance"),
        "seed_samples": config.get("seed_samples"),
        "mode": None if log.grid is None else log.grid["mode"],
    }
    if document["mode"] == "physics":
        document["rover"] = config.get("rover")
        # Logs written before soils existed drove on the rigid contact.
        document["soil"] = config.get("resolved_soil", "rigid")
    document.update(metrics_from_log(log))
    budget = {key: config.get(f"budget_{key}") for key in ("energy_j", "time_s", "distance_m")}
    document["budget"] = budget
    if log.grid is not None and log.total_samples is not None:
        # The error over the budget, as the run's own document has it (the roughness needs
        # the terrain's raster, which the log does not hold).
        over_budget, reasons = common_error_metrics(
            rms=document["rms"],
            values=[s["value"] for s in document["samples"]],
            truth=np.asarray(log.grid["truth"], dtype=np.float64),
            budget=budget,
            sample_budget=log.total_samples,
            total_j=document.get("energy_terms_j", {}).get("total_j"),
            total_s=document.get("time_terms_s", {}).get("total_s"),
            driven_m=document.get("driven_distance_m", []),
        )
        cleaned = null_non_finite({"rms_over_budget": over_budget}, reasons)
        document["rms_over_budget"] = cleaned["rms_over_budget"]
        if cleaned.get(NULL_REASONS_KEY):
            document[NULL_REASONS_KEY] = {**document.get(NULL_REASONS_KEY, {}), **cleaned[NULL_REASONS_KEY]}
    ended = log.metadata.get(SUMMARY_RECORD, {}).get("ended_by")
    if ended is not None:  # logs from before budgets, or cut off, do not say
        document["ended_by"] = ended
    document["complete"] = log.complete
    document["samples_read"] = log.samples_read
    document["total_samples"] = log.total_samples
    return document


def write_report(run_dir: str | Path) -> tuple[Path, RunLog, dict[str, Any]]:
    """Rebuild a run's metrics and figures from ``RUN_DIR/run.mcap`` into ``RUN_DIR/report/``.

    Returns the report folder, the log and the rebuilt document.

    Raises:
        UserError: there is no readable log in ``run_dir``.
    """
    from rover_sim.errors import UserError
    from rover_sim.files import write_json_atomic
    from rover_sim.records.figures import run_figures

    run_dir = Path(run_dir)
    path = run_dir / "run.mcap"
    if not path.is_file():
        raise UserError(f"{str(run_dir)!r} has no run.mcap to report on")
    log = read_run(path)
    if log.grid is None:
        raise UserError(f"{str(path)!r} ends before the run's first record; nothing to report")
    document = report_document(log)
    cells = np.asarray(log.grid["cells"], dtype=np.int64).reshape(-1, 2)
    missing = np.full(len(cells), np.nan)
    prediction = {
        "grid_xy_m": np.asarray(log.grid["xy"], dtype=np.float64).reshape(-1, 2),
        "grid_cells": cells,
        "truth": np.asarray(log.grid["truth"], dtype=np.float64),
        "mean": missing if log.mean is None else log.cell_values(log.mean),
        "variance": missing if log.variance is None else log.cell_values(log.variance),
    }
    out = run_dir / "report"
    out.mkdir(exist_ok=True)
    label = log.grid.get("field_name") or "science value"
    if log.grid.get("field_units"):
        label = f"{label} ({log.grid['field_units']})"
    track = log.pose[:, 1:3] if len(log.pose) else None
    run_figures(document, prediction, out, track_xy=track, field_label=label)
    write_json_atomic(out / "metrics.json", document)
    return out, log, document
