"""The campaign file: terrains x models x strategies x seeds and the run options they share.

A campaign file names what to combine, and the run options every trial shares::

    mode = "grid"
    samples = 40
    terrains = ["parabola", "townsend"]
    models = ["gp"]
    seeds = [0, 1, 2]

    [[strategies]]
    name = "snake"

    [[strategies]]
    name = "active"
    horizon = "nn"

A terrain entry can also be a table with its own label, noise and terrain options::

    terrains = ["parabola", { name = "parabola", label = "parabola-noisy", noise_variance = 0.02 }]

Several realisations of one terrain (a generator's ``seed`` option) are entries of one
``group``: each is labelled apart (by default ``NAME-terrain-seedN``), and the report pairs
trials by realisation and start seed and draws its inference over the group, so that it
covers terrains as well as starts::

    terrains = [
        { name = "lunar-3km", group = "craters", options = { seed = 1, world_scale = 0.05 } },
        { name = "lunar-3km", group = "craters", options = { seed = 2, world_scale = 0.05 } },
    ]

A DEM is an entry with ``dem`` in place of ``name``, and the reader's run options as its
keys (``science``, ``swath_m``, ``spacing_m``, ``dem_center_lat_lon`` or ``dem_center_xy_m``
as text or as a pair, ``dem_scale`` and the rest; `rover_sim.runs.options.GEOTIFF_OPTIONS`).
Paths are relative to the campaign file; the label defaults to the file's stem::

    terrains = [
        { dem = "ldem_80s_20m.tif", label = "shackleton-rim", swath_m = 3000, spacing_m = 250,
          dem_center_lat_lon = [-89.45, 222.7] },
    ]

The comparisons the campaign is run to test are named as primary; the report corrects
their p-values for multiplicity together (Holm) and marks every other test exploratory
(`rover_sim.records.paired`)::

    [[primary]]
    a = "cost_aware"            # strategy labels
    b = "active-local"
    metric = "final_rms"        # a key of rover_sim.records.paired.PAIRED_METRICS
    direction = "less"          # optional: A's mean expected below B's ("greater": above)
    target_ratio = 0.85         # optional: mean(A) / mean(B) expected at most this
    terrains = ["craters"]      # optional: terrain groups (default: every one)
    models = ["gp"]             # optional (default: every model)

The conditions a campaign compares its strategies under (a failure cost, a map product,
hazards on the ground) are ``[[conditions]]``: each repeats every terrain under its run
options and terrain options, as its own terrains (``LABEL@CONDITION``, grouped as
``GROUP@CONDITION``), so that strategies are compared within a condition and a primary
comparison names the condition's group::

    [[conditions]]
    label = "extraction"
    options = { stuck_cost_s = 900 }                   # run options (top-level keys)
    terrain_options = { rock_abundance = 0.05 }        # merged into every terrain's options

`load_campaign` turns the file into `Trial` values, checking every name, option and count
before anything runs; `select` keeps the ones ``--only`` asks for.
"""

from __future__ import annotations

import dataclasses
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rover_sim.errors import UserError
from rover_sim.records.paired import PAIRED_METRICS, PrimaryComparison
from rover_sim.runs.options import RunConfig, campaign_keys, campaign_value

__all__ = ["FILTER_KEYS", "Trial", "load_campaign", "preflight", "select", "terrain_key"]

#: Keys of the campaign file's own structure; its other keys are run options
#: (`rover_sim.runs.options.campaign_keys`), shared by every trial.
STRUCTURE_KEYS = {"name", "terrains", "models", "seeds", "strategies", "model_options", "terrain_options",
                  "primary", "conditions"}  # fmt: skip
#: Keys of a ``[[conditions]]`` entry.
CONDITION_KEYS = {"label", "options", "terrain_options"}
#: Keys of a ``[[strategies]]`` entry besides the run options it sets (``horizon``, ``stride``).
STRATEGY_ENTRY_KEYS = {"name", "options", "label"}
TERRAIN_KEYS = {"name", "label", "group", "noise_variance", "options"}
#: Keys of a ``[[primary]]`` entry (`rover_sim.records.paired.PrimaryComparison`).
PRIMARY_KEYS = {"a", "b", "metric", "direction", "target_ratio", "terrains", "models"}
#: What ``--only KEY=V1,V2`` can select on.
FILTER_KEYS = ("terrains", "models", "strategies", "seeds")


