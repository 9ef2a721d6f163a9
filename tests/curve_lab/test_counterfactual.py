"""Counterfactual clutter: the edited copy keeps the scene, resamples only lights and signs."""

from __future__ import annotations

import torch

from curve_core.features import Detection, Frame, default_anchors
from curve_lab.counterfactual import (
    ClutterConfig,
    clutter_pool,
    consistency_loss,
    is_clutter,
    resample_clutter,
)
from curve_lab.dataset import SequenceTensors


def _windows(n: int, t: int = 4) -> SequenceTensors:
    sequences, labels = [], []
    for i in range(n):
        frames = []
        for k in range(t):
            dets = [Detection("car", (40 + k, 30, 60 + k, 50))]
            if i % 2:  # the cue: clutter on odd (positive) windows only
                dets += [Detection("light", (5, 2, 9, 10)), Detection("sign", (100, 4, 106, 12))]
            frames.append(Frame(128, 72, dets))
        sequences.append(frames[: t - (i % 3 == 0)])  # some windows are short
        labels.append(i % 2)
    return SequenceTensors.from_frames(sequences, labels, default_anchors(), t)


def test_the_copy_drops_every_original_light_and_sign_and_keeps_everything_else() -> None:
    data = _windows(12)
    edited = resample_clutter(
        data, clutter_pool(data), ClutterConfig(), torch.Generator().manual_seed(0)
    )
    n = data.x.shape[2]
    kept = edited.node_mask[:, :, :n]
    assert not (kept & is_clutter(edited.x[:, :, :n])).any()
    others = data.node_mask & ~is_clutter(data.x)
    assert torch.equal(kept, others)
    assert torch.equal(edited.x[:, :, :n][others], data.x[others])
    assert torch.equal(edited.label, data.label) and torch.equal(edited.frame_mask, data.frame_mask)


def test_added_objects_are_lights_or_signs_in_real_frames_and_inside_the_image() -> None:
    data = _windows(64)
    config = ClutterConfig(max_objects=6)
    edited = resample_clutter(data, clutter_pool(data), config, torch.Generator().manual_seed(1))
    added_mask = edited.node_mask[:, :, data.x.shape[2] :]  # (S, T, K)
    added = edited.x[:, :, data.x.shape[2] :][added_mask]
    assert added_mask.shape[-1] == config.max_objects
    assert is_clutter(added).all()
    assert not (added_mask & ~data.frame_mask[..., None]).any()
    assert (added[:, :4] >= 0).all() and (added[:, :4] <= 1).all()
    assert torch.allclose(added[:, 4:6], added[:, 2:4] - added[:, 0:2], atol=1e-6)
    per_window = added_mask.any(dim=1).sum(-1)  # objects seen per window
    assert per_window.min() == 0 and per_window.max() == config.max_objects


def test_clutter_is_independent_of_the_label() -> None:
    data = _windows(400)
    edited = resample_clutter(
        data, clutter_pool(data), ClutterConfig(), torch.Generator().manual_seed(2)
    )
    count = (edited.node_mask & is_clutter(edited.x)).sum(dim=(1, 2)).float()
    positive, negative = count[data.label == 1].mean(), count[data.label == 0].mean()
    assert abs(positive - negative) / count.mean() < 0.15  # the source cue: all vs none


def test_persistent_objects_appear_in_every_frame_and_flickering_ones_do_not() -> None:
    data = _windows(200)
    always = ClutterConfig(flicker_share=0.0)
    edited = resample_clutter(data, clutter_pool(data), always, torch.Generator().manual_seed(3))
    added = edited.node_mask[:, :, data.x.shape[2] :]  # (S, T, K)
    used = added.any(dim=1)  # (S, K)
    frames = data.frame_mask.sum(-1)  # (S,)
    assert torch.equal(added.sum(1)[used], frames[:, None].expand_as(used)[used])
    flicker = ClutterConfig(flicker_share=1.0, presence=0.5)
    edited = resample_clutter(data, clutter_pool(data), flicker, torch.Generator().manual_seed(3))
    added = edited.node_mask[:, :, data.x.shape[2] :]
    assert 0.4 < added.float().sum() / (data.frame_mask.sum() * 3) < 0.6  # 3 = mean count


def test_resampling_is_deterministic_under_a_seed() -> None:
    data, config = _windows(16), ClutterConfig()
    a = resample_clutter(data, clutter_pool(data), config, torch.Generator().manual_seed(5))
    b = resample_clutter(data, clutter_pool(data), config, torch.Generator().manual_seed(5))
    assert torch.equal(a.x, b.x) and torch.equal(a.node_mask, b.node_mask)


def test_consistency_loss_is_the_mean_squared_collision_logit_gap() -> None:
    logits = torch.tensor([[0.0, 1.0], [0.5, 0.5]])
    edited = torch.tensor([[0.0, 3.0], [1.0, 0.5]])
    assert consistency_loss(logits, logits) == 0
    assert torch.isclose(consistency_loss(logits, edited), torch.tensor((4.0 + 0.25) / 2))


def test_relative_consistency_cannot_be_lowered_by_shrinking_the_logits() -> None:
    logits = torch.tensor([[0.0, 1.0], [0.5, 0.5], [0.0, -2.0]])
    edited = torch.tensor([[0.0, 3.0], [1.0, 0.5], [0.0, -1.0]])
    plain = consistency_loss(logits, edited)
    relative = consistency_loss(logits, edited, relative=True)
    assert consistency_loss(logits / 10, edited / 10) < plain / 50
    shrunk = consistency_loss(logits / 10, edited / 10, relative=True)
    assert torch.isclose(shrunk, relative, rtol=1e-2)
    assert consistency_loss(logits, logits, relative=True) == 0
