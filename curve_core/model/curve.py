"""CURVE: the whole per-frame pipeline and the temporal head, composed from the stage modules.

Per frame (SPEC §2, steps 1-7): node posteriors -> relation posteriors -> uncertainty gate and
prototype intervention -> scores and Top-K ∪ tau pruning -> uncertainty-weighted RGCN -> SAGPool
and mean readout. Over frames (steps 8-9): LSTM-attention and the aleatoric head.

The two halves are public separately, so a service can cache each frame's encoding and re-run
only the cheap temporal step when a new frame arrives:

    enc = model.encode_frames(x, node_mask)          # (F, N, 15) -> FrameEncoding
    pred = model.temporal(embeddings, frame_mask, frame_shift)  # (B, T, D) -> Prediction

The shift score is per frame (``enc.shift``, cached with the embedding) and averaged over the
window by ``temporal``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import torch
from torch import Tensor, nn

from curve_core.config import CurveConfig
from curve_core.losses import (
    LossTerms,
    aleatoric_cross_entropy,
    gaussian_kl_dims,
    gaussian_kl_sum,
    prototype_diversity,
    uncertainty_calibration,
)
from curve_core.model.density import FrameDensity, input_statistics, window_shift
from curve_core.model.graph_builders import NUM_RULE_RELATIONS, dense_relations, rule_relations
from curve_core.model.intervention import PrototypeIntervention, UncertaintyGate, relation_sigma
from curve_core.model.node_encoder import VariationalNodeEncoder, reparameterise
from curve_core.model.outputs import (
    CurveOutput,
    FrameEncoding,
    Posteriors,
    Prediction,
    collision_logit,
)
from curve_core.model.pooling import SAGPoolReadout
from curve_core.model.relation_encoder import VariationalRelationEncoder
from curve_core.model.rgcn import RelationalGraphConv, incoming_matrix
from curve_core.model.structure import (
    EdgeScorer,
    edge_weights,
    mean_weights,
    normalise_incoming,
    pair_mask,
    prune_topk_threshold,
)
from curve_core.model.temporal import AleatoricHead, TemporalAttention, predictive_uncertainty


def rgcn_relations(config: CurveConfig) -> int:
    """Edge types the RGCN sees: one (dense graph, one-type edges), the rule vocabulary, or |R|."""
    learned = config.graph_builder in ("curve", "rs2g")
    if config.graph_builder == "dense" or (learned and config.edge_typing == "one"):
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
    alpha: Tensor | None = None  # (F, N, N), the gate
    mu_tilde: Tensor | None = None  # (F, N, N, R), the rectified mean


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
                c.feature_dim,
                c.encoder_hidden,
                c.node_latent_dim,
                c.variational,
                c.logvar_bias_init,
                learn_variance=c.node_variance == "learned",
            )
            if learned
            else None
        )
        self.relation_encoder = (
            VariationalRelationEncoder(
                c.node_latent_dim,
                c.encoder_hidden,
                c.num_relations,
                c.variational,
                c.logvar_bias_init,
                # Without the uncertainty path and without sampling nothing reads sigma_ij.
                learn_variance=c.use_uncertainty or not c.graph_from_means,
            )
            if learned
            else None
        )
        self.scorer = EdgeScorer(c.num_relations, c.score_hidden) if learned else None
        intervene = c.graph_builder == "curve" and c.use_intervention
        self.intervention = (
            PrototypeIntervention(
                c.num_relations,
                c.num_prototypes,
                c.attention_dim,
                c.prototype_init_std,
                c.attention_scaled,
            )
            if intervene
            else None
        )
        self.gate = (
            UncertaintyGate(c.gate_hidden, c.gate_input == "log_sigma")
            if intervene and c.use_uncertainty
            else None
        )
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
        self.density = FrameDensity(self.shift_feature_dim) if c.shift_density else None

    # ------------------------------------------------------------------ public API
    @property
    def embedding_dim(self) -> int:
        return self.config.gcn_hidden

    @property
    def shift_feature_dim(self) -> int:
        """K, the size of the features the shift density is fitted on (``model/density.py``)."""
        if self.config.shift_features == "embedding":
            return self.embedding_dim
        return 2 * self.config.feature_dim + 1

    @property
    def has_shift(self) -> bool:
        """Whether the model returns a shift score: its density is there and fitted."""
        return self.density is not None and bool(self.density.fitted)

    def shift_features(self, x: Tensor, node_mask: Tensor, embedding: Tensor) -> Tensor:
        """What the shift density scores per frame, ``(F, K)``, from the frames ``x (F, N, 15)``,
        ``node_mask (F, N)`` and their embeddings ``(F, D)``."""
        if self.config.shift_features == "embedding":
            return embedding
        return input_statistics(x, node_mask)

    def frame_shift(self, x: Tensor, node_mask: Tensor, embedding: Tensor) -> Tensor | None:
        """Each frame's distance from the training frames ``(F,)``; ``None`` without a fitted
        density."""
        density = self.density
        if density is None or not bool(density.fitted):
            return None
        return density(self.shift_features(x, node_mask, embedding))

    def encode_frames(self, x: Tensor, node_mask: Tensor) -> FrameEncoding:
        """Encode frames independently into graph embeddings, their kept edges and each
        frame's shift distance."""
        encoding = self._encode(x, node_mask)[0]
        return replace(encoding, shift=self.frame_shift(x, node_mask, encoding.embedding))

    def temporal(
        self, embeddings: Tensor, frame_mask: Tensor, frame_shift: Tensor | None = None
    ) -> Prediction:
        """Sequence prediction from per-frame embeddings ``(B, T, D)`` (valid frames
        left-aligned); the shift score is the window's mean of ``frame_shift (B, T)`` when the
        model has a fitted density and it is given."""
        c = self.config
        logits_mu, logits_logvar = self.head(self.temporal_module(embeddings, frame_mask))
        if c.calibration_scale == 1.0 and c.calibration_bias == 0.0:
            probability = torch.softmax(logits_mu, dim=-1)[:, 1]
        else:  # Platt scaling of the collision logit, fitted on validation
            logit = collision_logit(logits_mu)
            probability = torch.sigmoid(c.calibration_scale * logit + c.calibration_bias)
        shift = None
        if frame_shift is not None and self.has_shift:
            shift = window_shift(frame_shift, frame_mask)
        return Prediction(
            probability=probability,
            uncertainty=predictive_uncertainty(logits_logvar),
            logits_mu=logits_mu,
            logits_logvar=logits_logvar,
            shift=shift,
        )

    def set_calibration(self, scale: float, bias: float) -> None:
        """Use ``p = sigmoid(scale * z + bias)`` from now on (recorded in ``self.config``)."""
        self.config = replace(self.config, calibration_scale=scale, calibration_bias=bias)

    def forward(
        self,
        x: Tensor,
        node_mask: Tensor,
        frame_mask: Tensor,
        target: Tensor | None = None,
        class_weight: Tensor | None = None,
    ) -> tuple[CurveOutput, LossTerms | None]:
        b, t = frame_mask.shape
        x_valid, mask_valid = x[frame_mask], node_mask[frame_mask]  # (F, N, 15), (F, N)
        frames, posteriors = self._encode_bucketed(x_valid, mask_valid)
        frames = replace(frames, shift=self.frame_shift(x_valid, mask_valid, frames.embedding))
        embeddings = frames.embedding.new_zeros(b, t, self.embedding_dim)
        embeddings[frame_mask] = frames.embedding  # (B, T, D)
        frame_shift = None
        if frames.shift is not None:
            frame_shift = frames.shift.new_zeros(b, t)
            frame_shift[frame_mask] = frames.shift  # (B, T)
        prediction = self.temporal(embeddings, frame_mask, frame_shift)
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
        kl = kl_objective = kl_mu = sparse = zero
        if posteriors:
            kl, kl_objective, kl_mu = self._kl(posteriors)
            if c.lambda_sparse > 0:  # L_sparse: mean s_ij over the candidate pairs of the batch
                scores = [(p.score * p.pair_mask).sum() for p in posteriors if p.score is not None]
                count = sum(p.pair_mask.sum() for p in posteriors).clamp_min(1)
                sparse = sum(scores) / count
        total = pred + c.lambda_unc * unc + c.lambda_div * div + c.lambda_kl * kl_objective
        if c.lambda_sparse > 0:
            total = total + c.lambda_sparse * sparse
        return LossTerms(
            total=total, pred=pred, unc=unc, div=div, kl=kl, sparse=sparse, kl_mu=kl_mu
        )

    def _kl(self, posteriors: list[Posteriors]) -> tuple[Tensor, Tensor, Tensor]:
        """L_KL (App. C.4) as reported, as optimised (free bits, if set), and its mean part.

        Each of the node and the relation terms is a mean over the batch's posteriors of the KL
        summed over latent dimensions; free bits floor each dimension's batch mean at
        ``kl_free_bits`` nats before the sum. The mean part, 0.5 ||mu||^2 (for monitoring), is
        what stays when the variances are ignored: it is 0 exactly when the means carry nothing.
        """
        fb = self.config.kl_free_bits
        kl = objective = mean_part = posteriors[0].node_mu.new_zeros(())
        groups = (
            [(p.node_mu, p.node_logvar, p.node_mask) for p in posteriors],
            [(p.rel_mu, p.rel_logvar, p.pair_mask) for p in posteriors],
        )
        for group in groups:  # mean over all node (relation) posteriors of the batch
            with torch.no_grad():
                parts = [gaussian_kl_sum(m, torch.zeros_like(m), mask) for m, _, mask in group]
                mean_part = mean_part + sum(s for s, _ in parts) / sum(
                    n for _, n in parts
                ).clamp_min(1.0)
            if fb > 0:
                dims = [gaussian_kl_dims(mu, logvar, mask) for mu, logvar, mask in group]
                count = sum(n for _, n in dims).clamp_min(1.0)
                per_dim = sum(d for d, _ in dims) / count  # (D,)
                kl = kl + per_dim.sum()
                objective = objective + per_dim.clamp_min(fb).sum()
            else:
                terms = [gaussian_kl_sum(mu, logvar, mask) for mu, logvar, mask in group]
                term = sum(s for s, _ in terms) / sum(n for _, n in terms).clamp_min(1.0)
                kl, objective = kl + term, objective + term
        return kl, objective, mean_part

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
        embedding, pooled = self.pool(h, incoming, self._readout_mask(graph.weight, node_mask))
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
                node_mu, node_logvar, node_mask, graph.rel_mu, graph.rel_logvar, pairs, graph.score
            )
        return encoding, posteriors

    def _readout_mask(self, weight: Tensor, node_mask: Tensor) -> Tensor:
        """The nodes SAGPool may keep ``(F, N)``: all real nodes, or (``readout="senders"``)
        those that send >= 1 kept edge (``weight (F, N, N, R)``, source first); a frame with
        no sender keeps all its nodes."""
        if self.config.readout == "all":
            return node_mask
        senders = node_mask & (weight.abs().sum(dim=(2, 3)) > 0)  # (F, N)
        return torch.where(senders.any(dim=-1, keepdim=True), senders, node_mask)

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
        sample = sample and not self.config.graph_from_means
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
        mu_tilde, alpha_ij = mu_ij, None
        if self.intervention is not None:
            # Without the uncertainty path the correction is applied ungated (alpha = 1).
            alpha_ij = self.gate(sigma_ij) if self.gate is not None else torch.ones_like(sigma_ij)
            mu_tilde, _ = self.intervention(mu_ij, alpha_ij)  # (F, N, N, R)
        # s_ij = f_score(mu~_ij) (App. B.4); curve-v1 scored the rectified sample in training.
        z_tilde = reparameterise(mu_tilde, logvar_ij, sample)  # mean unless sampling
        s_ij = self.scorer(z_tilde)  # (F, N, N)
        if c.use_uncertainty:
            keep = prune_topk_threshold(s_ij, pairs, c.top_k, c.tau, c.topk_group)
            weight = edge_weights(s_ij, sigma_ij, keep, c.edge_weight, c.weight_eps)
        else:  # ablation: every pair, no inverse-variance weights
            keep = pairs
            weight = edge_weights(s_ij, None, keep, c.edge_weight)
        graph = self._typed(mu_tilde, keep, weight, s_ij, sigma_ij)
        graph.rel_mu, graph.rel_logvar = mu_ij, logvar_ij
        graph.alpha, graph.mu_tilde = alpha_ij, mu_tilde
        return graph

    def _typed(
        self, mu: Tensor, keep: Tensor, weight: Tensor, score: Tensor, sigma: Tensor
    ) -> _Graph:
        """Type the kept edges from the (rectified) mean (SPEC step 2), per ``edge_typing``.

        The reported type (``relations``) is the argmax channel; ``soft`` splits the message
        over the types by :math:`\\mathrm{softmax}(\\tilde{\\mu}_{ij} / T)` so that the typing
        gets gradient, ``one`` puts every edge on a single type, ``argmax`` (curve-v1) sends
        the whole message on the argmax type.
        """
        c = self.config
        if c.edge_typing == "one":
            relations = keep.unsqueeze(-1)  # (F, N, N, 1)
            return _Graph(relations, weight.unsqueeze(-1) * relations, score, sigma)
        channels = torch.arange(mu.shape[-1], device=mu.device)
        relations = (mu.argmax(dim=-1, keepdim=True) == channels) & keep.unsqueeze(-1)  # (F,N,N,R)
        if c.edge_typing == "soft":
            soft = torch.softmax(mu / c.type_temperature, dim=-1)  # (F, N, N, R)
            return _Graph(relations, (weight * keep).unsqueeze(-1) * soft, score, sigma)
        return _Graph(relations, weight.unsqueeze(-1) * relations, score, sigma)

    @torch.no_grad()
    def relation_diagnostics(self, x: Tensor, node_mask: Tensor) -> dict[str, Tensor]:
        """CURVE's per-pair relation quantities in eval mode, over real ordered pairs.

        Returns flat ``(P,)`` tensors: ``sigma`` (sigma_ij), ``alpha`` (the gate; 0 without
        the intervention), ``correction`` (||alpha_ij z_s||), ``mu_norm`` (||mu_ij||) and
        ``score`` (s_ij). Shapes: ``x (F, N, 15)``, ``node_mask (F, N)``.
        """
        if self.config.graph_builder != "curve":
            raise ValueError("relation_diagnostics needs graph_builder='curve'")
        was_training = self.training
        self.eval()
        pairs = pair_mask(node_mask)  # (F, N, N)
        node_mu, node_logvar = self.node_encoder(x)  # (F, N, D)
        graph = self._build_graph(x, node_mu, node_logvar, node_mask, pairs, False)
        self.train(was_training)
        alpha = graph.alpha if graph.alpha is not None else torch.zeros_like(graph.sigma)
        correction = (graph.mu_tilde - graph.rel_mu).norm(dim=-1)  # (F, N, N)
        return {
            "sigma": graph.sigma[pairs],
            "alpha": alpha[pairs],
            "correction": correction[pairs],
            "mu_norm": graph.rel_mu.norm(dim=-1)[pairs],
            "score": graph.score[pairs],
        }

    def extra_repr(self) -> str:
        c = self.config
        return (
            f"graph_builder={c.graph_builder!r}, config_version={c.config_version}, "
            f"top_k={c.top_k} per {c.topk_group}, tau={c.tau} ({c.tau_selection}), "
            f"edge_typing={c.edge_typing!r}, graph_from_means={c.graph_from_means}"
        )
