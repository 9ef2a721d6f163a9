"""``curve sim``: generate a domain's sequences, flags parsed into :class:`SimConfig`.

    curve sim --preset source --set seed=1 --set num_sequences=200 --out seqs.jsonl

``--set FIELD=VALUE`` overrides any SimConfig field (``VALUE`` is JSON, e.g. ``"[1.5, 2.0]"`` or
``'{"clear_noon": 1}'``; a bare word is a string). ``--out`` writes one JSON object per line:
``{"label", "meta", "frames": [frame, ...]}`` with frames in the service's request schema.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np

from curve_core.cli.command import CommandError
from curve_core.frame_json import frame_to_json
from curve_lab.sim.config import PRESETS, SimConfig, get_preset
from curve_lab.sim.generate import generate_sequences

logger = logging.getLogger("curve_lab.sim")


# What --set may change: every field but the name, which is --preset's.
FIELDS = tuple(f.name for f in dataclasses.fields(SimConfig) if f.name != "name")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["seed=1", "camera_hfov_deg=[60, 90]"]`` -> SimConfig keyword overrides.

    Raises:
        CommandError: an item that is not ``FIELD=VALUE`` of a SimConfig field (it lists them).
    """
    out: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        if not sep or name not in FIELDS:
            raise CommandError(
                f"--set expects FIELD=VALUE with FIELD one of {', '.join(FIELDS)}; got {item!r}"
            )
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        value = tuple(value) if isinstance(value, list) else value
        out[name] = _checked(name, value, raw)
    return out


def _checked(name: str, value: Any, raw: str) -> Any:
    """``value`` if it is of the kind of the field's default (an int may stand for a float)."""
    default = getattr(SimConfig(), name)
    kind = type(default)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, kind) or isinstance(value, bool) is not isinstance(default, bool):
        example = json.dumps(list(default) if isinstance(default, tuple) else default)
        raise CommandError(
            f"--set {name}={raw}: {name} takes a JSON {kind.__name__} like {example}"
        )
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``curve sim`` (and ``python -m curve_lab.sim``)."""
    parser.add_argument("--preset", choices=sorted(PRESETS), default="source",
                        help="the domain whose SimConfig preset is the starting point")  # fmt: skip
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a SimConfig field (VALUE is JSON); repeatable; FIELD is "
                        f"one of {', '.join(FIELDS)}")  # fmt: skip
    parser.add_argument("--out", type=Path, default=None, help="write sequences as JSON lines")


def config_from_args(args: argparse.Namespace) -> SimConfig:
    try:
        return get_preset(args.preset, **parse_overrides(args.set))
    except (TypeError, ValueError) as exc:  # a value of the wrong kind, or inconsistent ones
        raise CommandError(f"--set: {exc}") from None


def run(args: argparse.Namespace) -> int:
    """Generate the sequences, optionally write them, print a JSON summary."""
    cfg = config_from_args(args)
    seqs = generate_sequences(cfg)
    labels = np.array([s.label for s in seqs])
    summary = {
        "preset": cfg.name,
        "sequences": len(seqs),
        "positive_ratio": float(labels.mean()),
        "detections_per_frame": float(np.mean([len(f.detections) for s in seqs for f in s.frames])),
        "config": cfg.to_dict(),
    }
    if args.out is not None:
        with args.out.open("w", encoding="utf-8") as fh:
            for s in seqs:
                frames = [frame_to_json(f) for f in s.frames]
                fh.write(json.dumps({"label": s.label, "meta": s.meta, "frames": frames}) + "\n")
        logger.info("wrote %d sequences to %s", len(seqs), args.out)
    sys.stdout.write(json.dumps(summary, indent=1) + "\n")
    return 0
