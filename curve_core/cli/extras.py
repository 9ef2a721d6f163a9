"""Which of a command's extras are not installed, read from the distribution's own metadata."""

from __future__ import annotations

import re
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, distribution, requires

# `name[extras] (>=1.0) ; extra == "x"`: the distribution name, then the extra of the marker.
_NAME = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)")
_EXTRA = re.compile(r"""extra\s*==\s*["']([^"']+)["']""")


def extra_requirements(dist: str) -> dict[str, list[str]]:
    """``{extra: [distribution names]}`` of ``dist``'s optional dependencies."""
    out: dict[str, list[str]] = {}
    for requirement in requires(dist) or []:
        name, extra = _NAME.match(requirement), _EXTRA.search(requirement)
        if name and extra and name.group(1) != dist:  # `dev` names the project itself too
            out.setdefault(extra.group(1), []).append(name.group(1))
    return out


def _installed(name: str) -> bool:
    try:
        distribution(name)
    except PackageNotFoundError:
        return False
    return True


def missing_extras(dist: str, extras: Sequence[str]) -> dict[str, list[str]]:
    """The extras among ``extras`` with a requirement that is not installed, and those."""
    wanted = extra_requirements(dist)
    missing = {e: [n for n in wanted.get(e, []) if not _installed(n)] for e in extras}
    return {e: names for e, names in missing.items() if names}


def install_hint(dist: str, extras: Sequence[str]) -> str:
    joined = ",".join(extras)
    return f"`make install` installs every extra (or: pip install '{dist}[{joined}]')"