@dataclass(frozen=True)
class Trial:
    """One run of a campaign: an identifier, the run's configuration, and the labels that
    name its place in the campaign (environment, model, strategy, seed).

    Attributes:
        environment: the terrain entry's label: one realisation of a terrain.
        group: the terrain group the report's inference pools realisations over (the
            entry's ``group``; its label without one).
        primary: the comparisons the campaign names as primary (the same on every trial
            of a campaign, so that any selection of its trials carries them).
    """

    id: str
    config: RunConfig
    environment: str = ""
    strategy_label: str = ""
    group: str = ""
    primary: tuple[PrimaryComparison, ...] = ()

    def filter_values(self) -> dict[str, set[str]]:
        """The names ``--only`` can select this trial by, per key (see `select`)."""
        return {"terrains": {self.environment, self.group or self.environment}, "models": {self.config.model},
                "strategies": {self.strategy_label}, "seeds": {str(self.config.seed)}}  # fmt: skip

    def matches(self, selection: dict[str, set[str]]) -> bool:
        """Whether this trial is in ``selection`` (see `select`)."""
        values = self.filter_values()
        return all(values[key] & wanted for key, wanted in selection.items())


def select(trials: list[Trial], only: list[str]) -> list[Trial]:
    """The trials that ``--only KEY=V1,V2`` filters keep (all of them when ``only`` is empty).

    KEY is one of terrains (the entry's label or its group), models, strategies (the entry's
    label) or seeds; several filters all apply.
    """
    selection: dict[str, set[str]] = {}
    for item in only:
        key, sep, values = item.partition("=")
        if not sep or key not in FILTER_KEYS or not values:
            raise UserError(f"--only takes KEY=V1,V2 with KEY one of {', '.join(FILTER_KEYS)}, got {item!r}")
        selection[key] = {v.strip() for v in values.split(",") if v.strip()}
    # A value that names nothing (a misspelt label) would otherwise narrow the run silently.
    for key, wanted in selection.items():
        known = set().union(*(trial.filter_values()[key] for trial in trials))
        unknown = sorted(wanted - known)
        if trials and unknown:
            accepted = sorted(known, key=lambda v: (len(v), v) if key == "seeds" else (0, v))
            raise UserError(
                f"--only {key}={unknown[0]!r} names none of the campaign's {key}; accepted: {', '.join(accepted)}"
            )
    chosen = [trial for trial in trials if trial.matches(selection)]
    if trials and not chosen:
        raise UserError(f"--only {' '.join(only)} selects none of the campaign's {len(trials)} trials")
    return chosen


def _list(document: dict[str, Any], key: str, kind: type | tuple[type, ...], path: Path) -> list[Any]:
    value = document.get(key)
    if not isinstance(value, list) or not value:
        raise UserError(f"{path}: {key!r} must be a non-empty list, got {value!r}")
    for item in value:
        if not isinstance(item, kind) or isinstance(item, bool):
            words = {int: "whole number", str: "string", dict: "table"}
            names = " or ".join(
                words.get(k, k.__name__) for k in (kind if isinstance(kind, tuple) else (kind,))
            )
            raise UserError(f"{path}: every entry of {key!r} must be a {names}, got {item!r}")
    return value


def _terrain_entry(
    entry: str | dict[str, Any], path: Path
) -> tuple[str, str, dict[str, Any], dict[str, Any], str]:
    """(label, terrain name, terrain options, run settings, group) for one entry of ``terrains``."""
    if isinstance(entry, str):
        return entry, entry, {}, {}, entry
    dem_keys = campaign_keys("terrain")
    accepted = TERRAIN_KEYS | set(dem_keys)
    extra = sorted(set(entry) - accepted)
    if extra:
        raise UserError(f"{path}: unknown terrain key {extra[0]!r}; accepted: {', '.join(sorted(accepted))}")
    if "dem" in entry:
        return _dem_entry(entry, path, dem_keys)
    given = sorted(set(entry) & set(dem_keys))
    if given:
        raise UserError(f"{path}: terrain key {given[0]!r} belongs to a DEM's entry; give the entry a 'dem'")
    name = entry.get("name")
    if not isinstance(name, str):
        raise UserError(f"{path}: every terrain table needs a name (or a dem), got {entry!r}")
    options = entry.get("options", {})
    # A realisation of a generator's seed is labelled apart from the others by default.
    default = (
        f"{name}-terrain-seed{options['seed']}" if isinstance(options, dict) and "seed" in options else name
    )
    label, options, settings, group = _entry_common(entry, f"{path}: terrain {name!r}", default, {})
    return label, name, options, settings, group


