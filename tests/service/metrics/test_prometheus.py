"""A real Prometheus scraping two live ``curve serve`` replicas over a real Redis.

Debian's ``prometheus`` runs with the project's scrape job (deploy/prometheus/prometheus.yml,
its DNS discovery replaced by the two replicas' loopback addresses, scraped every second); a
client drives frames of a few sessions alternately through both replicas; the test then asks
Prometheus's HTTP API what the dashboard would: both targets up, the latency quantile of the
traffic, a drift gauge per replica, and every dashboard query. Everything is started on loopback
and stopped by PID; the module takes 20 to 30 s.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.deploy.stack import JOB, dashboard_queries, with_interval
from tests.live_server import live_server
from tests.prometheus_server import finite, prometheus, query, scrape_config, targets
from tests.redis_server import RedisServer
from tests.service.helpers import frame_json, random_sequence

pytestmark = pytest.mark.slow

SESSIONS, FRAMES = 4, 6
FRAMES_ROUTE = 'route="/v1/sessions/{session_id}/frames"'
WINDOW = "30s"  # the rate() window of the queries: 30 scrapes at 1 s
DEADLINE_S = 30  # for any one condition to hold


@dataclass(frozen=True)
class Stack:
    prometheus: str
    replicas: tuple[str, str]

    @property
    def instances(self) -> set[str]:
        return {url.removeprefix("http://") for url in self.replicas}


def eventually(what: str, check: Callable[[], object]) -> object:
    """Poll ``check()`` until it returns a truthy value, at most ``DEADLINE_S``."""
    deadline = time.monotonic() + DEADLINE_S
    while True:
        found = check()
        if found:
            return found
        assert time.monotonic() < deadline, f"{what}: not within {DEADLINE_S} s"
        time.sleep(0.25)


def posts() -> list[tuple[str, dict[str, Any]]]:
    """``(session id, frame body)`` of ``FRAMES`` frames of ``SESSIONS`` sessions, in order."""
    return [
        (f"p{s}", frame_json(frame))
        for s in range(SESSIONS)
        for frame in random_sequence(100 + s, FRAMES)
    ]


def drive(replicas: tuple[str, str], bodies: list[tuple[str, dict[str, Any]]]) -> None:
    """Post each frame to the replica the previous one did not go to (sessions in Redis)."""
    clients = [httpx.Client(base_url=url, timeout=10) for url in replicas]
    try:
        for i, (session, body) in enumerate(bodies):
            response = clients[i % 2].post(f"/v1/sessions/{session}/frames", json=body)
            assert response.status_code == 200, response.text
    finally:
        for client in clients:
            client.close()


@pytest.fixture(scope="module")
def stack(
    redis_server: RedisServer, checkpoint_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Stack]:
    redis_server.admin().flushall()
    with ExitStack() as stack:
        replicas = tuple(
            stack.enter_context(live_server(checkpoint_path, CURVE_SESSION_STORE=redis_server.url))
            for _ in range(2)
        )
        config = scrape_config([url.removeprefix("http://") for url in replicas])
        url = stack.enter_context(prometheus(config, tmp_path_factory.mktemp("prometheus")))
        live = Stack(url, replicas)  # type: ignore[arg-type]

        def both_up() -> bool:
            active = [t for t in targets(url) if t["labels"]["job"] == JOB]
            up = {t["labels"]["instance"] for t in active if t["health"] == "up"}
            return up == live.instances and len(active) == 2

        # rate() needs a series' rise between two of its samples, and a series appears with
        # its first request: one frame to each replica, scraped, before the rest.
        eventually("both replicas scraped", both_up)
        bodies = posts()
        ok = f'sum(curve_http_request_duration_seconds_count{{{FRAMES_ROUTE}, status="200"}})'
        drive(replicas, bodies[:2])
        eventually("the first frames scraped", lambda: finite(query(url, ok)) == [2])
        drive(replicas, bodies[2:])
        eventually("every frame scraped", lambda: finite(query(url, ok)) == [len(bodies)])
        yield live


def test_both_replicas_are_up_targets_of_the_project_job(stack: Stack) -> None:
    active = targets(stack.prometheus)
    assert {t["labels"]["instance"] for t in active} == stack.instances
    for target in active:
        assert target["health"] == "up", target
        assert target["labels"]["job"] == JOB
        assert target["scrapeUrl"].endswith("/metrics")


def test_latency_quantile_over_both_replicas_is_finite(stack: Stack) -> None:
    for matcher in ("", f"{{{FRAMES_ROUTE}}}"):
        expr = (
            "histogram_quantile(0.99, sum by (le) "
            f"(rate(curve_http_request_duration_seconds_bucket{matcher}[{WINDOW}])))"
        )
        (p99,) = finite(query(stack.prometheus, expr))
        assert 0 < p99 <= 10.0, (expr, p99)  # above the top bucket would be +Inf


def test_drift_gauge_has_a_series_per_replica(stack: Stack) -> None:
    for statistic in ("psi", "ks"):
        result = query(stack.prometheus, f'curve_uncertainty_drift{{statistic="{statistic}"}}')
        assert {s["metric"]["instance"] for s in result} == stack.instances
        assert len(finite(result)) == 2
    detected = query(stack.prometheus, "curve_uncertainty_drift_detected")
    assert {s["metric"]["instance"] for s in detected} == stack.instances


def test_every_dashboard_query_answers_with_series(stack: Stack) -> None:
    for expr in dashboard_queries():
        result = query(stack.prometheus, with_interval(expr, WINDOW))
        assert result, expr
    sessions = finite(query(stack.prometheus, "max(curve_sessions_active)"))
    assert sessions == [SESSIONS]  # the store's shared count, as each replica reports it
