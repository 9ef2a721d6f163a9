"""A client that goes away before its answer: its queued job is skipped, its frame not applied."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import pytest
from fastapi import FastAPI
from prometheus_client.parser import text_string_to_metric_families

from service.auth import DEFAULT_TENANT
from service.main import create_app
from tests.service.helpers import Gate, frame_json, random_sequence, running, until

FRAMES = [frame_json(f) for f in random_sequence(5, 4)]


async def post_then_disconnect(
    app: FastAPI, path: str, body: dict[str, Any], gone: asyncio.Event
) -> list[dict[str, Any]]:
    """Call the app as uvicorn would: the body, then ``http.disconnect`` once ``gone`` is set;
    what the app sent back."""
    raw, delivered, sent = json.dumps(body).encode(), False, []

    async def receive() -> dict[str, Any]:
        nonlocal delivered
        if not delivered:
            delivered = True
            return {"type": "http.request", "body": raw, "more_body": False}
        await gone.wait()
        return {"type": "http.disconnect"}

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": "POST",
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "query_string": b"",
        "root_path": "",
        "headers": [(b"host", b"test"), (b"content-type", b"application/json")],
        "client": ("127.0.0.1", 50000),
        "server": ("test", 80),
    }
    await app(scope, receive, send)
    return sent


def status_count(text: str, status: str) -> float:
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            if s.name == "curve_http_request_duration_seconds_count" and s.labels == {
                "route": "/v1/sessions/{session_id}/frames",
                "method": "POST",
                "status": status,
            }:
                return s.value
    return 0.0


@pytest.mark.anyio
@pytest.mark.parametrize("existing", [True, False], ids=["existing-session", "new-session"])
async def test_a_client_gone_while_queued_is_never_computed_nor_applied(
    make_settings, existing: bool
) -> None:
    app = create_app(make_settings())
    async with running(app) as client:
        if existing:
            assert (await client.post("/v1/sessions/s/frames", json=FRAMES[0])).status_code == 200
        gate = Gate(app)
        held = asyncio.create_task(client.post("/v1/sessions/held/frames", json=FRAMES[0]))
        await asyncio.to_thread(gate.entered.wait, 5)  # the worker is busy with "held"
        gone = asyncio.Event()
        call = asyncio.create_task(
            post_then_disconnect(app, "/v1/sessions/s/frames", FRAMES[1], gone)
        )
        queue = app.state.engine.worker._queue
        await until(lambda: queue.qsize() == 1)  # s's job waits behind held's
        gone.set()
        assert await asyncio.wait_for(call, 5) == []  # cancelled: nothing was sent back
        gate.opened.set()
        assert (await held).status_code == 200
        # A later job passes through the queue after s's: the worker skipped s's job.
        assert (await client.post("/v1/sessions/later/frames", json=FRAMES[0])).status_code == 200
        assert gate.jobs == 2  # held and later, never s

        info = await client.get("/v1/sessions/s")
        if existing:
            assert info.json()["last_frame_index"] == FRAMES[0]["frame_index"]
            assert info.json()["window"]["frames"] == 1
        else:
            assert info.status_code == 404
            assert app.state.store._reserved == set()  # its admitted slot was given back
        retry = await client.post("/v1/sessions/s/frames", json=FRAMES[1])
        assert retry.status_code == 200  # never applied: no 409
        assert status_count((await client.get("/metrics")).text, "499") == 1


@pytest.mark.anyio
async def test_a_client_gone_while_waiting_for_its_session_lock_is_not_applied(
    make_settings,
) -> None:
    app = create_app(make_settings())
    async with running(app) as client:
        assert (await client.post("/v1/sessions/s/frames", json=FRAMES[0])).status_code == 200
        store, key = app.state.store, f"{DEFAULT_TENANT}/s"
        gone = asyncio.Event()
        async with store.lock(key):  # as if another post to s were computing
            call = asyncio.create_task(
                post_then_disconnect(app, "/v1/sessions/s/frames", FRAMES[1], gone)
            )
            await until(lambda: store._locks.users(key) == 2)
            gone.set()
            assert await asyncio.wait_for(call, 5) == []
            assert store._locks.users(key) == 1  # it left the lock's queue
        info = (await client.get("/v1/sessions/s")).json()
        assert info["last_frame_index"] == FRAMES[0]["frame_index"]


@pytest.mark.anyio
async def test_a_client_that_stays_gets_its_answer(make_settings) -> None:
    """The watcher only acts on a disconnect: an answer still comes, and a disconnect that
    arrives once the answer has started changes nothing."""
    app = create_app(make_settings())
    async with running(app):
        gone = asyncio.Event()
        call = asyncio.create_task(
            post_then_disconnect(app, "/v1/sessions/s/frames", FRAMES[0], gone)
        )
        sent = await asyncio.wait_for(call, 10)
        gone.set()
        assert sent[0]["type"] == "http.response.start" and sent[0]["status"] == 200
        assert json.loads(sent[-1]["body"])["frame_index"] == FRAMES[0]["frame_index"]
