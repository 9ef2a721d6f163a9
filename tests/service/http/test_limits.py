"""Eviction (TTL, capacity), overload (queue, session busy), per-session serialisation, auth."""

from __future__ import annotations

import asyncio
import time
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.auth import DEFAULT_TENANT
from service.main import create_app
from service.settings import Settings
from tests.service.helpers import (
    WINDOW,
    FakeClock,
    Gate,
    frame,
    running,
    sample,
    until,
)


# --------------------------------------------------------------------------- eviction
def test_idle_sessions_expire_after_the_ttl(make_client, clock: FakeClock) -> None:
    client = make_client(session_ttl_s=30)
    assert client.post("/v1/sessions/a/frames", json=frame(3)).status_code == 200
    clock.advance(29)
    assert client.get("/v1/sessions/a").status_code == 200  # reading does not refresh it
    clock.advance(2)
    assert client.get("/v1/sessions/a").status_code == 404
    assert sample(client, None, "curve_sessions_evicted_total", reason="ttl") == 1

    # A later post starts a new session: its frame indices start over.
    body = client.post("/v1/sessions/a/frames", json=frame(0)).json()
    assert body["window"]["frames"] == 1

    client.post("/v1/sessions/b/frames", json=frame(0))
    clock.advance(31)  # nobody asks for b or a: the scrape's sweep expires them
    text = client.get("/metrics").text
    assert sample(None, text, "curve_sessions_evicted_total", reason="ttl") == 3
    assert sample(None, text, "curve_sessions_active") == 0


def test_capacity_evicts_the_least_recently_used_session(make_client, clock: FakeClock) -> None:
    client = make_client(max_sessions=2, session_min_idle_s=5, retry_after_s=3)
    client.post("/v1/sessions/a/frames", json=frame(0))
    client.post("/v1/sessions/b/frames", json=frame(0))

    refused = client.post("/v1/sessions/c/frames", json=frame(0))  # a and b are live streams
    assert refused.status_code == 503
    assert refused.headers["retry-after"] == "3"
    assert refused.json()["type"] == "urn:curve:problem:session-capacity"
    assert client.get("/v1/sessions/c").status_code == 404  # nothing was created

    clock.advance(6)
    client.post("/v1/sessions/a/frames", json=frame(1))  # a is used again, b is not
    clock.advance(6)
    assert client.post("/v1/sessions/c/frames", json=frame(0)).status_code == 200
    assert client.get("/v1/sessions/b").status_code == 404  # least recently used: evicted
    assert client.get("/v1/sessions/a").json()["window"]["frames"] == 2
    text = client.get("/metrics").text
    assert sample(None, text, "curve_sessions_evicted_total", reason="capacity") == 1
    assert sample(None, text, "curve_requests_rejected_total", reason="session_capacity") == 1
    assert sample(None, text, "curve_sessions_active") == 2


# --------------------------------------------------------------------------- auth
@pytest.mark.parametrize(
    ("headers", "status"),
    [
        ({}, 401),
        ({"X-API-Key": "wrong"}, 401),
        ({"Authorization": "Bearer wrong"}, 401),
        ({"Authorization": "Basic a2V5LW9uZQ=="}, 401),
        ({"X-API-Key": "key-one"}, 200),
        ({"Authorization": "Bearer key-two"}, 200),
    ],
)
def test_api_keys(make_client, headers: dict[str, str], status: int) -> None:
    client = make_client(api_keys=("key-one", "key-two"))
    for method, path, body in (
        ("post", "/v1/sessions/k/frames", frame(0)),
        ("get", "/v1/model", None),
        ("post", "/v1/predict", {"frames": [frame(0)]}),
    ):
        kwargs = {"json": body} if body is not None else {}
        response = getattr(client, method)(path, headers=headers, **kwargs)
        assert response.status_code == status, response.text
        if status == 401:  # RFC 6750: a challenge, and the reason when a key was sent
            assert response.json()["type"] == "urn:curve:problem:unauthorized"
            challenge = response.headers["www-authenticate"]
            assert challenge.startswith('Bearer realm="curve"')
            assert ("invalid_token" in challenge) == ("wrong" in str(headers))
    # Probes and metrics stay open for the orchestrator and the scraper.
    for path in ("/health/live", "/health/ready", "/metrics"):
        assert client.get(path).status_code == 200


