"""Where a campaign's groups run: local worker processes, or tasks on a Ray cluster.

Both yield ``(trial id, error or None)`` as groups finish; the files of a Ray trial come
back as bytes and are landed here, so a re-run resumes the same way whichever ran before.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from rover_sim.errors import UserError
from rover_sim.runs.campaign.spec import Trial
from rover_sim.runs.campaign.worker import record_failure, report_fits_to, run_group, run_group_detached

__all__ = ["BACKENDS", "local_results", "ray_results"]

BACKENDS = ("local", "ray")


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
    _die_with_parent()
    report_fits_to(events)


def _drain(events: Any) -> int:
    """How many networks the workers have reported fitted since the last call."""
    import queue

    count = 0
    with contextlib.suppress(queue.Empty, OSError, ValueError):
        while True:
            count += events.get_nowait()
    return count


def local_results(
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
        running = {pool.submit(run_group, group, str(trials_dir), threads) for group in groups}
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


def ray_results(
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
        task = ray.remote(num_cpus=1, max_retries=1)(run_group_detached)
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
                    record_failure(trials_dir, record)
                    yield trial_id, record["error"]
                else:
                    _land_files(trials_dir, trial_id, files or {})
                    yield trial_id, None
    finally:
        ray.shutdown()
