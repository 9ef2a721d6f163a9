"""The engine: one checkpoint, its input limits, its worker and its monitoring, composed.

Routes and use cases talk to this object only; each part lives in :mod:`service.inference`
and knows nothing of storage:

- :class:`~service.inference.inputs.FrameLimits` checks and prepares frames;
- :class:`~service.inference.runner.ModelRunner` runs the model on a batch of jobs;
- :class:`~service.inference.worker.InferenceWorker` queues and batches jobs on one thread;
- :class:`~service.inference.monitor.PredictionMonitor` records metrics and drift.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from curve_core.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from curve_core.features import Frame, FrameBoxes, frame_features
from service.drift import DriftMonitor
from service.inference.inputs import FrameLimits, PreparedFrame
from service.inference.monitor import PredictionMonitor
from service.inference.runner import JobResult, ModelRunner
from service.inference.worker import InferenceWorker, WorkerLimits
from service.metrics import ServiceMetrics
from service.records import History
from service.settings import Settings

log = logging.getLogger(__name__)


class Engine:
    """A loaded checkpoint and the worker that runs it.

    Args:
        checkpoint (Checkpoint): loaded and verified by :func:`load_checkpoint`.
        settings (Settings): limits, queue, batching and drift knobs.
        metrics (ServiceMetrics): inference, batch, frame, edge and prediction metrics.
    """

    def __init__(self, checkpoint: Checkpoint, settings: Settings, metrics: ServiceMetrics) -> None:
        self.runner = ModelRunner(checkpoint, settings.model_backend)
        self.checkpoint, self.config = checkpoint, checkpoint.config
        self.limits = FrameLimits.from_settings(settings, self.config.anchors)
        drift = DriftMonitor.from_checkpoint(self.runner.reference, metrics, settings)
        self.monitor = PredictionMonitor(metrics, drift)
        warmup = ([frame_features(Frame(1280, 720), self.config.anchors)], History.empty())
        limits = WorkerLimits.from_settings(settings)
        self.worker = InferenceWorker(self.runner.compute, limits, self.monitor, warmup)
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
        pinned = settings.checkpoint_sha256
        if pinned is not None and pinned.lower() != checkpoint.sha256:
            raise CheckpointError(
                f"{checkpoint.json_path} has weights sha256 {checkpoint.sha256}, not the pinned "
                f"CURVE_CHECKPOINT_SHA256 {pinned}"
            )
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
        return self.runner.window

    @property
    def reference(self) -> dict | None:
        return self.runner.reference

    @property
    def has_shift_score(self) -> bool:
        """Whether predictions carry a shift score (the checkpoint has a fitted density)."""
        return self.runner.has_shift_score

    @property
    def running(self) -> bool:
        return self.worker.running

    @property
    def retry_after_s(self) -> int:
        return self.worker.limits.retry_after_s

    # ------------------------------------------------------------------ work
    def prepare(self, frame: FrameBoxes) -> PreparedFrame:
        """Check a frame's boxes against its image, clip them, compute features and nodes."""
        return self.limits.prepare(frame)

    async def infer(self, features: Sequence[np.ndarray], history: History) -> JobResult:
        """Queue one job on the worker and wait for its result."""
        return await self.worker.infer(features, history)

    async def start(self) -> None:
        await self.worker.start()

    async def stop(self) -> None:
        await self.worker.stop()
