"""The one configuration dataclass that describes CURVE, its ablations and its baselines.

The same dataclass is what a checkpoint's JSON holds (``CurveConfig.to_dict`` /
``CurveConfig.from_dict``), so a checkpoint rebuilds exactly the model that wrote it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

from curve_core.features import FEATURE_DIM, Anchor, default_anchors

GraphBuilder = Literal["curve", "dense", "rs2g", "rule"]
GRAPH_BUILDERS: tuple[str, ...] = ("curve", "dense", "rs2g", "rule")


@dataclass
class CurveConfig:
    """Architecture and loss constants; defaults are the paper's (App. B-C) and the SPEC's.

    Variants: ``graph_builder="curve"`` is CURVE (its ablations switch ``use_intervention`` /
    ``use_uncertainty`` off); ``"dense"`` is the all-pairs GCN baseline, ``"rs2g"`` keeps learned
    edges whose confidence exceeds ``rs2g_threshold``, ``"rule"`` builds roadscene2vec-style
    distance/direction relations in image space. Every variant shares the node features, the
    RGCN, the pooling and the temporal head.
    """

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

    # --- intervention (App. B.3) -------------------------------------------------------------
    num_prototypes: int = 32  # K of the prototype dictionary C (paper App. C)
    gate_hidden: int = 16  # width of the two-layer gate phi
    attention_dim: int = 16  # width of W_q / W_k projections

    # --- structure learning (App. B.4) -------------------------------------------------------
    score_hidden: int = 32  # width of f_score
    top_k: int = 3  # per-node Top-K out-edges (SPEC: K = 3)
    tau: float = 0.9  # global score threshold; re-chosen on validation and stored
    weight_eps: float = 1e-3  # epsilon of w_ij = 1 / (sigma_ij + eps)

    # --- reasoning ---------------------------------------------------------------------------
    gcn_hidden: int = 64
    gcn_layers: int = 2
    pool_ratio: float = 0.5  # SAGPool keeps ceil(ratio * N) nodes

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

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["anchors"] = [asdict(a) for a in self.anchors]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CurveConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown CurveConfig fields: {unknown}")
        return cls(**data)
