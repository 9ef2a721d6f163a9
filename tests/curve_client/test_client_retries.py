"""The client's retry rules, against scripted HTTP answers (httpx.MockTransport): fast and exact.

The live-server tests (test_client_live.py) show the same rules against real refusals; these pin
down the edges a real server cannot be made to produce on cue: a Retry-After too long to wait,
an HTTP-date Retry-After, a 409 that is not an acknowledgement, an error that is not a problem.
"""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from email.utils import format_datetime
from typing import Any

import httpx
import pytest

from curve_client import AsyncCurveClient, CurveClient, ProblemError, ResponseError, RetryPolicy
from curve_client.errors import retry_after_s

FAST = RetryPolicy(attempts=4, backoff_s=0.001, max_backoff_s=0.002)
FRAME = {"frame_index": 3, "image": {"width": 1280, "height": 720}, "detections": []}
ANSWER = {
    "session_id": "s",
    "frame_index": 3,
    "window": {"capacity": 10, "frames": 4, "complete": False},
    "collision_probability": 0.25,
    "uncertainty": 0.5,
    "uncertain": False,
    "graph": None,
    "model": {"name": "curve", "version": "3.1.0"},
}


def problem(
    status: int, kind: str, retry_after: str | None = "0", **extensions: Any
) -> httpx.Response:
    headers = {"Retry-After": retry_after} if retry_after is not None else {}
    body = {"type": f"urn:curve:problem:{kind}", "title": kind, "status": status,
            "detail": f"a {kind}", "instance": "/v1/sessions/s/frames", **extensions}  # fmt: skip
    return httpx.Response(status, json=body, headers=headers)


class Script:
    """Answers requests with the given responses in order; records the requests."""

    def __init__(self, *answers: httpx.Response) -> None:
        self.answers: Iterator[httpx.Response] = iter(answers)
        self.requests: list[httpx.Request] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        return next(self.answers)


def client(script: Callable[[httpx.Request], httpx.Response], **kwargs: Any) -> CurveClient:
    kwargs.setdefault("retry", FAST)
    return CurveClient("http://curve.test", transport=httpx.MockTransport(script), **kwargs)


def test_429_and_503_are_retried_until_an_answer() -> None:
    script = Script(problem(429, "session-busy"), problem(503, "overloaded"),
                    httpx.Response(200, json=ANSWER))  # fmt: skip
    with client(script) as c:
        answer = c.post_frame("s", FRAME)
    assert answer.frame_index == 3 and answer.model.version == "3.1.0"
    assert len(script.requests) == 3
    assert all(r.url.path == "/v1/sessions/s/frames" for r in script.requests)


def test_the_wait_honours_retry_after() -> None:
    script = Script(
        problem(429, "session-busy", retry_after="0.3"), httpx.Response(200, json=ANSWER)
    )
    with client(script) as c:
        started = time.monotonic()
        c.post_frame("s", FRAME)
        assert time.monotonic() - started >= 0.3


def test_delays_are_retry_after_plus_a_growing_capped_jitter() -> None:
    policy, rng = RetryPolicy(backoff_s=0.1, max_backoff_s=0.5), random.Random(0)
    for retry in range(1, 8):
        spread = min(0.5, 0.1 * 2 ** (retry - 1))
        delays = [policy.delay_s(retry, 1.0, rng) for _ in range(200)]
        assert all(1.0 <= d <= 1.0 + spread for d in delays)
        assert max(delays) - min(delays) > spread / 2  # jittered, not one instant
        assert all(0 <= policy.delay_s(retry, None, rng) <= spread for _ in range(50))


def test_the_last_refusal_is_raised_when_the_tries_run_out() -> None:
    script = Script(*[problem(429, "session-busy") for _ in range(4)])
    with client(script) as c, pytest.raises(ProblemError) as caught:
        c.post_frame("s", FRAME)
    assert len(script.requests) == 4
    error = caught.value
    assert (error.status, error.kind, error.title) == (429, "session-busy", "session-busy")
    assert error.type == "urn:curve:problem:session-busy" and error.detail == "a session-busy"
    assert error.retry_after == 0.0


