"""``CurveClient`` and ``AsyncCurveClient`` against a real ``curve serve``.

One server for the module, with API keys and one waiting request per session at most
(``CURVE_SESSION_MAX_PENDING=1``), so that concurrent posts to one session get real
``429 session-busy`` refusals; its inference waits 50 ms for a batch to fill, so that those posts
overlap on any machine. The Redis outage is in test_client_redis.py.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from curve_client import NO_RETRIES, AsyncCurveClient, CurveClient, ProblemError, RetryPolicy
from curve_client.results import FieldError, FrameResponse
from tests.live_server import live_server
from tests.service.helpers import WINDOW, frame_json, random_sequence

# A live server for the module (a process importing torch, loading a checkpoint).
pytestmark = pytest.mark.slow

KEY = "sekret-key-0123456789"
FRAMES = [frame_json(f) for f in random_sequence(31, 8)]


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[str]:
    env = {
        "CURVE_API_KEYS": f"team={KEY}",
        "CURVE_SESSION_MAX_PENDING": "1",
        "CURVE_BATCH_MAX_WAIT_MS": "50",
    }
    with live_server(checkpoint_path, **env) as url:
        yield url


@pytest.fixture
def client(server: str) -> Iterator[CurveClient]:
    with CurveClient(server, api_key=KEY) as c:
        yield c


def frame(index: int) -> dict[str, Any]:
    return {**FRAMES[index % len(FRAMES)], "frame_index": index}


def test_every_method_answers_a_typed_result(client: CurveClient) -> None:
    answers = [client.post_frame("typed", frame(k)) for k in range(3)]
    assert [a.frame_index for a in answers] == [0, 1, 2]
    last = answers[-1]
    assert last.session_id == "typed" and last.window.frames == 3
    assert last.window.capacity == WINDOW and not last.window.complete
    assert 0 <= last.collision_probability <= 1 and last.uncertainty >= 0
    assert last.graph is not None and last.graph.frame_index == 2
    assert last.graph.nodes[0].anchor and len(last.graph.image.__dict__) >= 2
    assert client.post_frame("typed", frame(3), include_graph=False).graph is None

    info = client.session("typed")
    assert info.last_frame_index == 3 and info.window.complete
    graph = client.graph("typed")
    assert [g.frame_index for g in graph.frames] == [0, 1, 2, 3]
    assert graph.stats.avg_edges >= 0
    assert graph.frames[2] == last.graph  # the stored graph is the one answered

    prediction = client.predict([frame(k) for k in range(WINDOW)])
    assert len(prediction.frames) == WINDOW and prediction.window.frames == WINDOW

    model = client.model()
    assert model.window == WINDOW and len(model.sha256) == 64
    assert (model.name, model.version) == (last.model.name, last.model.version)

    answered = client.predictions("typed")
    assert [p.frame_index for p in answered.predictions] == [0, 1, 2, 3]
    assert answered.predictions[2].collision_probability == last.collision_probability
    assert answered.predictions[2].uncertainty == last.uncertainty
    assert answered.window == info.window
    client.post_frame("typed-later", frame(0))
    listed = client.sessions(limit=2)
    assert listed.limit == 2
    assert [s.session_id for s in listed.sessions] == ["typed-later", "typed"]
    assert all(s.idle_s >= 0 for s in listed.sessions)
    assert [s.session_id for s in client.sessions(limit=1).sessions] == ["typed-later"]
    client.delete("typed-later")

    assert client.delete("typed") is True
    assert client.delete("typed", missing_ok=True) is False
    with pytest.raises(ProblemError) as caught:
        client.session("typed")
    assert (caught.value.status, caught.value.kind) == (404, "session-not-found")


def test_a_refusal_is_one_exception_with_the_problem(client: CurveClient) -> None:
    bad = {**frame(0), "detections": [{"category": "truck", "bbox": [0, 0, 10, 10]}]}
    with pytest.raises(ProblemError) as caught:
        client.post_frame("refused", bad)
    error = caught.value
    assert (error.status, error.kind, error.title) == (422, "invalid-input", "Invalid input")
    assert error.detail.startswith("body.detections.0.category: ")
    assert error.problem.instance == "/v1/sessions/refused/frames"
    assert error.problem.errors and isinstance(error.problem.errors[0], FieldError)
    assert error.problem.errors[0].loc == ("body", "detections", "0", "category")

    client.post_frame("refused", frame(5))
    with pytest.raises(ProblemError) as caught:
        client.post_frame("refused", frame(5))  # a first try's 409 is an error
    assert caught.value.kind == "frame-out-of-order"
    assert caught.value.extensions["last_frame_index"] == 5
    client.delete("refused")


def test_without_the_key_it_is_401(server: str) -> None:
    with CurveClient(server) as anonymous, pytest.raises(ProblemError) as caught:
        anonymous.session("any")
    assert (caught.value.status, caught.value.kind) == (401, "unauthorized")


def test_x_request_timeout_shortens_the_servers_deadline(server: str) -> None:
    with CurveClient(server, api_key=KEY, retry=NO_RETRIES, request_timeout=1e-6) as hurried:
        with pytest.raises(ProblemError) as caught:
            hurried.post_frame("hurried", frame(0))
        assert (caught.value.status, caught.value.kind) == (503, "inference-timeout")
        assert caught.value.retry_after is not None and caught.value.retry_after >= 1
        with pytest.raises(ProblemError, match="session-not-found"):
            hurried.session("hurried")  # the frame was not applied
        # A call's own timeout overrides the client's.
        assert hurried.post_frame("hurried", frame(0), request_timeout=30).frame_index == 0
        hurried.delete("hurried")


async def _burst(url: str, session_id: str, posts: int, retry: RetryPolicy) -> list[Any]:
    """``posts`` concurrent frames (indices 0..posts-1) to one session; answers or errors."""
    async with AsyncCurveClient(url, api_key=KEY, retry=retry, include_graph=False) as c:
        await c.delete(session_id, missing_ok=True)
        tasks = [c.post_frame(session_id, frame(k)) for k in range(posts)]
        return await asyncio.gather(*tasks, return_exceptions=True)


def rejected_busy(url: str) -> float:
    text = httpx.get(f"{url}/metrics", timeout=5).text
    for line in text.splitlines():
        if line.startswith("curve_requests_rejected_total") and 'reason="session_busy"' in line:
            return float(line.rsplit(" ", 1)[1])
    return 0.0


@pytest.mark.slow
def test_session_busy_is_retried_after_retry_after(server: str) -> None:
    """Concurrent posts to one session: without retries some get 429 ``session-busy``; with
    them none does (a post that lost the race answers 409, another frame went first)."""
    without = asyncio.run(_burst(server, "busy-once", 12, NO_RETRIES))
    busy = [r for r in without if isinstance(r, ProblemError) and r.status == 429]
    assert busy and all(r.kind == "session-busy" and r.retry_after == 1 for r in busy)

    before = rejected_busy(server)
    retry = RetryPolicy(attempts=30, backoff_s=0.3, max_backoff_s=1.0)
    answers = asyncio.run(_burst(server, "busy-retried", 6, retry))
    assert rejected_busy(server) > before  # it was refused, and retried
    for answer in answers:
        if isinstance(answer, ProblemError):
            assert answer.kind == "frame-out-of-order", answer
        else:
            assert isinstance(answer, FrameResponse), answer
    accepted = [a.frame_index for a in answers if isinstance(a, FrameResponse)]
    assert accepted
    with CurveClient(server, api_key=KEY) as c:
        assert c.session("busy-retried").last_frame_index == max(accepted)
        c.delete("busy-retried")
        c.delete("busy-once", missing_ok=True)


class LosingTransport(httpx.BaseTransport):
    """Sends every request to the server, but loses the answer to the first try of each frame
    in ``lose``: the client gets a 503 instead, as from a proxy that timed out after the
    upstream had applied it. ``lost`` keeps the real answers."""

    def __init__(self, lose: set[int]) -> None:
        self.inner, self.lose, self.lost = httpx.HTTPTransport(), set(lose), {}

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        response = self.inner.handle_request(request)
        if request.method == "POST" and request.url.path.endswith("/frames"):
            index = json.loads(request.content)["frame_index"]
            if index in self.lose:
                self.lose.discard(index)
                response.read()
                self.lost[index] = json.loads(response.content)
                body = {"type": "urn:curve:problem:store-unavailable", "title": "lost",
                        "status": 503, "detail": "lost", "instance": "/"}  # fmt: skip
                return httpx.Response(503, json=body, headers={"Retry-After": "0"})
        return response

    def close(self) -> None:
        self.inner.close()


def test_a_retried_frame_whose_answer_was_lost_is_acknowledged_by_its_409(server: str) -> None:
    transport = LosingTransport(lose={1, 2})
    with CurveClient(server, api_key=KEY, transport=transport, retry=RetryPolicy()) as c:
        c.delete("lossy", missing_ok=True)
        answers = [c.post_frame("lossy", frame(k)) for k in range(4)]
        assert set(transport.lost) == {1, 2}
        # Frames 1 and 2 were applied by their first try; their retry got 409 naming them, and
        # the client read back what the server had answered.
        for index in (1, 2):
            lost = FrameResponse.from_json(transport.lost[index])
            assert answers[index] == lost
            assert answers[index].graph is not None and answers[index].graph.frame_index == index
        assert [a.frame_index for a in answers] == [0, 1, 2, 3]
        assert c.session("lossy").last_frame_index == 3
        c.delete("lossy")


def readme_python() -> str:
    """The code block of the README's "Use it from Python" section."""
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = readme.split("### Use it from Python", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_the_readmes_python_example_runs(server: str, capsys: pytest.CaptureFixture) -> None:
    code = readme_python()
    assert 'CurveClient("http://127.0.0.1:8000", api_key=None' in code
    # This server wants a key, and listens on its own port.
    code = code.replace("http://127.0.0.1:8000", server).replace("api_key=None", f"api_key={KEY!r}")
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("p=") and " uncertain=" in printed[0]
    assert printed[1].endswith("edges; window 1")
    assert printed[2] == "409 frame-out-of-order 0"
