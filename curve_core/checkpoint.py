"""Checkpoints: safetensors weights plus a JSON description, verified by sha256; no pickle.

A checkpoint ``weights/curve-v1`` is two files:

- ``curve-v1.safetensors``: the ``state_dict`` tensors;
- ``curve-v1.json``: ``format_version``, ``name``, ``version``, ``weights_file``, ``sha256`` of the
  weights file, ``config`` (:class:`CurveConfig`), ``tau``, and whatever metadata the writer
  adds (``provenance``, ``metrics``, ``baselines``, ``ablations``, ``reference``, ...).
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel

FORMAT_VERSION = 1
# Mode of the files a checkpoint is written as: owner rw, group and others r.
WEIGHTS_MODE = 0o644
log = logging.getLogger(__name__)


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, corrupted, or of an unsupported format."""


@dataclass
class Checkpoint:
    """A loaded, verified checkpoint: the model in eval mode and its JSON metadata."""

    model: CurveModel
    config: CurveConfig
    meta: dict[str, Any]
    sha256: str
    json_path: Path

    @property
    def name(self) -> str:
        return str(self.meta.get("name", "curve"))

    @property
    def version(self) -> str:
        return str(self.meta.get("version", "0"))


def checkpoint_paths(path: str | Path) -> tuple[Path, Path]:
    """``weights/curve-v1`` (or its ``.json`` / ``.safetensors``) -> (json path, weights path)."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".json", ".safetensors") else path
    return stem.with_name(stem.name + ".json"), stem.with_name(stem.name + ".safetensors")


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_checkpoint(
    model: CurveModel,
    path: str | Path,
    *,
    name: str = "curve",
    version: str = "1.0.0",
    meta: dict[str, Any] | None = None,
) -> Checkpoint:
    """Write ``<path>.safetensors`` and ``<path>.json``; returns the checkpoint as written."""
    json_path, weights_path = checkpoint_paths(path)
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(weights_path), metadata={"format_version": str(FORMAT_VERSION)})
    sha = file_sha256(weights_path)
    document = {
        **(meta or {}),
        "format_version": FORMAT_VERSION,
        "name": name,
        "version": version,
        "weights_file": weights_path.name,
        "sha256": sha,
        "config": model.config.to_dict(),
        "tau": model.config.tau,
    }
    json_path.write_text(json.dumps(document, indent=2, sort_keys=False) + "\n")
    # Readable by everyone, whatever the umask or safetensors' own file mode (0600): a mounted
    # checkpoint must be readable by the image's non-root user (docs/deploy.md).
    for written in (weights_path, json_path):
        written.chmod(WEIGHTS_MODE)
    log.info("saved checkpoint %s (sha256 %s)", json_path, sha[:12])
    return Checkpoint(model, model.config, document, sha, json_path)


def read_checkpoint_json(path: str | Path) -> dict[str, Any]:
    """The JSON half of a checkpoint, checked for format version and required keys."""
    json_path, _ = checkpoint_paths(path)
    try:
        document = json.loads(json_path.read_text())
    except FileNotFoundError as exc:
        raise CheckpointError(f"checkpoint description not found: {json_path}") from exc
    except json.JSONDecodeError as exc:
        raise CheckpointError(
            f"checkpoint description {json_path} is not valid JSON: {exc}"
        ) from exc
    if document.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {json_path} has format_version {document.get('format_version')!r}; "
            f"this code reads version {FORMAT_VERSION}"
        )
    missing = [k for k in ("sha256", "config", "weights_file") if k not in document]
    if missing:
        raise CheckpointError(f"checkpoint {json_path} lacks keys {missing}")
    return document


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load and verify a checkpoint; the model comes back in eval mode.

    Raises:
        CheckpointError: missing files, a sha256 mismatch, an unknown format or config
            version, or weights that do not fit the configured model.
    """
    json_path, _ = checkpoint_paths(path)
    document = read_checkpoint_json(json_path)
    weights_path = json_path.with_name(document["weights_file"])
    if not weights_path.is_file():
        raise CheckpointError(f"checkpoint weights not found: {weights_path}")
    sha = file_sha256(weights_path)
    if sha != document["sha256"]:
        raise CheckpointError(
            f"checkpoint weights {weights_path} do not match their sha256: "
            f"expected {document['sha256']}, found {sha} (corrupted or replaced file)"
        )
    try:
        config = CurveConfig.from_dict(document["config"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {json_path} has an invalid config: {exc}") from exc
    if "tau" in document and document["tau"] != config.tau:
        raise CheckpointError(f"checkpoint {json_path}: tau {document['tau']} != config.tau")
    model = CurveModel(config)
    try:
        state = load_file(str(weights_path))
        model.load_state_dict(state, strict=True)
    except (SafetensorError, RuntimeError) as exc:
        raise CheckpointError(
            f"checkpoint weights {weights_path} do not fit the model: {exc}"
        ) from exc
    model.eval()
    return Checkpoint(model, config, document, sha, json_path)


def update_checkpoint_meta(path: str | Path, **keys: Any) -> None:
    """Add or replace top-level metadata keys of a checkpoint's JSON (the weights and their
    sha256 are untouched); the structural keys cannot be overwritten this way."""
    json_path, _ = checkpoint_paths(path)
    document = read_checkpoint_json(json_path)
    protected = {"format_version", "sha256", "config", "weights_file", "tau", "name", "version"}
    if clash := sorted(protected & set(keys)):
        raise CheckpointError(f"refusing to overwrite checkpoint keys {clash}")
    document.update(keys)
    json_path.write_text(json.dumps(document, indent=2) + "\n")
