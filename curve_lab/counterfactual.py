"""Counterfactual clutter: light/sign objects resampled independently of the label.

In the source domain light/sign clutter co-occurs with collisions, so a model can read risk off
it. The edited copy of a window drops every light/sign detection and adds ``0..max_objects``
new ones, each persistent (in every frame, drifting at a constant image velocity) or flickering
(present in each frame with probability ``presence``); boxes are drawn from the light/sign boxes
of the training split, so they look like the detector's. The label is unchanged: with clutter
independent of it, only the rest of the scene can predict it. Training pairs each window with
its copy (:func:`consistency_loss`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from curve_core.features import CATEGORY_INDEX, NUM_GEOMETRY
from curve_core.model.outputs import collision_logit
from curve_lab.dataset import SequenceTensors

CLUTTER_CATEGORIES = ("light", "sign")
RELATIVE_EPS = 1e-4  # keeps the relative term finite when a batch's logits are all equal
CLUTTER_COLUMNS = tuple(NUM_GEOMETRY + CATEGORY_INDEX[c] for c in CLUTTER_CATEGORIES)


@dataclass(frozen=True)
class ClutterConfig:
    """How clutter is resampled."""

    max_objects: int = 6  # added per window: uniform on 0..max_objects
    flicker_share: float = 0.5  # chance that an added object flickers rather than persists
    presence: float = 0.5  # per-frame detection probability of a flickering object
    max_drift: float = 0.02  # a persistent object's |velocity| per frame, normalised image units


def is_clutter(x: Tensor) -> Tensor:
    """Light/sign rows of features ``(..., 15)``: a bool tensor ``(...)``."""
    return x[..., list(CLUTTER_COLUMNS)].sum(dim=-1) > 0


def clutter_pool(data: SequenceTensors) -> Tensor:
    """Every real light/sign feature row of ``data``: ``(M, 15)``."""
    rows = data.x[data.node_mask & is_clutter(data.x)]
    if len(rows) == 0:
        raise ValueError("the training split has no light/sign detection to resample from")
    return rows


def _moved(rows: Tensor, velocity: Tensor, steps: Tensor) -> Tensor:
    """Rows ``(B, T, K, 15)`` shifted by ``velocity (B, 1, K, 2) * steps (1, T, 1, 1)``, kept
    inside the image, with width and height recomputed."""
    shift = (velocity * steps).repeat(1, 1, 1, 2)  # (B, T, K, 4): x, y, x, y
    width_height = rows[..., 4:6]
    low = (rows[..., 0:2] + shift[..., 0:2]).clamp(0.0, 1.0)
    low = torch.minimum(low, 1.0 - width_height)
    box = torch.cat([low, low + width_height], dim=-1)
    return torch.cat([box, width_height, rows[..., NUM_GEOMETRY:]], dim=-1)


def resample_clutter(
    batch: SequenceTensors, pool: Tensor, config: ClutterConfig, generator: torch.Generator
) -> SequenceTensors:
    """The batch's counterfactual copy: its light/sign rows removed, new ones appended.

    Args:
        batch: ``S`` windows, ``x (S, T, N, 15)``.
        pool: light/sign feature rows to draw boxes from, ``(M, 15)``.

    Returns:
        the edited windows, ``x (S, T, N + max_objects, 15)``, labels and frames unchanged.
    """
    s, t, _, d = batch.x.shape
    k = config.max_objects
    keep = batch.node_mask & ~is_clutter(batch.x)  # (S, T, N)
    count = torch.randint(0, k + 1, (s, 1), generator=generator)  # (S, 1)
    slot_used = torch.arange(k)[None, :] < count  # (S, K)
    flicker = torch.rand(s, k, generator=generator) < config.flicker_share
    seen = torch.rand(s, t, k, generator=generator) < config.presence
    present = slot_used[:, None] & torch.where(flicker[:, None], seen, True)
    present &= batch.frame_mask[..., None]  # (S, T, K)
    picked = pool[torch.randint(0, len(pool), (s, k), generator=generator)]  # (S, K, 15)
    velocity = (torch.rand(s, 1, k, 2, generator=generator) * 2 - 1) * config.max_drift
    velocity = torch.where(flicker[:, None, :, None], 0.0, velocity)
    steps = torch.arange(t, dtype=batch.x.dtype).view(1, t, 1, 1)
    added = _moved(picked[:, None].expand(s, t, k, d), velocity, steps)
    x = torch.cat([batch.x * keep[..., None], added * present[..., None]], dim=2)
    return SequenceTensors(x, torch.cat([keep, present], dim=2), batch.frame_mask, batch.label)


def consistency_loss(logits: Tensor, edited_logits: Tensor, relative: bool = False) -> Tensor:
    """Paired consistency: mean squared difference of the collision logits of each window and
    its clutter-edited copy, ``(B, 2), (B, 2) -> ()``.

    ``relative`` divides by the variance of all ``2B`` collision logits, so the term is the share
    of the logits' spread that clutter explains. The plain difference can be made small by
    shrinking every logit, which the calibration then scales back up with the clutter effect
    in it; the ratio is unchanged by any rescaling of the logits, so only removing the clutter
    effect lowers it.
    """
    z, z_edited = collision_logit(logits), collision_logit(edited_logits)
    gap = (z - z_edited).pow(2).mean()
    if not relative:
        return gap
    return gap / (torch.cat([z, z_edited]).var() + RELATIVE_EPS)
