"""The Redis store's Lua scripts, read from ``service/store/lua/*.lua`` (package data), called by
the names their header declares.

Each file declares its keys and arguments in two header lines::

    -- KEYS: session
    -- ARGV: frame_index window_frames ... frames...

A trailing ``...`` marks the last argument as variadic (zero or more values). A call names every
key and argument (:meth:`LuaScript.bind`); a missing or unknown name is a ``ValueError`` before
anything is sent, so the Python side and the Lua side cannot drift apart by position.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib.resources import files
from typing import Any

_HEADER = {"KEYS": "-- KEYS:", "ARGV": "-- ARGV:"}


@dataclass(frozen=True)
class LuaScript:
    """One script: its source, its SHA1 (what ``EVALSHA`` names) and its declared names."""

    name: str
    source: str
    keys: tuple[str, ...]
    args: tuple[str, ...]
    variadic: str | None  # the last argument's name when it takes any number of values

    @property
    def sha(self) -> str:
        return hashlib.sha1(self.source.encode()).hexdigest()

    @classmethod
    def parse(cls, name: str, source: str) -> LuaScript:
        declared: dict[str, list[str]] = {}
        for line in source.splitlines():
            for part, prefix in _HEADER.items():
                if line.startswith(prefix):
                    declared[part] = line[len(prefix) :].split()
        if set(declared) != set(_HEADER):
            raise ValueError(f"{name}.lua declares no '-- KEYS:' or no '-- ARGV:' line")
        args, variadic = declared["ARGV"], None
        if args and args[-1].endswith("..."):
            variadic = args.pop()[: -len("...")]
        return cls(name, source, tuple(declared["KEYS"]), tuple(args), variadic)

    def bind(
        self, keys: Mapping[str, str], args: Mapping[str, Any], rest: Iterable[Any] = ()
    ) -> tuple[list[str], list[Any]]:
        """``(KEYS, ARGV)`` in the declared order; ``rest`` fills the variadic argument."""
        for part, given, wanted in (("keys", keys, self.keys), ("arguments", args, self.args)):
            if set(given) != set(wanted):
                raise ValueError(
                    f"{self.name}.lua takes {part} {', '.join(wanted) or 'none'}; got "
                    f"{', '.join(sorted(given)) or 'none'}"
                )
        values = [args[name] for name in self.args]
        extra = list(rest)
        if extra and self.variadic is None:
            raise ValueError(f"{self.name}.lua takes no variadic argument")
        return [keys[name] for name in self.keys], values + extra


def load(name: str) -> LuaScript:
    """``service/store/lua/<name>.lua``, parsed."""
    source = files("service.store").joinpath("lua", f"{name}.lua").read_text(encoding="utf-8")
    return LuaScript.parse(name, source)