def test_each_key_is_a_tenant_that_sees_only_its_own_sessions(make_client) -> None:
    client = make_client(api_keys=("one=key-one", "key-two"))
    one, two = {"X-API-Key": "key-one"}, {"Authorization": "Bearer key-two"}
    assert client.post("/v1/sessions/car/frames", json=frame(5), headers=one).status_code == 200
    # Tenant two neither sees nor touches tenant one's "car": it is absent for it.
    assert client.get("/v1/sessions/car", headers=two).status_code == 404
    assert client.get("/v1/sessions/car/graph", headers=two).status_code == 404
    assert client.delete("/v1/sessions/car", headers=two).status_code == 404
    # The same id is a session of its own for tenant two, with its own frame order.
    body = client.post("/v1/sessions/car/frames", json=frame(0), headers=two).json()
    assert body["window"]["frames"] == 1
    info = client.get("/v1/sessions/car", headers=one).json()
    assert info["last_frame_index"] == 5 and info["window"]["frames"] == 1


def test_the_key_is_checked_before_the_body_is_read(make_client) -> None:
    client = make_client(api_keys=("key-one",))
    broken = client.post(
        "/v1/sessions/a/frames", content=b"{not json", headers={"content-type": "application/json"}
    )
    assert broken.status_code == 401  # not 422: nothing is parsed for an unknown caller
    too_big = client.post("/v1/predict", content=b"x" * 2_000_000)
    assert too_big.status_code == 401


def test_api_keys_from_the_environment(monkeypatch, checkpoint_path) -> None:
    monkeypatch.setenv("CURVE_API_KEYS", "k1, k2")
    monkeypatch.setenv("CURVE_CHECKPOINT", str(checkpoint_path))
    settings = Settings()
    assert settings.api_keys == ("k1", "k2")
    with TestClient(create_app(settings)) as client:
        assert client.get("/v1/model").status_code == 401
        assert client.get("/v1/model", headers={"X-API-Key": "k2"}).status_code == 200


# --------------------------------------------------------------------------- async helpers
def slow_compute(app: FastAPI, delay_s: float) -> None:
    worker = app.state.engine.worker
    compute = worker.compute

    def slow(jobs: Any) -> Any:
        time.sleep(delay_s)
        return compute(jobs)

    worker.compute = slow


# --------------------------------------------------------------------------- overload
@pytest.mark.anyio
async def test_full_queue_is_503_with_retry_after(make_settings) -> None:
    app = create_app(make_settings(queue_max_size=1, retry_after_s=2))
    async with running(app) as client:
        gate = Gate(app)
        first = asyncio.create_task(client.post("/v1/sessions/a/frames", json=frame(0)))
        await asyncio.to_thread(gate.entered.wait, 5)  # a is on the worker
        queued = asyncio.create_task(client.post("/v1/sessions/b/frames", json=frame(0)))
        await until(lambda: app.state.engine.worker.queue_full())  # b waits in the queue
        refused = await client.post("/v1/sessions/c/frames", json=frame(0))
        assert refused.status_code == 503
        assert refused.headers["retry-after"] == "2"
        assert refused.json()["type"] == "urn:curve:problem:overloaded"
        refused_predict = await client.post("/v1/predict", json={"frames": [frame(0)]})
        assert refused_predict.status_code == 503
        gate.opened.set()
        assert (await first).status_code == 200
        assert (await queued).status_code == 200
        assert (await client.get("/v1/sessions/c")).status_code == 404
        text = (await client.get("/metrics")).text
        assert sample(None, text, "curve_requests_rejected_total", reason="queue_full") == 2


@pytest.mark.anyio
async def test_too_many_waiting_on_one_session_is_429(make_settings) -> None:
    app = create_app(make_settings(session_max_pending=1))
    async with running(app) as client:
        store, key = app.state.store, f"{DEFAULT_TENANT}/busy"  # the tenant's key of "busy"
        async with store.lock(key):  # as if a post to "busy" were in flight
            waiting = asyncio.create_task(client.post("/v1/sessions/busy/frames", json=frame(0)))
            await until(lambda: store._locks.users(key) == 2)
            refused = await client.post("/v1/sessions/busy/frames", json=frame(1))
            assert refused.status_code == 429
            assert refused.json()["type"] == "urn:curve:problem:session-busy"
            assert "retry-after" in refused.headers
            other = await client.post("/v1/sessions/other/frames", json=frame(0))
            assert other.status_code == 200  # other sessions are not held up
        assert (await waiting).status_code == 200
        info = (await client.get("/v1/sessions/busy")).json()
        assert info["last_frame_index"] == 0


