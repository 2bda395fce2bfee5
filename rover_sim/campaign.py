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

A terrain entry can also be a table with its own label, noise and terrain options::

    terrains = ["parabola", { name = "parabola", label = "parabola-noisy", noise_variance = 0.02 }]

Each trial runs in its own folder ``OUT/trials/<id>.partial`` and is renamed to
``OUT/trials/<id>`` only when it has finished, so a folder without the suffix is a finished
trial. Re-running the same command skips finished trials, throws away partial ones (a
trial killed mid-way) and runs them again. A trial that raises is recorded in
``OUT/trials/<id>.failed.json`` with its error, and the others go on. ``OUT/campaign.json``
lists the trials with their environment and strategy labels, for `rover-sim report`.

Lockstep. Trials whose model can fit several networks at once (the BNN) run in groups of
up to ``lockstep`` trials per worker, as threads whose fits are batched together
(`rover_sim.lockstep`). Each trial's numbers are exactly those it gets alone, with one
torch thread per worker (the default); its ``fit_seconds`` are its share of each batched
fit. Trials that render in physics mode are not grouped (one GL context per process).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import shutil
import sys
import time
import tomllib
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from rover_sim.errors import UserError
from rover_sim.run import MODES, RunConfig, write_json_atomic
from terrains.atomic import atomic_path

__all__ = ["DEFAULT_LOCKSTEP", "Trial", "load_campaign", "select", "run_campaign", "campaign_table"]

#: Keys of the campaign file and of each ``[[strategies]]`` entry.
TOP_KEYS = {
    "name", "terrains", "models", "seeds", "strategies", "mode", "samples", "noise_variance",
    "seed_samples", "render", "model_options", "terrain_options", "speed_limit_m_s", "timestep_s", "world_scale",
}  # fmt: skip
STRATEGY_KEYS = {"name", "horizon", "stride", "options", "label"}
TERRAIN_KEYS = {"name", "label", "noise_variance", "options"}
#: What ``--only KEY=V1,V2`` can select on.
FILTER_KEYS = ("terrains", "models", "strategies", "seeds")
BACKENDS = ("local", "ray")
#: Trials per lockstep group by default (see the module docstring): past about 8 networks
#: the batched loop gains little more per network, and smaller groups balance the workers.
DEFAULT_LOCKSTEP = 8


@dataclass(frozen=True)
class Trial:
    """One run of a campaign: an identifier, the run's configuration, and the labels that
    name its place in the campaign (environment, model, strategy, seed)."""

    id: str
    config: RunConfig
    environment: str = ""
    strategy_label: str = ""

    def matches(self, selection: dict[str, set[str]]) -> bool:
        """Whether this trial is in ``selection`` (see `select`)."""
        values = {"terrains": self.environment, "models": self.config.model,
                  "strategies": self.strategy_label, "seeds": str(self.config.seed)}  # fmt: skip
        return all(values[key] in wanted for key, wanted in selection.items())


def select(trials: list[Trial], only: list[str]) -> list[Trial]:
    """The trials that ``--only KEY=V1,V2`` filters keep (all of them when ``only`` is empty).

    KEY is one of terrains (the entry's label), models, strategies (the entry's label) or
    seeds; several filters all apply.
    """
    selection: dict[str, set[str]] = {}
    for item in only:
        key, sep, values = item.partition("=")
        if not sep or key not in FILTER_KEYS or not values:
            raise UserError(f"--only takes KEY=V1,V2 with KEY one of {', '.join(FILTER_KEYS)}, got {item!r}")
        selection[key] = {v.strip() for v in values.split(",") if v.strip()}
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
            names = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
            raise UserError(f"{path}: every entry of {key!r} must be a {names}, got {item!r}")
    return value


