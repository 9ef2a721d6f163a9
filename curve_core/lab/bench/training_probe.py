"""Per-epoch diagnostics of one training run on the paper protocol (prints a table).

    curve bench training-probe [--variant curve] [--what-if none] [--epochs 20] [--seed 0]

Each row is one epoch: the mean training L_pred and KL, then on the validation split in eval
mode (what model selection sees): AUC, the mean collision probability, Avg Deg, and the share
of a frame's kept edges that carry the frame's most common relation type; last, that share on
the graphs training samples from the same frames. The probe leaves the random state as it
found it, so with ``--what-if none`` the run is the same as
``curve evaluate --protocol paper --variants V --seeds S`` up to that epoch.

``--what-if`` trains a changed model, to test explanations of CURVE's early volatility
(``docs/model.md``, "Known training behaviour"). These are diagnostics, not variants:

- ``one-type``: every kept edge gets relation type 0.
- ``soft-type``: each kept edge's message is split over the types by softmax of the rectified
  mean; the reported type stays the argmax.
- ``straight-through``: argmax types forward, the softmax's gradient backward.
- ``no-sampling``: posterior means in training too (no reparameterisation noise).
- ``small-prototypes``: prototypes initialised with std 0.1 instead of 1.
- ``no-kl``: lambda_KL = 0.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import torch
from torch import Tensor

from curve_core.config import CurveConfig
from curve_core.lab.dataset import SequenceTensors
from curve_core.lab.experiments import VARIANTS, ProtocolSizes, build_benchmark, variant_config
from curve_core.lab.train import EvalOutputs, TrainConfig, fit
from curve_core.model.curve import CurveModel

WHAT_IFS = (
    "none",
    "one-type",
    "soft-type",
    "straight-through",
    "no-sampling",
    "small-prototypes",
    "no-kl",
)


class OneType(CurveModel):
    def _typed(self, mu: Tensor, keep: Tensor, weight: Tensor, score: Tensor, sigma: Tensor):
        graph = super()._typed(mu, keep, weight, score, sigma)
        graph.relations = torch.zeros_like(graph.relations)
        graph.relations[..., 0] = keep
        graph.weight = weight.unsqueeze(-1) * graph.relations
        return graph


class SoftType(CurveModel):
    straight_through = False

    def _typed(self, mu: Tensor, keep: Tensor, weight: Tensor, score: Tensor, sigma: Tensor):
        graph = super()._typed(mu, keep, weight, score, sigma)
        soft = torch.softmax(mu, dim=-1)  # (F, N, N, R)
        if self.straight_through:
            soft = graph.relations.to(mu.dtype) + soft - soft.detach()
        graph.weight = (weight * keep).unsqueeze(-1) * soft
        return graph


class StraightThrough(SoftType):
    straight_through = True


class NoSampling(CurveModel):
    def _build_graph(self, x, node_mu, node_logvar, node_mask, pairs, sample):
        return super()._build_graph(x, node_mu, node_logvar, node_mask, pairs, False)


def build_model(variant: str, what_if: str) -> CurveModel:
    config = variant_config(variant)
    if what_if == "no-kl":
        config = replace(config, lambda_kl=0.0)
    cls = {
        "one-type": OneType,
        "soft-type": SoftType,
        "straight-through": StraightThrough,
        "no-sampling": NoSampling,
    }.get(what_if, CurveModel)
    model = cls(config)
    if what_if == "small-prototypes":
        if model.intervention is None:
            raise SystemExit(f"{variant} has no prototypes")
        torch.nn.init.normal_(model.intervention.C, std=0.1)
    return model


@torch.inference_mode()
def modal_type_share(model: CurveModel, data: SequenceTensors, sampled: bool) -> float:
    """Mean over frames of (edges of the frame's most common type) / (kept edges).

    ``sampled``: the graphs training sees (reparameterised posteriors), drawn with the RNG
    state saved and restored, so that reading them leaves the run unchanged.
    """
    model.train(sampled)
    rng = torch.get_rng_state()
    shares = []
    for batch in data.batches(128):
        frames = model.encode_frames(batch.x[batch.frame_mask], batch.node_mask[batch.frame_mask])
        per_type = frames.relations.sum(dim=(1, 2)).double()  # (F, R)
        edges = per_type.sum(dim=1)
        has = edges > 0
        shares.append(per_type.max(dim=1).values[has] / edges[has])
    torch.set_rng_state(rng)
    model.train()
    return float(torch.cat(shares).mean()) if shares else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="curve", choices=list(VARIANTS))
    parser.add_argument("--what-if", default="none", choices=WHAT_IFS)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bench = build_benchmark("paper", CurveConfig(), ProtocolSizes())
    torch.manual_seed(args.seed)  # as the pipeline does before building each run's model
    model = build_model(args.variant, args.what_if)
    print(f"# {args.variant}, what-if {args.what_if}, seed {args.seed}, paper protocol")
    print(
        "| epoch | L_pred | KL | val AUC | val mean p | Avg Deg | modal type share "
        "| modal type share, sampled |"
    )
    print("|---|---|---|---|---|---|---|---|")

    def row(m: CurveModel, r: dict[str, float], val: EvalOutputs) -> None:
        metrics = val.metrics()
        share, sampled = (modal_type_share(m, bench.val, s) for s in (False, True))
        print(
            f"| {r['epoch']:.0f} | {r['pred']:.4f} | {r['kl']:.3f} | {r['val_auc']:.4f} "
            f"| {val.probability.mean():.3f} | {metrics['avg_degree']:.2f} | {share:.2f} "
            f"| {sampled:.2f} |",
            flush=True,
        )

    start = time.monotonic()
    config = TrainConfig(epochs=args.epochs, patience=args.epochs, seed=args.seed)
    fit(model, bench.train, bench.val, config, progress=lambda _: None, on_epoch=row)
    print(f"# {time.monotonic() - start:.0f} s")


if __name__ == "__main__":
    main()