@pytest.mark.anyio
async def test_inference_timeout_is_503(make_settings) -> None:
    app = create_app(make_settings(request_timeout_s=0.05))
    async with running(app) as client:
        gate = Gate(app)
        response = await client.post("/v1/sessions/slow/frames", json=frame(0))
        assert response.status_code == 503
        assert response.json()["type"] == "urn:curve:problem:inference-timeout"
        gate.opened.set()
        assert (await client.get("/v1/sessions/slow")).status_code == 404


# --------------------------------------------------------------------------- serialisation
@pytest.mark.anyio
async def test_concurrent_posts_to_one_session_do_not_interleave(make_settings) -> None:
    app = create_app(make_settings())
    async with running(app) as client:
        slow_compute(app, 0.01)  # without the session lock every post would read an empty session
        responses = await asyncio.gather(
            *(client.post("/v1/sessions/one/frames", json=frame(i)) for i in range(WINDOW - 1))
        )
        accepted = [r.json()["frame_index"] for r in responses if r.status_code == 200]
        assert all(r.status_code in (200, 409) for r in responses)
        graph = (await client.get("/v1/sessions/one/graph")).json()
        held = [g["frame_index"] for g in graph["frames"]]
        assert held == sorted(accepted)  # every accepted frame is in the window, in order
        assert len(accepted) >= 1


@pytest.mark.anyio
async def test_cross_session_batches_give_the_unbatched_answers(make_settings) -> None:
    sessions = [f"s{i}" for i in range(4)]
    answers = {}
    for batch_size, wait_ms in ((1, 0.0), (4, 200.0)):
        app = create_app(make_settings(batch_max_size=batch_size, batch_max_wait_ms=wait_ms))
        async with running(app) as client:
            for k in range(2):
                responses = await asyncio.gather(
                    *(
                        client.post(f"/v1/sessions/{s}/frames", json=frame(k + 3 * i))
                        for i, s in enumerate(sessions)
                    )
                )
                assert all(r.status_code == 200 for r in responses)
            answers[batch_size] = {
                s: (await client.get(f"/v1/sessions/{s}")).json() for s in sessions
            }
            text = (await client.get("/metrics")).text
            batches = sample(None, text, "curve_batch_size_count")
            jobs = sample(None, text, "curve_batch_size_sum")
            assert jobs == 8
            assert batches == (8 if batch_size == 1 else pytest.approx(2, abs=1))
    for s in sessions:
        for key in ("collision_probability", "uncertainty"):
            assert answers[4][s][key] == pytest.approx(answers[1][s][key], abs=1e-5)


# --------------------------------------------------------------------------- readiness
@pytest.mark.anyio
async def test_not_ready_before_startup_and_when_the_store_is_down(make_settings) -> None:
    app = create_app(make_settings())
    transport = httpx.ASGITransport(app=app)  # no lifespan: the model is not loaded
    async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
        assert (await client.get("/health/live")).status_code == 200
        ready = await client.get("/health/ready")
        assert ready.status_code == 503
        assert ready.json()["checks"] == {"model": False, "store": False}
        for response in (
            await client.get("/v1/model"),
            await client.post("/v1/sessions/a/frames", json=frame(0)),
        ):
            assert response.status_code == 503
            assert response.json()["type"] == "urn:curve:problem:not-ready"

    async with running(app) as client:
        assert (await client.get("/health/ready")).status_code == 200

        async def down() -> bool:
            raise ConnectionError("store unreachable")

        app.state.store.ping = down
        ready = await client.get("/health/ready")
        assert ready.status_code == 503
        assert ready.json()["checks"] == {"model": True, "store": False}


# --------------------------------------------------------------------------- batching
@pytest.mark.anyio
async def test_queued_jobs_of_several_sessions_share_a_batch_and_answer_as_alone(
    make_settings,
) -> None:
    async def answers(batch_max_size: int) -> tuple[list[dict[str, Any]], float, float]:
        app = create_app(make_settings(batch_max_size=batch_max_size))
        async with running(app) as client:
            gate = Gate(app)
            first = asyncio.create_task(client.post("/v1/sessions/s0/frames", json=frame(1)))
            await asyncio.to_thread(gate.entered.wait, 5)  # s0 holds the worker
            rest = [
                asyncio.create_task(client.post(f"/v1/sessions/s{k}/frames", json=frame(k)))
                for k in range(2, 6)
            ]
            await until(lambda: app.state.engine.worker._queue.qsize() == 4)
            gate.opened.set()
            bodies = [(await t).json() for t in (first, *rest)]
            metrics = (await client.get("/metrics")).text
        return (
            bodies,
            sample(None, metrics, "curve_batch_size_sum"),
            sample(None, metrics, "curve_batch_size_count"),
        )

    batched, jobs, batches = await answers(8)
    assert (jobs, batches) == (5.0, 2.0)  # s0 alone, then the four queued at once
    alone, jobs, batches = await answers(1)
    assert (jobs, batches) == (5.0, 5.0)
    for got, want in zip(batched, alone, strict=True):
        assert got["collision_probability"] == pytest.approx(
            want["collision_probability"], abs=1e-6
        )
        assert got["uncertainty"] == pytest.approx(want["uncertainty"], abs=1e-6)