def _terrain_entry(
    entry: str | dict[str, Any], path: Path
) -> tuple[str, str, dict[str, Any], dict[str, Any]]:
    """(label, terrain name, terrain options, run settings) for one entry of ``terrains``."""
    if isinstance(entry, str):
        return entry, entry, {}, {}
    extra = sorted(set(entry) - TERRAIN_KEYS)
    if extra:
        raise UserError(
            f"{path}: unknown terrain key {extra[0]!r}; accepted: {', '.join(sorted(TERRAIN_KEYS))}"
        )
    name = entry.get("name")
    if not isinstance(name, str):
        raise UserError(f"{path}: every terrain table needs a name, got {entry!r}")
    options = entry.get("options", {})
    if not isinstance(options, dict):
        raise UserError(f"{path}: terrain {name!r}: 'options' must be a table, got {options!r}")
    settings: dict[str, Any] = {}
    if "noise_variance" in entry:
        noise = entry["noise_variance"]
        if not isinstance(noise, (int, float)) or isinstance(noise, bool):
            raise UserError(f"{path}: terrain {name!r}: noise_variance must be a number, got {noise!r}")
        settings["noise_variance"] = noise
    label = entry.get("label", name)
    if not isinstance(label, str) or not label:
        raise UserError(f"{path}: terrain {name!r}: label must be a non-empty string, got {label!r}")
    return label, name, dict(options), settings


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
    terrains = [_terrain_entry(entry, path) for entry in _list(document, "terrains", (str, dict), path)]
    if len({label for label, *_ in terrains}) != len(terrains):
        raise UserError(f"{path}: two terrains share a label; give one a 'label'")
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
                      ("render", bool), ("speed_limit_m_s", (int, float)), ("timestep_s", (int, float)),
                      ("world_scale", (int, float))):  # fmt: skip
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
        for environment, terrain, terrain_options, settings in terrains:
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
                        terrain_options={
                            **document.get("terrain_options", {}).get(terrain, {}),
                            **terrain_options,
                        },
                        **{**shared, **settings},
                    )
                    try:
                        config.validate()
                    except UserError as error:
                        raise UserError(f"{path}: {error}") from None
                    name = re.sub(r"[^A-Za-z0-9._-]+", "-", f"{environment}-{model}-{label}-seed{seed}")
                    trials.append(Trial(name, config, environment, label))
    _preflight(trials, path)
    return trials


def _terrain_key(config: RunConfig) -> str:
    """Trials with equal keys run on equal terrains."""
    return json.dumps(
        [config.terrain, config.terrain_options, config.world_scale], sort_keys=True, default=str
    )


def _preflight(trials: list[Trial], path: Path) -> None:
    """Build every trial's terrain, strategy and model once, so that a bad name, option or
    sample count is an error now rather than a failed trial hours into the campaign."""
    from rover_sim.errors import USER_ERRORS
    from rover_sim.run import build_parts, load_terrain

    terrains: dict[str, Any] = {}
    for trial in trials:
        config = trial.config
        key = _terrain_key(config)
        try:
            if key not in terrains:
                terrains[key] = load_terrain(config)
            build_parts(config, terrains[key])
        except USER_ERRORS as error:
            raise UserError(f"{path}: trial {trial.id}: {error}") from None


def _execute_trial(
    trial: Trial, folder: Path, threads: int, lockstep: _Lockstep | None = None
) -> dict[str, Any] | None:
    """Run one trial into ``folder``; returns None, or the failure record if it raised."""
    import torch

    from rover_sim.run import execute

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


def _record_failure(trials_dir: Path, record: dict[str, Any]) -> None:
    with atomic_path(trials_dir / f"{record['id']}.failed.json") as tmp:
        tmp.write_text(json.dumps(record, indent=1, default=str) + "\n")


def _run_trial(
    trial: Trial, trials_dir: str, threads: int, lockstep: _Lockstep | None = None
) -> tuple[str, str | None]:
    """Run one trial into its partial folder, then rename it. Returns (id, error)."""
    final = Path(trials_dir) / trial.id
    partial = final.with_name(final.name + ".partial")
    record = _execute_trial(trial, partial, threads, lockstep)
    if record is not None:
        _record_failure(Path(trials_dir), record)
        return trial.id, record["error"]
    os.replace(partial, final)
    return trial.id, None


