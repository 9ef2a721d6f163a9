"""Scaling: one worker vs two over Redis, Redis's cost per frame, and the capacity model.

    python -m curve_client.scaling_bench --out BENCHMARKS.md [--json FILE] [--quick]

In one run, on loopback, each server started on a free port and stopped by its PID:

- a real ``redis-server`` (the Debian package, installed with ``apt-get`` if missing) twice: one
  with no persistence, one with ``--appendonly yes --appendfsync always`` (what
  ``docker-compose.yml`` runs);
- closed-loop ``curve loadtest`` (the payloads of ``make bench``) against ``curve serve`` with
  (a) one worker and the in-process store, (b) one worker over Redis, (c) ``CURVE_WORKERS=2``
  over Redis, each Redis row with both servers. Server CPU is the user + system time of the
  ``curve serve`` process and every descendant (its workers) over the run, from ``/proc``;
  Redis's own CPU, commands, network bytes and append-only-file growth are ``INFO`` deltas over
  the same span, per answered frame;
- the memory of S sessions with full windows (T frames each, posted through ``curve serve``):
  ``INFO memory`` ``used_memory`` growth per session, and ``MEMORY USAGE`` of one session's keys
  and of the structures all sessions share;
- the capacity model (:func:`capacity`) for 10,000 vehicles at 10 frames/s, computed from those
  figures.

The figures replace the section between the ``scale`` markers of ``--out`` (appended at the end
when the markers are absent); the rest of the file is kept.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import redis

from curve_client.benchmark import ROOT, machine, publish, server
from curve_client.loadtest import LoadConfig, process_cpu_seconds, run
from curve_client.processes import free_port, running
from curve_client.worktree import worktree
from curve_core.checkpoint import read_checkpoint_json
from curve_core.frame_json import synthetic_frame

START, END = "<!-- scale:start -->", "<!-- scale:end -->"
CHECKPOINT = ROOT / "weights" / "curve-v2"
# Where Debian puts daemons, in case PATH lacks them.
SEARCH_PATH = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin"])
# The commands that are one round trip each from the service (service/store/redis.py): the
# read of a frame's window (HMGET), the read of a whole session (HGETALL, the graph endpoint),
# a script (the append, a new session's admission) and a delete (UNLINK, pipelined with its
# index entry's ZREM). None of them runs inside a script, so each count is the client's. Its
# other commands (SCAN at a /metrics scrape, PING at a readiness probe, HELLO on a new
# connection, a ZADD every half TTL of a session) are not per frame.
ROUND_TRIP_COMMANDS = ("hmget", "hgetall", "evalsha", "eval", "unlink")
# What the store before the one-key layout sent: every operation as one script. A --baseline
# row of such a commit counts its round trips by these.
SCRIPT_ONLY_COMMANDS = ("evalsha", "eval")
# Commands this benchmark itself sends between two snapshots (not the service's work).
OWN_COMMANDS = ("info",)
GIB = 2**30
SPREAD_SESSIONS = 600  # sessions whose keys the Cluster row counts on each master

# The rows: name -> (label, session store, workers, append-only file).
ROWS = {
    "memory": ("(a) 1 worker", "in-process", 1, False),
    "redis": ("(b) 1 worker", "Redis, no persistence", 1, False),
    "redis_aof": ("(b) 1 worker", "Redis, AOF `appendfsync always`", 1, True),
    "redis_2w": ("(c) `CURVE_WORKERS=2`", "Redis, no persistence", 2, False),
    "redis_2w_aof": ("(c) `CURVE_WORKERS=2`", "Redis, AOF `appendfsync always`", 2, True),
}
# The row the capacity model reads (the deployed configuration: two workers, AOF always) and
# the row whose command mix is tabulated (one worker, no persistence).
MODEL_ROW, OPS_ROW = "redis_2w_aof", "redis"


def _say(line: str) -> None:
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


# ---------------------------------------------------------------------------- Redis
def redis_binary() -> str:
    """The ``redis-server`` executable; ``apt-get install -y redis-server`` first if missing."""
    path = shutil.which("redis-server", path=SEARCH_PATH)
    if path is not None:
        return path
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for args in (["install", "-y", "redis-server"], ["update"], ["install", "-y", "redis-server"]):
        try:
            done = subprocess.run(["apt-get", *args], capture_output=True, text=True, env=env)
        except OSError as exc:
            raise SystemExit(f"redis-server is missing and apt-get cannot run: {exc}") from exc
        if done.returncode == 0 and (path := shutil.which("redis-server", path=SEARCH_PATH)):
            return path
    raise SystemExit(
        "redis-server is not installed and `apt-get install -y redis-server` failed (no root or "
        f"no network?): {done.stderr[-500:]}"
    )


@contextmanager
def redis_server(binary: str, *, aof: bool) -> Iterator[tuple[str, redis.Redis]]:
    """A ``redis-server`` on a free loopback port; yield its URL and a client; stop it by PID.

    ``aof``: ``--appendonly yes --appendfsync always`` (every write on disk before its reply),
    in a temporary directory removed afterwards; otherwise no persistence at all.
    """
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="curve-redis-") as data:
        options = {"bind": "127.0.0.1", "port": str(port), "save": "", "dir": data,
                   "daemonize": "no", "protected-mode": "yes", "maxmemory-policy": "noeviction",
                   "appendonly": "yes" if aof else "no"}  # fmt: skip
        if aof:
            options["appendfsync"] = "always"
        command = [binary, *(arg for k, v in options.items() for arg in (f"--{k}", v))]
        url = f"redis://127.0.0.1:{port}/0"
        client = redis.Redis.from_url(url)
        try:
            with running(
                command,
                lambda: _pings(client),
                what="redis-server",
                timeout_s=10,
                every_s=0.05,
                grace_s=20,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            ):
                yield url, client
        finally:
            client.close()


def _pings(client: redis.Redis) -> bool:
    try:
        return bool(client.ping())
    except redis.ConnectionError:
        return False


@contextmanager
def redis_cluster(
    binary: str, masters: int = 3
) -> Iterator[tuple[str, list[redis.Redis], list[redis.Redis]]]:
    """A Redis Cluster on loopback: ``masters`` masters with one replica each (no persistence,
    ``volatile-lru``), made by ``redis-cli --cluster create``; yield its
    ``redis+cluster://`` URL and a client of each master and of each replica; stop every node by
    its PID."""
    cli = shutil.which("redis-cli", path=SEARCH_PATH)
    if cli is None:
        raise SystemExit("redis-cli is missing (Debian's redis-tools, installed with redis-server)")
    nodes = [(free_port(), free_port()) for _ in range(2 * masters)]  # port, cluster bus port
    clients = [redis.Redis(host="127.0.0.1", port=port) for port, _ in nodes]
    with tempfile.TemporaryDirectory(prefix="curve-cluster-") as data, ExitStack() as stack:
        for (port, bus), client in zip(nodes, clients, strict=True):
            folder = Path(data) / str(port)
            folder.mkdir()
            options = {"bind": "127.0.0.1", "port": str(port), "cluster-enabled": "yes",
                       "cluster-port": str(bus), "cluster-config-file": "nodes.conf",
                       "dir": str(folder), "save": "", "appendonly": "no", "daemonize": "no",
                       "maxmemory-policy": "volatile-lru"}  # fmt: skip
            command = [binary, *(arg for k, v in options.items() for arg in (f"--{k}", v))]
            stack.enter_context(
                running(command, lambda c=client: _pings(c), what="redis-server", timeout_s=10,
                        every_s=0.05, grace_s=20, stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL)
            )  # fmt: skip
        addresses = [f"127.0.0.1:{port}" for port, _ in nodes]
        subprocess.run(
            [cli, "--cluster", "create", *addresses, "--cluster-replicas", "1", "--cluster-yes"],
            capture_output=True, text=True, check=True, timeout=60,
        )  # fmt: skip
        deadline = time.monotonic() + 30
        while not all(_cluster_ready(c) for c in clients):
            if time.monotonic() > deadline:
                raise RuntimeError("the Redis Cluster was not ready within 30 s")
            time.sleep(0.1)
        roles = [c.info("replication")["role"] for c in clients]
        yield (
            f"redis+cluster://{addresses[0]}",
            [c for c, role in zip(clients, roles, strict=True) if role == "master"],
            [c for c, role in zip(clients, roles, strict=True) if role != "master"],
        )
        for client in clients:
            client.close()


def _cluster_ready(client: redis.Redis) -> bool:
    """All 16384 slots served, and a replica's link to its master up."""
    try:
        info, replication = client.cluster("info"), client.info("replication")
    except redis.RedisError:
        return False
    link = replication["role"] == "master" or replication.get("master_link_status") == "up"
    return info.get("cluster_state") == "ok" and int(info["cluster_slots_ok"]) == 16384 and link


