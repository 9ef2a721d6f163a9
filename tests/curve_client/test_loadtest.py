"""``curve loadtest`` against a real server: every frame answered, the server's view agrees."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from curve_client.loadtest import LoadConfig, histogram_quantile, report_lines, run
from tests.live_server import live_server


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[str]:
    with live_server(checkpoint_path) as url:
        yield url


def test_closed_loop_answers_every_frame_and_matches_the_servers_histogram(server: str) -> None:
    config = LoadConfig(url=server, sessions=4, frames=3, detections=5, processes=2)
    summary = run(config, server_pids=[os.getpid()], quiet=True)
    assert summary["ok"] == 12 and summary["errors"] == {}
    assert summary["server"]["frames"] == 12  # the server counted the same frames
    lat = summary["latency_ms"]
    assert 0 < lat["p50"] <= lat["p90"] <= lat["p99"] <= lat["max"]
    assert summary["server"]["cpu_seconds"] >= 0
    assert any(line.startswith("throughput") for line in report_lines(summary))


def test_open_loop_sends_at_the_rate(server: str) -> None:
    config = LoadConfig(url=server, sessions=2, frames=4, detections=3, processes=1, rate=20.0)
    summary = run(config, quiet=True)
    assert summary["ok"] == 8
    # 4 frames per session at 10 frames/s each: the last leaves about 0.3 s after the first.
    assert summary["seconds"] >= 0.3


def test_histogram_quantile_reads_bucket_deltas() -> None:
    before = {"0.01": 1.0, "0.1": 1.0, "+Inf": 1.0, "count": 1.0, "sum": 0.005}
    after = {"0.01": 3.0, "0.1": 10.0, "+Inf": 11.0, "count": 11.0, "sum": 0.5}
    assert histogram_quantile(before, after, 0.2) == 0.01  # 2 of the 10 new ones <= 10 ms
    assert histogram_quantile(before, after, 0.9) == 0.1
    assert histogram_quantile(before, after, 0.99) == float("inf")
    assert histogram_quantile(after, after, 0.5) != histogram_quantile(after, after, 0.5)  # nan