def test_a_retry_after_longer_than_the_policy_waits_is_raised_at_once() -> None:
    script = Script(problem(503, "store-unavailable", retry_after="120"))
    with client(script) as c, pytest.raises(ProblemError) as caught:
        c.session("s")
    assert len(script.requests) == 1 and caught.value.retry_after == 120.0


def test_retry_after_as_an_http_date() -> None:
    when = format_datetime(datetime.now(UTC) + timedelta(seconds=30), usegmt=True)
    response = httpx.Response(503, headers={"Retry-After": when})
    assert 25 <= retry_after_s(response) <= 30  # type: ignore[operator]
    assert retry_after_s(httpx.Response(503, headers={"Retry-After": "soon"})) is None
    assert retry_after_s(httpx.Response(503)) is None


@pytest.mark.parametrize(
    ("first", "last_frame_index"),
    [(None, 3), (problem(429, "session-busy"), 3), (problem(503, "store-unavailable"), 7)],
    ids=["first-try", "after-429", "names-another-frame"],
)
def test_a_409_that_is_no_acknowledgement_is_raised(
    first: httpx.Response | None, last_frame_index: int
) -> None:
    """Only after a 503 may the frame have been applied, and only a 409 naming that very frame
    says it was; a 409 on a first try, after a refusal (429), or naming another is an error."""
    conflict = problem(
        409, "frame-out-of-order", retry_after=None, last_frame_index=last_frame_index
    )
    script = Script(*([first] if first is not None else []), conflict)
    with client(script) as c, pytest.raises(ProblemError) as caught:
        c.post_frame("s", FRAME)
    assert caught.value.status == 409
    assert caught.value.extensions["last_frame_index"] == last_frame_index


def test_an_error_that_is_not_a_problem_document_is_a_problem_error_too() -> None:
    page = httpx.Response(
        502, text="<html>Bad Gateway</html>", headers={"content-type": "text/html"}
    )
    with client(Script(page)) as c, pytest.raises(ProblemError) as caught:
        c.model()
    error = caught.value
    assert (error.type, error.status, error.title) == ("about:blank", 502, "Bad Gateway")
    assert "Bad Gateway" in error.detail and str(error).startswith("502 about:blank")


def test_api_key_request_timeout_and_include_graph_are_sent() -> None:
    script = Script(httpx.Response(200, json=ANSWER), httpx.Response(200, json=ANSWER))
    with client(script, api_key="k-1", request_timeout=2.5) as c:
        c.post_frame("s/../x", FRAME, include_graph=False)
        c.post_frame("s", FRAME, request_timeout=0.25)
    first, second = script.requests
    assert first.headers["X-API-Key"] == "k-1"
    assert first.headers["X-Request-Timeout"] == "2.5"
    assert second.headers["X-Request-Timeout"] == "0.25"
    assert first.url.params["include_graph"] == "false" and "include_graph" not in second.url.params
    assert first.url.raw_path.startswith(b"/v1/sessions/s%2F..%2Fx/frames")  # one path segment


def test_delete_missing_ok() -> None:
    script = Script(httpx.Response(204), problem(404, "session-not-found", retry_after=None),
                    problem(404, "session-not-found", retry_after=None))  # fmt: skip
    with client(script) as c:
        assert c.delete("s") is True
        assert c.delete("s", missing_ok=True) is False
        with pytest.raises(ProblemError, match="session-not-found"):
            c.delete("s")


def test_the_async_client_retries_alike() -> None:
    script = Script(problem(429, "session-busy"), httpx.Response(200, json=ANSWER))

    async def post() -> Any:
        transport = httpx.MockTransport(script)
        async with AsyncCurveClient("http://curve.test", transport=transport, retry=FAST) as c:
            return await c.post_frame("s", FRAME)

    assert asyncio.run(post()).uncertainty == 0.5
    assert len(script.requests) == 2


def test_a_success_that_is_not_the_document_is_a_response_error() -> None:
    page = httpx.Response(200, text="<html>hello</html>", headers={"content-type": "text/html"})
    with client(Script(page, httpx.Response(200, json={"name": "curve"}))) as c:
        with pytest.raises(ResponseError, match="not JSON"):
            c.model()
        with pytest.raises(ResponseError, match=r"ModelInfo: .*version"):
            c.model()  # JSON, but without the fields a ModelInfo has
