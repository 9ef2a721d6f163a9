"""``curve loadtest``: many sessions posting frames to a running server, from several processes.

Each session posts its frames in order (a frame is sent only once the previous one answered, as
a vehicle's stream would). Closed loop: the next frame goes as soon as the answer is back.
Open loop (``rate``): frames are scheduled at a fixed total rate, spread over the sessions, and
latency counts from the scheduled time, so a slow server cannot hide its queueing (no
coordinated omission). One httpx process tops out near 500-600 requests/s on this machine, so
the sessions are spread over ``processes`` client processes. Frames go through
:class:`~curve_client.AsyncCurveClient`; a 429 or 503 counts as an error unless ``retries`` is
set, and then its retries count in that frame's latency.

The summary has throughput, latency quantiles, errors by status, the server's own view (the
``curve_http_request_duration_seconds`` histogram scraped before and after) and, given the
server's PIDs, its CPU seconds per frame read from ``/proc``.
"""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing as mp
import os
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Any

import httpx
import numpy as np

from curve_client.client import AsyncCurveClient
from curve_client.errors import ProblemError
from curve_client.retry import RetryPolicy
from curve_core.frame_json import synthetic_frame

FRAMES_ROUTE = "/v1/sessions/{session_id}/frames"


@dataclass(frozen=True)
class LoadConfig:
    """What ``curve loadtest`` sends; CLI flags parse into it."""

    url: str = "http://127.0.0.1:8000"
    sessions: int = 64  # concurrent sessions (streams)
    frames: int = 20  # frames each session posts
    detections: int = 10  # detections per frame
    rate: float | None = None  # total frames/s (open loop); None: closed loop
    processes: int = 2  # client processes
    include_graph: bool = False
    timeout_s: float = 30.0
    retries: int = 0  # of a 429/503, after its Retry-After; 0: each one counts as an error
    seed: int = 0
    prefix: str = "load"  # session ids are f"{prefix}-{seed}-{k}"


@dataclass
class LoadResult:
    """Per-request outcomes of a run, merged over the client processes."""

    latencies_ms: list[float] = field(default_factory=list)
    statuses: Counter[str] = field(default_factory=Counter)
    started: float = 0.0
    finished: float = 0.0


async def _session(
    client: AsyncCurveClient,
    config: LoadConfig,
    session: int,
    start_at: float,
    out: LoadResult,
    progress: Any,
) -> None:
    rng = np.random.default_rng((config.seed, session))
    session_id = f"{config.prefix}-{config.seed}-{session}"
    bodies = [synthetic_frame(rng, i, config.detections) for i in range(config.frames)]
    period = config.sessions / config.rate if config.rate else 0.0
    for i, body in enumerate(bodies):
        scheduled = start_at + i * period
        if period:
            await asyncio.sleep(max(0.0, scheduled - time.perf_counter()))
        sent = time.perf_counter()
        try:
            await client.post_frame(session_id, body)
            status = "200"
        except ProblemError as exc:
            status = str(exc.status)
        except httpx.HTTPError as exc:
            status = type(exc).__name__
        done = time.perf_counter()
        out.latencies_ms.append((done - (scheduled if period else sent)) * 1e3)
        out.statuses[status] += 1
        with progress.get_lock():
            progress.value += 1
    with contextlib.suppress(ProblemError, httpx.HTTPError):  # the load is measured: tidy up
        await client.delete(session_id, missing_ok=True)


async def _run_process(config: LoadConfig, sessions: list[int], progress: Any) -> LoadResult:
    out = LoadResult()
    limits = httpx.Limits(max_connections=len(sessions), max_keepalive_connections=len(sessions))
    async with AsyncCurveClient(
        config.url,
        timeout=config.timeout_s,
        include_graph=config.include_graph,
        retry=RetryPolicy(attempts=config.retries + 1),
        connect_retries=0,  # a refused connection is a failure of the server under load
        limits=limits,
        seed=config.seed,
    ) as client:
        # Open loop: sessions start spread over one period, not all at the same instant.
        start = time.perf_counter() + 0.05
        stagger = (config.sessions / config.rate) / config.sessions if config.rate else 0.0
        out.started = time.time()
        await asyncio.gather(
            *(_session(client, config, s, start + s * stagger, out, progress) for s in sessions)
        )
        out.finished = time.time()
    return out


# The shared frame counter, handed to each client process once by the pool's initializer
# (a multiprocessing.Value cannot travel with the tasks themselves).
_progress: Any = None


def _init_worker(progress: Any) -> None:
    global _progress
    _progress = progress


def _pool_main(args: tuple[LoadConfig, list[int]]) -> dict[str, Any]:
    """One client process: its share of the sessions, merged results as plain data."""
    config, sessions = args
    result = asyncio.run(_run_process(config, sessions, _progress))
    return {**asdict(result), "statuses": dict(result.statuses)}


