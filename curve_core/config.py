"""The one configuration dataclass that describes CURVE, its ablations and its baselines.

The same dataclass is what a checkpoint's JSON holds (``CurveConfig.to_dict`` /
``CurveConfig.from_dict``), so a checkpoint rebuilds exactly the model that wrote it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

from curve_core.features import FEATURE_DIM, Anchor, default_anchors

GraphBuilder = Literal["curve", "dense", "rs2g", "rule"]
GRAPH_BUILDERS: tuple[str, ...] = ("curve", "dense", "rs2g", "rule")
TopKGroup = Literal["target", "source"]
EdgeWeight = Literal["score_scaled", "normalised"]
EdgeTyping = Literal["soft", "one", "argmax"]
TauSelection = Literal["fixed", "validation"]
GateInput = Literal["log_sigma", "sigma"]
NodeVariance = Literal["unit", "learned"]
Readout = Literal["all", "senders"]
ShiftFeatures = Literal["input_stats", "embedding"]
CONFIG_VERSION = 4

# What every field added in config version 2 meant in version 1 (curve-v1). A checkpoint whose
# JSON has no ``config_version`` is version 1, and ``from_dict`` fills its missing fields from
# here, so it rebuilds the model that wrote it (docs/model.md, "Configuration versions").
LEGACY_V1: dict[str, Any] = {
    "config_version": 1,
    "graph_from_means": False,
    "node_variance": "learned",
    "topk_group": "source",
    "edge_weight": "normalised",
    "lambda_sparse": 0.0,
    "tau_selection": "validation",
    "edge_typing": "argmax",
    "type_temperature": 1.0,
    "prototype_init_std": 1.0,
    "attention_scaled": False,
    "gate_input": "sigma",
    "logvar_bias_init": 0.0,
    "kl_free_bits": 0.0,
    "readout": "all",
    "shift_density": False,
    "shift_features": "embedding",
}
# What the fields added in config version 3 meant in version 2 (curve-v2): no shift density
# (the post-hoc calibration's defaults are the identity, which is what version 2 returned).
LEGACY_V2: dict[str, Any] = {"shift_density": False, "shift_features": "embedding"}
# What the field added in config version 4 meant in version 3: the density was on g_t.
LEGACY_V3: dict[str, Any] = {"shift_features": "embedding"}


@dataclass
class CurveConfig:
    """Architecture and loss constants; defaults are the paper's (App. B-C) and the SPEC's.

    Variants: ``graph_builder="curve"`` is CURVE (its ablations switch ``use_intervention`` /
    ``use_uncertainty`` off); ``"dense"`` is the all-pairs GCN baseline, ``"rs2g"`` keeps learned
    edges whose confidence exceeds ``rs2g_threshold``, ``"rule"`` builds roadscene2vec-style
    distance/direction relations in image space. Every variant shares the node features, the
    RGCN, the pooling and the temporal head.
    """

    # 4: the defaults below; 3: the first curve-v3 training's (LEGACY_V3); 2: curve-v2's
    # (LEGACY_V2); 1: curve-v1's (LEGACY_V1). Informational:
    # the behaviour is set by the fields themselves, this records which defaults they came from.
    config_version: int = CONFIG_VERSION

    # --- variant ---------------------------------------------------------------------------
    graph_builder: GraphBuilder = "curve"
    use_intervention: bool = True  # False: ablation "w/o intervention" (alpha_ij = 0)
    # False: ablation "w/o uncertainty" (no gate, no inverse-variance weights, no pruning)
    use_uncertainty: bool = True
    rs2g_threshold: float = 0.25  # RS2G edge-confidence threshold (paper: 0.25, and 0.6)

    # --- input -----------------------------------------------------------------------------
    feature_dim: int = FEATURE_DIM
    window: int = 10  # T, frames per sequence / rolling-window capacity
    anchors: tuple[Anchor, ...] = field(default_factory=default_anchors)

    # --- variational scene graph (App. B.2) --------------------------------------------------
    node_latent_dim: int = 32  # dim of z_i
    encoder_hidden: int = 64  # hidden width of g (node) and h (relation) encoders
    num_relations: int = 12  # |R|, channels of mu_ij and relation types (RS2G uses 12)
    # True: the graph (z_i, mu~_ij, scores, Top-K, types) comes from the posterior means in
    # training as at inference (paper: s_ij = f_score(mu~_ij)); the variances act only through
    # sigma_ij (gate, weights) and the KL. False (v1): z_i and z~_ij are sampled in training.
    graph_from_means: bool = True
    # "unit": q(z_i | f_i) = N(mu_i, I), so the node KL is 0.5 ||mu_i||^2; with the graph built
    # from the means nothing samples z_i, and a learned node variance would get no gradient but
    # the KL's, which holds it at the prior. "learned" (v1): a log-variance head g_sigma.
    node_variance: NodeVariance = "unit"
    logvar_bias_init: float = 0.0  # initial bias of both log-variance heads (0: unit variance)

    # --- intervention (App. B.3) -------------------------------------------------------------
    num_prototypes: int = 32  # K of the prototype dictionary C (paper App. C)
    gate_hidden: int = 16  # width of the two-layer gate phi
    attention_dim: int = 16  # width of W_q / W_k projections
    prototype_init_std: float = 0.1  # std of C's N(0, std^2) init (v1: 1.0, swamped mu_ij)
    attention_scaled: bool = True  # divide the W_q/W_k logits by sqrt(attention_dim)
    gate_input: GateInput = "log_sigma"  # the gate reads log sigma_ij (v1: sigma_ij)

    # --- structure learning (App. B.4) -------------------------------------------------------
    score_hidden: int = 32  # width of f_score
    top_k: int = 3  # Top-K budget per group (SPEC: K = 3)
    # "target": each node keeps its K best incoming edges (its most relevant sources), so a
    # node can lose every out-edge; "source" (v1): each node keeps its K best out-edges.
    topk_group: TopKGroup = "target"
    tau: float = 0.9  # global score threshold: edges with s_ij > tau are kept beyond Top-K
    # "fixed": tau is a constant that the scores are trained against; "validation" (v1): tau is
    # re-chosen on the validation split after training (experiments.choose_tau).
    tau_selection: TauSelection = "fixed"
    # "score_scaled": w_ij = s_ij * w^_ij with w^_ij the inverse-variance weights normalised
    # over the target's kept incoming edges, so the loss sees the scale of s (and tau means
    # something); "normalised" (v1): w_ij = s_ij / (sigma_ij + eps) normalised over the target.
    edge_weight: EdgeWeight = "score_scaled"
    weight_eps: float = 1e-3  # epsilon of w_ij = 1 / (sigma_ij + eps)
    # "soft": a kept edge's message is split over the types by softmax(mu~_ij / temperature)
    # (types get gradient; the reported type is the argmax); "one": a single relation type;
    # "argmax" (v1): the argmax channel alone (no gradient). docs/model.md has the measurement.
    edge_typing: EdgeTyping = "soft"
    type_temperature: float = 1.0  # temperature of the soft types

    # --- reasoning ---------------------------------------------------------------------------
    gcn_hidden: int = 64
    gcn_layers: int = 2
    pool_ratio: float = 0.5  # SAGPool keeps ceil(ratio * N) nodes
    # "all": SAGPool chooses among every node (the paper); "senders": only among nodes that
    # send >= 1 kept edge, so a node pruning cut off from every receiver leaves the readout
    # too (docs/model.md: with "all" the cue reaches the decision through the readout alone).
    readout: Readout = "all"

    # --- temporal + head (RS2G lstm_attn) ----------------------------------------------------
    temporal_in: int = 50  # Linear(gcn_hidden -> 50) before the LSTM
    lstm_hidden: int = 20
    head_hidden: int = 32
    dropout: float = 0.5

    # --- losses (App. C) ---------------------------------------------------------------------
    mc_samples: int = 10  # M, Monte-Carlo logit samples of L_pred
    unc_margin: float = 0.1  # delta of the ranking hinge
    unc_min: float = 0.5  # u_min of the collapse hinge
    lambda_unc: float = 1.0
    lambda_div: float = 1e-2
    lambda_kl: float = 1e-3
    # L_sparse = mean s_ij over candidate pairs (our addition, not in the paper): with
    # score-scaled messages it is what makes scores, and so tau, choose (v1: 0).
    lambda_sparse: float = 1e-2
    # Free bits: each latent dimension's batch-mean KL is floored at this many nats, so the KL
    # term stops pulling a posterior to the prior below it (0: the plain KL). The reported KL
    # (LossTerms.kl) is always the plain one.
    kl_free_bits: float = 0.0

    # --- post-hoc outputs, fitted after training (docs/model.md, "Version 3") ------------------
    # p = sigmoid(calibration_scale * z + calibration_bias), z the collision logit: Platt
    # scaling fitted on the validation split. 1 and 0 leave the trained softmax probability.
    calibration_scale: float = 1.0
    calibration_bias: float = 0.0
    # The shift score: a class-conditional Gaussian over per-frame features, fitted on the
    # training split (curve_core/model/density.py); its buffers travel with the weights. The
    # features: "input_stats" (the node features' mean, spread and count) or "embedding" (g_t).
    shift_density: bool = True
    shift_features: ShiftFeatures = "input_stats"

    def __post_init__(self) -> None:
        self.anchors = tuple(
            a if isinstance(a, Anchor) else Anchor(a["name"], a["category"], tuple(a["box"]))
            for a in self.anchors
        )
        self.validate()

    @property
    def variational(self) -> bool:
        """Whether node/relation encoders are Gaussian posteriors (CURVE and its ablations)."""
        return self.graph_builder == "curve"

    @property
    def num_anchors(self) -> int:
        return len(self.anchors)

    def validate(self) -> None:
        if self.graph_builder not in GRAPH_BUILDERS:
            raise ValueError(
                f"graph_builder must be one of {GRAPH_BUILDERS}, got {self.graph_builder!r}"
            )
        if self.graph_builder != "curve" and not (self.use_intervention and self.use_uncertainty):
            raise ValueError(
                "the intervention/uncertainty ablations apply to graph_builder='curve'"
            )
        positive = ("window", "node_latent_dim", "encoder_hidden", "num_relations", "gcn_hidden")
        for name in (*positive, "gcn_layers", "num_prototypes", "top_k", "mc_samples"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 < self.pool_ratio <= 1.0:
            raise ValueError(f"pool_ratio must be in (0, 1], got {self.pool_ratio}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.feature_dim != FEATURE_DIM:
            raise ValueError(f"feature_dim must be {FEATURE_DIM}, got {self.feature_dim}")
        if self.config_version not in range(1, CONFIG_VERSION + 1):
            raise ValueError(
                f"config_version must be 1 to {CONFIG_VERSION}, got {self.config_version}"
            )
        if not (math.isfinite(self.calibration_scale) and self.calibration_scale > 0):
            raise ValueError(f"calibration_scale must be > 0, got {self.calibration_scale}")
        if not math.isfinite(self.calibration_bias):
            raise ValueError(f"calibration_bias must be finite, got {self.calibration_bias}")
        choices = {
            "topk_group": ("target", "source"),
            "edge_weight": ("score_scaled", "normalised"),
            "edge_typing": ("soft", "one", "argmax"),
            "tau_selection": ("fixed", "validation"),
            "gate_input": ("log_sigma", "sigma"),
            "node_variance": ("unit", "learned"),
            "readout": ("all", "senders"),
            "shift_features": ("input_stats", "embedding"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("type_temperature", "prototype_init_std"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("lambda_sparse", "kl_free_bits", "lambda_kl"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.lambda_sparse > 0 and self.edge_weight != "score_scaled":
            raise ValueError(
                "lambda_sparse needs edge_weight='score_scaled': with per-target normalised "
                "weights the loss cannot see the scale of s_ij, so L_sparse only shrinks it"
            )
        if self.graph_from_means and self.node_variance == "learned":
            raise ValueError(
                "graph_from_means=True with node_variance='learned': nothing samples z_i, so the "
                "node log-variance head would be trained by the KL alone (use 'unit')"
            )
        if self.tau_selection == "fixed" and self.edge_weight != "score_scaled":
            raise ValueError(
                "tau_selection='fixed' needs edge_weight='score_scaled' (otherwise nothing "
                "trains the scores against tau)"
            )

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["anchors"] = [asdict(a) for a in self.anchors]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CurveConfig:
        """Rebuild a config from JSON; a dict without ``config_version`` is a version-1 one.

        Older dicts lack the fields added since; they get the meaning those fields had in their
        version (:data:`LEGACY_V1`, :data:`LEGACY_V2`, :data:`LEGACY_V3`), not today's defaults.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown CurveConfig fields: {unknown}")
        if "config_version" not in data:
            data = {**LEGACY_V1, **data}
        elif data["config_version"] == 2:
            data = {**LEGACY_V2, **data}
        elif data["config_version"] == 3:
            data = {**LEGACY_V3, **data}
        return cls(**data)

    @classmethod
    def legacy(cls, **overrides: Any) -> CurveConfig:
        """curve-v1's configuration (version 1), with ``overrides``."""
        return cls(**{**LEGACY_V1, **overrides})