def cluster_row(
    load: LoadConfig, url: str, masters: list[redis.Redis], replicas: list[redis.Redis]
) -> dict[str, Any]:
    """One ``curve serve`` over the Cluster (every frame confirmed by its master's replica,
    ``CURVE_SESSION_STORE_REPLICAS=1``) under the closed loop: the masters' summed deltas, the
    replicas' CPU and each master's share of the sessions."""
    for master in masters:
        master.flushall()
    env = {"CURVE_SESSION_STORE": url, "CURVE_SESSION_STORE_REPLICAS": "1"}
    with server("service", **env) as (service_url, pid):
        pids = server_pids(pid, 1)
        run(replace(load, url=service_url, frames=3, prefix="warm"), quiet=True)
        wait_idle(pids)
        before = [redis_snapshot(c) for c in masters + replicas]
        summary = run(replace(load, url=service_url), server_pids=pids, quiet=True)
        after = [redis_snapshot(c) for c in masters + replicas]
        # the spread: first frames of SPREAD_SESSIONS sessions, kept, counted on each master
        asyncio.run(_post_windows(service_url, SPREAD_SESSIONS, 1, load.detections, "spread"))
    frames = summary["ok"]
    per = [redis_per_frame(b, a, frames) for b, a in zip(before, after, strict=True)]
    on_masters = per[: len(masters)]
    keys = [sum(1 for _ in c.scan_iter(match="curve:*{*/spread-*", count=1000)) for c in masters]
    summed = ("cpu_ms", "main_thread_cpu_ms", "command_ms", "round_trips", "commands",
              "net_in_bytes", "net_out_bytes")  # fmt: skip
    summary["redis"] = {
        **{k: round(sum(m[k] for m in on_masters), 4) for k in summed},
        "replica_cpu_ms": round(sum(r["cpu_ms"] for r in per[len(masters) :]), 4),
        "master_thread_ms": [m["main_thread_cpu_ms"] for m in on_masters],
        "sessions_per_master": keys,
    }
    summary["server"]["pids"] = len(pids)
    return summary


def redis_snapshot(client: redis.Redis) -> dict[str, Any]:
    """The ``INFO`` counters a delta is taken of."""
    cpu, stats = client.info("cpu"), client.info("stats")
    persistence = client.info("persistence")
    commandstats = client.info("commandstats")
    calls = {name.removeprefix("cmdstat_"): int(v["calls"]) for name, v in commandstats.items()}
    # Redis's own time in the commands (their execution, not the event loop, the sockets or
    # the cluster bus): what grows with the frame rate when fixed costs are amortised.
    usec = sum(int(v["usec"]) for n, v in commandstats.items() if n != "cmdstat_info")
    return {
        "cpu_s": cpu["used_cpu_user"] + cpu["used_cpu_sys"],
        "main_thread_cpu_s": cpu.get("used_cpu_user_main_thread", cpu["used_cpu_user"])
        + cpu.get("used_cpu_sys_main_thread", cpu["used_cpu_sys"]),
        "net_in": int(stats["total_net_input_bytes"]),
        "net_out": int(stats["total_net_output_bytes"]),
        "aof_bytes": int(persistence.get("aof_current_size") or 0),
        "calls": calls,
        "usec": usec,
    }


