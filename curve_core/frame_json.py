"""A :class:`~curve_core.features.Frame` as the API's JSON frame object, and back.

The one wire form of a frame: the request body of ``POST /v1/sessions/{id}/frames``, the items
of ``POST /v1/predict``, the lines ``curve sim --out`` writes and the frames ``curve replay``
posts.
"""

from __future__ import annotations

from typing import Any

from curve_core.features import Detection, Frame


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
