"""How a served model runs: the eager reference, the fused inference path, or a compiled form.

:class:`InferencePath` has :meth:`CurveModel.encode_frames` and :meth:`CurveModel.temporal`'s
signatures and results, whatever runs underneath (``backend``):

- ``"eager"``: the reference model itself (:mod:`curve_core.model.curve`);
- ``"fused"``: :mod:`curve_core.model.inference`'s modules, run eagerly;
- ``"torchscript"``: the same modules scripted and frozen (``torch.jit.freeze`` folds the
  weights into the graph as constants); the graph executor runs it without Python;
- ``"aoti"``: the same modules exported (``torch.export``) and compiled ahead of time by
  AOTInductor to a C++ shared library (needs a C++ compiler), one per node-count bucket, the
  frame count dynamic; frames are padded to their bucket's node count (the encoding is
  padding-invariant), so no call recompiles.

A backend that cannot be built (a model without an inference path, a scripting or compile error,
no compiler) falls back to the next simpler one, and the reason is logged and kept
(:attr:`InferencePath.fallback_reason`).
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal

import torch
from torch import Tensor, nn

from curve_core.model.curve import CurveModel
from curve_core.model.inference import (
    EncoderOutputs,
    InferenceEncoder,
    InferenceTemporal,
    TemporalOutputs,
    encoding_from,
    prediction_from,
    unsupported_reason,
)
from curve_core.model.outputs import FrameEncoding, Prediction

log = logging.getLogger(__name__)

Backend = Literal["eager", "fused", "torchscript", "aoti"]
BACKENDS: tuple[str, ...] = ("eager", "fused", "torchscript", "aoti")
# Node counts (anchors included) a compiled encoder is built for; a frame is padded to the
# first that holds it. The service caps a frame at 128 detections and 4 anchors (132 nodes).
NODE_BUCKETS: tuple[int, ...] = (8, 16, 32, 64, 132)

Encode = Callable[[Tensor, Tensor], EncoderOutputs]
Temporal = Callable[[Tensor, Tensor], TemporalOutputs]


def bucket_for(n: int, buckets: Sequence[int]) -> int:
    """The first bucket that holds ``n`` nodes; past the last, ``n`` itself."""
    return next((b for b in buckets if b >= n), n)


def pad_nodes(x: Tensor, node_mask: Tensor, n: int) -> tuple[Tensor, Tensor]:
    """``x (F, N, 15)`` and ``node_mask (F, N)`` with zero rows appended up to ``n`` nodes."""
    grow = n - node_mask.shape[1]
    if grow <= 0:
        return x, node_mask
    return (
        torch.nn.functional.pad(x, (0, 0, 0, grow)),  # (F, n, 15)
        torch.nn.functional.pad(node_mask, (0, grow)),  # (F, n)
    )


class InferencePath:
    """A model's ``encode_frames`` and ``temporal`` on the chosen backend (eval mode only).

    Args:
        model (CurveModel): a model in eval mode; it is not modified.
        backend (str, optional): one of :data:`BACKENDS` (default: ``"torchscript"``).
        buckets (Sequence[int], optional): node counts of the ``"aoti"`` encoders
            (default: :data:`NODE_BUCKETS`).

    Shapes: as :meth:`CurveModel.encode_frames` and :meth:`CurveModel.temporal`.
    """

    def __init__(
        self,
        model: CurveModel,
        backend: Backend = "torchscript",
        buckets: Sequence[int] = NODE_BUCKETS,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.model, self.requested = model, backend
        self.buckets = tuple(sorted(buckets))
        self.has_shift = model.density is not None and bool(model.density.fitted)
        self.fallback_reason: str | None = None
        self.backend: str = "eager"
        self._encode: Encode | None = None
        self._temporal: Temporal | None = None
        self._aoti_encoders: dict[int, Encode] = {}
        self._build(backend)

    def __repr__(self) -> str:
        why = f", fallback: {self.fallback_reason}" if self.fallback_reason else ""
        return f"{self.__class__.__name__}(backend={self.backend!r}{why})"

    # ------------------------------------------------------------------ build
    def _build(self, backend: str) -> None:
        reason = unsupported_reason(self.model)
        if backend == "eager" or reason is not None:
            self._fall_back(backend, "eager", reason)
            return
        encoder, temporal = InferenceEncoder(self.model).eval(), InferenceTemporal(self.model)
        if backend == "aoti":
            try:
                self._temporal = _script(temporal)
                self._aoti_encoders = _aoti_encoders(encoder, self.buckets)
                self.backend = "aoti"
                return
            except Exception as exc:  # any build failure falls back
                self._fall_back(backend, "torchscript", f"{type(exc).__name__}: {exc}")
                backend = "torchscript"
        if backend == "torchscript":
            try:
                self._encode, self._temporal = _script(encoder), _script(temporal)
                self.backend = "torchscript"
                return
            except Exception as exc:
                self._fall_back(backend, "fused", f"{type(exc).__name__}: {exc}")
        self._encode, self._temporal = encoder, temporal
        self.backend = "fused"

    def _fall_back(self, wanted: str, to: str, reason: str | None) -> None:
        if reason is not None:
            self.fallback_reason = f"{wanted} unavailable ({reason}); using {to}"
            log.warning("inference path: %s", self.fallback_reason)
        self.backend = to

    # ------------------------------------------------------------------ run
    def encode_frames(self, x: Tensor, node_mask: Tensor) -> FrameEncoding:
        """As :meth:`CurveModel.encode_frames`; a compiled encoder sees its bucket's node count."""
        if self.backend == "eager":
            return self.model.encode_frames(x, node_mask)
        with torch.inference_mode():
            if self.backend == "aoti":
                n = node_mask.shape[1]
                bucket = bucket_for(n, self.buckets)
                encode = self._aoti_encoders.get(bucket)
                if encode is not None:
                    x, node_mask = pad_nodes(x, node_mask, bucket)
                    return encoding_from(encode(x, node_mask), node_mask)
                return self._fused_fallback(x, node_mask)
            assert self._encode is not None
            return encoding_from(self._encode(x, node_mask), node_mask)

    def temporal(self, embeddings: Tensor, frame_mask: Tensor) -> Prediction:
        """As :meth:`CurveModel.temporal` (valid frames left-aligned)."""
        if self.backend == "eager":
            return self.model.temporal(embeddings, frame_mask)
        assert self._temporal is not None
        with torch.inference_mode():
            return prediction_from(self._temporal(embeddings, frame_mask), self.has_shift)

    def _fused_fallback(self, x: Tensor, node_mask: Tensor) -> FrameEncoding:
        """Frames past the largest bucket run the fused modules eagerly."""
        if self._encode is None:
            self._encode = InferenceEncoder(self.model).eval()
        return encoding_from(self._encode(x, node_mask), node_mask)


