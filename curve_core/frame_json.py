"""A :class:`~curve_core.features.Frame` as the API's JSON frame object, and back.

The one wire form of a frame: the request body of ``POST /v1/sessions/{id}/frames``, the items
of ``POST /v1/predict``, the lines ``curve sim --out`` writes and the frames ``curve replay``
posts.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from curve_core.features import Detection, Frame

SYNTHETIC_CATEGORIES = ("car", "car", "car", "moto", "bicycle", "ped", "light", "sign")


def frame_to_json(frame: Frame) -> dict[str, Any]:
    """A ``curve_core`` frame as the API's frame object."""
    return {
        "frame_index": int(frame.frame_index),
        "timestamp": None if frame.timestamp is None else float(frame.timestamp),
        "image": {"width": int(frame.width), "height": int(frame.height)},
        "detections": [
            {
                "category": d.category,
                "bbox": [float(v) for v in d.bbox],
                "track_id": None if d.track_id is None else int(d.track_id),
                "score": None if d.score is None else float(d.score),
            }
            for d in frame.detections
        ],
    }


def frame_from_json(data: dict[str, Any]) -> Frame:
    """The inverse of :func:`frame_to_json`."""
    return Frame(
        width=int(data["image"]["width"]),
        height=int(data["image"]["height"]),
        detections=[
            Detection(d["category"], tuple(d["bbox"]), d.get("track_id"), d.get("score"))
            for d in data.get("detections", [])
        ],
        frame_index=int(data["frame_index"]),
        timestamp=data.get("timestamp"),
    )


def synthetic_frame(rng: np.random.Generator, index: int, detections: int) -> dict[str, Any]:
    """A plausible 1280x720 detector frame (JSON form) with ``detections`` boxes inside the
    image, below the horizon: the payload of load tests and benchmarks."""
    w = rng.uniform(20, 300, detections)
    h = rng.uniform(20, 200, detections)
    x = rng.uniform(0, 1280 - w)
    y = rng.uniform(200, 720 - h)
    cats = rng.choice(SYNTHETIC_CATEGORIES, detections)
    return {
        "frame_index": index,
        "timestamp": index / 10,
        "image": {"width": 1280, "height": 720},
        "detections": [
            {"category": str(c), "bbox": [float(a), float(b), float(a + dw), float(b + dh)],
             "track_id": k, "score": 0.9}
            for k, (c, a, b, dw, dh) in enumerate(zip(cats, x, y, w, h, strict=True))
        ],
    }  # fmt: skip
