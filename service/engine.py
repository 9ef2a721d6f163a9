"""The inference engine: checkpoint -> features -> encode/temporal on one worker thread.

Requests never touch the model. They hand a :class:`Job` -- the new frames' features and the
cached embeddings of the frames before them -- to a bounded queue; one drain task takes jobs
off it (up to ``CURVE_BATCH_MAX_SIZE`` at once, waiting at most ``CURVE_BATCH_MAX_WAIT_MS`` to
fill a batch) and runs :meth:`Engine.compute` on the single inference thread. ``compute``
already takes a list of jobs and encodes all their frames in one padded ``encode_frames`` call
and their windows in one ``temporal`` call, so cross-session batching is a settings change.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from curve_core.batching import pad_features
from curve_core.checkpoint import Checkpoint, load_checkpoint
from curve_core.features import Detection, FeatureError, Frame, frame_features
from service.drift import DriftMonitor
from service.errors import InferenceTimeout, InvalidInput, NotReady, Overloaded
from service.metrics import ServiceMetrics
from service.settings import Settings
from service.store.base import EdgeRecord, NodeRecord

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreparedFrame:
    """A validated frame: its model features ``float32 (N, 15)`` and graph nodes, anchors first."""

    frame_index: int
    timestamp: float | None
    width: int
    height: int
    features: np.ndarray
    nodes: tuple[NodeRecord, ...]


@dataclass(frozen=True)
class JobResult:
    """What one job gets back: per new frame its embedding ``float32 (D,)`` and kept edges."""

    embeddings: np.ndarray  # (F, D)
    edges: tuple[tuple[EdgeRecord, ...], ...]  # F tuples
    probability: float
    uncertainty: float


@dataclass
class Job:
    """New frames' features, the cached embeddings before them ``(H, D)``, and the answer."""

    features: list[np.ndarray]
    history: np.ndarray
    future: asyncio.Future[JobResult]
    enqueued_at: float = field(default_factory=time.perf_counter)


