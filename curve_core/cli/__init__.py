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

from curve_core.cli.command import Command, CommandError
from curve_core.cli.extras import extra_requirements, install_hint, missing_extras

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


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each flag's default, shown once: not when its help already says what the default is
    (``(default: CURVE_PORT)``), nor when there is none to show (``None``)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.default is None or "default" in text:
            return text
        return super()._get_help_string(action)


def chosen_command(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (its first word that is not a flag)."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: Sequence[str], commands: Sequence[Command]) -> argparse.ArgumentParser:
    """The root parser; only the subcommand named in ``argv`` gets its flags (lazy imports)."""
    parser = argparse.ArgumentParser(
        prog="curve", description="CURVE collision-risk tools: model, lab, service and clients."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = chosen_command(argv)
    for command in commands:
        description = command.help
        if command.name == chosen and (missing := missing_extras(DISTRIBUTION, command.extras)):
            description += f"; {_needs(missing)}"
        sub = subparsers.add_parser(
            command.name,
            help=command.help,
            description=description,
            formatter_class=HelpFormatter,
        )
        if command.name == chosen:
            command.add_arguments(sub)
            sub.set_defaults(handler=command.run)
    return parser


def _needs(missing: dict[str, list[str]], error: ModuleNotFoundError | None = None) -> str:
    """``needs the train extra (scikit-learn, tqdm not installed): <how to install it>``."""
    names = ", ".join(sorted({n for names in missing.values() for n in names}))
    cause = f"; {error}" if error is not None else ""
    plural = "s" if len(missing) > 1 else ""
    return (
        f"needs the {' and '.join(missing)} extra{plural} ({names} not installed{cause}): "
        + install_hint(DISTRIBUTION, list(missing))
    )


def _missing_extra(command: Command | None, error: ModuleNotFoundError) -> str | None:
    """What to install, when ``error`` comes from an extra that is not installed."""
    if command is None:
        return None
    # A command that declares no extras may still import one: then any missing one is named.
    extras = command.extras or tuple(extra_requirements(DISTRIBUTION))
    missing = missing_extras(DISTRIBUTION, extras)
    if not missing:
        return None  # not a missing extra: a real bug, whose traceback is wanted
    return _needs(missing, error)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``curve``; a user error or a missing extra is one line on stderr and exit status 2."""
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    commands = discover()
    name = chosen_command(argv)
    command = next((c for c in commands if c.name == name), None)
    try:
        args = build_parser(argv, commands).parse_args(argv)
        logging.basicConfig(
            level=logging.DEBUG if args.verbose else logging.INFO,
            format=LOG_FORMAT,
        )
        return int(args.handler(args) or 0)
    except CommandError as error:
        message = str(error)
    except ModuleNotFoundError as error:
        found = _missing_extra(command, error)
        if found is None:
            raise
        message = found
    sys.stderr.write(f"curve {name}: error: {message}\n")
    return 2
