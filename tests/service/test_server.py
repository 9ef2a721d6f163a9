"""A real uvicorn process on a free loopback port, started by ``curve serve``."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from pydantic import ValidationError

from service.settings import Settings
from tests.live_server import free_port, live_server, start_server, stop
from tests.service.helpers import WINDOW, frame_json, random_sequence


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[str]:
    with live_server(checkpoint_path, CURVE_MAX_BODY_BYTES="4096") as url:
        yield url


def test_sessions_over_real_http(server: str) -> None:
    frames = random_sequence(21, WINDOW + 1)
    with httpx.Client(base_url=server, timeout=10) as client:
        for frame in frames:
            response = client.post("/v1/sessions/real/frames", json=frame_json(frame))
            assert response.status_code == 200, response.text
        body = response.json()
        assert body["window"] == {"capacity": WINDOW, "frames": WINDOW, "complete": True}
        graph = client.get("/v1/sessions/real/graph").json()
        assert len(graph["frames"]) == WINDOW
        too_big = client.post(
            "/v1/sessions/real/frames",
            content=b'{"frame_index": 99, "pad": "' + b"x" * 5000 + b'"}',
            headers={"content-type": "application/json"},
        )
        assert too_big.status_code == 413
        assert too_big.headers["content-type"] == "application/problem+json"
        assert client.get("/v1/sessions/real").json()["last_frame_index"] == frames[-1].frame_index
        assert "curve_frames_total" in client.get("/metrics").text


def test_a_bad_checkpoint_stops_the_server_at_startup(tmp_path: Path) -> None:
    process = start_server(tmp_path / "missing", free_port())
    try:
        assert process.wait(timeout=60) != 0
        assert b"checkpoint description not found" in process.stdout.read()  # type: ignore[union-attr]
    finally:
        stop(process)


def test_the_log_level_is_one_of_uvicorns_in_any_case() -> None:
    assert Settings(log_level="WARNING").log_level == "warning"
    with pytest.raises(ValidationError, match="log_level"):
        Settings(log_level="loud")


def test_an_unreadable_key_file_stops_start_up_with_status_2(checkpoint_path, tmp_path) -> None:
    process = start_server(checkpoint_path, free_port(), CURVE_API_KEY_FILE=str(tmp_path / "none"))
    output = process.communicate(timeout=60)[0].decode()
    assert process.returncode == 2, output
    assert "CURVE_API_KEY_FILE" in output and "Traceback" not in output
