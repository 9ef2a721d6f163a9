"""Per-epoch diagnostics of one training run on the paper protocol (prints a table).

    python -m curve_lab.bench.training_probe [--variant curve] [--config 2] [--what-if none]
        [--set FIELD=VALUE ...] [--epochs 20] [--seed 0] [--threads 1]

Each row is one epoch: the mean training L_pred and KL (the plain KL, also under free bits)
and KL_mu, the means' part of the KL (0.5 ||mu||^2 per posterior: 0 exactly when the means
carry nothing, whatever the variances do), then on the validation split in eval mode (what
model selection sees): AUC, the mean collision probability, Avg Deg, the Jaccard overlap of the
kept edges in training mode with those in eval mode (same frames; the training-mode graph drawn
with the RNG saved and restored), the entropy of the kept edges' reported types (bits; log2 12
= 3.58 is uniform over 12 types), the share of a frame's kept edges on its most common type,
the mean number of out-edges a light/sign node keeps and the share of light/sign nodes that
keep none, and the mean ± std over real pairs of sigma_ij and of the gate alpha_ij. A summary
follows: the first epoch after 5 whose KL passes 0.3, the epochs after 5 with validation AUC
< 0.5, and, for the epoch model selection keeps, sigma_ij, alpha_ij, ||alpha_ij z_s|| and
||mu_ij|| on source (validation) against shifted frames. The probe leaves the random state
as it found it, so with ``--config 1 --what-if none`` the run is the same as curve-v1's
``curve evaluate --protocol paper --variants V --seeds S`` up to that epoch.

``--config 1`` is curve-v1's configuration, ``--config 2`` today's defaults; ``--set`` changes
single fields on top (``--set edge_typing=one --set kl_free_bits=0.05``).

``--what-if`` trains a changed model, to test explanations of curve-v1's early volatility
(``docs/model.md``, "curve-v1's known training behaviour"). These are diagnostics, not variants;
the three typing what-ifs replace argmax typing, so they set ``edge_typing="argmax"`` first:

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
import math
import time
from dataclasses import fields, replace
from typing import Any

import torch
from torch import Tensor

from curve_core.config import CurveConfig
from curve_core.model.curve import CurveModel
from curve_lab.experiments import VARIANTS, ProtocolSizes, build_benchmark, variant_config
from curve_lab.health import graph_health, relation_spread, training_health
from curve_lab.train import EvalOutputs, TrainConfig, fit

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


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["edge_typing=one", "tau=1.0"]`` -> typed CurveConfig overrides."""
    types = {f.name: f.type for f in fields(CurveConfig)}
    out: dict[str, Any] = {}
    for item in items:
        name, _, value = item.partition("=")
        if name not in types:
            raise SystemExit(f"--set: unknown CurveConfig field {name!r}")
        kind = str(types[name])
        if kind == "bool":
            out[name] = value.lower() in ("1", "true", "yes")
        elif kind == "int":
            out[name] = int(value)
        elif kind == "float":
            out[name] = float(value)
        else:
            out[name] = value
    return out


def build_model(
    variant: str,
    what_if: str,
    config_version: int = 2,
    overrides: dict[str, Any] | None = None,
) -> CurveModel:
    base = CurveConfig.legacy() if config_version == 1 else CurveConfig()
    config = replace(variant_config(variant, base), **(overrides or {}))
    if what_if in ("one-type", "soft-type", "straight-through"):
        config = replace(config, edge_typing="argmax")  # these replace the argmax typing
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="curve", choices=list(VARIANTS))
    parser.add_argument(
        "--config", type=int, default=2, choices=(1, 2), help="1: curve-v1; 2: today's defaults"
    )
    parser.add_argument("--what-if", default="none", choices=WHAT_IFS)
    parser.add_argument(
        "--set", action="append", default=[], metavar="FIELD=VALUE", help="a CurveConfig field"
    )
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bench = build_benchmark("paper", CurveConfig(), ProtocolSizes())
    torch.manual_seed(args.seed)  # as the pipeline does before building each run's model
    model = build_model(args.variant, args.what_if, args.config, parse_overrides(args.set))
    curve = model.config.graph_builder == "curve"
    sets = " ".join(f"--set {s}" for s in args.set)
    print(
        f"# {args.variant}, config {args.config} {sets}, what-if {args.what_if}, "
        f"seed {args.seed}, paper protocol"
    )
    print(
        "| epoch | L_pred | KL | KL_mu | val AUC | val mean p | Avg Deg | Jaccard | type H "
        "| modal share | light/sign out-deg | silenced | sigma_ij | alpha_ij |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows: list[dict[str, float]] = []

    def row(m: CurveModel, r: dict[str, float], val: EvalOutputs) -> None:
        metrics = val.metrics()
        h = graph_health(m, bench.val)
        spread = relation_spread(m, bench.val) if curve else {}
        rows.append({**r, **h})
        sig = f"{spread['sigma_mean']:.2f} ± {spread['sigma_std']:.2f}" if spread else "-"
        alp = f"{spread['alpha_mean']:.2f} ± {spread['alpha_std']:.2f}" if spread else "-"
        print(
            f"| {r['epoch']:.0f} | {r['pred']:.4f} | {r['kl']:.3f} | {r['kl_mu']:.3f} "
            f"| {r['val_auc']:.4f} "
            f"| {val.probability.mean():.3f} | {metrics['avg_degree']:.2f} | {h['jaccard']:.2f} "
            f"| {h['type_entropy']:.2f} | {h['modal_share']:.2f} "
            f"| {h['clutter_out_degree']:.2f} | {h['clutter_silenced']:.2f} | {sig} | {alp} |",
            flush=True,
        )

    start = time.monotonic()
    config = TrainConfig(epochs=args.epochs, patience=args.epochs, seed=args.seed)
    result = fit(model, bench.train, bench.val, config, progress=lambda _: None, on_epoch=row)
    seconds = time.monotonic() - start
    print(summary(rows))
    if curve:  # fit hands back the selected weights
        print(
            f"\nSelected epoch {result.best_epoch} (validation AUC {result.best_val_auc:.4f}):\n"
            "\n| frames | sigma_ij | alpha_ij | ‖alpha z_s‖ | ‖mu_ij‖ |\n|---|---|---|---|---|"
        )
        for name, data in (("source (val)", bench.val), ("shifted", bench.shifted)):
            v = relation_spread(model, data)
            print(
                f"| {name} | {v['sigma_mean']:.3f} ± {v['sigma_std']:.3f} "
                f"| {v['alpha_mean']:.3f} ± {v['alpha_std']:.3f} | {v['correction']:.3f} "
                f"| {v['mu_norm']:.3f} |"
            )
    print(f"# {seconds:.0f} s")


def summary(rows: list[dict[str, float]]) -> str:
    """One line: KL passing 0.3, epochs after 5 with val AUC < 0.5, late AUC range, Jaccard."""
    health = training_health(rows)
    first, low = health["kl_passes_epoch"], health["low_auc_epochs"]
    late = [r["val_auc"] for r in rows if r["epoch"] >= 13] or [math.nan]
    jac = [r["jaccard"] for r in rows if r["epoch"] > 5] or [math.nan]
    return (
        f"\n# KL >= 0.3 first after epoch 5 at {first if first is not None else '-'}; "
        f"epochs > 5 with val AUC < 0.5: {len(low)} {low if low else ''}; "
        f"val AUC epochs 13+: {min(late):.3f}-{max(late):.3f}; "
        f"Jaccard epochs 6+: {min(jac):.2f}-{max(jac):.2f}"
    )


if __name__ == "__main__":
    main()
