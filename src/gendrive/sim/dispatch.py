"""Running many independent tasks: in-process, on a local process pool, or on a Ray cluster (optional extra).

A dispatcher maps a picklable function over picklable items and yields (index, result) as results arrive. On Ray, a
task whose worker process or node dies is run again (Ray's task retries, `max_retries`); one still lost after them
is handed to the caller's `on_lost`, so that every item comes out exactly once, as a result or as a reported loss.
"""

from __future__ import annotations

import multiprocessing
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

#: what becomes of a lost task: on_lost(item, reason) is yielded as its result
OnLost = Callable[[Any, str], Any]


class TaskLostError(RuntimeError):
    """A task's worker died more often than the dispatcher retries, and the caller gave no `on_lost`."""


class Dispatcher(ABC):
    @abstractmethod
    def map_unordered(
        self, fn: Callable[[Any], Any], items: Iterable[Any], on_lost: OnLost | None = None
    ) -> Iterator[tuple[int, Any]]:
        """Yield (index of the item, fn(item)) in completion order, once per item. `items` is consumed lazily.

        An exception raised by `fn` propagates. A task lost with its worker (Ray, after its retries) yields
        (index, on_lost(item, reason)), or raises `TaskLostError` without `on_lost`; on a local pool a dead worker
        breaks the pool (`concurrent.futures.process.BrokenProcessPool`)."""


class InProcess(Dispatcher):
    """Runs tasks one after the other in this process."""

    def map_unordered(self, fn, items, on_lost=None):
        for i, item in enumerate(items):
            yield i, fn(item)


class ProcessPool(Dispatcher):
    """A local pool of `workers` processes; at most 2 x workers tasks are in flight, so a large dataset is not read
    into memory at once.

    Workers are forked where the platform allows it (as torch's DataLoader does), so they start at once with the
    parent's imports and compiled kernels; spawning re-imports everything in each worker (seconds). The parent must
    not have initialised CUDA: `evaluate` only checks the planner's name and builds planners in the workers.
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def map_unordered(self, fn, items, on_lost=None):
        # one BLAS thread per worker: the workers already use every core, and threaded BLAS on small matrices
        # under contention is many times slower
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        with ProcessPoolExecutor(max_workers=self.workers, mp_context=context) as pool:
            pending: dict = {}
            source = enumerate(items)
            exhausted = False
            while pending or not exhausted:
                while not exhausted and len(pending) < 2 * self.workers:
                    try:
                        i, item = next(source)
                    except StopIteration:
                        exhausted = True
                        break
                    pending[pool.submit(fn, item)] = i
                if not pending:
                    break
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield pending.pop(future), future.result()


class RayCluster(Dispatcher):
    """Tasks as Ray remote functions on the cluster at `address` (`pip install gendrive[ray]`).

    A task whose worker dies (killed, out of memory, its node lost) is run again up to `max_retries` times (Ray's
    own retries: exceptions raised by the function are not retried); at most `max_in_flight` tasks are submitted
    at once.
    """

    def __init__(self, address: str, max_in_flight: int = 256, max_retries: int = 3) -> None:
        self.address = address
        self.max_in_flight = max_in_flight
        self.max_retries = max_retries

    @staticmethod
    def _ray():
        try:
            import ray
        except ImportError as exc:
            raise RuntimeError("--ray needs the optional dependency: pip install 'gendrive[ray]'") from exc
        return ray

    def map_unordered(self, fn, items, on_lost=None):
        ray = self._ray()
        if not ray.is_initialized():
            ray.init(address=self.address)
        remote = ray.remote(max_retries=self.max_retries)(fn)
        pending: dict = {}
        source = enumerate(items)
        exhausted = False
        while pending or not exhausted:
            while not exhausted and len(pending) < self.max_in_flight:
                try:
                    i, item = next(source)
                except StopIteration:
                    exhausted = True
                    break
                pending[remote.remote(item)] = (i, item)
            if not pending:
                break
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i, item = pending.pop(ref)
                yield i, self._result(ray, ref, item, on_lost)

    def _result(self, ray, ref, item, on_lost: OnLost | None) -> Any:
        """`ray.get(ref)`; a task lost with its worker or node (not an exception of the function) goes to
        `on_lost`."""
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError:
            raise  # the function's own exception (also an instance of its type)
        except ray.exceptions.RayError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            reason = f"lost with its Ray worker after {self.max_retries} retries: {type(exc).__name__}: {first}"
            if on_lost is None:
                raise TaskLostError(reason) from exc
            return on_lost(item, reason)


def make_dispatcher(workers: int = 1, ray_address: str | None = None) -> Dispatcher:
    """Ray when an address is given, else a process pool for workers > 1, else in-process."""
    if ray_address:
        return RayCluster(ray_address)
    return ProcessPool(workers) if workers > 1 else InProcess()
