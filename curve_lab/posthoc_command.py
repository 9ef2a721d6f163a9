"""``curve posthoc``: fit saved run models' calibration and shift density; ship one of them.

See :mod:`curve_lab.finalise`. Nothing heavy is imported until the command runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from curve_core.cli.command import Command


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "models",
        type=Path,
        nargs="*",
        default=[],
        help="run models saved by curve evaluate (parts/*/models/*.json), fitted in place",
    )
    parser.add_argument(
        "--ship",
        type=Path,
        nargs=2,
        metavar=("MODEL", "OUT"),
        default=None,
        help="write the service checkpoint OUT from the fitted run model MODEL",
    )
    parser.add_argument(
        "--last-layer",
        type=Path,
        nargs=2,
        metavar=("MODEL", "PART"),
        default=None,
        help="refit MODEL's output layer on cue-balanced copies of its training split "
        "(deep feature reweighting) and save it, with its report, as the part PART",
    )
    parser.add_argument(
        "--dota",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="with --ship: measure the DoTA zero-shot figure",
    )
    parser.add_argument(
        "--threads", type=int, default=None, help="torch intra-op threads (None: torch's)"
    )


def _run(args: argparse.Namespace) -> int:
    import torch

    from curve_lab.finalise import Benchmarks, last_layer_model, posthoc_models, ship

    if args.threads:
        torch.set_num_threads(args.threads)
    if not args.models and args.ship is None and args.last_layer is None:
        raise SystemExit(
            "curve posthoc: give run models to fit, --last-layer MODEL PART or --ship MODEL OUT"
        )
    benchmarks = Benchmarks()  # generated once for every model of the same protocol
    posthoc_models(args.models, benchmarks)
    if args.last_layer is not None:
        last_layer_model(*args.last_layer, benchmarks=benchmarks)
    if args.ship is not None:
        ship(args.ship[0], args.ship[1], dota=args.dota, benchmarks=benchmarks)
    return 0


posthoc = Command(
    "posthoc",
    "fit saved run models' calibration and shift density, and ship one as a checkpoint",
    _arguments,
    _run,
    ("train",),
)
