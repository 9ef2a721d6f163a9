"""The inference path: CURVE's eval-mode forward in fewer, larger ops, tested equal to eager.

:class:`~curve_core.model.curve.CurveModel` is the reference: one module per paper stage,
differentiable, what training runs. This module rebuilds the same eval-mode computation from a
trained model's weights, for serving (the eager path costs about one aten op per line of the
reference, each a few microseconds, on tensors of a few hundred elements):

- Linear maps that follow each other without a nonlinearity are multiplied out once, at build
  time: the node encoder's mean head into the relation encoder's source/target layers, the
  prototype attention's ``W_q`` and keys into one ``R x K`` matrix (App. B.3's logits are
  linear in :math:`\\mu_{ij}`), the calibration into the head's output layer. The relation
  encoder's two heads (mean, log-variance) are one matmul.
- Pair tensors are target-major, ``[f, j, i]`` (target ``j``, source ``i``), so the RGCN's
  incoming matrix is a view, not a copy, and the outputs in the reference's source-major layout
  are transposed views.
- Each RGCN layer's root weight is one more relation, a self-loop: a layer is one matmul and one
  batched matmul.
- The LSTM runs over the padded window (it is causal, so the valid steps are the packed
  sequence's) and the last state is read at each sequence's length; for a compiler it is
  unrolled into its cell equations.
- Nothing branches on data, so the same code scripts (TorchScript) and exports
  (``torch.export``) as it is: see :mod:`curve_core.model.compiled`.

Only the CURVE graph builder (and its ablations, every config version) has this path;
:func:`unsupported_reason` says why a model has not, and the caller keeps the eager model.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import Tensor, nn

from curve_core.model.curve import CurveModel, rgcn_relations
from curve_core.model.outputs import FrameEncoding, Prediction
from curve_core.model.rgcn import RelationalGraphConv

EncoderOutputs = tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]
"""``embedding (F, D)``, ``relations (F, N, N, R)`` bool, ``weight (F, N, N, R)``,
``score (F, N, N)``, ``sigma (F, N, N)``, ``pooled (F, N)`` bool: a :class:`FrameEncoding`
less its ``node_mask``, each ``[f, i, j]`` source-major as in the reference."""

TemporalOutputs = tuple[Tensor, Tensor, Tensor, Tensor]
"""``probability (B,)``, ``uncertainty (B,)``, ``logits_mu (B, 2)``, ``logits_logvar (B, 2)``:
a :class:`Prediction` less its shift score (a few ops on the frames' cached distances, which
:class:`~curve_core.model.compiled.InferencePath` averages with the reference's own code)."""


FLOAT32_TINY = torch.finfo(torch.float32).tiny  # the floor of normalise_incoming's divisor


def unsupported_reason(model: CurveModel) -> str | None:
    """Why ``model`` has no inference path (``None``: it has one)."""
    c = model.config
    if c.graph_builder != "curve":
        return f"graph_builder={c.graph_builder!r} (only 'curve' and its ablations have one)"
    if model.training:
        return "the model is in training mode (the inference path is eval-mode only)"
    return None


def _linear(layer: nn.Linear) -> tuple[Tensor, Tensor]:
    """``(W^T, b)`` of a linear layer as detached copies: ``x @ W^T + b``."""
    w = layer.weight.detach().T.clone()
    b = layer.bias.detach().clone() if layer.bias is not None else w.new_zeros(w.shape[1])
    return w, b


class FusedRelationalConv(nn.Module):
    """:class:`~curve_core.model.rgcn.RelationalGraphConv` with its root as one more relation.

    .. math::
        h_j' = \\sum_{r \\in R \\cup \\{0\\}} \\sum_i a_{ij,r} W_r h_i + b,
        \\quad a_{ij,0} = [i = j]

    so a layer is one matmul (every :math:`W_r h_i` and :math:`W_0 h_i`) and one batched
    matmul with the incoming matrix of :meth:`InferenceEncoder._incoming`.

    Args:
        conv (RelationalGraphConv): the layer whose weights are copied.

    Shapes:
        - input: ``h (F, N, in)``, ``incoming (F, N, N * (R + 1))``, ``[f, j, i * (R + 1) + r]``
        - output: ``(F, N, out)``
    """

    def __init__(self, conv: RelationalGraphConv) -> None:
        super().__init__()
        weight = conv.weight.detach()  # (in, R, out)
        root = conv.root.detach().unsqueeze(1)  # (in, 1, out)
        self.register_buffer("weight", torch.cat([weight, root], dim=1).flatten(1))
        bias = conv.bias if conv.bias is not None else torch.zeros(conv.out_channels)
        self.register_buffer("bias", bias.detach().clone())  # (out,)
        self.relations_plus_root = conv.num_relations + 1

    def forward(self, h: Tensor, incoming: Tensor) -> Tensor:
        f, n, _ = h.shape
        transformed = torch.matmul(h, self.weight).reshape(f, n * self.relations_plus_root, -1)
        return torch.baddbmm(self.bias, incoming, transformed)  # (F, N, out)


class InferenceEncoder(nn.Module):
    """Stages 1-7 of :meth:`CurveModel.encode_frames` in eval mode, from fused weights.

    Computes the reference's equations (node posterior means, relation posteriors, gate and
    prototype intervention, :math:`s_{ij}`, Top-K ∪ :math:`\\tau`, edge weights, typed RGCN,
    SAGPool) with the rewrites listed in the module docstring; the model it is built from is
    copied, not kept.

    Args:
        model (CurveModel): a CURVE model in eval mode (see :func:`unsupported_reason`).

    Shapes:
        - input: ``x (F, N, 15)``, ``node_mask (F, N)`` boolean
        - output: :data:`EncoderOutputs`
    """

    def __init__(self, model: CurveModel) -> None:
        super().__init__()
        reason = unsupported_reason(model)
        if reason is not None:
            raise ValueError(f"no inference path: {reason}")
        c = model.config
        self.num_relations = c.num_relations
        self.top_k, self.tau, self.weight_eps = c.top_k, c.tau, c.weight_eps
        self.tiny = FLOAT32_TINY
        self.by_target = c.topk_group == "target"
        self.score_scaled = c.edge_weight == "score_scaled"
        self.prune = c.use_uncertainty  # the ablation keeps every pair, unweighted
        self.typing, self.temperature = c.edge_typing, c.type_temperature
        self.senders_only = c.readout == "senders"
        self.pool_ratio = c.pool_ratio
        self.rgcn_relations = rgcn_relations(c)
        self._fuse_encoders(model)
        self._fuse_intervention(model)
        self._fuse_convs(model)

    # ------------------------------------------------------------------ build
    def _fuse_encoders(self, model: CurveModel) -> None:
        """Node trunk; node mean head times the relation encoder's source and target layers.

        :math:`[W_s z_i + b_s; W_t z_i]` with :math:`z_i = W_\\mu h_i + b_\\mu` is one linear
        map of the trunk's output :math:`h_i`.
        """
        node, rel = model.node_encoder, model.relation_encoder
        assert node is not None and rel is not None
        self.register_buffer("trunk_w", _linear(node.trunk[0])[0])
        self.register_buffer("trunk_b", _linear(node.trunk[0])[1])
        w_mu, b_mu = _linear(node.mu)  # (H_n, D), (D,)
        w_s, b_s = _linear(rel.source)  # (D, H_r)
        w_t = rel.target.weight.detach().T  # (D, H_r)
        w_st = torch.cat([w_s, w_t], dim=1)  # (D, 2 H_r)
        self.register_buffer("pair_w", w_mu @ w_st)  # (H_n, 2 H_r)
        self.register_buffer("pair_b", b_mu @ w_st + torch.cat([b_s, torch.zeros_like(b_s)]))
        self.learned_sigma = rel.logvar is not None
        self.hidden = w_s.shape[1]

    def _fuse_intervention(self, model: CurveModel) -> None:
        """The relation heads as one matmul (mean, half log-variance); the attention as one.

        The attention logits :math:`(W_q \\mu_{ij})^\\top (W_k c_k) / \\sqrt{d_a}` are
        :math:`\\mu_{ij}^\\top M` with :math:`M = W_q^\\top (W_k C^\\top) / \\sqrt{d_a}` fixed
        (``R x K``). Folding :math:`M` into the mean head as well would save a matmul but
        multiply a ``H_r``-wide input instead of an ``R``-wide one: more arithmetic per pair.
        """
        rel, intervention, gate = model.relation_encoder, model.intervention, model.gate
        assert rel is not None and model.scorer is not None
        w_mu, b_mu = _linear(rel.mu)  # (H_r, R), (R,)
        blocks_w, blocks_b = [w_mu], [b_mu]
        if rel.logvar is not None:
            w_lv, b_lv = _linear(rel.logvar)
            blocks_w.append(0.5 * w_lv)  # exp(0.5 logvar) = sigma per channel
            blocks_b.append(0.5 * b_lv)
        self.intervene = intervention is not None
        self.gated = gate is not None
        if intervention is not None:
            keys = intervention.W_k(intervention.C).detach()  # (K, A)
            m = intervention.W_q.weight.detach().T @ keys.T  # (R, K)
            if intervention.scaled:
                m = m / math.sqrt(intervention.attention_dim)
            # Zero rows against the log-variance block: the logits read the heads' output as
            # it is, without first copying out its mean half.
            rows = torch.zeros(len(blocks_w) * rel.num_relations - m.shape[0], m.shape[1])
            self.register_buffer("attention_m", torch.cat([m, rows]))  # (2R, K), zeros below R
            self.register_buffer("prototypes", intervention.C.detach().clone())  # (K, R)
        self.register_buffer("heads_w", torch.cat(blocks_w, dim=1))  # (H_r, 2R)
        self.register_buffer("heads_b", torch.cat(blocks_b))
        self.gate_log = gate is not None and gate.log_input
        if gate is not None:
            w1, b1 = _linear(gate.net[0])  # (1, G), (G,)
            w2, b2 = _linear(gate.net[2])  # (G, 1), (1,)
            self.register_buffer("gate_w1", w1[0])
            self.register_buffer("gate_b1", b1)
            self.register_buffer("gate_w2", w2[:, 0])  # (G,): a dot product, not a matmul
            self.register_buffer("gate_b2", b2)
        w1, b1 = _linear(model.scorer.net[0])
        w2, b2 = _linear(model.scorer.net[2])
        self.register_buffer("score_w1", w1)
        self.register_buffer("score_b1", b1)
        self.register_buffer("score_w2", w2[:, 0])  # (S,)
        self.register_buffer("score_b2", b2)

    def _fuse_convs(self, model: CurveModel) -> None:
        self.convs = nn.ModuleList(FusedRelationalConv(conv) for conv in model.convs)
        self.pool_score = FusedRelationalConv(model.pool.score)

    # ------------------------------------------------------------------ forward
    def forward(self, x: Tensor, node_mask: Tensor) -> EncoderOutputs:
        n = node_mask.shape[1]
        mu, sigma, score, keep, weight = self._graph(x, node_mask)  # [f, j, i] target-major
        relations, typed = self._typed(mu, keep, weight)  # (F, N, N, R) each
        incoming = self._incoming(typed, n)  # (F, N, N * (R + 1))
        h = x
        for conv in self.convs:
            h = conv(h, incoming).relu_()  # (F, N, H)
        readout = self._readout_mask(typed, node_mask)
        embedding, pooled = self._pool(h, incoming, readout)
        return (
            embedding,
            relations.transpose(1, 2),  # (F, N, N, R), [f, i, j]
            typed.transpose(1, 2),
            score.transpose(1, 2),  # (F, N, N)
            sigma.transpose(1, 2),
            pooled,
        )

    def _graph(self, x: Tensor, node_mask: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """Relation means, sigma, scores, kept edges and edge weights, all ``[f, j, i]``."""
        f, n = node_mask.shape
        trunk = torch.addmm(self.trunk_b, x.reshape(f * n, -1), self.trunk_w).relu_()
        st = torch.addmm(self.pair_b, trunk, self.pair_w).reshape(f, n, 2, self.hidden)
        source, target = st[:, :, 0], st[:, :, 1]  # (F, N, H_r) each
        pair = (target.unsqueeze(2) + source.unsqueeze(1)).relu_()  # (F, N_j, N_i, H_r)
        heads = torch.addmm(self.heads_b, pair.reshape(f * n * n, -1), self.heads_w)
        heads = heads.reshape(f, n, n, -1)  # (F, N, N, 2R)
        r = self.num_relations
        mu = heads[..., :r]  # (F, N, N, R)
        if self.learned_sigma:
            sigma = heads[..., r : 2 * r].exp().mean(dim=-1)  # (F, N, N)
        else:
            sigma = torch.ones_like(mu[..., 0])
        if self.intervene:
            mu = self._intervene(mu, heads, sigma)
        score = self._score(mu)  # (F, N, N)
        pairs = self._pairs(node_mask)
        keep, weight = self._prune(score, sigma, pairs)
        return mu, sigma, score, keep, weight

    def _intervene(self, mu: Tensor, heads: Tensor, sigma: Tensor) -> Tensor:
        """:math:`\\tilde{\\mu}_{ij} = \\mu_{ij} + \\alpha_{ij} \\sum_k a_{ij,k} c_k`."""
        if self.gated:
            u = sigma.log() if self.gate_log else sigma
            hidden = torch.addcmul(self.gate_b1, u.unsqueeze(-1), self.gate_w1).tanh_()
            alpha = torch.sigmoid((hidden * self.gate_w2).sum(-1, keepdim=True) + self.gate_b2)
        else:  # the ablation without uncertainty: the correction ungated
            alpha = torch.ones_like(sigma).unsqueeze(-1)
        logits = torch.matmul(heads, self.attention_m)  # (F, N, N, K)
        z_s = torch.matmul(torch.softmax(logits, dim=-1), self.prototypes)  # (F, N, N, R)
        return torch.addcmul(mu, alpha, z_s)

    def _score(self, mu: Tensor) -> Tensor:
        """:math:`s_{ij} = f_{score}(\\tilde{\\mu}_{ij})`."""
        hidden = torch.matmul(mu, self.score_w1).add_(self.score_b1).relu_()
        return torch.sigmoid((hidden * self.score_w2).sum(-1) + self.score_b2)  # (F, N, N)

    def _pairs(self, node_mask: Tensor) -> Tensor:
        n = node_mask.shape[-1]
        eye = torch.eye(n, dtype=torch.bool, device=node_mask.device)
        return node_mask.unsqueeze(-1) & node_mask.unsqueeze(-2) & ~eye  # (F, N, N), symmetric

    def _prune(self, score: Tensor, sigma: Tensor, pairs: Tensor) -> tuple[Tensor, Tensor]:
        """Top-K ∪ tau (per target: over sources, the last axis) and the kept-edge weights.

        ``score_scaled``: :math:`w_{ij} = s_{ij} \\hat{w}_{ij}`; ``normalised`` (v1):
        :math:`s_{ij} / (\\sigma_{ij} + \\epsilon)` normalised; both over the target's kept
        sources (``structure.edge_weights``).
        """
        if not self.prune:  # the ablation: every pair, no inverse-variance weights
            keep = pairs
            raw = torch.ones_like(score) if self.score_scaled else score
        else:
            keep = pairs & (score > self.tau)
            k = min(self.top_k, max(score.shape[-1] - 1, 0))
            if k > 0:
                dim = -1 if self.by_target else -2  # target-major: sources on the last axis
                masked = score.masked_fill(~pairs, float("-inf"))
                top = masked.topk(k, dim=dim).indices
                keep = keep | (torch.zeros_like(pairs).scatter_(dim, top, True) & pairs)
            if self.score_scaled:
                raw = 1.0 / (sigma + self.weight_eps)
            else:
                raw = score / (sigma + self.weight_eps)
        kept = torch.where(keep, raw, 0.0)
        total = kept.sum(dim=-1, keepdim=True).clamp_min(self.tiny)  # (F, N, 1)
        weight = kept / total
        return keep, score * weight if self.score_scaled else weight

    def _typed(self, mu: Tensor, keep: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
        """Reported (argmax) types and the message weight per type, as ``_typed`` of eager."""
        if self.typing == "one":
            relations = keep.unsqueeze(-1)  # (F, N, N, 1)
            return relations, weight.unsqueeze(-1) * relations
        channels = torch.arange(mu.shape[-1], device=mu.device)
        relations = (mu.argmax(dim=-1, keepdim=True) == channels) & keep.unsqueeze(-1)
        if self.typing == "soft":
            logits = mu if self.temperature == 1.0 else mu / self.temperature
            return relations, weight.unsqueeze(-1) * torch.softmax(logits, dim=-1)
        return relations, weight.unsqueeze(-1) * relations

    def _incoming(self, typed: Tensor, n: int) -> Tensor:
        """``[f, j, i * (R + 1) + r]``: the typed weights, then the self-loop of the root."""
        f = typed.shape[0]
        eye = torch.eye(n, dtype=typed.dtype, device=typed.device).expand(f, n, n)
        both = torch.cat([typed, eye.unsqueeze(-1)], dim=-1)  # (F, N, N, R + 1)
        return both.reshape(f, n, -1)

    def _readout_mask(self, typed: Tensor, node_mask: Tensor) -> Tensor:
        if not self.senders_only:
            return node_mask
        senders = node_mask & (typed.abs().sum(dim=(1, 3)) > 0)  # a source sends to any target
        return torch.where(senders.any(dim=-1, keepdim=True), senders, node_mask)

    def _pool(self, h: Tensor, incoming: Tensor, node_mask: Tensor) -> tuple[Tensor, Tensor]:
        """SAGPool's top ``ceil(ratio n)`` nodes and :math:`g = mean_{idx} h_i \\tanh(y_i)`."""
        y = self.pool_score(h, incoming).squeeze(-1)  # (F, N)
        k = torch.ceil(self.pool_ratio * node_mask.sum(dim=-1, keepdim=True))  # (F, 1)
        masked = y.masked_fill(~node_mask, float("-inf"))
        order = masked.argsort(dim=-1, descending=True, stable=True)
        kept = (order.argsort(dim=-1) < k) & node_mask  # (F, N)
        gate = torch.tanh(y) * kept  # (F, N)
        g = torch.bmm(gate.unsqueeze(1), h).squeeze(1)  # (F, C)
        return g / kept.sum(dim=-1, keepdim=True).clamp_min(1), kept


class InferenceTemporal(nn.Module):
    """Stages 8-9 and the calibration of :meth:`CurveModel.temporal`, in eval mode.

    The LSTM runs over every step of the padded window instead of a packed sequence: it is
    causal, so the valid steps are the same, and the last state is ``o_{L-1}`` of a
    length-``L`` sequence (one layer). Padded steps get no attention, as in the reference.
    The head's two output layers (and the calibrated logit ``a z + b``) are one matmul.

    Args:
        model (CurveModel): the model whose temporal module and head are copied.
        unrolled (bool, optional): run the LSTM as its cell equations step by step, for a
            compiled form (default: ``False``: ``nn.LSTM``).

    Shapes:
        - input: ``embeddings (B, T, D)``, ``frame_mask (B, T)`` boolean prefix mask
        - output: :data:`TemporalOutputs`
    """

    def __init__(self, model: CurveModel, unrolled: bool = False) -> None:
        super().__init__()
        c, temporal, head = model.config, model.temporal_module, model.head
        if temporal.lstm.num_layers != 1 or temporal.lstm.bidirectional:
            raise ValueError("the inference path reads the last state of one forward layer")
        self.register_buffer("proj_w", _linear(temporal.proj)[0])
        self.register_buffer("proj_b", _linear(temporal.proj)[1])
        self.lstm = copy.deepcopy(temporal.lstm).eval()
        self.unrolled = unrolled
        lstm = temporal.lstm
        self.register_buffer("w_ih", lstm.weight_ih_l0.detach().T.clone())  # (P, 4H)
        self.register_buffer("w_hh", lstm.weight_hh_l0.detach().T.clone())  # (H, 4H)
        self.register_buffer("b_lstm", (lstm.bias_ih_l0 + lstm.bias_hh_l0).detach().clone())
        self.lstm_hidden = lstm.hidden_size
        self.window = c.window
        self.register_buffer("head_w1", _linear(head.net[0])[0])
        self.register_buffer("head_b1", _linear(head.net[0])[1])
        w_mu, b_mu = _linear(head.mu)  # (H, 2), (2,)
        w_lv, b_lv = _linear(head.logvar)
        self.calibrated = not (c.calibration_scale == 1.0 and c.calibration_bias == 0.0)
        a, bias = c.calibration_scale, c.calibration_bias
        w_z = a * (w_mu[:, 1:] - w_mu[:, :1])  # a z + b, z = logit_1 - logit_0
        b_z = a * (b_mu[1:] - b_mu[:1]) + bias
        self.register_buffer("head_w2", torch.cat([w_mu, w_lv, w_z], dim=1))  # (H, 5)
        self.register_buffer("head_b2", torch.cat([b_mu, b_lv, b_z]))

    def forward(self, embeddings: Tensor, frame_mask: Tensor) -> TemporalOutputs:
        b, t, _ = embeddings.shape
        flat = embeddings.reshape(b * t, -1)
        projected = torch.addmm(self.proj_b, flat, self.proj_w).relu_().reshape(b, t, -1)
        steps = self._unrolled_lstm(projected) if self.unrolled else self.lstm(projected)[0]
        lengths = frame_mask.sum(dim=-1)  # (B,)
        index = (lengths - 1).clamp_min(0).view(b, 1, 1).expand(b, 1, steps.shape[-1])
        last = steps.gather(1, index)  # (B, 1, H): the state after each sequence's last frame
        logits = torch.bmm(last, steps.transpose(1, 2))  # (B, 1, T)
        attention = torch.softmax(logits.masked_fill(~frame_mask.unsqueeze(1), float("-inf")), -1)
        context = torch.bmm(attention, steps).squeeze(1)  # (B, H)
        hidden = torch.addmm(self.head_b1, context, self.head_w1).relu_()
        out = torch.addmm(self.head_b2, hidden, self.head_w2)  # (B, 5)
        logits_mu, logits_logvar = out[:, :2], out[:, 2:4]
        if self.calibrated:
            probability = torch.sigmoid(out[:, 4])
        else:
            probability = torch.softmax(logits_mu, dim=-1)[:, 1]
        uncertainty = torch.exp(0.5 * logits_logvar).mean(dim=-1)
        return probability, uncertainty, logits_mu, logits_logvar

    def _unrolled_lstm(self, x: Tensor) -> Tensor:
        """``nn.LSTM``'s equations step by step, the input gates of all steps in one matmul.

        .. math::
            (i, f, g, o)_t = W_{ih} x_t + W_{hh} h_{t-1} + b, \\quad
            c_t = \\sigma(f) c_{t-1} + \\sigma(i) \\tanh(g), \\quad
            h_t = \\sigma(o) \\tanh(c_t)

        For a compiler, which fuses each step's pointwise work (``nn.LSTM`` on CPU is one
        oneDNN call whose set-up costs more than the arithmetic at these sizes).
        """
        b, t, _ = x.shape
        k = self.lstm_hidden
        gates_x = torch.addmm(self.b_lstm, x.reshape(b * t, -1), self.w_ih).reshape(b, t, -1)
        h = x.new_zeros(b, k)
        c = x.new_zeros(b, k)
        steps: list[Tensor] = []
        for step in range(t):
            gates = torch.addmm(gates_x[:, step], h, self.w_hh)  # (B, 4H): i, f, g, o
            i, f = torch.sigmoid(gates[:, :k]), torch.sigmoid(gates[:, k : 2 * k])
            g, o = torch.tanh(gates[:, 2 * k : 3 * k]), torch.sigmoid(gates[:, 3 * k :])
            c = f * c + i * g
            h = o * torch.tanh(c)
            steps.append(h)
        return torch.stack(steps, dim=1)  # (B, T, H)


def encoding_from(
    outputs: EncoderOutputs, node_mask: Tensor, shift: Tensor | None = None
) -> FrameEncoding:
    """The reference's :class:`FrameEncoding` from :class:`InferenceEncoder`'s outputs and the
    frames' shift distances."""
    embedding, relations, weight, score, sigma, pooled = outputs
    return FrameEncoding(embedding, relations, weight, score, sigma, pooled, node_mask, shift)


def prediction_from(outputs: TemporalOutputs, shift: Tensor | None = None) -> Prediction:
    """The reference's :class:`Prediction` from :class:`InferenceTemporal`'s outputs and the
    window's shift score."""
    probability, uncertainty, logits_mu, logits_logvar = outputs
    return Prediction(probability, uncertainty, logits_mu, logits_logvar, shift)
