"""The schema of ``metrics.json``: one typed record per run, with units in its field names.

`MetricsDocument` is the file. The run builds one (`rover_sim.runs.run.metrics_record`),
writes it with `MetricsDocument.to_json`, and every reader (the summary, the figures, the
campaign tables and reports) reads it back with `MetricsDocument.from_json`, which also
takes the files of older releases: a key they lack takes the value such a run had.

`json_schema()` derives a JSON Schema (draft 2020-12) from these types;
``docs/metrics.schema.json`` is its output (``python -m rover_sim.records.metrics_file``),
and the tests validate grid, physics, budget and environment runs against it with an
independent validator. `docs/metrics.md` says what each key means.

Three conventions carry the file's shape:

- A field whose metadata says `FLATTEN` is a group of keys that only some runs have: its
  keys sit at the level of the record that holds it (as the physics metrics sit at the top
  of the file), all present or all absent.
- A field whose metadata says `OMIT_NONE` is left out when None (a sample's ``leg`` in
  grid mode, a run's ``body`` when none was named).
- No number is ever NaN (`rover_sim.episode.metrics.null_non_finite`): a number that
  cannot be computed is null, and ``null_reasons`` says why.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

from models.numerics import Numerics
from rover_sim.episode.budget import PowerModel
from rover_sim.episode.leg import LegReport, StoppedBy
from rover_sim.errors import UserError
from rover_sim.sim.soil import SoilDraw

__all__ = [
    "FLATTEN",
    "OMIT_NONE",
    "SCHEMA_VERSION",
    "MetricsDocument",
    "as_json",
    "json_schema",
    "read_metrics",
]

#: The format of this module's files. 1: before the schema (keys could be missing); 2: the
#: schema of `json_schema`, which every file of version 2 validates against.
SCHEMA_VERSION = 2

#: Field metadata: the group's keys sit at the holder's level, all present or all absent.
FLATTEN = {"flatten": True}
#: Field metadata: the key is left out when its value is None.
OMIT_NONE = {"omit_none": True}

EndedBy = Literal["samples", "energy", "time", "distance", "tip_over"]
Mode = Literal["grid", "physics"]


@dataclass(frozen=True, kw_only=True)
class BudgetStop:
    """A grid leg that a budget stopped on the way (grid legs measure nothing else)."""

    stopped_by: StoppedBy


@dataclass(frozen=True, kw_only=True)
class SampleCost:
    """What one sample cost the battery (J) and the clock (s), by term
    (`rover_sim.episode.budget.ENERGY_TERMS`, `TIME_TERMS`)."""

    drive_j: float
    hotel_j: float
    measurement_j: float
    compute_j: float
    drive_s: float
    measurement_s: float
    compute_s: float
    #: A failed leg's recovery (`rover_sim.episode.budget`); 0 in logs from before it existed.
    recovery_j: float = 0.0
    recovery_s: float = 0.0


@dataclass(frozen=True, kw_only=True)
class SampleRecord:
    """One sample: waypoint, where it was measured, what was measured, and its leg."""

    index: int
    planned_xy: tuple[float, float]
    xy: tuple[float, float]
    cell: int
    value: float | None
    truth: float | None
    reached: bool = True
    rejected_waypoint: str | None = field(default=None, metadata=OMIT_NONE)
    leg: LegReport | BudgetStop | None = field(default=None, metadata=OMIT_NONE)
    cost: SampleCost | None = field(default=None, metadata=OMIT_NONE)


@dataclass(frozen=True, kw_only=True)
class PhysicsConvergence:
    physical_distance_m: float | None


@dataclass(frozen=True, kw_only=True)
class SpentConvergence:
    energy_j: float | None
    time_s: float | None


@dataclass(frozen=True, kw_only=True)
class ConvergenceRecord:
    """2 % settling (the paper's Eqs. 10-12) and what the run had spent until then."""

    converged: bool = False
    index: int | None = None
    rms: float | None = None
    grid_distance_m: float | None = None
    grid_distance_3d_m: float | None = None
    physics: PhysicsConvergence | None = field(default=None, metadata=FLATTEN)
    spent: SpentConvergence | None = field(default=None, metadata=FLATTEN)


@dataclass(frozen=True, kw_only=True)
class BudgetRecord:
    """The run's budgets; None: no budget of that kind."""

    energy_j: float | None = None
    time_s: float | None = None
    distance_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class OrbitalMapRecord:
    """The orbital map the strategy planned on (`rover_sim.episode.orbital`): the ``--map``
    product, and its posting and height error as the run used them, metres (None: the
    orbital source's own posting; no error)."""

    product: str = "exact"
    resolution_m: float | None = None
    noise_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class ProjectionRecord:
    """A terrain's map projection (`terrains.base.Projection.as_dict`)."""

    name: str | None
    kind: Literal["projected", "unknown"]
    method: str | None
    epsg: int | None
    authority_code: str | None
    geographic_name: str | None
    geographic_epsg: int | None
    semi_major_axis_m: float | None
    semi_minor_axis_m: float | None
    prime_meridian_deg: float
    parameters: dict[str, float]
    linear_unit: str


@dataclass(frozen=True, kw_only=True)
class PhysicsMetrics:
    """What the physics measured over the run (cumulative lists aligned with the samples)."""

    physical_distance_m: tuple[float, ...]
    wheel_distance_m: tuple[float, ...]
    drive_time_s: tuple[float, ...]
    energy_j: tuple[float, ...]
    slip: float | None
    # Defaults: what runs of releases before the key existed had (no steady-slip measure and
    # no sinkage measure: None; the first and then only rover).
    steady_slip: float | None = None
    sinkage_mean_m: float | None = None
    sinkage_max_m: float | None = None
    # Runs from before driving slip and skid were apart measured neither: None.
    driving_slip: float | None = None
    skid: float | None = None
    failed_legs: dict[str, int]
    waypoints_reached: float
    max_tilt_deg: float
    body: str | None = field(default=None, metadata=OMIT_NONE)
    rover: str = "sojourner"
    soil: str = "rigid"
    #: The soil the wheels drove on, drawn from ``soil``'s published ranges (--soil-variation).
    soil_draw: SoilDraw | None = field(default=None, metadata=OMIT_NONE)
    #: What a failed leg cost beyond itself (--stuck-cost-s, --tip-over-ends-run); the
    #: defaults are what runs from before these options had.
    stuck_cost_s: float = 0.0
    tip_over_ends_run: bool = False
    # None only in a report rebuilt from a log, which does not record them.
    gravity_m_s2: float | None = None
    timestep_s: float | None = None
    power_model: PowerModel | None = field(default=None, metadata=OMIT_NONE)

    @property
    def failed_leg_count(self) -> int:
        return sum(self.failed_legs.values())


@dataclass(frozen=True, kw_only=True)
class EnergyTerms:
    """Cumulative battery energy per sample by term, J."""

    drive_j: tuple[float, ...]
    hotel_j: tuple[float, ...]
    measurement_j: tuple[float, ...]
    compute_j: tuple[float, ...]
    total_j: tuple[float, ...]
    #: Failed legs' recovery; empty in files from before it existed.
    recovery_j: tuple[float, ...] = ()


@dataclass(frozen=True, kw_only=True)
class TimeTerms:
    """Cumulative mission time per sample by term, s."""

    drive_s: tuple[float, ...]
    measurement_s: tuple[float, ...]
    compute_s: tuple[float, ...]
    total_s: tuple[float, ...]
    #: Failed legs' recovery; empty in files from before it existed.
    recovery_s: tuple[float, ...] = ()


@dataclass(frozen=True, kw_only=True)
class SpentMetrics:
    """What the run spent of the battery and the clock (physics with a power model)."""

    energy_terms_j: EnergyTerms
    time_terms_s: TimeTerms
    battery_energy_j: float
    mission_time_s: float
    rms_energy_auc: float | None
    failed_legs_per_km: float | None


@dataclass(frozen=True, kw_only=True)
class BudgetErrorRecord:
    """The RMS error over the whole budget, the same footing for every run
    (`rover_sim.episode.metrics.common_error_metrics`): the prior error before the first
    fit (a constant at the mean of the values measured so far), each fit's error until the
    next, the final error held to the budget's end.

    Attributes:
        spent: what the budget counts: battery energy (J), mission time (s), distance
            driven (m), or, with no budget, samples; None when it cannot be measured.
        budget: the budget, in the unit of ``spent``.
        prior_rms: the prior error when the first fit replaced it: the RMS error of a
            constant at the mean of the values measured until then (at the run's end when
            it never fitted), field units.
        mean_rms: the area under the error over [0, budget] divided by the budget, field units.
        rms_at_25_percent ... rms_at_100_percent: the error in force when that share of the
            budget had been spent, field units.
    """

    spent: Literal["energy_j", "time_s", "distance_m", "samples"] | None
    budget: float | None
    prior_rms: float | None
    mean_rms: float | None
    rms_at_25_percent: float | None
    rms_at_50_percent: float | None
    rms_at_75_percent: float | None
    rms_at_100_percent: float | None


@dataclass(frozen=True, kw_only=True)
class RoughnessErrorRecord:
    """The final RMS error on rough and on smooth planning cells apart, rough judged on the
    true ground (`rover_sim.episode.metrics.rms_by_roughness`).

    Attributes:
        threshold_deg: a cell is rough when the 90th percentile of the true ground's pixel
            slopes within it is steeper than this, degrees.
        rough_cells, smooth_cells: how many cells are rough and smooth (count).
        rough_rms, smooth_rms: the final error over each set, field units; null with its
            reason when the set is empty or the run never fitted.
    """

    threshold_deg: float
    rough_cells: int
    smooth_cells: int
    rough_rms: float | None
    smooth_rms: float | None


@dataclass(frozen=True, kw_only=True)
class MetricsDocument:
    """A run's ``metrics.json`` (`docs/metrics.md` says what each key means).

    Per-sample sequences are aligned with `samples`; entries before the first fit are None.
    """

    schema_version: int = 1
    rover_sim_version: str = "unknown"
    terrain: str
    terrain_options: dict[str, Any] = field(default_factory=dict)
    model: str
    model_options: dict[str, Any] = field(default_factory=dict)
    strategy: str
    strategy_options: dict[str, Any] = field(default_factory=dict)
    seed: int
    mode: Mode
    noise_variance: float = 0.0
    seed_samples: int = 0
    metres_per_unit: float = 1.0
    grid_spacing_m: float | None = None
    grid_shape: tuple[int, int] | None = None
    grid_cells: int | None = None
    start_xy: tuple[float, float] | None = None
    true_min_xy: tuple[float, float] | None = None
    samples: tuple[SampleRecord, ...]
    rms: tuple[float | None, ...]
    mean_variance: tuple[float | None, ...] = ()
    fit_seconds: tuple[float | None, ...] = ()
    predict_seconds: tuple[float | None, ...] = ()
    grid_distance_m: tuple[float, ...]
    grid_distance_3d_m: tuple[float | None, ...] = ()
    convergence: ConvergenceRecord = field(default_factory=ConvergenceRecord)
    min_location_error_m: float | None = None
    # None in files from before these metrics (and in a report rebuilt from a log, for the
    # roughness, which needs the terrain).
    rms_over_budget: BudgetErrorRecord | None = None
    rms_by_roughness: RoughnessErrorRecord | None = None
    rejected_waypoints: int = 0
    wall_seconds: float | None = None
    ended_by: EndedBy = "samples"
    budget: BudgetRecord = field(default_factory=BudgetRecord)
    compute_flop: tuple[float | None, ...] = ()
    projection: ProjectionRecord | None = None
    orbital_map: OrbitalMapRecord = field(default_factory=OrbitalMapRecord)
    numerics: Numerics | None = None
    physics: PhysicsMetrics | None = field(default=None, metadata=FLATTEN)
    driven_distance_m: tuple[float, ...] = ()
    spent: SpentMetrics | None = field(default=None, metadata=FLATTEN)
    null_reasons: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the file (``null_reasons`` only when there are some)."""
        document = as_json(self)
        if not self.null_reasons:
            document.pop("null_reasons")
        return document

    @classmethod
    def from_json(cls, document: Mapping[str, Any]) -> MetricsDocument:
        """The record of a ``metrics.json`` object, of this release or an older one.

        Raises:
            ValueError: the object is not a run's metrics (a key without which no run was
                ever written is missing, or a value has the wrong shape).
        """
        return _from_json(cls, document, "")

    @property
    def physical(self) -> bool:
        """The run drove in physics mode (its physics metrics are in `physics`)."""
        return self.physics is not None


def read_metrics(path: Path) -> MetricsDocument:
    """A run folder's ``metrics.json`` (or the file itself), typed.

    Raises:
        UserError: no such file, not JSON, or not a run's metrics.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "metrics.json"
    try:
        return MetricsDocument.from_json(json.loads(path.read_text()))
    except FileNotFoundError:
        raise UserError(f"{str(path)!r} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, ValueError) as error:
        raise UserError(f"{str(path)!r} is not a run's metrics.json ({error})") from None


# --- the generic part: dataclasses to JSON, back, and to a JSON Schema ---------------------


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, vars(sys.modules[cls.__module__]))


