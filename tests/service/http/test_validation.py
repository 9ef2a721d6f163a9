"""Every bad-input class of SPEC §4 gets its status and problem type, and changes no session."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.service.helpers import WINDOW

PROBLEM = "application/problem+json"
CAR = {"category": "car", "bbox": [10.0, 10.0, 40.0, 30.0], "track_id": 1, "score": 0.9}
PED = {"category": "ped", "bbox": [90.0, 20.0, 96.0, 50.0], "track_id": 2, "score": None}
FRAME = {
    "frame_index": 0,
    "timestamp": 0.0,
    "image": {"width": 128, "height": 72},
    "detections": [CAR, PED],
}


def with_detection(**changes: Any) -> dict[str, Any]:
    return {**FRAME, "frame_index": 1, "detections": [{**CAR, **changes}]}


def assert_problem(response: Any, status: int, slug: str) -> dict[str, Any]:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == PROBLEM
    body = response.json()
    assert body["type"] == f"urn:curve:problem:{slug}"
    assert body["status"] == status
    assert {"title", "detail", "instance"} <= set(body)
    assert "Traceback" not in response.text
    return body


@pytest.fixture
def limited(make_client: Callable[..., TestClient]) -> Iterator[TestClient]:
    """A client with small limits and one existing session ``s`` (frame 0)."""
    client = make_client(max_detections=3, max_body_bytes=4096, bbox_tolerance=0.02)
    assert client.post("/v1/sessions/s/frames", json=FRAME).status_code == 200
    before = client.get("/v1/sessions/s/graph").json()
    yield client
    assert client.get("/v1/sessions/s/graph").json() == before  # untouched by the bad request


@pytest.mark.parametrize(
    ("name", "body"),
    [
        ("unknown category", with_detection(category="truck")),
        ("xR < xL", with_detection(bbox=[40.0, 10.0, 10.0, 30.0])),
        ("yB < yT", with_detection(bbox=[10.0, 30.0, 40.0, 10.0])),
        ("box right of the image", with_detection(bbox=[100.0, 10.0, 128 * 1.05, 30.0])),
        ("box above the image", with_detection(bbox=[10.0, -72 * 0.05, 40.0, 30.0])),
        ("box far outside", with_detection(bbox=[1e6, 1e6, 2e6, 2e6])),
        ("bbox of 3 numbers", with_detection(bbox=[1.0, 2.0, 3.0])),
        ("bbox of strings", with_detection(bbox=["a", "b", "c", "d"])),
        ("too many detections", {**FRAME, "frame_index": 1, "detections": [CAR] * 4}),
        ("negative frame_index", {**FRAME, "frame_index": -1}),
        ("frame_index not an int", {**FRAME, "frame_index": 1.5}),
        ("zero width", {**FRAME, "frame_index": 1, "image": {"width": 0, "height": 72}}),
        ("missing image", {"frame_index": 1, "detections": []}),
        ("detections not a list", {**FRAME, "frame_index": 1, "detections": {"a": 1}}),
        ("huge track id", with_detection(track_id=2**70)),
        ("body not an object", [1, 2, 3]),
    ],
)
def test_invalid_frame_is_422(limited: TestClient, name: str, body: Any) -> None:
    response = limited.post("/v1/sessions/s/frames", json=body)
    assert_problem(response, 422, "invalid-input")


@pytest.mark.parametrize(
    "raw",
    [
        # Python's json module reads these; the API must refuse them, not echo or crash.
        '{"frame_index": 1, "image": {"width": 128, "height": 72}, "detections": '
        '[{"category": "car", "bbox": [NaN, 1, 2, 3]}]}',
        '{"frame_index": 1, "timestamp": Infinity, "image": {"width": 128, "height": 72}}',
        '{"frame_index": 1, "image": {"width": 128, "height": 72}, "detections": '
        '[{"category": "car", "bbox": [1e999, 1, 2, 3]}]}',
        '{"frame_index": 1, "image": {"width": 128, "height": 72}, "detections": '
        '[{"category": "car", "bbox": [1, 1, 2, 3], "score": -Infinity}]}',
    ],
)
def test_non_finite_numbers_are_422(limited: TestClient, raw: str) -> None:
    response = limited.post(
        "/v1/sessions/s/frames", content=raw, headers={"content-type": "application/json"}
    )
    body = assert_problem(response, 422, "invalid-input")
    assert "NaN" not in response.text and "Infinity" not in response.text
    assert body["errors"]


@pytest.mark.parametrize(
    "body",
    [
        {"frame_index": 1, "image": {"width": 128, "height": 72},
         "detections": [{"category": "car", "bbox": [True, 1, 2, 3]}]},
        {"frame_index": True, "image": {"width": 128, "height": 72}},
        {"frame_index": "1", "image": {"width": 128, "height": 72}},
        {"frame_index": 1, "image": {"width": 128.5, "height": 72}},
        {"frame_index": 1, "image": {"width": 128, "height": 72},
         "detections": [{"category": "car", "bbox": [0, 1, 2, 3], "track_id": False}]},
    ],
)  # fmt: skip
def test_booleans_and_strings_are_not_numbers(limited: TestClient, body: dict) -> None:
    response = limited.post("/v1/sessions/strict/frames", json=body)
    assert_problem(response, 422, "invalid-input")
    assert limited.get("/v1/sessions/strict").status_code == 404


@pytest.mark.parametrize("raw", ['{"frame_index": 1, "image": {"width": 128, ', "frame", "{,}"])
def test_a_body_that_is_not_json_is_400(limited: TestClient, raw: str) -> None:
    response = limited.post(
        "/v1/sessions/not-json/frames", content=raw, headers={"content-type": "application/json"}
    )
    assert_problem(response, 400, "bad-request")
    assert limited.get("/v1/sessions/not-json").status_code == 404  # nothing was created


def test_box_within_tolerance_is_clipped_into_the_image(limited: TestClient) -> None:
    body = with_detection(bbox=[-1.0, -0.5, 128 * 1.01, 72.5])
    response = limited.post("/v1/sessions/t/frames", json=body)
    assert response.status_code == 200, response.text
    node = response.json()["graph"]["nodes"][-1]
    assert node["bbox"] == [0.0, 0.0, 128.0, 72.0]


@pytest.mark.parametrize(
    "session_id", ["a" * 129, "with space", "per%25cent", "bang!", "ümlaut", "semi;colon"]
)
def test_bad_session_id_is_422(limited: TestClient, session_id: str) -> None:
    for method, path in (("post", "/frames"), ("get", ""), ("get", "/graph"), ("delete", "")):
        kwargs = {"json": {**FRAME, "frame_index": 1}} if method == "post" else {}
        response = getattr(limited, method)(f"/v1/sessions/{session_id}{path}", **kwargs)
        assert_problem(response, 422, "invalid-input")


@pytest.mark.parametrize("session_id", ["a" * 128, "A.b_c:d-9", "0"])
def test_good_session_ids(limited: TestClient, session_id: str) -> None:
    assert limited.post(f"/v1/sessions/{session_id}/frames", json=FRAME).status_code == 200


def test_unknown_session_is_404(limited: TestClient) -> None:
    for path in ("/v1/sessions/nope", "/v1/sessions/nope/graph"):
        assert_problem(limited.get(path), 404, "session-not-found")
    assert_problem(limited.delete("/v1/sessions/nope"), 404, "session-not-found")


def test_unknown_route_and_method_are_problems(limited: TestClient) -> None:
    assert_problem(limited.get("/v2/anything"), 404, "not-found")
    assert_problem(limited.put("/v1/sessions/s", json={}), 405, "method-not-allowed")


def test_body_too_large_is_413(limited: TestClient) -> None:
    big = {**FRAME, "frame_index": 1, "detections": [CAR] * 200}  # about 15 kB > 4096
    assert_problem(limited.post("/v1/sessions/s/frames", json=big), 413, "payload-too-large")
    assert_problem(limited.post("/v1/predict", json={"frames": [big]}), 413, "payload-too-large")

    def chunks() -> Iterator[bytes]:  # no Content-Length: the limit holds for streamed bodies
        yield b'{"frame_index": 1, "image": {"width": 128, "height": 72}, "detections": ['
        for _ in range(100):
            yield b'{"category": "car", "bbox": [1, 1, 2, 2]},'
        yield b'{"category": "car", "bbox": [1, 1, 2, 2]}]}'

    response = limited.post(
        "/v1/sessions/s/frames", content=chunks(), headers={"content-type": "application/json"}
    )
    assert_problem(response, 413, "payload-too-large")


@pytest.mark.parametrize(
    ("name", "frames"),
    [
        ("no frames", []),
        ("more than T frames", [{**FRAME, "frame_index": i} for i in range(WINDOW + 1)]),
        ("repeated frame_index", [FRAME, FRAME]),
        ("decreasing frame_index", [{**FRAME, "frame_index": 5}, {**FRAME, "frame_index": 2}]),
        ("one bad frame", [FRAME, with_detection(category="bus")]),
    ],
)
def test_invalid_predict_is_422(limited: TestClient, name: str, frames: list[Any]) -> None:
    assert_problem(limited.post("/v1/predict", json={"frames": frames}), 422, "invalid-input")


@pytest.mark.parametrize(
    ("body", "content_type"),
    [
        (b"[" * 50_000 + b"]" * 50_000, "application/json"),  # nesting deeper than the parser
        (b'{"frame_index": ' + b"9" * 5000 + b"}", "application/json"),  # int too long to parse
        (b"\xff\xfe\x00", "application/json"),
        (b"", "application/json"),
        (b"null", "application/json"),
        (b"frame_index=1", "application/x-www-form-urlencoded"),
        (b"hello", "text/plain"),
    ],
)
def test_hostile_bodies_get_a_4xx_problem(
    make_client: Callable[..., TestClient], body: bytes, content_type: str
) -> None:
    client = make_client()
    response = client.post(
        "/v1/sessions/h/frames", content=body, headers={"content-type": content_type}
    )
    assert 400 <= response.status_code < 500, response.text
    assert response.headers["content-type"] == PROBLEM
    assert client.get("/v1/sessions/h").status_code == 404
