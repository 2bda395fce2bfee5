"""Plugins by name: one registry shape for terrains, models, strategies, rovers and soils.

Each kind has a `Registry` of names, each naming a ``"module:attribute"`` target that is
imported only when used, so listing names imports nothing heavy. Names come from three
places, in this order:

- the built-ins, declared once in each package (``terrains.BUILTINS``, ``models.BUILTINS``,
  ``strategies.BUILTINS``; ``rover_sim.sim.ROVERS`` and ``SOILS``, which the simulation
  layer adds when it is imported, as this bottom layer names nothing above it);
- installed packages, through Python entry points in the group ``rover_sim.terrains``,
  ``rover_sim.models``, ``rover_sim.strategies``, ``rover_sim.rovers`` or ``rover_sim.soils``, as pytest and
  Gymnasium find their plugins (the entry point's name is the plugin's name);
- `register` calls, from a user's own code.

Anywhere a name is taken, ``package.module:attribute`` and ``path/to/file.py:attribute``
also work, without registering. An unknown name is an error that lists the valid ones and,
for a near miss, the closest ("did you mean").
"""

from __future__ import annotations

import difflib
import hashlib
import importlib
import importlib.util
import inspect
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import models
import strategies
import terrains
from rover_sim.errors import USER_ERRORS, UserError

__all__ = [
    "KINDS",
    "Plugin",
    "Registry",
    "registry",
    "register",
    "resolve",
    "build",
    "did_you_mean",
    "make_terrain",
    "build_terrain",
    "make_model",
    "make_strategy",
    "accepted_options",
    "options_of",
    "plugin_label",
    "plugin_colour",
    "label_order",
    "plugin_order",
]


@dataclass(frozen=True)
class Plugin:
    """One registered name.

    Attributes:
        name: what users type (``--strategy NAME``).
        target: ``"module:attribute"``, or the object itself (a `register` call may pass one).
        description: one line for ``rover-sim list``.
        source: "built-in", "entry point (DISTRIBUTION)" or "registered".
        presentation: how tables and figures show it, all optional: ``label`` (a
            `str.format` template over the plugin's options, e.g. ``"AL-{horizon}"``),
            ``labels`` (the order its labels take in tables), ``colour`` (a matplotlib colour).
    """

    name: str
    target: str | Any
    description: str
    source: str
    presentation: Mapping[str, Any] = field(default_factory=dict)

    def load(self, kind: str) -> Any:
        """The object the target names (imported now)."""
        if not isinstance(self.target, str):
            return self.target
        module_name, _, attribute = self.target.partition(":")
        try:
            module = importlib.import_module(module_name)
        except Exception as error:  # noqa: BLE001 - a broken plugin is reported, not a crash
            raise UserError(
                f"{kind} {self.name!r} ({self.source}) cannot be imported from {module_name!r}: "
                f"{type(error).__name__}: {error}"
            ) from error
        return _attribute(module, attribute, f"{kind} {self.name!r} ({self.source}) module {module_name!r}")


#: What a plugin may say about how it is shown (`Plugin.presentation`).
PRESENTATION_KEYS = {"label", "labels", "colour"}