def process_cpu_seconds(pids: list[int]) -> float:
    """User + system CPU seconds of processes (and their waited-for children), from /proc."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        total += sum(int(v) for v in fields[11:15]) / ticks  # utime stime cutime cstime
    return total


def scrape_histogram(url: str, route: str = FRAMES_ROUTE) -> dict[str, float]:
    """Cumulative bucket counts (``le`` -> count), ``count`` and ``sum`` of the route's POSTs."""
    text = httpx.get(f"{url}/metrics", timeout=10).text
    out: dict[str, float] = {}
    for line in text.splitlines():
        if (
            not line.startswith("curve_http_request_duration_seconds")
            or f'route="{route}"' not in line
        ):
            continue
        if 'method="POST"' not in line or 'status="200"' not in line:
            continue
        name, value = line.rsplit(" ", 1)
        if name.startswith("curve_http_request_duration_seconds_bucket"):
            le = name.split('le="', 1)[1].split('"', 1)[0]
            out[le] = out.get(le, 0.0) + float(value)
        elif name.startswith("curve_http_request_duration_seconds_count"):
            out["count"] = out.get("count", 0.0) + float(value)
        elif name.startswith("curve_http_request_duration_seconds_sum"):
            out["sum"] = out.get("sum", 0.0) + float(value)
    return out


def histogram_quantile(before: dict[str, float], after: dict[str, float], q: float) -> float:
    """The upper bound (seconds) of the bucket holding quantile ``q`` of the requests between
    two scrapes (Prometheus' ``histogram_quantile`` without interpolation)."""
    bounds = sorted((float(k), k) for k in after if k not in ("count", "sum"))
    total = after.get("count", 0.0) - before.get("count", 0.0)
    if total <= 0:
        return float("nan")
    for bound, key in bounds:
        if after[key] - before.get(key, 0.0) >= q * total:
            return bound
    return float("inf")


def run(config: LoadConfig, server_pids: list[int] | None = None, quiet: bool = False) -> dict:
    """Run the load and return the summary (see the module docstring)."""
    before = scrape_histogram(config.url)
    cpu_before = process_cpu_seconds(server_pids) if server_pids else None
    sessions = list(range(config.sessions))
    shares = [sessions[k :: config.processes] for k in range(config.processes)]
    shares = [s for s in shares if s]
    total = config.sessions * config.frames
    ctx = mp.get_context("spawn")  # a clean interpreter per client process
    progress = ctx.Value("i", 0)
    wall_start = time.perf_counter()
    with ctx.Pool(len(shares), initializer=_init_worker, initargs=(progress,)) as pool:
        pending = pool.map_async(_pool_main, [(config, share) for share in shares])
        while not pending.ready():
            pending.wait(0.5)
            if not quiet:
                elapsed = time.perf_counter() - wall_start
                sys.stderr.write(f"\r  {progress.value}/{total} frames, {elapsed:.1f} s")
                sys.stderr.flush()
        parts = pending.get()
    wall = time.perf_counter() - wall_start
    if not quiet:
        sys.stderr.write("\n")
    after = scrape_histogram(config.url)
    latencies = np.array([v for p in parts for v in p["latencies_ms"]])
    statuses: Counter[str] = Counter()
    for p in parts:
        statuses.update(p["statuses"])
    span = max(p["finished"] for p in parts) - min(p["started"] for p in parts)
    ok = statuses.get("200", 0)
    server_count = after.get("count", 0.0) - before.get("count", 0.0)
    summary: dict[str, Any] = {
        "config": asdict(config),
        "frames": int(latencies.size),
        "ok": ok,
        "errors": {k: v for k, v in sorted(statuses.items()) if k != "200"},
        "seconds": round(span, 3),
        "wall_seconds": round(wall, 3),
        "throughput_fps": round(ok / span, 1) if span > 0 else float("nan"),
        "latency_ms": {
            name: round(float(np.percentile(latencies, q)), 2) if latencies.size else float("nan")
            for name, q in (("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))
        },
        "server": {
            "frames": int(server_count),
            "mean_ms": round((after.get("sum", 0) - before.get("sum", 0)) / server_count * 1e3, 3)
            if server_count
            else float("nan"),
            "p50_ms_le": histogram_quantile(before, after, 0.5) * 1e3,
            "p99_ms_le": histogram_quantile(before, after, 0.99) * 1e3,
        },
    }
    if server_pids and cpu_before is not None:
        cpu = process_cpu_seconds(server_pids) - cpu_before
        summary["server"]["cpu_seconds"] = round(cpu, 3)
        summary["server"]["cpu_ms_per_frame"] = round(cpu / ok * 1e3, 3) if ok else float("nan")
    return summary


def report_lines(summary: dict[str, Any]) -> list[str]:
    """The human-readable summary."""
    c, lat, srv = summary["config"], summary["latency_ms"], summary["server"]
    mode = f"open loop at {c['rate']:g} frames/s" if c["rate"] else "closed loop"
    lines = [
        f"# {c['sessions']} sessions x {c['frames']} frames, {c['detections']} detections, "
        f"{mode}, {c['processes']} client processes -> {c['url']}",
        f"throughput {summary['throughput_fps']} frames/s ({summary['ok']} ok in "
        f"{summary['seconds']} s)",
        f"latency ms p50 {lat['p50']}  p90 {lat['p90']}  p99 {lat['p99']}  max {lat['max']}",
        f"errors {summary['errors'] or 'none'}",
        f"server: {srv['frames']} frames, mean {srv['mean_ms']} ms, "
        f"p50 <= {srv['p50_ms_le']:g} ms, p99 <= {srv['p99_ms_le']:g} ms",
    ]
    if "cpu_ms_per_frame" in srv:
        lines.append(f"server CPU {srv['cpu_seconds']} s, {srv['cpu_ms_per_frame']} ms per frame")
    return lines
