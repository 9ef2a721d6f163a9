"""Command line: generate a domain's sequences, flags parsed into :class:`SimConfig`.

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

from curve_core.features import Frame
from curve_core.lab.sim.config import PRESETS, SimConfig, get_preset
from curve_core.lab.sim.generate import generate_sequences

logger = logging.getLogger("curve_core.lab.sim")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["seed=1", "camera_hfov_deg=[60, 90]"]`` -> SimConfig keyword overrides."""
    fields = {f.name: f for f in dataclasses.fields(SimConfig)}
    out: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        if not sep or name not in fields:
            raise SystemExit(f"--set expects FIELD=VALUE with a SimConfig field, got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[name] = tuple(value) if isinstance(value, list) else value
    return out


def config_from_args(argv: list[str] | None = None) -> tuple[SimConfig, argparse.Namespace]:
    parser = argparse.ArgumentParser(prog="python -m curve_core.lab.sim", description=__doc__)
    parser.add_argument("--preset", choices=sorted(PRESETS), default="source")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--out", type=Path, default=None, help="write sequences as JSON lines")
    args = parser.parse_args(argv)
    return get_preset(args.preset, **parse_overrides(args.set)), args


def frame_to_json(frame: Frame) -> dict[str, Any]:
    """A frame in the service's request schema (``POST /v1/sessions/{id}/frames`` body)."""
    return {
        "frame_index": frame.frame_index,
        "timestamp": frame.timestamp,
        "image": {"width": frame.width, "height": frame.height},
        "detections": [
            {"category": d.category, "bbox": list(d.bbox), "track_id": d.track_id, "score": d.score}
            for d in frame.detections
        ],
    }


def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    cfg, args = config_from_args(argv)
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


if __name__ == "__main__":
    main()
