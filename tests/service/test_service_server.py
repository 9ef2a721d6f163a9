"""A real uvicorn process on a free loopback port, started by ``curve serve``; ``curve replay``."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from service_helpers import WINDOW, frame_json, random_sequence

from curve_core.cli import main


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(checkpoint: Path, port: int, **env: str) -> subprocess.Popen[bytes]:
    environ = {k: v for k, v in os.environ.items() if not k.startswith("CURVE_")}
    environ.update(CURVE_CHECKPOINT=str(checkpoint), CURVE_LOG_LEVEL="warning", **env)
    return subprocess.Popen(
        [sys.executable, "-m", "curve_core.cli", "serve", "--host", "127.0.0.1", "--port", str(port)],
        env=environ,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )


def stop(process: subprocess.Popen[bytes]) -> int:
    if process.poll() is None:
        os.kill(process.pid, signal.SIGTERM)
        try:
            return process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.kill(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[str]:
    port = free_port()
    process = start_server(checkpoint_path, port, CURVE_MAX_BODY_BYTES="4096")
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            assert process.poll() is None, process.stdout.read().decode()  # type: ignore[union-attr]
            try:
                if httpx.get(f"{url}/health/ready", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, "server did not become ready"
            time.sleep(0.1)
        yield url
    finally:
        # uvicorn shuts down gracefully, then re-raises the signal it caught.
        assert stop(process) in (0, -signal.SIGTERM)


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


def test_replay_a_frames_file(server: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "frames.json"
    path.write_text(json.dumps([frame_json(f) for f in random_sequence(22, 3)]))
    assert main(["replay", "--url", server, "--session", "file", "--frames", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("# ")
    assert len(lines) == 1 + 3 + 1
    assert all("p=" in line and "u=" in line for line in lines[1:-1])
    assert lines[-1].startswith("# 3 frames, rtt p50")


def test_replay_a_generated_sequence(server: str, capsys: pytest.CaptureFixture) -> None:
    assert main(["replay", "--url", server, "--preset", "source", "--seed", "3"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "source seed=3" in out[0]
    assert len(out) == 1 + 10 + 1  # the preset's 10-frame window
    with httpx.Client(base_url=server) as client:  # the replay cleans up after itself
        assert client.get("/v1/sessions/replay").status_code == 404


def test_a_bad_checkpoint_stops_the_server_at_startup(tmp_path: Path) -> None:
    process = start_server(tmp_path / "missing", free_port())
    try:
        assert process.wait(timeout=60) != 0
        assert b"checkpoint description not found" in process.stdout.read()  # type: ignore[union-attr]
    finally:
        stop(process)


def test_replay_a_dota_clip(server: str, capsys: pytest.CaptureFixture) -> None:
    from curve_core.lab.dota import default_directory, load_index

    if not default_directory().is_dir():
        pytest.skip("the shared DoTA clips are not beside this checkout")
    name = load_index()[0]["clip"]
    assert main(["replay", "--url", server, "--session", "dota", "--dota", name]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"# dota {name}")
    assert len(out) > 10
