"""The ``curve`` command line: the model-side subcommands.

``service.cli`` adds the web-side subcommands (``serve``, ``replay``) to the same parser, so this
package never imports the web stack. Each subcommand registers itself with :func:`add_command`.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Sequence

Handler = Callable[[argparse.Namespace], int]


def build_parser() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    """The root parser and its subcommand registry, with the core subcommands added."""
    parser = argparse.ArgumentParser(prog="curve", description="CURVE collision-risk tools")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    return parser, commands


def add_command(
    commands: argparse._SubParsersAction, name: str, help_text: str, handler: Handler
) -> argparse.ArgumentParser:
    """Register a subcommand; the caller adds its arguments to the returned parser."""
    sub = commands.add_parser(name, help=help_text, description=help_text)
    sub.set_defaults(handler=handler)
    return sub


def run(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    return int(args.handler(args) or 0)


def main(argv: Sequence[str] | None = None) -> int:
    parser, _ = build_parser()
    return run(parser, argv)
