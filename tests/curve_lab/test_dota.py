"""The DoTA adapter against the shared annotation clips (skipped when they are absent)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from curve_core.features import CATEGORIES
from curve_lab import dota

DATA_DIR = dota.default_directory()
needs_data = pytest.mark.skipif(
    not (DATA_DIR / "clips").is_dir(),
    reason=f"DoTA clips not found at {DATA_DIR} (set {dota.ENV_VAR} to their directory)",
)


@pytest.fixture(scope="module")
def clips() -> list[dota.DotaClip]:
    return dota.load_clips(DATA_DIR)


@pytest.fixture(scope="module")
def index() -> list[dict]:
    return dota.load_index(DATA_DIR)


@needs_data
def test_loads_all_clips_and_matches_index(clips: list[dota.DotaClip], index: list[dict]) -> None:
    assert len(clips) == 63
    by_name = {row["clip"]: row for row in index}
    assert sorted(by_name) == [c.name for c in clips]
    for clip in clips:
        row = by_name[clip.name]
        assert clip.ego_involve == row["ego_involve"]
        assert (clip.anomaly_start, clip.anomaly_end) == (row["anomaly_start"], row["anomaly_end"])
        assert clip.num_frames == row["num_frames"]
        assert sum(bool(f.detections) for f in clip.frames) == row["frames_with_objects"]


@needs_data
def test_ego_involve_counts(clips: list[dota.DotaClip]) -> None:
    counts = Counter(c.ego_involve for c in clips)
    assert counts == {True: 32, False: 31}


@needs_data
def test_categories_mapped_and_boxes_in_image(clips: list[dota.DotaClip]) -> None:
    seen = Counter()
    for clip in clips:
        assert not clip.dropped  # the shipped clips only use mapped categories
        for frame in clip.frames:
            assert (frame.width, frame.height) == (1280, 720)
            for det in frame.detections:
                seen[det.category] += 1
                x_l, y_t, x_r, y_b = det.bbox
                assert 0 <= x_l <= x_r <= 1280 and 0 <= y_t <= y_b <= 720
    assert set(seen) <= set(CATEGORIES) - {"ego_car", "lane"}
    # README: car, truck, person, rider, motor -> car, ped, moto.
    assert set(seen) == {"car", "ped", "moto"}


@needs_data
def test_frame_ordering_and_empty_frames_kept(clips: list[dota.DotaClip]) -> None:
    for clip in clips:
        ids = [f.frame_index for f in clip.frames]
        assert ids == list(range(clip.num_frames))
        assert all(f.timestamp == pytest.approx(f.frame_index / 10) for f in clip.frames)
    assert any(not f.detections for c in clips for f in c.frames)


def _write_clip(path: Path, objects_by_frame: dict[int, list[dict]]) -> None:
    labels = [
        {"frame_id": fid, "accident_id": 0, "accident_name": "normal", "objects": objs}
        for fid, objs in objects_by_frame.items()
    ]
    clip = {
        "video_name": path.stem,
        "num_frames": len(labels),
        "ego_involve": True,
        "night": False,
        "anomaly_start": 1,
        "anomaly_end": 2,
        "accident_id": "1",
        "accident_name": "turning",
        "labels": labels,
    }
    path.write_text(json.dumps(clip), encoding="utf-8")


def test_mapping_drops_and_counts_unknown(tmp_path: Path) -> None:
    def obj(category: str, track: int) -> dict:
        return {"obj_track_id": track, "bbox": [1, 2, 30, 40], "category": category}

    clips_dir = tmp_path / "clips"
    clips_dir.mkdir()
    frames = {
        2: [obj("bus", 0), obj("traffic light", 1), obj("train", 2)],
        0: [],
        1: [obj("bike", 3), obj("rider", 4), obj("traffic sign", 5), obj("train", 6)],
    }
    _write_clip(clips_dir / "x.json", frames)
    (clip,) = dota.load_clips(tmp_path)
    assert [f.frame_index for f in clip.frames] == [0, 1, 2]  # sorted, empty frame kept
    assert clip.frames[0].detections == []
    assert [d.category for d in clip.frames[1].detections] == ["bicycle", "ped", "sign"]
    assert [d.category for d in clip.frames[2].detections] == ["car", "light"]
    assert clip.dropped == {"train": 2}
    assert clip.frames[2].detections[0].bbox == (1.0, 2.0, 30.0, 40.0)


def test_directory_from_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(dota.ENV_VAR, str(tmp_path))
    assert dota.default_directory() == tmp_path
    with pytest.raises(FileNotFoundError, match="CURVE_DOTA_DIR"):
        dota.load_clips()


def test_default_directory_is_next_to_repo(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(dota.ENV_VAR, raising=False)
    repo_root = Path(dota.__file__).resolve().parents[1]
    assert dota.default_directory() == (repo_root.parent / "shared" / "data" / "dota").resolve()
