"""Which features' density tells shifted from source windows, for one saved run model.

The shift score of curve-v3 is a Mahalanobis density (curve_core.model.density). Its first fit
was on the frame embeddings g_t; once the model ignores clutter, so does g_t, and the score
separated the shifted test windows from the source ones at AUROC 0.73 only (target 0.85). This
probe fits the same density, on the training split, to the two feature sets of
``CurveConfig.shift_features`` and prints each one's AUROC (the measurement behind serving
``input_stats`` since config version 4):

- ``embedding``: g_t;
- ``input_stats``: per frame, the mean and the standard deviation over its nodes of the model's
  input node features, and the node count: what the detector hands the model, before the model
  decides what to ignore (``curve_core.model.density.input_statistics``);
- their sum, each log-score standardised on the source test windows, at three weights.

The shifted windows are split in two halves at random (seed 0): a weight would be chosen on half
A and reported on half B, so the figure on B is not tuned on itself.

    .venv/bin/python scripts/shift-features-probe.py \
        reports/v3/parts/curve_scratch-seed1/models/curve_scratch-seed1

Takes a run model (its provenance names the protocol that generates the splits), not the
shipped checkpoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from curve_core.checkpoint import load_checkpoint
from curve_core.model.curve import CurveModel
from curve_core.model.density import FrameDensity, input_statistics
from curve_lab.dataset import SequenceTensors
from curve_lab.finalise import Benchmarks
from curve_lab.metrics import separation_auroc


@torch.inference_mode()
def frame_features(model: CurveModel, data: SequenceTensors) -> dict[str, Tensor]:
    """Per valid frame: ``embedding (M, D)``, ``input_stats (M, 2F + 1)``, ``label (M,)`` and
    ``window (M,)``, the index of the frame's window."""
    found: dict[str, list[Tensor]] = {"embedding": [], "input_stats": [], "label": [], "window": []}
    start = 0
    for batch in data.batches(256):
        output, _ = model(batch.x, batch.node_mask, batch.frame_mask)
        frames = batch.frame_mask  # (B, T)
        stats = input_statistics(batch.x[frames], batch.node_mask[frames])  # (M_b, 2F + 1)
        window = torch.arange(start, start + len(frames))[:, None].expand_as(frames)
        start += len(frames)
        found["embedding"].append(output.embeddings[frames])
        found["input_stats"].append(stats)
        found["label"].append(batch.label[:, None].expand_as(frames)[frames])
        found["window"].append(window[frames])
    return {k: torch.cat(v) for k, v in found.items()}


def window_scores(density: FrameDensity, features: Tensor, window: Tensor) -> np.ndarray:
    """The mean frame distance of each window, as the served score averages it."""
    n = int(window.max()) + 1
    distance = density(features).double()
    total = torch.zeros(n, dtype=torch.float64).index_add_(0, window, distance)
    frames = torch.zeros(n, dtype=torch.float64).index_add_(0, window, torch.ones_like(distance))
    return (total / frames).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("model", type=Path, help="a run model (parts/*/models/VARIANT-seedN)")
    args = parser.parse_args()
    checkpoint = load_checkpoint(args.model)
    bench = Benchmarks().get(checkpoint)
    model = checkpoint.model.eval()
    train, test, shifted = (
        frame_features(model, d) for d in (bench.train, bench.test, bench.shifted)
    )
    negatives_test = bench.test.label.numpy() == 0
    negatives_shifted = bench.shifted.label.numpy() == 0
    half_a = np.random.default_rng(0).permutation(len(bench.shifted)) < len(bench.shifted) // 2

    scores: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in ("embedding", "input_stats"):
        density = FrameDensity(train[name].shape[1])
        density.fit(train[name], train["label"])
        scores[name] = (
            window_scores(density, test[name], test["window"]),
            window_scores(density, shifted[name], shifted["window"]),
        )

    def row(name: str, source: np.ndarray, other: np.ndarray) -> None:
        print(
            f"| {name} | {separation_auroc(source, other):.3f} "
            f"| {separation_auroc(source, other[half_a]):.3f} "
            f"| {separation_auroc(source, other[~half_a]):.3f} "
            f"| {separation_auroc(source[negatives_test], other[negatives_shifted]):.3f} |"
        )

    print("| features | AUROC, all shifted | half A | half B | negatives only |")
    print("|---|---|---|---|---|")
    for name, (source, other) in scores.items():
        row(name, source, other)

    def standardised(values: np.ndarray, reference: np.ndarray) -> np.ndarray:
        return (np.log(values) - np.log(reference).mean()) / np.log(reference).std()

    (emb_t, emb_s), (inp_t, inp_s) = scores["embedding"], scores["input_stats"]
    for weight in (0.25, 0.5, 0.75):
        source = weight * standardised(emb_t, emb_t) + (1 - weight) * standardised(inp_t, inp_t)
        other = weight * standardised(emb_s, emb_t) + (1 - weight) * standardised(inp_s, inp_t)
        row(f"{weight:g} embedding + {1 - weight:g} input_stats", source, other)


if __name__ == "__main__":
    main()
