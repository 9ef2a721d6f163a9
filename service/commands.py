"""The service's ``curve`` subcommands: ``serve`` and ``openapi``."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from curve_core.cli.command import Command

log = logging.getLogger(__name__)


def _serve_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default=None, help="bind address (default: CURVE_HOST)")
    parser.add_argument("--port", type=int, default=None, help="port (default: CURVE_PORT)")
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="checkpoint stem or .json (default: CURVE_CHECKPOINT)",
    )


def _serve(args: argparse.Namespace) -> int:
    try:
        from service.main import create_app
        from service.server import serve
        from service.settings import Settings
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        log.error("serving needs the serve extra (pip install -e '.[serve]'): %s", exc)
        return 2
    given = {"host": args.host, "port": args.port, "checkpoint": args.checkpoint}
    overrides = {key: value for key, value in given.items() if value is not None}
    settings = Settings(**overrides)  # the rest (and defaults for these) from CURVE_* variables
    log.info("serving %s on %s:%d", settings.checkpoint, settings.host, settings.port)
    # Limits, timeouts and the drain on SIGTERM: service/server.py.
    return serve(create_app(settings), settings)


serve = Command(
    "serve", "serve the inference API (settings from CURVE_* variables)", _serve_arguments, _serve
)


def _openapi_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "out",
        type=Path,
        nargs="?",
        default=Path("openapi.yaml"),
        help="where to write the OpenAPI document (YAML)",
    )


def _openapi(args: argparse.Namespace) -> int:
    from service.openapi import write_openapi

    write_openapi(args.out)
    log.info("wrote %s", args.out)
    return 0


openapi = Command(
    "openapi",
    "write the app's OpenAPI document (what /openapi.json serves)",
    _openapi_arguments,
    _openapi,
)
