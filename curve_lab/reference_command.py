"""``curve reference``: recompute a checkpoint's drift reference without retraining.

The reference is what ``service/drift.py`` compares recent uncertainties with; this command
replays the validation episodes frame by frame, as the service answers them
(:mod:`curve_lab.reference`), and rewrites the checkpoint JSON's ``reference`` key (the
weights and their sha256 are untouched). Nothing heavy is imported until it runs.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from curve_core.cli.command import Command

log = logging.getLogger(__name__)


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint", type=Path, help="checkpoint stem (or its .json), rewritten in place"
    )
    parser.add_argument(
        "--data-seed",
        type=int,
        default=None,
        help="the benchmark's seed, validation episodes at seed + 10 (None: the "
        "checkpoint's provenance, else 0)",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="validation episodes replayed, one session each (None: as many as the "
        "checkpoint's validation split had windows, else 600)",
    )
    parser.add_argument(
        "--session-frames",
        type=int,
        default=None,
        help="frames per session, from each episode's start (None: the checkpoint's "
        "window T, as the replay client's sequences; 0: whole episodes)",
    )
    parser.add_argument(
        "--threads", type=int, default=None, help="torch intra-op threads (None: torch's)"
    )


def _run(args: argparse.Namespace) -> int:
    import torch

    from curve_lab.reference import recompute_reference

    if args.threads:
        torch.set_num_threads(args.threads)
    reference = recompute_reference(
        args.checkpoint, args.data_seed, args.episodes, args.session_frames
    )
    summary = {
        "n": reference["n"],
        "replay": reference["replay"],
        "uncertainty_mean": round(reference["uncertainty"]["mean"], 4),
        "frames_per_sample": reference["uncertainty"]["frames_per_sample"],
        "uncertainty_threshold": round(reference["uncertainty_threshold"], 4),
    }
    print(json.dumps(summary))
    return 0


reference = Command(
    "reference",
    "recompute a checkpoint's drift reference by replaying validation episodes as sessions",
    _arguments,
    _run,
    ("train",),
)