def redis_per_frame(
    before: dict[str, Any],
    after: dict[str, Any],
    frames: int,
    round_trip_commands: tuple[str, ...] = ROUND_TRIP_COMMANDS,
) -> dict[str, Any]:
    """What Redis did per answered frame between two :func:`redis_snapshot` (scripts' inner
    commands count as commands, each of ``round_trip_commands`` as one round trip)."""
    names = set(before["calls"]) | set(after["calls"])
    calls = {n: after["calls"].get(n, 0) - before["calls"].get(n, 0) for n in names}
    calls = {n: c for n, c in calls.items() if c > 0 and n not in OWN_COMMANDS}
    per = 1.0 / frames if frames else float("nan")
    return {
        "cpu_ms": round((after["cpu_s"] - before["cpu_s"]) * 1e3 * per, 4),
        "main_thread_cpu_ms": round(
            (after["main_thread_cpu_s"] - before["main_thread_cpu_s"]) * 1e3 * per, 4
        ),
        "round_trips": round(sum(calls.get(n, 0) for n in round_trip_commands) * per, 3),
        "commands": round(sum(calls.values()) * per, 3),
        "net_in_bytes": round((after["net_in"] - before["net_in"]) * per, 1),
        "net_out_bytes": round((after["net_out"] - before["net_out"]) * per, 1),
        "aof_bytes": round((after["aof_bytes"] - before["aof_bytes"]) * per, 1),
        "command_ms": round((after.get("usec", 0) - before.get("usec", 0)) / 1e3 * per, 4),
        "calls": {n: round(c * per, 3) for n, c in sorted(calls.items(), key=lambda kv: -kv[1])},
    }


def expected_round_trips(frames: int) -> float:
    """Round trips per frame of a closed-loop run of ``frames`` frames a session: the get and the
    append of every frame, the admission of each session's first frame and the delete at its
    end."""
    return 2 + 2 / frames


# ---------------------------------------------------------------------------- processes
def descendants(pid: int) -> list[int]:
    """Every live descendant of ``pid`` (the workers of ``curve serve``), from the parent PID
    field of ``/proc/*/stat``."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):  # exited meanwhile
            continue
        children.setdefault(ppid, []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _is_worker(pid: int) -> bool:
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def server_pids(pid: int, workers: int, timeout_s: float = 120.0) -> list[int]:
    """``pid`` and its descendants, once ``workers`` worker processes exist (1: no children)."""
    deadline = time.monotonic() + timeout_s
    while workers > 1 and sum(map(_is_worker, descendants(pid))) < workers:
        if time.monotonic() > deadline:
            raise RuntimeError(f"curve serve (pid {pid}) has not started {workers} workers")
        time.sleep(0.2)
    return [pid, *descendants(pid)]


def wait_idle(pids: list[int], timeout_s: float = 90.0, busy_s: float = 0.05) -> None:
    """Wait until ``pids`` use under ``busy_s`` of CPU in half a second (every worker has
    loaded its model: one still loading is busy)."""
    deadline = time.monotonic() + timeout_s
    last = process_cpu_seconds(pids)
    while time.monotonic() < deadline:
        time.sleep(0.5)
        now = process_cpu_seconds(pids)
        if now - last < busy_s:
            return
        last = now


# ---------------------------------------------------------------------------- measurements
def closed_loop_row(
    load: LoadConfig,
    workers: int,
    redis_url: str | None,
    client: redis.Redis | None,
    root: Path = ROOT,
    round_trip_commands: tuple[str, ...] = ROUND_TRIP_COMMANDS,
) -> dict[str, Any]:
    """One ``curve serve`` of the checkout at ``root``, warmed up, under the closed loop;
    Redis's deltas over the run."""
    env = {"CURVE_WORKERS": str(workers)}
    if redis_url is not None:
        env["CURVE_SESSION_STORE"] = redis_url
    if client is not None:
        client.flushall()
    with server("service", root, **env) as (url, pid):
        pids = server_pids(pid, workers)
        run(replace(load, url=url, frames=3, prefix="warm"), quiet=True)  # first requests warm up
        wait_idle(pids)
        before = redis_snapshot(client) if client is not None else None
        summary = run(replace(load, url=url), server_pids=pids, quiet=True)
        if client is not None and before is not None:
            summary["redis"] = redis_per_frame(
                before, redis_snapshot(client), summary["ok"], round_trip_commands
            )
    summary["server"]["pids"] = len(pids)
    return summary


async def _post(client: httpx.AsyncClient, path: str, body: Any, statuses: Counter[str]) -> None:
    """POST one frame; after a transport error, the same frame again (twice at most): 200, or a
    409 ``frame-out-of-order`` naming it, both mean it is stored. Every outcome is counted."""
    for _ in range(3):
        try:
            response = await client.post(path, json=body, params={"include_graph": "false"})
        except httpx.TransportError as exc:
            statuses[type(exc).__name__] += 1
            continue
        statuses[str(response.status_code)] += 1
        return


