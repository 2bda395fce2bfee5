"""Campaigns: many trials from one TOML file, run in worker processes, resumable.

A campaign file names terrains × models × strategies × seeds and the run options they share::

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

Each trial runs in its own folder ``OUT/trials/<id>.partial`` and is renamed to
``OUT/trials/<id>`` only when it has finished, so a folder without the suffix is a finished
trial. Re-running the same command skips finished trials, throws away partial ones (a
trial killed mid-way) and runs them again. A trial that raises is recorded in
``OUT/trials/<id>.failed.json`` with its error, and the others go on.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import sys
import time
import tomllib
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from rover_sim.errors import UserError
from rover_sim.run import MODES, RunConfig

__all__ = ["Trial", "load_campaign", "run_campaign", "campaign_table"]

#: Keys of the campaign file and of each ``[[strategies]]`` entry.
TOP_KEYS = {
    "name", "terrains", "models", "seeds", "strategies", "mode", "samples", "noise_variance",
    "seed_samples", "render", "model_options", "terrain_options", "speed_limit_m_s", "world_scale",
}  # fmt: skip
STRATEGY_KEYS = {"name", "horizon", "stride", "options", "label"}


@dataclass(frozen=True)
class Trial:
    """One run of a campaign: an identifier and the run's configuration."""

    id: str
    config: RunConfig


def _list(document: dict[str, Any], key: str, kind: type, path: Path) -> list[Any]:
    value = document.get(key)
    if not isinstance(value, list) or not value:
        raise UserError(f"{path}: {key!r} must be a non-empty list, got {value!r}")
    for item in value:
        if not isinstance(item, kind) or isinstance(item, bool):
            raise UserError(f"{path}: every entry of {key!r} must be a {kind.__name__}, got {item!r}")
    return value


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
    unknown = sorted(set(document) - TOP_KEYS)
    if unknown:
        raise UserError(f"{path}: unknown key {unknown[0]!r}; accepted: {', '.join(sorted(TOP_KEYS))}")
    terrains = _list(document, "terrains", str, path)
    models = _list(document, "models", str, path)
    seeds = _list(document, "seeds", int, path)
    if any(seed < 0 for seed in seeds):
        raise UserError(f"{path}: seeds must be >= 0, got {seeds}")
    strategies = _list(document, "strategies", dict, path)
    mode = document.get("mode", "physics")
    if mode not in MODES:
        raise UserError(f"{path}: unknown mode {mode!r}; expected one of {', '.join(MODES)}")
    shared: dict[str, Any] = {"mode": mode}
    for key, kind in (("samples", int), ("noise_variance", (int, float)), ("seed_samples", int),
                      ("render", bool), ("speed_limit_m_s", (int, float)), ("world_scale", (int, float))):  # fmt: skip
        if key in document:
            value = document[key]
            if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
                raise UserError(f"{path}: {key!r} has the wrong type: {value!r}")
            shared[key] = value
    for key in ("model_options", "terrain_options"):
        if key in document and not isinstance(document[key], dict):
            raise UserError(f"{path}: {key!r} must be a table, got {document[key]!r}")
    trials = []
    labels = set()
    for entry in strategies:
        extra = sorted(set(entry) - STRATEGY_KEYS)
        if extra:
            raise UserError(
                f"{path}: unknown strategy key {extra[0]!r}; accepted: {', '.join(sorted(STRATEGY_KEYS))}"
            )
        if not isinstance(entry.get("name"), str):
            raise UserError(f"{path}: every [[strategies]] entry needs a name, got {entry!r}")
        label = entry.get("label") or "-".join(
            str(part)
            for part in (entry["name"].rpartition(":")[2], entry.get("horizon"), entry.get("stride"))
            if part
        )
        if label in labels:
            raise UserError(f"{path}: two strategies are both labelled {label!r}; give one a 'label'")
        labels.add(label)
        for terrain in terrains:
            for model in models:
                for seed in seeds:
                    config = RunConfig(
                        terrain=terrain,
                        model=model,
                        strategy=entry["name"],
                        horizon=entry.get("horizon"),
                        stride=entry.get("stride"),
                        strategy_options=dict(entry.get("options", {})),
                        seed=seed,
                        model_options=dict(document.get("model_options", {}).get(model, {})),
                        terrain_options=dict(document.get("terrain_options", {}).get(terrain, {})),
                        **shared,
                    )
                    try:
                        config.validate()
                    except UserError as error:
                        raise UserError(f"{path}: {error}") from None
                    name = re.sub(r"[^A-Za-z0-9._-]+", "-", f"{terrain}-{model}-{label}-seed{seed}")
                    trials.append(Trial(name, config))
    return trials


