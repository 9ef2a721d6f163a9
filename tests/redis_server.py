"""A real ``redis-server`` for tests: installed by the set-up if missing (Debian package),
bound to loopback on a free port with no persistence unless asked, stopped by PID.

Without a ``redis-server`` that can be installed the tests fail (they never skip).
"""

from __future__ import annotations

import shutil
import subprocess
import time

import pytest
import redis

from tests.live_server import free_port


def ensure_redis_server() -> str:
    path = shutil.which("redis-server")
    if path is not None:
        return path
    for command in (["apt-get", "update"], ["apt-get", "install", "-y", "redis-server"]):
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.TimeoutExpired) as exc:
            pytest.fail(f"redis-server is not installed and `{' '.join(command)}` failed: {exc}")
        if done.returncode != 0:
            pytest.fail(
                f"redis-server is not installed and `{' '.join(command)}` failed "
                f"(rc {done.returncode}; no network or no root?): {done.stderr[-500:]}"
            )
    path = shutil.which("redis-server")
    if path is None:
        pytest.fail("apt-get installed redis-server, but it is not on PATH")
    return path


class RedisServer:
    """One ``redis-server`` process on a fixed loopback port; stop and start it again."""

    def __init__(self, binary: str) -> None:
        self.binary, self.port = binary, free_port()
        self.url = f"redis://127.0.0.1:{self.port}/0"
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.process = subprocess.Popen(
            [self.binary, "--bind", "127.0.0.1", "--port", str(self.port), "--save", "",
             "--appendonly", "no", "--daemonize", "no", "--protected-mode", "yes"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        client = redis.Redis.from_url(self.url)
        for _ in range(100):
            try:
                client.ping()
                return
            except redis.ConnectionError:
                if self.process.poll() is not None:
                    pytest.fail(f"redis-server exited with {self.process.returncode} at start")
                time.sleep(0.05)
        pytest.fail(f"redis-server did not answer on port {self.port}")

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()  # by its PID, only the process this fixture started
            self.process.wait(timeout=10)
        self.process = None

    def admin(self) -> redis.Redis:
        return redis.Redis.from_url(self.url)
