"""The service image built from the Dockerfile and run: ready, answering a frame, draining on stop.

The build is the Dockerfile as a user runs it, with two build arguments only: ``PYTHON_IMAGE``,
a Debian base made here (``tests/deploy/image.py``), and the index pip installs the lock from,
the wheels the host's pip downloads from its configured sources. Skipped, with the reason, where
no Docker engine can be started. The first run on a machine makes the base (a few minutes);
later runs reuse it and the build's cached layers.
"""

from __future__ import annotations

import json
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from curve_client.processes import free_port
from tests.deploy.image import (
    base_image,
    docker,
    docker_engine,
    download_wheels,
    served,
    write_index,
)

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
TAG = "curve-risk:test"
GRACE_S = 30.0  # the image's CURVE_SHUTDOWN_GRACE_S (the default)
STOP_TIMEOUT_S = 35  # what the Dockerfile tells `docker stop` to allow
FRAME = {
    "frame_index": 0,
    "timestamp": 0.0,
    "image": {"width": 1280, "height": 720},
    "detections": [
        {"category": "car", "bbox": [600, 380, 760, 470], "track_id": 7},
        {"category": "ped", "bbox": [1010, 350, 1050, 460], "track_id": 12},
    ],
}


@pytest.fixture(scope="module")
def image(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    work = tmp_path_factory.mktemp("image")
    with docker_engine(work):
        base = base_image(work)
        wheels = work / "wheels"
        download_wheels(ROOT / "requirements" / "serve.lock", wheels)
        with served(wheels) as url:
            index = f"{url}/{write_index(wheels).name}"
            started = time.monotonic()
            docker(
                "build", "--network", "host", "--tag", TAG,
                "--build-arg", f"PYTHON_IMAGE={base}",
                "--build-arg", f"PIP_INDEX_URL={index}",
                "--build-arg", f"TORCH_INDEX={index}",
                str(ROOT), timeout_s=1800,
            )  # fmt: skip
            print(f"docker build: {time.monotonic() - started:.0f} s")
        yield TAG


@pytest.fixture
def container(image: str) -> Iterator[tuple[str, str]]:
    name = f"curve-test-{uuid.uuid4().hex[:8]}"
    port = free_port()
    docker("run", "--detach", "--name", name, "--publish", f"127.0.0.1:{port}:8000", image)
    try:
        yield name, f"http://127.0.0.1:{port}"
    finally:
        docker("rm", "--force", name, check=False)


def _ready(url: str, name: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/health/ready", timeout=2).status_code == 200:
                return
        except httpx.TransportError:
            pass
        state = json.loads(docker("inspect", "--format", "{{json .State}}", name))
        if not state["Running"]:
            pytest.fail(f"the container exited {state['ExitCode']}: {docker('logs', name)[-2000:]}")
        time.sleep(0.5)
    pytest.fail(f"not ready within {timeout_s:g} s: {docker('logs', name)[-2000:]}")


def _health(name: str) -> str:
    return docker("inspect", "--format", "{{.State.Health.Status}}", name).strip()


def test_the_image_serves_a_frame_as_a_non_root_user_and_drains_on_stop(
    container: tuple[str, str],
) -> None:
    name, url = container
    _ready(url, name, timeout_s=120)

    answer = httpx.post(f"{url}/v1/sessions/car-42/frames", json=FRAME, timeout=30)
    assert answer.status_code == 200, answer.text
    body = answer.json()
    assert body["frame_index"] == 0 and 0 <= body["collision_probability"] <= 1
    model = httpx.get(f"{url}/v1/model", timeout=10).json()
    shipped = json.loads((ROOT / "weights" / "curve-v3.json").read_text())
    assert (model["name"], model["version"]) == (shipped["name"], shipped["version"])

    assert docker("exec", name, "id", "-u").strip() == "10001"
    # The image's HEALTHCHECK (every 10 s) reports healthy once /health/ready answers.
    deadline = time.monotonic() + 40
    while _health(name) != "healthy" and time.monotonic() < deadline:
        time.sleep(1)
    assert _health(name) == "healthy"

    started = time.monotonic()
    docker("stop", "--time", str(STOP_TIMEOUT_S), name, timeout_s=STOP_TIMEOUT_S + 30)
    took = time.monotonic() - started
    state = json.loads(docker("inspect", "--format", "{{json .State}}", name))
    logs = docker("logs", name)
    # Drained by itself within the grace, not killed at docker's deadline (137).
    assert state["ExitCode"] == 0, logs[-2000:]
    assert took < GRACE_S, (took, logs[-2000:])
    print(f"docker stop: exited 0 after {took:.1f} s")
