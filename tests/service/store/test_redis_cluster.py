"""Sessions on a real local Redis Cluster, served by two real ``curve serve`` replicas.

The module's cluster (:mod:`tests.redis_cluster`: six ``redis-server --cluster-enabled yes``
nodes on loopback, three masters with a replica each, made by ``redis-cli --cluster create``) is
named by ``CURVE_SESSION_STORE=redis+cluster://...``, with ``CURVE_SESSION_STORE_REPLICAS=1``: a
frame is acknowledged once its master's replica holds it too. Every process is stopped by its
PID. The client contract each load asserts frame by frame is :mod:`tests.redis_load`'s.

- sessions spread over the three masters (each session is its own hash tag);
- a slot range resharded while the replicas serve (``redis-cli --cluster reshard``);
- a master killed under load: its replica is promoted, the sessions of its slots answer 503
  meanwhile (and until a replica confirms their frames again: the killed node, started again,
  rejoins as the new master's replica), the service recovers by itself, and no acknowledged
  frame is lost.
"""

from __future__ import annotations

import asyncio
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest
from redis.crc import key_slot

from curve_client import processes
from curve_client.processes import free_port, http_ok, stop
from tests.live_server import start_server
from tests.redis_cluster import RedisCluster, ensure_redis_cli
from tests.redis_load import SessionLog, drain, frame, post_frames, stored_window
from tests.redis_server import ensure_redis_server

pytestmark = pytest.mark.slow

TENANT = "default"  # no API keys: every session is the default tenant's


@dataclass
class Replica:
    """One ``curve serve`` over the cluster; ``log`` is its output as it comes."""

    process: subprocess.Popen[bytes]
    url: str
    log: list[str] = field(default_factory=list, repr=False)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RedisCluster]:
    nodes = RedisCluster(
        ensure_redis_server(), ensure_redis_cli(), tmp_path_factory.mktemp("cluster")
    )
    try:
        nodes.start()
        yield nodes
    finally:
        nodes.stop()


@pytest.fixture(scope="module")
def replicas(checkpoint_path: Path, cluster: RedisCluster) -> Iterator[list[Replica]]:
    """Two replicas over the cluster, started together (their start-ups overlap)."""
    env = dict(
        CURVE_SESSION_STORE=cluster.url,
        CURVE_SESSION_STORE_REPLICAS="1",
        CURVE_SESSION_STORE_WAIT_MS="300",
    )
    started: list[tuple[Replica, threading.Thread]] = []
    try:
        for _ in range(2):
            port = free_port()
            process = start_server(checkpoint_path, port, **env)
            log, reader = drain(process)
            started.append((Replica(process, f"http://127.0.0.1:{port}", log), reader))
        for replica, _ in started:
            processes.wait_ready(
                replica.process,
                http_ok(f"{replica.url}/health/ready"),
                what="curve serve",
                timeout_s=180,
                log=lambda r=replica: "".join(r.log[-50:]),
            )
        yield [replica for replica, _ in started]
    finally:
        for replica, reader in started:
            code = stop(replica.process)
            reader.join(timeout=5)
            assert code in (0, -signal.SIGTERM), "".join(replica.log[-50:])
    for replica, _ in started:
        # A 503 is logged as one warning line; an unhandled error (a 500) would leave its trace.
        assert not [line for line in replica.log if "unhandled error" in line], "".join(replica.log)


def session_tag(session_id: str) -> str:
    """The hash tag of a session's key (``service.store.redis.session_key``)."""
    return f"{TENANT}/{session_id}"


async def load(
    replicas: list[Replica], logs: list[SessionLog], seconds: float, fault: Callable[[], None]
) -> None:
    """Closed-loop clients, each alternating its frames over both replicas, for ``seconds``;
    ``fault`` (a blocking callable) runs in a thread once the load is under way."""
    until = time.monotonic() + seconds
    async with (
        httpx.AsyncClient(base_url=replicas[0].url, timeout=15) as one,
        httpx.AsyncClient(base_url=replicas[1].url, timeout=15) as two,
    ):
        clients = [one, two]
        running = [asyncio.create_task(post_frames(clients, log, until)) for log in logs]
        await asyncio.sleep(1.0)
        await asyncio.to_thread(fault)
        await asyncio.gather(*running)


