"""Monitoring of the inference path: queue and compute times, batch sizes, predictions, drift."""

from __future__ import annotations

from collections.abc import Sequence

from service.drift import DriftMonitor
from service.inference.runner import JobResult
from service.metrics import ServiceMetrics


class PredictionMonitor:
    """Records what the worker did into the Prometheus metrics and the drift window.

    Args:
        metrics (ServiceMetrics): the process's metrics.
        drift (DriftMonitor): recent uncertainties against the checkpoint's reference.
    """

    def __init__(self, metrics: ServiceMetrics, drift: DriftMonitor) -> None:
        self.metrics, self.drift = metrics, drift
        # The labelled series, looked up once (``labels()`` costs a lock and a dict per call).
        self._queue = metrics.inference_duration.labels(stage="queue")
        self._compute = metrics.inference_duration.labels(stage="compute")

    def batch_started(self, queue_waits: Sequence[float]) -> None:
        """A batch left the queue; ``queue_waits`` are its jobs' seconds in the queue."""
        for wait in queue_waits:
            self._queue.observe(wait)
        self.metrics.batch_size.observe(len(queue_waits))

    def queue_depth(self, depth: int) -> None:
        self.metrics.queue_depth.set(depth)

    def batch_computed(self, seconds: float) -> None:
        self._compute.observe(seconds)

    def predicted(self, result: JobResult) -> None:
        self.metrics.frames.inc(len(result.embeddings))
        for edges in result.edges:
            self.metrics.graph_edges.observe(len(edges))
        self.metrics.uncertainty.observe(result.uncertainty)
        self.metrics.probability.observe(result.probability)
        self.drift.observe(result.uncertainty, result.probability, result.shift_score)
