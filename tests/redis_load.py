"""The closed-loop client contract the Redis fault, failover and reshard tests assert frame by
frame, against real ``curve serve`` processes over a real Redis (one server or a Cluster):

- a session request answers 200, or 503 ``store-unavailable`` with ``Retry-After`` (never
  another 5xx, never a stack trace), or, for a frame, 409 as below;
- a 503 on ``POST .../frames`` does not say whether the frame was applied: Redis may have run
  the append and died, or been cut off, before its reply arrived. The client retries the same
  frame; that retry answers 200 (it was not applied) or 409 ``frame-out-of-order`` with
  ``last_frame_index`` equal to that very frame (it was applied: the 409 is its
  acknowledgement). A 409 on a frame's first attempt, or one naming another index, is a bug;
- every acknowledged frame (200, or 409 as above) is in its session afterwards, in order.
"""

from __future__ import annotations

import asyncio
import subprocess
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import httpx

from tests.service.helpers import WINDOW, frame_json, random_sequence

STORE_UNAVAILABLE = "urn:curve:problem:store-unavailable"
FRAME_OUT_OF_ORDER = "urn:curve:problem:frame-out-of-order"
PROBLEM = "application/problem+json"
FRAMES = [frame_json(f) for f in random_sequence(23, 16)]


def frame(index: int) -> dict[str, Any]:
    """Frame ``index`` of any session: the 16 recorded ones, cycled, on a 10 Hz clock."""
    return {**FRAMES[index % len(FRAMES)], "frame_index": index, "timestamp": index / 10}


def drain(process: subprocess.Popen[bytes]) -> tuple[list[str], threading.Thread]:
    """Read a server's output as it comes, into the returned list: a full pipe would block its
    logging, and the server (a store outage logs one warning a request)."""
    lines: list[str] = []

    def read() -> None:
        assert process.stdout is not None
        for line in iter(process.stdout.readline, b""):
            lines.append(line.decode(errors="replace"))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    return lines, reader


def assert_store_unavailable(response: httpx.Response, what: str = "") -> None:
    """503 ``store-unavailable`` as problem+json, with ``Retry-After`` and no stack trace."""
    assert response.status_code == 503, f"{what}: {response.text}"
    assert response.headers["content-type"].startswith(PROBLEM)
    assert int(response.headers["Retry-After"]) >= 1
    body = response.json()
    assert body["type"] == STORE_UNAVAILABLE and body["status"] == 503
    assert "Traceback" not in response.text and 'File "' not in response.text


@dataclass
class SessionLog:
    """What one closed-loop client saw: every attempt, and the frames acknowledged."""

    session_id: str
    attempts: list[tuple[int, int, str | None]] = field(default_factory=list)  # index, status, type
    acknowledged: list[int] = field(default_factory=list)
    answered: dict[int, float] = field(default_factory=dict)  # 200s: collision_probability
    next_index: int = 0
    maybe_applied: bool = False  # the current frame's last attempt was a 503

    def outage(self) -> list[int]:
        """Positions of the attempts answered 503."""
        return [k for k, (_, status, _) in enumerate(self.attempts) if status == 503]


async def post_frames(clients: Sequence[httpx.AsyncClient], log: SessionLog, until: float) -> None:
    """Post frames 0, 1, 2, ... one after another, frame k to ``clients[k % len(clients)]``
    (several replicas: any serves any frame); retry a frame after a 503 (briefly: the contract
    is the header, a test cannot wait out ``Retry-After`` at every outage)."""
    while time.monotonic() < until:
        index = log.next_index
        client = clients[index % len(clients)]
        response = await client.post(f"/v1/sessions/{log.session_id}/frames", json=frame(index))
        status = response.status_code
        kind = response.json().get("type") if status != 200 else None
        log.attempts.append((index, status, kind))
        if status == 200:
            body = response.json()
            # The prediction saw the whole window: frames 0..index were all posted, one stored
            # per index, so fewer than min(T, index + 1) would be a frame lost (say, at a
            # restart or a failover: the window is all that holds it, and it is soon trimmed).
            assert body["frame_index"] == index
            assert body["window"]["frames"] == min(WINDOW, index + 1), (index, body["window"])
            log.acknowledged.append(index)
            log.answered[index] = body["collision_probability"]
        elif status == 409:
            # Only a retry of a frame whose earlier attempt may have been applied, and only
            # saying that this very frame is the session's last: the acknowledgement it missed.
            assert log.maybe_applied, f"409 on a first attempt: {response.text}"
            assert kind == FRAME_OUT_OF_ORDER
            assert response.json()["last_frame_index"] == index, response.text
            log.acknowledged.append(index)
        else:
            assert_store_unavailable(response)
            log.maybe_applied = True
            await asyncio.sleep(0.02)
            continue
        log.next_index, log.maybe_applied = index + 1, False


def stored_window(client: httpx.Client, log: SessionLog) -> list[int]:
    """The session's stored frame indices, after checking its last one against the client's:
    every acknowledged frame of the last window is there, none lost, none reordered."""
    session = client.get(f"/v1/sessions/{log.session_id}")
    assert session.status_code == 200, session.text
    last = session.json()["last_frame_index"]
    # the last acknowledged frame, or the one after it when its unanswered try was applied
    assert log.acknowledged[-1] <= last <= log.acknowledged[-1] + int(log.maybe_applied)
    if last in log.answered:  # the stored prediction is the one the client was given
        assert session.json()["collision_probability"] == log.answered[last]
    graph = client.get(f"/v1/sessions/{log.session_id}/graph")
    assert graph.status_code == 200, graph.text
    stored = [f["frame_index"] for f in graph.json()["frames"]]
    assert stored == list(range(max(0, last - WINDOW + 1), last + 1))  # none lost, none reordered
    recent = [k for k in log.acknowledged if k > log.acknowledged[-1] - WINDOW]
    assert set(recent) <= set(stored), (recent, stored)
    return stored
