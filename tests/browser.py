"""A headless Chromium (Debian's ``chromium``) driven over the DevTools protocol, for page tests.

The set-up installs ``chromium`` with apt-get when it is missing (:func:`tests.debian.ensure_tool`);
only a machine without apt-get skips, and says so. The browser runs with its own profile in a
temporary directory and is stopped by PID. The protocol is JSON over a websocket (the
``websockets`` package, which the serve install has for uvicorn): :class:`Page` sends a command
and reads until its answer, keeping the console errors, uncaught exceptions and CSP reports seen
on the way, so a test can assert that the page ran cleanly.
"""

from __future__ import annotations

import base64
import itertools
import json
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.sync.client import ClientConnection, connect

from curve_client.processes import running
from tests.debian import ensure_tool


def ensure_chromium() -> str:
    if shutil.which("chromium") is None and shutil.which("apt-get") is None:
        pytest.skip("chromium is not installed and there is no apt-get to install it with")
    return ensure_tool("chromium", "chromium")


class Page:
    """One browser tab: commands in order, events kept in :attr:`problems`."""

    def __init__(self, socket: ClientConnection) -> None:
        self.socket, self._ids = socket, itertools.count(1)
        self.problems: list[str] = []  # console errors, exceptions, CSP violations

    def send(self, method: str, timeout_s: float = 30.0, **params: Any) -> dict[str, Any]:
        ident = next(self._ids)
        self.socket.send(json.dumps({"id": ident, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while True:
            message = json.loads(self.socket.recv(timeout=max(0.1, deadline - time.monotonic())))
            if message.get("id") == ident:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self._event(message)

    def _event(self, message: dict[str, Any]) -> None:
        method, params = message.get("method"), message.get("params", {})
        if method == "Runtime.exceptionThrown":
            self.problems.append(json.dumps(params["exceptionDetails"])[:500])
        elif method == "Runtime.consoleAPICalled" and params.get("type") == "error":
            self.problems.append(json.dumps(params.get("args"))[:500])
        elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
            self.problems.append(params["entry"].get("text", "")[:500])

    def evaluate(self, expression: str) -> Any:
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def goto(self, url: str, until: str, timeout_s: float = 30.0) -> None:
        """Open ``url`` and wait until the JavaScript expression ``until`` is true."""
        self.send("Page.navigate", url=url)
        deadline = time.monotonic() + timeout_s
        check = f"(() => {{ try {{ return Boolean({until}); }} catch (e) {{ return false; }} }})()"
        while not self.evaluate(check):  # false while the old page unloads or the new one parses
            if time.monotonic() > deadline:
                text = self.evaluate("document.body ? document.body.innerText : ''")
                raise AssertionError(f"{url}: {until} never held; {self.problems}; page: {text}")
            time.sleep(0.1)

    def screenshot(self, path: Path, width: int, height: int) -> None:
        """A PNG of the page at ``width`` x ``height`` CSS pixels."""
        self.send(
            "Emulation.setDeviceMetricsOverride",
            width=width, height=height, deviceScaleFactor=1, mobile=False,
        )  # fmt: skip
        shot = self.send("Page.captureScreenshot", format="png")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(shot["data"]))


def _devtools_port(profile: Path) -> int | None:
    """The port Chromium chose (``--remote-debugging-port=0`` writes it to the profile)."""
    marker = profile / "DevToolsActivePort"
    text = marker.read_text().strip() if marker.exists() else ""
    return int(text.splitlines()[0]) if text else None


@contextmanager
def chromium_page(timeout_s: float = 60.0) -> Iterator[Page]:
    """A fresh headless Chromium and its one tab; stopped by PID after."""
    binary = ensure_chromium()
    with tempfile.TemporaryDirectory(prefix="curve-chromium-") as profile:
        argv = [
            binary, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--disable-extensions", "--disable-background-networking", "--hide-scrollbars",
            f"--user-data-dir={profile}", "--remote-debugging-port=0", "about:blank",
        ]  # fmt: skip
        # --no-sandbox: tests run as root, where Chromium's sandbox refuses to start.
        with running(
            argv, lambda: _devtools_port(Path(profile)) is not None, what="chromium",
            timeout_s=timeout_s, grace_s=10, group=True,  # its group: renderers and GPU too
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        ):  # fmt: skip
            port = _devtools_port(Path(profile))
            targets = httpx.get(f"http://127.0.0.1:{port}/json/list", timeout=10).json()
            url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
            with connect(url, max_size=None, open_timeout=timeout_s) as socket:
                page = Page(socket)
                for domain in ("Page", "Runtime", "Log"):
                    page.send(f"{domain}.enable")
                yield page