def assert_nothing_lost(replicas: list[Replica], logs: list[SessionLog]) -> None:
    statuses = {status for log in logs for _, status, _ in log.attempts}
    assert statuses <= {200, 409, 503}, statuses
    for log in logs:
        assert log.acknowledged == sorted(set(log.acknowledged))
        assert log.attempts[-1][1] == 200, "no frame served after the fault"
    for replica in replicas:
        with httpx.Client(base_url=replica.url, timeout=15) as client:
            assert client.get("/health/ready").status_code == 200
            for log in logs:
                stored_window(client, log)
        assert replica.process.poll() is None  # recovered without a restart


# ------------------------------------------------------------------------------ spread
def test_sessions_spread_over_every_master(replicas: list[Replica], cluster: RedisCluster) -> None:
    sessions = [f"spread-{k}" for k in range(240)]

    def first_frame(k: int) -> int:
        url = f"{replicas[k % 2].url}/v1/sessions/{sessions[k]}/frames"
        return httpx.post(url, json=frame(0), timeout=30).status_code

    with ThreadPoolExecutor(8) as pool:
        assert set(pool.map(first_frame, range(len(sessions)))) == {200}
    counts = cluster.keys_by_master(f"*{{{TENANT}/spread-*")
    assert len(counts) == 3 and sum(counts.values()) == len(sessions), counts
    assert max(counts.values()) <= 1.2 * min(counts.values()), counts
    listed = httpx.get(f"{replicas[1].url}/v1/sessions?limit=500", timeout=30).json()["sessions"]
    assert {s["session_id"] for s in listed} >= set(sessions)  # the other replica lists them all
    gone = f"{replicas[1].url}/v1/sessions/{sessions[0]}"
    assert httpx.delete(gone, timeout=30).status_code == 204  # its key and its index entry
    assert httpx.get(gone, timeout=30).status_code == 404
    assert httpx.delete(gone, timeout=30).status_code == 404


# ------------------------------------------------------------------------------ reshard
def test_a_slot_range_resharded_while_serving_loses_no_frame(
    replicas: list[Replica], cluster: RedisCluster
) -> None:
    source, target = cluster.masters()[:2]
    moving = cluster.lowest_slots(source, 1000)
    candidates = (f"reshard-{k}" for k in range(5000))
    moved = [s for s in candidates if key_slot(session_tag(s).encode()) in moving][:4]
    staying = [f"reshard-stay-{k}" for k in range(4)]
    logs = [SessionLog(s) for s in moved + staying]
    assert len(moved) == 4
    result: list[subprocess.CompletedProcess[str]] = []
    asyncio.run(
        load(replicas, logs, 8.0, lambda: result.append(cluster.reshard(source, target, 1000)))
    )
    assert result[0].returncode == 0, result[0].stdout[-2000:]
    assert all(cluster.master_of(session_tag(s)).port == target.port for s in moved)
    assert_nothing_lost(replicas, logs)
    assert all(len(log.acknowledged) > 10 for log in logs)  # served throughout


# ------------------------------------------------------------------------------ failover
def test_a_master_killed_under_load_fails_over_and_loses_no_acknowledged_frame(
    replicas: list[Replica], cluster: RedisCluster
) -> None:
    logs = [SessionLog(f"failover-{k}") for k in range(8)]
    victim = cluster.master_of(session_tag(logs[0].session_id))
    promoted = cluster.replica_of(victim)
    hit = [log for log in logs if cluster.master_of(session_tag(log.session_id)) == victim]
    timeline: dict[str, float] = {}

    def kill_then_rejoin() -> None:
        timeline["killed"] = time.monotonic()
        cluster.stop_node(victim, signal.SIGKILL)
        deadline = time.monotonic() + 20
        while promoted.port not in {m.port for m in cluster.masters()}:
            assert time.monotonic() < deadline, "the replica was not promoted"
            time.sleep(0.1)
        timeline["promoted"] = time.monotonic()
        cluster.start_node(victim)  # its nodes.conf: it rejoins as the new master's replica
        cluster.wait_healthy()
        timeline["whole"] = time.monotonic()

    asyncio.run(load(replicas, logs, 12.0, kill_then_rejoin))
    assert timeline["promoted"] - timeline["killed"] < 10
    for log in hit:  # the victim's sessions waited out the failover as 503s, then went on
        outage = log.outage()
        assert outage, log.attempts
        assert outage[-1] < len(log.attempts) - 1
    assert_nothing_lost(replicas, logs)
    assert cluster.master_of(session_tag(logs[0].session_id)) == promoted