async def _post_windows(
    url: str, sessions: int, frames: int, detections: int, prefix: str, concurrency: int = 32
) -> Counter[str]:
    """Post ``frames`` frames, in order, to each of ``sessions`` sessions (kept, not deleted)."""
    statuses: Counter[str] = Counter()
    todo = iter(range(sessions))  # shared by the tasks: each session is posted by one of them
    # Idle connections dropped well before the server's keep-alive (5 s) closes them, so none
    # is reused at the moment the server closes it.
    limits = httpx.Limits(
        max_connections=concurrency, max_keepalive_connections=concurrency, keepalive_expiry=2.0
    )
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as client:

        async def poster() -> None:
            for s in todo:
                rng = np.random.default_rng((1, s))
                for i in range(frames):
                    body = synthetic_frame(rng, i, detections)
                    await _post(client, f"/v1/sessions/{prefix}-{s}/frames", body, statuses)
                if (s + 1) % 500 == 0:
                    _say(f"  {s + 1}/{sessions} sessions")

        await asyncio.gather(*(poster() for _ in range(concurrency)))
    return statuses


def _mean(values: list[int]) -> int:
    return round(float(np.mean(values))) if values else 0


def session_memory(
    client: redis.Redis,
    redis_url: str,
    sessions: int,
    detections: int,
    samples: int = 20,
    root: Path = ROOT,
) -> dict[str, Any]:
    """Redis's memory of ``sessions`` sessions with full windows, posted through the service of
    the checkout at ``root``.

    A session is one hash, ``curve:<sha256>:v<layout>:{<tenant>/<session>}`` (its frames a ring
    of ``r<i>`` records and ``e<i>`` embeddings); its tenant's index is ``...:t:{<tenant>}``.
    ``used_memory`` growth is what any layout is measured by; the per-key figures are this
    layout's (zero for another one)."""
    window = int(read_checkpoint_json(CHECKPOINT)["config"]["window"])
    client.flushall()
    env = {"CURVE_SESSION_STORE": redis_url, "CURVE_SESSION_TTL_S": "86400"}
    if root != ROOT:  # a store before the Redis capacity moved to maxmemory bounded sessions
        env |= {"CURVE_MAX_SESSIONS": str(max(sessions, 10_000)), "CURVE_MAX_SESSION_BYTES": "0"}
    with server("service", root, **env) as (url, _):
        asyncio.run(_post_windows(url, 1, window, detections, "warm"))  # scripts loaded
        httpx.delete(f"{url}/v1/sessions/warm-0", timeout=10).raise_for_status()
        before = int(client.info("memory")["used_memory"])
        statuses = asyncio.run(_post_windows(url, sessions, window, detections, "mem"))
        after = int(client.info("memory")["used_memory"])
    growth = {
        "sessions": sessions,
        "statuses": dict(statuses),
        "used_memory_growth_mb": round((after - before) / 2**20, 2),
        "bytes_per_session": round((after - before) / sessions),
    }
    if root != ROOT:  # another commit's layout: its keys are not read here
        return growth
    # any checkpoint's namespace: the served one is the server's default
    keys = [k.decode() for k in client.scan_iter(match="curve:*{*/mem-*", count=1000)]
    sampled = keys[:samples]
    session_b = [client.memory_usage(k, samples=0) or 0 for k in sampled]
    kept = [int(client.hget(k, "n") or 0) for k in sampled]
    record_b = [len(client.hget(k, "r0") or b"") for k in sampled]
    embedding_b = [len(client.hget(k, "e0") or b"") for k in sampled]
    indexes = [k.decode() for k in client.scan_iter(match="curve:*:t:{*", count=1000)]
    index_b = sum(client.memory_usage(k, samples=0) or 0 for k in indexes)
    stored = len(keys)
    return {
        **growth,
        "stored": stored,
        "frames_per_session": window,
        "detections_per_frame": detections,
        "session_key_bytes": _mean(session_b),
        "record_bytes": _mean(record_b),
        "embedding_bytes": _mean(embedding_b),
        "ring_frames": min(min(kept), window) if kept else 0,
        "index_bytes_per_session": round(index_b / max(stored, 1)),
    }


# ---------------------------------------------------------------------------- the model
@dataclass(frozen=True)
class Target:
    """The fleet the capacity model sizes, and the planning margins."""

    vehicles: int = 10_000
    frames_per_vehicle_s: float = 10.0  # each vehicle's frame rate
    replica_cores: int = 2  # a replica: one 2-core machine running CURVE_WORKERS=2
    utilisation: float = 0.7  # planned busy share of a core, and of Redis's one command thread
    memory_headroom: float = 2.0  # x used_memory: allocator fragmentation, the AOF rewrite's fork
    redis_instance_gib: float = 8.0  # memory one Redis instance may fill


@dataclass(frozen=True)
class Measured:
    """The figures the model reads, per answered frame unless said otherwise."""

    replica_fps: float  # closed-loop frames/s of 2 workers over Redis on this 2-core machine
    worker_cpu_ms: float  # server CPU (parent + workers)
    redis_cpu_ms: float  # Redis CPU, every thread
    redis_main_thread_ms: float  # Redis CPU of its command thread
    round_trips: float  # script calls
    commands: float  # commands Redis ran, the scripts' own included
    net_in_bytes: float
    net_out_bytes: float
    aof_bytes: float  # append-only file growth
    session_bytes: float  # Redis used_memory of one session with a full window


def _ceil(x: float) -> int:
    """``math.ceil`` that does not round 10.000000000000002 (a float quotient of 7 / 0.7) up."""
    return math.ceil(x - 1e-9)


