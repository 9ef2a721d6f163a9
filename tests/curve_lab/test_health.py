"""The training-health figures on tiny hand-made inputs."""

import math

import torch

from curve_core.config import LEGACY_V1
from curve_core.features import CATEGORY_INDEX
from curve_core.model.curve import CurveModel
from curve_lab.dataset import SequenceTensors
from curve_lab.health import graph_health, relation_spread, training_health
from tests.factories import random_frames


def one_sequence(n: int = 7, clutter: int = 2) -> SequenceTensors:
    """One sequence of three frames of ``n`` boxes: ``clutter`` light boxes, then cars."""
    x = random_frames(3, n)  # (3, N, 15)
    x[..., 6:] = 0.0
    x[:, :clutter, 6 + CATEGORY_INDEX["light"]] = 1.0
    x[:, clutter:, 6 + CATEGORY_INDEX["car"]] = 1.0
    return SequenceTensors(
        x=x[None], node_mask=torch.ones(1, 3, n, dtype=torch.bool),
        frame_mask=torch.ones(1, 3, dtype=torch.bool), label=torch.tensor([1]),
    )  # fmt: skip


def test_graph_health_reads_v2_as_one_graph_and_leaves_rng_and_mode_alone(make_config) -> None:
    data = one_sequence()
    v2 = CurveModel(make_config(edge_typing="one")).eval()
    v1 = CurveModel(make_config(**LEGACY_V1)).eval()
    state = torch.get_rng_state()
    health = graph_health(v2, data)
    assert torch.equal(torch.get_rng_state(), state) and not v2.training
    soft = graph_health(CurveModel(make_config()), data)  # the default, soft types
    assert soft["jaccard"] == 1.0 and 0.0 <= soft["type_entropy"] <= 2.0  # log2 |R| = 2
    assert health["jaccard"] == 1.0  # the same graph in training and eval mode
    assert health["type_entropy"] == 0.0 and health["modal_share"] == 1.0  # one type
    assert 0.0 <= health["clutter_silenced"] <= 1.0
    enc = v2.encode_frames(data.x[0], data.node_mask[0])
    out_degree = enc.relations.any(-1)[:, :2].sum(-1).double()  # (3, 2): the light boxes
    assert math.isclose(health["clutter_out_degree"], float(out_degree.mean()))
    assert graph_health(v1, data)["jaccard"] < 1.0  # curve-v1 trains on sampled graphs
    assert graph_health(CurveModel(make_config(**LEGACY_V1, top_k=6)), data)["jaccard"] == 1.0


def test_relation_spread_and_training_health(make_config) -> None:
    spread = relation_spread(CurveModel(make_config()), one_sequence())
    assert spread["sigma_std"] >= 0 and 0 < spread["alpha_mean"] < 1
    assert spread["correction"] < spread["mu_norm"]  # prototypes at the relation's scale
    history = [
        {"epoch": e, "kl": kl, "val_auc": auc}
        for e, kl, auc in [(1, 0.5, 0.6), (6, 0.1, 0.4), (7, 0.35, 0.7), (8, 0.2, 0.45)]
    ]
    health = training_health(history)
    assert health["kl_passes_epoch"] == 7 and health["low_auc_epochs"] == [6, 8]
    assert health["val_auc_after_5"] == (0.4, 0.7)
    assert training_health(history[:2])["kl_passes_epoch"] is None
