"""Liveness that means it, a worker that survives its monitoring, pinned checkpoints, metrics
hygiene."""

from __future__ import annotations

import asyncio

import pytest
from fastapi.testclient import TestClient

from curve_core.checkpoint import CheckpointError, load_checkpoint
from service.main import create_app
from tests.service.helpers import frame, running, sample, until


@pytest.mark.anyio
async def test_liveness_fails_once_the_inference_worker_has_stopped(make_settings) -> None:
    app = create_app(make_settings())
    async with running(app) as client:
        assert (await client.get("/health/live")).status_code == 200
        assert (await client.get("/v2/health/live")).json() == {"live": True}
        app.state.engine.worker._drainer.cancel()  # the fault: the drain task is gone
        await until(lambda: not app.state.engine.running)
        dead = await client.get("/health/live")
        assert dead.status_code == 503
        assert dead.json()["type"] == "urn:curve:problem:not-live"
        assert (await client.get("/v2/health/live")).status_code == 503


@pytest.mark.anyio
async def test_a_failing_monitor_does_not_stop_the_worker(make_settings) -> None:
    app = create_app(make_settings())
    async with running(app) as client:

        def broken(*args: object) -> None:
            raise RuntimeError("monitoring bug")

        monitor = app.state.engine.monitor
        monitor.predicted = monitor.batch_started = monitor.batch_computed = broken
        for k in range(3):
            response = await client.post("/v1/sessions/m/frames", json=frame(k))
            assert response.status_code == 200, response.text
        await asyncio.sleep(0)
        assert app.state.engine.running
        assert (await client.get("/health/live")).status_code == 200


def test_start_up_refuses_weights_other_than_the_pinned_ones(make_client, checkpoint_path) -> None:
    with pytest.raises(CheckpointError, match="pinned"):
        make_client(checkpoint_sha256="0" * 64)
    pinned = load_checkpoint(checkpoint_path).sha256
    client = make_client(checkpoint_sha256=pinned.upper())  # hex case does not matter
    assert client.get("/health/ready").status_code == 200


def test_method_label_is_bounded_and_process_metrics_are_exported(client: TestClient) -> None:
    for method in ("BREW", "XYZZY", "GET"):
        client.request(method, "/health/live")
    text = client.get("/metrics").text
    assert 'method="BREW"' not in text and 'method="XYZZY"' not in text
    assert sample(None, text, "curve_http_request_duration_seconds_count", method="other") == 2
    for name in ("process_cpu_seconds_total", "python_info", "python_gc_objects_collected_total"):
        assert name in text, name
    assert sample(None, text, "curve_inference_queue_depth") == 0
