"""A real uvicorn process on a free loopback port, started by ``curve serve``."""

from __future__ import annotations

import inspect
import os
import resource
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import uvicorn
from pydantic import ValidationError
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.server import DrainingServer, GuardedHttpToolsProtocol, open_files_needed
from service.settings import Settings
from tests.live_server import free_port, live_server, start_server, stop
from tests.service.helpers import WINDOW, frame_json, random_sequence


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[str]:
    with live_server(checkpoint_path, CURVE_MAX_BODY_BYTES="4096") as url:
        yield url


@pytest.mark.slow  # a server process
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


@pytest.mark.slow  # a server process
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


@pytest.mark.slow  # a server process
def test_an_unreadable_key_file_stops_start_up_with_status_2(checkpoint_path, tmp_path) -> None:
    process = start_server(checkpoint_path, free_port(), CURVE_API_KEY_FILE=str(tmp_path / "none"))
    output = process.communicate(timeout=60)[0].decode()
    assert process.returncode == 2, output
    assert "CURVE_API_KEY_FILE" in output and "Traceback" not in output


def low_open_files() -> None:
    """In the server's process before it starts: a hard limit of 512 open files."""
    resource.setrlimit(resource.RLIMIT_NOFILE, (512, 512))


@pytest.mark.slow  # a server process
def test_connection_limits_the_open_files_limit_cannot_fit_stop_start_up(checkpoint_path) -> None:
    process = start_server(checkpoint_path, free_port(), preexec_fn=low_open_files)
    output = process.communicate(timeout=120)[0].decode()
    assert process.returncode == 2, output
    needed = open_files_needed(Settings())
    assert f"need {needed} open files, and the hard limit is 512" in output
    assert "Traceback" not in output


def test_the_soft_open_files_limit_is_raised_to_fit_the_connections() -> None:
    """Run where the limit can be changed for good: a process of its own."""
    code = (
        "import resource\n"
        "resource.setrlimit(resource.RLIMIT_NOFILE, (1024, 8192))\n"
        "from service.server import fit_open_files\n"
        "from service.settings import Settings\n"
        "print(fit_open_files(Settings()), resource.getrlimit(resource.RLIMIT_NOFILE)[0])\n"
    )
    environ = {k: v for k, v in os.environ.items() if not k.startswith("CURVE_")}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=environ, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["None", str(open_files_needed(Settings()))]
    assert open_files_needed(Settings()) == 4096 + 1024 + 256


# The uvicorn hooks service/server.py overrides: public names, and the parameters it expects.
# A uvicorn release that renames or reshapes one fails here, not silently in production.
HOOKS = {
    HttpToolsProtocol: {
        "connection_made": ["self", "transport"],
        "connection_lost": ["self", "exc"],
        "data_received": ["self", "data"],
        "on_message_begin": ["self"],
        "on_url": ["self", "url"],
        "on_header": ["self", "name", "value"],
        "on_headers_complete": ["self"],
        "on_message_complete": ["self"],
        "on_response_complete": ["self"],
        "send_400_response": ["self", "msg"],
        "shutdown": ["self"],
        "timeout_keep_alive_handler": ["self"],
    },
    uvicorn.Server: {
        "handle_exit": ["self", "sig", "frame"],
        "shutdown": ["self", "sockets"],
    },
}
CALLED = {uvicorn.Server: {"on_tick": ["self", "counter"]}}  # the lame duck's Date header


def test_the_server_overrides_only_public_uvicorn_hooks_that_exist() -> None:
    ours = {HttpToolsProtocol: GuardedHttpToolsProtocol, uvicorn.Server: DrainingServer}
    for base, hooks in HOOKS.items():
        overridden = {
            name
            for name, value in vars(ours[base]).items()
            if callable(value) and name in dir(base) and not name.startswith("__")
        }
        assert overridden == set(hooks), (base, overridden ^ set(hooks))
    for base, hooks in (*HOOKS.items(), *CALLED.items()):
        for name, parameters in hooks.items():
            assert not name.startswith("_")
            assert list(inspect.signature(getattr(base, name)).parameters) == parameters, name