class _Lockstep:
    """A group's `rover_sim.lockstep.Lockstep`, and the terrains its trials share (read
    only; one copy per group instead of one per trial)."""

    def __init__(self) -> None:
        from rover_sim.lockstep import Lockstep

        self._lockstep = Lockstep(on_fit=_report_fit)
        self.fit = self._lockstep.fit
        self._terrains: dict[str, Any] = {}

    def terrain(self, config: RunConfig) -> Any:
        """The terrain of ``config``, loaded once per group; None if it cannot be loaded
        (the trial then loads it itself, and fails with the error)."""
        from rover_sim.run import load_terrain

        key = _terrain_key(config)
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


def _run_group(trials: list[Trial], trials_dir: str, threads: int) -> list[tuple[str, str | None]]:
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


def _run_group_detached(
    trials: list[Trial], threads: int
) -> list[tuple[str, dict[str, bytes] | None, dict[str, Any] | None]]:
    """Ray task: `_run_trial_detached` for a group of trials, in lockstep."""
    return _in_lockstep(trials, lambda trial, lockstep: _run_trial_detached(trial, threads, lockstep))


#: Where a local worker tells the campaign process of each batched fit (set by `_worker_init`).
_fit_events: Any = None


def _report_fit(models: int, seconds: float) -> None:
    if _fit_events is not None:
        with contextlib.suppress(Exception):  # progress only: never fail a trial over it
            _fit_events.put_nowait(models)


def _groups(trials: list[Trial], size: int) -> list[list[Trial]]:
    """The trials cut into lockstep groups of at most ``size``, in campaign order.

    Trials of one model, model options and environment (so one sample schedule) whose model
    fits several networks at once are split into as few groups as ``size`` allows, of
    nearly equal sizes; every other trial is a group of its own.
    """
    import models
    from rover_sim.lockstep import fits_together
    from rover_sim.registry import resolve

    families: dict[str, list[Trial]] = {}
    order: list[str] = []
    for number, trial in enumerate(trials):
        config = trial.config
        key = f"alone-{number}"
        if size > 1 and not (config.render and config.mode == "physics"):
            with contextlib.suppress(Exception):  # an unresolvable model runs alone and fails there
                if fits_together(resolve(config.model, models.REGISTRY, "model")):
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


