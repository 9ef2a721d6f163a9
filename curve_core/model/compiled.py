"""How a served model runs: the eager reference, the fused inference path, or a compiled form.

:class:`InferencePath` has :meth:`CurveModel.encode_frames` and :meth:`CurveModel.temporal`'s
signatures and results, whatever runs underneath (``backend``):

- ``"eager"``: the reference model itself (:mod:`curve_core.model.curve`);
- ``"fused"``: :mod:`curve_core.model.inference`'s modules, run eagerly;
- ``"torchscript"``: the same modules scripted and frozen (``torch.jit.freeze`` folds the
  weights into the graph as constants); the graph executor runs it without Python;
- ``"aoti"``: the same modules exported (``torch.export``) and compiled ahead of time by
  AOTInductor to C++ shared libraries (needs a C++ compiler): one encoder whose frame and node
  counts are both dynamic, and one temporal step (its LSTM unrolled into the cell equations,
  which the compiler fuses) whose window count is dynamic. No call recompiles or re-guards:
  a compiled library takes any size in its range. Node-count buckets (padding each frame to
  8, 16, 32, ... nodes and one static library per bucket) were measured and not kept: at 10
  detections (14 nodes) padding to 16 costs more (1.43 ms for 8 frames) than the dynamic
  kernels do unpadded (1.21 ms). A library checks no shapes, so inputs are brought to its
  range here: frames padded to at least ``top_k + 1`` nodes (the encoding is
  padding-invariant), windows to ``T`` frames (padded frames are masked); what is still outside
  runs on TorchScript. Packages are built once and kept in a cache folder.

A backend that cannot be built (a model without an inference path, a scripting or compile error,
no compiler) falls back to the next simpler one, and the reason is logged and kept
(:attr:`InferencePath.fallback_reason`).
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor, nn

from curve_core.model import inference as inference_module
from curve_core.model.curve import CurveModel
from curve_core.model.density import window_shift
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
MAX_NODES = 1024  # the compiled encoder's range; the service caps frames at 132 nodes

Encode = Callable[[Tensor, Tensor], EncoderOutputs]
Temporal = Callable[[Tensor, Tensor], TemporalOutputs]


def pad_nodes(x: Tensor, node_mask: Tensor, n: int) -> tuple[Tensor, Tensor]:
    """``x (F, N, 15)`` and ``node_mask (F, N)`` with zero rows appended up to ``n`` nodes."""
    grow = n - node_mask.shape[1]
    if grow <= 0:
        return x, node_mask
    return (
        torch.nn.functional.pad(x, (0, 0, 0, grow)),  # (F, n, 15)
        torch.nn.functional.pad(node_mask, (0, grow)),  # (F, n)
    )


def pad_window(embeddings: Tensor, frame_mask: Tensor, t: int) -> tuple[Tensor, Tensor]:
    """``embeddings (B, T', D)`` and ``frame_mask (B, T')`` padded with masked frames to ``t``."""
    grow = t - frame_mask.shape[1]
    if grow <= 0:
        return embeddings, frame_mask
    return (
        torch.nn.functional.pad(embeddings, (0, 0, 0, grow)),  # (B, t, D)
        torch.nn.functional.pad(frame_mask, (0, grow)),  # (B, t)
    )


class InferencePath:
    """A model's ``encode_frames`` and ``temporal`` on the chosen backend (eval mode only).

    Args:
        model (CurveModel): a model in eval mode; it is not modified.
        backend (str, optional): one of :data:`BACKENDS` (default: ``"torchscript"``).
        cache_dir (Path, optional): where ``"aoti"`` keeps its two packages, keyed by
            torch's version, this code, the weights and the shapes (default:
            :func:`default_cache_dir`); a build takes tens of seconds, a load well under one.

    Shapes: as :meth:`CurveModel.encode_frames` and :meth:`CurveModel.temporal`.
    """

    def __init__(
        self,
        model: CurveModel,
        backend: Backend = "torchscript",
        cache_dir: Path | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.model, self.requested = model, backend
        self.min_nodes = model.config.top_k + 1  # Top-K's k = min(top_k, N - 1) stays fixed
        self.window = model.config.window
        self.cache_dir = cache_dir if cache_dir is not None else default_cache_dir()
        self.has_shift = model.has_shift
        self.fallback_reason: str | None = None
        self.backend: str = "eager"
        self._encode: Encode | None = None
        self._temporal: Temporal | None = None
        self._aoti_encode: Encode | None = None
        self._aoti_temporal: Temporal | None = None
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
                unrolled = InferenceTemporal(self.model, unrolled=True).eval()
                nodes = (self.min_nodes, MAX_NODES)
                self._aoti_encode = _aoti(encoder, _encoder_example(encoder), nodes, self.cache_dir)
                self._aoti_temporal = _aoti(
                    unrolled, _temporal_example(unrolled), None, self.cache_dir
                )
                self._encode, self._temporal = _script(encoder), _script(temporal)  # out of range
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
        """As :meth:`CurveModel.encode_frames` (``"aoti"`` may return padded nodes too)."""
        if self.backend == "eager":
            return self.model.encode_frames(x, node_mask)
        with torch.inference_mode():
            if self._aoti_encode is not None and node_mask.shape[1] <= MAX_NODES:
                # The library reads its inputs as dense float32/bool of the exported layout.
                padded, mask = pad_nodes(x.float().contiguous(), node_mask, self.min_nodes)
                mask = mask.contiguous()
                outputs = self._aoti_encode(padded, mask)
            else:
                assert self._encode is not None
                outputs, mask = self._encode(x, node_mask), node_mask
            # The shift distance is the reference's own code: a few ops, on the real nodes.
            shift = self.model.frame_shift(x, node_mask, outputs[0])
            return encoding_from(outputs, mask, shift)

    def temporal(
        self, embeddings: Tensor, frame_mask: Tensor, frame_shift: Tensor | None = None
    ) -> Prediction:
        """As :meth:`CurveModel.temporal` (valid frames left-aligned)."""
        if self.backend == "eager":
            return self.model.temporal(embeddings, frame_mask, frame_shift)
        with torch.inference_mode():
            shift = None
            if frame_shift is not None and self.has_shift:
                shift = window_shift(frame_shift, frame_mask)
            if self._aoti_temporal is not None and embeddings.shape[1] <= self.window:
                padded = pad_window(
                    embeddings.float().contiguous(), frame_mask.contiguous(), self.window
                )
                return prediction_from(self._aoti_temporal(*padded), shift)
            assert self._temporal is not None
            return prediction_from(self._temporal(embeddings, frame_mask), shift)


def _script(module: nn.Module) -> torch.jit.ScriptModule:
    """Scripted and frozen: the weights become constants of the graph.

    torch 2.13 marks ``torch.jit.script`` and ``freeze`` deprecated (a ``DeprecationWarning``
    pointing at ``torch.compile``/``torch.export``); they still work and build in about a
    second, where AOTInductor compiles for tens of seconds.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.freeze(torch.jit.script(module.eval()))


