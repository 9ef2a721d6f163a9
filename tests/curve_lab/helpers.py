"""Test helpers of the lab suite: the toy task the training tests learn."""

from __future__ import annotations

import numpy as np

from curve_core.features import Detection, Frame, default_anchors
from curve_lab.dataset import SequenceTensors


def toy_sequences(n: int, seed: int, window: int) -> SequenceTensors:
    """Positives: a car approaches the ego (its box grows toward the bottom centre).

    Negatives: cars keep their distance. Distractor boxes appear in both.
    """
    rng = np.random.default_rng(seed)
    sequences, labels = [], []
    for i in range(n):
        label = i % 2
        frames = []
        for t in range(window):
            progress = (t + 1) / window if label else 0.1
            w = 10 + 50 * progress
            cx = 64 + rng.normal(0, 3)
            bottom = 40 + 30 * progress
            dets = [Detection("car", (cx - w / 2, bottom - w / 2, cx + w / 2, bottom))]
            for _ in range(rng.integers(0, 3)):
                x0, y0 = rng.uniform(0, 110), rng.uniform(0, 30)
                dets.append(Detection(str(rng.choice(["sign", "light"])), (x0, y0, x0 + 5, y0 + 8)))
            frames.append(Frame(128, 72, dets))
        sequences.append(frames)
        labels.append(label)
    return SequenceTensors.from_frames(sequences, labels, default_anchors(), window)
