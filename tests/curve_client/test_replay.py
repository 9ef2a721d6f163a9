"""``curve replay`` against a real server: a frames file, a generated sequence, a DoTA clip."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from curve_core.cli import main
from tests.live_server import live_server
from tests.service.helpers import frame_json, random_sequence

# A live server for the module.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[str]:
    with live_server(checkpoint_path) as url:
        yield url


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


def test_replay_a_dota_clip(server: str, capsys: pytest.CaptureFixture) -> None:
    from curve_lab.dota import default_directory, load_index

    if not default_directory().is_dir():
        pytest.skip("the shared DoTA clips are not beside this checkout")
    name = load_index()[0]["clip"]
    assert main(["replay", "--url", server, "--session", "dota", "--dota", name]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"# dota {name}")
    assert len(out) > 10