def capacity(m: Measured, t: Target) -> dict[str, float]:
    """Replicas and Redis for ``t`` from the measured figures ``m`` (the rules are in the
    section :func:`markdown` writes)."""
    fps = t.vehicles * t.frames_per_vehicle_s
    replica_cpu_fps = t.replica_cores * t.utilisation * 1e3 / m.worker_cpu_ms
    memory = t.vehicles * m.session_bytes * t.memory_headroom
    redis_cores = fps * m.redis_cpu_ms / 1e3
    redis_thread = fps * m.redis_main_thread_ms / 1e3  # share of one core
    single_fps = t.utilisation * 1e3 / m.redis_main_thread_ms
    shards_cpu = _ceil(redis_thread / t.utilisation)
    shards_memory = _ceil(memory / (t.redis_instance_gib * GIB))
    return {
        "frames_s": fps,
        "replica_cpu_fps": replica_cpu_fps,
        "replicas_cpu": _ceil(fps / replica_cpu_fps),
        "vehicles_per_replica_cpu": replica_cpu_fps / t.frames_per_vehicle_s,
        "replicas_measured": _ceil(fps / m.replica_fps),
        "vehicles_per_replica_measured": m.replica_fps / t.frames_per_vehicle_s,
        "redis_memory_gib": memory / GIB,
        "redis_round_trips_s": fps * m.round_trips,
        "redis_commands_s": fps * m.commands,
        "redis_cores": redis_cores,
        "redis_thread": redis_thread,
        "redis_in_gbit_s": fps * m.net_in_bytes * 8 / 1e9,
        "redis_out_gbit_s": fps * m.net_out_bytes * 8 / 1e9,
        "aof_mb_s": fps * m.aof_bytes / 1e6,
        "single_redis_fps": single_fps,
        "single_redis_vehicles": single_fps / t.frames_per_vehicle_s,
        "shards_cpu": shards_cpu,
        "shards_memory": shards_memory,
        "shards": max(1, shards_cpu, shards_memory),
    }


def cluster_capacity(results: dict[str, Any], t: Target) -> dict[str, float]:
    """Masters (shards) and replicas for ``t`` from the Cluster row: its masters' command-thread
    CPU per frame, scaled by the busiest master's share of the sessions over the mean share."""
    r = results["cluster"]["redis"]
    fps = t.vehicles * t.frames_per_vehicle_s
    share = r["sessions_per_master"]
    imbalance = max(share) / (sum(share) / len(share)) if sum(share) else float("nan")
    thread = fps * r["main_thread_cpu_ms"] / 1e3 * imbalance
    shards = max(1, _ceil(thread / t.utilisation))
    return {
        "imbalance": imbalance,
        "master_threads": thread,
        "shards": shards,
        "replica_cores_each": fps * r["replica_cpu_ms"] / 1e3 / shards,
    }


def _cluster_lines(results: dict[str, Any], t: Target) -> list[str]:
    if "cluster" not in results:
        return []
    row, c = results["cluster"], cluster_capacity(results, t)
    r, spread = row["redis"], row["redis"]["sessions_per_master"]
    fps = t.vehicles * t.frames_per_vehicle_s
    return [
        f"On a Redis Cluster (3 masters, a replica each, `CURVE_SESSION_STORE_REPLICAS=1`: "
        f"every frame confirmed by its replica; row (b)'s load, one worker): "
        f"{row['throughput_fps']} frames/s, {r['main_thread_cpu_ms']} ms of the masters' "
        f"command threads and {r['replica_cpu_ms']} ms of the replicas' CPU per frame, "
        f"{r['round_trips']} round trips, {r['commands']} commands, {r['net_out_bytes']:.0f} "
        f"bytes sent back; {SPREAD_SESSIONS} sessions spread over the masters as "
        f"{', '.join(map(str, spread))} (busiest {c['imbalance']:.2f}x the mean).",
        "",
        "| quantity | rule | value |",
        "|---|---|---|",
        f"| **masters (shards)** | {fps:,.0f} x {r['main_thread_cpu_ms']} ms x "
        f"{c['imbalance']:.2f} spread / {t.utilisation:g} of a command thread | "
        f"**{c['shards']}** (target <= 8) |",
        f"| replicas | one a master; each needs {c['replica_cores_each']:.2f} cores "
        f"({fps:,.0f} x {r['replica_cpu_ms']} ms / {c['shards']}) | {c['shards']} |",
        *(
            [
                f"| masters by Redis's command time alone (`commandstats` usec; a lower bound, "
                f"the event loop and sockets left out) | {fps:,.0f} x {r['command_ms']} ms x "
                f"{c['imbalance']:.2f} / {t.utilisation:g} | "
                f"{_ceil(fps * r['command_ms'] / 1e3 * c['imbalance'] / t.utilisation)} |"
            ]
            if "command_ms" in r
            else []
        ),
        "",
    ]


def measured(results: dict[str, Any]) -> Measured:
    """The model's inputs: :data:`MODEL_ROW`, the command mix of :data:`OPS_ROW`, the memory."""
    row, ops = results["rows"][MODEL_ROW], results["rows"][OPS_ROW]["redis"]
    return Measured(
        replica_fps=row["throughput_fps"],
        worker_cpu_ms=row["server"]["cpu_ms_per_frame"],
        redis_cpu_ms=row["redis"]["cpu_ms"],
        redis_main_thread_ms=row["redis"]["main_thread_cpu_ms"],
        round_trips=ops["round_trips"],
        commands=ops["commands"],
        net_in_bytes=ops["net_in_bytes"],
        net_out_bytes=ops["net_out_bytes"],
        aof_bytes=row["redis"]["aof_bytes"],
        session_bytes=results["memory"]["bytes_per_session"],
    )


# ---------------------------------------------------------------------------- the section
def _row(name: str, s: dict[str, Any]) -> str:
    label, store, _, _ = ROWS[name]
    lat, r = s["latency_ms"], s.get("redis")
    errors = sum(s["errors"].values()) if s["errors"] else 0
    redis_cells = f"{r['cpu_ms']} | {r['round_trips']}" if r else "- | -"
    return (
        f"| {label} | {store} | {s['throughput_fps']} | {s['server']['cpu_ms_per_frame']} | "
        f"{redis_cells} | {lat['p50']} | {lat['p99']} | {errors} |"
    )


