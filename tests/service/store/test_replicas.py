"""Several replicas and workers over one real ``redis-server``: one truth for every session.

Real ``curve serve`` processes on loopback (:mod:`tests.live_server`) with
``CURVE_SESSION_STORE`` naming the module's Redis (:mod:`tests.redis_server`, emptied before each
test): two replicas on two ports share sessions, give a client that alternates between them the
predictions one replica gives, accept a frame raced to both once, and lose nothing acknowledged
when one is restarted; ``CURVE_WORKERS=2`` serves one port from two processes, and is refused
with the in-process store. Every process is stopped by its PID.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pydantic
import pytest

from service.settings import Settings
from tests.live_server import free_port, start_server, stop, wait_ready
from tests.redis_server import RedisServer
from tests.service.helpers import WINDOW, frame_json, random_sequence

FRAMES = [frame_json(f) for f in random_sequence(11, WINDOW + 3)]  # past T: the list is trimmed
REFUSED = "2 workers need a shared session store"


class Replica:
    """One ``curve serve`` process on a port of its own, stopped by PID and started again there."""

    def __init__(self, checkpoint: Path, **env: str) -> None:
        self.checkpoint, self.env, self.port = checkpoint, env, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.process = start_server(self.checkpoint, self.port, **self.env)

    def wait_ready(self) -> None:
        assert self.process is not None
        wait_ready(self.process, self.url)

    def stop(self) -> int | None:
        """SIGTERM (the drain), then its exit status; None when it was not running."""
        if self.process is None:
            return None
        status, self.process = stop(self.process), None
        return status


def post(url: str, session_id: str, frame: dict[str, Any]) -> httpx.Response:
    return httpx.post(f"{url}/v1/sessions/{session_id}/frames", json=frame, timeout=30)


def accepted(response: httpx.Response) -> dict[str, Any]:
    """A 200's body without its session id: what two sessions fed the same frames share."""
    assert response.status_code == 200, response.text
    return {k: v for k, v in response.json().items() if k != "session_id"}


def session(url: str, session_id: str, part: str = "") -> httpx.Response:
    return httpx.get(f"{url}/v1/sessions/{session_id}{part}", timeout=30)


@pytest.fixture(scope="module")
def replicas(checkpoint_path: Path, redis_server: RedisServer) -> Iterator[list[Replica]]:
    """Two replicas on two ports, one Redis; started together (their start-ups overlap)."""
    pair = [Replica(checkpoint_path, CURVE_SESSION_STORE=redis_server.url) for _ in range(2)]
    try:
        for replica in pair:
            replica.start()
        for replica in pair:
            replica.wait_ready()
        yield pair
    finally:
        for replica in pair:
            assert replica.stop() in (None, 0, -signal.SIGTERM)


@pytest.fixture
def store(redis_server: RedisServer) -> RedisServer:
    """The module's Redis, running and empty."""
    if redis_server.process is None:
        redis_server.start()
    redis_server.admin().flushall()
    return redis_server


# ------------------------------------------------------------------------------ the setting
def test_several_workers_need_a_shared_store() -> None:
    shared = "redis://127.0.0.1:6379/0"  # settings parse the URL only, they never connect
    with pytest.raises(pydantic.ValidationError, match=REFUSED):
        Settings(workers=2)
    with pytest.raises(pydantic.ValidationError, match="greater than or equal to 1"):
        Settings(workers=0, session_store=shared)
    assert Settings().workers == 1
    assert Settings(workers=2, session_store=shared).workers == 2


@pytest.mark.slow
def test_curve_serve_refuses_several_workers_with_the_memory_store(checkpoint_path: Path) -> None:
    process = start_server(checkpoint_path, free_port(), CURVE_WORKERS="2")
    try:
        assert process.wait(timeout=60) == 2
        out = process.stdout.read().decode()  # type: ignore[union-attr]
        assert f"CURVE_WORKERS: {REFUSED}" in out and "CURVE_SESSION_STORE=redis://" in out
        assert "Traceback" not in out
    finally:
        stop(process)


@pytest.mark.slow
def test_a_worker_that_fails_at_start_up_stops_the_server(
    tmp_path: Path, store: RedisServer
) -> None:
    env = dict(CURVE_SESSION_STORE=store.url, CURVE_WORKERS="2")
    process = start_server(tmp_path / "missing", free_port(), **env)
    try:
        assert process.wait(timeout=60) == 3  # uvicorn's start-up failure, as one process gives
        assert b"checkpoint description not found" in process.stdout.read()  # type: ignore[union-attr]
    finally:
        stop(process)


