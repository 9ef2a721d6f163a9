"""A real ``redis-server`` for tests: installed by the set-up if missing (Debian package),
bound to loopback on a free port with no persistence unless asked, stopped by PID.

``RedisServer(binary, aof_dir=path)`` persists every write to an append-only file in ``path``
(``--appendfsync always``: a write is on disk before its reply is sent), so a server stopped,
or killed, and started again on the same port comes back with every acknowledged write.

Without a ``redis-server`` that can be installed the tests fail (they never skip).
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import redis

from curve_client import processes
from tests.debian import ensure_tool


def ensure_redis_server() -> str:
    return ensure_tool("redis-server", "redis-server")


class RedisServer:
    """One ``redis-server`` process on a fixed loopback port; stop and start it again.

    Args:
        binary (str): the ``redis-server`` executable (:func:`ensure_redis_server`).
        aof_dir (Path, optional): where to keep an append-only file fsynced at every write, so a
            restart keeps the data (default: None, no persistence: a restart comes back empty).
    """

    def __init__(self, binary: str, *, aof_dir: Path | None = None) -> None:
        self.binary, self.port, self.aof_dir = binary, processes.free_port(), aof_dir
        self.url = f"redis://127.0.0.1:{self.port}/0"
        self.process: subprocess.Popen[bytes] | None = None

    def _persistence(self) -> list[str]:
        if self.aof_dir is None:
            return ["--appendonly", "no"]
        self.aof_dir.mkdir(parents=True, exist_ok=True)
        return ["--appendonly", "yes", "--appendfsync", "always", "--dir", str(self.aof_dir)]

    def start(self) -> None:
        self.process = subprocess.Popen(
            [self.binary, "--bind", "127.0.0.1", "--port", str(self.port), "--save", "",
             *self._persistence(), "--daemonize", "no", "--protected-mode", "yes"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        client = redis.Redis.from_url(self.url)
        try:
            processes.wait_ready(
                self.process, lambda: _pings(client), what="redis-server", timeout_s=5, every_s=0.05
            )
        finally:
            client.close()

    def stop(self, sig: signal.Signals = signal.SIGTERM) -> None:
        """Stop it by its PID (only the process this object started); ``SIGKILL``: a crash."""
        if self.process is not None:
            processes.stop(self.process, sig, grace_s=10)
        self.process = None

    def admin(self) -> redis.Redis:
        return redis.Redis.from_url(self.url)


def _pings(client: redis.Redis) -> bool:
    try:
        return bool(client.ping())
    except redis.ConnectionError:
        return False
