"""``curve_client.processes``: the start / wait-ready / stop lifecycle, on tiny Python children."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest

from curve_client.processes import (
    ProcessFailed,
    child_env,
    free_port,
    http_ok,
    running,
    stop,
    wait_ready,
)


def python(code: str) -> list[str]:
    return [sys.executable, "-c", textwrap.dedent(code)]


def ready_file(path: Path, *, ignore_sigterm: bool = False) -> list[str]:
    """A child that writes ``path`` (its readiness) and then sleeps."""
    ignore = "signal.signal(signal.SIGTERM, signal.SIG_IGN)" if ignore_sigterm else ""
    return python(f"""
        import pathlib, signal, time
        {ignore}
        time.sleep(0.2)
        pathlib.Path({str(path)!r}).write_text("up")
        time.sleep(60)
    """)


def test_running_waits_for_ready_then_stops_the_child_with_sigterm(tmp_path: Path) -> None:
    marker = tmp_path / "ready"
    with running(ready_file(marker), marker.exists, what="child", timeout_s=30) as process:
        assert marker.read_text() == "up" and process.poll() is None
    assert process.returncode == -signal.SIGTERM


def test_a_child_that_ignores_sigterm_is_killed_after_the_grace(tmp_path: Path) -> None:
    marker = tmp_path / "ready"
    command = ready_file(marker, ignore_sigterm=True)
    with running(command, marker.exists, what="child", timeout_s=30, grace_s=0.5) as process:
        pass
    assert process.returncode == -signal.SIGKILL


def test_a_child_that_exits_before_ready_fails_with_its_code_and_log() -> None:
    process = subprocess.Popen(python("import sys; sys.exit(3)"))
    with pytest.raises(ProcessFailed, match=r"child exited with 3: it said no"):
        wait_ready(process, lambda: False, what="child", timeout_s=30, log=lambda: "it said no")


def test_a_child_never_ready_fails_in_time_and_running_still_stops_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    started: list[subprocess.Popen[bytes]] = []
    real_popen = subprocess.Popen

    def popen(*args: Any, **kwargs: Any) -> subprocess.Popen[bytes]:
        started.append(real_popen(*args, **kwargs))
        return started[-1]

    monkeypatch.setattr(subprocess, "Popen", popen)  # to see the child running() started
    never = running(python("import time; time.sleep(60)"), lambda: False, what="child",
                    timeout_s=0.5)  # fmt: skip
    with pytest.raises(ProcessFailed, match=r"child was not ready within 0.5 s"), never:
        pytest.fail("the block ran without the child being ready")
    (child,) = started
    assert child.returncode == -signal.SIGTERM  # stopped and reaped by running()


def test_stop_returns_the_exit_code_and_only_reaps_an_exited_child() -> None:
    process = subprocess.Popen(python("import time; time.sleep(60)"))
    assert stop(process) == -signal.SIGTERM
    assert stop(process, signal.SIGKILL) == -signal.SIGTERM  # already gone: no second signal


def test_group_stops_the_childs_own_children(tmp_path: Path) -> None:
    pid_file = tmp_path / "grandchild"
    command = python(f"""
        import pathlib, subprocess, sys, time
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
        pathlib.Path({str(pid_file)!r}).write_text(str(child.pid))
        time.sleep(60)
    """)
    with running(command, pid_file.exists, what="child", timeout_s=30, group=True):
        grandchild = int(pid_file.read_text())
        assert _alive(grandchild)
    # The signal reached the whole group at once; the grandchild's own exit may lag the leader's.
    deadline = time.monotonic() + 10
    while _alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(grandchild)


def _alive(pid: int) -> bool:
    # Gone, or a zombie waiting for whoever adopted it to reap it: either way not running.
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"


def test_http_ok_is_false_while_nothing_listens() -> None:
    assert http_ok(f"http://127.0.0.1:{free_port()}/health/ready", timeout_s=0.5)() is False


def test_child_env_drops_the_callers_curve_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CURVE_WORKERS", "4")
    monkeypatch.setenv("KEEP_ME", "1")
    env = child_env(CURVE_LOG_LEVEL="warning")
    assert "CURVE_WORKERS" not in env and env["KEEP_ME"] == "1"
    assert env["CURVE_LOG_LEVEL"] == "warning"
