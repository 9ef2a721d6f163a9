"""Typed outputs of the model: per-frame graphs and the sequence prediction."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class FrameEncoding:
    """What :meth:`CurveModel.encode_frames` returns for ``F`` frames of up to ``N`` nodes.

    Attributes:
        embedding: graph embedding :math:`g_t`, ``(F, D)``.
        relations: kept typed edges, boolean ``(F, N, N, R)``; ``[f, i, j, r]`` is an edge of
            type ``r`` from ``i`` to ``j``.
        weight: message weight per type, ``(F, N, N, R)``, zero off kept edges; with soft types
            a kept edge's message is spread over every type, otherwise it sits on its type.
        score: relation confidence :math:`s_{ij}`, ``(F, N, N)`` (1 for rule/dense graphs).
        sigma: relation uncertainty :math:`\\sigma_{ij}`, ``(F, N, N)`` (0 where not modelled).
        pooled: nodes kept by SAGPool, boolean ``(F, N)``.
        node_mask: real nodes, boolean ``(F, N)``.
        shift: each frame's distance from the training frames (``model/density.py``),
            ``(F,)``; ``None`` without a fitted density.
    """

    embedding: Tensor
    relations: Tensor
    weight: Tensor
    score: Tensor
    sigma: Tensor
    pooled: Tensor
    node_mask: Tensor
    shift: Tensor | None = None

    def num_edges(self) -> Tensor:
        """Typed edges per frame, ``(F,)``."""
        return self.relations.sum(dim=(-3, -2, -1))

    def num_nodes(self) -> Tensor:
        """Real nodes per frame, ``(F,)``."""
        return self.node_mask.sum(dim=-1)

    @staticmethod
    def cat(parts: list[FrameEncoding]) -> FrameEncoding:
        """Concatenate encodings along frames, padding every part to the largest ``N``."""
        n = max(p.node_mask.shape[-1] for p in parts)

        def pad(t: Tensor, dims: int) -> Tensor:  # pad the `dims` node axes after the frame axis
            grow = n - t.shape[1]
            spec = [0, 0] * (t.dim() - 1 - dims) + [0, grow] * dims
            return torch.nn.functional.pad(t, spec)

        shifts = [p.shift for p in parts if p.shift is not None]
        return FrameEncoding(
            embedding=torch.cat([p.embedding for p in parts]),
            relations=torch.cat([pad(p.relations, 2) for p in parts]),
            weight=torch.cat([pad(p.weight, 2) for p in parts]),
            score=torch.cat([pad(p.score, 2) for p in parts]),
            sigma=torch.cat([pad(p.sigma, 2) for p in parts]),
            pooled=torch.cat([pad(p.pooled, 1) for p in parts]),
            node_mask=torch.cat([pad(p.node_mask, 1) for p in parts]),
            shift=torch.cat(shifts) if len(shifts) == len(parts) else None,
        )

    def select(self, index: Tensor) -> FrameEncoding:
        """Frames at ``index`` (a permutation or subset), in that order."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return FrameEncoding(**{k: v if v is None else v[index] for k, v in fields.items()})


def collision_logit(logits_mu: Tensor) -> Tensor:
    """The logit of the collision probability, ``z = logits_mu[:, 1] - logits_mu[:, 0]``:
    ``(B, 2) -> (B,)``."""
    return logits_mu[:, 1] - logits_mu[:, 0]


@dataclass
class Prediction:
    """Sequence-level output of :meth:`CurveModel.temporal`.

    Attributes:
        probability: calibrated collision probability ``sigmoid(a z + b)``, ``(B,)``, with
            ``z = logits_mu[:, 1] - logits_mu[:, 0]`` (``a = 1, b = 0``: ``softmax(logits_mu)``).
        uncertainty: aleatoric, mean over classes of ``exp(logits_logvar / 2)``, ``(B,)``.
        logits_mu: class-logit means, ``(B, 2)``.
        logits_logvar: class-logit log-variances, ``(B, 2)``.
        shift: the window's shift score (``model/density.py``), ``(B,)``; ``None`` without a
            fitted density.
    """

    probability: Tensor
    uncertainty: Tensor
    logits_mu: Tensor
    logits_logvar: Tensor
    shift: Tensor | None = None

    @property
    def logit(self) -> Tensor:
        """The uncalibrated collision logit ``z``, ``(B,)``."""
        return collision_logit(self.logits_mu)


@dataclass
class Posteriors:
    """Variational posteriors of one forward pass, for the KL term (``None`` if deterministic).

    ``node_mu``/``node_logvar`` are ``(F, N, D)`` with ``node_mask (F, N)``;
    ``rel_mu``/``rel_logvar`` are ``(F, N, N, R)`` with ``pair_mask (F, N, N)``; ``score`` is
    :math:`s_{ij}` ``(F, N, N)``.
    """

    node_mu: Tensor
    node_logvar: Tensor
    node_mask: Tensor
    rel_mu: Tensor
    rel_logvar: Tensor
    pair_mask: Tensor
    score: Tensor | None = None  # s_ij (F, N, N), for L_sparse


@dataclass
class CurveOutput:
    """Whole-sequence output of :meth:`CurveModel.forward`.

    ``frames`` holds the encodings of the valid frames only, in ``frame_mask`` order
    (sequence-major), and ``embeddings`` the same embeddings scattered to ``(B, T, D)``.
    """

    prediction: Prediction
    frames: FrameEncoding
    embeddings: Tensor
