"""``curve loadtest`` against a real server: every frame answered, the server's view agrees."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from curve_client.loadtest import LoadConfig, histogram_quantile, report_lines, run
from tests.live_server import free_port, start_server, stop, wait_ready


@pytest.fixture(scope="module")
def server(checkpoint_path: Path) -> Iterator[tuple[str, int]]:
    """A live server's URL and PID (the load test reads the server's CPU from its PID)."""
    port = free_port()
    process = start_server(checkpoint_path, port)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_ready(process, url)
        yield url, process.pid
    finally:
        assert stop(process) in (0, -signal.SIGTERM)


@pytest.mark.slow
def test_closed_loop_answers_every_frame_and_matches_the_servers_counts(
    server: tuple[str, int],
) -> None:
    url, pid = server
    config = LoadConfig(url=url, sessions=4, frames=10, detections=5, processes=2)
    summary = run(config, server_pids=[pid], quiet=True)
    assert summary["ok"] == 40 and summary["errors"] == {}
    assert summary["server"]["frames"] == 40  # the server counted the same frames
    lat = summary["latency_ms"]
    assert 0 < lat["p50"] <= lat["p90"] <= lat["p99"] <= lat["max"]
    # The server's own CPU over the run: 40 frames through the model cost it some.
    cpu = summary["server"]["cpu_seconds"]
    assert cpu > 0
    assert summary["server"]["cpu_ms_per_frame"] == pytest.approx(cpu / 40 * 1e3, abs=1e-3)
    assert any(line.startswith("throughput") for line in report_lines(summary))


@pytest.mark.slow
def test_open_loop_sends_at_the_rate(server: tuple[str, int]) -> None:
    config = LoadConfig(url=server[0], sessions=2, frames=4, detections=3, processes=1, rate=20.0)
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
