"""The inference worker: a bounded queue, cross-session batches, one inference thread.

Requests never touch the model. They hand a job to the queue; one drain task takes jobs off it
(up to ``batch_max_size`` at once, waiting at most ``batch_max_wait_ms`` to fill a batch) and
runs the batch on the single inference thread, so the event loop never runs the model.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import torch

from service.errors import NotReady, Overloaded
from service.inference.monitor import PredictionMonitor
from service.inference.runner import Job, JobResult
from service.records import History
from service.settings import Settings

log = logging.getLogger(__name__)

Compute = Callable[[Sequence[Job]], list[JobResult]]


def _safely(record: Callable[..., None], *args: object) -> None:
    """Run a monitoring call; its failure is logged and never stops the worker."""
    try:
        record(*args)
    except Exception:
        log.exception("monitoring failed in %s", getattr(record, "__name__", record))


@dataclass(frozen=True)
class WorkerLimits:
    """Queue, batching and deadline knobs (the ``CURVE_*`` settings of the same names)."""

    queue_max_size: int = 64
    batch_max_size: int = 8
    batch_max_wait_ms: float = 0.0
    retry_after_s: int = 1
    torch_threads: int = 1

    @classmethod
    def from_settings(cls, settings: Settings) -> WorkerLimits:
        """The queue, batch, retry and thread settings (``CURVE_QUEUE_MAX_SIZE`` ...)."""
        return cls(
            queue_max_size=settings.queue_max_size,
            batch_max_size=settings.batch_max_size,
            batch_max_wait_ms=settings.batch_max_wait_ms,
            retry_after_s=settings.retry_after_s,
            torch_threads=settings.torch_threads,
        )


@dataclass
class _Queued:
    job: Job
    future: asyncio.Future[JobResult]
    enqueued_at: float = field(default_factory=time.perf_counter)


class InferenceWorker:
    """Runs ``compute`` on batches of queued jobs, on one thread.

    Args:
        compute (Compute): the model's batched work (:meth:`ModelRunner.compute`).
        limits (WorkerLimits): queue size, batching, deadline, threads.
        monitor (PredictionMonitor): where queue/compute times and predictions are recorded.
        warmup (Job): a job run once at start, before the first request.
    """

    def __init__(
        self, compute: Compute, limits: WorkerLimits, monitor: PredictionMonitor, warmup: Job
    ) -> None:
        self.compute, self.limits, self.monitor, self.warmup = compute, limits, monitor, warmup
        self._queue: asyncio.Queue[_Queued] | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._drainer: asyncio.Task[None] | None = None

    @property
    def running(self) -> bool:
        return self._drainer is not None and not self._drainer.done()

    def queue_full(self) -> bool:
        return self._queue is not None and self._queue.full()

    async def start(self) -> None:
        """Configure torch, start the inference thread and the drain task, warm the model up."""
        torch.set_num_threads(self.limits.torch_threads)  # process-global: set once, here
        self._queue = asyncio.Queue(maxsize=self.limits.queue_max_size)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="curve-inference")
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(self._executor, self.compute, [self.warmup])
        self._drainer = asyncio.create_task(self._drain(), name="curve-inference-drain")

    async def stop(self) -> None:
        if self._drainer is not None:
            self._drainer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._drainer
        if self._queue is not None:
            while not self._queue.empty():
                queued = self._queue.get_nowait()
                if not queued.future.done():
                    queued.future.set_exception(NotReady("the service is shutting down"))
        if self._executor is not None:
            await asyncio.to_thread(self._executor.shutdown, wait=True)
        self._drainer = self._executor = None

    async def infer(self, features: Sequence[np.ndarray], history: History) -> JobResult:
        """Queue one job and wait for it (503 when the queue is full).

        The caller's deadline bounds the wait (``asyncio.timeout_at`` around the call); a job
        whose caller gave up is skipped when its batch forms.
        """
        if not self.running or self._queue is None:
            raise NotReady("the inference worker is not running")
        queued = _Queued((features, history), asyncio.get_running_loop().create_future())
        try:
            self._queue.put_nowait(queued)
        except asyncio.QueueFull:
            raise Overloaded(
                f"{self._queue.maxsize} inference jobs are waiting already",
                retry_after_s=self.limits.retry_after_s,
            ) from None
        try:
            return await queued.future
        finally:
            queued.future.cancel()  # no-op when answered; else the drain loop skips the job

    async def _next_batch(self) -> list[_Queued]:
        assert self._queue is not None
        batch = [await self._queue.get()]
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.limits.batch_max_wait_ms / 1000.0
        while len(batch) < self.limits.batch_max_size:
            remaining = deadline - loop.time()
            try:
                if remaining <= 0:
                    batch.append(self._queue.get_nowait())
                else:
                    batch.append(await asyncio.wait_for(self._queue.get(), remaining))
            except (asyncio.QueueEmpty, TimeoutError):
                break
        return batch

    async def _drain(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            # Jobs whose caller gave up (timeout, disconnect) have a cancelled future: skip them.
            batch = [q for q in await self._next_batch() if not q.future.done()]
            if not batch:
                continue
            started = time.perf_counter()
            _safely(self.monitor.batch_started, [started - q.enqueued_at for q in batch])
            _safely(self.monitor.queue_depth, self._queue.qsize() if self._queue else 0)
            try:
                results = await loop.run_in_executor(
                    self._executor, self.compute, [q.job for q in batch]
                )
            except Exception as exc:  # a model failure fails its batch, not the worker
                log.exception("inference failed for a batch of %d jobs", len(batch))
                for queued in batch:
                    if not queued.future.done():
                        queued.future.set_exception(exc)
                continue
            finally:
                _safely(self.monitor.batch_computed, time.perf_counter() - started)
            for queued, result in zip(batch, results, strict=True):
                if queued.future.done():  # its caller gave up meanwhile: nobody receives it
                    continue
                queued.future.set_result(result)
                _safely(self.monitor.predicted, result)
