"""CURVE: the whole per-frame pipeline and the temporal head, composed from the stage modules.

Per frame (SPEC §2, steps 1-7): node posteriors -> relation posteriors -> uncertainty gate and
prototype intervention -> scores and Top-K ∪ tau pruning -> uncertainty-weighted RGCN -> SAGPool
and mean readout. Over frames (steps 8-9): LSTM-attention and the aleatoric head.

The two halves are public separately, so a service can cache each frame's encoding and re-run
only the cheap temporal step when a new frame arrives:

    enc = model.encode_frames(x, node_mask)          # (F, N, 15) -> FrameEncoding
    pred = model.temporal(embeddings, frame_mask)    # (B, T, D) -> Prediction
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from curve_core.config import CurveConfig
from curve_core.losses import (
    LossTerms,
    aleatoric_cross_entropy,
    gaussian_kl_sum,
    prototype_diversity,
    uncertainty_calibration,
)
from curve_core.model.graph_builders import NUM_RULE_RELATIONS, dense_relations, rule_relations
from curve_core.model.intervention import PrototypeIntervention, UncertaintyGate, relation_sigma
from curve_core.model.node_encoder import VariationalNodeEncoder, reparameterise
from curve_core.model.outputs import CurveOutput, FrameEncoding, Posteriors, Prediction
from curve_core.model.pooling import SAGPoolReadout
from curve_core.model.relation_encoder import VariationalRelationEncoder
from curve_core.model.rgcn import RelationalGraphConv, incoming_matrix
from curve_core.model.structure import (
    EdgeScorer,
    mean_weights,
    normalise_incoming,
    pair_mask,
    prune_topk_threshold,
)
from curve_core.model.temporal import AleatoricHead, TemporalAttention, predictive_uncertainty


def rgcn_relations(config: CurveConfig) -> int:
    """Edge types the RGCN sees: one for the dense graph, the rule vocabulary, or |R|."""
    if config.graph_builder == "dense":
        return 1
    if config.graph_builder == "rule":
        return NUM_RULE_RELATIONS
    return config.num_relations


@dataclass
class _Graph:
    relations: Tensor  # (F, N, N, R) bool
    weight: Tensor  # (F, N, N, R)
    score: Tensor  # (F, N, N)
    sigma: Tensor  # (F, N, N)
    rel_mu: Tensor | None = None  # (F, N, N, R)
    rel_logvar: Tensor | None = None  # (F, N, N, R)


class CurveModel(nn.Module):
    """CURVE and the baselines that share its features, RGCN, pooling and temporal head.

    Args:
        config (CurveConfig): the architecture; ``config.graph_builder`` picks the variant.

    Shapes:
        - :meth:`encode_frames`: ``x (F, N, 15)``, ``node_mask (F, N)`` -> :class:`FrameEncoding`
        - :meth:`temporal`: ``embeddings (B, T, D)``, ``frame_mask (B, T)`` -> :class:`Prediction`
        - :meth:`forward`: ``x (B, T, N, 15)``, ``node_mask (B, T, N)``, ``frame_mask (B, T)``,
          ``target (B,)`` and ``class_weight (2,)`` optional -> ``(CurveOutput, LossTerms | None)``
    """

    def __init__(self, config: CurveConfig) -> None:
        super().__init__()
        config.validate()
        self.config = c = config
        learned = c.graph_builder in ("curve", "rs2g")
        # Node posteriors only feed relation inference; the RGCN reasons over the object
        # features themselves, as in RS2G (CURVE changes only topology and relation learning).
        self.node_encoder = (
            VariationalNodeEncoder(
                c.feature_dim, c.encoder_hidden, c.node_latent_dim, c.variational
            )
            if learned
            else None
        )
        self.relation_encoder = (
            VariationalRelationEncoder(
                c.node_latent_dim, c.encoder_hidden, c.num_relations, c.variational
            )
            if learned
            else None
        )
        self.scorer = EdgeScorer(c.num_relations, c.score_hidden) if learned else None
        intervene = c.graph_builder == "curve" and c.use_intervention
        self.intervention = (
            PrototypeIntervention(c.num_relations, c.num_prototypes, c.attention_dim)
            if intervene
            else None
        )
        self.gate = UncertaintyGate(c.gate_hidden) if intervene and c.use_uncertainty else None
        r = rgcn_relations(c)
        widths = [c.feature_dim] + [c.gcn_hidden] * c.gcn_layers
        # A ModuleList, so the convolutions are trained and saved (RS2G kept them in a list).
        self.convs = nn.ModuleList(
            RelationalGraphConv(w_in, w_out, r) for w_in, w_out in itertools.pairwise(widths)
        )
        self.dropout = nn.Dropout(c.dropout)
        self.pool = SAGPoolReadout(c.gcn_hidden, r, c.pool_ratio)
        self.temporal_module = TemporalAttention(c.gcn_hidden, c.temporal_in, c.lstm_hidden)
        self.head = AleatoricHead(c.lstm_hidden, c.head_hidden, 2, c.dropout)

    # ------------------------------------------------------------------ public API
    @property
    def embedding_dim(self) -> int:
        return self.config.gcn_hidden

    def encode_frames(self, x: Tensor, node_mask: Tensor) -> FrameEncoding:
        """Encode frames independently into graph embeddings and their kept edges."""
        return self._encode(x, node_mask)[0]

    def temporal(self, embeddings: Tensor, frame_mask: Tensor) -> Prediction:
        """Sequence prediction from per-frame embeddings (valid frames left-aligned)."""
        logits_mu, logits_logvar = self.head(self.temporal_module(embeddings, frame_mask))
        return Prediction(
            probability=torch.softmax(logits_mu, dim=-1)[:, 1],
            uncertainty=predictive_uncertainty(logits_logvar),
            logits_mu=logits_mu,
            logits_logvar=logits_logvar,
        )

    def forward(
        self,
        x: Tensor,
        node_mask: Tensor,
        frame_mask: Tensor,
        target: Tensor | None = None,
        class_weight: Tensor | None = None,
    ) -> tuple[CurveOutput, LossTerms | None]:
        b, t = frame_mask.shape
        frames, posteriors = self._encode_bucketed(x[frame_mask], node_mask[frame_mask])
        embeddings = frames.embedding.new_zeros(b, t, self.embedding_dim)
        embeddings[frame_mask] = frames.embedding  # (B, T, D)
        prediction = self.temporal(embeddings, frame_mask)
        output = CurveOutput(prediction=prediction, frames=frames, embeddings=embeddings)
        loss = None if target is None else self.loss(prediction, posteriors, target, class_weight)
        return output, loss

    def loss(
        self,
        prediction: Prediction,
        posteriors: list[Posteriors],
        target: Tensor,
        class_weight: Tensor | None = None,
    ) -> LossTerms:
        """The composite objective of App. C (baselines: the same head losses, no KL/div)."""
        c = self.config
        mu, logvar = prediction.logits_mu, prediction.logits_logvar
        noise = torch.randn((c.mc_samples, *mu.shape), dtype=mu.dtype, device=mu.device)
        pred = aleatoric_cross_entropy(mu, logvar, target, noise, class_weight)
        unc = uncertainty_calibration(mu, logvar, target, c.unc_margin, c.unc_min)
        zero = mu.new_zeros(())
        div = prototype_diversity(self.intervention.C) if self.intervention is not None else zero
        kl = zero
        if posteriors:
            node = [gaussian_kl_sum(p.node_mu, p.node_logvar, p.node_mask) for p in posteriors]
            rel = [gaussian_kl_sum(p.rel_mu, p.rel_logvar, p.pair_mask) for p in posteriors]
            for terms in (node, rel):  # mean over all node (relation) posteriors of the batch
                kl = kl + sum(s for s, _ in terms) / sum(c for _, c in terms).clamp_min(1.0)
        total = pred + c.lambda_unc * unc + c.lambda_div * div + c.lambda_kl * kl
        return LossTerms(total=total, pred=pred, unc=unc, div=div, kl=kl)

    # ------------------------------------------------------------------ internals
    def _encode_bucketed(
        self, x: Tensor, node_mask: Tensor, buckets: int = 4
    ) -> tuple[FrameEncoding, list[Posteriors]]:
        """Encode frames in groups of similar node count, each trimmed to its own ``N``.

        Pair tensors cost ``N^2``; padding every frame to the batch's largest scene wastes most
        of that. Encoding is per frame and padding-invariant, so the result is the same.
        """
        counts = node_mask.sum(dim=-1)  # (F,)
        order = counts.argsort(stable=True)
        parts, posteriors = [], []
        for chunk in order.tensor_split(min(buckets, len(order))):
            n = max(int(counts[chunk].max()), 1)
            encoding, post = self._encode(x[chunk, :n], node_mask[chunk, :n])
            parts.append(encoding)
            if post is not None:
                posteriors.append(post)
        return FrameEncoding.cat(parts).select(order.argsort()), posteriors

    def _encode(self, x: Tensor, node_mask: Tensor) -> tuple[FrameEncoding, Posteriors | None]:
        sample = self.training
        pairs = pair_mask(node_mask)  # (F, N, N)
        node_mu = node_logvar = None
        if self.node_encoder is not None:
            node_mu, node_logvar = self.node_encoder(x)  # (F, N, D)
        graph = self._build_graph(x, node_mu, node_logvar, node_mask, pairs, sample)
        incoming = incoming_matrix(graph.weight)  # (F, N, N * R)
        h = x
        for conv in self.convs:
            h = torch.relu(conv(h, incoming))  # (F, N, H)
            if self.training:
                h = self.dropout(h)
        embedding, pooled = self.pool(h, incoming, node_mask)  # (F, H), (F, N)
        encoding = FrameEncoding(
            embedding=embedding,
            relations=graph.relations,
            weight=graph.weight,
            score=graph.score,
            sigma=graph.sigma,
            pooled=pooled,
            node_mask=node_mask,
        )
        posteriors = None
        if node_mu is not None and node_logvar is not None and graph.rel_logvar is not None:
            posteriors = Posteriors(
                node_mu, node_logvar, node_mask, graph.rel_mu, graph.rel_logvar, pairs
            )
        return encoding, posteriors

    def _build_graph(
        self,
        x: Tensor,
        node_mu: Tensor | None,
        node_logvar: Tensor | None,
        node_mask: Tensor,
        pairs: Tensor,
        sample: bool,
    ) -> _Graph:
        builder = self.config.graph_builder
        if builder in ("dense", "rule"):
            relations = (
                dense_relations(node_mask) if builder == "dense" else rule_relations(x, node_mask)
            )
            return _Graph(
                relations=relations,
                weight=mean_weights(relations),
                score=relations.any(dim=-1).to(x.dtype),
                sigma=torch.zeros_like(pairs, dtype=x.dtype),
            )
        z = reparameterise(node_mu, node_logvar, sample)  # (F, N, D)
        if builder == "rs2g":
            return self._rs2g_graph(z, pairs)
        return self._curve_graph(z, pairs, sample)

    def _rs2g_graph(self, z: Tensor, pairs: Tensor) -> _Graph:
        mu_ij, _ = self.relation_encoder(z)  # (F, N, N, R)
        s_ij = self.scorer(mu_ij)  # (F, N, N)
        keep = pairs & (s_ij > self.config.rs2g_threshold)
        # Confidence-weighted messages, so the edge encoder is trained (RS2G's edge encoder got
        # no gradient).
        return self._typed(
            mu_ij, keep, normalise_incoming(s_ij, keep), s_ij, torch.zeros_like(s_ij)
        )

    def _curve_graph(self, z: Tensor, pairs: Tensor, sample: bool) -> _Graph:
        c = self.config
        mu_ij, logvar_ij = self.relation_encoder(z)  # (F, N, N, R)
        sigma_ij = relation_sigma(logvar_ij)  # (F, N, N)
        mu_tilde = mu_ij
        if self.intervention is not None:
            # Without the uncertainty path the correction is applied ungated (alpha = 1).
            alpha_ij = self.gate(sigma_ij) if self.gate is not None else torch.ones_like(sigma_ij)
            mu_tilde, _ = self.intervention(mu_ij, alpha_ij)  # (F, N, N, R)
        z_tilde = reparameterise(mu_tilde, logvar_ij, sample)  # rectified sample; mean at eval
        s_ij = self.scorer(z_tilde)  # (F, N, N)
        if c.use_uncertainty:
            keep = prune_topk_threshold(s_ij, pairs, c.top_k, c.tau)
            raw = s_ij / (sigma_ij + c.weight_eps)  # w_ij ∝ 1 / (sigma_ij + eps), times score
        else:
            keep, raw = pairs, s_ij
        graph = self._typed(mu_tilde, keep, normalise_incoming(raw, keep), s_ij, sigma_ij)
        graph.rel_mu, graph.rel_logvar = mu_ij, logvar_ij
        return graph

    def _typed(
        self, mu: Tensor, keep: Tensor, weight: Tensor, score: Tensor, sigma: Tensor
    ) -> _Graph:
        """Type each kept edge by the argmax channel of its (rectified) mean (SPEC step 2)."""
        channels = torch.arange(mu.shape[-1], device=mu.device)
        relations = (mu.argmax(dim=-1, keepdim=True) == channels) & keep.unsqueeze(-1)  # (F,N,N,R)
        return _Graph(relations, weight.unsqueeze(-1) * relations, score, sigma)

    def extra_repr(self) -> str:
        c = self.config
        return f"graph_builder={c.graph_builder!r}, top_k={c.top_k}, tau={c.tau}"
