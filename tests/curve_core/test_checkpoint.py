import json
import os
import stat
from pathlib import Path

import pytest
import torch

from curve_core.checkpoint import (
    CheckpointError,
    checkpoint_paths,
    load_checkpoint,
    save_checkpoint,
)
from curve_core.model.curve import CurveModel
from tests.factories import state_dicts_equal


@pytest.fixture
def saved(tmp_path: Path, tiny_model: CurveModel) -> Path:
    save_checkpoint(tiny_model, tmp_path / "ck", meta={"metrics": {"test": {"auc": 0.5}}})
    return tmp_path / "ck"


def test_round_trip_is_bit_exact(saved: Path, tiny_model: CurveModel) -> None:
    loaded = load_checkpoint(saved)
    assert state_dicts_equal(loaded.model, tiny_model)
    assert not loaded.model.training
    assert loaded.config == tiny_model.config
    assert loaded.meta["metrics"] == {"test": {"auc": 0.5}}
    x, mask = torch.rand(2, 6, 15), torch.ones(2, 6, dtype=torch.bool)
    assert torch.equal(
        loaded.model.encode_frames(x, mask).embedding, tiny_model.encode_frames(x, mask).embedding
    )


@pytest.mark.parametrize("suffix", ["", ".json", ".safetensors"])
def test_any_of_the_three_names_loads(saved: Path, suffix: str) -> None:
    assert (
        load_checkpoint(str(saved) + suffix).sha256
        == json.loads(saved.with_suffix(".json").read_text())["sha256"]
    )


def test_a_flipped_byte_is_detected(saved: Path) -> None:
    _, weights = checkpoint_paths(saved)
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0x01
    weights.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="sha256"):
        load_checkpoint(saved)


def test_wrong_format_version_and_missing_files(saved: Path, tmp_path: Path) -> None:
    json_path, weights = checkpoint_paths(saved)
    doc = json.loads(json_path.read_text())
    json_path.write_text(json.dumps(doc | {"format_version": 99}))
    with pytest.raises(CheckpointError, match="format_version"):
        load_checkpoint(saved)
    json_path.write_text(json.dumps(doc))
    weights.unlink()
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(saved)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nothing")


def test_config_that_does_not_fit_the_weights_is_rejected(saved: Path) -> None:
    json_path, _ = checkpoint_paths(saved)
    doc = json.loads(json_path.read_text())
    doc["config"]["gcn_hidden"] += 1
    json_path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="do not fit"):
        load_checkpoint(saved)
    doc["config"]["colour"] = "red"
    json_path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="invalid config"):
        load_checkpoint(saved)


def test_weights_file_is_not_a_pickle(saved: Path) -> None:
    _, weights = checkpoint_paths(saved)
    header_len = int.from_bytes(weights.read_bytes()[:8], "little")
    header = json.loads(weights.read_bytes()[8 : 8 + header_len])
    assert "node_encoder.mu.weight" in header  # a safetensors header, readable as JSON


def test_files_are_written_0644_whatever_the_umask(tmp_path: Path, tiny_model: CurveModel) -> None:
    """A mounted checkpoint must be readable by the image's non-root user (uid 10001)."""
    previous = os.umask(0o077)  # the strictest a trainer's shell may have
    try:
        save_checkpoint(tiny_model, tmp_path / "strict")
    finally:
        os.umask(previous)
    for path in checkpoint_paths(tmp_path / "strict"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path