# --------------------------------------------------------------------------- store races
@pytest.mark.anyio
async def test_new_sessions_racing_for_a_full_store_never_push_out_live_ones(
    make_settings,
) -> None:
    clock = FakeClock()
    app = create_app(make_settings(max_sessions=3, session_min_idle_s=30), clock=clock)
    async with running(app) as client:
        for sid in ("a", "b"):
            assert (
                await client.post(f"/v1/sessions/{sid}/frames", json=frame(0))
            ).status_code == 200
        gate = Gate(app)
        first = asyncio.create_task(client.post("/v1/sessions/c/frames", json=frame(0)))
        await asyncio.to_thread(gate.entered.wait, 5)  # c is admitted and computing
        late = await asyncio.gather(
            *(client.post(f"/v1/sessions/{sid}/frames", json=frame(0)) for sid in ("d", "e"))
        )
        assert [r.status_code for r in late] == [503, 503]
        assert all(r.json()["type"] == "urn:curve:problem:session-capacity" for r in late)
        gate.opened.set()
        assert (await first).status_code == 200
        for sid in ("a", "b", "c"):
            assert (await client.get(f"/v1/sessions/{sid}")).status_code == 200, sid
        assert sample(None, (await client.get("/metrics")).text, "curve_sessions_active") == 3


@pytest.mark.anyio
async def test_a_session_being_posted_to_outlives_its_ttl_for_readers(make_settings) -> None:
    clock = FakeClock()
    app = create_app(make_settings(session_ttl_s=10), clock=clock)
    async with running(app) as client:
        assert (await client.post("/v1/sessions/a/frames", json=frame(0))).status_code == 200
        clock.advance(9)
        gate = Gate(app)
        posting = asyncio.create_task(client.post("/v1/sessions/a/frames", json=frame(1)))
        await asyncio.to_thread(gate.entered.wait, 5)  # the POST holds a's lock
        clock.advance(2)  # the TTL passes while it computes
        assert (await client.get("/v1/sessions/a")).status_code == 200
        await client.get("/metrics")  # the scrape's sweep spares it too
        gate.opened.set()
        body = (await posting).json()
        assert body["window"]["frames"] == 2  # frame 1 joined the same session


# --------------------------------------------------------------------------- deadlines
@pytest.mark.anyio
async def test_one_deadline_covers_the_lock_wait_and_a_late_frame_is_not_applied(
    make_settings,
) -> None:
    app = create_app(make_settings(request_timeout_s=30))
    async with running(app) as client:
        gate = Gate(app)
        first = asyncio.create_task(client.post("/v1/sessions/q/frames", json=frame(0)))
        await asyncio.to_thread(gate.entered.wait, 5)  # frame 0 holds q's lock
        started = time.monotonic()
        late = await client.post(
            "/v1/sessions/q/frames", json=frame(1), headers={"X-Request-Timeout": "0.2"}
        )
        assert late.status_code == 503 and time.monotonic() - started < 5
        assert late.json()["type"] == "urn:curve:problem:inference-timeout"
        assert "retry-after" in late.headers
        gate.opened.set()
        assert (await first).status_code == 200
        info = (await client.get("/v1/sessions/q")).json()
        assert info["last_frame_index"] == 0 and info["window"]["frames"] == 1
        retry = await client.post("/v1/sessions/q/frames", json=frame(1))
        assert retry.status_code == 200  # the late frame was never applied: no 409


@pytest.mark.parametrize("value", ["-1", "0", "soon"])
def test_a_bad_request_timeout_header_is_422(client: TestClient, value: str) -> None:
    response = client.post(
        "/v1/sessions/h/frames", json=frame(0), headers={"X-Request-Timeout": value}
    )
    assert response.status_code == 422
    assert client.get("/v1/sessions/h").status_code == 404
