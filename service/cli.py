"""The ``curve`` console script: the core subcommands plus ``serve`` and ``replay``."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import httpx

from curve_core.cli import add_command, build_parser, run

log = logging.getLogger(__name__)


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.main import create_app
    from service.settings import Settings

    given = {"host": args.host, "port": args.port, "checkpoint": args.checkpoint}
    overrides = {key: value for key, value in given.items() if value is not None}
    settings = Settings(**overrides)  # the rest (and defaults for these) from CURVE_* variables
    log.info("serving %s on %s:%d", settings.checkpoint, settings.host, settings.port)
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        timeout_graceful_shutdown=5,
    )
    return 0


def _replay(args: argparse.Namespace) -> int:
    from curve_client.replay import dota_frames, file_frames, latency_summary, replay, sim_frames

    if args.frames is not None:
        frames, what = file_frames(args.frames)
    elif args.dota is not None:
        frames, what = dota_frames(args.dota)
    else:
        frames, what = sim_frames(args.preset, args.seed, args.index)
    if not args.verbose:  # one line per request from httpx would drown the table
        logging.getLogger("httpx").setLevel(logging.WARNING)
    headers = {"X-API-Key": args.api_key} if args.api_key else {}
    out = sys.stdout  # the command's output: one line per frame

    out.write(f"# {what}: {len(frames)} frames -> {args.url} session {args.session}\n")
    with httpx.Client(base_url=args.url, headers=headers, timeout=args.timeout) as client:
        try:
            results = replay(
                client, args.session, frames, on_frame=lambda r: out.write(r.line() + "\n")
            )
        except httpx.HTTPError as exc:
            log.error("replay failed: %s", exc)
            return 1
    out.write(f"# {latency_summary(results)}\n")
    return 0


def add_service_commands(commands: argparse._SubParsersAction) -> None:
    serve = add_command(
        commands, "serve", "serve the inference API (settings from CURVE_* variables)", _serve
    )
    serve.add_argument("--host", default=None, help="bind address (CURVE_HOST, 127.0.0.1)")
    serve.add_argument("--port", type=int, default=None, help="port (CURVE_PORT, 8000)")
    serve.add_argument(
        "--checkpoint", type=Path, default=None, help="checkpoint (CURVE_CHECKPOINT)"
    )

    replay = add_command(commands, "replay", "replay a sequence against a running server", _replay)
    replay.add_argument("--url", default="http://127.0.0.1:8000", help="server base URL")
    replay.add_argument("--session", default="replay", help="session id to post to")
    replay.add_argument("--api-key", default=None, help="X-API-Key, when the server wants one")
    replay.add_argument("--timeout", type=float, default=10.0, help="seconds per request")
    source = replay.add_mutually_exclusive_group()
    source.add_argument("--dota", metavar="CLIP", help="a DoTA clip by name")
    source.add_argument("--frames", type=Path, help="a JSON file of API frame objects")
    replay.add_argument("--preset", default="source", help="generator preset (default: source)")
    replay.add_argument("--seed", type=int, default=0, help="generator seed")
    replay.add_argument("--index", type=int, default=0, help="which generated sequence")


def main(argv: Sequence[str] | None = None) -> int:
    parser, commands = build_parser()
    add_service_commands(commands)
    return run(parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
