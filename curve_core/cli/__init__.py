"""The ``curve`` command: one parser, its subcommands found through entry points.

Every package that adds subcommands registers :class:`Command` objects under the
``curve.commands`` entry-point group (``pyproject.toml``): the lab (``train``, ``evaluate``, ...),
the service (``serve``, ``openapi``) and the clients (``replay``). The core therefore imports
neither of them, and ``curve --help`` imports only the small command modules: a subcommand's
flags are built, and its heavy modules imported, only when that subcommand is chosen.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, entry_points, version

from curve_core.cli.command import Command

ENTRY_POINT_GROUP = "curve.commands"
# The root logger's format (``curve serve`` sets it again in each of its worker processes).
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
DISTRIBUTION = "curve-risk"


def discover() -> list[Command]:
    """Every registered subcommand, sorted by name (a broken plug-in fails loudly).

    A subcommand whose top-level package is not installed is left out: the serving image ships
    the core and the service without the lab, and its ``curve --help`` lists only what it can run.
    """
    commands = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            command = ep.load()
        except ModuleNotFoundError as err:
            if err.name and (ep.module + ".").startswith(err.name + "."):
                continue  # the command's own package is absent, not one of its imports
            raise
        if not isinstance(command, Command) or command.name != ep.name:
            raise TypeError(f"entry point {ep.name} = {ep.value} is not a Command named {ep.name}")
        commands.append(command)
    return sorted(commands, key=lambda c: c.name)


def _version() -> str:
    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown"


def build_parser(argv: Sequence[str], commands: Sequence[Command]) -> argparse.ArgumentParser:
    """The root parser; only the subcommand named in ``argv`` gets its flags (lazy imports)."""
    parser = argparse.ArgumentParser(
        prog="curve", description="CURVE collision-risk tools: model, lab, service and clients."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for command in commands:
        sub = subparsers.add_parser(
            command.name,
            help=command.help,
            description=command.help,
            formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        )
        if command.name == chosen:
            command.add_arguments(sub)
            sub.set_defaults(handler=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(argv, discover()).parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format=LOG_FORMAT,
    )
    return int(args.handler(args) or 0)
