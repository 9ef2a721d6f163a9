"""Median latency of one frame's encoding and of the temporal step (prints a table).

    python -m curve_lab.bench.model_latency [--compile] [--repeats 300] [--checkpoints A B ...]

Objects are detections; each frame also carries the checkpoint's 4 anchors. The model is the
default configuration with random weights (latency does not depend on the weights' values), or
each of ``--checkpoints`` side by side (a fitted shift density and a calibration cost their
share of the temporal step only there).
Figures on a shared machine are noisy: compare rows of one run, not runs of different days.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch

from curve_core.checkpoint import load_checkpoint
from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel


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
    n = num_objects + anchors
    corners = torch.rand(1, n, 4)
    lo = torch.minimum(corners[..., :2], corners[..., 2:])
    hi = torch.maximum(corners[..., :2], corners[..., 2:])
    cats = torch.nn.functional.one_hot(torch.randint(1, 9, (1, n)), 9).float()
    return torch.cat([lo, hi, hi - lo, cats], dim=-1), torch.ones(1, n, dtype=torch.bool)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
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
    print(f"{'model':>10} {'objects':>7} {'threads':>7} {'mode':>9} {'encode ms':>10} "
          f"{'temporal ms':>12}")  # fmt: skip
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for objects in (12, 50):
            x, mask = frame(objects, config.num_anchors)
            for name, model in models.items():
                _time(name, model, x, mask, objects, threads, args)


def _time(
    name: str,
    model: CurveModel,
    x: torch.Tensor,
    mask: torch.Tensor,
    objects: int,
    threads: int,
    args: argparse.Namespace,
) -> None:
    modes: dict[str, Callable] = {"eager": model.encode_frames}
    if args.compile:
        modes["compiled"] = torch.compile(model.encode_frames, dynamic=True)
    window = torch.randn(1, model.config.window, model.embedding_dim)
    full = torch.ones(1, model.config.window, dtype=torch.bool)
    with torch.inference_mode():
        temporal = median_ms(lambda: model.temporal(window, full), args.repeats)
        for mode, encode in modes.items():
            ms = median_ms(lambda e=encode, x=x, m=mask: e(x, m), args.repeats)
            print(f"{name:>10} {objects:>7} {threads:>7} {mode:>9} {ms:>10.3f} {temporal:>12.3f}")


if __name__ == "__main__":
    main()
