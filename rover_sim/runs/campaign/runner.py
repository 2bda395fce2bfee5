"""Run a campaign's trials (read by `rover_sim.runs.campaign.spec`), resumably.

Each trial runs in its own folder ``OUT/trials/<id>.partial`` and is renamed to
``OUT/trials/<id>`` only when it has finished, so a folder without the suffix is a finished
trial. Re-running the same command skips finished trials, throws away partial ones (a
trial killed mid-way) and runs them again. A trial that raises is recorded in
``OUT/trials/<id>.failed.json`` with its error, and the others go on. ``OUT/campaign.json``
lists the trials with their environment (terrain realisation), terrain group and strategy
labels, and the campaign's primary comparisons, for `rover-sim report`.

Lockstep. Trials whose model can fit several networks at once (the BNN) run in groups of
up to ``lockstep`` trials per worker, as threads whose fits are batched together
(`rover_sim.episode.lockstep`). Each trial's numbers are exactly those it gets alone, with one
torch thread per worker (the default); its ``fit_seconds`` are its share of each batched
fit. Trials that render in physics mode are not grouped (one GL context per process).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from rover_sim.errors import UserError
from rover_sim.files import write_json_atomic, write_text_atomic
from rover_sim.runs.campaign.backends import BACKENDS, local_results, ray_results
from rover_sim.runs.campaign.spec import Trial

__all__ = ["DEFAULT_LOCKSTEP", "run_campaign", "campaign_table", "lockstep_groups"]

#: Trials per lockstep group by default (see the module docstring): past about 8 networks
#: the batched loop gains little more per network, and smaller groups balance the workers.
DEFAULT_LOCKSTEP = 8


def lockstep_groups(trials: list[Trial], size: int) -> list[list[Trial]]:
    """The trials cut into lockstep groups of at most ``size``, in campaign order.

    Trials of one model, model options and environment (so one sample schedule) whose model
    fits several networks at once are split into as few groups as ``size`` allows, of
    nearly equal sizes; every other trial is a group of its own.
    """
    from rover_sim.episode.lockstep import fits_together
    from rover_sim.registry import resolve

    families: dict[str, list[Trial]] = {}
    order: list[str] = []
    for number, trial in enumerate(trials):
        config = trial.config
        key = f"alone-{number}"
        if size > 1 and not (config.render and config.mode == "physics"):
            with contextlib.suppress(Exception):  # an unresolvable model runs alone and fails there
                if fits_together(resolve(config.model, "model")):
                    key = json.dumps(
                        [config.model, config.model_options, trial.environment], sort_keys=True, default=str
                    )
        if key not in families:
            families[key] = []
            order.append(key)
        families[key].append(trial)
    groups = []
    for key in order:
        family = families[key]
        count = -(-len(family) // size)  # as few groups as the size allows
        bounds = [len(family) * i // count for i in range(count + 1)]
        groups.extend(family[start:end] for start, end in zip(bounds[:-1], bounds[1:], strict=True))
    return groups


def run_campaign(
    trials: list[Trial],
    out: Path,
    *,
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    on_result: Callable[[str, str | None], None] | None = None,
    lockstep: int = DEFAULT_LOCKSTEP,
) -> dict[str, list[str]]:
    """Run the trials not yet finished or failed; returns ids by outcome.

    ``backend="local"``: worker processes (spawned, so no GL or torch state is inherited),
    one per core by default, each with its share of the cores as torch threads so that they
    do not oversubscribe. ``backend="ray"``: one Ray task per trial on the cluster at
    ``ray_address`` (default ``$RAY_ADDRESS`` or the local head), one core and one torch
    thread each; the files come back to this process, which lands them as the local backend
    does, so a re-run resumes the same way whichever backend ran before. Either way, trials
    that can run in lockstep do so in groups of up to ``lockstep`` (1: every trial alone;
    see the module docstring), one group per worker or task.
    """
    if backend not in BACKENDS:
        raise UserError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise UserError(f"workers must be >= 1, got {workers}")
    if isinstance(lockstep, bool) or not isinstance(lockstep, int) or lockstep < 1:
        raise UserError(
            f"lockstep must be an integer >= 1 (trials per group; 1 runs each alone), got {lockstep!r}"
        )
    trials_dir = out / "trials"
    trials_dir.mkdir(parents=True, exist_ok=True)
    write_manifest(trials, out)
    outcome: dict[str, list[str]] = {"skipped": [], "finished": [], "failed": [], "earlier_failed": []}
    pending = []
    for trial in trials:
        if (trials_dir / trial.id / "metrics.json").exists():
            outcome["skipped"].append(trial.id)
        elif (trials_dir / f"{trial.id}.failed.json").exists():
            outcome["earlier_failed"].append(trial.id)
        else:
            pending.append(trial)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(pending), desc="campaign", unit="trial", file=sys.stderr, mininterval=1.0)
    fitted = 0

    def on_fits(count: int) -> None:
        nonlocal fitted
        fitted += count
        if bar is not None:
            bar.set_postfix_str(_progress_text(outcome, len(pending), fitted), refresh=True)

    started = time.perf_counter()
    groups = lockstep_groups(pending, lockstep)
    if not pending:
        results: Iterator[tuple[str, str | None]] = iter(())
    elif backend == "ray":
        results = ray_results(groups, trials_dir, ray_address)
    else:
        threads = max(1, (os.cpu_count() or 1) // workers)
        results = local_results(groups, trials_dir, workers, threads, on_fits)
    try:
        for trial_id, error in results:
            outcome["failed" if error else "finished"].append(trial_id)
            if on_result is not None:
                on_result(trial_id, error)
            if bar is not None:
                bar.set_postfix_str(_progress_text(outcome, len(pending), fitted), refresh=False)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    outcome["wall_seconds"] = [f"{time.perf_counter() - started:.1f}"]
    return outcome


def _progress_text(outcome: dict[str, list[str]], pending: int, fitted: int) -> str:
    done, failed = len(outcome["finished"]), len(outcome["failed"])
    text = f"done {done}, failed {failed}, remaining {pending - done - failed}"
    return text + (f", model fits {fitted}" if fitted else "")


def write_manifest(trials: list[Trial], out: Path) -> None:
    """Add ``trials`` to ``OUT/campaign.json`` (kept from earlier runs into the same folder)."""
    path = out / "campaign.json"
    entries: dict[str, dict[str, Any]] = {}
    if path.exists():
        try:
            entries = {e["id"]: e for e in json.loads(path.read_text())["trials"]}
        except (ValueError, KeyError, TypeError):
            entries = {}  # unreadable: rebuilt from this campaign's trials
    earlier_primary: list[Any] = []
    if path.exists():
        with contextlib.suppress(ValueError, KeyError, TypeError, AttributeError, OSError):
            earlier_primary = list(json.loads(path.read_text()).get("primary", []))
    for trial in trials:
        entries[trial.id] = {"id": trial.id, "environment": trial.environment,
                             "group": trial.group or trial.environment, "model": trial.config.model,
                             "strategy": trial.strategy_label, "seed": trial.config.seed}  # fmt: skip
    # The campaign's primary comparisons (every trial of a campaign carries them all); a run
    # of trials that carry none (a comparison) keeps those an earlier campaign run wrote.
    primary = list(dict.fromkeys(c for trial in trials for c in trial.primary))
    document: dict[str, Any] = {"trials": list(entries.values())}
    kept = [c.as_dict() for c in primary] or earlier_primary
    if kept:
        document["primary"] = kept
    write_json_atomic(path, document)


def campaign_table(trials: list[Trial], out: Path) -> str:
    """The summary table over the finished trials, also written to ``OUT/campaign.md``."""
    from rover_sim.records.tables import markdown_table, summarise

    documents, environments = [], {}
    for trial in trials:
        path = out / "trials" / trial.id / "metrics.json"
        if path.exists():
            document = json.loads(path.read_text())
            documents.append(document)
            environments[id(document)] = trial.environment
    if not documents:
        return "no finished trials"
    from rover_sim.registry import label_order

    rows = summarise(documents, environment=lambda d: environments[id(d)], order=label_order("strategy"))
    text = markdown_table(rows)
    write_text_atomic(out / "campaign.md", text + "\n")
    return text