class Registry:
    """The names of one kind of plugin (see the module docstring)."""

    def __init__(self, kind: str, group: str, builtins: Mapping[str, tuple[Any, ...]]) -> None:
        """``builtins``: name -> (target, description[, presentation])."""
        self.kind = kind
        self.group = group
        self._builtins: dict[str, Plugin] = {}
        self.add_builtins(builtins)
        self._registered: dict[str, Plugin] = {}
        self._installed: dict[str, Plugin] | None = None

    def add_builtins(self, builtins: Mapping[str, tuple[Any, ...]]) -> None:
        """Add the built-ins a package above this layer declares (``rover_sim.sim`` its
        rovers and soils, when it is imported), so that this module names nothing above it.
        ``builtins``: name -> (target, description[, presentation])."""
        for name, entry in builtins.items():
            self._builtins[name] = Plugin(
                name, entry[0], entry[1], "built-in", dict(entry[2]) if len(entry) > 2 else {}
            )

    def _entry_points(self) -> dict[str, Plugin]:
        if self._installed is None:
            found = {}
            for point in metadata.entry_points(group=self.group):
                where = f"entry point of {point.dist.name}" if point.dist is not None else "entry point"
                found[point.name] = Plugin(point.name, point.value, f"{point.value} ({where})", where)
            self._installed = found
        return self._installed

    def plugins(self) -> dict[str, Plugin]:
        """Every name: built-ins, then installed entry points, then `register` calls."""
        found = dict(self._builtins)
        for name, plugin in {**self._entry_points(), **self._registered}.items():
            found.setdefault(name, plugin)  # a built-in name keeps its built-in meaning
        return found

    def names(self) -> list[str]:
        return list(self.plugins())

    def register(self, name: str, target: str | Any, description: str = "", **presentation: Any) -> None:
        """Add ``name`` for ``target`` (``"module:attribute"`` or the object itself);
        ``presentation``: ``label``, ``labels``, ``colour`` (see `Plugin`).

        Raises:
            UserError: the name is malformed or already taken.
        """
        if not isinstance(name, str) or not name or ":" in name or "/" in name or name != name.strip():
            raise UserError(f"{self.kind} name {name!r} must be a non-empty word without ':' or '/'")
        taken = self.plugins().get(name)
        if taken is not None:
            raise UserError(f"{self.kind} {name!r} is already registered ({taken.source})")
        if isinstance(target, str) and (":" not in target or not target.rpartition(":")[2].isidentifier()):
            raise UserError(f"{self.kind} {name!r}: target {target!r} is not of the form module:attribute")
        if not description:
            doc = "" if isinstance(target, str) else (inspect.getdoc(target) or "")
            description = doc.splitlines()[0] if doc else (target if isinstance(target, str) else name)
        unknown = sorted(set(presentation) - PRESENTATION_KEYS)
        if unknown:
            raise UserError(
                f"{self.kind} {name!r}: unknown presentation {unknown}; accepted: {sorted(PRESENTATION_KEYS)}"
            )
        self._registered[name] = Plugin(name, target, description, "registered", presentation)

    def unregister(self, name: str) -> None:
        """Remove a name added by `register` (tests, notebooks)."""
        self._registered.pop(name, None)

    def resolve(self, spec: str) -> Any:
        """The object ``spec`` names: a registered name, ``module:attr`` or ``file.py:attr``."""
        plugins = self.plugins()
        if spec in plugins:
            return plugins[spec].load(self.kind)
        return _resolve_path(spec, sorted(plugins), self.kind)


def _load_file(path_text: str, attribute: str, kind: str) -> Any:
    path = Path(path_text).expanduser()
    if not path.is_file():
        raise UserError(f"{kind} file {path_text!r} does not exist")
    digest = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
    module_name = f"_rover_sim_plugin_{path.stem}_{digest}"
    module = sys.modules.get(module_name)
    if module is None:
        spec = importlib.util.spec_from_file_location(module_name, path)
        if spec is None or spec.loader is None:
            raise UserError(f"{kind} file {path_text!r} cannot be loaded as Python")
        module = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(module)
        except Exception as error:  # noqa: BLE001 - any failure in user code is the user's to see
            raise UserError(
                f"{kind} file {path_text!r} raised {type(error).__name__} on import: {error}"
            ) from error
        sys.modules[module_name] = module
    return _attribute(module, attribute, f"{kind} file {path_text!r}")


def _attribute(module: Any, attribute: str, where: str) -> Any:
    try:
        return getattr(module, attribute)
    except AttributeError:
        public = sorted(n for n in vars(module) if not n.startswith("_") and inspect.isclass(vars(module)[n]))
        defined = sorted(n for n in vars(module) if not n.startswith("_"))
        raise UserError(
            f"{where} defines no {attribute!r}; classes it defines: {', '.join(public) or 'none'}"
            + did_you_mean(attribute, defined)
        ) from None