def _encoder_example(encoder: InferenceEncoder) -> tuple[Tensor, Tensor]:
    """Two frames of 16 nodes (one frame, or ``top_k + 1`` nodes, would let export
    specialise a dimension the library must leave dynamic)."""
    return torch.zeros(2, 16, encoder.trunk_w.shape[0]), torch.ones(2, 16, dtype=torch.bool)


def _temporal_example(temporal: InferenceTemporal) -> tuple[Tensor, Tensor]:
    """Two full windows ``(2, T, D)``."""
    window = temporal.window
    embeddings = torch.zeros(2, window, temporal.proj_w.shape[0])
    return embeddings, torch.ones(2, window, dtype=torch.bool)


def default_cache_dir() -> Path:
    """Where compiled packages are kept: ``$XDG_CACHE_HOME/curve/aoti`` (``~/.cache``)."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "curve" / "aoti"


def _package_key(
    module: nn.Module, example: tuple[Tensor, Tensor], nodes: tuple[int, int] | None
) -> str:
    """What a compiled package depends on: torch, this code, the weights and the shapes."""
    digest = hashlib.sha256(torch.__version__.encode())
    for source in (inference_module.__file__, __file__):
        digest.update(Path(source).read_bytes())
    for name, tensor in module.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().contiguous().numpy().tobytes())
    digest.update(type(module).__name__.encode())
    digest.update(str([tuple(t.shape) for t in example] + [nodes]).encode())
    return digest.hexdigest()[:32]


def _aoti(
    module: nn.Module,
    example: tuple[Tensor, Tensor],
    nodes: tuple[int, int] | None,
    cache_dir: Path | None,
) -> Callable[..., tuple[Tensor, ...]]:
    """``module`` exported with both inputs' first dimension dynamic (and the second, the node
    count, within ``nodes``), compiled by AOTInductor, loaded; kept in ``cache_dir`` (a package
    is built once per key)."""
    if shutil.which("c++") is None and shutil.which("g++") is None:
        raise RuntimeError("AOTInductor needs a C++ compiler (none on PATH)")
    from torch._inductor import aoti_compile_and_package, aoti_load_package

    folder = cache_dir or Path(tempfile.mkdtemp(prefix="curve-aoti-"))
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{type(module).__name__}-{_package_key(module, example, nodes)}.pt2"
    if not path.is_file():
        dims: dict[int, Any] = {0: torch.export.Dim("batch", min=1, max=4096)}
        if nodes is not None:
            dims[1] = torch.export.Dim("nodes", min=nodes[0], max=nodes[1])
        # Written beside and renamed, so a concurrent process never loads half a package.
        partial = folder / f"{path.stem}.{os.getpid()}.partial.pt2"
        with torch.inference_mode(), warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # torch's own pytree deprecations
            program = torch.export.export(module, example, dynamic_shapes=(dims, dims))
            aoti_compile_and_package(program, package_path=str(partial))
        partial.replace(path)
        log.info("compiled %s", path)
    # The package's loader runs on a flat list of tensors; the wrapper's per-call pytree work
    # (parsing the call spec, flattening) cost 15 µs a call here, as much as a small kernel.
    loader = aoti_load_package(str(path)).loader
    return lambda *inputs: tuple(loader.run(list(inputs)))
