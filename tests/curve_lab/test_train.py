"""A toy separable task: the model must learn it (the end-to-end check that training works)."""

import pytest
import torch

from curve_core.config import LEGACY_V1
from curve_core.model.curve import CurveModel
from curve_lab.dataset import SequenceTensors
from curve_lab.train import EvalOutputs, TrainConfig, consistency_weight, fit, predict
from tests.curve_lab.helpers import toy_sequences


@pytest.mark.slow
def test_reaches_near_perfect_training_accuracy_on_a_toy_task(make_config) -> None:
    config = make_config(window=4, dropout=0.1)
    data = toy_sequences(64, seed=0, window=4)
    model = CurveModel(config)
    before = predict(model, data).metrics()["acc"]
    result = fit(
        model,
        data,
        data,
        TrainConfig(
            lr=3e-3, weight_decay=0.0, batch_size=16, epochs=75, patience=75, clutter_augment=False
        ),
    )  # 4 batches an epoch: 300 steps
    after = predict(model, data).metrics()
    assert after["acc"] >= 0.97, (before, after, result.best_epoch)
    assert after["auc"] >= 0.99


@pytest.mark.slow
def test_counterfactual_training_still_learns_the_toy_task_and_ties_the_pair(make_config) -> None:
    config = make_config(window=4, dropout=0.1)
    data = toy_sequences(64, seed=0, window=4)
    model = CurveModel(config)
    result = fit(
        model,
        data,
        data,
        TrainConfig(lr=3e-3, weight_decay=0.0, batch_size=16, epochs=40, patience=40),
    )
    assert predict(model, data).metrics()["auc"] >= 0.99, result.best_epoch
    assert all("cons" in row for row in result.history)
    assert result.history[-1]["cons"] < 0.01  # the pair's logits are tied


def test_sequence_tensors_shapes_and_subset() -> None:
    data = toy_sequences(6, seed=1, window=3)
    assert data.x.shape[:2] == (6, 3) and data.x.shape[-1] == 15
    assert data.frame_mask.all() and data.label.tolist() == [0, 1, 0, 1, 0, 1]
    part = data.subset([1, 2])
    assert len(part) == 2 and part.x.shape[2] == int(part.node_mask.sum(-1).max())
    batches = list(data.batches(4))
    assert [len(b) for b in batches] == [4, 2]
    assert torch.equal(SequenceTensors.concat(batches).label, data.label)


def test_on_epoch_sees_every_epoch_and_an_eval_mode_read_leaves_training_unchanged(
    make_config,
) -> None:
    data = toy_sequences(16, seed=2, window=3)
    config = TrainConfig(batch_size=8, epochs=3, patience=3, seed=5)

    def run(on_epoch=None) -> list[dict[str, float]]:
        torch.manual_seed(0)
        model = CurveModel(make_config(window=3))
        return fit(model, data, data, config, progress=lambda _: None, on_epoch=on_epoch).history

    seen: list[dict[str, float]] = []

    def probe(model: CurveModel, row: dict[str, float], _val: EvalOutputs) -> None:
        seen.append(row)
        predict(model, data)  # what curve_lab/bench/training_probe does each epoch

    history = run(probe)
    assert [r["epoch"] for r in seen] == [1, 2, 3] and seen == history
    assert run() == history


@pytest.mark.slow  # a short training run per version
@pytest.mark.parametrize("version", [2, 1])
def test_a_short_toy_run_shows_the_kl_leaving_the_prior(make_config, version: int) -> None:
    """Config v2: the posteriors' means fall toward the prior, then leave it as the graph path
    learns (the means' KL ends above where it started). curve-v1 decays to the prior instead,
    because its training graphs are samples (docs/model.md, "Configuration versions")."""
    overrides = {} if version == 2 else dict(LEGACY_V1)
    torch.manual_seed(0)
    model = CurveModel(make_config(window=4, dropout=0.1, **overrides))
    data = toy_sequences(64, seed=0, window=4)
    config = TrainConfig(lr=3e-3, weight_decay=0.0, batch_size=16, epochs=16, patience=16)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # one reduction order, and fast on a busy machine
    try:
        history = fit(model, data, data, config, progress=lambda _: None).history
    finally:
        torch.set_num_threads(threads)
    kl = [row["kl_mu"] for row in history]  # 0.5 ||mu||^2 per posterior, node + relation
    if version == 2:
        assert kl[-1] > kl[0] and kl[-1] > 3 * min(kl), kl
    else:
        assert kl[-1] < 0.2 * kl[0] and kl[-1] <= 1.05 * min(kl), kl


def test_the_consistency_weight_ramps_from_zero_over_the_warm_up() -> None:
    ramped = TrainConfig(lambda_consistency=2.0, consistency_warmup_epochs=4)
    weights = [consistency_weight(ramped, epoch) for epoch in range(1, 8)]
    assert weights == [0.0, 0.5, 1.0, 1.5, 2.0, 2.0, 2.0]
    assert consistency_weight(TrainConfig(lambda_consistency=2.0), 1) == 2.0
