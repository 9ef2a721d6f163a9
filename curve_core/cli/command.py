"""What a ``curve`` subcommand is: a name, a one-line help, its flags and its handler.

Command modules import nothing heavy at module level (the root ``curve --help`` loads every one
of them); ``add_arguments`` and ``run`` import what they need when that subcommand is chosen.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Command:
    """One ``curve`` subcommand, registered under the ``curve.commands`` entry-point group.

    ``extras`` are the optional dependency sets (``pyproject.toml``) its flags or its run may
    import: when one of those imports fails, ``curve`` says which extra to install instead of
    showing the traceback.
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    extras: tuple[str, ...] = ()


class CommandError(Exception):
    """A mistake in what the user asked for; the message says how to fix it.

    ``curve`` prints it on one line (``curve NAME: error: ...``, argparse's form) and exits 2.
    """
