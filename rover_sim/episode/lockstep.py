"""Lockstep: several episodes in one process, their model fits done together.

A campaign's BNN trials spend nearly all their time in training loops whose kernels are
too small to keep a core busy. `Lockstep` runs a group of such trials as threads, and
whenever every unfinished trial of the group is waiting for a fit, it does those fits in
one `Model.fit_together` call per batch key: one loop of batched products for all the
networks, instead of one loop each.

Only one trial runs at a time. A trial holds the group's turn while it runs, and gives
it up only while it waits for its fit, so the trials' own work (strategy, metrics, logs,
figures) never runs concurrently and needs no thread safety. The order in which trials
take their turns cannot change any result: each trial's randomness is its own, and a
model fitted together ends exactly as it would alone (`models.bnn` tests this).

Each trial's fit time is its share of the batched fit: the fit's wall time divided by
the number of models fitted in it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from models.base import Model

__all__ = ["Lockstep", "fits_together"]


def fits_together(model: Model | type) -> bool:
    """Whether a model (or model class) fits several models at once: its class overrides
    `Model.fit_together`."""
    kind = model if isinstance(model, type) else type(model)
    method = getattr(kind, "fit_together", None)
    return getattr(method, "__func__", None) not in (None, Model.fit_together.__func__)  # type: ignore[attr-defined]


@dataclass(eq=False)
class _Request:
    model: Model
    X: np.ndarray
    y: np.ndarray
    done: bool = False
    error: BaseException | None = None
    seconds: float = 0.0


class Lockstep:
    """Runs jobs (callables, one episode each) in threads, one at a time, and batches the
    fits they ask for through `fit`.

    ``on_fit(models, seconds)``, if given, hears about every batched fit (for progress and
    benchmarks).
    """

    def __init__(self, on_fit: Callable[[int, float], None] | None = None) -> None:
        self._turn = threading.Condition()
        self._waiting: list[_Request] = []
        self._running = 0
        self._on_fit = on_fit

    def run(self, jobs: Sequence[Callable[[], Any]]) -> list[Any]:
        """Run every job to its end; returns each job's result, or the exception it raised
        (an exception is an outcome here, so that one failed trial does not stop the others)."""
        results: list[Any] = [None] * len(jobs)

        def worker(index: int) -> None:
            with self._turn:
                try:
                    results[index] = jobs[index]()
                except BaseException as error:  # noqa: BLE001 - reported as the job's outcome
                    results[index] = error
                finally:
                    self._running -= 1
                    self._fit_if_all_wait()

        with self._turn:
            self._running = len(jobs)
        threads = [threading.Thread(target=worker, args=(i,), name=f"lockstep-{i}") for i in range(len(jobs))]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        return results

    def fit(self, model: Model, X: np.ndarray, y: np.ndarray) -> float:
        """Called from inside a job: fit ``model`` to (X, y) together with the other jobs'
        fits; returns this fit's share of the wall time in seconds. Raises what the model's
        own fit would raise."""
        request = _Request(model, X, y)
        with self._turn:
            self._waiting.append(request)
            self._fit_if_all_wait()
            while not request.done:
                self._turn.wait()
        if request.error is not None:
            raise request.error
        return request.seconds

    def _fit_if_all_wait(self) -> None:
        """With the turn held: once every running job waits, do all the waiting fits."""
        if not self._waiting or len(self._waiting) < self._running:
            return
        waiting, self._waiting = self._waiting, []
        batches: dict[Hashable, list[_Request]] = {}
        for number, request in enumerate(waiting):
            key = None
            if fits_together(request.model):
                try:
                    key = request.model.batch_key(request.X)
                    hash(key)
                except Exception:  # noqa: BLE001 - a model whose key fails fits alone
                    key = None
            # A key groups models of one class only; a fit without one goes alone.
            group = (type(request.model), key) if key is not None else number
            batches.setdefault(group, []).append(request)
        for batch in batches.values():
            started = time.perf_counter()
            try:
                errors = type(batch[0].model).fit_together(
                    [r.model for r in batch], [r.X for r in batch], [r.y for r in batch]
                )
            except Exception as error:  # noqa: BLE001 - every fit of the batch fails with it
                errors = [error] * len(batch)
            seconds = time.perf_counter() - started
            for request, error in zip(batch, errors, strict=True):
                request.error, request.seconds, request.done = error, seconds / len(batch), True
            if self._on_fit is not None:
                self._on_fit(len(batch), seconds)
        self._turn.notify_all()
