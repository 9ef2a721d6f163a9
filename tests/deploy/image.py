"""What building the service image needs where no registry but the package registries answers.

- a Docker engine: the running one, or Debian's ``docker.io`` installed and ``dockerd`` started
  (root only), stopped by its PID afterwards;
- a base image: Debian bookworm made with ``debootstrap`` (its python3 is 3.11, as the lock
  needs) and imported, kept under :data:`BASE_TAG` so a second run reuses it;
- the serve lock's wheels: downloaded by the host's pip from its configured sources (there,
  torch's CPU build) and offered to the build as a PEP 503 index on loopback, so the build asks
  no other source and needs no CA bundle.

Where an engine cannot be had, :func:`docker_engine` skips with the reason (pytest's ``-ra``
prints it); every later failure fails.
"""

from __future__ import annotations

import functools
import http.server
import os
import re
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from curve_client.processes import ProcessFailed, running
from tests.debian import ensure_tool

BASE_TAG = "curve-base:bookworm-python3.11"
DEBIAN_MIRROR = "http://deb.debian.org/debian"
# python-is-python3: the Dockerfile runs `python`; passwd (groupadd, useradd) is in minbase.
BASE_PACKAGES = "python3,python3-venv,python-is-python3,ca-certificates"


def docker(*args: str, timeout_s: float = 120, check: bool = True) -> str:
    """``docker ARGS``; its stdout. A failure (with ``check``) fails the test with its stderr."""
    done = subprocess.run(
        ["docker", *args], capture_output=True, text=True, timeout=timeout_s, check=False
    )
    if check and done.returncode != 0:
        output = (done.stdout[-2500:] + done.stderr[-1500:]).strip()
        pytest.fail(f"`docker {' '.join(args)}` exited {done.returncode}: {output}")
    return done.stdout


def _engine_answers() -> bool:
    if shutil.which("docker") is None:
        return False
    try:
        return subprocess.run(["docker", "info"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@contextmanager
def docker_engine(log_dir: Path) -> Iterator[None]:
    """A Docker engine the ``docker`` CLI reaches for the block; skip if none can be had."""
    if _engine_answers():
        yield
        return
    if os.geteuid() != 0:
        pytest.skip("no Docker engine answers and starting dockerd needs root")
    ensure_tool("docker", "docker.io")
    dockerd = ensure_tool("dockerd", "docker.io")
    log = log_dir / "dockerd.log"
    with log.open("w") as out:
        try:
            with running(
                [dockerd, "--host", "unix:///var/run/docker.sock"],
                _engine_answers,
                what="dockerd",
                timeout_s=60,
                every_s=0.5,
                grace_s=30,
                log=lambda: log.read_text()[-2000:],
                stdout=out,
                stderr=subprocess.STDOUT,
            ):
                yield
        except ProcessFailed as failed:
            # A kernel without overlay or cgroups (some containers): no engine can run here.
            pytest.skip(f"dockerd cannot run on this machine: {failed}")


def _debootstrap(rootfs: Path) -> None:
    debootstrap = ensure_tool("debootstrap", "debootstrap")
    done = subprocess.run(
        [debootstrap, "--variant=minbase", f"--include={BASE_PACKAGES}", "bookworm",
         str(rootfs), DEBIAN_MIRROR],
        capture_output=True, text=True, timeout=1200, check=False,
    )  # fmt: skip
    if done.returncode != 0:
        pytest.fail(f"debootstrap exited {done.returncode}: {done.stdout[-1500:]}")


def base_image(work: Path) -> str:
    """:data:`BASE_TAG`, made with ``debootstrap`` and ``docker import`` unless it exists."""
    if docker("image", "inspect", BASE_TAG, check=False).strip() not in ("", "[]"):
        return BASE_TAG
    rootfs = work / "rootfs"
    _debootstrap(rootfs)
    archive = work / "rootfs.tar"
    subprocess.run(
        ["tar", "--numeric-owner", "-C", str(rootfs), "-cf", str(archive), "."],
        check=True, timeout=600,
    )  # fmt: skip
    docker("import", "--change", 'CMD ["python3"]', str(archive), BASE_TAG, timeout_s=600)
    return BASE_TAG


def _normalised(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()  # PEP 503


def download_wheels(lock: Path, wheels: Path) -> None:
    """Every wheel ``lock`` pins, by this interpreter's pip with its configured sources.

    Markers are dropped: a pin for an older Python than this one (``async-timeout`` below
    3.11.3, which the base's 3.11.2 needs) is downloaded too, and the build's pip decides.
    """
    pins = [line.split(";")[0].strip() for line in lock.read_text().splitlines()]
    pins = [pin for pin in pins if pin and not pin.startswith("#")]
    done = subprocess.run(
        [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary",
         ":all:", "--dest", str(wheels), *pins],
        capture_output=True, text=True, timeout=1200, check=False,
    )  # fmt: skip
    if done.returncode != 0:
        pytest.fail(f"pip download of {lock.name} exited {done.returncode}: {done.stderr[-1500:]}")


def write_index(wheels: Path) -> Path:
    """A PEP 503 simple index over the wheels in ``wheels`` (``wheels/simple``)."""
    simple = wheels / "simple"
    projects: dict[str, list[str]] = {}
    for wheel in sorted(wheels.glob("*.whl")):
        projects.setdefault(_normalised(wheel.name.split("-", 1)[0]), []).append(wheel.name)
    for project, files in projects.items():
        page = simple / project / "index.html"
        page.parent.mkdir(parents=True, exist_ok=True)
        links = "".join(f'<a href="../../{f}">{f}</a>\n' for f in files)
        page.write_text(f"<!DOCTYPE html>\n<html><body>\n{links}</body></html>\n")
    return simple


@contextmanager
def served(directory: Path) -> Iterator[str]:
    """``directory`` over HTTP on a free loopback port for the block; its URL."""
    handler = functools.partial(_QuietHandler, directory=str(directory))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass
