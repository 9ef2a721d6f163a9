"""A real Prometheus for tests: Debian's ``prometheus`` (installed by the set-up if missing), on
loopback on a free port, with its data in a temporary folder, stopped by PID
(:mod:`curve_client.processes`).

Its configuration is the project's (deploy/prometheus/prometheus.yml): the same scrape job,
metrics path and settings, with the replicas it discovers by DNS in the compose stack replaced by
the live ones a test started, and a short scrape interval.
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import yaml

from curve_client.processes import free_port, http_ok, running
from tests.debian import ensure_tool
from tests.deploy.stack import JOB, PROMETHEUS_CONF, load_yaml


def scrape_config(targets: list[str], interval: str = "1s") -> dict[str, Any]:
    """The project's Prometheus configuration with its ``curve`` job aimed at ``targets``."""
    project = load_yaml(PROMETHEUS_CONF)
    (job,) = [j for j in project["scrape_configs"] if j["job_name"] == JOB]
    job = {k: v for k, v in job.items() if not k.endswith("_sd_configs")}  # discovery out
    job.update(scrape_interval=interval, scrape_timeout=interval)
    job["static_configs"] = [{"targets": targets}]
    fast = {"scrape_interval": interval, "evaluation_interval": interval}
    return {"global": {**project.get("global", {}), **fast}, "scrape_configs": [job]}


@contextmanager
def prometheus(config: dict[str, Any], workdir: Path) -> Iterator[str]:
    """Run Prometheus on ``config`` until the block ends; yield its URL once it is ready."""
    binary = ensure_tool("prometheus", "prometheus")
    workdir.mkdir(parents=True, exist_ok=True)
    (workdir / "prometheus.yml").write_text(yaml.safe_dump(config))
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    command = [
        binary,
        f"--config.file={workdir / 'prometheus.yml'}",
        f"--storage.tsdb.path={workdir / 'data'}",
        f"--web.listen-address=127.0.0.1:{port}",
        "--log.level=warn",
    ]
    with (workdir / "prometheus.log").open("wb") as log, running(
        command, http_ok(f"{url}/-/ready"), what="prometheus", timeout_s=30,
        log=lambda: _tail(workdir), stdout=log, stderr=subprocess.STDOUT,
    ):  # fmt: skip
        yield url


def _tail(workdir: Path) -> str:
    return (workdir / "prometheus.log").read_text(errors="replace")[-2000:]


def query(url: str, expr: str) -> list[dict[str, Any]]:
    """The result vector of an instant query (a failed query fails the test)."""
    response = httpx.get(f"{url}/api/v1/query", params={"query": expr}, timeout=5)
    body = response.json()
    assert response.status_code == 200 and body["status"] == "success", (expr, body)
    assert body["data"]["resultType"] == "vector", (expr, body)
    return body["data"]["result"]


def finite(result: list[dict[str, Any]]) -> list[float]:
    """The finite values of a query's result vector."""
    values = [float(sample["value"][1]) for sample in result]
    return [v for v in values if math.isfinite(v)]


def targets(url: str) -> list[dict[str, Any]]:
    response = httpx.get(f"{url}/api/v1/targets", params={"state": "active"}, timeout=5)
    assert response.status_code == 200
    return response.json()["data"]["activeTargets"]
