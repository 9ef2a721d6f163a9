"""Print, as lock lines with their marker, what this environment's packages require only on an
older Python 3.11 release than the one resolving the lock.

``pip freeze`` writes what is installed here, so a lock resolved on Python 3.11.7 leaves out
redis's ``async-timeout`` (``python_full_version < "3.11.3"``), which Debian 12's python3 (3.11.2)
needs. Run by lock.sh inside the lock's virtualenv; each pin is the version pip picks now.
"""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.metadata import distributions

from pip._vendor.packaging.requirements import Requirement  # pip's copy: no extra install

OLDEST = {"python_full_version": "3.11.0", "python_version": "3.11"}


def older_only() -> dict[str, Requirement]:
    installed = {d.metadata["Name"].lower() for d in distributions()}
    found: dict[str, Requirement] = {}
    for dist in distributions():
        for line in dist.requires or []:
            req = Requirement(line)
            if req.marker is None or "extra" in str(req.marker):
                continue
            older = not req.marker.evaluate() and req.marker.evaluate(OLDEST)
            if older and req.name.lower() not in installed:
                found[req.name.lower()] = req
    return found


def pinned(req: Requirement) -> str:
    """``name==version`` of what pip would install for ``req`` now (a dry run)."""
    spec = f"{req.name}{req.specifier}"
    report = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--dry-run", "--no-deps",
         "--ignore-installed", "--report", "-", spec],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    (item,) = json.loads(report)["install"]
    return f"{item['metadata']['name']}=={item['metadata']['version']}"


for _, req in sorted(older_only().items()):
    print(f"{pinned(req)} ; {req.marker}")
