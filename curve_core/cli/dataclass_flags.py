"""Command-line flags derived from a config dataclass: the dataclass is the one source of defaults.

    add_fields(parser, TrainConfig, ("lr", "epochs"), helps={"lr": "learning rate"})
    train = from_args(TrainConfig, args, ("lr", "epochs"))

A flag's help is ``field.metadata["help"]`` or ``helps[name]``; its default is the field's default,
shown by :class:`argparse.ArgumentDefaultsHelpFormatter`.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any


def _field_type(hint: Any) -> tuple[type, bool]:
    """``(scalar type, is_sequence)`` of a field's annotation (``X | None`` counts as ``X``)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _field_type(args[0])
    if origin in (tuple, list):
        return typing.get_args(hint)[0], True
    return hint, False


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise ValueError(f"field {f.name} has no default; it cannot be an optional flag")


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_fields(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    names: Sequence[str],
    helps: Mapping[str, str] | None = None,
) -> None:
    """Add one flag per field in ``names`` with the field's type and default."""
    hints = typing.get_type_hints(cls)
    by_name = {f.name: f for f in dataclasses.fields(cls)}
    for name in names:
        f = by_name[name]
        help_text = f.metadata.get("help") or (helps or {}).get(name)
        if not help_text:
            raise ValueError(f"no help text for {cls.__name__}.{name}")
        kind, many = _field_type(hints[name])
        default = _default(f)
        if kind is bool:
            parser.add_argument(
                flag(name), action=argparse.BooleanOptionalAction, default=default, help=help_text
            )
        elif many:
            parser.add_argument(flag(name), type=kind, nargs="+", default=default, help=help_text)
        else:
            parser.add_argument(flag(name), type=kind, default=default, help=help_text)


def from_args(cls: type, args: argparse.Namespace, names: Sequence[str], **extra: Any) -> Any:
    """``cls(**{name: args.name for name in names}, **extra)``; sequences become tuples."""
    values = {n: getattr(args, n) for n in names}
    values = {n: tuple(v) if isinstance(v, list) else v for n, v in values.items()}
    return cls(**values, **extra)