# ------------------------------------------------------------------------ two replicas
@pytest.mark.slow
def test_two_replicas_share_sessions(replicas: list[Replica], store: RedisServer) -> None:
    a, b = (r.url for r in replicas)
    for k in range(2):
        accepted(post(a, "shared", FRAMES[k]))
    info = session(b, "shared").json()
    assert info["last_frame_index"] == 1 and info["window"]["frames"] == 2
    assert accepted(post(b, "shared", FRAMES[2]))["window"]["frames"] == 3
    refused = post(a, "shared", FRAMES[2])  # B's frame is A's too
    assert refused.status_code == 409, refused.text
    assert refused.json()["type"] == "urn:curve:problem:frame-out-of-order"
    assert session(a, "shared", "/graph").json() == session(b, "shared", "/graph").json()
    assert httpx.delete(f"{b}/v1/sessions/shared", timeout=30).status_code == 204
    assert session(a, "shared").status_code == 404


@pytest.mark.slow
def test_a_client_alternating_replicas_gets_the_predictions_of_one(
    replicas: list[Replica], store: RedisServer
) -> None:
    a, b = (r.url for r in replicas)
    for k, frame in enumerate(FRAMES):
        alternating = accepted(post((a, b)[k % 2], "alternating", frame))
        alone = accepted(post(a, "alone", frame))
        # Same floats, same kept edges: the window read from Redis is the one A would hold.
        assert alternating == alone, k
    graphs = [
        session(url, sid, "/graph").json() for url in (a, b) for sid in ("alternating", "alone")
    ]
    for graph in graphs:
        graph.pop("session_id")
    assert all(graph == graphs[0] for graph in graphs)
    assert graphs[0]["window"]["frames"] == WINDOW


@pytest.mark.slow
def test_a_frame_raced_to_both_replicas_is_accepted_once(
    replicas: list[Replica], store: RedisServer
) -> None:
    urls = [r.url for r in replicas]
    barrier = threading.Barrier(len(urls))

    def race(url: str, frame: dict[str, Any]) -> httpx.Response:
        barrier.wait(timeout=10)
        return post(url, "raced", frame)

    with ThreadPoolExecutor(len(urls)) as pool:
        for k, frame in enumerate(FRAMES):  # the first frame of a new session, then the rest
            answers = list(pool.map(race, urls, [frame] * len(urls)))
            assert sorted(r.status_code for r in answers) == [200, 409], [r.text for r in answers]
            loser = next(r for r in answers if r.status_code == 409)
            assert loser.json()["type"] == "urn:curve:problem:frame-out-of-order"
            assert loser.json()["last_frame_index"] == k
    info = session(urls[0], "raced").json()
    assert info["last_frame_index"] == len(FRAMES) - 1 and info["window"]["frames"] == WINDOW


@pytest.mark.slow
def test_a_replica_restarted_mid_session_loses_nothing_acknowledged(
    replicas: list[Replica], store: RedisServer
) -> None:
    (a, b), replica = (r.url for r in replicas), replicas[1]
    acknowledged = [accepted(post(b, "restarted", FRAMES[k])) for k in range(3)]
    assert replica.stop() in (0, -signal.SIGTERM)
    assert session(a, "restarted").json()["last_frame_index"] == 2
    acknowledged.append(accepted(post(a, "restarted", FRAMES[3])))  # the session goes on at A
    replica.start()  # on the same port
    replica.wait_ready()
    assert session(b, "restarted").json()["last_frame_index"] == 3
    acknowledged += [accepted(post(b, "restarted", frame)) for frame in FRAMES[4:]]
    assert acknowledged[-1]["window"] == {"capacity": WINDOW, "frames": WINDOW, "complete": True}
    alone = [accepted(post(a, "alone", frame)) for frame in FRAMES]
    assert acknowledged == alone  # every window went on from the last acknowledged frame
    assert session(b, "restarted").json()["last_frame_index"] == len(FRAMES) - 1


@pytest.mark.slow
def test_replicas_with_different_key_lists_keep_every_tenant_to_itself(
    checkpoint_path: Path, store: RedisServer
) -> None:
    """A key revoked on one replica only (B lacks kOne): kTwo, second in A's list and first in
    B's, is one tenant on both, and never reaches kOne's sessions."""
    a = Replica(checkpoint_path, CURVE_SESSION_STORE=store.url, CURVE_API_KEYS="kOne,kTwo")
    b = Replica(checkpoint_path, CURVE_SESSION_STORE=store.url, CURVE_API_KEYS="kTwo")
    one, two = {"X-API-Key": "kOne"}, {"X-API-Key": "kTwo"}
    try:
        for replica in (a, b):
            replica.start()
        for replica in (a, b):
            replica.wait_ready()
        with httpx.Client(timeout=30) as http:

            def status(method: str, url: str, path: str, key: dict[str, str]) -> int:
                body = FRAMES[0] if method == "POST" else None
                return http.request(method, url + path, json=body, headers=key).status_code

            assert status("POST", a.url, "/v1/sessions/s/frames", one) == 200
            for method, path in (("GET", ""), ("GET", "/graph"), ("DELETE", "")):
                assert status(method, b.url, "/v1/sessions/s" + path, two) == 404, method
                assert status(method, a.url, "/v1/sessions/s" + path, two) == 404, method
            assert status("GET", b.url, "/v1/sessions/s", one) == 401  # revoked on B
            assert status("GET", a.url, "/v1/sessions/s", one) == 200  # kOne's, untouched
            # kTwo's own session is kTwo's on both replicas, and still not kOne's.
            assert status("POST", b.url, "/v1/sessions/t/frames", two) == 200
            assert status("GET", a.url, "/v1/sessions/t", two) == 200
            assert status("GET", a.url, "/v1/sessions/t", one) == 404
    finally:
        for replica in (a, b):
            assert replica.stop() in (None, 0, -signal.SIGTERM)


