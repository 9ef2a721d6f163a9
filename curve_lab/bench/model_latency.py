"""The model's work per frame on each execution path, side by side (prints a table).

    curve bench model-latency [--backends eager fused torchscript aoti compile]
        [--objects 10 50] [--batches 1 8] [--threads 1 2] [--repeats 300] [--checkpoints A ...]

One row per checkpoint, path, thread count, detections per frame and batch size ``B``: ``B``
sessions each post one new frame (``B`` frames encoded at once) and get one prediction over a
full window of ``T`` frames (``B`` windows in one temporal step), as ``ModelRunner.compute``
does. ``encode`` is ``encode_frames``; ``temporal`` the temporal step with its probability,
uncertainty and shift score; ``model`` their sum (the model's work); ``edges`` what the runner
adds around it whatever the path (``pad_features`` and the edge blocks); ``runner`` the total;
all per frame (divided by ``B``), medians over ``--repeats``. Paths: ``eager`` is the
reference model under ``torch.inference_mode`` (the service before the inference path), the
others :class:`~curve_core.model.compiled.InferencePath`'s backends, and ``compile`` is
``torch.compile`` of the reference (dynamic shapes). ``aoti`` builds its two packages once
(tens of seconds; kept in ``~/.cache/curve/aoti``). Each frame carries the checkpoint's
anchors besides its detections. Without ``--checkpoints`` the model is the default
configuration with random weights (latency does not depend on the weights' values, but a
fitted density and a calibration cost their share only in a checkpoint).

Figures on a shared machine are noisy: compare rows of one run, not runs of different days.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from curve_core.batching import pad_features
from curve_core.checkpoint import load_checkpoint
from curve_core.config import CurveConfig
from curve_core.graph import edge_blocks
from curve_core.model.compiled import InferencePath
from curve_core.model.curve import CurveModel
from curve_core.model.outputs import FrameEncoding

PATHS = ("eager", "fused", "torchscript", "aoti", "compile")


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 30) -> float:
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples) * 1e3


def frame(num_objects: int, anchors: int) -> tuple[torch.Tensor, torch.Tensor]:
    """One random frame's features ``(1, N, 15)`` and mask ``(1, N)``, ``N = objects + anchors``."""
    n = num_objects + anchors
    corners = torch.rand(1, n, 4)
    lo = torch.minimum(corners[..., :2], corners[..., 2:])
    hi = torch.maximum(corners[..., :2], corners[..., 2:])
    cats = torch.nn.functional.one_hot(torch.randint(1, 9, (1, n)), 9).float()
    return torch.cat([lo, hi, hi - lo, cats], dim=-1), torch.ones(1, n, dtype=torch.bool)


class _Runner:
    """The model's part of ``ModelRunner.compute`` for one path: encode, edges, temporal."""

    def __init__(self, model: CurveModel, path: str) -> None:
        self.config, self.dim = model.config, model.embedding_dim
        if path == "compile":
            compiled = torch.compile(model.encode_frames, dynamic=True)
            self.encode, self.temporal = compiled, torch.compile(model.temporal, dynamic=True)
            self.label = path
        elif path == "eager":
            self.encode, self.temporal, self.label = model.encode_frames, model.temporal, path
        else:
            inference = InferencePath(model, path)  # type: ignore[arg-type]
            self.encode, self.temporal = inference.encode_frames, inference.temporal
            fell = inference.backend != path  # a fallback is shown as "wanted>used"
            self.label = f"{path}>{inference.backend}" if fell else path

    @torch.inference_mode()
    def encode_step(self, x: torch.Tensor, node_mask: torch.Tensor) -> FrameEncoding:
        return self.encode(x, node_mask)

    @torch.inference_mode()
    def edges_step(self, features: list[np.ndarray], encoding: FrameEncoding) -> object:
        pad_features(features)
        return edge_blocks(encoding)

    @torch.inference_mode()
    def temporal_step(self, windows: torch.Tensor, frame_mask: torch.Tensor) -> object:
        return self.temporal(windows, frame_mask).probability.tolist()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--backends", nargs="+", choices=PATHS, default=list(PATHS[:4]))
    parser.add_argument("--objects", nargs="+", type=int, default=[10, 50])
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 8])
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument(
        "--checkpoints", nargs="*", default=[], help="checkpoints to time (default: random weights)"
    )
    args = parser.parse_args()
    torch.manual_seed(0)
    models = {"random": CurveModel(CurveConfig()).eval()}
    if args.checkpoints:
        models = {Path(p).name: load_checkpoint(p).model.eval() for p in args.checkpoints}
    config = next(iter(models.values())).config
    print(f"torch {torch.__version__}, window T={config.window}, anchors={config.num_anchors}")
    print(f"{'model':>10} {'path':>12} {'threads':>7} {'objects':>7} {'batch':>5} "
          f"{'encode ms':>9} {'temporal ms':>11} {'model ms':>8} {'edges ms':>8} "
          f"{'runner ms':>9}  (per frame)")  # fmt: skip
    runners = {
        name: [(path, _Runner(model, path)) for path in args.backends]
        for name, model in models.items()
    }
    for threads in args.threads:
        torch.set_num_threads(threads)
        for objects in args.objects:
            for batch in args.batches:
                for name, paths in runners.items():
                    for _, runner in paths:
                        _time(name, runner, objects, batch, threads, args.repeats)


def _time(name: str, runner: _Runner, objects: int, batch: int, threads: int, repeats: int) -> None:
    c = runner.config
    features = [frame(objects, c.num_anchors)[0][0].numpy() for _ in range(batch)]
    x, node_mask = pad_features(features)  # (B, N, 15), (B, N)
    windows = torch.randn(batch, c.window, runner.dim)  # (B, T, D)
    full = torch.ones(batch, c.window, dtype=torch.bool)
    encoding = runner.encode_step(x, node_mask)
    encode = median_ms(lambda: runner.encode_step(x, node_mask), repeats) / batch
    temporal = median_ms(lambda: runner.temporal_step(windows, full), repeats) / batch
    edges = median_ms(lambda: runner.edges_step(features, encoding), repeats) / batch
    model = encode + temporal
    print(
        f"{name:>10} {runner.label:>12} {threads:>7} {objects:>7} {batch:>5} "
        f"{encode:>9.3f} {temporal:>11.3f} {model:>8.3f} {edges:>8.3f} {model + edges:>9.3f}"
    )


if __name__ == "__main__":
    main()
