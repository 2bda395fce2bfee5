"""Resolve terrain, model and strategy names to objects.

Each package keeps a registry of ``"module:attribute"`` strings, so listing names imports
nothing. Models and strategies may also be given as ``package.module:Class`` or as
``path/to/file.py:Class`` for a user plugin.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import models
import strategies
import terrains
from rover_sim.errors import USER_ERRORS, UserError

__all__ = [
    "resolve",
    "build",
    "make_terrain",
    "make_model",
    "make_strategy",
    "accepted_options",
]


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
        raise UserError(
            f"{where} defines no {attribute!r}; classes it defines: {', '.join(public) or 'none'}"
        ) from None


def resolve(spec: str, registry: Mapping[str, str], kind: str, *, plugins: bool = True) -> Any:
    """The object that ``spec`` names: a registry name, ``module:attr`` or ``file.py:attr``."""
    if spec in registry:
        module_name, attribute = registry[spec].split(":")
        return getattr(importlib.import_module(module_name), attribute)
    names = ", ".join(sorted(registry))
    if not plugins or ":" not in spec:
        extra = " or module:Class or path/to/file.py:Class" if plugins else ""
        raise UserError(f"unknown {kind} {spec!r}; expected one of {names}{extra}")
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
) -> Any:
    """Call ``factory(**options)``; ``offered`` options are passed only where accepted.

    Unknown ``options`` are an error that lists the accepted ones.
    """
    accepted = accepted_options(factory)
    unknown = sorted(set(options) - accepted) if accepted is not None else []
    if unknown:
        raise UserError(
            f"{kind} {spec!r} has no option {', '.join(map(repr, unknown))}; "
            f"accepted: {', '.join(sorted(accepted or ())) or 'none'}"
        )
    arguments = {k: v for k, v in (offered or {}).items() if accepted is None or k in accepted}
    arguments.update(options)
    try:
        return factory(**arguments)
    except USER_ERRORS:
        raise
    except TypeError as error:
        raise UserError(f"{kind} {spec!r} rejected its options {dict(options)}: {error}") from error


def make_terrain(name: str, **options: Any) -> terrains.Terrain:
    """A registered terrain, built with keyword options."""
    factory = resolve(name, terrains.REGISTRY, "terrain", plugins=False)
    return build(factory, options, "terrain", name)


def make_model(spec: str, *, seed: int, **options: Any) -> models.Model:
    """A model by registry name or plugin spec, seeded."""
    factory = resolve(spec, models.REGISTRY, "model")
    return build(factory, options, "model", spec, offered={"seed": seed})


def make_strategy(
    spec: str, *, offered: Mapping[str, Any] | None = None, **options: Any
) -> strategies.Strategy:
    """A strategy by registry name or plugin spec. ``offered`` options go only where accepted."""
    factory = resolve(spec, strategies.REGISTRY, "strategy")
    strategy = build(factory, options, "strategy", spec, offered=offered)
    if not callable(getattr(strategy, "propose", None)) or not callable(getattr(strategy, "reset", None)):
        raise UserError(f"strategy {spec!r} must define reset(grid, start, rng) and propose(observation)")
    return strategy