class Engine:
    """A loaded checkpoint and the worker that runs it.

    Args:
        checkpoint (Checkpoint): loaded and verified by :func:`load_checkpoint`.
        settings (Settings): limits, queue, batching and drift knobs.
        metrics (ServiceMetrics): inference, batch, frame, edge and prediction metrics.
    """

    def __init__(self, checkpoint: Checkpoint, settings: Settings, metrics: ServiceMetrics) -> None:
        self.checkpoint, self.settings, self.metrics = checkpoint, settings, metrics
        self.model = checkpoint.model.eval()
        self.config = checkpoint.config
        self.reference: dict[str, Any] | None = checkpoint.meta.get("reference")
        threshold = (self.reference or {}).get("uncertainty_threshold")
        self.uncertainty_threshold = math.inf if threshold is None else float(threshold)
        self.drift = DriftMonitor(
            (self.reference or {}).get("uncertainty"),
            metrics,
            window=settings.drift_window,
            min_samples=settings.drift_min_samples,
            psi_threshold=settings.drift_psi_threshold,
            ks_threshold=settings.drift_ks_threshold,
        )
        self._queue: asyncio.Queue[Job] | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._drainer: asyncio.Task[None] | None = None
        metrics.model_info.info(
            {
                "name": self.name,
                "version": self.version,
                "sha256": self.sha256,
                "window": str(self.window),
                "graph_builder": self.config.graph_builder,
            }
        )

    @classmethod
    def load(cls, settings: Settings, metrics: ServiceMetrics) -> Engine:
        """Load and verify ``settings.checkpoint`` (raises ``CheckpointError``)."""
        checkpoint = load_checkpoint(settings.checkpoint)
        log.info(
            "loaded checkpoint %s %s (sha256 %s) from %s",
            checkpoint.name,
            checkpoint.version,
            checkpoint.sha256[:12],
            checkpoint.json_path,
        )
        return cls(checkpoint, settings, metrics)

    # ------------------------------------------------------------------ identity
    @property
    def name(self) -> str:
        return self.checkpoint.name

    @property
    def version(self) -> str:
        return self.checkpoint.version

    @property
    def sha256(self) -> str:
        return self.checkpoint.sha256

    @property
    def window(self) -> int:
        """T: frames per rolling window."""
        return self.config.window

    @property
    def running(self) -> bool:
        return self._drainer is not None and not self._drainer.done()

    def is_uncertain(self, uncertainty: float) -> bool:
        return uncertainty > self.uncertainty_threshold

    # ------------------------------------------------------------------ input
    def prepare(self, frame: Frame) -> PreparedFrame:
        """Check a frame against the limits, clip its boxes into the image, compute features.

        Raises:
            InvalidInput: too many detections, or a box outside the image by more than
                ``CURVE_BBOX_TOLERANCE`` of its size.
        """
        limit = self.settings.max_detections
        if len(frame.detections) > limit:
            raise InvalidInput(
                f"frame {frame.frame_index} has {len(frame.detections)} detections; "
                f"at most {limit} are accepted"
            )
        w, h, tol = frame.width, frame.height, self.settings.bbox_tolerance
        clipped = []
        for k, det in enumerate(frame.detections):
            x_l, y_t, x_r, y_b = det.bbox
            if x_l < -tol * w or y_t < -tol * h or x_r > (1 + tol) * w or y_b > (1 + tol) * h:
                raise InvalidInput(
                    f"detections[{k}].bbox {list(det.bbox)} lies outside the {w}x{h} image "
                    f"by more than {tol:.0%} of its size"
                )
            box = (
                min(max(x_l, 0.0), w),
                min(max(y_t, 0.0), h),
                min(max(x_r, 0.0), w),
                min(max(y_b, 0.0), h),
            )
            clipped.append(Detection(det.category, box, det.track_id, det.score))
        try:
            features = frame_features(
                Frame(w, h, clipped, frame.frame_index, frame.timestamp), self.config.anchors
            )
        except FeatureError as exc:
            raise InvalidInput(str(exc)) from exc
        if len(features) == 0:
            raise InvalidInput("a frame needs at least one object (the checkpoint has no anchors)")
        nodes = tuple(
            NodeRecord(
                a.category,
                (a.box[0] * w, a.box[1] * h, a.box[2] * w, a.box[3] * h),
                True,
                None,
                a.name,
            )
            for a in self.config.anchors
        ) + tuple(NodeRecord(d.category, d.bbox, False, d.track_id, None) for d in clipped)
        return PreparedFrame(frame.frame_index, frame.timestamp, w, h, features, nodes)

    # ------------------------------------------------------------------ model work
    @torch.inference_mode()
    def compute(self, jobs: Sequence[tuple[Sequence[np.ndarray], np.ndarray]]) -> list[JobResult]:
        """Run a batch: encode every job's new frames at once, then every window at once.

        Args:
            jobs: per job, the new frames' features ``[(N_f, 15), ...]`` and the cached
                embeddings of the frames before them ``(H, D)`` (``H`` may be 0).

        Returns:
            One :class:`JobResult` per job, in order. Each job's window is its last ``T``
            frames (history then new), left-aligned.
        """
        flat = [f for features, _ in jobs for f in features]
        x, node_mask = pad_features(flat)  # (F, N, 15), (F, N)
        encoding = self.model.encode_frames(x, node_mask)
        embeddings = encoding.embedding.float().numpy()  # (F, D)
        edges = tuple(
            tuple(
                EdgeRecord(e.source, e.target, e.type, e.score, e.sigma, e.weight)
                for e in encoding.edges(i)
            )
            for i in range(len(flat))
        )
        windows, spans, start = [], [], 0
        for features, history in jobs:
            new = embeddings[start : start + len(features)]  # (F_j, D)
            spans.append((start, start + len(features)))
            start += len(features)
            seq = np.concatenate([history, new]) if len(history) else new
            windows.append(seq[-self.window :])
        t = max(len(w) for w in windows)
        batch = np.zeros((len(jobs), t, embeddings.shape[1]), dtype=np.float32)  # (B, T, D)
        frame_mask = np.zeros((len(jobs), t), dtype=bool)  # (B, T), left-aligned
        for b, w in enumerate(windows):
            batch[b, : len(w)], frame_mask[b, : len(w)] = w, True
        pred = self.model.temporal(torch.from_numpy(batch), torch.from_numpy(frame_mask))
        return [
            JobResult(embeddings[s:e].copy(), edges[s:e], float(p), float(u))
            for (s, e), p, u in zip(
                spans, pred.probability.tolist(), pred.uncertainty.tolist(), strict=True
            )
        ]

    # ------------------------------------------------------------------ worker
    async def start(self) -> None:
        """Configure torch, start the inference thread and the drain task, warm the model up."""
        torch.set_num_threads(self.settings.torch_threads)  # process-global: set once, here
        self._queue = asyncio.Queue(maxsize=self.settings.queue_max_size)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="curve-inference")
        loop = asyncio.get_running_loop()
        warmup = frame_features(Frame(1280, 720), self.config.anchors)
        await loop.run_in_executor(self._executor, self.compute, [([warmup], np.zeros((0, 0)))])
        self._drainer = asyncio.create_task(self._drain(), name="curve-inference-drain")

    async def stop(self) -> None:
        if self._drainer is not None:
            self._drainer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._drainer
        if self._queue is not None:
            while not self._queue.empty():
                job = self._queue.get_nowait()
                if not job.future.done():
                    job.future.set_exception(NotReady("the service is shutting down"))
        if self._executor is not None:
            await asyncio.to_thread(self._executor.shutdown, wait=True)
        self._drainer = self._executor = None

    async def infer(self, features: list[np.ndarray], history: np.ndarray) -> JobResult:
        """Queue one job and wait for it (503 when the queue is full or it takes too long)."""
        if not self.running or self._queue is None:
            raise NotReady("the inference worker is not running")
        job = Job(features, history, asyncio.get_running_loop().create_future())
        try:
            self._queue.put_nowait(job)
        except asyncio.QueueFull:
            raise Overloaded(
                f"{self._queue.maxsize} inference jobs are waiting already",
                retry_after_s=self.settings.retry_after_s,
            ) from None
        try:
            return await asyncio.wait_for(job.future, self.settings.inference_timeout_s)
        except TimeoutError:
            raise InferenceTimeout(
                f"no answer within {self.settings.inference_timeout_s:g} s",
                retry_after_s=self.settings.retry_after_s,
            ) from None

    async def _next_batch(self) -> list[Job]:
        assert self._queue is not None
        batch = [await self._queue.get()]
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.settings.batch_max_wait_ms / 1000.0
        while len(batch) < self.settings.batch_max_size:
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
            batch = [job for job in await self._next_batch() if not job.future.done()]
            if not batch:
                continue
            started = time.perf_counter()
            for job in batch:
                self.metrics.inference_duration.labels(stage="queue").observe(
                    started - job.enqueued_at
                )
            self.metrics.batch_size.observe(len(batch))
            try:
                results = await loop.run_in_executor(
                    self._executor, self.compute, [(j.features, j.history) for j in batch]
                )
            except Exception as exc:  # a model failure fails its batch, not the worker
                log.exception("inference failed for a batch of %d jobs", len(batch))
                for job in batch:
                    if not job.future.done():
                        job.future.set_exception(exc)
                continue
            finally:
                self.metrics.inference_duration.labels(stage="compute").observe(
                    time.perf_counter() - started
                )
            for job, result in zip(batch, results, strict=True):
                self._record(result)
                if not job.future.done():
                    job.future.set_result(result)

    def _record(self, result: JobResult) -> None:
        self.metrics.frames.inc(len(result.embeddings))
        for edges in result.edges:
            self.metrics.graph_edges.observe(len(edges))
        self.metrics.uncertainty.observe(result.uncertainty)
        self.metrics.probability.observe(result.probability)
        self.drift.observe(result.uncertainty)
