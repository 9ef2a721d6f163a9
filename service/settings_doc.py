"""The settings table of docs/service.md, generated from :class:`~service.settings.Settings`.

    python -m service.settings_doc docs/service.md   # (make docs) rewrites the marked section

A test keeps docs/service.md equal to what this renders, so a default cannot drift.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from service.settings import DEFAULT_CHECKPOINT, Settings

START, END = "<!-- settings:start -->", "<!-- settings:end -->"
REPO = DEFAULT_CHECKPOINT.parent.parent


def env_name(field: str) -> str:
    return f"{Settings.model_config['env_prefix']}{field.upper()}"


def _default(value: Any) -> str:
    if isinstance(value, Path):
        return f"`{value.relative_to(REPO)}`" if value.is_relative_to(REPO) else f"`{value}`"
    if value == ():
        return "unset"
    return f"`{value}`"


def settings_table() -> str:
    """One Markdown row per setting: variable, default, meaning."""
    rows = ["| variable | default | meaning |", "| --- | --- | --- |"]
    for name, field in Settings.model_fields.items():
        rows.append(f"| `{env_name(name)}` | {_default(field.default)} | {field.description} |")
    return "\n".join(rows)


def with_table(text: str) -> str:
    """``text`` with the section between the settings markers replaced by the table."""
    head, sep, rest = text.partition(START)
    _, sep_end, tail = rest.partition(END)
    if not sep or not sep_end:
        raise ValueError(f"no {START} ... {END} section")
    return f"{head}{START}\n{settings_table()}\n{END}{tail}"


if __name__ == "__main__":
    target = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/service.md")
    target.write_text(with_table(target.read_text()))
