"""Every run option, defined once: `RunConfig`'s fields carry their type, default, unit,
accepted range and help, and everything else is derived from them.

- the ``rover-sim run`` / ``compare`` flags (`add_flags`, `config_from_flags`);
- the checks (`check_options`, which `RunConfig.validate` runs before its cross-option checks);
- the campaign file's keys (`campaign_keys`, `campaign_value`);
- the reference table in ``docs/run-options.md`` (`markdown_table`; a test holds the
  file to it).

To add a run option, add a field with `option(...)` here and use it where the run is
assembled (`rover_sim.runs.run`). Nothing else needs to know.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from rover_sim.episode import DEFAULT_SEED_SAMPLES
from rover_sim.episode.budget import Budget
from rover_sim.episode.orbital import MAP_PRESETS, MapProduct, map_product
from rover_sim.errors import UserError
from rover_sim.sim.timing import DEFAULT_TIMESTEP_S, MAX_TIMESTEP_S
from terrains.base import GRAVITY_M_S2

__all__ = [
    "MODES",
    "OptionSpec",
    "RunConfig",
    "RunOption",
    "add_flags",
    "campaign_keys",
    "campaign_value",
    "check_options",
    "config_from_flags",
    "markdown_table",
    "option",
    "parse_key_value",
    "parse_key_values",
    "run_options",
]

MODES = ("physics", "grid")
#: Run options that are the GeoTIFF reader's (`terrains.geotiff.terrain_from_geotiff`) keywords.
GEOTIFF_OPTIONS = (
    "dem_scale",
    "dem_nodata",
    "science_scale",
    "science_nodata",
    "swath_m",
    "spacing_m",
    "dem_center_xy_m",
    "dem_center_lat_lon",
)
#: Groups of the CLI's help, in order.
GROUPS = ("world", "method", "episode", "physics")


@dataclass(frozen=True)
class OptionSpec:
    """What a run option means, beyond its name, type and default (the field's).

    Attributes:
        help: one line for ``--help`` and the docs.
        flag: the CLI flag (``--speed-limit``); None: not on the command line.
        unit: the unit of the value, as the docs print it ("m/s"); "" for none.
        low, high: the accepted range (None: unbounded); ``low_open``/``high_open`` exclude
            the bound itself.
        choices: the accepted values of a text option.
        group: the ``--help`` group (`GROUPS`).
        campaign: where a campaign file sets it: "top" (a key of the file), "strategy" (a
            key of each ``[[strategies]]`` entry), "terrain" (a key of a DEM's entry in
            ``terrains``), or None (the file sets it otherwise, as its ``terrains``,
            ``models`` and ``seeds`` lists; see ``campaign_note``).
        campaign_note: how a campaign sets an option whose ``campaign`` is None.
        physics_only: meaningful in ``--mode physics`` only; set in grid mode it is an error.
        needs: another option that must be set with this one (``dem``).
        metavar: the value's name in ``--help``.
        negate: the flag turns a True default off (``--no-render``).
        key_values: the flag takes ``KEY=VALUE``, repeatable, into a dict.
    """

    help: str
    flag: str | None = None
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    group: str = "episode"
    campaign: str | None = "top"
    campaign_note: str = ""
    physics_only: bool = False
    needs: str | None = None
    metavar: str | None = None
    negate: bool = False
    key_values: bool = False


def option(default: Any = None, **spec: Any) -> Any:
    """A `RunConfig` field: its default and its `OptionSpec`."""
    if isinstance(default, dict):
        return field(default_factory=dict, metadata={"option": OptionSpec(**spec)})
    return field(default=default, metadata={"option": OptionSpec(**spec)})


@dataclass(frozen=True)
class RunOption:
    """One run option as the derived interfaces see it: name, value type, default and spec."""

    name: str
    type: type
    optional: bool
    default: Any
    spec: OptionSpec

    @property
    def range_text(self) -> str:
        """The accepted values in words: "> 0", "(0, 0.01]", "physics or grid", ""."""
        spec = self.spec
        if spec.choices:
            return " or ".join(spec.choices)
        if spec.low is not None and spec.high is not None:
            return (
                f"{'(' if spec.low_open else '['}{spec.low:g}, {spec.high:g}{')' if spec.high_open else ']'}"
            )
        if spec.low is not None:
            return f"{'>' if spec.low_open else '>='} {spec.low:g}"
        if spec.high is not None:
            return f"{'<' if spec.high_open else '<='} {spec.high:g}"
        return ""

    @property
    def label(self) -> str:
        """How an error names the option: its flag and its field (``--noise (noise_variance)``)."""
        return f"{self.spec.flag} ({self.name})" if self.spec.flag else self.name


@dataclass(frozen=True)
class RunConfig:
    """What to run: every run option, with its meaning in its `OptionSpec`."""

    # -- world
    terrain: str = option(
        "parabola",
        help="terrain name (see `rover-sim list`)",
        flag="--terrain",
        group="world",
        campaign=None,
        campaign_note="the `terrains` list",
    )
    dem: str | None = option(
        help="DEM to drive on: GeoTIFF/COG, ISIS3 cube, PDS4 or PDS3 label, read by GDAL (replaces --terrain)",
        flag="--dem",
        group="world",
        metavar="PATH",
        campaign="terrain",
    )
    science: str | None = option(
        help="science map, any format --dem reads, in any CRS (default: the elevation is the field)",
        flag="--science",
        group="world",
        metavar="PATH",
        campaign="terrain",
        needs="dem",
    )
    dem_scale: float | None = option(
        help="GeoTIFF: metres per stored DEM unit (e.g. 0.5)",
        flag="--dem-scale",
        unit="m",
        group="world",
        low=0,
        low_open=True,
        campaign="terrain",
        needs="dem",
    )
    dem_nodata: float | None = option(
        help="GeoTIFF: the DEM's nodata value (e.g. 32767)",
        flag="--dem-nodata",
        group="world",
        campaign="terrain",
        needs="dem",
    )
    science_scale: float | None = option(
        help="GeoTIFF: scale applied to stored science values",
        flag="--science-scale",
        group="world",
        campaign="terrain",
        needs="dem",
    )
    science_nodata: float | None = option(
        help="GeoTIFF: the science raster's nodata value (e.g. -9999)",
        flag="--science-nodata",
        group="world",
        campaign="terrain",
        needs="dem",
    )
    swath_m: float | None = option(
        help="GeoTIFF: edge length of the planning swath",
        flag="--swath-m",
        unit="m",
        group="world",
        campaign="terrain",
        needs="dem",
    )
    spacing_m: float | None = option(
        help="GeoTIFF: planning grid spacing",
        flag="--spacing-m",
        unit="m",
        group="world",
        campaign="terrain",
        needs="dem",
    )
    dem_center_xy_m: str | None = option(
        help="DEM: centre the swath at map X,Y in the DEM's projection (reads only the swath's window)",
        flag="--dem-center-xy-m",
        unit="m",
        group="world",
        metavar="X,Y",
        campaign="terrain",
        needs="dem",
    )
    dem_center_lat_lon: str | None = option(
        help="DEM: centre the swath at LAT,LON in degrees (east positive), through the DEM's CRS",
        flag="--dem-center-lat-lon",
        unit="deg",
        group="world",
        metavar="LAT,LON",
        campaign="terrain",
        needs="dem",
    )
    terrain_options: dict[str, Any] = option(
        {},
        help="terrain option KEY=VALUE (repeatable)",
        flag="--terrain-option",
        group="world",
        key_values=True,
        campaign=None,
        campaign_note="`[terrain_options.NAME]` tables, or a terrain entry's `options`",
    )
    map_product: str = option(
        "exact",
        help="the orbital map the strategy plans on (its terrain view), never the ground: exact, the terrain's "
        "orbital source itself (the ground less its unseen hazards); lola, a LOLA-like polar gridded DEM "
        "({lola}); nac, an LROC NAC-like stereo DTM ({nac}); both shrunk with --world-scale; "
        "--map-resolution-m and --map-noise-m replace either part".format(
            **{
                name: f"{product.resolution_m:g} m posting, {product.noise_m:g} m height error"
                for name, product in MAP_PRESETS.items()
                if not product.exact
            }
        ),
        flag="--map",
        choices=tuple(MAP_PRESETS),
        group="world",
    )
    map_resolution_m: float | None = option(
        help="the orbital map's posting: its source area-averaged to pixels of this size, in the "
        "terrain's metres, not shrunk with --world-scale (default: the --map product's)",
        flag="--map-resolution-m",
        unit="m",
        low=0,
        low_open=True,
        group="world",
        metavar="M",
    )
    map_noise_m: float | None = option(
        help="standard deviation of the orbital map's Gaussian height error, independent per map pixel and "
        "drawn from the run's seed, in the terrain's metres, not shrunk with --world-scale (default: "
        "the --map product's)",
        flag="--map-noise-m",
        unit="m",
        low=0,
        group="world",
        metavar="M",
    )
    # -- method
    model: str = option(
        "gp",
        help="gp, bnn, a plugin name, module:Class or file.py:Class",
        flag="--model",
        group="method",
        campaign=None,
        campaign_note="the `models` list",
    )
    strategy: str = option(
        "active",
        help="snake, spiral, active, a plugin name, module:Class or file.py:Class",
        flag="--strategy",
        group="method",
        campaign=None,
        campaign_note="each `[[strategies]]` entry's `name`",
    )
    horizon: str | None = option(
        help="a strategy option: the active learner's prediction horizon (nn, local or global)",
        flag="--horizon",
        group="method",
        campaign="strategy",
    )
    stride: int | None = option(
        help="a strategy option: the science-blind paths' d_sample in cells (default: the terrain's)",
        flag="--stride",
        group="method",
        low=1,
        campaign="strategy",
    )
    model_options: dict[str, Any] = option(
        {},
        help="model option KEY=VALUE (repeatable), e.g. iterations=1000",
        flag="--model-option",
        group="method",
        key_values=True,
        campaign=None,
        campaign_note="`[model_options.NAME]` tables",
    )
    strategy_options: dict[str, Any] = option(
        {},
        help="strategy option KEY=VALUE (repeatable)",
        flag="--strategy-option",
        group="method",
        key_values=True,
        campaign=None,
        campaign_note="each `[[strategies]]` entry's `options` table",
    )
    # -- episode
    seed: int = option(
        0,
        help="seed of the start cell, the noise and the model",
        flag="--seed",
        low=0,
        campaign=None,
        campaign_note="the `seeds` list",
    )
    mode: str = option(
        "physics",
        help="physics: drive there in MuJoCo; grid: arrive exactly at the planned cell, as the paper",
        flag="--mode",
        choices=MODES,
    )
    samples: int | None = option(
        help="total samples, the seed samples included (default: the terrain's)",
        flag="--samples",
        low=1,
    )
    noise_variance: float = option(
        0.0,
        help="measurement noise variance, in the field's units squared",
        flag="--noise",
        low=0,
        metavar="VARIANCE",
    )
    seed_samples: int = option(
        DEFAULT_SEED_SAMPLES,
        help="samples before the first model fit",
        flag="--seed-samples",
        low=1,
    )
    budget_energy_j: float | None = option(
        help="battery energy the run may spend (drive, hotel load, measurements, the learner's "
        "computing); the run ends when it is spent",
        flag="--budget-energy",
        unit="J",
        low=0,
        low_open=True,
        physics_only=True,
        metavar="J",
    )
    budget_time_s: float | None = option(
        help="mission time the run may take (driving, measuring, computing); the run ends when it is spent",
        flag="--budget-time",
        unit="s",
        low=0,
        low_open=True,
        physics_only=True,
        metavar="S",
    )
    budget_distance_m: float | None = option(
        help="distance the rover may drive (grid mode: the grid distance); the run ends when it is spent",
        flag="--budget-distance",
        unit="m",
        low=0,
        low_open=True,
        metavar="M",
    )
    stuck_cost_s: float = option(
        0.0,
        help="mission time each failed leg costs: a stuck or timed-out rover's extraction, a tipped "
        "one's righting (unless --tip-over-ends-run), paid in mission time and in the hotel load over "
        "it; strategies know it (0: a failure costs only what its leg spent)",
        flag="--stuck-cost-s",
        unit="s",
        low=0,
        physics_only=True,
        metavar="S",
    )
    tip_over_ends_run: bool = option(
        False,
        help="a tip-over ends the mission (the sample is taken where the rover came to rest); "
        "without it the rover is set upright where it can stand and goes on",
        flag="--tip-over-ends-run",
        physics_only=True,
    )
    # -- physics
    rover: str = option(
        "sojourner",
        help="rover preset: a name (see `rover-sim list`), module:NAME or file.py:NAME",
        flag="--rover",
        group="physics",
        physics_only=True,
    )
    soil: str | None = option(
        help="the ground under the wheels: a name (see `rover-sim list`), module:NAME or file.py:NAME "
        "(default: the terrain's, rigid for every built-in terrain)",
        flag="--soil",
        group="physics",
        physics_only=True,
    )
    soil_variation: bool = option(
        False,
        help="a soil the rover does not know: the wheels drive on the soil drawn from its published "
        "parameter ranges (one relative density for the strength parameters, seeded by --seed), while "
        "the strategies' cost prior keeps the nominal soil; metrics.json and the log record the draw",
        flag="--soil-variation",
        group="physics",
        physics_only=True,
    )
    speed_limit_m_s: float | None = option(
        help="rover top speed (default: the controller's, 0.2 m/s)",
        flag="--speed-limit",
        unit="m/s",
        low=0,
        low_open=True,
        group="physics",
        physics_only=True,
        metavar="M/S",
    )
    body: str | None = option(
        help="the body the terrain lies on, which sets gravity: "
        + ", ".join(f"{name} {value:g}" for name, value in GRAVITY_M_S2.items())
        + " m/s² (default: the terrain's own; a DEM's is its CRS's body, else the Moon's)",
        flag="--body",
        choices=tuple(GRAVITY_M_S2),
        group="physics",
        physics_only=True,
    )
    gravity_m_s2: float | None = option(
        help="gravity (default: the terrain's)",
        flag="--gravity",
        unit="m/s²",
        low=0,
        low_open=True,
        group="physics",
        physics_only=True,
        metavar="M/S2",
    )
    timestep_s: float | None = option(
        help=f"physics step (default {DEFAULT_TIMESTEP_S:g} s; larger is faster, with more wheel slip and energy)",
        flag="--timestep",
        unit="s",
        low=0,
        low_open=True,
        high=MAX_TIMESTEP_S,
        group="physics",
        physics_only=True,
        metavar="S",
    )
    world_scale: float | None = option(
        help="shrink the world by this factor, slopes kept (default 1)",
        flag="--world-scale",
        low=0,
        low_open=True,
        high=1,
        group="physics",
        metavar="S",
    )
    render: bool = option(
        True,
        help="write the video, camera images and figures (--no-render: none of them)",
        flag="--no-render",
        negate=True,
        group="physics",
    )
    frame_rate_hz: float = option(
        0.5,
        help="video frames per simulated second (played back at 10 fps)",
        flag="--frame-rate",
        unit="Hz",
        low=0,
        low_open=True,
        group="physics",
        metavar="HZ",
    )
    ros2: bool = option(
        False,
        help="also write the log as a ROS 2 bag in RUN_DIR/ros2 when the run ends (as `rover-sim export ros2`; "
        "needs the ros2 extra: pip install 'rover-sim[ros2]'; see docs/ros2.md)",
        flag="--ros2",
    )
    view: bool = option(
        False,
        help="watch the run live in MuJoCo's viewer, following the rover, with its path, plan and samples "
        "(needs a display; headless: xvfb-run -a)",
        flag="--view",
        group="physics",
        physics_only=True,
        campaign=None,
        campaign_note="not in campaigns: a window per trial, on a machine that may have no display",
    )
    live: str | None = option(
        help="serve the run's log live over Foxglove's WebSocket protocol while it runs, on [HOST:]PORT "
        "(host 127.0.0.1 unless given; port 0: any free one): the topics and schemas of run.mcap",
        flag="--live",
        group="episode",
        metavar="[HOST:]PORT",
        campaign=None,
        campaign_note="not in campaigns: one port serves one run, and a campaign runs several at once",
    )

    @property
    def resolved_terrain_options(self) -> dict[str, Any]:
        """The terrain's options: ``terrain_options`` and the GeoTIFF reader's options that are set."""
        given = {name: getattr(self, name) for name in GEOTIFF_OPTIONS if getattr(self, name) is not None}
        return {**self.terrain_options, **given}

    @property
    def resolved_strategy_options(self) -> dict[str, Any]:
        """The strategy's options: ``strategy_options`` and ``horizon`` and ``stride`` where
        set (they are strategy options; a strategy that lacks one rejects it)."""
        given = {
            name: getattr(self, name) for name in ("horizon", "stride") if getattr(self, name) is not None
        }
        return {**self.strategy_options, **given}

    @property
    def resolved_map(self) -> MapProduct:
        """The orbital map product (`rover_sim.episode.orbital.map_product`): the ``--map``
        preset shrunk with the world (``world_scale``, or the terrain option of that name;
        a GeoTIFF is not shrunk), and ``--map-resolution-m`` / ``--map-noise-m`` where set."""
        scale = self.world_scale if self.world_scale is not None else self.terrain_options.get("world_scale")
        if self.dem or not isinstance(scale, (int, float)) or isinstance(scale, bool):
            scale = 1.0
        return map_product(
            self.map_product, resolution_m=self.map_resolution_m, noise_m=self.map_noise_m, world_scale=scale
        )

    @property
    def budget(self) -> Budget:
        """The run's budgets (`rover_sim.episode.budget.Budget`)."""
        return Budget(
            energy_j=self.budget_energy_j, time_s=self.budget_time_s, distance_m=self.budget_distance_m
        )

    def validate(self) -> None:
        """Check every option against its spec, then the rules between options.

        Raises:
            UserError: naming the bad value and what would be accepted.
        """
        if self.mode == "grid" and (self.budget_energy_j is not None or self.budget_time_s is not None):
            given = [flag for flag, value in (("--budget-energy", self.budget_energy_j),
                                              ("--budget-time", self.budget_time_s)) if value is not None]  # fmt: skip
            raise UserError(
                f"{' and '.join(given)} {'apply' if len(given) > 1 else 'applies'} to --mode physics only: the grid rover spends no energy or "
                "time, so in grid mode only the distance budget (--budget-distance) applies"
            )
        check_options(self)
        if self.live is not None:
            from rover_sim.records.live import LiveAddress

            LiveAddress.parse(self.live)
        if self.body is not None and self.gravity_m_s2 is not None:
            raise UserError(
                f"--body {self.body} and --gravity {self.gravity_m_s2:g} both set gravity; give one"
            )
        if self.samples is not None and self.samples < self.seed_samples:
            raise UserError(
                f"samples must be at least the {self.seed_samples} seed samples "
                f"(the count includes them), got {self.samples}"
            )


def _value_type(annotation: Any) -> tuple[type, bool]:
    """(the value type, whether None is allowed) of a field annotation such as ``float | None``."""
    origin = typing.get_origin(annotation)
    if origin in (types.UnionType, typing.Union):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _value_type(members[0])[0], True
    return (origin or annotation), False


@functools.cache
def run_options(config_type: type = RunConfig) -> tuple[RunOption, ...]:
    """The run options of ``config_type`` (`RunConfig` or a subclass), in field order."""
    hints = typing.get_type_hints(config_type)
    found = []
    for item in dataclasses.fields(config_type):
        spec = item.metadata.get("option")
        if spec is None:
            continue
        kind, optional = _value_type(hints[item.name])
        default = {} if item.default_factory is dict else item.default
        found.append(RunOption(item.name, kind, optional, default, spec))
    return tuple(found)


# -- checks ---------------------------------------------------------------------------------


def _type_error(run_option: RunOption, value: Any) -> str | None:
    kind = run_option.type
    if value is None:
        return None if run_option.optional else "a value"
    if kind is bool:
        return None if isinstance(value, bool) else "true or false"
    if isinstance(value, bool):
        return {int: "a whole number", float: "a number", str: "text", dict: "a table of options"}[kind]
    if kind is int:
        return None if isinstance(value, int) else "a whole number"
    if kind is float:
        if not isinstance(value, (int, float)):
            return "a number"
        return None if math.isfinite(value) else "a finite number"
    if kind is str:
        return None if isinstance(value, str) else "text"
    if kind is dict:
        return None if isinstance(value, dict) else "a table of options"
    raise TypeError(f"run option {run_option.name}: unsupported type {kind}")


def _in_range(spec: OptionSpec, value: Any) -> bool:
    if spec.choices is not None and value not in spec.choices:
        return False
    if spec.low is not None and (value < spec.low or (spec.low_open and value == spec.low)):
        return False
    return not (spec.high is not None and (value > spec.high or (spec.high_open and value == spec.high)))


def check_value(run_option: RunOption, value: Any, *, label: str | None = None) -> None:
    """One option's value against its type and range; ``label`` names it in the error
    (default `RunOption.label`, its flag and field).

    Raises:
        UserError: e.g. "--speed-limit (speed_limit_m_s) must be > 0 m/s, got -1.0".
    """
    label = label or run_option.label
    wanted = _type_error(run_option, value)
    if wanted is not None:
        raise UserError(f"{label} must be {wanted}, got {value!r}")
    if value is None or run_option.type in (bool, dict, str) and run_option.spec.choices is None:
        return
    if not _in_range(run_option.spec, value):
        accepted = run_option.range_text
        unit = f" {run_option.spec.unit}" if run_option.spec.unit and not run_option.spec.choices else ""
        if run_option.spec.choices:
            raise UserError(
                f"unknown {run_option.name} {value!r}; expected one of {', '.join(run_option.spec.choices)}"
            )
        words = f"in {accepted}" if accepted.startswith(("(", "[")) else accepted
        raise UserError(f"{label} must be {words}{unit}, got {value!r}")


def check_options(config: Any) -> None:
    """Every option of ``config`` against its spec, and the rules its spec states
    (``physics_only``, ``needs``).

    Raises:
        UserError: the first bad value, naming it and what would be accepted.
    """
    all_options = run_options(type(config))
    for run_option in all_options:
        check_value(run_option, getattr(config, run_option.name))
    for run_option in all_options:
        value = getattr(config, run_option.name)
        if value is None or value == run_option.default:
            continue
        spec = run_option.spec
        if spec.needs and getattr(config, spec.needs) is None:
            needed = next(o for o in all_options if o.name == spec.needs)
            raise UserError(f"{run_option.label} needs {needed.label}")
    physics = [o for o in all_options if o.spec.physics_only and getattr(config, o.name) != o.default]
    if config.mode != "physics" and physics:
        names = ", ".join(o.spec.flag or o.name for o in physics)
        raise UserError(f"{names} apply to --mode physics only; this run is --mode {config.mode}")


# -- the command line -----------------------------------------------------------------------


def parse_key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` from the command line; VALUE becomes an int, float, bool or string."""
    key, sep, raw = text.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or not key.isidentifier():
        raise UserError(f"option {text!r} is not of the form KEY=VALUE")
    lowered = raw.strip().lower()
    if lowered in ("true", "false"):
        return key, lowered == "true"
    for convert in (int, float):
        try:
            return key, convert(raw)
        except ValueError:
            pass
    return key, raw


def parse_key_values(pairs: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` texts as a dict (`parse_key_value`)."""
    return dict(parse_key_value(p) for p in pairs)


def _parser_of(kind: type) -> Any:
    """Text to ``kind`` for argparse; the range is checked later, with every other check."""
    names = {int: "a whole number", float: "a number"}

    def parse(text: str) -> Any:
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {names[kind]}, got {text!r}") from None

    return parse


def add_flags(
    parser: argparse.ArgumentParser, *, exclude: Sequence[str] = (), config_type: type = RunConfig
) -> None:
    """Add a flag for every run option of ``config_type`` that has one, grouped as `GROUPS`.

    Flags default to None (not given), so that `config_from_flags` leaves the option's own
    default in place and ``--help`` shows that default from the spec.
    """
    groups = {name: parser.add_argument_group(name) for name in GROUPS}
    for run_option in run_options(config_type):
        spec = run_option.spec
        if spec.flag is None or run_option.name in exclude:
            continue
        group = groups.get(spec.group) or groups.setdefault(spec.group, parser.add_argument_group(spec.group))
        text = spec.help + (f" [{spec.unit}]" if spec.unit else "")
        shown = run_option.default not in (None, {}) and not isinstance(run_option.default, bool)
        if shown and "default" not in spec.help:
            text += f"; default {run_option.default}"
        if spec.negate:
            group.add_argument(spec.flag, dest=run_option.name, action="store_const", const=False, help=text)
        elif spec.key_values:
            group.add_argument(
                spec.flag, dest=run_option.name, action="append", metavar="KEY=VALUE", help=text
            )
        elif run_option.type is bool:
            group.add_argument(spec.flag, dest=run_option.name, action="store_const", const=True, help=text)
        else:
            kind = run_option.type if run_option.type in (int, float) else str
            group.add_argument(
                spec.flag,
                dest=run_option.name,
                type=_parser_of(kind) if kind is not str else str,
                metavar=spec.metavar or {int: "N", float: "X"}.get(kind, "NAME"),
                help=text,
            )


def config_from_flags(args: argparse.Namespace, *, config_type: type = RunConfig) -> Any:
    """The ``config_type`` that parsed flags describe; options not given keep their defaults."""
    values: dict[str, Any] = {}
    for run_option in run_options(config_type):
        given = getattr(args, run_option.name, None)
        if given is None:
            continue
        values[run_option.name] = parse_key_values(given) if run_option.spec.key_values else given
    return config_type(**values)


# -- campaign files -------------------------------------------------------------------------


def campaign_keys(where: str = "top", *, config_type: type = RunConfig) -> dict[str, RunOption]:
    """The run options a campaign file sets at ``where`` ("top", "strategy" or "terrain"), by key."""
    return {o.name: o for o in run_options(config_type) if o.spec.campaign == where}


def campaign_value(run_option: RunOption, value: Any, where: str) -> Any:
    """``value`` of a campaign key, checked against the option's type and range.

    Raises:
        UserError: "FILE: 'samples' must be a whole number, got 'many'" and the like.
    """
    try:
        check_value(run_option, value, label=repr(run_option.name))
    except UserError as error:
        raise UserError(f"{where}: {error}") from None
    return value


# -- docs -----------------------------------------------------------------------------------


def markdown_table(config_type: type = RunConfig) -> str:
    """The run options as a Markdown table: the docs page's body (a test holds the two equal)."""
    lines = [
        "| option | CLI flag | campaign key | type | unit | default | accepted | meaning |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run_option in run_options(config_type):
        spec = run_option.spec
        if spec.campaign == "top":
            key = f"`{run_option.name}`"
        elif spec.campaign == "strategy":
            key = f"`{run_option.name}` in `[[strategies]]`"
        elif spec.campaign == "terrain":
            key = f"`{run_option.name}` in a DEM's `terrains` entry"
        else:
            key = spec.campaign_note or "—"
        default = "—" if run_option.default in (None, {}) else f"`{run_option.default}`"
        kind = "KEY=VALUE…" if spec.key_values else run_option.type.__name__
        accepted = run_option.range_text
        if spec.physics_only:
            accepted = (accepted + "; " if accepted else "") + "physics mode only"
        if spec.needs:
            accepted = (accepted + "; " if accepted else "") + f"needs `{spec.needs}`"
        flag = f"`{spec.flag}`" if spec.flag else "—"
        lines.append(
            f"| `{run_option.name}` | {flag} | {key} | {kind} | {spec.unit or '—'} | {default} | "
            f"{accepted or 'any'} | {spec.help} |"
        )
    return "\n".join(lines)


DOCS_HEADER = """# Run options

Every option of `rover-sim run` and `rover-sim compare`, and the campaign key that sets it.
This table is generated from `rover_sim/runs/options.py` (`python -m rover_sim.runs.options
> docs/run-options.md`); a test fails when the two differ.

"""

if __name__ == "__main__":
    print(DOCS_HEADER + markdown_table())