def _is_union(tp: Any) -> bool:
    return get_origin(tp) in (Union, types.UnionType)


def as_json(value: Any) -> Any:
    """A record of this module (or any value built of them) as JSON values."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        for f in dataclasses.fields(value):
            item = getattr(value, f.name)
            if f.metadata.get("flatten"):
                if item is not None:
                    out.update(as_json(item))
            elif not (item is None and f.metadata.get("omit_none")):
                out[f.name] = as_json(item)
        return out
    if isinstance(value, Mapping):
        return {str(k): as_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [as_json(v) for v in value]
    return value


def _own_keys(cls: type) -> set[str]:
    """The JSON keys of a flattened group's type (its own and its flattened groups')."""
    keys = set()
    for f in dataclasses.fields(cls):
        if f.metadata.get("flatten"):
            keys |= _own_keys(_dataclass_in(_hints(cls)[f.name]))
        else:
            keys.add(f.name)
    return keys


def _dataclass_in(tp: Any) -> type:
    """The dataclass of an ``X | None`` annotation."""
    return next(t for t in (get_args(tp) if _is_union(tp) else (tp,)) if dataclasses.is_dataclass(t))


def _from_json(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise ValueError(f"{where or 'the document'} is {type(data).__name__}, not an object")
    hints = _hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        path = f"{where}.{f.name}" if where else f.name
        if f.metadata.get("flatten"):
            group = _dataclass_in(hints[f.name])
            if _own_keys(group) & set(data):  # the group is there: read its keys from here
                values[f.name] = _from_json(group, data, where)
            continue
        if f.name in data:
            values[f.name] = _convert(hints[f.name], data[f.name], path)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            if _allows_none(hints[f.name]):
                values[f.name] = None  # written by a release before the key existed
            else:
                raise ValueError(f"{path!r} is missing")
    try:
        return cls(**values)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{where or 'the document'}: {error}") from None


def _allows_none(tp: Any) -> bool:
    return tp is type(None) or (_is_union(tp) and type(None) in get_args(tp))


def _convert(tp: Any, value: Any, where: str) -> Any:
    if value is None:
        return None
    if _is_union(tp):
        options = [t for t in get_args(tp) if t is not type(None)]
        classes = [t for t in options if dataclasses.is_dataclass(t)]
        if classes and isinstance(value, Mapping):
            # The first whose required keys the object has (a physics leg before a budget stop).
            for option in classes:
                required = {
                    f.name
                    for f in dataclasses.fields(option)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
                }
                if required <= set(value):
                    return _from_json(option, value, where) if option is not LegReport else _leg(value)
            raise ValueError(f"{where!r} matches none of {[c.__name__ for c in classes]}")
        return _convert(options[0], value, where) if len(options) == 1 else value
    if tp is LegReport:
        return _leg(value)
    if dataclasses.is_dataclass(tp):
        return _from_json(tp, value, where)
    origin = get_origin(tp)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where!r} is {type(value).__name__}, not a list")
        args = get_args(tp)
        item = args[0] if len(args) == 2 and args[1] is Ellipsis else None
        if item is not None:
            return tuple(_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value))
        return tuple(
            _convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=False))
        )
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{where!r} is {type(value).__name__}, not an object")
        return dict(value)
    return value


def _leg(value: Mapping[str, Any]) -> LegReport:
    return LegReport.from_dict(value)  # old logs' legs lack later fields: their defaults


def _schema_of(tp: Any, defs: dict[str, Any]) -> dict[str, Any]:
    if tp is Any:
        return {}
    if tp is type(None):
        return {"type": "null"}
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer"}
    if tp is float:
        return {"type": "number"}
    if tp is str:
        return {"type": "string"}
    if _is_union(tp):
        return {"anyOf": [_schema_of(t, defs) for t in get_args(tp)]}
    origin = get_origin(tp)
    if origin is Literal:
        return {"enum": list(get_args(tp))}
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _schema_of(args[0], defs)}
        return {
            "type": "array",
            "prefixItems": [_schema_of(a, defs) for a in args],
            "minItems": len(args),
            "maxItems": len(args),
        }
    if origin is dict:
        return {"type": "object", "additionalProperties": _schema_of(get_args(tp)[1], defs)}
    if dataclasses.is_dataclass(tp):
        if tp.__name__ not in defs:
            defs[tp.__name__] = {}  # a placeholder first: a type may refer to itself
            defs[tp.__name__] = _object_schema(tp, defs)
        return {"$ref": f"#/$defs/{tp.__name__}"}
    raise TypeError(f"no JSON Schema for {tp!r}")


def _object_schema(cls: type, defs: dict[str, Any]) -> dict[str, Any]:
    properties, required, groups = _properties(cls, defs)
    schema: dict[str, Any] = {"type": "object", "properties": properties, "required": required}
    doc = (cls.__doc__ or "").strip().split("\n\n")[0]
    if doc and not doc.startswith(cls.__name__ + "("):
        schema = {"description": " ".join(doc.split()), **schema}
    if cls is not LegReport:  # a leg of an older log may carry keys later dropped
        schema["additionalProperties"] = False
    # A group's keys: all of them, or none.
    conditions = [
        {"anyOf": [{"required": keys}, {"not": {"anyOf": [{"required": [k]} for k in keys]}}]}
        for keys in groups
    ]
    if conditions:
        schema["allOf"] = conditions
    return schema


def _properties(cls: type, defs: dict[str, Any]) -> tuple[dict[str, Any], list[str], list[list[str]]]:
    hints = _hints(cls)
    properties: dict[str, Any] = {}
    required: list[str] = []
    groups: list[list[str]] = []
    for f in dataclasses.fields(cls):
        if f.metadata.get("flatten"):
            inner, inner_required, inner_groups = _properties(_dataclass_in(hints[f.name]), defs)
            properties.update(inner)
            groups.append(inner_required)
            groups.extend(inner_groups)
            continue
        properties[f.name] = _schema_of(hints[f.name], defs)
        omit = f.metadata.get("omit_none") or f.name == "null_reasons"
        if not omit:
            required.append(f.name)
    return properties, required, groups


def json_schema() -> dict[str, Any]:
    """The JSON Schema of ``metrics.json`` files of `SCHEMA_VERSION` (draft 2020-12)."""
    defs: dict[str, Any] = {}
    top = _object_schema(MetricsDocument, defs)
    top["properties"]["schema_version"] = {"const": SCHEMA_VERSION}
    # Physics runs carry the physics metrics; grid runs do not.
    optional = {f.name for f in dataclasses.fields(PhysicsMetrics) if f.metadata.get("omit_none")}
    physics_keys = [k for k in _own_keys(PhysicsMetrics) if k not in optional]
    top["allOf"] = [
        *top.get("allOf", []),
        {
            "if": {"properties": {"mode": {"const": "physics"}}},
            "then": {"required": sorted(physics_keys)},
            "else": {"not": {"anyOf": [{"required": [k]} for k in sorted(_own_keys(PhysicsMetrics))]}},
        },
    ]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "rover-sim metrics.json",
        "description": (
            "One run's metrics. Generated from rover_sim.records.metrics_file; "
            "docs/metrics.md says what each key means. Numbers that cannot be computed are "
            "null, and null_reasons says why."
        ),
        **top,
        "$defs": dict(sorted(defs.items())),
    }


def schema_text() -> str:
    """``docs/metrics.schema.json``'s text."""
    return json.dumps(json_schema(), indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(schema_text())