def _resolve_path(spec: str, known: list[str], kind: str) -> Any:
    """The object ``spec`` names as ``module:attr`` or ``file.py:attr``; else an unknown name."""
    names = ", ".join(known)
    if not isinstance(spec, str) or ":" not in spec:
        raise UserError(
            f"unknown {kind} {spec!r}; expected one of {names} or module:Class or path/to/file.py:Class"
            + did_you_mean(spec, known)
        )
    location, _, attribute = spec.rpartition(":")
    if not location or not attribute.isidentifier():
        raise UserError(f"{kind} {spec!r} is not of the form module:Class or path/to/file.py:Class")
    if location.endswith(".py") or "/" in location or "\\" in location:
        return _load_file(location, attribute, kind)
    try:
        module = importlib.import_module(location)
    except ModuleNotFoundError as error:
        raise UserError(f"{kind} module {location!r} cannot be imported: {error}") from error
    except Exception as error:  # noqa: BLE001
        raise UserError(
            f"{kind} module {location!r} raised {type(error).__name__} on import: {error}"
        ) from error
    return _attribute(module, attribute, f"{kind} module {location!r}")


def did_you_mean(given: object, known: Sequence[str]) -> str:
    """``"; did you mean 'X'?"`` for the known name closest to a mistyped one, else ``""``."""
    if not isinstance(given, str):
        return ""
    close = difflib.get_close_matches(given, list(known), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def accepted_options(factory: Callable[..., Any]) -> set[str] | None:
    """Keyword options ``factory`` takes, or None if it takes any (``**kwargs``)."""
    parameters = inspect.signature(factory).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return {
        p.name
        for p in parameters
        if p.kind in (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    }


def build(
    factory: Callable[..., Any],
    options: Mapping[str, Any],
    kind: str,
    spec: str,
    *,
    offered: Mapping[str, Any] | None = None,
    also_accepted: Sequence[str] = (),
) -> Any:
    """Call ``factory(**options)``; ``offered`` options are passed only where accepted.

    Unknown ``options`` are an error that lists the accepted ones, with ``also_accepted``
    (options the caller takes off before calling, such as a terrain's hazard options).
    """
    accepted = accepted_options(factory)
    unknown = sorted(set(options) - accepted) if accepted is not None else []
    if unknown:
        listed = sorted({*(accepted or ()), *also_accepted})
        raise UserError(
            f"{kind} {spec!r} has no option {', '.join(map(repr, unknown))}; "
            f"accepted: {', '.join(listed) or 'none'}"
            + "".join(did_you_mean(name, listed) for name in unknown)
        )
    arguments = {k: v for k, v in (offered or {}).items() if accepted is None or k in accepted}
    arguments.update(options)
    try:
        return factory(**arguments)
    except USER_ERRORS:
        raise
    except TypeError as error:
        raise UserError(f"{kind} {spec!r} rejected its options {dict(options)}: {error}") from error


#: Every kind of plugin, by the word users and errors use.
KINDS: dict[str, Registry] = {
    "terrain": Registry("terrain", "rover_sim.terrains", terrains.BUILTINS),
    "model": Registry("model", "rover_sim.models", models.BUILTINS),
    "strategy": Registry("strategy", "rover_sim.strategies", strategies.BUILTINS),
    # Their built-ins come from the simulation layer (`rover_sim.sim.ROVERS`, `SOILS`),
    # which adds them when it is imported: make_rover and make_soil live there.
    "rover": Registry("rover", "rover_sim.rovers", {}),
    "soil": Registry("soil", "rover_sim.soils", {}),
}


def registry(kind: str) -> Registry:
    """The `Registry` of ``kind`` (terrain, model, strategy, rover or soil)."""
    if kind not in KINDS:
        raise UserError(f"unknown plugin kind {kind!r}; expected one of {', '.join(KINDS)}")
    return KINDS[kind]


def register(kind: str, name: str, target: str | Any, description: str = "", **presentation: Any) -> None:
    """Make ``name`` usable wherever a ``kind`` is named (``--strategy NAME``, campaign files).

    ``target`` is ``"module:attribute"`` (imported when first used) or the object itself: a
    terrain function, a model or strategy class, a rover preset (`rover_sim.sim.rover.RoverSpec`).
    ``presentation`` says how tables and figures show it (``label``, ``labels``, ``colour``).
    """
    registry(kind).register(name, target, description, **presentation)


def plugin_label(kind: str, spec: str, options: Mapping[str, Any] | None = None) -> str:
    """How tables and figures name the ``kind`` plugin ``spec`` run with ``options``: its
    ``label`` template filled with the options (an option its ``label_values`` names reads as
    the word given for its value, else as nothing), else its name (a path spec: the part
    after ':')."""
    plugin = KINDS[kind].plugins().get(spec)
    template = None if plugin is None else plugin.presentation.get("label")
    if template:
        values = dict(options or {})
        # An option that reads as a word only at some values (cost_aware's risk_model off).
        for name, words in (plugin.presentation.get("label_values") or {}).items():
            values[name] = words.get(values.get(name), "")
        try:
            return str(template).format(**values)
        except (KeyError, IndexError, ValueError):
            pass  # an option the template names is missing: fall back to the name
    return spec.rpartition(":")[2]


def plugin_colour(kind: str, spec: str) -> str | None:
    """The colour a plugin asked figures to draw it in, or None."""
    plugin = KINDS[kind].plugins().get(spec)
    return None if plugin is None else plugin.presentation.get("colour")


def label_order(kind: str) -> list[str]:
    """Labels in the order the plugins list them (built-ins first): the order of table rows."""
    order: list[str] = []
    for plugin in KINDS[kind].plugins().values():
        labels = plugin.presentation.get("labels") or [plugin.presentation.get("label") or plugin.name]
        order.extend(str(label) for label in labels if label not in order)
    return order


def plugin_order(kind: str) -> list[str]:
    """Plugin names in registry order (built-ins first)."""
    return list(KINDS[kind].plugins())


def resolve(spec: str, kind: str) -> Any:
    """The object ``spec`` names among the ``kind`` plugins (see `Registry.resolve`)."""
    return registry(kind).resolve(spec)


def make_terrain(spec: str, **options: Any) -> terrains.Terrain:
    """A terrain by name or plugin spec, built with keyword options (`build_terrain`)."""
    return build_terrain(resolve(spec, "terrain"), options, "terrain", spec)


def build_terrain(
    factory: Callable[..., Any], options: Mapping[str, Any], kind: str, spec: str
) -> terrains.Terrain:
    """``factory(**options)`` as a terrain, with the hazard options every terrain takes
    (`terrains.hazards.HazardOptions`: rocks and small craters no orbital map shows)
    taken off first and applied to the result (`terrains.hazards.with_hazards`)."""
    from terrains.hazards import HAZARD_OPTION_NAMES, split_hazard_options, with_hazards

    own, hazards = split_hazard_options(options)
    terrain = build(factory, own, kind, spec, also_accepted=HAZARD_OPTION_NAMES)
    if not isinstance(terrain, terrains.Terrain):
        raise UserError(f"{kind} {spec!r} returned {type(terrain).__name__}, not a terrains.Terrain")
    return terrain if hazards is None else with_hazards(terrain, hazards)


def make_model(spec: str, *, seed: int, **options: Any) -> models.Model:
    """A model by name or plugin spec, seeded."""
    factory = resolve(spec, "model")
    model = build(factory, options, "model", spec, offered={"seed": seed})
    missing = [m for m in ("fit", "predict") if not callable(getattr(model, m, None))]
    if missing:
        raise UserError(f"model {spec!r} must define fit(X, y) and predict(X); it lacks {', '.join(missing)}")
    return model


def make_strategy(
    spec: str, *, offered: Mapping[str, Any] | None = None, **options: Any
) -> strategies.Strategy:
    """A strategy by name or plugin spec. ``offered`` options go only where accepted."""
    factory = resolve(spec, "strategy")
    strategy = build(factory, options, "strategy", spec, offered=offered)
    if not callable(getattr(strategy, "propose", None)) or not callable(getattr(strategy, "reset", None)):
        raise UserError(f"strategy {spec!r} must define reset(grid, start, rng) and propose(observation)")
    return strategy


def options_of(plugin: Any) -> dict[str, Any]:
    """A model's or strategy's ``options()`` for the run's records; {} where it has none.

    The contract asks only for ``fit``/``predict`` (models) and ``reset``/``propose``
    (strategies); ``options`` is optional.
    """
    method = getattr(plugin, "options", None)
    if not callable(method):
        return {}
    return dict(method())