def _run_trial(trial: Trial, trials_dir: str, threads: int) -> tuple[str, str | None]:
    """Worker: run one trial into its partial folder, then rename it. Returns (id, error)."""
    import torch

    from rover_sim.run import execute

    torch.set_num_threads(threads)
    final = Path(trials_dir) / trial.id
    partial = final.with_name(final.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    try:
        execute(trial.config, partial, overwrite=True)
    except Exception as error:  # noqa: BLE001 - a failed trial is an outcome of the campaign
        record = {
            "id": trial.id,
            "config": dataclasses.asdict(trial.config),
            "error": f"{type(error).__name__}: {error}",
            "traceback": traceback.format_exc(),
        }
        failed = final.with_name(final.name + ".failed.json")
        failed.write_text(json.dumps(record, indent=1, default=str) + "\n")
        shutil.rmtree(partial, ignore_errors=True)
        return trial.id, record["error"]
    os.replace(partial, final)
    return trial.id, None


def run_campaign(
    trials: list[Trial],
    out: Path,
    *,
    workers: int | None = None,
    progress: bool = True,
    on_result: Callable[[str, str | None], None] | None = None,
) -> dict[str, list[str]]:
    """Run the trials not yet finished or failed; returns ids by outcome.

    Workers are separate processes (spawned, so no GL or torch state is inherited), one
    per core by default, each with one torch thread so that they do not oversubscribe.
    """
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise UserError(f"workers must be >= 1, got {workers}")
    trials_dir = out / "trials"
    trials_dir.mkdir(parents=True, exist_ok=True)
    outcome: dict[str, list[str]] = {"skipped": [], "finished": [], "failed": [], "earlier_failed": []}
    pending = []
    for trial in trials:
        if (trials_dir / trial.id / "metrics.json").exists():
            outcome["skipped"].append(trial.id)
        elif (trials_dir / f"{trial.id}.failed.json").exists():
            outcome["earlier_failed"].append(trial.id)
        else:
            pending.append(trial)
    threads = max(1, (os.cpu_count() or 1) // workers)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(pending), desc="campaign", unit="trial", file=sys.stderr, mininterval=1.0)
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(_run_trial, trial, str(trials_dir), threads) for trial in pending]
        for future in as_completed(futures):
            trial_id, error = future.result()
            outcome["failed" if error else "finished"].append(trial_id)
            if on_result is not None:
                on_result(trial_id, error)
            if bar is not None:
                bar.set_postfix_str(
                    f"done {len(outcome['finished'])}, failed {len(outcome['failed'])}, "
                    f"remaining {len(pending) - len(outcome['finished']) - len(outcome['failed'])}",
                    refresh=False,
                )
                bar.update(1)
    if bar is not None:
        bar.close()
    outcome["wall_seconds"] = [f"{time.perf_counter() - started:.1f}"]
    return outcome


def campaign_table(trials: list[Trial], out: Path) -> str:
    """The summary table over the finished trials, also written to ``OUT/campaign.md``."""
    from rover_sim.tables import markdown_table, summarise

    documents = []
    for trial in trials:
        path = out / "trials" / trial.id / "metrics.json"
        if path.exists():
            documents.append(json.loads(path.read_text()))
    if not documents:
        return "no finished trials"
    text = markdown_table(summarise(documents))
    (out / "campaign.md").write_text(text + "\n")
    return text
