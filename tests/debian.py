"""Debian tools the tests need (``nginx``, ``promtool``, ``prometheus``), installed if missing.

The set-up installs the package with ``apt-get`` (the machines run as root); without one that can
be installed the tests fail, they never skip. Installing starts no service: in a container
``invoke-rc.d`` refuses to (policy-rc.d, or no init system), and the tests start what they need
themselves, on loopback, stopped by PID.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

# Where Debian puts daemons (nginx is /usr/sbin/nginx), in case PATH lacks them.
_SEARCH_PATH = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin"])
_APT_ENV = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}


def _apt(*args: str) -> subprocess.CompletedProcess[str]:
    command = ["apt-get", *args]
    try:
        return subprocess.run(
            command, capture_output=True, text=True, timeout=600, env=_APT_ENV, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.fail(f"`{' '.join(command)}` failed: {exc}")


def ensure_tool(binary: str, package: str) -> str:
    """The path of ``binary``, installing Debian's ``package`` first if it is not there."""
    path = shutil.which(binary, path=_SEARCH_PATH)
    if path is not None:
        return path
    install = ("install", "-y", "--no-install-recommends", package)
    done = _apt(*install)
    if done.returncode != 0:  # a fresh machine may have no package lists yet
        updated = _apt("update")
        if updated.returncode != 0:
            pytest.fail(
                f"{binary} is not installed and `apt-get update` failed "
                f"(rc {updated.returncode}; no network or no root?): {updated.stderr[-500:]}"
            )
        done = _apt(*install)
    if done.returncode != 0:
        pytest.fail(
            f"{binary} is not installed and `apt-get install {package}` failed "
            f"(rc {done.returncode}): {done.stderr[-500:]}"
        )
    path = shutil.which(binary, path=_SEARCH_PATH)
    if path is None:
        pytest.fail(f"apt-get installed {package}, but {binary} is not on PATH")
    return path