def _statuses(statuses: dict[str, int]) -> str:
    return ", ".join(f"{n:,} x {code}" for code, n in sorted(statuses.items()))


# Issue 20's targets for a frame's Redis work, and for a session's memory.
TARGETS = {"round_trips": 2, "commands": 8, "net_out_bytes": 3072, "cpu_ms": 0.05, "kb": 12}


def _before_after(results: dict[str, Any]) -> list[str]:
    """The table of row (b) and its memory run, the ``--baseline`` commit's against this one's."""
    base = results.get("baseline")
    if base is None:
        return []
    before, after = base["row"]["redis"], results["rows"][OPS_ROW]["redis"]
    kb = [m["bytes_per_session"] / 1024 for m in (base["memory"], results["memory"])]

    def met(value: float, target: float) -> str:
        return "yes" if value <= target else "no"

    t = TARGETS
    # The admission and the delete of each session, spread over its frames, are not per frame.
    once = expected_round_trips(results["load"]["frames"]) - 2
    steady = [before["round_trips"] - once, after["round_trips"] - once]
    rows = [
        ("Redis round trips (with each session's admission and delete)", "round_trips", "-"),
        ("Redis commands executed", "commands", f"<= {t['commands']}"),
        ("bytes sent back", "net_out_bytes", f"<= {t['net_out_bytes']:,}"),
        ("Redis CPU, ms", "cpu_ms", f"<= {t['cpu_ms']}"),
    ]
    lines = [
        f"Before and after, in this run: row (b) (1 worker, Redis without persistence) and the "
        f"memory run, served by commit `{base['commit'][:12]}` (before) and by this checkout "
        f"(after).",
        "",
        "| per frame | before | after | target | met |",
        "|---|---|---|---|---|",
        f"| Redis round trips, steady state | {steady[0]:.2f} | {steady[1]:.2f} | "
        f"<= {t['round_trips']} | {met(round(steady[1], 2), t['round_trips'])} |",
        *(
            f"| {label} | {before[key]:g} | {after[key]:g} | {target} | "
            + (f"{met(after[key], t[key])} |" if target != "-" else "- |")
            for label, key, target in rows
        ),
        f"| **per session** (`used_memory` growth) | {kb[0]:.1f} KB | {kb[1]:.1f} KB | "
        f"<= {t['kb']} KB | {met(kb[1], t['kb'])} |",
        "",
    ]
    mem = results["memory"]
    cpu = (after["cpu_ms"], before["cpu_ms"])
    why = (
        f"; Redis's own command time (`commandstats` usec) is {after['command_ms']} ms of it, "
        "the rest its event loop and the sockets of a frame's two round trips at "
        f"{results['rows'][OPS_ROW]['throughput_fps']} frames/s, which a busier server shares "
        "over more requests per wake-up"
        if "command_ms" in after
        else ""
    )
    lines += [
        f"- Redis CPU per frame fell {1 - cpu[0] / cpu[1]:.0%}, from {cpu[1]} to {cpu[0]} ms{why}.",
        f"- A session's hash holds {mem['ring_frames']} records of about "
        f"{mem['record_bytes']:,} B (nodes and edges) and {mem['embedding_bytes']} B "
        f"embeddings, {mem['ring_frames'] * (mem['record_bytes'] + mem['embedding_bytes']):,} B "
        "of frame data before Redis's per-field overhead: the per-session target needs a "
        "smaller record, which no key layout gives.",
        "",
    ]
    return lines


def markdown(results: dict[str, Any], command: str) -> str:
    """The section between the markers, every figure from ``results``."""
    rows, load, mem = results["rows"], results["load"], results["memory"]
    t, m = Target(**results["target"]), measured(results)
    c = capacity(m, t)
    ops = rows[OPS_ROW]["redis"]
    fps = {k: v["throughput_fps"] for k, v in rows.items()}
    mix = ", ".join(f"{n.upper()} {v:g}" for n, v in ops["calls"].items())
    expected = expected_round_trips(load["frames"])
    vehicles, rate = f"{t.vehicles:,}", f"{t.frames_per_vehicle_s:g}"
    lines = [
        START,
        "## Scaling: workers, Redis and the capacity model",
        "",
        f"Measured by `{command}` on {results['machine']}, Redis {results['redis_version']} on "
        f"loopback on the same machine, {results['date']}.",
        "",
        f"Closed loop: {load['sessions']} sessions x {load['frames']} frames, "
        f"{load['detections']} detections each, `include_graph=false`, {load['processes']} "
        "client processes (`curve loadtest`), against `curve serve`. Server CPU is the user + "
        "system time of the `curve serve` process and its worker processes over the run; Redis "
        "CPU is `INFO cpu` (`used_cpu_user` + `used_cpu_sys`) over the run; both per answered "
        "frame. A round trip is one command the service sends: the read of a frame's window "
        "(`HMGET`; `HGETALL` for the graph endpoint), a script (`EVALSHA`: the append, a new "
        "session's admission) or a delete (`UNLINK`).",
        "",
        "| workers | session store | frames/s | server CPU ms/frame | Redis CPU ms/frame | "
        "Redis round trips/frame | p50 ms | p99 ms | errors |",
        "|---|---|---|---|---|---|---|---|---|",
        *(_row(name, rows[name]) for name in ROWS),
        "",
        f"- 2 workers vs 1 over Redis: throughput {fps['redis_2w'] / fps['redis']:.2f}x (no "
        f"persistence), {fps['redis_2w_aof'] / fps['redis_aof']:.2f}x (AOF always); one worker "
        f"over Redis vs in-process: {fps['redis'] / fps['memory']:.2f}x. Server and client "
        "share the 2 cores here, so two workers cannot double the rate.",
        f"- Redis per frame (row (b), no persistence): {ops['round_trips']} round trips "
        f"(expected {expected:.2f}: the get and the append of every frame, plus an admission "
        f"and a delete per session of {load['frames']} frames; 2 in steady state, target <= 2), "
        f"{ops['commands']} commands executed ({mix}), {ops['net_in_bytes']:.0f} bytes in and "
        f"{ops['net_out_bytes']:.0f} bytes out (a frame reads the window's embeddings, not "
        "its graphs), "
        f"{ops['cpu_ms']} ms of Redis CPU.",
        f"- With `appendfsync always` (row (c)): {rows[MODEL_ROW]['redis']['aof_bytes']:.0f} "
        f"bytes of append-only file per frame, {rows[MODEL_ROW]['redis']['cpu_ms']} ms of Redis "
        f"CPU per frame ({rows[MODEL_ROW]['redis']['main_thread_cpu_ms']} ms on its command "
        "thread).",
        f"- Memory: {mem['sessions']:,} sessions with full windows ({mem['frames_per_session']} "
        f"frames of {mem['detections_per_frame']} detections, posted through `curve serve`; "
        f"{mem['stored']:,} stored, answers {_statuses(mem['statuses'])}): `used_memory` grew "
        f"{mem['used_memory_growth_mb']} MB, **{mem['bytes_per_session'] / 1024:.1f} KB a "
        f"session**. `MEMORY USAGE` of one session's hash: {mem['session_key_bytes']:,} B (a "
        f"ring of {mem['ring_frames']} frames, each a record of about {mem['record_bytes']:,} B, "
        f"binary: service/store/codec.py, and a {mem['embedding_bytes']:,} B embedding); its "
        f"tenant's index {mem['index_bytes_per_session']} B a session.",
        "",
        *_before_after(results),
        f"### Capacity model: {vehicles} vehicles at {rate} frames/s",
        "",
        f"Computed by `capacity()` in `curve_client/scaling_bench.py` from the figures above "
        f"(throughput, server and Redis CPU, AOF from row (c) with AOF always, the deployed "
        f"configuration; round trips, commands and bytes from row (b); memory per session from "
        f"the memory run). Demand: {c['frames_s']:,.0f} frames/s and {vehicles} sessions (one "
        "a vehicle; a vehicle gone quiet keeps its session for `CURVE_SESSION_TTL_S`).",
        "",
        "| quantity | rule | value |",
        "|---|---|---|",
        f"| frames/s of one 2-core replica (CPU) | {t.replica_cores} cores x {t.utilisation:g} "
        f"busy / {m.worker_cpu_ms} ms server CPU per frame | {c['replica_cpu_fps']:,.0f} "
        f"({c['vehicles_per_replica_cpu']:,.0f} vehicles) |",
        f"| **replicas (CPU)** | {c['frames_s']:,.0f} / {c['replica_cpu_fps']:,.0f} | "
        f"**{c['replicas_cpu']}** ({c['replicas_cpu'] * t.replica_cores} cores) |",
        f"| replicas (measured rate, pessimistic) | {c['frames_s']:,.0f} / {m.replica_fps} "
        f"frames/s of row (c) on this machine, whose 2 cores also ran the client and Redis | "
        f"{c['replicas_measured']} ({c['vehicles_per_replica_measured']:,.0f} vehicles each) |",
        f"| **Redis memory** | {vehicles} x {m.session_bytes / 1024:.1f} KB x "
        f"{t.memory_headroom:g} headroom (fragmentation, the AOF rewrite's fork) | "
        f"**{c['redis_memory_gib']:.2f} GiB** |",
        f"| Redis round trips/s | {c['frames_s']:,.0f} x {m.round_trips} | "
        f"{c['redis_round_trips_s']:,.0f} |",
        f"| Redis commands/s | {c['frames_s']:,.0f} x {m.commands} | "
        f"{c['redis_commands_s']:,.0f} |",
        f"| **Redis CPU** | {c['frames_s']:,.0f} x {m.redis_cpu_ms} ms | "
        f"**{c['redis_cores']:.1f} cores** ({c['redis_thread']:.1f} of them command threads) |",
        f"| Redis network | {c['frames_s']:,.0f} x ({m.net_in_bytes:.0f} in, "
        f"{m.net_out_bytes:.0f} out) bytes | {c['redis_in_gbit_s']:.2f} Gbit/s in, "
        f"{c['redis_out_gbit_s']:.2f} Gbit/s out |",
        f"| append-only file | {c['frames_s']:,.0f} x {m.aof_bytes:.0f} bytes, every write "
        f"fsynced | {c['aof_mb_s']:.1f} MB/s |",
        f"| one Redis instance's ceiling | {t.utilisation:g} of its command thread / "
        f"{m.redis_main_thread_ms} ms | {c['single_redis_fps']:,.0f} frames/s "
        f"({c['single_redis_vehicles']:,.0f} vehicles) |",
        f"| **Redis shards** | max(CPU: {c['redis_thread']:.1f} / {t.utilisation:g}, memory: "
        f"{c['redis_memory_gib']:.2f} GiB / {t.redis_instance_gib:g} GiB) rounded up | "
        f"**{c['shards']}** (CPU {c['shards_cpu']}, memory {c['shards_memory']}) |",
        "",
        "When to shard: Redis runs commands on one thread, so one instance serves while its "
        f"command thread needs at most {t.utilisation:g} of a core (headroom for latency, the "
        "AOF fsync and the rewrite); past that, or past the memory of the chosen instance "
        f"({t.redis_instance_gib:g} GiB here), shard the sessions by session key over several "
        f"instances (Redis Cluster). Here that is **"
        + ("a cluster" if c["shards"] > 1 else "one instance")
        + f"** ({c['shards']} shard{'s' if c['shards'] > 1 else ''}; "
        + ("CPU" if c["shards_cpu"] >= c["shards_memory"] else "memory")
        + " decides): the shards are masters of a Cluster, each with its replica. Lighter Redis "
        "work per frame moves that line; more service replicas do not. The shard count assumes "
        "the masters share the sessions evenly, as hash slots spread them (the spread measured "
        "below).",
        "",
        *_cluster_lines(results, t),
        "The key layout spreads over a Cluster: each session is one hash whose hash tag is "
        "its tenant and session (`curve:<sha256>:v4.1:{<tenant>/<session>}`), each script "
        "touches one key, passed in `KEYS`, and nothing is shared by all sessions (capacity is "
        "each master's `maxmemory` with `volatile-lru`, the quota a per-tenant index in the "
        'tenant\'s slot: docs/service.md, "Redis"). '
        "`tests/service/store/test_redis_cluster.py` runs it on a six-node Cluster.",
        "",
        "Raw figures: `--json`. The machine is shared: compare rows of one run, not runs.",
        END,
    ]
    return "\n".join(lines)


