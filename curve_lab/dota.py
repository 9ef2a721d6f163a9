"""DoTA annotation clips (real dash-cam accidents) as :class:`~curve_core.features.Frame` lists.

The clips are described in ``data/dota/README.md`` of the shared directory: per-clip JSON with one
entry per 10 fps frame on a 1280x720 image and BDD100K-style categories. This module maps those
categories to the model's vocabulary and keeps every frame, including frames without objects
(DoTA annotates objects only inside the anomaly window; whether that leaks a label is the
caller's concern, see the README's caveats).

The directory is, in order of precedence: the ``directory`` argument, the ``CURVE_DOTA_DIR``
environment variable, ``<repo root>/../shared/data/dota`` (the repo root is the parent of
``curve_lab/``).
"""

from __future__ import annotations

import json
import logging
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from curve_core.features import Detection, Frame

logger = logging.getLogger(__name__)

DOTA_WIDTH, DOTA_HEIGHT = 1280, 720
ENV_VAR = "CURVE_DOTA_DIR"

# BDD100K names (as used by DoTA) to the model's categories.
CATEGORY_MAP: dict[str, str] = {
    "car": "car",
    "truck": "car",
    "bus": "car",
    "motor": "moto",
    "motorcycle": "moto",
    "bike": "bicycle",
    "bicycle": "bicycle",
    "person": "ped",
    "pedestrian": "ped",
    "rider": "ped",
    "traffic light": "light",
    "traffic sign": "sign",
}


@dataclass
class DotaClip:
    """One annotated DoTA video; ``frames[k].frame_index`` is DoTA's ``frame_id``.

    ``anomaly_start``/``anomaly_end`` delimit the anomaly window ``[start, end)`` in frame ids;
    ``dropped`` counts objects whose category has no mapping, by original category name.
    """

    name: str
    ego_involve: bool
    night: bool
    anomaly_start: int
    anomaly_end: int
    accident_name: str
    frames: list[Frame]
    dropped: Counter[str] = field(default_factory=Counter)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return len(self.frames)


def default_directory() -> Path:
    """``$CURVE_DOTA_DIR`` if set, else ``<repo root>/../shared/data/dota``."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env)
    repo_root = Path(__file__).resolve().parents[1]
    return (repo_root / ".." / "shared" / "data" / "dota").resolve()


def _resolve(directory: str | os.PathLike[str] | None) -> Path:
    return Path(directory) if directory is not None else default_directory()


def _detection(obj: dict[str, Any], dropped: Counter[str]) -> Detection | None:
    raw = str(obj.get("category", ""))
    category = CATEGORY_MAP.get(raw.lower())
    if category is None:
        dropped[raw] += 1
        return None
    x_l, y_t, x_r, y_b = (float(v) for v in obj["bbox"])
    track = obj.get("obj_track_id")
    return Detection(category, (x_l, y_t, x_r, y_b), None if track is None else int(track))


def load_clip(path: str | os.PathLike[str]) -> DotaClip:
    """Read one ``clips/<clip>.json``.

    Frames are sorted by ``frame_id``; timestamps are ``frame_id / 10`` (DoTA is 10 fps).
    Objects of unmapped categories are dropped and counted in ``DotaClip.dropped``.
    """
    path = Path(path)
    with path.open(encoding="utf-8") as fh:
        data = json.load(fh)
    dropped: Counter[str] = Counter()
    frames = []
    for label in sorted(data["labels"], key=lambda lab: int(lab["frame_id"])):
        fid = int(label["frame_id"])
        dets = [d for d in (_detection(o, dropped) for o in label.get("objects", [])) if d]
        frames.append(Frame(DOTA_WIDTH, DOTA_HEIGHT, dets, frame_index=fid, timestamp=fid / 10.0))
    if dropped:
        logger.info("%s: dropped objects of unmapped categories %s", path.name, dict(dropped))
    skip = {"labels", "video_name", "ego_involve", "night", "anomaly_start", "anomaly_end"}
    return DotaClip(
        name=str(data.get("video_name", path.stem)),
        ego_involve=bool(data["ego_involve"]),
        night=bool(data.get("night", False)),
        anomaly_start=int(data["anomaly_start"]),
        anomaly_end=int(data["anomaly_end"]),
        accident_name=str(data.get("accident_name", "")),
        frames=frames,
        dropped=dropped,
        meta={k: v for k, v in data.items() if k not in skip},
    )


def load_index(directory: str | os.PathLike[str] | None = None) -> list[dict[str, Any]]:
    """The rows of ``INDEX.json`` (one per clip)."""
    with (_resolve(directory) / "INDEX.json").open(encoding="utf-8") as fh:
        return list(json.load(fh))


def load_clips(directory: str | os.PathLike[str] | None = None) -> list[DotaClip]:
    """All clips of ``<directory>/clips``, sorted by name.

    Raises:
        FileNotFoundError: the directory (or its ``clips/``) does not exist.
    """
    clips_dir = _resolve(directory) / "clips"
    if not clips_dir.is_dir():
        raise FileNotFoundError(f"no DoTA clips directory at {clips_dir} (set {ENV_VAR})")
    clips = [load_clip(p) for p in sorted(clips_dir.glob("*.json"))]
    total = sum((c.dropped for c in clips), Counter())
    if total:
        logger.info("DoTA: dropped %d objects of unmapped categories %s", total.total(), total)
    return clips
