"""Prometheus metrics of one app (SPEC §4 names), on a registry of its own."""

from __future__ import annotations

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    Info,
    ProcessCollector,
)
from prometheus_client.gc_collector import GCCollector
from prometheus_client.platform_collector import PlatformCollector

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
UNCERTAINTY_BUCKETS = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.25, 1.5, 2.0, 3.0, 5.0)
PROBABILITY_BUCKETS = tuple(round(0.1 * i, 1) for i in range(1, 11))
EDGE_BUCKETS = (0, 5, 10, 20, 40, 80, 160, 320, 640)
BATCH_BUCKETS = (1, 2, 4, 8, 16, 32, 64)

# Every name SPEC §4 fixes, as exposed (a counter's family carries the ``_total`` suffix).
METRIC_NAMES: tuple[str, ...] = (
    "curve_http_request_duration_seconds",
    "curve_inference_duration_seconds",
    "curve_batch_size",
    "curve_frames_total",
    "curve_requests_rejected_total",
    "curve_prediction_uncertainty",
    "curve_collision_probability",
    "curve_graph_edges",
    "curve_uncertainty_drift",
    "curve_uncertainty_drift_detected",
    "curve_sessions_active",
    "curve_sessions_evicted_total",
    "curve_http_requests_in_flight",
    "curve_model_info",
)


class ServiceMetrics:
    """The collectors; a fresh :class:`CollectorRegistry` per app, so tests never collide."""

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = r = registry or CollectorRegistry()
        self.http_duration = Histogram(
            "curve_http_request_duration_seconds",
            "HTTP request latency by route template, method and status.",
            ["route", "method", "status"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.inference_duration = Histogram(
            "curve_inference_duration_seconds",
            "Inference time by stage: queue (waiting for the worker) and compute (per batch).",
            ["stage"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.batch_size = Histogram(
            "curve_batch_size", "Jobs per inference batch.", buckets=BATCH_BUCKETS, registry=r
        )
        self.frames = Counter("curve_frames", "Frames encoded by the model.", registry=r)
        self.rejected = Counter(
            "curve_requests_rejected",
            "Requests refused for load or capacity (429/503), by reason.",
            ["reason"],
            registry=r,
        )
        self.uncertainty = Histogram(
            "curve_prediction_uncertainty",
            "Predictive uncertainty of each answered prediction.",
            buckets=UNCERTAINTY_BUCKETS,
            registry=r,
        )
        self.probability = Histogram(
            "curve_collision_probability",
            "Collision probability of each answered prediction.",
            buckets=PROBABILITY_BUCKETS,
            registry=r,
        )
        self.graph_edges = Histogram(
            "curve_graph_edges", "Kept edges per encoded frame.", buckets=EDGE_BUCKETS, registry=r
        )
        self.drift = Gauge(
            "curve_uncertainty_drift",
            "Distance of the recent shift scores (uncertainties for a checkpoint without a shift "
            "density) and probabilities to the checkpoint's reference distribution.",
            ["statistic"],
            registry=r,
        )
        self.drift_detected = Gauge(
            "curve_uncertainty_drift_detected",
            "1 when a drift statistic is above its configured threshold, else 0.",
            registry=r,
        )
        self.sessions_active = Gauge(
            "curve_sessions_active", "Sessions held by the store.", registry=r
        )
        self.sessions_evicted = Counter(
            "curve_sessions_evicted",
            "Sessions evicted, by reason (ttl, capacity).",
            ["reason"],
            registry=r,
        )
        self.connections_evicted = Counter(
            "curve_connections_evicted",
            "Connections closed while waiting for a request, the longest waiting first, to keep "
            "open connections within CURVE_MAX_CONNECTIONS.",
            registry=r,
        )
        self.model_info = Info("curve_model", "The loaded checkpoint.", registry=r)
        self.queue_depth = Gauge(
            "curve_inference_queue_depth", "Inference jobs waiting for the worker.", registry=r
        )
        self.in_flight = Gauge(
            "curve_http_requests_in_flight",
            "HTTP requests received and not yet answered.",
            registry=r,
        )
        # The process's CPU, memory and file descriptors, the interpreter and its GC, as the
        # default registry would export them (this app has a registry of its own).
        ProcessCollector(registry=r)
        PlatformCollector(registry=r)
        GCCollector(registry=r)
        # Known label values exist from the start, so dashboards see zeros, not gaps.
        for stage in ("queue", "compute"):
            self.inference_duration.labels(stage=stage)
        for statistic in ("psi", "ks"):
            self.drift.labels(statistic=statistic).set(0.0)
        for reason in ("ttl", "capacity"):
            self.sessions_evicted.labels(reason=reason)
        for reason in (
            "queue_full",
            "session_capacity",
            "session_busy",
            "timeout",
            "tenant_quota",
            "shutting_down",
            "store_unavailable",
            "concurrency_limit",
        ):
            self.rejected.labels(reason=reason)