def _script(module: nn.Module) -> torch.jit.ScriptModule:
    """Scripted and frozen: the weights become constants of the graph.

    torch 2.13 marks ``torch.jit.script`` and ``freeze`` deprecated (a ``DeprecationWarning``
    pointing at ``torch.compile``/``torch.export``); they still work and build in about a
    second, where AOTInductor compiles for tens of seconds per bucket.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.freeze(torch.jit.script(module.eval()))


def _aoti_encoders(encoder: InferenceEncoder, buckets: Sequence[int]) -> dict[int, Encode]:
    """One AOTInductor package per node-count bucket, the frame count a dynamic dimension."""
    if shutil.which("c++") is None and shutil.which("g++") is None:
        raise RuntimeError("AOTInductor needs a C++ compiler (none on PATH)")
    from torch._inductor import aoti_compile_and_package, aoti_load_package

    frames = torch.export.Dim("frames", min=1, max=4096)
    encoders: dict[int, Encode] = {}
    with tempfile.TemporaryDirectory(prefix="curve-aoti-") as folder:
        for n in buckets:
            x = torch.zeros(2, n, encoder.trunk_w.shape[0])
            mask = torch.ones(2, n, dtype=torch.bool)
            with torch.inference_mode():
                program = torch.export.export(
                    encoder, (x, mask), dynamic_shapes=({0: frames}, {0: frames})
                )
            path = aoti_compile_and_package(program, package_path=str(Path(folder) / f"{n}.pt2"))
            encoders[n] = aoti_load_package(path)
    return encoders