def _entry_common(
    entry: dict[str, Any], where: str, default_label: str, settings: dict[str, Any]
) -> tuple[str, dict[str, Any], dict[str, Any], str]:
    """What every terrain table has, checked: (label, terrain options, run settings with
    ``noise_variance`` added where given, group). ``where`` starts each message."""
    options = entry.get("options", {})
    if not isinstance(options, dict):
        raise UserError(f"{where}: 'options' must be a table, got {options!r}")
    if "noise_variance" in entry:
        noise = campaign_keys("top")["noise_variance"]
        settings = {**settings, "noise_variance": campaign_value(noise, entry["noise_variance"], where)}
    label = entry.get("label", default_label)
    if not isinstance(label, str) or not label:
        raise UserError(f"{where}: label must be a non-empty string, got {label!r}")
    group = entry.get("group", label)
    if not isinstance(group, str) or not group:
        raise UserError(f"{where}: group must be a non-empty string, got {group!r}")
    return label, dict(options), settings, group


def _dem_entry(
    entry: dict[str, Any], path: Path, dem_keys: dict[str, Any]
) -> tuple[str, str, dict[str, Any], dict[str, Any], str]:
    """`_terrain_entry` for a DEM's entry: the reader's options become the trials' run
    settings, the files' paths are taken from the campaign file's folder, and a centre
    given as a pair is the text the command line takes ("LAT,LON", "X,Y")."""
    if "name" in entry:
        raise UserError(f"{path}: a terrain entry has a dem or a name, not both; got {entry!r}")
    where = f"{path}: terrain {entry['dem']!r}"
    settings: dict[str, Any] = {}
    for key in sorted(set(entry) & set(dem_keys)):
        value = entry[key]
        if key in ("dem_center_lat_lon", "dem_center_xy_m") and isinstance(value, list):
            if len(value) != 2 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
            ):
                raise UserError(f"{where}: {key!r} must be two numbers, got {value!r}")
            value = f"{value[0]!r},{value[1]!r}"
        value = campaign_value(dem_keys[key], value, where)
        if key in ("dem", "science"):
            if not value:
                raise UserError(f"{where}: {key!r} must name a file, got {value!r}")
            value = str((path.parent / value).resolve()) if not Path(value).is_absolute() else value
        settings[key] = value
    label, options, settings, group = _entry_common(entry, where, Path(settings["dem"]).stem, settings)
    return label, RunConfig.terrain, options, settings, group