def command_of(results: dict[str, Any]) -> str:
    """The command line that measured ``results``."""
    command = "python -m curve_client.scaling_bench"
    if results["load"]["sessions"] == 16:
        command += " --quick"
    if results["memory"]["sessions"] not in (200, 2000):
        command += f" --memory-sessions {results['memory']['sessions']}"
    if "cluster" in results:
        command += " --cluster"
    if "baseline" in results:
        command += f" --baseline {results['baseline']['commit'][:7]}"
    return command


# ---------------------------------------------------------------------------- main
def _print_row(name: str, s: dict[str, Any]) -> None:
    lat, srv, r = s["latency_ms"], s["server"], s.get("redis")
    line = (
        f"  {name}: {s['throughput_fps']} frames/s, server CPU {srv['cpu_ms_per_frame']} "
        f"ms/frame over {srv['pids']} process(es), p50 {lat['p50']} ms, p99 {lat['p99']} ms, "
        f"errors {s['errors'] or 'none'}"
    )
    if r:
        line += (
            f"; Redis {r['cpu_ms']} ms CPU, {r['round_trips']} round trips, "
            f"{r['commands']} commands, {r['net_in_bytes']:.0f} B in, "
            f"{r['net_out_bytes']:.0f} B out, {r.get('aof_bytes', 0):.0f} B AOF per frame"
        )
    _say(line)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="BENCHMARKS.md to update")
    parser.add_argument("--json", type=Path, default=None, help="also write the raw figures")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run: 16 sessions x 10 frames, 200 memory sessions",
    )
    parser.add_argument(
        "--memory-sessions",
        type=int,
        default=None,
        help="sessions of the memory run (default 2000; --quick 200)",
    )
    parser.add_argument(
        "--render",
        type=Path,
        default=None,
        help="write the section again from the raw figures (--json) of an earlier run, measuring "
        "nothing",
    )
    parser.add_argument(
        "--cluster",
        action="store_true",
        help="also a closed loop over a local Redis Cluster (3 masters, a replica each, every "
        "frame confirmed by its replica) and the capacity model on its figures",
    )
    parser.add_argument(
        "--baseline",
        default=None,
        help="a commit whose service runs row (b) and the memory run too, in a git worktree: "
        "the before of a before/after table",
    )
    parser.add_argument(
        "--baseline-round-trips",
        default=",".join(SCRIPT_ONLY_COMMANDS),
        help="the commands that are one round trip each in the baseline's store (default: "
        "its scripts, what the store before the one-key layout sent)",
    )
    args = parser.parse_args(argv)
    if args.render is not None:
        results = json.loads(args.render.read_text())
        publish(markdown(results, command_of(results)), results, args.out, None, (START, END))
        return 0
    load = LoadConfig(sessions=64, frames=20, detections=10, processes=2)
    memory_sessions = args.memory_sessions or 2000
    if args.quick:
        load = replace(load, sessions=16, frames=10)
        memory_sessions = args.memory_sessions or 200
    binary = redis_binary()
    results: dict[str, Any] = {
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d"),
        "load": asdict(load),
        "target": asdict(Target()),
        "rows": {},
    }
    with redis_server(binary, aof=False) as plain, redis_server(binary, aof=True) as aof:
        results["redis_version"] = plain[1].info("server")["redis_version"]
        for name, (_, _, workers, with_aof) in ROWS.items():
            url, client = (aof if with_aof else plain) if name != "memory" else (None, None)
            _say(f"closed loop: {name}")
            results["rows"][name] = closed_loop_row(load, workers, url, client)
            _print_row(name, results["rows"][name])
        _say(f"Redis memory of {memory_sessions} sessions with full windows")
        results["memory"] = session_memory(plain[1], plain[0], memory_sessions, load.detections)
        _say(f"  {json.dumps({k: v for k, v in results['memory'].items()})}")
        if args.cluster:
            with redis_cluster(binary) as (url, masters, replicas):
                _say("closed loop: Redis Cluster")
                results["cluster"] = cluster_row(load, url, masters, replicas)
                _print_row("cluster", results["cluster"])
        if args.baseline is not None:
            with worktree(args.baseline) as (root, commit):
                _say(f"baseline {commit[:12]}: closed loop (b) and the memory run")
                round_trips = tuple(args.baseline_round_trips.split(","))
                row = closed_loop_row(load, 1, plain[0], plain[1], root, round_trips)
                _print_row("redis_base", row)
                memory = session_memory(
                    plain[1], plain[0], memory_sessions, load.detections, root=root
                )
                results["baseline"] = {"commit": commit, "row": row, "memory": memory}
    results["measured"] = asdict(measured(results))
    results["capacity"] = capacity(measured(results), Target())
    _say(f"capacity: {json.dumps({k: round(v, 3) for k, v in results['capacity'].items()})}")
    publish(markdown(results, command_of(results)), results, args.out, args.json, (START, END))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
