"""The service's ``curve`` subcommands: ``serve`` and ``openapi``."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import TYPE_CHECKING

from curve_core.cli.command import Command

if TYPE_CHECKING:  # imported by the handler only: `curve --help` stays light
    from pydantic import ValidationError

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
    parser.add_argument(
        "--workers", type=int, default=None, help="worker processes (default: CURVE_WORKERS)"
    )


def _serve(args: argparse.Namespace) -> int:
    # Without the serve extra, `curve` says which extra to install (Command.extras).
    from pydantic import ValidationError

    from service.auth import AccessPolicy, KeyConfigError
    from service.main import create_app
    from service.server import serve, serve_workers
    from service.settings import Settings

    given = {
        "host": args.host,
        "port": args.port,
        "checkpoint": args.checkpoint,
        "workers": args.workers,
    }
    overrides = {key: value for key, value in given.items() if value is not None}
    try:
        settings = Settings(**overrides)  # the rest (and defaults for these) from CURVE_* variables
    except ValidationError as exc:  # a clear message and status 2, not a traceback
        log.error("invalid settings: %s", "; ".join(_setting_errors(exc)))
        return 2
    try:
        AccessPolicy.from_settings(settings)  # the keys, checked before any worker starts
    except KeyConfigError as exc:
        log.error("invalid API keys: %s", exc)
        return 2
    root = logging.getLogger()
    if root.level != logging.DEBUG:  # `curve -v` wins; else CURVE_LOG_LEVEL is the service's too
        level = settings.log_level.upper()
        root.setLevel(logging.DEBUG if level == "TRACE" else level)
    log.info("serving %s on %s:%d", settings.checkpoint, settings.host, settings.port)
    # Limits, timeouts, the drain on SIGTERM and several workers: service/server.py.
    if settings.workers > 1:
        return serve_workers(settings)
    return serve(create_app(settings), settings)


def _setting_errors(exc: ValidationError) -> list[str]:
    """``CURVE_NAME: message`` for each error of the settings (pydantic's own text otherwise)."""
    errors = []
    for error in exc.errors():
        field = "_".join(str(part) for part in error["loc"]).upper()
        message = error["msg"].removeprefix("Value error, ")
        errors.append(f"CURVE_{field}: {message}" if field else message)
    return errors


serve = Command(
    "serve",
    "serve the inference API (settings from CURVE_* variables)",
    _serve_arguments,
    _serve,
    ("serve",),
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
    ("serve",),
)