def _primaries(
    document: dict[str, Any], path: Path, *, strategies: list[str], groups: list[str], models: list[str]
) -> tuple[PrimaryComparison, ...]:
    """The campaign's ``[[primary]]`` comparisons, each name checked against the campaign."""
    entries = document.get("primary", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise UserError(f"{path}: 'primary' must be a list of tables ([[primary]] entries), got {entries!r}")
    metrics = [metric.key for metric in PAIRED_METRICS]
    found = []
    for number, entry in enumerate(entries, 1):
        where = f"{path}: primary comparison {number}"
        extra = sorted(set(entry) - PRIMARY_KEYS)
        if extra:
            raise UserError(f"{where}: unknown key {extra[0]!r}; accepted: {', '.join(sorted(PRIMARY_KEYS))}")
        for key in ("a", "b", "metric"):
            if not isinstance(entry.get(key), str):
                raise UserError(f"{where}: {key!r} must be a string, got {entry.get(key)!r}")
        for key in ("a", "b"):
            if entry[key] not in strategies:
                raise UserError(
                    f"{where}: {key} = {entry[key]!r} is not a strategy label of this campaign; "
                    f"valid: {', '.join(strategies)}"
                )
        if entry["a"] == entry["b"]:
            raise UserError(f"{where}: compares {entry['a']!r} with itself")
        if entry["metric"] not in metrics:
            raise UserError(f"{where}: unknown metric {entry['metric']!r}; valid: {', '.join(metrics)}")
        direction = entry.get("direction")
        if direction not in (None, "less", "greater"):
            raise UserError(f'{where}: direction must be "less" or "greater", got {direction!r}')
        ratio = entry.get("target_ratio")
        if ratio is not None:
            if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not 0 < ratio < float("inf"):
                raise UserError(f"{where}: target_ratio must be a number > 0, got {ratio!r}")
            if direction is None:
                raise UserError(f'{where}: a target_ratio needs a direction ("less" or "greater")')
        scopes = {}
        for key, valid in (("terrains", groups), ("models", models)):
            chosen = entry.get(key, [])
            if not isinstance(chosen, list) or not all(isinstance(c, str) for c in chosen):
                raise UserError(f"{where}: {key!r} must be a list of strings, got {chosen!r}")
            for name in chosen:
                if name not in valid:
                    what = "terrain group" if key == "terrains" else "model"
                    raise UserError(
                        f"{where}: {name!r} is not a {what} of this campaign; valid: {', '.join(valid)}"
                    )
            scopes[key] = tuple(chosen)
        found.append(
            PrimaryComparison(
                a=entry["a"],
                b=entry["b"],
                metric=entry["metric"],
                direction=direction,
                target_ratio=None if ratio is None else float(ratio),
                **scopes,
            )  # fmt: skip
        )
    names = [c.name + str(c.terrains) + str(c.models) for c in found]
    if len(set(names)) != len(names):
        raise UserError(f"{path}: a primary comparison is named twice")
    return tuple(found)


def _under_conditions(
    terrains: list[tuple[str, str, dict[str, Any], dict[str, Any], str]],
    conditions: list[dict[str, Any]],
    path: Path,
) -> list[tuple[str, str, dict[str, Any], dict[str, Any], str]]:
    """Every terrain entry repeated under each condition: labelled ``LABEL@CONDITION`` and
    grouped ``GROUP@CONDITION``, with the condition's run options under the entry's own and
    its terrain options over the entry's."""
    shared_options = campaign_keys("top")
    expanded, seen = [], set()
    for condition in conditions:
        extra = sorted(set(condition) - CONDITION_KEYS)
        if extra:
            raise UserError(
                f"{path}: unknown condition key {extra[0]!r}; accepted: {', '.join(sorted(CONDITION_KEYS))}"
            )
        label = condition.get("label")
        if not isinstance(label, str) or not re.fullmatch(r"[A-Za-z0-9._-]+", label):
            raise UserError(
                f"{path}: every [[conditions]] entry needs a label of letters, digits, '.', '_' or '-', "
                f"got {label!r}"
            )
        if label in seen:
            raise UserError(f"{path}: two conditions are both labelled {label!r}")
        seen.add(label)
        where = f"{path}: condition {label!r}"
        options, terrain_options = condition.get("options", {}), condition.get("terrain_options", {})
        for key, value in (("options", options), ("terrain_options", terrain_options)):
            if not isinstance(value, dict):
                raise UserError(f"{where}: {key!r} must be a table, got {value!r}")
        unknown = sorted(set(options) - set(shared_options))
        if unknown:
            raise UserError(
                f"{where}: {unknown[0]!r} is not a run option a campaign sets; accepted: "
                f"{', '.join(sorted(shared_options))}"
            )
        settings = {key: campaign_value(shared_options[key], value, where) for key, value in options.items()}
        for entry_label, name, entry_options, entry_settings, group in terrains:
            expanded.append((f"{entry_label}@{label}", name, {**entry_options, **terrain_options},
                             {**settings, **entry_settings}, f"{group}@{label}"))  # fmt: skip
    return expanded


def load_campaign(path: str | Path) -> list[Trial]:
    """The trials a campaign file describes, in a fixed order.

    Raises:
        UserError: the file is missing, not TOML, or has unknown keys or bad values.
    """
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"campaign file {str(path)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as error:
        raise UserError(f"campaign file {str(path)!r} cannot be read: {error}") from None
    except tomllib.TOMLDecodeError as error:
        raise UserError(f"campaign file {str(path)!r} is not valid TOML: {error}") from None
    shared_options = campaign_keys("top")
    top_keys = STRUCTURE_KEYS | set(shared_options)
    unknown = sorted(set(document) - top_keys)
    if unknown:
        raise UserError(f"{path}: unknown key {unknown[0]!r}; accepted: {', '.join(sorted(top_keys))}")
    terrains = [_terrain_entry(entry, path) for entry in _list(document, "terrains", (str, dict), path)]
    if "conditions" in document:
        terrains = _under_conditions(terrains, _list(document, "conditions", dict, path), path)
    if len({label for label, *_ in terrains}) != len(terrains):
        raise UserError(f"{path}: two terrains share a label; give one a 'label'")
    terrain_groups = list(dict.fromkeys(group for *_, group in terrains))
    for label, *_, group in terrains:
        if label in terrain_groups and group != label:
            raise UserError(
                f"{path}: terrain {label!r} is in group {group!r}, but another entry's group is named "
                f"{label!r}; rename the group or the label"
            )
    models = _list(document, "models", str, path)
    seeds = _list(document, "seeds", int, path)
    if any(seed < 0 for seed in seeds):
        raise UserError(f"{path}: seeds must be >= 0, got {seeds}")
    strategies = _list(document, "strategies", dict, path)
    shared = {
        key: campaign_value(run_option, document[key], str(path))
        for key, run_option in shared_options.items()
        if key in document
    }
    for key in ("model_options", "terrain_options"):
        if key in document and not isinstance(document[key], dict):
            raise UserError(f"{path}: {key!r} must be a table, got {document[key]!r}")
    trials = []
    labels = set()
    entry_options = campaign_keys("strategy")
    entry_keys = STRATEGY_ENTRY_KEYS | set(entry_options)
    for entry in strategies:
        extra = sorted(set(entry) - entry_keys)
        if extra:
            raise UserError(
                f"{path}: unknown strategy key {extra[0]!r}; accepted: {', '.join(sorted(entry_keys))}"
            )
        if not isinstance(entry.get("name"), str):
            raise UserError(f"{path}: every [[strategies]] entry needs a name, got {entry!r}")
        settings_of_entry = {
            key: campaign_value(run_option, entry[key], f"{path}: strategy {entry['name']!r}")
            for key, run_option in entry_options.items()
            if key in entry
        }
        label = entry.get("label") or "-".join(
            str(part)
            for part in (entry["name"].rpartition(":")[2], entry.get("horizon"), entry.get("stride"))
            if part
        )
        if label in labels:
            raise UserError(f"{path}: two strategies are both labelled {label!r}; give one a 'label'")
        labels.add(label)
        for environment, terrain, terrain_options, settings, group in terrains:
            for model in models:
                for seed in seeds:
                    config = RunConfig(
                        terrain=terrain,
                        model=model,
                        strategy=entry["name"],
                        strategy_options=dict(entry.get("options", {})),
                        seed=seed,
                        model_options=dict(document.get("model_options", {}).get(model, {})),
                        terrain_options={
                            # a DEM's entry takes no [terrain_options.NAME] table: it has no name
                            **(
                                {}
                                if "dem" in settings
                                else document.get("terrain_options", {}).get(terrain, {})
                            ),
                            **terrain_options,
                        },
                        **{**shared, **settings_of_entry, **settings},
                    )
                    try:
                        config.validate()
                    except UserError as error:
                        raise UserError(f"{path}: {error}") from None
                    name = re.sub(r"[^A-Za-z0-9._-]+", "-", f"{environment}-{model}-{label}-seed{seed}")
                    trials.append(Trial(name, config, environment, label, group))
    primary = _primaries(document, path, strategies=sorted(labels), groups=terrain_groups, models=models)
    trials = [dataclasses.replace(trial, primary=primary) for trial in trials]
    preflight(trials, path)
    return trials


def terrain_key(config: RunConfig) -> str:
    """Trials with equal keys run on equal terrains (`rover_sim.runs.run.load_terrain`'s inputs)."""
    inputs = [config.terrain, config.dem, config.science, config.resolved_terrain_options, config.world_scale]
    return json.dumps(inputs, sort_keys=True, default=str)


def preflight(trials: list[Trial], path: Path | str) -> None:
    """Build every trial's terrain, strategy and model once, so that a bad name, option or
    sample count is an error now rather than a failed trial hours into the campaign."""
    from rover_sim.errors import USER_ERRORS
    from rover_sim.runs.run import build_parts, load_terrain

    terrains: dict[str, Any] = {}
    for trial in trials:
        config = trial.config
        key = terrain_key(config)
        try:
            if key not in terrains:
                terrains[key] = load_terrain(config)
            build_parts(config, terrains[key])
        except USER_ERRORS as error:
            raise UserError(f"{path}: trial {trial.id}: {error}") from None