def _land_files(trials_dir: Path, trial_id: str, files: dict[str, bytes]) -> None:
    """Write a trial's files into its partial folder, then rename it into place."""
    final = trials_dir / trial_id
    partial = final.with_name(final.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    for name, data in files.items():
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise RuntimeError(f"trial {trial_id} returned a file outside its folder: {name!r}")
        target = partial / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    os.replace(partial, final)


def _die_with_parent() -> None:
    """Worker initialiser: on Linux, the kernel kills this worker when the campaign process
    dies (even by SIGKILL), so no orphan goes on writing into the trials folder."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)


def _worker_init(events: Any) -> None:
    """Local worker initialiser: die with the campaign process, and report fits to it."""
    global _fit_events
    _die_with_parent()
    _fit_events = events


def _drain(events: Any) -> int:
    """How many networks the workers have reported fitted since the last call."""
    import queue

    count = 0
    with contextlib.suppress(queue.Empty, OSError, ValueError):
        while True:
            count += events.get_nowait()
    return count


def _local_results(
    groups: list[list[Trial]],
    trials_dir: Path,
    workers: int,
    threads: int,
    on_fits: Callable[[int], None] | None = None,
) -> Iterator[tuple[str, str | None]]:
    context = get_context("spawn")
    events = context.Queue()
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_worker_init, initargs=(events,)
    )
    try:
        running = {pool.submit(_run_group, group, str(trials_dir), threads) for group in groups}
        while running:
            done, running = wait(running, timeout=1.0, return_when=FIRST_COMPLETED)
            fitted = _drain(events)
            if fitted and on_fits is not None:
                on_fits(fitted)
            for future in done:
                yield from future.result()
    except BaseException:
        # Ctrl-C, SIGTERM or an error here: stop the workers now rather than wait for their
        # trials; their partial folders are redone by the next run.
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        events.close()
        events.cancel_join_thread()
    pool.shutdown(wait=True)


def _check_reachable(address: str) -> None:
    """Fail fast on a ``host:port`` nobody listens on (``ray.init`` would retry for minutes)."""
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return  # "auto", or a form Ray resolves itself
    try:
        socket.create_connection((host, int(port)), timeout=10).close()
    except OSError as error:
        raise UserError(
            f"cannot connect to a Ray cluster at {address!r} ({error.strerror or error}); start one with "
            "`ray start --head` and pass its address with --ray-address"
        ) from None


def _ray_results(
    groups: list[list[Trial]], trials_dir: Path, address: str | None
) -> Iterator[tuple[str, str | None]]:
    try:
        import ray
    except ImportError:
        raise UserError(
            "the ray backend needs Ray: pip install 'rover-sim[ray]' (or pip install ray)"
        ) from None
    address = address or os.environ.get("RAY_ADDRESS") or "auto"
    _check_reachable(address)
    try:
        ray.init(address=address, log_to_driver=False, logging_level="ERROR")
    except (ConnectionError, RuntimeError, ValueError) as error:
        raise UserError(
            f"cannot connect to a Ray cluster at {address!r} ({error}); start one with "
            "`ray start --head` and pass its address with --ray-address"
        ) from None
    try:
        task = ray.remote(num_cpus=1, max_retries=1)(_run_group_detached)
        group_of = {task.remote(group, 1): group for group in groups}
        waiting = list(group_of)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            try:
                results = ray.get(done[0])
            except ray.exceptions.RayError as error:  # its worker or node died, retry included
                lost = f"the Ray task was lost: {type(error).__name__}: {error}".splitlines()[0]
                results = [
                    (
                        trial.id,
                        None,
                        {
                            "id": trial.id,
                            "config": dataclasses.asdict(trial.config),
                            "error": lost,
                            "traceback": str(error),
                        },
                    )  # fmt: skip
                    for trial in group_of[done[0]]
                ]
            for trial_id, files, record in results:
                if record is not None:
                    _record_failure(trials_dir, record)
                    yield trial_id, record["error"]
                else:
                    _land_files(trials_dir, trial_id, files or {})
                    yield trial_id, None
    finally:
        ray.shutdown()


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
    groups = _groups(pending, lockstep)
    if not pending:
        results: Iterator[tuple[str, str | None]] = iter(())
    elif backend == "ray":
        results = _ray_results(groups, trials_dir, ray_address)
    else:
        threads = max(1, (os.cpu_count() or 1) // workers)
        results = _local_results(groups, trials_dir, workers, threads, on_fits)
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
    for trial in trials:
        entries[trial.id] = {"id": trial.id, "environment": trial.environment, "model": trial.config.model,
                             "strategy": trial.strategy_label, "seed": trial.config.seed}  # fmt: skip
    write_json_atomic(path, {"trials": list(entries.values())})


def campaign_table(trials: list[Trial], out: Path) -> str:
    """The summary table over the finished trials, also written to ``OUT/campaign.md``."""
    from rover_sim.tables import markdown_table, summarise

    documents, environments = [], {}
    for trial in trials:
        path = out / "trials" / trial.id / "metrics.json"
        if path.exists():
            document = json.loads(path.read_text())
            documents.append(document)
            environments[id(document)] = trial.environment
    if not documents:
        return "no finished trials"
    text = markdown_table(summarise(documents, environment=lambda d: environments[id(d)]))
    (out / "campaign.md").write_text(text + "\n")
    return text