# ----------------------------------------------------------------------- several workers
def _stat(pid: int | str) -> list[str] | None:
    """``/proc/<pid>/stat`` after the command name (state, ppid, ...); None once gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None


def worker_pids(parent: int) -> list[int]:
    """The parent's worker processes (multiprocessing's resource tracker left out)."""
    pids = []
    for entry in Path("/proc").iterdir():
        stat = _stat(entry.name) if entry.name.isdigit() else None
        if stat is not None and int(stat[1]) == parent:
            with contextlib.suppress(FileNotFoundError, ProcessLookupError):
                if b"spawn_main" in (entry / "cmdline").read_bytes():
                    pids.append(int(entry.name))
    return sorted(pids)


def running(pid: int) -> bool:
    """Whether ``pid`` is a process that has not exited (a zombie has)."""
    stat = _stat(pid)
    return stat is not None and stat[0] != "Z"


def wait_gone(pids: list[int], timeout_s: float) -> list[int]:
    """Wait until none of ``pids`` runs; those still running after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while any(running(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return [pid for pid in pids if running(pid)]


@pytest.fixture
def two_workers(checkpoint_path: Path, store: RedisServer) -> Iterator[Replica]:
    """``curve serve`` with ``CURVE_WORKERS=2`` over Redis, ready; stopped (and its workers
    killed by PID if one outlived it) after."""
    server = Replica(checkpoint_path, CURVE_SESSION_STORE=store.url, CURVE_WORKERS="2")
    server.start()
    assert server.process is not None
    pids: list[int] = []
    try:
        server.wait_ready()
        deadline = time.monotonic() + 30
        while len(pids := worker_pids(server.process.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        yield server
    finally:
        for pid in pids:
            if running(pid):
                os.kill(pid, signal.SIGCONT)  # a stopped process cannot drain
        server.stop()
        for pid in wait_gone(pids, 15):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.slow
def test_two_workers_serve_one_port_and_stop_together(two_workers: Replica) -> None:
    assert two_workers.process is not None
    parent = two_workers.process.pid
    pids = worker_pids(parent)
    assert len(pids) == 2 and parent not in pids
    for serving in pids:  # each worker alone: the other is stopped, so it cannot accept
        for other in pids:
            os.kill(other, signal.SIGSTOP if other != serving else signal.SIGCONT)
        wait_ready(two_workers.process, two_workers.url, timeout_s=30)
        response = post(two_workers.url, "solo", FRAMES[pids.index(serving)])
        assert accepted(response)["frame_index"] == pids.index(serving)
    for pid in pids:
        os.kill(pid, signal.SIGCONT)

    def drive(k: int) -> list[int]:
        with httpx.Client(base_url=two_workers.url, timeout=30) as client:
            url = f"/v1/sessions/load-{k}/frames"
            return [client.post(url, json=frame).status_code for frame in FRAMES]

    with ThreadPoolExecutor(8) as pool:
        statuses = [s for answers in pool.map(drive, range(8)) for s in answers]
    assert statuses == [200] * 8 * len(FRAMES)
    for k in range(8):
        assert session(two_workers.url, f"load-{k}").json()["last_frame_index"] == len(FRAMES) - 1

    assert two_workers.stop() == 0  # the parent forwards SIGTERM; every worker drains and exits
    assert wait_gone(pids, 5) == []


@pytest.mark.slow
@pytest.mark.parametrize("killed", ["worker", "parent"])
def test_no_worker_outlives_a_crash(two_workers: Replica, killed: str) -> None:
    assert two_workers.process is not None
    process, pids = two_workers.process, worker_pids(two_workers.process.pid)
    if killed == "worker":  # a crash: the parent stops the other worker and fails
        os.kill(pids[0], signal.SIGKILL)
        assert process.wait(timeout=30) == 1
    else:  # the parent killed: its orphaned workers drain and exit by themselves
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    assert wait_gone(pids, 15) == []
    with pytest.raises(httpx.TransportError):  # nobody holds the port any more
        httpx.get(f"{two_workers.url}/health/live", timeout=2)
