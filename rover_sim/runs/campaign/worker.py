"""What a worker does with a group of trials: run each into its folder, in lockstep.

A trial runs in its own folder and is renamed into place only when it has finished; a
trial that raises leaves a ``<id>.failed.json`` record instead. Groups of more than one
trial run as threads of one `rover_sim.episode.lockstep.Lockstep`, which batches their
model fits; each trial's numbers are exactly those it gets alone.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rover_sim.files import write_text_atomic
from rover_sim.runs.campaign.spec import Trial, terrain_key
from rover_sim.runs.options import RunConfig

__all__ = ["run_group", "run_group_detached", "record_failure", "report_fits_to"]


def _execute_trial(
    trial: Trial, folder: Path, threads: int, lockstep: _Lockstep | None = None
) -> dict[str, Any] | None:
    """Run one trial into ``folder``; returns None, or the failure record if it raised."""
    import torch

    from rover_sim.runs.run import execute

    torch.set_num_threads(threads)
    shutil.rmtree(folder, ignore_errors=True)
    try:
        if lockstep is None:
            execute(trial.config, folder, overwrite=True)
        else:
            terrain = lockstep.terrain(trial.config)
            execute(trial.config, folder, overwrite=True, fitter=lockstep.fit, terrain=terrain)
    except Exception as error:  # noqa: BLE001 - a failed trial is an outcome of the campaign
        shutil.rmtree(folder, ignore_errors=True)
        return {
            "id": trial.id,
            "config": dataclasses.asdict(trial.config),
            "error": f"{type(error).__name__}: {error}",
            "traceback": traceback.format_exc(),
        }
    return None


def record_failure(trials_dir: Path, record: dict[str, Any]) -> None:
    write_text_atomic(
        trials_dir / f"{record['id']}.failed.json", json.dumps(record, indent=1, default=str) + "\n"
    )


def _run_trial(
    trial: Trial, trials_dir: str, threads: int, lockstep: _Lockstep | None = None
) -> tuple[str, str | None]:
    """Run one trial into its partial folder, then rename it. Returns (id, error)."""
    final = Path(trials_dir) / trial.id
    partial = final.with_name(final.name + ".partial")
    record = _execute_trial(trial, partial, threads, lockstep)
    if record is not None:
        record_failure(Path(trials_dir), record)
        return trial.id, record["error"]
    os.replace(partial, final)
    return trial.id, None


class _Lockstep:
    """A group's `rover_sim.episode.lockstep.Lockstep`, and the terrains its trials share (read
    only; one copy per group instead of one per trial)."""

    def __init__(self) -> None:
        from rover_sim.episode.lockstep import Lockstep

        self._lockstep = Lockstep(on_fit=_report_fit)
        self.fit = self._lockstep.fit
        self._terrains: dict[str, Any] = {}

    def terrain(self, config: RunConfig) -> Any:
        """The terrain of ``config``, loaded once per group; None if it cannot be loaded
        (the trial then loads it itself, and fails with the error)."""
        from rover_sim.runs.run import load_terrain

        key = terrain_key(config)
        if key not in self._terrains:
            try:
                self._terrains[key] = load_terrain(config)
            except Exception:  # noqa: BLE001 - reported by the trial's own run
                self._terrains[key] = None
        return self._terrains[key]

    def run(self, jobs: list[Callable[[], Any]]) -> list[Any]:
        outcomes = self._lockstep.run(jobs)
        for outcome in outcomes:
            if isinstance(outcome, BaseException):  # not a trial's failure (those are records)
                raise outcome
        return outcomes


def _in_lockstep(trials: list[Trial], run: Callable[[Trial, _Lockstep | None], Any]) -> list[Any]:
    """``run(trial, lockstep)`` for every trial: alone for one, else in one `_Lockstep`."""
    if len(trials) == 1:
        return [run(trials[0], None)]
    lockstep = _Lockstep()
    return lockstep.run([lambda trial=trial: run(trial, lockstep) for trial in trials])


def run_group(trials: list[Trial], trials_dir: str, threads: int) -> list[tuple[str, str | None]]:
    """Local worker: run a group of trials (see `_groups`); returns (id, error) for each."""
    return _in_lockstep(trials, lambda trial, lockstep: _run_trial(trial, trials_dir, threads, lockstep))


def _run_trial_detached(
    trial: Trial, threads: int, lockstep: _Lockstep | None = None
) -> tuple[str, dict[str, bytes] | None, dict[str, Any] | None]:
    """Run one trial in a scratch folder on whichever node runs it and return its files as
    bytes, so that a cluster needs no file system shared with the driver."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="rover-sim-trial-") as scratch:
        folder = Path(scratch) / trial.id
        record = _execute_trial(trial, folder, threads, lockstep)
        if record is not None:
            return trial.id, None, record
        files = {
            path.relative_to(folder).as_posix(): path.read_bytes()
            for path in folder.rglob("*")
            if path.is_file()
        }
        return trial.id, files, None


def run_group_detached(
    trials: list[Trial], threads: int
) -> list[tuple[str, dict[str, bytes] | None, dict[str, Any] | None]]:
    """Ray task: `_run_trial_detached` for a group of trials, in lockstep."""
    return _in_lockstep(trials, lambda trial, lockstep: _run_trial_detached(trial, threads, lockstep))


#: Where a local worker tells the campaign process of each batched fit (`report_fits_to`).
_fit_events: Any = None


def report_fits_to(events: Any) -> None:
    """Send this process's fit counts to ``events`` (a multiprocessing queue) from now on."""
    global _fit_events
    _fit_events = events


def _report_fit(models: int, seconds: float) -> None:
    if _fit_events is not None:
        with contextlib.suppress(Exception):  # progress only: never fail a trial over it
            _fit_events.put_nowait(models)
