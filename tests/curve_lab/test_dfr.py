"""Last-layer retraining: the refitted collision logit ignores what the copies resample."""

from __future__ import annotations

import torch

from curve_core.features import Detection, Frame, default_anchors
from curve_core.model.curve import CurveModel
from curve_core.model.outputs import collision_logit
from curve_lab.dataset import SequenceTensors
from curve_lab.dfr import DfrConfig, fit_output_layer, head_features, refit_last_layer
from tests.factories import state_dicts_equal, tiny_config


def _cue_features(n: int, views: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Feature 0 carries the label; feature 1 is the cue: tied to the label in view 0 and
    redrawn independently of it in every other view (a counterfactual copy)."""
    g = torch.Generator().manual_seed(seed)
    label = (torch.rand(n, generator=g) < 0.3).long()
    signal = label.double() * 2 - 1 + 0.8 * torch.randn(n, generator=g, dtype=torch.float64)
    views_ = []
    for v in range(views):
        cue = label.double() if v == 0 else (torch.rand(n, generator=g) < 0.5).double()
        views_.append(torch.stack([signal, cue], dim=-1))
    return torch.stack(views_).float(), label


def test_the_refitted_logit_drops_the_cue_and_keeps_the_signal() -> None:
    features, label = _cue_features(2_000, 5, 0)
    start = (torch.tensor([0.2, 3.0]), torch.tensor(0.0))  # a model that reads the cue
    w, _, terms = fit_output_layer(features, label, start, DfrConfig())
    assert abs(float(w[1])) < 0.1 * abs(float(w[0]))
    assert float(w[0]) > 0.5 and terms["cons"] < 0.02


def _windows(n: int, t: int = 3) -> SequenceTensors:
    sequences, labels = [], []
    for i in range(n):
        dets = [Detection("car", (40 + 4 * (i % 2), 30, 70, 55)), Detection("sign", (3, 2, 8, 9))]
        sequences.append([Frame(128, 72, dets) for _ in range(t)])
        labels.append(i % 2)
    return SequenceTensors.from_frames(sequences, labels, default_anchors(), t)


def test_refitting_changes_only_the_collision_row_of_the_output_layer() -> None:
    torch.manual_seed(0)
    model = CurveModel(tiny_config())
    before = CurveModel(tiny_config())
    before.load_state_dict(model.state_dict())
    data = _windows(12)
    refit_last_layer(model, data, DfrConfig(copies=2, max_iter=20))
    old = before.state_dict()
    changed = {k for k, v in model.state_dict().items() if not torch.equal(v, old[k])}
    assert changed <= {"head.mu.weight", "head.mu.bias"}
    assert torch.equal(model.head.mu.weight[0], before.head.mu.weight[0])
    assert not state_dicts_equal(model, before)
    h = head_features(model, data)
    with torch.no_grad():
        output, _ = model(data.x, data.node_mask, data.frame_mask)
        w = model.head.mu.weight[1] - model.head.mu.weight[0]
        expected = h @ w + (model.head.mu.bias[1] - model.head.mu.bias[0])
    assert torch.allclose(collision_logit(output.prediction.logits_mu), expected, atol=1e-5)
