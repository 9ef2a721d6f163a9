"""The clients' ``curve`` subcommands: ``replay`` and ``loadtest``."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from curve_core.cli.command import Command, CommandError
from curve_core.cli.dataclass_flags import add_fields, from_args

log = logging.getLogger(__name__)


def _replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="server base URL")
    parser.add_argument("--session", default="replay", help="session id to post to")
    parser.add_argument("--api-key", default=None, help="X-API-Key, when the server wants one")
    parser.add_argument("--timeout", type=float, default=15.0, help="seconds per request")
    parser.add_argument(
        "--retries", type=int, default=4, help="retries of a 429 or 503 (after Retry-After)"
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--dota", metavar="CLIP", default=None, help="a DoTA clip by name")
    source.add_argument(
        "--frames",
        type=Path,
        default=None,
        help="a JSON file of frame objects, or the JSON lines of `curve sim --out`",
    )
    parser.add_argument(
        "--preset", default="source", help="generator preset (without --dota/--frames)"
    )
    parser.add_argument(
        "--keep",
        action="store_true",
        help="leave the session on the server afterwards (to open it in /ui/sessions/SESSION)",
    )
    parser.add_argument("--seed", type=int, default=0, help="generator seed")
    parser.add_argument(
        "--index", type=int, default=0, help="which sequence: generated, or of a JSON-lines file"
    )


def _replay(args: argparse.Namespace) -> int:
    import httpx

    from curve_client import CurveClient, ProblemError, RetryPolicy
    from curve_client.replay import dota_frames, file_frames, latency_summary, replay, sim_frames

    if not args.verbose:  # the generator's summary, and a line per request, would drown the table
        for name in ("curve_lab.sim", "httpx"):
            logging.getLogger(name).setLevel(logging.WARNING)
    try:
        if args.frames is not None:
            frames, what = file_frames(args.frames, args.index)
        elif args.dota is not None:
            frames, what = dota_frames(args.dota)
        else:
            frames, what = sim_frames(args.preset, args.seed, args.index)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.retries < 0:
        raise CommandError(f"--retries must be 0 or more, got {args.retries}")
    out = sys.stdout  # the command's output: one line per frame
    out.write(f"# {what}: {len(frames)} frames -> {args.url} session {args.session}\n")
    retry = RetryPolicy(attempts=args.retries + 1)
    with CurveClient(args.url, api_key=args.api_key, timeout=args.timeout, retry=retry) as client:
        try:
            results = replay(
                client,
                args.session,
                frames,
                on_frame=lambda r: out.write(r.line() + "\n"),
                delete_after=not args.keep,
            )
        except httpx.ConnectError as exc:
            raise CommandError(
                f"no server at {args.url} ({exc}): start one (`make serve`) or pass --url"
            ) from None
        except (ProblemError, httpx.HTTPError) as exc:
            log.error("replay failed: %s", exc)
            return 1
    out.write(f"# {latency_summary(results)}\n")
    return 0


replay = Command(
    "replay", "replay a sequence against a running server", _replay_arguments, _replay, ("client",)
)


LOAD_FIELDS = (
    "url", "sessions", "frames", "detections", "rate", "processes", "include_graph",
    "timeout_s", "retries", "seed", "prefix",
)  # fmt: skip
LOAD_HELPS = {
    "url": "server base URL (loopback only: the load is real)",
    "sessions": "concurrent sessions, each a stream of frames posted in order",
    "frames": "frames each session posts",
    "detections": "detections per frame",
    "rate": "total frames/s, open loop (latency from the scheduled send); unset: closed loop",
    "processes": "client processes (one httpx process tops out near 500-600 requests/s)",
    "include_graph": "ask for the graph in every answer",
    "timeout_s": "seconds per request",
    "retries": "retries of a 429 or 503 after its Retry-After (0: each counts as an error); "
    "latency then includes them",
    "seed": "payload seed (and part of the session ids)",
    "prefix": "session id prefix",
}


def _loadtest_arguments(parser: argparse.ArgumentParser) -> None:
    from curve_client.loadtest import LoadConfig

    add_fields(parser, LoadConfig, LOAD_FIELDS, LOAD_HELPS)
    parser.add_argument("--server-pid", type=int, action="append", default=[],
                        help="a server process to charge CPU to (repeatable)")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _loadtest(args: argparse.Namespace) -> int:
    import json

    import httpx

    from curve_client.loadtest import LoadConfig, report_lines, run

    config = from_args(LoadConfig, args, LOAD_FIELDS)
    if config.retries < 0:
        raise CommandError(f"--retries must be 0 or more, got {config.retries}")
    try:
        summary = run(config, server_pids=args.server_pid or None, quiet=args.json)
    except httpx.ConnectError as exc:
        raise CommandError(
            f"no server at {config.url} ({exc}): start one (`make serve`) or pass --url"
        ) from None
    text = json.dumps(summary, indent=1) if args.json else "\n".join(report_lines(summary))
    sys.stdout.write(text + "\n")
    return 0 if summary["ok"] else 1


loadtest = Command(
    "loadtest", "load a running server with many sessions (httpx, several processes)",
    _loadtest_arguments, _loadtest, ("client",),
)  # fmt: skip
